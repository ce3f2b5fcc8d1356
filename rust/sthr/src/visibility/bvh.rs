//! One object's binary BVH over its triangles, in object space, and the segment test against
//! it (Möller–Trumbore in f64).

use super::*;

#[derive(Debug, Clone, Copy)]
pub(super) struct Tri {
    pub(super) a: DVec3,
    pub(super) e1: DVec3,
    pub(super) e2: DVec3,
    pub(super) face: u32,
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
    pub(super) tris: Vec<Tri>,
}

impl Bvh {
    /// Whether the object has no triangles (nothing it could block).
    pub(super) fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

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
    pub(super) fn occluded(
        &self,
        o: DVec3,
        d: DVec3,
        s0: f64,
        s1: f64,
        skip: [Option<u32>; 2],
    ) -> bool {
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

    /// Whether some triangle not of a `skip` face may meet the shaft (given in this BVH's
    /// object space): node boxes are tested against the shaft's planes, leaf triangles by their
    /// three corners. Conservative: false only when every such triangle is certainly outside.
    pub(super) fn meets_shaft(&self, shaft: &Shaft, skip: [Option<u32>; 2], trim: f64) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let mut stack = [0u32; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let idx = stack[sp] as usize;
            let node = self.nodes[idx];
            if shaft.misses_box(node.bounds.lo, node.bounds.hi) {
                continue;
            }
            if node.count > 0 {
                let first = node.offset as usize;
                for t in &self.tris[first..first + node.count as usize] {
                    if skip[0] == Some(t.face) || skip[1] == Some(t.face) {
                        continue;
                    }
                    if !shaft.misses_points(&[t.a, t.a + t.e1, t.a + t.e2])
                        && !shaft.beside(t.a, t.e1, t.e2, trim)
                    {
                        return true;
                    }
                }
            } else {
                stack[sp] = (idx + 1) as u32;
                stack[sp + 1] = node.offset;
                sp += 2;
            }
        }
        false
    }
}

/// Möller–Trumbore, in f64, for s in the open range (s0, s1).
pub(super) fn segment_hits_triangle(o: DVec3, d: DVec3, s0: f64, s1: f64, t: &Tri) -> bool {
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
