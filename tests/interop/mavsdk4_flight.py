#!/usr/bin/env python3
"""The geofenced offboard flight with MAVSDK 4 (the native ctypes binding, `pip install
mavsdk>=4`; no mavsdk_server), on the offboard/API link (udpin 14540+N): connect, wait for
health (`is_global_position_ok and is_home_position_ok`), arm, take off, upload an exclusion
circle across the path (the Geofence plugin), offboard position setpoint behind the circle,
then a velocity setpoint back towards it, land, wait for the disarm. Asserts from MAVSDK's own
position_velocity_ned telemetry that the vehicle never entered the circle, reached the goal
and tracked the velocity where the circle was out of the way. Prints one JSON line.
"""
import math
import time

import _common as c


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "mavsdk4", "instance": args.instance, "ok": False, "reached": False,
              "velocity_tracked": False, "disarmed": False}
    fence = None
    try:
        import mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point
        from mavsdk.plugins.offboard import Offboard, PositionNedYaw, VelocityNedYaw
        from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry
        result["mavsdk_version"] = mavsdk.__version__

        def poll(what, pred, timeout):
            c.poll(what, pred, timeout, deadline)

        sdk, system = c.mavsdk4_autopilot(args, deadline)
        c.log("autopilot found, type", system.autopilot_type())
        telemetry, action = Telemetry(system), Action(system)
        geofence, offboard = Geofence(system), Offboard(system)

        last = {"pv": None}

        def on_pv(pv, _ud):
            last["pv"] = pv
            if fence is not None:
                fence.add(pv.position.north_m, pv.position.east_m)
            if track is not None:
                track.add(pv.position.north_m, pv.position.east_m, pv.velocity.north_m_s,
                          pv.velocity.east_m_s, pv.velocity.down_m_s)

        track = None
        telemetry.subscribe_position_velocity_ned(on_pv)

        def health_ok():
            h = telemetry.health()
            return h.is_global_position_ok and h.is_home_position_ok

        poll("health (is_global_position_ok and is_home_position_ok)", health_ok, 60.0)
        poll("a local position", lambda: last["pv"] is not None, 10.0)
        home = telemetry.home()
        home_deg = (home.latitude_deg, home.longitude_deg)
        p0 = last["pv"].position
        home_ne = (p0.north_m, p0.east_m)
        c.log("healthy; home", home_deg, "on the ground at", home_ne)

        action.arm()
        action.takeoff()
        poll("the takeoff (in air above 2.2 m)",
             lambda: last["pv"].position.down_m < -2.2
             and telemetry.landed_state() == LandedState.IN_AIR, 60.0)
        c.log("airborne at", last["pv"].position.down_m)

        centre_deg = c.offset_deg(home_deg, *c.FENCE_NE)
        geofence.upload_geofence(GeofenceData(polygons=[], circles=[
            Circle(Point(centre_deg[0], centre_deg[1]), c.FENCE_RADIUS_M, FenceType.EXCLUSION)]))
        fence = c.FenceWatch((home_ne[0] + c.FENCE_NE[0], home_ne[1] + c.FENCE_NE[1]),
                             c.FENCE_RADIUS_M)
        c.log("fence uploaded at", centre_deg)

        p = last["pv"].position
        alt = p.down_m
        offboard.set_position_ned(PositionNedYaw(p.north_m, p.east_m, alt, 0.0))
        time.sleep(1.0)
        offboard.start()
        poll("flight mode OFFBOARD", lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5.0)
        goal = (home_ne[0] + c.GOAL_NE[0], home_ne[1] + c.GOAL_NE[1])
        offboard.set_position_ned(PositionNedYaw(goal[0], goal[1], alt, 0.0))
        poll("the goal", lambda: math.hypot(last["pv"].position.north_m - goal[0],
                                            last["pv"].position.east_m - goal[1])
             < c.GOAL_TOLERANCE_M, 60.0)
        result["reached"] = True
        c.log("goal reached; closest to the circle so far", fence.min_distance)

        track = c.VelocityTrack(c.VELOCITY_NED, fence)
        offboard.set_velocity_ned(VelocityNedYaw(*c.VELOCITY_NED, 0.0))
        poll("the end of the velocity phase", lambda: track.done, c.VELOCITY_MAX_S + 5.0)
        result.update(track.summary())
        result["velocity_tracked"] = track.ok()
        if telemetry.flight_mode() != FlightMode.OFFBOARD:
            raise AssertionError(f"left OFFBOARD during the flight: {telemetry.flight_mode()!r}")
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        time.sleep(1.0)
        action.land()
        poll("the disarm after landing", lambda: not telemetry.armed(), 60.0)
        result["disarmed"] = True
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
    c.finish(result, hard=True)


if __name__ == "__main__":
    main()
