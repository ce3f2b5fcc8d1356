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

/// A light with its tracks, evaluated at any t by linear interpolation between frames.
#[derive(Debug, Clone)]
pub struct LightTrack {
    kind: LightKind,
    position: Vec<DVec3>,
    direction: Vec<DVec3>,
    /// colour × intensity per frame.
    rgb: Vec<[f64; 3]>,
    cone_cos: f64,
    smooth: f64,
    /// Radius of a point or spot light's sphere (0: a point): soft shadows
    /// ([`Transport::sphere_fraction`]).
    radius: f64,
    /// True when nothing about the light changes over time.
    pub constant: bool,
    /// True when the light never emits.
    pub dark: bool,
}

fn lerp_track<T: Copy>(v: &[T], t: f64, fps: f64, f: impl Fn(T, T, f64) -> T) -> Option<T> {
    match v.len() {
        0 => None,
        1 => Some(v[0]),
        n => {
            let u = (t * fps).max(0.0);
            let i = (u.floor() as usize).min(n - 2);
            let s = (u - i as f64).min(1.0);
            Some(f(v[i], v[i + 1], s))
        }
    }
}

impl LightTrack {
    fn new(l: &crate::scene::Light) -> Self {
        let n = l.color.len().max(l.intensity.len());
        let rgb: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let c = crate::scene::track(&l.color, i).unwrap_or([1.0; 3]);
                let s = crate::scene::track(&l.intensity, i).unwrap_or(0.0);
                [c[0] * s, c[1] * s, c[2] * s]
            })
            .collect();
        let dir: Vec<DVec3> = l
            .direction
            .iter()
            .map(|d| DVec3::from_array(*d).normalize())
            .collect();
        let pos: Vec<DVec3> = l.position.iter().map(|p| DVec3::from_array(*p)).collect();
        let all_same = |v: &[DVec3]| v.windows(2).all(|w| w[0] == w[1]);
        let (cone_cos, smooth) = match l.kind {
            LightKind::Spot { cone_angle, blend } => {
                let c = (cone_angle / 2.0).cos();
                (c, (1.0 - c) * blend)
            }
            _ => (-1.0, 0.0),
        };
        LightTrack {
            kind: l.kind,
            constant: all_same(&pos) && all_same(&dir) && rgb.windows(2).all(|w| w[0] == w[1]),
            dark: rgb.iter().all(|c| c.iter().all(|v| *v <= 0.0)),
            position: pos,
            direction: dir,
            rgb,
            cone_cos,
            smooth,
            radius: match l.kind {
                LightKind::Point | LightKind::Spot { .. } => l.radius,
                _ => 0.0,
            },
        }
    }

    /// The light's colour × intensity, position and direction at time t (linear between
    /// frames; the direction renormalised), computed once per time node and shared by all the
    /// receiver points evaluated at that time. `None` without a colour track; a track the
    /// light's kind does not use may be absent.
    fn state(&self, t: f64, fps: f64) -> Option<LightState> {
        let rgb = lerp_track(&self.rgb, t, fps, |a, b, s| {
            [
                a[0] + s * (b[0] - a[0]),
                a[1] + s * (b[1] - a[1]),
                a[2] + s * (b[2] - a[2]),
            ]
        })?;
        let position = match self.kind {
            LightKind::Sun | LightKind::Environment => None,
            _ => lerp_track(&self.position, t, fps, |a, b, s| a.lerp(b, s)),
        };
        let direction = match self.kind {
            LightKind::Point | LightKind::Environment => None,
            _ => lerp_track(&self.direction, t, fps, |a, b, s| a.lerp(b, s).normalize()),
        };
        Some(LightState {
            rgb,
            position,
            direction,
        })
    }

    /// A proxy of the light's emitted power at time t (channel mean), for the brightness
    /// profile of [`Transport::emitted_power_at`]: 4π·I for a point or spot light,
    /// E_sun·`sun_area` for a sun, and π·L·4·`sun_area` for an environment (a convex scene of
    /// area A = 4·`sun_area` under a sky of radiance L receives E = πL everywhere, π·L·A).
    #[must_use]
    pub fn power_at(&self, t: f64, fps: f64, sun_area: f64) -> f64 {
        let Some(st) = self.state(t, fps) else {
            return 0.0;
        };
        let mean = (st.rgb[0] + st.rgb[1] + st.rgb[2]) / 3.0;
        match self.kind {
            LightKind::Sun => mean * sun_area,
            LightKind::Environment => mean * std::f64::consts::PI * 4.0 * sun_area,
            _ => mean * 4.0 * std::f64::consts::PI,
        }
    }

    /// Irradiance over π (the radiosity-kernel "gathered" value, per channel) at x with normal n,
    /// without visibility, and the point a shadow ray must reach, for the light in state `st`.
    ///
    /// Point: E = I cosθ / r²; spot: the same times Blender's cone mask
    /// smoothstep((cos α − cos(θ_c/2)) / ((1 − cos(θ_c/2))·blend)); sun: E = E_sun·cosθ;
    /// environment: E = πL, the unoccluded hemisphere, with the ray to the zenith x + n·far
    /// (its visibility is not one ray but [`Transport::sky_fraction`]'s estimate, taken by
    /// [`Transport::light_with`]).
    fn gathered_from(
        &self,
        st: &LightState,
        x: DVec3,
        n: DVec3,
        far: f64,
    ) -> Option<([f64; 3], DVec3)> {
        let rgb = st.rgb;
        let (factor, target) = match self.kind {
            LightKind::Sun => {
                let d = st.direction?;
                let c = n.dot(-d);
                if c <= 0.0 {
                    return None;
                }
                (c, x - d * far)
            }
            LightKind::Point | LightKind::Spot { .. } => {
                let p = st.position?;
                let d = p - x;
                let r2 = d.length_squared();
                if r2 <= 0.0 {
                    return None;
                }
                let r = r2.sqrt();
                let c = n.dot(d) / r;
                if c <= 0.0 {
                    return None;
                }
                let mut f = c / r2;
                if let LightKind::Spot { .. } = self.kind {
                    let dir = st.direction?;
                    let ca = dir.dot(-d / r);
                    if ca <= self.cone_cos {
                        return None;
                    }
                    if self.smooth > 0.0 {
                        let u = ((ca - self.cone_cos) / self.smooth).min(1.0);
                        f *= u * u * (3.0 - 2.0 * u);
                    }
                }
                (f, p)
            }
            LightKind::Environment => return Some((rgb, x + n * far)),
        };
        let k = factor / std::f64::consts::PI;
        Some(([rgb[0] * k, rgb[1] * k, rgb[2] * k], target))
    }

    /// Whether the light in state `st` certainly reaches no point of the convex polygon `poly`
    /// (normal `n`), so that [`Self::gathered_from`] would return `None` at each of them:
    /// a one-sided receiver whose plane has the point or spot light (or faces away from the
    /// sun) strictly behind it, n·(p − x) < 0 for every x of the plane, or a polygon outside
    /// the spot's cone with the margin of its bounding sphere (centre c, radius R): the angle
    /// between the spot's axis and c − p, less asin(R / |c − p|), exceeds the cone's half
    /// angle. Both tests leave a margin of 1e-9, so a point they skip is one the full
    /// evaluation would give zero. An environment reaches every receiver (never skipped).
    fn misses(&self, st: &LightState, poly: &[DVec3], n: DVec3, two_sided: bool) -> bool {
        let Some(&first) = poly.first() else {
            return true;
        };
        match self.kind {
            LightKind::Environment => false,
            LightKind::Sun => !two_sided && st.direction.is_some_and(|d| n.dot(-d) < -1e-9),
            LightKind::Point | LightKind::Spot { .. } => {
                let Some(p) = st.position else {
                    return true;
                };
                if !two_sided && n.dot(p - first) < -1e-9 * (p - first).length() {
                    return true;
                }
                let (LightKind::Spot { .. }, Some(dir)) = (self.kind, st.direction) else {
                    return false;
                };
                let c = poly.iter().copied().sum::<DVec3>() / poly.len() as f64;
                let radius = poly.iter().map(|q| (*q - c).length()).fold(0.0, f64::max);
                let to_c = c - p;
                let dist = to_c.length();
                if dist <= radius * (1.0 + 1e-9) || dist == 0.0 {
                    return false;
                }
                let axis_angle = (dir.dot(to_c) / dist).clamp(-1.0, 1.0).acos();
                let half = self.cone_cos.clamp(-1.0, 1.0).acos();
                axis_angle - (radius / dist).asin() > half + 1e-9
            }
        }
    }
}

/// A light at one time ([`LightTrack::state`]).
#[derive(Debug, Clone, Copy)]
struct LightState {
    rgb: [f64; 3],
    position: Option<DVec3>,
    direction: Option<DVec3>,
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
    time_rule: Rule1,
    far: f64,
    /// Swept world boxes of the moving objects: per object, per level, per index.
    swept: Vec<Option<SweptLevels>>,
    /// Shadow rays cast.
    pub rays: AtomicU64,
    /// Interaction matrices computed.
    pub interactions: AtomicU64,
}

/// The objects that may block a link's shadow rays and the link's shaft (DESIGN.md §5).
struct Occluders {
    shaft: Shaft,
    objects: Vec<u32>,
}

/// The shadow rays of one link over its time nodes (DESIGN.md §5). Without occluders (culling
/// off) every ray is tested against all objects. With them, rays are tested against the
/// candidates only; when both ends are static, the verdicts against the static candidates are
/// the same at every time (same points, same geometry), so they are cast once, on the first
/// pass, and reused, and only the moving candidates whose box at t meets the shaft are tested
/// per time. A pass must visit the same (x, y) pairs in the same order each time, which holds
/// for two static ends (their points do not depend on t).
struct LinkRays<'a> {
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
    fn new(tr: &'a Transport, occluders: Option<&'a Occluders>, static_ends: bool) -> Self {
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
    fn begin(&mut self, t: f64) -> Option<Box<dyn VisibilityAt + 'a>> {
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
    fn visible(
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
    fn end(&mut self) {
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

/// A computed light-to-element link.
#[derive(Debug, Clone)]
pub struct LightTransfer {
    /// Gathered coefficients per channel.
    pub vector: Rgb,
    /// Largest error ‖e‖∞ of the oracle; fixed, since a light's output never changes.
    pub max_err: f64,
    /// Channel-summed errors at control points × times.
    pub errors: Vec<f64>,
    /// Number of control times used.
    pub n_times: usize,
    /// Largest direct reflected radiance seen at the control points (for the radiance scale).
    pub max_direct: f64,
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
    fn candidates(&self, shaft: Shaft, iv: Interval, ends: [(u32, u32); 2]) -> Occluders {
        let objects = self
            .visibility
            .shaft_candidates(&shaft, self.span(iv), ends, |oi| self.swept_box(oi, iv));
        Occluders { shaft, objects }
    }

    /// Whether every object in `objects` moves with `motion` (None: is static), so that it
    /// keeps its place relative to a link's ends that move that way.
    fn all_move_with(&self, objects: &[u32], motion: Option<u32>) -> bool {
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
    fn point_to_element_with(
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

    /// Final gather: light `li`'s gathered value (irradiance over π, per channel) at point x
    /// (normal n) of patch `recv_patch` at time t, with its shadow ray tested against `vis`.
    #[must_use]
    pub fn point_from_light(
        &self,
        li: usize,
        recv_patch: u32,
        x: DVec3,
        n: DVec3,
        t: f64,
        vis: &dyn VisibilityAt,
    ) -> [f64; 3] {
        let p = &self.patches[recv_patch as usize];
        self.light_at(li, x, n, t, (p.object, p.face), p.two_sided, Some(vis))
    }

    /// Direct gathered value from light `li` at x (normal n) and time t, with visibility.
    #[allow(clippy::too_many_arguments)]
    fn light_at(
        &self,
        li: usize,
        x: DVec3,
        n: DVec3,
        t: f64,
        recv: (u32, u32),
        two_sided: bool,
        vis: Option<&dyn VisibilityAt>,
    ) -> [f64; 3] {
        let Some(st) = self.lights[li].state(t, self.clock.fps) else {
            return [0.0; 3];
        };
        let mut cast = 0;
        let v = self.light_with(li, &st, x, n, recv, two_sided, vis, &mut cast);
        self.rays.fetch_add(cast, Ordering::Relaxed);
        v
    }

    /// [`Self::light_at`] for the light in state `st`, counting its shadow ray in `cast`.
    #[allow(clippy::too_many_arguments)]
    fn light_with(
        &self,
        li: usize,
        st: &LightState,
        x: DVec3,
        n: DVec3,
        recv: (u32, u32),
        two_sided: bool,
        vis: Option<&dyn VisibilityAt>,
        cast: &mut u64,
    ) -> [f64; 3] {
        let light = &self.lights[li];
        if let LightKind::Environment = light.kind {
            // E/π = L·V̄ per side; unoccluded (no snapshot: nothing to test) exactly L.
            let Some(vis) = vis else {
                let sides = if two_sided { 2.0 } else { 1.0 };
                return st.rgb.map(|c| c * sides);
            };
            let mut v = self.sky_fraction(x, n, recv, vis, cast);
            if two_sided {
                v += self.sky_fraction(x, -n, recv, vis, cast);
            }
            return st.rgb.map(|c| c * v);
        }
        let found = light.gathered_from(st, x, n, self.far).or_else(|| {
            if two_sided {
                light.gathered_from(st, x, -n, self.far)
            } else {
                None
            }
        });
        let Some((v, target)) = found else {
            return [0.0; 3];
        };
        // None: the shaft to the light meets nothing, so the ray would be visible.
        let Some(vis) = vis else {
            return v;
        };
        if light.radius > 0.0 {
            let f = self.sphere_fraction(x, target, light.radius, recv, vis, cast);
            return v.map(|c| c * f);
        }
        *cast += 1;
        if vis.visible(x, target, [recv, recv]) {
            v
        } else {
            [0.0; 3]
        }
    }

    /// The unoccluded fraction of a spherical light of centre `c` and radius `r` seen from x:
    /// the fraction of its disk (perpendicular to c − x) that shadow rays reach. A uniformly
    /// emitting sphere that x sees whole lights it as a point at its centre would
    /// (E = I cosθ / d²), so a sphere light's gathered value is the point light's times this
    /// fraction (soft shadows; the light's horizon is the centre's).
    ///
    /// [`SPHERE_RAYS`] rays to points of the disk: two rings of equal area (radii r/2 and
    /// r·√3/2) of eight points each, rotated per point by a hash of x so that penumbrae do not
    /// band, every point with its opposite (a straight shadow edge through the centre hides
    /// exactly half). Four rays of the outer ring are cast first; when they agree (all
    /// reach the light, or none) the point is taken as wholly lit or in umbra and the other
    /// twelve are not cast. A pure function of (x, c, r, geometry): the same whatever the
    /// thread count.
    fn sphere_fraction(
        &self,
        x: DVec3,
        c: DVec3,
        r: f64,
        recv: (u32, u32),
        vis: &dyn VisibilityAt,
        cast: &mut u64,
    ) -> f64 {
        let w = c - x;
        let d = w.length();
        if d <= r {
            // Inside the sphere: nothing can come between.
            return 1.0;
        }
        let w = w / d;
        let (u, v) = orthonormal_basis(w);
        let unit = |h: u64| (h >> 11) as f64 / (1u64 << 53) as f64;
        let rot = std::f64::consts::TAU
            * unit(splitmix64(
                splitmix64(x.x.to_bits())
                    ^ x.y.to_bits().rotate_left(21)
                    ^ x.z.to_bits().rotate_left(42),
            ));
        let point = |ring: usize, k: usize| {
            let radius = r * if ring == 0 { 0.5 } else { 0.75f64.sqrt() };
            let a = rot
                + std::f64::consts::FRAC_PI_4 * k as f64
                + std::f64::consts::FRAC_PI_8 * ring as f64;
            c + (u * a.cos() + v * a.sin()) * radius
        };
        let seen = |p: DVec3, cast: &mut u64| {
            *cast += 1;
            vis.visible(x, p, [recv, recv])
        };
        let probe: Vec<bool> = [0, 2, 4, 6]
            .iter()
            .map(|&k| seen(point(1, k), cast))
            .collect();
        if probe.iter().all(|b| *b) {
            return 1.0;
        }
        if probe.iter().all(|b| !*b) {
            return 0.0;
        }
        let mut visible = probe.iter().filter(|b| **b).count();
        for k in [1, 3, 5, 7] {
            visible += usize::from(seen(point(1, k), cast));
        }
        for k in 0..8 {
            visible += usize::from(seen(point(0, k), cast));
        }
        visible as f64 / SPHERE_RAYS as f64
    }

    /// The cosine-weighted unoccluded fraction V̄ of the hemisphere around n at x, the factor of
    /// an environment light's gathered value E/π = L·V̄ (E = ∫ L V cosθ dω = π L V̄), estimated
    /// with M = [`ENV_DIRECTIONS`] deterministic shadow rays (Malley's method): the unit disk
    /// under the hemisphere is cut into [`ENV_RINGS`] rings of equal area in u = r² = sin²θ and
    /// [`ENV_WEDGES`] equal wedges in φ; each of these M strata of equal cosine-weighted solid
    /// angle (π/M of the disk) gets one direction, jittered inside it by a hash of x and n
    /// (SplitMix64 of their bits and the stratum index), so that neighbouring points' patterns
    /// differ and shadow edges do not band. The direction (r cosφ, r sinφ, √(1 − u)) in the
    /// frame of n is traced from x to x + d·far, `recv`'s own face ignored; V̄ ≈ (visible)/M.
    /// A stratum wholly visible or wholly hidden is exact, so the estimate is exactly 1 under an
    /// open sky and exactly 0 when enclosed; only the N_b strata a shadow boundary crosses err,
    /// each by at most 1/M and independently: |error| ≤ N_b/M, standard deviation ≤ √N_b/(2M).
    /// A pure function of (x, n, geometry): the same whatever the thread count.
    pub(crate) fn sky_fraction(
        &self,
        x: DVec3,
        n: DVec3,
        recv: (u32, u32),
        vis: &dyn VisibilityAt,
        cast: &mut u64,
    ) -> f64 {
        let mut visible = 0usize;
        for (_, d) in SkyDirections::new(x, n) {
            if vis.visible(x, x + d * self.far, [recv, recv]) {
                visible += 1;
            }
        }
        *cast += ENV_DIRECTIONS as u64;
        visible as f64 / ENV_DIRECTIONS as f64
    }

    /// [`Self::sky_fraction`] for a static receiver in a scene with moving objects, the same
    /// value bit for bit: a ray is visible when neither the static objects nor the moving ones
    /// block it, and the static verdicts of a static point's rays are the same at every time,
    /// so they are cast once per point and side (kept in `memo` as a mask of the M strata) and
    /// only the rays they leave visible are tested against the moving objects at t (`moving`,
    /// a snapshot of them at t; None: nothing moving to test).
    fn sky_fraction_memo(
        &self,
        x: DVec3,
        n: DVec3,
        recv: (u32, u32),
        memo: &SkyMemo<'_>,
        moving: Option<&dyn VisibilityAt>,
        cast: &mut u64,
    ) -> f64 {
        let key = [x, n].map(|v| [v.x, v.y, v.z].map(f64::to_bits));
        let found = memo
            .masks
            .borrow()
            .iter()
            .find(|(k, _)| *k == key)
            .map(|e| e.1);
        let mask = found.unwrap_or_else(|| {
            let mut mask = 0u128;
            for (k, d) in SkyDirections::new(x, n) {
                let clear = memo
                    .statics
                    .as_ref()
                    .is_none_or(|s| s.visible(x, x + d * self.far, [recv, recv]));
                mask |= u128::from(clear) << k;
            }
            *cast += ENV_DIRECTIONS as u64;
            memo.masks.borrow_mut().push((key, mask));
            mask
        });
        let Some(moving) = moving else {
            return mask.count_ones() as f64 / ENV_DIRECTIONS as f64;
        };
        let mut visible = 0usize;
        for (k, d) in SkyDirections::new(x, n) {
            if mask >> k & 1 == 1 {
                *cast += 1;
                if moving.visible(x, x + d * self.far, [recv, recv]) {
                    visible += 1;
                }
            }
        }
        visible as f64 / ENV_DIRECTIONS as f64
    }

    /// An environment light's gathered value L·V̄ (both sides for `two_sided`) through the
    /// static-verdict memo ([`Self::sky_fraction_memo`]).
    #[allow(clippy::too_many_arguments)]
    fn sky_with_memo(
        &self,
        st: &LightState,
        x: DVec3,
        n: DVec3,
        recv: (u32, u32),
        two_sided: bool,
        memo: &SkyMemo<'_>,
        moving: Option<&dyn VisibilityAt>,
        cast: &mut u64,
    ) -> [f64; 3] {
        let mut v = self.sky_fraction_memo(x, n, recv, memo, moving, cast);
        if two_sided {
            v += self.sky_fraction_memo(x, -n, recv, memo, moving, cast);
        }
        st.rgb.map(|c| c * v)
    }

    /// The shaft containing every shadow ray from receiver `k` to light `li` during `iv`: from
    /// the receiver's swept box to the box of the light's positions over the interval (a point
    /// for a still point or spot light), or for a sun of fixed direction d to the receiver's box
    /// moved by −d·far (where its rays end). None for a sun whose direction changes, and for an
    /// environment (its rays leave in every direction: no shaft culling).
    fn light_shaft(&self, h: &Hierarchy, k: ElemId, li: usize, iv: Interval) -> Option<Shaft> {
        let light = &self.lights[li];
        let span = self.span(iv);
        let recv = self.element_box_over(h, k, span);
        let target = match light.kind {
            LightKind::Sun => {
                let d = light.direction.first()?;
                if light.direction.iter().any(|x| x != d) {
                    return None;
                }
                (recv.0 - *d * self.far, recv.1 - *d * self.far)
            }
            LightKind::Environment => return None,
            LightKind::Point | LightKind::Spot { .. } => {
                // Between frames the position is interpolated linearly: the frames bracketing
                // the span bound it.
                let v = &light.position;
                let n = v.len();
                let (i0, i1) = if n <= 1 {
                    (0, 0)
                } else {
                    let frame =
                        |t: f64| ((t * self.clock.fps).max(0.0).floor() as usize).min(n - 2);
                    (frame(span.0), frame(span.1) + 1)
                };
                let first = *v.get(i0)?;
                let (lo, hi) = v[i0..=i1.min(n - 1)]
                    .iter()
                    .fold((first, first), |(a, b), p| (a.min(*p), b.max(*p)));
                // A sphere light's soft shadow rays end anywhere on it.
                let r = DVec3::splat(light.radius);
                (lo - r, hi + r)
            }
        };
        let mut shaft = Shaft::new(recv, target);
        self.cut_by_end_plane(&mut shaft, h, k, target, span);
        Some(shaft)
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

    /// Light-to-element transfer: v_c^i = (1/(|P_k||T_k|)) ∫_{T_k} Φᵢ ∫_{P_k} E_c(p, t)/π · V dp dt,
    /// and the oracle's verdict on it (the light's output never changes, so it is final).
    #[must_use]
    pub fn light_transfer(&self, h: &Hierarchy, k: ElemId, li: usize) -> LightTransfer {
        self.interactions.fetch_add(1, Ordering::Relaxed);
        let ek = h.get(k);
        let p = &self.patches[ek.patch as usize];
        let recv = (p.object, p.face);
        let static_recv = self.motions[p.motion as usize].is_static();
        // DESIGN.md §5, one shaft for both skips: the objects that may enter the shaft from the
        // receiver to the light during its interval ([`Self::light_shaft`]; None: unknown, all).
        let wants_constant = self.skip_constant
            && self.clock.fixed.is_none()
            && self.lights[li].constant
            && static_recv;
        let candidates = if self.shaft_culling || wants_constant {
            self.light_shaft(h, k, li, ek.interval)
                .map(|shaft| self.candidates(shaft, ek.interval, [recv, recv]))
        } else {
            None
        };
        // Constant when the light, the receiver and everything that could come between them are
        // still: no moving object may enter the shaft. An environment has no shaft: its rays
        // leave in every direction, so it is constant on a static receiver when nothing in the
        // scene moves.
        let environment = matches!(self.lights[li].kind, LightKind::Environment);
        let constant = self.clock.fixed.is_some()
            || (wants_constant
                && if environment {
                    self.motions.iter().all(RigidMotion::is_static)
                } else {
                    candidates
                        .as_ref()
                        .is_some_and(|c| self.all_move_with(&c.objects, None))
                });
        let occluders = if self.shaft_culling {
            candidates.as_ref()
        } else {
            None
        };
        // An environment on a static receiver that is not constant (something moves, or the
        // sky's colour does): the rays' static verdicts are cast once (with culling on, like
        // the other savings; the values are the same either way).
        let sky_memo = (environment && static_recv && !constant && self.shaft_culling).then(|| {
            let (statics, moving): (Vec<u32>, Vec<u32>) = (0..self.objects.len() as u32)
                .partition(|&o| self.motions[self.objects[o as usize].motion as usize].is_static());
            SkyMemo {
                statics: self.visibility.at_listed(0.0, &statics),
                moving,
                masks: std::cell::RefCell::new(Vec::new()),
            }
        });
        let cast = std::cell::Cell::new(0u64);
        let eval_mean = |t: f64| -> [f64; 3] {
            let mut acc = [0.0; 3];
            let Some(st) = self.lights[li].state(t, self.clock.fps) else {
                return acc;
            };
            let f = self.place(ek.patch, t);
            let (poly, count) = f.polygon(&ek.region);
            if self.lights[li].misses(&st, &poly[..count], f.normal, p.two_sided) {
                return acc;
            }
            let vis = match &sky_memo {
                Some(m) => self.visibility.at_listed(t, &m.moving),
                None => self.snapshot(t, occluders),
            };
            let mut n_cast = 0;
            // A point or spot light's irradiance varies over the receiver on the scale of its
            // distance to the receiver's plane: cells no larger than twice that distance (a
            // light 0.1 m under a ceiling put one 3×3 Gauss rule's centre node right under it,
            // and the ceiling's mean came out 4× too bright, and with it the radiance scale).
            let dist = st
                .position
                .map_or(f64::INFINITY, |q| f.normal.dot(q - poly[0]).abs());
            for (x, w) in self.receiver_points(&f, &ek.region, dist, false) {
                let v = match &sky_memo {
                    Some(m) => self.sky_with_memo(
                        &st,
                        x,
                        f.normal,
                        recv,
                        p.two_sided,
                        m,
                        vis.as_deref(),
                        &mut n_cast,
                    ),
                    None => self.light_with(
                        li,
                        &st,
                        x,
                        f.normal,
                        recv,
                        p.two_sided,
                        vis.as_deref(),
                        &mut n_cast,
                    ),
                };
                for c in 0..3 {
                    acc[c] += w * v[c];
                }
            }
            cast.set(cast.get() + n_cast);
            acc
        };
        let mut vector = ZERO;
        let const_val = if constant {
            Some(eval_mean(self.clock.mid(ek.interval)))
        } else {
            None
        };
        for (t, w) in self.clock.nodes(ek.interval, &self.time_rule, 2.0, 32) {
            let v = const_val.unwrap_or_else(|| eval_mean(t));
            let s = self.clock.s(ek.interval, t);
            for c in 0..3 {
                for i in 0..self.order {
                    vector[c][i] += w * phi(i, s) * v[c];
                }
            }
        }
        // Oracle: predicted against direct at control points and times.
        let times = if constant {
            vec![self.clock.mid(ek.interval)]
        } else {
            self.clock.control_times(ek.interval)
        };
        let pts = self.control_points(&ek.region);
        let mut err = vec![0.0; pts.len() * times.len()];
        let mut max_direct: f64 = 0.0;
        let mut max_err: f64 = 0.0;
        let mut n_cast = cast.get();
        for (m_i, &t) in times.iter().enumerate() {
            let f = self.place(ek.patch, t);
            let s = self.clock.s(ek.interval, t);
            let (poly, count) = f.polygon(&ek.region);
            let st = self.lights[li]
                .state(t, self.clock.fps)
                .filter(|st| !self.lights[li].misses(st, &poly[..count], f.normal, p.two_sided));
            let vis = match (&st, &sky_memo) {
                (None, _) => None,
                (Some(_), Some(m)) => self.visibility.at_listed(t, &m.moving),
                (Some(_), None) => self.snapshot(t, occluders),
            };
            for (c, ab) in pts.iter().enumerate() {
                let x = f.point(ek.region.to_face(ab[0], ab[1]));
                let d = st.as_ref().map_or([0.0; 3], |st| match &sky_memo {
                    Some(m) => self.sky_with_memo(
                        st,
                        x,
                        f.normal,
                        recv,
                        p.two_sided,
                        m,
                        vis.as_deref(),
                        &mut n_cast,
                    ),
                    None => self.light_with(
                        li,
                        st,
                        x,
                        f.normal,
                        recv,
                        p.two_sided,
                        vis.as_deref(),
                        &mut n_cast,
                    ),
                });
                let mut e_sum = 0.0;
                for ch in 0..3 {
                    let pred: f64 = (0..self.order).map(|i| vector[ch][i] * phi(i, s)).sum();
                    let e = p.rho[ch] * (pred - d[ch]);
                    e_sum += e;
                    max_err = max_err.max(e.abs());
                    max_direct = max_direct.max(p.rho[ch] * d[ch]);
                }
                err[c * times.len() + m_i] = e_sum;
            }
        }
        self.rays.fetch_add(n_cast, Ordering::Relaxed);
        LightTransfer {
            vector,
            max_err,
            errors: err,
            n_times: times.len(),
            max_direct,
        }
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

/// A computed link with a cluster at one end or both (see [`crate::cluster`]).
#[derive(Debug, Clone)]
pub struct ClusterTransfer {
    /// Interaction matrix over the whole animation (receiver basis × emitter basis).
    pub matrix: Mat,
    /// Bound on the geometric factor (without visibility) any receiver point has over the
    /// link's interval: the swept-box bound, tightened by the sampled maximum where the boxes
    /// are apart (see [`Transport::cluster_transfer`]); infinite for a self-link.
    pub bound: f64,
    /// The same bound over each half of the interval (equal to `bound` where splitting in
    /// time cannot help: static ends, or the deepest level).
    pub halves: [f64; 2],
    /// For a cluster receiver: cosθᵢ of each member towards the emitter (time mean).
    pub cosines: Vec<f32>,
    /// For a cluster emitter: each member's weight (time mean of its geometric factor with
    /// visibility, averaged over the receiver); the gather sums weight × member radiance.
    pub emit_weights: Vec<f32>,
    /// The two ends' boxes are closer than the emitter's radius over the interval: the
    /// point-to-point sums between centroids are not to be trusted, and the bound is g_box.
    pub near: bool,
    /// The kernel does not change over the interval (static ends and occluders).
    pub constant: bool,
}

/// Cluster members (centroid, normal, area, two-sidedness) in structure-of-arrays form, so that
/// the point-to-point kernels over many members vectorise. Each value is computed with the same
/// operations in the same order as the scalar form g = A cosθ_x cosθ_y / (π r²) (with
/// d = y − x, r² = max(d·d, 10⁻³⁰⁰), cosθ_x = n_x·d / r, cosθ_y = −n_y·d / r), so the results are
/// the same numbers.
struct Members {
    x: [Vec<f64>; 3],
    n: [Vec<f64>; 3],
    area: Vec<f64>,
    two_sided: Vec<bool>,
}

impl Members {
    fn new(items: impl ExactSizeIterator<Item = (DVec3, DVec3, f64, bool)>) -> Self {
        let len = items.len();
        let v = || Vec::with_capacity(len);
        let mut m = Members {
            x: [v(), v(), v()],
            n: [v(), v(), v()],
            area: v(),
            two_sided: Vec::with_capacity(len),
        };
        for (x, n, a, two) in items {
            for c in 0..3 {
                m.x[c].push(x[c]);
                m.n[c].push(n[c]);
            }
            m.area.push(a);
            m.two_sided.push(two);
        }
        m
    }

    /// g_j = A_j max(cosθ_x, 0) max(cosθ_j, 0) / (π r_j²) from each member j (the emitters) to a
    /// receiver point x with normal n; cosθ_j is taken as |cosθ_j| for a two-sided member.
    #[inline(never)]
    fn factors_to(&self, x: DVec3, n: DVec3) -> Vec<f64> {
        let [yx, yy, yz] = &self.x;
        let [nx, ny, nz] = &self.n;
        let len = self.area.len();
        let mut out = vec![0.0; len];
        for j in 0..len {
            let (dx, dy, dz) = (yx[j] - x.x, yy[j] - x.y, yz[j] - x.z);
            let r2 = (dx * dx + dy * dy + dz * dz).max(1e-300);
            let r = r2.sqrt();
            let cx = ((n.x * dx + n.y * dy + n.z * dz) / r).max(0.0);
            let cy = -(nx[j] * dx + ny[j] * dy + nz[j] * dz) / r;
            let cy = if self.two_sided[j] { cy.abs() } else { cy };
            out[j] = self.area[j] * cx * cy.max(0.0) / (std::f64::consts::PI * r2 + self.area[j]);
        }
        out
    }

    /// E_i = Σ_j A_j max(cosθ_i, 0) max(cosθ_j, 0) / (π r_ij²) at each member i (the receivers)
    /// from the emitters `src` (centroid, normal, area, two-sided), summed over j in order;
    /// cosines of two-sided members on either end are taken in absolute value. The loop over
    /// receivers is innermost (in blocks that stay in cache), so that it vectorises while each
    /// receiver's sum keeps its order.
    #[inline(never)]
    fn irradiance_from(&self, src: &[(DVec3, DVec3, f64, bool)]) -> Vec<f64> {
        const BLOCK: usize = 512;
        let [px, py, pz] = &self.x;
        let [qx, qy, qz] = &self.n;
        let len = self.area.len();
        // −0.0 is the neutral element that f64's iterator sum starts from.
        let mut out = vec![-0.0; len];
        let mut lo = 0;
        while lo < len {
            let hi = (lo + BLOCK).min(len);
            let acc = &mut out[lo..hi];
            let (px, py, pz) = (&px[lo..hi], &py[lo..hi], &pz[lo..hi]);
            let (qx, qy, qz) = (&qx[lo..hi], &qy[lo..hi], &qz[lo..hi]);
            let two_x = &self.two_sided[lo..hi];
            for &(y, ny, a, two_y) in src {
                for i in 0..acc.len() {
                    let (dx, dy, dz) = (y.x - px[i], y.y - py[i], y.z - pz[i]);
                    let r2 = (dx * dx + dy * dy + dz * dz).max(1e-300);
                    let r = r2.sqrt();
                    let cx = (qx[i] * dx + qy[i] * dy + qz[i] * dz) / r;
                    let cy = -(ny.x * dx + ny.y * dy + ny.z * dz) / r;
                    let cx = if two_x[i] { cx.abs() } else { cx };
                    let cy = if two_y { cy.abs() } else { cy };
                    acc[i] += a * cx.max(0.0) * cy.max(0.0) / (std::f64::consts::PI * r2);
                }
            }
            lo = hi;
        }
        out
    }
}

/// One end's geometry at one time node of a cluster transfer: everything but visibility.
///
/// When every member of both ends is static it is the same at every node (a static member is
/// placed by one fixed affine map, so its centroid and normal are the same numbers at any t):
/// [`Transport::cluster_transfer`] then computes it once and casts only the shadow rays per node.
struct NodeGeom {
    /// Receiver sample points: (point, normal, patch, weight).
    pts: Vec<(DVec3, DVec3, u32, f64)>,
    /// Per receiver point: the emitter's geometric factors (see [`PointGeom`]).
    per_pt: Vec<PointGeom>,
    /// For a cluster emitter: its member centroids (the shadow-ray targets).
    emit_at: Vec<DVec3>,
    /// For a face emitter: its placement.
    face: Option<PlacedFace>,
    /// For a cluster receiver: each member's irradiance factor E_i without visibility.
    e_i: Vec<f64>,
    /// For a cluster receiver: E_i weighted by the emitter members' brightness (the shares).
    e_beta: Vec<f64>,
}

/// Geometric factors from the emitter at one receiver point x with normal n.
struct PointGeom {
    /// For a cluster emitter: g_j = A_j cosθ_x cosθ_j / (π r_j²) per member j (empty for a face).
    geos: Vec<f64>,
    /// Σ_j g_j for a cluster emitter; the point-to-polygon factor F(x, n → P_l) for a face.
    total: f64,
    /// For a cluster emitter: the (up to 8) members with the largest g_j > 0, largest first
    /// (ties by member position), which get the shadow rays of Ṽ.
    top: Vec<usize>,
}

impl Transport {
    /// Brightness β_j of each member of an emitting cluster: its largest channel of time-mean
    /// radiance; where every member is dark (no light has reached them yet), 1 for the members
    /// that can ever send light (ρ > 0 or emission) and 0 for the others.
    pub(crate) fn member_brightness(&self, h: &Hierarchy, c: &crate::cluster::Cluster) -> Vec<f64> {
        let b: Vec<f64> = c
            .members
            .iter()
            .map(|&m| (0..3).map(|ch| h.get(m).b[ch][0]).fold(0.0, f64::max))
            .collect();
        if b.iter().any(|v| *v > 0.0) {
            return b;
        }
        c.members
            .iter()
            .map(|&m| {
                let p = &self.patches[h.get(m).patch as usize];
                let bright = p.rho.iter().any(|v| *v > 0.0) || p.emission.iter().any(|v| *v > 0.0);
                f64::from(u8::from(bright))
            })
            .collect()
    }

    /// World centroid (corner mean) and unit normal of element `e` at time t.
    pub(crate) fn centroid_at(&self, h: &Hierarchy, e: ElemId, t: f64) -> (DVec3, DVec3) {
        let el = h.get(e);
        let f = self.place(el.patch, t);
        (f.centroid(&el.region), f.normal)
    }

    /// World centroid x̄ᵢ(t) and unit normal nᵢ(t) of every member of a cluster at time t, in
    /// member order, with one motion evaluation M(t) per motion group rather than one per member
    /// (seed §3.3: a cluster's surfaces move with their objects' rigid motions). The values are
    /// exactly [`Transport::centroid_at`]'s: the same placement of the same corners under the
    /// same M(t).
    pub(crate) fn cluster_frames(
        &self,
        h: &Hierarchy,
        c: &crate::cluster::Cluster,
        t: f64,
    ) -> Vec<(DVec3, DVec3)> {
        let mut out = vec![(DVec3::ZERO, DVec3::ZERO); c.members.len()];
        for g in &c.groups {
            if let Some(fixed) = &g.fixed {
                for (&i, f) in g.members.iter().zip(fixed) {
                    out[i as usize] = *f;
                }
            } else {
                let m = self.motions[g.motion as usize].at(t);
                for &i in &g.members {
                    let el = h.get(c.members[i as usize]);
                    let f = self.patches[el.patch as usize].place(&m);
                    out[i as usize] = (f.centroid(&el.region), f.normal);
                }
            }
        }
        out
    }

    /// Area-weighted mean of a cluster's member centroids, c = Σ A_j x̄_j / Σ A_j (the centre of
    /// an isotropic cluster emitter, seed §3.5), from [`Transport::cluster_frames`].
    fn frames_center(
        h: &Hierarchy,
        c: &crate::cluster::Cluster,
        frames: &[(DVec3, DVec3)],
    ) -> DVec3 {
        let mut s = DVec3::ZERO;
        let mut a = 0.0;
        for (&m, &(x, _)) in c.members.iter().zip(frames) {
            let w = h.get(m).area;
            s += w * x;
            a += w;
        }
        if a > 0.0 {
            s / a
        } else {
            0.5 * (c.lo + c.hi)
        }
    }

    /// Irradiance factor of each receiving member at one time without visibility, weighted by
    /// what the emitter's members send: E_i = Σ_j β_j A_j cosθ_i cosθ_j / (π r_ij²) over the
    /// emitter's members j with brightness β_j ([`Transport::member_brightness`];
    /// point-to-point between centroids), or the exact point-to-polygon factor
    /// F(x_i, n_i → P_l) for a face emitter. Only the distribution of E_i over the members
    /// matters (the immediate push hands member i the share E_i / Ē): weighted by β, a lamp in
    /// a cluster of black ceiling faces spreads its light over the receivers as the lamp does,
    /// not as the whole ceiling would (notes/cluster-error.md). The sum over j is estimated
    /// with at most 64 members picked at the quantiles of the cumulative β_j A_j (each standing
    /// for 1/64 of the total), so every bright member is among them. `recv` holds the
    /// receiving members' (centroid, normal) and `emit` the emitter members' (cluster emitter),
    /// or `face` is the emitter face's placement.
    #[allow(clippy::too_many_arguments)]
    fn member_irradiance(
        &self,
        h: &Hierarchy,
        cl: &crate::cluster::Clusters,
        k: u32,
        recv: &[(DVec3, DVec3)],
        l: u32,
        emit: &[(DVec3, DVec3)],
        face: Option<&PlacedFace>,
        beta: &[f64],
    ) -> Vec<f64> {
        let at: Vec<(DVec3, DVec3, bool)> = cl
            .get(k)
            .members
            .iter()
            .zip(recv)
            .map(|(&e, &(x, n))| (x, n, self.patches[h.get(e).patch as usize].two_sided))
            .collect();
        if let Some(fl) = face {
            let el = h.get(l);
            let (poly, cnt) = fl.polygon(&el.region);
            let two = self.patches[el.patch as usize].two_sided;
            at.iter()
                .map(|&(x, n, two_x)| {
                    let f = point_to_polygon(x, n, &poly[..cnt], fl.normal, two);
                    if two_x {
                        f + point_to_polygon(x, -n, &poly[..cnt], fl.normal, two)
                    } else {
                        f
                    }
                })
                .collect()
        } else {
            let members = &cl.get(l).members;
            let weight: Vec<f64> = members
                .iter()
                .zip(beta)
                .map(|(&e, b)| b * h.get(e).area)
                .collect();
            let src: Vec<(DVec3, DVec3, f64, bool)> = crate::cluster::quantile_picks(&weight, 64)
                .into_iter()
                .map(|(j, w)| {
                    let e = members[j];
                    let (y, ny) = emit[j];
                    (y, ny, w, self.patches[h.get(e).patch as usize].two_sided)
                })
                .collect();
            let recv = Members::new(at.iter().map(|&(x, n, two)| (x, n, 1.0, two)));
            recv.irradiance_from(&src)
        }
    }

    /// Everything about a cluster link at time t that does not involve visibility: the
    /// receiver's sample points (for a cluster, members facing the emitter's centre), the
    /// geometric factors from the emitter at each point (and the members that get shadow rays),
    /// and a cluster receiver's member irradiance.
    fn node_geom(
        &self,
        h: &Hierarchy,
        cl: &crate::cluster::Clusters,
        k: u32,
        l: u32,
        t: f64,
        beta: &[f64],
    ) -> NodeGeom {
        use crate::cluster::is_cluster;
        let fk = is_cluster(k).then(|| self.cluster_frames(h, cl.get(k), t));
        let fl = is_cluster(l).then(|| self.cluster_frames(h, cl.get(l), t));
        let c_emit = match &fl {
            Some(f) => Self::frames_center(h, cl.get(l), f),
            None => self.centroid_at(h, l, t).0,
        };
        let pts: Vec<(DVec3, DVec3, u32, f64)> = if let Some(fk) = &fk {
            // Sample the members that face the emitter and reflect (the others pass no light
            // on, and rays from those facing away would cross their own object).
            let recv_members = &cl.get(k).members;
            let facing: Vec<usize> = (0..recv_members.len())
                .filter(|&i| {
                    let (x, n) = fk[i];
                    let p = &self.patches[h.get(recv_members[i]).patch as usize];
                    p.rho.iter().any(|r| *r > 0.0) && (p.two_sided || n.dot(c_emit - x) > 0.0)
                })
                .collect();
            let candidates: Vec<usize> = if facing.is_empty() {
                (0..recv_members.len()).collect()
            } else {
                facing
            };
            // Eight points, spread over the candidates by area (a large member gets several):
            // each at a jittered place of its face fixed in the face's own frame, not at its
            // centroid, which an object in front of the face's middle (a lamp under a ceiling)
            // can hide entirely.
            let weight: Vec<f64> = candidates
                .iter()
                .map(|&i| h.get(recv_members[i]).area.max(1e-300))
                .collect();
            let total: f64 = weight.iter().sum();
            let mut pts = Vec::with_capacity(8);
            for (j, share) in crate::cluster::quantile_picks(&weight, 8) {
                let i = candidates[j];
                let el = h.get(recv_members[i]);
                let count = ((share / total * 8.0).round() as usize).max(1);
                let face = self.place(el.patch, t);
                for q in 0..count {
                    let hsh = splitmix64(
                        u64::from(el.patch).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ q as u64,
                    );
                    let mut a = (hsh >> 11) as f64 / (1u64 << 53) as f64;
                    let mut b = (splitmix64(hsh) >> 11) as f64 / (1u64 << 53) as f64;
                    if el.region.is_tri() && a + b > 1.0 {
                        (a, b) = (1.0 - a, 1.0 - b);
                    }
                    let x = face.point(el.region.to_face(a, b));
                    pts.push((
                        x,
                        (c_emit - x).normalize_or_zero(),
                        el.patch,
                        share / total / count as f64,
                    ));
                }
            }
            pts
        } else {
            let ek = h.get(k);
            let f = self.place(ek.patch, t);
            self.receiver_points(&f, &ek.region, f64::INFINITY, false)
                .into_iter()
                .map(|(x, wt)| (x, f.normal, ek.patch, wt))
                .collect()
        };
        let mut emit_at = Vec::new();
        let mut face = None;
        let per_pt: Vec<PointGeom> = if let Some(fl) = &fl {
            // Oriented emission (delayed pull): each member j contributes
            // A_j cosθ_j cosθ_x / (π r_j²) · Ṽ.
            let c = cl.get(l);
            let geo_members = Members::new(c.members.iter().zip(fl).map(|(&e, &(y, ny))| {
                (
                    y,
                    ny,
                    h.get(e).area,
                    self.patches[h.get(e).patch as usize].two_sided,
                )
            }));
            emit_at = fl.iter().map(|&(y, _)| y).collect();
            pts.iter()
                .map(|&(x, n, _, _)| {
                    let geos = geo_members.factors_to(x, n);
                    let total: f64 = geos.iter().sum();
                    // The (up to 8) largest contributors β_j g_j > 0, largest first, under the
                    // strict order (β_j g_j descending, then j): kept sorted while scanning.
                    let mut top: Vec<usize> = Vec::with_capacity(9);
                    if total > 0.0 {
                        let c = |j: usize| beta[j] * geos[j];
                        let before =
                            |a: usize, b: usize| c(b).total_cmp(&c(a)).then(a.cmp(&b)).is_lt();
                        for j in 0..geos.len() {
                            if c(j) > 0.0 && (top.len() < 8 || before(j, top[7])) {
                                let at = top.partition_point(|&i| before(i, j));
                                top.insert(at, j);
                                top.truncate(8);
                            }
                        }
                    }
                    PointGeom { geos, total, top }
                })
                .collect()
        } else {
            let el = h.get(l);
            let f = self.place(el.patch, t);
            let (poly, cnt) = f.polygon(&el.region);
            let two = self.patches[el.patch as usize].two_sided;
            face = Some(f);
            pts.iter()
                .map(|&(x, n, _, _)| PointGeom {
                    geos: Vec::new(),
                    total: point_to_polygon(x, n, &poly[..cnt], f.normal, two),
                    top: Vec::new(),
                })
                .collect()
        };
        // Each receiving member's geometric irradiance factor (every emitter member by its
        // area: the magnitude, consistent with the emitter's mix of all its members) and the
        // same weighted by what the emitter's members send (the distribution over members).
        let (e_i, e_beta) = match &fk {
            Some(fk) => {
                let emit = fl.as_deref().unwrap_or(&[]);
                let ones = vec![1.0; beta.len()];
                let geo = self.member_irradiance(h, cl, k, fk, l, emit, face.as_ref(), &ones);
                let weighted = if is_cluster(l) {
                    self.member_irradiance(h, cl, k, fk, l, emit, face.as_ref(), beta)
                } else {
                    geo.clone()
                };
                (geo, weighted)
            }
            None => (Vec::new(), Vec::new()),
        };
        NodeGeom {
            pts,
            per_pt,
            emit_at,
            face,
            e_i,
            e_beta,
        }
    }

    /// Transfer of a link whose receiver `k` or emitter `l` is a cluster, over the interval `iv`
    /// (the whole animation, or a half-interval after time splits, seed §3.3):
    ///
    /// I[i][j] = (|I|/|T_k|) Σ_m w_m Φᵢ^{T_k}(t_m) Φⱼ^{T_l}(t_m) ḡ(t_m),
    ///
    /// with t_m the Gauss nodes over I (weights summing to 1), T_k and T_l the ends' own
    /// intervals (the whole animation for a cluster; I ⊆ T_k, T_l), and ḡ the mean geometric
    /// factor with visibility over the receiver's sample points (face quadrature points, or
    /// sampled member centroids facing the emitter for a cluster). The link's light then lands
    /// on the receiver's basis over T_k, zero outside I.
    ///
    /// The oracle bound (see [`ClusterTransfer::bound`]) comes from the boxes swept over I:
    /// no receiver point sees more than g_box = min(c, A_l / (π d²)) of the emitter, with d the
    /// gap between the two boxes, A_l the emitter's area and c = 1 (2 for two-sided receivers)
    /// the largest factor a point can have. Where the gap is smaller than the emitter's radius
    /// the point-to-point sums are not trusted and g_box is the bound; elsewhere the sampled
    /// maximum, capped by g_box. Every sampled factor is capped at c, so that what the link
    /// carries never exceeds what the bound allows.
    #[must_use]
    pub fn cluster_transfer(
        &self,
        h: &Hierarchy,
        cl: &crate::cluster::Clusters,
        k: u32,
        l: u32,
        iv: Interval,
    ) -> ClusterTransfer {
        use crate::cluster::is_cluster;
        self.interactions.fetch_add(1, Ordering::Relaxed);
        let mut m = [[0.0; MAX_ORDER]; MAX_ORDER];
        let n_recv = if is_cluster(k) {
            cl.get(k).members.len()
        } else {
            0
        };
        let mut cosines = vec![0f32; n_recv];
        let mut emit_w = vec![
            0f32;
            if is_cluster(l) {
                cl.get(l).members.len()
            } else {
                0
            }
        ];
        if k == l {
            // A self-link always refines: nothing to compute.
            return ClusterTransfer {
                matrix: m,
                bound: f64::INFINITY,
                halves: [f64::INFINITY; 2],
                cosines,
                emit_weights: emit_w,
                near: true,
                constant: false,
            };
        }
        // Static ends that no moving object can come between: one time node suffices.
        let is_static = |e: ElemId| {
            self.motions[self.patches[h.get(e).patch as usize].motion as usize].is_static()
        };
        let end_static = |id: u32| {
            if is_cluster(id) {
                cl.get(id).members.iter().all(|&e| is_static(e))
            } else {
                is_static(id)
            }
        };
        let all_static = end_static(k) && end_static(l);
        let node_box = |id: u32, iv: Interval| {
            if is_cluster(id) {
                cl.box_over(id, self, iv)
            } else {
                self.element_box(h, id, iv)
            }
        };
        // The ends' own intervals, and the part of the receiver's interval this link covers.
        let own = |id: u32| {
            if is_cluster(id) {
                Interval::ROOT
            } else {
                h.get(id).interval
            }
        };
        let (tk, tl) = (own(k), own(l));
        let cover = if self.clock.fixed.is_some() {
            1.0
        } else {
            0.5f64.powi(i32::from(iv.level.saturating_sub(tk.level)))
        };
        // The swept-box bound over an interval.
        let cap = if is_cluster(k) {
            if cl
                .get(k)
                .members
                .iter()
                .any(|&e| self.patches[h.get(e).patch as usize].two_sided)
            {
                2.0
            } else {
                1.0
            }
        } else if self.patches[h.get(k).patch as usize].two_sided {
            2.0
        } else {
            1.0
        };
        let area_l = if is_cluster(l) {
            cl.get(l).area
        } else {
            h.get(l).area
        };
        // The bound from the two ends' boxes swept over an interval.
        let bound_from = |(a, b): ((DVec3, DVec3), (DVec3, DVec3))| {
            let gap = (a.0 - b.1).max(b.0 - a.1).max(DVec3::ZERO).length();
            let radius = 0.5 * (b.1 - b.0).length();
            let g = if gap > 0.0 {
                (area_l / (std::f64::consts::PI * gap * gap)).min(cap)
            } else {
                cap
            };
            (g, gap < radius)
        };
        let boxes_over = |iv: Interval| (node_box(k, iv), node_box(l, iv));
        // Swept boxes cost a transform per frame of the interval: computed once per interval.
        let ends_box = boxes_over(iv);
        let (g_box, near) = bound_from(ends_box);
        let halves_box = if all_static || !self.can_split_time(iv) {
            [(g_box, near); 2]
        } else {
            let [a, b] = iv.children();
            [bound_from(boxes_over(a)), bound_from(boxes_over(b))]
        };
        // The shaft between the two ends' boxes (DESIGN.md §5): its candidate occluders decide
        // whether the kernel is time-constant, and shadow rays are tested against them only.
        let occluders = (self.shaft_culling || self.skip_constant).then(|| {
            let none = (u32::MAX, u32::MAX);
            self.candidates(Shaft::new(ends_box.0, ends_box.1), iv, [none, none])
        });
        let constant = self.clock.fixed.is_some()
            || (self.skip_constant
                && all_static
                && occluders
                    .as_ref()
                    .is_some_and(|o| self.all_move_with(&o.objects, None)));
        let occluders = if self.shaft_culling {
            occluders.as_ref()
        } else {
            None
        };
        let nodes = if constant {
            vec![(self.clock.mid(iv), 1.0)]
        } else {
            self.clock.nodes(iv, &self.time_rule, 4.0, 8)
        };
        let t_mid = self.clock.mid(iv);
        // Largest sampled factor in each half of the interval.
        let mut sampled = [0.0f64; 2];
        // Static ends: the geometry is the same at every node (see [`NodeGeom`]); only the
        // shadow rays are cast again at each node, against the occluders of that time.
        let mut fixed_geom: Option<NodeGeom> = None;
        let beta = if is_cluster(l) {
            self.member_brightness(h, cl.get(l))
        } else {
            Vec::new()
        };
        // Static ends also see the same static occluders at every node: their verdicts are
        // cast once and reused, and only the moving candidates in the shaft at t are tested
        // per node ([`LinkRays`]).
        let mut rays = LinkRays::new(self, occluders, all_static);
        for &(t, w) in &nodes {
            // None: nothing can block these rays; they are not cast (nor counted).
            let snapshot = rays.begin(t);
            let fresh;
            let geom: &NodeGeom = if all_static {
                fixed_geom.get_or_insert_with(|| self.node_geom(h, cl, k, l, t, &beta))
            } else {
                fresh = self.node_geom(h, cl, k, l, t, &beta);
                &fresh
            };
            let half = usize::from(t >= t_mid);
            let mut g = 0.0;
            // The same without visibility, for the cluster receiver's mean visibility Ṽ.
            let mut g_open = 0.0;
            // Per emitter member: this node's weight (cluster emitters).
            let mut node_w = vec![0.0f64; emit_w.len()];
            if is_cluster(l) {
                // Oriented emission (delayed pull): each member j contributes
                // A_j cosθ_j cosθ_x / (π r_j²) · Ṽ, kept as a per-member weight so that the gather
                // uses the members' current radiance.
                let c = cl.get(l);
                for (&(x, _, rp, wt), pg) in geom.pts.iter().zip(&geom.per_pt) {
                    if pg.total <= 0.0 {
                        continue;
                    }
                    // No point sees more than c of anything: a point-to-point sum above it
                    // (members close to x) is scaled down to c.
                    let capped = pg.total.min(cap);
                    let scale = capped / pg.total;
                    // Visibility Ṽ: shadow rays to the (up to 8) members that contribute most,
                    // weighted by their contribution β_j g_j (weighted by g_j alone, the black
                    // ceiling faces a lamp hides set the lamp's own Ṽ).
                    let rpatch = &self.patches[rp as usize];
                    let (mut seen, mut wsum) = (0.0, 0.0);
                    for &j in &pg.top {
                        let e = c.members[j];
                        let ep = &self.patches[h.get(e).patch as usize];
                        if rays.visible(
                            snapshot.as_deref(),
                            x,
                            geom.emit_at[j],
                            [(rpatch.object, rpatch.face), (ep.object, ep.face)],
                        ) {
                            seen += beta[j] * pg.geos[j];
                        }
                        wsum += beta[j] * pg.geos[j];
                    }
                    let v = if wsum > 0.0 { seen / wsum } else { 0.0 };
                    for (nw, geo) in node_w.iter_mut().zip(&pg.geos) {
                        *nw += wt * geo * scale * v;
                    }
                    sampled[half] = sampled[half].max(capped);
                    g += wt * capped * v;
                    g_open += wt * capped;
                }
            } else if let Some(fl) = &geom.face {
                let el = h.get(l);
                for (&(x, n, rp, wt), pg) in geom.pts.iter().zip(&geom.per_pt) {
                    let geo = pg.total;
                    sampled[half] = sampled[half].max(geo.min(cap));
                    g_open += wt * geo;
                    if geo > 0.0 {
                        g += wt
                            * self.point_to_element_with(
                                x,
                                n,
                                rp,
                                fl,
                                &el.region,
                                el.patch,
                                &mut |a, b, ends| rays.visible(snapshot.as_deref(), a, b, ends),
                            );
                    }
                }
            }
            rays.end();
            // Oriented reception (immediate push, seed §3.5): each member's own irradiance E_i
            // (its centroid and normal against the emitter, without visibility, at most c) over
            // the mean Ē of the members; the mean visibility Ṽ = g/g_open comes from the shadow
            // rays above.
            if !is_cluster(k) {
                for (ew, nw) in emit_w.iter_mut().zip(&node_w) {
                    *ew += (w * nw) as f32;
                }
            } else {
                let e_i: Vec<f64> = geom.e_i.iter().map(|e| e.min(cap)).collect();
                let mean = e_i.iter().sum::<f64>() / e_i.len().max(1) as f64;
                // Member i's share E_i^β / mean E^β: its irradiance weighted by what the
                // emitter's members send, so that a lamp among black faces is spread as the
                // lamp is; the magnitude Ē is geometric.
                let mean_beta = geom.e_beta.iter().sum::<f64>() / e_i.len().max(1) as f64;
                let (dist, norm) = if mean_beta > 0.0 {
                    (&geom.e_beta, mean_beta)
                } else {
                    (&e_i, mean)
                };
                for (c, e) in cosines.iter_mut().zip(dist) {
                    if norm > 0.0 {
                        *c += (w * e / norm) as f32;
                    }
                }
                // The matrix carries Ē·Ṽ; emitter weights are rescaled to sum to it.
                let g_new = if g_open > 0.0 { mean * g / g_open } else { 0.0 };
                if is_cluster(l) && g > 0.0 {
                    let sum: f64 = node_w.iter().sum();
                    for (ew, nw) in emit_w.iter_mut().zip(&node_w) {
                        *ew += (w * nw * g_new / sum.max(1e-300)) as f32;
                    }
                }
                g = g_new;
            }
            if constant && iv == tk && iv == tl {
                // I = ḡ·(1/|T|)∫ Φᵢ Φⱼ = ḡ·δᵢⱼ.
                for i in 0..self.order {
                    m[i][i] = g;
                }
            } else if constant {
                // A constant kernel over part of an end's interval: integrate the bases.
                for (tq, wq) in self.clock.nodes(iv, &self.time_rule, 4.0, 8) {
                    let (sk, sl) = (self.clock.s(tk, tq), self.clock.s(tl, tq));
                    for i in 0..self.order {
                        for j in 0..self.order {
                            m[i][j] += cover * wq * phi(i, sk) * phi(j, sl) * g;
                        }
                    }
                }
            } else {
                let (sk, sl) = (self.clock.s(tk, t), self.clock.s(tl, t));
                for i in 0..self.order {
                    for j in 0..self.order {
                        m[i][j] += cover * w * phi(i, sk) * phi(j, sl) * g;
                    }
                }
            }
        }
        if constant {
            // The one node (the middle) landed in the second half: both halves have its value.
            sampled = [sampled[1]; 2];
        }
        let bound_of = |s: f64, (gb, near): (f64, bool)| if near { gb } else { s.min(gb) };
        let halves = [
            bound_of(sampled[0], halves_box[0]),
            bound_of(sampled[1], halves_box[1]),
        ];
        ClusterTransfer {
            matrix: m,
            bound: bound_of(sampled[0].max(sampled[1]), (g_box, near)),
            halves,
            cosines,
            emit_weights: emit_w,
            near,
            constant,
        }
    }
}

/// Rings (equal steps of u = sin²θ) of an environment light's stratified hemisphere
/// ([`Transport::sky_fraction`]).
pub const ENV_RINGS: usize = 8;
/// Wedges (equal steps of φ) of an environment light's stratified hemisphere.
pub const ENV_WEDGES: usize = 16;
/// M, the shadow rays per receiver point and side of an environment light: 128, whose
/// standard error on the unoccluded fraction is at most √N_b/(2M), about 2.2 % for a shadow
/// boundary crossing every wedge once (N_b ≈ 2·16); each light-to-element transfer evaluates
/// it at its quadrature and control points, which averages it further.
pub const ENV_DIRECTIONS: usize = ENV_RINGS * ENV_WEDGES;

/// The M directions of [`Transport::sky_fraction`] at point x with normal n, with their
/// stratum index k = ring·[`ENV_WEDGES`] + wedge: u = (ring + ξ₁)/R, φ = 2π(wedge + ξ₂)/W,
/// ω = (√u cosφ, √u sinφ, √(1 − u)) in the frame of n, ξ₁, ξ₂ from SplitMix64 of the bits of
/// x, n and k.
struct SkyDirections {
    seed: u64,
    frame: (DVec3, DVec3, DVec3),
    k: usize,
}

impl SkyDirections {
    fn new(x: DVec3, n: DVec3) -> Self {
        let (t1, t2) = orthonormal_basis(n);
        let mut seed = splitmix64(x.x.to_bits());
        for v in [x.y, x.z, n.x, n.y, n.z] {
            seed = splitmix64(seed ^ v.to_bits());
        }
        SkyDirections {
            seed,
            frame: (t1, t2, n),
            k: 0,
        }
    }
}

impl Iterator for SkyDirections {
    type Item = (usize, DVec3);
    fn next(&mut self) -> Option<(usize, DVec3)> {
        let k = self.k;
        if k >= ENV_DIRECTIONS {
            return None;
        }
        self.k += 1;
        let unit = |h: u64| (h >> 11) as f64 / (1u64 << 53) as f64;
        let (i, j) = (k / ENV_WEDGES, k % ENV_WEDGES);
        let h = splitmix64(self.seed ^ k as u64);
        let u = (i as f64 + unit(h)) / ENV_RINGS as f64;
        let phi = std::f64::consts::TAU * (j as f64 + unit(splitmix64(h))) / ENV_WEDGES as f64;
        let r = u.sqrt();
        let (t1, t2, n) = self.frame;
        Some((
            k,
            t1 * (r * phi.cos()) + t2 * (r * phi.sin()) + n * (1.0 - u).sqrt(),
        ))
    }
}

/// One environment link's static-geometry verdicts ([`Transport::sky_fraction_memo`]): a
/// snapshot of the static objects, the moving objects, and per (point, normal) bits the mask
/// of the strata the static objects leave open.
struct SkyMemo<'a> {
    statics: Option<Box<dyn VisibilityAt + 'a>>,
    moving: Vec<u32>,
    masks: std::cell::RefCell<Vec<([[u64; 3]; 2], u128)>>,
}

const _: () = assert!(ENV_DIRECTIONS <= 128, "the static-verdict mask is a u128");

/// Two unit vectors completing the unit `n` to a right-handed orthonormal frame (Duff et al.,
/// "Building an orthonormal basis, revisited", 2017: continuous except across n.z = 0's sign).
fn orthonormal_basis(n: DVec3) -> (DVec3, DVec3) {
    let s = 1f64.copysign(n.z);
    let a = -1.0 / (s + n.z);
    let b = n.x * n.y * a;
    (
        DVec3::new(1.0 + s * n.x * n.x * a, s * b, -s * n.x),
        DVec3::new(b, s + n.y * n.y * a, -n.y),
    )
}

/// Shadow rays per receiver point of a point or spot light with a radius, when its first four
/// disagree ([`Transport::sphere_fraction`]); a penumbra's fraction is then a multiple of 1/16.
pub const SPHERE_RAYS: usize = 16;

/// SplitMix64: a fixed, fast 64-bit mix for deterministic jitter.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Light;

    /// `LightTrack::misses` is conservative: wherever it skips a polygon, every point of the
    /// polygon (corners and a 7 × 7 grid of it) gets nothing from the full evaluation, for
    /// spot, point and sun lights over random quads; and it does skip a good share of them (the
    /// test would pass vacuously otherwise).
    #[test]
    fn skipped_polygons_receive_nothing() {
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let kinds = [
            LightKind::Spot {
                cone_angle: 40f64.to_radians(),
                blend: 0.3,
            },
            LightKind::Point,
            LightKind::Sun,
        ];
        for kind in kinds {
            let light = Light {
                name: "l".into(),
                radius: 0.0,
                kind,
                position: vec![[0.0, 0.0, 3.0], [1.0, 0.0, 3.0]],
                direction: vec![[0.0, 0.0, -1.0], [0.6, 0.0, -0.8]],
                color: vec![[1.0; 3]],
                intensity: vec![5.0],
            };
            let track = LightTrack::new(&light);
            let (mut skipped, mut total) = (0, 0);
            for _ in 0..2000 {
                let t = rnd();
                let st = track.state(t, 1.0).expect("colour track");
                let c = DVec3::new(8.0 * rnd() - 4.0, 8.0 * rnd() - 4.0, 4.0 * rnd() - 1.0);
                let (a, b) = (
                    DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5),
                    DVec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5),
                );
                let n = a.cross(b).normalize();
                let poly = [c, c + a, c + a + b, c + b];
                let two_sided = rnd() < 0.2;
                total += 1;
                if !track.misses(&st, &poly, n, two_sided) {
                    continue;
                }
                skipped += 1;
                for i in 0..=6 {
                    for j in 0..=6 {
                        let x = c + a * (f64::from(i) / 6.0) + b * (f64::from(j) / 6.0);
                        assert!(track.gathered_from(&st, x, n, 100.0).is_none());
                        if two_sided {
                            assert!(track.gathered_from(&st, x, -n, 100.0).is_none());
                        }
                    }
                }
            }
            assert!(
                skipped * 5 > total,
                "{kind:?}: {skipped} of {total} skipped"
            );
        }
    }
}
