//! Whole-solver properties with known answers (notes/theory.md §1.7–1.9, §2).

use sthr::basis::Interval;
use sthr::geometry::Region;
use sthr::hierarchy::{Hierarchy, ZERO};
use sthr::scene::{translation, Matrix4, Scene, IDENTITY};
use sthr::scenes::{self, box_mesh, quad_mesh, unit_square};
use sthr::transport::{Clock, Transport};
use sthr::{solve, Method, Progress, Settings, Solution};

fn run(scene: &Scene, settings: &Settings) -> Solution {
    solve(scene, settings, &Progress::new()).expect("solve")
}

/// L = Lₑ/(1−ρ) on every element and every corner of a closed box. Links live on the space
/// leaves of their receivers, so each element's form factors sum to 1 up to the receiver
/// quadrature (2.4e-5 for adjacent faces at 3×3, theory §7.1), amplified by ρ/(1−ρ); the
/// iteration stops at a change below tolerance·scale, which leaves ≤ tol·ρ/(1−ρ)·scale.
#[test]
fn closed_box_is_uniform() {
    for rho in [0.5, 0.9] {
        let scene = scenes::closed_box(rho, 1.0);
        let settings = Settings {
            tolerance: 1e-6,
            ..Settings::default()
        };
        let sol = run(&scene, &settings);
        let expect = 1.0 / (1.0 - rho);
        for v in sol.corner_radiance(0) {
            assert!(
                ((f64::from(*v) - expect) / expect).abs() < 1e-3,
                "ρ={rho}: corner {v} vs {expect}"
            );
        }
        let mut state = 7u64;
        for _ in 0..200 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            let face = (state >> 33) as usize % 6;
            let u = ((state >> 13) & 0xffff) as f64 / 65536.0;
            let v = ((state >> 40) & 0xffff) as f64 / 65536.0;
            let l = sol.radiance_at(0, face, [u, v], 0);
            for c in l {
                assert!(
                    ((c - expect) / expect).abs() < 1e-3,
                    "ρ={rho}: face {face} ({u},{v}) {c} vs {expect}"
                );
            }
        }
        assert!(sol.stats.converged);
    }
}

/// A closed box whose walls carry light with ρ = 0.6 and show ρ_shown (the Principled BSDF's
/// diffuse colour under its specular layer, `Object::shown_reflectance`): B = Lₑ/(1−ρ) and
/// H = B everywhere, so the bake shows Lₑ + ρ_shown·Lₑ/(1−ρ) at every corner and point, with
/// and without the final gather, and the solve itself is the one without ρ_shown (the same
/// root coefficients, bit for bit). Tolerance as in `closed_box_is_uniform`.
#[test]
fn closed_box_shows_its_shown_reflectance() {
    let (rho, shown) = (0.6, [0.6 * 0.9626, 0.3, 0.0]);
    for final_gather in [false, true] {
        let settings = Settings {
            tolerance: 1e-6,
            final_gather,
            ..Settings::default()
        };
        let plain = run(&scenes::closed_box(rho, 1.0), &settings);
        let mut scene = scenes::closed_box(rho, 1.0);
        let faces = scene.objects[0].reflectance.len();
        scene.objects[0].shown_reflectance = vec![shown; faces];
        let sol = run(&scene, &settings);
        for f in 0..faces {
            assert_eq!(sol.root_coefficients(0, f), plain.root_coefficients(0, f));
        }
        let expect: [f64; 3] = std::array::from_fn(|c| 1.0 + shown[c] / (1.0 - rho));
        let corners = sol.corner_radiance(0);
        for (i, v) in corners.iter().enumerate() {
            let want = expect[i % 3];
            assert!(
                ((f64::from(*v) - want) / want).abs() < 1e-3,
                "final gather {final_gather}: corner value {i} {v} vs {want}"
            );
        }
        for face in 0..faces {
            let l = sol.radiance_at(0, face, [0.3, 0.7], 0);
            let g = sol.output_at(0, face, [0.3, 0.7], 0);
            assert_eq!(
                sol.gathered_at(0, face, [0.3, 0.7], 0).is_some(),
                final_gather
            );
            for c in 0..3 {
                assert!(((g[c] - expect[c]) / expect[c]).abs() < 1e-3, "{g:?}");
                assert!(
                    ((l[c] - expect[c]) / expect[c]).abs() < 1e-3,
                    "face {face} channel {c}: {} vs {}",
                    l[c],
                    expect[c]
                );
            }
        }
    }
}

/// B̄(t) = Ē(t)/(1−ρ) at every frame with a box moving inside a closed emitting room
/// (theory §1.7). Reciprocity and summation hold link by link except through the shadow-ray
/// visibility fraction, whose error the oracle keeps below ε·scale per link; the mean of those
/// errors enters B̄ amplified by 1/(1−ρ). Bound: ε·scale/(1−ρ) (scale = the first-bounce radiance).
#[test]
fn area_mean_identity_with_motion() {
    let rho = 0.5;
    let scene = scenes::moving_box_room(rho, 12);
    let settings = Settings {
        threshold: 0.05,
        ..Settings::default()
    };
    let sol = run(&scene, &settings);
    for f in 0..scene.frames.count {
        let (b, e) = sol.area_means(f);
        let expect = e[0] / (1.0 - rho);
        let bound = settings.threshold * rho * 1.0 / (1.0 - rho);
        assert!(
            (b[0] - expect).abs() <= bound,
            "frame {f}: mean {} vs {expect} (bound {bound})",
            b[0]
        );
    }
}

/// Emitted power equals absorbed power in a closed box with unequal reflectances.
#[test]
fn energy_balance_in_a_closed_scene() {
    let mut scene = Scene::new(1, 1, 24.0);
    let mut mesh = box_mesh([0.0; 3], [2.0, 1.0, 1.5], true);
    let rho = [
        [0.2, 0.4, 0.6],
        [0.8, 0.5, 0.3],
        [0.5; 3],
        [0.7, 0.7, 0.1],
        [0.3; 3],
        [0.6, 0.2, 0.4],
    ];
    let mut le = [[0.0; 3]; 6];
    le[1] = [1.0, 2.0, 0.5];
    scene.add_object(
        "room",
        std::mem::take(&mut mesh),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    scene.objects[0].reflectance = rho.to_vec();
    scene.objects[0].emission = le.to_vec();
    // The hierarchical operator conserves power up to the per-link errors the oracle bounds by
    // ε (relative to the radiance scale), so the relative imbalance stays below ε and shrinks
    // with it.
    // Face-level links (clustering off) are reciprocal, so the imbalance also shrinks with ε;
    // cluster links (point-to-point members, seed §3.5) are not, and are only bounded by ε.
    for clustering in [false, true] {
        let mut last = f64::INFINITY;
        for threshold in [0.1, 0.03, 0.01] {
            let sol = run(
                &scene,
                &Settings {
                    tolerance: 1e-7,
                    threshold,
                    clustering,
                    clustering_min_faces: 0,
                    ..Settings::default()
                },
            );
            let (emitted, absorbed) = sol.energy(0);
            let worst = (0..3)
                .map(|ch| ((absorbed[ch] - emitted[ch]) / emitted[ch]).abs())
                .fold(0.0, f64::max);
            eprintln!(
                "clustering {clustering}, threshold {threshold}: power imbalance {worst:.2e}"
            );
            assert!(
                worst < threshold,
                "clustering {clustering}, threshold {threshold}: imbalance {worst}"
            );
            if !clustering {
                assert!(worst < last, "imbalance must shrink with the threshold");
            }
            last = worst;
        }
    }
}

/// The Cornell box closed by a front wall (light reflectance 0.05 so that its faces count):
/// absorbed power matches emitted power within ε, as in the closed room above. This scene has
/// what that room lacks: an emitter lighting surfaces unevenly (a small light under the
/// ceiling) and occluders (two boxes), so the reflected radiance of every emitter element is
/// brightest where it faces the receivers most, and coarse links that take an emitter's mean
/// radiance underestimate what they carry. Before the oracle charged that bias against a
/// receiver's whole budget (`Solver::verdict`), 16–19 % of the power went missing here at any
/// ε from 0.2 to 0.02 (and 8 % at ε = 0.005).
#[test]
fn closed_cornell_box_balances_power() {
    let mut scene = scenes::cornell(1);
    scene.add_object(
        "front",
        quad_mesh([
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
        ]),
        [0.73; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    for o in &mut scene.objects {
        if o.name == "light" {
            o.reflectance = vec![[0.05; 3]];
        }
    }
    for threshold in [0.1, 0.05] {
        let sol = run(
            &scene,
            &Settings {
                threshold,
                ..Settings::default()
            },
        );
        let (emitted, absorbed) = sol.energy(0);
        let worst = (0..3)
            .map(|ch| ((absorbed[ch] - emitted[ch]) / emitted[ch]).abs())
            .fold(0.0, f64::max);
        eprintln!("closed Cornell, threshold {threshold}: power imbalance {worst:.3}");
        assert!(
            worst < threshold,
            "threshold {threshold}: absorbed {absorbed:?} vs emitted {emitted:?}"
        );
    }
}

/// A_k|T_k| I_kl = A_l|T_l| I_lkᵀ for nested intervals and a moving emitter (theory §1.7).
#[test]
fn reciprocity_of_interaction_matrices() {
    let frames = 8;
    let mut scene = Scene::new(0, frames, 8.0);
    scene.add_object(
        "floor",
        unit_square(0.0, true),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let path: Vec<Matrix4> = (0..frames)
        .map(|f| translation(0.1 * f as f64, 0.0, 1.0))
        .collect();
    scene.add_object("slider", unit_square(0.0, false), [0.5; 3], [1.0; 3], path);
    for order in 1..=3 {
        let clock = Clock::clip(8, 8.0, 3);
        let tr = Transport::new(&scene, clock, order, 8, 8, 1, &[]);
        let mut h = Hierarchy::new(order);
        for (pi, p) in tr.patches.iter().enumerate() {
            let r = Region::whole(p.n as usize);
            let a = tr.region_area(pi as u32, &r, Interval::ROOT);
            h.add_root(pi as u32, r, a, ZERO);
        }
        let kids = h.split_time(1, |_| ZERO);
        let grand = h.split_time(kids[1], |_| ZERO);
        for l in [1, kids[0], grand[0], grand[1]] {
            let k = 0;
            let ikl = tr.element_transfer(&h, k, l).matrix;
            let ilk = tr.element_transfer(&h, l, k).matrix;
            let (ek, el) = (h.get(k), h.get(l));
            let tk = 0.5f64.powi(i32::from(ek.interval.level));
            let tl = 0.5f64.powi(i32::from(el.interval.level));
            for i in 0..order {
                for j in 0..order {
                    let a = ek.area * tk * ikl[i][j];
                    let b = el.area * tl * ilk[j][i];
                    assert!(
                        (a - b).abs() <= 1e-6 * ikl[0][0].abs().max(1e-12),
                        "order {order}, emitter {l}: ({i},{j}) {a} vs {b}"
                    );
                }
            }
        }
    }
}

/// Case A (axial approach) and case B (rotating receiver) of theory §1.9: the receiver's time
/// coefficients over [0, 1) are ρ·c_i. Errors: the 512-gon's deficit (2π/512)²/6 = 2.5e-5, the
/// finite 1e-3 m receiver (≈ 1e-6), Gauss in time (< 1e-8): tolerance 1e-4 relative to c0.
#[test]
fn moving_receiver_closed_forms() {
    let rho = 0.5;
    for (scene, c0, c1) in [
        (scenes::case_a(64), 0.321751, -0.0848034),
        (scenes::case_b(64), 0.180063, -0.0170872),
    ] {
        for (order, clustering) in [(2, false), (3, false), (2, true)] {
            let settings = Settings {
                order,
                clustering,
                clustering_min_faces: 0,
                ..Settings::default()
            };
            let sol = run(&scene, &settings);
            let c = sol.root_coefficients(1, 0).expect("receiver");
            // Face links: the quadrature errors above. Cluster links (the 512 triangles as one
            // emitter of point sources) are accepted while their value is below ε·scale, so that
            // is their bound (scale = ρ·c0 here).
            let tol = if clustering {
                settings.threshold * rho * c0
            } else {
                1e-4 * c0
            };
            assert!(
                (c[0][0] / rho - c0).abs() < tol,
                "order {order}, clustering {clustering}: c0 {} vs {c0}",
                c[0][0] / rho
            );
            assert!(
                (c[0][1] / rho - c1).abs() < tol,
                "order {order}, clustering {clustering}: c1 {} vs {c1}",
                c[0][1] / rho
            );
        }
    }
}

/// A static scene: the space-time solve reproduces the static solve at every frame.
#[test]
fn static_scene_matches_static_solve() {
    let mut scene = scenes::cornell(6);
    let last = scene.objects.len() - 1;
    scene.objects[last].world_from_object.truncate(1);
    let st = run(&scene, &Settings::default());
    let fbf = run(
        &scene,
        &Settings {
            method: Method::FrameByFrame,
            ..Settings::default()
        },
    );
    assert_eq!(
        st.stats.time_splits, 0,
        "a static scene must never split in time"
    );
    for o in 0..st.object_count() {
        for (a, b) in st.corner_radiance(o).iter().zip(fbf.corner_radiance(o)) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1e-3),
                "{}: {a} vs {b}",
                st.object_name(o)
            );
        }
    }
}

/// A moving scene: space-time agrees with frame-by-frame within the threshold's error.
#[test]
fn moving_scene_matches_frame_by_frame() {
    let scene = scenes::cornell(16);
    let settings = Settings {
        threshold: 0.05,
        ..Settings::default()
    };
    let st = run(&scene, &settings);
    let fbf = run(
        &scene,
        &Settings {
            method: Method::FrameByFrame,
            ..settings.clone()
        },
    );
    let mut worst: f64 = 0.0;
    for f in 0..scene.frames.count {
        let (mut num, mut den) = (0.0, 0.0);
        for o in 0..st.object_count() {
            let n = st.corner_count(o) * 3;
            let (x, y) = (
                &st.corner_radiance(o)[f * n..(f + 1) * n],
                &fbf.corner_radiance(o)[f * n..(f + 1) * n],
            );
            for (p, q) in x.iter().zip(y) {
                num += f64::from((p - q).abs());
                den += f64::from(q.abs());
            }
        }
        worst = worst.max(num / den);
    }
    eprintln!("worst per-frame relative L1 difference: {worst}");
    assert!(worst < 2.0 * settings.threshold, "{worst}");
}

/// The seed's Figure 5 effect, measured on case A's motion (theory §1.9) with one square
/// emitter so that one link carries the light: (a) at the same time resolution (two intervals),
/// Haar jumps at t = ½ by tens of percent of the mean (theory: 45% for the disk) and M2 by about
/// 1%; (b) at the same threshold, where the oracle refines Haar further, M2's jump is still the
/// smaller one.
#[test]
fn m2_jump_is_far_below_haar() {
    let mut scene = scenes::case_a(64);
    scene.objects[0].mesh = quad_mesh([
        [-1.0, -1.0, 0.0],
        [1.0, -1.0, 0.0],
        [1.0, 1.0, 0.0],
        [-1.0, 1.0, 0.0],
    ]);
    scene.objects[0].reflectance = vec![[0.0; 3]];
    scene.objects[0].emission = vec![[1.0; 3]];
    let jump = |settings: Settings| {
        let sol = run(&scene, &settings);
        let (l, r) = sol.limits(1, 0, [0.5, 0.5], 0.5).expect("receiver");
        let mean = sol.root_coefficients(1, 0).expect("receiver")[0][0];
        (r[0] - l[0]).abs() / mean
    };
    let two = |order| Settings {
        order,
        threshold: 1e-4,
        max_time_level: Some(1),
        ..Settings::default()
    };
    let (haar, m2) = (jump(two(1)), jump(two(2)));
    eprintln!("two intervals: jump at t=1/2 Haar {haar:.4}, M2 {m2:.5}");
    assert!(haar > 0.2, "Haar {haar}");
    assert!(m2 < 0.05 * haar, "Haar {haar} M2 {m2}");
    let same = |order| Settings {
        order,
        threshold: 0.02,
        ..Settings::default()
    };
    let (haar, m2) = (jump(same(1)), jump(same(2)));
    eprintln!("threshold 0.02: jump at t=1/2 Haar {haar:.4}, M2 {m2:.5}");
    assert!(m2 < 0.5 * haar, "Haar {haar} M2 {m2}");
}

#[test]
fn bad_input_gives_typed_errors() {
    use sthr::Error;
    let s = Settings::default();
    let p = Progress::new();
    // Empty scene.
    assert!(matches!(
        solve(&Scene::new(1, 10, 24.0), &s, &p),
        Err(Error::EmptyScene(_))
    ));
    // NaN transform names the object and frame.
    let mut scene = scenes::cornell(4);
    scene.objects[7].world_from_object[2][0][3] = f64::NAN;
    match solve(&scene, &s, &p) {
        Err(e @ Error::NonFinite { .. }) => assert!(
            e.to_string().contains("moving_box") && e.to_string().contains("frame 3"),
            "{e}"
        ),
        other => panic!("{:?}", other.err()),
    }
    // ρ ≥ 1 names the face.
    let mut scene = scenes::closed_box(0.5, 1.0);
    scene.objects[0].reflectance[3] = [1.0, 0.5, 0.5];
    match solve(&scene, &s, &p) {
        Err(e @ Error::InvalidMaterial { face: 3, .. }) => {
            assert!(e.to_string().contains("box"), "{e}")
        }
        other => panic!("{:?}", other.err()),
    }
    // A shown reflectance where the face carries no light of that channel names the face; one
    // per face or none.
    let mut scene = scenes::closed_box(0.5, 1.0);
    scene.objects[0].reflectance[2] = [0.5, 0.0, 0.5];
    scene.objects[0].shown_reflectance = vec![[0.4; 3]; 6];
    match solve(&scene, &s, &p) {
        Err(e @ Error::InvalidMaterial { face: 2, .. }) => {
            assert!(e.to_string().contains("shown reflectance"), "{e}")
        }
        other => panic!("{:?}", other.err()),
    }
    scene.objects[0].shown_reflectance.pop();
    assert!(matches!(
        solve(&scene, &s, &p),
        Err(Error::MismatchedArrays { .. })
    ));
    // A mesh whose only face has zero area: nothing left to solve.
    let mut scene = Scene::new(1, 1, 24.0);
    scene.add_object(
        "flat",
        quad_mesh([[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]]),
        [0.5; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    assert!(matches!(solve(&scene, &s, &p), Err(Error::EmptyScene(_))));
    // Zero-area faces beside good ones are skipped and counted.
    let mut scene = scenes::closed_box(0.5, 1.0);
    scene.objects[0].mesh.positions.push([0.5, 0.5, 0.5]);
    scene.objects[0].mesh.face_sizes.push(3);
    scene.objects[0].mesh.face_indices.extend([8, 8, 8]);
    scene.objects[0].reflectance.push([0.5; 3]);
    scene.objects[0].emission.push([1.0; 3]);
    assert_eq!(solve(&scene, &s, &p).expect("skips").stats.skipped_faces, 1);
    // Mismatched frame counts.
    let mut scene = scenes::cornell(4);
    scene.objects[7].world_from_object.pop();
    assert!(matches!(
        solve(&scene, &s, &p),
        Err(Error::FrameCountMismatch {
            got: 3,
            expected: 4,
            ..
        })
    ));
    // Shear.
    let mut scene = scenes::closed_box(0.5, 1.0);
    scene.objects[0].world_from_object[0][0][1] = 0.3;
    assert!(matches!(
        solve(&scene, &s, &p),
        Err(Error::InvalidTransform { .. })
    ));
    // Settings out of range.
    assert!(matches!(
        solve(
            &scenes::closed_box(0.5, 1.0),
            &Settings {
                order: 4,
                ..s.clone()
            },
            &p
        ),
        Err(Error::InvalidSettings { .. })
    ));
    // Cancel before start.
    let p2 = Progress::new();
    p2.cancel();
    assert!(matches!(
        solve(&scenes::cornell(4), &s, &p2),
        Err(Error::Cancelled)
    ));
}

/// A face whose emission changes over the shot: its own radiance follows the emission track at
/// every frame within the threshold times its peak (the emitter's time refinement criterion;
/// the track is linear between frames, so M2 leaves are exact away from the frame kinks).
#[test]
fn animated_emission_is_followed() {
    let frames = 12;
    let mut scene = Scene::new(1, frames, 24.0);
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
    let track: Vec<f64> = (0..frames)
        .map(|f| {
            if f < 6 {
                1.0 + f as f64
            } else {
                6.0 - 0.5 * (f - 6) as f64
            }
        })
        .collect();
    scene.objects[1].emission_scale = track.clone();
    let settings = Settings::default();
    let sol = run(&scene, &settings);
    let peak = track.iter().copied().fold(0.0, f64::max);
    for (f, want) in track.iter().enumerate() {
        for v in &sol.corner_radiance(1)[f * 12..(f + 1) * 12] {
            assert!(
                (f64::from(*v) - want).abs() <= settings.threshold * peak,
                "frame {f}: {v} vs {want}"
            );
        }
    }
}

/// The experimental clustering keeps the closed-form identities: the uniform closed box and the
/// area-mean identity with motion, at the same tolerances as without it.
#[test]
fn clustering_keeps_closed_form_identities() {
    let settings = Settings {
        clustering: true,
        clustering_min_faces: 0,
        tolerance: 1e-6,
        ..Settings::default()
    };
    let sol = run(&scenes::closed_box(0.5, 1.0), &settings);
    for v in sol.corner_radiance(0) {
        assert!((f64::from(*v) - 2.0).abs() / 2.0 < 1e-3, "{v}");
    }
    let rho = 0.5;
    let scene = scenes::moving_box_room(rho, 12);
    let sol = run(
        &scene,
        &Settings {
            clustering: true,
            clustering_min_faces: 0,
            ..Settings::default()
        },
    );
    for f in 0..scene.frames.count {
        let (b, e) = sol.area_means(f);
        let bound = settings.threshold * rho / (1.0 - rho);
        assert!(
            (b[0] - e[0] / (1.0 - rho)).abs() <= bound,
            "frame {f}: {} vs {}",
            b[0],
            e[0] / (1.0 - rho)
        );
    }
}

/// Lazy clustering against the face-level solver (every pair of faces linked) on SPOTS with
/// 8×8 quads per wall (408 faces): the accepted cluster links each carry at most ε·scale, so the
/// frame's relative L1 difference and the total radiance stay within ε; and clustering needs
/// fewer links. The 2 000-face version (`clustered_matches_unclustered_2k`, 44× faster measured)
/// runs from scripts/long_tests.sh.
#[test]
fn clustered_matches_unclustered() {
    compare_clustering(&scenes::spots_subdivided(4, 8));
}

/// The same on 1 968 faces (spots_2k, 8 frames): ≈ 80 s unclustered, so not in CI.
#[test]
#[ignore = "long: run by scripts/long_tests.sh"]
fn clustered_matches_unclustered_2k() {
    compare_clustering(&scenes::spots_subdivided(8, 18));
}

/// The same with moving geometry: a 0.5 m box crossing the SPOTS room (6×6 quads per wall)
/// over 16 frames. Its cluster's box swept over the whole clip spans the room, so cluster links
/// to it are split in time (half-interval clusters bounded by their own swept boxes, seed §3.3)
/// before they are split in space; the result still agrees with the face-level solve within ε.
#[test]
fn clustered_matches_unclustered_with_motion() {
    let frames = 16;
    let mut scene = scenes::spots_subdivided(frames, 6);
    let path: Vec<Matrix4> = (0..frames)
        .map(|f| translation(1.0 + 5.5 * f as f64 / (frames - 1) as f64, 3.4, 0.0))
        .collect();
    scene.add_object(
        "mover",
        box_mesh([0.0; 3], [0.5; 3], false),
        [0.6; 3],
        [0.0; 3],
        path,
    );
    let clustered = compare_clustering(&scene);
    assert!(
        clustered.stats().cluster_time_splits > 0,
        "no cluster link was split in time"
    );
}

fn compare_clustering(scene: &sthr::Scene) -> Solution {
    let on = Settings {
        clustering_min_faces: 0,
        ..Settings::default()
    };
    let off = Settings {
        clustering: false,
        ..Settings::default()
    };
    let (a, b) = (run(scene, &off), run(scene, &on));
    let eps = on.threshold;
    let (mut total_a, mut total_b) = (0.0, 0.0);
    for f in 0..scene.frames.count {
        let (mut diff, mut norm) = (0.0, 0.0);
        for o in 0..a.object_count() {
            let n = a.corner_count(o) * 3;
            let ra = &a.corner_radiance(o)[f * n..(f + 1) * n];
            let rb = &b.corner_radiance(o)[f * n..(f + 1) * n];
            for (x, y) in ra.iter().zip(rb) {
                diff += (f64::from(*x) - f64::from(*y)).abs();
                norm += f64::from(*x).abs();
                total_a += f64::from(*x);
                total_b += f64::from(*y);
            }
        }
        assert!(
            diff / norm < eps,
            "frame {f}: relative L1 {} ≥ ε {eps}",
            diff / norm
        );
    }
    let ratio = total_b / total_a;
    eprintln!(
        "clustered/unclustered radiance {ratio:.4}, links {} vs {}, cluster time splits {}",
        b.stats().links,
        a.stats().links,
        b.stats().cluster_time_splits
    );
    assert!((ratio - 1.0).abs() < eps, "total radiance ratio {ratio}");
    assert!(b.stats().links < a.stats().links);
    b
}

/// An object that blocks no light (`Object::occludes = false`, the add-on's emitter for a
/// Blender area light): a plane (ρ = 0.5) under a sun of irradiance π through such a quad
/// gets ρ·E/π = 0.5 at every corner, as without the quad, and 0 when the quad occludes; the
/// scene file writes the flag only when it is off.
#[test]
fn an_object_that_does_not_occlude_lets_light_pass() {
    use sthr::scene::Light;
    let plane = |occludes: bool| {
        let mut scene = Scene::new(1, 1, 24.0);
        scene.add_object(
            "plane",
            unit_square(0.0, true),
            [0.5; 3],
            [0.0; 3],
            vec![IDENTITY],
        );
        scene.add_object(
            "light",
            quad_mesh([
                [-1.0, -1.0, 1.0],
                [2.0, -1.0, 1.0],
                [2.0, 2.0, 1.0],
                [-1.0, 2.0, 1.0],
            ]),
            [0.0; 3],
            [0.0; 3],
            vec![IDENTITY],
        );
        scene.objects[1].occludes = occludes;
        scene.add_light(Light::sun("sun", [0.0, 0.0, -1.0], std::f64::consts::PI));
        scene
    };
    for (occludes, want) in [(false, 0.5), (true, 0.0)] {
        let scene = plane(occludes);
        let json = scene.to_json();
        assert_eq!(json.contains("\"occludes\""), !occludes, "{json}");
        assert_eq!(Scene::from_json(&json).expect("reads back"), scene);
        let sol = run(&scene, &Settings::default());
        for v in sol.corner_radiance(0) {
            assert!(
                (f64::from(*v) - want).abs() < 1e-9,
                "occludes {occludes}: {v}"
            );
        }
    }
}
