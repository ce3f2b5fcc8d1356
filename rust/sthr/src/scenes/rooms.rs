//! Closed rooms lit by emissive faces close to a surface: the hard case for clustering (an area
//! light 2 cm under a ceiling, an emissive panel in front of a wall), where a cluster link's
//! approximation can be off by much more than its size suggests (notes/cluster-error.md).
//!
//! - [`lamp_room`]: the isolated case, with a closed form. A 4 × 3 × 2.5 m room whose walls and
//!   ceiling are black and whose floor (ρ = 0.5) carries direct light only, from a 0.5 m square
//!   emitter of radiance 40 / (π · 0.25) facing down 2 cm under the ceiling. Every surface is cut
//!   into cells of about 0.2 m, so the scene has well over `Settings::clustering_min_faces`.
//! - [`lit_room`]: the same room as an artist would light it: coloured walls, a box that slides
//!   and turns, a pillar, a spot light sweeping the back wall, the area light and an emissive
//!   panel 1 cm in front of a wall, over `frames` frames at 24 fps. Its twin in Blender is
//!   `examples/blender/room.py`.

use crate::scene::{Light, LightKind, Matrix4, Mesh, Scene, IDENTITY};
use std::f64::consts::PI;

/// Width (x), depth (y) and height (z) of the rooms, in metres.
pub const ROOM_SIZE: [f64; 3] = [4.0, 3.0, 2.5];

/// Side of the square area light, its height and its radiance (W·sr⁻¹·m⁻²): 40 W over π·A.
pub const LAMP_SIDE: f64 = 0.5;
/// Height of the area light's emitting face (2 cm under the ceiling).
pub const LAMP_HEIGHT: f64 = 2.48;
/// Radiance of the area light: 40 / (π · 0.25).
pub const LAMP_RADIANCE: f64 = 40.0 / (PI * 0.25);

/// A planar quad (counter-clockwise corners c₀…c₃) cut into nu × nv quads (nu along c₀ → c₁).
#[must_use]
pub fn grid_mesh_nm(c: [[f64; 3]; 4], nu: usize, nv: usize) -> Mesh {
    let (nu, nv) = (nu.max(1), nv.max(1));
    let lerp = |a: [f64; 3], b: [f64; 3], s: f64| {
        [
            a[0] + s * (b[0] - a[0]),
            a[1] + s * (b[1] - a[1]),
            a[2] + s * (b[2] - a[2]),
        ]
    };
    let mut positions = Vec::with_capacity((nu + 1) * (nv + 1));
    for j in 0..=nv {
        let v = j as f64 / nv as f64;
        let (a, b) = (lerp(c[0], c[3], v), lerp(c[1], c[2], v));
        for i in 0..=nu {
            positions.push(lerp(a, b, i as f64 / nu as f64));
        }
    }
    let at = |i: usize, j: usize| (j * (nu + 1) + i) as u32;
    let mut face_indices = Vec::with_capacity(4 * nu * nv);
    for j in 0..nv {
        for i in 0..nu {
            face_indices.extend([at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    Mesh {
        positions,
        face_sizes: vec![4; nu * nv],
        face_indices,
    }
}

/// Cells along a side of length `len` for cells of about `cell` metres (odd, so that the middle
/// of the side is the middle of a cell).
fn cells(len: f64, cell: f64) -> usize {
    let n = (len / cell).round().max(1.0) as usize;
    n | 1
}

/// The six inward-facing surfaces of the room, each its own object: floor, ceiling and the walls
/// at y = 0 ("front"), y = depth ("back"), x = 0 ("left") and x = width ("right").
fn room_surfaces(s: &mut Scene, cell: f64, rho: [[f64; 3]; 6]) {
    let [w, d, h] = ROOM_SIZE;
    let (nw, nd, nh) = (cells(w, cell), cells(d, cell), cells(h, cell));
    let surfaces: [(&str, [[f64; 3]; 4], usize, usize); 6] = [
        (
            "floor",
            [[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, d, 0.0], [0.0, d, 0.0]],
            nw,
            nd,
        ),
        (
            "ceiling",
            [[0.0, 0.0, h], [0.0, d, h], [w, d, h], [w, 0.0, h]],
            nd,
            nw,
        ),
        (
            "front",
            [[0.0, 0.0, 0.0], [0.0, 0.0, h], [w, 0.0, h], [w, 0.0, 0.0]],
            nh,
            nw,
        ),
        (
            "back",
            [[0.0, d, 0.0], [w, d, 0.0], [w, d, h], [0.0, d, h]],
            nw,
            nh,
        ),
        (
            "left",
            [[0.0, 0.0, 0.0], [0.0, d, 0.0], [0.0, d, h], [0.0, 0.0, h]],
            nd,
            nh,
        ),
        (
            "right",
            [[w, 0.0, 0.0], [w, 0.0, h], [w, d, h], [w, d, 0.0]],
            nh,
            nd,
        ),
    ];
    for (i, (name, c, nu, nv)) in surfaces.into_iter().enumerate() {
        s.add_object(
            name,
            grid_mesh_nm(c, nu, nv),
            rho[i],
            [0.0; 3],
            vec![IDENTITY],
        );
    }
}

/// The square area light, a one-sided quad facing down (−z) at [`LAMP_HEIGHT`], centred at
/// (cx, cy).
fn lamp(s: &mut Scene, cx: f64, cy: f64, radiance: f64) {
    let a = 0.5 * LAMP_SIDE;
    let z = LAMP_HEIGHT;
    let mesh = crate::scenes::quad_mesh([
        [cx - a, cy - a, z],
        [cx - a, cy + a, z],
        [cx + a, cy + a, z],
        [cx + a, cy - a, z],
    ]);
    s.add_object("area_light", mesh, [0.0; 3], [radiance; 3], vec![IDENTITY]);
}

/// The isolated clustering case (module docs): black walls and ceiling, a ρ = 0.5 floor, the
/// area light centred over the floor; cells of about 0.2 m (1 442 faces). Radiance on the floor
/// straight under the light's centre: ρ·Lₑ·F, F = 4·F_corner(a/2, a/2, h) with a = 0.5 m and
/// h = 2.48 m ([`lamp_room_centre_radiance`]).
#[must_use]
pub fn lamp_room(frames: usize) -> Scene {
    let mut s = Scene::new(1, frames.max(1), 24.0);
    let black = [0.0; 3];
    room_surfaces(&mut s, 0.2, [[0.5; 3], black, black, black, black, black]);
    let [w, d, _] = ROOM_SIZE;
    lamp(&mut s, 0.5 * w, 0.5 * d, LAMP_RADIANCE);
    s
}

/// Form factor from a point to a parallel rectangle a × b whose corner lies straight above it at
/// height h (Howell's catalogue; notes/theory.md §1.1).
#[must_use]
pub fn corner_factor(a: f64, b: f64, h: f64) -> f64 {
    let (x, y) = (a / h, b / h);
    let (sx, sy) = ((1.0 + x * x).sqrt(), (1.0 + y * y).sqrt());
    (x / sx * (y / sx).atan() + y / sy * (x / sy).atan()) / (2.0 * PI)
}

/// The closed form of [`lamp_room`]: radiance of the floor straight under the light's centre.
#[must_use]
pub fn lamp_room_centre_radiance() -> f64 {
    let a = 0.5 * LAMP_SIDE;
    0.5 * LAMP_RADIANCE * 4.0 * corner_factor(a, a, LAMP_HEIGHT)
}

fn rotation_z_at(angle: f64, t: [f64; 3]) -> Matrix4 {
    let (s, c) = angle.sin_cos();
    [
        [c, -s, 0.0, t[0]],
        [s, c, 0.0, t[1]],
        [0.0, 0.0, 1.0, t[2]],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// A box [−hx, hx] × [−hy, hy] × [0, hz] with each side cut into cells of about `cell` metres,
/// normals pointing out.
fn box_grid(hx: f64, hy: f64, hz: f64, cell: f64) -> Mesh {
    let (nx, ny, nz) = (
        cells(2.0 * hx, cell),
        cells(2.0 * hy, cell),
        cells(hz, cell),
    );
    let sides: [([[f64; 3]; 4], usize, usize); 6] = [
        // −z (bottom), +z (top)
        (
            [
                [-hx, -hy, 0.0],
                [-hx, hy, 0.0],
                [hx, hy, 0.0],
                [hx, -hy, 0.0],
            ],
            ny,
            nx,
        ),
        (
            [[-hx, -hy, hz], [hx, -hy, hz], [hx, hy, hz], [-hx, hy, hz]],
            nx,
            ny,
        ),
        // −y, +y
        (
            [
                [-hx, -hy, 0.0],
                [hx, -hy, 0.0],
                [hx, -hy, hz],
                [-hx, -hy, hz],
            ],
            nx,
            nz,
        ),
        (
            [[-hx, hy, 0.0], [-hx, hy, hz], [hx, hy, hz], [hx, hy, 0.0]],
            nz,
            nx,
        ),
        // −x, +x
        (
            [
                [-hx, -hy, 0.0],
                [-hx, -hy, hz],
                [-hx, hy, hz],
                [-hx, hy, 0.0],
            ],
            nz,
            ny,
        ),
        (
            [[hx, -hy, 0.0], [hx, hy, 0.0], [hx, hy, hz], [hx, -hy, hz]],
            ny,
            nz,
        ),
    ];
    let mut out = Mesh {
        positions: Vec::new(),
        face_sizes: Vec::new(),
        face_indices: Vec::new(),
    };
    for (c, nu, nv) in sides {
        let m = grid_mesh_nm(c, nu, nv);
        let base = out.positions.len() as u32;
        out.positions.extend(m.positions);
        out.face_sizes.extend(m.face_sizes);
        out.face_indices
            .extend(m.face_indices.iter().map(|i| i + base));
    }
    out
}

/// The room as an artist would light it (module docs), `frames` frames at 24 fps: a red left
/// wall, a green right wall, the others light grey, a 0.6 m box that slides 1.6 m along x and
/// turns a quarter turn, a static 0.3 m pillar, the area light over the room's middle, a spot
/// light on the left wall sweeping the back wall, and a 0.6 × 0.4 m emissive panel 1 cm in front
/// of the right wall. Cells of about `cell` metres (0.2 gives ≈ 1 700 faces).
#[must_use]
pub fn lit_room(frames: usize, cell: f64) -> Scene {
    let frames = frames.max(1);
    let mut s = Scene::new(1, frames, 24.0);
    let grey = [0.7; 3];
    room_surfaces(
        &mut s,
        cell,
        [
            grey,
            [0.75; 3],
            grey,
            grey,
            [0.65, 0.12, 0.1],
            [0.14, 0.5, 0.12],
        ],
    );
    let [w, d, h] = ROOM_SIZE;
    lamp(&mut s, 0.5 * w, 0.5 * d, LAMP_RADIANCE);
    let u = |f: usize| {
        if frames > 1 {
            f as f64 / (frames - 1) as f64
        } else {
            0.0
        }
    };
    let path: Vec<Matrix4> = (0..frames)
        .map(|f| rotation_z_at(0.5 * PI * u(f), [1.0 + 1.6 * u(f), 1.2, 0.0]))
        .collect();
    s.add_object(
        "box",
        box_grid(0.3, 0.3, 0.6, cell),
        [0.6, 0.55, 0.45],
        [0.0; 3],
        path,
    );
    s.add_object(
        "pillar",
        box_grid(0.15, 0.15, h, cell),
        [0.6; 3],
        [0.0; 3],
        vec![crate::scene::translation(3.2, 2.4, 0.0)],
    );
    // The panel: 0.6 m along y, 0.4 m high, facing −x, 1 cm in front of the right wall.
    let x = w - 0.01;
    let panel = grid_mesh_nm(
        [[x, 1.2, 1.0], [x, 1.2, 1.4], [x, 1.8, 1.4], [x, 1.8, 1.0]],
        2,
        3,
    );
    s.add_object("panel", panel, [0.0; 3], [6.0, 5.0, 4.0], vec![IDENTITY]);
    let direction: Vec<[f64; 3]> = (0..frames)
        .map(|f| {
            let a = -0.6 + 1.2 * u(f);
            let v = [a.cos(), a.sin() + 0.8, -0.35];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / n, v[1] / n, v[2] / n]
        })
        .collect();
    s.add_light(Light {
        name: "spot".into(),
        radius: 0.0,
        kind: LightKind::Spot {
            cone_angle: 40f64.to_radians(),
            blend: 0.2,
        },
        position: vec![[0.3, 0.4, 2.2]],
        direction,
        color: vec![[1.0, 0.95, 0.85]],
        intensity: vec![80.0],
    });
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rooms_are_valid_and_large_enough_to_cluster() {
        let s = lamp_room(1);
        s.validate().expect("valid");
        assert!(s.face_count() > 1400, "{} faces", s.face_count());
        let r = lit_room(24, 0.2);
        r.validate().expect("valid");
        assert!(r.face_count() > 1500, "{} faces", r.face_count());
        // The closed form of the issue: 0.3251 under the light's centre.
        assert!((lamp_room_centre_radiance() - 0.3251).abs() < 5e-4);
    }
}
