//! Solve statistics (counts, time per phase, memory).

use serde::Serialize;

/// What a solve did and what it cost.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Stats {
    /// "space_time" or "frame_by_frame".
    pub method: String,
    /// Order L of the time basis.
    pub order: usize,
    /// Elements in the hierarchy at the end (summed over frames for frame-by-frame).
    pub elements: usize,
    /// Leaf elements at the end.
    pub leaves: usize,
    /// Surface-to-surface links at the end.
    pub links: usize,
    /// Light-to-surface links at the end.
    pub light_links: usize,
    /// Shadow rays cast.
    pub shadow_rays: u64,
    /// Interaction matrices computed.
    pub interactions: u64,
    /// Oracle evaluations.
    pub oracle_calls: u64,
    /// Splits in space.
    pub space_splits: u64,
    /// Splits in time.
    pub time_splits: u64,
    /// Elements split in time before space whose space split was put on top
    /// (`Hierarchy::space_over_time`), to refine a link from them in space.
    pub space_over_time: u64,
    /// Cluster links split in time (two half-interval links, seed §3.3).
    pub cluster_time_splits: u64,
    /// Refine–gather–push-pull iterations.
    pub iterations: usize,
    /// Whether the iteration reached the tolerance.
    pub converged: bool,
    /// Faces skipped for a zero area.
    pub skipped_faces: usize,
    /// Output samples whose radiance was negative (higher-order bases) and clamped to 0.
    pub negative_clamped: u64,
    /// Seconds spent refining (oracle, interactions, visibility).
    pub refine_seconds: f64,
    /// Seconds spent gathering.
    pub gather_seconds: f64,
    /// Seconds spent in push-pull.
    pub push_pull_seconds: f64,
    /// Seconds spent reconstructing the output.
    pub output_seconds: f64,
    /// Wall time of the whole solve.
    pub total_seconds: f64,
    /// Estimated bytes held by elements.
    pub element_bytes: u64,
    /// Estimated bytes held by links.
    pub link_bytes: u64,
    /// Peak resident memory of the process (VmHWM), MB; 0 where unknown.
    pub peak_memory_mb: f64,
    /// Threads used.
    pub threads: usize,
    /// The radiance scale the threshold is relative to (W·sr⁻¹·m⁻²): ε·scale is the oracle's
    /// absolute tolerance. The largest over the frames of a frame-by-frame solve.
    pub radiance_scale: f64,
    /// Two-sided objects whose bake shows the back of their faces: their front reflects
    /// almost nothing of the light their back does (normals pointing away from the light;
    /// see `output::shown_backs`).
    pub back_shown: Vec<String>,
}

/// Peak resident set size of this process in MB (Linux), 0 elsewhere.
#[must_use]
pub fn peak_memory_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map_or(0.0, |kb| kb / 1024.0)
}
