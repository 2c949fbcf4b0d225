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

use guiding::{BsdfTable, LobeMixture, TableConfig, TableStore};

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

/// A fitted table and its bins laid out for rendering ([`LobeMixture`], `None` for an empty
/// bin), in the table's cell order (one roughness row).
#[derive(Debug)]
struct LobeTable {
    table: Arc<BsdfTable>,
    cells: Vec<Option<LobeMixture>>,
}

impl LobeTable {
    fn new(table: Arc<BsdfTable>) -> LobeTable {
        let c = table.config();
        let cells = (0..c.phi_bins)
            .flat_map(|p| (0..c.theta_bins).map(move |t| (p, t)))
            .map(|(p, t)| LobeMixture::from_mixture(&table.bin(0, p, t).mixture))
            .collect();
        LobeTable { table, cells }
    }
}

/// The lobe tables of a scene's materials: per material, one for each side (front: the
/// shading normal's side, back: the other), `None` where that side has no glossy reflection.
#[derive(Clone, Debug, Default)]
pub struct MaterialLobes {
    tables: Vec<[Option<Arc<LobeTable>>; 2]>,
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
    // Transmissive materials are not guided (see `GuidedSettings::guides`): no table.
    if bsdf.flags() & (flags::GLOSSY_TRANSMISSION | flags::DIFFUSE_TRANSMISSION) != 0 {
        return ([false, false], false);
    }
    match bsdf {
        Bsdf::TwoSided(t) => match &t.back {
            Some(back) => ([glossy(&t.front), glossy(back)], false),
            None => ([glossy(&t.front); 2], true),
        },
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
        // Identical materials get the same fitted table from the store; they share its layout too.
        let mut laid_out: Vec<Arc<LobeTable>> = Vec::new();
        let mut tables = Vec::with_capacity(bsdfs.len());
        for bsdf in bsdfs {
            let (sides, same) = glossy_sides(bsdf);
            let mut pair: [Option<Arc<LobeTable>>; 2] = [None, None];
            for side in 0..2 {
                if !sides[side] {
                    continue;
                }
                if side == 1 && same {
                    pair[1] = pair[0].clone();
                    continue;
                }
                let fitted = fit_side(&store, bsdf, side, config)?;
                let table = match laid_out.iter().find(|t| Arc::ptr_eq(&t.table, &fitted)) {
                    Some(t) => t.clone(),
                    None => {
                        let t = Arc::new(LobeTable::new(fitted));
                        laid_out.push(t.clone());
                        t
                    }
                };
                pair[side] = Some(table);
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
    fn distinct(&self) -> Vec<&Arc<LobeTable>> {
        let mut seen: Vec<&Arc<LobeTable>> = Vec::new();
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
        self.distinct()
            .iter()
            .map(|t| std::mem::size_of_val(t.table.bins()) + std::mem::size_of_val(&t.cells[..]))
            .sum()
    }

    /// Whether material `bsdf` has a table for either side.
    #[inline]
    pub fn has_table(&self, bsdf: u32) -> bool {
        self.tables.get(bsdf as usize).is_some_and(|t| t[0].is_some() || t[1].is_some())
    }

    /// The normalised lobe mixture (of f, over directions towards the light) of material
    /// `bsdf` for the fixed direction `wi` (shading frame `shading`), as the table bin's mixture
    /// and the rotation about the normal (cosine, sine) that takes it into the chart of the
    /// record frame `record` (z = the record's normal, on the side of `wi`). The tilt between the
    /// shading and the record normal is ignored (the lobe is rotated about the normal only);
    /// that costs variance, never bias. `None` without a table or a lobe.
    ///
    /// One rotation takes the bin's lobe to `wi`'s azimuth and into the record's frame: rotations
    /// about the normal compose by multiplying their (cos, sin), so no angle is formed.
    #[inline]
    pub fn lobe_at(&self, bsdf: u32, shading: &Frame, wi: Vec3, record: &Frame) -> Option<(&LobeMixture, [f32; 2])> {
        let back = wi.z < 0.0;
        let table = self.tables.get(bsdf as usize)?[back as usize].as_ref()?;
        // The shading frame flipped to the side of wi, keeping it right-handed: (s, ±t, ±n).
        let side = if back { -1.0 } else { 1.0 };
        let t_axis = shading.t * side;
        let wi_side = Vec3::new(wi.x, wi.y * side, wi.z * side);
        let (cell, rc, rs) = table.table.locate(wi_side.to_array())?;
        let lobe = table.cells[cell].as_ref()?;
        // The rotation from the (s, ±t) axes to the record's (s_r, t_r): the average of its two
        // estimates (exact when the normals agree), normalised.
        let sx = shading.s.dot(record.s);
        let sy = shading.s.dot(record.t);
        let tx = t_axis.dot(record.s);
        let ty = t_axis.dot(record.t);
        let (a, b) = (sx + ty, sy - tx);
        let norm = (a * a + b * b).sqrt();
        let (cf, sf) = if norm > 0.0 && norm.is_finite() { (a / norm, b / norm) } else { (1.0, 0.0) };
        Some((lobe, [cf * rc - sf * rs, sf * rc + cf * rs]))
    }

    /// [`MaterialLobes::lobe_at`] with the rotation applied: the lobe in the record's chart.
    pub fn lobe(&self, bsdf: u32, shading: &Frame, wi: Vec3, record: &Frame) -> Option<LobeMixture> {
        let (lobe, [c, s]) = self.lobe_at(bsdf, shading, wi, record)?;
        let mut out = LobeMixture::default();
        lobe.rotate_into(c, s, &mut out);
        Some(out)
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
