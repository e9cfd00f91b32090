//! Writes a survey directory (DESIGN section 8) from the archive: every stereo pair of a survey
//! whose left and right images both arrived, decoded from the lander's codec into grey PNGs, and
//! `survey.json` with the encoder readings from the manifests. The offline `ground calibrate`,
//! `dem` and `plan` commands then run on downlinked data exactly as on a simulated survey.
//!
//! The camera intrinsics, baseline and head height are not downlinked (they are known before
//! launch); the caller passes them as a [`SurveyGeometry`].

use std::collections::BTreeMap;
use std::path::Path;

use rayon::prelude::*;

use super::{Archive, ArchiveError, ImageRecord, ImageState};
use formats::head::CameraIntrinsics;
use formats::image::GreyImage;
use formats::survey::{SURVEY_FORMAT, Survey, SurveyFile, SurveyPair};

/// What the survey file says about the head that the images do not carry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurveyGeometry {
    /// The intrinsics both cameras share (calibrated before launch).
    pub camera: CameraIntrinsics,
    /// Distance between the camera centres, metres.
    pub baseline_m: f64,
    /// Height of the head above the site origin, metres.
    pub head_height_m: f64,
}

/// Decodes an archived image's bytes into a grey image, by the codec its manifest names.
pub fn decode_image(record: &ImageRecord, bytes: &[u8]) -> Result<GreyImage, ArchiveError> {
    let m = &record.manifest;
    let id = m.image_id;
    let (w, h) = (m.width as usize, m.height as usize);
    let bad = |why: String| ArchiveError::Export(format!("image {id}: {why}"));
    let pixels: Vec<u16> = match m.codec.as_str() {
        "Lossless" => {
            let (header, _) = protocol::codec::ImageHeader::parse(bytes)
                .map_err(|e| bad(format!("codec header: {e}")))?;
            if (header.width(), header.height(), header.bits()) != (w, h, m.bits) {
                return Err(bad(format!(
                    "codec stream is {}×{} at {} bits, the manifest says {w}×{h} at {} bits",
                    header.width(),
                    header.height(),
                    header.bits(),
                    m.bits
                )));
            }
            let mut out = vec![0u16; header.pixel_count()];
            protocol::codec::decode(bytes, &mut out).map_err(|e| bad(format!("decode: {e}")))?;
            out
        }
        "Uncompressed" if m.bits <= 8 && bytes.len() == w * h => {
            bytes.iter().map(|&b| u16::from(b)).collect()
        }
        "Uncompressed" if m.bits > 8 && bytes.len() == 2 * w * h => bytes
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]))
            .collect(),
        other => {
            return Err(bad(format!(
                "{} bytes in codec {other:?} do not make a {w}×{h} image at {} bits",
                bytes.len(),
                m.bits
            )));
        }
    };
    GreyImage::from_pixels(w, h, m.bits, pixels).map_err(|e| bad(e.to_string()))
}

/// Writes the survey directory `out` from every complete survey pair in `archive` and returns
/// the survey file written. Pairs missing an image, and captures outside a survey (no ring and
/// segment), are left out; an archive without one complete survey pair is an error.
pub fn export_survey(
    archive: &Archive,
    geometry: &SurveyGeometry,
    out: &Path,
) -> Result<SurveyFile, ArchiveError> {
    std::fs::create_dir_all(out).map_err(|source| ArchiveError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let mut by_pair: BTreeMap<u32, [Option<ImageRecord>; 2]> = BTreeMap::new();
    for record in archive.images()? {
        let m = &record.manifest;
        if matches!(record.state, ImageState::Receiving { .. })
            || m.ring.is_none()
            || m.segment.is_none()
        {
            continue;
        }
        let side = match m.camera.as_str() {
            "left" => 0,
            "right" => 1,
            _ => continue,
        };
        let pair_id = m.pair_id;
        by_pair.entry(pair_id).or_default()[side] = Some(record);
    }
    let complete: Vec<(u32, ImageRecord, ImageRecord)> = by_pair
        .into_iter()
        .filter_map(|(id, [l, r])| Some((id, l?, r?)))
        .collect();
    if complete.is_empty() {
        return Err(ArchiveError::Export(
            "the archive holds no survey pair with both images complete".into(),
        ));
    }
    let mut jobs = Vec::with_capacity(complete.len() * 2);
    for (pair_id, left, right) in &complete {
        for (record, side) in [(left, "left"), (right, "right")] {
            let bytes = archive.image_bytes(record.manifest.image_id)?;
            jobs.push((format!("pair_{pair_id:04}_{side}.png"), record, bytes));
        }
    }
    let cam = geometry.camera;
    jobs.par_iter()
        .map(|(name, record, bytes)| {
            let image = decode_image(record, bytes)?;
            if (image.width, image.height) != (cam.width as usize, cam.height as usize) {
                return Err(ArchiveError::Export(format!(
                    "image {} is {}×{}, the survey camera is {}×{}",
                    record.manifest.image_id, image.width, image.height, cam.width, cam.height
                )));
            }
            image
                .save_png(&out.join(name))
                .map_err(|e| ArchiveError::Export(e.to_string()))
        })
        .collect::<Result<Vec<()>, ArchiveError>>()?;
    let pairs = complete
        .iter()
        .map(|(pair_id, left, _)| {
            let m = &left.manifest;
            SurveyPair {
                id: pair_id.to_string(),
                ring: m.ring.unwrap_or_default(),
                segment: m.segment.unwrap_or_default(),
                pan_rad: m.pan_rad,
                tilt_rad: m.tilt_rad,
                pan_commanded_rad: m.pan_commanded_rad,
                tilt_commanded_rad: m.tilt_commanded_rad,
                time_s: m.mission_time_s,
                left: format!("pair_{pair_id:04}_left.png"),
                right: format!("pair_{pair_id:04}_right.png"),
            }
        })
        .collect();
    let file = SurveyFile {
        format: SURVEY_FORMAT.to_string(),
        camera: cam,
        baseline_m: geometry.baseline_m,
        head_height_m: geometry.head_height_m,
        pairs,
    };
    Survey::write(out, &file).map_err(|e| ArchiveError::Export(e.to_string()))?;
    Ok(file)
}
