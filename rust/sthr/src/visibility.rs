//! Visibility between two points at a time t: the [`Visibility`] trait and its BVH backend.
//!
//! Each object gets one BVH over its triangles (quads split in two) built once in object space.
//! A shadow segment at time t is tested against an object by carrying it into object space with
//! the inverse of world_from_object(t) (an affine map keeps the segment parameter), after a
//! world-space test against the object's box at t. Boxes are padded so that axis-aligned planar
//! geometry never gives zero-thickness boxes (notes/dependencies.md §4, the padded-box pitfall).
//!
//! [`Shaft`] is Haines & Wallace's shaft between two boxes (DESIGN.md §5, "shadow rays are
//! skipped where no occluder's swept bounds meet the link's shaft"): it contains every segment
//! from a point of one box to a point of the other, so an object none of whose triangles can meet
//! the shaft can block no shadow ray of the link. [`SceneVisibility::shaft_candidates`] lists the
//! objects that may; [`SceneVisibility::at_objects`] then tests rays against those objects only.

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

/// Haines & Wallace's shaft between two axis-aligned boxes: a convex region given as half-spaces
/// n·x ≤ d — the six faces of the union box and, for every edge of the union box between a face
/// owned by one box only and a face owned by the other only, the plane through the matching
/// edges of the two boxes. Every plane has both boxes on its inside, so the shaft contains their
/// convex hull, hence every segment joining them. A small tolerance (1e-9 of the coordinates'
/// magnitude) is added to every d, so that rounding can only make the shaft larger: all tests
/// against it are conservative ("may meet"), never "misses" when something could touch.
#[derive(Debug, Clone)]
pub struct Shaft {
    /// Half-spaces n·x ≤ d (tolerance included in d).
    planes: Vec<(DVec3, f64)>,
    /// The rounding tolerance added to every d.
    tol: f64,
    /// The corners of the two end boxes (for the triangle-plane test of [`Self::beside`]).
    ends: [[DVec3; 8]; 2],
}

/// The eight corners of a box.
fn box_corners(b: (DVec3, DVec3)) -> [DVec3; 8] {
    std::array::from_fn(|c| {
        DVec3::new(
            if c & 1 == 0 { b.0.x } else { b.1.x },
            if c & 2 == 0 { b.0.y } else { b.1.y },
            if c & 4 == 0 { b.0.z } else { b.1.z },
        )
    })
}

impl Shaft {
    /// The shaft joining boxes `a` and `b` (each (lo, hi); a point gives lo = hi).
    #[must_use]
    pub fn new(a: (DVec3, DVec3), b: (DVec3, DVec3)) -> Shaft {
        let lo = a.0.min(b.0);
        let hi = a.1.max(b.1);
        let scale = lo
            .abs()
            .max(hi.abs())
            .max_element()
            .max((hi - lo).max_element());
        let tol = 1e-9 * scale.max(1e-300);
        let mut planes = Vec::with_capacity(18);
        for i in 0..3 {
            let mut e = DVec3::ZERO;
            e[i] = 1.0;
            planes.push((e, hi[i] + tol));
            planes.push((-e, -lo[i] + tol));
        }
        // The coordinate of box `bx` on side `side` (0 = low, 1 = high) of axis `ax`.
        let side_of = |bx: (DVec3, DVec3), ax: usize, side: usize| {
            if side == 0 {
                bx.0[ax]
            } else {
                bx.1[ax]
            }
        };
        // Which box alone reaches the union box's face (axis, side): 0 = a, 1 = b, None = both.
        let owner = |ax: usize, side: usize| -> Option<usize> {
            let (va, vb) = (side_of(a, ax, side), side_of(b, ax, side));
            if va == vb {
                None
            } else if (va < vb) == (side == 0) {
                Some(0)
            } else {
                Some(1)
            }
        };
        for i in 0..3 {
            for j in i + 1..3 {
                for si in 0..2 {
                    for sj in 0..2 {
                        let (Some(oi), Some(oj)) = (owner(i, si), owner(j, sj)) else {
                            continue;
                        };
                        if oi == oj {
                            continue;
                        }
                        // p owns face (i, si), q owns face (j, sj): the hull's side runs from p's
                        // edge on both faces' lines to q's, parallel to the third axis.
                        let (p, q) = if oi == 0 { (a, b) } else { (b, a) };
                        let (pi, pj) = (side_of(p, i, si), side_of(p, j, sj));
                        let (qi, qj) = (side_of(q, i, si), side_of(q, j, sj));
                        let mut n = DVec3::ZERO;
                        n[i] = qj - pj;
                        n[j] = pi - qi;
                        let outward =
                            if si == 0 { -n[i] } else { n[i] } + if sj == 0 { -n[j] } else { n[j] };
                        if outward < 0.0 {
                            n = -n;
                        }
                        let len = n.length();
                        if len <= 0.0 || len.is_nan() {
                            continue;
                        }
                        n /= len;
                        planes.push((n, n[i] * pi + n[j] * pj + tol));
                    }
                }
            }
        }
        Shaft {
            planes,
            tol,
            ends: [box_corners(a), box_corners(b)],
        }
    }

    /// True when no shadow segment between the two end boxes, trimmed by the relative amount
    /// `trim` at both ends ([`SceneVisibility::trim`]), can touch the plane of triangle
    /// (a, e1, e2): both boxes lie on one side of it and the trimmed segments stay clear of it by
    /// more than the rounding tolerance. This culls faces that only touch the shaft's boundary,
    /// such as a wall meeting the ceiling along the edge of a ceiling element.
    fn beside(&self, a: DVec3, e1: DVec3, e2: DVec3, trim: f64) -> bool {
        let n = e1.cross(e2);
        let heights = |c: &[DVec3; 8]| {
            c.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    let h = n.dot(*p - a);
                    (lo.min(h), hi.max(h))
                })
        };
        let (ha, hb) = (heights(&self.ends[0]), heights(&self.ends[1]));
        let scale = self.ends[0]
            .iter()
            .chain(&self.ends[1])
            .fold(a.abs().max_element(), |m, p| m.max(p.abs().max_element()));
        let tol = 1e-9 * n.length() * scale;
        // Lowest height over the trimmed segments on the side where both boxes' lows are taken:
        // the height is affine along a segment, so its minimum is at s = trim or s = 1 − trim.
        let clear = |la: f64, lb: f64| {
            ((1.0 - trim) * la + trim * lb).min(trim * la + (1.0 - trim) * lb) > tol
        };
        clear(ha.0, hb.0) || clear(-ha.1, -hb.1)
    }

    /// Cut the shaft by the plane of one of the link's end faces (DESIGN.md §5: this is what
    /// lets the other faces of the end's own object drop out — a convex box's other faces all lie
    /// behind each face's plane).
    ///
    /// The end face lies in the plane n·(x − p) = 0 within `flatness` (the largest distance of
    /// its corners from that plane; the face must not move while the shaft is used). When the
    /// other end's box lies entirely on one side, at least h away, a shadow segment from a point
    /// of the face to a point of the other end, trimmed by the relative amount `trim` at both
    /// ends ([`SceneVisibility::trim`]), stays on that side at least trim·h − flatness away from
    /// the plane, so nothing closer to it than half that can block it: the half-space at that
    /// distance is added. Nothing is added when the margin is below the rounding tolerance.
    pub fn cut_by_end_plane(
        &mut self,
        normal: DVec3,
        point: DVec3,
        flatness: f64,
        other: (DVec3, DVec3),
        trim: f64,
    ) {
        let len = normal.length();
        if len <= 0.0 || len.is_nan() {
            return;
        }
        let n = normal / len;
        let c = n.dot(point);
        let near = |m: DVec3| {
            DVec3::new(
                if m.x >= 0.0 { other.0.x } else { other.1.x },
                if m.y >= 0.0 { other.0.y } else { other.1.y },
                if m.z >= 0.0 { other.0.z } else { other.1.z },
            )
        };
        // Lowest height of the other box above the plane, and lowest depth below it.
        let above = n.dot(near(n)) - c;
        let below = c - n.dot(near(-n));
        let (side, h) = if above > 0.0 {
            (n, above)
        } else if below > 0.0 {
            (-n, below)
        } else {
            return;
        };
        let margin = 0.5 * trim * h - flatness;
        if margin <= self.tol {
            return;
        }
        // Inside: side·x ≥ side·p + margin, i.e. (−side)·x ≤ −side·p − margin.
        self.planes.push((-side, -side.dot(point) - margin));
    }

    /// True when the box [lo, hi] certainly lies outside the shaft (entirely beyond one plane).
    #[must_use]
    pub fn misses_box(&self, lo: DVec3, hi: DVec3) -> bool {
        self.planes.iter().any(|(n, d)| {
            let near = DVec3::new(
                if n.x >= 0.0 { lo.x } else { hi.x },
                if n.y >= 0.0 { lo.y } else { hi.y },
                if n.z >= 0.0 { lo.z } else { hi.z },
            );
            n.dot(near) > *d
        })
    }

    /// True when the convex hull of `points` certainly lies outside the shaft (all beyond one
    /// plane).
    #[must_use]
    pub fn misses_points(&self, points: &[DVec3]) -> bool {
        self.planes
            .iter()
            .any(|(n, d)| points.iter().all(|p| n.dot(*p) > *d))
    }

    /// The same shaft in the frame y of an object placed by x = world_from_object(y): each
    /// half-space n·x ≤ d becomes (Mᵀn)·y ≤ d − n·c for x = M y + c (exact up to rounding, which
    /// the tolerance covers).
    #[must_use]
    pub fn in_object_space(&self, world_from_object: &DAffine3) -> Shaft {
        let object_from_world = world_from_object.inverse();
        let mt = world_from_object.matrix3.transpose();
        let c = world_from_object.translation;
        Shaft {
            planes: self
                .planes
                .iter()
                .map(|(n, d)| (mt * *n, d - n.dot(c)))
                .collect(),
            tol: self.tol,
            ends: self
                .ends
                .map(|e| e.map(|p| object_from_world.transform_point3(p))),
        }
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

    /// Whether some triangle not of a `skip` face may meet the shaft (given in this BVH's
    /// object space): node boxes are tested against the shaft's planes, leaf triangles by their
    /// three corners. Conservative: false only when every such triangle is certainly outside.
    fn meets_shaft(&self, shaft: &Shaft, skip: [Option<u32>; 2], trim: f64) -> bool {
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
    /// Per object: its distinct face indices (ascending).
    faces: Vec<Vec<u32>>,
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
        let faces = per
            .iter()
            .map(|f| {
                let mut ids: Vec<u32> = f.iter().map(|x| x.0).collect();
                ids.sort_unstable();
                ids.dedup();
                ids
            })
            .collect();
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
            faces,
            motions,
            trim: 1e-6,
        }
    }

    /// The objects (ascending indices) that may block a segment inside `shaft` at some time of
    /// [ta, tb], not counting the faces `ignore` (the link's two ends, exactly as
    /// [`VisibilityAt::visible`] skips them): every other object can block none, so testing rays
    /// against the returned objects only gives the same answer as testing all (DESIGN.md §5).
    ///
    /// An object that cannot move during [ta, tb] (static, or ta = tb) is tested through its BVH
    /// placed at ta; a moving object by its swept world box over the interval, `swept(object)`
    /// (or, if that gives None, its box swept by [`RigidMotion::bounds_over`]).
    pub fn shaft_candidates(
        &self,
        shaft: &Shaft,
        span: (f64, f64),
        ignore: [(u32, u32); 2],
        swept: impl Fn(usize) -> Option<(DVec3, DVec3)>,
    ) -> Vec<u32> {
        let mut out = Vec::new();
        for (oi, (bvh, m, lo, hi)) in self.objects.iter().enumerate() {
            let o = oi as u32;
            let skip = [
                (ignore[0].0 == o).then_some(ignore[0].1),
                (ignore[1].0 == o).then_some(ignore[1].1),
            ];
            if bvh.nodes.is_empty()
                || self.faces[oi]
                    .iter()
                    .all(|f| skip[0] == Some(*f) || skip[1] == Some(*f))
            {
                continue;
            }
            let motion = &self.motions[*m as usize];
            let meets = if motion.is_static() || span.0 == span.1 {
                bvh.meets_shaft(&shaft.in_object_space(&motion.at(span.0)), skip, self.trim)
            } else {
                let (a, b) =
                    swept(oi).unwrap_or_else(|| motion.bounds_over(*lo, *hi, span.0, span.1));
                !shaft.misses_box(a, b)
            };
            if meets {
                out.push(o);
            }
        }
        out
    }

    /// Whether object `o`'s triangles, except those of the faces `ignore`, may meet `shaft`,
    /// given in the object's own space (see [`Bvh::meets_shaft`]).
    #[must_use]
    pub fn object_meets(&self, o: u32, shaft: &Shaft, ignore: [(u32, u32); 2]) -> bool {
        let skip = [
            (ignore[0].0 == o).then_some(ignore[0].1),
            (ignore[1].0 == o).then_some(ignore[1].1),
        ];
        self.objects[o as usize]
            .0
            .meets_shaft(shaft, skip, self.trim)
    }

    /// A snapshot at time t that tests only the given objects (a link's
    /// [`Self::shaft_candidates`]), less the moving ones whose box at t misses `shaft` (the box
    /// [`VisibilityAt::visible`] itself tests first, so dropping them changes no verdict for a
    /// segment inside the shaft). None when no object is left: every such segment is visible.
    #[must_use]
    pub fn at_objects(
        &self,
        t: f64,
        objects: &[u32],
        shaft: &Shaft,
    ) -> Option<Box<dyn VisibilityAt + '_>> {
        let frames: Vec<_> = objects
            .iter()
            .map(|&o| self.frame_at(o, t))
            .filter(|(o, _, lo, hi)| {
                let m = &self.motions[self.objects[*o as usize].1 as usize];
                m.is_static() || !shaft.misses_box(*lo, *hi)
            })
            .collect();
        if frames.is_empty() {
            return None;
        }
        Some(Box::new(Snapshot {
            owner: self,
            frames,
        }))
    }

    /// A snapshot at time t that tests only the given objects, all of them (no shaft: rays
    /// that may go anywhere, an environment light's). None for no object.
    #[must_use]
    pub fn at_listed(&self, t: f64, objects: &[u32]) -> Option<Box<dyn VisibilityAt + '_>> {
        if objects.is_empty() {
            return None;
        }
        Some(Box::new(Snapshot {
            owner: self,
            frames: objects.iter().map(|&o| self.frame_at(o, t)).collect(),
        }))
    }

    /// object_from_world at t and the padded world box at t of object `o`.
    fn frame_at(&self, o: u32, t: f64) -> (u32, DAffine3, DVec3, DVec3) {
        let (_, m, lo, hi) = &self.objects[o as usize];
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
            o,
            w.inverse(),
            b.lo - DVec3::splat(pad),
            b.hi + DVec3::splat(pad),
        )
    }
}

struct Snapshot<'a> {
    owner: &'a SceneVisibility,
    /// Per tested object: its index, object_from_world at t and the padded world box at t.
    frames: Vec<(u32, DAffine3, DVec3, DVec3)>,
}

impl Visibility for SceneVisibility {
    fn at(&self, t: f64) -> Box<dyn VisibilityAt + '_> {
        Box::new(Snapshot {
            owner: self,
            frames: (0..self.objects.len() as u32)
                .map(|o| self.frame_at(o, t))
                .collect(),
        })
    }
}

impl VisibilityAt for Snapshot<'_> {
    fn visible(&self, a: DVec3, b: DVec3, ignore: [(u32, u32); 2]) -> bool {
        let d = b - a;
        let (s0, s1) = (self.owner.trim, 1.0 - self.owner.trim);
        let inv_d = DVec3::ONE / d;
        for &(oi, inv, lo, hi) in &self.frames {
            if !(Aabb { lo, hi }).hits(a, inv_d, s0, s1) {
                continue;
            }
            let skip = [
                (ignore[0].0 == oi).then_some(ignore[0].1),
                (ignore[1].0 == oi).then_some(ignore[1].1),
            ];
            let oa = inv.transform_point3(a);
            let od = inv.transform_vector3(d);
            if self.owner.objects[oi as usize]
                .0
                .occluded(oa, od, s0, s1, skip)
            {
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

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn vec(&mut self, s: f64) -> DVec3 {
            DVec3::new(self.next() * s, self.next() * s, self.next() * s)
        }
        /// A random box, sometimes flat in one axis or a single point (a point light).
        fn boxed(&mut self, s: f64) -> (DVec3, DVec3) {
            let lo = self.vec(s);
            let mut size = self.vec(0.3 * s);
            match (self.next() * 4.0) as u32 {
                0 => size = DVec3::ZERO,
                1 => size[(self.next() * 3.0) as usize % 3] = 0.0,
                _ => {}
            }
            (lo, lo + size)
        }
        fn in_box(&mut self, b: (DVec3, DVec3)) -> DVec3 {
            b.0 + (b.1 - b.0) * DVec3::new(self.next(), self.next(), self.next())
        }
    }

    fn corners(b: (DVec3, DVec3)) -> [DVec3; 8] {
        std::array::from_fn(|c| {
            DVec3::new(
                if c & 1 == 0 { b.0.x } else { b.1.x },
                if c & 2 == 0 { b.0.y } else { b.1.y },
                if c & 4 == 0 { b.0.z } else { b.1.z },
            )
        })
    }

    /// Every plane of the shaft has all 16 corners of the two boxes, and random segments
    /// between them, on its inside: the shaft contains the convex hull.
    #[test]
    fn shaft_contains_both_boxes_and_their_segments() {
        let mut r = Rng(99);
        for _ in 0..2000 {
            let (a, b) = (r.boxed(4.0), r.boxed(4.0));
            let sh = Shaft::new(a, b);
            for p in corners(a).iter().chain(&corners(b)) {
                for (n, d) in &sh.planes {
                    assert!(n.dot(*p) <= *d, "corner {p} outside {n}·x ≤ {d}");
                }
            }
            for _ in 0..20 {
                let (x, y) = (r.in_box(a), r.in_box(b));
                let s = r.next();
                let p = x + s * (y - x);
                assert!(!sh.misses_points(&[p]), "segment point {p} outside");
            }
        }
    }

    /// The separating planes cut away what the union box alone keeps: two unit cubes on a
    /// diagonal leave the far corners of their union box outside the shaft.
    #[test]
    fn shaft_is_tighter_than_the_union_box() {
        let a = (DVec3::ZERO, DVec3::ONE);
        let b = (DVec3::splat(5.0), DVec3::splat(6.0));
        let sh = Shaft::new(a, b);
        assert!(sh.planes.len() > 6);
        let corner = [
            DVec3::new(0.2, 5.8, 3.0),
            DVec3::new(0.4, 5.8, 3.0),
            DVec3::new(0.2, 5.6, 3.2),
        ];
        assert!(sh.misses_points(&corner));
        assert!(!sh.misses_points(&[DVec3::splat(3.0)]));
        assert!(sh.misses_box(DVec3::new(0.0, 5.0, 0.0), DVec3::new(1.0, 6.0, 6.0)));
    }

    fn random_triangles(r: &mut Rng, n: usize) -> Vec<(u32, [DVec3; 4], u8)> {
        (0..n)
            .map(|i| {
                let a = r.vec(6.0) - DVec3::ONE;
                let c = [a, a + r.vec(1.0) - 0.5, a + r.vec(1.0) - 0.5, DVec3::ZERO];
                (i as u32, c, 3u8)
            })
            .collect()
    }

    /// The BVH's shaft query (in object space, for a rotated, scaled and moved object) gives
    /// the same verdict as testing every triangle's world corners, and a triangle that some
    /// trimmed segment between the boxes crosses is never culled — also with the shaft cut by
    /// an end face's plane and with triangles touching that plane or the boxes' planes.
    #[test]
    fn shaft_query_matches_brute_force_on_random_triangles() {
        let trim = 1e-6;
        let mut r = Rng(2024);
        let mut faces = random_triangles(&mut r, 300);
        // Triangles with an edge in the plane z = 1 (where the end faces below lie) reaching
        // down or up, and triangles in the planes x = 1 and y = 1.
        for i in 0..150u32 {
            let p = DVec3::new(r.next() * 5.0, r.next() * 5.0, 1.0);
            let q = p + DVec3::new(r.next() - 0.5, r.next() - 0.5, 0.0);
            let down = if i % 2 == 0 { -1.0 } else { 1.0 };
            let c = p + DVec3::new(r.next() - 0.5, r.next() - 0.5, down * r.next());
            let mut tri = [p, q, c, DVec3::ZERO];
            if i % 3 == 0 {
                for v in &mut tri[..3] {
                    *v = DVec3::new(1.0, v.x, v.y + 0.5 * v.z);
                }
            } else if i % 3 == 1 {
                for v in &mut tri[..3] {
                    *v = DVec3::new(v.x, 1.0, v.y + 0.5 * v.z);
                }
            }
            faces.push((300 + i, tri, 3u8));
        }
        let bvh = Bvh::build(&faces);
        let w = DAffine3::from_scale_rotation_translation(
            DVec3::splat(0.8),
            glam::DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 0.5).normalize(), 0.7),
            DVec3::new(0.3, -0.2, 0.5),
        );
        let world: Vec<(u32, [DVec3; 3])> = bvh
            .tris
            .iter()
            .map(|t| {
                (
                    t.face,
                    [
                        w.transform_point3(t.a),
                        w.transform_point3(t.a + t.e1),
                        w.transform_point3(t.a + t.e2),
                    ],
                )
            })
            .collect();
        let culled = |sh: &Shaft, p: &[DVec3; 3]| {
            sh.misses_points(p) || sh.beside(p[0], p[1] - p[0], p[2] - p[0], trim)
        };
        let (mut met, mut missed, mut hits) = (0, 0, 0);
        for case in 0..400u32 {
            // Half the cases: an end face flat at z = 1 (its world plane), the other end above
            // or below, the shaft cut by the face's plane.
            let flat = case % 2 == 0;
            let a = if flat {
                let lo = DVec3::new(r.next() * 4.0, r.next() * 4.0, 1.0);
                (lo, lo + DVec3::new(r.next(), r.next(), 0.0))
            } else {
                r.boxed(5.0)
            };
            let b = r.boxed(5.0);
            let mut sh = Shaft::new(a, b);
            if flat {
                sh.cut_by_end_plane(DVec3::Z, a.0, 0.0, b, trim);
            }
            let skip = [Some(case % 450), None];
            let brute = world
                .iter()
                .any(|(f, p)| Some(*f) != skip[0] && !culled(&sh, p));
            // The object-space query sees the triangles before w: the shaft goes there.
            assert_eq!(
                bvh.meets_shaft(&sh.in_object_space(&w), skip, trim),
                brute,
                "case {case}"
            );
            if brute {
                met += 1;
            } else {
                missed += 1;
            }
            for _ in 0..40 {
                let (x, y) = (r.in_box(a), r.in_box(b));
                for (_, p) in &world {
                    let t = Tri {
                        a: p[0],
                        e1: p[1] - p[0],
                        e2: p[2] - p[0],
                        face: 0,
                    };
                    if segment_hits_triangle(x, y - x, trim, 1.0 - trim, &t) {
                        hits += 1;
                        assert!(
                            !culled(&sh, p),
                            "case {case}: a blocking triangle was culled"
                        );
                    }
                }
            }
        }
        // Both verdicts occur and segments do hit, so the comparisons mean something.
        assert!(
            met > 20 && missed > 20 && hits > 100,
            "met {met}, missed {missed}, hits {hits}"
        );
    }

    /// A unit box's top face as one end and a box above it: the end-plane cut and the
    /// triangle-plane test leave none of the box's other faces in the shaft, while a plate
    /// between the two ends stays.
    #[test]
    fn own_object_faces_behind_the_end_face_are_culled() {
        let trim = 1e-6;
        let cube = crate::scenes::box_mesh([0.0; 3], [1.0; 3], false);
        let mut faces = Vec::new();
        let mut top = None;
        for (f, c) in cube.face_indices.chunks(4).enumerate() {
            let q: [DVec3; 4] =
                std::array::from_fn(|i| DVec3::from_array(cube.positions[c[i] as usize]));
            if q.iter().all(|p| p.z == 1.0) {
                top = Some(f as u32);
            }
            faces.push((f as u32, q, 4u8));
        }
        let top = top.expect("top face");
        let bvh = Bvh::build(&faces);
        let a = (DVec3::new(0.0, 0.0, 1.0), DVec3::new(1.0, 1.0, 1.0));
        let b = (DVec3::new(-1.0, -1.0, 3.0), DVec3::new(2.0, 2.0, 3.0));
        let mut sh = Shaft::new(a, b);
        assert!(
            bvh.meets_shaft(&sh, [Some(top), None], trim),
            "uncut, the sides touch"
        );
        sh.cut_by_end_plane(DVec3::Z, a.0, 0.0, b, trim);
        assert!(!bvh.meets_shaft(&sh, [Some(top), None], trim));
        // The top face itself lies in the cut-off slab: trimmed rays leave it at once.
        assert!(!bvh.meets_shaft(&sh, [None, None], trim));
        let plate = Bvh::build(&[(0, quad(2.0), 4u8)]);
        assert!(plate.meets_shaft(&sh, [None, None], trim));
    }

    /// Candidates: only objects that may meet the shaft, never the ignored end faces, and
    /// moving objects by their swept box.
    #[test]
    fn candidates_skip_far_objects_and_the_ends() {
        use crate::geometry::Patch;
        let patch = |object: u32, z: f64, motion: u32| Patch {
            object,
            face: 0,
            motion,
            corners: quad(z),
            n: 4,
            rho: [0.5; 3],
            emission: [0.0; 3],
            two_sided: false,
            flipped: false,
        };
        // Object 0 at z = 0, object 1 at z = 2 (the link's ends), object 2 at z = 1 between
        // them, object 3 moving (identity motion stands in; its swept box is given).
        let patches = [
            patch(0, 0.0, 0),
            patch(1, 2.0, 0),
            patch(2, 1.0, 0),
            patch(3, 5.0, 0),
        ];
        let vis = SceneVisibility::new(&patches, vec![RigidMotion::fixed(DAffine3::IDENTITY)], 4);
        let sh = Shaft::new(
            (DVec3::new(0.0, 0.0, 0.0), DVec3::new(1.0, 1.0, 0.0)),
            (DVec3::new(0.0, 0.0, 2.0), DVec3::new(1.0, 1.0, 2.0)),
        );
        let ends = [(0, 0), (1, 0)];
        assert_eq!(
            vis.shaft_candidates(&sh, (0.0, 1.0), ends, |_| None),
            vec![2]
        );
        // A smaller shaft beside object 2 meets nothing.
        let side = Shaft::new(
            (DVec3::new(2.0, 0.0, 0.0), DVec3::new(3.0, 1.0, 0.0)),
            (DVec3::new(2.0, 0.0, 2.0), DVec3::new(3.0, 1.0, 2.0)),
        );
        assert!(vis
            .shaft_candidates(&side, (0.0, 1.0), ends, |_| None)
            .is_empty());
    }
}
