//! Clustering with error control (seed §3.3–3.5, notes/cluster-error.md): a clustered solve
//! must converge to the unclustered one as ε shrinks, including where an emissive face sits
//! close to a surface and a cluster link's approximation is far off what its size suggests.

use sthr::scene::IDENTITY;
use sthr::scenes::{
    corner_factor, grid_mesh, lamp_room, lamp_room_centre_radiance, LAMP_HEIGHT, LAMP_RADIANCE,
    LAMP_SIDE, ROOM_SIZE,
};
use sthr::{solve, Progress, Settings, Solution};

/// Radiance of the lamp room's floor (object 0) straight under the light's centre, as the solve
/// outputs it there (final gather where the links were kept, else the leaf value).
fn floor_centre(sol: &Solution) -> f64 {
    let [w, d, _] = ROOM_SIZE;
    let (nw, nd) = (21usize, 15usize);
    let (i, j) = (
        (0.5 * w / (w / nw as f64)) as usize,
        (0.5 * d / (d / nd as f64)) as usize,
    );
    let face = j * nw + i;
    sol.output_at(0, face, [0.5, 0.5], 0)[0]
}

/// Deliver 1 of the clustering issue: with only the area light on and every wall black but a
/// ρ = 0.5 floor, the floor straight under the light carries direct light only, ρ·Lₑ·F with F
/// the point-to-square form factor. With clustering on, at the default threshold, it must be
/// within 1 % of that closed form (the leaf under the centre is 0.19 × 0.2 m; over it the
/// closed form falls by 0.2 %, inside the 1 %).
#[test]
fn area_light_under_a_ceiling_is_right_with_clustering() {
    let scene = lamp_room(1);
    let exact = lamp_room_centre_radiance();
    let settings = Settings::default();
    assert!(scene.face_count() > settings.clustering_min_faces);
    let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
    let got = floor_centre(&sol);
    assert!(
        (got / exact - 1.0).abs() < 0.01,
        "clustered: {got} against the closed form {exact} ({:+.2} %)",
        100.0 * (got / exact - 1.0)
    );
}

/// A rug on the lamp room's floor: 1.2 × 0.9 m, ρ = 0.5, 5 mm above the floor, cut into 12 × 12
/// cells, centred under the light. The floor faces under it are in full shadow and get no light
/// at all (black walls and ceiling; the rug's back neither emits nor reflects); the rug's centre
/// gets the light's direct light only, ρ·Lₑ·4·F_corner(a/2, a/2, h − 5 mm). A cluster receiver
/// that held the rug and the floor under it handed its members shares of its light by their
/// unoccluded irradiance, so the shadowed floor took a part of the rug's light (on SHELF the
/// rug came out 0.81 of the unclustered solve): shares follow each member's own visibility.
/// Clustered, at ε = 0.1 (SHELF's threshold; with shares by unoccluded irradiance the floor
/// faces under the rug got 0.321, as much as the rug): the rug's centre within 1 % of the
/// closed form (the area light test's tolerance), and no floor face under the rug above 1 % of
/// it.
#[test]
fn members_in_shadow_do_not_take_the_light_of_lit_members() {
    let mut scene = lamp_room(1);
    let [w, d, _] = ROOM_SIZE;
    let (cx, cy, z) = (0.5 * w, 0.5 * d, 0.005);
    let (hx, hy) = (0.6, 0.45);
    let rug = [
        [cx - hx, cy - hy, z],
        [cx + hx, cy - hy, z],
        [cx + hx, cy + hy, z],
        [cx - hx, cy + hy, z],
    ];
    scene.add_object(
        "rug",
        grid_mesh(rug, 12),
        [0.5; 3],
        [0.0; 3],
        vec![IDENTITY],
    );
    let rug_index = scene.objects.len() - 1;
    let settings = Settings {
        threshold: 0.1,
        ..Settings::default()
    };
    assert!(scene.face_count() > settings.clustering_min_faces);
    let sol = solve(&scene, &settings, &Progress::new()).expect("solve");
    let a = 0.5 * LAMP_SIDE;
    let exact = 0.5 * LAMP_RADIANCE * 4.0 * corner_factor(a, a, LAMP_HEIGHT - z);
    // The rug's four centre cells meet at its centre.
    let centre = sol.radiance_at(rug_index, 5 * 12 + 5, [0.95, 0.95], 0)[0];
    // Floor faces (21 × 15 cells of the room's floor, object 0) whose cell lies under the rug.
    let (nw, nd) = (21usize, 15usize);
    let (cw, cd) = (w / nw as f64, d / nd as f64);
    let mut under = Vec::new();
    for j in 0..nd {
        for i in 0..nw {
            let (x0, y0) = (i as f64 * cw, j as f64 * cd);
            if x0 >= cx - hx && x0 + cw <= cx + hx && y0 >= cy - hy && y0 + cd <= cy + hy {
                under.push(sol.radiance_at(0, j * nw + i, [0.5, 0.5], 0)[0]);
            }
        }
    }
    let brightest = under.iter().copied().fold(0.0, f64::max);
    println!(
        "rug centre {centre:.4} against {exact:.4} ({:+.2} %); {} floor faces under it, the \
         brightest {brightest:.5}",
        100.0 * (centre / exact - 1.0),
        under.len()
    );
    assert!(!under.is_empty());
    assert!(
        (centre / exact - 1.0).abs() < 0.01,
        "rug centre {centre} against the closed form {exact}"
    );
    assert!(
        brightest <= 0.01 * exact,
        "a floor face under the rug gets {brightest} (the rug {centre})"
    );
}

/// Largest |clustered − unclustered| over every corner and frame of the objects that do not
/// emit, in units of the unclustered solve's ε·scale, and the relative L1 difference.
fn compare(a: &Solution, b: &Solution, scene: &sthr::Scene, eps: f64) -> (f64, f64) {
    let tol = eps * b.stats.radiance_scale;
    let (mut worst, mut l1, mut norm) = (0.0f64, 0.0f64, 0.0f64);
    for (i, o) in scene.objects.iter().enumerate() {
        if o.emission.iter().any(|e| *e != [0.0; 3]) {
            continue;
        }
        for (x, y) in a.corner_radiance(i).iter().zip(b.corner_radiance(i)) {
            let d = (f64::from(*x) - f64::from(*y)).abs();
            worst = worst.max(d / tol);
            l1 += d;
            norm += f64::from(*y).abs();
        }
    }
    (worst, l1 / norm.max(1e-300))
}

/// Largest |clustered − unclustered| of an object's area mean (time mean over the frames), in
/// units of ε·scale, over the objects that do not emit.
fn object_means_apart(a: &Solution, b: &Solution, scene: &sthr::Scene, eps: f64) -> f64 {
    let tol = eps * b.stats.radiance_scale;
    let frames = b.frames().count;
    let mut worst: f64 = 0.0;
    for f in 0..frames {
        let (ma, mb) = (a.object_means(f), b.object_means(f));
        for (i, o) in scene.objects.iter().enumerate() {
            if o.emission.iter().any(|e| *e != [0.0; 3]) {
                continue;
            }
            for ch in 0..3 {
                worst = worst.max((ma[i][ch] - mb[i][ch]).abs() / tol);
            }
        }
    }
    worst
}

fn run(scene: &sthr::Scene, eps: f64, clustering: bool) -> Solution {
    let settings = Settings {
        threshold: eps,
        clustering,
        clustering_min_faces: 0,
        ..Settings::default()
    };
    solve(scene, &settings, &Progress::new()).expect("solve")
}

/// Deliver 3 of the clustering issue: clustered and unclustered solves agree within the
/// threshold's error at every corner and frame (each is within ε·scale of the converged
/// solution where its oracle holds, so they are within 2ε·scale of each other), and the
/// clustered one comes closer as ε shrinks: the relative L1 difference over every corner and
/// frame at ε = 0.025 below the one at ε = 0.1, as for the lit room. (The largest difference
/// does not fall on SPOTS: about 0.04 in absolute terms at both thresholds, on the floor at
/// ε = 0.1 and on a moving box at ε = 0.025, while the L1 difference falls from 1.8 % to
/// 1.2 %.) Cornell (clustering forced on its 18
/// faces), SPOTS with its walls cut 8 × 8 (408 faces, 8 frames) and the lamp room.
#[test]
fn clustered_agrees_with_unclustered_and_converges() {
    let scenes = [
        ("cornell", sthr::scenes::cornell(4)),
        ("spots_fine", sthr::scenes::spots_subdivided(8, 8)),
        ("lamp_room", lamp_room(1)),
    ];
    for (name, scene) in scenes {
        let mut apart = Vec::new();
        for eps in [0.1, 0.05, 0.025] {
            let (c, u) = (run(&scene, eps, true), run(&scene, eps, false));
            let (worst, l1) = compare(&c, &u, &scene, eps);
            println!(
                "{name} ε = {eps}: worst {worst:.2} ε·scale, relative L1 {:.2} %, links {} / {}",
                100.0 * l1,
                c.stats.links,
                u.stats.links
            );
            assert!(
                worst <= 2.0,
                "{name} at ε = {eps}: clustered and unclustered {worst:.2} ε·scale apart"
            );
            apart.push(l1);
        }
        assert!(
            apart[2] < apart[0],
            "{name}: the clustered solve did not come closer as ε shrank (relative L1 {apart:?})"
        );
    }
}

/// The lit room (coarse: 0.5 m cells, 321 faces, 4 frames): every object's mean within ε·scale
/// of the unclustered solve at each threshold, and the relative L1 difference over the corners
/// falling as ε shrinks. (Corner by corner the two differ most where the pillar meets the
/// ceiling: a cluster link hands a face one value over its whole area, lit and covered parts
/// alike — the contact-edge leak, larger with clustering; up to 6 ε·scale at one ceiling
/// corner.)
#[test]
fn lit_room_clustered_agrees_with_unclustered() {
    let scene = sthr::scenes::lit_room(4, 0.5);
    let mut l1s = Vec::new();
    for eps in [0.1, 0.05, 0.025] {
        let (c, u) = (run(&scene, eps, true), run(&scene, eps, false));
        let means = object_means_apart(&c, &u, &scene, eps);
        let (_, l1) = compare(&c, &u, &scene, eps);
        println!(
            "lit room ε = {eps}: object means {means:.2} ε·scale apart, relative L1 {:.2} %",
            100.0 * l1
        );
        assert!(
            means <= 1.0,
            "ε = {eps}: object means {means:.2} ε·scale apart"
        );
        l1s.push(l1);
    }
    assert!(l1s[2] < l1s[0], "relative L1 did not fall: {l1s:?}");
}

/// SHELF at its lowest detail (2 476 faces, 2 frames, the bookshelf still standing), ε = 0.1:
/// every object's mean within ε·scale of the unclustered solve, as for the lit room. Long (the
/// unclustered solve: 5.3 M links, about 2 GB and several minutes): run by
/// scripts/long_tests.sh. With shares by unoccluded irradiance the rug was 1.7 ε·scale dark
/// (0.81 of the unclustered mean): the floor faces under it took its light.
#[test]
#[ignore = "long: run by scripts/long_tests.sh"]
fn shelf_clustered_agrees_with_unclustered() {
    let scene = sthr::scenes::shelf_with(1, 2);
    let eps = 0.1;
    let (c, u) = (run(&scene, eps, true), run(&scene, eps, false));
    let means = object_means_apart(&c, &u, &scene, eps);
    let (worst, l1) = compare(&c, &u, &scene, eps);
    println!(
        "shelf ε = {eps}: object means {means:.2} ε·scale apart, worst corner {worst:.2}, \
         relative L1 {:.2} %, links {} / {}",
        100.0 * l1,
        c.stats.links,
        u.stats.links
    );
    assert!(means <= 1.0, "object means {means:.2} ε·scale apart");
}

/// The final gather reads every link at the output point, cluster links included: a cluster
/// link hands each member face one share of its value (seed §3.5), and at a point the gather
/// replaces that share by what the emitter's members send there, Σ_j B_j F(x → P_j) V. The
/// clustered and unclustered gathers then read the same point transfers from emitters each
/// solved within ε·scale, so at every corner and frame they are within ρ_max·2ε·scale ≤ 2ε·scale
/// of each other (ΣF ≤ 1 over what a point sees), also at the contact edges where the leaf
/// values are 6 ε·scale apart (`lit_room_clustered_agrees_with_unclustered`); and the relative
/// L1 difference is below the leaf values'.
#[test]
fn final_gather_reads_cluster_links_at_points() {
    let scene = sthr::scenes::lit_room(4, 0.5);
    let eps = 0.05;
    let with = |clustering: bool, final_gather: bool| {
        let settings = Settings {
            threshold: eps,
            clustering,
            clustering_min_faces: 0,
            final_gather,
            ..Settings::default()
        };
        solve(&scene, &settings, &Progress::new()).expect("solve")
    };
    let (c, u) = (with(true, true), with(false, true));
    let (worst, l1) = compare(&c, &u, &scene, eps);
    let (c0, u0) = (with(true, false), with(false, false));
    let (worst0, l1_0) = compare(&c0, &u0, &scene, eps);
    println!(
        "gathered: worst {worst:.2} ε·scale, relative L1 {:.2} %; leaf values: worst {worst0:.2}, \
         relative L1 {:.2} %",
        100.0 * l1,
        100.0 * l1_0
    );
    assert!(worst <= 2.0, "gathered {worst:.2} ε·scale apart");
    assert!(
        l1 < l1_0,
        "gathered L1 {l1} not below the leaf values' {l1_0}"
    );
}

/// One frame of a clip as a scene of its own: every track read at frame index `k` (the pose a
/// one-frame bake of that frame exports).
fn frame_of(scene: &sthr::Scene, k: usize) -> sthr::Scene {
    use sthr::scene::track;
    fn at<T: Copy>(v: &mut Vec<T>, k: usize) {
        if let Some(x) = track(v, k) {
            *v = vec![x];
        }
    }
    let mut s = scene.clone();
    s.frames.start = scene.frames.number(k);
    s.frames.count = 1;
    for o in &mut s.objects {
        at(&mut o.world_from_object, k);
        at(&mut o.emission_scale, k);
    }
    for l in &mut s.lights {
        at(&mut l.position, k);
        at(&mut l.direction, k);
        at(&mut l.color, k);
        at(&mut l.intensity, k);
    }
    s
}

/// A cluster link's bias (the mean of its errors at the control points, one sign over all it
/// lights) adds up with the biases of the other links of its receiver and of the links to the
/// clusters above it, so it is held to ε/5 (`CLUSTER_BIAS_WEIGHT`) while the spread about it is
/// held to ε. The lit room (1 700 faces, clustered as by default) solved at its middle frame
/// alone: every object's mean within ε·scale/5 of the clustered solve at ε/4, which is within
/// 0.15 ε·scale of the unclustered solve on the Blender twin of this room. Charging the bias once
/// (as the spread), a one-frame bake of the room was 3–12 % dark on every surface (the floor
/// 0.55 ε·scale below the ε/4 solve on the Blender twin, 0.59 below the unclustered one), while
/// a bake of the whole clip was right at that frame: there the links' control errors vary in
/// time and refined the same links.
#[test]
fn a_one_frame_solve_is_not_biased_by_its_cluster_links() {
    let scene = frame_of(&sthr::scenes::lit_room(24, 0.2), 11);
    let eps = Settings::default().threshold;
    let at = |threshold: f64| {
        let settings = Settings {
            threshold,
            ..Settings::default()
        };
        solve(&scene, &settings, &Progress::new()).expect("solve")
    };
    let (coarse, fine) = (at(eps), at(eps / 4.0));
    let tol = eps * fine.stats.radiance_scale;
    let (mc, mf) = (coarse.object_means(0), fine.object_means(0));
    let mut worst: (f64, &str) = (0.0, "");
    for (i, o) in scene.objects.iter().enumerate() {
        for ch in 0..3 {
            let d = (mc[i][ch] - mf[i][ch]).abs() / tol;
            if d > worst.0 {
                worst = (d, &o.name);
            }
        }
    }
    println!(
        "lit room, frame 12 alone: object means at most {:.3} ε·scale from ε/4 ({}), links {} / {}",
        worst.0, worst.1, coarse.stats.links, fine.stats.links
    );
    assert!(
        worst.0 <= 0.2,
        "'{}' is {:.3} ε·scale from its mean at ε/4",
        worst.1,
        worst.0
    );
}
