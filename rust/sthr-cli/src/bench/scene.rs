//! One scene of `sthr bench` with a reference at every frame: load the scene (handing it to
//! `strided` with `--ref-stride`), the reference solve (or an external one), the optional
//! cross-check of the reference by the other method, then the sweep and its speed-up table.

use super::args::{probe, BenchArgs, Config, RefMethod};
use super::frames::{pick_frames, subsample};
use super::grid::{corner_objects, gather_corners, sample_grid, scene_points};
use super::metrics::{grid_errors, ErrorStats};
use super::npy::{read_npy_f32, save_samples};
use super::report::{push_run_series, push_series, report_row, scene_label, Row, Texts};
use super::speedup::speedup_table;
use super::strided::bench_scene_strided;
use super::sweep::{load_avg, measure, run_solve, GATHER_SECONDS};
use crate::{load, SceneArg};
use anyhow::{bail, Result};
use std::path::PathBuf;
use sthr::Method;

/// The rows of one scene (`name`: a built-in scene or a .json file); its points, series and
/// speed-ups are appended to `texts`.
pub(super) fn bench_scene(
    args: &BenchArgs,
    name: &str,
    configs: &[Config],
    texts: &mut Texts,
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
        return bench_scene_strided(args, &scene, &label, name, configs, texts);
    }
    let report = scene.validate()?;
    let series = &mut texts.series;
    let label_short = scene_label(name);
    let frames = scene.frames.count;
    let points = scene_points(
        args,
        &scene,
        &label_short,
        &report.skipped_faces,
        &mut texts.points_csv,
    );
    let corner_objects = corner_objects(args, &scene);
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
    let probe = probe(args, &scene, &points, &ref_grid, &weights, frames)?;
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
    push_run_series(
        series,
        &label_short,
        &ref_cfg,
        probe,
        &ref_sol,
        &points,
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
            corner: ErrorStats::no_corners(),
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
        push_run_series(series, &label_short, cfg, probe, &sol, &points, &scene);
        sweep.push(row);
    }
    speedup_table(&label_short, &sweep, &args.metric, &mut texts.speedups);
    rows.extend(sweep);
    Ok(rows)
}
