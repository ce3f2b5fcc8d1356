//! Patches (input faces), their sub-regions (the spatial part of a space-time element), world
//! placement at a time t, sample points, and the analytic point-to-polygon form factor.
//!
//! A triangle face is parametrised as p(u, v) = p₀ + u(p₁ − p₀) + v(p₂ − p₀) on u, v ≥ 0,
//! u + v ≤ 1; a quad as the bilinear patch p(u, v) = (1−u)(1−v)p₀ + u(1−v)p₁ + uv p₂ + (1−u)v p₃
//! on [0, 1]². A region is a sub-triangle (three parameter points) or a sub-rectangle of that
//! parameter domain; a 4-way split halves its edges.

use crate::quadrature::Rule2;
use glam::{DAffine3, DVec3};

/// The spatial support of an element: a part of one input face, in face parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Region {
    /// Sub-triangle of a triangle face: its three corners in face parameters (u, v).
    Tri([[f64; 2]; 3]),
    /// Sub-rectangle [u0, u1] × [v0, v1] of a quad face.
    Quad {
        /// Lower u.
        u0: f64,
        /// Upper u.
        u1: f64,
        /// Lower v.
        v0: f64,
        /// Upper v.
        v1: f64,
    },
}

impl Region {
    /// The whole face.
    #[must_use]
    pub fn whole(corners: usize) -> Region {
        if corners == 3 {
            Region::Tri([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        } else {
            Region::Quad {
                u0: 0.0,
                u1: 1.0,
                v0: 0.0,
                v1: 1.0,
            }
        }
    }

    /// Map local coordinates (a, b) of the region's reference domain (unit triangle for `Tri`,
    /// unit square for `Quad`) to face parameters.
    #[must_use]
    pub fn to_face(&self, a: f64, b: f64) -> [f64; 2] {
        match *self {
            Region::Tri(c) => [
                c[0][0] + a * (c[1][0] - c[0][0]) + b * (c[2][0] - c[0][0]),
                c[0][1] + a * (c[1][1] - c[0][1]) + b * (c[2][1] - c[0][1]),
            ],
            Region::Quad { u0, u1, v0, v1 } => [u0 + a * (u1 - u0), v0 + b * (v1 - v0)],
        }
    }

    /// Corners of the region in face parameters (3 or 4, counter-clockwise like the face).
    #[must_use]
    pub fn corners(&self) -> Vec<[f64; 2]> {
        let (c, n) = self.corner_array();
        c[..n].to_vec()
    }

    /// Corners of the region in face parameters without allocating: the array and how many of
    /// its entries are used (3 or 4), in the order of [`Region::corners`].
    #[must_use]
    pub fn corner_array(&self) -> ([[f64; 2]; 4], usize) {
        match *self {
            Region::Tri(c) => ([c[0], c[1], c[2], [0.0, 0.0]], 3),
            Region::Quad { u0, u1, v0, v1 } => ([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], 4),
        }
    }

    /// The four children of a 4-way split, in a fixed order.
    #[must_use]
    pub fn split4(&self) -> [Region; 4] {
        match *self {
            Region::Tri(c) => {
                let m = |i: usize, j: usize| [(c[i][0] + c[j][0]) / 2.0, (c[i][1] + c[j][1]) / 2.0];
                let (m01, m12, m20) = (m(0, 1), m(1, 2), m(2, 0));
                [
                    Region::Tri([c[0], m01, m20]),
                    Region::Tri([m01, c[1], m12]),
                    Region::Tri([m20, m12, c[2]]),
                    Region::Tri([m12, m20, m01]),
                ]
            }
            Region::Quad { u0, u1, v0, v1 } => {
                let (um, vm) = ((u0 + u1) / 2.0, (v0 + v1) / 2.0);
                [
                    Region::Quad {
                        u0,
                        u1: um,
                        v0,
                        v1: vm,
                    },
                    Region::Quad {
                        u0: um,
                        u1,
                        v0,
                        v1: vm,
                    },
                    Region::Quad {
                        u0: um,
                        u1,
                        v0: vm,
                        v1,
                    },
                    Region::Quad {
                        u0,
                        u1: um,
                        v0: vm,
                        v1,
                    },
                ]
            }
        }
    }

    /// The region's centre (centroid) in face parameters.
    #[must_use]
    pub fn centre(&self) -> [f64; 2] {
        if self.is_tri() {
            self.to_face(1.0 / 3.0, 1.0 / 3.0)
        } else {
            self.to_face(0.5, 0.5)
        }
    }

    /// Local coordinates (a, b) of face parameters `p` in the region's reference domain: the
    /// inverse of [`Region::to_face`].
    #[must_use]
    pub fn to_local(&self, p: [f64; 2]) -> [f64; 2] {
        match *self {
            Region::Tri(c) => {
                let (x0, y0) = (c[1][0] - c[0][0], c[1][1] - c[0][1]);
                let (x1, y1) = (c[2][0] - c[0][0], c[2][1] - c[0][1]);
                let det = x0 * y1 - x1 * y0;
                let (px, py) = (p[0] - c[0][0], p[1] - c[0][1]);
                [(px * y1 - x1 * py) / det, (x0 * py - px * y0) / det]
            }
            Region::Quad { u0, u1, v0, v1 } => [(p[0] - u0) / (u1 - u0), (p[1] - v0) / (v1 - v0)],
        }
    }

    /// How far inside the region a face-parameter point lies (≥ 0 inside; larger is deeper).
    #[must_use]
    pub fn inside_margin(&self, p: [f64; 2]) -> f64 {
        match *self {
            Region::Tri(_) => {
                let [a, b] = self.to_local(p);
                a.min(b).min(1.0 - a - b)
            }
            Region::Quad { u0, u1, v0, v1 } => {
                let su = ((p[0] - u0) / (u1 - u0)).min((u1 - p[0]) / (u1 - u0));
                let sv = ((p[1] - v0) / (v1 - v0)).min((v1 - p[1]) / (v1 - v0));
                su.min(sv)
            }
        }
    }

    /// Whether this is a triangle region.
    #[must_use]
    pub fn is_tri(&self) -> bool {
        matches!(self, Region::Tri(_))
    }
}

/// One input face: its object, index and object-space corners.
#[derive(Debug, Clone)]
pub struct Patch {
    /// Object index in the scene.
    pub object: u32,
    /// Face index in the object's mesh.
    pub face: u32,
    /// Index of the object's motion in the solver's motion table.
    pub motion: u32,
    /// Object-space corners (3 or 4 used).
    pub corners: [DVec3; 4],
    /// Number of corners, 3 or 4.
    pub n: u8,
    /// Diffuse reflectance per channel: what carries light.
    pub rho: [f64; 3],
    /// Reflectance the output shows per channel ([`crate::scene::Object::shown_reflectance`]).
    pub shown: [f64; 3],
    /// Emitted radiance per channel (before the object's emission scale).
    pub emission: [f64; 3],
    /// Emits and receives on both sides.
    pub two_sided: bool,
    /// The face's front is the back of its counter-clockwise winding
    /// ([`crate::scene::Object::front_reversed`]: a mirroring transform or `flip_normals`):
    /// [`Patch::place`] then gives the opposite normal, in object space as in the world.
    pub flipped: bool,
}

/// A face placed in the world at one time.
#[derive(Debug, Clone, Copy)]
pub struct PlacedFace {
    /// World corners.
    pub p: [DVec3; 4],
    /// Number of corners.
    pub n: u8,
    /// Unit normal.
    pub normal: DVec3,
}

impl Patch {
    /// World placement of the face under `world_from_object`. The normal is the right-hand
    /// normal of the placed corners, reversed for a [`Patch::flipped`] face: under a mirroring
    /// transform the placed winding is reversed, and the flag turns the normal back to where
    /// the object-space normal points, M⁻ᵀn (as Blender shades a mirrored object).
    #[must_use]
    pub fn place(&self, world_from_object: &DAffine3) -> PlacedFace {
        let mut p = [DVec3::ZERO; 4];
        for i in 0..self.n as usize {
            p[i] = world_from_object.transform_point3(self.corners[i]);
        }
        let normal = if self.n == 3 {
            (p[1] - p[0]).cross(p[2] - p[0])
        } else {
            (p[2] - p[0]).cross(p[3] - p[1])
        }
        .normalize_or_zero();
        let normal = if self.flipped { -normal } else { normal };
        PlacedFace {
            p,
            n: self.n,
            normal,
        }
    }

    /// Object-space area of the whole face.
    #[must_use]
    pub fn object_area(&self) -> f64 {
        let pf = self.place(&DAffine3::IDENTITY);
        pf.region_area(&Region::whole(self.n as usize))
    }
}

impl PlacedFace {
    /// World point at face parameters (u, v).
    #[must_use]
    pub fn point(&self, uv: [f64; 2]) -> DVec3 {
        let [u, v] = uv;
        if self.n == 3 {
            self.p[0] + u * (self.p[1] - self.p[0]) + v * (self.p[2] - self.p[0])
        } else {
            (1.0 - u) * (1.0 - v) * self.p[0]
                + u * (1.0 - v) * self.p[1]
                + u * v * self.p[2]
                + (1.0 - u) * v * self.p[3]
        }
    }

    /// World polygon of a region (straight edges: exact for triangles and planar quads).
    #[must_use]
    pub fn polygon(&self, region: &Region) -> ([DVec3; 4], usize) {
        let mut out = [DVec3::ZERO; 4];
        let (c, n) = region.corner_array();
        for (o, uv) in out.iter_mut().zip(&c[..n]) {
            *o = self.point(*uv);
        }
        (out, n)
    }

    /// Corner mean of a region's world polygon, x̄ = (1/n) Σᵢ pᵢ (the point that cluster
    /// transfers use for a member face, seed §3.5).
    #[must_use]
    pub fn centroid(&self, region: &Region) -> DVec3 {
        let (p, n) = self.polygon(region);
        p[..n].iter().copied().sum::<DVec3>() / n as f64
    }

    /// World area of a region.
    #[must_use]
    pub fn region_area(&self, region: &Region) -> f64 {
        let (p, n) = self.polygon(region);
        let mut s = DVec3::ZERO;
        for i in 1..n - 1 {
            s += (p[i] - p[0]).cross(p[i + 1] - p[0]);
        }
        0.5 * s.length()
    }

    /// World sample points of a rule over a region (weights are the rule's, summing to 1).
    pub fn sample_points<'a>(
        &'a self,
        region: &'a Region,
        rule: &'a Rule2,
    ) -> impl Iterator<Item = (DVec3, f64)> + 'a {
        rule.points
            .iter()
            .zip(&rule.weights)
            .map(move |(ab, w)| (self.point(region.to_face(ab[0], ab[1])), *w))
    }
}

/// The part of a convex polygon in front of the plane through x with normal n, n·(y − x) ≥ 0,
/// when the plane cuts it (some vertex strictly in front and some strictly behind); `None`
/// when the polygon lies on one side. A receiver point sees only that part of an emitter, so
/// visibility sampled on the whole polygon can miss it entirely: a box standing on a large
/// floor element sees the strip of floor in front of each side face, and all of the floor
/// element's Gauss points may lie behind the face.
#[must_use]
pub fn front_part(poly: &[DVec3], x: DVec3, n: DVec3) -> Option<Vec<DVec3>> {
    // Vertices within 1e-9 of the polygon's size of the plane count as on it: a wall's plane
    // through the floor's edge must not "cut" the floor by rounding (far from the origin,
    // n·(p − x) of such a vertex is ±1e-12 rather than 0).
    let first = *poly.first()?;
    let size = poly
        .iter()
        .map(|p| (*p - first).length())
        .fold(0.0, f64::max);
    let tol = 1e-9 * size;
    let front = poly.iter().any(|p| n.dot(*p - x) > tol);
    let behind = poly.iter().any(|p| n.dot(*p - x) < -tol);
    if !(front && behind) {
        return None;
    }
    let mut out = Vec::with_capacity(poly.len() + 1);
    clip_to_halfspace(poly, x, n, &mut out);
    (out.len() >= 3).then_some(out)
}

/// Sample points of a convex polygon from a triangle rule applied to each triangle of its fan
/// (p₀, pᵢ, pᵢ₊₁), with weights w·Aᵢ/A so that they sum to 1 over the polygon.
#[must_use]
pub fn polygon_samples(poly: &[DVec3], rule: &Rule2) -> Vec<(DVec3, f64)> {
    let mut out = Vec::with_capacity(rule.points.len() * poly.len().saturating_sub(2));
    let areas: Vec<f64> = (1..poly.len().saturating_sub(1))
        .map(|i| 0.5 * (poly[i] - poly[0]).cross(poly[i + 1] - poly[0]).length())
        .collect();
    let total: f64 = areas.iter().sum();
    if total <= 0.0 || !total.is_finite() {
        return out;
    }
    for (i, a) in areas.iter().enumerate() {
        let (e1, e2) = (poly[i + 1] - poly[0], poly[i + 2] - poly[0]);
        for (uv, w) in rule.points.iter().zip(&rule.weights) {
            out.push((poly[0] + uv[0] * e1 + uv[1] * e2, w * a / total));
        }
    }
    out
}

/// Clip a polygon to the half-space n·(y − x) ≥ 0 (Sutherland–Hodgman). At most 8 vertices out.
fn clip_to_halfspace(poly: &[DVec3], x: DVec3, n: DVec3, out: &mut Vec<DVec3>) {
    out.clear();
    clip_each(poly, x, n, |p| out.push(p));
}

/// The vertices of `poly` clipped to the half-space n·(p − x) ≥ 0 (Sutherland–Hodgman), in
/// order, handed to `emit`.
fn clip_each(poly: &[DVec3], x: DVec3, n: DVec3, mut emit: impl FnMut(DVec3)) {
    let k = poly.len();
    for i in 0..k {
        let a = poly[i];
        let b = poly[(i + 1) % k];
        let da = n.dot(a - x);
        let db = n.dot(b - x);
        if da >= 0.0 {
            emit(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let s = da / (da - db);
            emit(a + s * (b - a));
        }
    }
}

/// Analytic form factor from a differential area at `x` with unit normal `n` to a polygon
/// (Lambert's contour formula, notes/theory.md §1.6):
///
/// F = (1/2π) |Σᵢ γᵢ n·(Rᵢ × Rᵢ₊₁)/|Rᵢ × Rᵢ₊₁||,  Rᵢ = vᵢ − x,  γᵢ = atan2(|Rᵢ × Rᵢ₊₁|, Rᵢ·Rᵢ₊₁).
///
/// The polygon is first clipped to the tangent half-space of x, and it emits only from its front
/// side (`emitter_normal`), unless `two_sided`. Exact for any distance, including adjacent and
/// touching polygons (the r → 0 case where point-to-point quadrature fails, theory §7.1).
#[must_use]
pub fn point_to_polygon(
    x: DVec3,
    n: DVec3,
    poly: &[DVec3],
    emitter_normal: DVec3,
    two_sided: bool,
) -> f64 {
    if poly.len() < 3 {
        return 0.0;
    }
    // A point within rounding (1e-9 of the polygon's size) of the polygon's plane sees it
    // edge-on: no solid angle. Without this, touching coplanar faces (a box standing on a
    // floor, a rug on it) exchanged F = 1 when rounding put x a hair in front of the emitter,
    // and the contour formula below gives 1 for a point inside a polygon in its own plane.
    let size = poly
        .iter()
        .map(|p| (*p - poly[0]).length())
        .fold(0.0, f64::max);
    let tol = 1e-9 * size;
    if !two_sided && emitter_normal.dot(x - poly[0]) <= tol {
        return 0.0;
    }
    // Clipping a k-gon by a half-space leaves at most k + 1 vertices: on the stack for the
    // element polygons (k ≤ 4) and the clipped parts made of them, in a Vec beyond.
    let mut stack = [DVec3::ZERO; 8];
    let mut heap = Vec::new();
    let clipped: &[DVec3] = if poly.len() < stack.len() {
        let mut k = 0;
        clip_each(poly, x, n, |p| {
            stack[k] = p;
            k += 1;
        });
        &stack[..k]
    } else {
        clip_to_halfspace(poly, x, n, &mut heap);
        &heap
    };
    if clipped.len() < 3 || clipped.iter().all(|p| n.dot(*p - x).abs() <= tol) {
        return 0.0;
    }
    let k = clipped.len();
    let mut sum = 0.0;
    for i in 0..k {
        let a = clipped[i] - x;
        let b = clipped[(i + 1) % k] - x;
        let c = a.cross(b);
        let cl = c.length();
        if cl < 1e-300 {
            continue;
        }
        let gamma = cl.atan2(a.dot(b));
        sum += gamma * n.dot(c) / cl;
    }
    (sum / (2.0 * std::f64::consts::PI)).abs().min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(z: f64, facing_down: bool) -> Vec<DVec3> {
        let mut v = vec![
            DVec3::new(0.0, 0.0, z),
            DVec3::new(1.0, 0.0, z),
            DVec3::new(1.0, 1.0, z),
            DVec3::new(0.0, 1.0, z),
        ];
        if facing_down {
            v.reverse();
        }
        v
    }

    /// notes/theory.md §1.1: dA on the normal through one corner of a 1×1 square at distance 1.
    #[test]
    fn corner_point_to_square() {
        let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &square(1.0, true), -DVec3::Z, false);
        assert!((f - 0.138532).abs() < 1e-6, "{f}");
        // Behind the emitter: nothing.
        let f = point_to_polygon(DVec3::ZERO, DVec3::Z, &square(1.0, false), DVec3::Z, false);
        assert_eq!(f, 0.0);
    }

    /// A point inside a polygon lying in its own tangent plane (touching coplanar faces: a box
    /// standing on a floor) sees it edge-on: F = 0, one- or two-sided, also when rounding puts
    /// the point a hair in front (the contour formula alone gives 1 there).
    #[test]
    fn coplanar_polygon_has_no_form_factor() {
        let sq = square(0.0, false);
        for z in [0.0, 1e-17, -1e-17] {
            let x = DVec3::new(0.5, 0.5, z);
            for two in [false, true] {
                for n in [DVec3::Z, -DVec3::Z] {
                    let f = point_to_polygon(x, n, &sq, DVec3::Z, two);
                    assert_eq!(f, 0.0, "z {z} two-sided {two} n {n}");
                }
            }
        }
    }

    #[test]
    fn splits_tile_the_region() {
        for r in [Region::whole(3), Region::whole(4)] {
            let pf = PlacedFace {
                p: [
                    DVec3::ZERO,
                    DVec3::new(2.0, 0.0, 0.0),
                    DVec3::new(2.0, 1.0, 0.0),
                    DVec3::new(0.0, 1.0, 0.0),
                ],
                n: if r.is_tri() { 3 } else { 4 },
                normal: DVec3::Z,
            };
            let a: f64 = r.split4().iter().map(|c| pf.region_area(c)).sum();
            assert!((a - pf.region_area(&r)).abs() < 1e-14);
        }
    }

    /// A plane cutting a unit square at y = 0.3 keeps the 1 × 0.7 part in front; the fan's
    /// samples carry weights summing to 1, lie in that part, and integrate y exactly (the
    /// Duffy rule of order 2 is exact to degree 2 on each triangle): ∫ y dA / A = 0.65.
    #[test]
    fn front_part_and_its_samples() {
        let sq = [
            DVec3::ZERO,
            DVec3::new(1.0, 0.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::new(0.0, 1.0, 0.0),
        ];
        let x = DVec3::new(0.5, 0.3, 0.2);
        let part = front_part(&sq, x, DVec3::Y).expect("the plane cuts the square");
        let samples = polygon_samples(&part, &crate::quadrature::triangle_rule(2));
        let w: f64 = samples.iter().map(|s| s.1).sum();
        assert!((w - 1.0).abs() < 1e-12, "{w}");
        assert!(samples
            .iter()
            .all(|(p, _)| p.y >= 0.3 - 1e-12 && p.y <= 1.0 + 1e-12));
        let mean_y: f64 = samples.iter().map(|(p, w)| w * p.y).sum();
        assert!((mean_y - 0.65).abs() < 1e-12, "{mean_y}");
        // A plane that does not cut the polygon leaves it whole (None).
        assert!(front_part(&sq, DVec3::new(0.0, -0.1, 0.0), DVec3::Y).is_none());
        assert!(front_part(&sq, DVec3::new(0.0, 1.1, 0.0), DVec3::Y).is_none());
        assert!(front_part(&sq, x, DVec3::Z).is_none());
    }
}
