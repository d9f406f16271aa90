//! The executor's settings: which method runs the rounds, and every
//! threshold of rounds and episodes (defaults from the paper where it gives
//! a value).

use super::ExecError;
use crate::mcr::McrParams;
use crate::mpc::MpcConfig;
use crate::relocation::RelocationMode;
use crate::sim::SimConfig;
use serde::{Deserialize, Serialize};

/// Which switching-pushing method runs the rounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The paper's method: MPC from the chosen point inside its MCR.
    #[default]
    SpMpc,
    /// The primitive baseline of Sec. 4.1: fixed open-loop pushes.
    SpPp,
}

/// Executor settings. Defaults follow the paper where it gives a value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExecConfig {
    pub method: Method,
    pub mpc: MpcConfig,
    pub mcr: McrParams,
    pub sim: SimConfig,
    pub relocation: RelocationMode,
    /// Position success threshold (m), "Testing Details": 0.015.
    pub goal_position: f64,
    /// Angle success threshold (rad), "Testing Details": 0.0436 (2.5°).
    pub goal_angle: f64,
    /// Most decisions (rounds) in an episode, "Testing Details": 70.
    pub max_decisions: usize,
    /// Most MPC steps in one round.
    pub round_steps: usize,
    /// A round stalls when the error has not dropped by `stall_progress`
    /// (m, angle weighted by the object's length) in this many steps.
    pub stall_steps: usize,
    pub stall_progress: f64,
    /// A round ends when the contact is this far from its push point (m).
    pub max_contact_drift: f64,
    /// Pusher speed while pushing and relocating (m/s), for simulated time.
    pub pusher_speed: f64,
    /// SP-PP rotation primitive length (Sec. 4.1: 0.025 m).
    pub rotation_primitive: f64,
    /// The pusher is brought this far (m) beyond touching, outside the push
    /// point, before it closes in (live: where it is lowered), and retreats
    /// this far before success is judged. Feasibility checks the approach
    /// there.
    #[serde(default = "default_clearance")]
    pub approach_clearance: f64,
    /// Fresh measurements averaged into the settled estimate success is
    /// judged on.
    #[serde(default = "default_settle_samples")]
    pub settle_samples: usize,
    /// A round that starts with the error `‖Δp‖ + ℓ|Δθ|` below this (m) is
    /// a fine-positioning round: MPC steps of at most `fine_step` per axis,
    /// and progress judged against a quarter of the position tolerance.
    #[serde(default = "default_fine_radius")]
    pub fine_radius: f64,
    /// The per-axis step bound of fine-positioning rounds (m).
    #[serde(default = "default_fine_step")]
    pub fine_step: f64,
    /// Estimate h and μ_c from the pushes of each episode and use the
    /// estimates, once trusted, in the MPC and the greedy look-ahead
    /// ([`crate::estimate`]).
    #[serde(default = "default_adapt")]
    pub adapt: bool,
}

fn default_adapt() -> bool {
    true
}

fn default_fine_radius() -> f64 {
    0.02
}

fn default_fine_step() -> f64 {
    0.003
}

fn default_clearance() -> f64 {
    0.005
}

fn default_settle_samples() -> usize {
    12
}

impl Default for ExecConfig {
    fn default() -> Self {
        ExecConfig {
            method: Method::SpMpc,
            mpc: MpcConfig::default(),
            mcr: McrParams::default(),
            sim: SimConfig::default(),
            relocation: RelocationMode::default(),
            goal_position: 0.015,
            goal_angle: 0.0436,
            max_decisions: 70,
            round_steps: 40,
            stall_steps: 5,
            stall_progress: 0.001,
            max_contact_drift: 0.01,
            pusher_speed: 0.05,
            rotation_primitive: 0.025,
            approach_clearance: default_clearance(),
            settle_samples: default_settle_samples(),
            fine_radius: default_fine_radius(),
            fine_step: default_fine_step(),
            adapt: default_adapt(),
        }
    }
}

fn bad(field: &'static str, message: impl Into<String>) -> ExecError {
    ExecError::BadConfig {
        field,
        message: message.into(),
    }
}

impl ExecConfig {
    pub fn validate(&self) -> Result<(), ExecError> {
        self.sim.validate()?;
        let pos = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be positive, got {v}")))
            }
        };
        pos("goal_position", self.goal_position)?;
        pos("goal_angle", self.goal_angle)?;
        pos("pusher_speed", self.pusher_speed)?;
        pos("rotation_primitive", self.rotation_primitive)?;
        pos("max_contact_drift", self.max_contact_drift)?;
        if !(self.approach_clearance.is_finite() && (0.0..=0.05).contains(&self.approach_clearance)) {
            return Err(bad(
                "approach_clearance",
                format!("must be in [0, 0.05] m, got {}", self.approach_clearance),
            ));
        }
        if !(self.fine_radius.is_finite() && self.fine_radius >= 0.0) {
            return Err(bad(
                "fine_radius",
                format!("must be finite and not negative, got {}", self.fine_radius),
            ));
        }
        if !(self.fine_step.is_finite() && self.fine_step > 0.0 && self.fine_step <= 0.05) {
            return Err(bad(
                "fine_step",
                format!("must be in (0, 0.05] m, got {}", self.fine_step),
            ));
        }
        if !(1..=1000).contains(&self.settle_samples) {
            return Err(bad(
                "settle_samples",
                format!("must be 1..=1000, got {}", self.settle_samples),
            ));
        }
        if !(self.stall_progress.is_finite() && self.stall_progress >= 0.0) {
            return Err(bad("stall_progress", "must be finite and not negative"));
        }
        if !(1..=1000).contains(&self.max_decisions) {
            return Err(bad(
                "max_decisions",
                format!("must be 1..=1000, got {}", self.max_decisions),
            ));
        }
        if !(1..=10_000).contains(&self.round_steps) {
            return Err(bad(
                "round_steps",
                format!("must be 1..=10000, got {}", self.round_steps),
            ));
        }
        if self.stall_steps == 0 {
            return Err(bad("stall_steps", "must be at least 1"));
        }
        if let RelocationMode::Lift { height } = self.relocation
            && !(height.is_finite() && height >= 0.0)
        {
            return Err(bad("relocation.height", "must be finite and not negative"));
        }
        let k = self.mcr;
        if !(k.k > 0.0 && k.k <= 1.0 && k.r_min > 0.0 && k.margin >= 0.0 && k.r_min.is_finite() && k.margin.is_finite())
        {
            return Err(bad("mcr", "need 0 < k <= 1, r_min > 0, margin >= 0"));
        }
        Ok(())
    }
}
