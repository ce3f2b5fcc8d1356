//! Ramped lights, space-time against frame by frame (issue 21, notes/time-resolution.md): the
//! Cornell box with its box frozen and its emissive ceiling removed, one light 0.1 m under the
//! ceiling whose strength ramps 1 → 9 over 24 frames. Prints each object's mean at frames
//! 0/6/12/18/23 divided by a static solve of that frame, the worst |ratio − 1| (over every
//! frame with `FAST`, over those five otherwise) and the times.
//!
//! cargo run --release -p sthr --example time_ramps -- SHAPE ORDER EPS KIND
//!
//! SHAPE: linear, smooth (smoothstep), step (on at mid-clip), off (off at mid-clip), const;
//! ORDER: 1, 2, 3; EPS: threshold (0.05 is Default); KIND: point, spot, sun, emitter (an
//! emissive quad with an `emission_scale` ramp). Environment variables:
//!
//! - `FAST=1`: one static solve, of the first frame, scaled to the others (exact: see below),
//!   so that the worst is taken over every frame;
//! - `REFEPS=x`: also compare both with a static solve at threshold x ("excess": how much
//!   further from it space-time is than frame by frame, at worst; and each one's worst);
//! - `PERFRAME=1`: every frame of every object against the (REFEPS) static solve;
//! - `ALL=1`: every object at the five frames; `STATS=1`: the solves' statistics;
//! - `FRAMES=n`: a clip of n frames (24);
//! - `NOCL=1`: without clustering; `BLACK=a,b`: only objects a, b reflect (default the floor).
//!
//! The figures of docs/algorithm.md ("Light that changes over the shot"):
//! `FAST=1 REFEPS=0.01 RAYON_NUM_THREADS=1 cargo run --release -p sthr --example time_ramps --
//! SHAPE 2 0.05 KIND`.
use sthr::scene::{Light, LightKind};
use sthr::settings::Method;
use sthr::{solve, Progress, Settings};

fn ramp(kind: &str, u: f64) -> f64 {
    match kind {
        "linear" => u,
        "smooth" => u * u * (3.0 - 2.0 * u),
        "step" => f64::from(u8::from(u >= 0.5)),
        "off" => 1.0 - f64::from(u8::from(u >= 0.5)),
        "const" => 0.5,
        _ => u,
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let shape = args.get(1).cloned().unwrap_or("linear".into());
    let order: usize = args.get(2).and_then(|v| v.parse().ok()).unwrap_or(2);
    let eps: f64 = args.get(3).and_then(|v| v.parse().ok()).unwrap_or(0.05);
    let light_kind = args.get(4).cloned().unwrap_or("point".into());
    let frames: usize = std::env::var("FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24);
    let mut scene = sthr::scenes::cornell_unlit(frames);
    let intensity: Vec<f64> = (0..frames)
        .map(|f| 1.0 + 8.0 * ramp(&shape, f as f64 / (frames - 1) as f64))
        .collect();
    if light_kind == "emitter" {
        sthr::scenes::add_ceiling_lamp(&mut scene, intensity.clone());
    } else {
        let kind = match light_kind.as_str() {
            "spot" => LightKind::Spot {
                cone_angle: 1.6,
                blend: 0.3,
            },
            "sun" => LightKind::Sun,
            _ => LightKind::Point,
        };
        scene.add_light(Light {
            name: "lamp".into(),
            radius: 0.0,
            kind,
            position: vec![[0.5, 0.5, 0.9]],
            direction: vec![[0.1, 0.2, -1.0]],
            color: vec![[1.0; 3]],
            intensity: intensity
                .iter()
                .map(|v| if light_kind == "sun" { v * 3.0 } else { *v })
                .collect(),
        });
    }
    if let Ok(keep) = std::env::var("BLACK") {
        // Only the objects listed (comma-separated; default the floor) reflect.
        let keep: Vec<&str> = if keep.is_empty() || keep == "1" {
            vec!["floor"]
        } else {
            keep.split(',').collect()
        };
        for o in &mut scene.objects {
            if !keep.contains(&o.name.as_str()) {
                o.reflectance.iter_mut().for_each(|r| *r = [0.0; 3]);
            }
        }
    }
    let st = Settings {
        threshold: eps,
        order,
        clustering: std::env::var("NOCL").is_err(),
        ..Settings::default()
    };
    let t = std::time::Instant::now();
    let a = solve(&scene, &st, &Progress::new()).expect("solve");
    let ta = t.elapsed().as_secs_f64();
    if std::env::var("STATS").is_ok() {
        eprintln!("{:?}", a.stats);
    }
    // A static solve of frame f alone (its light at that frame's strength).
    let static_solve = |f: usize, threshold: f64| -> Vec<[f64; 3]> {
        let mut sf = scene.clone();
        sf.frames.count = 1;
        for l in &mut sf.lights {
            l.intensity = vec![l.intensity[f]];
        }
        for o in &mut sf.objects {
            if o.emission_scale.len() > 1 {
                o.emission_scale = vec![o.emission_scale[f]];
            }
        }
        let s = Settings {
            method: Method::FrameByFrame,
            threshold,
            ..st.clone()
        };
        let r = solve(&sf, &s, &Progress::new()).expect("solve");
        if std::env::var("STATS").is_ok() {
            eprintln!(
                "static f{f} eps {threshold}: links {} elements {} leaves {} scale {}",
                r.stats.links, r.stats.elements, r.stats.leaves, r.stats.radiance_scale
            );
        }
        r.object_means(0)
    };
    // FAST=1: one static solve, of the first frame, scaled by each frame's strength (the solve
    // is linear in the light's strength and ε is relative to the scale, so a static solve at
    // k times the strength is k times the first frame's: checked against full solves).
    let fast = std::env::var("FAST").is_ok();
    let scaled = |r0: &Vec<[f64; 3]>, f: usize| -> Vec<[f64; 3]> {
        let k = intensity[f] / intensity[0];
        r0.iter().map(|v| v.map(|x| x * k)).collect()
    };
    let picks = [0, frames / 4, frames / 2, 3 * frames / 4, frames - 1];
    let t = std::time::Instant::now();
    let refs: Vec<Vec<[f64; 3]>> = if fast {
        let r0 = static_solve(0, eps);
        picks.iter().map(|&f| scaled(&r0, f)).collect()
    } else {
        picks.iter().map(|&f| static_solve(f, eps)).collect()
    };
    let solves = if fast { 1.0 } else { picks.len() as f64 };
    let tb = t.elapsed().as_secs_f64() * frames as f64 / solves;
    // REFEPS=x: also a static solve at threshold x (scaled as FAST), the better answer both
    // are compared with: "excess" is how much further from it space-time is than frame by
    // frame, object by object and frame by frame.
    let truth: Option<Vec<[f64; 3]>> = std::env::var("REFEPS")
        .ok()
        .and_then(|v| v.parse().ok())
        .map(|x| static_solve(0, x));
    let names: Vec<&str> = scene.objects.iter().map(|o| o.name.as_str()).collect();
    let lit = |i: usize| scene.objects[i].emission.iter().all(|e| *e == [0.0; 3]);
    if std::env::var("PERFRAME").is_ok() {
        let r0 = if fast {
            refs[0].clone()
        } else {
            static_solve(0, eps)
        };
        let r0 = truth.clone().unwrap_or(r0);
        println!(
            "space-time ÷ {} static solve, every frame:",
            if truth.is_some() { "the REFEPS" } else { "the" }
        );
        for (i, n) in names.iter().enumerate() {
            let mut s = format!("{n:>12}:");
            for f in 0..frames {
                let want = scaled(&r0, f)[i][0];
                s += &format!(" {:.2}", a.object_means(f)[i][0] / want.max(1e-12));
            }
            println!("{s}");
        }
    }
    let floor = names.iter().position(|n| *n == "floor").expect("floor");
    let ceiling = names.iter().position(|n| *n == "ceiling").expect("ceiling");
    // The worst and the excess over every frame with FAST (each frame's static solve is the
    // first one scaled), over the five picks otherwise.
    let (mut worst, mut excess, mut worst_frame) = (0.0f64, f64::NEG_INFINITY, 0usize);
    // Against the REFEPS solve: the worst |ratio − 1| of space-time and of frame by frame.
    let (mut worst_st, mut worst_fbf) = (0.0f64, 0.0f64);
    let checked: Vec<(usize, Vec<[f64; 3]>)> = if fast {
        (0..frames).map(|f| (f, scaled(&refs[0], f))).collect()
    } else {
        picks.iter().copied().zip(refs.iter().cloned()).collect()
    };
    for (f, mb) in &checked {
        let ma = a.object_means(*f);
        for i in (0..names.len()).filter(|&i| lit(i) && mb[i][0] > 1e-9) {
            let e = (ma[i][0] / mb[i][0] - 1.0).abs();
            if e > worst {
                (worst, worst_frame) = (e, *f);
            }
            if let Some(tr) = &truth {
                let want = scaled(tr, *f)[i][0];
                let e_st = (ma[i][0] / want - 1.0).abs();
                let e_fbf = (mb[i][0] / want - 1.0).abs();
                excess = excess.max(e_st - e_fbf);
                worst_st = worst_st.max(e_st);
                worst_fbf = worst_fbf.max(e_fbf);
            }
        }
    }
    let mut line = String::new();
    for (j, &f) in picks.iter().enumerate() {
        let (ma, mb) = (a.object_means(f), &refs[j]);
        if std::env::var("ALL").is_ok() {
            line += &format!("\n f{f}:");
            for (i, n) in names.iter().enumerate() {
                line += &format!(" {n}={:.3}", ma[i][0] / mb[i][0].max(1e-12));
            }
        } else {
            line += &format!(
                " f{f}: floor {:.3} ceil {:.3}",
                ma[floor][0] / mb[floor][0],
                ma[ceiling][0] / mb[ceiling][0]
            );
        }
    }
    let excess = if truth.is_some() {
        format!(
            ", excess over frame by frame {:+.1} % (worst against REFEPS: space-time {:.1} %, frame by frame {:.1} %)",
            100.0 * excess,
            100.0 * worst_st,
            100.0 * worst_fbf
        )
    } else {
        String::new()
    };
    println!(
        "{shape} L={order} eps={eps} {light_kind}: worst {:+.1} % (frame {worst_frame}){excess}, st {ta:.2} s ({} links, {} time splits), frame by frame {tb:.2} s ({frames} frames, from {solves}) |{line}",
        100.0 * worst,
        a.stats.links,
        a.stats.time_splits
    );
}
