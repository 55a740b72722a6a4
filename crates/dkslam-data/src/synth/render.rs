//! The renderer: per-face clipping and projection, a per-row scan-line z-buffer, deferred
//! shading with exact ray-plane texture coordinates (perspective-correct by construction) and
//! trilinear mip-mapped texture lookup, then the camera effects (exposure, vignetting, sensor
//! noise, optional motion blur) and 8-bit quantisation.
//!
//! Pixel centres are at integer coordinates: pixel `(u, v)` sees the ray through
//! `((u - cx) / fx, (v - cy) / fy, 1)` in the camera frame.

use dkslam_geom::{PinholeCamera, Se3};
use image::GrayImage;
use nalgebra::Vector3;
use rayon::prelude::*;

use super::rng::hash_normal;
use super::scene::Scene;
use super::texture::{Material, TextureSet};

/// Faces are clipped at this depth in front of the camera, metres.
pub const NEAR_PLANE_M: f64 = 0.05;

/// Camera effects applied after shading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Effects {
    /// Global gain (exposure) of this frame.
    pub gain: f32,
    /// Vignetting: brightness falls to `1 - vignetting` at the image corners (cos^4-like).
    pub vignetting: f32,
    /// Standard deviation of the additive Gaussian sensor noise, in gray levels (0..255).
    pub noise_sigma: f32,
    /// Motion blur: number of sub-frames rendered between the previous pose and this one
    /// (1 = no blur).
    pub blur_samples: usize,
    /// Fraction of the inter-frame motion covered by the exposure (the shutter), in [0, 1].
    pub shutter: f64,
}

impl Default for Effects {
    fn default() -> Self {
        Self {
            gain: 1.0,
            vignetting: 0.25,
            noise_sigma: 1.5,
            blur_samples: 1,
            shutter: 0.5,
        }
    }
}

/// A face prepared for one view: its screen polygon and its plane in the camera frame.
struct ViewFace {
    /// Screen polygon (pixels), convex, after near-plane clipping.
    poly: Vec<(f64, f64)>,
    y_min: f64,
    y_max: f64,
    /// Plane `n . X = c` in the camera frame (n towards the visible side).
    n: Vector3<f64>,
    c: f64,
    /// Texture mapping: `u = (X - o) . eu`, `v = (X - o) . ev` (already divided by the tile size).
    o: Vector3<f64>,
    eu: Vector3<f64>,
    ev: Vector3<f64>,
    uv_offset: [f64; 2],
    material: Material,
    /// Albedo times lighting.
    shade: f32,
}

/// Renders scenes with a fixed camera and texture set.
#[derive(Debug)]
pub struct Renderer<'a> {
    camera: PinholeCamera,
    textures: &'a TextureSet,
    vignette: Vec<f32>,
    vignetting: f32,
}

impl<'a> Renderer<'a> {
    /// A renderer for `camera` (its distortion is ignored: images are rendered undistorted).
    pub fn new(camera: PinholeCamera, textures: &'a TextureSet) -> Self {
        Self {
            camera,
            textures,
            vignette: Vec::new(),
            vignetting: f32::NAN,
        }
    }

    /// The camera.
    pub fn camera(&self) -> &PinholeCamera {
        &self.camera
    }

    fn vignette_map(&mut self, strength: f32) -> &[f32] {
        if self.vignetting.to_bits() != strength.to_bits() || self.vignette.is_empty() {
            let (w, h) = (self.camera.width as usize, self.camera.height as usize);
            let (cx, cy) = (self.camera.cx, self.camera.cy);
            let r_max =
                (cx.max(w as f64 - 1.0 - cx).powi(2) + cy.max(h as f64 - 1.0 - cy).powi(2)).sqrt();
            self.vignette = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    let r = (((x - cx).powi(2) + (y - cy).powi(2)).sqrt() / r_max.max(1.0)) as f32;
                    // Smooth fall-off, exactly 1 - strength at the farthest corner.
                    1.0 - strength * r * r * (2.0 - r * r).clamp(0.0, 1.0)
                })
                .collect();
            self.vignetting = strength;
        }
        &self.vignette
    }

    /// Linear radiance image (before effects) of `scene` seen from `world_from_cam`.
    pub fn radiance(&self, scene: &Scene, world_from_cam: &Se3) -> Vec<f32> {
        let cam = &self.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let cam_from_world = world_from_cam.inverse();
        let faces = self.prepare(scene, &cam_from_world);
        let sky_dir_world = world_from_cam.rotation;
        let textures = self.textures;
        let mut out = vec![0.0f32; w * h];
        out.par_chunks_mut(w).enumerate().for_each(|(row, line)| {
            let y = row as f64;
            let dy = (y - cam.cy) / cam.fy;
            let mut depth = vec![f64::INFINITY; w];
            let mut owner = vec![u32::MAX; w];
            for (fi, f) in faces.iter().enumerate() {
                if y < f.y_min || y > f.y_max {
                    continue;
                }
                let Some((xl, xr)) = span(&f.poly, y) else {
                    continue;
                };
                let x0 = xl.ceil().max(0.0) as usize;
                let x1 = xr.floor().min(w as f64 - 1.0);
                if x1 < 0.0 {
                    continue;
                }
                let x1 = x1 as usize;
                for x in x0..=x1.min(w - 1) {
                    let d = Vector3::new((x as f64 - cam.cx) / cam.fx, dy, 1.0);
                    let nd = f.n.dot(&d);
                    if nd.abs() < 1e-12 {
                        continue;
                    }
                    let t = f.c / nd;
                    if t > NEAR_PLANE_M * 0.5 && t < depth[x] {
                        depth[x] = t;
                        owner[x] = fi as u32;
                    }
                }
            }
            for x in 0..w {
                let d = Vector3::new((x as f64 - cam.cx) / cam.fx, dy, 1.0);
                line[x] = match faces.get(owner[x] as usize) {
                    Some(f) => shade_pixel(f, &d, depth[x], cam, textures),
                    None => sky(scene, &(sky_dir_world * d)),
                };
            }
        });
        out
    }

    /// Renders one 8-bit frame. `previous` is the pose of the frame before (for motion blur);
    /// `noise_seed` selects the sensor noise of this frame.
    pub fn render(
        &mut self,
        scene: &Scene,
        world_from_cam: &Se3,
        previous: Option<&Se3>,
        effects: &Effects,
        noise_seed: u64,
    ) -> GrayImage {
        let (w, h) = (self.camera.width, self.camera.height);
        let samples = effects.blur_samples.max(1);
        let mut acc = match (previous, samples) {
            (Some(prev), n) if n > 1 => {
                let mut acc = vec![0.0f32; (w * h) as usize];
                for k in 0..n {
                    // Sub-frame poses spread over the shutter interval ending at this frame.
                    let s = 1.0 - effects.shutter * (k as f64 / (n - 1) as f64);
                    let pose = prev.interpolate(world_from_cam, s);
                    let r = self.radiance(scene, &pose);
                    acc.par_iter_mut()
                        .zip(&r)
                        .for_each(|(a, b)| *a += b / n as f32);
                }
                acc
            }
            _ => self.radiance(scene, world_from_cam),
        };
        let vignette = self.vignette_map(effects.vignetting).to_vec();
        let gain = effects.gain;
        let sigma = effects.noise_sigma;
        let mut bytes = vec![0u8; (w * h) as usize];
        bytes
            .par_iter_mut()
            .zip(acc.par_iter_mut())
            .zip(vignette.par_iter())
            .enumerate()
            .for_each(|(i, ((b, r), v))| {
                let noise = if sigma > 0.0 {
                    sigma * hash_normal(noise_seed, i as u64, 0x5E75_0125)
                } else {
                    0.0
                };
                let value = *r * gain * v * 255.0 + noise;
                *b = value.round().clamp(0.0, 255.0) as u8;
            });
        GrayImage::from_raw(w, h, bytes).unwrap_or_else(|| GrayImage::new(w, h))
    }

    fn prepare(&self, scene: &Scene, cam_from_world: &Se3) -> Vec<ViewFace> {
        let cam = &self.camera;
        let light_cam = cam_from_world.transform_vector(&scene.light_dir);
        scene
            .faces
            .iter()
            .filter_map(|f| {
                let corners: Vec<Vector3<f64>> = f
                    .corners
                    .iter()
                    .map(|c| cam_from_world.transform_point(c))
                    .collect();
                let e_u = corners[1] - corners[0];
                let e_v = corners[3] - corners[0];
                let mut n = e_u.cross(&e_v);
                let nn = n.norm();
                if nn < 1e-12 {
                    return None;
                }
                n /= nn;
                let mut c = n.dot(&corners[0]);
                // The camera (origin) is on the visible side when n . (0 - p0) > 0, i.e. c < 0.
                if c >= 0.0 {
                    if !f.two_sided {
                        return None;
                    }
                    n = -n;
                    c = -c;
                }
                let clipped = clip_near(&corners);
                if clipped.len() < 3 {
                    return None;
                }
                let poly: Vec<(f64, f64)> = clipped
                    .iter()
                    .map(|p| (cam.fx * p.x / p.z + cam.cx, cam.fy * p.y / p.z + cam.cy))
                    .collect();
                let y_min = poly.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
                let y_max = poly.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
                if y_max < 0.0 || y_min > cam.height as f64 - 1.0 {
                    return None;
                }
                let tile = f.material.tile_size_m() as f64;
                let diffuse = n.dot(&light_cam).max(0.0) as f32;
                let shade = f.albedo * (scene.ambient + (1.0 - scene.ambient) * diffuse);
                Some(ViewFace {
                    poly,
                    y_min,
                    y_max,
                    n,
                    c,
                    o: corners[0],
                    eu: e_u.normalize() / tile,
                    ev: e_v.normalize() / tile,
                    uv_offset: [f.uv_offset[0] as f64, f.uv_offset[1] as f64],
                    material: f.material,
                    shade,
                })
            })
            .collect()
    }
}

/// Shades a pixel whose ray `d` (z = 1) hits face `f` at depth `t`.
fn shade_pixel(
    f: &ViewFace,
    d: &Vector3<f64>,
    t: f64,
    cam: &PinholeCamera,
    textures: &TextureSet,
) -> f32 {
    let x = d * t;
    let rel = x - f.o;
    let u = rel.dot(&f.eu) + f.uv_offset[0];
    let v = rel.dot(&f.ev) + f.uv_offset[1];
    // Texture footprint: derivatives of the hit point along the image axes.
    let nd = f.n.dot(d);
    let dxdu = (Vector3::new(1.0 / cam.fx, 0.0, 0.0) - d * (f.n.x / cam.fx / nd)) * t;
    let dxdv = (Vector3::new(0.0, 1.0 / cam.fy, 0.0) - d * (f.n.y / cam.fy / nd)) * t;
    let tex = textures.get(f.material);
    let size = tex.size() as f64;
    let fu = (dxdu.dot(&f.eu).powi(2) + dxdu.dot(&f.ev).powi(2)).sqrt();
    let fv = (dxdv.dot(&f.eu).powi(2) + dxdv.dot(&f.ev).powi(2)).sqrt();
    let footprint = fu.max(fv) * size;
    let lod = if footprint > 1.0 {
        footprint.log2() as f32
    } else {
        0.0
    };
    tex.sample(u as f32, v as f32, lod) * f.shade
}

/// Sky brightness along a world-frame ray (y-down world: elevation is `-y`).
fn sky(scene: &Scene, dir_world: &Vector3<f64>) -> f32 {
    match scene.sky {
        Some((zenith, horizon)) => {
            let e = (-dir_world.y / dir_world.norm()).clamp(0.0, 1.0) as f32;
            horizon + (zenith - horizon) * e.sqrt()
        }
        None => 0.0,
    }
}

/// The x-interval of a convex polygon on the horizontal line `y`.
fn span(poly: &[(f64, f64)], y: f64) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let n = poly.len();
    for i in 0..n {
        let (x0, y0) = poly[i];
        let (x1, y1) = poly[(i + 1) % n];
        if (y0 <= y && y <= y1) || (y1 <= y && y <= y0) {
            if (y1 - y0).abs() < 1e-12 {
                lo = lo.min(x0.min(x1));
                hi = hi.max(x0.max(x1));
            } else {
                let x = x0 + (y - y0) * (x1 - x0) / (y1 - y0);
                lo = lo.min(x);
                hi = hi.max(x);
            }
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// Sutherland-Hodgman clipping of a polygon (camera frame) against `z >= NEAR_PLANE_M`.
fn clip_near(poly: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(poly.len() + 2);
    let n = poly.len();
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        let a_in = a.z >= NEAR_PLANE_M;
        let b_in = b.z >= NEAR_PLANE_M;
        if a_in {
            out.push(a);
        }
        if a_in != b_in {
            let t = (NEAR_PLANE_M - a.z) / (b.z - a.z);
            out.push(a + (b - a) * t);
        }
    }
    out
}
