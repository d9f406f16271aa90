//! Arguments and wiring shared by the subcommands that run episodes.
//!
//! Goal tolerances (`--tolerance POS,ANGLE_DEG`, [`ToleranceArgs`]) are
//! checked by the same function the server checks a task's with
//! (`switchpush_server::tolerance::resolve`), so the CLI and the API accept
//! exactly the same values.

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use std::path::Path;
use switchpush_core::Object;
use switchpush_core::executor::{ExecConfig, FixedSelector, GreedySelector, Method, RandomSelector, Selector};
use switchpush_core::learn::QPolicy;
use switchpush_core::learn::ddpg::{DdpgModelFile, DdpgPolicy};
use switchpush_core::mpc::{MpcSolver, StickingConstraint};
use switchpush_core::relocation::RelocationMode;

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    SpMpc,
    SpPp,
    /// The paper's baseline: DDPG with hindsight experience replay acting
    /// on the pusher directly (train, eval and episode with its model).
    DdpgHer,
}

#[derive(Clone, Copy, ValueEnum)]
enum ConeArg {
    /// The motion cone (DESIGN.md point 4).
    Motion,
    /// The paper's eq. 9.
    Friction,
}

#[derive(Clone, Copy, ValueEnum)]
enum SolverArg {
    /// The condensed active-set QP, clarabel when it gives no clean answer.
    ActiveSet,
    /// clarabel on every step (the reference).
    Clarabel,
}

/// How episodes are run.
#[derive(Args)]
pub struct ExecArgs {
    #[arg(long, value_enum, default_value = "sp-mpc")]
    method: MethodArg,
    /// Sticking constraint in the MPC.
    #[arg(long, value_enum, default_value = "motion")]
    cone: ConeArg,
    /// The MPC's solver (docs/control.md, "Two solvers, one problem").
    #[arg(long = "mpc-solver", value_enum, default_value = "active-set")]
    mpc_solver: SolverArg,
    /// A pusher that cannot lift: relocations go around the object.
    #[arg(long)]
    planar: bool,
    /// Pusher–object friction μ_c (Table 3: 0.6).
    #[arg(long = "mu-c", default_value = "0.6", value_parser = crate::args::finite)]
    mu_c: f64,
    /// Pusher speed for simulated time (m/s).
    #[arg(long = "pusher-speed", default_value = "0.05", value_parser = crate::args::finite)]
    pusher_speed: f64,
    /// Keep the nominal h and μ_c: no on-line estimate of them from the
    /// pushes (docs/control.md, "What is estimated").
    #[arg(long = "no-adapt")]
    no_adapt: bool,
}

impl ExecArgs {
    /// The method these arguments select.
    /// The switching method these arguments select (DDPG-HER has none:
    /// its executor settings only set the simulator, the thresholds and
    /// the pusher's speed, and read as SP-MPC's).
    pub fn method(&self) -> Method {
        match self.method {
            MethodArg::SpMpc | MethodArg::DdpgHer => Method::SpMpc,
            MethodArg::SpPp => Method::SpPp,
        }
    }

    /// `--method ddpg-her`.
    pub fn ddpg_her(&self) -> bool {
        matches!(self.method, MethodArg::DdpgHer)
    }

    /// The executor configuration these arguments describe.
    pub fn config(&self) -> Result<ExecConfig> {
        let mut config = ExecConfig {
            method: self.method(),
            pusher_speed: self.pusher_speed,
            ..ExecConfig::default()
        };
        config.mpc.sticking = match self.cone {
            ConeArg::Motion => StickingConstraint::MotionCone,
            ConeArg::Friction => StickingConstraint::FrictionCone,
        };
        config.mpc.solver = match self.mpc_solver {
            SolverArg::ActiveSet => MpcSolver::ActiveSet,
            SolverArg::Clarabel => MpcSolver::Clarabel,
        };
        config.sim.mu_c = self.mu_c;
        config.mpc.mu_c = self.mu_c;
        config.adapt = !self.no_adapt;
        if self.planar {
            config.relocation = RelocationMode::Planar;
        }
        config.validate()?;
        Ok(config)
    }
}

/// A selector from its command-line name.
pub fn selector(name: &str, object: &Object, seed: u64) -> Result<Box<dyn Selector>> {
    Ok(match name {
        "greedy" => Box::new(GreedySelector),
        "random" => Box::new(RandomSelector::new(seed)),
        s if s.starts_with("fixed:") => {
            let id: u32 = s[6..]
                .parse()
                .map_err(|_| anyhow::anyhow!("--selector: {s:?}: expected fixed:ID with a number"))?;
            if object.push_point(id).is_none() {
                bail!("--selector: {} has no push point {id}", object.name());
            }
            Box::new(FixedSelector(id))
        }
        other => bail!("--selector: unknown selector {other:?}; use greedy, random or fixed:ID"),
    })
}

/// `--model FILE` or `--selector NAME`, exactly one of them.
pub fn model_or_selector(
    model: Option<&Path>,
    name: Option<&str>,
    object: &Object,
    method: Method,
    seed: u64,
) -> Result<Box<dyn Selector>> {
    match (model, name) {
        (Some(path), _) => Ok(Box::new(load_policy(path, object, method)?)),
        (None, Some(name)) => selector(name, object, seed),
        (None, None) => bail!("--model or --selector: one is needed"),
    }
}

/// The DDPG-HER policy in `path`, if `path` is a DDPG-HER model file
/// (`None` for any other file: a DQN model is read by [`load_policy`]).
pub fn ddpg_policy(path: &Path, object: &Object) -> Result<Option<DdpgPolicy>> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("--model {}: {e}", path.display()))?;
    if !DdpgModelFile::is_one(&text) {
        return Ok(None);
    }
    let model = DdpgModelFile::parse(&text, &path.display().to_string())?;
    Ok(Some(DdpgPolicy::from_model(model, object)?))
}

/// `--method ddpg-her` without a DDPG-HER `--model`: refused, naming why.
pub fn check_ddpg_method(exec: &ExecArgs, ddpg: bool) -> Result<()> {
    if exec.ddpg_her() && !ddpg {
        bail!(
            "--method ddpg-her: needs --model with a DDPG-HER model file (from `switchpush train --method ddpg-her`)"
        );
    }
    Ok(())
}

/// A learned policy from a model file, checked against the object and the
/// method the episodes run with.
pub fn load_policy(path: &Path, object: &Object, method: Method) -> Result<QPolicy> {
    let policy = QPolicy::load(path, object)?;
    if let Some(trained) = policy.method()
        && trained != method
    {
        bail!(
            "--method: {} was trained for {}, not {}",
            path.display(),
            method_name(trained),
            method_name(method)
        );
    }
    Ok(policy)
}

fn method_name(m: Method) -> &'static str {
    match m {
        Method::SpMpc => "sp-mpc",
        Method::SpPp => "sp-pp",
    }
}

/// Goal tolerances of the success test, as `--tolerance` gives them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    /// Position tolerance (m).
    pub position: f64,
    /// Angle tolerance (rad).
    pub angle: f64,
}

/// Parses `POS,ANGLE_DEG` (metres, degrees), checked against the bounds a
/// task's tolerances must keep (0.002 to 0.1 m, 0.5° to 0.5 rad).
pub fn tolerance(s: &str) -> Result<Tolerance, String> {
    use switchpush_server::tolerance as tol;
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [pos, deg] = parts.as_slice() else {
        return Err(format!(
            "expected POS,ANGLE_DEG (metres, degrees; e.g. 0.002,0.5), got {} value(s)",
            parts.len()
        ));
    };
    let num = |p: &str| -> Result<f64, String> {
        p.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{p:?} is not a finite number (expected POS,ANGLE_DEG)"))
    };
    let (position, deg) = (num(pos)?, num(deg)?);
    let angle = deg.to_radians();
    // 0 would mean "the default" to the API; on the command line leave the
    // flag out instead.
    let bad_position = || {
        format!(
            "position {position} m must be {} to {} m",
            tol::MIN_POSITION,
            tol::MAX_POSITION
        )
    };
    let bad_angle = || {
        format!(
            "angle {deg}° must be {:.1}° to {:.2}° ({} rad)",
            tol::MIN_ANGLE.to_degrees(),
            tol::MAX_ANGLE.to_degrees(),
            tol::MAX_ANGLE
        )
    };
    if position == 0.0 {
        return Err(bad_position());
    }
    if angle == 0.0 {
        return Err(bad_angle());
    }
    match tol::resolve("", position, angle) {
        Ok((position, angle)) => Ok(Tolerance { position, angle }),
        Err(e) if e.field == "goal_position_tolerance" => Err(bad_position()),
        Err(_) => Err(bad_angle()),
    }
}

/// `--tolerance`, for the commands that judge an episode's success.
#[derive(Args, Clone, Debug, Default)]
pub struct ToleranceArgs {
    /// Goal tolerances: position (m, 0.002 to 0.1) and angle (degrees, 0.5
    /// to 28.6), e.g. 0.002,0.5 [default: the paper's 0.015,2.5].
    #[arg(long, value_name = "POS,ANGLE_DEG", value_parser = tolerance)]
    tolerance: Option<Tolerance>,
}

impl ToleranceArgs {
    /// Sets the tolerances given (if any) into `config`.
    pub fn apply(&self, config: &mut ExecConfig) {
        if let Some(t) = self.tolerance {
            config.goal_position = t.position;
            config.goal_angle = t.angle;
        }
    }
}

/// The tolerances an episode was judged with, as the JSON outputs say
/// them (as the worker's stored episodes).
pub fn tolerance_json(config: &ExecConfig) -> serde_json::Value {
    serde_json::json!({"position": config.goal_position, "angle": config.goal_angle})
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerances_parse_in_metres_and_degrees_within_the_servers_bounds() {
        let t = tolerance("0.002,0.5").unwrap();
        assert_eq!(t.position, 0.002);
        assert!((t.angle - 0.5_f64.to_radians()).abs() < 1e-15);
        assert!(tolerance(" 0.1 , 28.6 ").is_ok());
        for (bad, want) in [
            ("0.001,1", "position 0.001 m must be 0.002 to 0.1 m"),
            ("0.2,1", "position 0.2 m must be"),
            ("0,1", "position 0 m"),
            ("0.01,0.4", "angle 0.4° must be 0.5°"),
            ("0.01,30", "angle 30° must be"),
            ("0.01", "expected POS,ANGLE_DEG"),
            ("0.01,x", "\"x\" is not a finite number"),
            ("0.01,inf", "is not a finite number"),
        ] {
            let e = tolerance(bad).unwrap_err();
            assert!(e.contains(want), "{bad}: {e}");
        }
        let mut c = ExecConfig::default();
        ToleranceArgs::default().apply(&mut c);
        assert_eq!((c.goal_position, c.goal_angle), (0.015, 0.0436));
        ToleranceArgs {
            tolerance: Some(Tolerance {
                position: 0.003,
                angle: 0.02,
            }),
        }
        .apply(&mut c);
        assert_eq!((c.goal_position, c.goal_angle), (0.003, 0.02));
    }
}
