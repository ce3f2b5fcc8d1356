//! Point queries for the final gather: what a point receives from an element or from an
//! emitter's whole subtree at time t.

use super::*;

/// A leaf emitter's own radiance at time t, as its links deliver it at the centres of its
/// four quarters (`Region::split4`; the final gather's, without shapes; a triangle's centre
/// quarter is not used and may be left at zero); None where it is not known.
/// [`Transport::point_from_subtree`] fits its shape through them ([`LeafModel`]).
pub type LeafShape<'a> = dyn Fn(ElemId, f64) -> Option<[[f64; 3]; 4]> + 'a;

/// How many times a leaf is quartered for [`Transport::point_from_subtree`]'s shape reading
/// (down to 1/4^3 of the leaf next to the point).
const SHAPE_LEVELS: u8 = 3;

/// A leaf's shape over its own reference domain (unit square or triangle, `Region::to_face`):
/// bilinear through its quarters' centre values G_j (a quad, nodes ¼ and ¾ each way), or
/// linear through its three corner quarters' centroids (a triangle). The mean of either over
/// any sub-rectangle or sub-triangle is its value at the centre, so a region's mean radiance
/// is B̄_l + Ĝ(c) − Ĝ(leaf), with c the region's centre.
struct LeafModel {
    g: [[f64; 3]; 4],
    tri: bool,
}

impl LeafModel {
    /// The shape at local coordinates (a, b) of the leaf's reference domain.
    fn at(&self, a: f64, b: f64) -> [f64; 3] {
        let g = &self.g;
        if self.tri {
            // Corner quarters' centroids (1/6, 1/6), (2/3, 1/6), (1/6, 2/3).
            let (da, db) = (2.0 * (a - 1.0 / 6.0), 2.0 * (b - 1.0 / 6.0));
            std::array::from_fn(|ch| {
                g[0][ch] + (g[1][ch] - g[0][ch]) * da + (g[2][ch] - g[0][ch]) * db
            })
        } else {
            // Quarters 0..3 centred at (¼, ¼), (¾, ¼), (¾, ¾), (¼, ¾).
            let hi = |x: f64| 2.0 * (x - 0.25);
            let (sa, sb) = (hi(a), hi(b));
            let w = [
                (1.0 - sa) * (1.0 - sb),
                sa * (1.0 - sb),
                sa * sb,
                (1.0 - sa) * sb,
            ];
            std::array::from_fn(|ch| (0..4).map(|j| w[j] * g[j][ch]).sum())
        }
    }

    /// The shape's mean over the whole leaf.
    fn mean(&self) -> [f64; 3] {
        if self.tri {
            self.at(1.0 / 3.0, 1.0 / 3.0)
        } else {
            self.at(0.5, 0.5)
        }
    }
}

/// What `Transport::shaped_region` reads a leaf for.
struct ShapeCtx<'a> {
    recv_patch: u32,
    x: DVec3,
    n: DVec3,
    l: ElemId,
    t: f64,
    vis: &'a dyn VisibilityAt,
    tol: f64,
    rho_max: f64,
    shape: &'a LeafShape<'a>,
    fl: &'a PlacedFace,
    /// The leaf's region, radiance B̄_l and emission Lₑ at t.
    leaf: Region,
    b: [f64; 3],
    e: [f64; 3],
    /// The leaf's shape, fetched the first time a region of it is read with it.
    model: std::cell::OnceCell<Option<(LeafModel, [f64; 3])>>,
}

impl Transport {
    /// Final gather (seed §4: output at points): the form factor from point x (normal n) of
    /// receiving patch `recv_patch` to element `l` at time t, F(x → P_l) · V(x), with every
    /// object as a possible occluder (`vis`, a snapshot of the scene at t).
    #[must_use]
    pub fn point_from_element(
        &self,
        h: &Hierarchy,
        recv_patch: u32,
        x: DVec3,
        n: DVec3,
        l: ElemId,
        t: f64,
        vis: &dyn VisibilityAt,
    ) -> f64 {
        let el = h.get(l);
        let fl = self.place(el.patch, t);
        self.point_to_element(x, n, recv_patch, &fl, &el.region, el.patch, vis)
    }

    /// Final gather through an emitter's subtree: the radiance element `l` and its
    /// descendants send to point x (normal n) of patch `recv_patch` at time t,
    ///
    /// G(x, l) = B_l(t) F(x → P_l) V(x, P_l)        when ρ_max F(x → P_l) ΔB_l(t) ≤ tol,
    /// G(x, l) = Σ_c G(x, c)                          over l's space children otherwise,
    ///
    /// where ΔB_l(t) = maxᶜ |B_c(t) − B_l(t)| is how far l's children stray from its mean (a
    /// time split descends into the half holding t). The link that reads l was accepted by the
    /// oracle for l's mean over its whole receiver; at one point, a refined emitter's detail
    /// matters where it subtends much (a floor element under a lamp seen from the box standing
    /// on it), and this reads that detail wherever the point-to-element factor makes it
    /// exceed `tol`. `tol = ∞` gives `B_l F V` (the element's mean).
    #[allow(clippy::too_many_arguments)]
    #[must_use]
    pub fn point_from_subtree(
        &self,
        h: &Hierarchy,
        recv_patch: u32,
        x: DVec3,
        n: DVec3,
        l: ElemId,
        t: f64,
        vis: &dyn VisibilityAt,
        tol: f64,
        rho_max: f64,
        shape: Option<&LeafShape<'_>>,
    ) -> [f64; 3] {
        let el = h.get(l);
        match el.children {
            Children::Time(ids) => {
                let c = ids[el.interval.child_of(t, self.clock.duration)];
                return self
                    .point_from_subtree(h, recv_patch, x, n, c, t, vis, tol, rho_max, shape);
            }
            Children::Space(ids) if tol.is_finite() => {
                let fl = self.place(el.patch, t);
                let f0 = self.unoccluded_factor(x, n, recv_patch, &fl, &el.region, el.patch);
                if f0 <= 0.0 {
                    return [0.0; 3];
                }
                let b = self.eval(h, l, t);
                let spread = ids
                    .iter()
                    .map(|&c| {
                        let bc = self.eval(h, c, t);
                        (0..3).map(|ch| (bc[ch] - b[ch]).abs()).fold(0.0, f64::max)
                    })
                    .fold(0.0, f64::max);
                if rho_max * f0 * spread > tol {
                    let mut out = [0.0; 3];
                    for c in ids {
                        let g = self.point_from_subtree(
                            h, recv_patch, x, n, c, t, vis, tol, rho_max, shape,
                        );
                        for ch in 0..3 {
                            out[ch] += g[ch];
                        }
                    }
                    return out;
                }
                // Read as its mean: B_l F V with the factor just computed.
                let mut cast = 0u64;
                let v = self.visible_fraction(
                    x,
                    n,
                    recv_patch,
                    &fl,
                    &el.region,
                    el.patch,
                    &mut |a, y, ends| {
                        cast += 1;
                        vis.visible(a, y, ends)
                    },
                );
                self.rays.fetch_add(cast, Ordering::Relaxed);
                let f = f0 * v;
                return b.map(|c| c * f);
            }
            Children::None => {
                if let Some(shape) = shape {
                    let fl = self.place(el.patch, t);
                    let ctx = ShapeCtx {
                        recv_patch,
                        x,
                        n,
                        l,
                        t,
                        vis,
                        tol,
                        rho_max,
                        shape,
                        fl: &fl,
                        leaf: el.region,
                        b: self.eval(h, l, t),
                        e: self.emission_at(el.patch, t),
                        model: std::cell::OnceCell::new(),
                    };
                    if let Some(v) =
                        self.shaped_region(&ctx, el.patch, &el.region, ctx.b, SHAPE_LEVELS)
                    {
                        return v;
                    }
                }
            }
            Children::Space(_) => {}
        }
        let f = self.point_from_element(h, recv_patch, x, n, l, t, vis);
        self.eval(h, l, t).map(|v| v * f)
    }

    /// A leaf emitter read with its shape where x sees it under an uneven kernel: the leaf's
    /// radiance is one mean B̄_l, but what x receives from it is Σ_j F(x → P_j) V_j B_j over
    /// its quarters P_j, and B̄_l F V errs by Σ_j (w_j − a_j)(B_j − B̄_l) F (w_j the share of
    /// F that P_j carries, a_j its share of the area). Where ρ_max · F · ½Σ_j |w_j − a_j| ·
    /// (B̄_l − Lₑ) exceeds `tol` (only the reflected part varies over a face: its emission Lₑ
    /// is uniform; the point is close to the leaf: a corner of a room, where the walls'
    /// nearest parts carry most of what the floor's corner sees), the quarters' radiances are
    /// B_j = B̄_l + Ĝ(P_j) − Ĝ(P_l), with Ĝ the leaf's shape ([`LeafModel`], through the
    /// leaf's own links evaluated at its quarters' centres by `shape`, once per leaf at its
    /// interval's time nodes; the mean stays the solve's) and Ĝ(P) its mean over P, and a quarter x still sees
    /// unevenly is quartered again, `levels` more times at most (from [`SHAPE_LEVELS`]), with
    /// the same shape. Here over `region` of the leaf, whose radiance there is `b`; None where
    /// the region is read as its mean.
    fn shaped_region(
        &self,
        c: &ShapeCtx<'_>,
        patch: u32,
        region: &Region,
        b: [f64; 3],
        levels: u8,
    ) -> Option<[f64; 3]> {
        if levels == 0 {
            return None;
        }
        let (recv_patch, x, n, fl) = (c.recv_patch, c.x, c.n, c.fl);
        let quarters = region.split4();
        let f0 = quarters
            .each_ref()
            .map(|q| self.unoccluded_factor(x, n, recv_patch, fl, q, patch));
        let total: f64 = f0.iter().sum();
        if total <= 0.0 {
            return None;
        }
        let areas = quarters.each_ref().map(|q| fl.region_area(q));
        let area: f64 = areas.iter().sum();
        if area <= 0.0 {
            return None;
        }
        let uneven = 0.5
            * f0.iter()
                .zip(&areas)
                .map(|(f, a)| (f / total - a / area).abs())
                .sum::<f64>();
        // Only the reflected part B − Lₑ varies over a leaf (a face's emission is uniform).
        let b_max = (0..3).map(|ch| b[ch] - c.e[ch]).fold(0.0, f64::max);
        if c.rho_max * total * uneven * b_max <= c.tol {
            return None;
        }
        let (model, g_mean) = c
            .model
            .get_or_init(|| {
                let g = (c.shape)(c.l, c.t)?;
                let m = LeafModel {
                    g,
                    tri: c.leaf.is_tri(),
                };
                let mean = m.mean();
                Some((m, mean))
            })
            .as_ref()?;
        let mut out = [0.0; 3];
        let mut cast = 0u64;
        for (q, f) in quarters.iter().zip(&f0) {
            if *f <= 0.0 {
                continue;
            }
            let [la, lb] = c.leaf.to_local(q.centre());
            let gq = model.at(la, lb);
            let bq: [f64; 3] = std::array::from_fn(|ch| (c.b[ch] + gq[ch] - g_mean[ch]).max(0.0));
            if let Some(v) = self.shaped_region(c, patch, q, bq, levels - 1) {
                for ch in 0..3 {
                    out[ch] += v[ch];
                }
                continue;
            }
            let v = self.visible_fraction(x, n, recv_patch, fl, q, patch, &mut |a, y, e| {
                cast += 1;
                c.vis.visible(a, y, e)
            });
            for ch in 0..3 {
                out[ch] += f * v * bq[ch];
            }
        }
        self.rays.fetch_add(cast, Ordering::Relaxed);
        Some(out)
    }

    /// For an end `e` on an object that only translates during the span (its swept box makes it
    /// a candidate of every link it ends), test the object's own other faces in its own space,
    /// where e stands still and the other end stays within its world box `other` less the
    /// object's translations over the span: the shaft between the two there, cut by e's plane,
    /// contains every shadow segment at every time of the span. The object is dropped from the
    /// candidates when none of its other faces can meet it (DESIGN.md §5).
    pub(super) fn drop_own_translating_object(
        &self,
        occ: &mut Occluders,
        h: &Hierarchy,
        e: ElemId,
        other: (DVec3, DVec3),
        span: (f64, f64),
        ends: [(u32, u32); 2],
    ) {
        let el = h.get(e);
        let p = &self.patches[el.patch as usize];
        let motion = &self.motions[p.motion as usize];
        if motion.is_static()
            || span.0 == span.1
            || !motion.is_translation()
            || !occ.objects.contains(&p.object)
        {
            return;
        }
        let (t_lo, t_hi) = motion.bounds_over(DVec3::ZERO, DVec3::ZERO, span.0, span.1);
        let local = p.place(&glam::DAffine3::IDENTITY);
        let (poly, n) = local.polygon(&el.region);
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for v in &poly[..n] {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        let other_local = (other.0 - t_hi, other.1 - t_lo);
        let mut shaft = Shaft::new((lo, hi), other_local);
        let flatness = poly[..n]
            .iter()
            .map(|q| local.normal.dot(*q - poly[0]).abs())
            .fold(0.0, f64::max);
        shaft.cut_by_end_plane(
            local.normal,
            poly[0],
            flatness,
            other_local,
            self.visibility.trim,
        );
        if !self.visibility.object_meets(p.object, &shaft, ends) {
            occ.objects.retain(|&o| o != p.object);
        }
    }

    /// [`Shaft::cut_by_end_plane`] for element `e` as one end of a link whose other end stays in
    /// `other` over `span`, when e does not move during the span.
    pub(super) fn cut_by_end_plane(
        &self,
        shaft: &mut Shaft,
        h: &Hierarchy,
        e: ElemId,
        other: (DVec3, DVec3),
        span: (f64, f64),
    ) {
        let el = h.get(e);
        let motion = &self.motions[self.patches[el.patch as usize].motion as usize];
        if !(motion.is_static() || span.0 == span.1) {
            return;
        }
        let f = self.place(el.patch, span.0);
        let (poly, n) = f.polygon(&el.region);
        let flatness = poly[..n]
            .iter()
            .map(|p| f.normal.dot(*p - poly[0]).abs())
            .fold(0.0, f64::max);
        shaft.cut_by_end_plane(f.normal, poly[0], flatness, other, self.visibility.trim);
    }
}
