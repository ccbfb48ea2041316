"""A pymavlink ground station against `nfft sim`: modes, arming, take-off, parameters,
message intervals and the SIM_ENGINE failure parameters. Prints one JSON report.

usage: sim_gcs.py HOST:PORT
"""
import json
import sys
import time

from pymavlink import mavutil

addr = sys.argv[1]
m = mavutil.mavlink_connection(f"udpout:{addr}", source_system=255, source_component=190)
report = {}


def ack(command, timeout=3.0):
    msg = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout)
    while msg is not None and msg.command != command:
        msg = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=timeout)
    return None if msg is None else msg.result


def cmd(command, *params):
    p = list(params) + [0] * (7 - len(params))
    m.mav.command_long_send(1, 1, command, 0, *p)
    return ack(command)


def param(name):
    m.mav.param_request_read_send(1, 1, name.encode(), -1)
    deadline = time.time() + 3
    while time.time() < deadline:
        v = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if v is not None and v.param_id == name:
            return v.param_value
    return None


m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
hb = m.wait_heartbeat(timeout=10)
report["heartbeat_type"] = None if hb is None else hb.type
report["autopilot"] = None if hb is None else hb.autopilot
report["interval_attitude"] = cmd(511, 30, 5000)  # ATTITUDE at 200 Hz
report["interval_local_pos"] = cmd(511, 32, 20000)
report["interval_400hz_refused"] = cmd(511, 30, 2500)
report["interval_esc58_alone_refused"] = cmd(511, 11031, 20000)
report["interval_esc14"] = cmd(511, 11030, 20000)
report["frame_class"] = param("FRAME_CLASS")
report["servo8_function"] = param("SERVO8_FUNCTION")
report["script_param_nfft_enable"] = param("NFFT_ENABLE")
report["mode_guided"] = cmd(176, 1, 4)
report["arm"] = cmd(400, 1)
report["takeoff"] = cmd(22, 0, 0, 0, 0, 0, 0, 10)

# Count ATTITUDE over a window of vehicle time, and watch the climb.
first = last = None
n_att = 0
esc58 = 0
z = None
deadline = time.time() + 20
while time.time() < deadline:
    msg = m.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "ESC_TELEMETRY_5_TO_8"], blocking=True, timeout=1)
    if msg is None:
        continue
    t = msg.get_type()
    if t == "ATTITUDE":
        n_att += 1
        first = msg.time_boot_ms if first is None else first
        last = msg.time_boot_ms
    elif t == "LOCAL_POSITION_NED":
        z = msg.z
    elif t == "ESC_TELEMETRY_5_TO_8":
        esc58 += 1
    if last is not None and first is not None and last - first > 15000:
        break
report["attitude_rate_hz"] = None if last == first else n_att / ((last - first) / 1000.0)
report["esc58_messages"] = esc58
report["altitude_m"] = None if z is None else -z

# Kill motor 1 the way SITL does, and see the PARAM_VALUE acknowledgement.
m.mav.param_set_send(1, 1, b"SIM_ENGINE_MUL", 0.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
m.mav.param_set_send(1, 1, b"SIM_ENGINE_FAIL", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
acked = None
deadline = time.time() + 3
while time.time() < deadline and acked is None:
    v = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
    if v is not None and v.param_id == "SIM_ENGINE_FAIL":
        acked = v.param_value
report["sim_engine_fail_ack"] = acked
# PARAM_SET of an unknown name is ignored, as ArduPilot does: no PARAM_VALUE comes back.
m.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
v = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.5)
report["unknown_param_echo"] = None if v is None else v.param_id
report["mode_land"] = cmd(176, 1, 9)
print(json.dumps(report), flush=True)
