//! Gauss–Legendre rules on [0, 1], and product rules on the unit square and triangle.
//!
//! An n-point Gauss–Legendre rule integrates polynomials of degree ≤ 2n − 1 exactly. Nodes are
//! found by Newton's method on Pₙ from Chebyshev starting guesses; weights are
//! wᵢ = 2 / ((1 − xᵢ²) Pₙ′(xᵢ)²) on [−1, 1], halved for [0, 1].

/// Nodes and weights of a 1-D rule on [0, 1] (weights sum to 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Rule1 {
    /// Nodes in (0, 1), increasing.
    pub nodes: Vec<f64>,
    /// Weights, summing to 1.
    pub weights: Vec<f64>,
}

/// The n-point Gauss–Legendre rule on [0, 1].
///
/// # Panics
/// If `n == 0`.
#[must_use]
pub fn gauss_legendre(n: usize) -> Rule1 {
    assert!(n > 0, "a Gauss rule needs at least one node");
    let mut nodes = vec![0.0; n];
    let mut weights = vec![0.0; n];
    for i in 0..n {
        // Chebyshev-like initial guess for the i-th root of P_n on [-1, 1].
        let mut x = -(std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (p, d) = legendre_and_derivative(n, x);
            dp = d;
            let dx = p / d;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        let (_, d) = legendre_and_derivative(n, x);
        dp = if d.is_finite() { d } else { dp };
        nodes[i] = 0.5 * (x + 1.0);
        weights[i] = 1.0 / ((1.0 - x * x) * dp * dp);
    }
    Rule1 { nodes, weights }
}

/// Pₙ(x) and Pₙ′(x) by the three-term recurrence.
fn legendre_and_derivative(n: usize, x: f64) -> (f64, f64) {
    let (mut p0, mut p1) = (1.0, x);
    if n == 0 {
        return (1.0, 0.0);
    }
    for k in 2..=n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
    }
    let d = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, d)
}

/// A 2-D rule in the parameter domain of a patch: points (u, v) and weights summing to 1
/// (so that Σ wᵢ f(uᵢ, vᵢ) · Area approximates ∫ f dA for an affine patch).
#[derive(Debug, Clone, PartialEq)]
pub struct Rule2 {
    /// Parameter points.
    pub points: Vec<[f64; 2]>,
    /// Weights summing to 1.
    pub weights: Vec<f64>,
}

/// n×n tensor Gauss rule on the unit square.
#[must_use]
pub fn square_rule(n: usize) -> Rule2 {
    let g = gauss_legendre(n);
    let mut points = Vec::with_capacity(n * n);
    let mut weights = Vec::with_capacity(n * n);
    for (i, &u) in g.nodes.iter().enumerate() {
        for (j, &v) in g.nodes.iter().enumerate() {
            points.push([u, v]);
            weights.push(g.weights[i] * g.weights[j]);
        }
    }
    Rule2 { points, weights }
}

/// Collapsed (Duffy) n×n Gauss rule on the triangle {u, v ≥ 0, u + v ≤ 1}, returned as
/// barycentric-style (u, v) with weights summing to 1. Exact for polynomials of degree ≤ 2n − 2.
#[must_use]
pub fn triangle_rule(n: usize) -> Rule2 {
    let g = gauss_legendre(n);
    let mut points = Vec::with_capacity(n * n);
    let mut weights = Vec::with_capacity(n * n);
    for (i, &a) in g.nodes.iter().enumerate() {
        for (j, &b) in g.nodes.iter().enumerate() {
            // (a, b) ∈ [0,1]² ↦ (u, v) = (a, b(1 − a)), Jacobian (1 − a); area of the triangle ½.
            points.push([a, b * (1.0 - a)]);
            weights.push(2.0 * g.weights[i] * g.weights[j] * (1.0 - a));
        }
    }
    Rule2 { points, weights }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_is_exact_to_degree_2n_minus_1() {
        for n in 1..=16 {
            let g = gauss_legendre(n);
            for d in 0..2 * n {
                let approx: f64 = g
                    .nodes
                    .iter()
                    .zip(&g.weights)
                    .map(|(x, w)| w * x.powi(d as i32))
                    .sum();
                let exact = 1.0 / (d as f64 + 1.0);
                assert!(
                    (approx - exact).abs() < 1e-13,
                    "n={n} d={d}: {approx} vs {exact}"
                );
            }
        }
    }

    #[test]
    fn known_nodes() {
        let g = gauss_legendre(4);
        let expect = [
            0.0694318442029737,
            0.330009478207572,
            0.669990521792428,
            0.930568155797026,
        ];
        for (a, b) in g.nodes.iter().zip(expect) {
            assert!((a - b).abs() < 1e-14);
        }
    }

    #[test]
    fn triangle_rule_is_exact_for_low_degree() {
        let r = triangle_rule(3);
        // ∫_T u^a v^b dA / |T| = 2 a! b! / (a + b + 2)!
        let fact = |k: u32| (1..=k).product::<u32>().max(1) as f64;
        for a in 0..3u32 {
            for b in 0..(5 - a) {
                let approx: f64 = r
                    .points
                    .iter()
                    .zip(&r.weights)
                    .map(|(p, w)| w * p[0].powi(a as i32) * p[1].powi(b as i32))
                    .sum();
                let exact = 2.0 * fact(a) * fact(b) / fact(a + b + 2);
                assert!((approx - exact).abs() < 1e-13, "a={a} b={b}");
            }
        }
    }
}
