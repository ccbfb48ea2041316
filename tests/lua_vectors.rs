//! The Lua side of the shared vectors: nfft_mixer.lua, in a real Lua 5.3 VM, must decode,
//! apply and ack each frame of tests/data/channel_vectors.lua exactly as the Rust encoder
//! listed it: same factors bit for bit, same ack bytes.

mod lua_support;
use lua_support::*;
use mlua::{Lua, Table};

#[test]
fn lua_mixer_matches_the_rust_vectors_byte_for_byte() {
    let mut host = octa_host(|h| h.set_param("NFFI_ENABLE", 0.0));
    let text = std::fs::read_to_string(format!("{ROOT}/tests/data/channel_vectors.lua")).unwrap();
    let lua = Lua::new();
    let vectors: Table = lua.load(&text).eval().unwrap();
    let mut now = 0u64;
    let mut checked = 0;
    for v in vectors.sequence_values::<Table>() {
        let v = v.unwrap();
        let name: String = v.get("name").unwrap();
        let frame = unhex(&v.get::<String>("hex").unwrap());
        let ack = unhex(&v.get::<String>("ack").unwrap());
        host.serial_push(0, &frame).unwrap();
        // Injection requests are answered by the other script a loop or two later; nothing
        // else may take more than one loop. Rejections do not feed the 0.4 s watchdog, so the
        // whole run must stay well inside it after the last applied frame.
        let mut out = Vec::new();
        for _ in 0..5 {
            now += 10;
            host.tick(now);
            out.extend(host.serial_take(0).unwrap());
            if out.windows(ack.len()).any(|w| w == ack.as_slice()) {
                break;
            }
        }
        assert!(
            out.windows(ack.len()).any(|w| w == ack.as_slice()),
            "{name}: expected ack {:02x?} in {:02x?}",
            ack,
            out
        );
        let st = host.state();
        let table = st.motors.table().unwrap();
        let want: Table = v.get("table").unwrap();
        for (i, row) in want.sequence_values::<Table>().enumerate() {
            let row = row.unwrap();
            let got = table.rows()[i];
            let got = [got.throttle, got.roll, got.pitch, got.yaw];
            for (k, g) in got.iter().enumerate() {
                let w: f64 = row.get(k + 1).unwrap();
                assert_eq!(
                    g.to_bits(),
                    (w as f32).to_bits(),
                    "{name}: motor {} column {k}: got {g} want {w}",
                    i + 1
                );
            }
        }
        let ff: Option<Table> = v.get("ff").unwrap();
        let offset = st.accel_offset_ned_mss();
        match ff {
            Some(ff) => {
                for (k, o) in offset.iter().enumerate() {
                    let w: f64 = ff.get(k + 1).unwrap();
                    assert_eq!(
                        o.to_bits(),
                        (w as f32).to_bits(),
                        "{name}: feed-forward axis {k}"
                    );
                }
            }
            None => assert_eq!(offset, [0.0; 3], "{name}: feed-forward should be cleared"),
        }
        checked += 1;
    }
    assert_eq!(checked, 19);
    assert!(host.errors().is_empty(), "{:?}", host.errors());
}
