//! Live episodes on a lab cell over zenoh: the controller side of
//! docs/cell-protocol.md.
//!
//! A [`CellLink`] subscribes to one cell's description, heartbeat, mocap
//! and pusher state and publishes its pusher commands. [`LivePlant`] makes
//! the link a [`Plant`], so core's [`Executor`] runs the same rounds on the
//! cell as in simulation: the selector decides on the latest mocap pose,
//! relocation becomes LIFT / MOVE_TO / LOWER (or planar MOVE_TOs), and each
//! MPC step becomes one PUSH_STEP.
//!
//! Timing: an MPC step k asks for a pusher displacement u_k (≤ 0.01 m per
//! axis, paper Table 3). With v = min(configured pusher speed, the cell's
//! max_speed) the link sends PUSH_STEP to p_k + u_k at v, waits
//! T_k = |u_k| / v, and returns on the first mocap sample after that; the
//! next step is solved on that sample. The control period is therefore set
//! by the MPC's step size and the speed limit.
//!
//! Safety, whatever the planner says: every motion command is checked
//! against the cell's workspace (less the pusher radius) and speed limit
//! before it is published; one that fails is never published, and the link
//! halts the pusher and aborts instead. Stale mocap, a silent or faulted
//! cell, and a cancel also halt and abort. Every wait is bounded.
//!
//! The link runs on one thread and blocks; zenoh's callbacks feed it through
//! a channel, stamped with their arrival time, which is what the latency
//! figures (sample arrival → command published) are measured from.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use switchpush_cell::msg::{
    CellDescription, CellStatus, CommandMode, Heartbeat, MocapSample, PusherCommand, PusherState,
};
use switchpush_cell::{Bounds, CellError, CellKeys, Validate, check_command, decode, encode};
use switchpush_core::executor::{Episode, ExecConfig, ExecError, Executor, Selector};
use switchpush_core::geometry::Pose;
use switchpush_core::object::Object;
use switchpush_core::plant::{Approach, Plant, PlantError};
use switchpush_core::relocation::{self, RelocationMode};
use thiserror::Error;
use zenoh::Wait;
use zenoh::bytes::Encoding;

/// Settings of the live executor.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Abort when no mocap sample has arrived for this long (default 100 ms).
    pub stale_mocap: Duration,
    /// Abort when no heartbeat has arrived for this long (default 150 ms,
    /// and never less than three of the cell's heartbeat periods).
    pub heartbeat_timeout: Duration,
    /// How long to wait for the cell's description, first heartbeat, first
    /// mocap sample and pusher state (default 3 s).
    pub connect_timeout: Duration,
    /// The pusher stops this far outside its push point before pushing (m).
    pub standoff: f64,
    /// A MOVE_TO has arrived within this distance (m).
    pub arrival_tolerance: f64,
    /// Mocap samples below this quality are ignored.
    pub min_quality: f64,
    /// Our name in the commands' `controller` field.
    pub controller: String,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            stale_mocap: Duration::from_millis(100),
            heartbeat_timeout: Duration::from_millis(150),
            connect_timeout: Duration::from_secs(3),
            standoff: 0.002,
            arrival_tolerance: 0.001,
            min_quality: 0.0,
            controller: "switchpush".into(),
        }
    }
}

/// Errors of the live executor before or around an episode (an episode
/// that starts and is then aborted is not an error: it is an episode that
/// ended `aborted`, with its reason).
#[derive(Debug, Error)]
pub enum LiveError {
    #[error("cell {cell}: {message}")]
    Cell { cell: String, message: String },
    #[error(transparent)]
    Protocol(#[from] CellError),
    #[error(transparent)]
    Exec(#[from] ExecError),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

enum Event {
    Description(CellDescription),
    Heartbeat(Heartbeat, Instant),
    Mocap(MocapSample, Instant),
    Pusher(PusherState),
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

/// Latency of the control loop: from the arrival of the mocap sample a
/// PUSH_STEP was computed on (the MPC solve included) to its publication.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LatencyStats {
    pub count: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl LatencyStats {
    pub fn of(samples: &[Duration]) -> LatencyStats {
        if samples.is_empty() {
            return LatencyStats::default();
        }
        let mut us: Vec<f64> = samples.iter().map(|d| d.as_secs_f64() * 1e6).collect();
        us.sort_by(f64::total_cmp);
        let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
        LatencyStats {
            count: us.len(),
            p50_us: q(0.5),
            p99_us: q(0.99),
            max_us: us[us.len() - 1],
        }
    }
}

/// One cell, as a controller sees it.
pub struct CellLink {
    keys: CellKeys,
    config: LiveConfig,
    description: CellDescription,
    rx: Receiver<Event>,
    tx: Sender<Event>,
    publisher: zenoh::pubsub::Publisher<'static>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    seq: u64,
    mocap: Option<(MocapSample, Instant)>,
    pusher: Option<PusherState>,
    heartbeat: Option<(Heartbeat, Instant)>,
    /// The motion command in force, for keepalives, and when it was sent.
    active: Option<(PusherCommand, Instant)>,
    /// Arrival of the sample the next command is computed on.
    pending_latency: Option<Instant>,
    /// When the last measurement was taken (for the latency breakdown).
    measured_at: Option<Instant>,
    /// The seq of the sample the last measurement returned.
    last_measured_seq: Option<u64>,
    latencies: Vec<Duration>,
    /// Per latency sample: (arrival → measurement taken, measurement →
    /// publish call, the publish call).
    latency_parts: Vec<[Duration; 3]>,
    heartbeat_timeout: Duration,
    /// Set from elsewhere (the worker's supervisor) to cancel.
    cancel_flag: Option<Arc<AtomicBool>>,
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
            subscribe(session, &keys.pusher_state, &tx, |m, _| Event::Pusher(m))?,
        ];
        let publisher = session
            .declare_publisher(keys.command.clone())
            .encoding(Encoding::APPLICATION_PROTOBUF)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .priority(zenoh::qos::Priority::RealTime)
            .express(true)
            .wait()
            .map_err(zerr)?;
        let mut link = CellLink {
            keys,
            heartbeat_timeout: config.heartbeat_timeout,
            config,
            description: CellDescription::default(),
            rx,
            tx,
            publisher,
            _subscribers: subscribers,
            seq: 0,
            mocap: None,
            pusher: None,
            heartbeat: None,
            active: None,
            pending_latency: None,
            measured_at: None,
            last_measured_seq: None,
            latencies: Vec::new(),
            latency_parts: Vec::new(),
            cancel_flag: None,
        };
        link.connect()?;
        Ok(link)
    }

    fn connect(&mut self) -> Result<(), LiveError> {
        let deadline = Instant::now() + self.config.connect_timeout;
        let mut description = None;
        loop {
            let missing: Vec<&str> = [
                ("a description", description.is_none()),
                ("a heartbeat", self.heartbeat.is_none()),
                ("a mocap sample", self.mocap.is_none()),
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
                Ok(Event::Cancel(reason)) => {
                    return Err(LiveError::Cell {
                        cell: self.keys.cell_id.clone(),
                        message: reason,
                    });
                }
                Ok(e) => self.absorb(e),
                Err(_) => {}
            }
        }
        // Continue the cell's command numbering (docs/cell-protocol.md §9).
        self.seq = self.pusher.as_ref().map_or(0, |p| p.last_command_seq);
        let d = description.unwrap_or_default();
        if d.cell_id != self.keys.cell_id {
            return Err(LiveError::Cell {
                cell: self.keys.cell_id.clone(),
                message: format!("its description names cell {:?}", d.cell_id),
            });
        }
        let period = Duration::from_secs_f64(d.heartbeat_period_s.min(60.0));
        self.heartbeat_timeout = self.config.heartbeat_timeout.max(period * 3);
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
                    && self
                        .mocap
                        .as_ref()
                        .is_none_or(|(last, _)| m.seq > last.seq || m.seq == 0)
                {
                    self.mocap = Some((m, at));
                }
            }
            Event::Pusher(p) => {
                if self.pusher.as_ref().is_none_or(|last| p.seq > last.seq || p.seq == 0) {
                    self.pusher = Some(p);
                }
            }
            // A changed description mid-episode is not followed: the
            // episode runs under the one it started with.
            Event::Description(_) | Event::Cancel(_) => {}
        }
    }

    /// Halts the pusher (best effort: the cell also halts by itself when
    /// commands stop) and returns the abort.
    fn abort(&mut self, reason: String) -> PlantError {
        self.halt();
        tracing::warn!(cell = %self.keys.cell_id, "episode aborted: {reason}");
        PlantError::Aborted(reason)
    }

    /// Publishes HALT.
    pub fn halt(&mut self) {
        self.active = None;
        let cmd = self.command(CommandMode::Halt, 0.0, 0.0, 0.0);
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
            controller: self.config.controller.clone(),
            stamp: 0.0,
        }
    }

    /// Checks and publishes a command. A motion command that would take the
    /// pusher out of the workspace (less its radius), or over the speed
    /// limit, is never published: the link halts and aborts instead.
    fn send(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> Result<(), PlantError> {
        let d = &self.description;
        let speed = speed.min(d.max_speed);
        let motion = matches!(mode, CommandMode::MoveTo | CommandMode::PushStep);
        if motion {
            let w = d.workspace.unwrap_or_default();
            if !(x.is_finite() && y.is_finite() && w.contains(x, y, d.pusher_radius)) {
                return Err(self.abort(format!(
                    "safety: refused to send {} to ({x:.4}, {y:.4}), outside the workspace x [{}, {}], y [{}, {}] less the pusher radius",
                    mode.as_str_name(),
                    w.x_min,
                    w.x_max,
                    w.y_min,
                    w.y_max
                )));
            }
        }
        let cmd = self.command(mode, x, y, speed);
        if let Err(e) = check_command(&cmd, &self.description) {
            return Err(self.abort(format!("safety: refused to send {}: {e}", mode.as_str_name())));
        }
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
        self.active = motion.then_some((cmd, now));
        Ok(())
    }

    /// Processes events until `done` holds, checking staleness, heartbeats,
    /// cancels and keepalives; aborts at `deadline` with `what`.
    fn wait_until(
        &mut self,
        deadline: Instant,
        what: &str,
        mut done: impl FnMut(&CellLink, Instant) -> bool,
    ) -> Result<(), PlantError> {
        let keepalive = Duration::from_secs_f64(self.description.command_timeout_s / 3.0);
        loop {
            let now = Instant::now();
            self.check_health(now)?;
            if done(self, now) {
                return Ok(());
            }
            if now >= deadline {
                return Err(self.abort(format!("timeout: {what}")));
            }
            if let Some((cmd, sent)) = &self.active
                && now - *sent >= keepalive
            {
                let (mode, x, y, speed) = (cmd.mode, cmd.x, cmd.y, cmd.speed);
                let mode = CommandMode::try_from(mode).unwrap_or(CommandMode::Halt);
                self.send(mode, x, y, speed)?;
            }
            let mut next = deadline;
            if let Some((_, at)) = &self.mocap {
                next = next.min(*at + self.config.stale_mocap);
            }
            if let Some((_, at)) = &self.heartbeat {
                next = next.min(*at + self.heartbeat_timeout);
            }
            if let Some((_, sent)) = &self.active {
                next = next.min(*sent + keepalive);
            }
            // Wake at least every 5 ms so a raised cancel flag is seen.
            let timeout = next.saturating_duration_since(now).min(Duration::from_millis(5));
            match self.rx.recv_timeout(timeout) {
                Ok(Event::Cancel(reason)) => return Err(self.abort(format!("cancelled: {reason}"))),
                Ok(e) => self.absorb(e),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => return Err(self.abort("the link's channel closed".into())),
            }
        }
    }

    /// Drains waiting events without blocking and checks the cell's health.
    fn poll(&mut self) -> Result<(), PlantError> {
        while let Ok(e) = self.rx.try_recv() {
            if let Event::Cancel(reason) = e {
                return Err(self.abort(format!("cancelled: {reason}")));
            }
            self.absorb(e);
        }
        self.check_health(Instant::now())
    }

    fn check_health(&mut self, now: Instant) -> Result<(), PlantError> {
        if self.cancel_flag.as_ref().is_some_and(|f| f.load(Ordering::SeqCst)) {
            return Err(self.abort("cancelled: the task was cancelled or its worker stopped".into()));
        }
        let stale = self.config.stale_mocap;
        match &self.mocap {
            Some((_, at)) if now - *at > stale => {
                let ms = (now - *at).as_secs_f64() * 1e3;
                return Err(self.abort(format!(
                    "stale mocap: no sample for {ms:.0} ms (limit {} ms)",
                    stale.as_millis()
                )));
            }
            None => return Err(self.abort("no mocap sample".into())),
            _ => {}
        }
        match &self.heartbeat {
            Some((_, at)) if now - *at > self.heartbeat_timeout => {
                let ms = (now - *at).as_secs_f64() * 1e3;
                let limit = self.heartbeat_timeout.as_millis();
                return Err(self.abort(format!("cell lost: no heartbeat for {ms:.0} ms (limit {limit} ms)")));
            }
            Some((h, _)) if h.status == CellStatus::Fault as i32 => {
                let reason = h.reason.clone();
                return Err(self.abort(format!("cell fault: {reason}")));
            }
            _ => {}
        }
        Ok(())
    }

    fn pose(&self) -> Pose {
        self.mocap
            .as_ref()
            .map(|(m, _)| Pose::new(m.x, m.y, m.theta))
            .unwrap_or_else(|| Pose::new(0.0, 0.0, 0.0))
    }

    fn pusher_at(&self) -> (f64, f64, bool, bool) {
        self.pusher
            .as_ref()
            .map(|p| (p.x, p.y, p.lifted, p.moving))
            .unwrap_or((f64::NAN, f64::NAN, false, false))
    }

    /// Moves to (x, y) with MOVE_TO and waits until the pusher is there.
    fn move_to(&mut self, x: f64, y: f64, speed: f64) -> Result<(), PlantError> {
        let (px, py, _, _) = self.pusher_at();
        let v = speed.min(self.description.max_speed);
        self.send(CommandMode::MoveTo, x, y, v)?;
        let seq = self.seq;
        let dist = ((x - px).powi(2) + (y - py).powi(2)).sqrt();
        let deadline = Instant::now() + Duration::from_secs_f64(dist.min(10.0) / v + 2.0);
        let tol = self.config.arrival_tolerance;
        self.wait_until(
            deadline,
            &format!("the pusher did not reach ({x:.4}, {y:.4})"),
            |l, _| {
                l.pusher.as_ref().is_some_and(|p| {
                    p.last_command_seq >= seq && !p.moving && ((p.x - x).powi(2) + (p.y - y).powi(2)).sqrt() <= tol
                })
            },
        )?;
        self.active = None;
        Ok(())
    }

    /// LIFT or LOWER, waiting for the pusher to report it.
    fn set_lifted(&mut self, lifted: bool) -> Result<(), PlantError> {
        let mode = if lifted { CommandMode::Lift } else { CommandMode::Lower };
        self.send(mode, 0.0, 0.0, 0.0)?;
        let seq = self.seq;
        let deadline = Instant::now() + Duration::from_secs(3);
        self.wait_until(
            deadline,
            &format!("the pusher did not {}", if lifted { "lift" } else { "lower" }),
            |l, _| {
                l.pusher
                    .as_ref()
                    .is_some_and(|p| p.last_command_seq >= seq && p.lifted == lifted && !p.moving)
            },
        )
    }
}

/// A [`CellLink`] as the world of an episode.
pub struct LivePlant<'a> {
    link: &'a mut CellLink,
    object: &'a Object,
}

impl<'a> LivePlant<'a> {
    pub fn new(link: &'a mut CellLink, object: &'a Object) -> LivePlant<'a> {
        LivePlant { link, object }
    }
}

impl Plant for LivePlant<'_> {
    /// The first sample not measured before: the latest one if it is new,
    /// else the next one to arrive (so every decision and every MPC step
    /// works on a fresh sample, e.g. right after a relocation).
    fn measure(&mut self) -> Result<Pose, PlantError> {
        self.link.poll()?;
        let last = self.link.last_measured_seq;
        if self.link.mocap.as_ref().is_some_and(|(m, _)| Some(m.seq) == last) {
            let deadline = Instant::now() + self.link.config.stale_mocap * 2;
            self.link.wait_until(deadline, "no fresh mocap sample", |l, _| {
                l.mocap.as_ref().is_some_and(|(m, _)| Some(m.seq) != last)
            })?;
        }
        self.link.last_measured_seq = self.link.mocap.as_ref().map(|(m, _)| m.seq);
        self.link.pending_latency = self.link.mocap.as_ref().map(|(_, at)| *at);
        self.link.measured_at = Some(Instant::now());
        Ok(self.link.pose())
    }

    fn truth(&self) -> Pose {
        self.link.pose()
    }

    fn pusher(&self) -> nalgebra::Point2<f64> {
        let (x, y, _, _) = self.link.pusher_at();
        nalgebra::Point2::new(x, y)
    }

    fn pusher_radius(&self) -> f64 {
        self.link.description.pusher_radius
    }

    fn relocate(&mut self, approach: &Approach) -> Result<(), PlantError> {
        self.link.pending_latency = None;
        self.relocate_pusher(approach)?;
        // Samples from before the pusher arrived are history: the round's
        // first step waits for one taken after.
        self.link.last_measured_seq = self.link.mocap.as_ref().map(|(m, _)| m.seq);
        Ok(())
    }

    fn push(&mut self, displacement: nalgebra::Vector2<f64>, speed: f64) -> Result<(), PlantError> {
        self.push_step(displacement, speed)
    }

    fn out_of_workspace(&self) -> bool {
        let p = self.link.pose();
        !self
            .link
            .description
            .workspace
            .unwrap_or_default()
            .contains(p.x, p.y, 0.0)
    }
}

impl LivePlant<'_> {
    fn relocate_pusher(&mut self, approach: &Approach) -> Result<(), PlantError> {
        self.link.poll()?;
        let pose = self.link.pose();
        let standoff = approach.target_body + approach.outward_body * self.link.config.standoff;
        let target = pose.to_world(standoff);
        let speed = self.link.description.max_speed;
        let lift = matches!(approach.mode, RelocationMode::Lift { .. }) && self.link.description.can_lift;
        if lift {
            self.link.set_lifted(true)?;
            self.link.move_to(target.x, target.y, speed)?;
            return self.link.set_lifted(false);
        }
        // In the plane: the executor's path, or (first round) one from
        // wherever the pusher is.
        let mut path = approach.path_world.clone();
        if path.len() < 2 || !matches!(approach.mode, RelocationMode::Planar) {
            let r = self.pusher_radius();
            let from = pose.to_body(self.pusher());
            let Some(p) = relocation::plan(self.object.polygon(), r, from, standoff, RelocationMode::Planar) else {
                return Err(self
                    .link
                    .abort("no collision-free planar path to the push point".into()));
            };
            path = p.waypoints.iter().map(|w| pose.to_world(*w)).collect();
        }
        if let Some(last) = path.last_mut() {
            *last = target;
        }
        if self.link.pusher_at().2 {
            self.link.set_lifted(false)?;
        }
        for w in path.iter().skip(1) {
            self.link.move_to(w.x, w.y, speed)?;
        }
        Ok(())
    }

    fn push_step(&mut self, displacement: nalgebra::Vector2<f64>, speed: f64) -> Result<(), PlantError> {
        let v = speed.min(self.link.description.max_speed);
        let (px, py, _, _) = self.link.pusher_at();
        let len = displacement.norm();
        let start = Instant::now();
        if len > 1e-7 {
            self.link
                .send(CommandMode::PushStep, px + displacement.x, py + displacement.y, v)?;
        }
        let done_at = start + Duration::from_secs_f64(len / v);
        let half_period = Duration::from_secs_f64(0.5 / self.link.description.mocap_rate_hz.max(1.0));
        let deadline = done_at + Duration::from_secs(2);
        // The next step is solved on the first sample measured after the
        // move (one arriving within half a mocap period of its end counts:
        // the pusher then has less than v / (2 rate) to go), at once.
        self.link
            .wait_until(deadline, "no mocap sample after a push step", |l, _| {
                l.mocap.as_ref().is_some_and(|(_, at)| *at + half_period >= done_at)
            })?;
        self.link.active = None;
        Ok(())
    }
}

/// A live episode and what was measured about the link.
#[derive(Debug, Clone)]
pub struct LiveEpisode {
    pub episode: Episode,
    pub cell: CellDescription,
    pub latency: LatencyStats,
    /// Every latency sample (sample arrival → command published).
    pub latencies: Vec<Duration>,
    /// [`CellLink::latency_parts`] of this episode.
    pub latency_parts: Vec<[Duration; 3]>,
}

/// The executor settings for a cell: relocation by lifting if it can lift,
/// else in the plane; the pusher no faster than the cell allows.
pub fn exec_config_for(mut config: ExecConfig, cell: &CellDescription) -> ExecConfig {
    config.relocation = if cell.can_lift {
        match config.relocation {
            RelocationMode::Lift { height } => RelocationMode::Lift { height },
            RelocationMode::Planar => RelocationMode::Lift { height: 0.03 },
        }
    } else {
        RelocationMode::Planar
    };
    config.pusher_speed = config.pusher_speed.min(cell.max_speed);
    config
}

/// Runs one live episode on an open link: from wherever the object is to
/// `goal`. The pusher is halted at the end, whatever happened. A link can
/// run many episodes, one after another.
pub fn run_live_episode(
    link: &mut CellLink,
    object: &Object,
    goal: Pose,
    selector: &mut dyn Selector,
    config: ExecConfig,
) -> Result<LiveEpisode, LiveError> {
    let cell = link.description().clone();
    if (object.pusher_radius() - cell.pusher_radius).abs() > 1e-3 {
        return Err(LiveError::Cell {
            cell: cell.cell_id.clone(),
            message: format!(
                "its pusher radius {} m differs from the object's {} m; register the object with the cell's pusher radius",
                cell.pusher_radius,
                object.pusher_radius()
            ),
        });
    }
    let exec = Executor::new(object.clone(), exec_config_for(config, &cell))?;
    let first_latency = link.latencies.len();
    let plant = LivePlant::new(link, object);
    let mut run = exec.start_with(plant, goal, true)?;
    let result = loop {
        if run.end().is_some() {
            break Ok(());
        }
        let state = run.decision_state(exec.object());
        match selector.select(&state, &exec) {
            Ok(id) => {
                if let Err(e) = exec.step(&mut run, id) {
                    break Err(e);
                }
            }
            Err(e) => break Err(e),
        }
    };
    let (episode, plant) = exec.finish_into(run);
    let link = plant.link;
    link.halt();
    result?;
    let latencies = link.latencies()[first_latency..].to_vec();
    let latency_parts = link.latency_parts()[first_latency..].to_vec();
    Ok(LiveEpisode {
        episode,
        cell,
        latency: LatencyStats::of(&latencies),
        latencies,
        latency_parts,
    })
}
