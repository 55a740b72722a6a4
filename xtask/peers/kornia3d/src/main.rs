//! kornia-3d 0.2.0's geometry solvers against dkslam-track's, on the same synthetic problems
//! with known truth: PnP (our six-point DLT, the relocaliser's, against kornia's EPnP), the
//! homography DLT and the eight-point fundamental matrix (the initialiser's per-sample
//! solvers) and two-view triangulation (our linear DLT against kornia's midpoint). Prints one
//! JSON line per case: median error against the truth and the time per call, 1 thread.
//!
//! A KITTI-like camera (fx = fy = 718.856, 1226x370), points 4-40 m ahead, poses with up to
//! 10 degrees of rotation and 1 m of translation, Gaussian pixel noise of 1 px (0 px for the
//! exact-data rows).

use std::hint::black_box;
use std::time::Instant;

use dkslam_track::pnp::pnp_dlt;
use dkslam_track::two_view::{
    fundamental_normalised_8pt, homography_normalised_dlt, projection, triangulate,
};
use kornia_3d::pnp::epnp::{solve_epnp, EPnPParams};
use kornia_3d::pose::{fundamental_8point, homography_dlt, triangulate_midpoint_known_pose};
use kornia_algebra::{Mat3AF32, Mat3F64, Vec2F32, Vec2F64, Vec3AF32, Vec3F64};
use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};

const FX: f64 = 718.856;
const CX: f64 = 607.193;
const CY: f64 = 185.216;
const W: f64 = 1226.0;
const H: f64 = 370.0;

struct Rng(u64);
impl Rng {
    fn u(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (a, b) = (self.u().max(1e-300), self.u());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

fn k() -> Matrix3<f64> {
    Matrix3::new(FX, 0.0, CX, 0.0, FX, CY, 0.0, 0.0, 1.0)
}

fn pose(rng: &mut Rng) -> (Matrix3<f64>, Vector3<f64>) {
    let a = 10f64.to_radians();
    let r = Rotation3::from_euler_angles(
        (rng.u() - 0.5) * a,
        (rng.u() - 0.5) * a,
        (rng.u() - 0.5) * a,
    )
    .into_inner();
    let t = Vector3::new(rng.u() - 0.5, (rng.u() - 0.5) * 0.2, rng.u() - 0.5);
    (r, t)
}

fn pixel(r: &Matrix3<f64>, t: &Vector3<f64>, p: &Vector3<f64>) -> Option<Vector2<f64>> {
    let c = r * p + t;
    if c.z <= 0.5 {
        return None;
    }
    let x = Vector2::new(FX * c.x / c.z + CX, FX * c.y / c.z + CY);
    (x.x >= 0.0 && x.x < W && x.y >= 0.0 && x.y < H).then_some(x)
}

/// A point seen in the first camera (identity pose) at 4-40 m; `plane` puts it on the tilted
/// plane z = 12 + 0.3 x instead.
fn point(rng: &mut Rng, plane: bool) -> Vector3<f64> {
    let (u, v) = (rng.u() * W, rng.u() * H);
    let (dx, dy) = ((u - CX) / FX, (v - CY) / FX);
    let z = if plane {
        12.0 / (1.0 - 0.3 * dx)
    } else {
        4.0 + 36.0 * rng.u()
    };
    Vector3::new(dx * z, dy * z, z)
}

fn noisy(rng: &mut Rng, x: Vector2<f64>, sigma: f64) -> Vector2<f64> {
    x + Vector2::new(rng.gauss(), rng.gauss()) * sigma
}

/// The angle between two rotations, from the chord |A - B|_F = 2 sqrt(2) sin(angle / 2)
/// (precise for small angles, unlike the arccos of the trace in f32).
fn rot_err_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let chord = (a - b).norm() / (2.0 * std::f64::consts::SQRT_2);
    (2.0 * chord.clamp(0.0, 1.0).asin()).to_degrees()
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn row(solver: &str, case: &str, err_name: &str, errs: Vec<f64>, fails: usize, us: f64) {
    let n = errs.len();
    println!(
        "{{\"solver\": \"{solver}\", \"case\": \"{case}\", \"median_{err_name}\": {:.6}, \"failures\": {fails}, \"trials\": {}, \"us_per_call\": {us:.3}}}",
        median(errs),
        n + fails
    );
}

fn to_k32(m: &Matrix3<f64>) -> Mat3AF32 {
    // Column-major, as glam.
    let c = |j: usize| Vec3AF32::new(m[(0, j)] as f32, m[(1, j)] as f32, m[(2, j)] as f32);
    Mat3AF32::from_cols(c(0), c(1), c(2))
}

fn from_mat3f64(m: &Mat3F64) -> Matrix3<f64> {
    let a = m.to_cols_array();
    Matrix3::from_column_slice(&a)
}

fn pnp(trials: usize, n: usize, sigma: f64) {
    let mut rng = Rng(1000 + n as u64);
    let mut problems = Vec::new();
    while problems.len() < trials {
        let (r, t) = pose(&mut rng);
        let mut world = Vec::new();
        let mut img = Vec::new();
        while world.len() < n {
            // A point in front of the camera: made in camera coordinates, then to the world.
            let pc = point(&mut rng, false);
            let pw = r.transpose() * (pc - t);
            if let Some(x) = pixel(&r, &t, &pw) {
                world.push(pw);
                img.push(noisy(&mut rng, x, sigma));
            }
        }
        problems.push((r, t, world, img));
    }
    let case = format!("n={n}, noise {sigma} px");
    // Ours: normalised image coordinates in, `cam_from_world` out.
    let normalised: Vec<Vec<Vector2<f64>>> = problems
        .iter()
        .map(|(_, _, _, img)| {
            img.iter()
                .map(|x| Vector2::new((x.x - CX) / FX, (x.y - CY) / FX))
                .collect()
        })
        .collect();
    let start = Instant::now();
    let ours: Vec<_> = problems
        .iter()
        .zip(&normalised)
        .map(|((_, _, w, _), x)| black_box(pnp_dlt(w, x)))
        .collect();
    let us = start.elapsed().as_secs_f64() * 1e6 / trials as f64;
    let (mut re, mut te, mut fails) = (Vec::new(), Vec::new(), 0);
    for ((r, t, _, _), p) in problems.iter().zip(&ours) {
        match p {
            Some(p) => {
                re.push(rot_err_deg(r, &p.rotation_matrix()));
                te.push((p.translation - t).norm());
            }
            None => fails += 1,
        }
    }
    row(
        "dkslam pnp_dlt (6-point DLT)",
        &case,
        "rot_deg",
        re,
        fails,
        us,
    );
    row(
        "dkslam pnp_dlt (6-point DLT)",
        &case,
        "trans_m",
        te,
        fails,
        us,
    );
    // kornia: f32 world points and pixels, K.
    let kk = to_k32(&k());
    let conv: Vec<(Vec<Vec3AF32>, Vec<Vec2F32>)> = problems
        .iter()
        .map(|(_, _, w, img)| {
            (
                w.iter()
                    .map(|p| Vec3AF32::new(p.x as f32, p.y as f32, p.z as f32))
                    .collect(),
                img.iter()
                    .map(|x| Vec2F32::new(x.x as f32, x.y as f32))
                    .collect(),
            )
        })
        .collect();
    let params = EPnPParams::default();
    let start = Instant::now();
    let theirs: Vec<_> = conv
        .iter()
        .map(|(w, x)| black_box(solve_epnp(w, x, &kk, None, &params)))
        .collect();
    let us = start.elapsed().as_secs_f64() * 1e6 / trials as f64;
    let (mut re, mut te, mut fails) = (Vec::new(), Vec::new(), 0);
    for ((r, t, _, _), p) in problems.iter().zip(&theirs) {
        match p {
            Ok(p) => {
                let c = p.rotation.to_cols_array();
                let rk = Matrix3::from_iterator(c.iter().map(|&v| f64::from(v)));
                let tk = Vector3::new(
                    f64::from(p.translation.x),
                    f64::from(p.translation.y),
                    f64::from(p.translation.z),
                );
                re.push(rot_err_deg(r, &rk));
                te.push((tk - t).norm());
            }
            Err(_) => fails += 1,
        }
    }
    row(
        "kornia-3d solve_epnp (EPnP)",
        &case,
        "rot_deg",
        re,
        fails,
        us,
    );
    row(
        "kornia-3d solve_epnp (EPnP)",
        &case,
        "trans_m",
        te,
        fails,
        us,
    );
}

/// Two views of the same points (`plane`: on one plane), noisy pixels in both, and noise-free
/// held-out pairs to score the model on.
type TwoViews = (
    Vec<Vector2<f64>>,
    Vec<Vector2<f64>>,
    Vec<(Vector2<f64>, Vector2<f64>)>,
);

fn two_views(rng: &mut Rng, n: usize, sigma: f64, plane: bool) -> TwoViews {
    let (r, t) = pose(rng);
    let (mut a, mut b, mut held) = (Vec::new(), Vec::new(), Vec::new());
    while a.len() < n || held.len() < 50 {
        let p = point(rng, plane);
        let (Some(x1), Some(x2)) = (
            pixel(&Matrix3::identity(), &Vector3::zeros(), &p),
            pixel(&r, &t, &p),
        ) else {
            continue;
        };
        if a.len() < n {
            a.push(noisy(rng, x1, sigma));
            b.push(noisy(rng, x2, sigma));
        } else {
            held.push((x1, x2));
        }
    }
    (a, b, held)
}

fn transfer_err(h: &Matrix3<f64>, held: &[(Vector2<f64>, Vector2<f64>)]) -> f64 {
    let e: Vec<f64> = held
        .iter()
        .map(|(a, b)| {
            let q = h * Vector3::new(a.x, a.y, 1.0);
            (Vector2::new(q.x / q.z, q.y / q.z) - b).norm()
        })
        .collect();
    median(e)
}

fn epipolar_err(f: &Matrix3<f64>, held: &[(Vector2<f64>, Vector2<f64>)]) -> f64 {
    let e: Vec<f64> = held
        .iter()
        .map(|(a, b)| {
            let l = f * Vector3::new(a.x, a.y, 1.0);
            (Vector3::new(b.x, b.y, 1.0).dot(&l) / l.xy().norm()).abs()
        })
        .collect();
    median(e)
}

fn v2(v: &[Vector2<f64>]) -> Vec<Vec2F64> {
    v.iter().map(|x| Vec2F64::new(x.x, x.y)).collect()
}

/// One two-view solver on both sides: the problems, our solver (`None` on failure) and
/// kornia's (`Err` on failure), each timed over all problems, scored by `err` on the held-out
/// pairs.
struct TwoViewCase<'a> {
    problems: &'a [TwoViews],
    case: &'a str,
    err_name: &'a str,
    err: fn(&Matrix3<f64>, &[(Vector2<f64>, Vector2<f64>)]) -> f64,
}

impl TwoViewCase<'_> {
    fn ours(
        &self,
        name: &str,
        solve: fn(&[Vector2<f64>], &[Vector2<f64>]) -> Option<Matrix3<f64>>,
    ) {
        let start = Instant::now();
        let out: Vec<_> = self
            .problems
            .iter()
            .map(|(a, b, _)| black_box(solve(a, b)))
            .collect();
        let us = start.elapsed().as_secs_f64() * 1e6 / self.problems.len() as f64;
        self.score(name, out.into_iter().map(|m| m.ok_or(())).collect(), us);
    }

    fn kornia<E>(&self, name: &str, solve: fn(&[Vec2F64], &[Vec2F64]) -> Result<Mat3F64, E>) {
        let conv: Vec<_> = self
            .problems
            .iter()
            .map(|(a, b, _)| (v2(a), v2(b)))
            .collect();
        let start = Instant::now();
        let out: Vec<_> = conv.iter().map(|(a, b)| black_box(solve(a, b))).collect();
        let us = start.elapsed().as_secs_f64() * 1e6 / self.problems.len() as f64;
        let out = out
            .into_iter()
            .map(|m| m.map(|m| from_mat3f64(&m)).map_err(|_| ()))
            .collect();
        self.score(name, out, us);
    }

    fn score(&self, name: &str, models: Vec<Result<Matrix3<f64>, ()>>, us: f64) {
        let (mut e, mut fails) = (Vec::new(), 0);
        for ((_, _, held), m) in self.problems.iter().zip(&models) {
            match m {
                Ok(m) => e.push((self.err)(m, held)),
                Err(()) => fails += 1,
            }
        }
        row(name, self.case, self.err_name, e, fails, us);
    }
}

fn homography(trials: usize, n: usize, sigma: f64) {
    let mut rng = Rng(2000 + n as u64);
    let problems: Vec<TwoViews> = (0..trials)
        .map(|_| two_views(&mut rng, n, sigma, true))
        .collect();
    let case = format!("n={n}, noise {sigma} px, plane");
    let c = TwoViewCase {
        problems: &problems,
        case: &case,
        err_name: "transfer_px",
        err: transfer_err,
    };
    c.ours(
        "dkslam homography_normalised_dlt",
        homography_normalised_dlt,
    );
    c.kornia("kornia-3d homography_dlt", homography_dlt);
}

fn fundamental(trials: usize, n: usize, sigma: f64) {
    let mut rng = Rng(3000 + n as u64);
    let problems: Vec<TwoViews> = (0..trials)
        .map(|_| two_views(&mut rng, n, sigma, false))
        .collect();
    let case = format!("n={n}, noise {sigma} px");
    let c = TwoViewCase {
        problems: &problems,
        case: &case,
        err_name: "epipolar_px",
        err: epipolar_err,
    };
    c.ours(
        "dkslam fundamental_normalised_8pt",
        fundamental_normalised_8pt,
    );
    c.kornia("kornia-3d fundamental_8point", fundamental_8point);
}

fn triangulation(points: usize, sigma: f64) {
    let mut rng = Rng(4000);
    let (r, t) = {
        // A forward motion of 1 m with a little rotation, as between two KITTI keyframes.
        let (r, _) = pose(&mut rng);
        (r, Vector3::new(0.1, 0.0, -1.0))
    };
    let id = Matrix3::identity();
    let mut pairs = Vec::new();
    while pairs.len() < points {
        let p = point(&mut rng, false);
        if let (Some(a), Some(b)) = (pixel(&id, &Vector3::zeros(), &p), pixel(&r, &t, &p)) {
            pairs.push((p, noisy(&mut rng, a, sigma), noisy(&mut rng, b, sigma)));
        }
    }
    let case = format!("{points} points, noise {sigma} px, 1 m baseline");
    let p1 = projection(&k(), &id, &Vector3::zeros());
    let p2 = projection(&k(), &r, &t);
    let start = Instant::now();
    let ours: Vec<_> = pairs
        .iter()
        .map(|(_, a, b)| black_box(triangulate(a, b, &p1, &p2)))
        .collect();
    let us = start.elapsed().as_secs_f64() * 1e6 / points as f64;
    let (mut e, mut fails) = (Vec::new(), 0);
    for ((p, _, _), q) in pairs.iter().zip(&ours) {
        match q {
            Some(q) => e.push((q - p).norm() / p.z),
            None => fails += 1,
        }
    }
    row(
        "dkslam triangulate (linear DLT)",
        &case,
        "rel_err",
        e,
        fails,
        us,
    );
    let kinv = k().try_inverse().unwrap_or_else(Matrix3::identity);
    let rays: Vec<(Vec3F64, Vec3F64)> = pairs
        .iter()
        .map(|(_, a, b)| {
            let ra = kinv * Vector3::new(a.x, a.y, 1.0);
            let rb = kinv * Vector3::new(b.x, b.y, 1.0);
            (
                Vec3F64::new(ra.x, ra.y, ra.z),
                Vec3F64::new(rb.x, rb.y, rb.z),
            )
        })
        .collect();
    let rk = Mat3F64::from_cols_array(&[
        r[(0, 0)],
        r[(1, 0)],
        r[(2, 0)],
        r[(0, 1)],
        r[(1, 1)],
        r[(2, 1)],
        r[(0, 2)],
        r[(1, 2)],
        r[(2, 2)],
    ]);
    let tk = Vec3F64::new(t.x, t.y, t.z);
    let start = Instant::now();
    let theirs: Vec<_> = rays
        .iter()
        .map(|(a, b)| black_box(triangulate_midpoint_known_pose(a, b, &rk, &tk)))
        .collect();
    let us = start.elapsed().as_secs_f64() * 1e6 / points as f64;
    let (mut e, mut fails) = (Vec::new(), 0);
    for ((p, _, _), q) in pairs.iter().zip(&theirs) {
        match q {
            Some((q, _)) => e.push((Vector3::new(q.x, q.y, q.z) - p).norm() / p.z),
            None => fails += 1,
        }
    }
    row(
        "kornia-3d triangulate_midpoint_known_pose",
        &case,
        "rel_err",
        e,
        fails,
        us,
    );
}

fn main() {
    for &(n, s) in &[
        (6, 0.0),
        (6, 1.0),
        (12, 0.0),
        (12, 1.0),
        (20, 1.0),
        (50, 1.0),
        (200, 1.0),
    ] {
        pnp(2000, n, s);
    }
    for &(n, s) in &[(4, 0.0), (4, 1.0), (8, 1.0), (50, 1.0), (200, 1.0)] {
        homography(2000, n, s);
    }
    for &(n, s) in &[
        (8, 0.0),
        (8, 1.0),
        (12, 1.0),
        (20, 1.0),
        (50, 1.0),
        (100, 1.0),
        (500, 1.0),
    ] {
        fundamental(2000, n, s);
    }
    triangulation(20000, 0.0);
    triangulation(20000, 1.0);
}
