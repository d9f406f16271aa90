//! A cell's physics thread: starting it (its publishers, subscribers and
//! thread), then stepping the world in pace with the wall clock, taking in
//! commands, resets and claims, and publishing on schedule.

use super::config::check_placement;
use super::{CellSnapshot, KILL, MAX_LAG_S, RUN, Request, STOP, Shared, SimCellConfig, SimCellHandle};
use crate::error::SimError;
use crate::logic::{CellLogic, ClaimVerdict, Verdict};
use crate::mocap::MocapModel;
use crate::msg::{
    CellClaim, CellDescription, CellReset, CellStatus, Contact, HaltCause, Heartbeat, PusherCommand, PusherState,
};
use crate::physics::World;
use prost::Message;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};
use switchpush_cell::{CellKeys, ZenohOptions};
use zenoh::Wait;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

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
