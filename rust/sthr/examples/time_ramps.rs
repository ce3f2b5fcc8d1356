//! Ramped lights, space-time against frame by frame (issue 21, notes/time-resolution.md): the
//! Cornell box with its box frozen and its emissive ceiling removed, one light 0.1 m under the
//! ceiling whose strength ramps 1 → 9 over 24 frames. Prints each object's mean at frames
//! 0/6/12/18/23 divided by a static solve of that frame, the worst |ratio − 1| and the times.
//!
//! cargo run --release -p sthr --example time_ramps -- SHAPE ORDER EPS KIND
//!
//! SHAPE: linear, smooth (smoothstep), step (on at mid-clip), off (off at mid-clip), const;
//! ORDER: 1, 2, 3; EPS: threshold (0.05 is Default); KIND: point, spot, sun, emitter (an
//! emissive quad with an `emission_scale` ramp). ALL=1 prints every object.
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
    let frames = 24;
    let mut scene = sthr::scenes::cornell(frames);
    scene.objects.retain(|o| o.name != "light");
    for o in &mut scene.objects {
        if o.name == "moving_box" {
            o.world_from_object.truncate(1);
        }
    }
    let intensity: Vec<f64> = (0..frames)
        .map(|f| 1.0 + 8.0 * ramp(&shape, f as f64 / (frames - 1) as f64))
        .collect();
    if light_kind == "emitter" {
        let mesh = sthr::scenes::quad_mesh([
            [0.4, 0.4, 0.999],
            [0.4, 0.6, 0.999],
            [0.6, 0.6, 0.999],
            [0.6, 0.4, 0.999],
        ]);
        let i = scene.add_object(
            "lamp",
            mesh,
            [0.0; 3],
            [3.0; 3],
            vec![sthr::scene::IDENTITY],
        );
        scene.objects[i].emission_scale = intensity.clone();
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
    let st = Settings {
        threshold: eps,
        order,
        ..Settings::default()
    };
    let t = std::time::Instant::now();
    let a = solve(&scene, &st, &Progress::new()).expect("solve");
    let ta = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let picks = [0usize, 6, 12, 18, 23];
    let refs: Vec<Vec<[f64; 3]>> = picks
        .iter()
        .map(|&f| {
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
            let b = solve(
                &sf,
                &Settings {
                    method: Method::FrameByFrame,
                    ..st.clone()
                },
                &Progress::new(),
            )
            .expect("solve");
            b.object_means(0)
        })
        .collect();
    let tb = t.elapsed().as_secs_f64() * frames as f64 / picks.len() as f64;
    let names: Vec<&str> = scene.objects.iter().map(|o| o.name.as_str()).collect();
    let floor = names.iter().position(|n| *n == "floor").expect("floor");
    let ceiling = names.iter().position(|n| *n == "ceiling").expect("ceiling");
    let mut worst: f64 = 0.0;
    let mut line = String::new();
    for (j, &f) in picks.iter().enumerate() {
        let (ma, mb) = (a.object_means(f), &refs[j]);
        for (i, _) in names.iter().enumerate() {
            if scene.objects[i].emission.iter().any(|e| *e != [0.0; 3]) {
                continue;
            }
            let r = ma[i][0] / mb[i][0].max(1e-12);
            if mb[i][0] > 1e-9 {
                worst = worst.max((r - 1.0).abs());
            }
        }
        if std::env::var("ALL").is_ok() {
            for (i, n) in names.iter().enumerate() {
                line += &format!(" {n}={:.3}", ma[i][0] / mb[i][0].max(1e-12));
            }
            line += "\n";
        }
        line += &format!(
            " f{f}: floor {:.3} ceil {:.3}",
            ma[floor][0] / mb[floor][0],
            ma[ceiling][0] / mb[ceiling][0]
        );
    }
    println!(
        "{shape} L={order} eps={eps} {light_kind}: worst {:+.1} %, st {ta:.2} s ({} links, {} time splits), frame by frame {tb:.2} s (24 frames, from 5) |{line}",
        100.0 * worst,
        a.stats.links,
        a.stats.time_splits
    );
}
