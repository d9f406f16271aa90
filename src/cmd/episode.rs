//! `switchpush episode`: one simulated switching-push episode.
//!
//! The JSON says how the episode ended (`end`) and, for every end but a
//! success, why (`reason`; an abort also `abort_reason`), and the goal
//! tolerances it was judged with (`tolerance`, set by `--tolerance`).

use super::common::{ExecArgs, ToleranceArgs, check_ddpg_method, ddpg_policy, load_policy, selector, tolerance_json};
use crate::args;
use anyhow::Result;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use switchpush_core::Pose;
use switchpush_core::executor::{Episode, Executor};

#[derive(Args)]
pub struct EpisodeArgs {
    /// Built-in object name or JSON object file.
    #[arg(long)]
    object: String,
    /// Start pose of {B} in {W}: X,Y,THETA (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", value_parser = args::pose, allow_hyphen_values = true)]
    from: Pose,
    /// Goal pose of {B} in {W}.
    #[arg(long, value_name = "X,Y,THETA", value_parser = args::pose, allow_hyphen_values = true, default_value = "0,0,0")]
    to: Pose,
    /// greedy | random | fixed:ID
    #[arg(long, default_value = "greedy")]
    selector: String,
    /// Seed for the random selector and the simulator's noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Use a learned policy (a model file from `switchpush train`, DQN or
    /// DDPG-HER) instead of --selector.
    #[arg(long, value_name = "FILE")]
    model: Option<PathBuf>,
    #[command(flatten)]
    exec: ExecArgs,
    #[command(flatten)]
    tolerance: ToleranceArgs,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Leave the trajectory out of the JSON.
    #[arg(long = "no-trajectory")]
    no_trajectory: bool,
    /// Draw the episode to this SVG file.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
}

pub fn run(a: EpisodeArgs) -> Result<()> {
    let object = args::load_object(&a.object)?;
    let mut config = a.exec.config()?;
    a.tolerance.apply(&mut config);
    config.validate()?;
    let ddpg = match &a.model {
        Some(path) => ddpg_policy(path, &object)?,
        None => None,
    };
    check_ddpg_method(&a.exec, ddpg.is_some())?;
    let exec = Executor::new(object.clone(), config)?;
    let episode = match &ddpg {
        Some(policy) => switchpush_core::learn::ddpg::simulate_episode(&exec, policy, a.from, a.to, a.seed, true)?,
        None => {
            let mut sel: Box<dyn switchpush_core::executor::Selector> = match &a.model {
                Some(path) => Box::new(load_policy(path, &object, config.method)?),
                None => selector(&a.selector, &object, a.seed)?,
            };
            exec.run_episode(a.from, a.to, sel.as_mut(), a.seed)?
        }
    };
    if let Some(path) = &a.svg {
        if episode.trajectory.is_empty() {
            eprintln!(
                "note: the object started at its goal; nothing to draw in {}",
                path.display()
            );
        } else {
            args::write_file(path, &switchpush_viz::episode_svg(&object, &episode)?)?;
        }
    }
    if a.json {
        let mut v = episode_json(&episode, !a.no_trajectory);
        v["tolerance"] = tolerance_json(&config);
        println!("{}", serde_json::to_string(&v)?);
    } else {
        print_summary(&episode);
    }
    Ok(())
}

/// The episode as `switchpush episode --json` prints it, with `end`,
/// `reason` and `abort_reason` as [`switchpush_worker::reasons::annotate`]
/// writes them.
pub fn episode_json(e: &Episode, trajectory: bool) -> serde_json::Value {
    let mut v = json!({
        "success": e.success,
        "end": e.end,
        "decisions": e.decisions,
        "control_steps": e.control_steps,
        "switches": e.switches,
        "path_length": e.path_length,
        "angle_path": e.angle_path,
        "pusher_travel": e.pusher_travel,
        "sim_time_s": e.sim_time_s,
        "wall_time_s": e.wall_time_s,
        "mpc_solve_us": {"median": e.mpc_solve_us.median, "max": e.mpc_solve_us.max, "count": e.mpc_solve_us.count, "clarabel": e.mpc_solve_us.clarabel},
        "final_pose": e.final_pose,
        "goal": e.goal,
        "rounds": e.rounds.iter().map(|r| json!({
            "point": r.point,
            "steps": r.steps,
            "end": r.end.as_str(),
            "relocation_distance": r.relocation_distance,
            "push_distance": r.push_distance,
        })).collect::<Vec<_>>(),
    });
    if trajectory {
        v["trajectory"] = json!(e.trajectory);
    }
    switchpush_worker::reasons::annotate(&mut v, e);
    v
}

fn print_summary(e: &Episode) {
    println!(
        "{}: {} decisions, {} switches, {} control steps; path {:.3} m, angle path {:.2} rad, pusher travel {:.3} m, sim time {:.1} s, wall {:.3} s, MPC median {:.0} µs",
        if e.success { "success" } else { "FAILED" },
        e.decisions,
        e.switches,
        e.control_steps,
        e.path_length,
        e.angle_path,
        e.pusher_travel,
        e.sim_time_s,
        e.wall_time_s,
        e.mpc_solve_us.median
    );
    for (i, r) in e.rounds.iter().enumerate() {
        println!(
            "  round {:>2}: point #{} for {:>2} steps, ended {}",
            i + 1,
            r.point,
            r.steps,
            r.end.as_str()
        );
    }
    println!(
        "  final pose ({:.4}, {:.4}, {:.4})",
        e.final_pose[0], e.final_pose[1], e.final_pose[2]
    );
    if let Some(reason) = switchpush_worker::reasons::end_reason(e) {
        println!("  {reason}");
    }
}
