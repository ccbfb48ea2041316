//! The start of `nfft run`: open the link, then wait, step by step, for a vehicle that is still
//! booting (its HEARTBEAT, its parameters, its scripts' parameters), and refuse at once one
//! that is set up wrong. A companion is powered with the flight controller and boots faster;
//! the scripts create their parameters seconds after the autopilot first answers, so "not
//! there yet" is normal and only a wrong setting is a reason to stop. Every wait is bounded
//! (or explicitly unbounded) and each step is said once (`run::announce`).
//!
//! The script's first channel ack is the last step; it needs the uplink running, so the
//! bridge waits for it (`run::bridge`), with [`ReadyStep::ChannelAck`] naming it.

use std::collections::BTreeSet;
use std::future::Future;
use std::time::{Duration, Instant};

use mavlink::dialects::ardupilotmega::MavSeverity;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use super::announce::Announcer;
use crate::link::{
    self, messages, preflight, LinkConfig, LinkError, LinkHandle, LinkState, LinkStatus,
    OutputParams, ParamReadout, ParamTarget, PreflightFailure, VehicleRequirements,
};
use crate::telemetry::{
    spawn_telemetry, MotorPwmRange, Sample, SampleLimits, TelemetryConfig, TelemetryHealth,
};

/// What the bridge waits for before it acts, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum ReadyStep {
    Heartbeat,
    Parameters,
    ScriptParameters,
    ChannelAck,
}

impl ReadyStep {
    /// What was not seen, for a timeout's message.
    pub fn awaited(self) -> &'static str {
        match self {
            ReadyStep::Heartbeat => "the vehicle's HEARTBEAT",
            ReadyStep::Parameters => "an answer to its parameter reads",
            ReadyStep::ScriptParameters => "the scripts' parameters",
            ReadyStep::ChannelAck => "the mixer script's first channel ack",
        }
    }
}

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
    #[error("the vehicle was not ready within {waited_s:.0} s: still waiting for {} ({detail}); raise --ready-timeout-s, or 0 to wait for ever", .step.awaited())]
    NotReady {
        step: ReadyStep,
        waited_s: f64,
        detail: String,
    },
    /// Set up wrong: nothing will change by waiting.
    #[error(transparent)]
    Preflight(#[from] PreflightFailure),
    #[error("stopped while waiting for the vehicle")]
    Stopped,
}

#[derive(Debug, Clone)]
pub struct StartupConfig {
    pub link: LinkConfig,
    pub telemetry: TelemetryConfig,
    pub requirements: VehicleRequirements,
    /// Bound on each wait (HEARTBEAT, parameters, scripts' parameters).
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
    let (link, link_task) = link::spawn(config.link.clone())?;
    let mut announcer = Announcer::new(link.clone(), Instant::now());
    // Nobody stops this start but its own bounds.
    let (_keep, mut never) = watch::channel(false);
    let waited = wait_set_up(
        &link,
        &config.link,
        &config.requirements,
        Some(config.connect_timeout),
        &mut announcer,
        &mut never,
    )
    .await;
    let set_up = match waited {
        Ok(s) => s,
        Err(e) => {
            link_task.abort();
            return Err(e);
        }
    };
    let (tx, samples) = mpsc::channel(config.sample_capacity);
    let telemetry = TelemetryConfig {
        target_system: config.link.target_system,
        target_component: set_up.vehicle_component,
        limits: set_up.sample_limits(),
        ..config.telemetry
    };
    let (telemetry_health, telemetry_task) = spawn_telemetry(&link, telemetry, tx);
    Ok(ConnectedVehicle {
        link_status: link.status(),
        link,
        link_task,
        samples,
        telemetry_health,
        telemetry_task,
        params: set_up.params,
        output: set_up.output,
        vehicle_component: set_up.vehicle_component,
    })
}

/// A vehicle that talks, answers, runs the scripts and passed the pre-flight.
#[derive(Debug, Clone)]
pub struct SetUp {
    pub params: ParamReadout,
    pub output: OutputParams,
    pub vehicle_component: u8,
}

impl SetUp {
    /// What telemetry may carry on this vehicle: its motor outputs within its MOT_PWM_MIN/MAX.
    pub fn sample_limits(&self) -> SampleLimits {
        SampleLimits {
            motor_pwm: Some(MotorPwmRange::new(
                self.output.pwm_min_us,
                self.output.pwm_max_us,
                &self.output.motor_servos,
            )),
        }
    }
}

/// Waits on a running link for the vehicle to be set up: its HEARTBEAT, its parameters, the
/// scripts' parameters, each bounded by `bound` (`None`: for ever). A link lost meanwhile
/// starts the wait again from the HEARTBEAT. A wrong setup is refused as soon as it is read.
pub async fn wait_set_up(
    link: &LinkHandle,
    config: &LinkConfig,
    req: &VehicleRequirements,
    bound: Option<Duration>,
    announcer: &mut Announcer,
    stop: &mut watch::Receiver<bool>,
) -> Result<SetUp, StartupError> {
    let system = config.target_system;
    let mut said = BTreeSet::new();
    let mut once = |step: ReadyStep, a: &mut Announcer, text: String, gcs: Option<&str>| {
        if said.insert(step) {
            a.say(text, gcs.map(|g| (MavSeverity::MAV_SEVERITY_INFO, g)));
        }
    };
    let mut dropped = false;
    'from_heartbeat: loop {
        let mut status = link.status();
        if dropped {
            // Said each time: the operator must know the wait went back to its start.
            announcer.say(
                "the link dropped while reading the parameters: waiting for the HEARTBEAT again",
                None,
            );
        }
        dropped = true;
        if status.borrow().state != LinkState::Connected {
            once(
                ReadyStep::Heartbeat,
                announcer,
                format!(
                    "waiting for the HEARTBEAT of vehicle system {system} on {}{}",
                    config.address,
                    bound_text(bound)
                ),
                None,
            );
            let connected = status.wait_for(|s| s.state == LinkState::Connected);
            match bounded(deadline(bound), stoppable(stop, connected)).await {
                None => {
                    let last_error = link
                        .status()
                        .borrow()
                        .last_error
                        .clone()
                        .unwrap_or_else(|| "none".into());
                    return Err(StartupError::NoVehicle {
                        system,
                        address: config.address.to_string(),
                        waited_s: bound.unwrap_or_default().as_secs_f64(),
                        last_error,
                    });
                }
                Some(None) => return Err(StartupError::Stopped),
                Some(Some(Err(_))) => return Err(LinkError::Closed.into()),
                Some(Some(Ok(_))) => {}
            }
        }
        let component = link.status().borrow().vehicle_component.unwrap_or(1);
        let target = ParamTarget {
            system,
            component,
            ..ParamTarget::default()
        };
        once(
            ReadyStep::Parameters,
            announcer,
            format!("vehicle system {system} is talking (component {component}); reading its parameters"),
            Some("NFFT: reading parameters"),
        );
        let until = deadline(bound);
        let mut readout = loop {
            let r = match stoppable(stop, link::read_params(link, target, &req.param_names())).await
            {
                None => return Err(StartupError::Stopped),
                Some(r) => r?,
            };
            if !is_connected(link) {
                continue 'from_heartbeat;
            }
            if !r.values.is_empty() {
                break r;
            }
            // Right after boot an autopilot may talk before it serves parameters.
            if until.is_some_and(|d| Instant::now() >= d) {
                return Err(StartupError::NotReady {
                    step: ReadyStep::Parameters,
                    waited_s: bound.unwrap_or_default().as_secs_f64(),
                    detail: format!("none of {} parameters arrived", r.missing.len()),
                });
            }
        };
        let until = deadline(bound);
        loop {
            match preflight::check(&readout, req) {
                Ok(output) => {
                    return Ok(SetUp {
                        params: readout,
                        output,
                        vehicle_component: component,
                    })
                }
                Err(wrong) if !wrong.is_not_yet() => {
                    // The reasons go to the console with the error; the GCS hears the gist.
                    let _ = link.try_send(messages::statustext(
                        MavSeverity::MAV_SEVERITY_CRITICAL,
                        "NFFT: bridge refused: vehicle set up wrong",
                    ));
                    return Err(wrong.into());
                }
                Err(_not_yet) => {
                    let absent = absent_script_params(&readout, req);
                    once(
                        ReadyStep::ScriptParameters,
                        announcer,
                        format!(
                            "waiting for the scripts' parameters {} (lua/nfft_mixer.lua creates them when it starts)",
                            absent.join(", ")
                        ),
                        Some("NFFT: waiting for the scripts' parameters"),
                    );
                    if until.is_some_and(|d| Instant::now() >= d) {
                        return Err(StartupError::NotReady {
                            step: ReadyStep::ScriptParameters,
                            waited_s: bound.unwrap_or_default().as_secs_f64(),
                            detail: format!(
                                "{} absent: are the scripts in APM/scripts/, SCR_ENABLE 1, and did they start without error?",
                                absent.join(", ")
                            ),
                        });
                    }
                    // Only these can still change; the rest was read and is right.
                    let again =
                        match stoppable(stop, link::read_params(link, target, &absent)).await {
                            None => return Err(StartupError::Stopped),
                            Some(r) => r?,
                        };
                    if !is_connected(link) {
                        continue 'from_heartbeat;
                    }
                    readout.values.extend(again.values);
                    readout.missing.retain(|n| !readout.values.contains_key(n));
                    if !again.missing.is_empty() {
                        // read_params gives up on silence within about a second; do not
                        // ask faster than the script could appear.
                        if stoppable(stop, tokio::time::sleep(Duration::from_millis(500)))
                            .await
                            .is_none()
                        {
                            return Err(StartupError::Stopped);
                        }
                    }
                }
            }
        }
    }
}

fn absent_script_params(readout: &ParamReadout, req: &VehicleRequirements) -> Vec<String> {
    req.script_params
        .iter()
        .filter(|n| readout.get(n).is_none())
        .cloned()
        .collect()
}

fn is_connected(link: &LinkHandle) -> bool {
    link.status().borrow().state == LinkState::Connected
}

pub(crate) fn bound_text(bound: Option<Duration>) -> String {
    match bound {
        Some(b) => format!(" (up to {:.0} s)", b.as_secs_f64()),
        None => " (no time limit)".into(),
    }
}

pub(crate) fn deadline(bound: Option<Duration>) -> Option<Instant> {
    bound.map(|b| Instant::now() + b)
}

/// `fut` until `until` (`None`: no limit); `None` when the time ran out.
pub(crate) async fn bounded<T>(until: Option<Instant>, fut: impl Future<Output = T>) -> Option<T> {
    match until {
        Some(d) => tokio::time::timeout_at(d.into(), fut).await.ok(),
        None => Some(fut.await),
    }
}

/// `fut` unless `stop` turns true (or its sender is dropped) first: `None`.
pub(crate) async fn stoppable<T>(
    stop: &mut watch::Receiver<bool>,
    fut: impl Future<Output = T>,
) -> Option<T> {
    let stopped = async {
        loop {
            if *stop.borrow_and_update() {
                return;
            }
            // As the bridge's own loop has it: no one left to ask for a stop means stop.
            if stop.changed().await.is_err() {
                return;
            }
        }
    };
    tokio::select! {
        r = fut => Some(r),
        _ = stopped => None,
    }
}
