//! One cell as a controller sees it (docs/cell-protocol.md, revision 2):
//! the subscriptions, the commands, and every wait of the live loop.
//!
//! zenoh's callbacks feed one channel, each message stamped with its
//! arrival; the link's owner (one OS thread per cell) drains it while it
//! waits. Every wait is bounded and, while it waits, the link
//!
//! - re-sends the command in force every `command_timeout_s / 3`
//!   (keepalive), LIFT and LOWER included;
//! - **holds** (publishes HALT) when mocap or heartbeats pause for their
//!   hold limit, and **resumes** when they come back: the interrupted
//!   motion ends as [`Interrupt::Halted`], which the plant recovers from;
//!   only a pause past the lost limit aborts;
//! - follows the cell's word on the command it waits for (PusherState:
//!   `last_command_seq`, `moving`, `status`, `halt_cause`, `rejected_seq`,
//!   `height`): completion ends the wait, the cell's own command timeout is
//!   recoverable, a rejection of our command or a halt we did not ask for
//!   aborts with the cell's reason;
//! - on a cell with exclusive control (revision 3, `claim_ttl_s > 0`),
//!   renews its claim every `claim_ttl_s / 4`, and aborts if the cell
//!   refuses one of its commands or names another holder. The claim is
//!   taken when the link opens (waiting up to the connect timeout for a
//!   claim held by someone else to be released or to lapse) and released
//!   when the link is dropped.
//!
//! Each link has its own controller name, `{LiveConfig::controller}#{pid}.{n}`,
//! so that two controllers of the same configuration (two live slots of a
//! worker, two `switchpush live` processes) never share a claim.

use super::{LiveConfig, LiveError};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use switchpush_cell::msg::{
    CellClaim, CellDescription, CellStatus, CommandMode, HaltCause, Heartbeat, MocapSample, PusherCommand,
    PusherHeight, PusherState,
};
use switchpush_cell::{CellKeys, Validate, check_command, decode, encode};
use switchpush_core::geometry::Pose;
use switchpush_core::plant::{PlantError, mean_pose};
use zenoh::Wait;
use zenoh::bytes::Encoding;

pub(crate) enum Event {
    Description(CellDescription),
    Heartbeat(Heartbeat, Instant),
    Mocap(MocapSample, Instant),
    Pusher(PusherState, Instant),
    Cancel(String),
}

/// Cancels a live episode from another thread: the pusher halts and the
/// episode ends aborted with the given reason.
#[derive(Clone)]
pub struct CancelHandle(Sender<Event>);

impl CancelHandle {
    pub fn cancel(&self, reason: &str) {
        // The episode may already be over; then there is nothing to cancel.
        let _ = self.0.send(Event::Cancel(reason.to_string()));
    }
}

/// Why a wait ended before its condition held.
#[derive(Debug)]
pub(crate) enum Interrupt {
    /// The episode cannot go on; the pusher has been halted.
    Abort(PlantError),
    /// The motion in force was halted — by us, holding on paused mocap or
    /// heartbeats, or by the cell's own command timeout — and the cell is
    /// live again: recoverable.
    Halted(String),
    /// The wait's deadline passed (the caller says what that means).
    Deadline,
}

impl From<PlantError> for Interrupt {
    fn from(e: PlantError) -> Self {
        Interrupt::Abort(e)
    }
}

/// How many recent mocap samples the link keeps (for filtered estimates).
const HISTORY: usize = 64;

/// One cell, as a controller sees it.
pub struct CellLink {
    pub(crate) keys: CellKeys,
    pub(crate) config: LiveConfig,
    pub(crate) description: CellDescription,
    rx: Receiver<Event>,
    tx: Sender<Event>,
    publisher: zenoh::pubsub::Publisher<'static>,
    claim_publisher: zenoh::pubsub::Publisher<'static>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Our `controller` string: the configured name made unique.
    name: String,
    /// Whether we hold (or renew) a claim on the cell, and when we last
    /// sent it.
    claimed: Option<Instant>,
    /// The seq of our last HALT: a cell halted by it reports it as its
    /// `last_command_seq` ...
    our_halt: u64,
    /// ... and whether the cell went HALTED by a HALT we did not send (a
    /// second controller's, or an operator's): the episode aborts, even
    /// between two of our commands.
    foreign_halt: bool,
    seq: u64,
    /// Recent mocap samples, oldest first, with their arrival.
    pub(crate) mocap: VecDeque<(MocapSample, Instant)>,
    pub(crate) pusher: Option<(PusherState, Instant)>,
    heartbeat: Option<(Heartbeat, Instant)>,
    /// The motion command in force, for keepalives, and when it was last sent.
    active: Option<(PusherCommand, Instant)>,
    /// The seq of the motion command whose outcome a wait is following.
    awaiting: Option<(u64, CommandMode)>,
    /// Why we hold (the pusher halted by us on paused mocap or heartbeats).
    holding: Option<String>,
    /// Arrival of the sample the next command is computed on.
    pub(crate) pending_latency: Option<Instant>,
    /// When the last measurement was taken (for the latency breakdown).
    pub(crate) measured_at: Option<Instant>,
    /// The seq of the sample the last measurement returned.
    pub(crate) last_measured_seq: Option<u64>,
    latencies: Vec<Duration>,
    latency_parts: Vec<[Duration; 3]>,
    heartbeat_hold: Duration,
    /// Set from elsewhere (the worker's supervisor) to cancel.
    cancel_flag: Option<Arc<AtomicBool>>,
    /// Every recovered interruption, for the episode's record.
    pub(crate) recoveries: Vec<String>,
}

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

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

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

    fn cell_error(&self, message: String) -> LiveError {
        LiveError::Cell {
            cell: self.keys.cell_id.clone(),
            message,
        }
    }

    /// Our name in the commands' `controller` field and in our claim.
    pub fn controller_name(&self) -> &str {
        &self.name
    }

    /// Whether the cell serves one controller at a time (revision 3).
    fn claims(&self) -> bool {
        self.description.claim_ttl_s > 0.0
    }

    fn claim_period(&self) -> Duration {
        Duration::from_secs_f64((self.description.claim_ttl_s / 4.0).clamp(0.01, 60.0))
    }

    fn put_claim(&mut self, release: bool) {
        let c = CellClaim {
            controller: self.name.clone(),
            release,
            stamp: 0.0,
        };
        if let Err(e) = self.claim_publisher.put(encode(&c)).wait() {
            tracing::warn!(cell = %self.keys.cell_id, "could not publish a claim: {e}");
        }
    }

    /// Claims the cell (revision 3): publishes the claim until a heartbeat
    /// names us the holder, up to the connect timeout.
    fn claim(&mut self) -> Result<(), LiveError> {
        if !self.claims() {
            return Ok(());
        }
        let deadline = Instant::now() + self.config.connect_timeout;
        let mut next = Instant::now();
        loop {
            let now = Instant::now();
            if now >= next {
                self.put_claim(false);
                next = now + Duration::from_millis(100);
            }
            if let Some((h, _)) = &self.heartbeat
                && h.claimed_by == self.name
            {
                self.claimed = Some(now);
                return Ok(());
            }
            if now >= deadline {
                let (holder, left) = self
                    .heartbeat
                    .as_ref()
                    .map(|(h, _)| (h.claimed_by.clone(), h.claim_remaining_s))
                    .unwrap_or_default();
                let message = if holder.is_empty() {
                    format!(
                        "the cell did not grant our claim ({}) within {:.1} s",
                        self.name,
                        self.config.connect_timeout.as_secs_f64()
                    )
                } else {
                    format!(
                        "the cell is claimed by {holder:?} ({left:.1} s left unless renewed): another controller is using it"
                    )
                };
                return Err(self.cell_error(message));
            }
            match self.rx.recv_timeout(Duration::from_millis(5).min(deadline - now)) {
                Ok(Event::Cancel(reason)) => return Err(self.cell_error(reason)),
                Ok(e) => self.absorb(e),
                Err(_) => {}
            }
        }
    }

    /// Renews our claim when it is due.
    fn renew_claim(&mut self, now: Instant) {
        if let Some(sent) = self.claimed
            && now - sent >= self.claim_period()
        {
            self.put_claim(false);
            self.claimed = Some(now);
        }
    }

    /// Gives the claim up (also done when the link is dropped).
    pub fn release(&mut self) {
        if self.claimed.take().is_some() {
            self.put_claim(true);
        }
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

    pub fn description(&self) -> &CellDescription {
        &self.description
    }

    pub fn cancel_handle(&self) -> CancelHandle {
        CancelHandle(self.tx.clone())
    }

    /// A flag that cancels the episode when raised (checked at least every
    /// 5 ms while the link waits).
    pub fn set_cancel_flag(&mut self, flag: Arc<AtomicBool>) {
        self.cancel_flag = Some(flag);
    }

    /// The latest mocap pose of the object.
    pub fn latest_pose(&self) -> Pose {
        self.pose()
    }

    /// Sample arrival → command publication, for every command computed on
    /// a fresh sample.
    pub fn latencies(&self) -> &[Duration] {
        &self.latencies
    }

    /// The latencies split in three: sample arrival → measurement taken
    /// (queueing and wake-up), measurement → publish (the MPC step),
    /// the publish call itself.
    pub fn latency_parts(&self) -> &[[Duration; 3]] {
        &self.latency_parts
    }

    /// Takes an event into the link's state.
    fn absorb(&mut self, e: Event) {
        match e {
            Event::Heartbeat(h, at) => self.heartbeat = Some((h, at)),
            Event::Mocap(m, at) => {
                if m.quality.is_none_or(|q| q >= self.config.min_quality)
                    && self.mocap.back().is_none_or(|(last, _)| m.seq > last.seq || m.seq == 0)
                {
                    if self.mocap.len() == HISTORY {
                        self.mocap.pop_front();
                    }
                    self.mocap.push_back((m, at));
                }
            }
            Event::Pusher(p, at) => {
                if self
                    .pusher
                    .as_ref()
                    .is_none_or(|(last, _)| p.seq > last.seq || p.seq == 0)
                {
                    let by_halt = |s: &PusherState| {
                        s.status == CellStatus::Halted as i32 && s.halt_cause == HaltCause::HaltCommand as i32
                    };
                    // Newly halted by a HALT that is not our last command (a
                    // HALT from a controller without the claim leaves
                    // last_command_seq alone; revision 2 cells set it to
                    // the other controller's seq).
                    if by_halt(&p)
                        && p.last_command_seq != self.our_halt
                        && self.pusher.as_ref().is_some_and(|(q, _)| !by_halt(q))
                    {
                        self.foreign_halt = true;
                    }
                    self.pusher = Some((p, at));
                }
            }
            // A changed description mid-episode is not followed: the
            // episode runs under the one it started with.
            Event::Description(_) | Event::Cancel(_) => {}
        }
    }

    /// Halts the pusher (best effort: the cell also halts by itself when
    /// commands stop) and returns the abort.
    pub(crate) fn abort(&mut self, reason: String) -> PlantError {
        self.halt();
        tracing::warn!(cell = %self.keys.cell_id, "episode aborted: {reason}");
        PlantError::Aborted(reason)
    }

    /// Publishes HALT.
    pub fn halt(&mut self) {
        self.active = None;
        self.awaiting = None;
        let cmd = self.command(CommandMode::Halt, 0.0, 0.0, 0.0);
        self.our_halt = cmd.seq;
        if let Err(e) = self.publisher.put(encode(&cmd)).wait() {
            tracing::error!(cell = %self.keys.cell_id, "could not publish HALT: {e}");
        }
    }

    fn command(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> PusherCommand {
        self.seq += 1;
        PusherCommand {
            seq: self.seq,
            mode: mode as i32,
            x,
            y,
            speed,
            controller: self.name.clone(),
            stamp: 0.0,
        }
    }

    /// Whether (x, y) is a target the cell accepts: inside the workspace,
    /// which bounds the pusher centre (docs/cell-protocol.md §5).
    pub(crate) fn in_workspace(&self, x: f64, y: f64) -> bool {
        let w = self.description.workspace.unwrap_or_default();
        x.is_finite() && y.is_finite() && x >= w.x_min && x <= w.x_max && y >= w.y_min && y <= w.y_max
    }

    /// Checks and publishes a motion command (the wait that follows tracks
    /// its outcome). One whose target is outside the workspace is never
    /// published: the link halts and aborts instead. Speed is clamped to
    /// the cell's limit.
    pub(crate) fn send(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> Result<u64, PlantError> {
        let d = &self.description;
        let speed = speed.min(d.max_speed);
        let planar = matches!(mode, CommandMode::MoveTo | CommandMode::PushStep);
        if planar && !self.in_workspace(x, y) {
            let w = d.workspace.unwrap_or_default();
            return Err(self.abort(format!(
                "safety: refused to send {} to ({x:.4}, {y:.4}), outside the workspace x [{}, {}], y [{}, {}]",
                mode.as_str_name(),
                w.x_min,
                w.x_max,
                w.y_min,
                w.y_max
            )));
        }
        let cmd = self.command(mode, x, y, speed);
        if let Err(e) = check_command(&cmd, &self.description) {
            return Err(self.abort(format!("safety: refused to send {}: {e}", mode.as_str_name())));
        }
        let seq = cmd.seq;
        tracing::debug!(cell = %self.keys.cell_id, seq, mode = mode.as_str_name(), x, y, speed, "command");
        let before = Instant::now();
        self.publisher
            .put(encode(&cmd))
            .wait()
            .map_err(|e| self.abort(format!("zenoh: {e}")))?;
        let now = Instant::now();
        // The control loop's latency: a push step computed on the sample
        // the last measurement returned. (Relocation commands follow the
        // selector's decision, not a fresh sample; they are not counted.)
        if let Some(arrival) = self.pending_latency.take()
            && mode == CommandMode::PushStep
        {
            self.latencies.push(now - arrival);
            let measured = self.measured_at.unwrap_or(arrival).max(arrival);
            self.latency_parts.push([
                measured - arrival,
                before.saturating_duration_since(measured),
                now - before,
            ]);
        }
        self.active = Some((cmd, now));
        self.awaiting = Some((seq, mode));
        self.holding = None;
        Ok(seq)
    }

    /// Re-sends the command in force with a new seq (a keepalive).
    fn keepalive(&mut self) -> Result<(), PlantError> {
        let Some((cmd, _)) = self.active.clone() else {
            return Ok(());
        };
        let mut again = self.command(CommandMode::Halt, 0.0, 0.0, 0.0);
        again.mode = cmd.mode;
        again.x = cmd.x;
        again.y = cmd.y;
        again.speed = cmd.speed;
        self.publisher
            .put(encode(&again))
            .wait()
            .map_err(|e| self.abort(format!("zenoh: {e}")))?;
        self.active = Some((cmd, Instant::now()));
        Ok(())
    }

    /// The motion command we wait on is over (completed or given up).
    pub(crate) fn settle_command(&mut self) {
        self.active = None;
        self.awaiting = None;
    }

    /// Processes events until `done` holds, keeping the cell alive and
    /// safe (module docs); gives up at `deadline`.
    pub(crate) fn wait_until(
        &mut self,
        deadline: Instant,
        mut done: impl FnMut(&CellLink) -> bool,
    ) -> Result<(), Interrupt> {
        let keepalive = Duration::from_secs_f64((self.description.command_timeout_s / 3.0).clamp(0.001, 60.0));
        loop {
            // Everything that arrived first: a thread that was not scheduled
            // for a while must not mistake queued samples for a pause.
            self.drain()?;
            let now = Instant::now();
            self.renew_claim(now);
            self.check_health(now)?;
            if let Some(reason) = self.check_command_outcome()? {
                return Err(Interrupt::Halted(reason));
            }
            if let Some(reason) = &self.holding
                && self.live_again(now)
            {
                let reason = reason.clone();
                self.holding = None;
                return Err(Interrupt::Halted(reason));
            }
            if self.holding.is_none() && done(self) {
                return Ok(());
            }
            if now >= deadline {
                return Err(Interrupt::Deadline);
            }
            if let Some((_, sent)) = &self.active
                && now - *sent >= keepalive
            {
                self.keepalive()?;
            }
            // Wake at least every 5 ms so a raised cancel flag and the
            // keepalive and hold limits are seen in time.
            let timeout = deadline.saturating_duration_since(now).min(Duration::from_millis(5));
            match self.rx.recv_timeout(timeout) {
                Ok(Event::Cancel(reason)) => {
                    return Err(Interrupt::Abort(self.abort(format!("cancelled: {reason}"))));
                }
                Ok(e) => self.absorb(e),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(Interrupt::Abort(self.abort("the link's channel closed".into())));
                }
            }
        }
    }

    /// Whether mocap and heartbeats flow again after a hold.
    fn live_again(&self, now: Instant) -> bool {
        let fresh = |at: Option<Instant>, limit: Duration| at.is_some_and(|at| now - at <= limit);
        fresh(self.mocap.back().map(|(_, at)| *at), self.config.stale_mocap)
            && fresh(self.heartbeat.as_ref().map(|(_, at)| *at), self.heartbeat_hold)
    }

    /// Drains waiting events without blocking and checks the cell's health.
    pub(crate) fn poll(&mut self) -> Result<(), PlantError> {
        self.drain()?;
        let now = Instant::now();
        self.renew_claim(now);
        self.check_health(now)
    }

    /// Takes in every event waiting in the channel, without blocking.
    fn drain(&mut self) -> Result<(), PlantError> {
        while let Ok(e) = self.rx.try_recv() {
            if let Event::Cancel(reason) = e {
                return Err(self.abort(format!("cancelled: {reason}")));
            }
            self.absorb(e);
        }
        Ok(())
    }

    /// Cancel, fault, and paused mocap or heartbeats: holds at the hold
    /// limits (halting a motion in force), aborts at the lost limits.
    fn check_health(&mut self, now: Instant) -> Result<(), PlantError> {
        if self.cancel_flag.as_ref().is_some_and(|f| f.load(Ordering::SeqCst)) {
            return Err(self.abort("cancelled: the task was cancelled or its worker stopped".into()));
        }
        if let Some((h, _)) = &self.heartbeat
            && h.status == CellStatus::Fault as i32
        {
            let reason = h.reason.clone();
            return Err(self.abort(format!("cell fault: {reason}")));
        }
        if std::mem::take(&mut self.foreign_halt) {
            let halted =
                |h: &Heartbeat| h.status == CellStatus::Halted as i32 && h.halt_cause == HaltCause::HaltCommand as i32;
            let why = self.reason_when(halted);
            return Err(self.abort(format!("halted by a HALT we did not send: {why}")));
        }
        if self.claimed.is_some()
            && let Some((h, _)) = &self.heartbeat
            && !h.claimed_by.is_empty()
            && h.claimed_by != self.name
        {
            let holder = h.claimed_by.clone();
            return Err(self.abort(format!(
                "lost the claim on the cell: it is claimed by {holder:?} (ours: {})",
                self.name
            )));
        }
        let gaps = [
            (
                "stale mocap: no sample",
                self.mocap.back().map(|(_, at)| *at),
                self.config.stale_mocap,
                self.config.mocap_lost,
            ),
            (
                "cell lost: no heartbeat",
                self.heartbeat.as_ref().map(|(_, at)| *at),
                self.heartbeat_hold,
                self.config.heartbeat_lost,
            ),
        ];
        for (what, at, hold, lost) in gaps {
            let Some(at) = at else {
                return Err(self.abort(format!("{what} at all")));
            };
            let gap = now.saturating_duration_since(at);
            if gap > lost {
                return Err(self.abort(format!(
                    "{what} for {:.0} ms (hold at {:.0} ms, abort at {:.0} ms)",
                    ms(gap),
                    ms(hold),
                    ms(lost)
                )));
            }
            if gap > hold && self.active.is_some() && self.holding.is_none() {
                let reason = format!("{what} for {:.0} ms (hold limit {:.0} ms)", ms(gap), ms(hold));
                tracing::warn!(cell = %self.keys.cell_id, "holding: {reason}");
                self.halt();
                self.holding = Some(reason);
            }
        }
        Ok(())
    }

    /// The cell's word on the motion command we wait for: `Some(reason)`
    /// when its own command timeout halted it (recoverable); an abort when
    /// it rejected our command or halted for a reason we did not give.
    ///
    /// The pusher state tells the outcome, the heartbeat carries the
    /// reason, and the two travel on different keys (§12: zenoh does not
    /// order them), so the reason is taken from the first heartbeat that
    /// reports the same outcome (the same halt cause), waited for up to the
    /// heartbeat hold limit. The cell has halted itself already; our HALT
    /// (in the abort) goes after, since it replaces the cell's reason.
    fn check_command_outcome(&mut self) -> Result<Option<String>, PlantError> {
        let (Some((seq, mode)), Some((p, _))) = (self.awaiting, &self.pusher) else {
            return Ok(None);
        };
        let (rejected, accepted) = (p.rejected_seq, p.last_command_seq);
        if let Some((h, _)) = &self.heartbeat
            && h.refused_controller == self.name
            && h.refused_seq >= seq
        {
            let reason = format!(
                "cell refused command seq {} ({}): {}",
                h.refused_seq,
                mode.as_str_name(),
                h.refused_reason
            );
            return Err(self.abort(reason));
        }
        if rejected >= seq {
            let why = self.reason_when(|h| h.rejected_seq >= seq && h.halt_cause == HaltCause::Rejected as i32);
            let reason = format!("cell rejected command seq {rejected} ({}): {why}", mode.as_str_name());
            return Err(self.abort(reason));
        }
        if accepted < seq || self.status() != CellStatus::Halted {
            return Ok(None);
        }
        let cause = self.halt_cause() as i32;
        let halted = move |h: &Heartbeat| h.status == CellStatus::Halted as i32 && h.halt_cause == cause;
        if cause == HaltCause::CommandTimeout as i32 {
            self.settle_command();
            let why = self.reason_when(halted);
            let reason = format!("the cell's command timeout halted {}: {why}", mode.as_str_name());
            tracing::warn!(cell = %self.keys.cell_id, "{reason}");
            return Ok(Some(reason));
        }
        let why = self.reason_when(halted);
        let reason = format!("halted by the cell during {}: {why}", mode.as_str_name());
        Err(self.abort(reason))
    }

    /// The reason in the latest heartbeat that `reports` the outcome the
    /// pusher state showed, waiting for one up to the heartbeat hold limit;
    /// "(the cell gave no reason)" when none comes or its reason is empty.
    fn reason_when(&mut self, reports: impl Fn(&Heartbeat) -> bool) -> String {
        let deadline = Instant::now() + self.heartbeat_hold;
        let told = |link: &CellLink| link.heartbeat.as_ref().is_some_and(|(h, _)| reports(h));
        while !told(self) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            match self.rx.recv_timeout(left) {
                // A cancel now changes nothing: the episode ends anyway.
                Ok(Event::Cancel(_)) => {}
                Ok(e) => self.absorb(e),
                Err(_) => break,
            }
        }
        self.heartbeat
            .as_ref()
            .filter(|(h, _)| reports(h))
            .map(|(h, _)| h.reason.clone())
            .filter(|r| !r.is_empty())
            .unwrap_or_else(|| "(the cell gave no reason)".into())
    }

    /// The cell's status: the pusher state's (revision 2), else the
    /// heartbeat's.
    pub(crate) fn status(&self) -> CellStatus {
        let from_state = self
            .pusher
            .as_ref()
            .map(|(p, _)| CellStatus::try_from(p.status).unwrap_or(CellStatus::Unspecified))
            .filter(|s| *s != CellStatus::Unspecified);
        from_state.unwrap_or_else(|| {
            self.heartbeat
                .as_ref()
                .map(|(h, _)| CellStatus::try_from(h.status).unwrap_or(CellStatus::Unspecified))
                .unwrap_or(CellStatus::Unspecified)
        })
    }

    fn halt_cause(&self) -> HaltCause {
        let of_state = self
            .pusher
            .as_ref()
            .map(|(p, _)| HaltCause::try_from(p.halt_cause).unwrap_or(HaltCause::Unspecified))
            .unwrap_or(HaltCause::Unspecified);
        if of_state != HaltCause::Unspecified {
            return of_state;
        }
        self.heartbeat
            .as_ref()
            .map(|(h, _)| HaltCause::try_from(h.halt_cause).unwrap_or(HaltCause::Unspecified))
            .unwrap_or(HaltCause::Unspecified)
    }

    /// The pusher's height as the cell reports it; a revision 1 cell that
    /// does not say: lifted, or lowered when it is still and not lifted.
    pub(crate) fn height(&self) -> PusherHeight {
        let Some((p, _)) = &self.pusher else {
            return PusherHeight::Unspecified;
        };
        match PusherHeight::try_from(p.height).unwrap_or(PusherHeight::Unspecified) {
            PusherHeight::Unspecified if p.lifted => PusherHeight::Lifted,
            PusherHeight::Unspecified if !p.moving => PusherHeight::Lowered,
            PusherHeight::Unspecified => PusherHeight::Between,
            h => h,
        }
    }

    /// Whether motion `seq` has completed as the cell reports it.
    pub(crate) fn completed(&self, seq: u64) -> bool {
        self.pusher
            .as_ref()
            .is_some_and(|(p, _)| p.last_command_seq >= seq && !p.moving && self.status() == CellStatus::Ready)
    }

    /// The latest mocap pose.
    pub(crate) fn pose(&self) -> Pose {
        self.mocap
            .back()
            .map(|(m, _)| Pose::new(m.x, m.y, m.theta))
            .unwrap_or_else(|| Pose::new(0.0, 0.0, 0.0))
    }

    /// The mean of the latest `n` samples that arrived after `since`
    /// (all of the latest `n` if `since` is `None`), and how many it took.
    pub(crate) fn mean_since(&self, since: Option<Instant>, n: usize) -> Option<(Pose, usize)> {
        let poses = self.poses_since(since, n);
        mean_pose(&poses).map(|p| (p, poses.len()))
    }

    /// The last `n` samples that arrived after `since` (newest first).
    pub(crate) fn poses_since(&self, since: Option<Instant>, n: usize) -> Vec<Pose> {
        self.mocap
            .iter()
            .rev()
            .filter(|(_, at)| since.is_none_or(|s| *at > s))
            .take(n)
            .map(|(m, _)| Pose::new(m.x, m.y, m.theta))
            .collect()
    }

    /// Pusher centre, and when that state arrived.
    pub(crate) fn pusher_at(&self) -> (f64, f64, Option<Instant>) {
        self.pusher
            .as_ref()
            .map(|(p, at)| (p.x, p.y, Some(*at)))
            .unwrap_or((f64::NAN, f64::NAN, None))
    }
}

impl Drop for CellLink {
    fn drop(&mut self) {
        self.release();
    }
}
