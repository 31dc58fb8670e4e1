"""What the interop scripts share: the flight plan, ports, PX4's mode numbers, the local
projection, the JSON result line, and a small single-threaded pymavlink client (`Link`).

Every script prints exactly one JSON line on stdout (`{"ok": …, …}`) and exits 0 only on
success; diagnostics go to stderr.
"""
import argparse
import json
import math
import os
import sys
import time

# The firmware (PX4's SITL layout, instance N).
VEHICLE_SYSTEM = 1
VEHICLE_COMPONENT = 1
OFFBOARD_PORT = 14540  # the autopilot's offboard/API link sends here (+N)
API_LISTEN_PORT = 14580  # ... from here (+N)
GCS_LISTEN_PORT = 18570  # the autopilot's ground-station link listens here (+N)

# Our identity: a ground station, as MAVSDK and QGroundControl are.
OUR_SYSTEM = 245
OUR_COMPONENT = 190

# PX4 custom_mode = main << 16 | sub << 24.
MODE_OFFBOARD = 6 << 16  # 393216
MODE_TAKEOFF = (4 << 16) | (2 << 24)  # 33816576
MODE_LOITER = (4 << 16) | (3 << 24)  # 50593792
MODE_LAND = (4 << 16) | (6 << 24)  # 100925440
MODE_NAMES = {
    MODE_OFFBOARD: "OFFBOARD",
    MODE_TAKEOFF: "AUTO.TAKEOFF",
    MODE_LOITER: "AUTO.LOITER",
    MODE_LAND: "AUTO.LAND",
}

# EXTENDED_SYS_STATE.landed_state.
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

# SYS_STATUS bits the health check wants present, enabled and healthy.
SENSOR_GPS = 32
SENSOR_PREARM_CHECK = 0x10000000

# SET_POSITION_TARGET_LOCAL_NED type_mask: position (+ yaw), velocity (+ yaw).
TYPE_MASK_POSITION = 2552
TYPE_MASK_VELOCITY = 2503

DEFAULT_HOME_DEG = (47.397742, 8.545594)
EARTH_RADIUS_M = 6371000.0

# The flight every client flies (the Rust client's defaults): take off to MIS_TAKEOFF_ALT,
# an exclusion circle across the line north, a position setpoint behind it, then a velocity
# setpoint back towards it.
GOAL_NE = (20.0, 0.0)
FENCE_NE = (10.0, 0.5)
FENCE_RADIUS_M = 3.0
VELOCITY_NED = (-1.0, 0.0, 0.0)
# The velocity phase ends once the vehicle has stopped at the circle (having flown
# VELOCITY_STOP_AFTER_M, slower than VELOCITY_STOPPED_M_S), or gone past it, or after
# VELOCITY_MAX_S of wall time.
VELOCITY_STOP_AFTER_M = 4.0
VELOCITY_STOPPED_M_S = 0.2
VELOCITY_MAX_S = 25.0
# The velocity is checked (to TRACK_TOLERANCE_M_S) once the vehicle has flown TRACK_SETTLE_M
# from where the phase began, while the circle is farther than TRACK_CLEARANCE_M beyond its
# radius: positions, not times, so the check does not depend on the simulation speed.
TRACK_SETTLE_M = 2.0
TRACK_CLEARANCE_M = 2.0
TRACK_TOLERANCE_M_S = 0.3
GOAL_TOLERANCE_M = 0.5


def parse_args(description, extra=None):
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--instance", type=int, default=0,
                   help="SITL instance N: ports 14540+N (offboard), 14580+N, 18570+N (GCS)")
    p.add_argument("--timeout", type=float, default=180.0, help="give up after this long [s]")
    if extra:
        extra(p)
    return p.parse_args()


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def finish(result, hard=False):
    """Prints the JSON line and exits: 0 if result["ok"]. `hard`: exit at once, without
    waiting for a library's threads (MAVSDK's) to wind down."""
    print(json.dumps(result, default=float), flush=True)
    if not result.get("ok"):
        log("FAILED:", result.get("error"))
    code = 0 if result.get("ok") else 1
    if hard:
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def take_off_from_home(args, deadline):
    """The start of every pymavlink flight on the offboard/API link of instance
    `args.instance`: connect, wait for health and home, arm, take off. Returns the link, home
    in degrees (lat, lon) and home's local (north, east)."""
    link = Link(f"udpin:0.0.0.0:{OFFBOARD_PORT + args.instance}", deadline)
    link.wait_heartbeat()
    link.wait_health_and_home()
    home = link.home
    home_deg = (home.latitude * 1e-7, home.longitude * 1e-7)
    link.arm_and_take_off()
    return link, home_deg, (home.x, home.y)


def offset_deg(home, north, east):
    """The latitude/longitude `north`/`east` metres from `home` (deg): PX4's local projection
    (azimuthal equidistant on a sphere, R = 6 371 km), inverted."""
    lat0, lon0 = math.radians(home[0]), math.radians(home[1])
    x, y = north / EARTH_RADIUS_M, east / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return home
    lat = math.asin(math.cos(c) * math.sin(lat0) + x * math.sin(c) * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * math.sin(c),
                            c * math.cos(lat0) * math.cos(c) - x * math.sin(lat0) * math.sin(c))
    return math.degrees(lat), math.degrees(lon)


class FenceWatch:
    """The closest horizontal approach to the circle's centre, from the client's telemetry."""

    def __init__(self, centre_ne, radius):
        self.centre = centre_ne
        self.radius = radius
        self.min_distance = math.inf
        self.samples = 0

    def add(self, north, east):
        d = math.hypot(north - self.centre[0], east - self.centre[1])
        self.min_distance = min(self.min_distance, d)
        self.samples += 1
        return d

    def outside(self):
        return self.samples > 0 and self.min_distance >= self.radius

    def summary(self):
        return {
            "min_fence_distance_m": None if math.isinf(self.min_distance) else self.min_distance,
            "fence_radius_m": self.radius,
            "fence_centre_ne_m": list(self.centre),
            "fence_samples": self.samples,
        }


class VelocityTrack:
    """The velocity phase: the worst velocity error where the circle does not matter (see
    TRACK_*), and whether the phase is over (`done`: stopped at the circle, or past it)."""

    def __init__(self, setpoint, fence):
        self.setpoint = setpoint
        self.fence = fence
        self.start_ne = None
        self.started = time.monotonic()
        self.worst = 0.0
        self.samples = 0
        self.done = False
        self.how = None

    def add(self, north, east, vn, ve, vd):
        if self.start_ne is None:
            self.start_ne = (north, east)
        flown = math.hypot(north - self.start_ne[0], east - self.start_ne[1])
        d = math.hypot(north - self.fence.centre[0], east - self.fence.centre[1])
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        if flown >= TRACK_SETTLE_M and d >= self.fence.radius + TRACK_CLEARANCE_M:
            sp = self.setpoint
            e = math.sqrt((vn - sp[0]) ** 2 + (ve - sp[1]) ** 2 + (vd - sp[2]) ** 2)
            self.worst = max(self.worst, e)
            self.samples += 1
        if not self.done:
            if flown >= VELOCITY_STOP_AFTER_M and speed < VELOCITY_STOPPED_M_S:
                self.done, self.how = True, "stopped at the circle"
            elif north < self.fence.centre[0] - self.fence.radius:
                self.done, self.how = True, "went past the circle"
            elif time.monotonic() - self.started > VELOCITY_MAX_S:
                self.done, self.how = True, f"{VELOCITY_MAX_S} s"

    def ok(self):
        return self.samples >= 5 and self.worst < TRACK_TOLERANCE_M_S

    def summary(self):
        return {"velocity_worst_error_m_s": self.worst, "velocity_samples": self.samples,
                "velocity_phase_end": self.how}


# ------------------------------------------------------------------------------------------
# pymavlink

def mavutil():
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil as m  # noqa: E402
    return m


class Link:
    """A single-threaded pymavlink client: every wait pumps the socket, absorbs what the
    vehicle says into the attributes below, and keeps our HEARTBEAT (1 Hz) and the current
    offboard setpoint (20 Hz) going."""

    def __init__(self, url, deadline, heartbeat=True):
        m = mavutil()
        self.m = m
        self.mav_mod = m.mavlink
        self.conn = m.mavlink_connection(url, source_system=OUR_SYSTEM,
                                         source_component=OUR_COMPONENT, dialect="common")
        self.mav = self.conn.mav
        self.deadline = deadline
        self.heartbeat = heartbeat
        self.setpoint = None  # ("pos"|"vel", (n, e, d))
        self.t0 = time.monotonic()
        self.next_hb = 0.0
        self.next_sp = 0.0
        self.setpoints_sent = 0
        self.last_setpoint_at = None
        # What the vehicle said.
        self.base_mode = None
        self.custom_mode = None
        self.heartbeats = 0
        self.landed_state = None
        self.pos = None  # (n, e, d)
        self.vel = (0.0, 0.0, 0.0)
        self.home = None  # HOME_POSITION
        self.sys_status = None
        self.statustexts = []
        self.hooks = []  # called with every vehicle message

    # -- sending
    def send(self, msg):
        self.mav.send(msg)

    def command_long(self, command, params=(0.0,) * 7, confirmation=0):
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(VEHICLE_SYSTEM, VEHICLE_COMPONENT, command, confirmation, *p)

    def _service(self):
        now = time.monotonic()
        if self.heartbeat and now >= self.next_hb:
            self.mav.heartbeat_send(self.mav_mod.MAV_TYPE_GCS, self.mav_mod.MAV_AUTOPILOT_INVALID,
                                    0, 0, self.mav_mod.MAV_STATE_ACTIVE)
            self.next_hb = now + 1.0
        if self.setpoint is not None and now >= self.next_sp:
            kind, v = self.setpoint
            t_ms = int((now - self.t0) * 1000) & 0xFFFFFFFF
            if kind == "pos":
                self.mav.set_position_target_local_ned_send(
                    t_ms, VEHICLE_SYSTEM, VEHICLE_COMPONENT, self.mav_mod.MAV_FRAME_LOCAL_NED,
                    TYPE_MASK_POSITION, v[0], v[1], v[2], 0, 0, 0, 0, 0, 0, 0.0, 0.0)
            else:
                self.mav.set_position_target_local_ned_send(
                    t_ms, VEHICLE_SYSTEM, VEHICLE_COMPONENT, self.mav_mod.MAV_FRAME_LOCAL_NED,
                    TYPE_MASK_VELOCITY, 0, 0, 0, v[0], v[1], v[2], 0, 0, 0, 0.0, 0.0)
            self.setpoints_sent += 1
            self.last_setpoint_at = now
            self.next_sp = now + 0.05

    # -- receiving
    def _absorb(self, msg):
        if msg.get_srcSystem() != VEHICLE_SYSTEM:
            return
        t = msg.get_type()
        if t == "HEARTBEAT" and msg.get_srcComponent() == VEHICLE_COMPONENT:
            self.base_mode = msg.base_mode
            self.custom_mode = msg.custom_mode
            self.heartbeats += 1
        elif t == "EXTENDED_SYS_STATE":
            self.landed_state = msg.landed_state
        elif t == "LOCAL_POSITION_NED":
            self.pos = (msg.x, msg.y, msg.z)
            self.vel = (msg.vx, msg.vy, msg.vz)
        elif t == "HOME_POSITION":
            self.home = msg
        elif t == "SYS_STATUS":
            self.sys_status = msg
        elif t == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            self.statustexts.append((time.monotonic(), msg.severity, text))
            log("vehicle:", text)
        for h in self.hooks:
            h(msg)

    def wait(self, what, cond, timeout):
        """Pumps until cond(msg) returns something truthy (returned), or raises TimeoutError
        after `timeout` s (or at the overall deadline). cond may be None: just pump."""
        until = min(time.monotonic() + timeout, self.deadline)
        while True:
            self._service()
            now = time.monotonic()
            if now >= until:
                if cond is None:
                    return None
                raise TimeoutError(f"timed out waiting for {what}")
            step = min(0.02, until - now, max(0.0, self.next_sp - now) if self.setpoint else 0.02)
            msg = self.conn.recv_match(blocking=True, timeout=max(step, 0.001))
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self._absorb(msg)
            if cond is not None and msg.get_srcSystem() == VEHICLE_SYSTEM:
                r = cond(msg)
                if r:
                    return r

    def pump(self, seconds):
        self.wait("", None, seconds)

    def wait_state(self, what, pred, timeout):
        if pred():
            return True
        return self.wait(what, lambda _m: pred(), timeout)

    def wait_msg(self, what, mtype, pred=lambda m: True, timeout=5.0):
        return self.wait(what, lambda m: m if m.get_type() == mtype and pred(m) else None,
                         timeout)

    def command(self, command, params=(0.0,) * 7, tries=3, timeout=2.0):
        """COMMAND_LONG, then its COMMAND_ACK (addressed to us); returns the result."""
        for confirmation in range(tries):
            self.command_long(command, params, confirmation)
            try:
                ack = self.wait_msg(
                    f"COMMAND_ACK {command}", "COMMAND_ACK",
                    lambda a: a.command == command and a.result != 5,  # not IN_PROGRESS
                    timeout)
            except TimeoutError:
                continue
            if (ack.target_system, ack.target_component) != (OUR_SYSTEM, OUR_COMPONENT):
                raise AssertionError(
                    f"COMMAND_ACK {command} addressed to {ack.target_system}/"
                    f"{ack.target_component}, not to us ({OUR_SYSTEM}/{OUR_COMPONENT})")
            return ack.result
        raise TimeoutError(f"no COMMAND_ACK for command {command}")

    def command_ok(self, command, params=(0.0,) * 7):
        r = self.command(command, params)
        if r != 0:
            raise AssertionError(f"command {command} refused: MAV_RESULT {r}")

    # -- the common steps
    def wait_heartbeat(self, timeout=30.0):
        self.wait_msg("the autopilot's HEARTBEAT", "HEARTBEAT",
                      lambda m: m.get_srcComponent() == VEHICLE_COMPONENT and m.autopilot == 12,
                      timeout)

    def healthy(self):
        s = self.sys_status
        if s is None:
            return False
        need = SENSOR_GPS | SENSOR_PREARM_CHECK
        return all(b & need == need for b in (s.onboard_control_sensors_present,
                                              s.onboard_control_sensors_enabled,
                                              s.onboard_control_sensors_health))

    def wait_health_and_home(self, timeout=30.0):
        until = time.monotonic() + timeout
        while not (self.healthy() and self.home is not None):
            if time.monotonic() > until:
                raise TimeoutError(f"health (SYS_STATUS GPS + pre-arm: {self.healthy()}) "
                                   f"and HOME_POSITION ({self.home is not None})")
            self.command_long(self.mav_mod.MAV_CMD_REQUEST_MESSAGE, (242,))
            try:
                self.wait_state("health and home",
                                lambda: self.healthy() and self.home is not None, 1.0)
            except TimeoutError:
                pass

    def armed(self):
        return self.base_mode is not None and bool(self.base_mode & 128)

    def read_param(self, name, timeout=3.0):
        """PARAM_REQUEST_READ by name (3 tries); the PARAM_VALUE, or TimeoutError."""
        for _ in range(3):
            self.mav.param_request_read_send(VEHICLE_SYSTEM, VEHICLE_COMPONENT, name.encode(), -1)
            try:
                return self.wait_msg(f"PARAM_VALUE {name}", "PARAM_VALUE",
                                     lambda m: m.param_id == name, timeout)
            except TimeoutError:
                continue
        raise TimeoutError(f"no PARAM_VALUE for {name}")

    def arm_and_take_off(self):
        nan = float("nan")
        self.command_ok(self.mav_mod.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
        self.command_ok(self.mav_mod.MAV_CMD_NAV_TAKEOFF, (nan,) * 7)
        home_d = self.home.z if self.home is not None else 0.0
        self.wait_state("the takeoff (z < -2.2 m, landed_state IN_AIR)",
                        lambda: self.pos is not None and self.pos[2] < home_d - 2.2
                        and self.landed_state == LANDED_IN_AIR, 60.0)

    def upload_fence(self, centre_deg, radius, frame=None):
        """One exclusion circle, mission_type FENCE; raises unless MISSION_ACK is ACCEPTED."""
        mm = self.mav_mod
        frame = mm.MAV_FRAME_GLOBAL_INT if frame is None else frame
        fence = mm.MAV_MISSION_TYPE_FENCE
        for _ in range(3):
            self.mav.mission_count_send(VEHICLE_SYSTEM, VEHICLE_COMPONENT, 1, fence)
            try:
                m = self.wait("MISSION_REQUEST_INT", lambda m: m if (
                    m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                    and m.mission_type == fence) else None, 2.0)
                break
            except TimeoutError:
                continue
        else:
            raise TimeoutError("no MISSION_REQUEST_INT for the fence")
        while m.get_type() != "MISSION_ACK":
            if m.seq != 0:
                raise AssertionError(f"asked for fence item {m.seq} of 1")
            self.mav.mission_item_int_send(
                VEHICLE_SYSTEM, VEHICLE_COMPONENT, 0, frame,
                mm.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 0, 0, radius, 0, 0, 0,
                int(round(centre_deg[0] * 1e7)), int(round(centre_deg[1] * 1e7)), 0.0, fence)
            m = self.wait("MISSION_ACK", lambda m: m if (
                m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                and m.mission_type == fence) else None, 5.0)
        if m.type != mm.MAV_MISSION_ACCEPTED:
            raise AssertionError(f"fence upload refused: MISSION_ACK type {m.type}")

    def start_offboard(self, hold):
        """Streams a hold setpoint for 1 s (≥ 0.5 s), then DO_SET_MODE OFFBOARD."""
        self.setpoint = ("pos", hold)
        self.pump(1.0)
        self.command_ok(self.mav_mod.MAV_CMD_DO_SET_MODE, (1, 6, 0))
        self.wait_state("OFFBOARD in the HEARTBEAT", lambda: self.custom_mode == MODE_OFFBOARD,
                        5.0)

    def land_and_disarm(self, timeout=60.0):
        nan = float("nan")
        self.command_ok(self.mav_mod.MAV_CMD_NAV_LAND, (nan,) * 7)
        self.setpoint = None
        self.wait_state("the disarm after landing", lambda: not self.armed(), timeout)


# ------------------------------------------------------------------------------------------
# MAVSDK 4 (the native binding)

def poll(what, pred, timeout, deadline, every=0.05):
    """Waits until pred() is truthy, or raises TimeoutError after `timeout` s (or at
    `deadline`)."""
    until = min(time.monotonic() + timeout, deadline)
    while not pred():
        if time.monotonic() > until:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(every)


def mavsdk4_autopilot(args, deadline):
    """A MAVSDK 4 instance (as a ground station) listening on the offboard/API link of
    instance `args.instance` (udpin 14540+N), and the autopilot it found there."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    url = f"udpin://0.0.0.0:{OFFBOARD_PORT + args.instance}"
    r = sdk.add_any_connection(url)
    log("add_any_connection", url, r)
    system = None
    while system is None:
        if time.monotonic() > deadline:
            raise TimeoutError("no autopilot")
        system = sdk.first_autopilot(3.0)
    return sdk, system
