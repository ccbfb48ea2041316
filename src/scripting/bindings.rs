//! The singletons and free functions of ArduPilot's Lua API that `lua/` uses, registered as
//! globals. Methods are called with `:` in Lua, so each receives the singleton table first.
//! Signatures: libraries/AP_Scripting/docs/docs.lua; ranges: generator/description/bindings.desc.

use super::state::{
    GcsText, LogRecord, LogValue, NamedFloat, OffsetState, ServoOverride, AP_MAX_MOTORS,
    MAVLINK_CAP, MAVLINK_COMM_NUM_BUFFERS, MAVLINK_FRAME_OVERHEAD,
};
use super::userdata::{MotorFactorTable, ParameterHandle, SerialHandle, Shared, Vector3f, U32};
use mlua::{AnyUserData, Lua, MultiValue, Table, Value};

fn rt(msg: String) -> mlua::Error {
    mlua::Error::RuntimeError(msg)
}

fn range(fname: &str, arg: usize, v: i64, lo: i64, hi: i64) -> mlua::Result<i64> {
    if v < lo || v > hi {
        return Err(rt(format!(
            "bad argument #{arg} to '{fname}' (out of range: expected {lo}..{hi}, got {v})"
        )));
    }
    Ok(v)
}

fn singleton(lua: &Lua, name: &str) -> mlua::Result<Table> {
    let t = lua.create_table()?;
    lua.globals().set(name, t.clone())?;
    Ok(t)
}

/// MAVLINK_MSG_NAMED_VALUE_FLOAT_FIELD_NAME_LEN.
const NAMED_FLOAT_NAME_LEN: usize = 10;
/// AP_Logger's LS_NAME_SIZE, LS_LABELS_SIZE, LS_FORMAT_SIZE (LogStructure.h, each with its
/// terminator): names of up to 4, labels of up to 57 and formats of up to 15 characters (the
/// binding's message says "less than 15"; its check allows 15).
const LS_NAME_SIZE: usize = 5;
const LS_LABELS_SIZE: usize = 65;
const LS_FORMAT_SIZE: usize = 17;

/// luaL_checkstring: a string, or a number (which Lua converts).
fn check_string(fname: &str, arg: usize, v: &Value) -> mlua::Result<String> {
    match v {
        Value::String(s) => Ok(s.to_str()?.to_string()),
        Value::Integer(i) => Ok(i.to_string()),
        Value::Number(n) => Ok(n.to_string()),
        other => Err(rt(format!(
            "bad argument #{arg} to '{fname}' (string expected, got {})",
            other.type_name()
        ))),
    }
}

/// luaL_checknumber: a number, or a string that reads as one.
fn check_number(fname: &str, arg: usize, v: &Value) -> mlua::Result<f64> {
    match v {
        Value::Integer(i) => Ok(*i as f64),
        Value::Number(n) => Ok(*n),
        Value::String(s) => s.to_str()?.trim().parse::<f64>().map_err(|_| {
            rt(format!(
                "bad argument #{arg} to '{fname}' (number expected, got string)"
            ))
        }),
        other => Err(rt(format!(
            "bad argument #{arg} to '{fname}' (number expected, got {})",
            other.type_name()
        ))),
    }
}

/// luaL_checkinteger: an integer, or a float with an exact integer value.
fn check_integer(fname: &str, arg: usize, v: &Value) -> mlua::Result<i64> {
    let n = match v {
        Value::Integer(i) => return Ok(*i),
        other => check_number(fname, arg, other)?,
    };
    if n.fract() == 0.0 && n >= i64::MIN as f64 && n < i64::MAX as f64 {
        Ok(n as i64)
    } else {
        Err(rt(format!(
            "bad argument #{arg} to '{fname}' (number has no integer representation)"
        )))
    }
}

/// AP_Logger_Write (AP_Scripting/lua_bindings.cpp), with its checks in its order: the name,
/// labels and format lengths, one label per format character, and one value per format
/// character after the optional units and multipliers, each of the type its character packs.
fn logger_write(args: &MultiValue, now_ms: u64) -> mlua::Result<LogRecord> {
    const F: &str = "write";
    let n = args.len();
    if n < 5 {
        return Err(rt(format!(
            "bad argument #{n} to '{F}' (too few arguments)"
        )));
    }
    let name = check_string(F, 1, &args[1])?;
    let labels = check_string(F, 2, &args[2])?;
    let fmt = check_string(F, 3, &args[3])?;
    if name.len() >= LS_NAME_SIZE {
        return Err(rt("Name must be 4 or less chars long".into()));
    }
    if labels.len() >= LS_LABELS_SIZE - 7 {
        return Err(rt("labels must be less than 58 chars long".into()));
    }
    let commas = 1 + labels.bytes().filter(|&b| b == b',').count();
    if fmt.len() >= LS_FORMAT_SIZE - 1 {
        return Err(rt("format must be less than 15 chars long".into()));
    }
    if fmt.len() != commas {
        return Err(rt(format!(
            "bad argument #{n} to '{F}' (label does not match format)"
        )));
    }
    let first = if n >= 6 && n - 6 == fmt.len() {
        let units = check_string(F, 4, &args[4])?;
        let mults = check_string(F, 5, &args[5])?;
        if units.len() != fmt.len() {
            return Err(rt("units must be same length as format".into()));
        }
        if mults.len() != fmt.len() {
            return Err(rt("multipliers must be same length as format".into()));
        }
        6
    } else if n - 4 == fmt.len() {
        4
    } else {
        return Err(rt(format!(
            "bad argument #{n} to '{F}' (format does not match No. of arguments)"
        )));
    };
    let mut values = Vec::with_capacity(fmt.len());
    for (k, c) in fmt.chars().enumerate() {
        let arg = first + k;
        let v = &args[arg];
        let int_in = |lo: i64, hi: i64| -> mlua::Result<LogValue> {
            let i = check_integer(F, arg, v)?;
            range(F, arg, i, lo, hi).map(LogValue::Int)
        };
        let text_in = |len: usize| -> mlua::Result<LogValue> {
            let t = check_string(F, arg, v)?;
            if t.len() > len {
                return Err(rt(format!("arg {} too long for {c} format", arg + 1)));
            }
            Ok(LogValue::Text(t))
        };
        values.push(match c {
            'b' => int_in(i8::MIN.into(), i8::MAX.into())?,
            'h' | 'c' => int_in(i16::MIN.into(), i16::MAX.into())?,
            'H' | 'C' => int_in(0, u16::MAX.into())?,
            'i' | 'L' | 'e' => LogValue::Int(i64::from(check_integer(F, arg, v)? as i32)),
            'f' => LogValue::Float(check_number(F, arg, v)? as f32),
            'M' | 'B' => match v {
                Value::Boolean(b) => LogValue::Int(i64::from(*b)),
                _ => int_in(0, u8::MAX.into())?,
            },
            'I' | 'E' => match v {
                Value::UserData(u) => LogValue::Int(i64::from(u.borrow::<U32>()?.0)),
                _ => int_in(0, u32::MAX.into())?,
            },
            'Q' => match v {
                Value::UserData(u) => LogValue::Int(i64::from(u.borrow::<U32>()?.0)),
                _ => LogValue::Int(check_integer(F, arg, v)?.max(0)),
            },
            'n' => text_in(4)?,
            'N' => text_in(16)?,
            'Z' => text_in(64)?,
            other => return Err(rt(format!("{other} unsupported format"))),
        });
    }
    Ok(LogRecord {
        time_ms: now_ms,
        name,
        labels,
        format: fmt,
        values,
    })
}

pub fn register(lua: &Lua, state: &Shared) -> mlua::Result<()> {
    let g = lua.globals();

    let s = state.clone();
    g.set(
        "millis",
        lua.create_function(move |_, ()| Ok(U32(s.borrow().now_ms as u32)))?,
    )?;
    let s = state.clone();
    g.set(
        "micros",
        lua.create_function(move |_, ()| Ok(U32((s.borrow().now_ms * 1000) as u32)))?,
    )?;
    g.set(
        "Vector3f",
        lua.create_function(|_, ()| Ok(Vector3f::default()))?,
    )?;
    g.set(
        "motor_factor_table",
        lua.create_function(|_, ()| Ok(MotorFactorTable([[0.0; 4]; AP_MAX_MOTORS])))?,
    )?;
    let s = state.clone();
    g.set(
        "Parameter",
        lua.create_function(move |_, name: Option<String>| {
            if let Some(n) = &name {
                if !s.borrow().params.contains_key(n) {
                    return Err(rt(format!("Parameter: no parameter named {n}")));
                }
            }
            Ok(ParameterHandle {
                name,
                state: s.clone(),
            })
        })?,
    )?;

    // gcs
    let gcs = singleton(lua, "gcs")?;
    let s = state.clone();
    gcs.set(
        "send_text",
        lua.create_function(move |_, (_, sev, text): (Value, i64, String)| {
            let sev = range("send_text", 1, sev, 0, 7)?;
            let mut st = s.borrow_mut();
            let time_ms = st.now_ms;
            st.gcs.push(GcsText {
                time_ms,
                severity: sev as u8,
                text,
            });
            Ok(())
        })?,
    )?;

    let s = state.clone();
    gcs.set(
        "send_named_float",
        lua.create_function(move |_, args: MultiValue| {
            // binding_argcheck(L, 3): the singleton, the name, the value.
            if args.len() != 3 {
                return Err(rt(format!(
                    "send_named_float: expected 3 arguments got {}",
                    args.len()
                )));
            }
            let name = check_string("send_named_float", 1, &args[1])?;
            let value = check_number("send_named_float", 2, &args[2])? as f32;
            let mut st = s.borrow_mut();
            let time_ms = st.now_ms;
            // GCS::send_named_float copies at most MAVLink's 10 characters.
            let name: String = name.chars().take(NAMED_FLOAT_NAME_LEN).collect();
            st.named_floats.push(NamedFloat {
                time_ms,
                name,
                value,
            });
            Ok(())
        })?,
    )?;

    // logger
    let logger = singleton(lua, "logger")?;
    let s = state.clone();
    logger.set(
        "write",
        lua.create_function(move |_, args: MultiValue| {
            let rec = logger_write(&args, s.borrow().now_ms)?;
            s.borrow_mut().log.push(rec);
            Ok(())
        })?,
    )?;

    // param
    let param = singleton(lua, "param")?;
    let s = state.clone();
    param.set(
        "add_table",
        lua.create_function(move |_, (_, key, prefix, n): (Value, i64, String, i64)| {
            let key = range("add_table", 1, key, 0, 200)?;
            let n = range("add_table", 3, n, 1, 63)?;
            if prefix.len() > 16 {
                return Err(rt(format!(
                    "bad argument #2 to 'add_table' (prefix '{prefix}' longer than 16)"
                )));
            }
            let mut st = s.borrow_mut();
            match st.param_tables.get(&(key as u32)) {
                Some((p, _)) if *p != prefix => Ok(false),
                _ => {
                    st.claim_prefix(&prefix);
                    st.param_tables.insert(key as u32, (prefix, n as u32));
                    Ok(true)
                }
            }
        })?,
    )?;
    let s = state.clone();
    param.set(
        "add_param",
        lua.create_function(
            move |_, (_, key, idx, name, default): (Value, i64, i64, String, f64)| {
                let idx = range("add_param", 2, idx, 1, 63)?;
                let mut st = s.borrow_mut();
                let Some((prefix, n)) = st.param_tables.get(&(key as u32)).cloned() else {
                    return Ok(false);
                };
                if idx as u32 > n {
                    return Ok(false);
                }
                let full = format!("{prefix}{name}");
                if full.len() > 16 {
                    return Err(rt(format!(
                        "bad argument #3 to 'add_param' (name '{full}' longer than 16)"
                    )));
                }
                // A stored value (PARAM_SET or eeprom, never a defaults file) wins over the
                // default; claim_prefix already dropped the defaults-file lines.
                st.params.entry(full).or_insert(default as f32);
                Ok(true)
            },
        )?,
    )?;
    let s = state.clone();
    param.set(
        "get",
        lua.create_function(move |_, (_, name): (Value, String)| {
            Ok(s.borrow().param(&name).map(f64::from))
        })?,
    )?;
    for setter in ["set", "set_and_save"] {
        let s = state.clone();
        param.set(
            setter,
            lua.create_function(move |_, (_, name, v): (Value, String, f64)| {
                let mut st = s.borrow_mut();
                if !st.params.contains_key(&name) {
                    return Ok(false);
                }
                st.set_stored_param(&name, v as f32);
                Ok(true)
            })?,
        )?;
    }

    // arming
    let arming = singleton(lua, "arming")?;
    let s = state.clone();
    arming.set(
        "is_armed",
        lua.create_function(move |_, _: Value| Ok(s.borrow().armed))?,
    )?;

    // rc
    let rc = singleton(lua, "rc")?;
    let s = state.clone();
    rc.set(
        "get_aux_cached",
        lua.create_function(move |_, (_, f): (Value, i64)| {
            let f = range("get_aux_cached", 1, f, 0, 65535)?;
            Ok(s.borrow().aux.get(&(f as u16)).map(|&p| p as i64))
        })?,
    )?;

    register_motors(lua, state)?;
    register_outputs(lua, state)?;
    register_serial(lua, state)?;
    register_mavlink(lua, state)?;
    Ok(())
}

/// `Motors_dynamic` exists only when FRAME_CLASS is 17 (the dynamic scripting matrix), as in
/// AP_MotorsMatrix_Scripting_Dynamic; otherwise every call raises.
fn register_motors(lua: &Lua, state: &Shared) -> mlua::Result<()> {
    let md = singleton(lua, "Motors_dynamic")?;
    let dynamic = |s: &Shared| -> mlua::Result<()> {
        match s.borrow().param("FRAME_CLASS") {
            // Parameters are floats; FRAME_CLASS holds whole numbers.
            Some(c) if c.round() == 17.0 => Ok(()),
            other => Err(rt(format!(
                "Motors_dynamic: not available (FRAME_CLASS is {other:?}, needs 17)"
            ))),
        }
    };
    let s = state.clone();
    md.set(
        "add_motor",
        lua.create_function(move |_, (_, num, order): (Value, i64, i64)| {
            dynamic(&s)?;
            let num = range("add_motor", 1, num, 0, AP_MAX_MOTORS as i64 - 1)?;
            let order = range("add_motor", 2, order, 1, AP_MAX_MOTORS as i64)?;
            let mut st = s.borrow_mut();
            if st.motors.initialized {
                return Ok(());
            }
            // Adding a motor again only changes its testing order, as _test_order[n] does.
            match st
                .motors
                .added
                .iter_mut()
                .find(|(n, _)| i64::from(*n) == num)
            {
                Some(m) => m.1 = order as u8,
                None => st.motors.added.push((num as u8, order as u8)),
            }
            Ok(())
        })?,
    )?;
    let s = state.clone();
    md.set(
        "init",
        lua.create_function(move |_, (_, expected): (Value, i64)| {
            dynamic(&s)?;
            let expected = range("init", 1, expected, 1, AP_MAX_MOTORS as i64)?;
            let mut st = s.borrow_mut();
            // AP_MotorsMatrix_Scripting_Dynamic::init: no factors loaded yet, no mixer. Once
            // they are, every call decides afresh (a wrong count un-initialises it).
            if !st.motors.had_table {
                return Ok(false);
            }
            let ok = st.motors.added.len() as i64 == expected;
            st.motors.initialized = ok;
            Ok(ok)
        })?,
    )?;
    let s = state.clone();
    md.set(
        "load_factors",
        lua.create_function(move |_, (_, table): (Value, AnyUserData)| {
            dynamic(&s)?;
            let t = *table.borrow::<MotorFactorTable>()?;
            let mut st = s.borrow_mut();
            // Copied as is: no renormalisation on this path.
            st.motors.factors = t.0;
            st.motors.had_table = true;
            st.motors.record_load();
            Ok(())
        })?,
    )?;

    let pc = singleton(lua, "poscontrol")?;
    let s = state.clone();
    pc.set(
        "set_posvelaccel_offset",
        lua.create_function(
            move |_, (_, pos, vel, acc): (Value, AnyUserData, AnyUserData, AnyUserData)| {
                let (p, v, a) = (
                    pos.borrow::<Vector3f>()?.0,
                    vel.borrow::<Vector3f>()?.0,
                    acc.borrow::<Vector3f>()?.0,
                );
                let mut st = s.borrow_mut();
                let set_ms = st.now_ms;
                st.offset = Some(OffsetState {
                    pos_ned_m: p,
                    vel_ned_ms: v,
                    accel_ned_mss: a,
                    set_ms,
                });
                Ok(true)
            },
        )?,
    )?;
    let s = state.clone();
    pc.set(
        "get_posvelaccel_offset",
        lua.create_function(move |_, _: Value| {
            let st = s.borrow();
            Ok(match st.offset {
                Some(o) if st.now_ms.saturating_sub(o.set_ms) < super::state::OFFSET_TIMEOUT_MS => {
                    (
                        Some(Vector3f(o.pos_ned_m)),
                        Some(Vector3f(o.vel_ned_ms)),
                        Some(Vector3f(o.accel_ned_mss)),
                    )
                }
                _ => (
                    Some(Vector3f::default()),
                    Some(Vector3f::default()),
                    Some(Vector3f::default()),
                ),
            })
        })?,
    )?;
    Ok(())
}

fn register_outputs(lua: &Lua, state: &Shared) -> mlua::Result<()> {
    let srv = singleton(lua, "SRV_Channels")?;
    let s = state.clone();
    srv.set(
        "find_channel",
        lua.create_function(move |_, (_, function): (Value, i64)| {
            let st = s.borrow();
            Ok((1..=32)
                .find(|n| st.param(&format!("SERVO{n}_FUNCTION")) == Some(function as f32))
                .map(|n| n as i64 - 1))
        })?,
    )?;
    let s = state.clone();
    srv.set(
        "set_output_pwm_chan_timeout",
        lua.create_function(
            move |_, (_, chan, pwm, timeout_ms): (Value, i64, i64, i64)| {
                let chan = range("set_output_pwm_chan_timeout", 1, chan, 0, 31)?;
                let pwm = range("set_output_pwm_chan_timeout", 2, pwm, 0, u16::MAX as i64)?;
                let timeout_ms = range(
                    "set_output_pwm_chan_timeout",
                    3,
                    timeout_ms,
                    0,
                    u16::MAX as i64,
                )?;
                let mut st = s.borrow_mut();
                let until_ms = st.now_ms + timeout_ms as u64;
                st.overrides.insert(
                    chan as u8,
                    ServoOverride {
                        pwm: pwm as u16,
                        until_ms,
                    },
                );
                Ok(())
            },
        )?,
    )?;
    Ok(())
}

fn register_serial(lua: &Lua, state: &Shared) -> mlua::Result<()> {
    let serial = singleton(lua, "serial")?;
    let s = state.clone();
    serial.set(
        "find_serial",
        lua.create_function(move |lua, (_, instance): (Value, i64)| {
            let instance = range("find_serial", 1, instance, 0, 9)? as u8;
            if !s.borrow().serial.contains_key(&instance) {
                return Ok(Value::Nil);
            }
            Ok(Value::UserData(lua.create_userdata(SerialHandle {
                instance,
                state: s.clone(),
            })?))
        })?,
    )?;
    Ok(())
}

/// The largest payload ArduPilot's message table gives `msgid` (mavlink_msg_entry_t's
/// max_msg_len), or `None` for an id this dialect does not know.
fn max_msg_len(msgid: u32) -> Option<usize> {
    use mavlink::dialects::ardupilotmega::MavMessage;
    use mavlink::{MavlinkVersion, Message};
    let default = MavMessage::default_message_from_id(msgid)?;
    let mut buf = [0u8; 255];
    // With every byte set, MAVLink 2 trims nothing and writes the extensions too; a message
    // whose enums reject 0x01 falls back to its MAVLink 1 length (no extensions).
    let full = MavMessage::parse(MavlinkVersion::V2, msgid, &[1u8; 255])
        .map(|m| m.ser(MavlinkVersion::V2, &mut buf))
        .unwrap_or(0);
    Some(full.max(default.ser(MavlinkVersion::V1, &mut buf)))
}

fn register_mavlink(lua: &Lua, state: &Shared) -> mlua::Result<()> {
    let mav = singleton(lua, "mavlink")?;
    let s = state.clone();
    mav.set(
        "init",
        // lua_mavlink_init reads the queue depth first, then the number of ids (docs.lua's
        // parameter names suggest the opposite order; the C++ is what runs).
        lua.create_function(move |_, (_, queue, ids): (Value, i64, i64)| {
            let queue = range("init", 1, queue, 0, MAVLINK_CAP as i64)?;
            let ids = range("init", 2, ids, 0, MAVLINK_CAP as i64)?;
            let mut st = s.borrow_mut();
            if st.mavlink.init.is_none() {
                st.mavlink.init = Some((queue as u32, ids as u32));
            }
            Ok(())
        })?,
    )?;
    let s = state.clone();
    mav.set(
        "register_rx_msgid",
        lua.create_function(move |_, (_, id): (Value, i64)| {
            let id = range("register_rx_msgid", 1, id, 0, (1 << 24) - 1)? as u32;
            let mut st = s.borrow_mut();
            if st.mavlink.rx_ids.contains(&id) {
                return Ok(false);
            }
            // Before init there are no slots at all, which raises the same way.
            let slots = st.mavlink.init.map_or(0, |(_, ids)| ids);
            if st.mavlink.rx_ids.len() as u32 >= slots {
                return Err(rt("no registrations free".into()));
            }
            st.mavlink.rx_ids.push(id);
            Ok(true)
        })?,
    )?;
    let s = state.clone();
    mav.set(
        "receive_chan",
        lua.create_function(move |lua, _: Value| {
            let mut st = s.borrow_mut();
            if st.mavlink.init.is_none() {
                return Err(rt("RX not initialized".into()));
            }
            let Some((bytes, chan, ts)) = st.mavlink.queue.pop_front() else {
                return Ok(MultiValue::new());
            };
            drop(st);
            let mut out = MultiValue::new();
            out.push_back(Value::String(lua.create_string(&bytes)?));
            out.push_back(Value::Integer(chan as i64));
            out.push_back(Value::UserData(lua.create_userdata(U32(ts))?));
            Ok(out)
        })?,
    )?;
    let s = state.clone();
    mav.set(
        "send_chan",
        lua.create_function(
            move |_, (_, chan, msgid, payload): (Value, i64, i64, mlua::LuaString)| {
                let chan =
                    range("send_chan", 1, chan, 0, MAVLINK_COMM_NUM_BUFFERS as i64 - 1)? as u8;
                let mut st = s.borrow_mut();
                if chan >= st.mavlink.channels {
                    // No such link: nil, not false.
                    return Ok(None);
                }
                let msgid = range("send_chan", 2, msgid, 0, (1 << 24) - 1)? as u32;
                let Some(max_len) = max_msg_len(msgid) else {
                    return Err(rt(format!("Unknown MAVLink message ID ({msgid})")));
                };
                let space = st
                    .mavlink
                    .tx_capacity
                    .saturating_sub(st.mavlink.tx_queued[chan as usize]);
                if space < MAVLINK_FRAME_OVERHEAD + max_len {
                    st.mavlink.tx_full += 1;
                    return Ok(Some(false));
                }
                // The frame takes the payload cut to max_msg_len, with MAVLink 2's trailing
                // zeros trimmed (one byte at least).
                let bytes = payload.as_bytes();
                let body = &bytes[..bytes.len().min(max_len)];
                let trimmed = body.iter().rposition(|&b| b != 0).map_or(1, |p| p + 1);
                st.mavlink.tx_queued[chan as usize] += MAVLINK_FRAME_OVERHEAD + trimmed;
                st.mavlink.sent.push(super::state::MavlinkSent {
                    chan,
                    msgid,
                    payload: bytes.to_vec(),
                });
                Ok(Some(true))
            },
        )?,
    )?;
    Ok(())
}
