#!/usr/bin/env python3
"""A fence replaced in flight, with pymavlink on the offboard/API link (udpin 14540+N): arm,
take off, upload circle A across the way north and fly offboard to a goal behind it; there,
replace the fence by circle B across the way back, and fly back home. Asserts from the
client's own LOCAL_POSITION_NED that the vehicle never entered A while A was the fence, never
entered B once B was, and flew through A's old circle on the way back (A is gone). Prints one
JSON line.
"""
import math
import time

import _common as c

GOAL_NE = (20.0, 0.0)
A_NE, A_RADIUS_M = (10.0, 0.5), 3.0
B_NE, B_RADIUS_M = (4.0, -0.5), 1.5


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink-fence-replace", "instance": args.instance, "ok": False}
    try:
        link, home_deg, h = c.take_off_from_home(args, deadline)
        alt = link.pos[2]

        a = c.FenceWatch((h[0] + A_NE[0], h[1] + A_NE[1]), A_RADIUS_M)
        link.upload_fence(c.offset_deg(home_deg, *A_NE), A_RADIUS_M)
        watch = [a]
        link.hooks.append(lambda m: [w.add(m.x, m.y) for w in watch]
                          if m.get_type() == "LOCAL_POSITION_NED" else None)
        link.start_offboard(link.pos)
        goal = (h[0] + GOAL_NE[0], h[1] + GOAL_NE[1], alt)
        link.setpoint = ("pos", goal)
        link.wait_state("the goal behind A", lambda: math.hypot(link.pos[0] - goal[0],
                                                                  link.pos[1] - goal[1])
                        < c.GOAL_TOLERANCE_M, 60.0)
        result["A_while_fenced"] = a.summary()

        # Replace A by B, in flight, and fly back home through A's old circle.
        link.upload_fence(c.offset_deg(home_deg, *B_NE), B_RADIUS_M)
        watch.clear()
        b = c.FenceWatch((h[0] + B_NE[0], h[1] + B_NE[1]), B_RADIUS_M)
        a_after = c.FenceWatch(a.centre, A_RADIUS_M)
        watch.extend([b, a_after])
        back = (h[0], h[1], alt)
        link.setpoint = ("pos", back)
        link.wait_state("home behind B", lambda: math.hypot(link.pos[0] - back[0],
                                                            link.pos[1] - back[1])
                        < c.GOAL_TOLERANCE_M, 60.0)
        result["B_after_replacement"] = b.summary()
        result["A_after_replacement"] = a_after.summary()
        link.land_and_disarm()
        if a.min_distance < A_RADIUS_M:
            raise AssertionError(f"entered circle A while it was the fence: {a.min_distance}")
        if b.min_distance < B_RADIUS_M:
            raise AssertionError(f"entered circle B after the replacement: {b.min_distance}")
        if a_after.min_distance >= A_RADIUS_M:
            raise AssertionError("circle A still kept the vehicle out after it was replaced: "
                                 f"{a_after.min_distance}")
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - reported in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
