//! Geodetic coordinates ↔ local NED about a home point, by the azimuthal equidistant
//! projection on a sphere, as PX4's `lib/geo` `MapProjection::project`/`reproject` does (so a
//! position cbfly reports maps to the same latitude/longitude in PX4-based tools); the spherical
//! formulas are Snyder's (*Map Projections — A Working Manual*, USGS PP 1395, 1987, ch. 25, and
//! MathWorld's "Azimuthal Equidistant Projection", which PX4 cites). With φ the latitude, λ the
//! longitude, (φ₀, λ₀) home, R = 6 371 000 m (PX4's `CONSTANTS_RADIUS_OF_EARTH`) and the
//! angular distance from home c = 2 asin √(sin²(Δφ/2) + cos φ₀ cos φ sin²(Δλ/2)) (the haversine
//! form of PX4's `acos(sin φ₀ sin φ + cos φ₀ cos φ cos Δλ)`, better conditioned near home), the
//! forward map is north = R k (cos φ₀ sin φ − sin φ₀ cos φ cos Δλ), east = R k cos φ sin Δλ with
//! k = c / sin c; the north term is evaluated as sin Δφ + 2 sin φ₀ cos φ sin²(Δλ/2), the same
//! value without the cancellation. The inverse, with c = ‖(n, e)‖/R, is
//! φ = asin(cos c sin φ₀ + (n/R)(sin c / c) cos φ₀) and
//! λ = λ₀ + atan2((e/R)(sin c / c), cos c cos φ₀ − (n/R)(sin c / c) sin φ₀).
//! Decisions: `down` is home altitude minus altitude (a flat-Earth vertical, as PX4's local
//! frame; no curvature drop), altitudes are above mean sea level; longitudes come back wrapped
//! to (−180°, 180°]; a home at a pole (|φ₀| ≥ 90°) or non-finite is refused (`None`), since
//! north is undefined there. Integer degE7 (MAVLink's `lat`/`lon`) round to nearest and
//! saturate at the `i32` range (NaN gives 0), so 1 unit ≈ 1.1 cm.

/// A point on the Earth: WGS-84 latitude and longitude, altitude above mean sea level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    /// Latitude \[deg\], positive north.
    pub lat_deg: f64,
    /// Longitude \[deg\], positive east.
    pub lon_deg: f64,
    /// Altitude above mean sea level \[m\].
    pub alt_m: f64,
}

/// The sphere radius of the projection \[m\] (PX4's `CONSTANTS_RADIUS_OF_EARTH`).
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// A local tangent frame (north, east, down) about a home point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    home: GeoPoint,
    lat0_rad: f64,
    lon0_rad: f64,
    sin_lat0: f64,
    cos_lat0: f64,
}

/// `sin(c) / c`, continuous at 0.
fn sinc(c: f64) -> f64 {
    if c.abs() < 1e-8 {
        1.0 - c * c / 6.0
    } else {
        libm::sin(c) / c
    }
}

/// Wraps an angle in degrees to (−180, 180].
fn wrap_deg(mut d: f64) -> f64 {
    if d > 180.0 || d <= -180.0 {
        d = libm::fmod(d, 360.0);
        if d > 180.0 {
            d -= 360.0;
        } else if d <= -180.0 {
            d += 360.0;
        }
    }
    d
}

impl LocalFrame {
    /// PX4 SITL's default home (Zürich Irchel park): 47.397742° N, 8.545594° E, 488 m MSL.
    pub const PX4_SITL_HOME: GeoPoint = GeoPoint {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_m: 488.0,
    };

    /// A frame about `home`; `None` if a coordinate is not finite or |latitude| ≥ 90°.
    pub fn new(home: GeoPoint) -> Option<Self> {
        if !(home.lat_deg.is_finite() && home.lon_deg.is_finite() && home.alt_m.is_finite()) {
            return None;
        }
        if home.lat_deg.abs() >= 90.0 {
            return None;
        }
        let home = GeoPoint {
            lon_deg: wrap_deg(home.lon_deg),
            ..home
        };
        let lat0_rad = home.lat_deg.to_radians();
        Some(Self {
            home,
            lat0_rad,
            lon0_rad: home.lon_deg.to_radians(),
            sin_lat0: libm::sin(lat0_rad),
            cos_lat0: libm::cos(lat0_rad),
        })
    }

    /// The frame about PX4 SITL's default home.
    pub fn px4_sitl() -> Self {
        // PX4_SITL_HOME is finite and off the poles.
        match Self::new(Self::PX4_SITL_HOME) {
            Some(f) => f,
            None => unreachable!(),
        }
    }

    /// The home point (longitude wrapped to (−180°, 180°]).
    pub fn home(&self) -> GeoPoint {
        self.home
    }

    /// `p` in this frame: \[north, east, down\] \[m\], down = home altitude − altitude.
    pub fn to_ned(&self, p: &GeoPoint) -> [f64; 3] {
        let lat = p.lat_deg.to_radians();
        let dlat = lat - self.lat0_rad;
        let dlon = p.lon_deg.to_radians() - self.lon0_rad;
        let cos_lat = libm::cos(lat);
        let s_dlat = libm::sin(dlat / 2.0);
        let s_dlon = libm::sin(dlon / 2.0);
        let hav = (s_dlat * s_dlat + self.cos_lat0 * cos_lat * s_dlon * s_dlon).clamp(0.0, 1.0);
        let c = 2.0 * libm::asin(libm::sqrt(hav));
        let k = 1.0 / sinc(c);
        // cos φ₀ sin φ − sin φ₀ cos φ cos Δλ, without the cancellation near home.
        let north = libm::sin(dlat) + 2.0 * self.sin_lat0 * cos_lat * s_dlon * s_dlon;
        let east = cos_lat * libm::sin(dlon);
        [
            EARTH_RADIUS_M * k * north,
            EARTH_RADIUS_M * k * east,
            self.home.alt_m - p.alt_m,
        ]
    }

    /// The geodetic point at `ned` = \[north, east, down\] \[m\] in this frame.
    pub fn to_geo(&self, ned: [f64; 3]) -> GeoPoint {
        let x = ned[0] / EARTH_RADIUS_M;
        let y = ned[1] / EARTH_RADIUS_M;
        let c = libm::sqrt(x * x + y * y);
        let s = sinc(c);
        let cos_c = libm::cos(c);
        let lat = libm::asin((cos_c * self.sin_lat0 + x * s * self.cos_lat0).clamp(-1.0, 1.0));
        let dlon = libm::atan2(y * s, cos_c * self.cos_lat0 - x * s * self.sin_lat0);
        GeoPoint {
            lat_deg: lat.to_degrees(),
            lon_deg: wrap_deg((self.lon0_rad + dlon).to_degrees()),
            alt_m: self.home.alt_m - ned[2],
        }
    }
}

/// Degrees to MAVLink's degE7 (degrees × 10⁷), rounded to nearest; saturates, NaN gives 0.
pub fn deg_to_e7(deg: f64) -> i32 {
    // `as` saturates at the i32 range and maps NaN to 0.
    libm::round(deg * 1e7) as i32
}

/// MAVLink's degE7 to degrees.
pub fn e7_to_deg(e7: i32) -> f64 {
    f64::from(e7) * 1e-7
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn home() -> LocalFrame {
        LocalFrame::px4_sitl()
    }

    #[test]
    fn home_is_origin() {
        let f = home();
        assert_eq!(f.to_ned(&LocalFrame::PX4_SITL_HOME), [0.0, 0.0, 0.0]);
        assert_eq!(f.to_geo([0.0; 3]), LocalFrame::PX4_SITL_HOME);
    }

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let f = home();
        let h = LocalFrame::PX4_SITL_HOME;
        for (dlat, sign) in [(0.5, 1.0), (-0.5, -1.0)] {
            let p = GeoPoint {
                lat_deg: h.lat_deg + dlat,
                ..h
            };
            let ned = f.to_ned(&p);
            assert!(
                (ned[0] * sign * 2.0 / 111_200.0 - 1.0).abs() < 0.005,
                "{ned:?}"
            );
            assert!(ned[1].abs() < 1e-6, "{ned:?}");
        }
        // Along a meridian the projection is exact: R·Δφ.
        let p = GeoPoint {
            lat_deg: h.lat_deg + 1.0,
            ..h
        };
        let n = f.to_ned(&p)[0];
        assert!((n - EARTH_RADIUS_M * 1f64.to_radians()).abs() < 1e-6, "{n}");
    }

    #[test]
    fn east_is_east_and_down_is_down() {
        let f = home();
        let h = LocalFrame::PX4_SITL_HOME;
        let p = GeoPoint {
            lon_deg: h.lon_deg + 0.001,
            alt_m: h.alt_m + 10.0,
            ..h
        };
        let ned = f.to_ned(&p);
        // 0.001° of longitude at 47.4° N ≈ 111.195 km · cos φ / 1000 ≈ 75.2 m.
        assert!((ned[1] - 75.2).abs() < 0.1, "{ned:?}");
        assert!(ned[0].abs() < 0.01, "{ned:?}");
        assert_eq!(ned[2], -10.0);
    }

    #[test]
    fn refuses_poles_and_non_finite_homes() {
        let h = LocalFrame::PX4_SITL_HOME;
        for bad in [
            GeoPoint { lat_deg: 90.0, ..h },
            GeoPoint {
                lat_deg: -90.0,
                ..h
            },
            GeoPoint {
                lat_deg: f64::NAN,
                ..h
            },
            GeoPoint {
                lon_deg: f64::INFINITY,
                ..h
            },
            GeoPoint {
                alt_m: f64::NAN,
                ..h
            },
        ] {
            assert!(LocalFrame::new(bad).is_none(), "{bad:?}");
        }
    }

    #[test]
    fn wraps_across_the_antimeridian() {
        let f = LocalFrame::new(GeoPoint {
            lat_deg: 10.0,
            lon_deg: 179.9999,
            alt_m: 0.0,
        })
        .expect("valid home");
        let g = f.to_geo([0.0, 100.0, 0.0]);
        assert!(g.lon_deg < -179.99 && g.lon_deg > -180.0, "{g:?}");
        let back = f.to_ned(&g);
        assert!(
            (back[1] - 100.0).abs() < 1e-6 && back[0].abs() < 1e-6,
            "{back:?}"
        );
    }

    #[test]
    fn degree_e7_helpers() {
        assert_eq!(deg_to_e7(47.397742), 473_977_420);
        assert_eq!(deg_to_e7(-8.54559449), -85_455_945);
        assert_eq!(deg_to_e7(1.234_567_86), 12_345_679);
        assert_eq!(deg_to_e7(f64::NAN), 0);
        assert_eq!(deg_to_e7(1e9), i32::MAX);
        assert!((e7_to_deg(473_977_420) - 47.397742).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn ned_geo_ned_round_trips_within_10_km(
            r in 0.0f64..10_000.0,
            bearing in 0.0f64..core::f64::consts::TAU,
            down in -5_000.0f64..500.0,
            lat0 in -80.0f64..80.0,
            lon0 in -180.0f64..180.0,
        ) {
            let ned = [r * libm::cos(bearing), r * libm::sin(bearing), down];
            for f in [home(), LocalFrame::new(GeoPoint { lat_deg: lat0, lon_deg: lon0, alt_m: 100.0 }).unwrap()] {
                let back = f.to_ned(&f.to_geo(ned));
                let err = libm::sqrt((0..3).map(|i| (back[i] - ned[i]) * (back[i] - ned[i])).sum::<f64>());
                prop_assert!(err < 1e-3, "{ned:?} -> {back:?} ({err} m)");
            }
        }

        #[test]
        fn projection_preserves_distance_from_home(r in 0.0f64..10_000.0, bearing in 0.0f64..core::f64::consts::TAU) {
            // Azimuthal equidistant: the distance from home in the plane is the great-circle
            // distance R·c.
            let f = home();
            let g = f.to_geo([r * libm::cos(bearing), r * libm::sin(bearing), 0.0]);
            let (p0, p1) = (f.home().lat_deg.to_radians(), g.lat_deg.to_radians());
            let dl = (g.lon_deg - f.home().lon_deg).to_radians();
            let (s0, s1) = (libm::sin((p1 - p0) / 2.0), libm::sin(dl / 2.0));
            let hav = s0 * s0 + libm::cos(p0) * libm::cos(p1) * s1 * s1;
            let d = 2.0 * EARTH_RADIUS_M * libm::asin(libm::sqrt(hav));
            prop_assert!((d - r).abs() < 1e-3, "{r} vs {d}");
        }
    }
}
