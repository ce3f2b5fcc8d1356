//! Lights' transfers to elements and the shadow rays they cast (DESIGN.md §4, seed §3.1): a
//! light's gathered value at a point with visibility (point, spot and sun lights, a sphere
//! light's soft shadows), the shaft of a light link, and the light-to-element transfer with its
//! oracle verdict. The lights' tracks and their state at a time are in [`track`]; the
//! environment's stratified hemisphere of shadow rays in [`sky`].

use super::*;

mod sky;
mod track;
use sky::SkyMemo;
pub use sky::{ENV_DIRECTIONS, ENV_RINGS, ENV_WEDGES};
pub(super) use track::strength_scalar;
use track::LightState;
pub use track::LightTrack;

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
        let probe = [0, 2, 4, 6].map(|k| seen(point(1, k), cast));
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
        // The light's own change over the interval, when it reaches a still receiver: fewer
        // time segments than the frames call for ([`light_time_segments`]).
        let (a, b) = self.clock.bounds(ek.interval);
        let own_segments = if static_recv {
            let frame = |t: f64| (t * self.clock.fps).max(0.0);
            self.lights[li].light_segments(frame(a).floor() as usize, frame(b).ceil() as usize)
        } else {
            None
        };
        let candidates = if self.shaft_culling || wants_constant || own_segments.is_some() {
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
        // What one receiver point gathers, and the occluders to test at t, with or without the
        // memo of static verdicts.
        let snapshot_at = |t: f64| match &sky_memo {
            Some(m) => self.visibility.at_listed(t, &m.moving),
            None => self.snapshot(t, occluders),
        };
        let gathered = |st: &LightState,
                        x: DVec3,
                        n: DVec3,
                        vis: Option<&dyn VisibilityAt>,
                        n_cast: &mut u64| match &sky_memo {
            Some(m) => self.sky_with_memo(st, x, n, recv, p.two_sided, m, vis, n_cast),
            None => self.light_with(li, st, x, n, recv, p.two_sided, vis, n_cast),
        };
        let cast = std::cell::Cell::new(0u64);
        // A still receiver's quadrature points change with t only through their cells (which
        // follow the light's distance): the last cells' points are kept.
        struct Kept {
            cells: Option<CellBreaks>,
            points: Vec<(DVec3, f64)>,
        }
        let memo: std::cell::RefCell<Option<Kept>> = std::cell::RefCell::new(None);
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
            let vis = snapshot_at(t);
            let mut n_cast = 0;
            // A point or spot light's irradiance varies over the receiver on the scale of its
            // distance to the receiver's plane: cells no larger than twice that distance (a
            // light 0.1 m under a ceiling put one 3×3 Gauss rule's centre node right under it,
            // and the ceiling's mean came out 4× too bright, and with it the radiance scale).
            let dist = st
                .position
                .map_or(f64::INFINITY, |q| f.normal.dot(q - poly[0]).abs());
            let cells = self.receiver_cells(&f, &ek.region, dist, false);
            let mut memo = memo.borrow_mut();
            let fresh = match &*memo {
                Some(kept) => !static_recv || kept.cells != cells,
                None => true,
            };
            if fresh {
                let points = self.receiver_points_in(&f, &ek.region, cells.as_ref());
                *memo = Some(Kept { cells, points });
            }
            let points = memo.as_ref().map_or(&[][..], |k| &k.points[..]);
            for &(x, w) in points {
                let v = gathered(&st, x, f.normal, vis.as_deref(), &mut n_cast);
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
        let occluders_still = candidates
            .as_ref()
            .is_some_and(|c| self.all_move_with(&c.objects, None));
        let segments = light_time_segments(
            self.clock.segments(ek.interval, 2.0, 32),
            self.clock.segments(ek.interval, 8.0, 32),
            own_segments.filter(|_| occluders_still),
        );
        for (t, w) in self.clock.nodes_in(ek.interval, &self.time_rule, segments) {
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
            let vis = st.as_ref().and_then(|_| snapshot_at(t));
            for (c, ab) in pts.iter().enumerate() {
                let x = f.point(ek.region.to_face(ab[0], ab[1]));
                let d = st.as_ref().map_or([0.0; 3], |st| {
                    gathered(st, x, f.normal, vis.as_deref(), &mut n_cast)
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
}

/// The time segments of a light transfer's composite Gauss rule (4 nodes each for M2).
///
/// By default one per 2 frames (`by_frames`, at most 32): the light's and the receiver's motion,
/// the shadows of moving objects and the light's strength are known per frame. When the receiver
/// and every object that can come between it and the light are still, and the light changes
/// only its strength or turns a spot's soft-edged cone (`own`, [`LightTrack::light_segments`]),
/// the rule follows that change instead: `own` segments, but never fewer than one per 8 frames
/// (`by_eight`, at most 32), nor more than by default. Four nodes per 8 frames are never sparser
/// than the oracle's control times that judge the transfer (5 to 17 over the interval: 1 frame
/// apart over 4 frames, 2 over 8, 4 over 16 and more beyond). SPOTS (600 frames, four spots
/// turning once over the clip, Default): 11.9 → 7.5 s on one thread, the output within 1e-4
/// relative L2 of the frames' rule.
fn light_time_segments(by_frames: usize, by_eight: usize, own: Option<usize>) -> usize {
    match own {
        Some(s) => s.max(by_eight).min(by_frames),
        None => by_frames,
    }
}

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
pub(crate) fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}
