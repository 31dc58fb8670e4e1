//! The MCU's main loop ([`Mcu`]) driven through a mock board on the host: it answers every
//! HIL_SENSOR with the same actuator command, to the bit, as the host's datagram cycle of the
//! same autopilot, however the UART splits the bytes; malformed bytes are dropped and counted
//! and change nothing; the parameter protocol answers on the link; real time ticks on the tick
//! source and counts missed periods; the panic's last frame stops the motors; the client links
//! are answered each on its own UART, with a HEARTBEAT a second, and with a key take only
//! signed frames and sign what they send.

use std::cell::Cell;
use std::collections::VecDeque;

use cbfly_bench_mcu::firmware::Firmware;
use cbfly_bench_mcu::scenario::{Scenario, SETUP_STEPS};
use cbfly_link::messages::{
    Heartbeat, HilActuatorControls, ParamRequestList, ParamRequestRead, ParamSet, ParamValue,
};
use cbfly_link::signing::{sign_in_place, Accepted, SecretKey, Verifier};
use cbfly_link::{encode, Frame, FrameParser, Header, Message, MAX_FRAME_LEN};
use cbfly_mcu::board::{Clock, TickSource, Uart};
use cbfly_mcu::firmware::{stop_motors_frame, Mcu, Timing};
use cbfly_runtime::params;

/// A UART that hands over at most `chunk` bytes per read, takes at most `room` bytes per
/// write, and keeps everything written.
struct MockUart {
    rx: VecDeque<u8>,
    chunk: usize,
    room: usize,
    tx: Vec<u8>,
}

impl MockUart {
    fn new(chunk: usize) -> Self {
        Self {
            rx: VecDeque::new(),
            chunk,
            room: usize::MAX,
            tx: Vec::new(),
        }
    }
}

impl Uart for MockUart {
    fn read(&mut self, buf: &mut [u8]) -> usize {
        let n = self.chunk.min(buf.len()).min(self.rx.len());
        for b in buf.iter_mut().take(n) {
            *b = self.rx.pop_front().unwrap();
        }
        n
    }
    fn write(&mut self, bytes: &[u8]) -> usize {
        let n = bytes.len().min(self.room);
        self.tx.extend_from_slice(&bytes[..n]);
        n
    }
    fn rx_dropped(&self) -> u32 {
        0
    }
}

struct MockClock(Cell<u64>);

impl Clock for MockClock {
    fn now_us(&self) -> u64 {
        self.0.get()
    }
}

/// A tick source whose next `take_tick` returns `next`.
#[derive(Default)]
struct MockTicks {
    rate_hz: Option<u32>,
    next: Option<u32>,
}

impl TickSource for MockTicks {
    fn start(&mut self, rate_hz: u32) {
        self.rate_hz = Some(rate_hz);
    }
    fn take_tick(&mut self) -> Option<u32> {
        self.next.take()
    }
}

/// The frames in `bytes`.
fn frames(bytes: &[u8]) -> Vec<Frame> {
    let mut p = FrameParser::new();
    let mut v = Vec::new();
    p.push(bytes, |f| v.push(*f));
    v
}

fn actuators(bytes: &[u8]) -> Vec<HilActuatorControls> {
    frames(bytes)
        .iter()
        .filter(|f| f.message_id == HilActuatorControls::ID)
        .map(|f| f.decode::<HilActuatorControls>().unwrap())
        .collect()
}

fn bits(a: &HilActuatorControls) -> (u64, u64, [u32; 16], u8) {
    (a.time_usec, a.flags, a.controls.map(f32::to_bits), a.mode)
}

/// Feeds `bytes` at `now_us` and polls until everything is read and sent.
fn feed(mcu: &mut Mcu, uart: &mut MockUart, clock: &MockClock, bytes: &[u8], now_us: u64) {
    clock.0.set(now_us);
    uart.rx.extend(bytes);
    let mut ticks = MockTicks::default();
    while mcu.poll(uart, clock, &mut ticks) || !uart.rx.is_empty() {}
}

const TICKS: u32 = 300;

/// The host's datagram cycle on the scenario: every actuator message it sends.
fn host_cycle() -> Vec<HilActuatorControls> {
    let mut fw = Firmware::new();
    let mut sim = Scenario::new(8);
    let mut out = Vec::new();
    for step in 0..SETUP_STEPS {
        let (d, now) = sim.setup(step);
        let d = d.to_vec();
        fw.cycle(&d, now);
        out.extend(actuators(fw.sent()));
        fw.clear_sent();
    }
    for k in 0..TICKS {
        let (d, now) = sim.tick(k);
        let d = d.to_vec();
        fw.cycle(&d, now);
        out.extend(actuators(fw.sent()));
        fw.clear_sent();
    }
    out
}

/// The MCU loop on the same scenario, the UART giving `chunk` bytes per read and taking
/// `room` per write, and `garbage` inserted before every datagram.
fn mcu_loop(chunk: usize, room: usize, garbage: &[u8]) -> (Vec<HilActuatorControls>, Mcu) {
    let mut mcu = Mcu::new(Timing::Lockstep);
    let mut uart = MockUart::new(chunk);
    uart.room = room;
    let clock = MockClock(Cell::new(0));
    let mut sim = Scenario::new(8);
    for step in 0..SETUP_STEPS {
        let (d, now) = sim.setup(step);
        let mut bytes = garbage.to_vec();
        bytes.extend_from_slice(d);
        feed(&mut mcu, &mut uart, &clock, &bytes, now);
    }
    for k in 0..TICKS {
        let (d, now) = sim.tick(k);
        let mut bytes = garbage.to_vec();
        bytes.extend_from_slice(d);
        feed(&mut mcu, &mut uart, &clock, &bytes, now);
    }
    (actuators(&uart.tx), mcu)
}

#[test]
fn every_hil_sensor_is_answered_with_the_host_cycles_command_to_the_bit() {
    let host = host_cycle();
    assert_eq!(host.len(), TICKS as usize);
    for (chunk, room) in [(1, usize::MAX), (7, 40), (256, 1)] {
        let (mcu, m) = mcu_loop(chunk, room, &[]);
        assert_eq!(mcu.len(), host.len(), "chunk {chunk}");
        for (a, b) in mcu.iter().zip(&host) {
            assert_eq!(bits(a), bits(b), "chunk {chunk}");
        }
        // Lockstep: each answer carries its HIL_SENSOR's time and the lockstep flag.
        assert!(mcu.iter().all(|a| a.flags == 1));
        assert_eq!(m.stats().ticks, u64::from(TICKS));
        assert_eq!(m.link_stats().errors(), 0);
    }
    // The motors are commanded (armed, flying), not idle.
    assert!(host.iter().any(|a| a.controls[0] > 0.1));
}

#[test]
fn malformed_bytes_are_dropped_and_counted_and_change_nothing() {
    let host = host_cycle();
    // Noise, a stray start byte and a frame whose checksum is broken.
    let mut frame = [0u8; MAX_FRAME_LEN];
    let header = Header {
        system_id: 1,
        component_id: 200,
        sequence: 0,
    };
    let n = encode(header, &ParamRequestList::default(), &mut frame);
    let mut garbage = vec![0x00, 0x13, 0x37, 0xFD, 0x42, 0x99];
    let mut broken = frame[..n].to_vec();
    broken[n - 1] ^= 0xFF;
    garbage.extend_from_slice(&broken);
    let (mcu, m) = mcu_loop(13, 100, &garbage);
    assert_eq!(mcu.len(), host.len());
    for (a, b) in mcu.iter().zip(&host) {
        assert_eq!(bits(a), bits(b));
    }
    let errors = m.link_stats().errors();
    assert!(
        errors >= TICKS + SETUP_STEPS as u32,
        "{errors} errors counted"
    );
}

fn param_id(name: &str) -> [u8; 16] {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    id
}

fn to_bytes<M: Message>(m: &M) -> Vec<u8> {
    let mut frame = [0u8; MAX_FRAME_LEN];
    let header = Header {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let n = encode(header, m, &mut frame);
    frame[..n].to_vec()
}

/// PARAM_SET COM_STATE_LOSS = `value` (REAL32).
fn set_state_loss(value: f32) -> ParamSet {
    ParamSet {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: param_id("COM_STATE_LOSS"),
        param_type: 9,
    }
}

fn param_values(bytes: &[u8]) -> Vec<ParamValue> {
    frames(bytes)
        .iter()
        .filter(|f| f.message_id == ParamValue::ID)
        .map(|f| f.decode::<ParamValue>().unwrap())
        .collect()
}

#[test]
fn the_parameter_protocol_answers_on_the_link() {
    let mut mcu = Mcu::new(Timing::Lockstep);
    let mut uart = MockUart::new(64);
    let clock = MockClock(Cell::new(1_000));
    let list = ParamRequestList {
        target_system: 1,
        target_component: 1,
    };
    // The list may be sent over several polls (the protocol paces it): poll until it stops.
    uart.rx.extend(to_bytes(&list));
    let mut ticks = MockTicks::default();
    for i in 0..2_000 {
        clock.0.set(1_000 + i * 1_000);
        mcu.poll(&mut uart, &clock, &mut ticks);
    }
    let values = param_values(&uart.tx);
    let mut seen: Vec<u16> = values.iter().map(|v| v.param_index).collect();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen.len(), params::COUNT, "every index sent");
    assert!(values
        .iter()
        .all(|v| usize::from(v.param_count) == params::COUNT));
    uart.tx.clear();
    // A valid value is taken and echoed; one out of its range is refused, echoing the old.
    let set = set_state_loss;
    uart.rx.extend(to_bytes(&set(0.7)));
    uart.rx.extend(to_bytes(&set(1e9)));
    for _ in 0..10 {
        mcu.poll(&mut uart, &clock, &mut ticks);
    }
    let echoes: Vec<f32> = param_values(&uart.tx)
        .iter()
        .filter(|v| v.param_id == param_id("COM_STATE_LOSS"))
        .map(|v| v.param_value)
        .collect();
    assert_eq!(echoes, vec![0.7, 0.7]);
    assert_eq!(
        mcu.autopilot().params().get(params::Id::COM_STATE_LOSS),
        0.7
    );
}

#[test]
fn real_time_ticks_on_the_tick_source_and_counts_missed_periods() {
    let mut mcu = Mcu::new(Timing::RealTime);
    let mut uart = MockUart::new(256);
    let clock = MockClock(Cell::new(5_000));
    let mut ticks = MockTicks::default();
    // No period elapsed: no tick. The source is started at COM_RATE_HZ.
    mcu.poll(&mut uart, &clock, &mut ticks);
    assert_eq!(ticks.rate_hz, Some(1000));
    assert!(actuators(&uart.tx).is_empty());
    // One on time, then one after two missed periods.
    ticks.next = Some(0);
    mcu.poll(&mut uart, &clock, &mut ticks);
    clock.0.set(8_000);
    ticks.next = Some(2);
    mcu.poll(&mut uart, &clock, &mut ticks);
    let a = actuators(&uart.tx);
    assert_eq!(a.len(), 2);
    // Stamped with the board's clock, without the lockstep flag.
    assert_eq!((a[0].time_usec, a[1].time_usec), (5_000, 8_000));
    assert!(a.iter().all(|a| a.flags == 0));
    assert_eq!(mcu.stats().deadline_misses, 2);
    assert_eq!(mcu.stats().ticks, 2);
}

#[test]
fn the_last_frame_of_a_failing_firmware_stops_every_motor() {
    let mut frame = [0u8; MAX_FRAME_LEN];
    let n = stop_motors_frame(42, &mut frame);
    let a = actuators(&frame[..n]);
    assert_eq!(a.len(), 1);
    assert_eq!(a[0].time_usec, 42);
    assert_eq!(a[0].flags, 1);
    assert!(a[0].controls.iter().all(|&c| c == 0.0));
}

/// Polls with the client links served, at `now_us`, `passes` times.
fn poll_clients(
    mcu: &mut Mcu,
    uarts: &mut [MockUart; 3],
    clock: &MockClock,
    now_us: u64,
    passes: usize,
) {
    clock.0.set(now_us);
    let mut ticks = MockTicks::default();
    let [sim, api, gcs] = uarts;
    for _ in 0..passes {
        mcu.poll_with_clients(sim, api, gcs, clock, &mut ticks);
    }
}

fn count<M: Message>(bytes: &[u8]) -> usize {
    frames(bytes)
        .iter()
        .filter(|f| f.message_id == M::ID)
        .count()
}

fn read_request(name: &str) -> ParamRequestRead {
    ParamRequestRead {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: param_id(name),
    }
}

#[test]
fn each_client_link_is_answered_on_its_own_uart_with_a_heartbeat_a_second() {
    let mut mcu = Mcu::new(Timing::Lockstep);
    let mut uarts = [MockUart::new(64), MockUart::new(64), MockUart::new(64)];
    let clock = MockClock(Cell::new(0));
    uarts[1].rx.extend(to_bytes(&read_request("CBF_DELTA")));
    for i in 0..36 {
        poll_clients(&mut mcu, &mut uarts, &clock, 1_000 + i * 100_000, 2);
    }
    // The read came in on the offboard API link (UART1) and is answered there only.
    let answered = |u: &MockUart| {
        param_values(&u.tx)
            .iter()
            .filter(|v| v.param_id == param_id("CBF_DELTA"))
            .count()
    };
    assert_eq!([&uarts[0], &uarts[1], &uarts[2]].map(answered), [0, 1, 0]);
    // 3.5 s of the board's clock: a HEARTBEAT at 0, 1, 2 and 3 s on each client link.
    assert_eq!(count::<Heartbeat>(&uarts[1].tx), 4);
    assert_eq!(count::<Heartbeat>(&uarts[2].tx), 4);
    let api = mcu
        .client_stats(cbfly_runtime::streams::LinkKind::Api)
        .unwrap();
    assert_eq!(api.tx_bytes, uarts[1].tx.len() as u64);
    assert_eq!(api.link.errors(), 0);
}

/// `m` from system 255, signed with `key` on link 3 at `timestamp`.
fn signed<M: Message>(m: &M, key: &SecretKey, timestamp: u64) -> Vec<u8> {
    let mut frame = [0u8; MAX_FRAME_LEN];
    let plain = to_bytes(m);
    frame[..plain.len()].copy_from_slice(&plain);
    let n = sign_in_place(&mut frame, plain.len(), key, 3, timestamp).expect("signs");
    frame[..n].to_vec()
}

#[test]
fn with_a_key_the_client_links_take_only_signed_frames_and_sign_what_they_send() {
    let key = SecretKey::new([7; 32]);
    let mut mcu = Mcu::new(Timing::Lockstep);
    mcu.set_signing_key(Some(key));
    let mut uarts = [MockUart::new(64), MockUart::new(64), MockUart::new(64)];
    let clock = MockClock(Cell::new(0));
    let set = set_state_loss;
    let before = mcu.autopilot().params().get(params::Id::COM_STATE_LOSS);
    // Unsigned, and signed with another key: neither applied nor echoed.
    uarts[1].rx.extend(to_bytes(&set(0.6)));
    uarts[1]
        .rx
        .extend(signed(&set(0.65), &SecretKey::new([8; 32]), 1_000));
    poll_clients(&mut mcu, &mut uarts, &clock, 1_000, 4);
    assert_eq!(
        mcu.autopilot().params().get(params::Id::COM_STATE_LOSS),
        before
    );
    assert!(param_values(&uarts[1].tx).is_empty());
    // Signed with the key: applied and echoed; the same frame again (a replay) is refused.
    let good = signed(&set(0.7), &key, 5_000_000);
    uarts[1].rx.extend(&good);
    poll_clients(&mut mcu, &mut uarts, &clock, 2_000, 4);
    uarts[1].rx.extend(&good);
    uarts[2].rx.extend(&good);
    poll_clients(&mut mcu, &mut uarts, &clock, 3_000, 4);
    assert_eq!(
        mcu.autopilot().params().get(params::Id::COM_STATE_LOSS),
        0.7
    );
    let echoes = param_values(&uarts[1].tx)
        .iter()
        .filter(|v| v.param_id == param_id("COM_STATE_LOSS"))
        .count();
    assert_eq!(echoes, 1);
    let v = mcu.signing().stats();
    assert_eq!((v.accepted_signed, v.replayed, v.bad_signature), (1, 2, 1));
    assert_eq!(v.unsigned_refused, 1);
    // Everything the client links sent is signed with the key, by link (1: API, 2: ground
    // station), each link's timestamps rising; without a calendar the board starts from its
    // uptime (10 µs units), and the echo is signed no earlier than the frame it answers.
    for (uart, link_id) in [(&uarts[1], 1u8), (&uarts[2], 2u8)] {
        let sent = frames(&uart.tx);
        assert!(!sent.is_empty());
        let mut verifier = Verifier::new();
        for f in &sent {
            let t = f.trailer().expect("signed");
            assert_eq!(t.link_id, link_id);
            assert_eq!(verifier.check(&key, f), Ok(Accepted::Signed));
            if f.message_id == ParamValue::ID {
                assert!(t.timestamp >= 5_000_000, "{}", t.timestamp);
            }
        }
    }
    // The simulator link stays unsigned.
    assert!(frames(&uarts[0].tx).iter().all(|f| f.trailer().is_none()));
}

#[test]
fn with_a_calendar_the_signing_timestamps_start_from_it() {
    let key = SecretKey::new([7; 32]);
    let mut mcu = Mcu::new(Timing::Lockstep);
    mcu.set_signing_key(Some(key));
    // 2026-01-01 00:00:00 UTC at boot.
    let boot_s = 1_767_225_600u64;
    mcu.set_unix_time_at_boot(Some(boot_s));
    let mut uarts = [MockUart::new(64), MockUart::new(64), MockUart::new(64)];
    let clock = MockClock(Cell::new(0));
    poll_clients(&mut mcu, &mut uarts, &clock, 2_500_000, 1);
    // The first HEARTBEAT, 2.5 s after boot: the calendar in 10 µs units since 2015.
    let f = frames(&uarts[1].tx)[0];
    assert_eq!(f.message_id, Heartbeat::ID);
    let want = (boot_s - 1_420_070_400) * 100_000 + 250_000;
    assert_eq!(f.trailer().expect("signed").timestamp, want);
}

/// A clock that moves on `step_us` at every reading (a slow pass), shared with the UART.
struct SlowClock {
    t_us: std::rc::Rc<Cell<u64>>,
    step_us: u64,
}

impl Clock for SlowClock {
    fn now_us(&self) -> u64 {
        let t = self.t_us.get();
        self.t_us.set(t + self.step_us);
        t
    }
}

/// A UART whose bytes arrive at given times of the shared clock.
struct TimedUart {
    t_us: std::rc::Rc<Cell<u64>>,
    rx: VecDeque<(u64, u8)>,
    tx: Vec<u8>,
}

impl Uart for TimedUart {
    fn read(&mut self, buf: &mut [u8]) -> usize {
        let mut n = 0;
        while n < buf.len()
            && self
                .rx
                .front()
                .is_some_and(|&(at, _)| at <= self.t_us.get())
        {
            buf[n] = self.rx.pop_front().unwrap().1;
            n += 1;
        }
        n
    }
    fn write(&mut self, bytes: &[u8]) -> usize {
        self.tx.extend_from_slice(bytes);
        bytes.len()
    }
    fn rx_dropped(&self) -> u32 {
        0
    }
}

#[test]
fn a_frame_whose_rest_arrived_during_a_slow_pass_is_not_dropped_as_stale() {
    let t_us = std::rc::Rc::new(Cell::new(0));
    // Every clock reading takes 3 ms: a pass outlasts the 5-ms idle limit.
    let clock = SlowClock {
        t_us: t_us.clone(),
        step_us: 3_000,
    };
    let frame = to_bytes(&read_request("CBF_DELTA"));
    // The first 10 bytes at once, the rest 4 ms later, while the pass is busy.
    let rx = frame
        .iter()
        .enumerate()
        .map(|(i, &b)| (if i < 10 { 0 } else { 4_000 }, b))
        .collect();
    let mut uart = TimedUart {
        t_us,
        rx,
        tx: Vec::new(),
    };
    let mut mcu = Mcu::new(Timing::Lockstep);
    let mut ticks = MockTicks::default();
    for _ in 0..4 {
        mcu.poll(&mut uart, &clock, &mut ticks);
    }
    // The frame was whole: answered, and nothing counted as malformed.
    assert_eq!(mcu.link_stats().errors(), 0);
    assert_eq!(
        param_values(&uart.tx)
            .iter()
            .filter(|v| v.param_id == param_id("CBF_DELTA"))
            .count(),
        1
    );
}
