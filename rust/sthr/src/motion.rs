//! Rigid motion of an object, sampled per frame and evaluated at any time t.
//!
//! Each frame's `world_from_object` is decomposed as M = T · R · S (translation, rotation,
//! per-axis scale; shear is rejected). Between frames i and i+1 translation and scale are
//! interpolated linearly and rotation by slerp along the **shorter arc**: a rotation of more than
//! 180° between two frames is taken the other way round, as any keyframe interpolator must
//! without more information. Past the last frame (t ∈ [t_{N−1}, N/fps)) the last segment is
//! extrapolated, so linear motions stay linear over the whole animation domain.

use glam::{DAffine3, DMat3, DQuat, DVec3};

/// A row-major 4×4 affine matrix (Blender's `matrix_world` layout, last row 0 0 0 1).
pub type Matrix4 = [[f64; 4]; 4];

/// The identity matrix.
pub const IDENTITY: Matrix4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// A translation matrix.
#[must_use]
pub fn translation(x: f64, y: f64, z: f64) -> Matrix4 {
    let mut m = IDENTITY;
    m[0][3] = x;
    m[1][3] = y;
    m[2][3] = z;
    m
}

/// A decomposed affine transform: translation, rotation and per-axis scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trs {
    /// Translation.
    pub translation: DVec3,
    /// Rotation (unit quaternion).
    pub rotation: DQuat,
    /// Per-axis scale (a negative x scale encodes a mirror).
    pub scale: DVec3,
}

impl Trs {
    /// Decompose a row-major matrix.
    ///
    /// # Errors
    /// A human-readable reason if the matrix is not affine, singular or shearing.
    pub fn from_matrix(m: &Matrix4) -> Result<Self, String> {
        if m[3][0].abs() > 1e-9
            || m[3][1].abs() > 1e-9
            || m[3][2].abs() > 1e-9
            || (m[3][3] - 1.0).abs() > 1e-9
        {
            return Err("not affine (last row must be 0 0 0 1)".into());
        }
        let col = |j: usize| DVec3::new(m[0][j], m[1][j], m[2][j]);
        let (c0, c1, c2) = (col(0), col(1), col(2));
        let (n0, n1, n2) = (c0.length(), c1.length(), c2.length());
        let nmax = n0.max(n1).max(n2);
        if nmax.is_nan()
            || nmax <= 0.0
            || n0 < 1e-12 * nmax.max(1.0)
            || n1 < 1e-12 * nmax.max(1.0)
            || n2 < 1e-12 * nmax.max(1.0)
        {
            return Err("singular (a zero scale)".into());
        }
        let tol = 1e-6;
        if c0.dot(c1).abs() > tol * n0 * n1
            || c0.dot(c2).abs() > tol * n0 * n2
            || c1.dot(c2).abs() > tol * n1 * n2
        {
            return Err("shearing (the axes are not orthogonal); only rotation, translation and scale are supported".into());
        }
        let mut scale = DVec3::new(n0, n1, n2);
        let mut r = DMat3::from_cols(c0 / n0, c1 / n1, c2 / n2);
        if r.determinant() < 0.0 {
            scale.x = -scale.x;
            r = DMat3::from_cols(-r.x_axis, r.y_axis, r.z_axis);
        }
        Ok(Trs {
            translation: DVec3::new(m[0][3], m[1][3], m[2][3]),
            rotation: DQuat::from_mat3(&r).normalize(),
            scale,
        })
    }

    /// The transform as an affine map.
    #[must_use]
    pub fn to_affine(&self) -> DAffine3 {
        DAffine3::from_scale_rotation_translation(self.scale, self.rotation, self.translation)
    }

    /// Interpolate (or extrapolate, for s outside [0, 1]) between two decompositions.
    #[must_use]
    pub fn interpolate(&self, other: &Trs, s: f64) -> Trs {
        Trs {
            translation: self.translation.lerp(other.translation, s),
            rotation: slerp_extrapolating(self.rotation, other.rotation, s),
            scale: self.scale.lerp(other.scale, s),
        }
    }
}

/// The row-major matrix of an affine map.
fn matrix4_of(a: &DAffine3) -> Matrix4 {
    let mut mm = IDENTITY;
    for r in 0..3 {
        for c in 0..3 {
            mm[r][c] = a.matrix3.col(c)[r];
        }
        mm[r][3] = a.translation[r];
    }
    mm
}

/// The bulge factor of [`RigidMotion::bounds_over`] between two samples: a point at distance r
/// leaves the chord by at most r·(smax·θ²/8 + |Δs|·θ/2).
fn pad_factor(p: &Trs, q: &Trs) -> f64 {
    let theta = p.rotation.angle_between(q.rotation);
    let smax = p.scale.abs().max(q.scale.abs()).max_element();
    let ds = (p.scale - q.scale).abs().max_element();
    smax * theta * theta / 8.0 + ds * theta / 2.0
}

/// Slerp along the shorter arc that also extrapolates for s outside [0, 1].
fn slerp_extrapolating(a: DQuat, b: DQuat, s: f64) -> DQuat {
    let b = if a.dot(b) < 0.0 { -b } else { b };
    let d = a.dot(b).clamp(-1.0, 1.0);
    let theta = d.acos();
    if theta < 1e-9 {
        return a;
    }
    let sa = ((1.0 - s) * theta).sin() / theta.sin();
    let sb = (s * theta).sin() / theta.sin();
    (a * sa + b * sb).normalize()
}

/// The rigid motion of one object over the animation.
#[derive(Debug, Clone)]
pub struct RigidMotion {
    keys: Vec<Trs>,
    affines: Vec<DAffine3>,
    fps: f64,
    /// A moving motion at the frame times f/fps, f = 0..=N: `at`, `trs_at`, and the rotation pad
    /// factor smax·θ²/8 + |Δs|·θ/2 from frame f − 1 to f (0 for f = 0), exactly as
    /// [`Self::bounds_over`] would compute them; it reads them here instead of evaluating the
    /// motion at every frame of an interval again.
    frames: Vec<(DAffine3, Trs, f64)>,
}

impl RigidMotion {
    /// Build from per-frame matrices (1 entry = static). Matrices must already be validated.
    #[must_use]
    pub fn from_matrices(mats: &[Matrix4], fps: f64) -> Self {
        let mats: &[Matrix4] = if mats.is_empty() { &[IDENTITY] } else { mats };
        let mut keys: Vec<Trs> = mats
            .iter()
            .map(|m| {
                Trs::from_matrix(m).unwrap_or(Trs {
                    translation: DVec3::ZERO,
                    rotation: DQuat::IDENTITY,
                    scale: DVec3::ONE,
                })
            })
            .collect();
        // Drop a track that never changes: the static fast path.
        if keys.windows(2).all(|w| w[0] == w[1]) {
            keys.truncate(1);
        }
        let affines = keys.iter().map(Trs::to_affine).collect();
        let mut m = RigidMotion {
            keys,
            affines,
            fps,
            frames: Vec::new(),
        };
        if !m.is_static() {
            let mut prev: Option<Trs> = None;
            m.frames = (0..=m.keys.len())
                .map(|f| {
                    let t = f as f64 / m.fps;
                    let trs = m.trs_at(t);
                    let pad = prev.map_or(0.0, |p| pad_factor(&p, &trs));
                    prev = Some(trs);
                    (m.at(t), trs, pad)
                })
                .collect();
        }
        m
    }

    /// A motion that never moves.
    #[must_use]
    pub fn fixed(m: DAffine3) -> Self {
        Self::from_matrices(&[matrix4_of(&m)], 1.0)
    }

    /// True when the object does not move at all.
    #[must_use]
    pub fn is_static(&self) -> bool {
        self.keys.len() == 1
    }

    /// True when the motion only translates: every key has no rotation and unit scale, so
    /// world_from_object(t) is x ↦ x + T(t) at every t (interpolation keeps both exactly).
    #[must_use]
    pub fn is_translation(&self) -> bool {
        self.keys
            .iter()
            .all(|k| k.rotation == DQuat::IDENTITY && k.scale == DVec3::ONE)
    }

    /// True when two motions are the same function of time (their relative geometry is fixed).
    #[must_use]
    pub fn same_as(&self, other: &RigidMotion) -> bool {
        self.keys == other.keys
    }

    /// world_from_object at time t.
    #[must_use]
    pub fn at(&self, t: f64) -> DAffine3 {
        let n = self.keys.len();
        if n == 1 {
            return self.affines[0];
        }
        // Along the last segment through the frame after the last, held from frame n on.
        let u = (t * self.fps).clamp(0.0, n as f64);
        let i = (u.floor() as usize).min(n - 2);
        let s = u - i as f64;
        if s == 0.0 {
            return self.affines[i];
        }
        self.keys[i].interpolate(&self.keys[i + 1], s).to_affine()
    }

    /// A conservative world-space bounding box of the object-space box [lo, hi] over the
    /// time interval [ta, tb].
    ///
    /// The box is the union of the exactly transformed boxes at ta, tb and every frame in between,
    /// padded for the bulge of a rotating point away from the chord between two samples:
    /// a point at distance r from the pivot rotating by θ leaves the chord by at most
    /// r·(1 − cos(θ/2)) ≤ r·θ²/8, and a scale change Δs adds at most r·|Δs|·θ/2.
    #[must_use]
    pub fn bounds_over(&self, lo: DVec3, hi: DVec3, ta: f64, tb: f64) -> (DVec3, DVec3) {
        // The sample times, each frame time tagged with its frame (for the per-frame cache).
        let mut times: Vec<(f64, Option<usize>)> = vec![(ta, None), (tb, None)];
        if !self.is_static() {
            let fa = (ta * self.fps).ceil() as i64;
            let fb = (tb * self.fps).floor() as i64;
            for f in fa.max(0)..=fb {
                let cached = usize::try_from(f).ok().filter(|&i| i < self.frames.len());
                times.push((f as f64 / self.fps, cached));
            }
        }
        times.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut bmin = DVec3::splat(f64::INFINITY);
        let mut bmax = DVec3::splat(f64::NEG_INFINITY);
        let radius = lo.abs().max(hi.abs()).length();
        let mut pad: f64 = 0.0;
        let mut prev: Option<(Trs, Option<usize>)> = None;
        for &(t, frame) in &times {
            let a = frame.map_or_else(|| self.at(t), |f| self.frames[f].0);
            for c in 0..8 {
                let p = DVec3::new(
                    if c & 1 == 0 { lo.x } else { hi.x },
                    if c & 2 == 0 { lo.y } else { hi.y },
                    if c & 4 == 0 { lo.z } else { hi.z },
                );
                let w = a.transform_point3(p);
                bmin = bmin.min(w);
                bmax = bmax.max(w);
            }
            if !self.is_static() {
                let trs = frame.map_or_else(|| self.trs_at(t), |f| self.frames[f].1);
                if let Some((p, pf)) = prev {
                    let factor = match (pf, frame) {
                        (Some(i), Some(j)) if j == i + 1 => self.frames[j].2,
                        _ => pad_factor(&p, &trs),
                    };
                    pad = pad.max(radius * factor);
                }
                prev = Some((trs, frame));
            }
        }
        (bmin - DVec3::splat(pad), bmax + DVec3::splat(pad))
    }

    fn trs_at(&self, t: f64) -> Trs {
        let n = self.keys.len();
        if n == 1 {
            return self.keys[0];
        }
        let u = (t * self.fps).clamp(0.0, n as f64);
        let i = (u.floor() as usize).min(n - 2);
        self.keys[i].interpolate(&self.keys[i + 1], u - i as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A moving object keeps moving along its last frame step through the frame after the
    /// last, and stands still from there on: the part of an aligned time tree past the clip
    /// (`Clock::aligned`) sees it where it ends.
    #[test]
    fn a_motion_is_held_after_the_clip() {
        let mats: Vec<Matrix4> = (0..3)
            .map(|f| {
                matrix4_of(&DAffine3::from_translation(DVec3::new(
                    f64::from(f),
                    0.0,
                    0.0,
                )))
            })
            .collect();
        let m = RigidMotion::from_matrices(&mats, 24.0);
        let x = |f: f64| m.at(f / 24.0).translation.x;
        assert!((x(1.5) - 1.5).abs() < 1e-12);
        assert!((x(2.5) - 2.5).abs() < 1e-12);
        for f in [3.0, 4.0, 50.0] {
            assert!((x(f) - 3.0).abs() < 1e-12, "frame {f}: {}", x(f));
        }
        let (lo, hi) = m.bounds_over(DVec3::ZERO, DVec3::ZERO, 0.0, 40.0 / 24.0);
        assert!((lo.x - 0.0).abs() < 1e-9 && (hi.x - 3.0).abs() < 1e-9);
    }

    #[test]
    fn decomposition_round_trips() {
        let r = DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.0);
        let a = DAffine3::from_scale_rotation_translation(
            DVec3::new(2.0, 0.5, 1.5),
            r,
            DVec3::new(1.0, 2.0, 3.0),
        );
        let m = RigidMotion::fixed(a);
        let b = m.at(0.7);
        assert!(a.matrix3.abs_diff_eq(b.matrix3, 1e-12));
        assert!((a.translation - b.translation).length() < 1e-12);
    }

    #[test]
    fn shear_and_singular_are_rejected() {
        let mut m = IDENTITY;
        m[0][1] = 0.5;
        assert!(Trs::from_matrix(&m)
            .expect_err("must be rejected")
            .contains("shear"));
        let mut m = IDENTITY;
        m[1][1] = 0.0;
        assert!(Trs::from_matrix(&m)
            .expect_err("must be rejected")
            .contains("singular"));
    }

    #[test]
    fn translation_is_linear_and_extrapolates() {
        let m = RigidMotion::from_matrices(
            &[translation(0.0, 0.0, 1.0), translation(0.0, 0.0, 2.0)],
            2.0,
        );
        assert!((m.at(0.25).translation.z - 1.5).abs() < 1e-12);
        assert!((m.at(0.75).translation.z - 2.5).abs() < 1e-12);
    }

    /// The per-frame cache changes no bit of a swept box: a copy without it (every frame
    /// evaluated again, the code path before the cache) gives the same boxes over intervals
    /// that start and end on frames, between frames and past the last frame.
    #[test]
    fn cached_frames_give_the_same_bounds() {
        let mats: Vec<Matrix4> = (0..30)
            .map(|i| {
                let f = i as f64;
                let a = DAffine3::from_scale_rotation_translation(
                    DVec3::new(1.0 + 0.01 * f, 1.0, 0.9),
                    DQuat::from_euler(glam::EulerRot::XYZ, 0.2 * f.sin(), 0.07 * f, 0.5),
                    DVec3::new(0.1 * f, f.cos(), 0.0),
                );
                matrix4_of(&a)
            })
            .collect();
        let m = RigidMotion::from_matrices(&mats, 25.0);
        assert_eq!(m.frames.len(), 31);
        let mut bare = m.clone();
        bare.frames.clear();
        let (lo, hi) = (DVec3::new(-0.3, -0.1, 0.0), DVec3::new(0.2, 0.4, 1.1));
        let duration = 30.0 / 25.0;
        for (a, b) in [
            (0.0, duration),
            (0.0, 0.5 * duration),
            (0.013, 0.77),
            (0.4, 0.4 + 1e-3),
        ] {
            assert_eq!(
                m.bounds_over(lo, hi, a, b),
                bare.bounds_over(lo, hi, a, b),
                "[{a}, {b}]"
            );
        }
        for k in 0..64u32 {
            let (a, b) = (
                f64::from(k) / 64.0 * duration,
                f64::from(k + 1) / 64.0 * duration,
            );
            assert_eq!(
                m.bounds_over(lo, hi, a, b),
                bare.bounds_over(lo, hi, a, b),
                "[{a}, {b}]"
            );
        }
    }

    #[test]
    fn interval_bounds_contain_the_moving_box() {
        let mats: Vec<Matrix4> = (0..5)
            .map(|i| {
                let a = DAffine3::from_rotation_z(i as f64 * 0.9)
                    * DAffine3::from_translation(DVec3::new(1.0, 0.0, 0.0));
                matrix4_of(&a)
            })
            .collect();
        let m = RigidMotion::from_matrices(&mats, 1.0);
        let (lo, hi) = (DVec3::splat(-0.1), DVec3::splat(0.1));
        let (bmin, bmax) = m.bounds_over(lo, hi, 0.0, 4.0);
        for k in 0..=400 {
            let t = k as f64 * 0.01;
            let p = m.at(t).transform_point3(DVec3::new(0.1, 0.1, 0.1));
            assert!(
                p.cmpge(bmin - 1e-12).all() && p.cmple(bmax + 1e-12).all(),
                "t={t} p={p}"
            );
        }
    }
}
