//! The campaign file (`host-sim/campaigns/*.toml`, docs/campaign.md): which airframes, how
//! many flights, the seed, and a range for every randomized quantity. A range is `[lo, hi]`
//! (drawn uniformly) or one number (fixed). Every table refuses unknown keys, and every range
//! is checked against what scenario validation accepts (Theorem 1's bound on μ, 0 < δ < δ₁,
//! the obstacle table's capacity, the tilt the plant may start with), so a bad file is refused
//! before anything flies, with the key named.

use serde::Deserialize;

use crate::scenario::{locate, Airframe, MAX_OBSTACLES};

/// A randomized quantity: `[lo, hi]` or a fixed number.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Range {
    /// Always this value.
    Fixed(f64),
    /// Uniform on \[lo, hi\].
    Between([f64; 2]),
}

impl Range {
    /// (lo, hi).
    pub fn bounds(self) -> (f64, f64) {
        match self {
            Range::Fixed(x) => (x, x),
            Range::Between([lo, hi]) => (lo, hi),
        }
    }
}

/// The whole campaign file, as serde reads it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignFile {
    /// Short name: scenario k is named `<name>-<k>`; the default output is
    /// `out/campaign-<name>/`.
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// Number of scenarios.
    pub count: u64,
    /// The seed: scenario k depends only on (seed, k).
    pub seed: u64,
    /// Scenario k flies `airframes[k % len]`.
    pub airframes: Vec<String>,
    /// Simulated seconds per flight.
    pub duration_s: f64,
    /// The obstacles.
    pub obstacles: ObstacleRanges,
    /// The initial state.
    pub initial: InitialRanges,
    /// The reference.
    pub reference: ReferenceRanges,
    /// The tracking law.
    pub tracking: TrackingRanges,
    /// The barrier.
    pub barrier: BarrierRanges,
    /// Disturbances and model mismatch (quadrotors).
    pub plant: PlantRanges,
}

/// `[obstacles]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleRanges {
    /// How many (integer, inclusive).
    pub count: Range,
    /// Physical radius \[m\].
    pub radius_m: Range,
    /// The clearance √δ minus the radius \[m\] (> 0: the certified set excludes collisions).
    pub margin_m: Range,
    /// The working level √δ₁ minus the clearance √δ \[m\] (> 0: δ < δ₁).
    pub working_gap_m: Range,
    /// The probability that an obstacle is a vertical cylinder (a fence circle) rather than
    /// a sphere.
    pub cylinder_probability: f64,
    /// When the planned reference passes the obstacle, as a fraction of the flight.
    pub along_fraction: Range,
    /// How far from the planned path, sideways \[m\] (either side).
    pub lateral_offset_m: Range,
}

/// `[initial]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialRanges {
    /// Distance from the reference's start, in a random horizontal direction \[m\].
    pub offset_m: Range,
    /// Speed, in a random horizontal direction \[m/s\].
    pub speed_m_s: Range,
    /// Roll and pitch, each (quadrotors) \[deg\].
    pub tilt_deg: Range,
    /// Heading away from the reference's initial heading \[rad\].
    pub yaw_offset_rad: Range,
}

/// `[reference]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceRanges {
    /// Drawn with equal probability: `line`, `ellipse`, `helix` (quadrotors; an ellipse for
    /// the planar airframes) or `hold`.
    pub kinds: Vec<String>,
    /// Cruise speed along the path \[m/s\].
    pub speed_m_s: Range,
    /// Ellipse semi-axes and helix radius \[m\].
    pub radius_m: Range,
    /// Helix vertical rate, negative climbs \[m/s\].
    pub down_rate_m_s: Range,
    /// Hold: how far the held point is from the start \[m\].
    pub hold_distance_m: Range,
}

/// `[tracking]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingRanges {
    /// Second-order airframes: ω_n of k_p = ω_n², k_d = 2ζω_n \[rad/s\].
    pub natural_frequency_rad_s: Range,
    /// Second-order airframes: ζ.
    pub damping_ratio: Range,
    /// DFL quadrotor: each of the four real poles \[rad/s\].
    pub poles_rad_s: Range,
}

/// `[barrier]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BarrierRanges {
    /// Second-order airframes: μ as a fraction of Theorem 1's bound
    /// min{2/k_d, 2k_d/(k_p + k_d²)} (in (0, 1)).
    pub mu_fraction: Range,
    /// DFL quadrotor: τ of the real-root barrier (1 + τs)³, i.e. μ₂ = 3τ, μ₃ = 3τ²,
    /// μ₄ = τ³ (the paper's q enters through these) \[s\].
    pub time_constant_s: Range,
    /// The smooth junction's band b \[m²\].
    pub blend_band_m2: Range,
}

/// `[plant]`: what the controller does not know (quadrotors).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantRanges {
    /// Constant horizontal wind speed, random direction \[m/s\].
    pub wind_m_s: Range,
    /// Linear drag \[N·s/m\] (wind acts through it).
    pub linear_drag_n_s_m: Range,
    /// Motor time constant \[s\].
    pub motor_time_constant_s: Range,
    /// The plant's mass over the controller's model mass.
    pub mass_scale: Range,
    /// The plant's inertia over the controller's model inertia.
    pub inertia_scale: Range,
}

/// A validated campaign: the file, its airframes, and the text it was read from (kept so
/// that shards can be checked to be the same campaign, and a merge can rebuild scenarios).
#[derive(Debug, Clone)]
pub struct Campaign {
    /// The file as read.
    pub file: CampaignFile,
    /// The airframes, in file order.
    pub airframes: Vec<Airframe>,
    /// The file's text.
    pub source: String,
}

/// A refused campaign file: the file, the line, the key and why (the scenario loader's error,
/// shown the same way).
pub use crate::scenario::ScenarioError as CampaignError;

/// The most scenarios one campaign file may ask for.
pub const MAX_COUNT: u64 = 100_000_000;

/// The reference kinds a campaign may draw.
pub const REFERENCE_KINDS: [&str; 4] = ["line", "ellipse", "helix", "hold"];

type Checked = Result<(), (String, String)>;

fn err(path: &str, message: impl Into<String>) -> Checked {
    Err((path.to_string(), message.into()))
}

/// `r` is finite, lo ≤ hi, and within \[min, max\] (open at an end when `open`).
fn check_range(path: &str, r: Range, min: f64, max: f64, open_min: bool) -> Checked {
    let (lo, hi) = r.bounds();
    if !lo.is_finite() || !hi.is_finite() {
        return err(path, "must be finite");
    }
    if lo > hi {
        return err(path, format!("[lo, hi] needs lo <= hi (got [{lo}, {hi}])"));
    }
    let below = if open_min { lo <= min } else { lo < min };
    if below || hi > max {
        let bracket = if open_min { "(" } else { "[" };
        return err(
            path,
            format!("must lie in {bracket}{min}, {max}] (got [{lo}, {hi}])"),
        );
    }
    Ok(())
}

impl Campaign {
    /// Reads and validates a campaign file.
    pub fn load(path: &std::path::Path) -> Result<Self, CampaignError> {
        let (file, source) = crate::scenario::read_source(path)?;
        Self::from_toml(&source, &file)
    }

    /// Parses and validates campaign text; `file` names it in errors.
    pub fn from_toml(source: &str, file: &str) -> Result<Self, CampaignError> {
        let raw: CampaignFile = toml::from_str(source).map_err(|e| {
            let offset = e.span().map(|s| s.start);
            let line = offset.map(|o| locate::line_of_offset(source, o));
            let path = offset
                .and_then(|o| locate::path_at_offset(source, o))
                .unwrap_or_default();
            CampaignError {
                file: file.to_string(),
                line,
                path,
                message: e.message().trim().to_string(),
            }
        })?;
        let airframes = Self::check(&raw).map_err(|(path, message)| CampaignError {
            file: file.to_string(),
            line: locate::line_of_path(source, &path),
            path,
            message,
        })?;
        Ok(Self {
            file: raw,
            airframes,
            source: source.to_string(),
        })
    }

    fn check(f: &CampaignFile) -> Result<Vec<Airframe>, (String, String)> {
        if f.name.is_empty()
            || !f
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            err("name", "must be non-empty letters, digits, '-' or '_'")?;
        }
        if f.count == 0 || f.count > MAX_COUNT {
            err("count", format!("must be in 1..={MAX_COUNT}"))?;
        }
        if f.airframes.is_empty() {
            err("airframes", "name at least one airframe")?;
        }
        let mut airframes = Vec::new();
        for (i, a) in f.airframes.iter().enumerate() {
            match Airframe::parse(a) {
                Some(a) => airframes.push(a),
                None => err(
                    &format!("airframes[{i}]"),
                    format!(
                        "unknown airframe {a:?}; expected point-mass, unicycle, \
                         quadrotor-hierarchical or quadrotor-dfl"
                    ),
                )?,
            }
        }
        if !(f.duration_s.is_finite() && f.duration_s >= 2.0 && f.duration_s <= 3600.0) {
            err("duration_s", "must be in [2, 3600] s")?;
        }
        let o = &f.obstacles;
        check_range("obstacles.count", o.count, 0.0, MAX_OBSTACLES as f64, false)?;
        let (lo, hi) = o.count.bounds();
        if lo.fract() != 0.0 || hi.fract() != 0.0 {
            err("obstacles.count", "must be whole numbers")?;
        }
        check_range("obstacles.radius_m", o.radius_m, 0.0, 10.0, true)?;
        check_range("obstacles.margin_m", o.margin_m, 0.0, 10.0, true)?;
        check_range("obstacles.working_gap_m", o.working_gap_m, 0.0, 10.0, true)?;
        if !(0.0..=1.0).contains(&o.cylinder_probability) {
            err("obstacles.cylinder_probability", "must be in [0, 1]")?;
        }
        check_range(
            "obstacles.along_fraction",
            o.along_fraction,
            0.0,
            1.0,
            false,
        )?;
        check_range(
            "obstacles.lateral_offset_m",
            o.lateral_offset_m,
            0.0,
            100.0,
            false,
        )?;
        let i = &f.initial;
        check_range("initial.offset_m", i.offset_m, 0.0, 100.0, false)?;
        check_range("initial.speed_m_s", i.speed_m_s, 0.0, 20.0, false)?;
        check_range("initial.tilt_deg", i.tilt_deg, 0.0, 45.0, false)?;
        check_range(
            "initial.yaw_offset_rad",
            i.yaw_offset_rad,
            -std::f64::consts::PI,
            std::f64::consts::PI,
            false,
        )?;
        let r = &f.reference;
        if r.kinds.is_empty() {
            err("reference.kinds", "name at least one kind")?;
        }
        for (n, k) in r.kinds.iter().enumerate() {
            if !REFERENCE_KINDS.contains(&k.as_str()) {
                err(
                    &format!("reference.kinds[{n}]"),
                    format!("unknown kind {k:?}; expected line, ellipse, helix or hold"),
                )?;
            }
        }
        check_range("reference.speed_m_s", r.speed_m_s, 0.0, 20.0, true)?;
        check_range("reference.radius_m", r.radius_m, 0.0, 100.0, true)?;
        check_range("reference.down_rate_m_s", r.down_rate_m_s, -5.0, 5.0, false)?;
        check_range(
            "reference.hold_distance_m",
            r.hold_distance_m,
            0.0,
            100.0,
            false,
        )?;
        let t = &f.tracking;
        check_range(
            "tracking.natural_frequency_rad_s",
            t.natural_frequency_rad_s,
            0.0,
            50.0,
            true,
        )?;
        check_range("tracking.damping_ratio", t.damping_ratio, 0.0, 5.0, true)?;
        check_range("tracking.poles_rad_s", t.poles_rad_s, 0.0, 20.0, true)?;
        let b = &f.barrier;
        // Theorem 1 needs μ strictly below its bound: the fraction stays inside (0, 1).
        check_range("barrier.mu_fraction", b.mu_fraction, 0.0, 0.99, true)?;
        check_range("barrier.time_constant_s", b.time_constant_s, 0.0, 5.0, true)?;
        check_range("barrier.blend_band_m2", b.blend_band_m2, 0.0, 10.0, false)?;
        let p = &f.plant;
        check_range("plant.wind_m_s", p.wind_m_s, 0.0, 30.0, false)?;
        check_range(
            "plant.linear_drag_n_s_m",
            p.linear_drag_n_s_m,
            0.0,
            10.0,
            false,
        )?;
        if p.wind_m_s.bounds().1 > 0.0 && p.linear_drag_n_s_m.bounds().0 <= 0.0 {
            err(
                "plant.linear_drag_n_s_m",
                "wind acts only through the drag: with plant.wind_m_s above 0 the drag must \
                 be above 0",
            )?;
        }
        check_range(
            "plant.motor_time_constant_s",
            p.motor_time_constant_s,
            0.0,
            0.1,
            false,
        )?;
        check_range("plant.mass_scale", p.mass_scale, 0.5, 2.0, false)?;
        check_range("plant.inertia_scale", p.inertia_scale, 0.5, 2.0, false)?;
        Ok(airframes)
    }

    /// The airframe scenario k flies.
    pub fn airframe(&self, k: u64) -> Airframe {
        self.airframes[(k % self.airframes.len() as u64) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMOKE: &str = include_str!("../../campaigns/smoke.toml");

    #[test]
    fn the_bundled_campaigns_are_accepted() {
        let c = Campaign::from_toml(SMOKE, "smoke.toml").unwrap();
        assert_eq!(c.file.count, 40);
        assert_eq!(c.airframes.len(), 4);
        let big = include_str!("../../campaigns/safety-10k.toml");
        assert_eq!(
            Campaign::from_toml(big, "safety-10k.toml")
                .unwrap()
                .file
                .count,
            10_000
        );
    }

    #[test]
    fn a_bad_range_is_refused_naming_its_key_and_line() {
        let bad = SMOKE.replace("mu_fraction = [0.2, 0.9]", "mu_fraction = [0.2, 1.5]");
        assert_ne!(bad, SMOKE, "the smoke campaign's mu_fraction line changed");
        let e = Campaign::from_toml(&bad, "c.toml").unwrap_err();
        assert_eq!(e.path, "barrier.mu_fraction");
        assert!(e.message.contains("(0, 0.99]"), "{e}");
        assert!(e.line.is_some());
        let typo = SMOKE.replace("[plant]", "[plant]\nwnid_m_s = 3");
        let e = Campaign::from_toml(&typo, "c.toml").unwrap_err();
        assert!(e.message.contains("unknown field"), "{e}");
        let wrong = SMOKE.replace("\"unicycle\"", "\"bicycle\"");
        let e = Campaign::from_toml(&wrong, "c.toml").unwrap_err();
        assert_eq!(e.path, "airframes[1]");
    }
}
