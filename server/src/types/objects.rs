//! Object types (`objects.proto`): a registration, the immutable versions
//! it makes with their push points, and the object listing.

use super::Vec2;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// `RegisterObjectRequest`. Registering a spec equal to the object's
/// latest version returns that version (no new one); anything else is the
/// next version.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RegisterObject {
    /// 1 to 64 letters, digits, '-', '_' or '.'; not a built-in's name.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub name: String,
    /// Footprint vertices in {B} (m) in order, either orientation: a simple
    /// polygon of 3 to 1024 vertices.
    #[schema(required = true, min_items = 3, max_items = 1024)]
    pub polygon: Vec<Vec2>,
    /// Centre of mass in {B} (m), inside the footprint; the area centroid
    /// when absent.
    pub com: Option<Vec2>,
    /// Limit-surface h override (m), positive; derived from the footprint
    /// when absent.
    #[schema(exclusive_minimum = 0.0)]
    pub h: Option<f64>,
    /// Pusher radius (m), above 0 and at most 0.1; 0.012 when absent.
    #[schema(exclusive_minimum = 0.0, maximum = 0.1)]
    pub pusher_radius: Option<f64>,
    /// Push points on the boundary (m), at most 64, numbered 1, 2, ... in
    /// this order; when empty, `generate_push_points` are generated.
    #[schema(max_items = 64)]
    pub push_points: Vec<Vec2>,
    /// Push points to generate evenly along the contour, 0 to 64 (0: 6).
    #[schema(maximum = 64)]
    pub generate_push_points: u32,
}

/// `PushPoint`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PushPoint {
    pub id: u32,
    pub position: Vec2,
    pub normal: Vec2,
}

/// `ObjectVersion`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ObjectVersion {
    pub name: String,
    pub version: u32,
    pub polygon: Vec<Vec2>,
    pub com: Vec2,
    pub h: f64,
    pub h_derived: bool,
    pub pusher_radius: f64,
    pub push_points: Vec<PushPoint>,
    pub area: f64,
    pub builtin: bool,
    pub created_unix_ms: i64,
}

/// `ListObjectsResponse`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ObjectList {
    pub objects: Vec<ObjectVersion>,
}
