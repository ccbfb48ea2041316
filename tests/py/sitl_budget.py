#!/usr/bin/env python3
"""The Lua scripts' instruction budget on a real ArduCopter SITL.

AP_Scripting gives each run of a script (its load, then each callback) SCR_VM_I_COUNT VM
instructions and removes the script outright past that. This starts a fresh SITL (-w) with
params/sitl-octa.parm and lua/*.lua, with SCR_VM_I_COUNT set in an extra defaults file, drives
a scenario through the scripts, and says whether both scripts survived. Bisecting
SCR_VM_I_COUNT (>= 1000, ArduPilot's clamp) per scenario gives that scenario's peak: the
smallest budget a script survives is one more than the most instructions any of its runs used
(load included, since every trial boots).

  sitl_budget.py trial SCENARIO VM     one fresh SITL, exit 0 if the scripts survived
  sitl_budget.py bisect [SCENARIO...]  the smallest surviving SCR_VM_I_COUNT per scenario
  sitl_budget.py checks                default budget: arms in GUIDED with FRAME_CLASS 17, and
                                       TUNNEL routing (target_system 1 acked, 42 not)

Options: --instance N (1..3; ports 5760+10N...), --speedup S, --sitl PATH (default
$NFFT_SITL or ../shared/sitl/bin/arducopter), --json for machine-readable output.
Scenarios: load, full_ff, burst, garbage, inject.

Frames are built here from docs/channel.md (zlib.crc32 is CRC-32/ISO-HDLC), independently of
the Rust encoder, and sent as TUNNEL over SERIAL0 and as a byte stream on SERIAL2 (the
scripting port, SERIAL2_PROTOCOL 28 in sitl-octa.parm).
"""
import argparse
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import zlib

import contextlib
import io

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHARED = os.path.normpath(os.path.join(ROOT, "..", "shared", "sitl"))
VM_MIN, VM_DEFAULT = 1000, 10000

# --- frames (docs/channel.md) -------------------------------------------------------------

K_MIXER, K_FF, K_INJECT, K_HEARTBEAT = 0x01, 0x02, 0x03, 0x04
K_ACK, K_HEALTH = 0x81, 0x82


def frame(kind, seq, payload=b""):
    body = struct.pack("<BBBB", 1, kind, seq & 0xFF, len(payload)) + payload
    return b"\xfa" + body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def pack12(a, b):
    return struct.pack("<I", (a & 0xFFF) | ((b & 0xFFF) << 12))[:3]


def mixer_full_ff(seq, k=0.0):
    """A whole plus-octa table with feed-forward (75 bytes, the heaviest frame an octa applies):
    every factor is non-zero so every row is decoded, bounds-checked and loaded."""
    flags, base, mask, exps = 0x03, 0, 0xFF, 0
    out = struct.pack("<BBHH", flags, base, mask, exps)
    for i in range(8):
        t = int((0.95 - 0.01 * i - k) * 2048)
        r, p, y = 700 - 90 * i, -650 + 80 * i, (1 if i % 2 else -1) * 1000
        out += pack12(t, r) + pack12(p, y)
    out += struct.pack("<fff", 0.25, -0.5, 0.1)
    return frame(K_MIXER, seq, out)


def parse_frames(buf):
    """Cuts replies out of a byte stream; returns (frames, rest)."""
    out = []
    while True:
        i = buf.find(b"\xfa")
        if i < 0:
            return out, b""
        buf = buf[i:]
        if len(buf) < 5:
            return out, buf
        n = buf[4]
        if n > 119:
            buf = buf[1:]
            continue
        if len(buf) < 9 + n:
            return out, buf
        body, crc = buf[1:5 + n], struct.unpack("<I", buf[5 + n:9 + n])[0]
        if zlib.crc32(body) & 0xFFFFFFFF == crc:
            out.append((body[1], body[2], body[4:]))
            buf = buf[9 + n:]
        else:
            buf = buf[1:]


# --- SITL ---------------------------------------------------------------------------------

class Sitl:
    def __init__(self, binary, instance, speedup, vm, extra=None, keep=False):
        self.instance, self.keep = instance, keep
        self.dir = tempfile.mkdtemp(prefix=f"nfft-budget-I{instance}-", dir="/tmp")
        os.makedirs(os.path.join(self.dir, "scripts"))
        for name in sorted(os.listdir(os.path.join(ROOT, "lua"))):
            if name.endswith(".lua"):
                shutil.copy(os.path.join(ROOT, "lua", name), os.path.join(self.dir, "scripts"))
        extra_parm = os.path.join(self.dir, "EXTRA.parm")
        with open(extra_parm, "w") as f:
            f.write(f"SCR_VM_I_COUNT {vm}\n")
            for k, v in (extra or {}).items():
                f.write(f"{k} {v}\n")
        defaults = ",".join([
            os.path.join(SHARED, "default_params", "copter.parm"),
            os.path.join(SHARED, "default_params", "copter-octa.parm"),
            os.path.join(ROOT, "params", "sitl-octa.parm"),
            extra_parm,
        ])
        self.log = open(os.path.join(self.dir, "sitl.out"), "w")
        self.proc = subprocess.Popen(
            [binary, "--model", "octa", "--speedup", str(speedup), f"-I{instance}", "-w",
             "--defaults", defaults, "--serial0", "tcp:0"],
            cwd=self.dir, stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)
        base = 5760 + 10 * instance
        self.gcs = self._connect(f"tcp:127.0.0.1:{base}")
        self.texts = []
        self.tunnel_frames = []
        self.boot_ms = 0
        self.serial = None
        self.serial_port = base + 3
        self.serial_rx = b""
        self.serial_frames = []

    def _connect(self, addr):
        deadline = time.time() + 30
        while True:
            try:
                # mavtcp retries a refused connect itself, printing each try on stdout.
                with contextlib.redirect_stdout(io.StringIO()):
                    return mavutil.mavlink_connection(addr, source_system=255, source_component=190,
                                                      autoreconnect=False, dialect="ardupilotmega")
            except OSError:
                if time.time() > deadline or self.proc.poll() is not None:
                    raise RuntimeError(f"SITL did not open {addr}; see {self.dir}/sitl.out")
                time.sleep(0.1)

    def open_serial(self):
        deadline = time.time() + 20
        while self.serial is None:
            try:
                self.serial = socket.create_connection(("127.0.0.1", self.serial_port), timeout=1)
                self.serial.setblocking(False)
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.1)

    def close(self):
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        self.log.close()
        if not self.keep:
            shutil.rmtree(self.dir, ignore_errors=True)

    # Everything below runs on vehicle time (SYSTEM_TIME / time_boot_ms of what arrives).
    def pump(self, wall_s=0.05):
        end = time.time() + wall_s
        while True:
            m = self.gcs.recv_match(blocking=True, timeout=max(0.0, end - time.time()))
            if m is not None:
                self._on(m)
            if self.serial is not None:
                try:
                    data = self.serial.recv(4096)
                    if data:
                        self.serial_rx += data
                        got, self.serial_rx = parse_frames(self.serial_rx)
                        self.serial_frames += got
                except BlockingIOError:
                    pass
            if time.time() >= end:
                return

    def _on(self, m):
        t = m.get_type()
        if hasattr(m, "time_boot_ms") and m.get_srcComponent() == 1:
            self.boot_ms = max(self.boot_ms, m.time_boot_ms)
        if t == "STATUSTEXT":
            self.texts.append((self.boot_ms, m.severity, m.text))
        elif t == "TUNNEL" and m.payload_type == 0:
            got, _ = parse_frames(bytes(m.payload[:m.payload_length]))
            self.tunnel_frames += [(self.boot_ms, m.target_system, f) for f in got]

    def heartbeat(self):
        self.gcs.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait(self, vehicle_s, until=None, wall_limit=120):
        """Pumps for vehicle_s seconds of vehicle time (or until `until()`), heartbeating."""
        start, wall0, last_hb = self.boot_ms, time.time(), 0
        while self.boot_ms - start < vehicle_s * 1000:
            if time.time() - last_hb > 0.5:
                self.heartbeat()
                last_hb = time.time()
            self.pump(0.05)
            if until is not None and until():
                return True
            if time.time() - wall0 > wall_limit or self.proc.poll() is not None:
                break
        return until() if until is not None else True

    def has_text(self, needle):
        return any(needle in t for _, _, t in self.texts)

    def send_tunnel(self, frames, target_system=1, source=(1, 191)):
        """Sends as the companion (the vehicle's sysid, component 191) unless `source` says
        otherwise: nfft_mixer.lua refuses TUNNEL frames from anyone else (NFFT_CSYS/NFFT_CCMP)."""
        mav_ = self.gcs.mav
        saved = (mav_.srcSystem, mav_.srcComponent)
        mav_.srcSystem, mav_.srcComponent = source
        try:
            for f in frames:
                payload = list(f + bytes(128 - len(f)))
                mav_.tunnel_send(target_system, 1, 0, len(f), payload)
        finally:
            mav_.srcSystem, mav_.srcComponent = saved

    def set_param(self, name, value):
        self.gcs.mav.param_set_send(1, 1, name.encode(), float(value),
                                    mav.MAV_PARAM_TYPE_REAL32)

    def acks(self):
        """(seq, kind, status) of every ack that came back over TUNNEL."""
        return [tuple(p) for _, _, (kind, _, p) in self.tunnel_frames if kind == K_ACK and len(p) == 3]

    def serial_acks(self):
        return [tuple(p) for kind, _, p in self.serial_frames if kind == K_ACK and len(p) == 3]

    def died(self):
        return [t for _, _, t in self.texts if "exceeded time limit" in t or "Lua:" in t]


BOOT_TEXTS = ("NFFT: mixer ready", "NFFI: failure injection")


def boot(s):
    ok = s.wait(60, until=lambda: all(s.has_text(t) for t in BOOT_TEXTS) or s.died())
    return ok and not s.died()


def alive(s, seq):
    """Both scripts still run: the mixer acks a fresh heartbeat and nothing reported an overrun."""
    s.send_tunnel([frame(K_HEARTBEAT, seq)])
    ok = s.wait(3, until=lambda: (seq, K_HEARTBEAT, 0) in s.acks() or bool(s.died()))
    s.wait(1.5)  # ArduPilot repeats a script's error; give the other script time to report one
    return ok and (seq, K_HEARTBEAT, 0) in s.acks() and not s.died()


def scenario_load(s):
    return alive(s, 1)


def scenario_full_ff(s):
    s.send_tunnel([mixer_full_ff(1)])
    s.wait(2, until=lambda: (1, K_MIXER, 0) in s.acks() or bool(s.died()))
    return (1, K_MIXER, 0) in s.acks() and alive(s, 2)


def scenario_burst(s):
    """Eight whole tables with feed-forward on each transport, written back to back so that
    several wait in one 10 ms loop on serial and TUNNEL together (the TUNNEL queue is 25 deep).
    Every frame must be answered: applied, or stale where the other transport's newer one won."""
    s.open_serial()
    s.send_tunnel([frame(K_HEARTBEAT, 1)])  # the TUNNEL peer, so replies go out on both
    s.wait(1, until=lambda: (1, K_HEARTBEAT, 0) in s.acks())
    serial = b"".join(mixer_full_ff(10 + i, 0.001 * i) for i in range(8))
    tunnel = [mixer_full_ff(30 + i, 0.001 * i) for i in range(8)]
    s.serial.sendall(serial)
    s.send_tunnel(tunnel)
    want = {10 + i for i in range(8)} | {30 + i for i in range(8)}

    def answered():
        got = {a[0] for a in s.acks() if a[1] == K_MIXER} | {a[0] for a in s.serial_acks() if a[1] == K_MIXER}
        return want <= got
    s.wait(3, until=lambda: answered() or bool(s.died()))
    return answered() and alive(s, 60)


def scenario_garbage(s):
    """A kilobyte of markers and false starts on the UART (lengths above 119, and plausible
    lengths whose CRC fails), with a valid frame behind them: the marker hunt and the failed
    CRCs are bounded per loop, and the frame still gets through."""
    s.open_serial()
    junk = b"\xfa" * 512 + b"".join(b"\xfa\x01\x01\x00\x77" + bytes(range(i, i + 10)) for i in range(0, 240, 10))
    s.serial.sendall(junk + mixer_full_ff(5))
    # A false start with a plausible length waits for its bytes, as on any byte stream: the
    # heartbeats a companion sends every 100 ms push it through.
    seq = 6
    while seq < 40 and not any(a[0] == 5 for a in s.serial_acks()) and not s.died():
        s.serial.sendall(frame(K_HEARTBEAT, seq))
        seq += 1
        s.wait(0.1)
    return any(a[0] == 5 and a[2] == 0 for a in s.serial_acks()) and alive(s, seq)


def scenario_inject(s):
    """NFFI_ENABLE is 0 on a fresh start (the .parm line is ignored): refused; after a PARAM_SET
    to 1 the same request starts an injection, without a reboot."""
    s.send_tunnel([frame(K_INJECT, 1, struct.pack("<BfH", 3, 0.5, 300))])
    s.wait(2, until=lambda: any(a[0] == 1 for a in s.acks()) or bool(s.died()))
    refused = (1, K_INJECT, 9) in s.acks()
    s.set_param("NFFI_ENABLE", 1)
    s.wait(1)
    s.send_tunnel([frame(K_INJECT, 2, struct.pack("<BfH", 3, 0.5, 300))])
    s.wait(2, until=lambda: any(a[0] == 2 for a in s.acks()) or bool(s.died()))
    applied = (2, K_INJECT, 0) in s.acks()
    s.wait(1)
    if not (refused and applied):
        print(f"  inject: refused={refused} applied={applied} acks={s.acks()}", file=sys.stderr)
    return refused and applied and alive(s, 3)


SCENARIOS = {"load": scenario_load, "full_ff": scenario_full_ff, "burst": scenario_burst,
             "garbage": scenario_garbage, "inject": scenario_inject}


def set_budget(s, vm):
    """SCR_VM_I_COUNT by PARAM_SET: lua_scripts::reset_loop_overtime reads it before every run,
    so from the next run on the scripts have `vm` instructions, while their load had the default."""
    got = []

    def seen():
        m = s.gcs.messages.get("PARAM_VALUE")
        if m is not None and m.param_id == "SCR_VM_I_COUNT":
            got.append(m.param_value)
        return bool(got) and int(got[-1]) == vm
    s.set_param("SCR_VM_I_COUNT", vm)
    ok = s.wait(3, until=seen)
    s.wait(0.5)
    return ok


def trial(args, scenario, vm):
    """Scenario "load" boots with SCR_VM_I_COUNT = vm in the defaults; the others boot with the
    default budget and lower it by PARAM_SET before they start, so their figure is the peak of
    their own callbacks, not the load's."""
    at_load = scenario == "load"
    s = Sitl(args.sitl, args.instance, args.speedup, vm if at_load else VM_DEFAULT, keep=args.keep)
    try:
        ok = boot(s) and (at_load or set_budget(s, vm)) and SCENARIOS[scenario](s)
        if args.verbose:
            for t in s.texts:
                print(f"    {t[0]:>8} {t[2]}", file=sys.stderr)
        return ok, s.died()
    finally:
        s.close()


def bisect(args, scenario):
    """Smallest SCR_VM_I_COUNT in [1000, 10000] at which the scenario survives, to `step`."""
    ok, died = trial(args, scenario, VM_DEFAULT)
    if not ok:
        return {"scenario": scenario, "survives_default": False, "died": died}
    lo, hi = VM_MIN - 1, VM_DEFAULT  # lo fails (or is below the clamp), hi survives
    ok, _ = trial(args, scenario, VM_MIN)
    if ok:
        return {"scenario": scenario, "survives_default": True, "min_vm": VM_MIN,
                "peak": f"< {VM_MIN}"}
    lo = VM_MIN
    while hi - lo > args.step:
        mid = (lo + hi) // 2
        ok, died = trial(args, scenario, mid)
        print(f"  {scenario}: SCR_VM_I_COUNT {mid}: {'survived' if ok else 'died ' + str(died[:1])}",
              file=sys.stderr)
        if ok:
            hi = mid
        else:
            lo = mid
    return {"scenario": scenario, "survives_default": True, "min_vm": hi,
            "peak_between": [lo, hi - 1]}


def checks(args):
    """At the default budget: FRAME_CLASS 17 arms in GUIDED after EKF settling, and a TUNNEL
    frame addressed to system 1 is acked while one addressed to system 42 is not."""
    s = Sitl(args.sitl, args.instance, args.speedup, VM_DEFAULT, keep=args.keep)
    out = {}
    try:
        out["boot"] = boot(s)
        s.send_tunnel([frame(K_HEARTBEAT, 1)], target_system=42)
        s.send_tunnel([frame(K_HEARTBEAT, 2)], target_system=1)
        s.wait(2, until=lambda: any(a[0] == 2 for a in s.acks()))
        s.wait(1)
        acked = {a[0] for a in s.acks()}
        out["tunnel_target_1_acked"] = 2 in acked
        out["tunnel_target_42_acked"] = 1 in acked
        out["acks_addressed_to"] = sorted({f[1] for f in s.tunnel_frames})
        guided = s.gcs.mode_mapping()["GUIDED"] if s.gcs.mode_mapping() else 4
        armed, t_arm = False, None
        t0 = s.boot_ms
        while s.boot_ms - t0 < 120_000 and not armed and s.proc.poll() is None:
            s.gcs.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0,
                                        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, guided, 0, 0, 0, 0, 0)
            s.gcs.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            s.wait(1)
            hb = s.gcs.messages.get("HEARTBEAT")
            for m in [s.gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)]:
                if m is not None and m.get_srcComponent() == 1:
                    hb = m
            if hb is not None and hb.get_srcComponent() == 1 and \
                    hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == guided:
                armed, t_arm = True, s.boot_ms
        out["armed_guided"] = armed
        out["armed_at_vehicle_s"] = None if t_arm is None else t_arm / 1000
        out["arm_texts"] = sorted({t for _, _, t in s.texts if "Arm" in t or "PreArm" in t})[:8]
        out["frame_class_17_texts"] = [t for _, _, t in s.texts if "Check frame class" in t][:1]
        out["script_errors"] = s.died()
        return out
    finally:
        s.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cmd", choices=["trial", "bisect", "checks"])
    ap.add_argument("rest", nargs="*")
    ap.add_argument("--instance", type=int, default=1, choices=[1, 2, 3])
    ap.add_argument("--speedup", type=float, default=5)
    ap.add_argument("--sitl", default=os.environ.get("NFFT_SITL", os.path.join(SHARED, "bin", "arducopter")))
    ap.add_argument("--step", type=int, default=50)
    ap.add_argument("--keep", action="store_true", help="keep the scratch directory")
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if not os.path.exists(args.sitl):
        sys.exit(f"no SITL binary at {args.sitl} (set NFFT_SITL)")
    if args.cmd == "trial":
        scenario, vm = args.rest[0], int(args.rest[1])
        ok, died = trial(args, scenario, vm)
        print(json.dumps({"scenario": scenario, "vm": vm, "survived": ok, "died": died}))
        sys.exit(0 if ok else 1)
    if args.cmd == "bisect":
        res = [bisect(args, sc) for sc in (args.rest or list(SCENARIOS))]
        print(json.dumps(res, indent=None if args.json else 2))
        sys.exit(0 if all(r["survives_default"] for r in res) else 1)
    res = checks(args)
    print(json.dumps(res, indent=2))
    ok = res["boot"] and res["armed_guided"] and res["tunnel_target_1_acked"] and not res["tunnel_target_42_acked"]
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
