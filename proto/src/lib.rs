//! Generated protobuf messages and gRPC stubs for every Dyad service.
//!
//! Never edit generated code: change the `.proto` files under `proto/dyad/` instead.
#![allow(clippy::all, missing_docs)]

/// Encoded `FileDescriptorSet` of every Dyad proto, for gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/dyad_descriptor.bin"));

pub mod names;
pub mod study;

/// Fully qualified gRPC service names, as health and reflection report them.
pub mod service_names {
    pub const DEVICE: &str = "dyad.device.v1.DeviceSimulator";
    pub const RECORDS: &str = "dyad.records.v1.Records";
    pub const ASSESSMENT: &str = "dyad.assessment.v1.Assessment";
    pub const COMMS: &str = "dyad.comms.v1.CommsTrainer";
    pub const TASKS: &str = "dyad.tasks.v1.TaskLibrary";
    pub const GAIT: &str = "dyad.gait.v1.Gait";
    pub const CLINIC: &str = "dyad.clinic.v1.Clinic";
    pub const REPORTS: &str = "dyad.clinic.v1.Reports";
}

pub mod common {
    pub mod v1 {
        tonic::include_proto!("dyad.common.v1");
    }
}
pub mod device {
    pub mod v1 {
        tonic::include_proto!("dyad.device.v1");
    }
}
pub mod records {
    pub mod v1 {
        tonic::include_proto!("dyad.records.v1");
    }
}
pub mod assessment {
    pub mod v1 {
        tonic::include_proto!("dyad.assessment.v1");
    }
}
pub mod comms {
    pub mod v1 {
        tonic::include_proto!("dyad.comms.v1");
    }
}
pub mod tasks {
    pub mod v1 {
        tonic::include_proto!("dyad.tasks.v1");
    }
}
pub mod gait {
    pub mod v1 {
        tonic::include_proto!("dyad.gait.v1");
    }
}
pub mod clinic {
    pub mod v1 {
        tonic::include_proto!("dyad.clinic.v1");
    }
}
