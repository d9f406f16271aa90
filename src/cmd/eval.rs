//! `switchpush eval`: success rate and metrics over random starts.

use super::common::{ExecArgs, check_ddpg_method, ddpg_policy, load_policy, selector};
use crate::args;
use anyhow::Result;
use clap::Args;
use serde_json::json;
use switchpush_core::Pose;
use switchpush_core::eval::{EvalConfig, evaluate};
use switchpush_core::executor::{Executor, GreedySelector, Selector};

#[derive(Args)]
pub struct EvalArgs {
    /// Built-in object name or JSON object file.
    #[arg(long)]
    object: String,
    /// Number of random test episodes ("Testing Details": 120).
    #[arg(long, default_value_t = 120)]
    episodes: usize,
    /// Seed for the start poses and every episode's simulator.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Goal pose of {B} in {W}.
    #[arg(long, value_name = "X,Y,THETA", value_parser = args::pose, allow_hyphen_values = true, default_value = "0,0,0")]
    to: Pose,
    /// greedy | random | fixed:ID
    #[arg(long, default_value = "greedy")]
    selector: String,
    /// Evaluate a learned policy (a model file from `switchpush train`,
    /// DQN or DDPG-HER) instead of --selector.
    #[arg(long, value_name = "FILE")]
    model: Option<std::path::PathBuf>,
    #[command(flatten)]
    exec: ExecArgs,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// With --model, skip the greedy and random baselines that are otherwise
    /// evaluated on the same starts beside it.
    #[arg(long = "no-baselines")]
    no_baselines: bool,
    /// Also list every episode in the JSON.
    #[arg(long = "per-episode")]
    per_episode: bool,
}

pub fn run(a: EvalArgs) -> Result<()> {
    if a.episodes == 0 || a.episodes > 100_000 {
        anyhow::bail!("--episodes: must be 1 to 100000, got {}", a.episodes);
    }
    let object = args::load_object(&a.object)?;
    let exec = Executor::new(object.clone(), a.exec.config()?)?;
    let config = EvalConfig {
        episodes: a.episodes,
        seed: a.seed,
        goal: a.to,
        ..EvalConfig::default()
    };
    let ddpg = match &a.model {
        Some(path) => ddpg_policy(path, &object)?,
        None => None,
    };
    check_ddpg_method(&a.exec, ddpg.is_some())?;
    let (summary, episodes) = match (&a.model, &ddpg) {
        (_, Some(policy)) => switchpush_core::learn::ddpg::evaluate(&exec, policy, &config, 2)?,
        (Some(path), None) => {
            let policy = load_policy(path, &object, exec.config().method)?;
            evaluate(&exec, &config, &mut |_| Box::new(policy.clone()))?
        }
        (None, None) => {
            // Validate the selector name once before running anything.
            selector(&a.selector, &object, 0)?;
            let mut make = |seed: u64| -> Box<dyn Selector> {
                selector(&a.selector, &object, seed).unwrap_or_else(|_| Box::new(GreedySelector))
            };
            evaluate(&exec, &config, &mut make)?
        }
    };
    // The learned policy is shown beside the baselines on the same starts.
    let mut baselines = Vec::new();
    if a.model.is_some() && !a.no_baselines {
        for name in ["greedy", "random"] {
            let mut make = |seed: u64| -> Box<dyn Selector> {
                selector(name, &object, seed).unwrap_or_else(|_| Box::new(GreedySelector))
            };
            baselines.push((name, evaluate(&exec, &config, &mut make)?.0));
        }
    }
    let selector_name = match &a.model {
        Some(path) if ddpg.is_some() => format!("DDPG-HER model {}", path.display()),
        Some(path) => format!("model {}", path.display()),
        None => a.selector.clone(),
    };
    if a.json {
        let mut v = json!(summary);
        v["object"] = json!(object.name());
        v["selector"] = json!(selector_name);
        if !baselines.is_empty() {
            v["baselines"] = baselines.iter().map(|(n, b)| (n.to_string(), json!(b))).collect();
        }
        if a.per_episode {
            v["per_episode"] = json!(episodes);
        }
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "{} with {}: success {:.3} over {} episodes; decisions mean {:.1} p90 {:.0}; switches {:.1}; path {:.3} m; angle path {:.2} rad; sim time {:.1} s; wall {:.3} s per episode; {} out of workspace, {} at the decision limit, {} aborted",
            object.name(),
            selector_name,
            summary.success_rate,
            summary.episodes,
            summary.decisions.mean,
            summary.decisions.p90,
            summary.switches.mean,
            summary.path_length.mean,
            summary.angle_path.mean,
            summary.sim_time_s.mean,
            summary.wall_time_s.mean,
            summary.out_of_workspace,
            summary.decision_limit,
            summary.aborted
        );
        for (i, e) in episodes.iter().enumerate().filter(|(_, e)| e.abort_reason.is_some()) {
            println!(
                "  episode {i} from ({:.4}, {:.4}, {:.3}) aborted: {}",
                e.start[0],
                e.start[1],
                e.start[2],
                e.abort_reason.as_deref().unwrap_or_default()
            );
        }
    }
    if !a.json {
        for (name, b) in &baselines {
            println!(
                "  beside it, {name}: success {:.3}; decisions mean {:.1} p90 {:.0}; switches {:.1}; path {:.3} m; angle path {:.2} rad; sim time {:.1} s; wall {:.3} s per episode",
                b.success_rate,
                b.decisions.mean,
                b.decisions.p90,
                b.switches.mean,
                b.path_length.mean,
                b.angle_path.mean,
                b.sim_time_s.mean,
                b.wall_time_s.mean
            );
        }
    }
    Ok(())
}
