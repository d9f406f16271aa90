//! `switchpush sim`: one constant-velocity push in the quasi-static simulator.

use crate::args;
use anyhow::{Result, bail};
use clap::Args;
use nalgebra::Vector2;
use serde_json::json;
use std::path::PathBuf;
use switchpush_core::Pose;
use switchpush_core::sim::{PoseNoise, SimConfig, Simulator};

#[derive(Args)]
pub struct SimArgs {
    /// Built-in object name or JSON object file.
    #[arg(long)]
    object: String,
    /// Initial pose of the object frame {B} in {W}: X,Y,THETA (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", value_parser = args::pose, allow_hyphen_values = true)]
    from: Pose,
    /// Push point id; the pusher starts touching it.
    #[arg(long, value_name = "POINT_ID")]
    push: u32,
    /// Pusher velocity VX,VY (m/s) in the object frame at the start; it is
    /// held constant in {W} from then on.
    #[arg(long, value_name = "VX,VY", value_parser = args::vec2, allow_hyphen_values = true)]
    velocity: [f64; 2],
    /// Duration of the push (s).
    #[arg(long, value_parser = args::finite)]
    seconds: f64,
    /// Pusher–object friction coefficient μ_c (Table 3: 0.6).
    #[arg(long = "mu-c", value_name = "M", default_value = "0.6", value_parser = args::finite)]
    mu_c: f64,
    /// Override the limit-surface h (m); derived from the footprint otherwise.
    #[arg(long, value_parser = args::finite)]
    h: Option<f64>,
    /// Recording interval (s).
    #[arg(long, default_value = "0.01", value_parser = args::finite)]
    dt: f64,
    /// Standard deviation of measured x, y (m) in the reported poses.
    #[arg(long = "noise-xy", default_value = "0", value_parser = args::finite)]
    noise_xy: f64,
    /// Standard deviation of measured θ (rad) in the reported poses.
    #[arg(long = "noise-theta", default_value = "0", value_parser = args::finite)]
    noise_theta: f64,
    /// Seed for the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Draw the push to this SVG file.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
}

pub fn run(a: SimArgs) -> Result<()> {
    let object = args::load_object(&a.object)?;
    if a.seconds < 0.0 {
        bail!("--seconds: must not be negative, got {}", a.seconds);
    }
    if a.dt <= 0.0 {
        bail!("--dt: must be positive, got {}", a.dt);
    }
    let config = SimConfig {
        mu_c: a.mu_c,
        h: a.h,
        noise: PoseNoise {
            sigma_xy: a.noise_xy,
            sigma_theta: a.noise_theta,
        },
        ..SimConfig::default()
    };
    let mut sim = Simulator::new(&object, config, a.seed)?;
    sim.reset_at_push_point(&object, a.from, a.push)?;
    let velocity = a.from.vec_to_world(Vector2::new(a.velocity[0], a.velocity[1]));
    let samples = sim.push_constant(velocity, a.seconds, a.dt)?;
    if let Some(path) = &a.svg {
        args::write_file(
            path,
            &switchpush_viz::push_svg(&object, &samples, 8, sim.pusher_radius())?,
        )?;
    }
    let final_pose = sim.pose().as_array();
    if a.json {
        let steps: Vec<_> = samples
            .iter()
            .map(|s| {
                let mut v = json!({"t": s.t, "pose": s.pose, "pusher": s.pusher, "mode": s.mode.as_str()});
                if let Some(m) = s.measured {
                    v["measured"] = json!(m);
                }
                v
            })
            .collect();
        let out = json!({
            "object": object.name(),
            "mu_c": sim.mu_c(),
            "h": sim.limit_surface().h,
            "out_of_workspace": sim.out_of_workspace(),
            "final_pose": final_pose,
            "steps": steps,
        });
        println!("{}", serde_json::to_string(&out)?);
    } else {
        let count = |m: &str| samples.iter().skip(1).filter(|s| s.mode.as_str() == m).count();
        println!(
            "{}: pushed from #{} for {} s; final pose ({:.4}, {:.4}, {:.4}); intervals stick {}, slide {}, separate {}{}",
            object.name(),
            a.push,
            a.seconds,
            final_pose[0],
            final_pose[1],
            final_pose[2],
            count("stick"),
            count("slide"),
            count("separate"),
            if sim.out_of_workspace() {
                "; OUT OF WORKSPACE"
            } else {
                ""
            }
        );
    }
    Ok(())
}
