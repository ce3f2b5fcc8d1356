//! Memory that grows with the frame count, estimated before anything of that size is allocated.
//!
//! A solve keeps a few arrays with one entry per frame: the output (every corner's radiance at
//! every frame), the sampled motion of each moving object, the swept boxes of its dyadic
//! intervals, the light tracks, and for the frame-by-frame method a whole hierarchy per frame.
//! Their sizes are known from the scene's counts alone, so a scene declaring 10⁹ frames is
//! refused here, up front, with [`Error::FrameMemory`], instead of aborting the process when an
//! allocation fails half-way through. The estimate is a lower bound (each term counts only what
//! will certainly be allocated), so a refusal is never wrong; the solver's own budget check
//! ([`Error::MemoryBudget`]) then watches the hierarchy as it grows.
//!
//! The limit is `Settings::memory_budget_mb` when set, else the machine's memory (the smaller
//! of the physical memory and the cgroup limit, where the system says; no limit but address
//! arithmetic where it does not).

use crate::error::{Error, Result};
use crate::scene::{Matrix4, Scene};
use crate::settings::{Method, Settings};

/// Bytes per frame of each moving object's sampled motion: the key (translation, rotation,
/// scale), its affine map, and the per-frame cache (affine, key, pad factor).
const MOTION_BYTES: u64 = 80 + 96 + 184;
/// Bytes per frame of a moving object's swept boxes (at least 2·frames − 1 dyadic intervals
/// of two corners each).
const SWEPT_BYTES: u64 = 2 * 48;
/// Bytes per frame and corner of the output: the per-frame buffers and the final array (f32 RGB).
const OUTPUT_BYTES: u64 = 2 * 12;
/// Bytes of one per-frame vector or colour track entry.
const TRACK3_BYTES: u64 = 24;

/// What the per-frame memory of a solve is made of, in bytes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Estimate {
    /// Frames of the solve.
    pub frames: u64,
    /// Total bytes (saturating).
    pub bytes: u64,
    /// The largest part, for the message ("the output: 1.2 GB").
    pub largest: (String, u64),
}

impl Estimate {
    fn add(&mut self, what: &str, bytes: u64) {
        self.bytes = self.bytes.saturating_add(bytes);
        if bytes > self.largest.1 {
            self.largest = (what.to_string(), bytes);
        }
    }
}

/// The per-frame memory a solve of `scene` with `settings` needs at least, with the scene's
/// frame count as it is. Tracks of one entry are constant (not per frame).
#[must_use]
pub fn estimate(scene: &Scene, settings: &Settings) -> Estimate {
    estimate_with(scene, settings, scene.frames.count as u64, |len| len > 1)
}

/// The estimate for `frames` frames of a scene built with fewer (a built-in scene made at two
/// frames to see which of its tracks are per frame): tracks longer than one entry count as one
/// entry per frame, and the scene's own per-frame tracks are counted as well, since they are
/// not allocated yet.
#[must_use]
pub fn estimate_for_frames(probe: &Scene, settings: &Settings, frames: u64) -> Estimate {
    let mut e = estimate_with(probe, settings, frames, |len| len > 1);
    let per_frame = |len: usize| u64::from(len > 1);
    let mut tracks = 0u64;
    for o in &probe.objects {
        tracks += per_frame(o.world_from_object.len()) * std::mem::size_of::<Matrix4>() as u64;
        tracks += per_frame(o.emission_scale.len()) * 8;
    }
    for l in &probe.lights {
        for len in [l.position.len(), l.direction.len(), l.color.len()] {
            tracks += per_frame(len) * TRACK3_BYTES;
        }
        tracks += per_frame(l.intensity.len()) * 8;
    }
    e.add(
        "the scene's per-frame tracks",
        tracks.saturating_mul(frames),
    );
    e
}

fn estimate_with(
    scene: &Scene,
    settings: &Settings,
    frames: u64,
    per_frame: impl Fn(usize) -> bool,
) -> Estimate {
    let mut e = Estimate {
        frames,
        ..Estimate::default()
    };
    let corners: u64 = scene
        .objects
        .iter()
        .map(|o| o.mesh.face_indices.len() as u64)
        .sum();
    let faces = scene.face_count() as u64;
    e.add(
        "the output (every corner's radiance at every frame)",
        corners.saturating_mul(OUTPUT_BYTES).saturating_mul(frames),
    );
    let moving = scene
        .objects
        .iter()
        .filter(|o| per_frame(o.world_from_object.len()))
        .count() as u64;
    e.add(
        "the sampled motions",
        moving
            .saturating_mul(MOTION_BYTES + SWEPT_BYTES)
            .saturating_mul(frames),
    );
    let light_tracks: u64 = scene
        .lights
        .iter()
        .map(|l| {
            [l.position.len(), l.direction.len()]
                .iter()
                .map(|&n| u64::from(per_frame(n)) * TRACK3_BYTES)
                .sum::<u64>()
                + u64::from(per_frame(l.color.len()) || per_frame(l.intensity.len())) * TRACK3_BYTES
        })
        .sum();
    e.add("the light tracks", light_tracks.saturating_mul(frames));
    if settings.method == Method::FrameByFrame {
        // One hierarchy (a root element per face) and one copy of the patches per frame.
        let per = (std::mem::size_of::<crate::hierarchy::Element>()
            + std::mem::size_of::<crate::geometry::Patch>()) as u64;
        e.add(
            "the frame-by-frame hierarchies (one per frame)",
            faces.saturating_mul(per).saturating_mul(frames),
        );
    }
    e
}

/// The memory a solve may use, in bytes, and what that limit is (for messages): the budget
/// when one is given, else the machine's memory where it is known.
#[must_use]
pub fn limit(budget_mb: Option<f64>) -> Option<(u64, String)> {
    // An unusable budget is the settings' error to report (Settings::validate); until then the
    // machine's memory is the limit.
    if let Some(mb) = budget_mb.filter(|mb| mb.is_finite() && *mb > 0.0) {
        return Some(((mb * 1e6) as u64, format!("the memory budget of {mb} MB")));
    }
    machine_memory().map(|b| {
        (
            b,
            format!("this machine's {:.0} MB of memory", b as f64 / 1e6),
        )
    })
}

/// Physical memory (Linux `/proc/meminfo`), or the cgroup's limit when it is smaller.
fn machine_memory() -> Option<u64> {
    let total = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<u64>().ok())
                .map(|kb| kb.saturating_mul(1024))
        })?;
    let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max")
        .ok()
        .and_then(|s| s.trim().parse::<u64>().ok());
    Some(cgroup.map_or(total, |c| c.min(total)))
}

/// Refuse an estimate above the limit.
///
/// # Errors
/// [`Error::FrameMemory`] naming the frames, the estimate, its largest part and the limit.
pub fn check_estimate(e: &Estimate, budget_mb: Option<f64>) -> Result<()> {
    let over_address_space = e.bytes >= u64::MAX / 2;
    let limit = limit(budget_mb);
    let too_much = over_address_space || limit.as_ref().is_some_and(|(l, _)| e.bytes > *l);
    if !too_much {
        return Ok(());
    }
    Err(Error::FrameMemory {
        frames: e.frames,
        needed_mb: e.bytes as f64 / 1e6,
        what: format!("{}: {:.0} MB", e.largest.0, e.largest.1 as f64 / 1e6),
        limit: limit.map_or_else(|| "what this machine can address".to_string(), |l| l.1),
    })
}

/// Refuse a solve whose per-frame memory alone would exceed the limit (the first line of
/// [`crate::solve`]).
///
/// # Errors
/// [`Error::FrameMemory`].
pub fn check(scene: &Scene, settings: &Settings) -> Result<()> {
    check_estimate(&estimate(scene, settings), settings.memory_budget_mb)
}

/// Refuse `frames` frames of a scene built at fewer (see [`estimate_for_frames`]) before it is
/// built.
///
/// # Errors
/// [`Error::FrameMemory`].
pub fn check_for_frames(probe: &Scene, settings: &Settings, frames: u64) -> Result<()> {
    check_estimate(
        &estimate_for_frames(probe, settings, frames),
        settings.memory_budget_mb,
    )
}

/// Refuse `frames` × `bytes_per_frame` bytes (for callers that allocate per-frame arrays of
/// their own, such as the Blender add-on's export).
///
/// # Errors
/// [`Error::FrameMemory`].
pub fn check_bytes(
    frames: u64,
    bytes_per_frame: u64,
    what: &str,
    budget_mb: Option<f64>,
) -> Result<()> {
    let mut e = Estimate {
        frames,
        ..Estimate::default()
    };
    e.add(what, frames.saturating_mul(bytes_per_frame));
    check_estimate(&e, budget_mb)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Cornell box at 10⁹ frames needs far more than any machine (its output alone is
    /// corners × 24 B × 10⁹); at 24 frames it passes.
    #[test]
    fn huge_frame_counts_are_refused() {
        let probe = crate::scenes::cornell(2);
        let s = Settings::default();
        assert!(check_for_frames(&probe, &s, 24).is_ok());
        let err = check_for_frames(&probe, &s, 1_000_000_000).expect_err("10⁹ frames");
        assert!(
            matches!(
                err,
                Error::FrameMemory {
                    frames: 1_000_000_000,
                    ..
                }
            ),
            "{err}"
        );
        let mut big = crate::scenes::cornell(1);
        big.frames.count = 1 << 40;
        assert!(matches!(check(&big, &s), Err(Error::FrameMemory { .. })));
        // A budget of 1000 MB refuses 10⁸ frames; 10⁴ fit.
        let s = Settings {
            memory_budget_mb: Some(1000.0),
            ..Settings::default()
        };
        assert!(check_for_frames(&probe, &s, 100_000_000).is_err());
        assert!(check_for_frames(&probe, &s, 10_000).is_ok());
        assert!(check_bytes(u64::MAX, 16, "x", None).is_err());
    }
}
