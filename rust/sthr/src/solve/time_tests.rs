//! Tests of the solver's state at the end of a solve whose light changes over the clip
//! (notes/time-resolution.md): the receivers' temporal budget, the light links' temporal bias
//! ([`Solver::light_bias_in_time`]) and the order of space and time splits
//! ([`Hierarchy::space_over_time`]).

use super::*;

/// [`crate::scenes::cornell_unlit`] over 12 frames with `lamp` added, solved with order L at
/// the default threshold and the Preview area floor, then handed to `check`.
fn solved(order: usize, lamp: impl FnOnce(&mut Scene, usize), check: impl FnOnce(&Solver)) {
    let frames = 12;
    let mut scene = crate::scenes::cornell_unlit(frames);
    lamp(&mut scene, frames);
    let settings = Settings {
        order,
        min_area_fraction: 1e-3,
        ..Settings::default()
    };
    let progress = Progress::new();
    let report = scene.validate().expect("valid scene");
    let clock = space_time_clock(&scene, &settings);
    let mut s = Solver::new(
        &scene,
        &settings,
        clock,
        order,
        &progress,
        &report.skipped_faces,
    );
    s.run((0, 1)).expect("solve");
    assert!(s.time_detail(), "the light changes: time detail is on");
    check(&s);
}

/// 1 → 9 along a smoothstep over `frames` frames, times `k`.
fn smoothstep(frames: usize, k: f64) -> Vec<f64> {
    (0..frames)
        .map(|f| {
            let u = f as f64 / (frames - 1) as f64;
            k * (1.0 + 8.0 * u * u * (3.0 - 2.0 * u))
        })
        .collect()
}

/// A light `kind` at `position` whose strength follows a smoothstep (times `k`).
fn lamp(
    kind: crate::scene::LightKind,
    position: [f64; 3],
    direction: [f64; 3],
    k: f64,
) -> impl FnOnce(&mut Scene, usize) {
    move |scene, frames| {
        scene.add_light(crate::scene::Light {
            name: "lamp".into(),
            radius: 0.0,
            kind,
            position: vec![position],
            direction: vec![direction],
            color: vec![[1.0; 3]],
            intensity: smoothstep(frames, k),
        });
    }
}

/// The temporal budget holds when the solve ends, not only when it was last checked: a
/// Cornell box lit through its open front by a sun whose strength follows a smoothstep
/// (every wall lit by what the floor reflects), M2 and M3 at the default threshold. After
/// the last push-pull, no time leaf of a receiver that could still be halved misses its
/// budget |e_n(τ)| ≤ δ·max(R_n(τ), ε(τ)) (`refine_receiver_time`).
#[test]
fn the_temporal_budget_holds_at_the_end_of_a_solve() {
    for order in [2, 3] {
        let sun = lamp(
            crate::scene::LightKind::Sun,
            [0.5, 0.5, 0.6],
            [0.2, 0.6, -0.8],
            0.5,
        );
        solved(order, sun, |s| {
            let receivers = s.budget_receivers();
            assert!(
                !receivers.is_empty(),
                "L={order}: no receiver with time detail"
            );
            let leaves: usize = receivers
                .iter()
                .map(|(k, _)| crate::time_detail::time_leaves(&s.h, *k).len())
                .sum();
            assert!(
                leaves > receivers.len(),
                "L={order}: no receiver split in time"
            );
            let over = s.over_budget(&receivers);
            assert!(
                over.is_empty(),
                "L={order}: {} of {leaves} time leaves over their temporal budget",
                over.len()
            );
        });
    }
}

/// A point light 0.1 m under the ceiling whose strength follows a smoothstep 1 → 9: when the
/// solve ends, no light link whose receiver could still be halved in time is over its
/// temporal budget (with the budget off, the first frame, at a fifth of the mean power, came
/// out 7–14 % dark on every surface of `examples/time_ramps.rs`'s spot case).
#[test]
fn light_links_hold_their_temporal_bias() {
    let point = lamp(
        crate::scene::LightKind::Point,
        [0.5, 0.5, 0.9],
        [0.0, 0.0, -1.0],
        0.3,
    );
    solved(2, point, |s| {
        let mut checked = 0;
        let mut over = 0;
        for l in &s.links {
            if !matches!(l.source, Source::Light(_)) {
                continue;
            }
            if l.n_times > 1 && s.tr.can_split_time(s.h.get(l.receiver).interval) {
                checked += 1;
                if s.light_bias_in_time(l) > 1.0 {
                    over += 1;
                }
            }
        }
        assert!(checked > 0, "no light link varies in time");
        assert_eq!(
            over, 0,
            "{over} of {checked} light links over their temporal budget"
        );
    });
}

/// An emissive quad under the ceiling switched on at mid-clip: the floor under it is halved in
/// time around the switch before it is split in space, and links from it are refined in space
/// by putting the space split above the time split; the trees stay trees. (Without
/// [`Hierarchy::space_over_time`] such links stayed at the whole floor: the ceiling read it
/// as its mean, 17–20 % dark, `examples/time_ramps.rs -- step 2 0.05 emitter`.)
#[test]
fn emitters_split_in_time_first_are_refined_in_space() {
    let switched_on = |scene: &mut Scene, frames: usize| {
        let scale = (0..frames)
            .map(|f| if 2 * f >= frames { 9.0 } else { 1.0 })
            .collect();
        crate::scenes::add_ceiling_lamp(scene, scale);
    };
    solved(2, switched_on, |s| {
        assert!(
            s.stats.space_over_time > 0,
            "no space split put above a time split"
        );
        // Every element the trees reach has the parent that reaches it.
        for id in s.h.post_order() {
            let kids: Vec<ElemId> = match s.h.get(id).children {
                Children::Space(ids) => ids.to_vec(),
                Children::Time(ids) => ids.to_vec(),
                Children::None => Vec::new(),
            };
            for c in kids {
                assert_eq!(s.h.get(c).parent, id);
            }
        }
    });
}
