//! The spatial cache of Vorba et al. 2014: lazily created records of directional mixtures with
//! validity radii, refreshed progressively from each training pass.
//!
//! A [`GuidingField`] knows points, normals, directions and weights only (like Intel Open PGL's
//! field). One field learns one quantity: a *radiance* field learns from photons and is queried
//! at camera-path or importon vertices; an *importance* field learns from importons and is
//! queried at photon vertices.
//!
//! # Life cycle
//!
//! ```text
//! let mut field = GuidingField::new(FieldConfig::default(), bounds)?;
//! for pass in 0..passes {
//!     field.add_particles(&batch);          // &self, from any thread, any order
//!     field.end_pass();                     // &mut: see below
//!     // other paths query the field, from many threads:
//!     field.query_or_create(p, n);          // &self: the record, or None (queued for creation)
//! }
//! field.flush();                            // create the records queued by the last queries
//! field.lookup(p, n);                       // rendering: &self, lock-free, Sync
//! ```
//!
//! [`GuidingField::end_pass`] (Vorba's `refreshSamples`, preceded by record creation):
//! 1. creates the records queued since the previous pass ([`GuidingField::flush`]) from the
//!    *previous* pass's particles, as Vorba's creation at query time uses the particle tree of
//!    the time;
//! 2. replaces the particle set by the particles added since, sorted into a canonical order,
//!    and rebuilds the particle kd-tree;
//! 3. refreshes every record: kNN of the new particles, one sweep of stepwise EM continuing the
//!    record's statistics ([`EmState::update`], never reinitialised), new validity radius;
//! 4. rebuilds the lookup structure.
//!
//! # Records (Vorba §1.3)
//!
//! A record is created at a query point x with normal n from the `knn` = 250 particles nearest
//! to x within the maximum validity radius. The particles are filtered to the record's
//! hemisphere (direction·n ≥ 1e−3 and particle normal·n ≥ 0.707, Vorba's
//! `ParticleFilterPredicate`), their directions mapped to the [`LambertDisk`] chart of the
//! record's frame, and the mixture fitted with [`EmState::fit_batch`]. With no particle left no
//! record is made. The validity radius follows Vorba's rule (see `record::RadiusRule`): the
//! unit P = scene-bbox diagonal × `size_mult` (0.01); radii are clamped to
//! [`min_radius`, `max_radius`]·P = [0.1, 1]·P; the KL criterion R_α (threshold 5); the kNN
//! radius times [0.5, 1]; undersampled records (< 5·K = 40 particles) take R_min = the kNN
//! radius, and with fewer than 5 particles R_min = the maximum radius; neighbour clamping
//! against records whose normals have a dot product > 0.4 with the new one.
//!
//! # Lookups
//!
//! A query (x, n) is answered by the valid record of least score
//! `|x − x_r|/maxR + 2·√(1.001 − n·n_r)` (maxR the maximum validity radius), valid meaning
//! `|x − x_r| ≤ R_r` and normal term ≤ 1 (n·n_r ≥ 0.751, about 41°); ties go to the lower
//! record index. Vorba's code takes the least-score record among the octree's candidates and
//! rejects the query if *that* record is invalid; here the best *valid* record answers, so a
//! nearby record of the wrong orientation does not hide a valid one. Candidates come from
//! hashed grids over the validity spheres (`grid`), one level per radius octave.
//!
//! # Determinism and concurrency
//!
//! Queries during training only read the frozen lookup structure; a miss appends the query
//! point to a sharded queue. Creation happens at [`GuidingField::flush`], in a canonical order
//! (the queued points sorted by their bits, duplicates removed), so the field depends on the
//! *set* of queries, not on the threads or their timing. Creation runs in rounds: in order,
//! each point not covered by a record (by the lookup rule) nor by a provisional sphere of a
//! point already selected this round (its radius bounded from above by the kNN radius) is
//! selected; the selected records are fitted in parallel (each a pure function of its point and
//! the particles, the EM seed a hash of the point); then they are inserted in order, with
//! neighbour clamping. Points that a provisional sphere deferred are checked again in the next
//! round against the real radii. The last round (`max_rounds`) defers nothing, so every queued
//! point ends covered or without particles. Refreshes update records in parallel and then
//! recompute radii and clamp neighbours sequentially in record order. The result is bit for bit
//! independent of the number of threads.

mod frozen;
mod grid;
mod kdtree;
pub(crate) mod math;
mod record;

pub use frozen::{FrozenField, FrozenMixture, FrozenRecord};
pub use kdtree::{Neighbor, Particle, ParticleTree, LEAF_SIZE};
pub use math::Vec3;
pub use record::{Frame, Record, RecordStats};

use crate::chart::{Chart, LambertDisk};
use crate::em::{EmConfig, EmState, Sample};
use crate::reduce::reduce;
use grid::{GridBuilder, GridParams, SphereGrid};
use math::{dist2, dot, hash_words, is_finite, normalize};
use rayon::prelude::*;
use record::{r_alpha, RadiusInputs, RadiusRule};
use std::fmt;
use std::sync::{Mutex, MutexGuard};

/// Axis-aligned scene bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Lower corner.
    pub min: Vec3,
    /// Upper corner.
    pub max: Vec3,
}

impl Bounds {
    /// Length of the diagonal.
    pub fn diagonal(&self) -> f32 {
        dist2(self.max, self.min).sqrt()
    }
}

/// Parameters of a [`GuidingField`]. [`Default`] is Vorba's configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldConfig {
    /// Stepwise-EM parameters; the domain must be the [`LambertDisk`]'s (default:
    /// `EmConfig::for_chart(&LambertDisk)`, K = 8 components).
    pub em: EmConfig,
    /// Particles per kNN search, 1..=1000 (Vorba: `particles.knn` = 250).
    pub knn: usize,
    /// The unit of radii P as a fraction of the scene-bbox diagonal (Vorba: `globalSizeMult`
    /// = 0.01).
    pub size_mult: f32,
    /// Smallest validity radius, in units of P (Vorba: `cache.minRadius` = 0.1).
    pub min_radius: f32,
    /// Largest validity radius and the kNN search range, in units of P (Vorba:
    /// `cache.maxRadius` = 1).
    pub max_radius: f32,
    /// KL threshold of the criterion R_α (Vorba: `cache.klDivThres` = 5).
    pub kl_threshold: f32,
    /// Lower bound of a radius as a multiple of the kNN radius (Vorba: `photonClampingMin`
    /// = 0.5).
    pub search_clamp_min: f32,
    /// Upper bound of a radius as a multiple of the kNN radius (Vorba: `photonClampingMax`
    /// = 1).
    pub search_clamp_max: f32,
    /// A record is undersampled below `undersampled_coef · K` particles (Vorba: 5).
    pub undersampled_coef: u32,
    /// Whether new and refreshed radii clamp and are clamped by their neighbours (Vorba: on).
    pub neighbour_clamping: bool,
    /// Neighbours count for clamping if their normals' dot product exceeds this (Vorba: 0.4).
    pub neighbour_dot: f32,
    /// Particle filter: minimum dot product of the particle direction with the record normal
    /// (Vorba: 1e−3).
    pub filter_direction_dot: f32,
    /// Particle filter: minimum dot product of the particle's surface normal with the record
    /// normal (Vorba: 0.707).
    pub filter_normal_dot: f32,
    /// Components of each record's pre-reduced mixture for products (default 4).
    pub reduce_components: usize,
    /// Runnalls-bound threshold of the reduction: cheaper merges are made even below the count
    /// (default 1e−3 nats).
    pub reduce_tau: f32,
    /// Creation rounds per flush, ≥ 1 (default 16; see the module docs).
    pub max_rounds: u32,
    /// Parallax compensation (after Ruppert et al. 2020; not in Vorba's code, default off): a
    /// particle with a known distance is fitted by the direction from the record's centre to
    /// the point it came from, instead of its own direction, so that a record near the objects
    /// it sees is not blurred by its own extent. Particles of unknown (infinite) distance, such
    /// as environment light, keep their direction.
    pub parallax: bool,
    /// Seed of the EM initialisations (each record's seed is a hash of this and its point).
    pub seed: u64,
}

impl Default for FieldConfig {
    fn default() -> Self {
        FieldConfig {
            em: EmConfig::for_chart(&LambertDisk),
            knn: 250,
            size_mult: 0.01,
            min_radius: 0.1,
            max_radius: 1.0,
            kl_threshold: 5.0,
            search_clamp_min: 0.5,
            search_clamp_max: 1.0,
            undersampled_coef: 5,
            neighbour_clamping: true,
            neighbour_dot: 0.4,
            filter_direction_dot: 1e-3,
            filter_normal_dot: 0.707,
            reduce_components: 4,
            reduce_tau: 1e-3,
            max_rounds: 16,
            parallax: false,
            seed: 0,
        }
    }
}

/// An invalid [`FieldConfig`] or [`Bounds`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FieldError {
    /// The bounds are not finite or have a zero diagonal.
    InvalidBounds,
    /// A configuration value is out of range (which one).
    InvalidConfig(&'static str),
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FieldError::InvalidBounds => {
                write!(f, "scene bounds must be finite with min ≤ max and a positive diagonal")
            }
            FieldError::InvalidConfig(what) => write!(f, "invalid guiding field configuration: {what}"),
        }
    }
}

impl std::error::Error for FieldError {}

/// A record found by a query, with its index in [`GuidingField::records`].
#[derive(Clone, Copy, Debug)]
pub struct RecordRef<'a> {
    /// Index of the record (stable until the next [`GuidingField::flush`] or
    /// [`GuidingField::end_pass`], which only append records).
    pub index: u32,
    /// The record.
    pub record: &'a Record,
}

impl std::ops::Deref for RecordRef<'_> {
    type Target = Record;
    fn deref(&self) -> &Record {
        self.record
    }
}

/// What a [`GuidingField::flush`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FlushReport {
    /// Distinct queued query points processed.
    pub queries: usize,
    /// Records created.
    pub created: usize,
    /// Points already covered by a record when their turn came.
    pub covered: usize,
    /// Points without particles on their hemisphere (no record).
    pub failed: usize,
    /// Creation rounds run.
    pub rounds: u32,
}

/// What a [`GuidingField::end_pass`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PassReport {
    /// Record creation from the queries queued before the pass ended.
    pub flush: FlushReport,
    /// Particles of the new pass (after sanitising).
    pub particles: usize,
    /// Particles rejected (non-finite, zero vectors, weight not positive and finite).
    pub rejected_particles: usize,
    /// Records that received at least one particle.
    pub refreshed: usize,
    /// Records in the field.
    pub records: usize,
}

/// A queued query point (normal normalised).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Query {
    p: Vec3,
    n: Vec3,
}

impl Query {
    fn bits(&self) -> [u32; 6] {
        [
            self.p[0].to_bits(),
            self.p[1].to_bits(),
            self.p[2].to_bits(),
            self.n[0].to_bits(),
            self.n[1].to_bits(),
            self.n[2].to_bits(),
        ]
    }
}

/// The lookup data of a record, packed (32 bytes, two halves of four f32 the frozen lookup loads
/// as lanes).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(16))]
pub(crate) struct Entry {
    center: Vec3,
    radius2: f32,
    normal: Vec3,
    _pad: f32,
}

const SHARDS: usize = 16;

/// The lookup rule (module docs): among the spheres of `grid` containing `p` whose normals pass
/// the normal test, the one of least score, ties to the lower index.
#[inline]
pub(crate) fn find_in(entries: &[Entry], grid: &SphereGrid, inv_max: f32, p: Vec3, n: Vec3) -> Option<u32> {
    let mut best = (f32::INFINITY, u32::MAX);
    grid.for_each_candidate(p, |i| {
        let e = &entries[i as usize];
        let d2 = dist2(p, e.center);
        if !(d2 <= e.radius2) {
            return;
        }
        let normal_term = 2.0 * (1.001 - dot(n, e.normal)).max(0.0).sqrt();
        if !(normal_term <= 1.0) {
            return;
        }
        let score = d2.sqrt() * inv_max + normal_term;
        if score < best.0 || (score == best.0 && i < best.1) {
            best = (score, i);
        }
    });
    (best.1 != u32::MAX).then_some(best.1)
}

/// The spheres listed where a point lies (either form of the grid).
trait Candidates {
    fn each(&self, p: Vec3, f: &mut dyn FnMut(u32));
}

impl Candidates for GridBuilder {
    fn each(&self, p: Vec3, f: &mut dyn FnMut(u32)) {
        self.for_each_candidate(p, f)
    }
}

impl Candidates for SphereGrid {
    fn each(&self, p: Vec3, f: &mut dyn FnMut(u32)) {
        self.for_each_candidate(p, f)
    }
}

/// Settings derived from a validated configuration.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Derived {
    pub rule: RadiusRule,
    pub max_dist2: f32,
    pub inv_max_radius: f32,
}

/// The particles and settings a gather needs.
struct Gather<'a> {
    tree: &'a ParticleTree,
    knn: usize,
    max_dist2: f32,
    dir_dot: f32,
    normal_dot: f32,
    parallax: bool,
}

/// The filtered kNN particles of a point, as EM samples.
struct Gathered {
    samples: Vec<Sample>,
    weight_sum: f64,
    weighted_distance: f64,
    search_radius: f32,
    count: u32,
}

impl Gather<'_> {
    fn gather(&self, p: Vec3, frame: &Frame, scratch: &mut Vec<Neighbor>) -> Gathered {
        self.tree.knn(p, self.knn, self.max_dist2, scratch);
        let ps = self.tree.particles();
        let n = frame.normal;
        let mut max_d2 = 0.0f32;
        // Kept neighbours, ordered by particle index: stepwise EM is order dependent, and the
        // index order (a hash order of the pass) is uncorrelated with distance or direction.
        let mut kept: Vec<(u32, Vec3, f32)> = Vec::with_capacity(scratch.len());
        for nb in scratch.iter() {
            let q = &ps[nb.index as usize];
            let Some((direction, distance)) = self.seen_from(q, p) else { continue };
            if dot(direction, n) >= self.dir_dot && dot(q.normal, n) >= self.normal_dot {
                kept.push((nb.index, direction, distance));
                max_d2 = max_d2.max(nb.dist2);
            }
        }
        kept.sort_unstable_by_key(|k| k.0);
        let mut out = Gathered {
            samples: Vec::with_capacity(kept.len()),
            weight_sum: 0.0,
            weighted_distance: 0.0,
            search_radius: max_d2.sqrt(),
            count: 0,
        };
        for (i, direction, distance) in kept {
            let q = &ps[i as usize];
            if let Some(point) = LambertDisk.to_chart(frame.to_local(direction)) {
                out.samples.push(Sample { point, weight: q.weight });
                out.weight_sum += q.weight as f64;
                out.weighted_distance += q.weight as f64 * distance as f64;
            }
        }
        out.count = out.samples.len() as u32;
        out
    }

    /// The direction and distance of particle `q`'s source as seen from `p`: its own with
    /// parallax off or an unknown (infinite) distance; else the direction from `p` to the point
    /// it came from, `q.position + q.distance·q.direction`. `None` when that point is `p`.
    #[inline]
    fn seen_from(&self, q: &Particle, p: Vec3) -> Option<(Vec3, f32)> {
        if !self.parallax || !q.distance.is_finite() {
            return Some((q.direction, q.distance));
        }
        let d: Vec3 = std::array::from_fn(|a| q.position[a] + q.distance * q.direction[a] - p[a]);
        let len = dot(d, d).sqrt();
        normalize(d).map(|u| (u, len))
    }
}

/// The spatial cache of directional mixtures (see the module docs).
pub struct GuidingField {
    pub(crate) config: FieldConfig,
    pub(crate) bounds: Bounds,
    pub(crate) pass: u32,
    pub(crate) records: Vec<Record>,
    derived: Derived,
    params: GridParams,
    entries: Vec<Entry>,
    grid: SphereGrid,
    particles: ParticleTree,
    staged: Mutex<Vec<Particle>>,
    pending: Vec<Mutex<Vec<Query>>>,
}

impl fmt::Debug for GuidingField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GuidingField")
            .field("bounds", &self.bounds)
            .field("pass", &self.pass)
            .field("records", &self.records.len())
            .field("particles", &self.particles.len())
            .finish_non_exhaustive()
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking thread cannot leave a Vec half-pushed: the data stays usable.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Checks a configuration and bounds; returns the configuration with the EM settings as
/// [`EmState::new`] clamps them, and the derived settings.
pub(crate) fn validate(config: &FieldConfig, bounds: &Bounds) -> Result<(FieldConfig, Derived), FieldError> {
    let ok_bounds = is_finite(bounds.min) && is_finite(bounds.max) && (0..3).all(|a| bounds.min[a] <= bounds.max[a]);
    let diag = bounds.diagonal();
    if !ok_bounds || !(diag > 0.0) || !diag.is_finite() {
        return Err(FieldError::InvalidBounds);
    }
    let c = config;
    let pos = |v: f32| v > 0.0 && v.is_finite();
    if c.em.domain != LambertDisk.domain() {
        return Err(FieldError::InvalidConfig("em.domain must be the Lambert disk's"));
    }
    if !(1..=1000).contains(&c.knn) {
        return Err(FieldError::InvalidConfig("knn must be in 1..=1000"));
    }
    if !pos(c.size_mult) || !pos(c.min_radius) || !pos(c.max_radius) || c.min_radius > c.max_radius {
        return Err(FieldError::InvalidConfig("size_mult, min_radius, max_radius must be positive, min ≤ max"));
    }
    if c.max_radius / c.min_radius > (1u32 << (grid::MAX_LEVELS - 2)) as f32 {
        return Err(FieldError::InvalidConfig("max_radius / min_radius is too large"));
    }
    let unit = diag * c.size_mult;
    let (min_v, max_v) = (unit * c.min_radius, unit * c.max_radius);
    if !pos(min_v) || !pos(max_v) || !pos(max_v * max_v) {
        return Err(FieldError::InvalidConfig("validity radii out of the range of f32"));
    }
    if !pos(c.kl_threshold)
        || !(c.search_clamp_min >= 0.0)
        || !pos(c.search_clamp_max)
        || !c.search_clamp_min.is_finite()
    {
        return Err(FieldError::InvalidConfig("kl_threshold, search_clamp_* must be positive and finite"));
    }
    for v in [c.neighbour_dot, c.filter_direction_dot, c.filter_normal_dot] {
        if !(-1.0..=1.0).contains(&v) {
            return Err(FieldError::InvalidConfig("dot-product thresholds must be in [−1, 1]"));
        }
    }
    if c.reduce_components == 0 || !(c.reduce_tau >= 0.0) || !c.reduce_tau.is_finite() {
        return Err(FieldError::InvalidConfig("reduce_components ≥ 1, reduce_tau ≥ 0 finite"));
    }
    if c.max_rounds == 0 {
        return Err(FieldError::InvalidConfig("max_rounds must be ≥ 1"));
    }
    let mut config = c.clone();
    config.em = EmState::new(c.em.clone(), 0).config().clone();
    let derived = Derived {
        rule: RadiusRule {
            clamp_min: c.search_clamp_min,
            clamp_max: c.search_clamp_max,
            min_validity: min_v,
            max_validity: max_v,
        },
        max_dist2: max_v * max_v,
        inv_max_radius: 1.0 / max_v,
    };
    Ok((config, derived))
}

impl GuidingField {
    /// An empty field for a scene with the given bounds.
    pub fn new(config: FieldConfig, bounds: Bounds) -> Result<Self, FieldError> {
        let (config, derived) = validate(&config, &bounds)?;
        let params = GridParams::new(bounds.min, derived.rule.min_validity, derived.rule.max_validity);
        Ok(GuidingField {
            config,
            bounds,
            pass: 0,
            records: Vec::new(),
            derived,
            params,
            entries: Vec::new(),
            grid: SphereGrid::empty(params),
            particles: ParticleTree::default(),
            staged: Mutex::new(Vec::new()),
            pending: (0..SHARDS).map(|_| Mutex::new(Vec::new())).collect(),
        })
    }

    /// A field from saved parts (persistence): records are taken as they are, the lookup
    /// structure is rebuilt; no particles.
    pub(crate) fn from_parts(
        config: FieldConfig,
        bounds: Bounds,
        pass: u32,
        records: Vec<Record>,
    ) -> Result<Self, FieldError> {
        let mut f = GuidingField::new(config, bounds)?;
        f.pass = pass;
        f.records = records;
        f.rebuild_lookup();
        Ok(f)
    }

    /// The configuration in use (EM settings clamped).
    pub fn config(&self) -> &FieldConfig {
        &self.config
    }

    /// The scene bounds.
    pub fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    /// Passes ended so far.
    pub fn pass(&self) -> u32 {
        self.pass
    }

    /// Smallest and largest validity radius in world units.
    pub fn radius_range(&self) -> (f32, f32) {
        (self.derived.rule.min_validity, self.derived.rule.max_validity)
    }

    /// The records.
    pub fn records(&self) -> &[Record] {
        &self.records
    }

    /// The particles of the latest pass.
    pub fn particles(&self) -> &ParticleTree {
        &self.particles
    }

    /// Query points queued for creation.
    pub fn pending_queries(&self) -> usize {
        self.pending.iter().map(|s| lock(s).len()).sum()
    }

    /// Starts a pass: discards the particles added since the last [`GuidingField::end_pass`]
    /// (an aborted pass). Optional: a pass is simply the particles added between two
    /// `end_pass` calls.
    pub fn begin_pass(&mut self) {
        lock(&self.staged).clear();
    }

    /// Adds particles to the pass under way (thread-safe; the order of calls does not matter,
    /// the particles are sorted at [`GuidingField::end_pass`]).
    pub fn add_particles(&self, particles: &[Particle]) {
        lock(&self.staged).extend_from_slice(particles);
    }

    /// The record answering a query at `p` with unit normal `n` (see the module docs), or
    /// `None`. Lock-free; `n` must be unit length.
    #[inline]
    pub fn lookup(&self, p: Vec3, n: Vec3) -> Option<RecordRef<'_>> {
        let i = self.find(p, n)?;
        Some(RecordRef { index: i, record: &self.records[i as usize] })
    }

    /// [`GuidingField::lookup`] during training: on a miss the point is queued for creation at
    /// the next [`GuidingField::flush`] (or [`GuidingField::end_pass`]) and `None` is returned.
    /// Thread-safe (a miss takes one of 16 shard locks); a queued point costs 24 bytes until the
    /// flush, so rendering should use [`GuidingField::lookup`]. Non-finite points or normals
    /// are ignored.
    pub fn query_or_create(&self, p: Vec3, n: Vec3) -> Option<RecordRef<'_>> {
        if let Some(r) = self.lookup(p, n) {
            return Some(r);
        }
        if is_finite(p) {
            if let Some(n) = normalize(n) {
                let q = Query { p, n };
                let shard = (hash_words(0, &q.bits()) % SHARDS as u64) as usize;
                lock(&self.pending[shard]).push(q);
            }
        }
        None
    }

    #[inline]
    fn find(&self, p: Vec3, n: Vec3) -> Option<u32> {
        find_in(&self.entries, &self.grid, self.derived.inv_max_radius, p, n)
    }

    fn rebuild_lookup(&mut self) {
        self.entries = self
            .records
            .iter()
            .map(|r| Entry { center: r.position, radius2: r.radius * r.radius, normal: r.frame.normal, _pad: 0.0 })
            .collect();
        let mut b = GridBuilder::new(self.params);
        for (i, r) in self.records.iter().enumerate() {
            b.insert(i as u32, r.position, r.radius);
        }
        self.grid = b.freeze();
    }

    /// Whether a valid record covers the query (the lookup rule), among `records` listed in `grid`.
    fn covered(records: &[Record], grid: &GridBuilder, q: &Query) -> bool {
        let mut hit = false;
        grid.for_each_candidate(q.p, |i| {
            let r = &records[i as usize];
            if !hit
                && dist2(q.p, r.position) <= r.radius * r.radius
                && 2.0 * (1.001 - dot(q.n, r.frame.normal)).max(0.0).sqrt() <= 1.0
            {
                hit = true;
            }
        });
        hit
    }

    /// Neighbour bound R_near of a record at (p, n) and the neighbours it clamps: records other
    /// than `skip` whose sphere contains p and whose normal has a dot product > neighbour_dot.
    fn neighbours(
        &self,
        records: &[Record],
        grid: &impl Candidates,
        p: Vec3,
        n: Vec3,
        skip: u32,
    ) -> (f32, Vec<(u32, f32)>) {
        let mut r_near = f32::INFINITY;
        let mut list = Vec::new();
        if !self.config.neighbour_clamping {
            return (r_near, list);
        }
        let nd = self.config.neighbour_dot;
        grid.each(p, &mut |i| {
            if i == skip {
                return;
            }
            let r = &records[i as usize];
            let d2 = dist2(p, r.position);
            if d2 <= r.radius * r.radius && dot(r.frame.normal, n) > nd {
                let d = d2.sqrt();
                r_near = r_near.min(d + r.radius);
                list.push((i, d));
            }
        });
        (r_near, list)
    }

    fn gather_settings(&self) -> Gather<'_> {
        Gather {
            tree: &self.particles,
            knn: self.config.knn,
            max_dist2: self.derived.max_dist2,
            dir_dot: self.config.filter_direction_dot,
            normal_dot: self.config.filter_normal_dot,
            parallax: self.config.parallax,
        }
    }

    fn undersampled_limit(&self) -> u64 {
        self.config.undersampled_coef as u64 * self.config.em.components as u64
    }

    /// Creates the records queued by [`GuidingField::query_or_create`] from the current
    /// particles (see the module docs), then rebuilds the lookup structure. Without particles
    /// the queue is dropped.
    pub fn flush(&mut self) -> FlushReport {
        let mut queries: Vec<Query> = Vec::new();
        for s in &self.pending {
            queries.append(&mut lock(s));
        }
        queries.sort_unstable_by_key(Query::bits);
        queries.dedup_by_key(|q| q.bits());
        let mut report = FlushReport { queries: queries.len(), ..FlushReport::default() };
        if queries.is_empty() {
            return report;
        }
        if self.particles.is_empty() {
            report.failed = queries.len();
            return report;
        }
        let mut grid = GridBuilder::new(self.params);
        for (i, r) in self.records.iter().enumerate() {
            grid.insert(i as u32, r.position, r.radius);
        }
        let rule = self.derived.rule;
        let mut remaining = queries;
        let mut scratch = Vec::new();
        while !remaining.is_empty() && report.rounds < self.config.max_rounds {
            report.rounds += 1;
            let last = report.rounds == self.config.max_rounds;
            // Selection, in order.
            let mut prov = GridBuilder::new(self.params);
            let mut selected: Vec<(Query, Frame, Gathered)> = Vec::new();
            let mut deferred = Vec::new();
            {
                let g = self.gather_settings();
                for q in remaining {
                    if Self::covered(&self.records, &grid, &q) {
                        report.covered += 1;
                        continue;
                    }
                    if !last {
                        let mut hit = false;
                        prov.for_each_candidate(q.p, |i| {
                            let (c, f, ref gth) = selected[i as usize];
                            let r = rule.upper_bound(gth.search_radius, gth.count);
                            if !hit
                                && dist2(q.p, c.p) <= r * r
                                && 2.0 * (1.001 - dot(q.n, f.normal)).max(0.0).sqrt() <= 1.0
                            {
                                hit = true;
                            }
                        });
                        if hit {
                            deferred.push(q);
                            continue;
                        }
                    }
                    let frame = Frame::from_normal(q.n);
                    let gth = g.gather(q.p, &frame, &mut scratch);
                    if gth.count == 0 {
                        report.failed += 1;
                        continue;
                    }
                    prov.insert(selected.len() as u32, q.p, rule.upper_bound(gth.search_radius, gth.count));
                    selected.push((q, frame, gth));
                }
            }
            // Fitting, in parallel (pure functions of the point and the particles).
            let fitted: Vec<(Record, f32, Gathered)> =
                selected.into_par_iter().map(|(q, frame, gth)| self.fit_new(q, frame, gth)).collect();
            // Insertion, in order.
            for (mut rec, r_alpha, gth) in fitted {
                let idx = self.records.len() as u32;
                let (p, n) = (rec.position, rec.frame.normal);
                let (r_near, list) = self.neighbours(&self.records, &grid, p, n, u32::MAX);
                let radius = rule.radius(&RadiusInputs {
                    search_radius: gth.search_radius,
                    found: gth.count,
                    undersampled: rec.stats.undersampled,
                    r_alpha,
                    r_near,
                    current: f32::INFINITY,
                });
                for (j, d) in list {
                    let other = &mut self.records[j as usize];
                    other.radius = other.radius.min(radius + d);
                }
                rec.radius = radius;
                grid.insert(idx, p, radius);
                self.records.push(rec);
                report.created += 1;
            }
            remaining = deferred;
        }
        self.rebuild_lookup();
        report
    }

    /// A new record at q fitted to its particles (radius not yet set), with its R_α.
    fn fit_new(&self, q: Query, frame: Frame, gth: Gathered) -> (Record, f32, Gathered) {
        let seed = hash_words(self.config.seed, &q.bits());
        let mut em = EmState::new(self.config.em.clone(), seed);
        let info = em.fit_batch(&gth.samples);
        let stats = RecordStats {
            particles: gth.count as u64,
            weight_sum: gth.weight_sum,
            weighted_distance: gth.weighted_distance,
            search_radius: gth.search_radius,
            last_found: gth.count,
            undersampled: (info.samples as u64) < self.undersampled_limit(),
            created_pass: self.pass,
            updates: 0,
        };
        let ra = r_alpha(em.mixture(), self.config.kl_threshold, stats.mean_distance());
        let reduced = reduce(em.mixture(), self.config.reduce_components, self.config.reduce_tau as f64).0;
        let rec = Record { position: q.p, frame, radius: f32::INFINITY, em, reduced, stats };
        (rec, ra, gth)
    }

    /// Ends a training pass (see the module docs): creates the queued records from the previous
    /// particles, installs the particles added since, refreshes every record with them and
    /// rebuilds the lookup structure.
    pub fn end_pass(&mut self) -> PassReport {
        let flush = self.flush();
        let staged = std::mem::take(&mut *lock(&self.staged));
        let total = staged.len();
        let mut ps: Vec<(u64, [u32; 11], Particle)> = staged
            .iter()
            .filter_map(Particle::sanitized)
            .map(|p| {
                let bits = p.bits();
                (hash_words(0x5eed, &bits), bits, p)
            })
            .collect();
        // Canonical order: by a hash of the particle (pseudo-random, so stepwise EM sees no
        // spatial or directional trend), ties by the bits (equal bits: identical particles).
        ps.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)));
        let particles: Vec<Particle> = ps.into_iter().map(|t| t.2).collect();
        let n = particles.len();
        self.particles = ParticleTree::build(particles);
        let refreshed = self.refresh();
        self.pass = self.pass.saturating_add(1);
        PassReport { flush, particles: n, rejected_particles: total - n, refreshed, records: self.records.len() }
    }

    /// Vorba's progressive refresh with the current particles; returns the number of records
    /// that received particles.
    fn refresh(&mut self) -> usize {
        if self.records.is_empty() {
            return 0;
        }
        let g = Gather {
            tree: &self.particles,
            knn: self.config.knn,
            max_dist2: self.derived.max_dist2,
            dir_dot: self.config.filter_direction_dot,
            normal_dot: self.config.filter_normal_dot,
            parallax: self.config.parallax,
        };
        let kl = self.config.kl_threshold;
        let limit = self.undersampled_limit();
        let (rc, rt) = (self.config.reduce_components, self.config.reduce_tau as f64);
        // Per record, in parallel: new statistics, R_α and the search of this pass.
        let inputs: Vec<(f32, f32, u32)> = self
            .records
            .par_iter_mut()
            .map_init(Vec::new, |scratch, rec| {
                let gth = g.gather(rec.position, &rec.frame, scratch);
                if gth.count > 0 {
                    rec.em.update(&gth.samples);
                    let s = &mut rec.stats;
                    s.particles = s.particles.saturating_add(gth.count as u64);
                    s.weight_sum += gth.weight_sum;
                    s.weighted_distance += gth.weighted_distance;
                    s.undersampled = s.undersampled && s.particles < limit;
                    s.updates = s.updates.saturating_add(1);
                    rec.reduced = reduce(rec.em.mixture(), rc, rt).0;
                }
                rec.stats.search_radius = gth.search_radius;
                rec.stats.last_found = gth.count;
                (r_alpha(rec.em.mixture(), kl, rec.stats.mean_distance()), gth.search_radius, gth.count)
            })
            .collect();
        let refreshed = inputs.iter().filter(|t| t.2 > 0).count();
        // Radii and neighbour clamping, in record order. The grid was built with radii at least
        // the current ones (radii never grow here), so it lists every containing sphere.
        let rule = self.derived.rule;
        let records = std::mem::take(&mut self.records);
        let mut records = records;
        for (i, &(ra, sr, found)) in inputs.iter().enumerate() {
            let (p, n, cur, under) = {
                let r = &records[i];
                (r.position, r.frame.normal, r.radius, r.stats.undersampled)
            };
            let (r_near, list) = { self.neighbours(&records, &self.grid, p, n, i as u32) };
            let radius = rule.radius(&RadiusInputs {
                search_radius: sr,
                found,
                undersampled: under,
                r_alpha: ra,
                r_near,
                current: cur,
            });
            records[i].radius = radius;
            for (j, d) in list {
                let other = &mut records[j as usize];
                other.radius = other.radius.min(radius + d);
            }
        }
        self.records = records;
        self.rebuild_lookup();
        refreshed
    }

    /// Releases what only training needs: the particle set and its kd-tree, the staged
    /// particles and the queued queries (their capacity too). Lookups are unaffected; a later
    /// [`GuidingField::end_pass`] refreshes from the particles added after this call. Called
    /// when training ends, so that [`GuidingField::memory_bytes`] is what rendering holds.
    pub fn release_training_data(&mut self) {
        self.particles = ParticleTree::build(Vec::new());
        *lock(&self.staged) = Vec::new();
        for shard in &self.pending {
            *lock(shard) = Vec::new();
        }
        self.records.shrink_to_fit();
        self.entries.shrink_to_fit();
    }

    /// Memory held by the field in bytes (records, lookup structure, particles, queues).
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.records.capacity() * std::mem::size_of::<Record>()
            + self.entries.capacity() * std::mem::size_of::<Entry>()
            + self.grid.memory_bytes()
            + self.particles.memory_bytes()
            + lock(&self.staged).capacity() * std::mem::size_of::<Particle>()
            + self.pending.iter().map(|s| lock(s).capacity() * std::mem::size_of::<Query>()).sum::<usize>()
    }
}

#[cfg(test)]
pub(crate) mod tests;
