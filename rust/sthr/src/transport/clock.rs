//! The time axis of a solve: dyadic intervals mapped to seconds, the Gauss nodes of the
//! interaction matrices and the oracle's control times (seed §2.2, theory §3.2).

use super::*;

/// Control times per interval used by the oracle: {0, ¼, ½, ¾, 1}·|T| + α (theory §3.2): they
/// include both ends and avoid the nodes of the even Gauss rules used for the matrices.
pub const CONTROL_TIMES: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

/// The time axis of a solve: the animation [0, duration), or one frozen instant (baseline).
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    /// Length of the animation (seconds).
    pub duration: f64,
    /// Frames per second.
    pub fps: f64,
    /// Frozen time for a frame-by-frame solve.
    pub fixed: Option<f64>,
    /// Deepest dyadic level.
    pub max_level: u8,
}

impl Clock {
    /// [α, β) of an interval.
    #[must_use]
    pub fn bounds(&self, iv: Interval) -> (f64, f64) {
        iv.bounds(self.duration)
    }
    /// Normalised position s ∈ [0, 1] of t in the interval.
    #[must_use]
    pub fn s(&self, iv: Interval, t: f64) -> f64 {
        if self.fixed.is_some() {
            return 0.5;
        }
        let (a, b) = self.bounds(iv);
        (t - a) / (b - a)
    }
    /// Frames covered by an interval.
    #[must_use]
    pub fn frames_in(&self, iv: Interval) -> f64 {
        let (a, b) = self.bounds(iv);
        (b - a) * self.fps
    }

    /// Composite Gauss nodes in time over `iv`, weights summing to 1: the interval is cut into
    /// S = clamp(⌈frames / frames_per_segment⌉, 1, max_segments) equal segments, each with the
    /// rule. Motion and lights are only known per frame, so a long interval needs nodes spread
    /// over its frames: a few nodes over hundreds of frames would alias a sweeping spotlight.
    #[must_use]
    pub fn nodes(
        &self,
        iv: Interval,
        rule: &Rule1,
        frames_per_segment: f64,
        max_segments: usize,
    ) -> Vec<(f64, f64)> {
        if let Some(t) = self.fixed {
            return vec![(t, 1.0)];
        }
        let (a, b) = self.bounds(iv);
        let segments = ((self.frames_in(iv) / frames_per_segment).ceil() as usize)
            .clamp(1, max_segments.max(1));
        let h = (b - a) / segments as f64;
        let mut out = Vec::with_capacity(segments * rule.nodes.len());
        for k in 0..segments {
            let a0 = a + k as f64 * h;
            for (s, w) in rule.nodes.iter().zip(&rule.weights) {
                out.push((a0 + s * h, w / segments as f64));
            }
        }
        out
    }

    /// Oracle control times over `iv`: n equally spaced times including both ends, with
    /// n = clamp(frames / 8, 5, 17) (theory §3.2: more samples for longer intervals); n = 5 gives
    /// {0, ¼, ½, ¾, 1}. None of them is a node of the even Gauss rules used for the matrices.
    #[must_use]
    pub fn control_times(&self, iv: Interval) -> Vec<f64> {
        if let Some(t) = self.fixed {
            return vec![t];
        }
        let (a, b) = self.bounds(iv);
        let n = ((self.frames_in(iv) / 8.0).round() as usize).clamp(CONTROL_TIMES.len(), 17);
        (0..n)
            .map(|j| a + (b - a) * j as f64 / (n - 1) as f64)
            .collect()
    }
    /// The output's frame times f / fps inside `iv` (both ends included), the frames the
    /// solution is read at; the middle of `iv` when none falls in it. (The last frame's
    /// interval [T − 1/fps, T) holds no later frame: a track is flat there, and a fit's kink
    /// at its end is never seen.)
    #[must_use]
    pub fn frame_times(&self, iv: Interval) -> Vec<f64> {
        if let Some(t) = self.fixed {
            return vec![t];
        }
        let (a, b) = self.bounds(iv);
        let first = (a * self.fps - 1e-9).ceil().max(0.0) as usize;
        let last = ((b * self.fps + 1e-9).floor() as usize)
            .min(((self.duration * self.fps).round() as usize).saturating_sub(1));
        let out: Vec<f64> = (first..=last)
            .map(|f| f as f64 / self.fps)
            .filter(|t| *t >= a - 1e-12 && *t <= b + 1e-12)
            .collect();
        if out.is_empty() {
            vec![0.5 * (a + b)]
        } else {
            out
        }
    }

    /// Middle of an interval.
    #[must_use]
    pub fn mid(&self, iv: Interval) -> f64 {
        if let Some(t) = self.fixed {
            return t;
        }
        let (a, b) = self.bounds(iv);
        0.5 * (a + b)
    }
}
