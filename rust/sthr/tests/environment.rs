//! The environment light (`LightKind::Environment`, Blender's World background): a uniform sky
//! of radiance L at infinity. A receiver point gathers E/π = L·V̄, V̄ the cosine-weighted
//! unoccluded fraction of its hemisphere, estimated with M = `ENV_DIRECTIONS` stratified shadow
//! rays (`ENV_RINGS` rings in u = sin²θ × `ENV_WEDGES` wedges in φ, one jittered direction per
//! stratum). Unoccluded and enclosed the estimate is exact; elsewhere only the strata a shadow
//! boundary crosses err, each by at most 1/M: the tolerances below are derived from that.

use std::f64::consts::PI;
use sthr::scene::{Light, LightKind, Mesh, Scene, IDENTITY};
use sthr::scenes::{box_mesh, grid_mesh, quad_mesh};
use sthr::transport::{ENV_DIRECTIONS, ENV_RINGS, ENV_WEDGES};
use sthr::{solve, Progress, Settings};

fn sky(color: [f64; 3], intensity: Vec<f64>) -> Light {
    Light {
        name: "world".into(),
        radius: 0.0,
        kind: LightKind::Environment,
        position: Vec::new(),
        direction: Vec::new(),
        color: vec![color],
        intensity,
    }
}

/// The square [−1, 1]² at height z as n × n quads, facing +z (`up`) or −z.
fn square(z: f64, n: usize, up: bool) -> Mesh {
    let mut c = [
        [-1.0, -1.0, z],
        [1.0, -1.0, z],
        [1.0, 1.0, z],
        [-1.0, 1.0, z],
    ];
    if !up {
        c.reverse();
    }
    grid_mesh(c, n)
}

/// Relative agreement of an f32 output with an f64 closed form: the output's rounding (2⁻²⁴)
/// and the solver's sums of quadrature weights (≈ 1e-15 each) — far below any sampling error.
fn close(got: f32, want: f64) -> bool {
    (f64::from(got) - want).abs() <= 1e-6 * want.abs().max(1e-30)
}

/// (a) A one-sided ρ = 0.5 square (4 × 4 quads) facing up under a sky of colour
/// (0.8, 0.6, 0.4) × intensity 1.5: nothing occludes its hemisphere, so every ray of every
/// estimate escapes, V̄ = 1 exactly, and every vertex has L = ρ·L_sky: only rounding is left
/// (the tolerance of `close`). The same square two-sided gathers on both faces, and its output
/// is its front's, as Cycles bakes it: ρ·L_sky again (its back, lit the same, is not added).
#[test]
fn open_plane_reflects_rho_times_sky() {
    let color = [0.8, 0.6, 0.4];
    for two_sided in [false, true] {
        let mut scene = Scene::new(1, 2, 24.0);
        let o = scene.add_object(
            "plane",
            square(0.0, 4, true),
            [0.5; 3],
            [0.0; 3],
            vec![IDENTITY],
        );
        scene.objects[o].two_sided = two_sided;
        scene.add_light(sky(color, vec![1.5]));
        let report = scene.validate().expect("valid");
        assert!(report.warnings.is_empty(), "{:?}", report.warnings);
        let sol = solve(&scene, &Settings::default(), &Progress::new()).expect("solve");
        assert!(sol.stats.shadow_rays > 0, "the sky's rays were not traced");
        assert!(
            sol.stats.back_shown.is_empty(),
            "{:?}",
            sol.stats.back_shown
        );
        let rad = sol.corner_radiance(0);
        for (k, got) in rad.iter().enumerate() {
            let want = 0.5 * color[k % 3] * 1.5;
            assert!(
                close(*got, want),
                "two_sided {two_sided}, value {k}: {got} vs {want}"
            );
        }
    }
}

/// (a′) The sky's intensity ramps 1 → 2 → 3 over three frames. Solved frame by frame, each
/// frame is the static case of (a): ρ·L_sky(frame) to rounding. Over the whole animation the
/// space-time solve represents the ramp with its time basis (the light held at 3 through the
/// last frame is not linear in time, and the deepest time level is 3/4 of a frame), so its
/// error is that of its time resolution, the same for any light: on the open plane the sky must
/// give exactly what a sun of irradiance π·L_sky(t) overhead gives (E = π·L at every point
/// for both), to rounding.
#[test]
fn open_plane_follows_an_animated_sky() {
    let intensity = vec![1.0, 2.0, 3.0];
    let mut scene = Scene::new(1, 3, 24.0);
    scene.add_object(
        "plane",
        square(0.0, 2, true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_light(sky([1.0; 3], intensity.clone()));
    let frames = Settings {
        method: sthr::Method::FrameByFrame,
        ..Settings::default()
    };
    let sol = solve(&scene, &frames, &Progress::new()).expect("solve");
    let per_frame = sol.corner_count(0) * 3;
    for (k, got) in sol.corner_radiance(0).iter().enumerate() {
        let want = 0.5 * intensity[k / per_frame];
        assert!(
            close(*got, want),
            "frame {}: {got} vs {want}",
            k / per_frame
        );
    }
    let mut with_sun = scene.clone();
    with_sun.lights[0] = Light {
        intensity: intensity.iter().map(|v| PI * v).collect(),
        ..Light::sun("sun", [0.0, 0.0, -1.0], 0.0)
    };
    let settings = Settings::default();
    let a = solve(&scene, &settings, &Progress::new()).expect("solve");
    let b = solve(&with_sun, &settings, &Progress::new()).expect("solve");
    let (ra, rb) = (a.corner_radiance(0), b.corner_radiance(0));
    assert!(
        ra.iter().zip(rb).all(|(x, y)| close(*x, f64::from(*y))),
        "sky {ra:?}\nsun {rb:?}"
    );
    // Not trivially: the ramp is followed (frame 2 is brighter than frame 0).
    assert!(ra[2 * per_frame] > 2.0 * ra[0], "{ra:?}");
}

/// (b) A closed box (ρ = 0.5, normals inward) under a bright sky: every ray from every inner
/// point hits a wall, so V̄ = 0 exactly and the box is black, with and without shaft culling,
/// with and without the final gather (the sky's rays are traced: it is not skipped).
#[test]
fn closed_box_under_a_sky_is_black() {
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "box",
        box_mesh([0.0; 3], [1.0, 2.0, 1.5], true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_light(sky([1.0; 3], vec![1000.0]));
    for (culling, gather) in [(true, false), (false, true)] {
        let settings = Settings {
            shaft_culling: culling,
            final_gather: gather,
            ..Settings::default()
        };
        let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
        assert!(sol.stats.shadow_rays >= ENV_DIRECTIONS as u64);
        let rad = sol.corner_radiance(0);
        assert!(rad.iter().all(|v| *v == 0.0), "light leaks in: {rad:?}");
    }
}

/// Form factor from a point to a parallel rectangle a × b whose corner lies straight above the
/// point at height h (Howell's catalogue, differential element to parallel rectangle).
fn corner_factor(a: f64, b: f64, h: f64) -> f64 {
    let (x, y) = (a / h, b / h);
    let (sx, sy) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
    (x / sx * (y / sx).atan() + y / sy * (x / sy).atan()) / (2.0 * PI)
}

/// Height of the walls of the open box of [`open_box_floor_sees_the_opening`].
const WALL: f64 = 1.0;

/// View factor from floor point (x, y) to the opening [−1, 1]² at height `WALL`: four corner
/// rectangles.
fn opening_factor(x: f64, y: f64) -> f64 {
    let mut f = 0.0;
    for a in [1.0 - x, 1.0 + x] {
        for b in [1.0 - y, 1.0 + y] {
            f += corner_factor(a, b, WALL);
        }
    }
    f
}

/// Bound on N_b, the strata of the estimate at floor point (x, y) that the opening's edge
/// crosses. Seen from the point, direction φ leaves through the opening while
/// u = sin²θ < u_b(φ) = d²/(d² + h²), d(φ) the horizontal distance to the wall's top edge. In
/// each of the W wedges the boundary covers a range Δ_j of u, which meets at most R·Δ_j + 2 of
/// the R rings; Σ Δ_j is at most the total variation of u_b around the circle. So
/// N_b ≤ 2W + R·TV(u_b), whatever the orientation of the wedges.
fn boundary_strata(x: f64, y: f64) -> f64 {
    let steps = 100_000;
    let ub = |phi: f64| {
        let (c, s) = (phi.cos(), phi.sin());
        let tx = if c > 0.0 {
            (1.0 - x) / c
        } else if c < 0.0 {
            (-1.0 - x) / c
        } else {
            f64::INFINITY
        };
        let ty = if s > 0.0 {
            (1.0 - y) / s
        } else if s < 0.0 {
            (-1.0 - y) / s
        } else {
            f64::INFINITY
        };
        let d = tx.min(ty);
        d * d / (d * d + WALL * WALL)
    };
    let mut tv = 0.0;
    let mut prev = ub(0.0);
    for k in 1..=steps {
        let u = ub(2.0 * PI * k as f64 / steps as f64);
        tv += (u - prev).abs();
        prev = u;
    }
    2.0 * ENV_WEDGES as f64 + ENV_RINGS as f64 * tv
}

/// (c) The floor (ρ = 0.5) of an open-topped box: black walls (ρ = 0) of height 1 around
/// [−1, 1]², no lid, under a sky L = 1. A floor point x sees the sky through the opening only,
/// so its irradiance is E(x) = π·L·F(x), F the point-to-parallel-square view factor; with black
/// walls nothing else reaches it, and the final gather reads B(x) = ρ·L·V̂(x) at the point.
///
/// Tolerances from M: per point, |V̂ − F| ≤ N_b/M (only boundary strata err, each by ≤ 1/M);
/// the strata are jittered independently, so each error has variance ≤ N_b/(4M²): over P
/// points the mean error is within 4·√(Σ N_b)/(2M·P) and the mean squared error below twice
/// its bound Σ N_b/(4M²P) (a wrong or missing jitter would exceed one or the other).
/// The centre's irradiance is checked against π·L·F on its own, to N_b/M and to four standard
/// deviations. The solve is also identical
/// with one and with two threads.
#[test]
fn open_box_floor_sees_the_opening() {
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "floor",
        square(0.0, 1, true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let walls = [
        [
            [-1.0, -1.0, 0.0],
            [-1.0, 1.0, 0.0],
            [-1.0, 1.0, WALL],
            [-1.0, -1.0, WALL],
        ],
        [
            [1.0, 1.0, 0.0],
            [1.0, -1.0, 0.0],
            [1.0, -1.0, WALL],
            [1.0, 1.0, WALL],
        ],
        [
            [1.0, -1.0, 0.0],
            [-1.0, -1.0, 0.0],
            [-1.0, -1.0, WALL],
            [1.0, -1.0, WALL],
        ],
        [
            [-1.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
            [1.0, 1.0, WALL],
            [-1.0, 1.0, WALL],
        ],
    ];
    for (i, w) in walls.into_iter().enumerate() {
        scene.add_object(
            format!("wall{i}"),
            quad_mesh(w),
            [0.0; 3],
            [0.0; 3],
            vec![IDENTITY],
        );
    }
    scene.add_light(sky([1.0; 3], vec![1.0]));
    let settings = Settings {
        final_gather: true,
        threads: 2,
        ..Settings::default()
    };
    let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
    let m = ENV_DIRECTIONS as f64;
    let rho = 0.5;

    // The centre: E = π·L·F(0, 0).
    let g = sol.gathered_at(0, 0, [0.5, 0.5], 0).expect("links kept");
    let (e, f) = (PI * g[0] / rho, opening_factor(0.0, 0.0));
    let nb = boundary_strata(0.0, 0.0);
    assert!(
        (e - PI * f).abs() <= PI * nb / m,
        "centre: E = {e}, π·L·F = {} (N_b ≤ {nb}, M = {m})",
        PI * f
    );
    // And within four standard deviations, π·4·√N_b/(2M).
    let four_sigma = PI * 4.0 * nb.sqrt() / (2.0 * m);
    assert!(
        (e - PI * f).abs() <= four_sigma,
        "centre: E = {e} vs {} ± {four_sigma}",
        PI * f
    );
    assert!(g.iter().all(|v| *v == g[0]), "grey sky, grey result: {g:?}");

    // A grid of floor points.
    let (mut sum, mut sum_sq, mut nb_sum, mut count) = (0.0, 0.0, 0.0, 0.0);
    for i in 0..15 {
        for j in 0..15 {
            let uv = [(i as f64 + 0.5) / 15.0, (j as f64 + 0.5) / 15.0];
            let (x, y) = (2.0 * uv[0] - 1.0, 2.0 * uv[1] - 1.0);
            let v = sol.gathered_at(0, 0, uv, 0).expect("links kept")[0] / rho;
            let (f, nb) = (opening_factor(x, y), boundary_strata(x, y));
            assert!(
                (v - f).abs() <= nb / m,
                "({x}, {y}): V = {v}, F = {f}, N_b ≤ {nb}"
            );
            sum += v - f;
            sum_sq += (v - f) * (v - f);
            nb_sum += nb;
            count += 1.0;
        }
    }
    let mean = sum / count;
    eprintln!(
        "centre: E = {e:.5}, π·L·F = {:.5}, bound {:.4}; grid: mean error {mean:.2e}, rms {:.2e}, mean N_b {:.1}",
        PI * f,
        PI * nb / m,
        (sum_sq / count).sqrt(),
        nb_sum / count
    );
    let mean_bound = 4.0 * nb_sum.sqrt() / (2.0 * m * count);
    assert!(
        mean.abs() <= mean_bound,
        "mean error {mean} vs {mean_bound}"
    );
    let ms_bound = nb_sum / (4.0 * m * m * count);
    assert!(
        sum_sq / count <= 2.0 * ms_bound,
        "mean squared error {} vs {ms_bound}",
        sum_sq / count
    );

    // The same with one thread, bit for bit.
    let one = solve(
        &scene,
        &Settings {
            threads: 1,
            ..settings
        },
        &Progress::new(),
    )
    .expect("solve");
    for o in 0..scene.objects.len() {
        assert_eq!(sol.corner_radiance(o), one.corner_radiance(o), "object {o}");
    }
    assert_eq!(
        sol.gathered_at(0, 0, [0.3, 0.7], 0),
        one.gathered_at(0, 0, [0.3, 0.7], 0)
    );
}

/// A scene lit by nothing but a sky passes validation (no position or direction needed), and a
/// sky with a zero intensity is reported as emitting nothing.
#[test]
fn environment_validates_without_position_or_direction() {
    let mut scene = Scene::new(1, 2, 24.0);
    scene.add_object(
        "plane",
        square(0.0, 1, true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_light(sky([1.0; 3], vec![1.0, 2.0]));
    assert!(scene.validate().expect("valid").warnings.is_empty());
    scene.lights[0].intensity = vec![0.0];
    let report = scene.validate().expect("valid");
    assert!(report
        .warnings
        .iter()
        .any(|w| w.contains("nothing in the scene emits")));
    scene.lights[0].intensity = vec![-1.0];
    assert!(scene.validate().is_err());
    // The JSON form: {"type": "environment"} and no position or direction.
    scene.lights[0].intensity = vec![1.0];
    let json = scene.to_json();
    assert!(json.contains(r#""type":"environment""#), "{json}");
    assert_eq!(Scene::from_json(&json).expect("parse"), scene);
}

/// A box sliding over a floor under a sky: the floor's sky links are not constant (something
/// moves), and with culling on their static verdicts are cast once and only the moving box is
/// tested per time. The result is the same bit for bit as with every ray tested against
/// everything (culling off), and the box's shadow moves with it: the floor under the box's
/// start is darker at the first frame than at the last.
#[test]
fn moving_occluder_under_a_sky_is_the_same_with_and_without_culling() {
    let frames = 8;
    let mut scene = Scene::new(1, frames, 24.0);
    scene.add_object(
        "floor",
        square(0.0, 4, true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let path = (0..frames)
        .map(|i| sthr::scene::translation(-0.5 + i as f64 / (frames - 1) as f64, 0.0, 0.0))
        .collect();
    scene.add_object(
        "box",
        box_mesh([-0.25, -0.25, 0.1], [0.25, 0.25, 0.6], false),
        [0.5; 3],
        [0.0; 3],
        path,
    );
    scene.add_light(sky([1.0; 3], vec![1.0]));
    let on = solve(&scene, &Settings::default(), &Progress::new()).expect("solve");
    let off = solve(
        &scene,
        &Settings {
            shaft_culling: false,
            ..Settings::default()
        },
        &Progress::new(),
    )
    .expect("solve");
    for o in 0..2 {
        assert_eq!(on.corner_radiance(o), off.corner_radiance(o), "object {o}");
    }
    eprintln!(
        "rays with the static memo {}, without {}; {:.2} s vs {:.2} s",
        on.stats.shadow_rays,
        off.stats.shadow_rays,
        on.stats.total_seconds,
        off.stats.total_seconds
    );
    // The floor's vertex at (−0.5, 0): under the box at frame 0, in the open at the last.
    let s = sthr::scenes::grid_mesh(
        [
            [-1.0, -1.0, 0.0],
            [1.0, -1.0, 0.0],
            [1.0, 1.0, 0.0],
            [-1.0, 1.0, 0.0],
        ],
        4,
    );
    let v = s
        .positions
        .iter()
        .position(|p| (p[0] + 0.5).abs() < 1e-12 && p[1].abs() < 1e-12)
        .expect("vertex");
    let corner = s
        .face_indices
        .iter()
        .position(|&i| i as usize == v)
        .expect("corner");
    let corners = on.corner_count(0);
    let rad = on.corner_radiance(0);
    let (first, last) = (rad[corner * 3], rad[((frames - 1) * corners + corner) * 3]);
    assert!(first < 0.8 * last, "shadow did not move: {first} vs {last}");
}
