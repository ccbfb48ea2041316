//! A stand-in for the part of ArduPilot's scripting engine that `lua/` uses, hosting the real
//! scripts in a real Lua 5.3 VM (mlua, vendored).
//!
//! Synchronous and clock-driven: [`ScriptHost::tick`] runs every callback that is due, the way
//! AP_Scripting's scheduler does (a script's chunk returns `update, delay_ms`; each callback
//! returns the next). Inputs are byte and message queues; outputs are plain data in
//! [`HostState`] (the loaded factor table, the active acceleration offset, servo overrides
//! with expiry, GCS texts, parameters), so the embedded simulator can wire it to its mixer
//! and flight controller without knowing any Lua.
//!
//! As in ArduPilot, each script runs in its own environment (no shared globals), and a script
//! whose callback raises is stopped and reported on the GCS.

pub mod bindings;
pub mod mavlink_struct;
pub mod parm;
pub mod state;
pub mod userdata;

pub use parm::parse_parm;
pub use state::{
    GcsText, HostState, MavlinkSent, MotorsState, OffsetState, SerialPort, ServoOverride,
};

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::MavHeader;
use mlua::{Function, Lua, Table};
use std::cell::{Cell, Ref, RefCell, RefMut};
use std::path::Path;
use std::rc::Rc;

#[derive(Debug, thiserror::Error)]
pub enum HostError {
    #[error("reading {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Parm {
        path: String,
        line: usize,
        message: String,
    },
    #[error("script {script}: {message}")]
    Script { script: String, message: String },
    #[error("no script named {0} is loaded")]
    NoScript(String),
    #[error("no scripting serial port {0}: add it with add_serial_port first")]
    NoSerial(u8),
    #[error("mavlink: {0}")]
    Mavlink(String),
    #[error("lua: {0}")]
    Lua(#[from] mlua::Error),
}

struct Script {
    name: String,
    env: Table,
    next: Option<(Function, u64)>,
    error: Option<String>,
}

pub struct ScriptHost {
    lua: Lua,
    state: Rc<RefCell<HostState>>,
    scripts: Vec<Script>,
    budget: Rc<Budget>,
    /// Use the 299-byte mavlink_message_t (32-bit sysid firmware) instead of 291.
    pub wide_mavlink_struct: bool,
}

/// ArduPilot's scripting serial ports buffer this much input (AP_Scripting's default).
pub const SERIAL_RX_CAPACITY: usize = 512;

/// SCR_VM_I_COUNT's default: AP_Scripting aborts a script whose one run (its load, or one
/// callback) executes more Lua VM instructions than this.
pub const DEFAULT_VM_INSTRUCTIONS: u32 = 10_000;
const HOOK_EVERY: u32 = 500;

/// The instruction budget of the run in progress, counted by a VM hook.
#[derive(Default)]
struct Budget {
    armed: Cell<bool>,
    used: Cell<u32>,
    limit: Cell<u32>,
    /// Most instructions any one run used (to the hook's granularity of 100).
    peak: Cell<u32>,
}

impl Budget {
    fn arm(&self, limit: u32) {
        self.armed.set(true);
        self.used.set(0);
        self.limit.set(limit);
    }

    fn disarm(&self) {
        self.armed.set(false);
        self.peak.set(self.peak.get().max(self.used.get()));
    }
}

impl ScriptHost {
    pub fn new() -> Result<ScriptHost, HostError> {
        let lua = Lua::new();
        let state = Rc::new(RefCell::new(HostState::default()));
        bindings::register(&lua, &state)?;
        let budget = Rc::new(Budget::default());
        let b = budget.clone();
        let every = mlua::HookTriggers {
            every_nth_instruction: Some(HOOK_EVERY),
            ..Default::default()
        };
        lua.set_global_hook(every, move |_, _| {
            if b.armed.get() {
                let used = b.used.get() + HOOK_EVERY;
                b.used.set(used);
                if used > b.limit.get() {
                    b.disarm();
                    let msg = format!("exceeded time limit ({} VM instructions)", b.limit.get());
                    return Err(mlua::Error::RuntimeError(msg));
                }
            }
            Ok(mlua::VmState::Continue)
        })?;
        Ok(ScriptHost {
            lua,
            state,
            scripts: Vec::new(),
            budget,
            wide_mavlink_struct: false,
        })
    }

    fn vm_limit(&self) -> u32 {
        self.state
            .borrow()
            .param("SCR_VM_I_COUNT")
            .map_or(DEFAULT_VM_INSTRUCTIONS, |v| v.max(1000.0) as u32)
    }

    /// The most VM instructions any one script run has used so far (to within 500).
    pub fn peak_instructions(&self) -> u32 {
        self.budget.peak.get()
    }

    pub fn state(&self) -> Ref<'_, HostState> {
        self.state.borrow()
    }

    pub fn state_mut(&self) -> RefMut<'_, HostState> {
        self.state.borrow_mut()
    }

    pub fn lua(&self) -> &Lua {
        &self.lua
    }

    pub fn set_param(&self, name: &str, value: f32) {
        self.state
            .borrow_mut()
            .params
            .insert(name.to_string(), value);
    }

    /// Loads an ArduPilot .parm file (`NAME VALUE` or `NAME,VALUE`, `#` comments).
    pub fn load_parm_file(&self, path: impl AsRef<Path>) -> Result<usize, HostError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| HostError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let params = parse_parm(&path.display().to_string(), &text)?;
        let n = params.len();
        self.state.borrow_mut().params.extend(params);
        Ok(n)
    }

    /// Makes `serial:find_serial(instance)` return a port.
    pub fn add_serial_port(&self, instance: u8) {
        self.state
            .borrow_mut()
            .serial
            .insert(instance, SerialPort::new(SERIAL_RX_CAPACITY));
    }

    /// Bytes arriving on a scripting port; beyond the buffer's capacity they are dropped.
    pub fn serial_push(&self, instance: u8, bytes: &[u8]) -> Result<usize, HostError> {
        let mut st = self.state.borrow_mut();
        let port = st
            .serial
            .get_mut(&instance)
            .ok_or(HostError::NoSerial(instance))?;
        let room = port.rx_capacity.saturating_sub(port.rx.len());
        let n = room.min(bytes.len());
        port.rx.extend(&bytes[..n]);
        port.rx_dropped += (bytes.len() - n) as u64;
        Ok(n)
    }

    /// Everything the scripts wrote to a port since the last call.
    pub fn serial_take(&self, instance: u8) -> Result<Vec<u8>, HostError> {
        let mut st = self.state.borrow_mut();
        let port = st
            .serial
            .get_mut(&instance)
            .ok_or(HostError::NoSerial(instance))?;
        Ok(std::mem::take(&mut port.tx))
    }

    /// A MAVLink message arriving on `chan`. Queued for `mavlink:receive_chan` only if a script
    /// registered its id; dropped (and counted) when the queue is full. Returns whether queued.
    pub fn mavlink_deliver(
        &self,
        chan: u8,
        header: MavHeader,
        msg: &MavMessage,
    ) -> Result<bool, HostError> {
        use mavlink::Message;
        let bytes = mavlink_struct::message_struct(header, msg, self.wide_mavlink_struct)?;
        let mut st = self.state.borrow_mut();
        let now = st.now_ms as u32;
        let Some((_, cap)) = st.mavlink.init else {
            return Ok(false);
        };
        if !st.mavlink.rx_ids.contains(&msg.message_id()) {
            return Ok(false);
        }
        if st.mavlink.queue.len() as u32 >= cap {
            st.mavlink.dropped += 1;
            return Ok(false);
        }
        st.mavlink.queue.push_back((bytes, chan, now));
        Ok(true)
    }

    /// Everything the scripts sent with `mavlink:send_chan` since the last call.
    pub fn mavlink_take(&self) -> Vec<MavlinkSent> {
        std::mem::take(&mut self.state.borrow_mut().mavlink.sent)
    }

    /// Runs a script's chunk (as AP_Scripting does at load) and schedules what it returns.
    pub fn load_script(&mut self, name: &str, source: &str) -> Result<(), HostError> {
        let env = self.lua.create_table()?;
        let meta = self.lua.create_table()?;
        meta.set("__index", self.lua.globals())?;
        env.set_metatable(Some(meta))?;
        let result: mlua::Result<(Option<Function>, Option<i64>)> = self
            .lua
            .load(source)
            .set_name(format!("@{name}"))
            .set_environment(env.clone())
            .call(());
        let mut script = Script {
            name: name.to_string(),
            env,
            next: None,
            error: None,
        };
        match result {
            Ok((Some(f), delay)) => {
                let now = self.state.borrow().now_ms;
                script.next = Some((f, now + delay.unwrap_or(0).max(0) as u64));
            }
            Ok((None, _)) => {}
            Err(e) => {
                let message = e.to_string();
                self.report_error(name, &message);
                script.error = Some(message.clone());
                self.scripts.push(script);
                return Err(HostError::Script {
                    script: name.to_string(),
                    message,
                });
            }
        }
        self.scripts.push(script);
        Ok(())
    }

    pub fn load_file(&mut self, path: impl AsRef<Path>) -> Result<(), HostError> {
        let path = path.as_ref();
        let src = std::fs::read_to_string(path).map_err(|source| HostError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        self.load_script(&name, &src)
    }

    /// Loads every `*.lua` in `dir`, in name order (ArduPilot loads a directory's scripts).
    pub fn load_dir(&mut self, dir: impl AsRef<Path>) -> Result<usize, HostError> {
        let dir = dir.as_ref();
        let rd = std::fs::read_dir(dir).map_err(|source| HostError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        let mut paths: Vec<_> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "lua"))
            .collect();
        paths.sort();
        for p in &paths {
            self.load_file(p)?;
        }
        Ok(paths.len())
    }

    fn report_error(&self, name: &str, message: &str) {
        let mut st = self.state.borrow_mut();
        let time_ms = st.now_ms;
        st.gcs.push(GcsText {
            time_ms,
            severity: 3,
            text: format!("Lua: {name}: {message}"),
        });
    }

    /// Advances the clock to `now_ms` and runs every callback due by then, earliest first.
    /// A callback due several times over runs once per due time, at that time.
    pub fn tick(&mut self, now_ms: u64) {
        loop {
            let due = self
                .scripts
                .iter()
                .enumerate()
                .filter_map(|(i, s)| s.next.as_ref().map(|(_, t)| (*t, i)))
                .filter(|(t, _)| *t <= now_ms)
                .min();
            let Some((t, i)) = due else { break };
            {
                let mut st = self.state.borrow_mut();
                st.now_ms = t.max(st.now_ms);
            }
            let (f, _) = self.scripts[i]
                .next
                .take()
                .expect("due script has a callback");
            self.budget.arm(self.vm_limit());
            let result: mlua::Result<(Option<Function>, Option<i64>)> = f.call(());
            self.budget.disarm();
            match result {
                Ok((Some(f), delay)) => {
                    // A zero delay still waits a millisecond, so a loop cannot spin.
                    let delay = delay.unwrap_or(0).max(1) as u64;
                    self.scripts[i].next = Some((f, t + delay));
                }
                Ok((None, _)) => {}
                Err(e) => {
                    let message = e.to_string();
                    let name = self.scripts[i].name.clone();
                    self.report_error(&name, &message);
                    self.scripts[i].error = Some(message);
                }
            }
        }
        self.state.borrow_mut().now_ms = now_ms;
    }

    /// Scripts that stopped on an error: (name, message).
    pub fn errors(&self) -> Vec<(String, String)> {
        self.scripts
            .iter()
            .filter_map(|s| s.error.clone().map(|e| (s.name.clone(), e)))
            .collect()
    }

    /// True while the named script has a callback scheduled.
    pub fn is_running(&self, name: &str) -> bool {
        self.scripts
            .iter()
            .any(|s| s.name == name && s.next.is_some())
    }

    /// The callback the named script will run next (tests drive it in a loop inside Lua).
    pub fn callback(&self, name: &str) -> Result<Function, HostError> {
        self.scripts
            .iter()
            .find(|s| s.name == name)
            .and_then(|s| s.next.as_ref().map(|(f, _)| f.clone()))
            .ok_or_else(|| HostError::NoScript(name.to_string()))
    }

    /// A script's environment (its globals).
    pub fn env(&self, name: &str) -> Result<Table, HostError> {
        self.scripts
            .iter()
            .find(|s| s.name == name)
            .map(|s| s.env.clone())
            .ok_or_else(|| HostError::NoScript(name.to_string()))
    }

    /// Runs test code with the API globals plus `host`, a table of harness functions:
    /// `host.serial_push(instance, s)`, `host.serial_take(instance)`, `host.set_time(ms)`, and
    /// `host.run_limited(f)`, which calls a script callback under the SCR_VM_I_COUNT budget.
    pub fn harness<R: mlua::FromLuaMulti>(
        &self,
        source: &str,
        args: impl mlua::IntoLuaMulti,
    ) -> Result<R, HostError> {
        let env = self.lua.create_table()?;
        let meta = self.lua.create_table()?;
        meta.set("__index", self.lua.globals())?;
        env.set_metatable(Some(meta))?;
        let h = self.lua.create_table()?;
        let s = self.state.clone();
        h.set(
            "serial_push",
            self.lua
                .create_function(move |_, (instance, data): (u8, mlua::LuaString)| {
                    let mut st = s.borrow_mut();
                    let port = st
                        .serial
                        .get_mut(&instance)
                        .ok_or_else(|| mlua::Error::RuntimeError(format!("no port {instance}")))?;
                    let bytes = data.as_bytes();
                    let room = port.rx_capacity.saturating_sub(port.rx.len());
                    let n = room.min(bytes.len());
                    port.rx.extend(&bytes[..n]);
                    port.rx_dropped += (bytes.len() - n) as u64;
                    Ok(n)
                })?,
        )?;
        let s = self.state.clone();
        h.set(
            "serial_take",
            self.lua.create_function(move |lua, instance: u8| {
                let mut st = s.borrow_mut();
                let port = st
                    .serial
                    .get_mut(&instance)
                    .ok_or_else(|| mlua::Error::RuntimeError(format!("no port {instance}")))?;
                let tx = std::mem::take(&mut port.tx);
                lua.create_string(&tx)
            })?,
        )?;
        let (b, limit) = (self.budget.clone(), self.vm_limit());
        h.set(
            "run_limited",
            self.lua.create_function(move |_, f: Function| {
                b.arm(limit);
                let r: mlua::Result<mlua::MultiValue> = f.call(());
                b.disarm();
                r
            })?,
        )?;
        let s = self.state.clone();
        h.set(
            "set_time",
            self.lua.create_function(move |_, ms: u64| {
                s.borrow_mut().now_ms = ms;
                Ok(())
            })?,
        )?;
        env.set("host", h)?;
        Ok(self
            .lua
            .load(source)
            .set_name("@harness")
            .set_environment(env)
            .call(args)?)
    }
}

impl std::fmt::Debug for ScriptHost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScriptHost")
            .field(
                "scripts",
                &self.scripts.iter().map(|s| &s.name).collect::<Vec<_>>(),
            )
            .finish()
    }
}
