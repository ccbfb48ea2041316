"""pymavlink's side of the channel's TUNNEL transport (tests/channel_tunnel_pymavlink.rs).

  tunnel.py encode HEX...   one MAVLink 2 TUNNEL (payload_type 0, target 1/1, from 1/191,
                            the companion's ids, which nfft_mixer.lua alone accepts)
                            per channel frame; prints a JSON list of wire-byte hex strings
  tunnel.py decode HEX      parses a MAVLink 2 byte stream; prints a JSON list of the TUNNEL
                            messages in it: payload_type, targets, the carried frame's hex
"""
import json
import sys

from pymavlink.dialects.v20 import ardupilotmega as mav


def main():
    link = mav.MAVLink(None, srcSystem=1, srcComponent=191)
    link.robust_parsing = True
    if sys.argv[1] == "encode":
        out = []
        for h in sys.argv[2:]:
            frame = bytes.fromhex(h)
            payload = list(frame + bytes(128 - len(frame)))
            msg = link.tunnel_encode(1, 1, 0, len(frame), payload)
            out.append(msg.pack(link).hex())
        print(json.dumps(out))
    elif sys.argv[1] == "decode":
        res = []
        for msg in link.parse_buffer(bytes.fromhex(sys.argv[2])) or []:
            if msg.get_type() == "TUNNEL":
                res.append({
                    "payload_type": msg.payload_type,
                    "target_system": msg.target_system,
                    "target_component": msg.target_component,
                    "frame": bytes(msg.payload[:msg.payload_length]).hex(),
                })
        print(json.dumps(res))
    else:
        sys.exit("usage: tunnel.py encode HEX... | decode HEX")


if __name__ == "__main__":
    main()
