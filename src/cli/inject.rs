//! `nfft inject --connect CONN --motor N [--effectiveness E] [--duration S] [--sim]`: fails a
//! motor on purpose, for a bounded time, on any vehicle that runs lua/ (the embedded sim, SITL
//! or hardware), or through SITL's SIM_ENGINE_* parameters with `--sim`.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use mavlink::dialects::ardupilotmega::{MavMessage, MavParamType, PARAM_SET_DATA};

use super::link_args::LinkArgs;
use crate::channel::message::AckStatus;
use crate::channel::uplink::{Uplink, UplinkConfig};
use crate::channel::{decode, tunnel};
use crate::link::{read_params, LinkHandle, ParamTarget};

/// No injection lasts longer than this, whatever is asked.
pub const MAX_DURATION_S: f64 = 30.0;

#[derive(clap::Args, Clone, Debug)]
pub struct InjectArgs {
    #[command(flatten)]
    pub link: LinkArgs,
    /// ArduPilot motor number, 1-based.
    #[arg(long, allow_hyphen_values = true, value_parser = crate::cli::validate::motor_number)]
    pub motor: u8,
    /// What is left of the motor: 0 is dead.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.0, value_parser = crate::cli::validate::f32_in(0.0, 1.0))]
    pub effectiveness: f32,
    /// Seconds, at most 30.
    #[arg(long, allow_hyphen_values = true, default_value_t = 5.0, value_parser = crate::cli::validate::f64_above(0.0, MAX_DURATION_S))]
    pub duration: f64,
    /// Use SITL's SIM_ENGINE_FAIL / SIM_ENGINE_MUL instead of the failure-injection script.
    #[arg(long)]
    pub sim: bool,
}

pub fn main(args: InjectArgs) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(run(args))
}

async fn param_set(link: &LinkHandle, target: u8, name: &str, value: f32) -> anyhow::Result<()> {
    let mut inbound = link.subscribe();
    for _ in 0..5 {
        link.send(MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: target,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }))
        .await?;
        let deadline = Instant::now() + Duration::from_millis(500);
        while let Ok(Ok(frame)) = tokio::time::timeout_at(deadline.into(), inbound.recv()).await {
            if let MavMessage::PARAM_VALUE(p) = &frame.message {
                if p.param_id.to_str().unwrap_or_default() == name && p.param_value == value {
                    return Ok(());
                }
            }
        }
    }
    bail!("the vehicle did not acknowledge {name} = {value}")
}

/// Motor `n`'s output function in ArduPilot: Motor1..8 are 33..40, Motor9..12 are 82..85.
fn motor_of_function(function: f32) -> Option<u8> {
    let f = function.round() as i64;
    match f {
        33..=40 => Some((f - 32) as u8),
        82..=85 => Some((f - 73) as u8),
        _ => None,
    }
}

/// SIM_ENGINE_FAIL takes any bit and SITL ignores one past its motors, so failing a motor the
/// vehicle does not have would "succeed"; the vehicle's output functions say which it has.
async fn require_motor(link: &LinkHandle, target: u8, motor: u8) -> anyhow::Result<()> {
    let names: Vec<String> = (1..=16).map(|i| format!("SERVO{i}_FUNCTION")).collect();
    let readout = read_params(
        link,
        ParamTarget {
            system: target,
            rounds: 2,
            ..ParamTarget::default()
        },
        &names,
    )
    .await?;
    if readout.values.is_empty() {
        eprintln!(
            "nfft inject: warning: the vehicle did not answer for SERVOn_FUNCTION, so motor {motor} was not checked"
        );
        return Ok(());
    }
    let mut motors: Vec<u8> = readout
        .values
        .values()
        .filter_map(|&f| motor_of_function(f))
        .collect();
    motors.sort_unstable();
    motors.dedup();
    if !motors.contains(&motor) {
        let list: Vec<String> = motors.iter().map(u8::to_string).collect();
        bail!(
            "--motor {motor}: the vehicle has no motor {motor} (none of SERVO1..16_FUNCTION drives it); its motors are {}",
            if list.is_empty() { "none".to_string() } else { list.join(", ") }
        );
    }
    Ok(())
}

async fn run(args: InjectArgs) -> anyhow::Result<()> {
    let config = args.link.link_config()?;
    let target = config.target_system;
    let (link, _task) = crate::link::spawn(config)?;
    if !link.wait_connected(Duration::from_secs(10)).await {
        bail!(
            "no HEARTBEAT from the vehicle on {} within 10 s",
            args.link.connect
        );
    }
    if args.sim {
        require_motor(&link, target, args.motor).await?;
        param_set(&link, target, "SIM_ENGINE_MUL", args.effectiveness).await?;
        param_set(
            &link,
            target,
            "SIM_ENGINE_FAIL",
            (1u32 << (args.motor - 1)) as f32,
        )
        .await?;
        eprintln!(
            "nfft inject: motor {} at {} through SIM_ENGINE_*, for {} s",
            args.motor, args.effectiveness, args.duration
        );
        tokio::time::sleep(Duration::from_secs_f64(args.duration)).await;
        param_set(&link, target, "SIM_ENGINE_FAIL", 0.0)
            .await
            .context("restoring the motor")?;
        eprintln!("nfft inject: motor {} restored", args.motor);
        return Ok(());
    }
    let readout = read_params(
        &link,
        ParamTarget {
            system: target,
            ..ParamTarget::default()
        },
        &["NFFI_ENABLE".to_string()],
    )
    .await?;
    match readout.get("NFFI_ENABLE") {
        None => bail!("refused: the vehicle has no NFFI_ENABLE parameter, so lua/nfft_inject.lua is not running on it"),
        Some(v) if v < 0.5 => bail!("refused: NFFI_ENABLE is 0 on the vehicle; failure injection is disabled there (on a test vehicle or SITL only: set NFFI_ENABLE 1, e.g. `param set NFFI_ENABLE 1` in MAVProxy; it takes effect at once and is saved)"),
        Some(_) => {}
    }
    let mut inbound = link.subscribe();
    let start = Instant::now();
    let now_ms = || start.elapsed().as_millis() as u64;
    let mut first_seq = clock_sequence();
    for _ in 0..STALE_RETRIES {
        let mut uplink = Uplink::starting_at(UplinkConfig::default(), first_seq);
        uplink.inject(
            args.motor,
            args.effectiveness,
            (args.duration * 1000.0) as u16,
        )?;
        let deadline = Instant::now() + Duration::from_secs(3);
        let status = loop {
            if Instant::now() > deadline {
                bail!("no acknowledgement of the injection within 3 s");
            }
            while let Some(frame) = uplink.poll(now_ms()) {
                link.send(tunnel::wrap(frame, target, 1)?).await?;
            }
            if let Ok(Ok(frame)) =
                tokio::time::timeout(Duration::from_millis(10), inbound.recv()).await
            {
                if let MavMessage::TUNNEL(t) = &frame.message {
                    if let Ok((_, msg)) = tunnel::unwrap(t).and_then(decode) {
                        uplink.on_reply(now_ms(), &msg);
                    }
                }
            }
            if let Some((_, status)) = uplink.stats().last_command_result {
                break status;
            }
        };
        match status {
            AckStatus::Applied => {
                eprintln!(
                    "nfft inject: motor {} at {} for {} s (the script ends it by itself)",
                    args.motor, args.effectiveness, args.duration
                );
                return Ok(());
            }
            AckStatus::StaleSeq => {
                first_seq = resynchronised(first_seq, &uplink);
            }
            AckStatus::Disabled => bail!(
                "refused by the vehicle: its failure-injection script is disabled (NFFI_ENABLE)"
            ),
            AckStatus::Busy => bail!("the vehicle did not acknowledge the injection"),
            status => bail!("refused by the vehicle: {}", status.as_str()),
        }
    }
    bail!(
        "the vehicle's mixer script refused {STALE_RETRIES} sequence numbers as stale; \
         another sender is talking to it (an `nfft run` or `nfft inject` still running?)"
    )
}

/// Starts after a stale answer: each costs one round trip, and a step of 64 reaches the
/// script's window (1..127 past the last sequence it took) within three.
const STALE_RETRIES: usize = 4;

/// A first sequence from the wall clock, at the uplink's 50 Hz pace: a process started later
/// begins ahead of where an earlier one began, so back-to-back runs are usually taken at once.
fn clock_sequence() -> u8 {
    let ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    (ms / UplinkConfig::default().pace_ms as u128) as u8
}

/// Where to start again after the script called our command stale. If it took any of our
/// frames (a heartbeat), it now holds one of ours and the sequence simply runs on; if it took
/// none, the last sequence it holds is some other sender's, `first_seq` lies outside its
/// window by 0..128, and a step of 64 moves towards the window without overshooting it.
fn resynchronised(first_seq: u8, uplink: &Uplink) -> u8 {
    if uplink.stats().acks_applied > 0 {
        uplink.next_seq()
    } else {
        first_seq.wrapping_add(64)
    }
}
