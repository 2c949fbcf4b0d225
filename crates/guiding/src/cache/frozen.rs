//! The frozen field: what rendering reads from a trained [`GuidingField`], and nothing else.
//!
//! Training needs per record the stepwise-EM statistics, the particle statistics and the
//! particle set; rendering needs only the lookup structure and one mixture per record. A
//! [`FrozenField`] keeps the validity spheres (centre, radius, normal), a hashed grid over them
//! of its own and, per record, either the learnt mixture or its up-front reduction as a
//! render-time [`GuideMixture`] of capacity `N` (8 for the learnt mixtures, 4 for the reduced
//! ones). Lookups follow exactly the rule of [`GuidingField::lookup`] (same score and
//! tie-break), so a frozen field answers every query with the record the training field would
//! have chosen; they cost less: the grid merges radius levels holding few spheres into the next
//! one up (one probe where the training grid makes two or three), and a cell's candidates are
//! tested four at a time without branches. A lookup is a chain of dependent reads (hash slot,
//! cell list, spheres, mixture) that mostly miss the caches in a render, so the lookup only
//! starts fetching the mixture (emptiness comes from a bit set), and its caller can work
//! meanwhile.

use super::grid::{GridBuilder, SphereGrid};
use super::math::Vec3;
use super::{Entry, GuidingField};
use crate::cache::record::Frame;
use crate::distribution::GuideMixture;
use crate::gmm::{Component, Mixture};
use crate::reduce::reduce;
use crate::simd::F4;

/// Which mixture of each record a frozen field keeps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrozenMixture {
    /// The learnt mixture ([`crate::Record::mixture`]).
    Learnt,
    /// The reduced mixture for products ([`crate::Record::reduced`]).
    Reduced,
}

/// A trained field reduced to what lookups and sampling need (see the module docs).
#[derive(Clone, Debug)]
pub struct FrozenField<const N: usize> {
    entries: Vec<Entry>,
    grid: SphereGrid,
    inv_max_radius: f32,
    mixtures: Vec<GuideMixture<N>>,
    /// Bit i: record i's mixture is not empty.
    nonempty: Vec<u64>,
}

/// A record of a frozen field.
#[derive(Clone, Copy, Debug)]
pub struct FrozenRecord<'a, const N: usize> {
    /// Index of the record (as in the training field).
    pub index: u32,
    /// The local frame of the mixture's chart (z = the record's normal).
    pub frame: Frame,
    /// The mixture in the Lambert disk of `frame`, laid out for rendering.
    pub mixture: &'a GuideMixture<N>,
}

/// `m` in a mixture of capacity `N`: copied lane by lane (bit for bit) when it fits, else
/// reduced to `N` components first (moment-preserving merges). `None` for an empty mixture.
fn fit_capacity<const M: usize, const N: usize>(m: &Mixture<M>) -> Option<Mixture<N>> {
    if m.is_empty() {
        return None;
    }
    if m.len() > N {
        let r = reduce(m, N, 0.0).0;
        let components: Vec<Component> = r.components().collect();
        return Mixture::<N>::from_components(&components);
    }
    let mut out = Mixture::<N>::new();
    let k = m.len();
    out.len = k;
    out.weight[..k].copy_from_slice(&m.weight[..k]);
    out.log_weight[..k].copy_from_slice(&m.log_weight[..k]);
    out.mean_x[..k].copy_from_slice(&m.mean_x[..k]);
    out.mean_y[..k].copy_from_slice(&m.mean_y[..k]);
    out.prec_xx[..k].copy_from_slice(&m.prec_xx[..k]);
    out.prec_xy[..k].copy_from_slice(&m.prec_xy[..k]);
    out.prec_yy[..k].copy_from_slice(&m.prec_yy[..k]);
    out.log_norm[..k].copy_from_slice(&m.log_norm[..k]);
    Some(out)
}

impl GuidingField {
    /// The frozen field of this trained field, keeping the `which` mixture of every record.
    /// Records whose mixture is empty keep an empty mixture (lookups then find no guide).
    pub fn freeze<const N: usize>(&self, which: FrozenMixture) -> FrozenField<N> {
        let mixtures: Vec<GuideMixture<N>> = self
            .records
            .iter()
            .map(|r| {
                let m = match which {
                    FrozenMixture::Learnt => fit_capacity::<{ crate::gmm::MAX_COMPONENTS }, N>(r.mixture()),
                    FrozenMixture::Reduced => fit_capacity::<{ crate::gmm::MAX_COMPONENTS }, N>(r.reduced()),
                };
                m.and_then(|m| GuideMixture::from_mixture(&m)).unwrap_or_default()
            })
            .collect();
        // A grid of its own, with sparse radius levels merged: fewer probes per query.
        let spheres: Vec<(u32, Vec3, f32)> =
            self.records.iter().enumerate().map(|(i, r)| (i as u32, r.position, r.radius)).collect();
        let grid = GridBuilder::merged(self.params, &spheres).freeze();
        let mut nonempty = vec![0u64; mixtures.len().div_ceil(64)];
        for (i, m) in mixtures.iter().enumerate() {
            if !m.is_empty() {
                nonempty[i / 64] |= 1 << (i % 64);
            }
        }
        FrozenField {
            entries: self.entries.clone(),
            grid,
            inv_max_radius: self.derived.inv_max_radius,
            mixtures,
            nonempty,
        }
    }
}

/// Candidates tested at once.
const LANES: usize = 4;

impl<const N: usize> FrozenField<N> {
    /// The record answering a query at `p` with unit normal `n` (the rule of
    /// [`GuidingField::lookup`]), or `None`. Lock-free.
    #[inline]
    pub fn lookup(&self, p: Vec3, n: Vec3) -> Option<FrozenRecord<'_, N>> {
        // The rule of `find_in` without its branches: a cell's candidates four at a time (two
        // loads per sphere, transposed into lanes), each value computed in the same order (so
        // the same record wins, bit for bit), the best per lane kept by selects and the lanes
        // reduced at the end. Indices are compared as i32 (records are far fewer than 2³¹);
        // unused lanes hold a sphere no point is inside.
        let mut best_score = F4::splat(f32::INFINITY);
        let mut best_index = F4::from_bits([i32::MAX; LANES]);
        let (px, py, pz) = (F4::splat(p[0]), F4::splat(p[1]), F4::splat(p[2]));
        let (nx, ny, nz) = (F4::splat(n[0]), F4::splat(n[1]), F4::splat(n[2]));
        let (inv_max, limit) = (F4::splat(self.inv_max_radius), F4::splat(1.001));
        let (zero, one, two) = (F4::splat(0.0), F4::splat(1.0), F4::splat(2.0));
        self.grid.for_each_cell(p, |items| {
            for group in items.chunks(LANES) {
                let mut rows = [[F4::new([0.0, 0.0, 0.0, -1.0]); LANES], [F4::splat(0.0); LANES]];
                let mut index = [i32::MAX; LANES];
                for (l, &i) in group.iter().enumerate() {
                    let e = &self.entries[i as usize];
                    rows[0][l] = F4::new([e.center[0], e.center[1], e.center[2], e.radius2]);
                    rows[1][l] = F4::new([e.normal[0], e.normal[1], e.normal[2], 0.0]);
                    index[l] = i as i32;
                }
                let [cx, cy, cz, r2] = F4::transpose(rows[0]);
                let [ex, ey, ez, _] = F4::transpose(rows[1]);
                let index = F4::from_bits(index);
                let (dx, dy, dz) = (px - cx, py - cy, pz - cz);
                let d2 = dx * dx + dy * dy + dz * dz;
                let dn = nx * ex + ny * ey + nz * ez;
                let normal_term = two * (limit - dn).max(zero).sqrt();
                let score = d2.sqrt() * inv_max + normal_term;
                let valid = d2.le(r2).and(normal_term.le(one));
                let better = valid.and(score.lt(best_score).or(score.eq(best_score).and(index.lt_bits(best_index))));
                best_score = F4::select(better, score, best_score);
                best_index = F4::select(better, index, best_index);
            }
        });
        let (best_score, best_index) = (best_score.to_array(), best_index.bits());
        let mut best = (best_score[0], best_index[0]);
        for l in 1..LANES {
            if best_score[l] < best.0 || (best_score[l] == best.0 && best_index[l] < best.1) {
                best = (best_score[l], best_index[l]);
            }
        }
        if best.1 == i32::MAX {
            return None;
        }
        let i = best.1 as u32;
        // Emptiness from the bit set, so that the mixture itself is only fetched (started here)
        // and the caller can do other work before it reads it.
        if self.nonempty.get(i as usize / 64).is_none_or(|w| w & (1 << (i % 64)) == 0) {
            return None;
        }
        let mixture = self.mixtures.get(i as usize)?;
        let bytes: *const u8 = (mixture as *const GuideMixture<N>).cast();
        for line in (0..std::mem::size_of::<GuideMixture<N>>()).step_by(64) {
            crate::simd::prefetch(bytes.wrapping_add(line));
        }
        Some(FrozenRecord { index: i, frame: Frame::from_normal(self.entries[i as usize].normal), mixture })
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.mixtures.len()
    }

    /// Whether the field has no record.
    pub fn is_empty(&self) -> bool {
        self.mixtures.is_empty()
    }

    /// Memory held in bytes (spheres, grid, mixtures).
    pub fn memory_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + self.entries.capacity() * std::mem::size_of::<Entry>()
            + self.grid.memory_bytes()
            + self.mixtures.capacity() * std::mem::size_of::<GuideMixture<N>>()
            + self.nonempty.capacity() * 8
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cache::tests::{train, Scene};

    #[test]
    fn frozen_lookups_match_the_training_field() {
        let field = train(&Scene::new(), 3, 20_000, 400);
        assert!(field.records().len() > 10);
        let learnt: FrozenField<8> = field.freeze(FrozenMixture::Learnt);
        let reduced: FrozenField<4> = field.freeze(FrozenMixture::Reduced);
        let (mut hits, mut misses) = (0, 0);
        for (p, n) in Scene::new().queries(999, 4000) {
            let a = field.lookup(p, n);
            let b = learnt.lookup(p, n);
            let c = reduced.lookup(p, n);
            match (a, b, c) {
                (Some(a), Some(b), Some(c)) => {
                    hits += 1;
                    assert_eq!(a.index, b.index);
                    assert_eq!(a.index, c.index);
                    assert_eq!(&b.frame, a.record.frame());
                    assert_eq!(b.mixture.len(), a.record.mixture().len());
                    // The reduced mixture fits capacity 4 unchanged (reduce_components = 4).
                    assert_eq!(c.mixture.len(), a.record.reduced().len());
                    for d in [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, -0.6, 0.8]] {
                        let (pa, pc) = (a.record.reduced().pdf_dir(&crate::LambertDisk, d), c.mixture.pdf_dir(d));
                        assert!((pa - pc).abs() <= 1e-5 * pa.max(1.0), "{pa} vs {pc}");
                        let (pa, pb) = (a.record.mixture().pdf_dir(&crate::LambertDisk, d), b.mixture.pdf_dir(d));
                        assert!((pa - pb).abs() <= 1e-5 * pa.max(1.0), "{pa} vs {pb}");
                    }
                }
                (None, None, None) => misses += 1,
                other => panic!("frozen and training lookups disagree: {other:?}"),
            }
        }
        assert!(hits > 100 && misses > 0, "hits {hits} misses {misses}");
        assert!(learnt.memory_bytes() < field.memory_bytes());
        assert!(reduced.memory_bytes() < learnt.memory_bytes());
    }
}
