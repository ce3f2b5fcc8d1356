//! Lightmaps: the solution rasterised into texture space, one image per object and frame,
//! and written as EXR image sequences (DESIGN.md §2, "lightmap texels per frame").
//!
//! A [`Plan`] is built once per object from its mesh and per-corner UVs and reused for every
//! frame: it records, for every texel that bilinear filtering can read from inside a face,
//! which face and which face parameters (u, v) it stands for.
//!
//! * **Texel convention.** Texel (i, j) of a W×H map has its centre at UV
//!   ((i + ½)/W, (j + ½)/H); row j = 0 is at v = 0 (Blender's pixel order). EXR files store
//!   the top row (v = 1) first, as image viewers and Blender expect.
//! * **Inside texels**: the texel centre lies in the face's UV polygon. The UV map is affine
//!   on each render triangle (a quad renders as triangles (0,1,2) and (0,2,3)), so the centre
//!   stands for the 3D point with the same barycentric weights on that triangle; for a quad
//!   the face parameters are the inverse of the solver's bilinear map at that point.
//! * **Footprint texels**: bilinear filtering at a point p reads the four texels whose centres
//!   lie within one texel of p along each axis, so a texel must hold a value whenever the open
//!   square of half-size one texel around its centre meets a face. Those whose centre is
//!   outside every face take the value of the nearest point of the nearest such face. With
//!   both, no texel read from inside any face is empty, however thin the face.
//! * **Gutter texels**: `margin` further rings, each the mean of its already filled
//!   8-neighbours (for mip-mapping and for filters wider than bilinear).
//!
//! Radiance is evaluated with [`Solution::radiance_at`] (the leaf under the point at the
//! frame's time), clamped at 0. Frames are rasterised and written in parallel (rayon).

use crate::error::{Error, Result};
use crate::output::{safe_name, Solution};
use crate::scene::{Matrix4, Mesh};
use exr::prelude::*;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// What a texel of a [`Plan`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum TexelKind {
    /// Never read from inside a face; written as 0.
    Empty = 0,
    /// Its centre lies inside a face.
    Inside = 1,
    /// Read by bilinear filtering from inside a face, centre outside every face.
    Footprint = 2,
    /// Gutter fill (dilation by `margin` rings).
    Gutter = 3,
}

/// One texel evaluated from the solution.
#[derive(Debug, Clone, Copy)]
struct Sample {
    texel: u32,
    face: u32,
    uv: [f64; 2],
}

/// Where every texel of one object's lightmap takes its value from (frame-independent).
#[derive(Debug, Clone)]
pub struct Plan {
    width: usize,
    height: usize,
    kind: Vec<TexelKind>,
    samples: Vec<Sample>,
    /// Gutter texels in fill order, with `gutter_src[gutter_start[k]..gutter_start[k+1]]`.
    gutter: Vec<u32>,
    gutter_start: Vec<u32>,
    gutter_src: Vec<u32>,
}

/// Render triangles of a face as corner triples (Blender/Cycles split quads along 0–2).
fn render_triangles(n: u32) -> &'static [[usize; 3]] {
    if n == 4 {
        &[[0, 1, 2], [0, 2, 3]]
    } else {
        &[[0, 1, 2]]
    }
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn cross2(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Barycentric weights of `p` in triangle (a, b, c), or `None` if it is degenerate.
fn barycentric(p: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> Option<[f64; 3]> {
    let det = cross2(sub(b, a), sub(c, a));
    if det.abs() < 1e-300 {
        return None;
    }
    let w1 = cross2(sub(p, a), sub(c, a)) / det;
    let w2 = cross2(sub(b, a), sub(p, a)) / det;
    Some([1.0 - w1 - w2, w1, w2])
}

/// Closest point of segment [a, b] to p: (parameter along it, squared distance).
fn closest_on_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64) {
    let d = sub(b, a);
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2
    } else {
        0.0
    }
    .clamp(0.0, 1.0);
    let q = [a[0] + t * d[0], a[1] + t * d[1]];
    let e = sub(p, q);
    (t, e[0] * e[0] + e[1] * e[1])
}

/// The point of triangle (a, b, c) nearest to p: (barycentric weights, squared distance).
fn closest_on_triangle(p: [f64; 2], t: [[f64; 2]; 3]) -> Option<([f64; 3], f64)> {
    let w = barycentric(p, t[0], t[1], t[2])?;
    if w.iter().all(|&x| x >= -1e-12) {
        return Some((w, 0.0));
    }
    let mut best = ([1.0, 0.0, 0.0], f64::INFINITY);
    for e in 0..3 {
        let (i, j) = (e, (e + 1) % 3);
        let (s, d2) = closest_on_segment(p, t[i], t[j]);
        if d2 < best.1 {
            let mut w = [0.0; 3];
            w[i] = 1.0 - s;
            w[j] = s;
            best = (w, d2);
        }
    }
    Some(best)
}

/// Whether the closed axis-aligned square of half-size `h` centred at `c` meets triangle `t`
/// (separating axis test: the two box axes and the three edge normals).
fn square_meets_triangle(c: [f64; 2], h: f64, t: [[f64; 2]; 3]) -> bool {
    for axis in 0..2 {
        let lo = t.iter().map(|p| p[axis]).fold(f64::INFINITY, f64::min);
        let hi = t.iter().map(|p| p[axis]).fold(f64::NEG_INFINITY, f64::max);
        if lo > c[axis] + h || hi < c[axis] - h {
            return false;
        }
    }
    for e in 0..3 {
        let d = sub(t[(e + 1) % 3], t[e]);
        let n = [-d[1], d[0]];
        let proj = |p: [f64; 2]| n[0] * p[0] + n[1] * p[1];
        let tri: Vec<f64> = t.iter().map(|&p| proj(p)).collect();
        let (tlo, thi) = (
            tri.iter().copied().fold(f64::INFINITY, f64::min),
            tri.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        let r = h * (n[0].abs() + n[1].abs());
        let cp = proj(c);
        if tlo > cp + r || thi < cp - r {
            return false;
        }
    }
    true
}

/// Face parameters of the point with barycentric weights `w` on render triangle `tri` of a
/// face with `n` corners at `q` (object space).
fn face_params(n: u32, q: &[[f64; 3]], tri: [usize; 3], w: [f64; 3]) -> [f64; 2] {
    if n == 3 {
        return [w[1].clamp(0.0, 1.0), w[2].clamp(0.0, 1.0)];
    }
    // Corner parameters of the quad, and the affine guess on the render triangle.
    const C: [[f64; 2]; 4] = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
    let mut st = [0.0; 2];
    let mut x = [0.0; 3];
    for k in 0..3 {
        for a in 0..2 {
            st[a] += w[k] * C[tri[k]][a];
        }
        for a in 0..3 {
            x[a] += w[k] * q[tri[k]][a];
        }
    }
    // Gauss–Newton on the bilinear map B(s, t) = X (exact for parallelograms at once).
    for _ in 0..8 {
        let (s, t) = (st[0], st[1]);
        let mut b = [0.0; 3];
        let mut ds = [0.0; 3];
        let mut dt = [0.0; 3];
        for a in 0..3 {
            let (q0, q1, q2, q3) = (q[0][a], q[1][a], q[2][a], q[3][a]);
            b[a] =
                (1.0 - s) * (1.0 - t) * q0 + s * (1.0 - t) * q1 + s * t * q2 + (1.0 - s) * t * q3;
            ds[a] = (1.0 - t) * (q1 - q0) + t * (q2 - q3);
            dt[a] = (1.0 - s) * (q3 - q0) + s * (q2 - q1);
        }
        let r: Vec<f64> = (0..3).map(|a| x[a] - b[a]).collect();
        let dot = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(a, b)| a * b).sum::<f64>();
        let (a11, a12, a22) = (dot(&ds, &ds), dot(&ds, &dt), dot(&dt, &dt));
        let (g1, g2) = (dot(&ds, &r), dot(&dt, &r));
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-300 {
            break;
        }
        let step = [(a22 * g1 - a12 * g2) / det, (a11 * g2 - a12 * g1) / det];
        st = [
            (st[0] + step[0]).clamp(0.0, 1.0),
            (st[1] + step[1]).clamp(0.0, 1.0),
        ];
        if step[0].abs() + step[1].abs() < 1e-13 {
            break;
        }
    }
    st
}

fn invalid(name: &str, value: impl ToString, reason: &str) -> Error {
    Error::InvalidSettings {
        name: name.to_string(),
        value: value.to_string(),
        reason: reason.to_string(),
    }
}

/// Largest lightmap side accepted.
pub const MAX_RESOLUTION: usize = 16384;

impl Plan {
    /// Build the plan of a `width` × `height` lightmap for `mesh`, whose corner `k` (in
    /// `face_indices` order) has lightmap coordinates `uvs[k]`, with `margin` gutter rings.
    ///
    /// # Errors
    /// [`Error::MismatchedArrays`] when `uvs` does not have one entry per corner or holds a
    /// non-finite value; [`Error::InvalidSettings`] for a size outside 1..=16384 or a margin
    /// above 64.
    pub fn new(
        object: &str,
        mesh: &Mesh,
        uvs: &[[f64; 2]],
        width: usize,
        height: usize,
        margin: usize,
    ) -> Result<Plan> {
        for (name, v) in [("lightmap width", width), ("lightmap height", height)] {
            if v == 0 || v > MAX_RESOLUTION {
                return Err(invalid(name, v, "must be in 1..=16384"));
            }
        }
        if margin > 64 {
            return Err(invalid("lightmap margin", margin, "must be in 0..=64"));
        }
        if uvs.len() != mesh.face_indices.len() {
            return Err(Error::MismatchedArrays {
                object: object.to_string(),
                reason: format!(
                    "{} lightmap UVs given for {} face corners",
                    uvs.len(),
                    mesh.face_indices.len()
                ),
            });
        }
        if let Some(k) = uvs
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(Error::MismatchedArrays {
                object: object.to_string(),
                reason: format!("lightmap UV of corner {k} is not finite"),
            });
        }
        let (w, h) = (width, height);
        // Best candidate per texel: (squared distance in pixels², face, params).
        let mut best: Vec<Option<(f64, u32, [f64; 2])>> = vec![None; w * h];
        let mut offset = 0usize;
        for (fi, &n) in mesh.face_sizes.iter().enumerate() {
            let nc = n as usize;
            let corners = &mesh.face_indices[offset..offset + nc];
            let px: Vec<[f64; 2]> = uvs[offset..offset + nc]
                .iter()
                .map(|p| [p[0] * w as f64, p[1] * h as f64])
                .collect();
            let q: Vec<[f64; 3]> = corners
                .iter()
                .map(|&v| mesh.positions.get(v as usize).copied().unwrap_or([0.0; 3]))
                .collect();
            offset += nc;
            if nc != 3 && nc != 4 {
                continue;
            }
            let (lo_x, hi_x, lo_y, hi_y) = px.iter().fold(
                (
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                ),
                |(a, b, c, d), p| (a.min(p[0]), b.max(p[0]), c.min(p[1]), d.max(p[1])),
            );
            // Texel centres i + ½ within one texel of the face's box.
            let range = |lo: f64, hi: f64, size: usize| -> (usize, usize) {
                let a = (lo - 1.5).floor().max(0.0);
                let b = (hi + 0.5).ceil().min(size as f64 - 1.0);
                if b < 0.0 || a > size as f64 - 1.0 {
                    (1, 0)
                } else {
                    (a as usize, b as usize)
                }
            };
            let (i0, i1) = range(lo_x, hi_x, w);
            let (j0, j1) = range(lo_y, hi_y, h);
            if i1 < i0 || j1 < j0 {
                continue; // entirely outside the map
            }
            for tri in render_triangles(n) {
                let t = [px[tri[0]], px[tri[1]], px[tri[2]]];
                if cross2(sub(t[1], t[0]), sub(t[2], t[0])).abs() < 1e-12 {
                    continue; // no area in UV space: nothing to cover
                }
                for j in j0..=j1 {
                    for i in i0..=i1 {
                        let c = [i as f64 + 0.5, j as f64 + 0.5];
                        if !square_meets_triangle(c, 1.0, t) {
                            continue;
                        }
                        let Some((wts, d2)) = closest_on_triangle(c, t) else {
                            continue;
                        };
                        let slot = &mut best[j * w + i];
                        if slot.is_none_or(|(bd, _, _)| d2 < bd) {
                            *slot = Some((d2, fi as u32, face_params(n, &q, *tri, wts)));
                        }
                    }
                }
            }
        }
        let mut kind = vec![TexelKind::Empty; w * h];
        let mut samples = Vec::new();
        for (texel, b) in best.iter().enumerate() {
            if let Some((d2, face, uv)) = *b {
                kind[texel] = if d2 == 0.0 {
                    TexelKind::Inside
                } else {
                    TexelKind::Footprint
                };
                samples.push(Sample {
                    texel: texel as u32,
                    face,
                    uv,
                });
            }
        }
        // Gutter rings.
        let mut gutter = Vec::new();
        let mut gutter_start = vec![0u32];
        let mut gutter_src = Vec::new();
        for _ in 0..margin {
            let mut ring = Vec::new();
            for j in 0..h {
                for i in 0..w {
                    if kind[j * w + i] != TexelKind::Empty {
                        continue;
                    }
                    let mut src = Vec::new();
                    for dj in -1i64..=1 {
                        for di in -1i64..=1 {
                            let (x, y) = (i as i64 + di, j as i64 + dj);
                            if (di, dj) == (0, 0)
                                || x < 0
                                || y < 0
                                || x >= w as i64
                                || y >= h as i64
                            {
                                continue;
                            }
                            let o = y as usize * w + x as usize;
                            if kind[o] != TexelKind::Empty {
                                src.push(o as u32);
                            }
                        }
                    }
                    if !src.is_empty() {
                        ring.push((j * w + i, src));
                    }
                }
            }
            if ring.is_empty() {
                break;
            }
            for (texel, src) in ring {
                kind[texel] = TexelKind::Gutter;
                gutter.push(texel as u32);
                gutter_src.extend(src);
                gutter_start.push(gutter_src.len() as u32);
            }
        }
        Ok(Plan {
            width: w,
            height: h,
            kind,
            samples,
            gutter,
            gutter_start,
            gutter_src,
        })
    }

    /// Width in texels.
    #[must_use]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Height in texels.
    #[must_use]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Kind of every texel, row-major from row 0 (v = 0).
    #[must_use]
    pub fn kinds(&self) -> &[TexelKind] {
        &self.kind
    }
    /// Number of texels of each kind: [empty, inside, footprint, gutter].
    #[must_use]
    pub fn counts(&self) -> [usize; 4] {
        let mut c = [0; 4];
        for k in &self.kind {
            c[*k as usize] += 1;
        }
        c
    }
    /// The (face, face parameters) that texel (i, j) is evaluated at, if it is an inside or
    /// footprint texel.
    #[must_use]
    pub fn source(&self, i: usize, j: usize) -> Option<(usize, [f64; 2])> {
        let texel = (j * self.width + i) as u32;
        self.samples
            .binary_search_by_key(&texel, |s| s.texel)
            .ok()
            .map(|k| (self.samples[k].face as usize, self.samples[k].uv))
    }

    /// RGB radiance of every texel at frame index `frame`: `width × height × 3` f32, row-major
    /// from row 0 (v = 0), clamped at 0; empty texels are 0.
    #[must_use]
    pub fn evaluate(&self, solution: &Solution, object: usize, frame: usize) -> Vec<f32> {
        let mut rgb = vec![0.0f32; self.width * self.height * 3];
        for s in &self.samples {
            let v = solution.radiance_at(object, s.face as usize, s.uv, frame);
            let t = s.texel as usize * 3;
            for c in 0..3 {
                rgb[t + c] = v[c].max(0.0) as f32;
            }
        }
        for (k, &texel) in self.gutter.iter().enumerate() {
            let src =
                &self.gutter_src[self.gutter_start[k] as usize..self.gutter_start[k + 1] as usize];
            let mut acc = [0.0f64; 3];
            for &o in src {
                for c in 0..3 {
                    acc[c] += f64::from(rgb[o as usize * 3 + c]);
                }
            }
            for c in 0..3 {
                rgb[texel as usize * 3 + c] = (acc[c] / src.len() as f64) as f32;
            }
        }
        rgb
    }
}

/// Square resolution for a texel density: the side N (a multiple of 4 in `[min, max]`) such
/// that N² texels over the UV area cover the object's world-space area at `texels_per_metre`²
/// per m², i.e. N = density · √(A_world / A_uv). Areas use `world_from_object` (scale included).
///
/// # Errors
/// [`Error::InvalidSettings`] for a non-positive density, an empty range, or UVs without area;
/// [`Error::MismatchedArrays`] when `uvs` does not match the corners.
pub fn resolution_for_density(
    object: &str,
    mesh: &Mesh,
    world_from_object: &Matrix4,
    uvs: &[[f64; 2]],
    texels_per_metre: f64,
    min: usize,
    max: usize,
) -> Result<usize> {
    if !(texels_per_metre.is_finite() && texels_per_metre > 0.0) {
        return Err(invalid("texel density", texels_per_metre, "must be > 0"));
    }
    if min == 0 || min > max || max > MAX_RESOLUTION {
        return Err(invalid(
            "lightmap resolution range",
            format!("{min}..{max}"),
            "must satisfy 1 ≤ min ≤ max ≤ 16384",
        ));
    }
    if uvs.len() != mesh.face_indices.len() {
        return Err(Error::MismatchedArrays {
            object: object.to_string(),
            reason: format!(
                "{} lightmap UVs given for {} face corners",
                uvs.len(),
                mesh.face_indices.len()
            ),
        });
    }
    let m = world_from_object;
    let world = |p: [f64; 3]| -> [f64; 3] {
        let mut o = [0.0; 3];
        for r in 0..3 {
            o[r] = m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3];
        }
        o
    };
    let (mut area, mut uv_area) = (0.0, 0.0);
    let mut offset = 0usize;
    for &n in &mesh.face_sizes {
        let nc = n as usize;
        let idx = &mesh.face_indices[offset..offset + nc];
        for tri in render_triangles(n) {
            if nc < 3 {
                break;
            }
            let p: Vec<[f64; 3]> = tri
                .iter()
                .map(|&k| {
                    world(
                        mesh.positions
                            .get(idx[k] as usize)
                            .copied()
                            .unwrap_or([0.0; 3]),
                    )
                })
                .collect();
            let a = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
            let b = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
            let c = [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ];
            area += 0.5 * (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
            let u = [
                uvs[offset + tri[0]],
                uvs[offset + tri[1]],
                uvs[offset + tri[2]],
            ];
            uv_area += 0.5 * cross2(sub(u[1], u[0]), sub(u[2], u[0])).abs();
        }
        offset += nc;
    }
    if !(uv_area > 0.0 && uv_area.is_finite()) {
        return Err(Error::MismatchedArrays {
            object: object.to_string(),
            reason: "the lightmap UVs have no area".to_string(),
        });
    }
    let n = (texels_per_metre * (area / uv_area).sqrt()).ceil();
    let n = ((n / 4.0).ceil() * 4.0).clamp(min as f64, max as f64);
    Ok(n as usize)
}

/// EXR text attributes hold Latin-1 only: other characters become `\u{…}` escapes.
fn exr_text(s: &str) -> Text {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        if (ch as u32) < 256 {
            out.push(ch);
        } else {
            out.push_str(&format!("\\u{{{:x}}}", ch as u32));
        }
    }
    Text::new_or_none(&out).unwrap_or_else(|| Text::new_or_panic("?"))
}

/// Longest file-name stem kept from an object name.
const MAX_STEM: usize = 120;

/// File names Windows reserves for devices, whatever the extension (`con.exr` too). They are
/// refused on every system, so that a bake folder made on one opens on every other; the
/// add-on refuses the same (`blender/lightmaps.py`, `WINDOWS_RESERVED`).
const WINDOWS_RESERVED: [&str; 24] = [
    "CON", "PRN", "AUX", "NUL", "COM0", "COM1", "COM2", "COM3", "COM4", "COM5", "COM6", "COM7",
    "COM8", "COM9", "LPT0", "LPT1", "LPT2", "LPT3", "LPT4", "LPT5", "LPT6", "LPT7", "LPT8", "LPT9",
];

/// Why `file`, the lightmap file of stem `stem`, cannot be a file name on Windows, or `None`
/// if it can: a reserved device name (the part before the first dot, any case, as in
/// `con.exr`), a character of `<>:"/\|?*` or a control character, a trailing dot or space.
fn windows_problem(stem: &str, file: &str) -> Option<String> {
    if let Some(c) = file
        .chars()
        .find(|&c| c.is_control() || "<>:\"/\\|?*".contains(c))
    {
        return Some(format!(
            "'{}' contains {c:?}, which Windows does not allow in file names; rename the object",
            file.escape_debug()
        ));
    }
    if file.ends_with(['.', ' ']) {
        return Some(format!(
            "'{file}' ends in a dot or a space, which Windows does not allow; rename the object"
        ));
    }
    let device = file.split('.').next().unwrap_or(file).trim_end_matches(' ');
    if WINDOWS_RESERVED
        .iter()
        .any(|r| r.eq_ignore_ascii_case(device))
    {
        return Some(format!(
            "'{stem}.####.exr' is a device name on Windows; rename the object"
        ));
    }
    None
}

/// File-name stem of an object's lightmaps: [`safe_name`], at most 120 characters.
fn stem(object: &str) -> String {
    safe_name(object).chars().take(MAX_STEM).collect()
}

/// File name of an object's lightmap at Blender frame number `frame`:
/// `<safe object name>.<frame:04>.exr` (see [`safe_name`]; at most 120 characters of stem).
/// Characters other than ASCII letters, digits, `-`, `_` and `.` become `_`; a name that would
/// still be unusable on Windows (a device name such as `CON` or `con.exr`) is refused.
///
/// # Errors
/// [`Error::InvalidSettings`] for a negative frame number (image sequences cannot name it);
/// [`Error::InvalidFileName`], naming the object, for a name Windows cannot hold.
pub fn file_name(object: &str, frame: i64) -> Result<String> {
    if frame < 0 {
        return Err(invalid(
            "frame",
            frame,
            "lightmap sequences need frame numbers ≥ 0",
        ));
    }
    let stem = stem(object);
    let file = format!("{stem}.{frame:04}.exr");
    match windows_problem(&stem, &file) {
        Some(reason) => Err(Error::InvalidFileName {
            object: object.to_string(),
            reason,
        }),
        None => Ok(file),
    }
}

/// Check that the lightmap files of `objects` can be written on every system: each name
/// passes [`file_name`], and no two give file names that differ only in case (one file on
/// Windows' and macOS' file systems: `Box` and `box`) or not at all (`a b` and `a_b`).
/// The add-on checks the same before a bake (`blender/lightmaps.py`, `_check_names`).
///
/// # Errors
/// [`Error::InvalidFileName`]; [`Error::FileNameClash`] naming both objects.
pub fn check_file_names<'a>(objects: impl IntoIterator<Item = &'a str>) -> Result<()> {
    let mut seen: std::collections::HashMap<String, &str> = std::collections::HashMap::new();
    for object in objects {
        file_name(object, 0)?;
        // Stems are ASCII (safe_name), so ASCII lower case is the file systems' case folding.
        match seen.entry(stem(object).to_ascii_lowercase()) {
            std::collections::hash_map::Entry::Occupied(first) => {
                let first = *first.get();
                return Err(Error::FileNameClash {
                    first: first.to_string(),
                    second: object.to_string(),
                    stem: stem(object),
                });
            }
            std::collections::hash_map::Entry::Vacant(slot) => {
                slot.insert(object);
            }
        }
    }
    Ok(())
}

/// One EXR lightmap frame: half-float RGB, ZIP (16 scanlines), with the header attributes
/// `sthr:object`, `sthr:frame`, `sthr:frameIndex`, `sthr:time`, `sthr:units`, the frame rate,
/// and `extra` (name, text) pairs. Written to a temporary file in the same folder, then renamed.
///
/// # Errors
/// [`Error::Io`].
#[allow(clippy::too_many_arguments)]
pub fn write_exr(
    path: &Path,
    rgb: &[f32],
    width: usize,
    height: usize,
    object: &str,
    frame: i64,
    frame_index: usize,
    time: f64,
    fps: f64,
    extra: &[(String, String)],
) -> Result<()> {
    if rgb.len() != width * height * 3 {
        return Err(Error::io(
            path,
            "pixel buffer does not match the image size",
        ));
    }
    let mut attrs = LayerAttributes::named("");
    attrs.software_name = Some(exr_text(concat!("sthr ", env!("CARGO_PKG_VERSION"))));
    if fps.is_finite() && fps > 0.0 {
        attrs.frames_per_second = Some(((fps * 1000.0).round() as i32, 1000));
    }
    let other = &mut attrs.other;
    other.insert(
        exr_text("sthr:object"),
        AttributeValue::Text(exr_text(object)),
    );
    other.insert(
        exr_text("sthr:frame"),
        AttributeValue::I32(i32::try_from(frame).unwrap_or(i32::MAX)),
    );
    other.insert(
        exr_text("sthr:frameIndex"),
        AttributeValue::I32(i32::try_from(frame_index).unwrap_or(i32::MAX)),
    );
    other.insert(exr_text("sthr:time"), AttributeValue::F64(time));
    other.insert(
        exr_text("sthr:units"),
        AttributeValue::Text(exr_text("radiance W sr^-1 m^-2, linear RGB")),
    );
    for (k, v) in extra {
        other.insert(
            exr_text(&format!("sthr:{k}")),
            AttributeValue::Text(exr_text(v)),
        );
    }
    let max = half::f16::MAX.to_f32();
    let to_half = |x: f32| {
        half::f16::from_f32(if x.is_finite() {
            x.clamp(0.0, max)
        } else {
            0.0
        })
    };
    let pixels = SpecificChannels::rgb(|pos: Vec2<usize>| {
        let j = height - 1 - pos.y(); // EXR row 0 is the top (v = 1)
        let t = (j * width + pos.x()) * 3;
        (to_half(rgb[t]), to_half(rgb[t + 1]), to_half(rgb[t + 2]))
    });
    let encoding = Encoding {
        compression: Compression::ZIP16,
        blocks: Blocks::ScanLines,
        line_order: LineOrder::Increasing,
    };
    let image = Image::from_layer(Layer::new((width, height), attrs, encoding, pixels));
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let written = std::fs::File::create(&tmp)
        .map_err(|e| Error::io(&tmp, e))
        .and_then(|f| {
            image
                .write()
                .non_parallel()
                .to_unbuffered(f)
                .map_err(|e| Error::io(&tmp, e))
        })
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)));
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Options of [`write_sequence`].
#[derive(Debug, Clone, Default)]
pub struct SequenceOptions {
    /// Frame indices to write (0-based); `None` = all frames.
    pub frames: Option<Vec<usize>>,
    /// Extra header attributes (name, text), written as `sthr:<name>` (e.g. the settings JSON).
    pub header: Vec<(String, String)>,
}

/// Rasterise object `object` with `plan` at every frame and write
/// `<folder>/<object>.<frame:04>.exr` (frame = Blender frame number), in parallel over frames.
/// The folder is created if needed. Returns the paths written, in frame order.
///
/// No object name can leave `folder`: names go through [`safe_name`] (no separators, no
/// leading dot), and the result is checked to be a plain file name. The names of all the
/// solution's objects are checked with [`check_file_names`] first, so that no object's files
/// overwrite another's, on any system.
///
/// # Errors
/// [`Error::Io`]; [`Error::InvalidSettings`] for an out-of-range object or frame index or a
/// negative frame number; [`Error::InvalidFileName`] or [`Error::FileNameClash`] (see
/// [`check_file_names`]).
pub fn write_sequence(
    solution: &Solution,
    object: usize,
    plan: &Plan,
    folder: &Path,
    options: &SequenceOptions,
) -> Result<Vec<PathBuf>> {
    if object >= solution.object_count() {
        return Err(invalid("object", object, "out of range"));
    }
    let frames = solution.frames();
    let indices: Vec<usize> = match &options.frames {
        Some(f) => f.clone(),
        None => (0..frames.count).collect(),
    };
    if let Some(&bad) = indices.iter().find(|&&f| f >= frames.count) {
        return Err(invalid("frame index", bad, "out of range"));
    }
    check_file_names((0..solution.object_count()).map(|o| solution.object_name(o)))?;
    let name = solution.object_name(object);
    let files: Vec<String> = indices
        .iter()
        .map(|&f| file_name(name, frames.start + f as i64))
        .collect::<Result<_>>()?;
    for f in &files {
        let p = Path::new(f);
        let plain = p.components().count() == 1
            && matches!(p.components().next(), Some(std::path::Component::Normal(_)));
        if !plain {
            return Err(Error::io(
                folder.join(f),
                "lightmap file name is not a plain name",
            ));
        }
    }
    std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
    let stats_json = serde_json::to_string(solution.stats()).unwrap_or_default();
    let mut header = options.header.clone();
    header.push(("stats".to_string(), stats_json));
    indices
        .par_iter()
        .zip(files.par_iter())
        .map(|(&f, file)| {
            let rgb = plan.evaluate(solution, object, f);
            let path = folder.join(file);
            write_exr(
                &path,
                &rgb,
                plan.width,
                plan.height,
                name,
                frames.start + f as i64,
                f,
                frames.time(f),
                frames.fps,
                &header,
            )?;
            Ok(path)
        })
        .collect()
}

/// An EXR image read back by [`read_exr`].
#[derive(Debug, Clone)]
pub struct ExrImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// RGB, f32, row-major from row 0 = v = 0 (the file's bottom row).
    pub rgb: Vec<f32>,
    /// The `sthr:` header attributes as (name, value as text), sorted.
    pub attributes: Vec<(String, String)>,
}

/// Read an RGB(A) EXR file.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read or has no RGB layer.
pub fn read_exr(path: &Path) -> Result<ExrImage> {
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| {
            (
                res.width(),
                res.height(),
                vec![0.0f32; res.width() * res.height() * 3],
            )
        },
        |px: &mut (usize, usize, Vec<f32>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            let (w, h) = (px.0, px.1);
            let t = ((h - 1 - pos.y()) * w + pos.x()) * 3;
            px.2[t] = r;
            px.2[t + 1] = g;
            px.2[t + 2] = b;
        },
    )
    .map_err(|e| Error::io(path, e))?;
    let mut attrs = Vec::new();
    for (k, v) in &image.layer_data.attributes.other {
        let key = k.to_string();
        if !key.starts_with("sthr:") {
            continue;
        }
        let value = match v {
            AttributeValue::Text(t) => t.to_string(),
            AttributeValue::I32(i) => i.to_string(),
            AttributeValue::F32(x) => x.to_string(),
            AttributeValue::F64(x) => x.to_string(),
            _ => continue,
        };
        attrs.push((key, value));
    }
    attrs.sort();
    let (width, height, rgb) = image.layer_data.channel_data.pixels;
    Ok(ExrImage {
        width,
        height,
        rgb,
        attributes: attrs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_names_stay_plain() {
        for name in [
            "../../etc/passwd",
            "/abs",
            "..",
            ".",
            "a/b\\c",
            "",
            "héllo wörld",
        ] {
            let f = file_name(name, 7).expect("name");
            assert!(
                !f.contains('/') && !f.contains('\\') && !f.starts_with('.'),
                "{f}"
            );
            assert!(f.ends_with(".0007.exr"), "{f}");
        }
        assert!(file_name("x", -1).is_err());
        let long = "x".repeat(1000);
        assert!(file_name(&long, 1).expect("long").len() <= MAX_STEM + 9);
    }

    #[test]
    fn windows_device_names_are_refused_with_the_object() {
        for name in [
            "CON",
            "con",
            "Prn",
            "aux",
            "NUL",
            "COM1",
            "com9",
            "LPT1",
            "lpt9",
            "COM0",
            "con.exr",
            "nul.backup",
            "Aux.001",
        ] {
            match file_name(name, 1) {
                Err(Error::InvalidFileName { object, reason }) => {
                    assert_eq!(object, name);
                    assert!(reason.contains("device name on Windows"), "{reason}");
                    let err = file_name(name, 1).expect_err("reserved").to_string();
                    assert!(err.starts_with(&format!("object '{name}': ")), "{err}");
                    assert!(err.contains(".####.exr' is a device name"), "{err}");
                }
                other => panic!("{name}: {other:?}"),
            }
        }
        // Only the whole part before the first dot is a device name.
        for name in ["CONSOLE", "com10", "LPT", "xcon", "con_1", "COM1_"] {
            assert!(file_name(name, 1).is_ok(), "{name}");
        }
        // Characters Windows refuses become '_' before the check: "con " is "con_".
        assert_eq!(file_name("con ", 2).expect("plain"), "con_.0002.exr");
        assert_eq!(
            file_name("a<b>c:d\"e/f\\g|h?i*j\u{1}", 3).expect("replaced"),
            "a_b_c_d_e_f_g_h_i_j_.0003.exr"
        );
    }

    #[test]
    fn windows_problems_of_file_names() {
        for (file, what) in [
            ("a<b.exr", "contains '<'"),
            ("a>b.exr", "contains '>'"),
            ("a:b.exr", "contains ':'"),
            ("a\"b.exr", "contains '\"'"),
            ("a/b.exr", "contains '/'"),
            ("a\\b.exr", "contains '\\\\'"),
            ("a|b.exr", "contains '|'"),
            ("a?b.exr", "contains '?'"),
            ("a*b.exr", "contains '*'"),
            ("a\u{7}b.exr", "contains '\\u{7}'"),
            ("a\tb.exr", "contains '\\t'"),
            ("ab.exr.", "ends in a dot"),
            ("ab.exr ", "ends in a dot or a space"),
            ("CON.0001.exr", "'CON.####.exr' is a device name"),
            ("lpt3 .exr", "is a device name"),
        ] {
            let why = windows_problem("CON", file).unwrap_or_default();
            assert!(why.contains(what), "{file:?}: {why}");
        }
        assert_eq!(windows_problem("Box", "Box.0001.exr"), None);
    }

    #[test]
    fn names_that_differ_only_in_case_clash() {
        assert!(check_file_names(["Box", "Floor", "box.001", "Room"]).is_ok());
        let err = check_file_names(["Box", "Floor", "box"]).expect_err("clash");
        assert_eq!(
            err,
            Error::FileNameClash {
                first: "Box".into(),
                second: "box".into(),
                stem: "box".into(),
            }
        );
        assert_eq!(
            err.to_string(),
            "objects 'Box' and 'box' would write the same lightmap files ('box.####.exr'); rename one"
        );
        // Names that sanitise to the same stem clash too, whatever the case.
        assert!(matches!(
            check_file_names(["a b", "A_B"]),
            Err(Error::FileNameClash { ref first, ref second, .. }) if first == "a b" && second == "A_B"
        ));
        // Stems are cut at 120 characters: names that differ only after that clash.
        let long = "x".repeat(MAX_STEM);
        assert!(
            check_file_names([format!("{long}1").as_str(), format!("{long}2").as_str()]).is_err()
        );
        assert!(matches!(
            check_file_names(["Box", "nul"]),
            Err(Error::InvalidFileName { ref object, .. }) if object == "nul"
        ));
    }

    #[test]
    fn separating_axis_square_triangle() {
        let t = [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];
        assert!(square_meets_triangle([1.0, 1.0], 0.1, t));
        assert!(square_meets_triangle([-0.9, 1.0], 1.0, t));
        assert!(!square_meets_triangle([-1.1, 1.0], 1.0, t));
        // Beyond the hypotenuse: the box test alone would accept it.
        assert!(!square_meets_triangle([3.5, 3.5], 1.0, t));
        assert!(square_meets_triangle([2.5, 2.5], 1.0, t));
    }

    #[test]
    fn bilinear_inverse_on_a_trapezoid() {
        let q = [
            [0.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [1.5, 1.0, 0.0],
            [0.5, 1.0, 0.0],
        ];
        // Point B(0.3, 0.6) lies on render triangle (0, 1, 2) or (0, 2, 3): find its weights.
        let (s, t) = (0.3, 0.6);
        let mut x = [0.0; 2];
        for a in 0..2 {
            x[a] = (1.0 - s) * (1.0 - t) * q[0][a]
                + s * (1.0 - t) * q[1][a]
                + s * t * q[2][a]
                + (1.0 - s) * t * q[3][a];
        }
        let p2 = |k: usize| [q[k][0], q[k][1]];
        let mut found = false;
        for tri in render_triangles(4) {
            let w = barycentric(x, p2(tri[0]), p2(tri[1]), p2(tri[2])).expect("tri");
            if w.iter().all(|&c| c >= -1e-12) {
                let st = face_params(4, &q, *tri, w);
                assert!(
                    (st[0] - s).abs() < 1e-9 && (st[1] - t).abs() < 1e-9,
                    "{st:?}"
                );
                found = true;
            }
        }
        assert!(found);
    }
}
