//! # sthr — space-time hierarchical radiosity
//!
//! Diffuse global illumination for a whole animation at once, after Damez, Holzschuch and
//! Sillion, *Space-Time Hierarchical Radiosity with Clustering and Higher-Order Wavelets*
//! (Computer Graphics Forum 2004). The pipeline:
//!
//! 1. [`scene`]: objects (meshes in object space, per-face reflectance and emitted radiance, a
//!    rigid motion sampled per frame), lights, the frame range; validated with typed errors.
//! 2. [`hierarchy`]: one tree of space-time elements per face; [`basis`] gives each element L
//!    Legendre coefficients in time (box, the paper's M2, or quadratic).
//! 3. [`transport`]: links carry L×L interaction matrices (seed eq. 6) from Gauss quadrature
//!    with an analytic emitter integral and shadow rays ([`visibility`]).
//! 4. [`oracle`]: refines links in space or time where the predicted radiance disagrees with a
//!    direct evaluation at control points and times (seed §3.4).
//! 5. [`solve`]: refine–gather–push-pull until converged; also the frame-by-frame baseline.
//! 6. [`output`]: per-corner radiance at every frame, point queries, `.npy` files.
//!
//! ```
//! use sthr::{scenes, solve, Progress, Settings};
//! let scene = scenes::closed_box(0.5, 1.0);
//! let solution = solve(&scene, &Settings::preview(), &Progress::new()).unwrap();
//! let l = solution.corner_radiance(0)[0];
//! assert!((l - 2.0).abs() < 1e-2); // L = Lₑ/(1−ρ)
//! ```

pub mod basis;
pub mod budget;
pub mod cluster;
pub mod error;
pub mod geometry;
pub mod hierarchy;
pub mod lightmap;
pub mod metrics;
pub mod motion;
pub mod oracle;
pub mod output;
pub mod progress;
pub mod quadrature;
pub mod scene;
pub mod scenes;
pub mod settings;
pub mod solve;
pub mod stats;
pub mod time_detail;
pub mod transport;
pub mod visibility;

pub use error::{Error, Result};
pub use output::Solution;
pub use progress::Progress;
pub use scene::{FrameRange, Light, LightKind, Mesh, Object, Scene, ValidationReport};
pub use settings::{Method, Settings};
pub use solve::solve;
pub use stats::Stats;
pub use transport::SPHERE_RAYS;
