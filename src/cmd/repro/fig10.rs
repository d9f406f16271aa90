//! Fig. 10: the three canonical cases (Sec. 4.4) for the three methods on
//! the four objects: position (0.1, 0.1, 0), angle (0, 0, −π/2) and
//! combined (−0.1, 0.1, −3π/4), each pushed to the origin by the model of
//! the plan's first seed (trained by Fig. 8's run, or now if missing). One
//! simulated episode each (simulator seed 0, noiseless as in training),
//! drawn and tabulated. A DDPG-HER model given with `--ddpg-model` (one
//! trained to its targets, which a curve run's few epochs are not) runs
//! the same cases beside them; those are not cached, three episodes being
//! cheaper than a stale result.

use super::fig8::{self, RunRecord, exec_for};
use super::{GivenModel, Method, Plan, read_json, write_json, write_text};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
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
    /// The `--ddpg-model` file the case ran, if not the curve run's model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
}

impl CaseRecord {
    /// The method's label, marked when the model was given.
    pub fn label(&self) -> String {
        match self.model {
            Some(_) => format!("{} (given model)", self.method.label()),
            None => self.method.label().to_string(),
        }
    }
}

/// Which model a case runs: a curve run's or a given one.
struct Source<'a> {
    object: &'a str,
    method: Method,
    model: PathBuf,
    /// The drawings' name stem.
    stem: String,
    given: Option<String>,
}

impl<'a> Source<'a> {
    fn of_run(dir: &Path, run: &'a RunRecord) -> Source<'a> {
        Source {
            object: &run.object,
            method: run.method,
            model: dir.join(&run.model),
            stem: format!("{}-{}", run.object, run.method.key()),
            given: None,
        }
    }

    fn of_given(g: &'a GivenModel) -> Source<'a> {
        Source {
            object: &g.object,
            method: Method::DdpgHer,
            model: g.path.clone(),
            stem: format!("{}-ddpg-her-given", g.object),
            given: Some(g.path.display().to_string()),
        }
    }
}

fn one(dir: &Path, src: &Source, case: &str, start: [f64; 3]) -> Result<CaseRecord> {
    let object = Object::builtin(src.object)?;
    let exec = Executor::new(object.clone(), exec_for(src.method))?;
    let model = &src.model;
    let (from, to) = (Pose::new(start[0], start[1], start[2]), Pose::default());
    let episode = match src.method {
        Method::DdpgHer => {
            let policy = DdpgPolicy::load(model, &object)?;
            ddpg::simulate_episode(&exec, &policy, from, to, 0, true)?
        }
        _ => {
            let mut policy = QPolicy::load(model, &object)?;
            exec.run_episode(from, to, &mut policy, 0)?
        }
    };
    let drawing = format!("fig10/{}-{case}.svg", src.stem);
    if !episode.trajectory.is_empty() {
        write_text(&dir.join(&drawing), &switchpush_viz::episode_svg(&object, &episode)?)?;
    }
    Ok(CaseRecord {
        object: src.object.to_string(),
        method: src.method,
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
        model: src.given.clone(),
    })
}

/// The three cases from one source.
fn cases_of(dir: &Path, src: &Source) -> Result<Vec<CaseRecord>> {
    CASES
        .iter()
        .map(|(case, start)| one(dir, src, case, *start).with_context(|| format!("fig10 {} {case}", src.stem)))
        .collect()
}

pub fn run(plan: &Plan, dir: &Path, given: &[GivenModel]) -> Result<Vec<CaseRecord>> {
    let seed = plan.seeds[0];
    let pb = fig8::bar((plan.objects.len() * Method::ALL.len() + given.len()) as u64);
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
                    let c = cases_of(dir, &Source::of_run(dir, &run)).with_context(|| format!("fig10 {k}"))?;
                    write_json(&path, &c)?;
                    c
                }
            };
            out.extend(cases);
            pb.inc(1);
        }
        if let Some(g) = given.iter().find(|g| &g.object == object) {
            pb.set_message(format!("fig10 {object}, --ddpg-model {}", g.path.display()));
            out.extend(cases_of(dir, &Source::of_given(g)).with_context(|| format!("--ddpg-model {object}"))?);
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
            c.label(),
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
