//! What the inspector asks of `ppg`'s SD-tree ([`InspectField`] for [`LearntTree`]): the
//! quadtree of the leaf around a point, and the density the camera paths sample with it.

use std::path::Path;

use guiding::sdtree::SdTree;

use super::PpgSettings;
use crate::error::{Error, Result};
use crate::inspect::field::sampling_density;
use crate::inspect::truth::Quantity;
use crate::inspect::{AtVertex, CacheRecord, Density, InspectField, InspectVertex, Inspection, RecordKind};
use crate::integrator::guided::vertex::Guide;
use crate::integrator::path::PathSettings;
use crate::integrator::RenderSettings;
use crate::math::Vec3;
use crate::scene::Scene;

/// The SD-tree whose sampling trees guided the kept iteration.
#[derive(Debug)]
pub struct LearntTree {
    /// The integrator's settings.
    pub settings: PpgSettings,
    /// The tree.
    pub tree: SdTree,
}

impl LearntTree {
    /// Render the iterations as a render with `settings` would, and keep the tree. Guiding
    /// cache files do not apply: an error.
    pub fn learn(
        scene: &Scene,
        p: &PpgSettings,
        settings: &RenderSettings,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<LearntTree> {
        if settings.load_guiding.is_some() || settings.save_guiding.is_some() {
            return Err(Error::msg("ppg learns while it renders: guiding cache files do not apply"));
        }
        let (_, tree) = super::render::render_keeping_tree(scene, p, settings, progress, None)?;
        Ok(LearntTree { settings: p.clone(), tree })
    }
}

impl InspectField for LearntTree {
    fn name(&self) -> &'static str {
        "ppg"
    }

    fn path_settings(&self) -> &PathSettings {
        &self.settings.path
    }

    fn pdf(&self, p: [f32; 3], _n: [f32; 3], d: [f32; 3]) -> f32 {
        self.tree.sampling(self.tree.leaf_at(p).0).pdf(d)
    }

    fn sample(&self, p: [f32; 3], _n: [f32; 3], u: [f32; 3]) -> Option<([f32; 3], f32)> {
        let (d, pdf) = self.tree.sampling(self.tree.leaf_at(p).0).sample_with_pdf(u);
        (pdf > 0.0 && d.iter().all(|v| v.is_finite())).then_some((d, pdf))
    }

    fn records(&self) -> Vec<CacheRecord> {
        self.tree.leaf_boxes().into_iter().map(CacheRecord::of_box).collect()
    }

    fn record_kind(&self) -> RecordKind {
        RecordKind::Cell
    }

    fn record_at(&self, p: [f32; 3], _n: [f32; 3]) -> Option<u32> {
        Some(self.tree.leaf_at(p).0)
    }

    fn save(&self, _scene: &Scene, _file: &Path) -> Result<()> {
        Err(Error::msg("ppg learns while it renders: it has no guiding cache to save"))
    }

    fn at_vertex(
        &self,
        scene: &Scene,
        vertex: &InspectVertex,
        look: &mut dyn FnMut(AtVertex<'_>) -> Result<Inspection>,
    ) -> Result<Inspection> {
        let LearntTree { settings: ps, tree } = self;
        let si = vertex.si;
        let bsdf = &scene.bsdfs[vertex.bsdf as usize];
        let p = si.p.to_array();
        let (leaf, _) = tree.leaf_at(p);
        let record = Some(CacheRecord::of_box(tree.leaf_boxes()[leaf as usize]));
        let dtree = tree.sampling(leaf);
        let learnt: Density<'_> = Box::new(move |d: Vec3| dtree.pdf(d.to_array()));
        let c =
            if ps.fraction_loss != guiding::FractionLoss::None { tree.bsdf_fraction(leaf) } else { ps.bsdf_fraction };
        let sampling = sampling_density(bsdf, &si, Guide::Tree { tree: dtree }, c);
        look(AtVertex {
            learnt,
            learnt_title: "learnt radiance (quadtree)",
            bsdf_mixture: None,
            product: None,
            sampling,
            lobe_table: false,
            record,
            record_index: Some(leaf),
            bsdf_fraction: c,
            guide: format!("{c} BSDF + {} quadtree of leaf {leaf}", 1.0 - c),
            target: "L_i as ppg splats it: the indirect light plus the emission seen directly, weighted by the power heuristic of this vertex's sampling density against NEE".to_string(),
            truth_radiance: Quantity::MisRadiance,
            truth_product: Quantity::MisProduct,
            notes: Vec::new(),
        })
    }
}
