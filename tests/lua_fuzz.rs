//! Acceptance: 1,000,000 random and mutated frames through the Lua decoder of nfft_mixer.lua
//! (the real script, in a real Lua 5.3 VM, fed through its scripting serial port). No error
//! may escape the script (nor be caught by its own pcall guard), and no table may be loaded
//! that was not sent. The loop runs inside Lua so the million frames take seconds.

mod lua_support;
use lua_support::*;
use mlua::{Function, Table};
use nfft::channel::frame::MAX_FRAME;
use nfft::channel::uplink::quantised;
use nfft::channel::{Message, MixerUpdate};
use std::collections::HashSet;

const FRAMES: u32 = 1_000_000;

const HARNESS: &str = r#"
local pool, update, total = ...
math.randomseed(20261213)
local rnd, char, byte, sub = math.random, string.char, string.byte, string.sub
local stats = {valid = 0, random = 0, mutated = 0, bad_returns = 0}
local next_valid = 0

local function random_bytes(n)
    local t = {}
    for i = 1, n do t[i] = rnd(0, 255) end
    return char(table.unpack(t))
end

local function random_frame()
    if rnd() < 0.5 then
        return random_bytes(rnd(0, 140))
    end
    -- Header that looks right (marker, version, a known type, consistent length), random
    -- payload and CRC: these reach the CRC check.
    local len = rnd(0, 119)
    return char(0xFA, 1, rnd(1, 5), rnd(0, 255), len) .. random_bytes(len + 4)
end

-- Mutations always change the frame (an unchanged copy would be a replay, which the sequence
-- check handles and tests/lua_mixer.rs covers), and splices never leave a whole frame intact.
local function mutate(original)
    local s = original
    for _ = 1, rnd(1, 4) do
        local n = #s
        local op = rnd(1, 8)
        local i = rnd(1, math.max(n, 1))
        if op == 1 and n > 0 then
            s = sub(s, 1, i - 1) .. char(byte(s, i) ~ (1 << rnd(0, 7))) .. sub(s, i + 1)
        elseif op == 2 and n > 0 then
            s = sub(s, 1, i - 1) .. char(rnd(0, 255)) .. sub(s, i + 1)
        elseif op == 3 then
            s = sub(s, 1, i - 1) .. char(rnd(0, 255)) .. sub(s, i)
        elseif op == 4 and n > 1 then
            s = sub(s, 1, i - 1) .. sub(s, i + 1)
        elseif op == 5 then
            s = sub(s, 1, rnd(0, n))
        elseif op == 6 and n >= 5 then
            s = sub(s, 1, 4) .. char(rnd(0, 255)) .. sub(s, 6)
        elseif op == 7 and n > 0 then
            local other = pool[rnd(1, #pool)]
            s = sub(s, 1, rnd(0, n - 1)) .. sub(other, rnd(2, #other))
        elseif op == 8 and n > 8 then
            -- swap two bytes of the payload region
            local a, b = rnd(6, n), rnd(6, n)
            if a > b then a, b = b, a end
            if a < b then
                s = sub(s, 1, a - 1) .. sub(s, b, b) .. sub(s, a + 1, b - 1) .. sub(s, a, a) .. sub(s, b + 1)
            end
        end
    end
    if s == original or string.find(s, original, 1, true) then
        local i = rnd(1, #original)
        s = sub(original, 1, i - 1) .. char(byte(original, i) ~ 0x01) .. sub(original, i + 1)
    end
    return s
end

local now = 0
for k = 1, total do
    local r = rnd()
    local s
    if r < 0.1 then
        s = pool[(next_valid % #pool) + 1]
        next_valid = next_valid + 1
        stats.valid = stats.valid + 1
    elseif r < 0.4 then
        s = random_frame()
        stats.random = stats.random + 1
    else
        s = mutate(pool[rnd(1, #pool)])
        stats.mutated = stats.mutated + 1
    end
    host.serial_push(0, s)
    now = now + 1
    host.set_time(now)
    local f, delay = host.run_limited(update)
    if f ~= update or delay ~= 10 then
        stats.bad_returns = stats.bad_returns + 1
        update = f or update
    end
    if k % 256 == 0 then
        local out = host.serial_take(0)
        -- Count APPLIED acks: marker 0xFA, v1, type 0x81, seq 0, len 3, then seq, type, 0.
        for pos in string.gmatch(out, "()\250\1\129\0\3") do
            if byte(out, pos + 6) == 1 and byte(out, pos + 7) == 0 then
                stats.applied = (stats.applied or 0) + 1
            elseif byte(out, pos + 6) == 1 then
                local key = "mixer_status_" .. byte(out, pos + 7)
                stats[key] = (stats[key] or 0) + 1
            end
        end
    end
end
local out = host.serial_take(0)
for pos in string.gmatch(out, "()\250\1\129\0\3") do
    if byte(out, pos + 6) == 1 and byte(out, pos + 7) == 0 then
        stats.applied = (stats.applied or 0) + 1
    end
end
return stats
"#;

#[test]
fn a_million_random_and_mutated_frames_apply_nothing_that_was_not_sent() {
    let host = octa_host(|_| {});
    let nominal = host.state().motors.table().unwrap();
    let mut allowed: HashSet<Vec<u32>> = HashSet::new();
    let bits = |t: &nfft::model::FactorTable| -> Vec<u32> {
        t.rows()
            .iter()
            .flat_map(|r| [r.throttle, r.roll, r.pitch, r.yaw].map(f32::to_bits))
            .collect()
    };
    allowed.insert(bits(&nominal));
    // 256 distinct sent tables, one per sequence number, sent in order.
    let lua = host.lua();
    let pool: Table = lua.create_table().unwrap();
    for seq in 0..=255u8 {
        let mut t = nominal;
        for (i, r) in t.rows_mut().iter_mut().enumerate() {
            r.throttle = 1.0 - (seq as f32 * 0.001) * (i as f32 + 1.0) / 8.0;
            r.yaw *= 1.0 + seq as f32 / 512.0;
        }
        allowed.insert(bits(&quantised(&t)));
        let mut out = [0u8; MAX_FRAME];
        let n = Message::Mixer(MixerUpdate::full(&t, Some([0.01 * seq as f32, 0.0, 0.0])))
            .encode(seq, &mut out)
            .unwrap();
        pool.set(seq as i64 + 1, lua.create_string(&out[..n]).unwrap())
            .unwrap();
    }
    host.state_mut().motors.distinct_loads = Some(HashSet::new());
    let update: Function = host.callback(MIXER).unwrap();
    let started = std::time::Instant::now();
    let stats: Table = host.harness(HARNESS, (pool, update, FRAMES)).unwrap();
    let elapsed = started.elapsed();
    let peak = host.peak_instructions();
    eprintln!("most VM instructions in one update: {peak} (SCR_VM_I_COUNT 10000)");
    // The stand-in aborts a run past the budget, as AP_Scripting does; keep a margin below it.
    assert!(
        peak <= 6000,
        "the decoder came within {} instructions of ArduPilot's limit",
        10_000 - peak
    );
    let get = |k: &str| stats.get::<Option<u64>>(k).unwrap().unwrap_or(0);
    let (valid, random, mutated, applied) =
        (get("valid"), get("random"), get("mutated"), get("applied"));
    eprintln!("fuzz: {valid} valid, {random} random, {mutated} mutated frames in {elapsed:.1?}; {applied} applied acks");
    assert_eq!(valid + random + mutated, FRAMES as u64);
    assert_eq!(
        get("bad_returns"),
        0,
        "the script stopped rescheduling itself"
    );
    for pair in stats.clone().pairs::<String, u64>() {
        let (k, v) = pair.unwrap();
        eprintln!("  {k} = {v}");
    }
    let st = host.state();
    eprintln!("serial rx dropped: {}", st.serial[&0].rx_dropped);
    assert!(
        host.errors().is_empty(),
        "an error escaped: {:?}",
        host.errors()
    );
    let internal = st.texts_with("internal error");
    assert!(
        internal.is_empty(),
        "the script's own guard caught errors: {:?}",
        &internal[..internal.len().min(3)]
    );
    let loads = st.motors.distinct_loads.as_ref().unwrap();
    let foreign: Vec<_> = loads.difference(&allowed).collect();
    assert!(
        foreign.is_empty(),
        "{} tables were loaded that were never sent",
        foreign.len()
    );
    // Every valid frame got through the noise around it and was answered. A few are rejected as
    // stale: now and then two consecutive mutated pieces reassemble an old pool frame across
    // pushes, a genuine replay whose sequence number jumps ahead; frames behind it are then
    // out of order until the sequence catches up. Nothing else may reject a sent frame.
    let stale = get("mixer_status_4");
    assert!(
        applied + stale >= valid,
        "valid frames lost in the noise: {applied} applied + {stale} stale < {valid}"
    );
    assert!(
        stale * 20 < valid,
        "too many stale rejections: {stale} of {valid}"
    );
    for status in [1, 2, 3, 5, 6, 7, 8, 9, 10, 11] {
        assert_eq!(
            get(&format!("mixer_status_{status}")),
            0,
            "a sent mixer frame was rejected with status {status}"
        );
    }
    assert!(
        loads.len() > 200,
        "the valid frames really were applied ({} distinct tables)",
        loads.len()
    );
}

/// The TUNNEL path: 100,000 TUNNEL messages (valid frames, mutated frames, random bytes, lying
/// `payload_length`s and foreign `payload_type`s) through `mavlink:receive_chan` in both struct
/// layouts. Driven from Rust, one message per script loop.
#[test]
fn tunnel_messages_with_random_and_mutated_frames_apply_nothing_that_was_not_sent() {
    use mavlink::dialects::ardupilotmega::{MavMessage, MavTunnelPayloadType, TUNNEL_DATA};
    use mavlink::MavHeader;
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for wide in [false, true] {
        let mut host = octa_host(|h| h.set_param("NFFT_TRANSPORT", 1.0));
        host.wide_mavlink_struct = wide;
        let nominal = host.state().motors.table().unwrap();
        let bits = |t: &nfft::model::FactorTable| -> Vec<u32> {
            t.rows()
                .iter()
                .flat_map(|r| [r.throttle, r.roll, r.pitch, r.yaw].map(f32::to_bits))
                .collect()
        };
        let mut allowed: HashSet<Vec<u32>> = HashSet::from([bits(&nominal)]);
        let mut pool = Vec::new();
        for seq in 0..=255u8 {
            let mut t = nominal;
            t.rows_mut()[(seq % 8) as usize].throttle = 0.5 + seq as f32 / 1024.0;
            allowed.insert(bits(&quantised(&t)));
            let mut out = [0u8; MAX_FRAME];
            let n = Message::Mixer(MixerUpdate::full(&t, None))
                .encode(seq, &mut out)
                .unwrap();
            pool.push(out[..n].to_vec());
        }
        // Valid tables that nobody sends from the companion's ids: a ground station's, and
        // one claiming the autopilot's own component. Never in `allowed`, so never loaded.
        let forged: Vec<Vec<u8>> = (0..=255u8)
            .map(|seq| {
                let mut t = nominal;
                t.rows_mut()[(seq % 8) as usize].throttle = 0.25 - seq as f32 / 2048.0;
                let mut out = [0u8; MAX_FRAME];
                let n = Message::Mixer(MixerUpdate::full(&t, None))
                    .encode(seq, &mut out)
                    .unwrap();
                out[..n].to_vec()
            })
            .collect();
        host.state_mut().motors.distinct_loads = Some(HashSet::new());
        // The companion's ids, the bridge's defaults (NFFT_CSYS 0 = MAV_SYSID 1, NFFT_CCMP 191).
        let companion = MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 0,
        };
        let strangers = [(255u8, 190u8), (1, 1), (2, 191), (1, 190)];
        let (mut valid, mut now, mut next_valid) = (0u64, 0u64, 0usize);
        for _ in 0..50_000 {
            let r = next() % 100;
            let mut payload = [0u8; 128];
            let mut len;
            let mut payload_type = MavTunnelPayloadType::MAV_TUNNEL_PAYLOAD_TYPE_UNKNOWN;
            let mut header = companion;
            if r >= 95 {
                let f = &forged[(next() % 256) as usize];
                let (s, c) = strangers[(next() % 4) as usize];
                header.system_id = u32::from(s);
                header.component_id = c;
                payload[..f.len()].copy_from_slice(f);
                len = f.len() as u8;
            } else if r < 10 {
                let f = &pool[next_valid % 256];
                next_valid += 1;
                valid += 1;
                payload[..f.len()].copy_from_slice(f);
                len = f.len() as u8;
            } else if r < 40 {
                len = (next() % 256) as u8;
                for b in payload.iter_mut() {
                    *b = next() as u8;
                }
                if r < 25 {
                    payload[0] = 0xFA;
                    payload[1] = 1;
                }
            } else {
                let f = &pool[(next() % 256) as usize];
                payload[..f.len()].copy_from_slice(f);
                len = f.len() as u8;
                for _ in 0..1 + next() % 3 {
                    let i = (next() % f.len() as u64) as usize;
                    payload[i] ^= 1 << (next() % 8);
                }
                match next() % 8 {
                    0 => len = len.wrapping_add((next() % 40) as u8),
                    1 => len = len.saturating_sub((next() % 20) as u8 + 1),
                    2 => {
                        payload_type =
                            MavTunnelPayloadType::MAV_TUNNEL_PAYLOAD_TYPE_STORM32_RESERVED0
                    }
                    _ => {}
                }
            }
            let msg = MavMessage::TUNNEL(TUNNEL_DATA {
                payload_type,
                target_system: 1,
                target_component: 1,
                payload_length: len,
                payload,
            });
            host.mavlink_deliver(0, header, &msg).unwrap();
            now += 10;
            host.tick(now);
            host.mavlink_take();
        }
        let st = host.state();
        assert!(host.errors().is_empty(), "{:?}", host.errors());
        assert!(st.texts_with("internal error").is_empty());
        let loads = st.motors.distinct_loads.as_ref().unwrap();
        assert!(
            loads.difference(&allowed).next().is_none(),
            "a table was loaded that the companion never sent"
        );
        assert!(
            loads.len() > 200,
            "valid frames were applied: {} distinct tables of {valid} sent",
            loads.len()
        );
        assert_eq!(st.mavlink.dropped, 0);
    }
}
