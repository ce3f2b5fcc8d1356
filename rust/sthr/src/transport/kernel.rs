//! The radiosity kernel between elements (seed eq. 6): point-to-element factors with
//! visibility, the mean form factor over a receiver, and the element-to-element interaction
//! matrix with its control values for the oracle (seed §3.4).

use super::*;

/// Distance from the centre of region `ra` to the plane of the emitter face `fb`: the scale on
/// which the point-to-emitter form factor varies across the receiver.
pub(super) fn region_distance(fa: &PlacedFace, ra: &Region, fb: &PlacedFace, _rb: &Region) -> f64 {
    let (pa, na) = fa.polygon(ra);
    let ca = pa[..na].iter().copied().sum::<DVec3>() / na as f64;
    fb.normal.dot(ca - fb.p[0]).abs()
}

/// A computed element-to-element link.
#[derive(Debug, Clone)]
pub struct ElementTransfer {
    /// Interaction matrix I_kl (rows: receiver basis, columns: emitter basis).
    pub matrix: Mat,
    /// Point-to-element form factors F(x_c, τ_m) at the oracle's control points and times
    /// (control point major); one time only when the kernel is constant in time.
    pub control: Vec<f32>,
    /// Whether the kernel is constant over the receiver's interval.
    pub constant: bool,
}

impl Transport {
    /// Point-to-element form factor with visibility: F_{dx→P_l} · (fraction of shadow rays from x
    /// to the emitter's sample points that are unblocked).
    pub fn point_to_element(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
        vis: &dyn VisibilityAt,
    ) -> f64 {
        let mut cast = 0u64;
        let f = self.point_to_element_with(
            x,
            n,
            recv_patch,
            emitter,
            region,
            emit_patch,
            &mut |a, b, ignore| {
                cast += 1;
                vis.visible(a, b, ignore)
            },
        );
        self.rays.fetch_add(cast, Ordering::Relaxed);
        f
    }

    /// [`Self::point_to_element`] with the shadow-ray verdict given by `visible(x, y, ends)`
    /// (which counts the rays it casts), called for each emitter sample point in order.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn point_to_element_with(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
        visible: &mut dyn FnMut(DVec3, DVec3, [(u32, u32); 2]) -> bool,
    ) -> f64 {
        let f = self.unoccluded_factor(x, n, recv_patch, emitter, region, emit_patch);
        if f <= 0.0 {
            return 0.0;
        }
        f * self.visible_fraction(x, n, recv_patch, emitter, region, emit_patch, visible)
    }

    /// Lambert's point-to-polygon form factor F(x, n → P_l) without visibility (both
    /// hemispheres for a two-sided receiver).
    pub(crate) fn unoccluded_factor(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
    ) -> f64 {
        let (poly, count) = emitter.polygon(region);
        let (rp, ep) = (
            &self.patches[recv_patch as usize],
            &self.patches[emit_patch as usize],
        );
        let mut f = point_to_polygon(x, n, &poly[..count], emitter.normal, ep.two_sided);
        if rp.two_sided {
            // A thin two-sided receiver gathers from both hemispheres.
            f += point_to_polygon(x, -n, &poly[..count], emitter.normal, ep.two_sided);
        }
        f
    }

    /// Visible fraction of emitter region P_l from x, V(x) = Σ_j w_j k(x, y_j) v(x, y_j) /
    /// Σ_j w_j k(x, y_j) over the emitter's visibility rule y_j, with k = cosθ_x cosθ_y / r⁴
    /// the point-to-point kernel (per unit area, up to π) and v the shadow-ray verdict.
    ///
    /// Weighting by k rather than by area alone: from a receiver point near a large emitter
    /// the nearby part carries most of F, and occluders mostly stand away from it, so an
    /// area-weighted fraction came out systematically low (on the Cornell box the boxes'
    /// indirect light rose 8–15 % at the default threshold when this changed). Where every
    /// sample is at a grazing angle (Σ k = 0) the area weights are used.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn visible_fraction(
        &self,
        x: DVec3,
        n: DVec3,
        recv_patch: u32,
        emitter: &PlacedFace,
        region: &Region,
        emit_patch: u32,
        visible: &mut dyn FnMut(DVec3, DVec3, [(u32, u32); 2]) -> bool,
    ) -> f64 {
        let rule = self.vis_rule(region);
        let (rp, ep) = (
            &self.patches[recv_patch as usize],
            &self.patches[emit_patch as usize],
        );
        let ignore = [(rp.object, rp.face), (ep.object, ep.face)];
        // Where the receiver's tangent plane cuts the emitter, only the part in front of it
        // carries F, so that part is sampled (the whole region's points may all lie behind).
        let cut = if rp.two_sided {
            None
        } else {
            let (poly, count) = emitter.polygon(region);
            crate::geometry::front_part(&poly[..count], x, n)
        };
        let (mut seen_k, mut total_k, mut seen_w) = (0.0, 0.0, 0.0);
        let mut add = |y: DVec3, w: f64| {
            let d = y - x;
            let r2 = d.length_squared();
            let cos_x = if rp.two_sided {
                n.dot(d).abs()
            } else {
                n.dot(d).max(0.0)
            };
            let cos_y = if ep.two_sided {
                emitter.normal.dot(d).abs()
            } else {
                (-emitter.normal.dot(d)).max(0.0)
            };
            let k = if r2 > 0.0 {
                w * cos_x * cos_y / (r2 * r2)
            } else {
                0.0
            };
            total_k += k;
            if visible(x, y, ignore) {
                seen_k += k;
                seen_w += w;
            }
        };
        match &cut {
            Some(part) => {
                for (y, w) in crate::geometry::polygon_samples(part, &self.tri_vis) {
                    add(y, w);
                }
            }
            None => {
                for (y, w) in emitter.sample_points(region, rule) {
                    add(y, w);
                }
            }
        }
        if total_k > 0.0 && total_k.is_finite() {
            seen_k / total_k
        } else {
            seen_w
        }
    }

    /// Visibility sample points of a receiver region: a jittered 3×3 stratification of the
    /// region (of the unit square folded onto the triangle for a triangle region), with equal
    /// weights. The jitter is a hash of the patch, the region and the stratum, so the points
    /// are fixed in the face's own frame: the same at every time node and for any thread count.
    ///
    /// Visibility is discontinuous over the receiver, and a Gauss rule puts a fixed, unequal
    /// weight on each node: the 3×3 rule's centre node carries 20 % of the element, so an
    /// occluder over the middle of an element (the Cornell light, 1 mm below the ceiling's
    /// centre, covers 4 % of it) blocked 20 % of every coarse link to that element (with the
    /// emitters refined, the ceiling came out 17 % darker on the Gauss nodes than on 4×4 cells
    /// of them). Equal weights at stratified points bound a single verdict's share by 1/9 and
    /// are unbiased over occluder positions.
    pub(super) fn visibility_points(
        &self,
        face: &PlacedFace,
        patch: u32,
        region: &Region,
    ) -> Vec<DVec3> {
        let corners = region.corners();
        let mut seed = u64::from(patch).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        for c in &corners {
            seed = splitmix64(seed ^ c[0].to_bits());
            seed = splitmix64(seed ^ c[1].to_bits());
        }
        let m = 3;
        let mut out = Vec::with_capacity(m * m);
        for i in 0..m {
            for j in 0..m {
                let h = splitmix64(seed ^ ((i * m + j) as u64));
                let ja = (h >> 11) as f64 / (1u64 << 53) as f64;
                let jb = (splitmix64(h) >> 11) as f64 / (1u64 << 53) as f64;
                let (mut a, mut b) = ((i as f64 + ja) / m as f64, (j as f64 + jb) / m as f64);
                if region.is_tri() && a + b > 1.0 {
                    (a, b) = (1.0 - a, 1.0 - b);
                }
                out.push(face.point(region.to_face(a, b)));
            }
        }
        out
    }

    /// Mean over the receiver region of the point-to-element form factor at time t:
    /// (1/|P_k|) ∫_{P_k} ∫_{P_l} k dq dp, estimated as F̄₀ · V̄ with
    ///
    /// F̄₀ = Σ_g w_g F(x_g) (the unoccluded factor at the receiver's Gauss points, exact to
    /// the rule's order), V̄ = Σ_u F(x_u) V(x_u) / Σ_u F(x_u) (the F-weighted visible fraction at
    /// the stratified visibility points x_u of [`Self::visibility_points`]).
    ///
    /// Unoccluded (V ≡ 1) this is F̄₀ exactly, so closed forms and closed-box balances keep
    /// their accuracy; only the discontinuous factor is sampled with equal weights. Shadow rays
    /// through `rays`, 9 receiver points × the emitter's visibility rule per call.
    pub(super) fn mean_form_factor(
        &self,
        h: &Hierarchy,
        k: ElemId,
        l: ElemId,
        t: f64,
        rays: &mut LinkRays<'_>,
    ) -> f64 {
        let (ek, el) = (h.get(k), h.get(l));
        let (fk, fl) = (self.place(ek.patch, t), self.place(el.patch, t));
        let dist = region_distance(&fk, &ek.region, &fl, &el.region);
        let parallel = fk.normal.dot(fl.normal) < -0.999;
        let unocc =
            |x: DVec3| self.unoccluded_factor(x, fk.normal, ek.patch, &fl, &el.region, el.patch);
        let pts = self.receiver_points(&fk, &ek.region, dist, parallel);
        let g0: f64 = pts.iter().map(|&(x, w)| w * unocc(x)).sum();
        if g0 <= 0.0 {
            return 0.0;
        }
        let vis = rays.begin(t);
        let (mut num, mut den) = (0.0, 0.0);
        for x in self.visibility_points(&fk, ek.patch, &ek.region) {
            let f = unocc(x);
            if f <= 0.0 {
                continue;
            }
            den += f;
            num += f * self.visible_fraction(
                x,
                fk.normal,
                ek.patch,
                &fl,
                &el.region,
                el.patch,
                &mut |a, b, ends| rays.visible(vis.as_deref(), a, b, ends),
            );
        }
        let g = if den > 0.0 {
            g0 * num / den
        } else {
            // No visibility point sees the emitter (a sliver of it above the receiver's
            // horizon): fall back to the Gauss points with their own verdicts.
            pts.iter()
                .map(|&(x, w)| {
                    w * self.point_to_element_with(
                        x,
                        fk.normal,
                        ek.patch,
                        &fl,
                        &el.region,
                        el.patch,
                        &mut |a, b, ends| rays.visible(vis.as_deref(), a, b, ends),
                    )
                })
                .sum()
        };
        rays.end();
        g
    }

    /// The interaction matrix of seed eq. 6 and the oracle's control values for receiver k and
    /// emitter l. Time integration runs over T_k ∩ T_l with the settings' Gauss rule, so
    /// reciprocity A_k|T_k| I_kl = A_l|T_l| I_lkᵀ holds for any nested pair.
    ///
    /// DESIGN.md §5: the shaft of the two ends' swept boxes over T_k ∩ T_l decides both skips —
    /// the kernel is time-constant when nothing moving differently from the ends may enter it
    /// ([`Self::kernel_constant`]), and with shaft culling the shadow rays are tested against the
    /// objects that may enter it only (none cast when there are none). Culling never changes a
    /// ray's verdict, so the matrix and control values are bit-identical with it off.
    #[must_use]
    pub fn element_transfer(&self, h: &Hierarchy, k: ElemId, l: ElemId) -> ElementTransfer {
        self.interactions.fetch_add(1, Ordering::Relaxed);
        let (ek, el) = (h.get(k), h.get(l));
        let Some(dom) = ek.interval.intersect(el.interval) else {
            return ElementTransfer {
                matrix: [[0.0; MAX_ORDER]; MAX_ORDER],
                control: Vec::new(),
                constant: true,
            };
        };
        let share = if self.clock.fixed.is_some() {
            1.0
        } else {
            0.5f64.powi(i32::from(dom.level) - i32::from(ek.interval.level))
        };
        let (rp, ep) = (
            &self.patches[ek.patch as usize],
            &self.patches[el.patch as usize],
        );
        let ends = [(rp.object, rp.face), (ep.object, ep.face)];
        let wants_constant = self.skip_constant
            && self.clock.fixed.is_none()
            && self.common_motion(h, k, l).is_some();
        let link_candidates = |iv: Interval| {
            let span = self.span(iv);
            let (bk, bl) = (
                self.element_box_over(h, k, span),
                self.element_box_over(h, l, span),
            );
            let mut shaft = Shaft::new(bk, bl);
            self.cut_by_end_plane(&mut shaft, h, k, bl, span);
            self.cut_by_end_plane(&mut shaft, h, l, bk, span);
            let mut occ = self.candidates(shaft, iv, ends);
            self.drop_own_translating_object(&mut occ, h, k, bl, span, ends);
            self.drop_own_translating_object(&mut occ, h, l, bk, span, ends);
            occ
        };
        let candidates = (self.shaft_culling || wants_constant).then(|| link_candidates(dom));
        let constant = self.clock.fixed.is_some()
            || (wants_constant
                && candidates.as_ref().is_some_and(|c| {
                    self.kernel_constant(h, k, l, &c.objects)
                        || self.clear_in_moving_frame(h, k, l, &c.objects, dom)
                }));
        let occluders = if self.shaft_culling {
            candidates.as_ref()
        } else {
            None
        };
        let static_ends = self.common_motion(h, k, l) == Some(None);
        let mut rays = LinkRays::new(self, occluders, static_ends);
        let g_const = if constant {
            Some(self.mean_form_factor(h, k, l, self.clock.mid(dom), &mut rays))
        } else {
            None
        };
        let mut m = [[0.0; MAX_ORDER]; MAX_ORDER];
        for (t, w) in self.clock.nodes(dom, &self.time_rule, 4.0, 8) {
            let g = g_const.unwrap_or_else(|| self.mean_form_factor(h, k, l, t, &mut rays));
            if g == 0.0 {
                continue;
            }
            let (sk, sl) = (self.clock.s(ek.interval, t), self.clock.s(el.interval, t));
            for i in 0..self.order {
                for j in 0..self.order {
                    m[i][j] += share * w * phi(i, sk) * phi(j, sl) * g;
                }
            }
        }
        // Oracle control values on the receiver's interval.
        let times = if constant {
            vec![self.clock.mid(ek.interval)]
        } else {
            self.clock.control_times(ek.interval)
        };
        let pts = self.control_points(&ek.region);
        let mut control = vec![0f32; pts.len() * times.len()];
        // The control times span T_k, which may be longer than T_k ∩ T_l: then they need the
        // shaft over T_k.
        let wide;
        let control_occluders = if dom == ek.interval || !self.shaft_culling {
            occluders
        } else {
            wide = link_candidates(ek.interval);
            Some(&wide)
        };
        let mut rays = LinkRays::new(self, control_occluders, static_ends);
        for (m_i, &t) in times.iter().enumerate() {
            let (fk, fl) = (self.place(ek.patch, t), self.place(el.patch, t));
            let vis = rays.begin(t);
            for (c, ab) in pts.iter().enumerate() {
                let x = fk.point(ek.region.to_face(ab[0], ab[1]));
                control[c * times.len() + m_i] = self.point_to_element_with(
                    x,
                    fk.normal,
                    ek.patch,
                    &fl,
                    &el.region,
                    el.patch,
                    &mut |a, b, ends| rays.visible(vis.as_deref(), a, b, ends),
                ) as f32;
            }
            rays.end();
        }
        ElementTransfer {
            matrix: m,
            control,
            constant,
        }
    }
}
