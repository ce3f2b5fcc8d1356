//! Solver settings, their presets and their validation.

use crate::basis::MAX_ORDER;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which algorithm solves the animation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Space-time hierarchical radiosity over the whole animation (the seed's method).
    #[default]
    SpaceTime,
    /// The same engine solving each frame alone, as a static problem at its time (the baseline).
    FrameByFrame,
}

/// Everything that controls a solve. `Settings::default()` is the "default quality" preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    /// Space-time or frame-by-frame.
    pub method: Method,
    /// Order L of the time basis: 1 (box/Haar), 2 (M2, linear), 3 (quadratic).
    pub order: usize,
    /// Refinement threshold ε, relative to the scene's radiance scale (seed §3.4).
    pub threshold: f64,
    /// Smallest element area as a fraction of the scene's total area.
    pub min_area_fraction: f64,
    /// Links of a receiver whose whole reflected radiance ρ·Σ_l|I_kl| (over all its links, at
    /// any time) stays below this fraction of ε·scale are never refined: together they cannot
    /// err by more. 0 (the default) turns the cutoff off.
    pub transfer_cutoff: f64,
    /// Largest number of refine–gather–push-pull iterations.
    pub max_iterations: usize,
    /// Stop when the largest change of radiance in an iteration is below this fraction of the
    /// radiance scale.
    pub tolerance: f64,
    /// Gauss points per side on the receiver for interaction matrices.
    pub space_points: usize,
    /// Gauss points in time per interaction (0 = 2L, an even rule whose nodes avoid the midpoint).
    pub time_points: usize,
    /// Shadow-ray sample points per side on the emitter for the visibility fraction.
    pub visibility_points: usize,
    /// Worker threads (0 = all cores).
    pub threads: usize,
    /// Vertices are averaged across faces whose normals are within this angle (radians).
    pub smoothing_angle: f64,
    /// Deepest time level (None = the smallest level whose intervals are at most one frame).
    pub max_time_level: Option<u8>,
    /// Stop with an error before the solve's estimated memory exceeds this many megabytes.
    pub memory_budget_mb: Option<f64>,
    /// Lazy clustering (seed §3.3, §3.5): start from the root cluster's self-link instead of
    /// linking every pair of faces (O(n²) initial links). On by default; off reproduces the
    /// face-level solver (the closed-form tests use it, see docs/algorithm.md).
    pub clustering: bool,
    /// Clustering applies only to scenes with at least this many faces: below, linking every
    /// pair of faces is cheap and the face-level solver is the more accurate (clustered links
    /// carry up to ε·scale each; on the Cornell box their sum darkens indirect light by up to
    /// 14 % — docs/algorithm.md). 0 clusters every scene.
    pub clustering_min_faces: usize,
    /// Compute links whose kernel cannot change over their interval once, at one time
    /// (DESIGN.md §5). Only turned off to measure what it saves.
    pub skip_constant_kernels: bool,
    /// Skip shadow rays that no geometry can block, found by shaft culling (DESIGN.md §5); the
    /// results are identical either way. Only turned off to measure what it saves.
    pub shaft_culling: bool,
    /// Keep the element and light links after the solve so that radiance can be evaluated at
    /// output points by a final gather ([`crate::Solution::gathered_at`]): every link of a
    /// point's leaf and of its ancestors is evaluated at the point itself instead of over the
    /// element. Costs the links' memory (≈ 90 bytes each) until the solution is dropped.
    pub final_gather: bool,
    /// How far the final gather descends into an emitter's refined subtree, as a fraction of
    /// the absolute threshold ε·scale: an emitter element is read as its mean where
    /// ρ F(x → element) ΔB ≤ this × ε·scale (ΔB: how far its children stray from the mean),
    /// and through its children otherwise ([`crate::transport::Transport::point_from_subtree`]).
    /// 0 reads every emitter down to its leaves; a huge value reads each link's emitter as its
    /// mean.
    pub gather_tolerance: f64,
    /// The final gather reads a leaf emitter close to the gathered point with its shape:
    /// bilinear through the radiance its own links deliver at its quarters' centres, about its
    /// mean ([`crate::transport::Transport::point_from_subtree`]), where the kernel from the
    /// point is uneven over it (a room's corners and contact edges). It brings the Add Shader
    /// parity room from 1.022 to 1.008 of Cycles; the lit room's 24-frame final-gather solve
    /// takes 1.1–1.5× as long with it (docs/algorithm.md). Off by default here; the Blender add-on turns it on with its
    /// final gather.
    pub leaf_shapes: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            method: Method::SpaceTime,
            order: 2,
            threshold: 0.05,
            min_area_fraction: 2e-4,
            transfer_cutoff: 0.0,
            max_iterations: 200,
            tolerance: 1e-4,
            space_points: 3,
            time_points: 0,
            visibility_points: 2,
            threads: 0,
            smoothing_angle: 30f64.to_radians(),
            max_time_level: None,
            memory_budget_mb: None,
            clustering: true,
            clustering_min_faces: 1000,
            skip_constant_kernels: true,
            shaft_culling: true,
            final_gather: false,
            gather_tolerance: 0.01,
            leaf_shapes: false,
        }
    }
}

impl Settings {
    /// Quick look: coarse threshold and floors.
    #[must_use]
    pub fn preview() -> Self {
        Settings {
            threshold: 0.15,
            min_area_fraction: 1e-3,
            ..Settings::default()
        }
    }

    /// Final quality: fine threshold and floors.
    #[must_use]
    pub fn production() -> Self {
        Settings {
            threshold: 0.02,
            min_area_fraction: 5e-5,
            ..Settings::default()
        }
    }

    /// The time Gauss rule size actually used.
    #[must_use]
    pub fn time_points_used(&self) -> usize {
        if self.time_points == 0 {
            2 * self.order
        } else {
            self.time_points
        }
    }

    /// Check every value's range.
    ///
    /// # Errors
    /// [`Error::InvalidSettings`] naming the first bad setting.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &str, value: String, reason: &str| {
            Err(Error::InvalidSettings {
                name: name.into(),
                value,
                reason: reason.into(),
            })
        };
        if !(1..=MAX_ORDER).contains(&self.order) {
            return bad("order", self.order.to_string(), "must be 1, 2 or 3");
        }
        if !(self.threshold.is_finite() && self.threshold > 0.0 && self.threshold < 10.0) {
            return bad(
                "threshold",
                self.threshold.to_string(),
                "must lie in (0, 10)",
            );
        }
        if !(self.min_area_fraction.is_finite()
            && self.min_area_fraction > 0.0
            && self.min_area_fraction <= 1.0)
        {
            return bad(
                "min_area_fraction",
                self.min_area_fraction.to_string(),
                "must lie in (0, 1]",
            );
        }
        if !(self.transfer_cutoff.is_finite() && (0.0..=1.0).contains(&self.transfer_cutoff)) {
            return bad(
                "transfer_cutoff",
                self.transfer_cutoff.to_string(),
                "must lie in [0, 1]",
            );
        }
        if !(self.gather_tolerance.is_finite() && self.gather_tolerance >= 0.0) {
            return bad(
                "gather_tolerance",
                self.gather_tolerance.to_string(),
                "must be finite and ≥ 0",
            );
        }
        if self.max_iterations == 0 || self.max_iterations > 100_000 {
            return bad(
                "max_iterations",
                self.max_iterations.to_string(),
                "must lie in 1..=100000",
            );
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad("tolerance", self.tolerance.to_string(), "must be > 0");
        }
        if !(1..=16).contains(&self.space_points) {
            return bad(
                "space_points",
                self.space_points.to_string(),
                "must lie in 1..=16",
            );
        }
        if self.time_points > 16 {
            return bad(
                "time_points",
                self.time_points.to_string(),
                "must lie in 0..=16",
            );
        }
        if !(1..=8).contains(&self.visibility_points) {
            return bad(
                "visibility_points",
                self.visibility_points.to_string(),
                "must lie in 1..=8",
            );
        }
        if self.threads > 1024 {
            return bad("threads", self.threads.to_string(), "must lie in 0..=1024");
        }
        if !(self.smoothing_angle.is_finite()
            && (0.0..=std::f64::consts::PI).contains(&self.smoothing_angle))
        {
            return bad(
                "smoothing_angle",
                self.smoothing_angle.to_string(),
                "must lie in [0, π] radians",
            );
        }
        if let Some(l) = self.max_time_level {
            if l > 24 {
                return bad("max_time_level", l.to_string(), "must be at most 24");
            }
        }
        if let Some(m) = self.memory_budget_mb {
            if !(m.is_finite() && m > 0.0) {
                return bad("memory_budget_mb", m.to_string(), "must be > 0");
            }
        }
        Ok(())
    }
}
