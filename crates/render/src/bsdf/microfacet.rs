//! Beckmann and GGX microfacet distributions with Smith shadowing and (visible-)normal sampling,
//! with the meaning of Mitsuba 3's `MicrofacetDistribution` (`include/mitsuba/render/microfacet.h`):
//! the same densities, the same rational Smith approximation for Beckmann, Heitz & d'Eon's
//! visible-normal sampling (Jakob's numerically inverted Beckmann variant, Heitz's 2018 GGX one),
//! and the same clamping of the roughness to 1e-4.

use crate::bsdf::fresnel::{fresnel_dielectric, refract};
use crate::error::Result;
use crate::math::{reflect, safe_sqrt, sqr, Vec2, Vec3, PI};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// Which normal distribution function.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MicrofacetType {
    /// Beckmann: Gaussian random surfaces.
    Beckmann,
    /// GGX / Trowbridge–Reitz: long tails.
    Ggx,
}

impl MicrofacetType {
    /// Parse the `distribution` parameter (case-insensitive), `default` when absent.
    pub fn from_props(props: &Properties, default: MicrofacetType) -> Result<MicrofacetType> {
        match props.string_opt("distribution")? {
            None => Ok(default),
            Some(s) => match s.to_lowercase().as_str() {
                "beckmann" => Ok(MicrofacetType::Beckmann),
                "ggx" => Ok(MicrofacetType::Ggx),
                _ => Err(props
                    .error("distribution", format!("invalid distribution \"{s}\", must be \"beckmann\" or \"ggx\""))),
            },
        }
    }
}

/// The microfacet parameters of `roughconductor` / `roughdielectric`: the distribution, a
/// (possibly textured) roughness per tangent direction, and the sampling technique.
#[derive(Clone, Debug)]
pub struct MicrofacetParams {
    /// The distribution (`distribution`, default `beckmann`).
    pub kind: MicrofacetType,
    /// `alpha_u` (or `alpha`), default 0.1.
    pub alpha_u: Texture,
    /// `alpha_v` (or `alpha`), default 0.1.
    pub alpha_v: Texture,
    /// True when a single `alpha` was given (both textures are the same).
    pub isotropic: bool,
    /// `sample_visible`, default true.
    pub sample_visible: bool,
}

impl MicrofacetParams {
    /// Read `distribution`, `alpha` or `alpha_u`+`alpha_v`, and `sample_visible` (Mitsuba's
    /// rules: `alpha` excludes `alpha_u`/`alpha_v`, which must come together).
    pub fn from_props(props: &Properties) -> Result<MicrofacetParams> {
        let kind = MicrofacetType::from_props(props, MicrofacetType::Beckmann)?;
        let sample_visible = props.bool("sample_visible", true)?;
        let (has_u, has_v) = (props.has("alpha_u"), props.has("alpha_v"));
        if has_u || has_v {
            if !(has_u && has_v) {
                let which = if has_u { "alpha_u" } else { "alpha_v" };
                return Err(props.error(which, "both 'alpha_u' and 'alpha_v' must be specified"));
            }
            if props.has("alpha") {
                return Err(props.error("alpha", "specify either 'alpha' or 'alpha_u'/'alpha_v'"));
            }
            let alpha_u = props.texture("alpha_u", Rgb::splat(0.1))?;
            let alpha_v = props.texture("alpha_v", Rgb::splat(0.1))?;
            Ok(MicrofacetParams { kind, alpha_u, alpha_v, isotropic: false, sample_visible })
        } else {
            let alpha = props.texture("alpha", Rgb::splat(0.1))?;
            Ok(MicrofacetParams { kind, alpha_u: alpha.clone(), alpha_v: alpha, isotropic: true, sample_visible })
        }
    }

    /// The distribution at `uv`.
    #[inline]
    pub fn at(&self, uv: Vec2) -> Microfacet {
        let au = self.alpha_u.eval_1(uv);
        let av = if self.isotropic { au } else { self.alpha_v.eval_1(uv) };
        Microfacet::new(self.kind, au, av, self.sample_visible)
    }
}

/// A microfacet distribution at one surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Microfacet {
    /// The distribution.
    pub kind: MicrofacetType,
    /// Roughness along the tangent (clamped to ≥ 1e-4).
    pub alpha_u: f32,
    /// Roughness along the bitangent (clamped to ≥ 1e-4).
    pub alpha_v: f32,
    /// Sample the distribution of visible normals (else D(m)·cos θm).
    pub sample_visible: bool,
}

/// 1/√π.
const INV_SQRT_PI: f32 = 0.564_189_6;

impl Microfacet {
    /// A distribution; roughness values below 1e-4 are clamped as Mitsuba does.
    #[inline]
    pub fn new(kind: MicrofacetType, alpha_u: f32, alpha_v: f32, sample_visible: bool) -> Microfacet {
        Microfacet { kind, alpha_u: alpha_u.max(1e-4), alpha_v: alpha_v.max(1e-4), sample_visible }
    }

    /// True when α_u = α_v.
    #[inline]
    pub fn is_isotropic(&self) -> bool {
        self.alpha_u == self.alpha_v
    }

    /// Scale both roughness values.
    #[inline]
    pub fn scale_alpha(&mut self, s: f32) {
        self.alpha_u *= s;
        self.alpha_v *= s;
    }

    /// D(m), the microfacet normal density (per projected area, so that ∫D cos θm dω = 1).
    #[inline]
    pub fn eval(&self, m: Vec3) -> f32 {
        let (au, av) = (self.alpha_u, self.alpha_v);
        let ct = m.z;
        let ct2 = ct * ct;
        let r = match self.kind {
            MicrofacetType::Beckmann => (-(sqr(m.x / au) + sqr(m.y / av)) / ct2).exp() / (PI * au * av * ct2 * ct2),
            MicrofacetType::Ggx => 1.0 / (PI * au * av * sqr(sqr(m.x / au) + sqr(m.y / av) + sqr(m.z))),
        };
        // Also rejects NaN and the lower hemisphere.
        if r * ct > 1e-20 {
            r
        } else {
            0.0
        }
    }

    /// Density of [`Microfacet::sample`] over normals (solid angle); `wi` matters only for
    /// visible-normal sampling.
    #[inline]
    pub fn pdf(&self, wi: Vec3, m: Vec3) -> f32 {
        let d = self.eval(m);
        if self.sample_visible {
            d * self.smith_g1_exact(wi, m) * wi.dot(m).abs() / wi.z
        } else {
            d * m.z
        }
    }

    /// Smith's separable shadowing–masking G(wi, wo, m) = G1(wi, m)·G1(wo, m).
    #[inline]
    pub fn g(&self, wi: Vec3, wo: Vec3, m: Vec3) -> f32 {
        self.smith_g1(wi, m) * self.smith_g1(wo, m)
    }

    /// Smith's masking for one direction (0 when `v` sees the back of the microfacet).
    #[inline]
    pub fn smith_g1(&self, v: Vec3, m: Vec3) -> f32 {
        self.g1(v, m, false)
    }

    /// The exact Smith term, for the density of visible-normal sampling. For Beckmann, Mitsuba's
    /// BSDF value uses a rational fit of G1 (≤ 0.35 % error; kept in `smith_g1` so images match
    /// Mitsuba's), but its visible-normal sampler draws from the exact distribution
    /// D(m)·G1(wi, m)·(wi·m)/cos θi, so the pdf must use the exact G1 to be the sampler's density.
    #[inline]
    pub fn smith_g1_exact(&self, v: Vec3, m: Vec3) -> f32 {
        self.g1(v, m, true)
    }

    /// smith_g1(wi) / smith_g1_exact(wi): the factor by which a visible-normal sample's weight
    /// differs from the cancellation G1(wi)/G1(wi) = 1 (exactly 1 for GGX).
    #[inline]
    pub fn visible_weight_correction(&self, wi: Vec3, m: Vec3) -> f32 {
        match self.kind {
            MicrofacetType::Ggx => 1.0,
            MicrofacetType::Beckmann => {
                let e = self.smith_g1_exact(wi, m);
                if e > 0.0 {
                    self.smith_g1(wi, m) / e
                } else {
                    0.0
                }
            }
        }
    }

    #[inline]
    fn g1(&self, v: Vec3, m: Vec3, exact: bool) -> f32 {
        if v.dot(m) * v.z <= 0.0 {
            return 0.0;
        }
        let xy_alpha_2 = sqr(self.alpha_u * v.x) + sqr(self.alpha_v * v.y);
        if xy_alpha_2 == 0.0 {
            return 1.0;
        }
        let tan_theta_alpha_2 = xy_alpha_2 / sqr(v.z);
        match self.kind {
            MicrofacetType::Beckmann => {
                let a = 1.0 / tan_theta_alpha_2.sqrt();
                if exact {
                    // 2 / (1 + erf(a) + e^(−a²)/(a√π))
                    if a >= 8.0 {
                        1.0
                    } else {
                        (2.0 / (1.0 + erf(a) + (-a * a).exp() / (a * std::f32::consts::PI.sqrt()))).min(1.0)
                    }
                } else if a >= 1.6 {
                    1.0
                } else {
                    // Mitsuba's rational fit.
                    let a2 = a * a;
                    (3.535 * a + 2.181 * a2) / (1.0 + 2.276 * a + 2.577 * a2)
                }
            }
            MicrofacetType::Ggx => 2.0 / (1.0 + (1.0 + tan_theta_alpha_2).sqrt()),
        }
    }

    /// Sample a microfacet normal; returns it with its density ([`Microfacet::pdf`]). `wi` must
    /// be in the upper hemisphere when sampling visible normals.
    pub fn sample(&self, wi: Vec3, u: Vec2) -> (Vec3, f32) {
        let (au, av) = (self.alpha_u, self.alpha_v);
        if !self.sample_visible {
            let (sin_phi, cos_phi, alpha_2) = if self.is_isotropic() {
                let (s, c) = (2.0 * PI * u.y).sin_cos();
                (s, c, au * au)
            } else {
                let ratio = av / au;
                let tmp = ratio * (2.0 * PI * u.y).tan();
                let cos_phi = (1.0 / (tmp * tmp + 1.0).sqrt()).copysign((u.y - 0.5).abs() - 0.25);
                let sin_phi = cos_phi * tmp;
                (sin_phi, cos_phi, 1.0 / (sqr(cos_phi / au) + sqr(sin_phi / av)))
            };
            let (cos_theta, pdf) = match self.kind {
                MicrofacetType::Beckmann => {
                    let cos_theta = 1.0 / (1.0 - alpha_2 * (1.0 - u.x).ln()).sqrt();
                    let c3 = (cos_theta * cos_theta * cos_theta).max(1e-20);
                    (cos_theta, (1.0 - u.x) / (PI * au * av * c3))
                }
                MicrofacetType::Ggx => {
                    let tan_theta_m_2 = alpha_2 * u.x / (1.0 - u.x);
                    let cos_theta = 1.0 / (1.0 + tan_theta_m_2).sqrt();
                    let temp = 1.0 + tan_theta_m_2 / alpha_2;
                    let c3 = (cos_theta * cos_theta * cos_theta).max(1e-20);
                    (cos_theta, 1.0 / (PI * au * av * c3 * temp * temp))
                }
            };
            let sin_theta = safe_sqrt(1.0 - cos_theta * cos_theta);
            (Vec3::new(cos_phi * sin_theta, sin_phi * sin_theta, cos_theta), pdf)
        } else {
            // Stretch wi to the α = 1 configuration.
            let wi_p = Vec3::new(au * wi.x, av * wi.y, wi.z).normalize();
            let (sin_phi, cos_phi) = sincos_phi(wi_p);
            let slope = self.sample_visible_11(wi_p.z, u);
            // Rotate and unstretch.
            let sx = (cos_phi * slope.x - sin_phi * slope.y) * au;
            let sy = (sin_phi * slope.x + cos_phi * slope.y) * av;
            let m = Vec3::new(-sx, -sy, 1.0).normalize();
            let pdf = self.eval(m) * self.smith_g1_exact(wi, m) * wi.dot(m).abs() / wi.z;
            (m, pdf)
        }
    }

    /// Visible-slope sampling for α = 1 and incident cosine `cos_theta_i`.
    fn sample_visible_11(&self, cos_theta_i: f32, u: Vec2) -> Vec2 {
        match self.kind {
            MicrofacetType::Beckmann => {
                // Numerical inversion of the visible-slope CDF in the erf domain (Jakob 2014).
                let tan_theta_i = safe_sqrt(1.0 - cos_theta_i * cos_theta_i) / cos_theta_i;
                let cot_theta_i = 1.0 / tan_theta_i;
                let maxval = erf(cot_theta_i);
                let u = u.clamp(Vec2::splat(1e-6), Vec2::splat(1.0 - 1e-6));
                // Initial guess: the analytic solution for θi = π/2.
                let mut x = maxval - (maxval + 1.0) * erf((-u.x.ln()).sqrt());
                let ux = u.x * (1.0 + maxval + INV_SQRT_PI * tan_theta_i * (-sqr(cot_theta_i)).exp());
                for _ in 0..3 {
                    let slope = erfinv(x);
                    let value = 1.0 + x + INV_SQRT_PI * tan_theta_i * (-sqr(slope)).exp() - ux;
                    let derivative = 1.0 - slope * tan_theta_i;
                    x -= value / derivative;
                }
                Vec2::new(erfinv(x), erfinv(2.0 * u.y - 1.0))
            }
            MicrofacetType::Ggx => {
                // Heitz 2018: a projected half-disk.
                let mut p = crate::warp::square_to_uniform_disk_concentric(u);
                let s = 0.5 * (1.0 + cos_theta_i);
                p.y = safe_sqrt(1.0 - p.x * p.x) * (1.0 - s) + p.y * s;
                let (x, y) = (p.x, p.y);
                let z = safe_sqrt(1.0 - x * x - y * y);
                let sin_theta_i = safe_sqrt(1.0 - cos_theta_i * cos_theta_i);
                let norm = 1.0 / (sin_theta_i * y + cos_theta_i * z);
                Vec2::new((cos_theta_i * y - sin_theta_i * z) * norm, x * norm)
            }
        }
    }
}

/// (sin φ, cos φ) of a direction, (0, 1) at the pole (Mitsuba's `Frame::sincos_phi`).
#[inline]
fn sincos_phi(v: Vec3) -> (f32, f32) {
    let sin_theta_2 = 1.0 - v.z * v.z;
    if sin_theta_2.abs() <= 4.0 * f32::EPSILON * 0.5 {
        return (0.0, 1.0);
    }
    let inv = 1.0 / sin_theta_2.sqrt();
    ((v.y * inv).clamp(-1.0, 1.0), (v.x * inv).clamp(-1.0, 1.0))
}

/// The error function (Chebyshev fit of erfc, Numerical Recipes; |relative error| < 1.2e-7,
/// evaluated in f32).
pub fn erf(x: f32) -> f32 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_2
        + t * (1.000_023_7
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_204 + t * (1.488_515_9 + t * (-0.822_152_2 + t * 0.170_872_77))))))));
    // exp underflows to 0 for large |x| (and t·0 = 0 at infinity), giving ±1.
    let r = 1.0 - t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        -r
    }
}

/// The inverse error function on (−1, 1) (Giles 2010, single-precision fit); ±∞ at ±1 and NaN
/// outside.
pub fn erfinv(x: f32) -> f32 {
    if x.is_nan() || x.abs() >= 1.0 {
        return if x.abs() == 1.0 { f32::INFINITY.copysign(x) } else { f32::NAN };
    }
    let mut w = -((1.0 - x) * (1.0 + x)).ln();
    let p = if w < 5.0 {
        w -= 2.5;
        let mut p = 2.810_226_4e-8;
        for c in [
            3.432_739_4e-7,
            -3.523_387_7e-6,
            -4.391_506_5e-6,
            2.185_808_7e-4,
            -1.253_725e-3,
            -4.177_681_6e-3,
            0.246_640_73,
            1.501_409_4,
        ] {
            p = c + p * w;
        }
        p
    } else {
        w = w.sqrt() - 3.0;
        let mut p = -2.002_142_6e-4;
        for c in [
            1.009_505_6e-4,
            1.349_343_2e-3,
            -3.673_428_4e-3,
            5.739_507_7e-3,
            -7.622_461_3e-3,
            9.438_870_5e-3,
            1.001_674,
            2.832_976_8,
        ] {
            p = c + p * w;
        }
        p
    };
    p * x
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton iteration on Pₙ, in f64).
pub fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    let m = n.div_ceil(2);
    for i in 0..m {
        let mut x = -((2 * i + 1) as f64 / (2 * n) as f64 * std::f64::consts::PI).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (p, d) = legendre_pd(n, x);
            dp = d;
            let step = p / d;
            x -= step;
            if step.abs() <= 4.0 * x.abs() * f64::EPSILON {
                break;
            }
        }
        let (_, d) = legendre_pd(n, x);
        if d.is_finite() {
            dp = d;
        }
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        nodes[i] = x;
        nodes[n - 1 - i] = -x;
        weights[i] = w;
        weights[n - 1 - i] = w;
    }
    if n % 2 == 1 {
        nodes[n / 2] = 0.0;
    }
    (nodes, weights)
}

/// Legendre polynomial Pₙ(x) and its derivative.
fn legendre_pd(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 2..=n {
        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
        p0 = p1;
        p1 = p2;
    }
    // P'ₙ = n (x Pₙ − Pₙ₋₁) / (x² − 1)
    (p1, n as f64 * (x * p1 - p0) / (x * x - 1.0))
}

/// Directional reflectance of a rough dielectric interface of relative IOR `eta`, seen from the
/// upper hemisphere along `wi`: ∫ f_r cos θo dωo, by Gauss–Legendre quadrature over the
/// visible-normal sampling square (Mitsuba's `eval_reflectance`).
pub fn eval_reflectance(distr: &Microfacet, wi: Vec3, eta: f32, gl: &(Vec<f64>, Vec<f64>)) -> f64 {
    let (nodes, weights) = gl;
    let mut result = 0.0f64;
    if wi.z <= 0.0 {
        return 0.0;
    }
    for (j, &ny) in nodes.iter().enumerate() {
        for (i, &nx) in nodes.iter().enumerate() {
            let node = Vec2::new((0.5 * nx + 0.5) as f32, (0.5 * ny + 0.5) as f32);
            let (m, _) = distr.sample(wi, node);
            let wo = reflect(wi, m);
            if wo.z <= 0.0 {
                continue;
            }
            let f = fresnel_dielectric(wi.dot(m), eta).0;
            let v = (distr.smith_g1(wo, m) * f) as f64;
            if v.is_finite() {
                result += v * weights[i] * weights[j] * 0.25;
            }
        }
    }
    result
}

/// Directional transmittance of a rough dielectric interface (same method as
/// [`eval_reflectance`]; Mitsuba's `eval_transmittance`).
pub fn eval_transmittance(distr: &Microfacet, wi: Vec3, eta: f32, gl: &(Vec<f64>, Vec<f64>)) -> f64 {
    let (nodes, weights) = gl;
    let mut result = 0.0f64;
    for (j, &ny) in nodes.iter().enumerate() {
        for (i, &nx) in nodes.iter().enumerate() {
            let node = Vec2::new((0.5 * nx + 0.5) as f32, (0.5 * ny + 0.5) as f32);
            let (m, _) = distr.sample(wi, node);
            let (f, cos_theta_t, _, eta_ti) = fresnel_dielectric(wi.dot(m), eta);
            let wo = refract(wi, m, cos_theta_t, eta_ti);
            if wo.z * wi.z >= 0.0 {
                continue;
            }
            let v = (distr.smith_g1(wo, m) * (1.0 - f)) as f64;
            if v.is_finite() {
                result += v * weights[i] * weights[j] * 0.25;
            }
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use chi2::{test_directions, Config};

    fn configs() -> Vec<Microfacet> {
        let mut v = Vec::new();
        for kind in [MicrofacetType::Beckmann, MicrofacetType::Ggx] {
            for vis in [true, false] {
                for (au, av) in [(0.5, 0.5), (0.2, 0.2), (0.05, 0.05), (0.3, 0.08)] {
                    v.push(Microfacet::new(kind, au, av, vis));
                }
            }
        }
        v
    }

    fn wis() -> [Vec3; 3] {
        let d = |deg: f32| {
            let t = deg.to_radians();
            Vec3::new(t.sin() * 0.8, t.sin() * 0.6, t.cos())
        };
        [Vec3::Z, d(45.0), d(85.0)]
    }

    #[test]
    fn erf_and_erfinv_are_accurate() {
        // Reference values of erf.
        for (x, e) in [
            (0.1f32, 0.112_462_916_0f64),
            (0.5, 0.520_499_877_8),
            (1.0, 0.842_700_792_9),
            (2.0, 0.995_322_265_0),
            (-1.5, -0.966_105_146_5),
        ] {
            assert!((erf(x) as f64 - e).abs() < 3e-7, "erf({x}) = {} vs {e}", erf(x));
        }
        for i in 1..200 {
            let y = -1.0 + 2.0 * i as f32 / 200.0;
            let x = erfinv(y);
            assert!((erf(x) - y).abs() < 2e-6 * (1.0 + y.abs()), "erf(erfinv({y})) = {}", erf(x));
        }
    }

    #[test]
    fn gauss_legendre_integrates_polynomials() {
        for n in [1usize, 2, 5, 32, 128] {
            let (x, w) = gauss_legendre(n);
            assert!((w.iter().sum::<f64>() - 2.0).abs() < 1e-12, "n {n}");
            // Exact up to degree 2n − 1.
            let deg = (2 * n - 1).min(30);
            let s: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(deg as i32 - (deg as i32 % 2))).sum();
            let d = (deg - deg % 2) as f64;
            assert!((s - 2.0 / (d + 1.0)).abs() < 1e-10, "n {n}: {s}");
        }
    }

    /// ∫ D(m) cos θm dω = 1 and, for every wi, ∫ pdf(wi, m) dω = 1: the normalisations the
    /// sampling densities rely on (midpoint rule in (φ, cos θ), independent of the samplers).
    #[test]
    fn distributions_are_normalised() {
        for d in configs() {
            for wi in wis() {
                let (nphi, nz) = (300, 2000);
                let (mut proj, mut vis, mut g1w) = (0.0f64, 0.0f64, 0.0f64);
                for j in 0..nz {
                    // Concentrate cells near the pole where narrow lobes live: z = 1 − t².
                    let t0 = j as f64 / nz as f64;
                    let t1 = (j + 1) as f64 / nz as f64;
                    let tm = 0.5 * (t0 + t1);
                    let z = 1.0 - tm * tm;
                    let dz = (t1 * t1 - t0 * t0).abs();
                    let s = (1.0 - z * z).max(0.0).sqrt();
                    for i in 0..nphi {
                        let phi = (i as f64 + 0.5) / nphi as f64 * 2.0 * std::f64::consts::PI;
                        let m = Vec3::new((s * phi.cos()) as f32, (s * phi.sin()) as f32, z as f32);
                        let dw = dz * 2.0 * std::f64::consts::PI / nphi as f64;
                        proj += d.eval(m) as f64 * z * dw;
                        vis += d.pdf(wi, m) as f64 * dw;
                        g1w += (d.eval(m) * d.smith_g1_exact(wi, m) * wi.dot(m).max(0.0)) as f64 * dw;
                    }
                }
                assert!((proj - 1.0).abs() < 5e-3, "{d:?}: ∫D cos = {proj}");
                assert!((vis - 1.0).abs() < 5e-3, "{d:?} wi {wi}: ∫pdf = {vis}");
                // Smith: ∫ G1(wi,m) max(0, wi·m) D(m) dm = cos θi (exact for GGX, approximate for
                // Mitsuba's rational Beckmann fit).
                let tol = if d.kind == MicrofacetType::Beckmann { 1e-2 } else { 5e-3 };
                assert!((g1w / wi.z as f64 - 1.0).abs() < tol, "{d:?} wi {wi}: {g1w} vs {}", wi.z);
            }
        }
    }

    /// χ² test of the normal samplers against their pdf.
    #[test]
    fn normal_sampling_chi2() {
        let cfgs = configs();
        let n = cfgs.len() * wis().len();
        for d in cfgs {
            for wi in wis() {
                let tol = 2e-3;
                let cfg = Config { sample_count: 200_000, test_count: n, integral_tolerance: tol, ..Config::default() };
                let r = test_directions(
                    &cfg,
                    |u| {
                        let (m, pdf) = d.sample(wi, Vec2::new(u[1], u[2]));
                        (pdf > 0.0).then(|| m.to_array())
                    },
                    |m| d.pdf(wi, Vec3::from_array(m)) as f64,
                );
                if let Err(e) = r {
                    panic!("{d:?} wi {wi}: {e}");
                }
            }
        }
    }

    #[test]
    fn sampled_pdf_matches_pdf() {
        let mut rng = chi2::Uniform::new(7);
        for d in configs() {
            for wi in wis() {
                for _ in 0..2000 {
                    let u = Vec2::new(rng.next_f32(), rng.next_f32());
                    let (m, pdf) = d.sample(wi, u);
                    if pdf > 0.0 {
                        let p = d.pdf(wi, m);
                        assert!((p - pdf).abs() <= 1e-3 * pdf, "{d:?}: {p} vs {pdf}");
                    }
                }
            }
        }
    }
}
