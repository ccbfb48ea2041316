//! The NFFT_FRAME layouts the bridge checks against (src/model/script_frame.rs) are the ones
//! lua/nfft_mixer.lua installs, and every shipped vehicle file is one of them.

use nfft::model::script_frame::{script_frame_of, SCRIPT_FRAMES};
use nfft::model::{Spin, Vehicle};

/// `FRAMES[k] = { {angle, yaw, order}, ... }` entries of the script, in index order.
fn lua_frames() -> Vec<(u8, Vec<(f64, f64)>)> {
    let src = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/lua/nfft_mixer.lua"))
        .unwrap();
    let mut frames = Vec::new();
    for line in src.lines() {
        let t = line.trim();
        let Some(rest) = t.strip_prefix('[') else {
            continue;
        };
        let Some((index, body)) = rest.split_once("] = {") else {
            continue;
        };
        let Ok(index) = index.trim().parse::<u8>() else {
            continue;
        };
        let motors = body
            .split('{')
            .filter_map(|m| {
                let nums: Vec<f64> = m
                    .split([',', '}'])
                    .filter_map(|x| x.trim().parse().ok())
                    .collect();
                (nums.len() >= 2).then(|| (nums[0], nums[1]))
            })
            .collect();
        frames.push((index, motors));
    }
    frames
}

#[test]
fn the_rust_layouts_are_the_scripts() {
    let lua = lua_frames();
    assert_eq!(lua.len(), SCRIPT_FRAMES.len(), "{lua:?}");
    for ((index, motors), frame) in lua.iter().zip(SCRIPT_FRAMES.iter()) {
        assert_eq!(*index, frame.index);
        let rust: Vec<(f64, f64)> = frame
            .layout()
            .iter()
            .map(|&(a, s)| (a, if s == Spin::Ccw { 1.0 } else { -1.0 }))
            .collect();
        assert_eq!(motors, &rust, "NFFT_FRAME {index} ({})", frame.name);
    }
}

#[test]
fn every_shipped_vehicle_file_is_a_script_layout() {
    for (file, want) in [
        ("params/octocopter.toml", 0),
        ("params/sitl-octa.toml", 0),
        ("params/quad-x.toml", 2),
        ("params/hexa-x.toml", 3),
    ] {
        let v = Vehicle::load(concat!(env!("CARGO_MANIFEST_DIR"), "/").to_string() + file).unwrap();
        let got = script_frame_of(&v).map(|f| f.index);
        assert_eq!(got, Some(want), "{file}");
    }
}
