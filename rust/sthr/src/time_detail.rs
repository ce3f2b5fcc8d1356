//! Time detail delivered by surface links (seed §3.2, §3.6; notes/time-resolution.md).
//!
//! A link k ← l gathers I_kl·B_l over the receiver's interval T_k, with B_l the emitter's own
//! L coefficients over T_l. Both ends may be refined in time below the link: the emitter's
//! radiance has detail inside T_k that its coefficients over T_l (or their restriction to
//! T_k) average out, and the receiver's time children could hold it. Pushed down with the
//! two-scale matrices, the link's value gives every time child of k the same whole-interval
//! polynomial: for the box basis the time mean. Light whose power ramps then reaches the
//! surfaces it lights directly at each frame (light links are refined in time), but the light
//! it reflects on reaches the rest of the scene at its time mean.
//!
//! So each surface link also deposits, at every time leaf n of its receiver (the nodes reached
//! from k through time splits only), the detail of its emitter over n's interval:
//!
//! ΔI_n = ḡ · (E_l(T_n) − R_{T_n}(B_l)),
//!
//! where ḡ = I_kl[0][0] is the link's mean factor, E_l(T) the emitter's radiance over T from the
//! finest levels of its subtree (projected on the basis over T), and R_T(B_l) the restriction of
//! the emitter's own coefficients to T (what the link's value, pushed down, already holds).
//! With a time-constant kernel the receiver's leaf n then holds exactly ḡ·E_l(T_n): the
//! emitter's time detail at the resolution of the receiver's time leaves. No link is added.

use crate::basis::{Coeffs, Interval, MAX_ORDER};
use crate::hierarchy::{Children, ElemId, Hierarchy, Rgb, ZERO};

/// Space levels the emitter's subtree is read down to in search of time detail (each level
/// averages four children); below, an element's own coefficients are restricted.
pub const SPACE_DEPTH: u32 = 2;

/// The restriction of coefficients `c` over `from` to `to` ⊆ `from`: the two-scale push along
/// the path between them (exact: the same polynomial on the smaller interval).
#[must_use]
pub fn restrict(h: &Hierarchy, c: &Coeffs, from: Interval, to: Interval) -> Coeffs {
    let mut out = *c;
    for level in from.level..to.level {
        let which = ((to.index >> (to.level - level - 1)) & 1) as usize;
        out = h.two_scale.push(which, &out);
    }
    out
}

/// E_l(T): the radiance of element `l`'s subtree over `iv` ⊆ T_l, projected on the basis over
/// `iv` (module docs). Time children are followed towards `iv`; space children, down to
/// [`SPACE_DEPTH`] levels, are averaged by area; an element whose interval is `iv` gives its
/// own coefficients (the exact projection of everything below it), and one that is longer and
/// not split in time its coefficients restricted to `iv`.
#[must_use]
pub fn emitter_over(h: &Hierarchy, l: ElemId, iv: Interval) -> Rgb {
    over(h, l, iv, SPACE_DEPTH)
}

fn over(h: &Hierarchy, l: ElemId, iv: Interval, depth: u32) -> Rgb {
    let el = h.get(l);
    if el.interval == iv {
        return el.b;
    }
    match el.children {
        Children::Time(ids) => {
            let c = if iv.within(h.get(ids[0]).interval) {
                ids[0]
            } else {
                ids[1]
            };
            over(h, c, iv, depth)
        }
        Children::Space(ids) if depth > 0 => {
            let mut out = ZERO;
            let mut area = 0.0;
            for c in ids {
                let a = h.get(c).area;
                let v = over(h, c, iv, depth - 1);
                for ch in 0..3 {
                    for i in 0..h.order {
                        out[ch][i] += a * v[ch][i];
                    }
                }
                area += a;
            }
            let inv = if area > 0.0 { 1.0 / area } else { 0.0 };
            for row in &mut out {
                for v in row.iter_mut().take(h.order) {
                    *v *= inv;
                }
            }
            out
        }
        _ => {
            let mut out = ZERO;
            for ch in 0..3 {
                out[ch] = restrict(h, &el.b[ch], el.interval, iv);
            }
            out
        }
    }
}

/// The time leaves of receiver `k`: the nodes of its subtree that partition it in space and
/// time as finely as its time splits go. Time children are followed always; space children
/// only where a node below them is split in time (else the node itself is a leaf: its space
/// children, over its own interval, would all get the same deposit through the push). Each
/// time is covered by leaves whose areas sum to k's.
#[must_use]
pub fn time_leaves(h: &Hierarchy, k: ElemId) -> Vec<ElemId> {
    let mut out = Vec::new();
    collect(h, k, &mut out);
    out
}

/// Appends the time leaves of `n` to `out`; returns whether `n`'s subtree is split in time.
fn collect(h: &Hierarchy, n: ElemId, out: &mut Vec<ElemId>) -> bool {
    match h.get(n).children {
        Children::Time(ids) => {
            collect(h, ids[0], out);
            collect(h, ids[1], out);
            true
        }
        Children::Space(ids) => {
            let start = out.len();
            let mut split = false;
            for c in ids {
                split |= collect(h, c, out);
            }
            if !split {
                out.truncate(start);
                out.push(n);
            }
            split
        }
        Children::None => {
            out.push(n);
            false
        }
    }
}

/// Whether link k ← l can carry time detail (module docs): the emitter is longer than the
/// receiver, or the receiver's subtree is split in time. Links between elements over one
/// interval and not split in time below the receiver carry none.
#[must_use]
pub fn has_detail(h: &Hierarchy, k: ElemId, l: ElemId) -> bool {
    let (ek, el) = (h.get(k), h.get(l));
    el.interval != ek.interval || splits_in_time(h, k)
}

/// Whether `n` or any node below it is split in time.
fn splits_in_time(h: &Hierarchy, n: ElemId) -> bool {
    match h.get(n).children {
        Children::Time(_) => true,
        Children::Space(ids) => ids.iter().any(|&c| splits_in_time(h, c)),
        Children::None => false,
    }
}

/// The deposit coefficients ḡ·(E_l(T) − R_T(B_l)) of a link from `l` with mean factor `g`
/// over a leaf interval `iv` within the emitter's (module docs).
fn deposit_over(h: &Hierarchy, l: ElemId, g: f64, iv: Interval) -> Rgb {
    let el = h.get(l);
    let e = emitter_over(h, l, iv);
    let mut d = ZERO;
    for ch in 0..3 {
        let r = restrict(h, &el.b[ch], el.interval, iv);
        for i in 0..h.order {
            d[ch][i] = g * (e[ch][i] - r[i]);
        }
    }
    d
}

/// The detail deposits ΔI_n = ḡ·(E_l(T_n) − R_{T_n}(B_l)) of link k ← l with mean factor `g` on
/// each time leaf n of k (module docs), in [`time_leaves`] order. Empty unless the emitter's
/// interval contains the receiver's.
#[must_use]
pub fn deposits(h: &Hierarchy, k: ElemId, l: ElemId, g: f64) -> Vec<(ElemId, Rgb)> {
    let (tk, tl) = (h.get(k).interval, h.get(l).interval);
    if !tk.within(tl) || g == 0.0 {
        return Vec::new();
    }
    time_leaves(h, k)
        .into_iter()
        .map(|n| (n, deposit_over(h, l, g, h.get(n).interval)))
        .collect()
}

/// The detail link k ← l (mean factor `g`) put on a leaf of k over `leaf` (an interval within
/// the receiver's), evaluated at t (per channel, before ρ): for the final
/// gather at a point, whose hierarchy leaf's interval is `leaf`.
#[must_use]
pub fn deposit_at(
    h: &Hierarchy,
    k: ElemId,
    l: ElemId,
    g: f64,
    t: f64,
    duration: f64,
    leaf: Interval,
) -> [f64; 3] {
    if g == 0.0 || !h.get(k).interval.within(h.get(l).interval) {
        return [0.0; 3];
    }
    let d = deposit_over(h, l, g, leaf);
    let (a, b) = leaf.bounds(duration);
    let s = if b > a { (t - a) / (b - a) } else { 0.5 };
    let mut out = [0.0; 3];
    for ch in 0..3 {
        let mut c: Coeffs = [0.0; MAX_ORDER];
        c[..h.order].copy_from_slice(&d[ch][..h.order]);
        out[ch] = crate::basis::eval(&c, h.order, s);
    }
    out
}

/// What link k ← l (mean factor `g`) deposits at time t over the whole receiver: the
/// area-weighted mean of its deposits on the time leaves of k that hold t (for the oracle's
/// prediction of what the link delivers; `leaves` from [`time_leaves`]).
#[must_use]
pub fn deposit_mean_at(
    h: &Hierarchy,
    k: ElemId,
    l: ElemId,
    g: f64,
    t: f64,
    duration: f64,
    leaves: &[ElemId],
) -> [f64; 3] {
    let (tk, tl) = (h.get(k).interval, h.get(l).interval);
    if !tk.within(tl) || g == 0.0 {
        return [0.0; 3];
    }
    let mut out = [0.0; 3];
    let mut area = 0.0;
    for &n in leaves {
        let el = h.get(n);
        let (a, b) = el.interval.bounds(duration);
        if t < a || t > b {
            continue;
        }
        let v = deposit_at(h, k, l, g, t, duration, el.interval);
        for ch in 0..3 {
            out[ch] += el.area * v[ch];
        }
        area += el.area;
    }
    if area > 0.0 {
        out.map(|v| v / area)
    } else {
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Region;

    /// An emitter split twice in time with a ramp in its leaves: over each leaf interval,
    /// `emitter_over` gives the leaf's own coefficients, over the root the pull; the deposits
    /// on a receiver split the same way add exactly the difference to the root's restriction.
    #[test]
    fn deposits_deliver_the_emitter_leaves() {
        for order in 1..=3 {
            let mut h = Hierarchy::new(order);
            let r = Region::whole(4);
            let l = h.add_root(0, r, 1.0, ZERO);
            let k = h.add_root(1, r, 1.0, ZERO);
            let [l0, l1] = h.split_time(l, |_| ZERO);
            let [k0, k1] = h.split_time(k, |_| ZERO);
            // Leaves of l: constant 1 on the first half, 3 on the second (plus a slope).
            h.elements[l0 as usize].b = [[1.0, 0.1, 0.0]; 3];
            h.elements[l1 as usize].b = [[3.0, -0.2, 0.0]; 3];
            let mut pulled = ZERO;
            for ch in 0..3 {
                pulled[ch] = h.two_scale.pull(
                    &h.elements[l0 as usize].b[ch],
                    &h.elements[l1 as usize].b[ch],
                );
            }
            h.elements[l as usize].b = pulled;
            assert_eq!(emitter_over(&h, l, h.get(l0).interval), h.get(l0).b);
            let g = 0.25;
            let d = deposits(&h, k, l, g);
            assert_eq!(d.len(), 2);
            assert_eq!((d[0].0, d[1].0), (k0, k1));
            for (leaf, (n, dn)) in [l0, l1].iter().zip(&d) {
                let iv = h.get(*n).interval;
                for i in 0..order {
                    // Pushed value g·R(B_l) plus the deposit = g · the emitter's leaf.
                    let pushed = g * restrict(&h, &h.get(l).b[0], Interval::ROOT, iv)[i];
                    let want = g * h.get(*leaf).b[0][i];
                    assert!(
                        (pushed + dn[0][i] - want).abs() < 1e-12,
                        "order {order} i {i}"
                    );
                }
            }
            // Nothing to add between ends over one interval, not split in time.
            assert!(!has_detail(&h, l0, k0));
        }
    }
}
