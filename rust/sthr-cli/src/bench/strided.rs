//! One scene of `sthr bench` with `--ref-stride K`: a frame-by-frame reference on frames iK and
//! iK + 1 only (errors on the first, flicker on the pairs), the optional space-time check, and the
//! sweep (frame-by-frame runs on the reference's frames only with `--fbf-on-reference-frames`).

use super::args::{probe, BenchArgs, Config};
use super::frames::{pick_list, subsample_from};
use super::grid::{corner_objects, gather_corners, sample_grid, scene_points};
use super::metrics::{corner_stats, grid_errors, jumps, pair_flicker};
use super::npy::save_samples;
use super::report::{push_run_series, report_row, scene_label, Row, Texts};
use super::speedup::speedup_table;
use super::sweep::{load_avg, run_row, run_solve};
use anyhow::Result;
use std::fmt::Write as _;
use sthr::{Method, Scene, Solution};

/// `bench_scene` with a frame-by-frame reference on frames iK and iK + 1 only (--ref-stride K).
#[allow(clippy::too_many_arguments)]
pub(super) fn bench_scene_strided(
    args: &BenchArgs,
    scene: &Scene,
    label: &str,
    name: &str,
    configs: &[Config],
    texts: &mut Texts,
) -> Result<Vec<Row>> {
    let report = scene.validate()?;
    let series = &mut texts.series;
    let k = args.ref_stride;
    let label_short = scene_label(name);
    let frames = scene.frames.count;
    let points = scene_points(
        args,
        scene,
        &label_short,
        &report.skipped_faces,
        &mut texts.points_csv,
    );
    let np = points.len();
    let weights: Vec<f64> = points.iter().map(|p| p.weight).collect();
    let corner_objects = corner_objects(args, scene);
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
    let probe = probe(args, scene, &points, &ref_a, &weights, frames_a.len())?;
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
        push_run_series(series, &label_short, cfg, probe, &sol, &points, scene);
        sweep.push(row);
    }
    speedup_table(&label_short, &sweep, &args.metric, &mut texts.speedups);
    rows.extend(sweep);
    Ok(rows)
}
