//! Quickstart: against a running `switchpush serve`, list the objects,
//! train a small model for the T block, watch the task and print the model
//! version it produced.
//!
//! ```text
//! switchpush serve &
//! cargo run -p switchpush-sdk --example quickstart
//! ```
//!
//! `SWITCHPUSH_URL` (default `http://127.0.0.1:50051`) and
//! `SWITCHPUSH_TOKEN` (a client token, if the server has any) select the
//! server.

use std::time::Duration;
use switchpush_sdk::proto::{self as pb, task_event::Event};
use switchpush_sdk::{Client, SdkError};
use tokio_stream::StreamExt;

#[tokio::main]
async fn main() -> Result<(), SdkError> {
    let url = std::env::var("SWITCHPUSH_URL").unwrap_or_else(|_| "http://127.0.0.1:50051".into());
    let token = std::env::var("SWITCHPUSH_TOKEN").ok().filter(|t| !t.is_empty());
    let client = Client::connect(&url, token).await?;

    for o in client.list_objects().await? {
        println!("object {} v{}: {} push points", o.name, o.version, o.push_points.len());
    }

    let config = serde_json::json!({
        "episodes_per_epoch": 4,
        "optimizer": {"kind": "adam", "learning_rate": 1e-3},
        "eval_episodes": 10,
    });
    let task = client
        .submit_train(pb::TrainSpec {
            object: "T".into(),
            method: pb::Method::SpMpc as i32,
            seed: 1,
            epochs: 3,
            config_json: config.to_string(),
            ..Default::default()
        })
        .await?;
    println!("submitted task {}", task.id);

    let mut events = client.watch_task(&task.id, 0);
    while let Some(event) = events.next().await {
        match event?.event {
            Some(Event::State(s)) => println!("state {:?}", pb::TaskState::try_from(s).unwrap_or_default()),
            Some(Event::Epoch(m)) => println!(
                "epoch {}: success {:.2}, ε {:.2}, loss {:.4}",
                m.epoch, m.success_rate, m.epsilon, m.loss
            ),
            Some(Event::Episode(e)) => println!("episode success={}", e.success),
            Some(Event::ProgressJson(j)) => println!("progress {j}"),
            None => {}
        }
    }

    let task = client.wait_for_task(&task.id, Duration::from_secs(10)).await?;
    if task.model_version.is_empty() {
        println!("task ended {:?}: {}", task.state(), task.error);
        return Ok(());
    }
    let model = client.get_model(&task.model_version).await?;
    println!(
        "model {} for {} v{}: {} bytes, sha256 {}\nmetrics {}",
        model.id, model.object, model.object_version, model.size_bytes, model.sha256, model.metrics_json
    );
    Ok(())
}
