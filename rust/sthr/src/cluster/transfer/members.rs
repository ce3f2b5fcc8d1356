//! The members of a cluster end (seed §3.5): their point-to-point factors in
//! structure-of-arrays form ([`Members`]), an emitting cluster's member brightness, a
//! receiving cluster's member irradiance (the distribution of a link's light over its
//! members, immediate push) and each receiving member's own visibility of the emitter.

use crate::geometry::{point_to_polygon, PlacedFace};
use crate::hierarchy::{ElemId, Hierarchy};
use crate::transport::{splitmix64, Transport};
use glam::DVec3;
use std::sync::atomic::Ordering;

/// Within NEAR·√A of a member's centroid (√A: the side of a square member) the point-to-point
/// kernel A cosθ cosθ′ / (π r²) is replaced by the exact point-to-polygon factor. Against a
/// 300 × 300 quadrature of a square, the point-to-point kernel is +67 % from the centre of a
/// face to the face beside it at a right angle; at 2, 3 and 4 sides' distance +15, +7 and +4 %
/// (a perpendicular face) and −3.5, −2 and −1 % (a facing one, 45° off axis). The regularised
/// A cosθ cosθ′ / (π r² + A), exact on the axis of a disc, is 11 and 5 % low off axis at 2 and
/// 3 sides; it made the links from clusters to faces 3–7 % dark in the lit room.
const NEAR: f64 = 3.0;

/// Shadow rays per receiving member of a cluster link, for its share of the link's light
/// ([`Transport::member_visibility`]).
const MEMBER_RAYS: usize = 4;

/// A fixed pseudo-random point (a, b) ∈ [0, 1)² for sample `q` of a patch: the same place in
/// the face's own frame at every time and in every link.
pub(super) fn face_jitter(patch: u32, q: u64) -> (f64, f64) {
    let hsh = splitmix64(u64::from(patch).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ q);
    let unit = |v: u64| (v >> 11) as f64 / (1u64 << 53) as f64;
    (unit(hsh), unit(splitmix64(hsh)))
}

/// Cluster members (centroid, normal, area, two-sidedness) in structure-of-arrays form, so that
/// the point-to-point kernels over many members vectorise. Each value is computed with the same
/// operations in the same order as the scalar form g = A cosθ_x cosθ_y / (π r²) (with
/// d = y − x, r² = max(d·d, 10⁻³⁰⁰), cosθ_x = n_x·d / r, cosθ_y = −n_y·d / r), so the results are
/// the same numbers.
pub(super) struct Members {
    x: [Vec<f64>; 3],
    n: [Vec<f64>; 3],
    area: Vec<f64>,
    two_sided: Vec<bool>,
}

impl Members {
    pub(super) fn new(items: impl ExactSizeIterator<Item = (DVec3, DVec3, f64, bool)>) -> Self {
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
    /// receiver point x with normal n; cosθ_j is taken as |cosθ_j| for a two-sided member. For
    /// members nearer than [`NEAR`] √A_j, where that point-to-point kernel is off by more than
    /// a few per cent, `exact(j)`: the point-to-polygon factor F(x, n → P_j).
    #[inline(never)]
    pub(super) fn factors_to(&self, x: DVec3, n: DVec3, exact: &dyn Fn(usize) -> f64) -> Vec<f64> {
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
            out[j] = self.area[j] * cx * cy.max(0.0) / (std::f64::consts::PI * r2);
        }
        for (j, o) in out.iter_mut().enumerate() {
            let d = DVec3::new(yx[j], yy[j], yz[j]) - x;
            if d.length_squared() < NEAR * NEAR * self.area[j] {
                *o = exact(j);
            }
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

impl Transport {
    /// Brightness β_j of each member of an emitting cluster: its largest channel of time-mean
    /// radiance, at least a hundredth of the brightest member's for the members that can ever
    /// send light (ρ > 0 or emission; 1 for them where every member is still dark), 0 for the
    /// others.
    pub(crate) fn member_brightness(&self, h: &Hierarchy, c: &crate::cluster::Cluster) -> Vec<f64> {
        let b: Vec<f64> = c
            .members
            .iter()
            .map(|&m| (0..3).map(|ch| h.get(m).b[ch][0]).fold(0.0, f64::max))
            .collect();
        let can_send = |m: ElemId| {
            let p = &self.patches[h.get(m).patch as usize];
            p.rho.iter().any(|v| *v > 0.0) || p.emission.iter().any(|v| *v > 0.0)
        };
        let top = b.iter().copied().fold(0.0, f64::max);
        // Members that can send light but have none yet (indirect light not arrived when the
        // link is computed) keep a hundredth of the brightest: at zero, where every lit member
        // is coplanar with the receiver, no member got a shadow ray and the link carried nothing
        // for the rest of the solve (a right wall's corner cluster lost 5 % of its light).
        let floor = if top > 0.0 { 0.01 * top } else { 1.0 };
        c.members
            .iter()
            .zip(b)
            .map(|(&m, v)| if can_send(m) { v.max(floor) } else { v })
            .collect()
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
    pub(super) fn member_irradiance(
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

    /// Visible fraction V_i of the emitter from each receiving member i of cluster `k` at time
    /// t, for the immediate push (seed §3.5): the link's mean visibility Ṽ(t) comes from a few
    /// sample points, and handing it to every member alike gives a member the emitter cannot
    /// reach (a floor face under a rug 5 mm above it) the light of those it can (on SHELF the
    /// rug came out 0.81 of the unclustered solve, docs/algorithm.md). One ray goes to each of
    /// [`MEMBER_RAYS`] targets, each from its own place on the member (fixed in the face's
    /// frame, so that the rays sample the member's area too): for a cluster emitter, its
    /// members picked at the quantiles of β_j A_j; for a face emitter, its corners moved
    /// halfway to its centroid. Each ray is weighted by its target's share and by the
    /// point-to-point factor between the member and the target, so that a target behind the
    /// member counts for nothing:
    ///
    /// V_i = Σ_r w_r g_ir v_ir / Σ_r w_r g_ir.
    ///
    /// Members that reflect nothing or face away from every target get 1 (their share is 0 or
    /// unused). The rays are tested against the link's shaft candidates at t.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn member_visibility(
        &self,
        h: &Hierarchy,
        cl: &crate::cluster::Clusters,
        k: u32,
        l: u32,
        t: f64,
        beta: &[f64],
        occluders: Option<&crate::transport::Occluders>,
    ) -> Vec<f64> {
        use crate::cluster::is_cluster;
        let recv = cl.get(k);
        // Targets: (point, normal, weight, object, face).
        let mut targets: Vec<(DVec3, DVec3, f64, (u32, u32))> = Vec::new();
        if is_cluster(l) {
            let c = cl.get(l);
            let weight: Vec<f64> = c
                .members
                .iter()
                .zip(beta)
                .map(|(&e, b)| b * h.get(e).area)
                .collect();
            for (j, w) in crate::cluster::quantile_picks(&weight, MEMBER_RAYS) {
                let p = &self.patches[h.get(c.members[j]).patch as usize];
                let (y, ny) = self.centroid_at(h, c.members[j], t);
                targets.push((y, ny, w, (p.object, p.face)));
            }
        } else {
            let el = h.get(l);
            let f = self.place(el.patch, t);
            let (poly, n) = f.polygon(&el.region);
            let centre = poly[..n].iter().copied().sum::<DVec3>() / n as f64;
            let p = &self.patches[el.patch as usize];
            for q in &poly[..n] {
                targets.push((0.5 * (*q + centre), f.normal, 1.0, (p.object, p.face)));
            }
        }
        let snapshot = self.snapshot(t, occluders);
        let mut cast = 0u64;
        let out = recv
            .members
            .iter()
            .map(|&e| {
                let el = h.get(e);
                let rp = &self.patches[el.patch as usize];
                if rp.rho.iter().all(|r| *r == 0.0) {
                    return 1.0;
                }
                let face = self.place(el.patch, t);
                let n = face.normal;
                let (mut seen, mut total) = (0.0, 0.0);
                for (q, &(y, ny, w, ends)) in targets.iter().enumerate() {
                    let (a, b) = face_jitter(el.patch, q as u64 + 1);
                    let (mut a, mut b) = (0.1 + 0.8 * a, 0.1 + 0.8 * b);
                    if el.region.is_tri() && a + b > 1.0 {
                        (a, b) = (1.0 - a, 1.0 - b);
                    }
                    let x = face.point(el.region.to_face(a, b));
                    let d = y - x;
                    let r2 = d.length_squared().max(1e-300);
                    let cx = n.dot(d);
                    let cy = -ny.dot(d);
                    let cx = if rp.two_sided { cx.abs() } else { cx.max(0.0) };
                    let cy = if is_cluster(l) { cy.abs() } else { cy.max(0.0) };
                    let g = w * cx * cy / (r2 * r2);
                    if g <= 0.0 {
                        continue;
                    }
                    total += g;
                    let visible = snapshot.as_ref().is_none_or(|s| {
                        cast += 1;
                        s.visible(x, y, [(rp.object, rp.face), ends])
                    });
                    if visible {
                        seen += g;
                    }
                }
                if total > 0.0 {
                    seen / total
                } else {
                    1.0
                }
            })
            .collect();
        self.rays.fetch_add(cast, Ordering::Relaxed);
        out
    }
}
