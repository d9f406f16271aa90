//! # switchpush-cell
//!
//! The cell protocol on zenoh, shared by the controllers (the worker's live
//! executor, `switchpush live`) and the simulated cell (`gateway-sim`):
//!
//! - [`keys`]: the key expressions of one cell, `switchpush/cells/{cell_id}/…`;
//! - [`codec`]: protobuf encoding, decoding and validation of the messages
//!   of `proto/switchpush/cell/v1/cell.proto` (re-exported as [`msg`]);
//! - [`session`]: a zenoh configuration that is safe by default: peer mode,
//!   loopback endpoints, multicast scouting off;
//! - [`check`]: a conformance checker that drives any cell through the
//!   protocol and reports what conforms (`switchpush cell-check`).
//!
//! `docs/cell-protocol.md` is the document a lab implements against; this
//! crate is its reference in Rust.

pub mod check;
pub mod codec;
pub mod keys;
pub mod session;

/// The messages of the cell protocol (`package switchpush.cell.v1`).
pub use switchpush_proto::cell::v1 as msg;

pub use check::{CHECKS, Check, CheckOptions, CheckReport, Outcome, check_cell};
pub use codec::{
    Bounds, CellError, SPEED_TOLERANCE, Validate, cell_status, check_command, decode, effective_height, encode,
    halt_cause, pusher_height,
};
pub use keys::CellKeys;
pub use session::{TlsFiles, ZenohOptions};

/// The protocol version this crate speaks.
pub const PROTOCOL_VERSION: msg::ProtocolVersion = msg::ProtocolVersion::ProtocolVersion1;
