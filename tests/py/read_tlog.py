#!/usr/bin/env python3
"""Reads a .tlog with pymavlink (as MAVExplorer does) and prints one JSON summary."""
import json
import os
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

path = sys.argv[1]
log = mavutil.mavlink_connection(path, dialect="ardupilotmega")
by_type = {}
sources = {}
bad = 0
first = last = None
while True:
    msg = log.recv_msg()
    if msg is None:
        break
    kind = msg.get_type()
    if kind == "BAD_DATA":
        bad += 1
        continue
    by_type[kind] = by_type.get(kind, 0) + 1
    src = "%d/%d" % (msg.get_srcSystem(), msg.get_srcComponent())
    sources[src] = sources.get(src, 0) + 1
    ts = getattr(msg, "_timestamp", None)
    if ts is not None:
        first = ts if first is None else min(first, ts)
        last = ts if last is None else max(last, ts)
print(json.dumps({"messages": sum(by_type.values()), "by_type": by_type, "sources": sources,
                  "bad": bad, "first_timestamp_s": first, "last_timestamp_s": last}))
