//! Model version types (`models.proto`): a stored version, the listing,
//! an alias to set, and a version to store.

use super::Method;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// `ModelVersion`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ModelVersion {
    pub id: String,
    pub object: String,
    pub object_version: u32,
    pub method: Method,
    pub seed: u64,
    pub hyperparameters_json: String,
    pub metrics_json: String,
    pub parent_id: String,
    pub sha256: String,
    pub size_bytes: u64,
    pub aliases: Vec<String>,
    pub task_id: String,
    pub created_unix_ms: i64,
}

/// `ListModelsResponse`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ModelList {
    pub models: Vec<ModelVersion>,
}

/// `SetAliasRequest` body (REST: the id is in the path).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SetAlias {
    /// 1 to 64 letters, digits, '-', '_' or '.', e.g. `production`.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub alias: String,
}

/// A model version to store ([`crate::store::Store::insert_model_version`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NewModelVersion {
    pub object: String,
    pub object_version: u32,
    pub method: Method,
    pub seed: u64,
    pub hyperparameters_json: String,
    pub metrics_json: String,
    pub parent_id: Option<String>,
    pub weights: Vec<u8>,
    /// When given, checked against the sha256 the store computes.
    pub expected_sha256: Option<String>,
    pub task_id: Option<String>,
    /// The lease of the training task that uploads it: checked in the
    /// transaction that stores the version (and `task_id` taken from it).
    pub lease_id: Option<String>,
}
