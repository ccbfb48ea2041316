--[[
nfft_mixer.lua: the NFFT companion's mixer and feed-forward channel (see nfft_mixer.md).

Sets up the dynamic scripting matrix (FRAME_CLASS 17) with the nominal factors of the
configured frame, then receives framed messages from the companion over a scripting serial
port and/or MAVLink TUNNEL (from the companion's system and component ids only, NFFT_CSYS and
NFFT_CCMP), validates them, applies mixer tables with
Motors_dynamic:load_factors and feed-forward with poscontrol:set_posvelaccel_offset, and acks
every frame. A watchdog reverts to the nominal mixer when no valid frame arrives in time.

The frame protocol is docs/channel.md; Rust's src/channel is the other end and the two are
checked byte for byte against tests/data/channel_vectors.lua.

Lua 5.3 on ArduPilot uses 32-bit integers and floats: every integer here stays within 32 bits,
so the same bits come out on a 32- or 64-bit VM (tests/lua32 runs the former, cargo the latter).

Instruction budget: AP_Scripting gives every run of a script (the load below, and each
callback) SCR_VM_I_COUNT VM instructions, 10,000 by default. Past that the script is removed
outright: the error cannot be caught by pcall, so the watchdog and the "internal error" guard
would be gone with it. Everything below is therefore sized to stay far inside the default: the
load does no loops it can avoid, and each loop checks at most LIMIT.frames frames and
LIMIT.crc_bytes CRC bytes, shared by both transports; the rest waits for the next loop.
--]]

local MAV_SEVERITY = {EMERGENCY=0, ALERT=1, CRITICAL=2, ERROR=3, WARNING=4, NOTICE=5, INFO=6, DEBUG=7}

local byte, sub, find, pack, unpack = string.byte, string.sub, string.find, string.pack, string.unpack

-- The handles are the only names the parameter set-up leaves behind (ArduPilot's Lua allows
-- 100 local variables in a chunk, and this one is close).
local NFFT_ENABLE, NFFT_TIMEOUT, NFFT_PORT, NFFT_TRANSPORT, NFFT_FRAME, NFFT_BAUD, NFFT_FF_MAX, NFFT_DEBUG
local NFFT_CSYS, NFFT_CCMP, NFFT_GCS_HZ
do
    local PARAM_TABLE_KEY = 78
    local PARAM_TABLE_PREFIX = "NFFT_"
    assert(param:add_table(PARAM_TABLE_KEY, PARAM_TABLE_PREFIX, 11), "NFFT: could not add param table")

    local function bind_add_param(name, idx, default_value)
        assert(param:add_param(PARAM_TABLE_KEY, idx, name, default_value), string.format("NFFT: could not add param %s", name))
        return Parameter(PARAM_TABLE_PREFIX .. name)
    end

    -- The defaults are what a fresh flight controller runs with: a script's parameters do not exist
    -- yet when ArduPilot reads a defaults file, so a .parm line for them is ignored on first boot.
    --[[
      // @Param: NFFT_ENABLE
      // @DisplayName: NFFT channel enable
      // @Description: 1 accepts mixer and feed-forward frames from the companion; 0 flies the nominal mixer only
      // @Values: 0:Disabled,1:Enabled
      // @User: Standard
    --]]
    NFFT_ENABLE = bind_add_param("ENABLE", 1, 1)
    --[[
      // @Param: NFFT_TIMEOUT
      // @DisplayName: NFFT link watchdog timeout
      // @Description: with no valid frame for this long, revert to the nominal mixer and clear feed-forward
      // @Units: s
      // @Range: 0.1 5
      // @User: Standard
    --]]
    NFFT_TIMEOUT = bind_add_param("TIMEOUT", 2, 0.4)
    --[[
      // @Param: NFFT_PORT
      // @DisplayName: NFFT scripting serial port
      // @Description: which SERIALn_PROTOCOL=28 port to use, counted from 0 in serial order
      // @Range: 0 9
      // @User: Standard
    --]]
    NFFT_PORT = bind_add_param("PORT", 3, 0)
    --[[
      // @Param: NFFT_TRANSPORT
      // @DisplayName: NFFT transport
      // @Description: where frames arrive. With 2 a missing scripting serial port is not an error: TUNNEL alone is used
      // @Values: 0:Scripting serial port,1:MAVLink TUNNEL,2:Both
      // @User: Standard
    --]]
    NFFT_TRANSPORT = bind_add_param("TRANSPORT", 4, 2)
    --[[
      // @Param: NFFT_FRAME
      // @DisplayName: NFFT nominal frame
      // @Description: the motor layout whose ArduPilot factors are the nominal mixer
      // @Values: 0:Octa plus,1:Octa X,2:Quad X,3:Hexa X
      // @User: Standard
    --]]
    NFFT_FRAME = bind_add_param("FRAME", 5, 0)
    --[[
      // @Param: NFFT_BAUD
      // @DisplayName: NFFT serial baud rate
      // @Description: baud rate of the scripting serial port
      // @User: Standard
    --]]
    NFFT_BAUD = bind_add_param("BAUD", 6, 115200)
    --[[
      // @Param: NFFT_FF_MAX
      // @DisplayName: NFFT feed-forward limit
      // @Description: largest accepted feed-forward acceleration on any NED axis
      // @Units: m/s/s
      // @Range: 0 10
      // @User: Standard
    --]]
    NFFT_FF_MAX = bind_add_param("FF_MAX", 7, 5.0)
    --[[
      // @Param: NFFT_DEBUG
      // @DisplayName: NFFT debug messages
      // @Description: 1 reports every rejected frame, and replies deferred or lost to a full TX buffer, on the GCS
      // @Values: 0:Off,1:On
      // @User: Advanced
    --]]
    NFFT_DEBUG = bind_add_param("DEBUG", 8, 0)
    -- Anything on the vehicle's MAVLink network can send a TUNNEL message, and the autopilot
    -- routes it here: only the companion's ids may load a mixer. This is no defence against a
    -- sender that lies about its ids; MAVLink signing on every link others can reach is
    -- (docs/channel.md, "Who may send").
    --[[
      // @Param: NFFT_CSYS
      // @DisplayName: NFFT companion system id
      // @Description: TUNNEL frames only from this system id; 0 is the autopilot's own MAV_SYSID
      // @Range: 0 255
      // @User: Advanced
    --]]
    NFFT_CSYS = bind_add_param("CSYS", 9, 0)
    --[[
      // @Param: NFFT_CCMP
      // @DisplayName: NFFT companion component id
      // @Description: TUNNEL frames only from this component id (191: onboard computer); 1 is never accepted
      // @Range: 2 255
      // @User: Advanced
    --]]
    NFFT_CCMP = bind_add_param("CCMP", 10, 191)
    -- Each publication is one NAMED_VALUE_FLOAT per motor and one for the state, 30 bytes
    -- each on every GCS link: 2 Hz on an octa is 540 bytes/s, a tenth of a 57600-baud radio.
    --[[
      // @Param: NFFT_GCS_HZ
      // @DisplayName: NFFT ground-station rate
      // @Description: NAMED_VALUE_FLOAT rate of motor effectiveness NFE1..NFEn and mixer state NFST; 0: none
      // @Units: Hz
      // @Range: 0 10
      // @User: Standard
    --]]
    NFFT_GCS_HZ = bind_add_param("GCS_HZ", 11, 2)
end

-- Protocol constants (docs/channel.md).
local MARKER = 0xFA
local VERSION = 1
local HEADER_LEN = 5
local CRC_LEN = 4
local MAX_PAYLOAD = 119
-- Kinds and flags sit in one table: ArduPilot's Lua allows only 100 locals in a chunk.
local K = {MIXER=0x01, FF=0x02, INJECT=0x03, HEARTBEAT=0x04, REVERT=0x05, ETA=0x06, ACK=0x81, HEALTH=0x82,
           FULL=0x01, WITH_FF=0x02}
local MAX_FACTOR = 4.0
local S = {APPLIED=0, BAD_VERSION=1, UNKNOWN_TYPE=2, BAD_LENGTH=3, STALE_SEQ=4, NOT_FINITE=5,
           OUT_OF_BOUNDS=6, MOTOR_COUNT=7, BASE_MISMATCH=8, DISABLED=9, APPLY_FAILED=10, BUSY=11}
-- Why a mixer was refused, as the pilot reads it (docs/channel.md, status table).
local REFUSAL = {[1] = "bad version", [3] = "bad length", [5] = "not finite", [6] = "out of bounds",
                 [7] = "motor count", [9] = "disabled", [10] = "apply failed"}
local TUNNEL_MSGID = 385
local TUNNEL_PAYLOAD_TYPE = 0
local TUNNEL_PAD = string.rep("\0", 128)
local LOOP_MS = 10
local HEALTH_MS = 1000
-- Offsets lapse 3 s after the last set_posvelaccel_offset call, but that is not why this is
-- every loop: AC_PosControl::update_offsets_NE/U treat the offset *target* as a trajectory and
-- advance it each step (velocity += accel·dt, position += velocity·dt), so a held acceleration
-- drags the position offset away quadratically until the next call resets it to (0, 0, a).
-- Re-issuing it every 10 ms keeps that drift below a millimetre for |a| <= 5 m/s².
local FF_REFRESH_MS = LOOP_MS
-- How much one loop may do (one table, for the 100-locals limit).
local LIMIT = {
    -- Bytes read from the UART per loop; the rest waits in the UART's own buffer.
    rx_buffer = 256,
    -- The per-loop allowance, shared by the serial and TUNNEL paths (measured with an exact
    -- count hook; tests/lua_mixer.rs, tests/lua32 and tests/py/sitl_budget.py hold the peak to
    -- it). A frame that passes its CRC costs up to ~1,500 instructions to apply and ack (a full
    -- table with feed-forward), a CRC'd byte ~4.5. Two frames and 256 bytes a loop are 200
    -- frames/s, four times what the companion sends (one per 20 ms): a backlog drains in a few
    -- loops.
    frames = 2,
    crc_bytes = 256,
    -- Marker hunts in garbage (~36 instructions each: a false start, a length above 119).
    scan_steps = 32,
    -- mavlink:receive_chan pops per loop; a foreign TUNNEL message costs ~40 instructions.
    pops = 8,
    -- ArduPilot's deepest receive queue (lua_mavlink_init caps it at 25). At 100 loops/s the
    -- script drains it far faster than the companion fills it; the depth absorbs a burst that
    -- arrives while the loop is held up, and holds what the allowance defers.
    mavlink_queue = 25,
    -- Replies that mavlink:send_chan refused (TX buffer full) are retried every loop, for as
    -- long as the companion still waits for them (it gives an ack up after 150 ms,
    -- docs/channel.md), and at most this many at once; beyond either bound they are lost.
    tx_queue = 8,
    tx_retry_ms = 150,
    -- Reply bytes the UART has not taken yet (writestring returns what it wrote).
    serial_tx = 256,
    inject_ack_ms = 200,
}

-- Rows are never modified once built, so tables can share them (a patch keeps the rows it does
-- not carry) instead of copying.
local function nominal_rows(frame)
    -- ArduPilot's frame definitions (libraries/AP_Motors/AP_MotorsMatrix.cpp): angle in degrees,
    -- yaw factor (+1 CCW, -1 CW), testing order. Factors are derived as AP_MotorsMatrix::add_motor
    -- and normalise_rpy_factors do, so FRAME_CLASS 17 flies exactly like the built-in frame.
    local FRAMES = {
        [0] = { {0,-1,1}, {180,-1,5}, {45,1,2}, {135,1,4}, {-45,1,8}, {-135,1,6}, {-90,-1,7}, {90,-1,3} },
        [1] = { {22.5,-1,1}, {-157.5,-1,5}, {67.5,1,2}, {157.5,1,4}, {-22.5,1,8}, {-112.5,1,6}, {-67.5,-1,7}, {112.5,-1,3} },
        [2] = { {45,1,1}, {-135,1,3}, {-45,-1,4}, {135,-1,2} },
        [3] = { {90,-1,1}, {-90,1,2}, {-30,-1,3}, {150,1,4}, {30,1,5}, {-150,-1,6} },
    }
    local def = FRAMES[frame]
    if not def then
        return nil
    end
    local rows = {}
    local roll_max, pitch_max, yaw_max = 0, 0, 0
    for i, m in ipairs(def) do
        local a = math.rad(m[1])
        local r = {t = 1.0, r = math.cos(a + math.pi / 2), p = math.cos(a), y = m[2], order = m[3]}
        rows[i] = r
        roll_max = math.max(roll_max, math.abs(r.r))
        pitch_max = math.max(pitch_max, math.abs(r.p))
        yaw_max = math.max(yaw_max, math.abs(r.y))
    end
    for _, r in ipairs(rows) do
        if roll_max > 0 then r.r = 0.5 * r.r / roll_max end
        if pitch_max > 0 then r.p = 0.5 * r.p / pitch_max end
        if yaw_max > 0 then r.y = 0.5 * r.y / yaw_max end
    end
    return rows
end

-- CRC-32/ISO-HDLC (reflected 0xEDB88320), byte-wise table. A literal: computing it at load
-- takes ~15,700 instructions, more than the whole default budget; listing it takes ~260.
-- Entries above 0x7FFFFFFF wrap to negative on a 32-bit VM with the same bits, and every step
-- below keeps a 64-bit VM's value within 32 bits (>> is logical, the table holds 32-bit values),
-- so no masks are needed and both VMs produce the same bits.
local CRC_TABLE = { [0] =
    0x00000000, 0x77073096, 0xEE0E612C, 0x990951BA, 0x076DC419, 0x706AF48F, 0xE963A535, 0x9E6495A3,
    0x0EDB8832, 0x79DCB8A4, 0xE0D5E91E, 0x97D2D988, 0x09B64C2B, 0x7EB17CBD, 0xE7B82D07, 0x90BF1D91,
    0x1DB71064, 0x6AB020F2, 0xF3B97148, 0x84BE41DE, 0x1ADAD47D, 0x6DDDE4EB, 0xF4D4B551, 0x83D385C7,
    0x136C9856, 0x646BA8C0, 0xFD62F97A, 0x8A65C9EC, 0x14015C4F, 0x63066CD9, 0xFA0F3D63, 0x8D080DF5,
    0x3B6E20C8, 0x4C69105E, 0xD56041E4, 0xA2677172, 0x3C03E4D1, 0x4B04D447, 0xD20D85FD, 0xA50AB56B,
    0x35B5A8FA, 0x42B2986C, 0xDBBBC9D6, 0xACBCF940, 0x32D86CE3, 0x45DF5C75, 0xDCD60DCF, 0xABD13D59,
    0x26D930AC, 0x51DE003A, 0xC8D75180, 0xBFD06116, 0x21B4F4B5, 0x56B3C423, 0xCFBA9599, 0xB8BDA50F,
    0x2802B89E, 0x5F058808, 0xC60CD9B2, 0xB10BE924, 0x2F6F7C87, 0x58684C11, 0xC1611DAB, 0xB6662D3D,
    0x76DC4190, 0x01DB7106, 0x98D220BC, 0xEFD5102A, 0x71B18589, 0x06B6B51F, 0x9FBFE4A5, 0xE8B8D433,
    0x7807C9A2, 0x0F00F934, 0x9609A88E, 0xE10E9818, 0x7F6A0DBB, 0x086D3D2D, 0x91646C97, 0xE6635C01,
    0x6B6B51F4, 0x1C6C6162, 0x856530D8, 0xF262004E, 0x6C0695ED, 0x1B01A57B, 0x8208F4C1, 0xF50FC457,
    0x65B0D9C6, 0x12B7E950, 0x8BBEB8EA, 0xFCB9887C, 0x62DD1DDF, 0x15DA2D49, 0x8CD37CF3, 0xFBD44C65,
    0x4DB26158, 0x3AB551CE, 0xA3BC0074, 0xD4BB30E2, 0x4ADFA541, 0x3DD895D7, 0xA4D1C46D, 0xD3D6F4FB,
    0x4369E96A, 0x346ED9FC, 0xAD678846, 0xDA60B8D0, 0x44042D73, 0x33031DE5, 0xAA0A4C5F, 0xDD0D7CC9,
    0x5005713C, 0x270241AA, 0xBE0B1010, 0xC90C2086, 0x5768B525, 0x206F85B3, 0xB966D409, 0xCE61E49F,
    0x5EDEF90E, 0x29D9C998, 0xB0D09822, 0xC7D7A8B4, 0x59B33D17, 0x2EB40D81, 0xB7BD5C3B, 0xC0BA6CAD,
    0xEDB88320, 0x9ABFB3B6, 0x03B6E20C, 0x74B1D29A, 0xEAD54739, 0x9DD277AF, 0x04DB2615, 0x73DC1683,
    0xE3630B12, 0x94643B84, 0x0D6D6A3E, 0x7A6A5AA8, 0xE40ECF0B, 0x9309FF9D, 0x0A00AE27, 0x7D079EB1,
    0xF00F9344, 0x8708A3D2, 0x1E01F268, 0x6906C2FE, 0xF762575D, 0x806567CB, 0x196C3671, 0x6E6B06E7,
    0xFED41B76, 0x89D32BE0, 0x10DA7A5A, 0x67DD4ACC, 0xF9B9DF6F, 0x8EBEEFF9, 0x17B7BE43, 0x60B08ED5,
    0xD6D6A3E8, 0xA1D1937E, 0x38D8C2C4, 0x4FDFF252, 0xD1BB67F1, 0xA6BC5767, 0x3FB506DD, 0x48B2364B,
    0xD80D2BDA, 0xAF0A1B4C, 0x36034AF6, 0x41047A60, 0xDF60EFC3, 0xA867DF55, 0x316E8EEF, 0x4669BE79,
    0xCB61B38C, 0xBC66831A, 0x256FD2A0, 0x5268E236, 0xCC0C7795, 0xBB0B4703, 0x220216B9, 0x5505262F,
    0xC5BA3BBE, 0xB2BD0B28, 0x2BB45A92, 0x5CB36A04, 0xC2D7FFA7, 0xB5D0CF31, 0x2CD99E8B, 0x5BDEAE1D,
    0x9B64C2B0, 0xEC63F226, 0x756AA39C, 0x026D930A, 0x9C0906A9, 0xEB0E363F, 0x72076785, 0x05005713,
    0x95BF4A82, 0xE2B87A14, 0x7BB12BAE, 0x0CB61B38, 0x92D28E9B, 0xE5D5BE0D, 0x7CDCEFB7, 0x0BDBDF21,
    0x86D3D2D4, 0xF1D4E242, 0x68DDB3F8, 0x1FDA836E, 0x81BE16CD, 0xF6B9265B, 0x6FB077E1, 0x18B74777,
    0x88085AE6, 0xFF0F6A70, 0x66063BCA, 0x11010B5C, 0x8F659EFF, 0xF862AE69, 0x616BFFD3, 0x166CCF45,
    0xA00AE278, 0xD70DD2EE, 0x4E048354, 0x3903B3C2, 0xA7672661, 0xD06016F7, 0x4969474D, 0x3E6E77DB,
    0xAED16A4A, 0xD9D65ADC, 0x40DF0B66, 0x37D83BF0, 0xA9BCAE53, 0xDEBB9EC5, 0x47B2CF7F, 0x30B5FFE9,
    0xBDBDF21C, 0xCABAC28A, 0x53B39330, 0x24B4A3A6, 0xBAD03605, 0xCDD70693, 0x54DE5729, 0x23D967BF,
    0xB3667A2E, 0xC4614AB8, 0x5D681B02, 0x2A6F2B94, 0xB40BBE37, 0xC30C8EA1, 0x5A05DF1B, 0x2D02EF8D,
}

-- CRC over s[i..j]. Words of 4 bytes are fetched 4 at a time (one C call for 16 bytes), which
-- brings the cost to ~4.5 instructions a byte against ~12 for one string.byte call per byte.
local function crc32(s, i, j)
    local T = CRC_TABLE
    local c = 0xFFFFFFFF
    local k = i
    while k + 15 <= j do
        local a, b, d, e = unpack("<I4I4I4I4", s, k)
        c = c ~ a
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = c ~ b
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = c ~ d
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = c ~ e
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        k = k + 16
    end
    while k + 3 <= j do
        c = c ~ unpack("<I4", s, k)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        c = T[c & 0xFF] ~ (c >> 8)
        k = k + 4
    end
    for m = k, j do
        c = T[(c ~ byte(s, m)) & 0xFF] ~ (c >> 8)
    end
    return c ~ 0xFFFFFFFF
end

local function encode_frame(kind, seq, payload)
    local body = pack("<BBBB", VERSION, kind, seq, #payload) .. payload
    return "\250" .. body .. pack("<I4", crc32(body, 1, #body))
end

-- state
local nominal = nominal_rows(math.floor(NFFT_FRAME:get()))
if not nominal then
    gcs:send_text(MAV_SEVERITY.CRITICAL,
        string.format("NFFT: NFFT_FRAME %s unknown, using octa plus", tostring(NFFT_FRAME:get())))
    nominal = nominal_rows(0)
end
local n_motors = #nominal
local all_motors = (1 << n_motors) - 1
local current = nominal     -- rows as applied (shared, never modified)
local current_seq = nil     -- seq of the mixer frame that installed `current`; nil = nominal
local ff = nil              -- {x, y, z} NED m/s² while active
local last_ff_set_ms = 0
local last_valid_ms = nil
local last_seq = nil
local link_warned = false
-- refused: TUNNEL frames from anyone but the companion (never parsed, never answered).
local counts = {good = 0, bad = 0, rejected = 0, trips = 0, last_reject = 0, refused = 0}
local last_health_ms = 0
local rx_buf = ""
local port = nil
local serial_tx = ""        -- reply bytes the UART has not taken yet
local tunnel_enabled = false
local tunnel_peer = nil     -- {chan, sysid, compid} of the last companion heard on TUNNEL
local tunnel_held = nil     -- {frame, chan, sysid, compid}: popped, waiting for budget
local tx_queue = {}         -- {chan, message, first_try_ms}: TUNNEL replies send_chan refused
-- serial_heard: a valid frame came in on the serial port, so someone reads its replies.
-- refusal_warned, refused_reported: what the GCS has been told of counts.refused.
-- What the pilot is told (announce, publish, log_state below):
--   mode: 0 nominal mixer, 1 the companion's mixer, 2 nominal after the watchdog or an error.
--   eta: η̂ per motor as the companion last sent it (-1 until it does; always 8 or more
--   entries, for the log's fixed layout); eta_mask: motors below 1 in it, dead_mask: at 0.
--   told: eta_mask << 16 | dead_mask last announced (dead bits dropped as motors come back),
--   -1 for none since the mixer changed;
--   due: when to announce a mixer whose η̂ has not arrived. nfe: NAMED_VALUE_FLOAT names.
--   refused_status, refused_ms: the last mixer refusal announced.
local tx = {deferred = 0, lost = 0, reported = 0, warned = false, serial_heard = false,
            refusal_warned = false, refused_reported = 0,
            mode = 0, eta = {-1, -1, -1, -1, -1, -1, -1, -1}, eta_mask = 0, dead_mask = 0,
            told = -1, due = nil, nfe = {}, published_ms = nil, refused_status = nil, refused_ms = 0}
for i = 1, n_motors do
    tx.nfe[i] = "NFE" .. i
    tx.eta[i] = -1
end
local pending_inject = nil  -- {seq, id, sent_ms}
local serial_first = true
local frames_left, crc_left, steps_left = 0, 0, 0
local zero = Vector3f()

local function load_rows(rows)
    local f = motor_factor_table()
    for i = 1, n_motors do
        local r = rows[i]
        f:throttle(i - 1, r.t)
        f:roll(i - 1, r.r)
        f:pitch(i - 1, r.p)
        f:yaw(i - 1, r.y)
    end
    Motors_dynamic:load_factors(f)
end

local function set_offset(v)
    local a = Vector3f()
    a:x(v[1])
    a:y(v[2])
    a:z(v[3])
    return poscontrol:set_posvelaccel_offset(zero, zero, a)
end

local function clear_offset()
    poscontrol:set_posvelaccel_offset(zero, zero, zero)
end

-- Dynamic matrix setup: motors, nominal factors, then init (Motor_mixer_dynamic_setup.lua).
-- It must happen in this first run: until Motors_dynamic:init succeeds the vehicle cannot arm.
for i, r in ipairs(nominal) do
    Motors_dynamic:add_motor(i - 1, r.order)
end
load_rows(nominal)
assert(Motors_dynamic:init(n_motors), "NFFT: Motors_dynamic:init failed")

-- One NFFT record in the dataflash log per mixer change and per new η̂: the state, the seq of
-- the mixer frame flown (0 for nominal) and η̂ of motors 1..8 as received (-1: none yet).
-- A fixed layout, as a log message's format may not change within a boot.
local function log_state()
    local e = tx.eta
    logger:write("NFFT", "St,Seq,E1,E2,E3,E4,E5,E6,E7,E8", "BBffffffff", tx.mode, current_seq or 0,
        e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8])
end

-- Tells the GCS which motors the companion's mixer is for, at CRITICAL (ArduPilot's severity
-- for a motor failure). The companion sends η̂ just after the mixer, so the mixer alone waits
-- for it (tx.due) and is announced without it only if it does not come.
local function announce()
    tx.due = nil
    tx.told = (tx.eta_mask << 16) | tx.dead_mask
    if tx.eta_mask == 0 then
        if tx.eta[1] < 0 then
            gcs:send_text(MAV_SEVERITY.CRITICAL, "NFFT: failure mixer on, no estimate")
        else
            gcs:send_text(MAV_SEVERITY.INFO, "NFFT: companion mixer on, all motors 1.00")
        end
        return
    end
    local text = "NFFT: failure mixer,"
    for i = 1, n_motors do
        if (tx.eta_mask >> (i - 1)) & 1 == 1 then
            if #text > 41 then
                -- STATUSTEXT holds 50: the rest are in NFEn and the log.
                text = text .. " +"
                break
            end
            text = text .. string.format(" M%d %.2f", i, tx.eta[i])
        end
    end
    gcs:send_text(MAV_SEVERITY.CRITICAL, text)
end

-- `reason` nil: said elsewhere, or nothing to say. A revert the companion asked for is
-- INFO; the watchdog's and the error guard's are WARNING (`warn`), and leave state 2.
local function revert_nominal(reason, warn)
    local was_custom = current_seq ~= nil or ff ~= nil
    load_rows(nominal)
    current = nominal
    current_seq = nil
    if ff ~= nil then
        clear_offset()
    end
    ff = nil
    tx.due = nil
    tx.told = -1
    if was_custom or tx.mode == 1 then
        tx.mode = warn and 2 or 0
        log_state()
    end
    if was_custom and reason then
        gcs:send_text(warn and MAV_SEVERITY.WARNING or MAV_SEVERITY.INFO, "NFFT: nominal mixer restored: " .. reason)
    end
end

-- η̂ of every motor, one byte each in 1/200 (docs/channel.md, "Estimate"). Flies nothing:
-- only what the pilot is told, and when, depends on it.
local function handle_estimate(p)
    if #p == 0 or #p > 12 then return S.BAD_LENGTH end
    if #p ~= n_motors then return S.MOTOR_COUNT end
    local e = {}
    local m, d = 0, 0
    for i = 1, n_motors do
        local r = byte(p, i)
        if r > 200 then return S.OUT_OF_BOUNDS end
        e[i] = r / 200
        if r < 200 then m = m | (1 << (i - 1)) end
        if r == 0 then d = d | (1 << (i - 1)) end
    end
    local changed = false
    for i = 1, n_motors do
        if e[i] ~= tx.eta[i] then
            changed = true
            tx.eta[i] = e[i]
        end
    end
    tx.eta_mask, tx.dead_mask = m, d
    if changed then log_state() end
    -- Again when the motors below 1 change or one more is dead; a dead motor coming back
    -- above 0 (a recovery, η̂ 0.03 on its way up) is not a new failure.
    local t = tx.told
    if tx.mode == 1 and (t < 0 or m ~= t >> 16 or d & ~t & 0xFFFF ~= 0) then
        announce()
    elseif t >= 0 then
        tx.told = (m << 16) | (d & t)
    end
    return S.APPLIED
end

-- NAMED_VALUE_FLOAT for graphs: NFEn is the η̂ the mixer in use was built for (1 on the
-- nominal one), NFST the state (tx.mode).
local function publish(now)
    local hz = NFFT_GCS_HZ:get()
    if hz <= 0 or (tx.published_ms and now - tx.published_ms < 1000 / hz) then return end
    tx.published_ms = now
    local custom = tx.mode == 1 and tx.eta[1] >= 0
    for i = 1, n_motors do
        gcs:send_named_float(tx.nfe[i], custom and tx.eta[i] or 1)
    end
    gcs:send_named_float("NFST", tx.mode)
end

local function lose_reply()
    tx.lost = tx.lost + 1
    if not tx.warned then
        -- Once, whatever NFFT_DEBUG says: a lost ack makes the companion resend or give up.
        tx.warned = true
        gcs:send_text(MAV_SEVERITY.WARNING, "NFFT: reply lost, TX buffer full")
    end
end

-- Sends what waits, oldest first, and stops at the first refusal so replies keep their order.
local function flush_tunnel(now)
    local m = tx_queue[1]
    while m do
        if now - m[3] > LIMIT.tx_retry_ms then
            table.remove(tx_queue, 1)
            lose_reply()
        elseif mavlink:send_chan(m[1], TUNNEL_MSGID, m[2]) then
            table.remove(tx_queue, 1)
        else
            return
        end
        m = tx_queue[1]
    end
end

local function flush_serial()
    local n = port:writestring(serial_tx)
    if n and n > 0 then
        serial_tx = sub(serial_tx, n + 1)
    end
end

local function send_frame(kind, seq, payload, now)
    local frame = encode_frame(kind, seq, payload)
    if port then
        if #serial_tx > LIMIT.serial_tx then
            -- Unread replies on a port no companion has spoken on (a TUNNEL-only setup with
            -- SERIALn_PROTOCOL 28 left open) are nobody's loss: dropped, not reported.
            if tx.serial_heard then
                lose_reply()
            else
                serial_tx = ""
            end
        else
            serial_tx = serial_tx .. frame
            flush_serial()
        end
    end
    if tunnel_enabled and tunnel_peer then
        local msg = pack("<HBBB", TUNNEL_PAYLOAD_TYPE, tunnel_peer[2] & 0xFF, tunnel_peer[3] & 0xFF, #frame)
            .. frame .. sub(TUNNEL_PAD, #frame + 1)
        -- send_chan gives false when the channel's TX buffer is full (nil for a channel that
        -- does not exist): keep the reply and retry, behind any older one still waiting.
        if tx_queue[1] or not mavlink:send_chan(tunnel_peer[1], TUNNEL_MSGID, msg) then
            if #tx_queue >= LIMIT.tx_queue then
                table.remove(tx_queue, 1)
                lose_reply()
            end
            tx_queue[#tx_queue + 1] = {tunnel_peer[1], msg, now}
            tx.deferred = tx.deferred + 1
        end
    end
end

local function ack(seq, kind, status, now)
    if status ~= S.APPLIED then
        counts.rejected = counts.rejected + 1
        counts.last_reject = status
        if NFFT_DEBUG:get() > 0 then
            gcs:send_text(MAV_SEVERITY.DEBUG, string.format("NFFT: frame %d type %d rejected (%d)", seq, kind, status))
        elseif kind == K.MIXER and status ~= S.BASE_MISMATCH and status ~= S.STALE_SEQ
            and (status ~= tx.refused_status or now - tx.refused_ms >= 5000) then
            -- A mixer the vehicle will not fly, once per reason and 5 s. A stale or
            -- mismatched patch is the sender's to resend whole, not the pilot's concern.
            tx.refused_status, tx.refused_ms = status, now
            gcs:send_text(MAV_SEVERITY.WARNING, string.format("NFFT: mixer %d refused: %s", seq,
                REFUSAL[status] or tostring(status)))
        end
    end
    send_frame(K.ACK, 0, pack("<BBB", seq, kind, status), now)
end

local function send_health(now)
    local state = (current_seq ~= nil or ff ~= nil) and 1 or 0
    send_frame(K.HEALTH, 0, pack("<HHHHBB", counts.good & 0xFFFF, counts.bad & 0xFFFF,
        counts.rejected & 0xFFFF, counts.trips & 0xFFFF, state, counts.last_reject), now)
    if NFFT_DEBUG:get() > 0 and tx.deferred + tx.lost ~= tx.reported then
        tx.reported = tx.deferred + tx.lost
        gcs:send_text(MAV_SEVERITY.DEBUG, string.format("NFFT: TX full: %d replies deferred, %d lost",
            tx.deferred, tx.lost))
    end
    if NFFT_DEBUG:get() > 0 and counts.refused ~= tx.refused_reported then
        tx.refused_reported = counts.refused
        gcs:send_text(MAV_SEVERITY.DEBUG, string.format("NFFT: %d TUNNEL frames refused", counts.refused))
    end
end

local function finite(x)
    return x == x and x ~= math.huge and x ~= -math.huge
end

local function read_ff(p, at)
    local x, y, z = unpack("<fff", p, at)
    if not (finite(x) and finite(y) and finite(z)) then
        return nil, S.NOT_FINITE
    end
    local lim = NFFT_FF_MAX:get()
    if math.abs(x) > lim or math.abs(y) > lim or math.abs(z) > lim then
        return nil, S.OUT_OF_BOUNDS
    end
    return {x, y, z}, S.APPLIED
end

local function apply_ff(v, now)
    ff = v
    set_offset(v)
    last_ff_set_ms = now
end

local function handle_mixer(seq, p, now)
    if #p < 6 then return S.BAD_LENGTH end
    local flags, base, mask, expw = unpack("<BBHH", p, 1)
    local rows_n, m = 0, mask
    while m ~= 0 do
        rows_n = rows_n + (m & 1)
        m = m >> 1
    end
    local has_ff = (flags & K.WITH_FF) ~= 0
    local want = 6 + 6 * rows_n + (has_ff and 12 or 0)
    if #p ~= want or (flags & ~(K.FULL | K.WITH_FF)) ~= 0 then return S.BAD_LENGTH end
    if mask == 0 or (mask & ~all_motors) ~= 0 then return S.MOTOR_COUNT end
    local full = (flags & K.FULL) ~= 0
    if full and mask ~= all_motors then return S.MOTOR_COUNT end
    if not full and (current_seq == nil or base ~= current_seq) then return S.BASE_MISMATCH end
    -- Column scales 2^(e - 11), e = 0..3 (docs/channel.md, "Mixer"): exact in float32.
    local e1, e2, e3, e4 = expw & 0xF, (expw >> 4) & 0xF, (expw >> 8) & 0xF, expw >> 12
    if e1 > 3 or e2 > 3 or e3 > 3 or e4 > 3 then return S.OUT_OF_BOUNDS end
    local st, sr, sp, sy = 2.0 ^ (e1 - 11), 2.0 ^ (e2 - 11), 2.0 ^ (e3 - 11), 2.0 ^ (e4 - 11)
    local rows = {}
    local at = 7
    for i = 1, n_motors do
        if (mask >> (i - 1)) & 1 == 1 then
            -- Two 12-bit fields in each 24-bit word; throttle (never negative) is unsigned,
            -- roll, pitch and yaw two's complement.
            local w1, w2 = unpack("<I3I3", p, at)
            local t, r, q, y = w1 & 0xFFF, w1 >> 12, w2 & 0xFFF, w2 >> 12
            if r >= 0x800 then r = r - 0x1000 end
            if q >= 0x800 then q = q - 0x1000 end
            if y >= 0x800 then y = y - 0x1000 end
            t, r, q, y = t * st, r * sr, q * sp, y * sy
            if t > MAX_FACTOR or math.abs(r) > MAX_FACTOR or math.abs(q) > MAX_FACTOR
                or math.abs(y) > MAX_FACTOR then
                return S.OUT_OF_BOUNDS
            end
            rows[i] = {t = t, r = r, p = q, y = y}
            at = at + 6
        else
            rows[i] = current[i]
        end
    end
    local v = nil
    if has_ff then
        local status
        v, status = read_ff(p, at)
        if not v then return status end
    end
    local ok = pcall(load_rows, rows)
    if not ok then
        pcall(load_rows, current)
        return S.APPLY_FAILED
    end
    current = rows
    current_seq = seq
    if v then apply_ff(v, now) end
    if tx.mode ~= 1 then
        tx.mode = 1
        tx.told = -1
        if tx.eta_mask ~= 0 then
            announce()
        else
            tx.due = now + 100
        end
    end
    log_state()
    return S.APPLIED
end

local function handle_inject(seq, p, now)
    if #p ~= 7 then return S.BAD_LENGTH end
    local motor, eff, dur = unpack("<BfH", p)
    if not finite(eff) then return S.NOT_FINITE end
    if motor < 1 or motor > n_motors then return S.MOTOR_COUNT end
    if eff < 0 or eff > 1 then return S.OUT_OF_BOUNDS end
    if pending_inject then return S.BUSY end
    local id = param:get("NFFI_REQ_ID")
    if id == nil then
        -- nfft_inject.lua is not running: nobody could act on it.
        return S.DISABLED
    end
    id = (math.floor(id) + 1) % 1000
    param:set("NFFI_REQ_MOT", motor)
    param:set("NFFI_REQ_EFF", eff)
    param:set("NFFI_REQ_MS", dur)
    param:set("NFFI_REQ_ID", id)
    pending_inject = {seq = seq, id = id, sent_ms = now}
    return nil -- acked once the injection script answers
end

local function handle_frame(ver, kind, seq, p, now)
    counts.good = counts.good + 1
    if ver ~= VERSION then
        ack(seq, kind, S.BAD_VERSION, now)
        return
    end
    if last_seq ~= nil then
        local d = (seq - last_seq) & 0xFF
        if d == 0 or d >= 128 then
            ack(seq, kind, S.STALE_SEQ, now)
            return
        end
    end
    last_seq = seq
    local status
    if NFFT_ENABLE:get() <= 0 and kind ~= K.HEARTBEAT and kind ~= K.INJECT then
        status = S.DISABLED
    elseif kind == K.MIXER then
        status = handle_mixer(seq, p, now)
    elseif kind == K.FF then
        if #p ~= 12 then
            status = S.BAD_LENGTH
        else
            local v
            v, status = read_ff(p, 1)
            if v then apply_ff(v, now) end
        end
    elseif kind == K.HEARTBEAT then
        status = (#p == 0) and S.APPLIED or S.BAD_LENGTH
    elseif kind == K.REVERT then
        if #p ~= 0 then
            status = S.BAD_LENGTH
        else
            revert_nominal("companion request", false)
            status = S.APPLIED
        end
    elseif kind == K.INJECT then
        status = handle_inject(seq, p, now)
    elseif kind == K.ETA then
        status = handle_estimate(p)
    else
        status = S.UNKNOWN_TYPE
    end
    if status == S.APPLIED then
        last_valid_ms = now
        if link_warned then
            link_warned = false
            gcs:send_text(MAV_SEVERITY.INFO, "NFFT: companion link back")
        end
    end
    if status ~= nil then
        ack(seq, kind, status, now)
    end
end

-- Whether this loop's allowance still covers checking a candidate with `n` CRC'd bytes.
local function affordable(n)
    return frames_left > 0 and n <= crc_left
end

-- Cuts frames out of the byte stream; resynchronises on the marker after garbage. Returns when
-- the buffer holds no complete candidate, or when this loop's allowance is spent (the bytes
-- stay in rx_buf for the next loop).
local function parse_stream(now)
    while steps_left > 0 do
        steps_left = steps_left - 1
        local s = find(rx_buf, "\250", 1, true)
        if not s then
            counts.bad = counts.bad + ((#rx_buf > 0) and 1 or 0)
            rx_buf = ""
            return
        end
        if s > 1 then
            counts.bad = counts.bad + 1
            rx_buf = sub(rx_buf, s)
        end
        if #rx_buf < HEADER_LEN then return end
        local len = byte(rx_buf, 5)
        if len > MAX_PAYLOAD then
            counts.bad = counts.bad + 1
            rx_buf = sub(rx_buf, 2)
        else
            local total = HEADER_LEN + len + CRC_LEN
            if #rx_buf < total or not affordable(len + 4) then return end
            crc_left = crc_left - (len + 4)
            if crc32(rx_buf, 2, HEADER_LEN + len) == unpack("<I4", rx_buf, HEADER_LEN + len + 1) then
                frames_left = frames_left - 1
                local ver, kind, seq = byte(rx_buf, 2, 4)
                local p = sub(rx_buf, HEADER_LEN + 1, HEADER_LEN + len)
                rx_buf = sub(rx_buf, total + 1)
                tx.serial_heard = true
                handle_frame(ver, kind, seq, p, now)
            else
                counts.bad = counts.bad + 1
                rx_buf = sub(rx_buf, 2)
            end
        end
    end
end

local function poll_serial(now)
    -- Read only what this loop can parse; the rest waits in the UART's own buffer.
    local room = LIMIT.rx_buffer - #rx_buf
    local chunk = room > 0 and port:readstring(room) or nil
    if chunk and #chunk > 0 then
        rx_buf = rx_buf .. chunk
    end
    if #rx_buf > 0 then
        parse_stream(now)
    end
end

-- A frame carried whole in one TUNNEL payload. Returns false, having done nothing, when this
-- loop cannot afford its CRC: the caller keeps it for the next loop.
local function handle_datagram(frame, chan, sysid, compid, now)
    if #frame < HEADER_LEN + CRC_LEN or byte(frame, 1) ~= MARKER then
        counts.bad = counts.bad + 1
        return true
    end
    local len = byte(frame, 5)
    if len > MAX_PAYLOAD or #frame ~= HEADER_LEN + len + CRC_LEN then
        counts.bad = counts.bad + 1
        return true
    end
    if not affordable(len + 4) then return false end
    crc_left = crc_left - (len + 4)
    if crc32(frame, 2, HEADER_LEN + len) ~= unpack("<I4", frame, HEADER_LEN + len + 1) then
        counts.bad = counts.bad + 1
        return true
    end
    frames_left = frames_left - 1
    -- Replies go to the channel the last good frame came in on (only the companion's reach
    -- this far: poll_tunnel refuses the others).
    if tunnel_peer == nil or tunnel_peer[1] ~= chan or tunnel_peer[2] ~= sysid or tunnel_peer[3] ~= compid then
        tunnel_peer = {chan, sysid, compid}
    end
    local ver, kind, seq = byte(frame, 2, 4)
    handle_frame(ver, kind, seq, sub(frame, HEADER_LEN + 1, HEADER_LEN + len), now)
    return true
end

-- mavlink:receive_chan hands over the mavlink_message_t struct: 291 bytes on older firmware,
-- 299 with 32-bit system ids (modules/MAVLink/mavlink_msgs.lua). Payload is zero padded.
-- Returns the frame inside a TUNNEL message of ours, and who sent it; nil for anything else.
local function tunnel_frame(msg)
    local msgid, sysid, compid, ofs
    if #msg >= 299 then
        sysid = unpack("<I4", msg, 8)
        compid = byte(msg, 12)
        msgid = unpack("<I3", msg, 13)
        ofs = 16
    else
        sysid = byte(msg, 8)
        compid = byte(msg, 9)
        msgid = unpack("<I3", msg, 10)
        ofs = 13
    end
    if msgid ~= TUNNEL_MSGID or #msg < ofs + 132 then return nil end
    local ptype, _, _, plen = unpack("<HBBB", msg, ofs)
    if ptype ~= TUNNEL_PAYLOAD_TYPE or plen > 128 then return nil end
    return sub(msg, ofs + 5, ofs + 4 + plen), sysid, compid
end

-- Whether a TUNNEL message comes from the companion (NFFT_CSYS, NFFT_CCMP). The autopilot's
-- own component never is: its messages do not arrive over a link, so one that claims to be
-- component 1 is another vehicle's autopilot or a forgery, and NFFT_CCMP 1 set by mistake
-- must not open the channel to them. The serial transport has no ids to check: it is a wire
-- of its own from the companion, which nothing else on the MAVLink network can reach.
local function from_companion(sysid, compid)
    if compid == 1 or compid ~= math.floor(NFFT_CCMP:get()) then return false end
    local want = math.floor(NFFT_CSYS:get())
    if want <= 0 then
        -- MAV_SYSID since ArduPilot 4.7; SYSID_THISMAV before.
        want = param:get("MAV_SYSID") or param:get("SYSID_THISMAV")
    end
    return sysid == want
end

-- Counted and never parsed: a refused frame reaches neither the mixer, nor the watchdog, nor
-- the reply path (its sender does not become the TUNNEL peer), and costs no CRC allowance.
local function refuse(sysid, compid)
    counts.refused = counts.refused + 1
    if not tx.refusal_warned then
        -- Once: a flood must not flood the GCS too (NFFT_DEBUG 1 reports the count).
        tx.refusal_warned = true
        gcs:send_text(MAV_SEVERITY.WARNING, string.format("NFFT: refused TUNNEL from %d/%d", sysid, compid))
    end
end

local function poll_tunnel(now)
    local h = tunnel_held
    if h then
        if not handle_datagram(h[1], h[2], h[3], h[4], now) then return end
        tunnel_held = nil
    end
    for _ = 1, LIMIT.pops do
        if frames_left <= 0 then return end
        local msg, chan = mavlink:receive_chan()
        if not msg then return end
        local frame, sysid, compid = tunnel_frame(msg)
        if frame then
            if not from_companion(sysid, compid) then
                refuse(sysid, compid)
            elseif not handle_datagram(frame, chan, sysid, compid, now) then
                tunnel_held = {frame, chan, sysid, compid}
                return
            end
        end
    end
end

local function poll_inject(now)
    if not pending_inject then return end
    local res_id = param:get("NFFI_RES_ID")
    if res_id ~= nil and math.floor(res_id) == pending_inject.id then
        ack(pending_inject.seq, K.INJECT, math.floor(param:get("NFFI_RES") or S.APPLY_FAILED), now)
        pending_inject = nil
    elseif now - pending_inject.sent_ms > LIMIT.inject_ack_ms then
        ack(pending_inject.seq, K.INJECT, S.BUSY, now)
        pending_inject = nil
    end
end

local function open_transports()
    local t = math.floor(NFFT_TRANSPORT:get())
    if t == 0 or t == 2 then
        local n = math.floor(NFFT_PORT:get())
        port = serial:find_serial(n)
        if port then
            port:begin(math.floor(NFFT_BAUD:get()))
            port:set_flow_control(0)
        elseif t == 0 then
            gcs:send_text(MAV_SEVERITY.ERROR, string.format("NFFT: no serial port %d (SERIALn_PROTOCOL 28)", n))
        else
            -- With both transports asked for, a vehicle without a spare UART runs on TUNNEL.
            gcs:send_text(MAV_SEVERITY.INFO, string.format("NFFT: no serial port %d, TUNNEL only", n))
        end
    end
    if t == 1 or t == 2 then
        -- lua_mavlink_init reads (queue length, number of message ids), in that order.
        mavlink:init(LIMIT.mavlink_queue, 1)
        mavlink:register_rx_msgid(TUNNEL_MSGID)
        tunnel_enabled = true
    end
end

local function update()
    local now = millis():toint()
    frames_left, crc_left, steps_left = LIMIT.frames, LIMIT.crc_bytes, LIMIT.scan_steps
    if tx_queue[1] then flush_tunnel(now) end
    if port and serial_tx ~= "" then flush_serial() end
    -- The transport that goes first alternates, so a backlog on one cannot starve the other.
    serial_first = not serial_first
    if serial_first and port then poll_serial(now) end
    if tunnel_enabled then poll_tunnel(now) end
    if not serial_first and port then poll_serial(now) end
    poll_inject(now)
    if ff ~= nil and now - last_ff_set_ms >= FF_REFRESH_MS then
        set_offset(ff)
        last_ff_set_ms = now
    end
    local timeout_ms = math.floor(NFFT_TIMEOUT:get() * 1000)
    if last_valid_ms ~= nil and now - last_valid_ms > timeout_ms and not link_warned then
        link_warned = true
        last_seq = nil -- resynchronise on whatever the companion sends next
        if current_seq ~= nil or ff ~= nil then
            counts.trips = counts.trips + 1
            revert_nominal(string.format("no valid frame %.2fs", timeout_ms / 1000), true)
        else
            gcs:send_text(MAV_SEVERITY.WARNING, "NFFT: companion link silent")
        end
    end
    if tx.due and now >= tx.due then announce() end
    publish(now)
    if now - last_health_ms >= HEALTH_MS then
        last_health_ms = now
        send_health(now)
    end
end

-- Catches errors of the script's own making. It cannot catch an instruction-budget overrun:
-- AP_Scripting removes the script for that, which is why the loop is bounded above.
local function protected_wrapper()
    local ok, err = pcall(update)
    if not ok then
        -- STATUSTEXT carries 50 characters; ArduPilot would cut the rest anyway.
        gcs:send_text(MAV_SEVERITY.ERROR, sub("NFFT: internal error: " .. tostring(err), 1, 50))
        pcall(revert_nominal, "internal error", true)
        return protected_wrapper, 1000
    end
    return protected_wrapper, LOOP_MS
end

open_transports()
gcs:send_text(MAV_SEVERITY.INFO, string.format("NFFT: mixer ready, %d motors, channel %s", n_motors,
    NFFT_ENABLE:get() > 0 and "enabled" or "disabled"))
return protected_wrapper, LOOP_MS
