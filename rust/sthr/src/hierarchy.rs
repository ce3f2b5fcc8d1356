//! The arena of space-time elements (seed §3.2): a patch region times a dyadic interval, with L
//! time coefficients per colour channel of radiance B, gathered irradiance I and emission Lₑ.
//!
//! Every input face is the root of one tree over the whole animation. An element is split at most
//! once, either in space (four children over the same interval: push copies, pull is the
//! area-weighted mean) or in time (two children over the halves: push I′ = PᵀI, I″ = QᵀI; pull
//! B = (PB′ + QB″)/2). Whatever splits it first, later refinements reuse those children, with
//! one exception: an element split in time whose link needs it in space has its subtree
//! rotated so that the space split comes first ([`Hierarchy::space_over_time`]).

use crate::basis::{Coeffs, Interval, TwoScale, MAX_ORDER};
use crate::geometry::Region;

/// Index of an element in the arena.
pub type ElemId = u32;

/// Coefficients of the three colour channels.
pub type Rgb = [Coeffs; 3];

/// The parent of an element replaced by [`Hierarchy::space_over_time`]: no tree holds it.
pub const DETACHED: ElemId = u32::MAX - 1;

/// Zero coefficients.
pub const ZERO: Rgb = [[0.0; MAX_ORDER]; 3];

/// How an element is split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Children {
    /// A leaf.
    None,
    /// Four space children over the same interval.
    Space([ElemId; 4]),
    /// Two time children over the two halves.
    Time([ElemId; 2]),
}

/// One space-time element.
#[derive(Debug, Clone)]
pub struct Element {
    /// Patch (input face) index.
    pub patch: u32,
    /// Part of the face.
    pub region: Region,
    /// Dyadic time interval.
    pub interval: Interval,
    /// World area (at the middle of the interval).
    pub area: f64,
    /// Split state.
    pub children: Children,
    /// Parent, or `u32::MAX` for a root.
    pub parent: ElemId,
    /// Radiance coefficients B (per channel, L time coefficients).
    pub b: Rgb,
    /// Irradiance gathered at this level in the last gather (radiosity-kernel units: L = Lₑ + ρI).
    pub gathered: Rgb,
    /// Emission coefficients Lₑ.
    pub emission: Rgb,
}

/// All elements of a solve.
#[derive(Debug, Clone)]
pub struct Hierarchy {
    /// The arena.
    pub elements: Vec<Element>,
    /// Root element of each patch.
    pub roots: Vec<ElemId>,
    /// Two-scale matrices of the order in use.
    pub two_scale: TwoScale,
    /// Order L.
    pub order: usize,
}

impl Hierarchy {
    /// Empty hierarchy for order L.
    #[must_use]
    pub fn new(order: usize) -> Self {
        Hierarchy {
            elements: Vec::new(),
            roots: Vec::new(),
            two_scale: TwoScale::new(order),
            order,
        }
    }

    /// Add a root element for a patch.
    pub fn add_root(&mut self, patch: u32, region: Region, area: f64, emission: Rgb) -> ElemId {
        let id = self.elements.len() as ElemId;
        self.elements.push(Element {
            patch,
            region,
            interval: Interval::ROOT,
            area,
            children: Children::None,
            parent: u32::MAX,
            b: emission,
            gathered: ZERO,
            emission,
        });
        self.roots.push(id);
        id
    }

    /// Element by id.
    #[must_use]
    pub fn get(&self, id: ElemId) -> &Element {
        &self.elements[id as usize]
    }

    /// Split a leaf in space. `area_of` gives each child region's area, `emission_of` its
    /// emission coefficients. The children start with the parent's radiance (a copy: Haar in
    /// space) so that the oracle sees sensible values before the next gather.
    pub fn split_space(&mut self, id: ElemId, area_of: impl Fn(&Region) -> f64) -> [ElemId; 4] {
        let parent = self.elements[id as usize].clone();
        debug_assert!(parent.children == Children::None);
        let regions = parent.region.split4();
        let mut ids = [0; 4];
        for (c, region) in regions.iter().enumerate() {
            ids[c] = self.elements.len() as ElemId;
            self.elements.push(Element {
                patch: parent.patch,
                region: *region,
                interval: parent.interval,
                area: area_of(region),
                children: Children::None,
                parent: id,
                b: parent.b,
                gathered: ZERO,
                emission: parent.emission,
            });
        }
        self.elements[id as usize].children = Children::Space(ids);
        ids
    }

    /// Split a leaf in time; `emission_of` projects the patch's emission on each half.
    pub fn split_time(&mut self, id: ElemId, emission_of: impl Fn(Interval) -> Rgb) -> [ElemId; 2] {
        let parent = self.elements[id as usize].clone();
        debug_assert!(parent.children == Children::None);
        let halves = parent.interval.children();
        let mut ids = [0; 2];
        for (c, interval) in halves.iter().enumerate() {
            ids[c] = self.elements.len() as ElemId;
            let mut b = ZERO;
            for ch in 0..3 {
                b[ch] = self.two_scale.push(c, &parent.b[ch]);
            }
            self.elements.push(Element {
                patch: parent.patch,
                region: parent.region,
                interval: *interval,
                area: parent.area,
                children: Children::None,
                parent: id,
                b,
                gathered: ZERO,
                emission: emission_of(*interval),
            });
        }
        self.elements[id as usize].children = Children::Time(ids);
        ids
    }

    /// Put a space split above the time split of `id` (a rotation of its subtree): an element
    /// of patch P over T whose children are time children gets four space children (P_k, T),
    /// each holding what the old subtree held over quadrant P_k. Every element of the old
    /// subtree above its first space splits, A = (P, J), is replaced by the four elements
    /// (P_k, J): a time split over the same halves, a leaf with A's radiance and emission
    /// (space children copy, as in [`Self::split_space`]); an element split in space is
    /// replaced by its own children. The piecewise radiance the tree holds, and what push-pull
    /// makes of it, are unchanged: push copies in space and the two-scale push acts per
    /// quadrant alike. A link that read an emitter split in time before space could only see
    /// its whole area at once, however close its receiver (notes/time-resolution.md).
    ///
    /// Returns the replaced elements with their four replacements, in the order they were
    /// replaced (an element's replacements may be replaced later in the list, never earlier).
    /// Replaced elements stay in the arena, detached: no parent reaches them.
    pub fn space_over_time(
        &mut self,
        id: ElemId,
        area_of: impl Fn(&Region, Interval) -> f64,
    ) -> Vec<(ElemId, [ElemId; 4])> {
        let Children::Time(halves) = self.elements[id as usize].children else {
            return Vec::new();
        };
        let regions = self.elements[id as usize].region.split4();
        let mut replaced = Vec::new();
        let r0 = self.quarter(halves[0], &regions, &area_of, &mut replaced);
        let r1 = self.quarter(halves[1], &regions, &area_of, &mut replaced);
        let (interval, emission) = {
            let x = &self.elements[id as usize];
            (x.interval, x.emission)
        };
        let tops = self.time_pairs(id, interval, emission, &regions, [r0, r1], &area_of);
        self.elements[id as usize].children = Children::Space(tops);
        replaced
    }

    /// The four quarters of element `a` (see [`Self::space_over_time`]).
    fn quarter(
        &mut self,
        a: ElemId,
        regions: &[Region; 4],
        area_of: &impl Fn(&Region, Interval) -> f64,
        replaced: &mut Vec<(ElemId, [ElemId; 4])>,
    ) -> [ElemId; 4] {
        let el = self.elements[a as usize].clone();
        let out = match el.children {
            Children::Space(ids) => ids,
            Children::Time(halves) => {
                let r0 = self.quarter(halves[0], regions, area_of, replaced);
                let r1 = self.quarter(halves[1], regions, area_of, replaced);
                // The parent is set when the caller pairs these with their siblings.
                self.time_pairs(
                    el.parent,
                    el.interval,
                    el.emission,
                    regions,
                    [r0, r1],
                    area_of,
                )
            }
            Children::None => {
                let mut ids = [0; 4];
                for (k, region) in regions.iter().enumerate() {
                    ids[k] = self.elements.len() as ElemId;
                    self.elements.push(Element {
                        region: *region,
                        area: area_of(region, el.interval),
                        gathered: ZERO,
                        ..el.clone()
                    });
                }
                ids
            }
        };
        let detached = &mut self.elements[a as usize];
        detached.children = Children::None;
        detached.parent = DETACHED;
        replaced.push((a, out));
        out
    }

    /// Four new elements (P_k, `interval`, `emission`) under `parent`, each split in time into
    /// the k-th of `halves[0]` and of `halves[1]`; their radiance is the two-scale pull of
    /// those.
    #[allow(clippy::too_many_arguments)]
    fn time_pairs(
        &mut self,
        parent: ElemId,
        interval: Interval,
        emission: Rgb,
        regions: &[Region; 4],
        halves: [[ElemId; 4]; 2],
        area_of: &impl Fn(&Region, Interval) -> f64,
    ) -> [ElemId; 4] {
        let mut ids = [0; 4];
        for (k, region) in regions.iter().enumerate() {
            let (c0, c1) = (halves[0][k], halves[1][k]);
            let id = self.elements.len() as ElemId;
            let mut b = ZERO;
            for ch in 0..3 {
                b[ch] = self.two_scale.pull(
                    &self.elements[c0 as usize].b[ch],
                    &self.elements[c1 as usize].b[ch],
                );
            }
            self.elements.push(Element {
                patch: self.elements[c0 as usize].patch,
                region: *region,
                interval,
                area: area_of(region, interval),
                children: Children::Time([c0, c1]),
                parent,
                b,
                gathered: ZERO,
                emission,
            });
            self.elements[c0 as usize].parent = id;
            self.elements[c1 as usize].parent = id;
            ids[k] = id;
        }
        ids
    }

    /// Push-pull over the tree below `id` (seed §3.5): irradiance `down` arrives from above, is
    /// added to what this element gathered and pushed to the children; leaves compute
    /// B = Lₑ + ρ·I coefficient by coefficient; radiance is pulled back up. New radiance of every
    /// element of the subtree is appended to `out`; returns the subtree root's radiance.
    pub fn push_pull(
        &self,
        id: ElemId,
        down: &Rgb,
        rho: [f64; 3],
        out: &mut Vec<(ElemId, Rgb)>,
    ) -> Rgb {
        let e = &self.elements[id as usize];
        let mut total = e.gathered;
        for ch in 0..3 {
            for i in 0..self.order {
                total[ch][i] += down[ch][i];
            }
        }
        let b = match e.children {
            Children::None => {
                let mut b = e.emission;
                for ch in 0..3 {
                    for i in 0..self.order {
                        b[ch][i] += rho[ch] * total[ch][i];
                    }
                }
                b
            }
            Children::Space(ids) => {
                let mut b = ZERO;
                let mut area = 0.0;
                for c in ids {
                    let bc = self.push_pull(c, &total, rho, out);
                    let a = self.elements[c as usize].area;
                    area += a;
                    for ch in 0..3 {
                        for i in 0..self.order {
                            b[ch][i] += a * bc[ch][i];
                        }
                    }
                }
                let inv = if area > 0.0 { 1.0 / area } else { 0.0 };
                for ch in 0..3 {
                    for i in 0..self.order {
                        b[ch][i] *= inv;
                    }
                }
                b
            }
            Children::Time(ids) => {
                let mut d0 = ZERO;
                let mut d1 = ZERO;
                for ch in 0..3 {
                    d0[ch] = self.two_scale.push(0, &total[ch]);
                    d1[ch] = self.two_scale.push(1, &total[ch]);
                }
                let b0 = self.push_pull(ids[0], &d0, rho, out);
                let b1 = self.push_pull(ids[1], &d1, rho, out);
                let mut b = ZERO;
                for ch in 0..3 {
                    b[ch] = self.two_scale.pull(&b0[ch], &b1[ch]);
                }
                b
            }
        };
        out.push((id, b));
        b
    }

    /// The leaf of patch tree `root` at face parameters `uv` and time `t` (animation length
    /// `duration`).
    #[must_use]
    pub fn leaf_at(&self, root: ElemId, uv: [f64; 2], t: f64, duration: f64) -> ElemId {
        let mut id = root;
        loop {
            match self.elements[id as usize].children {
                Children::None => return id,
                Children::Time(ids) => {
                    id = ids[self.elements[id as usize].interval.child_of(t, duration)];
                }
                Children::Space(ids) => {
                    let mut best = ids[0];
                    let mut margin = f64::NEG_INFINITY;
                    for c in ids {
                        let m = self.elements[c as usize].region.inside_margin(uv);
                        if m > margin {
                            margin = m;
                            best = c;
                        }
                    }
                    id = best;
                }
            }
        }
    }

    /// Number of leaves reachable from the roots (elements replaced by
    /// [`Self::space_over_time`] are not).
    #[must_use]
    pub fn leaf_count(&self) -> usize {
        self.post_order()
            .iter()
            .filter(|&&id| self.elements[id as usize].children == Children::None)
            .count()
    }

    /// Every element reachable from the roots, children before their parents (root by root).
    /// Element ids are not in that order once a subtree was rotated by
    /// [`Self::space_over_time`].
    #[must_use]
    pub fn post_order(&self) -> Vec<ElemId> {
        let mut out = Vec::with_capacity(self.elements.len());
        let mut stack: Vec<(ElemId, bool)> = self.roots.iter().rev().map(|&r| (r, false)).collect();
        while let Some((id, expanded)) = stack.pop() {
            if expanded {
                out.push(id);
                continue;
            }
            stack.push((id, true));
            match self.elements[id as usize].children {
                Children::None => {}
                Children::Space(ids) => stack.extend(ids.iter().rev().map(|&c| (c, false))),
                Children::Time(ids) => stack.extend(ids.iter().rev().map(|&c| (c, false))),
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basis::eval;

    /// A quad face split in time first, then in space below some time nodes, with radiance
    /// and gathered irradiance everywhere; each test point's radiance after push-pull.
    fn radiance_at(h: &Hierarchy, points: &[([f64; 2], f64)]) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        let mut h = h.clone();
        let mut upd = Vec::new();
        h.push_pull(h.roots[0], &ZERO, [0.5, 0.7, 0.9], &mut upd);
        for (id, b) in upd {
            h.elements[id as usize].b = b;
        }
        for &(uv, t) in points {
            let leaf = h.leaf_at(h.roots[0], uv, t, 1.0);
            let el = h.get(leaf);
            let (a, b) = el.interval.bounds(1.0);
            let s = (t - a) / (b - a);
            out.push([0, 1, 2].map(|ch| eval(&el.b[ch], h.order, s)));
        }
        out
    }

    #[test]
    fn a_space_split_put_above_a_time_split_holds_the_same_radiance() {
        for order in 1..=3 {
            let mut h = Hierarchy::new(order);
            let whole = Region::whole(4);
            let root = h.add_root(0, whole, 1.0, ZERO);
            let [a0, a1] = h.split_time(root, |_| ZERO);
            let [b0, b1] = h.split_time(a0, |_| ZERO);
            let quarters = h.split_space(a1, |_| 0.25);
            h.split_space(b1, |_| 0.25);
            let [c0, _] = h.split_time(quarters[2], |_| ZERO);
            // Distinct irradiance on every element (a linear and a quadratic part in time),
            // emission on some leaves.
            let n = h.elements.len();
            for (i, el) in h.elements.iter_mut().enumerate() {
                let x = i as f64 / n as f64;
                el.gathered = [0, 1, 2].map(|ch| {
                    let mut c = [0.0; MAX_ORDER];
                    c[0] = 1.0 + x + 0.1 * ch as f64;
                    c[1] = 0.3 - x;
                    c[2] = 0.05 * x;
                    c
                });
            }
            h.elements[b0 as usize].emission[0][0] = 2.0;
            h.elements[c0 as usize].emission[1][0] = 3.0;
            let points: Vec<([f64; 2], f64)> = (0..200)
                .map(|i| {
                    let f = |k: u32| ((i * k) % 97) as f64 / 97.0 + 0.003;
                    ([f(13), f(29)], f(41).min(0.999))
                })
                .collect();
            let before = radiance_at(&h, &points);
            let replaced = h.space_over_time(root, |_, _| 0.25);
            // a0 and b0 (a leaf: four new leaves), b1 and a1 (by their space children) are
            // replaced; the links at a replaced element move to its replacements, and so does
            // what it gathered.
            assert_eq!(replaced.len(), 4, "order {order}");
            for (old, new) in &replaced {
                let g = h.elements[*old as usize].gathered;
                assert_eq!(h.get(*old).parent, DETACHED);
                for r in new {
                    if h.get(*r).parent != DETACHED {
                        for ch in 0..3 {
                            for i in 0..order {
                                h.elements[*r as usize].gathered[ch][i] += g[ch][i];
                            }
                        }
                    }
                }
            }
            assert!(matches!(h.get(root).children, Children::Space(_)));
            let after = radiance_at(&h, &points);
            for (p, (x, y)) in points.iter().zip(before.iter().zip(&after)) {
                for ch in 0..3 {
                    assert!(
                        (x[ch] - y[ch]).abs() < 1e-12,
                        "order {order} at {p:?}: {x:?} then {y:?}"
                    );
                }
            }
            // Every reachable element has the parent that reaches it.
            for id in h.post_order() {
                let el = h.get(id);
                let kids: Vec<ElemId> = match el.children {
                    Children::Space(ids) => ids.to_vec(),
                    Children::Time(ids) => ids.to_vec(),
                    Children::None => Vec::new(),
                };
                for c in kids {
                    assert_eq!(h.get(c).parent, id);
                }
            }
            // b0's four new leaves, b1's four, a1's three and its third quarter's two halves.
            assert_eq!(h.leaf_count(), 4 + 4 + 3 + 2);
        }
    }
}
