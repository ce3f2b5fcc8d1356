//! Light transport between space-time elements: the radiosity kernel, interaction matrices
//! (seed eq. 6), light-to-surface transfers, and the values the oracle compares (seed §3.4).
//!
//! The kernel is k(p, q, t) = cosθ_p cosθ_q V(p, q, t) / (π r²), so that with radiance
//! L = Lₑ + ρ·I the gathered quantity is I(p, t) = ∫ L(q, t) k(p, q, t) dq. The inner (emitter)
//! integral is Lambert's analytic point-to-polygon form factor times a visibility fraction from
//! shadow rays (notes/theory.md §1.6, §7.1); the outer integrals are Gauss rules on the receiver
//! and in time. For a receiver element k and emitter l:
//!
//! I_kl[i][j] = 1/(|P_k| |T_k|) ∫_{T_k∩T_l} Φ_k^i(t) Φ_l^j(t) ∫_{P_k} ∫_{P_l} k dq dp dt.

use crate::basis::{phi, Coeffs, Interval, Mat, MAX_ORDER};
use crate::geometry::{point_to_polygon, Patch, PlacedFace, Region};
use crate::hierarchy::{Children, ElemId, Hierarchy, Rgb, ZERO};
use crate::motion::RigidMotion;
use crate::quadrature::{gauss_legendre, square_rule, triangle_rule, Rule1, Rule2};
use crate::scene::{LightKind, Scene};
use crate::visibility::{SceneVisibility, Shaft, Visibility, VisibilityAt};
use glam::DVec3;
use std::sync::atomic::{AtomicU64, Ordering};

mod lights;
use lights::lerp_track;
pub(crate) use lights::splitmix64;
pub use lights::{LightTrack, LightTransfer, ENV_DIRECTIONS, ENV_RINGS, ENV_WEDGES, SPHERE_RAYS};

/// Control times per interval used by the oracle: {0, ¼, ½, ¾, 1}·|T| + α (theory §3.2): they
/// include both ends and avoid the nodes of the even Gauss rules used for the matrices.
pub const CONTROL_TIMES: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

/// The time axis of a solve: the animation [0, duration), or one frozen instant (baseline).
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    /// Length of the animation (seconds).
    pub duration: f64,
    /// Frames per second.
    pub fps: f64,
    /// Frozen time for a frame-by-frame solve.
    pub fixed: Option<f64>,
    /// Deepest dyadic level.
    pub max_level: u8,
}

impl Clock {
    /// [α, β) of an interval.
    #[must_use]
    pub fn bounds(&self, iv: Interval) -> (f64, f64) {
        iv.bounds(self.duration)
    }
    /// Normalised position s ∈ [0, 1] of t in the interval.
    #[must_use]
    pub fn s(&self, iv: Interval, t: f64) -> f64 {
        if self.fixed.is_some() {
            return 0.5;
        }
        let (a, b) = self.bounds(iv);
        (t - a) / (b - a)
    }
    /// Frames covered by an interval.
    #[must_use]
    pub fn frames_in(&self, iv: Interval) -> f64 {
        let (a, b) = self.bounds(iv);
        (b - a) * self.fps
    }

    /// Composite Gauss nodes in time over `iv`, weights summing to 1: the interval is cut into
    /// S = clamp(⌈frames / frames_per_segment⌉, 1, max_segments) equal segments, each with the
    /// rule. Motion and lights are only known per frame, so a long interval needs nodes spread
    /// over its frames: a few nodes over hundreds of frames would alias a sweeping spotlight.
    #[must_use]
    pub fn nodes(
        &self,
        iv: Interval,
        rule: &Rule1,
        frames_per_segment: f64,
        max_segments: usize,
    ) -> Vec<(f64, f64)> {
        if let Some(t) = self.fixed {
            return vec![(t, 1.0)];
        }
        let (a, b) = self.bounds(iv);
        let segments = ((self.frames_in(iv) / frames_per_segment).ceil() as usize)
            .clamp(1, max_segments.max(1));
        let h = (b - a) / segments as f64;
        let mut out = Vec::with_capacity(segments * rule.nodes.len());
        for k in 0..segments {
            let a0 = a + k as f64 * h;
            for (s, w) in rule.nodes.iter().zip(&rule.weights) {
                out.push((a0 + s * h, w / segments as f64));
            }
        }
        out
    }

    /// Oracle control times over `iv`: n equally spaced times including both ends, with
    /// n = clamp(frames / 8, 5, 17) (theory §3.2: more samples for longer intervals); n = 5 gives
    /// {0, ¼, ½, ¾, 1}. None of them is a node of the even Gauss rules used for the matrices.
    #[must_use]
    pub fn control_times(&self, iv: Interval) -> Vec<f64> {
        if let Some(t) = self.fixed {
            return vec![t];
        }
        let (a, b) = self.bounds(iv);
        let n = ((self.frames_in(iv) / 8.0).round() as usize).clamp(CONTROL_TIMES.len(), 17);
        (0..n)
            .map(|j| a + (b - a) * j as f64 / (n - 1) as f64)
            .collect()
    }
    /// Middle of an interval.
    #[must_use]
    pub fn mid(&self, iv: Interval) -> f64 {
        if let Some(t) = self.fixed {
            return t;
        }
        let (a, b) = self.bounds(iv);
        0.5 * (a + b)
    }
}

/// Distance from the centre of region `ra` to the plane of the emitter face `fb`: the scale on
/// which the point-to-emitter form factor varies across the receiver.
fn region_distance(fa: &PlacedFace, ra: &Region, fb: &PlacedFace, _rb: &Region) -> f64 {
    let (pa, na) = fa.polygon(ra);
    let ca = pa[..na].iter().copied().sum::<DVec3>() / na as f64;
    fb.normal.dot(ca - fb.p[0]).abs()
}

/// Swept world boxes of one object: per dyadic level, per interval index.
type SweptLevels = Vec<Vec<(DVec3, DVec3)>>;

/// Per-object data needed by the kernels.
#[derive(Debug, Clone)]
pub struct ObjectInfo {
    /// Motion index.
    pub motion: u32,
    /// Emission multiplier per frame (empty = 1).
    pub emission_scale: Vec<f64>,
    /// Object-space bounds.
    pub lo: DVec3,
    /// Object-space bounds.
    pub hi: DVec3,
}

/// Everything the kernels need, shared read-only by the worker threads.
pub struct Transport {
    /// Detect time-constant kernels (DESIGN.md §5); off only to measure what it saves.
    pub skip_constant: bool,
    /// Shaft culling of shadow rays (DESIGN.md §5): a link whose shaft no other geometry can
    /// meet casts no rays, and the others test only the objects that may; off only to measure
    /// what it saves (the results are identical either way).
    pub shaft_culling: bool,
    /// Input faces.
    pub patches: Vec<Patch>,
    /// Distinct rigid motions (index 0 may be static).
    pub motions: Vec<RigidMotion>,
    /// Objects.
    pub objects: Vec<ObjectInfo>,
    /// Lights.
    pub lights: Vec<LightTrack>,
    /// Shadow rays.
    pub visibility: SceneVisibility,
    /// Time axis.
    pub clock: Clock,
    /// Order L.
    pub order: usize,
    tri_rule: Rule2,
    quad_rule: Rule2,
    tri_vis: Rule2,
    quad_vis: Rule2,
    tri_control: Vec<[f64; 2]>,
    quad_control: Vec<[f64; 2]>,
    pub(crate) time_rule: Rule1,
    far: f64,
    /// Swept world boxes of the moving objects: per object, per level, per index.
    swept: Vec<Option<SweptLevels>>,
    /// Shadow rays cast.
    pub rays: AtomicU64,
    /// Interaction matrices computed.
    pub interactions: AtomicU64,
}

/// The objects that may block a link's shadow rays and the link's shaft (DESIGN.md §5).
pub(crate) struct Occluders {
    shaft: Shaft,
    pub(crate) objects: Vec<u32>,
}

/// The shadow rays of one link over its time nodes (DESIGN.md §5). Without occluders (culling
/// off) every ray is tested against all objects. With them, rays are tested against the
/// candidates only; when both ends are static, the verdicts against the static candidates are
/// the same at every time (same points, same geometry), so they are cast once, on the first
/// pass, and reused, and only the moving candidates whose box at t meets the shaft are tested
/// per time. A pass must visit the same (x, y) pairs in the same order each time, which holds
/// for two static ends (their points do not depend on t).
pub(crate) struct LinkRays<'a> {
    tr: &'a Transport,
    occluders: Option<&'a Occluders>,
    /// Static ends with culling: the static candidates' snapshot, the moving candidates, and
    /// the verdicts against the static ones in pass order (filled by the first pass).
    memo: Option<Memo<'a>>,
    /// Rays cast in the current pass.
    cast: u64,
}

struct Memo<'a> {
    statics: Option<Box<dyn VisibilityAt + 'a>>,
    moving: Vec<u32>,
    verdicts: Vec<bool>,
    cursor: usize,
}

impl<'a> LinkRays<'a> {
    pub(crate) fn new(
        tr: &'a Transport,
        occluders: Option<&'a Occluders>,
        static_ends: bool,
    ) -> Self {
        let memo = occluders.filter(|_| static_ends).map(|o| {
            let (statics, moving): (Vec<u32>, Vec<u32>) = o
                .objects
                .iter()
                .partition(|&&i| tr.motions[tr.objects[i as usize].motion as usize].is_static());
            Memo {
                statics: if statics.is_empty() {
                    None
                } else {
                    tr.visibility.at_objects(0.0, &statics, &o.shaft)
                },
                moving,
                verdicts: Vec::new(),
                cursor: 0,
            }
        });
        LinkRays {
            tr,
            occluders,
            memo,
            cast: 0,
        }
    }

    /// Start a pass at time t: the snapshot of what must be tested at t (None: nothing).
    pub(crate) fn begin(&mut self, t: f64) -> Option<Box<dyn VisibilityAt + 'a>> {
        match (&mut self.memo, self.occluders) {
            (Some(m), Some(o)) => {
                m.cursor = 0;
                if m.moving.is_empty() {
                    None
                } else {
                    self.tr.visibility.at_objects(t, &m.moving, &o.shaft)
                }
            }
            _ => self.tr.snapshot(t, self.occluders),
        }
    }

    /// The verdict for the segment a → b in the current pass.
    pub(crate) fn visible(
        &mut self,
        snapshot: Option<&dyn VisibilityAt>,
        a: DVec3,
        b: DVec3,
        ends: [(u32, u32); 2],
    ) -> bool {
        // A segment tested against anything counts as one ray, however its test is split.
        let mut cast = false;
        if let Some(m) = &mut self.memo {
            let v = if let Some(v) = m.verdicts.get(m.cursor) {
                *v
            } else {
                let v = m.statics.as_ref().is_none_or(|s| {
                    cast = true;
                    s.visible(a, b, ends)
                });
                m.verdicts.push(v);
                v
            };
            m.cursor += 1;
            if !v {
                self.cast += u64::from(cast);
                return false;
            }
        }
        let v = snapshot.is_none_or(|s| {
            cast = true;
            s.visible(a, b, ends)
        });
        self.cast += u64::from(cast);
        v
    }

    /// End a pass: count its rays.
    pub(crate) fn end(&mut self) {
        self.tr.rays.fetch_add(self.cast, Ordering::Relaxed);
        self.cast = 0;
    }
}

/// A computed element-to-element link.
#[derive(Debug, Clone)]
pub struct ElementTransfer {
    /// Interaction matrix I_kl (rows: receiver basis, columns: emitter basis).
    pub matrix: Mat,
    /// Point-to-element form factors F(x_c, τ_m) at the oracle's control points and times
    /// (control point major); one time only when the kernel is constant in time.
    pub control: Vec<f32>,
    /// Whether the kernel is constant over the receiver's interval.
    pub constant: bool,
}

impl Transport {
    /// Build from a validated scene.
    #[must_use]
    pub fn new(
        scene: &Scene,
        clock: Clock,
        order: usize,
        space_points: usize,
        time_points: usize,
        visibility_points: usize,
        skipped: &[(usize, usize)],
    ) -> Self {
        let fps = scene.frames.fps;
        let mut motions: Vec<RigidMotion> = Vec::new();
        let mut objects = Vec::new();
        let mut patches = Vec::new();
        let skipped: std::collections::HashSet<(usize, usize)> = skipped.iter().copied().collect();
        let mut all_lo = DVec3::splat(f64::INFINITY);
        let mut all_hi = DVec3::splat(f64::NEG_INFINITY);
        for (oi, obj) in scene.objects.iter().enumerate() {
            let m = RigidMotion::from_matrices(&obj.world_from_object, fps);
            let mi = motions
                .iter()
                .position(|x| x.same_as(&m))
                .unwrap_or_else(|| {
                    motions.push(m);
                    motions.len() - 1
                });
            let mut lo = DVec3::splat(f64::INFINITY);
            let mut hi = DVec3::splat(f64::NEG_INFINITY);
            let mut offset = 0usize;
            for (fi, &n) in obj.mesh.face_sizes.iter().enumerate() {
                let idx = &obj.mesh.face_indices[offset..offset + n as usize];
                offset += n as usize;
                let mut corners = [DVec3::ZERO; 4];
                for (c, &vi) in idx.iter().enumerate() {
                    corners[c] = DVec3::from_array(obj.mesh.positions[vi as usize]);
                    lo = lo.min(corners[c]);
                    hi = hi.max(corners[c]);
                }
                if skipped.contains(&(oi, fi)) {
                    continue;
                }
                let front = Patch {
                    object: oi as u32,
                    face: fi as u32,
                    motion: mi as u32,
                    corners,
                    n: n as u8,
                    rho: obj.reflectance[fi],
                    emission: obj.emission[fi],
                    two_sided: false,
                    flipped: obj.front_reversed(),
                };
                if obj.two_sided {
                    // Each side its own one-sided patch, as Cycles shades an opaque surface:
                    // the back follows the front (output.rs adds what it reflects).
                    let back = Patch {
                        flipped: !front.flipped,
                        ..front.clone()
                    };
                    patches.push(front);
                    patches.push(back);
                } else {
                    patches.push(front);
                }
            }
            if lo.x.is_finite() {
                let (a, b) = motions[mi].bounds_over(lo, hi, 0.0, clock.duration);
                all_lo = all_lo.min(a);
                all_hi = all_hi.max(b);
            }
            objects.push(ObjectInfo {
                motion: mi as u32,
                emission_scale: obj.emission_scale.clone(),
                lo,
                hi,
            });
        }
        let far = 4.0 * (all_hi - all_lo).length().max(1.0);
        let visibility = SceneVisibility::new(&patches, motions.clone(), scene.objects.len());
        // Swept boxes per dyadic interval for moving objects (bottom-up unions).
        let swept = objects
            .iter()
            .map(|o| {
                let m = &motions[o.motion as usize];
                if m.is_static() || clock.fixed.is_some() || !o.lo.x.is_finite() {
                    return None;
                }
                let top = clock.max_level as usize;
                let mut levels: Vec<Vec<(DVec3, DVec3)>> = vec![Vec::new(); top + 1];
                levels[top] = (0..(1u32 << top))
                    .map(|i| {
                        let (a, b) = Interval {
                            level: top as u8,
                            index: i,
                        }
                        .bounds(clock.duration);
                        m.bounds_over(o.lo, o.hi, a, b)
                    })
                    .collect();
                for l in (0..top).rev() {
                    levels[l] = (0..(1usize << l))
                        .map(|i| {
                            let (a, b) = (levels[l + 1][2 * i], levels[l + 1][2 * i + 1]);
                            (a.0.min(b.0), a.1.max(b.1))
                        })
                        .collect();
                }
                Some(levels)
            })
            .collect();
        let ctrl = |k: usize| -> Vec<f64> {
            (0..k)
                .map(|i| 0.02 + 0.96 * i as f64 / (k - 1) as f64)
                .collect()
        };
        let g = ctrl(3);
        let quad_control = g
            .iter()
            .flat_map(|&a| g.iter().map(move |&b| [a, b]))
            .collect();
        // Triangle: inset corners, edge midpoints and the centroid.
        let e = 0.02;
        let tri_control = vec![
            [e, e],
            [1.0 - 3.0 * e, e],
            [e, 1.0 - 3.0 * e],
            [0.5, e],
            [0.5 - e, 0.5 - e],
            [e, 0.5],
            [1.0 / 3.0, 1.0 / 3.0],
        ];
        Transport {
            skip_constant: true,
            shaft_culling: true,
            lights: scene.lights.iter().map(LightTrack::new).collect(),
            patches,
            motions,
            objects,
            visibility,
            clock,
            order,
            tri_rule: triangle_rule(space_points),
            quad_rule: square_rule(space_points),
            tri_vis: triangle_rule(visibility_points),
            quad_vis: square_rule(visibility_points),
            tri_control,
            quad_control,
            time_rule: gauss_legendre(time_points.max(1)),
            far,
            swept,
            rays: AtomicU64::new(0),
            interactions: AtomicU64::new(0),
        }
    }

    /// The face of `patch` placed at time t.
    #[must_use]
    pub fn place(&self, patch: u32, t: f64) -> PlacedFace {
        let p = &self.patches[patch as usize];
        p.place(&self.motions[p.motion as usize].at(t))
    }

    fn rule(&self, region: &Region) -> &Rule2 {
        if region.is_tri() {
            &self.tri_rule
        } else {
            &self.quad_rule
        }
    }

    /// Receiver quadrature points of a region. A quad region is cut into cells (up to 8 per
    /// side) so that cells are near-square and no larger than twice their distance `dist` to the
    /// emitter: the integrand F(x) varies on the scale of that distance, and the tensor Gauss rule
    /// in each cell keeps its accuracy whatever the element's aspect ratio or closeness. Closer
    /// than 1/16 of the side, the cells are graded geometrically towards both edges (widths
    /// dist, 2·dist, 4·dist, …): near-coincident parallel faces change F from ≈ 1 to ≈ ½ within
    /// a band of width ≈ dist along the edges (notes/theory.md §7.1), which uniform cells
    /// overweight (the form factor came out above its closed form). Only `facing_parallel`
    /// pairs (opposed normals) have that band; for others a small plane distance only means the
    /// receiver straddles the emitter's plane. Weights sum to 1.
    pub fn receiver_points(
        &self,
        face: &PlacedFace,
        region: &Region,
        dist: f64,
        facing_parallel: bool,
    ) -> Vec<(DVec3, f64)> {
        let rule = self.rule(region);
        let Region::Quad { u0, u1, v0, v1 } = *region else {
            return face.sample_points(region, rule).collect();
        };
        let (poly, _) = face.polygon(region);
        let lu = 0.5 * ((poly[1] - poly[0]).length() + (poly[2] - poly[3]).length());
        let lv = 0.5 * ((poly[3] - poly[0]).length() + (poly[2] - poly[1]).length());
        // Breakpoints in [0, 1] along a side of length a (the other side b).
        let breaks = |a: f64, b: f64| -> Vec<f64> {
            let h = if a > 0.0 { dist / a } else { 1.0 };
            if facing_parallel && dist > 0.0 && h < 1.0 / 16.0 {
                let mut half = vec![0.0];
                // Down to 1e-6 of the side: below, the band's share of the area is negligible.
                let mut x = h.max(1e-6);
                while x < 0.5 {
                    half.push(x);
                    x *= 2.0;
                }
                let mut out = half.clone();
                out.push(0.5);
                out.extend(half.iter().rev().map(|v| 1.0 - v));
                return out;
            }
            let by_aspect = if b > 0.0 { (a / b).round() } else { 1.0 };
            let by_distance = if dist > 0.0 {
                (a / (2.0 * dist)).ceil()
            } else {
                1.0
            };
            let n = by_aspect.max(by_distance).clamp(1.0, 8.0) as usize;
            (0..=n).map(|i| i as f64 / n as f64).collect()
        };
        let (bu, bv) = (breaks(lu, lv), breaks(lv, lu));
        let mut out = Vec::with_capacity((bu.len() - 1) * (bv.len() - 1) * rule.points.len());
        for iu in bu.windows(2) {
            for iv in bv.windows(2) {
                let w_cell = (iu[1] - iu[0]) * (iv[1] - iv[0]);
                let cell = Region::Quad {
                    u0: u0 + (u1 - u0) * iu[0],
                    u1: u0 + (u1 - u0) * iu[1],
                    v0: v0 + (v1 - v0) * iv[0],
                    v1: v0 + (v1 - v0) * iv[1],
                };
                out.extend(
                    face.sample_points(&cell, rule)
                        .map(|(x, w)| (x, w * w_cell)),
                );
            }
        }
        out
    }

    fn vis_rule(&self, region: &Region) -> &Rule2 {
        if region.is_tri() {
            &self.tri_vis
        } else {
            &self.quad_vis
        }
    }

    /// Oracle control points of a region, in its local coordinates.
    #[must_use]
    pub fn control_points(&self, region: &Region) -> &[[f64; 2]] {
        if region.is_tri() {
            &self.tri_control
        } else {
            &self.quad_control
        }
    }

    /// Emission coefficients of patch `patch` over `iv`: Lₑ · (projection of the object's
    /// emission scale, piecewise linear between frames, computed exactly by 2-point Gauss on
    /// each frame segment: the integrand has degree ≤ L ≤ 3).
    #[must_use]
    pub fn emission(&self, patch: u32, iv: Interval) -> Rgb {
        let p = &self.patches[patch as usize];
        if p.emission.iter().all(|v| *v == 0.0) {
            return ZERO;
        }
        let scale = &self.objects[p.object as usize].emission_scale;
        let fps = self.clock.fps;
        let mut c: Coeffs = [0.0; MAX_ORDER];
        if let Some(t) = self.clock.fixed {
            c[0] = lerp_track(scale, t, fps, |a, b, s| a + s * (b - a)).unwrap_or(1.0);
        } else if scale.len() <= 1 {
            c[0] = scale.first().copied().unwrap_or(1.0);
        } else {
            let (a, b) = self.clock.bounds(iv);
            let g = gauss_legendre(2);
            let mut t0 = a;
            while t0 < b {
                let t1 = (((t0 * fps).floor() + 1.0) / fps).min(b);
                for (s, w) in g.nodes.iter().zip(&g.weights) {
                    let t = t0 + s * (t1 - t0);
                    let v = lerp_track(scale, t, fps, |x, y, s| x + s * (y - x)).unwrap_or(1.0);
                    for i in 0..self.order {
                        c[i] += w * (t1 - t0) / (b - a) * v * phi(i, self.clock.s(iv, t));
                    }
                }
                if t1 <= t0 {
                    break;
                }
                t0 = t1;
            }
        }
        let mut out = ZERO;
        for ch in 0..3 {
            for i in 0..self.order {
                out[ch][i] = p.emission[ch] * c[i];
            }
        }
        out
    }

    /// Emitted radiance of patch `patch` at time t: Lₑ times the object's emission scale,
    /// interpolated linearly between frames.
    #[must_use]
    pub fn emission_at(&self, patch: u32, t: f64) -> [f64; 3] {
        let p = &self.patches[patch as usize];
        let scale = &self.objects[p.object as usize].emission_scale;
        let k = lerp_track(scale, t, self.clock.fps, |a, b, s| a + s * (b - a)).unwrap_or(1.0);
        p.emission.map(|v| v * k)
    }

    /// A proxy of all the light the scene emits at time t (channel means, W up to a common
    /// factor): the lights' [`LightTrack::power_at`] plus π·Lₑ·A of every emissive patch with
    /// area `areas[patch]`. A sun's power is counted over a quarter of the scene's area (the
    /// cross-section of a convex scene). What ε means over time is relative to this
    /// (`solve`'s brightness profile).
    #[must_use]
    pub fn emitted_power_at(&self, t: f64, areas: &[f64]) -> f64 {
        let total: f64 = areas.iter().sum();
        let lights: f64 = self
            .lights
            .iter()
            .map(|l| l.power_at(t, self.clock.fps, 0.25 * total))
            .sum();
        let emitters: f64 = (0..self.patches.len())
            .filter(|&p| self.patches[p].emission.iter().any(|v| *v != 0.0))
            .map(|p| {
                let e = self.emission_at(p as u32, t);
                std::f64::consts::PI * (e[0] + e[1] + e[2]) / 3.0 * areas[p]
            })
            .sum();
        lights + emitters
    }

    /// Swept world box of an element over an interval.
    pub fn element_box(&self, h: &Hierarchy, e: ElemId, iv: Interval) -> (DVec3, DVec3) {
        self.element_box_over(h, e, self.clock.bounds(iv))
    }

    /// The times a link over `iv` is evaluated at: [α, β], or the frozen time twice.
    fn span(&self, iv: Interval) -> (f64, f64) {
        match self.clock.fixed {
            Some(t) => (t, t),
            None => self.clock.bounds(iv),
        }
    }

    /// Swept world box of an element over the times [a, b].
    fn element_box_over(&self, h: &Hierarchy, e: ElemId, (a, b): (f64, f64)) -> (DVec3, DVec3) {
        let (lo, hi) = self.element_local_box(h, e);
        let motion = self.patches[h.get(e).patch as usize].motion;
        self.motions[motion as usize].bounds_over(lo, hi, a, b)
    }

    /// Box of an element in its object's own space.
    pub(crate) fn element_local_box(&self, h: &Hierarchy, e: ElemId) -> (DVec3, DVec3) {
        let el = h.get(e);
        let local = self.patches[el.patch as usize].place(&glam::DAffine3::IDENTITY);
        let (poly, n) = local.polygon(&el.region);
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for v in &poly[..n] {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        (lo, hi)
    }

    /// The precomputed swept world box of moving object `oi` over `iv` (None when static).
    fn swept_box(&self, oi: usize, iv: Interval) -> Option<(DVec3, DVec3)> {
        let levels = self.swept[oi].as_ref()?;
        let lvl = (iv.level as usize).min(levels.len() - 1);
        let idx = (iv.index >> (iv.level as usize - lvl)) as usize;
        Some(levels[lvl][idx])
    }

    /// Objects that may block a shadow ray inside `shaft` during `iv` (the faces `ends`
    /// excepted): see [`SceneVisibility::shaft_candidates`].
    pub(crate) fn candidates(
        &self,
        shaft: Shaft,
        iv: Interval,
        ends: [(u32, u32); 2],
    ) -> Occluders {
        let objects = self
            .visibility
            .shaft_candidates(&shaft, self.span(iv), ends, |oi| self.swept_box(oi, iv));
        Occluders { shaft, objects }
    }

    /// Whether every object in `objects` moves with `motion` (None: is static), so that it
    /// keeps its place relative to a link's ends that move that way.
    pub(crate) fn all_move_with(&self, objects: &[u32], motion: Option<u32>) -> bool {
        objects.iter().all(|&o| {
            let m = self.objects[o as usize].motion;
            match motion {
                None => self.motions[m as usize].is_static(),
                Some(mm) => m == mm,
            }
        })
    }

    /// A visibility snapshot at t for a link whose rays may meet only `occluders` (None: all
    /// objects), less the moving ones that are outside the shaft at t; None when nothing can
    /// block (every ray is visible and none is cast).
    fn snapshot(
        &self,
        t: f64,
        occluders: Option<&Occluders>,
    ) -> Option<Box<dyn VisibilityAt + '_>> {
        match occluders {
            None => Some(self.visibility.at(t)),
            Some(o) if o.objects.is_empty() => None,
            Some(o) => self.visibility.at_objects(t, &o.objects, &o.shaft),
        }
    }

    /// DESIGN.md §5: a link whose two ends move together (or are both static) and whose shaft
    /// no other motion can enter during the interval has a time-constant kernel. `candidates` are
    /// the objects that may meet the shaft of the two ends' swept boxes over the interval
    /// ([`Self::candidates`]: static ones tested through their BVH, moving ones by their swept
    /// box); the kernel is constant when every candidate moves with the ends. Static objects
    /// count as another motion for two ends that move together.
    fn kernel_constant(&self, h: &Hierarchy, k: ElemId, l: ElemId, candidates: &[u32]) -> bool {
        if self.clock.fixed.is_some() {
            return true;
        }
        if !self.skip_constant {
            return false;
        }
        match self.common_motion(h, k, l) {
            Some(m) => self.all_move_with(candidates, m),
            None => false,
        }
    }

    /// DESIGN.md §5 for two ends that move together with a moving motion m while static objects
    /// meet the world shaft swept over the interval: the kernel is still constant at every time
    /// node of the link's quadrature when, at each node t, no static candidate meets the ends'
    /// shaft placed at t (the shaft is fixed in m's frame), and every moving candidate moves
    /// with m. Exact for the quadrature: the kernel is evaluated only at those nodes.
    fn clear_in_moving_frame(
        &self,
        h: &Hierarchy,
        k: ElemId,
        l: ElemId,
        candidates: &[u32],
        dom: Interval,
    ) -> bool {
        let Some(Some(m)) = self.common_motion(h, k, l) else {
            return false;
        };
        let mut statics = Vec::new();
        for &o in candidates {
            let om = self.objects[o as usize].motion;
            if om == m {
                continue;
            }
            if !self.motions[om as usize].is_static() {
                return false;
            }
            statics.push(o);
        }
        let local = Shaft::new(self.element_local_box(h, k), self.element_local_box(h, l));
        let (pk, pl) = (
            &self.patches[h.get(k).patch as usize],
            &self.patches[h.get(l).patch as usize],
        );
        let ends = [(pk.object, pk.face), (pl.object, pl.face)];
        self.clock
            .nodes(dom, &self.time_rule, 4.0, 8)
            .iter()
            .all(|&(t, _)| {
                let frame_from_world = self.motions[m as usize].at(t).inverse();
                statics.iter().all(|&o| {
                    let world_from_o = self.motions[self.objects[o as usize].motion as usize].at(t);
                    let shaft = local.in_object_space(&(frame_from_world * world_from_o));
                    !self.visibility.object_meets(o, &shaft, ends)
                })
            })
    }

    /// The motion both ends of a link share: Some(None) when both are static, Some(Some(m))
    /// when both move with motion m, None when they move apart.
    fn common_motion(&self, h: &Hierarchy, k: ElemId, l: ElemId) -> Option<Option<u32>> {
        let (mk, ml) = (
            self.patches[h.get(k).patch as usize].motion,
            self.patches[h.get(l).patch as usize].motion,
        );
        let (sk, sl) = (
            self.motions[mk as usize].is_static(),
            self.motions[ml as usize].is_static(),
        );
        if sk && sl {
            Some(None)
        } else if mk == ml {
            Some(Some(mk))
        } else {
            None
        }
    }

    /// Whether the two elements can never exchange light: they move together and one lies
    /// entirely behind the other's plane (or they are coplanar).
    #[must_use]
    pub fn never_facing(&self, h: &Hierarchy, k: ElemId, l: ElemId) -> bool {
        let (pk, pl) = (h.get(k).patch, h.get(l).patch);
        if pk == pl {
            return true;
        }
        if self.patches[pk as usize].motion != self.patches[pl as usize].motion
            || self.patches[pk as usize].two_sided
            || self.patches[pl as usize].two_sided
        {
            return false;
        }
        let t = self.clock.mid(Interval::ROOT);
        let (fk, fl) = (self.place(pk, t), self.place(pl, t));
        let behind = |f: &PlacedFace, g: &PlacedFace| {
            let scale = (g.p[1] - g.p[0]).length().max((f.p[1] - f.p[0]).length());
            (0..g.n as usize).all(|i| f.normal.dot(g.p[i] - f.p[0]) <= 1e-9 * scale)
        };
        behind(&fk, &fl) || behind(&fl, &fk)
    }

    /// Point-to-element form factor with visibility: F_{dx→P_l} · (fraction of shadow rays from x
    /// to the emitter's sample points that are unblocked).
    pub fn point_to_element(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
        vis: &dyn VisibilityAt,
    ) -> f64 {
        let mut cast = 0u64;
        let f = self.point_to_element_with(
            x,
            n,
            recv_patch,
            emitter,
            region,
            emit_patch,
            &mut |a, b, ignore| {
                cast += 1;
                vis.visible(a, b, ignore)
            },
        );
        self.rays.fetch_add(cast, Ordering::Relaxed);
        f
    }

    /// [`Self::point_to_element`] with the shadow-ray verdict given by `visible(x, y, ends)`
    /// (which counts the rays it casts), called for each emitter sample point in order.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn point_to_element_with(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
        visible: &mut dyn FnMut(DVec3, DVec3, [(u32, u32); 2]) -> bool,
    ) -> f64 {
        let f = self.unoccluded_factor(x, n, recv_patch, emitter, region, emit_patch);
        if f <= 0.0 {
            return 0.0;
        }
        f * self.visible_fraction(x, n, recv_patch, emitter, region, emit_patch, visible)
    }

    /// Lambert's point-to-polygon form factor F(x, n → P_l) without visibility (both
    /// hemispheres for a two-sided receiver).
    pub(crate) fn unoccluded_factor(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
    ) -> f64 {
        let (poly, count) = emitter.polygon(region);
        let (rp, ep) = (
            &self.patches[recv_patch as usize],
            &self.patches[emit_patch as usize],
        );
        let mut f = point_to_polygon(x, n, &poly[..count], emitter.normal, ep.two_sided);
        if rp.two_sided {
            // A thin two-sided receiver gathers from both hemispheres.
            f += point_to_polygon(x, -n, &poly[..count], emitter.normal, ep.two_sided);
        }
        f
    }

    /// Visible fraction of emitter region P_l from x, V(x) = Σ_j w_j k(x, y_j) v(x, y_j) /
    /// Σ_j w_j k(x, y_j) over the emitter's visibility rule y_j, with k = cosθ_x cosθ_y / r⁴
    /// the point-to-point kernel (per unit area, up to π) and v the shadow-ray verdict.
    ///
    /// Weighting by k rather than by area alone: from a receiver point near a large emitter
    /// the nearby part carries most of F, and occluders mostly stand away from it, so an
    /// area-weighted fraction came out systematically low (on the Cornell box the boxes'
    /// indirect light rose 8–15 % at the default threshold when this changed). Where every
    /// sample is at a grazing angle (Σ k = 0) the area weights are used.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn visible_fraction(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
        visible: &mut dyn FnMut(DVec3, DVec3, [(u32, u32); 2]) -> bool,
    ) -> f64 {
        let rule = self.vis_rule(region);
        let (rp, ep) = (
            &self.patches[recv_patch as usize],
            &self.patches[emit_patch as usize],
        );
        let ignore = [(rp.object, rp.face), (ep.object, ep.face)];
        // Where the receiver's tangent plane cuts the emitter, only the part in front of it
        // carries F, so that part is sampled (the whole region's points may all lie behind).
        let cut = if rp.two_sided {
            None
        } else {
            let (poly, count) = emitter.polygon(region);
            crate::geometry::front_part(&poly[..count], x, n)
        };
        let (mut seen_k, mut total_k, mut seen_w) = (0.0, 0.0, 0.0);
        let mut add = |y: DVec3, w: f64| {
            let d = y - x;
            let r2 = d.length_squared();
            let cos_x = if rp.two_sided {
                n.dot(d).abs()
            } else {
                n.dot(d).max(0.0)
            };
            let cos_y = if ep.two_sided {
                emitter.normal.dot(d).abs()
            } else {
                (-emitter.normal.dot(d)).max(0.0)
            };
            let k = if r2 > 0.0 {
                w * cos_x * cos_y / (r2 * r2)
            } else {
                0.0
            };
            total_k += k;
            if visible(x, y, ignore) {
                seen_k += k;
                seen_w += w;
            }
        };
        match &cut {
            Some(part) => {
                for (y, w) in crate::geometry::polygon_samples(part, &self.tri_vis) {
                    add(y, w);
                }
            }
            None => {
                for (y, w) in emitter.sample_points(region, rule) {
                    add(y, w);
                }
            }
        }
        if total_k > 0.0 && total_k.is_finite() {
            seen_k / total_k
        } else {
            seen_w
        }
    }

    /// Visibility sample points of a receiver region: a jittered 3×3 stratification of the
    /// region (of the unit square folded onto the triangle for a triangle region), with equal
    /// weights. The jitter is a hash of the patch, the region and the stratum, so the points
    /// are fixed in the face's own frame: the same at every time node and for any thread count.
    ///
    /// Visibility is discontinuous over the receiver, and a Gauss rule puts a fixed, unequal
    /// weight on each node: the 3×3 rule's centre node carries 20 % of the element, so an
    /// occluder over the middle of an element (the Cornell light, 1 mm below the ceiling's
    /// centre, covers 4 % of it) blocked 20 % of every coarse link to that element (with the
    /// emitters refined, the ceiling came out 17 % darker on the Gauss nodes than on 4×4 cells
    /// of them). Equal weights at stratified points bound a single verdict's share by 1/9 and
    /// are unbiased over occluder positions.
    fn visibility_points(&self, face: &PlacedFace, patch: u32, region: &Region) -> Vec<DVec3> {
        let corners = region.corners();
        let mut seed = u64::from(patch).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        for c in &corners {
            seed = splitmix64(seed ^ c[0].to_bits());
            seed = splitmix64(seed ^ c[1].to_bits());
        }
        let m = 3;
        let mut out = Vec::with_capacity(m * m);
        for i in 0..m {
            for j in 0..m {
                let h = splitmix64(seed ^ ((i * m + j) as u64));
                let ja = (h >> 11) as f64 / (1u64 << 53) as f64;
                let jb = (splitmix64(h) >> 11) as f64 / (1u64 << 53) as f64;
                let (mut a, mut b) = ((i as f64 + ja) / m as f64, (j as f64 + jb) / m as f64);
                if region.is_tri() && a + b > 1.0 {
                    (a, b) = (1.0 - a, 1.0 - b);
                }
                out.push(face.point(region.to_face(a, b)));
            }
        }
        out
    }

    /// Mean over the receiver region of the point-to-element form factor at time t:
    /// (1/|P_k|) ∫_{P_k} ∫_{P_l} k dq dp, estimated as F̄₀ · V̄ with
    ///
    /// F̄₀ = Σ_g w_g F(x_g) (the unoccluded factor at the receiver's Gauss points, exact to
    /// the rule's order), V̄ = Σ_u F(x_u) V(x_u) / Σ_u F(x_u) (the F-weighted visible fraction at
    /// the stratified visibility points x_u of [`Self::visibility_points`]).
    ///
    /// Unoccluded (V ≡ 1) this is F̄₀ exactly, so closed forms and closed-box balances keep
    /// their accuracy; only the discontinuous factor is sampled with equal weights. Shadow rays
    /// through `rays`, 9 receiver points × the emitter's visibility rule per call.
    fn mean_form_factor(
        &self,
        h: &Hierarchy,
        k: ElemId,
        l: ElemId,
        t: f64,
        rays: &mut LinkRays<'_>,
    ) -> f64 {
        let (ek, el) = (h.get(k), h.get(l));
        let (fk, fl) = (self.place(ek.patch, t), self.place(el.patch, t));
        let dist = region_distance(&fk, &ek.region, &fl, &el.region);
        let parallel = fk.normal.dot(fl.normal) < -0.999;
        let unocc =
            |x: DVec3| self.unoccluded_factor(x, fk.normal, ek.patch, &fl, &el.region, el.patch);
        let pts = self.receiver_points(&fk, &ek.region, dist, parallel);
        let g0: f64 = pts.iter().map(|&(x, w)| w * unocc(x)).sum();
        if g0 <= 0.0 {
            return 0.0;
        }
        let vis = rays.begin(t);
        let (mut num, mut den) = (0.0, 0.0);
        for x in self.visibility_points(&fk, ek.patch, &ek.region) {
            let f = unocc(x);
            if f <= 0.0 {
                continue;
            }
            den += f;
            num += f * self.visible_fraction(
                x,
                fk.normal,
                ek.patch,
                &fl,
                &el.region,
                el.patch,
                &mut |a, b, ends| rays.visible(vis.as_deref(), a, b, ends),
            );
        }
        let g = if den > 0.0 {
            g0 * num / den
        } else {
            // No visibility point sees the emitter (a sliver of it above the receiver's
            // horizon): fall back to the Gauss points with their own verdicts.
            pts.iter()
                .map(|&(x, w)| {
                    w * self.point_to_element_with(
                        x,
                        fk.normal,
                        ek.patch,
                        &fl,
                        &el.region,
                        el.patch,
                        &mut |a, b, ends| rays.visible(vis.as_deref(), a, b, ends),
                    )
                })
                .sum()
        };
        rays.end();
        g
    }

    /// The interaction matrix of seed eq. 6 and the oracle's control values for receiver k and
    /// emitter l. Time integration runs over T_k ∩ T_l with the settings' Gauss rule, so
    /// reciprocity A_k|T_k| I_kl = A_l|T_l| I_lkᵀ holds for any nested pair.
    ///
    /// DESIGN.md §5: the shaft of the two ends' swept boxes over T_k ∩ T_l decides both skips —
    /// the kernel is time-constant when nothing moving differently from the ends may enter it
    /// ([`Self::kernel_constant`]), and with shaft culling the shadow rays are tested against the
    /// objects that may enter it only (none cast when there are none). Culling never changes a
    /// ray's verdict, so the matrix and control values are bit-identical with it off.
    #[must_use]
    pub fn element_transfer(&self, h: &Hierarchy, k: ElemId, l: ElemId) -> ElementTransfer {
        self.interactions.fetch_add(1, Ordering::Relaxed);
        let (ek, el) = (h.get(k), h.get(l));
        let Some(dom) = ek.interval.intersect(el.interval) else {
            return ElementTransfer {
                matrix: [[0.0; MAX_ORDER]; MAX_ORDER],
                control: Vec::new(),
                constant: true,
            };
        };
        let share = if self.clock.fixed.is_some() {
            1.0
        } else {
            0.5f64.powi(i32::from(dom.level) - i32::from(ek.interval.level))
        };
        let (rp, ep) = (
            &self.patches[ek.patch as usize],
            &self.patches[el.patch as usize],
        );
        let ends = [(rp.object, rp.face), (ep.object, ep.face)];
        let wants_constant = self.skip_constant
            && self.clock.fixed.is_none()
            && self.common_motion(h, k, l).is_some();
        let link_candidates = |iv: Interval| {
            let span = self.span(iv);
            let (bk, bl) = (
                self.element_box_over(h, k, span),
                self.element_box_over(h, l, span),
            );
            let mut shaft = Shaft::new(bk, bl);
            self.cut_by_end_plane(&mut shaft, h, k, bl, span);
            self.cut_by_end_plane(&mut shaft, h, l, bk, span);
            let mut occ = self.candidates(shaft, iv, ends);
            self.drop_own_translating_object(&mut occ, h, k, bl, span, ends);
            self.drop_own_translating_object(&mut occ, h, l, bk, span, ends);
            occ
        };
        let candidates = (self.shaft_culling || wants_constant).then(|| link_candidates(dom));
        let constant = self.clock.fixed.is_some()
            || (wants_constant
                && candidates.as_ref().is_some_and(|c| {
                    self.kernel_constant(h, k, l, &c.objects)
                        || self.clear_in_moving_frame(h, k, l, &c.objects, dom)
                }));
        let occluders = if self.shaft_culling {
            candidates.as_ref()
        } else {
            None
        };
        let static_ends = self.common_motion(h, k, l) == Some(None);
        let mut rays = LinkRays::new(self, occluders, static_ends);
        let g_const = if constant {
            Some(self.mean_form_factor(h, k, l, self.clock.mid(dom), &mut rays))
        } else {
            None
        };
        let mut m = [[0.0; MAX_ORDER]; MAX_ORDER];
        for (t, w) in self.clock.nodes(dom, &self.time_rule, 4.0, 8) {
            let g = g_const.unwrap_or_else(|| self.mean_form_factor(h, k, l, t, &mut rays));
            if g == 0.0 {
                continue;
            }
            let (sk, sl) = (self.clock.s(ek.interval, t), self.clock.s(el.interval, t));
            for i in 0..self.order {
                for j in 0..self.order {
                    m[i][j] += share * w * phi(i, sk) * phi(j, sl) * g;
                }
            }
        }
        // Oracle control values on the receiver's interval.
        let times = if constant {
            vec![self.clock.mid(ek.interval)]
        } else {
            self.clock.control_times(ek.interval)
        };
        let pts = self.control_points(&ek.region);
        let mut control = vec![0f32; pts.len() * times.len()];
        // The control times span T_k, which may be longer than T_k ∩ T_l: then they need the
        // shaft over T_k.
        let wide;
        let control_occluders = if dom == ek.interval || !self.shaft_culling {
            occluders
        } else {
            wide = link_candidates(ek.interval);
            Some(&wide)
        };
        let mut rays = LinkRays::new(self, control_occluders, static_ends);
        for (m_i, &t) in times.iter().enumerate() {
            let (fk, fl) = (self.place(ek.patch, t), self.place(el.patch, t));
            let vis = rays.begin(t);
            for (c, ab) in pts.iter().enumerate() {
                let x = fk.point(ek.region.to_face(ab[0], ab[1]));
                control[c * times.len() + m_i] = self.point_to_element_with(
                    x,
                    fk.normal,
                    ek.patch,
                    &fl,
                    &el.region,
                    el.patch,
                    &mut |a, b, ends| rays.visible(vis.as_deref(), a, b, ends),
                ) as f32;
            }
            rays.end();
        }
        ElementTransfer {
            matrix: m,
            control,
            constant,
        }
    }

    /// Final gather (seed §4: output at points): the form factor from point x (normal n) of
    /// receiving patch `recv_patch` to element `l` at time t, F(x → P_l) · V(x), with every
    /// object as a possible occluder (`vis`, a snapshot of the scene at t).
    #[must_use]
    pub fn point_from_element(
        &self,
        h: &Hierarchy,
        recv_patch: u32,
        x: DVec3,
        n: DVec3,
        l: ElemId,
        t: f64,
        vis: &dyn VisibilityAt,
    ) -> f64 {
        let el = h.get(l);
        let fl = self.place(el.patch, t);
        self.point_to_element(x, n, recv_patch, &fl, &el.region, el.patch, vis)
    }

    /// Final gather through an emitter's subtree: the radiance element `l` and its
    /// descendants send to point x (normal n) of patch `recv_patch` at time t,
    ///
    /// G(x, l) = B_l(t) F(x → P_l) V(x, P_l)        when ρ_max F(x → P_l) ΔB_l(t) ≤ tol,
    /// G(x, l) = Σ_c G(x, c)                          over l's space children otherwise,
    ///
    /// where ΔB_l(t) = maxᶜ |B_c(t) − B_l(t)| is how far l's children stray from its mean (a
    /// time split descends into the half holding t). The link that reads l was accepted by the
    /// oracle for l's mean over its whole receiver; at one point, a refined emitter's detail
    /// matters where it subtends much (a floor element under a lamp seen from the box standing
    /// on it), and this reads that detail wherever the point-to-element factor makes it
    /// exceed `tol`. `tol = ∞` gives `B_l F V` (the element's mean).
    #[allow(clippy::too_many_arguments)]
    #[must_use]
    pub fn point_from_subtree(
        &self,
        h: &Hierarchy,
        recv_patch: u32,
        x: DVec3,
        n: DVec3,
        l: ElemId,
        t: f64,
        vis: &dyn VisibilityAt,
        tol: f64,
        rho_max: f64,
    ) -> [f64; 3] {
        let el = h.get(l);
        match el.children {
            Children::Time(ids) => {
                let c = ids[el.interval.child_of(t, self.clock.duration)];
                return self.point_from_subtree(h, recv_patch, x, n, c, t, vis, tol, rho_max);
            }
            Children::Space(ids) if tol.is_finite() => {
                let fl = self.place(el.patch, t);
                let f0 = self.unoccluded_factor(x, n, recv_patch, &fl, &el.region, el.patch);
                if f0 <= 0.0 {
                    return [0.0; 3];
                }
                let b = self.eval(h, l, t);
                let spread = ids
                    .iter()
                    .map(|&c| {
                        let bc = self.eval(h, c, t);
                        (0..3).map(|ch| (bc[ch] - b[ch]).abs()).fold(0.0, f64::max)
                    })
                    .fold(0.0, f64::max);
                if rho_max * f0 * spread > tol {
                    let mut out = [0.0; 3];
                    for c in ids {
                        let g =
                            self.point_from_subtree(h, recv_patch, x, n, c, t, vis, tol, rho_max);
                        for ch in 0..3 {
                            out[ch] += g[ch];
                        }
                    }
                    return out;
                }
                // Read as its mean: B_l F V with the factor just computed.
                let mut cast = 0u64;
                let v = self.visible_fraction(
                    x,
                    n,
                    recv_patch,
                    &fl,
                    &el.region,
                    el.patch,
                    &mut |a, y, ends| {
                        cast += 1;
                        vis.visible(a, y, ends)
                    },
                );
                self.rays.fetch_add(cast, Ordering::Relaxed);
                let f = f0 * v;
                return b.map(|c| c * f);
            }
            _ => {}
        }
        let f = self.point_from_element(h, recv_patch, x, n, l, t, vis);
        self.eval(h, l, t).map(|v| v * f)
    }

    /// For an end `e` on an object that only translates during the span (its swept box makes it
    /// a candidate of every link it ends), test the object's own other faces in its own space,
    /// where e stands still and the other end stays within its world box `other` less the
    /// object's translations over the span: the shaft between the two there, cut by e's plane,
    /// contains every shadow segment at every time of the span. The object is dropped from the
    /// candidates when none of its other faces can meet it (DESIGN.md §5).
    fn drop_own_translating_object(
        &self,
        occ: &mut Occluders,
        h: &Hierarchy,
        e: ElemId,
        other: (DVec3, DVec3),
        span: (f64, f64),
        ends: [(u32, u32); 2],
    ) {
        let el = h.get(e);
        let p = &self.patches[el.patch as usize];
        let motion = &self.motions[p.motion as usize];
        if motion.is_static()
            || span.0 == span.1
            || !motion.is_translation()
            || !occ.objects.contains(&p.object)
        {
            return;
        }
        let (t_lo, t_hi) = motion.bounds_over(DVec3::ZERO, DVec3::ZERO, span.0, span.1);
        let local = p.place(&glam::DAffine3::IDENTITY);
        let (poly, n) = local.polygon(&el.region);
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for v in &poly[..n] {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        let other_local = (other.0 - t_hi, other.1 - t_lo);
        let mut shaft = Shaft::new((lo, hi), other_local);
        let flatness = poly[..n]
            .iter()
            .map(|q| local.normal.dot(*q - poly[0]).abs())
            .fold(0.0, f64::max);
        shaft.cut_by_end_plane(
            local.normal,
            poly[0],
            flatness,
            other_local,
            self.visibility.trim,
        );
        if !self.visibility.object_meets(p.object, &shaft, ends) {
            occ.objects.retain(|&o| o != p.object);
        }
    }

    /// [`Shaft::cut_by_end_plane`] for element `e` as one end of a link whose other end stays in
    /// `other` over `span`, when e does not move during the span.
    fn cut_by_end_plane(
        &self,
        shaft: &mut Shaft,
        h: &Hierarchy,
        e: ElemId,
        other: (DVec3, DVec3),
        span: (f64, f64),
    ) {
        let el = h.get(e);
        let motion = &self.motions[self.patches[el.patch as usize].motion as usize];
        if !(motion.is_static() || span.0 == span.1) {
            return;
        }
        let f = self.place(el.patch, span.0);
        let (poly, n) = f.polygon(&el.region);
        let flatness = poly[..n]
            .iter()
            .map(|p| f.normal.dot(*p - poly[0]).abs())
            .fold(0.0, f64::max);
        shaft.cut_by_end_plane(f.normal, poly[0], flatness, other, self.visibility.trim);
    }

    /// Whether an interval can still be halved.
    #[must_use]
    pub fn can_split_time(&self, iv: Interval) -> bool {
        self.clock.fixed.is_none() && iv.level < self.clock.max_level
    }

    /// Evaluate the coefficients of an element at time t (per channel).
    #[must_use]
    pub fn eval(&self, h: &Hierarchy, e: ElemId, t: f64) -> [f64; 3] {
        let el = h.get(e);
        let s = self.clock.s(el.interval, t);
        let mut out = [0.0; 3];
        for ch in 0..3 {
            out[ch] = (0..self.order).map(|i| el.b[ch][i] * phi(i, s)).sum();
        }
        out
    }

    /// Area of a region of a patch at the middle of an interval.
    #[must_use]
    pub fn region_area(&self, patch: u32, region: &Region, iv: Interval) -> f64 {
        self.place(patch, self.clock.mid(iv)).region_area(region)
    }
}
