//! Live episodes against the simulated cell (gateway-sim, rapier3d), end
//! to end over loopback zenoh with multicast scouting off.
//!
//! - `greedy_live_episode_reaches_the_goal_on_the_rapier_cell`: an in-process
//!   cell, `switchpush live`'s executor, the object pushed to the goal.
//! - `killed_cell_process_halts_within_200_ms_and_aborts_after_a_second`:
//!   `switchpush cell-sim` as a child process, SIGKILLed mid-episode; the
//!   controller publishes HALT within 200 ms (it holds on paused mocap and
//!   heartbeats) and, the cell staying silent past the 1 s lost limit, ends
//!   the episode aborted with the reason.
//! - `live_cli_prints_the_episode_json`: `switchpush live --json` against a
//!   child `switchpush cell-sim`.
//! - `live_episode_task_through_the_service`: server, worker and cell in one
//!   test; a live-episode task submitted through the SDK, the object pushed
//!   to the goal, the episode stored live with its trajectory.

use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};
use switchpush_cell::msg::{CommandMode, PusherCommand};
use switchpush_cell::{CellKeys, ZenohOptions, decode};
use switchpush_core::executor::{EpisodeEnd, ExecConfig, GreedySelector};
use switchpush_core::{Object, Pose};
use switchpush_gateway_sim::{SimCell, SimCellConfig, free_loopback_endpoint};
use switchpush_worker::live::{CellLink, LiveConfig, run_live_ddpg_episode, run_live_episode};
use zenoh::Wait;

/// Runs `f` on a thread and fails the test if it takes longer than `limit`.
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).expect("the step did not finish in time")
}

fn controller(endpoint: &str) -> zenoh::Session {
    ZenohOptions {
        connect: vec![endpoint.into()],
        ..Default::default()
    }
    .open_blocking()
    .unwrap()
}

/// A child `switchpush cell-sim`, killed on drop.
struct CellProcess(Child);

impl CellProcess {
    fn start(cell: &str, endpoint: &str, from: &str) -> CellProcess {
        let child = Command::new(env!("CARGO_BIN_EXE_switchpush"))
            .args([
                "cell-sim",
                "--cell",
                cell,
                "--object",
                "T",
                "--from",
                from,
                "--zenoh-listen",
                endpoint,
                "--lifted",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        CellProcess(child)
    }
}

impl Drop for CellProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Opens a link, retrying while the cell process starts.
fn open_link(session: &zenoh::Session, cell: &str) -> CellLink {
    let give_up = Instant::now() + Duration::from_secs(30);
    loop {
        match CellLink::open(session, cell, LiveConfig::default()) {
            Ok(l) => return l,
            Err(e) if Instant::now() > give_up => panic!("cell never came up: {e}"),
            Err(_) => {}
        }
    }
}

#[test]
fn greedy_live_episode_reaches_the_goal_on_the_rapier_cell() {
    let endpoint = free_loopback_endpoint().unwrap();
    let object = Object::builtin("T").unwrap();
    let mut config = SimCellConfig::new("e2e1", object.clone(), [0.1, 0.1, 0.0]);
    config.pusher_lifted = true;
    let cell = SimCell::start_with(
        config,
        &ZenohOptions {
            listen: vec![endpoint.clone()],
            ..Default::default()
        },
    )
    .unwrap();
    let session = controller(&endpoint);
    let (episode, _latency) = within(Duration::from_secs(120), move || {
        let mut link = open_link(&session, "e2e1");
        let mut sel = GreedySelector;
        let e = run_live_episode(
            &mut link,
            &object,
            Pose::new(0.0, 0.0, 0.0),
            &mut sel,
            ExecConfig::default(),
        )
        .unwrap();
        (e.episode, e.latency)
    });
    let truth = cell.true_pose();
    assert!(episode.success, "{:?}: {:?}", episode.end, episode.abort_reason);
    // Judged on the cell's true pose, not only on what mocap said.
    assert!(truth[0].hypot(truth[1]) < 0.015 + 0.002, "true final pose {truth:?}");
    assert!(truth[2].abs() < 0.0436 + 0.01, "true final angle {}", truth[2]);
    assert!(episode.trajectory.len() > 10);
    cell.stop().unwrap();
}

/// Issue 13: a DDPG-HER policy on a cell: every action is one PUSH_STEP,
/// as many as its episode budget, and the episode ends as a simulated one
/// does.
#[test]
fn a_ddpg_her_policy_streams_its_actions_to_the_cell() {
    use switchpush_core::learn::ddpg::{DdpgConfig, DdpgTrainer};
    let endpoint = free_loopback_endpoint().unwrap();
    let object = Object::builtin("T").unwrap();
    let mut config = SimCellConfig::new("ddpg1", object.clone(), [0.1, 0.1, 0.0]);
    config.pusher_lifted = true;
    let cell = SimCell::start_with(
        config,
        &ZenohOptions {
            listen: vec![endpoint.clone()],
            ..Default::default()
        },
    )
    .unwrap();
    // A barely trained actor: what is checked is the loop, not the skill.
    let tiny = DdpgConfig {
        hidden: vec![8, 8],
        episode_steps: 12,
        cycles_per_epoch: 1,
        updates_per_cycle: 0,
        test_episodes: 0,
        ..DdpgConfig::default()
    };
    let mut t = DdpgTrainer::new(
        object.clone(),
        ExecConfig::default(),
        tiny,
        DdpgTrainer::default_targets(),
        3,
    )
    .unwrap();
    t.train_epoch(false).unwrap();
    let policy = t.policy();
    let session = controller(&endpoint);
    let live = within(Duration::from_secs(120), move || {
        let mut link = open_link(&session, "ddpg1");
        run_live_ddpg_episode(
            &mut link,
            &object,
            Pose::new(0.0, 0.0, 0.0),
            &policy,
            ExecConfig::default(),
        )
        .unwrap()
    });
    let e = &live.episode;
    assert_eq!(e.abort_reason, None);
    assert_eq!(e.end, switchpush_core::executor::EpisodeEnd::DecisionLimit, "{e:?}");
    assert_eq!((e.control_steps, e.decisions, e.rounds.len()), (12, 12, 0));
    // Every step was a command on the link, and the pusher went somewhere.
    assert!(live.latency.count >= 12, "{:?}", live.latency);
    assert!(e.pusher_travel > 0.0);
    assert_eq!(e.trajectory.len(), 13);
    cell.stop().unwrap();
}

#[test]
fn killed_cell_process_halts_within_200_ms_and_aborts_after_a_second() {
    let endpoint = free_loopback_endpoint().unwrap();
    let mut cell = CellProcess::start("kill1", &endpoint, "-0.1,0.1,-2.356");
    let session = controller(&endpoint);
    // Record this controller's own commands (zenoh delivers them locally).
    let halts: Arc<Mutex<Vec<Instant>>> = Arc::default();
    let h = halts.clone();
    let keys = CellKeys::new("kill1").unwrap();
    let _sub = session
        .declare_subscriber(keys.command)
        .callback(move |s| {
            if let Ok(c) = decode::<PusherCommand>(&s.payload().to_bytes())
                && c.mode == CommandMode::Halt as i32
            {
                h.lock().unwrap().push(Instant::now());
            }
        })
        .wait()
        .unwrap();
    let object = Object::builtin("T").unwrap();
    let s2 = session.clone();
    let episode = thread::spawn(move || {
        let mut link = open_link(&s2, "kill1");
        let mut sel = GreedySelector;
        let e = run_live_episode(
            &mut link,
            &object,
            Pose::new(0.0, 0.0, 0.0),
            &mut sel,
            ExecConfig::default(),
        );
        (e.unwrap().episode, Instant::now())
    });
    // Let the episode get going, then kill the cell like a crash.
    thread::sleep(Duration::from_secs(4));
    let killed = Instant::now();
    cell.0.kill().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    thread::spawn(move || {
        let _ = tx.send(episode.join());
    });
    let (episode, ended) = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("episode did not end")
        .unwrap();
    thread::sleep(Duration::from_millis(50));
    let halt = halts
        .lock()
        .unwrap()
        .iter()
        .copied()
        .find(|t| *t >= killed)
        .expect("no HALT after the kill");
    eprintln!(
        "killed cell: HALT {:?} and episode end {:?} after the kill",
        halt - killed,
        ended - killed
    );
    assert_eq!(episode.end, EpisodeEnd::Aborted, "{:?}", episode.abort_reason);
    let reason = episode.abort_reason.unwrap();
    assert!(
        reason.starts_with("stale mocap") || reason.starts_with("cell lost"),
        "{reason}"
    );
    assert!(
        halt - killed < Duration::from_millis(200),
        "HALT {:?} after the kill",
        halt - killed
    );
    assert!(
        ended - killed > Duration::from_millis(900) && ended - killed < Duration::from_millis(1500),
        "aborted {:?} after the kill (lost limit 1 s)",
        ended - killed
    );
    assert!(episode.decisions >= 1, "the episode had not started when the cell died");
}

#[test]
fn live_cli_prints_the_episode_json() {
    let endpoint = free_loopback_endpoint().unwrap();
    let _cell = CellProcess::start("cli1", &endpoint, "0.1,0.1,0");
    let out = within(Duration::from_secs(180), move || {
        Command::new(env!("CARGO_BIN_EXE_switchpush"))
            .args([
                "live",
                "--cell",
                "cli1",
                "--object",
                "T",
                "--to",
                "0,0,0",
                "--selector",
                "greedy",
            ])
            .args([
                "--zenoh-connect",
                &endpoint,
                "--connect-timeout-ms",
                "20000",
                "--json",
                "--no-trajectory",
            ])
            .output()
            .unwrap()
    });
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["success"], true, "{v}");
    assert_eq!(v["live"]["cell"], "cli1");
    assert!(v["live"]["latency_us"]["count"].as_u64().unwrap() > 5);
    assert!(v["decisions"].as_u64().unwrap() >= 1);
    assert!(v.get("trajectory").is_none());
}

/// Server, worker and a simulated cell in one test: a live-episode task
/// submitted through the SDK pushes the T to the goal on the rapier cell,
/// and the episode is stored, marked live, with its trajectory.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn live_episode_task_through_the_service() {
    use switchpush_sdk::Client;
    use switchpush_sdk::proto as pb;
    async fn step<T>(what: &str, secs: u64, f: impl std::future::Future<Output = T>) -> T {
        tokio::time::timeout(Duration::from_secs(secs), f)
            .await
            .unwrap_or_else(|_| panic!("{what}: timed out"))
    }
    let dir = std::env::temp_dir().join(format!("switchpush-live-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut config = switchpush_server::ServerConfig::new(dir.join("service.db"));
    config.client_tokens = vec!["c".into()];
    config.worker_tokens = vec!["w".into()];
    let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("http://{}", grpc.local_addr().unwrap());
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(switchpush_server::serve(config, grpc, http, async move {
        let _ = stop_rx.await;
    }));

    // The cell, on its own zenoh endpoint.
    let endpoint = free_loopback_endpoint().unwrap();
    let object = Object::builtin("T").unwrap();
    let mut cell_config = SimCellConfig::new("svc1", object, [0.1, 0.1, 0.0]);
    cell_config.pusher_lifted = true;
    let cell = {
        let ep = endpoint.clone();
        tokio::task::spawn_blocking(move || {
            SimCell::start_with(
                cell_config,
                &ZenohOptions {
                    listen: vec![ep],
                    ..Default::default()
                },
            )
            .unwrap()
        })
        .await
        .unwrap()
    };

    // A worker that leases live tasks and reaches the cell.
    let mut w = switchpush_worker::WorkerConfig::new(url.clone());
    w.token = Some("w".into());
    w.live_episodes = true;
    w.zenoh = ZenohOptions {
        connect: vec![endpoint],
        ..Default::default()
    };
    w.poll_interval = Duration::from_millis(100);
    let (wstop_tx, wstop_rx) = tokio::sync::oneshot::channel::<()>();
    let worker = tokio::spawn(switchpush_worker::run(w, async move {
        let _ = wstop_rx.await;
    }));

    let client = step("connect", 10, async {
        loop {
            if let Ok(c) = Client::connect(&url, Some("c".into())).await {
                return c;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    let task = step(
        "submit",
        10,
        client.submit_live_episode(pb::LiveEpisodeSpec {
            cell_id: "svc1".into(),
            object: "T".into(),
            object_version: 0,
            goal: Some(pb::Pose {
                x: 0.0,
                y: 0.0,
                theta: 0.0,
            }),
            model: String::new(),
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done = step(
        "the live task",
        180,
        client.wait_for_task(&task.id, Duration::from_secs(180)),
    )
    .await
    .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    let result: serde_json::Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(result["success"], true, "{result}");
    assert_eq!(result["cell"], "svc1");

    let episodes = step("episodes", 10, client.all_episodes(&task.id)).await.unwrap();
    assert_eq!(episodes.len(), 1);
    let e = step("episode", 10, client.get_episode(&episodes[0].id)).await.unwrap();
    assert!(e.live && e.success && e.abort_reason.is_empty());
    assert_eq!(e.cell_id, "svc1");
    assert!(e.trajectory.len() > 10, "{} trajectory points", e.trajectory.len());
    // The object really is at the goal: the cell's own physics says so.
    let truth = cell.true_pose();
    assert!(truth[0].hypot(truth[1]) < 0.017, "true final pose {truth:?}");

    let _ = wstop_tx.send(());
    step("worker stop", 20, worker).await.unwrap().unwrap();
    let _ = stop_tx.send(());
    step("server stop", 20, server).await.unwrap().unwrap();
    tokio::task::spawn_blocking(move || cell.stop().unwrap()).await.unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
