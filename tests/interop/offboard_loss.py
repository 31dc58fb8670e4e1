#!/usr/bin/env python3
"""Offboard loss with pymavlink on the offboard/API link (udpin 14540+N): arm, take off,
switch to OFFBOARD on a hold setpoint, then stop sending anything abruptly (setpoints and
heartbeats: a killed client). Within COM_OF_LOSS_T (read first; PX4's default 1 s) plus a
margin the HEARTBEAT mode must become AUTO.LOITER (custom_mode 50593792, the Hold action of
COM_OBL_RC_ACT = 5) and the vehicle must hover: speed below 0.3 m/s once settled, altitude
kept within 0.3 m. Then the client comes back and lands. Prints one JSON line.
"""
import math
import time

import _common as c

MARGIN_S = 1.0
SETTLE_S = 3.0
HOVER_S = 3.0


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink-offboard-loss", "instance": args.instance, "ok": False}
    try:
        link = c.Link(f"udpin:0.0.0.0:{c.OFFBOARD_PORT + args.instance}", deadline)
        link.wait_heartbeat()
        loss_t = link.read_param("COM_OF_LOSS_T").param_value
        action = link.read_param("COM_OBL_RC_ACT").param_value
        result["COM_OF_LOSS_T"] = loss_t
        result["COM_OBL_RC_ACT"] = action
        link.wait_health_and_home()
        link.arm_and_take_off()
        hold = link.pos
        link.start_offboard(hold)
        link.pump(2.0)
        if link.custom_mode != c.MODE_OFFBOARD:
            raise AssertionError(f"not in OFFBOARD after 2 s: custom_mode {link.custom_mode}")

        # The client dies: nothing more goes out.
        link.setpoint = None
        link.heartbeat = False
        lost_at = link.last_setpoint_at or time.monotonic()
        alt0 = -link.pos[2]
        link.wait_state("AUTO.LOITER after the offboard loss",
                        lambda: link.custom_mode == c.MODE_LOITER, loss_t + MARGIN_S + 5.0)
        switched_after = time.monotonic() - lost_at
        result["switched_after_s"] = switched_after
        if switched_after > loss_t + MARGIN_S:
            raise AssertionError(f"AUTO.LOITER only {switched_after:.2f} s after the last "
                                 f"setpoint (COM_OF_LOSS_T {loss_t} s + {MARGIN_S} s)")

        link.pump(SETTLE_S)
        speeds, alts, modes = [], [], set()

        def on(m):
            if m.get_type() == "LOCAL_POSITION_NED":
                speeds.append(math.sqrt(m.vx ** 2 + m.vy ** 2 + m.vz ** 2))
                alts.append(-m.z)
            elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == c.VEHICLE_COMPONENT:
                modes.add(m.custom_mode)

        link.hooks.append(on)
        link.pump(HOVER_S)
        link.hooks.remove(on)
        if not speeds:
            raise AssertionError("no LOCAL_POSITION_NED while hovering")
        result["hover_max_speed_m_s"] = max(speeds)
        result["hover_altitude_change_m"] = max(abs(a - alt0) for a in alts)
        result["hover_modes"] = sorted(modes)
        if modes != {c.MODE_LOITER}:
            raise AssertionError(f"modes while hovering: {sorted(modes)}")
        if max(speeds) >= 0.3:
            raise AssertionError(f"not hovering: speed up to {max(speeds):.3f} m/s")
        if result["hover_altitude_change_m"] > 0.3:
            raise AssertionError(f"altitude not kept: {alt0:.2f} m at the loss, "
                                 f"{min(alts):.2f}..{max(alts):.2f} m after")

        # The client is back: land.
        link.heartbeat = True
        link.land_and_disarm()
        result["disarmed"] = True
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - every failure ends in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
