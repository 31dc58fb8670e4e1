#!/usr/bin/env python3
"""A fault in flight, next to an obstacle, with pymavlink on the offboard/API link (udpin
14540+N). Every flight: arm, take off, fly OFFBOARD to a position setpoint at the centre of
the scenario's first sphere (Example 4's, 0.5 m radius at 3.5 m), so the barrier filter holds
the vehicle at its edge; once it is stopped there the fault strikes (--fault):

- pause: the simulator (--sitl-pid) gets SIGSTOP for 2 s, then SIGCONT: the firmware says
  "simulator paused" and "simulator resumed", and is still armed in OFFBOARD at the edge;
- state: (the simulator was started with --state-fault) the vehicle holds at the edge for
  3 s, armed in OFFBOARD, and the firmware says nothing of a state loss or a new simulator;
- offboard-loss: setpoints and heartbeats stop: AUTO.LOITER within COM_OF_LOSS_T + 1 s, then
  it hovers (speed < 0.3 m/s);
- firmware-kill: the simulator's firmware process (the child of --sitl-pid) gets SIGKILL: the
  new firmware says "booted in the air", is disarmed, and reports ON_GROUND once down;
- sim-restart: the simulator gets SIGTERM (the firmware is external) and the test starts a
  new one: the firmware says "simulator restarted", is disarmed and reports ON_GROUND;
- fence: a fence circle around the vehicle is uploaded: refused (MISSION_ACK DENIED and a
  STATUSTEXT), and the vehicle stays where it was (within 0.2 m for 3 s).

Distances here are the client's telemetry; the test checks the plant's true ones. Prints one
JSON line.
"""
import math
import os
import signal
import time

import _common as c

SPHERE_NED = (-1.6023, 1.1969, -3.5)
SPHERE_RADIUS_M = 0.5
# Stopped at the edge: closer than this to the centre, slower than STOPPED_M_S.
EDGE_M = 1.4
STOPPED_M_S = 0.15


def dist(a, b):
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))


def speed(link):
    return math.sqrt(sum(v * v for v in link.vel))


def said(link, prefix, since=0.0):
    return any(t.startswith(prefix) for (at, _sev, t) in link.statustexts if at >= since)


def wait_text(link, prefix, timeout, since=0.0):
    link.wait_state(f'STATUSTEXT "{prefix}…"', lambda: said(link, prefix, since), timeout)


def firmware_pid(sitl_pid):
    """The simulator's child process (the firmware it started), from /proc."""
    for task in os.listdir(f"/proc/{sitl_pid}/task"):
        with open(f"/proc/{sitl_pid}/task/{task}/children") as f:
            kids = f.read().split()
        if kids:
            return int(kids[0])
    raise AssertionError(f"the simulator {sitl_pid} has no firmware process")


def extra(p):
    p.add_argument("--fault", required=True,
                   choices=["pause", "state", "offboard-loss", "firmware-kill", "sim-restart",
                            "fence"])
    p.add_argument("--sitl-pid", type=int, help="the cbfly-sim sitl process")


def main():
    args = c.parse_args(__doc__, extra)
    deadline = time.monotonic() + args.timeout
    result = {"client": "pymavlink-faults", "fault": args.fault, "instance": args.instance,
              "ok": False}
    try:
        link, _home_deg, _h = c.take_off_from_home(args, deadline)
        link.start_offboard(link.pos)
        link.setpoint = ("pos", SPHERE_NED)
        # Before the fault, a stall of this client on a loaded machine may cost OFFBOARD
        # (COM_OF_LOSS_T): it asks for it again, as a client would, and counts it.
        result["offboard_reentered"] = 0
        asked = [0.0]

        def at_edge():
            now = time.monotonic()
            if link.armed() and link.custom_mode != c.MODE_OFFBOARD and now - asked[0] > 1.0:
                link.command_long(link.mav_mod.MAV_CMD_DO_SET_MODE, (1, 6, 0))
                asked[0] = now
                result["offboard_reentered"] += 1
            return (link.custom_mode == c.MODE_OFFBOARD
                    and dist(link.pos, SPHERE_NED) < EDGE_M and speed(link) < STOPPED_M_S)

        link.wait_state("stopped at the sphere's edge in OFFBOARD", at_edge, 40.0)
        link.pump(1.0)
        at_fault = link.pos
        result["edge_distance_m"] = dist(at_fault, SPHERE_NED)
        struck = time.monotonic()
        fault = args.fault

        if fault == "pause":
            os.kill(args.sitl_pid, signal.SIGSTOP)
            try:
                link.pump(2.0)
            finally:
                os.kill(args.sitl_pid, signal.SIGCONT)
            wait_text(link, "simulator resumed", 10.0, struck)
            if not said(link, "simulator paused", struck):
                raise AssertionError("no 'simulator paused' during a 2 s pause")
            link.pump(2.0)
            if not (link.armed() and link.custom_mode == c.MODE_OFFBOARD):
                raise AssertionError(f"after the pause: armed {link.armed()}, "
                                     f"custom_mode {link.custom_mode}")
            result["moved_m"] = dist(link.pos, at_fault)

        elif fault == "state":
            link.pump(3.0)
            if not (link.armed() and link.custom_mode == c.MODE_OFFBOARD):
                raise AssertionError(f"armed {link.armed()}, custom_mode {link.custom_mode}")
            # (A "simulator paused" would be the machine's load, not the state fault.)
            for bad in ("state lost", "simulator restarted"):
                if said(link, bad):
                    raise AssertionError(f"the firmware said '{bad}'")
            result["moved_m"] = dist(link.pos, at_fault)

        elif fault == "offboard-loss":
            loss_t = link.read_param("COM_OF_LOSS_T").param_value
            link.setpoint = None
            link.heartbeat = False
            lost_at = link.last_setpoint_at or time.monotonic()
            link.wait_state("AUTO.LOITER", lambda: link.custom_mode == c.MODE_LOITER,
                            loss_t + 6.0)
            result["switched_after_s"] = time.monotonic() - lost_at
            if result["switched_after_s"] > loss_t + 1.0:
                raise AssertionError(f"AUTO.LOITER only after {result['switched_after_s']:.2f} s")
            link.pump(2.0)
            result["hover_speed_m_s"] = speed(link)
            if speed(link) >= 0.3 or not link.armed():
                raise AssertionError(f"not hovering: {speed(link):.3f} m/s, "
                                     f"armed {link.armed()}")
            link.heartbeat = True

        elif fault == "firmware-kill":
            os.kill(firmware_pid(args.sitl_pid), signal.SIGKILL)
            wait_text(link, "booted in the air", 60.0, struck)
            result["back_after_s"] = time.monotonic() - struck
            link.wait_state("a HEARTBEAT of the new firmware", lambda: not link.armed(), 5.0)
            link.wait_state("ON_GROUND", lambda: link.landed_state == c.LANDED_ON_GROUND, 30.0)
            wait_text(link, "landed: disarmed", 5.0, struck)
            if link.armed():
                raise AssertionError("the new firmware is armed")

        elif fault == "sim-restart":
            os.kill(args.sitl_pid, signal.SIGTERM)
            wait_text(link, "simulator restarted", 90.0, struck)
            result["back_after_s"] = time.monotonic() - struck
            link.wait_state("disarmed", lambda: not link.armed(), 5.0)
            link.wait_state("ON_GROUND", lambda: link.landed_state == c.LANDED_ON_GROUND, 30.0)
            if not said(link, "simulator paused", struck):
                raise AssertionError("no 'simulator paused' while the simulator was gone")

        elif fault == "fence":
            around = c.offset_deg(c.DEFAULT_HOME_DEG, at_fault[0], at_fault[1])
            try:
                link.upload_fence(around, 1.0)
                raise AssertionError("a fence circle around the vehicle was accepted")
            except AssertionError as e:
                if "MISSION_ACK type 14" not in str(e):
                    raise
            wait_text(link, "fence refused: vehicle inside", 5.0, struck)
            link.pump(3.0)
            result["moved_m"] = dist(link.pos, at_fault)
            if result["moved_m"] > 0.2:
                raise AssertionError(f"moved {result['moved_m']:.2f} m after the refusal")

        result["end_distance_m"] = dist(link.pos, SPHERE_NED)
        result["texts"] = [t for (at, _s, t) in link.statustexts if at >= struck]
        result["ok"] = True
    except Exception as e:  # noqa: BLE001 - every failure ends in the JSON line
        result["error"] = f"{type(e).__name__}: {e}"
    c.finish(result)


if __name__ == "__main__":
    main()
