//! Visibility between two points at a time t: the [`Visibility`] trait and its BVH backend.
//! Over 600 lines because of its tests (300 of them), which exercise the backend, the BVH and
//! the shaft together.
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

mod bvh;
mod shaft;
pub use bvh::Bvh;
pub use shaft::Shaft;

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
    /// Build one BVH per object from the solver's patches (those that block light).
    #[must_use]
    pub fn new<'a>(
        patches: impl IntoIterator<Item = &'a Patch>,
        motions: Vec<RigidMotion>,
        object_count: usize,
    ) -> Self {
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
            if bvh.is_empty()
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
    use super::bvh::{segment_hits_triangle, Tri};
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
            shown: [0.5; 3],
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
