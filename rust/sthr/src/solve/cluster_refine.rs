//! Refinement of links with a cluster end (seed §3.5): which pairs can carry light, splitting
//! a cluster link in space or time, and the receivers over a sub-interval.

use super::*;

impl Solver<'_> {
    /// Whether two nodes lie in one plane, facing the same way, and move together: a floor's
    /// parts never light each other (the faces' own test is `Transport::never_facing`).
    pub(super) fn coplanar(&self, a: u32, b: u32) -> bool {
        use crate::cluster::Plane;
        let plane = |id: u32| -> Option<(Plane, f64)> {
            if is_cluster(id) {
                let c = self.clusters.get(id);
                c.plane.map(|p| (p, (c.hi - c.lo).length()))
            } else {
                Some(Plane::of_element(&self.tr, &self.h, id))
            }
        };
        match (plane(a), plane(b)) {
            (Some((pa, sa)), Some((pb, sb))) => {
                let two_sided = |id: u32| {
                    let faces: Vec<ElemId> = if is_cluster(id) {
                        self.clusters.get(id).members.clone()
                    } else {
                        vec![id]
                    };
                    faces
                        .iter()
                        .any(|&m| self.tr.patches[self.h.get(m).patch as usize].two_sided)
                };
                pa.same(&pb, sa.max(sb)) && !two_sided(a) && !two_sided(b)
            }
            _ => false,
        }
    }

    /// What element `e` gathers in all, from its radiance: Σ_c (B_c − Lₑ_c)/ρ_c over the
    /// channels with ρ_c > 0 (time means; the units of a link's gathered value).
    pub(super) fn irradiance_of(&self, e: ElemId) -> f64 {
        let el = self.h.get(e);
        let rho = self.rho[el.patch as usize];
        (0..3)
            .filter(|&ch| rho[ch] > 0.0)
            .map(|ch| ((el.b[ch][0] - el.emission[ch][0]) / rho[ch]).max(0.0))
            .sum()
    }

    /// Whether every face of a node (a cluster or an element) has ρ = 0.
    pub(super) fn node_black(&self, id: u32) -> bool {
        let black = |e: ElemId| {
            self.tr.patches[self.h.get(e).patch as usize]
                .rho
                .iter()
                .all(|v| *v == 0.0)
        };
        if is_cluster(id) {
            self.clusters.get(id).members.iter().all(|&m| black(m))
        } else {
            black(id)
        }
    }

    /// Whether no face of a node can ever send light: ρ = 0 and no emission.
    pub(super) fn node_dark(&self, id: u32) -> bool {
        let dark = |e: ElemId| {
            let p = &self.tr.patches[self.h.get(e).patch as usize];
            p.rho.iter().all(|v| *v == 0.0) && p.emission.iter().all(|v| *v == 0.0)
        };
        if is_cluster(id) {
            self.clusters.get(id).members.iter().all(|&m| dark(m))
        } else {
            dark(id)
        }
    }

    /// Whether a face-to-face link can carry light at all (see `initial_links`).
    pub(super) fn surface_pair_ok(&self, k: ElemId, l: ElemId) -> bool {
        let (pk, pl) = (
            &self.tr.patches[self.h.get(k).patch as usize],
            &self.tr.patches[self.h.get(l).patch as usize],
        );
        let emitter_dark =
            pl.rho.iter().all(|v| *v == 0.0) && pl.emission.iter().all(|v| *v == 0.0);
        let receiver_black = pk.rho.iter().all(|v| *v == 0.0);
        k != l && !emitter_dark && !receiver_black && !self.tr.never_facing(&self.h, k, l)
    }

    /// Refine a link with a cluster end over `iv`: in time, the same ends over each half of
    /// `iv`; in space, split the larger cluster (lazily, by its box over `iv`) and link the parts
    /// over `iv`. Where both ends are then faces, the link becomes an element link whose
    /// receiver covers exactly `iv` (the face's elements over `iv`, split in time as needed:
    /// the contained surface duplicated over each half-interval, seed §3.3).
    pub(super) fn refine_cluster(
        &mut self,
        k: u32,
        src: Source,
        iv: Interval,
        time: bool,
    ) -> Vec<Link> {
        let Source::Element(l) = src else {
            return Vec::new();
        };
        if time {
            self.stats.cluster_time_splits += 1;
            let mut out = Vec::new();
            for c in iv.children() {
                if is_cluster(k) {
                    out.push(Link {
                        interval: c,
                        ..Link::new(k, src)
                    });
                } else {
                    // A face receiver is taken over each half (split in time as needed), so
                    // that what the link delivers over the half lands on a basis over the half.
                    for r in self.receivers_over(k, c) {
                        out.push(Link {
                            interval: c,
                            ..Link::new(r, src)
                        });
                    }
                }
            }
            return out;
        }
        let mut pairs = Vec::new();
        let push = |s: &Self, a: u32, b: u32, out: &mut Vec<(u32, u32)>| {
            if a == b && !is_cluster(a) {
                return;
            }
            if !is_cluster(a) && !is_cluster(b) && !s.surface_pair_ok(a, b) {
                return;
            }
            // A receiver that reflects nothing, or an emitter that can never send light (black
            // and not emitting), carries no light: no link, as between faces.
            if s.node_black(a) || s.node_dark(b) || s.coplanar(a, b) {
                return;
            }
            out.push((a, b));
        };
        if k == l {
            let kids = self.clusters.split(k, &self.tr, &self.h);
            for &a in &kids {
                for &b in &kids {
                    push(self, a, b, &mut pairs);
                }
            }
        } else if is_cluster(k)
            && (!is_cluster(l)
                || self.clusters.radius_over(k, &self.tr, iv)
                    >= self.clusters.radius_over(l, &self.tr, iv))
        {
            for c in self.clusters.split(k, &self.tr, &self.h) {
                push(self, c, l, &mut pairs);
            }
        } else {
            for c in self.clusters.split(l, &self.tr, &self.h) {
                push(self, k, c, &mut pairs);
            }
        }
        let mut out = Vec::with_capacity(pairs.len());
        for (a, b) in pairs {
            if is_cluster(a) || is_cluster(b) {
                out.push(Link {
                    interval: iv,
                    ..Link::new(a, Source::Element(b))
                });
            } else {
                for r in self.receivers_over(a, iv) {
                    out.push(Link::new(r, Source::Element(b)));
                }
            }
        }
        out
    }

    /// The elements of `e`'s subtree over exactly `iv` (⊆ e's interval) that together cover
    /// e's region: time children towards `iv` (leaves are split in time as needed), every space
    /// child on the way.
    pub(super) fn receivers_over(&mut self, e: ElemId, iv: Interval) -> Vec<ElemId> {
        let mut out = Vec::new();
        let mut stack = vec![e];
        while let Some(x) = stack.pop() {
            let ix = self.h.get(x).interval;
            if ix == iv || !iv.within(ix) {
                out.push(x);
                continue;
            }
            match self.h.get(x).children {
                Children::Space(ids) => stack.extend(ids.iter().rev()),
                Children::Time(ids) => {
                    stack.extend(
                        ids.into_iter()
                            .filter(|&c| iv.within(self.h.get(c).interval)),
                    );
                }
                Children::None => {
                    if self.tr.can_split_time(ix) {
                        let kids = self.split_time(x);
                        stack.extend(
                            kids.into_iter()
                                .filter(|&c| iv.within(self.h.get(c).interval)),
                        );
                    } else {
                        out.push(x);
                    }
                }
            }
        }
        out
    }
}
