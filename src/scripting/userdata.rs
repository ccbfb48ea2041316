//! The userdata types of ArduPilot's Lua API that the scripts touch: `uint32_t_ud` (what
//! `millis()` returns), `Vector3f_ud`, `motor_factor_table_ud`, `Parameter_ud` and the
//! scripting serial port `AP_Scripting_SerialAccess_ud`. Signatures follow
//! libraries/AP_Scripting/docs/docs.lua; index ranges follow bindings.desc.

use super::state::{HostState, AP_MAX_MOTORS};
use mlua::{MetaMethod, UserData, UserDataMethods, Value};
use std::cell::RefCell;
use std::rc::Rc;

pub type Shared = Rc<RefCell<HostState>>;

/// `uint32_t_ud`: wraps on overflow, compares and subtracts against numbers and itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct U32(pub u32);

fn u32_of(v: &Value) -> mlua::Result<u32> {
    match v {
        Value::Integer(i) => Ok(*i as u32),
        Value::Number(n) if n.fract() == 0.0 => Ok(*n as i64 as u32),
        Value::UserData(ud) => Ok(ud.borrow::<U32>()?.0),
        other => Err(mlua::Error::RuntimeError(format!(
            "uint32_t_ud: expected integer, got {}",
            other.type_name()
        ))),
    }
}

impl UserData for U32 {
    fn add_methods<M: UserDataMethods<Self>>(m: &mut M) {
        m.add_method("toint", |_, this, ()| Ok(this.0 as i64));
        m.add_method("tofloat", |_, this, ()| Ok(this.0 as f64));
        m.add_meta_method(MetaMethod::ToString, |_, this, ()| Ok(this.0.to_string()));
        m.add_meta_function(MetaMethod::Add, |_, (a, b): (Value, Value)| {
            Ok(U32(u32_of(&a)?.wrapping_add(u32_of(&b)?)))
        });
        m.add_meta_function(MetaMethod::Sub, |_, (a, b): (Value, Value)| {
            Ok(U32(u32_of(&a)?.wrapping_sub(u32_of(&b)?)))
        });
        m.add_meta_function(MetaMethod::Lt, |_, (a, b): (Value, Value)| {
            Ok(u32_of(&a)? < u32_of(&b)?)
        });
        m.add_meta_function(MetaMethod::Le, |_, (a, b): (Value, Value)| {
            Ok(u32_of(&a)? <= u32_of(&b)?)
        });
        m.add_meta_function(MetaMethod::Eq, |_, (a, b): (Value, Value)| {
            Ok(u32_of(&a)? == u32_of(&b)?)
        });
    }
}

/// `Vector3f_ud`: float32 components with getter/setter methods.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Vector3f(pub [f32; 3]);

impl UserData for Vector3f {
    fn add_methods<M: UserDataMethods<Self>>(m: &mut M) {
        for (k, name) in ["x", "y", "z"].into_iter().enumerate() {
            m.add_method_mut(name, move |_, this, v: Option<f64>| {
                if let Some(v) = v {
                    this.0[k] = v as f32;
                }
                Ok(this.0[k] as f64)
            });
        }
        m.add_method("length", |_, this, ()| {
            Ok((this.0.iter().map(|v| v * v).sum::<f32>()).sqrt() as f64)
        });
    }
}

/// `motor_factor_table_ud`: four float arrays of AP_MOTORS_MAX_NUM_MOTORS, indexed from 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorFactorTable(pub [[f32; 4]; AP_MAX_MOTORS]);

impl UserData for MotorFactorTable {
    fn add_methods<M: UserDataMethods<Self>>(m: &mut M) {
        for (k, name) in ["throttle", "roll", "pitch", "yaw"].into_iter().enumerate() {
            m.add_method_mut(name, move |_, this, (index, value): (i64, Option<f64>)| {
                if !(0..AP_MAX_MOTORS as i64).contains(&index) {
                    return Err(mlua::Error::RuntimeError(format!(
                        "bad argument #1 to '{name}' (index out of range: expected 0..{}, got {index})",
                        AP_MAX_MOTORS - 1
                    )));
                }
                let row = &mut this.0[index as usize];
                match value {
                    Some(v) => {
                        row[k] = v as f32;
                        Ok(None)
                    }
                    None => Ok(Some(row[k] as f64)),
                }
            });
        }
    }
}

/// `Parameter_ud`: a handle on one named parameter.
pub struct ParameterHandle {
    pub name: Option<String>,
    pub state: Shared,
}

impl UserData for ParameterHandle {
    fn add_methods<M: UserDataMethods<Self>>(m: &mut M) {
        m.add_method_mut("init", |_, this, name: String| {
            let found = this.state.borrow().params.contains_key(&name);
            if found {
                this.name = Some(name);
            }
            Ok(found)
        });
        m.add_method("get", |_, this, ()| {
            Ok(this
                .name
                .as_ref()
                .and_then(|n| this.state.borrow().param(n))
                .map(f64::from))
        });
        let set = |_: &mlua::Lua, this: &ParameterHandle, v: f64| {
            let Some(n) = this.name.as_ref() else {
                return Ok(false);
            };
            let mut st = this.state.borrow_mut();
            if !st.params.contains_key(n) {
                return Ok(false);
            }
            st.set_stored_param(n, v as f32);
            Ok(true)
        };
        m.add_method("set", set);
        m.add_method("set_and_save", set);
    }
}

/// `AP_Scripting_SerialAccess_ud` for one `find_serial` instance.
pub struct SerialHandle {
    pub instance: u8,
    pub state: Shared,
}

impl UserData for SerialHandle {
    fn add_methods<M: UserDataMethods<Self>>(m: &mut M) {
        m.add_method("begin", |_, this, baud: u32| {
            if let Some(p) = this.state.borrow_mut().serial.get_mut(&this.instance) {
                p.baud = Some(baud);
            }
            Ok(())
        });
        m.add_method("set_flow_control", |_, _, _v: i64| Ok(()));
        m.add_method("set_unbuffered_writes", |_, _, _v: bool| Ok(()));
        m.add_method("available", |_, this, ()| {
            Ok(U32(this
                .state
                .borrow()
                .serial
                .get(&this.instance)
                .map_or(0, |p| p.rx.len() as u32)))
        });
        m.add_method("read", |_, this, ()| {
            Ok(this
                .state
                .borrow_mut()
                .serial
                .get_mut(&this.instance)
                .and_then(|p| p.rx.pop_front())
                .map_or(-1, i64::from))
        });
        m.add_method("readstring", |lua, this, count: i64| {
            if count < 0 {
                return Err(mlua::Error::RuntimeError(format!(
                    "bad argument #1 to 'readstring' (count {count} < 0)"
                )));
            }
            let mut st = this.state.borrow_mut();
            let Some(p) = st.serial.get_mut(&this.instance) else {
                return Ok(None);
            };
            let n = (count as usize).min(p.rx.len());
            let bytes: Vec<u8> = p.rx.drain(..n).collect();
            drop(st);
            Ok(Some(lua.create_string(&bytes)?))
        });
        m.add_method("write", |_, this, byte: i64| {
            if !(0..=255).contains(&byte) {
                return Err(mlua::Error::RuntimeError(format!(
                    "bad argument #1 to 'write' (byte {byte} out of 0..255)"
                )));
            }
            if let Some(p) = this.state.borrow_mut().serial.get_mut(&this.instance) {
                p.tx.push(byte as u8);
            }
            Ok(U32(1))
        });
        m.add_method("writestring", |_, this, data: mlua::LuaString| {
            let bytes = data.as_bytes();
            let mut taken = bytes.len();
            if let Some(p) = this.state.borrow_mut().serial.get_mut(&this.instance) {
                if let Some(cap) = p.tx_capacity {
                    taken = taken.min(cap.saturating_sub(p.tx.len()));
                }
                p.tx.extend_from_slice(&bytes[..taken]);
            }
            Ok(taken as i64)
        });
    }
}
