//! The error measures of a run against the reference, on the channel mean (docs/benchmarks.md,
//! "What is measured"): area-weighted relative L1/L2 and flicker on the grid (`grid_errors`,
//! `pair_flicker` for strided frame pairs), corner statistics, the space-time seed's jumps, and the
//! automatic probe point.

use super::grid::Point;
use sthr::Solution;

/// Errors of one run against the reference (relative, on the channel mean).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct ErrorStats {
    pub(super) l1_mean: f64,
    pub(super) l1_max: f64,
    pub(super) l2_mean: f64,
    pub(super) l2_max: f64,
    pub(super) flicker_mean: f64,
    pub(super) flicker_max: f64,
    pub(super) tv_ratio: f64,
    pub(super) negative_fraction: f64,
}

impl ErrorStats {
    /// The corner statistics of a run measured without reference corners: NaN where they would
    /// be compared, 0 for the grid-only fields.
    pub(super) fn no_corners() -> Self {
        Self {
            l1_mean: f64::NAN,
            l1_max: f64::NAN,
            l2_mean: f64::NAN,
            l2_max: f64::NAN,
            flicker_mean: f64::NAN,
            ..Self::default()
        }
    }
}

/// Corner error statistics from per-frame (relative L1, relative L2) errors.
pub(super) fn corner_stats(e: &[(f64, f64)], flicker_mean: f64) -> ErrorStats {
    ErrorStats {
        l1_mean: mean(e.iter().map(|x| x.0)),
        l1_max: e.iter().map(|x| x.0).fold(0.0, f64::max),
        l2_mean: mean(e.iter().map(|x| x.1)),
        l2_max: e.iter().map(|x| x.1).fold(0.0, f64::max),
        flicker_mean,
        ..ErrorStats::default()
    }
}

/// The mean of the values (0 for none).
pub(super) fn mean(it: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in it {
        s += x;
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// The channel mean of sample `i` of RGB samples.
pub(super) fn lum(v: &[f32], i: usize) -> f64 {
    (f64::from(v[3 * i]) + f64::from(v[3 * i + 1]) + f64::from(v[3 * i + 2])) / 3.0
}

/// Area-weighted relative L1/L2 per frame (mean and max over frames), flicker
/// Φ_f = Σw|ΔB_f − ΔB_ref,f| / Σw|B_ref(t_f)|, the total-variation ratio
/// Σw·TV(B) / Σw·TV(B_ref) − 1, and the fraction of counted samples below zero.
pub(super) fn grid_errors(a: &[f32], r: &[f32], w: &[f64], frames: usize) -> ErrorStats {
    let np = w.len();
    let (mut l1s, mut l2s, mut fls) = (Vec::new(), Vec::new(), Vec::new());
    let (mut tv_a, mut tv_r) = (0.0, 0.0);
    let (mut neg, mut counted) = (0usize, 0usize);
    for f in 0..frames {
        let (mut d1, mut r1, mut d2, mut r2) = (0.0, 0.0, 0.0, 0.0);
        let (mut fnum, mut fden) = (0.0, 0.0);
        for p in 0..np {
            if w[p] <= 0.0 {
                continue;
            }
            let (x, y) = (lum(a, f * np + p), lum(r, f * np + p));
            d1 += w[p] * (x - y).abs();
            r1 += w[p] * y.abs();
            d2 += w[p] * (x - y) * (x - y);
            r2 += w[p] * y * y;
            counted += 1;
            if x < 0.0 {
                neg += 1;
            }
            if f + 1 < frames {
                let (x1, y1) = (lum(a, (f + 1) * np + p), lum(r, (f + 1) * np + p));
                fnum += w[p] * ((x1 - x) - (y1 - y)).abs();
                fden += w[p] * y.abs();
                tv_a += w[p] * (x1 - x).abs();
                tv_r += w[p] * (y1 - y).abs();
            }
        }
        l1s.push(if r1 > 0.0 { d1 / r1 } else { d1 });
        l2s.push(if r2 > 0.0 {
            (d2 / r2).sqrt()
        } else {
            d2.sqrt()
        });
        if f + 1 < frames {
            fls.push(if fden > 0.0 { fnum / fden } else { fnum });
        }
    }
    ErrorStats {
        l1_mean: mean(l1s.iter().copied()),
        l1_max: l1s.iter().copied().fold(0.0, f64::max),
        l2_mean: mean(l2s.iter().copied()),
        l2_max: l2s.iter().copied().fold(0.0, f64::max),
        flicker_mean: mean(fls.iter().copied()),
        flicker_max: fls.iter().copied().fold(0.0, f64::max),
        tv_ratio: if tv_r > 0.0 {
            tv_a / tv_r - 1.0
        } else {
            f64::NAN
        },
        negative_fraction: if counted > 0 {
            neg as f64 / counted as f64
        } else {
            0.0
        },
    }
}

/// The seed's temporal discontinuity at the dyadic times T/4, T/2, 3T/4 (space-time solutions):
/// J(t) = Σw|B(t⁺) − B(t⁻)| / Σw·B̄, B̄ the time mean of the run at the point. Returns
/// (J(T/2), max J).
pub(super) fn jumps(
    sol: &Solution,
    points: &[Point],
    w: &[f64],
    grid: &[f32],
    frames: usize,
) -> (Option<f64>, Option<f64>) {
    let np = points.len();
    let duration = sol.frames().duration();
    let means: Vec<f64> = (0..np)
        .map(|p| mean((0..frames).map(|f| lum(grid, f * np + p))))
        .collect();
    let mut out = Vec::new();
    for q in [0.25, 0.5, 0.75] {
        let t = q * duration;
        let (mut num, mut den) = (0.0, 0.0);
        for (p, pt) in points.iter().enumerate() {
            if w[p] <= 0.0 {
                continue;
            }
            let Some((l, r)) = sol.limits(pt.object, pt.face, pt.uv, t) else {
                return (None, None);
            };
            let d = ((r[0] - l[0]) + (r[1] - l[1]) + (r[2] - l[2])) / 3.0;
            num += w[p] * d.abs();
            den += w[p] * means[p].abs();
        }
        if den <= 0.0 {
            return (None, None);
        }
        out.push(num / den);
    }
    (Some(out[1]), Some(out.iter().copied().fold(0.0, f64::max)))
}

/// The counted point whose reference luminance varies most in time relative to its mean (among
/// points with a mean of at least 10% of the brightest point's mean).
pub(super) fn auto_probe(grid: &[f32], w: &[f64], frames: usize) -> usize {
    let np = w.len();
    let stats: Vec<(f64, f64)> = (0..np)
        .map(|p| {
            let m = mean((0..frames).map(|f| lum(grid, f * np + p)));
            let v = mean((0..frames).map(|f| (lum(grid, f * np + p) - m).powi(2)));
            (m, v.sqrt())
        })
        .collect();
    let top = stats
        .iter()
        .zip(w)
        .filter(|(_, &w)| w > 0.0)
        .map(|(s, _)| s.0)
        .fold(0.0, f64::max);
    let mut best = (0usize, -1.0);
    for (p, (m, sd)) in stats.iter().enumerate() {
        if w[p] > 0.0 && *m >= 0.1 * top && *m > 0.0 && sd / m > best.1 {
            best = (p, sd / m);
        }
    }
    best.0
}

/// Flicker on frame pairs: Φ_i = Σw|(a1 − a0) − (r1 − r0)| / Σw|r0| per pair, and the
/// total-variation ratio over the pairs; (mean Φ, max Φ, TV ratio − 1).
pub(super) fn pair_flicker(
    a0: &[f32],
    a1: &[f32],
    r0: &[f32],
    r1: &[f32],
    w: &[f64],
) -> (f64, f64, f64) {
    let np = w.len();
    let pairs = r1.len() / (3 * np).max(1);
    let (mut fl, mut tv_a, mut tv_r) = (Vec::new(), 0.0, 0.0);
    for i in 0..pairs {
        let (mut num, mut den) = (0.0, 0.0);
        for p in 0..np {
            if w[p] <= 0.0 {
                continue;
            }
            let k = i * np + p;
            let (da, dr) = (lum(a1, k) - lum(a0, k), lum(r1, k) - lum(r0, k));
            num += w[p] * (da - dr).abs();
            den += w[p] * lum(r0, k).abs();
            tv_a += w[p] * da.abs();
            tv_r += w[p] * dr.abs();
        }
        fl.push(if den > 0.0 { num / den } else { num });
    }
    (
        mean(fl.iter().copied()),
        fl.iter().copied().fold(0.0, f64::max),
        if tv_r > 0.0 {
            tv_a / tv_r - 1.0
        } else {
            f64::NAN
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(got: f64, want: f64) {
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }

    #[test]
    fn grid_errors_of_a_scaled_field() {
        // a = 1.1 × r everywhere: relative L1 = L2 = 0.1 in every frame, no flicker beyond the
        // scaled change, TV ratio 0.1.
        let r: Vec<f32> = (0..2 * 3 * 3).map(|i| 1.0 + (i / 9) as f32).collect();
        let a: Vec<f32> = r.iter().map(|x| x * 1.1).collect();
        let e = grid_errors(&a, &r, &[1.0, 2.0, 1.0], 2);
        assert!((e.l1_mean - 0.1).abs() < 1e-6 && (e.l2_max - 0.1).abs() < 1e-6);
        assert!((e.tv_ratio - 0.1).abs() < 1e-6);
        assert!((e.flicker_mean - 0.1).abs() < 1e-6);
    }

    #[test]
    fn grid_errors_by_hand() {
        // Three points, weights 1, 3, 0 (the last is not counted), two frames; luminance = the
        // channel mean (reference point 0 at frame 0 is (0, 1, 2): luminance 1).
        //   reference  frame 0: 1, 2, 100   frame 1: 2, 2, 100
        //   run        frame 0: 2, 1, −50   frame 1: 2, 4, −50
        // Frame 0: L1 = (1·|2−1| + 3·|1−2|) / (1·1 + 3·2) = 4/7, L2 = √((1·1 + 3·1) / (1·1 + 3·4)) = √(4/13).
        // Frame 1: L1 = (0 + 3·|4−2|) / (1·2 + 3·2) = 6/8, L2 = √((0 + 3·4) / (1·4 + 3·4)) = √(12/16).
        // Flicker 0→1: (1·|0 − 1| + 3·|3 − 0|) / (1·1 + 3·2) = 10/7 (the only pair: mean = max).
        // TV: run 1·0 + 3·3 = 9, reference 1·1 + 3·0 = 1, ratio 9/1 − 1 = 8.
        // No counted sample is negative (the −50 has weight 0).
        let grey = |v: &[f32]| v.iter().flat_map(|&x| [x; 3]).collect::<Vec<f32>>();
        let mut r = grey(&[1.0, 2.0, 100.0, 2.0, 2.0, 100.0]);
        r[..3].copy_from_slice(&[0.0, 1.0, 2.0]);
        let a = grey(&[2.0, 1.0, -50.0, 2.0, 4.0, -50.0]);
        let e = grid_errors(&a, &r, &[1.0, 3.0, 0.0], 2);
        close(e.l1_mean, (4.0 / 7.0 + 0.75) / 2.0);
        close(e.l1_max, 0.75);
        close(e.l2_mean, ((4.0f64 / 13.0).sqrt() + 0.75f64.sqrt()) / 2.0);
        close(e.l2_max, 0.75f64.sqrt());
        close(e.flicker_mean, 10.0 / 7.0);
        close(e.flicker_max, 10.0 / 7.0);
        close(e.tv_ratio, 8.0);
        close(e.negative_fraction, 0.0);
    }

    #[test]
    fn corner_stats_by_hand() {
        // Per-frame (L1, L2) = (0.1, 0.2), (0.3, 0.1): L1 mean 0.2, max 0.3; L2 mean 0.15, max 0.2;
        // the flicker passed through; the grid-only fields stay 0.
        let s = corner_stats(&[(0.1, 0.2), (0.3, 0.1)], 0.5);
        close(s.l1_mean, 0.2);
        close(s.l1_max, 0.3);
        close(s.l2_mean, 0.15);
        close(s.l2_max, 0.2);
        close(s.flicker_mean, 0.5);
        close(s.flicker_max + s.tv_ratio + s.negative_fraction, 0.0);
        // No frames: means of nothing are 0, and so are the maxima.
        let s = corner_stats(&[], f64::NAN);
        close(s.l1_mean + s.l1_max + s.l2_mean + s.l2_max, 0.0);
    }

    #[test]
    fn auto_probe_skips_uncounted_and_dim_points() {
        // Luminance over two frames, weights 1, 1, 0, 1:
        //   point 0: 1, 1      mean 1,    sd 0:   ratio 0
        //   point 1: 1, 3      mean 2,    sd 1:   ratio ½
        //   point 2: 0, 10     mean 5,    sd 5:   ratio 1, but not counted (weight 0)
        //   point 3: 0.05, 0.25 mean 0.15, sd 0.1: ratio ⅔, but dimmer than 10% of the brightest
        //            counted mean (0.1 · 2 = 0.2)
        // so point 1.
        let lums = [1.0, 1.0, 0.0, 0.05, 1.0, 3.0, 10.0, 0.25];
        let grid: Vec<f32> = lums.iter().flat_map(|&x| [x; 3]).collect();
        assert_eq!(auto_probe(&grid, &[1.0, 1.0, 0.0, 1.0], 2), 1);
    }
}
