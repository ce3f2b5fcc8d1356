//! The input model: objects (meshes in object space, per-face materials, a rigid motion), lights,
//! and the frame range; the versioned JSON scene format; validation (DESIGN.md §6).
//!
//! Units are radiance throughout (W·sr⁻¹·m⁻²): a face's `emission` is its emitted radiance Lₑ, and
//! its outgoing radiance is L = Lₑ + (ρ/π)·E_irr. Point and spot intensities are radiant
//! intensities (W/sr); a sun's `intensity` is its irradiance on a surface facing it (W/m²).
//!
//! Time: frame `i` (0-based index into the range) is at t = i / fps; the animation spans
//! [0, count / fps). Per-frame tracks hold one value (constant) or one value per frame.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Version of the JSON scene format written and read by this library.
pub const SCENE_FORMAT_VERSION: u32 = 1;

/// The frames of the animation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameRange {
    /// Number of the first frame (Blender's `frame_start`); only used for names and messages.
    pub start: i64,
    /// Number of frames, at least 1.
    pub count: usize,
    /// Frames per second, > 0.
    pub fps: f64,
}

impl FrameRange {
    /// Time of frame index `i` (0-based): t = i / fps.
    #[must_use]
    pub fn time(&self, i: usize) -> f64 {
        i as f64 / self.fps
    }
    /// Length of the animation, count / fps.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.count as f64 / self.fps
    }
    /// Scene frame number of index `i`.
    #[must_use]
    pub fn number(&self, i: usize) -> i64 {
        self.start + i as i64
    }
}

/// A polygon mesh in object space: triangles and quads.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    /// Vertex positions in object space.
    pub positions: Vec<[f64; 3]>,
    /// Number of corners of each face (3 or 4).
    pub face_sizes: Vec<u32>,
    /// Vertex index of each face corner, faces one after the other (Blender's loop order).
    pub face_indices: Vec<u32>,
}

/// A row-major 4×4 affine matrix (Blender's `matrix_world` layout, last row 0 0 0 1).
pub type Matrix4 = [[f64; 4]; 4];

/// The identity matrix.
pub const IDENTITY: Matrix4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// A translation matrix.
#[must_use]
pub fn translation(x: f64, y: f64, z: f64) -> Matrix4 {
    let mut m = IDENTITY;
    m[0][3] = x;
    m[1][3] = y;
    m[2][3] = z;
    m
}

/// An object: a mesh, per-face materials and a rigid motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    /// Name used in messages and outputs.
    pub name: String,
    /// Geometry in object space.
    pub mesh: Mesh,
    /// Diffuse reflectance ρ per face, RGB in [0, 1).
    pub reflectance: Vec<[f64; 3]>,
    /// Emitted radiance Lₑ per face, RGB, ≥ 0 (W·sr⁻¹·m⁻²).
    pub emission: Vec<[f64; 3]>,
    /// Optional per-frame multiplier of `emission` (empty = 1).
    #[serde(default)]
    pub emission_scale: Vec<f64>,
    /// world_from_object per frame (1 entry = static).
    pub world_from_object: Vec<Matrix4>,
    /// Faces emit and receive on both sides with one radiance, like a thin sheet (default: front
    /// side only, counter-clockwise).
    #[serde(default)]
    pub two_sided: bool,
}

/// Kind of an analytic light.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum LightKind {
    /// Isotropic point light; `intensity` in W/sr.
    Point,
    /// Spot light with a full cone angle (radians) and Blender's blend in [0, 1].
    Spot {
        /// Full opening angle of the cone, radians, in (0, π].
        cone_angle: f64,
        /// Softness of the cone edge, [0, 1].
        blend: f64,
    },
    /// Directional light; `intensity` is the irradiance (W/m²) on a surface facing it.
    Sun,
}

/// A point, spot or sun light with per-frame tracks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Name used in messages.
    pub name: String,
    /// Kind and shape parameters.
    pub kind: LightKind,
    /// World position per frame (ignored for suns).
    #[serde(default)]
    pub position: Vec<[f64; 3]>,
    /// World direction the light points to, per frame (spot and sun).
    #[serde(default)]
    pub direction: Vec<[f64; 3]>,
    /// RGB colour per frame.
    pub color: Vec<[f64; 3]>,
    /// Intensity per frame: W/sr (point, spot) or W/m² (sun).
    pub intensity: Vec<f64>,
}

/// A whole scene: what one solve works on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Format version ([`SCENE_FORMAT_VERSION`]).
    #[serde(default = "default_version")]
    pub version: u32,
    /// Frames of the animation.
    pub frames: FrameRange,
    /// Objects.
    #[serde(default)]
    pub objects: Vec<Object>,
    /// Analytic lights.
    #[serde(default)]
    pub lights: Vec<Light>,
}

fn default_version() -> u32 {
    SCENE_FORMAT_VERSION
}

/// What validation found that is not an error.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ValidationReport {
    /// Faces with (near) zero area, skipped: (object index, face index).
    pub skipped_faces: Vec<(usize, usize)>,
}

impl Scene {
    /// An empty scene over `count` frames starting at frame `start`.
    #[must_use]
    pub fn new(start: i64, count: usize, fps: f64) -> Self {
        Scene {
            version: SCENE_FORMAT_VERSION,
            frames: FrameRange { start, count, fps },
            objects: Vec::new(),
            lights: Vec::new(),
        }
    }

    /// Parse a scene from JSON text.
    ///
    /// # Errors
    /// [`Error::Parse`] on malformed JSON or an unsupported version.
    pub fn from_json(text: &str) -> Result<Self> {
        let scene: Scene = serde_json::from_str(text).map_err(|e| Error::Parse(e.to_string()))?;
        if scene.version != SCENE_FORMAT_VERSION {
            return Err(Error::Parse(format!(
                "unsupported scene format version {} (this build reads {SCENE_FORMAT_VERSION})",
                scene.version
            )));
        }
        Ok(scene)
    }

    /// Read a scene file.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be read, [`Error::Parse`] if it is not a scene.
    pub fn read(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let text = std::fs::read_to_string(path.as_ref()).map_err(|e| Error::io(&path, e))?;
        Self::from_json(&text)
    }

    /// Serialise to JSON text.
    #[must_use]
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Add an object with uniform material; returns its index.
    pub fn add_object(
        &mut self,
        name: impl Into<String>,
        mesh: Mesh,
        reflectance: [f64; 3],
        emission: [f64; 3],
        world_from_object: Vec<Matrix4>,
    ) -> usize {
        let n = mesh.face_sizes.len();
        self.objects.push(Object {
            name: name.into(),
            mesh,
            reflectance: vec![reflectance; n],
            emission: vec![emission; n],
            emission_scale: Vec::new(),
            world_from_object,
            two_sided: false,
        });
        self.objects.len() - 1
    }

    /// Add a light; returns its index.
    pub fn add_light(&mut self, light: Light) -> usize {
        self.lights.push(light);
        self.lights.len() - 1
    }

    /// Total number of faces.
    #[must_use]
    pub fn face_count(&self) -> usize {
        self.objects.iter().map(|o| o.mesh.face_sizes.len()).sum()
    }

    /// Check everything a solve relies on (DESIGN.md §6). Zero-area faces are skipped and
    /// listed in the report; an error is returned if nothing usable is left.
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
        let mut scene_min = [f64::INFINITY; 3];
        let mut scene_max = [f64::NEG_INFINITY; 3];
        for (oi, obj) in self.objects.iter().enumerate() {
            validate_object(obj, fr)?;
            for m in &obj.world_from_object {
                for p in &obj.mesh.positions {
                    let w = apply(m, *p);
                    for a in 0..3 {
                        scene_min[a] = scene_min[a].min(w[a]);
                        scene_max[a] = scene_max[a].max(w[a]);
                    }
                }
            }
            let _ = oi;
        }
        let diag2: f64 = (0..3)
            .map(|a| (scene_max[a] - scene_min[a]).powi(2))
            .sum::<f64>()
            .max(f64::MIN_POSITIVE);
        let mut usable = 0usize;
        for (oi, obj) in self.objects.iter().enumerate() {
            let mut offset = 0usize;
            for (fi, &n) in obj.mesh.face_sizes.iter().enumerate() {
                let idx = &obj.mesh.face_indices[offset..offset + n as usize];
                offset += n as usize;
                let pts: Vec<[f64; 3]> = idx
                    .iter()
                    .map(|&i| apply(&obj.world_from_object[0], obj.mesh.positions[i as usize]))
                    .collect();
                if polygon_area(&pts) <= 1e-12 * diag2 {
                    report.skipped_faces.push((oi, fi));
                } else {
                    usable += 1;
                }
            }
        }
        if usable == 0 {
            return Err(Error::EmptyScene(if self.objects.is_empty() {
                "the scene has no object".into()
            } else {
                format!(
                    "no face with a non-zero area is left ({} skipped)",
                    report.skipped_faces.len()
                )
            }));
        }
        for light in &self.lights {
            validate_light(light, fr)?;
        }
        Ok(report)
    }
}

fn check_track_len(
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

fn validate_object(obj: &Object, fr: FrameRange) -> Result<()> {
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
        let le = obj.emission[fi];
        if !le.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(Error::InvalidMaterial {
                object: name.clone(),
                face: fi,
                reason: format!("emission {le:?} must be finite and ≥ 0"),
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
    }
    Ok(())
}

fn validate_light(light: &Light, fr: FrameRange) -> Result<()> {
    let owner = format!("light '{}'", light.name);
    let bad = |reason: String| Error::InvalidLight {
        light: light.name.clone(),
        reason,
    };
    let needs_pos = !matches!(light.kind, LightKind::Sun);
    let needs_dir = !matches!(light.kind, LightKind::Point);
    if needs_pos && light.position.is_empty() {
        return Err(bad("a point or spot light needs a position".into()));
    }
    if needs_dir && light.direction.is_empty() {
        return Err(bad("a spot or sun light needs a direction".into()));
    }
    if light.color.is_empty() || light.intensity.is_empty() {
        return Err(bad("needs a colour and an intensity".into()));
    }
    for (what, len) in [
        ("position", light.position.len()),
        ("direction", light.direction.len()),
        ("color", light.color.len()),
        ("intensity", light.intensity.len()),
    ] {
        check_track_len(&owner, what, len, fr.count, true)?;
    }
    for (i, p) in light
        .position
        .iter()
        .chain(light.direction.iter())
        .chain(light.color.iter())
        .enumerate()
    {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite {
                owner: owner.clone(),
                what: "position/direction/color".into(),
                frame: Some(fr.number(i % fr.count.max(1))),
            });
        }
    }
    for (i, d) in light.direction.iter().enumerate() {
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

/// Apply a row-major affine matrix to a point.
#[must_use]
pub fn apply(m: &Matrix4, p: [f64; 3]) -> [f64; 3] {
    let mut r = [0.0; 3];
    for i in 0..3 {
        r[i] = m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3];
    }
    r
}

/// Area of a planar (or nearly planar) polygon, by the vector area.
#[must_use]
pub fn polygon_area(pts: &[[f64; 3]]) -> f64 {
    let mut s = [0.0; 3];
    for i in 1..pts.len().saturating_sub(1) {
        let a = sub(pts[i], pts[0]);
        let b = sub(pts[i + 1], pts[0]);
        let c = [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ];
        for k in 0..3 {
            s[k] += c[k];
        }
    }
    0.5 * (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Pick the value of a per-frame track (1 entry = constant) at frame index `i`.
#[must_use]
pub fn track<T: Copy>(values: &[T], i: usize) -> Option<T> {
    match values.len() {
        0 => None,
        1 => Some(values[0]),
        n => Some(values[i.min(n - 1)]),
    }
}
