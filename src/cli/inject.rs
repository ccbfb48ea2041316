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
    #[arg(long)]
    pub motor: u8,
    /// What is left of the motor: 0 is dead.
    #[arg(long, default_value_t = 0.0)]
    pub effectiveness: f32,
    /// Seconds, at most 30.
    #[arg(long, default_value_t = 5.0)]
    pub duration: f64,
    /// Use SITL's SIM_ENGINE_FAIL / SIM_ENGINE_MUL instead of the failure-injection script.
    #[arg(long)]
    pub sim: bool,
}

pub fn main(args: InjectArgs) -> anyhow::Result<()> {
    if !(args.duration > 0.0 && args.duration <= MAX_DURATION_S) {
        bail!(
            "--duration {} s: expected more than 0 and at most {MAX_DURATION_S} s",
            args.duration
        );
    }
    if !(0.0..=1.0).contains(&args.effectiveness) {
        bail!(
            "--effectiveness {}: expected a number from 0 to 1",
            args.effectiveness
        );
    }
    if !(1..=12).contains(&args.motor) {
        bail!(
            "--motor {}: expected an ArduPilot motor number from 1 to 12",
            args.motor
        );
    }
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
    let mut uplink = Uplink::new(UplinkConfig::default());
    uplink.inject(
        args.motor,
        args.effectiveness,
        (args.duration * 1000.0) as u16,
    )?;
    let mut inbound = link.subscribe();
    let start = Instant::now();
    let now_ms = || start.elapsed().as_millis() as u64;
    while start.elapsed() < Duration::from_secs(3) {
        while let Some(frame) = uplink.poll(now_ms()) {
            link.send(tunnel::wrap(frame, target, 1)?).await?;
        }
        if let Ok(Ok(frame)) = tokio::time::timeout(Duration::from_millis(10), inbound.recv()).await
        {
            if let MavMessage::TUNNEL(t) = &frame.message {
                if let Ok((_, msg)) = tunnel::unwrap(t).and_then(decode) {
                    uplink.on_reply(now_ms(), &msg);
                }
            }
        }
        match uplink.stats().last_command_result {
            Some((_, AckStatus::Applied)) => {
                eprintln!(
                    "nfft inject: motor {} at {} for {} s (the script ends it by itself)",
                    args.motor, args.effectiveness, args.duration
                );
                return Ok(());
            }
            Some((_, AckStatus::Disabled)) => bail!(
                "refused by the vehicle: its failure-injection script is disabled (NFFI_ENABLE)"
            ),
            Some((_, AckStatus::Busy)) => bail!("the vehicle did not acknowledge the injection"),
            Some((_, status)) => bail!("refused by the vehicle: {}", status.as_str()),
            None => {}
        }
    }
    bail!("no acknowledgement of the injection within 3 s")
}
