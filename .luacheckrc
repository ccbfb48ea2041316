-- luacheck configuration for lua/: ArduPilot's scripting engine is Lua 5.3 and provides
-- these globals (libraries/AP_Scripting/docs/docs.lua). Only what the scripts use is listed,
-- so a typo in a binding name is still caught.
std = "lua53"
max_line_length = 130
read_globals = {
    "Motors_dynamic", "motor_factor_table", "poscontrol", "Vector3f", "Parameter",
    "param", "gcs", "serial", "mavlink", "SRV_Channels", "rc", "arming",
    "millis", "micros", "logger",
}
files["tests/data/channel_vectors.lua"] = { max_line_length = false }
