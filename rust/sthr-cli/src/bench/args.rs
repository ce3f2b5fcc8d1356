//! The command line of `sthr bench` (`BenchArgs`, `RefMethod`), the configurations of the sweep
//! it asks for (`Config`, `configs`), and `--probe`'s OBJECT:FACE:U:V to a grid point.

use super::grid::Point;
use super::metrics::auto_probe;
use super::report::Row;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use std::path::PathBuf;
use sthr::{Method, Scene, Settings};

/// Arguments of `sthr bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Built-in scene names or scene files (.json), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "spots")]
    pub scenes: Vec<String>,
    /// Override the frame count of built-in scenes (shorter runs).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Output folder (runs.csv, series.csv, speedups.csv, points.csv).
    #[arg(long, short, default_value = "out/bench")]
    pub out: PathBuf,
    /// Methods to sweep: haar, m2, m3, fbf (frame-by-frame).
    #[arg(long, value_delimiter = ',', default_value = "haar,m2,m3,fbf")]
    pub methods: Vec<String>,
    /// Thresholds for the space-time methods.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.4,0.2,0.1,0.05,0.025,0.0125"
    )]
    pub thresholds: Vec<f64>,
    /// Thresholds for the frame-by-frame baseline (default: the same as --thresholds).
    #[arg(long, value_delimiter = ',')]
    pub fbf_thresholds: Option<Vec<f64>>,
    /// Smallest element area fraction of the sweep runs (default: the solver's default).
    #[arg(long)]
    pub min_area: Option<f64>,
    /// Sample points per side of every face (n×n per face).
    #[arg(long, default_value_t = 8)]
    pub grid: usize,
    /// How the reference is computed.
    #[arg(long, value_enum, default_value = "space-time")]
    pub reference: RefMethod,
    /// Threshold of the reference solve.
    #[arg(long, default_value_t = 0.005)]
    pub ref_threshold: f64,
    /// Time basis order of a space-time reference.
    #[arg(long, default_value_t = 3)]
    pub ref_order: usize,
    /// Smallest element area fraction of the reference solve.
    #[arg(long, default_value_t = 2e-5)]
    pub ref_min_area: f64,
    /// Frame-by-frame reference on every K-th frame and the frame after it only (errors at frames
    /// 0, K, 2K, …, flicker on the pairs (iK, iK+1)): a per-frame reference without the cost of
    /// solving every frame at the reference settings. 0 = a reference at every frame.
    #[arg(long, default_value_t = 0)]
    pub ref_stride: usize,
    /// With --ref-stride: solve the frame-by-frame sweep runs on the reference's frames only and
    /// extrapolate their time to the whole clip (time × frames / solved frames; frames are
    /// solved independently, so the strided frames are a uniform sample of the per-frame cost).
    /// For clips whose every frame would take too long frame by frame (SHELF, ROBOTS).
    #[arg(long)]
    pub fbf_on_reference_frames: bool,
    /// Cross-check the reference with the other method at the reference settings on every K-th
    /// frame (frame-by-frame check of a space-time reference; 0 = no check).
    #[arg(long, default_value_t = 0)]
    pub check_stride: usize,
    /// An external reference instead (e.g. Cycles, from examples/bench/cycles_peer.py): float32
    /// .npy of shape (frames, points, 3) on this command's grid (points.csv order).
    #[arg(long)]
    pub external_reference: Option<PathBuf>,
    /// Probe point for series.csv as OBJECT:FACE:U:V (object name or index); default: the grid
    /// point whose reference radiance varies most in time (relative to its mean).
    #[arg(long)]
    pub probe: Option<String>,
    /// Error measure used for the speed-up table: a column of runs.csv.
    #[arg(long, default_value = "grid_l2_mean")]
    pub metric: String,
    /// Include points on emitting faces in the errors (default: reflected light only).
    #[arg(long)]
    pub include_emitters: bool,
    /// Worker threads per solve (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Also write every run's grid samples (frames × points × 3, float32, points.csv order) as
    /// OUT/samples_<method>_o<order>_<threshold>.npy (the reference as samples_reference_….npy),
    /// e.g. for per-object comparisons with an external reference; with --ref-stride, on the
    /// reference's frames 0, K, 2K, … only (frames × points × 3 with frames = ⌈count / K⌉).
    #[arg(long)]
    pub save_samples: bool,
    /// Time each sweep run this many times (solve and grid sampling; the results are identical
    /// each time) and report the median time: sub-second runs on a shared machine vary by 1.5×
    /// from one run to the next. The reference and the memory figures come from the first.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Diagnostics: solve every run (and the reference) with lazy clustering off.
    #[arg(long)]
    pub no_clustering: bool,
    /// Sample the grid by final gather (`Solution::gathered_at`: every link of a point's leaf
    /// and its ancestors evaluated at the point) instead of the leaf's value; the gather's time
    /// is added to each run's time.
    #[arg(long)]
    pub final_gather: bool,
    /// With --final-gather: how far the gather reads refined emitters below their mean, as a
    /// fraction of ε·scale (`Settings::gather_tolerance`; 0 = down to their leaves, 1e30 = each
    /// link's emitter as its mean)
    #[arg(long, default_value_t = Settings::default().gather_tolerance)]
    pub gather_tolerance: f64,
}

/// Reference method.
#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum RefMethod {
    /// Space-time at a tiny threshold (order --ref-order).
    SpaceTime,
    /// Frame by frame at a tiny threshold.
    FrameByFrame,
}

/// One configuration to solve.
#[derive(Debug, Clone)]
pub(super) struct Config {
    pub(super) label: String,
    pub(super) method: Method,
    pub(super) order: usize,
    pub(super) threshold: f64,
    pub(super) min_area: f64,
}

/// The configurations of the sweep, after checking the arguments: every method of `--methods` at
/// each of its thresholds, in that order.
///
/// # Errors
/// Bad arguments (a zero `--grid` or `--repeat`, options that do not go together, an unknown
/// `--metric` or method).
pub(super) fn configs(args: &BenchArgs) -> Result<Vec<Config>> {
    if args.grid == 0 {
        bail!("--grid must be at least 1");
    }
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    if args.repeat > 1 && args.ref_stride > 0 {
        bail!("--repeat is not supported with --ref-stride (its runs are timed once)");
    }
    if args.fbf_on_reference_frames && args.ref_stride == 0 {
        bail!("--fbf-on-reference-frames needs --ref-stride (the frames it solves are the reference's)");
    }
    if Row::default().metric(&args.metric).is_none() {
        bail!(
            "unknown --metric '{}' (grid_l1_mean, grid_l2_mean, grid_l1_max, grid_l2_max, flicker_mean, corner_l1_mean, corner_l2_mean)",
            args.metric
        );
    }
    let mut configs = Vec::new();
    for m in &args.methods {
        let (method, order) = match m.as_str() {
            "haar" => (Method::SpaceTime, 1),
            "m2" => (Method::SpaceTime, 2),
            "m3" => (Method::SpaceTime, 3),
            "fbf" => (Method::FrameByFrame, 1),
            other => bail!("unknown method '{other}' (haar, m2, m3, fbf)"),
        };
        let ths = if method == Method::FrameByFrame {
            args.fbf_thresholds.as_ref().unwrap_or(&args.thresholds)
        } else {
            &args.thresholds
        };
        for &t in ths {
            configs.push(Config {
                label: m.clone(),
                method,
                order,
                threshold: t,
                min_area: args
                    .min_area
                    .unwrap_or(Settings::default().min_area_fraction),
            });
        }
    }
    Ok(configs)
}

/// The grid point of `--probe` OBJECT:FACE:U:V: the nearest one on that face.
fn parse_probe(s: &str, scene: &Scene, points: &[Point]) -> Result<usize> {
    let parts: Vec<&str> = s.split(':').collect();
    if parts.len() != 4 {
        bail!("--probe must be OBJECT:FACE:U:V");
    }
    let object = match parts[0].parse::<usize>() {
        Ok(i) => i,
        Err(_) => scene
            .objects
            .iter()
            .position(|o| o.name == parts[0])
            .with_context(|| format!("no object named '{}'", parts[0]))?,
    };
    let face: usize = parts[1].parse().context("probe face")?;
    let u: f64 = parts[2].parse().context("probe u")?;
    let v: f64 = parts[3].parse().context("probe v")?;
    // The nearest grid point of that face.
    points
        .iter()
        .enumerate()
        .filter(|(_, p)| p.object == object && p.face == face)
        .min_by(|a, b| {
            let da = (a.1.uv[0] - u).powi(2) + (a.1.uv[1] - v).powi(2);
            let db = (b.1.uv[0] - u).powi(2) + (b.1.uv[1] - v).powi(2);
            da.total_cmp(&db)
        })
        .map(|(i, _)| i)
        .with_context(|| format!("no grid point on object {object} face {face}"))
}

/// The probe point of series.csv, printed: `--probe`, or else the point whose reference samples
/// (`ref_grid`, `frames` frames) vary most in time (`auto_probe`).
pub(super) fn probe(
    args: &BenchArgs,
    scene: &Scene,
    points: &[Point],
    ref_grid: &[f32],
    weights: &[f64],
    frames: usize,
) -> Result<usize> {
    let probe = match &args.probe {
        Some(s) => parse_probe(s, scene, points)?,
        None => auto_probe(ref_grid, weights, frames),
    };
    let pp = points[probe];
    println!(
        "   probe point {probe}: {} face {} uv ({:.3}, {:.3})",
        scene.objects[pp.object].name, pp.face, pp.uv[0], pp.uv[1]
    );
    Ok(probe)
}
