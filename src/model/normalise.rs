//! Factor normalisation as ArduPilot applies it at frame setup
//! (libraries/AP_Motors/AP_MotorsMatrix.cpp, `normalise_rpy_factors`): roll, pitch and yaw are
//! scaled so the largest magnitude on each axis is 0.5, throttle so the largest is 1 and none is
//! negative. `Motors_dynamic:load_factors` does NOT go through this; see sim/fc/mixer.rs.

use super::factors::FactorTable;

/// Normalises `table` in place, in f32 as the flight controller computes it.
pub fn normalise_rpy_factors(table: &mut FactorTable) {
    let (mut roll, mut pitch, mut yaw, mut thr) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
    for r in table.rows() {
        roll = roll.max(r.roll.abs());
        pitch = pitch.max(r.pitch.abs());
        yaw = yaw.max(r.yaw.abs());
        thr = thr.max(r.throttle.max(0.0));
    }
    for r in table.rows_mut() {
        if roll != 0.0 {
            r.roll = 0.5 * r.roll / roll;
        }
        if pitch != 0.0 {
            r.pitch = 0.5 * r.pitch / pitch;
        }
        if yaw != 0.0 {
            r.yaw = 0.5 * r.yaw / yaw;
        }
        if thr != 0.0 {
            r.throttle = (r.throttle / thr).max(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::MotorFactors;

    #[test]
    fn largest_magnitude_becomes_half_and_throttle_one() {
        let rows = [
            MotorFactors {
                throttle: 2.0,
                roll: -3.0,
                pitch: 1.0,
                yaw: 1.0,
            },
            MotorFactors {
                throttle: -1.0,
                roll: 1.5,
                pitch: -4.0,
                yaw: -1.0,
            },
        ];
        let mut t = FactorTable::new(&rows).unwrap();
        normalise_rpy_factors(&mut t);
        let r = t.rows();
        assert_eq!(
            r[0],
            MotorFactors {
                throttle: 1.0,
                roll: -0.5,
                pitch: 0.125,
                yaw: 0.5
            }
        );
        assert_eq!(
            r[1],
            MotorFactors {
                throttle: 0.0,
                roll: 0.25,
                pitch: -0.5,
                yaw: -0.5
            }
        );
    }
}
