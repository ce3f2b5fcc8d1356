//! Occluders of a link (DESIGN.md §5): swept boxes of elements and objects, the shaft's
//! candidate occluders, time-constant kernels, and the shadow rays of one link over its time
//! nodes.

use super::*;

/// The objects that may block a link's shadow rays and the link's shaft (DESIGN.md §5).
pub(crate) struct Occluders {
    shaft: Shaft,
    pub(crate) objects: Vec<u32>,
}

/// The shadow rays of one link over its time nodes (DESIGN.md §5). Without occluders (culling
/// off) every ray is tested against all objects. With them, rays are tested against the
/// candidates only; when both ends are static, the verdicts against the static candidates are
/// the same at every time (same points, same geometry), so they are cast once, on the first
/// pass, and reused, and only the moving candidates whose box at t meets the shaft are tested
/// per time. A pass must visit the same (x, y) pairs in the same order each time, which holds
/// for two static ends (their points do not depend on t).
pub(crate) struct LinkRays<'a> {
    tr: &'a Transport,
    occluders: Option<&'a Occluders>,
    /// Static ends with culling: the static candidates' snapshot, the moving candidates, and
    /// the verdicts against the static ones in pass order (filled by the first pass).
    memo: Option<Memo<'a>>,
    /// Rays cast in the current pass.
    cast: u64,
}

struct Memo<'a> {
    statics: Option<Box<dyn VisibilityAt + 'a>>,
    moving: Vec<u32>,
    verdicts: Vec<bool>,
    cursor: usize,
}

impl<'a> LinkRays<'a> {
    pub(crate) fn new(
        tr: &'a Transport,
        occluders: Option<&'a Occluders>,
        static_ends: bool,
    ) -> Self {
        let memo = occluders.filter(|_| static_ends).map(|o| {
            let (statics, moving): (Vec<u32>, Vec<u32>) = o
                .objects
                .iter()
                .partition(|&&i| tr.motions[tr.objects[i as usize].motion as usize].is_static());
            Memo {
                statics: if statics.is_empty() {
                    None
                } else {
                    tr.visibility.at_objects(0.0, &statics, &o.shaft)
                },
                moving,
                verdicts: Vec::new(),
                cursor: 0,
            }
        });
        LinkRays {
            tr,
            occluders,
            memo,
            cast: 0,
        }
    }

    /// Start a pass at time t: the snapshot of what must be tested at t (None: nothing).
    pub(crate) fn begin(&mut self, t: f64) -> Option<Box<dyn VisibilityAt + 'a>> {
        match (&mut self.memo, self.occluders) {
            (Some(m), Some(o)) => {
                m.cursor = 0;
                if m.moving.is_empty() {
                    None
                } else {
                    self.tr.visibility.at_objects(t, &m.moving, &o.shaft)
                }
            }
            _ => self.tr.snapshot(t, self.occluders),
        }
    }

    /// The verdict for the segment a → b in the current pass.
    pub(crate) fn visible(
        &mut self,
        snapshot: Option<&dyn VisibilityAt>,
        a: DVec3,
        b: DVec3,
        ends: [(u32, u32); 2],
    ) -> bool {
        // A segment tested against anything counts as one ray, however its test is split.
        let mut cast = false;
        if let Some(m) = &mut self.memo {
            let v = if let Some(v) = m.verdicts.get(m.cursor) {
                *v
            } else {
                let v = m.statics.as_ref().is_none_or(|s| {
                    cast = true;
                    s.visible(a, b, ends)
                });
                m.verdicts.push(v);
                v
            };
            m.cursor += 1;
            if !v {
                self.cast += u64::from(cast);
                return false;
            }
        }
        let v = snapshot.is_none_or(|s| {
            cast = true;
            s.visible(a, b, ends)
        });
        self.cast += u64::from(cast);
        v
    }

    /// End a pass: count its rays.
    pub(crate) fn end(&mut self) {
        self.tr.rays.fetch_add(self.cast, Ordering::Relaxed);
        self.cast = 0;
    }
}

impl Transport {
    /// Swept world box of an element over an interval.
    pub fn element_box(&self, h: &Hierarchy, e: ElemId, iv: Interval) -> (DVec3, DVec3) {
        self.element_box_over(h, e, self.clock.bounds(iv))
    }

    /// The times a link over `iv` is evaluated at: [α, β], or the frozen time twice.
    pub(super) fn span(&self, iv: Interval) -> (f64, f64) {
        match self.clock.fixed {
            Some(t) => (t, t),
            None => self.clock.bounds(iv),
        }
    }

    /// Swept world box of an element over the times [a, b].
    pub(super) fn element_box_over(
        &self,
        h: &Hierarchy,
        e: ElemId,
        (a, b): (f64, f64),
    ) -> (DVec3, DVec3) {
        let (lo, hi) = self.element_local_box(h, e);
        let motion = self.patches[h.get(e).patch as usize].motion;
        self.motions[motion as usize].bounds_over(lo, hi, a, b)
    }

    /// Box of an element in its object's own space.
    pub(crate) fn element_local_box(&self, h: &Hierarchy, e: ElemId) -> (DVec3, DVec3) {
        let el = h.get(e);
        let local = self.patches[el.patch as usize].place(&glam::DAffine3::IDENTITY);
        let (poly, n) = local.polygon(&el.region);
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for v in &poly[..n] {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        (lo, hi)
    }

    /// The precomputed swept world box of moving object `oi` over `iv` (None when static).
    pub(super) fn swept_box(&self, oi: usize, iv: Interval) -> Option<(DVec3, DVec3)> {
        let levels = self.swept[oi].as_ref()?;
        let lvl = (iv.level as usize).min(levels.len() - 1);
        let idx = (iv.index >> (iv.level as usize - lvl)) as usize;
        Some(levels[lvl][idx])
    }

    /// Objects that may block a shadow ray inside `shaft` during `iv` (the faces `ends`
    /// excepted): see [`SceneVisibility::shaft_candidates`].
    pub(crate) fn candidates(
        &self,
        shaft: Shaft,
        iv: Interval,
        ends: [(u32, u32); 2],
    ) -> Occluders {
        let objects = self
            .visibility
            .shaft_candidates(&shaft, self.span(iv), ends, |oi| self.swept_box(oi, iv));
        Occluders { shaft, objects }
    }

    /// Whether every object in `objects` moves with `motion` (None: is static), so that it
    /// keeps its place relative to a link's ends that move that way.
    pub(crate) fn all_move_with(&self, objects: &[u32], motion: Option<u32>) -> bool {
        objects.iter().all(|&o| {
            let m = self.objects[o as usize].motion;
            match motion {
                None => self.motions[m as usize].is_static(),
                Some(mm) => m == mm,
            }
        })
    }

    /// A visibility snapshot at t for a link whose rays may meet only `occluders` (None: all
    /// objects), less the moving ones that are outside the shaft at t; None when nothing can
    /// block (every ray is visible and none is cast).
    pub(crate) fn snapshot(
        &self,
        t: f64,
        occluders: Option<&Occluders>,
    ) -> Option<Box<dyn VisibilityAt + '_>> {
        match occluders {
            None => Some(self.visibility.at(t)),
            Some(o) if o.objects.is_empty() => None,
            Some(o) => self.visibility.at_objects(t, &o.objects, &o.shaft),
        }
    }

    /// DESIGN.md §5: a link whose two ends move together (or are both static) and whose shaft
    /// no other motion can enter during the interval has a time-constant kernel. `candidates` are
    /// the objects that may meet the shaft of the two ends' swept boxes over the interval
    /// ([`Self::candidates`]: static ones tested through their BVH, moving ones by their swept
    /// box); the kernel is constant when every candidate moves with the ends. Static objects
    /// count as another motion for two ends that move together.
    pub(super) fn kernel_constant(
        &self,
        h: &Hierarchy,
        k: ElemId,
        l: ElemId,
        candidates: &[u32],
    ) -> bool {
        if self.clock.fixed.is_some() {
            return true;
        }
        if !self.skip_constant {
            return false;
        }
        match self.common_motion(h, k, l) {
            Some(m) => self.all_move_with(candidates, m),
            None => false,
        }
    }

    /// DESIGN.md §5 for two ends that move together with a moving motion m while static objects
    /// meet the world shaft swept over the interval: the kernel is still constant at every time
    /// node of the link's quadrature when, at each node t, no static candidate meets the ends'
    /// shaft placed at t (the shaft is fixed in m's frame), and every moving candidate moves
    /// with m. Exact for the quadrature: the kernel is evaluated only at those nodes.
    pub(super) fn clear_in_moving_frame(
        &self,
        h: &Hierarchy,
        k: ElemId,
        l: ElemId,
        candidates: &[u32],
        dom: Interval,
    ) -> bool {
        let Some(Some(m)) = self.common_motion(h, k, l) else {
            return false;
        };
        let mut statics = Vec::new();
        for &o in candidates {
            let om = self.objects[o as usize].motion;
            if om == m {
                continue;
            }
            if !self.motions[om as usize].is_static() {
                return false;
            }
            statics.push(o);
        }
        let local = Shaft::new(self.element_local_box(h, k), self.element_local_box(h, l));
        let (pk, pl) = (
            &self.patches[h.get(k).patch as usize],
            &self.patches[h.get(l).patch as usize],
        );
        let ends = [(pk.object, pk.face), (pl.object, pl.face)];
        self.clock
            .nodes(dom, &self.time_rule, 4.0, 8)
            .iter()
            .all(|&(t, _)| {
                let frame_from_world = self.motions[m as usize].at(t).inverse();
                statics.iter().all(|&o| {
                    let world_from_o = self.motions[self.objects[o as usize].motion as usize].at(t);
                    let shaft = local.in_object_space(&(frame_from_world * world_from_o));
                    !self.visibility.object_meets(o, &shaft, ends)
                })
            })
    }

    /// The motion both ends of a link share: Some(None) when both are static, Some(Some(m))
    /// when both move with motion m, None when they move apart.
    pub(super) fn common_motion(&self, h: &Hierarchy, k: ElemId, l: ElemId) -> Option<Option<u32>> {
        let (mk, ml) = (
            self.patches[h.get(k).patch as usize].motion,
            self.patches[h.get(l).patch as usize].motion,
        );
        let (sk, sl) = (
            self.motions[mk as usize].is_static(),
            self.motions[ml as usize].is_static(),
        );
        if sk && sl {
            Some(None)
        } else if mk == ml {
            Some(Some(mk))
        } else {
            None
        }
    }

    /// Whether the two elements can never exchange light: they move together and one lies
    /// entirely behind the other's plane (or they are coplanar).
    #[must_use]
    pub fn never_facing(&self, h: &Hierarchy, k: ElemId, l: ElemId) -> bool {
        let (pk, pl) = (h.get(k).patch, h.get(l).patch);
        if pk == pl {
            return true;
        }
        if self.patches[pk as usize].motion != self.patches[pl as usize].motion
            || self.patches[pk as usize].two_sided
            || self.patches[pl as usize].two_sided
        {
            return false;
        }
        let t = self.clock.clip_mid();
        let (fk, fl) = (self.place(pk, t), self.place(pl, t));
        let behind = |f: &PlacedFace, g: &PlacedFace| {
            let scale = (g.p[1] - g.p[0]).length().max((f.p[1] - f.p[0]).length());
            (0..g.n as usize).all(|i| f.normal.dot(g.p[i] - f.p[0]) <= 1e-9 * scale)
        };
        behind(&fk, &fl) || behind(&fl, &fk)
    }
}
