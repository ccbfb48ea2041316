"""A ground station on one of MAVProxy's outputs, as a pilot's would be: records what the
autopilot's own component (1/1) says, as JSON lines in OUT, flushed as they come, until killed.

- {"text": ..., "severity": n, "after_ms": t, "before_ms": t}: a STATUSTEXT between the vehicle
  times of the telemetry before and after it (one link, one order);
- {"nvf": name, "value": v, "t_ms": time_boot_ms}: a NAMED_VALUE_FLOAT.

usage: mavproxy_gcs.py PORT OUT
"""
import json
import sys

from pymavlink import mavutil

port, out = int(sys.argv[1]), sys.argv[2]
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254, source_component=190)
f = open(out, "w")
last_ms = 0
waiting = []  # texts whose before_ms is the next telemetry's time


def emit(d):
    f.write(json.dumps(d) + "\n")
    f.flush()


while True:
    msg = m.recv_match(blocking=True, timeout=1.0)
    if msg is None or msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
        continue
    t = msg.get_type()
    if t == "STATUSTEXT":
        waiting.append({"text": msg.text, "severity": msg.severity, "after_ms": last_ms})
    elif t == "NAMED_VALUE_FLOAT":
        emit({"nvf": msg.name, "value": msg.value, "t_ms": msg.time_boot_ms})
    elif hasattr(msg, "time_boot_ms"):
        last_ms = msg.time_boot_ms
        for w in waiting:
            w["before_ms"] = last_ms
            emit(w)
        waiting = []
