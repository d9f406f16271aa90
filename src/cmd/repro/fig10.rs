//! Fig. 10: the three canonical cases (Sec. 4.4) for the three methods on
//! the four objects: position (0.1, 0.1, 0), angle (0, 0, −π/2) and
//! combined (−0.1, 0.1, −3π/4), each pushed to the origin by the model of
//! the plan's first seed (trained by Fig. 8's run, or now if missing). One
//! simulated episode each (simulator seed 0, noiseless as in training),
//! drawn and tabulated.

use super::fig8::{self, RunRecord, exec_for};
use super::{Method, Plan, read_json, write_json, write_text};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use switchpush_core::executor::{EpisodeEnd, Executor};
use switchpush_core::learn::QPolicy;
use switchpush_core::learn::ddpg::{self, DdpgPolicy};
use switchpush_core::{Object, Pose};

/// The paper's three cases: name and start pose (the goal is the origin).
pub const CASES: [(&str, [f64; 3]); 3] = [
    ("position", [0.1, 0.1, 0.0]),
    ("angle", [0.0, 0.0, -std::f64::consts::FRAC_PI_2]),
    ("combined", [-0.1, 0.1, -3.0 * std::f64::consts::FRAC_PI_4]),
];

/// One case's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseRecord {
    pub object: String,
    pub method: Method,
    pub case: String,
    pub start: [f64; 3],
    pub success: bool,
    pub end: EpisodeEnd,
    /// Path length of the object's origin (m) and Σ|Δθ| (rad).
    pub path_length: f64,
    pub angle_path: f64,
    pub pusher_travel: f64,
    /// Simulated time at the pusher's speed (s).
    pub sim_time_s: f64,
    /// Rounds (SP-MPC, SP-PP) or control steps (DDPG-HER).
    pub decisions: usize,
    pub switches: usize,
    pub final_error: [f64; 2],
    /// The drawing, relative to the output directory.
    pub drawing: String,
}

fn one(dir: &Path, run: &RunRecord, case: &str, start: [f64; 3]) -> Result<CaseRecord> {
    let object = Object::builtin(&run.object)?;
    let exec = Executor::new(object.clone(), exec_for(run.method))?;
    let model = dir.join(&run.model);
    let (from, to) = (Pose::new(start[0], start[1], start[2]), Pose::default());
    let episode = match run.method {
        Method::DdpgHer => {
            let policy = DdpgPolicy::load(&model, &object)?;
            ddpg::simulate_episode(&exec, &policy, from, to, 0, true)?
        }
        _ => {
            let mut policy = QPolicy::load(&model, &object)?;
            exec.run_episode(from, to, &mut policy, 0)?
        }
    };
    let drawing = format!("fig10/{}-{}-{case}.svg", run.object, run.method.key());
    if !episode.trajectory.is_empty() {
        write_text(&dir.join(&drawing), &switchpush_viz::episode_svg(&object, &episode)?)?;
    }
    Ok(CaseRecord {
        object: run.object.clone(),
        method: run.method,
        case: case.to_string(),
        start,
        success: episode.success,
        end: episode.end,
        path_length: episode.path_length,
        angle_path: episode.angle_path,
        pusher_travel: episode.pusher_travel,
        sim_time_s: episode.sim_time_s,
        decisions: episode.decisions,
        switches: episode.switches,
        final_error: episode.final_error,
        drawing,
    })
}

pub fn run(plan: &Plan, dir: &Path) -> Result<Vec<CaseRecord>> {
    let seed = plan.seeds[0];
    let pb = fig8::bar((plan.objects.len() * Method::ALL.len()) as u64);
    let mut out = Vec::new();
    for object in &plan.objects {
        for &method in &Method::ALL {
            let k = fig8::key(object, method, seed);
            pb.set_message(format!("fig10 {k}"));
            let path = dir.join("fig10").join("cases").join(format!("{k}.json"));
            let cases = match read_json::<Vec<CaseRecord>>(&path)? {
                Some(c) => c,
                None => {
                    let hidden = indicatif::ProgressBar::hidden();
                    let run = fig8::train_run(plan, dir, object, method, seed, &hidden)
                        .with_context(|| format!("fig10: training {k}"))?;
                    let c = CASES
                        .iter()
                        .map(|(case, start)| one(dir, &run, case, *start).with_context(|| format!("fig10 {k} {case}")))
                        .collect::<Result<Vec<_>>>()?;
                    write_json(&path, &c)?;
                    c
                }
            };
            out.extend(cases);
            pb.inc(1);
        }
    }
    pb.finish_and_clear();
    write_text(&dir.join("fig10").join("table.md"), &table(&out))?;
    println!(
        "fig10: {} cases, {} successes; table in {}",
        out.len(),
        out.iter().filter(|c| c.success).count(),
        dir.join("fig10/table.md").display()
    );
    Ok(out)
}

/// The markdown table of the cases.
pub fn table(cases: &[CaseRecord]) -> String {
    let mut s = String::from(
        "| object | case | method | success | object path (m) | angle path (rad) | pusher travel (m) | time (s) | decisions | final error (mm, °) |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in cases {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.3} | {:.2} | {:.3} | {:.1} | {} | {:.1}, {:.1} |\n",
            c.object,
            c.case,
            c.method.label(),
            if c.success {
                "yes".to_string()
            } else {
                format!(
                    "no ({})",
                    serde_json::to_value(c.end)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default()
                )
            },
            c.path_length,
            c.angle_path,
            c.pusher_travel,
            c.sim_time_s,
            c.decisions,
            c.final_error[0] * 1e3,
            c.final_error[1].to_degrees()
        ));
    }
    s
}
