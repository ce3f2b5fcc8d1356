//! The refinement oracle of seed §3.4.
//!
//! For a link, the radiance the link predicts on its receiver, ρ_k Σᵢ λᵢ Φᵢ(τ) with λ = I_kl·B_l
//! (constant over the receiver: Haar in space), is compared at control points x_c and control
//! times τ_m with a direct evaluation ρ_k B_l(τ_m) F(x_c, τ_m) of the emitter's contribution. The
//! control points and times differ from the quadrature nodes (at L-point Gauss nodes a projection
//! interpolates, so the error there is zero: theory §3.2) and include the interval's ends.
//!
//! Refine when ‖e‖∞ > ε. Split in time when the space-averaged temporal variance of the errors
//! exceeds the time-averaged spatial variance, V_t = mean_c Var_m e > V_s = mean_m Var_c e,
//! else in space.

use crate::basis::{phi, Mat};
use crate::hierarchy::Rgb;

/// What the oracle asks for a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The link is accurate enough.
    Keep,
    /// Refine in space first.
    Space,
    /// Refine in time first.
    Time,
    /// Refine the emitter in space: its mean radiance hides a variation.
    Emitter,
}

/// Decide from the errors e(c, m), stored control-point major (`err[c * nt + m]`).
#[must_use]
pub fn decide(max_err: f64, err: &[f64], nc: usize, nt: usize, eps: f64) -> Verdict {
    if max_err.is_nan() || max_err <= eps {
        return Verdict::Keep;
    }
    if nt <= 1 {
        return Verdict::Space;
    }
    let var = |vals: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = vals.collect();
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n
    };
    let v_space = (0..nt)
        .map(|m| var(&mut (0..nc).map(|c| err[c * nt + m])))
        .sum::<f64>()
        / nt as f64;
    let v_time = (0..nc)
        .map(|c| var(&mut (0..nt).map(|m| err[c * nt + m])))
        .sum::<f64>()
        / nc as f64;
    if v_time > v_space {
        Verdict::Time
    } else {
        Verdict::Space
    }
}

/// The part of a link's errors `err[c·nt + m]` (nc control points × nt control times) that a
/// split in time could remove: the largest departure, at any control point, of an error from
/// that point's mean over the times, max_c max_m |e(x_c, τ_m) − ē(x_c)|.
#[must_use]
pub fn temporal_part(err: &[f64], nc: usize, nt: usize) -> f64 {
    if nt <= 1 {
        return 0.0;
    }
    (0..nc)
        .map(|c| {
            let row = &err[c * nt..(c + 1) * nt];
            let mean = row.iter().sum::<f64>() / nt as f64;
            row.iter().map(|e| (e - mean).abs()).fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

/// Errors of an element-to-element link from its cached control form factors.
///
/// `s_recv` holds the normalised positions of the control times in the receiver's interval and
/// `emit_at` the emitter's radiance at those times, taken from the finest levels of its subtree
/// (so the error sees variation that the emitter's own coefficients average out).
/// `control[c * nf + m]` holds F(x_c, τ_m) (nf = 1 when the kernel is constant in time).
/// `pred_extra[m]`, when given, is what the link delivers at τ_m beyond λ (its time-detail
/// deposit on the receiver's time leaf, `crate::time_detail`). Returns ‖e‖∞ (largest channel)
/// and the channel-summed signed errors.
#[must_use]
pub fn element_errors(
    matrix: &Mat,
    b_emit: &Rgb,
    emit_at: &[[f64; 3]],
    rho: [f64; 3],
    order: usize,
    control: &[f32],
    nc: usize,
    s_recv: &[f64],
    pred_extra: &[[f64; 3]],
) -> (f64, Vec<f64>) {
    let nt = s_recv.len();
    let nf = control.len().checked_div(nc).unwrap_or(1).max(1);
    let mut lambda = [[0.0; 3]; 3];
    for ch in 0..3 {
        for i in 0..order {
            lambda[ch][i] = (0..order).map(|j| matrix[i][j] * b_emit[ch][j]).sum();
        }
    }
    let mut err = vec![0.0; nc * nt];
    let mut max_err: f64 = 0.0;
    for m in 0..nt {
        let mut pred = [0.0; 3];
        for ch in 0..3 {
            pred[ch] = (0..order).map(|i| lambda[ch][i] * phi(i, s_recv[m])).sum();
            if let Some(x) = pred_extra.get(m) {
                pred[ch] += x[ch];
            }
        }
        for c in 0..nc {
            let f = f64::from(control[c * nf + m.min(nf - 1)]);
            let mut sum = 0.0;
            for ch in 0..3 {
                let e = rho[ch] * (pred[ch] - emit_at[m][ch] * f);
                max_err = max_err.max(e.abs());
                sum += e;
            }
            err[c * nt + m] = sum;
        }
    }
    (max_err, err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_errors_never_ask_for_time() {
        // Errors that vary across control points but not in time: a space split.
        let nc = 4;
        let nt = 5;
        let err: Vec<f64> = (0..nc * nt).map(|i| (i / nt) as f64 * 0.1).collect();
        assert_eq!(decide(0.3, &err, nc, nt, 0.01), Verdict::Space);
        let err: Vec<f64> = (0..nc * nt).map(|i| (i % nt) as f64 * 0.1).collect();
        assert_eq!(decide(0.4, &err, nc, nt, 0.01), Verdict::Time);
        assert_eq!(decide(0.001, &err, nc, nt, 0.01), Verdict::Keep);
    }
}
