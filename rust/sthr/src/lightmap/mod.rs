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

mod exr_files;
mod file_names;
mod uv_geometry;
pub use exr_files::{read_exr, write_exr, write_sequence, ExrImage, SequenceOptions};
pub use file_names::{check_file_names, file_name};
use uv_geometry::*;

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

#[cfg(test)]
mod tests {
    use super::file_names::{windows_problem, MAX_STEM};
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
