//! ROBOTS: the SPOTS room and its four sweeping spotlights with about 30 000 polygons of
//! articulated walking robots and static clutter. Over 600 lines because of its tests (200
//! lines: counts, validity, SPOTS's room and lights, the walk clear of the room and clutter).

use super::shapes::{about, mul, rot_x, rot_z, MeshBuilder, Sides};
use crate::scene::{translation, Matrix4, Scene, IDENTITY};
use std::f64::consts::PI;

/// Default detail of [`robots`].
pub const ROBOTS_DETAIL: usize = 4;
/// Default frame count of [`robots`] (25 fps, as SPOTS).
pub const ROBOTS_FRAMES: usize = 600;
/// Frames per second of ROBOTS.
pub const ROBOTS_FPS: f64 = 25.0;
/// Period (s) of one full turn of the spotlights: SPOTS' 600 frames at 25 fps.
pub const SPOT_PERIOD: f64 = 24.0;

/// Room size (x, y, z), as SPOTS.
const ROOM: [f64; 3] = [8.0, 8.0, 3.0];
/// Corners (x, y) of SPOTS' four 1 m boxes.
const BOXES: [(f64, f64); 4] = [(2.0, 2.0), (5.0, 2.0), (2.0, 5.0), (5.0, 5.0)];

/// Walking loop around the room: a rounded square about (4, 4), its sides 1 m from the walls.
const LOOP_HALF: f64 = 3.0;
const LOOP_CORNER: f64 = 0.25;
/// Walking speed on the loop (m/s) and of the robot circling the middle.
const LOOP_SPEED: f64 = 0.45;
const CIRCLE_RADIUS: f64 = 0.55;
const CIRCLE_SPEED: f64 = 0.3;
/// Gait: one stride (left and right step) per this many seconds; swing amplitudes (radians).
const STRIDE: f64 = 1.2;
const LEG_SWING: f64 = 0.35;
const ARM_SWING: f64 = 0.3;

/// Hip and shoulder joint positions (robot-local; forward is +y, up is +z, root on the floor).
const HIP: [f64; 3] = [0.11, 0.0, 0.86];
const SHOULDER: [f64; 3] = [0.29, 0.0, 1.34];
const NECK: [f64; 3] = [0.0, 0.0, 1.44];

/// Target cell edges (m) of the walls, the clutter and the robots at a given detail.
fn edges(detail: usize) -> (f64, f64, f64) {
    let k = (detail.max(1) as f64).sqrt();
    (0.38 / k, 0.19 / k, 0.054 / k)
}

/// Length of the walking loop.
fn loop_length() -> f64 {
    4.0 * (2.0 * (LOOP_HALF - LOOP_CORNER) + 0.5 * PI * LOOP_CORNER)
}

/// Point and unit tangent on the walking loop at arc length s (counter-clockwise).
fn loop_point(s: f64) -> ([f64; 2], [f64; 2]) {
    let side = 2.0 * (LOOP_HALF - LOOP_CORNER);
    let quarter = side + 0.5 * PI * LOOP_CORNER;
    let s = s.rem_euclid(4.0 * quarter);
    let k = (s / quarter).floor().min(3.0);
    let u = s - k * quarter;
    let (c, r) = (ROOM[0] / 2.0, LOOP_CORNER);
    // The bottom side (y = c − half, heading +x) and its corner, relative to the centre.
    let (p, t) = if u < side {
        ([-LOOP_HALF + r + u, -LOOP_HALF], [1.0, 0.0])
    } else {
        let phi = -0.5 * PI + (u - side) / r;
        let o = LOOP_HALF - r;
        (
            [o + r * phi.cos(), -o + r * phi.sin()],
            [-phi.sin(), phi.cos()],
        )
    };
    let (sa, ca) = (k * 0.5 * PI).sin_cos();
    let rot = |v: [f64; 2]| [ca * v[0] - sa * v[1], sa * v[0] + ca * v[1]];
    let (p, t) = (rot(p), rot(t));
    ([c + p[0], c + p[1]], t)
}

/// world_from_root of a robot standing at p, walking along the unit direction t, lifted by bob.
fn root(p: [f64; 2], t: [f64; 2], bob: f64) -> Matrix4 {
    // Robot-local forward is +y: rot_z(ψ)·(0, 1) = (−sin ψ, cos ψ) = t.
    let psi = (-t[0]).atan2(t[1]);
    mul(&translation(p[0], p[1], bob), &rot_z(psi))
}

/// The six parts of a robot in robot-local rest-pose coordinates: torso (with pelvis, backpack,
/// shoulders, neck), head (with eyes and antenna), left and right arm, left and right leg.
fn robot_parts(e: f64, body: [f64; 3]) -> [(&'static str, MeshBuilder); 6] {
    let m = IDENTITY;
    let dark = [0.22, 0.22, 0.25];
    let light = [0.75, 0.75, 0.72];
    let mut torso = MeshBuilder::new();
    torso.cuboid(
        &m,
        [-0.22, -0.13, 0.9],
        [0.22, 0.13, 1.42],
        e,
        Sides::ALL,
        false,
        body,
    );
    torso.cuboid(
        &m,
        [-0.18, -0.11, 0.8],
        [0.18, 0.11, 0.9],
        e,
        Sides([true, true, true, true, true, false]),
        false,
        dark,
    );
    torso.cuboid(
        &m,
        [-0.12, 0.13, 1.08],
        [0.12, 0.15, 1.3],
        e,
        Sides([true, true, false, true, true, true]),
        false,
        light,
    );
    torso.cuboid(
        &m,
        [-0.15, -0.22, 0.98],
        [0.15, -0.13, 1.36],
        e,
        Sides([true, true, true, false, true, true]),
        false,
        dark,
    );
    for sx in [-1.0, 1.0] {
        torso.sphere(&m, [sx * SHOULDER[0], 0.0, SHOULDER[2]], 0.075, e, dark);
    }
    torso.cylinder(
        &translation(0.0, 0.0, 1.42),
        0.05,
        0.06,
        e,
        (false, false),
        dark,
    );

    let mut head = MeshBuilder::new();
    head.sphere(&m, [0.0, 0.0, 1.6], 0.16, e, light);
    for sx in [-1.0, 1.0] {
        head.sphere(&m, [sx * 0.06, 0.135, 1.63], 0.035, e, [0.1, 0.1, 0.12]);
    }
    head.cylinder(
        &translation(0.0, 0.0, 1.75),
        0.012,
        0.13,
        e,
        (false, false),
        dark,
    );
    head.sphere(&m, [0.0, 0.0, 1.9], 0.03, e, [0.8, 0.2, 0.15]);

    let arm = |sx: f64| {
        let mut a = MeshBuilder::new();
        let x = sx * SHOULDER[0];
        a.cylinder(
            &translation(x, 0.0, 0.82),
            0.05,
            0.52,
            e,
            (false, false),
            body,
        );
        a.sphere(&m, [x, 0.0, 0.78], 0.065, e, dark);
        a
    };
    let leg = |sx: f64| {
        let mut l = MeshBuilder::new();
        let x = sx * HIP[0];
        l.cylinder(
            &translation(x, 0.0, 0.1),
            0.075,
            HIP[2] - 0.1,
            e,
            (false, false),
            body,
        );
        l.cuboid(
            &m,
            [x - 0.07, -0.08, 0.02],
            [x + 0.07, 0.15, 0.1],
            e,
            Sides::ALL,
            false,
            dark,
        );
        l
    };
    [
        ("torso", torso),
        ("head", head),
        ("arm_l", arm(-1.0)),
        ("arm_r", arm(1.0)),
        ("leg_l", leg(-1.0)),
        ("leg_r", leg(1.0)),
    ]
}

/// world_from_part of the six parts (order of [`robot_parts`]) of a robot whose root is at
/// `w` at time t, with its own gait phase: parent × child, composed in f64.
fn part_transforms(w: &Matrix4, t: f64, phase: f64) -> [Matrix4; 6] {
    let g = 2.0 * PI * t / STRIDE + phase;
    let swing = g.sin();
    let head_yaw = 0.5 * (2.0 * PI * t / 5.0 + 3.0 * phase).sin();
    let at = |j: [f64; 3], r: Matrix4| mul(w, &about(j, &r));
    [
        *w,
        at(NECK, rot_z(head_yaw)),
        at([-SHOULDER[0], 0.0, SHOULDER[2]], rot_x(-ARM_SWING * swing)),
        at(SHOULDER, rot_x(ARM_SWING * swing)),
        at([-HIP[0], 0.0, HIP[2]], rot_x(LEG_SWING * swing)),
        at(HIP, rot_x(-LEG_SWING * swing)),
    ]
}

/// The robots' roots at time t: three walking the loop a third of a lap apart, one circling the
/// middle of the room. Returns (world_from_root, gait phase) per robot.
fn robot_roots(t: f64) -> [(Matrix4, f64); 4] {
    let g = 2.0 * PI * t / STRIDE;
    // The body rises a little twice per stride (at each step), never sinks below standing.
    let bob = |phase: f64| 0.012 * (1.0 - (2.0 * (g + phase)).cos());
    let on_loop = |k: usize| {
        let (p, d) = loop_point(LOOP_SPEED * t + k as f64 * loop_length() / 3.0);
        let phase = 1.3 * k as f64;
        (root(p, d, bob(phase)), phase)
    };
    let a = CIRCLE_SPEED / CIRCLE_RADIUS * t;
    let c = ROOM[0] / 2.0;
    let middle = (
        root(
            [c + CIRCLE_RADIUS * a.cos(), c + CIRCLE_RADIUS * a.sin()],
            [-a.sin(), a.cos()],
            bob(0.4),
        ),
        0.4,
    );
    [on_loop(0), on_loop(1), on_loop(2), middle]
}

/// Number of robots in ROBOTS.
pub const ROBOT_COUNT: usize = 4;

/// ROBOTS with a chosen mesh `detail` and clip length: the default [`robots`] is detail 4 and
/// 600 frames.
///
/// The SPOTS room (8 × 8 × 3 m, red, blue, green and grey walls, the four 1 m boxes, the same
/// four spotlights sweeping one full turn every 24 s) with four articulated robots — torso, head,
/// two arms and two legs each, six objects with their own rigid motions (root × joint, f64) —
/// three walking a loop 1 m from the walls a third of a lap apart and one circling the middle,
/// swinging arms and legs and turning their heads; plus static clutter: a ball on each box, a
/// barrel in each corner, a crate against each wall. 25 fps; all motion is defined in seconds, so
/// `frames` only changes how long the robots keep walking (periodically) and the lights turn.
///
/// Surfaces are cut into near-square quads (aspect ≤ 4; spheres are subdivided cubes) whose edge
/// shrinks like 1/√detail, so the polygon count roughly doubles with `detail` (the test
/// `robots_counts` prints them): detail 1 / 2 / 4 / 8 → 7 990 / 15 428 / 29 528 / 58 884 polygons,
/// about two thirds of them in the robots.
#[must_use]
pub fn robots_with(detail: usize, frames: usize) -> Scene {
    let frames = frames.max(1);
    let mut s = Scene::new(1, frames, ROBOTS_FPS);
    let (ew, ec, er) = edges(detail);
    let [w, d, h] = ROOM;
    let grey = [0.5, 0.5, 0.5];
    // Walls as SPOTS (same names, corners and colours), cut into cells of about ew.
    // (name, origin, u, v, reflectance), facing u × v (into the room).
    let walls = [
        ("floor", [0.0, 0.0, 0.0], [w, 0.0, 0.0], [0.0, d, 0.0], grey),
        (
            "ceiling",
            [0.0, 0.0, h],
            [0.0, d, 0.0],
            [w, 0.0, 0.0],
            [0.6; 3],
        ),
        (
            "wall_red",
            [0.0, 0.0, 0.0],
            [0.0, d, 0.0],
            [0.0, 0.0, h],
            [0.7, 0.12, 0.1],
        ),
        (
            "wall_blue",
            [w, 0.0, 0.0],
            [0.0, 0.0, h],
            [0.0, d, 0.0],
            [0.1, 0.15, 0.7],
        ),
        (
            "wall_green",
            [0.0, d, 0.0],
            [w, 0.0, 0.0],
            [0.0, 0.0, h],
            [0.12, 0.6, 0.15],
        ),
        (
            "wall_grey",
            [0.0, 0.0, 0.0],
            [0.0, 0.0, h],
            [w, 0.0, 0.0],
            grey,
        ),
    ];
    for (name, o, u, v, rho) in walls {
        let mut b = MeshBuilder::new();
        b.panel(&IDENTITY, o, u, v, ew, rho);
        s.objects
            .push(b.into_object(name, [0.0; 3], vec![IDENTITY]));
    }
    // SPOTS' boxes, each with a ball on top.
    let balls = [
        [0.7, 0.6, 0.2],
        [0.25, 0.55, 0.6],
        [0.6, 0.3, 0.55],
        [0.75; 3],
    ];
    for (i, &(x, y)) in BOXES.iter().enumerate() {
        let mut b = MeshBuilder::new();
        b.cuboid(
            &IDENTITY,
            [0.0; 3],
            [1.0; 3],
            ec,
            Sides::NO_BOTTOM,
            false,
            [0.55; 3],
        );
        s.objects
            .push(b.into_object(format!("box_{i}"), [0.0; 3], vec![translation(x, y, 0.0)]));
        let mut b = MeshBuilder::new();
        b.sphere(&IDENTITY, [0.5, 0.5, 1.3], 0.3, ec, balls[i]);
        s.objects
            .push(b.into_object(format!("ball_{i}"), [0.0; 3], vec![translation(x, y, 0.0)]));
    }
    // A barrel in each corner and a crate in the middle of each wall.
    for (i, (x, y)) in [
        (0.35, 0.35),
        (w - 0.35, 0.35),
        (0.35, d - 0.35),
        (w - 0.35, d - 0.35),
    ]
    .into_iter()
    .enumerate()
    {
        let mut b = MeshBuilder::new();
        b.cylinder(&IDENTITY, 0.25, 0.9, ec, (false, true), [0.45, 0.3, 0.2]);
        s.objects.push(b.into_object(
            format!("barrel_{i}"),
            [0.0; 3],
            vec![translation(x, y, 0.0)],
        ));
    }
    for i in 0..4 {
        // Crate 0.8 × 0.3 × 0.5 m against the wall, rotated about the room centre by i·90°.
        let mut b = MeshBuilder::new();
        b.cuboid(
            &IDENTITY,
            [3.6, 0.02, 0.0],
            [4.4, 0.32, 0.5],
            ec,
            Sides::NO_BOTTOM,
            false,
            [0.6, 0.5, 0.3],
        );
        let m = about([w / 2.0, d / 2.0, 0.0], &rot_z(0.5 * PI * i as f64));
        s.objects
            .push(b.into_object(format!("crate_{i}"), [0.0; 3], vec![m]));
    }
    // The robots.
    let bodies = [
        [0.7, 0.2, 0.15],
        [0.75, 0.65, 0.2],
        [0.2, 0.55, 0.65],
        [0.7, 0.7, 0.7],
    ];
    let tracks: Vec<[(Matrix4, f64); ROBOT_COUNT]> = (0..frames)
        .map(|f| robot_roots(f as f64 / ROBOTS_FPS))
        .collect();
    for r in 0..ROBOT_COUNT {
        let parts = robot_parts(er, bodies[r]);
        let per_frame: Vec<[Matrix4; 6]> = (0..frames)
            .map(|f| {
                let (wm, phase) = tracks[f][r];
                part_transforms(&wm, f as f64 / ROBOTS_FPS, phase)
            })
            .collect();
        for (k, (name, b)) in parts.into_iter().enumerate() {
            let track = per_frame.iter().map(|p| p[k]).collect();
            s.objects
                .push(b.into_object(format!("robot_{r}_{name}"), [0.0; 3], track));
        }
    }
    // SPOTS' spotlights, turning at the same speed whatever the clip length.
    super::spots_lights(&mut s, frames, SPOT_PERIOD);
    s
}

/// ROBOTS: SPOTS at the paper's scale — about 30 000 polygons of walking robots and clutter,
/// 600 frames at 25 fps; see [`robots_with`].
#[must_use]
pub fn robots() -> Scene {
    robots_with(ROBOTS_DETAIL, ROBOTS_FRAMES)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{apply, Object};
    use crate::scenes::shapes::{worst_aspect, MAX_ASPECT};

    fn is_robot(o: &Object) -> bool {
        o.name.starts_with("robot_")
    }

    fn aabb(o: &Object, f: usize) -> ([f64; 3], [f64; 3]) {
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

    fn overlap(a: &([f64; 3], [f64; 3]), b: &([f64; 3], [f64; 3])) -> bool {
        (0..3).all(|k| a.0[k] < b.1[k] && b.0[k] < a.1[k])
    }

    #[test]
    fn robots_counts() {
        let counts: Vec<(usize, usize)> = [1, 2, 4, 8]
            .iter()
            .map(|&d| (d, robots_with(d, 1).face_count()))
            .collect();
        for (d, n) in &counts {
            let s = robots_with(*d, 1);
            let r: usize = s
                .objects
                .iter()
                .filter(|o| is_robot(o))
                .map(|o| o.mesh.face_sizes.len())
                .sum();
            println!("ROBOTS detail {d}: {n} polygons ({r} in robots)");
        }
        let n = robots().face_count();
        assert!((27_000..=33_000).contains(&n), "ROBOTS has {n} polygons");
        for w in counts.windows(2) {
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
    fn robots_is_valid_and_articulated() {
        let s = robots();
        assert_eq!(s.frames.count, 600);
        assert_eq!(s.frames.fps, 25.0);
        assert_eq!(robots_with(1, 40).frames.count, 40);
        let report = s.validate().expect("ROBOTS validates");
        assert!(report.skipped_faces.is_empty());
        let parts: Vec<&Object> = s.objects.iter().filter(|o| is_robot(o)).collect();
        assert_eq!(parts.len(), 6 * ROBOT_COUNT);
        for o in &s.objects {
            assert_eq!(o.world_from_object.len() == 600, is_robot(o), "{}", o.name);
            assert!(o.emission.iter().all(|e| *e == [0.0; 3]));
            let a = worst_aspect(&o.mesh);
            assert!(a <= MAX_ASPECT + 1e-9, "{}: aspect {a}", o.name);
            // Rigid motions: rotation and translation, no scale.
            for m in &o.world_from_object {
                let c = |j: usize| [m[0][j], m[1][j], m[2][j]];
                let det = c(0)[0] * (c(1)[1] * c(2)[2] - c(1)[2] * c(2)[1])
                    - c(1)[0] * (c(0)[1] * c(2)[2] - c(0)[2] * c(2)[1])
                    + c(2)[0] * (c(0)[1] * c(1)[2] - c(0)[2] * c(1)[1]);
                assert!((det - 1.0).abs() < 1e-9, "{}: det {det}", o.name);
            }
        }
        // The limbs move relative to the torso (not one rigid robot).
        let (t, l) = (&parts[0].world_from_object, &parts[4].world_from_object);
        let rel_differs = (1..600).any(|f| {
            let p = [0.0, 0.2, 0.3];
            let a = [apply(&t[f], p), apply(&l[f], p)];
            let b = [apply(&t[0], p), apply(&l[0], p)];
            let d = |x: [f64; 3], y: [f64; 3]| {
                ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt()
            };
            (d(a[0], a[1]) - d(b[0], b[1])).abs() > 0.05
        });
        assert!(rel_differs, "the legs swing");
    }

    #[test]
    fn same_room_and_spotlights_as_spots() {
        let (r, s) = (robots_with(1, 600), crate::scenes::spots(600));
        assert_eq!(r.lights.len(), s.lights.len());
        for (a, b) in r.lights.iter().zip(&s.lights) {
            assert_eq!(
                (a.kind, &a.position, &a.color, &a.intensity),
                (b.kind, &b.position, &b.color, &b.intensity)
            );
            assert_eq!(a.direction.len(), b.direction.len());
            for (x, y) in a.direction.iter().zip(&b.direction) {
                assert!((0..3).all(|k| (x[k] - y[k]).abs() < 1e-12));
            }
        }
        // Same walls (names, colours, extents) and boxes.
        for o in s.objects.iter() {
            let p = r
                .objects
                .iter()
                .find(|x| x.name == o.name)
                .expect("same names");
            assert_eq!(p.reflectance[0], o.reflectance[0], "{}", o.name);
            let (a, b) = (aabb(o, 0), aabb(p, 0));
            assert!(
                (0..3).all(|k| (a.0[k] - b.0[k]).abs() < 1e-12 && (a.1[k] - b.1[k]).abs() < 1e-12)
            );
        }
    }

    #[test]
    fn robots_stay_in_the_room_and_clear_of_everything() {
        let s = robots_with(2, ROBOTS_FRAMES);
        let statics: Vec<_> = s
            .objects
            .iter()
            .filter(|o| {
                !is_robot(o)
                    && !o.name.starts_with("wall")
                    && o.name != "floor"
                    && o.name != "ceiling"
            })
            .map(|o| (o.name.clone(), aabb(o, 0)))
            .collect();
        assert_eq!(statics.len(), 16);
        for f in 0..s.frames.count {
            let mut bodies = Vec::new();
            for r in 0..ROBOT_COUNT {
                let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
                for o in s
                    .objects
                    .iter()
                    .filter(|o| o.name.starts_with(&format!("robot_{r}_")))
                {
                    let b = aabb(o, f);
                    for a in 0..3 {
                        lo[a] = lo[a].min(b.0[a]);
                        hi[a] = hi[a].max(b.1[a]);
                    }
                    for (name, c) in &statics {
                        assert!(!overlap(&b, c), "frame {f}: {} touches {name}", o.name);
                    }
                }
                // Inside the room, on or above the floor, with a margin from the walls.
                assert!(
                    lo[2] >= 0.0,
                    "frame {f}: robot {r} below the floor ({})",
                    lo[2]
                );
                assert!(lo[0] > 0.3 && lo[1] > 0.3, "frame {f}: robot {r} at {lo:?}");
                assert!(hi[0] < ROOM[0] - 0.3 && hi[1] < ROOM[1] - 0.3 && hi[2] < ROOM[2]);
                bodies.push((lo, hi));
            }
            for i in 0..ROBOT_COUNT {
                for j in i + 1..ROBOT_COUNT {
                    assert!(
                        !overlap(&bodies[i], &bodies[j]),
                        "frame {f}: robots {i} and {j} meet"
                    );
                }
            }
        }
    }

    #[test]
    fn a_longer_clip_keeps_walking_at_the_same_speed() {
        let (a, b) = (robots_with(1, 100), robots_with(1, 900));
        for (x, y) in a.objects.iter().zip(&b.objects) {
            assert_eq!(x.name, y.name);
            let n = x.world_from_object.len();
            assert_eq!(&y.world_from_object[..n], &x.world_from_object[..]);
        }
        // The walkers keep going after 24 s: moved between frames 700 and 800.
        let torso = &b
            .objects
            .iter()
            .find(|o| o.name == "robot_0_torso")
            .expect("robot")
            .world_from_object;
        let d = (torso[800][0][3] - torso[700][0][3]).abs()
            + (torso[800][1][3] - torso[700][1][3]).abs();
        assert!(d > 1.0, "robot 0 moved {d} m in 4 s");
    }
}
