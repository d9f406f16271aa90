//! `switchpush repro fig8|fig10|all --out DIR`: reruns the paper's
//! experiments (Fig. 8: training curves; Fig. 10: the three canonical
//! cases) for SP-MPC, SP-PP and DDPG-HER on the four objects, and writes
//! CSV, SVG plots, markdown tables and (`all`) `DIR/report.md` beside the
//! paper's own numbers.
//!
//! Every run is a file in `DIR` (`fig8/runs/*.json` with the run's curve,
//! `models/*` with its model; `fig10/cases/*.json`); a rerun skips the
//! runs whose files exist, so an interrupted `repro` resumes where it
//! stopped. The training runs go two at a time, one per core, DDPG-HER's
//! first. `--quick` trains one seed for fewer epochs (the figures are
//! then a preview, and the report says so).

mod fig10;
mod fig8;
mod report;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Figure {
    /// Training curves (the paper's Fig. 8).
    Fig8,
    /// The three canonical cases (Fig. 10).
    Fig10,
    /// Both, and DIR/report.md.
    All,
}

#[derive(Args)]
pub struct ReproArgs {
    #[arg(value_enum)]
    figure: Figure,
    /// The directory the runs, figures and report go to (a rerun resumes
    /// in it).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// One seed and shortened training: a preview in minutes.
    #[arg(long)]
    quick: bool,
    /// Seeds of the training runs [default: 1,2,3; 1 with --quick].
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<u64>>,
    /// Objects [default: all four].
    #[arg(long, value_delimiter = ',')]
    objects: Option<Vec<String>>,
    /// Epochs of each SP-MPC and SP-PP run [default: 20; 8 with --quick].
    #[arg(long = "dqn-epochs")]
    dqn_epochs: Option<usize>,
    /// Epochs of each DDPG-HER run [default: 100; 12 with --quick, so that
    /// the quick run stays within 10 minutes with the 3 × 256 networks].
    #[arg(long = "ddpg-epochs")]
    ddpg_epochs: Option<usize>,
    /// Greedy evaluation episodes after every epoch, the curves' y
    /// (held-out starts, the same for every method) [default: 30; 20 with
    /// --quick].
    #[arg(long = "curve-episodes")]
    curve_episodes: Option<usize>,
    /// A DDPG-HER model trained outside repro (`switchpush train --method
    /// ddpg-her`, to its targets) for Fig. 10, as OBJECT=FILE; repeatable,
    /// one per object. Its cases run beside those of the curve run's model
    /// (which trains only the plan's epochs), and the report names the file.
    #[arg(long = "ddpg-model", value_name = "OBJECT=FILE")]
    ddpg_models: Vec<String>,
}

/// A DDPG-HER model given with `--ddpg-model`, checked against its object.
#[derive(Debug, Clone, PartialEq)]
pub struct GivenModel {
    pub object: String,
    pub path: PathBuf,
}

impl GivenModel {
    /// Parses and checks the `--ddpg-model` values against the plan's
    /// objects: each names one of them once, and its file is a DDPG-HER
    /// model of that object.
    fn all(values: &[String], plan: &Plan) -> Result<Vec<GivenModel>> {
        let mut out: Vec<GivenModel> = Vec::new();
        for v in values {
            let Some((object, file)) = v.split_once('=') else {
                bail!("--ddpg-model {v}: expected OBJECT=FILE");
            };
            if !plan.objects.iter().any(|o| o == object) {
                bail!(
                    "--ddpg-model {v}: {object:?} is not one of the plan's objects ({})",
                    plan.objects.join(", ")
                );
            }
            if out.iter().any(|g| g.object == object) {
                bail!("--ddpg-model {v}: a second model for {object}");
            }
            let path = PathBuf::from(file);
            let obj = switchpush_core::Object::builtin(object).with_context(|| format!("--ddpg-model {v}"))?;
            switchpush_core::learn::ddpg::DdpgPolicy::load(&path, &obj)
                .map_err(|e| anyhow::anyhow!("--ddpg-model {v}: {e}"))?;
            out.push(GivenModel {
                object: object.to_string(),
                path,
            });
        }
        Ok(out)
    }
}

/// The three methods compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    SpMpc,
    SpPp,
    DdpgHer,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::SpMpc, Method::SpPp, Method::DdpgHer];

    pub fn key(self) -> &'static str {
        match self {
            Method::SpMpc => "sp-mpc",
            Method::SpPp => "sp-pp",
            Method::DdpgHer => "ddpg-her",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Method::SpMpc => "SP-MPC",
            Method::SpPp => "SP-PP",
            Method::DdpgHer => "DDPG-HER",
        }
    }
}

/// What a repro run is asked to do, resolved from the flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub quick: bool,
    pub seeds: Vec<u64>,
    pub objects: Vec<String>,
    pub dqn_epochs: usize,
    pub ddpg_epochs: usize,
    pub curve_episodes: usize,
    /// `eval::starts` seed of the curves' held-out starts.
    pub curve_seed: u64,
    /// Threads: training runs side by side (each on one thread), and
    /// Fig. 10's evaluations.
    pub threads: usize,
}

impl Plan {
    fn of(a: &ReproArgs) -> Result<Plan> {
        let q = a.quick;
        let plan = Plan {
            quick: q,
            seeds: a.seeds.clone().unwrap_or(if q { vec![1] } else { vec![1, 2, 3] }),
            objects: a.objects.clone().unwrap_or_else(|| {
                switchpush_core::object::builtin_names()
                    .iter()
                    .map(|s| s.to_string())
                    .collect()
            }),
            dqn_epochs: a.dqn_epochs.unwrap_or(if q { 8 } else { 20 }),
            ddpg_epochs: a.ddpg_epochs.unwrap_or(if q { 12 } else { 100 }),
            curve_episodes: a.curve_episodes.unwrap_or(if q { 20 } else { 30 }),
            curve_seed: 424_242,
            threads: 2,
        };
        if plan.seeds.is_empty() || plan.seeds.len() > 10 {
            bail!("--seeds: 1 to 10 seeds, got {}", plan.seeds.len());
        }
        for (flag, v) in [
            ("--dqn-epochs", plan.dqn_epochs),
            ("--ddpg-epochs", plan.ddpg_epochs),
            ("--curve-episodes", plan.curve_episodes),
        ] {
            if !(1..=1000).contains(&v) {
                bail!("{flag}: must be 1 to 1000, got {v}");
            }
        }
        for o in &plan.objects {
            switchpush_core::Object::builtin(o).with_context(|| format!("--objects: {o}"))?;
        }
        Ok(plan)
    }

    /// The plan a finished run in `dir` was made with must be this one, or
    /// its runs are not comparable; a new directory records it.
    fn check_dir(&self, dir: &Path) -> Result<()> {
        let path = dir.join("plan.json");
        if let Ok(text) = std::fs::read_to_string(&path) {
            let old: Plan =
                serde_json::from_str(&text).with_context(|| format!("{}: not a repro plan", path.display()))?;
            let same = Plan {
                seeds: self.seeds.clone(),
                objects: self.objects.clone(),
                ..old.clone()
            } == *self;
            if !same {
                bail!(
                    "--out {}: holds runs of another plan ({}); use a new directory, or the same flags",
                    dir.display(),
                    serde_json::to_string(&old)?
                );
            }
            // More seeds or objects add runs; keep the union on record.
            let mut merged = self.clone();
            for s in old.seeds {
                if !merged.seeds.contains(&s) {
                    merged.seeds.push(s);
                }
            }
            for o in old.objects {
                if !merged.objects.contains(&o) {
                    merged.objects.push(o);
                }
            }
            return write_json(&path, &merged);
        }
        write_json(&path, self)
    }
}

/// Writes JSON through a temporary file and a rename: a run's file is
/// either whole or absent, which is what resuming relies on.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    write_text(path, &serde_json::to_string_pretty(value)?)
}

pub fn write_text(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
}

pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Option<T>> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(serde_json::from_str(&text).with_context(|| {
            format!("{}: unreadable; delete it to rerun that run", path.display())
        })?)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

pub fn run(a: ReproArgs) -> Result<()> {
    let plan = Plan::of(&a)?;
    let given = GivenModel::all(&a.ddpg_models, &plan)?;
    if !given.is_empty() && a.figure == Figure::Fig8 {
        bail!("--ddpg-model: only fig10 and all run the canonical cases");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
    plan.check_dir(&a.out)?;
    let t0 = std::time::Instant::now();
    let runs = match a.figure {
        Figure::Fig8 | Figure::All => Some(fig8::run(&plan, &a.out)?),
        Figure::Fig10 => None,
    };
    let cases = match a.figure {
        Figure::Fig10 | Figure::All => Some(fig10::run(&plan, &a.out, &given)?),
        Figure::Fig8 => None,
    };
    if a.figure == Figure::All {
        let path = report::write(
            &plan,
            &a.out,
            runs.as_deref().unwrap_or(&[]),
            cases.as_deref().unwrap_or(&[]),
        )?;
        println!("report: {}", path.display());
    }
    println!(
        "repro done in {:.0} s; everything is in {}",
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
