"""Listens to a vehicle as a ground station for a while and prints, as one JSON line, every
STATUSTEXT it sent (the autopilot's and the scripts' alike).

usage: texts.py HOST:PORT SECONDS
"""
import json
import sys
import time

from pymavlink import mavutil

addr, seconds = sys.argv[1], float(sys.argv[2])
m = mavutil.mavlink_connection(f"udpout:{addr}", source_system=255, source_component=190)
print("READY " + addr, flush=True)
texts = []
t0 = time.time()
last_heartbeat = 0.0
while time.time() - t0 < seconds:
    # A UDP peer of `nfft sim` gets telemetry once it has sent something, and keeps it while
    # it stays heard.
    if time.time() - last_heartbeat >= 1.0:
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        last_heartbeat = time.time()
    msg = m.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
    if msg is not None:
        texts.append({"wall_s": round(time.time() - t0, 3), "text": msg.text})
print(json.dumps({"texts": texts}), flush=True)
