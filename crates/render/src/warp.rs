//! Warps from the unit square to common domains, with their densities (Mitsuba's `warp`), and a
//! data-driven piecewise-bilinear 2D distribution (the density of Mitsuba's `Hierarchical2D` /
//! `Marginal2D`).
//!
//! INTERFACE CONTRACT — filled in with chi-square tests by the sampling work.
//!
//! Every `square_to_*` function maps `u ∈ [0,1)²` to its domain; the matching `*_pdf` function is
//! the density of that map (per unit solid angle for directions, per unit area for planar
//! domains). The mappings follow Mitsuba 3 (`include/mitsuba/core/warp.h`): the hemisphere and cone
//! warps are built on Shirley–Chiu's concentric disk map, so the same random numbers land on the
//! same directions as in Mitsuba.

use crate::math::{safe_sqrt, Vec2, Vec3, INV_FOUR_PI, INV_PI, INV_TWO_PI, PI};

/// True for a number greater than zero (false for NaN).
#[inline]
pub(crate) fn positive(x: f64) -> bool {
    x > 0.0
}

/// Cosine-weighted hemisphere (Malley's method via the concentric disk).
pub fn square_to_cosine_hemisphere(u: Vec2) -> Vec3 {
    let d = square_to_uniform_disk_concentric(u);
    let z = (1.0 - d.length_squared()).max(0.0).sqrt();
    Vec3::new(d.x, d.y, z)
}

/// Density of `square_to_cosine_hemisphere`.
pub fn square_to_cosine_hemisphere_pdf(v: Vec3) -> f32 {
    if v.z > 0.0 {
        v.z * INV_PI
    } else {
        0.0
    }
}

/// Shirley–Chiu concentric map to the unit disk.
pub fn square_to_uniform_disk_concentric(u: Vec2) -> Vec2 {
    let r1 = 2.0 * u.x - 1.0;
    let r2 = 2.0 * u.y - 1.0;
    if r1 == 0.0 && r2 == 0.0 {
        return Vec2::ZERO;
    }
    let (r, phi) =
        if r1 * r1 > r2 * r2 { (r1, (PI / 4.0) * (r2 / r1)) } else { (r2, PI / 2.0 - (r1 / r2) * (PI / 4.0)) };
    Vec2::new(r * phi.cos(), r * phi.sin())
}

/// Density of `square_to_uniform_disk_concentric` per unit area: 1/π inside the unit disk.
pub fn square_to_uniform_disk_concentric_pdf(p: Vec2) -> f32 {
    if p.length_squared() <= 1.0 {
        INV_PI
    } else {
        0.0
    }
}

/// Uniform point on the unit disk by the polar map (r = √u.y, φ = 2π u.x).
pub fn square_to_uniform_disk(u: Vec2) -> Vec2 {
    let r = u.y.max(0.0).sqrt();
    let (s, c) = (2.0 * PI * u.x).sin_cos();
    Vec2::new(c * r, s * r)
}

/// Density of `square_to_uniform_disk` per unit area: 1/π inside the unit disk.
pub fn square_to_uniform_disk_pdf(p: Vec2) -> f32 {
    square_to_uniform_disk_concentric_pdf(p)
}

/// Uniform direction on the unit sphere (z = 1 − 2u.y, φ = 2π u.x, as Mitsuba).
pub fn square_to_uniform_sphere(u: Vec2) -> Vec3 {
    let z = 1.0 - 2.0 * u.y;
    let r = safe_sqrt(1.0 - z * z);
    let (s, c) = (2.0 * PI * u.x).sin_cos();
    Vec3::new(r * c, r * s, z)
}

/// Density of `square_to_uniform_sphere` per unit solid angle: 1/(4π).
pub fn square_to_uniform_sphere_pdf(_v: Vec3) -> f32 {
    INV_FOUR_PI
}

/// Uniform direction on the upper (z ≥ 0) hemisphere, via the concentric disk (Mitsuba's
/// low-distortion variant).
pub fn square_to_uniform_hemisphere(u: Vec2) -> Vec3 {
    let p = square_to_uniform_disk_concentric(u);
    let z = 1.0 - p.length_squared();
    let p = p * (z + 1.0).max(0.0).sqrt();
    Vec3::new(p.x, p.y, z)
}

/// Density of `square_to_uniform_hemisphere` per unit solid angle: 1/(2π) for z ≥ 0.
pub fn square_to_uniform_hemisphere_pdf(v: Vec3) -> f32 {
    if v.z >= 0.0 {
        INV_TWO_PI
    } else {
        0.0
    }
}

/// Uniform direction inside the cone of directions with cos θ ≥ `cos_cutoff` around +z, via the
/// concentric disk (Mitsuba's low-distortion variant). `cos_cutoff` is clamped to [−1, 1].
pub fn square_to_uniform_cone(u: Vec2, cos_cutoff: f32) -> Vec3 {
    let cos_cutoff = cos_cutoff.clamp(-1.0, 1.0);
    let one_minus = 1.0 - cos_cutoff;
    let p = square_to_uniform_disk_concentric(u);
    let pn = p.length_squared();
    let z = cos_cutoff + one_minus * (1.0 - pn);
    let p = p * safe_sqrt(one_minus * (2.0 - one_minus * pn));
    Vec3::new(p.x, p.y, z)
}

/// Density of `square_to_uniform_cone` per unit solid angle: 1/(2π(1 − cos_cutoff)) inside the
/// cone, zero outside (and zero for a degenerate cone).
pub fn square_to_uniform_cone_pdf(v: Vec3, cos_cutoff: f32) -> f32 {
    let cos_cutoff = cos_cutoff.clamp(-1.0, 1.0);
    let one_minus = 1.0 - cos_cutoff;
    if one_minus > 0.0 && v.z >= cos_cutoff {
        INV_TWO_PI / one_minus
    } else {
        0.0
    }
}

/// Uniform point on the triangle {b1, b2 ≥ 0, b1 + b2 ≤ 1}: the barycentrics `(b1, b2)` of the
/// second and third vertex (the first has 1 − b1 − b2), as Mitsuba's `square_to_uniform_triangle`.
pub fn square_to_uniform_triangle(u: Vec2) -> Vec2 {
    let t = safe_sqrt(1.0 - u.x);
    Vec2::new(1.0 - t, t * u.y)
}

/// Density of `square_to_uniform_triangle` per unit area of the barycentric domain: 2 inside.
pub fn square_to_uniform_triangle_pdf(b: Vec2) -> f32 {
    if b.x >= 0.0 && b.y >= 0.0 && b.x + b.y <= 1.0 {
        2.0
    } else {
        0.0
    }
}

/// The unit direction with polar angle θ (from +z, given by its sine and cosine) and azimuth φ
/// (from +x toward +y).
#[inline]
pub fn spherical_direction(sin_theta: f32, cos_theta: f32, phi: f32) -> Vec3 {
    let (s, c) = phi.sin_cos();
    Vec3::new(sin_theta * c, sin_theta * s, cos_theta)
}

/// Spherical coordinates `(θ, φ)` of a unit direction: θ ∈ [0, π] from +z, φ ∈ [0, 2π) from +x
/// toward +y. Non-finite input gives `(0, 0)`.
#[inline]
pub fn direction_to_spherical(d: Vec3) -> (f32, f32) {
    if !d.is_finite() {
        return (0.0, 0.0);
    }
    let theta = d.z.clamp(-1.0, 1.0).acos();
    let mut phi = d.y.atan2(d.x);
    if phi < 0.0 {
        phi += 2.0 * PI;
    }
    if phi >= 2.0 * PI {
        phi = 0.0;
    }
    (theta, phi)
}

/// Importance-sample the linear function on [0,1] with values `v0` at 0 and `v1` at 1
/// (both ≥ 0): the inverse of its normalised CDF at `u` (Mitsuba's `interval_to_linear`, written
/// in a form without cancellation).
#[inline]
pub fn interval_to_linear(v0: f32, v1: f32, u: f32) -> f32 {
    let v0 = v0 as f64;
    let v1 = v1 as f64;
    let u = u as f64;
    let sum = v0 + v1;
    if !positive(sum) {
        return u as f32;
    }
    // x = (√lerp(v0², v1², u) − v0)/(v1 − v0), multiplied through by its conjugate.
    let root = ((1.0 - u) * v0 * v0 + u * v1 * v1).max(0.0).sqrt();
    let den = v0 + root;
    let x = if den > 0.0 { u * sum / den } else { 0.0 };
    x.clamp(0.0, 1.0) as f32
}

/// Importance-sample the bilinear function on [0,1]² with corner values `v00` (at (0,0)), `v10`
/// (at (1,0)), `v01` (at (0,1)), `v11` (at (1,1)), all ≥ 0: the marginal in y first, then x given
/// y. Returns the point and the (unnormalised) bilinear value there.
#[inline]
pub fn square_to_bilinear(v00: f32, v10: f32, v01: f32, v11: f32, u: Vec2) -> (Vec2, f32) {
    let y = interval_to_linear(v00 + v10, v01 + v11, u.y);
    let c0 = v00 + (v01 - v00) * y;
    let c1 = v10 + (v11 - v10) * y;
    let x = interval_to_linear(c0, c1, u.x);
    (Vec2::new(x, y), c0 + (c1 - c0) * x)
}

/// A 2D distribution on the unit square whose density is proportional to the bilinear interpolant
/// of a grid of non-negative vertex values (`nx × ny` vertices, `(nx−1) × (ny−1)` patches; vertex
/// `(i, j)` sits at `(i/(nx−1), j/(ny−1))`). This is the density of Mitsuba's `Hierarchical2D` and
/// `Marginal2D`; it is sampled here by choosing a patch from discrete marginal/conditional CDFs and
/// then warping inside the patch with `square_to_bilinear`.
#[derive(Clone, Debug)]
pub struct Bilinear2D {
    nx: usize,
    ny: usize,
    values: Vec<f32>,
    /// Per patch row, the running sum of patch masses (length (nx−1)(ny−1)).
    cond_cdf: Vec<f64>,
    /// Running sum of patch-row masses (length ny−1).
    marg_cdf: Vec<f64>,
    /// ∫ of the interpolant over the unit square.
    integral: f64,
}

impl Bilinear2D {
    /// Build from `nx × ny` vertex values in row-major order (row `j` holds the vertices at
    /// y = j/(ny−1)). Negative or non-finite values count as zero. Returns `None` when the grid
    /// is smaller than 2 × 2 or `values` has the wrong length.
    pub fn new(nx: usize, ny: usize, values: &[f32]) -> Option<Bilinear2D> {
        if nx < 2 || ny < 2 || values.len() != nx * ny {
            return None;
        }
        let values: Vec<f32> = values.iter().map(|&v| if v.is_finite() && v > 0.0 { v } else { 0.0 }).collect();
        let (px, py) = (nx - 1, ny - 1);
        let mut cond_cdf = Vec::with_capacity(px * py);
        let mut marg_cdf = Vec::with_capacity(py);
        let mut total = 0.0f64;
        for j in 0..py {
            let mut acc = 0.0f64;
            for i in 0..px {
                let v = values[j * nx + i] as f64
                    + values[j * nx + i + 1] as f64
                    + values[(j + 1) * nx + i] as f64
                    + values[(j + 1) * nx + i + 1] as f64;
                acc += v;
                cond_cdf.push(acc);
            }
            total += acc;
            marg_cdf.push(total);
        }
        // Each patch integrates to (sum of corners)/4 × patch area.
        let integral = total * 0.25 / (px * py) as f64;
        Some(Bilinear2D { nx, ny, values, cond_cdf, marg_cdf, integral })
    }

    /// ∫ of the (unnormalised) interpolant over the unit square.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// The unnormalised interpolant at `p ∈ [0,1]²` (clamped into the square).
    pub fn eval_unnormalized(&self, p: Vec2) -> f32 {
        if !p.is_finite() {
            return 0.0;
        }
        let (px, py) = ((self.nx - 1) as f32, (self.ny - 1) as f32);
        let x = (p.x.clamp(0.0, 1.0) * px).min(px);
        let y = (p.y.clamp(0.0, 1.0) * py).min(py);
        let i = (x.floor() as usize).min(self.nx - 2);
        let j = (y.floor() as usize).min(self.ny - 2);
        let (fx, fy) = (x - i as f32, y - j as f32);
        let v = |a: usize, b: usize| self.values[b * self.nx + a];
        let v0 = v(i, j) + (v(i + 1, j) - v(i, j)) * fx;
        let v1 = v(i, j + 1) + (v(i + 1, j + 1) - v(i, j + 1)) * fx;
        v0 + (v1 - v0) * fy
    }

    /// The normalised density at `p` (zero everywhere if the function is zero).
    pub fn pdf(&self, p: Vec2) -> f32 {
        if !positive(self.integral) {
            return 0.0;
        }
        (self.eval_unnormalized(p) as f64 / self.integral) as f32
    }

    /// Sample a point and its density; `None` if the function is zero everywhere.
    pub fn sample(&self, u: Vec2) -> Option<(Vec2, f32)> {
        if !positive(self.integral) || !u.is_finite() {
            return None;
        }
        let (px, py) = (self.nx - 1, self.ny - 1);
        let total = self.marg_cdf[py - 1];
        // Row from the marginal.
        let ty = (u.y.clamp(0.0, 1.0) as f64) * total;
        let j = self.marg_cdf.partition_point(|&c| c <= ty).min(py - 1);
        let row_lo = if j == 0 { 0.0 } else { self.marg_cdf[j - 1] };
        let row_mass = self.marg_cdf[j] - row_lo;
        if !positive(row_mass) {
            return None;
        }
        let uy = ((ty - row_lo) / row_mass).clamp(0.0, 1.0) as f32;
        // Column from the conditional.
        let row = &self.cond_cdf[j * px..(j + 1) * px];
        let tx = (u.x.clamp(0.0, 1.0) as f64) * row_mass;
        let i = row.partition_point(|&c| c <= tx).min(px - 1);
        let col_lo = if i == 0 { 0.0 } else { row[i - 1] };
        let col_mass = row[i] - col_lo;
        if !positive(col_mass) {
            return None;
        }
        let ux = ((tx - col_lo) / col_mass).clamp(0.0, 1.0) as f32;
        // Inside the patch.
        let v = |a: usize, b: usize| self.values[b * self.nx + a];
        let (q, _) = square_to_bilinear(v(i, j), v(i + 1, j), v(i, j + 1), v(i + 1, j + 1), Vec2::new(ux, uy));
        let p = Vec2::new((i as f32 + q.x) / px as f32, (j as f32 + q.y) / py as f32).clamp(Vec2::ZERO, Vec2::ONE);
        let pdf = self.pdf(p);
        if !positive(pdf as f64) || !pdf.is_finite() {
            return None;
        }
        Some((p, pdf))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use chi2::{test_directions, test_planar, Config};

    fn v3(d: Vec3) -> [f32; 3] {
        [d.x, d.y, d.z]
    }
    fn from(d: [f32; 3]) -> Vec3 {
        Vec3::new(d[0], d[1], d[2])
    }
    fn cfg() -> Config {
        Config { sample_count: 300_000, test_count: 12, ..Config::default() }
    }

    #[test]
    fn chi2_uniform_sphere() {
        let r = test_directions(
            &cfg(),
            |u| Some(v3(square_to_uniform_sphere(Vec2::new(u[0], u[1])))),
            |d| square_to_uniform_sphere_pdf(from(d)) as f64,
        );
        r.unwrap();
    }

    #[test]
    fn chi2_uniform_hemisphere() {
        test_directions(
            &cfg(),
            |u| Some(v3(square_to_uniform_hemisphere(Vec2::new(u[0], u[1])))),
            |d| square_to_uniform_hemisphere_pdf(from(d)) as f64,
        )
        .unwrap();
    }

    #[test]
    fn chi2_cosine_hemisphere() {
        test_directions(
            &cfg(),
            |u| Some(v3(square_to_cosine_hemisphere(Vec2::new(u[0], u[1])))),
            |d| square_to_cosine_hemisphere_pdf(from(d)) as f64,
        )
        .unwrap();
    }

    #[test]
    fn chi2_uniform_cone() {
        // A wide cone, a hemisphere-sized one and one reaching past the equator.
        for cos_cutoff in [0.8f32, 0.0, -0.5] {
            test_directions(
                &cfg(),
                |u| Some(v3(square_to_uniform_cone(Vec2::new(u[0], u[1]), cos_cutoff))),
                |d| square_to_uniform_cone_pdf(from(d), cos_cutoff) as f64,
            )
            .unwrap_or_else(|e| panic!("cos_cutoff {cos_cutoff}: {e}"));
        }
    }

    #[test]
    fn chi2_wrong_cone_pdf_is_rejected() {
        // The uniform-sphere pdf claimed for a cone sampler must fail (the harness sees it).
        let r = test_directions(
            &cfg(),
            |u| Some(v3(square_to_uniform_cone(Vec2::new(u[0], u[1]), 0.5))),
            |d| square_to_uniform_cone_pdf(from(d), 0.4) as f64,
        );
        assert!(r.is_err());
    }

    #[test]
    fn planar_concentric_disk() {
        let c = Config { res_x: 40, res_y: 40, integral_tolerance: 4e-3, ..cfg() };
        test_planar(
            &c,
            (-1.0, 1.0),
            (-1.0, 1.0),
            |u| {
                let p = square_to_uniform_disk_concentric(Vec2::new(u[0], u[1]));
                Some([p.x, p.y])
            },
            |p| square_to_uniform_disk_concentric_pdf(Vec2::new(p[0] as f32, p[1] as f32)) as f64,
        )
        .unwrap();
    }

    #[test]
    fn planar_polar_disk() {
        let c = Config { res_x: 40, res_y: 40, integral_tolerance: 4e-3, ..cfg() };
        test_planar(
            &c,
            (-1.0, 1.0),
            (-1.0, 1.0),
            |u| {
                let p = square_to_uniform_disk(Vec2::new(u[0], u[1]));
                Some([p.x, p.y])
            },
            |p| square_to_uniform_disk_pdf(Vec2::new(p[0] as f32, p[1] as f32)) as f64,
        )
        .unwrap();
    }

    #[test]
    fn planar_uniform_triangle() {
        let c = Config { res_x: 30, res_y: 30, integral_tolerance: 4e-3, ..cfg() };
        test_planar(
            &c,
            (0.0, 1.0),
            (0.0, 1.0),
            |u| {
                let b = square_to_uniform_triangle(Vec2::new(u[0], u[1]));
                Some([b.x, b.y])
            },
            |p| square_to_uniform_triangle_pdf(Vec2::new(p[0] as f32, p[1] as f32)) as f64,
        )
        .unwrap();
    }

    #[test]
    fn warps_land_in_their_domains() {
        let mut rng = chi2::Uniform::new(7);
        for _ in 0..10_000 {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            for d in [
                square_to_uniform_sphere(u),
                square_to_uniform_hemisphere(u),
                square_to_cosine_hemisphere(u),
                square_to_uniform_cone(u, 0.3),
            ] {
                assert!((d.length() - 1.0).abs() < 1e-5, "{d:?} from {u:?}");
            }
            assert!(square_to_uniform_hemisphere(u).z >= 0.0);
            assert!(square_to_uniform_cone(u, 0.3).z >= 0.3 - 1e-6);
            assert!(square_to_uniform_disk_concentric(u).length() <= 1.0 + 1e-6);
            let b = square_to_uniform_triangle(u);
            assert!(b.x >= 0.0 && b.y >= 0.0 && b.x + b.y <= 1.0 + 1e-6);
        }
    }

    #[test]
    fn spherical_coordinates_round_trip() {
        let mut rng = chi2::Uniform::new(11);
        for _ in 0..1000 {
            let d = square_to_uniform_sphere(Vec2::new(rng.next_f32(), rng.next_f32()));
            let (theta, phi) = direction_to_spherical(d);
            assert!((0.0..=PI).contains(&theta) && (0.0..2.0 * PI).contains(&phi));
            let e = spherical_direction(theta.sin(), theta.cos(), phi);
            assert!((d - e).length() < 1e-5, "{d:?} vs {e:?}");
        }
        // Known values.
        let (t, p) = direction_to_spherical(Vec3::new(0.0, -1.0, 0.0));
        assert!((t - PI / 2.0).abs() < 1e-6 && (p - 1.5 * PI).abs() < 1e-6);
    }

    #[test]
    fn interval_to_linear_inverts_the_cdf() {
        for (v0, v1) in [(1.0f32, 3.0f32), (2.0, 0.0), (0.0, 5.0), (1.0, 1.0), (1.0, 1.00001)] {
            for k in 0..=10 {
                let u = k as f32 / 10.0;
                let x = interval_to_linear(v0, v1, u) as f64;
                let (a, b) = (v0 as f64, v1 as f64);
                // Normalised CDF of (1−x)a + xb.
                let cdf = (a * x + 0.5 * (b - a) * x * x) / (0.5 * (a + b));
                assert!((cdf - u as f64).abs() < 1e-5, "v0 {v0} v1 {v1} u {u}: x {x} cdf {cdf}");
            }
        }
    }

    #[test]
    fn planar_bilinear_2d() {
        // A 5×4 grid with a zero patch region, a peak and a gentle ramp.
        let nx = 5;
        let ny = 4;
        let mut vals = vec![0f32; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                vals[j * nx + i] = 0.5 + 0.3 * i as f32 + 0.1 * j as f32;
            }
        }
        vals[nx + 3] = 12.0;
        // Zero the left two vertex columns of the two top rows: the patch (0, 2) is all zero.
        for j in 2..4 {
            vals[j * nx] = 0.0;
            vals[j * nx + 1] = 0.0;
        }
        let d = Bilinear2D::new(nx, ny, &vals).unwrap();
        let c = Config { res_x: 32, res_y: 24, ..cfg() };
        test_planar(
            &c,
            (0.0, 1.0),
            (0.0, 1.0),
            |u| d.sample(Vec2::new(u[0], u[1])).map(|(p, _)| [p.x, p.y]),
            |p| d.pdf(Vec2::new(p[0] as f32, p[1] as f32)) as f64,
        )
        .unwrap();
        // The returned density is the pdf at the point.
        let mut rng = chi2::Uniform::new(3);
        for _ in 0..1000 {
            let (p, pdf) = d.sample(Vec2::new(rng.next_f32(), rng.next_f32())).unwrap();
            assert!((pdf - d.pdf(p)).abs() <= 1e-5 * pdf);
            assert!(pdf > 0.0);
        }
        // Exact integral: mean of the corner sums over patches (checked by a fine midpoint rule).
        let n = 400;
        let mut acc = 0.0f64;
        for a in 0..n {
            for b in 0..n {
                acc += d.eval_unnormalized(Vec2::new((a as f32 + 0.5) / n as f32, (b as f32 + 0.5) / n as f32)) as f64;
            }
        }
        acc /= (n * n) as f64;
        assert!((acc - d.integral()).abs() < 1e-4 * d.integral(), "{acc} vs {}", d.integral());
        assert!(Bilinear2D::new(1, 3, &[1.0; 3]).is_none());
        assert!(Bilinear2D::new(2, 2, &[0.0; 4]).unwrap().sample(Vec2::splat(0.5)).is_none());
    }
}
