#!/usr/bin/env python3
"""Hostile and careless clients against a running `cbfly-sim sitl --instance N` with pymavlink
(real frames over real loopback UDP sockets; docs/reliability.md §2).

Phases (`--phases`, default all but `simport`):

- `floods`: random bytes and mutated valid frames (one bit flipped, wrong length byte, wrong
  checksum, unknown message id, MAVLink 1, truncated) on the API port (14580+N) and the
  ground-station port (18570+N), from several source ports;
- `setpoints`: SET_POSITION_TARGET_LOCAL_NED with NaN, ±Inf, ±1e30 in every field, for every
  kind of target (position, velocity, acceleration, yaw, yaw rate) and unknown frames; then
  DO_SET_MODE OFFBOARD, which must be refused (no valid setpoint came);
- `commands`: COMMAND_LONG and COMMAND_INT for every command the firmware handles (and some it
  does not), each parameter in turn NaN, ±Inf, ±1e30 (x/y of COMMAND_INT: INT32_MIN/MAX, −1);
  every one must be acknowledged, none accepted that would change the state; then armed on the
  ground: takeoff to non-finite and absurd altitudes must be refused; disarm;
- `params`: PARAM_SET of every parameter to NaN, ±Inf, ±1e30 (the echo must carry the old
  value), an INT32 parameter to 2.5, unknown names (a STATUSTEXT names them);
- `fence`: fence items with a bad radius, latitude/longitude out of range, an unsupported frame
  or command (each a MISSION_ACK error); mission-protocol misuse: counts over the capacity,
  unsupported mission types, an item with no upload started, an item out of order, a duplicate,
  an upload left half-way (its retries and its cancellation), two uploads interleaved from two
  clients, a download past the end;
- `ids`: commands addressed to other systems or components (no answer, nothing done), commands
  from unusual source ids (answered to them);
- `rate`: a client sending faster than the loop runs: PARAM_REQUEST_LIST and setpoint floods;
- `simport` (with `--sim-port`, sitl run with `--transport udp`): random and mutated frames to
  the simulator's own UDP port while the lockstep runs.

Before and after: the HEARTBEAT's mode and arming, landed state and position, every parameter
read back, the fence downloaded: all must be as they were. During each flood: the firmware's
telemetry per simulated second (ATTITUDE on the API link, by its time_boot_ms) and simulated
seconds per wall second, against the same before the attacks.

Prints one JSON line: what was sent (per port and kind, for the harness to hold against the
firmware's counters in summary.json), what answered, the rates, and `ok`.
"""
import math
import random
import socket
import struct
import threading
import time

import _common as c

NAN, INF = float("nan"), float("inf")
BAD_FLOATS = [NAN, INF, -INF, 1e30, -1e30]
BAD_NAMES = {repr(v): v for v in BAD_FLOATS}

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS = 0, 1, 2, 3, 4, 5
# MAV_MISSION_RESULT
M_ACCEPTED, M_ERROR, M_UNSUPPORTED_FRAME, M_UNSUPPORTED, M_NO_SPACE = 0, 1, 2, 3, 4
M_INVALID_PARAM1, M_INVALID_PARAM5_X, M_INVALID_PARAM6_Y = 6, 10, 11
M_INVALID_SEQUENCE, M_DENIED, M_OPERATION_CANCELLED = 13, 14, 15
FENCE = 1

# The commands the firmware handles (firmware/runtime/src/commands.rs) and some it does not
# (DO_REPOSITION, DO_FENCE_ENABLE, 0, 65535).
HANDLED = {400: "ARM_DISARM", 22: "NAV_TAKEOFF", 21: "NAV_LAND", 176: "DO_SET_MODE",
           17: "NAV_LOITER_UNLIM", 511: "SET_MESSAGE_INTERVAL", 512: "REQUEST_MESSAGE",
           520: "REQUEST_AUTOPILOT_CAPABILITIES"}
UNHANDLED = {192: "DO_REPOSITION", 207: "DO_FENCE_ENABLE", 0: "id 0", 65535: "id 65535"}
# A base value per command for the parameters not under attack (so the attacked one is the one
# that decides): set mode p1 = 1 (custom), p2 = 6 (offboard), interval of
# LOCAL_POSITION_NED (32), request AUTOPILOT_VERSION (148).
BASE = {176: [1, 6, 0, 0, 0, 0, 0], 511: [32, 0, 0, 0, 0, 0, 0],
        512: [148, 0, 0, 0, 0, 0, 0]}


def x25(data, crc=0xFFFF):
    """MAVLink's checksum (CRC-16/MCRF4XX)."""
    for b in data:
        t = (b ^ crc) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


def frame_v2(msgid, payload, crc_extra, sysid=c.OUR_SYSTEM, compid=c.OUR_COMPONENT, seq=0):
    hdr = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, sysid, compid,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    return hdr + payload + struct.pack("<H", x25(hdr[1:] + payload + bytes([crc_extra])))


def frame_v1(msgid, payload, crc_extra, sysid=c.OUR_SYSTEM, compid=c.OUR_COMPONENT, seq=0):
    hdr = bytes([0xFE, len(payload), seq & 0xFF, sysid, compid, msgid & 0xFF])
    return hdr + payload + struct.pack("<H", x25(hdr[1:] + payload + bytes([crc_extra])))


class Frames:
    """Valid frames of harmless messages (encoded by pymavlink) and their mutations."""

    def __init__(self, mavmod, rng):
        self.mm = mavmod
        self.rng = rng
        self.mav = mavmod.MAVLink(None, srcSystem=c.OUR_SYSTEM, srcComponent=c.OUR_COMPONENT)

    def pack(self, msg):
        return bytes(msg.pack(self.mav))

    def harmless(self):
        mm, r = self.mm, self.rng
        k = r.randrange(4)
        if k == 0:
            m = mm.MAVLink_heartbeat_message(mm.MAV_TYPE_GCS, mm.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)
        elif k == 1:
            m = mm.MAVLink_ping_message(r.randrange(1 << 40), r.randrange(1 << 32), 0, 0)
        elif k == 2:
            m = mm.MAVLink_param_request_read_message(1, 1, b"MIS_TAKEOFF_ALT", -1)
        else:
            m = mm.MAVLink_mission_request_list_message(1, 1, FENCE)
        return self.pack(m)

    def arm(self):
        return self.pack(self.mm.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))

    def mutated(self, kind):
        """One datagram of `kind`; each holds exactly one frame the parser must drop."""
        r = self.rng
        f = bytearray(self.harmless())
        if kind == "bit_flip":
            # Any byte but the start byte: a flipped start byte is plain garbage.
            i = r.randrange(1, len(f))
            f[i] ^= 1 << r.randrange(8)
        elif kind == "wrong_length":
            f[1] = (f[1] + r.randrange(1, 255)) & 0xFF
        elif kind == "wrong_crc":
            # An ARM command with a broken checksum: must not arm.
            f = bytearray(self.arm())
            f[-1] ^= 0xA5
        elif kind == "unknown_id":
            payload = bytes(r.randrange(256) for _ in range(r.randrange(1, 40)))
            f = bytearray(frame_v2(0xABCDE - r.randrange(1000), payload, r.randrange(256)))
        elif kind == "v1_wrong_crc":
            hb = self.mm.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
            payload = bytes(hb.pack(self.mav))[10:-2].ljust(9, b"\0")
            f = bytearray(frame_v1(0, payload, hb.crc_extra))
            f[-2] ^= 0x5A
        elif kind == "truncated":
            f = f[: r.randrange(1, len(f) - 1)]
        elif kind == "signed_flag":
            # incompat_flags = SIGNED without the 13 signature bytes: incomplete, dropped.
            f[2] = 0x01
        return bytes(f)

    def v1_valid(self):
        """A valid MAVLink 1 PING (accepted, as PX4 accepts MAVLink 1 on an unsigned link)."""
        m = self.mm.MAVLink_ping_message(1, 2, 0, 0)
        payload = bytes(m.pack(self.mav))[10:-2].ljust(14, b"\0")
        return frame_v1(4, payload, m.crc_extra)


class Observer:
    """What the vehicle looks like from the API link: telemetry rates and state."""

    def __init__(self, link):
        self.link = link
        self.att = []  # (wall s, time_boot_ms) of every ATTITUDE
        link.hooks.append(self._hook)

    def _hook(self, msg):
        if msg.get_type() == "ATTITUDE" and msg.get_srcComponent() == c.VEHICLE_COMPONENT:
            self.att.append((time.monotonic(), msg.time_boot_ms))

    def rates(self, since, until):
        """(ATTITUDE per simulated second, simulated seconds per wall second) in the window,
        or Nones when too little came."""
        a = [(w, t) for (w, t) in self.att if since <= w <= until]
        if len(a) < 3:
            return {"attitude_per_sim_s": None, "sim_s_per_wall_s": None, "samples": len(a)}
        sim_s = (a[-1][1] - a[0][1]) / 1000.0
        wall_s = a[-1][0] - a[0][0]
        return {"attitude_per_sim_s": (len(a) - 1) / sim_s if sim_s > 0 else None,
                "sim_s_per_wall_s": sim_s / wall_s if wall_s > 0 else None,
                "samples": len(a)}


class Hostile:
    def __init__(self, args, deadline):
        self.args = args
        self.n = args.instance
        self.deadline = deadline
        self.rng = random.Random(20261213 + self.n)
        self.problems = []
        self.result = {}
        self.api = c.Link(f"udpin:0.0.0.0:{c.OFFBOARD_PORT + self.n}", deadline)
        self.mm = self.api.mav_mod
        self.frames = Frames(self.mm, self.rng)
        self.obs = Observer(self.api)
        # A ground station that is one of the GCS link's peers (it sends its HEARTBEAT), not
        # its default remote: what it receives shows whether a flood took its place.
        self.gcs = c.Link(f"udpout:127.0.0.1:{c.GCS_LISTEN_PORT + args.instance}", deadline)
        self.gcs_obs = Observer(self.gcs)
        # Its HEARTBEAT goes on at 2 Hz from a thread, as a real ground station's does, while
        # the phases pump only the API link (a peer silent for 10 s is forgotten).
        self.gcs.heartbeat = False
        hb = self.frames.pack(self.mm.MAVLink_heartbeat_message(
            self.mm.MAV_TYPE_GCS, self.mm.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
        gcs_sock = self.gcs.conn.port
        # Room for 4 MiB: while this process floods a port at full speed it reads the ground
        # station's socket only between bursts, and the kernel's default buffer would drop
        # what the firmware sent it (the firmware's own counters show no send drop).
        gcs_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        gcs_to = ("127.0.0.1", c.GCS_LISTEN_PORT + args.instance)

        def beat():
            while time.monotonic() < deadline:
                try:
                    gcs_sock.sendto(hb, gcs_to)
                except OSError:
                    return
                time.sleep(0.5)
        threading.Thread(target=beat, daemon=True).start()
        self.api_addr = ("127.0.0.1", c.API_LISTEN_PORT + self.n)
        self.gcs_addr = ("127.0.0.1", c.GCS_LISTEN_PORT + self.n)
        self.sent = {}  # port -> kind -> datagrams
        self.acks = []  # every COMMAND_ACK seen on the API link
        self.mission_acks = []
        self.api.hooks.append(self._collect)

    def _collect(self, msg):
        t = msg.get_type()
        if t == "COMMAND_ACK":
            self.acks.append(msg)
        elif t == "MISSION_ACK":
            self.mission_acks.append(msg)

    def problem(self, text):
        c.log("PROBLEM:", text)
        self.problems.append(text)

    def count(self, port, kind, n=1):
        d = self.sent.setdefault(port, {})
        d[kind] = d.get(kind, 0) + n

    # ---------------------------------------------------------------------------------------
    # the state seen from outside

    def params(self):
        """Every parameter by PARAM_REQUEST_LIST: {name: (value, type)}."""
        got, total = {}, None
        for _ in range(3):
            self.api.mav.param_request_list_send(1, 1)
            until = time.monotonic() + 3.0

            def take(m):
                nonlocal total
                if m.get_type() == "PARAM_VALUE":
                    got[m.param_id] = (m.param_value, m.param_type)
                    total = m.param_count
                return total is not None and len(got) >= total
            try:
                self.api.wait("the parameter list", take, max(0.1, until - time.monotonic()))
                return got
            except TimeoutError:
                continue
        raise TimeoutError(f"parameter list: {len(got)} of {total}")

    def fence(self, link=None):
        """The fence, downloaded: [(seq, frame, command, param1, x, y)]."""
        link = link or self.api
        for _ in range(3):
            link.mav.mission_request_list_send(1, 1, FENCE)
            try:
                cnt = link.wait_msg("MISSION_COUNT", "MISSION_COUNT",
                                    lambda m: m.mission_type == FENCE, 2.0)
                break
            except TimeoutError:
                continue
        else:
            raise TimeoutError("no MISSION_COUNT for the fence")
        items = []
        for seq in range(cnt.count):
            for _ in range(3):
                link.mav.mission_request_int_send(1, 1, seq, FENCE)
                try:
                    it = link.wait_msg(f"fence item {seq}", "MISSION_ITEM_INT",
                                       lambda m, s=seq: m.seq == s and m.mission_type == FENCE,
                                       2.0)
                    break
                except TimeoutError:
                    continue
            else:
                raise TimeoutError(f"no fence item {seq}")
            items.append((it.seq, it.frame, it.command, it.param1, it.x, it.y))
        link.mav.mission_ack_send(1, 1, M_ACCEPTED, FENCE)
        return items

    def state(self):
        a = self.api
        a.wait_state("HEARTBEAT and LOCAL_POSITION_NED",
                     lambda: a.custom_mode is not None and a.pos is not None, 10.0)
        a.pump(0.3)
        return {"custom_mode": a.custom_mode, "armed": a.armed(),
                "landed_state": a.landed_state, "pos": list(a.pos)}

    def snapshot(self):
        return {"state": self.state(), "params": self.params(), "fence": self.fence()}

    def compare(self, before, after, what):
        b, a = before["state"], after["state"]
        for k in ("custom_mode", "armed", "landed_state"):
            if b[k] != a[k]:
                self.problem(f"{what}: {k} changed: {b[k]} -> {a[k]}")
        moved = math.dist(b["pos"], a["pos"])
        if moved > 0.1:
            self.problem(f"{what}: the vehicle moved {moved:.3f} m")
        bp, ap = before["params"], after["params"]
        changed = [k for k in bp if ap.get(k) != bp[k]]
        if changed or len(ap) != len(bp):
            self.problem(f"{what}: parameters changed: {changed[:10]}")
        if after["fence"] != before["fence"]:
            self.problem(f"{what}: fence changed: {before['fence']} -> {after['fence']}")
        return {"moved_m": moved, "params_changed": len(changed)}

    # ---------------------------------------------------------------------------------------
    # helpers

    def window(self, seconds, during=None):
        """Pumps the API link for `seconds` while `during(t)` runs repeatedly (it sends);
        returns the rates measured in the window."""
        t0 = time.monotonic()
        end = t0 + seconds
        while time.monotonic() < end:
            if during is not None:
                during()
            self.api.wait("", None, 0.004)
            self.gcs.wait("", None, 0.001)
        t1 = time.monotonic()
        r = self.obs.rates(t0 + 0.2, t1)
        g = self.gcs_obs.rates(t0 + 0.2, t1)
        r["gcs_peer_attitude_per_sim_s"] = g["attitude_per_sim_s"]
        return r

    def raw(self):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        return s

    def blast(self, sock, addr, data):
        try:
            sock.sendto(data, addr)
        except (BlockingIOError, ConnectionRefusedError):
            time.sleep(0.0005)

    def acks_for(self, command, since_index):
        return [a for a in self.acks[since_index:] if a.command == command]

    # ---------------------------------------------------------------------------------------
    # phases

    def floods(self):
        """Random bytes and mutated frames, on both client ports, from four source ports."""
        kinds = ["bit_flip", "wrong_length", "wrong_crc", "unknown_id", "v1_wrong_crc",
                 "truncated", "signed_flag"]
        per_port = self.args.flood
        out = {}
        for name, addr in (("api", self.api_addr), ("gcs", self.gcs_addr)):
            # More source ports than the link has peer slots (8).
            socks = [self.raw() for _ in range(12)]
            plan = [("random", None)] * (per_port // 2) + \
                [(k, None) for k in kinds] * (per_port // 2 // len(kinds))
            self.rng.shuffle(plan)
            it = iter(plan)
            sent = {"random": 0}
            # A few valid MAVLink 1 frames too: accepted, and answered like any other.
            for s in socks:
                self.blast(s, addr, self.frames.v1_valid())
            self.count(name, "v1_valid", len(socks))

            def during():
                for _ in range(50):
                    k = next(it, None)
                    if k is None:
                        return
                    kind = k[0]
                    if kind == "random":
                        data = self.rng.randbytes(self.rng.randrange(1, 280))
                    else:
                        data = self.frames.mutated(kind)
                    self.blast(self.rng.choice(socks), addr, data)
                    sent[kind] = sent.get(kind, 0) + 1
            rates = self.window(self.args.flood_s, during)
            while next(it, None) is not None:  # whatever the window had no time for: none
                pass
            for k, v in sent.items():
                self.count(name, k, v)
            out[name] = {"sent": sent, "rates": rates}
            for s in socks:
                s.close()
        return out

    def setpoints(self):
        """Every field a kind of setpoint uses, non-finite or absurd; frames not taken; then
        DO_SET_MODE OFFBOARD, which must be refused. (Fields a setpoint does not use are
        ignored, NaN or not, as MAVSDK sends them NaN: that is checked first, and the stream
        left to go stale before the attacks.)"""
        mm = self.mm
        fields = ["x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate"]
        # type_mask: which fields it uses.
        masks = {2552: ["x", "y", "z", "yaw"], 2503: ["vx", "vy", "vz", "yaw"],
                 3135: ["afx", "afy", "afz"], 2496: ["x", "y", "z", "vx", "vy", "vz", "yaw"],
                 1528: ["x", "y", "z", "yaw_rate"]}
        s = self.raw()

        def send(frame, mask, vals):
            m = mm.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, *[vals.get(k, 0.0) for k in fields])
            self.blast(s, self.api_addr, self.frames.pack(m))
        here = self.api.pos
        unused = 0
        for mask, used in masks.items():
            vals = {k: (NAN if k not in used else 0.0) for k in fields}
            vals.update(x=here[0], y=here[1], z=here[2])
            send(mm.MAV_FRAME_LOCAL_NED, mask, vals)
            unused += 1
        # SETPOINT_FRESH_US is 0.5 s (of the firmware's clock, the wall clock).
        self.api.pump(1.5)
        n = 0
        for mask, used in masks.items():
            for f in used:
                for v in BAD_FLOATS:
                    vals = {k: 0.0 for k in fields}
                    vals.update(x=here[0], y=here[1], z=here[2])
                    vals[f] = v
                    send(mm.MAV_FRAME_LOCAL_NED, mask, vals)
                    n += 1
        for frame in (0, 3, 6, 200, 255):
            send(frame, 2552, {"x": here[0], "y": here[1], "z": here[2]})
            n += 1
        s.close()
        self.count("api", "bad_setpoints", n)
        since = time.monotonic()
        self.api.pump(1.0)
        texts = [t for (w, _, t) in self.api.statustexts if w >= since - 0.5
                 and t.startswith("setpoint refused")]
        if not texts:
            self.problem("no STATUSTEXT 'setpoint refused: ...' after the bad setpoints")
        ack_from = len(self.acks)
        self.api.command_long(176, (1, 6, 0))
        self.api.pump(1.0)
        acks = self.acks_for(176, ack_from)
        if not acks:
            self.problem("no COMMAND_ACK for DO_SET_MODE OFFBOARD after the bad setpoints")
        elif acks[0].result == ACCEPTED:
            self.problem("DO_SET_MODE OFFBOARD accepted after only refused setpoints")
        return {"sent": n, "unused_nan_sent": unused, "refusal_texts": texts[:3],
                "offboard_after": acks[0].result if acks else None}

    def _command_burst(self, sends, label):
        """Sends `sends` ([(command, meta, fn)]) paced, waits; returns [(command, meta,
        result)], an ACK matched to its command by order (one socket: they come in order)."""
        ack_from = len(self.acks)
        for i, (_, _, fn) in enumerate(sends):
            fn()
            if i % 20 == 19:
                self.api.pump(0.02)
        self.api.pump(1.0)
        by_cmd = {}
        for a in self.acks[ack_from:]:
            by_cmd.setdefault(a.command, []).append(a.result)
        out, missing = [], {}
        for cmd, meta, _ in sends:
            q = by_cmd.get(cmd, [])
            if q:
                out.append((cmd, meta, q.pop(0)))
            else:
                missing[cmd] = missing.get(cmd, 0) + 1
                out.append((cmd, meta, None))
        if missing:
            self.problem(f"{label}: commands without a COMMAND_ACK: {missing}")
        return out

    def commands(self):
        mav = self.api.mav
        sends = []
        for cmd in list(HANDLED) + list(UNHANDLED):
            base = BASE.get(cmd, [0.0] * 7)
            for slot in range(7):
                for v in BAD_FLOATS:
                    p = list(map(float, base))
                    p[slot] = v
                    sends.append((cmd, ("long", slot, v), lambda cmd=cmd, p=p:
                                  mav.command_long_send(1, 1, cmd, 0, *p)))
            for slot in range(4):
                for v in BAD_FLOATS:
                    p = list(map(float, base[:4]))
                    p[slot] = v
                    sends.append((cmd, ("int", slot, v), lambda cmd=cmd, p=p:
                                  mav.command_int_send(1, 1, 0, cmd, 0, 0, *p, 0, 0, 0.0)))
            for xy in (-(2 ** 31), 2 ** 31 - 1, -1):
                sends.append((cmd, ("int", "x/y", xy), lambda cmd=cmd, xy=xy, b=base:
                              mav.command_int_send(1, 1, 0, cmd, 0, 0, *map(float, b[:4]),
                                                   xy, xy, NAN)))
            for z in BAD_FLOATS:
                sends.append((cmd, ("int", "z", z), lambda cmd=cmd, z=z, b=base:
                              mav.command_int_send(1, 1, 0, cmd, 0, 0, *map(float, b[:4]),
                                                   0, 0, z)))
        res = self._command_burst(sends, "disarmed")
        # Disarmed on the ground nothing may be accepted that changes the state: arming (p1
        # bad), take-off, land, a mode. (Hold while in Hold, disarming while disarmed,
        # REQUEST_*, an interval of an unstreamed id are accepted and change nothing.)
        wrong = []
        for cmd, (kind, slot, v), r in res:
            must_refuse = cmd in (22, 21, 176) or (cmd == 400 and slot == 0) \
                or (cmd == 511 and slot == 1)
            if must_refuse and r == ACCEPTED:
                wrong.append((HANDLED[cmd], kind, slot, repr(v)))
            if cmd in UNHANDLED and r != UNSUPPORTED:
                wrong.append((UNHANDLED[cmd], kind, slot, repr(v), r))
        if wrong:
            self.problem(f"commands with a bad parameter accepted: {wrong[:8]} "
                         f"({len(wrong)} in all)")
        armed = self.armed_takeoffs()
        summary = {}
        for cmd, _, r in res:
            d = summary.setdefault(str(cmd), {"sent": 0, "acked": 0, "results": {}})
            d["sent"] += 1
            if r is not None:
                d["acked"] += 1
                d["results"][str(r)] = d["results"].get(str(r), 0) + 1
        return {"sent": len(res), "acked": sum(1 for x in res if x[2] is not None),
                "accepted_wrongly": len(wrong), "by_command": summary, "armed": armed}

    def armed_takeoffs(self):
        """Armed on the ground: NAV_TAKEOFF to a non-finite or absurd altitude (AMSL, p7),
        COMMAND_LONG and COMMAND_INT (z), must be refused and the vehicle stay on the ground."""
        a = self.api
        r = a.command(400, (1,))
        if r != ACCEPTED:
            self.problem(f"arming (to test the take-off altitudes) refused: {r}")
            return {"armed": False}
        results = []
        for v in [INF, -INF, 1e30, -1e30, 1e7, -1e7]:
            results.append(("long", v, a.command(22, (NAN,) * 6 + (v,))))
            a.mav.command_int_send(1, 1, 0, 22, 0, 0, NAN, NAN, NAN, NAN, 0, 0, v)
            try:
                ack = a.wait_msg("COMMAND_ACK 22 (INT)", "COMMAND_ACK",
                                 lambda m: m.command == 22, 2.0)
                results.append(("int", v, ack.result))
            except TimeoutError:
                results.append(("int", v, None))
        a.pump(0.5)
        bad = [x for x in results if x[2] != DENIED]
        if bad:
            self.problem(f"take-off to a bad altitude not DENIED: {bad}")
        texts = sorted({t for (_, _, t) in a.statustexts if t.startswith("Takeoff refused")})
        for want in ("altitude not finite", "altitude out of range"):
            if not any(want in t for t in texts):
                self.problem(f"no STATUSTEXT 'Takeoff refused: {want}': {texts}")
        landed = a.landed_state
        r = a.command(400, (0,))
        a.wait_state("disarmed", lambda: not a.armed(), 5.0)
        if landed != c.LANDED_ON_GROUND:
            self.problem(f"after the bad take-offs landed_state {landed}")
        return {"results": [[k, repr(v), res] for (k, v, res) in results],
                "texts": texts, "disarm": r}

    def param_attacks(self, before):
        mav = self.api.mav
        names = sorted(before)
        echoes_bad, accepted = [], []
        sent = 0
        for name in names:
            old = before[name][0]
            since = len(self._echo_log)
            for v in BAD_FLOATS:
                mav.param_set_send(1, 1, name.encode(), v, 9)
                sent += 1
            self.api.wait(f"echoes of {name}",
                          lambda m, s=since, n=name: sum(
                              1 for e in self._echo_log[s:] if e[0] == n) >= len(BAD_FLOATS),
                          3.0)
            changed = False
            for (nm, val) in self._echo_log[since:]:
                if nm == name and val != old:
                    changed = True
                    # A NaN is never a value; ±Inf or ±1e30 may be in a parameter's range
                    # (TRK_MAX_NOM's is [0, +Inf]: the harness checks them against the ranges).
                    (echoes_bad if math.isnan(val) else accepted).append((name, val))
            if changed:
                # Put it back, so that the state compared at the end is the one before.
                mav.param_set_send(1, 1, name.encode(), old, before[name][1])
                self.api.wait_msg(f"the restored {name}", "PARAM_VALUE",
                                  lambda m, n=name, o=old: m.param_id == n and m.param_value == o,
                                  3.0)
        if echoes_bad:
            self.problem(f"PARAM_SET echoes with a NaN: {echoes_bad[:5]}")
        # An INT32 parameter set to 2.5; unknown names.
        int_names = [n for n in names if before[n][1] == 6]
        since_t = time.monotonic()
        if int_names:
            mav.param_set_send(1, 1, int_names[0].encode(), 2.5, 6)
            sent += 1
        unknown = [b"NO_SUCH_PARAM", b"", b"ABCDEFGHIJKLMNOP", b"\xff\xfe\x80", b"cbf_delta"]
        for u in unknown:
            mav.param_set_send(1, 1, u, 1.0, 9)
            sent += 1
        self.api.pump(1.5)
        texts = [t for (w, _, t) in self.api.statustexts if w >= since_t]
        if not any("unknown parameter" in t for t in texts):
            self.problem(f"no STATUSTEXT about an unknown parameter: {texts}")
        if int_names and not any(int_names[0] in t for t in texts):
            self.problem(f"no STATUSTEXT naming {int_names[0]} (set to 2.5): {texts}")
        accepted = sorted(set(accepted))
        return {"params": len(names), "sent": sent, "texts": texts[:8],
                "accepted": [[n, repr(v)] for (n, v) in accepted]}

    def _echo_hook(self, msg):
        if msg.get_type() == "PARAM_VALUE":
            self._echo_log.append((msg.param_id, msg.param_value))

    def mission_ack(self, what, timeout=2.0, link=None, pred=None):
        link = link or self.api
        try:
            return link.wait_msg(what, "MISSION_ACK",
                                 lambda m: m.mission_type in (FENCE, 0, 2, 255)
                                 and (pred is None or pred(m)), timeout).type
        except TimeoutError:
            return None

    def item(self, link, seq, radius=2.0, lat=None, lon=None, frame=None, command=5004,
             mission_type=FENCE, target=1):
        mm = self.mm
        home = c.DEFAULT_HOME_DEG
        lat = int(round((home[0] + 0.01) * 1e7)) if lat is None else lat
        lon = int(round(home[1] * 1e7)) if lon is None else lon
        frame = mm.MAV_FRAME_GLOBAL_INT if frame is None else frame
        link.mav.mission_item_int_send(target, 1, seq, frame, command, 0, 0, radius, 0, 0, 0,
                                       lat, lon, 0.0, mission_type)

    def fence_attacks(self, baseline):
        a = self.api
        out = {}
        # Bad items: each one item of a one-item upload; the answer is the MISSION_ACK.
        cases = [("radius NaN", dict(radius=NAN), M_INVALID_PARAM1),
                 ("radius +Inf", dict(radius=INF), M_INVALID_PARAM1),
                 ("radius -Inf", dict(radius=-INF), M_INVALID_PARAM1),
                 ("radius -1", dict(radius=-1.0), M_INVALID_PARAM1),
                 ("radius 0", dict(radius=0.0), M_INVALID_PARAM1),
                 ("radius 1e30", dict(radius=1e30), M_INVALID_PARAM1),
                 ("lat 91", dict(lat=910000000), M_INVALID_PARAM5_X),
                 ("lat -91", dict(lat=-910000000), M_INVALID_PARAM5_X),
                 ("lat INT32_MAX", dict(lat=2 ** 31 - 1), M_INVALID_PARAM5_X),
                 ("lon 181", dict(lon=1810000000), M_INVALID_PARAM6_Y),
                 ("lon INT32_MIN", dict(lon=-(2 ** 31)), M_INVALID_PARAM6_Y),
                 ("frame LOCAL_NED", dict(frame=1), M_UNSUPPORTED_FRAME),
                 ("frame 200", dict(frame=200), M_UNSUPPORTED_FRAME),
                 ("inclusion polygon", dict(command=5001), M_UNSUPPORTED),
                 ("command 16", dict(command=16), M_UNSUPPORTED)]
        items = {}
        for name, kw, want in cases:
            a.mav.mission_count_send(1, 1, 1, FENCE)
            try:
                a.wait_msg("MISSION_REQUEST_INT 0", "MISSION_REQUEST_INT",
                           lambda m: m.seq == 0 and m.mission_type == FENCE, 2.0)
            except TimeoutError:
                self.problem(f"{name}: no MISSION_REQUEST_INT")
                continue
            self.item(a, 0, **kw)
            got = self.mission_ack(f"MISSION_ACK for {name}")
            items[name] = got
            if got != want:
                self.problem(f"fence item {name}: MISSION_ACK {got}, wanted {want}")
        out["items"] = items
        # Counts: over the capacity, huge; mission types not supported.
        counts = {}
        for label, cnt, mtype, want in [("count 33", 33, FENCE, M_NO_SPACE),
                                        ("count 65535", 65535, FENCE, M_NO_SPACE),
                                        ("mission type 0", 1, 0, M_UNSUPPORTED),
                                        ("rally type 2", 1, 2, M_UNSUPPORTED),
                                        ("type 255", 1, 255, M_UNSUPPORTED)]:
            a.mav.mission_count_send(1, 1, cnt, mtype)
            got = self.mission_ack(f"MISSION_ACK for {label}",
                                   pred=lambda m, t=mtype: m.mission_type == t)
            counts[label] = got
            if got != want:
                self.problem(f"MISSION_COUNT {label}: MISSION_ACK {got}, wanted {want}")
        out["counts"] = counts
        # The last refused item again (as a client whose ACK was lost): the same answer.
        self.item(a, 0, command=16)
        got = self.mission_ack("MISSION_ACK for the repeated last item")
        out["last_item_repeated"] = got
        if got != M_UNSUPPORTED:
            self.problem(f"the last item repeated: MISSION_ACK {got}, wanted {M_UNSUPPORTED}")
        # An item with no upload started.
        self.item(a, 7)
        got = self.mission_ack("MISSION_ACK for an item with no upload")
        out["item_without_upload"] = got
        if got != M_ERROR:
            self.problem(f"an item with no upload: MISSION_ACK {got}, wanted {M_ERROR}")
        # Out of order, a duplicate, then left half-way: re-requests, then cancelled.
        requests = []

        def req_hook(m):
            if m.get_type() == "MISSION_REQUEST_INT" and m.mission_type == FENCE:
                requests.append((time.monotonic(), m.seq))
        a.hooks.append(req_hook)
        a.mav.mission_count_send(1, 1, 3, FENCE)
        a.pump(0.1)
        t_ooo = time.monotonic()
        self.item(a, 2)  # out of order: item 0 is asked for again, at once
        a.pump(0.1)
        t_first = time.monotonic()
        self.item(a, 0)
        a.pump(0.1)
        t_left = time.monotonic()
        self.item(a, 0)  # a duplicate: item 1 is asked for again, at once
        a.pump(0.1)
        got = self.mission_ack("the cancellation of the upload left half-way", timeout=6.0)
        a.hooks.remove(req_hook)
        seqs = [s for (_, s) in requests]
        # (The first retry comes 0.5 s after the last item taken, 0.4 s after t_left.)
        after_ooo = [s for (t, s) in requests if t_ooo < t < t_first]
        after_dup = [s for (t, s) in requests if t_left < t < t_left + 0.25]
        retries = [s for (t, s) in requests if t > t_left + 0.25]
        out["half_way"] = {"requests": seqs, "after_out_of_order": after_ooo,
                           "after_duplicate": after_dup, "retries_after_silence": len(retries),
                           "ack": got}
        if after_ooo != [0] or after_dup != [1]:
            self.problem(f"out-of-order/duplicate items: requests {after_ooo}, {after_dup}")
        if got != M_OPERATION_CANCELLED or retries != [1] * 5:
            self.problem(f"an upload left half-way: retries {retries}, ack {got}")
        # Two uploads interleaved from two clients (two sockets = two peers).
        b = c.Link(f"udpout:127.0.0.1:{c.GCS_LISTEN_PORT + self.n}", self.deadline)
        b.mav.srcSystem = 246
        b_acks = []
        b.hooks.append(lambda m: b_acks.append(m.type) if m.get_type() == "MISSION_ACK" else None)
        b.pump(0.3)
        a.mav.mission_count_send(1, 1, 2, FENCE)
        r0 = a.wait_msg("A's request 0", "MISSION_REQUEST_INT", lambda m: m.seq == 0, 2.0)
        b.mav.mission_count_send(1, 1, 2, FENCE)
        b.pump(0.5)
        b_count = list(b_acks)
        self.item(a, 0)
        r1 = a.wait_msg("A's request 1", "MISSION_REQUEST_INT", lambda m: m.seq == 1, 2.0)
        self.item(b, 0)
        b.pump(0.5)
        b_item = b_acks[len(b_count):]
        self.item(a, 1, radius=NAN)  # A ends its own upload with a refused item
        a_end = self.mission_ack("A's MISSION_ACK")
        out["interleaved"] = {"a_requests": [r0.seq, r1.seq], "b_count_ack": b_count,
                              "b_item_ack": b_item, "a_end": a_end}
        if not b_count or b_count[0] != M_DENIED:
            self.problem(f"B's MISSION_COUNT during A's upload: {b_count} (wanted DENIED)")
        if not b_item or b_item[0] == M_ACCEPTED:
            self.problem(f"B's item during A's upload: {b_item}")
        if a_end != M_INVALID_PARAM1:
            self.problem(f"A's upload after B's attempts: MISSION_ACK {a_end}")
        b.conn.close()
        # A download past the end.
        a.mav.mission_request_int_send(1, 1, len(baseline) + 5, FENCE)
        got = self.mission_ack("MISSION_ACK for a request past the end")
        out["request_past_end"] = got
        if got != M_INVALID_SEQUENCE:
            self.problem(f"MISSION_REQUEST_INT past the end: {got}")
        return out

    def ids(self):
        a = self.api
        out = {}
        ack_from = len(self.acks)
        # Not for us: another system, the broadcast of another system, another component.
        for ts, tc in ((2, 1), (255, 0), (1, 100), (1, 250)):
            a.mav.command_long_send(ts, tc, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            a.mav.param_set_send(ts, tc, b"MIS_TAKEOFF_ALT", 7.0, 9)
            a.mav.mission_count_send(ts, tc, 1, FENCE)
        a.pump(1.0)
        stray = [m for m in self.acks[ack_from:] if m.command == 400]
        out["not_for_us_acks"] = len(stray)
        if stray or a.armed():
            self.problem(f"ARM for another system/component: {len(stray)} ACKs, "
                         f"armed {a.armed()}")
        # From unusual source ids: answered to them.
        answered = {}
        for sysid, compid in ((0, 0), (255, 255), (1, 1), (42, 0)):
            mav = self.mm.MAVLink(a.conn, srcSystem=sysid, srcComponent=compid)
            mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
            try:
                ack = a.wait_msg("the ACK", "COMMAND_ACK",
                                 lambda m: m.command == 512 and m.target_system == sysid
                                 and m.target_component == compid, 2.0)
                answered[f"{sysid}/{compid}"] = ack.result
            except TimeoutError:
                answered[f"{sysid}/{compid}"] = None
        out["answered_to"] = answered
        if any(v != ACCEPTED for v in answered.values()):
            self.problem(f"REQUEST_MESSAGE from unusual source ids: {answered}")
        return out

    def rate(self):
        """Faster than the loop: PARAM_REQUEST_LIST, then refused setpoints, as fast as one
        socket sends."""
        out = {}
        mm = self.mm
        for name, addr, make in (
                ("param_request_list", self.gcs_addr,
                 lambda: self.frames.pack(mm.MAVLink_param_request_list_message(1, 1))),
                ("setpoints", self.api_addr,
                 lambda: self.frames.pack(mm.MAVLink_set_position_target_local_ned_message(
                     0, 1, 1, 1, 2552, NAN, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)))):
            s = self.raw()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            n = 0
            data = make()
            t0 = time.monotonic()

            def during():
                nonlocal n
                for _ in range(200):
                    self.blast(s, addr, data)
                    n += 1
            rates = self.window(self.args.flood_s, during)
            wall = time.monotonic() - t0
            self.count("gcs" if addr == self.gcs_addr else "api", f"rate_{name}", n)
            out[name] = {"sent": n, "per_wall_s": n / wall, "rates": rates}
            s.close()
        return out

    def simport(self):
        """Random bytes and mutated frames to the simulator's UDP port."""
        addr = ("127.0.0.1", self.args.sim_port)
        socks = [self.raw() for _ in range(4)]
        sent = {"random": 0, "mutated": 0}
        kinds = ["bit_flip", "wrong_length", "wrong_crc", "unknown_id", "truncated"]

        def during():
            for _ in range(50):
                if self.rng.random() < 0.5:
                    data = self.rng.randbytes(self.rng.randrange(1, 280))
                    sent["random"] += 1
                else:
                    data = self.frames.mutated(self.rng.choice(kinds))
                    sent["mutated"] += 1
                self.blast(self.rng.choice(socks), addr, data)
        rates = self.window(self.args.flood_s * 2, during)
        for s in socks:
            s.close()
        self.count("sim", "random", sent["random"])
        self.count("sim", "mutated", sent["mutated"])
        return {"sent": sent, "rates": rates}

    def run(self, phases):
        a = self.api
        a.wait_heartbeat()
        self.gcs.wait_heartbeat()
        a.wait_health_and_home()
        self._echo_log = []
        a.hooks.append(self._echo_hook)
        before = self.snapshot()
        self.result["before"] = {"state": before["state"], "params": len(before["params"]),
                                 "fence_items": len(before["fence"])}
        self.result["baseline_rates"] = self.window(2.0)
        for ph in phases:
            c.log("phase", ph)
            t0 = time.monotonic()
            if ph == "floods":
                self.result["floods"] = self.floods()
            elif ph == "setpoints":
                self.result["setpoints"] = self.setpoints()
            elif ph == "commands":
                self.result["commands"] = self.commands()
            elif ph == "params":
                self.result["params"] = self.param_attacks(before["params"])
            elif ph == "fence":
                self.result["fence"] = self.fence_attacks(before["fence"])
            elif ph == "ids":
                self.result["ids"] = self.ids()
            elif ph == "rate":
                self.result["rate"] = self.rate()
            elif ph == "simport":
                self.result["simport"] = self.simport()
            self.result.setdefault("phase_wall_s", {})[ph] = round(time.monotonic() - t0, 2)
        a.pump(1.0)
        after = self.snapshot()
        self.result["after"] = {"state": after["state"], **self.compare(before, after, "after")}
        self.result["after_rates"] = self.window(2.0)
        self.result["sent"] = self.sent
        self.result["problems"] = self.problems


def main():
    def extra(p):
        p.add_argument("--phases", default="floods,setpoints,commands,params,fence,ids,rate")
        p.add_argument("--flood", type=int, default=4000, help="datagrams per client port")
        p.add_argument("--flood-s", type=float, default=2.0, help="wall seconds per flood")
        p.add_argument("--sim-port", type=int, default=None)
    args = c.parse_args(__doc__, extra)
    deadline = time.monotonic() + args.timeout
    result = {"client": "hostile_clients", "instance": args.instance, "ok": False}
    h = None
    try:
        h = Hostile(args, deadline)
        h.run([p for p in args.phases.split(",") if p])
        result.update(h.result)
        result["ok"] = not h.problems
        if h.problems:
            result["error"] = "; ".join(h.problems[:6])
    except Exception as e:  # noqa: BLE001 - every failure ends in the JSON line
        if h is not None:
            result.update(h.result)
            result["problems"] = h.problems
            result["sent"] = h.sent
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
