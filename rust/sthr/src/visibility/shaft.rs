//! Haines & Wallace's shaft between two boxes (DESIGN.md §5): which objects can block a link's
//! shadow rays.

use super::*;

/// Haines & Wallace's shaft between two axis-aligned boxes: a convex region given as half-spaces
/// n·x ≤ d — the six faces of the union box and, for every edge of the union box between a face
/// owned by one box only and a face owned by the other only, the plane through the matching
/// edges of the two boxes. Every plane has both boxes on its inside, so the shaft contains their
/// convex hull, hence every segment joining them. A small tolerance (1e-9 of the coordinates'
/// magnitude) is added to every d, so that rounding can only make the shaft larger: all tests
/// against it are conservative ("may meet"), never "misses" when something could touch.
#[derive(Debug, Clone)]
pub struct Shaft {
    /// Half-spaces n·x ≤ d (tolerance included in d).
    pub(super) planes: Vec<(DVec3, f64)>,
    /// The rounding tolerance added to every d.
    tol: f64,
    /// The corners of the two end boxes (for the triangle-plane test of [`Self::beside`]).
    ends: [[DVec3; 8]; 2],
}

/// The eight corners of a box.
fn box_corners(b: (DVec3, DVec3)) -> [DVec3; 8] {
    std::array::from_fn(|c| {
        DVec3::new(
            if c & 1 == 0 { b.0.x } else { b.1.x },
            if c & 2 == 0 { b.0.y } else { b.1.y },
            if c & 4 == 0 { b.0.z } else { b.1.z },
        )
    })
}

impl Shaft {
    /// The shaft joining boxes `a` and `b` (each (lo, hi); a point gives lo = hi).
    #[must_use]
    pub fn new(a: (DVec3, DVec3), b: (DVec3, DVec3)) -> Shaft {
        let lo = a.0.min(b.0);
        let hi = a.1.max(b.1);
        let scale = lo
            .abs()
            .max(hi.abs())
            .max_element()
            .max((hi - lo).max_element());
        let tol = 1e-9 * scale.max(1e-300);
        let mut planes = Vec::with_capacity(18);
        for i in 0..3 {
            let mut e = DVec3::ZERO;
            e[i] = 1.0;
            planes.push((e, hi[i] + tol));
            planes.push((-e, -lo[i] + tol));
        }
        // The coordinate of box `bx` on side `side` (0 = low, 1 = high) of axis `ax`.
        let side_of = |bx: (DVec3, DVec3), ax: usize, side: usize| {
            if side == 0 {
                bx.0[ax]
            } else {
                bx.1[ax]
            }
        };
        // Which box alone reaches the union box's face (axis, side): 0 = a, 1 = b, None = both.
        let owner = |ax: usize, side: usize| -> Option<usize> {
            let (va, vb) = (side_of(a, ax, side), side_of(b, ax, side));
            if va == vb {
                None
            } else if (va < vb) == (side == 0) {
                Some(0)
            } else {
                Some(1)
            }
        };
        for i in 0..3 {
            for j in i + 1..3 {
                for si in 0..2 {
                    for sj in 0..2 {
                        let (Some(oi), Some(oj)) = (owner(i, si), owner(j, sj)) else {
                            continue;
                        };
                        if oi == oj {
                            continue;
                        }
                        // p owns face (i, si), q owns face (j, sj): the hull's side runs from p's
                        // edge on both faces' lines to q's, parallel to the third axis.
                        let (p, q) = if oi == 0 { (a, b) } else { (b, a) };
                        let (pi, pj) = (side_of(p, i, si), side_of(p, j, sj));
                        let (qi, qj) = (side_of(q, i, si), side_of(q, j, sj));
                        let mut n = DVec3::ZERO;
                        n[i] = qj - pj;
                        n[j] = pi - qi;
                        let outward =
                            if si == 0 { -n[i] } else { n[i] } + if sj == 0 { -n[j] } else { n[j] };
                        if outward < 0.0 {
                            n = -n;
                        }
                        let len = n.length();
                        if len <= 0.0 || len.is_nan() {
                            continue;
                        }
                        n /= len;
                        planes.push((n, n[i] * pi + n[j] * pj + tol));
                    }
                }
            }
        }
        Shaft {
            planes,
            tol,
            ends: [box_corners(a), box_corners(b)],
        }
    }

    /// True when no shadow segment between the two end boxes, trimmed by the relative amount
    /// `trim` at both ends ([`SceneVisibility::trim`]), can touch the plane of triangle
    /// (a, e1, e2): both boxes lie on one side of it and the trimmed segments stay clear of it by
    /// more than the rounding tolerance. This culls faces that only touch the shaft's boundary,
    /// such as a wall meeting the ceiling along the edge of a ceiling element.
    pub(super) fn beside(&self, a: DVec3, e1: DVec3, e2: DVec3, trim: f64) -> bool {
        let n = e1.cross(e2);
        let heights = |c: &[DVec3; 8]| {
            c.iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    let h = n.dot(*p - a);
                    (lo.min(h), hi.max(h))
                })
        };
        let (ha, hb) = (heights(&self.ends[0]), heights(&self.ends[1]));
        let scale = self.ends[0]
            .iter()
            .chain(&self.ends[1])
            .fold(a.abs().max_element(), |m, p| m.max(p.abs().max_element()));
        let tol = 1e-9 * n.length() * scale;
        // Lowest height over the trimmed segments on the side where both boxes' lows are taken:
        // the height is affine along a segment, so its minimum is at s = trim or s = 1 − trim.
        let clear = |la: f64, lb: f64| {
            ((1.0 - trim) * la + trim * lb).min(trim * la + (1.0 - trim) * lb) > tol
        };
        clear(ha.0, hb.0) || clear(-ha.1, -hb.1)
    }

    /// Cut the shaft by the plane of one of the link's end faces (DESIGN.md §5: this is what
    /// lets the other faces of the end's own object drop out — a convex box's other faces all lie
    /// behind each face's plane).
    ///
    /// The end face lies in the plane n·(x − p) = 0 within `flatness` (the largest distance of
    /// its corners from that plane; the face must not move while the shaft is used). When the
    /// other end's box lies entirely on one side, at least h away, a shadow segment from a point
    /// of the face to a point of the other end, trimmed by the relative amount `trim` at both
    /// ends ([`SceneVisibility::trim`]), stays on that side at least trim·h − flatness away from
    /// the plane, so nothing closer to it than half that can block it: the half-space at that
    /// distance is added. Nothing is added when the margin is below the rounding tolerance.
    pub fn cut_by_end_plane(
        &mut self,
        normal: DVec3,
        point: DVec3,
        flatness: f64,
        other: (DVec3, DVec3),
        trim: f64,
    ) {
        let len = normal.length();
        if len <= 0.0 || len.is_nan() {
            return;
        }
        let n = normal / len;
        let c = n.dot(point);
        let near = |m: DVec3| {
            DVec3::new(
                if m.x >= 0.0 { other.0.x } else { other.1.x },
                if m.y >= 0.0 { other.0.y } else { other.1.y },
                if m.z >= 0.0 { other.0.z } else { other.1.z },
            )
        };
        // Lowest height of the other box above the plane, and lowest depth below it.
        let above = n.dot(near(n)) - c;
        let below = c - n.dot(near(-n));
        let (side, h) = if above > 0.0 {
            (n, above)
        } else if below > 0.0 {
            (-n, below)
        } else {
            return;
        };
        let margin = 0.5 * trim * h - flatness;
        if margin <= self.tol {
            return;
        }
        // Inside: side·x ≥ side·p + margin, i.e. (−side)·x ≤ −side·p − margin.
        self.planes.push((-side, -side.dot(point) - margin));
    }

    /// True when the box [lo, hi] certainly lies outside the shaft (entirely beyond one plane).
    #[must_use]
    pub fn misses_box(&self, lo: DVec3, hi: DVec3) -> bool {
        self.planes.iter().any(|(n, d)| {
            let near = DVec3::new(
                if n.x >= 0.0 { lo.x } else { hi.x },
                if n.y >= 0.0 { lo.y } else { hi.y },
                if n.z >= 0.0 { lo.z } else { hi.z },
            );
            n.dot(near) > *d
        })
    }

    /// True when the convex hull of `points` certainly lies outside the shaft (all beyond one
    /// plane).
    #[must_use]
    pub fn misses_points(&self, points: &[DVec3]) -> bool {
        self.planes
            .iter()
            .any(|(n, d)| points.iter().all(|p| n.dot(*p) > *d))
    }

    /// The same shaft in the frame y of an object placed by x = world_from_object(y): each
    /// half-space n·x ≤ d becomes (Mᵀn)·y ≤ d − n·c for x = M y + c (exact up to rounding, which
    /// the tolerance covers).
    #[must_use]
    pub fn in_object_space(&self, world_from_object: &DAffine3) -> Shaft {
        let object_from_world = world_from_object.inverse();
        let mt = world_from_object.matrix3.transpose();
        let c = world_from_object.translation;
        Shaft {
            planes: self
                .planes
                .iter()
                .map(|(n, d)| (mt * *n, d - n.dot(c)))
                .collect(),
            tol: self.tol,
            ends: self
                .ends
                .map(|e| e.map(|p| object_from_world.transform_point3(p))),
        }
    }
}
