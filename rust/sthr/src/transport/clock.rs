//! The time axis of a solve: dyadic intervals mapped to seconds, the Gauss nodes of the
//! interaction matrices and the oracle's control times (seed §2.2, theory §3.2).

use super::*;

/// Control times per interval used by the oracle: {0, ¼, ½, ¾, 1}·|T| + α (theory §3.2): they
/// include both ends and avoid the nodes of the even Gauss rules used for the matrices.
pub const CONTROL_TIMES: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];

/// The time axis of a solve: the animation [0, duration), or one frozen instant (baseline).
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    /// Length of the time tree's root interval (seconds): the clip's count / fps, or, when the
    /// lights change, the next power of two of frames ([`Clock::aligned`]).
    pub duration: f64,
    /// Frames of the clip (the output's frames 0..frames), ≤ duration · fps.
    pub frames: usize,
    /// Frames per second.
    pub fps: f64,
    /// Frozen time for a frame-by-frame solve.
    pub fixed: Option<f64>,
    /// Deepest dyadic level.
    pub max_level: u8,
}

impl Clock {
    /// The clock of a clip of `frames` frames whose time tree is the clip itself: root
    /// [0, frames / fps), leaves of frames / 2^max_level frames.
    #[must_use]
    pub fn clip(frames: usize, fps: f64, max_level: u8) -> Self {
        Clock {
            duration: frames as f64 / fps,
            frames,
            fps,
            fixed: None,
            max_level,
        }
    }

    /// The clock of a clip whose time tree is aligned with its frames: root [0, 2^L / fps)
    /// with 2^L the next power of two ≥ `frames`, so that every frame f/fps is a boundary of
    /// the dyadic intervals of level L (leaves of one frame at `max_level` = L). Tracks are
    /// linear between frames, so every kink of a light's power is on a frame, and a Legendre
    /// fit of order ≥ 2 over an L-level leaf reproduces a piecewise-linear track exactly. On
    /// the clip's own dyadic intervals a frame falls inside a leaf (24 frames: leaves of ¾
    /// frame), and the fit over the leaf holding a switch bleeds it into the frame before
    /// (a light switched on after frame 11: 52–58 % off at frame 11, issue 21). The frames past
    /// the clip are never read, and the oracle's errors there count for nothing
    /// ([`Self::past_clip`]).
    #[must_use]
    pub fn aligned(frames: usize, fps: f64, max_level: u8) -> Self {
        let padded = frames.max(1).next_power_of_two();
        Clock {
            duration: padded as f64 / fps,
            frames,
            fps,
            fixed: None,
            max_level,
        }
    }

    /// The clock of a frame-by-frame solve: time frozen at t.
    #[must_use]
    pub fn frozen(frames: usize, fps: f64, t: f64) -> Self {
        Clock {
            duration: frames as f64 / fps,
            frames,
            fps,
            fixed: Some(t),
            max_level: 0,
        }
    }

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
        self.nodes_in(
            iv,
            rule,
            self.segments(iv, frames_per_segment, max_segments),
        )
    }

    /// S = clamp(⌈frames / frames_per_segment⌉, 1, max_segments): the segments of
    /// [`Self::nodes`].
    #[must_use]
    pub fn segments(&self, iv: Interval, frames_per_segment: f64, max_segments: usize) -> usize {
        ((self.frames_in(iv) / frames_per_segment).ceil() as usize).clamp(1, max_segments.max(1))
    }

    /// Composite Gauss nodes in time over `iv` on `segments` equal segments (at least 1), weights
    /// summing to 1 ([`Self::nodes`]).
    #[must_use]
    pub fn nodes_in(&self, iv: Interval, rule: &Rule1, segments: usize) -> Vec<(f64, f64)> {
        if let Some(t) = self.fixed {
            return vec![(t, 1.0)];
        }
        let (a, b) = self.bounds(iv);
        let segments = segments.max(1);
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
    /// The output's frame times f / fps inside `iv` (both ends included, f < `frames`), the
    /// frames the solution is read at; the middle of `iv` when none falls in it (an interval
    /// inside one frame), and none for an interval past the clip ([`Self::past_clip`]).
    #[must_use]
    pub fn frame_times(&self, iv: Interval) -> Vec<f64> {
        if let Some(t) = self.fixed {
            return vec![t];
        }
        let (a, b) = self.bounds(iv);
        if a * self.fps >= self.frames as f64 - 1e-9 {
            return Vec::new();
        }
        let first = (a * self.fps - 1e-9).ceil().max(0.0) as usize;
        let last = ((b * self.fps + 1e-9).floor() as usize).min(self.frames.saturating_sub(1));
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

    /// Whether t lies past the clip's end frames / fps, in the part of an aligned time tree
    /// no frame is read from ([`Clock::aligned`]): the oracle's errors there count for nothing.
    /// Never true of a clock whose tree is the clip.
    #[must_use]
    pub fn past_clip(&self, t: f64) -> bool {
        self.fixed.is_none() && t * self.fps > self.frames as f64 + 1e-9
    }

    /// Middle of the clip, [0, frames / fps) (the frozen time of a frame-by-frame solve): where
    /// the geometry is placed for choices made once for the whole solve.
    #[must_use]
    pub fn clip_mid(&self) -> f64 {
        self.fixed.unwrap_or(0.5 * self.frames as f64 / self.fps)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every dyadic interval of level L = ⌈log₂ frames⌉ starts on a frame of an aligned clock
    /// (its leaves are one frame each), for clips that are and are not a power of two long;
    /// on the clip's own intervals frames fall inside leaves. `frame_times` reads no time past
    /// the clip.
    #[test]
    fn an_aligned_clock_puts_every_frame_on_a_leaf_boundary() {
        for frames in [1usize, 5, 12, 24, 32, 600] {
            let level = frames.next_power_of_two().trailing_zeros() as u8;
            let clock = Clock::aligned(frames, 24.0, level);
            for index in 0..(1u32 << level) {
                let (a, b) = clock.bounds(Interval { level, index });
                assert!(
                    ((a * 24.0) - f64::from(index)).abs() < 1e-9,
                    "{frames}: {a}"
                );
                assert!(((b - a) * 24.0 - 1.0).abs() < 1e-9);
            }
            let all = clock.frame_times(Interval::ROOT);
            assert_eq!(all.len(), frames, "{frames} frames read");
            let past = Interval {
                level,
                index: (1u32 << level) - 1,
            };
            if frames < frames.next_power_of_two() {
                assert!(
                    clock.frame_times(past).is_empty(),
                    "{frames}: past the clip"
                );
                assert!(clock.past_clip(clock.mid(past)));
            }
            assert!(!clock.past_clip(frames as f64 / 24.0) && !clock.past_clip(0.0));
            let clip = Clock::clip(frames, 24.0, level);
            let inside = (1..frames)
                .filter(|&f| {
                    let u = f as f64 * f64::from(1u32 << level) / frames as f64;
                    (u - u.round()).abs() > 1e-9
                })
                .count();
            assert_eq!(
                inside > 0,
                !frames.is_power_of_two(),
                "{frames}: frames inside the clip's own leaves"
            );
            assert_eq!(clip.frame_times(Interval::ROOT).len(), frames);
            assert!((clock.clip_mid() - clip.clip_mid()).abs() < 1e-12);
        }
    }
}
