//! `sthr bench`: run time against error for the space-time methods (Haar, M2, M3) and the
//! frame-by-frame baseline, on built-in scenes or scene files (DESIGN.md §7, notes/theory.md §6.1).
//!
//! For each scene: one converged reference solve, then a sweep of thresholds per method. Every run
//! is sampled on a fixed n×n grid of points inside every face (area-weighted) and at the face
//! corners, at every frame, and compared with the reference. One CSV row per run goes to
//! `OUT/runs.csv`, the radiance at a probe point over time to `OUT/series.csv`, the speed-ups at
//! equal error to `OUT/speedups.csv`, and a table to standard output. docs/benchmarks.md explains
//! the choices.

use crate::{load, SceneArg};
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use sthr::{Method, Progress, Scene, Settings, Solution};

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

/// A sample point: (object, face, face parameters, area weight; 0 = not counted).
#[derive(Debug, Clone, Copy)]
struct Point {
    object: usize,
    face: usize,
    uv: [f64; 2],
    weight: f64,
}

/// One configuration to solve.
#[derive(Debug, Clone)]
struct Config {
    label: String,
    method: Method,
    order: usize,
    threshold: f64,
    min_area: f64,
}

/// Everything measured for one run.
#[derive(Debug, Clone, Default)]
struct Row {
    scene: String,
    frames: usize,
    method: String,
    order: usize,
    threshold: f64,
    min_area: f64,
    time_s: f64,
    refine_s: f64,
    peak_mem_mb: f64,
    model_mem_mb: f64,
    elements: usize,
    leaves: usize,
    links: usize,
    light_links: usize,
    rays: u64,
    interactions: u64,
    iterations: usize,
    converged: bool,
    grid: ErrorStats,
    corner: ErrorStats,
    jump_half: Option<f64>,
    jump_max: Option<f64>,
    threads: usize,
    load_avg: f64,
}

/// Errors of one run against the reference (relative, on the channel mean).
#[derive(Debug, Clone, Copy, Default)]
struct ErrorStats {
    l1_mean: f64,
    l1_max: f64,
    l2_mean: f64,
    l2_max: f64,
    flicker_mean: f64,
    flicker_max: f64,
    tv_ratio: f64,
    negative_fraction: f64,
}

const COLUMNS: &[&str] = &[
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
    fn csv(&self) -> String {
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
    fn metric(&self, name: &str) -> Option<f64> {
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

static CURRENT: Mutex<Option<Arc<Progress>>> = Mutex::new(None);

/// `--no-clustering`: whether every solve uses lazy clustering.
static CLUSTERING: Mutex<bool> = Mutex::new(true);
/// `--final-gather` for every solve of this call.
static FINAL_GATHER: Mutex<bool> = Mutex::new(false);
/// `--threads` for the grid sampling (the final gather runs on as many workers as the solve).
static SAMPLE_THREADS: Mutex<usize> = Mutex::new(0);
/// `--gather-tolerance` for every solve of the run.
static GATHER_TOLERANCE: Mutex<f64> = Mutex::new(0.01);
/// Seconds spent in final gathers since the last solve started (added to that run's time).
static GATHER_SECONDS: Mutex<f64> = Mutex::new(0.0);

/// Run `sthr bench`.
///
/// # Errors
/// Bad arguments, a failed or cancelled solve, files that cannot be written.
pub fn run(args: &BenchArgs) -> Result<()> {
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
    ctrlc::set_handler(|| {
        if let Ok(g) = CURRENT.lock() {
            if let Some(p) = g.as_ref() {
                p.cancel();
            }
        }
    })
    .context("installing the Ctrl-C handler")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    let mut rows = Vec::new();
    let mut series = String::from("scene,method,order,threshold,point,frame,time_s,r,g,b\n");
    let mut speedups = String::from(
        "scene,metric,error,baseline,baseline_time_s,method,method_time_s,speedup,at_least\n",
    );
    let mut points_csv = String::from("scene,point,object,object_name,face,u,v,weight\n");
    for name in &args.scenes {
        let scene_rows = bench_scene(
            args,
            name,
            &configs,
            &mut series,
            &mut speedups,
            &mut points_csv,
        )?;
        rows.extend(scene_rows);
    }
    let mut csv = COLUMNS.join(",");
    csv.push('\n');
    for r in &rows {
        csv.push_str(&r.csv());
        csv.push('\n');
    }
    write(&args.out.join("runs.csv"), &csv)?;
    write(&args.out.join("series.csv"), &series)?;
    write(&args.out.join("speedups.csv"), &speedups)?;
    write(&args.out.join("points.csv"), &points_csv)?;
    println!(
        "wrote {}/{{runs,series,speedups,points}}.csv",
        args.out.display()
    );
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn scene_label(name: &str) -> String {
    Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned())
}

fn bench_scene(
    args: &BenchArgs,
    name: &str,
    configs: &[Config],
    series: &mut String,
    speedups: &mut String,
    points_csv: &mut String,
) -> Result<Vec<Row>> {
    let arg = if name.ends_with(".json") {
        SceneArg {
            file: Some(PathBuf::from(name)),
            scene: None,
            frames: None,
            detail: None,
        }
    } else {
        SceneArg {
            file: None,
            scene: Some(name.to_string()),
            frames: args.frames,
            detail: None,
        }
    };
    let (scene, label) = load(&arg, &sthr::Settings::default())?;
    if args.ref_stride > 0 {
        return bench_scene_strided(
            args, &scene, &label, name, configs, series, speedups, points_csv,
        );
    }
    let report = scene.validate()?;
    let label_short = scene_label(name);
    let frames = scene.frames.count;
    let points = grid_points(
        &scene,
        args.grid,
        args.include_emitters,
        &report.skipped_faces,
    );
    for (i, p) in points.iter().enumerate() {
        let _ = writeln!(
            points_csv,
            "{label_short},{i},{},{},{},{},{},{:.6e}",
            p.object, scene.objects[p.object].name, p.face, p.uv[0], p.uv[1], p.weight
        );
    }
    let corner_objects: Vec<usize> = (0..scene.objects.len())
        .filter(|&o| {
            args.include_emitters || scene.objects[o].emission.iter().all(|e| *e == [0.0; 3])
        })
        .collect();
    println!(
        "== {label}: {frames} frames, {} faces, {} grid points ({}×{} per face), machine load {:.2}",
        scene.face_count(),
        points.len(),
        args.grid,
        args.grid,
        load_avg()
    );

    // The reference.
    let ref_cfg = Config {
        label: "reference".into(),
        method: match args.reference {
            RefMethod::SpaceTime => Method::SpaceTime,
            RefMethod::FrameByFrame => Method::FrameByFrame,
        },
        order: args.ref_order,
        threshold: args.ref_threshold,
        min_area: args.ref_min_area,
    };
    let (ref_sol, ref_time) = run_solve(&scene, &ref_cfg, args.threads)?;
    let mut ref_grid = sample_grid(&ref_sol, &points, frames);
    save_samples(args, &ref_cfg, &ref_grid, frames, points.len())?;
    let mut ref_corners = gather_corners(&ref_sol, &corner_objects, frames);
    let weights: Vec<f64> = points.iter().map(|p| p.weight).collect();
    let mut rows = Vec::new();
    let internal_ref_row = |grid_ref: &[f32], corner_ref: Option<&[f32]>| {
        measure(
            &label_short,
            &ref_cfg,
            &ref_sol,
            ref_time,
            &points,
            &weights,
            grid_ref,
            corner_ref,
            &corner_objects,
        )
    };
    if let Some(path) = &args.external_reference {
        let (shape, data) = read_npy_f32(path)?;
        if shape != [frames, points.len(), 3] {
            bail!(
                "{}: shape {:?}, expected [{frames}, {}, 3] (frames, grid points, rgb)",
                path.display(),
                shape,
                points.len()
            );
        }
        // The internal reference becomes a run measured against the external one.
        let row = internal_ref_row(&data, None);
        report_row(&row, &args.metric);
        rows.push(row);
        ref_grid = data;
        ref_corners = Vec::new();
        println!(
            "   errors are against the external reference {}",
            path.display()
        );
    } else {
        let row = internal_ref_row(&ref_grid, Some(&ref_corners));
        report_row(&row, &args.metric);
        rows.push(row);
    }
    let corner_ref = (!ref_corners.is_empty()).then_some(ref_corners.as_slice());
    let probe = match &args.probe {
        Some(s) => parse_probe(s, &scene, &points)?,
        None => auto_probe(&ref_grid, &weights, frames),
    };
    let pp = points[probe];
    println!(
        "   probe point {probe}: {} face {} uv ({:.3}, {:.3})",
        scene.objects[pp.object].name, pp.face, pp.uv[0], pp.uv[1]
    );
    push_series(
        series,
        &label_short,
        "reference_samples",
        0,
        0.0,
        probe,
        &ref_grid,
        &scene,
    );
    push_series(
        series,
        &label_short,
        "reference",
        ref_cfg.order,
        ref_cfg.threshold,
        probe,
        &sample_grid(&ref_sol, &points[probe..=probe], frames),
        &scene,
    );

    // Cross-check of the reference with the other method on every K-th frame.
    if args.check_stride > 0 && args.external_reference.is_none() {
        let k = args.check_stride;
        let sub = subsample(&scene, k);
        let check_cfg = Config {
            label: "reference_check".into(),
            method: match args.reference {
                RefMethod::SpaceTime => Method::FrameByFrame,
                RefMethod::FrameByFrame => Method::SpaceTime,
            },
            ..ref_cfg.clone()
        };
        let check_scene = if check_cfg.method == Method::FrameByFrame {
            &sub
        } else {
            &scene
        };
        let (sol, t) = run_solve(check_scene, &check_cfg, args.threads)?;
        let m = sub.frames.count;
        let got = if check_cfg.method == Method::FrameByFrame {
            sample_grid(&sol, &points, m)
        } else {
            pick_frames(&sample_grid(&sol, &points, frames), points.len(), k, m)
        };
        let want = pick_frames(&ref_grid, points.len(), k, m);
        let e = grid_errors(&got, &want, &weights, m);
        println!(
            "   reference check ({} at the reference settings, every {k}th frame, {m} frames, {t:.1} s): L1 {:.4} L2 {:.4} (mean), L2 max {:.4}",
            if check_cfg.method == Method::FrameByFrame { "frame-by-frame" } else { "space-time" },
            e.l1_mean, e.l2_mean, e.l2_max
        );
        let s = sol.stats();
        rows.push(Row {
            scene: label_short.clone(),
            frames: m,
            method: format!("reference_check_every_{k}"),
            order: s.order,
            threshold: check_cfg.threshold,
            min_area: check_cfg.min_area,
            time_s: t,
            refine_s: s.refine_seconds,
            elements: s.elements,
            links: s.links,
            rays: s.shadow_rays,
            grid: ErrorStats {
                flicker_mean: f64::NAN,
                flicker_max: f64::NAN,
                tv_ratio: f64::NAN,
                ..e
            },
            corner: ErrorStats {
                l1_mean: f64::NAN,
                l1_max: f64::NAN,
                l2_mean: f64::NAN,
                l2_max: f64::NAN,
                flicker_mean: f64::NAN,
                ..ErrorStats::default()
            },
            threads: s.threads,
            load_avg: load_avg(),
            ..Row::default()
        });
    }
    drop(ref_sol);

    // The sweep.
    let mut sweep = Vec::new();
    for cfg in configs {
        let (sol, t) = run_solve(&scene, cfg, args.threads)?;
        let mut row = measure(
            &label_short,
            cfg,
            &sol,
            t,
            &points,
            &weights,
            &ref_grid,
            corner_ref,
            &corner_objects,
        );
        if args.repeat > 1 {
            let mut times = vec![row.time_s];
            for _ in 1..args.repeat {
                let (again, t) = run_solve(&scene, cfg, args.threads)?;
                let _ = sample_grid(&again, &points, frames);
                times.push(t + GATHER_SECONDS.lock().map_or(0.0, |g| *g));
            }
            times.sort_by(f64::total_cmp);
            row.time_s = times[times.len() / 2];
        }
        report_row(&row, &args.metric);
        if args.save_samples {
            let grid = sample_grid(&sol, &points, frames);
            save_samples(args, cfg, &grid, frames, points.len())?;
        }
        push_series(
            series,
            &label_short,
            &cfg.label,
            cfg.order,
            cfg.threshold,
            probe,
            &sample_grid(&sol, &points[probe..=probe], frames),
            &scene,
        );
        sweep.push(row);
    }
    speedup_table(&label_short, &sweep, &args.metric, speedups);
    rows.extend(sweep);
    Ok(rows)
}

/// `--save-samples`: OUT/samples_<label>_o<order>_<threshold>.npy.
fn save_samples(
    args: &BenchArgs,
    cfg: &Config,
    grid: &[f32],
    frames: usize,
    np: usize,
) -> Result<()> {
    if !args.save_samples {
        return Ok(());
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let path = args.out.join(format!(
        "samples_{}_o{}_{}.npy",
        cfg.label, cfg.order, cfg.threshold
    ));
    write_npy_f32(&path, &[frames, np, 3], grid)
}

/// Write a little-endian float32 C-order .npy file (version 1.0).
fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n', padded to a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + 4 * data.len());
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(
        &u16::try_from(header.len())
            .context("npy header too long")?
            .to_le_bytes(),
    );
    bytes.extend_from_slice(header.as_bytes());
    for x in data {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn report_row(r: &Row, metric: &str) {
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

/// Solve one configuration on a worker thread (Ctrl-C cancels); returns the solution and the
/// wall time in seconds. Peak memory is measured per run by resetting the process's VmHWM.
fn run_solve(scene: &Scene, cfg: &Config, threads: usize) -> Result<(Solution, f64)> {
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

fn load_avg() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

#[allow(clippy::too_many_arguments)]
fn measure(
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
        None => ErrorStats {
            l1_mean: f64::NAN,
            l1_max: f64::NAN,
            l2_mean: f64::NAN,
            l2_max: f64::NAN,
            flicker_mean: f64::NAN,
            ..ErrorStats::default()
        },
    };
    let mut row = run_row(scene, frames, cfg, time_s, s, g, corner);
    (row.jump_half, row.jump_max) = jumps(sol, points, weights, &grid, frames);
    row
}

/// Corner error statistics from per-frame (relative L1, relative L2) errors.
fn corner_stats(e: &[(f64, f64)], flicker_mean: f64) -> ErrorStats {
    ErrorStats {
        l1_mean: mean(e.iter().map(|x| x.0)),
        l1_max: e.iter().map(|x| x.0).fold(0.0, f64::max),
        l2_mean: mean(e.iter().map(|x| x.1)),
        l2_max: e.iter().map(|x| x.1).fold(0.0, f64::max),
        flicker_mean,
        ..ErrorStats::default()
    }
}

/// A row of runs.csv from a run's statistics and its errors (no jumps: the caller sets them
/// where it has every frame).
fn run_row(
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

fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in it {
        s += x;
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// The n×n grid of every face: quads at the cell centres ((i+½)/n, (j+½)/n), triangles at the
/// centroids of the n² sub-triangles of the regular subdivision; weight = face area / n² (0 for
/// skipped faces, and for emitting faces unless `include_emitters`).
fn grid_points(
    scene: &Scene,
    n: usize,
    include_emitters: bool,
    skipped: &[(usize, usize)],
) -> Vec<Point> {
    let mut out = Vec::new();
    for (oi, obj) in scene.objects.iter().enumerate() {
        let m = obj
            .world_from_object
            .first()
            .copied()
            .unwrap_or(sthr::scene::IDENTITY);
        let mut offset = 0usize;
        for (fi, &size) in obj.mesh.face_sizes.iter().enumerate() {
            let idx = &obj.mesh.face_indices[offset..offset + size as usize];
            offset += size as usize;
            let pts: Vec<[f64; 3]> = idx
                .iter()
                .map(|&v| sthr::scene::apply(&m, obj.mesh.positions[v as usize]))
                .collect();
            let area = sthr::scene::polygon_area(&pts);
            let emits = obj.emission.get(fi).is_some_and(|e| *e != [0.0; 3]);
            let counted = !skipped.contains(&(oi, fi)) && (include_emitters || !emits);
            let w = if counted { area / (n * n) as f64 } else { 0.0 };
            let h = 1.0 / n as f64;
            if size == 3 {
                for j in 0..n {
                    for i in 0..n - j {
                        // Upward sub-triangle centroid.
                        out.push(Point {
                            object: oi,
                            face: fi,
                            uv: [(i as f64 + 1.0 / 3.0) * h, (j as f64 + 1.0 / 3.0) * h],
                            weight: w,
                        });
                        if i + j + 1 < n {
                            out.push(Point {
                                object: oi,
                                face: fi,
                                uv: [(i as f64 + 2.0 / 3.0) * h, (j as f64 + 2.0 / 3.0) * h],
                                weight: w,
                            });
                        }
                    }
                }
            } else {
                for j in 0..n {
                    for i in 0..n {
                        out.push(Point {
                            object: oi,
                            face: fi,
                            uv: [(i as f64 + 0.5) * h, (j as f64 + 0.5) * h],
                            weight: w,
                        });
                    }
                }
            }
        }
    }
    out
}

/// Radiance at every point and frame: frames × points × RGB (unclamped, unsmoothed leaf values).
/// Grid samples, frames × points × RGB: the leaf values, or with `--final-gather` the final
/// gather at each point (timed into GATHER_SECONDS).
fn sample_grid(sol: &Solution, points: &[Point], frames: usize) -> Vec<f32> {
    let start = Instant::now();
    let gathered = points
        .first()
        .is_some_and(|p| sol.gathered_at(p.object, p.face, p.uv, 0).is_some());
    let threads = SAMPLE_THREADS.lock().map_or(0, |g| *g);
    let at: Vec<(usize, usize, [f64; 2])> =
        points.iter().map(|p| (p.object, p.face, p.uv)).collect();
    let frame_list: Vec<usize> = (0..frames).collect();
    let values = sol.sample(&at, &frame_list, threads).unwrap_or_else(|_| {
        // No worker pool: the same values point by point on this thread.
        frame_list
            .iter()
            .flat_map(|&f| {
                at.iter()
                    .map(move |&(o, face, uv)| sol.output_at(o, face, uv, f))
            })
            .collect()
    });
    let out: Vec<f32> = values.iter().flatten().map(|&x| x as f32).collect();
    if gathered {
        if let Ok(mut g) = GATHER_SECONDS.lock() {
            *g += start.elapsed().as_secs_f64();
        }
    }
    out
}

/// Corner radiance of the chosen objects, frames × (their corners) × RGB.
fn gather_corners(sol: &Solution, objects: &[usize], frames: usize) -> Vec<f32> {
    let mut out = Vec::new();
    for f in 0..frames {
        for &o in objects {
            let c = sol.corner_count(o) * 3;
            out.extend_from_slice(&sol.corner_radiance(o)[f * c..(f + 1) * c]);
        }
    }
    out
}

fn lum(v: &[f32], i: usize) -> f64 {
    (f64::from(v[3 * i]) + f64::from(v[3 * i + 1]) + f64::from(v[3 * i + 2])) / 3.0
}

/// Area-weighted relative L1/L2 per frame (mean and max over frames), flicker
/// Φ_f = Σw|ΔB_f − ΔB_ref,f| / Σw|B_ref(t_f)|, the total-variation ratio
/// Σw·TV(B) / Σw·TV(B_ref) − 1, and the fraction of counted samples below zero.
fn grid_errors(a: &[f32], r: &[f32], w: &[f64], frames: usize) -> ErrorStats {
    let np = w.len();
    let (mut l1s, mut l2s, mut fls) = (Vec::new(), Vec::new(), Vec::new());
    let (mut tv_a, mut tv_r) = (0.0, 0.0);
    let (mut neg, mut counted) = (0usize, 0usize);
    for f in 0..frames {
        let (mut d1, mut r1, mut d2, mut r2) = (0.0, 0.0, 0.0, 0.0);
        let (mut fnum, mut fden) = (0.0, 0.0);
        for p in 0..np {
            if w[p] <= 0.0 {
                continue;
            }
            let (x, y) = (lum(a, f * np + p), lum(r, f * np + p));
            d1 += w[p] * (x - y).abs();
            r1 += w[p] * y.abs();
            d2 += w[p] * (x - y) * (x - y);
            r2 += w[p] * y * y;
            counted += 1;
            if x < 0.0 {
                neg += 1;
            }
            if f + 1 < frames {
                let (x1, y1) = (lum(a, (f + 1) * np + p), lum(r, (f + 1) * np + p));
                fnum += w[p] * ((x1 - x) - (y1 - y)).abs();
                fden += w[p] * y.abs();
                tv_a += w[p] * (x1 - x).abs();
                tv_r += w[p] * (y1 - y).abs();
            }
        }
        l1s.push(if r1 > 0.0 { d1 / r1 } else { d1 });
        l2s.push(if r2 > 0.0 {
            (d2 / r2).sqrt()
        } else {
            d2.sqrt()
        });
        if f + 1 < frames {
            fls.push(if fden > 0.0 { fnum / fden } else { fnum });
        }
    }
    ErrorStats {
        l1_mean: mean(l1s.iter().copied()),
        l1_max: l1s.iter().copied().fold(0.0, f64::max),
        l2_mean: mean(l2s.iter().copied()),
        l2_max: l2s.iter().copied().fold(0.0, f64::max),
        flicker_mean: mean(fls.iter().copied()),
        flicker_max: fls.iter().copied().fold(0.0, f64::max),
        tv_ratio: if tv_r > 0.0 {
            tv_a / tv_r - 1.0
        } else {
            f64::NAN
        },
        negative_fraction: if counted > 0 {
            neg as f64 / counted as f64
        } else {
            0.0
        },
    }
}

/// The seed's temporal discontinuity at the dyadic times T/4, T/2, 3T/4 (space-time solutions):
/// J(t) = Σw|B(t⁺) − B(t⁻)| / Σw·B̄, B̄ the time mean of the run at the point. Returns
/// (J(T/2), max J).
fn jumps(
    sol: &Solution,
    points: &[Point],
    w: &[f64],
    grid: &[f32],
    frames: usize,
) -> (Option<f64>, Option<f64>) {
    let np = points.len();
    let duration = sol.frames().duration();
    let means: Vec<f64> = (0..np)
        .map(|p| mean((0..frames).map(|f| lum(grid, f * np + p))))
        .collect();
    let mut out = Vec::new();
    for q in [0.25, 0.5, 0.75] {
        let t = q * duration;
        let (mut num, mut den) = (0.0, 0.0);
        for (p, pt) in points.iter().enumerate() {
            if w[p] <= 0.0 {
                continue;
            }
            let Some((l, r)) = sol.limits(pt.object, pt.face, pt.uv, t) else {
                return (None, None);
            };
            let d = ((r[0] - l[0]) + (r[1] - l[1]) + (r[2] - l[2])) / 3.0;
            num += w[p] * d.abs();
            den += w[p] * means[p].abs();
        }
        if den <= 0.0 {
            return (None, None);
        }
        out.push(num / den);
    }
    (Some(out[1]), Some(out.iter().copied().fold(0.0, f64::max)))
}

/// The counted point whose reference luminance varies most in time relative to its mean (among
/// points with a mean of at least 10% of the brightest point's mean).
fn auto_probe(grid: &[f32], w: &[f64], frames: usize) -> usize {
    let np = w.len();
    let stats: Vec<(f64, f64)> = (0..np)
        .map(|p| {
            let m = mean((0..frames).map(|f| lum(grid, f * np + p)));
            let v = mean((0..frames).map(|f| (lum(grid, f * np + p) - m).powi(2)));
            (m, v.sqrt())
        })
        .collect();
    let top = stats
        .iter()
        .zip(w)
        .filter(|(_, &w)| w > 0.0)
        .map(|(s, _)| s.0)
        .fold(0.0, f64::max);
    let mut best = (0usize, -1.0);
    for (p, (m, sd)) in stats.iter().enumerate() {
        if w[p] > 0.0 && *m >= 0.1 * top && *m > 0.0 && sd / m > best.1 {
            best = (p, sd / m);
        }
    }
    best.0
}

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

#[allow(clippy::too_many_arguments)]
fn push_series(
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

/// Every k-th frame of a scene (frame i of the result is frame i·k of the original, at the same
/// time): per-frame tracks are subsampled, fps divided by k.
fn subsample(scene: &Scene, k: usize) -> Scene {
    subsample_from(scene, k, 0)
}

/// Frames `offset`, `offset + k`, … of a scene as a scene of their own, for frame-by-frame solves:
/// frame i of the result holds the tracks of frame i·k + offset (a frame-by-frame solve evaluates
/// the tracks at frame times only, so the shift of the clock by `offset` frames does not matter).
fn subsample_from(scene: &Scene, k: usize, offset: usize) -> Scene {
    let n = scene.frames.count;
    let m = n.saturating_sub(offset).div_ceil(k).max(1);
    fn pick<T: Copy>(v: &mut Vec<T>, n: usize, k: usize, offset: usize) {
        if v.len() == n && n > 1 {
            *v = v.iter().skip(offset).step_by(k).copied().collect();
        }
    }
    let mut s = scene.clone();
    s.frames.count = m;
    s.frames.fps = scene.frames.fps / k as f64;
    for o in &mut s.objects {
        pick(&mut o.world_from_object, n, k, offset);
        pick(&mut o.emission_scale, n, k, offset);
    }
    for l in &mut s.lights {
        pick(&mut l.position, n, k, offset);
        pick(&mut l.direction, n, k, offset);
        pick(&mut l.color, n, k, offset);
        pick(&mut l.intensity, n, k, offset);
    }
    s
}

/// Frames 0, k, 2k, … (m of them) of frames × points × 3 samples.
fn pick_frames(samples: &[f32], np: usize, k: usize, m: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(m * np * 3);
    for i in 0..m {
        let f = i * k;
        out.extend_from_slice(&samples[f * np * 3..(f + 1) * np * 3]);
    }
    out
}

/// The runs of one method on their Pareto front: time increasing, error strictly decreasing.
fn front(rows: &[&Row], metric: &str) -> Vec<(f64, f64)> {
    let mut pts: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| r.metric(metric).map(|e| (r.time_s, e)))
        .filter(|(t, e)| *t > 0.0 && *e > 0.0 && e.is_finite())
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::new();
    for p in pts {
        if out.last().is_none_or(|l| p.1 < l.1) {
            out.push(p);
        }
    }
    out
}

/// Time to reach `error` on a front, interpolated linearly in log(time)–log(error); None outside
/// the front's error range (no extrapolation).
fn time_at(front: &[(f64, f64)], error: f64) -> Option<f64> {
    for w in front.windows(2) {
        let ((t0, e0), (t1, e1)) = (w[0], w[1]);
        if error <= e0 && error >= e1 {
            let s = (error.ln() - e0.ln()) / (e1.ln() - e0.ln());
            return Some((t0.ln() + s * (t1.ln() - t0.ln())).exp());
        }
    }
    match front {
        [(t, e)] if (*e - error).abs() <= 1e-12 * e.abs() => Some(*t),
        _ => None,
    }
}

fn speedup_table(scene: &str, rows: &[Row], metric: &str, out: &mut String) {
    let methods: Vec<String> = {
        let mut m: Vec<String> = Vec::new();
        for r in rows {
            if !m.contains(&r.method) {
                m.push(r.method.clone());
            }
        }
        m
    };
    let Some(base) = methods.iter().find(|m| *m == "fbf") else {
        return;
    };
    let base_rows: Vec<&Row> = rows.iter().filter(|r| &r.method == base).collect();
    let others: Vec<&String> = methods.iter().filter(|m| *m != base).collect();
    let fronts: Vec<Vec<(f64, f64)>> = others
        .iter()
        .map(|m| {
            let rs: Vec<&Row> = rows.iter().filter(|r| &r.method == *m).collect();
            front(&rs, metric)
        })
        .collect();
    println!("   speed-up over frame-by-frame at equal {metric} (log-log interpolation of time against error):");
    let mut head = format!("   {:>10} {:>10}", "error", "fbf time");
    for m in &others {
        let _ = write!(head, " {:>10} {:>8}", format!("{m} time"), "speed-up");
    }
    println!("{head}");
    for (t_base, e) in front(&base_rows, metric) {
        let mut line = format!("   {e:>10.4} {t_base:>9.2}s");
        for (m, fr) in others.iter().zip(&fronts) {
            match time_at(fr, e) {
                Some(t) => {
                    let _ = write!(line, " {t:>9.2}s {:>7.2}×", t_base / t);
                    let _ = writeln!(
                        out,
                        "{scene},{metric},{e:.6e},{base},{t_base:.4},{m},{t:.4},{:.4},false",
                        t_base / t
                    );
                }
                None => match fr.first() {
                    // Even the method's fastest run is more accurate than `e`: the speed-up is at
                    // least the ratio to that run's time.
                    Some(&(t, e0)) if e0 <= e => {
                        let _ = write!(line, " {t:>9.2}s {:>7}", format!("≥{:.1}×", t_base / t));
                        let _ = writeln!(
                            out,
                            "{scene},{metric},{e:.6e},{base},{t_base:.4},{m},{t:.4},{:.4},true",
                            t_base / t
                        );
                    }
                    _ => {
                        let _ = write!(line, " {:>10} {:>8}", "–", "–");
                        let _ = writeln!(out, "{scene},{metric},{e:.6e},{base},{t_base:.4},{m},,,");
                    }
                },
            }
        }
        println!("{line}");
    }
}

/// Flicker on frame pairs: Φ_i = Σw|(a1 − a0) − (r1 − r0)| / Σw|r0| per pair, and the
/// total-variation ratio over the pairs; (mean Φ, max Φ, TV ratio − 1).
fn pair_flicker(a0: &[f32], a1: &[f32], r0: &[f32], r1: &[f32], w: &[f64]) -> (f64, f64, f64) {
    let np = w.len();
    let pairs = r1.len() / (3 * np).max(1);
    let (mut fl, mut tv_a, mut tv_r) = (Vec::new(), 0.0, 0.0);
    for i in 0..pairs {
        let (mut num, mut den) = (0.0, 0.0);
        for p in 0..np {
            if w[p] <= 0.0 {
                continue;
            }
            let k = i * np + p;
            let (da, dr) = (lum(a1, k) - lum(a0, k), lum(r1, k) - lum(r0, k));
            num += w[p] * (da - dr).abs();
            den += w[p] * lum(r0, k).abs();
            tv_a += w[p] * da.abs();
            tv_r += w[p] * dr.abs();
        }
        fl.push(if den > 0.0 { num / den } else { num });
    }
    (
        mean(fl.iter().copied()),
        fl.iter().copied().fold(0.0, f64::max),
        if tv_r > 0.0 {
            tv_a / tv_r - 1.0
        } else {
            f64::NAN
        },
    )
}

/// Frames `list` of frames × np × 3 samples.
fn pick_list(samples: &[f32], np: usize, list: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(list.len() * np * 3);
    for &f in list {
        out.extend_from_slice(&samples[f * np * 3..(f + 1) * np * 3]);
    }
    out
}

/// `bench_scene` with a frame-by-frame reference on frames iK and iK + 1 only (--ref-stride K).
#[allow(clippy::too_many_arguments)]
fn bench_scene_strided(
    args: &BenchArgs,
    scene: &Scene,
    label: &str,
    name: &str,
    configs: &[Config],
    series: &mut String,
    speedups: &mut String,
    points_csv: &mut String,
) -> Result<Vec<Row>> {
    let report = scene.validate()?;
    let k = args.ref_stride;
    let label_short = scene_label(name);
    let frames = scene.frames.count;
    let points = grid_points(
        scene,
        args.grid,
        args.include_emitters,
        &report.skipped_faces,
    );
    let np = points.len();
    for (i, p) in points.iter().enumerate() {
        let _ = writeln!(
            points_csv,
            "{label_short},{i},{},{},{},{},{},{:.6e}",
            p.object, scene.objects[p.object].name, p.face, p.uv[0], p.uv[1], p.weight
        );
    }
    let weights: Vec<f64> = points.iter().map(|p| p.weight).collect();
    let corner_objects: Vec<usize> = (0..scene.objects.len())
        .filter(|&o| {
            args.include_emitters || scene.objects[o].emission.iter().all(|e| *e == [0.0; 3])
        })
        .collect();
    let frames_a: Vec<usize> = (0..frames).step_by(k).collect();
    let frames_b: Vec<usize> = frames_a
        .iter()
        .map(|f| f + 1)
        .filter(|&f| f < frames)
        .collect();
    println!(
        "== {label}: {frames} frames, {} faces, {np} grid points ({}×{} per face); frame-by-frame reference on {} frames (every {k}th and the next), machine load {:.2}",
        scene.face_count(), args.grid, args.grid, frames_a.len() + frames_b.len(), load_avg()
    );
    let ref_cfg = Config {
        label: "reference".into(),
        method: Method::FrameByFrame,
        order: 1,
        threshold: args.ref_threshold,
        min_area: args.ref_min_area,
    };
    let (sol_a, t_a) = run_solve(&subsample_from(scene, k, 0), &ref_cfg, args.threads)?;
    let ref_a = sample_grid(&sol_a, &points, frames_a.len());
    let ref_corners = gather_corners(&sol_a, &corner_objects, frames_a.len());
    let (sol_b, t_b) = if frames_b.is_empty() {
        (None, 0.0)
    } else {
        let (s, t) = run_solve(&subsample_from(scene, k, 1), &ref_cfg, args.threads)?;
        (Some(s), t)
    };
    let ref_b = sol_b
        .as_ref()
        .map_or_else(Vec::new, |s| sample_grid(s, &points, frames_b.len()));
    save_samples(args, &ref_cfg, &ref_a, frames_a.len(), np)?;
    let st = sol_a.stats();
    let ref_row = Row {
        scene: label_short.clone(),
        frames: frames_a.len() + frames_b.len(),
        method: format!("reference_fbf_every_{k}"),
        order: 1,
        threshold: ref_cfg.threshold,
        min_area: ref_cfg.min_area,
        time_s: t_a + t_b,
        refine_s: st.refine_seconds,
        peak_mem_mb: st.peak_memory_mb,
        elements: st.elements,
        links: st.links,
        light_links: st.light_links,
        rays: st.shadow_rays,
        converged: st.converged,
        threads: st.threads,
        load_avg: load_avg(),
        ..Row::default()
    };
    report_row(&ref_row, &args.metric);
    let mut rows = vec![ref_row];
    let probe = match &args.probe {
        Some(s) => parse_probe(s, scene, &points)?,
        None => auto_probe(&ref_a, &weights, frames_a.len()),
    };
    let pp = points[probe];
    println!(
        "   probe point {probe}: {} face {} uv ({:.3}, {:.3})",
        scene.objects[pp.object].name, pp.face, pp.uv[0], pp.uv[1]
    );
    for (i, &f) in frames_a.iter().enumerate() {
        let j = 3 * (i * np + probe);
        let _ = writeln!(
            series,
            "{label_short},reference,1,{},{probe},{f},{:.5},{:.6e},{:.6e},{:.6e}",
            ref_cfg.threshold,
            scene.frames.time(f),
            ref_a[j],
            ref_a[j + 1],
            ref_a[j + 2]
        );
    }
    drop((sol_a, sol_b));
    // The row of a space-time run, and its samples on the reference's frames.
    let measure_strided = |cfg: &Config, sol: &Solution, t: f64| -> (Row, Vec<f32>) {
        let grid = sample_grid(sol, &points, frames);
        let a = pick_list(&grid, np, &frames_a);
        let mut g = grid_errors(&a, &ref_a, &weights, frames_a.len());
        let b = pick_list(&grid, np, &frames_b);
        let a0 = pick_list(&grid, np, &frames_a[..frames_b.len()]);
        let r0 = &ref_a[..frames_b.len() * np * 3];
        (g.flicker_mean, g.flicker_max, g.tv_ratio) = pair_flicker(&a0, &b, r0, &ref_b, &weights);
        let c = gather_corners(sol, &corner_objects, frames);
        let nc = c.len() / frames.max(1) / 3;
        let ca = pick_list(&c, nc, &frames_a);
        let e = sthr::metrics::relative_errors(&ca, &ref_corners, frames_a.len());
        let (jump_half, jump_max) = jumps(sol, &points, &weights, &grid, frames);
        let corner = corner_stats(&e, f64::NAN);
        let mut row = run_row(&label_short, frames, cfg, t, sol.stats(), g, corner);
        (row.jump_half, row.jump_max) = (jump_half, jump_max);
        (row, a)
    };
    if args.check_stride > 0 {
        // Cross-check: space-time at the reference threshold and floor, order --ref-order.
        let check = Config {
            label: "reference_check_space_time".into(),
            method: Method::SpaceTime,
            order: args.ref_order,
            ..ref_cfg.clone()
        };
        let (sol, t) = run_solve(scene, &check, args.threads)?;
        let (row, _) = measure_strided(&check, &sol, t);
        report_row(&row, &args.metric);
        rows.push(row);
    }
    let mut sweep = Vec::new();
    for cfg in configs {
        if args.fbf_on_reference_frames && cfg.method == Method::FrameByFrame {
            // The reference's frames only, solved as the reference was; time extrapolated.
            let (sa, ta) = run_solve(&subsample_from(scene, k, 0), cfg, args.threads)?;
            let (sb, tb) = if frames_b.is_empty() {
                (None, 0.0)
            } else {
                let (s, t) = run_solve(&subsample_from(scene, k, 1), cfg, args.threads)?;
                (Some(s), t)
            };
            let solved = frames_a.len() + frames_b.len();
            let t = (ta + tb) * frames as f64 / solved as f64;
            let a = sample_grid(&sa, &points, frames_a.len());
            save_samples(args, cfg, &a, frames_a.len(), np)?;
            let mut g = grid_errors(&a, &ref_a, &weights, frames_a.len());
            let b = sb
                .as_ref()
                .map_or_else(Vec::new, |s| sample_grid(s, &points, frames_b.len()));
            let a0 = &a[..frames_b.len() * np * 3];
            let r0 = &ref_a[..frames_b.len() * np * 3];
            (g.flicker_mean, g.flicker_max, g.tv_ratio) =
                pair_flicker(a0, &b, r0, &ref_b, &weights);
            let c = gather_corners(&sa, &corner_objects, frames_a.len());
            let e = sthr::metrics::relative_errors(&c, &ref_corners, frames_a.len());
            println!(
                "   fbf threshold {}: {solved} of {frames} frames solved in {:.2} s, extrapolated to {t:.2} s",
                cfg.threshold,
                ta + tb
            );
            let corner = corner_stats(&e, f64::NAN);
            let row = run_row(&label_short, frames, cfg, t, sa.stats(), g, corner);
            report_row(&row, &args.metric);
            sweep.push(row);
            continue;
        }
        let (sol, t) = run_solve(scene, cfg, args.threads)?;
        let (row, samples) = measure_strided(cfg, &sol, t);
        report_row(&row, &args.metric);
        save_samples(args, cfg, &samples, frames_a.len(), np)?;
        push_series(
            series,
            &label_short,
            &cfg.label,
            cfg.order,
            cfg.threshold,
            probe,
            &sample_grid(&sol, &points[probe..=probe], frames),
            scene,
        );
        sweep.push(row);
    }
    speedup_table(&label_short, &sweep, &args.metric, speedups);
    rows.extend(sweep);
    Ok(rows)
}

/// Read a little-endian float32 C-order .npy file: (shape, data).
fn read_npy_f32(path: &Path) -> Result<(Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        bail!("{}: not a .npy file", path.display());
    }
    let (hlen, start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => bail!("{}: unsupported .npy version {v}", path.display()),
    };
    let header = std::str::from_utf8(bytes.get(start..start + hlen).context("short header")?)
        .context("header is not text")?;
    if !header.contains("'<f4'") || header.contains("'fortran_order': True") {
        bail!(
            "{}: expected little-endian float32 in C order, header {header}",
            path.display()
        );
    }
    let shape_txt = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split('(').nth(1))
        .and_then(|s| s.split(')').next())
        .context("no shape in the header")?;
    let shape: Vec<usize> = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().context("bad shape"))
        .collect::<Result<_>>()?;
    let n: usize = shape.iter().product();
    let body = &bytes[start + hlen..];
    if body.len() != 4 * n {
        bail!(
            "{}: {} data bytes, expected {}",
            path.display(),
            body.len(),
            4 * n
        );
    }
    let data = body
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((shape, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_in_log_space() {
        let fr = [(1.0, 0.1), (10.0, 0.01)];
        let t = time_at(&fr, 0.1f64.sqrt() * 0.1).unwrap_or(0.0);
        assert!((t - 10f64.sqrt()).abs() < 1e-9, "{t}");
        assert!(time_at(&fr, 0.2).is_none());
        assert!(time_at(&fr, 0.001).is_none());
    }

    #[test]
    fn front_drops_dominated_runs() {
        let mk = |t: f64, e: f64| Row {
            time_s: t,
            grid: ErrorStats {
                l2_mean: e,
                ..ErrorStats::default()
            },
            ..Row::default()
        };
        let rows = [mk(1.0, 0.1), mk(2.0, 0.2), mk(3.0, 0.05)];
        let refs: Vec<&Row> = rows.iter().collect();
        assert_eq!(front(&refs, "grid_l2_mean"), vec![(1.0, 0.1), (3.0, 0.05)]);
    }

    #[test]
    fn grid_errors_of_a_scaled_field() {
        // a = 1.1 × r everywhere: relative L1 = L2 = 0.1 in every frame, no flicker beyond the
        // scaled change, TV ratio 0.1.
        let r: Vec<f32> = (0..2 * 3 * 3).map(|i| 1.0 + (i / 9) as f32).collect();
        let a: Vec<f32> = r.iter().map(|x| x * 1.1).collect();
        let e = grid_errors(&a, &r, &[1.0, 2.0, 1.0], 2);
        assert!((e.l1_mean - 0.1).abs() < 1e-6 && (e.l2_max - 0.1).abs() < 1e-6);
        assert!((e.tv_ratio - 0.1).abs() < 1e-6);
        assert!((e.flicker_mean - 0.1).abs() < 1e-6);
    }
}
