//! The albedo of the ground (issue 3, item 2): seeded fractal noise, or a grey image (the real
//! Kaguya lunar image by default) mirrored and repeated over the ground at a set scale.
//!
//! Both are band-limited by the pixel footprint the renderer passes in (procedural octaves fade
//! out, the image is read from a mip pyramid), so the far terrain does not alias and stereo
//! matching sees the same texture in both cameras.

use std::path::Path;

use crate::SimError;
use crate::noise::fractal;
use crate::scene::{Scene, TextureKind};

/// The built-in planetary texture: JAXA Kaguya, Apache-2.0 (see `assets/PROVENANCE.md`).
const KAGUYA_PGM: &[u8] = include_bytes!("../assets/kaguya_intensity.pgm");

/// Ground albedo as a function of position in S.
#[derive(Debug, Clone)]
pub enum Albedo {
    /// Fractal noise around a mean.
    Procedural {
        /// Noise seed.
        seed: u64,
        /// Mean albedo.
        mean: f64,
        /// Relative variation.
        contrast: f64,
        /// Longest wavelength, metres.
        longest_m: f64,
    },
    /// A mip pyramid of a grey image, scaled so its mean is `mean`, lifted by a floor and
    /// modulated by the procedural noise (so its black shadows still carry texture).
    Image {
        /// Mean albedo.
        mean: f64,
        /// Fraction of the mean albedo where the image is black.
        floor: f64,
        /// Procedural modulation seed.
        seed: u64,
        /// Procedural modulation depth.
        contrast: f64,
        /// Longest procedural wavelength, metres.
        longest_m: f64,
        /// Level 0 is the image; each next level halves it.
        levels: Vec<MipImage>,
        /// Metres per level-0 pixel on the ground.
        m_per_px: f64,
        /// Albedo per unit of image value.
        gain: f64,
    },
}

/// One level of an image pyramid, values 0..1.
#[derive(Debug, Clone)]
pub struct MipImage {
    width: usize,
    height: usize,
    values: Vec<f32>,
}

impl MipImage {
    fn get(&self, i: i64, j: i64) -> f64 {
        // Mirrored repeat: no seams where the tiles meet.
        let mirror = |k: i64, n: usize| {
            let n = n as i64;
            let p = k.rem_euclid(2 * n);
            (if p < n { p } else { 2 * n - 1 - p }) as usize
        };
        f64::from(self.values[mirror(j, self.height) * self.width + mirror(i, self.width)])
    }

    fn bilinear(&self, x: f64, y: f64) -> f64 {
        // Pixel centres at integer + 0.5.
        let (x, y) = (x - 0.5, y - 0.5);
        let (fx, fy) = (crate::noise::fast_floor(x), crate::noise::fast_floor(y));
        let (i, j) = (fx as i64, fy as i64);
        let (u, v) = (x - fx, y - fy);
        let top = self.get(i, j) * (1.0 - u) + self.get(i + 1, j) * u;
        let bottom = self.get(i, j + 1) * (1.0 - u) + self.get(i + 1, j + 1) * u;
        top * (1.0 - v) + bottom * v
    }

    fn half(&self) -> MipImage {
        let (w, h) = (self.width.div_ceil(2), self.height.div_ceil(2));
        let mut values = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                let (i2, j2) = (2 * i as i64, 2 * j as i64);
                let s = self.get(i2, j2)
                    + self.get(i2 + 1, j2)
                    + self.get(i2, j2 + 1)
                    + self.get(i2 + 1, j2 + 1);
                values.push((0.25 * s) as f32);
            }
        }
        MipImage {
            width: w,
            height: h,
            values,
        }
    }
}

impl Albedo {
    /// The albedo a scene describes (loads the image if it names one).
    pub fn from_scene(scene: &Scene) -> Result<Albedo, SimError> {
        let t = &scene.texture;
        match t.kind {
            TextureKind::Procedural => Ok(Albedo::Procedural {
                seed: scene.seed.wrapping_mul(0x9E37_79B9) ^ 0xA1BE,
                mean: t.mean_albedo,
                contrast: t.contrast,
                longest_m: t.feature_m,
            }),
            TextureKind::Image => {
                let img = match &t.image_path {
                    Some(path) => load_grey(path)?,
                    None => image::load_from_memory(KAGUYA_PGM)
                        .map_err(|e| SimError::Texture(format!("built-in Kaguya image: {e}")))?
                        .to_luma32f(),
                };
                let (w, h) = (img.width() as usize, img.height() as usize);
                // A planetary photograph is radiance under harsh light (black shadows, glints on
                // sunlit rims); its square root is a tamer albedo map.
                let values: Vec<f32> = img
                    .into_raw()
                    .into_iter()
                    .map(|v| v.max(0.0).sqrt())
                    .collect();
                let mean =
                    values.iter().map(|&v| f64::from(v)).sum::<f64>() / values.len().max(1) as f64;
                if mean.is_nan() || mean <= 0.0 {
                    return Err(SimError::Texture("texture image is black: mean 0".into()));
                }
                let mut levels = vec![MipImage {
                    width: w,
                    height: h,
                    values,
                }];
                while let Some(last) = levels.last() {
                    if last.width <= 1 && last.height <= 1 {
                        break;
                    }
                    let next = last.half();
                    levels.push(next);
                }
                Ok(Albedo::Image {
                    mean: t.mean_albedo,
                    floor: t.image_floor,
                    seed: scene.seed.wrapping_mul(0x9E37_79B9) ^ 0xA1BE,
                    contrast: t.contrast,
                    longest_m: t.feature_m,
                    levels,
                    m_per_px: t.image_m_per_px,
                    gain: t.mean_albedo / mean,
                })
            }
        }
    }

    /// Albedo at (x, y) in S, averaged over a footprint of about `footprint_m` metres.
    pub fn at(&self, x: f64, y: f64, footprint_m: f64) -> f64 {
        match self {
            Albedo::Procedural {
                seed,
                mean,
                contrast,
                longest_m,
            } => (mean * modulation(*seed, x, y, *longest_m, *contrast, footprint_m)).max(0.0),
            Albedo::Image {
                mean,
                floor,
                seed,
                contrast,
                longest_m,
                levels,
                m_per_px,
                gain,
            } => {
                let level = (footprint_m / m_per_px)
                    .max(1.0)
                    .log2()
                    .min((levels.len() - 1) as f64);
                let l0 = level.floor() as usize;
                let l1 = (l0 + 1).min(levels.len() - 1);
                let frac = level - l0 as f64;
                let sample = |l: usize| {
                    let s = (1u64 << l) as f64 * m_per_px;
                    // Image rows run towards −y so the picture is upright seen from above.
                    levels[l].bilinear(x / s, -y / s)
                };
                let v = sample(l0) * (1.0 - frac) + sample(l1) * frac;
                let lifted = floor * mean + (1.0 - floor) * gain * v;
                (lifted * modulation(*seed, x, y, *longest_m, *contrast, footprint_m)).max(0.0)
            }
        }
    }
}

/// Longest wavelength of the fine regolith grain, metres.
const GRAIN_LONGEST_M: f64 = 0.25;
/// Shortest wavelength of any procedural texture, metres.
const GRAIN_SHORTEST_M: f64 = 0.003;
/// Depth of the grain modulation.
const GRAIN_DEPTH: f64 = 0.35;

/// The procedural albedo factor around 1: large patches (fBm from `longest_m`, depth
/// `contrast`) times a fine grain of equal-amplitude octaves from 25 cm to 3 mm, so stereo
/// matching finds texture at every range; both band-limited by the footprint.
fn modulation(seed: u64, x: f64, y: f64, longest_m: f64, contrast: f64, footprint_m: f64) -> f64 {
    let patches = fractal(seed, x, y, longest_m, GRAIN_LONGEST_M, 0.7, footprint_m);
    let grain = fractal(
        seed ^ 0x6A09_E667,
        x,
        y,
        GRAIN_LONGEST_M,
        GRAIN_SHORTEST_M,
        1.0,
        footprint_m,
    );
    // fBm values concentrate near zero; the gains bring them to about ±1.
    (1.0 + contrast * (3.0 * patches).clamp(-1.0, 1.0))
        * (1.0 + GRAIN_DEPTH * (3.0 * grain).clamp(-1.0, 1.0))
}

fn load_grey(path: &Path) -> Result<image::ImageBuffer<image::Luma<f32>, Vec<f32>>, SimError> {
    let img =
        image::open(path).map_err(|e| SimError::Texture(format!("{}: {e}", path.display())))?;
    Ok(img.to_luma32f())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kaguya_texture_loads_with_the_configured_mean() {
        let mut s = Scene::default();
        s.texture.kind = TextureKind::Image;
        let a = Albedo::from_scene(&s).unwrap();
        let n = 100;
        let mut sum = 0.0;
        for j in 0..n {
            for i in 0..n {
                sum += a.at(i as f64 * 0.2, j as f64 * 0.2, 0.01);
            }
        }
        let mean = sum / (n * n) as f64;
        assert!((mean - 0.25).abs() < 0.05, "{mean}");
    }

    #[test]
    fn procedural_albedo_is_band_limited_by_the_footprint() {
        let a = Albedo::from_scene(&Scene::default()).unwrap();
        let var = |fp: f64| {
            let xs: Vec<f64> = (0..2000)
                .map(|k| a.at(k as f64 * 0.0031, 0.7, fp))
                .collect();
            let m = xs.iter().sum::<f64>() / xs.len() as f64;
            xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64
        };
        assert!(
            var(0.5) < var(0.001),
            "a large footprint must smooth the texture"
        );
    }
}
