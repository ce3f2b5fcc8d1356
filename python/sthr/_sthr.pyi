"""Type stubs of the sthr extension module (``sthr._sthr``)."""

import os
from collections.abc import Mapping, Sequence
from typing import Any, Callable, Literal, TypedDict, final

import numpy as np
import numpy.typing as npt

__version__: str

_Method = Literal["space_time", "frame_by_frame"]
_PathLike = str | os.PathLike[str]

class _ValidationReport(TypedDict):
    skipped_faces: list[tuple[int, int]]
    degenerate_faces: list[tuple[int, int]]
    duplicate_faces: list[tuple[int, int, int, int]]
    warnings: list[str]

class _SettingsDict(TypedDict):
    method: _Method
    order: int
    threshold: float
    min_area_fraction: float
    transfer_cutoff: float
    max_iterations: int
    tolerance: float
    space_points: int
    time_points: int
    visibility_points: int
    threads: int
    smoothing_angle: float
    max_time_level: int | None
    memory_budget_mb: float | None
    clustering: bool
    clustering_min_faces: int
    skip_constant_kernels: bool
    shaft_culling: bool
    final_gather: bool
    gather_tolerance: float
    leaf_shapes: bool

class Error(Exception):
    """Base class of every error raised by sthr.

    Attributes are set where they apply (others are absent): ``kind`` (the Rust error
    variant name, or ``"BadArgument"``/``"Panic"``), ``object``, ``owner``, ``face``,
    ``frame``, ``light``, ``setting``, ``filename``.
    """

    kind: str

class InvalidSceneError(Error, ValueError):
    """The scene or a scene file is unusable; the message names the object/face/light/frame."""

class InvalidSettingsError(Error, ValueError):
    """A solver setting is out of range; the message names the setting."""

class MemoryBudgetError(Error, MemoryError):
    """The solve would exceed ``Settings.memory_budget_mb``."""

class CancelledError(Error):
    """The solve was cancelled."""

class SceneIOError(Error, OSError):
    """A file could not be read or written (scene file, lightmap, its folder); ``filename``,
    ``errno`` and ``strerror`` where known, ``str()`` the whole message with its cause."""

@final
class Scene:
    """An animated scene: objects and lights over a range of frames."""

    def __init__(self, frame_start: int = 1, frame_count: int = 1, fps: float = 24.0) -> None: ...
    def add_object(
        self,
        name: str,
        vertices: npt.ArrayLike,
        face_sizes: npt.ArrayLike,
        face_indices: npt.ArrayLike,
        reflectance: npt.ArrayLike,
        emission: npt.ArrayLike,
        world_from_object: npt.ArrayLike,
        emission_scale: npt.ArrayLike | float | None = None,
        two_sided: bool = False,
        flip_normals: bool = False,
        shown_reflectance: npt.ArrayLike | None = None,
        occludes: bool = True,
    ) -> int:
        """Add a mesh object (vertices (V,3), face_sizes (F,), face_indices (sum,),
        reflectance/emission (F,3) or (3,), world_from_object (4,4) or (N,4,4) row-major,
        emission_scale None/scalar/(N,); shown_reflectance None or (F,3)/(3,): the reflectance
        the output shows where it is not the one that carries light; occludes=False for an
        object that blocks no light); returns its index."""
    def add_point_light(
        self,
        name: str,
        position: npt.ArrayLike,
        color: npt.ArrayLike,
        intensity: npt.ArrayLike | float,
        radius: float = 0.0,
    ) -> int:
        """Add a point light (intensity in W/sr; radius in m: a sphere, soft shadows); returns its index."""
    def add_spot_light(
        self,
        name: str,
        position: npt.ArrayLike,
        direction: npt.ArrayLike,
        color: npt.ArrayLike,
        intensity: npt.ArrayLike | float,
        cone_angle: float,
        blend: float = 0.0,
        radius: float = 0.0,
    ) -> int:
        """Add a spot light (full cone angle in radians, blend in [0,1]); returns its index."""
    def add_sun_light(
        self,
        name: str,
        direction: npt.ArrayLike,
        color: npt.ArrayLike,
        intensity: npt.ArrayLike | float,
    ) -> int:
        """Add a sun light (irradiance in W/m²); returns its index."""
    def add_environment_light(
        self,
        name: str,
        color: npt.ArrayLike,
        intensity: npt.ArrayLike | float,
    ) -> int:
        """Add an environment light (the World background): a uniform sky of radiance
        color × intensity (W·sr⁻¹·m⁻²), color (3,) or (N,3), intensity float or (N,); no
        position or direction. Returns its index."""
    @property
    def object_count(self) -> int: ...
    @property
    def light_count(self) -> int: ...
    @property
    def frame_count(self) -> int: ...
    @property
    def frame_start(self) -> int: ...
    @property
    def fps(self) -> float: ...
    @property
    def face_count(self) -> int: ...
    @property
    def object_names(self) -> list[str]: ...
    @property
    def light_names(self) -> list[str]: ...
    def to_json(self) -> str:
        """The scene in the versioned JSON scene format."""
    def write(self, path: _PathLike) -> None:
        """Write a JSON scene file (raises SceneIOError)."""
    @staticmethod
    def from_json(text: str) -> Scene:
        """Parse JSON scene text (raises InvalidSceneError)."""
    @staticmethod
    def read(path: _PathLike) -> Scene:
        """Read a JSON scene file (raises SceneIOError, InvalidSceneError)."""
    def validate(self) -> _ValidationReport:
        """Check the scene; returns the skipped faces (zero-area, duplicates) and warnings naming
        the objects, raises InvalidSceneError."""
    def __eq__(self, other: object) -> bool: ...

class Settings:
    """Solver settings; every setting is a keyword argument and an attribute."""

    method: _Method
    order: int
    threshold: float
    min_area_fraction: float
    transfer_cutoff: float
    max_iterations: int
    tolerance: float
    space_points: int
    time_points: int
    visibility_points: int
    threads: int
    smoothing_angle: float
    max_time_level: int | None
    memory_budget_mb: float | None
    clustering: bool
    clustering_min_faces: int
    skip_constant_kernels: bool
    shaft_culling: bool
    final_gather: bool
    gather_tolerance: float
    leaf_shapes: bool

    def __init__(
        self,
        *,
        method: _Method = ...,
        order: int = ...,
        threshold: float = ...,
        min_area_fraction: float = ...,
        transfer_cutoff: float = ...,
        max_iterations: int = ...,
        tolerance: float = ...,
        space_points: int = ...,
        time_points: int = ...,
        visibility_points: int = ...,
        threads: int = ...,
        smoothing_angle: float = ...,
        max_time_level: int | None = ...,
        memory_budget_mb: float | None = ...,
        clustering: bool = ...,
        clustering_min_faces: int = ...,
        skip_constant_kernels: bool = ...,
        shaft_culling: bool = ...,
        final_gather: bool = ...,
        gather_tolerance: float = ...,
        leaf_shapes: bool = ...,
    ) -> None: ...
    @staticmethod
    def preview() -> Settings:
        """The quick-look preset."""
    @staticmethod
    def production() -> Settings:
        """The final-quality preset."""
    def to_dict(self) -> _SettingsDict:
        """All settings as a dict; ``Settings(**s.to_dict()) == s``."""
    def copy(self) -> Settings: ...
    def __copy__(self) -> Settings: ...
    def __deepcopy__(self, memo: Any) -> Settings: ...
    def __eq__(self, other: object) -> bool: ...

@final
class Solution:
    """Radiance per face corner and frame, point queries and statistics."""

    @property
    def frame_count(self) -> int: ...
    @property
    def frame_start(self) -> int: ...
    @property
    def fps(self) -> float: ...
    @property
    def object_count(self) -> int: ...
    def object_name(self, i: int) -> str: ...
    def corner_count(self, i: int) -> int: ...
    def corner_radiance(self, i: int) -> npt.NDArray[np.float32]:
        """Radiance of object i, shape (frame_count, corner_count, 3), float32."""
    def radiance_at(
        self, object: int, face: int, u: float, v: float, frame: int
    ) -> tuple[float, float, float]:
        """Radiance at (u, v) of a face at frame index ``frame`` (0-based)."""
    @property
    def stats(self) -> dict[str, Any]:
        """Solve statistics (elements, links, iterations, converged, seconds, ...)."""
    def lightmap_resolution(
        self,
        object: int,
        uvs: npt.ArrayLike,
        texel_density: float,
        min_resolution: int = 16,
        max_resolution: int = 2048,
    ) -> int:
        """Square lightmap side (a multiple of 4) for ``texel_density`` texels per metre."""
    def rasterize_lightmap(
        self,
        object: int,
        uvs: npt.ArrayLike,
        width: int,
        height: int,
        frame: int,
        margin: int = 2,
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
        """(rgb (height, width, 3), kind (height, width)) at frame index ``frame``; row 0 is
        v = 0; kinds 0 empty, 1 inside a face, 2 bilinear footprint, 3 gutter."""
    def write_lightmaps(
        self,
        object: int,
        uvs: npt.ArrayLike,
        folder: _PathLike,
        *,
        resolution: int | tuple[int, int] | None = None,
        texel_density: float | None = None,
        min_resolution: int = 16,
        max_resolution: int = 2048,
        margin: int = 2,
        frames: Sequence[int] | None = None,
        header: Mapping[str, str] | None = None,
    ) -> dict[str, Any]:
        """Write ``<folder>/<object>.<frame:04>.exr`` (half RGB, ZIP) for every frame; returns
        {"files", "width", "height", "texels"}."""

@final
class Job:
    """A solve running on a background thread."""

    @property
    def progress(self) -> float: ...
    @property
    def message(self) -> str: ...
    @property
    def done(self) -> bool: ...
    @property
    def cancelled(self) -> bool: ...
    def cancel(self) -> None: ...
    def result(self, timeout: float | None = None) -> Solution:
        """Wait for and return the Solution; re-raises the solve's error."""

def solve(
    scene: Scene,
    settings: Settings | None = None,
    progress: Callable[[float, str], object] | None = None,
) -> Solution:
    """Solve (blocking, GIL released, Ctrl-C cancels); progress(fraction, message) is called
    about every 50 ms on the calling thread."""

def solve_async(scene: Scene, settings: Settings | None = None) -> Job:
    """Start a solve on a background thread and return its Job."""

def check_frame_memory(
    frames: int, bytes_per_frame: int, what: str, memory_budget_mb: float | None = None
) -> None:
    """Raise MemoryBudgetError if frames × bytes_per_frame exceeds the budget or this machine's
    memory (for per-frame arrays built outside the solver)."""

def read_lightmap(path: _PathLike) -> tuple[npt.NDArray[np.float32], dict[str, str]]:
    """(rgb (height, width, 3) float32 with row 0 at v = 0, the ``sthr:`` header attributes)."""
