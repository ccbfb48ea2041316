"""A pymavlink ground station that flies one motor failure on `nfft sim` (or SITL): optionally
fits the parachute (CHUTE_ENABLED 1), takes off in GUIDED to ALT, hovers, kills MOTOR by
SIM_ENGINE_FAIL, and records for SECONDS what follows (texts, altitude, the autopilot's mode
changes). Prints one JSON report, in vehicle time (the last ATTITUDE's time_boot_ms before each
message).

usage: frame_gcs.py HOST:PORT ALT MOTOR SECONDS [--chute] [--wait-text TEXT]
"""
import json
import sys
import time

from pymavlink import mavutil

addr, alt, motor, seconds = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
chute = "--chute" in sys.argv
wait_text = sys.argv[sys.argv.index("--wait-text") + 1] if "--wait-text" in sys.argv else None
m = mavutil.mavlink_connection(f"udpout:{addr}", source_system=255, source_component=190)
report = {"texts": [], "altitude": [], "modes": []}
now_ms = 0


def pump(timeout=0.5):
    """One message; keeps the vehicle clock and the texts."""
    global now_ms
    msg = m.recv_match(blocking=True, timeout=timeout)
    if msg is None:
        return None
    t = msg.get_type()
    if t == "ATTITUDE":
        now_ms = msg.time_boot_ms
    elif t == "STATUSTEXT":
        report["texts"].append([now_ms, msg.get_srcComponent(), msg.text])
    elif t == "LOCAL_POSITION_NED":
        report["altitude"].append([now_ms, -msg.z])
    elif t == "HEARTBEAT" and msg.get_srcComponent() == 1:
        if not report["modes"] or report["modes"][-1][1] != msg.custom_mode:
            report["modes"].append([now_ms, msg.custom_mode])
    return msg


def cmd(command, *params):
    p = list(params) + [0] * (7 - len(params))
    m.mav.command_long_send(1, 1, command, 0, *p)
    deadline = time.time() + 3
    while time.time() < deadline:
        msg = pump()
        if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == command:
            return msg.result
    return None


def param_set(name, value):
    m.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    deadline = time.time() + 3
    while time.time() < deadline:
        msg = pump()
        if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name:
            return msg.param_value
    return None


m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
hb = m.wait_heartbeat(timeout=10)
report["heartbeat_type"] = None if hb is None else hb.type
report["interval_attitude"] = cmd(511, 30, 5000)
report["interval_local_pos"] = cmd(511, 32, 20000)
if wait_text is not None:
    deadline = time.time() + 30
    while time.time() < deadline and not any(wait_text in x[2] for x in report["texts"]):
        pump()
    report["waited_for"] = any(wait_text in x[2] for x in report["texts"])
if chute:
    report["chute_enabled"] = param_set("CHUTE_ENABLED", 1.0)
report["mode_guided"] = cmd(176, 1, 4)
report["arm"] = cmd(400, 1)
report["takeoff"] = cmd(22, 0, 0, 0, 0, 0, 0, alt)
deadline = time.time() + 60
start_ms = None
while time.time() < deadline:
    pump()
    a = report["altitude"][-1][1] if report["altitude"] else 0.0
    if abs(a - alt) < 0.3 and start_ms is None:
        start_ms = now_ms
    # Settled for 3 s of vehicle time.
    if start_ms is not None and now_ms - start_ms > 3000:
        break
report["hover_altitude_m"] = report["altitude"][-1][1] if report["altitude"] else None
param_set("SIM_ENGINE_MUL", 0.0)
before = now_ms
report["engine_fail_ack"] = param_set("SIM_ENGINE_FAIL", float(1 << (motor - 1)))
report["onset_ms"] = before
end = time.time() + 60
while time.time() < end and now_ms - before < seconds * 1000:
    pump()
print(json.dumps(report), flush=True)
