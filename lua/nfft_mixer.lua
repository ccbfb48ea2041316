--[[
nfft_mixer.lua: the NFFT companion's mixer and feed-forward channel (see nfft_mixer.md).

Sets up the dynamic scripting matrix (FRAME_CLASS 17) with the nominal factors of the
configured frame, then receives framed messages from the companion over a scripting serial
port and/or MAVLink TUNNEL, validates them, applies mixer tables with
Motors_dynamic:load_factors and feed-forward with poscontrol:set_posvelaccel_offset, and acks
every frame. A watchdog reverts to the nominal mixer when no valid frame arrives in time.

The frame protocol is docs/channel.md; Rust's src/channel is the other end and the two are
checked byte for byte against tests/data/channel_vectors.lua.

Lua 5.3 on ArduPilot uses 32-bit integers and floats: every integer here stays within 32 bits
and the CRC is masked so it reads the same on a 32- or 64-bit VM.
--]]

local MAV_SEVERITY = {EMERGENCY=0, ALERT=1, CRITICAL=2, ERROR=3, WARNING=4, NOTICE=5, INFO=6, DEBUG=7}

local PARAM_TABLE_KEY = 78
local PARAM_TABLE_PREFIX = "NFFT_"
assert(param:add_table(PARAM_TABLE_KEY, PARAM_TABLE_PREFIX, 8), "NFFT: could not add param table")

local function bind_add_param(name, idx, default_value)
    assert(param:add_param(PARAM_TABLE_KEY, idx, name, default_value), string.format("NFFT: could not add param %s", name))
    return Parameter(PARAM_TABLE_PREFIX .. name)
end

--[[
  // @Param: NFFT_ENABLE
  // @DisplayName: NFFT channel enable
  // @Description: 1 accepts mixer and feed-forward frames from the companion; 0 flies the nominal mixer only
  // @Values: 0:Disabled,1:Enabled
  // @User: Standard
--]]
local NFFT_ENABLE = bind_add_param("ENABLE", 1, 1)
--[[
  // @Param: NFFT_TIMEOUT
  // @DisplayName: NFFT link watchdog timeout
  // @Description: with no valid frame for this long, revert to the nominal mixer and clear feed-forward
  // @Units: s
  // @Range: 0.1 5
  // @User: Standard
--]]
local NFFT_TIMEOUT = bind_add_param("TIMEOUT", 2, 0.5)
--[[
  // @Param: NFFT_PORT
  // @DisplayName: NFFT scripting serial port
  // @Description: which SERIALn_PROTOCOL=28 port to use, counted from 0 in serial order
  // @Range: 0 9
  // @User: Standard
--]]
local NFFT_PORT = bind_add_param("PORT", 3, 0)
--[[
  // @Param: NFFT_TRANSPORT
  // @DisplayName: NFFT transport
  // @Description: where frames arrive
  // @Values: 0:Scripting serial port,1:MAVLink TUNNEL,2:Both
  // @User: Standard
--]]
local NFFT_TRANSPORT = bind_add_param("TRANSPORT", 4, 0)
--[[
  // @Param: NFFT_FRAME
  // @DisplayName: NFFT nominal frame
  // @Description: the motor layout whose ArduPilot factors are the nominal mixer
  // @Values: 0:Octa plus,1:Octa X,2:Quad X,3:Hexa X
  // @User: Standard
--]]
local NFFT_FRAME = bind_add_param("FRAME", 5, 0)
--[[
  // @Param: NFFT_BAUD
  // @DisplayName: NFFT serial baud rate
  // @Description: baud rate of the scripting serial port
  // @User: Standard
--]]
local NFFT_BAUD = bind_add_param("BAUD", 6, 115200)
--[[
  // @Param: NFFT_FF_MAX
  // @DisplayName: NFFT feed-forward limit
  // @Description: largest accepted feed-forward acceleration on any NED axis
  // @Units: m/s/s
  // @Range: 0 10
  // @User: Standard
--]]
local NFFT_FF_MAX = bind_add_param("FF_MAX", 7, 5.0)
--[[
  // @Param: NFFT_DEBUG
  // @DisplayName: NFFT debug messages
  // @Description: 1 reports every rejected frame on the GCS
  // @Values: 0:Off,1:On
  // @User: Advanced
--]]
local NFFT_DEBUG = bind_add_param("DEBUG", 8, 0)

-- Protocol constants (docs/channel.md).
local MARKER = 0xFA
local VERSION = 1
local HEADER_LEN = 5
local CRC_LEN = 4
local MAX_PAYLOAD = 119
local K_MIXER, K_FF, K_INJECT, K_HEARTBEAT, K_REVERT = 0x01, 0x02, 0x03, 0x04, 0x05
local K_ACK, K_HEALTH = 0x81, 0x82
local FLAG_FULL, FLAG_FF = 0x01, 0x02
local MAX_FACTOR = 4.0
local S = {APPLIED=0, BAD_VERSION=1, UNKNOWN_TYPE=2, BAD_LENGTH=3, STALE_SEQ=4, NOT_FINITE=5,
           OUT_OF_BOUNDS=6, MOTOR_COUNT=7, BASE_MISMATCH=8, DISABLED=9, APPLY_FAILED=10, BUSY=11}
local TUNNEL_MSGID = 385
local TUNNEL_PAYLOAD_TYPE = 0
local LOOP_MS = 10
local HEALTH_MS = 1000
-- Offsets lapse 3 s after the last set_posvelaccel_offset call, but that is not why this is
-- every loop: AC_PosControl::update_offsets_NE/U treat the offset *target* as a trajectory and
-- advance it each step (velocity += accel·dt, position += velocity·dt), so a held acceleration
-- drags the position offset away quadratically until the next call resets it to (0, 0, a).
-- Re-issuing it every 10 ms keeps that drift below a millimetre for |a| <= 5 m/s².
local FF_REFRESH_MS = LOOP_MS
local RX_BUFFER_MAX = 256
-- AP_Scripting aborts a run beyond SCR_VM_I_COUNT (10000) VM instructions. A CRC over a
-- 128-byte candidate costs about 1500, so each loop checks at most this many candidates and
-- leaves the rest in the UART buffer for the next loop (10 ms later).
local CRC_CHECKS_PER_LOOP = 3
local INJECT_ACK_TIMEOUT_MS = 200

-- ArduPilot's frame definitions (libraries/AP_Motors/AP_MotorsMatrix.cpp): angle in degrees,
-- yaw factor (+1 CCW, -1 CW), testing order. Factors are derived as AP_MotorsMatrix::add_motor
-- and normalise_rpy_factors do, so FRAME_CLASS 17 flies exactly like the built-in frame.
local FRAMES = {
    [0] = { {0,-1,1}, {180,-1,5}, {45,1,2}, {135,1,4}, {-45,1,8}, {-135,1,6}, {-90,-1,7}, {90,-1,3} },
    [1] = { {22.5,-1,1}, {-157.5,-1,5}, {67.5,1,2}, {157.5,1,4}, {-22.5,1,8}, {-112.5,1,6}, {-67.5,-1,7}, {112.5,-1,3} },
    [2] = { {45,1,1}, {-135,1,3}, {-45,-1,4}, {135,-1,2} },
    [3] = { {90,-1,1}, {-90,1,2}, {-30,-1,3}, {150,1,4}, {30,1,5}, {-150,-1,6} },
}

local function nominal_rows(frame)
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

-- CRC-32/ISO-HDLC, table driven. Hex literals above 0x7FFFFFFF wrap on a 32-bit VM and the
-- mask is then -1 (a no-op), so the same bits come out either way.
local MASK32 = 0xFFFFFFFF
local CRC_TABLE = {}
for i = 0, 255 do
    local c = i
    for _ = 1, 8 do
        if (c & 1) ~= 0 then
            c = ((c >> 1) ~ 0xEDB88320) & MASK32
        else
            c = (c >> 1) & MASK32
        end
    end
    CRC_TABLE[i] = c
end

local function crc32(s, i, j)
    local crc = MASK32
    local byte = string.byte
    for k = i, j do
        crc = ((crc >> 8) ~ CRC_TABLE[(crc ~ byte(s, k)) & 0xFF]) & MASK32
    end
    return (crc ~ MASK32) & MASK32
end

local function encode_frame(kind, seq, payload)
    local body = string.pack("<BBBB", VERSION, kind, seq, #payload) .. payload
    return string.char(MARKER) .. body .. string.pack("<I4", crc32(body, 1, #body))
end

-- state
local nominal = nominal_rows(math.floor(NFFT_FRAME:get()))
if not nominal then
    gcs:send_text(MAV_SEVERITY.CRITICAL,
        string.format("NFFT: NFFT_FRAME %s unknown, using octa plus", tostring(NFFT_FRAME:get())))
    nominal = nominal_rows(0)
end
local n_motors = #nominal
local current               -- rows as applied
local current_seq = nil     -- seq of the mixer frame that installed `current`; nil = nominal
local ff = nil              -- {x, y, z} NED m/s² while active
local last_ff_set_ms = 0
local last_valid_ms = nil
local last_seq = nil
local link_warned = false
local counts = {good = 0, bad = 0, rejected = 0, trips = 0, last_reject = 0}
local last_health_ms = 0
local rx_buf = ""
local port = nil
local tunnel_enabled = false
local tunnel_peer = nil     -- {chan, sysid, compid} of the last companion heard on TUNNEL
local pending_inject = nil  -- {seq, id, sent_ms, reply}
local zero = Vector3f()

local function copy_rows(src)
    local dst = {}
    for i, r in ipairs(src) do
        dst[i] = {t = r.t, r = r.r, p = r.p, y = r.y}
    end
    return dst
end

local function load_rows(rows)
    local f = motor_factor_table()
    for i, r in ipairs(rows) do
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
for i, r in ipairs(nominal) do
    Motors_dynamic:add_motor(i - 1, r.order)
end
load_rows(nominal)
assert(Motors_dynamic:init(n_motors), "NFFT: Motors_dynamic:init failed")
current = copy_rows(nominal)

local function revert_nominal(reason)
    local was_custom = current_seq ~= nil or ff ~= nil
    load_rows(nominal)
    current = copy_rows(nominal)
    current_seq = nil
    if ff ~= nil then
        clear_offset()
    end
    ff = nil
    if was_custom and reason then
        gcs:send_text(MAV_SEVERITY.WARNING, "NFFT: nominal mixer restored: " .. reason)
    end
end

local function send_frame(kind, seq, payload)
    local frame = encode_frame(kind, seq, payload)
    if port and NFFT_TRANSPORT:get() ~= 1 then
        port:writestring(frame)
    end
    if tunnel_enabled and tunnel_peer then
        local msg = string.pack("<HBBB", TUNNEL_PAYLOAD_TYPE, tunnel_peer.sysid & 0xFF, tunnel_peer.compid & 0xFF, #frame)
            .. frame .. string.rep("\0", 128 - #frame)
        mavlink:send_chan(tunnel_peer.chan, TUNNEL_MSGID, msg)
    end
end

local function ack(seq, kind, status)
    if status ~= S.APPLIED then
        counts.rejected = counts.rejected + 1
        counts.last_reject = status
        if NFFT_DEBUG:get() > 0 then
            gcs:send_text(MAV_SEVERITY.DEBUG, string.format("NFFT: frame %d type %d rejected (%d)", seq, kind, status))
        end
    end
    send_frame(K_ACK, 0, string.pack("<BBB", seq, kind, status))
end

local function send_health()
    local state = (current_seq ~= nil or ff ~= nil) and 1 or 0
    send_frame(K_HEALTH, 0, string.pack("<HHHHBB", counts.good & 0xFFFF, counts.bad & 0xFFFF,
        counts.rejected & 0xFFFF, counts.trips & 0xFFFF, state, counts.last_reject))
end

local function finite(x)
    return x == x and x ~= math.huge and x ~= -math.huge
end

-- Two 12-bit fields packed in 24 bits (docs/channel.md, "Mixer"). The first is signed unless
-- `unsigned_first` (the throttle column, never negative, uses all 12 bits for magnitude).
local function pair(p, at, unsigned_first)
    local w = string.unpack("<I3", p, at)
    local a, b = w & 0xFFF, (w >> 12) & 0xFFF
    if a >= 0x800 and not unsigned_first then a = a - 0x1000 end
    if b >= 0x800 then b = b - 0x1000 end
    return a, b
end

local function read_ff(p, at)
    local x, y, z = string.unpack("<fff", p, at)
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
    local flags, base, mask, expw = string.unpack("<BBHH", p, 1)
    local rows_n = 0
    for i = 0, 15 do
        if (mask >> i) & 1 == 1 then rows_n = rows_n + 1 end
    end
    local has_ff = (flags & FLAG_FF) ~= 0
    local want = 6 + 6 * rows_n + (has_ff and 12 or 0)
    if #p ~= want or (flags & ~(FLAG_FULL | FLAG_FF)) ~= 0 then return S.BAD_LENGTH end
    local all = (1 << n_motors) - 1
    if mask == 0 or (mask & ~all) ~= 0 then return S.MOTOR_COUNT end
    local full = (flags & FLAG_FULL) ~= 0
    if full and mask ~= all then return S.MOTOR_COUNT end
    if not full and (current_seq == nil or base ~= current_seq) then return S.BASE_MISMATCH end
    local scale = {}
    for k = 0, 3 do
        local e = (expw >> (4 * k)) & 0xF
        if e > 3 then return S.OUT_OF_BOUNDS end
        scale[k + 1] = 2.0 ^ (e - 11)
    end
    local rows = copy_rows(current)
    local at = 7
    for i = 1, n_motors do
        if (mask >> (i - 1)) & 1 == 1 then
            local t, r = pair(p, at, true)
            local pi, y = pair(p, at + 3, false)
            local row = {t = t * scale[1], r = r * scale[2], p = pi * scale[3], y = y * scale[4]}
            if row.t < 0 or row.t > MAX_FACTOR or math.abs(row.r) > MAX_FACTOR
                or math.abs(row.p) > MAX_FACTOR or math.abs(row.y) > MAX_FACTOR then
                return S.OUT_OF_BOUNDS
            end
            rows[i] = row
            at = at + 6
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
    return S.APPLIED
end

local function handle_inject(seq, p, now)
    if #p ~= 7 then return S.BAD_LENGTH end
    local motor, eff, dur = string.unpack("<BfH", p)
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
        ack(seq, kind, S.BAD_VERSION)
        return
    end
    if last_seq ~= nil then
        local d = (seq - last_seq) & 0xFF
        if d == 0 or d >= 128 then
            ack(seq, kind, S.STALE_SEQ)
            return
        end
    end
    last_seq = seq
    local status
    if NFFT_ENABLE:get() <= 0 and kind ~= K_HEARTBEAT and kind ~= K_INJECT then
        status = S.DISABLED
    elseif kind == K_MIXER then
        status = handle_mixer(seq, p, now)
    elseif kind == K_FF then
        if #p ~= 12 then
            status = S.BAD_LENGTH
        else
            local v
            v, status = read_ff(p, 1)
            if v then apply_ff(v, now) end
        end
    elseif kind == K_HEARTBEAT then
        status = (#p == 0) and S.APPLIED or S.BAD_LENGTH
    elseif kind == K_REVERT then
        if #p ~= 0 then
            status = S.BAD_LENGTH
        else
            revert_nominal("companion request")
            status = S.APPLIED
        end
    elseif kind == K_INJECT then
        status = handle_inject(seq, p, now)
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
        ack(seq, kind, status)
    end
end

-- Cuts frames out of the byte stream; resynchronises on the marker after garbage.
local function parse_stream(now)
    local checks = 0
    while true do
        local s = string.find(rx_buf, "\250", 1, true)
        if not s then
            counts.bad = counts.bad + ((#rx_buf > 0) and 1 or 0)
            rx_buf = ""
            return
        end
        if s > 1 then
            counts.bad = counts.bad + 1
            rx_buf = string.sub(rx_buf, s)
        end
        if #rx_buf < HEADER_LEN then return end
        local len = string.byte(rx_buf, 5)
        if len > MAX_PAYLOAD then
            counts.bad = counts.bad + 1
            rx_buf = string.sub(rx_buf, 2)
        else
            local total = HEADER_LEN + len + CRC_LEN
            if #rx_buf < total or checks >= CRC_CHECKS_PER_LOOP then return end
            checks = checks + 1
            local want = string.unpack("<I4", rx_buf, HEADER_LEN + len + 1) & MASK32
            if crc32(rx_buf, 2, HEADER_LEN + len) == want then
                local ver, kind, seq = string.byte(rx_buf, 2, 4)
                local p = string.sub(rx_buf, HEADER_LEN + 1, HEADER_LEN + len)
                rx_buf = string.sub(rx_buf, total + 1)
                handle_frame(ver, kind, seq, p, now)
            else
                counts.bad = counts.bad + 1
                rx_buf = string.sub(rx_buf, 2)
            end
        end
    end
end

-- A frame carried whole in one TUNNEL payload.
local function handle_datagram(frame, now)
    if #frame < HEADER_LEN + CRC_LEN or string.byte(frame, 1) ~= MARKER then
        counts.bad = counts.bad + 1
        return
    end
    local len = string.byte(frame, 5)
    if len > MAX_PAYLOAD or #frame ~= HEADER_LEN + len + CRC_LEN then
        counts.bad = counts.bad + 1
        return
    end
    local want = string.unpack("<I4", frame, HEADER_LEN + len + 1) & MASK32
    if crc32(frame, 2, HEADER_LEN + len) ~= want then
        counts.bad = counts.bad + 1
        return
    end
    local ver, kind, seq = string.byte(frame, 2, 4)
    handle_frame(ver, kind, seq, string.sub(frame, HEADER_LEN + 1, HEADER_LEN + len), now)
end

-- mavlink:receive_chan hands over the mavlink_message_t struct: 291 bytes on older firmware,
-- 299 with 32-bit system ids (modules/MAVLink/mavlink_msgs.lua). Payload is zero padded.
local function poll_tunnel(now)
    for _ = 1, 8 do
        local msg, chan = mavlink:receive_chan()
        if not msg then return end
        local wide = #msg >= 299
        local msgid, sysid, compid, ofs
        if wide then
            sysid = string.unpack("<I4", msg, 8)
            compid = string.byte(msg, 12)
            msgid = string.unpack("<I3", msg, 13)
            ofs = 16
        else
            sysid = string.byte(msg, 8)
            compid = string.byte(msg, 9)
            msgid = string.unpack("<I3", msg, 10)
            ofs = 13
        end
        if msgid == TUNNEL_MSGID and #msg >= ofs + 132 then
            local ptype, _, _, plen = string.unpack("<HBBB", msg, ofs)
            if ptype == TUNNEL_PAYLOAD_TYPE and plen <= 128 then
                tunnel_peer = {chan = chan, sysid = sysid, compid = compid}
                handle_datagram(string.sub(msg, ofs + 5, ofs + 4 + plen), now)
            end
        end
    end
end

local function poll_inject(now)
    if not pending_inject then return end
    local res_id = param:get("NFFI_RES_ID")
    if res_id ~= nil and math.floor(res_id) == pending_inject.id then
        ack(pending_inject.seq, K_INJECT, math.floor(param:get("NFFI_RES") or S.APPLY_FAILED))
        pending_inject = nil
    elseif now - pending_inject.sent_ms > INJECT_ACK_TIMEOUT_MS then
        ack(pending_inject.seq, K_INJECT, S.BUSY)
        pending_inject = nil
    end
end

local function open_transports()
    local t = math.floor(NFFT_TRANSPORT:get())
    if t == 0 or t == 2 then
        port = serial:find_serial(math.floor(NFFT_PORT:get()))
        if port then
            port:begin(math.floor(NFFT_BAUD:get()))
            port:set_flow_control(0)
        else
            gcs:send_text(MAV_SEVERITY.ERROR,
                string.format("NFFT: no scripting serial port %d (SERIALn_PROTOCOL 28)", math.floor(NFFT_PORT:get())))
        end
    end
    if t == 1 or t == 2 then
        mavlink:init(1, 10)
        mavlink:register_rx_msgid(TUNNEL_MSGID)
        tunnel_enabled = true
    end
end

local function update()
    local now = millis():toint()
    if port then
        -- Read only what this loop can parse; the rest waits in the UART's own buffer.
        local room = RX_BUFFER_MAX - #rx_buf
        local chunk = room > 0 and port:readstring(room) or nil
        if chunk and #chunk > 0 then
            rx_buf = rx_buf .. chunk
        end
        if #rx_buf > 0 then
            parse_stream(now)
        end
    end
    if tunnel_enabled then
        poll_tunnel(now)
    end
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
            revert_nominal(string.format("no valid frame for %.2f s", timeout_ms / 1000))
        else
            gcs:send_text(MAV_SEVERITY.WARNING, "NFFT: companion link silent")
        end
    end
    if now - last_health_ms >= HEALTH_MS then
        last_health_ms = now
        send_health()
    end
end

local function protected_wrapper()
    local ok, err = pcall(update)
    if not ok then
        gcs:send_text(MAV_SEVERITY.ERROR, "NFFT: internal error: " .. tostring(err))
        pcall(revert_nominal, "internal error")
        return protected_wrapper, 1000
    end
    return protected_wrapper, LOOP_MS
end

open_transports()
gcs:send_text(MAV_SEVERITY.INFO, string.format("NFFT: mixer ready, %d motors, channel %s", n_motors,
    NFFT_ENABLE:get() > 0 and "enabled" or "disabled"))
return protected_wrapper, LOOP_MS
