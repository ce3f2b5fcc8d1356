//! What `sthr bench` writes: a run's row (`Row`, the columns of runs.csv and a metric by name),
//! its line of the printed table, the probe's radiance over time (series.csv), the texts of
//! series.csv, speedups.csv and points.csv as the scenes fill them (`Texts`), and the files.

use super::args::Config;
use super::grid::{sample_grid, Point};
use super::metrics::ErrorStats;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::Path;
use sthr::{Scene, Solution};

/// Everything measured for one run.
#[derive(Debug, Clone, Default)]
pub(super) struct Row {
    pub(super) scene: String,
    pub(super) frames: usize,
    pub(super) method: String,
    pub(super) order: usize,
    pub(super) threshold: f64,
    pub(super) min_area: f64,
    pub(super) time_s: f64,
    pub(super) refine_s: f64,
    pub(super) peak_mem_mb: f64,
    pub(super) model_mem_mb: f64,
    pub(super) elements: usize,
    pub(super) leaves: usize,
    pub(super) links: usize,
    pub(super) light_links: usize,
    pub(super) rays: u64,
    pub(super) interactions: u64,
    pub(super) iterations: usize,
    pub(super) converged: bool,
    pub(super) grid: ErrorStats,
    pub(super) corner: ErrorStats,
    pub(super) jump_half: Option<f64>,
    pub(super) jump_max: Option<f64>,
    pub(super) threads: usize,
    pub(super) load_avg: f64,
}

/// The texts of series.csv, speedups.csv and points.csv, each scene appending its rows.
pub(super) struct Texts {
    pub(super) series: String,
    pub(super) speedups: String,
    pub(super) points_csv: String,
}

impl Texts {
    /// The three files' header lines.
    pub(super) fn new() -> Self {
        Self {
            series: String::from("scene,method,order,threshold,point,frame,time_s,r,g,b\n"),
            speedups: String::from(
                "scene,metric,error,baseline,baseline_time_s,method,method_time_s,speedup,at_least\n",
            ),
            points_csv: String::from("scene,point,object,object_name,face,u,v,weight\n"),
        }
    }
}

/// The columns of runs.csv, in the order of `Row::csv`.
pub(super) const COLUMNS: &[&str] = &[
    "scene",
    "frames",
    "method",
    "order",
    "threshold",
    "min_area_fraction",
    "spp",
    "time_s",
    "refine_s",
    "peak_mem_mb",
    "model_mem_mb",
    "elements",
    "leaves",
    "links",
    "light_links",
    "rays",
    "interactions",
    "iterations",
    "converged",
    "grid_l1_mean",
    "grid_l1_max",
    "grid_l2_mean",
    "grid_l2_max",
    "flicker_mean",
    "flicker_max",
    "tv_ratio",
    "negative_fraction",
    "corner_l1_mean",
    "corner_l1_max",
    "corner_l2_mean",
    "corner_l2_max",
    "corner_flicker_mean",
    "jump_half",
    "jump_max",
    "threads",
    "load_avg",
];

impl Row {
    pub(super) fn csv(&self) -> String {
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6e}"));
        let e = |x: f64| format!("{x:.6e}");
        [
            self.scene.clone(),
            self.frames.to_string(),
            self.method.clone(),
            self.order.to_string(),
            format!("{}", self.threshold),
            format!("{}", self.min_area),
            String::new(),
            format!("{:.4}", self.time_s),
            format!("{:.4}", self.refine_s),
            format!("{:.2}", self.peak_mem_mb),
            format!("{:.2}", self.model_mem_mb),
            self.elements.to_string(),
            self.leaves.to_string(),
            self.links.to_string(),
            self.light_links.to_string(),
            self.rays.to_string(),
            self.interactions.to_string(),
            self.iterations.to_string(),
            self.converged.to_string(),
            e(self.grid.l1_mean),
            e(self.grid.l1_max),
            e(self.grid.l2_mean),
            e(self.grid.l2_max),
            e(self.grid.flicker_mean),
            e(self.grid.flicker_max),
            e(self.grid.tv_ratio),
            e(self.grid.negative_fraction),
            e(self.corner.l1_mean),
            e(self.corner.l1_max),
            e(self.corner.l2_mean),
            e(self.corner.l2_max),
            e(self.corner.flicker_mean),
            opt(self.jump_half),
            opt(self.jump_max),
            self.threads.to_string(),
            format!("{:.2}", self.load_avg),
        ]
        .join(",")
    }

    /// The value of a metric column by name.
    pub(super) fn metric(&self, name: &str) -> Option<f64> {
        Some(match name {
            "grid_l1_mean" => self.grid.l1_mean,
            "grid_l1_max" => self.grid.l1_max,
            "grid_l2_mean" => self.grid.l2_mean,
            "grid_l2_max" => self.grid.l2_max,
            "flicker_mean" => self.grid.flicker_mean,
            "corner_l1_mean" => self.corner.l1_mean,
            "corner_l2_mean" => self.corner.l2_mean,
            _ => return None,
        })
    }
}

/// Write a text file.
pub(super) fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// A scene's label in the CSV files: a file's stem, or the built-in scene's name.
pub(super) fn scene_label(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned())
}

/// A run's line of the printed table.
pub(super) fn report_row(r: &Row, metric: &str) {
    println!(
        "   {:<22} ε={:<8} {:>8.2} s  {:>7.1} MB  {:>8} elem {:>9} links  L1 {:.4}  L2 {:.4}  flicker {:.4}{}  [{metric} {:.4}]",
        format!("{} (order {})", r.method, r.order),
        r.threshold,
        r.time_s,
        r.peak_mem_mb,
        r.elements,
        r.links + r.light_links,
        r.grid.l1_mean,
        r.grid.l2_mean,
        r.grid.flicker_mean,
        r.jump_half.map_or(String::new(), |j| format!("  jump(T/2) {j:.4}")),
        r.metric(metric).unwrap_or(f64::NAN)
    );
}

/// The probe's radiance at every frame as rows of series.csv.
#[allow(clippy::too_many_arguments)]
pub(super) fn push_series(
    out: &mut String,
    scene_label: &str,
    method: &str,
    order: usize,
    threshold: f64,
    probe: usize,
    samples: &[f32],
    scene: &Scene,
) {
    // `samples` is either frames × all points × 3 or frames × 1 × 3 (the probe alone).
    let frames = scene.frames.count;
    let per = samples.len() / frames.max(1) / 3;
    let idx = if per == 1 { 0 } else { probe };
    for f in 0..frames {
        let k = 3 * (f * per + idx);
        let _ = writeln!(
            out,
            "{scene_label},{method},{order},{threshold},{probe},{f},{:.5},{:.6e},{:.6e},{:.6e}",
            scene.frames.time(f),
            samples[k],
            samples[k + 1],
            samples[k + 2]
        );
    }
}

/// A run's rows of series.csv: its solution sampled at the probe point alone.
pub(super) fn push_run_series(
    series: &mut String,
    scene_label: &str,
    cfg: &Config,
    probe: usize,
    sol: &Solution,
    points: &[Point],
    scene: &Scene,
) {
    push_series(
        series,
        scene_label,
        &cfg.label,
        cfg.order,
        cfg.threshold,
        probe,
        &sample_grid(sol, &points[probe..=probe], scene.frames.count),
        scene,
    );
}
