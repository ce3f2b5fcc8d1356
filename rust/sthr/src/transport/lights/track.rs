//! Light tracks (DESIGN.md §4, seed §3.1): a point, spot, sun or environment light's colour,
//! intensity, position and direction per frame, its state at any t (linear between frames),
//! its unoccluded gathered value at a point, and the conservative test that a polygon gets
//! nothing from it.

use crate::scene::LightKind;
use glam::DVec3;

/// A light with its tracks, evaluated at any t by linear interpolation between frames.
#[derive(Debug, Clone)]
pub struct LightTrack {
    pub(super) kind: LightKind,
    pub(super) position: Vec<DVec3>,
    pub(super) direction: Vec<DVec3>,
    /// colour × intensity per frame.
    rgb: Vec<[f64; 3]>,
    cone_cos: f64,
    /// The cone's half angle, acos(`cone_cos`) ([`Self::misses`]).
    cone_half: f64,
    smooth: f64,
    /// The direction's accumulated turn in radians at each frame (`turn[0]` = 0), for the
    /// angular travel over an interval ([`Self::light_segments`]).
    turn: Vec<f64>,
    /// Whether the position, and the direction, are the same at every frame.
    still_position: bool,
    still_direction: bool,
    /// Radius of a point or spot light's sphere (0: a point): soft shadows
    /// ([`Transport::sphere_fraction`]).
    pub(super) radius: f64,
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
/// at fraction s, and past the last frame along the last segment (s > 1). A time tree aligned
/// with the frames reaches past the clip ([`crate::transport::Clock::aligned`]); continued
/// there, a linear ramp stays one polynomial over every interval (held flat, it put a kink at
/// the clip's end into every fit across it: the linear emissive face of
/// `examples/time_ramps.rs` went from 0 to 2 607 time splits and 14 s to 54 s).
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
pub(in crate::transport) fn strength_scalar(v: &[f64], t: f64, fps: f64) -> Option<f64> {
    if v.len() < 2 {
        return v.first().copied();
    }
    let (i, s) = segment(v.len(), t, fps);
    Some((v[i] + s * (v[i + 1] - v[i])).max(0.0))
}

impl LightTrack {
    pub(in crate::transport) fn new(l: &crate::scene::Light) -> Self {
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
        let (still_position, still_direction) = (all_same(&pos), all_same(&dir));
        let turn = std::iter::once(0.0)
            .chain(dir.windows(2).scan(0.0, |acc, w| {
                *acc += w[0].cross(w[1]).length().atan2(w[0].dot(w[1]));
                Some(*acc)
            }))
            .collect();
        LightTrack {
            kind: l.kind,
            turn,
            constant: still_position && still_direction && rgb.windows(2).all(|w| w[0] == w[1]),
            still_position,
            still_direction,
            dark: rgb.iter().all(|c| c.iter().all(|v| *v <= 0.0)),
            position: pos,
            direction: dir,
            rgb,
            cone_cos,
            cone_half: cone_cos.clamp(-1.0, 1.0).acos(),
            smooth,
            radius: match l.kind {
                LightKind::Point | LightKind::Spot { .. } => l.radius,
                _ => 0.0,
            },
        }
    }

    /// The time segments a light transfer over the frames [`f0`, `f1`] needs for the light's
    /// own change, when its light reaches a still receiver unchanged but for its strength and a
    /// spot's cone: None when the light moves (a changing position, or a sun's direction: the
    /// shadows move with it), for an environment, and for a turning spot with a hard edge.
    ///
    /// A still point light, or a still spot whose direction does not turn, changes only its
    /// strength (linear between frames): 1 segment. A turning spot changes a point's
    /// irradiance only while its cone's soft edge, w = θ_c/2 − acos(cos(θ_c/2) + smooth)
    /// wide in angle, passes over it: segments of at most 2w of turn, so that the four Gauss
    /// nodes of a segment fall at most w/2 apart on the edge (the travel counted over whole
    /// frames, from the direction's accumulated turn).
    pub(super) fn light_segments(&self, f0: usize, f1: usize) -> Option<usize> {
        match self.kind {
            LightKind::Point => self.still_position.then_some(1),
            LightKind::Sun => self.still_direction.then_some(1),
            LightKind::Environment => None,
            LightKind::Spot { .. } => {
                if !self.still_position {
                    return None;
                }
                // `turn` has one entry per frame of the direction track, and at least one.
                let last = self.turn.len().saturating_sub(1);
                let at = |f: usize| self.turn.get(f.min(last)).copied().unwrap_or(0.0);
                let travel = at(f1) - at(f0);
                if travel <= 0.0 {
                    return Some(1);
                }
                let edge = self.cone_half - (self.cone_cos + self.smooth).min(1.0).acos();
                (edge > 0.0).then(|| (travel / (2.0 * edge)).ceil().max(1.0) as usize)
            }
        }
    }

    /// The light's colour × intensity, position and direction at time t (linear between
    /// frames; the direction renormalised), computed once per time node and shared by all the
    /// receiver points evaluated at that time. `None` without a colour track; a track the
    /// light's kind does not use may be absent.
    pub(super) fn state(&self, t: f64, fps: f64) -> Option<LightState> {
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
    pub(super) fn gathered_from(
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
                // Most points a spot's transfer visits lie outside its cone or behind the
                // receiver: they are rejected before the square root and the divisions. Both
                // tests imply the exact ones below (the cone's with a margin of 1e-9 of cos²,
                // for cones narrower than a half space, cos > 1e-3), so a point they let pass
                // gets the same value as without them, bit for bit.
                let nd = n.dot(d);
                if nd <= 0.0 {
                    return None;
                }
                if let (LightKind::Spot { .. }, Some(dir)) = (self.kind, st.direction) {
                    let along = -dir.dot(d);
                    if self.cone_cos > 1e-3
                        && (along <= 0.0
                            || along * along < self.cone_cos * self.cone_cos * r2 * (1.0 - 1e-9))
                    {
                        return None;
                    }
                }
                let r = r2.sqrt();
                let c = nd / r;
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
    pub(super) fn misses(
        &self,
        st: &LightState,
        poly: &[DVec3],
        n: DVec3,
        two_sided: bool,
    ) -> bool {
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
                axis_angle - (radius / dist).asin() > self.cone_half + 1e-9
            }
        }
    }
}

/// A light at one time ([`LightTrack::state`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct LightState {
    pub(super) rgb: [f64; 3],
    pub(super) position: Option<DVec3>,
    direction: Option<DVec3>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Light;

    /// A strength track is linear between frames and continues along its last segment past
    /// the clip (the part of an aligned time tree past it, `Clock::aligned`), never below 0.
    #[test]
    fn a_strength_track_continues_its_last_segment_after_the_clip() {
        let v = [[1.0], [3.0], [4.0]];
        let at = |f: f64| strength_track(&v, f / 24.0, 24.0).expect("track")[0];
        assert!((at(0.5) - 2.0).abs() < 1e-12);
        assert!((at(2.0) - 4.0).abs() < 1e-12);
        for f in [2.5, 3.0, 8.0, 100.0] {
            assert!((at(f) - (2.0 + f)).abs() < 1e-9, "frame {f}: {}", at(f));
        }
        assert!((at(-1.0) - 1.0).abs() < 1e-12);
        let down = [[4.0], [3.0]];
        assert_eq!(strength_track(&down, 9.0 / 24.0, 24.0), Some([0.0]));
    }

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

    /// A light transfer's own time segments (`LightTrack::light_segments`): one for a still
    /// point light or a sun of fixed direction whatever their strength does; none (the frames'
    /// rule) for a moving point, a turning sun, an environment and a turning hard-edged spot;
    /// and for a spot turning at a steady rate, the fewest segments of at most 2w of turn each,
    /// over any run of frames.
    #[test]
    fn a_light_asks_for_time_segments_by_its_own_change() {
        let light = |kind, position: Vec<[f64; 3]>, direction: Vec<[f64; 3]>| {
            LightTrack::new(&Light {
                name: "l".into(),
                radius: 0.0,
                kind,
                position,
                direction,
                color: vec![[1.0; 3]],
                intensity: vec![1.0, 9.0, 2.0],
            })
        };
        let down = vec![[0.0, 0.0, -1.0]];
        let still = vec![[0.0, 0.0, 3.0]];
        let moving = vec![[0.0, 0.0, 3.0], [0.5, 0.0, 3.0]];
        let turning: Vec<[f64; 3]> = (0..200)
            .map(|f| {
                let a = 0.01 * f as f64;
                [a.cos() * 0.8, a.sin() * 0.8, -0.6]
            })
            .collect();
        let hard = LightKind::Spot {
            cone_angle: 0.8,
            blend: 0.0,
        };
        let soft = LightKind::Spot {
            cone_angle: 0.8,
            blend: 0.3,
        };
        let cases = [
            (LightKind::Point, &still, &down, Some(1)),
            (LightKind::Point, &moving, &down, None),
            (LightKind::Sun, &still, &down, Some(1)),
            (LightKind::Sun, &still, &turning, None),
            (LightKind::Environment, &still, &down, None),
            (hard, &still, &turning, None),
            (hard, &still, &down, Some(1)),
            (soft, &moving, &turning, None),
        ];
        for (kind, position, direction, want) in cases {
            let got = light(kind, position.clone(), direction.clone()).light_segments(0, 40);
            assert_eq!(got, want, "{kind:?}, {} positions", position.len());
        }
        let spot = light(soft, still, turning.clone());
        // The direction turns about the vertical; its angle per frame is measured from the
        // vectors themselves, independently of the track's accumulated turn.
        let angle = |f: usize| {
            let (a, b) = (
                DVec3::from_array(turning[f]).normalize(),
                DVec3::from_array(turning[f + 1]).normalize(),
            );
            a.dot(b).clamp(-1.0, 1.0).acos()
        };
        let half = 0.4f64;
        let edge = half - (half.cos() + (1.0 - half.cos()) * 0.3).acos();
        for (f0, f1) in [(0, 1), (0, 8), (3, 40), (0, 199), (150, 400)] {
            let travel: f64 = (f0..f1.min(199)).map(angle).sum();
            let s = spot.light_segments(f0, f1).expect("a soft spot") as f64;
            assert!(
                s * 2.0 * edge >= travel * (1.0 - 1e-9),
                "{f0}..{f1}: {s} segments"
            );
            assert!(
                s <= 1.0 || (s - 1.0) * 2.0 * edge < travel,
                "{f0}..{f1}: {s} segments"
            );
        }
    }

    /// A spot's gathered value is Blender's point-light irradiance times its cone mask,
    /// I·cosθ/(π r²)·smoothstep((cos α − cos(θ_c/2)) / ((1 − cos(θ_c/2))·blend)), and zero outside
    /// the cone and behind the receiver, at points spread over the cone's edge (within 1e-7 of
    /// it in cos α, both sides): the early rejections of `gathered_from` reject only what the
    /// full evaluation gives nothing, and leave every other value as the formula computes it.
    #[test]
    fn spot_values_at_and_near_the_cone_edge() {
        let cone = 50f64.to_radians();
        let light = Light {
            name: "s".into(),
            radius: 0.0,
            kind: LightKind::Spot {
                cone_angle: cone,
                blend: 0.2,
            },
            position: vec![[0.0, 0.0, 2.0]],
            direction: vec![[0.0, 0.0, -1.0]],
            color: vec![[1.0; 3]],
            intensity: vec![3.0],
        };
        let track = LightTrack::new(&light);
        let st = track.state(0.0, 24.0).expect("colour track");
        let p = DVec3::new(0.0, 0.0, 2.0);
        let half = cone / 2.0;
        let (c_cone, smooth) = (half.cos(), (1.0 - half.cos()) * 0.2);
        let (mut lit, mut dark) = (0, 0);
        for i in 0..400 {
            // Angles from the axis across the edge, some within 1e-7 of it in cos α.
            let u = f64::from(i) / 399.0;
            let ca = if i % 2 == 0 {
                c_cone + (u - 0.5) * 2e-7
            } else {
                c_cone + (u - 0.5) * 0.6
            };
            let alpha = ca.clamp(-1.0, 1.0).acos();
            let phi = 0.37 * f64::from(i);
            let dir = DVec3::new(
                alpha.sin() * phi.cos(),
                alpha.sin() * phi.sin(),
                -alpha.cos(),
            );
            let x = p + dir * (1.0 + u);
            for n in [DVec3::Z, -DVec3::Z, DVec3::new(0.3, 0.1, 0.9).normalize()] {
                let d = p - x;
                let r2 = d.length_squared();
                let r = r2.sqrt();
                let cos_x = n.dot(d) / r;
                let cos_a = DVec3::new(0.0, 0.0, -1.0).dot(-d / r);
                let want = if cos_x <= 0.0 || cos_a <= c_cone {
                    None
                } else {
                    let v = ((cos_a - c_cone) / smooth).min(1.0);
                    // In the evaluation's own order, so that the values compare bit for bit.
                    let f = cos_x / r2 * (v * v * (3.0 - 2.0 * v));
                    Some(3.0 * (f / std::f64::consts::PI))
                };
                let got = track.gathered_from(&st, x, n, 100.0).map(|(v, _)| v[0]);
                match (want, got) {
                    (None, None) => dark += 1,
                    (Some(w), Some(g)) => {
                        assert_eq!(w.to_bits(), g.to_bits(), "cos α {cos_a}: {g} vs {w}");
                        lit += 1;
                    }
                    _ => panic!("cos α {cos_a}, n {n}: {got:?} vs {want:?}"),
                }
            }
        }
        assert!(lit > 200 && dark > 200, "lit {lit}, dark {dark}");
    }
}
