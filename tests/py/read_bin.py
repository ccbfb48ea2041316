"""Prints every record of one message type in a dataflash .bin log as a JSON line, read with
pymavlink's DFReader (as mavlogdump.py does).

usage: read_bin.py LOG.BIN TYPE
"""
import json
import sys

from pymavlink import DFReader

log = DFReader.DFReader_binary(sys.argv[1], zero_time_base=True)
while True:
    m = log.recv_match(type=sys.argv[2])
    if m is None:
        break
    d = m.to_dict()
    d.pop("mavpackettype", None)
    print(json.dumps(d))
