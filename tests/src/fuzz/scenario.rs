//! Fuzz target: the host-sim scenario loader (`cbfly_sim::scenario::Scenario::from_toml`:
//! TOML parse, schema, validation, the airframe's controller build and the certification) on
//! arbitrary text and on structured mutations of the bundled scenarios
//! (`host-sim/scenarios/example*.toml`).
//!
//! Input format: the first byte picks the mode. Even: the rest is the scenario text (lossy
//! UTF-8). Odd: a bundled scenario (`byte / 2 % 4`) is parsed as a TOML table and the rest of
//! the input is a list of mutations, each a selector byte then its operands: set a leaf (found
//! by walking the table with input bytes) to a float (NaN, ±Inf, huge, zero, near its value),
//! an integer, a string, a boolean or an array; delete a key; add an unknown key; duplicate or
//! drop an obstacle. The mutated table is written back as TOML and loaded.
//!
//! Invariants checked:
//! - no panic;
//! - a refusal names what it refuses: an error from a document that parses as TOML has the
//!   field's dotted path, and that path is in the message shown (`Display`); a syntax error
//!   has a line or a path;
//! - an accepted scenario's values are finite and within the bounds validation states: control
//!   period and duration finite and > 0, rate ≤ `MAX_CONTROL_RATE_HZ`, at most 1e9 ticks, the
//!   CSV decimation ≥ 1, 1..=1000 physics substeps, at most `MAX_OBSTACLES` obstacles with finite
//!   centres and finite radii > 0, the table as long as the list, a finite initial state and
//!   settle time ≥ 0, and a reference whose samples over the run are finite.

use cbfly_core::reference::Reference;
use cbfly_sim::scenario::{Scenario, MAX_CONTROL_RATE_HZ, MAX_OBSTACLES};
use toml::{Table, Value};

use super::input::{Input, Rng};

/// The bundled scenarios the structured mode mutates.
pub const BUNDLED: [&str; 4] = [
    include_str!("../../../host-sim/scenarios/example1-point-mass.toml"),
    include_str!("../../../host-sim/scenarios/example2-unicycle.toml"),
    include_str!("../../../host-sim/scenarios/example3-quadrotor-hierarchical.toml"),
    include_str!("../../../host-sim/scenarios/example4-quadrotor-dfl.toml"),
];

/// Mutations applied to a bundled scenario at most.
const MAX_MUTATIONS: usize = 8;

/// The target body (see the module header).
pub fn scenario(data: &[u8]) {
    let mut input = Input::new(data);
    let mode = input.u8();
    let text = if mode.is_multiple_of(2) {
        String::from_utf8_lossy(input.rest()).into_owned()
    } else {
        let mut table: Table = BUNDLED[(mode / 2) as usize % 4]
            .parse()
            .expect("a bundled scenario parses");
        for _ in 0..MAX_MUTATIONS {
            if input.is_empty() {
                break;
            }
            mutate(&mut table, &mut input);
        }
        toml::to_string(&table).expect("a table writes as TOML")
    };
    check(&text);
}

/// Loads `text` and checks the outcome.
pub fn check(text: &str) {
    let parses = text.parse::<Table>().is_ok();
    match Scenario::from_toml(text, "<fuzz>") {
        Err(e) => {
            assert!(!e.message.is_empty(), "an error with no message: {e:?}");
            let shown = e.to_string();
            if parses {
                assert!(!e.path.is_empty(), "a refusal that names no field: {e:?}");
                assert!(
                    shown.contains(&e.path),
                    "the message shown lacks the field: {shown}"
                );
            } else {
                assert!(
                    e.line.is_some() || !e.path.is_empty(),
                    "a syntax error with neither line nor field: {e:?}"
                );
            }
        }
        Ok(s) => accepted(&s),
    }
}

fn accepted(s: &Scenario) {
    let run = &s.file.run;
    assert!(s.dt_s.is_finite() && s.dt_s > 0.0, "dt_s {}", s.dt_s);
    assert!(run.duration_s.is_finite() && run.duration_s > 0.0);
    assert!(run.control_rate_hz.is_finite() && run.control_rate_hz > 0.0);
    assert!(run.control_rate_hz <= MAX_CONTROL_RATE_HZ);
    assert!(run.csv_rate_hz.is_finite() && run.csv_rate_hz > 0.0);
    assert!(run.csv_rate_hz <= run.control_rate_hz);
    assert!((1..=1000).contains(&run.physics_substeps));
    assert!(s.ticks as f64 <= 1e9, "{} ticks", s.ticks);
    assert!(s.csv_every >= 1);
    if let Some(r) = s.file.sensor.range_m {
        assert!(r.is_finite() && r > 0.0, "sensor range {r}");
    }
    assert!(s.obstacles.len() <= MAX_OBSTACLES);
    assert_eq!(
        s.table.as_slice().len(),
        s.obstacles.len(),
        "table and list differ"
    );
    for o in &s.obstacles {
        assert!(
            o.radius_m.is_finite() && o.radius_m > 0.0,
            "radius {}",
            o.radius_m
        );
        let c = o.obstacle.center_ned_m();
        assert!(c.iter().all(|x| x.is_finite()), "centre {c:?}");
        assert!(o.obstacle.delta_m2().is_finite() && o.obstacle.delta1_m2().is_finite());
    }
    let i = &s.file.initial;
    assert!(i
        .pos_ned_m
        .iter()
        .chain(&i.vel_ned_m_s)
        .all(|x| x.is_finite()));
    assert!(i.yaw_rad.is_finite());
    assert!(s.file.evaluation.settle_s.is_finite() && s.file.evaluation.settle_s >= 0.0);
    assert!(
        s.reference.max_speed_m_s().is_finite(),
        "max speed not finite"
    );
    assert!(
        s.reference.max_accel_m_s2().is_finite(),
        "max acceleration not finite"
    );
    let duration = s.ticks as f64 * s.dt_s;
    for k in 0..=16 {
        let t = duration * k as f64 / 16.0;
        let r = s.reference.sample(t);
        let vectors = [
            r.pos_ned_m,
            r.vel_ned_m_s,
            r.acc_ned_m_s2,
            r.jerk_ned_m_s3,
            r.snap_ned_m_s4,
        ];
        let scalars = [r.yaw_rad, r.yaw_rate_rad_s, r.yaw_acc_rad_s2];
        assert!(
            vectors.iter().all(|v| v.iter().all(|x| x.is_finite()))
                && scalars.iter().all(|x| x.is_finite()),
            "reference not finite at t = {t} s"
        );
    }
}

/// One mutation of `table`.
fn mutate(table: &mut Table, input: &mut Input) {
    let op = input.u8() % 8;
    match op {
        0 => {
            // Delete a key somewhere.
            let (t, key) = pick_table(table, input);
            if let Some(k) = key {
                t.remove(&k);
            }
        }
        1 => {
            let (t, _) = pick_table(table, input);
            let name = ["extra", "radius", "kind", "mu", "q", "rate_hz"][input.below(6)];
            t.insert(name.to_string(), value(input, None));
        }
        2 | 3 => {
            if let Some(Value::Array(obstacles)) = table.get_mut("obstacles") {
                if !obstacles.is_empty() {
                    let i = input.below(obstacles.len());
                    if op == 2 {
                        let o = obstacles[i].clone();
                        for _ in 0..=input.below(40) {
                            obstacles.push(o.clone());
                        }
                    } else {
                        obstacles.remove(i);
                    }
                }
            }
        }
        _ => {
            // Set a leaf to a new value of a type the input picks.
            let (t, key) = pick_table(table, input);
            if let Some(k) = key {
                let old = t.get(&k).cloned();
                t.insert(k, value(input, old.as_ref()));
            }
        }
    }
}

/// A table inside `table` (walking down by the input's choices) and one of its keys.
fn pick_table<'a>(table: &'a mut Table, input: &mut Input) -> (&'a mut Table, Option<String>) {
    let keys: Vec<String> = table.keys().cloned().collect();
    if keys.is_empty() {
        return (table, None);
    }
    let key = keys[input.below(keys.len())].clone();
    let descend = input.bool();
    let is_table = matches!(table.get(&key), Some(Value::Table(_)));
    let table_at = match table.get(&key) {
        Some(Value::Array(a)) if !a.is_empty() => {
            let i = input.below(a.len());
            a[i].is_table().then_some(i)
        }
        _ => None,
    };
    if descend && is_table {
        let Some(Value::Table(t)) = table.get_mut(&key) else {
            unreachable!()
        };
        return pick_table(t, input);
    }
    if let (true, Some(i)) = (descend, table_at) {
        let Some(Value::Array(a)) = table.get_mut(&key) else {
            unreachable!()
        };
        let Value::Table(t) = &mut a[i] else {
            unreachable!()
        };
        return pick_table(t, input);
    }
    (table, Some(key))
}

/// A new value: near the old one when it is a number, or of another type.
fn value(input: &mut Input, old: Option<&Value>) -> Value {
    let typical = match old {
        Some(Value::Float(x)) => *x,
        Some(Value::Integer(i)) => *i as f64,
        _ => 1.0,
    };
    match input.u8() % 10 {
        0 => Value::Integer(input.u64() as i64),
        1 => Value::Integer(input.u8() as i8 as i64),
        2 => Value::String(
            [
                "",
                "ellipse",
                "helix",
                "line",
                "hold",
                "sphere",
                "cylinder",
                "quadrotor-dfl",
                "tangent",
                "auto",
            ][input.below(10)]
            .to_string(),
        ),
        3 => Value::Boolean(input.bool()),
        4 => Value::Array(
            (0..input.below(5))
                .map(|_| Value::Float(input.f64_near(typical)))
                .collect(),
        ),
        5 => match old {
            Some(Value::Array(a)) => Value::Array(
                a.iter()
                    .map(|v| match v {
                        Value::Float(x) => Value::Float(input.f64_near(*x)),
                        other => other.clone(),
                    })
                    .collect(),
            ),
            _ => Value::Float(input.f64_near(typical)),
        },
        _ => Value::Float(input.f64_near(typical)),
    }
}

/// A structured input for the seeded pass: a bundled scenario and a few mutations, or (one in
/// eight) random printable text.
pub fn generate(rng: &mut Rng) -> Vec<u8> {
    if rng.below(8) == 0 {
        let n = rng.below(200);
        let mut v = vec![0u8];
        v.extend((0..n).map(|_| b" =[]\n\"#.abcdefgilmnorstu0123456789-"[rng.below(35)]));
        return v;
    }
    let mut v = vec![(rng.below(4) as u8) * 2 + 1];
    let n = rng.below(40);
    v.extend(rng.bytes(n));
    v
}
