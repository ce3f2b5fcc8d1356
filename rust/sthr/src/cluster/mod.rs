//! Lazy clustering (seed §3.3, §3.5; notes/theory.md §4): groups of faces that exchange light as
//! one unit while they are far apart or dim, so that no O(n²) initial linking is needed.
//!
//! The solve starts from one root cluster holding every face and its self-link. Refining a cluster
//! link splits the larger cluster lazily: the root first into one cluster per rigid motion (all
//! static geometry is one motion), then by one octree step on the member centroids (in the
//! motion's own frame; a median split when they all fall in one octant); clusters of at most four
//! faces split into the faces.
//!
//! Transfers (this implementation's choices, documented in docs/algorithm.md):
//! - **emission** from a cluster is isotropic: a cluster of area A and area-mean radiance B̄
//!   sends I(x) = B̄ · (A/4) · cosθ_x / (π r²) · Ṽ to a receiver point x (A/4 is the mean projected
//!   area of a surface set over all directions), with r measured from the cluster's centre;
//! - **reception** is oriented (immediate push): the irradiance arriving at a cluster, measured on
//!   a plane facing the emitter, is handed to each contained face times its cosθᵢ towards the
//!   emitter's centre;
//! - Ṽ is the fraction of unblocked shadow rays between sampled member faces;
//! - the oracle bounds a cluster link's error by ρ_max · B_max · g_max, with g_max the largest
//!   geometric factor (without visibility) a receiver point can have over the link's interval:
//!   min(c, A_l/(π d²)) from the two boxes swept over the interval (d their gap, c = 1, or 2 for
//!   a two-sided receiver), tightened by the sampled maximum where the boxes are apart
//!   ([`Transport::cluster_transfer`]); it refines above ε.
//!
//! Cluster links start over the whole animation. A refined one is split in time when one half of
//! its interval would then pass the oracle (an end moving away or coming close: the half-interval
//! clusters are bounded by their own swept boxes, seed §3.3), else in space.
//! Once both ends are faces, the receiver is taken over exactly the link's interval: its
//! elements over that interval, split in time as needed (the contained surface duplicated).

pub mod control;
mod transfer;
pub use transfer::ClusterTransfer;

use crate::basis::Interval;
use crate::hierarchy::{ElemId, Hierarchy, Rgb, ZERO};
use crate::transport::Transport;
use glam::DVec3;

/// Node ids with this bit set are clusters; others are elements.
pub const CLUSTER_BIT: u32 = 1 << 31;

/// Whether a node id names a cluster.
#[must_use]
pub fn is_cluster(id: u32) -> bool {
    id & CLUSTER_BIT != 0
}

/// One cluster of faces.
#[derive(Debug, Clone)]
pub struct Cluster {
    /// Root elements of the faces it holds.
    pub members: Vec<ElemId>,
    /// Child nodes once split (cluster ids with `CLUSTER_BIT`, or face roots).
    pub children: Option<Vec<u32>>,
    /// World box swept over the animation.
    pub lo: DVec3,
    /// World box swept over the animation.
    pub hi: DVec3,
    /// Total face area.
    pub area: f64,
    /// Area-mean radiance coefficients of the members.
    pub b: Rgb,
    /// Largest time-mean radiance of a member.
    pub b_max: f64,
    /// Largest reflectance of a member.
    pub rho_max: f64,
    /// The members grouped by rigid motion (see [`MotionGroup`]).
    pub groups: Vec<MotionGroup>,
    /// When every member lies in one plane, faces one way and moves with one motion: that
    /// motion and the plane in its own space (unit normal n, offset n·x). Two such nodes in
    /// the same plane of the same motion never exchange light.
    pub plane: Option<Plane>,
}

/// A plane n·x = d in the space of rigid motion `motion` (see [`Cluster::plane`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Motion index.
    pub motion: u32,
    /// Unit normal.
    pub normal: DVec3,
    /// Offset n·x.
    pub offset: f64,
}

impl Plane {
    /// The plane of element `e` in its motion's space, with `scale` the size its offsets are
    /// compared on (the element's largest extent).
    #[must_use]
    pub fn of_element(tr: &Transport, h: &Hierarchy, e: ElemId) -> (Plane, f64) {
        let el = h.get(e);
        let p = &tr.patches[el.patch as usize];
        let local = p.place(&glam::DAffine3::IDENTITY);
        let (poly, n) = local.polygon(&el.region);
        let size = (1..n)
            .map(|i| (poly[i] - poly[0]).length())
            .fold(0.0, f64::max);
        (
            Plane {
                motion: p.motion,
                normal: local.normal,
                offset: local.normal.dot(poly[0]),
            },
            size,
        )
    }

    /// Whether two planes are the same (normals within 1e-9, offsets within 1e-9 of `scale`).
    #[must_use]
    pub fn same(&self, o: &Plane, scale: f64) -> bool {
        self.motion == o.motion
            && (self.normal - o.normal).length() < 1e-9
            && (self.offset - o.offset).abs() <= 1e-9 * scale.max(1e-300)
    }
}

/// The members of a cluster that share one rigid motion.
///
/// A cluster transfer needs every member's centroid x̄ᵢ(t) and normal nᵢ(t) at each time node
/// (seed §3.3, §3.5). They depend on t only through the motion M(t), so [`Transport::cluster_frames`]
/// evaluates M(t) once per group instead of once per member; a static group's
/// frames do not depend on t at all and are kept here, computed once when the cluster is built.
#[derive(Debug, Clone)]
pub struct MotionGroup {
    /// Index of the motion in [`Transport::motions`].
    pub motion: u32,
    /// Positions (in [`Cluster::members`]) of the members with this motion, increasing.
    pub members: Vec<u32>,
    /// For a static motion: each member's world centroid and unit normal, as
    /// [`Transport::centroid_at`] gives them at any time (the same values, bit for bit).
    pub fixed: Option<Vec<(DVec3, DVec3)>>,
    /// Box of the members in the motion's own space (swept by M(t) for a sub-interval's box).
    pub local: (DVec3, DVec3),
}

/// All clusters of a solve.
#[derive(Debug, Clone, Default)]
pub struct Clusters {
    /// The arena (index = id without `CLUSTER_BIT`).
    pub nodes: Vec<Cluster>,
}

impl Clusters {
    /// The root cluster over every face.
    #[must_use]
    pub fn with_root(tr: &Transport, h: &Hierarchy) -> Self {
        let mut c = Clusters::default();
        c.add(tr, h, h.roots.clone());
        c
    }

    fn add(&mut self, tr: &Transport, h: &Hierarchy, members: Vec<ElemId>) -> u32 {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        let mut area = 0.0;
        let mut rho_max: f64 = 0.0;
        for &m in &members {
            let (a, b) = tr.element_box(h, m, Interval::ROOT);
            lo = lo.min(a);
            hi = hi.max(b);
            area += h.get(m).area;
            rho_max = tr.patches[h.get(m).patch as usize]
                .rho
                .iter()
                .copied()
                .fold(rho_max, f64::max);
        }
        let mut groups: Vec<MotionGroup> = Vec::new();
        for (i, &m) in members.iter().enumerate() {
            let motion = tr.patches[h.get(m).patch as usize].motion;
            let i = i as u32;
            match groups.iter_mut().find(|g| g.motion == motion) {
                Some(g) => g.members.push(i),
                None => groups.push(MotionGroup {
                    motion,
                    members: vec![i],
                    fixed: None,
                    local: (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
                }),
            }
        }
        for g in &mut groups {
            for &i in &g.members {
                let (a, b) = tr.element_local_box(h, members[i as usize]);
                g.local = (g.local.0.min(a), g.local.1.max(b));
            }
        }
        let t = tr.clock.clip_mid();
        for g in &mut groups {
            if tr.motions[g.motion as usize].is_static() {
                g.fixed = Some(
                    g.members
                        .iter()
                        .map(|&i| tr.centroid_at(h, members[i as usize], t))
                        .collect(),
                );
            }
        }
        let plane = {
            let scale = (hi - lo).length();
            let first = members.first().map(|&m| Plane::of_element(tr, h, m).0);
            first.filter(|p0| {
                members
                    .iter()
                    .all(|&m| Plane::of_element(tr, h, m).0.same(p0, scale))
            })
        };
        let mut c = Cluster {
            members,
            children: None,
            lo,
            hi,
            area,
            b: ZERO,
            b_max: 0.0,
            rho_max,
            groups,
            plane,
        };
        c.refresh(h);
        self.nodes.push(c);
        (self.nodes.len() as u32 - 1) | CLUSTER_BIT
    }

    /// Cluster by node id.
    #[must_use]
    pub fn get(&self, id: u32) -> &Cluster {
        &self.nodes[(id & !CLUSTER_BIT) as usize]
    }

    /// Half the diagonal of a cluster's box.
    #[must_use]
    pub fn radius(&self, id: u32) -> f64 {
        let c = self.get(id);
        0.5 * (c.hi - c.lo).length()
    }

    /// World box of a cluster swept over `iv` (seed §3.3: a cluster over a sub-interval is
    /// bounded by its members' motion over that interval only): the box kept for the whole
    /// animation, or each motion group's local box swept by its motion over `iv`.
    #[must_use]
    pub fn box_over(&self, id: u32, tr: &Transport, iv: Interval) -> (DVec3, DVec3) {
        let c = self.get(id);
        if iv == Interval::ROOT || tr.clock.fixed.is_some() {
            return (c.lo, c.hi);
        }
        let (a, b) = tr.clock.bounds(iv);
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for g in &c.groups {
            let (gl, gh) = tr.motions[g.motion as usize].bounds_over(g.local.0, g.local.1, a, b);
            lo = lo.min(gl);
            hi = hi.max(gh);
        }
        // Never looser than the whole animation's box.
        (lo.max(c.lo), hi.min(c.hi))
    }

    /// Half the diagonal of a cluster's box swept over `iv`.
    #[must_use]
    pub fn radius_over(&self, id: u32, tr: &Transport, iv: Interval) -> f64 {
        let (lo, hi) = self.box_over(id, tr, iv);
        0.5 * (hi - lo).length()
    }

    /// Children of a cluster, splitting it on first use (see the module documentation).
    pub fn split(&mut self, id: u32, tr: &Transport, h: &Hierarchy) -> Vec<u32> {
        if let Some(ch) = &self.get(id).children {
            return ch.clone();
        }
        let members = self.get(id).members.clone();
        let groups: Vec<Vec<ElemId>> = if members.len() <= 4 {
            Vec::new()
        } else {
            let motion_of = |m: ElemId| {
                let p = &tr.patches[h.get(m).patch as usize];
                if tr.motions[p.motion as usize].is_static() {
                    u32::MAX
                } else {
                    p.motion
                }
            };
            let mut by_motion: Vec<(u32, Vec<ElemId>)> = Vec::new();
            for &m in &members {
                let k = motion_of(m);
                match by_motion.iter_mut().find(|(key, _)| *key == k) {
                    Some((_, v)) => v.push(m),
                    None => by_motion.push((k, vec![m])),
                }
            }
            if by_motion.len() > 1 {
                by_motion.into_iter().map(|(_, v)| v).collect()
            } else {
                octree_step(tr, h, &members)
            }
        };
        let children: Vec<u32> = if groups.is_empty() {
            members
        } else {
            groups
                .into_iter()
                .map(|g| {
                    if g.len() == 1 {
                        g[0]
                    } else {
                        self.add(tr, h, g)
                    }
                })
                .collect()
        };
        self.nodes[(id & !CLUSTER_BIT) as usize].children = Some(children.clone());
        children
    }

    /// Refresh each cluster's area-mean radiance from its members.
    pub fn update(&mut self, h: &Hierarchy) {
        for c in &mut self.nodes {
            c.refresh(h);
        }
    }
}

impl Cluster {
    /// Area-mean radiance coefficients and the largest member radiance, from the members.
    fn refresh(&mut self, h: &Hierarchy) {
        let order = h.order;
        let mut b = ZERO;
        let mut b_max: f64 = 0.0;
        for &m in &self.members {
            let e = h.get(m);
            for ch in 0..3 {
                for i in 0..order {
                    b[ch][i] += e.area * e.b[ch][i];
                }
                b_max = b_max.max(e.b[ch][0]);
            }
        }
        let inv = if self.area > 0.0 {
            1.0 / self.area
        } else {
            0.0
        };
        for ch in 0..3 {
            for i in 0..order {
                b[ch][i] *= inv;
            }
        }
        self.b = b;
        self.b_max = b_max;
    }
}

/// One Christensen-style octree step on member centroids, in the motion's own frame when every
/// member moves with one rigid motion (the split is then the same at every time, seed §3.3),
/// else in the world at mid-animation; a median split on the longest axis when every centroid
/// falls into one octant.
fn octree_step(tr: &Transport, h: &Hierarchy, members: &[ElemId]) -> Vec<Vec<ElemId>> {
    let motion_of = |m: ElemId| tr.patches[h.get(m).patch as usize].motion;
    let one_motion = members.first().is_some_and(|&m0| {
        !tr.motions[motion_of(m0) as usize].is_static()
            && members.iter().all(|&m| motion_of(m) == motion_of(m0))
    });
    let t = tr.clock.clip_mid();
    let centroid = |m: ElemId| {
        let f = if one_motion {
            tr.patches[h.get(m).patch as usize].place(&glam::DAffine3::IDENTITY)
        } else {
            tr.place(h.get(m).patch, t)
        };
        let (p, n) = f.polygon(&h.get(m).region);
        p[..n].iter().copied().sum::<DVec3>() / n as f64
    };
    let cs: Vec<DVec3> = members.iter().map(|&m| centroid(m)).collect();
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for c in &cs {
        lo = lo.min(*c);
        hi = hi.max(*c);
    }
    let mid = 0.5 * (lo + hi);
    let mut oct: Vec<Vec<ElemId>> = vec![Vec::new(); 8];
    for (m, c) in members.iter().zip(&cs) {
        let k = usize::from(c.x > mid.x)
            | (usize::from(c.y > mid.y) << 1)
            | (usize::from(c.z > mid.z) << 2);
        oct[k].push(*m);
    }
    oct.retain(|v| !v.is_empty());
    if oct.len() > 1 {
        return oct;
    }
    let ext = hi - lo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mut idx: Vec<usize> = (0..members.len()).collect();
    idx.sort_by(|&a, &b| cs[a][axis].total_cmp(&cs[b][axis]).then(a.cmp(&b)));
    let half = idx.len() / 2;
    vec![
        idx[..half].iter().map(|&i| members[i]).collect(),
        idx[half..].iter().map(|&i| members[i]).collect(),
    ]
}

/// Deterministic importance picks: the items at the quantiles (q + ½)/n of the cumulative
/// weights, n = min(k, number of items with weight > 0), each standing for W/n of the total W;
/// an item picked several times is returned once with the sum of its shares. Items with a
/// weight above W/n are always picked. Returns (index, share) in increasing index order, every
/// item with its own weight when there are at most k of them, and nothing when W = 0.
pub(crate) fn quantile_picks(weights: &[f64], k: usize) -> Vec<(usize, f64)> {
    let total: f64 = weights.iter().sum();
    let positive = weights.iter().filter(|w| **w > 0.0).count();
    if total.is_nan() || total <= 0.0 || k == 0 {
        return Vec::new();
    }
    if positive <= k {
        return weights
            .iter()
            .enumerate()
            .filter(|(_, w)| **w > 0.0)
            .map(|(j, w)| (j, *w))
            .collect();
    }
    let share = total / k as f64;
    let mut out: Vec<(usize, f64)> = Vec::with_capacity(k);
    let mut acc = 0.0;
    let mut q = 0usize;
    for (j, &w) in weights.iter().enumerate() {
        acc += w;
        while q < k && (q as f64 + 0.5) * share < acc {
            match out.last_mut() {
                Some((last, s)) if *last == j => *s += share,
                _ => out.push((j, share)),
            }
            q += 1;
        }
    }
    // Rounding can leave the last quantile unassigned: give it to the last positive item.
    if q < k {
        if let Some(j) = weights.iter().rposition(|w| *w > 0.0) {
            match out.last_mut() {
                Some((last, s)) if *last == j => *s += share * (k - q) as f64,
                _ => out.push((j, share * (k - q) as f64)),
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::quantile_picks;

    #[test]
    fn quantile_picks_keep_the_total_and_every_heavy_item() {
        // Few items: each with its own weight.
        assert_eq!(
            quantile_picks(&[0.0, 2.0, 0.0, 3.0], 4),
            vec![(1, 2.0), (3, 3.0)]
        );
        // Many items: the shares sum to the total, and an item above total/k is picked.
        let mut w: Vec<f64> = (0..100).map(|i| f64::from(i % 7)).collect();
        w[42] = 500.0;
        let total: f64 = w.iter().sum();
        let picks = quantile_picks(&w, 8);
        let sum: f64 = picks.iter().map(|p| p.1).sum();
        assert!((sum - total).abs() < 1e-9 * total, "{sum} vs {total}");
        assert!(picks
            .iter()
            .any(|p| p.0 == 42 && p.1 >= 500.0 - total / 8.0));
        assert!(picks.windows(2).all(|p| p[0].0 < p[1].0));
        assert!(quantile_picks(&[0.0; 5], 3).is_empty());
    }
}
