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

/// The lobe tables of a scene's materials.
#[derive(Clone, Debug, Default)]
pub struct MaterialLobes {
    tables: Vec<Option<Arc<BsdfTable>>>,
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
    /// Fit the tables of every glossy material of `bsdfs` (identical materials share one).
    pub fn build(bsdfs: &[Bsdf], config: &LobeConfig) -> Result<MaterialLobes> {
        let store = TableStore::in_memory();
        let mut tables = Vec::with_capacity(bsdfs.len());
        for bsdf in bsdfs {
            if bsdf.flags() & flags::GLOSSY_REFLECTION == 0 {
                tables.push(None);
                continue;
            }
            let table_config = TableConfig {
                theta_bins: config.theta_bins,
                phi_bins: if anisotropic(bsdf) { config.phi_bins_anisotropic } else { 1 },
                max_components: config.components,
                fit_samples: config.samples,
                validation_samples: config.samples,
                ..TableConfig::default()
            };
            let key = format!("{bsdf:?}");
            let sample = |_: f32, wi: [f32; 3], u: [f32; 3]| {
                let bs = bsdf.sample(TransportMode::Radiance, TABLE_UV, Vec3::from(wi), u[0], Vec2::new(u[1], u[2]))?;
                if bs.lobe & flags::DELTA != 0 || !(bs.wo.z > 0.0) {
                    return None;
                }
                Some((bs.wo.to_array(), luminance(bs.weight) / bs.wo.z))
            };
            let eval = |_: f32, wi: [f32; 3], wo: [f32; 3]| {
                if !(wo[2] > 0.0) {
                    return 0.0;
                }
                luminance(bsdf.eval(TransportMode::Radiance, TABLE_UV, Vec3::from(wi), Vec3::from(wo))) / wo[2]
            };
            let (table, _) = store
                .get_or_fit(&key, &table_config, sample, eval)
                .map_err(|e| Error::msg(format!("cannot fit the BSDF lobe table: {e}")))?;
            tables.push(Some(table));
        }
        Ok(MaterialLobes { tables })
    }

    /// Number of tables (materials with a glossy lobe).
    pub fn len(&self) -> usize {
        self.tables.iter().filter(|t| t.is_some()).count()
    }

    /// Whether no material has a table.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes held by the tables (approximate: the mixtures).
    pub fn memory_bytes(&self) -> usize {
        let mut seen: Vec<*const BsdfTable> = Vec::new();
        let mut bytes = 0;
        for t in self.tables.iter().flatten() {
            let p = Arc::as_ptr(t);
            if !seen.contains(&p) {
                seen.push(p);
                bytes += std::mem::size_of_val(t.bins());
            }
        }
        bytes
    }

    /// Whether material `bsdf` has a table.
    #[inline]
    pub fn has_table(&self, bsdf: u32) -> bool {
        matches!(self.tables.get(bsdf as usize), Some(Some(_)))
    }

    /// The normalised lobe mixture (of f, over directions towards the light) of material
    /// `bsdf` for the fixed direction `wi` (shading frame `shading`), expressed in the chart of
    /// the record frame `record` (z = the record's normal, on the side of `wi`). The tilt between
    /// the shading and the record normal is ignored (the lobe is rotated about the normal only);
    /// that costs variance, never bias. `None` without a table or a lobe.
    pub fn lobe(&self, bsdf: u32, shading: &Frame, wi: Vec3, record: &Frame) -> Option<LobeGmm> {
        let table = self.tables.get(bsdf as usize)?.as_ref()?;
        // The shading frame flipped to the side of wi, keeping it right-handed: (s, ±t, ±n).
        let side = if wi.z < 0.0 { -1.0 } else { 1.0 };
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
        (m.len() > 0).then_some(m)
    }
}
