//! Small mesh builders and f64 transform helpers for the larger built-in scenes (SHELF, ROBOTS).
//!
//! Every builder cuts its surfaces into cells of about `e` metres on a side (the target edge),
//! keeping each quad's aspect ratio at most [`MAX_ASPECT`], so the polygon count of a scene grows
//! like 1/e² — halving e² doubles it. Faces are counter-clockwise seen from outside.

use crate::scene::{apply, translation, Matrix4, Mesh, Object};
use std::f64::consts::PI;

/// Largest side ratio of a cell the builders make (thin strips get more cells along them).
pub const MAX_ASPECT: f64 = 4.0;

/// Row-major product a·b of two affine matrices (f64).
#[must_use]
pub fn mul(a: &Matrix4, b: &Matrix4) -> Matrix4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            m[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// Rotation by `angle` (radians, right-handed) about the x axis.
#[must_use]
pub fn rot_x(angle: f64) -> Matrix4 {
    let (s, c) = angle.sin_cos();
    [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, c, -s, 0.0],
        [0.0, s, c, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Rotation by `angle` (radians, right-handed) about the z axis.
#[must_use]
pub fn rot_z(angle: f64) -> Matrix4 {
    let (s, c) = angle.sin_cos();
    [
        [c, -s, 0.0, 0.0],
        [s, c, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// The rotation `r` applied about the point `p` instead of the origin: T(p)·r·T(−p).
#[must_use]
pub fn about(p: [f64; 3], r: &Matrix4) -> Matrix4 {
    mul(
        &mul(&translation(p[0], p[1], p[2]), r),
        &translation(-p[0], -p[1], -p[2]),
    )
}

/// Cells along two sides a and b for a target edge e: about a/e × b/e, aspect ≤ [`MAX_ASPECT`].
#[must_use]
pub fn cell_counts(a: f64, b: f64, e: f64) -> (usize, usize) {
    let mut na = ((a / e).round() as usize).max(1);
    let mut nb = ((b / e).round() as usize).max(1);
    if a / na as f64 > MAX_ASPECT * b / nb as f64 {
        na = (a / (MAX_ASPECT * b / nb as f64)).ceil() as usize;
    }
    if b / nb as f64 > MAX_ASPECT * a / na as f64 {
        nb = (b / (MAX_ASPECT * a / na as f64)).ceil() as usize;
    }
    (na, nb)
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Which faces of a box to build: −x, +x, −y, +y, −z, +z.
#[derive(Debug, Clone, Copy)]
pub struct Sides(pub [bool; 6]);

impl Sides {
    /// All six faces.
    pub const ALL: Sides = Sides([true; 6]);
    /// All but the bottom (−z), for things standing on the floor.
    pub const NO_BOTTOM: Sides = Sides([true, true, true, true, false, true]);
}

/// Accumulates faces with a reflectance each, in one object space.
#[derive(Debug, Clone, Default)]
pub struct MeshBuilder {
    mesh: Mesh,
    rho: Vec<[f64; 3]>,
}

impl MeshBuilder {
    /// An empty builder.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    fn vertex(&mut self, m: &Matrix4, p: [f64; 3]) -> u32 {
        self.mesh.positions.push(apply(m, p));
        (self.mesh.positions.len() - 1) as u32
    }

    fn face(&mut self, idx: &[u32], rho: [f64; 3]) {
        self.mesh.face_sizes.push(idx.len() as u32);
        self.mesh.face_indices.extend_from_slice(idx);
        self.rho.push(rho);
    }

    /// The parallelogram o + s·u + t·v (s, t ∈ [0, 1]) placed by `m`, cut into nu × nv quads,
    /// facing the side u × v points to.
    pub fn grid(
        &mut self,
        m: &Matrix4,
        o: [f64; 3],
        u: [f64; 3],
        v: [f64; 3],
        (nu, nv): (usize, usize),
        rho: [f64; 3],
    ) {
        let first = self.mesh.positions.len() as u32;
        for j in 0..=nv {
            for i in 0..=nu {
                let p = add(
                    o,
                    add(
                        scale(u, i as f64 / nu as f64),
                        scale(v, j as f64 / nv as f64),
                    ),
                );
                self.vertex(m, p);
            }
        }
        let at = |i: usize, j: usize| first + (j * (nu + 1) + i) as u32;
        for j in 0..nv {
            for i in 0..nu {
                self.face(
                    &[at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)],
                    rho,
                );
            }
        }
    }

    /// A parallelogram (as [`Self::grid`]) cut into cells of about e on a side.
    pub fn panel(
        &mut self,
        m: &Matrix4,
        o: [f64; 3],
        u: [f64; 3],
        v: [f64; 3],
        e: f64,
        rho: [f64; 3],
    ) {
        let n = cell_counts(norm(u), norm(v), e);
        self.grid(m, o, u, v, n, rho);
    }

    /// The axis-aligned box [lo, hi] placed by `m`, faces cut into cells of about e, normals
    /// out (or in, for a room seen from inside).
    pub fn cuboid(
        &mut self,
        m: &Matrix4,
        lo: [f64; 3],
        hi: [f64; 3],
        e: f64,
        sides: Sides,
        inward: bool,
        rho: [f64; 3],
    ) {
        let [x0, y0, z0] = lo;
        let [x1, y1, z1] = hi;
        let (dx, dy, dz) = (
            [x1 - x0, 0.0, 0.0],
            [0.0, y1 - y0, 0.0],
            [0.0, 0.0, z1 - z0],
        );
        // (origin, u, v) with u × v pointing out of the box.
        let faces = [
            ([x0, y0, z0], dz, dy),
            ([x1, y0, z0], dy, dz),
            ([x0, y0, z0], dx, dz),
            ([x0, y1, z0], dz, dx),
            ([x0, y0, z0], dy, dx),
            ([x0, y0, z1], dx, dy),
        ];
        for (k, (o, u, v)) in faces.into_iter().enumerate() {
            if sides.0[k] {
                if inward {
                    self.panel(m, o, v, u, e, rho);
                } else {
                    self.panel(m, o, u, v, e, rho);
                }
            }
        }
    }

    /// A disk of radius r in the z = 0 plane placed by `m`, facing +z (or −z): rings of quads about
    /// e wide, each ring with as many sectors as its circumference needs, a fan in the middle.
    pub fn disk(&mut self, m: &Matrix4, r: f64, e: f64, up: bool, rho: [f64; 3]) {
        let rings = ((r / e).round() as usize).max(1);
        let sectors = |k: usize| -> usize {
            ((2.0 * PI * r * k as f64 / rings as f64 / e).round() as usize).max(6)
        };
        let ring_point = |k: usize, i: usize, n: usize| {
            let rk = r * k as f64 / rings as f64;
            let a = 2.0 * PI * i as f64 / n as f64;
            [rk * a.cos(), rk * a.sin(), 0.0]
        };
        let centre = self.vertex(m, [0.0; 3]);
        let n1 = sectors(1);
        for i in 0..n1 {
            let a = self.vertex(m, ring_point(1, i, n1));
            let b = self.vertex(m, ring_point(1, i + 1, n1));
            let f = if up { [centre, a, b] } else { [centre, b, a] };
            self.face(&f, rho);
        }
        for k in 2..=rings {
            let n = sectors(k);
            for i in 0..n {
                // The inner edge follows this ring's sectors too (a non-conforming join is fine
                // for radiosity: faces are independent).
                let p = [
                    self.vertex(m, ring_point(k - 1, i, n)),
                    self.vertex(m, ring_point(k, i, n)),
                    self.vertex(m, ring_point(k, i + 1, n)),
                    self.vertex(m, ring_point(k - 1, i + 1, n)),
                ];
                if up {
                    self.face(&p, rho);
                } else {
                    self.face(&[p[0], p[3], p[2], p[1]], rho);
                }
            }
        }
    }

    /// A cylinder of radius r along +z from z = 0 to z = h placed by `m`, side cut into cells of
    /// about e, with the bottom and/or top cap.
    pub fn cylinder(
        &mut self,
        m: &Matrix4,
        r: f64,
        h: f64,
        e: f64,
        (bottom, top): (bool, bool),
        rho: [f64; 3],
    ) {
        let (na, nh) = cell_counts(2.0 * PI * r, h, e);
        let na = na.max(8);
        let first = self.mesh.positions.len() as u32;
        for j in 0..=nh {
            for i in 0..na {
                let a = 2.0 * PI * i as f64 / na as f64;
                self.vertex(m, [r * a.cos(), r * a.sin(), h * j as f64 / nh as f64]);
            }
        }
        let at = |i: usize, j: usize| first + (j * na + i % na) as u32;
        for j in 0..nh {
            for i in 0..na {
                self.face(
                    &[at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)],
                    rho,
                );
            }
        }
        if bottom {
            self.disk(m, r, e, false, rho);
        }
        if top {
            self.disk(&mul(m, &translation(0.0, 0.0, h)), r, e, true, rho);
        }
    }

    /// A sphere of radius r about `c` placed by `m`: a cube whose six faces, cut into n × n cells
    /// (edges of about e on the sphere), are pushed out onto the sphere — quads only, no poles.
    pub fn sphere(&mut self, m: &Matrix4, c: [f64; 3], r: f64, e: f64, rho: [f64; 3]) {
        let n = ((0.5 * PI * r / e).round() as usize).max(2);
        let (x, y, z) = ([2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]);
        // Cube faces of [-1, 1]³: (origin, u, v) with u × v outward.
        let faces = [
            ([-1.0, -1.0, -1.0], z, y),
            ([1.0, -1.0, -1.0], y, z),
            ([-1.0, -1.0, -1.0], x, z),
            ([-1.0, 1.0, -1.0], z, x),
            ([-1.0, -1.0, -1.0], y, x),
            ([-1.0, -1.0, 1.0], x, y),
        ];
        for (o, u, v) in faces {
            let first = self.mesh.positions.len() as u32;
            for j in 0..=n {
                for i in 0..=n {
                    // Equal angles rather than equal lengths on the cube: more even cells.
                    let s = (0.25 * PI * (2.0 * i as f64 / n as f64 - 1.0)).tan();
                    let t = (0.25 * PI * (2.0 * j as f64 / n as f64 - 1.0)).tan();
                    let q = add(add(o, scale(u, 0.5 * (s + 1.0))), scale(v, 0.5 * (t + 1.0)));
                    let l = norm(q);
                    self.vertex(m, add(c, scale(q, r / l)));
                }
            }
            let at = |i: usize, j: usize| first + (j * (n + 1) + i) as u32;
            for j in 0..n {
                for i in 0..n {
                    self.face(
                        &[at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)],
                        rho,
                    );
                }
            }
        }
    }

    /// The accumulated faces as an object with emission `le` on every face and the given motion.
    #[must_use]
    pub fn into_object(
        self,
        name: impl Into<String>,
        le: [f64; 3],
        world_from_object: Vec<Matrix4>,
    ) -> Object {
        let n = self.rho.len();
        Object {
            name: name.into(),
            mesh: self.mesh,
            reflectance: self.rho,
            emission: vec![le; n],
            emission_scale: Vec::new(),
            world_from_object,
            shown_reflectance: Vec::new(),
            two_sided: false,
            flip_normals: false,
            occludes: true,
        }
    }
}

/// Worst side ratio over a mesh's faces (longest edge over shortest edge, per face), for tests.
#[cfg(test)]
#[must_use]
pub fn worst_aspect(mesh: &Mesh) -> f64 {
    let mut worst: f64 = 1.0;
    let mut off = 0usize;
    for &n in &mesh.face_sizes {
        let idx = &mesh.face_indices[off..off + n as usize];
        off += n as usize;
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for k in 0..idx.len() {
            let a = mesh.positions[idx[k] as usize];
            let b = mesh.positions[idx[(k + 1) % idx.len()] as usize];
            let l = norm([b[0] - a[0], b[1] - a[1], b[2] - a[2]]);
            lo = lo.min(l);
            hi = hi.max(l);
        }
        worst = worst.max(hi / lo);
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{polygon_area, IDENTITY};

    fn area(b: &MeshBuilder) -> f64 {
        let mut off = 0usize;
        let mut a = 0.0;
        for &n in &b.mesh.face_sizes {
            let pts: Vec<[f64; 3]> = b.mesh.face_indices[off..off + n as usize]
                .iter()
                .map(|&i| b.mesh.positions[i as usize])
                .collect();
            off += n as usize;
            a += polygon_area(&pts);
        }
        a
    }

    #[test]
    fn builders_cover_the_right_areas_with_reasonable_cells() {
        let mut b = MeshBuilder::new();
        b.cuboid(
            &IDENTITY,
            [0.0; 3],
            [1.0, 0.02, 0.5],
            0.1,
            Sides::ALL,
            false,
            [0.5; 3],
        );
        let want = 2.0 * (0.02 + 0.5 * 0.02 + 0.5);
        assert!((area(&b) - want).abs() < 1e-9, "box area {}", area(&b));
        assert!(worst_aspect(&b.mesh) <= MAX_ASPECT + 1e-9);

        let mut s = MeshBuilder::new();
        s.sphere(&IDENTITY, [0.0; 3], 1.0, 0.1, [0.5; 3]);
        let a = area(&s);
        assert!((a - 4.0 * PI).abs() < 0.01 * 4.0 * PI, "sphere area {a}");
        assert!(worst_aspect(&s.mesh) < 2.0);

        let mut c = MeshBuilder::new();
        c.cylinder(&IDENTITY, 0.5, 1.0, 0.05, (true, true), [0.5; 3]);
        let want = 2.0 * PI * 0.5 + 2.0 * PI * 0.25;
        assert!((area(&c) - want).abs() < 0.01 * want, "cylinder area");
        assert!(worst_aspect(&c.mesh) < 3.5, "{}", worst_aspect(&c.mesh));
    }

    #[test]
    fn faces_point_outward() {
        // Outward faces: the signed volume (divergence theorem) is positive.
        let mut b = MeshBuilder::new();
        b.cuboid(
            &IDENTITY,
            [0.0; 3],
            [1.0, 2.0, 3.0],
            0.5,
            Sides::ALL,
            false,
            [0.5; 3],
        );
        b.sphere(&IDENTITY, [5.0, 0.0, 0.0], 1.0, 0.2, [0.5; 3]);
        b.cylinder(
            &translation(0.0, 5.0, 0.0),
            0.5,
            1.0,
            0.1,
            (true, true),
            [0.5; 3],
        );
        let mut vol = 0.0;
        let mut off = 0usize;
        let m = &b.mesh;
        for &n in &m.face_sizes {
            let idx = &m.face_indices[off..off + n as usize];
            off += n as usize;
            let p0 = m.positions[idx[0] as usize];
            for k in 1..idx.len() - 1 {
                let (a, c) = (
                    m.positions[idx[k] as usize],
                    m.positions[idx[k + 1] as usize],
                );
                vol += (p0[0] * (a[1] * c[2] - a[2] * c[1]) - p0[1] * (a[0] * c[2] - a[2] * c[0])
                    + p0[2] * (a[0] * c[1] - a[1] * c[0]))
                    / 6.0;
            }
        }
        let want = 6.0 + 4.0 / 3.0 * PI + PI * 0.25;
        assert!((vol - want).abs() < 0.03 * want, "volume {vol} vs {want}");
    }
}
