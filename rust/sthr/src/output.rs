//! The solution and its views: per-corner radiance at every frame (DESIGN.md §4,
//! Reconstruction), point queries for lightmaps, and `.npy` output.
//!
//! A corner's radiance at frame f is the value B = Lₑ + ρ·H at t_f of the leaf element under
//! that corner, with its reflected part smoothed: H = (B − Lₑ)/ρ is averaged (weighted by leaf
//! area) with the corners of the other faces of the same object that share the vertex and
//! whose normals are within the smoothing angle, so hard edges stay crisp, and the corner gets
//! its own face's Lₑ + ρ·H̄ — a material boundary (a lamp panel in a wall, a red stripe on a
//! white one) keeps its emission and colour on each side instead of blending them.
//! Negative values that a higher-order time basis can produce are clamped to 0 and counted.

use crate::error::{Error, Result};
use crate::hierarchy::{ElemId, Hierarchy, Rgb};
use crate::scene::{FrameRange, Scene};
use crate::stats::Stats;
use crate::transport::Transport;
use rayon::prelude::*;
use std::io::Write;
use std::path::Path;

/// One solved clock: the whole animation (space-time) or one frame (frame-by-frame).
pub struct Part {
    /// Kernels, geometry and motions.
    pub transport: Transport,
    /// Elements and their radiance.
    pub hierarchy: Hierarchy,
    /// With `Settings::final_gather`: every link, sorted by receiver (cluster receivers last;
    /// empty otherwise).
    pub gather_links: Vec<GatherLink>,
    /// With `Settings::final_gather`: for each face root that is a member of a receiving
    /// cluster, the links it takes a share of, sorted by member (empty otherwise).
    pub member_links: Vec<MemberLink>,
    /// The clusters the links name (their members are read by the final gather).
    pub clusters: crate::cluster::Clusters,
    /// Whether the links were kept (`Settings::final_gather`).
    pub final_gather: bool,
    /// The final gather's descent tolerance, `Settings::gather_tolerance` × ε·scale (radiance
    /// units; see [`Transport::point_from_subtree`]).
    pub gather_eps: f64,
    /// The elements' radiance over time as the solve last read it for time detail
    /// ([`crate::time_detail::Profiles`]).
    pub profiles: crate::time_detail::Profiles,
}

/// Where a link's light comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Another element.
    Element(crate::hierarchy::ElemId),
    /// An analytic light (index in the scene).
    Light(u32),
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

/// Per-object output.
#[derive(Debug, Clone)]
pub struct ObjectOutput {
    /// Object name.
    pub name: String,
    /// Number of face corners.
    pub corners: usize,
    /// Radiance, frames × corners × RGB, row-major.
    pub radiance: Vec<f32>,
}

/// The result of a solve.
pub struct Solution {
    frames: FrameRange,
    objects: Vec<ObjectOutput>,
    parts: Vec<Part>,
    /// patch index of (object, face), or u32::MAX for a skipped face; a duplicated face
    /// ([`crate::scene::DuplicateFace`]) has the patch of its twin.
    patch_of: Vec<Vec<u32>>,
    /// Duplicated faces: for each corner, the twin's corner at the same place.
    aliases: std::collections::HashMap<(usize, usize), [u8; 4]>,
    /// Back patch of a two-sided face (by front patch index): its radiance minus its emission,
    /// the light the back reflects, is added to the front's (see [`Solution::radiance_at`]).
    back_of: std::collections::HashMap<u32, u32>,
    /// Statistics of the solve.
    pub stats: Stats,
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
) -> Vec<[f64; 3]> {
    let (h, tr) = (&part.hierarchy, &part.transport);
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
            let w = crate::cluster::control::member_weights(tr, h, members, x, n, patch, t, vis);
            crate::cluster::control::members_send(tr, h, members, &w, t)
        }
        Source::Element(e) => {
            if inside(h.get(e).interval, t) && inside(g.interval, t) {
                tr.point_from_subtree(h, patch, x, n, e, t, vis, tol, rho_max)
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
    let mut snapshots = Vec::with_capacity(times.len());
    let places: Vec<(glam::DVec3, glam::DVec3)> = times.iter().map(|&t| at(t)).collect();
    for (&t, &(x, n)) in times.iter().zip(&places) {
        let leaf = h.leaf_at(h.roots[patch as usize], uv, t, tr.clock.duration);
        let mut b = tr.eval(h, leaf, t);
        let vis = crate::visibility::Visibility::at(&tr.visibility, t);
        let mut id = leaf;
        loop {
            let s = tr.clock.s(h.get(id).interval, t);
            let lo = part.gather_links.partition_point(|g| g.receiver < id);
            for g in part.gather_links[lo..]
                .iter()
                .take_while(|g| g.receiver == id)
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
                let point = point_of(g, x, n, t, &*vis);
                for ch in 0..3 {
                    let mean: f64 = (0..tr.order)
                        .map(|i| g.value[ch][i] * crate::basis::phi(i, s))
                        .sum();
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
        snapshots.push(vis);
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
                let tm = tr.clock.mid(g.interval);
                let (x, n) = at(tm);
                let vis = crate::visibility::Visibility::at(&tr.visibility, tm);
                let w =
                    crate::cluster::control::member_weights(tr, h, members, x, n, patch, tm, &*vis);
                weights.extend(
                    members
                        .iter()
                        .zip(w)
                        .filter(|(_, w)| *w > 0.0)
                        .map(|(&e, w)| (e, w)),
                );
            }
            _ => {
                for (((p, &t), vis), &(x, n)) in
                    points.iter_mut().zip(times).zip(&snapshots).zip(&places)
                {
                    let v = point_of(g, x, n, t, &**vis);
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
            let mean: f64 = (0..tr.order)
                .map(|i| shared[ch][i] * crate::basis::phi(i, s))
                .sum();
            b[ch] += rho[ch] * (sent[ch] - mean);
        }
    }
    out
}

/// Emitted radiance Lₑ of an element at time t.
fn emission_at(h: &Hierarchy, tr: &Transport, e: crate::hierarchy::ElemId, t: f64) -> [f64; 3] {
    let el = h.get(e);
    let s = tr.clock.s(el.interval, t);
    [0, 1, 2].map(|ch| crate::basis::eval(&el.emission[ch], h.order, s))
}

const TRI_CORNERS: [[f64; 2]; 3] = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
const QUAD_CORNERS: [[f64; 2]; 4] = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];

impl Solution {
    pub(crate) fn new(scene: &Scene, parts: Vec<Part>, smoothing_angle: f64, stats: Stats) -> Self {
        let mut patch_of: Vec<Vec<u32>> = scene
            .objects
            .iter()
            .map(|o| vec![u32::MAX; o.mesh.face_sizes.len()])
            .collect();
        // A two-sided face is two patches, front then back (Transport::new).
        let mut back_of = std::collections::HashMap::new();
        if let Some(p) = parts.first() {
            for (pi, patch) in p.transport.patches.iter().enumerate() {
                let slot = &mut patch_of[patch.object as usize][patch.face as usize];
                if *slot == u32::MAX {
                    *slot = pi as u32;
                } else {
                    back_of.insert(*slot, pi as u32);
                }
            }
        }
        // A duplicated face was skipped by the solve; it shows its twin's radiance.
        let mut aliases = std::collections::HashMap::new();
        for d in scene
            .validate()
            .map(|r| r.duplicate_faces)
            .unwrap_or_default()
        {
            let twin = patch_of[d.twin.0][d.twin.1];
            if twin != u32::MAX {
                patch_of[d.face.0][d.face.1] = twin;
                aliases.insert(d.face, d.corner_map);
            }
        }
        let mut sol = Solution {
            frames: scene.frames,
            objects: Vec::new(),
            parts,
            patch_of,
            aliases,
            back_of,
            stats,
        };
        sol.reconstruct(scene, smoothing_angle);
        sol
    }

    /// The patch under (object, face) and the face parameters on it of `uv`: the face's own
    /// patch, or for a duplicated face its twin's and the twin's parameters of the same point.
    /// `None` for a skipped or unknown face.
    fn locate(&self, object: usize, face: usize, uv: [f64; 2]) -> Option<(u32, [f64; 2])> {
        let &patch = self.patch_of.get(object)?.get(face)?;
        if patch == u32::MAX {
            return None;
        }
        let Some(map) = self.aliases.get(&(object, face)) else {
            return Some((patch, uv));
        };
        let [u, v] = uv;
        // The face's corner weights at uv, applied to the twin's corners in its parameters.
        let (weights, corners): (&[f64], &[[f64; 2]]) =
            if self.parts[0].transport.patches[patch as usize].n == 3 {
                (&[1.0 - u - v, u, v], &TRI_CORNERS)
            } else {
                (
                    &[(1.0 - u) * (1.0 - v), u * (1.0 - v), u * v, (1.0 - u) * v],
                    &QUAD_CORNERS,
                )
            };
        let mut out = [0.0; 2];
        for (w, &m) in weights.iter().zip(map.iter()) {
            let c = corners[(m as usize).min(corners.len() - 1)];
            out[0] += w * c[0];
            out[1] += w * c[1];
        }
        Some((patch, out))
    }

    /// Radiance of the leaf of `patch` under `uv` at time t, plus, for the front of a
    /// two-sided face, what its back reflects there (the back's radiance minus its emission):
    /// a surface lit on one side shows that side's radiance, one lit on both the sum of the
    /// light they reflect (one value per corner cannot hold two). Also returns the leaf's area.
    fn leaf_value(&self, part: &Part, patch: u32, uv: [f64; 2], t: f64) -> ([f64; 3], f64) {
        let (h, tr) = (&part.hierarchy, &part.transport);
        let d = tr.clock.duration;
        let leaf = h.leaf_at(h.roots[patch as usize], uv, t, d);
        let mut v = tr.eval(h, leaf, t);
        if let Some(&back) = self.back_of.get(&patch) {
            let b = h.leaf_at(h.roots[back as usize], uv, t, d);
            let (bv, be) = (tr.eval(h, b, t), emission_at(h, tr, b, t));
            for ch in 0..3 {
                v[ch] += bv[ch] - be[ch];
            }
        }
        (v, h.get(leaf).area)
    }

    /// Each frame's radiance of every face's root element, by patch (what the final gather
    /// reads of a cluster's members): empty without a final gather.
    fn root_values(&self) -> Vec<Vec<[f64; 3]>> {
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

    fn part_for(&self, frame: usize) -> &Part {
        if self.parts.len() == 1 {
            &self.parts[0]
        } else {
            &self.parts[frame.min(self.parts.len() - 1)]
        }
    }

    /// Radiance (RGB) of the leaf under face parameters `uv` of (object, face) at frame index
    /// `frame`, unclamped, without smoothing. Zero for skipped faces or out-of-range input.
    #[must_use]
    pub fn radiance_at(&self, object: usize, face: usize, uv: [f64; 2], frame: usize) -> [f64; 3] {
        let Some((patch, uv)) = self.locate(object, face, uv) else {
            return [0.0; 3];
        };
        if frame >= self.frames.count {
            return [0.0; 3];
        }
        let part = self.part_for(frame);
        self.leaf_value(part, patch, uv, self.frames.time(frame)).0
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
        self.gathered_frames_with(object, face, uv, frames, None)
    }

    /// [`Self::gathered_frames`] with, optionally, each frame's root radiance per patch
    /// (`values[frame][patch]`, [`Self::root_values`]) read instead of evaluated.
    fn gathered_frames_with(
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
        // Frames by the part that solved them (one for a space-time solve).
        let mut done = vec![false; frames.len()];
        for i in 0..frames.len() {
            if done[i] || frames[i] >= self.frames.count {
                continue;
            }
            let part = self.part_for(frames[i]);
            if !part.final_gather {
                return None;
            }
            let group: Vec<usize> = (i..frames.len())
                .filter(|&j| {
                    !done[j]
                        && frames[j] < self.frames.count
                        && std::ptr::eq(self.part_for(frames[j]), part)
                })
                .collect();
            let times: Vec<f64> = group.iter().map(|&j| self.frames.time(frames[j])).collect();
            let vals: Option<Vec<&[[f64; 3]]>> =
                values.map(|v| group.iter().map(|&j| v[frames[j]].as_slice()).collect());
            let vals = vals.as_deref();
            let mut b = gathered_on(part, patch, uv, &times, vals);
            if let Some(&back) = self.back_of.get(&patch) {
                // A two-sided face: what its back reflects (see Solution::leaf_value).
                let (h, tr) = (&part.hierarchy, &part.transport);
                let bv = gathered_on(part, back, uv, &times, vals);
                for ((v, bv), &t) in b.iter_mut().zip(bv).zip(&times) {
                    let leaf = h.leaf_at(h.roots[back as usize], uv, t, tr.clock.duration);
                    let be = emission_at(h, tr, leaf, t);
                    for ch in 0..3 {
                        v[ch] += bv[ch] - be[ch];
                    }
                }
            }
            for (&j, v) in group.iter().zip(b) {
                out[j] = v;
                done[j] = true;
            }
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
                        .map(Vec::into_iter);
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

    /// Time coefficients (per channel, L of them) of the root element of (object, face): the
    /// projection of its radiance over the whole animation (space-time solves only; `None` for
    /// skipped faces or frame-by-frame solutions).
    #[must_use]
    pub fn root_coefficients(&self, object: usize, face: usize) -> Option<Rgb> {
        let patch = *self.patch_of.get(object)?.get(face)?;
        if patch == u32::MAX || self.parts.len() != 1 {
            return None;
        }
        let h = &self.parts[0].hierarchy;
        let mut b = h.get(h.roots[patch as usize]).b;
        if let Some(&back) = self.back_of.get(&patch) {
            let e = h.get(h.roots[back as usize]);
            for ch in 0..3 {
                for i in 0..h.order {
                    b[ch][i] += e.b[ch][i] - e.emission[ch][i];
                }
            }
        }
        Some(b)
    }

    /// One-sided limits (left, right) of the radiance at face parameters `uv` of (object, face)
    /// at time t, from the polynomials of the leaves on either side (the seed's temporal
    /// discontinuity J = |right − left| / mean).
    #[must_use]
    pub fn limits(
        &self,
        object: usize,
        face: usize,
        uv: [f64; 2],
        t: f64,
    ) -> Option<([f64; 3], [f64; 3])> {
        let (patch, uv) = self.locate(object, face, uv)?;
        if self.parts.len() != 1 {
            return None;
        }
        let part = &self.parts[0];
        let (h, tr) = (&part.hierarchy, &part.transport);
        let d = tr.clock.duration;
        let eval_at = |leaf: crate::hierarchy::ElemId, t: f64| {
            let e = h.get(leaf);
            let s = tr.clock.s(e.interval, t).clamp(0.0, 1.0);
            let mut out = [0.0; 3];
            for ch in 0..3 {
                out[ch] = crate::basis::eval(&e.b[ch], h.order, s);
            }
            out
        };
        let side = |p: u32| {
            let root = h.roots[p as usize];
            let right = h.leaf_at(root, uv, t, d);
            let left = h.leaf_at(root, uv, t - 1e-9 * d, d);
            (eval_at(left, t), eval_at(right, t))
        };
        let (mut left, mut right) = side(patch);
        if let Some(&back) = self.back_of.get(&patch) {
            // What the back of a two-sided face reflects (see Solution::leaf_value).
            let (bl, br) = side(back);
            let root = h.roots[back as usize];
            let (el, er) = (
                emission_at(h, tr, h.leaf_at(root, uv, t - 1e-9 * d, d), t),
                emission_at(h, tr, h.leaf_at(root, uv, t, d), t),
            );
            for ch in 0..3 {
                left[ch] += bl[ch] - el[ch];
                right[ch] += br[ch] - er[ch];
            }
        }
        Some((left, right))
    }

    /// Area-weighted mean over all leaves of (radiance, emission) at frame index `frame`:
    /// in a closed scene of uniform reflectance ρ, mean radiance = mean emission / (1 − ρ)
    /// (notes/theory.md §1.7).
    #[must_use]
    pub fn area_means(&self, frame: usize) -> ([f64; 3], [f64; 3]) {
        let (mut b, mut e, mut area) = ([0.0; 3], [0.0; 3], 0.0);
        self.for_each_leaf(frame, |a, _, bl, el| {
            for ch in 0..3 {
                b[ch] += a * bl[ch];
                e[ch] += a * el[ch];
            }
            area += a;
        });
        (b.map(|v| v / area), e.map(|v| v / area))
    }

    /// Power balance at frame index `frame`, per channel, in units of radiance × area:
    /// (emitted Σ A·Lₑ, absorbed Σ A·(1 − ρ)·I) over all leaves, where I = (B − Lₑ)/ρ is the
    /// gathered irradiance (over π). In a closed scene the two agree (notes/theory.md §1.7);
    /// faces with ρ = 0 in some channel are left out of that channel's absorbed sum.
    #[must_use]
    pub fn energy(&self, frame: usize) -> ([f64; 3], [f64; 3]) {
        let (mut emitted, mut absorbed) = ([0.0; 3], [0.0; 3]);
        self.for_each_leaf(frame, |a, rho, b, e| {
            for ch in 0..3 {
                emitted[ch] += a * e[ch];
                if rho[ch] > 0.0 {
                    absorbed[ch] += a * (1.0 - rho[ch]) * (b[ch] - e[ch]) / rho[ch];
                }
            }
        });
        (emitted, absorbed)
    }

    /// Area-weighted mean radiance of each object's leaves at frame index `frame` (zero for an
    /// object with no usable face).
    #[must_use]
    pub fn object_means(&self, frame: usize) -> Vec<[f64; 3]> {
        let n = self.patch_of.len();
        let (mut b, mut area) = (vec![[0.0; 3]; n], vec![0.0; n]);
        self.for_each_leaf_of(frame, |obj, a, _, bl, _| {
            for ch in 0..3 {
                b[obj][ch] += a * bl[ch];
            }
            area[obj] += a;
        });
        b.iter()
            .zip(&area)
            .map(|(v, a)| if *a > 0.0 { v.map(|x| x / a) } else { [0.0; 3] })
            .collect()
    }

    /// Visit every leaf under frame `frame`'s time: (area, reflectance, radiance, emission).
    fn for_each_leaf(&self, frame: usize, mut f: impl FnMut(f64, [f64; 3], [f64; 3], [f64; 3])) {
        self.for_each_leaf_of(frame, |_, a, rho, b, e| f(a, rho, b, e));
    }

    /// [`Self::for_each_leaf`] with each leaf's object index first.
    fn for_each_leaf_of(
        &self,
        frame: usize,
        mut f: impl FnMut(usize, f64, [f64; 3], [f64; 3], [f64; 3]),
    ) {
        let part = self.part_for(frame);
        let (h, tr) = (&part.hierarchy, &part.transport);
        let t = self.frames.time(frame);
        for &root in &h.roots {
            let patch = &tr.patches[h.get(root).patch as usize];
            let (rho, obj) = (patch.rho, patch.object as usize);
            let mut stack = vec![root];
            while let Some(id) = stack.pop() {
                let el = h.get(id);
                match el.children {
                    crate::hierarchy::Children::Space(ids) => stack.extend(ids),
                    crate::hierarchy::Children::Time(ids) => {
                        stack.push(ids[el.interval.child_of(t, tr.clock.duration)])
                    }
                    crate::hierarchy::Children::None => {
                        let s = tr.clock.s(el.interval, t);
                        let b = [0, 1, 2].map(|ch| crate::basis::eval(&el.b[ch], h.order, s));
                        let e =
                            [0, 1, 2].map(|ch| crate::basis::eval(&el.emission[ch], h.order, s));
                        f(obj, el.area, rho, b, e);
                    }
                }
            }
        }
    }

    fn reconstruct(&mut self, scene: &Scene, smoothing_angle: f64) {
        let cos_limit = smoothing_angle.cos();
        let nframes = self.frames.count;
        let mut negatives = 0u64;
        let mut outputs = Vec::with_capacity(scene.objects.len());
        for (oi, obj) in scene.objects.iter().enumerate() {
            let mesh = &obj.mesh;
            // Corner slots, their face, face-parameter position and vertex.
            let mut slots: Vec<(usize, [f64; 2], u32)> =
                Vec::with_capacity(mesh.face_indices.len());
            let mut offset = 0usize;
            for (fi, &n) in mesh.face_sizes.iter().enumerate() {
                for c in 0..n as usize {
                    let uv = if n == 3 {
                        TRI_CORNERS[c]
                    } else {
                        QUAD_CORNERS[c.min(3)]
                    };
                    slots.push((fi, uv, mesh.face_indices[offset + c]));
                }
                offset += n as usize;
            }
            // Face normals (object space; rigid motions keep the angles between them).
            let normals: Vec<glam::DVec3> = (0..mesh.face_sizes.len())
                .map(|fi| {
                    let p = self.patch_of[oi][fi];
                    if p == u32::MAX {
                        glam::DVec3::ZERO
                    } else {
                        self.parts[0].transport.patches[p as usize]
                            .place(&glam::DAffine3::IDENTITY)
                            .normal
                    }
                })
                .collect();
            // Neighbour lists: corners at the same vertex with normals within the angle.
            let mut by_vertex: std::collections::HashMap<u32, Vec<usize>> =
                std::collections::HashMap::new();
            for (s, &(_, _, v)) in slots.iter().enumerate() {
                by_vertex.entry(v).or_default().push(s);
            }
            let neighbours: Vec<Vec<usize>> = slots
                .iter()
                .enumerate()
                .map(|(s, &(f, _, v))| {
                    by_vertex[&v]
                        .iter()
                        .copied()
                        .filter(|&o| {
                            o == s || normals[slots[o].0].dot(normals[f]) >= cos_limit - 1e-12
                        })
                        .collect()
                })
                .collect();
            // Corners that are one point of one surface: the same vertex, the same plane, the
            // same material and sidedness. The final gather reads the point once, at the
            // first of them.
            let same_point = |a: usize, b: usize| {
                let (fa, fb) = (slots[a].0, slots[b].0);
                let (pa, pb) = (self.patch_of[oi][fa], self.patch_of[oi][fb]);
                pa != u32::MAX
                    && pb != u32::MAX
                    && normals[fa].dot(normals[fb]) >= 1.0 - 1e-9
                    && obj.reflectance[fa] == obj.reflectance[fb]
                    && obj.emission[fa] == obj.emission[fb]
                    && self.back_of.contains_key(&pa) == self.back_of.contains_key(&pb)
            };
            let first: Vec<usize> = (0..slots.len())
                .map(|s| {
                    by_vertex[&slots[s].2]
                        .iter()
                        .copied()
                        .find(|&o| o == s || same_point(o, s))
                        .unwrap_or(s)
                })
                .collect();
            let this = &*self;
            // The final gather, point by point over every frame (a point's links with a
            // constant kernel are weighed once for all frames).
            let all_frames: Vec<usize> = (0..nframes).collect();
            let values = self.root_values();
            let gathered: Vec<Option<Vec<[f64; 3]>>> = if self.parts.iter().any(|p| p.final_gather)
            {
                let own: Vec<Option<Vec<[f64; 3]>>> = slots
                    .par_iter()
                    .enumerate()
                    .map(|(si, &(f, uv, _))| {
                        if first[si] != si {
                            return None;
                        }
                        // A point 1 % of the way in from the corner: at the corner itself
                        // shadow rays graze the neighbouring faces.
                        let c = if mesh.face_sizes[f] == 3 {
                            [1.0 / 3.0; 2]
                        } else {
                            [0.5; 2]
                        };
                        let inner = [uv[0] + 0.01 * (c[0] - uv[0]), uv[1] + 0.01 * (c[1] - uv[1])];
                        this.gathered_frames_with(oi, f, inner, &all_frames, Some(&values))
                    })
                    .collect();
                (0..slots.len()).map(|si| own[first[si]].clone()).collect()
            } else {
                Vec::new()
            };
            let per_frame: Vec<(Vec<f32>, u64)> = (0..nframes)
                .into_par_iter()
                .map(|frame| {
                    let part = this.part_for(frame);
                    let t = this.frames.time(frame);
                    let raw: Vec<([f64; 3], f64)> = slots
                        .iter()
                        .enumerate()
                        .map(|(si, &(f, uv, _))| {
                            let Some((p, on_patch)) = this.locate(oi, f, uv) else {
                                return ([0.0; 3], 0.0);
                            };
                            let (value, area) = this.leaf_value(part, p, on_patch, t);
                            if let Some(Some(v)) = gathered.get(si) {
                                return (v[frame], area);
                            }
                            (value, area)
                        })
                        .collect();
                    // Emission at this frame per face: what smoothing leaves out.
                    let scale = match obj.emission_scale.len() {
                        0 => 1.0,
                        1 => obj.emission_scale[0],
                        n => obj.emission_scale[frame.min(n - 1)],
                    };
                    let emitted = |f: usize| {
                        let e = obj.emission[f];
                        [e[0] * scale, e[1] * scale, e[2] * scale]
                    };
                    let mut out = Vec::with_capacity(slots.len() * 3);
                    let mut neg = 0u64;
                    for (s, nb) in neighbours.iter().enumerate() {
                        let f = slots[s].0;
                        let (rho, e) = (obj.reflectance[f], emitted(f));
                        for c in 0..3 {
                            // B = Lₑ + ρ·H: the irradiance term H is continuous across
                            // faces of different materials, Lₑ and ρ are not.
                            let v = if rho[c] > 0.0 {
                                let mut acc = 0.0;
                                let mut w = 0.0;
                                for &o in nb {
                                    let fo = slots[o].0;
                                    let ro = obj.reflectance[fo][c];
                                    if ro > 0.0 {
                                        let (vo, a) = raw[o];
                                        acc += a * (vo[c] - emitted(fo)[c]) / ro;
                                        w += a;
                                    }
                                }
                                let h = if w > 0.0 { acc / w } else { 0.0 };
                                e[c] + rho[c] * h
                            } else {
                                raw[s].0[c]
                            };
                            if v < 0.0 {
                                neg += 1;
                            }
                            out.push(v.max(0.0) as f32);
                        }
                    }
                    (out, neg)
                })
                .collect();
            let mut radiance = Vec::with_capacity(nframes * slots.len() * 3);
            for (v, n) in per_frame {
                radiance.extend(v);
                negatives += n;
            }
            outputs.push(ObjectOutput {
                name: obj.name.clone(),
                corners: slots.len(),
                radiance,
            });
        }
        self.objects = outputs;
        self.stats.negative_clamped = negatives;
    }

    /// The frames solved.
    #[must_use]
    pub fn frames(&self) -> FrameRange {
        self.frames
    }
    /// Number of objects.
    #[must_use]
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }
    /// Name of object `i`.
    #[must_use]
    pub fn object_name(&self, i: usize) -> &str {
        &self.objects[i].name
    }
    /// Number of face corners of object `i`.
    #[must_use]
    pub fn corner_count(&self, i: usize) -> usize {
        self.objects[i].corners
    }
    /// Radiance of object `i`: frames × corners × RGB (f32, row-major, clamped at 0).
    #[must_use]
    pub fn corner_radiance(&self, i: usize) -> &[f32] {
        &self.objects[i].radiance
    }
    /// Statistics.
    #[must_use]
    pub fn stats(&self) -> &Stats {
        &self.stats
    }
    /// All per-object outputs.
    #[must_use]
    pub fn objects(&self) -> &[ObjectOutput] {
        &self.objects
    }

    /// Write the solution to a folder: `<index>_<name>.npy` per object (float32, frames ×
    /// corners × 3), `solution.json` (frames, objects, files, statistics).
    ///
    /// # Errors
    /// [`Error::Io`] when a file cannot be written.
    pub fn write_dir(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let mut files = Vec::new();
        for (i, o) in self.objects.iter().enumerate() {
            let file = format!("{i:03}_{}.npy", safe_name(&o.name));
            write_npy_f32(
                &dir.join(&file),
                &[self.frames.count, o.corners, 3],
                &o.radiance,
            )?;
            files.push(serde_json::json!({"name": o.name, "corners": o.corners, "file": file}));
        }
        let meta = serde_json::json!({
            "format": "sthr-solution",
            "version": 1,
            "units": "radiance W sr^-1 m^-2, linear RGB",
            "layout": "float32 [frame, corner, rgb]; corners in face order (Blender loop order)",
            "frames": {"start": self.frames.start, "count": self.frames.count, "fps": self.frames.fps},
            "objects": files,
            "stats": self.stats,
        });
        let path = dir.join("solution.json");
        let text = serde_json::to_string_pretty(&meta).map_err(|e| Error::io(&path, e))?;
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))
    }
}

/// A file-name-safe version of an object name: letters, digits, `-`, `_` and `.` kept,
/// everything else `_`; never empty, never `.` or `..`.
#[must_use]
pub fn safe_name(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let s = s.trim_start_matches('.').to_string();
    if s.is_empty() {
        "_".into()
    } else {
        s
    }
}

/// Write a little-endian float32 `.npy` file (format 1.0), atomically (temporary file + rename).
///
/// # Errors
/// [`Error::Io`].
pub fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let dims: Vec<String> = shape.iter().map(ToString::to_string).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    let total = 10 + header.len() + 1;
    let pad = (64 - total % 64) % 64;
    header.push_str(&" ".repeat(pad));
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + data.len() * 4);
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let tmp = path.with_extension("npy.tmp");
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(&bytes).map_err(|e| Error::io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
