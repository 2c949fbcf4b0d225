//! What the inspector asks of the trained radiance field of `vorba`, `product` and `guided`
//! ([`InspectField`] for [`TrainedField`]): its records' learnt mixtures, the lobe mixture and
//! the product at a vertex, and the density the camera paths sample.

use std::path::Path;

use guiding::{GuidingField, ProductTerms};

use super::lobes::MaterialLobes;
use super::path::vertex_guide;
use super::train::frame_of;
use super::vertex::Guide;
use super::{online, train, GuideKind, GuidedSettings, GuidingState};
use crate::error::Result;
use crate::inspect::field::sampling_density;
use crate::inspect::truth::Quantity;
use crate::inspect::{AtVertex, CacheRecord, Density, InspectField, InspectVertex, Inspection, RecordKind};
use crate::integrator::path::PathSettings;
use crate::integrator::RenderSettings;
use crate::math::Vec3;
use crate::scene::Scene;

/// A trained radiance field with the frozen state rendering reads.
#[derive(Debug)]
pub struct TrainedField {
    /// The integrator's settings.
    pub settings: GuidedSettings,
    /// The trained field (what a cache file holds).
    pub field: GuidingField,
    /// What rendering samples (learnt or reduced mixtures, lobe tables).
    pub state: GuidingState,
    /// `guided`'s learnt probability of BSDF sampling per record index, as rendering uses it;
    /// empty where `bsdf_fraction` holds everywhere (`vorba`, `product`, a loaded cache).
    pub fractions: Vec<f32>,
}

impl TrainedField {
    /// Train as a render with `settings` would: `vorba` and `product` run their
    /// photon/importon passes (or read `settings.load_guiding`), `guided` renders and keeps
    /// what it learnt.
    pub fn learn(
        scene: &Scene,
        g: &GuidedSettings,
        settings: &RenderSettings,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<TrainedField> {
        if let Some(file) = &settings.load_guiding {
            return TrainedField::load(scene, g, file);
        }
        if g.kind == GuideKind::Guided {
            // `guided` learns while it renders: render, and keep what it learnt.
            let (_, learnt) = online::render(scene, g, settings, progress, None)?;
            let state = GuidingState::new(&learnt.field, g, super::lobes_for(scene, g)?);
            let fractions = learnt.fractions.iter().map(|&f| online::render_fraction(f)).collect();
            return Ok(TrainedField { settings: g.clone(), field: learnt.field, state, fractions });
        }
        let limit = g.training_time_limit(settings.time_budget);
        let (field, lobes, _) = train::train(scene, g, limit, progress)?;
        let state = GuidingState::new(&field, g, lobes);
        Ok(TrainedField { settings: g.clone(), field, state, fractions: Vec::new() })
    }

    /// Read a guiding cache saved for `scene`, for the guided integrator `settings`.
    pub fn load(scene: &Scene, settings: &GuidedSettings, file: &Path) -> Result<TrainedField> {
        let field = super::load_field(file, scene)?;
        let state = GuidingState::new(&field, settings, super::lobes_for(scene, settings)?);
        Ok(TrainedField { settings: settings.clone(), field, state, fractions: Vec::new() })
    }
}

impl InspectField for TrainedField {
    fn name(&self) -> &'static str {
        self.settings.kind.name()
    }

    fn path_settings(&self) -> &PathSettings {
        &self.settings.path
    }

    fn pdf(&self, p: [f32; 3], n: [f32; 3], d: [f32; 3]) -> f32 {
        self.field.lookup(p, n).map_or(0.0, |r| r.pdf(d))
    }

    fn sample(&self, p: [f32; 3], n: [f32; 3], u: [f32; 3]) -> Option<([f32; 3], f32)> {
        let r = self.field.lookup(p, n)?;
        let d = r.sample(u)?;
        let pdf = r.pdf(d);
        (pdf > 0.0 && d.iter().all(|v| v.is_finite())).then_some((d, pdf))
    }

    fn records(&self) -> Vec<CacheRecord> {
        self.field.records().iter().map(CacheRecord::of_record).collect()
    }

    fn record_kind(&self) -> RecordKind {
        RecordKind::Sphere
    }

    fn record_at(&self, p: [f32; 3], n: [f32; 3]) -> Option<u32> {
        self.field.lookup(p, n).map(|r| r.index)
    }

    fn save(&self, scene: &Scene, file: &Path) -> Result<()> {
        super::save_field(&self.field, scene, file)
    }

    fn at_vertex(
        &self,
        scene: &Scene,
        vertex: &InspectVertex,
        look: &mut dyn FnMut(AtVertex<'_>) -> Result<Inspection>,
    ) -> Result<Inspection> {
        let TrainedField { settings: g, field: trained, state, fractions } = self;
        let si = vertex.si;
        let bsdf = &scene.bsdfs[vertex.bsdf as usize];
        let (p, n) = (si.p.to_array(), vertex.normal().to_array());
        let mut notes = Vec::new();
        // Buffers the product guides are written into; they outlive the closures that read them.
        let mut product_buffer = ProductTerms::default();
        let mut sampling_buffer = ProductTerms::default();
        let product_state_owned;
        let found = trained.lookup(p, n);
        let record = found.map(|r| CacheRecord::of_record(r.record));
        let record_index = found.map(|r| r.index);
        let learnt: Density<'_> = match found {
            Some(r) => Box::new(move |d: Vec3| r.pdf(d.to_array())),
            None => {
                notes.push("no valid record covers this point: nothing learnt here".into());
                Box::new(|_| 0.0)
            }
        };
        // What `product` samples here (built for `vorba` too, to show what it would do).
        let product_settings = GuidedSettings { kind: GuideKind::Product, ..g.clone() };
        let product_state: &GuidingState = if g.kind.uses_lobes() {
            state
        } else {
            product_state_owned = GuidingState::new(
                trained,
                &product_settings,
                MaterialLobes::build(&scene.bsdfs, &product_settings.lobe_config())?,
            );
            &product_state_owned
        };
        let lobe_table = product_state.lobes.has_table(vertex.bsdf);
        let product_guide = vertex_guide(&product_settings, product_state, &si, bsdf, vertex.bsdf, &mut product_buffer);
        let bsdf_mixture: Option<Density<'_>> = match found {
            Some(r) if product_state.lobes.has_table(vertex.bsdf) => {
                let record_frame = frame_of(r.frame());
                match product_state.lobes.lobe(vertex.bsdf, si.uv, &si.sh, si.wi, &record_frame) {
                    Some(lobe) => Some(Box::new(move |d: Vec3| lobe.pdf_dir(record_frame.to_local(d).to_array()))),
                    None => None,
                }
            }
            Some(_) => {
                notes.push("the material has no glossy lobe table: f is taken as constant (the product is the radiance mixture)".into());
                let nn = vertex.normal();
                Some(Box::new(move |d: Vec3| if d.dot(nn) > 0.0 { 1.0 / (2.0 * std::f32::consts::PI) } else { 0.0 }))
            }
            None => None,
        };
        let product: Option<Density<'_>> = match product_guide {
            Guide::None => None,
            guide => Some(Box::new(move |d: Vec3| guide.pdf(d))),
        };
        let sampling_guide = vertex_guide(g, state, &si, bsdf, vertex.bsdf, &mut sampling_buffer);
        let guided = sampling_guide.is_some();
        // `guided`'s own probability at this record where it learnt one.
        let fraction = record_index.and_then(|i| fractions.get(i as usize)).copied().unwrap_or(g.bsdf_fraction);
        let c = if guided { fraction } else { 1.0 };
        // The two probabilities as the summary prints them (thousandths, summing to one).
        let (c_text, rest_text) = {
            let m = (c * 1000.0).round();
            (format!("{}", m / 1000.0), format!("{}", (1000.0 - m) / 1000.0))
        };
        let words = match (&sampling_guide, g.kind) {
            (Guide::None, _) if !g.guides(bsdf, si.uv, si.wi) => {
                "BSDF sampling only (delta or near-delta lobe)".to_string()
            }
            (Guide::None, _) => "BSDF sampling only (no record)".to_string(),
            (Guide::Radiance { .. } | Guide::Learnt { .. }, _) => {
                format!("{c_text} BSDF + {rest_text} learnt radiance mixture")
            }
            (Guide::Reduced { .. }, _) => {
                format!("{c_text} BSDF + {rest_text} reduced radiance mixture (diffuse: f constant)")
            }
            (Guide::Product { .. }, _) => {
                format!("{c_text} BSDF + {rest_text} product of reduced radiance and BSDF mixtures")
            }
            (Guide::Tree { .. }, _) => String::new(),
        };
        let sampling = sampling_density(bsdf, &si, sampling_guide, fraction);
        let (truth_radiance, truth_product, target) = if g.guide_direct {
            (Quantity::RadianceCos, Quantity::Product, "L_i·cos (guide_direct=true: direct light included)")
        } else {
            (
                Quantity::IndirectCos,
                Quantity::IndirectProduct,
                "indirect L_i·cos (guide_direct=false: NEE samples the emitters seen directly)",
            )
        };
        look(AtVertex {
            learnt,
            learnt_title: "learnt radiance (mixture)",
            bsdf_mixture,
            product,
            sampling,
            lobe_table,
            record,
            record_index,
            bsdf_fraction: c,
            guide: words,
            target: target.to_string(),
            truth_radiance,
            truth_product,
            notes,
        })
    }
}
