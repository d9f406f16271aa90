//! Compiles `switchpush/v1/*.proto` and the cell protocol
//! `switchpush/cell/v1/cell.proto` with protox (pure Rust, no system
//! protoc) and generates prost messages and tonic clients and servers. The
//! encoded file descriptor set is written out for gRPC reflection.

use std::path::PathBuf;

const PROTOS: [&str; 7] = [
    "switchpush/v1/common.proto",
    "switchpush/v1/objects.proto",
    "switchpush/v1/tasks.proto",
    "switchpush/v1/models.proto",
    "switchpush/v1/plan.proto",
    "switchpush/v1/worker.proto",
    "switchpush/cell/v1/cell.proto",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    let fds = protox::compile(PROTOS, ["."])?;
    let fds_path = out.join("switchpush_descriptor.bin");
    std::fs::write(&fds_path, protox::prost::Message::encode_to_vec(&fds))?;
    tonic_prost_build::configure()
        .skip_protoc_run()
        .file_descriptor_set_path(&fds_path)
        .compile_protos(&PROTOS, &["."])?;
    for p in PROTOS {
        println!("cargo:rerun-if-changed={p}");
    }
    Ok(())
}
