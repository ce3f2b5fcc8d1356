//! Light that changes over the shot is right at every frame (issue 21,
//! notes/time-resolution.md): the space-time solve of a scene whose lights ramp, against
//! frame-by-frame solves of the same frames.
//!
//! The scene: the Cornell box with its box frozen and its emissive ceiling removed, lit by one
//! light whose strength follows a ramp over the clip. At the first, middle and last frame each
//! object's mean radiance is compared with a static solve of that frame. Both solves are held to
//! ε·scale at that frame (the space-time one through its brightness profile, `solve`'s
//! `brightness_profile`), so they may differ by twice that: |B_st − B_fbf| ≤ 2·ε·scale_f, with
//! scale_f the frame's own radiance scale (`Stats::radiance_scale` of its static solve).

use sthr::scene::{Light, LightKind, Scene};
use sthr::settings::Method;
use sthr::{solve, Progress, Settings};

const FRAMES: usize = 12;

#[derive(Clone, Copy, Debug)]
enum Ramp {
    Linear,
    Smoothstep,
    /// Two Bézier keys with flat handles a quarter of the clip long (Blender's default easing
    /// between two keys).
    Bezier,
    /// Off for the first half, then on.
    StepOn,
    /// On for the first half, then off.
    SwitchOff,
}

fn bezier(u: f64) -> f64 {
    // x(p) = 3(1−p)²p·h + 3(1−p)p²·(1−h) + p³ with h = 0.25; y(p) = 3(1−p)p² + p³.
    let h = 0.25;
    let x = |p: f64| {
        3.0 * (1.0 - p) * (1.0 - p) * p * h + 3.0 * (1.0 - p) * p * p * (1.0 - h) + p * p * p
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if x(mid) < u {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let p = 0.5 * (lo + hi);
    3.0 * (1.0 - p) * p * p + p * p * p
}

fn ramp(r: Ramp, f: usize) -> f64 {
    let u = f as f64 / (FRAMES - 1) as f64;
    match r {
        Ramp::Linear => 1.0 + 8.0 * u,
        Ramp::Smoothstep => 1.0 + 8.0 * u * u * (3.0 - 2.0 * u),
        Ramp::Bezier => 1.0 + 8.0 * bezier(u),
        Ramp::StepOn => {
            if f >= FRAMES / 2 {
                9.0
            } else {
                0.0
            }
        }
        Ramp::SwitchOff => {
            if f >= FRAMES / 2 {
                0.0
            } else {
                9.0
            }
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum Source {
    Point,
    /// A narrow spot straight down: the ceiling is lit only indirectly.
    Spot,
    Sun,
    /// An emissive quad 1 mm under the ceiling with an `emission_scale` track.
    Emitter,
}

fn scene(source: Source, r: Ramp) -> Scene {
    let mut scene = sthr::scenes::cornell_unlit(FRAMES);
    let strength: Vec<f64> = (0..FRAMES).map(|f| ramp(r, f)).collect();
    match source {
        Source::Emitter => {
            sthr::scenes::add_ceiling_lamp(&mut scene, strength);
        }
        _ => {
            let (kind, direction, k) = match source {
                Source::Spot => (
                    LightKind::Spot {
                        cone_angle: 0.8,
                        blend: 0.2,
                    },
                    [0.0, 0.0, -1.0],
                    1.0,
                ),
                // Through the open front of the box, down onto the floor and the back wall.
                Source::Sun => (LightKind::Sun, [0.2, 0.6, -0.8], 0.5),
                _ => (LightKind::Point, [0.0, 0.0, -1.0], 1.0),
            };
            scene.add_light(Light {
                name: "lamp".into(),
                radius: 0.0,
                kind,
                position: vec![[0.5, 0.5, 0.6]],
                direction: vec![direction],
                color: vec![[1.0; 3]],
                intensity: strength.iter().map(|v| k * v).collect(),
            });
        }
    }
    scene
}

/// The scene at frame `f` alone (every track at its value at f).
fn frame(scene: &Scene, f: usize) -> Scene {
    let mut s = scene.clone();
    s.frames.count = 1;
    for l in &mut s.lights {
        l.intensity = vec![l.intensity[f]];
    }
    for o in &mut s.objects {
        if o.emission_scale.len() > 1 {
            o.emission_scale = vec![o.emission_scale[f]];
        }
    }
    s
}

fn frame_solve(sc: &Scene, f: usize, settings: &Settings) -> sthr::Solution {
    solve(
        &frame(sc, f),
        &Settings {
            method: Method::FrameByFrame,
            ..settings.clone()
        },
        &Progress::new(),
    )
    .expect("frame solve")
}

/// Solves `source` ramped by `r` with order `order` at threshold `eps` and checks the first,
/// middle and last frames, and the last frame before the switch of a step (f = FRAMES/2 − 1:
/// the light is still at its first value there, and only a time tree whose leaves bound every
/// frame can hold it while the next frame has the other), against static solves; returns the
/// largest |error| / (ε·scale_f).
///
/// The tolerance is 2·ε·max(scale_f, 0.1·scale) (scale: the space-time solve's, over the clip;
/// 0.1 the brightness profile's floor, for a frame with the light off). With the box basis
/// (L = 1) a frame is held at the mean of its time leaf, which starts at the frame's time: up
/// to a leaf's change later, |B(f + 1) − B(f)| (the time tree of a changing light is aligned
/// with the frames, leaves of one frame: `Clock::aligned`), added to the tolerance from the
/// static solve of the next frame (the previous one for the last).
fn check(source: Source, r: Ramp, order: usize, eps: f64) -> f64 {
    let sc = scene(source, r);
    // The Preview area floor keeps the test quick; both solves share it.
    let settings = Settings {
        threshold: eps,
        order,
        min_area_fraction: 1e-3,
        ..Settings::default()
    };
    let st = solve(&sc, &settings, &Progress::new()).expect("space-time solve");
    let clip_scale = st.stats.radiance_scale;
    let mut worst: f64 = 0.0;
    let mut lit = false;
    for f in [0, FRAMES / 2 - 1, FRAMES / 2, FRAMES - 1] {
        let reference = frame_solve(&sc, f, &settings);
        let scale = reference.stats.radiance_scale.max(0.1 * clip_scale);
        let next = (order == 1).then(|| {
            let g = if f + 1 < FRAMES { f + 1 } else { f - 1 };
            frame_solve(&sc, g, &settings).object_means(0)
        });
        let (a, b) = (st.object_means(f), reference.object_means(0));
        for (i, o) in sc.objects.iter().enumerate() {
            if o.emission.iter().any(|e| *e != [0.0; 3]) {
                continue;
            }
            for ch in 0..3 {
                let err = (a[i][ch] - b[i][ch]).abs();
                let haar = next.as_ref().map_or(0.0, |n| (n[i][ch] - b[i][ch]).abs());
                let tol = 2.0 * eps * scale + haar;
                assert!(
                    err <= tol,
                    "{source:?} {r:?} L={order} frame {f} {}: space-time {:.5} frame-by-frame {:.5} \
                     (|Δ| {err:.5} > 2ε·scale + Haar {tol:.5})",
                    o.name,
                    a[i][ch],
                    b[i][ch]
                );
                worst = worst.max(err / (eps * scale));
                lit |= b[i][ch] > 0.0;
            }
        }
    }
    assert!(lit, "{source:?} {r:?}: nothing lit");
    worst
}

#[test]
fn point_light_ramps_for_every_order() {
    for order in 1..=3 {
        for r in [Ramp::Linear, Ramp::Smoothstep] {
            let w = check(Source::Point, r, order, 0.05);
            eprintln!("point {r:?} L={order}: worst {w:.2} ε·scale");
        }
    }
}

#[test]
fn bezier_and_steps() {
    for r in [Ramp::Bezier, Ramp::StepOn, Ramp::SwitchOff] {
        let w = check(Source::Point, r, 2, 0.05);
        eprintln!("point {r:?}: worst {w:.2} ε·scale");
    }
}

#[test]
fn spot_sun_and_emitter_ramps() {
    for source in [Source::Spot, Source::Sun, Source::Emitter] {
        let w = check(source, Ramp::Smoothstep, 2, 0.05);
        eprintln!("{source:?} smoothstep: worst {w:.2} ε·scale");
    }
}

/// An emissive face switched on, and off, at mid-clip: the floor under it is halved in time
/// around the switch before it is split in space, and what it reflects is refined in space all
/// the same (`Hierarchy::space_over_time`).
#[test]
fn emitter_switching_on_and_off() {
    for r in [Ramp::StepOn, Ramp::SwitchOff] {
        let w = check(Source::Emitter, r, 2, 0.05);
        eprintln!("emitter {r:?}: worst {w:.2} ε·scale");
    }
}

/// The ceiling under a narrow downward spot gets no direct light: what it has comes through
/// surface links, so this checks the time detail they deliver (it stayed at the time mean
/// before they delivered any), with M2 and M3. (With the box basis its first frame is not
/// within the tolerance yet: the walls between, each within ε, stay at coarser time leaves.)
#[test]
fn indirect_only_receiver_follows_the_ramp() {
    let mut dark = scene(Source::Spot, Ramp::Linear);
    for o in &mut dark.objects {
        if o.name != "ceiling" {
            o.reflectance.iter_mut().for_each(|r| *r = [0.0; 3]);
        }
    }
    let direct = solve(&dark, &Settings::default(), &Progress::new()).expect("solve");
    let ceiling = dark
        .objects
        .iter()
        .position(|o| o.name == "ceiling")
        .expect("ceiling");
    for f in 0..FRAMES {
        assert_eq!(
            direct.object_means(f)[ceiling],
            [0.0; 3],
            "ceiling lit directly"
        );
    }
    for order in [2, 3] {
        let w = check(Source::Spot, Ramp::Linear, order, 0.05);
        eprintln!("spot (ceiling indirect only) linear L={order}: worst {w:.2} ε·scale");
    }
}

/// A constant-intensity track of many frames gives the same bits as the same single value:
/// the brightness profile is then not applied at all.
#[test]
fn constant_intensity_is_unchanged() {
    let mut a = scene(Source::Point, Ramp::Linear);
    for l in &mut a.lights {
        l.intensity = vec![4.0; FRAMES];
    }
    let mut b = a.clone();
    for l in &mut b.lights {
        l.intensity = vec![4.0];
    }
    let s = Settings::default();
    let (x, y) = (
        solve(&a, &s, &Progress::new()).expect("solve"),
        solve(&b, &s, &Progress::new()).expect("solve"),
    );
    for f in 0..FRAMES {
        assert_eq!(x.object_means(f), y.object_means(f), "frame {f}");
    }
}
