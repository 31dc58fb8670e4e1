//! The autopilot under simulator-link faults, without processes or sockets (docs/reliability.md
//! §4): duplicated, reordered and late HIL_SENSOR/ODOMETRY are ignored and counted; a clock
//! that goes back by more than COM_STATE_LOSS is a new simulator (disarmed, said); a firmware
//! whose first state is in the air stays disarmed, says so, and reports IN_AIR until down; a
//! fence upload whose circle holds the vehicle is refused and the old fence stays.

use cbfly_link::messages::{
    HilSensor, MissionAck, MissionCount, MissionItemInt, MissionRequestInt, Odometry,
};
use cbfly_link::Message;
mod common;

use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::outbox::Outbox;
use cbfly_runtime::streams::LinkKind;
use common::{frame, frames, texts};

/// MAV_LANDED_STATE ON_GROUND and IN_AIR.
const ON_GROUND: u8 = 1;
const IN_AIR: u8 = 2;

fn send<M: Message>(ap: &mut Autopilot, link: LinkKind, m: &M) -> Outbox {
    let mut out = Outbox::default();
    ap.handle(&frame(m), link, 0, &mut out);
    ap.drain_events(link, &mut out);
    out
}

fn odometry(t_us: u64, pos_ned_m: [f32; 3], vz_m_s: f32) -> Odometry {
    Odometry {
        time_usec: t_us,
        frame_id: 1,
        child_frame_id: 1,
        x: pos_ned_m[0],
        y: pos_ned_m[1],
        z: pos_ned_m[2],
        vz: vz_m_s,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

fn sensor(t_us: u64) -> HilSensor {
    HilSensor {
        time_usec: t_us,
        ..Default::default()
    }
}

/// Hands a HIL_SENSOR stamped `t_us` over; returns the tick time it made due (if any), after
/// running that tick, and the events.
fn tick_on(ap: &mut Autopilot, t_us: u64) -> (Option<u64>, Vec<String>) {
    let mut out = send(ap, LinkKind::Sim, &sensor(t_us));
    let due = ap.take_tick_due();
    if let Some(t) = due {
        ap.tick(t, true, 0, 0, &|| 0.0, &mut out);
    }
    ap.drain_events(LinkKind::Sim, &mut out);
    (due, texts(&out))
}

fn arm(ap: &mut Autopilot) -> Vec<String> {
    use cbfly_link::consts::mav_cmd;
    use cbfly_link::messages::CommandLong;
    texts(&send(
        ap,
        LinkKind::Api,
        &CommandLong {
            target_system: 1,
            target_component: 1,
            command: mav_cmd::COMPONENT_ARM_DISARM,
            param1: 1.0,
            ..Default::default()
        },
    ))
}

#[test]
fn duplicated_and_reordered_ticks_never_tick_twice_or_go_back() {
    let mut ap = Autopilot::new();
    send(&mut ap, LinkKind::Sim, &odometry(1_000_000, [0.0; 3], 0.0));
    assert_eq!(tick_on(&mut ap, 1_000_000).0, Some(1_000_000));
    assert_eq!(tick_on(&mut ap, 1_001_000).0, Some(1_001_000));
    // The same time again, then one that was overtaken: no tick.
    assert_eq!(tick_on(&mut ap, 1_001_000).0, None);
    assert_eq!(tick_on(&mut ap, 1_000_000).0, None);
    assert_eq!(ap.stats().ticks, 2);
    assert_eq!(ap.now_us(), 1_001_000);
    assert_eq!(ap.stats().stale_states, 2);
    assert_eq!(tick_on(&mut ap, 1_002_000).0, Some(1_002_000));
    assert_eq!(ap.stats().sim_restarts, 0);
}

#[test]
fn a_state_older_than_the_held_one_is_ignored() {
    let mut ap = Autopilot::new();
    send(
        &mut ap,
        LinkKind::Sim,
        &odometry(2_000_000, [1.0, 0.0, 0.0], 0.0),
    );
    // Delayed: stamped before the held state, so it is not taken.
    send(
        &mut ap,
        LinkKind::Sim,
        &odometry(1_990_000, [5.0, 0.0, 0.0], 0.0),
    );
    assert_eq!(ap.stats().stale_states, 1);
    // The position the firmware reports is the held one's.
    use cbfly_link::messages::LocalPositionNed;
    let (mut out, mut streamed) = (Outbox::default(), Outbox::default());
    for t in [2_000_000u64, 2_500_000, 3_000_000] {
        ap.tick(t, true, 0, 0, &|| 0.0, &mut out);
        ap.stream(LinkKind::Api, &mut streamed);
    }
    let x = frames(&streamed)
        .iter()
        .filter_map(|f| f.decode::<LocalPositionNed>())
        .map(|p| p.x)
        .next_back()
        .expect("LOCAL_POSITION_NED streamed");
    assert_eq!(x, 1.0);
}

#[test]
fn a_clock_gone_back_is_a_new_simulator_and_disarms() {
    let mut ap = Autopilot::new();
    send(&mut ap, LinkKind::Sim, &odometry(1_000_000, [0.0; 3], 0.0));
    tick_on(&mut ap, 1_000_000);
    let t = arm(&mut ap);
    assert!(t.contains(&"armed".to_string()), "{t:?}");
    let late = 9_000_000;
    send(&mut ap, LinkKind::Sim, &odometry(late, [0.0; 3], 0.0));
    tick_on(&mut ap, late);
    assert!(ap.commander().armed);
    // The new simulator's first frames: stamped 1 s again.
    let mut out = send(&mut ap, LinkKind::Sim, &odometry(1_000_000, [0.0; 3], 0.0));
    ap.drain_events(LinkKind::Sim, &mut out);
    assert!(
        texts(&out).contains(&"simulator restarted (time went back): disarmed".to_string()),
        "{:?}",
        texts(&out)
    );
    assert!(!ap.commander().armed);
    assert_eq!(ap.stats().sim_restarts, 1);
    // Its ticks run from its own clock on.
    assert_eq!(tick_on(&mut ap, 1_000_000).0, Some(1_000_000));
    assert_eq!(ap.stats().sim_restarts, 1);
}

#[test]
fn a_firmware_booted_in_the_air_stays_disarmed_and_says_so_until_down() {
    let mut ap = Autopilot::new();
    let mut out = send(
        &mut ap,
        LinkKind::Sim,
        &odometry(5_000_000, [0.0, 0.0, -3.0], 0.0),
    );
    ap.drain_events(LinkKind::Sim, &mut out);
    let t = texts(&out);
    assert!(
        t.contains(&"booted in the air (3.0 m): disarmed".to_string()),
        "{t:?}"
    );
    tick_on(&mut ap, 5_000_000);
    assert_eq!(ap.commander().landed_state(), IN_AIR);
    // On the ground at rest (the local origin) for more than the land detector's 0.5 s.
    let mut said = Vec::new();
    for k in 1..=700u64 {
        let t_us = 5_000_000 + k * 1_000;
        send(&mut ap, LinkKind::Sim, &odometry(t_us, [0.0; 3], 0.0));
        said.extend(tick_on(&mut ap, t_us).1);
    }
    assert_eq!(ap.commander().landed_state(), ON_GROUND);
    assert!(said.contains(&"landed: disarmed".to_string()), "{said:?}");
    assert!(!ap.commander().armed);
}

#[test]
fn a_firmware_booted_on_the_ground_says_nothing_of_the_air() {
    let mut ap = Autopilot::new();
    let out = send(&mut ap, LinkKind::Sim, &odometry(1_000_000, [0.0; 3], 0.0));
    assert!(texts(&out).iter().all(|t| !t.contains("in the air")));
    tick_on(&mut ap, 1_000_000);
    assert_eq!(ap.commander().landed_state(), ON_GROUND);
}

/// Uploads one exclusion circle at (`lat`, `lon`) degrees; the MISSION_ACK type and the events.
fn upload(ap: &mut Autopilot, lat: f64, lon: f64, radius_m: f32) -> (u8, Vec<String>) {
    send(
        ap,
        LinkKind::Gcs,
        &MissionCount {
            target_system: 1,
            target_component: 1,
            count: 1,
            mission_type: 1,
        },
    );
    let out = send(
        ap,
        LinkKind::Gcs,
        &MissionItemInt {
            target_system: 1,
            target_component: 1,
            seq: 0,
            frame: 0,
            command: 5004,
            param1: radius_m,
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            mission_type: 1,
            ..Default::default()
        },
    );
    let ack = frames(&out)
        .iter()
        .find_map(|f| f.decode::<MissionAck>())
        .expect("a MISSION_ACK");
    (ack.type_, texts(&out))
}

#[test]
fn a_fence_circle_around_the_vehicle_is_refused_and_the_old_fence_stays() {
    const HOME: (f64, f64) = (47.397742, 8.545594);
    let mut ap = Autopilot::new();
    send(
        &mut ap,
        LinkKind::Sim,
        &odometry(1_000_000, [0.0, 0.0, -2.0], 0.0),
    );
    // 10 m north: clear of the vehicle.
    let (ack, _) = upload(&mut ap, HOME.0 + 9e-5, HOME.1, 2.0);
    assert_eq!(ack, 0);
    let before = ap.obstacle_count();
    // Around the vehicle: MAV_MISSION_DENIED, said, and the first fence kept.
    let (ack, t) = upload(&mut ap, HOME.0, HOME.1, 1.0);
    assert_eq!(ack, 14);
    assert!(
        t.contains(&"fence refused: vehicle inside item 0".to_string()),
        "{t:?}"
    );
    assert_eq!(ap.obstacle_count(), before);
    // The stored item is still the first upload's (its latitude), read back as a client would.
    let out = send(
        &mut ap,
        LinkKind::Gcs,
        &MissionRequestInt {
            target_system: 1,
            target_component: 1,
            seq: 0,
            mission_type: 1,
        },
    );
    let item = frames(&out)
        .iter()
        .find_map(|f| f.decode::<MissionItemInt>())
        .expect("the stored item");
    assert_eq!(item.x, ((HOME.0 + 9e-5) * 1e7).round() as i32);
}

/// A flight armed on tick `t0`; each tick in lockstep when `lockstep`.
fn armed_at_rest(lockstep: bool) -> Autopilot {
    let mut ap = Autopilot::new();
    send(&mut ap, LinkKind::Sim, &odometry(1_000_000, [0.0; 3], 0.0));
    let mut out = Outbox::default();
    ap.tick(1_000_000, lockstep, 0, 0, &|| 0.0, &mut out);
    let t = arm(&mut ap);
    assert!(t.contains(&"armed".to_string()), "{t:?}");
    ap
}

#[test]
fn a_silent_lockstep_simulator_is_a_pause_not_a_state_loss() {
    let mut ap = armed_at_rest(true);
    // Received at monotonic 0; 2 s of wall-clock silence.
    let mut out = Outbox::default();
    ap.poll(2_000_000, &mut out);
    ap.poll(3_000_000, &mut out);
    ap.drain_events(LinkKind::Sim, &mut out);
    let t = texts(&out);
    assert_eq!(
        t.iter()
            .filter(|t| *t == "simulator paused: holding until it resumes")
            .count(),
        1,
        "{t:?}"
    );
    assert!(ap.commander().armed);
    assert_eq!(ap.stats().state_losses, 0);
    assert_eq!(ap.stats().sim_pauses, 1);
    // It resumes where it stopped.
    let mut out = send(&mut ap, LinkKind::Sim, &odometry(1_001_000, [0.0; 3], 0.0));
    ap.drain_events(LinkKind::Sim, &mut out);
    assert!(texts(&out).contains(&"simulator resumed".to_string()));
    assert_eq!(tick_on(&mut ap, 1_001_000).0, Some(1_001_000));
    assert!(ap.commander().armed);
}

#[test]
fn a_silent_simulator_in_real_time_is_a_state_loss() {
    let mut ap = armed_at_rest(false);
    let mut out = Outbox::default();
    assert!(!ap.check_state_loss(400_000));
    assert!(ap.check_state_loss(2_000_000));
    ap.drain_events(LinkKind::Sim, &mut out);
    // (The text is cut at STATUSTEXT's 50 characters.)
    let t = texts(&out);
    assert!(
        t.iter()
            .any(|t| t.starts_with("state lost: motors stopped")),
        "{t:?}"
    );
    assert!(!ap.commander().armed);
    assert_eq!(ap.stats().sim_pauses, 0);
}
