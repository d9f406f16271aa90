//! The service's data types, shared by the store, the gRPC services and the
//! REST API.
//!
//! Each mirrors a message of `proto/switchpush/v1/` with the proto's field
//! names (snake_case), so the REST JSON of a value is the proto message as
//! JSON: enums by their proto value names (`"TASK_STATE_QUEUED"`), a oneof
//! as the one field that is set (`{"train": {...}}`), 64-bit integers as JSON
//! numbers. [`crate::convert`] maps them to and from the prost types.
//!
//! Request types deny unknown fields (`"pusher_raduis"` is an error naming
//! it, not ignored), and their OpenAPI schemas declare what the server
//! enforces: `required` fields, bounds (`minimum` / `maximum`), string
//! lengths and the name pattern ([`NAME_PATTERN`]).

mod episodes;
mod events;
mod models;
mod objects;
mod plan;
mod tasks;
mod train_config;
mod workers;

pub use episodes::*;
pub use events::*;
pub use models::*;
pub use objects::*;
pub use plan::*;
pub use tasks::*;
pub use train_config::*;
pub use workers::*;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The names of objects, aliases and cells: 1 to 64 letters, digits, '-',
/// '_' or '.' ([`crate::store::valid_name`]).
pub const NAME_PATTERN: &str = "^[A-Za-z0-9._-]{1,64}$";

/// A point or vector in the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

/// A planar pose (x, y, theta) of {B} in {W}.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Which switching-pushing method runs the rounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
pub enum Method {
    #[default]
    #[serde(rename = "METHOD_UNSPECIFIED")]
    Unspecified,
    #[serde(rename = "METHOD_SP_MPC", alias = "sp_mpc", alias = "sp-mpc")]
    SpMpc,
    #[serde(rename = "METHOD_SP_PP", alias = "sp_pp", alias = "sp-pp")]
    SpPp,
    /// The data-driven baseline: DDPG with hindsight experience replay.
    #[serde(rename = "METHOD_DDPG_HER", alias = "ddpg_her", alias = "ddpg-her")]
    DdpgHer,
}

impl Method {
    /// The store's name (`sp_mpc`, `sp_pp`, `ddpg_her`); unspecified is
    /// SP-MPC.
    pub fn as_db(self) -> &'static str {
        match self {
            Method::SpPp => "sp_pp",
            Method::DdpgHer => "ddpg_her",
            _ => "sp_mpc",
        }
    }

    pub fn from_db(s: &str) -> Method {
        match s {
            "sp_pp" => Method::SpPp,
            "ddpg_her" => Method::DdpgHer,
            _ => Method::SpMpc,
        }
    }
}
