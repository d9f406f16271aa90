//! Goal tolerances of an episode's success test: the bounds a task (and
//! the CLI's `--tolerance`) may ask for, the paper's defaults, and the one
//! function that checks them, used by the API at submit and by the CLI.
//!
//! The defaults are the paper's "Testing Details": ‖Δp‖ < 0.015 m and
//! |Δθ| < 2.5° (0.0436 rad, as `switchpush_core::executor::ExecConfig`).
//! The tightest tolerances accepted are issue 10's 2 mm / 0.5°; the widest
//! 0.1 m / 0.5 rad (a success test looser than that says nothing).

/// Default position tolerance (m), the paper's 15 mm.
pub const DEFAULT_POSITION: f64 = 0.015;
/// Default angle tolerance (rad), the paper's 2.5° as core rounds it.
pub const DEFAULT_ANGLE: f64 = 0.0436;
/// Tightest position tolerance accepted (m).
pub const MIN_POSITION: f64 = 0.002;
/// Widest position tolerance accepted (m).
pub const MAX_POSITION: f64 = 0.1;
/// Tightest angle tolerance accepted (rad): 0.5°.
pub const MIN_ANGLE: f64 = 0.5 * std::f64::consts::PI / 180.0;
/// Widest angle tolerance accepted (rad).
pub const MAX_ANGLE: f64 = 0.5;

/// A goal tolerance out of its bounds.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ToleranceError {
    /// The offending field, e.g. `live_episode.goal_angle_tolerance`.
    pub field: String,
    /// What is wrong with it.
    pub message: String,
}

/// Checks a (position m, angle rad) tolerance pair, 0 standing for the
/// default, and returns the values to use. Errors name
/// `{prefix}goal_position_tolerance` or `{prefix}goal_angle_tolerance`
/// (`prefix` is e.g. `"evaluate."`, or `""`).
pub fn resolve(prefix: &str, position: f64, angle: f64) -> Result<(f64, f64), ToleranceError> {
    let position = check(
        prefix,
        "goal_position_tolerance",
        position,
        DEFAULT_POSITION,
        MIN_POSITION,
        MAX_POSITION,
        "m",
    )?;
    let angle = check(
        prefix,
        "goal_angle_tolerance",
        angle,
        DEFAULT_ANGLE,
        MIN_ANGLE,
        MAX_ANGLE,
        "rad",
    )?;
    Ok((position, angle))
}

fn check(
    prefix: &str,
    name: &str,
    v: f64,
    default: f64,
    min: f64,
    max: f64,
    unit: &str,
) -> Result<f64, ToleranceError> {
    let err = |message: String| ToleranceError {
        field: format!("{prefix}{name}"),
        message,
    };
    if !v.is_finite() {
        return Err(err(format!("must be a finite number, got {v}")));
    }
    if v == 0.0 {
        return Ok(default);
    }
    // A relative slack of 1e-9 so that 0.5° typed in degrees and converted
    // is not refused for its last bit.
    if v < min * (1.0 - 1e-9) || v > max * (1.0 + 1e-9) {
        return Err(err(format!(
            "must be {min:.6} to {max} {unit} (or 0 for the default {default}), got {v}"
        )));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_is_the_papers_default_and_the_bounds_are_inclusive() {
        assert_eq!(resolve("", 0.0, 0.0).unwrap(), (0.015, 0.0436));
        assert_eq!(resolve("", 0.002, 0.5).unwrap(), (0.002, 0.5));
        assert_eq!(resolve("", 0.1, 0.5_f64.to_radians()).unwrap().1, 0.5_f64.to_radians());
        assert_eq!(resolve("", 0.1, 0.008727).unwrap(), (0.1, 0.008727));
    }

    #[test]
    fn errors_name_the_field_with_its_prefix() {
        let e = resolve("evaluate.", 0.001, 0.0).unwrap_err();
        assert_eq!(e.field, "evaluate.goal_position_tolerance");
        assert!(e.message.contains("0.002"), "{e}");
        let e = resolve("live_episode.", 0.01, 0.008).unwrap_err();
        assert_eq!(e.field, "live_episode.goal_angle_tolerance");
        let e = resolve("", f64::NAN, 0.01).unwrap_err();
        assert_eq!(e.field, "goal_position_tolerance");
        assert!(e.message.contains("finite"));
        assert!(resolve("", 0.01, f64::INFINITY).is_err());
        assert!(resolve("", 0.2, 0.01).is_err());
        assert!(resolve("", 0.01, 0.6).is_err());
        assert!(resolve("", -0.01, 0.01).is_err());
    }

    #[test]
    fn the_defaults_are_cores() {
        let c = switchpush_core::executor::ExecConfig::default();
        assert_eq!((DEFAULT_POSITION, DEFAULT_ANGLE), (c.goal_position, c.goal_angle));
    }
}
