#!/usr/bin/env python3
"""MAVSDK 4 (the native binding) against the firmware on the emulated microcontroller
(`cbfly-sim sitl --firmware qemu`), on the offboard API link (udpin 14540+N), after
`mcu_takeoff.py` has armed the vehicle and taken off: MAVSDK finds the autopilot, reads a
parameter through its Param plugin (MIS_TAKEOFF_ALT, which `pymavlink_params.py` set to 3.0),
sees health (`is_global_position_ok and is_home_position_ok`) and the armed state in its
Telemetry plugin.

Prints one JSON line (exit 0 only when every step held).
"""
import time

import _common as c


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "mavsdk4-mcu", "instance": args.instance, "ok": False}
    try:
        import mavsdk
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry
        result["mavsdk_version"] = mavsdk.__version__

        def poll(what, pred, timeout):
            c.poll(what, pred, timeout, deadline, every=0.1)

        t0 = time.monotonic()
        _sdk, system = c.mavsdk4_autopilot(args, deadline)
        result["autopilot_s"] = time.monotonic() - t0
        telemetry, param = Telemetry(system), Param(system)
        result["MIS_TAKEOFF_ALT"] = param.get_param_float("MIS_TAKEOFF_ALT")
        if abs(result["MIS_TAKEOFF_ALT"] - 3.0) > 1e-6:
            raise AssertionError(f"MIS_TAKEOFF_ALT read {result['MIS_TAKEOFF_ALT']}, not 3.0")

        def healthy():
            h = telemetry.health()
            return h.is_global_position_ok and h.is_home_position_ok

        poll("health (is_global_position_ok and is_home_position_ok)", healthy, 120.0)
        poll("the armed state", telemetry.armed, 30.0)
        result["healthy_and_armed_s"] = time.monotonic() - t0
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - the result line says what failed
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result, hard=True)


if __name__ == "__main__":
    main()
