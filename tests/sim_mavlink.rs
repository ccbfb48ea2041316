//! `nfft sim` against pymavlink, a third-party MAVLink stack: it must answer like ArduPilot SITL.

mod pymavlink_support;

use std::process::{Command, Stdio};

struct Killed(std::process::Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn pymavlink_flies_the_embedded_vehicle_like_sitl() {
    let Some(python) = pymavlink_support::python() else {
        return;
    };
    let port = 14600 + (std::process::id() % 300) as u16;
    let addr = format!("127.0.0.1:{port}");
    let _sim = Killed(
        Command::new(env!("CARGO_BIN_EXE_nfft"))
            .args([
                "sim",
                "--speedup",
                "4",
                "--duration",
                "300",
                "--listen",
                &addr,
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start nfft sim"),
    );
    std::thread::sleep(std::time::Duration::from_millis(300));
    let out = Command::new(&python)
        .arg("-u")
        .arg(pymavlink_support::script("sim_gcs.py"))
        .arg(&addr)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "sim_gcs.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{r}");
    assert_eq!(r["heartbeat_type"], 14, "MAV_TYPE_OCTOROTOR");
    assert_eq!(r["autopilot"], 3, "MAV_AUTOPILOT_ARDUPILOTMEGA");
    for k in [
        "interval_attitude",
        "interval_local_pos",
        "interval_esc14",
        "mode_guided",
        "arm",
        "takeoff",
        "mode_land",
    ] {
        assert_eq!(r[k], 0, "{k}: expected MAV_RESULT_ACCEPTED in {r}");
    }
    assert_ne!(r["interval_400hz_refused"], 0);
    assert_ne!(r["interval_esc58_alone_refused"], 0);
    assert_eq!(r["frame_class"], 17.0);
    assert_eq!(r["servo8_function"], 40.0);
    assert_eq!(
        r["script_param_nfft_enable"], 1.0,
        "the mixer script's own parameter table is served"
    );
    let rate = r["attitude_rate_hz"].as_f64().unwrap();
    assert!(
        (rate - 200.0).abs() < 10.0,
        "ATTITUDE at {rate} Hz of vehicle time, asked 200"
    );
    assert!(
        r["esc58_messages"].as_u64().unwrap() > 0,
        "a 1_TO_4 request brings 5_TO_8 too"
    );
    let alt = r["altitude_m"].as_f64().unwrap();
    assert!((alt - 10.0).abs() < 1.0, "took off to {alt} m");
    assert_eq!(r["sim_engine_fail_ack"], 1.0);
    assert!(r["unknown_param_echo"].is_null(), "{r}");
}
