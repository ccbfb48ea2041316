--[[
Runs lua/nfft_mixer.lua on a Lua 5.3 built with LUA_32BITS (ArduPilot's 32-bit integers and
floats) against tests/data/channel_vectors.lua, then through a short random fuzz, then through a
burst on both transports (serial and TUNNEL) with send_chan refusing for a while.
Usage (from .ci/run): lua32 tests/lua32/run_vectors.lua <repository root>

The mock API here is minimal and pure Lua (only what nfft_mixer.lua calls, with docs.lua's
signatures); the full stand-in is src/scripting, exercised by the cargo tests on a 64-bit VM.
This run exists to catch 32-bit integer and float32 traps, and it counts every VM instruction
of every run of the script (a count hook of 1, as SCR_VM_I_COUNT counts them) so that the
instruction budget is checked on ArduPilot's own number format too.
--]]
local root = arg[1] or "."
assert(math.maxinteger == 2147483647, "this must run on a LUA_32BITS interpreter")

local now = 0
local params, tables, texts = {}, {}, {}
for line in io.lines(root .. "/params/sitl-octa.parm") do
    local name, value = line:match("^%s*([%u%d_]+)[%s,]+([-%d%.]+)")
    if name then params[name] = tonumber(value) end
end
-- Both transports (the script's default); TUNNEL replies start once a TUNNEL frame came in.
params.NFFT_TRANSPORT = 2
-- The firmware's own system id, which NFFT_CSYS 0 stands for (it is no line of the .parm).
params.MAV_SYSID = 1
-- The budget the script is held to here: ArduPilot's default SCR_VM_I_COUNT is 10,000.
local AIM = 6000

local rx, tx = "", {}
local loaded, offset, added = nil, nil, 0

local function methods(t) return setmetatable({}, {__index = t}) end
local env = setmetatable({}, {__index = _G})
env.millis = function() return methods({toint = function() return now end}) end
env.param = {
    add_table = function(_, key, prefix) tables[key] = prefix; return true end,
    add_param = function(_, key, _, name, default)
        local full = tables[key] .. name
        if params[full] == nil then params[full] = default end
        return true
    end,
    get = function(_, name) return params[name] end,
    set = function(_, name, v) if params[name] == nil then return false end; params[name] = v; return true end,
}
env.Parameter = function(name) return methods({get = function() return params[name] end}) end
env.gcs = {send_text = function(_, _, text) texts[#texts + 1] = text end, send_named_float = function() end}
env.logger = {write = function(_, name, labels, fmt, ...)
    assert(#name <= 4 and #labels < 58 and #fmt < 16 and select("#", ...) == #fmt)
end}
env.Vector3f = function()
    local v = {0.0, 0.0, 0.0}
    local function acc(i) return function(_, a) if a then v[i] = a end; return v[i] end end
    return methods({x = acc(1), y = acc(2), z = acc(3)})
end
env.motor_factor_table = function()
    local cols = {throttle = {}, roll = {}, pitch = {}, yaw = {}}
    local m = {}
    for name, col in pairs(cols) do
        m[name] = function(_, i, v)
            assert(i >= 0 and i < 32, "index out of range")
            if v then col[i] = v end
            return col[i]
        end
    end
    m._cols = cols
    return methods(m)
end
env.Motors_dynamic = {
    add_motor = function() added = added + 1 end,
    init = function(_, n) return n == added end,
    load_factors = function(_, f)
        local c = f._cols
        loaded = {}
        for i = 0, added - 1 do
            loaded[i + 1] = {c.throttle[i] or 0.0, c.roll[i] or 0.0, c.pitch[i] or 0.0, c.yaw[i] or 0.0}
        end
    end,
}
env.poscontrol = {set_posvelaccel_offset = function(_, _, _, a) offset = {a:x(), a:y(), a:z()}; return true end}
local port = methods({
    begin = function() end,
    set_flow_control = function() end,
    readstring = function(_, n) local s = rx:sub(1, n); rx = rx:sub(n + 1); return s end,
    writestring = function(_, s) tx[#tx + 1] = s; return #s end,
})
env.serial = {find_serial = function(_, i) if i == 0 then return port end end}
-- mavlink: lua_mavlink_init(queue length, number of ids); send_chan false while `tx_full`.
local mq, msent, tx_full, mav_init = {}, {}, false, nil
env.mavlink = {
    init = function(_, queue, ids) mav_init = {queue, ids} end,
    register_rx_msgid = function(_, id) assert(id == 385); return true end,
    receive_chan = function() local m = table.remove(mq, 1); if m then return m, 0, nil end end,
    send_chan = function(_, chan, id, payload)
        assert(chan == 0 and id == 385 and #payload == 133, "TUNNEL payload of 133 bytes")
        if tx_full then return false end
        msent[#msent + 1] = payload
        return true
    end,
}

-- Every VM instruction of a run, counted by a hook called on each one. The mock API above is
-- Lua, so its instructions count too: these figures read high against the firmware's C bindings
-- (tests/lua_mixer.rs counts with the stand-in's, tests/py/sitl_budget.py on SITL itself).
local count, peak = 0, 0
local function counted(f)
    count = 0
    debug.sethook(function() count = count + 1 end, "", 1)
    local a, b = f()
    debug.sethook()
    if count > peak then peak = count end
    return a, b
end

collectgarbage()
local heap_before = collectgarbage("count")
local chunk = assert(loadfile(root .. "/lua/nfft_mixer.lua", "t", env))
local update, delay = counted(chunk)
local load_count = count
peak = 0
assert(type(update) == "function" and delay == 10)
assert(mav_init[1] == 25 and mav_init[2] == 1, "mavlink:init(queue 25, 1 id)")
collectgarbage()
local heap_kb = collectgarbage("count") - heap_before

local function unhex(h) return (h:gsub("..", function(b) return string.char(tonumber(b, 16)) end)) end
local function same(a, b, tol) return a == b or math.abs(a - b) <= tol end

local vectors = dofile(root .. "/tests/data/channel_vectors.lua")
local failures = 0
for _, v in ipairs(vectors) do
    rx = rx .. unhex(v.hex)
    tx = {}
    local ack = unhex(v.ack)
    for _ = 1, 5 do
        now = now + 10
        update = counted(update)
        if table.concat(tx):find(ack, 1, true) then break end
    end
    local ok = table.concat(tx):find(ack, 1, true) ~= nil
    -- The nominal table is computed with cosf here and with cos in the Rust generator: allow one ulp.
    local tol = (v.name == "revert" or v.name == "inject_while_disabled" or v.name:find("^eta_")) and 1e-7 or 0
    for i, row in ipairs(v.table or {}) do
        for k = 1, 4 do
            if not same(loaded[i][k], row[k], tol) then
                ok = false
                print(string.format("%s: motor %d column %d: got %.9g want %.9g", v.name, i, k, loaded[i][k], row[k]))
            end
        end
    end
    if v.ff then
        for k = 1, 3 do
            if offset == nil or offset[k] ~= v.ff[k] then ok = false end
        end
    elseif offset ~= nil and (offset[1] ~= 0 or offset[2] ~= 0 or offset[3] ~= 0) then
        ok = false
    end
    if not ok then
        failures = failures + 1
        print("FAIL " .. v.name)
    end
end

-- A short fuzz: random and bit-flipped frames must never raise inside the script.
math.randomseed(5)
for _ = 1, 20000 do
    local s
    if math.random() < 0.5 then
        local t = {}
        for i = 1, math.random(0, 140) do t[i] = math.random(0, 255) end
        s = string.char(table.unpack(t))
    else
        s = unhex(vectors[math.random(1, #vectors)].hex)
        local i = math.random(1, #s)
        s = s:sub(1, i - 1) .. string.char(s:byte(i) ~ (1 << math.random(0, 7))) .. s:sub(i + 1)
    end
    rx = rx .. s
    now = now + 10
    update = counted(update)
end
for _, t in ipairs(texts) do
    if t:find("internal error", 1, true) then
        failures = failures + 1
        print("FAIL " .. t)
        break
    end
end
-- A burst on both transports: four whole tables with feed-forward on the UART and four in the
-- TUNNEL queue, answered a few per loop; then send_chan refuses and the replies wait.
local function crc32(str)
    local c = 0xFFFFFFFF
    for i = 1, #str do
        c = c ~ str:byte(i)
        for _ = 1, 8 do
            if c & 1 ~= 0 then c = (c >> 1) ~ 0xEDB88320 else c = c >> 1 end
        end
    end
    return c ~ 0xFFFFFFFF
end
local heavy = unhex(vectors[1].hex)
assert(vectors[1].name == "mixer_full_with_feedforward")
local function with_seq(seq)
    local body = heavy:sub(2, 3) .. string.char(seq) .. heavy:sub(5, -5)
    return "\250" .. body .. string.pack("<I4", crc32(body))
end
-- The 291-byte mavlink_message_t of a TUNNEL, payload_type 0, from the companion (1/191, the
-- bridge's ids) unless `sysid` and `compid` say otherwise.
local function tunnel(frame, sysid, compid)
    local payload = string.pack("<HBBB", 0, 1, 1, #frame) .. frame .. string.rep("\0", 128 - #frame)
    local head = string.pack("<HBBBBBBBI3", 0, 0xFD, #payload, 0, 0, 0, sysid or 1, compid or 191, 385)
    return head .. payload .. string.rep("\0", 291 - #head - #payload)
end
-- Whether a mixer frame `seq` was answered (with any status: after the fuzz some may be stale).
local function acked(seq)
    local want = string.char(seq, 1)
    local found_serial = table.concat(tx):find("\250\1\129\0\3" .. want, 1, true) ~= nil
    local found_tunnel = false
    for _, m in ipairs(msent) do
        if m:sub(6, 12) == "\250\1\129\0\3" .. want then found_tunnel = true end
    end
    return found_serial, found_tunnel
end
-- A second of silence first: the watchdog trips and any sequence number is accepted again,
-- whatever the fuzz left behind. The fuzz also left far more bytes than a UART buffers.
rx = ""
for _ = 1, 100 do now = now + 10; update = counted(update) end
tx, msent = {}, {}
local burst_first = 100
for i = 0, 3 do rx = rx .. with_seq(burst_first + i) end
for i = 4, 7 do mq[#mq + 1] = tunnel(with_seq(burst_first + i)) end
for _ = 1, 10 do now = now + 10; update = counted(update) end
for i = 0, 7 do
    local s1, s2 = acked(burst_first + i)
    if not (s1 or s2) then
        failures = failures + 1
        print("FAIL burst frame " .. (burst_first + i) .. " not answered")
    end
end
tx_full = true
mq[#mq + 1] = tunnel(with_seq(120))
for _ = 1, 3 do now = now + 10; update = counted(update) end
local _, before = acked(120)
tx_full = false
now = now + 10
update = counted(update)
local _, after = acked(120)
assert(update)
if before or not after then
    failures = failures + 1
    print("FAIL a reply send_chan refused was not retried on the next loop")
end
-- A valid table from a ground station (255/190) and from one claiming to be the autopilot's own
-- component (1/1) is refused: no mixer change, no ack, the sender is no TUNNEL peer, a warning.
-- The companion's next frame is applied.
msent, texts = {}, {}
local before_refusal = loaded
mq[#mq + 1] = tunnel(with_seq(121), 255, 190)
mq[#mq + 1] = tunnel(with_seq(122), 1, 1)
for _ = 1, 3 do now = now + 10; update = counted(update) end
if loaded ~= before_refusal or #msent > 0 then
    failures = failures + 1
    print("FAIL a table from another component was applied or answered")
end
local warned = false
for _, t in ipairs(texts) do
    if t == "NFFT: refused TUNNEL from 255/190" then warned = true end
end
if not warned then
    failures = failures + 1
    print("FAIL no warning for a refused TUNNEL frame")
end
mq[#mq + 1] = tunnel(with_seq(123))
for _ = 1, 3 do now = now + 10; update = counted(update) end
local _, companion_acked = acked(123)
if loaded == before_refusal or not companion_acked then
    failures = failures + 1
    print("FAIL the companion's table after refused ones was not applied and acked")
end
if load_count > AIM or peak > AIM then
    failures = failures + 1
    print(string.format("FAIL VM instructions: load %d, loop peak %d (aim %d)", load_count, peak, AIM))
end
for _, t in ipairs(texts) do
    if #t > 50 then
        failures = failures + 1
        print("FAIL STATUSTEXT longer than 50 characters: " .. t)
    end
end

-- SCR_HEAP_SIZE is 204800 bytes in params/sitl-octa.parm, shared by all scripts.
if heap_kb > 100 then
    failures = failures + 1
    print(string.format("FAIL nfft_mixer.lua holds %.1f kB of Lua heap", heap_kb))
end
print(string.format("lua32: %d vectors, %d failures; nfft_mixer.lua heap %.1f kB; VM instructions: load %d, loop peak %d",
    #vectors, failures, heap_kb, load_count, peak))
os.exit(failures == 0 and 0 or 1)
