//! The OS threads the worker's jobs run on, and their priority.
//!
//! Every job (training, evaluation, live episode) runs on a **dedicated OS
//! thread** of its own, not on a tokio worker or a `spawn_blocking` pool
//! thread: a pool thread is shared (the embedded server's blocking calls
//! run there too) and keeps whatever priority a job gives it.
//!
//! - A **live episode** thread ([`JobPriority::Live`]) keeps the process's
//!   priority, so its control loop (and zenoh's own threads, which it never
//!   shares) is never queued behind training.
//! - A **training or evaluation** thread ([`JobPriority::Background`])
//!   lowers itself by [`BACKGROUND_NICE`] (nice +10, at most 19) before the
//!   job starts: on Linux the nice value belongs to the thread
//!   (`setpriority(PRIO_PROCESS, tid)`), and any thread it creates inherits
//!   it. burn's Flex backend is built here without its `rayon` feature
//!   (no burn-flex → rayon edge in Cargo.lock; gemm then has only
//!   `Parallelism::None`), and core spawns no threads, so the whole of a
//!   training job's work (simulation, MPC, network updates) runs on that
//!   one lowered thread. On other systems the priority is left alone (with
//!   a log line).

use std::panic::AssertUnwindSafe;
use tokio::sync::oneshot;

/// How much a background job lowers its thread (nice +10).
pub const BACKGROUND_NICE: i32 = 10;

/// The priority a job's thread runs at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobPriority {
    /// A live episode: the process's own priority.
    Live,
    /// Training and evaluation: nice +[`BACKGROUND_NICE`].
    Background,
}

/// What a job thread ends with: the job's value, or its panic message.
pub type JobResult<T> = Result<T, String>;

/// Starts `f` on a new OS thread named `name` at `priority`; the receiver
/// gets its value, or the panic message if it panicked.
pub fn spawn_job<T: Send + 'static>(
    name: &str,
    priority: JobPriority,
    f: impl FnOnce() -> T + Send + 'static,
) -> std::io::Result<oneshot::Receiver<JobResult<T>>> {
    let (tx, rx) = oneshot::channel();
    std::thread::Builder::new().name(name.to_string()).spawn(move || {
        if priority == JobPriority::Background {
            match lower_current_thread(BACKGROUND_NICE) {
                Ok(nice) => tracing::debug!(nice, "job thread lowered"),
                Err(e) => tracing::warn!(error = %e, "could not lower the job thread's priority"),
            }
        }
        let out = std::panic::catch_unwind(AssertUnwindSafe(f)).map_err(|p| {
            p.downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic without a message".to_string())
        });
        let _ = tx.send(out);
    })?;
    Ok(rx)
}

/// The calling thread's nice value.
#[cfg(target_os = "linux")]
pub fn current_nice() -> std::io::Result<i32> {
    // SAFETY: gettid has no preconditions; errno is thread-local and is
    // cleared first because -1 is also a valid priority.
    unsafe {
        let tid = libc::gettid();
        *libc::__errno_location() = 0;
        let v = libc::getpriority(libc::PRIO_PROCESS, tid as libc::id_t);
        if v == -1 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error().unwrap_or(0) != 0 {
                return Err(e);
            }
        }
        Ok(v)
    }
}

/// Lowers the calling thread (only it, not the process) by `by` nice
/// levels, to at most 19; returns the new nice value.
#[cfg(target_os = "linux")]
pub fn lower_current_thread(by: i32) -> std::io::Result<i32> {
    let target = (current_nice()? + by.max(0)).min(19);
    // SAFETY: setpriority on our own thread id; no memory is touched.
    let r = unsafe { libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, target) };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(target)
}

/// The calling thread's nice value (not known on this system).
#[cfg(not(target_os = "linux"))]
pub fn current_nice() -> std::io::Result<i32> {
    Err(std::io::Error::new(
        std::io::ErrorKind::Unsupported,
        "per-thread priorities are only set on Linux",
    ))
}

/// Lowers the calling thread (not done on this system).
#[cfg(not(target_os = "linux"))]
pub fn lower_current_thread(_by: i32) -> std::io::Result<i32> {
    current_nice()
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    fn run<T: Send + 'static>(p: JobPriority, f: impl FnOnce() -> T + Send + 'static) -> JobResult<T> {
        spawn_job("test-job", p, f).unwrap().blocking_recv().unwrap()
    }

    #[test]
    fn background_jobs_run_lowered_and_live_jobs_do_not() {
        let base = current_nice().unwrap();
        let (nice, name, spawned) = run(JobPriority::Background, || {
            // A thread the job starts (as a thread pool would) inherits it.
            let child = std::thread::spawn(|| current_nice().unwrap()).join().unwrap();
            (
                current_nice().unwrap(),
                std::thread::current().name().map(str::to_string),
                child,
            )
        })
        .unwrap();
        assert_eq!(nice, (base + BACKGROUND_NICE).min(19));
        assert_eq!(spawned, nice);
        assert_eq!(name.as_deref(), Some("test-job"));
        assert_eq!(run(JobPriority::Live, || current_nice().unwrap()).unwrap(), base);
        // Only the job's thread was lowered, not the caller.
        assert_eq!(current_nice().unwrap(), base);
    }

    #[test]
    fn a_panicking_job_reports_its_message() {
        let r: JobResult<()> = run(JobPriority::Background, || panic!("boom {}", 7));
        assert_eq!(r.unwrap_err(), "boom 7");
    }
}
