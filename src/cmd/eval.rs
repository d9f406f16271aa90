//! `switchpush eval`: success rate and metrics over random starts.

use super::common::{ExecArgs, selector};
use crate::args;
use anyhow::Result;
use clap::Args;
use serde_json::json;
use switchpush_core::Pose;
use switchpush_core::eval::{EvalConfig, evaluate};
use switchpush_core::executor::Executor;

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
    #[command(flatten)]
    exec: ExecArgs,
    /// Print JSON.
    #[arg(long)]
    json: bool,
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
    // Validate the selector name once before running anything.
    selector(&a.selector, &object, 0)?;
    let config = EvalConfig {
        episodes: a.episodes,
        seed: a.seed,
        goal: a.to,
        ..EvalConfig::default()
    };
    let mut make = |seed: u64| selector(&a.selector, &object, seed).expect("validated above");
    let (summary, episodes) = evaluate(&exec, &config, &mut make)?;
    if a.json {
        let mut v = json!(summary);
        v["object"] = json!(object.name());
        v["selector"] = json!(a.selector);
        if a.per_episode {
            v["per_episode"] = json!(episodes);
        }
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "{} with {}: success {:.3} over {} episodes; decisions mean {:.1} p90 {:.0}; switches {:.1}; path {:.3} m; angle path {:.2} rad; sim time {:.1} s; wall {:.3} s per episode; {} out of workspace",
            object.name(),
            a.selector,
            summary.success_rate,
            summary.episodes,
            summary.decisions.mean,
            summary.decisions.p90,
            summary.switches.mean,
            summary.path_length.mean,
            summary.angle_path.mean,
            summary.sim_time_s.mean,
            summary.wall_time_s.mean,
            summary.out_of_workspace
        );
    }
    Ok(())
}
