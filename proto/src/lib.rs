//! # switchpush-proto
//!
//! The generated types, clients and servers of the `switchpush.v1` gRPC
//! API, and the messages of the cell protocol on zenoh. The `.proto` files beside this crate are the contract; see
//! `docs/api.md` for what each call does.

#![allow(clippy::large_enum_variant, clippy::doc_lazy_continuation)]

/// `package switchpush.v1`.
pub mod v1 {
    tonic::include_proto!("switchpush.v1");
}

/// `package switchpush.cell.v1`: the messages a lab cell and a controller
/// exchange over zenoh (docs/cell-protocol.md). Messages only, no services.
pub mod cell {
    pub mod v1 {
        tonic::include_proto!("switchpush.cell.v1");
    }
}

/// The encoded file descriptor set of every `.proto` file, for gRPC
/// reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("switchpush_descriptor");
