//! The solution and its views: per-corner radiance at every frame (DESIGN.md §4,
//! Reconstruction), point queries for lightmaps, and `.npy` output.
//!
//! A corner's radiance at frame f is the value B = Lₑ + ρ·H at t_f of the leaf element under
//! that corner, with its reflected part smoothed: H = (B − Lₑ)/ρ is averaged (weighted by leaf
//! area) with the corners of the other faces of the same object that share the vertex and
//! whose normals are within the smoothing angle, so hard edges stay crisp, and the corner gets
//! its own face's Lₑ + ρ·H̄ — a material boundary (a lamp panel in a wall, a red stripe on a
//! white one) keeps its emission and colour on each side instead of blending them.
//! Negative values that a higher-order time basis can produce are clamped to 0 and counted.

use crate::error::{Error, Result};
use crate::hierarchy::{ElemId, Hierarchy, Rgb};
use crate::scene::{FrameRange, Scene};
use crate::stats::Stats;
use crate::transport::Transport;
use std::io::Write;
use std::path::Path;

mod final_gather;
mod reconstruct;
pub use final_gather::{GatherLink, MemberLink};

/// One solved clock: the whole animation (space-time) or one frame (frame-by-frame).
pub struct Part {
    /// Kernels, geometry and motions.
    pub transport: Transport,
    /// Elements and their radiance.
    pub hierarchy: Hierarchy,
    /// With `Settings::final_gather`: every link, sorted by receiver (cluster receivers last;
    /// empty otherwise).
    pub gather_links: Vec<GatherLink>,
    /// With `Settings::final_gather`: for each face root that is a member of a receiving
    /// cluster, the links it takes a share of, sorted by member (empty otherwise).
    pub member_links: Vec<MemberLink>,
    /// The clusters the links name (their members are read by the final gather).
    pub clusters: crate::cluster::Clusters,
    /// Whether the links were kept (`Settings::final_gather`).
    pub final_gather: bool,
    /// The final gather's descent tolerance, `Settings::gather_tolerance` × ε·scale (radiance
    /// units; see [`Transport::point_from_subtree`]).
    pub gather_eps: f64,
    /// The elements' radiance over time as the solve last read it for time detail
    /// ([`crate::time_detail::Profiles`]).
    pub profiles: crate::time_detail::Profiles,
    /// `Settings::leaf_shapes`.
    pub shapes: bool,
    /// The final gather's leaf shapes, by leaf ([`final_gather::ShapeNodes`]): each leaf's
    /// radiance at its quarters' centres at its interval's time nodes, computed once
    /// ([`Transport::point_from_subtree`]); a pure function of the leaf, so the output does not
    /// depend on which thread filled it.
    pub leaf_shapes: std::sync::Mutex<std::collections::HashMap<ElemId, final_gather::ShapeNodes>>,
}

/// Where a link's light comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Another element.
    Element(crate::hierarchy::ElemId),
    /// An analytic light (index in the scene).
    Light(u32),
}

/// Per-object output.
#[derive(Debug, Clone)]
pub struct ObjectOutput {
    /// Object name.
    pub name: String,
    /// Number of face corners.
    pub corners: usize,
    /// Radiance, frames × corners × RGB, row-major.
    pub radiance: Vec<f32>,
}

/// The result of a solve.
pub struct Solution {
    frames: FrameRange,
    objects: Vec<ObjectOutput>,
    parts: Vec<Part>,
    /// patch index of (object, face), or u32::MAX for a skipped face; a duplicated face
    /// ([`crate::scene::DuplicateFace`]) has the patch of its twin.
    patch_of: Vec<Vec<u32>>,
    /// Duplicated faces: for each corner, the twin's corner at the same place.
    aliases: std::collections::HashMap<(usize, usize), [u8; 4]>,
    /// Statistics of the solve.
    pub stats: Stats,
}

/// What the back of a two-sided face may reflect, at most, while its front is still shown:
/// [`shown_backs`].
const BACK_SHOWN_BELOW: f64 = 0.01;

/// The objects whose bake shows the back of their two-sided faces.
///
/// A two-sided face is two one-sided patches back to back, each lit by what reaches its side,
/// as Cycles shades an opaque surface; a corner holds one value. It shows the front (the side
/// the normal points to), as Cycles' bake does (the bake looks along the normal), so a panel
/// lit on both sides shows its front's light, not the sum. An object whose front reflects
/// at most [`BACK_SHOWN_BELOW`] of what its back reflects (Σ over its faces of A·(B̄ − L̄ₑ),
/// time means, all channels, all parts) is lit from behind — its normals point away from
/// the light, as imported meshes' often do — and shows its back instead, which is what a
/// render of its lit side shows. Decided per object, not per face, so that a face in a
/// contact shadow on an open floor whose back sees the world keeps its front.
fn shown_backs(
    parts: &[Part],
    back_of: &std::collections::BTreeMap<u32, u32>,
    objects: usize,
) -> Vec<usize> {
    let mut reflected = vec![[0.0f64; 2]; objects];
    for part in parts {
        let (h, tr) = (&part.hierarchy, &part.transport);
        let of = |p: u32| {
            let e = h.get(h.roots[p as usize]);
            e.area * (0..3).map(|ch| e.b[ch][0] - e.emission[ch][0]).sum::<f64>()
        };
        // In patch order (a BTreeMap), so the sums do not depend on a hash order.
        for (&front, &back) in back_of {
            let o = tr.patches[front as usize].object as usize;
            reflected[o][0] += of(front);
            reflected[o][1] += of(back);
        }
    }
    (0..objects)
        .filter(|&o| {
            let [f, b] = reflected[o];
            b > 0.0 && f <= BACK_SHOWN_BELOW * b
        })
        .collect()
}

/// What the bake shows of radiance `b` of `patch` at time t: Lₑ + ρ_shown·H with
/// H = (B − Lₑ)/ρ per channel ([`crate::scene::Object::shown_reflectance`]); `b` itself where
/// the two reflectances agree or ρ is 0.
fn shown_radiance(tr: &crate::transport::Transport, patch: u32, t: f64, b: [f64; 3]) -> [f64; 3] {
    let p = &tr.patches[patch as usize];
    if p.shown == p.rho {
        return b;
    }
    let e = tr.emission_at(patch, t);
    std::array::from_fn(|c| {
        if p.rho[c] > 0.0 {
            e[c] + p.shown[c] * (b[c] - e[c]) / p.rho[c]
        } else {
            b[c]
        }
    })
}

const TRI_CORNERS: [[f64; 2]; 3] = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
const QUAD_CORNERS: [[f64; 2]; 4] = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];

impl Solution {
    pub(crate) fn new(
        scene: &Scene,
        parts: Vec<Part>,
        smoothing_angle: f64,
        mut stats: Stats,
    ) -> Self {
        let mut patch_of: Vec<Vec<u32>> = scene
            .objects
            .iter()
            .map(|o| vec![u32::MAX; o.mesh.face_sizes.len()])
            .collect();
        // A two-sided face is two patches, front then back (Transport::new).
        let mut back_of = std::collections::BTreeMap::new();
        if let Some(p) = parts.first() {
            for (pi, patch) in p.transport.patches.iter().enumerate() {
                let slot = &mut patch_of[patch.object as usize][patch.face as usize];
                if *slot == u32::MAX {
                    *slot = pi as u32;
                } else {
                    back_of.insert(*slot, pi as u32);
                }
            }
        }
        for o in shown_backs(&parts, &back_of, scene.objects.len()) {
            for slot in &mut patch_of[o] {
                if let Some(&back) = back_of.get(slot) {
                    *slot = back;
                }
            }
            stats.back_shown.push(scene.objects[o].name.clone());
        }
        // A duplicated face was skipped by the solve; it shows its twin's radiance.
        let mut aliases = std::collections::HashMap::new();
        for d in scene
            .validate()
            .map(|r| r.duplicate_faces)
            .unwrap_or_default()
        {
            let twin = patch_of[d.twin.0][d.twin.1];
            if twin != u32::MAX {
                patch_of[d.face.0][d.face.1] = twin;
                aliases.insert(d.face, d.corner_map);
            }
        }
        let mut sol = Solution {
            frames: scene.frames,
            objects: Vec::new(),
            parts,
            patch_of,
            aliases,
            stats,
        };
        sol.reconstruct(scene, smoothing_angle);
        sol
    }

    /// The patch under (object, face) and the face parameters on it of `uv`: the face's own
    /// patch, or for a duplicated face its twin's and the twin's parameters of the same point.
    /// `None` for a skipped or unknown face.
    fn locate(&self, object: usize, face: usize, uv: [f64; 2]) -> Option<(u32, [f64; 2])> {
        let &patch = self.patch_of.get(object)?.get(face)?;
        if patch == u32::MAX {
            return None;
        }
        let Some(map) = self.aliases.get(&(object, face)) else {
            return Some((patch, uv));
        };
        let [u, v] = uv;
        // The face's corner weights at uv, applied to the twin's corners in its parameters.
        let (weights, corners): (&[f64], &[[f64; 2]]) =
            if self.parts[0].transport.patches[patch as usize].n == 3 {
                (&[1.0 - u - v, u, v], &TRI_CORNERS)
            } else {
                (
                    &[(1.0 - u) * (1.0 - v), u * (1.0 - v), u * v, (1.0 - u) * v],
                    &QUAD_CORNERS,
                )
            };
        let mut out = [0.0; 2];
        for (w, &m) in weights.iter().zip(map.iter()) {
            let c = corners[(m as usize).min(corners.len() - 1)];
            out[0] += w * c[0];
            out[1] += w * c[1];
        }
        Some((patch, out))
    }

    /// Radiance of the leaf of `patch` under `uv` at time t (the shown side of a two-sided
    /// face, see [`shown_backs`]), and the leaf's area.
    fn leaf_value(&self, part: &Part, patch: u32, uv: [f64; 2], t: f64) -> ([f64; 3], f64) {
        let (h, tr) = (&part.hierarchy, &part.transport);
        let leaf = h.leaf_at(h.roots[patch as usize], uv, t, tr.clock.duration);
        (tr.eval(h, leaf, t), h.get(leaf).area)
    }

    fn part_for(&self, frame: usize) -> &Part {
        if self.parts.len() == 1 {
            &self.parts[0]
        } else {
            &self.parts[frame.min(self.parts.len() - 1)]
        }
    }

    /// Radiance (RGB) of the leaf under face parameters `uv` of (object, face) at frame index
    /// `frame`, unclamped, without smoothing. Zero for skipped faces or out-of-range input.
    #[must_use]
    pub fn radiance_at(&self, object: usize, face: usize, uv: [f64; 2], frame: usize) -> [f64; 3] {
        let Some((patch, uv)) = self.locate(object, face, uv) else {
            return [0.0; 3];
        };
        if frame >= self.frames.count {
            return [0.0; 3];
        }
        let part = self.part_for(frame);
        let t = self.frames.time(frame);
        let b = self.leaf_value(part, patch, uv, t).0;
        shown_radiance(&part.transport, patch, t, b)
    }

    /// What the bake shows of radiances `values[j]` at face parameters `uv` of (object, face)
    /// at frame indices `frames[j]` ([`crate::scene::Object::shown_reflectance`]), in place;
    /// unchanged for skipped faces and frames out of range.
    pub(super) fn show(
        &self,
        object: usize,
        face: usize,
        uv: [f64; 2],
        frames: &[usize],
        values: &mut [[f64; 3]],
    ) {
        let Some((patch, _)) = self.locate(object, face, uv) else {
            return;
        };
        for (v, &frame) in values.iter_mut().zip(frames) {
            if frame < self.frames.count {
                let tr = &self.part_for(frame).transport;
                *v = shown_radiance(tr, patch, self.frames.time(frame), *v);
            }
        }
    }

    /// Time coefficients (per channel, L of them) of the root element of (object, face): the
    /// projection of its radiance over the whole animation (space-time solves only; `None` for
    /// skipped faces or frame-by-frame solutions).
    #[must_use]
    pub fn root_coefficients(&self, object: usize, face: usize) -> Option<Rgb> {
        let patch = *self.patch_of.get(object)?.get(face)?;
        if patch == u32::MAX || self.parts.len() != 1 {
            return None;
        }
        let h = &self.parts[0].hierarchy;
        Some(h.get(h.roots[patch as usize]).b)
    }

    /// One-sided limits (left, right) of the radiance at face parameters `uv` of (object, face)
    /// at time t, from the polynomials of the leaves on either side (the seed's temporal
    /// discontinuity J = |right − left| / mean).
    #[must_use]
    pub fn limits(
        &self,
        object: usize,
        face: usize,
        uv: [f64; 2],
        t: f64,
    ) -> Option<([f64; 3], [f64; 3])> {
        let (patch, uv) = self.locate(object, face, uv)?;
        if self.parts.len() != 1 {
            return None;
        }
        let part = &self.parts[0];
        let (h, tr) = (&part.hierarchy, &part.transport);
        let d = tr.clock.duration;
        let eval_at = |leaf: crate::hierarchy::ElemId, t: f64| {
            let e = h.get(leaf);
            let s = tr.clock.s(e.interval, t).clamp(0.0, 1.0);
            let mut out = [0.0; 3];
            for ch in 0..3 {
                out[ch] = crate::basis::eval(&e.b[ch], h.order, s);
            }
            out
        };
        let side = |p: u32| {
            let root = h.roots[p as usize];
            let right = h.leaf_at(root, uv, t, d);
            let left = h.leaf_at(root, uv, t - 1e-9 * d, d);
            (eval_at(left, t), eval_at(right, t))
        };
        Some(side(patch))
    }

    /// Area-weighted mean over all leaves of (radiance, emission) at frame index `frame`:
    /// in a closed scene of uniform reflectance ρ, mean radiance = mean emission / (1 − ρ)
    /// (notes/theory.md §1.7).
    #[must_use]
    pub fn area_means(&self, frame: usize) -> ([f64; 3], [f64; 3]) {
        let (mut b, mut e, mut area) = ([0.0; 3], [0.0; 3], 0.0);
        self.for_each_leaf(frame, |a, _, bl, el| {
            for ch in 0..3 {
                b[ch] += a * bl[ch];
                e[ch] += a * el[ch];
            }
            area += a;
        });
        (b.map(|v| v / area), e.map(|v| v / area))
    }

    /// Power balance at frame index `frame`, per channel, in units of radiance × area:
    /// (emitted Σ A·Lₑ, absorbed Σ A·(1 − ρ)·I) over all leaves, where I = (B − Lₑ)/ρ is the
    /// gathered irradiance (over π). In a closed scene the two agree (notes/theory.md §1.7);
    /// faces with ρ = 0 in some channel are left out of that channel's absorbed sum.
    #[must_use]
    pub fn energy(&self, frame: usize) -> ([f64; 3], [f64; 3]) {
        let (mut emitted, mut absorbed) = ([0.0; 3], [0.0; 3]);
        self.for_each_leaf(frame, |a, rho, b, e| {
            for ch in 0..3 {
                emitted[ch] += a * e[ch];
                if rho[ch] > 0.0 {
                    absorbed[ch] += a * (1.0 - rho[ch]) * (b[ch] - e[ch]) / rho[ch];
                }
            }
        });
        (emitted, absorbed)
    }

    /// Area-weighted mean radiance of each object's leaves at frame index `frame` (zero for an
    /// object with no usable face).
    #[must_use]
    pub fn object_means(&self, frame: usize) -> Vec<[f64; 3]> {
        let n = self.patch_of.len();
        let (mut b, mut area) = (vec![[0.0; 3]; n], vec![0.0; n]);
        self.for_each_leaf_of(frame, |obj, a, _, bl, _| {
            for ch in 0..3 {
                b[obj][ch] += a * bl[ch];
            }
            area[obj] += a;
        });
        b.iter()
            .zip(&area)
            .map(|(v, a)| if *a > 0.0 { v.map(|x| x / a) } else { [0.0; 3] })
            .collect()
    }

    /// Visit every leaf under frame `frame`'s time: (area, reflectance, radiance, emission).
    fn for_each_leaf(&self, frame: usize, mut f: impl FnMut(f64, [f64; 3], [f64; 3], [f64; 3])) {
        self.for_each_leaf_of(frame, |_, a, rho, b, e| f(a, rho, b, e));
    }

    /// [`Self::for_each_leaf`] with each leaf's object index first.
    fn for_each_leaf_of(
        &self,
        frame: usize,
        mut f: impl FnMut(usize, f64, [f64; 3], [f64; 3], [f64; 3]),
    ) {
        let part = self.part_for(frame);
        let (h, tr) = (&part.hierarchy, &part.transport);
        let t = self.frames.time(frame);
        for &root in &h.roots {
            let patch = &tr.patches[h.get(root).patch as usize];
            let (rho, obj) = (patch.rho, patch.object as usize);
            let mut stack = vec![root];
            while let Some(id) = stack.pop() {
                let el = h.get(id);
                match el.children {
                    crate::hierarchy::Children::Space(ids) => stack.extend(ids),
                    crate::hierarchy::Children::Time(ids) => {
                        stack.push(ids[el.interval.child_of(t, tr.clock.duration)])
                    }
                    crate::hierarchy::Children::None => {
                        let s = tr.clock.s(el.interval, t);
                        let b = [0, 1, 2].map(|ch| crate::basis::eval(&el.b[ch], h.order, s));
                        let e =
                            [0, 1, 2].map(|ch| crate::basis::eval(&el.emission[ch], h.order, s));
                        f(obj, el.area, rho, b, e);
                    }
                }
            }
        }
    }

    /// The frames solved.
    #[must_use]
    pub fn frames(&self) -> FrameRange {
        self.frames
    }
    /// Number of objects.
    #[must_use]
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }
    /// Name of object `i`.
    #[must_use]
    pub fn object_name(&self, i: usize) -> &str {
        &self.objects[i].name
    }
    /// Number of face corners of object `i`.
    #[must_use]
    pub fn corner_count(&self, i: usize) -> usize {
        self.objects[i].corners
    }
    /// Radiance of object `i`: frames × corners × RGB (f32, row-major, clamped at 0).
    #[must_use]
    pub fn corner_radiance(&self, i: usize) -> &[f32] {
        &self.objects[i].radiance
    }
    /// Statistics.
    #[must_use]
    pub fn stats(&self) -> &Stats {
        &self.stats
    }
    /// All per-object outputs.
    #[must_use]
    pub fn objects(&self) -> &[ObjectOutput] {
        &self.objects
    }

    /// Write the solution to a folder: `<index>_<name>.npy` per object (float32, frames ×
    /// corners × 3), `solution.json` (frames, objects, files, statistics).
    ///
    /// # Errors
    /// [`Error::Io`] when a file cannot be written.
    pub fn write_dir(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let mut files = Vec::new();
        for (i, o) in self.objects.iter().enumerate() {
            let file = format!("{i:03}_{}.npy", safe_name(&o.name));
            write_npy_f32(
                &dir.join(&file),
                &[self.frames.count, o.corners, 3],
                &o.radiance,
            )?;
            files.push(serde_json::json!({"name": o.name, "corners": o.corners, "file": file}));
        }
        let meta = serde_json::json!({
            "format": "sthr-solution",
            "version": 1,
            "units": "radiance W sr^-1 m^-2, linear RGB",
            "layout": "float32 [frame, corner, rgb]; corners in face order (Blender loop order)",
            "frames": {"start": self.frames.start, "count": self.frames.count, "fps": self.frames.fps},
            "objects": files,
            "stats": self.stats,
        });
        let path = dir.join("solution.json");
        let text = serde_json::to_string_pretty(&meta).map_err(|e| Error::io(&path, e))?;
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))
    }
}

/// A file-name-safe version of an object name: letters, digits, `-`, `_` and `.` kept,
/// everything else `_`; never empty, never `.` or `..`.
#[must_use]
pub fn safe_name(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    let s = s.trim_start_matches('.').to_string();
    if s.is_empty() {
        "_".into()
    } else {
        s
    }
}

/// Write a little-endian float32 `.npy` file (format 1.0), atomically (temporary file + rename).
///
/// # Errors
/// [`Error::Io`].
pub fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let dims: Vec<String> = shape.iter().map(ToString::to_string).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    let total = 10 + header.len() + 1;
    let pad = (64 - total % 64) % 64;
    header.push_str(&" ".repeat(pad));
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + data.len() * 4);
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let tmp = path.with_extension("npy.tmp");
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(&bytes).map_err(|e| Error::io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
