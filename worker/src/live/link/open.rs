//! Opening a link: subscribing to the cell's keys, declaring the command
//! and claim publishers, and waiting (up to the connect timeout) until the
//! cell has been heard on every key.

use super::{CellLink, Event, HISTORY};
use crate::live::{LiveConfig, LiveError};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Sender};
use std::time::{Duration, Instant};
use switchpush_cell::msg::{CellDescription, CellStatus};
use switchpush_cell::{CellKeys, Validate, decode};
use zenoh::Wait;
use zenoh::bytes::Encoding;

fn decoded<M: prost::Message + Default + Validate>(sample: &zenoh::sample::Sample) -> Option<M> {
    let bytes = sample.payload().to_bytes();
    match decode::<M>(&bytes) {
        Ok(m) => Some(m),
        Err(e) => {
            tracing::warn!(key = %sample.key_expr(), "dropped: {e}");
            None
        }
    }
}

/// Subscribes to `key`, sending each valid message, stamped with its
/// arrival, into the link's channel.
fn subscribe<M: prost::Message + Default + Validate + 'static>(
    session: &zenoh::Session,
    key: &str,
    tx: &Sender<Event>,
    event: fn(M, Instant) -> Event,
) -> Result<zenoh::pubsub::Subscriber<()>, LiveError> {
    let tx = tx.clone();
    session
        .declare_subscriber(key.to_string())
        .callback(move |s| {
            let arrival = Instant::now();
            if let Some(m) = decoded::<M>(&s) {
                let _ = tx.send(event(m, arrival));
            }
        })
        .wait()
        .map_err(|e| LiveError::Zenoh(e.to_string()))
}

/// Makes each link's controller name unique within the process.
static LINKS: AtomicU64 = AtomicU64::new(0);

impl CellLink {
    /// Subscribes to the cell and waits (up to `connect_timeout`) for its
    /// description, a heartbeat, a mocap sample and the pusher state.
    pub fn open(session: &zenoh::Session, cell_id: &str, config: LiveConfig) -> Result<CellLink, LiveError> {
        let keys = CellKeys::new(cell_id)?;
        let (tx, rx) = mpsc::channel();
        let zerr = |e: zenoh::Error| LiveError::Zenoh(e.to_string());
        let subscribers = vec![
            subscribe(session, &keys.description, &tx, |m, _| Event::Description(m))?,
            subscribe(session, &keys.heartbeat, &tx, Event::Heartbeat)?,
            subscribe(session, &keys.mocap, &tx, Event::Mocap)?,
            subscribe(session, &keys.pusher_state, &tx, Event::Pusher)?,
        ];
        // Commands and claims: blocking, real-time priority, no batching.
        let declare = |key: &str| {
            session
                .declare_publisher(key.to_string())
                .encoding(Encoding::APPLICATION_PROTOBUF)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .priority(zenoh::qos::Priority::RealTime)
                .express(true)
                .wait()
                .map_err(zerr)
        };
        let publisher = declare(&keys.command)?;
        let claim_publisher = declare(&keys.claim)?;
        let name = format!(
            "{}#{}.{}",
            config.controller,
            std::process::id(),
            LINKS.fetch_add(1, Ordering::Relaxed) + 1
        );
        let mut link = CellLink {
            keys,
            heartbeat_hold: config.heartbeat_timeout,
            config,
            description: CellDescription::default(),
            rx,
            tx,
            publisher,
            claim_publisher,
            _subscribers: subscribers,
            name,
            claimed: None,
            our_halt: 0,
            foreign_halt: false,
            seq: 0,
            mocap: VecDeque::with_capacity(HISTORY),
            pusher: None,
            heartbeat: None,
            active: None,
            awaiting: None,
            holding: None,
            pending_latency: None,
            measured_at: None,
            last_measured_seq: None,
            latencies: Vec::new(),
            latency_parts: Vec::new(),
            cancel_flag: None,
            recoveries: Vec::new(),
        };
        link.connect()?;
        link.claim()?;
        Ok(link)
    }

    fn connect(&mut self) -> Result<(), LiveError> {
        let deadline = Instant::now() + self.config.connect_timeout;
        let mut description = None;
        loop {
            let missing: Vec<&str> = [
                ("a description", description.is_none()),
                ("a heartbeat", self.heartbeat.is_none()),
                ("a mocap sample", self.mocap.is_empty()),
                ("the pusher state", self.pusher.is_none()),
            ]
            .into_iter()
            .filter_map(|(what, missing)| missing.then_some(what))
            .collect();
            if missing.is_empty() {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(LiveError::Cell {
                    cell: self.keys.cell_id.clone(),
                    message: format!(
                        "no {} within {:.1} s on {}/…; is the cell running and reachable over zenoh?",
                        missing.join(", "),
                        self.config.connect_timeout.as_secs_f64(),
                        switchpush_cell::keys::PREFIX.to_string() + "/" + &self.keys.cell_id
                    ),
                });
            }
            match self.rx.recv_timeout(deadline - now) {
                Ok(Event::Description(d)) => description = Some(d),
                Ok(Event::Cancel(reason)) => return Err(self.cell_error(reason)),
                Ok(e) => self.absorb(e),
                Err(_) => {}
            }
        }
        // Continue the cell's command numbering (docs/cell-protocol.md §9).
        self.seq = self.pusher.as_ref().map_or(0, |(p, _)| p.last_command_seq);
        let d = description.unwrap_or_default();
        if d.cell_id != self.keys.cell_id {
            return Err(LiveError::Cell {
                cell: self.keys.cell_id.clone(),
                message: format!("its description names cell {:?}", d.cell_id),
            });
        }
        let period = Duration::from_secs_f64(d.heartbeat_period_s.min(60.0));
        self.heartbeat_hold = self.config.heartbeat_timeout.max(period * 3);
        self.description = d;
        if let Some((hb, _)) = &self.heartbeat
            && hb.status == CellStatus::Fault as i32
        {
            return Err(LiveError::Cell {
                cell: self.keys.cell_id.clone(),
                message: format!("the cell reports a fault: {}", hb.reason),
            });
        }
        Ok(())
    }
}
