//! The refine–gather–push-pull loop (seed §3.5), the frame-by-frame baseline, and the entry
//! point [`solve`].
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
use crate::output::{GatherLink, Part, Solution};
use crate::progress::Progress;
use crate::scene::Scene;
use crate::settings::{Method, Settings};
use crate::stats::Stats;
use crate::transport::{Clock, Transport};
use rayon::prelude::*;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// Where a link's light comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Another element.
    Element(ElemId),
    /// An analytic light (index in the scene).
    Light(u32),
}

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
        let max_level = settings.max_time_level.unwrap_or_else(|| {
            let mut l = 0u8;
            while (1usize << l) < fr.count {
                l += 1;
            }
            l
        });
        let mut solution = match settings.method {
            Method::SpaceTime => {
                let clock = Clock {
                    duration: fr.duration(),
                    fps: fr.fps,
                    fixed: None,
                    max_level,
                };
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
                    let clock = Clock {
                        duration: fr.duration(),
                        fps: fr.fps,
                        fixed: Some(fr.time(f)),
                        max_level: 0,
                    };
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
    let mut s = Solver {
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
    };
    s.run(frame_of)?;
    let stats = s.finish_stats();
    let gather_links = if settings.final_gather {
        s.gather_links()
    } else {
        Vec::new()
    };
    Ok((
        Part {
            transport: s.tr,
            hierarchy: s.h,
            gather_links,
            final_gather: settings.final_gather,
            gather_eps: settings.gather_tolerance * s.eps,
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
        self.eps = self.settings.threshold * self.scale;
        self.brightness = self.brightness_profile();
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
        Ok(())
    }

    /// Whether this solve starts from the root cluster (Settings::clustering and
    /// Settings::clustering_min_faces).
    fn clustered(&self) -> bool {
        let n = self.h.roots.len();
        self.settings.clustering && n > 1 && n >= self.settings.clustering_min_faces
    }

    /// Step 1: roots are already built; link lights and faces, and find the radiance scale.
    fn initial_links(&mut self) -> Result<()> {
        let n = self.h.roots.len();
        let mut links = Vec::new();
        for li in 0..self.tr.lights.len() {
            if self.tr.lights[li].dark {
                continue;
            }
            for r in 0..n {
                links.push(Link::new(self.h.roots[r], Source::Light(li as u32)));
            }
        }
        if self.clustered() {
            // Lazy clustering: the root cluster's self-link is the only surface link.
            self.clusters = Clusters::with_root(&self.tr, &self.h);
            self.clusters.update(&self.h);
            let root = crate::cluster::CLUSTER_BIT;
            links.push(Link::new(root, Source::Element(root)));
        }
        // Only faces that can ever be bright need to emit: any face reflects, unless black and dark.
        for k in 0..if self.clustered() { 0 } else { n } {
            for l in 0..n {
                let (rk, rl) = (self.h.roots[k], self.h.roots[l]);
                let pl = &self.tr.patches[self.h.get(rl).patch as usize];
                let pk = &self.tr.patches[self.h.get(rk).patch as usize];
                let emitter_dark =
                    pl.rho.iter().all(|v| *v == 0.0) && pl.emission.iter().all(|v| *v == 0.0);
                let receiver_black = pk.rho.iter().all(|v| *v == 0.0);
                if k == l || emitter_dark || receiver_black || self.tr.never_facing(&self.h, rk, rl)
                {
                    continue;
                }
                links.push(Link::new(rk, Source::Element(rl)));
            }
        }
        self.check_memory(&links)?;
        self.compute(&mut links, "linking")?;
        // Radiance scale: the brightest first-bounce reflected radiance (time mean) of any
        // face; the threshold ε is relative to it. Only if nothing is lit, the brightest emission.
        let mut first = vec![[0.0f64; 3]; self.h.elements.len()];
        for l in &links {
            let v = self.link_value(l);
            for (member, w) in self.link_targets(l) {
                let rho = self.rho[self.h.get(member).patch as usize];
                for ch in 0..3 {
                    first[member as usize][ch] += rho[ch] * w * v[ch][0];
                }
            }
        }
        if self.clustered() {
            // The initial cluster link says little about the first bounce: estimate it from
            // the brightest emissive faces (up to 64) with the analytic form factor from each
            // face's centre, without visibility.
            let t = self.tr.clock.mid(Interval::ROOT);
            let mut emitters: Vec<(f64, u32)> = self
                .h
                .roots
                .iter()
                .map(|&r| {
                    let e = self.h.get(r);
                    (
                        (0..3).map(|ch| e.emission[ch][0]).fold(0.0, f64::max) * e.area,
                        r,
                    )
                })
                .filter(|(p, _)| *p > 0.0)
                .collect();
            emitters.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            emitters.truncate(64);
            let placed: Vec<(crate::geometry::PlacedFace, u32)> = emitters
                .iter()
                .map(|(_, r)| (self.tr.place(self.h.get(*r).patch, t), *r))
                .collect();
            for &k in &self.h.roots {
                let ek = self.h.get(k);
                let fk = self.tr.place(ek.patch, t);
                let (p, nk) = fk.polygon(&ek.region);
                let x = p[..nk].iter().copied().sum::<glam::DVec3>() / nk as f64;
                let rho = self.rho[ek.patch as usize];
                for (fe, r) in &placed {
                    if *r == k {
                        continue;
                    }
                    let el = self.h.get(*r);
                    let (poly, n) = fe.polygon(&el.region);
                    let f = crate::geometry::point_to_polygon(
                        x,
                        fk.normal,
                        &poly[..n],
                        fe.normal,
                        self.tr.patches[el.patch as usize].two_sided,
                    );
                    for ch in 0..3 {
                        first[k as usize][ch] += rho[ch] * el.emission[ch][0] * f;
                    }
                }
            }
        }
        let mut scale = first.iter().flatten().copied().fold(0.0, f64::max);
        if scale <= 0.0 {
            scale = self
                .h
                .elements
                .iter()
                .flat_map(|e| e.emission.iter().map(|c| c[0].abs()))
                .fold(0.0, f64::max);
        }
        self.scale = scale;
        self.links = links;
        Ok(())
    }

    /// Compute transfers of new links in parallel (pure functions of the hierarchy).
    fn compute(&self, links: &mut [Link], label: &str) -> Result<()> {
        let tr = &self.tr;
        let h = &self.h;
        let total = links.len();
        let clusters = &self.clusters;
        let done = std::sync::atomic::AtomicUsize::new(0);
        let progress = self.progress;
        links.par_iter_mut().with_min_len(4).for_each(|l| {
            // Cancel promptly: once asked, the remaining links are skipped.
            if progress.is_cancelled() {
                return;
            }
            match l.source {
                Source::Element(e) if is_cluster(e) || is_cluster(l.receiver) => {
                    let t = tr.cluster_transfer(h, clusters, l.receiver, e, l.interval);
                    l.coef = t.matrix;
                    l.light_err = t.bound;
                    l.halves = t.halves.map(|v| v as f32);
                    l.control = t.cosines;
                    l.emit_w = t.emit_weights;
                    l.cluster_flags =
                        u8::from(t.near) * CLUSTER_NEAR + u8::from(t.constant) * CLUSTER_CONSTANT;
                }
                Source::Element(e) => {
                    let t = tr.element_transfer(h, l.receiver, e);
                    l.coef = t.matrix;
                    l.control = t.control;
                }
                Source::Light(li) => {
                    let t = tr.light_transfer(h, l.receiver, li as usize);
                    l.coef = t.vector;
                    l.light_err = t.max_err;
                    l.n_times = t.n_times as u8;
                    l.control = t.errors.iter().map(|v| *v as f32).collect();
                }
            }
            let n = done.fetch_add(1, Ordering::Relaxed) + 1;
            if n % 512 == 0 {
                progress.set_phase(format!("{label}: {n}/{total} links"));
            }
        });
        progress.check()
    }

    fn check_memory(&self, new_links: &[Link]) -> Result<()> {
        if let Some(budget) = self.settings.memory_budget_mb {
            let bytes = self.h.elements.len() * ELEMENT_BYTES
                + self.link_mem
                + new_links.iter().map(link_bytes).sum::<usize>();
            let mb = bytes as f64 / 1e6;
            if mb > budget {
                return Err(Error::MemoryBudget {
                    budget_mb: budget,
                    needed_mb: mb,
                    elements: self.h.elements.len(),
                    links: self.links.len() + new_links.len(),
                });
            }
        }
        Ok(())
    }

    /// What ε means over time (notes/time-resolution.md): the threshold is relative to the
    /// radiance scale, the brightest first-bounce radiance averaged over the animation, and at
    /// time τ also to how bright the scene is then,
    ///
    /// ε(τ) = ε · scale · clamp(P(τ) / P̄, 0.1, 1),
    ///
    /// P(τ) the light the scene emits at τ ([`Transport::emitted_power_at`]) and P̄ its mean over
    /// the frames. A frame at a tenth of the mean brightness is held to a tenth of the absolute
    /// error, as a frame-by-frame solve of that frame would be (its own scale is that much
    /// smaller); the floor keeps a light that switches off from refining the dark frames
    /// without end, and the cap keeps bright frames at the mean's error. One profile for the
    /// whole scene: a dim receiver of a ramping light beside a constant one gets the mixture's
    /// profile. Empty (ε(τ) = ε·scale exactly) when P is the same at every frame.
    fn brightness_profile(&self) -> Vec<f64> {
        let clock = &self.tr.clock;
        if clock.fixed.is_some() {
            return Vec::new();
        }
        let frames = (clock.duration * clock.fps).round().max(1.0) as usize;
        let areas: Vec<f64> = (0..self.tr.patches.len())
            .map(|p| {
                self.tr.region_area(
                    p as u32,
                    &crate::geometry::Region::whole(self.tr.patches[p].n as usize),
                    Interval::ROOT,
                )
            })
            .collect();
        let power: Vec<f64> = (0..frames)
            .map(|f| self.tr.emitted_power_at(f as f64 / clock.fps, &areas))
            .collect();
        if power.windows(2).all(|w| w[0] == w[1]) {
            return Vec::new();
        }
        let mean = power.iter().sum::<f64>() / frames as f64;
        if mean <= 0.0 {
            return Vec::new();
        }
        power.iter().map(|p| (p / mean).clamp(0.1, 1.0)).collect()
    }

    /// The brightness profile at time t, s(t) (linear between frames; 1 when the emitted
    /// light is constant): errors at t are divided by it ([`Self::brightness_profile`]).
    fn brightness_at(&self, t: f64) -> f64 {
        if self.brightness.is_empty() {
            return 1.0;
        }
        lerp_profile(&self.brightness, t * self.tr.clock.fps)
    }

    /// ε·scale times the mean of the brightness profile over `iv`: the threshold of a cluster
    /// link, whose control errors are not weighted per time. Exactly ε·scale when the
    /// emitted light is constant.
    fn eps_mean_over(&self, iv: Interval) -> f64 {
        if self.brightness.is_empty() {
            return self.eps;
        }
        let clock = &self.tr.clock;
        let times = clock.control_times(iv);
        let mean = times.iter().map(|&t| self.brightness_at(t)).sum::<f64>() / times.len() as f64;
        self.eps * mean
    }

    /// Errors `errs[c·nt + m]` at the nt control times of a link over `iv` (its interval's
    /// control times, or its middle when nt = 1) divided by the brightness profile at each
    /// time, and the factor by which that raised their largest magnitude (applied to a link's
    /// ‖e‖∞, whose channels the channel-summed errors do not separate). Unchanged, with factor
    /// 1 and without computing the times, when the emitted light is constant.
    fn weigh_in_time(&self, errs: &mut [f64], nt: usize, iv: Interval) -> f64 {
        if self.brightness.is_empty() || nt == 0 {
            return 1.0;
        }
        let clock = &self.tr.clock;
        let times = if nt > 1 {
            clock.control_times(iv)
        } else {
            vec![clock.mid(iv)]
        };
        if times.len() != nt {
            return 1.0;
        }
        let w: Vec<f64> = times.iter().map(|&t| 1.0 / self.brightness_at(t)).collect();
        let before = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        for (i, e) in errs.iter_mut().enumerate() {
            *e *= w[i % nt];
        }
        let after = errs.iter().fold(0.0f64, |m, e| m.max(e.abs()));
        if before > 0.0 {
            after / before
        } else {
            w.iter().copied().fold(1.0, f64::max)
        }
    }

    /// Whether surface links deliver time detail ([`crate::time_detail`]), with the
    /// per-receiver temporal budget ([`Self::refine_receiver_time`]) and the time fallback of
    /// light links at the area floor: when the light the scene emits changes over the clip
    /// (a non-empty brightness profile). Lights that move at constant power do not engage
    /// them yet: on SPOTS (100 frames) they took the solve from 2.8 s to 27 s
    /// (docs/algorithm.md, "Time detail").
    fn time_detail(&self) -> bool {
        !self.brightness.is_empty() && self.eps > 0.0 && self.tr.clock.fixed.is_none()
    }

    /// Whether receiver `k` can be refined in space no further: a leaf whose quarter would be
    /// under the area floor.
    fn stuck_in_space(&self, k: ElemId) -> bool {
        let el = self.h.get(k);
        el.children == Children::None && el.area / 4.0 < self.min_area
    }

    /// The oracle's verdict on a link with the current radiance. `share` is the link's part of
    /// what its receiver gathers (time mean, channel sum; 1 when unknown): the part of ε its
    /// emitter-spread bias may use.
    fn verdict(&self, l: &Link, share: f64) -> (Verdict, Option<[f32; 3]>) {
        let mut judged = None;
        let v = self.verdict_with(l, share, &mut judged);
        (v, judged)
    }

    /// [`Self::verdict`]; `judged` receives a cluster link's fresh control errors.
    fn verdict_with(&self, l: &Link, share: f64, judged: &mut Option<[f32; 3]>) -> Verdict {
        let eps = self.eps;
        if let Source::Element(e) = l.source {
            if is_cluster(e) || is_cluster(l.receiver) {
                // What ε means over time, for a cluster link: the profile's mean over it.
                let eps = self.eps_mean_over(l.interval);
                // Cluster links: bound ρ_max · B_max · g_max against ε (cluster module docs).
                let rho = if is_cluster(l.receiver) {
                    self.clusters.get(l.receiver).rho_max
                } else {
                    self.rho[self.h.get(l.receiver).patch as usize]
                        .iter()
                        .copied()
                        .fold(0.0, f64::max)
                };
                let b = if is_cluster(e) {
                    self.clusters.get(e).b_max
                } else {
                    (0..3).map(|ch| self.h.get(e).b[ch][0]).fold(0.0, f64::max)
                };
                // The bound holds the link's whole error, bias included: biases of one sign add
                // up over a receiver's links, so it is charged 1/share times (see below).
                let share = share.clamp(1e-6, 1.0);
                let err = rho * b * l.light_err;
                if !(err > eps * share || (err.is_nan() && b > 0.0)) {
                    return Verdict::Keep;
                }
                // Large enough to matter: judge the approximation itself where the cluster
                // transfer can be trusted to be evaluated (seed §3.4 applied to clusters, see
                // `cluster::control`), by what it delivers at control points and times against
                // the members' own transfers.
                let near = l.cluster_flags & CLUSTER_NEAR != 0 || l.receiver == e;
                if near && err <= eps {
                    // Near ends (the boxes closer than the emitter's radius): the bound is
                    // g_box, loose by construction; charged per link (charged 1/share times it
                    // refined every near link of ROBOTS: 8 frames, 132 k → 666 k links).
                    return Verdict::Keep;
                }
                if !near {
                    if l.cluster_flags & CLUSTER_JUDGED != 0 && l.judged[2] > 0.0 {
                        let [dev, mean, _] = l.judged.map(f64::from);
                        if b * (dev + mean) <= eps {
                            return Verdict::Keep;
                        }
                    }
                    let view = crate::cluster::control::ClusterLink {
                        receiver: l.receiver,
                        emitter: e,
                        interval: l.interval,
                        value: self.link_value(l),
                        shares: if is_cluster(l.receiver) {
                            &l.control
                        } else {
                            &[]
                        },
                        constant: l.cluster_flags & CLUSTER_CONSTANT != 0,
                    };
                    let e = crate::cluster::control::cluster_errors(
                        &self.tr,
                        &self.h,
                        &self.clusters,
                        &view,
                    );
                    // Charged like an element link's ‖e‖∞: the largest deviation from the mean
                    // error plus that mean (the link's bias on its receiver). (Charging the
                    // bias 1/share times, as the emitter-spread bias of element links, refined
                    // on the control points' sampling noise: on the 321-face room, 4× the time
                    // for no better agreement with a fine unclustered solve.)
                    let charged = e.max_deviation + e.mean.abs();
                    // A time split helps where the receiver then gets what the link delivers
                    // over each half on a basis over that half: a face (split in time as
                    // needed, `refine_cluster`). A cluster's members take the link's light on
                    // their bases over the whole animation, so there the link is split in space
                    // until its receivers are faces.
                    let v = match decide(charged, &e.errors, e.points, e.times, eps) {
                        Verdict::Time
                            if !self.tr.can_split_time(l.interval) || is_cluster(l.receiver) =>
                        {
                            Verdict::Space
                        }
                        v => v,
                    };
                    if v == Verdict::Keep && b > 0.0 {
                        *judged = Some([
                            (e.max_deviation / b) as f32,
                            (e.mean.abs() / b) as f32,
                            b as f32,
                        ]);
                    }
                    return v;
                }
                // Split in time where that alone lets one half of the interval pass (an end that
                // moves away, or comes close, during it): each half-interval cluster is bounded
                // by its own swept box (seed §3.3). Otherwise split in space. (Splitting in time
                // whenever one half's bound is below half the whole's did no better: SHELF over
                // 20 frames 48.6–58.5 CPU s against 54.2, ROBOTS over 40 frames 267 against 266.)
                let low = f64::from(l.halves[0].min(l.halves[1]));
                return if self.tr.can_split_time(l.interval) && rho * b * low <= eps {
                    Verdict::Time
                } else {
                    Verdict::Space
                };
            }
        }
        let ek = self.h.get(l.receiver);
        let rho = self.rho[ek.patch as usize];
        let order = self.h.order;
        match l.source {
            Source::Light(_) => {
                let nt = usize::from(l.n_times);
                let mut errs: Vec<f64> = l.control[..].iter().map(|v| f64::from(*v)).collect();
                let nc = errs.len() / nt.max(1);
                let light_err = l.light_err * self.weigh_in_time(&mut errs, nt, ek.interval);
                match decide(light_err, &errs, nc, nt, eps) {
                    Verdict::Space if self.time_detail() && self.stuck_in_space(l.receiver) => {
                        // At the area floor a space split is not possible, and the link would
                        // keep its whole interval: halve it in time where the error's part
                        // that varies in time alone exceeds ε (a light ramping under a shadow
                        // edge), a bounded fallback (oracle::temporal_part).
                        if self.tr.can_split_time(l.interval)
                            && crate::oracle::temporal_part(&errs, nc, nt) > eps
                        {
                            Verdict::Time
                        } else {
                            Verdict::Keep
                        }
                    }
                    v => v,
                }
            }
            Source::Element(e) => {
                let el = self.h.get(e);
                let clock = &self.tr.clock;
                let times = clock.control_times(ek.interval);
                let s_recv: Vec<f64> = times.iter().map(|t| clock.s(ek.interval, *t)).collect();
                let emit_at: Vec<[f64; 3]> =
                    times.iter().map(|t| self.fine_value(e, *t, 3)).collect();
                let nc = self.tr.control_points(&ek.region).len();
                let extra: Vec<[f64; 3]> = if self.time_detail()
                    && crate::time_detail::has_detail(&self.h, l.receiver, e)
                {
                    let leaves = crate::time_detail::time_leaves(&self.h, l.receiver);
                    times
                        .iter()
                        .map(|&t| {
                            crate::time_detail::deposit_mean_at(
                                &self.h,
                                l.receiver,
                                e,
                                l.coef[0][0],
                                t,
                                clock.duration,
                                &leaves,
                            )
                        })
                        .collect()
                } else {
                    Vec::new()
                };
                let (max_err, mut errs) = element_errors(
                    &l.coef, &el.b, &emit_at, rho, order, &l.control, nc, &s_recv, &extra,
                );
                let max_err = max_err * self.weigh_in_time(&mut errs, times.len(), ek.interval);
                // The direct value uses the emitter's mean radiance; where the emitter is already
                // subdivided, its children's spread bounds the error of that mean. Unlike the
                // variation over the receiver, that error is a bias with one sign for all of a
                // receiver's links (an emitter's brighter parts are, as a rule, the ones nearer
                // to what it lights, so the mean underestimates), so the receiver's links add
                // their biases up. ε is therefore shared out in proportion to what each link
                // carries: the spread is charged 1/share times, so the biases of a receiver's
                // links sum to at most ε (the test amounts to ρ·I_k·ΔB/B̄ > ε, the receiver's
                // irradiance times the emitter's relative spread). Charged once per link, the
                // Cornell ceiling, lit only indirectly, came out 17 % darker at the default ε
                // than at ε/25.
                let mut spread: f64 = 0.0;
                if let Children::Space(ids) = el.children {
                    for c in ids {
                        let bc = &self.h.get(c).b;
                        for ch in 0..3 {
                            spread = spread
                                .max(rho[ch] * l.coef[0][0] * (bc[ch][0] - el.b[ch][0]).abs());
                        }
                    }
                }
                let spread = spread / share.clamp(1e-6, 1.0);
                if spread > max_err && max_err + spread > eps {
                    return Verdict::Emitter;
                }
                decide(max_err + spread, &errs, nc, times.len(), eps)
            }
        }
    }

    /// Step 2: refine until the oracle accepts every link.
    fn refine_pass(&mut self) -> Result<bool> {
        let mut pending: Vec<usize> = (0..self.links.len()).collect();
        let mut changed = false;
        loop {
            self.progress.check()?;
            // What each element gathers over all its links (time mean, channel sum), and the
            // most it can gather at any time (largest channel, |Σᵢ vᵢ Φᵢ(s)| ≤ Σᵢ |vᵢ| √(2i+1)).
            let order = self.h.order;
            let mut gathered = vec![0.0f64; self.h.elements.len()];
            let mut peak = vec![0.0f64; self.h.elements.len()];
            for l in &self.links {
                let v = self.link_value(l);
                let c: f64 = (0..3).map(|ch| v[ch][0]).sum();
                let p = (0..3)
                    .map(|ch| {
                        (0..order)
                            .map(|i| v[ch][i].abs() * ((2 * i + 1) as f64).sqrt())
                            .sum::<f64>()
                    })
                    .fold(0.0, f64::max);
                for (m, w) in self.link_targets(l) {
                    gathered[m as usize] += w * c;
                    peak[m as usize] += w * p;
                }
            }
            // Transfer cutoff (Settings::transfer_cutoff): the links of a receiver whose whole
            // reflected radiance ρ·Σ_l |I_kl| stays below cutoff·ε at all times cannot err by
            // more than that together, and are kept as they are.
            let cutoff = self.settings.transfer_cutoff * self.eps;
            let verdicts: Vec<(Verdict, Option<[f32; 3]>)> = {
                let this = &*self;
                pending
                    .par_iter()
                    .with_min_len(16)
                    .map(|&i| {
                        let l = &this.links[i];
                        if cutoff > 0.0 && !is_cluster(l.receiver) {
                            let rho = this.rho[this.h.get(l.receiver).patch as usize];
                            let rho_max = rho.iter().copied().fold(0.0, f64::max);
                            if rho_max * peak[l.receiver as usize] < cutoff {
                                return (Verdict::Keep, None);
                            }
                        }
                        // The link's share of what its receiver gathers (for a cluster receiver,
                        // of what its members gather).
                        let v = this.link_value(l);
                        let mine = (0..3).map(|ch| v[ch][0]).sum::<f64>();
                        // For a link with a cluster end, what the receiving faces gather in
                        // all (pushed from their ancestors' links and pulled from their
                        // descendants' since the last push-pull: their reflected radiance over
                        // ρ) when that is more than the links landing on them carry.
                        let cluster_link = is_cluster(l.receiver)
                            || matches!(l.source, Source::Element(e) if is_cluster(e));
                        let (deposit, total) =
                            this.link_targets(l)
                                .iter()
                                .fold((0.0, 0.0), |(d, t), &(m, w)| {
                                    let mut g = gathered[m as usize];
                                    if cluster_link {
                                        g = g.max(this.irradiance_of(m));
                                    }
                                    (d + w * mine, t + g)
                                });
                        let share = if total > 0.0 { deposit / total } else { 1.0 };
                        this.verdict(l, share)
                    })
                    .collect()
            };
            self.stats.oracle_calls += pending.len() as u64;
            let mut dead = vec![false; self.links.len()];
            let mut fresh: Vec<Link> = Vec::new();
            for (&i, (v, judged)) in pending.iter().zip(&verdicts) {
                if let Some(j) = judged {
                    self.links[i].judged = *j;
                    self.links[i].cluster_flags |= CLUSTER_JUDGED;
                }
                if *v == Verdict::Keep {
                    continue;
                }
                let (recv, src) = (self.links[i].receiver, self.links[i].source);
                // A space verdict never falls back to time: errors that do not vary in time are
                // not reduced by a time split (and a static scene must never split in time).
                let cluster_link =
                    is_cluster(recv) || matches!(src, Source::Element(e) if is_cluster(e));
                let out = if cluster_link {
                    let iv = self.links[i].interval;
                    Some(self.refine_cluster(recv, src, iv, *v == Verdict::Time))
                } else {
                    match v {
                        Verdict::Time => self
                            .refine_time(recv, src)
                            .or_else(|| self.refine_space(recv, src, false)),
                        Verdict::Emitter => self.refine_space(recv, src, true),
                        _ => self.refine_space(recv, src, false),
                    }
                    .map(|new| new.into_iter().map(|(r, s)| Link::new(r, s)).collect())
                };
                if let Some(new) = out {
                    dead[i] = true;
                    fresh.extend(new);
                }
            }
            // Links stay at space leaves of their receivers: a link whose receiver was split in
            // space moves to the four children, so that every element's links are computed over
            // that element itself and a closed uniform enclosure stays exact at any threshold.
            let split: Vec<bool> = self
                .h
                .elements
                .iter()
                .map(|e| matches!(e.children, Children::Space(_)))
                .collect();
            for (i, l) in self.links.iter().enumerate() {
                if !dead[i] && !is_cluster(l.receiver) && split[l.receiver as usize] {
                    dead[i] = true;
                    fresh.push(l.renewed(l.receiver));
                }
            }
            let fresh = self.descend_space(fresh);
            if fresh.is_empty() {
                break;
            }
            changed = true;
            let mut fresh = fresh;
            self.check_memory(&fresh)?;
            self.compute(&mut fresh, "refining")?;
            let mut idx = 0;
            self.links.retain(|_| {
                let keep = !dead[idx];
                idx += 1;
                keep
            });
            let start = self.links.len();
            self.links.extend(fresh);
            self.link_mem = self.links.iter().map(link_bytes).sum();
            pending = (start..self.links.len()).collect();
        }
        if self.refine_receiver_time() {
            changed = true;
        }
        Ok(changed)
    }

    /// The temporal error budget of each receiver (notes/time-resolution.md): a receiver's
    /// element links deliver their emitters' time detail at the resolution of its time leaves
    /// ([`crate::time_detail`]); what a time leaf n cannot hold is, at control times τ in T_n,
    ///
    /// e_n(τ) = ρ Σ_links ḡ_l (B_l(τ) − E_l(T_n)(τ))
    ///
    /// (B_l(τ) from the finest levels of the emitter's subtree). These errors share a sign
    /// across the receiver's links (a ramping light brightens every emitter at once), so they
    /// are summed per receiver rather than charged link by link, and a time leaf whose
    /// ‖e_n‖∞ exceeds ε is halved, until none does or the time floor is reached. Returns
    /// whether a leaf was split. Links are not changed; only where their light lands.
    fn refine_receiver_time(&mut self) -> bool {
        if !self.time_detail() {
            return false;
        }
        // Whether each element's subtree is split in time (children come after their
        // parents, so one pass from the end fills it).
        let mut timed = vec![false; self.h.elements.len()];
        for i in (0..self.h.elements.len()).rev() {
            timed[i] = match self.h.elements[i].children {
                Children::Time(_) => true,
                Children::Space(ids) => ids.iter().any(|&c| timed[c as usize]),
                Children::None => false,
            };
        }
        let mut by_recv: std::collections::BTreeMap<ElemId, Vec<(ElemId, f64)>> =
            std::collections::BTreeMap::new();
        for l in &self.links {
            if let Source::Element(e) = l.source {
                if is_cluster(e) || is_cluster(l.receiver) || l.coef[0][0] == 0.0 {
                    continue;
                }
                let (tk, tl) = (self.h.get(l.receiver).interval, self.h.get(e).interval);
                if tk.within(tl) && timed[e as usize] {
                    by_recv
                        .entry(l.receiver)
                        .or_default()
                        .push((e, l.coef[0][0]));
                }
            }
        }
        if by_recv.is_empty() {
            return false;
        }
        let receivers: Vec<(ElemId, Vec<(ElemId, f64)>)> = by_recv.into_iter().collect();
        let mut changed = false;
        loop {
            let this = &*self;
            let mut split: Vec<ElemId> = receivers
                .par_iter()
                .with_min_len(8)
                .flat_map_iter(|(k, links)| {
                    crate::time_detail::time_leaves(&this.h, *k)
                        .into_iter()
                        .filter(|&n| {
                            this.tr.can_split_time(this.h.get(n).interval)
                                && this.leaf_time_error(n, links) > this.eps
                        })
                        .collect::<Vec<_>>()
                })
                .collect();
            // A time leaf split in space (none of its descendants split in time) is halved
            // by halving each of its leaves; receivers nested in time share leaves.
            let mut leaves = Vec::new();
            for n in split.drain(..) {
                let mut stack = vec![n];
                while let Some(x) = stack.pop() {
                    match self.h.get(x).children {
                        Children::None => leaves.push(x),
                        Children::Space(ids) => stack.extend(ids),
                        Children::Time(_) => {}
                    }
                }
            }
            leaves.sort_unstable();
            leaves.dedup();
            if leaves.is_empty() {
                break;
            }
            for n in leaves {
                self.split_time(n);
                changed = true;
            }
        }
        changed
    }

    /// ‖e_n‖∞ of [`Self::refine_receiver_time`] for time leaf `n` of a receiver with element
    /// links `links` (emitter, mean factor ḡ).
    fn leaf_time_error(&self, n: ElemId, links: &[(ElemId, f64)]) -> f64 {
        let el = self.h.get(n);
        let rho = self.rho[el.patch as usize];
        let clock = &self.tr.clock;
        let over: Vec<Rgb> = links
            .iter()
            .map(|&(l, _)| crate::time_detail::emitter_over(&self.h, l, el.interval))
            .collect();
        let mut worst: f64 = 0.0;
        for tau in clock.control_times(el.interval) {
            let s = clock.s(el.interval, tau);
            let mut e = [0.0; 3];
            for (&(l, g), ov) in links.iter().zip(&over) {
                // Read as deep as the deposits read (else detail they never deliver keeps
                // the leaf splitting down to the time floor).
                let fine = self.fine_value(l, tau, crate::time_detail::SPACE_DEPTH);
                for ch in 0..3 {
                    e[ch] += g * (fine[ch] - crate::basis::eval(&ov[ch], self.h.order, s));
                }
            }
            let w = 1.0 / self.brightness_at(tau);
            for ch in 0..3 {
                worst = worst.max(w * (rho[ch] * e[ch]).abs());
            }
        }
        worst
    }

    /// Faces whose emission changes over time get their own time refinement: an element is
    /// halved while its projected emission differs from the emission track at the oracle's
    /// control times by more than the threshold times the face's brightest emission. (No link
    /// oracle would see this error: it lies in the emitter's own coefficients.)
    fn refine_emission(&mut self) {
        if self.tr.clock.fixed.is_some() {
            return;
        }
        let order = self.h.order;
        for r in 0..self.h.roots.len() {
            let root = self.h.roots[r];
            let patch = self.h.get(root).patch;
            let obj = self.tr.patches[patch as usize].object as usize;
            if self.tr.objects[obj].emission_scale.len() <= 1
                || self.tr.patches[patch as usize]
                    .emission
                    .iter()
                    .all(|v| *v == 0.0)
            {
                continue;
            }
            let peak = self.tr.objects[obj]
                .emission_scale
                .iter()
                .copied()
                .fold(0.0, f64::max)
                * self.tr.patches[patch as usize]
                    .emission
                    .iter()
                    .copied()
                    .fold(0.0, f64::max);
            let mut stack = vec![root];
            while let Some(e) = stack.pop() {
                let iv = self.h.get(e).interval;
                let err = self
                    .tr
                    .clock
                    .control_times(iv)
                    .iter()
                    .map(|&t| {
                        let want = self.tr.emission_at(patch, t);
                        let s = self.tr.clock.s(iv, t);
                        (0..3)
                            .map(|ch| {
                                (crate::basis::eval(&self.h.get(e).emission[ch], order, s)
                                    - want[ch])
                                    .abs()
                            })
                            .fold(0.0, f64::max)
                    })
                    .fold(0.0, f64::max);
                if err > self.settings.threshold * peak && self.tr.can_split_time(iv) {
                    let kids = self.split_time(e);
                    for c in kids {
                        let el = &mut self.h.elements[c as usize];
                        el.b = el.emission;
                        stack.push(c);
                    }
                }
            }
        }
    }

    /// Whether two nodes lie in one plane, facing the same way, and move together: a floor's
    /// parts never light each other (the faces' own test is `Transport::never_facing`).
    fn coplanar(&self, a: u32, b: u32) -> bool {
        use crate::cluster::Plane;
        let plane = |id: u32| -> Option<(Plane, f64)> {
            if is_cluster(id) {
                let c = self.clusters.get(id);
                c.plane.map(|p| (p, (c.hi - c.lo).length()))
            } else {
                Some(Plane::of_element(&self.tr, &self.h, id))
            }
        };
        match (plane(a), plane(b)) {
            (Some((pa, sa)), Some((pb, sb))) => {
                let two_sided = |id: u32| {
                    let faces: Vec<ElemId> = if is_cluster(id) {
                        self.clusters.get(id).members.clone()
                    } else {
                        vec![id]
                    };
                    faces
                        .iter()
                        .any(|&m| self.tr.patches[self.h.get(m).patch as usize].two_sided)
                };
                pa.same(&pb, sa.max(sb)) && !two_sided(a) && !two_sided(b)
            }
            _ => false,
        }
    }

    /// What element `e` gathers in all, from its radiance: Σ_c (B_c − Lₑ_c)/ρ_c over the
    /// channels with ρ_c > 0 (time means; the units of a link's gathered value).
    fn irradiance_of(&self, e: ElemId) -> f64 {
        let el = self.h.get(e);
        let rho = self.rho[el.patch as usize];
        (0..3)
            .filter(|&ch| rho[ch] > 0.0)
            .map(|ch| ((el.b[ch][0] - el.emission[ch][0]) / rho[ch]).max(0.0))
            .sum()
    }

    /// Whether every face of a node (a cluster or an element) has ρ = 0.
    fn node_black(&self, id: u32) -> bool {
        let black = |e: ElemId| {
            self.tr.patches[self.h.get(e).patch as usize]
                .rho
                .iter()
                .all(|v| *v == 0.0)
        };
        if is_cluster(id) {
            self.clusters.get(id).members.iter().all(|&m| black(m))
        } else {
            black(id)
        }
    }

    /// Whether no face of a node can ever send light: ρ = 0 and no emission.
    fn node_dark(&self, id: u32) -> bool {
        let dark = |e: ElemId| {
            let p = &self.tr.patches[self.h.get(e).patch as usize];
            p.rho.iter().all(|v| *v == 0.0) && p.emission.iter().all(|v| *v == 0.0)
        };
        if is_cluster(id) {
            self.clusters.get(id).members.iter().all(|&m| dark(m))
        } else {
            dark(id)
        }
    }

    /// Whether a face-to-face link can carry light at all (see `initial_links`).
    fn surface_pair_ok(&self, k: ElemId, l: ElemId) -> bool {
        let (pk, pl) = (
            &self.tr.patches[self.h.get(k).patch as usize],
            &self.tr.patches[self.h.get(l).patch as usize],
        );
        let emitter_dark =
            pl.rho.iter().all(|v| *v == 0.0) && pl.emission.iter().all(|v| *v == 0.0);
        let receiver_black = pk.rho.iter().all(|v| *v == 0.0);
        k != l && !emitter_dark && !receiver_black && !self.tr.never_facing(&self.h, k, l)
    }

    /// Refine a link with a cluster end over `iv`: in time, the same ends over each half of
    /// `iv`; in space, split the larger cluster (lazily, by its box over `iv`) and link the parts
    /// over `iv`. Where both ends are then faces, the link becomes an element link whose
    /// receiver covers exactly `iv` (the face's elements over `iv`, split in time as needed:
    /// the contained surface duplicated over each half-interval, seed §3.3).
    fn refine_cluster(&mut self, k: u32, src: Source, iv: Interval, time: bool) -> Vec<Link> {
        let Source::Element(l) = src else {
            return Vec::new();
        };
        if time {
            self.stats.cluster_time_splits += 1;
            let mut out = Vec::new();
            for c in iv.children() {
                if is_cluster(k) {
                    out.push(Link {
                        interval: c,
                        ..Link::new(k, src)
                    });
                } else {
                    // A face receiver is taken over each half (split in time as needed), so
                    // that what the link delivers over the half lands on a basis over the half.
                    for r in self.receivers_over(k, c) {
                        out.push(Link {
                            interval: c,
                            ..Link::new(r, src)
                        });
                    }
                }
            }
            return out;
        }
        let mut pairs = Vec::new();
        let push = |s: &Self, a: u32, b: u32, out: &mut Vec<(u32, u32)>| {
            if a == b && !is_cluster(a) {
                return;
            }
            if !is_cluster(a) && !is_cluster(b) && !s.surface_pair_ok(a, b) {
                return;
            }
            // A receiver that reflects nothing, or an emitter that can never send light (black
            // and not emitting), carries no light: no link, as between faces.
            if s.node_black(a) || s.node_dark(b) || s.coplanar(a, b) {
                return;
            }
            out.push((a, b));
        };
        if k == l {
            let kids = self.clusters.split(k, &self.tr, &self.h);
            for &a in &kids {
                for &b in &kids {
                    push(self, a, b, &mut pairs);
                }
            }
        } else if is_cluster(k)
            && (!is_cluster(l)
                || self.clusters.radius_over(k, &self.tr, iv)
                    >= self.clusters.radius_over(l, &self.tr, iv))
        {
            for c in self.clusters.split(k, &self.tr, &self.h) {
                push(self, c, l, &mut pairs);
            }
        } else {
            for c in self.clusters.split(l, &self.tr, &self.h) {
                push(self, k, c, &mut pairs);
            }
        }
        let mut out = Vec::with_capacity(pairs.len());
        for (a, b) in pairs {
            if is_cluster(a) || is_cluster(b) {
                out.push(Link {
                    interval: iv,
                    ..Link::new(a, Source::Element(b))
                });
            } else {
                for r in self.receivers_over(a, iv) {
                    out.push(Link::new(r, Source::Element(b)));
                }
            }
        }
        out
    }

    /// The elements of `e`'s subtree over exactly `iv` (⊆ e's interval) that together cover
    /// e's region: time children towards `iv` (leaves are split in time as needed), every space
    /// child on the way.
    fn receivers_over(&mut self, e: ElemId, iv: Interval) -> Vec<ElemId> {
        let mut out = Vec::new();
        let mut stack = vec![e];
        while let Some(x) = stack.pop() {
            let ix = self.h.get(x).interval;
            if ix == iv || !iv.within(ix) {
                out.push(x);
                continue;
            }
            match self.h.get(x).children {
                Children::Space(ids) => stack.extend(ids.iter().rev()),
                Children::Time(ids) => {
                    stack.extend(
                        ids.into_iter()
                            .filter(|&c| iv.within(self.h.get(c).interval)),
                    );
                }
                Children::None => {
                    if self.tr.can_split_time(ix) {
                        let kids = self.split_time(x);
                        stack.extend(
                            kids.into_iter()
                                .filter(|&c| iv.within(self.h.get(c).interval)),
                        );
                    } else {
                        out.push(x);
                    }
                }
            }
        }
        out
    }

    /// Radiance of element `id` at time t from the finest levels of its subtree: time children
    /// by the child holding t, space children by their area-weighted mean, down to `depth`
    /// levels (space levels only, when time detail is on).
    fn fine_value(&self, id: ElemId, t: f64, depth: u32) -> [f64; 3] {
        let el = self.h.get(id);
        match el.children {
            // With time detail on (Self::time_detail), time splits do not count against the
            // depth: an emitter split three times in space before its time splits looked
            // constant in time (notes/time-resolution.md). Without, as before (SPOTS stays
            // bit-identical; counting them not took it from 3.7 s to 4.6 s).
            Children::Time(ids) if self.time_detail() || depth > 0 => self.fine_value(
                ids[el.interval.child_of(t, self.tr.clock.duration)],
                t,
                if self.time_detail() { depth } else { depth - 1 },
            ),
            Children::Space(ids) if depth > 0 => {
                let mut out = [0.0; 3];
                let mut area = 0.0;
                for c in ids {
                    let a = self.h.get(c).area;
                    let v = self.fine_value(c, t, depth - 1);
                    for ch in 0..3 {
                        out[ch] += a * v[ch];
                    }
                    area += a;
                }
                out.map(|v| if area > 0.0 { v / area } else { 0.0 })
            }
            _ => self.tr.eval(&self.h, id, t),
        }
    }

    /// Replace links whose receiver has space children by links to those children (recursively).
    fn descend_space(&self, links: Vec<Link>) -> Vec<Link> {
        let mut out = Vec::with_capacity(links.len());
        let mut stack: Vec<Link> = links.into_iter().rev().collect();
        while let Some(l) = stack.pop() {
            if is_cluster(l.receiver) {
                out.push(l);
                continue;
            }
            match self.h.get(l.receiver).children {
                Children::Space(ids) => {
                    for c in ids.iter().rev() {
                        stack.push(l.renewed(*c));
                    }
                }
                _ => out.push(l),
            }
        }
        out
    }

    fn split_space(&mut self, e: ElemId) -> [ElemId; 4] {
        self.stats.space_splits += 1;
        let patch = self.h.get(e).patch;
        let iv = self.h.get(e).interval;
        let tr = &self.tr;
        self.h.split_space(e, |r| tr.region_area(patch, r, iv))
    }

    fn split_time(&mut self, e: ElemId) -> [ElemId; 2] {
        self.stats.time_splits += 1;
        let patch = self.h.get(e).patch;
        let tr = &self.tr;
        self.h.split_time(e, |iv| tr.emission(patch, iv))
    }

    /// Children of an element for refining a link at it as a receiver; creates them (of `kind`)
    /// if the element is a leaf and the floors allow.
    fn receiver_children(&mut self, k: ElemId, time: bool) -> Option<Vec<ElemId>> {
        match self.h.get(k).children {
            Children::Space(ids) => Some(ids.to_vec()),
            Children::Time(ids) => Some(ids.to_vec()),
            Children::None => {
                let el = self.h.get(k);
                if time {
                    if self.tr.can_split_time(el.interval) {
                        Some(self.split_time(k).to_vec())
                    } else {
                        None
                    }
                } else if el.area / 4.0 >= self.min_area {
                    Some(self.split_space(k).to_vec())
                } else {
                    None
                }
            }
        }
    }

    fn refine_time(&mut self, k: ElemId, src: Source) -> Option<Vec<(ElemId, Source)>> {
        let tk = self.h.get(k).interval;
        if let Source::Element(l) = src {
            let tl = self.h.get(l).interval;
            if tk != tl {
                // The emitter is longer: move to its child over T_k (splitting it if needed).
                let kids = match self.h.get(l).children {
                    Children::None => self.split_time(l).to_vec(),
                    Children::Time(ids) => ids.to_vec(),
                    Children::Space(ids) => {
                        return Some(ids.iter().map(|&c| (k, Source::Element(c))).collect())
                    }
                };
                let c = kids
                    .into_iter()
                    .find(|&c| tk.within(self.h.get(c).interval))?;
                return Some(vec![(k, Source::Element(c))]);
            }
        }
        let kids = self.receiver_children(k, true)?;
        Some(kids.into_iter().map(|c| (c, src)).collect())
    }

    fn refine_space(
        &mut self,
        k: ElemId,
        src: Source,
        emitter_first: bool,
    ) -> Option<Vec<(ElemId, Source)>> {
        let recv_first = match src {
            Source::Light(_) => true,
            Source::Element(l) => !emitter_first && self.h.get(k).area >= self.h.get(l).area,
        };
        let try_recv = |s: &mut Self| {
            s.receiver_children(k, false)
                .map(|kids| kids.into_iter().map(|c| (c, src)).collect::<Vec<_>>())
        };
        let try_emit = |s: &mut Self| -> Option<Vec<(ElemId, Source)>> {
            let Source::Element(l) = src else { return None };
            let tk = s.h.get(k).interval;
            let tl = s.h.get(l).interval;
            let kids: Vec<ElemId> = match s.h.get(l).children {
                Children::Space(ids) => ids.to_vec(),
                Children::Time(ids) => {
                    if tk == tl {
                        return None;
                    }
                    ids.iter()
                        .copied()
                        .filter(|&c| tk.within(s.h.get(c).interval))
                        .collect()
                }
                Children::None => {
                    if s.h.get(l).area / 4.0 >= s.min_area {
                        s.split_space(l).to_vec()
                    } else {
                        return None;
                    }
                }
            };
            Some(kids.into_iter().map(|c| (k, Source::Element(c))).collect())
        };
        if recv_first {
            try_recv(self).or_else(|| try_emit(self))
        } else {
            try_emit(self).or_else(|| try_recv(self))
        }
    }

    /// Radiance coefficients of a link's source times its matrix: what the receiver gathers
    /// (before the per-member cosines of a cluster receiver).
    fn link_value(&self, l: &Link) -> Rgb {
        let order = self.h.order;
        match l.source {
            Source::Light(_) => l.coef,
            Source::Element(e) if is_cluster(e) => {
                // Delayed pull: the members' radiance mixed by their weights, B̃ = Σ_j ŵ_j B_j
                // (ŵ_j = w_j / Σ w, coefficient by coefficient), then carried by the link's
                // matrix, which holds the time dependence of the total factor over the link's
                // interval.
                let mut mix = ZERO;
                let total: f64 = l.emit_w.iter().map(|w| f64::from(*w)).sum();
                if total <= 0.0 {
                    return ZERO;
                }
                for (m, w) in self.clusters.get(e).members.iter().zip(&l.emit_w) {
                    let b = &self.h.get(*m).b;
                    let w = f64::from(*w) / total;
                    for ch in 0..3 {
                        for i in 0..order {
                            mix[ch][i] += w * b[ch][i];
                        }
                    }
                }
                let mut out = ZERO;
                for ch in 0..3 {
                    for i in 0..order {
                        out[ch][i] = (0..order).map(|j| l.coef[i][j] * mix[ch][j]).sum();
                    }
                }
                out
            }
            Source::Element(e) => {
                let b = &self.h.get(e).b;
                let mut out = ZERO;
                for ch in 0..3 {
                    for i in 0..order {
                        out[ch][i] = (0..order).map(|j| l.coef[i][j] * b[ch][j]).sum();
                    }
                }
                out
            }
        }
    }

    /// The elements a link deposits on, with weights: the receiver itself, or each member of a
    /// receiving cluster with its cosine (immediate push).
    fn link_targets(&self, l: &Link) -> Vec<(ElemId, f64)> {
        if is_cluster(l.receiver) {
            let c = self.clusters.get(l.receiver);
            c.members
                .iter()
                .zip(&l.control)
                .map(|(m, w)| (*m, f64::from(*w)))
                .collect()
        } else {
            vec![(l.receiver, 1.0)]
        }
    }

    /// Step 3: I_k = Σ_l I_kl·B_l (and light vectors), summed in link order.
    fn gather(&mut self) {
        let order = self.h.order;
        let this = &*self;
        let contrib: Vec<Rgb> = this
            .links
            .par_iter()
            .with_min_len(64)
            .map(|l| this.link_value(l))
            .collect();
        for e in &mut self.h.elements {
            e.gathered = ZERO;
        }
        for (l, c) in self.links.iter().zip(contrib) {
            if is_cluster(l.receiver) {
                let members = &self.clusters.get(l.receiver).members;
                for (m, w) in members.iter().zip(&l.control) {
                    let g = &mut self.h.elements[*m as usize].gathered;
                    let w = f64::from(*w);
                    for ch in 0..3 {
                        for i in 0..order {
                            g[ch][i] += w * c[ch][i];
                        }
                    }
                }
            } else {
                let g = &mut self.h.elements[l.receiver as usize].gathered;
                for ch in 0..3 {
                    for i in 0..order {
                        g[ch][i] += c[ch][i];
                    }
                }
            }
        }
        // Time detail (crate::time_detail): each element link also deposits its emitter's
        // detail over the time leaves of its receiver; computed in parallel, added in link
        // order.
        let this = &*self;
        let time_detail = self.time_detail();
        let detail: Vec<Vec<(ElemId, Rgb)>> = this
            .links
            .par_iter()
            .with_min_len(64)
            .map(|l| match l.source {
                Source::Element(e)
                    if !is_cluster(e)
                        && !is_cluster(l.receiver)
                        && time_detail
                        && crate::time_detail::has_detail(&this.h, l.receiver, e) =>
                {
                    crate::time_detail::deposits(&this.h, l.receiver, e, l.coef[0][0])
                }
                _ => Vec::new(),
            })
            .collect();
        for d in detail {
            for (n, v) in d {
                let g = &mut self.h.elements[n as usize].gathered;
                for ch in 0..3 {
                    for i in 0..order {
                        g[ch][i] += v[ch][i];
                    }
                }
            }
        }
    }

    /// Step 4: push-pull every face's tree; returns the largest change of a radiance coefficient.
    fn push_pull(&mut self) -> f64 {
        let h = &self.h;
        let rho = &self.rho;
        let updates: Vec<Vec<(ElemId, Rgb)>> = h
            .roots
            .par_iter()
            .map(|&r| {
                let mut out = Vec::new();
                h.push_pull(r, &ZERO, rho[h.get(r).patch as usize], &mut out);
                out
            })
            .collect();
        let order = self.h.order;
        let mut delta: f64 = 0.0;
        for u in updates {
            for (id, b) in u {
                let e = &mut self.h.elements[id as usize];
                for ch in 0..3 {
                    for i in 0..order {
                        delta = delta.max((b[ch][i] - e.b[ch][i]).abs());
                    }
                }
                e.b = b;
            }
        }
        self.clusters.update(&self.h);
        delta
    }

    /// The links a final gather re-evaluates at points: element and light links between faces
    /// (not clusters), with their gathered value over the receiver, sorted by receiver.
    fn gather_links(&self) -> Vec<GatherLink> {
        let mut out: Vec<GatherLink> = self
            .links
            .iter()
            .filter(|l| {
                !is_cluster(l.receiver) && !matches!(l.source, Source::Element(e) if is_cluster(e))
            })
            .map(|l| GatherLink {
                receiver: l.receiver,
                source: l.source,
                value: self.link_value(l),
                g: match l.source {
                    Source::Element(_) => l.coef[0][0],
                    Source::Light(_) => 0.0,
                },
            })
            .collect();
        // Stable: links of one receiver keep their order, so sums are deterministic.
        out.sort_by_key(|g| g.receiver);
        out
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
