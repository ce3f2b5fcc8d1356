//! Step 1 of the loop: the initial links (every light to every face, faces that can see each
//! other, or the root cluster's self-link), their interaction matrices computed in parallel, and
//! the memory they take.

use super::*;

impl Solver<'_> {
    /// Step 1: roots are already built; link lights and faces, and find the radiance scale.
    pub(super) fn initial_links(&mut self) -> Result<()> {
        let n = self.h.roots.len();
        let mut links = Vec::new();
        for li in 0..self.tr.lights.len() {
            if self.tr.lights[li].dark {
                continue;
            }
            for r in 0..n {
                links.push(Link::new(self.h.roots[r], Source::Light(li as u32)));
            }
        }
        if self.clustered() {
            // Lazy clustering: the root cluster's self-link is the only surface link.
            self.clusters = Clusters::with_root(&self.tr, &self.h);
            self.clusters.update(&self.h);
            let root = crate::cluster::CLUSTER_BIT;
            links.push(Link::new(root, Source::Element(root)));
        }
        // Only faces that can ever be bright need to emit: any face reflects, unless black and dark.
        for k in 0..if self.clustered() { 0 } else { n } {
            for l in 0..n {
                let (rk, rl) = (self.h.roots[k], self.h.roots[l]);
                let pl = &self.tr.patches[self.h.get(rl).patch as usize];
                let pk = &self.tr.patches[self.h.get(rk).patch as usize];
                let emitter_dark =
                    pl.rho.iter().all(|v| *v == 0.0) && pl.emission.iter().all(|v| *v == 0.0);
                let receiver_black = pk.rho.iter().all(|v| *v == 0.0);
                if k == l || emitter_dark || receiver_black || self.tr.never_facing(&self.h, rk, rl)
                {
                    continue;
                }
                links.push(Link::new(rk, Source::Element(rl)));
            }
        }
        self.check_memory(&links)?;
        self.compute(&mut links, "linking")?;
        // Radiance scale: the brightest first-bounce reflected radiance (time mean) of any
        // face; the threshold ε is relative to it. Only if nothing is lit, the brightest emission.
        let mut first = vec![[0.0f64; 3]; self.h.elements.len()];
        for l in &links {
            let v = self.link_value(l);
            for (member, w) in self.link_targets(l) {
                let rho = self.rho[self.h.get(member).patch as usize];
                for ch in 0..3 {
                    first[member as usize][ch] += rho[ch] * w * v[ch][0];
                }
            }
        }
        if self.clustered() {
            // The initial cluster link says little about the first bounce: estimate it from
            // the brightest emissive faces (up to 64) with the analytic form factor from each
            // face's centre, without visibility.
            let t = self.tr.clock.clip_mid();
            let mut emitters: Vec<(f64, u32)> = self
                .h
                .roots
                .iter()
                .map(|&r| {
                    let e = self.h.get(r);
                    (
                        (0..3).map(|ch| e.emission[ch][0]).fold(0.0, f64::max) * e.area,
                        r,
                    )
                })
                .filter(|(p, _)| *p > 0.0)
                .collect();
            emitters.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            emitters.truncate(64);
            let placed: Vec<(crate::geometry::PlacedFace, u32)> = emitters
                .iter()
                .map(|(_, r)| (self.tr.place(self.h.get(*r).patch, t), *r))
                .collect();
            for &k in &self.h.roots {
                let ek = self.h.get(k);
                let fk = self.tr.place(ek.patch, t);
                let (p, nk) = fk.polygon(&ek.region);
                let x = p[..nk].iter().copied().sum::<glam::DVec3>() / nk as f64;
                let rho = self.rho[ek.patch as usize];
                for (fe, r) in &placed {
                    if *r == k {
                        continue;
                    }
                    let el = self.h.get(*r);
                    let (poly, n) = fe.polygon(&el.region);
                    let f = crate::geometry::point_to_polygon(
                        x,
                        fk.normal,
                        &poly[..n],
                        fe.normal,
                        self.tr.patches[el.patch as usize].two_sided,
                    );
                    for ch in 0..3 {
                        first[k as usize][ch] += rho[ch] * el.emission[ch][0] * f;
                    }
                }
            }
        }
        let mut scale = first.iter().flatten().copied().fold(0.0, f64::max);
        if scale <= 0.0 {
            scale = self
                .h
                .elements
                .iter()
                .flat_map(|e| e.emission.iter().map(|c| c[0].abs()))
                .fold(0.0, f64::max);
        }
        self.scale = scale;
        self.links = links;
        Ok(())
    }

    /// Compute transfers of new links in parallel (pure functions of the hierarchy).
    pub(super) fn compute(&self, links: &mut [Link], label: &str) -> Result<()> {
        let tr = &self.tr;
        let h = &self.h;
        let total = links.len();
        let clusters = &self.clusters;
        let done = std::sync::atomic::AtomicUsize::new(0);
        let progress = self.progress;
        links.par_iter_mut().with_min_len(4).for_each(|l| {
            // Cancel promptly: once asked, the remaining links are skipped.
            if progress.is_cancelled() {
                return;
            }
            match l.source {
                Source::Element(e) if is_cluster(e) || is_cluster(l.receiver) => {
                    let t = tr.cluster_transfer(h, clusters, l.receiver, e, l.interval);
                    l.coef = t.matrix;
                    l.light_err = t.bound;
                    l.halves = t.halves.map(|v| v as f32);
                    l.control = t.cosines;
                    l.emit_w = t.emit_weights;
                    l.cluster_flags =
                        u8::from(t.near) * CLUSTER_NEAR + u8::from(t.constant) * CLUSTER_CONSTANT;
                }
                Source::Element(e) => {
                    let t = tr.element_transfer(h, l.receiver, e);
                    l.coef = t.matrix;
                    l.control = t.control;
                }
                Source::Light(li) => {
                    let t = tr.light_transfer(h, l.receiver, li as usize);
                    l.coef = t.vector;
                    l.light_err = t.max_err;
                    l.n_times = t.n_times as u8;
                    l.control = t.errors.iter().map(|v| *v as f32).collect();
                }
            }
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            if n % 512 == 0 {
                progress.set_phase(format!("{label}: {n}/{total} links"));
            }
        });
        progress.check()
    }

    pub(super) fn check_memory(&self, new_links: &[Link]) -> Result<()> {
        if let Some(budget) = self.settings.memory_budget_mb {
            let bytes = self.h.elements.len() * ELEMENT_BYTES
                + self.link_mem
                + new_links.iter().map(link_bytes).sum::<usize>();
            let mb = bytes as f64 / 1e6;
            if mb > budget {
                return Err(Error::MemoryBudget {
                    budget_mb: budget,
                    needed_mb: mb,
                    elements: self.h.elements.len(),
                    links: self.links.len() + new_links.len(),
                });
            }
        }
        Ok(())
    }
}
