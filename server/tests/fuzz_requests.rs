//! Fuzzing every request the service parses from outside (issue 11): the
//! REST bodies (RegisterObject, SubmitTask with its training configuration
//! in both forms, PlanRequest, SetAlias), the same requests as gRPC
//! messages decoded from mutated protobuf bytes, a worker's uploaded
//! episode JSON, and a training task's config_json on its own. Inputs are
//! valid examples mutated ([`switchpush_testkit::json_input`],
//! [`switchpush_testkit::bytes_input`]) or random, run through the same
//! parse-then-[`Api`] path the front ends take, on a real SQLite store.
//!
//! Asserted for every input: no panic; the outcome is a result or an error
//! that is the client's (never INTERNAL or UNKNOWN), names a field, and
//! fits the error caps (message ≤ 1 KiB, field ≤ 256 bytes); the request
//! allocates at most 64 MiB. The unmutated examples are accepted, so the
//! accepting paths are exercised too.
//!
//! Cases: `SWITCHPUSH_FUZZ_CASES` (default 128 per target, 32 for Plan,
//! which runs the planner); the coverage-guided run is `fuzz/`.

use proptest::prelude::*;
use prost::Message;
use serde_json::{Value, json};
use std::sync::OnceLock;
use switchpush_proto::v1 as pb;
use switchpush_server::api::Api;
use switchpush_server::convert;
use switchpush_server::rest::parse_body;
use switchpush_server::types::*;
use switchpush_server::{ApiError, Store, StoreOptions};
use switchpush_testkit::{Meter, bytes_input, config, json_input};
use tonic::Code;

#[global_allocator]
static ALLOC: Meter = Meter;

/// The most one request may allocate.
const MAX_REQUEST_BYTES: usize = 64 << 20;

/// One store and runtime for every case (a fresh SQLite file per test
/// binary run).
struct Fixture {
    rt: tokio::runtime::Runtime,
    api: Api,
    /// A task for episode uploads, and a model version for aliases.
    task: Task,
    model_id: String,
    _dir: tempfile::TempDir,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let (api, task, model_id) = rt.block_on(async {
            let store = Store::open(&dir.path().join("fuzz.db"), StoreOptions::default())
                .await
                .unwrap();
            let api = Api::new(store.clone(), 30);
            let task = api
                .submit_task(&parse_body::<SubmitTask>(submit_examples()[1].to_string().as_bytes()).unwrap())
                .await
                .unwrap();
            let model_id = store_model(&store, &api).await;
            (api, task, model_id)
        });
        Fixture {
            rt,
            api,
            task,
            model_id,
            _dir: dir,
        }
    })
}

/// A model version of T, trained for one epoch by a leased train task.
async fn store_model(store: &Store, api: &Api) -> String {
    use switchpush_core::learn::{TrainConfig as CoreTrain, Trainer};
    let submit = parse_body::<SubmitTask>(br#"{"train": {"object": "T", "epochs": 1}}"#).unwrap();
    api.submit_task(&submit).await.unwrap();
    let lease = store
        .lease("fuzz", &[TaskKind::Train], 30)
        .await
        .unwrap()
        .expect("the train task");
    let object = switchpush_core::Object::builtin("T").unwrap();
    let trainer = Trainer::new(
        object,
        switchpush_core::executor::ExecConfig::default(),
        CoreTrain::default(),
        1,
    )
    .unwrap();
    let bytes = serde_json::to_vec(&trainer.model_file(None).unwrap()).unwrap();
    api.upload_model(&lease.lease_id, &bytes, "").await.unwrap().id
}

/// The checks every outcome passes.
fn check<T>(what: &str, r: Result<T, ApiError>) -> Result<(), TestCaseError> {
    if let Err(e) = r {
        prop_assert!(
            !matches!(e.code, Code::Internal | Code::Unknown | Code::DataLoss),
            "{what}: the server's fault ({:?}): {} {}",
            e.code,
            e.field,
            e.message
        );
        prop_assert!(
            !e.field.is_empty(),
            "{what}: no field named: {:?} {}",
            e.code,
            e.message
        );
        let c = e.capped();
        prop_assert!(c.message.len() <= 1024 && c.field.len() <= 256, "{what}: over the caps");
    }
    Ok(())
}

/// Runs a request on the fixture's runtime with its allocation measured.
fn run<T>(what: &str, f: impl std::future::Future<Output = Result<T, ApiError>>) -> Result<(), TestCaseError> {
    let fx = fixture();
    let (r, peak) = Meter::peak_during(|| fx.rt.block_on(f));
    prop_assert!(peak <= MAX_REQUEST_BYTES, "{what}: {peak} bytes allocated");
    check(what, r)
}

fn object_examples() -> Vec<Value> {
    vec![
        json!({"name": "square", "polygon": [{"x": 0, "y": 0}, {"x": 0.1, "y": 0}, {"x": 0.1, "y": 0.1}, {"x": 0, "y": 0.1}]}),
        json!({"name": "wedge", "polygon": [{"x": -0.05, "y": -0.04}, {"x": 0.06, "y": -0.04}, {"x": 0, "y": 0.07}],
               "com": {"x": 0.0, "y": 0.0}, "h": 0.03, "pusher_radius": 0.01}),
    ]
}

fn config_examples() -> Vec<Value> {
    vec![
        json!({"gamma": 0.9, "batch_size": 32, "episodes_per_epoch": 4, "net": {"hidden": [16, 16]},
               "eval_episodes": 10, "eval_seed": 3}),
        json!({"goal": [0.0, 0.0, 0.0], "start_margin": 0.05, "replay_capacity": 1000, "double_q": true}),
    ]
}

fn submit_examples() -> Vec<Value> {
    vec![
        json!({"train": {"object": "T", "epochs": 2, "seed": 4, "config_json": config_examples()[0].to_string()}}),
        json!({"evaluate": {"object": "T", "selector": "greedy", "episodes": 3, "seed": 1,
                            "goal_position_tolerance": 0.01, "goal_angle_tolerance": 0.05}}),
        json!({"train": {"object": "L", "epochs": 1, "config": {"gamma": 0.95, "batch_size": 16,
                         "net": {"hidden": [8]}, "goal": {"x": 0, "y": 0, "theta": 0}}}}),
        json!({"live_episode": {"cell_id": "lab1", "object": "T", "goal": {"x": 0, "y": 0, "theta": 0},
                                "goal_position_tolerance": 0.003}, "idempotency_key": "k1"}),
    ]
}

fn plan_examples() -> Vec<Value> {
    vec![
        json!({"object": "T", "pose": {"x": -0.1, "y": 0.1, "theta": -2.3}, "goal": {"x": 0, "y": 0, "theta": 0}}),
        json!({"object": "L", "pose": {"x": 0.1, "y": 0.0, "theta": 1.0}, "goal": {"x": 0, "y": 0, "theta": 0},
               "push_point": 2}),
    ]
}

fn episode_examples() -> Vec<Value> {
    vec![json!({"success": true, "decisions": 2, "path_length": 0.2,
                "trajectory": [{"t": 0.0, "pose": [0.1, 0.1, 0.0], "pusher": [0.0, 0.1], "round": 0},
                               {"t": 0.5, "pose": [0.0, 0.0, 0.0], "pusher": [-0.05, 0.0], "round": 1}],
                "rounds": [{"push_point": 1}]})]
}

#[test]
fn the_unmutated_examples_are_accepted() {
    let fx = fixture();
    fx.rt.block_on(async {
        for e in object_examples() {
            fx.api
                .register_object(&parse_body(e.to_string().as_bytes()).unwrap())
                .await
                .unwrap();
        }
        for e in submit_examples() {
            fx.api
                .submit_task(&parse_body(e.to_string().as_bytes()).unwrap())
                .await
                .unwrap();
        }
        for e in plan_examples() {
            fx.api
                .plan(&parse_body(e.to_string().as_bytes()).unwrap())
                .await
                .unwrap();
        }
        fx.api.set_alias(&fx.model_id, "production").await.unwrap();
    });
    for e in episode_examples() {
        let up = UploadEpisode {
            episode_json: e.to_string(),
            index: Some(0),
            ..Default::default()
        };
        switchpush_server::episodes::new_episode(&fx.task, &up).unwrap();
    }
}

proptest! {
    #![proptest_config(config(128))]

    #[test]
    fn rest_register_object(body in json_input(object_examples())) {
        let fx = fixture();
        match parse_body::<RegisterObject>(body.as_bytes()) {
            Ok(r) => run("register_object", fx.api.register_object(&r))?,
            Err(e) => check("RegisterObject body", Err::<(), _>(e))?,
        }
    }

    #[test]
    fn rest_submit_task(body in json_input(submit_examples())) {
        let fx = fixture();
        match parse_body::<SubmitTask>(body.as_bytes()) {
            Ok(r) => run("submit_task", fx.api.submit_task(&r))?,
            Err(e) => check("SubmitTask body", Err::<(), _>(e))?,
        }
    }

    #[test]
    fn training_config_json(cfg in json_input(config_examples())) {
        let fx = fixture();
        let body = json!({"train": {"object": "T", "epochs": 1, "config_json": cfg}});
        let r = parse_body::<SubmitTask>(body.to_string().as_bytes()).unwrap();
        run("submit_task config_json", fx.api.submit_task(&r))?;
    }

    #[test]
    fn rest_set_alias(body in json_input(vec![json!({"alias": "production"}), json!({"alias": "v2.candidate"})])) {
        let fx = fixture();
        match parse_body::<SetAlias>(body.as_bytes()) {
            Ok(r) => run("set_alias", fx.api.set_alias(&fx.model_id, &r.alias))?,
            Err(e) => check("SetAlias body", Err::<(), _>(e))?,
        }
    }

    #[test]
    fn worker_episode_json(episode in json_input(episode_examples()), index in proptest::option::of(0u32..5)) {
        let fx = fixture();
        let up = UploadEpisode { episode_json: episode, index, ..Default::default() };
        let (r, peak) = Meter::peak_during(|| switchpush_server::episodes::new_episode(&fx.task, &up));
        prop_assert!(peak <= MAX_REQUEST_BYTES);
        check("new_episode", r)?;
    }

    #[test]
    fn grpc_messages(
        object in bytes_input(vec![pb::RegisterObjectRequest {
            name: "g".into(),
            polygon: vec![pb::Vec2 { x: 0.0, y: 0.0 }, pb::Vec2 { x: 0.1, y: 0.0 }, pb::Vec2 { x: 0.0, y: 0.1 }],
            ..Default::default()
        }.encode_to_vec()]),
        submit in bytes_input(vec![pb::SubmitTaskRequest {
            spec: Some(pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
                object: "T".into(), episodes: 2, ..Default::default()
            })),
            ..Default::default()
        }.encode_to_vec(), pb::SubmitTaskRequest {
            spec: Some(pb::submit_task_request::Spec::Train(pb::TrainSpec {
                object: "T".into(), epochs: 1,
                config: Some(pb::TrainConfig { gamma: Some(0.9), batch_size: Some(8), ..Default::default() }),
                ..Default::default()
            })),
            ..Default::default()
        }.encode_to_vec()]),
    ) {
        let fx = fixture();
        if let Ok(r) = pb::RegisterObjectRequest::decode(object.as_slice()) {
            run("grpc register_object", fx.api.register_object(&convert::register_in(&r)))?;
        }
        if let Ok(r) = pb::SubmitTaskRequest::decode(submit.as_slice()) {
            match convert::submit_in(&r) {
                Ok(s) => run("grpc submit_task", fx.api.submit_task(&s))?,
                Err(e) => check("SubmitTaskRequest", Err::<(), _>(e))?,
            }
        }
    }
}

proptest! {
    #![proptest_config(config(32))]

    #[test]
    fn rest_plan(body in json_input(plan_examples())) {
        let fx = fixture();
        match parse_body::<PlanRequest>(body.as_bytes()) {
            Ok(r) => run("plan", fx.api.plan(&r))?,
            Err(e) => check("PlanRequest body", Err::<(), _>(e))?,
        }
    }
}
