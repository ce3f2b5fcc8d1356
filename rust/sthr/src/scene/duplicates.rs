//! Duplicate faces (DESIGN.md §6): faces that coincide with another face moving with them,
//! found before a solve so that their light is not counted twice, and the warning that names
//! them. The solve skips them and shows them with the radiance of the face they duplicate.

use super::validate::{list_faces, longest_edge, vector_area};
use super::*;

impl Scene {
    /// Faces that coincide with another face moving with them (same object, or objects with
    /// identical `world_from_object` tracks): the same corners in the world within a millionth
    /// of the face's size. Of each set of coincident faces the one with the largest emission is
    /// kept (the first one on a tie). `degenerate` faces are left out.
    #[must_use]
    pub fn duplicate_faces(&self, degenerate: &[(usize, usize)]) -> Vec<DuplicateFace> {
        use std::collections::{HashMap, HashSet};
        let skip: HashSet<(usize, usize)> = degenerate.iter().copied().collect();
        // Objects grouped by identical motion.
        let mut groups: HashMap<Vec<u64>, Vec<usize>> = HashMap::new();
        for (oi, o) in self.objects.iter().enumerate() {
            let key = o
                .world_from_object
                .iter()
                .flatten()
                .flatten()
                .map(|v| v.to_bits())
                .collect();
            groups.entry(key).or_default().push(oi);
        }
        let mut groups: Vec<Vec<usize>> = groups.into_values().collect();
        groups.sort_unstable();
        let mut out = Vec::new();
        for group in groups {
            // Key: the face's size class and its corners quantised on a grid of a millionth of
            // that size, sorted. Faces with equal keys are compared corner by corner.
            type Key = (i32, Vec<[i64; 3]>);
            type Face = ((usize, usize), Vec<[f64; 3]>, [f64; 3], bool);
            let mut buckets: HashMap<Key, Vec<Face>> = HashMap::new();
            for &oi in &group {
                let o = &self.objects[oi];
                let m = o.world_from_object[0];
                let mut offset = 0usize;
                for (fi, &n) in o.mesh.face_sizes.iter().enumerate() {
                    let idx = &o.mesh.face_indices[offset..offset + n as usize];
                    offset += n as usize;
                    if skip.contains(&(oi, fi)) {
                        continue;
                    }
                    let pts: Vec<[f64; 3]> = idx
                        .iter()
                        .map(|&i| apply(&m, o.mesh.positions[i as usize]))
                        .collect();
                    let size = longest_edge(&pts);
                    if !(size > 0.0 && size.is_finite()) {
                        continue;
                    }
                    let class = (size * COINCIDENT).log2().floor() as i32;
                    let step = 2f64.powi(class);
                    let q: Vec<[i64; 3]> = pts
                        .iter()
                        .map(|p| p.map(|v| (v / step).round()))
                        .take_while(|c| c.iter().all(|v| v.abs() < 9e15))
                        .map(|c| c.map(|v| v as i64))
                        .collect();
                    if q.len() != pts.len() {
                        continue; // beyond f64 resolution at this size: not compared
                    }
                    let mut q = q;
                    q.sort_unstable();
                    // The side that receives: the winding's normal, reversed by a mirror or
                    // flip_normals (the same for every object of the group but flip_normals).
                    let mut front = vector_area(&pts);
                    if o.front_reversed() {
                        front = front.map(|v| -v);
                    }
                    buckets.entry((class, q)).or_default().push((
                        (oi, fi),
                        pts,
                        front,
                        o.two_sided,
                    ));
                }
            }
            for faces in buckets.into_values().filter(|b| b.len() > 1) {
                // Split the bucket into sets of faces that coincide with each other.
                let mut sets: Vec<Vec<usize>> = Vec::new();
                // Two one-sided faces back to back are a wall lit on both sides, not a
                // duplicate: each receives on its own side.
                for (i, (_, pts, front, two)) in faces.iter().enumerate() {
                    let tol = COINCIDENT * longest_edge(pts);
                    match sets.iter_mut().find(|set| {
                        let other = &faces[set[0]];
                        let same_side = (0..3).map(|k| front[k] * other.2[k]).sum::<f64>() > 0.0;
                        (same_side || *two || other.3) && corner_map(pts, &other.1, tol).is_some()
                    }) {
                        Some(set) => set.push(i),
                        None => sets.push(vec![i]),
                    }
                }
                for set in sets.into_iter().filter(|s| s.len() > 1) {
                    let keep = set
                        .iter()
                        .copied()
                        .min_by(|&a, &b| {
                            let (ea, eb) = (
                                self.face_emission(faces[a].0),
                                self.face_emission(faces[b].0),
                            );
                            eb.total_cmp(&ea).then(faces[a].0.cmp(&faces[b].0))
                        })
                        .unwrap_or(set[0]);
                    for &i in set.iter().filter(|&&i| i != keep) {
                        let tol = 2.0 * COINCIDENT * longest_edge(&faces[i].1);
                        out.push(DuplicateFace {
                            face: faces[i].0,
                            twin: faces[keep].0,
                            corner_map: corner_map(&faces[i].1, &faces[keep].1, tol)
                                .unwrap_or([0, 1, 2, 3]),
                        });
                    }
                }
            }
        }
        out.sort_unstable_by_key(|d| d.face);
        out
    }

    pub(super) fn face_emission(&self, (oi, fi): (usize, usize)) -> f64 {
        self.objects[oi].emission[fi]
            .iter()
            .copied()
            .fold(0.0, f64::max)
    }

    pub(super) fn warn_duplicates(&self, dups: &[DuplicateFace], warnings: &mut Vec<String>) {
        let mut pairs: Vec<((usize, usize), Vec<usize>)> = Vec::new();
        for d in dups {
            let key = (d.face.0, d.twin.0);
            match pairs.iter_mut().find(|p| p.0 == key) {
                Some(p) => p.1.push(d.face.1),
                None => pairs.push((key, vec![d.face.1])),
            }
        }
        for ((o, t), faces) in pairs {
            let (name, twin) = (&self.objects[o].name, &self.objects[t].name);
            let whom = if o == t {
                "other faces of the same object".to_string()
            } else {
                format!("faces of object '{twin}'")
            };
            warnings.push(format!(
                "object '{name}': {} faces coincide with {whom} and were skipped, so that their \
                 light is not counted twice; they show the radiance of the faces they duplicate ({})",
                faces.len(),
                list_faces(faces.iter().copied())
            ));
        }
    }
}

/// For each corner of `a`, the corner of `b` within `tol` of it, when the two polygons have the
/// same corners (each corner of `b` used once).
fn corner_map(a: &[[f64; 3]], b: &[[f64; 3]], tol: f64) -> Option<[u8; 4]> {
    if a.len() != b.len() {
        return None;
    }
    let mut map = [0u8, 1, 2, 3];
    let mut used = [false; 4];
    for (i, p) in a.iter().enumerate() {
        let j = (0..b.len()).find(|&j| {
            let d = sub(*p, b[j]);
            !used[j] && (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() <= tol
        })?;
        used[j] = true;
        map[i] = j as u8;
    }
    Some(map)
}
