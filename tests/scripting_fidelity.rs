//! Where real ArduCopter SITL showed the scripting stand-in wrong (issue 14), the stand-in now
//! does what the firmware's C++ does: the instruction budget (lua_scripts.cpp), mavlink:init's
//! argument order, register_rx_msgid and send_chan (lua_bindings.cpp), defaults files and script
//! parameters (AP_Param), and Motors_dynamic:init (AP_MotorsMatrix_Scripting_Dynamic.cpp).

use mavlink::dialects::ardupilotmega::{MavMessage, MavTunnelPayloadType, TUNNEL_DATA};
use mavlink::MavHeader;
use nfft::scripting::state::{MAVLINK_FRAME_OVERHEAD, MAVLINK_TX_SPACE};
use nfft::scripting::{HostError, ScriptHost, DEFAULT_VM_INSTRUCTIONS, SCRIPTING_DIRECTORY};

/// A chunk that runs `k` iterations of a numeric for loop, then returns nothing. Its cost is a
/// fixed set-up plus two instructions (ADD, FORLOOP) per iteration.
fn counting_chunk(k: u32) -> String {
    format!("{}\nreturn nil", counting_loop(k))
}

fn counting_loop(k: u32) -> String {
    format!("local x = 0\nfor i = 1, {k} do x = x + i end")
}

fn measured_load(src: &str) -> u32 {
    let mut host = ScriptHost::new().unwrap();
    host.set_measuring(true);
    host.load_script("m.lua", src).unwrap();
    let stats = host.instructions("m.lua").unwrap();
    assert!(stats.exact);
    stats.load
}

#[test]
fn measuring_counts_every_vm_instruction() {
    // Independent of any fixed figure: each extra iteration costs exactly ADD + FORLOOP.
    let a = measured_load(&counting_chunk(1000));
    let b = measured_load(&counting_chunk(1700));
    assert_eq!(b - a, 2 * 700, "{a} {b}");
    // A chunk with no loop: LOADK, LOADK, ADD... every instruction listed once, RETURN included.
    let straight = measured_load("local a = 1\nlocal b = 2\nlocal c = a + b\nreturn nil");
    // loadk a, loadk b, add c, loadnil, return (the explicit one); luac adds a final RETURN that
    // never runs after an explicit return.
    assert_eq!(straight, 5);
    // A userdata method costs SELF, its argument and CALL, as ArduPilot's C-bound userdata do:
    // the stand-in's metatables run no hidden Lua.
    let bare = measured_load("local v = Vector3f()\nreturn nil");
    let with_call = measured_load("local v = Vector3f()\nv:x(1)\nreturn nil");
    assert_eq!(with_call - bare, 3);
}

#[test]
fn the_chunk_runs_under_the_budget_and_an_overrun_removes_the_script() {
    let mut host = ScriptHost::new().unwrap();
    // ~2·DEFAULT instructions of top-level work: fine before, fatal on the firmware.
    let src = format!(
        "{}\nlocal function update() return update, 10 end\nreturn update, 10",
        counting_loop(DEFAULT_VM_INSTRUCTIONS)
    );
    let err = host.load_script("heavy.lua", &src).unwrap_err();
    assert!(
        matches!(&err, HostError::Script { message, .. } if message.contains("exceeded time limit")),
        "{err}"
    );
    assert!(!host.is_running("heavy.lua"));
    let want = format!("Lua: {SCRIPTING_DIRECTORY}/heavy.lua exceeded time limit");
    let st = host.state();
    let texts = st.texts_with(&want);
    assert_eq!(texts.len(), 1, "{:?}", st.gcs);
    assert_eq!(texts[0].severity, 2, "MAV_SEVERITY_CRITICAL");
}

#[test]
fn a_pcall_inside_the_script_cannot_catch_the_overrun() {
    let mut host = ScriptHost::new().unwrap();
    host.load_script(
        "greedy.lua",
        "local function spin() local x = 0; while true do x = x + 1 end end\n\
         local function update()\n\
           local ok, err = pcall(spin)\n\
           gcs:send_text(6, 'survived: ' .. tostring(err))\n\
           return update, 10\n\
         end\n\
         return update, 10",
    )
    .unwrap();
    host.load_script(
        "light.lua",
        "local function update() return update, 10 end\nreturn update, 10",
    )
    .unwrap();
    host.tick(100);
    assert!(
        host.state().texts_with("survived").is_empty(),
        "{:?}",
        host.state().gcs
    );
    assert!(!host.is_running("greedy.lua"));
    assert!(host.is_running("light.lua"), "the other script runs on");
    let errors = host.errors();
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert!(errors[0].1.contains("exceeded time limit"), "{errors:?}");
}

#[test]
fn the_limit_is_exact_to_the_instruction() {
    // lua_scripts::hook fires when the limit-th instruction is about to run: a run of n
    // instructions survives SCR_VM_I_COUNT n + 1 and dies at n.
    let src = counting_chunk(700);
    let n = measured_load(&src);
    assert!(
        n > 1000 && !n.is_multiple_of(500),
        "pick a size off the old 500 grid: {n}"
    );
    for (limit, survives) in [(n + 1, true), (n, false)] {
        let mut host = ScriptHost::new().unwrap();
        host.set_param("SCR_VM_I_COUNT", limit as f32);
        let r = host.load_script("edge.lua", &src);
        assert_eq!(r.is_ok(), survives, "limit {limit}, run {n}: {r:?}");
    }
    // Below 1000 the firmware arms the hook at 1000 anyway (MAX(SCR_VM_I_COUNT, 1000)).
    let small = counting_chunk(400);
    let m = measured_load(&small);
    assert!(m < 1000);
    let mut host = ScriptHost::new().unwrap();
    host.set_param("SCR_VM_I_COUNT", 10.0);
    host.load_script("small.lua", &small).unwrap();
}

#[test]
fn peaks_are_kept_per_script_and_per_run_kind() {
    let script = "local n = 0\n\
                  local function update()\n\
                    local s = 0\n\
                    for i = 1, 300 do s = s + i end\n\
                    n = n + s\n\
                    return update, 10\n\
                  end\n\
                  return update, 10";
    let mut exact = ScriptHost::new().unwrap();
    exact.set_measuring(true);
    exact.load_script("p.lua", script).unwrap();
    exact.load_script("q.lua", &counting_chunk(2000)).unwrap();
    exact.tick(50);
    let p = exact.instructions("p.lua").unwrap();
    let q = exact.instructions("q.lua").unwrap();
    assert!(p.exact && q.exact);
    assert_eq!(p.callbacks, 5);
    assert!(p.callback_peak > 600 && p.callback_peak < 700, "{p:?}");
    assert!(p.load < 20, "{p:?}");
    assert_eq!(q.callbacks, 0);
    assert_eq!(exact.peak_instructions(), q.load.max(p.callback_peak));

    // Without measuring, every figure is an upper bound within one hook step (500).
    let mut cheap = ScriptHost::new().unwrap();
    cheap.load_script("p.lua", script).unwrap();
    cheap.load_script("q.lua", &counting_chunk(2000)).unwrap();
    cheap.tick(50);
    let pc = cheap.instructions("p.lua").unwrap();
    let qc = cheap.instructions("q.lua").unwrap();
    assert!(!pc.exact && !qc.exact);
    for (bound, truth) in [(pc.callback_peak, p.callback_peak), (qc.load, q.load)] {
        assert!(bound >= truth && bound < truth + 500, "{bound} vs {truth}");
    }
}

fn tunnel(byte: u8) -> MavMessage {
    MavMessage::TUNNEL(TUNNEL_DATA {
        payload_type: MavTunnelPayloadType::MAV_TUNNEL_PAYLOAD_TYPE_UNKNOWN,
        target_system: 1,
        target_component: 1,
        payload_length: 1,
        payload: {
            let mut p = [0u8; 128];
            p[0] = byte;
            p
        },
    })
}

// The companion's ids (the bridge's defaults): nfft_mixer.lua refuses TUNNEL from anyone else.
const HEADER: MavHeader = MavHeader {
    system_id: 1,
    component_id: 191,
    sequence: 0,
};

#[test]
fn mavlink_init_takes_the_queue_depth_first() {
    let mut host = ScriptHost::new().unwrap();
    // lua_mavlink_init(L): arg 2 is queue_size, arg 3 num_msgs.
    host.load_script(
        "m.lua",
        "mavlink:init(1, 3)\n\
         assert(mavlink:register_rx_msgid(385))\n\
         assert(mavlink:register_rx_msgid(0))\n\
         assert(mavlink:register_rx_msgid(1))\n\
         return nil",
    )
    .unwrap();
    assert_eq!(host.state().mavlink.init, Some((1, 3)));
    let queued: Vec<bool> = (0..3)
        .map(|i| host.mavlink_deliver(0, HEADER, &tunnel(i)).unwrap())
        .collect();
    assert_eq!(queued, vec![true, false, false], "a queue one message deep");
    assert_eq!(host.state().mavlink.dropped, 2);
}

#[test]
fn register_rx_msgid_raises_when_no_slot_is_free() {
    let mut host = ScriptHost::new().unwrap();
    host.load_script(
        "r.lua",
        "local ok, err = pcall(mavlink.register_rx_msgid, mavlink, 385)\n\
         gcs:send_text(6, 'before init: ' .. tostring(ok) .. ' ' .. tostring(err))\n\
         ok, err = pcall(mavlink.receive_chan, mavlink)\n\
         gcs:send_text(6, 'receive before init: ' .. tostring(ok) .. ' ' .. tostring(err))\n\
         mavlink:init(5, 1)\n\
         gcs:send_text(6, 'first: ' .. tostring(mavlink:register_rx_msgid(385)))\n\
         gcs:send_text(6, 'again: ' .. tostring(mavlink:register_rx_msgid(385)))\n\
         ok, err = pcall(mavlink.register_rx_msgid, mavlink, 386)\n\
         gcs:send_text(6, 'full: ' .. tostring(ok) .. ' ' .. tostring(err))\n\
         return nil",
    )
    .unwrap();
    let st = host.state();
    let text = |p: &str| {
        st.gcs
            .iter()
            .find(|t| t.text.starts_with(p))
            .map(|t| t.text.clone())
            .unwrap_or_default()
    };
    assert!(
        text("before init:").contains("false")
            && text("before init:").contains("no registrations free"),
        "{:?}",
        st.gcs
    );
    assert!(
        text("receive before init:").contains("RX not initialized"),
        "{:?}",
        st.gcs
    );
    assert_eq!(text("first:"), "first: true");
    assert_eq!(text("again:"), "again: false", "already registered");
    assert!(
        text("full:").contains("false") && text("full:").contains("no registrations free"),
        "{:?}",
        st.gcs
    );
}

#[test]
fn send_chan_returns_false_once_the_tx_buffer_is_full_and_true_after_the_link_drains() {
    let mut host = ScriptHost::new().unwrap();
    // Each call sends a TUNNEL whose payload has no trailing zeros: a full frame every time.
    host.load_script(
        "s.lua",
        "local msg = string.rep('\\1', 133)\n\
         local function update()\n\
           local sent, refused = 0, 0\n\
           for i = 1, 100 do\n\
             if mavlink:send_chan(0, 385, msg) then sent = sent + 1 else refused = refused + 1 end\n\
           end\n\
           gcs:send_text(6, string.format('sent %d refused %d', sent, refused))\n\
           gcs:send_text(6, 'no link: ' .. tostring(mavlink:send_chan(7, 385, msg)))\n\
           return update, 10\n\
         end\n\
         return update, 10",
    )
    .unwrap();
    host.state_mut().mavlink.channels = 1;
    let frame = MAVLINK_FRAME_OVERHEAD + TUNNEL_DATA::ENCODED_LEN;
    let fits = MAVLINK_TX_SPACE / frame;
    host.tick(10);
    let want = format!("sent {fits} refused {}", 100 - fits);
    assert_eq!(
        host.state().texts_with(&want).len(),
        1,
        "{:?}",
        host.state().gcs
    );
    assert_eq!(host.state().texts_with("no link: nil").len(), 1);
    assert_eq!(host.state().mavlink.tx_full, (100 - fits) as u64);
    // Nothing taken: the buffer is still full at the next run.
    host.tick(20);
    assert_eq!(host.state().texts_with("sent 0 refused 100").len(), 1);
    assert_eq!(host.mavlink_take().len(), fits);
    host.tick(30);
    assert_eq!(host.state().texts_with(&want).len(), 2);
}

#[test]
fn send_chan_charges_the_trimmed_frame_and_rejects_unknown_ids() {
    let mut host = ScriptHost::new().unwrap();
    host.load_script(
        "t.lua",
        "local n = 0\n\
         while mavlink:send_chan(0, 385, '\\1') do n = n + 1 end\n\
         gcs:send_text(6, 'short frames ' .. n)\n\
         local ok, err = pcall(mavlink.send_chan, mavlink, 0, 16000000, 'x')\n\
         gcs:send_text(6, 'unknown: ' .. tostring(err))\n\
         return nil",
    )
    .unwrap();
    // A 1-byte payload frame is 13 bytes; a send still needs room for the longest TUNNEL.
    let full = MAVLINK_FRAME_OVERHEAD + TUNNEL_DATA::ENCODED_LEN;
    let short = MAVLINK_FRAME_OVERHEAD + 1;
    let n = (MAVLINK_TX_SPACE - full) / short + 1;
    let st = host.state();
    assert_eq!(
        st.texts_with(&format!("short frames {n}")).len(),
        1,
        "{:?}",
        st.gcs
    );
    assert_eq!(
        st.texts_with("Unknown MAVLink message ID (16000000)").len(),
        1,
        "{:?}",
        st.gcs
    );
}

fn temp_parm(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("nfft-fidelity-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const PARAM_SCRIPT: &str = "assert(param:add_table(9, 'XX_', 2))\n\
     assert(param:add_param(9, 1, 'A', 1.5))\n\
     assert(param:add_param(9, 2, 'B', 2.5))\n\
     local function update() gcs:send_text(6, 'A=' .. param:get('XX_A')) return update, 100 end\n\
     return update, 100";

#[test]
fn defaults_file_lines_for_script_parameters_are_ignored_on_a_fresh_start() {
    let parm = temp_parm(
        "fresh.parm",
        "FRAME_CLASS 17\nXX_A 5\nXX_C 9\nSCR_HEAP_SIZE 204800\n",
    );
    let mut host = ScriptHost::new().unwrap();
    assert_eq!(host.load_parm_file(&parm).unwrap(), 4);
    host.load_script("p.lua", PARAM_SCRIPT).unwrap();
    let st = host.state();
    assert_eq!(
        st.param("FRAME_CLASS"),
        Some(17.0),
        "firmware parameters apply"
    );
    assert_eq!(
        st.param("XX_A"),
        Some(1.5),
        "the script's default, not the file's 5"
    );
    assert_eq!(st.param("XX_B"), Some(2.5));
    assert_eq!(
        st.param("XX_C"),
        None,
        "no script creates it: it never exists"
    );
    drop(st);
    assert_eq!(
        host.ignored_defaults(),
        vec![("XX_A".to_string(), 5.0), ("XX_C".to_string(), 9.0)]
    );
    // PARAM_SET after the script created it sticks, and the script reads it.
    host.set_param("XX_A", 7.0);
    host.tick(100);
    assert_eq!(host.state().param("XX_A"), Some(7.0));
    assert_eq!(
        host.state().texts_with("A=7").len(),
        1,
        "{:?}",
        host.state().gcs
    );
    // A defaults file read again later still cannot reach a table a script owns unless the
    // parameter exists (then it is an ordinary parameter).
    let again = temp_parm("again.parm", "XX_D 3\n");
    host.load_parm_file(&again).unwrap();
    assert_eq!(host.state().param("XX_D"), None);
}

#[test]
fn a_value_stored_before_the_script_runs_is_kept() {
    // As a value saved in eeprom by an earlier PARAM_SET: add_param loads it over the default.
    let mut host = ScriptHost::new().unwrap();
    host.set_param("XX_B", 7.0);
    host.load_script("p.lua", PARAM_SCRIPT).unwrap();
    assert_eq!(host.state().param("XX_B"), Some(7.0));
    assert!(host.ignored_defaults().is_empty());
}

#[test]
fn motors_dynamic_init_requires_factors_first() {
    let mut host = ScriptHost::new().unwrap();
    host.set_param("FRAME_CLASS", 17.0);
    host.load_script(
        "m.lua",
        "for i = 0, 3 do Motors_dynamic:add_motor(i, i + 1) end\n\
         gcs:send_text(6, 'before factors: ' .. tostring(Motors_dynamic:init(4)))\n\
         local f = motor_factor_table()\n\
         for i = 0, 3 do f:throttle(i, 1) end\n\
         Motors_dynamic:load_factors(f)\n\
         gcs:send_text(6, 'after factors: ' .. tostring(Motors_dynamic:init(4)))\n\
         gcs:send_text(6, 'wrong count: ' .. tostring(Motors_dynamic:init(6)))\n\
         return nil",
    )
    .unwrap();
    let st = host.state();
    assert_eq!(
        st.texts_with("before factors: false").len(),
        1,
        "{:?}",
        st.gcs
    );
    assert_eq!(
        st.texts_with("after factors: true").len(),
        1,
        "{:?}",
        st.gcs
    );
    // init decides afresh every call: a wrong count un-initialises the mixer.
    assert_eq!(st.texts_with("wrong count: false").len(), 1, "{:?}", st.gcs);
    assert!(!st.motors.initialized);
}

/// The shipped scripts under the default budget, counted exactly, through a workload that
/// exercises their heaviest paths: load, full tables and feed-forward every few frames, an
/// injection and its release, link silence and the watchdog. Prints the peaks; fails if either
/// script is stopped (the embedded default must keep working).
#[test]
fn shipped_scripts_run_under_the_default_budget_counted_exactly() {
    use nfft::channel::transport::SerialReplies;
    use nfft::channel::{Uplink, UplinkConfig};
    let root = env!("CARGO_MANIFEST_DIR");
    let mut host = ScriptHost::new().unwrap();
    host.set_measuring(true);
    host.load_parm_file(format!("{root}/params/sitl-octa.parm"))
        .unwrap();
    host.add_serial_port(0);
    host.load_dir(format!("{root}/lua")).unwrap();
    host.set_param("NFFI_ENABLE", 1.0);
    host.state_mut().armed = true;
    let nominal = host.state().motors.table();
    let mut up = Uplink::new(UplinkConfig::default());
    let mut rx = SerialReplies::default();
    if let Some(t) = nominal.as_ref() {
        up.set_table(t).unwrap();
    }
    for ms in (10..=20_000u64).step_by(10) {
        if ms % 500 == 0 {
            if let Some(t) = nominal.as_ref() {
                // A different full table every half second, with feed-forward.
                let rows: Vec<_> = t
                    .rows()
                    .iter()
                    .enumerate()
                    .map(|(i, r)| {
                        let mut r = *r;
                        r.throttle = if i == (ms as usize / 500) % 8 {
                            0.5
                        } else {
                            1.0
                        };
                        r
                    })
                    .collect();
                let table = nfft::model::FactorTable::new(&rows).unwrap();
                up.set_table(&table).unwrap();
                up.set_feedforward([0.3, -0.2, (ms % 1000) as f32 / 1000.0])
                    .unwrap();
            }
        }
        if ms == 5_000 {
            up.inject(2, 0.0, 1000).unwrap();
        }
        if ms < 15_000 {
            if let Some(f) = up.poll(ms) {
                host.serial_push(0, f).unwrap();
            }
        }
        host.tick(ms);
        let bytes = host.serial_take(0).unwrap();
        rx.feed(&mut up, ms, &bytes);
        host.mavlink_take();
    }
    for name in ["nfft_mixer.lua", "nfft_inject.lua"] {
        let s = host.instructions(name).unwrap();
        eprintln!("{name}: {s:?}");
        assert!(s.exact);
        assert!(host.is_running(name), "{name} stopped: {:?}", host.errors());
    }
    assert!(host.errors().is_empty(), "{:?}", host.errors());
    eprintln!("applied {:?}", up.stats());
}
