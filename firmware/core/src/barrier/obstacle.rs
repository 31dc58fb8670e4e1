//! Obstacles and the fixed-capacity obstacle table (Sect. III-C, spacing condition (16)).
//!
//! Each obstacle is a point p̄ with a shape that selects which components of the position count:
//! e = S(z₁ − p̄) with S = I for a point/sphere obstacle and S = diag(1, 1, 0) for a vertical
//! cylinder (a geofence circle, an infinitely tall pole). The barrier's clearances δ < δ₁ are in
//! m², the units of h; √δ is the certified clearance radius.

use nalgebra::Vector3;

use crate::error::{as_f64, finite, positive, ParamError};
use crate::real::Real;

/// Which components of the position the barrier sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// A point or sphere: S = I, the distance is Euclidean in 3-D.
    Sphere,
    /// A vertical cylinder (axis along NED z): S = diag(1, 1, 0), the distance is horizontal.
    VerticalCylinder,
}

impl Shape {
    /// S v: the part of `v` that the barrier of this shape sees.
    #[inline]
    pub fn select<T: Real>(self, v: &Vector3<T>) -> Vector3<T> {
        match self {
            Shape::Sphere => *v,
            Shape::VerticalCylinder => Vector3::new(v.x, v.y, T::zero()),
        }
    }
}

/// One obstacle: shape, centre (a point on the axis for a cylinder) and clearances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle<T: Real> {
    shape: Shape,
    center_ned_m: Vector3<T>,
    delta_m2: T,
    delta1_m2: T,
    clearance_m: T,
}

impl<T: Real> Obstacle<T> {
    /// An obstacle with clearance δ (`delta_m2`, the certified level of h) and working level δ₁
    /// (`delta1_m2`, where the filter engages); requires finite values and 0 < δ < δ₁.
    pub fn new(
        shape: Shape,
        center_ned_m: Vector3<T>,
        delta_m2: T,
        delta1_m2: T,
    ) -> Result<Self, ParamError> {
        for &c in center_ned_m.iter() {
            finite("center_ned_m", c)?;
        }
        positive("delta_m2", delta_m2)?;
        positive("delta1_m2", delta1_m2)?;
        if delta_m2 >= delta1_m2 {
            return Err(ParamError::DeltaNotBelowDelta1 {
                delta_m2: as_f64(delta_m2),
                delta1_m2: as_f64(delta1_m2),
            });
        }
        Ok(Self {
            shape,
            center_ned_m,
            delta_m2,
            delta1_m2,
            clearance_m: delta_m2.sqrt(),
        })
    }

    /// A point/sphere obstacle (S = I).
    pub fn sphere(center_ned_m: Vector3<T>, delta_m2: T, delta1_m2: T) -> Result<Self, ParamError> {
        Self::new(Shape::Sphere, center_ned_m, delta_m2, delta1_m2)
    }

    /// A vertical cylinder through `center_ned_m` (S = diag(1, 1, 0)).
    pub fn vertical_cylinder(
        center_ned_m: Vector3<T>,
        delta_m2: T,
        delta1_m2: T,
    ) -> Result<Self, ParamError> {
        Self::new(Shape::VerticalCylinder, center_ned_m, delta_m2, delta1_m2)
    }

    /// The shape.
    #[inline]
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The centre p̄ in world NED \[m\].
    #[inline]
    pub fn center_ned_m(&self) -> Vector3<T> {
        self.center_ned_m
    }

    /// δ \[m²\]: the level that h is certified to stay above.
    #[inline]
    pub fn delta_m2(&self) -> T {
        self.delta_m2
    }

    /// δ₁ \[m²\]: the level below which the filter is fully engaged.
    #[inline]
    pub fn delta1_m2(&self) -> T {
        self.delta1_m2
    }

    /// √δ \[m\]: the certified clearance radius.
    #[inline]
    pub fn clearance_m(&self) -> T {
        self.clearance_m
    }

    /// e = S(p − p̄): the offset from the obstacle that the barrier sees \[m\].
    #[inline]
    pub fn offset(&self, pos_ned_m: &Vector3<T>) -> Vector3<T> {
        self.shape.select(&(pos_ned_m - self.center_ned_m))
    }

    /// Squared distance between the cores of two obstacles (points, or vertical lines for
    /// cylinders): horizontal if either is a cylinder, Euclidean otherwise.
    pub fn core_distance_sq_m2(&self, other: &Self) -> T {
        let d = other.center_ned_m - self.center_ned_m;
        if self.shape == Shape::VerticalCylinder || other.shape == Shape::VerticalCylinder {
            Shape::VerticalCylinder.select(&d).norm_squared()
        } else {
            d.norm_squared()
        }
    }
}

/// A pair of obstacles whose basins of influence overlap (the spacing condition (16), corrected).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpacingWarning<T: Real> {
    /// Index of the first obstacle.
    pub first: usize,
    /// Index of the second obstacle.
    pub second: usize,
    /// Their squared core distance \[m²\].
    pub distance_sq_m2: T,
    /// The squared distance the basins need, (√(δ₁ᵢ + b) + √(δ₁ⱼ + b))² \[m²\] (4δ₁ for
    /// equal obstacles and no blend band).
    pub required_m2: T,
}

/// A fixed-capacity table of up to `N` obstacles.
#[derive(Debug, Clone)]
pub struct ObstacleTable<T: Real, const N: usize> {
    entries: heapless::Vec<Obstacle<T>, N>,
}

impl<T: Real, const N: usize> Default for ObstacleTable<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real, const N: usize> ObstacleTable<T, N> {
    /// An empty table.
    pub const fn new() -> Self {
        Self {
            entries: heapless::Vec::new(),
        }
    }

    /// Adds an obstacle and returns its index, or refuses when the table is full.
    pub fn push(&mut self, obstacle: Obstacle<T>) -> Result<usize, ParamError> {
        self.entries
            .push(obstacle)
            .map_err(|_| ParamError::TableFull { capacity: N })?;
        Ok(self.entries.len() - 1)
    }

    /// Replaces the obstacle at `index`; returns false if there is none.
    pub fn replace(&mut self, index: usize, obstacle: Obstacle<T>) -> bool {
        match self.entries.get_mut(index) {
            Some(slot) => {
                *slot = obstacle;
                true
            }
            None => false,
        }
    }

    /// Removes every obstacle.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// The obstacles in insertion order.
    #[inline]
    pub fn as_slice(&self) -> &[Obstacle<T>] {
        &self.entries
    }

    /// Number of obstacles.
    #[inline]
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when the table holds no obstacle.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Pairs whose basins of influence overlap, given the blend band `blend_band_m2` (where
    /// the filter already acts). The basin of obstacle i at rest is the ball ‖e‖² ≤ δ₁ᵢ + b,
    /// so two basins are apart when ‖p̄ᵢ − p̄ⱼ‖ > √(δ₁ᵢ + b) + √(δ₁ⱼ + b), i.e.
    /// ‖p̄ᵢ − p̄ⱼ‖² > 4δ₁ for equal obstacles. The paper's (16) asks only for > 2δ₁, which lets
    /// the balls overlap: a vehicle between two such obstacles sees the active barrier switch
    /// while both h are below δ₁, and h can then fall well below δ₁ (docs/math.md shows a
    /// run). A violation does not stop the filter — the nearest obstacle is still the active
    /// one — but callers should warn.
    pub fn spacing_violations(
        &self,
        blend_band_m2: T,
    ) -> impl Iterator<Item = SpacingWarning<T>> + '_ {
        let n = self.entries.len();
        (0..n).flat_map(move |i| {
            ((i + 1)..n).filter_map(move |j| {
                let (a, b) = (&self.entries[i], &self.entries[j]);
                let distance_sq_m2 = a.core_distance_sq_m2(b);
                let reach_m =
                    (a.delta1_m2 + blend_band_m2).sqrt() + (b.delta1_m2 + blend_band_m2).sqrt();
                let required_m2 = reach_m * reach_m;
                (distance_sq_m2 <= required_m2).then_some(SpacingWarning {
                    first: i,
                    second: j,
                    distance_sq_m2,
                    required_m2,
                })
            })
        })
    }
}
