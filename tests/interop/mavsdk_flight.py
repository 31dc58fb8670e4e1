#!/usr/bin/env python3
"""The geofenced offboard flight with MAVSDK-Python 3.x (the gRPC wrapper, `pip install
'mavsdk<4'`, which starts its bundled mavsdk_server), on the offboard/API link (udpin
14540+N; mavsdk_server's gRPC port 50051+N, so instances run side by side): connect, wait for
health (`is_global_position_ok and is_home_position_ok`), arm, take off, upload an exclusion
circle across the path (the geofence plugin), offboard position setpoint behind the circle,
then a velocity setpoint back towards it, land, wait for the disarm. Asserts from MAVSDK's own
position_velocity_ned telemetry that the vehicle never entered the circle, reached the goal
and tracked the velocity where the circle was out of the way. Prints one JSON line.
"""
import asyncio
import math
import time
import warnings

import _common as c

warnings.filterwarnings("ignore", category=FutureWarning)


async def fly(args, result, state):
    from mavsdk import System
    from mavsdk.geofence import Circle, FenceType, GeofenceData, Point
    from mavsdk.offboard import PositionNedYaw, VelocityNedYaw
    from mavsdk.telemetry import FlightMode, LandedState

    deadline = time.monotonic() + args.timeout

    async def until(what, pred, timeout):
        end = min(time.monotonic() + timeout, deadline)
        while not pred():
            if time.monotonic() > end:
                raise TimeoutError(f"timed out waiting for {what}")
            await asyncio.sleep(0.05)

    drone = System(port=50051 + args.instance)
    await drone.connect(system_address=f"udpin://0.0.0.0:{c.OFFBOARD_PORT + args.instance}")
    async for cs in drone.core.connection_state():
        if cs.is_connected:
            break
    c.log("connected")

    latest = {"pv": None, "health": None, "landed": None, "mode": None, "armed": None}

    async def watch(gen, key, on=None):
        async for v in gen:
            latest[key] = v
            if on:
                on(v)

    def on_pv(pv):
        if state["fence"] is not None:
            state["fence"].add(pv.position.north_m, pv.position.east_m)
        if state["track"] is not None:
            state["track"].add(pv.position.north_m, pv.position.east_m, pv.velocity.north_m_s,
                               pv.velocity.east_m_s, pv.velocity.down_m_s)

    t = drone.telemetry
    tasks = [asyncio.ensure_future(x) for x in (
        watch(t.position_velocity_ned(), "pv", on_pv), watch(t.health(), "health"),
        watch(t.landed_state(), "landed"), watch(t.flight_mode(), "mode"),
        watch(t.armed(), "armed"))]
    try:
        await until("health (is_global_position_ok and is_home_position_ok)",
                    lambda: latest["health"] is not None
                    and latest["health"].is_global_position_ok
                    and latest["health"].is_home_position_ok, 60.0)
        await until("a local position", lambda: latest["pv"] is not None, 10.0)
        async for home in t.home():
            break
        home_deg = (home.latitude_deg, home.longitude_deg)
        p0 = latest["pv"].position
        home_ne = (p0.north_m, p0.east_m)
        c.log("healthy; home", home_deg, "on the ground at", home_ne)

        await drone.action.arm()
        await drone.action.takeoff()
        await until("the takeoff (in air above 2.2 m)",
                    lambda: latest["pv"].position.down_m < -2.2
                    and latest["landed"] == LandedState.IN_AIR, 60.0)

        centre_deg = c.offset_deg(home_deg, *c.FENCE_NE)
        await drone.geofence.upload_geofence(GeofenceData([], [
            Circle(Point(centre_deg[0], centre_deg[1]), c.FENCE_RADIUS_M, FenceType.EXCLUSION)]))
        state["fence"] = c.FenceWatch((home_ne[0] + c.FENCE_NE[0], home_ne[1] + c.FENCE_NE[1]),
                                      c.FENCE_RADIUS_M)
        c.log("fence uploaded at", centre_deg)

        p = latest["pv"].position
        alt = p.down_m
        await drone.offboard.set_position_ned(PositionNedYaw(p.north_m, p.east_m, alt, 0.0))
        await asyncio.sleep(1.0)
        await drone.offboard.start()
        await until("flight mode OFFBOARD", lambda: latest["mode"] == FlightMode.OFFBOARD, 5.0)
        goal = (home_ne[0] + c.GOAL_NE[0], home_ne[1] + c.GOAL_NE[1])
        await drone.offboard.set_position_ned(PositionNedYaw(goal[0], goal[1], alt, 0.0))
        await until("the goal", lambda: math.hypot(latest["pv"].position.north_m - goal[0],
                                                   latest["pv"].position.east_m - goal[1])
                    < c.GOAL_TOLERANCE_M, 60.0)
        result["reached"] = True
        c.log("goal reached; closest to the circle so far", state["fence"].min_distance)

        track = state["track"] = c.VelocityTrack(c.VELOCITY_NED, state["fence"])
        await drone.offboard.set_velocity_ned(VelocityNedYaw(*c.VELOCITY_NED, 0.0))
        await until("the end of the velocity phase", lambda: track.done, c.VELOCITY_MAX_S + 5.0)
        result.update(track.summary())
        result["velocity_tracked"] = track.ok()
        if latest["mode"] != FlightMode.OFFBOARD:
            raise AssertionError(f"left OFFBOARD during the flight: {latest['mode']!r}")
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(1.0)
        await drone.action.land()
        await until("the disarm after landing", lambda: latest["armed"] is False, 60.0)
        result["disarmed"] = True
        fence = state["fence"]
        if not fence.outside():
            raise AssertionError(f"entered the exclusion circle: {fence.min_distance:.3f} m "
                                 f"from its centre, radius {fence.radius} m")
        if not track.ok():
            raise AssertionError(f"velocity not tracked away from the circle: worst error "
                                 f"{track.worst:.3f} m/s over {track.samples} samples")
        result["ok"] = True
    finally:
        for task in tasks:
            task.cancel()
        server = getattr(drone, "_server_process", None)
        drone._stop_mavsdk_server()
        if server is not None and hasattr(server, "wait"):
            server.wait(timeout=5)


def main():
    args = c.parse_args(__doc__)
    result = {"client": "mavsdk3-grpc", "instance": args.instance, "ok": False,
              "reached": False, "velocity_tracked": False, "disarmed": False}
    state = {"fence": None, "track": None}
    try:
        import importlib.metadata
        result["mavsdk_version"] = importlib.metadata.version("mavsdk")
        asyncio.run(asyncio.wait_for(fly(args, result, state), args.timeout + 10))
    except Exception as e:  # noqa: BLE001 - every failure ends in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    if state["fence"] is not None:
        result.update(state["fence"].summary())
    c.finish(result, hard=True)


if __name__ == "__main__":
    main()
