//! Step 2: the refinement pass over every link, the receivers' temporal error budget, the
//! emitters' refinement, and the space and time splits of elements (seed §3.3–3.4).

use super::*;

impl Solver<'_> {
    /// Step 2: refine until the oracle accepts every link.
    pub(super) fn refine_pass(&mut self) -> Result<bool> {
        let mut pending: Vec<usize> = (0..self.links.len()).collect();
        let mut changed = false;
        loop {
            self.progress.check()?;
            // What each element gathers over all its links (time mean, channel sum), and the
            // most it can gather at any time (largest channel, |Σᵢ vᵢ Φᵢ(s)| ≤ Σᵢ |vᵢ| √(2i+1)).
            let order = self.h.order;
            let mut gathered = vec![0.0f64; self.h.elements.len()];
            let mut peak = vec![0.0f64; self.h.elements.len()];
            for l in &self.links {
                let v = self.link_value(l);
                let c: f64 = (0..3).map(|ch| v[ch][0]).sum();
                let p = (0..3)
                    .map(|ch| {
                        (0..order)
                            .map(|i| v[ch][i].abs() * ((2 * i + 1) as f64).sqrt())
                            .sum::<f64>()
                    })
                    .fold(0.0, f64::max);
                for (m, w) in self.link_targets(l) {
                    gathered[m as usize] += w * c;
                    peak[m as usize] += w * p;
                }
            }
            // Transfer cutoff (Settings::transfer_cutoff): the links of a receiver whose whole
            // reflected radiance ρ·Σ_l |I_kl| stays below cutoff·ε at all times cannot err by
            // more than that together, and are kept as they are.
            let cutoff = self.settings.transfer_cutoff * self.eps;
            // (Only while time detail is on: for lights of constant power that move, as on
            // SPOTS, it took 15 % more time, 22 % more links, for an effect not yet measured
            // against a reference; see docs/algorithm.md.)
            let in_time_tree: Option<Vec<bool>> = self.time_detail().then(|| {
                self.split_in_time_below()
                    .iter()
                    .zip(&self.h.elements)
                    .map(|(t, e)| *t || e.interval.level > 0)
                    .collect()
            });
            let verdicts: Vec<(Verdict, Option<[f32; 3]>)> = {
                let this = &*self;
                pending
                    .par_iter()
                    .with_min_len(16)
                    .map(|&i| {
                        let l = &this.links[i];
                        if cutoff > 0.0 && !is_cluster(l.receiver) {
                            let rho = this.rho[this.h.get(l.receiver).patch as usize];
                            let rho_max = rho.iter().copied().fold(0.0, f64::max);
                            if rho_max * peak[l.receiver as usize] < cutoff {
                                return (Verdict::Keep, None);
                            }
                        }
                        // The link's share of what its receiver gathers (for a cluster receiver,
                        // of what its members gather).
                        let v = this.link_value(l);
                        let mine = (0..3).map(|ch| v[ch][0]).sum::<f64>();
                        // For a link with a cluster end, and for a receiver in a tree split
                        // in time while time detail is on, what the receiving faces gather in
                        // all (pushed from their ancestors' links and pulled from their
                        // descendants' since the last push-pull: their reflected radiance over
                        // ρ) when that is more than the links landing on them carry. A receiver
                        // split in time keeps its links over its whole interval while its time
                        // children gather over theirs (links move down only at space splits),
                        // so the links landing on one element are a part of its light: charged
                        // against that part alone, the emitter-spread biases of the two levels
                        // added up to twice ε, and the bright frames of a face switched off at
                        // mid-clip came out 4.4 % dark in Cornell (1.0 % with this, frame by
                        // frame 1.1 %: `examples/time_ramps.rs off 2 0.05 emitter`).
                        let cluster_link = is_cluster(l.receiver)
                            || matches!(l.source, Source::Element(e) if is_cluster(e));
                        let (deposit, total) =
                            this.link_targets(l)
                                .iter()
                                .fold((0.0, 0.0), |(d, t), &(m, w)| {
                                    let mut g = gathered[m as usize];
                                    let timed =
                                        in_time_tree.as_ref().is_some_and(|v| v[m as usize]);
                                    if cluster_link || timed {
                                        g = g.max(this.irradiance_of(m));
                                    }
                                    (d + w * mine, t + g)
                                });
                        let share = if total > 0.0 { deposit / total } else { 1.0 };
                        this.verdict(l, share)
                    })
                    .collect()
            };
            self.stats.oracle_calls += pending.len() as u64;
            let mut dead = vec![false; self.links.len()];
            let mut fresh: Vec<Link> = Vec::new();
            for (&i, (v, judged)) in pending.iter().zip(&verdicts) {
                if let Some(j) = judged {
                    self.links[i].judged = *j;
                    self.links[i].cluster_flags |= CLUSTER_JUDGED;
                }
                if *v == Verdict::Keep {
                    continue;
                }
                let (recv, src) = (self.links[i].receiver, self.links[i].source);
                // An end replaced by an earlier rotation in this loop: the link moves to the
                // replacements below and is judged there.
                if self.touches_replaced(recv, src) {
                    continue;
                }
                // A space verdict never falls back to time: errors that do not vary in time are
                // not reduced by a time split (and a static scene must never split in time).
                let cluster_link =
                    is_cluster(recv) || matches!(src, Source::Element(e) if is_cluster(e));
                let out = if cluster_link {
                    let iv = self.links[i].interval;
                    Some(self.refine_cluster(recv, src, iv, *v == Verdict::Time))
                } else {
                    match v {
                        Verdict::Time => self
                            .refine_time(recv, src)
                            .or_else(|| self.refine_space(recv, src, false)),
                        Verdict::Emitter => self.refine_space(recv, src, true),
                        _ => self.refine_space(recv, src, false),
                    }
                    .map(|new| new.into_iter().map(|(r, s)| Link::new(r, s)).collect())
                };
                if let Some(new) = out {
                    dead[i] = true;
                    fresh.extend(new);
                }
            }
            // Links at elements replaced by a rotation move to their replacements.
            fresh = self.move_links_of_replaced(&mut dead, fresh);
            // Links stay at space leaves of their receivers: a link whose receiver was split in
            // space moves to the four children, so that every element's links are computed over
            // that element itself and a closed uniform enclosure stays exact at any threshold.
            let split: Vec<bool> = self
                .h
                .elements
                .iter()
                .map(|e| matches!(e.children, Children::Space(_)))
                .collect();
            for (i, l) in self.links.iter().enumerate() {
                if !dead[i] && !is_cluster(l.receiver) && split[l.receiver as usize] {
                    dead[i] = true;
                    fresh.push(l.renewed(l.receiver));
                }
            }
            let fresh = self.descend_space(fresh);
            if fresh.is_empty() {
                break;
            }
            changed = true;
            let mut fresh = fresh;
            self.check_memory(&fresh)?;
            self.compute(&mut fresh, "refining")?;
            let mut idx = 0;
            self.links.retain(|_| {
                let keep = !dead[idx];
                idx += 1;
                keep
            });
            let start = self.links.len();
            self.links.extend(fresh);
            self.link_mem = self.links.iter().map(link_bytes).sum();
            pending = (start..self.links.len()).collect();
        }
        if self.refine_receiver_time() {
            changed = true;
        }
        Ok(changed)
    }

    /// The temporal error budget of each receiver (notes/time-resolution.md): a receiver's
    /// element links deliver their emitters' time detail at the resolution of its time leaves
    /// ([`crate::time_detail`]); what a time leaf n cannot hold is, at control times τ in T_n,
    ///
    /// e_n(τ) = ρ Σ_links ḡ_l (B_l(τ) − E_l(T_n)(τ))
    ///
    /// (B_l(τ) from the finest levels of the emitter's subtree). These errors share a sign
    /// across the receiver's links and across its neighbours (a ramping light brightens every
    /// emitter at once), so they add up to a bias of the whole surface at that time rather
    /// than averaging out as the spatial errors of its links do. They are therefore summed per
    /// receiver and held to a fraction of the receiver's own radiance: a time leaf is halved
    /// while, at some control time,
    ///
    /// |e_n(τ)| > δ · max(R_n(τ), ε(τ)),   δ = threshold / [`TIME_COHERENCE`],
    ///
    /// R_n(τ) = ρ Σ_links ḡ_l B_l(τ) what those links bring, ε(τ) = ε·scale·s(τ) the threshold
    /// at τ ([`Self::brightness_profile`]), until none is or the time floor is reached. Returns
    /// whether a leaf was split. Links are not changed; only where their light lands.
    pub(super) fn refine_receiver_time(&mut self) -> bool {
        if !self.time_detail() {
            return false;
        }
        let receivers = self.budget_receivers();
        if receivers.is_empty() {
            return false;
        }
        let mut changed = false;
        loop {
            let mut split = self.over_budget(&receivers);
            // A time leaf split in space (none of its descendants split in time) is halved
            // by halving each of its leaves; receivers nested in time share leaves.
            let mut leaves = Vec::new();
            for n in split.drain(..) {
                let mut stack = vec![n];
                while let Some(x) = stack.pop() {
                    match self.h.get(x).children {
                        Children::None => leaves.push(x),
                        Children::Space(ids) => stack.extend(ids),
                        Children::Time(_) => {}
                    }
                }
            }
            leaves.sort_unstable();
            leaves.dedup();
            if leaves.is_empty() {
                break;
            }
            for n in leaves {
                self.split_time(n);
                changed = true;
            }
        }
        changed
    }

    /// The receivers of [`Self::refine_receiver_time`] with their element links (emitter, mean
    /// factor ḡ) whose emitter is split in time somewhere below and covers the receiver's
    /// interval, in element order.
    pub(super) fn budget_receivers(&self) -> Vec<(ElemId, Vec<(ElemId, f64)>)> {
        let timed = self.split_in_time_below();
        let mut by_recv: std::collections::BTreeMap<ElemId, Vec<(ElemId, f64)>> =
            std::collections::BTreeMap::new();
        for l in &self.links {
            if let Source::Element(e) = l.source {
                if is_cluster(e) || is_cluster(l.receiver) || l.coef[0][0] == 0.0 {
                    continue;
                }
                let (tk, tl) = (self.h.get(l.receiver).interval, self.h.get(e).interval);
                if tk.within(tl) && timed[e as usize] {
                    by_recv
                        .entry(l.receiver)
                        .or_default()
                        .push((e, l.coef[0][0]));
                }
            }
        }
        by_recv.into_iter().collect()
    }

    /// Whether each element's subtree (itself included) is split in time.
    pub(super) fn split_in_time_below(&self) -> Vec<bool> {
        let mut timed = vec![false; self.h.elements.len()];
        for i in self.h.post_order() {
            let i = i as usize;
            timed[i] = match self.h.elements[i].children {
                Children::Time(_) => true,
                Children::Space(ids) => ids.iter().any(|&c| timed[c as usize]),
                Children::None => false,
            };
        }
        timed
    }

    /// The time leaves of `receivers` over their temporal budget that can still be halved.
    pub(super) fn over_budget(&self, receivers: &[(ElemId, Vec<(ElemId, f64)>)]) -> Vec<ElemId> {
        receivers
            .par_iter()
            .with_min_len(8)
            .flat_map_iter(|(k, links)| {
                crate::time_detail::time_leaves(&self.h, *k)
                    .into_iter()
                    .filter(|&n| {
                        self.tr.can_split_time(self.h.get(n).interval)
                            && self.leaf_time_error(n, links) > 1.0
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    /// The largest |e_n(τ)| / (δ·max(R_n(τ), ε(τ))) of [`Self::refine_receiver_time`] for time
    /// leaf `n` of a receiver with element links `links` (emitter, mean factor ḡ): above 1 the
    /// leaf is halved.
    pub(super) fn leaf_time_error(&self, n: ElemId, links: &[(ElemId, f64)]) -> f64 {
        let el = self.h.get(n);
        let rho = self.rho[el.patch as usize];
        let clock = &self.tr.clock;
        let over: Vec<Rgb> = links
            .iter()
            .map(|&(l, _)| {
                crate::time_detail::emitter_over(&self.h, &self.profiles, l, el.interval)
            })
            .collect();
        let delta = self.settings.threshold / TIME_COHERENCE;
        let mut worst: f64 = 0.0;
        for tau in clock.control_times(el.interval) {
            if clock.past_clip(tau) {
                continue;
            }
            let s = clock.s(el.interval, tau);
            let mut e = [0.0; 3];
            let mut r = [0.0; 3];
            for (&(l, g), ov) in links.iter().zip(&over) {
                // Read as the deposits read (else detail they never deliver keeps the leaf
                // splitting down to the time floor).
                let fine = self.profiles.value_at(&self.h, l, tau, clock.duration);
                for ch in 0..3 {
                    e[ch] += g * (fine[ch] - crate::basis::eval(&ov[ch], self.h.order, s));
                    r[ch] += g * fine[ch];
                }
            }
            let floor = self.eps * self.brightness_at(tau);
            for ch in 0..3 {
                let allowed = delta * floor.max((rho[ch] * r[ch]).abs());
                if allowed > 0.0 {
                    worst = worst.max((rho[ch] * e[ch]).abs() / allowed);
                }
            }
        }
        worst
    }

    /// Faces whose emission changes over time get their own time refinement: an element is
    /// halved while its projected emission differs from the emission track at one of the
    /// frames t it covers ([`crate::transport::Clock::frame_times`]) by more than δ·max(E(t), Ē/10), δ = threshold /
    /// [`TIME_COHERENCE`], E(t) the face's emission then (largest channel) and Ē its mean over
    /// the frames: the error is in the light of every surface the face lights, with one sign,
    /// so it is held relative to the emission at that time (against the brightest emission a
    /// frame at a ninth of the peak came out 21 % dark). No link oracle would see this error:
    /// it lies in the emitter's own coefficients.
    pub(super) fn refine_emission(&mut self) {
        if self.tr.clock.fixed.is_some() {
            return;
        }
        let order = self.h.order;
        for r in 0..self.h.roots.len() {
            let root = self.h.roots[r];
            let patch = self.h.get(root).patch;
            let obj = self.tr.patches[patch as usize].object as usize;
            if self.tr.objects[obj].emission_scale.len() <= 1
                || self.tr.patches[patch as usize]
                    .emission
                    .iter()
                    .all(|v| *v == 0.0)
            {
                continue;
            }
            let base = self.tr.patches[patch as usize]
                .emission
                .iter()
                .copied()
                .fold(0.0, f64::max);
            let scales = &self.tr.objects[obj].emission_scale;
            let mean = base * scales.iter().map(|v| v.abs()).sum::<f64>() / scales.len() as f64;
            let delta = self.settings.threshold / TIME_COHERENCE;
            let mut stack = vec![root];
            while let Some(e) = stack.pop() {
                let iv = self.h.get(e).interval;
                let err = self
                    .tr
                    .clock
                    .frame_times(iv)
                    .iter()
                    .map(|&t| {
                        let want = self.tr.emission_at(patch, t);
                        let s = self.tr.clock.s(iv, t);
                        let allowed =
                            delta * want.iter().map(|v| v.abs()).fold(0.1 * mean, f64::max);
                        (0..3)
                            .map(|ch| {
                                (crate::basis::eval(&self.h.get(e).emission[ch], order, s)
                                    - want[ch])
                                    .abs()
                                    / allowed
                            })
                            .fold(0.0, f64::max)
                    })
                    .fold(0.0, f64::max);
                if err > 1.0 && self.tr.can_split_time(iv) {
                    let kids = self.split_time(e);
                    for c in kids {
                        let el = &mut self.h.elements[c as usize];
                        el.b = el.emission;
                        stack.push(c);
                    }
                }
            }
        }
    }

    /// Radiance of element `id` at time t from the finest levels of its subtree: time children
    /// by the child holding t, space children by their area-weighted mean, down to `depth`
    /// levels (space levels only, when time detail is on).
    pub(super) fn fine_value(&self, id: ElemId, t: f64, depth: u32) -> [f64; 3] {
        let el = self.h.get(id);
        match el.children {
            // With time detail on (Self::time_detail), time splits do not count against the
            // depth: an emitter split three times in space before its time splits looked
            // constant in time (notes/time-resolution.md). Without, as before (SPOTS stays
            // bit-identical; counting them not took it from 3.7 s to 4.6 s).
            Children::Time(ids) if self.time_detail() || depth > 0 => self.fine_value(
                ids[el.interval.child_of(t, self.tr.clock.duration)],
                t,
                if self.time_detail() { depth } else { depth - 1 },
            ),
            Children::Space(ids) if depth > 0 => {
                let mut out = [0.0; 3];
                let mut area = 0.0;
                for c in ids {
                    let a = self.h.get(c).area;
                    let v = self.fine_value(c, t, depth - 1);
                    for ch in 0..3 {
                        out[ch] += a * v[ch];
                    }
                    area += a;
                }
                out.map(|v| if area > 0.0 { v / area } else { 0.0 })
            }
            _ => self.tr.eval(&self.h, id, t),
        }
    }

    /// Replace links whose receiver has space children by links to those children (recursively).
    pub(super) fn descend_space(&self, links: Vec<Link>) -> Vec<Link> {
        let mut out = Vec::with_capacity(links.len());
        let mut stack: Vec<Link> = links.into_iter().rev().collect();
        while let Some(l) = stack.pop() {
            if is_cluster(l.receiver) {
                out.push(l);
                continue;
            }
            match self.h.get(l.receiver).children {
                Children::Space(ids) => {
                    for c in ids.iter().rev() {
                        stack.push(l.renewed(*c));
                    }
                }
                _ => out.push(l),
            }
        }
        out
    }

    pub(super) fn split_space(&mut self, e: ElemId) -> [ElemId; 4] {
        self.stats.space_splits += 1;
        let patch = self.h.get(e).patch;
        let iv = self.h.get(e).interval;
        let tr = &self.tr;
        self.h.split_space(e, |r| tr.region_area(patch, r, iv))
    }

    pub(super) fn split_time(&mut self, e: ElemId) -> [ElemId; 2] {
        self.stats.time_splits += 1;
        let patch = self.h.get(e).patch;
        let tr = &self.tr;
        self.h.split_time(e, |iv| tr.emission(patch, iv))
    }

    /// Children of an element for refining a link at it as a receiver; creates them (of `kind`)
    /// if the element is a leaf and the floors allow.
    pub(super) fn receiver_children(&mut self, k: ElemId, time: bool) -> Option<Vec<ElemId>> {
        match self.h.get(k).children {
            Children::Space(ids) => Some(ids.to_vec()),
            Children::Time(ids) => Some(ids.to_vec()),
            Children::None => {
                let el = self.h.get(k);
                if time {
                    if self.tr.can_split_time(el.interval) {
                        Some(self.split_time(k).to_vec())
                    } else {
                        None
                    }
                } else if el.area / 4.0 >= self.min_area {
                    Some(self.split_space(k).to_vec())
                } else {
                    None
                }
            }
        }
    }

    pub(super) fn refine_time(&mut self, k: ElemId, src: Source) -> Option<Vec<(ElemId, Source)>> {
        let tk = self.h.get(k).interval;
        if let Source::Element(l) = src {
            let tl = self.h.get(l).interval;
            if tk != tl {
                // The emitter is longer: move to its child over T_k (splitting it if needed).
                let kids = match self.h.get(l).children {
                    Children::None => self.split_time(l).to_vec(),
                    Children::Time(ids) => ids.to_vec(),
                    Children::Space(ids) => {
                        return Some(ids.iter().map(|&c| (k, Source::Element(c))).collect())
                    }
                };
                let c = kids
                    .into_iter()
                    .find(|&c| tk.within(self.h.get(c).interval))?;
                return Some(vec![(k, Source::Element(c))]);
            }
        }
        let kids = self.receiver_children(k, true)?;
        Some(kids.into_iter().map(|c| (c, src)).collect())
    }

    pub(super) fn refine_space(
        &mut self,
        k: ElemId,
        src: Source,
        emitter_first: bool,
    ) -> Option<Vec<(ElemId, Source)>> {
        let recv_first = match src {
            Source::Light(_) => true,
            Source::Element(l) => !emitter_first && self.h.get(k).area >= self.h.get(l).area,
        };
        let try_recv = |s: &mut Self| {
            s.receiver_children(k, false)
                .map(|kids| kids.into_iter().map(|c| (c, src)).collect::<Vec<_>>())
        };
        let try_emit = |s: &mut Self| -> Option<Vec<(ElemId, Source)>> {
            let Source::Element(l) = src else { return None };
            let tk = s.h.get(k).interval;
            let tl = s.h.get(l).interval;
            let kids: Vec<ElemId> = match s.h.get(l).children {
                Children::Space(ids) => ids.to_vec(),
                Children::Time(ids) => {
                    if tk == tl {
                        return s.space_over_time(l).map(|kids| {
                            kids.into_iter().map(|c| (k, Source::Element(c))).collect()
                        });
                    }
                    ids.iter()
                        .copied()
                        .filter(|&c| tk.within(s.h.get(c).interval))
                        .collect()
                }
                Children::None => {
                    if s.h.get(l).area / 4.0 >= s.min_area {
                        s.split_space(l).to_vec()
                    } else {
                        return None;
                    }
                }
            };
            Some(kids.into_iter().map(|c| (k, Source::Element(c))).collect())
        };
        if recv_first {
            try_recv(self).or_else(|| try_emit(self))
        } else {
            try_emit(self).or_else(|| try_recv(self))
        }
    }
}
