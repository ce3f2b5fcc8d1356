//! The refine–gather–push-pull loop (seed §3.5), the frame-by-frame baseline, and the entry
//! point [`solve`].
//!
//! Over 600 lines because the solver's state (`Solver`), the entry point and the loop's order of
//! phases are one sequence read together (with an 80-line test); linking, refinement, gathering
//! and the verdicts are in the submodules.
//!
//! 1. Build one root element per input face over the whole animation and link every pair of
//!    faces that can see each other, and every light to every face.
//! 2. Refine: the oracle judges every link; refined links are replaced by links between
//!    children (splitting elements in space or time as a side effect). Oracle evaluations and
//!    interaction matrices are computed in parallel; splits are applied in link order, so the
//!    result does not depend on the thread count.
//! 3. Gather I_k += I_kl·B_l over all links (f64, summed in link order).
//! 4. Push-pull each face's tree: B = Lₑ + ρ·I at the leaves, pulled up with the two-scale
//!    matrices.
//! 5. Repeat 3–4 (re-refining while the radiance still changes by more than ε/2) until the
//!    largest change is below the tolerance.

use crate::basis::{Interval, Mat, MAX_ORDER};
use crate::cluster::{is_cluster, Clusters};
use crate::error::{Error, Result};
use crate::hierarchy::{Children, ElemId, Element, Hierarchy, Rgb, ZERO};
use crate::oracle::{decide, element_errors, Verdict};
use crate::output::{GatherLink, MemberLink, Part, Solution};
use crate::progress::Progress;
use crate::scene::Scene;
use crate::settings::{Method, Settings};
use crate::stats::Stats;
use crate::transport::{Clock, Transport};
use rayon::prelude::*;
use std::sync::atomic::Ordering;
use std::time::Instant;

mod cluster_refine;
mod gather;
mod link;
mod refine;
mod space_over_time;
#[cfg(test)]
mod time_tests;
mod verdict;

/// Where a link's light comes from (defined with the final gather's links, which carry it too).
pub use crate::output::Source;

/// A link from a source to a receiver element.
#[derive(Debug, Clone)]
pub struct Link {
    /// Receiver element.
    pub receiver: ElemId,
    /// Emitter.
    pub source: Source,
    /// Element source: the L×L interaction matrix; light source: the gathered vector per channel.
    pub coef: Mat,
    /// Element source: cached control form factors; light source: the fixed oracle errors.
    pub control: Vec<f32>,
    /// Light source: the fixed ‖e‖∞ of the oracle.
    pub light_err: f64,
    /// Number of control times stored for a light link.
    pub n_times: u8,
    /// Cluster emitter: per-member weights (oriented emission, see `cluster`).
    pub emit_w: Vec<f32>,
    /// A link with a cluster end: the interval it covers (halved by time splits, seed §3.3).
    /// Links between elements cover their receiver's interval and ignore it.
    pub interval: Interval,
    /// A link with a cluster end: the oracle's bound over each half of `interval`.
    pub halves: [f32; 2],
    /// A link with a cluster end: [`CLUSTER_NEAR`], [`CLUSTER_CONSTANT`], [`CLUSTER_JUDGED`].
    pub cluster_flags: u8,
    /// A cluster link kept by its control errors (`cluster::control`): the largest deviation
    /// and the |mean| of those errors per unit of the emitter's brightness then, and that
    /// brightness. Errors are linear in the emitter's radiance, so a later pass rescales them
    /// instead of evaluating the control points again while they stay within ε.
    pub judged: [f32; 3],
}

/// `Link::cluster_flags`: the ends' boxes are closer than the emitter's radius.
const CLUSTER_NEAR: u8 = 1;
/// `Link::cluster_flags`: the kernel does not change over the link's interval.
const CLUSTER_CONSTANT: u8 = 2;
/// `Link::cluster_flags`: `Link::judged` holds the control errors of an earlier pass.
const CLUSTER_JUDGED: u8 = 4;

impl Link {
    fn new(receiver: ElemId, source: Source) -> Self {
        Link {
            receiver,
            source,
            coef: [[0.0; MAX_ORDER]; MAX_ORDER],
            control: Vec::new(),
            light_err: 0.0,
            n_times: 0,
            emit_w: Vec::new(),
            interval: Interval::ROOT,
            halves: [0.0; 2],
            cluster_flags: 0,
            judged: [0.0; 3],
        }
    }

    /// A new link between the same ends over the same interval (to be computed again).
    fn renewed(&self, receiver: ElemId) -> Self {
        Link {
            interval: self.interval,
            ..Link::new(receiver, self.source)
        }
    }
}

/// Errors in time that share a sign over a whole surface (a receiver's temporal budget, an
/// emitter's own emission track) are held to threshold / TIME_COHERENCE of the local radiance
/// at each time: a bias of the surface's mean, not a spread that averages out. Measured on
/// `examples/time_ramps.rs` (sun, smoothstep, M2, Default): held to ε·s(τ) instead, the
/// ceiling's first frame came out at 0.33 of a static solve of it; with 5, within 1 %.
pub const TIME_COHERENCE: f64 = 5.0;

/// How many times a cluster link's bias is charged against ε (the verdict on a cluster link): the mean
/// of its errors over the control points and times has one sign over everything the link
/// lights, and it adds up with the biases of the receiver's other links and of the links to
/// the clusters above it (a cluster receiver hands its light to every member), so it is held to
/// ε/5 while the spread about it is held to ε, as other errors that share a sign over a surface
/// ([`TIME_COHERENCE`]). Charged once, the Blender lit room (`examples/blender/room.py`) baked
/// at frame 12 alone came out 3–12 % dark on every surface (the floor 0.59 ε·scale under the
/// unclustered solve), while the bake of the whole clip was right at that frame; with 5 every
/// object is within 0.14 ε·scale of the unclustered solve, at 0.2 % more links.
pub const CLUSTER_BIAS_WEIGHT: f64 = 5.0;

/// Approximate bytes of one element and one link (for statistics and the memory budget).
const ELEMENT_BYTES: usize = std::mem::size_of::<Element>();
fn link_bytes(l: &Link) -> usize {
    // Links not yet computed are counted with a typical control cache (9 points × 5 times).
    std::mem::size_of::<Link>()
        + (if l.control.is_empty() {
            45
        } else {
            l.control.len()
        } + l.emit_w.len())
            * 4
}

struct Solver<'a> {
    tr: Transport,
    h: Hierarchy,
    links: Vec<Link>,
    settings: &'a Settings,
    progress: &'a Progress,
    stats: Stats,
    scale: f64,
    eps: f64,
    /// The brightness profile s(f) per frame (empty when the emitted light is constant):
    /// errors at time τ are divided by it ([`Self::weigh_in_time`]).
    brightness: Vec<f64>,
    min_area: f64,
    rho: Vec<[f64; 3]>,
    link_mem: usize,
    clusters: Clusters,
    /// Each element's radiance over time as its subtree holds it (built after each
    /// push-pull while [`Self::time_detail`] is on; empty otherwise).
    profiles: crate::time_detail::Profiles,
    /// Elements replaced in this refinement pass by [`Hierarchy::space_over_time`], with
    /// their replacements: the links at them move to those.
    replaced: std::collections::BTreeMap<ElemId, [ElemId; 4]>,
}

/// Linear interpolation of per-frame values at fractional frame `u` (clamped to the ends).
fn lerp_profile(v: &[f64], u: f64) -> f64 {
    let n = v.len();
    if n == 1 {
        return v[0];
    }
    let u = u.clamp(0.0, (n - 1) as f64);
    let i = (u.floor() as usize).min(n - 2);
    let s = u - i as f64;
    v[i] + s * (v[i + 1] - v[i])
}

/// Whether the light the scene emits changes over the clip: a light's colour or intensity
/// track, or the `emission_scale` track of an object with an emissive face, holds more than one
/// value. The space-time solve of such a scene aligns its time tree with the frames
/// ([`Clock::aligned`]); a scene whose lights only move keeps the clip's own intervals (its
/// kinks are in the geometry, which the oracle samples frame by frame anyway).
fn lights_change(scene: &Scene) -> bool {
    fn varies<T: PartialEq>(v: &[T]) -> bool {
        v.windows(2).any(|w| w[0] != w[1])
    }
    scene
        .lights
        .iter()
        .any(|l| varies(&l.color) || varies(&l.intensity))
        || scene.objects.iter().any(|o| {
            varies(&o.emission_scale) && o.emission.iter().any(|e| e.iter().any(|v| *v != 0.0))
        })
}

/// The time axis of a space-time solve: dyadic levels down to `Settings::max_time_level`
/// (default ⌈log₂ frames⌉, leaves of at most one frame), over the clip's frames aligned with
/// the tree ([`Clock::aligned`]) when the lights change, over the clip itself otherwise.
pub(crate) fn space_time_clock(scene: &Scene, settings: &Settings) -> Clock {
    let fr = scene.frames;
    let max_level = settings
        .max_time_level
        .unwrap_or_else(|| fr.count.max(1).next_power_of_two().trailing_zeros() as u8);
    if lights_change(scene) {
        Clock::aligned(fr.count, fr.fps, max_level)
    } else {
        Clock::clip(fr.count, fr.fps, max_level)
    }
}

/// Solve a scene: space-time hierarchical radiosity, or the frame-by-frame baseline, as the
/// settings say. Runs on its own thread pool of `settings.threads` workers.
///
/// # Errors
/// Invalid scene or settings (naming the culprit), [`Error::MemoryBudget`], [`Error::Cancelled`].
pub fn solve(scene: &Scene, settings: &Settings, progress: &Progress) -> Result<Solution> {
    crate::budget::check(scene, settings)?;
    settings.validate()?;
    let report = scene.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(settings.threads)
        .build()
        .map_err(|e| Error::InvalidSettings {
            name: "threads".into(),
            value: settings.threads.to_string(),
            reason: e.to_string(),
        })?;
    let threads = pool.current_num_threads();
    pool.install(|| {
        let start = Instant::now();
        let fr = scene.frames;
        let mut solution = match settings.method {
            Method::SpaceTime => {
                let clock = space_time_clock(scene, settings);
                let (part, stats) = solve_clock(
                    scene,
                    settings,
                    clock,
                    settings.order,
                    progress,
                    &report.skipped_faces,
                    (0, 1),
                )?;
                let t = Instant::now();
                progress.set_phase("reconstructing vertex radiance");
                let mut sol = Solution::new(scene, vec![part], settings.smoothing_angle, stats);
                sol.stats.output_seconds = t.elapsed().as_secs_f64();
                sol
            }
            Method::FrameByFrame => {
                let mut parts = Vec::with_capacity(fr.count);
                let mut total = Stats::default();
                for f in 0..fr.count {
                    progress.check()?;
                    let clock = Clock::frozen(fr.count, fr.fps, fr.time(f));
                    let (part, s) = solve_clock(
                        scene,
                        settings,
                        clock,
                        1,
                        progress,
                        &report.skipped_faces,
                        (f, fr.count),
                    )?;
                    accumulate(&mut total, &s);
                    parts.push(part);
                }
                let t = Instant::now();
                let mut sol = Solution::new(scene, parts, settings.smoothing_angle, total);
                sol.stats.output_seconds = t.elapsed().as_secs_f64();
                sol
            }
        };
        let st = &mut solution.stats;
        st.method = match settings.method {
            Method::SpaceTime => "space_time".into(),
            Method::FrameByFrame => "frame_by_frame".into(),
        };
        st.order = if settings.method == Method::SpaceTime {
            settings.order
        } else {
            1
        };
        st.skipped_faces = report.skipped_faces.len();
        st.threads = threads;
        st.total_seconds = start.elapsed().as_secs_f64();
        st.peak_memory_mb = crate::stats::peak_memory_mb();
        progress.set(1, 1);
        progress.set_phase("done");
        Ok(solution)
    })
}

fn accumulate(total: &mut Stats, s: &Stats) {
    total.elements += s.elements;
    total.leaves += s.leaves;
    total.links += s.links;
    total.light_links += s.light_links;
    total.shadow_rays += s.shadow_rays;
    total.interactions += s.interactions;
    total.oracle_calls += s.oracle_calls;
    total.space_splits += s.space_splits;
    total.time_splits += s.time_splits;
    total.cluster_time_splits += s.cluster_time_splits;
    total.space_over_time += s.space_over_time;
    total.iterations = total.iterations.max(s.iterations);
    total.converged = if total.iterations == s.iterations && total.elements == s.elements {
        s.converged
    } else {
        total.converged && s.converged
    };
    total.refine_seconds += s.refine_seconds;
    total.gather_seconds += s.gather_seconds;
    total.push_pull_seconds += s.push_pull_seconds;
    total.radiance_scale = total.radiance_scale.max(s.radiance_scale);
    total.element_bytes = total.element_bytes.max(s.element_bytes);
    total.link_bytes = total.link_bytes.max(s.link_bytes);
}

impl<'a> Solver<'a> {
    /// The solver of one clock, with its roots and nothing linked yet.
    fn new(
        scene: &Scene,
        settings: &'a Settings,
        clock: Clock,
        order: usize,
        progress: &'a Progress,
        skipped: &[(usize, usize)],
    ) -> Self {
        let tr = Transport::new(
            scene,
            clock,
            order,
            settings.space_points,
            if order == 1 && clock.fixed.is_some() {
                1
            } else {
                settings.time_points_used()
            },
            settings.visibility_points,
            skipped,
        );
        let mut tr = tr;
        tr.skip_constant = settings.skip_constant_kernels;
        tr.shaft_culling = settings.shaft_culling;
        let mut h = Hierarchy::new(order);
        let mut total_area = 0.0;
        for (pi, p) in tr.patches.iter().enumerate() {
            let region = crate::geometry::Region::whole(p.n as usize);
            let area = tr.region_area(pi as u32, &region, Interval::ROOT);
            total_area += area;
            h.add_root(
                pi as u32,
                region,
                area,
                tr.emission(pi as u32, Interval::ROOT),
            );
        }
        let rho = tr.patches.iter().map(|p| p.rho).collect();
        Solver {
            tr,
            h,
            links: Vec::new(),
            settings,
            progress,
            stats: Stats::default(),
            scale: 0.0,
            eps: 0.0,
            brightness: Vec::new(),
            min_area: settings.min_area_fraction * total_area,
            rho,
            link_mem: 0,
            clusters: Clusters::default(),
            profiles: crate::time_detail::Profiles::none(),
            replaced: std::collections::BTreeMap::new(),
        }
    }
}

/// One solve on one clock (the whole animation, or one frozen frame).
fn solve_clock(
    scene: &Scene,
    settings: &Settings,
    clock: Clock,
    order: usize,
    progress: &Progress,
    skipped: &[(usize, usize)],
    frame_of: (usize, usize),
) -> Result<(Part, Stats)> {
    let mut s = Solver::new(scene, settings, clock, order, progress, skipped);
    s.run(frame_of)?;
    let stats = s.finish_stats();
    let (gather_links, member_links) = if settings.final_gather {
        s.gather_links()
    } else {
        (Vec::new(), Vec::new())
    };
    Ok((
        Part {
            transport: s.tr,
            hierarchy: s.h,
            gather_links,
            member_links,
            clusters: std::mem::take(&mut s.clusters),
            final_gather: settings.final_gather,
            gather_eps: settings.gather_tolerance * s.eps,
            profiles: s.profiles,
            shapes: settings.leaf_shapes,
            leaf_shapes: std::sync::Mutex::default(),
        },
        stats,
    ))
}

impl Solver<'_> {
    fn phase(&self, text: &str, frame_of: (usize, usize)) {
        if frame_of.1 > 1 {
            self.progress
                .set_phase(format!("frame {}/{}: {text}", frame_of.0 + 1, frame_of.1));
        } else {
            self.progress.set_phase(text.to_string());
        }
    }

    fn run(&mut self, frame_of: (usize, usize)) -> Result<()> {
        let t0 = Instant::now();
        self.phase("linking", frame_of);
        self.refine_emission();
        self.initial_links()?;
        self.stats.refine_seconds += t0.elapsed().as_secs_f64();
        if self.scale <= 0.0 {
            // No light reaches anything: the solution is zero everywhere.
            self.stats.converged = true;
            return Ok(());
        }
        let power = self.power_per_frame();
        self.scale *= self.clip_over_root_power(&power);
        self.eps = self.settings.threshold * self.scale;
        self.brightness = self.brightness_profile(&power);
        self.build_profiles();
        let rho_max = self
            .rho
            .iter()
            .flat_map(|r| r.iter().copied())
            .fold(0.0, f64::max);
        let expected = if rho_max > 0.0 {
            (self.settings.tolerance.ln() / rho_max.ln())
                .ceil()
                .max(1.0) as usize
        } else {
            1
        };
        let expected = expected.min(self.settings.max_iterations) + 1;
        let t = Instant::now();
        self.phase("refining", frame_of);
        let mut refined_last = self.refine_pass()?;
        self.stats.refine_seconds += t.elapsed().as_secs_f64();
        let mut since = 0.0;
        for iter in 0..self.settings.max_iterations {
            self.progress.check()?;
            let overall = (frame_of.0 * expected + iter.min(expected - 1)) as u64;
            self.progress
                .set(overall, (frame_of.1 * expected) as u64 + 1);
            self.phase(&format!("iteration {}", iter + 1), frame_of);
            let t = Instant::now();
            self.gather();
            self.stats.gather_seconds += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let delta = self.push_pull();
            self.build_profiles();
            self.stats.push_pull_seconds += t.elapsed().as_secs_f64();
            self.stats.iterations = iter + 1;
            since += delta;
            if delta <= self.settings.tolerance * self.scale && !refined_last {
                self.stats.converged = true;
                break;
            }
            refined_last = false;
            // Re-refine once the radiance has changed by half the threshold of its own size
            // (the oracle's verdicts move with B; re-judging every iteration would be wasted).
            // The size is that of the reflected radiance B − Lₑ: with the emission in it, a
            // link accepted while its emitter was still dark was never judged again, however
            // bright the emitter became (notes/cluster-error.md).
            let b_max = self
                .h
                .elements
                .iter()
                .flat_map(|e| (0..3).map(|ch| e.b[ch][0] - e.emission[ch][0]))
                .fold(self.scale, f64::max);
            if since > 0.5 * self.settings.threshold * b_max {
                since = 0.0;
                let t = Instant::now();
                self.phase(&format!("iteration {}: refining", iter + 1), frame_of);
                refined_last = self.refine_pass()?;
                self.stats.refine_seconds += t.elapsed().as_secs_f64();
            }
        }
        // The temporal budget is checked with each refinement pass, and the radiance moves on
        // after the last one: check it once more on the converged radiance, and gather again
        // where a time leaf was halved (at most a few rounds; each changes little).
        for _ in 0..3 {
            self.progress.check()?;
            let t = Instant::now();
            let split = self.refine_receiver_time();
            self.stats.refine_seconds += t.elapsed().as_secs_f64();
            if !split {
                break;
            }
            let t = Instant::now();
            self.gather();
            self.stats.gather_seconds += t.elapsed().as_secs_f64();
            let t = Instant::now();
            self.push_pull();
            self.build_profiles();
            self.stats.push_pull_seconds += t.elapsed().as_secs_f64();
        }
        Ok(())
    }

    /// Rebuild [`Self::profiles`] from the current radiance, while time detail is on.
    fn build_profiles(&mut self) {
        if self.time_detail() {
            self.profiles = crate::time_detail::Profiles::build(&self.h);
        }
    }

    /// Whether this solve starts from the root cluster (Settings::clustering and
    /// Settings::clustering_min_faces).
    fn clustered(&self) -> bool {
        let n = self.h.roots.len();
        self.settings.clustering && n > 1 && n >= self.settings.clustering_min_faces
    }

    /// The links a final gather re-evaluates at points: element and light links between faces
    /// (not clusters), with their gathered value over the receiver, sorted by receiver.
    fn gather_links(&self) -> (Vec<GatherLink>, Vec<MemberLink>) {
        // Stable: links of one receiver keep their order, so sums are deterministic.
        let mut order: Vec<usize> = (0..self.links.len()).collect();
        order.sort_by_key(|&i| self.links[i].receiver);
        let mut out = Vec::with_capacity(order.len());
        let mut members = Vec::new();
        for i in order {
            let l = &self.links[i];
            let index = out.len() as u32;
            out.push(GatherLink {
                receiver: l.receiver,
                source: l.source,
                value: self.link_value(l),
                g: match l.source {
                    Source::Element(e) if !is_cluster(e) && !is_cluster(l.receiver) => l.coef[0][0],
                    _ => 0.0,
                },
                interval: l.interval,
                constant: l.cluster_flags & CLUSTER_CONSTANT != 0,
            });
            if is_cluster(l.receiver) {
                for (&m, &share) in self.clusters.get(l.receiver).members.iter().zip(&l.control) {
                    if share > 0.0 {
                        members.push(MemberLink {
                            member: m,
                            link: index,
                            share,
                        });
                    }
                }
            }
        }
        members.sort_by_key(|m| m.member);
        (out, members)
    }

    fn finish_stats(&mut self) -> Stats {
        let mut s = std::mem::take(&mut self.stats);
        s.elements = self.h.elements.len();
        s.leaves = self.h.leaf_count();
        s.light_links = self
            .links
            .iter()
            .filter(|l| matches!(l.source, Source::Light(_)))
            .count();
        s.links = self.links.len() - s.light_links;
        s.shadow_rays = self.tr.rays.load(Ordering::Relaxed);
        s.interactions = self.tr.interactions.load(Ordering::Relaxed);
        s.radiance_scale = self.scale;
        s.element_bytes = (self.h.elements.len() * ELEMENT_BYTES) as u64;
        s.link_bytes = self.links.iter().map(link_bytes).sum::<usize>() as u64;
        s
    }
}
