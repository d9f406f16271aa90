//! `DIR/report.md`: Fig. 8's curves and times to success, the training
//! time ratio of SP-MPC to DDPG-HER, Fig. 10's table, and beside them the
//! numbers the paper's text gives (Sec. 4.3, 4.4).

use super::fig8::RunRecord;
use super::fig10::{CaseRecord, table};
use super::{Method, Plan, write_text};
use anyhow::Result;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Epochs and training time (s) to a success level over a method's seeds:
/// the mean over the seeds that reached it, and how many did.
struct Reach {
    epochs: Option<f64>,
    wall_s: Option<f64>,
    reached: usize,
    seeds: usize,
    /// The longest run's training time (s): a bound when none reached it.
    longest_s: f64,
}

fn reach(runs: &[&RunRecord], level: f64) -> Reach {
    let hits: Vec<_> = runs.iter().filter_map(|r| r.first_at(level)).collect();
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    Reach {
        epochs: mean(hits.iter().map(|p| p.epoch as f64).collect()),
        wall_s: mean(hits.iter().map(|p| p.train_wall_s).collect()),
        reached: hits.len(),
        seeds: runs.len(),
        longest_s: runs.iter().map(|r| r.train_wall_s()).fold(0.0, f64::max),
    }
}

/// `x` to two significant digits, without an exponent (a release build
/// trains SP-MPC to 0.9 in hundredths of a second, and its ratio to
/// DDPG-HER's minutes is in the ten-thousandths: fixed decimals showed
/// both as 0).
fn sig(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let decimals = (1 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.decimals$}")
}

fn show(r: &Reach) -> String {
    match (r.epochs, r.wall_s) {
        (Some(e), Some(w)) => format!("{e:.1} epochs, {} s ({}/{} seeds)", sig(w), r.reached, r.seeds),
        _ => format!("not reached in {:.0} s (0/{} seeds)", r.longest_s, r.seeds),
    }
}

/// SP-MPC's time over DDPG-HER's, or a bound when DDPG-HER never reached
/// the level.
fn ratio(sp: &Reach, dd: &Reach) -> String {
    match (sp.wall_s, dd.wall_s) {
        (Some(a), Some(b)) if b > 0.0 => sig(a / b),
        (Some(a), None) if dd.longest_s > 0.0 => format!("< {} (DDPG-HER did not reach it)", sig(a / dd.longest_s)),
        (None, _) => "SP-MPC did not reach it".to_string(),
        _ => "-".to_string(),
    }
}

/// A case of the curve run's model (`given`: false) or of a
/// `--ddpg-model` (true).
fn case<'a>(cases: &'a [CaseRecord], object: &str, method: Method, name: &str, given: bool) -> Option<&'a CaseRecord> {
    cases
        .iter()
        .find(|c| c.object == object && c.method == method && c.case == name && c.model.is_some() == given)
}

pub fn write(plan: &Plan, dir: &Path, runs: &[RunRecord], cases: &[CaseRecord]) -> Result<PathBuf> {
    let mut s = String::new();
    let kind = if plan.quick {
        "a **quick** run (`--quick`: one seed, shortened training): a preview, not the full reproduction"
    } else {
        "a full run"
    };
    writeln!(s, "# Reproducing the paper's experiments\n")?;
    writeln!(
        s,
        "Written by `switchpush repro all`; this is {kind}. Seeds {:?}; SP-MPC and SP-PP train {} epochs (DQN, \
         the default preset: Adam 1e-3, 64-64), DDPG-HER {} epochs (its defaults, docs in `core::learn::ddpg`); \
         after every epoch each policy is evaluated greedily on the same {} held-out starts (`eval::starts`, seed \
         {}). Training times exclude those evaluations. Objects: {}.\n",
        plan.seeds,
        plan.dqn_epochs,
        plan.ddpg_epochs,
        plan.curve_episodes,
        plan.curve_seed,
        plan.objects.join(", ")
    )?;
    writeln!(s, "## Fig. 8: training curves\n")?;
    writeln!(
        s,
        "Held-out success against the training epoch (the paper's \"training step\") and against training wall \
         time; solid: the mean over seeds, thin: the lowest and highest seed. CSV: `fig8/curves.csv`.\n"
    )?;
    for o in &plan.objects {
        writeln!(
            s,
            "![{o}, per epoch](fig8/{o}-epochs.svg) ![{o}, per second](fig8/{o}-time.svg)\n"
        )?;
    }
    writeln!(
        s,
        "| object | method | final held-out success | best | to 0.75 | to 0.9 |\n|---|---|---|---|---|---|"
    )?;
    let mut ratios = String::from(
        "| object | SP-MPC to 0.75 | DDPG-HER to 0.75 | ratio | SP-MPC to 0.9 | DDPG-HER to 0.9 | ratio |\n|---|---|---|---|---|---|---|\n",
    );
    for o in &plan.objects {
        let mut by = Vec::new();
        for &m in &Method::ALL {
            let rs: Vec<&RunRecord> = runs.iter().filter(|r| &r.object == o && r.method == m).collect();
            if rs.is_empty() {
                continue;
            }
            let last = rs
                .iter()
                .filter_map(|r| r.curve.last())
                .map(|p| p.eval_success)
                .sum::<f64>()
                / rs.len() as f64;
            let best = rs
                .iter()
                .map(|r| r.curve.iter().map(|p| p.eval_success).fold(0.0, f64::max))
                .sum::<f64>()
                / rs.len() as f64;
            let (a, b) = (reach(&rs, 0.75), reach(&rs, 0.9));
            writeln!(
                s,
                "| {o} | {} | {last:.3} | {best:.3} | {} | {} |",
                m.label(),
                show(&a),
                show(&b)
            )?;
            by.push((m, a, b));
        }
        let get = |m: Method| by.iter().find(|(k, _, _)| *k == m);
        if let (Some((_, sa, sb)), Some((_, da, db))) = (get(Method::SpMpc), get(Method::DdpgHer)) {
            writeln!(
                ratios,
                "| {o} | {} | {} | {} | {} | {} | {} |",
                show(sa),
                show(da),
                ratio(sa, da),
                show(sb),
                show(db),
                ratio(sb, db)
            )?;
        }
    }
    writeln!(s, "\n### Training time, SP-MPC against DDPG-HER\n")?;
    writeln!(
        s,
        "Training wall time to the first epoch whose held-out success reaches 0.75 and 0.9, same machine, same run. \
         The paper: SP-MPC trains in \"about 20%\" of DDPG-HER's time (abstract) and reaches 0.75 \"in \
         approximately 50 training steps, whereas the DDPG-HER method requires at least 200\" (Sec. 4.3).\n"
    )?;
    s.push_str(&ratios);
    if !cases.is_empty() {
        writeln!(s, "\n## Fig. 10: the canonical cases\n")?;
        writeln!(
            s,
            "Each method's model of seed {} pushes each case to the origin once (simulator seed 0). Drawings: \
             `fig10/*.svg`.\n",
            plan.seeds[0]
        )?;
        s.push_str(&table(cases));
        let sp_ok = cases.iter().filter(|c| c.method == Method::SpMpc && c.success).count();
        let sp_n = cases.iter().filter(|c| c.method == Method::SpMpc).count();
        let failed = |given: bool| {
            let f: Vec<String> = cases
                .iter()
                .filter(|c| c.method == Method::DdpgHer && c.model.is_some() == given && !c.success)
                .map(|c| format!("{} {}", c.object, c.case))
                .collect();
            if f.is_empty() { "none".to_string() } else { f.join(", ") }
        };
        writeln!(
            s,
            "\nSP-MPC succeeded on {sp_ok} of its {sp_n} cases. DDPG-HER failed on {}.\n",
            failed(false)
        )?;
        let mut given: Vec<(&str, &str)> = cases
            .iter()
            .filter_map(|c| c.model.as_deref().map(|m| (c.object.as_str(), m)))
            .collect();
        given.dedup();
        if !given.is_empty() {
            let n = cases.iter().filter(|c| c.model.is_some()).count();
            let ok = cases.iter().filter(|c| c.model.is_some() && c.success).count();
            writeln!(
                s,
                "DDPG-HER (given model) rows: models trained outside this run (`--ddpg-model`), {}. They \
                 succeeded on {ok} of their {n} cases; failed on {}.\n",
                given
                    .iter()
                    .map(|(o, m)| format!("{o}: `{m}`"))
                    .collect::<Vec<_>>()
                    .join(", "),
                failed(true)
            )?;
        }
        writeln!(s, "### Beside the paper's numbers (Sec. 4.4)\n")?;
        writeln!(s, "| quantity | paper | here |\n|---|---|---|")?;
        let get = |o: &str, m: Method, c: &str, f: &dyn Fn(&CaseRecord) -> String| {
            case(cases, o, m, c, false).map_or("not run".to_string(), f)
        };
        for (what, paper, o, m, c, f) in [
            (
                "L, angle case: object moved, SP-PP",
                "0.066 m",
                "L",
                Method::SpPp,
                "angle",
                &(|c: &CaseRecord| format!("{:.3} m", c.path_length)) as &dyn Fn(&CaseRecord) -> String,
            ),
            (
                "L, angle case: object moved, DDPG-HER",
                "0.147 m",
                "L",
                Method::DdpgHer,
                "angle",
                &|c: &CaseRecord| format!("{:.3} m", c.path_length),
            ),
            (
                "T, angle case: rotation, SP-MPC",
                "1.56 rad",
                "T",
                Method::SpMpc,
                "angle",
                &|c: &CaseRecord| format!("{:.2} rad", c.angle_path),
            ),
            (
                "T, angle case: rotation, DDPG-HER",
                "10.4 rad",
                "T",
                Method::DdpgHer,
                "angle",
                &|c: &CaseRecord| format!("{:.2} rad", c.angle_path),
            ),
            (
                "L, DDPG-HER time (angle case)",
                "1.09 min (real robot)",
                "L",
                Method::DdpgHer,
                "angle",
                &|c: &CaseRecord| format!("{:.2} min (simulated)", c.sim_time_s / 60.0),
            ),
            (
                "T, DDPG-HER time (angle case)",
                "2.97 min (real robot)",
                "T",
                Method::DdpgHer,
                "angle",
                &|c: &CaseRecord| format!("{:.2} min (simulated)", c.sim_time_s / 60.0),
            ),
        ] {
            writeln!(s, "| {what} | {paper} | {} |", get(o, m, c, f))?;
            if let Some(g) = case(cases, o, m, c, true) {
                writeln!(s, "| {what} (given model) | {paper} | {} |", f(g))?;
            }
        }
    }
    writeln!(s, "\n## Where this differs from the paper, and why\n")?;
    s.push_str(DIFFERENCES);
    let path = dir.join("report.md");
    write_text(&path, &s)?;
    Ok(path)
}

/// The differences that hold whatever the numbers.
const DIFFERENCES: &str = "\
- **Simulator.** The paper trained in MuJoCo; these runs use this project's quasi-static simulator (DESIGN.md \
point 5) for all three methods. DDPG-HER sees exactly the switching methods' starts, workspace, thresholds and \
settled-success test (`core::learn::ddpg`).
- **Scale of training.** The paper trained every method for 1000 epochs and DDPG-HER on 12 processes; here \
training is minutes on two cores, so epochs are fewer and DDPG-HER's epoch is 10 cycles of 2 rollouts \
(`DdpgConfig`; `train --method ddpg-her --preset paper` has baselines' 50 cycles of 24). Curves are therefore \
compared in epochs *and* in seconds; the time ratio is the claim that carries over.
- **DDPG-HER's curves are its start.** Its runs here train far fewer epochs than it needs: trained to its \
stopping rule instead (`switchpush train --method ddpg-her`, the same defaults), it first reaches 0.9 on the \
rule's held-out starts at epoch 689 on T and 762 on L, after 41 and 35 minutes (two runs sharing the two cores), \
and from there levels off at about 0.85–0.91 on fresh starts (BENCHMARKS.md, \"DDPG-HER: the network's size\" \
and \"DDPG-HER past its stopping rule\"). Where a ratio above is a bound, those times make it smaller still.
- **DQN settings.** SP-MPC and SP-PP train with this project's defaults (Adam 1e-3, 64-64), not the paper's \
Table 2 (SGD 1e-4, 10-10), which in this simulator does not learn within 100 epochs (BENCHMARKS.md, \"Training \
to the targets\"); `train --preset paper` keeps the paper's.
- **Curves.** The paper plots training success; here the y axis is greedy success on held-out starts, the same \
starts for every method, which is what a user of the model gets and does not depend on each method's \
exploration noise.
- **Times.** Fig. 10's times are simulated (pusher travel at 0.05 m/s), not a robot's.
";

#[cfg(test)]
mod tests {
    use super::super::fig8::CurvePoint;
    use super::*;

    fn run(method: Method, points: &[(usize, f64, f64)]) -> RunRecord {
        RunRecord {
            object: "T".into(),
            method,
            seed: 1,
            curve: points
                .iter()
                .map(|&(epoch, wall, y)| CurvePoint {
                    epoch,
                    env_steps: 0,
                    train_wall_s: wall,
                    train_success: 0.0,
                    eval_success: y,
                })
                .collect(),
            model: String::new(),
            model_epoch: 0,
        }
    }

    fn case_record(method: Method, success: bool, angle_path: f64, model: Option<&str>) -> CaseRecord {
        CaseRecord {
            object: "T".into(),
            method,
            case: "angle".into(),
            start: [0.0, 0.0, -std::f64::consts::FRAC_PI_2],
            success,
            end: if success {
                switchpush_core::executor::EpisodeEnd::Success
            } else {
                switchpush_core::executor::EpisodeEnd::DecisionLimit
            },
            path_length: 0.05,
            angle_path,
            pusher_travel: 0.5,
            sim_time_s: 10.0,
            decisions: 5,
            switches: 1,
            final_error: [0.001, 0.01],
            drawing: String::new(),
            model: model.map(String::from),
        }
    }

    #[test]
    fn a_given_model_gets_its_own_rows_and_leaves_the_curve_runs_failures_in_view() {
        let cases = [
            case_record(Method::SpMpc, true, 1.54, None),
            case_record(Method::DdpgHer, false, 3.32, None),
            case_record(Method::DdpgHer, true, 1.56, Some("/m/T.json")),
        ];
        let plan = Plan {
            quick: false,
            seeds: vec![1],
            objects: vec!["T".into()],
            dqn_epochs: 1,
            ddpg_epochs: 1,
            curve_episodes: 1,
            curve_seed: 1,
            threads: 1,
        };
        let dir = tempfile::tempdir().unwrap();
        let report = std::fs::read_to_string(write(&plan, dir.path(), &[], &cases).unwrap()).unwrap();
        for needle in [
            "| T | angle | DDPG-HER | no (decision_limit) |",
            "| T | angle | DDPG-HER (given model) | yes |",
            "DDPG-HER failed on T angle.",
            "(`--ddpg-model`), T: `/m/T.json`. They succeeded on 1 of their 1 cases; failed on none.",
            "| T, angle case: rotation, DDPG-HER | 10.4 rad | 3.32 rad |",
            "| T, angle case: rotation, DDPG-HER (given model) | 10.4 rad | 1.56 rad |",
            "| T, angle case: rotation, SP-MPC | 1.56 rad | 1.54 rad |",
        ] {
            assert!(report.contains(needle), "the report lacks {needle:?}:\n{report}");
        }
        // No given rows where no model was given.
        assert!(!report.contains("L, angle case: object moved, DDPG-HER (given model)"));
    }

    #[test]
    fn the_ratio_is_time_to_the_level_and_a_bound_when_the_baseline_never_gets_there() {
        let sp = run(Method::SpMpc, &[(1, 2.0, 0.5), (2, 4.0, 0.8), (3, 6.0, 0.95)]);
        let dd = run(Method::DdpgHer, &[(1, 10.0, 0.2), (2, 20.0, 0.76), (3, 40.0, 0.85)]);
        let (sa, da) = (reach(&[&sp], 0.75), reach(&[&dd], 0.75));
        assert_eq!((sa.wall_s, da.wall_s), (Some(4.0), Some(20.0)));
        assert_eq!(ratio(&sa, &da), "0.20");
        let (sb, db) = (reach(&[&sp], 0.9), reach(&[&dd], 0.9));
        assert_eq!(db.reached, 0);
        assert_eq!(ratio(&sb, &db), "< 0.15 (DDPG-HER did not reach it)");
        assert!(show(&db).starts_with("not reached in 40 s"));
        assert_eq!(show(&sb), "3.0 epochs, 6.0 s (1/1 seeds)");
    }

    #[test]
    fn small_times_and_ratios_keep_two_significant_digits() {
        let cases = [
            (0.0428, "0.043"),
            (0.00024119, "0.00024"),
            (1.34, "1.3"),
            (12.6, "13"),
            (165.5, "166"),
            (0.2, "0.20"),
            (0.0, "0"),
        ];
        for (x, want) in cases {
            assert_eq!(sig(x), want, "{x}");
        }
    }
}
