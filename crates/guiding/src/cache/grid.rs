//! The lookup structure over validity spheres: hashed uniform grids, one per radius level.
//!
//! A sphere of radius r goes to the level l whose cells have side `s_l = r₀·2^l ≥ r`
//! (r₀ is the smallest validity radius of the field), and is listed in every cell of that level
//! that it overlaps: at most three cells per axis. (Cells the size of the largest radius of
//! their level keep the candidates of a query to a few times the spheres containing it; cells
//! twice that size list fewer entries but give about twice the candidates.) A point query visits one cell per level in use,
//! so it touches a handful of hash slots and only the spheres that can contain the point; the
//! caller then tests each candidate exactly. Cells are hashed (open addressing, linear probing)
//! so only occupied cells cost memory. Cell coordinates are clamped to a fixed range: far outside
//! the scene several cells share a key, which only adds candidates (queries clamp the same way).
//!
//! [`GridBuilder`] is the mutable form used while records are created and clamped (a sphere
//! that shrinks stays listed where it was: a superset); [`SphereGrid`] is its frozen form for
//! lock-free queries.

use super::math::Vec3;
use std::collections::HashMap;

/// Most levels (radius ratios up to 2^23).
pub(crate) const MAX_LEVELS: u32 = 24;
const COORD_BITS: u32 = 19;
const COORD_OFFSET: i64 = 1 << (COORD_BITS - 1);
const COORD_MAX: i64 = (1 << COORD_BITS) - 1;
const EMPTY: u64 = u64::MAX;

/// Geometry of the levels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct GridParams {
    origin: Vec3,
    base_radius: f32,
    levels: u32,
}

impl GridParams {
    /// Levels for radii in `[min_radius, max_radius]` (both positive and finite, min ≤ max),
    /// with cell coordinates counted from `origin`. The levels are anchored at the largest
    /// radius: the top level's cells are `max_radius` wide, each level below half the one above,
    /// the lowest no wider than `min_radius`. (Radii pile up at the clamp `max_radius`; anchored
    /// at the smallest radius instead, those spheres would sit in cells up to twice their
    /// radius, with half again as many candidates per query.)
    pub(crate) fn new(origin: Vec3, min_radius: f32, max_radius: f32) -> Self {
        let ratio = (max_radius / min_radius).max(1.0);
        let levels = (ratio.log2().ceil() as u32 + 1).clamp(1, MAX_LEVELS);
        let base_radius = max_radius / (1u32 << (levels - 1)) as f32;
        GridParams { origin, base_radius, levels }
    }

    #[cfg(test)]
    pub(crate) fn level_of(&self, r: f32) -> u32 {
        self.level(r)
    }

    fn level(&self, r: f32) -> u32 {
        if !(r > self.base_radius) {
            return 0;
        }
        let mut l = 0;
        let mut cap = self.base_radius;
        while cap < r && l + 1 < self.levels {
            cap *= 2.0;
            l += 1;
        }
        l
    }

    /// Side of the cells of level `l`: the largest radius of the level, r₀·2^l.
    #[inline]
    fn cell_size(&self, l: u32) -> f32 {
        self.base_radius * (1u32 << l) as f32
    }

    /// Cell coordinates of `p` at level 0 (unclamped; NaN gives 0, ±∞ saturate). The
    /// coordinates of level l are these shifted right by l: floor division by 2^l.
    #[inline]
    fn fine(&self, p: Vec3) -> [i64; 3] {
        let inv = 1.0 / self.base_radius;
        [0, 1, 2].map(|a| floor_i64((p[a] - self.origin[a]) * inv))
    }

    /// The clamped key coordinate of an unclamped cell coordinate.
    #[inline]
    fn clamp_coord(q: i64) -> i64 {
        q.saturating_add(COORD_OFFSET).clamp(0, COORD_MAX)
    }

    #[inline]
    fn key(l: u32, c: [i64; 3]) -> u64 {
        ((l as u64) << (3 * COORD_BITS))
            | ((c[0] as u64) << (2 * COORD_BITS))
            | ((c[1] as u64) << COORD_BITS)
            | c[2] as u64
    }

    /// The key of the cell of level `l` containing the point of level-0 coordinates `fine`.
    #[inline]
    fn level_key(l: u32, fine: [i64; 3]) -> u64 {
        Self::key(l, fine.map(|q| Self::clamp_coord(q >> l)))
    }

    /// Calls `f` with the key of every cell the sphere (c, r) overlaps, on its level (at most
    /// three cells per axis).
    fn sphere_keys(&self, c: Vec3, r: f32, f: impl FnMut(u64)) {
        self.sphere_keys_at(c, r, self.level(r), f)
    }

    /// [`GridParams::sphere_keys`] on level `l` (at or above the sphere's own level).
    fn sphere_keys_at(&self, c: Vec3, r: f32, l: u32, mut f: impl FnMut(u64)) {
        let s = self.cell_size(l);
        // Inflated a little against rounding in the cell computation of a query point.
        let ri = r * (1.0 + 1e-5) + 1e-5 * s;
        let lo = self.fine([c[0] - ri, c[1] - ri, c[2] - ri]).map(|q| Self::clamp_coord(q >> l));
        let hi = self.fine([c[0] + ri, c[1] + ri, c[2] + ri]).map(|q| Self::clamp_coord(q >> l));
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    // Squared distance from the centre to the cell's box (clamped cells at the
                    // border of the key range are unbounded there: counted as overlapping).
                    let cell = [x, y, z];
                    let mut d2 = 0.0f32;
                    for a in 0..3 {
                        if cell[a] == 0 || cell[a] == COORD_MAX {
                            continue;
                        }
                        let b0 = self.origin[a] + (cell[a] - COORD_OFFSET) as f32 * s;
                        let b1 = b0 + s;
                        let d = if c[a] < b0 {
                            b0 - c[a]
                        } else if c[a] > b1 {
                            c[a] - b1
                        } else {
                            0.0
                        };
                        d2 += d * d;
                    }
                    if d2 <= ri * ri {
                        f(Self::key(l, cell));
                    }
                }
            }
        }
    }
}

/// ⌊x⌋ as an integer (saturating; NaN gives 0), without the library call `f32::floor` is on
/// x86-64 without SSE4.1: the conversion truncates towards zero, one less for a negative
/// non-integer.
#[inline(always)]
fn floor_i64(x: f32) -> i64 {
    let t = x as i64;
    if (t as f32) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// A level holding less than this share of a field's spheres is merged into the next one up
/// in the lookup-only grid ([`GridBuilder::merged`]). Radii pile up at the largest radius, so a
/// field's few smaller spheres would otherwise cost every query a probe of their own.
pub(crate) const SPARSE_LEVEL: f64 = 0.25;

/// The mutable grid: cells in a hash map.
#[derive(Clone, Debug)]
pub(crate) struct GridBuilder {
    params: GridParams,
    cells: HashMap<u64, Vec<u32>>,
    levels_used: u32,
}

impl GridBuilder {
    pub(crate) fn new(params: GridParams) -> Self {
        GridBuilder { params, cells: HashMap::new(), levels_used: 0 }
    }

    /// Lists sphere `index` (centre `c`, radius `r`) in the cells it overlaps.
    pub(crate) fn insert(&mut self, index: u32, c: Vec3, r: f32) {
        self.levels_used |= 1 << self.params.level(r);
        let cells = &mut self.cells;
        self.params.sphere_keys(c, r, |k| cells.entry(k).or_default().push(index));
    }

    /// A grid of the spheres `(index, centre, radius)` for lookups alone: each level holding
    /// less than [`SPARSE_LEVEL`] of the spheres is merged into the next level up (cells of twice
    /// the size still hold its spheres), so that a query probes fewer levels. The candidates of a
    /// point stay a superset of the spheres containing it.
    pub(crate) fn merged(params: GridParams, spheres: &[(u32, Vec3, f32)]) -> Self {
        let mut count = [0usize; MAX_LEVELS as usize];
        for &(_, _, r) in spheres {
            count[params.level(r) as usize] += 1;
        }
        let top = (0..params.levels).rev().find(|&l| count[l as usize] > 0).unwrap_or(0);
        // Levels from the bottom: a run of sparse levels goes to the first level at or above it
        // whose spheres, with those carried up, reach the share (the top level keeps the rest).
        let mut dest = [0u32; MAX_LEVELS as usize];
        let (mut first, mut carried) = (0u32, 0usize);
        for l in 0..=top {
            carried += count[l as usize];
            if l == top || carried as f64 >= SPARSE_LEVEL * spheres.len() as f64 {
                for d in &mut dest[first as usize..=l as usize] {
                    *d = l;
                }
                (first, carried) = (l + 1, 0);
            }
        }
        let mut b = GridBuilder::new(params);
        for &(index, c, r) in spheres {
            let l = dest[params.level(r) as usize];
            b.levels_used |= 1 << l;
            let cells = &mut b.cells;
            params.sphere_keys_at(c, r, l, |k| cells.entry(k).or_default().push(index));
        }
        b
    }

    /// Calls `f` with every sphere listed in a cell containing `p` (each sphere once).
    pub(crate) fn for_each_candidate(&self, p: Vec3, mut f: impl FnMut(u32)) {
        let fine = self.params.fine(p);
        for l in 0..self.params.levels {
            if self.levels_used & (1 << l) == 0 {
                continue;
            }
            if let Some(v) = self.cells.get(&GridParams::level_key(l, fine)) {
                v.iter().for_each(|&i| f(i));
            }
        }
    }

    /// The frozen grid (cells in key order: the layout is deterministic).
    pub(crate) fn freeze(&self) -> SphereGrid {
        let mut keys: Vec<u64> = self.cells.keys().copied().collect();
        keys.sort_unstable();
        let cap = (2 * keys.len()).next_power_of_two().max(16);
        let mut table = vec![Slot { key: EMPTY, start: 0, len: 0 }; cap];
        let mut items = Vec::with_capacity(self.cells.values().map(Vec::len).sum());
        for k in keys {
            let v = &self.cells[&k];
            let slot = Slot { key: k, start: items.len() as u32, len: v.len() as u32 };
            items.extend_from_slice(v);
            let mut h = hash(k) & (cap - 1);
            while table[h].key != EMPTY {
                h = (h + 1) & (cap - 1);
            }
            table[h] = slot;
        }
        // Per level, the box of occupied cells: queries outside it skip the level's probe.
        let mut boxes = [[i64::MAX, i64::MAX, i64::MAX, i64::MIN, i64::MIN, i64::MIN]; MAX_LEVELS as usize];
        for &k in self.cells.keys() {
            let l = (k >> (3 * COORD_BITS)) as usize;
            let c = [
                (k >> (2 * COORD_BITS)) as i64 & COORD_MAX,
                (k >> COORD_BITS) as i64 & COORD_MAX,
                k as i64 & COORD_MAX,
            ];
            for a in 0..3 {
                boxes[l][a] = boxes[l][a].min(c[a]);
                boxes[l][a + 3] = boxes[l][a + 3].max(c[a]);
            }
        }
        SphereGrid { params: self.params, mask: cap - 1, table, items, levels_used: self.levels_used, boxes }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Slot {
    key: u64,
    start: u32,
    len: u32,
}

#[inline]
fn hash(k: u64) -> usize {
    (super::math::mix64(k) >> 16) as usize
}

/// The frozen grid: an open-addressing table of occupied cells over one flat index array.
#[derive(Clone, Debug)]
pub(crate) struct SphereGrid {
    params: GridParams,
    mask: usize,
    table: Vec<Slot>,
    items: Vec<u32>,
    levels_used: u32,
    boxes: [[i64; 6]; MAX_LEVELS as usize],
}

impl SphereGrid {
    /// An empty grid.
    pub(crate) fn empty(params: GridParams) -> Self {
        GridBuilder::new(params).freeze()
    }

    /// Calls `f` with the spheres listed in each cell containing `p`, one slice per level
    /// (each sphere once in all).
    #[inline]
    pub(crate) fn for_each_cell(&self, p: Vec3, mut f: impl FnMut(&[u32])) {
        let fine = self.params.fine(p);
        let mut used = self.levels_used;
        while used != 0 {
            let l = used.trailing_zeros();
            used &= used - 1;
            let c = fine.map(|q| GridParams::clamp_coord(q >> l));
            let b = &self.boxes[l as usize];
            if c[0] < b[0] || c[1] < b[1] || c[2] < b[2] || c[0] > b[3] || c[1] > b[4] || c[2] > b[5] {
                continue;
            }
            let key = GridParams::key(l, c);
            let mut h = hash(key) & self.mask;
            loop {
                let s = self.table[h];
                if s.key == key {
                    f(&self.items[s.start as usize..(s.start + s.len) as usize]);
                    break;
                }
                if s.key == EMPTY {
                    break;
                }
                h = (h + 1) & self.mask;
            }
        }
    }

    /// Calls `f` with every sphere listed in a cell containing `p` (each sphere once).
    #[inline]
    pub(crate) fn for_each_candidate(&self, p: Vec3, mut f: impl FnMut(u32)) {
        self.for_each_cell(p, |items| items.iter().for_each(|&i| f(i)));
    }

    /// Heap memory in bytes.
    pub(crate) fn memory_bytes(&self) -> usize {
        self.table.capacity() * std::mem::size_of::<Slot>() + self.items.capacity() * 4
    }

    /// Number of (cell, sphere) entries.
    #[cfg(test)]
    pub(crate) fn entries(&self) -> usize {
        self.items.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cache::math::dist2;

    #[test]
    fn every_containing_sphere_is_a_candidate() {
        let params = GridParams::new([-1.0, -1.0, -1.0], 0.01, 0.1);
        let mut rng = chi2::Uniform::new(5);
        let mut b = GridBuilder::new(params);
        let mut spheres = Vec::new();
        for i in 0..2000u32 {
            let c = [rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 0.2];
            let r = 0.01 + 0.09 * rng.next_f32() * rng.next_f32();
            b.insert(i, c, r);
            spheres.push((c, r));
        }
        // A sphere far outside the origin's key range and one exactly at the base radius.
        b.insert(2000, [5e4, 0.0, 0.0], 0.05);
        spheres.push(([5e4, 0.0, 0.0], 0.05));
        let g = b.freeze();
        let mut hits = 0;
        for t in 0..20_000 {
            let p = if t % 2 == 0 {
                // On a sphere's boundary, where rounding matters.
                let (c, r) = spheres[t / 2 % spheres.len()];
                let a = rng.next_f32() * std::f32::consts::TAU;
                let z = rng.next_f32() * 2.0 - 1.0;
                let s = (1.0 - z * z).sqrt();
                [c[0] + r * s * a.cos(), c[1] + r * s * a.sin(), c[2] + r * z]
            } else {
                [rng.next_f32() * 2.2 - 1.1, rng.next_f32() * 2.2 - 1.1, rng.next_f32() * 0.3 - 0.05]
            };
            let mut from_frozen = Vec::new();
            g.for_each_candidate(p, |i| from_frozen.push(i));
            let mut from_builder = Vec::new();
            b.for_each_candidate(p, |i| from_builder.push(i));
            from_frozen.sort_unstable();
            from_builder.sort_unstable();
            assert_eq!(from_frozen, from_builder);
            let mut dedup = from_frozen.clone();
            dedup.dedup();
            assert_eq!(dedup.len(), from_frozen.len(), "a sphere listed twice");
            for (i, &(c, r)) in spheres.iter().enumerate() {
                if dist2(p, c) <= r * r {
                    hits += 1;
                    assert!(
                        from_frozen.binary_search(&(i as u32)).is_ok(),
                        "sphere {i} contains {p:?} but is no candidate"
                    );
                }
            }
        }
        assert!(hits > 10_000);
        // Each sphere is listed in at most 27 cells of its level.
        assert!(g.entries() <= 27 * spheres.len());
        let e = SphereGrid::empty(params);
        e.for_each_candidate([0.0; 3], |_| panic!("empty grid"));
    }

    #[test]
    fn floor_matches_the_library_floor() {
        let mut rng = chi2::Uniform::new(11);
        for _ in 0..100_000 {
            let x = (rng.next_f32() - 0.5) * 2.0f32.powi((rng.next_f32() * 60.0) as i32 - 20);
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
        for x in [0.0f32, -0.0, 1.0, -1.0, -0.5, 0.5, 8388607.5, -8388607.5, 1e30, -1e30] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
        assert_eq!(floor_i64(f32::NAN), 0);
        assert_eq!(floor_i64(f32::INFINITY), i64::MAX);
        assert_eq!(floor_i64(f32::NEG_INFINITY), i64::MIN);
    }

    #[test]
    fn merged_levels_keep_every_containing_sphere() {
        let params = GridParams::new([-1.0, -1.0, -1.0], 0.01, 0.16);
        let mut rng = chi2::Uniform::new(6);
        // Most spheres at the largest radius, a few much smaller (sparse levels).
        let spheres: Vec<(u32, Vec3, f32)> = (0..3000u32)
            .map(|i| {
                let c = [rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 2.0 - 1.0, rng.next_f32() * 0.2];
                let r = if i % 20 == 0 { 0.01 + 0.05 * rng.next_f32() } else { 0.16 };
                (i, c, r)
            })
            .collect();
        let mut plain = GridBuilder::new(params);
        for &(i, c, r) in &spheres {
            plain.insert(i, c, r);
        }
        let merged = GridBuilder::merged(params, &spheres);
        assert!(plain.levels_used.count_ones() > 1, "the test needs sparse levels");
        assert_eq!(merged.levels_used.count_ones(), 1, "{:b}", merged.levels_used);
        let g = merged.freeze();
        for t in 0..20_000 {
            let p = if t % 2 == 0 {
                let (_, c, r) = spheres[t / 2 % spheres.len()];
                [c[0] + r * (rng.next_f32() - 0.5), c[1] + r * (rng.next_f32() - 0.5), c[2]]
            } else {
                [rng.next_f32() * 2.2 - 1.1, rng.next_f32() * 2.2 - 1.1, rng.next_f32() * 0.3 - 0.05]
            };
            let mut candidates = Vec::new();
            g.for_each_candidate(p, |i| candidates.push(i));
            candidates.sort_unstable();
            let n = candidates.len();
            candidates.dedup();
            assert_eq!(n, candidates.len(), "a sphere listed twice");
            for &(i, c, r) in &spheres {
                if dist2(p, c) <= r * r {
                    assert!(candidates.binary_search(&i).is_ok(), "sphere {i} contains {p:?} but is no candidate");
                }
            }
        }
    }

    #[test]
    fn levels_cover_the_radius_range() {
        let p = GridParams::new([0.0; 3], 0.1, 1.0);
        assert_eq!(p.levels, 5); // ⌈log2 10⌉ + 1
                                 // Anchored at the largest radius: cells of 1/16, 1/8, 1/4, 1/2 and 1.
        assert_eq!(p.cell_size(4), 1.0);
        assert_eq!(p.level(0.05), 0);
        assert_eq!(p.level(0.0625), 0);
        assert_eq!(p.level(0.1), 1);
        assert_eq!(p.level(0.2), 2);
        assert_eq!(p.level(0.25), 2);
        assert_eq!(p.level(0.26), 3);
        assert_eq!(p.level(1.0), 4);
        assert_eq!(p.level(50.0), 4);
        for r in [0.1f32, 0.15, 0.2, 0.3, 0.5, 0.77, 1.0] {
            let s = p.cell_size(p.level(r));
            // Each sphere sits in the tightest level that holds it.
            assert!(s >= r && s < 2.0 * r, "radius {r}: cell {s}");
        }
    }
}
