//! The arena of space-time elements (seed §3.2): a patch region times a dyadic interval, with L
//! time coefficients per colour channel of radiance B, gathered irradiance I and emission Lₑ.
//!
//! Every input face is the root of one tree over the whole animation. An element is split at most
//! once, either in space (four children over the same interval: push copies, pull is the
//! area-weighted mean) or in time (two children over the halves: push I′ = PᵀI, I″ = QᵀI; pull
//! B = (PB′ + QB″)/2). Whatever splits it first, later refinements reuse those children.

use crate::basis::{Coeffs, Interval, TwoScale, MAX_ORDER};
use crate::geometry::Region;

/// Index of an element in the arena.
pub type ElemId = u32;

/// Coefficients of the three colour channels.
pub type Rgb = [Coeffs; 3];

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

    /// Number of leaves.
    #[must_use]
    pub fn leaf_count(&self) -> usize {
        self.elements
            .iter()
            .filter(|e| e.children == Children::None)
            .count()
    }
}
