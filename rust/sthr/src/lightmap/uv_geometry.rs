//! Geometry in a face's UV polygon: render triangles, barycentric weights, the nearest point of a
//! triangle, the footprint test of a texel, and the solver's face parameters of a UV point.

/// Render triangles of a face as corner triples (Blender/Cycles split quads along 0–2).
pub(super) fn render_triangles(n: u32) -> &'static [[usize; 3]] {
    if n == 4 {
        &[[0, 1, 2], [0, 2, 3]]
    } else {
        &[[0, 1, 2]]
    }
}

pub(super) fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

pub(super) fn cross2(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Barycentric weights of `p` in triangle (a, b, c), or `None` if it is degenerate.
pub(super) fn barycentric(p: [f64; 2], a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> Option<[f64; 3]> {
    let det = cross2(sub(b, a), sub(c, a));
    if det.abs() < 1e-300 {
        return None;
    }
    let w1 = cross2(sub(p, a), sub(c, a)) / det;
    let w2 = cross2(sub(b, a), sub(p, a)) / det;
    Some([1.0 - w1 - w2, w1, w2])
}

/// Closest point of segment [a, b] to p: (parameter along it, squared distance).
pub(super) fn closest_on_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64) {
    let d = sub(b, a);
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        ((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2
    } else {
        0.0
    }
    .clamp(0.0, 1.0);
    let q = [a[0] + t * d[0], a[1] + t * d[1]];
    let e = sub(p, q);
    (t, e[0] * e[0] + e[1] * e[1])
}

/// The point of triangle (a, b, c) nearest to p: (barycentric weights, squared distance).
pub(super) fn closest_on_triangle(p: [f64; 2], t: [[f64; 2]; 3]) -> Option<([f64; 3], f64)> {
    let w = barycentric(p, t[0], t[1], t[2])?;
    if w.iter().all(|&x| x >= -1e-12) {
        return Some((w, 0.0));
    }
    let mut best = ([1.0, 0.0, 0.0], f64::INFINITY);
    for e in 0..3 {
        let (i, j) = (e, (e + 1) % 3);
        let (s, d2) = closest_on_segment(p, t[i], t[j]);
        if d2 < best.1 {
            let mut w = [0.0; 3];
            w[i] = 1.0 - s;
            w[j] = s;
            best = (w, d2);
        }
    }
    Some(best)
}

/// Whether the closed axis-aligned square of half-size `h` centred at `c` meets triangle `t`
/// (separating axis test: the two box axes and the three edge normals).
pub(super) fn square_meets_triangle(c: [f64; 2], h: f64, t: [[f64; 2]; 3]) -> bool {
    for axis in 0..2 {
        let lo = t.iter().map(|p| p[axis]).fold(f64::INFINITY, f64::min);
        let hi = t.iter().map(|p| p[axis]).fold(f64::NEG_INFINITY, f64::max);
        if lo > c[axis] + h || hi < c[axis] - h {
            return false;
        }
    }
    for e in 0..3 {
        let d = sub(t[(e + 1) % 3], t[e]);
        let n = [-d[1], d[0]];
        let proj = |p: [f64; 2]| n[0] * p[0] + n[1] * p[1];
        let tri: Vec<f64> = t.iter().map(|&p| proj(p)).collect();
        let (tlo, thi) = (
            tri.iter().copied().fold(f64::INFINITY, f64::min),
            tri.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        let r = h * (n[0].abs() + n[1].abs());
        let cp = proj(c);
        if tlo > cp + r || thi < cp - r {
            return false;
        }
    }
    true
}

/// Face parameters of the point with barycentric weights `w` on render triangle `tri` of a
/// face with `n` corners at `q` (object space).
pub(super) fn face_params(n: u32, q: &[[f64; 3]], tri: [usize; 3], w: [f64; 3]) -> [f64; 2] {
    if n == 3 {
        return [w[1].clamp(0.0, 1.0), w[2].clamp(0.0, 1.0)];
    }
    // Corner parameters of the quad, and the affine guess on the render triangle.
    const C: [[f64; 2]; 4] = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
    let mut st = [0.0; 2];
    let mut x = [0.0; 3];
    for k in 0..3 {
        for a in 0..2 {
            st[a] += w[k] * C[tri[k]][a];
        }
        for a in 0..3 {
            x[a] += w[k] * q[tri[k]][a];
        }
    }
    // Gauss–Newton on the bilinear map B(s, t) = X (exact for parallelograms at once).
    for _ in 0..8 {
        let (s, t) = (st[0], st[1]);
        let mut b = [0.0; 3];
        let mut ds = [0.0; 3];
        let mut dt = [0.0; 3];
        for a in 0..3 {
            let (q0, q1, q2, q3) = (q[0][a], q[1][a], q[2][a], q[3][a]);
            b[a] =
                (1.0 - s) * (1.0 - t) * q0 + s * (1.0 - t) * q1 + s * t * q2 + (1.0 - s) * t * q3;
            ds[a] = (1.0 - t) * (q1 - q0) + t * (q2 - q3);
            dt[a] = (1.0 - s) * (q3 - q0) + s * (q2 - q1);
        }
        let r: Vec<f64> = (0..3).map(|a| x[a] - b[a]).collect();
        let dot = |u: &[f64], v: &[f64]| u.iter().zip(v).map(|(a, b)| a * b).sum::<f64>();
        let (a11, a12, a22) = (dot(&ds, &ds), dot(&ds, &dt), dot(&dt, &dt));
        let (g1, g2) = (dot(&ds, &r), dot(&dt, &r));
        let det = a11 * a22 - a12 * a12;
        if det.abs() < 1e-300 {
            break;
        }
        let step = [(a22 * g1 - a12 * g2) / det, (a11 * g2 - a12 * g1) / det];
        st = [
            (st[0] + step[0]).clamp(0.0, 1.0),
            (st[1] + step[1]).clamp(0.0, 1.0),
        ];
        if step[0].abs() + step[1].abs() < 1e-13 {
            break;
        }
    }
    st
}
