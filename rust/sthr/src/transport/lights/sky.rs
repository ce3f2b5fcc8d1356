//! Environment lights (DESIGN.md §4, seed §3.1): the cosine-weighted unoccluded fraction of
//! the hemisphere at a point from stratified deterministic shadow rays, and the memo of the
//! static objects' verdicts for a static receiver among moving objects.

use super::track::LightState;
use super::{orthonormal_basis, splitmix64};
use crate::transport::Transport;
use crate::visibility::VisibilityAt;
use glam::DVec3;

impl Transport {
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
    pub(super) fn sky_with_memo(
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
pub(super) struct SkyMemo<'a> {
    pub(super) statics: Option<Box<dyn VisibilityAt + 'a>>,
    pub(super) moving: Vec<u32>,
    pub(super) masks: std::cell::RefCell<Vec<([[u64; 3]; 2], u128)>>,
}

const _: () = assert!(ENV_DIRECTIONS <= 128, "the static-verdict mask is a u128");
