//! Putting a space split above a time split during refinement ([`Hierarchy::space_over_time`],
//! notes/time-resolution.md): an emitter halved in time before it was split in space is
//! rotated when a link needs it in parts, and the links at the elements the rotation replaced
//! move to their replacements.

use super::*;

impl Solver<'_> {
    /// An emitter split in time before space that a link needs to see in parts: its space
    /// split is put above its time split ([`Hierarchy::space_over_time`]) when surface links
    /// deliver time detail and its quarters are over the area floor. Returns its new space
    /// children; the elements it replaced are recorded in `replaced` and their links move in
    /// [`Self::move_replaced`].
    pub(super) fn space_over_time(&mut self, e: ElemId) -> Option<[ElemId; 4]> {
        if !self.time_detail() || self.h.get(e).area / 4.0 < self.min_area {
            return None;
        }
        let patch = self.h.get(e).patch;
        let tr = &self.tr;
        let replaced = self
            .h
            .space_over_time(e, |r, iv| tr.region_area(patch, r, iv));
        if replaced.is_empty() {
            return None;
        }
        self.stats.space_over_time += 1;
        self.replaced.extend(replaced);
        match self.h.get(e).children {
            Children::Space(ids) => Some(ids),
            _ => None,
        }
    }

    /// Whether link end `e` (a receiver, or an element source) was replaced in this pass.
    pub(super) fn is_replaced(&self, e: ElemId) -> bool {
        !is_cluster(e) && self.replaced.contains_key(&e)
    }

    /// Whether either end of the link (receiver `k`, source `src`) was replaced in this pass.
    pub(super) fn touches_replaced(&self, k: ElemId, src: Source) -> bool {
        self.is_replaced(k) || matches!(src, Source::Element(e) if self.is_replaced(e))
    }

    /// The links at elements replaced by [`Self::space_over_time`] in this pass, at their
    /// replacements (a link between two replaced elements goes to every pair); links at no
    /// replaced element are returned as they are. Replacements may have been replaced in turn.
    pub(super) fn move_replaced(&self, links: Vec<Link>) -> Vec<Link> {
        if self.replaced.is_empty() {
            return links;
        }
        let live = |id: ElemId| -> Vec<ElemId> {
            let mut out = Vec::new();
            let mut stack = vec![id];
            while let Some(x) = stack.pop() {
                match self.replaced.get(&x) {
                    Some(r) if !is_cluster(x) => stack.extend(r.iter().rev()),
                    _ => out.push(x),
                }
            }
            out
        };
        let mut out = Vec::with_capacity(links.len());
        for l in links {
            if !self.touches_replaced(l.receiver, l.source) {
                out.push(l);
                continue;
            }
            let receivers = live(l.receiver);
            let sources: Vec<Source> = match l.source {
                Source::Element(e) if self.is_replaced(e) => {
                    live(e).into_iter().map(Source::Element).collect()
                }
                s => vec![s],
            };
            for &r in &receivers {
                for &s in &sources {
                    out.push(Link {
                        interval: l.interval,
                        ..Link::new(r, s)
                    });
                }
            }
        }
        out
    }

    /// After a refinement loop: every link (kept, `dead` false, or fresh) at an element
    /// replaced in this pass moves to the replacements ([`Self::move_replaced`]); kept ones are
    /// marked dead and renewed. Returns the fresh links; the record of replacements is cleared.
    pub(super) fn move_links_of_replaced(
        &mut self,
        dead: &mut [bool],
        mut fresh: Vec<Link>,
    ) -> Vec<Link> {
        if self.replaced.is_empty() {
            return fresh;
        }
        let mut moved = Vec::new();
        for (i, l) in self.links.iter().enumerate() {
            if !dead[i] && self.touches_replaced(l.receiver, l.source) {
                dead[i] = true;
                moved.push(l.renewed(l.receiver));
            }
        }
        fresh.extend(moved);
        let fresh = self.move_replaced(fresh);
        self.replaced.clear();
        fresh
    }
}
