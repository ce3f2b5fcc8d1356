//! Lightmap rasterisation, dilation and EXR sequences against the solution they come from.

use sthr::lightmap::{self, Plan, SequenceOptions, TexelKind};
use sthr::scene::{Mesh, Scene, IDENTITY};
use sthr::scenes::{self, quad_mesh};
use sthr::{solve, Progress, Settings, Solution};

/// Half-float rounding: 11 significant bits, relative error ≤ 2⁻¹¹ for normal numbers (the
/// values here are ≥ 1e-3, far above the subnormal range 6.1e-5).
const HALF_REL: f64 = 1.0 / 2048.0;

fn run(scene: &Scene) -> Solution {
    solve(scene, &Settings::preview(), &Progress::new()).expect("solve")
}

/// Atlas UVs: face f gets cell (f mod k, f div k) of a k×k grid, inset by `inset` (a fraction
/// of the cell); quads map their corners (0,0),(1,0),(1,1),(0,1) to the cell's rectangle, so
/// for rectangular faces the face parameters of a UV point are its position in the rectangle.
fn atlas(mesh: &Mesh, inset: f64) -> (Vec<[f64; 2]>, Vec<[f64; 4]>) {
    let n = mesh.face_sizes.len();
    let k = (n as f64).sqrt().ceil() as usize;
    let cell = 1.0 / k as f64;
    let mut uvs = Vec::new();
    let mut rects = Vec::new();
    for (f, &size) in mesh.face_sizes.iter().enumerate() {
        let (x0, y0) = ((f % k) as f64 * cell, (f / k) as f64 * cell);
        let r = [
            x0 + inset * cell,
            y0 + inset * cell,
            x0 + (1.0 - inset) * cell,
            y0 + (1.0 - inset) * cell,
        ];
        let corners: &[[f64; 2]] = if size == 4 {
            &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
        } else {
            &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
        };
        for c in corners {
            uvs.push([r[0] + c[0] * (r[2] - r[0]), r[1] + c[1] * (r[3] - r[1])]);
        }
        rects.push(r);
    }
    (uvs, rects)
}

/// Bilinear sample of an RGB map (row 0 at v = 0) at UV p, with clamped edges (Blender's
/// EXTEND), and the four texels it reads.
fn bilinear(rgb: &[f32], w: usize, h: usize, p: [f64; 2]) -> ([f64; 3], [usize; 4]) {
    let x = p[0] * w as f64 - 0.5;
    let y = p[1] * h as f64 - 0.5;
    let (fx, fy) = (x.floor(), y.floor());
    let (ax, ay) = (x - fx, y - fy);
    let cl = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
    let (i0, i1) = (cl(fx, w), cl(fx + 1.0, w));
    let (j0, j1) = (cl(fy, h), cl(fy + 1.0, h));
    let taps = [j0 * w + i0, j0 * w + i1, j1 * w + i0, j1 * w + i1];
    let wts = [
        (1.0 - ax) * (1.0 - ay),
        ax * (1.0 - ay),
        (1.0 - ax) * ay,
        ax * ay,
    ];
    let mut out = [0.0; 3];
    for (t, wt) in taps.iter().zip(wts) {
        for c in 0..3 {
            out[c] += wt * f64::from(rgb[t * 3 + c]);
        }
    }
    (out, taps)
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Every inside texel holds the solution at the face parameters of its centre (computed here
/// from the atlas rectangle, independently of the plan's inverse mapping); half-float files
/// read back within 2⁻¹¹ relative; the header names the frame.
#[test]
fn exr_sequence_matches_the_solution_at_texel_centres() {
    let frames = 3;
    let scene = scenes::cornell(frames);
    let sol = run(&scene);
    let dir = std::env::temp_dir().join(format!("sthr-lightmap-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for (oi, obj) in scene.objects.iter().enumerate() {
        let (uvs, rects) = atlas(&obj.mesh, 0.1);
        let (w, h) = (48, 40);
        let plan = Plan::new(&obj.name, &obj.mesh, &uvs, w, h, 2).expect("plan");
        let opts = SequenceOptions {
            frames: None,
            header: vec![("settings".into(), "{\"order\": 2}".into())],
        };
        let files = lightmap::write_sequence(&sol, oi, &plan, &dir, &opts).expect("write");
        assert_eq!(files.len(), frames);
        let mut checked = 0;
        for (f, path) in files.iter().enumerate() {
            assert_eq!(
                path.file_name().and_then(|n| n.to_str()),
                Some(format!("{}.{:04}.exr", obj.name, f + 1).as_str())
            );
            let img = lightmap::read_exr(path).expect("read");
            let (rw, rh, rgb, attrs) = (img.width, img.height, img.rgb, img.attributes);
            assert_eq!((rw, rh), (w, h));
            let get = |k: &str| attrs.iter().find(|(a, _)| a == k).map(|(_, v)| v.clone());
            assert_eq!(
                get("sthr:frame").as_deref(),
                Some((f + 1).to_string().as_str())
            );
            assert_eq!(get("sthr:settings").as_deref(), Some("{\"order\": 2}"));
            assert_eq!(get("sthr:object").as_deref(), Some(obj.name.as_str()));
            let direct = plan.evaluate(&sol, oi, f);
            for (a, b) in rgb.iter().zip(&direct) {
                let (a, b) = (f64::from(*a), f64::from(*b));
                assert!((a - b).abs() <= HALF_REL * b.abs() + 1e-7, "{a} vs {b}");
            }
            for j in 0..h {
                for i in 0..w {
                    if plan.kinds()[j * w + i] != TexelKind::Inside {
                        continue;
                    }
                    let c = [(i as f64 + 0.5) / w as f64, (j as f64 + 0.5) / h as f64];
                    let face = rects
                        .iter()
                        .position(|r| c[0] >= r[0] && c[0] <= r[2] && c[1] >= r[1] && c[1] <= r[3])
                        .expect("an inside texel lies in a face rectangle");
                    let r = rects[face];
                    let st = [(c[0] - r[0]) / (r[2] - r[0]), (c[1] - r[1]) / (r[3] - r[1])];
                    let want = sol.radiance_at(oi, face, st, f);
                    for ch in 0..3 {
                        let got = f64::from(rgb[(j * w + i) * 3 + ch]);
                        let want = want[ch].max(0.0);
                        assert!(
                            (got - want).abs() <= HALF_REL * want + 1e-7,
                            "{} frame {f} texel ({i},{j}) ch {ch}: {got} vs {want}",
                            obj.name
                        );
                    }
                    checked += 1;
                }
            }
        }
        assert!(
            checked > 100 * frames,
            "{}: only {checked} texels checked",
            obj.name
        );
    }
    // Atomic writes leave no temporary files behind.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .expect("dir")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// No texel that bilinear filtering reads from a point inside a face is empty, including
/// faces thinner than a texel and a triangle, and the value read there lies between the
/// solution's values at the points its taps stand for (within half rounding).
#[test]
fn bilinear_filtering_never_reads_an_empty_texel() {
    let mut scene = Scene::new(1, 2, 24.0);
    // A lit floor made of slivers: 1 m × 2 cm strips, mapped to rows 0.3 texel tall.
    let mut positions = Vec::new();
    let mut face_indices = Vec::new();
    let strips = 12;
    for s in 0..strips {
        let y0 = s as f64 * 0.02;
        let base = positions.len() as u32;
        positions.extend([
            [0.0, y0, 0.0],
            [1.0, y0, 0.0],
            [1.0, y0 + 0.02, 0.0],
            [0.0, y0 + 0.02, 0.0],
        ]);
        face_indices.extend([base, base + 1, base + 2, base + 3]);
    }
    // And one triangle.
    let base = positions.len() as u32;
    positions.extend([[0.0, 0.5, 0.0], [1.0, 0.5, 0.0], [0.0, 1.0, 0.0]]);
    face_indices.extend([base, base + 1, base + 2]);
    let mut face_sizes = vec![4u32; strips];
    face_sizes.push(3);
    let floor = Mesh {
        positions,
        face_sizes,
        face_indices,
    };
    let nf = floor.face_sizes.len();
    scene.add_object("floor", floor.clone(), [0.7; 3], [0.0; 3], vec![IDENTITY]);
    scene.add_object(
        "lamp",
        quad_mesh([
            [0.3, 0.0, 1.0],
            [0.3, 0.3, 1.0],
            [0.7, 0.3, 1.0],
            [0.7, 0.0, 1.0],
        ]),
        [0.0; 3],
        [10.0; 3],
        vec![IDENTITY],
    );
    let sol = run(&scene);
    let (w, h) = (32, 32);
    // Strips: rows of height 0.3 texel, separated by 2 texels; the triangle in the top half.
    let mut uvs = Vec::new();
    let mut polys: Vec<Vec<[f64; 2]>> = Vec::new();
    for s in 0..strips {
        let v0 = (1.0 + 2.3 * s as f64) / h as f64;
        let v1 = v0 + 0.3 / h as f64;
        let (u0, u1) = (1.5 / w as f64, 0.9);
        let q = vec![[u0, v0], [u1, v0], [u1, v1], [u0, v1]];
        uvs.extend(q.iter().copied());
        polys.push(q);
    }
    let t = vec![[0.1, 0.93], [0.95, 0.93], [0.1, 0.999]];
    uvs.extend(t.iter().copied());
    polys.push(t);
    assert_eq!(polys.len(), nf);
    let plan = Plan::new("floor", &floor, &uvs, w, h, 1).expect("plan");
    let counts = plan.counts();
    assert!(counts[TexelKind::Footprint as usize] > 0, "{counts:?}");
    let rgb = plan.evaluate(&sol, 0, 1);
    let mut rng = Lcg(3);
    let mut lit = 0;
    for (f, poly) in polys.iter().enumerate() {
        for _ in 0..400 {
            // A random point of the face's UV polygon (triangle (0,1,2) or (0,2,3)).
            let (a, b) = (rng.next(), rng.next());
            let (a, b) = if a + b > 1.0 {
                (1.0 - a, 1.0 - b)
            } else {
                (a, b)
            };
            let tri = if poly.len() == 4 && rng.next() < 0.5 {
                [0, 2, 3]
            } else {
                [0, 1, 2]
            };
            let p = [
                poly[tri[0]][0]
                    + a * (poly[tri[1]][0] - poly[tri[0]][0])
                    + b * (poly[tri[2]][0] - poly[tri[0]][0]),
                poly[tri[0]][1]
                    + a * (poly[tri[1]][1] - poly[tri[0]][1])
                    + b * (poly[tri[2]][1] - poly[tri[0]][1]),
            ];
            let (value, taps) = bilinear(&rgb, w, h, p);
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for &t in &taps {
                let kind = plan.kinds()[t];
                assert!(
                    kind == TexelKind::Inside || kind == TexelKind::Footprint,
                    "face {f}: bilinear read at {p:?} reaches texel {t} of kind {kind:?}"
                );
                let (tf, st) = plan.source(t % w, t / w).expect("source");
                let v = sol.radiance_at(0, tf, st, 1);
                for c in 0..3 {
                    lo[c] = lo[c].min(v[c].max(0.0));
                    hi[c] = hi[c].max(v[c].max(0.0));
                }
            }
            for c in 0..3 {
                assert!(
                    value[c] >= lo[c] * (1.0 - 1e-6) - 1e-9
                        && value[c] <= hi[c] * (1.0 + 1e-6) + 1e-9,
                    "face {f} at {p:?}: {} not in [{}, {}]",
                    value[c],
                    lo[c],
                    hi[c]
                );
            }
            if value[0] > 0.01 {
                lit += 1;
            }
        }
    }
    assert!(lit > 1000, "the floor should be lit ({lit} lit samples)");
}

/// The unit square in the plane z = 0, one quad.
fn unit_quad() -> Mesh {
    quad_mesh([
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [1.0, 1.0, 0.0],
        [0.0, 1.0, 0.0],
    ])
}

/// Texel density sets the resolution: 1 m² at 64 texels/m on a UV layout covering a quarter of
/// the map needs √(64² / 0.25) = 128 texels a side; names cannot leave the folder.
#[test]
fn density_resolution_and_safe_paths() {
    let mesh = unit_quad();
    let uvs = vec![[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5]];
    let n =
        lightmap::resolution_for_density("q", &mesh, &IDENTITY, &uvs, 64.0, 8, 4096).expect("res");
    assert_eq!(n, 128);
    let mut scaled = IDENTITY;
    scaled[0][0] = 2.0;
    scaled[1][1] = 2.0;
    let n2 =
        lightmap::resolution_for_density("q", &mesh, &scaled, &uvs, 64.0, 8, 4096).expect("res");
    assert_eq!(n2, 256);
    assert_eq!(
        lightmap::resolution_for_density("q", &mesh, &IDENTITY, &uvs, 1e6, 8, 512).expect("res"),
        512
    );
    assert!(
        lightmap::resolution_for_density("q", &mesh, &IDENTITY, &uvs[..3], 64.0, 8, 512).is_err()
    );
    assert!(Plan::new("q", &mesh, &uvs[..3], 8, 8, 1).is_err());
    assert!(Plan::new("q", &mesh, &uvs, 0, 8, 1).is_err());

    let mut scene = Scene::new(3, 1, 24.0);
    scene.add_object(
        "../../escape/..",
        mesh.clone(),
        [0.5; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    let sol = run(&scene);
    let dir = std::env::temp_dir().join(format!("sthr-lightmap-names-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let plan = Plan::new("x", &mesh, &uvs, 8, 8, 0).expect("plan");
    let files =
        lightmap::write_sequence(&sol, 0, &plan, &dir, &SequenceOptions::default()).expect("write");
    assert_eq!(files.len(), 1);
    assert_eq!(files[0].parent(), Some(dir.as_path()));
    let name = files[0]
        .file_name()
        .and_then(|n| n.to_str())
        .expect("name")
        .to_string();
    assert!(
        name.ends_with(".0003.exr") && !name.starts_with('.'),
        "{name}"
    );
    let listing: Vec<String> = std::fs::read_dir(&dir)
        .expect("dir")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(listing, vec![name]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Objects whose lightmap files would be one file on Windows or macOS, or that Windows cannot
/// name, are refused before anything is written, naming the objects.
#[test]
fn clashing_and_reserved_names_write_nothing() {
    let mesh = unit_quad();
    let uvs = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
    let plan = Plan::new("x", &mesh, &uvs, 8, 8, 0).expect("plan");
    let dir = std::env::temp_dir().join(format!("sthr-lightmap-clash-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for (names, expected) in [
        (
            ["Box", "box"],
            sthr::Error::FileNameClash {
                first: "Box".into(),
                second: "box".into(),
                stem: "box".into(),
            },
        ),
        (
            ["Floor", "Con"],
            sthr::Error::InvalidFileName {
                object: "Con".into(),
                reason: "'Con.####.exr' is a device name on Windows; rename the object".into(),
            },
        ),
    ] {
        let mut scene = Scene::new(1, 1, 24.0);
        for name in names {
            scene.add_object(name, mesh.clone(), [0.5; 3], [1.0; 3], vec![IDENTITY]);
        }
        let sol = run(&scene);
        for object in 0..2 {
            let err =
                lightmap::write_sequence(&sol, object, &plan, &dir, &SequenceOptions::default())
                    .expect_err("refused");
            assert_eq!(err, expected);
        }
        assert!(!dir.exists(), "{names:?}: something was written");
    }
}
