//! The embedded vehicle sends what its scripts pass to `gcs:send_named_float` as
//! NAMED_VALUE_FLOAT on its MAVLink link, as the firmware does on every GCS link: a ground
//! station on `nfft sim` graphs nfft_mixer.lua's NFE1..NFEn and NFST as it would on SITL.

use std::path::Path;

use mavlink::dialects::ardupilotmega::MavMessage;
use nfft::model::Vehicle;
use nfft::sim::SimVehicleConfig;
use nfft::sitl::embedded::EmbeddedVehicle;
use nfft::sitl::runner::SimulatedAutopilot;

#[test]
fn the_mixer_scripts_named_floats_go_out_as_named_value_float() {
    let v = Vehicle::load("params/sitl-octa.toml").unwrap();
    let mut ev = EmbeddedVehicle::new(
        v,
        SimVehicleConfig::default(),
        Some(Path::new("lua")),
        &[Path::new("params/sitl-octa.parm")],
        Some(0),
    )
    .unwrap();
    let mut got = Vec::new();
    let mut texts = Vec::new();
    let n = (2.2 / ev.dt_s()).round() as usize;
    for _ in 0..n {
        ev.step();
        ev.drain(&mut got, &mut texts);
    }
    let floats: Vec<(u32, String, f32)> = got
        .iter()
        .filter_map(|m| match m {
            MavMessage::NAMED_VALUE_FLOAT(d) => Some((
                d.time_boot_ms,
                d.name.to_str().unwrap().to_string(),
                d.value,
            )),
            _ => None,
        })
        .collect();
    let nfst: Vec<_> = floats.iter().filter(|f| f.1 == "NFST").collect();
    eprintln!("{nfst:?}");
    // NFFT_GCS_HZ 2 over 2.2 s: at 0, 0.5, ... 2.0 s.
    assert_eq!(nfst.len(), 5, "{floats:?}");
    assert!(nfst.iter().all(|f| f.2 == 0.0));
    for w in nfst.windows(2) {
        assert!((490..=520).contains(&(w[1].0 - w[0].0)), "{nfst:?}");
    }
    for m in 1..=8 {
        let name = format!("NFE{m}");
        let s: Vec<_> = floats.iter().filter(|f| f.1 == name).collect();
        assert_eq!(s.len(), 5, "{name}");
        assert!(s.iter().all(|f| f.2 == 1.0), "{name}: {s:?}");
    }
    assert!(!floats.iter().any(|f| f.1 == "NFE9"));
}
