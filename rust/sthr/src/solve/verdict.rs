//! The oracle's verdict on one link (seed §3.4, §3.5 for cluster links): keep, split in space or
//! in time; and what ε means over time (the brightness profile).

use super::*;

impl Solver<'_> {
    /// What ε means over time (notes/time-resolution.md): the threshold is relative to the
    /// radiance scale, the brightest first-bounce radiance averaged over the animation, and at
    /// time τ also to how bright the scene is then,
    ///
    /// ε(τ) = ε · scale · clamp(P(τ) / P̄, 0.1, 1),
    ///
    /// P(τ) the light the scene emits at τ ([`Transport::emitted_power_at`]) and P̄ its mean over
    /// the frames. A frame at a tenth of the mean brightness is held to a tenth of the absolute
    /// error, as a frame-by-frame solve of that frame would be (its own scale is that much
    /// smaller); the floor keeps a light that switches off from refining the dark frames
    /// without end, and the cap keeps bright frames at the mean's error. One profile for the
    /// whole scene: a dim receiver of a ramping light beside a constant one gets the mixture's
    /// profile. Empty (ε(τ) = ε·scale exactly) when P is the same at every frame.
    /// `power` is [`Self::power_per_frame`].
    pub(super) fn brightness_profile(&self, power: &[f64]) -> Vec<f64> {
        let frames = self.tr.clock.frames.max(1);
        if power.len() < frames {
            return Vec::new();
        }
        let power = &power[..frames];
        if power.windows(2).all(|w| w[0] == w[1]) {
            return Vec::new();
        }
        let mean = power.iter().sum::<f64>() / frames as f64;
        if mean <= 0.0 {
            return Vec::new();
        }
        power.iter().map(|p| (p / mean).clamp(0.1, 1.0)).collect()
    }

    /// The spread of an emitter's mean radiance over its space children, per channel:
    /// max_c |B̄_c − B̄_e| (mean coefficients), the bias of the mean a link to e delivers
    /// ([`Self::verdict`]). While time detail is on, an emitter split in time before space (a
    /// face under a light switched on at mid-clip) gives the spreads of its time children over
    /// `iv`, each against its own mean, weighted by their shares of `iv`: otherwise a link to
    /// it saw no spread at all, and what it lit stayed at the coarse emitter (the indirectly
    /// lit ceiling of `examples/time_ramps.rs`, a spot switched off after frame 11, 15 % dark
    /// at every frame).
    fn space_spread(&self, e: ElemId, iv: Interval) -> [f64; 3] {
        let el = self.h.get(e);
        let mut out = [0.0f64; 3];
        match el.children {
            Children::Space(ids) => {
                for c in ids {
                    let bc = &self.h.get(c).b;
                    for ch in 0..3 {
                        out[ch] = out[ch].max((bc[ch][0] - el.b[ch][0]).abs());
                    }
                }
            }
            Children::Time(ids) if self.time_detail() => {
                // Each half's spread weighted by its share of iv ∩ T_e: the bias of a mean
                // over iv is the time mean of the halves' biases.
                let whole = iv.intersect(el.interval).map_or(0.0, |x| x.length());
                for c in ids {
                    if let Some(x) = self.h.get(c).interval.intersect(iv) {
                        let d = self.space_spread(c, iv);
                        let w = x.length() / whole;
                        for ch in 0..3 {
                            out[ch] += w * d[ch];
                        }
                    }
                }
            }
            _ => {}
        }
        out
    }

    /// The emitter-spread bias of element link `l` from `e`: max_ch ρ_ch · ḡ · ΔB̄_ch, ḡ the
    /// link's mean factor and ΔB̄ [`Self::space_spread`] over the receiver's interval.
    pub(super) fn spread_bias(&self, l: &Link, e: ElemId) -> f64 {
        let k = self.h.get(l.receiver);
        self.space_spread(e, k.interval)
            .iter()
            .zip(self.rho[k.patch as usize])
            .map(|(d, r)| r * l.coef[0][0] * d)
            .fold(0.0, f64::max)
    }

    /// The light the scene emits ([`Transport::emitted_power_at`]) at every frame the time tree
    /// spans: the clip's, then those past it on an aligned tree. Empty for a frozen clock.
    pub(super) fn power_per_frame(&self) -> Vec<f64> {
        let clock = &self.tr.clock;
        if clock.fixed.is_some() {
            return Vec::new();
        }
        let n = ((clock.duration * clock.fps).round() as usize).max(clock.frames);
        let areas: Vec<f64> = (0..self.tr.patches.len())
            .map(|p| {
                self.tr.region_area(
                    p as u32,
                    &crate::geometry::Region::whole(self.tr.patches[p].n as usize),
                    Interval::ROOT,
                )
            })
            .collect();
        (0..n)
            .map(|f| {
                self.tr
                    .emitted_power_at(f as f64 / self.tr.clock.fps, &areas)
            })
            .collect()
    }

    /// P̄ over the clip's frames ÷ P̄ over the root interval's: 1 unless the time tree reaches
    /// past the clip ([`crate::transport::Clock::aligned`]). The radiance scale is measured on
    /// the root's mean coefficients, which include the frames past the clip (where the light
    /// tracks continue their last segment); this ratio makes it the clip's, as it is when the
    /// tree is the clip. `power` is [`Self::power_per_frame`].
    pub(super) fn clip_over_root_power(&self, power: &[f64]) -> f64 {
        let clock = &self.tr.clock;
        let padded = power.len();
        if padded <= clock.frames {
            return 1.0;
        }
        let clip = power[..clock.frames].iter().sum::<f64>() / clock.frames as f64;
        let root = power.iter().sum::<f64>() / padded as f64;
        if clip > 0.0 && root > 0.0 {
            clip / root
        } else {
            1.0
        }
    }

    /// The brightness profile at time t, s(t) (linear between frames; 1 when the emitted
    /// light is constant): errors at t are divided by it ([`Self::brightness_profile`]).
    pub(super) fn brightness_at(&self, t: f64) -> f64 {
        if self.brightness.is_empty() {
            return 1.0;
        }
        lerp_profile(&self.brightness, t * self.tr.clock.fps)
    }

    /// ε·scale times the mean of the brightness profile over `iv`: the threshold of a cluster
    /// link, whose control errors are not weighted per time. Exactly ε·scale when the
    /// emitted light is constant.
    pub(super) fn eps_mean_over(&self, iv: Interval) -> f64 {
        if self.brightness.is_empty() {
            return self.eps;
        }
        self.eps * self.brightness_mean(&self.tr.clock.control_times(iv))
    }

    /// The mean of the brightness profile at `times`.
    pub(super) fn brightness_mean(&self, times: &[f64]) -> f64 {
        times.iter().map(|&t| self.brightness_at(t)).sum::<f64>() / times.len() as f64
    }

    /// Errors `errs[c·nt + m]` at the nt control times of a link over `iv` (its interval's
    /// control times, or its middle when nt = 1) divided by the brightness profile at each
    /// time, and the factor by which that raised their largest magnitude (applied to a link's
    /// ‖e‖∞, whose channels the channel-summed errors do not separate). Unchanged, with factor
    /// 1 and without computing the times, when the emitted light is constant.
    pub(super) fn weigh_in_time(&self, errs: &mut [f64], nt: usize, iv: Interval) -> f64 {
        if self.brightness.is_empty() || nt == 0 {
            return 1.0;
        }
        let clock = &self.tr.clock;
        let times = if nt > 1 {
            clock.control_times(iv)
        } else {
            vec![clock.mid(iv)]
        };
        if times.len() != nt {
            return 1.0;
        }
        // Past the clip (an aligned time tree) no frame is read: those errors count for nothing.
        let w: Vec<f64> = times
            .iter()
            .map(|&t| {
                if clock.past_clip(t) {
                    0.0
                } else {
                    1.0 / self.brightness_at(t)
                }
            })
            .collect();
        let before = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        for (i, e) in errs.iter_mut().enumerate() {
            *e *= w[i % nt];
        }
        let after = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        if before > 0.0 {
            after / before
        } else {
            w.iter().copied().fold(1.0, f64::max)
        }
    }

    /// Whether surface links deliver time detail ([`crate::time_detail`]), with the
    /// per-receiver temporal budget ([`Self::refine_receiver_time`]) and the time fallback of
    /// light links at the area floor: when the light the scene emits changes over the clip
    /// (a non-empty brightness profile). Lights that move at constant power do not engage
    /// them yet: on SPOTS (100 frames) they took the solve from 2.8 s to 27 s
    /// (docs/algorithm.md, "Time detail").
    pub(super) fn time_detail(&self) -> bool {
        !self.brightness.is_empty() && self.eps > 0.0 && self.tr.clock.fixed.is_none()
    }

    /// The temporal bias of a light link against its budget (notes/time-resolution.md): at
    /// control time τ_m the mean of its errors over the receiver's control points,
    /// ē(τ_m) = (1/n_c) Σ_c e(x_c, τ_m), is a bias of the receiver's mean then, and its part
    /// that varies in time, ē(τ_m) − ⟨ē⟩, has one sign over every receiver of a light whose
    /// power ramps (a linear fit over a leaf misses a convex ramp at both ends). It is held,
    /// as a receiver's temporal budget is ([`Self::refine_receiver_time`]), to
    ///
    /// δ · max(R(τ_m), ε(τ_m)),   δ = threshold / [`TIME_COHERENCE`],
    ///
    /// R(τ) = Σ_ch ρ_ch L_ch(τ) what the link delivers then (channel sums, as the errors).
    /// Held to ε(τ) alone, the smoothstep spot of `examples/time_ramps.rs` left every surface
    /// 7–14 % dark at the first frame, where the light is at a fifth of its mean. Returns the
    /// largest ratio (above 1 the link is split in time); 0 when time detail is off, the link
    /// is constant in time or its interval cannot be halved. The errors are the link's fixed
    /// oracle errors `control[c·nt + m]`, read only when the space verdict asks.
    pub(super) fn light_bias_in_time(&self, l: &Link) -> f64 {
        let iv = self.h.get(l.receiver).interval;
        let nt = usize::from(l.n_times);
        let nc = l.control.len() / nt.max(1);
        if !self.time_detail() || nt <= 1 || nc == 0 || !self.tr.can_split_time(iv) {
            return 0.0;
        }
        let errs = &l.control;
        let clock = &self.tr.clock;
        let times = clock.control_times(iv);
        if times.len() != nt {
            return 0.0;
        }
        let rho = self.rho[self.h.get(l.receiver).patch as usize];
        let order = self.h.order;
        // Only the control times in the clip (an aligned time tree reaches past it).
        let inside: Vec<usize> = (0..nt).filter(|&m| !clock.past_clip(times[m])).collect();
        if inside.is_empty() {
            return 0.0;
        }
        let bias: Vec<f64> = (0..nt)
            .map(|m| (0..nc).map(|c| f64::from(errs[c * nt + m])).sum::<f64>() / nc as f64)
            .collect();
        let mean = inside.iter().map(|&m| bias[m]).sum::<f64>() / inside.len() as f64;
        let delta = self.settings.threshold / TIME_COHERENCE;
        let mut worst: f64 = 0.0;
        for &m in &inside {
            let t = times[m];
            let s = clock.s(iv, t);
            let r: f64 = (0..3)
                .map(|ch| rho[ch] * crate::basis::eval(&l.coef[ch], order, s))
                .sum();
            let allowed = delta * r.abs().max(self.eps * self.brightness_at(t));
            if allowed > 0.0 {
                worst = worst.max((bias[m] - mean).abs() / allowed);
            }
        }
        worst
    }

    /// Whether receiver `k` can be refined in space no further: a leaf whose quarter would be
    /// under the area floor.
    pub(super) fn stuck_in_space(&self, k: ElemId) -> bool {
        let el = self.h.get(k);
        el.children == Children::None && el.area / 4.0 < self.min_area
    }

    /// The oracle's verdict on a link with the current radiance. `share` is the link's part of
    /// what its receiver gathers (time mean, channel sum; 1 when unknown): the part of ε its
    /// emitter-spread bias may use.
    pub(super) fn verdict(&self, l: &Link, share: f64) -> (Verdict, Option<[f32; 3]>) {
        let mut judged = None;
        let v = self.verdict_with(l, share, &mut judged);
        (v, judged)
    }

    /// [`Self::verdict`]; `judged` receives a cluster link's fresh control errors.
    pub(super) fn verdict_with(
        &self,
        l: &Link,
        share: f64,
        judged: &mut Option<[f32; 3]>,
    ) -> Verdict {
        let eps = self.eps;
        if let Source::Element(e) = l.source {
            if is_cluster(e) || is_cluster(l.receiver) {
                // What ε means over time, for a cluster link: the profile's mean over it.
                let eps = self.eps_mean_over(l.interval);
                // Cluster links: bound ρ_max · B_max · g_max against ε (cluster module docs).
                let rho = if is_cluster(l.receiver) {
                    self.clusters.get(l.receiver).rho_max
                } else {
                    self.rho[self.h.get(l.receiver).patch as usize]
                        .iter()
                        .copied()
                        .fold(0.0, f64::max)
                };
                let b = if is_cluster(e) {
                    self.clusters.get(e).b_max
                } else {
                    (0..3).map(|ch| self.h.get(e).b[ch][0]).fold(0.0, f64::max)
                };
                // The bound holds the link's whole error, bias included: biases of one sign add
                // up over a receiver's links, so it is charged 1/share times (see below).
                let share = share.clamp(1e-6, 1.0);
                let err = rho * b * l.light_err;
                if !(err > eps * share || (err.is_nan() && b > 0.0)) {
                    return Verdict::Keep;
                }
                // Large enough to matter: judge the approximation itself where the cluster
                // transfer can be trusted to be evaluated (seed §3.4 applied to clusters, see
                // `cluster::control`), by what it delivers at control points and times against
                // the members' own transfers.
                let near = l.cluster_flags & CLUSTER_NEAR != 0 || l.receiver == e;
                if near && err <= eps {
                    // Near ends (the boxes closer than the emitter's radius): the bound is
                    // g_box, loose by construction; charged per link (charged 1/share times it
                    // refined every near link of ROBOTS: 8 frames, 132 k → 666 k links).
                    return Verdict::Keep;
                }
                if !near {
                    if l.cluster_flags & CLUSTER_JUDGED != 0 && l.judged[2] > 0.0 {
                        let [dev, mean, _] = l.judged.map(f64::from);
                        if b * (dev + CLUSTER_BIAS_WEIGHT * mean) <= eps {
                            return Verdict::Keep;
                        }
                    }
                    let view = crate::cluster::control::ClusterLink {
                        receiver: l.receiver,
                        emitter: e,
                        interval: l.interval,
                        value: self.link_value(l),
                        shares: if is_cluster(l.receiver) {
                            &l.control
                        } else {
                            &[]
                        },
                        constant: l.cluster_flags & CLUSTER_CONSTANT != 0,
                    };
                    let e = crate::cluster::control::cluster_errors(
                        &self.tr,
                        &self.h,
                        &self.clusters,
                        &view,
                    );
                    // Charged like an element link's ‖e‖∞: the largest deviation from the mean
                    // error plus that mean (the link's bias on its receiver), the bias
                    // CLUSTER_BIAS_WEIGHT times, as it adds up over the links a face takes
                    // light from. (Charging the bias 1/share times, as the emitter-spread bias
                    // of element links, refined on the control points' sampling noise: on the
                    // 321-face room, 4× the time for no better agreement with a fine
                    // unclustered solve.)
                    let charged = e.max_deviation + CLUSTER_BIAS_WEIGHT * e.mean.abs();
                    // A time split helps where the receiver then gets what the link delivers
                    // over each half on a basis over that half: a face (split in time as
                    // needed, `refine_cluster`). A cluster's members take the link's light on
                    // their bases over the whole animation, so there the link is split in space
                    // until its receivers are faces.
                    // A link refined for its bias alone (it would pass with the bias charged
                    // once) is split in space: the bias is the cluster approximation's, one
                    // value over the interval, which halving the interval does not reduce.
                    let bias_only = e.max_deviation + e.mean.abs() <= eps;
                    let v = match decide(charged, &e.errors, e.points, e.times, eps) {
                        Verdict::Time
                            if bias_only
                                || !self.tr.can_split_time(l.interval)
                                || is_cluster(l.receiver) =>
                        {
                            Verdict::Space
                        }
                        v => v,
                    };
                    if v == Verdict::Keep && b > 0.0 {
                        *judged = Some([
                            (e.max_deviation / b) as f32,
                            (e.mean.abs() / b) as f32,
                            b as f32,
                        ]);
                    }
                    return v;
                }
                // Split in time where that alone lets one half of the interval pass (an end that
                // moves away, or comes close, during it): each half-interval cluster is bounded
                // by its own swept box (seed §3.3). Otherwise split in space. (Splitting in time
                // whenever one half's bound is below half the whole's did no better: SHELF over
                // 20 frames 48.6–58.5 CPU s against 54.2, ROBOTS over 40 frames 267 against 266.)
                let low = f64::from(l.halves[0].min(l.halves[1]));
                return if self.tr.can_split_time(l.interval) && rho * b * low <= eps {
                    Verdict::Time
                } else {
                    Verdict::Space
                };
            }
        }
        let ek = self.h.get(l.receiver);
        let rho = self.rho[ek.patch as usize];
        let order = self.h.order;
        match l.source {
            Source::Light(_) => {
                let nt = usize::from(l.n_times);
                let mut errs: Vec<f64> = l.control[..].iter().map(|v| f64::from(*v)).collect();
                let nc = errs.len() / nt.max(1);
                let light_err = l.light_err * self.weigh_in_time(&mut errs, nt, ek.interval);
                match decide(light_err, &errs, nc, nt, eps) {
                    // Space first: a receiver split in time before space holds its links
                    // at its time children, however coarse they are in space.
                    Verdict::Keep if self.light_bias_in_time(l) > 1.0 => Verdict::Time,
                    Verdict::Space if self.time_detail() && self.stuck_in_space(l.receiver) => {
                        // At the area floor a space split is not possible, and the link would
                        // keep its whole interval: halve it in time where the error's part
                        // that varies in time alone exceeds ε (a light ramping under a shadow
                        // edge), a bounded fallback (oracle::temporal_part).
                        if self.tr.can_split_time(l.interval)
                            && (crate::oracle::temporal_part(&errs, nc, nt) > eps
                                || self.light_bias_in_time(l) > 1.0)
                        {
                            Verdict::Time
                        } else {
                            Verdict::Keep
                        }
                    }
                    v => v,
                }
            }
            Source::Element(e) => {
                let el = self.h.get(e);
                let clock = &self.tr.clock;
                let times = clock.control_times(ek.interval);
                let s_recv: Vec<f64> = times.iter().map(|t| clock.s(ek.interval, *t)).collect();
                let emit_at: Vec<[f64; 3]> = if self.time_detail() {
                    times
                        .iter()
                        .map(|&t| self.profiles.value_at(&self.h, e, t, clock.duration))
                        .collect()
                } else {
                    times.iter().map(|t| self.fine_value(e, *t, 3)).collect()
                };
                let nc = self.tr.control_points(&ek.region).len();
                let extra: Vec<[f64; 3]> = if self.time_detail()
                    && crate::time_detail::has_detail(&self.h, l.receiver, e)
                {
                    let leaves = crate::time_detail::time_leaves(&self.h, l.receiver);
                    times
                        .iter()
                        .map(|&t| {
                            crate::time_detail::deposit_mean_at(
                                &self.h,
                                &self.profiles,
                                l.receiver,
                                e,
                                l.coef[0][0],
                                t,
                                clock.duration,
                                &leaves,
                            )
                        })
                        .collect()
                } else {
                    Vec::new()
                };
                let (max_err, mut errs) = element_errors(
                    &l.coef, &el.b, &emit_at, rho, order, &l.control, nc, &s_recv, &extra,
                );
                let max_err = max_err * self.weigh_in_time(&mut errs, times.len(), ek.interval);
                // The direct value uses the emitter's mean radiance; where the emitter is already
                // subdivided, its children's spread bounds the error of that mean. Unlike the
                // variation over the receiver, that error is a bias with one sign for all of a
                // receiver's links (an emitter's brighter parts are, as a rule, the ones nearer
                // to what it lights, so the mean underestimates), so the receiver's links add
                // their biases up. ε is therefore shared out in proportion to what each link
                // carries: the spread is charged 1/share times, so the biases of a receiver's
                // links sum to at most ε (the test amounts to ρ·I_k·ΔB/B̄ > ε, the receiver's
                // irradiance times the emitter's relative spread). Charged once per link, the
                // Cornell ceiling, lit only indirectly, came out 17 % darker at the default ε
                // than at ε/25.
                let spread = self.spread_bias(l, e);
                // Over time the spread is a time mean: held to ε at the receiver's mean
                // brightness, as its control errors are at each time (else the dim half of a
                // light switched off at mid-clip kept the coarse emitters of a static solve at
                // the clip's mean brightness).
                // (`times` are the receiver's control times: those of `eps_mean_over`.)
                let eps_mean = if self.brightness.is_empty() {
                    self.eps
                } else {
                    self.eps * self.brightness_mean(&times)
                };
                let spread = spread / share.clamp(1e-6, 1.0) * eps / eps_mean;
                if spread > max_err && max_err + spread > eps {
                    return Verdict::Emitter;
                }
                decide(max_err + spread, &errs, nc, times.len(), eps)
            }
        }
    }
}
