//! `switchpush live-eval`: the sim-to-cell transfer test and the live
//! control loop's latency, in one process.
//!
//! Starts `--cells` simulated cells (gateway-sim, rapier3d physics) on one
//! loopback zenoh session and serves them all from one controller session,
//! as one worker serving several cells: one thread per cell runs live
//! episodes (the paper's three canonical cases, then `--random` random
//! starts) one after another, resetting its cell between episodes. Prints
//! the success rates and the latency from a mocap sample's arrival to the
//! command computed on it leaving.
//!
//! With `--randomize SEED` every episode gets its own cell whose physics
//! and mocap are drawn by `Variation::draw(SEED + episode index)` (the
//! index in the printed order: the canonical cases, then the random
//! starts), so the same SEED gives the same labs whatever the number of
//! cells; the drawn variation is printed with each episode.

use super::common::{ExecArgs, ToleranceArgs, check_ddpg_method, ddpg_policy, model_or_selector, tolerance_json};
use crate::args;
use anyhow::{Context, Result, anyhow};
use clap::Args;
use serde_json::json;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use switchpush_cell::ZenohOptions;
use switchpush_cell::msg::CellReset;
use switchpush_cell::msg::Workspace;
use switchpush_core::Pose;
use switchpush_core::eval::{CANONICAL_CASES, EvalConfig, starts};
use switchpush_core::executor::Executor;
use switchpush_core::learn::{TrainConfig, Trainer};
use switchpush_gateway_sim::{SimCell, SimCellConfig, Variation, VariationPart, free_loopback_endpoint, park_position};
use switchpush_worker::live::{
    CellLink, LatencyStats, LiveConfig, LiveEpisode, LiveError, run_live_ddpg_episode, run_live_episode,
};
use switchpush_worker::threads::{JobPriority, spawn_job};

#[derive(Args)]
pub struct LiveEvalArgs {
    /// Built-in object name or JSON object file.
    #[arg(long)]
    object: String,
    /// A model file from `switchpush train` (trained in the quasi-static simulator).
    #[arg(long, value_name = "FILE", conflicts_with = "selector")]
    model: Option<PathBuf>,
    /// greedy | random | fixed:ID, when no --model.
    #[arg(long)]
    selector: Option<String>,
    /// Simulated cells served at once.
    #[arg(long, default_value_t = 8)]
    cells: usize,
    /// Random starts after the three canonical cases.
    #[arg(long, default_value_t = 30)]
    random: usize,
    /// Seed of the random starts and of the cells' mocap noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Mocap rate of the cells (Hz).
    #[arg(long = "mocap-hz", default_value_t = 120.0)]
    mocap_hz: f64,
    /// Mocap position noise (m, standard deviation).
    #[arg(long = "mocap-noise", default_value_t = 0.0005)]
    mocap_noise: f64,
    /// The cells' pusher speed limit (m/s).
    #[arg(long = "max-speed", default_value_t = 0.1)]
    max_speed: f64,
    /// Draw each episode's physics and mocap (friction, pressure, table
    /// friction field, CoM offset, PD pusher, mocap noise/latency/jitter/
    /// drops) with Variation::draw(SEED + episode index); overrides
    /// --mocap-noise.
    #[arg(long, value_name = "SEED")]
    randomize: Option<u64>,
    /// With --randomize, vary only these parts (the rest nominal):
    /// friction, pressure, field, com, pd, mocap; e.g. --vary pd,mocap.
    #[arg(long, value_name = "PART,...", value_delimiter = ',', requires = "randomize")]
    vary: Option<Vec<VariationPart>>,
    /// A frictionless pusher on the cells (μ_c = 0 in their physics; the
    /// controller's model keeps --mu-c).
    #[arg(long)]
    frictionless: bool,
    /// A square table of this side (m) centred on the origin: the cells'
    /// workspace and the starts' (the paper's is 0.5). Default: the cells'
    /// 0.6 m workspace, starts in the core's 0.5 m one.
    #[arg(long, value_name = "SIDE", value_parser = crate::args::finite)]
    table: Option<f64>,
    /// The goal of every episode, X,Y,THETA (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", value_parser = args::pose, default_value = "0,0,0")]
    goal: Pose,
    #[command(flatten)]
    exec: ExecArgs,
    #[command(flatten)]
    tolerance: ToleranceArgs,
    /// Train a policy for the object on a background job thread of this
    /// process (as the worker runs a train task: its own OS thread at nice
    /// +10) for as long as the episodes run, to measure the live loop's
    /// timing with training beside it.
    #[arg(long = "train-beside")]
    train_beside: bool,
    /// Run only these episodes (their indices in the JSON's `index`: 0–2
    /// the canonical cases, then the random starts) with the same starts;
    /// with --randomize also the same physics and mocap seed as in the
    /// full run, to replay a failure.
    #[arg(long, value_name = "INDEX,...", value_delimiter = ',')]
    only: Option<Vec<usize>>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Run the cells' and the controller's zenoh sessions over mutual TLS
    /// (one certificate for both, valid for 127.0.0.1), to measure its cost.
    #[command(flatten)]
    tls: super::live::TlsArgs,
}

struct Outcome {
    index: usize,
    variation: Option<Variation>,
    case: String,
    start: [f64; 3],
    /// Declared by the controller, on mocap.
    success: bool,
    /// Judged on the cell's true final pose with the same tolerances.
    true_success: bool,
    end: String,
    abort_reason: Option<String>,
    decisions: usize,
    path_length: f64,
    wall_time_s: f64,
    final_error_mm: f64,
    final_angle_error_deg: f64,
    rounds: Vec<switchpush_core::executor::Round>,
    estimate: Option<switchpush_core::executor::ModelEstimate>,
    latencies: Vec<Duration>,
    parts: Vec<[Duration; 3]>,
}

/// What pushes in an episode: a push-point selector (SP-MPC, SP-PP) or a
/// DDPG-HER policy.
enum Controller {
    Select(Box<dyn switchpush_core::executor::Selector>),
    Ddpg(Box<switchpush_core::learn::ddpg::DdpgPolicy>),
}

impl Controller {
    fn run(
        &mut self,
        link: &mut CellLink,
        object: &switchpush_core::Object,
        goal: switchpush_core::Pose,
        config: switchpush_core::executor::ExecConfig,
    ) -> Result<LiveEpisode, LiveError> {
        match self {
            Controller::Select(sel) => run_live_episode(link, object, goal, sel.as_mut(), config),
            Controller::Ddpg(p) => run_live_ddpg_episode(link, object, goal, p, config),
        }
    }
}

pub fn run(a: LiveEvalArgs) -> Result<()> {
    // Every abort is also a WARN line on stderr (RUST_LOG to see more).
    super::serve::init_tracing_or("warn");
    if a.cells == 0 || a.cells > 64 {
        anyhow::bail!("--cells: must be 1 to 64, got {}", a.cells);
    }
    let object = args::load_object(&a.object)?;
    let mut config = a.exec.config()?;
    a.tolerance.apply(&mut config);
    let goal = a.goal;
    let table = match a.table {
        Some(side) if side > 0.0 && side <= 10.0 => {
            let h = side / 2.0;
            config.sim.workspace = switchpush_core::sim::Workspace {
                min: [-h, -h],
                max: [h, h],
            };
            Some(Workspace {
                x_min: -h,
                x_max: h,
                y_min: -h,
                y_max: h,
            })
        }
        Some(side) => anyhow::bail!("--table: must be in (0, 10] m, got {side}"),
        None => None,
    };
    // --planar (from the executor's flags) makes the cells planar too.
    let planar = matches!(config.relocation, switchpush_core::relocation::RelocationMode::Planar);
    config.pusher_speed = config.pusher_speed.min(a.max_speed);
    // A DDPG-HER model (its actions stream as PUSH_STEPs), or a selector.
    let ddpg = match &a.model {
        Some(path) => ddpg_policy(path, &object)?,
        None => None,
    };
    check_ddpg_method(&a.exec, ddpg.is_some())?;
    let make_selector = |i: u64| -> Result<Controller> {
        Ok(match &ddpg {
            Some(p) => Controller::Ddpg(Box::new(p.clone())),
            None => Controller::Select(model_or_selector(
                a.model.as_deref(),
                a.selector.as_deref(),
                &object,
                config.method,
                a.seed + i,
            )?),
        })
    };
    // Fail now, not on a cell thread, if the selector cannot be made.
    make_selector(0)?;
    // The episodes: canonical cases, then random starts as `switchpush eval` draws them.
    let exec = Executor::new(object.clone(), config)?;
    let mut cases: VecDeque<(usize, String, [f64; 3])> = CANONICAL_CASES
        .iter()
        .enumerate()
        .map(|(k, (n, p))| (k, n.to_string(), *p))
        .collect();
    let eval = EvalConfig {
        episodes: a.random,
        seed: a.seed,
        goal,
        ..EvalConfig::default()
    };
    for (i, (p, _)) in starts(&exec, &eval)?.into_iter().enumerate() {
        cases.push_back((CANONICAL_CASES.len() + i, format!("random-{i}"), p.as_array()));
    }
    if let Some(only) = &a.only {
        if let Some(bad) = only.iter().find(|i| **i >= cases.len()) {
            anyhow::bail!(
                "--only: episode {bad} does not exist (this run has 0 to {})",
                cases.len() - 1
            );
        }
        cases.retain(|(i, _, _)| only.contains(i));
    }
    let total = cases.len();
    // The cell's true final pose against the goal: (position m, angle rad).
    let true_error = |truth: [f64; 3]| {
        let d = Pose::new(truth[0], truth[1], truth[2]);
        (
            (d.x - goal.x).hypot(d.y - goal.y),
            switchpush_core::geometry::wrap_angle(d.theta - goal.theta).abs(),
        )
    };
    // One episode's record: what the controller declared, and the truth.
    let outcome =
        |index: usize, variation: Option<Variation>, case: String, start: [f64; 3], e: LiveEpisode, truth: [f64; 3]| {
            let (p, t) = true_error(truth);
            let ep = e.episode;
            Outcome {
                index,
                variation,
                case,
                start,
                success: ep.success,
                true_success: p <= config.goal_position && t <= config.goal_angle,
                end: format!("{:?}", ep.end),
                abort_reason: ep.abort_reason,
                decisions: ep.decisions,
                path_length: ep.path_length,
                wall_time_s: ep.wall_time_s,
                final_error_mm: p * 1e3,
                final_angle_error_deg: t.to_degrees(),
                rounds: ep.rounds,
                estimate: ep.estimate,
                latencies: e.latencies,
                parts: e.latency_parts,
            }
        };
    let cases = Arc::new(Mutex::new(cases));

    // The cells on one session listening on loopback; the controller on another.
    let (tls, mut endpoint) = (a.tls.files(), free_loopback_endpoint()?);
    if tls.is_some() {
        endpoint = endpoint.replacen("tcp/", "tls/", 1);
    }
    let cell_session = ZenohOptions {
        listen: vec![endpoint.clone()],
        tls: tls.clone(),
        ..Default::default()
    }
    .open_blocking()?;
    let controller = ZenohOptions {
        connect: vec![endpoint.clone()],
        tls,
        ..Default::default()
    }
    .open_blocking()?;
    // A cell's configuration; `variation` (randomised episodes) replaces
    // the mocap noise and the physics.
    let cell_config = |id: &str, start: [f64; 3], variation: Option<&Variation>, seed: u64| {
        let mut c = SimCellConfig::new(id, object.clone(), start);
        c.can_lift = !planar;
        c.pusher_lifted = !planar;
        c.max_speed = a.max_speed;
        if let Some(w) = table {
            c.workspace = w;
        }
        c.mocap.rate_hz = a.mocap_hz;
        c.mocap.noise_xy = a.mocap_noise;
        c.mocap.noise_theta = a.mocap_noise * 4.0;
        if let Some(v) = variation {
            v.apply(&mut c.physics, &mut c.mocap);
        }
        if a.frictionless {
            c.physics.mu_pusher = 0.0;
        }
        c.mocap.seed = seed;
        c
    };
    // Fixed cells, reset between episodes; with --randomize, one cell per
    // episode (started with its drawn physics) instead.
    let mut cells = Vec::new();
    if a.randomize.is_none() {
        for i in 0..a.cells {
            let c = cell_config(
                &format!("eval{i}"),
                [0.0, 0.0, 0.0],
                None,
                a.seed.wrapping_add(i as u64),
            );
            cells.push(SimCell::start(c, cell_session.clone()).with_context(|| format!("starting cell eval{i}"))?);
        }
    }
    eprintln!(
        "live-eval: {} episodes of {} on {} simulated cells ({} Hz mocap, {} m/s{}{}), zenoh on {endpoint}",
        total,
        object.name(),
        a.cells,
        a.mocap_hz,
        a.max_speed,
        a.randomize
            .map(|s| format!(", physics randomised from seed {s}"))
            .unwrap_or_default(),
        if a.frictionless { ", frictionless pusher" } else { "" }
    );
    // The training job beside the live episodes, stopped when they end.
    let stop_training = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let training = if a.train_beside {
        let (object, exec, stop) = (object.clone(), config, stop_training.clone());
        let rx = spawn_job(
            "train-beside",
            JobPriority::Background,
            move || -> Result<usize, String> {
                let mut t = Trainer::new(object, exec, TrainConfig::default(), 1).map_err(|e| e.to_string())?;
                let mut epochs = 0;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    t.train_epoch(false).map_err(|e| e.to_string())?;
                    epochs += 1;
                }
                Ok(epochs)
            },
        )?;
        Some(rx)
    } else {
        None
    };
    let wall = Instant::now();
    let results: Arc<Mutex<Vec<Outcome>>> = Arc::default();
    let errors: Arc<Mutex<Vec<String>>> = Arc::default();
    std::thread::scope(|s| {
        for i in 0..a.cells {
            let (cases, results, errors) = (cases.clone(), results.clone(), errors.clone());
            let (controller, object, make_selector) = (&controller, &object, &make_selector);
            let (cell_config, cell_session, vary) = (&cell_config, &cell_session, a.vary.as_deref());
            let Some(seed) = a.randomize else {
                let Some(cell) = cells.get(i) else {
                    continue;
                };
                s.spawn(move || {
                    let run = || -> Result<()> {
                        let id = cell.keys().cell_id.clone();
                        let mut link = CellLink::open(controller, &id, LiveConfig::default())?;
                        let mut n = 0u64;
                        loop {
                            let Some((index, case, start)) = cases.lock().map_err(|_| anyhow!("poisoned"))?.pop_front()
                            else {
                                return Ok(());
                            };
                            n += 1;
                            // Put the object at the start at rest, the pusher
                            // lifted (or, planar, in the farthest corner).
                            let d = cell.description();
                            let park = park_position(&d.workspace.unwrap_or_default(), d.pusher_radius, start);
                            cell.reset(CellReset {
                                x: start[0],
                                y: start[1],
                                theta: start[2],
                                pusher_x: park[0],
                                pusher_y: park[1],
                                lifted: !planar,
                                seed: (i as u64) << 32 | n,
                            })?;
                            let settled = cell.wait_for(Duration::from_secs(3), |s| {
                                (s.object[0] - start[0]).hypot(s.object[1] - start[1]) < 1e-4 && s.resets >= n
                            });
                            if settled.is_none() {
                                anyhow::bail!("cell {id}: the reset to {start:?} did not take");
                            }
                            // Fresh samples after the reset.
                            std::thread::sleep(Duration::from_millis(50));
                            let mut sel = make_selector(n)?;
                            let e = sel.run(&mut link, object, goal, config)?;
                            let truth = cell.true_pose();
                            results
                                .lock()
                                .map_err(|_| anyhow!("poisoned"))?
                                .push(outcome(index, None, case, start, e, truth));
                        }
                    };
                    if let Err(e) = run()
                        && let Ok(mut errs) = errors.lock()
                    {
                        errs.push(format!("{e:#}"));
                    }
                });
                continue;
            };
            // Randomised: a fresh cell per episode, with its drawn physics.
            s.spawn(move || {
                let run = || -> Result<()> {
                    loop {
                        let Some((index, case, start)) = cases.lock().map_err(|_| anyhow!("poisoned"))?.pop_front()
                        else {
                            return Ok(());
                        };
                        let mut variation = Variation::draw(seed.wrapping_add(index as u64));
                        if let Some(parts) = vary {
                            variation = variation.only(parts);
                        }
                        if a.frictionless {
                            variation = variation.frictionless();
                        }
                        let id = format!("eval{i}-{index}");
                        let mut c = cell_config(&id, start, Some(&variation), seed.wrapping_add(index as u64));
                        c.pusher_start = Some(park_position(&c.workspace, c.physics.pusher_radius, start));
                        // Connect quickly: the link waits for a description.
                        c.description_period_s = 0.1;
                        let cell =
                            SimCell::start(c, cell_session.clone()).with_context(|| format!("starting cell {id}"))?;
                        let mut link = CellLink::open(controller, &id, LiveConfig::default())?;
                        // The object settles in its first 0.1 s; then fresh samples.
                        if cell.wait_for(Duration::from_secs(3), |s| s.time >= 0.2).is_none() {
                            anyhow::bail!("cell {id}: did not start");
                        }
                        let mut sel = make_selector(index as u64 + 1)?;
                        let e = sel.run(&mut link, object, goal, config);
                        let truth = cell.true_pose();
                        drop(link);
                        cell.stop().with_context(|| format!("stopping cell {id}"))?;
                        let e = e?;
                        results.lock().map_err(|_| anyhow!("poisoned"))?.push(outcome(
                            index,
                            Some(variation),
                            case,
                            start,
                            e,
                            truth,
                        ));
                    }
                };
                if let Err(e) = run()
                    && let Ok(mut errs) = errors.lock()
                {
                    errs.push(format!("{e:#}"));
                }
            });
        }
    });
    let wall = wall.elapsed().as_secs_f64();
    for c in cells {
        c.stop()?;
    }
    stop_training.store(true, std::sync::atomic::Ordering::Relaxed);
    let training_epochs = match training {
        Some(rx) => Some(
            rx.blocking_recv()
                .map_err(|_| anyhow!("--train-beside: the training thread went away"))?
                .map_err(|panic| anyhow!("--train-beside: the training job panicked: {panic}"))?
                .map_err(|e| anyhow!("--train-beside: {e}"))?,
        ),
        None => None,
    };
    let errors = errors.lock().map_err(|_| anyhow!("poisoned"))?.clone();
    if !errors.is_empty() {
        anyhow::bail!("live-eval: {}", errors.join("; "));
    }
    let mut results = std::mem::take(&mut *results.lock().map_err(|_| anyhow!("poisoned"))?);
    results.sort_by_key(|r| r.index);
    let all: Vec<Duration> = results.iter().flat_map(|r| r.latencies.iter().copied()).collect();
    let latency = LatencyStats::of(&all);
    let part = |k: usize| {
        LatencyStats::of(
            &results
                .iter()
                .flat_map(|r| r.parts.iter().map(|p| p[k]))
                .collect::<Vec<_>>(),
        )
    };
    let (wake, compute, publish) = (part(0), part(1), part(2));
    let group = |canonical: bool| -> (usize, usize, usize) {
        let g: Vec<&Outcome> = results
            .iter()
            .filter(|r| r.case.starts_with("random") != canonical)
            .collect();
        (
            g.iter().filter(|r| r.success).count(),
            g.iter().filter(|r| r.true_success).count(),
            g.len(),
        )
    };
    let (cs, cts, cn) = group(true);
    let (rs, rts, rn) = group(false);
    // Declared a success the cell's true pose does not bear out.
    let false_declared = results.iter().filter(|r| r.success && !r.true_success).count();
    let n = results.len();
    // Aborts the live loop's timing caused (stale mocap, lost heartbeats,
    // our own late keepalives), as opposed to the physics or the controller.
    let timing_aborts = results
        .iter()
        .filter(|r| {
            // Directly, or as the last of too many interruptions in a row
            // ("more than 3 interruptions in a row; the last: stale mocap …",
            // "relocation interrupted 4 times").
            r.abort_reason.as_deref().is_some_and(|w| {
                w.contains("stale mocap")
                    || w.contains("cell lost")
                    || w.contains("command timeout")
                    || w.starts_with("relocation interrupted")
            })
        })
        .count();
    let true_rate = (cts + rts) as f64 / n.max(1) as f64;
    if a.json {
        let v = json!({
            "object": object.name(),
            "cells": a.cells,
            "planar": planar,
            "mocap_hz": a.mocap_hz,
            "randomize": a.randomize,
            "frictionless": a.frictionless,
            "workspace": table.map(|w| [w.x_min, w.x_max, w.y_min, w.y_max]),
            "goal": goal.as_array(),
            "tolerance": tolerance_json(&config),
            "canonical": {"successes": cs, "true_successes": cts, "episodes": cn},
            "random": {"successes": rs, "true_successes": rts, "episodes": rn, "success_rate": rs as f64 / rn.max(1) as f64},
            "true_success_rate": true_rate,
            "training_epochs_beside": training_epochs,
            "timing_aborts": timing_aborts,
            "false_declared_successes": false_declared,
            "false_declared_rate": false_declared as f64 / n.max(1) as f64,
            "latency_us": latency,
            "latency_parts_us": {"arrival_to_measure": wake, "measure_to_publish": compute, "publish": publish},
            "wall_time_s": wall,
            "episodes": results.iter().map(|r| json!({
                "index": r.index, "case": r.case, "start": r.start, "success": r.success, "true_success": r.true_success, "end": r.end,
                "abort_reason": r.abort_reason, "decisions": r.decisions, "path_length": r.path_length,
                "wall_time_s": r.wall_time_s, "final_error_mm": r.final_error_mm,
                "final_angle_error_deg": r.final_angle_error_deg,
                "rounds": r.rounds,
                "estimate": r.estimate,
                "variation": r.variation.as_ref().map(variation_json),
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string(&v)?);
    } else {
        for r in &results {
            println!(
                "{:<10} from ({:+.3}, {:+.3}, {:+.2}): {:<7}{} {:>2} decisions, path {:.3} m, {:>5.1} s, true final {:.1} mm {:.2}°{}",
                r.case,
                r.start[0],
                r.start[1],
                r.start[2],
                if r.success { "success" } else { "FAILED" },
                match (r.success, r.true_success) {
                    (true, false) => " (NOT true)",
                    (false, true) => " (true at goal)",
                    _ => "",
                },
                r.decisions,
                r.path_length,
                r.wall_time_s,
                r.final_error_mm,
                r.final_angle_error_deg,
                r.abort_reason.as_ref().map(|x| format!(" ({x})")).unwrap_or_default()
            );
            if let Some(v) = &r.variation {
                println!("           physics: {}", v.summary());
            }
        }
        println!(
            "{}: declared canonical {cs}/{cn}, random {rs}/{rn}; true {}/{n} ({true_rate:.3}) at {:.1} mm / {:.2}°, declared but not true {false_declared}, timing aborts {timing_aborts}",
            object.name(),
            cts + rts,
            config.goal_position * 1e3,
            config.goal_angle.to_degrees()
        );
        if let Some(epochs) = training_epochs {
            println!("  beside it, a training job on a nice +10 thread ran {epochs} epochs");
        }
        println!(
            "{}: canonical {cs}/{cn}, random {rs}/{rn} ({:.3}); command latency over {} commands: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; {} cells, wall {:.0} s",
            object.name(),
            rs as f64 / rn.max(1) as f64,
            latency.count,
            latency.p50_us,
            latency.p99_us,
            latency.max_us,
            a.cells,
            wall
        );
        println!(
            "  of which arrival → measured p50 {:.0} / p99 {:.0} µs; measured → publish (MPC step) p50 {:.0} / p99 {:.0} µs; publish call p50 {:.0} / p99 {:.0} µs",
            wake.p50_us, wake.p99_us, compute.p50_us, compute.p99_us, publish.p50_us, publish.p99_us
        );
    }
    Ok(())
}

/// A drawn variation as JSON (every field, SI units).
fn variation_json(v: &Variation) -> serde_json::Value {
    use switchpush_gateway_sim::PusherDrive;
    let p = &v.physics;
    json!({
        "mu_table": v.mu_table,
        "mu_pusher": v.mu_pusher,
        "pressure": p.pressure.map(|g| json!({"direction": g.direction, "strength": g.strength})),
        "friction_field": p.friction_field.map(|f| json!({
            "amplitude": f.amplitude, "wavelength": f.wavelength, "direction": f.direction, "phase": f.phase,
        })),
        "com_offset": p.com_offset,
        "pusher_drive": match p.drive {
            PusherDrive::Kinematic => json!({"mode": "kinematic"}),
            PusherDrive::Pd { kp, kv } => json!({"mode": "pd", "kp": kp, "kv": kv, "lag_s_per_mps": kv / kp}),
        },
        "mocap": {
            "noise_xy": v.mocap_noise_xy, "noise_theta": v.mocap_noise_theta,
            "latency_s": v.mocap_latency_s, "latency_jitter_s": v.mocap_jitter_s, "drop_probability": v.mocap_drop,
        },
    })
}
