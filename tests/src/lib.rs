//! `dyad-tests`: a harness that starts every Dyad service on 127.0.0.1:0, in this process,
//! each on its own port and speaking real gRPC, over a real SQLite file in a temporary
//! directory. Nothing of ours is mocked.

use dyad_cli::platform::{self, Platform};
use dyad_kit::auth::{Caller, Role};
use dyad_proto::{assessment, clinic, device, records};
use tonic::transport::Channel;

pub use dyad_cli::platform::SERVICES;

/// A running platform and clients for it.
pub struct Harness {
    pub platform: Platform,
    /// Holds the records database; removed when the harness is dropped.
    pub dir: tempfile::TempDir,
}

/// A clinician, the role that runs sessions.
pub fn clinician() -> Caller {
    Caller {
        actor: "test-clinician".into(),
        role: Role::Clinician,
    }
}

/// An admin, the role that reads the audit log.
pub fn admin() -> Caller {
    Caller {
        actor: "test-admin".into(),
        role: Role::Admin,
    }
}

impl Harness {
    /// Starts every service on 127.0.0.1:0.
    pub async fn start() -> anyhow::Result<Harness> {
        dyad_kit::telemetry::init();
        let dir = tempfile::tempdir()?;
        let platform = platform::start(platform::Config::loopback(dir.path())).await?;
        Ok(Harness { platform, dir })
    }

    pub async fn channel(&self, service: &str) -> anyhow::Result<Channel> {
        Ok(Channel::from_shared(self.platform.url(service))?
            .connect()
            .await?)
    }

    pub async fn clinic(&self) -> anyhow::Result<clinic::v1::clinic_client::ClinicClient<Channel>> {
        Ok(clinic::v1::clinic_client::ClinicClient::new(
            self.channel("gateway").await?,
        ))
    }

    pub async fn records(
        &self,
    ) -> anyhow::Result<records::v1::records_client::RecordsClient<Channel>> {
        Ok(
            records::v1::records_client::RecordsClient::new(self.channel("records").await?)
                .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES),
        )
    }

    pub async fn assessment(
        &self,
    ) -> anyhow::Result<assessment::v1::assessment_client::AssessmentClient<Channel>> {
        Ok(assessment::v1::assessment_client::AssessmentClient::new(
            self.channel("assessment").await?,
        ))
    }

    pub async fn device(
        &self,
    ) -> anyhow::Result<device::v1::device_simulator_client::DeviceSimulatorClient<Channel>> {
        Ok(
            device::v1::device_simulator_client::DeviceSimulatorClient::new(
                self.channel("device-sim").await?,
            ),
        )
    }

    /// Stops every service and reports the first failure.
    pub async fn stop(self) -> anyhow::Result<()> {
        self.platform.stop().await
    }
}
