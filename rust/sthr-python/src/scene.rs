//! `sthr.Scene`: objects and lights built from numpy arrays, the JSON scene format, validation.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use crate::convert::{face_rgb, matrices, rows3, scalar_track, u32_array};
use crate::errors::{guard, guard_value, invalid_scene, py_result, scene_io, Failure};

/// An animated scene: objects (meshes in object space with per-face materials and a rigid
/// motion) and analytic lights over a range of frames.
///
/// ``Scene(frame_start=1, frame_count=1, fps=24.0)`` makes an empty scene. Per-frame tracks
/// (transforms, emission scales, light positions, ...) hold either one value (constant) or one
/// value per frame. Arguments are validated when they are added, and the error names the object
/// or light and the argument. Radiometric units: emission is radiance (W·sr⁻¹·m⁻²), point and
/// spot intensities are W/sr, sun intensities W/m².
#[pyclass(frozen, name = "Scene", module = "sthr")]
pub(crate) struct PyScene {
    // Copy-on-write: a solve holds a clone of the Arc, so the scene can be edited (or dropped)
    // while a job runs without affecting it.
    inner: Mutex<Arc<sthr::Scene>>,
}

impl PyScene {
    fn lock(&self) -> MutexGuard<'_, Arc<sthr::Scene>> {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A cheap snapshot of the scene for a solve.
    pub(crate) fn snapshot(&self) -> Arc<sthr::Scene> {
        Arc::clone(&self.lock())
    }

    fn wrap(scene: sthr::Scene) -> Self {
        PyScene {
            inner: Mutex::new(Arc::new(scene)),
        }
    }
}

/// Validate `scene` with the GIL released and panics caught.
fn validate_detached(
    py: Python<'_>,
    scene: &sthr::Scene,
) -> Result<sthr::scene::ValidationReport, Failure> {
    py.detach(|| guard(|| scene.validate()))
}

/// A one-triangle object that validates, used to check a light on its own (the library's
/// validation stops at an empty scene before it looks at lights).
fn probe_object() -> sthr::Object {
    sthr::Object {
        name: "__sthr_probe__".to_string(),
        mesh: sthr::Mesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            face_sizes: vec![3],
            face_indices: vec![0, 1, 2],
        },
        reflectance: vec![[0.0; 3]],
        emission: vec![[0.0; 3]],
        emission_scale: Vec::new(),
        world_from_object: vec![[
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]],
        shown_reflectance: Vec::new(),
        two_sided: false,
        flip_normals: false,
        occludes: true,
    }
}

impl PyScene {
    fn push_light(&self, py: Python<'_>, light: sthr::Light) -> PyResult<usize> {
        let frames = self.lock().frames;
        let mut probe = sthr::Scene::new(frames.start, frames.count, frames.fps);
        probe.objects.push(probe_object());
        probe.lights.push(light);
        py_result(py, validate_detached(py, &probe))?;
        let light = probe
            .lights
            .pop()
            .ok_or_else(|| invalid_scene(py, "internal: lost light".into()))?;
        let mut guard = self.lock();
        let scene = Arc::make_mut(&mut guard);
        scene.lights.push(light);
        Ok(scene.lights.len() - 1)
    }
}

#[pymethods]
impl PyScene {
    /// Make an empty scene of ``frame_count`` frames numbered from ``frame_start`` at ``fps``
    /// frames per second. Raises ``InvalidSceneError`` for no frame or a non-positive rate.
    #[new]
    #[pyo3(signature = (frame_start = 1, frame_count = 1, fps = 24.0))]
    fn new(py: Python<'_>, frame_start: i64, frame_count: i64, fps: f64) -> PyResult<Self> {
        let count = usize::try_from(frame_count).map_err(|_| {
            invalid_scene(
                py,
                format!("invalid frame range: frame_count must be ≥ 1, got {frame_count}"),
            )
        })?;
        let scene = sthr::Scene::new(frame_start, count, fps);
        match validate_detached(py, &scene) {
            Ok(_) | Err(Failure::Solver(sthr::Error::EmptyScene(_))) => Ok(Self::wrap(scene)),
            Err(f) => Err(f.to_pyerr(py)),
        }
    }

    /// Add a mesh object and return its index.
    ///
    /// ``vertices`` (V, 3) object-space positions; ``face_sizes`` (F,) corners per face (3 or
    /// 4); ``face_indices`` (sum of face_sizes,) vertex index per corner, in Blender's loop
    /// order; ``reflectance`` and ``emission`` (F, 3) per face, or (3,) for all faces (emission
    /// is radiance); ``world_from_object`` (4, 4) or (N, 4, 4) row-major, one per frame or one
    /// for a static object; ``emission_scale`` None, a scalar, or (N,) per frame;
    /// ``two_sided`` makes both sides of every face receive and emit, each with the light that
    /// reaches it (the corner output is the front's radiance plus what the back reflects);
    /// ``flip_normals`` makes one-sided
    /// faces receive and emit on their back (a mirroring transform, a negative determinant,
    /// reverses that again, as Blender keeps a mirrored object's normals outward);
    /// ``shown_reflectance`` None or (F, 3) / (3,): the reflectance the output shows, where it
    /// differs from the one that carries light (``sthr::Object::shown_reflectance``);
    /// ``occludes=False`` for an object that lights and reflects but blocks no light (the
    /// emitter standing for a Blender area light). Any array-like is accepted.
    /// Raises ``InvalidSceneError`` (bad shape, NaN, bad face, reflectance outside [0, 1), bad
    /// transform, wrong number of frames) or ``TypeError`` (not numeric), naming the object.
    #[pyo3(signature = (name, vertices, face_sizes, face_indices, reflectance, emission,
                        world_from_object, emission_scale = None, two_sided = false,
                        flip_normals = false, shown_reflectance = None, occludes = true))]
    fn add_object(
        &self,
        py: Python<'_>,
        name: String,
        vertices: &Bound<'_, PyAny>,
        face_sizes: &Bound<'_, PyAny>,
        face_indices: &Bound<'_, PyAny>,
        reflectance: &Bound<'_, PyAny>,
        emission: &Bound<'_, PyAny>,
        world_from_object: &Bound<'_, PyAny>,
        emission_scale: Option<&Bound<'_, PyAny>>,
        two_sided: bool,
        flip_normals: bool,
        shown_reflectance: Option<&Bound<'_, PyAny>>,
        occludes: bool,
    ) -> PyResult<usize> {
        let owner = format!("object '{name}'");
        let positions = rows3(vertices, &owner, "vertices", false)?;
        let face_sizes = u32_array(face_sizes, &owner, "face_sizes")?;
        let face_indices = u32_array(face_indices, &owner, "face_indices")?;
        let faces = face_sizes.len();
        let reflectance = face_rgb(reflectance, &owner, "reflectance", faces)?;
        let emission = face_rgb(emission, &owner, "emission", faces)?;
        let shown_reflectance = match shown_reflectance {
            Some(s) if !s.is_none() => face_rgb(s, &owner, "shown_reflectance", faces)?,
            _ => Vec::new(),
        };
        let world_from_object = matrices(world_from_object, &owner, "world_from_object")?;
        let emission_scale = match emission_scale {
            Some(s) if !s.is_none() => scalar_track(s, &owner, "emission_scale")?,
            _ => Vec::new(),
        };
        let object = sthr::Object {
            name,
            mesh: sthr::Mesh {
                positions,
                face_sizes,
                face_indices,
            },
            reflectance,
            shown_reflectance,
            emission,
            emission_scale,
            world_from_object,
            two_sided,
            flip_normals,
            occludes,
        };
        // Check the object on its own now, so that the error points at this call; an object
        // whose faces all have zero area is accepted here and reported by validate()/solve().
        let frames = self.lock().frames;
        let mut probe = sthr::Scene::new(frames.start, frames.count, frames.fps);
        probe.objects.push(object);
        match validate_detached(py, &probe) {
            Ok(_) | Err(Failure::Solver(sthr::Error::EmptyScene(_))) => {}
            Err(f) => return Err(f.to_pyerr(py)),
        }
        let object = probe
            .objects
            .pop()
            .ok_or_else(|| invalid_scene(py, "internal: lost object".into()))?;
        let mut guard = self.lock();
        let scene = Arc::make_mut(&mut guard);
        scene.objects.push(object);
        Ok(scene.objects.len() - 1)
    }

    /// Add an isotropic point light and return its index. ``position`` and ``color`` are (3,)
    /// or (N, 3) per frame; ``intensity`` (W/sr) is a float or (N,) per frame; ``radius`` (m)
    /// makes it a sphere with soft shadows (Blender's Radius).
    #[pyo3(signature = (name, position, color, intensity, radius = 0.0))]
    fn add_point_light(
        &self,
        py: Python<'_>,
        name: String,
        position: &Bound<'_, PyAny>,
        color: &Bound<'_, PyAny>,
        intensity: &Bound<'_, PyAny>,
        radius: f64,
    ) -> PyResult<usize> {
        let owner = format!("light '{name}'");
        let light = sthr::Light {
            kind: sthr::LightKind::Point,
            position: rows3(position, &owner, "position", true)?,
            direction: Vec::new(),
            color: rows3(color, &owner, "color", true)?,
            intensity: scalar_track(intensity, &owner, "intensity")?,
            name,
            radius,
        };
        self.push_light(py, light)
    }

    /// Add a spot light and return its index. ``position``, ``direction`` (where it points) and
    /// ``color`` are (3,) or (N, 3); ``intensity`` (W/sr) a float or (N,); ``cone_angle`` is
    /// the full opening angle in radians (Blender's spot_size); ``blend`` in [0, 1]; ``radius``
    /// (m) makes it a sphere with soft shadows (Blender's Radius).
    #[pyo3(signature = (name, position, direction, color, intensity, cone_angle, blend = 0.0, radius = 0.0))]
    fn add_spot_light(
        &self,
        py: Python<'_>,
        name: String,
        position: &Bound<'_, PyAny>,
        direction: &Bound<'_, PyAny>,
        color: &Bound<'_, PyAny>,
        intensity: &Bound<'_, PyAny>,
        cone_angle: f64,
        blend: f64,
        radius: f64,
    ) -> PyResult<usize> {
        let owner = format!("light '{name}'");
        let light = sthr::Light {
            kind: sthr::LightKind::Spot { cone_angle, blend },
            position: rows3(position, &owner, "position", true)?,
            direction: rows3(direction, &owner, "direction", true)?,
            color: rows3(color, &owner, "color", true)?,
            intensity: scalar_track(intensity, &owner, "intensity")?,
            name,
            radius,
        };
        self.push_light(py, light)
    }

    /// Add a sun (directional) light and return its index. ``direction`` is where the light
    /// travels, (3,) or (N, 3); ``intensity`` is the irradiance (W/m²) on a surface facing it.
    fn add_sun_light(
        &self,
        py: Python<'_>,
        name: String,
        direction: &Bound<'_, PyAny>,
        color: &Bound<'_, PyAny>,
        intensity: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let owner = format!("light '{name}'");
        let light = sthr::Light {
            kind: sthr::LightKind::Sun,
            position: Vec::new(),
            direction: rows3(direction, &owner, "direction", true)?,
            color: rows3(color, &owner, "color", true)?,
            intensity: scalar_track(intensity, &owner, "intensity")?,
            name,
            radius: 0.0,
        };
        self.push_light(py, light)
    }

    /// Add an environment light (Blender's World background) and return its index: a uniform
    /// sky at infinity whose radiance ``color`` × ``intensity`` (W·sr⁻¹·m⁻² per channel) arrives
    /// from every direction no geometry blocks. ``color`` is (3,) or (N, 3) per frame,
    /// ``intensity`` a float or (N,); no position or direction. A point with normal n gathers
    /// E = ∫ L V cosθ dω = π L V̄, V̄ its unoccluded cosine-weighted fraction of the hemisphere
    /// (128 stratified shadow rays per point).
    fn add_environment_light(
        &self,
        py: Python<'_>,
        name: String,
        color: &Bound<'_, PyAny>,
        intensity: &Bound<'_, PyAny>,
    ) -> PyResult<usize> {
        let owner = format!("light '{name}'");
        let light = sthr::Light {
            kind: sthr::LightKind::Environment,
            position: Vec::new(),
            direction: Vec::new(),
            color: rows3(color, &owner, "color", true)?,
            intensity: scalar_track(intensity, &owner, "intensity")?,
            name,
            radius: 0.0,
        };
        self.push_light(py, light)
    }

    /// Number of objects.
    #[getter]
    fn object_count(&self) -> usize {
        self.lock().objects.len()
    }

    /// Number of lights.
    #[getter]
    fn light_count(&self) -> usize {
        self.lock().lights.len()
    }

    /// Number of frames.
    #[getter]
    fn frame_count(&self) -> usize {
        self.lock().frames.count
    }

    /// Number of the first frame.
    #[getter]
    fn frame_start(&self) -> i64 {
        self.lock().frames.start
    }

    /// Frames per second.
    #[getter]
    fn fps(&self) -> f64 {
        self.lock().frames.fps
    }

    /// Total number of faces over all objects.
    #[getter]
    fn face_count(&self) -> usize {
        self.lock().face_count()
    }

    /// Names of the objects, in index order.
    #[getter]
    fn object_names(&self) -> Vec<String> {
        self.lock().objects.iter().map(|o| o.name.clone()).collect()
    }

    /// Names of the lights, in index order.
    #[getter]
    fn light_names(&self) -> Vec<String> {
        self.lock().lights.iter().map(|l| l.name.clone()).collect()
    }

    /// The scene in the versioned JSON scene format (the format the ``sthr`` CLI reads).
    fn to_json(&self, py: Python<'_>) -> PyResult<String> {
        let scene = self.snapshot();
        py_result(py, py.detach(|| guard_value(|| scene.to_json())))
    }

    /// Write the scene to a JSON scene file. Raises ``SceneIOError``.
    fn write(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let text = self.to_json(py)?;
        py.detach(|| std::fs::write(&path, text))
            .map_err(|e| scene_io(py, &path.display().to_string(), e.to_string()))
    }

    /// Parse a scene from JSON text. Raises ``InvalidSceneError`` for malformed text or an
    /// unsupported format version. The scene is not validated; call ``validate()``.
    #[staticmethod]
    fn from_json(py: Python<'_>, text: &str) -> PyResult<Self> {
        let scene = py_result(py, py.detach(|| guard(|| sthr::Scene::from_json(text))))?;
        Ok(Self::wrap(scene))
    }

    /// Read a JSON scene file. Raises ``SceneIOError`` if it cannot be read and
    /// ``InvalidSceneError`` if it is not a scene.
    #[staticmethod]
    fn read(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let scene = py_result(py, py.detach(|| guard(|| sthr::Scene::read(&path))))?;
        Ok(Self::wrap(scene))
    }

    /// Check everything a solve relies on. Returns a dict: ``skipped_faces`` [(object, face),
    /// ...] every face the solve skips, ``degenerate_faces`` the zero-area ones among them,
    /// ``duplicate_faces`` [(object, face, twin object, twin face), ...] the faces skipped
    /// because they coincide with another (they show the twin's radiance), and ``warnings``
    /// [str, ...] one message per problem that does not stop a solve, naming the objects.
    /// Raises ``InvalidSceneError`` naming the object, face, light or frame at the first
    /// problem (or if no usable face is left).
    fn validate<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let scene = self.snapshot();
        let report = py_result(py, validate_detached(py, &scene))?;
        let pairs = |v: &[(usize, usize)]| -> PyResult<Bound<'py, PyList>> {
            let list = PyList::empty(py);
            for (o, f) in v {
                list.append(PyTuple::new(py, [*o, *f])?)?;
            }
            Ok(list)
        };
        let dups = PyList::empty(py);
        for d in &report.duplicate_faces {
            dups.append(PyTuple::new(py, [d.face.0, d.face.1, d.twin.0, d.twin.1])?)?;
        }
        let dict = PyDict::new(py);
        dict.set_item("skipped_faces", pairs(&report.skipped_faces)?)?;
        dict.set_item("degenerate_faces", pairs(&report.degenerate_faces)?)?;
        dict.set_item("duplicate_faces", dups)?;
        dict.set_item("warnings", PyList::new(py, &report.warnings)?)?;
        Ok(dict)
    }

    fn __repr__(&self) -> String {
        let s = self.lock();
        format!(
            "sthr.Scene(frame_start={}, frame_count={}, fps={}, objects={}, lights={})",
            s.frames.start,
            s.frames.count,
            s.frames.fps,
            s.objects.len(),
            s.lights.len()
        )
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        match other.cast::<PyScene>() {
            Ok(o) => *self.snapshot() == *o.get().snapshot(),
            Err(_) => false,
        }
    }
}
