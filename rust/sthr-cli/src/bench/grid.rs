//! Where a run is sampled: the n×n grid of points inside every face (`Point`, `grid_points`), the
//! radiance of a solution at those points and frames (`sample_grid`), and at the corners of chosen
//! objects (`gather_corners`).

use super::args::BenchArgs;
use super::sweep::{GATHER_SECONDS, SAMPLE_THREADS};
use std::fmt::Write as _;
use std::time::Instant;
use sthr::{Scene, Solution};

/// A sample point: (object, face, face parameters, area weight; 0 = not counted).
#[derive(Debug, Clone, Copy)]
pub(super) struct Point {
    pub(super) object: usize,
    pub(super) face: usize,
    pub(super) uv: [f64; 2],
    pub(super) weight: f64,
}

/// The n×n grid of every face: quads at the cell centres ((i+½)/n, (j+½)/n), triangles at the
/// centroids of the n² sub-triangles of the regular subdivision; weight = face area / n² (0 for
/// skipped faces, and for emitting faces unless `include_emitters`).
pub(super) fn grid_points(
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
pub(super) fn sample_grid(sol: &Solution, points: &[Point], frames: usize) -> Vec<f32> {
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
pub(super) fn gather_corners(sol: &Solution, objects: &[usize], frames: usize) -> Vec<f32> {
    let mut out = Vec::new();
    for f in 0..frames {
        for &o in objects {
            let c = sol.corner_count(o) * 3;
            out.extend_from_slice(&sol.corner_radiance(o)[f * c..(f + 1) * c]);
        }
    }
    out
}

/// The grid points of a scene at `--grid` (`grid_points`), each written as a row of points.csv.
pub(super) fn scene_points(
    args: &BenchArgs,
    scene: &Scene,
    label_short: &str,
    skipped: &[(usize, usize)],
    points_csv: &mut String,
) -> Vec<Point> {
    let points = grid_points(scene, args.grid, args.include_emitters, skipped);
    for (i, p) in points.iter().enumerate() {
        let _ = writeln!(
            points_csv,
            "{label_short},{i},{},{},{},{},{},{:.6e}",
            p.object, scene.objects[p.object].name, p.face, p.uv[0], p.uv[1], p.weight
        );
    }
    points
}

/// The objects whose corners are compared: those that emit nothing, unless `--include-emitters`.
pub(super) fn corner_objects(args: &BenchArgs, scene: &Scene) -> Vec<usize> {
    (0..scene.objects.len())
        .filter(|&o| {
            args.include_emitters || scene.objects[o].emission.iter().all(|e| *e == [0.0; 3])
        })
        .collect()
}
