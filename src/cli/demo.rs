//! `nfft demo`: flies the paper's scenario on the embedded octocopter twice — with the bridge
//! (`nfft run`'s tasks, over loopback MAVLink, through the real Lua scripts) and without it
//! (ArduCopter's own behaviour) — and reports both.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use tokio::sync::watch;

use super::assets::resolve;
use super::sim::{build_vehicle, SimArgs};
use crate::demo::fall::{fall_metrics, FallMetrics};
use crate::demo::figures::save_demo_pngs;
use crate::demo::metrics::{attitude_error_deg, flight_metrics, FlightMetrics};
use crate::demo::scenario::{Scenario, ScenarioConfig, TruthRow};
use crate::demo::verdict::{self, BridgeActivity, Pace};
use crate::estimate::config::EstimatorConfig;
use crate::evaluate::paper::PaperScenario;
use crate::link::{LinkAddress, LinkConfig, VehicleRequirements};
use crate::model::script_frame::script_frame_of;
use crate::model::Vehicle;
use crate::run::bridge::{run_bridge_logged, BridgeConfig, BridgeReport};
use crate::run::estimate_log::{self, EstimateLogConfig, EstimateLogRow, EstimateLogger};
use crate::run::uncontrollable::UncontrollableAction;
use crate::run::PipelineConfig;
use crate::sim::WindConfig;
use crate::sitl::runner::{serve, RunnerConfig, RunnerStats};
use crate::sitl::SitlEndpoint;
use crate::telemetry::TelemetryConfig;

#[derive(clap::Args, Clone, Debug)]
pub struct DemoArgs {
    /// Where the plots and CSV files go.
    #[arg(long, default_value = "nfft-demo")]
    pub out: PathBuf,
    /// Print one JSON object instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Simulated seconds per wall second.
    #[arg(long, allow_hyphen_values = true, default_value_t = 4.0, value_parser = crate::cli::validate::f64_above(0.0, super::sim::MAX_SPEEDUP))]
    pub speedup: f64,
    #[arg(long, allow_hyphen_values = true, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value = "params/octocopter.toml")]
    pub vehicle: PathBuf,
    /// Estimator tuning (TOML); built-in defaults when absent.
    #[arg(long)]
    pub estimator: Option<PathBuf>,
    /// A trained φ (nfft-phi-v1 safetensors, `nfft train`) in place of the estimator's
    /// basis, e.g. params/phi-octocopter-h6.safetensors; the rest of the tuning is unchanged.
    #[arg(long)]
    pub phi: Option<PathBuf>,
    /// Fly in still air instead of the paper scenario's outdoor wind.
    #[arg(long)]
    pub calm: bool,
    /// Fly only the flight with the bridge.
    #[arg(long)]
    pub no_baseline: bool,
    /// Run the bridge as `nfft run --shadow`: it estimates and reports what it would do, and
    /// sends the vehicle nothing that changes its flight (no mixer, no parachute, no LAND).
    #[arg(long)]
    pub shadow: bool,
}

/// The air the demo flies in: the evaluation's outdoor day (evaluate/paper.rs, a steady
/// 2 m/s plus 0.5 m/s gusts; the paper flew outdoors at 7.5 m/s ground speed), or still air.
pub fn demo_wind(calm: bool) -> WindConfig {
    if calm {
        WindConfig::default()
    } else {
        PaperScenario::default().wind
    }
}

/// `--phi`: the trained basis replaces whatever `weights_file` the tuning named (found as
/// given, else beside the crate, like the other shipped files).
pub fn apply_phi(cfg: &mut EstimatorConfig, phi: Option<&std::path::Path>) {
    if let Some(p) = phi {
        cfg.neural_fly.weights_file = resolve(p).to_string_lossy().into_owned();
    }
}

/// What the simulator thread hands back: the truth, the failure onset, and the parachute's
/// release and the ground contact after it.
struct SimResult {
    truth: Vec<TruthRow>,
    onset_us: Option<u64>,
    released_us: Option<u64>,
    landed: Option<(u64, f64)>,
}

struct Flight {
    truth: Vec<TruthRow>,
    onset_us: Option<u64>,
    released_us: Option<u64>,
    landed: Option<(u64, f64)>,
    report: Option<BridgeReport>,
    /// How fast the simulator really ran.
    pace: Pace,
    /// The simulated seconds the flight reached, and was planned for.
    reached_s: f64,
    planned_s: f64,
    /// The bridge's estimate log (also written to `nfft_estimates.csv`); empty without it.
    estimates: Vec<EstimateLogRow>,
}

/// Where a motor sits, as a pilot names it: the eighth of the circle its arm points to.
fn where_on_frame(vehicle: &Vehicle, motor: usize) -> &'static str {
    const NAMES: [&str; 8] = [
        "front",
        "front-right",
        "right",
        "rear-right",
        "rear",
        "rear-left",
        "left",
        "front-left",
    ];
    match vehicle
        .rotors()
        .iter()
        .find(|r| usize::from(r.motor) == motor)
    {
        Some(r) => {
            let bearing = r.position_m.y.atan2(r.position_m.x).to_degrees();
            NAMES[((bearing + 360.0 + 22.5) / 45.0) as usize % 8]
        }
        None => "not on this vehicle",
    }
}

/// The shipped SITL .parm of the vehicle's frame: the embedded vehicle boots from the same
/// file a SITL user loads, so its servo map and stream rates are the ones a user has.
fn frame_parm(vehicle: &Vehicle) -> PathBuf {
    let name = match script_frame_of(vehicle).map(|f| f.layout().len()) {
        Some(6) => "params/sitl-hexa.parm",
        Some(4) => "params/sitl-quad.parm",
        _ => "params/sitl-octa.parm",
    };
    PathBuf::from(name)
}

fn sim_args(args: &DemoArgs, vehicle: &Vehicle) -> SimArgs {
    let wind = demo_wind(args.calm);
    SimArgs {
        vehicle: args.vehicle.clone(),
        parm_files: vec![frame_parm(vehicle)],
        scripts: PathBuf::from("lua"),
        listen: "127.0.0.1:0".parse().expect("literal address"),
        speedup: args.speedup,
        seed: args.seed,
        wind: Some(vec![wind.steady_ned_mps.x, wind.steady_ned_mps.y]),
        gusts: wind.turbulence_std_mps,
        duration: None,
        sysid: 1,
        peer_timeout_s: 5.0,
    }
}

fn fly(
    args: &DemoArgs,
    (vehicle, scenario_cfg): (&Vehicle, ScenarioConfig),
    with_bridge: bool,
    label: &str,
    quiet: bool,
) -> anyhow::Result<Flight> {
    let total_s = scenario_cfg.flight_s();
    let std_socket =
        std::net::UdpSocket::bind("127.0.0.1:0").context("binding a loopback UDP port")?;
    std_socket.set_nonblocking(true)?;
    let port = std_socket.local_addr()?.port();
    let (stop_tx, stop_rx) = watch::channel(false);
    let (stats_tx, stats_rx) = watch::channel(RunnerStats::default());
    let sargs = sim_args(args, vehicle);
    let speedup = args.speedup;
    // The Lua VM is not Send: the simulated vehicle lives on a thread of its own.
    let sim_thread = std::thread::spawn(move || -> anyhow::Result<SimResult> {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        rt.block_on(async move {
            let vehicle = build_vehicle(&sargs)?;
            let motors = vehicle.sim().vehicle().motor_count();
            let scenario = Scenario::new(vehicle, scenario_cfg);
            let socket = tokio::net::UdpSocket::from_std(std_socket)?;
            let cfg = RunnerConfig {
                speedup,
                ..RunnerConfig::default()
            };
            let (s, _) = serve(
                scenario,
                SitlEndpoint::new(1, motors),
                socket,
                cfg,
                stop_rx,
                Some(stats_tx),
                Some(total_s),
            )
            .await;
            Ok(SimResult {
                truth: s.truth,
                onset_us: s.onset_us,
                released_us: s.released_us,
                landed: s.landed,
            })
        })
    });

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let vehicle = Vehicle::load(resolve(&args.vehicle))?;
    let est = estimator_config(args, &scenario_cfg)?;
    let (report_tx, report_rx) = watch::channel(BridgeReport::default());
    let motor_count = vehicle.motor_count();
    let (report, estimates) = rt.block_on(async {
        let (bridge_stop_tx, bridge_stop_rx) = watch::channel(false);
        let logger = if with_bridge {
            let (handle, logger) = EstimateLogger::new(EstimateLogConfig {
                keep_rows: true,
                ..EstimateLogConfig::csv(args.out.join("nfft_estimates.csv"), motor_count)
            })?;
            Some((handle, logger.spawn()))
        } else {
            None
        };
        let (log_handle, log_task) = logger.unzip();
        let bridge = with_bridge.then(|| {
            let address: LinkAddress = format!("udpout:127.0.0.1:{port}")
                .parse()
                .expect("well-formed address");
            let requirements = VehicleRequirements::for_vehicle(
                &vehicle,
                &args.vehicle.display().to_string(),
                false,
            );
            let cfg = BridgeConfig {
                link: LinkConfig::new(address),
                telemetry: TelemetryConfig::default(),
                vehicle,
                estimator: est,
                pipeline: PipelineConfig::default(),
                uplink: Default::default(),
                shadow: args.shadow,
                requirements,
                ready_timeout: Some(crate::run::bridge::DEFAULT_READY_TIMEOUT),
            };
            tokio::spawn(run_bridge_logged(
                cfg,
                log_handle,
                bridge_stop_rx,
                report_tx,
            ))
        });
        let wall = Instant::now();
        let mut last_line = Instant::now();
        loop {
            tokio::time::sleep(Duration::from_millis(100)).await;
            let st = *stats_rx.borrow();
            if !quiet && last_line.elapsed() >= Duration::from_millis(500) {
                last_line = Instant::now();
                let r = report_rx.borrow();
                let eta = r
                    .latest
                    .map(|e| crate::run::bridge::eta_text(&e.eta_raw, e.motor_count))
                    .unwrap_or_else(|| "-".into());
                eprint!(
                    "\r{label:>9}: {:5.1} / {total_s:.0} s simulated  η̂ [{eta}]   ",
                    st.sim_time_s
                );
                let _ = std::io::stderr().flush();
            }
            if st.sim_time_s >= total_s
                || sim_thread.is_finished()
                || wall.elapsed() > Duration::from_secs_f64(total_s / speedup * 3.0 + 30.0)
            {
                break;
            }
        }
        let _ = bridge_stop_tx.send(true);
        // A bridge that stopped on an error says why; the flight without it proves nothing.
        let report = match bridge {
            Some(b) => Some(
                b.await
                    .context("the demo's bridge task")?
                    .context("the demo's bridge stopped")?,
            ),
            None => None,
        };
        // The bridge dropped its log handle when it stopped, which ends the logger.
        let estimates = match log_task {
            Some(t) => estimate_log::finish(t).await?.rows,
            None => Vec::new(),
        };
        anyhow::Ok((report, estimates))
    })?;
    let _ = stop_tx.send(true);
    let sim = sim_thread
        .join()
        .map_err(|_| anyhow::anyhow!("the simulator thread panicked"))??;
    let st = *stats_rx.borrow();
    let pace = Pace {
        sim_s: st.sim_time_s,
        wall_s: st.wall_time_s,
    };
    if !quiet {
        eprintln!();
    }
    Ok(Flight {
        truth: sim.truth,
        onset_us: sim.onset_us,
        released_us: sim.released_us,
        landed: sim.landed,
        report,
        pace,
        reached_s: st.sim_time_s,
        planned_s: total_s,
        estimates,
    })
}

/// A flight that fell behind its speed-up, or whose bridge took no part, is refused: its
/// numbers would not be the experiment asked for.
fn judge(args: &DemoArgs, flight: &Flight, label: &str) -> anyhow::Result<()> {
    verdict::kept_up(
        args.speedup,
        flight.pace,
        (flight.reached_s, flight.planned_s),
        label,
    )
    .map_err(|e| anyhow::anyhow!("nfft demo: {e}"))?;
    if let Some(r) = &flight.report {
        let activity = BridgeActivity {
            estimates: r.estimates,
            frames_sent: r.uplink.frames_sent,
            first_estimate_us: flight.estimates.first().map(|e| e.time_us),
            shadow: args.shadow,
        };
        verdict::bridge_ran(activity, flight.onset_us, args.speedup, flight.pace.wall_s)
            .map_err(|e| anyhow::anyhow!("nfft demo: {e}"))?;
    }
    Ok(())
}

fn estimator_config(args: &DemoArgs, scenario: &ScenarioConfig) -> anyhow::Result<EstimatorConfig> {
    let mut cfg = match &args.estimator {
        Some(p) => EstimatorConfig::load(&resolve(p))?,
        None => {
            // The paper's claim is identification from the aircraft's response alone: the demo's
            // bridge ignores the simulated ESC rpm.
            let mut c = EstimatorConfig::default();
            c.rpm.enabled = false;
            if scenario.parachute {
                c.on_uncontrollable.action = UncontrollableAction::Parachute;
            }
            c
        }
    };
    apply_phi(&mut cfg, args.phi.as_deref());
    Ok(cfg)
}

fn write_truth_csv(path: &std::path::Path, truth: &[TruthRow]) -> anyhow::Result<()> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(f, "time_s,rectangle,failure,roll_err_deg,pitch_err_deg,yaw_err_deg,pos_err_m,n_m,e_m,d_m,eta_6,aero_n_n,aero_e_n,aero_d_n")?;
    for r in truth {
        let (er, ep, ey) = attitude_error_deg(r);
        let p = r.position_ned_m;
        writeln!(
            f,
            "{:.3},{},{},{:.3},{:.3},{:.3},{:.3},{:.2},{:.2},{:.2},{:.3},{:.3},{:.3},{:.3}",
            r.time_us as f64 * 1e-6,
            u8::from(r.phase_rectangle),
            u8::from(r.failure_active),
            er,
            ep,
            ey,
            (r.position_ned_m - r.position_target_ned_m).norm(),
            p.x,
            p.y,
            p.z,
            r.eta[5],
            r.aero_force_ned_n.x,
            r.aero_force_ned_n.y,
            r.aero_force_ned_n.z
        )?;
    }
    Ok(())
}

pub fn main(args: DemoArgs) -> anyhow::Result<()> {
    // A bad tuning or weights file is refused here, naming the file, not found out by a bridge
    // that never starts while the vehicle flies on alone.
    let vehicle = Vehicle::load(resolve(&args.vehicle))?;
    let cfg = verdict::scenario_for(&vehicle, &args.vehicle.display().to_string())
        .map_err(anyhow::Error::msg)?;
    // Table I's peaks are over the failure event; the recovery is reported on its own. A
    // failure that stays is watched for as long as the paper's lasts.
    let window_s = cfg
        .failure_duration_s
        .min(ScenarioConfig::default().failure_duration_s);
    crate::run::Pipeline::new(
        &vehicle,
        estimator_config(&args, &cfg)?,
        PipelineConfig::default(),
    )
    .context("the demo's estimator")?;
    let wall = Instant::now();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let with = fly(&args, (&vehicle, cfg), true, "nfft", args.json)?;
    judge(&args, &with, "nfft")?;
    let base = if args.no_baseline {
        None
    } else {
        let b = fly(&args, (&vehicle, cfg), false, "baseline", args.json)?;
        judge(&args, &b, "baseline")?;
        Some(b)
    };
    write_truth_csv(&args.out.join("nfft_truth.csv"), &with.truth)?;
    if let Some(b) = &base {
        write_truth_csv(&args.out.join("baseline_truth.csv"), &b.truth)?;
    }
    let est = estimator_config(&args, &cfg)?;
    let pngs = save_demo_pngs(
        &args.out,
        &with.estimates,
        vehicle.motor_count(),
        (est.effectiveness.zeta, est.effectiveness.xi),
        &with.truth,
        base.as_ref().map(|b| b.truth.as_slice()),
    )?;
    let m_nfft: FlightMetrics = flight_metrics(&with.truth, with.onset_us, window_s);
    let m_base: Option<FlightMetrics> = base
        .as_ref()
        .map(|b| flight_metrics(&b.truth, b.onset_us, window_s));
    let onset_ms = with.onset_us.map(|t| t / 1000);
    let report = with.report.clone().unwrap_or_default();
    let identified = onset_ms.and_then(|t0| {
        report
            .events
            .iter()
            .find(|e| {
                e.kind == crate::run::events::EventKind::Identified && e.time_boot_ms + 50 >= t0
            })
            .map(|e| e.motor)
    });
    let isolation_s = onset_ms.and_then(|t0| {
        report
            .isolations
            .iter()
            .find(|i| i.motor == cfg.failed_motor && i.time_boot_ms >= t0)
            .map(|i| (i.time_boot_ms - t0) as f64 / 1000.0)
    });
    let realloc_s = onset_ms.and_then(|t0| {
        report
            .applied
            .iter()
            .find(|a| !a.nominal && a.time_boot_ms >= t0)
            .map(|a| (a.time_boot_ms - t0) as f64 / 1000.0)
    });
    let uncontrollable_s = with.onset_us.and_then(|t0| {
        report
            .uncontrollable
            .iter()
            .find(|u| u.time_us >= t0)
            .map(|u| (u.time_us - t0) as f64 * 1e-6)
    });
    let falls = cfg.parachute.then(|| {
        let of = |f: &Flight| fall_metrics(&f.truth, f.onset_us, f.released_us, f.landed);
        (of(&with), base.as_ref().map(of))
    });
    let out = serde_json::json!({
        "vehicle": args.vehicle.display().to_string(),
        "scenario": if cfg.parachute { "parachute lap" } else { "lap" },
        "on_uncontrollable": est.on_uncontrollable.action.name(),
        "shadow": args.shadow,
        "uncontrollable_s": uncontrollable_s,
        "fall": falls.map(|(n, b)| serde_json::json!({"nfft": n, "baseline": b})),
        "frame": script_frame_of(&vehicle).map(|f| f.name),
        "failed_motor": cfg.failed_motor,
        "identified_motor": identified,
        "isolation_s": isolation_s,
        "realloc_applied_s": realloc_s,
        "nfft": m_nfft,
        "baseline": m_base,
        "wall_s": wall.elapsed().as_secs_f64(),
        "speedup": args.speedup,
        "wind_ned_mps": demo_wind(args.calm).steady_ned_mps.as_slice(),
        "gusts_mps": demo_wind(args.calm).turbulence_std_mps,
        "phi": args.phi.as_ref().map(|p| p.display().to_string()),
        "out": args.out.display().to_string(),
    });
    if args.json {
        println!("{out}");
    } else {
        let wind = demo_wind(args.calm);
        let how_long = if cfg.parachute {
            format!("for good {:.0} m up, parachute fitted,", cfg.altitude_m)
        } else {
            format!("for {:.0} s", cfg.failure_duration_s)
        };
        println!(
            "NFFT demo: motor {} ({}) of the {} fails {how_long} at {:.1} m/s, wind {:.1} m/s + {:.1} m/s gusts{}",
            cfg.failed_motor,
            where_on_frame(&vehicle, cfg.failed_motor),
            script_frame_of(&vehicle).map_or("vehicle", |f| f.name),
            cfg.speed_mps,
            wind.steady_ned_mps.norm(),
            wind.turbulence_std_mps,
            args.phi
                .as_ref()
                .map(|p| format!(", trained φ {}", p.display()))
                .unwrap_or_default()
        );
        println!(
            "  {}",
            verdict::outcome_words(identified, isolation_s, realloc_s)
        );
        if let Some((n, b)) = &falls {
            let action = est.on_uncontrollable.action.name();
            let action = if args.shadow {
                format!("{action}, not sent (--shadow)")
            } else {
                action.to_string()
            };
            print_falls(uncontrollable_s, &action, n, b.as_ref());
        } else {
            print_peaks(&m_nfft, m_base.as_ref());
        }
        println!(
            "  uplink: {} frames, {} applied, {} rejected; wall time {:.1} s; files in {}",
            report.uplink.frames_sent,
            report.uplink.acks_applied,
            report.uplink.acks_rejected,
            wall.elapsed().as_secs_f64(),
            args.out.display()
        );
        let names: Vec<String> = pngs
            .iter()
            .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        println!("  plots: {}", names.join(", "));
    }
    Ok(())
}

fn print_peaks(nfft: &FlightMetrics, base: Option<&FlightMetrics>) {
    println!(
        "  {:<10} {:>10} {:>10} {:>10} {:>14}",
        "", "roll °", "pitch °", "yaw °", "mean pos err m"
    );
    let row = |name: &str, m: &FlightMetrics| {
        println!(
            "  {:<10} {:>10.2} {:>10.2} {:>10.2} {:>14.2}",
            name,
            m.peak_error_deg.roll,
            m.peak_error_deg.pitch,
            m.peak_error_deg.yaw,
            m.mean_position_error_m
        )
    };
    row("nfft", nfft);
    if let Some(b) = base {
        row("baseline", b);
    }
}

/// The parachute lap: the baseline's release is ArduCopter's own crash check.
fn print_falls(
    uncontrollable_s: Option<f64>,
    action: &str,
    nfft: &FallMetrics,
    base: Option<&FallMetrics>,
) {
    match uncontrollable_s {
        Some(t) => println!("  nfft called it uncontrollable {t:.3} s after onset: {action}"),
        None => println!("  nfft never called it uncontrollable"),
    }
    println!(
        "  {:<10} {:>11} {:>12} {:>8} {:>13}",
        "", "released s", "alt lost m", "tilt °", "impact m/s"
    );
    let or = |v: Option<f64>, none: &str| v.map_or(none.to_string(), |v| format!("{v:.3}"));
    let row = |name: &str, f: &FallMetrics| {
        println!(
            "  {:<10} {:>11} {:>12.2} {:>8.0} {:>13}",
            name,
            or(f.release_s, "never"),
            f.altitude_lost_m,
            f.tilt_deg,
            f.impact_mps
                .map_or("in the air".to_string(), |v| format!("{v:.1}"))
        )
    };
    row("nfft", nfft);
    if let Some(b) = base {
        row("ArduCopter", b);
    }
}
