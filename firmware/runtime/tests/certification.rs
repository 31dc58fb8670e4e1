//! The firmware refuses what it cannot certify (docs/math.md §18): a PARAM_SET that makes the
//! reference faster than the certified approach speed is reverted with a STATUSTEXT naming the
//! parameter and both speeds; so is one that makes the barrier's engaged dynamics unstable;
//! arming is denied for such a configuration; the governor's approach limit lifts the speed
//! refusal; a certified configuration arms.

use cbfly_link::consts::mav_result;
use cbfly_link::messages::{CommandAck, CommandLong, Odometry, ParamSet, ParamValue};
mod common;

use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::outbox::Outbox;
use cbfly_runtime::params::{Id, Params};
use cbfly_runtime::streams::LinkKind;
use common::{frame, frames, texts};

fn name(id: Id) -> [u8; 16] {
    cbfly_runtime::params::param_id(id as usize)
}

/// Sends PARAM_SET and returns (the value echoed, the STATUSTEXTs).
fn param_set(ap: &mut Autopilot, id: Id, value: f32) -> (f32, Vec<String>) {
    let mut out = Outbox::default();
    ap.handle(
        &frame(&ParamSet {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name(id),
            param_type: 9,
        }),
        LinkKind::Sim,
        0,
        &mut out,
    );
    ap.drain_events(LinkKind::Sim, &mut out);
    let echo = frames(&out)
        .iter()
        .find_map(|f| f.decode::<ParamValue>())
        .expect("PARAM_VALUE echo")
        .param_value;
    (echo, texts(&out))
}

/// A straight line at `speed_m_s` north (30 s ramp), set by PARAM_SET; the echoes.
fn line(ap: &mut Autopilot, speed_m_s: f32) -> Vec<(f32, Vec<String>)> {
    [
        (Id::REF_RAMP, 30.0),
        (Id::REF_VD, 0.0),
        (Id::REF_VN, speed_m_s),
        (Id::REF_KIND, 3.0),
    ]
    .into_iter()
    .map(|(id, v)| param_set(ap, id, v))
    .collect()
}

#[test]
fn a_reference_faster_than_certified_is_refused_and_reverted() {
    let mut ap = Autopilot::new();
    // The default barrier without the governor's approach limit.
    let (echo, t) = param_set(&mut ap, Id::GOV_APPROACH, 0.0);
    assert_eq!(echo, 0.0, "{t:?}");
    // A line at 2 m/s is certified; at 25 m/s it is not.
    for (echo, t) in line(&mut ap, 2.0) {
        assert!(t.is_empty(), "{echo}: {t:?}");
    }
    let (echo, t) = param_set(&mut ap, Id::REF_VN, 25.0);
    assert_eq!(echo, 2.0, "the value is reverted: {t:?}");
    assert_eq!(ap.params().get(Id::REF_VN), 2.0);
    let msg = t
        .iter()
        .find(|m| m.starts_with("param refused"))
        .expect("a refusal");
    println!("{msg}");
    assert!(msg.contains("REF_VN 25.0 m/s > certified "), "{msg}");
    // With the governor's approach limit the same speed is accepted.
    let (echo, _) = param_set(&mut ap, Id::GOV_APPROACH, 1.0);
    assert_eq!(echo, 1.0);
    let (echo, t) = param_set(&mut ap, Id::REF_VN, 25.0);
    assert_eq!(echo, 25.0, "{t:?}");
    assert!(t.is_empty(), "{t:?}");
}

#[test]
fn the_papers_coefficients_are_refused_at_any_speed() {
    let mut ap = Autopilot::new();
    // μ₄ = 0.05 and μ₂ = μq = 0.4 with μ₃ = 0.27 are still Hurwitz ...
    for (id, v) in [(Id::CBF_MU, 0.05), (Id::CBF_Q, 8.0)] {
        let (echo, t) = param_set(&mut ap, id, v);
        assert_eq!(echo, v, "{id:?}: {t:?}");
    }
    // ... μ₃ = 0 (the paper's (20)) is not: refused, reverted, named.
    let (echo, t) = param_set(&mut ap, Id::CBF_MU3, 0.0);
    assert_eq!(echo, 0.27, "{t:?}");
    assert!(
        t.iter()
            .any(|m| m == "param refused: CBF_MU3 none certified: not Hurwitz"),
        "{t:?}"
    );
}

#[test]
fn a_reference_that_needs_the_whole_envelope_is_refused() {
    let mut ap = Autopilot::new();
    // 3 rad/s on a 2 m helix: 18 m/s² of centripetal acceleration, more than the 7.85 m/s²
    // the vehicle has in every direction.
    let (echo, t) = param_set(&mut ap, Id::REF_OMEGA, 3.0);
    assert_eq!(echo, 0.5, "{t:?}");
    assert!(
        t.iter()
            .any(|m| m.contains("REF_OMEGA needs 18.0 of 7.8 m/s2")),
        "{t:?}"
    );
}

fn odometry() -> Odometry {
    Odometry {
        frame_id: 1,
        child_frame_id: 1,
        z: -1.0,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

/// ARM, after a vehicle state when `with_state`: the ACK's result and the STATUSTEXTs.
fn arm_with(ap: &mut Autopilot, with_state: bool) -> (u8, Vec<String>) {
    let mut out = Outbox::default();
    if with_state {
        ap.handle(&frame(&odometry()), LinkKind::Sim, 0, &mut out);
    }
    ap.handle(
        &frame(&CommandLong {
            target_system: 1,
            target_component: 1,
            command: 400,
            param1: 1.0,
            ..Default::default()
        }),
        LinkKind::Sim,
        0,
        &mut out,
    );
    ap.drain_events(LinkKind::Sim, &mut out);
    let ack = frames(&out)
        .iter()
        .find_map(|f| f.decode::<CommandAck>())
        .expect("COMMAND_ACK");
    (ack.result, texts(&out))
}

fn arm(ap: &mut Autopilot) -> (u8, Vec<String>) {
    arm_with(ap, true)
}

#[test]
fn an_uncertified_configuration_is_refused_at_start_up_as_a_whole() {
    let mut ap = Autopilot::new();
    // What cbfly-fw --param would set: each value is in range, the whole is not certified.
    let set: Vec<(usize, f32)> = [
        (Id::GOV_APPROACH, 0.0),
        (Id::REF_KIND, 3.0),
        (Id::REF_VN, 25.0),
        (Id::REF_VD, 0.0),
        (Id::REF_RAMP, 30.0),
    ]
    .iter()
    .map(|&(id, v)| (id as usize, v))
    .collect();
    let (at, e) = ap.set_params_at_startup(&set).unwrap_err();
    assert_eq!(at, Id::REF_VN as usize);
    assert!(
        e.to_string().starts_with("REF_VN 25.0 m/s > certified "),
        "{e}"
    );
    // Nothing was changed.
    assert_eq!(ap.params().get(Id::REF_VN), Params::new().get(Id::REF_VN));
    assert_eq!(ap.params().get(Id::GOV_APPROACH), 1.0);
}

#[test]
fn arming_is_denied_without_a_vehicle_state() {
    let mut ap = Autopilot::new();
    let (result, t) = arm_with(&mut ap, false);
    assert_eq!(result, mav_result::DENIED);
    assert!(
        t.contains(&"arming refused: no vehicle state".to_string()),
        "{t:?}"
    );
    assert!(!ap.commander().armed);
}

#[test]
fn the_defaults_arm() {
    let mut ap = Autopilot::new();
    assert_eq!(Params::new().get(Id::GOV_EN), 1.0);
    let (result, t) = arm(&mut ap);
    assert_eq!(result, mav_result::ACCEPTED, "{t:?}");
}
