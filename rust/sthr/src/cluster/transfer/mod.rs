//! Transfers of links with a cluster at one end or both (seed §3.5): the computed link
//! ([`ClusterTransfer`]) and [`Transport::cluster_transfer`], which integrates a link's kernel
//! over its interval, casts its shadow rays and bounds it. The members' factors, brightness and
//! visibility are in [`members`]; one end's geometry at a time node (frames, centroids, sample
//! points) in [`node`].

mod members;
mod node;

use crate::basis::{phi, Interval, Mat, MAX_ORDER};
use crate::hierarchy::{ElemId, Hierarchy};
use crate::transport::{LinkRays, Transport};
use crate::visibility::Shaft;
use glam::DVec3;
use node::NodeGeom;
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

impl Transport {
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
        let clock = Clock::clip(s.frames.count, s.frames.fps, 0);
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
