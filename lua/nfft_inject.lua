--[[
nfft_inject.lua: time-limited motor failure injection for NFFT flight tests (see nfft_inject.md).

Fails one motor by forcing its servo output with SRV_Channels:set_output_pwm_chan_timeout, on
command from the companion channel (forwarded by nfft_mixer.lua through the NFFI_REQ_*
parameters) or from an RC switch (RCx_OPTION = 300 + NFFI_RC_SCR - 1, "Scripting1..8").
Nothing happens unless NFFI_ENABLE is 1; every refusal is said on the GCS.

The override is re-issued every loop with a short timeout, so if this script stops the motor
returns to the mixer within NFFI_HOLD_MS of the last refresh.
--]]

local MAV_SEVERITY = {EMERGENCY=0, ALERT=1, CRITICAL=2, ERROR=3, WARNING=4, NOTICE=5, INFO=6, DEBUG=7}

local PARAM_TABLE_KEY = 79
local PARAM_TABLE_PREFIX = "NFFI_"
assert(param:add_table(PARAM_TABLE_KEY, PARAM_TABLE_PREFIX, 13), "NFFI: could not add param table")

local function bind_add_param(name, idx, default_value)
    assert(param:add_param(PARAM_TABLE_KEY, idx, name, default_value), string.format("NFFI: could not add param %s", name))
    return Parameter(PARAM_TABLE_PREFIX .. name)
end

--[[
  // @Param: NFFI_ENABLE
  // @DisplayName: failure injection enable
  // @Description: 1 allows this script to force a motor's output; 0 refuses every request
  // @Values: 0:Disabled,1:Enabled
  // @User: Advanced
--]]
-- 0 by default, on SITL as on hardware: a script's defaults are what a fresh flight controller
-- runs with (a defaults-file line for it is ignored on first boot), and this one must be safe.
local NFFI_ENABLE = bind_add_param("ENABLE", 1, 0)
--[[
  // @Param: NFFI_MAX_MS
  // @DisplayName: longest injection
  // @Description: any request is cut to this duration
  // @Units: ms
  // @Range: 100 30000
  // @User: Advanced
--]]
local NFFI_MAX_MS = bind_add_param("MAX_MS", 2, 10000)
--[[
  // @Param: NFFI_RC_SCR
  // @DisplayName: RC switch scripting function
  // @Description: n uses the RC channel whose RCx_OPTION is 300+n-1 (Scripting n); 0 disables the switch
  // @Range: 0 8
  // @User: Advanced
--]]
local NFFI_RC_SCR = bind_add_param("RC_SCR", 3, 0)
--[[
  // @Param: NFFI_RC_MOT
  // @DisplayName: motor failed by the RC switch
  // @Description: ArduPilot motor number (1-based); motors 9-12 are SERVOn_FUNCTION 82-85
  // @Range: 1 12
  // @User: Advanced
--]]
local NFFI_RC_MOT = bind_add_param("RC_MOT", 4, 1)
--[[
  // @Param: NFFI_RC_EFF
  // @DisplayName: effectiveness left by the RC switch
  // @Description: 0 is a dead motor
  // @Range: 0 1
  // @User: Advanced
--]]
local NFFI_RC_EFF = bind_add_param("RC_EFF", 5, 0)
--[[
  // @Param: NFFI_RC_MS
  // @DisplayName: duration of an RC-switch injection
  // @Units: ms
  // @Range: 100 30000
  // @User: Advanced
--]]
local NFFI_RC_MS = bind_add_param("RC_MS", 6, 5000)
--[[
  // @Param: NFFI_HOLD_MS
  // @DisplayName: override timeout
  // @Description: each forced output lapses this long after its last refresh
  // @Units: ms
  // @Range: 20 500
  // @User: Advanced
--]]
local NFFI_HOLD_MS = bind_add_param("HOLD_MS", 7, 100)
-- Mailbox with nfft_mixer.lua (scripts do not share globals): request and result.
bind_add_param("REQ_ID", 8, 0)
bind_add_param("REQ_MOT", 9, 0)
bind_add_param("REQ_EFF", 10, 0)
bind_add_param("REQ_MS", 11, 0)
bind_add_param("RES_ID", 12, 0)
bind_add_param("RES", 13, 0)

local S = {APPLIED=0, MOTOR_COUNT=7, OUT_OF_BOUNDS=6, NOT_FINITE=5, DISABLED=9, BUSY=11}
local LOOP_MS = 20
-- SERVOn_FUNCTION of ArduPilot motor n (SRV_Channel.h): Motor1..8 are 33..40, but Motor9..12
-- were added later as 82..85 (41..44 are other functions).
local function motor_function(motor)
    if motor <= 8 then
        return 32 + motor
    end
    return 73 + motor
end

local active = nil       -- {motor, chan, pwm, until_ms, source}
local last_req_id = param:get("NFFI_REQ_ID") or 0
local last_switch = nil

local function finite(x)
    return x == x and x ~= math.huge and x ~= -math.huge
end

local function clamp(x, lo, hi)
    return math.min(math.max(x, lo), hi)
end

-- The PWM range ArduCopter's mixer outputs in (AP_MotorsMulticopter::get_pwm_output_min/max):
-- MOT_PWM_MIN/MAX when both are set and ordered, else the throttle channel's RC range.
local function pwm_range()
    local pmin, pmax = param:get("MOT_PWM_MIN") or 1000, param:get("MOT_PWM_MAX") or 2000
    if pmin > 0 and pmax > 0 and pmax > pmin then
        return pmin, pmax
    end
    local thr = math.floor(param:get("RCMAP_THROTTLE") or 3)
    return param:get("RC" .. thr .. "_MIN") or 1100, param:get("RC" .. thr .. "_MAX") or 1900
end

-- The PWM at which the motor gives `eff` times its hover thrust, through ArduCopter's own output
-- chain (AP_MotorsMulticopter::calc_thrust_to_pwm, AP_Motors_Thrust_Linearization): thrust
-- eff·MOT_THST_HOVER, inverted thrust curve (1−e)·r + e·r² (e = MOT_THST_EXPO), then
-- MOT_SPIN_MIN..MAX of the PWM range. Without that chain eff = 1 would leave ~40 % of hover
-- thrust. eff = 0 is a stopped motor: the bottom of the range, not MOT_SPIN_MIN's idle spin.
-- Battery voltage compensation (MOT_BAT_VOLT_MAX, off by default) is not applied.
-- src/model/output_chain.rs is the same chain in Rust; tests/lua_inject.rs holds them equal.
local function pwm_for(eff)
    local pmin, pmax = pwm_range()
    if eff <= 0 then
        return math.floor(pmin)
    end
    local spin_min = param:get("MOT_SPIN_MIN") or 0.15
    local spin_max = param:get("MOT_SPIN_MAX") or 0.95
    local expo = clamp(param:get("MOT_THST_EXPO") or 0.65, -1.0, 1.0)
    -- AP_MotorsMulticopter::get_throttle_hover clamps it to 0.125..0.6875.
    local hover = clamp(param:get("MOT_THST_HOVER") or 0.35, 0.125, 0.6875)
    local thrust = clamp(eff * hover, 0.0, 1.0)
    local ratio
    if expo == 0 then
        ratio = thrust
    else
        local disc = (1.0 - expo) * (1.0 - expo) + 4.0 * expo * thrust
        ratio = ((expo - 1.0) + math.sqrt(math.max(disc, 0.0))) / (2.0 * expo)
    end
    local actuator = spin_min + (spin_max - spin_min) * clamp(ratio, 0.0, 1.0)
    -- ArduPilot's int16 conversion truncates.
    return math.floor(pmin + (pmax - pmin) * actuator)
end

local function start(motor, eff, dur_ms, source, now)
    -- Read at every request, so a PARAM_SET takes effect without a reboot.
    if NFFI_ENABLE:get() < 1 then
        gcs:send_text(MAV_SEVERITY.WARNING, string.format("NFFI: refused (%s): NFFI_ENABLE is 0", source))
        return S.DISABLED
    end
    if not finite(eff) then return S.NOT_FINITE end
    if eff < 0 or eff > 1 or dur_ms <= 0 then return S.OUT_OF_BOUNDS end
    local chan = nil
    if motor >= 1 and motor <= 12 then
        chan = SRV_Channels:find_channel(motor_function(motor))
    end
    if chan == nil then
        gcs:send_text(MAV_SEVERITY.WARNING, string.format("NFFI: injection refused: no output for motor %d", motor))
        return S.MOTOR_COUNT
    end
    if active then
        return S.BUSY
    end
    local dur = math.min(math.floor(dur_ms), math.floor(NFFI_MAX_MS:get()))
    active = {motor = motor, chan = chan, pwm = pwm_for(eff), until_ms = now + dur, source = source}
    -- At most 50 characters (STATUSTEXT): motor <= 12, PWM 4 digits, duration <= 65535.
    gcs:send_text(MAV_SEVERITY.CRITICAL, string.format("NFFI: motor %d at %d us for %d ms (%s)",
        motor, active.pwm, dur, source))
    return S.APPLIED
end

local function stop(reason)
    if active then
        gcs:send_text(MAV_SEVERITY.CRITICAL, string.format("NFFI: motor %d released (%s)", active.motor, reason))
        active = nil
    end
end

local function poll_requests(now)
    local id = param:get("NFFI_REQ_ID")
    if id == nil or math.floor(id) == math.floor(last_req_id) then return end
    last_req_id = id
    local status = start(math.floor(param:get("NFFI_REQ_MOT") or 0), param:get("NFFI_REQ_EFF") or 0,
        param:get("NFFI_REQ_MS") or 0, "companion", now)
    param:set("NFFI_RES", status)
    param:set("NFFI_RES_ID", id)
end

local function poll_switch(now)
    local fn = math.floor(NFFI_RC_SCR:get())
    if fn < 1 then return end
    local pos = rc:get_aux_cached(300 + fn - 1)
    if pos == nil then return end
    if pos == 2 and last_switch ~= 2 then
        start(math.floor(NFFI_RC_MOT:get()), NFFI_RC_EFF:get(), NFFI_RC_MS:get(), "RC switch", now)
    elseif pos == 0 and active and active.source == "RC switch" then
        stop("RC switch low")
    end
    last_switch = pos
end

local function update()
    local now = millis():toint()
    poll_requests(now)
    poll_switch(now)
    if active then
        if NFFI_ENABLE:get() < 1 then
            stop("NFFI_ENABLE set to 0")
        elseif now >= active.until_ms then
            stop("time limit")
        else
            SRV_Channels:set_output_pwm_chan_timeout(active.chan, active.pwm, math.floor(NFFI_HOLD_MS:get()))
        end
    end
end

local function protected_wrapper()
    local ok, err = pcall(update)
    if not ok then
        -- STATUSTEXT carries 50 characters; ArduPilot would cut the rest anyway.
        gcs:send_text(MAV_SEVERITY.ERROR, string.sub("NFFI: internal error: " .. tostring(err), 1, 50))
        active = nil
        return protected_wrapper, 1000
    end
    return protected_wrapper, LOOP_MS
end

gcs:send_text(MAV_SEVERITY.INFO, string.format("NFFI: failure injection %s", NFFI_ENABLE:get() > 0 and "ENABLED" or "disabled"))
return protected_wrapper, LOOP_MS
