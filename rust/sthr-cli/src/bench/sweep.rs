//! One run of the sweep: the solve options every solve of the call shares (set once from the
//! arguments), a cancellable, timed solve on a worker thread with its peak memory, the machine
//! load, and the measured row of a run against the reference.

use super::args::{BenchArgs, Config};
use super::grid::{gather_corners, sample_grid, Point};
use super::metrics::{corner_stats, grid_errors, jumps, mean, ErrorStats};
use super::report::Row;
use anyhow::{bail, Context, Result};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use sthr::{Progress, Scene, Settings, Solution};

/// The running solve's progress, cancelled by Ctrl-C.
pub(super) static CURRENT: Mutex<Option<Arc<Progress>>> = Mutex::new(None);

/// `--no-clustering`: whether every solve uses lazy clustering.
static CLUSTERING: Mutex<bool> = Mutex::new(true);
/// `--final-gather` for every solve of this call.
static FINAL_GATHER: Mutex<bool> = Mutex::new(false);
/// `--threads` for the grid sampling (the final gather runs on as many workers as the solve).
pub(super) static SAMPLE_THREADS: Mutex<usize> = Mutex::new(0);
/// `--gather-tolerance` for every solve of the run.
static GATHER_TOLERANCE: Mutex<f64> = Mutex::new(0.01);
/// Seconds spent in final gathers since the last solve started (added to that run's time).
pub(super) static GATHER_SECONDS: Mutex<f64> = Mutex::new(0.0);

/// Set the options shared by every solve and sampling of this call from the arguments.
pub(super) fn set_options(args: &BenchArgs) {
    if let Ok(mut g) = FINAL_GATHER.lock() {
        *g = args.final_gather;
    }
    if let Ok(mut g) = GATHER_TOLERANCE.lock() {
        *g = args.gather_tolerance;
    }
    if let Ok(mut g) = SAMPLE_THREADS.lock() {
        *g = args.threads;
    }
    if let Ok(mut g) = CLUSTERING.lock() {
        *g = !args.no_clustering;
    }
}

/// Solve one configuration on a worker thread (Ctrl-C cancels); returns the solution and the
/// wall time in seconds. Peak memory is measured per run by resetting the process's VmHWM.
pub(super) fn run_solve(scene: &Scene, cfg: &Config, threads: usize) -> Result<(Solution, f64)> {
    let clustering = CLUSTERING.lock().map_or(true, |g| *g);
    let final_gather = FINAL_GATHER.lock().is_ok_and(|g| *g);
    let gather_tolerance = GATHER_TOLERANCE
        .lock()
        .map_or(Settings::default().gather_tolerance, |g| *g);
    if let Ok(mut g) = GATHER_SECONDS.lock() {
        *g = 0.0;
    }
    let settings = Settings {
        final_gather,
        gather_tolerance,
        method: cfg.method,
        order: cfg.order,
        threshold: cfg.threshold,
        min_area_fraction: cfg.min_area,
        threads,
        clustering,
        ..Settings::default()
    };
    let progress = Arc::new(Progress::new());
    if let Ok(mut g) = CURRENT.lock() {
        *g = Some(Arc::clone(&progress));
    }
    reset_peak_memory();
    let start = Instant::now();
    let result = std::thread::scope(|s| {
        let p = Arc::clone(&progress);
        let worker = s.spawn(move || sthr::solve(scene, &settings, &p));
        while !worker.is_finished() {
            std::thread::sleep(Duration::from_millis(20));
        }
        worker.join()
    });
    let elapsed = start.elapsed().as_secs_f64();
    if let Ok(mut g) = CURRENT.lock() {
        *g = None;
    }
    match result {
        Ok(Ok(s)) => Ok((s, elapsed)),
        Ok(Err(sthr::Error::Cancelled)) => bail!("cancelled"),
        Ok(Err(e)) => Err(e).with_context(|| format!("solving {} ε={}", cfg.label, cfg.threshold)),
        Err(_) => bail!("the solver thread panicked"),
    }
}

fn reset_peak_memory() {
    // Linux: writing 5 to clear_refs resets the peak resident set size (VmHWM) to the current one.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The machine's 1-minute load average (NaN where unknown).
pub(super) fn load_avg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

/// The row of a run: its grid and corner errors against the reference (corners only with
/// `ref_corners`) and its jumps; the time includes the final gathers of its sampling.
#[allow(clippy::too_many_arguments)]
pub(super) fn measure(
    scene: &str,
    cfg: &Config,
    sol: &Solution,
    time_s: f64,
    points: &[Point],
    weights: &[f64],
    ref_grid: &[f32],
    ref_corners: Option<&[f32]>,
    corner_objects: &[usize],
) -> Row {
    let s = sol.stats();
    let frames = sol.frames().count;
    let grid = sample_grid(sol, points, frames);
    let time_s = time_s + GATHER_SECONDS.lock().map_or(0.0, |g| *g);
    let g = grid_errors(&grid, ref_grid, weights, frames);
    let corner = match ref_corners {
        Some(rc) => {
            let c = gather_corners(sol, corner_objects, frames);
            let e = sthr::metrics::relative_errors(&c, rc, frames);
            let fl = sthr::metrics::flicker(&c, rc, frames);
            corner_stats(&e, mean(fl.iter().copied()))
        }
        None => ErrorStats::no_corners(),
    };
    let mut row = run_row(scene, frames, cfg, time_s, s, g, corner);
    (row.jump_half, row.jump_max) = jumps(sol, points, weights, &grid, frames);
    row
}

/// A row of runs.csv from a run's statistics and its errors (no jumps: the caller sets them
/// where it has every frame).
pub(super) fn run_row(
    scene: &str,
    frames: usize,
    cfg: &Config,
    time_s: f64,
    s: &sthr::Stats,
    grid: ErrorStats,
    corner: ErrorStats,
) -> Row {
    Row {
        scene: scene.to_string(),
        frames,
        method: cfg.label.clone(),
        order: s.order,
        threshold: cfg.threshold,
        min_area: cfg.min_area,
        time_s,
        refine_s: s.refine_seconds,
        peak_mem_mb: s.peak_memory_mb,
        model_mem_mb: (s.element_bytes + s.link_bytes) as f64 / 1e6,
        elements: s.elements,
        leaves: s.leaves,
        links: s.links,
        light_links: s.light_links,
        rays: s.shadow_rays,
        interactions: s.interactions,
        iterations: s.iterations,
        converged: s.converged,
        grid,
        corner,
        jump_half: None,
        jump_max: None,
        threads: s.threads,
        load_avg: load_avg(),
    }
}
