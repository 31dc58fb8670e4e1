#!/usr/bin/env python3
"""Parameters over the ground-station link with pymavlink (we send to udp 127.0.0.1:18570+N):

1. PARAM_SET MIS_TAKEOFF_ALT = 3.0 (REAL32): the PARAM_VALUE echo carries 3.0, and a
   PARAM_REQUEST_READ afterwards reads 3.0 back;
2. a refused set: CBF_DELTA above CBF_DELTA1 (the barrier needs 0 < δ < δ₁): the PARAM_VALUE
   echo carries the OLD value, a read-back still gives it, and a STATUSTEXT says why
   (naming CBF_DELTA).

Prints one JSON line.
"""
import time

import _common as c


def set_param(link, name, value, ptype=9):
    """PARAM_SET, and the PARAM_VALUE echo."""
    link.mav.param_set_send(c.VEHICLE_SYSTEM, c.VEHICLE_COMPONENT, name.encode(), value, ptype)
    return link.wait_msg(f"the PARAM_VALUE echo of {name}", "PARAM_VALUE",
                         lambda m: m.param_id == name, 3.0)


def main():
    args = c.parse_args(__doc__)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink-params", "instance": args.instance, "ok": False}
    try:
        link = c.Link(f"udpout:127.0.0.1:{c.GCS_LISTEN_PORT + args.instance}", deadline)
        link.wait_heartbeat()

        before = link.read_param("MIS_TAKEOFF_ALT")
        echo = set_param(link, "MIS_TAKEOFF_ALT", 3.0)
        back = link.read_param("MIS_TAKEOFF_ALT")
        result["MIS_TAKEOFF_ALT"] = {"before": before.param_value, "echo": echo.param_value,
                                     "read_back": back.param_value, "type": echo.param_type}
        if abs(echo.param_value - 3.0) > 1e-6 or abs(back.param_value - 3.0) > 1e-6:
            raise AssertionError(f"MIS_TAKEOFF_ALT set to 3.0: echo {echo.param_value}, "
                                 f"read back {back.param_value}")
        if echo.param_type != 9:
            raise AssertionError(f"MIS_TAKEOFF_ALT echo param_type {echo.param_type}, not REAL32")

        delta = link.read_param("CBF_DELTA").param_value
        delta1 = link.read_param("CBF_DELTA1").param_value
        bad = delta1 + 1.0
        since = time.monotonic()
        echo = set_param(link, "CBF_DELTA", bad)
        # The reason may follow the echo by a little.
        link.wait_state("a STATUSTEXT after the refused set",
                        lambda: any(t >= since for (t, _, _) in link.statustexts), 2.0)
        texts = [(sev, txt) for (t, sev, txt) in link.statustexts if t >= since]
        back = link.read_param("CBF_DELTA")
        result["CBF_DELTA"] = {"old": delta, "CBF_DELTA1": delta1, "asked": bad,
                               "echo": echo.param_value, "read_back": back.param_value,
                               "statustext": [txt for (_, txt) in texts]}
        if abs(echo.param_value - delta) > 1e-6:
            raise AssertionError(f"refused CBF_DELTA = {bad} (> CBF_DELTA1 = {delta1}): the echo "
                                 f"carries {echo.param_value}, not the old {delta}")
        if abs(back.param_value - delta) > 1e-6:
            raise AssertionError(f"refused CBF_DELTA: read back {back.param_value}, "
                                 f"old {delta}")
        if not any("CBF_DELTA" in txt.upper() for (_, txt) in texts):
            raise AssertionError(f"no STATUSTEXT naming CBF_DELTA after the refusal: {texts}")
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - every failure ends in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
