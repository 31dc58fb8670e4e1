#!/usr/bin/env python3
"""The geofenced offboard flight with pymavlink, on the offboard/API link (udpin 14540+N):
connect, wait for health and home, arm, take off, upload an exclusion circle across the path
(MISSION_ITEM_INT frame GLOBAL_INT), stream a position setpoint behind the circle, then a
velocity setpoint back towards it, land, wait for the disarm. Asserts from its own
LOCAL_POSITION_NED that the vehicle never entered the circle, reached the goal and tracked
the velocity where the circle was out of the way; and that the barrier's NAMED_VALUE_FLOAT
CBF_H / CBF_OBS stream once asked for (SET_MESSAGE_INTERVAL). Prints one JSON line.
"""
import math
import time

import _common as c


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink", "instance": args.instance, "ok": False, "reached": False,
              "velocity_tracked": False, "disarmed": False}
    fence = None
    try:
        link, home_deg, home_ne = c.take_off_from_home(args, deadline)
        c.log("healthy; home", home_deg, home_ne)
        c.log("airborne at", link.pos)

        centre_deg = c.offset_deg(home_deg, *c.FENCE_NE)
        link.upload_fence(centre_deg, c.FENCE_RADIUS_M)
        fence = c.FenceWatch((home_ne[0] + c.FENCE_NE[0], home_ne[1] + c.FENCE_NE[1]),
                             c.FENCE_RADIUS_M)
        link.hooks.append(lambda m: fence.add(m.x, m.y) if m.get_type() == "LOCAL_POSITION_NED"
                          else None)
        c.log("fence uploaded at", centre_deg)

        # The barrier's live values, off by default on this link: 10 Hz.
        named = {}

        def on_named(m):
            if m.get_type() == "NAMED_VALUE_FLOAT":
                if m.name == "CBF_H":
                    named["CBF_H"] = min(named.get("CBF_H", math.inf), m.value)
                else:
                    named.setdefault(m.name, set()).add(m.value)

        link.hooks.append(on_named)
        r = link.command(link.mav_mod.MAV_CMD_SET_MESSAGE_INTERVAL, (251, 100000))
        if r != 0:
            raise AssertionError(f"SET_MESSAGE_INTERVAL NAMED_VALUE_FLOAT 10 Hz: result {r}")

        alt = link.pos[2]
        link.start_offboard(link.pos)
        goal = (home_ne[0] + c.GOAL_NE[0], home_ne[1] + c.GOAL_NE[1], alt)
        link.setpoint = ("pos", goal)
        link.wait_state("the goal", lambda: ((link.pos[0] - goal[0]) ** 2 +
                                             (link.pos[1] - goal[1]) ** 2) ** 0.5
                        < c.GOAL_TOLERANCE_M, 60.0)
        result["reached"] = True
        c.log("goal reached at", link.pos, "closest to the circle so far", fence.min_distance)

        track = c.VelocityTrack(c.VELOCITY_NED, fence)
        link.hooks.append(lambda m: track.add(m.x, m.y, m.vx, m.vy, m.vz)
                          if m.get_type() == "LOCAL_POSITION_NED" else None)
        link.setpoint = ("vel", c.VELOCITY_NED)
        link.wait_state("the end of the velocity phase", lambda: track.done, c.VELOCITY_MAX_S + 5.0)
        result.update(track.summary())
        result["named_value_float"] = {k: (sorted(v) if isinstance(v, set) else v)
                                       for k, v in named.items()}
        result["velocity_tracked"] = track.ok()
        if link.custom_mode != c.MODE_OFFBOARD:
            raise AssertionError(f"left OFFBOARD during the flight: custom_mode {link.custom_mode}")
        link.setpoint = ("vel", (0.0, 0.0, 0.0))
        link.pump(1.0)
        link.land_and_disarm()
        result["disarmed"] = True
        result["landed_state"] = link.landed_state
        if not {"CBF_H", "CBF_OBS"} <= set(named):
            raise AssertionError(f"NAMED_VALUE_FLOAT CBF_H and CBF_OBS expected in flight "
                                 f"(SET_MESSAGE_INTERVAL 251 at 10 Hz), got {sorted(named)}")
        if not fence.outside():
            raise AssertionError(f"entered the exclusion circle: {fence.min_distance:.3f} m "
                                 f"from its centre, radius {fence.radius} m")
        if not track.ok():
            raise AssertionError(f"velocity not tracked away from the circle: worst error "
                                 f"{track.worst:.3f} m/s over {track.samples} samples")
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - every failure ends in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    if fence is not None:
        result.update(fence.summary())
    c.finish(result)


if __name__ == "__main__":
    main()
