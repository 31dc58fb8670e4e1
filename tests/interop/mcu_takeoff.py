#!/usr/bin/env python3
"""An offboard client takes off with the firmware on the emulated microcontroller
(`cbfly-sim sitl --firmware qemu`), on the offboard API link as MAVSDK uses it (we listen on
udp 14540+N; the firmware's UART1 is bridged there):

1. the autopilot's HEARTBEAT (system 1, component 1, PX4);
2. health and home: SYS_STATUS with GPS and the pre-arm check present, enabled and healthy,
   and HOME_POSITION;
3. MAV_CMD_COMPONENT_ARM_DISARM and MAV_CMD_NAV_TAKEOFF, each acknowledged ACCEPTED to us,
   and the HEARTBEAT's armed flag;
4. the climb: LOCAL_POSITION_NED at least CLIMB_M above home (the sitl runs at what QEMU's
   UART allows, about 1/30 of real time, so the script waits for a small climb, not the
   take-off altitude).

Prints one JSON line (exit 0 only when every step held).
"""
import time

import _common as c

CLIMB_M = 0.3


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink-mcu-takeoff", "instance": args.instance, "ok": False}
    try:
        link = c.Link(f"udpin:0.0.0.0:{c.OFFBOARD_PORT + args.instance}", deadline)
        t0 = time.monotonic()
        link.wait_heartbeat(timeout=60.0)
        result["heartbeat_s"] = time.monotonic() - t0
        link.wait_health_and_home(timeout=120.0)
        result["health_and_home_s"] = time.monotonic() - t0
        home_d = link.home.z
        nan = float("nan")
        link.command_ok(link.mav_mod.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
        link.wait_state("the armed flag in the HEARTBEAT", link.armed, 10.0)
        result["armed_s"] = time.monotonic() - t0
        link.command_ok(link.mav_mod.MAV_CMD_NAV_TAKEOFF, (nan,) * 7)
        link.wait_state(f"a climb of {CLIMB_M} m in LOCAL_POSITION_NED",
                        lambda: link.pos is not None and link.pos[2] < home_d - CLIMB_M,
                        args.timeout)
        result["climbed_s"] = time.monotonic() - t0
        result["height_m"] = home_d - link.pos[2]
        result["statustexts"] = [t for _, _, t in link.statustexts]
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - the result line says what failed
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
