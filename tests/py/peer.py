#!/usr/bin/env python3
"""A pymavlink peer for nfft's interop tests: a stand-in flight controller built on pymavlink.

It answers as ArduCopter does for what the bridge uses (HEARTBEAT, SET_MESSAGE_INTERVAL with
COMMAND_ACK, PARAM_REQUEST_READ with PARAM_VALUE, streams at the requested interval), and can
blast numbered telemetry interleaved with junk the bridge must reject and count.

All encoding and decoding here is pymavlink's. It prints `READY <info>` once listening and one
JSON report when it ends: on a STATUSTEXT containing "nfft test done", or after --duration.
"""
import argparse
import json
import os
import select
import socket
import struct
import sys
import time
import tty

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

PARAMS = {
    "FRAME_CLASS": 17.0,
    "FRAME_TYPE": 0.0,
    "SCR_ENABLE": 1.0,
    "MOT_PWM_MIN": 1000.0,
    "MOT_PWM_MAX": 2000.0,
    "MOT_SPIN_MIN": 0.15,
    "MOT_SPIN_MAX": 0.95,
    "MOT_THST_EXPO": 0.65,
    "NFFT_ENABLE": 1.0,
}
for n in range(1, 17):
    PARAMS["SERVO%d_FUNCTION" % n] = float(32 + n) if n <= 8 else 0.0


class Port:
    """Bytes in and out over udpin, tcpin or a PTY master."""

    def __init__(self, spec):
        self.kind = spec.split(":")[0]
        self.peer = None
        if self.kind == "udpin":
            host, port = spec.split(":")[1:]
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind((host, int(port)))
            self.fd = self.sock.fileno()
            self.info = "%s:%d" % self.sock.getsockname()
        elif self.kind == "tcpin":
            host, port = spec.split(":")[1:]
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((host, int(port)))
            self.listener.listen(1)
            self.sock = None
            self.fd = self.listener.fileno()
            self.info = "%s:%d" % self.listener.getsockname()
        elif self.kind == "pty":
            self.master, self.slave = os.openpty()
            # Raw, so the line discipline does not rewrite 0x0d or echo our frames back.
            tty.setraw(self.slave)
            tty.setraw(self.master)
            self.fd = self.master
            self.info = os.ttyname(self.slave)
        else:
            raise SystemExit("unknown link " + spec)

    def recv(self, timeout):
        r, _, _ = select.select([self.fd], [], [], timeout)
        if not r:
            return b""
        if self.kind == "udpin":
            data, self.peer = self.sock.recvfrom(65536)
            return data
        if self.kind == "tcpin":
            if self.sock is None:
                self.sock, self.peer = self.listener.accept()
                self.fd = self.sock.fileno()
                return b""
            data = self.sock.recv(65536)
            if not data:
                raise EOFError
            return data
        try:
            data = os.read(self.master, 65536)
        except OSError:
            return b""
        if data:
            self.peer = "pty"
        return data

    def can_send(self):
        # Speak only once spoken to, on every kind of link (SITL does the same with STATUSTEXT);
        # on a PTY this also keeps frames out of the buffer before the bridge opens its end.
        return self.peer is not None

    def send(self, data):
        if self.kind == "udpin":
            if self.peer is not None:
                self.sock.sendto(data, self.peer)
        elif self.kind == "tcpin":
            if self.sock is not None:
                self.sock.sendall(data)
        else:
            os.write(self.master, data)


def no_stx_after_start(frame):
    return 0xFD not in frame[1:] and 0xFE not in frame[1:]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--link", required=True)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--deny", type=int, action="append", default=[], help="message ids to refuse")
    ap.add_argument("--blast", type=int, default=0, help="numbered telemetry messages to send")
    ap.add_argument("--rate", type=float, default=400.0, help="blast rate, messages/s")
    ap.add_argument("--junk-every", type=int, default=50)
    ap.add_argument("--signing-key", default=None, help="64 hex digits: sign and verify")
    ap.add_argument("--param", action="append", default=[],
                    help="NAME=VALUE to change a parameter, NAME=none to remove it")
    args = ap.parse_args()
    for p in args.param:
        name, value = p.split("=")
        if value == "none":
            PARAMS.pop(name, None)
        else:
            PARAMS[name] = float(value)

    port = Port(args.link)
    me = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    me.robust_parsing = True
    stranger = mav.MAVLink(None, srcSystem=2, srcComponent=1)
    parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    parser.robust_parsing = True
    if args.signing_key:
        key = bytes.fromhex(args.signing_key)
        # MAVLink signing time: 10 µs units since 2015-01-01 (what MAVProxy starts from).
        now = int((time.time() - 1420070400) * 100000)
        for link in (me, parser):
            link.signing.secret_key = key
            link.signing.timestamp = now
            link.signing.link_id = 0
        me.signing.sign_outgoing = True

    def pack(m, link=me, v1=False):
        b = m.pack(link, force_mavlink1=v1)
        link.seq = (link.seq + 1) % 256
        return bytes(b)

    report = {
        "heartbeats_from": [],
        "set_message_interval": [],
        "param_requests": [],
        "statustext": [],
        "other_commands": [],
        "bad_frames_seen": 0,
        "blast_sent": 0,
        "junk": {"garbage_bytes": 0, "bad_crc_frames": 0, "bad_crc_frame_bytes": 0,
                 "unknown_frames": 0, "foreign_frames": 0, "mavlink1_frames": 0},
        "streamed": {},
        "frames_sent": 0,
    }
    streams = {}  # msgid -> [interval_s, next_due]
    print("READY " + port.info, flush=True)

    start = time.monotonic()
    next_hb = start
    blast_k = 0
    blast_start = None
    done = False

    def send(b):
        port.send(b)
        report["frames_sent"] += 1

    while not done and time.monotonic() - start < args.duration:
        try:
            data = port.recv(0.001)
        except EOFError:
            break
        if data:
            for m in parser.parse_buffer(data) or []:
                t = m.get_type()
                if t == "BAD_DATA":
                    report["bad_frames_seen"] += 1
                    continue
                src = (m.get_srcSystem(), m.get_srcComponent())
                if t == "HEARTBEAT":
                    report["heartbeats_from"].append(
                        [src[0], src[1], m.type, m.autopilot, bool(m.get_signed())])
                elif t == "COMMAND_LONG" and m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                    msgid = int(m.param1)
                    report["set_message_interval"].append(
                        [src[0], src[1], m.target_system, m.target_component, msgid, m.param2])
                    ok = msgid not in args.deny and m.param2 >= 3000
                    result = mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED
                    if ok:
                        streams[msgid] = [m.param2 / 1e6, time.monotonic()]
                    send(pack(mav.MAVLink_command_ack_message(
                        mav.MAV_CMD_SET_MESSAGE_INTERVAL, result, 0, 0, src[0], src[1])))
                elif t == "COMMAND_LONG":
                    report["other_commands"].append([m.command, m.target_system])
                elif t == "PARAM_REQUEST_READ":
                    name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                    report["param_requests"].append([m.target_system, m.target_component, name])
                    if name in PARAMS:
                        names = sorted(PARAMS)
                        send(pack(mav.MAVLink_param_value_message(
                            name.encode(), PARAMS[name], mav.MAV_PARAM_TYPE_REAL32,
                            len(names), names.index(name))))
                elif t == "STATUSTEXT":
                    text = m.text if isinstance(m.text, str) else m.text.decode()
                    report["statustext"].append(text)
                    if "nfft test done" in text:
                        done = True
        now = time.monotonic()
        if now >= next_hb and port.can_send():
            next_hb = now + 1.0
            send(pack(mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_OCTOROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4,
                mav.MAV_STATE_ACTIVE, 3)))
        for msgid, due in streams.items():
            if now >= due[1] and port.can_send():
                due[1] += due[0]
                send(pack(telemetry(msgid, int((now - start) * 1e6), 0)))
                report["streamed"][str(msgid)] = report["streamed"].get(str(msgid), 0) + 1
        if args.blast and port.can_send():
            if blast_start is None:
                blast_start = now
            while blast_k < args.blast and now >= blast_start + blast_k / args.rate:
                kinds = [mav.MAVLINK_MSG_ID_HIGHRES_IMU, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                         mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                         mav.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4]
                send(pack(telemetry(kinds[blast_k % 5], 1000 * blast_k, blast_k)))
                report["blast_sent"] += 1
                if blast_k % args.junk_every == args.junk_every - 1:
                    send_junk(port, me, stranger, pack, report["junk"], blast_k)
                blast_k += 1
    report["duration_s"] = time.monotonic() - start
    print(json.dumps(report), flush=True)


def telemetry(msgid, time_us, k):
    """A telemetry message stamped time_us. In a blast, time_us = 1000·k, so k rides in every
    message's timestamp (and in the first ESC rpm, and modulo 100 in the IMU's xacc: the bridge
    refuses a specific force beyond any accelerometer's ±40 g)."""
    ms = time_us // 1000
    if msgid == mav.MAVLINK_MSG_ID_HIGHRES_IMU:
        return mav.MAVLink_highres_imu_message(time_us, float(k % 100), 0.5, -9.8, 0.01, -0.02, 0.03,
                                               0.2, 0.0, 0.4, 1013.0, 0.0, 10.0, 25.0, 0x1FF, 0)
    if msgid == mav.MAVLINK_MSG_ID_RAW_IMU:
        return mav.MAVLink_raw_imu_message(time_us, 0, 0, -1000, 10, -20, 30, 0, 0, 0, 0, 0)
    if msgid == mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        return mav.MAVLink_attitude_quaternion_message(ms, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3,
                                                       [0.0, 0.0, 0.0, 0.0])
    if msgid == mav.MAVLINK_MSG_ID_ATTITUDE:
        return mav.MAVLink_attitude_message(ms, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    if msgid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        return mav.MAVLink_local_position_ned_message(ms, 1.0, 2.0, -10.0, 0.5, 0.0, 0.0)
    if msgid == mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
        return mav.MAVLink_servo_output_raw_message(time_us & 0xFFFFFFFF, 0, *([1500] * 8),
                                                    *([0] * 8))
    if msgid == mav.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4:
        return mav.MAVLink_esc_telemetry_1_to_4_message(
            [30, 30, 30, 30], [1600] * 4, [500] * 4, [100] * 4, [k & 0xFFFF, 8000, 8000, 8000],
            [k & 0xFFFF] * 4)
    raise SystemExit("no telemetry for %d" % msgid)


def send_junk(port, me, stranger, pack, junk, k):
    # Garbage with no start byte in it, so the bridge's count of skipped bytes is exact.
    garbage = bytes([0x00, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66])
    port.send(garbage)
    junk["garbage_bytes"] += len(garbage)

    # A frame with a broken CRC (and no start byte past its first, for the same reason).
    for mode in range(256):
        frame = bytearray(pack(mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_OCTOROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, mode, 4, 3)))
        frame[-1] ^= 0x5A
        if no_stx_after_start(frame):
            break
    port.send(bytes(frame))
    junk["bad_crc_frames"] += 1
    junk["bad_crc_frame_bytes"] += len(frame)

    # A well-formed frame of a message id no dialect knows (0x00BEEF).
    payload = bytes([1, 2, 3, 4])
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, k & 0xFF, 1, 1, 0xBEEF, 0)
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([77]))
    port.send(header + payload + struct.pack("<H", crc.crc))
    junk["unknown_frames"] += 1

    # A good frame from another system, and a good MAVLink 1 frame.
    port.send(pack(mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3), link=stranger))
    junk["foreign_frames"] += 1
    port.send(pack(mav.MAVLink_system_time_message(k, k), v1=True))
    junk["mavlink1_frames"] += 1


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        sys.exit(1)
