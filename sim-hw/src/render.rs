//! The camera renderer (issue 3, item 3): each pixel is the first intersection of its ray with
//! the terrain's continuous bilinear surface or the rover body, shaded with albedo and Lambertian
//! sun light (with cast shadows), plus glowing LEDs and markers with per-pixel occlusion, then
//! shot and read noise and quantisation to 8 or 12 bits. Rows are rendered in parallel with
//! rayon; the noise is keyed by (seed, capture, camera, pixel), so the bytes do not depend on
//! the thread schedule.

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use formats::image::GreyImage;

use crate::head::Side;
use crate::noise::normal_from_key;
use crate::world::{BodyBox, Glow, World};

/// Longest ray, metres: anything further is sky.
const MAX_RAY_M: f64 = 1000.0;
/// Start of a shadow ray above the surface, metres (avoids self-shadowing by round-off).
const SHADOW_OFFSET_M: f64 = 1e-3;
/// Optical blur of a point source, pixels (one sigma); keeps tiny LEDs visible.
const PSF_SIGMA_PX: f64 = 0.6;
/// Most texture samples along a grazing pixel footprint.
const MAX_TEXTURE_TAPS: usize = 3;
/// Glows are evaluated out to this many sigmas.
const GLOW_REACH_SIGMAS: f64 = 4.0;

/// How to render one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Key of this capture for the sensor noise (a different key, different noise); `None`
    /// renders noise-free regardless of the scene.
    pub noise_key: Option<u64>,
    /// Render rows in parallel (rayon); false renders on the calling thread (same bytes).
    pub parallel: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            noise_key: Some(0),
            parallel: true,
        }
    }
}

/// Everything one frame needs, gathered once.
struct Frame<'w> {
    world: &'w World,
    origin: Point3<f64>,
    site_from_camera: nalgebra::Isometry3<f64>,
    boxes: Vec<BodyBox>,
    glows: Vec<(Glow, bool)>,
    sun: Vector3<f64>,
    pixel_angle: f64,
}

/// A rectangle of pixels: columns `x..x + width`, rows `y..y + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

/// Renders one camera of the head at true angles (pan, tilt), radians.
pub fn render(
    world: &World,
    side: Side,
    pan: f64,
    tilt: f64,
    options: &RenderOptions,
) -> GreyImage {
    let k = world.head.camera;
    let full = PixelRect {
        x: 0,
        y: 0,
        width: k.width,
        height: k.height,
    };
    render_region(world, side, pan, tilt, options, full)
}

/// Renders only `region` of one camera (clipped to the sensor): the same pixel values as the
/// corresponding part of [`render`], in an image of the region's size.
pub fn render_region(
    world: &World,
    side: Side,
    pan: f64,
    tilt: f64,
    options: &RenderOptions,
    region: PixelRect,
) -> GreyImage {
    let head = &world.head;
    let k = head.camera;
    let site_from_camera = head.site_from_camera(side, pan, tilt);
    let origin = Point3::from(site_from_camera.translation.vector);
    let boxes = world.body_boxes();
    // A glow hidden from the camera centre is not drawn at all; partial occlusion is per pixel.
    let glows = world
        .glows()
        .into_iter()
        .map(|g| {
            let seen = world.line_of_sight(&origin, &g.position, 1.5 * g.radius_m + 1e-3);
            (g, seen)
        })
        .collect();
    let frame = Frame {
        world,
        origin,
        site_from_camera,
        boxes,
        glows,
        sun: world.sun_direction(),
        pixel_angle: 1.0 / k.fx,
    };
    let scene = &world.scene;
    let full_scale = ((1u32 << scene.camera.bits) - 1) as f64;
    let n = scene.camera.samples_per_axis.max(1);
    let noise_key = options.noise_key.filter(|_| scene.sensor.noise);
    let side_key = match side {
        Side::Left => 0x1EF7u64,
        Side::Right => 0x7161u64,
    };
    let width = k.width as usize;
    let x0 = region.x.min(k.width) as usize;
    let y0 = region.y.min(k.height) as usize;
    let region_w = (region.width as usize).min(width - x0);
    let region_h = (region.height as usize).min(k.height as usize - y0);
    let render_row = |row_index: usize, row: &mut [u16]| {
        let v = y0 + row_index;
        for (col, out) in row.iter_mut().enumerate() {
            let u = x0 + col;
            let mut sum = 0.0;
            for sj in 0..n {
                for si in 0..n {
                    let du = (f64::from(si) + 0.5) / f64::from(n) - 0.5;
                    let dv = (f64::from(sj) + 0.5) / f64::from(n) - 0.5;
                    sum += frame.sample(u as f64 + du, v as f64 + dv, n);
                }
            }
            let mut signal = sum / f64::from(n * n);
            if let Some(key) = noise_key {
                let pixel_key = key.wrapping_mul(0x9E37_79B9_7F4A_7C15)
                    ^ side_key.wrapping_mul(0xBF58_476D)
                    ^ ((v * width + u) as u64).wrapping_mul(0x94D0_49BB_1331_11EB)
                    ^ scene.seed;
                let electrons = signal.clamp(0.0, 1.5) * scene.sensor.full_well_e;
                let sigma = (electrons + scene.sensor.read_noise_e.powi(2)).sqrt();
                signal =
                    (electrons + sigma * normal_from_key(pixel_key)) / scene.sensor.full_well_e;
            }
            *out = (signal * full_scale).round().clamp(0.0, full_scale) as u16;
        }
    };
    let mut pixels = vec![0u16; region_w * region_h];
    if region_w == 0 {
        // Nothing to render.
    } else if options.parallel {
        pixels
            .par_chunks_mut(region_w)
            .enumerate()
            .for_each(|(v, row)| render_row(v, row));
    } else {
        pixels
            .chunks_mut(region_w)
            .enumerate()
            .for_each(|(v, row)| render_row(v, row));
    }
    GreyImage {
        width: region_w,
        height: region_h,
        bits: scene.camera.bits,
        pixels,
    }
}

impl Frame<'_> {
    /// Linear signal (fraction of full scale) of the ray through (u, v).
    fn sample(&self, u: f64, v: f64, samples_per_axis: u32) -> f64 {
        let world = self.world;
        let k = world.head.camera;
        let ray_camera = k.ray_at_unit_depth(u, v);
        let dir = (self.site_from_camera.rotation * ray_camera).normalize();
        let hit = world.cast(&self.origin, &dir, &self.boxes, MAX_RAY_M);
        let t_hit = hit.as_ref().map_or(f64::INFINITY, |h| h.t);
        let mut signal = 0.0;
        if let Some(crate::world::SurfaceHit {
            t,
            point: p,
            normal,
            body_albedo,
        }) = hit
        {
            let sun = &world.scene.sun;
            let cos_sun = normal.dot(&self.sun).max(0.0);
            let lit = if cos_sun > 0.0 && sun.cast_shadows {
                let start = p + normal * SHADOW_OFFSET_M;
                world
                    .cast(&start, &self.sun, &self.boxes, MAX_RAY_M)
                    .is_none()
            } else {
                cos_sun > 0.0
            };
            let albedo = body_albedo.unwrap_or_else(|| {
                // Anisotropic filtering: the pixel's footprint on the ground is `minor` across
                // the view and `minor / cos` along it; average a few samples along the long axis,
                // each band-limited to the short one, so grazing ground neither aliases nor blurs.
                let cos_view = normal.dot(&dir).abs().max(0.02);
                let minor = t * self.pixel_angle / f64::from(samples_per_axis);
                let along = dir - normal * normal.dot(&dir);
                let along_len = along.norm();
                let n = ((1.0 / cos_view).round() as usize).clamp(1, MAX_TEXTURE_TAPS);
                if n == 1 || along_len < 1e-12 {
                    world.albedo.at(p.x, p.y, minor / cos_view.sqrt())
                } else {
                    let step = along / along_len * (minor / cos_view / n as f64);
                    let footprint = minor.max(minor / cos_view / n as f64);
                    (0..n)
                        .map(|k| {
                            let q = p + step * (k as f64 - 0.5 * (n - 1) as f64);
                            world.albedo.at(q.x, q.y, footprint)
                        })
                        .sum::<f64>()
                        / n as f64
                }
            });
            let irradiance = if lit { cos_sun } else { 0.0 } + sun.ambient;
            signal = world.scene.sensor.exposure * albedo * irradiance;
        }
        for (g, seen) in &self.glows {
            if !seen {
                continue;
            }
            let to = g.position - self.origin;
            let t_g = to.dot(&dir);
            if t_g <= 0.0 || t_g > t_hit + g.radius_m {
                continue;
            }
            let dist = to.norm();
            let sigma =
                ((g.radius_m / dist).powi(2) + (PSF_SIGMA_PX * self.pixel_angle).powi(2)).sqrt();
            let off = (to - dir * t_g).norm() / dist;
            if off > GLOW_REACH_SIGMAS * sigma {
                continue;
            }
            signal += g.brightness * (-0.5 * (off / sigma).powi(2)).exp();
        }
        signal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Scene, TerrainKind};

    fn small_flat() -> World {
        let mut s = Scene::default().with_image_size(64);
        s.terrain.kind = TerrainKind::Flat;
        s.terrain.cell_m = 0.25;
        s.terrain.half_extent_m = 30.0;
        s.rover.present = false;
        s.sensor.noise = false;
        World::new(&s).unwrap()
    }

    #[test]
    fn parallel_and_serial_rendering_give_the_same_bytes() {
        let w = small_flat();
        let a = render(
            &w,
            Side::Left,
            0.1,
            0.4,
            &RenderOptions {
                noise_key: Some(3),
                parallel: true,
            },
        );
        let b = render(
            &w,
            Side::Left,
            0.1,
            0.4,
            &RenderOptions {
                noise_key: Some(3),
                parallel: false,
            },
        );
        assert_eq!(a, b);
    }

    #[test]
    fn a_region_renders_the_same_pixels_as_the_full_frame() {
        let w = small_flat();
        let o = RenderOptions {
            noise_key: Some(5),
            parallel: true,
        };
        let full = render(&w, Side::Right, 0.0, 0.5, &o);
        let rect = PixelRect {
            x: 10,
            y: 20,
            width: 7,
            height: 5,
        };
        let part = render_region(&w, Side::Right, 0.0, 0.5, &o, rect);
        for v in 0..5 {
            for u in 0..7 {
                assert_eq!(part.get(u, v), full.get(10 + u, 20 + v));
            }
        }
    }

    #[test]
    fn sky_is_black_and_ground_is_lit() {
        let w = small_flat();
        // Tilted up by 20°: the top rows see the sky.
        let img = render(&w, Side::Left, 0.0, -0.35, &RenderOptions::default());
        assert_eq!(img.get(32, 0), Some(0));
        let img = render(&w, Side::Left, 0.0, 0.6, &RenderOptions::default());
        assert!(img.get(32, 32) > Some(20), "{:?}", img.get(32, 32));
    }
}
