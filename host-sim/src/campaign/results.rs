//! The campaign's results, pure: per airframe, the scenario counts, the findings and the
//! distributions of what the flights did (results.json), computed from the flights' records
//! in the order of k alone, so that merging shards gives exactly what one run gives; the
//! shards' file (flights.json) and their merge; which flights are the worst cases.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::fly::{reason_key, FlightMetrics, FlightRecord, Status};

/// Which slice of the campaign a run flew: `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This slice.
    pub index: u64,
    /// Of this many.
    pub count: u64,
}

impl Shard {
    /// The whole campaign.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// `I/N`, with 0 ≤ I < N.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard {s}: expected I/N, e.g. 0/4"))?;
        let index: u64 = i
            .trim()
            .parse()
            .map_err(|_| format!("--shard {s}: I must be a whole number"))?;
        let count: u64 = n
            .trim()
            .parse()
            .map_err(|_| format!("--shard {s}: N must be a whole number"))?;
        if count == 0 || index >= count {
            return Err(format!("--shard {s}: needs 0 <= I < N"));
        }
        Ok(Self { index, count })
    }

    /// The scenarios k of this slice of `total`: \[I·total/N, (I+1)·total/N).
    pub fn range(self, total: u64) -> std::ops::Range<u64> {
        let at = |i: u64| ((u128::from(i) * u128::from(total)) / u128::from(self.count)) as u64;
        at(self.index)..at(self.index + 1)
    }
}

/// flights.json: what one run (a shard, the whole campaign or a merge) flew.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightsFile {
    /// The campaign's name.
    pub campaign: String,
    /// Its seed.
    pub seed: u64,
    /// Its scenario count.
    pub count: u64,
    /// The slice flown.
    pub shard: Shard,
    /// The campaign file's text (shards must share it; a merge rebuilds scenarios from it).
    pub campaign_file: String,
    /// One record per scenario of the slice, by k.
    pub flights: Vec<FlightRecord>,
}

/// Merges the shards' files: the same campaign, the same N, each slice once.
pub fn merge(mut shards: Vec<FlightsFile>) -> Result<FlightsFile, String> {
    let first = shards.first().ok_or("nothing to merge")?.clone();
    let n = first.shard.count;
    for s in &shards {
        if s.campaign_file != first.campaign_file {
            return Err(format!(
                "shard {}/{} is of another campaign file than shard {}/{} ({} seed {} vs {} \
                 seed {})",
                s.shard.index,
                s.shard.count,
                first.shard.index,
                first.shard.count,
                s.campaign,
                s.seed,
                first.campaign,
                first.seed
            ));
        }
        if s.shard.count != n {
            return Err(format!(
                "shards of different splits: {}/{} and {}/{}",
                s.shard.index, s.shard.count, first.shard.index, n
            ));
        }
        let expected = s.shard.range(s.count);
        let ks: Vec<u64> = s.flights.iter().map(|f| f.k).collect();
        if ks != expected.clone().collect::<Vec<_>>() {
            return Err(format!(
                "shard {}/{} does not hold exactly scenarios {}..{}",
                s.shard.index, n, expected.start, expected.end
            ));
        }
    }
    shards.sort_by_key(|s| s.shard.index);
    for (i, s) in shards.iter().enumerate() {
        if s.shard.index != i as u64 {
            let missing = (0..n)
                .filter(|j| !shards.iter().any(|s| s.shard.index == *j))
                .map(|j| j.to_string())
                .collect::<Vec<_>>();
            return Err(if s.shard.index < i as u64 {
                format!("shard {}/{n} given twice", s.shard.index)
            } else {
                format!("missing shard(s) {} of {n}", missing.join(", "))
            });
        }
    }
    if shards.len() as u64 != n {
        let missing: Vec<String> = (shards.len() as u64..n).map(|j| j.to_string()).collect();
        return Err(format!("missing shard(s) {} of {n}", missing.join(", ")));
    }
    let flights = shards.into_iter().flat_map(|s| s.flights).collect();
    Ok(FlightsFile {
        shard: Shard::WHOLE,
        flights,
        ..first
    })
}

/// Quantiles of a figure over the flights that measured it (nearest rank); null when none
/// did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Quantiles {
    /// Flights that measured it.
    pub n: usize,
    /// Smallest.
    pub min: Option<f64>,
    /// 1st percentile.
    pub p01: Option<f64>,
    /// 5th percentile.
    pub p05: Option<f64>,
    /// Median.
    pub p50: Option<f64>,
    /// 95th percentile.
    pub p95: Option<f64>,
    /// 99th percentile.
    pub p99: Option<f64>,
    /// Largest.
    pub max: Option<f64>,
}

/// The nearest-rank quantile `p` ∈ \[0, 1\] of sorted `v`.
fn rank(v: &[f64], p: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let i = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    Some(v[i])
}

impl Quantiles {
    /// Over `values` (any order).
    pub fn of(mut values: Vec<f64>) -> Self {
        values.sort_by(f64::total_cmp);
        Self {
            n: values.len(),
            min: values.first().copied(),
            p01: rank(&values, 0.01),
            p05: rank(&values, 0.05),
            p50: rank(&values, 0.5),
            p95: rank(&values, 0.95),
            p99: rank(&values, 0.99),
            max: values.last().copied(),
        }
    }
}

/// How a figure is read off a flight.
pub type Figure = fn(&FlightMetrics) -> Option<f64>;

/// The figures whose distributions results.json gives, with how each is read off a flight.
pub const FIGURES: [(&str, Figure); 5] = [
    ("min_clearance_m", |f| f.min_clearance_m),
    ("min_true_h_minus_delta_m2", |f| f.min_true_h_minus_delta_m2),
    ("clear_tracking_error_max_m", |f| {
        f.clear_tracking_error_max_m
    }),
    ("stall_s", |f| f.stall_s),
    ("filter_active_s", |f| f.filter_active_s),
];

/// One airframe's (or all airframes') results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// Scenarios.
    pub scenarios: usize,
    /// Flown to their end.
    pub flown: usize,
    /// Refused by scenario validation, not flown.
    pub refused: usize,
    /// The refusals by the key they name.
    pub refused_by_key: BTreeMap<String, usize>,
    /// Accepted by validation, refused by the firmware at set-up.
    pub firmware_refused: usize,
    /// Stopped early.
    pub errors: usize,
    /// Flights with a true sample inside an obstacle.
    pub collisions: usize,
    /// Flights that came inside √δ of an obstacle's centre.
    pub below_sqrt_delta: usize,
    /// Flights with a non-finite true state.
    pub non_finite: usize,
    /// Flights whose true h − δ went below 0.
    pub true_h_below_delta: usize,
    /// Of the flights below √δ, those whose true h stayed ≥ δ: inside the certified set all
    /// along, nearer than √δ only as the paper's Remark 4 allows a moving vehicle.
    pub below_sqrt_delta_with_true_h_at_least_delta: usize,
    /// Distributions over the flown flights, by figure.
    pub quantiles: BTreeMap<String, Quantiles>,
}

impl Group {
    fn of<'a>(flights: impl Iterator<Item = &'a FlightRecord> + Clone) -> Self {
        let mut refused_by_key = BTreeMap::new();
        for f in flights.clone().filter(|f| f.status == Status::Refused) {
            let key = f.reason.as_deref().map_or_else(String::new, reason_key);
            *refused_by_key.entry(key).or_insert(0) += 1;
        }
        let flown = flights.clone().filter_map(|f| f.flight).collect::<Vec<_>>();
        let count = |s: Status| flights.clone().filter(|f| f.status == s).count();
        Self {
            scenarios: flights.clone().count(),
            flown: count(Status::Flown),
            refused: count(Status::Refused),
            refused_by_key,
            firmware_refused: count(Status::FirmwareRefused),
            errors: count(Status::Error),
            collisions: flights.clone().filter(|f| f.collided()).count(),
            below_sqrt_delta: flights.clone().filter(|f| f.below_sqrt_delta()).count(),
            non_finite: flown.iter().filter(|f| f.non_finite).count(),
            true_h_below_delta: flown
                .iter()
                .filter(|f| f.min_true_h_minus_delta_m2.is_some_and(|h| h < 0.0))
                .count(),
            below_sqrt_delta_with_true_h_at_least_delta: flights
                .clone()
                .filter(|f| f.below_sqrt_delta())
                .filter_map(|f| f.flight)
                .filter(|f| f.min_true_h_minus_delta_m2.is_some_and(|h| h >= 0.0))
                .count(),
            quantiles: FIGURES
                .iter()
                .map(|(name, get)| {
                    (
                        name.to_string(),
                        Quantiles::of(flown.iter().filter_map(get).collect()),
                    )
                })
                .collect(),
        }
    }
}

/// results.json.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Results {
    /// The campaign's name.
    pub campaign: String,
    /// Its seed.
    pub seed: u64,
    /// Its scenario count.
    pub count: u64,
    /// Per airframe, by name.
    pub airframes: BTreeMap<String, Group>,
    /// Every airframe together.
    pub all: Group,
    /// The worst cases written to worst/ (by k), with why.
    pub worst: Vec<Worst>,
}

/// A worst case.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Worst {
    /// The scenario.
    pub k: u64,
    /// Its airframe.
    pub airframe: String,
    /// Why it is among the worst: `lowest-clearance`, `collision`, `below-sqrt-delta`,
    /// `non-finite`, `firmware-refused` or `error`.
    pub why: String,
    /// Its file in worst/.
    pub file: String,
}

/// Lowest-clearance flights kept per airframe.
pub const LOWEST_PER_AIRFRAME: usize = 3;
/// At most this many findings are written out (the counts are complete either way).
pub const MAX_FINDINGS_WRITTEN: usize = 50;

/// The worst cases of `flights`: every finding (up to [`MAX_FINDINGS_WRITTEN`]), and the
/// [`LOWEST_PER_AIRFRAME`] lowest true clearances of each airframe; each k once, by k.
pub fn worst_cases(flights: &[FlightRecord]) -> Vec<Worst> {
    let mut chosen: BTreeMap<u64, Worst> = BTreeMap::new();
    let mut add = |f: &FlightRecord, why: &str| {
        chosen.entry(f.k).or_insert_with(|| Worst {
            k: f.k,
            airframe: f.airframe.clone(),
            why: why.to_string(),
            file: format!("worst/{}-{}-{why}.toml", f.k, f.airframe),
        });
    };
    let mut findings = 0;
    for f in flights {
        let why = if f.flight.is_some_and(|m| m.non_finite) {
            "non-finite"
        } else if f.collided() {
            "collision"
        } else if f.status == Status::FirmwareRefused {
            "firmware-refused"
        } else if f.status == Status::Error {
            "error"
        } else if f.below_sqrt_delta() {
            "below-sqrt-delta"
        } else {
            continue;
        };
        if findings < MAX_FINDINGS_WRITTEN {
            add(f, why);
            findings += 1;
        }
    }
    let mut by_airframe: BTreeMap<&str, Vec<(f64, &FlightRecord)>> = BTreeMap::new();
    for f in flights {
        if let Some(c) = f.flight.and_then(|m| m.min_clearance_m) {
            by_airframe.entry(&f.airframe).or_default().push((c, f));
        }
    }
    for list in by_airframe.values_mut() {
        list.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.k.cmp(&b.1.k)));
        for (_, f) in list.iter().take(LOWEST_PER_AIRFRAME) {
            add(f, "lowest-clearance");
        }
    }
    chosen.into_values().collect()
}

/// The results of a whole campaign's flights (in k order).
pub fn results(file: &FlightsFile) -> Results {
    let flights = &file.flights;
    let mut names: Vec<&str> = flights.iter().map(|f| f.airframe.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    Results {
        campaign: file.campaign.clone(),
        seed: file.seed,
        count: file.count,
        airframes: names
            .into_iter()
            .map(|a| {
                (
                    a.to_string(),
                    Group::of(flights.iter().filter(move |f| f.airframe == a)),
                )
            })
            .collect(),
        all: Group::of(flights.iter()),
        worst: worst_cases(flights),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_scenario_once_in_order() {
        for (total, n) in [(40u64, 4u64), (10, 3), (3, 5), (10_000, 7)] {
            let mut all = Vec::new();
            for i in 0..n {
                all.extend(Shard { index: i, count: n }.range(total));
            }
            assert_eq!(all, (0..total).collect::<Vec<_>>(), "{total} in {n}");
        }
        assert_eq!(Shard::parse("3/4").unwrap(), Shard { index: 3, count: 4 });
        assert!(Shard::parse("4/4").unwrap_err().contains("0 <= I < N"));
        assert!(Shard::parse("x").unwrap_err().contains("I/N"));
    }

    #[test]
    fn nearest_rank_quantiles() {
        let q = Quantiles::of((1..=100).rev().map(f64::from).collect());
        assert_eq!(
            (q.min, q.p01, q.p05, q.p50, q.p95, q.p99, q.max),
            (
                Some(1.0),
                Some(1.0),
                Some(5.0),
                Some(50.0),
                Some(95.0),
                Some(99.0),
                Some(100.0)
            )
        );
        assert_eq!(Quantiles::of(vec![]).p50, None);
    }

    fn file(shard: Shard, ks: std::ops::Range<u64>) -> FlightsFile {
        FlightsFile {
            campaign: "t".into(),
            seed: 1,
            count: 10,
            shard,
            campaign_file: "text".into(),
            flights: ks
                .map(|k| FlightRecord {
                    k,
                    airframe: "point-mass".into(),
                    reference: "line".into(),
                    speed_m_s: 1.0,
                    obstacles: 1,
                    status: Status::Refused,
                    reason: Some("reference.omega_rad_s: too fast".into()),
                    flight: None,
                })
                .collect(),
        }
    }

    #[test]
    fn a_merge_refuses_missing_repeated_and_foreign_shards() {
        let s = |i| Shard { index: i, count: 3 };
        let parts: Vec<FlightsFile> = (0..3).map(|i| file(s(i), s(i).range(10))).collect();
        let merged = merge(vec![parts[2].clone(), parts[0].clone(), parts[1].clone()]).unwrap();
        assert_eq!(merged, file(Shard::WHOLE, 0..10));
        let e = merge(vec![parts[0].clone(), parts[2].clone()]).unwrap_err();
        assert!(e.contains("missing shard(s) 1 of 3"), "{e}");
        let e = merge(vec![parts[0].clone(), parts[0].clone(), parts[1].clone()]).unwrap_err();
        assert!(e.contains("given twice"), "{e}");
        let mut other = parts[1].clone();
        other.campaign_file = "other".into();
        let e = merge(vec![parts[0].clone(), other, parts[2].clone()]).unwrap_err();
        assert!(e.contains("another campaign file"), "{e}");
        let r = results(&merged);
        assert_eq!(r.all.refused, 10);
        assert_eq!(r.all.refused_by_key["reference.omega_rad_s"], 10);
    }
}
