//! Arguments and wiring shared by the subcommands that run episodes.

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use std::path::Path;
use switchpush_core::Object;
use switchpush_core::executor::{ExecConfig, FixedSelector, GreedySelector, Method, RandomSelector, Selector};
use switchpush_core::learn::QPolicy;
use switchpush_core::mpc::StickingConstraint;
use switchpush_core::relocation::RelocationMode;

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    SpMpc,
    SpPp,
}

#[derive(Clone, Copy, ValueEnum)]
enum ConeArg {
    /// The motion cone (DESIGN.md point 4).
    Motion,
    /// The paper's eq. 9.
    Friction,
}

/// How episodes are run.
#[derive(Args)]
pub struct ExecArgs {
    #[arg(long, value_enum, default_value = "sp-mpc")]
    method: MethodArg,
    /// Sticking constraint in the MPC.
    #[arg(long, value_enum, default_value = "motion")]
    cone: ConeArg,
    /// A pusher that cannot lift: relocations go around the object.
    #[arg(long)]
    planar: bool,
    /// Pusher–object friction μ_c (Table 3: 0.6).
    #[arg(long = "mu-c", default_value = "0.6", value_parser = crate::args::finite)]
    mu_c: f64,
    /// Pusher speed for simulated time (m/s).
    #[arg(long = "pusher-speed", default_value = "0.05", value_parser = crate::args::finite)]
    pusher_speed: f64,
}

impl ExecArgs {
    /// The method these arguments select.
    pub fn method(&self) -> Method {
        match self.method {
            MethodArg::SpMpc => Method::SpMpc,
            MethodArg::SpPp => Method::SpPp,
        }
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
        config.sim.mu_c = self.mu_c;
        config.mpc.mu_c = self.mu_c;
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
