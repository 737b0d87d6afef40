//! Compiles every .proto under `dyad/` with protox (pure Rust: no system protoc) and
//! generates prost messages plus tonic clients and servers. The encoded descriptor set is
//! written beside the generated code for gRPC reflection.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = [
        "dyad/common/v1/common.proto",
        "dyad/device/v1/device.proto",
        "dyad/records/v1/records.proto",
        "dyad/assessment/v1/assessment.proto",
        "dyad/assessment/v1/stats.proto",
        "dyad/comms/v1/comms.proto",
        "dyad/tasks/v1/tasks.proto",
        "dyad/gait/v1/gait.proto",
        "dyad/clinic/v1/clinic.proto",
        "dyad/clinic/v1/reports.proto",
    ];
    for f in &files {
        println!("cargo:rerun-if-changed={f}");
    }
    let fds = protox::compile(files, ["."])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("dyad_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds(fds)?;
    Ok(())
}
