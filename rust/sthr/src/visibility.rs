//! Visibility between two points at a time t: the [`Visibility`] trait and its BVH backend.
//!
//! Each object gets one BVH over its triangles (quads split in two) built once in object space.
//! A shadow segment at time t is tested against an object by carrying it into object space with
//! the inverse of world_from_object(t) (an affine map keeps the segment parameter), after a
//! world-space test against the object's box at t. Boxes are padded so that axis-aligned planar
//! geometry never gives zero-thickness boxes (notes/dependencies.md §4, the padded-box pitfall).

use crate::geometry::Patch;
use crate::motion::RigidMotion;
use glam::{DAffine3, DVec3};

/// Answers "is the segment a → b free of occluders at time t?".
pub trait Visibility: Sync {
    /// A snapshot of the occluders at time t, reused for many rays at that time.
    fn at(&self, t: f64) -> Box<dyn VisibilityAt + '_>;
}

/// Occluders frozen at one time.
pub trait VisibilityAt {
    /// True if nothing blocks the open segment a → b. Faces `ignore` (object, face) are skipped
    /// (the two ends of the link themselves).
    fn visible(&self, a: DVec3, b: DVec3, ignore: [(u32, u32); 2]) -> bool;
}

#[derive(Debug, Clone, Copy)]
struct Aabb {
    lo: DVec3,
    hi: DVec3,
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        lo: DVec3::splat(f64::INFINITY),
        hi: DVec3::splat(f64::NEG_INFINITY),
    };
    fn grow(&mut self, p: DVec3) {
        self.lo = self.lo.min(p);
        self.hi = self.hi.max(p);
    }
    fn union(&self, o: &Aabb) -> Aabb {
        Aabb {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
        }
    }
    fn pad(&self, eps: f64) -> Aabb {
        Aabb {
            lo: self.lo - DVec3::splat(eps),
            hi: self.hi + DVec3::splat(eps),
        }
    }
    /// Slab test of the segment o + s·d, s ∈ [s0, s1].
    fn hits(&self, o: DVec3, inv_d: DVec3, s0: f64, s1: f64) -> bool {
        let t1 = (self.lo - o) * inv_d;
        let t2 = (self.hi - o) * inv_d;
        let tmin = t1.min(t2).max_element().max(s0);
        let tmax = t1.max(t2).min_element().min(s1);
        tmin <= tmax
    }
}

#[derive(Debug, Clone, Copy)]
struct Tri {
    a: DVec3,
    e1: DVec3,
    e2: DVec3,
    face: u32,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    bounds: Aabb,
    /// Leaf: first triangle; interior: index of the second child (the first is next).
    offset: u32,
    /// Triangles in a leaf; 0 for interior nodes.
    count: u32,
}

/// A binary BVH over one object's triangles, in object space.
#[derive(Debug, Clone)]
pub struct Bvh {
    nodes: Vec<Node>,
    tris: Vec<Tri>,
}

impl Bvh {
    /// Build over the given faces (object-space corners). Median split on the longest axis.
    #[must_use]
    pub fn build(faces: &[(u32, [DVec3; 4], u8)]) -> Bvh {
        let mut tris = Vec::new();
        for &(face, c, n) in faces {
            tris.push(Tri {
                a: c[0],
                e1: c[1] - c[0],
                e2: c[2] - c[0],
                face,
            });
            if n == 4 {
                tris.push(Tri {
                    a: c[0],
                    e1: c[2] - c[0],
                    e2: c[3] - c[0],
                    face,
                });
            }
        }
        let mut bvh = Bvh {
            nodes: Vec::new(),
            tris,
        };
        if !bvh.tris.is_empty() {
            let extent = {
                let mut b = Aabb::EMPTY;
                for t in &bvh.tris {
                    b.grow(t.a);
                }
                (b.hi - b.lo).max_element().max(1e-12)
            };
            let n = bvh.tris.len();
            bvh.build_range(0, n, 1e-7 * extent);
        }
        bvh
    }

    fn tri_bounds(t: &Tri) -> Aabb {
        let mut b = Aabb::EMPTY;
        b.grow(t.a);
        b.grow(t.a + t.e1);
        b.grow(t.a + t.e2);
        b
    }

    fn build_range(&mut self, start: usize, end: usize, pad: f64) -> usize {
        let mut bounds = Aabb::EMPTY;
        let mut cb = Aabb::EMPTY;
        for t in &self.tris[start..end] {
            let b = Self::tri_bounds(t);
            bounds = bounds.union(&b);
            cb.grow(0.5 * (b.lo + b.hi));
        }
        let idx = self.nodes.len();
        self.nodes.push(Node {
            bounds: bounds.pad(pad),
            offset: start as u32,
            count: (end - start) as u32,
        });
        if end - start <= 4 {
            return idx;
        }
        let ext = cb.hi - cb.lo;
        let axis = if ext.x >= ext.y && ext.x >= ext.z {
            0
        } else if ext.y >= ext.z {
            1
        } else {
            2
        };
        let mid = (start + end) / 2;
        self.tris[start..end].select_nth_unstable_by(mid - start, |p, q| {
            let cp = Self::tri_bounds(p);
            let cq = Self::tri_bounds(q);
            (cp.lo[axis] + cp.hi[axis]).total_cmp(&(cq.lo[axis] + cq.hi[axis]))
        });
        self.build_range(start, mid, pad);
        let second = self.build_range(mid, end, pad);
        self.nodes[idx].offset = second as u32;
        self.nodes[idx].count = 0;
        idx
    }

    /// Any hit of segment o + s·d for s ∈ (s0, s1), skipping triangles of `skip` faces.
    fn occluded(&self, o: DVec3, d: DVec3, s0: f64, s1: f64, skip: [Option<u32>; 2]) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let inv_d = DVec3::ONE / d;
        let mut stack = [0u32; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let idx = stack[sp] as usize;
            let node = self.nodes[idx];
            if !node.bounds.hits(o, inv_d, s0, s1) {
                continue;
            }
            if node.count > 0 {
                let first = node.offset as usize;
                for t in &self.tris[first..first + node.count as usize] {
                    if skip[0] == Some(t.face) || skip[1] == Some(t.face) {
                        continue;
                    }
                    if segment_hits_triangle(o, d, s0, s1, t) {
                        return true;
                    }
                }
            } else {
                // Median splits keep the depth near log2(n); 64 entries cover any mesh.
                stack[sp] = (idx + 1) as u32;
                stack[sp + 1] = node.offset;
                sp += 2;
            }
        }
        false
    }
}

/// Möller–Trumbore, in f64, for s in the open range (s0, s1).
fn segment_hits_triangle(o: DVec3, d: DVec3, s0: f64, s1: f64, t: &Tri) -> bool {
    let p = d.cross(t.e2);
    let det = t.e1.dot(p);
    if det.abs() < 1e-300 {
        return false;
    }
    let inv = 1.0 / det;
    let q = o - t.a;
    let u = q.dot(p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let r = q.cross(t.e1);
    let v = d.dot(r) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let s = t.e2.dot(r) * inv;
    s > s0 && s < s1
}

/// The BVH backend over all objects of a scene, each moving with its rigid motion.
pub struct SceneVisibility {
    objects: Vec<(Bvh, u32, DVec3, DVec3)>,
    motions: Vec<RigidMotion>,
    /// Relative segment trim at both ends, so rays leave and reach their surfaces cleanly.
    pub trim: f64,
}

impl SceneVisibility {
    /// Build one BVH per object from the solver's patches.
    #[must_use]
    pub fn new(patches: &[Patch], motions: Vec<RigidMotion>, object_count: usize) -> Self {
        let mut per: Vec<Vec<(u32, [DVec3; 4], u8)>> = vec![Vec::new(); object_count];
        let mut motion_of = vec![0u32; object_count];
        for p in patches {
            per[p.object as usize].push((p.face, p.corners, p.n));
            motion_of[p.object as usize] = p.motion;
        }
        let objects = per
            .iter()
            .enumerate()
            .map(|(i, faces)| {
                let mut b = Aabb::EMPTY;
                for (_, c, n) in faces {
                    for p in &c[..*n as usize] {
                        b.grow(*p);
                    }
                }
                (Bvh::build(faces), motion_of[i], b.lo, b.hi)
            })
            .collect();
        SceneVisibility {
            objects,
            motions,
            trim: 1e-6,
        }
    }
}

struct Snapshot<'a> {
    owner: &'a SceneVisibility,
    /// Per object: object_from_world at t and the padded world box at t.
    frames: Vec<(DAffine3, DVec3, DVec3)>,
}

impl Visibility for SceneVisibility {
    fn at(&self, t: f64) -> Box<dyn VisibilityAt + '_> {
        let frames = self
            .objects
            .iter()
            .map(|(_, m, lo, hi)| {
                let w = self.motions[*m as usize].at(t);
                let mut b = Aabb::EMPTY;
                for c in 0..8 {
                    let p = DVec3::new(
                        if c & 1 == 0 { lo.x } else { hi.x },
                        if c & 2 == 0 { lo.y } else { hi.y },
                        if c & 4 == 0 { lo.z } else { hi.z },
                    );
                    b.grow(w.transform_point3(p));
                }
                let pad = 1e-7 * (b.hi - b.lo).max_element().max(1e-12);
                (
                    w.inverse(),
                    b.lo - DVec3::splat(pad),
                    b.hi + DVec3::splat(pad),
                )
            })
            .collect();
        Box::new(Snapshot {
            owner: self,
            frames,
        })
    }
}

impl VisibilityAt for Snapshot<'_> {
    fn visible(&self, a: DVec3, b: DVec3, ignore: [(u32, u32); 2]) -> bool {
        let d = b - a;
        let (s0, s1) = (self.owner.trim, 1.0 - self.owner.trim);
        let inv_d = DVec3::ONE / d;
        for (oi, ((bvh, _, _, _), (inv, lo, hi))) in
            self.owner.objects.iter().zip(&self.frames).enumerate()
        {
            if !(Aabb { lo: *lo, hi: *hi }).hits(a, inv_d, s0, s1) {
                continue;
            }
            let oi = oi as u32;
            let skip = [
                if ignore[0].0 == oi {
                    Some(ignore[0].1)
                } else {
                    None
                },
                if ignore[1].0 == oi {
                    Some(ignore[1].1)
                } else {
                    None
                },
            ];
            let oa = inv.transform_point3(a);
            let od = inv.transform_vector3(d);
            if bvh.occluded(oa, od, s0, s1, skip) {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad(z: f64) -> [DVec3; 4] {
        [
            DVec3::new(0.0, 0.0, z),
            DVec3::new(1.0, 0.0, z),
            DVec3::new(1.0, 1.0, z),
            DVec3::new(0.0, 1.0, z),
        ]
    }

    #[test]
    fn bvh_matches_brute_force() {
        // A stack of many small axis-aligned quads: the padded-box case.
        let mut faces = Vec::new();
        for i in 0..50 {
            let mut q = quad(i as f64 * 0.1);
            for p in &mut q {
                p.x += (i % 7) as f64 * 0.3;
            }
            faces.push((i as u32, q, 4u8));
        }
        let bvh = Bvh::build(&faces);
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..2000 {
            let a = DVec3::new(rnd() * 3.0, rnd() * 1.5, rnd() * 5.0 - 0.2);
            let b = DVec3::new(rnd() * 3.0, rnd() * 1.5, rnd() * 5.0 - 0.2);
            let d = b - a;
            let brute = bvh
                .tris
                .iter()
                .any(|t| segment_hits_triangle(a, d, 1e-9, 1.0 - 1e-9, t));
            assert_eq!(bvh.occluded(a, d, 1e-9, 1.0 - 1e-9, [None, None]), brute);
        }
    }
}
