//! Error and temporal-discontinuity measures (notes/theory.md §6.1).

/// Per-frame relative L1 and L2 errors of corner radiance `a` against `reference`
/// (both frames × corners × 3), on the channel mean: (L1, L2) per frame.
#[must_use]
pub fn relative_errors(a: &[f32], reference: &[f32], frames: usize) -> Vec<(f64, f64)> {
    let per = reference.len().checked_div(frames).unwrap_or(0);
    (0..frames)
        .map(|f| {
            let (mut d1, mut r1, mut d2, mut r2) = (0.0, 0.0, 0.0, 0.0);
            for i in (f * per..(f + 1) * per).step_by(3) {
                let x = (f64::from(a[i]) + f64::from(a[i + 1]) + f64::from(a[i + 2])) / 3.0;
                let y = (f64::from(reference[i])
                    + f64::from(reference[i + 1])
                    + f64::from(reference[i + 2]))
                    / 3.0;
                d1 += (x - y).abs();
                r1 += y.abs();
                d2 += (x - y) * (x - y);
                r2 += y * y;
            }
            (
                if r1 > 0.0 { d1 / r1 } else { d1 },
                if r2 > 0.0 {
                    (d2 / r2).sqrt()
                } else {
                    d2.sqrt()
                },
            )
        })
        .collect()
}

/// Flicker Φ_f = Σ|ΔB_f − ΔB_ref,f| / Σ|B_ref(t_f)| between consecutive frames (channel mean).
#[must_use]
pub fn flicker(a: &[f32], reference: &[f32], frames: usize) -> Vec<f64> {
    let per = reference.len().checked_div(frames).unwrap_or(0);
    let lum =
        |v: &[f32], i: usize| (f64::from(v[i]) + f64::from(v[i + 1]) + f64::from(v[i + 2])) / 3.0;
    (0..frames.saturating_sub(1))
        .map(|f| {
            let (mut num, mut den) = (0.0, 0.0);
            for k in (0..per).step_by(3) {
                let (i, j) = (f * per + k, (f + 1) * per + k);
                num += ((lum(a, j) - lum(a, i)) - (lum(reference, j) - lum(reference, i))).abs();
                den += lum(reference, i).abs();
            }
            if den > 0.0 {
                num / den
            } else {
                num
            }
        })
        .collect()
}
