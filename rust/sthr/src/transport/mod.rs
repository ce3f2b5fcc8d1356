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

mod clock;
mod kernel;
mod lights;
mod occluders;
mod point_query;
pub use clock::{Clock, CONTROL_TIMES};
pub use kernel::ElementTransfer;
pub(crate) use lights::splitmix64;
pub use lights::{LightTrack, LightTransfer, ENV_DIRECTIONS, ENV_RINGS, ENV_WEDGES, SPHERE_RAYS};
pub(crate) use occluders::{LinkRays, Occluders};
pub use point_query::LeafShape;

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

/// A quad region's receiver cells: breakpoints in [0, 1] along u and along v
/// ([`Transport::receiver_cells`]).
pub(crate) type CellBreaks = (Vec<f64>, Vec<f64>);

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
    /// Placements of the faces of static objects (the same at every time), by patch.
    placed_static: Vec<Option<PlacedFace>>,
    /// Corner mean and radius (largest corner distance from it) of each static whole face.
    shape_static: Vec<Option<(DVec3, f64)>>,
    /// Shadow rays cast.
    pub rays: AtomicU64,
    /// Interaction matrices computed.
    pub interactions: AtomicU64,
}

/// Corner mean x̄ = (1/n) Σᵢ pᵢ of a placed whole face and its radius max |pᵢ − x̄|.
fn whole_shape(f: &PlacedFace, n: usize) -> (DVec3, f64) {
    let (poly, n) = f.polygon(&Region::whole(n));
    let c = poly[..n].iter().copied().sum::<DVec3>() / n as f64;
    let r = poly[..n]
        .iter()
        .map(|q| (*q - c).length())
        .fold(0.0, f64::max);
    (c, r)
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
                    shown: obj.shown(fi),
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
        // Objects that block nothing (`Object::occludes`) have no faces to hit.
        let blocking = patches
            .iter()
            .filter(|p| scene.objects[p.object as usize].occludes);
        let visibility = SceneVisibility::new(blocking, motions.clone(), scene.objects.len());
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
        let placed_static = patches
            .iter()
            .map(|p| {
                let m = &motions[p.motion as usize];
                m.is_static().then(|| p.place(&m.at(0.0)))
            })
            .collect::<Vec<Option<PlacedFace>>>();
        let shape_static = placed_static
            .iter()
            .zip(&patches)
            .map(|(f, p)| f.map(|f| whole_shape(&f, p.n as usize)))
            .collect();
        Transport {
            placed_static,
            shape_static,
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

    /// Corner mean x̄ and radius max |pᵢ − x̄| of the whole face of `patch` at time t.
    #[must_use]
    pub fn whole_shape(&self, patch: u32, t: f64) -> (DVec3, f64) {
        if let Some(Some(s)) = self.shape_static.get(patch as usize) {
            return *s;
        }
        let p = &self.patches[patch as usize];
        whole_shape(&self.place(patch, t), p.n as usize)
    }

    /// Whether `patch` never moves (its placement is the same at every time).
    #[must_use]
    pub fn patch_static(&self, patch: u32) -> bool {
        matches!(self.placed_static.get(patch as usize), Some(Some(_)))
    }

    /// The face of `patch` placed at time t.
    #[must_use]
    pub fn place(&self, patch: u32, t: f64) -> PlacedFace {
        if let Some(Some(f)) = self.placed_static.get(patch as usize) {
            return *f;
        }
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
        let cells = self.receiver_cells(face, region, dist, facing_parallel);
        self.receiver_points_in(face, region, cells.as_ref())
    }

    /// The cell breakpoints in [0, 1] along u and v of [`Self::receiver_points`] (None for a
    /// triangle region, which takes the rule whole).
    pub(crate) fn receiver_cells(
        &self,
        face: &PlacedFace,
        region: &Region,
        dist: f64,
        facing_parallel: bool,
    ) -> Option<CellBreaks> {
        if region.is_tri() {
            return None;
        }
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
        Some((breaks(lu, lv), breaks(lv, lu)))
    }

    /// [`Self::receiver_points`] on the cells of [`Self::receiver_cells`].
    pub(crate) fn receiver_points_in(
        &self,
        face: &PlacedFace,
        region: &Region,
        cells: Option<&CellBreaks>,
    ) -> Vec<(DVec3, f64)> {
        let rule = self.rule(region);
        let (Region::Quad { u0, u1, v0, v1 }, Some((bu, bv))) = (*region, cells) else {
            return face.sample_points(region, rule).collect();
        };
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
            c[0] = self.emission_scale_at(p.object as usize, t);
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
                    let v = self.emission_scale_at(p.object as usize, t);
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

    /// An object's `emission_scale` at time t ([`lights::strength_scalar`]; 1 without a
    /// track).
    fn emission_scale_at(&self, object: usize, t: f64) -> f64 {
        lights::strength_scalar(&self.objects[object].emission_scale, t, self.clock.fps)
            .unwrap_or(1.0)
    }

    /// Emitted radiance of patch `patch` at time t: Lₑ times the object's emission scale,
    /// interpolated linearly between frames.
    #[must_use]
    pub fn emission_at(&self, patch: u32, t: f64) -> [f64; 3] {
        let p = &self.patches[patch as usize];
        let k = self.emission_scale_at(p.object as usize, t);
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
