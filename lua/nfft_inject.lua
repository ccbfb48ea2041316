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
  // @Description: ArduPilot motor number (1-based)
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
local FIRST_MOTOR_FUNCTION = 33 -- SERVOn_FUNCTION 33..44 are Motor1..Motor12

local active = nil       -- {motor, chan, pwm, until_ms, source}
local last_req_id = param:get("NFFI_REQ_ID") or 0
local last_switch = nil

local function finite(x)
    return x == x and x ~= math.huge and x ~= -math.huge
end

-- The PWM that leaves `eff` of the motor's hover thrust: MOT_PWM_MIN plus eff times the hover
-- throttle's share of the PWM range (linear in PWM; exact for eff = 0, the dead motor).
local function pwm_for(eff)
    local pmin = param:get("MOT_PWM_MIN") or 1000
    local pmax = param:get("MOT_PWM_MAX") or 2000
    if pmin <= 0 then pmin = 1000 end
    if pmax <= pmin then pmax = 2000 end
    local hover = param:get("MOT_THST_HOVER") or 0.35
    return math.floor(pmin + eff * hover * (pmax - pmin) + 0.5)
end

local function start(motor, eff, dur_ms, source, now)
    if NFFI_ENABLE:get() < 1 then
        gcs:send_text(MAV_SEVERITY.WARNING, string.format("NFFI: injection refused (%s): NFFI_ENABLE is 0", source))
        return S.DISABLED
    end
    if not finite(eff) then return S.NOT_FINITE end
    if eff < 0 or eff > 1 or dur_ms <= 0 then return S.OUT_OF_BOUNDS end
    local chan = SRV_Channels:find_channel(FIRST_MOTOR_FUNCTION + motor - 1)
    if motor < 1 or motor > 12 or chan == nil then
        gcs:send_text(MAV_SEVERITY.WARNING, string.format("NFFI: injection refused: no output for motor %d", motor))
        return S.MOTOR_COUNT
    end
    if active then
        return S.BUSY
    end
    local dur = math.min(math.floor(dur_ms), math.floor(NFFI_MAX_MS:get()))
    active = {motor = motor, chan = chan, pwm = pwm_for(eff), until_ms = now + dur, source = source}
    gcs:send_text(MAV_SEVERITY.CRITICAL, string.format("NFFI: motor %d forced to %d us for %d ms (%s)",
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
        gcs:send_text(MAV_SEVERITY.ERROR, "NFFI: internal error: " .. tostring(err))
        active = nil
        return protected_wrapper, 1000
    end
    return protected_wrapper, LOOP_MS
end

gcs:send_text(MAV_SEVERITY.INFO, string.format("NFFI: failure injection %s", NFFI_ENABLE:get() > 0 and "ENABLED" or "disabled"))
return protected_wrapper, LOOP_MS
