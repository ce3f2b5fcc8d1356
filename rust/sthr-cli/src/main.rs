//! `sthr`: solve a scene file or a built-in scene with space-time hierarchical radiosity.
//!
//! ```text
//! sthr solve SCENE.json --out DIR        solve a scene file, write radiance per frame
//! sthr solve --scene spots --out DIR     solve a built-in scene
//! sthr info SCENE.json | --scene NAME    summarise a scene
//! sthr export --scene NAME FILE.json     write a built-in scene as a scene file
//! sthr bench --scenes spots --out DIR     run time against error (docs/benchmarks.md)
//! ```

mod bench;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use sthr::{scenes, Method, Progress, Scene, Settings};

#[derive(Parser)]
#[command(
    name = "sthr",
    version,
    about = "Space-time hierarchical radiosity for animated scenes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Solve a scene and write per-corner radiance for every frame (.npy) and statistics.
    Solve(SolveArgs),
    /// Print a summary of a scene.
    Info(SceneArg),
    /// Write a built-in scene as a JSON scene file.
    Export {
        /// Built-in scene name.
        #[arg(long)]
        scene: String,
        /// Override the number of frames of the built-in scene.
        #[arg(long)]
        frames: Option<usize>,
        /// Output file.
        file: PathBuf,
    },
    /// Run time against error: a reference, then a threshold sweep per method (docs/benchmarks.md).
    Bench(bench::BenchArgs),
}

#[derive(Args)]
struct SceneArg {
    /// Scene file (JSON, docs/scene-format.md).
    file: Option<PathBuf>,
    /// A built-in scene instead: cornell, spots, closed_box, moving_box_room, case_a, case_b.
    #[arg(long)]
    scene: Option<String>,
    /// Override the number of frames of a built-in scene.
    #[arg(long)]
    frames: Option<usize>,
    /// Detail of a built-in scene that has one: quads per side of each SPOTS wall (spots), or
    /// the SHELF/ROBOTS detail level (each doubling ≈ doubles the polygons).
    #[arg(long)]
    detail: Option<usize>,
}

#[derive(Clone, Copy, ValueEnum)]
enum Quality {
    Preview,
    Default,
    Production,
}

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    SpaceTime,
    FrameByFrame,
}

#[derive(Args)]
struct SolveArgs {
    #[command(flatten)]
    scene: SceneArg,
    /// Output folder.
    #[arg(long, short)]
    out: PathBuf,
    /// Quality preset.
    #[arg(long, value_enum, default_value = "default")]
    quality: Quality,
    /// Space-time (default) or the frame-by-frame baseline.
    #[arg(long, value_enum, default_value = "space-time")]
    method: MethodArg,
    /// Time basis order: 1 (Haar), 2 (M2, linear), 3.
    #[arg(long)]
    order: Option<usize>,
    /// Refinement threshold (relative to the scene's radiance scale).
    #[arg(long)]
    threshold: Option<f64>,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Stop with an error above this estimated memory (MB).
    #[arg(long)]
    memory_budget_mb: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Turn lazy clustering off: link every pair of faces at the start (O(n²), for comparison;
    /// see docs/algorithm.md).
    #[arg(long)]
    no_clustering: bool,
    /// Cluster scenes from this many faces up (default 1000; 0 = always).
    #[arg(long)]
    clustering_min_faces: Option<usize>,
    /// Turn off the time-constant-kernel skip (to measure what it saves).
    #[arg(long)]
    no_skip_constant: bool,
    /// Turn off shaft culling of shadow rays (to measure what it saves).
    #[arg(long)]
    no_shaft_culling: bool,
    /// With --final-gather: read a leaf emitter close to the gathered point with its shape
    /// (bilinear through the radiance its links deliver at its quarters' centres) rather than
    /// its mean: rooms' corners and contact edges come out closer, at 1.3–5× the output time
    /// (see docs/algorithm.md).
    #[arg(long)]
    leaf_shapes: bool,
    /// Keep links whose reflected radiance stays below this fraction of ε unrefined (default 0:
    /// off; see docs/algorithm.md).
    #[arg(long)]
    transfer_cutoff: Option<f64>,
    /// Write corner radiance by final gather: every link of a corner's leaf and its ancestors
    /// is evaluated at the corner (sharp shadow and light edges; slower, keeps the links)
    #[arg(long)]
    final_gather: bool,
}

/// Read the scene file, or build the built-in scene. A built-in scene's per-frame tracks are
/// allocated as it is built, so `--frames N` is first checked against the memory the solve
/// would need (estimated from the scene built at two frames, `sthr::budget`).
fn load(arg: &SceneArg, settings: &Settings) -> Result<(Scene, String)> {
    if let (Some(n), Some(name), None) = (arg.frames, &arg.scene, &arg.file) {
        if n > 2 {
            let (probe, _) = build(&SceneArg {
                file: None,
                scene: Some(name.clone()),
                frames: Some(2),
                detail: arg.detail,
            })?;
            sthr::budget::check_for_frames(&probe, settings, n as u64)?;
        }
    }
    build(arg)
}

fn build(arg: &SceneArg) -> Result<(Scene, String)> {
    match (&arg.file, &arg.scene) {
        (Some(f), None) => Ok((Scene::read(f)?, f.display().to_string())),
        (None, Some(name)) => {
            let frames_or = |d: usize| arg.frames.unwrap_or(d);
            if let Some(d) = arg.detail {
                let mut s = match name.as_str() {
                    "spots" => scenes::spots_subdivided(frames_or(600), d),
                    "shelf" => scenes::shelf_with(d, frames_or(scenes::SHELF_FRAMES)),
                    "robots" => scenes::robots_with(d, frames_or(scenes::ROBOTS_FRAMES)),
                    // Cells per metre.
                    "lit_room" => scenes::lit_room(frames_or(24), 1.0 / d.max(1) as f64),
                    n => {
                        bail!("scene '{n}' has no --detail (spots, shelf, robots and lit_room do)")
                    }
                };
                s.version = sthr::scene::SCENE_FORMAT_VERSION;
                return Ok((s, format!("built-in '{name}' at detail {d}")));
            }
            let mut s = match (name.as_str(), arg.frames) {
                ("cornell", Some(n)) => scenes::cornell(n),
                ("spots", Some(n)) => scenes::spots(n),
                ("spots_fine", Some(n)) => scenes::spots_subdivided(n, 8),
                ("spots_2k", Some(n)) => scenes::spots_subdivided(n, 18),
                ("mostly_static", Some(n)) => scenes::mostly_static(n),
                ("moving_box_room", Some(n)) => scenes::moving_box_room(0.5, n),
                ("case_a", Some(n)) => scenes::case_a(n),
                ("case_b", Some(n)) => scenes::case_b(n),
                ("shelf", Some(n)) => scenes::shelf_with(scenes::SHELF_DETAIL, n),
                ("robots", Some(n)) => scenes::robots_with(scenes::ROBOTS_DETAIL, n),
                ("lamp_room", Some(n)) => scenes::lamp_room(n),
                ("lit_room", Some(n)) => scenes::lit_room(n, 0.2),
                (n, _) => scenes::by_name(n).with_context(|| {
                    format!(
                        "unknown scene '{n}'; built-in scenes: {}",
                        scenes::NAMES.join(", ")
                    )
                })?,
            };
            s.version = sthr::scene::SCENE_FORMAT_VERSION;
            Ok((s, format!("built-in '{name}'")))
        }
        (Some(_), Some(_)) => bail!("give either a scene file or --scene, not both"),
        (None, None) => bail!("give a scene file or --scene NAME"),
    }
}

/// Runs the command; a failure prints its message and causes on one line ("error: …: …") and
/// exits with status 1. (Returned from `main`, anyhow also printed a stack backtrace whenever
/// `RUST_BACKTRACE` was set, under an error that already names the object and face.)
fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Info(arg) => {
            let (scene, label) = load(&arg, &Settings::default())?;
            let report = scene.validate()?;
            println!("scene      {label}");
            println!(
                "frames     {} from {} at {} fps ({:.2} s)",
                scene.frames.count,
                scene.frames.start,
                scene.frames.fps,
                scene.frames.duration()
            );
            println!("objects    {}", scene.objects.len());
            for o in &scene.objects {
                let moving = o.world_from_object.len() > 1
                    && o.world_from_object.windows(2).any(|w| w[0] != w[1]);
                println!(
                    "  {:<16} {:>6} faces{}",
                    o.name,
                    o.mesh.face_sizes.len(),
                    if moving { "  (moving)" } else { "" }
                );
            }
            println!("lights     {}", scene.lights.len());
            println!(
                "faces      {} ({} skipped: {} with zero area, {} duplicates)",
                scene.face_count(),
                report.skipped_faces.len(),
                report.degenerate_faces.len(),
                report.duplicate_faces.len()
            );
            for w in &report.warnings {
                println!("warning    {w}");
            }
        }
        Command::Export {
            scene,
            frames,
            file,
        } => {
            let (s, _) = load(
                &SceneArg {
                    file: None,
                    scene: Some(scene),
                    frames,
                    detail: None,
                },
                &Settings::default(),
            )?;
            std::fs::write(&file, s.to_json())
                .with_context(|| format!("writing {}", file.display()))?;
            println!("wrote {}", file.display());
        }
        Command::Solve(args) => solve(&args)?,
        Command::Bench(args) => bench::run(&args)?,
    }
    Ok(())
}

fn solve(args: &SolveArgs) -> Result<()> {
    let mut settings = match args.quality {
        Quality::Preview => Settings::preview(),
        Quality::Default => Settings::default(),
        Quality::Production => Settings::production(),
    };
    settings.method = match args.method {
        MethodArg::SpaceTime => Method::SpaceTime,
        MethodArg::FrameByFrame => Method::FrameByFrame,
    };
    if let Some(o) = args.order {
        settings.order = o;
    }
    if let Some(t) = args.threshold {
        settings.threshold = t;
    }
    settings.threads = args.threads;
    settings.memory_budget_mb = args.memory_budget_mb;
    settings.clustering = !args.no_clustering;
    if let Some(n) = args.clustering_min_faces {
        settings.clustering_min_faces = n;
    }
    settings.skip_constant_kernels = !args.no_skip_constant;
    settings.shaft_culling = !args.no_shaft_culling;
    settings.leaf_shapes = args.leaf_shapes;
    if let Some(c) = args.transfer_cutoff {
        settings.transfer_cutoff = c;
    }
    settings.final_gather = args.final_gather;
    let (scene, label) = load(&args.scene, &settings)?;
    // Problems that do not stop the solve (skipped faces, nothing emitting), before it starts.
    if let Ok(report) = scene.validate() {
        for w in &report.warnings {
            eprintln!("warning: {w}");
        }
    }

    let progress = Arc::new(Progress::new());
    {
        let p = Arc::clone(&progress);
        ctrlc::set_handler(move || p.cancel()).context("installing the Ctrl-C handler")?;
    }
    let worker = {
        let p = Arc::clone(&progress);
        let settings = settings.clone();
        std::thread::spawn(move || sthr::solve(&scene, &settings, &p))
    };
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new(1000);
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {percent:>3}% {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    };
    bar.set_message(format!("solving {label}"));
    while !worker.is_finished() {
        bar.set_position((progress.fraction() * 1000.0) as u64);
        bar.set_message(progress.message());
        std::thread::sleep(Duration::from_millis(100));
    }
    bar.finish_and_clear();
    let solution = match worker.join() {
        Ok(Ok(s)) => s,
        Ok(Err(sthr::Error::Cancelled)) => bail!("cancelled; nothing was written"),
        Ok(Err(e)) => return Err(e.into()),
        Err(_) => bail!("the solver thread panicked (a bug: please report it with the scene)"),
    };
    solution.write_dir(&args.out)?;
    let s = solution.stats();
    println!(
        "solved {label}: {} frames, method {}, order {}",
        solution.frames().count,
        s.method,
        s.order
    );
    println!(
        "  time       {:.2} s (refine {:.2}, gather {:.2}, push-pull {:.2}, output {:.2})",
        s.total_seconds, s.refine_seconds, s.gather_seconds, s.push_pull_seconds, s.output_seconds
    );
    println!("  hierarchy  {} elements ({} leaves), {} links + {} light links, {} space / {} time splits, {} cluster links split in time", s.elements, s.leaves, s.links, s.light_links, s.space_splits, s.time_splits, s.cluster_time_splits);
    println!(
        "  work       {} shadow rays, {} interactions, {} iterations ({})",
        s.shadow_rays,
        s.interactions,
        s.iterations,
        if s.converged {
            "converged"
        } else {
            "NOT converged"
        }
    );
    println!(
        "  memory     {:.1} MB peak resident; elements {:.1} MB, links {:.1} MB",
        s.peak_memory_mb,
        s.element_bytes as f64 / 1e6,
        s.link_bytes as f64 / 1e6
    );
    if s.negative_clamped > 0 {
        println!(
            "  clamped    {} negative corner samples",
            s.negative_clamped
        );
    }
    println!("  wrote      {}", args.out.join("solution.json").display());
    Ok(())
}
