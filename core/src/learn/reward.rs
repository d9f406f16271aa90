//! The shaped reward of eq. 11 + eq. 12, made exact as DESIGN.md point 7
//! says.
//!
//! `R = R_env + F`, with
//! - `R_env`: −100 if the object left the workspace (checked first), else
//!   +100 if it reached the goal (the executor's success test: ‖Δp‖ <
//!   0.015 m and |Δθ| < 2.5°), else +1 if the weighted error decreased and
//!   −1 if not;
//! - `F(s, s′) = α Φ(s′) − Φ(s)`, `Φ(s) = −e(s) / N`, where
//!   `e(s) = sqrt(Δx² + Δy² + (ℓ Δθ)²)` (ℓ: the object's characteristic
//!   length, so the angle counts in metres) and `N` is the episode's initial
//!   error `e(s₀)`, floored at [`MIN_NORM`] (the paper's `‖s_g‖` is zero
//!   for its own goal `s_g = 0`).

use crate::geometry::{Pose, wrap_angle};
use serde::{Deserialize, Serialize};

/// Environment reward for leaving the workspace.
pub const OUT_OF_WORKSPACE: f64 = -100.0;
/// Environment reward for reaching the goal.
pub const GOAL: f64 = 100.0;
/// Environment reward for a round that reduced the error.
pub const CLOSER: f64 = 1.0;
/// Environment reward for a round that did not.
pub const NOT_CLOSER: f64 = -1.0;
/// Smallest potential normaliser `N` (m).
pub const MIN_NORM: f64 = 1e-3;

/// The weighted pose error `sqrt(Δx² + Δy² + (ℓ Δθ)²)` (m).
pub fn weighted_error(pose: &Pose, goal: &Pose, length: f64) -> f64 {
    let dx = pose.x - goal.x;
    let dy = pose.y - goal.y;
    let dt = length * wrap_angle(pose.theta - goal.theta);
    (dx * dx + dy * dy + dt * dt).sqrt()
}

/// The potential `Φ = −e / N` for an error `e` and normaliser `norm`.
pub fn potential(error: f64, norm: f64) -> f64 {
    -error / norm.max(MIN_NORM)
}

/// What happened in one MDP step, as the reward sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// Weighted error before and after the round (m).
    pub error_before: f64,
    pub error_after: f64,
    /// The episode's normaliser `N` (its initial weighted error, m).
    pub norm: f64,
    pub out_of_workspace: bool,
    pub at_goal: bool,
}

/// A reward, split into its parts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reward {
    /// Eq. 11.
    pub env: f64,
    /// Eq. 12.
    pub shaping: f64,
    pub total: f64,
    /// The transition ends the episode (goal or out of workspace): no
    /// bootstrap.
    pub terminal: bool,
}

/// Eq. 11 + eq. 12 with coefficient `alpha`.
pub fn reward(o: &StepOutcome, alpha: f64) -> Reward {
    let (env, terminal) = if o.out_of_workspace {
        (OUT_OF_WORKSPACE, true)
    } else if o.at_goal {
        (GOAL, true)
    } else if o.error_after < o.error_before {
        (CLOSER, false)
    } else {
        (NOT_CLOSER, false)
    };
    let shaping = alpha * potential(o.error_after, o.norm) - potential(o.error_before, o.norm);
    Reward {
        env,
        shaping,
        total: env + shaping,
        terminal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn out(before: f64, after: f64, oow: bool, goal: bool) -> StepOutcome {
        StepOutcome {
            error_before: before,
            error_after: after,
            norm: 0.2,
            out_of_workspace: oow,
            at_goal: goal,
        }
    }

    #[test]
    fn shaping_is_alpha_phi_next_minus_phi() {
        let r = reward(&out(0.1, 0.05, false, false), 0.9);
        let want = 0.9 * (-0.05 / 0.2) - (-0.1 / 0.2);
        assert!((r.shaping - want).abs() < 1e-12);
        assert_eq!(r.env, 1.0);
        assert!((r.total - (1.0 + want)).abs() < 1e-12);
    }

    #[test]
    fn tiny_norm_is_floored() {
        assert_eq!(potential(0.002, 0.0), -2.0);
    }

    #[test]
    fn weighted_error_weights_the_angle_by_length() {
        let e = weighted_error(&Pose::new(0.03, 0.0, 0.4), &Pose::default(), 0.1);
        assert!((e - 0.05).abs() < 1e-12);
        // Wrapped: 2π − 0.1 counts as −0.1.
        let e = weighted_error(
            &Pose::new(0.0, 0.0, 2.0 * std::f64::consts::PI - 0.1),
            &Pose::default(),
            1.0,
        );
        assert!((e - 0.1).abs() < 1e-9);
    }
}
