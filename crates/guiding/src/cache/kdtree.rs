//! Training particles and the point kd-tree for their k-nearest-neighbour queries.
//!
//! The tree is a balanced median-split kd-tree with leaves of at most [`LEAF_SIZE`] = 20 points
//! (Vorba's `PointKdTree` leaf size): each inner node splits its points at the median of the
//! axis of largest extent. Positions are stored in leaf order, so a leaf is one contiguous run.
//! A query returns the k nearest points within a maximum distance, ordered by the key
//! (squared distance, particle index): ties are broken by index, so the answer is exactly
//! defined and equal to a brute-force sort.

use super::math::{dist2, is_finite, normalize, Vec3};
use std::collections::BinaryHeap;

/// Points per leaf (Vorba: `PARTICLE_TREE_LEAF_SIZE` = 20).
pub const LEAF_SIZE: usize = 20;

/// A training particle: a photon (for a radiance field) or an importon (for an importance field)
/// stored at a surface hit, in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Particle {
    /// Hit position.
    pub position: Vec3,
    /// Unit surface normal at the hit (the side the particle arrived on is irrelevant: the
    /// record filter compares it with the record's normal).
    pub normal: Vec3,
    /// Unit direction from the hit towards where the particle came from (the reverse of its
    /// travel direction): the direction the learned distribution should sample.
    pub direction: Vec3,
    /// Flux (photon) or importance (importon); must be positive and finite.
    pub weight: f32,
    /// Length of the particle's last segment (distance from the previous vertex), used by the
    /// KL validity criterion R_α; `f32::INFINITY` if unknown (R_α then never limits a radius).
    pub distance: f32,
}

impl Particle {
    /// The particle with unit normal and direction, or `None` if a vector is zero or not
    /// finite, or the weight is not positive and finite. A NaN or negative distance becomes
    /// unknown (infinite).
    pub(crate) fn sanitized(&self) -> Option<Particle> {
        if !is_finite(self.position) || !(self.weight > 0.0) || !self.weight.is_finite() {
            return None;
        }
        let normal = normalize(self.normal)?;
        let direction = normalize(self.direction)?;
        let distance = if self.distance >= 0.0 { self.distance } else { f32::INFINITY };
        Some(Particle { position: self.position, normal, direction, weight: self.weight, distance })
    }

    /// The bits of every field, for hashing and total ordering.
    pub(crate) fn bits(&self) -> [u32; 11] {
        let p = &self.position;
        let n = &self.normal;
        let d = &self.direction;
        [
            p[0].to_bits(),
            p[1].to_bits(),
            p[2].to_bits(),
            n[0].to_bits(),
            n[1].to_bits(),
            n[2].to_bits(),
            d[0].to_bits(),
            d[1].to_bits(),
            d[2].to_bits(),
            self.weight.to_bits(),
            self.distance.to_bits(),
        ]
    }
}

/// One result of a kNN query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbor {
    /// Index of the particle in the tree's particle array.
    pub index: u32,
    /// Squared distance to the query point.
    pub dist2: f32,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    /// Split coordinate (inner nodes).
    split: f32,
    /// Split axis 0..3, or 3 for a leaf.
    axis: u32,
    /// Inner: left child; leaf: first slot.
    a: u32,
    /// Inner: right child; leaf: number of slots.
    b: u32,
}

const LEAF: u32 = 3;

/// The particles of one training pass and their kd-tree.
#[derive(Clone, Debug, Default)]
pub struct ParticleTree {
    particles: Vec<Particle>,
    slot_pos: Vec<Vec3>,
    slot_idx: Vec<u32>,
    nodes: Vec<Node>,
}

impl ParticleTree {
    /// Builds the tree over `particles` (their order defines the indices of query results).
    /// At most `u32::MAX` particles are indexed; any beyond are ignored.
    pub fn build(mut particles: Vec<Particle>) -> Self {
        particles.truncate(u32::MAX as usize);
        let mut slots: Vec<(Vec3, u32)> = particles.iter().enumerate().map(|(i, p)| (p.position, i as u32)).collect();
        let mut nodes = Vec::with_capacity(2 * slots.len() / LEAF_SIZE + 1);
        if !slots.is_empty() {
            let n = slots.len();
            build_node(&mut slots, 0, n, &mut nodes);
        }
        let slot_pos = slots.iter().map(|s| s.0).collect();
        let slot_idx = slots.iter().map(|s| s.1).collect();
        ParticleTree { particles, slot_pos, slot_idx, nodes }
    }

    /// The particles, indexed as in query results.
    #[inline]
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    /// Number of particles.
    #[inline]
    pub fn len(&self) -> usize {
        self.particles.len()
    }

    /// Whether the tree holds no particle.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.particles.is_empty()
    }

    /// Heap memory in bytes.
    pub fn memory_bytes(&self) -> usize {
        self.particles.capacity() * std::mem::size_of::<Particle>()
            + self.slot_pos.capacity() * std::mem::size_of::<Vec3>()
            + self.slot_idx.capacity() * 4
            + self.nodes.capacity() * std::mem::size_of::<Node>()
    }

    /// The (at most) `k` particles nearest to `q` with squared distance ≤ `max_dist2`, written
    /// to `out` (cleared first) in increasing order of (squared distance, index).
    pub fn knn(&self, q: Vec3, k: usize, max_dist2: f32, out: &mut Vec<Neighbor>) {
        out.clear();
        if k == 0 || self.nodes.is_empty() || !is_finite(q) || !(max_dist2 >= 0.0) {
            return;
        }
        let mut heap = BinaryHeap::with_capacity(k.min(self.particles.len()) + 1);
        self.search(0, q, k, max_dist2, &mut heap);
        let mut keys = heap.into_vec();
        keys.sort_unstable();
        out.extend(
            keys.into_iter().map(|key| Neighbor { index: key as u32, dist2: f32::from_bits((key >> 32) as u32) }),
        );
    }

    fn search(&self, node: usize, q: Vec3, k: usize, max_dist2: f32, heap: &mut BinaryHeap<u64>) {
        let n = self.nodes[node];
        if n.axis == LEAF {
            let (start, len) = (n.a as usize, n.b as usize);
            for s in start..start + len {
                let d2 = dist2(self.slot_pos[s], q);
                if !(d2 <= max_dist2) {
                    continue;
                }
                // Squared distances are non-negative, so their bits order like their values.
                let key = ((d2.to_bits() as u64) << 32) | self.slot_idx[s] as u64;
                if heap.len() < k {
                    heap.push(key);
                } else if let Some(mut top) = heap.peek_mut() {
                    if key < *top {
                        *top = key;
                    }
                }
            }
            return;
        }
        let diff = q[n.axis as usize] - n.split;
        let (near, far) = if diff < 0.0 { (n.a, n.b) } else { (n.b, n.a) };
        self.search(near as usize, q, k, max_dist2, heap);
        // Every point beyond the plane is at least |diff| away (also in rounded arithmetic).
        let bound = if heap.len() < k {
            max_dist2
        } else {
            heap.peek().map_or(max_dist2, |&t| f32::from_bits((t >> 32) as u32))
        };
        if diff * diff <= bound {
            self.search(far as usize, q, k, max_dist2, heap);
        }
    }
}

/// Builds the subtree over `slots[lo..hi]`, returning its node index.
fn build_node(slots: &mut [(Vec3, u32)], lo: usize, hi: usize, nodes: &mut Vec<Node>) -> u32 {
    let id = nodes.len() as u32;
    if hi - lo <= LEAF_SIZE {
        nodes.push(Node { split: 0.0, axis: LEAF, a: lo as u32, b: (hi - lo) as u32 });
        return id;
    }
    let (mut bmin, mut bmax) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for s in &slots[lo..hi] {
        for a in 0..3 {
            bmin[a] = bmin[a].min(s.0[a]);
            bmax[a] = bmax[a].max(s.0[a]);
        }
    }
    let ext = [bmax[0] - bmin[0], bmax[1] - bmin[1], bmax[2] - bmin[2]];
    let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    let mid = (hi - lo) / 2;
    // A total order (coordinate, index) makes the partition independent of the input order.
    slots[lo..hi].select_nth_unstable_by(mid, |x, y| x.0[axis].total_cmp(&y.0[axis]).then(x.1.cmp(&y.1)));
    let split = slots[lo + mid].0[axis];
    nodes.push(Node { split, axis: axis as u32, a: 0, b: 0 });
    let left = build_node(slots, lo, lo + mid, nodes);
    let right = build_node(slots, lo + mid, hi, nodes);
    nodes[id as usize].a = left;
    nodes[id as usize].b = right;
    id
}

#[cfg(test)]
mod tests {
    use super::*;

    fn particle(p: Vec3) -> Particle {
        Particle { position: p, normal: [0.0, 0.0, 1.0], direction: [0.0, 0.0, 1.0], weight: 1.0, distance: 1.0 }
    }

    fn brute(ps: &[Particle], q: Vec3, k: usize, max_dist2: f32) -> Vec<Neighbor> {
        let mut all: Vec<(f32, u32)> = ps
            .iter()
            .enumerate()
            .map(|(i, p)| (dist2(p.position, q), i as u32))
            .filter(|&(d2, _)| d2 <= max_dist2)
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(k);
        all.into_iter().map(|(dist2, index)| Neighbor { index, dist2 }).collect()
    }

    #[test]
    fn knn_equals_brute_force() {
        let mut rng = chi2::Uniform::new(17);
        // Clustered points, a plane (flat extent along z), exact duplicates and a grid (ties).
        let mut ps = Vec::new();
        for _ in 0..3000 {
            let c = if rng.next_f32() < 0.5 { 0.2 } else { 0.7 };
            ps.push(particle([
                c + 0.1 * rng.next_f32(),
                rng.next_f32(),
                if rng.next_f32() < 0.3 { 0.5 } else { rng.next_f32() },
            ]));
        }
        for _ in 0..200 {
            ps.push(ps[7]);
        }
        for i in 0..10 {
            for j in 0..10 {
                ps.push(particle([i as f32 * 0.1, j as f32 * 0.1, 0.25]));
            }
        }
        let tree = ParticleTree::build(ps.clone());
        let mut out = Vec::new();
        let mut checked = 0;
        for t in 0..400 {
            let q = if t % 4 == 0 {
                ps[t * 7 % ps.len()].position
            } else if t % 4 == 1 {
                [0.3, 0.4, 0.25] // on the grid's plane: many equal distances
            } else {
                [rng.next_f32() * 1.2 - 0.1, rng.next_f32() * 1.2 - 0.1, rng.next_f32()]
            };
            for &(k, r) in &[(1usize, 10.0f32), (20, 0.05), (250, 0.2), (250, 10.0), (5000, 0.1), (0, 1.0)] {
                tree.knn(q, k, r * r, &mut out);
                let want = brute(&ps, q, k, r * r);
                assert_eq!(out, want, "query {q:?}, k {k}, r {r}");
                checked += out.len();
            }
        }
        assert!(checked > 100_000);
        // Degenerate inputs.
        ParticleTree::build(Vec::new()).knn([0.0; 3], 5, 1.0, &mut out);
        assert!(out.is_empty());
        tree.knn([f32::NAN, 0.0, 0.0], 5, 1.0, &mut out);
        assert!(out.is_empty());
        tree.knn([0.0; 3], 5, f32::NAN, &mut out);
        assert!(out.is_empty());
        let one = ParticleTree::build(vec![particle([1.0, 2.0, 3.0])]);
        one.knn([1.0, 2.0, 3.5], 3, 1.0, &mut out);
        assert_eq!(out, vec![Neighbor { index: 0, dist2: 0.25 }]);
    }

    #[test]
    fn leaves_hold_at_most_twenty_points() {
        let mut rng = chi2::Uniform::new(3);
        let ps: Vec<Particle> = (0..5000).map(|_| particle([rng.next_f32(), rng.next_f32(), rng.next_f32()])).collect();
        let tree = ParticleTree::build(ps);
        let leaves: Vec<_> = tree.nodes.iter().filter(|n| n.axis == LEAF).collect();
        assert!(leaves.iter().all(|n| n.b as usize <= LEAF_SIZE && n.b > 0));
        assert_eq!(leaves.iter().map(|n| n.b as usize).sum::<usize>(), 5000);
        // Balanced: 5000 / 20 rounded up to a power of two leaves at most.
        assert!(leaves.len() <= 512 && leaves.len() >= 250, "{}", leaves.len());
    }

    #[test]
    fn sanitizing_particles() {
        let p = Particle {
            position: [0.0; 3],
            normal: [0.0, 0.0, 2.0],
            direction: [3.0, 0.0, 4.0],
            weight: 2.0,
            distance: -1.0,
        };
        let s = p.sanitized().unwrap();
        assert_eq!(s.normal, [0.0, 0.0, 1.0]);
        assert!((s.direction[0] - 0.6).abs() < 1e-7 && (s.direction[2] - 0.8).abs() < 1e-7);
        assert_eq!(s.distance, f32::INFINITY);
        assert!(Particle { weight: 0.0, ..p }.sanitized().is_none());
        assert!(Particle { weight: f32::NAN, ..p }.sanitized().is_none());
        assert!(Particle { normal: [0.0; 3], ..p }.sanitized().is_none());
        assert!(Particle { position: [f32::INFINITY, 0.0, 0.0], ..p }.sanitized().is_none());
        assert_eq!(Particle { distance: f32::NAN, ..p }.sanitized().unwrap().distance, f32::INFINITY);
    }
}
