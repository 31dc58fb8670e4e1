//! The parameter table: every setting the firmware takes, by PX4-style name (≤ 16
//! characters), with its default and its valid range. PARAM_SET writes one (refused with a
//! message that names it when out of range), PARAM_REQUEST_READ/LIST read them. The flight
//! controller is rebuilt from the table when the vehicle arms, so a change takes effect at the
//! next arming.
//!
//! Values go on the wire as 32-bit floats, C-cast ([`param_type`]): the integer ones
//! (`CBF_AIRFRAME`, `REF_KIND`, `COM_OBL_RC_ACT`, …) are MAV_PARAM_TYPE_INT32 and must hold
//! an integer, the others REAL32. A PARAM_SET is checked twice: the value against its range,
//! then the whole configuration it would produce ([`crate::param_protocol`]).

/// One parameter's definition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    /// Name (≤ 16 ASCII characters).
    pub name: &'static str,
    /// Value at boot.
    pub default: f32,
    /// Smallest valid value.
    pub min: f32,
    /// Largest valid value.
    pub max: f32,
    /// Whether the value must be an integer.
    pub integer: bool,
}

const fn p(name: &'static str, default: f32, min: f32, max: f32) -> ParamDef {
    ParamDef {
        name,
        default,
        min,
        max,
        integer: false,
    }
}

const fn i(name: &'static str, default: f32, min: f32, max: f32) -> ParamDef {
    ParamDef {
        name,
        default,
        min,
        max,
        integer: true,
    }
}

const INF: f32 = f32::INFINITY;

macro_rules! table {
    ($($id:ident = $def:expr,)*) => {
        /// Indices into [`DEFS`].
        #[allow(non_camel_case_types, clippy::upper_case_acronyms, missing_docs)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        #[repr(usize)]
        pub enum Id { $($id,)* }
        /// Every parameter, in index order.
        pub const DEFS: &[ParamDef] = &[$($def,)*];
    };
}

// Defaults fly the paper's Example 4 vehicle (host-sim/scenarios/example4-quadrotor-dfl.toml)
// with the barrier cbfly recommends for it at speed (docs/safety.md): the real-root gains
// (1 + 0.3 s)³ (CBF_MU = 0.3³, CBF_Q = 3/0.3², CBF_MU3 = 3·0.3²), the braking term and the
// governor; the example4 scenario sets the paper's (20) instead.
table! {
    CBF_AIRFRAME = i("CBF_AIRFRAME", 3.0, 0.0, 3.0),
    REF_KIND = i("REF_KIND", 2.0, 0.0, 3.0),
    REF_N = p("REF_N", 0.0, -1e6, 1e6),
    REF_E = p("REF_E", 0.0, -1e6, 1e6),
    REF_D = p("REF_D", -1.0, -1e5, 1e5),
    REF_AX_N = p("REF_AX_N", 2.0, 0.0, 1e5),
    REF_AX_E = p("REF_AX_E", 2.0, 0.0, 1e5),
    REF_OMEGA = p("REF_OMEGA", 0.5, -100.0, 100.0),
    REF_PHASE = p("REF_PHASE", 0.0, -100.0, 100.0),
    REF_VD = p("REF_VD", -0.5, -100.0, 100.0),
    REF_VN = p("REF_VN", 0.0, -100.0, 100.0),
    REF_VE = p("REF_VE", 0.0, -100.0, 100.0),
    REF_RAMP = p("REF_RAMP", 0.0, 0.0, 1e3),
    REF_YAW_MODE = i("REF_YAW_MODE", 1.0, 0.0, 1.0),
    REF_YAW = p("REF_YAW", 0.0, -10.0, 10.0),
    TRK_KP = p("TRK_KP", 100.0, 0.0, 1e6),
    TRK_KD = p("TRK_KD", 30.0, 0.0, 1e4),
    TRK_POLE1 = p("TRK_POLE1", 2.0, 0.0, 1e3),
    TRK_POLE2 = p("TRK_POLE2", 2.0, 0.0, 1e3),
    TRK_POLE3 = p("TRK_POLE3", 2.0, 0.0, 1e3),
    TRK_POLE4 = p("TRK_POLE4", 2.0, 0.0, 1e3),
    TRK_YAW_LAM = p("TRK_YAW_LAM", 3.0, 0.0, 1e3),
    TRK_MAX_NOM = p("TRK_MAX_NOM", 200.0, 0.0, INF),
    CBF_MU = p("CBF_MU", 0.027, 0.0, 1e3),
    CBF_Q = p("CBF_Q", 33.333_332, 0.0, 1e6),
    CBF_MU3 = p("CBF_MU3", 0.27, 0.0, 1e3),
    CBF_BRK_ACC = p("CBF_BRK_ACC", -1.0, -1.0, 1e3),
    CBF_BRK_REACT = p("CBF_BRK_REACT", -1.0, -1.0, 10.0),
    CBF_ACTIVE = i("CBF_ACTIVE", -1.0, -1.0, 1.0),
    CBF_RATE = p("CBF_RATE", -1.0, -1.0, 1e4),
    CBF_DELTA = p("CBF_DELTA", 0.9, 0.0, 1e6),
    CBF_DELTA1 = p("CBF_DELTA1", 1.8, 0.0, 1e6),
    CBF_BAND = p("CBF_BAND", 0.5, 0.0, 1e6),
    CBF_FENCE_MRG = p("CBF_FENCE_MRG", 0.45, 0.0, 1e3),
    CBF_FENCE_MRG1 = p("CBF_FENCE_MRG1", 0.84, 0.0, 1e3),
    VEH_MASS = p("VEH_MASS", 0.6, 0.0, 1e4),
    VEH_JXX = p("VEH_JXX", 8e-4, 0.0, 1e4),
    VEH_JYY = p("VEH_JYY", 8e-4, 0.0, 1e4),
    VEH_JZZ = p("VEH_JZZ", 1.4e-3, 0.0, 1e4),
    VEH_JXY = p("VEH_JXY", 0.0, -1e4, 1e4),
    VEH_JXZ = p("VEH_JXZ", 0.0, -1e4, 1e4),
    VEH_JYZ = p("VEH_JYZ", 0.0, -1e4, 1e4),
    VEH_ARM = p("VEH_ARM", 0.11, 0.0, 100.0),
    VEH_ROTOR_MAX = p("VEH_ROTOR_MAX", 5.889_511, 0.0, 1e5),
    VEH_YAW_RATIO = p("VEH_YAW_RATIO", 0.016, 0.0, 10.0),
    VEH_GRAVITY = p("VEH_GRAVITY", 9.81, 0.0, 100.0),
    VEH_MOTOR_TAU = p("VEH_MOTOR_TAU", 0.01, 0.0, 1.0),
    GRD_THR_MIN = p("GRD_THR_MIN", 1.18, 0.0, 1e5),
    GRD_THR_MAX = p("GRD_THR_MAX", 0.0, 0.0, 1e5),
    GRD_TILT_MAX = p("GRD_TILT_MAX", 60.0, 0.0, 90.0),
    ATT_WN = p("ATT_WN", 0.0, 0.0, 1e4),
    ATT_ZETA = p("ATT_ZETA", 0.0, 0.0, 100.0),
    ATT_KR_X = p("ATT_KR_X", 0.0, 0.0, 1e6),
    ATT_KR_Y = p("ATT_KR_Y", 0.0, 0.0, 1e6),
    ATT_KR_Z = p("ATT_KR_Z", 0.0, 0.0, 1e6),
    ATT_KW_X = p("ATT_KW_X", 0.0, 0.0, 1e6),
    ATT_KW_Y = p("ATT_KW_Y", 0.0, 0.0, 1e6),
    ATT_KW_Z = p("ATT_KW_Z", 0.0, 0.0, 1e6),
    ATT_RATE_MAX = p("ATT_RATE_MAX", 0.0, 0.0, 1e5),
    UNI_SPD_MIN = p("UNI_SPD_MIN", 0.1, 0.0, 1e3),
    UNI_SPD_MAX = p("UNI_SPD_MAX", 5.0, 0.0, 1e3),
    UNI_TURN_MAX = p("UNI_TURN_MAX", 5.0, 0.0, 1e3),
    PM_ACC_MAX = p("PM_ACC_MAX", 0.0, 0.0, 1e5),
    GOV_EN = i("GOV_EN", 1.0, 0.0, 1.0),
    GOV_APPROACH = i("GOV_APPROACH", 1.0, 0.0, 1.0),
    GOV_LAMBDA = p("GOV_LAMBDA", 4.0, 0.01, 1e3),
    GOV_ERR_SLOW = p("GOV_ERR_SLOW", 1.0, 0.001, 1e4),
    GOV_ERR_STOP = p("GOV_ERR_STOP", 2.5, 0.002, 1e4),
    GOV_DECEL = p("GOV_DECEL", -1.0, -1.0, 1e3),
    GOV_MIN_SCALE = p("GOV_MIN_SCALE", 0.05, 0.0, 0.99),
    DOB_BW = p("DOB_BW", 10.0, 0.0, 100.0),
    DOB_MAX = p("DOB_MAX", 1.0, 0.0, 1e3),
    COM_RATE_HZ = p("COM_RATE_HZ", 1000.0, 1.0, 1e5),
    COM_STATE_LOSS = p("COM_STATE_LOSS", 0.5, 0.01, 60.0),
    COM_OBS_TIMEOUT = p("COM_OBS_TIMEOUT", 0.0, 0.0, 1e6),
    // The guided modes (docs/interop.md §4), with PX4's names and defaults where PX4 has
    // them; the speeds are also capped at the certified approach speed.
    MIS_TAKEOFF_ALT = p("MIS_TAKEOFF_ALT", 2.5, 0.1, 1e4),
    MPC_XY_VEL_MAX = p("MPC_XY_VEL_MAX", 12.0, 0.1, 100.0),
    MPC_Z_VEL_MAX_UP = p("MPC_Z_VEL_MAX_UP", 3.0, 0.1, 50.0),
    MPC_Z_VEL_MAX_DN = p("MPC_Z_VEL_MAX_DN", 1.5, 0.1, 50.0),
    MPC_ACC_HOR = p("MPC_ACC_HOR", 3.0, 0.1, 50.0),
    MPC_ACC_Z = p("MPC_ACC_Z", 3.0, 0.1, 50.0),
    MPC_LAND_SPEED = p("MPC_LAND_SPEED", 0.7, 0.1, 10.0),
    MPC_YAWRAUTO_MAX = p("MPC_YAWRAUTO_MAX", 45.0, 1.0, 1800.0),
    MPC_SP_LAMBDA = p("MPC_SP_LAMBDA", 4.0, 0.1, 100.0),
    COM_OF_LOSS_T = p("COM_OF_LOSS_T", 1.0, 0.0, 60.0),
    COM_OBL_RC_ACT = i("COM_OBL_RC_ACT", 5.0, 0.0, 7.0),
}

/// How many parameters there are.
pub const COUNT: usize = DEFS.len();

/// Why a PARAM_SET was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SetError {
    /// No parameter has this name.
    Unknown,
    /// Not a finite number (∞ is allowed only where the range reaches it).
    NotFinite,
    /// Outside [min, max].
    OutOfRange,
    /// The parameter holds an integer.
    NotInteger,
}

impl SetError {
    /// A short reason for a STATUSTEXT.
    pub fn reason(self) -> &'static str {
        match self {
            Self::Unknown => "unknown parameter",
            Self::NotFinite => "not a number",
            Self::OutOfRange => "out of range",
            Self::NotInteger => "must be an integer",
        }
    }
}

/// The values.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    values: [f32; COUNT],
}

impl Default for Params {
    fn default() -> Self {
        Self::new()
    }
}

impl Params {
    /// Every parameter at its default.
    pub fn new() -> Self {
        let mut values = [0.0; COUNT];
        for (v, d) in values.iter_mut().zip(DEFS) {
            *v = d.default;
        }
        Self { values }
    }

    /// The value of `id`.
    pub fn get(&self, id: Id) -> f32 {
        self.values[id as usize]
    }

    /// The value at `index`.
    pub fn at(&self, index: usize) -> Option<f32> {
        self.values.get(index).copied()
    }

    /// The index of the parameter called `name` (a MAVLink `param_id`: NUL-padded, not
    /// necessarily NUL-terminated).
    pub fn index_of(name: &[u8]) -> Option<usize> {
        let end = name.iter().position(|&b| b == 0).unwrap_or(name.len());
        let name = &name[..end];
        DEFS.iter().position(|d| d.name.as_bytes() == name)
    }

    /// Sets the parameter at `index`; refuses (changing nothing) an invalid value.
    pub fn set(&mut self, index: usize, value: f32) -> Result<(), SetError> {
        let d = DEFS.get(index).ok_or(SetError::Unknown)?;
        if value.is_nan() || (value.is_infinite() && !(value == d.max || value == d.min)) {
            return Err(SetError::NotFinite);
        }
        if !(value >= d.min && value <= d.max) {
            return Err(SetError::OutOfRange);
        }
        if d.integer && libm_trunc(value) != value {
            return Err(SetError::NotInteger);
        }
        self.values[index] = value;
        Ok(())
    }

    /// Sets a parameter by id (for tests and start-up defaults).
    pub fn set_id(&mut self, id: Id, value: f32) -> Result<(), SetError> {
        self.set(id as usize, value)
    }
}

/// Whether the parameter at `index` changes the flight controller (and so its certification):
/// all but the commander's timeouts.
pub fn affects_flight(index: usize) -> bool {
    !matches!(
        DEFS.get(index).map(|d| d.name),
        None | Some("COM_STATE_LOSS")
            | Some("COM_OBS_TIMEOUT")
            | Some("MIS_TAKEOFF_ALT")
            | Some("COM_OF_LOSS_T")
            | Some("COM_OBL_RC_ACT")
    )
}

/// MAV_PARAM_TYPE_INT32, the type of the integer parameters (PX4's INT32 ones among them).
pub const TYPE_INT32: u8 = 6;
/// MAV_PARAM_TYPE_REAL32.
pub const TYPE_REAL32: u8 = 9;

/// The MAV_PARAM_TYPE of the parameter at `index`. Values go on the wire C-cast to a float
/// (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, which AUTOPILOT_VERSION advertises): an
/// INT32 parameter holding 5 is sent as 5.0.
pub fn param_type(index: usize) -> u8 {
    match DEFS.get(index) {
        Some(d) if d.integer => TYPE_INT32,
        _ => TYPE_REAL32,
    }
}

/// The name as a MAVLink `param_id` (16 bytes, NUL-padded).
pub fn param_id(index: usize) -> [u8; 16] {
    let mut out = [0u8; 16];
    if let Some(d) = DEFS.get(index) {
        let b = d.name.as_bytes();
        out[..b.len()].copy_from_slice(b);
    }
    out
}

fn libm_trunc(x: f32) -> f32 {
    // |x| < 2^23 here (ranges are small), so an i32 round trip truncates exactly.
    (x as i32) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_fit_mavlink_and_are_unique() {
        for (k, d) in DEFS.iter().enumerate() {
            assert!(d.name.len() <= 16 && d.name.is_ascii(), "{}", d.name);
            assert!(d.default >= d.min && d.default <= d.max, "{}", d.name);
            assert_eq!(Params::index_of(&param_id(k)), Some(k));
            assert!(DEFS[..k].iter().all(|o| o.name != d.name), "{}", d.name);
        }
    }

    #[test]
    fn invalid_values_are_refused_and_change_nothing() {
        let mut p = Params::new();
        let k = Id::CBF_AIRFRAME as usize;
        assert_eq!(p.set(k, 1.5), Err(SetError::NotInteger));
        assert_eq!(p.set(k, 7.0), Err(SetError::OutOfRange));
        assert_eq!(p.set(k, f32::NAN), Err(SetError::NotFinite));
        assert_eq!(p.get(Id::CBF_AIRFRAME), 3.0);
        assert_eq!(p.set(COUNT, 1.0), Err(SetError::Unknown));
        assert_eq!(p.set_id(Id::TRK_MAX_NOM, f32::INFINITY), Ok(()));
        assert_eq!(p.set_id(Id::REF_N, f32::INFINITY), Err(SetError::NotFinite));
        assert_eq!(Params::index_of(b"NO_SUCH_PARAM\0\0\0"), None);
    }
}
