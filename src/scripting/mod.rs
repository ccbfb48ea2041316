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
//! As in ArduPilot, each script runs in its own environment (no shared globals); every run, the
//! chunk's included, is held to SCR_VM_I_COUNT VM instructions; and a script whose run raises or
//! overruns is removed and reported on the GCS. docs/scripting.md lists what still differs.

pub mod bindings;
pub mod mavlink_struct;
pub mod parm;
pub mod state;
pub mod userdata;

pub use parm::parse_parm;
pub use state::{
    GcsText, HostState, LogRecord, LogValue, MavlinkSent, MotorsState, NamedFloat, OffsetState,
    SerialPort, ServoOverride,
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
    instructions: InstructionStats,
}

/// What a script run hands back: the next callback and its delay (ms), as AP_Scripting expects.
type RunReturn = (Option<Function>, Option<i64>);

/// VM instructions one script used, per run kind. Exact in measuring mode
/// ([`ScriptHost::set_measuring`]); otherwise each figure is an upper bound at most
/// `HOOK_STEP - 1` above the truth (the count hook only fires every `HOOK_STEP` instructions).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InstructionStats {
    /// The top-level chunk's run (its load).
    pub load: u32,
    /// The most any one callback run used.
    pub callback_peak: u32,
    /// Callback runs so far.
    pub callbacks: u64,
    /// Whether the figures are exact (every run was counted instruction by instruction).
    pub exact: bool,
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
/// lua_scripts::reset_loop_overtime never arms the hook below this, whatever SCR_VM_I_COUNT says.
pub const MIN_VM_INSTRUCTIONS: u32 = 1000;
/// SITL's SCRIPTING_DIRECTORY: ArduPilot names a script by its path in messages.
pub const SCRIPTING_DIRECTORY: &str = "./scripts";
/// Outside measuring mode the count hook fires this often, so a run's count is known to within
/// this; the limit itself stays exact because the last step is shortened to end on it.
const HOOK_STEP: u32 = 500;
/// What lua_scripts::hook raises; a script's own pcall may catch it, but only for one
/// instruction (see [`Budget`]).
const EXCEEDED: &str = "Exceeded CPU time";

/// The instruction budget of the run in progress, counted by a Lua count hook as ArduPilot's
/// lua_scripts::hook counts it: armed afresh for every run with the limit, firing exactly when
/// the limit-th instruction is about to execute. Once over time it re-arms itself with a count of
/// 1 and raises on every instruction, so a pcall inside the script cannot swallow the overrun.
#[derive(Default)]
struct Budget {
    armed: Cell<bool>,
    measuring: Cell<bool>,
    limit: Cell<u32>,
    /// Instructions fetched in this run up to the hook's last firing (exact at that point).
    counted: Cell<u32>,
    /// The count the hook is armed with now.
    step: Cell<u32>,
    overtime: Cell<bool>,
    /// Most instructions any one run used (an upper bound outside measuring mode).
    peak: Cell<u32>,
}

fn exceeded() -> mlua::Error {
    mlua::Error::RuntimeError(EXCEEDED.into())
}

fn install_hook(lua: &Lua, b: &Rc<Budget>, count: u32) -> mlua::Result<()> {
    b.step.set(count);
    let bb = b.clone();
    lua.set_global_hook(
        mlua::HookTriggers {
            every_nth_instruction: Some(count),
            ..Default::default()
        },
        move |lua, _| on_count(lua, &bb),
    )
}

fn on_count(lua: &Lua, b: &Rc<Budget>) -> mlua::Result<mlua::VmState> {
    if !b.armed.get() {
        // Lua run outside a script run (test code, finalisers) is not budgeted.
        lua.remove_global_hook();
        return Ok(mlua::VmState::Continue);
    }
    if b.overtime.get() {
        return Err(exceeded());
    }
    let at = b.counted.get().saturating_add(b.step.get());
    b.counted.set(at);
    let limit = b.limit.get();
    if at >= limit {
        b.overtime.set(true);
        install_hook(lua, b, 1)?;
        return Err(exceeded());
    }
    let next = if b.measuring.get() {
        1
    } else {
        HOOK_STEP.min(limit - at)
    };
    // The count re-arms itself after each firing; only a changed step needs a new hook.
    if next != b.step.get() {
        install_hook(lua, b, next)?;
    }
    Ok(mlua::VmState::Continue)
}

impl Budget {
    fn arm(self: &Rc<Self>, lua: &Lua, limit: u32) -> mlua::Result<()> {
        self.armed.set(true);
        self.overtime.set(false);
        self.counted.set(0);
        self.limit.set(limit);
        let first = if self.measuring.get() {
            1
        } else {
            HOOK_STEP.min(limit)
        };
        // Setting the hook also resets Lua's instruction counter: every run starts from zero.
        install_hook(lua, self, first)
    }

    /// Ends the run; returns the instructions it used (exact in measuring mode, else an upper
    /// bound) and whether it went over time.
    fn disarm(&self, lua: &Lua) -> (u32, bool) {
        self.armed.set(false);
        lua.remove_global_hook();
        let over = self.overtime.get();
        let used = if over {
            self.limit.get()
        } else if self.measuring.get() {
            self.counted.get()
        } else {
            // The run ended before the next firing, so it fetched fewer than counted + step.
            (self.counted.get() + self.step.get() - 1).min(self.limit.get() - 1)
        };
        self.peak.set(self.peak.get().max(used));
        (used, over)
    }
}

impl ScriptHost {
    pub fn new() -> Result<ScriptHost, HostError> {
        let lua = Lua::new();
        let state = Rc::new(RefCell::new(HostState::default()));
        // Firmware parameters that exist on every vehicle and that a script may read before
        // anyone sets them: MAV_SYSID (SYSID_THISMAV before 4.7), default MAV_SYSTEM_ID = 1.
        // nfft_mixer.lua compares a TUNNEL sender with it. A .parm line or set_param overrides it.
        state.borrow_mut().params.insert("MAV_SYSID".into(), 1.0);
        bindings::register(&lua, &state)?;
        Ok(ScriptHost {
            lua,
            state,
            scripts: Vec::new(),
            budget: Rc::new(Budget::default()),
            wide_mavlink_struct: false,
        })
    }

    fn vm_limit(&self) -> u32 {
        vm_limit(&self.state.borrow())
    }

    /// Counts every VM instruction from now on, so that [`ScriptHost::peak_instructions`] and
    /// [`ScriptHost::instructions`] are exact. It costs a hook call per instruction: for tests
    /// that measure margins, not for the closed-loop simulator.
    pub fn set_measuring(&self, on: bool) {
        self.budget.measuring.set(on);
    }

    /// The most VM instructions any one run (a load, a callback or `host.run_limited`) has used
    /// so far: exact if every run was in measuring mode, else an upper bound within 499.
    pub fn peak_instructions(&self) -> u32 {
        self.budget.peak.get()
    }

    /// The named script's instruction counts (see [`InstructionStats`]).
    pub fn instructions(&self, name: &str) -> Option<InstructionStats> {
        self.scripts
            .iter()
            .find(|s| s.name == name)
            .map(|s| s.instructions)
    }

    /// Runs `f` as one script run under the SCR_VM_I_COUNT budget. Returns the result, the
    /// instructions used, and whether the run went over time.
    fn run_budgeted(&self, f: &Function) -> (mlua::Result<RunReturn>, u32, bool) {
        if let Err(e) = self.budget.arm(&self.lua, self.vm_limit()) {
            return (Err(e), 0, false);
        }
        let r = f.call(());
        let (used, over) = self.budget.disarm(&self.lua);
        (r, used, over)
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

    /// Sets a parameter as a ground station's PARAM_SET or a value already stored in eeprom
    /// would: it sticks, and a script parameter created later keeps it instead of its default.
    pub fn set_param(&self, name: &str, value: f32) {
        self.state.borrow_mut().set_stored_param(name, value);
    }

    /// Loads an ArduPilot .parm file (`NAME VALUE` or `NAME,VALUE`, `#` comments) as SITL's
    /// `--defaults` does on a fresh start. Script parameters do not exist yet when the file is
    /// read, so their lines are ignored: a script that creates one gets its own default, and
    /// the line is listed in [`ScriptHost::ignored_defaults`]. Returns the number of lines.
    pub fn load_parm_file(&self, path: impl AsRef<Path>) -> Result<usize, HostError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| HostError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let params = parse_parm(&path.display().to_string(), &text)?;
        let n = params.len();
        let mut st = self.state.borrow_mut();
        for (name, value) in params {
            st.set_default_param(&name, value);
        }
        Ok(n)
    }

    /// Defaults-file lines that did not apply because they name a script parameter (one under a
    /// prefix a script registered with `param:add_table`), with the value the file gave.
    pub fn ignored_defaults(&self) -> Vec<(String, f32)> {
        self.state
            .borrow()
            .ignored_defaults
            .iter()
            .map(|(k, v)| (k.clone(), *v))
            .collect()
    }

    /// Bounds serial port `instance`'s TX buffer to `bytes` (a UART nobody reads).
    pub fn set_serial_tx_capacity(&self, instance: u8, bytes: usize) {
        if let Some(p) = self.state.borrow_mut().serial.get_mut(&instance) {
            p.tx_capacity = Some(bytes);
        }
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
        let Some((cap, _)) = st.mavlink.init else {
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

    /// Everything the scripts sent with `mavlink:send_chan` since the last call. Taking it is
    /// the link sending it: every channel's TX buffer is empty again.
    pub fn mavlink_take(&self) -> Vec<MavlinkSent> {
        let mut st = self.state.borrow_mut();
        st.mavlink.tx_queued = [0; state::MAVLINK_COMM_NUM_BUFFERS as usize];
        std::mem::take(&mut st.mavlink.sent)
    }

    /// Loads a script as AP_Scripting does: compiles it, then runs its chunk as the script's
    /// first run (at the current time, under the same SCR_VM_I_COUNT budget as every callback)
    /// and schedules the `function, delay_ms` it returns. A chunk that fails or overruns removes
    /// the script with ArduPilot's message; the error is also returned.
    pub fn load_script(&mut self, name: &str, source: &str) -> Result<(), HostError> {
        let env = self.lua.create_table()?;
        let meta = self.lua.create_table()?;
        meta.set("__index", self.lua.globals())?;
        env.set_metatable(Some(meta))?;
        let chunk = match self
            .lua
            .load(source)
            .set_name(format!("@{name}"))
            .set_environment(env.clone())
            .into_function()
        {
            Ok(f) => f,
            Err(e) => {
                // lua_scripts::load_script: a script that does not compile is never added.
                let message = e.to_string();
                self.gcs_text(2, format!("Lua: Error: {message}"));
                return Err(HostError::Script {
                    script: name.to_string(),
                    message,
                });
            }
        };
        self.scripts.push(Script {
            name: name.to_string(),
            env,
            next: None,
            error: None,
            instructions: InstructionStats {
                exact: true,
                ..Default::default()
            },
        });
        let i = self.scripts.len() - 1;
        let now = self.state.borrow().now_ms;
        match self.run_script(i, &chunk, now, true) {
            Some(message) => Err(HostError::Script {
                script: name.to_string(),
                message,
            }),
            None => Ok(()),
        }
    }

    /// One run of script `i` at time `t`: budgeted, rescheduled from what it returns, or removed
    /// with ArduPilot's message. Returns the error that removed it, if any.
    fn run_script(&mut self, i: usize, f: &Function, t: u64, load: bool) -> Option<String> {
        let exact = self.budget.measuring.get();
        let (result, used, over) = self.run_budgeted(f);
        let stats = &mut self.scripts[i].instructions;
        stats.exact &= exact;
        if load {
            stats.load = used;
        } else {
            stats.callbacks += 1;
            stats.callback_peak = stats.callback_peak.max(used);
        }
        let name = self.scripts[i].name.clone();
        match result {
            _ if over => {
                // lua_scripts::run_next_script: the overrun, not whatever a pcall made of it.
                let message = format!("{SCRIPTING_DIRECTORY}/{name} exceeded time limit");
                self.gcs_text(2, format!("Lua: {message}"));
                self.scripts[i].error = Some(message.clone());
                Some(message)
            }
            Ok((Some(f), delay)) => {
                // A zero delay still waits a millisecond, so a loop cannot spin.
                let min = if load { 0 } else { 1 };
                let delay = delay.unwrap_or(0).max(min) as u64;
                self.scripts[i].next = Some((f, t + delay));
                None
            }
            Ok((None, _)) => None,
            Err(e) => {
                let message = e.to_string();
                self.gcs_text(2, format!("Lua: {name}: {message}"));
                self.scripts[i].error = Some(message.clone());
                Some(message)
            }
        }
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

    /// Loads every `*.lua` in `dir`, in name order, as ArduPilot loads its scripts directory: a
    /// script that fails (to compile, or in its first run) is reported and removed, and the
    /// others load regardless; see [`ScriptHost::errors`]. Returns how many files there were.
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
            match self.load_file(p) {
                Ok(()) | Err(HostError::Script { .. }) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(paths.len())
    }

    fn gcs_text(&self, severity: u8, text: String) {
        let mut st = self.state.borrow_mut();
        let time_ms = st.now_ms;
        st.gcs.push(GcsText {
            time_ms,
            severity,
            text,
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
            let Some((f, _)) = self.scripts[i].next.take() else {
                break;
            };
            self.run_script(i, &f, t, false);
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
        let (b, s) = (self.budget.clone(), self.state.clone());
        h.set(
            "run_limited",
            self.lua.create_function(move |lua, f: Function| {
                let limit = vm_limit(&s.borrow());
                b.arm(lua, limit)?;
                let r: mlua::Result<mlua::MultiValue> = f.call(());
                let (_, over) = b.disarm(lua);
                if over {
                    return Err(mlua::Error::RuntimeError("exceeded time limit".into()));
                }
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

/// MAX(SCR_VM_I_COUNT, 1000), as lua_scripts::reset_loop_overtime arms the hook.
fn vm_limit(st: &HostState) -> u32 {
    st.param("SCR_VM_I_COUNT")
        .map_or(DEFAULT_VM_INSTRUCTIONS, |v| {
            // AP_Int32: a NaN or out-of-range float saturates as the cast does.
            (v as i64).clamp(i64::from(MIN_VM_INSTRUCTIONS), i64::from(i32::MAX)) as u32
        })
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
