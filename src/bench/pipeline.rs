//! `pipeline_latency_us`: one telemetry frame in to the uplink frame out, on the bridge's own
//! code: MAVLink bytes → decode → telemetry ingest → estimator → allocation (when the estimate
//! changes) → channel frame → TUNNEL → MAVLink bytes. The frames are recorded first from the
//! embedded octocopter hovering with motor 6 failing half-way, so the allocation really runs.
//! `rss_mib`: the process's resident set afterwards (an upper bound for the bridge: this process
//! also holds the simulator).

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, MessageData};

use super::{time_us, Report};
use crate::channel::tunnel;
use crate::channel::uplink::{Uplink, UplinkConfig};
use crate::estimate::config::EstimatorConfig;
use crate::model::Vehicle;
use crate::run::{Pipeline, PipelineConfig};
use crate::sim::{FailureEvent, SimVehicle, SimVehicleConfig};
use crate::sitl::endpoint::telemetry;
use crate::sitl::VehicleSnapshot;
use crate::telemetry::{StreamMonitor, TelemetryIngest, ALL_STREAMS};

const OCTOCOPTER: &str = include_str!("../../params/octocopter.toml");

fn record_frames(vehicle: &Vehicle, seconds: f64) -> Vec<Vec<u8>> {
    let mut sv = SimVehicle::new(vehicle.clone(), SimVehicleConfig::default());
    sv.run_for(1.0);
    let fail_at = sv.time_s() + seconds / 2.0;
    sv.inject_failure(FailureEvent::complete(6, fail_at, None));
    let mut frames = Vec::new();
    let mut msgs = Vec::new();
    let ids = [
        mavlink::dialects::ardupilotmega::HIGHRES_IMU_DATA::ID,
        mavlink::dialects::ardupilotmega::ATTITUDE_QUATERNION_DATA::ID,
        mavlink::dialects::ardupilotmega::SERVO_OUTPUT_RAW_DATA::ID,
        mavlink::dialects::ardupilotmega::LOCAL_POSITION_NED_DATA::ID,
    ];
    let heartbeat = crate::link::messages::heartbeat();
    let steps = (seconds / 0.005) as usize;
    for k in 0..steps {
        sv.run_for(0.005);
        let t = sv.telemetry();
        let n = t.motor_count;
        let snap = VehicleSnapshot {
            time_us: t.time_us,
            specific_force_body_mps2: t.specific_force_body_mps2,
            gyro_body_radps: t.gyro_body_radps,
            attitude: t.attitude,
            position_ned_m: t.position_ned_m,
            velocity_ned_mps: t.velocity_ned_mps,
            servo_pwm_us: t.pwm_us[..n].iter().map(|p| p.round() as u16).collect(),
            motor_rpm: None,
        };
        msgs.clear();
        if k % 200 == 0 {
            msgs.push(armed_heartbeat(&heartbeat));
        }
        for id in ids {
            telemetry(id, &snap, n, &mut msgs);
        }
        for m in &msgs {
            let mut buf = Vec::with_capacity(64);
            let header = MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: (k % 256) as u8,
            };
            if mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V2, header, m).is_ok() {
                frames.push(buf);
            }
        }
    }
    frames
}

/// The vehicle's heartbeat says armed, as ArduCopter's does in flight.
fn armed_heartbeat(template: &MavMessage) -> MavMessage {
    use mavlink::dialects::ardupilotmega::{MavAutopilot, MavModeFlag, MavType};
    let MavMessage::HEARTBEAT(mut h) = template.clone() else {
        return template.clone();
    };
    h.mavtype = MavType::MAV_TYPE_OCTOROTOR;
    h.autopilot = MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA;
    h.base_mode =
        MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    MavMessage::HEARTBEAT(h)
}

fn rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

pub fn run(report: &mut Report) {
    let Ok(vehicle) = Vehicle::from_toml_str(OCTOCOPTER, "params/octocopter.toml".as_ref()) else {
        return;
    };
    let frames = record_frames(&vehicle, 20.0);
    let Ok(mut pipeline) = Pipeline::new(
        &vehicle,
        EstimatorConfig::default(),
        PipelineConfig::default(),
    ) else {
        return;
    };
    let mut ingest = TelemetryIngest::new(StreamMonitor::new(&ALL_STREAMS, 0, 1_000_000));
    let mut uplink = Uplink::new(UplinkConfig::default());
    let mut wire = Vec::with_capacity(300);
    let mut i = 0usize;
    let (mut estimates, mut mixers, mut sent) = (0u64, 0u64, 0u64);
    let mut host_us = 1_000_000u64;
    let stats = time_us(frames.len().min(16_000), || {
        let frame = &frames[i % frames.len()];
        i += 1;
        host_us += 1250;
        let Ok((_, msg)) = MavlinkReader::new(&frame[..]).read_any_message::<MavMessage>() else {
            return;
        };
        let Some(sample) = ingest.step(host_us, &msg) else {
            return;
        };
        let Some(est) = pipeline.push(&sample) else {
            return;
        };
        estimates += 1;
        if let Some(cmd) = pipeline.allocate(&est) {
            mixers += 1;
            if cmd.nominal {
                uplink.revert();
            } else {
                let _ = uplink.set_table(&cmd.table);
            }
        }
        if let Some(out) = uplink.poll(host_us / 1000) {
            if let Ok(t) = tunnel::wrap(out, 1, 1) {
                wire.clear();
                let header = MavHeader {
                    system_id: 1,
                    component_id: 191,
                    sequence: 0,
                };
                let _ = mavlink::write_versioned_msg(&mut wire, MavlinkVersion::V2, header, &t);
                sent += 1;
            }
        }
    });
    report.insert_stats("pipeline_latency_us", stats);
    // What the timed frames exercised, so a fast figure cannot hide a path that never ran.
    report.insert_number("pipeline_estimates", estimates as f64);
    report.insert_number("pipeline_mixers", mixers as f64);
    report.insert_number("pipeline_frames_out", sent as f64);
    if let Some(rss) = rss_mib() {
        report.insert_number("rss_mib", rss);
    }
}
