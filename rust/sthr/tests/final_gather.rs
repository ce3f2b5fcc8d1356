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
