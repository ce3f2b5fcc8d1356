//! SHELF: a furnished living room (about 7 000 polygons at the default detail) lit by four
//! ceiling area lights, in which a bookshelf full of books tips over and falls onto the floor.

use super::shapes::{about, mul, rot_x, rot_z, MeshBuilder, Sides};
use crate::scene::{translation, Matrix4, Scene, IDENTITY};
use std::f64::consts::PI;

/// Default detail of [`shelf`].
pub const SHELF_DETAIL: usize = 4;
/// Default frame count of [`shelf`] (25 fps).
pub const SHELF_FRAMES: usize = 100;
/// Frames per second of SHELF.
pub const SHELF_FPS: f64 = 25.0;
/// Time (s) at which the falling bookshelf reaches the floor: frame 60 at 25 fps.
pub const SHELF_FALL_TIME: f64 = 2.4;

/// Emitted radiance of the area lights (W·sr⁻¹·m⁻²): the floor under a light gets about the
/// radiance SPOTS' floor gets under a spot.
const LIGHT_RADIANCE: f64 = 40.0;
/// Room size (x, y, z) in metres.
const ROOM: [f64; 3] = [6.0, 5.0, 2.8];
/// Bookshelf: x range, depth, height, panel thickness, gap to the back wall (y = ROOM[1]).
const SHELF_X: [f64; 2] = [0.5, 1.7];
const SHELF_DEPTH: f64 = 0.35;
const SHELF_HEIGHT: f64 = 2.0;
const BOARD: f64 = 0.025;
const WALL_GAP: f64 = 0.02;

/// Target cell edge (m) of the room's walls at a given detail; furniture is cut finer.
fn room_edge(detail: usize) -> f64 {
    0.41 / (detail.max(1) as f64).sqrt()
}

/// A tiny deterministic generator (splitmix64) for the books' sizes and colours.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// Tip angle of the bookshelf at time t (s): θ(t) = (π/2)·(t/T)² until it lies flat at
/// t = T = [`SHELF_FALL_TIME`], then π/2 — a constant angular acceleration from standing
/// upright, the same speed whatever the clip length.
#[must_use]
pub fn shelf_angle(t: f64) -> f64 {
    let s = (t / SHELF_FALL_TIME).clamp(0.0, 1.0);
    0.5 * PI * s * s
}

/// world_from_object of the bookshelf at time t: a rotation by [`shelf_angle`] about its bottom
/// front edge (the line y = front, z = 0), tipping the top forward (towards −y).
#[must_use]
pub fn shelf_transform(t: f64) -> Matrix4 {
    let front = ROOM[1] - WALL_GAP - SHELF_DEPTH;
    about([0.0, front, 0.0], &rot_x(shelf_angle(t)))
}

/// The bookshelf with its books, in world coordinates at rest (standing against the back wall),
/// and the number of books.
fn bookshelf(e: f64) -> (MeshBuilder, usize) {
    let wood = [0.55, 0.38, 0.22];
    let mut b = MeshBuilder::new();
    let (x0, x1) = (SHELF_X[0], SHELF_X[1]);
    let back = ROOM[1] - WALL_GAP;
    let front = back - SHELF_DEPTH;
    let m = IDENTITY;
    // Side panels, full height and depth.
    for xs in [x0, x1 - BOARD] {
        b.cuboid(
            &m,
            [xs, front, 0.0],
            [xs + BOARD, back, SHELF_HEIGHT],
            e,
            Sides::ALL,
            false,
            wood,
        );
    }
    // Back panel between the sides (its ends are hidden against them).
    let (ix0, ix1) = (x0 + BOARD, x1 - BOARD);
    b.cuboid(
        &m,
        [ix0, back - BOARD, 0.0],
        [ix1, back, SHELF_HEIGHT],
        e,
        Sides([false, false, true, true, true, true]),
        false,
        wood,
    );
    // Six boards (bottom, four shelves, top) between the sides and in front of the back panel.
    let levels = 6;
    let board_z = |k: usize| k as f64 * (SHELF_HEIGHT - BOARD) / (levels - 1) as f64;
    for k in 0..levels {
        let z = board_z(k);
        b.cuboid(
            &m,
            [ix0, front, z],
            [ix1, back - BOARD, z + BOARD],
            e,
            Sides([false, false, true, false, true, true]),
            false,
            wood,
        );
    }
    // Books on the five lower boards: rows of upright books of varied sizes, with gaps.
    let colours = [
        [0.62, 0.12, 0.10],
        [0.12, 0.25, 0.55],
        [0.15, 0.45, 0.2],
        [0.7, 0.62, 0.35],
        [0.3, 0.3, 0.32],
        [0.72, 0.7, 0.65],
        [0.5, 0.2, 0.45],
    ];
    let mut rng = Rng(7);
    let mut books = 0;
    for k in 0..levels - 1 {
        let floor = board_z(k) + BOARD;
        let room = board_z(k + 1) - floor;
        let mut x = ix0 + 0.01;
        // Each row ends somewhere between 60 % and 95 % of the width.
        let end = ix0 + (ix1 - ix0) * rng.range(0.6, 0.95);
        while x < end {
            let w = rng.range(0.035, 0.07);
            let h = rng.range(0.6, 0.88) * room;
            let d = rng.range(0.17, 0.25);
            let rho = colours[(rng.next() * colours.len() as f64) as usize % colours.len()];
            let y1 = back - BOARD - 0.005;
            // Bottom faces rest on the board and are never seen.
            b.cuboid(
                &m,
                [x, y1 - d, floor],
                [x + w, y1, floor + h],
                e,
                Sides::NO_BOTTOM,
                false,
                rho,
            );
            x += w + rng.range(0.002, 0.012);
            books += 1;
        }
    }
    (b, books)
}

/// A table: top [x0, x1] × [y0, y1] at height `h` (thickness `t`) on four square legs.
fn table(b: &mut MeshBuilder, lo: [f64; 2], hi: [f64; 2], h: f64, t: f64, e: f64, rho: [f64; 3]) {
    let m = IDENTITY;
    b.cuboid(
        &m,
        [lo[0], lo[1], h - t],
        [hi[0], hi[1], h],
        e,
        Sides::ALL,
        false,
        rho,
    );
    let l = 0.06;
    for (x, y) in [
        (lo[0] + 0.04, lo[1] + 0.04),
        (hi[0] - 0.04 - l, lo[1] + 0.04),
        (lo[0] + 0.04, hi[1] - 0.04 - l),
        (hi[0] - 0.04 - l, hi[1] - 0.04 - l),
    ] {
        b.cuboid(
            &m,
            [x, y, 0.0],
            [x + l, y + l, h - t],
            e,
            Sides([true, true, true, true, false, false]),
            false,
            rho,
        );
    }
}

/// A chair at (x, y) whose back is on the side `facing` points away from (facing = +1: the seat
/// faces +y, back at −y; −1: faces −y).
fn chair(b: &mut MeshBuilder, x: f64, y: f64, facing: f64, e: f64, rho: [f64; 3]) {
    let s = 0.44;
    let m = mul(
        &translation(x, y, 0.0),
        &rot_z(if facing > 0.0 { 0.0 } else { PI }),
    );
    // Seat, local coordinates centred on (0, 0).
    b.cuboid(
        &m,
        [-s / 2.0, -s / 2.0, 0.42],
        [s / 2.0, s / 2.0, 0.46],
        e,
        Sides::ALL,
        false,
        rho,
    );
    let l = 0.045;
    for (lx, ly) in [
        (-s / 2.0, -s / 2.0),
        (s / 2.0 - l, -s / 2.0),
        (-s / 2.0, s / 2.0 - l),
        (s / 2.0 - l, s / 2.0 - l),
    ] {
        b.cuboid(
            &m,
            [lx, ly, 0.0],
            [lx + l, ly + l, 0.42],
            e,
            Sides([true, true, true, true, false, false]),
            false,
            rho,
        );
    }
    // Back rest on the −y side.
    b.cuboid(
        &m,
        [-s / 2.0, -s / 2.0, 0.46],
        [s / 2.0, -s / 2.0 + 0.04, 0.92],
        e,
        Sides([true, true, true, true, false, true]),
        false,
        rho,
    );
}

/// A sofa against the front wall (y = 0) spanning [x0, x1].
fn sofa(b: &mut MeshBuilder, x0: f64, x1: f64, e: f64) {
    let fabric = [0.2, 0.42, 0.45];
    let cushion = [0.28, 0.5, 0.52];
    let m = IDENTITY;
    let (d, arm) = (0.9, 0.18);
    // Base, back, arms.
    b.cuboid(
        &m,
        [x0 + arm, 0.05, 0.0],
        [x1 - arm, d, 0.38],
        e,
        Sides([false, false, true, true, false, true]),
        false,
        fabric,
    );
    b.cuboid(
        &m,
        [x0 + arm, 0.05, 0.38],
        [x1 - arm, 0.25, 0.85],
        e,
        Sides([true, true, false, true, false, true]),
        false,
        fabric,
    );
    for (a0, a1) in [(x0, x0 + arm), (x1 - arm, x1)] {
        b.cuboid(
            &m,
            [a0, 0.05, 0.0],
            [a1, d, 0.62],
            e,
            Sides::NO_BOTTOM,
            false,
            fabric,
        );
    }
    // Three seat cushions.
    let n = 3;
    let w = (x1 - x0 - 2.0 * arm) / n as f64;
    for i in 0..n {
        let cx = x0 + arm + i as f64 * w;
        b.cuboid(
            &m,
            [cx + 0.01, 0.26, 0.38],
            [cx + w - 0.01, d - 0.02, 0.5],
            e,
            Sides::NO_BOTTOM,
            false,
            cushion,
        );
    }
}

/// SHELF with a chosen mesh `detail` and clip length: the default [`shelf`] is detail 4 and 100
/// frames.
///
/// A 6 × 5 × 2.8 m living room — floor, four walls, ceiling, a dining table with four chairs, a
/// sofa with cushions, a coffee table on a rug, a sideboard — lit by four one-sided 0.6 m square
/// area lights 2 cm below the ceiling, facing down. A 1.2 × 0.35 × 2 m bookshelf with 74 books
/// stands against the back wall (y = 5 m); it tips forward about its bottom front edge with
/// θ(t) = (π/2)(t/2.4 s)², lies on the floor from t = 2.4 s (frame 60) on, and rests there for the
/// rest of the clip. Books and shelf are one object (one rigid motion); everything else is static.
/// 25 fps; `frames` only changes how long the rest lasts.
///
/// Every surface is cut into near-square quads (aspect ≤ 4) whose edge shrinks like 1/√detail,
/// so the polygon count roughly doubles with `detail` (the test `shelf_counts` prints them):
/// detail 1 / 2 / 4 / 8 → 2 476 / 3 992 / 7 041 / 12 867 polygons (×1.76 and ×1.83 from 2 to 4
/// to 8; below detail 2 the minimum cells of thin edges — boards, legs, books — dominate).
#[must_use]
pub fn shelf_with(detail: usize, frames: usize) -> Scene {
    let frames = frames.max(1);
    let mut s = Scene::new(1, frames, SHELF_FPS);
    let e = room_edge(detail);
    let ef = 0.6 * e;
    let [w, d, h] = ROOM;

    // The room: floor, ceiling and walls, seen from inside.
    // (name, origin, u, v, reflectance), facing u × v (into the room).
    let walls = [
        (
            "floor",
            [0.0, 0.0, 0.0],
            [w, 0.0, 0.0],
            [0.0, d, 0.0],
            [0.45, 0.32, 0.2],
        ),
        (
            "ceiling",
            [0.0, 0.0, h],
            [0.0, d, 0.0],
            [w, 0.0, 0.0],
            [0.78, 0.78, 0.76],
        ),
        (
            "wall_front",
            [0.0, 0.0, 0.0],
            [0.0, 0.0, h],
            [w, 0.0, 0.0],
            [0.7, 0.66, 0.56],
        ),
        (
            "wall_back",
            [0.0, d, 0.0],
            [w, 0.0, 0.0],
            [0.0, 0.0, h],
            [0.35, 0.45, 0.62],
        ),
        (
            "wall_left",
            [0.0, 0.0, 0.0],
            [0.0, d, 0.0],
            [0.0, 0.0, h],
            [0.7, 0.66, 0.56],
        ),
        (
            "wall_right",
            [w, 0.0, 0.0],
            [0.0, 0.0, h],
            [0.0, d, 0.0],
            [0.7, 0.66, 0.56],
        ),
    ];
    for (name, o, u, v, rho) in walls {
        let mut b = MeshBuilder::new();
        b.panel(&IDENTITY, o, u, v, e, rho);
        s.objects
            .push(b.into_object(name, [0.0; 3], vec![IDENTITY]));
    }

    // Four area lights just below the ceiling, facing down (one-sided).
    let (ls, lz) = (0.6, h - 0.02);
    for (i, (cx, cy)) in [(1.5, 1.25), (4.5, 1.25), (1.5, 3.75), (4.5, 3.75)]
        .into_iter()
        .enumerate()
    {
        let mut b = MeshBuilder::new();
        b.grid(
            &IDENTITY,
            [cx - ls / 2.0, cy - ls / 2.0, lz],
            [0.0, ls, 0.0],
            [ls, 0.0, 0.0],
            (1, 1),
            [0.0; 3],
        );
        s.objects
            .push(b.into_object(format!("light_{i}"), [LIGHT_RADIANCE; 3], vec![IDENTITY]));
    }

    // Static furniture.
    let oak = [0.5, 0.34, 0.2];
    let mut b = MeshBuilder::new();
    table(&mut b, [3.6, 3.0], [5.0, 3.8], 0.75, 0.04, ef, oak);
    s.objects
        .push(b.into_object("dining_table", [0.0; 3], vec![IDENTITY]));
    for (i, (x, y, f)) in [
        (3.95, 2.75, 1.0),
        (4.65, 2.75, 1.0),
        (3.95, 4.05, -1.0),
        (4.65, 4.05, -1.0),
    ]
    .into_iter()
    .enumerate()
    {
        let mut b = MeshBuilder::new();
        chair(&mut b, x, y, f, ef, [0.42, 0.3, 0.2]);
        s.objects
            .push(b.into_object(format!("chair_{i}"), [0.0; 3], vec![IDENTITY]));
    }
    let mut b = MeshBuilder::new();
    sofa(&mut b, 1.6, 3.8, ef);
    s.objects
        .push(b.into_object("sofa", [0.0; 3], vec![IDENTITY]));
    // Rug (a thin sheet just above the floor) with the coffee table on it.
    let mut b = MeshBuilder::new();
    b.panel(
        &IDENTITY,
        [1.5, 1.1, 0.005],
        [2.4, 0.0, 0.0],
        [0.0, 1.3, 0.0],
        ef,
        [0.65, 0.25, 0.2],
    );
    s.objects
        .push(b.into_object("rug", [0.0; 3], vec![IDENTITY]));
    let mut b = MeshBuilder::new();
    table(
        &mut b,
        [2.2, 1.45],
        [3.2, 1.95],
        0.42,
        0.04,
        ef,
        [0.25, 0.2, 0.18],
    );
    // Lift the coffee table's legs onto the rug.
    s.objects
        .push(b.into_object("coffee_table", [0.0; 3], vec![translation(0.0, 0.0, 0.005)]));
    // A sideboard against the right wall.
    let mut b = MeshBuilder::new();
    b.cuboid(
        &IDENTITY,
        [w - 0.47, 0.9, 0.0],
        [w - 0.02, 2.5, 0.8],
        ef,
        Sides::NO_BOTTOM,
        false,
        [0.72, 0.72, 0.7],
    );
    s.objects
        .push(b.into_object("sideboard", [0.0; 3], vec![IDENTITY]));

    // The falling bookshelf.
    let track: Vec<Matrix4> = (0..frames)
        .map(|f| shelf_transform(f as f64 / SHELF_FPS))
        .collect();
    s.objects
        .push(bookshelf(ef).0.into_object("bookshelf", [0.0; 3], track));
    s
}

/// SHELF: the paper's falling-bookshelf scene at its scale — about 7 000 polygons, four area
/// lights, 100 frames at 25 fps; see [`shelf_with`].
#[must_use]
pub fn shelf() -> Scene {
    shelf_with(SHELF_DETAIL, SHELF_FRAMES)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::apply;
    use crate::scenes::shapes::{worst_aspect, MAX_ASPECT};

    fn object<'a>(s: &'a Scene, name: &str) -> &'a crate::scene::Object {
        s.objects
            .iter()
            .find(|o| o.name == name)
            .expect("object present")
    }

    /// World bounding box of an object at frame f.
    fn world_box(o: &crate::scene::Object, f: usize) -> ([f64; 3], [f64; 3]) {
        let m = &o.world_from_object[f.min(o.world_from_object.len() - 1)];
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in &o.mesh.positions {
            let w = apply(m, *p);
            for a in 0..3 {
                lo[a] = lo[a].min(w[a]);
                hi[a] = hi[a].max(w[a]);
            }
        }
        (lo, hi)
    }

    #[test]
    fn shelf_counts() {
        let counts: Vec<(usize, usize)> = [1, 2, 4, 8]
            .iter()
            .map(|&d| (d, shelf_with(d, 1).face_count()))
            .collect();
        for (d, n) in &counts {
            let books = shelf_with(*d, 1);
            println!(
                "SHELF detail {d}: {n} polygons (bookshelf {})",
                object(&books, "bookshelf").mesh.face_sizes.len()
            );
        }
        let books = bookshelf(0.1).1;
        println!("{books} books");
        assert!((60..=150).contains(&books));
        let n = shelf().face_count();
        assert!((6500..=7500).contains(&n), "SHELF has {n} polygons");
        for w in counts[1..].windows(2) {
            let r = w[1].1 as f64 / w[0].1 as f64;
            assert!(
                (1.7..=2.3).contains(&r),
                "detail {} → {}: ×{r:.2} polygons",
                w[0].0,
                w[1].0
            );
        }
    }

    #[test]
    fn shelf_is_valid_with_four_area_lights() {
        let s = shelf();
        assert_eq!(s.frames.count, 100);
        assert_eq!(s.frames.fps, 25.0);
        assert_eq!(shelf_with(SHELF_DETAIL, 37).frames.count, 37);
        let report = s.validate().expect("SHELF validates");
        assert!(report.skipped_faces.is_empty());
        let lights: Vec<_> = s
            .objects
            .iter()
            .filter(|o| o.emission.iter().any(|e| e.iter().any(|v| *v > 0.0)))
            .collect();
        assert_eq!(lights.len(), 4, "four emissive objects");
        for l in lights {
            assert!(!l.two_sided && l.world_from_object.len() == 1);
            assert!(l.emission.iter().all(|e| e.iter().all(|v| *v > 0.0)));
            // Facing down, within 5 cm below the ceiling.
            let p = &l.mesh.positions;
            let a = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
            let b = [p[3][0] - p[0][0], p[3][1] - p[0][1], p[3][2] - p[0][2]];
            assert!(a[0] * b[1] - a[1] * b[0] < 0.0, "{} faces down", l.name);
            assert!(p.iter().all(|q| q[2] < ROOM[2] && q[2] > ROOM[2] - 0.05));
        }
        // Only the bookshelf moves; every surface is cut into reasonable cells.
        for o in &s.objects {
            assert_eq!(o.world_from_object.len() > 1, o.name == "bookshelf");
            let a = worst_aspect(&o.mesh);
            assert!(a <= MAX_ASPECT + 1e-9, "{}: aspect {a}", o.name);
        }
    }

    #[test]
    fn the_bookshelf_falls_onto_the_floor_and_rests_there() {
        let s = shelf_with(SHELF_DETAIL, 130);
        let o = object(&s, "bookshelf");
        let fall = (SHELF_FALL_TIME * SHELF_FPS).round() as usize;
        assert_eq!(fall, 60);
        for f in 0..s.frames.count {
            let (lo, hi) = world_box(o, f);
            assert!(lo[2] >= -1e-9, "frame {f}: below the floor ({})", lo[2]);
            assert!(lo[1] >= 0.0 && hi[1] <= ROOM[1] && hi[2] <= ROOM[2]);
            if f < fall {
                assert!(hi[2] > SHELF_DEPTH + 0.01, "frame {f}: down too early");
            } else {
                // Lying flat: its depth is now its height, its bottom on the floor.
                assert!(lo[2].abs() < 1e-9, "frame {f}: min height {}", lo[2]);
                assert!(
                    (hi[2] - SHELF_DEPTH).abs() < 1e-9,
                    "frame {f}: top {}",
                    hi[2]
                );
            }
        }
        // Standing upright at the start.
        let (lo, hi) = world_box(o, 0);
        assert!(lo[2].abs() < 1e-12 && (hi[2] - SHELF_HEIGHT).abs() < 1e-12);
        // Where it lands, nothing else stands.
        let (flo, fhi) = world_box(o, fall);
        for other in s.objects.iter().filter(|x| x.world_from_object.len() == 1) {
            let (lo, hi) = world_box(other, 0);
            let overlap = (0..3).all(|a| lo[a] < fhi[a] - 1e-9 && flo[a] < hi[a] - 1e-9);
            assert!(!overlap, "the shelf lands on {}", other.name);
        }
    }

    #[test]
    fn a_longer_clip_has_the_same_fall() {
        let (a, b) = (shelf_with(1, 100), shelf_with(1, 250));
        let (ta, tb) = (
            &object(&a, "bookshelf").world_from_object,
            &object(&b, "bookshelf").world_from_object,
        );
        assert_eq!(tb.len(), 250);
        assert_eq!(&tb[..100], &ta[..]);
        assert!(tb[100..].iter().all(|m| m == &ta[99]));
    }
}
