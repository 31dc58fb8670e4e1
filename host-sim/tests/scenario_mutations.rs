//! Bad input never panics: every value of every bundled scenario, replaced in turn by each of a
//! set of hostile values, is either refused with a located, named error or runs (briefly) to a
//! finite end.

use cbfly_sim::closed_loop;
use cbfly_sim::scenario::Scenario;

const HOSTILE: [&str; 10] = [
    "nan", "inf", "-inf", "-1.0", "0", "1e308", "-1e308", "\"x\"", "[]", "true",
];

#[test]
fn every_value_replaced_by_a_hostile_one_is_refused_or_runs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let (mut refused, mut ran) = (0usize, 0usize);
    for name in [
        "example1-point-mass",
        "example2-unicycle",
        "example3-quadrotor-hierarchical",
        "example4-quadrotor-dfl",
    ] {
        let text = std::fs::read_to_string(dir.join(format!("{name}.toml"))).unwrap();
        // Short runs: the point is that nothing panics, not the flight.
        let text = text
            .lines()
            .map(|l| {
                if l.starts_with("duration_s") {
                    "duration_s = 0.3"
                } else {
                    l
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            let Some((key, _)) = line.split_once(" = ") else {
                continue;
            };
            if key.starts_with('#') || key == "duration_s" {
                continue;
            }
            for value in HOSTILE {
                let mut mutated = lines.clone();
                let replacement = format!("{key} = {value}");
                mutated[i] = &replacement;
                let source = mutated.join("\n");
                match Scenario::from_toml(&source, name) {
                    Err(e) => {
                        refused += 1;
                        assert!(e.line.is_some(), "{name}: `{replacement}`: no line in {e}");
                        assert!(
                            !e.path.is_empty(),
                            "{name}: `{replacement}`: no field in {e}"
                        );
                    }
                    Ok(scenario) => {
                        ran += 1;
                        if std::env::var_os("SHOW_ACCEPTED").is_some() {
                            println!("accepted {name}: {replacement}");
                        }
                        let records = closed_loop::run(&scenario, &mut |_| {}).unwrap();
                        assert_eq!(records.len(), scenario.ticks + 1);
                    }
                }
            }
        }
    }
    println!("{refused} refused, {ran} ran");
    assert!(refused > 500 && ran > 20, "{refused} refused, {ran} ran");
}
