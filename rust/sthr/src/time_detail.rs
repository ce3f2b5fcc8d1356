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

/// Dyadic levels of time a profile resolves below its element's interval: 2⁵ = 32 pieces
/// (finer detail further down is pulled to that resolution; the element's descendants keep
/// their own profiles).
pub const PROFILE_DEPTH: u8 = 5;

/// Each element's radiance over its interval as its subtree holds it, to any depth in space:
/// 2^d polynomial pieces on the dyadic partition of T_e, the area mean over its space
/// descendants and the concatenation over its time children (theory §3: the two-scale pull of
/// the pieces gives the element's own coefficients back). Built bottom-up after a push-pull
/// ([`Profiles::build`]); an element without one (no time split below it, or created since)
/// is its own coefficients.
///
/// (Read to a fixed depth of two space levels instead, an emitter split in space before it is
/// split in time looked constant in time, and what it lights followed a ramp only at the
/// resolution of its first time splits: `examples/time_ramps.rs`, docs/algorithm.md.)
#[derive(Debug, Clone, Default)]
pub struct Profiles {
    /// Per element id: (depth d, first piece in `pieces`), or `None`.
    index: Vec<Option<(u8, u32)>>,
    pieces: Vec<Rgb>,
}

impl Profiles {
    /// No profiles: every element reads as its own coefficients.
    #[must_use]
    pub fn none() -> Self {
        Self::default()
    }

    /// The profiles of every element of `h` whose subtree is split in time (children before
    /// their parents: [`Hierarchy::post_order`]).
    #[must_use]
    pub fn build(h: &Hierarchy) -> Self {
        let n = h.elements.len();
        let mut index: Vec<Option<(u8, u32)>> = vec![None; n];
        let mut pieces: Vec<Rgb> = Vec::new();
        for id in h.post_order() {
            let id = id as usize;
            let el = &h.elements[id];
            let made: Option<Vec<Rgb>> = match el.children {
                Children::None => None,
                Children::Time(ids) => {
                    let a = pieces_of(h, &index, &pieces, ids[0]);
                    let b = pieces_of(h, &index, &pieces, ids[1]);
                    let d = a.len().max(b.len());
                    let mut out = refine_to(h, a, d);
                    out.extend(refine_to(h, b, d));
                    Some(out)
                }
                Children::Space(ids) => {
                    if ids.iter().all(|&c| index[c as usize].is_none()) {
                        None
                    } else {
                        let kids: Vec<(f64, Vec<Rgb>)> = ids
                            .iter()
                            .map(|&c| (h.get(c).area, pieces_of(h, &index, &pieces, c)))
                            .collect();
                        let d = kids.iter().map(|(_, p)| p.len()).max().unwrap_or(1);
                        let area: f64 = kids.iter().map(|(a, _)| a).sum();
                        let inv = if area > 0.0 { 1.0 / area } else { 0.0 };
                        let mut out = vec![ZERO; d];
                        for (a, p) in kids {
                            for (o, v) in out.iter_mut().zip(refine_to(h, p, d)) {
                                for ch in 0..3 {
                                    for i in 0..h.order {
                                        o[ch][i] += a * inv * v[ch][i];
                                    }
                                }
                            }
                        }
                        Some(out)
                    }
                }
            };
            if let Some(mut p) = made {
                while p.len() > 1 << PROFILE_DEPTH {
                    p = coarsen(h, &p);
                }
                let depth = p.len().trailing_zeros() as u8;
                index[id] = Some((depth, pieces.len() as u32));
                pieces.extend(p);
            }
        }
        Self { index, pieces }
    }

    fn get(&self, e: ElemId) -> Option<(u8, &[Rgb])> {
        let (d, start) = (*self.index.get(e as usize)?)?;
        let start = start as usize;
        Some((d, &self.pieces[start..start + (1usize << d)]))
    }

    /// B_e(t), per channel: the piece of e's profile that holds t (t in T_e).
    #[must_use]
    pub fn value_at(&self, h: &Hierarchy, e: ElemId, t: f64, duration: f64) -> [f64; 3] {
        let el = h.get(e);
        let (a, b) = el.interval.bounds(duration);
        let s = if b > a {
            ((t - a) / (b - a)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let (c, s) = match self.get(e) {
            Some((_, p)) => {
                let n = p.len() as f64;
                let k = ((s * n).floor() as usize).min(p.len() - 1);
                (&p[k], s * n - k as f64)
            }
            None => (&el.b, s),
        };
        let mut out = [0.0; 3];
        for ch in 0..3 {
            out[ch] = crate::basis::eval(&c[ch], h.order, s);
        }
        out
    }

    /// E_e(T): e's radiance over `iv` ⊆ T_e projected on the basis over `iv`: its profile's
    /// pieces inside `iv` pulled together, or the piece holding `iv` restricted to it.
    #[must_use]
    pub fn over(&self, h: &Hierarchy, e: ElemId, iv: Interval) -> Rgb {
        let el = h.get(e);
        let (own, depth, pieces): (Interval, u8, &[Rgb]) = match self.get(e) {
            Some((d, p)) => (el.interval, d, p),
            None => (el.interval, 0, std::slice::from_ref(&el.b)),
        };
        let j = iv.level - own.level;
        let rel = iv.index - (own.index << j);
        if j <= depth {
            // Pulled pairwise in place on the stack (called per link and time leaf in every
            // gather): the same pulls, in the same order, as `coarsen`.
            let span = 1usize << (depth - j);
            let mut run = [ZERO; 1 << PROFILE_DEPTH];
            run[..span].copy_from_slice(&pieces[rel as usize * span..(rel as usize + 1) * span]);
            let mut n = span;
            while n > 1 {
                for m in 0..n / 2 {
                    for ch in 0..3 {
                        run[m][ch] = h.two_scale.pull(&run[2 * m][ch], &run[2 * m + 1][ch]);
                    }
                }
                n /= 2;
            }
            run[0]
        } else {
            let k = (rel >> (j - depth)) as usize;
            let piece_iv = Interval {
                level: own.level + depth,
                index: (own.index << depth) + k as u32,
            };
            let mut out = ZERO;
            for ch in 0..3 {
                out[ch] = restrict(h, &pieces[k][ch], piece_iv, iv);
            }
            out
        }
    }
}

/// The pieces of element `c` (its profile, or its own coefficients as one piece).
fn pieces_of(h: &Hierarchy, index: &[Option<(u8, u32)>], pieces: &[Rgb], c: ElemId) -> Vec<Rgb> {
    match index[c as usize] {
        Some((d, start)) => pieces[start as usize..start as usize + (1usize << d)].to_vec(),
        None => vec![h.get(c).b],
    }
}

/// Pieces refined to `n` (a power of two ≥ their count) by the two-scale push: the same
/// polynomial on each half.
fn refine_to(h: &Hierarchy, mut p: Vec<Rgb>, n: usize) -> Vec<Rgb> {
    while p.len() < n {
        let mut out = Vec::with_capacity(2 * p.len());
        for c in &p {
            let mut a = ZERO;
            let mut b = ZERO;
            for ch in 0..3 {
                a[ch] = h.two_scale.push(0, &c[ch]);
                b[ch] = h.two_scale.push(1, &c[ch]);
            }
            out.push(a);
            out.push(b);
        }
        p = out;
    }
    p
}

/// Neighbouring pieces pulled in pairs (half as many, twice as long).
fn coarsen(h: &Hierarchy, p: &[Rgb]) -> Vec<Rgb> {
    p.chunks(2)
        .map(|w| {
            let mut out = ZERO;
            for ch in 0..3 {
                out[ch] = h.two_scale.pull(&w[0][ch], &w[1][ch]);
            }
            out
        })
        .collect()
}

/// E_l(T): the radiance of element `l`'s subtree over `iv` ⊆ T_l, projected on the basis over
/// `iv`, from its profile ([`Profiles::over`]).
#[must_use]
pub fn emitter_over(h: &Hierarchy, p: &Profiles, l: ElemId, iv: Interval) -> Rgb {
    p.over(h, l, iv)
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
fn deposit_over(h: &Hierarchy, p: &Profiles, l: ElemId, g: f64, iv: Interval) -> Rgb {
    let el = h.get(l);
    let e = emitter_over(h, p, l, iv);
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
pub fn deposits(h: &Hierarchy, p: &Profiles, k: ElemId, l: ElemId, g: f64) -> Vec<(ElemId, Rgb)> {
    let (tk, tl) = (h.get(k).interval, h.get(l).interval);
    if !tk.within(tl) || g == 0.0 {
        return Vec::new();
    }
    time_leaves(h, k)
        .into_iter()
        .map(|n| (n, deposit_over(h, p, l, g, h.get(n).interval)))
        .collect()
}

/// The detail link k ← l (mean factor `g`) put on a leaf of k over `leaf` (an interval within
/// the receiver's), evaluated at t (per channel, before ρ): for the final
/// gather at a point, whose hierarchy leaf's interval is `leaf`.
#[must_use]
#[allow(clippy::too_many_arguments)]
pub fn deposit_at(
    h: &Hierarchy,
    p: &Profiles,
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
    let d = deposit_over(h, p, l, g, leaf);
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
#[allow(clippy::too_many_arguments)]
pub fn deposit_mean_at(
    h: &Hierarchy,
    p: &Profiles,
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
        let v = deposit_at(h, p, k, l, g, t, duration, el.interval);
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

    /// A face split three times in space with one time split at the bottom (a ramp that
    /// only one small corner element follows): the root's profile holds that time detail, as
    /// the area mean of its leaves, while its own coefficients are one polynomial over the
    /// whole interval. Pulled back together, the profile gives the root's own coefficients
    /// (the push-pull's mean) to rounding.
    #[test]
    fn profiles_hold_time_detail_below_space_splits() {
        for order in 1..=3 {
            let mut h = Hierarchy::new(order);
            let root = h.add_root(0, Region::whole(4), 1.0, ZERO);
            let mut corner = root;
            for _ in 0..3 {
                let kids = h.split_space(corner, |_| 0.0);
                let a = h.get(corner).area / 4.0;
                for c in kids {
                    h.elements[c as usize].area = a;
                }
                corner = kids[0];
            }
            let [c0, c1] = h.split_time(corner, |_| ZERO);
            h.elements[c0 as usize].b = [[64.0, 0.0, 0.0]; 3];
            h.elements[c1 as usize].b = [[0.0, 0.0, 0.0]; 3];
            // Pull every node's mean, as the push-pull does: time by the two-scale pull,
            // space by the area mean.
            for id in (0..h.elements.len()).rev() {
                let el = h.elements[id].clone();
                let b = match el.children {
                    Children::Time(ids) => {
                        let mut b = ZERO;
                        for ch in 0..3 {
                            b[ch] = h.two_scale.pull(&h.get(ids[0]).b[ch], &h.get(ids[1]).b[ch]);
                        }
                        b
                    }
                    Children::Space(ids) => {
                        let mut b = ZERO;
                        for c in ids {
                            let w = h.get(c).area / el.area;
                            for ch in 0..3 {
                                for i in 0..order {
                                    b[ch][i] += w * h.get(c).b[ch][i];
                                }
                            }
                        }
                        b
                    }
                    Children::None => el.b,
                };
                h.elements[id].b = b;
            }
            let p = Profiles::build(&h);
            // The corner is 1/64 of the root: 64 over the first half is 1 on the root's mean
            // over that half, 0 over the second.
            let halves = Interval::ROOT.children();
            assert!(
                (p.over(&h, root, halves[0])[0][0] - 1.0).abs() < 1e-12,
                "L={order}"
            );
            assert!(p.over(&h, root, halves[1])[0][0].abs() < 1e-12, "L={order}");
            assert!((p.value_at(&h, root, 0.25, 1.0)[0] - 1.0).abs() < 1e-12);
            assert!(p.value_at(&h, root, 0.75, 1.0)[0].abs() < 1e-12);
            let whole = p.over(&h, root, Interval::ROOT);
            for i in 0..order {
                assert!(
                    (whole[0][i] - h.get(root).b[0][i]).abs() < 1e-12,
                    "L={order} i={i}"
                );
            }
            // Without the time split nothing needs a profile.
            assert!(Profiles::build(&Hierarchy::new(order)).get(0).is_none());
        }
    }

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
            let p = Profiles::build(&h);
            assert_eq!(emitter_over(&h, &p, l, h.get(l0).interval), h.get(l0).b);
            let g = 0.25;
            let d = deposits(&h, &p, k, l, g);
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
