//! The ArduPilot API stand-in itself: scheduling, the VM instruction limit, binding ranges
//! from bindings.desc, the 3 s offset lapse, parameter files with errors that name the line.

use nfft::scripting::{HostError, ScriptHost};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

#[test]
fn callbacks_run_at_their_delays_and_a_failing_script_stops_alone() {
    let mut host = ScriptHost::new().unwrap();
    host.load_script(
        "count.lua",
        "local n = 0\nlocal function update() n = n + 1; gcs:send_text(6, 'tick ' .. n .. ' at ' .. millis():toint()); return update, 100 end\nreturn update, 50",
    )
    .unwrap();
    host.load_script(
        "bad.lua",
        "local function update() error('boom') end\nreturn update, 10",
    )
    .unwrap();
    host.tick(260);
    let st = host.state();
    let ticks: Vec<_> = st
        .gcs
        .iter()
        .filter(|t| t.text.starts_with("tick"))
        .map(|t| t.text.clone())
        .collect();
    assert_eq!(
        ticks,
        vec!["tick 1 at 50", "tick 2 at 150", "tick 3 at 250"]
    );
    drop(st);
    assert!(host.is_running("count.lua"));
    assert!(!host.is_running("bad.lua"));
    let errors = host.errors();
    assert_eq!(errors.len(), 1);
    assert!(errors[0].1.contains("boom"));
    assert!(!host.state().texts_with("Lua: bad.lua").is_empty());
}

#[test]
fn a_run_beyond_scr_vm_i_count_is_aborted() {
    let mut host = ScriptHost::new().unwrap();
    host.load_script(
        "spin.lua",
        "local function update() local x = 0; while true do x = x + 1 end end\nreturn update, 10",
    )
    .unwrap();
    host.load_script(
        "light.lua",
        "local function update() return update, 10 end\nreturn update, 10",
    )
    .unwrap();
    host.tick(100);
    let errors = host.errors();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].1.contains("exceeded time limit"), "{errors:?}");
    assert!(host.is_running("light.lua"));
}

#[test]
fn bindings_check_ranges_like_bindings_desc() {
    let mut host = ScriptHost::new().unwrap();
    host.set_param("FRAME_CLASS", 17.0);
    for (src, needle) in [
        ("mavlink:init(26, 10)", "out of range"),
        (
            "local f = motor_factor_table(); f:roll(32, 1.0)",
            "index out of range",
        ),
        ("gcs:send_text(8, 'x')", "out of range"),
        ("Motors_dynamic:add_motor(0, 0)", "out of range"),
        // lua_mavlink_register_rx_msgid: before init there is no slot at all.
        ("mavlink:register_rx_msgid(385)", "no registrations free"),
    ] {
        let err = host.load_script("t.lua", src).unwrap_err().to_string();
        assert!(err.contains(needle), "{src}: {err}");
    }
    // Reads return what was set, as float32.
    let v: f64 = host
        .harness(
            "local f = motor_factor_table(); f:yaw(3, 0.1); return f:yaw(3)",
            (),
        )
        .unwrap();
    assert_eq!(v, 0.1f32 as f64);
}

#[test]
fn offsets_lapse_three_seconds_after_the_last_call() {
    let mut host = ScriptHost::new().unwrap();
    host.load_script(
        "ff.lua",
        "local a = Vector3f(); a:z(-1.0)\nassert(poscontrol:set_posvelaccel_offset(Vector3f(), Vector3f(), a))\nreturn nil",
    )
    .unwrap();
    host.tick(2999);
    assert_eq!(host.state().accel_offset_ned_mss(), [0.0, 0.0, -1.0]);
    // The target moves as a trajectory between calls, as in AC_PosControl::update_offsets_U.
    let (pos, vel, acc) = host.state().offset.unwrap().target_at(2000);
    assert_eq!((pos[2], vel[2], acc[2]), (-2.0, -2.0, -1.0));
    host.tick(3000);
    assert_eq!(host.state().accel_offset_ned_mss(), [0.0; 3]);
    assert_eq!(
        host.state().offset.unwrap().target_at(3000),
        ([0.0; 3], [0.0; 3], [0.0; 3])
    );
}

#[test]
fn servo_overrides_expire() {
    let mut host = ScriptHost::new().unwrap();
    host.load_script(
        "o.lua",
        "SRV_Channels:set_output_pwm_chan_timeout(2, 1000, 100)\nreturn nil",
    )
    .unwrap();
    host.tick(99);
    assert_eq!(
        host.state().active_overrides().collect::<Vec<_>>(),
        vec![(2, 1000)]
    );
    host.tick(100);
    assert_eq!(host.state().active_overrides().count(), 0);
}

#[test]
fn parameter_files_load_and_bad_ones_name_file_line_and_field() {
    let host = ScriptHost::new().unwrap();
    for f in ["sitl-octa.parm", "cube-orange-octa.parm"] {
        let n = host.load_parm_file(format!("{ROOT}/params/{f}")).unwrap();
        assert!(n > 30, "{f}: {n}");
        let st = host.state();
        assert_eq!(st.param("FRAME_CLASS"), Some(17.0), "{f}");
        for i in 1..=8 {
            assert_eq!(
                st.param(&format!("SERVO{i}_FUNCTION")),
                Some(32.0 + i as f32),
                "{f}"
            );
        }
        assert_eq!(st.param("SCR_ENABLE"), Some(1.0));
        assert_eq!(st.param("SERIAL2_PROTOCOL"), Some(28.0));
    }
    let dir = std::env::temp_dir().join(format!("nfft-parm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.parm");
    std::fs::write(
        &bad,
        "# comment\nFRAME_CLASS 17\nSERVO1_FUNCTION thirty-three\n",
    )
    .unwrap();
    let err = host.load_parm_file(&bad).unwrap_err();
    assert!(matches!(err, HostError::Parm { line: 3, .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("bad.parm:3")
            && msg.contains("SERVO1_FUNCTION")
            && msg.contains("thirty-three"),
        "{msg}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn script_parameters_keep_values_loaded_before_them() {
    let mut host = ScriptHost::new().unwrap();
    host.set_param("XX_B", 7.0);
    host.load_script(
        "p.lua",
        "assert(param:add_table(9, 'XX_', 2))\nassert(param:add_param(9, 1, 'A', 1.5))\nassert(param:add_param(9, 2, 'B', 2.5))\nassert(not param:add_param(9, 3, 'C', 0))\nreturn nil",
    )
    .unwrap();
    assert_eq!(host.state().param("XX_A"), Some(1.5));
    assert_eq!(host.state().param("XX_B"), Some(7.0));
}

#[test]
fn both_scripts_fit_the_default_scripting_heap() {
    // SCR_HEAP_SIZE in params/sitl-octa.parm is 204800 bytes, shared by every script. This VM
    // is 64-bit (16-byte values, 8-byte pointers); ArduPilot's 32-bit build needs less.
    let mut host = ScriptHost::new().unwrap();
    host.load_parm_file(format!("{ROOT}/params/sitl-octa.parm"))
        .unwrap();
    host.set_param("NFFT_TRANSPORT", 2.0);
    host.add_serial_port(0);
    let base = host.lua().used_memory();
    host.load_dir(format!("{ROOT}/lua")).unwrap();
    host.tick(5000);
    host.lua().gc_collect().unwrap();
    let used = host.lua().used_memory() - base;
    eprintln!("lua/ uses {used} bytes of Lua heap after 5 s");
    assert!(used < 204_800 * 3 / 4, "{used} bytes");
}
