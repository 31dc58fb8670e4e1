#!/usr/bin/env python3
"""The real-time soak's client (docs/reliability.md §6): pymavlink on the offboard/API link of
`cbfly-sim sitl --instance N`, flying the waypoint square of soak-fenced-square.toml (home,
20 m north, then east, then back) through its fence circles for `--duration` seconds of wall
clock, at PX4's pace (setpoints at 20 Hz, HEARTBEAT at 1 Hz: `_common.Link`).

A corner is reached within 1 m, or given up after 60 s (a vehicle the barrier holds behind a
circle). It counts the frames it received from the autopilot, the frames it lost (gaps in the
autopilot's sequence numbers on this link) and the times the vehicle left OFFBOARD, and prints
one JSON line.
"""
import time

import _common as c

REACHED_M = 1.0
CORNER_TIMEOUT_S = 60.0


def main():
    args = c.parse_args(__doc__, lambda p: (
        p.add_argument("--duration", type=float, default=3600.0,
                       help="fly the square this long (wall clock) [s]"),
        p.add_argument("--side", type=float, default=20.0, help="the square's side [m]")))
    start = time.monotonic()
    # The overall deadline: the flight, plus the set-up.
    deadline = start + args.duration + 180.0
    counts = {"frames": 0, "lost_frames": 0, "offboard_exits": 0}
    last_seq = [None]
    result = {"client": "pymavlink soak", "ok": False}
    link = None
    try:
        link, _home_deg, (hn, he) = c.take_off_from_home(args, deadline)

        def count(msg):
            if msg.get_srcComponent() != c.VEHICLE_COMPONENT:
                return
            counts["frames"] += 1
            s = msg.get_seq()
            if last_seq[0] is not None:
                counts["lost_frames"] += (s - last_seq[0] - 1) % 256
            last_seq[0] = s
            if (msg.get_type() == "HEARTBEAT" and link.custom_mode == c.MODE_OFFBOARD
                    and msg.custom_mode != c.MODE_OFFBOARD and flying[0]):
                counts["offboard_exits"] += 1

        flying = [False]
        link.hooks.insert(0, count)
        altitude = link.pos[2]
        link.start_offboard((link.pos[0], link.pos[1], altitude))
        flying[0] = True
        setup_s = time.monotonic() - start
        s = args.side
        corners = [(hn, he), (hn + s, he), (hn + s, he + s), (hn, he + s)]
        k, reached, timeouts = 1, 0, 0
        end = time.monotonic() + args.duration
        while time.monotonic() < end:
            n, e = corners[k]
            link.setpoint = ("pos", (n, e, altitude))
            try:
                link.wait_state(f"corner {k}", lambda: link.pos is not None and (
                    (link.pos[0] - n) ** 2 + (link.pos[1] - e) ** 2) ** 0.5 < REACHED_M,
                    min(CORNER_TIMEOUT_S, max(0.01, end - time.monotonic())))
                reached += 1
            except TimeoutError:
                if time.monotonic() < end:
                    timeouts += 1
            if link.custom_mode != c.MODE_OFFBOARD:
                link.command(c.mavutil().mavlink.MAV_CMD_DO_SET_MODE, (1, 6, 0))
            k = (k + 1) % len(corners)
        flying[0] = False
        result.update(counts)
        result.update({
            "ok": counts["offboard_exits"] == 0 and reached > 0,
            "setup_s": setup_s,
            "flown_s": args.duration,
            "corners_reached": reached,
            "corner_timeouts": timeouts,
            "laps": reached // len(corners),
            "setpoints_sent": link.setpoints_sent,
            "statustext": sorted({t for _, _, t in link.statustexts}),
        })
    except (TimeoutError, AssertionError) as ex:
        result["error"] = str(ex)
        result.update(counts)
    c.finish(result)


if __name__ == "__main__":
    main()
