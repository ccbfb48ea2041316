//! Which of lua/nfft_mixer.lua's nominal layouts (its NFFT_FRAME parameter) a vehicle file
//! describes. The script installs that layout's factors at boot and falls back to them on its
//! watchdog, so a vehicle flown with the wrong NFFT_FRAME would revert to a mixer for another
//! airframe exactly when the companion is gone.
//!
//! The layouts are ArduPilot's own frame definitions (libraries/AP_Motors/AP_MotorsMatrix.cpp,
//! setup_motors): bearing in degrees clockwise from the nose and spin, motor 1 first.

use super::{Spin, Vehicle};

/// A layout NFFT_FRAME can select.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptFrame {
    /// The NFFT_FRAME value.
    pub index: u8,
    pub name: &'static str,
    layout: &'static [(f64, Spin)],
}

use Spin::{Ccw, Cw};

/// Must list the layouts in the order of `FRAMES` in lua/nfft_mixer.lua (tests/model_script_frame.rs
/// reads the script to check).
pub const SCRIPT_FRAMES: [ScriptFrame; 4] = [
    ScriptFrame {
        index: 0,
        name: "octa plus",
        layout: &[
            (0.0, Cw),
            (180.0, Cw),
            (45.0, Ccw),
            (135.0, Ccw),
            (-45.0, Ccw),
            (-135.0, Ccw),
            (-90.0, Cw),
            (90.0, Cw),
        ],
    },
    ScriptFrame {
        index: 1,
        name: "octa X",
        layout: &[
            (22.5, Cw),
            (-157.5, Cw),
            (67.5, Ccw),
            (157.5, Ccw),
            (-22.5, Ccw),
            (-112.5, Ccw),
            (-67.5, Cw),
            (112.5, Cw),
        ],
    },
    ScriptFrame {
        index: 2,
        name: "quad X",
        layout: &[(45.0, Ccw), (-135.0, Ccw), (-45.0, Cw), (135.0, Cw)],
    },
    ScriptFrame {
        index: 3,
        name: "hexa X",
        layout: &[
            (90.0, Cw),
            (-90.0, Ccw),
            (-30.0, Cw),
            (150.0, Ccw),
            (30.0, Ccw),
            (-150.0, Cw),
        ],
    },
];

/// Bearings within this of the layout's count as the same arm: vehicle files give positions,
/// and a hand-measured airframe is off by a little.
const BEARING_TOLERANCE_DEG: f64 = 2.0;

impl ScriptFrame {
    pub fn by_index(index: f32) -> Option<&'static ScriptFrame> {
        SCRIPT_FRAMES.iter().find(|f| f32::from(f.index) == index)
    }

    /// The layout's motors as (bearing clockwise from the nose in degrees, spin), motor 1 first.
    pub fn layout(&self) -> &'static [(f64, Spin)] {
        self.layout
    }

    fn matches(&self, vehicle: &Vehicle) -> bool {
        let rotors = vehicle.rotors();
        rotors.len() == self.layout.len()
            && rotors.iter().zip(self.layout).all(|(r, &(angle, spin))| {
                // Body x forward, y right: the bearing clockwise from the nose is atan2(y, x).
                let bearing = r.position_m.y.atan2(r.position_m.x).to_degrees();
                let off = (bearing - angle + 540.0).rem_euclid(360.0) - 180.0;
                r.spin == spin && off.abs() <= BEARING_TOLERANCE_DEG
            })
    }
}

/// The layout `vehicle` has, or None when it is none of the script's (the script cannot fly it).
pub fn script_frame_of(vehicle: &Vehicle) -> Option<&'static ScriptFrame> {
    SCRIPT_FRAMES.iter().find(|f| f.matches(vehicle))
}
