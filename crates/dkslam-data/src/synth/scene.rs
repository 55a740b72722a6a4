//! Scenes of textured planar faces: the city block world and the room.
//!
//! The world frame follows the KITTI camera convention at the start of a run: x right, **y down**,
//! z forward. The ground is the plane `y = GROUND_Y`; "up" is `-y`.

use nalgebra::Vector3;

use super::rng::SplitMix64;
use super::texture::Material;

/// Height of the camera above the ground in the city (KITTI's camera is at 1.65 m).
pub const CAMERA_HEIGHT_M: f64 = 1.65;
/// The ground plane of the city is `y = GROUND_Y` (camera paths run at `y = 0`).
pub const GROUND_Y: f64 = CAMERA_HEIGHT_M;

/// A planar convex quad with a texture.
///
/// Corners are in order around the quad; the visible side is the one the normal
/// `(c1 - c0) x (c3 - c0)` points to. Texture coordinates: `u` along `c0 -> c1`, `v` along
/// `c0 -> c3`, in metres divided by the material's tile size.
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    /// The four corners, world frame.
    pub corners: [Vector3<f64>; 4],
    /// Surface material.
    pub material: Material,
    /// Albedo multiplier (per-surface brightness variation).
    pub albedo: f32,
    /// Texture offset in tiles, so that equal materials do not look identical.
    pub uv_offset: [f32; 2],
    /// Visible from both sides (thin panels); otherwise back faces are culled.
    pub two_sided: bool,
}

impl Face {
    /// The unit normal of the visible side.
    pub fn normal(&self) -> Vector3<f64> {
        let [c0, c1, _, c3] = self.corners;
        (c1 - c0).cross(&(c3 - c0)).normalize()
    }
}

/// A scene: faces, a light direction and the sky.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// All faces.
    pub faces: Vec<Face>,
    /// Direction towards the light (world frame, unit).
    pub light_dir: Vector3<f64>,
    /// Ambient light fraction in [0, 1].
    pub ambient: f32,
    /// Sky brightness at the zenith and at the horizon; `None` for closed rooms.
    pub sky: Option<(f32, f32)>,
}

/// The rectangle of road centre-lines a city-loop drive follows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block {
    /// Half extent of the road rectangle along x, metres.
    pub half_x: f64,
    /// Half extent along z, metres.
    pub half_z: f64,
    /// Radius of the rounded corners, metres.
    pub corner_radius: f64,
    /// Centre of the rectangle (x, z); the drive starts at the origin.
    pub centre: (f64, f64),
}

impl Block {
    /// The default block of `city-loop`: 200 m of road per lap.
    pub fn city_default() -> Self {
        // Perimeter of a rounded rectangle: 2 (2 hx + 2 hz) - (8 - 2 pi) r.
        let r = 8.0;
        let hz = 30.0;
        let hx = (200.0 + (8.0 - 2.0 * std::f64::consts::PI) * r) / 4.0 - hz;
        // The start (origin) lies in the middle of the right-hand side (x = +hx relative to the centre).
        Self {
            half_x: hx,
            half_z: hz,
            corner_radius: r,
            centre: (-hx, 0.0),
        }
    }
}

fn quad(
    c0: Vector3<f64>,
    c1: Vector3<f64>,
    c2: Vector3<f64>,
    c3: Vector3<f64>,
    material: Material,
    rng: &mut SplitMix64,
) -> Face {
    Face {
        corners: [c0, c1, c2, c3],
        material,
        albedo: rng.range(0.8, 1.15) as f32,
        uv_offset: [rng.uniform() as f32, rng.uniform() as f32],
        two_sided: false,
    }
}

/// Adds an axis-aligned box `[x0, x1] x [y0, y1] x [z0, z1]` (y down: `y0 < y1`, the top is `y0`)
/// with outward faces; the bottom is left out.
#[allow(clippy::too_many_arguments)]
pub fn add_box(
    faces: &mut Vec<Face>,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    (z0, z1): (f64, f64),
    sides: Material,
    top: Material,
    rng: &mut SplitMix64,
) {
    let v = |x, y, z| Vector3::new(x, y, z);
    // Corners ordered so that (c1 - c0) x (c3 - c0) points outwards and v runs downwards.
    let box_faces = [
        // -z face (normal -z): u along +x.
        (
            [(x1, y0, z0), (x0, y0, z0), (x0, y1, z0), (x1, y1, z0)],
            sides,
        ),
        // +z face (normal +z).
        (
            [(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)],
            sides,
        ),
        // -x face (normal -x).
        (
            [(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)],
            sides,
        ),
        // +x face (normal +x).
        (
            [(x1, y0, z1), (x1, y0, z0), (x1, y1, z0), (x1, y1, z1)],
            sides,
        ),
        // Top (normal -y, i.e. up).
        (
            [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)],
            top,
        ),
    ];
    for (c, material) in box_faces {
        let [c0, c1, c2, c3] = c.map(|(x, y, z)| v(x, y, z));
        faces.push(quad(c0, c1, c2, c3, material, rng));
    }
}

/// A horizontal quad on the plane `y` facing up (normal -y), `[x0,x1] x [z0,z1]`.
fn ground_quad(
    faces: &mut Vec<Face>,
    y: f64,
    (x0, x1): (f64, f64),
    (z0, z1): (f64, f64),
    m: Material,
    rng: &mut SplitMix64,
) {
    let v = |x, z| Vector3::new(x, y, z);
    let mut f = quad(v(x0, z0), v(x1, z0), v(x1, z1), v(x0, z1), m, rng);
    f.albedo = 1.0;
    faces.push(f);
}

/// The city block world of `city-loop`: roads around the block, sidewalks, buildings inside the
/// block and along the outer sides of the streets, and one straight with an open field on its
/// outer side (few features near the horizon).
pub fn city(seed: u64, block: &Block) -> Scene {
    let mut rng = SplitMix64::new(seed ^ 0xC17E_B10C);
    let mut faces = Vec::new();
    let (cx, cz) = block.centre;
    let (hx, hz) = (block.half_x, block.half_z);
    const ROAD_HALF_WIDTH: f64 = 4.0;
    const SIDEWALK: f64 = 3.0;
    const FAR: f64 = 400.0;
    // Ground: grass far away, asphalt over the road band, concrete inside the block.
    let road_out = ROAD_HALF_WIDTH;
    ground_quad(
        &mut faces,
        GROUND_Y + 0.02,
        (cx - FAR, cx + FAR),
        (cz - FAR, cz + FAR),
        Material::Grass,
        &mut rng,
    );
    ground_quad(
        &mut faces,
        GROUND_Y + 0.01,
        (cx - hx - road_out - SIDEWALK, cx + hx + road_out + SIDEWALK),
        (cz - hz - road_out - SIDEWALK, cz + hz + road_out + SIDEWALK),
        Material::Concrete,
        &mut rng,
    );
    ground_quad(
        &mut faces,
        GROUND_Y + 0.005,
        (cx - hx - road_out, cx + hx + road_out),
        (cz - hz - road_out, cz + hz + road_out),
        Material::Asphalt,
        &mut rng,
    );
    // The inner block (sidewalk slab) is drawn over the asphalt.
    let inner = (hx - road_out, hz - road_out);
    ground_quad(
        &mut faces,
        GROUND_Y,
        (cx - inner.0, cx + inner.0),
        (cz - inner.1, cz + inner.1),
        Material::Concrete,
        &mut rng,
    );

    let facades = [
        Material::Brick,
        Material::Facade,
        Material::Facade,
        Material::Brick,
        Material::Poster,
        Material::Plain,
    ];
    let building = |faces: &mut Vec<Face>, rng: &mut SplitMix64, xr: (f64, f64), zr: (f64, f64)| {
        let height = rng.range(6.0, 22.0);
        let m = facades[rng.below(facades.len() as u64) as usize];
        add_box(
            faces,
            xr,
            (GROUND_Y - height, GROUND_Y),
            zr,
            m,
            Material::Concrete,
            rng,
        );
    };
    // Buildings inside the block, set back from the inner sidewalk.
    let setback = road_out + SIDEWALK + 1.0;
    let (ix0, ix1) = (cx - hx + setback, cx + hx - setback);
    let (iz0, iz1) = (cz - hz + setback, cz + hz - setback);
    let depth = 9.0;
    // Along the two long sides (z = iz0 side and z = iz1 side) and the two short ones.
    let mut x = ix0;
    while x < ix1 - 4.0 {
        let w = rng.range(8.0, 16.0).min(ix1 - x);
        building(&mut faces, &mut rng, (x, x + w - 1.0), (iz0, iz0 + depth));
        building(&mut faces, &mut rng, (x, x + w - 1.0), (iz1 - depth, iz1));
        x += w + rng.range(1.0, 5.0);
    }
    let mut z = iz0 + depth + 2.0;
    while z < iz1 - depth - 4.0 {
        let w = rng.range(8.0, 14.0).min(iz1 - depth - 2.0 - z);
        building(&mut faces, &mut rng, (ix0, ix0 + depth), (z, z + w - 1.0));
        building(&mut faces, &mut rng, (ix1 - depth, ix1), (z, z + w - 1.0));
        z += w + rng.range(1.0, 4.0);
    }
    // Buildings on the outer side of three streets; the fourth (x = cx - hx, the far straight)
    // has an open field: only the sky and distant ground at the horizon.
    let ox = hx + setback;
    let oz = hz + setback;
    let mut x = cx - ox - 10.0;
    while x < cx + ox + 10.0 {
        let w = rng.range(10.0, 18.0);
        building(
            &mut faces,
            &mut rng,
            (x, x + w - 1.5),
            (cz - oz - depth, cz - oz),
        );
        building(
            &mut faces,
            &mut rng,
            (x, x + w - 1.5),
            (cz + oz, cz + oz + depth),
        );
        x += w + rng.range(1.0, 6.0);
    }
    let mut z = cz - oz;
    while z < cz + oz {
        let w = rng.range(10.0, 18.0).min(cz + oz - z);
        if w > 3.0 {
            building(
                &mut faces,
                &mut rng,
                (cx + ox, cx + ox + depth),
                (z, z + w - 1.5),
            );
        }
        z += w + rng.range(1.0, 6.0);
    }
    Scene {
        faces,
        light_dir: Vector3::new(0.4, -0.8, 0.3).normalize(),
        ambient: 0.55,
        sky: Some((0.78, 0.95)),
    }
}

/// Dimensions of the room of `room-orbit` (x, y, z extents in metres; the floor is `y = +ROOM_H/2`).
pub const ROOM_SIZE_M: (f64, f64, f64) = (8.0, 3.0, 6.0);

/// A room with furniture-like boxes and posters; one wall section is textureless.
pub fn room(seed: u64) -> Scene {
    let mut rng = SplitMix64::new(seed ^ 0x200_3000);
    let mut faces = Vec::new();
    let (sx, sy, sz) = ROOM_SIZE_M;
    let (hx, hy, hz) = (sx / 2.0, sy / 2.0, sz / 2.0);
    let v = |x, y, z| Vector3::new(x, y, z);
    // Inward-facing walls (normals towards the centre); v runs downwards on walls.
    let wall = |faces: &mut Vec<Face>, c: [Vector3<f64>; 4], m: Material, rng: &mut SplitMix64| {
        faces.push(quad(c[0], c[1], c[2], c[3], m, rng));
    };
    // Floor (y = +hy, normal -y) and ceiling (y = -hy, normal +y).
    wall(
        &mut faces,
        [
            v(-hx, hy, -hz),
            v(hx, hy, -hz),
            v(hx, hy, hz),
            v(-hx, hy, hz),
        ],
        Material::FloorTiles,
        &mut rng,
    );
    wall(
        &mut faces,
        [
            v(-hx, -hy, hz),
            v(hx, -hy, hz),
            v(hx, -hy, -hz),
            v(-hx, -hy, -hz),
        ],
        Material::Ceiling,
        &mut rng,
    );
    // Far wall z = +hz (normal -z), near wall z = -hz (normal +z).
    wall(
        &mut faces,
        [
            v(hx, -hy, hz),
            v(-hx, -hy, hz),
            v(-hx, hy, hz),
            v(hx, hy, hz),
        ],
        Material::PaintedWall,
        &mut rng,
    );
    wall(
        &mut faces,
        [
            v(-hx, -hy, -hz),
            v(hx, -hy, -hz),
            v(hx, hy, -hz),
            v(-hx, hy, -hz),
        ],
        Material::Brick,
        &mut rng,
    );
    // Side walls x = -hx (normal +x): half painted, half textureless; x = +hx (normal -x).
    wall(
        &mut faces,
        [
            v(-hx, -hy, hz),
            v(-hx, -hy, 0.0),
            v(-hx, hy, 0.0),
            v(-hx, hy, hz),
        ],
        Material::Plain,
        &mut rng,
    );
    wall(
        &mut faces,
        [
            v(-hx, -hy, 0.0),
            v(-hx, -hy, -hz),
            v(-hx, hy, -hz),
            v(-hx, hy, 0.0),
        ],
        Material::PaintedWall,
        &mut rng,
    );
    wall(
        &mut faces,
        [
            v(hx, -hy, -hz),
            v(hx, -hy, hz),
            v(hx, hy, hz),
            v(hx, hy, -hz),
        ],
        Material::PaintedWall,
        &mut rng,
    );
    // Posters slightly in front of the walls.
    const EPS: f64 = 0.01;
    for _ in 0..6 {
        let w = rng.range(0.6, 1.4);
        let h = rng.range(0.5, 1.0);
        let y0 = rng.range(-hy + 0.4, 0.2);
        match rng.below(3) {
            0 => {
                let x0 = rng.range(-hx + 0.5, hx - 0.5 - w);
                let z = hz - EPS;
                wall(
                    &mut faces,
                    [
                        v(x0 + w, y0, z),
                        v(x0, y0, z),
                        v(x0, y0 + h, z),
                        v(x0 + w, y0 + h, z),
                    ],
                    Material::Poster,
                    &mut rng,
                );
            }
            1 => {
                let z0 = rng.range(-hz + 0.5, hz - 0.5 - w);
                let x = hx - EPS;
                wall(
                    &mut faces,
                    [
                        v(x, y0, z0),
                        v(x, y0, z0 + w),
                        v(x, y0 + h, z0 + w),
                        v(x, y0 + h, z0),
                    ],
                    Material::Poster,
                    &mut rng,
                );
            }
            _ => {
                let x0 = rng.range(-hx + 0.5, hx - 0.5 - w);
                let z = -hz + EPS;
                wall(
                    &mut faces,
                    [
                        v(x0, y0, z),
                        v(x0 + w, y0, z),
                        v(x0 + w, y0 + h, z),
                        v(x0, y0 + h, z),
                    ],
                    Material::Poster,
                    &mut rng,
                );
            }
        }
    }
    // Furniture: tables, shelves and crates near the walls, leaving the middle free.
    let furniture = [
        ((-3.4, -2.2), 0.9, (1.6, 2.8), Material::Wood),
        ((2.6, 3.7), 1.9, (-2.6, -1.6), Material::Wood),
        ((-1.0, 0.6), 0.75, (2.0, 2.8), Material::Wood),
        ((1.8, 2.6), 0.5, (1.9, 2.7), Material::Poster),
        ((-3.6, -2.9), 1.4, (-2.8, -1.8), Material::Plain),
        ((2.9, 3.7), 1.0, (0.4, 1.6), Material::Brick),
    ];
    for ((x0, x1), h, (z0, z1), m) in furniture {
        add_box(
            &mut faces,
            (x0, x1),
            (hy - h, hy),
            (z0, z1),
            m,
            Material::Wood,
            &mut rng,
        );
    }
    Scene {
        faces,
        light_dir: Vector3::new(-0.3, -0.9, -0.2).normalize(),
        ambient: 0.6,
        sky: None,
    }
}

/// A long, narrow corridor with textureless walls and only a few features (hard case).
pub fn corridor(seed: u64) -> Scene {
    let mut rng = SplitMix64::new(seed ^ 0xC0_7700);
    let mut faces = Vec::new();
    let (hw, hh, len) = (1.0, 1.25, 60.0);
    let v = |x, y, z| Vector3::new(x, y, z);
    let z0 = -5.0;
    let z1 = len;
    faces.push(quad(
        v(-hw, hh, z0),
        v(hw, hh, z0),
        v(hw, hh, z1),
        v(-hw, hh, z1),
        Material::Plain,
        &mut rng,
    ));
    faces.push(quad(
        v(-hw, -hh, z1),
        v(hw, -hh, z1),
        v(hw, -hh, z0),
        v(-hw, -hh, z0),
        Material::Ceiling,
        &mut rng,
    ));
    faces.push(quad(
        v(-hw, -hh, z1),
        v(-hw, -hh, z0),
        v(-hw, hh, z0),
        v(-hw, hh, z1),
        Material::Plain,
        &mut rng,
    ));
    faces.push(quad(
        v(hw, -hh, z0),
        v(hw, -hh, z1),
        v(hw, hh, z1),
        v(hw, hh, z0),
        Material::Plain,
        &mut rng,
    ));
    faces.push(quad(
        v(hw, -hh, z1),
        v(-hw, -hh, z1),
        v(-hw, hh, z1),
        v(hw, hh, z1),
        Material::Plain,
        &mut rng,
    ));
    // A few door frames: the only strong features.
    for k in 0..3 {
        let z = 12.0 + 15.0 * k as f64;
        let x = if k % 2 == 0 { -hw + 0.01 } else { hw - 0.01 };
        // Corner order chosen so that the panel faces the corridor's axis.
        let (za, zb) = if k % 2 == 0 {
            (z + 0.9, z)
        } else {
            (z, z + 0.9)
        };
        faces.push(quad(
            v(x, -0.9, za),
            v(x, -0.9, zb),
            v(x, hh, zb),
            v(x, hh, za),
            Material::Wood,
            &mut rng,
        ));
    }
    Scene {
        faces,
        light_dir: Vector3::new(0.0, -1.0, 0.0),
        ambient: 0.7,
        sky: None,
    }
}
