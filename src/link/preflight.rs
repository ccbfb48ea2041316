//! Pre-flight checks on the vehicle's parameters: refuse to start, saying why, when the flight
//! controller is not set up the way the bridge needs. Plain synchronous code over a readout.

use super::params::ParamReadout;
use crate::model::script_frame::{script_frame_of, ScriptFrame};
use crate::model::Vehicle;

/// FRAME_CLASS 17: the dynamic scripting matrix (AP_Motors_Class.h, MOTOR_FRAME_DYNAMIC_SCRIPTING_MATRIX),
/// the only frame whose mixer a Lua script may replace in flight.
pub const FRAME_CLASS_DYNAMIC_SCRIPTING: u8 = 17;
/// Servo outputs whose functions we read (SERVO_OUTPUT_RAW port 0 covers these 16).
pub const SERVO_CHANNELS: u8 = 16;

/// What the bridge needs of this vehicle (from the vehicle file and the run options).
#[derive(Debug, Clone)]
pub struct VehicleRequirements {
    pub motor_count: usize,
    /// 1-based servo channel driving each motor (index 0 = ArduPilot motor 1).
    pub motor_servos: Vec<u8>,
    /// Parameters our Lua scripts create when they start: their presence shows the scripts run.
    pub script_params: Vec<String>,
    /// `--shadow` sends nothing that changes the vehicle, so any frame class is allowed.
    pub shadow: bool,
    /// The NFFT_FRAME the vehicle file's geometry is (None: it is none of the script's layouts,
    /// or the requirements come from no vehicle file and the check is off).
    pub script_frame: Option<u8>,
    /// The vehicle file has a geometry but no NFFT_FRAME layout matches it.
    pub unknown_frame: bool,
    /// The output chain the vehicle file assumes, and the file's name for messages. The
    /// flight controller's MOT_* must agree, or the model's thrust would be wrong.
    pub expected_output: Option<(OutputParams, String)>,
    /// The ids the bridge sends with: the script must accept them (None: not checked).
    pub companion: Option<CompanionIds>,
}

/// Who the bridge is on the vehicle's MAVLink network. nfft_mixer.lua takes TUNNEL frames
/// only from NFFT_CSYS (0: the vehicle's own system id) and NFFT_CCMP, never from component 1,
/// and it refuses the others without a word to the sender: a mismatch must be caught here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CompanionIds {
    /// `--sysid` and `--compid`.
    pub system: u8,
    pub component: u8,
    /// `--target-system`: the vehicle's MAV_SYSID, which NFFT_CSYS 0 stands for.
    pub vehicle_system: u8,
}

impl VehicleRequirements {
    /// The project convention: motor i on SERVO(i+1) with SERVOn_FUNCTION 33+i.
    pub fn conventional(motor_count: usize) -> Self {
        Self {
            motor_count,
            motor_servos: (1..=motor_count as u8).collect(),
            script_params: Vec::new(),
            shadow: false,
            script_frame: None,
            unknown_frame: false,
            expected_output: None,
            companion: None,
        }
    }

    /// What `vehicle` (loaded from `file`) needs: its motors on SERVOn for motor n, its
    /// MOT_* chain, and lua/nfft_mixer.lua running with the settings the bridge talks to.
    pub fn for_vehicle(vehicle: &Vehicle, file: &str, shadow: bool) -> Self {
        let chain = vehicle.output_chain();
        let motor_servos: Vec<u8> = vehicle.rotors().iter().map(|r| r.motor).collect();
        let frame = script_frame_of(vehicle);
        Self {
            motor_count: vehicle.motor_count(),
            motor_servos: motor_servos.clone(),
            script_params: SCRIPT_PARAMS.iter().map(|s| s.to_string()).collect(),
            shadow,
            script_frame: frame.map(|f| f.index),
            unknown_frame: frame.is_none(),
            expected_output: Some((
                OutputParams {
                    frame_class: FRAME_CLASS_DYNAMIC_SCRIPTING,
                    pwm_min_us: chain.pwm_min_us as f32,
                    pwm_max_us: chain.pwm_max_us as f32,
                    spin_min: chain.spin_min as f32,
                    spin_max: chain.spin_max as f32,
                    thrust_expo: chain.thrust_expo as f32,
                    motor_servos,
                },
                file.to_string(),
            )),
            companion: None,
        }
    }

    /// Every parameter the checks look at.
    pub fn param_names(&self) -> Vec<String> {
        let mut names: Vec<String> = [
            "FRAME_CLASS",
            "SCR_ENABLE",
            "MOT_PWM_MIN",
            "MOT_PWM_MAX",
            "MOT_SPIN_MIN",
            "MOT_SPIN_MAX",
            "MOT_THST_EXPO",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        names.extend((1..=SERVO_CHANNELS).map(|n| format!("SERVO{n}_FUNCTION")));
        names.extend(self.script_params.iter().cloned());
        names
    }
}

/// Parameters lua/nfft_mixer.lua creates when it starts: their presence shows it runs, and
/// their values say whether it listens to the bridge.
pub const SCRIPT_PARAMS: [&str; 5] = [
    "NFFT_ENABLE",
    "NFFT_TRANSPORT",
    "NFFT_FRAME",
    "NFFT_CSYS",
    "NFFT_CCMP",
];

/// The output chain the model needs (MOT_* is ArduPilot's thrust curve, AP_MotorsMulticopter.cpp).
#[derive(Debug, Clone, PartialEq)]
pub struct OutputParams {
    pub frame_class: u8,
    pub pwm_min_us: f32,
    pub pwm_max_us: f32,
    pub spin_min: f32,
    pub spin_max: f32,
    pub thrust_expo: f32,
    /// 1-based servo channel of each motor, as the vehicle reports it.
    pub motor_servos: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PreflightError {
    #[error("parameter {name} did not arrive from the vehicle")]
    Missing { name: String },
    #[error("parameter {name} = {value}: expected {expected}")]
    OutOfRange {
        name: String,
        value: f32,
        expected: &'static str,
    },
    #[error("FRAME_CLASS is {got}: expected 17 (dynamic scripting matrix) so the bridge may change the mixer; set FRAME_CLASS 17 or run with --shadow")]
    FrameClass { got: f32 },
    #[error("SCR_ENABLE is {got}: expected 1 (Lua scripting on) for the bridge's scripts")]
    ScriptingOff { got: f32 },
    #[error("the bridge's Lua scripts are not running: their parameters {missing:?} are absent (are the scripts in APM/scripts/ and did they start?)")]
    ScriptsNotRunning { missing: Vec<String> },
    #[error("the vehicle's nfft_mixer.lua is older than this bridge: it runs but lacks {missing:?}; copy this release's lua/nfft_mixer.lua to APM/scripts/ and reboot the flight controller")]
    ScriptOutdated { missing: Vec<String> },
    #[error("NFFT_ENABLE is {got}: nfft_mixer.lua refuses every frame; set NFFT_ENABLE 1 (takes effect at once)")]
    ScriptDisabled { got: f32 },
    #[error("NFFT_TRANSPORT is {got} (scripting serial port only), but the bridge sends its frames in MAVLink TUNNEL: set NFFT_TRANSPORT 2 and reboot the flight controller (the script reads it at start)")]
    ScriptTransport { got: f32 },
    #[error("NFFT_FRAME is {got} ({got_name}), but {file} is a{article} {want_name} (NFFT_FRAME {want}): set NFFT_FRAME {want} and reboot the flight controller (the script reads it at start)")]
    ScriptFrame {
        got: f32,
        got_name: &'static str,
        want: u8,
        want_name: &'static str,
        article: &'static str,
        file: String,
    },
    #[error("{}", companion_text(*.csys, *.ccmp, *.ids))]
    CompanionIds {
        csys: f32,
        ccmp: f32,
        ids: CompanionIds,
    },
    #[error("{file} is none of nfft_mixer.lua's layouts (NFFT_FRAME: octa plus, octa X, quad X, hexa X, with ArduPilot's motor order and spins), so its nominal mixer cannot be installed on the vehicle")]
    UnknownFrame { file: String },
    #[error("motor {motor}: the vehicle file puts it on SERVO{expected}, but the vehicle drives it from {found}")]
    MotorMap {
        motor: usize,
        expected: u8,
        found: String,
    },
    #[error(
        "{name} is {vehicle_value} on the vehicle but {file_value} in {file}: make them agree"
    )]
    ModelMismatch {
        name: &'static str,
        vehicle_value: f32,
        file_value: f32,
        file: String,
    },
    #[error("SERVO{servo}_FUNCTION is {function} (motor {motor}), but the vehicle file has {motor_count} motors")]
    ExtraMotor {
        servo: u8,
        function: f32,
        motor: usize,
        motor_count: usize,
    },
}

fn companion_text(csys: f32, ccmp: f32, ids: CompanionIds) -> String {
    let (sys, comp) = (ids.system, ids.component);
    if comp == 1 {
        return format!("--compid 1 is the autopilot's own component, from which nfft_mixer.lua never takes a frame: run with --compid {ccmp} (NFFT_CCMP), or the default 191");
    }
    let accepted_sys = if csys <= 0.0 {
        format!("{} (NFFT_CSYS 0: the vehicle's own)", ids.vehicle_system)
    } else {
        format!("{csys} (NFFT_CSYS)")
    };
    let want_sys = if csys <= 0.0 {
        f32::from(ids.vehicle_system)
    } else {
        csys
    };
    format!(
        "nfft_mixer.lua accepts TUNNEL frames only from system {accepted_sys}, component {ccmp} (NFFT_CCMP), but the bridge sends as system {sys}, component {comp}: run with --sysid {want_sys} --compid {ccmp}, or set NFFT_CSYS {sys} and NFFT_CCMP {comp} (they take effect at once)"
    )
}

/// All problems found, so a user fixes them in one go.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the vehicle is not set up for the bridge:\n  - {}", .problems.iter().map(|p| p.to_string()).collect::<Vec<_>>().join("\n  - "))]
pub struct PreflightFailure {
    pub problems: Vec<PreflightError>,
}

impl PreflightError {
    /// Whether this problem goes away by itself on a vehicle that is still booting: the
    /// scripts create their parameters seconds after the flight controller answers, so their
    /// absence is "not yet". Everything else is a setting someone must change: "wrong".
    pub fn is_not_yet(&self) -> bool {
        matches!(self, PreflightError::ScriptsNotRunning { missing }
            if missing.iter().all(|n| SCRIPT_PARAMS.contains(&n.as_str())))
    }
}

impl PreflightFailure {
    /// Every problem is one a booting vehicle outgrows: wait rather than refuse.
    pub fn is_not_yet(&self) -> bool {
        self.problems.iter().all(PreflightError::is_not_yet)
    }
}

/// ArduPilot motor number (1-based) of a servo function, if it is a motor
/// (SRV_Channel.h: k_motor1..8 = 33..40, k_motor9..12 = 82..85).
pub fn motor_of_function(function: f32) -> Option<usize> {
    if function.fract() != 0.0 {
        return None;
    }
    match function as i32 {
        f @ 33..=40 => Some((f - 32) as usize),
        f @ 82..=85 => Some((f - 73) as usize),
        _ => None,
    }
}

pub fn check(
    readout: &ParamReadout,
    req: &VehicleRequirements,
) -> Result<OutputParams, PreflightFailure> {
    let mut problems = Vec::new();
    let get = |name: &str, problems: &mut Vec<PreflightError>| -> Option<f32> {
        match readout.get(name) {
            None => {
                problems.push(PreflightError::Missing { name: name.into() });
                None
            }
            Some(v) if !v.is_finite() => {
                problems.push(PreflightError::OutOfRange {
                    name: name.into(),
                    value: v,
                    expected: "a finite number",
                });
                None
            }
            Some(v) => Some(v),
        }
    };
    let ranged = |name: &str,
                  ok: fn(f32) -> bool,
                  expected: &'static str,
                  problems: &mut Vec<PreflightError>| {
        let v = get(name, problems)?;
        if ok(v) {
            Some(v)
        } else {
            problems.push(PreflightError::OutOfRange {
                name: name.into(),
                value: v,
                expected,
            });
            None
        }
    };

    let frame_class = readout.get("FRAME_CLASS");
    if !req.shadow {
        match frame_class {
            None => problems.push(PreflightError::Missing {
                name: "FRAME_CLASS".into(),
            }),
            Some(v) if v != f32::from(FRAME_CLASS_DYNAMIC_SCRIPTING) => {
                problems.push(PreflightError::FrameClass { got: v })
            }
            _ => {}
        }
        match readout.get("SCR_ENABLE") {
            None => problems.push(PreflightError::ScriptsNotRunning {
                missing: vec!["SCR_ENABLE".into()],
            }),
            Some(v) if v != 1.0 => problems.push(PreflightError::ScriptingOff { got: v }),
            _ => {}
        }
        let missing: Vec<String> = req
            .script_params
            .iter()
            .filter(|n| readout.get(n).is_none())
            .cloned()
            .collect();
        // The script creates all of its parameters in one go, so some present and some absent
        // means a mixer script older than this bridge, which no wait will change.
        let present = req.script_params.len() - missing.len();
        if !missing.is_empty() && present > 0 {
            problems.push(PreflightError::ScriptOutdated { missing });
        } else if !missing.is_empty() {
            problems.push(PreflightError::ScriptsNotRunning { missing });
        }
        check_script_settings(readout, req, &mut problems);
    }

    let pwm_min = ranged(
        "MOT_PWM_MIN",
        |v| (800.0..=2200.0).contains(&v),
        "800..2200 µs (0, ArduPilot's 'use RC3 range', is not supported)",
        &mut problems,
    );
    let pwm_max = ranged(
        "MOT_PWM_MAX",
        |v| (800.0..=2200.0).contains(&v),
        "800..2200 µs",
        &mut problems,
    );
    if let (Some(lo), Some(hi)) = (pwm_min, pwm_max) {
        if lo >= hi {
            problems.push(PreflightError::OutOfRange {
                name: "MOT_PWM_MAX".into(),
                value: hi,
                expected: "more than MOT_PWM_MIN",
            });
        }
    }
    let spin_min = ranged(
        "MOT_SPIN_MIN",
        |v| (0.0..1.0).contains(&v),
        "0..1",
        &mut problems,
    );
    let spin_max = ranged(
        "MOT_SPIN_MAX",
        |v| v > 0.0 && v <= 1.0,
        "0..1",
        &mut problems,
    );
    if let (Some(lo), Some(hi)) = (spin_min, spin_max) {
        if lo >= hi {
            problems.push(PreflightError::OutOfRange {
                name: "MOT_SPIN_MAX".into(),
                value: hi,
                expected: "more than MOT_SPIN_MIN",
            });
        }
    }
    let expo = ranged(
        "MOT_THST_EXPO",
        |v| (-1.0..=1.0).contains(&v),
        "-1..1",
        &mut problems,
    );

    // Which servos drive which motor, as the vehicle has it.
    let mut servos_of_motor: Vec<Vec<u8>> = vec![Vec::new(); req.motor_count.max(12)];
    for servo in 1..=SERVO_CHANNELS {
        let name = format!("SERVO{servo}_FUNCTION");
        // A board with fewer outputs has fewer SERVOn_* parameters: only the outputs the motor
        // map needs must exist.
        if readout.get(&name).is_none() && !req.motor_servos.contains(&servo) {
            continue;
        }
        let Some(function) = get(&name, &mut problems) else {
            continue;
        };
        if let Some(motor) = motor_of_function(function) {
            if motor > req.motor_count {
                problems.push(PreflightError::ExtraMotor {
                    servo,
                    function,
                    motor,
                    motor_count: req.motor_count,
                });
            } else {
                servos_of_motor[motor - 1].push(servo);
            }
        }
    }
    let mut motor_servos = Vec::with_capacity(req.motor_count);
    for motor in 1..=req.motor_count {
        let expected = req
            .motor_servos
            .get(motor - 1)
            .copied()
            .unwrap_or(motor as u8);
        let found = &servos_of_motor[motor - 1];
        if found.as_slice() != [expected] {
            let found = match found.as_slice() {
                [] => "no servo output".to_string(),
                many => many
                    .iter()
                    .map(|s| format!("SERVO{s}"))
                    .collect::<Vec<_>>()
                    .join(" and "),
            };
            problems.push(PreflightError::MotorMap {
                motor,
                expected,
                found,
            });
        }
        motor_servos.push(expected);
    }

    let found = OutputParams {
        frame_class: frame_class.unwrap_or(0.0) as u8,
        pwm_min_us: pwm_min.unwrap_or_default(),
        pwm_max_us: pwm_max.unwrap_or_default(),
        spin_min: spin_min.unwrap_or_default(),
        spin_max: spin_max.unwrap_or_default(),
        thrust_expo: expo.unwrap_or_default(),
        motor_servos,
    };
    if let Some((expected, file)) = &req.expected_output {
        for (name, got, want, present) in [
            (
                "MOT_PWM_MIN",
                found.pwm_min_us,
                expected.pwm_min_us,
                pwm_min.is_some(),
            ),
            (
                "MOT_PWM_MAX",
                found.pwm_max_us,
                expected.pwm_max_us,
                pwm_max.is_some(),
            ),
            (
                "MOT_SPIN_MIN",
                found.spin_min,
                expected.spin_min,
                spin_min.is_some(),
            ),
            (
                "MOT_SPIN_MAX",
                found.spin_max,
                expected.spin_max,
                spin_max.is_some(),
            ),
            (
                "MOT_THST_EXPO",
                found.thrust_expo,
                expected.thrust_expo,
                expo.is_some(),
            ),
        ] {
            // Parameters travel as f32; anything past a few ulps is a real difference.
            if present && (got - want).abs() > 1e-4 * want.abs().max(1.0) {
                problems.push(PreflightError::ModelMismatch {
                    name,
                    vehicle_value: got,
                    file_value: want,
                    file: file.clone(),
                });
            }
        }
    }
    if !problems.is_empty() {
        return Err(PreflightFailure { problems });
    }
    Ok(found)
}

/// The script's own parameters: present (else ScriptsNotRunning said so), and set so that it
/// accepts the bridge's TUNNEL frames and reverts to this vehicle's nominal mixer.
fn check_script_settings(
    readout: &ParamReadout,
    req: &VehicleRequirements,
    problems: &mut Vec<PreflightError>,
) {
    let wanted = |name: &str| req.script_params.iter().any(|p| p == name);
    if wanted("NFFT_ENABLE") {
        if let Some(v) = readout.get("NFFT_ENABLE").filter(|v| *v != 1.0) {
            problems.push(PreflightError::ScriptDisabled { got: v });
        }
    }
    if wanted("NFFT_TRANSPORT") {
        // 1: TUNNEL only, 2: serial port and TUNNEL (lua/nfft_mixer.md).
        if let Some(v) = readout
            .get("NFFT_TRANSPORT")
            .filter(|v| *v != 1.0 && *v != 2.0)
        {
            problems.push(PreflightError::ScriptTransport { got: v });
        }
    }
    if let (Some(ids), Some(csys), Some(ccmp)) = (
        req.companion,
        readout.get("NFFT_CSYS"),
        readout.get("NFFT_CCMP"),
    ) {
        // As the script compares them (math.floor of the stored float).
        let (csys, ccmp) = (csys.floor(), ccmp.floor());
        let want_sys = if csys <= 0.0 {
            f32::from(ids.vehicle_system)
        } else {
            csys
        };
        if ids.component == 1
            || f32::from(ids.component) != ccmp
            || f32::from(ids.system) != want_sys
        {
            problems.push(PreflightError::CompanionIds { csys, ccmp, ids });
        }
    }
    let file = req
        .expected_output
        .as_ref()
        .map(|(_, f)| f.clone())
        .unwrap_or_else(|| "the vehicle file".into());
    if req.unknown_frame {
        problems.push(PreflightError::UnknownFrame { file });
        return;
    }
    if let (true, Some(want), Some(got)) = (
        wanted("NFFT_FRAME"),
        req.script_frame,
        readout.get("NFFT_FRAME"),
    ) {
        if got != f32::from(want) {
            let want_frame = ScriptFrame::by_index(f32::from(want));
            let want_name = want_frame.map_or("?", |f| f.name);
            problems.push(PreflightError::ScriptFrame {
                got,
                got_name: ScriptFrame::by_index(got).map_or("no such layout", |f| f.name),
                want,
                want_name,
                article: if want_name.starts_with('o') { "n" } else { "" },
                file,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn octa_scripting() -> ParamReadout {
        let mut r = ParamReadout::default();
        for (k, v) in [
            ("FRAME_CLASS", 17.0),
            ("SCR_ENABLE", 1.0),
            ("MOT_PWM_MIN", 1000.0),
            ("MOT_PWM_MAX", 2000.0),
            ("MOT_SPIN_MIN", 0.15),
            ("MOT_SPIN_MAX", 0.95),
            ("MOT_THST_EXPO", 0.65),
            ("NFFT_ENABLE", 1.0),
            ("NFFT_TRANSPORT", 2.0),
            ("NFFT_FRAME", 0.0),
            ("NFFT_CSYS", 0.0),
            ("NFFT_CCMP", 191.0),
        ] {
            r.values.insert(k.into(), v);
        }
        for n in 1..=16u8 {
            let f = if n <= 8 { 32.0 + f32::from(n) } else { 0.0 };
            r.values.insert(format!("SERVO{n}_FUNCTION"), f);
        }
        r
    }

    fn req() -> VehicleRequirements {
        VehicleRequirements {
            script_params: vec!["NFFT_ENABLE".into()],
            ..VehicleRequirements::conventional(8)
        }
    }

    #[test]
    fn a_vehicle_set_up_right_passes() {
        let p = check(&octa_scripting(), &req()).unwrap();
        assert_eq!(p.motor_servos, (1..=8).collect::<Vec<u8>>());
        assert_eq!(p.thrust_expo, 0.65);
        assert_eq!(p.frame_class, 17);
    }

    #[test]
    fn each_setup_fault_is_named() {
        let mut r = octa_scripting();
        r.values.insert("FRAME_CLASS".into(), 3.0);
        r.values.remove("NFFT_ENABLE");
        r.values.insert("SERVO3_FUNCTION".into(), 36.0); // motor 4 twice, motor 3 nowhere
        r.values.insert("SERVO9_FUNCTION".into(), 82.0); // motor 9 on an octa
        r.values.insert("MOT_SPIN_MIN".into(), f32::NAN);
        let e = check(&r, &req()).unwrap_err();
        let text = e.to_string();
        for needle in [
            "FRAME_CLASS is 3",
            "NFFT_ENABLE",
            "motor 3: the vehicle file puts it on SERVO3, but the vehicle drives it from no servo output",
            "motor 4: the vehicle file puts it on SERVO4, but the vehicle drives it from SERVO3 and SERVO4",
            "SERVO9_FUNCTION is 82 (motor 9), but the vehicle file has 8 motors",
            "MOT_SPIN_MIN = NaN",
        ] {
            assert!(text.contains(needle), "missing `{needle}` in:\n{text}");
        }
        assert_eq!(e.problems.len(), 6, "{text}");
    }

    #[test]
    fn the_vehicle_files_chain_and_motors_must_match_the_vehicles() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/params/sitl-octa.toml");
        let vehicle = Vehicle::load(path).unwrap();
        let req = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false);
        assert_eq!(req.motor_servos, (1..=8).collect::<Vec<u8>>());
        assert!(check(&octa_scripting(), &req).is_ok());
        let mut r = octa_scripting();
        r.values.insert("MOT_THST_EXPO".into(), 0.5);
        let e = check(&r, &req).unwrap_err().to_string();
        assert!(
            e.contains("MOT_THST_EXPO is 0.5 on the vehicle but 0.65 in params/sitl-octa.toml"),
            "{e}"
        );
    }

    #[test]
    fn outputs_the_motor_map_does_not_use_may_be_absent() {
        let mut r = octa_scripting();
        for n in 9..=16 {
            r.values.remove(&format!("SERVO{n}_FUNCTION"));
        }
        assert!(check(&r, &req()).is_ok());
        r.values.remove("SERVO8_FUNCTION");
        let e = check(&r, &req()).unwrap_err().to_string();
        assert!(
            e.contains("parameter SERVO8_FUNCTION did not arrive"),
            "{e}"
        );
    }

    #[test]
    fn shadow_allows_any_frame_class_but_not_a_wrong_motor_map() {
        let mut r = octa_scripting();
        r.values.insert("FRAME_CLASS".into(), 3.0);
        r.values.remove("SCR_ENABLE");
        let shadow = VehicleRequirements {
            shadow: true,
            ..req()
        };
        assert!(check(&r, &shadow).is_ok());
        r.values.insert("SERVO1_FUNCTION".into(), 0.0);
        assert!(check(&r, &shadow).is_err());
        // Without shadow, scripting off is its own complaint.
        let e = check(&r, &req()).unwrap_err().to_string();
        assert!(e.contains("SCR_ENABLE"), "{e}");
    }

    #[test]
    fn only_absent_script_parameters_are_not_yet_everything_else_is_wrong() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/params/sitl-octa.toml");
        let vehicle = Vehicle::load(path).unwrap();
        let req = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false);
        // A booting vehicle: the flight controller answers, the scripts have not run yet.
        let mut booting = octa_scripting();
        for n in SCRIPT_PARAMS {
            booting.values.remove(n);
        }
        let e = check(&booting, &req).unwrap_err();
        assert!(e.is_not_yet(), "{e}");
        assert_eq!(e.problems.len(), 1, "{e}");
        // The same, plus one wrong setting: the whole is wrong, and both are named.
        let mut wrong = booting.clone();
        wrong.values.insert("FRAME_CLASS".into(), 1.0);
        let e = check(&wrong, &req).unwrap_err();
        assert!(!e.is_not_yet(), "{e}");
        assert_eq!(e.problems.len(), 2, "{e}");
        // Firmware without scripting never grows SCR_ENABLE: wrong, not a wait.
        let mut no_scripting = booting.clone();
        no_scripting.values.remove("SCR_ENABLE");
        assert!(!check(&no_scripting, &req).unwrap_err().is_not_yet());
        // A mixer script from before NFFT_CSYS/NFFT_CCMP: it runs, and will never grow them.
        let mut old_script = octa_scripting();
        old_script.values.remove("NFFT_CSYS");
        old_script.values.remove("NFFT_CCMP");
        let e = check(&old_script, &req).unwrap_err();
        assert!(!e.is_not_yet(), "{e}");
        assert!(e.to_string().contains("older than this bridge"), "{e}");
        // Each of these is set wrong on a vehicle whose scripts run: refused, not waited for.
        for (name, value) in [
            ("NFFT_ENABLE", 0.0),
            ("NFFT_TRANSPORT", 0.0),
            ("NFFT_FRAME", 2.0),
            ("MOT_SPIN_MIN", 0.3),
            ("SERVO1_FUNCTION", 0.0),
        ] {
            let mut r = octa_scripting();
            r.values.insert(name.into(), value);
            let e = check(&r, &req).unwrap_err();
            assert!(!e.is_not_yet(), "{name} = {value}: {e}");
        }
        // A vehicle file for another frame: wrong even while the scripts are still absent.
        let quad =
            Vehicle::load(concat!(env!("CARGO_MANIFEST_DIR"), "/params/quad-x.toml")).unwrap();
        let req = VehicleRequirements::for_vehicle(&quad, "params/quad-x.toml", false);
        let e = check(&booting, &req).unwrap_err();
        assert!(!e.is_not_yet(), "{e}");
    }

    #[test]
    fn the_scripts_settings_are_checked_and_each_says_how_to_fix_it() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/params/sitl-octa.toml");
        let vehicle = Vehicle::load(path).unwrap();
        let req = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false);
        assert_eq!(req.script_frame, Some(0));
        let mut r = octa_scripting();
        r.values.insert("NFFT_ENABLE".into(), 0.0);
        r.values.insert("NFFT_TRANSPORT".into(), 0.0);
        r.values.insert("NFFT_FRAME".into(), 3.0);
        let e = check(&r, &req).unwrap_err();
        let text = e.to_string();
        for needle in [
            "NFFT_ENABLE is 0: nfft_mixer.lua refuses every frame; set NFFT_ENABLE 1",
            "NFFT_TRANSPORT is 0 (scripting serial port only), but the bridge sends its frames in MAVLink TUNNEL: set NFFT_TRANSPORT 2 and reboot",
            "NFFT_FRAME is 3 (hexa X), but params/sitl-octa.toml is an octa plus (NFFT_FRAME 0): set NFFT_FRAME 0 and reboot",
        ] {
            assert!(text.contains(needle), "missing `{needle}` in:\n{text}");
        }
        assert_eq!(e.problems.len(), 3, "{text}");
        // TUNNEL only is as good as both for the bridge.
        let mut r = octa_scripting();
        r.values.insert("NFFT_TRANSPORT".into(), 1.0);
        assert!(check(&r, &req).is_ok());
        // --shadow sends nothing, so it does not care how the script is set.
        let mut r = octa_scripting();
        r.values.insert("NFFT_TRANSPORT".into(), 0.0);
        let shadow = VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", true);
        assert!(check(&r, &shadow).is_ok());
    }

    #[test]
    fn a_bridge_whose_ids_the_script_refuses_is_refused_with_the_fix() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/params/sitl-octa.toml");
        let vehicle = Vehicle::load(path).unwrap();
        let with_ids = |system, component| VehicleRequirements {
            companion: Some(CompanionIds {
                system,
                component,
                vehicle_system: 1,
            }),
            ..VehicleRequirements::for_vehicle(&vehicle, "params/sitl-octa.toml", false)
        };
        // The defaults on both sides agree.
        assert!(check(&octa_scripting(), &with_ids(1, 191)).is_ok());
        for (ids, r, needle) in [
            (
                (1, 190),
                octa_scripting(),
                "accepts TUNNEL frames only from system 1 (NFFT_CSYS 0: the vehicle's own), component 191 (NFFT_CCMP), but the bridge sends as system 1, component 190: run with --sysid 1 --compid 191, or set NFFT_CSYS 1 and NFFT_CCMP 190",
            ),
            (
                (5, 191),
                octa_scripting(),
                "but the bridge sends as system 5, component 191: run with --sysid 1 --compid 191, or set NFFT_CSYS 5 and NFFT_CCMP 191",
            ),
            (
                (1, 1),
                octa_scripting(),
                "--compid 1 is the autopilot's own component",
            ),
            ((1, 191), {
                let mut r = octa_scripting();
                r.values.insert("NFFT_CSYS".into(), 7.0);
                r
            }, "only from system 7 (NFFT_CSYS), component 191"),
        ] {
            let e = check(&r, &with_ids(ids.0, ids.1)).unwrap_err();
            assert!(!e.is_not_yet(), "{e}");
            let text = e.to_string();
            assert!(text.contains(needle), "missing `{needle}` in:\n{text}");
            assert_eq!(e.problems.len(), 1, "{text}");
        }
        // Set on the vehicle to the bridge's ids: accepted.
        let mut r = octa_scripting();
        r.values.insert("NFFT_CSYS".into(), 5.0);
        r.values.insert("NFFT_CCMP".into(), 195.0);
        assert!(check(&r, &with_ids(5, 195)).is_ok());
        // --shadow sends nothing: nothing to check.
        let shadow = VehicleRequirements {
            shadow: true,
            ..with_ids(1, 190)
        };
        assert!(check(&octa_scripting(), &shadow).is_ok());
    }
}
