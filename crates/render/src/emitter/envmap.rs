//! Environment map emitter (`envmap`), with Mitsuba 3's meaning.
//!
//! | Parameter          | Type      | Meaning |
//! |--------------------|-----------|---------|
//! | `filename`         | string    | Latitude-longitude radiance image (OpenEXR, Radiance HDR, PNG, JPEG, …), relative to the XML file's folder. 8/16-bit images are sRGB-decoded. Required. |
//! | `scale`            | float     | Factor applied to the image's radiance. Default 1. |
//! | `to_world`         | transform | Emitter-to-world rotation (reflections and uniform scales are accepted; other linear maps are refused). Default identity. |
//! | `mis_compensation` | boolean   | Karlík et al. 2019: sample by luminance minus its mean (clamped at 0), leaving dim regions to BSDF sampling under MIS. Default `false`. |
//! | `sampling_weight`  | float     | Relative weight in light selection. Default 1. |
//!
//! Mapping (Mitsuba's `envmap.cpp`). In emitter space +Y is up. A unit direction `d` has
//! `u = atan2(d.x, −d.z) / 2π` (wrapped into [0,1)) and `v = acos(d.y) / π`, i.e. the image's top
//! row is straight up, the centre column (u = ½) looks along +Z and u = ¼ along +X; inversely
//! `d = (sin φ sin θ, cos θ, −cos φ sin θ)` with `φ = 2πu`, `θ = πv`. Radiance is bilinear in the
//! pixels: along u periodic with texel centres at `(x + ½)/W`; along v "align-corners", row `y` at
//! `v = y/(H−1)` (so the first and last rows sit exactly on the poles). Images smaller than 2×3
//! are padded by replicating their last row/column.
//!
//! Importance sampling follows Mitsuba: a piecewise-bilinear 2D distribution ([`Bilinear2D`],
//! the density of Mitsuba's `Hierarchical2D`) over a `(W+1) × H` vertex grid whose vertex `(j, y)`
//! holds the luminance of pixel `(j mod W, y)` times `sin θ_y`, shifted by half a texel in u so its
//! vertices sit on the pixel centres. The density per solid angle is
//! `p(s, t) / (2π² sin θ)`, exactly the density of the sampler, and it is positive wherever the
//! bilinear radiance is. One deviation: Mitsuba gives the pole rows weight `sin 0 = 0`, so
//! radiance interpolated from a bright pole row next to a black row would never be sampled; here
//! the pole rows get a small positive weight (¼ of the first ring's `sin θ`) instead.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::Result;
use crate::geometry::Ray;
use crate::math::{Mat3, Mat4, Vec2, Vec3, INV_PI, INV_TWO_PI, PI};
use crate::scene::properties::Properties;
use crate::spectrum::{luminance, Rgb};
use crate::texture::{load_rgb_image, RgbImage};
use crate::warp::{square_to_uniform_disk_concentric, Bilinear2D};

use super::{average, BoundingSphere, EmitterSample};

/// Weight of the pole rows in the sampling grid, relative to `sin θ` of the first ring.
const POLE_WEIGHT: f32 = 0.25;

/// Smallest `sin θ` used in the Jacobian (Mitsuba's `dr::Epsilon<float>`).
const MIN_SIN_THETA: f32 = 1.0 / 16_777_216.0;

/// An image-based environment light.
#[derive(Clone, Debug)]
pub struct EnvMap {
    data: Arc<EnvData>,
    /// The scene's bounding sphere.
    pub bsphere: BoundingSphere,
    /// Mitsuba's `sampling_weight`.
    pub sampling_weight: f32,
}

#[derive(Debug)]
struct EnvData {
    width: usize,
    height: usize,
    pixels: Vec<Rgb>,
    scale: f32,
    to_world: Mat3,
    to_local: Mat3,
    distr: Option<Bilinear2D>,
    /// ∫ L dω over the sphere (scale included).
    integral: Rgb,
    path: PathBuf,
}

/// Mitsuba's `direction_to_uv` for a unit emitter-space direction (θ by `atan2`, which is
/// accurate near the poles where `acos` is not).
#[inline]
fn direction_to_uv(v: Vec3) -> Vec2 {
    let sin_theta = (v.x * v.x + v.z * v.z).sqrt();
    Vec2::new(v.x.atan2(-v.z) * INV_TWO_PI, sin_theta.atan2(v.y) * INV_PI)
}

/// Mitsuba's `uv_to_direction`: the emitter-space direction and `sin θ`.
#[inline]
fn uv_to_direction(uv: Vec2) -> (Vec3, f32) {
    let (sin_t, cos_t) = (uv.y * PI).sin_cos();
    let (sin_p, cos_p) = (uv.x * 2.0 * PI).sin_cos();
    (Vec3::new(sin_p * sin_t, cos_t, -cos_p * sin_t), sin_t)
}

impl EnvMap {
    /// An environment map over a decoded linear image. `to_world` must be a rotation, possibly
    /// with a reflection and a uniform scale (see [`EnvMap::from_props`], which checks it); its
    /// translation is ignored.
    pub fn new(mut image: RgbImage, scale: f32, to_world: &Mat4, mis_compensation: bool) -> EnvMap {
        image.pad_to(2, 3);
        let (w, h) = (image.width as usize, image.height as usize);
        let (rot, inv) = rotation_part(to_world).unwrap_or((Mat3::IDENTITY, Mat3::IDENTITY));
        let pixels = image.data;

        // Luminance of the real pixels, optionally offset (MIS compensation).
        let lum: Vec<f32> = pixels.iter().map(|&c| luminance(c).max(0.0)).collect();
        let mut offset = 0.0f32;
        if mis_compensation {
            let mean = lum.iter().map(|&l| l as f64).sum::<f64>() / lum.len() as f64;
            let min = lum.iter().copied().fold(f32::INFINITY, f32::min);
            offset = mean as f32;
            if offset - min <= 0.01 * offset {
                offset = 0.0;
            }
        }
        // Vertex grid (W+1) × H, column W repeating column 0.
        let ring = (PI / (h - 1) as f32).sin();
        let mut grid = Vec::with_capacity((w + 1) * h);
        for y in 0..h {
            let s =
                if y == 0 || y == h - 1 { POLE_WEIGHT * ring } else { (y as f32 * PI / (h - 1) as f32).sin().max(0.0) };
            for j in 0..=w {
                grid.push((lum[y * w + j % w] - offset).max(0.0) * s);
            }
        }
        let distr = Bilinear2D::new(w + 1, h, &grid).filter(|d| d.integral() > 0.0 && scale != 0.0);

        let integral = integrate_bilinear(&pixels, w, h) * scale;
        EnvMap {
            data: Arc::new(EnvData {
                width: w,
                height: h,
                pixels,
                scale,
                to_world: rot,
                to_local: inv,
                distr,
                integral,
                path: PathBuf::new(),
            }),
            bsphere: BoundingSphere::UNIT,
            sampling_weight: 1.0,
        }
    }

    /// Build from an `<emitter type="envmap">` element.
    pub fn from_props(props: &Properties) -> Result<EnvMap> {
        let filename =
            props.string_opt("filename")?.ok_or_else(|| props.plugin_error("the 'filename' parameter is required"))?;
        let scale = props.float("scale", 1.0)?;
        if !scale.is_finite() {
            return Err(props.error("scale", "must be finite"));
        }
        let to_world = props.transform("to_world")?;
        if rotation_part(&to_world).is_none() {
            return Err(props.error(
                "to_world",
                "must be a rotation (optionally with a reflection or uniform scale) for an environment map",
            ));
        }
        let mis = props.bool("mis_compensation", false)?;
        let path = crate::texture::bitmap::resolve_path(props, &filename);
        let image = load_rgb_image(&path).map_err(|e| props.error("filename", e.to_string()))?;
        let mut env = EnvMap::new(image, scale, &to_world, mis);
        if let Some(d) = Arc::get_mut(&mut env.data) {
            d.path = path;
        }
        Ok(env)
    }

    /// The image file (empty for in-memory images).
    pub fn path(&self) -> &Path {
        &self.data.path
    }

    /// Image resolution (after padding).
    pub fn resolution(&self) -> (usize, usize) {
        (self.data.width, self.data.height)
    }

    /// ∫ L dω over the whole sphere (of the bilinear radiance, `scale` included).
    pub fn radiance_integral(&self) -> Rgb {
        self.data.integral
    }

    /// Bilinear radiance at lat-long `uv` (u wraps, v clamps), times `scale`.
    fn eval_uv(&self, uv: Vec2) -> Rgb {
        let e = &*self.data;
        if !uv.is_finite() {
            return Rgb::ZERO;
        }
        let u = uv.x - uv.x.floor();
        let v = uv.y.clamp(0.0, 1.0);
        let x = u * e.width as f32 - 0.5;
        let y = v * (e.height - 1) as f32;
        let x0 = x.floor();
        let y0 = y.floor().min((e.height - 1) as f32);
        let (fx, fy) = (x - x0, y - y0);
        let w = e.width as i64;
        let xa = (x0 as i64).rem_euclid(w) as usize;
        let xb = (x0 as i64 + 1).rem_euclid(w) as usize;
        let ya = y0 as usize;
        let yb = (ya + 1).min(e.height - 1);
        let p = |x: usize, y: usize| e.pixels[y * e.width + x];
        let c0 = p(xa, ya) * (1.0 - fx) + p(xb, ya) * fx;
        let c1 = p(xa, yb) * (1.0 - fx) + p(xb, yb) * fx;
        (c0 * (1.0 - fy) + c1 * fy) * e.scale
    }

    /// World direction → unit emitter-space direction.
    #[inline]
    fn to_local(&self, d: Vec3) -> Option<Vec3> {
        let v = (self.data.to_local * d).normalize_or_zero();
        (v != Vec3::ZERO && v.is_finite()).then_some(v)
    }

    /// Radiance arriving from world direction `d` (the direction a ray travels to escape).
    pub fn eval(&self, d: Vec3) -> Rgb {
        match self.to_local(d) {
            Some(v) => self.eval_uv(direction_to_uv(v)),
            None => Rgb::ZERO,
        }
    }

    /// Half a texel in u: the sampling grid's vertices sit on the pixel centres.
    #[inline]
    fn half_texel(&self) -> f32 {
        0.5 / self.data.width as f32
    }

    /// Sample a local direction: (world direction, solid-angle pdf, radiance).
    fn sample_local(&self, u: Vec2) -> Option<(Vec3, f32, Rgb)> {
        let distr = self.data.distr.as_ref()?;
        let (st, pdf_uv) = distr.sample(u)?;
        let uv = Vec2::new(st.x + self.half_texel(), st.y);
        let (v, sin_theta) = uv_to_direction(uv);
        let pdf = pdf_uv / (2.0 * PI * PI * sin_theta.max(MIN_SIN_THETA));
        if !(pdf > 0.0 && pdf.is_finite()) {
            return None;
        }
        let d = (self.data.to_world * v).normalize_or_zero();
        if d == Vec3::ZERO {
            return None;
        }
        Some((d, pdf, self.eval_uv(uv)))
    }

    /// Importance-sample a direction toward the environment.
    pub fn sample_direction(&self, ref_p: Vec3, u: Vec2) -> Option<EmitterSample> {
        let (d, pdf, l) = self.sample_local(u)?;
        let far = self.bsphere.far_distance(ref_p);
        Some(EmitterSample { d, dist: f32::INFINITY, p: ref_p + d * far, n: -d, pdf, is_delta: false, weight: l / pdf })
    }

    /// Solid-angle density of `sample_direction` for world direction `d`.
    pub fn pdf_direction(&self, d: Vec3) -> f32 {
        let (Some(distr), Some(v)) = (self.data.distr.as_ref(), self.to_local(d)) else {
            return 0.0;
        };
        let uv = direction_to_uv(v);
        let mut s = uv.x - self.half_texel();
        s -= s.floor();
        let st = Vec2::new(s.clamp(0.0, 1.0), uv.y);
        let sin_theta = (v.x * v.x + v.z * v.z).sqrt().max(MIN_SIN_THETA);
        distr.pdf(st) / (2.0 * PI * PI * sin_theta)
    }

    /// Flux through a disk of the bounding radius: π R² ∫ L dω (channel average).
    pub fn power(&self) -> f32 {
        let r = self.bsphere.radius;
        PI * r * r * average(self.data.integral)
    }

    /// A photon: an importance-sampled direction, entering through the bounding sphere's disk
    /// perpendicular to it; weight `π R² L / pdf`.
    pub fn sample_ray(&self, u_pos: Vec2, u_dir: Vec2) -> Option<(Ray, Rgb)> {
        let (d, pdf, l) = self.sample_local(u_dir)?;
        let w = -d;
        let o = self.bsphere.disk_origin(w, square_to_uniform_disk_concentric(u_pos));
        let r = self.bsphere.radius;
        Some((Ray::new(o, w), l * (PI * r * r / pdf)))
    }
}

/// The rotation part of an affine map whose linear part is orthogonal up to a uniform scale:
/// `(R, R⁻¹ = Rᵀ)`, or `None` for any other (or a degenerate) map.
fn rotation_part(m: &Mat4) -> Option<(Mat3, Mat3)> {
    let a = Mat3::from_mat4(*m);
    let det = a.determinant();
    if !(det.is_finite() && det.abs() > 1e-12) {
        return None;
    }
    let s = det.abs().cbrt();
    let r = a * (1.0 / s);
    let rtr = r.transpose() * r;
    let err = (rtr - Mat3::IDENTITY).to_cols_array().iter().fold(0.0f32, |e, x| e.max(x.abs()));
    if err > 1e-3 {
        return None;
    }
    Some((r, r.transpose()))
}

/// ∫ L dω of the bilinear lat-long radiance: exact in u (the periodic interpolant integrates to
/// the row mean) and in v (closed form of ∫ linear × sin θ over each row interval).
fn integrate_bilinear(pixels: &[Rgb], w: usize, h: usize) -> Rgb {
    let row_mean = |y: usize| -> [f64; 3] {
        let mut a = [0f64; 3];
        for p in &pixels[y * w..(y + 1) * w] {
            a[0] += p.x as f64;
            a[1] += p.y as f64;
            a[2] += p.z as f64;
        }
        a.map(|v| v / w as f64)
    };
    let a = std::f64::consts::PI / (h - 1) as f64;
    let mut total = [0f64; 3];
    for y in 0..h - 1 {
        let t0 = y as f64 * a;
        let t1 = t0 + a;
        // ∫₀¹ sin(t0 + a f) df and ∫₀¹ f sin(t0 + a f) df.
        let i0 = (t0.cos() - t1.cos()) / a;
        let i1 = -t1.cos() / a + (t1.sin() - t0.sin()) / (a * a);
        let (m0, m1) = (row_mean(y), row_mean(y + 1));
        for c in 0..3 {
            total[c] += (m0[c] * (i0 - i1) + m1[c] * i1) / (h - 1) as f64;
        }
    }
    let k = 2.0 * std::f64::consts::PI * std::f64::consts::PI;
    Rgb::new((total[0] * k) as f32, (total[1] * k) as f32, (total[2] * k) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emitter::Emitter;
    use crate::error::Location;
    use crate::scene::properties::Value;
    use chi2::{test_directions, Config, Uniform};

    /// 16 × 8 image: rows 0–1 and the bottom row black (the north cap and south pole are a zero
    /// region), a black block, a bright coloured spot, a coloured gradient elsewhere.
    fn test_image() -> RgbImage {
        let (w, h) = (16u32, 8u32);
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let mut c = Rgb::new(0.5 + 0.1 * x as f32, 1.0 + 0.2 * y as f32, 2.0 - 0.1 * x as f32);
                if y <= 1 || y == h - 1 || ((10..13).contains(&x) && (3..6).contains(&y)) {
                    c = Rgb::ZERO;
                }
                if (x, y) == (4, 4) {
                    c = Rgb::new(80.0, 40.0, 20.0);
                }
                data.push(c);
            }
        }
        RgbImage { width: w, height: h, data, grey: false }
    }

    fn chi2_env(e: &EnvMap) {
        let cfg = Config { sample_count: 500_000, test_count: 2, ..Config::default() };
        let p = Vec3::new(0.1, 0.2, -0.3);
        test_directions(
            &cfg,
            |u| e.sample_direction(p, Vec2::new(u[0], u[1])).map(|s| s.d.to_array()),
            |d| e.pdf_direction(Vec3::from_array(d)) as f64,
        )
        .unwrap();
    }

    #[test]
    fn chi2_direction_sampling() {
        chi2_env(&EnvMap::new(test_image(), 1.0, &Mat4::IDENTITY, false));
    }

    #[test]
    fn chi2_direction_sampling_rotated_and_mirrored() {
        let m = Mat4::from_rotation_x(0.7) * Mat4::from_rotation_y(-1.1) * Mat4::from_scale(Vec3::new(-2.0, 2.0, 2.0));
        chi2_env(&EnvMap::new(test_image(), 3.0, &m, false));
    }

    #[test]
    fn direction_to_uv_convention() {
        // One distinct value per column, constant along rows: value(x) = x + 1.
        let (w, h) = (8u32, 5u32);
        let data = (0..h).flat_map(|_| (0..w).map(|x| Rgb::splat(x as f32 + 1.0))).collect();
        let e = EnvMap::new(RgbImage { width: w, height: h, data, grey: true }, 1.0, &Mat4::IDENTITY, false);
        let col = |x: f32| -> f32 {
            // Periodic linear interpolation of x + 1 at column coordinate x.
            let x0 = x.floor();
            let f = x - x0;
            let a = (x0 as i64).rem_euclid(w as i64) as f32 + 1.0;
            let b = (x0 as i64 + 1).rem_euclid(w as i64) as f32 + 1.0;
            a * (1.0 - f) + b * f
        };
        // u = ¼ along +X, ½ along +Z, ¾ along −X, 0 along −Z; column coordinate u·W − ½.
        for (d, u) in [(Vec3::X, 0.25f32), (Vec3::Z, 0.5), (-Vec3::X, 0.75), (-Vec3::Z, 0.0)] {
            let got = e.eval(d).x;
            assert!((got - col(u * w as f32 - 0.5)).abs() < 1e-5, "{d:?}: {got}");
        }
        // −Z sits between the last and the first column: (8 + 1)/2.
        assert!((e.eval(-Vec3::Z).x - 4.5).abs() < 1e-5);
        // Rows: align-corners in v. A row-only image: value(y) = 10y.
        let data = (0..h).flat_map(|y| (0..w).map(move |_| Rgb::new(10.0 * y as f32, 0.0, 1.0))).collect();
        let e = EnvMap::new(RgbImage { width: w, height: h, data, grey: false }, 2.0, &Mat4::IDENTITY, false);
        assert!((e.eval(Vec3::Y).x - 0.0).abs() < 1e-5); // top row, straight up
        assert!((e.eval(-Vec3::Y).x - 2.0 * 40.0).abs() < 1e-4); // bottom row (scale 2)
        assert!((e.eval(Vec3::X).x - 2.0 * 20.0).abs() < 1e-4); // horizon = row (H−1)/2 = 2
                                                                // θ = 60°: v = 1/3, row coordinate 4/3 → 13.33…, times 2.
        let d = Vec3::new(0.0, 0.5, -(0.75f32).sqrt());
        assert!((e.eval(d).x - 2.0 * 40.0 / 3.0).abs() < 1e-3, "{}", e.eval(d).x);
        // to_world rotates the map: a rotation by 90° about X takes local +Y (the top row) to +Z.
        let rot = EnvMap::new(
            RgbImage {
                width: w,
                height: h,
                data: (0..h).flat_map(|y| (0..w).map(move |_| Rgb::splat(10.0 * y as f32))).collect(),
                grey: true,
            },
            1.0,
            &Mat4::from_rotation_x(std::f32::consts::FRAC_PI_2),
            false,
        );
        assert!(rot.eval(Vec3::Z).x.abs() < 1e-4);
        assert!((rot.eval(-Vec3::Z).x - 40.0).abs() < 1e-3);
        assert!((rot.eval(Vec3::Y).x - 20.0).abs() < 1e-3);
    }

    /// ∫ L dω by the row-mean formula with a fine numerical quadrature in θ, independent of the
    /// emitter's closed form.
    fn reference_integral(img: &RgbImage, scale: f32) -> Rgb {
        let (w, h) = (img.width as usize, img.height as usize);
        let mean = |y: usize| img.data[y * w..(y + 1) * w].iter().fold(Rgb::ZERO, |a, &p| a + p) / w as f32;
        let n = 20_000;
        let mut acc = [0f64; 3];
        for k in 0..n {
            let v = (k as f64 + 0.5) / n as f64;
            let yf = v * (h - 1) as f64;
            let y0 = (yf.floor() as usize).min(h - 2);
            let f = (yf - y0 as f64) as f32;
            let m = mean(y0) * (1.0 - f) + mean(y0 + 1) * f;
            let jac = 2.0 * std::f64::consts::PI.powi(2) * (std::f64::consts::PI * v).sin() / n as f64;
            acc[0] += m.x as f64 * jac;
            acc[1] += m.y as f64 * jac;
            acc[2] += m.z as f64 * jac;
        }
        Rgb::new(acc[0] as f32, acc[1] as f32, acc[2] as f32) * scale
    }

    fn mc_check(e: &EnvMap, img: &RgbImage, scale: f32) {
        let reference = reference_integral(img, scale);
        assert!(
            (e.radiance_integral() - reference).abs().max_element() < 1e-3 * reference.max_element(),
            "{:?} vs {reference:?}",
            e.radiance_integral()
        );
        // E[L/pdf] over importance samples = ∫ L dω; weight and pdf agree with eval/pdf_direction.
        let mut rng = Uniform::new(99);
        let n = 400_000;
        let (mut sum, mut sum2) = (Rgb::ZERO.as_dvec3(), Rgb::ZERO.as_dvec3());
        for _ in 0..n {
            let u = Vec2::new(rng.next_f32(), rng.next_f32());
            let Some(s) = e.sample_direction(Vec3::ZERO, u) else {
                continue;
            };
            let l = e.eval(s.d);
            let pdf = e.pdf_direction(s.d);
            assert!(pdf > 0.0 && (pdf - s.pdf).abs() <= 2e-3 * s.pdf + 1e-6, "pdf {pdf} vs {}", s.pdf);
            assert!((s.weight * s.pdf - l).abs().max_element() <= 2e-3 * l.max_element() + 1e-5);
            let x = s.weight.as_dvec3();
            sum += x;
            sum2 += x * x;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        let se = (var / n as f64).map(|v| v.max(0.0).sqrt());
        let r = reference.as_dvec3();
        for c in 0..3 {
            assert!(
                (mean[c] - r[c]).abs() <= 5.0 * se[c] + 1e-4 * r[c],
                "channel {c}: MC {} ± {} vs {}",
                mean[c],
                se[c],
                r[c]
            );
        }
    }

    #[test]
    fn eval_pdf_consistency_monte_carlo() {
        let img = test_image();
        let e = EnvMap::new(img.clone(), 1.5, &Mat4::from_rotation_z(0.4), false);
        mc_check(&e, &img, 1.5);
    }

    #[test]
    fn bright_pole_row_is_still_sampled() {
        // Bright top row above a black image: Mitsuba's sin θ = 0 pole weight would leave the
        // radiance just below the pole unsampled; here it must have a positive density.
        let (w, h) = (8u32, 6u32);
        let data = (0..h)
            .flat_map(|y| (0..w).map(move |x| if y == 0 { Rgb::new(5.0 + x as f32, 1.0, 1.0) } else { Rgb::ZERO }))
            .collect();
        let img = RgbImage { width: w, height: h, data, grey: false };
        let e = EnvMap::new(img.clone(), 1.0, &Mat4::IDENTITY, false);
        let d = Vec3::new(0.1, 0.99, 0.05).normalize();
        assert!(e.eval(d).x > 0.0 && e.pdf_direction(d) > 0.0);
        mc_check(&e, &img, 1.0);
    }

    #[test]
    fn pdf_is_zero_only_where_radiance_is_zero() {
        let e = EnvMap::new(test_image(), 1.0, &Mat4::IDENTITY, false);
        let mut rng = Uniform::new(5);
        let (mut zero, mut lit) = (0, 0);
        for _ in 0..100_000 {
            let d = crate::warp::square_to_uniform_sphere(Vec2::new(rng.next_f32(), rng.next_f32()));
            let l = e.eval(d);
            let p = e.pdf_direction(d);
            assert!(p.is_finite() && p >= 0.0);
            if l.max_element() > 0.0 {
                assert!(p > 0.0, "radiance {l:?} but pdf 0 at {d:?}");
                lit += 1;
            } else {
                assert_eq!(p, 0.0, "pdf {p} where radiance is zero at {d:?}");
                zero += 1;
            }
        }
        assert!(zero > 1000 && lit > 1000);
    }

    #[test]
    fn from_props_power_photons_and_errors() {
        let dir = crate::texture::image_io::tests::scratch_dir("envmap");
        let f = |x: usize, y: usize| (1.0 + x as f32, 0.5, if y == 1 { 4.0 } else { 0.25 });
        exr::prelude::write_rgb_file(dir.join("sky.exr"), 4, 3, f).unwrap();
        let mut props = Properties::new("envmap", Location::new(dir.join("scene.xml"), Some(2)));
        props.set("filename", Value::String("sky.exr".into()), Some(3)).unwrap();
        props.set("scale", Value::Float(2.0), Some(4)).unwrap();
        let mut e = Emitter::from_props(&props, None).unwrap();
        props.check_unused().unwrap();
        assert!(e.is_environment() && !e.is_delta());
        // Horizon along +X: u = ¼ → column coordinate 0.5 → between columns 0 and 1; row 1.
        let c = e.eval_environment(Vec3::X);
        assert!((c - Rgb::new(2.0 * 1.5, 1.0, 8.0)).abs().max_element() < 1e-4, "{c:?}");
        let Emitter::EnvMap(env) = &e else { panic!() };
        let integral = env.radiance_integral();
        assert!((e.power(&[]) - PI * average(integral)).abs() < 1e-3 * e.power(&[]));
        let mut b = crate::math::Aabb::EMPTY;
        b.expand(Vec3::splat(-1.0));
        b.expand(Vec3::splat(1.0));
        e.set_scene_bounds(&b);
        let r = 3f32.sqrt() * (1.0 + crate::emitter::RAY_EPSILON);
        assert!((e.power(&[]) - PI * r * r * average(integral)).abs() < 1e-3 * e.power(&[]));
        // Photons: direction opposite a sampled light direction, origin on the disk; the mean
        // weight estimates the flux π R² ∫ L dω.
        let mut rng = Uniform::new(8);
        let mut sum = Rgb::ZERO.as_dvec3();
        let n = 100_000;
        for _ in 0..n {
            let up = Vec2::new(rng.next_f32(), rng.next_f32());
            let ud = Vec2::new(rng.next_f32(), rng.next_f32());
            let (ray, w) = e.sample_ray(&[], up, ud).unwrap();
            assert!(((ray.o).dot(ray.d) + r).abs() < 1e-3 * r);
            assert!((ray.o - ray.d * ray.o.dot(ray.d)).length() <= r * (1.0 + 1e-4));
            sum += w.as_dvec3();
        }
        let flux = (sum / n as f64).as_vec3();
        let want = integral * (PI * r * r);
        assert!((flux - want).abs().max_element() < 0.02 * want.max_element(), "{flux:?} vs {want:?}");

        // Errors: missing file, non-rotation to_world.
        let mut bad = Properties::new("envmap", Location::new(dir.join("scene.xml"), Some(2)));
        bad.set("filename", Value::String("nope.hdr".into()), Some(3)).unwrap();
        let msg = Emitter::from_props(&bad, None).unwrap_err().to_string();
        assert!(msg.contains("nope.hdr"), "{msg}");
        let mut bad = Properties::new("envmap", Location::new(dir.join("scene.xml"), Some(2)));
        bad.set("filename", Value::String("sky.exr".into()), Some(3)).unwrap();
        bad.set("to_world", Value::Transform(Mat4::from_scale(Vec3::new(1.0, 2.0, 1.0))), Some(4)).unwrap();
        assert!(Emitter::from_props(&bad, None).is_err());
    }

    #[test]
    fn black_map_and_mis_compensation() {
        let black = RgbImage { width: 4, height: 3, data: vec![Rgb::ZERO; 12], grey: true };
        let e = EnvMap::new(black, 1.0, &Mat4::IDENTITY, false);
        assert!(e.sample_direction(Vec3::ZERO, Vec2::splat(0.5)).is_none());
        assert_eq!(e.pdf_direction(Vec3::Y), 0.0);
        assert_eq!(e.power(), 0.0);
        // With MIS compensation the dim regions get no samples but the sampler stays consistent.
        let img = test_image();
        let e = EnvMap::new(img, 1.0, &Mat4::IDENTITY, true);
        let s = e.sample_direction(Vec3::ZERO, Vec2::new(0.3, 0.6)).unwrap();
        assert!((e.pdf_direction(s.d) - s.pdf).abs() < 2e-3 * s.pdf);
        chi2_env(&e);
    }

    #[test]
    fn tiny_images_are_padded() {
        let one = RgbImage { width: 1, height: 1, data: vec![Rgb::new(1.0, 2.0, 3.0)], grey: false };
        let e = EnvMap::new(one.clone(), 1.0, &Mat4::IDENTITY, false);
        assert_eq!(e.resolution(), (2, 3));
        assert!((e.eval(Vec3::new(0.3, -0.4, 0.5).normalize()) - Rgb::new(1.0, 2.0, 3.0)).abs().max_element() < 1e-5);
        // A constant map integrates to 4π L.
        assert!((e.radiance_integral() - Rgb::new(1.0, 2.0, 3.0) * 4.0 * PI).abs().max_element() < 1e-3);
    }
}
