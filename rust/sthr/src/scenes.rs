//! Canonical scenes shared by tests, benchmarks, examples and `sthr solve --scene NAME`.

use crate::scene::{translation, Light, LightKind, Matrix4, Mesh, Scene, IDENTITY};
use std::f64::consts::PI;

mod robots;
mod rooms;
mod shapes;
mod shelf;
pub use robots::{robots, robots_with, ROBOTS_DETAIL, ROBOTS_FRAMES};
pub use rooms::{
    corner_factor, grid_mesh_nm, lamp_room, lamp_room_centre_radiance, lit_room, LAMP_HEIGHT,
    LAMP_RADIANCE, LAMP_SIDE, ROOM_SIZE,
};
pub use shelf::{shelf, shelf_with, SHELF_DETAIL, SHELF_FRAMES};

/// Names accepted by [`by_name`].
pub const NAMES: [&str; 13] = [
    "cornell",
    "spots",
    "spots_fine",
    "spots_2k",
    "mostly_static",
    "closed_box",
    "moving_box_room",
    "case_a",
    "case_b",
    "shelf",
    "robots",
    "lamp_room",
    "lit_room",
];

/// A built-in scene by name (with its default frame count).
#[must_use]
pub fn by_name(name: &str) -> Option<Scene> {
    Some(match name {
        "cornell" => cornell(48),
        "spots" => spots(600),
        "spots_fine" => spots_subdivided(600, 8),
        "spots_2k" => spots_subdivided(600, 18),
        "mostly_static" => mostly_static(100),
        "closed_box" => closed_box(0.5, 1.0),
        "moving_box_room" => moving_box_room(0.5, 25),
        "case_a" => case_a(64),
        "case_b" => case_b(64),
        "shelf" => shelf(),
        "robots" => robots(),
        "lamp_room" => lamp_room(1),
        "lit_room" => lit_room(24, 0.2),
        _ => return None,
    })
}

/// An axis-aligned box [lo, hi] as six quads, normals pointing out (or in, for a room).
#[must_use]
pub fn box_mesh(lo: [f64; 3], hi: [f64; 3], inward: bool) -> Mesh {
    let [x0, y0, z0] = lo;
    let [x1, y1, z1] = hi;
    let positions = vec![
        [x0, y0, z0],
        [x1, y0, z0],
        [x1, y1, z0],
        [x0, y1, z0],
        [x0, y0, z1],
        [x1, y0, z1],
        [x1, y1, z1],
        [x0, y1, z1],
    ];
    // Outward, counter-clockwise seen from outside: -z, +z, -y, +x, +y, -x.
    let mut faces: Vec<[u32; 4]> = vec![
        [0, 3, 2, 1],
        [4, 5, 6, 7],
        [0, 1, 5, 4],
        [1, 2, 6, 5],
        [2, 3, 7, 6],
        [3, 0, 4, 7],
    ];
    if inward {
        for f in &mut faces {
            f.reverse();
        }
    }
    Mesh {
        positions,
        face_sizes: vec![4; 6],
        face_indices: faces.iter().flatten().copied().collect(),
    }
}

/// A planar quad (counter-clockwise corners) cut into n × n quads.
#[must_use]
pub fn grid_mesh(c: [[f64; 3]; 4], n: usize) -> Mesh {
    let n = n.max(1);
    let lerp = |a: [f64; 3], b: [f64; 3], s: f64| {
        [
            a[0] + s * (b[0] - a[0]),
            a[1] + s * (b[1] - a[1]),
            a[2] + s * (b[2] - a[2]),
        ]
    };
    let mut positions = Vec::with_capacity((n + 1) * (n + 1));
    for j in 0..=n {
        let v = j as f64 / n as f64;
        let (a, b) = (lerp(c[0], c[3], v), lerp(c[1], c[2], v));
        for i in 0..=n {
            positions.push(lerp(a, b, i as f64 / n as f64));
        }
    }
    let at = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut face_indices = Vec::with_capacity(4 * n * n);
    for j in 0..n {
        for i in 0..n {
            face_indices.extend([at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    Mesh {
        positions,
        face_sizes: vec![4; n * n],
        face_indices,
    }
}

/// The unit square [0, 1]² in the plane z, facing +z (`up`) or −z.
#[must_use]
pub fn unit_square(z: f64, up: bool) -> Mesh {
    if up {
        quad_mesh([[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]])
    } else {
        quad_mesh([[0.0, 0.0, z], [0.0, 1.0, z], [1.0, 1.0, z], [1.0, 0.0, z]])
    }
}

/// A single quad (counter-clockwise corners).
#[must_use]
pub fn quad_mesh(corners: [[f64; 3]; 4]) -> Mesh {
    Mesh {
        positions: corners.to_vec(),
        face_sizes: vec![4],
        face_indices: vec![0, 1, 2, 3],
    }
}

/// A disk of radius r at the origin in the z = 0 plane, facing +z (or −z), as a fan of n triangles.
#[must_use]
pub fn disk_mesh(r: f64, n: usize, facing_up: bool) -> Mesh {
    let mut positions = vec![[0.0, 0.0, 0.0]];
    for i in 0..n {
        let a = 2.0 * PI * i as f64 / n as f64;
        positions.push([r * a.cos(), r * a.sin(), 0.0]);
    }
    let mut face_indices = Vec::with_capacity(3 * n);
    for i in 0..n {
        let (a, b) = (1 + i as u32, 1 + ((i + 1) % n) as u32);
        if facing_up {
            face_indices.extend([0, a, b]);
        } else {
            face_indices.extend([0, b, a]);
        }
    }
    Mesh {
        positions,
        face_sizes: vec![3; n],
        face_indices,
    }
}

/// A disk of radius r in the z = 0 plane as a polar grid: a fan of `sectors` triangles in the
/// middle ring and quads in the `rings − 1` outer rings (near-square cells away from the centre).
#[must_use]
pub fn polar_disk_mesh(r: f64, rings: usize, sectors: usize, facing_up: bool) -> Mesh {
    let mut positions = vec![[0.0, 0.0, 0.0]];
    for k in 1..=rings {
        let rk = r * k as f64 / rings as f64;
        for i in 0..sectors {
            let a = 2.0 * PI * i as f64 / sectors as f64;
            positions.push([rk * a.cos(), rk * a.sin(), 0.0]);
        }
    }
    let at = |k: usize, i: usize| (1 + (k - 1) * sectors + i % sectors) as u32;
    let (mut face_sizes, mut face_indices) = (Vec::new(), Vec::new());
    for i in 0..sectors {
        let f = [0, at(1, i), at(1, i + 1)];
        face_sizes.push(3);
        face_indices.extend(if facing_up { f } else { [f[0], f[2], f[1]] });
    }
    for k in 1..rings {
        for i in 0..sectors {
            let f = [at(k, i), at(k + 1, i), at(k + 1, i + 1), at(k, i + 1)];
            face_sizes.push(4);
            if facing_up {
                face_indices.extend(f);
            } else {
                face_indices.extend([f[0], f[3], f[2], f[1]]);
            }
        }
    }
    Mesh {
        positions,
        face_sizes,
        face_indices,
    }
}

fn rotation_x(angle: f64, t: [f64; 3]) -> Matrix4 {
    let (s, c) = angle.sin_cos();
    [
        [1.0, 0.0, 0.0, t[0]],
        [0.0, c, -s, t[1]],
        [0.0, s, c, t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// The closed unit cube seen from inside, uniform reflectance ρ and emitted radiance Lₑ on every
/// wall: L = Lₑ/(1 − ρ) everywhere (notes/theory.md §1.7). One frame.
#[must_use]
pub fn closed_box(rho: f64, le: f64) -> Scene {
    let mut s = Scene::new(1, 1, 24.0);
    s.add_object(
        "box",
        box_mesh([0.0; 3], [1.0; 3], true),
        [rho; 3],
        [le; 3],
        vec![IDENTITY],
    );
    s
}

/// A closed 4×4×2.5 room with emitting walls (Lₑ = 1) and a 1 m box sliding across it, everything
/// with reflectance ρ: the area-weighted mean radiance is Ē/(1−ρ) at every frame.
#[must_use]
pub fn moving_box_room(rho: f64, frames: usize) -> Scene {
    let mut s = Scene::new(1, frames, 25.0);
    s.add_object(
        "room",
        box_mesh([0.0; 3], [4.0, 4.0, 2.5], true),
        [rho; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    let path: Vec<Matrix4> = (0..frames)
        .map(|f| translation(0.5 + 2.0 * f as f64 / frames.max(2) as f64, 1.5, 0.0))
        .collect();
    s.add_object(
        "box",
        box_mesh([0.0; 3], [1.0; 3], false),
        [rho; 3],
        [0.0; 3],
        path,
    );
    s
}

/// A Cornell box (5 walls, open front) lit by a ceiling area light, with a small box sliding
/// across the floor over `frames` frames at 24 fps and a tall static box.
#[must_use]
pub fn cornell(frames: usize) -> Scene {
    let mut s = Scene::new(1, frames, 24.0);
    let white = [0.73, 0.73, 0.73];
    let q = |s: &mut Scene, name: &str, c: [[f64; 3]; 4], rho: [f64; 3], le: [f64; 3]| {
        s.add_object(name, quad_mesh(c), rho, le, vec![IDENTITY]);
    };
    q(
        &mut s,
        "floor",
        [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ],
        white,
        [0.0; 3],
    );
    q(
        &mut s,
        "ceiling",
        [
            [0.0, 0.0, 1.0],
            [0.0, 1.0, 1.0],
            [1.0, 1.0, 1.0],
            [1.0, 0.0, 1.0],
        ],
        white,
        [0.0; 3],
    );
    q(
        &mut s,
        "back",
        [
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
            [1.0, 1.0, 1.0],
            [0.0, 1.0, 1.0],
        ],
        white,
        [0.0; 3],
    );
    q(
        &mut s,
        "left_red",
        [
            [0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 1.0, 1.0],
            [0.0, 0.0, 1.0],
        ],
        [0.63, 0.065, 0.05],
        [0.0; 3],
    );
    q(
        &mut s,
        "right_green",
        [
            [1.0, 0.0, 0.0],
            [1.0, 0.0, 1.0],
            [1.0, 1.0, 1.0],
            [1.0, 1.0, 0.0],
        ],
        [0.14, 0.45, 0.091],
        [0.0; 3],
    );
    q(
        &mut s,
        "light",
        [
            [0.4, 0.4, 0.999],
            [0.4, 0.6, 0.999],
            [0.6, 0.6, 0.999],
            [0.6, 0.4, 0.999],
        ],
        [0.0; 3],
        [15.0, 15.0, 15.0],
    );
    s.add_object(
        "tall_box",
        box_mesh([0.0; 3], [0.28, 0.28, 0.6], false),
        white,
        [0.0; 3],
        vec![translation(0.58, 0.55, 0.0)],
    );
    let path: Vec<Matrix4> = (0..frames)
        .map(|f| {
            translation(
                0.1 + 0.35 * f as f64 / (frames.max(2) - 1) as f64,
                0.15,
                0.0,
            )
        })
        .collect();
    s.add_object(
        "moving_box",
        box_mesh([0.0; 3], [0.25, 0.25, 0.25], false),
        white,
        [0.0; 3],
        path,
    );
    s
}

/// The Cornell box of [`cornell`] with its boxes still and its ceiling light removed: the
/// set-up of the ramped-light studies (notes/time-resolution.md, `examples/time_ramps.rs`).
#[must_use]
pub fn cornell_unlit(frames: usize) -> Scene {
    let mut scene = cornell(frames);
    scene.objects.retain(|o| o.name != "light");
    for o in &mut scene.objects {
        o.world_from_object.truncate(1);
    }
    scene
}

/// Adds `lamp`, an emissive 0.2 m square 1 mm under the centre of the Cornell ceiling
/// (radiance 3 per channel, black), its emission scaled per frame by `emission_scale`.
/// Returns its object index.
pub fn add_ceiling_lamp(scene: &mut Scene, emission_scale: Vec<f64>) -> usize {
    let mesh = quad_mesh([
        [0.4, 0.4, 0.999],
        [0.4, 0.6, 0.999],
        [0.6, 0.6, 0.999],
        [0.6, 0.4, 0.999],
    ]);
    let i = scene.add_object("lamp", mesh, [0.0; 3], [3.0; 3], vec![IDENTITY]);
    scene.objects[i].emission_scale = emission_scale;
    i
}

/// The seed's SPOTS scene: a closed 8×8×3 m room with red, blue, green and grey walls, four
/// boxes, and four spotlights under the ceiling sweeping around over the walls (one full turn
/// over the animation), `frames` frames at 25 fps (the paper: 600).
#[must_use]
pub fn spots(frames: usize) -> Scene {
    spots_subdivided(frames, 1)
}

/// SPOTS with every wall, the floor and the ceiling cut into `n` × `n` quads (as a modeller
/// would leave them): 6n² + 24 faces.
#[must_use]
pub fn spots_subdivided(frames: usize, n: usize) -> Scene {
    let mut s = Scene::new(1, frames, 25.0);
    let (w, d, h) = (8.0, 8.0, 3.0);
    let grey = [0.5, 0.5, 0.5];
    let wall = |s: &mut Scene, name: &str, c: [[f64; 3]; 4], rho: [f64; 3]| {
        s.add_object(name, grid_mesh(c, n), rho, [0.0; 3], vec![IDENTITY]);
    };
    wall(
        &mut s,
        "floor",
        [[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, d, 0.0], [0.0, d, 0.0]],
        grey,
    );
    wall(
        &mut s,
        "ceiling",
        [[0.0, 0.0, h], [0.0, d, h], [w, d, h], [w, 0.0, h]],
        [0.6; 3],
    );
    wall(
        &mut s,
        "wall_red",
        [[0.0, 0.0, 0.0], [0.0, d, 0.0], [0.0, d, h], [0.0, 0.0, h]],
        [0.7, 0.12, 0.1],
    );
    wall(
        &mut s,
        "wall_blue",
        [[w, 0.0, 0.0], [w, 0.0, h], [w, d, h], [w, d, 0.0]],
        [0.1, 0.15, 0.7],
    );
    wall(
        &mut s,
        "wall_green",
        [[0.0, d, 0.0], [w, d, 0.0], [w, d, h], [0.0, d, h]],
        [0.12, 0.6, 0.15],
    );
    wall(
        &mut s,
        "wall_grey",
        [[0.0, 0.0, 0.0], [0.0, 0.0, h], [w, 0.0, h], [w, 0.0, 0.0]],
        grey,
    );
    for (i, (x, y)) in [(2.0, 2.0), (5.0, 2.0), (2.0, 5.0), (5.0, 5.0)]
        .iter()
        .enumerate()
    {
        s.add_object(
            format!("box_{i}"),
            box_mesh([0.0; 3], [1.0, 1.0, 1.0], false),
            [0.55; 3],
            [0.0; 3],
            vec![translation(*x, *y, 0.0)],
        );
    }
    spots_lights(&mut s, frames, frames as f64 / 25.0);
    s
}

/// SPOTS' four spotlights under the ceiling (25 fps), each sweeping the walls once every
/// `period` seconds.
pub(crate) fn spots_lights(s: &mut Scene, frames: usize, period: f64) {
    let tilt = 55f64.to_radians();
    for i in 0..4 {
        let phase = PI / 2.0 * i as f64;
        let direction: Vec<[f64; 3]> = (0..frames)
            .map(|f| {
                let a = phase + 2.0 * PI * (f as f64 / 25.0) / period;
                [a.cos() * tilt.sin(), a.sin() * tilt.sin(), -tilt.cos()]
            })
            .collect();
        s.add_light(Light {
            name: format!("spot_{i}"),
            radius: 0.0,
            kind: LightKind::Spot {
                cone_angle: 45f64.to_radians(),
                blend: 0.3,
            },
            position: vec![[4.0 + 0.5 * phase.cos(), 4.0 + 0.5 * phase.sin(), 2.8]],
            direction,
            color: vec![[1.0, 1.0, 1.0]],
            intensity: vec![60.0],
        });
    }
}

/// A mostly static scene: the SPOTS room and boxes lit by one static spotlight, with one small
/// box (0.3 m) moving across the floor — the case where skipping what does not change pays most.
#[must_use]
pub fn mostly_static(frames: usize) -> Scene {
    let mut s = spots(frames);
    s.lights.truncate(1);
    s.lights[0].direction.truncate(1);
    let path: Vec<Matrix4> = (0..frames)
        .map(|f| translation(1.0 + 5.0 * f as f64 / frames.max(2) as f64, 3.5, 0.0))
        .collect();
    s.add_object(
        "mover",
        box_mesh([0.0; 3], [0.3, 0.3, 0.3], false),
        [0.55; 3],
        [0.0; 3],
        path,
    );
    s
}

/// Analytic case A (notes/theory.md §1.9): a disk emitter of radius 1 (Lₑ = 1, ρ = 0, a 512-gon)
/// and a tiny receiver (ρ = 0.5) facing it on its axis at height h(t) = 1 + t, t ∈ [0, 1).
/// The receiver's radiance is ρ·F(t), F(t) = 1/(1 + h(t)²).
#[must_use]
pub fn case_a(frames: usize) -> Scene {
    let mut s = Scene::new(0, frames, frames as f64);
    s.add_object(
        "disk",
        disk_mesh(1.0, 512, true),
        [0.0; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    let e = 5e-4;
    let recv = quad_mesh([[-e, -e, 0.0], [-e, e, 0.0], [e, e, 0.0], [e, -e, 0.0]]);
    let path = (0..frames)
        .map(|f| translation(0.0, 0.0, 1.0 + f as f64 / frames as f64))
        .collect();
    s.add_object("receiver", recv, [0.5; 3], [0.0; 3], path);
    s
}

/// Analytic case B (notes/theory.md §1.9): the same disk; the tiny receiver on the axis at h = 2
/// tilts by φ(t) = (π/4)t, so its radiance is ρ·0.2·cos(πt/4).
#[must_use]
pub fn case_b(frames: usize) -> Scene {
    let mut s = Scene::new(0, frames, frames as f64);
    s.add_object(
        "disk",
        disk_mesh(1.0, 512, true),
        [0.0; 3],
        [1.0; 3],
        vec![IDENTITY],
    );
    let e = 5e-4;
    let recv = quad_mesh([[-e, -e, 0.0], [-e, e, 0.0], [e, e, 0.0], [e, -e, 0.0]]);
    let path = (0..frames)
        .map(|f| rotation_x(PI / 4.0 * f as f64 / frames as f64, [0.0, 0.0, 2.0]))
        .collect();
    s.add_object("receiver", recv, [0.5; 3], [0.0; 3], path);
    s
}
