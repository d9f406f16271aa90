//! Typed errors of the core crate. Every message names the field or input
//! that is wrong, so that a CLI or an API can pass it on unchanged.

use thiserror::Error;

/// A polygon that cannot be a pushable footprint.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GeometryError {
    #[error("polygon: needs at least 3 vertices, got {0}")]
    TooFewVertices(usize),
    #[error("polygon: at most {max} vertices are supported, got {got}")]
    TooManyVertices { got: usize, max: usize },
    #[error("polygon: vertex {index} has a non-finite coordinate ({x}, {y})")]
    NonFinite { index: usize, x: f64, y: f64 },
    #[error("polygon: vertices {a} and {b} coincide (zero-length edge)")]
    DuplicateVertex { a: usize, b: usize },
    #[error("polygon: edges {a} and {b} intersect; the polygon must be simple")]
    SelfIntersecting { a: usize, b: usize },
    #[error("polygon: area is zero (all vertices collinear)")]
    ZeroArea,
    #[error("polygon: the object is {size_m} m across; a pushable object must be between {min_m} m and {max_m} m")]
    BadSize { size_m: f64, min_m: f64, max_m: f64 },
}

/// An object description that is inconsistent.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ObjectError {
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    #[error("name: must be 1 to 64 characters of letters, digits, '-', '_' or '.', got {0:?}")]
    BadName(String),
    #[error("pusher_radius: must be finite and in (0, 0.1] m, got {0}")]
    BadPusherRadius(f64),
    #[error("h: must be finite and positive, got {0}")]
    BadH(f64),
    #[error("com: ({x}, {y}) is not inside the polygon")]
    ComOutside { x: f64, y: f64 },
    #[error("com: coordinates must be finite")]
    ComNonFinite,
    #[error(
        "push_points[{index}]: ({x}, {y}) is {distance_m:.4} m from the boundary; it must lie on it (within {tolerance_m} m)"
    )]
    PushPointOffBoundary {
        index: usize,
        x: f64,
        y: f64,
        distance_m: f64,
        tolerance_m: f64,
    },
    #[error(
        "push_points[{index}]: ({x}, {y}) is {distance_m:.4} m from vertex {vertex}; a push point must be at least {min_m} m from a vertex"
    )]
    PushPointAtVertex {
        index: usize,
        x: f64,
        y: f64,
        vertex: usize,
        distance_m: f64,
        min_m: f64,
    },
    #[error(
        "push_points[{index}]: ({x}, {y}) cannot be reached by a pusher of radius {radius_m} m (it sits in a concave corner)"
    )]
    PushPointUnreachable {
        index: usize,
        x: f64,
        y: f64,
        radius_m: f64,
    },
    #[error("push_points[{index}]: coordinates must be finite")]
    PushPointNonFinite { index: usize },
    #[error("push_points: {0}")]
    BadPushPointCount(String),
    #[error(
        "push_points: only {fit} push points fit on the reachable contour at the given spacing, {asked} were asked for"
    )]
    NotEnoughContour { asked: usize, fit: usize },
    #[error("object: unknown built-in object {name:?}; known objects are {known}")]
    UnknownObject { name: String, known: String },
}

/// A simulator set-up that cannot run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    #[error("{field}: {message}")]
    BadConfig { field: &'static str, message: String },
    #[error("push point: no push point with id {id}; this object has ids {known}")]
    UnknownPushPoint { id: u32, known: String },
    #[error("{field}: must be finite, got {value}")]
    NonFinite { field: &'static str, value: f64 },
}
