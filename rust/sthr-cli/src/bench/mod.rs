//! `sthr bench`: run time against error for the space-time methods (Haar, M2, M3) and the
//! frame-by-frame baseline, on built-in scenes or scene files (DESIGN.md §7, notes/theory.md §6.1).
//!
//! For each scene: one converged reference solve, then a sweep of thresholds per method. Every run
//! is sampled on a fixed n×n grid of points inside every face (area-weighted) and at the face
//! corners, at every frame, and compared with the reference. One CSV row per run goes to
//! `OUT/runs.csv`, the radiance at a probe point over time to `OUT/series.csv`, the speed-ups at
//! equal error to `OUT/speedups.csv`, and a table to standard output. docs/benchmarks.md explains
//! the choices.
//!
//! The module tree, by concept:
//! - `args`: the command line (`BenchArgs`), the sweep's configurations, `--probe`;
//! - `scene`: one scene with a reference at every frame (reference, check, sweep);
//! - `strided`: one scene with a frame-by-frame reference on every K-th frame (`--ref-stride`);
//! - `sweep`: one solve (options, cancel, timing, memory) and its measured row;
//! - `grid`: the sample points and sampling a solution on them;
//! - `metrics`: error statistics against the reference, jumps, the automatic probe;
//! - `frames`: sub-clips and frame picks for strided references and checks;
//! - `npy`: reading and writing `.npy` samples;
//! - `report`: rows of runs.csv, series.csv and the other texts, the printed table;
//! - `speedup`: Pareto fronts, interpolation at equal error, the speed-up table.

mod args;
mod frames;
mod grid;
mod metrics;
mod npy;
mod report;
mod scene;
mod speedup;
mod strided;
mod sweep;

pub use args::BenchArgs;

use anyhow::{Context, Result};
use report::{write, Texts, COLUMNS};

/// Run `sthr bench`.
///
/// # Errors
/// Bad arguments, a failed or cancelled solve, files that cannot be written.
pub fn run(args: &BenchArgs) -> Result<()> {
    sweep::set_options(args);
    let configs = args::configs(args)?;
    ctrlc::set_handler(|| {
        if let Ok(g) = sweep::CURRENT.lock() {
            if let Some(p) = g.as_ref() {
                p.cancel();
            }
        }
    })
    .context("installing the Ctrl-C handler")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;

    let mut rows = Vec::new();
    let mut texts = Texts::new();
    for name in &args.scenes {
        let scene_rows = scene::bench_scene(args, name, &configs, &mut texts)?;
        rows.extend(scene_rows);
    }
    let mut csv = COLUMNS.join(",");
    csv.push('\n');
    for r in &rows {
        csv.push_str(&r.csv());
        csv.push('\n');
    }
    write(&args.out.join("runs.csv"), &csv)?;
    write(&args.out.join("series.csv"), &texts.series)?;
    write(&args.out.join("speedups.csv"), &texts.speedups)?;
    write(&args.out.join("points.csv"), &texts.points_csv)?;
    println!(
        "wrote {}/{{runs,series,speedups,points}}.csv",
        args.out.display()
    );
    Ok(())
}
