//! The checker's side of the wire: subscribers that log every message of a
//! cell with its arrival time, a command publisher, and bounded waits over
//! the logs. Nothing here blocks for longer than the timeout it is given.

use crate::codec::{CellError, Validate, decode};
use crate::keys::CellKeys;
use crate::msg::{
    CellClaim, CellDescription, CellReset, CommandMode, Heartbeat, MocapSample, PusherCommand, PusherState,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::pubsub::{Publisher, Subscriber};

/// How many messages of one kind the log keeps (the oldest half is dropped
/// beyond it), so that a long run stays bounded in memory.
const LOG_CAP: usize = 50_000;

/// Every message received from the cell, with its arrival time.
#[derive(Debug, Default)]
pub(crate) struct Log {
    pub descriptions: Vec<(Instant, CellDescription)>,
    pub heartbeats: Vec<(Instant, Heartbeat)>,
    pub mocap: Vec<(Instant, MocapSample)>,
    pub states: Vec<(Instant, PusherState)>,
    /// Payloads that did not decode or failed validation: (key, error).
    pub invalid: Vec<(String, String)>,
}

fn push<T>(v: &mut Vec<(Instant, T)>, at: Instant, m: T) {
    if v.len() >= LOG_CAP {
        v.drain(..LOG_CAP / 2);
    }
    v.push((at, m));
}

/// A connection to one cell, as the checker drives it.
pub(crate) struct Probe {
    keys: CellKeys,
    log: Arc<Mutex<Log>>,
    commands: Publisher<'static>,
    session: zenoh::Session,
    _subscribers: Vec<Subscriber<()>>,
    controller: String,
    /// The seq of the last command sent.
    pub seq: u64,
    /// Raised while a thread renews our claim (revision 3).
    renewing: Option<Arc<AtomicBool>>,
}

impl Drop for Probe {
    fn drop(&mut self) {
        self.stop_renewing();
    }
}

fn subscribe<M: prost::Message + Default + Validate + Send + 'static>(
    session: &zenoh::Session,
    key: &str,
    log: &Arc<Mutex<Log>>,
    store: fn(&mut Log, Instant, M),
) -> Result<Subscriber<()>, CellError> {
    let log = log.clone();
    let k = key.to_string();
    session
        .declare_subscriber(key.to_string())
        .callback(move |s| {
            let at = Instant::now();
            let decoded = decode::<M>(&s.payload().to_bytes());
            let Ok(mut log) = log.lock() else { return };
            match decoded {
                Ok(m) => store(&mut log, at, m),
                Err(e) => {
                    if log.invalid.len() < 1000 {
                        log.invalid.push((k.clone(), e.to_string()));
                    }
                }
            }
        })
        .wait()
        .map_err(|e| CellError::Zenoh(format!("subscribing to {key}: {e}")))
}

impl Probe {
    pub fn open(session: &zenoh::Session, cell_id: &str, controller: &str) -> Result<Probe, CellError> {
        let keys = CellKeys::new(cell_id)?;
        let log = Arc::new(Mutex::new(Log::default()));
        let subs = vec![
            subscribe::<CellDescription>(session, &keys.description, &log, |l, at, m| {
                push(&mut l.descriptions, at, m)
            })?,
            subscribe::<Heartbeat>(session, &keys.heartbeat, &log, |l, at, m| {
                push(&mut l.heartbeats, at, m)
            })?,
            subscribe::<MocapSample>(session, &keys.mocap, &log, |l, at, m| push(&mut l.mocap, at, m))?,
            subscribe::<PusherState>(session, &keys.pusher_state, &log, |l, at, m| push(&mut l.states, at, m))?,
        ];
        let commands = session
            .declare_publisher(keys.command.clone())
            .encoding(Encoding::APPLICATION_PROTOBUF)
            .express(true)
            .wait()
            .map_err(|e| CellError::Zenoh(format!("declaring {}: {e}", keys.command)))?;
        Ok(Probe {
            keys,
            log,
            commands,
            session: session.clone(),
            _subscribers: subs,
            controller: controller.to_string(),
            seq: 0,
            renewing: None,
        })
    }

    pub fn controller(&self) -> &str {
        &self.controller
    }

    /// Publishes a CellClaim from `controller` (revision 3).
    pub fn claim_as(&self, controller: &str, release: bool) -> Instant {
        let c = CellClaim {
            controller: controller.to_string(),
            release,
            stamp: 0.0,
        };
        let at = Instant::now();
        let _ = self
            .session
            .put(self.keys.claim.clone(), crate::codec::encode(&c))
            .encoding(Encoding::APPLICATION_PROTOBUF)
            .wait();
        at
    }

    /// Renews our claim every `period` on a thread of its own until
    /// [`Probe::stop_renewing`] (or the probe is dropped).
    pub fn start_renewing(&mut self, period: Duration) {
        self.stop_renewing();
        let flag = Arc::new(AtomicBool::new(true));
        let (session, key, run) = (self.session.clone(), self.keys.claim.clone(), flag.clone());
        let payload = crate::codec::encode(&CellClaim {
            controller: self.controller.clone(),
            release: false,
            stamp: 0.0,
        });
        let spawned = std::thread::Builder::new()
            .name("cell-check-claim".into())
            .spawn(move || {
                while run.load(Ordering::SeqCst) {
                    let _ = session
                        .put(key.clone(), payload.clone())
                        .encoding(Encoding::APPLICATION_PROTOBUF)
                        .wait();
                    let end = Instant::now() + period;
                    while run.load(Ordering::SeqCst) && Instant::now() < end {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                }
            });
        if spawned.is_ok() {
            self.renewing = Some(flag);
        }
    }

    pub fn stop_renewing(&mut self) {
        if let Some(f) = self.renewing.take() {
            f.store(false, Ordering::SeqCst);
        }
    }

    pub fn cell_id(&self) -> &str {
        &self.keys.cell_id
    }

    pub fn log(&self) -> MutexGuard<'_, Log> {
        self.log.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Sends a command with the next seq; returns its seq and when it left.
    pub fn send(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> (u64, Instant) {
        self.seq += 1;
        let seq = self.seq;
        (seq, self.send_seq(seq, mode as i32, x, y, speed))
    }

    /// Sends a command with a given seq and raw mode value.
    pub fn send_seq(&self, seq: u64, mode: i32, x: f64, y: f64, speed: f64) -> Instant {
        let controller = self.controller.clone();
        self.send_as(&controller, seq, mode, x, y, speed)
    }

    /// Sends a command as another controller.
    pub fn send_as(&self, controller: &str, seq: u64, mode: i32, x: f64, y: f64, speed: f64) -> Instant {
        let cmd = PusherCommand {
            seq,
            mode,
            x,
            y,
            speed,
            controller: controller.to_string(),
            stamp: 0.0,
        };
        let at = Instant::now();
        if let Err(e) = self.commands.put(crate::codec::encode(&cmd)).wait() {
            let mut log = self.log();
            log.invalid
                .push((self.keys.command.clone(), format!("could not publish: {e}")));
        }
        at
    }

    /// Publishes a CellReset.
    pub fn reset(&self, r: &CellReset) -> Instant {
        let at = Instant::now();
        let _ = self
            .session
            .put(self.keys.reset.clone(), crate::codec::encode(r))
            .encoding(Encoding::APPLICATION_PROTOBUF)
            .wait();
        at
    }

    pub fn latest_state(&self) -> Option<PusherState> {
        self.log().states.last().map(|(_, s)| *s)
    }

    pub fn latest_mocap(&self) -> Option<MocapSample> {
        self.log().mocap.last().map(|(_, s)| *s)
    }

    pub fn latest_heartbeat(&self) -> Option<Heartbeat> {
        self.log().heartbeats.last().map(|(_, s)| s.clone())
    }

    /// Waits for the first message of a kind arriving after `since` for
    /// which `f` returns Some, at most `timeout`. Err: the last message of
    /// that kind seen (after `since`, else the newest), if any.
    pub fn wait_for<T: Clone, R>(
        &self,
        pick: fn(&Log) -> &Vec<(Instant, T)>,
        since: Instant,
        timeout: Duration,
        mut f: impl FnMut(&T) -> Option<R>,
    ) -> Result<R, Option<T>> {
        let end = Instant::now() + timeout;
        let mut cursor = 0usize;
        let mut last_len = 0usize;
        loop {
            {
                let log = self.log();
                let v = pick(&log);
                if v.len() < last_len {
                    cursor = 0; // the log was trimmed
                }
                last_len = v.len();
                if cursor == 0 {
                    cursor = v.partition_point(|(at, _)| *at < since);
                }
                while cursor < v.len() {
                    if let Some(r) = f(&v[cursor].1) {
                        return Ok(r);
                    }
                    cursor += 1;
                }
                if Instant::now() >= end {
                    return Err(v.last().map(|(_, m)| m.clone()));
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    pub fn wait_state<R>(
        &self,
        since: Instant,
        timeout: Duration,
        f: impl FnMut(&PusherState) -> Option<R>,
    ) -> Result<R, Option<PusherState>> {
        self.wait_for(|l| &l.states, since, timeout, f)
    }

    // The error is the last heartbeat seen, once per wait: its size (the
    // claim's strings since revision 3) does not matter.
    #[allow(clippy::result_large_err)]
    pub fn wait_heartbeat<R>(
        &self,
        since: Instant,
        timeout: Duration,
        f: impl FnMut(&Heartbeat) -> Option<R>,
    ) -> Result<R, Option<Heartbeat>> {
        self.wait_for(|l| &l.heartbeats, since, timeout, f)
    }

    /// The messages of a kind that arrived in [from, to).
    pub fn between<T: Clone>(
        &self,
        pick: fn(&Log) -> &Vec<(Instant, T)>,
        from: Instant,
        to: Instant,
    ) -> Vec<(Instant, T)> {
        let log = self.log();
        let v = pick(&log);
        let a = v.partition_point(|(at, _)| *at < from);
        let b = v.partition_point(|(at, _)| *at < to);
        v[a..b].to_vec()
    }
}
