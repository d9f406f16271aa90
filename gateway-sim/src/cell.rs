//! A simulated cell on zenoh: the physics thread, its publications and
//! subscriptions, and the handle that controls it.

use crate::error::SimError;
use crate::logic::{CellLogic, ClaimVerdict, Quirks, Verdict};
use crate::mocap::{MocapConfig, MocapModel};
use crate::msg::{
    CellClaim, CellDescription, CellReset, CellStatus, Contact, HaltCause, Heartbeat, ProtocolVersion, PusherCommand,
    PusherState, Workspace,
};
use crate::physics::{PhysicsConfig, World};
use prost::Message;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use switchpush_cell::{Bounds, CellKeys, ZenohOptions};
use switchpush_core::{Object, Pose};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

/// How far the simulation may fall behind the wall clock (s) before it
/// gives up catching up and re-anchors (counted in `overruns`).
pub const MAX_LAG_S: f64 = 0.2;

/// How long a claim on a simulated cell lasts unless renewed (s).
pub const DEFAULT_CLAIM_TTL_S: f64 = 2.0;

/// Where a pusher waits clear of an object at `start`: the workspace
/// corner farthest from it, inset by the pusher radius and 5 mm.
pub fn park_position(w: &Workspace, pusher_radius: f64, start: [f64; 3]) -> [f64; 2] {
    let m = pusher_radius + 0.005;
    let corners = [
        [w.x_min + m, w.y_min + m],
        [w.x_max - m, w.y_min + m],
        [w.x_max - m, w.y_max - m],
        [w.x_min + m, w.y_max - m],
    ];
    let d = |c: &[f64; 2]| (c[0] - start[0]).hypot(c[1] - start[1]);
    corners
        .into_iter()
        .fold(corners[0], |best, c| if d(&c) > d(&best) { c } else { best })
}

/// Everything a simulated cell is.
#[derive(Debug, Clone)]
pub struct SimCellConfig {
    /// The cell id of the key expressions (`[A-Za-z0-9_-]{1,64}`).
    pub cell_id: String,
    /// The object on the table (its geometry only).
    pub object: Object,
    /// Where the object starts, at rest: (x, y, θ) of {B} in {W}.
    pub start: [f64; 3],
    /// Where the pusher centre starts; None: the workspace corner farthest
    /// from the object.
    pub pusher_start: Option<[f64; 2]>,
    /// Whether the pusher starts lifted (only if `can_lift`).
    pub pusher_lifted: bool,
    /// Whether the pusher can lift (false: a planar cell).
    pub can_lift: bool,
    /// Where the pusher centre may go. Default [−0.3, 0.3]² m.
    pub workspace: Workspace,
    /// Fastest pusher speed (m/s). Default 0.1.
    pub max_speed: f64,
    /// Self-halt after this long without a command while moving (s). Default 0.3.
    pub command_timeout_s: f64,
    /// Heartbeat period (s). Default 0.02.
    pub heartbeat_period_s: f64,
    /// Description period (s), at most 1. Default 1.
    pub description_period_s: f64,
    /// Exclusive control (revision 3): how long a claim lasts unless
    /// renewed (s). Default 2; 0: no claims (a revision 2 cell).
    pub claim_ttl_s: f64,
    pub mocap: MocapConfig,
    pub physics: PhysicsConfig,
    /// Deliberate protocol violations, for testing conformance checkers.
    /// All off by default.
    pub quirks: Quirks,
}

impl SimCellConfig {
    /// Defaults for `object` starting at `start` in cell `cell_id`.
    pub fn new(cell_id: &str, object: Object, start: [f64; 3]) -> SimCellConfig {
        SimCellConfig {
            cell_id: cell_id.to_string(),
            object,
            start,
            pusher_start: None,
            pusher_lifted: false,
            can_lift: true,
            workspace: Workspace {
                x_min: -0.3,
                x_max: 0.3,
                y_min: -0.3,
                y_max: 0.3,
            },
            max_speed: 0.1,
            command_timeout_s: 0.3,
            heartbeat_period_s: 0.02,
            description_period_s: 1.0,
            claim_ttl_s: DEFAULT_CLAIM_TTL_S,
            mocap: MocapConfig::default(),
            physics: PhysicsConfig::default(),
            quirks: Quirks::default(),
        }
    }

    /// What the cell publishes on its description key.
    pub fn description(&self) -> CellDescription {
        CellDescription {
            protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
            cell_id: self.cell_id.clone(),
            workspace: Some(self.workspace),
            pusher_radius: self.physics.pusher_radius,
            can_lift: self.can_lift,
            mocap_rate_hz: self.mocap.rate_hz,
            max_speed: self.max_speed,
            command_timeout_s: self.command_timeout_s,
            object: self.object.name().to_string(),
            simulated: true,
            heartbeat_period_s: self.heartbeat_period_s,
            claim_ttl_s: self.claim_ttl_s,
        }
    }

    /// The pusher's starting centre: the configured one, or the inset
    /// workspace corner farthest from the object.
    pub fn pusher_start_xy(&self) -> [f64; 2] {
        if let Some(p) = self.pusher_start {
            return p;
        }
        park_position(&self.workspace, self.physics.pusher_radius, self.start)
    }

    /// Checks every setting; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        switchpush_cell::keys::validate_cell_id(&self.cell_id)?;
        self.physics.validate()?;
        self.mocap.validate()?;
        let in_range = |f: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v > lo && v <= hi {
                Ok(())
            } else {
                Err(SimError::config(f, format!("must be in ({lo}, {hi}], got {v}")))
            }
        };
        in_range("max_speed", self.max_speed, 0.0, 2.0)?;
        in_range("command_timeout_s", self.command_timeout_s, 0.0, 60.0)?;
        in_range("heartbeat_period_s", self.heartbeat_period_s, 0.0, 1.0)?;
        in_range("description_period_s", self.description_period_s, 0.0, 1.0)?;
        if !(self.claim_ttl_s == 0.0
            || (self.claim_ttl_s.is_finite() && self.claim_ttl_s >= 0.1 && self.claim_ttl_s <= 600.0))
        {
            return Err(SimError::config(
                "claim_ttl_s",
                format!("must be 0 (no claims) or in [0.1, 600] s, got {}", self.claim_ttl_s),
            ));
        }
        if self.mocap.rate_hz * self.physics.dt > 1.0 + 1e-9 {
            return Err(SimError::config(
                "mocap.rate_hz",
                format!(
                    "{} Hz is faster than the physics ({} Hz)",
                    self.mocap.rate_hz,
                    1.0 / self.physics.dt
                ),
            ));
        }
        self.description().validate_fields()?;
        if self.pusher_lifted && !self.can_lift {
            return Err(SimError::config(
                "pusher_lifted",
                "a cell that cannot lift cannot start lifted",
            ));
        }
        check_placement(self, self.start, self.pusher_start_xy(), self.pusher_lifted)
            .map_err(|(f, m)| SimError::config(f, m))
    }
}

trait ValidateFields {
    fn validate_fields(&self) -> Result<(), SimError>;
}

impl ValidateFields for CellDescription {
    fn validate_fields(&self) -> Result<(), SimError> {
        use switchpush_cell::Validate;
        self.validate().map_err(SimError::from)
    }
}

/// Checks an object pose and a pusher position: both inside the
/// workspace, and a lowered pusher clear of the object.
fn check_placement(
    c: &SimCellConfig,
    pose: [f64; 3],
    pusher: [f64; 2],
    lifted: bool,
) -> Result<(), (&'static str, String)> {
    let w = c.workspace;
    if !pose.iter().chain(pusher.iter()).all(|v| v.is_finite()) {
        return Err(("start", "object pose and pusher position must be finite".into()));
    }
    if !w.contains(pose[0], pose[1], 0.0) {
        return Err((
            "start",
            format!(
                "the object's origin ({:.4}, {:.4}) is outside the workspace",
                pose[0], pose[1]
            ),
        ));
    }
    if !w.contains(pusher[0], pusher[1], 0.0) {
        return Err((
            "pusher_start",
            format!(
                "the pusher ({:.4}, {:.4}) is outside the workspace",
                pusher[0], pusher[1]
            ),
        ));
    }
    if !lifted {
        let p = Pose::new(pose[0], pose[1], pose[2]).to_body(nalgebra::Point2::new(pusher[0], pusher[1]));
        let poly = c.object.polygon();
        if poly.contains(p) || poly.boundary_distance(p) < c.physics.pusher_radius {
            return Err((
                "pusher_start",
                format!(
                    "the lowered pusher at ({:.4}, {:.4}) overlaps the object",
                    pusher[0], pusher[1]
                ),
            ));
        }
    }
    Ok(())
}

/// What a cell is doing, as its physics thread last saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct CellSnapshot {
    /// Simulated time (s), the cell's clock and the stamps' time base.
    pub time: f64,
    /// The object's true pose (x, y, θ), without mocap noise or latency.
    pub object: [f64; 3],
    /// The pusher's centre (x, y, z) in {W}.
    pub pusher: [f64; 3],
    pub lifted: bool,
    pub moving: bool,
    pub touching: bool,
    pub status: CellStatus,
    pub reason: String,
    pub last_command_seq: u64,
    /// The controller holding the claim (revision 3), if any.
    pub claimed_by: Option<String>,
    /// Physics steps taken.
    pub steps: u64,
    /// Times the physics fell more than [`MAX_LAG_S`] behind the wall clock.
    pub overruns: u64,
    /// Mean wall time of one physics step (µs).
    pub mean_step_us: f64,
    pub commands_accepted: u64,
    pub commands_ignored: u64,
    pub commands_rejected: u64,
    /// Commands refused because another controller held the claim.
    pub commands_refused: u64,
    /// Claims granted (new or renewed), refused, released.
    pub claims_granted: u64,
    pub claims_refused: u64,
    pub claims_released: u64,
    /// Payloads that did not decode (commands or resets), dropped.
    pub payloads_dropped: u64,
    pub resets: u64,
    /// Resets refused (bad placement), reported in the heartbeat.
    pub resets_rejected: u64,
    /// Publications zenoh refused.
    pub publish_failures: u64,
    pub mocap_measured: u64,
    pub mocap_dropped: u64,
    /// Whether the physics thread is still running.
    pub running: bool,
}

/// Requests from the handle to the physics thread.
enum Request {
    Reset(CellReset),
    Fault(Option<String>),
}

const RUN: u8 = 0;
const STOP: u8 = 1;
const KILL: u8 = 2;

struct Shared {
    state: AtomicU8,
    mocap_paused: AtomicBool,
    heartbeat_paused: AtomicBool,
    snapshot: Mutex<CellSnapshot>,
}

/// Starts simulated cells.
pub struct SimCell;

impl SimCell {
    /// Starts a cell on an open zenoh session (which may be shared by many
    /// cells). Declares its publishers and subscribers, then runs the
    /// physics on its own thread. Uses zenoh's synchronous API: call it
    /// from a plain thread or a multi-threaded tokio runtime, not from a
    /// current-thread runtime.
    pub fn start(config: SimCellConfig, session: zenoh::Session) -> Result<SimCellHandle, SimError> {
        Self::start_inner(config, session, false)
    }

    /// Opens a session with `zenoh` (peer mode, only the given endpoints)
    /// and starts a cell on it; the cell closes the session when it stops.
    pub fn start_with(config: SimCellConfig, zenoh: &ZenohOptions) -> Result<SimCellHandle, SimError> {
        config.validate()?;
        let session = zenoh::open(zenoh.to_config()?).wait().map_err(SimError::zenoh)?;
        Self::start_inner(config, session, true)
    }

    fn start_inner(config: SimCellConfig, session: zenoh::Session, owned: bool) -> Result<SimCellHandle, SimError> {
        config.validate()?;
        let keys = CellKeys::new(&config.cell_id)?;
        let pusher = config.pusher_start_xy();
        let world = World::new(
            &config.object,
            &config.physics,
            config.start,
            pusher,
            config.pusher_lifted,
        )?;
        let publisher = |key: &str| -> Result<Publisher<'static>, SimError> {
            session
                .declare_publisher(key.to_string())
                .encoding(Encoding::APPLICATION_PROTOBUF)
                .express(true)
                .wait()
                .map_err(SimError::zenoh)
        };
        let subscriber = |key: &str| -> Result<Subscriber<FifoChannelHandler<Sample>>, SimError> {
            session
                .declare_subscriber(key.to_string())
                .wait()
                .map_err(SimError::zenoh)
        };
        let io = Io {
            description: publisher(&keys.description)?,
            heartbeat: publisher(&keys.heartbeat)?,
            mocap: publisher(&keys.mocap)?,
            pusher_state: publisher(&keys.pusher_state)?,
            commands: subscriber(&keys.command)?,
            resets: subscriber(&keys.reset)?,
            claims: if config.claim_ttl_s > 0.0 {
                Some(subscriber(&keys.claim)?)
            } else {
                None
            },
        };
        let description = config.description();
        let logic = CellLogic::new(
            &description,
            config.physics.lowered_z(),
            config.physics.lifted_z(),
            config.physics.lift_speed,
        )
        .with_quirks(config.quirks);
        let snapshot = CellSnapshot {
            time: 0.0,
            object: world.object_pose(),
            pusher: world.pusher_position(),
            lifted: config.pusher_lifted,
            moving: false,
            touching: false,
            status: CellStatus::Ready,
            reason: String::new(),
            last_command_seq: 0,
            claimed_by: None,
            steps: 0,
            overruns: 0,
            mean_step_us: 0.0,
            commands_accepted: 0,
            commands_ignored: 0,
            commands_rejected: 0,
            commands_refused: 0,
            claims_granted: 0,
            claims_refused: 0,
            claims_released: 0,
            payloads_dropped: 0,
            resets: 0,
            resets_rejected: 0,
            publish_failures: 0,
            mocap_measured: 0,
            mocap_dropped: 0,
            running: true,
        };
        let shared = Arc::new(Shared {
            state: AtomicU8::new(RUN),
            mocap_paused: AtomicBool::new(false),
            heartbeat_paused: AtomicBool::new(false),
            snapshot: Mutex::new(snapshot.clone()),
        });
        let (requests, inbox) = mpsc::channel();
        let mut runner = Runner {
            mocap: MocapModel::new(&config.mocap),
            config,
            description: description.clone(),
            world,
            logic,
            io,
            shared: shared.clone(),
            inbox,
            snapshot,
            heartbeat_seq: 0,
            pusher_seq: 0,
            last_pusher_state: f64::NEG_INFINITY,
            step_time_total: Duration::ZERO,
            session: owned.then(|| session.clone()),
        };
        let thread = std::thread::Builder::new()
            .name(format!("cell-sim-{}", keys.cell_id))
            .spawn(move || runner.run())
            .map_err(|e| SimError::Thread(e.to_string()))?;
        Ok(SimCellHandle {
            shared,
            thread: Some(thread),
            keys,
            description,
            requests,
        })
    }
}

/// A running simulated cell. Dropping it stops the cell ([`Self::stop`]).
pub struct SimCellHandle {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    keys: CellKeys,
    description: CellDescription,
    requests: mpsc::Sender<Request>,
}

impl SimCellHandle {
    /// The description the cell publishes.
    pub fn description(&self) -> &CellDescription {
        &self.description
    }

    /// The cell's key expressions.
    pub fn keys(&self) -> &CellKeys {
        &self.keys
    }

    /// The latest state of the simulation.
    pub fn snapshot(&self) -> CellSnapshot {
        self.shared
            .snapshot
            .lock()
            .map(|s| s.clone())
            .unwrap_or_else(|e| e.into_inner().clone())
    }

    /// The object's true pose (x, y, θ) of {B} in {W}, for tests.
    pub fn true_pose(&self) -> [f64; 3] {
        self.snapshot().object
    }

    /// Whether the physics thread still runs.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Polls the snapshot (every 2 ms) until `pred` holds or `timeout`
    /// passes.
    pub fn wait_for(&self, timeout: Duration, pred: impl Fn(&CellSnapshot) -> bool) -> Option<CellSnapshot> {
        let end = Instant::now() + timeout;
        loop {
            let s = self.snapshot();
            if pred(&s) {
                return Some(s);
            }
            if Instant::now() >= end || !self.is_running() {
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Applies a reset directly (as if received on the sim/reset key).
    pub fn reset(&self, reset: CellReset) -> Result<(), SimError> {
        self.request(Request::Reset(reset))
    }

    /// Fault injection: `Some(reason)` puts the cell in FAULT (it stops,
    /// its heartbeat reports FAULT with `reason`, it rejects every motion
    /// command); `None` clears the fault (the cell is then HALTED). A
    /// reset also clears it.
    pub fn set_fault(&self, fault: Option<String>) -> Result<(), SimError> {
        self.request(Request::Fault(fault))
    }

    /// Fault injection: stops (or resumes) publishing mocap samples, as
    /// when tracking is lost; measurements go on, so seq numbers jump.
    pub fn set_mocap_paused(&self, paused: bool) {
        self.shared.mocap_paused.store(paused, Ordering::SeqCst);
    }

    /// Fault injection: stops (or resumes) publishing heartbeats, all else
    /// going on.
    pub fn set_heartbeat_paused(&self, paused: bool) {
        self.shared.heartbeat_paused.store(paused, Ordering::SeqCst);
    }

    fn request(&self, r: Request) -> Result<(), SimError> {
        self.requests
            .send(r)
            .map_err(|_| SimError::Thread("the cell is not running".into()))
    }

    /// Stops the cell gracefully: halts the pusher, publishes a last
    /// heartbeat (HALTED, "cell stopped") and undeclares everything.
    pub fn stop(mut self) -> Result<(), SimError> {
        self.shutdown(STOP)
    }

    /// Stops the cell abruptly, like a killed process: nothing more is
    /// published, not even a last heartbeat.
    pub fn kill(mut self) {
        let _ = self.shutdown(KILL);
    }

    fn shutdown(&mut self, how: u8) -> Result<(), SimError> {
        let _ = self
            .shared
            .state
            .compare_exchange(RUN, how, Ordering::SeqCst, Ordering::SeqCst);
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| SimError::Thread("the physics thread panicked".into())),
            None => Ok(()),
        }
    }
}

impl Drop for SimCellHandle {
    fn drop(&mut self) {
        let _ = self.shutdown(STOP);
    }
}

struct Io {
    description: Publisher<'static>,
    heartbeat: Publisher<'static>,
    mocap: Publisher<'static>,
    pusher_state: Publisher<'static>,
    commands: Subscriber<FifoChannelHandler<Sample>>,
    resets: Subscriber<FifoChannelHandler<Sample>>,
    /// Revision 3: claims (only when the cell has them).
    claims: Option<Subscriber<FifoChannelHandler<Sample>>>,
}

struct Runner {
    config: SimCellConfig,
    description: CellDescription,
    world: World,
    logic: CellLogic,
    mocap: MocapModel,
    io: Io,
    shared: Arc<Shared>,
    inbox: mpsc::Receiver<Request>,
    snapshot: CellSnapshot,
    heartbeat_seq: u64,
    pusher_seq: u64,
    last_pusher_state: f64,
    step_time_total: Duration,
    session: Option<zenoh::Session>,
}

/// Publishes one message; failures are counted and logged (the first and
/// then one in a thousand), never fatal.
fn put(publisher: &Publisher<'static>, m: &impl Message, failures: &mut u64) {
    if let Err(e) = publisher.put(m.encode_to_vec()).wait() {
        *failures += 1;
        if *failures % 1000 == 1 {
            tracing::warn!(key = %publisher.key_expr(), failures = *failures, "publish failed: {e}");
        }
    }
}

impl Runner {
    fn run(&mut self) {
        let dt = self.config.physics.dt;
        let hb_period = self.config.heartbeat_period_s;
        let mocap_period = 1.0 / self.config.mocap.rate_hz;
        let desc_period = self.config.description_period_s;
        put(
            &self.io.description,
            &self.description,
            &mut self.snapshot.publish_failures,
        );
        self.publish_heartbeat();
        self.publish_pusher_state();
        let (mut next_hb, mut next_mocap, mut next_desc) = (hb_period, 0.0, desc_period);
        let mut wall0 = Instant::now();
        let mut sim0 = 0.0;
        loop {
            match self.shared.state.load(Ordering::SeqCst) {
                RUN => {}
                KILL => break,
                _ => {
                    self.logic.halt("cell stopped".into());
                    self.publish_heartbeat();
                    self.publish_pusher_state();
                    break;
                }
            }
            let mut target = sim0 + wall0.elapsed().as_secs_f64();
            if target - self.world.time() > MAX_LAG_S {
                self.snapshot.overruns += 1;
                wall0 = Instant::now();
                sim0 = self.world.time();
                target = sim0 + dt;
            }
            while self.world.time() + dt <= target + 1e-9 {
                self.step();
                let t = self.world.time();
                let half = dt / 2.0;
                if t >= next_mocap - half {
                    next_mocap += mocap_period;
                    self.mocap.measure(self.world.object_pose(), t);
                    self.publish_pusher_state();
                }
                while let Some(s) = self.mocap.pop_due(t) {
                    if !self.shared.mocap_paused.load(Ordering::Relaxed) {
                        put(&self.io.mocap, &s, &mut self.snapshot.publish_failures);
                    }
                }
                if t - self.last_pusher_state >= hb_period - half {
                    self.publish_pusher_state();
                }
                if t >= next_hb - half {
                    next_hb += hb_period;
                    self.publish_heartbeat();
                }
                if t >= next_desc - half {
                    next_desc += desc_period;
                    put(
                        &self.io.description,
                        &self.description,
                        &mut self.snapshot.publish_failures,
                    );
                }
                if self.shared.state.load(Ordering::Relaxed) != RUN {
                    break;
                }
            }
            self.update_snapshot();
            let next_due = Duration::from_secs_f64((self.world.time() + dt - sim0).max(0.0));
            let elapsed = wall0.elapsed();
            if next_due > elapsed {
                std::thread::sleep(next_due - elapsed);
            }
        }
        self.snapshot.running = false;
        self.update_snapshot();
        if let Some(s) = self.session.take()
            && self.shared.state.load(Ordering::SeqCst) == STOP
        {
            let _ = s.close().wait();
        }
    }

    /// One physics step with the commands and resets received before it.
    fn step(&mut self) {
        let now = self.world.time();
        while let Ok(r) = self.inbox.try_recv() {
            match r {
                Request::Reset(r) => self.apply_reset(&r),
                Request::Fault(f) => self.logic.set_fault(f),
            }
        }
        while let Ok(Some(sample)) = self.io.resets.try_recv() {
            match switchpush_cell::decode::<CellReset>(&sample.payload().to_bytes()) {
                Ok(r) => self.apply_reset(&r),
                Err(e) => {
                    self.snapshot.payloads_dropped += 1;
                    tracing::warn!(cell = %self.config.cell_id, "dropped a reset: {e}");
                }
            }
        }
        while let Some(Ok(Some(sample))) = self.io.claims.as_ref().map(|c| c.try_recv()) {
            match switchpush_cell::decode::<CellClaim>(&sample.payload().to_bytes()) {
                Ok(c) => match self.logic.on_claim(&c, now) {
                    ClaimVerdict::Granted => self.snapshot.claims_granted += 1,
                    ClaimVerdict::Released => self.snapshot.claims_released += 1,
                    ClaimVerdict::Ignored => {}
                    ClaimVerdict::Refused(reason) => {
                        self.snapshot.claims_refused += 1;
                        tracing::info!(cell = %self.config.cell_id, controller = %c.controller, "refused a claim: {reason}");
                    }
                },
                Err(e) => {
                    self.snapshot.payloads_dropped += 1;
                    tracing::warn!(cell = %self.config.cell_id, "dropped a claim: {e}");
                }
            }
        }
        while let Ok(Some(sample)) = self.io.commands.try_recv() {
            match PusherCommand::decode(&*sample.payload().to_bytes()) {
                Ok(cmd) => match (
                    self.logic.moving(),
                    self.logic.on_command(&cmd, now, self.world.pusher_position()),
                ) {
                    (was_moving, Verdict::Accepted) => {
                        self.snapshot.commands_accepted += 1;
                        self.world.command_accepted(&cmd, was_moving);
                    }
                    (_, Verdict::Ignored) => self.snapshot.commands_ignored += 1,
                    (_, Verdict::Rejected(reason)) => {
                        self.snapshot.commands_rejected += 1;
                        tracing::info!(cell = %self.config.cell_id, seq = cmd.seq, "rejected a command: {reason}");
                    }
                    (_, Verdict::Refused(reason)) => {
                        self.snapshot.commands_refused += 1;
                        tracing::info!(cell = %self.config.cell_id, seq = cmd.seq, "refused a command: {reason}");
                    }
                },
                Err(e) => {
                    self.snapshot.payloads_dropped += 1;
                    tracing::warn!(cell = %self.config.cell_id, "dropped a command that does not decode: {e}");
                }
            }
        }
        self.logic.tick(now);
        let t0 = Instant::now();
        // The logic moves the pusher's reference; the pusher follows it
        // (exactly, or lagging through a PD drive) and the logic's
        // completion waits for the actual pusher.
        self.world.step_with(&mut self.logic);
        self.step_time_total += t0.elapsed();
    }

    fn apply_reset(&mut self, r: &CellReset) {
        let pose = [r.x, r.y, r.theta];
        let pusher = [r.pusher_x, r.pusher_y];
        let checked = if r.lifted && !self.config.can_lift {
            Err(("CellReset.lifted", "this cell cannot lift".to_string()))
        } else {
            check_placement(&self.config, pose, pusher, r.lifted).map_err(|(f, m)| {
                (
                    if f == "start" {
                        "CellReset.x/y"
                    } else {
                        "CellReset.pusher_x/pusher_y"
                    },
                    m,
                )
            })
        };
        if let Err((field, message)) = checked {
            self.snapshot.resets_rejected += 1;
            self.logic
                .halt_with(HaltCause::ResetRejected, format!("reset rejected: {field}: {message}"));
            return;
        }
        let ph = &self.config.physics;
        let z = if r.lifted { ph.lifted_z() } else { ph.lowered_z() };
        self.world.reset(pose, [pusher[0], pusher[1], z]);
        self.logic.reset();
        self.mocap.reseed(r.seed);
        self.snapshot.resets += 1;
    }

    fn publish_heartbeat(&mut self) {
        if self.shared.heartbeat_paused.load(Ordering::Relaxed) && self.shared.state.load(Ordering::Relaxed) == RUN {
            return;
        }
        let t = self.world.time();
        // The slow_heartbeat quirk: only every 4th scheduled heartbeat.
        let scheduled = (t / self.config.heartbeat_period_s).round() as u64;
        if self.config.quirks.slow_heartbeat
            && !scheduled.is_multiple_of(4)
            && self.shared.state.load(Ordering::Relaxed) == RUN
        {
            return;
        }
        self.heartbeat_seq += 1;
        let r = self.logic.report(self.world.pusher_position()[2]);
        let hb = Heartbeat {
            cell_id: self.config.cell_id.clone(),
            seq: self.heartbeat_seq,
            stamp: t,
            status: r.status as i32,
            reason: r.reason,
            halt_cause: r.halt_cause as i32,
            rejected_seq: r.rejected_seq,
            claimed_by: r.claimed_by,
            claim_remaining_s: r.claim_remaining_s,
            refused_controller: r.refused.controller,
            refused_seq: r.refused.seq,
            refused_reason: r.refused.reason,
        };
        put(&self.io.heartbeat, &hb, &mut self.snapshot.publish_failures);
    }

    fn publish_pusher_state(&mut self) {
        self.pusher_seq += 1;
        let p = self.world.pusher_position();
        let touching = self.world.pusher_touching();
        let r = self.logic.report(p[2]);
        let s = PusherState {
            seq: self.pusher_seq,
            stamp: self.world.time(),
            x: p[0],
            y: p[1],
            lifted: r.lifted,
            contact: if touching { Contact::Touching } else { Contact::None } as i32,
            last_command_seq: r.last_command_seq,
            moving: r.moving,
            height: r.height as i32,
            status: r.status as i32,
            halt_cause: r.halt_cause as i32,
            rejected_seq: r.rejected_seq,
        };
        self.last_pusher_state = s.stamp;
        put(&self.io.pusher_state, &s, &mut self.snapshot.publish_failures);
    }

    fn update_snapshot(&mut self) {
        let s = &mut self.snapshot;
        let p = self.world.pusher_position();
        s.time = self.world.time();
        s.object = self.world.object_pose();
        s.pusher = p;
        s.lifted = self.logic.is_lifted(p[2]);
        s.moving = self.logic.moving();
        s.touching = self.world.pusher_touching();
        s.status = self.logic.status();
        s.reason = self.logic.reason().to_string();
        s.last_command_seq = self.logic.last_command_seq();
        s.claimed_by = self.logic.claim().map(|(w, _)| w.to_string());
        s.steps = self.world.steps();
        s.mean_step_us = if s.steps == 0 {
            0.0
        } else {
            self.step_time_total.as_secs_f64() * 1e6 / s.steps as f64
        };
        s.mocap_measured = self.mocap.measured();
        s.mocap_dropped = self.mocap.dropped();
        if let Ok(mut shared) = self.shared.snapshot.lock() {
            shared.clone_from(s);
        }
    }
}
