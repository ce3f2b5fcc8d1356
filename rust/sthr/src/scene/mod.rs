//! The input model: objects (meshes in object space, per-face materials, a rigid motion), lights,
//! and the frame range; the versioned JSON scene format; validation (DESIGN.md §6).
//!
//! Units are radiance throughout (W·sr⁻¹·m⁻²): a face's `emission` is its emitted radiance Lₑ, and
//! its outgoing radiance is L = Lₑ + (ρ/π)·E_irr. Point and spot intensities are radiant
//! intensities (W/sr); a sun's `intensity` is its irradiance on a surface facing it (W/m²); an
//! environment's `intensity` (× colour) is the radiance of the sky at infinity (W·sr⁻¹·m⁻²).
//!
//! Time: frame `i` (0-based index into the range) is at t = i / fps; the animation spans
//! [0, count / fps). Per-frame tracks hold one value (constant) or one value per frame.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

mod duplicates;
mod validate;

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

/// The 4×4 matrices of the scene format are defined with the rigid motions that read them.
pub use crate::motion::{translation, Matrix4, IDENTITY};

/// An object: a mesh, per-face materials and a rigid motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Object {
    /// Name used in messages and outputs.
    pub name: String,
    /// Geometry in object space.
    pub mesh: Mesh,
    /// Diffuse reflectance ρ per face, RGB in [0, 1): what carries light between surfaces.
    pub reflectance: Vec<[f64; 3]>,
    /// Reflectance the bake shows per face, ρ_shown, RGB in [0, 1) (empty = `reflectance`).
    /// A face's output is Lₑ + ρ_shown·H, H the irradiance term of B = Lₑ + ρ·H, while light
    /// leaves it with ρ. Cycles shades a surface seen by the bake (along its normal) with the
    /// diffuse colour under its specular layer, which that layer dims (0.963 × Base Color for
    /// Blender's default Principled BSDF), and a surface reached after a diffuse bounce, with
    /// caustics off, with the diffuse colour alone (Base Color): the add-on gives the first
    /// here and the second as ρ (docs/fidelity.md). Where ρ is 0 for a channel, ρ_shown is too.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shown_reflectance: Vec<[f64; 3]>,
    /// Emitted radiance Lₑ per face, RGB, ≥ 0 (W·sr⁻¹·m⁻²).
    pub emission: Vec<[f64; 3]>,
    /// Optional per-frame multiplier of `emission` (empty = 1).
    #[serde(default)]
    pub emission_scale: Vec<f64>,
    /// world_from_object per frame (1 entry = static).
    pub world_from_object: Vec<Matrix4>,
    /// Faces receive and emit on both sides, each side with the light that reaches it, as
    /// Cycles shades an opaque surface (default: the front only, counter-clockwise). Each face
    /// is solved as two one-sided faces back to back, so nothing leaks through it; its output
    /// is the front's radiance plus the light the back reflects: a face lit on one side shows
    /// that side, one lit on both the sum of what both reflect.
    #[serde(default)]
    pub two_sided: bool,
    /// One-sided faces receive and emit on their back instead of their front (as if every face's
    /// winding were reversed): a closed room modelled with outward normals, lit from inside.
    #[serde(default)]
    pub flip_normals: bool,
    /// The object blocks light (default). A Blender area light is not geometry: it lights the
    /// scene, and light passes behind it, so the add-on's emitter for it occludes nothing.
    #[serde(default = "occludes_by_default", skip_serializing_if = "is_true")]
    pub occludes: bool,
}

fn occludes_by_default() -> bool {
    true
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if passes a reference
fn is_true(v: &bool) -> bool {
    *v
}

impl Object {
    /// ρ_shown of face `fi` ([`Object::shown_reflectance`], else its reflectance).
    #[must_use]
    pub fn shown(&self, fi: usize) -> [f64; 3] {
        self.shown_reflectance
            .get(fi)
            .or_else(|| self.reflectance.get(fi))
            .copied()
            .unwrap_or([0.0; 3])
    }

    /// Whether `world_from_object` mirrors the object (a negative determinant, such as a
    /// scale of (−1, 1, 1)). The handedness is the same at every frame of a valid scene.
    #[must_use]
    pub fn mirrored(&self) -> bool {
        self.world_from_object
            .first()
            .is_some_and(|m| determinant3(m) < 0.0)
    }

    /// Whether the side that receives and emits is the back of the faces' counter-clockwise
    /// winding: [`Object::flip_normals`], reversed again by a mirroring transform. A mirror
    /// reverses the winding of every face in the world, and Blender (Cycles) keeps the normal
    /// pointing where it pointed before the mirror, so a mirrored object faces where its
    /// unmirrored copy does.
    #[must_use]
    pub fn front_reversed(&self) -> bool {
        self.flip_normals != self.mirrored()
    }
}

/// Determinant of the 3×3 linear part of a row-major affine matrix.
#[must_use]
pub fn determinant3(m: &Matrix4) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Largest emitted radiance, light intensity (× colour) or sun irradiance a scene may hold:
/// far beyond any physical source (the sun's radiance is about 2·10⁷ W·sr⁻¹·m⁻²), and small
/// enough that sums, products with form factors and the f32 output stay finite.
pub const MAX_RADIANCE: f64 = 1e20;

/// Largest distance from the origin (metres) a vertex may reach at any frame, and largest
/// light position coordinate: squared distances and areas stay far from overflow.
pub const MAX_COORDINATE: f64 = 1e15;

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
    /// A uniform sky at infinity (Blender's World background): colour × intensity is the
    /// radiance L(t) (W·sr⁻¹·m⁻², per channel) arriving from every direction of the sphere that
    /// no geometry blocks. A receiver point x with normal n gets the irradiance
    /// E = ∫_Ω L V(x, ω) cosθ dω = π L V̄(x), with V̄ the cosine-weighted unoccluded fraction of
    /// its hemisphere (both hemispheres for a two-sided face); no position or direction.
    Environment,
}

/// A point, spot, sun or environment light with per-frame tracks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Name used in messages.
    pub name: String,
    /// Kind and shape parameters.
    pub kind: LightKind,
    /// World position per frame (ignored for suns and environments).
    #[serde(default)]
    pub position: Vec<[f64; 3]>,
    /// World direction the light points to, per frame (spot and sun; ignored otherwise).
    #[serde(default)]
    pub direction: Vec<[f64; 3]>,
    /// RGB colour per frame.
    pub color: Vec<[f64; 3]>,
    /// Intensity per frame: W/sr (point, spot), W/m² (sun) or W·sr⁻¹·m⁻² (environment).
    pub intensity: Vec<f64>,
    /// Radius (m) of a point or spot light's sphere (Blender's Radius, `shadow_soft_size`):
    /// its shadows are soft. A uniformly emitting sphere lights a point that sees all of it as
    /// its centre would (E = I cosθ / r²), so the radius changes only the visibility: the
    /// fraction of the sphere's disk, seen from the receiver, that no geometry hides
    /// ([`crate::transport`]'s soft shadow rays). 0 (the default): a point.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub radius: f64,
}

impl Light {
    /// A white sun shining along `direction` with irradiance `intensity` (W/m²) on a plane
    /// facing it, constant over the clip.
    #[must_use]
    pub fn sun(name: impl Into<String>, direction: [f64; 3], intensity: f64) -> Light {
        Light {
            name: name.into(),
            kind: LightKind::Sun,
            position: Vec::new(),
            direction: vec![direction],
            color: vec![[1.0; 3]],
            intensity: vec![intensity],
            radius: 0.0,
        }
    }
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if passes a reference
fn is_zero(v: &f64) -> bool {
    *v == 0.0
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
    /// Every face the solve skips, (object index, face index): the zero-area ones and the
    /// duplicates of [`ValidationReport::duplicate_faces`].
    pub skipped_faces: Vec<(usize, usize)>,
    /// Faces with (near) zero area, skipped: (object index, face index).
    pub degenerate_faces: Vec<(usize, usize)>,
    /// Faces that coincide with an earlier face moving with them, skipped so that their light
    /// is not counted twice; the output gives them the radiance of the face they duplicate.
    pub duplicate_faces: Vec<DuplicateFace>,
    /// What the user should know, one message each, naming the objects or lights.
    pub warnings: Vec<String>,
}

/// A face that coincides with another face of the scene at every frame (the same corners in the
/// world, the two objects moving together).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DuplicateFace {
    /// The skipped face: (object index, face index).
    pub face: (usize, usize),
    /// The face kept in its place: (object index, face index).
    pub twin: (usize, usize),
    /// For each corner of the skipped face, the corner of the twin at the same place.
    pub corner_map: [u8; 4],
}

/// Relative area below which a face counts as degenerate: area ≤ this × (longest edge)², a
/// measure of the face's own shape (collinear or coincident corners), independent of where the
/// face is and of what else is in the scene.
pub const DEGENERATE_AREA: f64 = 1e-12;

/// Relative distance (of the face's longest edge) within which corners of two faces coincide.
const COINCIDENT: f64 = 1e-6;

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
            shown_reflectance: Vec::new(),
            two_sided: false,
            flip_normals: false,
            occludes: true,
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

    /// Whether anything emits: a light with a non-zero colour × intensity at some frame, or a
    /// face with a non-zero emission whose object's emission scale is not zero throughout.
    #[must_use]
    pub fn emits_light(&self) -> bool {
        let light = self.lights.iter().any(|l| {
            let n = l.color.len().max(l.intensity.len());
            (0..n).any(|i| {
                let c = track(&l.color, i).unwrap_or([0.0; 3]);
                let s = track(&l.intensity, i).unwrap_or(0.0);
                s > 0.0 && c.iter().any(|v| *v > 0.0)
            })
        });
        light
            || self.objects.iter().any(|o| {
                (o.emission_scale.is_empty() || o.emission_scale.iter().any(|s| *s > 0.0))
                    && o.emission.iter().any(|e| e.iter().any(|v| *v > 0.0))
            })
    }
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
