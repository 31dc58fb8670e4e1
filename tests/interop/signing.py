#!/usr/bin/env python3
"""MAVLink 2 signing against `cbfly-sim sitl --signing-key FILE`, with pymavlink's signing
(MAVLinkSigning), on the offboard API link (we send to udp 127.0.0.1:14580+N):

1. a signed client (a mavutil connection with `setup_signing(key)`) is answered: a HEARTBEAT,
   a PARAM_REQUEST_READ;
2. an unsigned client and a client signing with another key (raw UDP sockets of their own)
   send a PARAM_SET, an arm command and a HEARTBEAT: they get no datagram back, and the
   parameter and the arming state are unchanged;
3. the signed client sets the parameter twice (answered by PARAM_VALUE echoes); the first
   PARAM_SET, captured as sent, replayed from another socket onto the API link and onto the
   ground-station link (18570+N), gets nothing and changes nothing;
4. the firmware's frames, received raw by a signed observer, verify in a pymavlink parser with
   the key (link id 1, the API link) and all fail in one with another key;
5. an unsigned SETUP_SIGNING is refused with a STATUSTEXT; a SETUP_SIGNING signed with the key
   replaces it (STATUSTEXT, signed with the new key), after which the old key gets nothing and
   the new one is answered; a SETUP_SIGNING of the all-zero key turns signing off, and then an
   unsigned client is answered.

With `--shared-link` (the firmware on QEMU, whose client links are UARTs behind a bridge
that sends the firmware's frames to every client of the link, as a telemetry radio does),
"gets nothing" in 2, 3 and 5 means no answer to what the refused client sent: no PARAM_VALUE
and no COMMAND_ACK among the frames it receives.

Prints one JSON line (exit 0 only when every check held).
"""
import os
import socket
import time

import _common as c

PARAM = "MIS_TAKEOFF_ALT"
# PX4 custom_mode/base_mode: MAV_MODE_FLAG_SAFETY_ARMED.
ARMED_FLAG = 128


def signing_now():
    """pymavlink's signing timestamp: 10 µs units since 2015-01-01 UTC."""
    return int((time.time() - 1420070400) * 100000)


class Raw:
    """A client on its own UDP socket: frames packed by a pymavlink MAVLink object (signed
    with `key` on `link_id`, or unsigned), datagrams received raw."""

    def __init__(self, mavlink, port, key=None, link_id=0):
        self.mavlink = mavlink
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = mavlink.MAVLink(None, srcSystem=c.OUR_SYSTEM, srcComponent=c.OUR_COMPONENT)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = signing_now()

    def send(self, msg, to=None):
        b = msg.pack(self.mav)
        self.sock.sendto(b, to or self.addr)
        return b

    def send_bytes(self, b, to=None):
        self.sock.sendto(b, to or self.addr)

    def datagrams(self, seconds):
        """Every datagram received within `seconds`."""
        out = []
        until = time.monotonic() + seconds
        while True:
            left = until - time.monotonic()
            if left <= 0:
                return out
            self.sock.settimeout(left)
            try:
                out.append(self.sock.recvfrom(65536)[0])
            except socket.timeout:
                return out


def verifying_parser(mavlink, key):
    """A pymavlink parser that accepts only frames signed with `key`."""
    p = mavlink.MAVLink(None)
    p.signing.secret_key = key
    p.signing.sign_outgoing = False
    p.signing.timestamp = signing_now()
    p.robust_parsing = True
    return p


def parse(parser, datagrams):
    """The messages `parser` accepted (its signing counters say what it refused)."""
    msgs = []
    for d in datagrams:
        for m in parser.parse_buffer(d) or []:
            if m.get_type() != "BAD_DATA":
                msgs.append(m)
    return msgs


# What answers a refused client's requests (a shared link carries everything else to it too).
ANSWERS = ("PARAM_VALUE", "COMMAND_ACK")


def answers(mavlink, key, datagrams, shared):
    """What of `datagrams` counts as an answer: on a shared link the PARAM_VALUE and
    COMMAND_ACK frames (parsed, signed with `key` or not), else every datagram."""
    if not shared:
        return datagrams
    plain = mavlink.MAVLink(None)
    plain.robust_parsing = True
    return [m for m in parse(plain, datagrams) if m.get_type() in ANSWERS]


def hostile_burst(mavlink, client, value):
    """A PARAM_SET, an arm command and a HEARTBEAT from `client`."""
    client.send(mavlink.MAVLink_param_set_message(
        c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, PARAM.encode(), value, 9))
    client.send(mavlink.MAVLink_command_long_message(
        c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    client.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))


def main():
    def extra(p):
        p.add_argument("--key-file", required=True, help="the sitl's key (64 hex characters)")
        p.add_argument("--shared-link", action="store_true",
                       help="the client links reach every client with every frame (QEMU)")
    args = c.parse_args(__doc__, extra)
    deadline = time.monotonic() + args.timeout
    key = bytes.fromhex(open(args.key_file).read().strip())
    wrong_key = bytes(b ^ 0xFF for b in key)
    new_key = os.urandom(32)
    api = c.API_LISTEN_PORT + args.instance
    gcs = c.GCS_LISTEN_PORT + args.instance
    result = {"client": "pymavlink-signing", "instance": args.instance, "ok": False}
    m = c.mavutil()
    mavlink = m.mavlink
    try:
        conn = m.mavlink_connection(f"udpout:127.0.0.1:{api}", source_system=c.OUR_SYSTEM,
                                    source_component=c.OUR_COMPONENT, dialect="common")
        conn.setup_signing(key, sign_outgoing=True, link_id=3)
        sig = conn.mav.signing
        # The vehicle streams to this client while the script attends to the others: a large
        # receive buffer keeps the kernel from dropping an answer in the backlog.
        for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
            try:
                conn.port.setsockopt(socket.SOL_SOCKET, opt, 8 << 20)
                break
            except (OSError, TypeError):
                continue

        def drain(seconds=2.0):
            """Reads the backlog (what was streamed meanwhile) until the socket is empty."""
            until = time.monotonic() + seconds
            while time.monotonic() < until and conn.recv_match(blocking=False) is not None:
                pass

        def wait(what, mtype, pred=lambda _: True, timeout=10.0, resend=None):
            until = min(deadline, time.monotonic() + timeout)
            next_send = 0.0
            while time.monotonic() < until:
                if resend and time.monotonic() >= next_send:
                    resend()
                    next_send = time.monotonic() + 0.5
                msg = conn.recv_match(type=mtype, blocking=True, timeout=0.1)
                if msg is not None and msg.get_srcSystem() == c.VEHICLE_SYSTEM and pred(msg):
                    return msg
            raise AssertionError(f"no {what} within {timeout} s (signing: good "
                                 f"{sig.goodsig_count}, bad {sig.badsig_count}, unsigned "
                                 f"{sig.unsigned_count})")

        def heartbeat():
            conn.mav.heartbeat_send(6, 8, 0, 0, 4, 3)

        def read_param():
            return wait(f"PARAM_VALUE {PARAM}", "PARAM_VALUE", lambda p: p.param_id == PARAM,
                        resend=lambda: conn.mav.param_request_read_send(
                            c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, PARAM.encode(), -1)
                        ).param_value

        def set_param(value):
            msg = conn.mav.param_set_encode(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT,
                                            PARAM.encode(), value, 9)
            captured = msg.pack(conn.mav)
            conn.write(captured)
            # A lost echo is asked for again (a new frame, a new timestamp; the same value).
            echo = wait(f"the PARAM_VALUE echo of {PARAM} = {value}", "PARAM_VALUE",
                        lambda p: p.param_id == PARAM and abs(p.param_value - value) < 1e-6,
                        resend=lambda: conn.mav.param_set_send(
                            c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, PARAM.encode(), value, 9))
            return echo, captured

        # 1. The signed client is answered.
        hb = wait("a HEARTBEAT", "HEARTBEAT", resend=heartbeat, timeout=20.0)
        v0 = read_param()
        result["signed_client"] = {"answered": True, "goodsig": sig.goodsig_count,
                                   "badsig": sig.badsig_count, PARAM: v0}
        if sig.goodsig_count == 0 or sig.badsig_count or sig.unsigned_count:
            raise AssertionError(f"the vehicle's frames in pymavlink with the key: good "
                                 f"{sig.goodsig_count}, bad {sig.badsig_count}, unsigned "
                                 f"{sig.unsigned_count}")
        if hb.base_mode & ARMED_FLAG:
            raise AssertionError("the vehicle is armed before anything was sent")

        # 2. Unsigned and wrong-key clients get nothing and change nothing.
        unsigned = Raw(mavlink, api)
        wrong = Raw(mavlink, api, wrong_key, link_id=4)
        hostile_burst(mavlink, unsigned, v0 + 1.0)
        hostile_burst(mavlink, wrong, v0 + 2.0)
        shared = args.shared_link
        got_unsigned = answers(mavlink, key, unsigned.datagrams(1.0), shared)
        got_wrong = answers(mavlink, key, wrong.datagrams(0.2), shared)
        after = read_param()
        hb = wait("a HEARTBEAT", "HEARTBEAT")
        result["unsigned_client"] = {"datagrams": len(got_unsigned)}
        result["wrong_key_client"] = {"datagrams": len(got_wrong)}
        result["after_refused"] = {PARAM: after, "armed": bool(hb.base_mode & ARMED_FLAG)}
        if got_unsigned or got_wrong:
            raise AssertionError(f"refused clients were answered: unsigned {len(got_unsigned)}, "
                                 f"wrong key {len(got_wrong)} datagrams")
        if abs(after - v0) > 1e-6 or hb.base_mode & ARMED_FLAG:
            raise AssertionError(f"refused frames changed state: {PARAM} {v0} -> {after}, "
                                 f"base_mode {hb.base_mode}")

        # 3. Signed sets are answered; a captured one replayed changes nothing.
        va, vb = v0 + 0.5, v0 + 0.25
        _, captured = set_param(va)
        set_param(vb)
        replayer = Raw(mavlink, api)
        replayer.send_bytes(captured)
        replayer.send_bytes(captured, ("127.0.0.1", gcs))
        got_replay = answers(mavlink, key, replayer.datagrams(1.0), shared)
        after = read_param()
        result["replay"] = {"datagrams": len(got_replay), PARAM: after, "set": [va, vb]}
        if got_replay or abs(after - vb) > 1e-6:
            raise AssertionError(f"a replayed PARAM_SET ({PARAM} = {va}) was answered "
                                 f"({len(got_replay)} datagrams) or applied ({PARAM} = {after})")

        # 4. The firmware's frames verify with the key, and fail with another.
        observer = Raw(mavlink, api, key, link_id=5)
        observer.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        raw = observer.datagrams(2.5)
        good = verifying_parser(mavlink, key)
        bad = verifying_parser(mavlink, wrong_key)
        good_msgs = parse(good, raw)
        bad_msgs = parse(bad, raw)
        link_ids = sorted({getattr(x, "_link_id", None) for x in good_msgs}, key=str)
        result["outgoing"] = {
            "datagrams": len(raw),
            "with_key": {"messages": len(good_msgs), "goodsig": good.signing.goodsig_count,
                         "badsig": good.signing.badsig_count,
                         "unsigned": good.signing.unsigned_count, "link_ids": link_ids},
            "with_wrong_key": {"messages": len(bad_msgs), "goodsig": bad.signing.goodsig_count,
                               "badsig": bad.signing.badsig_count},
        }
        if (len(good_msgs) < 5 or good.signing.badsig_count or good.signing.unsigned_count
                or link_ids != [1]):
            raise AssertionError(f"the vehicle's frames with the key: {result['outgoing']}")
        if bad_msgs or bad.signing.goodsig_count or bad.signing.badsig_count < 5:
            raise AssertionError(f"the vehicle's frames with another key: {result['outgoing']}")

        # 5. SETUP_SIGNING: refused unsigned; with the key it rotates, then turns signing off.
        unsigned.send(mavlink.MAVLink_setup_signing_message(
            c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, new_key, signing_now()))
        texts = [x.text for x in parse(verifying_parser(mavlink, key), unsigned.datagrams(1.0))
                 if x.get_type() == "STATUSTEXT"]
        if texts != ["SETUP_SIGNING refused: not signed with the key"]:
            raise AssertionError(f"an unsigned SETUP_SIGNING was answered with {texts}")
        drain()
        conn.mav.setup_signing_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, new_key,
                                    signing_now())
        conn.setup_signing(new_key, sign_outgoing=True, link_id=3)
        sig = conn.mav.signing
        replaced = wait("the STATUSTEXT on the new key", "STATUSTEXT",
                        lambda t: t.text.startswith("Signing key replaced"), timeout=10.0)
        old = Raw(mavlink, api, key, link_id=6)
        old.send(mavlink.MAVLink_param_set_message(
            c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, PARAM.encode(), v0 + 3.0, 9))
        got_old = answers(mavlink, key, old.datagrams(1.0), shared)
        after = read_param()
        if got_old or abs(after - vb) > 1e-6:
            raise AssertionError(f"the replaced key was answered ({len(got_old)} datagrams) "
                                 f"or applied ({PARAM} = {after})")
        drain()
        conn.mav.setup_signing_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, bytes(32), 0)
        conn.mav.signing.secret_key = None
        conn.mav.signing.sign_outgoing = False
        off = wait("the STATUSTEXT saying signing is off", "STATUSTEXT",
                   lambda t: t.text.startswith("Signing off"), timeout=10.0)
        plain = Raw(mavlink, api)
        plain.send(mavlink.MAVLink_param_request_read_message(
            c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, PARAM.encode(), -1))
        plain_msgs = parse(mavlink.MAVLink(None), plain.datagrams(1.0))
        answered = [x for x in plain_msgs if x.get_type() == "PARAM_VALUE"]
        result["setup_signing"] = {"unsigned": texts, "replaced": replaced.text,
                                   "old_key_datagrams": len(got_old), "off": off.text,
                                   "unsigned_after_off": len(answered),
                                   "unsigned_after_off_signed": [
                                       bool(getattr(x, "_signed", False)) for x in answered]}
        if not answered or any(getattr(x, "_signed", False) for x in answered):
            raise AssertionError(f"after signing off: {result['setup_signing']}")
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - the result line says what failed
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
