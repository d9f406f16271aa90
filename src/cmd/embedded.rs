//! `serve`'s embedded worker, run as a supervised child process (issue 11,
//! finding 1): a job that crashes, aborts or runs out of memory takes down
//! that child, never the server.
//!
//! The child is this same binary as `switchpush worker --supervised`, in a
//! process group of its own (a terminal's Ctrl-C goes to `serve`, which
//! stops it), with a memory limit and first in line for the kernel's OOM
//! killer. It stops when its stdin closes, so it also stops when `serve`
//! dies. When it exits without being told to, the supervisor:
//!
//! 1. says why, from its exit status and the last lines it wrote to stderr
//!    (an allocation failure prints "memory allocation of N bytes failed"),
//!    in the log;
//! 2. tells the server (`WorkerService.ReleaseWorker`), so the tasks it held
//!    end their attempts now with that reason, and a task that crashed its
//!    worker on every attempt is quarantined saying so;
//! 3. starts a new child after a back-off: 1 s, doubling up to 60 s while
//!    children keep dying young, back to 1 s after one ran for 5 minutes.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The lines of a dead child's stderr that its reason quotes.
const TAIL_LINES: usize = 12;
/// The most of its stderr that a reason quotes (bytes); the server keeps
/// 2000 bytes of a reason.
const TAIL_BYTES: usize = 1500;
/// How long a stopped child has to finish before it is killed.
const STOP_GRACE: Duration = Duration::from_secs(10);

/// What to run and how to report its death.
#[derive(Debug, Clone)]
pub struct ChildSpec {
    /// The program (this binary).
    pub program: PathBuf,
    /// Its arguments (`worker --supervised ...`).
    pub args: Vec<String>,
    /// Extra environment (the worker token travels here, not on the
    /// command line that `ps` shows).
    pub env: Vec<(String, String)>,
    /// The server's gRPC URL and a worker token, for ReleaseWorker.
    pub server: String,
    pub token: Option<String>,
    /// The worker id of the children: each leases as `{worker_id}.{n}`,
    /// its generation (1 for the first), so a late release of a dead one
    /// never touches its successor's leases.
    pub worker_id: String,
}

/// A running supervisor; [`Supervisor::stop`] stops it and its child.
pub struct Supervisor {
    stop: Sender<()>,
    thread: Option<JoinHandle<()>>,
    state: Arc<Mutex<Shared>>,
}

#[derive(Default)]
struct Shared {
    stopping: bool,
    /// The running child's stdin: dropping it tells the child to stop.
    stdin: Option<ChildStdin>,
}

/// The restart delay after a child that ran for `ran`, given the last delay.
pub fn next_backoff(last: Duration, ran: Duration) -> Duration {
    if ran >= Duration::from_secs(300) {
        Duration::from_secs(1)
    } else {
        (last * 2).clamp(Duration::from_secs(1), Duration::from_secs(60))
    }
}

/// Why a child ended, in words: its exit code or the signal that killed it
/// (named), then the last lines it wrote, newest last.
pub fn describe_exit(status: ExitStatus, tail: &[String]) -> String {
    use std::os::unix::process::ExitStatusExt;
    let mut why = match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(s)) => format!("killed by signal {s} ({}){}", signal_name(s), signal_hint(s)),
        _ => format!("ended ({status})"),
    };
    let mut lines: Vec<&str> = Vec::new();
    let mut bytes = 0;
    for l in tail.iter().rev() {
        if bytes + l.len() > TAIL_BYTES {
            if lines.is_empty() {
                // The newest line alone is too long: its start.
                let mut end = TAIL_BYTES.min(l.len());
                while !l.is_char_boundary(end) {
                    end -= 1;
                }
                lines.push(&l[..end]);
            }
            break;
        }
        bytes += l.len() + 3;
        lines.push(l);
    }
    lines.reverse();
    if !lines.is_empty() {
        why.push_str("; its last lines: ");
        why.push_str(&lines.join(" | "));
    }
    why
}

fn signal_name(s: i32) -> &'static str {
    match s {
        1 => "SIGHUP",
        2 => "SIGINT",
        4 => "SIGILL",
        6 => "SIGABRT",
        7 => "SIGBUS",
        8 => "SIGFPE",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        13 => "SIGPIPE",
        15 => "SIGTERM",
        _ => "signal",
    }
}

fn signal_hint(s: i32) -> &'static str {
    match s {
        6 => ": an abort, e.g. a failed allocation (out of memory) or a panic while panicking",
        9 => ": killed from outside, e.g. by the kernel's OOM killer or kill -9",
        11 | 7 => ": a memory fault",
        _ => "",
    }
}

/// Strips terminal colour codes (the child colours nothing when its stderr
/// is a pipe, but a reason must be plain text whatever it wrote).
fn plain(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' && chars.peek() == Some(&'[') {
            chars.next();
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

impl Supervisor {
    /// Starts the first child and supervises it on a thread of its own;
    /// `rt` runs the ReleaseWorker calls. Fails only if the thread cannot
    /// be made.
    pub fn start(spec: ChildSpec, rt: tokio::runtime::Handle) -> std::io::Result<Supervisor> {
        let (stop, stop_rx) = std::sync::mpsc::channel();
        let state = Arc::new(Mutex::new(Shared::default()));
        let shared = state.clone();
        let thread = std::thread::Builder::new()
            .name("embedded-worker-supervisor".into())
            .spawn(move || supervise(spec, rt, shared, stop_rx))?;
        Ok(Supervisor {
            stop,
            thread: Some(thread),
            state,
        })
    }

    /// Stops the child (stdin closed; killed after 10 s) and the
    /// supervisor; returns once both have ended (it blocks: call it from a
    /// blocking thread).
    pub fn stop(mut self) {
        self.tell_stop();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Marks it stopping and closes the child's stdin, without waiting.
    fn tell_stop(&mut self) {
        if let Ok(mut s) = self.state.lock() {
            s.stopping = true;
            s.stdin = None;
        }
        let _ = self.stop.send(());
    }
}

impl Drop for Supervisor {
    /// Dropped without [`Supervisor::stop`] (an error path of `serve`):
    /// the child is told to stop and the thread finishes on its own; a drop
    /// never blocks the async runtime.
    fn drop(&mut self) {
        self.tell_stop();
    }
}

fn stopping(shared: &Mutex<Shared>) -> bool {
    shared.lock().map(|s| s.stopping).unwrap_or(true)
}

fn supervise(spec: ChildSpec, rt: tokio::runtime::Handle, shared: Arc<Mutex<Shared>>, stop: Receiver<()>) {
    let mut backoff = Duration::ZERO;
    let mut generation = 0u32;
    while !stopping(&shared) {
        generation += 1;
        let worker_id = format!("{}.{generation}", spec.worker_id);
        let started = Instant::now();
        let (mut child, tail, reader) = match spawn(&spec, &worker_id) {
            Ok(c) => c,
            Err(e) => {
                tracing::error!("embedded worker: cannot start {}: {e}", spec.program.display());
                backoff = next_backoff(backoff, Duration::ZERO);
                if wait_or_stop(&stop, backoff) {
                    break;
                }
                continue;
            }
        };
        let pid = child.id();
        // Not println!: a closed stdout must not end the supervision.
        let mut out = std::io::stdout().lock();
        let _ = if generation == 1 {
            writeln!(out, "embedded worker: pid {pid}")
        } else {
            writeln!(out, "embedded worker restarted: pid {pid}")
        };
        let _ = out.flush();
        drop(out);
        if let Ok(mut s) = shared.lock() {
            if s.stopping {
                // Stopped while it started: let it see its stdin close.
                drop(child.stdin.take());
            } else {
                s.stdin = child.stdin.take();
            }
        }
        let status = wait(&mut child, &shared);
        let _ = reader.join();
        if let Ok(mut s) = shared.lock() {
            s.stdin = None;
        }
        let Some(status) = status else { break };
        if stopping(&shared) {
            break;
        }
        let ran = started.elapsed();
        let lines: Vec<String> = tail.lock().map(|t| t.iter().cloned().collect()).unwrap_or_default();
        let reason = format!(
            "the embedded worker process {worker_id} (pid {pid}) {} after {:.1} s",
            describe_exit(status, &lines),
            ran.as_secs_f64()
        );
        backoff = next_backoff(backoff, ran);
        tracing::error!("{reason}; restarting it in {} s", backoff.as_secs());
        let release = switchpush_worker::release_worker(&spec.server, spec.token.as_deref(), &worker_id, &reason);
        match rt.block_on(async { tokio::time::timeout(Duration::from_secs(10), release).await }) {
            Ok(Ok(ids)) if ids.is_empty() => {}
            Ok(Ok(ids)) => tracing::warn!(tasks = ?ids, "the tasks it held ended their attempts"),
            Ok(Err(e)) => tracing::warn!("telling the server that the embedded worker died: {e}"),
            Err(_) => tracing::warn!("telling the server that the embedded worker died: no answer within 10 s"),
        }
        if wait_or_stop(&stop, backoff) {
            break;
        }
    }
}

type Spawned = (Child, Arc<Mutex<VecDeque<String>>>, JoinHandle<()>);

/// Starts a child whose stderr is copied to ours line by line, the last
/// [`TAIL_LINES`] kept.
fn spawn(spec: &ChildSpec, worker_id: &str) -> std::io::Result<Spawned> {
    use std::os::unix::process::CommandExt;
    let mut child = Command::new(&spec.program)
        .args(&spec.args)
        .args(["--id", worker_id])
        .envs(spec.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::piped())
        .stdout(Stdio::inherit())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()?;
    let tail = Arc::new(Mutex::new(VecDeque::with_capacity(TAIL_LINES)));
    let stderr = child
        .stderr
        .take()
        .ok_or_else(|| std::io::Error::other("the child's stderr is not piped"))?;
    let keep = tail.clone();
    let reader = std::thread::Builder::new()
        .name("embedded-worker-stderr".into())
        .spawn(move || {
            for line in BufReader::new(stderr).split(b'\n') {
                let Ok(line) = line else { break };
                let line = String::from_utf8_lossy(&line).into_owned();
                // Not eprintln!: a closed stderr must not stop the copying.
                let _ = writeln!(std::io::stderr().lock(), "{line}");
                let line = plain(&line);
                if line.trim().is_empty() {
                    continue;
                }
                if let Ok(mut t) = keep.lock() {
                    if t.len() == TAIL_LINES {
                        t.pop_front();
                    }
                    t.push_back(line);
                }
            }
        })?;
    Ok((child, tail, reader))
}

/// Waits for the child; once stopping, gives it [`STOP_GRACE`] and then
/// kills it. `None`: it could not be waited for.
fn wait(child: &mut Child, shared: &Mutex<Shared>) -> Option<ExitStatus> {
    let mut stop_seen: Option<Instant> = None;
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return Some(status),
            Ok(None) => {}
            Err(e) => {
                tracing::error!("embedded worker: waiting for it: {e}");
                let _ = child.kill();
                return child.wait().ok();
            }
        }
        if stopping(shared) {
            let since = *stop_seen.get_or_insert_with(Instant::now);
            if since.elapsed() > STOP_GRACE {
                tracing::warn!("the embedded worker did not stop within {STOP_GRACE:?}: killing it");
                let _ = child.kill();
                return child.wait().ok();
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Sleeps `d` unless told to stop first (then `true`).
fn wait_or_stop(stop: &Receiver<()>, d: Duration) -> bool {
    !matches!(stop.recv_timeout(d), Err(RecvTimeoutError::Timeout))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    #[test]
    fn backoff_doubles_while_children_die_young_and_resets_after_a_long_run() {
        let mut b = Duration::ZERO;
        let mut seen = Vec::new();
        for _ in 0..8 {
            b = next_backoff(b, Duration::from_secs(2));
            seen.push(b.as_secs());
        }
        assert_eq!(seen, [1, 2, 4, 8, 16, 32, 60, 60]);
        assert_eq!(next_backoff(b, Duration::from_secs(301)), Duration::from_secs(1));
    }

    #[test]
    fn an_exit_is_described_by_its_signal_and_last_lines() {
        // A raw wait status: signal 6 in the low bits.
        let abort = ExitStatus::from_raw(6);
        let tail = vec![
            "INFO worker started".to_string(),
            "memory allocation of 88000000000 bytes failed".to_string(),
        ];
        let why = describe_exit(abort, &tail);
        assert!(why.starts_with("killed by signal 6 (SIGABRT)"), "{why}");
        assert!(
            why.ends_with("INFO worker started | memory allocation of 88000000000 bytes failed"),
            "{why}"
        );
        let code = ExitStatus::from_raw(3 << 8);
        assert_eq!(describe_exit(code, &[]), "exited with status 3");
        let kill = describe_exit(ExitStatus::from_raw(9), &[]);
        assert!(kill.contains("SIGKILL") && kill.contains("OOM killer"), "{kill}");
    }

    #[test]
    fn a_reason_quotes_the_newest_lines_that_fit() {
        let tail: Vec<String> = (0..12).map(|i| format!("{i:02}{}", "x".repeat(300))).collect();
        let why = describe_exit(ExitStatus::from_raw(6), &tail);
        assert!(why.len() < TAIL_BYTES + 200, "{}", why.len());
        assert!(why.contains("11xxx") && !why.contains("00xxx"), "{why}");
    }

    #[test]
    fn colour_codes_are_stripped_from_quoted_lines() {
        assert_eq!(plain("\u{1b}[31mERROR\u{1b}[0m boom"), "ERROR boom");
        assert_eq!(plain("plain"), "plain");
    }
}
