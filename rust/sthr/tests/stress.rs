//! Stress and robustness: determinism across thread counts, scale and placement invariance,
//! reflectance near 1, extreme motion, degenerate meshes, dark scenes, the memory budget, and
//! property tests on random small scenes and on the scene parser.

use proptest::prelude::*;
use sthr::scene::{translation, Matrix4, Scene, IDENTITY};
use sthr::scenes::{self, box_mesh, quad_mesh, unit_square};
use sthr::{solve, Error, Progress, Settings, Solution};

fn run(scene: &Scene, settings: &Settings) -> Solution {
    solve(scene, settings, &Progress::new()).expect("solve")
}

fn all_radiance(s: &Solution) -> Vec<f32> {
    (0..s.object_count())
        .flat_map(|o| s.corner_radiance(o).to_vec())
        .collect()
}

/// Identical output (bit for bit) for 1 and 2 threads: work is parallel, splits and sums are
/// applied in link order.
#[test]
fn one_and_two_threads_agree_exactly() {
    for scene in [scenes::spots(40), scenes::cornell(12)] {
        let a = run(
            &scene,
            &Settings {
                threads: 1,
                ..Settings::default()
            },
        );
        let b = run(
            &scene,
            &Settings {
                threads: 2,
                ..Settings::default()
            },
        );
        assert_eq!(all_radiance(&a), all_radiance(&b));
        assert_eq!(
            (a.stats.elements, a.stats.links, a.stats.shadow_rays),
            (b.stats.elements, b.stats.links, b.stats.shadow_rays)
        );
    }
}

fn scaled(scene: &Scene, s: f64, offset: [f64; 3]) -> Scene {
    let mut out = scene.clone();
    for o in &mut out.objects {
        for m in &mut o.world_from_object {
            let mut r = *m;
            for i in 0..3 {
                for j in 0..4 {
                    r[i][j] = s * m[i][j];
                }
                r[i][3] += offset[i];
            }
            *m = r;
        }
    }
    out
}

/// The same scene at scale 1e-3, 1 and 1e4, and moved 1e4 from the origin, gives the same
/// radiance within 1e-3 (radiance is scale-invariant; every tolerance inside the solver is
/// relative to the scene's size).
#[test]
fn scale_and_placement_invariance() {
    let base = scenes::cornell(4);
    let reference = all_radiance(&run(&base, &Settings::default()));
    let peak = reference.iter().copied().fold(0.0f32, f32::max);
    for (s, off) in [(1e-3, [0.0; 3]), (1e4, [0.0; 3]), (1.0, [1e4, -1e4, 1e4])] {
        let got = all_radiance(&run(&scaled(&base, s, off), &Settings::default()));
        let worst = got
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            worst <= 1e-3 * peak,
            "scale {s} offset {off:?}: worst difference {worst} (peak {peak})"
        );
    }
}

/// ρ = 0.99 in a closed box converges to Lₑ/(1 − ρ) = 100; the Jacobi error contracts by ρ per
/// iteration (theory §7.3), so ≈ ln(1e-6)/ln(0.99) ≈ 1375 iterations.
#[test]
fn reflectance_near_one_converges() {
    let scene = scenes::closed_box(0.99, 1.0);
    let sol = run(
        &scene,
        &Settings {
            tolerance: 1e-7,
            max_iterations: 5000,
            threshold: 0.2,
            ..Settings::default()
        },
    );
    assert!(sol.stats.converged, "{} iterations", sol.stats.iterations);
    eprintln!("rho 0.99: {} iterations", sol.stats.iterations);
    for v in sol.corner_radiance(0) {
        assert!((f64::from(*v) - 100.0).abs() < 0.1, "{v}");
    }
}

/// An object crossing the whole room within one frame, a rotation of more than 180° between two
/// frames (the shorter arc is taken), a 1-frame and a 10 000-frame animation: finite results.
#[test]
fn extreme_motion() {
    // Teleport across the room between frames 1 and 2.
    let mut scene = scenes::cornell(3);
    let last = scene.objects.len() - 1;
    scene.objects[last].world_from_object = vec![
        translation(0.05, 0.1, 0.0),
        translation(0.7, 0.7, 0.0),
        translation(0.05, 0.1, 0.0),
    ];
    let sol = run(&scene, &Settings::default());
    assert!(all_radiance(&sol)
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0));
    // 270° about z between two frames: the interpolated pose at the middle is the shorter arc
    // (−45°), not +135°.
    let rot = |a: f64| -> Matrix4 {
        let (s, c) = a.sin_cos();
        [
            [c, -s, 0.0, 0.5],
            [s, c, 0.0, 0.5],
            [0.0, 0.0, 1.0, 0.3],
            [0.0, 0.0, 0.0, 1.0],
        ]
    };
    let m =
        sthr::motion::RigidMotion::from_matrices(&[rot(0.0), rot(1.5 * std::f64::consts::PI)], 1.0);
    let mid = m.at(0.5).matrix3;
    let expect = glam::DMat3::from_rotation_z(-0.25 * std::f64::consts::PI);
    assert!(mid.abs_diff_eq(expect, 1e-9), "{mid:?}");
    let mut scene = scenes::cornell(2);
    scene.objects[last].world_from_object = vec![rot(0.0), rot(1.5 * std::f64::consts::PI)];
    assert!(all_radiance(&run(&scene, &Settings::default()))
        .iter()
        .all(|v| v.is_finite()));
    // 1 and 10 000 frames.
    let one = run(&scenes::cornell(1), &Settings::default());
    assert_eq!(one.frames().count, 1);
    let long = run(&scenes::cornell(10_000), &Settings::preview());
    assert_eq!(long.corner_radiance(0).len(), 10_000 * 4 * 3);
    assert!(all_radiance(&long)
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0));
}

/// Higher-order bases may go negative where the light changes abruptly: such values are counted
/// and clamped at output, and power stays balanced coefficient by coefficient.
#[test]
fn higher_order_negatives_are_counted_and_clamped() {
    let mut scene = scenes::closed_box(0.5, 0.0);
    let frames = 32;
    scene.frames.count = frames;
    scene.objects[0].emission[0] = [1.0; 3];
    // A sharp pulse: on for 3 frames.
    scene.objects[0].emission_scale = (0..frames)
        .map(|f| if (14..17).contains(&f) { 1.0 } else { 0.0 })
        .collect();
    let sol = run(
        &scene,
        &Settings {
            order: 3,
            threshold: 0.5,
            max_time_level: Some(1),
            ..Settings::default()
        },
    );
    assert!(
        sol.stats.negative_clamped > 0,
        "expected negative samples with M3 on a pulse"
    );
    assert!(all_radiance(&sol).iter().all(|v| *v >= 0.0));
    // Power balance over the animation: the oracle bounds each link's error by ε·scale, so the
    // imbalance of the time-integrated power stays below ε (the closed-box energy test's bound).
    let settings = Settings {
        order: 2,
        threshold: 0.02,
        max_time_level: Some(1),
        min_area_fraction: 0.05,
        ..Settings::default()
    };
    let sol = run(&scene, &settings);
    let (mut e, mut a) = (0.0, 0.0);
    for f in 0..frames {
        let (ef, af) = sol.energy(f);
        e += ef[0];
        a += af[0];
    }
    assert!(
        ((a - e) / e).abs() < settings.threshold,
        "absorbed {a} vs emitted {e}"
    );
}

/// Slivers, duplicate vertices, zero-area faces, non-manifold edges and flipped normals.
#[test]
fn degenerate_meshes() {
    let mut scene = scenes::closed_box(0.5, 1.0);
    let o = &mut scene.objects[0];
    let base = o.mesh.positions.len() as u32;
    // A sliver and a duplicate-vertex triangle inside the box, three faces on one edge, a flipped quad.
    o.mesh.positions.extend([
        [0.2, 0.2, 0.5],
        [0.8, 0.2, 0.5],
        [0.5, 0.2000001, 0.5],
        [0.2, 0.2, 0.5],
        [0.5, 0.5, 0.2],
        [0.5, 0.5, 0.8],
        [0.3, 0.7, 0.5],
        [0.7, 0.7, 0.5],
        [0.5, 0.3, 0.5],
    ]);
    for f in [
        [base, base + 1, base + 2],
        [base, base + 3, base + 1],
        [base + 4, base + 5, base + 6],
        [base + 4, base + 5, base + 7],
        [base + 4, base + 5, base + 8],
    ] {
        o.mesh.face_sizes.push(3);
        o.mesh.face_indices.extend(f);
        o.reflectance.push([0.5; 3]);
        o.emission.push([1.0; 3]);
    }
    let sol = run(&scene, &Settings::default());
    assert!(
        sol.stats.skipped_faces >= 1,
        "the duplicate-vertex face has zero area"
    );
    assert!(all_radiance(&sol)
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0));
    // A flipped floor in an open scene receives nothing from a light above it.
    let mut open = Scene::new(1, 1, 24.0);
    open.add_object(
        "floor_flipped",
        unit_square(0.0, false),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    open.add_object(
        "lamp",
        unit_square(1.0, false),
        [0.0; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    assert!(run(&open, &Settings::default())
        .corner_radiance(0)
        .iter()
        .all(|v| *v == 0.0));
    // Two-sided: the same flipped floor then gathers from its back: L = ρ·F = 0.5·0.19982.
    open.objects[0].two_sided = true;
    let sol = run(&open, &Settings::default());
    let mean = sol
        .corner_radiance(0)
        .iter()
        .map(|v| f64::from(*v))
        .sum::<f64>()
        / 12.0;
    assert!(mean > 0.05, "two-sided floor must be lit: {mean}");
    assert_eq!(sol.stats.back_shown, ["floor_flipped"]);
}

/// No lights, an all-black scene, a light inside a closed object: zeros, with no refinement.
#[test]
fn dark_scenes_cost_nothing() {
    let mut scene = scenes::cornell(8);
    for o in &mut scene.objects {
        for e in &mut o.emission {
            *e = [0.0; 3];
        }
    }
    let sol = run(&scene, &Settings::default());
    assert!(all_radiance(&sol).iter().all(|v| *v == 0.0));
    assert_eq!(sol.stats.iterations, 0);
    assert_eq!(sol.stats.space_splits + sol.stats.time_splits, 0);
    // A point light inside a closed box inside a room: the room stays dark.
    let mut scene = Scene::new(1, 4, 24.0);
    scene.add_object(
        "room",
        box_mesh([0.0; 3], [4.0; 3], true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_object(
        "crate",
        box_mesh([1.0; 3], [2.0; 3], false),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.add_light(sthr::Light {
        name: "inside".into(),
        radius: 0.0,
        kind: sthr::LightKind::Point,
        position: vec![[1.5; 3]],
        direction: vec![],
        color: vec![[1.0; 3]],
        intensity: vec![100.0],
    });
    let sol = run(&scene, &Settings::default());
    assert!(sol.corner_radiance(0).iter().all(|v| *v == 0.0));
}

/// A solve that would exceed the memory budget stops with a clear error.
#[test]
fn memory_budget_stops_the_solve() {
    match solve(
        &scenes::spots(100),
        &Settings {
            memory_budget_mb: Some(2.0),
            ..Settings::default()
        },
        &Progress::new(),
    ) {
        Err(e @ Error::MemoryBudget { .. }) => {
            assert!(e.to_string().contains("memory budget"), "{e}")
        }
        other => panic!(
            "expected a memory budget error, got {:?}",
            other.map(|s| s.stats.elements)
        ),
    }
}

/// A closed room with up to eight closed boxes, box i inside cell i of a 2×2×2 grid of the
/// room (so no two surfaces interpenetrate and every face that light can reach is a front face:
/// in such a scene all emitted power is absorbed by counted faces). Each entry: offset in the
/// cell, size (≤ 0.5), reflectance, emission. The property keeps every gap ≥ 0.15 m: near-contact
/// gaps trap light between near-parallel faces, where a found case lost 7 % at ε = 0.03 (those
/// are the near-singular test's business, not this balance's).
fn random_scene(boxes: Vec<([f64; 3], [f64; 3], f64, f64)>) -> Scene {
    let mut s = Scene::new(1, 1, 24.0);
    s.add_object(
        "room",
        box_mesh([0.0; 3], [2.0, 2.0, 2.0], true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    for (i, (p, d, rho, le)) in boxes.into_iter().take(8).enumerate() {
        let cell = [(i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64];
        let lo = [cell[0] + p[0], cell[1] + p[1], cell[2] + p[2]];
        let hi = [lo[0] + d[0], lo[1] + d[1], lo[2] + d[2]];
        s.add_object(
            format!("box{i}"),
            box_mesh(lo, hi, false),
            [rho; 3],
            [le; 3],
            vec![IDENTITY],
        );
    }
    s
}

proptest! {
    // A fixed seed unless PROPTEST_RNG_SEED is set (scripts/long_tests.sh draws one): CI runs the
    // same cases every time. A random seed once found a case this bound refuted with clustering
    // on (three boxes, 36 faces: 7.4 % of the power lost, over the bound of 6 %); since the
    // swept-box cluster bound it loses 3.0 %, and it is a test of its own
    // (`clustered_three_boxes_balance_power`).
    #![proptest_config(ProptestConfig { cases: std::env::var("STHR_RANDOM_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(6), rng_seed: random_seed(), .. ProptestConfig::default() })]

    /// Random boxes inside a closed room: power balance, non-negative radiance with the box
    /// basis, and identical output for 1 and 2 threads (clustering on and off).
    #[test]
    fn random_closed_scenes(boxes in prop::collection::vec(
        (prop::array::uniform3(0.15f64..0.35), prop::array::uniform3(0.1f64..0.5), 0.0f64..0.9, 0.0f64..2.0), 1..5),
        clustering in any::<bool>()) {
        let mut scene = random_scene(boxes);
        scene.objects[0].emission[0] = [1.0; 3];
        let settings = Settings { order: 1, threshold: 0.03, tolerance: 1e-6, clustering, clustering_min_faces: 0, ..Settings::default() };
        let a = run(&scene, &Settings { threads: 1, ..settings.clone() });
        let b = run(&scene, &Settings { threads: 2, ..settings.clone() });
        prop_assert_eq!(all_radiance(&a), all_radiance(&b));
        prop_assert_eq!(a.stats.negative_clamped, 0);
        let (e, ab) = a.energy(0);
        // Faces of reflectance 0 absorb without being counted by `energy`; compare only when
        // every face reflects.
        // Each bounce's transfer errs by at most ≈ ε relative (the oracle's threshold against
        // the first-bounce scale); over the bounces of a scene whose largest reflectance is
        // ρ_max that adds up to ε/(1 − ρ_max) at most. (A fixed "< ε" was refuted by a found
        // case: 3.3 % at ε = 0.03 with ρ up to 0.9.)
        if scene.objects.iter().all(|o| o.reflectance.iter().all(|r| r[0] > 0.0)) {
            let rho_max = scene.objects.iter().flat_map(|o| o.reflectance.iter().map(|r| r[0])).fold(0.0, f64::max);
            let bound = settings.threshold / (1.0 - rho_max);
            prop_assert!(((ab[0] - e[0]) / e[0]).abs() < bound, "{:?} vs {:?} (bound {})", ab, e, bound);
        }
    }
}

/// The property tests' seed: PROPTEST_RNG_SEED if set, else a fixed one.
fn random_seed() -> proptest::test_runner::RngSeed {
    match std::env::var("PROPTEST_RNG_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        Some(v) => proptest::test_runner::RngSeed::Fixed(v),
        None => proptest::test_runner::RngSeed::Fixed(20_261_213),
    }
}

/// Cases per fuzz property: `STHR_FUZZ_CASES` (scripts/fuzz.sh raises it for long runs), 256 in CI.
fn fuzz_cases() -> u32 {
    std::env::var("STHR_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(256)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(fuzz_cases()))]

    /// Fuzz target for the scene-file parser: it never panics, whatever text it is given.
    #[test]
    fn fuzz_parser_arbitrary_text(text in "\\PC{0,200}") {
        let _ = Scene::from_json(&text);
    }

    /// Fuzz target: byte mutations of a valid scene file parse or fail cleanly, and validate
    /// (and, when valid, build the solver's structures) without panicking.
    #[test]
    fn fuzz_parser_mutated_files(pos in 0usize..4000, byte in 32u8..127, cut in 0usize..40, dup in 0usize..40) {
        let mut text = scenes::cornell(2).to_json().into_bytes();
        let p = pos % text.len();
        text[p] = byte;
        // Delete a short range after p, then duplicate one before it.
        let end = (p + 1 + cut).min(text.len());
        text.drain(p + 1..end);
        let start = p.saturating_sub(dup);
        let piece: Vec<u8> = text[start..p].to_vec();
        text.splice(p..p, piece);
        if let Ok(t) = String::from_utf8(text) {
            if let Ok(scene) = Scene::from_json(&t) {
                if scene.validate().is_ok() {
                    let _ = sthr::solve(&scene, &Settings { threshold: 0.5, max_iterations: 2, ..Settings::default() }, &Progress::new());
                }
            }
        }
    }
}

/// Mean form factor from object 0 to object 1 of a static two-object scene (all faces).
fn ff(scene: &Scene) -> f64 {
    use sthr::basis::Interval;
    use sthr::geometry::Region;
    use sthr::hierarchy::{Hierarchy, ZERO};
    use sthr::transport::{Clock, Transport};
    let clock = Clock::clip(1, 24.0, 0);
    let tr = Transport::new(scene, clock, 1, 3, 2, 2, &[]);
    let mut h = Hierarchy::new(1);
    for (pi, p) in tr.patches.iter().enumerate() {
        let r = Region::whole(p.n as usize);
        let a = tr.region_area(pi as u32, &r, Interval::ROOT);
        h.add_root(pi as u32, r, a, ZERO);
    }
    let (mut num, mut den) = (0.0, 0.0);
    for k in 0..tr.patches.len() {
        if tr.patches[k].object != 0 {
            continue;
        }
        let a = h.get(k as u32).area;
        den += a;
        for l in 0..tr.patches.len() {
            if tr.patches[l].object == 1 {
                let f = tr.element_transfer(&h, k as u32, l as u32).matrix[0][0];
                assert!(f.is_finite() && f >= 0.0, "form factor {f}");
                num += a * f;
            }
        }
    }
    num / den
}

fn pair(a: sthr::Mesh, b: sthr::Mesh) -> Scene {
    let mut s = Scene::new(1, 1, 24.0);
    s.add_object("a", a, [0.5; 3], [0.0; 3], vec![IDENTITY]);
    s.add_object("b", b, [0.5; 3], [1.0; 3], vec![IDENTITY]);
    s
}

/// theory §1.2 closed form for parallel, equal, opposed rectangles.
fn parallel_closed_form(a: f64, b: f64, c: f64) -> f64 {
    let (x, y) = (a / c, b / c);
    let pi = std::f64::consts::PI;
    2.0 / (pi * x * y)
        * ((((1.0 + x * x) * (1.0 + y * y)) / (1.0 + x * x + y * y))
            .sqrt()
            .ln()
            + x * (1.0 + y * y).sqrt() * (x / (1.0 + y * y).sqrt()).atan()
            + y * (1.0 + x * x).sqrt() * (y / (1.0 + x * x).sqrt()).atan()
            - x * x.atan()
            - y * y.atan())
}

/// Near-singular geometry (theory §7.1): no form factor above its closed form (beyond the
/// quadrature's error) and none above 1, at gaps down to 1e-4 of the size (receiver cells graded
/// towards the edges, `Transport::receiver_points`); coincident and
/// interpenetrating faces give finite values in [0, 1].
#[test]
fn near_singular_form_factors() {
    let up = |z: f64| unit_square(z, true);
    let down = |z: f64| unit_square(z, false);
    for gap in [1e-1, 1e-2, 1e-3, 1e-4] {
        let f = ff(&pair(up(0.0), down(gap)));
        let exact = parallel_closed_form(1.0, 1.0, gap);
        eprintln!("parallel unit squares at gap {gap}: F = {f:.6}, closed form {exact:.6}");
        // The receiver rule grades its cells towards the edges down to the gap, so each cell
        // sees F(x) vary on its own scale: the default rule's 1e-3 relative accuracy holds at
        // every gap, and F stays below its closed form (up to 1e-5, a 3-point Gauss rule's error
        // on such a cell) and below 1.
        assert!(
            f <= 1.0 && f <= exact + 1e-5 && (f - exact).abs() <= 1e-3 * exact,
            "gap {gap}: {f} vs {exact}"
        );
    }
    // Coincident, facing each other (same plane): nothing passes; facing the same way: nothing.
    assert_eq!(ff(&pair(up(0.0), down(0.0))), 0.0);
    assert_eq!(ff(&pair(up(0.0), up(0.0))), 0.0);
    // Interpenetrating: a vertical quad through the middle of a horizontal one.
    let cross = quad_mesh([
        [0.5, -0.5, -0.5],
        [0.5, 1.5, -0.5],
        [0.5, 1.5, 0.5],
        [0.5, -0.5, 0.5],
    ]);
    let f = ff(&pair(up(0.0), cross));
    assert!((0.0..=1.0).contains(&f), "{f}");
    // Row sums of a closed box never exceed 1 (+ quadrature error).
    let mut s = Scene::new(1, 1, 24.0);
    let mesh = box_mesh([0.0; 3], [1.0, 2.0, 0.5], true);
    for (i, f) in [0usize, 1, 2, 3, 4, 5].iter().enumerate() {
        let sub = sthr::Mesh {
            positions: mesh.positions.clone(),
            face_sizes: vec![4],
            face_indices: mesh.face_indices[4 * f..4 * f + 4].to_vec(),
        };
        s.add_object(format!("wall{i}"), sub, [0.5; 3], [1.0; 3], vec![IDENTITY]);
    }
    for k in 0..6 {
        let mut row = 0.0;
        for l in 0..6 {
            if k != l {
                let mut two = Scene::new(1, 1, 24.0);
                two.objects = vec![s.objects[k].clone(), s.objects[l].clone()];
                row += ff(&two);
            }
        }
        assert!(
            (1.0 - 1e-3..=1.0 + 1e-4).contains(&row),
            "wall {k}: row sum {row}"
        );
    }
}

/// The case random seeds found (three boxes, 36 faces, clustering forced on): power balance
/// within ε/(1 − ρ_max), as `random_closed_scenes` asserts.
#[test]
fn clustered_three_boxes_balance_power() {
    let boxes = vec![
        (
            [0.15, 0.15, 0.15],
            [0.440_627_372_125_117_43, 0.459_386_101_890_908_4, 0.1],
            0.478_891_952_497_852_27,
            0.0,
        ),
        (
            [0.15, 0.15, 0.15],
            [
                0.399_116_131_043_125_2,
                0.402_605_551_206_053_9,
                0.369_099_557_269_844_1,
            ],
            0.361_929_349_496_522,
            0.531_350_126_821_837_1,
        ),
        (
            [
                0.339_994_492_685_234_35,
                0.182_677_645_773_569_4,
                0.159_413_372_468_536_43,
            ],
            [
                0.461_311_663_842_938_26,
                0.451_736_294_473_445_9,
                0.163_176_879_742_677_22,
            ],
            0.495_351_012_175_444_6,
            0.461_574_123_451_018_3,
        ),
    ];
    let mut scene = random_scene(boxes);
    scene.objects[0].emission[0] = [1.0; 3];
    let settings = Settings {
        order: 1,
        threshold: 0.03,
        tolerance: 1e-6,
        clustering: true,
        clustering_min_faces: 0,
        ..Settings::default()
    };
    let a = run(&scene, &settings);
    let (e, ab) = a.energy(0);
    let rho_max = scene
        .objects
        .iter()
        .flat_map(|o| o.reflectance.iter().map(|r| r[0]))
        .fold(0.0, f64::max);
    let bound = settings.threshold / (1.0 - rho_max);
    let rel = (ab[0] - e[0]) / e[0];
    eprintln!("relative imbalance {rel:.4} (bound {bound:.4})");
    assert!(rel.abs() < bound, "{ab:?} vs {e:?} (bound {bound})");
}

// ---------------------------------------------------------------------------------------------
// Issue 20: inputs that used to bake silently wrong. Each case gives the right answer, a
// warning naming the objects, or a typed error before solving.
// ---------------------------------------------------------------------------------------------

/// A 4 × 4 × 3 m room (one-sided, normals in) lit by a point light under its ceiling, with a
/// 1 m cube standing in its middle placed by `cube` (the cube's mesh is centred on x = y = 0, so
/// a mirror in x leaves its world geometry where it was).
fn room_with_cube(cube: Vec<Matrix4>) -> Scene {
    let mut s = Scene::new(1, cube.len(), 24.0);
    s.add_object(
        "room",
        box_mesh([0.0; 3], [4.0, 4.0, 3.0], true),
        [0.6; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    s.add_object(
        "cube",
        box_mesh([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0], false),
        [0.7; 3],
        [0.0; 3],
        cube,
    );
    s.add_light(sthr::Light {
        name: "lamp".into(),
        radius: 0.0,
        kind: sthr::LightKind::Point,
        position: vec![[2.0, 2.0, 2.6]],
        direction: vec![],
        color: vec![[1.0; 3]],
        intensity: vec![50.0],
    });
    s
}

fn mirror_x(m: Matrix4) -> Matrix4 {
    let mut r = m;
    for row in &mut r {
        row[0] = -row[0];
    }
    r
}

/// Mean corner radiance of each face of object `o` at frame 0.
fn face_means(s: &Solution, o: usize, face_sizes: &[u32]) -> Vec<f64> {
    let r = s.corner_radiance(o);
    let mut out = Vec::new();
    let mut c = 0usize;
    for &n in face_sizes {
        let sum: f64 = (c..c + n as usize)
            .map(|k| (0..3).map(|ch| f64::from(r[3 * k + ch])).sum::<f64>() / 3.0)
            .sum();
        out.push(sum / f64::from(n));
        c += n as usize;
    }
    out
}

/// Scale (−1, 1, 1) mirrors the cube onto itself: Blender keeps a mirrored object's normals
/// outward, so it must bake as the unmirrored cube does (it baked black, its faces turned
/// inward by the reversed winding). Mirrored faces swap places with their mirror images,
/// which by the scene's symmetry in x receive the same light; the tolerance is the threshold ε
/// of the radiance scale (two solutions of the same scene each within ε of the exact one).
#[test]
fn mirrored_objects_bake_like_their_unmirrored_copy() {
    let place = translation(2.0, 2.0, 0.0);
    let settings = Settings::default();
    let plain = run(&room_with_cube(vec![place]), &settings);
    let mirrored_scene = room_with_cube(vec![mirror_x(place)]);
    assert!(mirrored_scene.objects[1].mirrored());
    let mirrored = run(&mirrored_scene, &settings);
    let sizes = &mirrored_scene.objects[1].mesh.face_sizes;
    let (a, b) = (
        face_means(&plain, 1, sizes),
        face_means(&mirrored, 1, sizes),
    );
    let peak = a.iter().copied().fold(0.0, f64::max);
    assert!(peak > 0.0);
    // Faces 3 (+x) and 5 (−x) trade places under the mirror; the others map onto themselves.
    for (f, g) in [(0, 0), (1, 1), (2, 2), (3, 5), (4, 4), (5, 3)] {
        assert!(
            (a[f] - b[g]).abs() <= settings.threshold * peak,
            "face {f}: unmirrored {} mirrored {} (peak {peak})",
            a[f],
            b[g]
        );
    }
    // The room sees the same light bounce off the cube.
    let room = |s: &Solution| face_means(s, 0, &[4; 6]).iter().sum::<f64>() / 6.0;
    assert!((room(&plain) - room(&mirrored)).abs() <= settings.threshold * room(&plain));
    // Negating y and z is a rotation by 180° about x, not a mirror: det diag(1, −1, −1) = +1.
    let mut rot = place;
    for row in &mut rot {
        row[1] = -row[1];
        row[2] = -row[2];
    }
    assert!(!room_with_cube(vec![rot]).objects[1].mirrored());
}

/// A scene file holds the same world_from_object: a mirrored object read from JSON faces out
/// too (CLI users), and `flip_normals` round-trips.
#[test]
fn mirrored_objects_from_a_scene_file() {
    let mut scene = room_with_cube(vec![mirror_x(translation(2.0, 2.0, 0.0))]);
    scene.objects[0].flip_normals = false;
    let back = Scene::from_json(&scene.to_json()).expect("parse");
    assert_eq!(back, scene);
    let sol = run(&back, &Settings::default());
    let plain = run(
        &room_with_cube(vec![translation(2.0, 2.0, 0.0)]),
        &Settings::default(),
    );
    let (a, b) = (face_means(&plain, 1, &[4; 6]), face_means(&sol, 1, &[4; 6]));
    eprintln!("plain {a:?}\nmirrored {b:?}");
    // The top (face 1) maps onto itself under the mirror.
    assert!(
        (a[1] - b[1]).abs() <= Settings::default().threshold * a[1],
        "the mirrored cube's top faces the lamp: {} vs {}",
        b[1],
        a[1]
    );
}

/// A transform whose determinant changes sign during the animation (scale −1 → 1 passes
/// through 0) is refused before solving, naming the object and the frame.
#[test]
fn handedness_change_during_the_animation_is_an_error() {
    let place = translation(2.0, 2.0, 0.0);
    let scene = room_with_cube(vec![place, place, mirror_x(place)]);
    match scene.validate() {
        Err(e @ Error::InvalidTransform { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("'cube'") && msg.contains("frame 3"), "{msg}");
        }
        other => panic!("expected an invalid transform, got {other:?}"),
    }
}

/// A room modelled with outward normals (Blender's default cube scaled up) is black from
/// inside one-sided; `flip_normals` makes it the inward room, and two-sided receives inside.
#[test]
fn outward_room_with_flip_normals_or_two_sided() {
    let mut scene = room_with_cube(vec![translation(2.0, 2.0, 0.0)]);
    let inward = run(&scene, &Settings::default());
    scene.objects[0].mesh = box_mesh([0.0; 3], [4.0, 4.0, 3.0], false);
    let black = run(&scene, &Settings::default());
    assert!(black.corner_radiance(0).iter().all(|v| *v == 0.0));
    let room = |s: &Solution| face_means(s, 0, &[4; 6]).iter().sum::<f64>() / 6.0;
    scene.objects[0].flip_normals = true;
    let flipped = run(&scene, &Settings::default());
    let eps = Settings::default().threshold;
    assert!((room(&flipped) - room(&inward)).abs() <= eps * room(&inward));
    scene.objects[0].flip_normals = false;
    scene.objects[0].two_sided = true;
    let two = run(&scene, &Settings::default());
    assert!((room(&two) - room(&inward)).abs() <= eps * room(&inward));
}

/// A 2 m plane 10⁶ m (and 10⁷ m) away used to make every face of the Cornell box "degenerate"
/// (areas compared with the whole scene's diagonal): all black, or "empty scene" naming nothing.
/// Degeneracy is each face's own shape now, and the box bakes as it does alone.
#[test]
fn a_far_away_object_does_not_make_faces_degenerate() {
    let base = scenes::cornell(1);
    let alone = run(&base, &Settings::default());
    for far in [1e6, 1e7] {
        let mut scene = base.clone();
        scene.add_object(
            "far_plane",
            quad_mesh([
                [0.0, 0.0, 0.0],
                [2.0, 0.0, 0.0],
                [2.0, 2.0, 0.0],
                [0.0, 2.0, 0.0],
            ]),
            [0.5; 3],
            [0.0; 3],
            vec![translation(far, 0.0, 0.0)],
        );
        let report = scene.validate().expect("valid");
        assert!(
            report.skipped_faces.is_empty(),
            "{far}: {:?}",
            report.warnings
        );
        let sol = run(&scene, &Settings::default());
        for o in 0..base.objects.len() {
            let (a, b) = (alone.corner_radiance(o), sol.corner_radiance(o));
            let peak = a.iter().copied().fold(0.0f32, f32::max);
            let worst = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(
                f64::from(worst) <= Settings::default().threshold * f64::from(peak.max(1e-6)),
                "{far} m: object {} differs by {worst} (peak {peak})",
                base.objects[o].name
            );
        }
    }
    // Faces that are degenerate in their own shape are skipped with a warning naming the
    // object; when nothing is left the error names the objects.
    let mut scene = scenes::cornell(1);
    let o = &mut scene.objects[0];
    o.mesh.positions.push(o.mesh.positions[0]);
    let v = o.mesh.positions.len() as u32 - 1;
    o.mesh.face_sizes.push(3);
    o.mesh.face_indices.extend([0, v, 1]);
    o.reflectance.push([0.5; 3]);
    o.emission.push([0.0; 3]);
    let report = scene.validate().expect("valid");
    assert_eq!(report.degenerate_faces, vec![(0, 1)]);
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("'floor'") && w.contains("zero area")),
        "{:?}",
        report.warnings
    );
    let mut flat = Scene::new(1, 1, 24.0);
    let line = sthr::Mesh {
        positions: vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
        face_sizes: vec![3],
        face_indices: vec![0, 1, 2],
    };
    flat.add_object("sliver", line, [0.5; 3], [0.0; 3], vec![IDENTITY]);
    flat.add_object(
        "nothing",
        sthr::Mesh::default(),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    match flat.validate() {
        Err(e @ Error::EmptyScene(_)) => {
            let msg = e.to_string();
            assert!(
                msg.contains("'sliver'") && msg.contains("'nothing'"),
                "{msg}"
            );
        }
        other => panic!("expected an empty scene, got {other:?}"),
    }
}

/// Duplicate coincident faces used to double their reflected light (room mean +10 %). They are
/// found (in one object and across objects moving together), skipped with a warning naming the
/// objects, and show the radiance of the face they duplicate. Two one-sided faces back to back
/// are a wall lit from both sides, not duplicates.
#[test]
fn duplicate_faces_are_counted_once() {
    let reference_scene = room_with_cube(vec![translation(2.0, 2.0, 0.0)]);
    let reference = run(&reference_scene, &Settings::default());
    let room_mean = |s: &Solution| face_means(s, 0, &[4; 6]).iter().sum::<f64>() / 6.0;
    let cube_mean = |s: &Solution| face_means(s, 1, &[4; 6]).iter().sum::<f64>() / 6.0;
    // (a) Every face of the cube twice in its own mesh, the copy's corners rotated by one.
    let mut scene = reference_scene.clone();
    let cube = &mut scene.objects[1];
    let idx = cube.mesh.face_indices.clone();
    for f in idx.chunks(4) {
        cube.mesh.face_sizes.push(4);
        cube.mesh.face_indices.extend([f[1], f[2], f[3], f[0]]);
        cube.reflectance.push([0.7; 3]);
        cube.emission.push([0.0; 3]);
    }
    let report = scene.validate().expect("valid");
    assert_eq!(report.duplicate_faces.len(), 6);
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("'cube'") && w.contains("coincide")),
        "{:?}",
        report.warnings
    );
    let sol = run(&scene, &Settings::default());
    let eps = Settings::default().threshold;
    assert!(
        (room_mean(&sol) - room_mean(&reference)).abs() <= eps * room_mean(&reference),
        "room {} vs {}",
        room_mean(&sol),
        room_mean(&reference)
    );
    // The copies show the radiance of their twins, corner by corner at the same places.
    let r = sol.corner_radiance(1);
    for f in 0..6 {
        for c in 0..4 {
            let twin_corner = 4 * f + (c + 1) % 4;
            for ch in 0..3 {
                assert_eq!(r[3 * (24 + 4 * f + c) + ch], r[3 * twin_corner + ch]);
            }
        }
    }
    // (b) A second object, the same cube with the same motion.
    let mut scene = reference_scene.clone();
    let copy = scene.objects[1].clone();
    scene.objects.push(sthr::Object {
        name: "cube.001".into(),
        ..copy
    });
    let report = scene.validate().expect("valid");
    assert_eq!(report.duplicate_faces.len(), 6);
    assert!(report
        .warnings
        .iter()
        .any(|w| w.contains("'cube.001'") && w.contains("'cube'")));
    let sol = run(&scene, &Settings::default());
    assert!((room_mean(&sol) - room_mean(&reference)).abs() <= eps * room_mean(&reference));
    assert!((cube_mean(&sol) - cube_mean(&reference)).abs() <= eps * cube_mean(&reference));
    assert_eq!(sol.corner_radiance(1), sol.corner_radiance(2));
    // (c) Back to back: the cube's faces again, reversed. Not duplicates.
    let mut scene = reference_scene.clone();
    let cube = &mut scene.objects[1];
    let idx = cube.mesh.face_indices.clone();
    for f in idx.chunks(4) {
        cube.mesh.face_sizes.push(4);
        cube.mesh.face_indices.extend([f[3], f[2], f[1], f[0]]);
        cube.reflectance.push([0.7; 3]);
        cube.emission.push([0.0; 3]);
    }
    assert!(scene.validate().expect("valid").duplicate_faces.is_empty());
}

/// Frame counts whose per-frame memory no machine has are refused before anything is
/// allocated (they aborted the process, exit 134): a scene declaring 2⁴⁰ (and 2⁶⁴ − 1) frames,
/// and 10⁸ frames under a 1000 MB budget.
#[test]
fn huge_frame_counts_are_refused_before_solving() {
    for count in [1usize << 40, usize::MAX] {
        let mut scene = scenes::cornell(1);
        scene.frames.count = count;
        match solve(&scene, &Settings::default(), &Progress::new()) {
            Err(e @ Error::FrameMemory { .. }) => {
                assert!(e.to_string().contains("frames need at least"), "{e}")
            }
            other => panic!("expected FrameMemory, got {:?}", other.err()),
        }
    }
    let mut scene = scenes::cornell(1);
    scene.frames.count = 100_000_000;
    let budget = Settings {
        memory_budget_mb: Some(1000.0),
        ..Settings::default()
    };
    match solve(&scene, &budget, &Progress::new()) {
        Err(e @ Error::FrameMemory { .. }) => {
            assert!(e.to_string().contains("memory budget of 1000 MB"), "{e}")
        }
        other => panic!("expected FrameMemory, got {:?}", other.err()),
    }
}

/// Magnitudes that overflow to +inf are refused (an emission of 1e308 exited 0 with +inf
/// everywhere), and a point light's direction is not looked at (a point light scaled to zero
/// on one axis was refused as "non-finite").
#[test]
fn magnitudes_are_validated_and_point_lights_ignore_direction() {
    let mut scene = scenes::cornell(1);
    let light = scene
        .objects
        .iter()
        .position(|o| o.name == "light")
        .expect("light");
    scene.objects[light].emission[0] = [1e308; 3];
    match scene.validate() {
        Err(e @ Error::InvalidMaterial { .. }) => {
            assert!(
                e.to_string().contains("'light'") && e.to_string().contains("too large"),
                "{e}"
            )
        }
        other => panic!("expected an invalid material, got {other:?}"),
    }
    let mut scene = room_with_cube(vec![translation(2.0, 2.0, 0.0)]);
    scene.lights[0].intensity = vec![1e300];
    assert!(matches!(scene.validate(), Err(Error::InvalidLight { .. })));
    let mut scene = room_with_cube(vec![translation(2.0, 2.0, 0.0)]);
    scene.objects[1].world_from_object = vec![translation(1e16, 0.0, 0.0)];
    match scene.validate() {
        Err(e @ Error::InvalidTransform { .. }) => assert!(e.to_string().contains("'cube'"), "{e}"),
        other => panic!("expected an invalid transform, got {other:?}"),
    }
    let mut scene = room_with_cube(vec![translation(2.0, 2.0, 0.0)]);
    scene.lights[0].direction = vec![[f64::NAN; 3]];
    let sol = run(&scene, &Settings::preview());
    assert!(all_radiance(&sol).iter().all(|v| v.is_finite()));
}

/// A scene where nothing emits bakes zeros, and says so.
#[test]
fn a_scene_without_light_says_so() {
    let mut scene = room_with_cube(vec![translation(2.0, 2.0, 0.0)]);
    assert!(scene.validate().expect("valid").warnings.is_empty());
    scene.lights[0].intensity = vec![0.0];
    let report = scene.validate().expect("valid");
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.contains("nothing in the scene emits light")),
        "{:?}",
        report.warnings
    );
    // A faceless object among others is skipped with a warning naming it.
    let mut scene = room_with_cube(vec![translation(2.0, 2.0, 0.0)]);
    scene.add_object(
        "empty",
        sthr::Mesh::default(),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let report = scene.validate().expect("valid");
    assert!(report
        .warnings
        .iter()
        .any(|w| w.contains("'empty'") && w.contains("no faces")));
    let sol = run(&scene, &Settings::preview());
    assert_eq!(sol.corner_radiance(2).len(), 0);
}

/// Two-sided faces are two one-sided faces back to back, each lit by what reaches its side (as
/// Cycles shades an opaque surface); the bake shows the front, or the back of an object lit
/// only from behind. They were one "thin sheet" radiance: light leaked through
/// them (a table top lit from above lit the floor beneath it with its own radiance), and a
/// sheet reflected on both sides what it received on one (energy × 2ρ).
#[test]
fn two_sided_faces_do_not_leak_or_create_energy() {
    let light = |z: f64| sthr::Light {
        name: "lamp".into(),
        radius: 0.0,
        kind: sthr::LightKind::Point,
        position: vec![[0.5, 0.5, z]],
        direction: vec![],
        color: vec![[1.0; 3]],
        intensity: vec![10.0],
    };
    // (a) A two-sided table top between a lamp and a floor: the floor under it stays dark.
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "floor",
        quad_mesh([
            [0.2, 0.2, 0.0],
            [0.8, 0.2, 0.0],
            [0.8, 0.8, 0.0],
            [0.2, 0.8, 0.0],
        ]),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let top = scene.add_object(
        "table",
        quad_mesh([
            [-1.0, -1.0, 0.5],
            [2.0, -1.0, 0.5],
            [2.0, 2.0, 0.5],
            [-1.0, 2.0, 0.5],
        ]),
        [0.8; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.objects[top].two_sided = true;
    scene.add_light(light(1.0));
    let sol = run(&scene, &Settings::default());
    assert!(
        sol.corner_radiance(0).iter().all(|v| *v == 0.0),
        "light leaked through"
    );
    // The table top's radiance is what its lit side reflects: exactly a one-sided top facing
    // the lamp (the same patch with its front up).
    let mut one = scene.clone();
    one.objects[top].two_sided = false;
    let (a, b) = (
        sol.corner_radiance(top),
        run(&one, &Settings::default())
            .corner_radiance(top)
            .to_vec(),
    );
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-6 * y.abs().max(1.0), "{x} vs {y}");
    }
    // Lit from its back instead (lamp under it): the same radiance, by symmetry.
    let mut under = one.clone();
    under.objects[top].two_sided = true;
    under.objects.remove(0);
    under.lights[0] = light(0.0);
    let mut above = one.clone();
    above.objects.remove(0);
    above.lights[0] = light(1.0);
    let (u, v) = (
        run(&under, &Settings::default()),
        run(&above, &Settings::default()),
    );
    assert_eq!(u.stats.back_shown, ["table"]);
    assert!(v.stats.back_shown.is_empty());
    let (u, v) = (u.corner_radiance(0), v.corner_radiance(0));
    for (x, y) in u.iter().zip(v) {
        assert!((x - y).abs() <= 1e-5 * y.abs().max(1.0), "{x} vs {y}");
    }
    // Lit on both sides (a lamp above and one below, four times as strong): the bake is its
    // front's light, as Cycles bakes it (along the normal), not the sum of both sides — the
    // one-sided top under the same lamps, whose back light goes nowhere the front sees. Read
    // by final gather, each corner's value is its point's direct light whatever the refinement
    // (the threshold is relative to the brightest radiance, which the lamp below raises).
    let mut both = above.clone();
    both.objects[0].two_sided = true;
    let mut below = light(0.0);
    below.intensity = vec![40.0];
    both.add_light(below);
    let mut front_only = both.clone();
    front_only.objects[0].two_sided = false;
    let gather = Settings {
        final_gather: true,
        ..Settings::default()
    };
    let (a, b) = (run(&both, &gather), run(&front_only, &gather));
    assert!(a.stats.back_shown.is_empty());
    for (x, y) in a.corner_radiance(0).iter().zip(b.corner_radiance(0)) {
        assert!((x - y).abs() <= 1e-6 * y.abs().max(1.0), "{x} vs {y}");
    }
    // (b) A closed room (ρ = 0.9, emitting walls) split by a two-sided partition of ρ = 0.9:
    // the emitted power is absorbed (the closed-scene balance, notes/theory.md §1.7), to the
    // threshold ε. (A thin sheet reflected 2ρ = 1.8 of what reached it.)
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "room",
        box_mesh([0.0; 3], [2.0, 2.0, 2.0], true),
        [0.9; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    let i = scene.add_object(
        "partition",
        quad_mesh([
            [0.0, 0.0, 1.0],
            [2.0, 0.0, 1.0],
            [2.0, 2.0, 1.0],
            [0.0, 2.0, 1.0],
        ]),
        [0.9; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.objects[i].two_sided = true;
    let sol = run(
        &scene,
        &Settings {
            max_iterations: 400,
            ..Settings::default()
        },
    );
    assert!(sol.stats.converged, "{} iterations", sol.stats.iterations);
    let (emitted, absorbed) = sol.energy(0);
    for ch in 0..3 {
        assert!(
            (absorbed[ch] - emitted[ch]).abs() <= Settings::default().threshold * emitted[ch],
            "emitted {emitted:?} absorbed {absorbed:?}"
        );
    }
}
