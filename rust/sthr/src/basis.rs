//! The Legendre M_L time basis on dyadic intervals (seed §3.2, §3.7.2), two-scale matrices and
//! push-pull in time.
//!
//! On an interval T = [α, β), Φᵢ(t) = √(2i+1)·Pᵢ(2s − 1) with s = (t − α)/(β − α), normalised so
//! that (1/|T|) ∫_T Φᵢ Φⱼ dt = δᵢⱼ; a function's coefficients are cᵢ = (1/|T|) ∫_T f Φᵢ dt.
//! L = 1 is the box ("Haar") basis, L = 2 the seed's M2 (linear), L = 3 quadratic.
//!
//! Two-scale matrices (first child [α, mid), second [mid, β)):
//! P_ij = ∫₀¹ Φᵢ(u/2) Φⱼ(u) du and Q_ij = ∫₀¹ Φᵢ((1+u)/2) Φⱼ(u) du, computed with an exact Gauss
//! rule. Push (parent irradiance to children): I′ = Pᵀ I, I″ = Qᵀ I. Pull (children radiance to
//! parent): B = (P B′ + Q B″) / 2.

use crate::quadrature::gauss_legendre;

/// Largest supported order of the time basis.
pub const MAX_ORDER: usize = 3;

/// Coefficients of one scalar function on an interval (only the first L are used).
pub type Coeffs = [f64; MAX_ORDER];

/// An L×L matrix (only the leading L×L block is used).
pub type Mat = [[f64; MAX_ORDER]; MAX_ORDER];

/// A dyadic interval of the animation domain [t₀, t₁): [t₀ + |D|·index/2^level, … + |D|/2^level).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Interval {
    /// Depth: 0 is the whole animation.
    pub level: u8,
    /// Index among the 2^level intervals of this level.
    pub index: u32,
}

impl Interval {
    /// The whole animation.
    pub const ROOT: Interval = Interval { level: 0, index: 0 };

    /// The two halves.
    #[must_use]
    pub fn children(self) -> [Interval; 2] {
        let level = self.level + 1;
        [
            Interval {
                level,
                index: 2 * self.index,
            },
            Interval {
                level,
                index: 2 * self.index + 1,
            },
        ]
    }

    /// Exact, integer containment test: self ⊆ other.
    #[must_use]
    pub fn within(self, other: Interval) -> bool {
        self.level >= other.level && (self.index >> (self.level - other.level)) == other.index
    }

    /// The smaller of two nested intervals, or `None` if they are disjoint.
    #[must_use]
    pub fn intersect(self, other: Interval) -> Option<Interval> {
        if self.within(other) {
            Some(self)
        } else if other.within(self) {
            Some(other)
        } else {
            None
        }
    }

    /// The interval's length as a fraction of the root's, 2^−level.
    #[must_use]
    pub fn length(self) -> f64 {
        0.5f64.powi(i32::from(self.level))
    }

    /// [α, β) in seconds for an animation of length `duration` starting at 0.
    #[must_use]
    pub fn bounds(self, duration: f64) -> (f64, f64) {
        let n = f64::from(1u32 << self.level);
        (
            duration * f64::from(self.index) / n,
            duration * (f64::from(self.index) + 1.0) / n,
        )
    }

    /// Which child contains time t (0 or 1), for t inside the interval.
    #[must_use]
    pub fn child_of(self, t: f64, duration: f64) -> usize {
        let (a, b) = self.bounds(duration);
        usize::from(t >= 0.5 * (a + b))
    }
}

/// Φᵢ(s) for s ∈ [0, 1], i < L ≤ 3.
#[must_use]
pub fn phi(i: usize, s: f64) -> f64 {
    let x = 2.0 * s - 1.0;
    match i {
        0 => 1.0,
        1 => 3f64.sqrt() * x,
        2 => 5f64.sqrt() * 0.5 * (3.0 * x * x - 1.0),
        _ => 7f64.sqrt() * 0.5 * (5.0 * x * x * x - 3.0 * x),
    }
}

/// Evaluate Σᵢ cᵢ Φᵢ(s).
#[must_use]
pub fn eval(c: &Coeffs, order: usize, s: f64) -> f64 {
    (0..order).map(|i| c[i] * phi(i, s)).sum()
}

/// The two-scale matrices of an order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoScale {
    /// Order L.
    pub order: usize,
    /// First-child matrix P.
    pub p: Mat,
    /// Second-child matrix Q.
    pub q: Mat,
}

impl TwoScale {
    /// Compute P and Q with an L-point Gauss rule (the integrand has degree 2L − 2: exact).
    #[must_use]
    pub fn new(order: usize) -> Self {
        let g = gauss_legendre(order.max(1));
        let mut p = [[0.0; MAX_ORDER]; MAX_ORDER];
        let mut q = [[0.0; MAX_ORDER]; MAX_ORDER];
        for i in 0..order {
            for j in 0..order {
                for (u, w) in g.nodes.iter().zip(&g.weights) {
                    p[i][j] += w * phi(i, u / 2.0) * phi(j, *u);
                    q[i][j] += w * phi(i, (1.0 + u) / 2.0) * phi(j, *u);
                }
            }
        }
        TwoScale { order, p, q }
    }

    /// Push to child `which` (0 or 1): I′ = Pᵀ I or I″ = Qᵀ I.
    #[must_use]
    pub fn push(&self, which: usize, x: &Coeffs) -> Coeffs {
        let m = if which == 0 { &self.p } else { &self.q };
        let mut r = [0.0; MAX_ORDER];
        for j in 0..self.order {
            for i in 0..self.order {
                r[j] += m[i][j] * x[i];
            }
        }
        r
    }

    /// Pull from the two children: B = (P B′ + Q B″) / 2.
    #[must_use]
    pub fn pull(&self, first: &Coeffs, second: &Coeffs) -> Coeffs {
        let mut r = [0.0; MAX_ORDER];
        for i in 0..self.order {
            for j in 0..self.order {
                r[i] += 0.5 * (self.p[i][j] * first[j] + self.q[i][j] * second[j]);
            }
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_m2_matrices() {
        let ts = TwoScale::new(2);
        let h = 3f64.sqrt() / 2.0;
        let p = [[1.0, 0.0], [-h, 0.5]];
        let q = [[1.0, 0.0], [h, 0.5]];
        for i in 0..2 {
            for j in 0..2 {
                assert!((ts.p[i][j] - p[i][j]).abs() < 1e-15);
                assert!((ts.q[i][j] - q[i][j]).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn two_scale_identities_for_every_order() {
        for order in 1..=MAX_ORDER {
            let ts = TwoScale::new(order);
            // (P Pᵀ + Q Qᵀ)/2 = I
            for i in 0..order {
                for j in 0..order {
                    let s: f64 = (0..order)
                        .map(|k| 0.5 * (ts.p[i][k] * ts.p[j][k] + ts.q[i][k] * ts.q[j][k]))
                        .sum();
                    assert!(
                        (s - f64::from(u8::from(i == j))).abs() < 1e-14,
                        "order {order} ({i},{j}) {s}"
                    );
                }
                // P lower triangular with P_ii = 2^-i, Q = D P D.
                assert!((ts.p[i][i] - 0.5f64.powi(i as i32)).abs() < 1e-14);
                for j in 0..order {
                    if j > i {
                        assert!(ts.p[i][j].abs() < 1e-14);
                    }
                    let sign = if (i + j) % 2 == 0 { 1.0 } else { -1.0 };
                    assert!((ts.q[i][j] - sign * ts.p[i][j]).abs() < 1e-14);
                }
            }
            // pull(push(x)) = x
            let x = [0.7, -0.3, 0.2];
            let y = ts.pull(&ts.push(0, &x), &ts.push(1, &x));
            for i in 0..order {
                assert!((x[i] - y[i]).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn push_restricts_the_polynomial_exactly() {
        let ts = TwoScale::new(3);
        let x = [0.4, 0.25, -0.1];
        for which in 0..2 {
            let c = ts.push(which, &x);
            for k in 0..=10 {
                let u = k as f64 / 10.0;
                let s = (which as f64 + u) / 2.0;
                assert!((eval(&x, 3, s) - eval(&c, 3, u)).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn dyadic_containment() {
        let a = Interval { level: 3, index: 5 };
        assert!(a.within(Interval { level: 1, index: 1 }));
        assert!(!a.within(Interval { level: 1, index: 0 }));
        assert!(a.within(Interval::ROOT));
        assert_eq!(Interval::ROOT.intersect(a), Some(a));
        assert_eq!(a.intersect(Interval { level: 3, index: 4 }), None);
    }
}
