#!/usr/bin/env python3
"""MAVProxy's and QGroundControl's start-up sequence, replayed with pymavlink on the
ground-station link (we send to udp 127.0.0.1:18570+N, the autopilot answers the sender):

1. our HEARTBEAT (a GCS) until the autopilot's HEARTBEAT (system 1, component 1, PX4) comes;
2. AUTOPILOT_VERSION: MAV_CMD_REQUEST_MESSAGE (512, p1 = 148), then the legacy
   MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520): each acknowledged (to us) and answered;
3. PROTOCOL_VERSION: MAV_CMD_REQUEST_MESSAGE p1 = 300 (acknowledged; UNSUPPORTED is fine,
   then no message is expected);
4. PARAM_REQUEST_LIST: the full set — every param_index 0..param_count-1 exactly once (names
   unique), one param_count throughout, one param_type encoding per parameter and only
   MAVLink's types, values finite; lost ones re-read by index, as QGroundControl does;
5. MISSION_REQUEST_LIST for mission types 0 (mission), 1 (fence), 2 (rally): each answered
   with a MISSION_COUNT of that type; a fence with items is downloaded in full
   (MISSION_REQUEST_INT per item, MISSION_ITEM_INT back, MISSION_ACK to finish);
6. NAMED_VALUE_FLOAT on the ground: recorded (the barrier's values stream in flight).

Prints one JSON line.
"""
import math
import struct
import time

import _common as c

PARAM_TYPES = set(range(1, 11))  # MAV_PARAM_TYPE_UINT8 .. REAL64


def request_list(link, mission_type):
    link.mav.mission_request_list_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, mission_type)
    return link.wait_msg(f"MISSION_COUNT (type {mission_type})", "MISSION_COUNT",
                         lambda m: m.mission_type == mission_type, 3.0)


def download(link, mission_type, count):
    items = []
    for seq in range(count):
        for _ in range(3):
            link.mav.mission_request_int_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, seq,
                                              mission_type)
            try:
                m = link.wait_msg(f"MISSION_ITEM_INT {seq} (type {mission_type})",
                                  "MISSION_ITEM_INT",
                                  lambda m: m.seq == seq and m.mission_type == mission_type, 2.0)
                break
            except TimeoutError:
                continue
        else:
            raise TimeoutError(f"no MISSION_ITEM_INT {seq} of {count} (type {mission_type})")
        items.append({"seq": m.seq, "command": m.command, "frame": m.frame, "param1": m.param1,
                      "x": m.x, "y": m.y})
    link.mav.mission_ack_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT,
                              link.mav_mod.MAV_MISSION_ACCEPTED, mission_type)
    return items


def encodings_of(params):
    """The encodings the integer parameters' values are in ("c_cast", "bytewise"); values
    that read the same both ways (0) say nothing."""
    found = set()
    for (_, t, v) in params:
        if t == 9 or t == 10:  # REAL32, REAL64
            continue
        as_int = struct.unpack("<i", struct.pack("<f", v))[0]
        cast = float(v).is_integer() and abs(v) < 2 ** 31
        if as_int == 0 and v == 0:
            continue
        if cast:
            found.add("c_cast")
        elif abs(as_int) < 2 ** 24:
            found.add("bytewise")
        else:
            found.add(f"neither ({v!r})")
    return found


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink-gcs-startup", "instance": args.instance, "ok": False}
    try:
        link = c.Link(f"udpout:127.0.0.1:{c.GCS_LISTEN_PORT + args.instance}", deadline)
        mm = link.mav_mod
        link.wait_heartbeat()
        result["heartbeat"] = {"base_mode": link.base_mode, "custom_mode": link.custom_mode}

        # AUTOPILOT_VERSION, both ways of asking.
        versions = []
        for cmd, params in ((mm.MAV_CMD_REQUEST_MESSAGE, (148,)),
                            (mm.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,))):
            got = []
            link.hooks.append(lambda m, got=got: got.append(m)
                              if m.get_type() == "AUTOPILOT_VERSION" else None)
            r = link.command(cmd, params)
            if r != 0:
                raise AssertionError(f"AUTOPILOT_VERSION request (command {cmd}): result {r}")
            link.wait_state("AUTOPILOT_VERSION", lambda got=got: got, 3.0)
            link.hooks.pop()
            v = got[0]
            versions.append({"command": cmd, "capabilities": v.capabilities,
                             "flight_sw_version": v.flight_sw_version, "uid": v.uid})
        result["autopilot_version"] = versions
        if not versions[0]["capabilities"] & mm.MAV_PROTOCOL_CAPABILITY_MAVLINK2:
            raise AssertionError("AUTOPILOT_VERSION does not claim MAVLink 2")

        # PROTOCOL_VERSION: may be unsupported.
        got = []
        link.hooks.append(lambda m: got.append(m) if m.get_type() == "PROTOCOL_VERSION" else None)
        r = link.command(mm.MAV_CMD_REQUEST_MESSAGE, (300,))
        if r == 0:
            link.wait_state("PROTOCOL_VERSION", lambda: got, 3.0)
            result["protocol_version"] = {"version": got[0].version,
                                          "min": got[0].min_version, "max": got[0].max_version}
        elif r in (mm.MAV_RESULT_UNSUPPORTED, mm.MAV_RESULT_DENIED):
            result["protocol_version"] = f"result {r}"
        else:
            raise AssertionError(f"PROTOCOL_VERSION request: result {r}")
        link.hooks.pop()

        # The parameter list.
        seen = {}  # index -> (name, type, value)
        counts, types_by_name, problems = set(), {}, []

        def on_param(m):
            if m.get_type() != "PARAM_VALUE":
                return
            counts.add(m.param_count)
            name = m.param_id
            if m.param_type not in PARAM_TYPES:
                problems.append(f"{name}: param_type {m.param_type}")
            if types_by_name.setdefault(name, m.param_type) != m.param_type:
                problems.append(f"{name}: param_type {m.param_type} and "
                                f"{types_by_name[name]}")
            if not math.isfinite(m.param_value):
                problems.append(f"{name}: value {m.param_value}")
            if m.param_index in seen and seen[m.param_index][0] != name:
                problems.append(f"index {m.param_index}: {name} and {seen[m.param_index][0]}")
            if m.param_index != 65535:
                first = m.param_index not in seen
                seen.setdefault(m.param_index, (name, m.param_type, m.param_value))
                if not first:
                    dup["n"] += 1

        dup = {"n": 0}
        link.hooks.append(on_param)
        link.mav.param_request_list_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT)
        link.wait_msg("the first PARAM_VALUE", "PARAM_VALUE", timeout=5.0)
        # Until a quiet second once all are in (or 20 s).
        quiet_until = time.monotonic() + 20.0
        last_n = -1
        while time.monotonic() < quiet_until:
            link.pump(1.0)
            total = max(counts) if counts else 0
            if len(seen) == last_n and len(seen) >= total:
                break
            last_n = len(seen)
        total = max(counts) if counts else 0
        missing = [i for i in range(total) if i not in seen]
        reread = len(missing)
        for i in missing:  # as QGroundControl does: by index
            link.mav.param_request_read_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, b"", i)
            try:
                link.wait_msg(f"PARAM_VALUE #{i}", "PARAM_VALUE", lambda m: m.param_index == i,
                              2.0)
            except TimeoutError:
                pass
        link.hooks.remove(on_param)
        missing = [i for i in range(total) if i not in seen]
        names = [seen[i][0] for i in sorted(seen)]
        encodings = {t for (_, t, _) in seen.values()}
        result["params"] = {"count": total, "received": len(seen), "re_read": reread,
                            "duplicates": dup["n"], "param_counts": sorted(counts),
                            "types": sorted(encodings)}
        if len(counts) != 1:
            problems.append(f"param_count changed: {sorted(counts)}")
        if missing:
            problems.append(f"never received indices {missing}")
        if len(set(names)) != len(names):
            problems.append("a name at two indices")
        if total == 0:
            problems.append("no parameters")
        # One encoding of integer parameters throughout: C-cast (the float is the integer)
        # or byte-wise (the float's bytes are the integer), as AUTOPILOT_VERSION says.
        enc = encodings_of(seen.values())
        result["params"]["integer_encoding"] = sorted(enc)
        if len(enc) > 1:
            problems.append(f"integer parameters in both encodings: {sorted(enc)}")
        caps = versions[0]["capabilities"]
        declared = {e for e, bit in (("bytewise", 0x1000), ("c_cast", 0x2000)) if caps & bit}
        if enc and declared and not enc <= declared:
            problems.append(f"integer parameters {sorted(enc)}, AUTOPILOT_VERSION declares "
                            f"{sorted(declared)}")
        if any(n in ("MIS_TAKEOFF_ALT", "COM_OF_LOSS_T") and types_by_name[n] != 9
               for n in types_by_name):
            problems.append("MIS_TAKEOFF_ALT / COM_OF_LOSS_T not REAL32")
        if problems:
            raise AssertionError("parameter list: " + "; ".join(problems[:10]))
        for n in ("MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "CBF_DELTA",
                  "CBF_DELTA1"):
            result["params"][n] = next((v for (nm, _, v) in seen.values() if nm == n), None)

        # Missions: plan, fence, rally.
        result["missions"] = {}
        for mt in (mm.MAV_MISSION_TYPE_MISSION, mm.MAV_MISSION_TYPE_FENCE,
                   mm.MAV_MISSION_TYPE_RALLY):
            count = request_list(link, mt).count
            entry = {"count": count}
            if mt == mm.MAV_MISSION_TYPE_FENCE and count > 0:
                entry["items"] = download(link, mt, count)
            elif count == 0:
                pass
            else:
                # Close the transaction politely, as QGroundControl does after reading.
                entry["items"] = download(link, mt, count)
            result["missions"][str(mt)] = entry
        # The barrier's live values (NAMED_VALUE_FLOAT, 10 Hz on this link while a controller
        # runs: none is expected on the ground, so they are only recorded here;
        # pymavlink_flight.py checks them in flight).
        named = {}
        link.hooks.append(lambda m: named.setdefault(m.name, m.value)
                          if m.get_type() == "NAMED_VALUE_FLOAT" else None)
        link.pump(1.0)
        link.hooks.pop()
        result["named_value_float_on_ground"] = named
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - every failure ends in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
