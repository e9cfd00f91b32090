//! Survey thumbnails: an archived image decoded by its codec and shrunk to [`THUMBNAIL_PX`] on
//! its longer side (box filter), as an 8-bit grey PNG; each made once and kept.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use station::archive::{Archive, decode_image};

/// Longer side of a thumbnail, pixels.
pub const THUMBNAIL_PX: usize = 64;

/// The thumbnails made so far, from the archive in one directory.
pub struct Thumbnails {
    dir: PathBuf,
    made: Mutex<HashMap<u32, Vec<u8>>>,
}

impl Thumbnails {
    /// Thumbnails of the images archived in `dir`.
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
            made: Mutex::new(HashMap::new()),
        }
    }

    /// The PNG of image `image_id`, or why there is none.
    pub fn get(&self, image_id: u32) -> Result<Vec<u8>, String> {
        if let Some(png) = self
            .made
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&image_id)
        {
            return Ok(png.clone());
        }
        let archive = Archive::open(&self.dir).map_err(|e| e.to_string())?;
        let record = archive
            .image(image_id)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| format!("image {image_id} is not in the archive"))?;
        let bytes = archive.image_bytes(image_id).map_err(|e| e.to_string())?;
        let image = decode_image(&record, &bytes).map_err(|e| e.to_string())?;
        let png = shrink(&image);
        self.made
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(image_id, png.clone());
        Ok(png)
    }
}

fn shrink(image: &formats::image::GreyImage) -> Vec<u8> {
    let (w, h) = (image.width.max(1), image.height.max(1));
    let step = w.max(h).div_ceil(THUMBNAIL_PX).max(1);
    let (tw, th) = (w.div_ceil(step), h.div_ceil(step));
    let shift = image.bits.saturating_sub(8);
    let thumb = image::GrayImage::from_fn(tw as u32, th as u32, |c, r| {
        let (mut sum, mut n) = (0u64, 0u64);
        for y in (r as usize * step)..((r as usize + 1) * step).min(h) {
            for x in (c as usize * step)..((c as usize + 1) * step).min(w) {
                if let Some(p) = image.pixels.get(y * w + x) {
                    sum += u64::from(p >> shift);
                    n += 1;
                }
            }
        }
        image::Luma([(sum / n.max(1)).min(255) as u8])
    });
    let mut out = std::io::Cursor::new(Vec::new());
    if thumb.write_to(&mut out, image::ImageFormat::Png).is_err() {
        tracing::warn!("thumbnail PNG encoding failed");
    }
    out.into_inner()
}
