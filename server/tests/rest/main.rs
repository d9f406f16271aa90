//! The REST API: the same data as gRPC, error JSON naming the field, auth,
//! strict bodies, task events as server-sent events, idempotent object
//! registration, and the OpenAPI document.
//!
//! - `resources`: each resource's routes read and write what gRPC does;
//!   re-registering an object returns its latest version.
//! - `errors`: error JSON naming the field, auth, the loopback `Host` check.
//! - `validation`: strict bodies, checked training configurations, capped
//!   echoed values, refused query parameters.
//! - `events`: task events as server-sent events.
//! - `openapi`: the OpenAPI document.

#[path = "../common/mod.rs"]
mod common;

mod errors;
mod events;
mod openapi;
mod resources;
mod validation;

use common::*;
use serde_json::Value;

const T: Option<&str> = Some(CLIENT_TOKEN);

fn error_of(v: &Value) -> (&str, &str, &str) {
    (
        v["error"]["code"].as_str().unwrap_or(""),
        v["error"]["field"].as_str().unwrap_or(""),
        v["error"]["message"].as_str().unwrap_or(""),
    )
}
