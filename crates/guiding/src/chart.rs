//! Directional charts: equal-area maps between the hemisphere of directions and a 2D domain.
//!
//! Directions are unit vectors `[x, y, z]` in a local frame whose z axis is the surface normal;
//! the hemisphere is z ≥ 0. A chart maps them one-to-one onto a 2D [`Domain`] with a constant
//! Jacobian (solid angle per unit chart area), so a density over the chart converts to a density
//! over directions by one constant factor: `pdf_ω = pdf_chart / jacobian()`.
//!
//! Two charts are provided:
//!
//! * [`ConcentricSquare`]: the chart of Vorba et al.'s code (LibImportance's
//!   `SquareHemisphereMapping`): the unit square `[0,1]²` is mapped to the unit disk by
//!   Shirley–Chiu's concentric map, then lifted to the hemisphere by the equal-area map
//!   `z = 1 − r²`. Jacobian 2π.
//! * [`LambertDisk`]: Lambert's azimuthal equal-area projection,
//!   `(x, y) = √(2(1 − cos θ))·(cos φ, sin φ)`, the hemisphere being the disk of radius √2.
//!   Jacobian 1, and a rotation about the normal is exactly a rotation of the plane, so a
//!   mixture can be rotated in closed form (`Mixture::rotated`).
//!
//! Every map reports points or directions outside its domain as `None`; nothing is clamped or
//! wrapped onto the domain, so a caller can tell a failed sample from a valid one.

use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI, SQRT_2};

/// A unit direction in the local frame (z = normal).
pub type Dir = [f32; 3];
/// A point of a chart's plane.
pub type Point = [f32; 2];

/// The 2D domain of a chart.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Domain {
    /// The closed rectangle `[min.0, max.0] × [min.1, max.1]`.
    Rect {
        /// Lower corner.
        min: Point,
        /// Upper corner.
        max: Point,
    },
    /// The closed disk of the given radius centred at the origin.
    Disk {
        /// Radius.
        radius: f32,
    },
}

impl Domain {
    /// Whether `p` lies in the domain (false for non-finite points).
    #[inline]
    pub fn contains(&self, p: Point) -> bool {
        match *self {
            Domain::Rect { min, max } => p[0] >= min[0] && p[0] <= max[0] && p[1] >= min[1] && p[1] <= max[1],
            Domain::Disk { radius } => p[0] * p[0] + p[1] * p[1] <= radius * radius,
        }
    }

    /// Area of the domain.
    pub fn area(&self) -> f32 {
        match *self {
            Domain::Rect { min, max } => (max[0] - min[0]) * (max[1] - min[1]),
            Domain::Disk { radius } => PI * radius * radius,
        }
    }

    /// The bounding box `(min, max)` of the domain.
    pub fn bounds(&self) -> (Point, Point) {
        match *self {
            Domain::Rect { min, max } => (min, max),
            Domain::Disk { radius } => ([-radius, -radius], [radius, radius]),
        }
    }

    /// A point distributed uniformly over the domain, from two uniform numbers in [0, 1).
    pub fn uniform(&self, u: [f32; 2]) -> Point {
        match *self {
            Domain::Rect { min, max } => [min[0] + u[0] * (max[0] - min[0]), min[1] + u[1] * (max[1] - min[1])],
            Domain::Disk { radius } => {
                let r = radius * u[0].sqrt();
                let (s, c) = (2.0 * PI * u[1]).sin_cos();
                [r * c, r * s]
            }
        }
    }
}

/// An equal-area map between the hemisphere (local frame, z = normal) and a 2D domain.
pub trait Chart {
    /// The chart's domain.
    fn domain(&self) -> Domain;

    /// The chart point of a unit direction, or `None` below the tangent plane (z < 0) or for a
    /// non-finite direction.
    fn to_chart(&self, d: Dir) -> Option<Point>;

    /// The direction of a chart point, or `None` outside the domain or for a non-finite point.
    fn to_dir(&self, p: Point) -> Option<Dir>;

    /// Solid angle per unit chart area (constant): `pdf_ω = pdf_chart / jacobian()`.
    fn jacobian(&self) -> f32;

    /// Whether `p` lies in the chart's domain.
    #[inline]
    fn contains(&self, p: Point) -> bool {
        self.domain().contains(p)
    }
}

/// Vorba et al.'s chart: the unit square `[0,1]²`, Shirley–Chiu concentric map to the disk,
/// then the equal-area lift `z = 1 − r²`. Jacobian 2π.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ConcentricSquare;

impl Chart for ConcentricSquare {
    fn domain(&self) -> Domain {
        Domain::Rect { min: [0.0, 0.0], max: [1.0, 1.0] }
    }

    fn to_chart(&self, d: Dir) -> Option<Point> {
        if !(d[2] >= 0.0) || !d[0].is_finite() || !d[1].is_finite() || !d[2].is_finite() {
            return None;
        }
        let r = (1.0 - d[2]).max(0.0).sqrt().min(1.0);
        let phi = d[1].atan2(d[0]); // (−π, π]
                                    // Invert the concentric map, region by region; (a, b) ∈ [−1, 1]².
        let (a, b) = if (-FRAC_PI_4..=FRAC_PI_4).contains(&phi) {
            (r, r * phi / FRAC_PI_4)
        } else if phi > FRAC_PI_4 && phi <= 3.0 * FRAC_PI_4 {
            (r * (FRAC_PI_2 - phi) / FRAC_PI_4, r)
        } else if (-3.0 * FRAC_PI_4..-FRAC_PI_4).contains(&phi) {
            // Forward angle φ_f = φ + π ∈ [π/4, 3π/4] with the radius −r.
            (-r * (FRAC_PI_2 - (phi + PI)) / FRAC_PI_4, -r)
        } else {
            // |φ| > 3π/4: forward angle φ_f = φ ∓ π ∈ [−π/4, π/4] with the radius −r.
            let pf = if phi > 0.0 { phi - PI } else { phi + PI };
            (-r, -r * pf / FRAC_PI_4)
        };
        let p = [(0.5 * (a + 1.0)).clamp(0.0, 1.0), (0.5 * (b + 1.0)).clamp(0.0, 1.0)];
        Some(p)
    }

    fn to_dir(&self, p: Point) -> Option<Dir> {
        if !self.domain().contains(p) {
            return None;
        }
        let a = 2.0 * p[0] - 1.0;
        let b = 2.0 * p[1] - 1.0;
        if a == 0.0 && b == 0.0 {
            return Some([0.0, 0.0, 1.0]);
        }
        let (r, phi) = if a.abs() > b.abs() { (a, FRAC_PI_4 * (b / a)) } else { (b, FRAC_PI_2 - FRAC_PI_4 * (a / b)) };
        let (s, c) = phi.sin_cos();
        let k = r * (2.0 - r * r).max(0.0).sqrt();
        Some([c * k, s * k, 1.0 - r * r])
    }

    fn jacobian(&self) -> f32 {
        2.0 * PI
    }
}

/// Lambert's azimuthal equal-area chart of the hemisphere: the disk of radius √2,
/// `(x, y) = √(2/(1 + z))·(d_x, d_y)`. Jacobian 1; a rotation about the normal is the same
/// rotation of the plane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LambertDisk;

impl LambertDisk {
    /// Radius of the hemisphere's disk.
    pub const RADIUS: f32 = SQRT_2;
}

impl Chart for LambertDisk {
    fn domain(&self) -> Domain {
        Domain::Disk { radius: Self::RADIUS }
    }

    fn to_chart(&self, d: Dir) -> Option<Point> {
        if !(d[2] >= 0.0) || !d[0].is_finite() || !d[1].is_finite() || !d[2].is_finite() {
            return None;
        }
        // √(2(1 − cos θ))/sin θ = √(2/(1 + cos θ)), free of trigonometry and exact at the pole.
        let s = (2.0 / (1.0 + d[2].min(1.0))).sqrt();
        let (x, y) = (d[0] * s, d[1] * s);
        // Rounding can put a horizon direction a hair outside the disk: pull it back onto it.
        let r2 = x * x + y * y;
        if r2 > 2.0 {
            let k = (2.0 / r2).sqrt();
            return Some([x * k, y * k]);
        }
        Some([x, y])
    }

    fn to_dir(&self, p: Point) -> Option<Dir> {
        if !self.domain().contains(p) {
            return None;
        }
        let r2 = p[0] * p[0] + p[1] * p[1];
        let k = (1.0 - 0.25 * r2).max(0.0).sqrt();
        Some([p[0] * k, p[1] * k, 1.0 - 0.5 * r2])
    }

    fn jacobian(&self) -> f32 {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hemisphere_dir(u: [f32; 2]) -> Dir {
        // Uniform in (φ, z): z ∈ [0, 1].
        let z = u[0];
        let r = (1.0 - z * z).max(0.0).sqrt();
        let (s, c) = (2.0 * PI * u[1]).sin_cos();
        [r * c, r * s, z]
    }

    fn dist3(a: Dir, b: Dir) -> f32 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    fn round_trips(chart: &impl Chart) {
        let (lo, hi) = chart.domain().bounds();
        let n = 101;
        let mut tested = 0;
        for i in 0..n {
            for j in 0..n {
                let p = [
                    lo[0] + (hi[0] - lo[0]) * i as f32 / (n - 1) as f32,
                    lo[1] + (hi[1] - lo[1]) * j as f32 / (n - 1) as f32,
                ];
                let Some(d) = chart.to_dir(p) else {
                    assert!(!chart.contains(p));
                    continue;
                };
                let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                assert!((len - 1.0).abs() < 1e-5, "{p:?} → {d:?} is not unit");
                assert!(d[2] >= 0.0);
                let q = chart.to_chart(d).expect("an image direction maps back");
                // Near the horizon the inverse loses precision (z ≈ 0, r = √(1 − z)), allow more.
                let tol = if d[2] < 1e-3 { 2e-3 } else { 2e-5 };
                assert!((p[0] - q[0]).abs() < tol && (p[1] - q[1]).abs() < tol, "{p:?} → {d:?} → {q:?}");
                tested += 1;
            }
        }
        assert!(tested > n * n / 2);
        let mut rng = chi2::Uniform::new(7);
        for _ in 0..20_000 {
            let d = hemisphere_dir([rng.next_f32(), rng.next_f32()]);
            let p = chart.to_chart(d).expect("upper hemisphere maps");
            assert!(chart.contains(p), "{d:?} → {p:?} outside the domain");
            let e = chart.to_dir(p).expect("in the domain");
            assert!(dist3(d, e) < 2e-5, "{d:?} → {p:?} → {e:?}");
        }
    }

    #[test]
    fn concentric_square_round_trips() {
        round_trips(&ConcentricSquare);
        // Fixed points of Vorba's chart: the centre is the normal, edge midpoints the horizon.
        let c = ConcentricSquare;
        assert!(dist3(c.to_dir([0.5, 0.5]).unwrap(), [0.0, 0.0, 1.0]) < 1e-6);
        assert!(dist3(c.to_dir([1.0, 0.5]).unwrap(), [1.0, 0.0, 0.0]) < 1e-6);
        assert!(dist3(c.to_dir([0.5, 1.0]).unwrap(), [0.0, 1.0, 0.0]) < 1e-6);
        assert!(dist3(c.to_dir([0.0, 0.5]).unwrap(), [-1.0, 0.0, 0.0]) < 1e-6);
        assert!(dist3(c.to_dir([0.5, 0.0]).unwrap(), [0.0, -1.0, 0.0]) < 1e-6);
    }

    #[test]
    fn lambert_disk_round_trips() {
        round_trips(&LambertDisk);
        let l = LambertDisk;
        // The horizon is the circle of radius √2; θ = 60° is at radius √(2(1 − ½)) = 1.
        let p = l.to_chart([1.0, 0.0, 0.0]).unwrap();
        assert!((p[0] - SQRT_2).abs() < 1e-6 && p[1].abs() < 1e-6);
        let t = 60f32.to_radians();
        let p = l.to_chart([0.0, t.sin(), t.cos()]).unwrap();
        assert!(p[0].abs() < 1e-6 && (p[1] - 1.0).abs() < 1e-6, "{p:?}");
    }

    /// Solid angle of the spherical triangle (a, b, c) (Van Oosterom–Strackee).
    fn triangle_solid_angle(a: Dir, b: Dir, c: Dir) -> f64 {
        let a = a.map(|v| v as f64);
        let b = b.map(|v| v as f64);
        let c = c.map(|v| v as f64);
        let cross = [b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0]];
        let triple = a[0] * cross[0] + a[1] * cross[1] + a[2] * cross[2];
        let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        2.0 * triple.abs().atan2(1.0 + dot(a, b) + dot(b, c) + dot(c, a))
    }

    /// Area of small chart cells against the solid angle of their images.
    fn jacobian_of_cells(chart: &impl Chart) {
        let (lo, hi) = chart.domain().bounds();
        let cells = 24;
        let sub = 16; // each cell's image is approximated by (2·sub²) spherical triangles
        let (cw, ch) = ((hi[0] - lo[0]) / cells as f32, (hi[1] - lo[1]) / cells as f32);
        let mut checked = 0;
        for i in 0..cells {
            for j in 0..cells {
                let x0 = lo[0] + i as f32 * cw;
                let y0 = lo[1] + j as f32 * ch;
                let corners = [[x0, y0], [x0 + cw, y0], [x0, y0 + ch], [x0 + cw, y0 + ch]];
                if !corners.iter().all(|&p| chart.contains(p)) {
                    continue; // cells cut by the disk's rim
                }
                let mut omega = 0.0;
                for a in 0..sub {
                    for b in 0..sub {
                        let p = |da: usize, db: usize| {
                            let q = [x0 + cw * (a + da) as f32 / sub as f32, y0 + ch * (b + db) as f32 / sub as f32];
                            chart.to_dir(q).unwrap()
                        };
                        omega += triangle_solid_angle(p(0, 0), p(1, 0), p(1, 1));
                        omega += triangle_solid_angle(p(0, 0), p(1, 1), p(0, 1));
                    }
                }
                let ratio = omega / (cw as f64 * ch as f64);
                let rel = (ratio / chart.jacobian() as f64 - 1.0).abs();
                assert!(rel < 2e-3, "cell ({i},{j}): solid angle / area = {ratio}, jacobian {}", chart.jacobian());
                checked += 1;
            }
        }
        assert!(checked > cells * cells / 2);
    }

    #[test]
    fn concentric_square_jacobian_is_two_pi() {
        jacobian_of_cells(&ConcentricSquare);
    }

    #[test]
    fn lambert_disk_jacobian_is_one() {
        jacobian_of_cells(&LambertDisk);
    }

    /// Uniform points over the chart must give directions uniform over the hemisphere.
    fn uniform_chart_is_uniform_hemisphere(chart: &impl Chart) {
        let cfg = chi2::Config { sample_count: 400_000, test_count: 2, ..chi2::Config::default() };
        let domain = chart.domain();
        let r = chi2::test_directions(
            &cfg,
            |u| chart.to_dir(domain.uniform([u[0], u[1]])),
            |d| if d[2] >= 0.0 { 1.0 / (2.0 * std::f64::consts::PI) } else { 0.0 },
        );
        let r = r.unwrap_or_else(|e| panic!("{e}"));
        assert!((r.valid_fraction - 1.0).abs() < 1e-6);
    }

    #[test]
    fn concentric_square_is_equal_area_chi2() {
        uniform_chart_is_uniform_hemisphere(&ConcentricSquare);
    }

    #[test]
    fn lambert_disk_is_equal_area_chi2() {
        uniform_chart_is_uniform_hemisphere(&LambertDisk);
    }

    #[test]
    fn out_of_domain_is_reported() {
        let sq = ConcentricSquare;
        for p in [[-1e-4, 0.5], [0.5, 1.0001], [1.5, 1.5], [f32::NAN, 0.5], [0.5, f32::INFINITY]] {
            assert!(sq.to_dir(p).is_none(), "{p:?}");
        }
        let l = LambertDisk;
        for p in [[1.0, 1.0001], [-1.5, 0.0], [0.0, 1.4143], [f32::NAN, 0.0]] {
            assert!(l.to_dir(p).is_none(), "{p:?}");
        }
        let below = [0.6, 0.0, -0.8];
        let nan = [f32::NAN, 0.0, 1.0];
        for d in [below, nan, [0.0, 0.0, -1.0]] {
            assert!(sq.to_chart(d).is_none(), "{d:?}");
            assert!(l.to_chart(d).is_none(), "{d:?}");
        }
        // The boundary itself belongs to the domain.
        assert!(sq.to_dir([0.0, 0.0]).is_some());
        assert!(l.to_dir([SQRT_2, 0.0]).is_some());
    }

    #[test]
    fn lambert_rotation_about_the_normal_is_a_planar_rotation() {
        let l = LambertDisk;
        let mut rng = chi2::Uniform::new(11);
        for _ in 0..10_000 {
            let d = hemisphere_dir([rng.next_f32(), rng.next_f32()]);
            let beta = 2.0 * PI * rng.next_f32();
            let (s, c) = beta.sin_cos();
            let rd = [c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]];
            let p = l.to_chart(d).unwrap();
            let q = l.to_chart(rd).unwrap();
            let rp = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
            assert!((q[0] - rp[0]).abs() < 1e-5 && (q[1] - rp[1]).abs() < 1e-5, "{d:?} by {beta}: {q:?} vs {rp:?}");
        }
        // The concentric square lacks the property (rotation is nonlinear there): a 30° turn of
        // a direction at 45° elevation does not move its chart point by a rotation about the
        // centre of the square.
        let sq = ConcentricSquare;
        let t = 45f32.to_radians();
        let d = [t.sin(), 0.0, t.cos()];
        let (s, c) = 30f32.to_radians().sin_cos();
        let p = sq.to_chart(d).unwrap();
        let q = sq.to_chart([c * d[0], s * d[0], d[2]]).unwrap();
        let (px, py) = (p[0] - 0.5, p[1] - 0.5);
        let rp = [c * px - s * py + 0.5, s * px + c * py + 0.5];
        assert!((q[0] - rp[0]).abs() + (q[1] - rp[1]).abs() > 1e-2);
    }
}
