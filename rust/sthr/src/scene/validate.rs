//! Validation of a scene before any long work: every object, face, light and frame checked, with
//! an error that names what is wrong; the duplicate faces (found in the sibling module
//! `duplicates`) skipped and reported.

use super::*;

impl Scene {
    /// Check everything a solve relies on (DESIGN.md §6). Zero-area faces (judged by each face's
    /// own shape) and duplicated faces are skipped and listed in the report with a warning
    /// naming their objects; an error is returned if nothing usable is left.
    ///
    /// # Errors
    /// The first problem found, naming the object, face, light or frame.
    pub fn validate(&self) -> Result<ValidationReport> {
        let fr = self.frames;
        if fr.count == 0 {
            return Err(Error::InvalidFrameRange(
                "the frame range has no frame".into(),
            ));
        }
        if !(fr.fps.is_finite() && fr.fps > 0.0) {
            return Err(Error::InvalidFrameRange(format!(
                "frames per second must be > 0, got {}",
                fr.fps
            )));
        }
        let mut report = ValidationReport::default();
        for obj in &self.objects {
            validate_object(obj, fr)?;
        }
        let mut usable = 0usize;
        let mut faceless = Vec::new();
        let mut degenerate_only = Vec::new();
        for (oi, obj) in self.objects.iter().enumerate() {
            let before = report.degenerate_faces.len();
            let mut offset = 0usize;
            for (fi, &n) in obj.mesh.face_sizes.iter().enumerate() {
                let idx = &obj.mesh.face_indices[offset..offset + n as usize];
                offset += n as usize;
                let pts: Vec<[f64; 3]> = idx
                    .iter()
                    .map(|&i| obj.mesh.positions[i as usize])
                    .collect();
                if degenerate(&pts) {
                    report.degenerate_faces.push((oi, fi));
                } else {
                    usable += 1;
                }
            }
            let skipped = report.degenerate_faces.len() - before;
            if obj.mesh.face_sizes.is_empty() {
                faceless.push(obj.name.as_str());
            } else if skipped == obj.mesh.face_sizes.len() {
                degenerate_only.push(obj.name.as_str());
            } else if skipped > 0 {
                report.warnings.push(format!(
                    "object '{}': {skipped} of its {} faces have zero area and were skipped ({})",
                    obj.name,
                    obj.mesh.face_sizes.len(),
                    list_faces(report.degenerate_faces[before..].iter().map(|f| f.1))
                ));
            }
        }
        if usable == 0 {
            return Err(Error::EmptyScene(if self.objects.is_empty() {
                "the scene has no object".into()
            } else {
                let mut parts = Vec::new();
                if !degenerate_only.is_empty() {
                    parts.push(format!(
                        "every face of {} has zero area",
                        list_names(&degenerate_only)
                    ));
                }
                if !faceless.is_empty() {
                    parts.push(format!("{} has no faces", list_names(&faceless)));
                }
                format!("no face with a non-zero area is left: {}", parts.join("; "))
            }));
        }
        for name in &degenerate_only {
            report.warnings.push(format!(
                "object '{name}': every face has zero area; the object is skipped"
            ));
        }
        if !faceless.is_empty() {
            report.warnings.push(format!(
                "{} has no faces and is skipped",
                list_names(&faceless)
            ));
        }
        for light in &self.lights {
            validate_light(light, fr)?;
        }
        report.duplicate_faces = self.duplicate_faces(&report.degenerate_faces);
        self.warn_duplicates(&report.duplicate_faces, &mut report.warnings);
        report.skipped_faces = report.degenerate_faces.clone();
        report
            .skipped_faces
            .extend(report.duplicate_faces.iter().map(|d| d.face));
        report.skipped_faces.sort_unstable();
        if !self.emits_light() {
            report.warnings.push(
                "nothing in the scene emits light (no light with a non-zero intensity, no face \
                 with a non-zero emission): every radiance is zero"
                    .into(),
            );
        }
        Ok(report)
    }
}

/// Vector area of a polygon, ½ Σᵢ (pᵢ − p₀) × (pᵢ₊₁ − p₀): its right-hand normal × area.
pub(super) fn vector_area(pts: &[[f64; 3]]) -> [f64; 3] {
    let mut s = [0.0; 3];
    for i in 1..pts.len().saturating_sub(1) {
        let a = sub(pts[i], pts[0]);
        let b = sub(pts[i + 1], pts[0]);
        s[0] += 0.5 * (a[1] * b[2] - a[2] * b[1]);
        s[1] += 0.5 * (a[2] * b[0] - a[0] * b[2]);
        s[2] += 0.5 * (a[0] * b[1] - a[1] * b[0]);
    }
    s
}

/// Whether a polygon (object space) has no usable area: collinear or coincident corners,
/// area ≤ [`DEGENERATE_AREA`] × (longest edge)², or a non-finite area.
pub(super) fn degenerate(pts: &[[f64; 3]]) -> bool {
    let edge = longest_edge(pts);
    let area = polygon_area(pts);
    !(edge > 0.0 && area.is_finite() && area > DEGENERATE_AREA * edge * edge)
}

pub(super) fn longest_edge(pts: &[[f64; 3]]) -> f64 {
    let mut m = 0.0f64;
    for i in 0..pts.len() {
        let d = sub(pts[(i + 1) % pts.len()], pts[i]);
        m = m.max((d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt());
    }
    m
}

/// "faces 1, 5, 9" (at most eight listed).
pub(super) fn list_faces(faces: impl Iterator<Item = usize>) -> String {
    let all: Vec<usize> = faces.collect();
    let shown: Vec<String> = all.iter().take(8).map(ToString::to_string).collect();
    let more = if all.len() > 8 {
        format!(" and {} more", all.len() - 8)
    } else {
        String::new()
    };
    format!(
        "face{} {}{more}",
        if all.len() == 1 { "" } else { "s" },
        shown.join(", ")
    )
}

/// "objects 'A', 'B' and 'C'" (at most eight named).
pub(super) fn list_names(names: &[&str]) -> String {
    let shown: Vec<String> = names.iter().take(8).map(|n| format!("'{n}'")).collect();
    let text = if names.len() > 8 {
        format!("{} and {} more", shown.join(", "), names.len() - 8)
    } else if shown.len() > 1 {
        format!(
            "{} and {}",
            shown[..shown.len() - 1].join(", "),
            shown[shown.len() - 1]
        )
    } else {
        shown.join("")
    };
    format!("object{} {text}", if names.len() == 1 { "" } else { "s" })
}

pub(super) fn check_track_len(
    owner: &str,
    what: &str,
    got: usize,
    frames: usize,
    allow_empty: bool,
) -> Result<()> {
    if (allow_empty && got == 0) || got == 1 || got == frames {
        Ok(())
    } else {
        Err(Error::FrameCountMismatch {
            owner: owner.to_string(),
            what: what.to_string(),
            got,
            expected: frames,
        })
    }
}

pub(super) fn validate_object(obj: &Object, fr: FrameRange) -> Result<()> {
    let name = &obj.name;
    let mesh = &obj.mesh;
    let nf = mesh.face_sizes.len();
    let corners: usize = mesh.face_sizes.iter().map(|&n| n as usize).sum();
    if corners != mesh.face_indices.len() {
        return Err(Error::MismatchedArrays {
            object: name.clone(),
            reason: format!(
                "face sizes add up to {corners} corners but {} face indices were given",
                mesh.face_indices.len()
            ),
        });
    }
    if obj.reflectance.len() != nf {
        return Err(Error::MismatchedArrays {
            object: name.clone(),
            reason: format!("{} faces but {} reflectances", nf, obj.reflectance.len()),
        });
    }
    if !obj.shown_reflectance.is_empty() && obj.shown_reflectance.len() != nf {
        return Err(Error::MismatchedArrays {
            object: name.clone(),
            reason: format!(
                "{} faces but {} shown reflectances",
                nf,
                obj.shown_reflectance.len()
            ),
        });
    }
    if obj.emission.len() != nf {
        return Err(Error::MismatchedArrays {
            object: name.clone(),
            reason: format!("{} faces but {} emissions", nf, obj.emission.len()),
        });
    }
    for p in &mesh.positions {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite {
                owner: format!("object '{name}'"),
                what: "vertex positions".into(),
                frame: None,
            });
        }
    }
    let mut offset = 0usize;
    for (fi, &n) in mesh.face_sizes.iter().enumerate() {
        if !(n == 3 || n == 4) {
            return Err(Error::InvalidFace {
                object: name.clone(),
                face: fi,
                reason: format!(
                    "has {n} corners; only triangles and quads are supported (triangulate n-gons)"
                ),
            });
        }
        for &vi in &mesh.face_indices[offset..offset + n as usize] {
            if vi as usize >= mesh.positions.len() {
                return Err(Error::InvalidFace {
                    object: name.clone(),
                    face: fi,
                    reason: format!(
                        "vertex index {vi} out of range ({} vertices)",
                        mesh.positions.len()
                    ),
                });
            }
        }
        offset += n as usize;
        let rho = obj.reflectance[fi];
        if !rho.iter().all(|v| v.is_finite() && (0.0..1.0).contains(v)) {
            return Err(Error::InvalidMaterial {
                object: name.clone(),
                face: fi,
                reason: format!("reflectance {rho:?} must lie in [0, 1) per channel"),
            });
        }
        if let Some(&shown) = obj.shown_reflectance.get(fi) {
            let ok = (0..3).all(|c| {
                shown[c].is_finite()
                    && (0.0..1.0).contains(&shown[c])
                    && (rho[c] > 0.0 || shown[c] == 0.0)
            });
            if !ok {
                return Err(Error::InvalidMaterial {
                    object: name.clone(),
                    face: fi,
                    reason: format!(
                        "shown reflectance {shown:?} must lie in [0, 1) per channel, and be 0 \
                         where the reflectance {rho:?} is"
                    ),
                });
            }
        }
        let le = obj.emission[fi];
        if !le.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(Error::InvalidMaterial {
                object: name.clone(),
                face: fi,
                reason: format!("emission {le:?} must be finite and ≥ 0"),
            });
        }
        if le.iter().any(|v| *v > MAX_RADIANCE) {
            return Err(Error::InvalidMaterial {
                object: name.clone(),
                face: fi,
                reason: format!(
                    "emission {le:?} is too large: emitted radiance is limited to {MAX_RADIANCE:e} W·sr⁻¹·m⁻²"
                ),
            });
        }
    }
    check_track_len(
        &format!("object '{name}'"),
        "emission_scale",
        obj.emission_scale.len(),
        fr.count,
        true,
    )?;
    let peak = obj
        .emission
        .iter()
        .flatten()
        .copied()
        .fold(0.0f64, f64::max);
    for (i, s) in obj.emission_scale.iter().enumerate() {
        if !(s.is_finite() && *s >= 0.0) {
            return Err(Error::InvalidMaterial {
                object: name.clone(),
                face: 0,
                reason: format!(
                    "emission_scale at frame {} is {s}; must be finite and ≥ 0",
                    fr.number(i)
                ),
            });
        }
        if s * peak > MAX_RADIANCE {
            return Err(Error::InvalidMaterial {
                object: name.clone(),
                face: 0,
                reason: format!(
                    "emission_scale {s} at frame {} makes the emission {:e}, more than the limit of {MAX_RADIANCE:e} W·sr⁻¹·m⁻²",
                    fr.number(i),
                    s * peak
                ),
            });
        }
    }
    if obj.world_from_object.is_empty() {
        return Err(Error::FrameCountMismatch {
            owner: format!("object '{name}'"),
            what: "world_from_object".into(),
            got: 0,
            expected: fr.count,
        });
    }
    check_track_len(
        &format!("object '{name}'"),
        "world_from_object",
        obj.world_from_object.len(),
        fr.count,
        false,
    )?;
    // Object-space box of the vertices the faces use, for the placement bound below.
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for &vi in &mesh.face_indices {
        let p = mesh.positions[vi as usize];
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let first_mirrored = obj.world_from_object.first().map(|m| determinant3(m) < 0.0);
    for (i, m) in obj.world_from_object.iter().enumerate() {
        let frame = fr.number(i);
        if !m.iter().flatten().all(|v| v.is_finite()) {
            return Err(Error::NonFinite {
                owner: format!("object '{name}'"),
                what: "world_from_object".into(),
                frame: Some(frame),
            });
        }
        crate::motion::Trs::from_matrix(m).map_err(|reason| Error::InvalidTransform {
            object: name.clone(),
            frame,
            reason,
        })?;
        if first_mirrored != Some(determinant3(m) < 0.0) {
            let (now, then) = if determinant3(m) < 0.0 {
                ("mirrored", "not")
            } else {
                ("not mirrored", "it is")
            };
            return Err(Error::InvalidTransform {
                object: name.clone(),
                frame,
                reason: format!(
                    "{now} (the sign of its determinant) while at frame {} {then}: an object may \
                     be mirrored for the whole animation, but a scale that changes sign during it \
                     passes through zero",
                    fr.start
                ),
            });
        }
        if lo[0].is_finite() {
            for k in 0..8 {
                let c = [
                    if k & 1 == 0 { lo[0] } else { hi[0] },
                    if k & 2 == 0 { lo[1] } else { hi[1] },
                    if k & 4 == 0 { lo[2] } else { hi[2] },
                ];
                let w = apply(m, c);
                if !w.iter().all(|v| v.abs() <= MAX_COORDINATE) {
                    return Err(Error::InvalidTransform {
                        object: name.clone(),
                        frame,
                        reason: format!(
                            "placing vertices at {w:?}, farther than {MAX_COORDINATE:e} m from the origin"
                        ),
                    });
                }
            }
        }
    }
    Ok(())
}

pub(super) fn validate_light(light: &Light, fr: FrameRange) -> Result<()> {
    let owner = format!("light '{}'", light.name);
    let bad = |reason: String| Error::InvalidLight {
        light: light.name.clone(),
        reason,
    };
    // A sun has no position, a point light no direction, an environment neither.
    let needs_pos = matches!(light.kind, LightKind::Point | LightKind::Spot { .. });
    let needs_dir = matches!(light.kind, LightKind::Spot { .. } | LightKind::Sun);
    if needs_pos && light.position.is_empty() {
        return Err(bad("a point or spot light needs a position".into()));
    }
    if needs_dir && light.direction.is_empty() {
        return Err(bad("a spot or sun light needs a direction".into()));
    }
    if light.color.is_empty() || light.intensity.is_empty() {
        return Err(bad("needs a colour and an intensity".into()));
    }
    if !(light.radius.is_finite() && (0.0..=MAX_COORDINATE).contains(&light.radius)) {
        return Err(bad(format!(
            "radius {} must be finite and ≥ 0",
            light.radius
        )));
    }
    for (what, len) in [
        ("position", light.position.len()),
        ("direction", light.direction.len()),
        ("color", light.color.len()),
        ("intensity", light.intensity.len()),
    ] {
        check_track_len(&owner, what, len, fr.count, true)?;
    }
    // Tracks a light's kind does not use are not checked.
    let used: [(&str, &[[f64; 3]], bool); 3] = [
        ("position", &light.position, needs_pos),
        ("direction", &light.direction, needs_dir),
        ("color", &light.color, true),
    ];
    for (what, values, needed) in used {
        if let Some(i) = values
            .iter()
            .position(|p| needed && !p.iter().all(|v| v.is_finite()))
        {
            return Err(Error::NonFinite {
                owner: owner.clone(),
                what: what.into(),
                frame: Some(fr.number(i)),
            });
        }
    }
    for (i, d) in light.direction.iter().enumerate().filter(|_| needs_dir) {
        if (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < 1e-12 {
            return Err(bad(format!("zero direction at frame {}", fr.number(i))));
        }
    }
    for (i, c) in light.color.iter().enumerate() {
        if c.iter().any(|v| *v < 0.0) {
            return Err(bad(format!("negative colour at frame {}", fr.number(i))));
        }
    }
    for (i, v) in light.intensity.iter().enumerate() {
        if !(v.is_finite() && *v >= 0.0) {
            return Err(bad(format!(
                "intensity {v} at frame {} must be finite and ≥ 0",
                fr.number(i)
            )));
        }
    }
    let n = light.color.len().max(light.intensity.len());
    for i in 0..n {
        let c = track(&light.color, i).unwrap_or([0.0; 3]);
        let s = track(&light.intensity, i).unwrap_or(0.0);
        let peak = c.iter().fold(0.0f64, |m, v| m.max(v * s));
        if peak > MAX_RADIANCE || c.iter().any(|v| *v > MAX_RADIANCE) {
            return Err(bad(format!(
                "colour × intensity {peak:e} at frame {} is too large (the limit is {MAX_RADIANCE:e})",
                fr.number(i)
            )));
        }
    }
    for (i, p) in light.position.iter().enumerate().filter(|_| needs_pos) {
        if p.iter().any(|v| v.abs() > MAX_COORDINATE) {
            return Err(bad(format!(
                "position {p:?} at frame {} is farther than {MAX_COORDINATE:e} m from the origin",
                fr.number(i)
            )));
        }
    }
    if let LightKind::Spot { cone_angle, blend } = light.kind {
        if !(cone_angle > 0.0 && cone_angle <= std::f64::consts::PI) {
            return Err(bad(format!(
                "cone angle {cone_angle} rad must lie in (0, π]"
            )));
        }
        if !(0.0..=1.0).contains(&blend) {
            return Err(bad(format!("blend {blend} must lie in [0, 1]")));
        }
    }
    Ok(())
}
