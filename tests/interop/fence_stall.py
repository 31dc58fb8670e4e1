#!/usr/bin/env python3
"""A setpoint straight behind a fence circle, with pymavlink on the offboard/API link: the
geometry leaves no way round (the paper's Theorem 1 attractor set), so the vehicle must stop
outside the circle and the firmware must report a stall. Asserts from the client's own
telemetry that the vehicle never entered the circle, came to rest short of it, and that a
STATUSTEXT reported the stall. Prints one JSON line.
"""
import math
import time

import _common as c

CIRCLE_NE, RADIUS_M = (8.0, 0.0), 2.0
GOAL_NE = (16.0, 0.0)


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink-fence-stall", "instance": args.instance, "ok": False}
    try:
        link, home_deg, h = c.take_off_from_home(args, deadline)
        alt = link.pos[2]
        fence = c.FenceWatch((h[0] + CIRCLE_NE[0], h[1] + CIRCLE_NE[1]), RADIUS_M)
        link.upload_fence(c.offset_deg(home_deg, *CIRCLE_NE), RADIUS_M)
        link.hooks.append(lambda m: fence.add(m.x, m.y)
                          if m.get_type() == "LOCAL_POSITION_NED" else None)
        link.start_offboard(link.pos)
        link.setpoint = ("pos", (h[0] + GOAL_NE[0], h[1] + GOAL_NE[1], alt))
        stalled = lambda: any("stall" in t for _, _, t in link.statustexts)  # noqa: E731
        link.wait_state("a stall report", stalled, 60.0)
        stop = link.pos
        speed = math.hypot(link.vel[0], link.vel[1]) if hasattr(link, "vel") else None
        result.update(fence.summary())
        result["stopped_at_north_m"] = stop[0] - h[0]
        result["speed_at_report_m_s"] = speed
        result["stall_text"] = next(t for _, _, t in link.statustexts if "stall" in t)
        link.setpoint = ("pos", (h[0], h[1], alt))
        link.wait_state("back home", lambda: math.hypot(link.pos[0] - h[0],
                                                        link.pos[1] - h[1])
                        < c.GOAL_TOLERANCE_M, 60.0)
        link.land_and_disarm()
        if fence.min_distance < RADIUS_M:
            raise AssertionError(f"entered the circle: {fence.min_distance}")
        if not stop[0] - h[0] < CIRCLE_NE[0] - RADIUS_M:
            raise AssertionError(f"did not stop short of the circle: {stop}")
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - reported in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
