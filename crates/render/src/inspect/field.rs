//! A learnt guiding distribution that can be queried anywhere, through the one interface the
//! inspector (and the Python `Guiding` object) asks it: [`InspectField`]. Each guiding field
//! answers it beside its own type: the trained radiance field of `vorba`/`product`/`guided`
//! (Vorba et al. 2014's records) in `integrator::guided::inspect`, the SD-tree of `ppg` in
//! `integrator::ppg::inspect`. Which integrator learns which field is
//! [`Integrator::learn`](crate::integrator::Integrator::learn).

use std::fmt::Debug;
use std::ops::Deref;
use std::path::Path;

use crate::bsdf::{Bsdf, TransportMode};
use crate::error::Result;
use crate::geometry::SurfaceInteraction;
use crate::integrator::guided::vertex::{Guide, GuidedBsdf};
use crate::integrator::path::PathSettings;
use crate::integrator::{Integrator, RenderSettings};
use crate::math::Vec3;
use crate::scene::Scene;

use super::truth::Quantity;
use super::InspectVertex;

/// A density per steradian as a function of the world direction.
pub type Density<'a> = Box<dyn Fn(Vec3) -> f32 + Sync + 'a>;

/// How a field's spatial records partition space, which decides how the cache picture shows them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordKind {
    /// Validity spheres around points (`vorba`, `product`, `guided`): drawn as circles.
    Sphere,
    /// Cells of a subdivision of the scene's box (`ppg`'s S-tree leaves): each gets a tint.
    Cell,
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

/// What a field gives the inspected vertex: its distributions, as functions of the world
/// direction, how the vertex samples, and what the learnt distribution aims at.
pub struct AtVertex<'a> {
    /// The learnt incident-radiance distribution (zero where nothing was learnt).
    pub learnt: Density<'a>,
    /// The learnt map's title.
    pub learnt_title: &'static str,
    /// The BSDF's lobe mixture, where the field has one for this vertex.
    pub bsdf_mixture: Option<Density<'a>>,
    /// The reduced product of radiance and lobe mixtures, where the field builds one.
    pub product: Option<Density<'a>>,
    /// The density the integrator's camera paths sample here.
    pub sampling: Density<'a>,
    /// Whether `bsdf_mixture` is a fitted lobe (not the constant of a diffuse material).
    pub lobe_table: bool,
    /// The record (or `ppg` leaf) the guide comes from.
    pub record: Option<CacheRecord>,
    /// Its index among [`InspectField::records`].
    pub record_index: Option<u32>,
    /// Probability of BSDF sampling.
    pub bsdf_fraction: f32,
    /// How the vertex samples, in words.
    pub guide: String,
    /// What the learnt distribution aims at, in words.
    pub target: String,
    /// The brute-force quantity the learnt radiance aims at.
    pub truth_radiance: Quantity,
    /// The brute-force quantity the product aims at.
    pub truth_product: Quantity,
    /// What the field has to say about this vertex (no record here, …).
    pub notes: Vec<String>,
}

/// What the inspector asks of a learnt guiding field. Directions and points are world
/// coordinates; `n` is the unit normal on the side the light arrives from.
pub trait InspectField: Debug + Send + Sync {
    /// The integrator's name.
    fn name(&self) -> &'static str;

    /// The path settings its camera paths use (depth limits for the brute force).
    fn path_settings(&self) -> &PathSettings;

    /// Density per steradian, at the world direction `d`, of the learnt incident-radiance
    /// distribution at point `p` with normal `n`: the record's full learnt mixture (`vorba`,
    /// `product`), the leaf's quadtree (`ppg`). Zero where nothing was learnt (no valid record).
    fn pdf(&self, p: [f32; 3], n: [f32; 3], d: [f32; 3]) -> f32;

    /// A world direction drawn from the distribution [`InspectField::pdf`] describes at `p`,
    /// `n` from the uniforms `u`, with its density; `None` without a record or for a failed
    /// sample.
    fn sample(&self, p: [f32; 3], n: [f32; 3], u: [f32; 3]) -> Option<([f32; 3], f32)>;

    /// The spatial records (see [`CacheRecord`]).
    fn records(&self) -> Vec<CacheRecord>;

    /// What the records are, for pictures.
    fn record_kind(&self) -> RecordKind;

    /// The index of the record a lookup at `p`, `n` uses, if any.
    fn record_at(&self, p: [f32; 3], n: [f32; 3]) -> Option<u32>;

    /// Write the field as a guiding cache for `scene`; an error for fields without one.
    fn save(&self, scene: &Scene, file: &Path) -> Result<()>;

    /// Build what the field gives `vertex` of `scene` and hand it to `look`, returning what
    /// `look` returns (the distributions borrow buffers that live only for this call).
    fn at_vertex(
        &self,
        scene: &Scene,
        vertex: &InspectVertex,
        look: &mut dyn FnMut(AtVertex<'_>) -> Result<super::Inspection>,
    ) -> Result<super::Inspection>;
}

/// A trained guiding distribution: any [`InspectField`], whose methods it offers.
#[derive(Debug)]
pub struct LearntField(Box<dyn InspectField>);

impl LearntField {
    /// Wrap a field.
    pub fn new(field: impl InspectField + 'static) -> LearntField {
        LearntField(Box::new(field))
    }

    /// Train the guide of `integrator` on `scene` as a render with `settings` would (see
    /// [`Integrator::learn`]); `path` has nothing to learn: an error.
    pub fn train(
        scene: &Scene,
        integrator: &Integrator,
        settings: &RenderSettings,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<LearntField> {
        integrator.learn(scene, settings, progress)
    }
}

impl Deref for LearntField {
    type Target = dyn InspectField;

    fn deref(&self) -> &Self::Target {
        &*self.0
    }
}

/// The density a camera path's vertex at `si` samples with `guide` and BSDF fraction `c`.
pub(crate) fn sampling_density<'a>(bsdf: &'a Bsdf, si: &SurfaceInteraction, guide: Guide<'a>, c: f32) -> Density<'a> {
    let gb = GuidedBsdf::at(si, bsdf, TransportMode::Radiance, guide, c);
    Box::new(move |d: Vec3| gb.pdf(d))
}
