//! Steps 3–4: gather I_k = Σ_l I_kl·B_l over the links (f64, in link order) and push-pull
//! every face's tree.

use super::*;

impl Solver<'_> {
    /// Radiance coefficients of a link's source times its matrix: what the receiver gathers
    /// (before the per-member cosines of a cluster receiver).
    pub(super) fn link_value(&self, l: &Link) -> Rgb {
        let order = self.h.order;
        match l.source {
            Source::Light(_) => l.coef,
            Source::Element(e) if is_cluster(e) => {
                // Delayed pull: the members' radiance mixed by their weights, B̃ = Σ_j ŵ_j B_j
                // (ŵ_j = w_j / Σ w, coefficient by coefficient), then carried by the link's
                // matrix, which holds the time dependence of the total factor over the link's
                // interval.
                let mut mix = ZERO;
                let total: f64 = l.emit_w.iter().map(|w| f64::from(*w)).sum();
                if total <= 0.0 {
                    return ZERO;
                }
                for (m, w) in self.clusters.get(e).members.iter().zip(&l.emit_w) {
                    let b = &self.h.get(*m).b;
                    let w = f64::from(*w) / total;
                    for ch in 0..3 {
                        for i in 0..order {
                            mix[ch][i] += w * b[ch][i];
                        }
                    }
                }
                let mut out = ZERO;
                for ch in 0..3 {
                    for i in 0..order {
                        out[ch][i] = (0..order).map(|j| l.coef[i][j] * mix[ch][j]).sum();
                    }
                }
                out
            }
            Source::Element(e) => {
                let b = &self.h.get(e).b;
                let mut out = ZERO;
                for ch in 0..3 {
                    for i in 0..order {
                        out[ch][i] = (0..order).map(|j| l.coef[i][j] * b[ch][j]).sum();
                    }
                }
                out
            }
        }
    }

    /// The elements a link deposits on, with weights: the receiver itself, or each member of a
    /// receiving cluster with its cosine (immediate push).
    pub(super) fn link_targets(&self, l: &Link) -> Vec<(ElemId, f64)> {
        if is_cluster(l.receiver) {
            let c = self.clusters.get(l.receiver);
            c.members
                .iter()
                .zip(&l.control)
                .map(|(m, w)| (*m, f64::from(*w)))
                .collect()
        } else {
            vec![(l.receiver, 1.0)]
        }
    }

    /// Step 3: I_k = Σ_l I_kl·B_l (and light vectors), summed in link order.
    pub(super) fn gather(&mut self) {
        let order = self.h.order;
        let this = &*self;
        let contrib: Vec<Rgb> = this
            .links
            .par_iter()
            .with_min_len(64)
            .map(|l| this.link_value(l))
            .collect();
        for e in &mut self.h.elements {
            e.gathered = ZERO;
        }
        for (l, c) in self.links.iter().zip(contrib) {
            if is_cluster(l.receiver) {
                let members = &self.clusters.get(l.receiver).members;
                for (m, w) in members.iter().zip(&l.control) {
                    let g = &mut self.h.elements[*m as usize].gathered;
                    let w = f64::from(*w);
                    for ch in 0..3 {
                        for i in 0..order {
                            g[ch][i] += w * c[ch][i];
                        }
                    }
                }
            } else {
                let g = &mut self.h.elements[l.receiver as usize].gathered;
                for ch in 0..3 {
                    for i in 0..order {
                        g[ch][i] += c[ch][i];
                    }
                }
            }
        }
        // Time detail (crate::time_detail): each element link also deposits its emitter's
        // detail over the time leaves of its receiver; computed in parallel, added in link
        // order.
        let this = &*self;
        let time_detail = self.time_detail();
        let detail: Vec<Vec<(ElemId, Rgb)>> = this
            .links
            .par_iter()
            .with_min_len(64)
            .map(|l| match l.source {
                Source::Element(e)
                    if !is_cluster(e)
                        && !is_cluster(l.receiver)
                        && time_detail
                        && crate::time_detail::has_detail(&this.h, l.receiver, e) =>
                {
                    crate::time_detail::deposits(
                        &this.h,
                        &this.profiles,
                        l.receiver,
                        e,
                        l.coef[0][0],
                    )
                }
                _ => Vec::new(),
            })
            .collect();
        for d in detail {
            for (n, v) in d {
                let g = &mut self.h.elements[n as usize].gathered;
                for ch in 0..3 {
                    for i in 0..order {
                        g[ch][i] += v[ch][i];
                    }
                }
            }
        }
    }

    /// Step 4: push-pull every face's tree; returns the largest change of a radiance coefficient.
    pub(super) fn push_pull(&mut self) -> f64 {
        let h = &self.h;
        let rho = &self.rho;
        let updates: Vec<Vec<(ElemId, Rgb)>> = h
            .roots
            .par_iter()
            .map(|&r| {
                let mut out = Vec::new();
                h.push_pull(r, &ZERO, rho[h.get(r).patch as usize], &mut out);
                out
            })
            .collect();
        let order = self.h.order;
        let mut delta: f64 = 0.0;
        for u in updates {
            for (id, b) in u {
                let e = &mut self.h.elements[id as usize];
                for ch in 0..3 {
                    for i in 0..order {
                        delta = delta.max((b[ch][i] - e.b[ch][i]).abs());
                    }
                }
                e.b = b;
            }
        }
        self.clusters.update(&self.h);
        delta
    }
}
