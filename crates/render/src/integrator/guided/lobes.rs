//! BSDF lobe mixtures per material for product sampling (Herholz et al. 2016's reflectance
//! factor), fitted with the guiding library's [`BsdfTable`].
//!
//! The radiance mixtures learn from photon flux, i.e. L_i·cos; so the tables fit the BSDF value
//! f *without* the cosine (sample weights f/pdf), or the cosine would count twice. Only materials
//! with a glossy reflection lobe get a table: for a diffuse one f is constant and the product is
//! the radiance mixture itself. A table is fitted for the material's front side, at uv (0.5, 0.5)
//! when its parameters are textured: the lobe then only approximates the vertex's, which costs
//! variance, never bias (the integrator samples the mixture it got and divides by its density).

use std::sync::Arc;

use guiding::{BsdfTable, LobeGmm, TableConfig, TableStore};

use crate::bsdf::{flags, Bsdf, TransportMode};
use crate::error::{Error, Result};
use crate::math::{Frame, Vec2, Vec3};
use crate::spectrum::luminance;

/// uv at which textured material parameters are read for the table.
const TABLE_UV: Vec2 = Vec2::new(0.5, 0.5);

/// How the tables are fitted.
#[derive(Clone, Debug, PartialEq)]
pub struct LobeConfig {
    /// Most components per lobe mixture (1..=8).
    pub components: usize,
    /// θ bins of the fixed direction.
    pub theta_bins: usize,
    /// φ bins for anisotropic materials.
    pub phi_bins_anisotropic: usize,
    /// BSDF samples per bin (fit and validation each).
    pub samples: usize,
}

impl Default for LobeConfig {
    fn default() -> Self {
        LobeConfig { components: 8, theta_bins: 24, phi_bins_anisotropic: 8, samples: 4096 }
    }
}

/// The lobe tables of a scene's materials: per material, one for each side (front: the
/// shading normal's side, back: the other), `None` where that side has no glossy reflection.
#[derive(Clone, Debug, Default)]
pub struct MaterialLobes {
    tables: Vec<[Option<Arc<BsdfTable>>; 2]>,
}

/// The BSDF seen from `side` (0 front, 1 back), in the frame (s, ±t, ±n) that keeps the side's
/// normal as z and stays right-handed: coordinates (x, y, z) there are (x, ±y, ±z) in the
/// shading frame.
#[inline]
fn side_vec(side: usize, v: [f32; 3]) -> Vec3 {
    if side == 0 {
        Vec3::from(v)
    } else {
        Vec3::new(v[0], -v[1], -v[2])
    }
}

/// Which sides of `bsdf` have a glossy reflection lobe worth a table, and whether the back
/// side is the same function as the front one (two-sided without a distinct back).
fn glossy_sides(bsdf: &Bsdf) -> ([bool; 2], bool) {
    let glossy = |b: &Bsdf| b.flags() & flags::GLOSSY_REFLECTION != 0;
    match bsdf {
        Bsdf::TwoSided(t) => match &t.back {
            Some(back) => ([glossy(&t.front), glossy(back)], false),
            None => ([glossy(&t.front); 2], true),
        },
        // Internal reflection inside a rough dielectric.
        Bsdf::RoughDielectric(_) => ([true, true], false),
        // One-sided materials are black from below.
        other => ([glossy(other), false], false),
    }
}

/// Whether `bsdf` (or its front side) is anisotropic.
fn anisotropic(bsdf: &Bsdf) -> bool {
    match bsdf {
        Bsdf::RoughConductor(b) => !b.distr.isotropic,
        Bsdf::RoughDielectric(b) => !b.distr.isotropic,
        Bsdf::TwoSided(b) => anisotropic(&b.front),
        _ => false,
    }
}

/// The smallest microfacet roughness of a lobe that has no diffuse part at `uv`, or infinity
/// (diffuse or mixed lobes: guiding always helps their diffuse part).
pub fn specular_roughness(bsdf: &Bsdf, uv: Vec2, wi: Vec3) -> f32 {
    match bsdf {
        Bsdf::RoughConductor(b) => {
            let m = b.distr.at(uv);
            m.alpha_u.min(m.alpha_v)
        }
        Bsdf::RoughDielectric(b) => {
            let m = b.distr.at(uv);
            m.alpha_u.min(m.alpha_v)
        }
        Bsdf::TwoSided(b) => match (&b.back, wi.z < 0.0) {
            (Some(back), true) => specular_roughness(back, uv, -wi),
            _ => specular_roughness(&b.front, uv, wi),
        },
        Bsdf::Conductor(_) | Bsdf::Dielectric(_) | Bsdf::ThinDielectric(_) => 0.0,
        _ => f32::INFINITY,
    }
}

impl MaterialLobes {
    /// Fit the tables of every glossy material side of `bsdfs` (identical materials share them).
    pub fn build(bsdfs: &[Bsdf], config: &LobeConfig) -> Result<MaterialLobes> {
        let store = TableStore::in_memory();
        let mut tables = Vec::with_capacity(bsdfs.len());
        for bsdf in bsdfs {
            let (sides, same) = glossy_sides(bsdf);
            let mut pair: [Option<Arc<BsdfTable>>; 2] = [None, None];
            for side in 0..2 {
                if !sides[side] {
                    continue;
                }
                if side == 1 && same {
                    pair[1] = pair[0].clone();
                    continue;
                }
                pair[side] = Some(fit_side(&store, bsdf, side, config)?);
            }
            tables.push(pair);
        }
        Ok(MaterialLobes { tables })
    }

    /// Number of distinct tables.
    pub fn len(&self) -> usize {
        self.distinct().len()
    }

    /// Each table once (materials and sides may share one).
    fn distinct(&self) -> Vec<&Arc<BsdfTable>> {
        let mut seen: Vec<&Arc<BsdfTable>> = Vec::new();
        for t in self.tables.iter().flatten().flatten() {
            if !seen.iter().any(|s| Arc::ptr_eq(s, t)) {
                seen.push(t);
            }
        }
        seen
    }

    /// Whether no material has a table.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes held by the tables (approximate: the mixtures).
    pub fn memory_bytes(&self) -> usize {
        self.distinct().iter().map(|t| std::mem::size_of_val(t.bins())).sum()
    }

    /// Whether material `bsdf` has a table for either side.
    #[inline]
    pub fn has_table(&self, bsdf: u32) -> bool {
        self.tables.get(bsdf as usize).is_some_and(|t| t[0].is_some() || t[1].is_some())
    }

    /// The normalised lobe mixture (of f, over directions towards the light) of material
    /// `bsdf` for the fixed direction `wi` (shading frame `shading`), expressed in the chart of
    /// the record frame `record` (z = the record's normal, on the side of `wi`). The tilt between
    /// the shading and the record normal is ignored (the lobe is rotated about the normal only);
    /// that costs variance, never bias. `None` without a table or a lobe.
    pub fn lobe(&self, bsdf: u32, shading: &Frame, wi: Vec3, record: &Frame) -> Option<LobeGmm> {
        let back = wi.z < 0.0;
        let table = self.tables.get(bsdf as usize)?[back as usize].as_ref()?;
        // The shading frame flipped to the side of wi, keeping it right-handed: (s, ±t, ±n).
        let side = if back { -1.0 } else { 1.0 };
        let t_axis = shading.t * side;
        let wi_side = Vec3::new(wi.x, wi.y * side, wi.z * side);
        let lobe = table.lookup(0.0, wi_side.to_array())?;
        // Rotate from the (s, ±t) axes to the record's (s_r, t_r).
        let sx = shading.s.dot(record.s);
        let sy = shading.s.dot(record.t);
        let tx = t_axis.dot(record.s);
        let ty = t_axis.dot(record.t);
        // Average the two estimates of the rotation angle (exact when the normals agree).
        let angle = (sy - tx).atan2(sx + ty);
        let m = lobe.mixture.rotated(angle);
        (!m.is_empty()).then_some(m)
    }
}

/// Fit the table of one side of `bsdf` (see [`side_vec`] for its frame).
fn fit_side(store: &TableStore, bsdf: &Bsdf, side: usize, config: &LobeConfig) -> Result<Arc<BsdfTable>> {
    let side_bsdf = match (bsdf, side) {
        (Bsdf::TwoSided(t), 0) => &*t.front,
        (Bsdf::TwoSided(t), _) => t.back.as_deref().unwrap_or(&*t.front),
        (other, _) => other,
    };
    let table_config = TableConfig {
        theta_bins: config.theta_bins,
        phi_bins: if anisotropic(side_bsdf) { config.phi_bins_anisotropic } else { 1 },
        max_components: config.components,
        fit_samples: config.samples,
        validation_samples: config.samples,
        ..TableConfig::default()
    };
    let key = format!("{side}:{bsdf:?}");
    // f without the cosine: the radiance mixtures carry it (module docs).
    let sample = |_: f32, wi: [f32; 3], u: [f32; 3]| {
        let wi = side_vec(side, wi);
        let bs = bsdf.sample(TransportMode::Radiance, TABLE_UV, wi, u[0], Vec2::new(u[1], u[2]))?;
        let wo = side_vec(side, bs.wo.to_array());
        if bs.lobe & flags::DELTA != 0 || !(wo.z > 0.0) {
            return None;
        }
        Some((wo.to_array(), luminance(bs.weight) / wo.z))
    };
    let eval = |_: f32, wi: [f32; 3], wo: [f32; 3]| {
        if !(wo[2] > 0.0) {
            return 0.0;
        }
        luminance(bsdf.eval(TransportMode::Radiance, TABLE_UV, side_vec(side, wi), side_vec(side, wo))) / wo[2]
    };
    let (table, _) = store
        .get_or_fit(&key, &table_config, sample, eval)
        .map_err(|e| Error::msg(format!("cannot fit the BSDF lobe table: {e}")))?;
    Ok(table)
}
