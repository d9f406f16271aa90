//! `switchpush episode`: one simulated switching-push episode.

use crate::args;
use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use serde_json::json;
use std::path::PathBuf;
use switchpush_core::Pose;
use switchpush_core::executor::{
    Episode, ExecConfig, Executor, FixedSelector, GreedySelector, Method, RandomSelector, Selector,
};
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
    #[arg(long, value_enum, default_value = "sp-mpc")]
    method: MethodArg,
    /// greedy | random | fixed:ID
    #[arg(long, default_value = "greedy")]
    selector: String,
    /// Seed for the random selector and the simulator's noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Sticking constraint in the MPC.
    #[arg(long, value_enum, default_value = "motion")]
    cone: ConeArg,
    /// A pusher that cannot lift: relocations go around the object.
    #[arg(long)]
    planar: bool,
    /// Pusher–object friction μ_c (Table 3: 0.6).
    #[arg(long = "mu-c", default_value = "0.6", value_parser = args::finite)]
    mu_c: f64,
    /// Pusher speed for simulated time (m/s).
    #[arg(long = "pusher-speed", default_value = "0.05", value_parser = args::finite)]
    pusher_speed: f64,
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

/// A selector from its command-line name.
pub fn selector(name: &str, seed: u64) -> Result<Box<dyn Selector>> {
    Ok(match name {
        "greedy" => Box::new(GreedySelector),
        "random" => Box::new(RandomSelector::new(seed)),
        s if s.starts_with("fixed:") => {
            let id: u32 = s[6..]
                .parse()
                .map_err(|_| anyhow::anyhow!("--selector: {s:?}: expected fixed:ID with a number"))?;
            Box::new(FixedSelector(id))
        }
        other => bail!("--selector: unknown selector {other:?}; use greedy, random or fixed:ID"),
    })
}

pub fn run(a: EpisodeArgs) -> Result<()> {
    let object = args::load_object(&a.object)?;
    let mut config = ExecConfig {
        method: match a.method {
            MethodArg::SpMpc => Method::SpMpc,
            MethodArg::SpPp => Method::SpPp,
        },
        ..ExecConfig::default()
    };
    config.mpc.sticking = match a.cone {
        ConeArg::Motion => StickingConstraint::MotionCone,
        ConeArg::Friction => StickingConstraint::FrictionCone,
    };
    config.sim.mu_c = a.mu_c;
    config.mpc.mu_c = a.mu_c;
    config.pusher_speed = a.pusher_speed;
    if a.planar {
        config.relocation = RelocationMode::Planar;
    }
    let mut sel = selector(&a.selector, a.seed)?;
    if let Some(id) = a.selector.strip_prefix("fixed:").and_then(|s| s.parse::<u32>().ok())
        && object.push_point(id).is_none()
    {
        bail!("--selector: {} has no push point {id}", object.name());
    }
    let exec = Executor::new(object.clone(), config)?;
    let episode = exec.run_episode(a.from, a.to, sel.as_mut(), a.seed)?;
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
        println!("{}", serde_json::to_string(&episode_json(&episode, !a.no_trajectory))?);
    } else {
        print_summary(&episode);
    }
    Ok(())
}

/// The episode as `switchpush episode --json` prints it.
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
        "mpc_solve_us": {"median": e.mpc_solve_us.median, "max": e.mpc_solve_us.max},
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
}
