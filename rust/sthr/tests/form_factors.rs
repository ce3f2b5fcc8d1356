//! Closed-form form factors (notes/theory.md §1.1–1.5) against the solver's interaction
//! matrices: Gauss quadrature on the receiver, Lambert's analytic formula on the emitter.
//! Tolerances: 1e-3 relative at the default 3×3 rule (the bound; theory §7.1 measured
//! 2.4e-5 for the hardest, adjacent case), 1e-6 at 8×8 for smooth configurations, and the disk
//! cases add the inscribed-polygon deficit, (2π/n)²/6 relative for an n-gon.

use glam::DVec3;
use sthr::basis::Interval;
use sthr::geometry::{point_to_polygon, Region};
use sthr::hierarchy::{Hierarchy, ZERO};
use sthr::scene::{Scene, IDENTITY};
use sthr::scenes::{disk_mesh, polar_disk_mesh, quad_mesh};
use sthr::transport::{Clock, Transport};

/// Area-weighted mean form factor from object `a` to object `b` of a static scene.
fn form_factor(scene: &Scene, a: u32, b: u32, space_points: usize) -> f64 {
    let clock = Clock::clip(1, scene.frames.fps, 0);
    let tr = Transport::new(scene, clock, 1, space_points, 2, 1, &[]);
    let mut h = Hierarchy::new(1);
    for (pi, p) in tr.patches.iter().enumerate() {
        let r = Region::whole(p.n as usize);
        let area = tr.region_area(pi as u32, &r, Interval::ROOT);
        h.add_root(pi as u32, r, area, ZERO);
    }
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..tr.patches.len() {
        if tr.patches[k].object != a {
            continue;
        }
        let ak = h.get(k as u32).area;
        den += ak;
        for l in 0..tr.patches.len() {
            if tr.patches[l].object == b {
                num += ak * tr.element_transfer(&h, k as u32, l as u32).matrix[0][0];
            }
        }
    }
    num / den
}

fn rect(x: f64, y: f64, z: f64, up: bool) -> sthr::Mesh {
    if up {
        quad_mesh([[0.0, 0.0, z], [x, 0.0, z], [x, y, z], [0.0, y, z]])
    } else {
        quad_mesh([[0.0, 0.0, z], [0.0, y, z], [x, y, z], [x, 0.0, z]])
    }
}

fn two(a: sthr::Mesh, b: sthr::Mesh) -> Scene {
    let mut s = Scene::new(1, 1, 24.0);
    s.add_object("a", a, [0.5; 3], [0.0; 3], vec![IDENTITY]);
    s.add_object("b", b, [0.5; 3], [1.0; 3], vec![IDENTITY]);
    s
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// §1.1: differential area on the normal through a corner of a parallel rectangle.
#[test]
fn point_to_rectangle() {
    for (a, b, c, expect) in [(1.0, 1.0, 1.0, 0.138532), (2.0, 1.0, 1.0, 0.167375)] {
        let poly = [
            DVec3::new(0.0, 0.0, c),
            DVec3::new(0.0, b, c),
            DVec3::new(a, b, c),
            DVec3::new(a, 0.0, c),
        ];
        let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &poly, -DVec3::Z, false);
        assert!(rel(f, expect) < 5e-6, "{a}x{b} at {c}: {f} vs {expect}");
    }
    // Centred under the unit square at c = 1: 4·F(0.5, 0.5, 1).
    let poly = [
        DVec3::new(-0.5, -0.5, 1.0),
        DVec3::new(-0.5, 0.5, 1.0),
        DVec3::new(0.5, 0.5, 1.0),
        DVec3::new(0.5, -0.5, 1.0),
    ];
    let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &poly, -DVec3::Z, false);
    assert!(rel(f, 0.239456) < 5e-6, "{f}");
}

/// §1.2: parallel, equal, directly opposed rectangles.
#[test]
fn parallel_rectangles() {
    for (x, y, c, expect) in [
        (1.0, 1.0, 1.0, 0.19982490),
        (2.0, 1.0, 1.0, 0.285875),
        (1.0, 1.0, 2.0, 0.0685896),
        (10.0, 10.0, 1.0, 0.826995),
    ] {
        let s = two(rect(x, y, 0.0, true), rect(x, y, c, false));
        let f3 = form_factor(&s, 0, 1, 3);
        assert!(
            rel(f3, expect) < 1e-3,
            "{x}x{y} at {c}, 3x3: {f3} vs {expect}"
        );
        if c >= 1.0 && x <= 2.0 {
            let f8 = form_factor(&s, 0, 1, 8);
            assert!(
                rel(f8, expect) < 1e-5,
                "{x}x{y} at {c}, 8x8: {f8} vs {expect}"
            );
        }
    }
}

/// §1.3: perpendicular rectangles sharing an edge (the near-singular case of theory §7.1).
#[test]
fn perpendicular_rectangles() {
    // Rectangle 1 (source of F12) in z = 0 with width w along y, sharing the x edge of length l
    // with rectangle 2 of height h in the plane y = 0.
    for (l, w, h, expect) in [
        (1.0, 1.0, 1.0, 0.20004378),
        (1.0, 1.0, 2.0, 0.232853),
        (1.0, 2.0, 1.0, 0.116426),
    ] {
        let r1 = quad_mesh([[0.0, 0.0, 0.0], [l, 0.0, 0.0], [l, w, 0.0], [0.0, w, 0.0]]);
        let r2 = quad_mesh([[0.0, 0.0, 0.0], [0.0, 0.0, h], [l, 0.0, h], [l, 0.0, 0.0]]);
        let s = two(r1, r2);
        let f3 = form_factor(&s, 0, 1, 3);
        assert!(
            rel(f3, expect) < 1e-3,
            "l{l} w{w} h{h}, 3x3: {f3} vs {expect}"
        );
        let f8 = form_factor(&s, 0, 1, 8);
        assert!(
            rel(f8, expect) < 2e-5,
            "l{l} w{w} h{h}, 8x8: {f8} vs {expect}"
        );
    }
}

/// §1.4: coaxial parallel disks, as triangle fans.
#[test]
fn coaxial_disks() {
    let n = 64;
    let deficit = (2.0 * std::f64::consts::PI / n as f64).powi(2) / 6.0;
    for (ri, rj, h, expect) in [
        (1.0, 1.0, 1.0, 0.381966),
        (1.0, 2.0, 1.0, 0.763932),
        (2.0, 1.0, 1.0, 0.190983),
    ] {
        let mut s = Scene::new(1, 1, 24.0);
        s.add_object(
            "i",
            polar_disk_mesh(ri, 10, n, true),
            [0.5; 3],
            [0.0; 3],
            vec![IDENTITY],
        );
        let mut up = IDENTITY;
        up[2][3] = h;
        s.add_object("j", disk_mesh(rj, n, false), [0.5; 3], [1.0; 3], vec![up]);
        let f = form_factor(&s, 0, 1, 3);
        assert!(
            rel(f, expect) < 1e-3 + 2.0 * deficit,
            "{ri},{rj},{h}: {f} vs {expect}"
        );
    }
}

/// §1.5: point to disk, on and off axis, parallel and tilted.
#[test]
fn point_to_disk() {
    let n = 4096;
    let disk = |r: f64, h: f64| -> Vec<DVec3> {
        (0..n)
            .rev()
            .map(|i| {
                let a = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                DVec3::new(r * a.cos(), r * a.sin(), h)
            })
            .collect()
    };
    let tol = 1e-5;
    let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &disk(1.0, 1.0), -DVec3::Z, false);
    assert!(rel(f, 0.5) < tol, "{f}");
    let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &disk(1.0, 2.0), -DVec3::Z, false);
    assert!(rel(f, 0.2) < tol, "{f}");
    for (r, h, a, expect) in [
        (1.0, 1.0, 0.5, 0.437983),
        (1.0, 1.0, 1.0, 0.276393),
        (1.0, 2.0, 1.5, 0.102284),
        (0.5, 1.0, 2.0, 0.0107250),
    ] {
        let f = point_to_polygon(
            DVec3::new(a, 0.0, 0.0),
            DVec3::Z,
            &disk(r, h),
            -DVec3::Z,
            false,
        );
        assert!(rel(f, expect) < tol, "({r},{h},{a}): {f} vs {expect}");
    }
    for (deg, expect) in [(20.0f64, 0.187939), (40.0, 0.153209), (60.0, 0.100000)] {
        let phi = deg.to_radians();
        let nrm = DVec3::new(phi.sin(), 0.0, phi.cos());
        let f = point_to_polygon(DVec3::ZERO, nrm, &disk(1.0, 2.0), -DVec3::Z, false);
        assert!(rel(f, expect) < tol, "tilt {deg}: {f} vs {expect}");
    }
}
