#!/usr/bin/env python3
"""Decodes a MAVLink telemetry log (.tlog) with pymavlink and prints what it found, one line per
item, tab-separated, for tests/tests/pymavlink_decode.rs to compare with what cbfly wrote.

Usage: decode_tlog.py LOG.tlog

pymavlink is the independent reference here: it reads the log with
`mavutil.mavlink_connection(path)` (the ardupilotmega dialect, which includes common), decodes
every frame with its own generated code and CRC_EXTRA, and re-packs every decoded message with
the same header, so the test can check the bytes as well as the values. Lines:

  MSG   index name id seq sys comp timestamp_s crc_extra payload_len signed crc wire_hex repacked_hex
        ordered_fieldnames(comma-separated)
  F     name type array_len kind values...  (kind i: integers, comma-separated; f: floats as
        Python repr, comma-separated; s: chars, then the raw bytes pymavlink kept (NULs stripped
        at the end) as hex or '?', then the decoded string's UTF-8 as hex)
  KEYS  the to_dict() keys, comma-separated
  BAD   reason data_hex         (a BAD_DATA item: bad CRC, bad length, ...)
  UNKNOWN id wire_hex           (a frame pymavlink's dialect does not know)
  STATS messages bad packets_received receive_errors (since the log was opened)

Values come from msg.to_dict(), as pymavlink's users see them.
"""

import os
import sys

# Before pymavlink is imported: MAVLink 2 and the dialect that knows OBSTACLE_DISTANCE_3D.
os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

from pymavlink import mavutil  # noqa: E402


def tab(*items):
    return "\t".join(str(i) for i in items)


def as_list(v, n):
    return list(v) if n else [v]


def main(path):
    conn = mavutil.mavlink_connection(path, dialect="ardupilotmega")
    # Opening a log may already parse some of it (and rewind); count from here.
    base_received = conn.mav.total_packets_received
    base_errors = conn.mav.total_receive_errors
    packer = mavutil.mavlink.MAVLink(None)
    out = []
    index = 0
    bad = 0
    while True:
        msg = conn.recv_match(blocking=False)
        if msg is None:
            break
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            bad += 1
            out.append(tab("BAD", str(msg.reason).replace("\t", " "), bytes(msg.data).hex()))
            continue
        wire = bytes(msg.get_msgbuf())
        if mtype.startswith("UNKNOWN"):
            out.append(tab("UNKNOWN", msg.get_msgId(), wire.hex()))
            index += 1
            continue
        hdr = msg.get_header()
        types = dict(zip(msg.fieldnames, msg.fieldtypes))
        lengths = dict(zip(msg.ordered_fieldnames, msg.array_lengths))
        values = msg.to_dict()
        raws = {
            name: getattr(msg, "_%s_raw" % name, None)
            for name in msg.ordered_fieldnames
            if types[name] == "char"
        }
        crc = msg.get_crc()
        signed = int(bool(hdr.incompat_flags & 1))
        # Re-pack with pymavlink's own encoder under the same header (this changes msg).
        packer.srcSystem = hdr.srcSystem
        packer.srcComponent = hdr.srcComponent
        packer.seq = hdr.seq
        repacked = bytes(msg.pack(packer))
        out.append(
            tab(
                "MSG",
                index,
                mtype,
                msg.get_msgId(),
                hdr.seq,
                hdr.srcSystem,
                hdr.srcComponent,
                repr(float(getattr(msg, "_timestamp", float("nan")))),
                msg.crc_extra,
                msg.unpacker.size,
                signed,
                crc,
                wire.hex(),
                repacked.hex(),
                ",".join(msg.ordered_fieldnames),
            )
        )
        for name in msg.ordered_fieldnames:
            ftype = types[name]
            n = lengths[name]
            v = values[name]
            if ftype == "char":
                raw = raws[name]
                raw_hex = bytes(raw).hex() if isinstance(raw, (bytes, bytearray)) else "?"
                text = v if isinstance(v, str) else bytes(v).decode("ascii", errors="replace")
                out.append(tab("F", name, ftype, n, "s", raw_hex, text.encode("utf-8").hex()))
            elif ftype in ("float", "double"):
                vals = ",".join(repr(float(x)) for x in as_list(v, n))
                out.append(tab("F", name, ftype, n, "f", vals))
            else:
                vals = ",".join(str(int(x)) for x in as_list(v, n))
                out.append(tab("F", name, ftype, n, "i", vals))
        keys = sorted(k for k in values if k != "mavpackettype")
        out.append(tab("KEYS", ",".join(keys)))
        index += 1
    out.append(
        tab(
            "STATS",
            index,
            bad,
            conn.mav.total_packets_received - base_received,
            conn.mav.total_receive_errors - base_errors,
        )
    )
    sys.stdout.write("\n".join(out) + "\n")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
