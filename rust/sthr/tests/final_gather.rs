//! Final gather at output points (`Solution::gathered_at`): the links of a point's leaf and its
//! ancestors evaluated at the point reproduce point closed forms that the element mean cannot.

use std::f64::consts::PI;
use sthr::scene::{Light, LightKind, Scene, IDENTITY};
use sthr::scenes::unit_square;
use sthr::{solve, Progress, Settings};

/// Form factor from a point to a parallel rectangle a × b whose corner lies straight above the
/// point at height h (Howell's catalogue, differential element to parallel rectangle).
fn corner_factor(a: f64, b: f64, h: f64) -> f64 {
    let (x, y) = (a / h, b / h);
    let (sx, sy) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
    (x / sx * (y / sx).atan() + y / sy * (x / sy).atan()) / (2.0 * PI)
}

/// A unit square emitter (Lₑ = 1, ρ = 0) facing down at height 1 over a unit square receiver
/// (ρ = 0.5): B(x) = ρ·F(x → emitter) exactly, one bounce, no occluders. The receiver stays one
/// element at a coarse threshold, so its mean is the same everywhere; the final gather gives the
/// point value, to the accuracy of Lambert's contour integral (≈ 1e-12).
#[test]
fn final_gather_gives_point_form_factors() {
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "floor",
        unit_square(0.0, true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_object(
        "lamp",
        unit_square(1.0, false),
        [0.0; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    let settings = Settings {
        threshold: 10.0 - 1e-9,
        final_gather: true,
        ..Settings::default()
    };
    let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
    let centre = 4.0 * corner_factor(0.5, 0.5, 1.0);
    let corner = corner_factor(1.0, 1.0, 1.0);
    let edge = 2.0 * corner_factor(1.0, 0.5, 1.0);
    for (uv, f) in [
        ([0.5, 0.5], centre),
        ([0.0, 0.0], corner),
        ([0.5, 0.0], edge),
    ] {
        let g = sol.gathered_at(0, 0, uv, 0).expect("links kept");
        for v in g {
            assert!((v - 0.5 * f).abs() < 1e-9, "{uv:?}: {v} vs {}", 0.5 * f);
        }
    }
    // The element mean cannot tell the centre from the corner; the gather differs by 1.7×.
    let (m0, m1) = (
        sol.radiance_at(0, 0, [0.5, 0.5], 0)[0],
        sol.radiance_at(0, 0, [0.0, 0.0], 0)[0],
    );
    assert!(
        (m0 - m1).abs() < 1e-12 && (centre / corner) > 1.7,
        "means {m0} {m1}, {} elements",
        sol.stats.elements
    );
    // Without the setting, no links are kept.
    let plain = solve(
        &scene,
        &Settings {
            final_gather: false,
            ..settings
        },
        &Progress::new(),
    )
    .expect("solve");
    assert!(plain.gathered_at(0, 0, [0.5, 0.5], 0).is_none());
}

/// A spot light 1 m above a floor, pointing down, cone 60°, no blend: a point inside the cone
/// gets ρ·I·cosθ/(π r²), a point outside gets nothing, however coarse the floor's elements.
/// (Before, SPOTS' cone edges were smeared over whole leaves on the box tops.)
#[test]
fn final_gather_resolves_a_spot_cone_edge() {
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "floor",
        unit_square(0.0, true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.lights.push(Light {
        name: "spot".into(),
        radius: 0.0,
        kind: LightKind::Spot {
            cone_angle: 60f64.to_radians(),
            blend: 0.0,
        },
        position: vec![[0.5, 0.5, 1.0]],
        direction: vec![[0.0, 0.0, -1.0]],
        color: vec![[1.0; 3]],
        intensity: vec![2.0],
    });
    let settings = Settings {
        threshold: 10.0 - 1e-9,
        final_gather: true,
        ..Settings::default()
    };
    let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
    // The cone's edge on the floor: radius tan 30° ≈ 0.577 around (0.5, 0.5).
    let r_edge = 30f64.to_radians().tan();
    for (d, lit) in [(r_edge - 0.02, true), (r_edge + 0.02, false)] {
        let uv = [0.5 + d / 2f64.sqrt(), 0.5 + d / 2f64.sqrt()];
        let g = sol.gathered_at(0, 0, uv, 0).expect("links kept")[0];
        let r2 = d * d + 1.0;
        let expect = if lit {
            0.5 * 2.0 * (1.0 / r2.sqrt()) / (PI * r2)
        } else {
            0.0
        };
        assert!((g - expect).abs() < 1e-9, "d = {d}: {g} vs {expect}");
    }
}

/// ∫ cosθₓ cosθ_y / (π r²) dA over the floor strip [−1, 1] × [−1, y₀] (z = 0) seen from x =
/// (0, y₀, h) with normal −y: a 2000 × 400 midpoint rule (the integrand is smooth there, r ≥ h;
/// the rule's relative error is below 1e-6).
fn strip_factor(y0: f64, h: f64) -> f64 {
    let (nx, ny) = (2000, 400);
    let (dx, dy) = (2.0 / nx as f64, (y0 + 1.0) / ny as f64);
    let mut f = 0.0;
    for i in 0..nx {
        let px = -1.0 + (i as f64 + 0.5) * dx;
        for j in 0..ny {
            let py = -1.0 + (j as f64 + 0.5) * dy;
            let (ry, r2) = (y0 - py, px * px + (y0 - py).powi(2) + h * h);
            f += (ry / r2.sqrt()) * (h / r2.sqrt()) / (PI * r2) * dx * dy;
        }
    }
    f
}

/// A box standing near the front edge of a large emitting floor (one element: Lₑ = 1, ρ = 0):
/// its front face (ρ = 0.5, normal −y) sees only the strip of floor in front of it, and all of
/// the floor element's visibility points lie behind the face, where the box itself blocks every
/// ray. The gather must still give B = ρ F(x → strip) exactly at the face's centre (before the
/// visibility was sampled on the part of the emitter in front of the receiver's plane, it gave
/// 0: a box face next to a floor saw nothing of it; on the Cornell clip such faces came out
/// 5× too dark).
#[test]
fn a_face_standing_on_an_emitter_sees_the_strip_in_front() {
    let y0 = -0.9;
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "floor",
        sthr::scenes::quad_mesh([
            [-1.0, -1.0, 0.0],
            [1.0, -1.0, 0.0],
            [1.0, 1.0, 0.0],
            [-1.0, 1.0, 0.0],
        ]),
        [0.0; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    scene.add_object(
        "box",
        sthr::scenes::box_mesh([-0.125, y0, 0.0], [0.125, y0 + 0.25, 0.25], false),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let settings = Settings {
        threshold: 10.0 - 1e-9,
        final_gather: true,
        ..Settings::default()
    };
    let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
    let expect = 0.5 * strip_factor(y0, 0.125);
    // Face 2 of box_mesh is the −y face; its centre is (0, y₀, 0.125).
    let g = sol.gathered_at(1, 2, [0.5, 0.5], 0).expect("links kept")[0];
    assert!(
        (g - expect).abs() < 1e-4 * expect,
        "gathered {g}, exact {expect}"
    );
}

/// A spot light pointing down near one end of a floor (ρ = 0.5; its pool, radius 0.29, is all
/// the light there is) and a wall at the other end (ρ = 0.5), which it does not reach: the
/// floor is refined under the light, and the wall's link to it is accepted at the floor's mean.
/// Read through the floor's subtree (gather tolerance 0), a wall point's value is much closer
/// to a converged solve's than when the link's emitter is read as its mean (tolerance ∞),
/// which sees the bright pool under the light as if it were spread over the whole floor.
#[test]
fn the_gather_reads_a_refined_emitter_through_its_leaves() {
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "floor",
        sthr::scenes::quad_mesh([
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [2.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ]),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_object(
        "wall",
        sthr::scenes::quad_mesh([
            [2.0, 0.0, 0.0],
            [2.0, 0.0, 1.0],
            [2.0, 1.0, 1.0],
            [2.0, 1.0, 0.0],
        ]),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.lights.push(Light {
        name: "lamp".into(),
        radius: 0.0,
        kind: LightKind::Spot {
            cone_angle: 60f64.to_radians(),
            blend: 0.0,
        },
        position: vec![[0.3, 0.5, 0.5]],
        direction: vec![[0.0, 0.0, -1.0]],
        color: vec![[1.0; 3]],
        intensity: vec![1.0],
    });
    let at = |threshold: f64, gather_tolerance: f64| {
        let settings = Settings {
            threshold,
            gather_tolerance,
            final_gather: true,
            ..Settings::default()
        };
        let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
        let g = sol.gathered_at(1, 0, [0.5, 0.5], 0).expect("links kept")[0];
        (g, sol.stats.elements)
    };
    let (reference, fine) = at(0.01, 0.0);
    let (mean, coarse) = at(0.3, 1e30);
    let (leaves, _) = at(0.3, 0.0);
    assert!(coarse < fine, "{coarse} vs {fine} elements");
    assert!(
        (leaves - reference).abs() < 0.25 * (mean - reference).abs(),
        "through the leaves {leaves}, as the mean {mean}, converged {reference}"
    );
}

/// `Solution::sample` gives, frame major, exactly the point-by-point values (final gather when
/// the links were kept, leaf values otherwise), whatever its thread count; also clustered,
/// where the gather weighs a point's constant cluster links once for all frames (the moving
/// box makes the others change with time).
#[test]
fn batch_sampling_matches_point_by_point() {
    let scene = sthr::scenes::cornell(3);
    let points: Vec<(usize, usize, [f64; 2])> = (0..scene.objects.len())
        .flat_map(|o| [(o, 0, [0.3, 0.6]), (o, 0, [0.9, 0.1])])
        .collect();
    let frames = [0, 2];
    for (final_gather, clustering) in [(true, false), (false, false), (true, true)] {
        let settings = Settings {
            threshold: 0.2,
            final_gather,
            clustering,
            clustering_min_faces: 0,
            ..Settings::default()
        };
        let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
        let one = sol.sample(&points, &frames, 1).expect("pool");
        let two = sol.sample(&points, &frames, 2).expect("pool");
        assert_eq!(one, two);
        let mut k = 0;
        for &f in &frames {
            for &(o, face, uv) in &points {
                let v = if final_gather {
                    sol.gathered_at(o, face, uv, f).expect("links kept")
                } else {
                    sol.radiance_at(o, face, uv, f)
                };
                assert_eq!(one[k], v, "object {o} frame {f}");
                k += 1;
            }
        }
        assert!(one.iter().any(|v| v[0] > 0.0));
    }
}

/// A vertex inside a flat surface is gathered at the vertex itself, as Cycles bakes a vertex:
/// the centre of a floor of 2 × 2 quads (ρ = 0.5) under a uniform square lamp [−1, 1]² 1 m up
/// (Lₑ = 1), with a black blocker 1 cm above the floor over x < 0 whose edge passes over the
/// centre. Every shadow ray from the centre to the lamp's x < 0 half crosses the blocker, every
/// one to the x > 0 half passes (the visibility points are symmetric about x = 0), so each of the
/// four corners there reads ρ·Lₑ·F·½, F = 4·F_corner(1, 1, 1), to Lambert's contour
/// integral's accuracy. Read 1 % of the way into whichever face came first, it took that face's
/// light, lit or shadowed.
#[test]
fn a_vertex_inside_a_flat_surface_is_gathered_at_the_vertex() {
    use sthr::scenes::{grid_mesh, quad_mesh};
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "floor",
        grid_mesh(
            [
                [-1.0, -1.0, 0.0],
                [1.0, -1.0, 0.0],
                [1.0, 1.0, 0.0],
                [-1.0, 1.0, 0.0],
            ],
            2,
        ),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_object(
        "lamp",
        quad_mesh([
            [-1.0, -1.0, 1.0],
            [-1.0, 1.0, 1.0],
            [1.0, 1.0, 1.0],
            [1.0, -1.0, 1.0],
        ]),
        [0.0; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    scene.add_object(
        "blocker",
        quad_mesh([
            [-50.0, -50.0, 0.01],
            [0.0, -50.0, 0.01],
            [0.0, 50.0, 0.01],
            [-50.0, 50.0, 0.01],
        ]),
        [0.0; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let settings = Settings {
        final_gather: true,
        ..Settings::default()
    };
    let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
    let want = 0.5 * 4.0 * corner_factor(1.0, 1.0, 1.0) * 0.5;
    let mesh = &scene.objects[0].mesh;
    let radiance = sol.corner_radiance(0);
    let centre: Vec<f64> = (0..mesh.face_indices.len())
        .filter(|&k| mesh.positions[mesh.face_indices[k] as usize] == [0.0, 0.0, 0.0])
        .map(|k| f64::from(radiance[3 * k]))
        .collect();
    assert_eq!(centre.len(), 4);
    for v in centre {
        assert!((v - want).abs() < 1e-6 * want, "{v} vs {want}");
    }
}

/// The wall x = 0, y, z ∈ [0, 1] facing +x (reflectance `rho_w`, emission `emit_w`), and a
/// 5 cm probe of reflectance `rho_p` on the floor at its foot, facing up.
fn wall_and_probe(rho_w: [f64; 3], emit_w: [f64; 3], rho_p: f64) -> Scene {
    wall_and_probe_over(1, rho_w, emit_w, rho_p)
}

/// [`wall_and_probe`] over `frames` frames.
fn wall_and_probe_over(frames: usize, rho_w: [f64; 3], emit_w: [f64; 3], rho_p: f64) -> Scene {
    use sthr::scenes::quad_mesh;
    let mut scene = Scene::new(1, frames, 24.0);
    scene.add_object(
        "wall",
        quad_mesh([
            [0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 1.0, 1.0],
            [0.0, 0.0, 1.0],
        ]),
        rho_w,
        emit_w,
        vec![IDENTITY],
    );
    scene.add_object(
        "probe",
        quad_mesh([
            [0.0, 0.475, 0.0],
            [0.05, 0.475, 0.0],
            [0.05, 0.525, 0.0],
            [0.0, 0.525, 0.0],
        ]),
        [rho_p; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene
}

/// What the final gather reads at the probe of [`wall_and_probe`], 1 cm from the wall, with
/// or without leaf shapes (both faces kept one element each: `min_area_fraction = 1`).
fn probe_reading(scene: &Scene, leaf_shapes: bool) -> [f64; 3] {
    probe_readings(scene, leaf_shapes)[0]
}

/// [`probe_reading`] at every frame of the scene.
fn probe_readings(scene: &Scene, leaf_shapes: bool) -> Vec<[f64; 3]> {
    let settings = Settings {
        threshold: 1e-3,
        min_area_fraction: 1.0,
        final_gather: true,
        leaf_shapes,
        ..Settings::default()
    };
    let sol = solve(scene, &settings, &Progress::new()).expect("solve");
    let frames: Vec<usize> = (0..scene.frames.count).collect();
    sol.gathered_frames(1, 0, [0.2, 0.5], &frames)
        .expect("links kept")
}

/// The lamp of [`a_point_near_a_wall_reads_the_wall_with_its_shape`], 15 cm above the probe
/// and 30 cm from the wall, at `intensity` per frame.
fn lamp_over(intensity: Vec<f64>) -> Light {
    Light {
        name: "lamp".into(),
        kind: LightKind::Point,
        position: vec![[0.3, 0.5, 0.15]],
        direction: vec![],
        color: vec![[1.0; 3]],
        intensity,
        radius: 0.0,
    }
}

/// A point 1 cm from a wall that a lamp lights unevenly, the wall one leaf: the final gather
/// reads the wall with its shape (`Settings::leaf_shapes`), bilinear through the radiance its
/// light link delivers at its quarters' centres, quarter by quarter where the point sees it
/// unevenly (`Transport::point_from_subtree`), instead of its mean. The wall's radiance peaks
/// 15 cm above the point, so the bilinear shape is exact for none of it: the reading moves
/// from the mean toward the closed form and, a bilinear fit of a peak through points beside
/// it flattening it, does not pass it. Closed form: the probe's radiance
/// ρ_p (E(x)/π + Σ_cells F(x → cell) B_W(cell)), B_W(y) = ρ_W I cosθ_y / (π r²), over
/// 256 × 256 cells of the wall with Lambert's exact point-to-polygon factors. The probe's
/// ρ_p = 10⁻³ keeps what it reflects onto the wall (≤ 10⁻³ of B_W) out of the balance, and
/// `min_area_fraction = 1` keeps both faces one element each.
#[test]
fn a_point_near_a_wall_reads_the_wall_with_its_shape() {
    use glam::DVec3;
    use sthr::geometry::point_to_polygon;
    let (rho_w, rho_p, intensity) = (0.5, 1e-3, 1.0);
    let lamp = DVec3::new(0.3, 0.5, 0.15);
    let mut scene = wall_and_probe([rho_w; 3], [0.0; 3], rho_p);
    scene.lights.push(lamp_over(vec![intensity]));
    let x = DVec3::new(0.01, 0.5, 0.0);
    let wall_radiance = |y: DVec3| {
        let d = lamp - y;
        rho_w * intensity * (d.x / d.length()) / (PI * d.length_squared())
    };
    let n = 256;
    let mut from_wall = 0.0;
    for i in 0..n {
        for j in 0..n {
            let (y0, y1) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
            let (z0, z1) = (j as f64 / n as f64, (j + 1) as f64 / n as f64);
            let cell = [
                DVec3::new(0.0, y0, z0),
                DVec3::new(0.0, y1, z0),
                DVec3::new(0.0, y1, z1),
                DVec3::new(0.0, y0, z1),
            ];
            let f = point_to_polygon(x, DVec3::Z, &cell, DVec3::X, false);
            from_wall += f * wall_radiance(DVec3::new(0.0, 0.5 * (y0 + y1), 0.5 * (z0 + z1)));
        }
    }
    let d = lamp - x;
    let direct = intensity * (d.z / d.length()) / d.length_squared() / PI;
    let exact = rho_p * (direct + from_wall);
    let (shaped, mean) = (
        probe_reading(&scene, true)[0],
        probe_reading(&scene, false)[0],
    );
    let err = |v: f64| (v - exact).abs() / exact;
    eprintln!(
        "exact {exact:.6e}: shaped {shaped:.6e} ({:.4}), mean {mean:.6e} ({:.4})",
        err(shaped),
        err(mean)
    );
    assert!(
        mean < exact && err(mean) > 0.05,
        "the wall's mean should err here"
    );
    assert!(mean < shaped && shaped < exact, "shape: {}", err(shaped));
}

/// Only a leaf's reflected part has a shape: a black emissive wall (ρ = 0, uniform emission)
/// next to the gathered point is read as its mean with leaf shapes on, exactly as with them
/// off, however uneven the point's kernel over it (the probe sits at the wall's foot).
#[test]
fn an_emitters_uniform_emission_has_no_shape() {
    let scene = wall_and_probe([0.0; 3], [2.0, 1.0, 0.5], 0.5);
    let (shaped, mean) = (probe_reading(&scene, true), probe_reading(&scene, false));
    assert!(mean[0] > 0.0, "the probe sees the wall: {mean:?}");
    assert_eq!(shaped, mean);
}

/// A leaf's shape follows its radiance in time: with the lamp of the wall-and-probe test
/// ramping linearly 1 → 9 over 9 frames, everything the probe reads is proportional to the
/// lamp's intensity, so each frame's shaped reading ÷ I(f) is the static reading at I = 1. The
/// shape is taken at its leaf interval's L Gauss nodes and read between them, degree L − 1 in
/// time like the leaf's own radiance (M2 here: exact for a linear ramp), so the tolerance is
/// rounding's, 1e-9. (A shape taken once per leaf, at its interval's middle, reads frame 0
/// 6.8 % high: the aligned time tree's leaves are shorter than the clip.)
#[test]
fn a_leaf_shape_follows_a_ramped_light_at_every_frame() {
    let frames = 9;
    let mut scene = wall_and_probe_over(frames, [0.5; 3], [0.0; 3], 1e-3);
    let ramp: Vec<f64> = (0..frames).map(|f| 1.0 + f as f64).collect();
    scene.lights.push(lamp_over(ramp.clone()));
    let mut still = wall_and_probe([0.5; 3], [0.0; 3], 1e-3);
    still.lights.push(lamp_over(vec![1.0]));
    let (unit, unit_mean) = (
        probe_reading(&still, true)[0],
        probe_reading(&still, false)[0],
    );
    assert!(
        (unit - unit_mean).abs() > 0.05 * unit,
        "the shape matters here: {unit} against the mean's {unit_mean}"
    );
    for (f, (v, i)) in probe_readings(&scene, true).iter().zip(&ramp).enumerate() {
        let r = v[0] / i / unit - 1.0;
        assert!(
            r.abs() < 1e-9,
            "frame {f}: {:.3e} ÷ I off by {r:+.3e}",
            v[0]
        );
    }
}
