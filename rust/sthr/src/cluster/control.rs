//! The refinement oracle of seed §3.4 for links with a cluster at one end or both: at control
//! points on the receiver and control times in the link's interval, the radiance the link
//! delivers is compared with what the emitter's members deliver there by their own transfers.
//!
//! A cluster link is an approximation of its members' transfers (seed §3.5): one visibility
//! Ṽ(t) for all of them, point-to-point factors between member centroids, a receiving member's
//! share from its unoccluded irradiance, time means of per-member weights. A bound on the size
//! of the transfer (ρ_max·B_max·g_max) says how much a link can matter, not how wrong it is
//! (notes/cluster-error.md), so a link whose bound exceeds ε is judged here:
//!
//! e(c, τ) = ρ_c (P(c, τ) − D(c, τ)),
//!
//! - P, what the link predicts at control point c and time τ: for a face receiver k,
//!   Σᵢ vᵢ Φᵢ^{T_k}(τ) with v the link's gathered coefficients (Haar in space: the same at every
//!   point of k); for a cluster receiver, member c's share u_c (the immediate push) times that;
//! - D, the direct value from the members' own transfers,
//!   D(c, τ) = Σ_j B_j(τ) F(x_c, n_c → P_j(τ)) V(x_c, P_j, τ), with Lambert's exact
//!   point-to-polygon factor F for every member j of the emitter and shadow rays for the
//!   members that carry the most (the remaining members, which carry less than a tenth of D or
//!   are beyond the eighth, take the visible fraction of those tested, weighted by what they
//!   carry).
//!
//! The control points are the receiver face's oracle points, or up to eight members of a
//! receiving cluster (four picked by ρ·u, what they are handed, four by ρ·A, so that a member
//! the link hands nothing but the emitter lights is seen too), each at its centroid and its
//! corners moved a tenth of the way in, with its own normal. The control times are the link interval's (both ends included). The errors feed
//! [`crate::oracle::decide`]: refine above ε, in time where the errors vary more in time than
//! in space.

use crate::basis::{phi, Interval};
use crate::cluster::{is_cluster, Clusters};
use crate::hierarchy::{Children, ElemId, Hierarchy, Rgb};
use crate::transport::Transport;
use crate::visibility::{Visibility, VisibilityAt};
use glam::DVec3;

/// A cluster link as the oracle sees it.
pub struct ClusterLink<'a> {
    /// Receiver: a cluster id (with `CLUSTER_BIT`) or an element.
    pub receiver: u32,
    /// Emitter: a cluster id or an element.
    pub emitter: u32,
    /// The part of the animation the link covers.
    pub interval: Interval,
    /// What the link gathers (coefficients over the receiver's own interval, per channel).
    pub value: Rgb,
    /// For a cluster receiver: each member's share u_i of the gathered value.
    pub shares: &'a [f32],
    /// The link's kernel does not change over its interval (static ends, static occluders):
    /// geometry and visibility are evaluated once.
    pub constant: bool,
}

/// Members tested with shadow rays per control point and time, at most.
const RAY_MEMBERS: usize = 8;

/// A control point: position, normal, patch, reflectance, and the share of the link's value it
/// is handed (1 on a face receiver).
struct ControlPoint {
    x: DVec3,
    n: DVec3,
    patch: u32,
    rho: [f64; 3],
    share: f64,
    /// Whether this point starts a group of points on one member, whose visible fractions
    /// the others of the group reuse (a member's corners share its centroid's).
    leads: bool,
}

/// Radiance of element `e` at time t from the deepest time split holding t (an element split
/// in time carries its time detail in its children; below a space split, the area mean).
#[must_use]
pub fn value_at(tr: &Transport, h: &Hierarchy, e: ElemId, t: f64) -> [f64; 3] {
    let mut id = e;
    while let Children::Time(ids) = h.get(id).children {
        id = ids[h.get(id).interval.child_of(t, tr.clock.duration)];
    }
    tr.eval(h, id, t)
}

/// The errors e(c, τ) of a cluster link (module docs).
#[derive(Debug, Clone)]
pub struct ClusterErrors {
    /// Channel-summed signed errors, control-point major (`errors[c * times + m]`).
    pub errors: Vec<f64>,
    /// Control points.
    pub points: usize,
    /// Control times.
    pub times: usize,
    /// Largest channel's mean error over the control points and times, with its sign: the
    /// link's bias on its receiver.
    pub mean: f64,
    /// Largest |e(c, τ) − mean| over the channels, points and times.
    pub max_deviation: f64,
    /// Mean of the predicted reflected radiance ρ·P over the points and times (channel mean).
    pub predicted: f64,
}

/// The errors e(c, τ) of a cluster link (module docs).
#[must_use]
pub fn cluster_errors(
    tr: &Transport,
    h: &Hierarchy,
    cl: &Clusters,
    link: &ClusterLink<'_>,
) -> ClusterErrors {
    let clock = &tr.clock;
    let times = if link.constant {
        // The kernel is the same at every time: the radiance of the members still changes,
        // so the error is read at the interval's ends and middle.
        let (a, b) = tr.clock.bounds(link.interval);
        if clock.fixed.is_some() {
            vec![clock.mid(link.interval)]
        } else {
            vec![a, 0.5 * (a + b), b]
        }
    } else {
        clock.control_times(link.interval)
    };
    let nt = times.len();
    let own = if is_cluster(link.receiver) {
        Interval::ROOT
    } else {
        h.get(link.receiver).interval
    };
    // The emitter's parts: the face itself, or every member of the cluster.
    let parts: Vec<ElemId> = if is_cluster(link.emitter) {
        cl.get(link.emitter).members.clone()
    } else {
        vec![link.emitter]
    };
    let mut geometry: Option<Vec<Vec<(f64, f64)>>> = None;
    let mut err: Vec<f64> = Vec::new();
    let mut nc = 0;
    // Per channel: every error (for the deviation from the mean), their sum.
    let mut all: [Vec<f64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let (mut pred_sum, mut pred_n) = (0.0, 0usize);
    for (m, &tau) in times.iter().enumerate() {
        let t_geom = if link.constant {
            clock.mid(link.interval)
        } else {
            tau
        };
        let points = control_points(tr, h, cl, link, t_geom);
        if err.is_empty() {
            nc = points.len();
            err = vec![0.0; nc * nt];
        }
        // Per control point, per emitter part: the unoccluded factor F and its visible
        // fraction V. Computed once for a constant kernel.
        if geometry.is_none() || !link.constant {
            geometry = Some(part_factors(tr, h, &parts, &points, t_geom, tau));
        }
        let Some(geom) = &geometry else { continue };
        let s = clock.s(own, tau);
        let mut pred = [0.0; 3];
        for (ch, p) in pred.iter_mut().enumerate() {
            *p = (0..tr.order).map(|i| link.value[ch][i] * phi(i, s)).sum();
        }
        let b: Vec<[f64; 3]> = parts.iter().map(|&e| value_at(tr, h, e, tau)).collect();
        for (c, (p, g)) in points.iter().zip(geom).enumerate() {
            let mut sum = 0.0;
            for ch in 0..3 {
                let d: f64 = b.iter().zip(g).map(|(bj, (f, v))| bj[ch] * f * v).sum();
                let e = p.rho[ch] * (p.share * pred[ch] - d);
                pred_sum += p.rho[ch] * p.share * pred[ch];
                pred_n += 1;
                all[ch].push(e);
                sum += e;
            }
            if c < nc {
                err[c * nt + m] = sum;
            }
        }
    }
    let (mut mean, mut max_deviation) = (0.0f64, 0.0f64);
    for v in &all {
        let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
        if m.abs() > mean.abs() {
            mean = m;
        }
        max_deviation = v
            .iter()
            .map(|e| (e - m).abs())
            .fold(max_deviation, f64::max);
    }
    ClusterErrors {
        errors: err,
        points: nc,
        times: nt,
        mean,
        max_deviation,
        predicted: pred_sum / pred_n.max(1) as f64,
    }
}

/// The control points of the link's receiver at time t (module docs).
fn control_points(
    tr: &Transport,
    h: &Hierarchy,
    cl: &Clusters,
    link: &ClusterLink<'_>,
    t: f64,
) -> Vec<ControlPoint> {
    if !is_cluster(link.receiver) {
        let ek = h.get(link.receiver);
        let f = tr.place(ek.patch, t);
        let rho = tr.patches[ek.patch as usize].rho;
        return tr
            .control_points(&ek.region)
            .iter()
            .map(|ab| ControlPoint {
                x: f.point(ek.region.to_face(ab[0], ab[1])),
                n: f.normal,
                patch: ek.patch,
                rho,
                share: 1.0,
                leads: true,
            })
            .collect();
    }
    let c = cl.get(link.receiver);
    let rho_of = |i: usize| tr.patches[h.get(c.members[i]).patch as usize].rho;
    let rho_max = |i: usize| rho_of(i).iter().copied().fold(0.0, f64::max);
    let by_share: Vec<f64> = (0..c.members.len())
        .map(|i| rho_max(i) * f64::from(link.shares.get(i).copied().unwrap_or(0.0)))
        .collect();
    let by_area: Vec<f64> = (0..c.members.len())
        .map(|i| rho_max(i) * h.get(c.members[i]).area)
        .collect();
    let mut picked: Vec<usize> = pick_distinct(&by_share, 3);
    for i in pick_distinct(&by_area, 6) {
        if picked.len() >= 6 {
            break;
        }
        if !picked.contains(&i) {
            picked.push(i);
        }
    }
    picked.sort_unstable();
    // Each picked member at its centroid and at its corners moved a tenth of the way in: the
    // link hands a member one value over its whole face, so the spread of the direct value
    // over the face is part of the link's error.
    let mut out = Vec::with_capacity(5 * picked.len());
    for i in picked {
        let el = h.get(c.members[i]);
        let f = tr.place(el.patch, t);
        let (poly, n) = f.polygon(&el.region);
        let centre = poly[..n].iter().copied().sum::<DVec3>() / n as f64;
        let share = f64::from(link.shares.get(i).copied().unwrap_or(0.0));
        let rho = rho_of(i);
        for (j, x) in std::iter::once(centre)
            .chain(poly[..n].iter().map(|q| *q + 0.1 * (centre - *q)))
            .enumerate()
        {
            out.push(ControlPoint {
                x,
                n: f.normal,
                patch: el.patch,
                rho,
                share,
                leads: j == 0,
            });
        }
    }
    out
}

/// Up to `k` distinct indices with positive weight, at the quantiles of the cumulative weights
/// (every item above a k-th of the total is among them), in increasing order.
fn pick_distinct(weights: &[f64], k: usize) -> Vec<usize> {
    crate::cluster::quantile_picks(weights, k)
        .into_iter()
        .map(|(j, _)| j)
        .collect()
}

/// For the control points at time t (geometry) and τ (radiance weights for choosing the rays):
/// each emitter part's unoccluded factor F(x → P_j) and visible fraction V.
///
/// F is Lambert's exact point-to-polygon factor for parts within four of their radii of x, and
/// the point-to-point factor A_j cosθ_x cosθ_j / (π r²) between x and the part's centroid
/// beyond (within a few per cent there, as the oracle needs). At each group's leading point,
/// shadow rays go to the parts carrying the most (by B_j(τ)·F_j), at most [`RAY_MEMBERS`] of
/// them and until they carry nine tenths of the total: one ray to a part's centroid for the
/// members of a cluster, the emitter's visibility rule for a face emitter; the other parts take
/// the carried-weighted visible fraction of those tested, and the other points of the group
/// the leading point's fractions.
fn part_factors(
    tr: &Transport,
    h: &Hierarchy,
    parts: &[ElemId],
    points: &[ControlPoint],
    t: f64,
    tau: f64,
) -> Vec<Vec<(f64, f64)>> {
    let vis = tr.visibility.at(t);
    part_factors_with(tr, h, parts, points, t, Some(tau), &*vis)
}

/// The point a final gather reads at: x with normal n on `patch`, handed the whole value.
fn gathered_point(tr: &Transport, x: DVec3, n: DVec3, patch: u32) -> ControlPoint {
    ControlPoint {
        x,
        n,
        patch,
        rho: tr.patches[patch as usize].rho,
        share: 1.0,
        leads: true,
    }
}

/// Area-mean radiance of element `e`'s subtree at time t, its leaves' values at t weighted by
/// area, B̄_e(t) = Σ_leaves (A_c / A_e) B_c(t): the time detail of an element split in space
/// before it is split in time (a moving shadow over a face), which its own coefficients hold
/// only as their fit over its interval.
#[must_use]
pub fn subtree_mean_at(tr: &Transport, h: &Hierarchy, e: ElemId, t: f64) -> [f64; 3] {
    let el = h.get(e);
    match el.children {
        Children::None => tr.eval(h, e, t),
        Children::Time(ids) => {
            subtree_mean_at(tr, h, ids[el.interval.child_of(t, tr.clock.duration)], t)
        }
        Children::Space(ids) => {
            let total: f64 = ids.iter().map(|&c| h.get(c).area).sum();
            if total <= 0.0 {
                return tr.eval(h, e, t);
            }
            let mut out = [0.0; 3];
            for c in ids {
                let b = subtree_mean_at(tr, h, c, t);
                let w = h.get(c).area / total;
                for ch in 0..3 {
                    out[ch] += w * b[ch];
                }
            }
            out
        }
    }
}

/// D(x, t) = Σ_j B_j(t) w_j for weights from [`member_weights`], B_j(t) the member's
/// [`subtree_mean_at`].
#[must_use]
pub fn members_send(
    tr: &Transport,
    h: &Hierarchy,
    members: &[ElemId],
    w: &[f64],
    t: f64,
) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (&e, &w) in members.iter().zip(w) {
        if w > 0.0 {
            let b = subtree_mean_at(tr, h, e, t);
            for ch in 0..3 {
                out[ch] += b[ch] * w;
            }
        }
    }
    out
}

/// [`part_factors`] against a given snapshot of the scene.
#[allow(clippy::too_many_arguments)]
fn part_factors_with(
    tr: &Transport,
    h: &Hierarchy,
    parts: &[ElemId],
    points: &[ControlPoint],
    t: f64,
    tau: Option<f64>,
    vis: &dyn VisibilityAt,
) -> Vec<Vec<(f64, f64)>> {
    let geom = PartGeometry::new(tr, h, parts, t, tau);
    let mut cast = 0u64;
    let mut out: Vec<Vec<(f64, f64)>> = Vec::with_capacity(points.len());
    for p in points {
        let mut row = geom.factors(tr, h, p);
        if !p.leads {
            if let Some(prev) = out.last() {
                for (x, y) in row.iter_mut().zip(prev) {
                    x.1 = y.1;
                }
            }
            out.push(row);
            continue;
        }
        let plan = geom.rays(&row);
        cast += geom.cast(tr, h, p, &mut row, &plan, vis);
        out.push(row);
    }
    tr.rays
        .fetch_add(cast, std::sync::atomic::Ordering::Relaxed);
    out
}

/// What each member of a cluster sends to point x (normal n) of patch `patch` at time t, per
/// unit radiance: w_j = F(x → P_j(t)) V(x, P_j, t), so that the radiance the members send is
///
/// D(x, t) = Σ_j B_j(t) w_j,
///
/// with the oracle's factors and visibility ([`cluster_errors`]: Lambert's exact factor for
/// members near x, point-to-point beyond, shadow rays to the members carrying the most by
/// their time-mean radiance and their visible fraction for the rest). The final gather reads a cluster link's light at a point through it (seed §4;
/// the link itself carries the cluster approximation of seed §3.5); where the link's kernel is
/// constant, one set of weights serves every frame.
///
/// `vis` holds a snapshot of the scene at t, or snapshots at several times when neither x nor
/// any member moves (x, n and the members are then read at t): the factors and
/// the members that get shadow rays are then the same at every time (the members' brightness
/// is their time mean), so they are found once and only the rays are cast at each time,
/// against that time's snapshot (one set of weights per snapshot, each equal to a call with
/// that snapshot alone).
#[allow(clippy::too_many_arguments)]
#[must_use]
pub fn member_weights(
    tr: &Transport,
    h: &Hierarchy,
    members: &[ElemId],
    x: DVec3,
    n: DVec3,
    patch: u32,
    t: f64,
    vis: &[&dyn VisibilityAt],
) -> Vec<Vec<f64>> {
    let point = gathered_point(tr, x, n, patch);
    let geom = PartGeometry::new(tr, h, members, t, None);
    let row = geom.factors(tr, h, &point);
    let plan = geom.rays(&row);
    let mut cast = 0u64;
    let out = vis
        .iter()
        .map(|v| {
            let mut r = row.clone();
            cast += geom.cast(tr, h, &point, &mut r, &plan, *v);
            r.into_iter().map(|(f, v)| f * v).collect()
        })
        .collect();
    tr.rays
        .fetch_add(cast, std::sync::atomic::Ordering::Relaxed);
    out
}

/// The emitter parts placed at one time, their centroids, radii and areas, and their
/// brightness (at τ, or their time means).
struct PartGeometry<'a> {
    parts: &'a [ElemId],
    placed: Vec<crate::geometry::PlacedFace>,
    shape: Vec<(DVec3, f64, f64)>,
    bright: Vec<f64>,
}

/// Which parts get shadow rays (in order) and which take the fraction seen by those.
struct RayPlan {
    carried: Vec<f64>,
    tested: Vec<usize>,
    rest: Vec<usize>,
}

impl<'a> PartGeometry<'a> {
    fn new(tr: &Transport, h: &Hierarchy, parts: &'a [ElemId], t: f64, tau: Option<f64>) -> Self {
        let placed: Vec<_> = parts.iter().map(|&e| tr.place(h.get(e).patch, t)).collect();
        let shape: Vec<(DVec3, f64, f64)> = parts
            .iter()
            .zip(&placed)
            .map(|(&e, f)| {
                let el = h.get(e);
                if el.parent == u32::MAX {
                    let (c, r) = tr.whole_shape(el.patch, t);
                    return (c, r, el.area);
                }
                let (poly, n) = f.polygon(&el.region);
                let c = poly[..n].iter().copied().sum::<DVec3>() / n as f64;
                let r = poly[..n]
                    .iter()
                    .map(|q| (*q - c).length())
                    .fold(0.0, f64::max);
                (c, r, el.area)
            })
            .collect();
        let bright: Vec<f64> = parts
            .iter()
            .map(|&e| {
                let b = match tau {
                    Some(tau) => value_at(tr, h, e, tau),
                    None => [0, 1, 2].map(|ch| h.get(e).b[ch][0]),
                };
                b.iter().copied().fold(0.0, f64::max).max(0.0)
            })
            .collect();
        PartGeometry {
            parts,
            placed,
            shape,
            bright,
        }
    }

    /// Each part's unoccluded factor F(x → P_j) at point p, with visible fraction 1.
    fn factors(&self, tr: &Transport, h: &Hierarchy, p: &ControlPoint) -> Vec<(f64, f64)> {
        let two_x = tr.patches[p.patch as usize].two_sided;
        self.parts
            .iter()
            .zip(&self.placed)
            .zip(&self.shape)
            .map(|((&e, f), &(c, r, a))| {
                let el = h.get(e);
                let d = c - p.x;
                let dist = d.length();
                let f_j = if dist > 4.0 * r {
                    let two_y = tr.patches[el.patch as usize].two_sided;
                    let cx = p.n.dot(d) / dist;
                    let cy = -f.normal.dot(d) / dist;
                    let cx = if two_x { cx.abs() } else { cx.max(0.0) };
                    let cy = if two_y { cy.abs() } else { cy.max(0.0) };
                    a * cx * cy / (std::f64::consts::PI * dist * dist)
                } else {
                    tr.unoccluded_factor(p.x, p.n, p.patch, f, &el.region, el.patch)
                };
                (f_j, 1.0)
            })
            .collect()
    }

    /// The parts carrying the most by B_j·F_j get rays, at most [`RAY_MEMBERS`] of them and
    /// until they carry nine tenths of the total.
    fn rays(&self, row: &[(f64, f64)]) -> RayPlan {
        let carried: Vec<f64> = row
            .iter()
            .zip(&self.bright)
            .map(|((f, _), b)| f * b)
            .collect();
        let total: f64 = carried.iter().sum();
        if total <= 0.0 {
            return RayPlan {
                carried,
                tested: Vec::new(),
                rest: Vec::new(),
            };
        }
        let mut order: Vec<usize> = (0..self.parts.len())
            .filter(|&j| carried[j] > 0.0)
            .collect();
        order.sort_by(|&a, &b| carried[b].total_cmp(&carried[a]).then(a.cmp(&b)));
        let mut covered = 0.0;
        let mut tested = 0usize;
        for &j in &order {
            if tested >= RAY_MEMBERS || covered >= 0.9 * total {
                break;
            }
            covered += carried[j];
            tested += 1;
        }
        let rest = order.split_off(tested);
        RayPlan {
            carried,
            tested: order,
            rest,
        }
    }

    /// Casts the plan's rays from p against `vis`, sets the visible fractions in `row` (the
    /// untested parts the carried-weighted fraction of the tested ones) and returns the number
    /// of rays.
    fn cast(
        &self,
        tr: &Transport,
        h: &Hierarchy,
        p: &ControlPoint,
        row: &mut [(f64, f64)],
        plan: &RayPlan,
        vis: &dyn VisibilityAt,
    ) -> u64 {
        if plan.tested.is_empty() {
            return 0;
        }
        let mut cast = 0u64;
        let (mut covered, mut seen) = (0.0, 0.0);
        let rp = &tr.patches[p.patch as usize];
        for &j in &plan.tested {
            let el = h.get(self.parts[j]);
            let v = if self.parts.len() == 1 {
                tr.visible_fraction(
                    p.x,
                    p.n,
                    p.patch,
                    &self.placed[j],
                    &el.region,
                    el.patch,
                    &mut |a, b, ends| {
                        cast += 1;
                        vis.visible(a, b, ends)
                    },
                )
            } else {
                let ep = &tr.patches[el.patch as usize];
                cast += 1;
                let ends = [(rp.object, rp.face), (ep.object, ep.face)];
                f64::from(u8::from(vis.visible(p.x, self.shape[j].0, ends)))
            };
            row[j].1 = v;
            covered += plan.carried[j];
            seen += plan.carried[j] * v;
        }
        let rest = if covered > 0.0 { seen / covered } else { 1.0 };
        for &j in &plan.rest {
            row[j].1 = rest;
        }
        cast
    }
}
