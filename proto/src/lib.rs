//! # switchpush-proto
//!
//! The generated types, clients and servers of the `switchpush.v1` gRPC
//! API. The `.proto` files beside this crate are the contract; see
//! `docs/api.md` for what each call does.

#![allow(clippy::large_enum_variant, clippy::doc_lazy_continuation)]

/// `package switchpush.v1`.
pub mod v1 {
    tonic::include_proto!("switchpush.v1");
}

/// The encoded file descriptor set of every `.proto` file, for gRPC
/// reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("switchpush_descriptor");
