//! Camera paths (`world_from_cam` per frame) for the synthetic sequences.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use dkslam_geom::Se3;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::rng::SplitMix64;
use super::scene::Block;

/// World "down" (the world frame is y-down).
pub fn down() -> Vector3<f64> {
    Vector3::new(0.0, 1.0, 0.0)
}

/// `world_from_cam` of a camera at `position` looking along `forward`, with its y axis as close
/// to world-down as possible and an extra roll about the optical axis (radians).
pub fn look_along(position: Vector3<f64>, forward: Vector3<f64>, roll: f64) -> Se3 {
    let z = forward.normalize();
    let mut x = down().cross(&z);
    if x.norm() < 1e-9 {
        x = Vector3::x();
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Matrix3::from_columns(&[x, y, z]);
    let base = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let roll_q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
    Se3::new(base * roll_q, position)
}

/// A point on the rounded-rectangle road of `block` at arc length `s` (metres, wrapping), with
/// its unit tangent. The path starts at the origin heading +z and turns left (towards -x).
pub fn block_point(block: &Block, s: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (hx, hz, r) = (block.half_x, block.half_z, block.corner_radius);
    let (cx, cz) = block.centre;
    let straight_z = 2.0 * (hz - r);
    let straight_x = 2.0 * (hx - r);
    let arc = FRAC_PI_2 * r;
    let lap = 2.0 * (straight_x + straight_z) + 4.0 * arc;
    let mut s = s.rem_euclid(lap);
    // Start in the middle of the +x side, heading +z (counter-clockwise seen from above, with
    // the y-down frame: the block centre is on the left, at -x).
    let segments: [(f64, bool); 8] = [
        (straight_z / 2.0, false),
        (arc, true),
        (straight_x, false),
        (arc, true),
        (straight_z, false),
        (arc, true),
        (straight_x, false),
        (arc, true),
    ];
    // Walk the segments from the start pose.
    let mut pos = Vector3::new(cx + hx, 0.0, cz);
    let mut heading: f64 = 0.0; // angle of the tangent from +z towards -x
    let dir = |h: f64| Vector3::new(-h.sin(), 0.0, h.cos());
    for (len, is_arc) in segments
        .iter()
        .copied()
        .chain(std::iter::once((straight_z / 2.0, false)))
    {
        let step = s.min(len);
        if is_arc {
            // Turn left by step / r around the centre on the left of the tangent.
            let left = Vector3::new(-heading.cos(), 0.0, -heading.sin());
            let centre = pos + left * r;
            let dh = step / r;
            let nh = heading + dh;
            pos = centre - Vector3::new(-nh.cos(), 0.0, -nh.sin()) * r;
            heading = nh;
        } else {
            pos += dir(heading) * step;
        }
        s -= step;
        if s <= 0.0 {
            break;
        }
    }
    (pos, dir(heading))
}

/// Length of one lap of `block`, metres.
pub fn block_lap_length(block: &Block) -> f64 {
    let r = block.corner_radius;
    2.0 * (2.0 * (block.half_x - r) + 2.0 * (block.half_z - r)) + 4.0 * FRAC_PI_2 * r
}

/// The city drive: `frames` poses at `step_m` per frame around the block, with a small
/// look-ahead for the heading, a gentle vertical bounce and lateral wander (seeded).
pub fn city_drive(block: &Block, frames: usize, step_m: f64, seed: u64) -> Vec<Se3> {
    let mut rng = SplitMix64::new(seed ^ 0xD21E);
    let phase = rng.range(0.0, TAU);
    (0..frames)
        .map(|i| {
            let s = i as f64 * step_m;
            let (p, _) = block_point(block, s);
            let (ahead, _) = block_point(block, s + 3.0);
            let (left_dir, wander) = {
                let (_, t) = block_point(block, s);
                (
                    Vector3::new(t.z, 0.0, -t.x) * -1.0,
                    0.3 * (s * 0.05 + phase).sin(),
                )
            };
            let bounce = 0.02 * (s * 0.9 + phase).sin();
            let pos = p + left_dir * wander + Vector3::new(0.0, bounce, 0.0);
            let fwd = ahead + left_dir * (0.3 * ((s + 3.0) * 0.05 + phase).sin()) - pos;
            look_along(pos, fwd, 0.005 * (s * 0.3).sin())
        })
        .collect()
}

/// A 6-DoF handheld/drone orbit in a room: an ellipse around the centre with height and roll
/// variation, looking at a point that wanders around the room centre; one orbit takes
/// `period_frames` frames and returns to its start.
pub fn room_orbit(frames: usize, period_frames: usize, seed: u64) -> Vec<Se3> {
    let period = period_frames.max(1) as f64;
    let mut rng = SplitMix64::new(seed ^ 0x0B17);
    let p1 = rng.range(0.0, TAU);
    let p2 = rng.range(0.0, TAU);
    (0..frames)
        .map(|i| {
            let a = TAU * i as f64 / period;
            let pos = Vector3::new(
                2.0 * a.sin(),
                -0.2 + 0.25 * (2.0 * a + p1).sin(),
                -1.5 * a.cos(),
            );
            // Look outwards-forward: towards a target ahead of the motion, bending to the walls.
            let target = Vector3::new(
                3.2 * (a + 0.9).sin(),
                0.3 * (3.0 * a + p2).sin(),
                -2.5 * (a + 0.9).cos(),
            );
            look_along(pos, target - pos, 0.12 * (2.0 * a + p2).sin())
        })
        .collect()
}

/// A pure rotation: fixed position, a yaw sweep of `amplitude` radians left and right (one sweep
/// per `period_frames`) and a small pitch; `frames` poses.
pub fn pure_rotation(
    position: Vector3<f64>,
    forward: Vector3<f64>,
    frames: usize,
    period_frames: usize,
    amplitude: f64,
) -> Vec<Se3> {
    let base = forward.normalize();
    let period = period_frames.max(1) as f64;
    (0..frames)
        .map(|i| {
            let a = amplitude * (TAU * i as f64 / period).sin();
            let pitch = 0.05 * (PI * i as f64 / period).sin();
            let yaw = UnitQuaternion::from_axis_angle(&-Vector3::y_axis(), a);
            let f = yaw * base + Vector3::new(0.0, pitch, 0.0);
            look_along(position, f, 0.0)
        })
        .collect()
}

/// A static camera: `frames` copies of one pose.
pub fn stationary(pose: Se3, frames: usize) -> Vec<Se3> {
    vec![pose; frames]
}

/// Straight motion along +z from `start` at `step_m` per frame with a slight sway.
pub fn straight(start: Vector3<f64>, frames: usize, step_m: f64) -> Vec<Se3> {
    (0..frames)
        .map(|i| {
            let z = i as f64 * step_m;
            let sway = 0.05 * (z * 0.7).sin();
            let pos = start + Vector3::new(sway, 0.0, z);
            look_along(pos, Vector3::new(0.02 * (z * 0.5).cos(), 0.0, 1.0), 0.0)
        })
        .collect()
}
