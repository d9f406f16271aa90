//! The `switchpush` command line, run as a user would: output shapes and
//! values, and one-line errors with a non-zero exit for bad input.

use serde_json::Value;
use std::process::{Command, Output};

fn switchpush(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_switchpush"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stdout_json(out: &Output) -> Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

/// Asserts a failed run printed exactly one line to stderr containing `needle`.
fn assert_one_line_error(out: &Output, needle: &str) {
    assert!(!out.status.success(), "expected failure, got success");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err:?}");
    assert!(err.contains(needle), "{err:?} does not mention {needle:?}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn objects_lists_the_four_paper_objects() {
    let out = switchpush(&["objects"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for name in ["T", "L", "triangle", "trapezoid"] {
        assert!(
            text.lines().any(|l| l.starts_with(&format!("{name} "))),
            "{name} missing from {text}"
        );
    }
}

#[test]
fn objects_show_json_has_the_documented_shape() {
    let v = stdout_json(&switchpush(&["objects", "show", "L", "--json"]));
    assert_eq!(v["name"], "L");
    let poly = v["polygon"].as_array().unwrap();
    assert!(poly.len() >= 6);
    let com = v["com"].as_array().unwrap();
    // Table 1: L's CoM is (0.025, -0.025); ours is within 3 mm.
    let (cx, cy) = (com[0].as_f64().unwrap(), com[1].as_f64().unwrap());
    assert!(((cx - 0.025).powi(2) + (cy + 0.025).powi(2)).sqrt() <= 0.003);
    let h = v["h"].as_f64().unwrap();
    assert!(h > 0.02 && h < 0.06, "h = {h}");
    let pts = v["push_points"].as_array().unwrap();
    assert_eq!(pts.len(), 6);
    for (i, p) in pts.iter().enumerate() {
        assert_eq!(p["id"].as_u64().unwrap(), i as u64 + 1);
        let n = p["normal"].as_array().unwrap();
        let norm = (n[0].as_f64().unwrap().powi(2) + n[1].as_f64().unwrap().powi(2)).sqrt();
        assert!((norm - 1.0).abs() < 1e-12);
        assert!(p["x"].is_f64() && p["y"].is_f64());
    }
}

#[test]
fn objects_show_svg_draws_a_file() {
    let dir = std::env::temp_dir().join(format!("switchpush-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("t.svg");
    let out = switchpush(&["objects", "show", "T", "--svg", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("#6") && svg.contains("CoM"),
        "{}",
        &svg[..200.min(svg.len())]
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sim_json_pushes_through_the_com() {
    // Push point #3 of the trapezoid is on its bottom edge; pushing straight
    // up along its normal moves the object up by v·t.
    let v = stdout_json(&switchpush(&[
        "sim",
        "--object",
        "trapezoid",
        "--from",
        "0,0,0",
        "--push",
        "3",
        "--velocity",
        "0,0.05",
        "--seconds",
        "0.4",
        "--json",
    ]));
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 41);
    let last = steps.last().unwrap();
    assert_eq!(v["final_pose"], last["pose"]);
    let fp: Vec<f64> = v["final_pose"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    // Not quite through the CoM (x 12 mm vs ~11-14 mm): a little rotation.
    assert!(fp[1] > 0.015 && fp[1] <= 0.021 && fp[2].abs() < 0.05, "moved {fp:?}");
    for s in steps {
        let mode = s["mode"].as_str().unwrap();
        assert!(["stick", "slide", "separate"].contains(&mode));
        assert!(s["t"].is_f64() || s["t"].is_u64());
        assert_eq!(s["pusher"].as_array().unwrap().len(), 2);
    }
    assert_eq!(steps[5]["mode"], "stick");

    // Pulling away separates: the object does not move.
    let v = stdout_json(&switchpush(&[
        "sim",
        "--object",
        "T",
        "--from",
        "0.1,-0.1,1",
        "--push",
        "1",
        "--velocity",
        "0,0.05",
        "--seconds",
        "0.2",
        "--json",
    ]));
    assert_eq!(v["final_pose"].as_array().unwrap()[0].as_f64().unwrap(), 0.1);
    assert!(
        v["steps"]
            .as_array()
            .unwrap()
            .iter()
            .skip(1)
            .all(|s| s["mode"] == "separate")
    );
}

#[test]
fn bad_input_gets_one_line_naming_it() {
    assert_one_line_error(&switchpush(&["objects", "show", "hexagon"]), "hexagon");
    assert_one_line_error(
        &switchpush(&[
            "sim",
            "--object",
            "T",
            "--from",
            "0,0",
            "--push",
            "1",
            "--velocity",
            "0,1",
            "--seconds",
            "1",
        ]),
        "--from",
    );
    assert_one_line_error(
        &switchpush(&[
            "sim",
            "--object",
            "T",
            "--from",
            "0,0,zero",
            "--push",
            "1",
            "--velocity",
            "0,1",
            "--seconds",
            "1",
        ]),
        "zero",
    );
    assert_one_line_error(
        &switchpush(&[
            "sim",
            "--object",
            "T",
            "--from",
            "0,0,0",
            "--push",
            "9",
            "--velocity",
            "0,1",
            "--seconds",
            "1",
        ]),
        "push point",
    );
    assert_one_line_error(
        &switchpush(&[
            "sim",
            "--object",
            "T",
            "--from",
            "0,0,0",
            "--push",
            "1",
            "--velocity",
            "0,1",
            "--seconds",
            "inf",
        ]),
        "--seconds",
    );

    let dir = std::env::temp_dir().join(format!("switchpush-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bowtie = dir.join("bowtie.json");
    std::fs::write(
        &bowtie,
        r#"{"name": "bowtie", "polygon": [[0,0],[0.1,0.1],[0.1,0],[0,0.05]]}"#,
    )
    .unwrap();
    assert_one_line_error(
        &switchpush(&["objects", "show", bowtie.to_str().unwrap()]),
        "polygon: edges",
    );
    let huge = dir.join("huge.json");
    std::fs::write(&huge, r#"{"name": "huge", "polygon": [[0,0],[5000,0],[0,5000]]}"#).unwrap();
    assert_one_line_error(&switchpush(&["objects", "show", huge.to_str().unwrap()]), "m across");
    let garbled = dir.join("garbled.json");
    std::fs::write(&garbled, "{ not json").unwrap();
    assert_one_line_error(
        &switchpush(&["objects", "show", garbled.to_str().unwrap()]),
        "garbled.json",
    );
    assert_one_line_error(
        &switchpush(&["objects", "show", dir.join("missing.json").to_str().unwrap()]),
        "missing.json",
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn custom_object_file_gets_generated_push_points() {
    let dir = std::env::temp_dir().join(format!("switchpush-custom-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("u.json");
    // A U shape: the inner corners are concave.
    std::fs::write(
        &file,
        r#"{"name": "u-shape", "polygon": [[0,0],[0.12,0],[0.12,0.1],[0.08,0.1],[0.08,0.04],[0.04,0.04],[0.04,0.1],[0,0.1]],
            "push_points": {"count": 10}}"#,
    )
    .unwrap();
    let v = stdout_json(&switchpush(&["objects", "show", file.to_str().unwrap(), "--json"]));
    assert_eq!(v["push_points"].as_array().unwrap().len(), 10);
    // The slot between the arms is 40 mm wide: its floor (y = 0.04, 0.04 < x < 0.08)
    // is reachable only in its middle 16 mm by a 12 mm disk.
    for p in v["push_points"].as_array().unwrap() {
        let (x, y) = (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap());
        if (y - 0.04).abs() < 1e-9 {
            assert!(
                (0.052 - 3e-4..=0.068 + 3e-4).contains(&x),
                "unreachable slot point at x = {x}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn episode_json_has_the_documented_shape() {
    let dir = std::env::temp_dir().join(format!("switchpush-episode-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("ep.svg");
    let v = stdout_json(&switchpush(&[
        "episode",
        "--object",
        "T",
        "--from",
        "-0.1,0.1,-2.356",
        "--method",
        "sp-mpc",
        "--selector",
        "greedy",
        "--json",
        "--svg",
        svg.to_str().unwrap(),
    ]));
    assert_eq!(v["success"], true);
    for key in [
        "decisions",
        "control_steps",
        "switches",
        "path_length",
        "angle_path",
        "pusher_travel",
        "sim_time_s",
        "wall_time_s",
    ] {
        assert!(v[key].is_number(), "{key} missing");
    }
    assert!(v["mpc_solve_us"]["median"].as_f64().unwrap() > 0.0);
    assert!(v["mpc_solve_us"]["max"].as_f64().unwrap() >= v["mpc_solve_us"]["median"].as_f64().unwrap());
    let fp = v["final_pose"].as_array().unwrap();
    assert!(fp[0].as_f64().unwrap().hypot(fp[1].as_f64().unwrap()) < 0.015);
    let rounds = v["rounds"].as_array().unwrap();
    assert_eq!(rounds.len() as u64, v["decisions"].as_u64().unwrap());
    assert_eq!(rounds.last().unwrap()["end"], "goal");
    for r in rounds {
        assert!((1..=6).contains(&r["point"].as_u64().unwrap()));
        assert!(r["steps"].is_u64());
    }
    let traj = v["trajectory"].as_array().unwrap();
    assert!(traj.len() > rounds.len());
    assert_eq!(traj[0]["pose"], serde_json::json!([-0.1, 0.1, -2.356]));
    for t in traj {
        assert_eq!(t["pose"].as_array().unwrap().len(), 3);
        assert_eq!(t["pusher"].as_array().unwrap().len(), 2);
        assert!(t["round"].is_u64() && t["t"].is_number());
    }
    let drawing = std::fs::read_to_string(&svg).unwrap();
    assert!(drawing.starts_with("<svg") && drawing.contains("success"));
    std::fs::remove_dir_all(&dir).ok();

    // SP-PP with a planar pusher also runs and reports its primitives.
    let v = stdout_json(&switchpush(&[
        "episode",
        "--object",
        "L",
        "--from",
        "0.1,0.1,0",
        "--method",
        "sp-pp",
        "--selector",
        "fixed:1",
        "--planar",
        "--json",
        "--no-trajectory",
    ]));
    assert!(v.get("trajectory").is_none());
    assert!(
        v["rounds"]
            .as_array()
            .unwrap()
            .iter()
            .all(|r| r["end"] == "primitive_done" || r["end"] == "out_of_workspace")
    );
    assert_eq!(v["mpc_solve_us"]["median"], 0.0);
}

#[test]
fn eval_json_summarises_the_episodes() {
    let eval = || {
        stdout_json(&switchpush(&[
            "eval",
            "--object",
            "trapezoid",
            "--episodes",
            "4",
            "--seed",
            "3",
            "--selector",
            "random",
            "--json",
        ]))
    };
    let v = eval();
    assert_eq!(v["episodes"], 4);
    let rate = v["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate) && (rate * 4.0).fract() == 0.0);
    assert!(v["decisions"]["mean"].as_f64().unwrap() >= 1.0);
    assert!(v["decisions"]["p90"].as_f64().unwrap() >= 1.0);
    for key in ["path_length", "angle_path", "switches", "sim_time_s"] {
        assert!(v[key]["mean"].is_number(), "{key}");
    }
    // Same seed, same numbers.
    let again = eval();
    assert_eq!(v["decisions"], again["decisions"]);
    assert_eq!(v["path_length"], again["path_length"]);
    assert_one_line_error(&switchpush(&["eval", "--object", "T", "--episodes", "0"]), "--episodes");
    assert_one_line_error(
        &switchpush(&["eval", "--object", "T", "--selector", "clever"]),
        "--selector",
    );
    assert_one_line_error(
        &switchpush(&["eval", "--object", "T", "--selector", "fixed:9"]),
        "push point 9",
    );
}

/// Issue 13: `train --method ddpg-her` writes a DDPG-HER model file that
/// `eval` and `episode` run; the method without such a model is refused.
#[test]
fn the_ddpg_her_baseline_trains_and_its_model_runs_in_eval_and_episode() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("t.json");
    let config = dir.path().join("c.json");
    std::fs::write(
        &config,
        r#"{"hidden": [16, 16], "batch_size": 32, "episode_steps": 20, "cycles_per_epoch": 2, "updates_per_cycle": 2}"#,
    )
    .unwrap();
    let m = model.to_str().unwrap();
    let v = stdout_json(&switchpush(&[
        "train",
        "--object",
        "T",
        "--method",
        "ddpg-her",
        "--epochs",
        "2",
        "--eval-episodes",
        "3",
        "--config",
        config.to_str().unwrap(),
        "--out",
        m,
        "--json",
    ]));
    assert_eq!(
        (v["method"].as_str(), v["epochs"].as_u64()),
        (Some("ddpg-her"), Some(2)),
        "{v}"
    );
    assert_eq!(v["final_eval"]["episodes"], 3);
    let text = std::fs::read_to_string(&model).unwrap();
    assert!(text.contains("\"switchpush-ddpg-her-model\""));
    let e = stdout_json(&switchpush(&[
        "eval",
        "--object",
        "T",
        "--model",
        m,
        "--episodes",
        "3",
        "--seed",
        "7",
        "--json",
    ]));
    assert_eq!(e["episodes"], 3);
    assert!(e["selector"].as_str().unwrap().starts_with("DDPG-HER model"), "{e}");
    // The same starts and seeds as training's final evaluation: the same rate.
    assert_eq!(e["success_rate"], v["final_eval"]["success_rate"]);
    let ep = stdout_json(&switchpush(&[
        "episode",
        "--object",
        "T",
        "--from",
        "0.1,0.1,0",
        "--model",
        m,
        "--json",
    ]));
    assert_eq!(ep["switches"], 0);
    assert_eq!(ep["decisions"], ep["control_steps"]);
    assert!(ep["trajectory"].as_array().unwrap().len() > 1);
    // Another object's model, and the method without a model.
    assert_one_line_error(
        &switchpush(&["eval", "--object", "L", "--model", m, "--episodes", "2"]),
        "object",
    );
    assert_one_line_error(
        &switchpush(&["eval", "--object", "T", "--method", "ddpg-her", "--episodes", "2"]),
        "--method ddpg-her: needs --model",
    );
    // --resume continues from the checkpoint beside the model and ends as
    // an uninterrupted run would: the same weights.
    let c = config.to_str().unwrap();
    let train = |out: &str, epochs: &str, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--object",
            "T",
            "--method",
            "ddpg-her",
            "--epochs",
            epochs,
            "--eval-episodes",
            "0",
            "--config",
            c,
            "--out",
            out,
            "--json",
        ];
        args.extend(extra);
        switchpush(&args)
    };
    let v = stdout_json(&train(m, "3", &["--resume"]));
    assert_eq!(v["epochs"], 3, "{v}");
    let whole = dir.path().join("whole.json");
    stdout_json(&train(whole.to_str().unwrap(), "3", &[]));
    let weights = |p: &std::path::Path| {
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        v["weights"].as_str().unwrap().to_string()
    };
    assert_eq!(weights(&model), weights(&whole));
    // Another seed, and no checkpoint to resume from.
    assert_one_line_error(&train(m, "4", &["--resume", "--seed", "9"]), "--seed");
    let none = dir.path().join("none.json");
    assert_one_line_error(&train(none.to_str().unwrap(), "4", &["--resume"]), "--resume");
}

/// Issue 13: `repro` writes its runs, curves and report, and a rerun in
/// the same directory resumes: finished runs are read back, not retrained.
#[test]
fn repro_writes_the_report_and_resumes_finished_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let o = out.to_str().unwrap();
    let args = [
        "repro",
        "all",
        "--out",
        o,
        "--objects",
        "T",
        "--seeds",
        "1",
        "--dqn-epochs",
        "1",
        "--ddpg-epochs",
        "1",
        "--curve-episodes",
        "2",
    ];
    let first = switchpush(&args);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    for f in [
        "plan.json",
        "report.md",
        "fig8/curves.csv",
        "fig8/T-epochs.svg",
        "fig8/T-time.svg",
        "fig8/runs/T-sp-mpc-s1.json",
        "fig8/runs/T-sp-pp-s1.json",
        "fig8/runs/T-ddpg-her-s1.json",
        "models/T-ddpg-her-s1.json",
        "fig10/table.md",
        "fig10/cases/T-sp-mpc-s1.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(out.join("fig8/curves.csv")).unwrap();
    // A header and one epoch of each method.
    assert_eq!(csv.lines().count(), 4, "{csv}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in ["Fig. 8", "Fig. 10", "SP-MPC", "DDPG-HER", "0.066 m", "10.4 rad"] {
        assert!(report.contains(needle), "the report lacks {needle:?}");
    }
    let cases: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fig10/cases/T-sp-mpc-s1.json")).unwrap()).unwrap();
    assert_eq!(cases.as_array().unwrap().len(), 3);
    // A rerun reads the runs back: byte for byte the same files.
    let run = std::fs::read(out.join("fig8/runs/T-ddpg-her-s1.json")).unwrap();
    let again = switchpush(&args);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert_eq!(std::fs::read(out.join("fig8/runs/T-ddpg-her-s1.json")).unwrap(), run);
    assert_eq!(std::fs::read_to_string(out.join("fig8/curves.csv")).unwrap(), csv);
    // A DDPG-HER model trained elsewhere runs Fig. 10's cases beside the
    // curve run's, in rows of its own.
    let ddpg = out.join("models/T-ddpg-her-s1.json");
    let given = format!("T={}", ddpg.display());
    let with = |flag: &str| {
        let mut a = args.to_vec();
        a.extend(["--ddpg-model", flag]);
        switchpush(&a)
    };
    let g = with(&given);
    assert!(g.status.success(), "{}", String::from_utf8_lossy(&g.stderr));
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    // Both the curve run's own cases and the given model's.
    for case in ["position", "angle", "combined"] {
        for label in ["DDPG-HER", "DDPG-HER (given model)"] {
            let row = format!("| T | {case} | {label} |");
            assert_eq!(report.matches(&row).count(), 1, "{row}: {report}");
        }
    }
    assert!(report.contains(&format!("T: `{}`", ddpg.display())), "{report}");
    assert!(out.join("fig10/T-ddpg-her-given-angle.svg").is_file());
    // Bad values name the flag: no `=`, an object outside the plan, a
    // model that is not DDPG-HER's.
    assert_one_line_error(&with("T"), "--ddpg-model");
    assert_one_line_error(&with(&format!("L={}", ddpg.display())), "--ddpg-model");
    let dqn = out.join("models/T-sp-mpc-s1.json");
    assert_one_line_error(&with(&format!("T={}", dqn.display())), "--ddpg-model");
    // Another plan in the same directory is refused, naming --out.
    let mut other = args.to_vec();
    let last = other.len() - 1;
    other[last] = "3";
    assert_one_line_error(&switchpush(&other), "--out");
}
