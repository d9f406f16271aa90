//! Live episodes on a lab cell over zenoh: the controller side of
//! docs/cell-protocol.md (revision 2).
//!
//! - [`link`]: a [`CellLink`] subscribes to one cell's description,
//!   heartbeat, mocap and pusher state, publishes its pusher commands, and
//!   owns every wait: keepalives, holds on paused mocap or heartbeats, and
//!   the cell's word on each command (completion, its own timeout, a
//!   rejection).
//! - [`plant`]: a [`LivePlant`] makes the link a core
//!   [`Plant`](switchpush_core::plant::Plant), so core's [`Executor`] runs
//!   the same rounds on the cell as in simulation: feasible points only,
//!   relocation as LIFT / MOVE_TO / LOWER (or planar MOVE_TOs) to a
//!   clearance and a slow approach, one PUSH_STEP per MPC step, and success
//!   judged on a settled estimate with the pusher halted and clear.
//!
//! Timing: an MPC step k asks for a pusher displacement u_k (≤ 0.01 m per
//! axis, paper Table 3). The link sends PUSH_STEP to p_k + u_k (p_k: the
//! pusher position the cell last reported) at v = min(configured speed,
//! max_speed), waits until the cell reports it complete — a lagging pusher
//! takes longer than |u_k|/v, and the controller does not assume otherwise
//! — and solves step k + 1 on the first sample that arrived after that
//! report.
//!
//! Safety, whatever the planner says: every motion command's target is
//! checked inside the workspace (which bounds the pusher centre) and its
//! speed clamped to the limit before it is published; one that fails is
//! never published, and the link halts and aborts instead. Mocap or
//! heartbeats paused past their hold limit halt the pusher until they come
//! back (recovered); past the lost limit, a FAULT, a rejection, a halt we
//! did not ask for, or a cancel abort, with the reason in the episode.
//!
//! The link runs on one OS thread and blocks; zenoh's callbacks feed it
//! through a channel, stamped with their arrival time, which is what the
//! latency figures (sample arrival → command published) are measured from.

pub mod link;
pub mod plant;

pub use link::{CancelHandle, CellLink};
pub use plant::LivePlant;

use std::time::Duration;
use switchpush_cell::CellError;
use switchpush_cell::msg::CellDescription;
use switchpush_core::executor::{Episode, EpisodeEnd, ExecConfig, ExecError, Executor, Selector};
use switchpush_core::geometry::Pose;
use switchpush_core::learn::ddpg::{self, DdpgPolicy};
use switchpush_core::object::Object;
use switchpush_core::relocation::RelocationMode;
use thiserror::Error;

/// Settings of the live executor.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Hold (halt the motion in force) when no mocap sample has arrived for
    /// this long (default 100 ms); resume when samples are back.
    pub stale_mocap: Duration,
    /// Abort when no mocap sample has arrived for this long (default 1 s).
    pub mocap_lost: Duration,
    /// Hold when no heartbeat has arrived for this long (default 150 ms,
    /// and never less than three of the cell's heartbeat periods).
    pub heartbeat_timeout: Duration,
    /// Abort when no heartbeat has arrived for this long (default 1 s).
    pub heartbeat_lost: Duration,
    /// How long to wait for the cell's description, first heartbeat, first
    /// mocap sample and pusher state (default 3 s).
    pub connect_timeout: Duration,
    /// Speed of the approach that closes the clearance, and of the retreat
    /// before settling (m/s; default 0.02).
    pub approach_speed: f64,
    /// Interruptions (holds, the cell's own command timeout) recovered
    /// from in a row before the episode aborts (default 3).
    pub max_recoveries: usize,
    /// The object is at rest when the two halves of the settle window agree
    /// within this (m; default 0.001) ...
    pub settle_position: f64,
    /// ... and this (rad; default 0.01).
    pub settle_angle: f64,
    /// Longest wait for the object to come to rest (default 2 s).
    pub settle_timeout: Duration,
    /// Mocap samples below this quality are ignored.
    pub min_quality: f64,
    /// Our name in the commands' `controller` field.
    pub controller: String,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            stale_mocap: Duration::from_millis(100),
            mocap_lost: Duration::from_secs(1),
            heartbeat_timeout: Duration::from_millis(150),
            heartbeat_lost: Duration::from_secs(1),
            connect_timeout: Duration::from_secs(3),
            approach_speed: 0.02,
            max_recoveries: 3,
            settle_position: 0.001,
            settle_angle: 0.01,
            settle_timeout: Duration::from_secs(2),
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
    /// Interruptions the episode recovered from (holds, the cell's own
    /// command timeout), each with its reason.
    pub recoveries: Vec<String>,
}

/// The executor settings for a cell: a cell that cannot lift always gets
/// planar relocations; one that can lifts unless `config` asks for planar
/// ones (`switchpush live --planar`); the pusher no faster than the cell
/// allows.
pub fn exec_config_for(mut config: ExecConfig, cell: &CellDescription) -> ExecConfig {
    if !cell.can_lift {
        config.relocation = RelocationMode::Planar;
    }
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
    on_cell(link, object, config, |exec, plant| {
        let mut run = exec.start_with(plant, goal, true)?;
        let result = loop {
            if run.end().is_some() {
                break Ok(());
            }
            if let Err(e) = exec.decide_and_step(&mut run, selector) {
                break Err(e);
            }
        };
        let episode = exec.finish(run);
        result.map(|()| episode).map_err(LiveError::from)
    })
}

/// Runs one live episode of the DDPG-HER baseline on an open link: the
/// pusher is brought to a push point, then every action of the policy is
/// one PUSH_STEP (`ddpg::env::run_episode`), with the same success test
/// as the switching methods'. The pusher is halted at the end.
pub fn run_live_ddpg_episode(
    link: &mut CellLink,
    object: &Object,
    goal: Pose,
    policy: &DdpgPolicy,
    config: ExecConfig,
) -> Result<LiveEpisode, LiveError> {
    let cell = link.description().cell_id.clone();
    on_cell(link, object, config, |exec, plant| {
        let mut actor = policy.clone();
        let first = ddpg::env::start_point(exec, 0);
        ddpg::env::run_episode(exec, policy.config(), &mut actor, plant, goal, first, true)
            .map(|(episode, _)| episode)
            .map_err(|e| LiveError::Cell {
                cell: cell.clone(),
                message: format!("the DDPG-HER episode: {e}"),
            })
    })
}

/// The common frame of a live episode: the pusher radius check, the
/// executor for the cell, the plant, the halt at the end, the latency.
fn on_cell(
    link: &mut CellLink,
    object: &Object,
    config: ExecConfig,
    run: impl FnOnce(&Executor, LivePlant<'_>) -> Result<Episode, LiveError>,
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
    let first_latency = link.latencies().len();
    let first_recovery = link.recoveries.len();
    let result = run(&exec, LivePlant::new(&mut *link, object));
    link.halt();
    let episode = result?;
    match (episode.end, &episode.abort_reason) {
        (EpisodeEnd::Success, _) => {}
        (end, Some(reason)) => tracing::warn!(cell = %cell.cell_id, ?end, "live episode ended: {reason}"),
        (end, None) => tracing::info!(cell = %cell.cell_id, ?end, "live episode ended"),
    }
    let latencies = link.latencies()[first_latency..].to_vec();
    let latency_parts = link.latency_parts()[first_latency..].to_vec();
    Ok(LiveEpisode {
        episode,
        cell,
        latency: LatencyStats::of(&latencies),
        latencies,
        latency_parts,
        recoveries: link.recoveries[first_recovery..].to_vec(),
    })
}
