//! Scenarios: TOML files that say what flies, along which reference, past which obstacles,
//! with which parameters (`host-sim/scenarios/*.toml`; the format is in docs/scenarios.md).
//!
//! Loading checks everything before anything runs: the TOML syntax, the schema (unknown keys
//! are refused), the keys the airframe needs, and every parameter through the same validation
//! the firmware's core applies. A refused file gives one [`ScenarioError`] naming the file, the
//! line, the field's dotted path and the rule it breaks, e.g.
//! `example4.toml:31: obstacles[1].radius_m: must be > 0 (got -0.5)`.

pub mod catch_up;
pub mod locate;
pub mod safety;
pub mod schema;

use std::fmt;
use std::path::Path;

use cbfly_core::barrier::{Obstacle, ObstacleTable, ParamError};
use cbfly_core::reference::ellipse::Ellipse;
use cbfly_core::reference::helix::Helix;
use cbfly_core::reference::hold::Hold;
use cbfly_core::reference::line::Line;
use cbfly_core::reference::yaw::YawMode;
use cbfly_core::reference::{Reference, ReferenceSample};
use nalgebra::Vector3;

pub use schema::ScenarioFile;

/// The fastest control rate a scenario may ask for \[Hz\].
pub const MAX_CONTROL_RATE_HZ: f64 = 100_000.0;

/// Capacity of the obstacle table (the firmware's, too).
pub const MAX_OBSTACLES: usize = 32;

/// A scenario (or campaign) file that was refused.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The file (or `<string>`).
    pub file: String,
    /// 1-based line of the field, when it could be located.
    pub line: Option<usize>,
    /// Dotted path of the field, e.g. `obstacles[1].radius_m`.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if !self.path.is_empty() {
            write!(f, ": {}", self.path)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ScenarioError {}

/// A file's name as errors show it, and its text; an unreadable file is an error naming it.
pub fn read_source(path: &Path) -> Result<(String, String), ScenarioError> {
    let file = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(source) => Ok((file, source)),
        Err(e) => Err(ScenarioError {
            file,
            line: None,
            path: String::new(),
            message: format!("cannot read: {e}"),
        }),
    }
}

/// A field-level error before the line is known: the dotted path and the message.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Dotted path, e.g. `barrier.delta_m2`.
    pub path: String,
    /// What is wrong.
    pub message: String,
}

impl FieldError {
    /// An error at `path`.
    pub fn new(path: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            path: path.into(),
            message: message.into(),
        }
    }

    /// A core parameter error inside the table `section`; the core's field name is mapped
    /// through `rename` (core name → scenario key) and appended to the section.
    pub fn from_param(section: &str, e: ParamError, rename: &[(&str, &str)]) -> Self {
        let field = e.field();
        let key = rename
            .iter()
            .find(|(core, _)| *core == field)
            .map_or(field, |(_, key)| key);
        let path = if section.is_empty() {
            key.to_string()
        } else {
            format!("{section}.{key}")
        };
        // The core's message starts with its own field name; drop it for the mapped path.
        let text = e.to_string();
        let message = text
            .strip_prefix(field)
            .and_then(|m| m.strip_prefix(": "))
            .unwrap_or(&text)
            .to_string();
        Self { path, message }
    }

    /// The same message at another path.
    pub fn with_path(mut self, path: String) -> Self {
        self.path = path;
        self
    }

    /// "required for this airframe / kind".
    pub fn missing(path: impl Into<String>, context: &str) -> Self {
        Self::new(path, format!("required {context}"))
    }
}

/// The airframes (docs/scenarios.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Airframe {
    /// Double integrator, PD + filter r = 2 (Example 1).
    PointMass,
    /// Unicycle, DFL to double integrators + r = 2 (Example 2).
    Unicycle,
    /// Quadrotor, outer r = 2 filter + geometric attitude loop (Example 3).
    QuadrotorHierarchical,
    /// Quadrotor, 4th-order tracking + r = 4 barrier (20) + DFL (Example 4).
    QuadrotorDfl,
}

impl Airframe {
    /// The scenario file's name for it.
    pub fn name(self) -> &'static str {
        match self {
            Airframe::PointMass => "point-mass",
            Airframe::Unicycle => "unicycle",
            Airframe::QuadrotorHierarchical => "quadrotor-hierarchical",
            Airframe::QuadrotorDfl => "quadrotor-dfl",
        }
    }

    /// The airframe of a scenario file's name.
    pub fn parse(s: &str) -> Option<Self> {
        [
            Airframe::PointMass,
            Airframe::Unicycle,
            Airframe::QuadrotorHierarchical,
            Airframe::QuadrotorDfl,
        ]
        .into_iter()
        .find(|a| a.name() == s)
    }

    /// True for the two quadrotor airframes.
    pub fn is_quadrotor(self) -> bool {
        matches!(
            self,
            Airframe::QuadrotorHierarchical | Airframe::QuadrotorDfl
        )
    }
}

/// The reference of a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ScenarioReference {
    /// An ellipse.
    Ellipse(Ellipse<f64>),
    /// A helix.
    Helix(Helix<f64>),
    /// A fixed point.
    Hold(Hold<f64>),
    /// A straight line.
    Line(Line<f64>),
}

impl Reference<f64> for ScenarioReference {
    fn sample(&self, t_s: f64) -> ReferenceSample<f64> {
        match self {
            ScenarioReference::Ellipse(r) => r.sample(t_s),
            ScenarioReference::Helix(r) => r.sample(t_s),
            ScenarioReference::Hold(r) => r.sample(t_s),
            ScenarioReference::Line(r) => r.sample(t_s),
        }
    }
}

impl ScenarioReference {
    /// The largest speed along the reference \[m/s\] (0 for a hold).
    pub fn max_speed_m_s(&self) -> f64 {
        match self {
            ScenarioReference::Ellipse(e) => e.max_speed_m_s(),
            ScenarioReference::Helix(h) => h.max_speed_m_s(),
            ScenarioReference::Line(l) => l.max_speed_m_s(),
            ScenarioReference::Hold(_) => 0.0,
        }
    }

    /// The largest acceleration along the reference \[m/s²\] (0 for a hold).
    pub fn max_accel_m_s2(&self) -> f64 {
        match self {
            ScenarioReference::Ellipse(e) => e.max_accel_m_s2(),
            ScenarioReference::Helix(h) => h.max_accel_m_s2(),
            ScenarioReference::Line(l) => l.max_accel_m_s2(),
            ScenarioReference::Hold(_) => 0.0,
        }
    }

    /// The scenario key that sets the reference's speed (for messages).
    pub fn speed_key(&self) -> &'static str {
        match self {
            ScenarioReference::Line(_) => "reference.velocity_ned_m_s",
            _ => "reference.omega_rad_s",
        }
    }
}

/// An obstacle with its physical radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenarioObstacle {
    /// The barrier's obstacle (centre, shape, δ, δ₁).
    pub obstacle: Obstacle<f64>,
    /// Physical radius: a sample closer than this is a collision \[m\].
    pub radius_m: f64,
}

/// What loading does with a configuration the certification refuses (docs/math.md §18).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Certification {
    /// Refuse it (every user-facing path).
    Refuse,
    /// Keep it and record the refusal (evaluation only).
    Report,
}

/// A validated scenario: the file as read plus the objects every airframe shares.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file as read.
    pub file: ScenarioFile,
    /// The airframe.
    pub airframe: Airframe,
    /// Control period \[s\].
    pub dt_s: f64,
    /// Number of control ticks.
    pub ticks: usize,
    /// Ticks per trajectory.csv row.
    pub csv_every: usize,
    /// The reference.
    pub reference: ScenarioReference,
    /// The obstacles, in file order.
    pub obstacles: Vec<ScenarioObstacle>,
    /// The obstacle table the controller sees.
    pub table: ObstacleTable<f64, MAX_OBSTACLES>,
    /// Warnings (e.g. the spacing condition (16) in its corrected form).
    pub warnings: Vec<String>,
    /// The envelope, the braking term, the governor and the certified approach speed.
    pub safety: safety::Safety,
}

impl Scenario {
    /// The obstacle sensor's range \[m\] (∞ when unlimited).
    pub fn sensor_range_m(&self) -> f64 {
        self.file.sensor.range_m.unwrap_or(f64::INFINITY)
    }

    /// Reads and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let (file, source) = read_source(path)?;
        Self::from_toml(&source, &file)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml(source: &str, file: &str) -> Result<Self, ScenarioError> {
        Self::from_toml_with(source, file, Certification::Refuse)
    }

    /// As [`from_toml`](Self::from_toml); with [`Certification::Report`] a configuration the
    /// certification refuses is kept, with the refusal in `safety.refusal` (for measuring
    /// what an uncertified configuration does: the speed sweep's baselines).
    pub fn from_toml_with(
        source: &str,
        file: &str,
        certification: Certification,
    ) -> Result<Self, ScenarioError> {
        let raw: ScenarioFile = toml::from_str(source).map_err(|e| {
            let offset = e.span().map(|s| s.start);
            let line = offset.map(|o| locate::line_of_offset(source, o));
            // A document that does not parse has no tree: read the key off the line.
            let path = offset
                .and_then(|o| locate::path_at_offset(source, o))
                .or_else(|| line.and_then(|l| locate::key_on_line(source, l)))
                .unwrap_or_default();
            // serde names the key in "missing field `x`" / "unknown field `x`" messages.
            let message = e.message().trim().to_string();
            let named =
                message.starts_with("missing field") || message.starts_with("unknown field");
            let key = if named { backticked(&message) } else { None };
            let path = match (path.is_empty(), key) {
                (true, Some(key)) => key,
                (false, Some(key)) if message.starts_with("missing field") => {
                    format!("{path}.{key}")
                }
                (false, Some(key)) if message.starts_with("unknown field") => {
                    // The span covers the unknown key itself, whose path is already `path`.
                    if path.ends_with(&key) {
                        path
                    } else {
                        format!("{path}.{key}")
                    }
                }
                _ => path,
            };
            ScenarioError {
                file: file.to_string(),
                line,
                path,
                message,
            }
        })?;
        Self::validate(raw, certification).map_err(|e| ScenarioError {
            file: file.to_string(),
            line: locate::line_of_path(source, &e.path),
            path: e.path,
            message: e.message,
        })
    }

    fn validate(file: ScenarioFile, certification: Certification) -> Result<Self, FieldError> {
        let airframe = Airframe::parse(&file.airframe).ok_or_else(|| {
            FieldError::new(
                "airframe",
                format!(
                    "unknown airframe {:?}; expected point-mass, unicycle, \
                     quadrotor-hierarchical or quadrotor-dfl",
                    file.airframe
                ),
            )
        })?;
        let run = &file.run;
        positive_finite("run.duration_s", run.duration_s)?;
        if let Some(r) = file.sensor.range_m {
            positive_finite("sensor.range_m", r)?;
        }
        positive_finite("run.control_rate_hz", run.control_rate_hz)?;
        positive_finite("run.csv_rate_hz", run.csv_rate_hz)?;
        if run.physics_substeps == 0 || run.physics_substeps > 1000 {
            return Err(FieldError::new(
                "run.physics_substeps",
                "must be in 1..=1000",
            ));
        }
        if run.control_rate_hz > MAX_CONTROL_RATE_HZ {
            return Err(FieldError::new(
                "run.control_rate_hz",
                format!(
                    "at most {MAX_CONTROL_RATE_HZ} Hz (got {})",
                    run.control_rate_hz
                ),
            ));
        }
        let dt_s = 1.0 / run.control_rate_hz;
        let ticks_f = (run.duration_s / dt_s).round();
        if ticks_f > 1e9 {
            return Err(FieldError::new(
                "run.duration_s",
                format!(
                    "duration_s x control_rate_hz = {ticks_f:e} control ticks; at most 1e9 are run"
                ),
            ));
        }
        if run.csv_rate_hz > run.control_rate_hz {
            return Err(FieldError::new(
                "run.csv_rate_hz",
                "must not exceed run.control_rate_hz",
            ));
        }
        let csv_every = (run.control_rate_hz / run.csv_rate_hz).round().max(1.0) as usize;
        let reference = build_reference(&file.reference)?;
        let (obstacles, table, warnings) = build_obstacles(&file)?;
        if !(file.evaluation.settle_s >= 0.0) || !file.evaluation.settle_s.is_finite() {
            return Err(FieldError::new(
                "evaluation.settle_s",
                "must be a finite number >= 0",
            ));
        }
        for (i, x) in file.initial.pos_ned_m.iter().enumerate() {
            finite(&format!("initial.pos_ned_m[{i}]"), *x)?;
        }
        for (i, x) in file.initial.vel_ned_m_s.iter().enumerate() {
            finite(&format!("initial.vel_ned_m_s[{i}]"), *x)?;
        }
        finite("initial.yaw_rad", file.initial.yaw_rad)?;
        for (key, angle_rad) in [
            ("initial.roll_rad", file.initial.roll_rad),
            ("initial.pitch_rad", file.initial.pitch_rad),
        ] {
            initial_tilt_angle(key, angle_rad, airframe)?;
        }
        if let Some(v) = &file.vehicle {
            plant_scale("vehicle.plant_mass_scale", v.plant_mass_scale)?;
            plant_scale("vehicle.plant_inertia_scale", v.plant_inertia_scale)?;
        }
        let safety = safety::prepare(&file, airframe, &reference)?;
        check_spacing(&table, file.barrier.blend_band_m2.max(0.0), &safety)?;
        let mut scenario = Self {
            airframe,
            dt_s,
            ticks: ticks_f as usize,
            csv_every,
            reference,
            obstacles,
            table,
            warnings,
            file,
            safety,
        };
        // The airframe's own sections: build its controller and plant once, here, so that a
        // bad parameter is refused before the run; and certify its filter.
        let certificate = crate::closed_loop::validate(&scenario)?;
        scenario.safety =
            match safety::finish(scenario.safety.clone(), certificate, &scenario.reference) {
                Ok(s) => s,
                Err(e) if certification == Certification::Report => {
                    let mut s = scenario.safety.clone();
                    s.certificate = certificate;
                    s.refusal = Some(format!("{}: {}", e.path, e.message));
                    s
                }
                Err(e) => return Err(e),
            };
        match catch_up::check(&scenario) {
            Err(e) if certification == Certification::Report => {
                let refusal = format!("{}: {}", e.path, e.message);
                scenario.safety.refusal.get_or_insert(refusal);
            }
            other => other?,
        }
        Ok(scenario)
    }

    /// The scenario's name.
    pub fn name(&self) -> &str {
        &self.file.name
    }

    /// The obstacles as the controller's slice.
    pub fn obstacle_slice(&self) -> &[Obstacle<f64>] {
        self.table.as_slice()
    }
}

/// The paper's guarantee for several obstacles (Sect. III-C) holds where one barrier acts at
/// a time: the filter's basins must be apart, the spacing (16) in its disjoint form
/// ([`ObstacleTable::spacing_violations`]). The nearest-obstacle rule (the paper's) switches
/// its one barrier wherever two basins overlap, and a campaign found vehicles driven into an
/// obstacle there (docs/campaign.md), so overlapping basins are refused under it; the
/// most-constraining rule keeps two barriers at once (docs/math.md §18.5) and is refused only
/// where three basins overlap pairwise.
fn check_spacing(
    table: &ObstacleTable<f64, MAX_OBSTACLES>,
    blend_band_m2: f64,
    safety: &safety::Safety,
) -> Result<(), FieldError> {
    use cbfly_core::barrier::ActiveRule;
    let pairs: Vec<_> = table.spacing_violations(blend_band_m2).collect();
    let apart = |w: &cbfly_core::barrier::SpacingWarning<f64>| {
        format!(
            "obstacles[{}] and obstacles[{}]: their basins overlap ({:.3} m apart, the spacing \
             (16) in its disjoint form needs more than sqrt(delta1_i + b) + sqrt(delta1_j + b) = \
             {:.3} m)",
            w.first,
            w.second,
            w.distance_sq_m2.sqrt(),
            w.required_m2.sqrt()
        )
    };
    match safety.options.active_rule {
        ActiveRule::Nearest => match pairs.first() {
            None => Ok(()),
            Some(w) => Err(FieldError::new(
                format!("obstacles[{}].center_ned_m", w.second),
                format!(
                    "{}: with the nearest-obstacle rule the paper's guarantee needs disjoint \
                     basins (Sect. III-C); space them, or use barrier.active = \
                     \"most-constraining\"",
                    apart(w)
                ),
            )),
        },
        ActiveRule::MostConstraining => {
            let overlap = |i: usize, j: usize| {
                pairs
                    .iter()
                    .any(|w| (w.first, w.second) == (i.min(j), i.max(j)))
            };
            for w in &pairs {
                for k in (w.second + 1)..table.len() {
                    if overlap(w.first, k) && overlap(w.second, k) {
                        return Err(FieldError::new(
                            format!("obstacles[{k}].center_ned_m"),
                            format!(
                                "obstacles[{}], obstacles[{}] and obstacles[{k}]: their \
                                 basins overlap pairwise, and the most-constraining rule keeps \
                                 at most two barriers at once (docs/math.md §18.5); space them",
                                w.first, w.second
                            ),
                        ));
                    }
                }
            }
            Ok(())
        }
    }
}

fn backticked(message: &str) -> Option<String> {
    let start = message.find('`')? + 1;
    let len = message[start..].find('`')?;
    Some(message[start..start + len].to_string())
}

/// `x` must be finite.
pub fn finite(path: &str, x: f64) -> Result<f64, FieldError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(FieldError::new(path, "must be a finite number"))
    }
}

/// The largest initial roll or pitch a quadrotor may start at \[deg\] (exclusive).
pub const MAX_INITIAL_TILT_DEG: f64 = 60.0;

/// The range of `[vehicle] plant_mass_scale` and `plant_inertia_scale` (inclusive).
pub const PLANT_SCALE_RANGE: (f64, f64) = (0.5, 2.0);

/// `initial.roll_rad` / `initial.pitch_rad`: finite; for the quadrotors below
/// [`MAX_INITIAL_TILT_DEG`] in magnitude; for the other airframes (which have no attitude) 0.
fn initial_tilt_angle(path: &str, angle_rad: f64, airframe: Airframe) -> Result<(), FieldError> {
    finite(path, angle_rad)?;
    if !airframe.is_quadrotor() {
        if angle_rad != 0.0 {
            return Err(FieldError::new(
                path,
                format!(
                    "only the quadrotor airframes have an attitude (airframe {}; got {angle_rad})",
                    airframe.name()
                ),
            ));
        }
        return Ok(());
    }
    let limit_rad = MAX_INITIAL_TILT_DEG.to_radians();
    if angle_rad.abs() >= limit_rad {
        return Err(FieldError::new(
            path,
            format!(
                "must be within (-{MAX_INITIAL_TILT_DEG}, {MAX_INITIAL_TILT_DEG}) deg, i.e. \
                 |angle| < {limit_rad:.4} rad (got {angle_rad})"
            ),
        ));
    }
    Ok(())
}

/// A plant/model mismatch scale: finite and within [`PLANT_SCALE_RANGE`].
fn plant_scale(path: &str, x: f64) -> Result<f64, FieldError> {
    let (lo, hi) = PLANT_SCALE_RANGE;
    if x.is_finite() && (lo..=hi).contains(&x) {
        Ok(x)
    } else {
        Err(FieldError::new(
            path,
            format!("must be a finite number in [{lo}, {hi}] (got {x})"),
        ))
    }
}

/// `x` must be finite and > 0.
pub fn positive_finite(path: &str, x: f64) -> Result<f64, FieldError> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(FieldError::new(
            path,
            format!("must be a finite number > 0 (got {x})"),
        ))
    }
}

/// A required option.
pub fn required<T: Copy>(value: Option<T>, path: &str, context: &str) -> Result<T, FieldError> {
    value.ok_or_else(|| FieldError::missing(path, context))
}

fn vec3(v: [f64; 3]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

fn build_reference(r: &schema::ReferenceSection) -> Result<ScenarioReference, FieldError> {
    let context = format!("for reference kind {:?}", r.kind);
    let yaw = match r.yaw.as_str() {
        "fixed" => YawMode::Fixed(r.yaw_rad),
        "tangent" => YawMode::Tangent {
            offset_rad: r.yaw_rad,
        },
        other => {
            return Err(FieldError::new(
                "reference.yaw",
                format!("unknown yaw mode {other:?}; expected \"fixed\" or \"tangent\""),
            ))
        }
    };
    let center = vec3(required(
        r.center_ned_m,
        "reference.center_ned_m",
        &context,
    )?);
    let rename = [
        ("center_ned_m", "center_ned_m"),
        ("a_m", "semi_axis_north_m"),
        ("b_m", "semi_axis_east_m"),
        ("pos_ned_m", "center_ned_m"),
    ];
    match r.kind.as_str() {
        "ellipse" => Ellipse::new(
            center,
            required(r.semi_axis_north_m, "reference.semi_axis_north_m", &context)?,
            required(r.semi_axis_east_m, "reference.semi_axis_east_m", &context)?,
            required(r.omega_rad_s, "reference.omega_rad_s", &context)?,
            r.phase_rad,
            yaw,
        )
        .map(ScenarioReference::Ellipse)
        .map_err(|e| FieldError::from_param("reference", e, &rename)),
        "helix" => Helix::new(
            center,
            required(r.radius_m, "reference.radius_m", &context)?,
            required(r.omega_rad_s, "reference.omega_rad_s", &context)?,
            r.phase_rad,
            required(r.down_rate_m_s, "reference.down_rate_m_s", &context)?,
            yaw,
        )
        .map(ScenarioReference::Helix)
        .map_err(|e| FieldError::from_param("reference", e, &rename)),
        "hold" => Hold::new(center, r.yaw_rad)
            .map(ScenarioReference::Hold)
            .map_err(|e| FieldError::from_param("reference", e, &rename)),
        "line" => Line::new(
            center,
            vec3(required(
                r.velocity_ned_m_s,
                "reference.velocity_ned_m_s",
                &context,
            )?),
            r.ramp_s.unwrap_or(0.0),
            yaw,
        )
        .map(ScenarioReference::Line)
        .map_err(|e| {
            FieldError::from_param(
                "reference",
                e,
                &[("start_ned_m", "center_ned_m"), ("ramp_s", "ramp_s")],
            )
        }),
        other => Err(FieldError::new(
            "reference.kind",
            format!(
                "unknown reference {other:?}; expected \"ellipse\", \"helix\", \"line\" or \"hold\""
            ),
        )),
    }
}

type Obstacles = (
    Vec<ScenarioObstacle>,
    ObstacleTable<f64, MAX_OBSTACLES>,
    Vec<String>,
);

fn build_obstacles(file: &ScenarioFile) -> Result<Obstacles, FieldError> {
    let mut list = Vec::new();
    let mut table = ObstacleTable::new();
    if file.obstacles.len() > MAX_OBSTACLES {
        return Err(FieldError::new(
            format!("obstacles[{MAX_OBSTACLES}]"),
            format!("at most {MAX_OBSTACLES} obstacles"),
        ));
    }
    for (i, o) in file.obstacles.iter().enumerate() {
        let at = format!("obstacles[{i}]");
        let delta = match o.delta_m2 {
            Some(d) => d,
            None => required(
                file.barrier.delta_m2,
                &format!("{at}.delta_m2"),
                "(here or as barrier.delta_m2)",
            )?,
        };
        let delta1 = match o.delta1_m2 {
            Some(d) => d,
            None => required(
                file.barrier.delta1_m2,
                &format!("{at}.delta1_m2"),
                "(here or as barrier.delta1_m2)",
            )?,
        };
        // Name the key the value came from: the obstacle's own, or the barrier default.
        let delta_at = if o.delta_m2.is_some() {
            at.clone()
        } else {
            "barrier".into()
        };
        let delta1_at = if o.delta1_m2.is_some() {
            at.clone()
        } else {
            "barrier".into()
        };
        let center = vec3(o.center_ned_m);
        let obstacle = match o.kind.as_str() {
            "sphere" => Obstacle::sphere(center, delta, delta1),
            "cylinder" => Obstacle::vertical_cylinder(center, delta, delta1),
            other => {
                return Err(FieldError::new(
                    format!("{at}.kind"),
                    format!("unknown obstacle kind {other:?}; expected \"sphere\" or \"cylinder\""),
                ))
            }
        }
        .map_err(|e| match e.field() {
            "delta1_m2" => FieldError::from_param(&delta1_at, e, &[]),
            "delta_m2" => FieldError::from_param(&delta_at, e, &[]),
            _ => FieldError::from_param(&at, e, &[]),
        })?;
        positive_finite(&format!("{at}.radius_m"), o.radius_m)?;
        if !(o.radius_m < obstacle.clearance_m()) {
            return Err(FieldError::new(
                format!("{at}.radius_m"),
                format!(
                    "must be below the clearance sqrt(delta_m2) = {:.4} m (got {}): otherwise the \
                     certified set h >= delta allows a collision",
                    obstacle.clearance_m(),
                    o.radius_m
                ),
            ));
        }
        table
            .push(obstacle)
            .map_err(|e| FieldError::from_param(&at, e, &[]))?;
        list.push(ScenarioObstacle {
            obstacle,
            radius_m: o.radius_m,
        });
    }
    let warnings = table
        .spacing_violations(file.barrier.blend_band_m2.max(0.0))
        .map(|w| {
            format!(
                "obstacles[{}] and obstacles[{}] are too close for their basins to be disjoint \
                 (docs/math.md, spacing (16))",
                w.first, w.second
            )
        })
        .collect();
    Ok((list, table, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE1: &str = include_str!("../../scenarios/example1-point-mass.toml");
    const EXAMPLE2: &str = include_str!("../../scenarios/example2-unicycle.toml");
    const EXAMPLE4: &str = include_str!("../../scenarios/example4-quadrotor-dfl.toml");

    /// `text` with `line` added as the first key of the table `[table]`.
    fn with_key(text: &str, table: &str, line: &str) -> String {
        let header = format!("[{table}]\n");
        assert!(text.contains(&header), "no [{table}] table");
        text.replacen(&header, &format!("{header}{line}\n"), 1)
    }

    fn refusal(text: &str) -> ScenarioError {
        Scenario::from_toml(text, "t.toml").expect_err("should be refused")
    }

    #[test]
    fn new_keys_default_to_a_level_start_and_an_exact_model() {
        // Omitted, the attitude keys are 0 and the mismatch scales 1.
        let s = Scenario::from_toml(EXAMPLE4, "t.toml").unwrap();
        assert_eq!(
            (s.file.initial.roll_rad, s.file.initial.pitch_rad),
            (0.0, 0.0)
        );
        let v = s.file.vehicle.as_ref().unwrap();
        assert_eq!((v.plant_mass_scale, v.plant_inertia_scale), (1.0, 1.0));
    }

    #[test]
    fn quadrotor_tilt_beyond_60_deg_is_refused_naming_the_key_and_line() {
        // 1.05 rad is 60.2 deg: refused, at the key's own line.
        let text = with_key(EXAMPLE4, "initial", "roll_rad = 1.05");
        let e = refusal(&text);
        assert_eq!(e.path, "initial.roll_rad");
        let line = text
            .lines()
            .position(|l| l.starts_with("roll_rad"))
            .unwrap()
            + 1;
        assert_eq!(e.line, Some(line));
        assert!(e.message.contains("60"), "{e}");
        // Negative pitch beyond the limit, and a non-finite one, name pitch_rad.
        for value in ["-1.1", "nan", "inf"] {
            let e = refusal(&with_key(
                EXAMPLE4,
                "initial",
                &format!("pitch_rad = {value}"),
            ));
            assert_eq!(e.path, "initial.pitch_rad", "{value}: {e}");
        }
        // Just inside the limit loads.
        let text = with_key(EXAMPLE4, "initial", "pitch_rad = -1.04");
        assert!(Scenario::from_toml(&text, "t.toml").is_ok());
    }

    #[test]
    fn point_mass_and_unicycle_refuse_any_nonzero_attitude_naming_the_key() {
        // Airframes without an attitude: a nonzero roll or pitch is an error naming the key;
        // an explicit 0 is accepted.
        for base in [EXAMPLE1, EXAMPLE2] {
            for key in ["roll_rad", "pitch_rad"] {
                let e = refusal(&with_key(base, "initial", &format!("{key} = 0.1")));
                assert_eq!(e.path, format!("initial.{key}"));
                assert!(
                    e.message
                        .starts_with("only the quadrotor airframes have an attitude"),
                    "{e}"
                );
                let zero = with_key(base, "initial", &format!("{key} = 0.0"));
                assert!(Scenario::from_toml(&zero, "t.toml").is_ok(), "{key} = 0");
            }
        }
    }

    #[test]
    fn plant_scales_outside_half_to_double_are_refused_naming_the_key() {
        // Each bad value of each scale is refused at that key; the ends of the range load.
        for key in ["plant_mass_scale", "plant_inertia_scale"] {
            for value in ["0.49", "2.01", "0.0", "-1.0", "nan", "inf"] {
                let e = refusal(&with_key(EXAMPLE4, "vehicle", &format!("{key} = {value}")));
                assert_eq!(e.path, format!("vehicle.{key}"), "{value}: {e}");
                assert!(e.message.contains("[0.5, 2]"), "{e}");
            }
            for value in ["0.5", "2.0"] {
                let text = with_key(EXAMPLE4, "vehicle", &format!("{key} = {value}"));
                assert!(
                    Scenario::from_toml(&text, "t.toml").is_ok(),
                    "{key} = {value}"
                );
            }
        }
    }
}
