//! The final gather (seed §4: output at points): radiance at a point of a face with every link
//! of its leaf, its ancestors and the clusters holding it re-read at the point, and the batch
//! sampling built on it.

use super::{Part, Solution, Source};
use crate::basis::MAX_ORDER;
use crate::hierarchy::{ElemId, Rgb};
use rayon::prelude::*;

/// Entries of [`Part::leaf_shapes`] kept at most (≈ 330 bytes each).
const SHAPE_CACHE: usize = 100_000;

/// A leaf's shape over its interval: its quarters' centre values (`Region::split4`) at the
/// interval's L Gauss–Legendre time nodes (L the time basis' order), or at its frames where it
/// holds at most L, read at t by Lagrange interpolation through them. That is the time
/// resolution the solve gives the leaf's own radiance, degree L − 1 over its interval (seed
/// §3.1), for what is a correction of that radiance inside the leaf; reading each frame's shape
/// from its own gathers would cost one set of four gathers per frame and leaf.
#[derive(Debug, Clone, Copy)]
pub struct ShapeNodes {
    times: [f64; MAX_ORDER],
    g: [[[f64; 3]; 4]; MAX_ORDER],
    n: usize,
}

impl ShapeNodes {
    /// The time nodes of a leaf's interval `iv`: the output's frames in it where there are at
    /// most L of them (the shape is then exact at each; a one-frame leaf, a frozen clock), else
    /// the L Gauss nodes.
    fn times(tr: &crate::transport::Transport, iv: crate::basis::Interval) -> Vec<f64> {
        let frames = tr.clock.frame_times(iv);
        if !frames.is_empty() && frames.len() <= tr.order {
            return frames;
        }
        let rule = crate::quadrature::gauss_legendre(tr.order);
        tr.clock
            .nodes_in(iv, &rule, 1)
            .into_iter()
            .map(|(t, _)| t)
            .collect()
    }

    /// The quarters' values at t: Σ_i g_i Π_{j≠i} (t − t_j) / (t_i − t_j).
    fn at(&self, t: f64) -> [[f64; 3]; 4] {
        let mut out = [[0.0; 3]; 4];
        for i in 0..self.n {
            let w: f64 = (0..self.n)
                .filter(|&j| j != i)
                .map(|j| (t - self.times[j]) / (self.times[i] - self.times[j]))
                .product();
            for (o, g) in out.iter_mut().zip(&self.g[i]) {
                for ch in 0..3 {
                    o[ch] += w * g[ch];
                }
            }
        }
        out
    }
}

/// A link kept for the final gather: its receiver, its source and the value it gathered over
/// the receiver (time coefficients per channel, I_kl·B_l or a light's vector).
#[derive(Debug, Clone)]
pub struct GatherLink {
    /// Receiver element.
    pub receiver: crate::hierarchy::ElemId,
    /// Emitter element or light.
    pub source: Source,
    /// Gathered value over the receiver.
    pub value: Rgb,
    /// An element link's mean factor ḡ = I_kl[0][0], for its time-detail deposit
    /// (`crate::time_detail`); 0 for a light.
    pub g: f64,
    /// The part of the animation the link covers (a cluster link's, after time splits; the
    /// receiver's own interval otherwise): it carries nothing outside.
    pub interval: crate::basis::Interval,
    /// The link's kernel does not change over its interval (static ends and occluders): a
    /// cluster emitter's member weights at a point are the same at every time.
    pub constant: bool,
}

/// A face's share of a link with a cluster receiver (immediate push, seed §3.5): the member
/// gathers `share` × the link's value.
#[derive(Debug, Clone, Copy)]
pub struct MemberLink {
    /// The member: a face's root element.
    pub member: crate::hierarchy::ElemId,
    /// Index of the link in [`Part::gather_links`].
    pub link: u32,
    /// The member's share u_i.
    pub share: f32,
}

/// What [`gathered_on`] gathers for.
#[derive(Clone, Copy)]
enum Mode<'a> {
    /// A point of the output: leaf emitters are read with their shapes where [`Part::shapes`].
    Output,
    /// A point inside a leaf emitter, for its shape ([`ShapeNodes`]): read at each time with
    /// the given snapshot of the scene at that time, every emitter as its mean.
    Shape(&'a [&'a dyn crate::visibility::VisibilityAt]),
}

/// A snapshot of the scene at each time, for every object.
fn snapshots_at<'a>(
    tr: &'a crate::transport::Transport,
    times: &[f64],
) -> Vec<Box<dyn crate::visibility::VisibilityAt + 'a>> {
    times
        .iter()
        .map(|&t| crate::visibility::Visibility::at(&tr.visibility, t))
        .collect()
}

/// Final gather on one patch at face parameters `uv` and times `times` (see
/// [`Solution::gathered_at`]). Each value is the same whatever the other times are: a link
/// whose kernel is constant is read with one set of member weights, taken at the middle of its
/// interval, at every time.
fn gathered_on(
    part: &Part,
    patch: u32,
    uv: [f64; 2],
    times: &[f64],
    values: Option<&[&[[f64; 3]]]>,
    mode: Mode<'_>,
) -> Vec<[f64; 3]> {
    let (h, tr) = (&part.hierarchy, &part.transport);
    // A leaf emitter's shape at t: its own gather, without shapes, at its quarters' centres
    // and its interval's time nodes, read at t between them (`ShapeNodes`). Cached per leaf
    // (bounded: cleared past SHAPE_CACHE entries, which changes no value).
    let shape_of = |leaf: ElemId, t: f64| -> Option<[[f64; 3]; 4]> {
        if let Some(v) = part.leaf_shapes.lock().ok()?.get(&leaf) {
            return Some(v.at(t));
        }
        let el = h.get(leaf);
        let nodes = ShapeNodes::times(tr, el.interval);
        let owned = snapshots_at(tr, &nodes);
        let snaps: Vec<_> = owned.iter().map(|s| &**s).collect();
        let mut shape = ShapeNodes {
            times: [0.0; MAX_ORDER],
            g: [[[0.0; 3]; 4]; MAX_ORDER],
            n: nodes.len(),
        };
        shape.times[..nodes.len()].copy_from_slice(&nodes);
        // At each quarter's centre; a triangle's shape uses its three corner quarters only.
        let used = if el.region.is_tri() { 3 } else { 4 };
        for (j, q) in el.region.split4().iter().enumerate().take(used) {
            let g = gathered_on(
                part,
                el.patch,
                q.centre(),
                &nodes,
                None,
                Mode::Shape(&snaps),
            );
            for (node, v) in shape.g.iter_mut().zip(g) {
                node[j] = v;
            }
        }
        let mut cache = part.leaf_shapes.lock().ok()?;
        if cache.len() >= SHAPE_CACHE {
            cache.clear();
        }
        cache.insert(leaf, shape);
        Some(shape.at(t))
    };
    let shape: Option<&crate::transport::LeafShape<'_>> = match mode {
        Mode::Output if part.shapes => Some(&shape_of),
        _ => None,
    };
    let rho = tr.patches[patch as usize].rho;
    let tol = part.gather_eps;
    let rho_max = rho.iter().copied().fold(0.0, f64::max);
    let inside = |iv, t: f64| {
        let (a, z) = tr.clock.bounds(iv);
        tr.clock.fixed.is_some() || (a..=z).contains(&t)
    };
    // What a link's emitter sends to x at t (cluster emitters through their members).
    let point_of = |g: &GatherLink, x, n, t, vis: &dyn crate::visibility::VisibilityAt| match g
        .source
    {
        Source::Element(e) if crate::cluster::is_cluster(e) => {
            if !inside(g.interval, t) {
                return [0.0; 3];
            }
            let members = &part.clusters.get(e).members;
            let w = crate::cluster::control::member_weights(tr, h, members, x, n, patch, t, &[vis])
                .pop()
                .unwrap_or_default();
            crate::cluster::control::members_send(tr, h, members, &w, t)
        }
        Source::Element(e) => {
            if inside(h.get(e).interval, t) && inside(g.interval, t) {
                tr.point_from_subtree(h, patch, x, n, e, t, vis, tol, rho_max, shape)
            } else {
                [0.0; 3]
            }
        }
        Source::Light(li) => tr.point_from_light(li as usize, patch, x, n, t, vis),
    };
    let at = |t: f64| {
        let placed = tr.place(patch, t);
        (placed.point(uv), placed.normal)
    };
    let mut out = Vec::with_capacity(times.len());
    // The scene at each time: an output gather's own snapshots, a shape's its caller's.
    let owned = match mode {
        Mode::Output => snapshots_at(tr, times),
        Mode::Shape(_) => Vec::new(),
    };
    let vis_of = |i: usize| -> &dyn crate::visibility::VisibilityAt {
        match mode {
            Mode::Shape(v) => v[i],
            Mode::Output => &*owned[i],
        }
    };
    let places: Vec<(glam::DVec3, glam::DVec3)> = times.iter().map(|&t| at(t)).collect();
    // Whether the gathered point and every member of cluster e stay where they are.
    let still = |e: u32| {
        tr.patch_static(patch)
            && part
                .clusters
                .get(e)
                .members
                .iter()
                .all(|&m| tr.patch_static(h.get(m).patch))
    };
    // A cluster link of the leaf or its ancestors whose ends never move: its member weights at
    // every time it is read, found at its first (`member_weights`), by link.
    // (None: an end moves; found once per link, not at every time.)
    type Still = Option<(Vec<usize>, Vec<Vec<f64>>)>;
    let mut still_weights: std::collections::HashMap<usize, Still> =
        std::collections::HashMap::new();
    for (i, (&t, &(x, n))) in times.iter().zip(&places).enumerate() {
        let leaf = h.leaf_at(h.roots[patch as usize], uv, t, tr.clock.duration);
        let mut b = tr.eval(h, leaf, t);
        let vis = vis_of(i);
        let mut id = leaf;
        loop {
            let s = tr.clock.s(h.get(id).interval, t);
            let lo = part.gather_links.partition_point(|g| g.receiver < id);
            for (k, g) in part.gather_links[lo..]
                .iter()
                .take_while(|g| g.receiver == id)
                .enumerate()
            {
                // What the link put in the leaf beyond its value pushed down: its time detail.
                let detail = match g.source {
                    Source::Element(e) if g.g != 0.0 => crate::time_detail::deposit_at(
                        h,
                        &part.profiles,
                        id,
                        e,
                        g.g,
                        t,
                        tr.clock.duration,
                        h.get(leaf).interval,
                    ),
                    _ => [0.0; 3],
                };
                let point = match g.source {
                    Source::Element(e)
                        if crate::cluster::is_cluster(e) && inside(g.interval, t) =>
                    {
                        let cached = still_weights.entry(lo + k).or_insert_with(|| {
                            if !still(e) {
                                return None;
                            }
                            // The times from this one on at which the link is read: inside
                            // its interval and its receiver's.
                            let riv = h.get(id).interval;
                            let idx: Vec<usize> = (i..times.len())
                                .filter(|&j| inside(g.interval, times[j]) && inside(riv, times[j]))
                                .collect();
                            let snaps: Vec<&dyn crate::visibility::VisibilityAt> =
                                idx.iter().map(|&j| vis_of(j)).collect();
                            let members = &part.clusters.get(e).members;
                            let ws = crate::cluster::control::member_weights(
                                tr, h, members, x, n, patch, t, &snaps,
                            );
                            Some((idx, ws))
                        });
                        let members = &part.clusters.get(e).members;
                        match cached {
                            Some((idx, ws)) => match idx.binary_search(&i) {
                                Ok(at) => crate::cluster::control::members_send(
                                    tr, h, members, &ws[at], t,
                                ),
                                Err(_) => point_of(g, x, n, t, vis),
                            },
                            None => point_of(g, x, n, t, vis),
                        }
                    }
                    _ => point_of(g, x, n, t, vis),
                };
                for ch in 0..3 {
                    let mean = crate::basis::eval(&g.value[ch], tr.order, s);
                    b[ch] += rho[ch] * (point[ch] - mean - detail[ch]);
                }
            }
            let parent = h.get(id).parent;
            if parent == u32::MAX {
                break;
            }
            id = parent;
        }
        out.push(b);
    }
    // The face's shares of links to the clusters holding it (on its root, over the whole
    // animation): u_i × the link's value replaced by what the emitter sends to x. The shares'
    // sum Σ u_i λ is subtracted once; the member weights of constant links over the whole
    // animation are summed per member and read with one radiance per member and time.
    let root = h.roots[patch as usize];
    let root_iv = h.get(root).interval;
    let lo = part.member_links.partition_point(|m| m.member < root);
    let mine = &part.member_links[lo..];
    let n_mine = mine.iter().take_while(|m| m.member == root).count();
    if n_mine == 0 {
        return out;
    }
    let mut shared = crate::hierarchy::ZERO;
    let mut weights: Vec<(ElemId, f64)> = Vec::new();
    let mut points = vec![[0.0f64; 3]; times.len()];
    for m in &mine[..n_mine] {
        let g = &part.gather_links[m.link as usize];
        let share = f64::from(m.share);
        for ch in 0..3 {
            for i in 0..tr.order {
                shared[ch][i] += share * g.value[ch][i];
            }
        }
        match g.source {
            Source::Element(e)
                if g.constant && crate::cluster::is_cluster(e) && g.interval == root_iv =>
            {
                let members = &part.clusters.get(e).members;
                // Read at the middle of the interval, or, for a shape, at its first time with
                // that time's snapshot: the kernel is the same.
                let owned;
                let (tm, vis) = match mode {
                    Mode::Shape(v) => (times[0], v[0]),
                    Mode::Output => {
                        let tm = tr.clock.mid(g.interval);
                        owned = crate::visibility::Visibility::at(&tr.visibility, tm);
                        (tm, &*owned)
                    }
                };
                let (x, n) = at(tm);
                let w = crate::cluster::control::member_weights(
                    tr,
                    h,
                    members,
                    x,
                    n,
                    patch,
                    tm,
                    &[vis],
                )
                .pop()
                .unwrap_or_default();
                weights.extend(
                    members
                        .iter()
                        .zip(w)
                        .filter(|(_, w)| *w > 0.0)
                        .map(|(&e, w)| (e, w)),
                );
            }
            Source::Element(e) if crate::cluster::is_cluster(e) && still(e) => {
                // A point and members that never move: the members' factors and which of them
                // get rays are found once for every time (bit-identical to a call per time).
                let members = &part.clusters.get(e).members;
                let idx: Vec<usize> = (0..times.len())
                    .filter(|&i| inside(g.interval, times[i]))
                    .collect();
                let Some(&first) = idx.first() else {
                    continue;
                };
                let snaps: Vec<&dyn crate::visibility::VisibilityAt> =
                    idx.iter().map(|&i| vis_of(i)).collect();
                let (x, n) = places[first];
                let ws = crate::cluster::control::member_weights(
                    tr,
                    h,
                    members,
                    x,
                    n,
                    patch,
                    times[first],
                    &snaps,
                );
                for (&i, w) in idx.iter().zip(&ws) {
                    let v = crate::cluster::control::members_send(tr, h, members, w, times[i]);
                    for ch in 0..3 {
                        points[i][ch] += v[ch];
                    }
                }
            }
            _ => {
                for (i, ((p, &t), &(x, n))) in points.iter_mut().zip(times).zip(&places).enumerate()
                {
                    let v = point_of(g, x, n, t, vis_of(i));
                    for ch in 0..3 {
                        p[ch] += v[ch];
                    }
                }
            }
        }
    }
    // Stable: a member's weights are summed in link order.
    weights.sort_by_key(|(e, _)| *e);
    let mut merged: Vec<(ElemId, f64)> = Vec::with_capacity(weights.len());
    for (e, w) in weights {
        match merged.last_mut() {
            Some((last, acc)) if *last == e => *acc += w,
            _ => merged.push((e, w)),
        }
    }
    for ((b, p), (i, &t)) in out.iter_mut().zip(&points).zip(times.iter().enumerate()) {
        let mut sent = *p;
        for &(e, w) in &merged {
            let v = match values {
                Some(vals) => vals[i][h.get(e).patch as usize],
                None => crate::cluster::control::subtree_mean_at(tr, h, e, t),
            };
            for ch in 0..3 {
                sent[ch] += v[ch] * w;
            }
        }
        let s = tr.clock.s(root_iv, t);
        for ch in 0..3 {
            let mean = crate::basis::eval(&shared[ch], tr.order, s);
            b[ch] += rho[ch] * (sent[ch] - mean);
        }
    }
    out
}

impl Solution {
    /// Each frame's radiance of every face's root element, by patch (what the final gather
    /// reads of a cluster's members): empty without a final gather.
    pub(super) fn root_values(&self) -> Vec<Vec<[f64; 3]>> {
        if !self.parts.iter().any(|p| p.final_gather) {
            return Vec::new();
        }
        (0..self.frames.count)
            .into_par_iter()
            .map(|frame| {
                let part = self.part_for(frame);
                let (h, tr) = (&part.hierarchy, &part.transport);
                let t = self.frames.time(frame);
                h.roots
                    .iter()
                    .map(|&r| crate::cluster::control::subtree_mean_at(tr, h, r, t))
                    .collect()
            })
            .collect()
    }

    /// Radiance at a point by final gather: the leaf's radiance with every link of the leaf and
    /// of its ancestors re-evaluated at the point x itself,
    ///
    /// B(x, t) = B_leaf(t) + ρ Σ_links [B_l(t) F(x → P_l, t) V − Σ_i λ_i Φ_i(t)]
    ///
    /// (for a light link, its gathered value at x with one shadow ray in place of
    /// B_l F V; for an emitter element with children, B_l F V is read through its subtree
    /// where its detail matters at x, `Settings::gather_tolerance` and
    /// [`Transport::point_from_subtree`]), where λ is what the link gathered over its
    /// receiver: the piecewise-constant
    /// element mean is replaced by the point value of the same links, so shadow and light edges
    /// inside a leaf are resolved where the output is sampled (seed §4 outputs at points; the
    /// classic final gather of a radiosity solution). A link with a cluster at either end is
    /// read at x through the emitter's members, Σ_j B_j(t) F(x → P_j) V
    /// ([`crate::cluster::control::member_weights`]), in place of the share of its value the
    /// face took. `None` unless the solve kept its links (`Settings::final_gather`).
    #[must_use]
    pub fn gathered_at(
        &self,
        object: usize,
        face: usize,
        uv: [f64; 2],
        frame: usize,
    ) -> Option<[f64; 3]> {
        self.gathered_frames(object, face, uv, &[frame])?.pop()
    }

    /// [`Self::gathered_at`] at several frames of one point, each value the same as the
    /// frame's own call (links with a constant kernel share their point weights).
    #[must_use]
    pub fn gathered_frames(
        &self,
        object: usize,
        face: usize,
        uv: [f64; 2],
        frames: &[usize],
    ) -> Option<Vec<[f64; 3]>> {
        let mut out = self.gathered_frames_with(object, face, uv, frames, None)?;
        self.show(object, face, uv, frames, &mut out);
        Some(out)
    }

    /// [`Self::gathered_frames`] with, optionally, each frame's root radiance per patch
    /// (`values[frame][patch]`, [`Self::root_values`]) read instead of evaluated.
    pub(super) fn gathered_frames_with(
        &self,
        object: usize,
        face: usize,
        uv: [f64; 2],
        frames: &[usize],
        values: Option<&[Vec<[f64; 3]>]>,
    ) -> Option<Vec<[f64; 3]>> {
        self.patch_of.get(object)?.get(face)?;
        let Some((patch, uv)) = self.locate(object, face, uv) else {
            return Some(vec![[0.0; 3]; frames.len()]);
        };
        let mut out = vec![[0.0; 3]; frames.len()];
        // Runs of frames solved by one part (all of them for a space-time solve).
        let mut i = 0;
        while i < frames.len() {
            if frames[i] >= self.frames.count {
                i += 1;
                continue;
            }
            let part = self.part_for(frames[i]);
            if !part.final_gather {
                return None;
            }
            let mut end = i + 1;
            while end < frames.len()
                && frames[end] < self.frames.count
                && std::ptr::eq(self.part_for(frames[end]), part)
            {
                end += 1;
            }
            let group: Vec<usize> = (i..end).collect();
            let times: Vec<f64> = group.iter().map(|&j| self.frames.time(frames[j])).collect();
            let vals: Option<Vec<&[[f64; 3]]>> =
                values.map(|v| group.iter().map(|&j| v[frames[j]].as_slice()).collect());
            let vals = vals.as_deref();
            let b = gathered_on(part, patch, uv, &times, vals, Mode::Output);
            for (&j, v) in group.iter().zip(b) {
                out[j] = v;
            }
            i = end;
        }
        Some(out)
    }

    /// Radiance at many (object, face, uv) points for every frame index in `frames`, frame
    /// major: by final gather ([`Self::gathered_at`]) where the solve kept its links, else the
    /// leaf values ([`Self::radiance_at`]). The points are evaluated in parallel on `threads`
    /// workers (0 = all cores); each value is the same as the point-by-point call's, so the
    /// output does not depend on the thread count.
    ///
    /// # Errors
    /// [`crate::Error::InvalidSettings`] when the worker pool cannot be built.
    pub fn sample(
        &self,
        points: &[(usize, usize, [f64; 2])],
        frames: &[usize],
        threads: usize,
    ) -> crate::Result<Vec<[f64; 3]>> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| crate::Error::InvalidSettings {
                name: "threads".into(),
                value: threads.to_string(),
                reason: e.to_string(),
            })?;
        let values = self.root_values();
        let values = (!values.is_empty()).then_some(values.as_slice());
        // Point by point over every frame (the final gather weighs a point's links with a
        // constant kernel once), then frame major.
        let per_point: Vec<Vec<[f64; 3]>> = pool.install(|| {
            points
                .par_iter()
                .map(|&(o, face, uv)| {
                    let in_range: Vec<usize> = frames
                        .iter()
                        .copied()
                        .filter(|&f| f < self.frames.count)
                        .collect();
                    let mut gathered = self
                        .gathered_frames_with(o, face, uv, &in_range, values)
                        .map(|mut g| {
                            self.show(o, face, uv, &in_range, &mut g);
                            g.into_iter()
                        });
                    frames
                        .iter()
                        .map(|&f| match gathered.as_mut() {
                            Some(g) if f < self.frames.count => g.next().unwrap_or([0.0; 3]),
                            _ => self.radiance_at(o, face, uv, f),
                        })
                        .collect()
                })
                .collect()
        });
        let mut out = Vec::with_capacity(frames.len() * points.len());
        for k in 0..frames.len() {
            out.extend(per_point.iter().map(|p| p[k]));
        }
        Ok(out)
    }

    /// Radiance at face parameters `uv` of (object, face) at frame index `frame` as the output
    /// reads it: by final gather ([`Self::gathered_at`]) where the solve kept its links, else
    /// the leaf value ([`Self::radiance_at`]).
    #[must_use]
    pub fn output_at(&self, object: usize, face: usize, uv: [f64; 2], frame: usize) -> [f64; 3] {
        self.gathered_at(object, face, uv, frame)
            .unwrap_or_else(|| self.radiance_at(object, face, uv, frame))
    }
}
