//! Typed errors of the solver library (DESIGN.md §6).
//!
//! Every error that comes from user data names the object, face, light or frame it is about, so
//! that the add-on and the command line can report it as it is.

use thiserror::Error;

/// Result with the library's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong before or during a solve.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum Error {
    /// The scene has nothing to solve: no object with a usable face.
    #[error("empty scene: {0}")]
    EmptyScene(String),

    /// The frame range is unusable (no frame, or a non-positive frame rate).
    #[error("invalid frame range: {0}")]
    InvalidFrameRange(String),

    /// A per-frame array has the wrong length.
    #[error("{what} of {owner} has {got} entries, expected 1 or {expected} (one per frame)")]
    FrameCountMismatch {
        /// Name of the object or light.
        owner: String,
        /// Which track (e.g. `world_from_object`).
        what: String,
        /// Length given.
        got: usize,
        /// Number of frames of the scene.
        expected: usize,
    },

    /// Array lengths that must agree do not.
    #[error("object '{object}': {reason}")]
    MismatchedArrays {
        /// Object name.
        object: String,
        /// What does not match.
        reason: String,
    },

    /// A NaN or infinite number in user data.
    #[error("{owner}: non-finite value in {what}{}", frame.map(|f| format!(" at frame {f}")).unwrap_or_default())]
    NonFinite {
        /// Object or light name.
        owner: String,
        /// Which array.
        what: String,
        /// Frame number (scene frame, not index) where applicable.
        frame: Option<i64>,
    },

    /// A transform that is singular or contains shear.
    #[error("object '{object}': world_from_object at frame {frame} is {reason}")]
    InvalidTransform {
        /// Object name.
        object: String,
        /// Scene frame number.
        frame: i64,
        /// "singular", "shearing", ...
        reason: String,
    },

    /// A face refers to a vertex that does not exist, or has fewer than 3 or more than 4 corners.
    #[error("object '{object}', face {face}: {reason}")]
    InvalidFace {
        /// Object name.
        object: String,
        /// Face index in the object's mesh.
        face: usize,
        /// What is wrong.
        reason: String,
    },

    /// Reflectance outside [0, 1) or negative emission.
    #[error("object '{object}', face {face}: {reason}")]
    InvalidMaterial {
        /// Object name.
        object: String,
        /// Face index.
        face: usize,
        /// What is wrong.
        reason: String,
    },

    /// A light with an unusable parameter.
    #[error("light '{light}': {reason}")]
    InvalidLight {
        /// Light name.
        light: String,
        /// What is wrong.
        reason: String,
    },

    /// A settings value out of range.
    #[error("setting '{name}' = {value}: {reason}")]
    InvalidSettings {
        /// Setting name.
        name: String,
        /// Value given, as text.
        value: String,
        /// Allowed range.
        reason: String,
    },

    /// The solve would exceed the memory budget set in the settings.
    #[error("memory budget exceeded: the solve needs more than {budget_mb:.1} MB (estimated {needed_mb:.1} MB with {elements} elements and {links} links); raise the threshold or the budget")]
    MemoryBudget {
        /// Budget in MB.
        budget_mb: f64,
        /// Estimate in MB when the solve stopped.
        needed_mb: f64,
        /// Elements at that point.
        elements: usize,
        /// Links at that point.
        links: usize,
    },

    /// Memory that grows with the frame count would exceed the budget or the machine's memory
    /// (estimated before solving, [`crate::budget`]).
    #[error("{frames} frames need at least {needed_mb:.0} MB ({what}), more than {limit}; bake fewer frames, or raise the memory budget")]
    FrameMemory {
        /// Frames asked for.
        frames: u64,
        /// Lower bound of the memory needed, MB.
        needed_mb: f64,
        /// The largest part of it.
        what: String,
        /// The limit it exceeds ("the memory budget of 1000 MB", "this machine's 8000 MB").
        limit: String,
    },

    /// An object whose name cannot name its lightmap files on every system (a Windows device
    /// name such as `CON`, a character or ending Windows refuses).
    #[error("object '{object}': {reason}")]
    InvalidFileName {
        /// Object name.
        object: String,
        /// What is wrong, and what to do.
        reason: String,
    },

    /// Two objects whose lightmap files would be the same files on a case-insensitive file
    /// system (Windows, macOS), or on any.
    #[error("objects '{first}' and '{second}' would write the same lightmap files ('{stem}.####.exr'); rename one")]
    FileNameClash {
        /// The object met first.
        first: String,
        /// The object that clashes with it.
        second: String,
        /// The first one's file-name stem.
        stem: String,
    },

    /// The solve was cancelled by the caller.
    #[error("cancelled")]
    Cancelled,

    /// The scene file could not be parsed.
    #[error("scene file: {0}")]
    Parse(String),

    /// File input or output failed.
    #[error("{path}: {message}")]
    Io {
        /// File path.
        path: String,
        /// OS or codec message.
        message: String,
    },
}

impl Error {
    /// Shorthand for an I/O error on `path`.
    pub fn io(path: impl AsRef<std::path::Path>, err: impl std::fmt::Display) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            message: err.to_string(),
        }
    }
}
