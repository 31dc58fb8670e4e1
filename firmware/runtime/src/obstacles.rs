//! The firmware's obstacle table, filled only from MAVLink (docs/architecture.md §3):
//! - geofence circle exclusions (MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, uploaded through the
//!   mission protocol) become vertical cylinders with δ = (r + `CBF_FENCE_MRG`)² and
//!   δ₁ = (r + `CBF_FENCE_MRG1`)²: the horizontal distance to the centre is kept ≥ r plus the
//!   margin (a fence circle of radius r is a keep-out cylinder);
//! - OBSTACLE_DISTANCE_3D reports (ardupilotmega dialect, frame MAV_FRAME_LOCAL_NED) become
//!   spheres with δ = `CBF_DELTA`, δ₁ = `CBF_DELTA1`, one per `obstacle_id`: a report with a
//!   known id moves that obstacle, a new id adds one. With `COM_OBS_TIMEOUT` > 0 a sphere not
//!   reported for that long (on the tick clock: simulator time in lockstep) is forgotten; 0
//!   keeps what was discovered.
//!
//! The table the filter reads lists the fence cylinders first, then the spheres in the order
//! they were first reported. It is rebuilt only when something changes.

use cbfly_core::barrier::Obstacle;
use heapless::Vec;
use nalgebra::Vector3;

/// Most obstacles the firmware tracks (fence circles and sensed points together).
pub const MAX_OBSTACLES: usize = 32;

/// MAV_FRAME_LOCAL_NED.
pub const FRAME_LOCAL_NED: u8 = 1;

#[derive(Debug, Clone, Copy)]
struct Sensed {
    id: u16,
    center_ned_m: Vector3<f32>,
    last_seen_us: u64,
}

/// Why a report was not taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObstacleError {
    /// The table is full.
    Full,
    /// Not in a frame the firmware understands (only MAV_FRAME_LOCAL_NED).
    Frame,
    /// A non-finite position or a bad δ.
    Invalid,
}

impl core::fmt::Display for ObstacleError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Full => "obstacle table full",
            Self::Frame => "frame not MAV_FRAME_LOCAL_NED",
            Self::Invalid => "position not finite",
        })
    }
}

/// Fence cylinders and sensed spheres.
#[derive(Debug, Clone, Default)]
pub struct Obstacles {
    fence: Vec<(Vector3<f32>, f32), MAX_OBSTACLES>,
    sensed: Vec<Sensed, MAX_OBSTACLES>,
    table: Vec<Obstacle<f32>, MAX_OBSTACLES>,
    clearance: Clearance,
    dirty: bool,
}

/// The clearances the table derives δ from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Clearance {
    /// δ of sensed spheres \[m²\].
    pub delta_m2: f32,
    /// δ₁ of sensed spheres \[m²\].
    pub delta1_m2: f32,
    /// Certified margin outside a fence circle \[m\].
    pub fence_margin_m: f32,
    /// Working margin outside a fence circle \[m\].
    pub fence_margin1_m: f32,
}

impl Obstacles {
    /// Sets the clearances (from the parameters); takes effect at the next rebuild.
    pub fn set_clearance(&mut self, c: Clearance) {
        if c != self.clearance {
            self.clearance = c;
            self.dirty = true;
        }
    }

    /// Replaces the fence circles (centre NED, radius m).
    pub fn set_fence(&mut self, circles: &[(Vector3<f32>, f32)]) -> Result<(), ObstacleError> {
        if circles.len() + self.sensed.len() > MAX_OBSTACLES {
            return Err(ObstacleError::Full);
        }
        self.fence.clear();
        for c in circles {
            let _ = self.fence.push(*c);
        }
        self.dirty = true;
        Ok(())
    }

    /// Fence circles now held.
    pub fn fence(&self) -> &[(Vector3<f32>, f32)] {
        &self.fence
    }

    /// The obstacle classes the filter is certified over (docs/math.md §18.2): (δ, δ₁) of the
    /// sensed spheres (always: a sphere may be reported at any time) and of each fence circle,
    /// each once; invalid pairs are left out.
    pub fn classes(&self) -> Vec<(f32, f32), { MAX_OBSTACLES + 1 }> {
        let c = self.clearance;
        let mut out: Vec<(f32, f32), { MAX_OBSTACLES + 1 }> = Vec::new();
        let mut add = |d: f32, d1: f32| {
            if d > 0.0 && d < d1 && !out.contains(&(d, d1)) {
                let _ = out.push((d, d1));
            }
        };
        add(c.delta_m2, c.delta1_m2);
        for (_, r) in &self.fence {
            add(
                (r + c.fence_margin_m) * (r + c.fence_margin_m),
                (r + c.fence_margin1_m) * (r + c.fence_margin1_m),
            );
        }
        out
    }

    /// Takes one OBSTACLE_DISTANCE_3D report.
    pub fn report(
        &mut self,
        id: u16,
        frame: u8,
        center_ned_m: Vector3<f32>,
        now_us: u64,
    ) -> Result<(), ObstacleError> {
        if frame != FRAME_LOCAL_NED {
            return Err(ObstacleError::Frame);
        }
        if !center_ned_m.iter().all(|x| x.is_finite()) {
            return Err(ObstacleError::Invalid);
        }
        if let Some(s) = self.sensed.iter_mut().find(|s| s.id == id) {
            if s.center_ned_m != center_ned_m {
                s.center_ned_m = center_ned_m;
                self.dirty = true;
            }
            s.last_seen_us = now_us;
            return Ok(());
        }
        if self.fence.len() + self.sensed.len() >= MAX_OBSTACLES {
            return Err(ObstacleError::Full);
        }
        let _ = self.sensed.push(Sensed {
            id,
            center_ned_m,
            last_seen_us: now_us,
        });
        self.dirty = true;
        Ok(())
    }

    /// Forgets spheres not reported within `timeout_us` (0: never).
    pub fn expire(&mut self, now_us: u64, timeout_us: u64) {
        if timeout_us == 0 {
            return;
        }
        let before = self.sensed.len();
        self.sensed
            .retain(|s| now_us.saturating_sub(s.last_seen_us) <= timeout_us);
        if self.sensed.len() != before {
            self.dirty = true;
        }
    }

    /// Forgets the sensed spheres (a new simulator session).
    pub fn clear_sensed(&mut self) {
        self.sensed.clear();
        self.dirty = true;
    }

    /// The first pair of obstacles in the table whose basins overlap with the blend band
    /// `band_m2` (the core's `spacing_violations`), and how many pairs do.
    pub fn spacing_violations(&mut self, band_m2: f32) -> (usize, Option<(usize, usize)>) {
        let mut t: cbfly_core::barrier::ObstacleTable<f32, MAX_OBSTACLES> = Default::default();
        for o in self.table().0 {
            let _ = t.push(*o);
        }
        let mut first = None;
        let mut n = 0;
        for w in t.spacing_violations(band_m2) {
            first.get_or_insert((w.first, w.second));
            n += 1;
        }
        (n, first)
    }

    /// The filter's table, rebuilt if something changed. An obstacle whose δ is invalid
    /// (δ₁ ≤ δ, say) is left out; `rejected` counts those.
    pub fn table(&mut self) -> (&[Obstacle<f32>], usize) {
        let mut rejected = 0;
        if self.dirty {
            self.table.clear();
            let c = self.clearance;
            for (center, r) in &self.fence {
                let d = (r + c.fence_margin_m) * (r + c.fence_margin_m);
                let d1 = (r + c.fence_margin1_m) * (r + c.fence_margin1_m);
                match Obstacle::vertical_cylinder(*center, d, d1) {
                    Ok(o) => {
                        let _ = self.table.push(o);
                    }
                    Err(_) => rejected += 1,
                }
            }
            for s in &self.sensed {
                match Obstacle::sphere(s.center_ned_m, c.delta_m2, c.delta1_m2) {
                    Ok(o) => {
                        let _ = self.table.push(o);
                    }
                    Err(_) => rejected += 1,
                }
            }
            self.dirty = false;
        }
        (&self.table, rejected)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clearance() -> Clearance {
        Clearance {
            delta_m2: 0.9,
            delta1_m2: 1.8,
            fence_margin_m: 0.5,
            fence_margin1_m: 1.0,
        }
    }

    #[test]
    fn fence_first_then_sensed_in_discovery_order() {
        let mut o = Obstacles::default();
        o.set_clearance(clearance());
        o.report(7, FRAME_LOCAL_NED, Vector3::new(1.0, 0.0, 0.0), 0)
            .unwrap();
        o.report(3, FRAME_LOCAL_NED, Vector3::new(2.0, 0.0, 0.0), 0)
            .unwrap();
        o.set_fence(&[(Vector3::new(5.0, 5.0, 0.0), 1.0)]).unwrap();
        // Re-reporting id 7 moves it, adds nothing.
        o.report(7, FRAME_LOCAL_NED, Vector3::new(1.5, 0.0, 0.0), 1)
            .unwrap();
        let (t, rejected) = o.table();
        assert_eq!(rejected, 0);
        assert_eq!(t.len(), 3);
        assert_eq!(t[0].center_ned_m(), Vector3::new(5.0, 5.0, 0.0));
        assert!((t[0].delta_m2() - 2.25).abs() < 1e-6 && (t[0].delta1_m2() - 4.0).abs() < 1e-6);
        assert_eq!(t[1].center_ned_m(), Vector3::new(1.5, 0.0, 0.0));
        assert_eq!(t[2].center_ned_m(), Vector3::new(2.0, 0.0, 0.0));
    }

    #[test]
    fn bad_reports_change_nothing() {
        let mut o = Obstacles::default();
        o.set_clearance(clearance());
        assert_eq!(
            o.report(1, 12, Vector3::zeros(), 0),
            Err(ObstacleError::Frame)
        );
        assert_eq!(
            o.report(1, FRAME_LOCAL_NED, Vector3::new(f32::NAN, 0.0, 0.0), 0),
            Err(ObstacleError::Invalid)
        );
        for k in 0..MAX_OBSTACLES as u16 {
            o.report(
                k,
                FRAME_LOCAL_NED,
                Vector3::new(k as f32 * 10.0, 0.0, 0.0),
                0,
            )
            .unwrap();
        }
        assert_eq!(
            o.report(999, FRAME_LOCAL_NED, Vector3::zeros(), 0),
            Err(ObstacleError::Full)
        );
        assert_eq!(o.table().0.len(), MAX_OBSTACLES);
    }

    #[test]
    fn timeout_forgets_stale_spheres() {
        let mut o = Obstacles::default();
        o.set_clearance(clearance());
        o.report(1, FRAME_LOCAL_NED, Vector3::zeros(), 0).unwrap();
        o.report(2, FRAME_LOCAL_NED, Vector3::new(9.0, 0.0, 0.0), 900_000)
            .unwrap();
        o.expire(1_000_000, 0);
        assert_eq!(o.table().0.len(), 2);
        o.expire(1_000_000, 500_000);
        assert_eq!(o.table().0.len(), 1);
    }
}
