//! The survey directory (DESIGN section 8): what the archive holds after a downlink and what
//! `sim-hw` writes. `survey.json` describes the camera and every stereo pair with its encoder
//! readings; the pair's left and right images are grey PNG files beside it.
//!
//! [`Survey::load`] parses and checks the whole directory up front (format version, the files
//! every pair names, image sizes on load), so a later stage never meets a half-valid survey.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Deserializer, Serialize};

use crate::head::CameraIntrinsics;
use crate::image::{GreyImage, ImageError};

/// The `format` string of the survey file this module reads and writes.
pub const SURVEY_FORMAT: &str = "robust-survey/1";

/// The survey file's name inside a survey directory.
pub const SURVEY_FILE: &str = "survey.json";

/// Why a survey directory cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SurveyError {
    /// `survey.json` could not be read.
    #[error("cannot read {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `survey.json` is not valid JSON of the survey format.
    #[error("{path} is not a valid survey file")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        source: serde_json::Error,
    },
    /// The file declares a format this reader does not know.
    #[error("{path} has format {found:?}; this reader knows only {SURVEY_FORMAT:?}")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// The format it declares.
        found: String,
    },
    /// The survey names no stereo pair.
    #[error("{path} lists no stereo pairs")]
    NoPairs {
        /// The file.
        path: PathBuf,
    },
    /// A pair names an image file that is not there.
    #[error("pair {pair} names {side} image {path}, which does not exist")]
    MissingImage {
        /// The pair's id.
        pair: String,
        /// "left" or "right".
        side: &'static str,
        /// The missing file.
        path: PathBuf,
    },
    /// Two pairs share an id (compared ignoring ASCII case: the ids name per-pair files, and
    /// some file systems fold case).
    #[error("pair id {0:?} appears twice")]
    DuplicateId(String),
    /// A pair id is not safe as part of a file name (products name per-pair files after it).
    #[error(
        "pair id {id:?} is not a safe file-name part: {why} (allowed: 1 to {MAX_PAIR_ID_LEN} of \
         A-Z a-z 0-9 - _ ., not starting with .)"
    )]
    UnsafeId {
        /// The id as found.
        id: String,
        /// What is wrong with it.
        why: &'static str,
    },
    /// A number in the file is out of its physical range.
    #[error("{field} = {value} is out of range ({why})")]
    OutOfRange {
        /// The field, with the pair id where it belongs to one.
        field: String,
        /// The value found.
        value: f64,
        /// What the range is.
        why: &'static str,
    },
    /// An image could not be read.
    #[error(transparent)]
    Image(#[from] ImageError),
    /// An image does not have the camera's size.
    #[error(
        "{path} is {width} × {height}, the survey's camera is {camera_width} × {camera_height}"
    )]
    ImageSize {
        /// The image file.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The camera's width.
        camera_width: u32,
        /// The camera's height.
        camera_height: u32,
    },
    /// The survey file could not be written.
    #[error("cannot write {path}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Longest pair id accepted, characters.
pub const MAX_PAIR_ID_LEN: usize = 64;

/// Checks that a pair id can be part of a file name on any common file system: 1 to
/// [`MAX_PAIR_ID_LEN`] ASCII letters, digits, `-`, `_` or `.`, not starting with `.` (no path
/// separators, no `..`, no hidden files, no control or shell characters).
pub fn check_pair_id(id: &str) -> Result<(), SurveyError> {
    let bad = |why| {
        Err(SurveyError::UnsafeId {
            id: id.to_string(),
            why,
        })
    };
    if id.is_empty() {
        return bad("it is empty");
    }
    if id.len() > MAX_PAIR_ID_LEN {
        return bad("it is too long");
    }
    if id.starts_with('.') {
        return bad("it starts with a dot");
    }
    if !id
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
    {
        return bad("it holds a character other than a letter, digit, -, _ or .");
    }
    Ok(())
}

/// One stereo pair of the survey, as `survey.json` lists it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurveyPair {
    /// The pair's id, unique in the survey (a number or a string in the file).
    #[serde(deserialize_with = "id_from_number_or_string")]
    pub id: String,
    /// Tilt ring index, 0 the ring nearest the lander.
    pub ring: u32,
    /// Pan segment index within the ring.
    pub segment: u32,
    /// Pan encoder reading at capture, radians.
    pub pan_rad: f64,
    /// Tilt encoder reading at capture, radians.
    pub tilt_rad: f64,
    /// Commanded pan, radians.
    pub pan_commanded_rad: f64,
    /// Commanded tilt, radians.
    pub tilt_commanded_rad: f64,
    /// Mission time of the capture, seconds.
    pub time_s: f64,
    /// Left image file name, relative to the survey directory.
    pub left: String,
    /// Right image file name, relative to the survey directory.
    pub right: String,
}

/// `survey.json` as written on disk.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SurveyFile {
    /// Always [`SURVEY_FORMAT`].
    pub format: String,
    /// The intrinsics both cameras share.
    pub camera: CameraIntrinsics,
    /// Distance between the camera centres, metres.
    pub baseline_m: f64,
    /// Height of the head above the site origin, metres (DESIGN section 3).
    pub head_height_m: f64,
    /// Every stereo pair, in capture order.
    pub pairs: Vec<SurveyPair>,
}

/// A checked survey directory.
#[derive(Clone, Debug)]
pub struct Survey {
    /// The directory holding `survey.json` and the images.
    pub dir: PathBuf,
    /// The parsed survey file.
    pub file: SurveyFile,
}

fn id_from_number_or_string<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Id {
        Number(u64),
        Text(String),
    }
    Ok(match Id::deserialize(d)? {
        Id::Number(n) => n.to_string(),
        Id::Text(s) => s,
    })
}

impl Survey {
    /// Reads `DIR/survey.json` and checks it: known format, at least one pair, ids safe for file
    /// names ([`check_pair_id`]) and unique (ignoring ASCII case), physical ranges, and that every
    /// named image file exists.
    pub fn load(dir: &Path) -> Result<Self, SurveyError> {
        let path = dir.join(SURVEY_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| SurveyError::Io {
            path: path.clone(),
            source,
        })?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|source| SurveyError::Parse {
                path: path.clone(),
                source,
            })?;
        let found = value.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if found != SURVEY_FORMAT {
            return Err(SurveyError::UnknownFormat {
                path,
                found: found.to_string(),
            });
        }
        let file: SurveyFile =
            serde_json::from_value(value).map_err(|source| SurveyError::Parse {
                path: path.clone(),
                source,
            })?;
        file.check(dir, &path)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            file,
        })
    }

    /// The pairs, in capture order.
    pub fn pairs(&self) -> &[SurveyPair] {
        &self.file.pairs
    }

    /// The camera intrinsics.
    pub fn camera(&self) -> &CameraIntrinsics {
        &self.file.camera
    }

    /// The pair with id `id`.
    pub fn pair(&self, id: &str) -> Option<&SurveyPair> {
        self.file.pairs.iter().find(|p| p.id == id)
    }

    /// Loads a pair's left and right images, checking they have the camera's size.
    pub fn load_images(&self, pair: &SurveyPair) -> Result<(GreyImage, GreyImage), SurveyError> {
        Ok((self.load_image(&pair.left)?, self.load_image(&pair.right)?))
    }

    fn load_image(&self, name: &str) -> Result<GreyImage, SurveyError> {
        let path = self.dir.join(name);
        let img = GreyImage::load(&path)?;
        let cam = &self.file.camera;
        if img.width != cam.width as usize || img.height != cam.height as usize {
            return Err(SurveyError::ImageSize {
                path,
                width: img.width,
                height: img.height,
                camera_width: cam.width,
                camera_height: cam.height,
            });
        }
        Ok(img)
    }

    /// Writes `file` as `DIR/survey.json` (the images are the caller's to write beside it).
    pub fn write(dir: &Path, file: &SurveyFile) -> Result<(), SurveyError> {
        let path = dir.join(SURVEY_FILE);
        let text = serde_json::to_string_pretty(file).map_err(|source| SurveyError::Parse {
            path: path.clone(),
            source,
        })?;
        std::fs::write(&path, text).map_err(|source| SurveyError::Write { path, source })
    }
}

impl SurveyFile {
    fn check(&self, dir: &Path, path: &Path) -> Result<(), SurveyError> {
        if self.pairs.is_empty() {
            return Err(SurveyError::NoPairs {
                path: path.to_path_buf(),
            });
        }
        let positive = |field: &str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(SurveyError::OutOfRange {
                    field: field.to_string(),
                    value,
                    why: "must be a positive number",
                })
            }
        };
        positive("baseline_m", self.baseline_m)?;
        positive("camera.fx", self.camera.fx)?;
        positive("camera.fy", self.camera.fy)?;
        positive("camera.width", f64::from(self.camera.width))?;
        positive("camera.height", f64::from(self.camera.height))?;
        if !self.head_height_m.is_finite() {
            return Err(SurveyError::OutOfRange {
                field: "head_height_m".into(),
                value: self.head_height_m,
                why: "must be a finite number",
            });
        }
        let mut seen = std::collections::HashSet::new();
        for pair in &self.pairs {
            check_pair_id(&pair.id)?;
            if !seen.insert(pair.id.to_ascii_lowercase()) {
                return Err(SurveyError::DuplicateId(pair.id.clone()));
            }
            for (name, value) in [
                ("pan_rad", pair.pan_rad),
                ("tilt_rad", pair.tilt_rad),
                ("pan_commanded_rad", pair.pan_commanded_rad),
                ("tilt_commanded_rad", pair.tilt_commanded_rad),
            ] {
                if !value.is_finite() || value.abs() > 2.0 * std::f64::consts::PI {
                    return Err(SurveyError::OutOfRange {
                        field: format!("pairs[{}].{name}", pair.id),
                        value,
                        why: "an angle within ±2π rad",
                    });
                }
            }
            for (side, name) in [("left", &pair.left), ("right", &pair.right)] {
                let image = dir.join(name);
                if !image.is_file() {
                    return Err(SurveyError::MissingImage {
                        pair: pair.id.clone(),
                        side,
                        path: image,
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_survey(dir: &Path, format: &str, pairs: &str) {
        let text = format!(
            r#"{{"format": "{format}",
                "camera": {{"width": 4, "height": 3, "fx": 10.0, "fy": 10.0, "cx": 1.5, "cy": 1.0}},
                "baseline_m": 0.5, "head_height_m": 1.5, "pairs": [{pairs}]}}"#
        );
        std::fs::write(dir.join(SURVEY_FILE), text).unwrap();
    }

    fn pair(id: &str) -> String {
        format!(
            r#"{{"id": {id}, "ring": 0, "segment": 1, "pan_rad": 0.1, "tilt_rad": 0.5,
                "pan_commanded_rad": 0.1, "tilt_commanded_rad": 0.5, "time_s": 12.0,
                "left": "l.png", "right": "r.png"}}"#
        )
    }

    fn write_images(dir: &Path, width: usize) {
        for name in ["l.png", "r.png"] {
            GreyImage::zeros(width, 3, 8)
                .save_png(&dir.join(name))
                .unwrap();
        }
    }

    #[test]
    fn loads_a_valid_survey_and_its_images() {
        let dir = tempfile::tempdir().unwrap();
        write_survey(dir.path(), SURVEY_FORMAT, &pair("7"));
        write_images(dir.path(), 4);
        let survey = Survey::load(dir.path()).unwrap();
        assert_eq!(survey.pairs().len(), 1);
        assert_eq!(survey.pairs()[0].id, "7");
        assert_eq!(survey.camera().width, 4);
        let (l, r) = survey.load_images(&survey.pairs()[0]).unwrap();
        assert_eq!((l.width, r.height), (4, 3));
    }

    #[test]
    fn rejects_unknown_format_version_by_name() {
        let dir = tempfile::tempdir().unwrap();
        write_survey(dir.path(), "robust-survey/9", &pair("1"));
        let err = Survey::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("robust-survey/9"), "{err}");
    }

    #[test]
    fn missing_image_names_pair_and_file() {
        let dir = tempfile::tempdir().unwrap();
        write_survey(dir.path(), SURVEY_FORMAT, &pair("\"a\""));
        let err = Survey::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("pair a") && err.contains("l.png"), "{err}");
    }

    #[test]
    fn rejects_duplicate_ids_and_wrong_image_size() {
        let dir = tempfile::tempdir().unwrap();
        write_images(dir.path(), 4);
        write_survey(
            dir.path(),
            SURVEY_FORMAT,
            &format!("{},{}", pair("1"), pair("1")),
        );
        assert!(matches!(
            Survey::load(dir.path()),
            Err(SurveyError::DuplicateId(_))
        ));
        write_survey(dir.path(), SURVEY_FORMAT, &pair("1"));
        write_images(dir.path(), 5);
        let survey = Survey::load(dir.path()).unwrap();
        let err = survey.load_images(&survey.pairs()[0]).unwrap_err();
        assert!(matches!(err, SurveyError::ImageSize { width: 5, .. }));
    }

    #[test]
    fn ids_unsafe_for_file_names_are_rejected_naming_the_id() {
        let dir = tempfile::tempdir().unwrap();
        write_images(dir.path(), 4);
        for id in [
            r#""../x""#,
            r#""a/b""#,
            r#""""#,
            r#"".hidden""#,
            r#""a b""#,
            r#""a\b""#,
            r#""é""#,
        ] {
            write_survey(dir.path(), SURVEY_FORMAT, &pair(id));
            let err = Survey::load(dir.path()).unwrap_err();
            assert!(matches!(err, SurveyError::UnsafeId { .. }), "{id}: {err}");
            let shown: String = serde_json::from_str(id).unwrap();
            assert!(err.to_string().contains(&format!("{shown:?}")), "{err}");
        }
        let long = format!("\"{}\"", "a".repeat(MAX_PAIR_ID_LEN + 1));
        write_survey(dir.path(), SURVEY_FORMAT, &pair(&long));
        let err = Survey::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("too long"), "{err}");
        // Ids differing only in case would name the same file on a case-folding file system.
        write_survey(
            dir.path(),
            SURVEY_FORMAT,
            &format!("{},{}", pair(r#""Ring0.a""#), pair(r#""ring0.A""#)),
        );
        let err = Survey::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("ring0.A") && err.contains("twice"), "{err}");
        // Numbers, letters, - _ . are fine.
        write_survey(
            dir.path(),
            SURVEY_FORMAT,
            &format!("{},{}", pair("12"), pair(r#""r1-s2_v.3""#)),
        );
        assert_eq!(Survey::load(dir.path()).unwrap().pairs().len(), 2);
    }

    #[test]
    fn missing_directory_is_a_clear_error() {
        let err = Survey::load(Path::new("/nonexistent/survey")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/survey/survey.json"));
    }
}
