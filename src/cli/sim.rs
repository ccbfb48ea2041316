//! `nfft sim`: the embedded vehicle behind a SITL-like MAVLink endpoint on UDP.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Context;
use nalgebra::Vector3;
use tokio::net::UdpSocket;
use tokio::sync::watch;

use super::assets::resolve;
use crate::model::script_frame::script_frame_of;
use crate::model::Vehicle;
use crate::run::replay::vehicle_check::mismatches;
use crate::sim::{SimConfig, SimVehicleConfig, WindConfig};
use crate::sitl::autopilot::Autopilot;
use crate::sitl::embedded::EmbeddedVehicle;
use crate::sitl::runner::{serve, RunnerConfig, RunnerStats};
use crate::sitl::SitlEndpoint;
use std::collections::BTreeMap;

/// Beyond this the embedded vehicle cannot step its physics in time on any machine we know.
pub const MAX_SPEEDUP: f64 = 1000.0;
/// A multirotor does not fly in more wind than this; larger values are typing mistakes.
pub const MAX_WIND_MPS: f64 = 50.0;
pub const MAX_GUSTS_MPS: f64 = 20.0;

#[derive(clap::Args, Clone, Debug)]
pub struct SimArgs {
    /// Vehicle file.
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// ArduPilot .parm files loaded, in order, on top of the parameters derived from --vehicle
    /// (FRAME_CLASS 17, its motor map as SERVOn_FUNCTION, MOT_*, the mixer script's
    /// NFFT_FRAME). A file that contradicts the vehicle is refused.
    #[arg(long = "params")]
    pub parm_files: Vec<PathBuf>,
    /// Directory of Lua scripts to run, as ArduPilot's scripts/ directory.
    #[arg(long, default_value = "lua")]
    pub scripts: PathBuf,
    /// UDP address to serve MAVLink on; every peer that sends a datagram gets the telemetry.
    #[arg(long, default_value = "127.0.0.1:14550")]
    pub listen: SocketAddr,
    /// Simulated seconds per wall second.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1.0, value_parser = crate::cli::validate::f64_above(0.0, MAX_SPEEDUP))]
    pub speedup: f64,
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    pub seed: u64,
    /// Steady wind, north and east, m/s.
    #[arg(long, num_args = 2, value_names = ["N", "E"], allow_hyphen_values = true, value_parser = crate::cli::validate::f64_in(-MAX_WIND_MPS, MAX_WIND_MPS))]
    pub wind: Option<Vec<f64>>,
    /// Turbulence standard deviation per axis, m/s.
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.0, value_parser = crate::cli::validate::f64_in(0.0, MAX_GUSTS_MPS))]
    pub gusts: f64,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long, allow_hyphen_values = true, value_parser = crate::cli::validate::f64_above(0.0, 1e7))]
    pub duration: Option<f64>,
    /// MAVLink system id of the vehicle.
    #[arg(long, allow_hyphen_values = true, default_value_t = 1, value_parser = crate::cli::validate::mavlink_id)]
    pub sysid: u8,
    /// Wall seconds without a datagram after which a peer gives its place to a new one, when
    /// all places are taken.
    #[arg(long, allow_hyphen_values = true, default_value_t = 5.0, value_parser = crate::cli::validate::f64_above(0.0, 3600.0))]
    pub peer_timeout_s: f64,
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
    let path = args.vehicle.display().to_string();
    if script_frame_of(&vehicle).is_none() {
        eprintln!(
            "nfft sim: warning: {path} is none of the mixer script's layouts (NFFT_FRAME), so \
             the script's nominal mixer is not this vehicle's"
        );
    }
    let ev = EmbeddedVehicle::new(vehicle.clone(), cfg, Some(&scripts), &parm_refs, None)
        .map_err(|e| anyhow::anyhow!("starting the embedded vehicle: {e}"))?;
    let params: BTreeMap<String, f32> = (0..ev.param_count())
        .filter_map(|i| ev.param_at(i))
        .collect();
    let files: Vec<String> = args
        .parm_files
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    let wrong = mismatches(&params, "the parameters'", &vehicle, &path);
    if !wrong.is_empty() {
        anyhow::bail!(
            "--params {} contradict{} --vehicle {path}: {}",
            files.join(" "),
            if files.len() == 1 { "s" } else { "" },
            wrong.join("; ")
        );
    }
    Ok(ev)
}

/// Serves until `stop` or the duration; returns the runner's final stats.
pub async fn run_sim(
    args: SimArgs,
    stop: watch::Receiver<bool>,
    stats: Option<watch::Sender<RunnerStats>>,
) -> anyhow::Result<RunnerStats> {
    let vehicle = build_vehicle(&args)?;
    // The firmware's MAV_SYSID is the id it speaks with: nfft_mixer.lua (NFFT_CSYS 0) accepts
    // TUNNEL frames only from that system, so a `--sysid 7` vehicle takes a `--sysid 7` bridge.
    vehicle.host().set_param("MAV_SYSID", f32::from(args.sysid));
    let motors = vehicle.sim().vehicle().motor_count();
    let socket = UdpSocket::bind(args.listen)
        .await
        .with_context(|| format!("binding {}", args.listen))?;
    let endpoint = SitlEndpoint::new(args.sysid, motors);
    let config = RunnerConfig {
        speedup: args.speedup,
        peer_timeout: std::time::Duration::from_secs_f64(args.peer_timeout_s),
        announce_peers: true,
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
