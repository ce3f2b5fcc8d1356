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

/// An emissive quad under the ceiling ([`crate::scenes::add_ceiling_lamp`]) whose
/// `emission_scale` is `first` over the first half of the clip and `then` over the second.
fn switched_lamp(first: f64, then: f64) -> impl FnOnce(&mut Scene, usize) {
    move |scene, frames| {
        let scale = (0..frames)
            .map(|f| if 2 * f >= frames { then } else { first })
            .collect();
        crate::scenes::add_ceiling_lamp(scene, scale);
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
    solved(2, switched_lamp(1.0, 9.0), |s| {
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

/// The emitter-spread biases a face's light carries, summed over every level of its time tree,
/// stay within the threshold (`Solver::verdict`): a receiver split in time keeps its links over
/// its whole interval while its time children gather over theirs, so a leaf is lit by links at
/// itself and at its time ancestors. Each link's spread bias ρ·ḡ·ΔB̄ (`Solver::spread_bias`)
/// is charged 1/share times, its share of what the receiver gathers in all; kept, it is at
/// most share · ε(T_k), ε(T_k) the threshold at the receiver's mean brightness. Summed over the
/// links that reach a leaf, Σ_l ρ·ḡ_l·ΔB̄_l / ε(T_{k_l}) ≤ Σ_l share_l = 1, with the shares and
/// spreads of the last refinement pass; the radiance moves on by less than half the threshold
/// after it (else it is refined again), hence the allowance 1 + threshold. With each link's
/// share taken of the links at its own element only, the worst leaf of this scene carried 1.09
/// budgets (and every surface of `examples/time_ramps.rs -- off 2 0.05 emitter` was 2–4 %
/// dark over the bright half, against 1 % frame by frame); now 0.34.
#[test]
fn spread_biases_over_a_time_tree_stay_within_the_threshold() {
    solved(2, switched_lamp(9.0, 1.0), |s| {
        // Per receiver element: Σ over its element links of spread / ε(T_k).
        let mut used = vec![0.0f64; s.h.elements.len()];
        for l in &s.links {
            let Source::Element(e) = l.source else {
                continue;
            };
            if is_cluster(e) || is_cluster(l.receiver) {
                continue;
            }
            let iv = s.h.get(l.receiver).interval;
            let eps_k = s.eps * s.brightness_mean(&s.tr.clock.control_times(iv));
            used[l.receiver as usize] += s.spread_bias(l, e) / eps_k;
        }
        // Per leaf: what its element and its ancestors used.
        let mut worst: f64 = 0.0;
        let mut levels_seen = false;
        for id in s.h.post_order() {
            if s.h.get(id).children != Children::None {
                continue;
            }
            let (mut sum, mut a, mut levels) = (0.0, id, 0);
            loop {
                if used[a as usize] > 0.0 {
                    sum += used[a as usize];
                    levels += 1;
                }
                let p = s.h.get(a).parent;
                // A root's parent is u32::MAX, past DETACHED.
                if p >= crate::hierarchy::DETACHED {
                    break;
                }
                a = p;
            }
            levels_seen |= levels > 1;
            worst = worst.max(sum);
        }
        eprintln!("worst leaf: {worst:.2} budgets");
        assert!(
            levels_seen,
            "no leaf lit by links at two levels of its tree"
        );
        let allowed = 1.0 + s.settings.threshold;
        assert!(
            worst <= allowed,
            "a leaf carries {worst:.2} spread budgets (allowed {allowed:.2})"
        );
    });
}
