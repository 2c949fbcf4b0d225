//! BSDF lobe mixtures per material for product sampling (Herholz et al. 2016's reflectance
//! factor), fitted with the guiding library's [`BsdfTable`].
//!
//! The radiance mixtures learn from photon flux, i.e. L_i·cos; so the tables fit the BSDF value
//! f *without* the cosine (sample weights f/pdf), or the cosine would count twice. Only materials
//! with a glossy reflection lobe get a table: for a diffuse one f is constant and the product is
//! the radiance mixture itself. What a material's sides are, whether it is anisotropic and
//! whether its roughness is textured are its own answers ([`BsdfModel`]): a `blendbsdf` gets
//! one front table fitted to the blend; a `normalmap` gets none, its lobes tilting with the map
//! from point to point (product guiding there uses the radiance mixture alone).
//!
//! **Textured roughness.** When a side's microfacet roughness is a texture (an isotropic
//! `roughconductor` with a textured `alpha`), its table gets rows over that roughness: the range
//! of the texture's values, spaced geometrically (at most [`MAX_ROUGHNESS_ROWS`], adjacent rows at
//! most a factor [`ROW_RATIO`] apart), each row fitted for the material with that constant
//! alpha. At a vertex the roughness is read at the hit's uv and the nearest row in log alpha
//! gives the lobe (at most a factor √[`ROW_RATIO`] ≈ 1.12 from the true alpha, closer with
//! narrower textures). Other textured parameters are read at uv (0.5, 0.5) for the fit. Either
//! way the lobe only approximates the vertex's, which costs variance, never bias (the integrator
//! samples the mixture it got and divides by its density).

use std::sync::Arc;

use guiding::{BsdfTable, LobeMixture, TableConfig, TableStore};

use crate::bsdf::{flags, Bsdf, BsdfModel, Sides, TransportMode};
use crate::error::{Error, Result};
use crate::math::{Frame, Vec2, Vec3};
use crate::spectrum::luminance;
use crate::texture::Texture;

/// uv at which textured material parameters other than the roughness are read for the table.
const TABLE_UV: Vec2 = Vec2::new(0.5, 0.5);

/// Most roughness rows of a table with textured roughness.
pub const MAX_ROUGHNESS_ROWS: usize = 16;

/// Largest ratio of the alphas of adjacent roughness rows (unless [`MAX_ROUGHNESS_ROWS`] rows
/// cannot cover the texture's range at this spacing).
pub const ROW_RATIO: f32 = 1.25;

/// Smallest alpha a row takes (the microfacet models clamp at 1e-4 too).
const MIN_ROW_ALPHA: f32 = 1e-4;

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
/// bin), in the table's order: roughness rows, then the cells of a row.
#[derive(Debug)]
struct LobeTable {
    table: Arc<BsdfTable>,
    cells: Vec<Option<LobeMixture>>,
    /// Cells per roughness row.
    row_cells: usize,
    /// Rows (1 without textured roughness).
    rows: usize,
    /// ln of the first row's alpha and 1 / ln of the ratio between rows (geometric rows).
    ln_first: f32,
    inv_ln_step: f32,
}

impl LobeTable {
    fn new(table: Arc<BsdfTable>) -> LobeTable {
        let c = table.config();
        let rows = c.roughness.len();
        let cells = (0..rows)
            .flat_map(|r| (0..c.phi_bins).flat_map(move |p| (0..c.theta_bins).map(move |t| (r, p, t))))
            .map(|(r, p, t)| LobeMixture::from_mixture(&table.bin(r, p, t).mixture))
            .collect();
        let (ln_first, inv_ln_step) = if rows > 1 {
            let (first, last) = (c.roughness[0].ln(), c.roughness[rows - 1].ln());
            (first, (rows - 1) as f32 / (last - first))
        } else {
            (0.0, 0.0)
        };
        LobeTable { row_cells: c.phi_bins * c.theta_bins, rows, ln_first, inv_ln_step, cells, table }
    }

    /// The row nearest to `alpha` in log alpha (rows are geometric), clamped to the rows.
    #[inline]
    fn row(&self, alpha: f32) -> usize {
        let x = ((alpha.max(MIN_ROW_ALPHA).ln() - self.ln_first) * self.inv_ln_step).round();
        // NaN (a NaN texel) maps to row 0 through the saturating cast.
        (x.max(0.0) as usize).min(self.rows - 1)
    }
}

/// One side's table, with the roughness texture that picks its row.
#[derive(Clone, Debug)]
struct SideLobe {
    table: Arc<LobeTable>,
    roughness: Option<Texture>,
}

/// The lobe tables of a scene's materials: per material, one for each side (front: the
/// shading normal's side, back: the other), `None` where that side has no glossy reflection.
#[derive(Clone, Debug, Default)]
pub struct MaterialLobes {
    tables: Vec<[Option<SideLobe>; 2]>,
}

/// The BSDF of one side of `bsdf` (the front or back of a two-sided one; a one-sided BSDF is
/// its own front).
fn side_bsdf(bsdf: &Bsdf, side: usize) -> &Bsdf {
    match (bsdf.sides(), side) {
        (Sides::Mirrored(front), _) | (Sides::Distinct(front, _), 0) => front,
        (Sides::Distinct(_, back), _) => back,
        (Sides::One | Sides::Untabulated, _) => bsdf,
    }
}

/// Geometric roughness rows covering `[lo, hi]`: adjacent rows at most [`ROW_RATIO`] apart, at
/// most [`MAX_ROUGHNESS_ROWS`]; one row (the geometric mean) for a range within 2 %.
pub(crate) fn roughness_rows(lo: f32, hi: f32) -> Vec<f32> {
    let (lo, hi) = (lo.max(MIN_ROW_ALPHA), hi.max(MIN_ROW_ALPHA));
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo * 1.02 {
        return vec![(lo * hi).sqrt()];
    }
    let span = (hi / lo).ln();
    let n = ((span / ROW_RATIO.ln()).ceil() as usize + 1).clamp(2, MAX_ROUGHNESS_ROWS);
    (0..n).map(|i| lo * (span * i as f32 / (n - 1) as f32).exp()).collect()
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
    match bsdf.sides() {
        Sides::Distinct(front, back) => ([glossy(front), glossy(back)], false),
        Sides::Mirrored(front) => ([glossy(front); 2], true),
        // One-sided materials are black from below.
        Sides::One => ([glossy(bsdf), false], false),
        Sides::Untabulated => ([false, false], false),
    }
}

/// The smallest microfacet roughness of a lobe that has no diffuse part at `uv`, or infinity
/// (diffuse or mixed lobes: guiding always helps their diffuse part); each BSDF answers it
/// ([`BsdfModel::specular_roughness`]).
#[inline]
pub fn specular_roughness(bsdf: &Bsdf, uv: Vec2, wi: Vec3) -> f32 {
    bsdf.specular_roughness(uv, wi)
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
            let mut pair: [Option<SideLobe>; 2] = [None, None];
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
                let roughness = side_bsdf(bsdf, side).textured_roughness().cloned();
                pair[side] = Some(SideLobe { table, roughness });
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
        for t in self.tables.iter().flatten().flatten().map(|s| &s.table) {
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
    /// `bsdf` at surface point `uv` (which picks the roughness row of a textured roughness) for
    /// the fixed direction `wi` (shading frame `shading`), as the table bin's mixture
    /// and the rotation about the normal (cosine, sine) that takes it into the chart of the
    /// record frame `record` (z = the record's normal, on the side of `wi`). The tilt between the
    /// shading and the record normal is ignored (the lobe is rotated about the normal only);
    /// that costs variance, never bias. `None` without a table or a lobe.
    ///
    /// One rotation takes the bin's lobe to `wi`'s azimuth and into the record's frame: rotations
    /// about the normal compose by multiplying their (cos, sin), so no angle is formed.
    #[inline]
    pub fn lobe_at(
        &self,
        bsdf: u32,
        uv: Vec2,
        shading: &Frame,
        wi: Vec3,
        record: &Frame,
    ) -> Option<(&LobeMixture, [f32; 2])> {
        let back = wi.z < 0.0;
        let side = self.tables.get(bsdf as usize)?[back as usize].as_ref()?;
        let table = &*side.table;
        let row = side.roughness.as_ref().map_or(0, |t| table.row(t.eval_1(uv)));
        // The shading frame flipped to the side of wi, keeping it right-handed: (s, ±t, ±n).
        let side = if back { -1.0 } else { 1.0 };
        let t_axis = shading.t * side;
        let wi_side = Vec3::new(wi.x, wi.y * side, wi.z * side);
        let (cell, rc, rs) = table.table.locate(wi_side.to_array())?;
        let lobe = table.cells[row * table.row_cells + cell].as_ref()?;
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
    pub fn lobe(&self, bsdf: u32, uv: Vec2, shading: &Frame, wi: Vec3, record: &Frame) -> Option<LobeMixture> {
        let (lobe, [c, s]) = self.lobe_at(bsdf, uv, shading, wi, record)?;
        let mut out = LobeMixture::default();
        lobe.rotate_into(c, s, &mut out);
        Some(out)
    }
}

/// Fit the table of one side of `bsdf` (see [`side_vec`] for its frame), with roughness rows
/// when that side's roughness is textured.
fn fit_side(store: &TableStore, bsdf: &Bsdf, side: usize, config: &LobeConfig) -> Result<Arc<BsdfTable>> {
    let side_bsdf = side_bsdf(bsdf, side);
    // The material of each row: the BSDF itself, or one per row with that constant alpha.
    let (roughness, row_bsdfs): (Vec<f32>, Vec<Bsdf>) = match side_bsdf.textured_roughness() {
        Some(texture) => {
            let (lo, hi) = texture.range_1();
            let rows = roughness_rows(lo, hi);
            let materials = rows.iter().map(|&a| bsdf.with_roughness(side, a)).collect();
            (rows, materials)
        }
        None => (vec![0.0], vec![bsdf.clone()]),
    };
    let table_config = TableConfig {
        theta_bins: config.theta_bins,
        phi_bins: if side_bsdf.anisotropic() { config.phi_bins_anisotropic } else { 1 },
        max_components: config.components,
        fit_samples: config.samples,
        validation_samples: config.samples,
        roughness: roughness.clone(),
        ..TableConfig::default()
    };
    // Keyed by the material as fitted (the first row's), so identical materials share a table.
    let key = format!("{side}:{:?}:{roughness:?}", row_bsdfs[0]);
    let material = |rough: f32| -> &Bsdf {
        let row = roughness.iter().position(|&r| r == rough).unwrap_or(0);
        &row_bsdfs[row]
    };
    // f without the cosine: the radiance mixtures carry it (module docs).
    let sample = |rough: f32, wi: [f32; 3], u: [f32; 3]| {
        let wi = side_vec(side, wi);
        let bs = material(rough).sample(TransportMode::Radiance, TABLE_UV, wi, u[0], Vec2::new(u[1], u[2]))?;
        let wo = side_vec(side, bs.wo.to_array());
        if bs.lobe & flags::DELTA != 0 || !(wo.z > 0.0) {
            return None;
        }
        Some((wo.to_array(), luminance(bs.weight) / wo.z))
    };
    let eval = |rough: f32, wi: [f32; 3], wo: [f32; 3]| {
        if !(wo[2] > 0.0) {
            return 0.0;
        }
        let f = material(rough).eval(TransportMode::Radiance, TABLE_UV, side_vec(side, wi), side_vec(side, wo));
        luminance(f) / wo[2]
    };
    let (table, _) = store
        .get_or_fit(&key, &table_config, sample, eval)
        .map_err(|e| Error::msg(format!("cannot fit the BSDF lobe table: {e}")))?;
    Ok(table)
}
