//! `cbfly-soak-client`: the offboard client of the lockstep soak (docs/reliability.md §6). It
//! flies a waypoint square through the fence circles of `soak-fenced-square.toml` for as long as
//! it is told, in **simulated** time, on the `mavlink` crate over the autopilot's offboard/API
//! link (PX4's port 14540 + N), the way a user's client would:
//!
//! 1. listens on UDP 0.0.0.0:PORT (as `udpin`, with a 4 MiB receive buffer) and waits for
//!    the autopilot's HEARTBEAT;
//! 2. arms (MAV_CMD_COMPONENT_ARM_DISARM), takes off (MAV_CMD_NAV_TAKEOFF) and waits until it
//!    is 2 m up;
//! 3. streams SET_POSITION_TARGET_LOCAL_NED, switches to OFFBOARD, and flies the square's
//!    corners in turn: the next corner when within [`REACHED_M`] of this one, or after
//!    [`WAYPOINT_TIMEOUT_MS`] of simulated time (a vehicle the barrier holds behind a circle);
//! 4. stops when the simulated clock reaches `--duration` and prints one JSON line.
//!
//! Its clock is the autopilot's: `time_boot_ms` of the telemetry it receives. It answers every
//! LOCAL_POSITION_NED with a setpoint and sends its HEARTBEAT once per simulated second, so
//! the simulation may run at any speed without the offboard-loss failsafe seeing a silent
//! client. It counts the frames it received from the autopilot, the frames it lost (gaps in
//! the autopilot's sequence numbers on this link), the frames it could not decode, and the
//! times the vehicle left OFFBOARD.

use std::collections::BTreeMap;
use std::net::{SocketAddr, UdpSocket};
use std::os::unix::io::AsRawFd;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use clap::Parser;
use mavlink::dialects::ardupilotmega::{self as mav, MavMessage};
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};

/// Our identity on the link: a ground station / companion (system 245, component 190).
const OUR_SYSTEM: u8 = 245;
const OUR_COMPONENT: u8 = 190;
/// The autopilot's.
const VEHICLE_SYSTEM: u8 = 1;
const VEHICLE_COMPONENT: u8 = 1;
/// PX4's custom_mode for OFFBOARD (main mode 6 in bits 16..24).
const PX4_OFFBOARD: u32 = 6 << 16;
/// type_mask: position only.
const TYPE_MASK_POSITION: u16 = 2552;
/// A corner counts as reached this close, horizontally \[m\].
const REACHED_M: f32 = 1.0;
/// A corner not reached in this much simulated time is given up \[ms\].
const WAYPOINT_TIMEOUT_MS: u32 = 60_000;
/// Commands are repeated this often (simulated) until they take effect \[ms\].
const RETRY_MS: u32 = 1_000;
/// Or this often on the wall clock, while the simulated clock is not moving.
const RETRY_WALL: Duration = Duration::from_millis(500);
/// Set-up (arming, take-off, OFFBOARD) must be done within this much simulated time \[ms\].
const SETUP_LIMIT_MS: u32 = 600_000;
/// Flight altitude: take-off height, positive up \[m\].
const MIN_TAKEOFF_M: f32 = 2.0;

#[derive(Parser, Debug)]
#[command(about = "Fly the soak's waypoint square through the fences on the simulated clock")]
struct Args {
    /// UDP port to listen on (the autopilot's offboard/API link sends here: 14540 + N).
    #[arg(long, default_value_t = 14540)]
    port: u16,
    /// Stop when the autopilot's clock reaches this many simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    duration: f64,
    /// The square's side, north then east of home \[m\].
    #[arg(long, default_value_t = 20.0)]
    side: f32,
    /// Give up when nothing arrives from the autopilot for this long (wall clock) \[s\].
    #[arg(long, default_value_t = 30.0)]
    silence: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Arm,
    Takeoff,
    Offboard,
    Pattern,
}

/// What the client has seen, and its counters.
struct Soak {
    link: Arc<UdpLink>,
    phase: Phase,
    /// The autopilot's clock \[ms\].
    now_ms: u32,
    armed: bool,
    custom_mode: u32,
    position: Option<[f32; 3]>,
    last_sent_ms: Option<u32>,
    last_sent_wall: Instant,
    next_heartbeat_ms: u32,
    setpoints_streamed: u32,
    corners: [[f32; 2]; 4],
    corner: usize,
    corner_since_ms: u32,
    altitude_ned_m: f32,
    last_sequence: Option<u8>,
    frames: u64,
    lost_frames: u64,
    undecoded: u64,
    reached: u64,
    timeouts: u64,
    offboard_exits: u64,
    statustext: BTreeMap<String, u64>,
    setup_done_ms: Option<u32>,
}

impl Soak {
    fn send(&self, msg: &MavMessage) {
        let header = MavHeader {
            system_id: OUR_SYSTEM.into(),
            component_id: OUR_COMPONENT,
            sequence: 0,
        };
        self.link.send(header, msg);
    }

    fn command(&self, command: mav::MavCmd, params: [f32; 7]) {
        self.send(&MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
            target_system: VEHICLE_SYSTEM,
            target_component: VEHICLE_COMPONENT,
            command,
            confirmation: 0,
            param1: params[0],
            param2: params[1],
            param3: params[2],
            param4: params[3],
            param5: params[4],
            param6: params[5],
            param7: params[6],
        }));
    }

    fn setpoint(&self, north_m: f32, east_m: f32, down_m: f32) {
        self.send(&MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            mav::SET_POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: self.now_ms,
                target_system: VEHICLE_SYSTEM,
                target_component: VEHICLE_COMPONENT,
                coordinate_frame: mav::MavFrame::MAV_FRAME_LOCAL_NED,
                type_mask: mav::PositionTargetTypemask::from_bits_retain(TYPE_MASK_POSITION),
                x: north_m,
                y: east_m,
                z: down_m,
                ..Default::default()
            },
        ));
    }

    /// Whether a retried command is due (simulated or wall clock), and marks it sent.
    fn retry_due(&mut self) -> bool {
        let due = match self.last_sent_ms {
            None => true,
            Some(t) => {
                self.now_ms.wrapping_sub(t) >= RETRY_MS
                    || self.last_sent_wall.elapsed() >= RETRY_WALL
            }
        };
        if due {
            self.last_sent_ms = Some(self.now_ms);
            self.last_sent_wall = Instant::now();
        }
        due
    }

    /// Counts the frame and any gap before it in the autopilot's sequence.
    fn count(&mut self, h: &MavHeader) {
        if h.system_id != u32::from(VEHICLE_SYSTEM) || h.component_id != VEHICLE_COMPONENT {
            return;
        }
        self.frames += 1;
        if let Some(last) = self.last_sequence {
            self.lost_frames += u64::from(h.sequence.wrapping_sub(last).wrapping_sub(1));
        }
        self.last_sequence = Some(h.sequence);
    }

    /// Takes in one message from the autopilot; returns whether it was a position (the cue to
    /// send the next setpoint).
    fn absorb(&mut self, h: &MavHeader, msg: &MavMessage) -> bool {
        self.count(h);
        if h.system_id != u32::from(VEHICLE_SYSTEM) {
            return false;
        }
        match msg {
            MavMessage::HEARTBEAT(hb) if h.component_id == VEHICLE_COMPONENT => {
                self.armed = hb
                    .base_mode
                    .contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if self.phase == Phase::Pattern
                    && self.custom_mode == PX4_OFFBOARD
                    && hb.custom_mode != PX4_OFFBOARD
                {
                    self.offboard_exits += 1;
                }
                self.custom_mode = hb.custom_mode;
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                self.now_ms = self.now_ms.max(p.time_boot_ms);
                self.position = Some([p.x, p.y, p.z]);
                return true;
            }
            MavMessage::ATTITUDE(a) => self.now_ms = self.now_ms.max(a.time_boot_ms),
            MavMessage::STATUSTEXT(t) => {
                let text: Vec<u8> = t.text.iter().copied().take_while(|&b| b != 0).collect();
                let text = String::from_utf8_lossy(&text).into_owned();
                if self.statustext.len() < 64 || self.statustext.contains_key(&text) {
                    *self.statustext.entry(text).or_insert(0) += 1;
                }
            }
            _ => {}
        }
        false
    }

    /// What to send after a message: the HEARTBEAT when due, the phase's command, the setpoint.
    fn act(&mut self, position_came: bool) -> Result<(), String> {
        if self.now_ms >= self.next_heartbeat_ms {
            self.send(&MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: mav::MavType::MAV_TYPE_GCS,
                autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: mav::MavModeFlag::empty(),
                system_status: mav::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }));
            self.next_heartbeat_ms = self.now_ms.saturating_add(1000);
        }
        if self.phase != Phase::Pattern && self.now_ms > SETUP_LIMIT_MS {
            return Err(format!(
                "set-up not done after {} s of simulated time (phase {:?}, armed {}, mode {:#x})",
                SETUP_LIMIT_MS / 1000,
                self.phase,
                self.armed,
                self.custom_mode
            ));
        }
        match self.phase {
            Phase::Arm => {
                if self.armed {
                    self.enter(Phase::Takeoff);
                } else if self.retry_due() {
                    self.command(
                        mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    );
                }
            }
            Phase::Takeoff => {
                if self.position.is_some_and(|p| -p[2] >= MIN_TAKEOFF_M) {
                    self.altitude_ned_m = self.position.map_or(-MIN_TAKEOFF_M, |p| p[2]);
                    self.enter(Phase::Offboard);
                } else if self.retry_due() {
                    self.command(mav::MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
                }
            }
            Phase::Offboard => {
                if position_came {
                    let p = self.position.unwrap_or_default();
                    self.setpoint(p[0], p[1], self.altitude_ned_m);
                    self.setpoints_streamed += 1;
                }
                if self.custom_mode == PX4_OFFBOARD {
                    self.enter(Phase::Pattern);
                    self.corner = 1;
                    self.corner_since_ms = self.now_ms;
                    self.setup_done_ms = Some(self.now_ms);
                } else if self.setpoints_streamed >= 10 && self.retry_due() {
                    self.command(
                        mav::MavCmd::MAV_CMD_DO_SET_MODE,
                        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    );
                }
            }
            Phase::Pattern => {
                if self.custom_mode != PX4_OFFBOARD && self.retry_due() {
                    self.command(
                        mav::MavCmd::MAV_CMD_DO_SET_MODE,
                        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    );
                }
                if position_came {
                    let p = self.position.unwrap_or_default();
                    let [n, e] = self.corners[self.corner];
                    if (p[0] - n).hypot(p[1] - e) < REACHED_M {
                        self.reached += 1;
                        self.next_corner();
                    } else if self.now_ms.wrapping_sub(self.corner_since_ms) >= WAYPOINT_TIMEOUT_MS
                    {
                        self.timeouts += 1;
                        self.next_corner();
                    }
                    let [n, e] = self.corners[self.corner];
                    self.setpoint(n, e, self.altitude_ned_m);
                }
            }
        }
        Ok(())
    }

    fn enter(&mut self, phase: Phase) {
        eprintln!(
            "t = {:.3} s: {:?} -> {:?}",
            f64::from(self.now_ms) / 1e3,
            self.phase,
            phase
        );
        self.phase = phase;
        self.last_sent_ms = None;
    }

    fn next_corner(&mut self) {
        self.corner = (self.corner + 1) % self.corners.len();
        self.corner_since_ms = self.now_ms;
    }
}

/// The receive buffer asked for: a few seconds of the autopilot's frames at the soak's
/// speed, so that a client preempted for a moment loses none (the kernel caps it at
/// net.core.rmem_max).
const RECV_BUFFER_BYTES: usize = 4 << 20;

/// The client's UDP socket, as `udpin`: it listens, and answers the address the autopilot
/// sent from.
struct UdpLink {
    socket: UdpSocket,
    remote: Mutex<Option<SocketAddr>>,
}

impl UdpLink {
    fn bind(port: u16) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(("0.0.0.0", port))?;
        set_recv_buffer(&socket, RECV_BUFFER_BYTES);
        Ok(Self {
            socket,
            remote: Mutex::new(None),
        })
    }

    /// Sends `msg` to the autopilot (nothing before its first frame: nobody to send to yet).
    fn send(&self, header: MavHeader, msg: &MavMessage) {
        let Some(to) = *self.remote.lock().unwrap() else {
            return;
        };
        let mut frame = Vec::with_capacity(280);
        if mavlink::write_v2_msg(&mut frame, header, msg).is_ok() {
            let _ = self.socket.send_to(&frame, to);
        }
    }

    /// Receives datagrams for ever, sending each frame decoded (`None`: one the crate could
    /// not decode) to `tx`; returns when `tx`'s receiver is gone or the socket fails.
    fn receive(&self, tx: &mpsc::Sender<Option<(MavHeader, MavMessage)>>) {
        let mut buf = vec![0u8; 65536];
        loop {
            let Ok((n, from)) = self.socket.recv_from(&mut buf) else {
                return;
            };
            *self.remote.lock().unwrap() = Some(from);
            let mut reader = MavlinkReader::new(&buf[..n]);
            loop {
                let item = match reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                    Ok(m) => Some(m),
                    Err(MessageReadError::Io(_)) => break,
                    Err(_) => None,
                };
                if tx.send(item).is_err() {
                    return;
                }
            }
        }
    }
}

/// Asks for a receive buffer of `bytes` on `socket` (SO_RCVBUF); a refusal leaves the default.
#[allow(unsafe_code)]
fn set_recv_buffer(socket: &UdpSocket, bytes: usize) {
    let size = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    // SAFETY: setsockopt reads `size_of::<c_int>()` bytes from the valid `size` for the
    // duration of the call, on a socket descriptor this process owns.
    let _ = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}

fn main() {
    let args = Args::parse();
    let link = match UdpLink::bind(args.port) {
        Ok(l) => Arc::new(l),
        Err(e) => {
            eprintln!("cannot listen on udp 0.0.0.0:{}: {e}", args.port);
            std::process::exit(2);
        }
    };

    // Receiving thread: decoded frames, or `None` for one the crate could not decode. The
    // queue is unbounded so that the thread always drains the socket: a bounded one would
    // stop it while the main loop is behind, and the kernel would drop datagrams.
    let (tx, rx) = mpsc::channel::<Option<(MavHeader, MavMessage)>>();
    let l = Arc::clone(&link);
    thread::spawn(move || l.receive(&tx));

    let side = args.side;
    let mut soak = Soak {
        link,
        phase: Phase::Arm,
        now_ms: 0,
        armed: false,
        custom_mode: 0,
        position: None,
        last_sent_ms: None,
        last_sent_wall: Instant::now(),
        next_heartbeat_ms: 0,
        setpoints_streamed: 0,
        corners: [[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]],
        corner: 0,
        corner_since_ms: 0,
        altitude_ned_m: -MIN_TAKEOFF_M,
        last_sequence: None,
        frames: 0,
        lost_frames: 0,
        undecoded: 0,
        reached: 0,
        timeouts: 0,
        offboard_exits: 0,
        statustext: BTreeMap::new(),
        setup_done_ms: None,
    };
    let wall = Instant::now();
    let end_ms = (args.duration * 1e3).min(f64::from(u32::MAX)) as u32;
    let silence = Duration::from_secs_f64(args.silence);
    let mut error = None;
    while soak.now_ms < end_ms {
        match rx.recv_timeout(silence) {
            Ok(Some((h, msg))) => {
                let position_came = soak.absorb(&h, &msg);
                if let Err(e) = soak.act(position_came) {
                    error = Some(e);
                    break;
                }
            }
            Ok(None) => soak.undecoded += 1,
            Err(RecvTimeoutError::Timeout) => {
                error = Some(format!(
                    "nothing from the autopilot for {} s (wall clock)",
                    args.silence
                ));
                break;
            }
            Err(RecvTimeoutError::Disconnected) => {
                error = Some("the link closed".into());
                break;
            }
        }
    }
    let ok = error.is_none() && soak.offboard_exits == 0 && soak.reached > 0;
    let laps = soak.reached / soak.corners.len() as u64;
    let summary = serde_json::json!({
        "client": "cbfly-soak-client (rust-mavlink)",
        "ok": ok,
        "error": error,
        "sim_s": f64::from(soak.now_ms) / 1e3,
        "wall_s": wall.elapsed().as_secs_f64(),
        "setup_done_s": soak.setup_done_ms.map(|t| f64::from(t) / 1e3),
        "corners_reached": soak.reached,
        "corner_timeouts": soak.timeouts,
        "laps": laps,
        "offboard_exits": soak.offboard_exits,
        "frames": soak.frames,
        "lost_frames": soak.lost_frames,
        "undecoded_frames": soak.undecoded,
        "statustext": soak.statustext,
    });
    println!("{summary}");
    std::process::exit(if ok { 0 } else { 1 });
}
