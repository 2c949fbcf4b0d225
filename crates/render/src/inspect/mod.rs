//! The distribution inspector: what a guided integrator learnt at one pixel, next to the truth.
//!
//! At the first non-delta vertex seen through a pixel (delta bounces are followed), the
//! inspector evaluates on two grids of directions in the vertex's frame (z = the shading normal
//! on the camera's side) — the equal-area Lambert disk of the hemisphere and a latitude-longitude
//! map of the sphere — the learnt incident-radiance distribution, the BSDF lobe mixture, their
//! product after reduction, the density the integrator samples, and the ground truth computed by
//! brute force: incident radiance (split into the emission seen directly and the rest) times the
//! BSDF and the cosine, averaged over many path-traced samples per direction pixel. This is what
//! Herholz et al. 2016's figures show to explain where a guide helps or fails.

pub mod field;

pub use field::{AtVertex, CacheRecord, Density, InspectField, LearntField, RecordKind};
#[cfg(test)]
mod tests;
pub mod truth;
pub mod views;

use rayon::prelude::*;

use crate::bsdf::{flags, TransportMode};
use crate::error::{Error, Result};
use crate::geometry::SurfaceInteraction;
use crate::integrator::path::PathSettings;
use crate::integrator::{check_cancel, Cancel};
use crate::math::{Frame, Vec2, Vec3};
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::spectrum::luminance;
use truth::{Quantity, Truth};
pub use views::View;

/// Largest side of a view, in pixels.
pub const MAX_VIEW_SIDE: u32 = 4096;

/// Most brute-force samples per direction pixel.
pub const MAX_TRUTH_SPP: u32 = 1 << 20;

/// Most delta bounces followed from the camera before giving up.
const MAX_DELTA_BOUNCES: u32 = 32;

/// The vertex the inspector looks at.
#[derive(Clone, Copy, Debug)]
pub struct InspectVertex {
    /// The pixel it is seen through.
    pub pixel: (u32, u32),
    /// The surface point.
    pub si: SurfaceInteraction,
    /// Bounces before it (0: seen directly; more after delta reflections or refractions).
    pub depth: u32,
    /// Index of its material.
    pub bsdf: u32,
    /// The pictures' frame (world): the shading frame turned to the side the camera path
    /// arrives from, kept right-handed (s, ±t, ±n).
    pub frame: Frame,
}

impl InspectVertex {
    /// The normal on the arriving side (the frame's z).
    pub fn normal(&self) -> Vec3 {
        self.frame.n
    }
}

/// The first non-delta vertex seen through the centre of `pixel`, following delta lobes (each
/// chosen with the BSDF's own probabilities from a sampler seeded by `seed`) for at most
/// `max_depth` segments (−1: no limit).
pub fn find_vertex(scene: &Scene, pixel: (u32, u32), max_depth: i32, seed: u64) -> Result<InspectVertex> {
    let (w, h) = (scene.film.width, scene.film.height);
    if pixel.0 >= w || pixel.1 >= h {
        return Err(Error::msg(format!("pixel ({}, {}) is outside the {w}×{h} image", pixel.0, pixel.1)));
    }
    let mut ray =
        scene.camera.generate_ray(Vec2::new((pixel.0 as f32 + 0.5) / w as f32, (pixel.1 as f32 + 0.5) / h as f32));
    let mut sampler = Sampler::for_pixel_sample(seed, pixel.1 as u64 * w as u64 + pixel.0 as u64, 0);
    for depth in 0..MAX_DELTA_BOUNCES {
        if max_depth >= 0 && depth as i32 + 1 >= max_depth {
            return Err(Error::msg(format!(
                "pixel ({}, {}): the path reaches max_depth before a non-delta surface",
                pixel.0, pixel.1
            )));
        }
        let Some(si) = scene.intersect(&ray) else {
            return Err(Error::msg(format!(
                "pixel ({}, {}) sees no surface{}",
                pixel.0,
                pixel.1,
                if depth > 0 { " after its delta bounces" } else { "" }
            )));
        };
        let bsdf_index = scene.shapes[si.shape as usize].bsdf;
        let bsdf = &scene.bsdfs[bsdf_index as usize];
        if bsdf.flags() & flags::SMOOTH != 0 {
            let frame = if si.wi.z >= 0.0 { si.sh } else { Frame { s: si.sh.s, t: -si.sh.t, n: -si.sh.n } };
            return Ok(InspectVertex { pixel, si, depth, bsdf: bsdf_index, frame });
        }
        let u1 = sampler.next_1d();
        let u2 = sampler.next_2d();
        let Some(bs) = bsdf.sample(TransportMode::Radiance, si.uv, si.wi, u1, u2) else {
            return Err(Error::msg(format!(
                "pixel ({}, {}): the path is absorbed at a delta surface",
                pixel.0, pixel.1
            )));
        };
        ray = si.spawn_ray(si.sh.to_world(bs.wo));
    }
    Err(Error::msg(format!("pixel ({}, {}): more than {MAX_DELTA_BOUNCES} delta bounces", pixel.0, pixel.1)))
}

/// How finely and how long the inspector looks.
#[derive(Clone, Debug, PartialEq)]
pub struct InspectSettings {
    /// Pixels per side of the disk view.
    pub disk_size: u32,
    /// Columns and rows of the latitude-longitude view.
    pub latlong: (u32, u32),
    /// Brute-force path samples per direction pixel.
    pub truth_spp: u32,
    /// Seed of the brute force (and of the delta bounces followed).
    pub seed: u64,
}

impl Default for InspectSettings {
    fn default() -> Self {
        InspectSettings { disk_size: 64, latlong: (128, 64), truth_spp: 256, seed: 0 }
    }
}

/// One pictured distribution over a view.
#[derive(Clone, Debug)]
pub struct Map {
    /// Short name (`learnt`, `bsdf_mixture`, `bsdf`, `product`, `sampling`, `truth_radiance`,
    /// `truth_radiance_all`, `truth_product`, `truth_full`).
    pub name: &'static str,
    /// What it shows, for a picture's title.
    pub title: String,
    /// The view.
    pub view: View,
    /// Density per steradian (every map integrates to 1 over the sphere, or less where it has
    /// no mass), row-major; NaN outside the view's domain.
    pub values: Vec<f32>,
}

/// The weighted Pearson correlation of two maps over one view.
#[derive(Clone, Debug)]
pub struct Correlation {
    /// The first map's name.
    pub a: &'static str,
    /// The second map's name.
    pub b: &'static str,
    /// The view (`disk`: equal-area pixels of the hemisphere; `latlong`: the sphere, pixels
    /// weighted by their solid angle).
    pub view: View,
    /// The correlation in [−1, 1] (NaN when a map is constant).
    pub value: f64,
}

/// What the inspector found at one pixel.
#[derive(Clone, Debug)]
pub struct Inspection {
    /// The vertex.
    pub vertex: InspectVertex,
    /// The record (or `ppg` leaf) its guide came from, if any.
    pub record: Option<CacheRecord>,
    /// Its index among [`InspectField::records`].
    pub record_index: Option<u32>,
    /// The probability of BSDF sampling at the vertex (1 where it is not guided).
    pub bsdf_fraction: f32,
    /// How the vertex is sampled, in words.
    pub guide: String,
    /// The maps, for both views (disk first).
    pub maps: Vec<Map>,
    /// Agreement of the learnt maps with the truth, and of the truth's halves with each other.
    pub correlations: Vec<Correlation>,
    /// Brute-force samples per direction pixel.
    pub truth_spp: u32,
    /// Which truth the learnt field is meant to match, in words.
    pub target: String,
    /// Remarks (no record here, diffuse material, …).
    pub notes: Vec<String>,
}

impl Inspection {
    /// The map `name` over `view`.
    pub fn map(&self, name: &str, view: &str) -> Option<&Map> {
        self.maps.iter().find(|m| m.name == name && m.view.name() == view)
    }

    /// The correlation of maps `a` and `b` over `view`.
    pub fn correlation(&self, a: &str, b: &str, view: &str) -> Option<f64> {
        self.correlations.iter().find(|c| c.a == a && c.b == b && c.view.name() == view).map(|c| c.value)
    }
}

/// Look at the vertex seen through `pixel` with the learnt `field`: see the module docs.
/// `progress` receives the fraction of the brute force done.
pub fn inspect(
    scene: &Scene,
    field: &LearntField,
    pixel: (u32, u32),
    settings: &InspectSettings,
    progress: &(dyn Fn(f64) + Sync),
) -> Result<Inspection> {
    let sizes = [settings.disk_size, settings.latlong.0, settings.latlong.1];
    if sizes.iter().any(|s| !(1..=MAX_VIEW_SIDE).contains(s)) {
        return Err(Error::msg(format!(
            "the inspector's view sizes must be between 1 and {MAX_VIEW_SIDE}, got {sizes:?}"
        )));
    }
    if !(1..=MAX_TRUTH_SPP).contains(&settings.truth_spp) {
        return Err(Error::msg(format!(
            "the brute force's samples per direction pixel must be between 1 and {MAX_TRUTH_SPP}, got {}",
            settings.truth_spp
        )));
    }
    let path_settings = field.path_settings().clone();
    let vertex = find_vertex(scene, pixel, path_settings.max_depth, settings.seed)?;
    let name = field.name();
    field.at_vertex(scene, &vertex, &mut |at| judge(scene, &vertex, name, &path_settings, settings, at, progress))
}

/// The maps and correlations of what a field gives `vertex` (`at`), against the brute force.
fn judge(
    scene: &Scene,
    vertex: &InspectVertex,
    name: &'static str,
    path_settings: &PathSettings,
    settings: &InspectSettings,
    densities: AtVertex<'_>,
    progress: &(dyn Fn(f64) + Sync),
) -> Result<Inspection> {
    let vertex = *vertex;
    let si = vertex.si;
    let bsdf = &scene.bsdfs[vertex.bsdf as usize];
    let views = [
        View::Disk { size: settings.disk_size },
        View::LatLong { width: settings.latlong.0, height: settings.latlong.1 },
    ];
    let mut notes = densities.notes;
    let (truth_radiance, truth_product) = (densities.truth_radiance, densities.truth_product);
    let mut maps = Vec::new();
    let mut correlations = Vec::new();
    // The truth is normalised over the whole sphere (the lat-long view), so that both views
    // show the same density.
    // The brute force skips its remaining rows once cancelled (see `Cancel`); an error follows.
    let cancel = Cancel::current();
    // Progress in proportion to each view's pixels.
    let total_pixels = views.iter().map(|v| v.len()).sum::<usize>() as f64;
    let mut before = 0.0;
    let mut truths: Vec<Truth> = Vec::new();
    for &v in &views {
        let share = v.len() as f64 / total_pixels;
        let report = |f: f64| progress(before + share * f);
        truths.push(truth::brute_force(scene, &vertex, v, settings, path_settings, &*densities.sampling, &report));
        check_cancel(&cancel)?;
        before += share;
    }
    let ll = &truths[1];
    let sphere_integral = |values: &[f64]| -> f64 {
        let view = ll.view;
        (0..view.height())
            .flat_map(|y| (0..view.width()).map(move |x| (x, y)))
            .map(|(x, y)| values[(y * view.width() + x) as usize] * view.solid_angle(x, y))
            .sum()
    };
    let norm = |q: Quantity| {
        let total = sphere_integral(&ll.mean[q as usize]);
        if total > 0.0 {
            1.0 / total
        } else {
            0.0
        }
    };
    // All the incident light, in the target's measure (with the cosine for the photon-trained
    // mixtures, without for ppg's radiance splats), when the target leaves part of it out.
    let all_light = match truth_radiance {
        Quantity::IndirectCos => Some(Quantity::RadianceCos),
        Quantity::MisRadiance => Some(Quantity::Radiance),
        _ => None,
    };
    let (k_radiance, k_product, k_full) = (norm(truth_radiance), norm(truth_product), norm(Quantity::Product));
    let k_all = all_light.map_or(0.0, norm);
    if k_radiance == 0.0 {
        notes.push(format!("the brute force found no light of the target kind ({}) at this vertex", densities.target));
    }
    // The exact BSDF (f without the cosine, as the lobe mixtures fit it), normalised likewise.
    let f_of = |d: Vec3| {
        let wo = si.sh.to_local(d);
        let f = luminance(bsdf.eval(TransportMode::Radiance, si.uv, si.wi, wo));
        let cos = wo.z.abs();
        if cos > 1e-4 {
            f / cos
        } else {
            0.0
        }
    };
    let f_ll = analytic(ll.view, &vertex, &f_of);
    let f_total = sphere_integral(&f_ll.iter().map(|&v| if v.is_nan() { 0.0 } else { v as f64 }).collect::<Vec<_>>());
    let k_f = if f_total > 0.0 { 1.0 / f_total } else { 0.0 };

    for truth in &truths {
        let view = truth.view;
        let scaled = |values: &[f64], k: f64| -> Vec<f32> {
            (0..view.len())
                .map(|i| {
                    let (x, y) = ((i as u32) % view.width(), (i as u32) / view.width());
                    if view.inside(x, y) {
                        (values[i] * k) as f32
                    } else {
                        f32::NAN
                    }
                })
                .collect()
        };
        maps.push(Map {
            name: "learnt",
            title: densities.learnt_title.into(),
            view,
            values: analytic(view, &vertex, &densities.learnt),
        });
        if let Some(m) = &densities.bsdf_mixture {
            maps.push(Map {
                name: "bsdf_mixture",
                title: "BSDF mixture".into(),
                view,
                values: analytic(view, &vertex, m),
            });
        }
        let f_map = if view == ll.view { f_ll.clone() } else { analytic(view, &vertex, &f_of) };
        maps.push(Map {
            name: "bsdf",
            title: "BSDF f (exact)".into(),
            view,
            values: f_map.iter().map(|v| v * k_f as f32).collect(),
        });
        if let Some(m) = &densities.product {
            let title =
                if name == "product" { "product (reduced)" } else { "product (reduced; what `product` samples)" };
            maps.push(Map { name: "product", title: title.into(), view, values: analytic(view, &vertex, m) });
        }
        maps.push(Map {
            name: "sampling",
            title: format!("{name} sampling density"),
            view,
            values: analytic(view, &vertex, &densities.sampling),
        });
        let radiance_title = match truth_radiance {
            Quantity::IndirectCos => "truth: indirect L_i cos",
            Quantity::MisRadiance => "truth: L_i, direct MIS-weighted",
            _ => "truth: L_i cos",
        };
        maps.push(Map {
            name: "truth_radiance",
            title: radiance_title.into(),
            view,
            values: scaled(&truth.mean[truth_radiance as usize], k_radiance),
        });
        if let Some(q) = all_light {
            let title = if q == Quantity::Radiance { "truth: L_i (all light)" } else { "truth: L_i cos (all light)" };
            maps.push(Map {
                name: "truth_radiance_all",
                title: title.into(),
                view,
                values: scaled(&truth.mean[q as usize], k_all),
            });
        }
        let product_title = match truth_product {
            Quantity::Product => "truth: L_i f cos",
            Quantity::MisProduct => "truth: L_i f cos, direct MIS-weighted",
            _ => "truth: indirect L_i f cos",
        };
        maps.push(Map {
            name: "truth_product",
            title: product_title.into(),
            view,
            values: scaled(&truth.mean[truth_product as usize], k_product),
        });
        maps.push(Map {
            name: "truth_full",
            title: "truth: L_i f cos (all light)".into(),
            view,
            values: scaled(&truth.mean[Quantity::Product as usize], k_full),
        });

        let find = |name: &str| maps.iter().find(|m| m.name == name && m.view == view).map(|m| m.values.as_slice());
        // Each learnt map against its truth; the lobe mixture only where it was fitted.
        let mut pairs = vec![
            ("learnt", "truth_radiance"),
            ("learnt", "truth_radiance_all"),
            ("product", "truth_product"),
            ("sampling", "truth_full"),
        ];
        if densities.lobe_table {
            pairs.insert(3, ("bsdf_mixture", "bsdf"));
        }
        for (a, b) in pairs {
            if let (Some(va), Some(vb)) = (find(a), find(b)) {
                correlations.push(Correlation { a, b, view, value: correlation(view, va, vb) });
            }
        }
        let mut pair = |a: &'static str, b: &'static str, va: &[f32], vb: &[f32]| {
            correlations.push(Correlation { a, b, view, value: correlation(view, va, vb) });
        };
        // The truth's own noise: its two halves against each other.
        let half = |h: usize, q: Quantity, k: f64| scaled(&truth.halves[h][q as usize], k);
        pair(
            "truth_radiance_a",
            "truth_radiance_b",
            &half(0, truth_radiance, k_radiance),
            &half(1, truth_radiance, k_radiance),
        );
        pair(
            "truth_product_a",
            "truth_product_b",
            &half(0, truth_product, k_product),
            &half(1, truth_product, k_product),
        );
        if truth.nonfinite > 0 {
            notes.push(format!(
                "{} brute-force samples in the {} view were not finite (dropped)",
                truth.nonfinite,
                view.name()
            ));
        }
    }

    Ok(Inspection {
        vertex,
        record: densities.record,
        record_index: densities.record_index,
        bsdf_fraction: densities.bsdf_fraction,
        guide: densities.guide,
        maps,
        correlations,
        truth_spp: settings.truth_spp,
        target: densities.target,
        notes,
    })
}

/// A density evaluated at the centre of every pixel of `view` (NaN outside its domain).
fn analytic(view: View, vertex: &InspectVertex, density: &(dyn Fn(Vec3) -> f32 + Sync)) -> Vec<f32> {
    (0..view.len())
        .into_par_iter()
        .map(|i| {
            let (x, y) = ((i as u32) % view.width(), (i as u32) / view.width());
            match view.direction(x, y, 0.5, 0.5) {
                Some(local) => {
                    let v = density(vertex.frame.to_world(local));
                    if v.is_finite() {
                        v
                    } else {
                        0.0
                    }
                }
                None => f32::NAN,
            }
        })
        .collect()
}

/// Pearson correlation of two maps over the pixels inside `view`, weighted by solid angle.
pub fn correlation(view: View, a: &[f32], b: &[f32]) -> f64 {
    let mut sw = 0.0;
    let (mut ma, mut mb) = (0.0, 0.0);
    let mut items = Vec::with_capacity(a.len());
    for y in 0..view.height() {
        for x in 0..view.width() {
            let i = (y * view.width() + x) as usize;
            let w = view.solid_angle(x, y);
            let (va, vb) = (a[i] as f64, b[i] as f64);
            if w > 0.0 && va.is_finite() && vb.is_finite() {
                sw += w;
                ma += w * va;
                mb += w * vb;
                items.push((w, va, vb));
            }
        }
    }
    if !(sw > 0.0) {
        return f64::NAN;
    }
    ma /= sw;
    mb /= sw;
    let (mut cab, mut caa, mut cbb) = (0.0, 0.0, 0.0);
    for (w, va, vb) in items {
        cab += w * (va - ma) * (vb - mb);
        caa += w * (va - ma) * (va - ma);
        cbb += w * (vb - mb) * (vb - mb);
    }
    cab / (caa * cbb).sqrt()
}

/// A record of the spatial cache as the camera sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProjectedRecord {
    /// Index among [`InspectField::records`].
    pub index: u32,
    /// Raster position of its centre (pixels, x right, y down).
    pub x: f32,
    /// See `x`.
    pub y: f32,
    /// Its validity radius in pixels at its depth.
    pub radius: f32,
}

/// The spatial cache over the image: the records whose centre the camera sees, and per pixel
/// which record (or `ppg` leaf) the surface seen through its centre would use.
#[derive(Clone, Debug)]
pub struct CacheView {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Visible records (`vorba`, `product`; empty for `ppg`, whose leaves are boxes).
    pub records: Vec<ProjectedRecord>,
    /// Per pixel, row-major: the record or leaf index its surface looks up, `u32::MAX` for
    /// none (no surface, or no record valid there).
    pub lookup: Vec<u32>,
}

/// The [`CacheView`] of `field` for `scene`'s camera.
pub fn cache_view(scene: &Scene, field: &LearntField) -> CacheView {
    let (w, h) = (scene.film.width, scene.film.height);
    let primary = |fx: f32, fy: f32| scene.intersect(&scene.camera.generate_ray(Vec2::new(fx, fy)));
    let lookup: Vec<u32> = (0..w as usize * h as usize)
        .into_par_iter()
        .map(|i| {
            let (x, y) = ((i as u32) % w, (i as u32) / w);
            let Some(si) = primary((x as f32 + 0.5) / w as f32, (y as f32 + 0.5) / h as f32) else { return u32::MAX };
            field.record_at(si.p.to_array(), si.side_normal().to_array()).unwrap_or(u32::MAX)
        })
        .collect();
    let records = match field.record_kind() {
        RecordKind::Cell => Vec::new(),
        RecordKind::Sphere => field
            .records()
            .par_iter()
            .enumerate()
            .filter_map(|(i, r)| {
                let c = Vec3::from(r.position);
                let (f, _) = scene.camera.project(c)?;
                if !(0.0..=1.0).contains(&f.x) || !(0.0..=1.0).contains(&f.y) {
                    return None;
                }
                // Visible when the surface seen through the centre's projection lies inside the
                // record's sphere.
                let si = primary(f.x, f.y)?;
                if (si.p - c).length() > r.radius {
                    return None;
                }
                let to_camera = (scene.camera.origin() - c).normalize();
                let side = to_camera.any_orthonormal_vector();
                let (g, _) = scene.camera.project(c + side * r.radius)?;
                let radius = ((g.x - f.x) * w as f32).hypot((g.y - f.y) * h as f32);
                Some(ProjectedRecord { index: i as u32, x: f.x * w as f32, y: f.y * h as f32, radius })
            })
            .collect(),
    };
    CacheView { width: w, height: h, records, lookup }
}
