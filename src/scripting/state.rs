//! What the ArduPilot API stand-in exposes to its owner: plain data, no Lua. The embedded
//! simulator reads the mixer, offsets and servo overrides from here; tests read the rest.

use crate::model::{FactorTable, MotorFactors};
use std::collections::{BTreeMap, BTreeSet, HashSet, VecDeque};

/// AP_MOTORS_MAX_NUM_MOTORS on current firmware: the length of `motor_factor_table()` arrays.
pub const AP_MAX_MOTORS: usize = 32;
/// `mavlink:init` caps both its arguments at 25 (AP_Scripting bindings).
pub const MAVLINK_CAP: u32 = 25;
/// MAVLINK_COMM_NUM_BUFFERS: `mavlink:send_chan` accepts channels 0..7.
pub const MAVLINK_COMM_NUM_BUFFERS: u8 = 8;
/// GCS_MAVLINK::txspace never reports more than this (SITL's UART buffers hold 16384 bytes).
pub const MAVLINK_TX_SPACE: usize = 8192;
/// MAVLINK_NUM_NON_PAYLOAD_BYTES: a MAVLink 2 frame's header and checksum (unsigned).
pub const MAVLINK_FRAME_OVERHEAD: usize = 12;
/// `poscontrol:set_posvelaccel_offset` offsets lapse this long after the last call.
pub const OFFSET_TIMEOUT_MS: u64 = 3000;

#[derive(Clone, Debug, PartialEq)]
pub struct GcsText {
    pub time_ms: u64,
    pub severity: u8,
    pub text: String,
}

/// One `gcs:send_named_float`: a NAMED_VALUE_FLOAT to every GCS link.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedFloat {
    pub time_ms: u64,
    /// As the GCS receives it: MAVLink's 10 characters, the rest cut off.
    pub name: String,
    pub value: f32,
}

/// A value in a dataflash record, as `logger:write` packed it for its format character.
#[derive(Clone, Debug, PartialEq)]
pub enum LogValue {
    Int(i64),
    Float(f32),
    Text(String),
}

/// One `logger:write` record. `labels` and `format` are the script's, without the `TimeUS`/`Q`
/// ArduPilot puts in front; the timestamp is `time_ms`.
#[derive(Clone, Debug, PartialEq)]
pub struct LogRecord {
    pub time_ms: u64,
    pub name: String,
    pub labels: String,
    pub format: String,
    pub values: Vec<LogValue>,
}

impl LogRecord {
    /// The value under `label`.
    pub fn get(&self, label: &str) -> Option<&LogValue> {
        self.labels
            .split(',')
            .position(|l| l == label)
            .and_then(|i| self.values.get(i))
    }

    pub fn float(&self, label: &str) -> Option<f64> {
        match self.get(label)? {
            LogValue::Int(i) => Some(*i as f64),
            LogValue::Float(f) => Some(f64::from(*f)),
            LogValue::Text(_) => None,
        }
    }
}

/// `Motors_dynamic` as ArduPilot's AP_MotorsMatrix_Scripting_Dynamic keeps it.
#[derive(Clone, Debug, Default)]
pub struct MotorsState {
    /// (motor number 0-based, testing order) in the order added.
    pub added: Vec<(u8, u8)>,
    pub initialized: bool,
    /// AP_MotorsMatrix_Scripting_Dynamic::had_table: `load_factors` was called at least once,
    /// which `init` requires.
    pub had_table: bool,
    pub factors: [[f32; 4]; AP_MAX_MOTORS], // throttle, roll, pitch, yaw
    pub loads: u64,
    /// When `Some`, every distinct table loaded (as f32 bit patterns of the added motors).
    pub distinct_loads: Option<HashSet<Vec<u32>>>,
}

impl MotorsState {
    /// The loaded factors of motors 1..=n, where n is the number added; `None` before init.
    pub fn table(&self) -> Option<FactorTable> {
        if !self.initialized {
            return None;
        }
        let n = self.added.len().min(crate::model::MAX_MOTORS);
        let mut rows = [MotorFactors::default(); crate::model::MAX_MOTORS];
        for (i, row) in rows.iter_mut().enumerate().take(n) {
            let [throttle, roll, pitch, yaw] = self.factors[i];
            *row = MotorFactors {
                throttle,
                roll,
                pitch,
                yaw,
            };
        }
        FactorTable::new(&rows[..n])
    }

    pub(crate) fn record_load(&mut self) {
        self.loads += 1;
        let n = self.added.len();
        if let Some(set) = self.distinct_loads.as_mut() {
            let bits = self.factors[..n]
                .iter()
                .flat_map(|r| r.iter().map(|v| v.to_bits()))
                .collect();
            set.insert(bits);
        }
    }
}

/// The last `set_posvelaccel_offset` call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffsetState {
    pub pos_ned_m: [f32; 3],
    pub vel_ned_ms: [f32; 3],
    pub accel_ned_mss: [f32; 3],
    pub set_ms: u64,
}

impl OffsetState {
    /// The offset target as AC_PosControl holds it `now_ms`: advanced as a trajectory since the
    /// call (velocity += accel·t, position += velocity·t + ½·accel·t², which is what
    /// `update_offsets_NE/U` do step by step), and zero once [`OFFSET_TIMEOUT_MS`] passed.
    /// Returns (position m, velocity m/s, acceleration m/s²), NED. The jerk-limited shaping of
    /// the applied offset towards this target is the position controller's, not modelled here.
    pub fn target_at(&self, now_ms: u64) -> ([f32; 3], [f32; 3], [f32; 3]) {
        let dt_ms = now_ms.saturating_sub(self.set_ms);
        if dt_ms >= OFFSET_TIMEOUT_MS {
            return ([0.0; 3], [0.0; 3], [0.0; 3]);
        }
        let t = dt_ms as f32 / 1000.0;
        let mut pos = [0.0; 3];
        let mut vel = [0.0; 3];
        for k in 0..3 {
            let (p, v, a) = (self.pos_ned_m[k], self.vel_ned_ms[k], self.accel_ned_mss[k]);
            vel[k] = v + a * t;
            pos[k] = p + v * t + 0.5 * a * t * t;
        }
        (pos, vel, self.accel_ned_mss)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServoOverride {
    pub pwm: u16,
    pub until_ms: u64,
}

/// A scripting serial port (SERIALn_PROTOCOL 28) as `serial:find_serial` hands it out.
#[derive(Clone, Debug)]
pub struct SerialPort {
    pub rx: VecDeque<u8>,
    pub rx_capacity: usize,
    pub rx_dropped: u64,
    pub tx: Vec<u8>,
    /// Bytes the port's TX buffer holds (`serial_take` empties it); `None`: unbounded. A
    /// UART nobody reads fills up, and `writestring` then takes only what fits.
    pub tx_capacity: Option<usize>,
    pub baud: Option<u32>,
}

impl SerialPort {
    pub fn new(rx_capacity: usize) -> SerialPort {
        SerialPort {
            rx: VecDeque::with_capacity(rx_capacity),
            rx_capacity,
            rx_dropped: 0,
            tx: Vec::new(),
            tx_capacity: None,
            baud: None,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MavlinkSent {
    pub chan: u8,
    pub msgid: u32,
    pub payload: Vec<u8>,
}

#[derive(Clone, Debug)]
pub struct MavlinkState {
    /// (queue_size, num_rx_msgid) from the first `mavlink:init`, in its argument order.
    pub init: Option<(u32, u32)>,
    pub rx_ids: Vec<u32>,
    /// (mavlink_message_t bytes, channel, receive time ms).
    pub queue: VecDeque<(Vec<u8>, u8, u32)>,
    pub dropped: u64,
    pub sent: Vec<MavlinkSent>,
    /// gcs().num_gcs(): `send_chan` on a channel at or above this returns nothing.
    pub channels: u8,
    /// Bytes each channel's TX buffer can hold; `send_chan` needs room for a whole frame.
    pub tx_capacity: usize,
    /// Bytes queued per channel and not yet taken by the link ([`super::ScriptHost::mavlink_take`]).
    pub tx_queued: [usize; MAVLINK_COMM_NUM_BUFFERS as usize],
    /// `send_chan` calls that returned false for want of TX space.
    pub tx_full: u64,
}

impl Default for MavlinkState {
    fn default() -> MavlinkState {
        MavlinkState {
            init: None,
            rx_ids: Vec::new(),
            queue: VecDeque::new(),
            dropped: 0,
            sent: Vec::new(),
            channels: MAVLINK_COMM_NUM_BUFFERS,
            tx_capacity: MAVLINK_TX_SPACE,
            tx_queued: [0; MAVLINK_COMM_NUM_BUFFERS as usize],
            tx_full: 0,
        }
    }
}

/// Everything the stand-in holds. One owner: the [`super::ScriptHost`].
#[derive(Clone, Debug, Default)]
pub struct HostState {
    pub now_ms: u64,
    /// Parameters, as ArduPilot stores them (float).
    pub params: BTreeMap<String, f32>,
    /// Script parameter tables: key → (prefix, size).
    pub param_tables: BTreeMap<u32, (String, u32)>,
    /// Parameters whose value came from a defaults file and nothing else since.
    pub from_defaults_file: BTreeSet<String>,
    /// Defaults-file lines dropped because they name a script parameter: name → value.
    pub ignored_defaults: BTreeMap<String, f32>,
    pub gcs: Vec<GcsText>,
    pub named_floats: Vec<NamedFloat>,
    /// The dataflash log.
    pub log: Vec<LogRecord>,
    pub armed: bool,
    pub motors: MotorsState,
    pub offset: Option<OffsetState>,
    /// Servo channel (0-based) → forced output.
    pub overrides: BTreeMap<u8, ServoOverride>,
    /// `find_serial` instance → port.
    pub serial: BTreeMap<u8, SerialPort>,
    pub mavlink: MavlinkState,
    /// Aux function number → cached switch position (0 low, 1 middle, 2 high).
    pub aux: BTreeMap<u16, u8>,
}

impl HostState {
    pub fn param(&self, name: &str) -> Option<f32> {
        self.params.get(name).copied()
    }

    /// A value that sticks: PARAM_SET, a script's set, or one stored in eeprom before boot.
    pub fn set_stored_param(&mut self, name: &str, value: f32) {
        self.from_defaults_file.remove(name);
        self.params.insert(name.to_string(), value);
    }

    /// A defaults-file line. Held like any parameter until a script claims its prefix with
    /// `param:add_table`, which drops it (see [`HostState::claim_prefix`]): on the firmware a
    /// script parameter does not exist when the defaults files are read.
    pub fn set_default_param(&mut self, name: &str, value: f32) {
        let claimed = self
            .param_tables
            .values()
            .any(|(prefix, _)| name.starts_with(prefix.as_str()));
        if claimed && !self.params.contains_key(name) {
            self.ignored_defaults.insert(name.to_string(), value);
            return;
        }
        self.params.insert(name.to_string(), value);
        self.from_defaults_file.insert(name.to_string());
    }

    /// A script registered `prefix`: every defaults-file value under it is one the firmware
    /// would have ignored, so it goes, and is recorded.
    pub(crate) fn claim_prefix(&mut self, prefix: &str) {
        let names: Vec<String> = self
            .from_defaults_file
            .iter()
            .filter(|n| n.starts_with(prefix))
            .cloned()
            .collect();
        for n in names {
            self.from_defaults_file.remove(&n);
            if let Some(v) = self.params.remove(&n) {
                self.ignored_defaults.insert(n, v);
            }
        }
    }

    /// The NED acceleration offset the position controller applies now: zero once
    /// [`OFFSET_TIMEOUT_MS`] passed since the last call, as ArduCopter does.
    pub fn accel_offset_ned_mss(&self) -> [f32; 3] {
        match self.offset {
            Some(o) if self.now_ms.saturating_sub(o.set_ms) < OFFSET_TIMEOUT_MS => o.accel_ned_mss,
            _ => [0.0; 3],
        }
    }

    /// Servo overrides still in force now: channel (0-based) → PWM.
    pub fn active_overrides(&self) -> impl Iterator<Item = (u8, u16)> + '_ {
        self.overrides
            .iter()
            .filter(|(_, o)| o.until_ms > self.now_ms)
            .map(|(c, o)| (*c, o.pwm))
    }

    /// Records of log message `name`.
    pub fn log_of<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a LogRecord> + 'a {
        self.log.iter().filter(move |r| r.name == name)
    }

    /// (time, value) of every NAMED_VALUE_FLOAT called `name`.
    pub fn named_float_series(&self, name: &str) -> Vec<(u64, f32)> {
        self.named_floats
            .iter()
            .filter(|n| n.name == name)
            .map(|n| (n.time_ms, n.value))
            .collect()
    }

    /// Texts containing `needle`.
    pub fn texts_with(&self, needle: &str) -> Vec<&GcsText> {
        self.gcs
            .iter()
            .filter(|t| t.text.contains(needle))
            .collect()
    }
}
