//! The start of `nfft run`: open the link, wait for the vehicle, read its parameters, check
//! it is set up for the bridge, then start telemetry. Every step is bounded in time and a
//! refusal says what to fix. What it returns is what the estimator → allocation → uplink
//! tasks plug into.

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use crate::link::{
    self, preflight, LinkConfig, LinkError, LinkHandle, LinkStatus, OutputParams, ParamReadout,
    ParamTarget, PreflightFailure, VehicleRequirements,
};
use crate::telemetry::{spawn_telemetry, Sample, TelemetryConfig, TelemetryHealth};

#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("no HEARTBEAT from vehicle system {system} on {address} within {waited_s:.0} s (last link error: {last_error})")]
    NoVehicle {
        system: u8,
        address: String,
        waited_s: f64,
        last_error: String,
    },
    #[error(transparent)]
    Preflight(#[from] PreflightFailure),
}

#[derive(Debug, Clone)]
pub struct StartupConfig {
    pub link: LinkConfig,
    pub telemetry: TelemetryConfig,
    pub requirements: VehicleRequirements,
    pub connect_timeout: Duration,
    /// Bound on the bounded sample channel to the estimator.
    pub sample_capacity: usize,
}

/// A vehicle that passed the pre-flight checks, with its link and telemetry running.
pub struct ConnectedVehicle {
    pub link: LinkHandle,
    pub link_task: JoinHandle<()>,
    pub link_status: watch::Receiver<LinkStatus>,
    /// Every telemetry sample, in arrival order (the estimator's input).
    pub samples: mpsc::Receiver<Sample>,
    pub telemetry_health: watch::Receiver<TelemetryHealth>,
    pub telemetry_task: JoinHandle<()>,
    pub params: ParamReadout,
    pub output: OutputParams,
    /// The autopilot's component id, for commands.
    pub vehicle_component: u8,
}

pub async fn connect_and_check(config: StartupConfig) -> Result<ConnectedVehicle, StartupError> {
    let address = config.link.address.to_string();
    let system = config.link.target_system;
    let (link, link_task) = link::spawn(config.link)?;
    let link_status = link.status();
    if !link.wait_connected(config.connect_timeout).await {
        let last_error = link_status
            .borrow()
            .last_error
            .clone()
            .unwrap_or_else(|| "none".into());
        link_task.abort();
        return Err(StartupError::NoVehicle {
            system,
            address,
            waited_s: config.connect_timeout.as_secs_f64(),
            last_error,
        });
    }
    let vehicle_component = link_status.borrow().vehicle_component.unwrap_or(1);
    let params = link::read_params(
        &link,
        ParamTarget {
            system,
            component: vehicle_component,
            ..ParamTarget::default()
        },
        &config.requirements.param_names(),
    )
    .await?;
    let output = match preflight::check(&params, &config.requirements) {
        Ok(o) => o,
        Err(e) => {
            link_task.abort();
            return Err(e.into());
        }
    };
    let (tx, samples) = mpsc::channel(config.sample_capacity);
    let telemetry = TelemetryConfig {
        target_system: system,
        target_component: vehicle_component,
        ..config.telemetry
    };
    let (telemetry_health, telemetry_task) = spawn_telemetry(&link, telemetry, tx);
    Ok(ConnectedVehicle {
        link,
        link_task,
        link_status,
        samples,
        telemetry_health,
        telemetry_task,
        params,
        output,
        vehicle_component,
    })
}
