//! Whether a set of ArduPilot parameters belongs to a vehicle file: FRAME_CLASS, the motors the
//! SERVOn_FUNCTIONs drive and MOT_* against the file. `nfft replay` checks a log's own
//! PARAM_VALUEs (an 8-motor log replayed with a quad's file "identifies" motors that mean
//! nothing), `nfft sim` the .parm files given with its vehicle.

use std::collections::BTreeMap;

use crate::model::Vehicle;

/// Motors of ArduPilot's built-in frame classes (AP_Motors_Class.h, AP_MotorsMatrix.cpp).
/// The scripting classes (15, 17) and unknown ones say nothing about the count.
fn motors_of_frame_class(class: f32) -> Option<usize> {
    match class.round() as i64 {
        1 => Some(4),   // quad
        2 => Some(6),   // hexa
        3 => Some(8),   // octa
        4 => Some(8),   // octaquad
        5 => Some(6),   // y6
        7 => Some(3),   // tri
        10 => Some(2),  // bicopter
        12 => Some(12), // dodecahexa
        14 => Some(10), // deca
        _ => None,
    }
}

/// ArduPilot's output function of a motor: Motor1..8 are 33..40, Motor9..12 are 82..85.
pub fn motor_of_function(function: f32) -> Option<u8> {
    match function.round() as i64 {
        f @ 33..=40 => Some((f - 32) as u8),
        f @ 82..=85 => Some((f - 73) as u8),
        _ => None,
    }
}

/// Close enough for parameters stored as f32 and written by hand in a TOML file.
fn same(a: f64, b: f32) -> bool {
    (a - b as f64).abs() <= 1e-3 * a.abs().max(1.0)
}

/// Every way the log's parameters contradict `vehicle`, as sentences naming both values.
/// MOT_THST_HOVER is not compared: ArduCopter learns it in flight (MOT_HOVER_LEARN).
/// `source` names where the parameters came from ("the log's").
pub fn mismatches(
    params: &BTreeMap<String, f32>,
    source: &str,
    vehicle: &Vehicle,
    path: &str,
) -> Vec<String> {
    let mut out = Vec::new();
    let n = vehicle.motor_count();
    if let Some(class) = params.get("FRAME_CLASS") {
        if let Some(k) = motors_of_frame_class(*class).filter(|k| *k != n) {
            out.push(format!(
                "{source} FRAME_CLASS {class} has {k} motors; {path} has {n}"
            ));
        }
    }
    let mut driven: Vec<u8> = params
        .iter()
        .filter(|(name, _)| name.starts_with("SERVO") && name.ends_with("_FUNCTION"))
        .filter_map(|(_, f)| motor_of_function(*f))
        .collect();
    driven.sort_unstable();
    driven.dedup();
    let mut wanted: Vec<u8> = vehicle.rotors().iter().map(|r| r.motor).collect();
    wanted.sort_unstable();
    if !driven.is_empty() && driven != wanted {
        let list = |v: &[u8]| v.iter().map(u8::to_string).collect::<Vec<_>>().join(", ");
        out.push(format!(
            "{source} SERVOn_FUNCTIONs drive motors {}; {path} has motors {}",
            list(&driven),
            list(&wanted)
        ));
    }
    let oc = vehicle.output_chain();
    for (name, value) in [
        ("MOT_PWM_MIN", oc.pwm_min_us),
        ("MOT_PWM_MAX", oc.pwm_max_us),
        ("MOT_SPIN_MIN", oc.spin_min),
        ("MOT_SPIN_MAX", oc.spin_max),
        ("MOT_SPIN_ARM", oc.spin_arm),
        ("MOT_THST_EXPO", oc.thrust_expo),
    ] {
        if let Some(logged) = params.get(name) {
            if !same(value, *logged) {
                out.push(format!("{source} {name} is {logged}; {path} has {value}"));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn functions_and_classes_map_to_motors() {
        assert_eq!(motor_of_function(33.0), Some(1));
        assert_eq!(motor_of_function(40.0), Some(8));
        assert_eq!(motor_of_function(82.0), Some(9));
        assert_eq!(motor_of_function(85.0), Some(12));
        assert_eq!(motor_of_function(41.0), None);
        assert_eq!(motors_of_frame_class(3.0), Some(8));
        assert_eq!(motors_of_frame_class(17.0), None);
    }
}
