//! A learnt guiding distribution that can be queried anywhere: the trained radiance field of
//! `vorba`/`product` (Vorba et al. 2014's records) or the SD-tree of `ppg`.

use std::path::Path;

use guiding::sdtree::SdTree;
use guiding::GuidingField;

use crate::error::{Error, Result};
use crate::integrator::guided::{self, GuidedSettings, GuidingState};
use crate::integrator::ppg::{self, PpgSettings};
use crate::integrator::{Integrator, RenderSettings};
use crate::math::Vec3;
use crate::scene::Scene;

/// A trained guiding distribution.
// One lives per inspection or Python object, never in an array: its size does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum LearntField {
    /// `vorba` or `product`: the radiance field (records with validity radii) and the frozen
    /// state rendering reads.
    Guided {
        /// The integrator's settings.
        settings: GuidedSettings,
        /// The trained field (what a cache file holds).
        field: GuidingField,
        /// What rendering samples (learnt or reduced mixtures, lobe tables).
        state: GuidingState,
        /// `guided`'s learnt probability of BSDF sampling per record index, as rendering uses
        /// it; empty where `bsdf_fraction` holds everywhere (`vorba`, `product`, a loaded cache).
        fractions: Vec<f32>,
    },
    /// `ppg`: the SD-tree whose sampling trees guided the kept iteration.
    Ppg {
        /// The integrator's settings.
        settings: PpgSettings,
        /// The tree.
        tree: SdTree,
    },
}

/// One spatial record of a learnt field: a validity sphere (`vorba`, `product`) or an S-tree
/// leaf (`ppg`: the centre of its box, the normal zero, the radius half the box's diagonal).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CacheRecord {
    /// World position.
    pub position: [f32; 3],
    /// Unit normal (zero for `ppg` leaves, which hold the whole sphere of directions).
    pub normal: [f32; 3],
    /// Validity radius (world units).
    pub radius: f32,
}

impl CacheRecord {
    /// The validity sphere of a `vorba`/`product` record.
    pub(crate) fn of_record(r: &guiding::Record) -> CacheRecord {
        CacheRecord { position: r.position(), normal: r.normal(), radius: r.radius() }
    }

    /// A `ppg` leaf's box (min, max corners) as its centre and half diagonal.
    pub(crate) fn of_box((lo, hi): ([f32; 3], [f32; 3])) -> CacheRecord {
        let c = (Vec3::from(lo) + Vec3::from(hi)) * 0.5;
        let r = (Vec3::from(hi) - Vec3::from(lo)).length() * 0.5;
        CacheRecord { position: c.to_array(), normal: [0.0; 3], radius: r }
    }
}

impl LearntField {
    /// Train the guide of `integrator` on `scene` as a render with `settings` would: `vorba` and
    /// `product` run their photon/importon passes (or read `settings.load_guiding`), `guided` and
    /// `ppg` render their iterations and keep the field or tree. `path` has nothing to learn: an error.
    pub fn train(
        scene: &Scene,
        integrator: &Integrator,
        settings: &RenderSettings,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<LearntField> {
        match integrator {
            Integrator::Path(_) => Err(Error::msg("the path integrator learns no guiding distribution")),
            Integrator::Guided(g) => {
                if let Some(file) = &settings.load_guiding {
                    return LearntField::load(scene, g, file);
                }
                if g.kind == guided::GuideKind::Guided {
                    // `guided` learns while it renders: render, and keep what it learnt.
                    let (_, learnt) = guided::online::render(scene, g, settings, progress, None)?;
                    let state = GuidingState::new(&learnt.field, g, guided::lobes_for(scene, g)?);
                    let fractions = learnt.fractions.iter().map(|&f| guided::online::render_fraction(f)).collect();
                    return Ok(LearntField::Guided { settings: g.clone(), field: learnt.field, state, fractions });
                }
                let limit = g.training_time_limit(settings.time_budget);
                let (field, lobes, _) = guided::train::train(scene, g, limit, progress)?;
                let state = GuidingState::new(&field, g, lobes);
                Ok(LearntField::Guided { settings: g.clone(), field, state, fractions: Vec::new() })
            }
            Integrator::Ppg(p) => {
                if settings.load_guiding.is_some() || settings.save_guiding.is_some() {
                    return Err(Error::msg("ppg learns while it renders: guiding cache files do not apply"));
                }
                let (_, tree) = ppg::render::render_keeping_tree(scene, p, settings, progress, None)?;
                Ok(LearntField::Ppg { settings: p.clone(), tree })
            }
        }
    }

    /// Read a guiding cache saved for `scene`, for the guided integrator `settings`.
    pub fn load(scene: &Scene, settings: &GuidedSettings, file: &Path) -> Result<LearntField> {
        let field = guided::load_field(file, scene)?;
        let state = GuidingState::new(&field, settings, guided::lobes_for(scene, settings)?);
        Ok(LearntField::Guided { settings: settings.clone(), field, state, fractions: Vec::new() })
    }

    /// Write the field as a guiding cache (`vorba`, `product`; `ppg` has no cache format).
    pub fn save(&self, scene: &Scene, file: &Path) -> Result<()> {
        match self {
            LearntField::Guided { field, .. } => guided::save_field(field, scene, file),
            LearntField::Ppg { .. } => Err(Error::msg("ppg learns while it renders: it has no guiding cache to save")),
        }
    }

    /// The integrator's name.
    pub fn name(&self) -> &'static str {
        match self {
            LearntField::Guided { settings, .. } => settings.kind.name(),
            LearntField::Ppg { .. } => "ppg",
        }
    }

    /// Density per steradian, at the world direction `d`, of the learnt incident-radiance
    /// distribution at point `p` with unit normal `n` (the side the light arrives from): the
    /// record's full learnt mixture (`vorba`, `product`), the leaf's quadtree (`ppg`). Zero where
    /// nothing was learnt (no valid record).
    pub fn pdf(&self, p: [f32; 3], n: [f32; 3], d: [f32; 3]) -> f32 {
        match self {
            LearntField::Guided { field, .. } => field.lookup(p, n).map_or(0.0, |r| r.pdf(d)),
            LearntField::Ppg { tree, .. } => tree.sampling(tree.leaf_at(p).0).pdf(d),
        }
    }

    /// A world direction drawn from the distribution [`LearntField::pdf`] describes at `p`, `n`
    /// from the uniforms `u`, with its density; `None` without a record or for a failed sample.
    pub fn sample(&self, p: [f32; 3], n: [f32; 3], u: [f32; 3]) -> Option<([f32; 3], f32)> {
        match self {
            LearntField::Guided { field, .. } => {
                let r = field.lookup(p, n)?;
                let d = r.sample(u)?;
                let pdf = r.pdf(d);
                (pdf > 0.0 && d.iter().all(|v| v.is_finite())).then_some((d, pdf))
            }
            LearntField::Ppg { tree, .. } => {
                let (d, pdf) = tree.sampling(tree.leaf_at(p).0).sample_with_pdf(u);
                (pdf > 0.0 && d.iter().all(|v| v.is_finite())).then_some((d, pdf))
            }
        }
    }

    /// The spatial records (see [`CacheRecord`]).
    pub fn records(&self) -> Vec<CacheRecord> {
        match self {
            LearntField::Guided { field, .. } => field.records().iter().map(CacheRecord::of_record).collect(),
            LearntField::Ppg { tree, .. } => tree.leaf_boxes().into_iter().map(CacheRecord::of_box).collect(),
        }
    }
}
