//! Skipping what a scene doesn't need (DESIGN.md §5): shaft culling of shadow rays must not
//! change a single result, and time-constant kernels must agree with full time integration
//! within the refinement threshold's error.

use std::sync::atomic::Ordering;
use sthr::basis::Interval;
use sthr::geometry::Region;
use sthr::hierarchy::{ElemId, Hierarchy, ZERO};
use sthr::scene::{translation, Matrix4, Scene, IDENTITY};
use sthr::scenes::{self, quad_mesh};
use sthr::transport::{Clock, Transport};
use sthr::{solve, Progress, Settings, Solution};

const ORDER: usize = 2;

fn clock_of(scene: &Scene, fixed: Option<f64>) -> Clock {
    let fr = scene.frames;
    let mut max_level = 0u8;
    while (1usize << max_level) < fr.count {
        max_level += 1;
    }
    match fixed {
        Some(t) => Clock::frozen(fr.count, fr.fps, t),
        None => Clock::clip(fr.count, fr.fps, max_level),
    }
}

/// A transport as the solver builds it for the default settings (M2, 3×3 receiver points,
/// 4 time points, 2×2 visibility points).
fn transport(scene: &Scene, clock: Clock, shaft: bool, constant: bool) -> Transport {
    let mut tr = Transport::new(scene, clock, ORDER, 3, 2 * ORDER, 2, &[]);
    tr.shaft_culling = shaft;
    tr.skip_constant = constant;
    tr
}

/// Every face as a root element plus, when the clock runs, its two half-interval children (so
/// that links with T_k ≠ T_l, whose control times leave T_k ∩ T_l, are covered too).
fn elements(tr: &Transport) -> (Hierarchy, Vec<ElemId>) {
    let mut h = Hierarchy::new(ORDER);
    let mut ids = Vec::new();
    for (pi, p) in tr.patches.iter().enumerate() {
        let r = Region::whole(p.n as usize);
        let area = tr.region_area(pi as u32, &r, Interval::ROOT);
        let root = h.add_root(pi as u32, r, area, ZERO);
        ids.push(root);
        if tr.can_split_time(Interval::ROOT) {
            ids.extend(h.split_time(root, |_| ZERO));
        }
    }
    (h, ids)
}

/// Shaft culling on and off give bit-identical interaction matrices, oracle control values,
/// constancy verdicts and light transfers for every pair of elements, with fewer rays.
fn culling_is_exact(scene: &Scene, fixed: Option<f64>, constant: bool) {
    let clock = clock_of(scene, fixed);
    let on = transport(scene, clock, true, constant);
    let off = transport(scene, clock, false, constant);
    let (h, ids) = elements(&on);
    let mut pairs = 0;
    for &k in &ids {
        for &l in &ids {
            if h.get(k).patch == h.get(l).patch || on.never_facing(&h, k, l) {
                continue;
            }
            pairs += 1;
            let (a, b) = (
                on.element_transfer(&h, k, l),
                off.element_transfer(&h, k, l),
            );
            assert_eq!(a.matrix, b.matrix, "matrix of link {k} ← {l}");
            assert_eq!(a.control, b.control, "control values of link {k} ← {l}");
            assert_eq!(a.constant, b.constant, "constancy of link {k} ← {l}");
        }
        for li in 0..on.lights.len() {
            let (a, b) = (on.light_transfer(&h, k, li), off.light_transfer(&h, k, li));
            assert_eq!(a.vector, b.vector, "light {li} → {k}");
            assert_eq!(a.errors, b.errors, "oracle errors of light {li} → {k}");
            assert_eq!(a.max_direct, b.max_direct);
        }
    }
    let (r_on, r_off) = (
        on.rays.load(Ordering::Relaxed),
        off.rays.load(Ordering::Relaxed),
    );
    println!("{pairs} links: {r_on} rays with culling, {r_off} without");
    assert!(pairs > 50);
    assert!(
        r_on < r_off,
        "culling must cast fewer rays: {r_on} vs {r_off}"
    );
}

#[test]
fn shaft_culling_is_exact_link_by_link_cornell() {
    let scene = scenes::cornell(8);
    culling_is_exact(&scene, None, true);
    culling_is_exact(&scene, None, false);
    // Frame-by-frame: the clock frozen at one time.
    culling_is_exact(&scene, Some(3.0 / 24.0), true);
}

#[test]
fn shaft_culling_is_exact_link_by_link_mostly_static() {
    let scene = scenes::mostly_static(16);
    culling_is_exact(&scene, None, true);
    culling_is_exact(&scene, None, false);
}

fn run(scene: &Scene, settings: &Settings) -> Solution {
    solve(scene, settings, &Progress::new()).expect("solve")
}

fn max_abs_diff(a: &Solution, b: &Solution) -> (f64, f64) {
    let (mut d, mut scale): (f64, f64) = (0.0, 0.0);
    for i in 0..a.object_count() {
        for (x, y) in a.corner_radiance(i).iter().zip(b.corner_radiance(i)) {
            d = d.max((f64::from(*x) - f64::from(*y)).abs());
            scale = scale.max(f64::from(*x).abs());
        }
    }
    (d, scale)
}

/// Whole solves with shaft culling on and off: the same radiance, fewer rays.
#[test]
fn shaft_culling_on_off_whole_solve_is_identical() {
    for scene in [scenes::cornell(8), scenes::mostly_static(16)] {
        let on = Settings {
            threshold: 0.1,
            ..Settings::default()
        };
        let off = Settings {
            shaft_culling: false,
            ..on.clone()
        };
        let (a, b) = (run(&scene, &on), run(&scene, &off));
        let (d, scale) = max_abs_diff(&a, &b);
        println!(
            "rays {} vs {}, max |ΔL| {d:e} (scale {scale})",
            a.stats.shadow_rays, b.stats.shadow_rays
        );
        assert!(d <= 1e-12 * scale, "culling changed the radiance by {d}");
        assert_eq!(a.stats.links, b.stats.links);
        assert!(a.stats.shadow_rays < b.stats.shadow_rays);
    }
}

/// Time-constant kernels against full time integration: both are solutions whose links pass
/// the same oracle at ε = 0.1 (relative to the radiance scale), so each is within the
/// threshold's error of the other. Bound on the largest corner difference: ε times the largest
/// corner radiance (the scale the oracle's ε is relative to is the largest direct radiance,
/// at most that).
#[test]
fn constant_kernel_skip_agrees_within_the_threshold() {
    let eps = 0.1;
    for scene in [scenes::cornell(8), scenes::mostly_static(16)] {
        let on = Settings {
            threshold: eps,
            ..Settings::default()
        };
        let off = Settings {
            skip_constant_kernels: false,
            ..on.clone()
        };
        let (a, b) = (run(&scene, &on), run(&scene, &off));
        let (d, scale) = max_abs_diff(&a, &b);
        println!(
            "interactions {} vs {}, rays {} vs {}, max |ΔL| {d} (scale {scale})",
            a.stats.interactions, b.stats.interactions, a.stats.shadow_rays, b.stats.shadow_rays
        );
        assert!(
            d <= eps * scale,
            "constant kernels moved radiance by {d} (scale {scale})"
        );
        // With shaft culling, verdicts against static geometry are cast once per link either
        // way, so the skip saves time nodes rather than rays.
        assert!(a.stats.shadow_rays <= b.stats.shadow_rays);
    }
}

/// mostly_static: a box's top face and the ceiling are static on different static objects
/// (different fixed transforms) and the mover, low on the floor, never enters their shaft, so
/// their kernel is constant; the floor and the ceiling have the mover between them.
#[test]
fn static_links_away_from_the_mover_are_constant() {
    let scene = scenes::mostly_static(16);
    let tr = transport(&scene, clock_of(&scene, None), true, true);
    let (h, _) = elements(&tr);
    // The patch index of (object name, face).
    let patch = |name: &str, face: u32| -> ElemId {
        let o = scene
            .objects
            .iter()
            .position(|o| o.name == name)
            .expect("object") as u32;
        tr.patches
            .iter()
            .position(|p| p.object == o && p.face == face)
            .expect("patch") as ElemId
    };
    // box_mesh faces: find box_0's upward face by its normal.
    let top = (0..6)
        .map(|f| patch("box_0", f))
        .find(|&p| tr.place(p, 0.0).normal.z > 0.5)
        .expect("top face");
    let (ceiling, floor) = (patch("ceiling", 0), patch("floor", 0));
    let root = |p: ElemId| h.roots[p as usize];
    assert!(tr.element_transfer(&h, root(top), root(ceiling)).constant);
    assert!(tr.element_transfer(&h, root(ceiling), root(top)).constant);
    assert!(!tr.element_transfer(&h, root(floor), root(ceiling)).constant);
}

/// Two faces moving together with a static wall that they slide past: their kernel changes,
/// so it must not be called constant (static geometry is another motion for them). Without the
/// wall it is constant.
#[test]
fn ends_moving_together_past_a_static_wall_are_not_constant() {
    let frames = 16;
    let build = |wall: bool| {
        let mut s = Scene::new(1, frames, 24.0);
        let path: Vec<Matrix4> = (0..frames)
            .map(|f| translation(3.0 * f as f64 / (frames - 1) as f64, 0.0, 0.0))
            .collect();
        let a = quad_mesh([
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ]);
        let b = quad_mesh([
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
            [1.0, 1.0, 1.0],
            [1.0, 0.0, 1.0],
        ]);
        s.add_object("a", a, [0.5; 3], [0.0; 3], path.clone());
        s.add_object("b", b, [0.5; 3], [1.0; 3], path);
        if wall {
            // A small static plate between them, over x ∈ [2, 2.5].
            let w = quad_mesh([
                [2.0, 0.2, 0.5],
                [2.5, 0.2, 0.5],
                [2.5, 0.8, 0.5],
                [2.0, 0.8, 0.5],
            ]);
            s.add_object("plate", w, [0.5; 3], [0.0; 3], vec![IDENTITY]);
        }
        s
    };
    for wall in [false, true] {
        let scene = build(wall);
        let tr = transport(&scene, clock_of(&scene, None), true, true);
        let (h, _) = elements(&tr);
        let t = tr.element_transfer(&h, h.roots[0], h.roots[1]);
        assert_eq!(t.constant, !wall, "wall {wall}");
    }
}

/// cornell: the sliding box's top face and the ceiling light. Nothing but the box itself can
/// be near their shaft, and its other faces lie behind its top face in its own (translating)
/// frame, so culling casts no ray for the link while the plain test casts them all — with the
/// same matrix.
#[test]
fn a_translating_end_does_not_shadow_itself() {
    let scene = scenes::cornell(8);
    let clock = clock_of(&scene, None);
    let on = transport(&scene, clock, true, true);
    let off = transport(&scene, clock, false, true);
    let (h, _) = elements(&on);
    let find = |name: &str| {
        let o = scene
            .objects
            .iter()
            .position(|o| o.name == name)
            .expect("object") as u32;
        on.patches
            .iter()
            .enumerate()
            .filter(|(_, p)| p.object == o)
            .map(|(i, _)| i as u32)
            .find(|&p| on.place(p, 0.0).normal.z > 0.5 || name == "light")
            .expect("face")
    };
    let (top, light) = (
        h.roots[find("moving_box") as usize],
        h.roots[find("light") as usize],
    );
    let a = on.element_transfer(&h, top, light);
    let b = off.element_transfer(&h, top, light);
    assert_eq!(a.matrix, b.matrix);
    assert_eq!(a.control, b.control);
    assert!(a.matrix[0][0] > 0.0);
    assert_eq!(on.rays.load(Ordering::Relaxed), 0);
    assert!(off.rays.load(Ordering::Relaxed) > 0);
}

/// The transfer cutoff: the links of receivers whose whole reflected radiance stays below
/// cutoff·ε·scale are kept unrefined; together they err by less than that, so the solve with a
/// cutoff of 1 agrees with the one without it (the default) within ε of the reflected scale (as
/// the constant-kernel skip above), with fewer links on the mostly static scene. (On the Cornell
/// box, whose receivers are re-judged as their indirect light arrives, the cutoff's receivers
/// rise above it in later passes and are refined then: 120 282 links against 119 373.)
#[test]
fn transfer_cutoff_agrees_within_the_threshold() {
    let eps = 0.05;
    for (scene, saves) in [
        (scenes::cornell(4), false),
        (scenes::mostly_static(8), true),
    ] {
        let on = Settings {
            threshold: eps,
            transfer_cutoff: 1.0,
            ..Settings::default()
        };
        let off = Settings {
            transfer_cutoff: 0.0,
            ..on.clone()
        };
        let (a, b) = (run(&scene, &on), run(&scene, &off));
        // Reflected light only: the emitters' own radiance would make the scale loose.
        let (mut d, mut scale): (f64, f64) = (0.0, 0.0);
        for (i, o) in scene.objects.iter().enumerate() {
            if o.emission.iter().any(|e| *e != [0.0; 3]) {
                continue;
            }
            for (x, y) in a.corner_radiance(i).iter().zip(b.corner_radiance(i)) {
                d = d.max((f64::from(*x) - f64::from(*y)).abs());
                scale = scale.max(f64::from(*y).abs());
            }
        }
        println!(
            "links {} vs {}, rays {} vs {}, max |ΔL| {d} (scale {scale})",
            a.stats.links, b.stats.links, a.stats.shadow_rays, b.stats.shadow_rays
        );
        assert!(
            d <= eps * scale,
            "the cutoff moved radiance by {d} (scale {scale})"
        );
        assert!(
            !saves || a.stats.links + a.stats.light_links < b.stats.links + b.stats.light_links,
            "the cutoff saved no link"
        );
    }
}
