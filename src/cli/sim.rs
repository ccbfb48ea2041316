//! `nfft sim`: the embedded vehicle behind a SITL-like MAVLink endpoint on UDP.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use nalgebra::Vector3;
use tokio::net::UdpSocket;
use tokio::sync::watch;

use super::assets::resolve;
use crate::model::Vehicle;
use crate::sim::{SimConfig, SimVehicleConfig, WindConfig};
use crate::sitl::embedded::EmbeddedVehicle;
use crate::sitl::runner::{serve, RunnerConfig, RunnerStats};
use crate::sitl::SitlEndpoint;

#[derive(clap::Args, Clone, Debug)]
pub struct SimArgs {
    /// Vehicle file.
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// ArduPilot .parm files loaded on top of the defaults, in order.
    #[arg(long = "params", default_value = "params/sitl-octa.parm")]
    pub parm_files: Vec<PathBuf>,
    /// Directory of Lua scripts to run, as ArduPilot's scripts/ directory.
    #[arg(long, default_value = "lua")]
    pub scripts: PathBuf,
    /// UDP address to serve MAVLink on; every peer that sends a datagram gets the telemetry.
    #[arg(long, default_value = "127.0.0.1:14550")]
    pub listen: SocketAddr,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Steady wind, north and east, m/s.
    #[arg(long, num_args = 2, value_names = ["N", "E"], allow_negative_numbers = true)]
    pub wind: Option<Vec<f64>>,
    /// Turbulence standard deviation per axis, m/s.
    #[arg(long, default_value_t = 0.0)]
    pub gusts: f64,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// MAVLink system id of the vehicle.
    #[arg(long, default_value_t = 1)]
    pub sysid: u8,
}

pub fn build_vehicle(args: &SimArgs) -> anyhow::Result<EmbeddedVehicle> {
    let vehicle = Vehicle::load(resolve(&args.vehicle))?;
    let wind = args.wind.as_deref().unwrap_or(&[0.0, 0.0]);
    let cfg = SimVehicleConfig {
        sim: SimConfig {
            seed: args.seed,
            wind: WindConfig {
                steady_ned_mps: Vector3::new(wind[0], wind.get(1).copied().unwrap_or(0.0), 0.0),
                turbulence_std_mps: args.gusts,
                ..WindConfig::default()
            },
            ..SimConfig::default()
        },
        ..SimVehicleConfig::default()
    };
    let parms: Vec<PathBuf> = args.parm_files.iter().map(|p| resolve(p)).collect();
    let parm_refs: Vec<&std::path::Path> = parms.iter().map(PathBuf::as_path).collect();
    let scripts = resolve(&args.scripts);
    EmbeddedVehicle::new(vehicle, cfg, Some(&scripts), &parm_refs, None)
        .map_err(|e| anyhow::anyhow!("starting the embedded vehicle: {e}"))
}

/// Serves until `stop` or the duration; returns the runner's final stats.
pub async fn run_sim(
    args: SimArgs,
    stop: watch::Receiver<bool>,
    stats: Option<watch::Sender<RunnerStats>>,
) -> anyhow::Result<RunnerStats> {
    let vehicle = build_vehicle(&args)?;
    let motors = vehicle.sim().vehicle().motor_count();
    let socket = UdpSocket::bind(args.listen)
        .await
        .with_context(|| format!("binding {}", args.listen))?;
    let endpoint = SitlEndpoint::new(args.sysid, motors);
    let config = RunnerConfig {
        speedup: args.speedup,
        ..RunnerConfig::default()
    };
    let (_, st) = serve(
        vehicle,
        endpoint,
        socket,
        config,
        stop,
        stats,
        args.duration,
    )
    .await;
    Ok(st)
}

pub fn main(args: SimArgs) -> anyhow::Result<()> {
    // The Lua VM is not Send: the simulator runs on a current-thread runtime of its own.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let (tx, rx) = watch::channel(false);
        tokio::spawn(async move {
            let _ = tokio::signal::ctrl_c().await;
            let _ = tx.send(true);
        });
        eprintln!(
            "nfft sim: {} on udp {} at {}x; connect with e.g. `mavproxy.py --master udpout:{}`",
            args.vehicle.display(),
            args.listen,
            args.speedup,
            args.listen
        );
        let st = run_sim(args, rx, None).await?;
        eprintln!(
            "nfft sim: stopped at {:.1} s simulated, {} datagrams in, {} messages out",
            st.sim_time_s, st.datagrams_in, st.messages_out
        );
        Ok(())
    })
}
