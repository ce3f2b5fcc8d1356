//! Vertex reconstruction (DESIGN.md §4): each corner's radiance at every frame, its reflected
//! part smoothed over the corners of the same vertex within the smoothing angle (module docs of
//! [`crate::output`]), read by final gather at the corners where the solve kept its links.

use super::{ObjectOutput, Solution, QUAD_CORNERS, TRI_CORNERS};
use crate::scene::Scene;
use rayon::prelude::*;

impl Solution {
    /// Fill the per-object corner radiance of every frame (see the module docs).
    pub(super) fn reconstruct(&mut self, scene: &Scene, smoothing_angle: f64) {
        let cos_limit = smoothing_angle.cos();
        let nframes = self.frames.count;
        let mut negatives = 0u64;
        let mut outputs = Vec::with_capacity(scene.objects.len());
        for (oi, obj) in scene.objects.iter().enumerate() {
            let mesh = &obj.mesh;
            // Corner slots, their face, face-parameter position and vertex.
            let mut slots: Vec<(usize, [f64; 2], u32)> =
                Vec::with_capacity(mesh.face_indices.len());
            let mut offset = 0usize;
            let mut face_start = Vec::with_capacity(mesh.face_sizes.len());
            for (fi, &n) in mesh.face_sizes.iter().enumerate() {
                face_start.push(offset);
                for c in 0..n as usize {
                    let uv = if n == 3 {
                        TRI_CORNERS[c]
                    } else {
                        QUAD_CORNERS[c.min(3)]
                    };
                    slots.push((fi, uv, mesh.face_indices[offset + c]));
                }
                offset += n as usize;
            }
            // Face normals (object space; rigid motions keep the angles between them).
            let normals: Vec<glam::DVec3> = (0..mesh.face_sizes.len())
                .map(|fi| {
                    let p = self.patch_of[oi][fi];
                    if p == u32::MAX {
                        glam::DVec3::ZERO
                    } else {
                        self.parts[0].transport.patches[p as usize]
                            .place(&glam::DAffine3::IDENTITY)
                            .normal
                    }
                })
                .collect();
            // Neighbour lists: corners at the same vertex with normals within the angle.
            let mut by_vertex: std::collections::HashMap<u32, Vec<usize>> =
                std::collections::HashMap::new();
            for (s, &(_, _, v)) in slots.iter().enumerate() {
                by_vertex.entry(v).or_default().push(s);
            }
            let neighbours: Vec<Vec<usize>> = slots
                .iter()
                .enumerate()
                .map(|(s, &(f, _, v))| {
                    by_vertex[&v]
                        .iter()
                        .copied()
                        .filter(|&o| {
                            o == s || normals[slots[o].0].dot(normals[f]) >= cos_limit - 1e-12
                        })
                        .collect()
                })
                .collect();
            // Corners that are one point of one surface: the same vertex, the same plane, the
            // same material and sidedness. The final gather reads the point once, at the
            // first of them.
            let patches = &self.parts[0].transport.patches;
            let two_sided = |p: u32| scene.objects[patches[p as usize].object as usize].two_sided;
            let same_point = |a: usize, b: usize| {
                let (fa, fb) = (slots[a].0, slots[b].0);
                let (pa, pb) = (self.patch_of[oi][fa], self.patch_of[oi][fb]);
                pa != u32::MAX
                    && pb != u32::MAX
                    && normals[fa].dot(normals[fb]) >= 1.0 - 1e-9
                    && obj.reflectance[fa] == obj.reflectance[fb]
                    && obj.shown(fa) == obj.shown(fb)
                    && obj.emission[fa] == obj.emission[fb]
                    && two_sided(pa) == two_sided(pb)
            };
            let first: Vec<usize> = (0..slots.len())
                .map(|s| {
                    by_vertex[&slots[s].2]
                        .iter()
                        .copied()
                        .find(|&o| o == s || same_point(o, s))
                        .unwrap_or(s)
                })
                .collect();
            // A first corner whose coincident corners go all the way round their vertex (corner
            // angles summing to 2π: a vertex inside one flat surface) is gathered at the vertex
            // itself, as Cycles bakes a vertex: there no neighbouring face is out of the plane
            // for shadow rays to graze. Elsewhere (an edge, a crease, a material border) it is
            // gathered 1 % of the way into its own face.
            let angle = |s: usize| {
                let f = slots[s].0;
                let (start, n) = (face_start[f], mesh.face_sizes[f] as usize);
                let c = s - start; // slots are the corners in face order
                let at = |k: usize| {
                    glam::DVec3::from(mesh.positions[mesh.face_indices[start + k % n] as usize])
                };
                (at(c + n - 1) - at(c)).angle_between(at(c + 1) - at(c))
            };
            let mut round = vec![0.0f64; slots.len()];
            for s in 0..slots.len() {
                round[first[s]] += angle(s);
            }
            let at_vertex: Vec<bool> = round
                .iter()
                .map(|a| (a - std::f64::consts::TAU).abs() < 1e-6)
                .collect();
            let this = &*self;
            // The final gather, point by point over every frame (a point's links with a
            // constant kernel are weighed once for all frames).
            let all_frames: Vec<usize> = (0..nframes).collect();
            let values = self.root_values();
            let gathered: Vec<Option<Vec<[f64; 3]>>> = if self.parts.iter().any(|p| p.final_gather)
            {
                let own: Vec<Option<Vec<[f64; 3]>>> = slots
                    .par_iter()
                    .enumerate()
                    .map(|(si, &(f, uv, _))| {
                        if first[si] != si {
                            return None;
                        }
                        // Elsewhere than inside a flat surface, a point 1 % of the way in from
                        // the corner: at the corner itself shadow rays would graze the
                        // neighbouring faces.
                        let c = if mesh.face_sizes[f] == 3 {
                            [1.0 / 3.0; 2]
                        } else {
                            [0.5; 2]
                        };
                        let inner = if at_vertex[si] {
                            uv
                        } else {
                            [uv[0] + 0.01 * (c[0] - uv[0]), uv[1] + 0.01 * (c[1] - uv[1])]
                        };
                        this.gathered_frames_with(oi, f, inner, &all_frames, Some(&values))
                    })
                    .collect();
                own
            } else {
                Vec::new()
            };
            let per_frame: Vec<(Vec<f32>, u64)> = (0..nframes)
                .into_par_iter()
                .map(|frame| {
                    let part = this.part_for(frame);
                    let t = this.frames.time(frame);
                    let raw: Vec<([f64; 3], f64)> = slots
                        .iter()
                        .enumerate()
                        .map(|(si, &(f, uv, _))| {
                            let Some((p, on_patch)) = this.locate(oi, f, uv) else {
                                return ([0.0; 3], 0.0);
                            };
                            let (value, area) = this.leaf_value(part, p, on_patch, t);
                            if let Some(Some(v)) = gathered.get(first[si]) {
                                return (v[frame], area);
                            }
                            (value, area)
                        })
                        .collect();
                    // Emission at this frame per face: what smoothing leaves out.
                    let scale = match obj.emission_scale.len() {
                        0 => 1.0,
                        1 => obj.emission_scale[0],
                        n => obj.emission_scale[frame.min(n - 1)],
                    };
                    let emitted = |f: usize| {
                        let e = obj.emission[f];
                        [e[0] * scale, e[1] * scale, e[2] * scale]
                    };
                    let mut out = Vec::with_capacity(slots.len() * 3);
                    let mut neg = 0u64;
                    for (s, nb) in neighbours.iter().enumerate() {
                        let f = slots[s].0;
                        let (rho, shown, e) = (obj.reflectance[f], obj.shown(f), emitted(f));
                        for c in 0..3 {
                            // B = Lₑ + ρ·H: the irradiance term H is continuous across
                            // faces of different materials, Lₑ and ρ are not. The bake
                            // shows Lₑ + ρ_shown·H (`Object::shown_reflectance`).
                            let v = if rho[c] > 0.0 {
                                let mut acc = 0.0;
                                let mut w = 0.0;
                                for &o in nb {
                                    let fo = slots[o].0;
                                    let ro = obj.reflectance[fo][c];
                                    if ro > 0.0 {
                                        let (vo, a) = raw[o];
                                        acc += a * (vo[c] - emitted(fo)[c]) / ro;
                                        w += a;
                                    }
                                }
                                let h = if w > 0.0 { acc / w } else { 0.0 };
                                e[c] + shown[c] * h
                            } else {
                                raw[s].0[c]
                            };
                            if v < 0.0 {
                                neg += 1;
                            }
                            out.push(v.max(0.0) as f32);
                        }
                    }
                    (out, neg)
                })
                .collect();
            let mut radiance = Vec::with_capacity(nframes * slots.len() * 3);
            for (v, n) in per_frame {
                radiance.extend(v);
                negatives += n;
            }
            outputs.push(ObjectOutput {
                name: obj.name.clone(),
                corners: slots.len(),
                radiance,
            });
        }
        self.objects = outputs;
        self.stats.negative_clamped = negatives;
    }
}
