//! Point and spot lights with a radius (Blender's Radius): soft shadows. A uniformly emitting
//! sphere lights a point that sees all of it as its centre would, so only the visibility
//! changes: the fraction of the sphere's disk, seen from the receiver, that no geometry hides.

use std::f64::consts::PI;
use sthr::scene::{Light, LightKind, Scene, IDENTITY};
use sthr::scenes::quad_mesh;
use sthr::{solve, Progress, Settings, SPHERE_RAYS};

const H: f64 = 2.0; // light height
const R: f64 = 0.3; // light radius
const I: f64 = 10.0; // W/sr
const RHO: f64 = 0.5;

/// A 4 × 4 m floor (ρ = 0.5) under a sphere light at (0, 0, 2) of radius 0.3, and a black
/// occluder filling z = 1 for x < 0: the occluder's edge (x = 0, z = 1) casts a penumbra
/// over −0.3 ≤ x ≤ 0.3 on the floor (similar triangles: the edge is halfway).
fn scene(radius: f64) -> Scene {
    let mut s = Scene::new(1, 1, 24.0);
    s.add_object(
        "floor",
        quad_mesh([
            [-2.0, -2.0, 0.0],
            [2.0, -2.0, 0.0],
            [2.0, 2.0, 0.0],
            [-2.0, 2.0, 0.0],
        ]),
        [RHO; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    s.add_object(
        "occluder",
        quad_mesh([
            [-3.0, -3.0, 1.0],
            [-3.0, 3.0, 1.0],
            [0.0, 3.0, 1.0],
            [0.0, -3.0, 1.0],
        ]),
        [0.0; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    s.lights.push(Light {
        name: "lamp".into(),
        kind: LightKind::Point,
        position: vec![[0.0, 0.0, H]],
        direction: vec![],
        color: vec![[1.0; 3]],
        intensity: vec![I],
        radius,
    });
    s
}

/// The unoccluded fraction of the light's disk (perpendicular to c − x) from floor point
/// (a, 0, 0): a 400 × 400 midpoint rule over the disk's bounding square, each point tested
/// against the occluder half-plane analytically (the segment's crossing of z = 1 has x < 0).
fn reference_fraction(a: f64) -> f64 {
    let x = [a, 0.0, 0.0];
    let c = [0.0, 0.0, H];
    let w = [c[0] - x[0], c[1] - x[1], c[2] - x[2]];
    let d = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    let w = [w[0] / d, w[1] / d, w[2] / d];
    // u ⟂ w in the xz-plane, v = y.
    let u = [w[2], 0.0, -w[0]];
    let v = [0.0, 1.0, 0.0];
    let n = 400;
    let (mut inside, mut open) = (0u64, 0u64);
    for i in 0..n {
        for j in 0..n {
            let (s, t) = (
                (2.0 * (i as f64 + 0.5) / n as f64 - 1.0) * R,
                (2.0 * (j as f64 + 0.5) / n as f64 - 1.0) * R,
            );
            if s * s + t * t > R * R {
                continue;
            }
            inside += 1;
            let p = [
                c[0] + s * u[0] + t * v[0],
                c[1] + s * u[1] + t * v[1],
                c[2] + s * u[2] + t * v[2],
            ];
            let k = (1.0 - x[2]) / (p[2] - x[2]);
            let cross_x = x[0] + k * (p[0] - x[0]);
            if cross_x >= 0.0 {
                open += 1;
            }
        }
    }
    open as f64 / inside as f64
}

/// What a floor point gathers from the light, fully visible: ρ·I·cosθ/(π d²).
fn unshadowed(a: f64) -> f64 {
    let d2 = a * a + H * H;
    RHO * I * (H / d2.sqrt()) / (PI * d2)
}

/// Final-gathered radiance on the floor across the penumbra against the reference fraction:
/// exactly 0 in the umbra and the point light's value where the disk is wholly seen; under the
/// edge (a = 0) exactly half (every disk sample has its opposite, and the edge's image passes
/// through the disk's centre); elsewhere within 1/8 + 1/16: each ring's eight points are within
/// 1/8 of the ring's arc fraction beyond the chord, and the two rings (the midpoints of two
/// equal-area annuli) stand for the disk's area within a sixteenth.
#[test]
fn sphere_light_casts_a_penumbra_of_the_reference_fraction() {
    let settings = Settings {
        final_gather: true,
        ..Settings::default()
    };
    let sol = solve(&scene(R), &settings, &Progress::new()).expect("solve");
    let mut last = -1.0;
    for a in [-0.6, -0.45, -0.25, -0.1, 0.0, 0.1, 0.25, 0.45, 0.6] {
        let uv = [(a + 2.0) / 4.0, 0.5];
        let g = sol.gathered_at(0, 0, uv, 0).expect("links kept")[0];
        let frac = g / unshadowed(a);
        let want = reference_fraction(a);
        let tol = if want == 0.0 || want == 1.0 || a == 0.0 {
            1e-9
        } else {
            1.0 / 8.0 + 1.0 / SPHERE_RAYS as f64
        };
        assert!(
            (frac - want).abs() <= tol,
            "a = {a}: fraction {frac} vs reference {want} (tolerance {tol})"
        );
        assert!(
            frac >= last - 1e-12,
            "a = {a}: the penumbra must brighten towards the lit side"
        );
        last = frac;
    }
}

/// Radius 0 is the point light it always was: a hard shadow edge at a = 0.
#[test]
fn radius_zero_keeps_the_hard_shadow() {
    let settings = Settings {
        final_gather: true,
        ..Settings::default()
    };
    let sol = solve(&scene(0.0), &settings, &Progress::new()).expect("solve");
    for (a, lit) in [(-0.05, false), (0.05, true)] {
        let g = sol
            .gathered_at(0, 0, [(a + 2.0) / 4.0, 0.5], 0)
            .expect("links kept")[0];
        let want = if lit { unshadowed(a) } else { 0.0 };
        assert!((g - want).abs() < 1e-9, "a = {a}: {g} vs {want}");
    }
}

/// A negative or non-finite radius is refused, naming the light.
#[test]
fn bad_radius_is_refused() {
    for r in [-0.1, f64::NAN, f64::INFINITY] {
        let err = scene(r)
            .validate()
            .expect_err("must be refused")
            .to_string();
        assert!(err.contains("lamp") && err.contains("radius"), "{err}");
    }
}
