//! Lights: point, spot (with a radius: soft shadows), sun and environment tracks, their
//! transfers to elements and the shadow rays they cast (DESIGN.md §4, seed §3.1).

use super::*;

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

pub(super) fn lerp_track<T: Copy>(
    v: &[T],
    t: f64,
    fps: f64,
    f: impl Fn(T, T, f64) -> T,
) -> Option<T> {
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

/// The frame segment (i, s) of a track of n ≥ 2 values at time t: between frames i and i + 1
/// at fraction s, and past the last frame along the last segment (s > 1).
fn segment(n: usize, t: f64, fps: f64) -> (usize, f64) {
    let u = (t * fps).max(0.0);
    let i = (u.floor() as usize).min(n - 2);
    (i, u - i as f64)
}

/// A strength track at time t: linear between frames, and past the last frame along its last
/// segment, never below 0 (per component). The clip's last interval [T − 1/fps, T) holds no
/// frame; a track held flat there put a kink into every fit over it, so a linear ramp was no
/// longer one polynomial over the clip. (Positions and directions stay clamped.)
pub(super) fn strength_track<const N: usize>(v: &[[f64; N]], t: f64, fps: f64) -> Option<[f64; N]> {
    if v.len() < 2 {
        return v.first().copied();
    }
    let (i, s) = segment(v.len(), t, fps);
    Some(std::array::from_fn(|k| {
        (v[i][k] + s * (v[i + 1][k] - v[i][k])).max(0.0)
    }))
}

/// [`strength_track`] of a scalar track.
pub(super) fn strength_scalar(v: &[f64], t: f64, fps: f64) -> Option<f64> {
    if v.len() < 2 {
        return v.first().copied();
    }
    let (i, s) = segment(v.len(), t, fps);
    Some((v[i] + s * (v[i + 1] - v[i])).max(0.0))
}

impl LightTrack {
    pub(super) fn new(l: &crate::scene::Light) -> Self {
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
        let rgb = strength_track(&self.rgb, t, fps)?;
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
            for (x, w) in self.receiver_points(&f, &ek.region, dist, false) {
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
pub(crate) fn splitmix64(mut z: u64) -> u64 {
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
