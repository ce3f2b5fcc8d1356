//! Transfers of links with a cluster at one end or both (seed §3.5): member factors,
//! frames, and the cluster transfer itself.

use crate::basis::{phi, Interval, Mat, MAX_ORDER};
use crate::geometry::{point_to_polygon, PlacedFace};
use crate::hierarchy::{ElemId, Hierarchy};
use crate::transport::{splitmix64, LinkRays, Transport};
use crate::visibility::Shaft;
use glam::DVec3;
use std::sync::atomic::Ordering;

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
fn face_jitter(patch: u32, q: u64) -> (f64, f64) {
    let hsh = splitmix64(u64::from(patch).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ q);
    let unit = |v: u64| (v >> 11) as f64 / (1u64 << 53) as f64;
    (unit(hsh), unit(splitmix64(hsh)))
}

/// A member's placed polygon: corners, corner count, normal, two-sidedness.
type PlacedPolygon = ([DVec3; 4], usize, DVec3, bool);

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
    /// receiver point x with normal n; cosθ_j is taken as |cosθ_j| for a two-sided member. For
    /// members nearer than [`NEAR`] √A_j, where that point-to-point kernel is off by more than
    /// a few per cent, `exact(j)`: the point-to-polygon factor F(x, n → P_j).
    #[inline(never)]
    fn factors_to(&self, x: DVec3, n: DVec3, exact: &dyn Fn(usize) -> f64) -> Vec<f64> {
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
    /// For a cluster emitter: the members that get the shadow rays of Ṽ, each with the share
    /// of Σ_j β_j g_j it stands for: eight picks at the quantiles of the cumulative β_j g_j in
    /// member order ([`crate::cluster::quantile_picks`]), a stratified sample of the members
    /// by what they send to x.
    picks: Vec<(usize, f64)>,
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
    fn member_visibility(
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
                    let (mut a, mut b) = face_jitter(el.patch, q as u64);
                    if el.region.is_tri() && a + b > 1.0 {
                        (a, b) = (1.0 - a, 1.0 - b);
                    }
                    let x = face.point(el.region.to_face(a, b));
                    // The member's own normal (turned towards the emitter on a two-sided
                    // member): the emitter members' weights and Ṽ are then what this member
                    // receives. (With the normal towards the emitter's centre, every sample
                    // point weighed the emitter's members as a receiver facing them all would,
                    // and the mix of their radiance was off by up to 5 % on the walls of a room.)
                    let normal = if self.patches[el.patch as usize].two_sided
                        && face.normal.dot(c_emit - x) < 0.0
                    {
                        -face.normal
                    } else {
                        face.normal
                    };
                    pts.push((x, normal, el.patch, share / total / count as f64));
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
            // The placed polygons of the members some sample point is near, placed once.
            let polygons: Vec<std::cell::OnceCell<PlacedPolygon>> = (0..c.members.len())
                .map(|_| std::cell::OnceCell::new())
                .collect();
            pts.iter()
                .map(|&(x, n, _, _)| {
                    let exact = |j: usize| {
                        let (poly, cnt, normal, two) = polygons[j].get_or_init(|| {
                            let el = h.get(c.members[j]);
                            let f = self.place(el.patch, t);
                            let (poly, cnt) = f.polygon(&el.region);
                            (
                                poly,
                                cnt,
                                f.normal,
                                self.patches[el.patch as usize].two_sided,
                            )
                        });
                        point_to_polygon(x, n, &poly[..*cnt], *normal, *two)
                    };
                    let geos = geo_members.factors_to(x, n, &exact);
                    let total: f64 = geos.iter().sum();
                    // Eight stratified picks by β_j g_j. (The eight largest contributors are
                    // a biased sample: from under a lamp hung below a ceiling they are the
                    // ceiling faces the lamp hides.)
                    let picks = if total > 0.0 {
                        let carried: Vec<f64> = geos.iter().zip(beta).map(|(g, b)| b * g).collect();
                        crate::cluster::quantile_picks(&carried, 8)
                    } else {
                        Vec::new()
                    };
                    PointGeom { geos, total, picks }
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
                    picks: Vec::new(),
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
        // Receiving members' areas, for the means of their shares.
        let member_area: Vec<f64> = if is_cluster(k) {
            cl.get(k).members.iter().map(|&e| h.get(e).area).collect()
        } else {
            Vec::new()
        };
        let area_sum = member_area.iter().sum::<f64>().max(1e-300);
        // Each receiving member's own visibility of the emitter, where one measure holds at
        // every time of the link: its kernel is constant (static ends and occluders). Under a
        // moving occluder it changes within the interval; measured at the middle for every
        // link, the lit room's clustered leaf values came out further from the unclustered
        // ones at ε = 0.025 than at 0.1 (relative L1 3.30 % against 3.03 %).
        let member_vis = if is_cluster(k) && constant {
            self.member_visibility(h, cl, k, l, t_mid, &beta, occluders)
        } else {
            vec![1.0; member_area.len()]
        };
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
                    // Visibility Ṽ: shadow rays to the members picked in proportion to what
                    // they send, β_j g_j (by g_j alone, the black ceiling faces a lamp hides
                    // set the lamp's own Ṽ), each weighted by the share it stands for.
                    let rpatch = &self.patches[rp as usize];
                    let (mut seen, mut wsum) = (0.0, 0.0);
                    for &(j, share) in &pg.picks {
                        let e = c.members[j];
                        let ep = &self.patches[h.get(e).patch as usize];
                        if rays.visible(
                            snapshot.as_deref(),
                            x,
                            geom.emit_at[j],
                            [(rpatch.object, rpatch.face), (ep.object, ep.face)],
                        ) {
                            seen += share;
                        }
                        wsum += share;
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
                // Means over the members weighted by area, as the sample points behind Ṽ and
                // the emitter's mix are spread: then Σ_i A_i u_i = Σ_i A_i, and the members
                // are handed the light the samples measured over their area. (Unweighted, a
                // cluster of many small faces and a few large ones handed each face its share
                // of a count, not of an area.)
                let area_mean = |v: &[f64]| {
                    v.iter().zip(&member_area).map(|(x, a)| x * a).sum::<f64>() / area_sum
                };
                let mean = area_mean(&e_i);
                // Member i's share E_i^β / mean E^β: its irradiance weighted by what the
                // emitter's members send, so that a lamp among black faces is spread as the
                // lamp is; the magnitude Ē is geometric.
                let mean_beta = area_mean(&geom.e_beta);
                let base = if mean_beta > 0.0 { &geom.e_beta } else { &e_i };
                // Each member's share follows its own visibility of the emitter (V_i); the
                // magnitude Ē·Ṽ(t) is the sampled points'. A member none of whose rays arrive
                // keeps a millionth of its share: the final gather reads the link at the
                // member's points only where the member has a share, and a face mostly behind
                // a pillar still has lit corners.
                let seen: Vec<f64> = base
                    .iter()
                    .zip(&member_vis)
                    .map(|(e, v)| e * v.max(1e-6))
                    .collect();
                let mean_seen = area_mean(&seen);
                let (dist, norm) = if mean_seen > 0.0 {
                    (&seen, mean_seen)
                } else if mean_beta > 0.0 {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cluster::{Clusters, CLUSTER_BIT};
    use crate::geometry::Region;
    use crate::scene::{Scene, IDENTITY};
    use crate::scenes::quad_mesh;
    use crate::settings::Settings;
    use crate::transport::Clock;

    /// A wall face R, a face A beside it on the same wall that is lit, and a floor face C
    /// that reflects but has no light yet, as when a link is made before the indirect light
    /// has arrived. Returns the transport, the hierarchy (A lit) and the root cluster.
    fn wall_and_floor() -> (Transport, Hierarchy, Clusters) {
        let mut s = Scene::new(1, 1, 24.0);
        let faces = [
            (
                "R",
                [
                    [0.0, 0.0, 2.0],
                    [0.0, 0.2, 2.0],
                    [0.0, 0.2, 2.2],
                    [0.0, 0.0, 2.2],
                ],
            ),
            (
                "A",
                [
                    [0.0, 0.4, 2.0],
                    [0.0, 0.6, 2.0],
                    [0.0, 0.6, 2.2],
                    [0.0, 0.4, 2.2],
                ],
            ),
            (
                "C",
                [
                    [1.0, 0.0, 0.0],
                    [1.2, 0.0, 0.0],
                    [1.2, 0.2, 0.0],
                    [1.0, 0.2, 0.0],
                ],
            ),
        ];
        for (name, corners) in faces {
            s.add_object(name, quad_mesh(corners), [0.5; 3], [0.0; 3], vec![IDENTITY]);
        }
        let st = Settings::default();
        let clock = Clock {
            duration: s.frames.duration(),
            fps: s.frames.fps,
            fixed: None,
            max_level: 0,
        };
        let tr = Transport::new(
            &s,
            clock,
            1,
            st.space_points,
            st.time_points_used(),
            st.visibility_points,
            &[],
        );
        let mut h = Hierarchy::new(1);
        for p in 0..tr.patches.len() as u32 {
            let region = Region::whole(tr.patches[p as usize].n as usize);
            let area = tr.region_area(p, &region, Interval::ROOT);
            h.add_root(p, region, area, tr.emission(p, Interval::ROOT));
        }
        h.elements[1].b = [[1.0; MAX_ORDER]; 3];
        let cl = Clusters::with_root(&tr, &h);
        (tr, h, cl)
    }

    /// The link from a cluster to a face carries the light of a member that is still dark when
    /// the link is computed: C gets a shadow ray and its weight, and the link's factor is R's
    /// form factor to C. (At brightness 0 it got neither, since the only lit member is coplanar
    /// with the receiver; the link then carried nothing for the rest of the solve.) C is 2.4 m
    /// from R, twelve times their size, where the point-to-point factor between sample points and
    /// C's centroid is within (0.2/2.4)² < 1 % of the exact one: the tolerance is 2 %.
    #[test]
    fn a_member_without_light_yet_keeps_its_weight() {
        let (tr, h, cl) = wall_and_floor();
        let normal = |p: u32| tr.place(p, 0.0).normal;
        assert!(normal(0).dot(DVec3::X) > 0.999 && normal(2).dot(DVec3::Z) > 0.999);
        let members = &cl.get(CLUSTER_BIT).members;
        let c = members
            .iter()
            .position(|&m| m == 2)
            .expect("C in the cluster");
        let t = tr.cluster_transfer(&h, &cl, 0, CLUSTER_BIT, Interval::ROOT);
        assert!(t.emit_weights[c] > 0.0, "C's weight {:?}", t.emit_weights);
        let total: f64 = t.emit_weights.iter().map(|w| f64::from(*w)).sum();
        let share_c = f64::from(t.emit_weights[c]) / total;
        // What R gathers once C shines with radiance 1 and the others are dark.
        let gathered = t.matrix[0][0] * share_c;
        let (fc, el) = (tr.place(2, 0.0), h.get(2));
        let exact = {
            let r = h.get(0);
            let fr = tr.place(0, 0.0);
            let x = fr.centroid(&r.region);
            tr.unoccluded_factor(x, fr.normal, 0, &fc, &el.region, 2)
        };
        assert!(
            (gathered - exact).abs() <= 0.02 * exact,
            "gathered {gathered} against the form factor {exact}"
        );
    }
}
