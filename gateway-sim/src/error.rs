//! Errors of the simulated cell.

use thiserror::Error;

/// Everything that can go wrong configuring or running a simulated cell.
/// Messages from the network never produce one: a bad command is rejected
/// in the cell's heartbeat, a bad payload is dropped and counted.
#[derive(Debug, Error)]
pub enum SimError {
    /// A setting out of range; `field` names it (e.g. `physics.mass`).
    #[error("{field}: {message}")]
    Config { field: String, message: String },
    /// The object's footprint could not be decomposed into convex parts.
    #[error("object {object}: {message}")]
    Geometry { object: String, message: String },
    /// zenoh refused an operation (opening the session, declaring a key).
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The cell protocol refused something (a bad cell id, endpoint, ...).
    #[error(transparent)]
    Cell(#[from] switchpush_cell::CellError),
    /// The physics thread could not be started, or it panicked.
    #[error("cell thread: {0}")]
    Thread(String),
    /// Finding a free loopback port failed.
    #[error("io: {0}")]
    Io(#[from] std::io::Error),
}

impl SimError {
    pub(crate) fn config(field: impl Into<String>, message: impl Into<String>) -> SimError {
        SimError::Config {
            field: field.into(),
            message: message.into(),
        }
    }

    pub(crate) fn zenoh(e: impl std::fmt::Display) -> SimError {
        SimError::Zenoh(e.to_string())
    }
}
