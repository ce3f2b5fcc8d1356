//! Sub-clips and frame picks: every K-th frame of a scene as a scene of its own (for
//! frame-by-frame references and checks), and chosen frames of frames × points × 3 samples.

use sthr::Scene;

/// Every k-th frame of a scene (frame i of the result is frame i·k of the original, at the same
/// time): per-frame tracks are subsampled, fps divided by k.
pub(super) fn subsample(scene: &Scene, k: usize) -> Scene {
    subsample_from(scene, k, 0)
}

/// Frames `offset`, `offset + k`, … of a scene as a scene of their own, for frame-by-frame solves:
/// frame i of the result holds the tracks of frame i·k + offset (a frame-by-frame solve evaluates
/// the tracks at frame times only, so the shift of the clock by `offset` frames does not matter).
pub(super) fn subsample_from(scene: &Scene, k: usize, offset: usize) -> Scene {
    let n = scene.frames.count;
    let m = n.saturating_sub(offset).div_ceil(k).max(1);
    fn pick<T: Copy>(v: &mut Vec<T>, n: usize, k: usize, offset: usize) {
        if v.len() == n && n > 1 {
            *v = v.iter().skip(offset).step_by(k).copied().collect();
        }
    }
    let mut s = scene.clone();
    s.frames.count = m;
    s.frames.fps = scene.frames.fps / k as f64;
    for o in &mut s.objects {
        pick(&mut o.world_from_object, n, k, offset);
        pick(&mut o.emission_scale, n, k, offset);
    }
    for l in &mut s.lights {
        pick(&mut l.position, n, k, offset);
        pick(&mut l.direction, n, k, offset);
        pick(&mut l.color, n, k, offset);
        pick(&mut l.intensity, n, k, offset);
    }
    s
}

/// Frames 0, k, 2k, … (m of them) of frames × points × 3 samples.
pub(super) fn pick_frames(samples: &[f32], np: usize, k: usize, m: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(m * np * 3);
    for i in 0..m {
        let f = i * k;
        out.extend_from_slice(&samples[f * np * 3..(f + 1) * np * 3]);
    }
    out
}

/// Frames `list` of frames × np × 3 samples.
pub(super) fn pick_list(samples: &[f32], np: usize, list: &[usize]) -> Vec<f32> {
    let mut out = Vec::with_capacity(list.len() * np * 3);
    for &f in list {
        out.extend_from_slice(&samples[f * np * 3..(f + 1) * np * 3]);
    }
    out
}
