//! The Plan call's request and response (`plan.proto`).

use super::{Pose, Vec2};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// `PlanRequest`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct PlanRequest {
    /// A registered object's name.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub object: String,
    /// 0 (or absent) for the object's latest version.
    pub object_version: u32,
    /// The object's pose now.
    #[schema(required = true)]
    pub pose: Option<Pose>,
    /// The goal pose.
    #[schema(required = true)]
    pub goal: Option<Pose>,
    /// A model version id or alias choosing the push point; empty for the
    /// greedy selector.
    pub model: String,
    /// A push point id (1 to 64) to plan with; 0 to let the selector choose.
    #[schema(maximum = 64)]
    pub push_point: u32,
}

/// `PlanResponse`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct PlanResponse {
    pub push_point: u32,
    pub q_values: Vec<f64>,
    pub inputs: Vec<Vec2>,
    pub predicted: Vec<Pose>,
    pub at_goal: bool,
    pub solve_us: f64,
    pub pusher_start: Vec2,
}
