//! DEM files: a float32 single-band GeoTIFF plus a sibling JSON (DESIGN section 8).
//!
//! `write_dem("DIR/dem.tif", &map)` writes
//! - `DIR/dem.tif`: the heights, one float32 band, uncompressed strips, north-up rows (see
//!   [`crate::dem_raster`]), with the GeoTIFF tags GDAL and rasterio read:
//!   `ModelPixelScaleTag` (33550) = (cell, cell, 0), `ModelTiepointTag` (33922) = raster (0, 0)
//!   → S (x_min, y_max, 0), `GeoKeyDirectoryTag` (34735) declaring a user-defined (local
//!   engineering) model in metres, pixel-is-area, cited as "ROBUST site frame S", and
//!   `GDAL_NODATA` (42113) = ASCII "nan";
//! - `DIR/dem_sigma.tif`: the one-sigma height uncertainty in metres, same geometry and tags, when
//!   the map has one;
//! - `DIR/dem.json`: `{"format": "robust-dem/1", "frame": "S", "cell_m", "origin_m": [x_min,
//!   y_min], "width", "height", "rows": "north-up", "heights": "dem.tif", "sigma":
//!   "dem_sigma.tif" | null, "nodata": "nan", "units": "m"}`.
//!
//! [`read_dem`] needs only the GeoTIFF (so a `truth_dem.tif` written by `sim-hw`'s own writer with
//! the same tags reads as well); when the sibling JSON exists it must carry a format this reader
//! knows, agree with the TIFF's geometry, and its sigma raster is loaded.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;
use tiff::decoder::{Decoder, DecodingResult};
use tiff::encoder::{TiffEncoder, colortype::Gray32Float};
use tiff::tags::Tag;

use crate::dem_raster::{ElevationMap, ElevationMapError, GridGeometry};

/// The DEM metadata format this crate writes and the only one it reads.
pub const DEM_FORMAT: &str = "robust-dem/1";

/// GeoKey values (GeoTIFF 1.1, OGC 19-008r4, section 7).
mod geokey {
    pub const MODEL_TYPE: u16 = 1024;
    pub const RASTER_TYPE: u16 = 1025;
    pub const CITATION: u16 = 1026;
    pub const PROJ_LINEAR_UNITS: u16 = 3076;
    pub const USER_DEFINED: u16 = 32767;
    pub const PIXEL_IS_AREA: u16 = 1;
    pub const PIXEL_IS_POINT: u16 = 2;
    pub const LINEAR_METRE: u16 = 9001;
    pub const ASCII_PARAMS_TAG: u16 = 34737;
}

/// The citation written into the GeoTIFF's GeoAsciiParamsTag ('|' ends a GeoTIFF ASCII param).
const SITE_FRAME_CITATION: &str = "ROBUST site frame S (lander), metres|";

/// Why a DEM file could not be written or read. Every variant names the file.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DemFileError {
    /// The file could not be opened or created.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The TIFF encoder or decoder failed.
    #[error("{path}: not a readable TIFF")]
    Tiff {
        /// The file.
        path: PathBuf,
        /// The TIFF library's reason.
        source: tiff::TiffError,
    },
    /// A GeoTIFF tag this reader needs is missing or malformed.
    #[error("{path}: {what}")]
    Georeferencing {
        /// The file.
        path: PathBuf,
        /// What is missing or wrong.
        what: String,
    },
    /// The raster is not one band of floating-point samples.
    #[error("{path}: a DEM must be one band of float32 (or float64) samples, found {found}")]
    SampleType {
        /// The file.
        path: PathBuf,
        /// What the file holds.
        found: String,
    },
    /// The sibling JSON is not valid JSON or lacks a field.
    #[error("{path}: bad DEM metadata")]
    Metadata {
        /// The JSON file.
        path: PathBuf,
        /// The JSON parser's reason.
        source: serde_json::Error,
    },
    /// The sibling JSON declares a format this reader does not know.
    #[error("{path}: DEM metadata format is {found:?}, this reader knows only {DEM_FORMAT:?}")]
    UnknownFormat {
        /// The JSON file.
        path: PathBuf,
        /// The format it declares.
        found: String,
    },
    /// The sibling JSON and the GeoTIFF disagree.
    #[error("{path}: metadata disagrees with the GeoTIFF: {what}")]
    Mismatch {
        /// The JSON file.
        path: PathBuf,
        /// What differs.
        what: String,
    },
    /// The grid or its samples are not a valid elevation map.
    #[error("{path}")]
    Grid {
        /// The file.
        path: PathBuf,
        /// Why.
        source: ElevationMapError,
    },
}

/// The sibling JSON of a DEM GeoTIFF (`robust-dem/1`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemMetadata {
    /// Always [`DEM_FORMAT`].
    pub format: String,
    /// The frame of the heights and coordinates: "S".
    pub frame: String,
    /// Side of a square cell, metres.
    pub cell_m: f64,
    /// (x_min, y_min) of the grid's outer south-west corner, metres in S.
    pub origin_m: [f64; 2],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row order: "north-up" (row 0 at the largest y).
    pub rows: String,
    /// File name (beside the JSON) of the heights GeoTIFF.
    pub heights: String,
    /// File name (beside the JSON) of the one-sigma height uncertainty GeoTIFF, if any.
    pub sigma: Option<String>,
    /// The nodata value in the rasters: "nan".
    pub nodata: String,
    /// Units of heights and sigma: "m".
    pub units: String,
}

/// The files [`write_dem`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct DemFiles {
    /// The heights GeoTIFF.
    pub heights: PathBuf,
    /// The sigma GeoTIFF, if the map has a sigma raster.
    pub sigma: Option<PathBuf>,
    /// The sibling JSON.
    pub metadata: PathBuf,
}

/// The sibling JSON path of a DEM GeoTIFF: `DIR/name.tif` → `DIR/name.json`.
pub fn metadata_path(tif: &Path) -> PathBuf {
    tif.with_extension("json")
}

/// Writes an elevation map as `tif` (heights), `<stem>_sigma.tif` (if it has sigma) and the
/// sibling JSON.
pub fn write_dem(tif: &Path, dem: &ElevationMap) -> Result<DemFiles, DemFileError> {
    write_raster(tif, dem.grid(), dem.heights())?;
    let stem = tif
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dem".to_owned());
    let sigma_path = match dem.sigma() {
        Some(sigma) => {
            let p = tif.with_file_name(format!("{stem}_sigma.tif"));
            write_raster(&p, dem.grid(), sigma)?;
            Some(p)
        }
        None => None,
    };
    let g = dem.grid();
    let meta = DemMetadata {
        format: DEM_FORMAT.to_owned(),
        frame: "S".to_owned(),
        cell_m: g.cell_m,
        origin_m: [g.x_min, g.y_min],
        width: g.width,
        height: g.height,
        rows: "north-up".to_owned(),
        heights: file_name(tif),
        sigma: sigma_path.as_deref().map(file_name),
        nodata: "nan".to_owned(),
        units: "m".to_owned(),
    };
    let json_path = metadata_path(tif);
    let file = File::create(&json_path).map_err(|source| DemFileError::Io {
        path: json_path.clone(),
        source,
    })?;
    serde_json::to_writer_pretty(BufWriter::new(file), &meta).map_err(|source| {
        DemFileError::Metadata {
            path: json_path.clone(),
            source,
        }
    })?;
    Ok(DemFiles {
        heights: tif.to_owned(),
        sigma: sigma_path,
        metadata: json_path,
    })
}

/// Reads a DEM GeoTIFF, and its sibling JSON and sigma raster when the JSON exists.
pub fn read_dem(tif: &Path) -> Result<ElevationMap, DemFileError> {
    let (grid, heights) = read_raster(tif)?;
    let grid_err = |source| DemFileError::Grid {
        path: tif.to_owned(),
        source,
    };
    let dem = ElevationMap::new(grid, heights).map_err(grid_err)?;
    let json_path = metadata_path(tif);
    if !json_path.exists() {
        return Ok(dem);
    }
    let meta = read_metadata(&json_path)?;
    check_agrees(&json_path, &meta, &grid)?;
    match &meta.sigma {
        Some(name) => {
            let sigma_path = tif.with_file_name(name);
            let (sigma_grid, sigma) = read_raster(&sigma_path)?;
            check_agrees(&sigma_path, &meta, &sigma_grid)?;
            dem.with_sigma(sigma).map_err(grid_err)
        }
        None => Ok(dem),
    }
}

/// Reads and version-checks a DEM sibling JSON.
pub fn read_metadata(path: &Path) -> Result<DemMetadata, DemFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| DemFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    let meta_err = |source| DemFileError::Metadata {
        path: path.to_owned(),
        source,
    };
    // Check the version before the fields, so a future format is named as such, not as a
    // missing field.
    let value: serde_json::Value = serde_json::from_str(&text).map_err(meta_err)?;
    let found = value.get("format").and_then(|f| f.as_str()).unwrap_or("");
    if found != DEM_FORMAT {
        return Err(DemFileError::UnknownFormat {
            path: path.to_owned(),
            found: found.to_owned(),
        });
    }
    let meta: DemMetadata = serde_json::from_value(value).map_err(meta_err)?;
    if meta.frame != "S" || meta.rows != "north-up" {
        return Err(DemFileError::Mismatch {
            path: path.to_owned(),
            what: format!(
                "frame {:?} rows {:?}; this reader knows only frame \"S\", rows \"north-up\"",
                meta.frame, meta.rows
            ),
        });
    }
    Ok(meta)
}

fn check_agrees(path: &Path, meta: &DemMetadata, grid: &GridGeometry) -> Result<(), DemFileError> {
    let tol = 1e-6 * meta.cell_m.abs().max(1e-9);
    let close = |a: f64, b: f64| (a - b).abs() <= tol.max(1e-9 * a.abs().max(b.abs()));
    if meta.width != grid.width
        || meta.height != grid.height
        || !close(meta.cell_m, grid.cell_m)
        || !close(meta.origin_m[0], grid.x_min)
        || !close(meta.origin_m[1], grid.y_min)
    {
        return Err(DemFileError::Mismatch {
            path: path.to_owned(),
            what: format!(
                "JSON says {}x{} cells of {} m at ({}, {}), TIFF says {}x{} cells of {} m at ({}, {})",
                meta.width,
                meta.height,
                meta.cell_m,
                meta.origin_m[0],
                meta.origin_m[1],
                grid.width,
                grid.height,
                grid.cell_m,
                grid.x_min,
                grid.y_min
            ),
        });
    }
    Ok(())
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Writes one float32 raster of the given geometry as a georeferenced GeoTIFF (NaN = nodata).
pub fn write_raster(path: &Path, grid: &GridGeometry, samples: &[f32]) -> Result<(), DemFileError> {
    if samples.len() != grid.len() {
        return Err(DemFileError::Grid {
            path: path.to_owned(),
            source: ElevationMapError::SampleCount {
                raster: "GeoTIFF",
                got: samples.len(),
                width: grid.width,
                height: grid.height,
            },
        });
    }
    let tiff_err = |source| DemFileError::Tiff {
        path: path.to_owned(),
        source,
    };
    let too_big = |_| DemFileError::Georeferencing {
        path: path.to_owned(),
        what: format!("{} x {} is too large for a TIFF", grid.width, grid.height),
    };
    let width = u32::try_from(grid.width).map_err(too_big)?;
    let height = u32::try_from(grid.height).map_err(too_big)?;
    let file = File::create(path).map_err(|source| DemFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut encoder = TiffEncoder::new(BufWriter::new(file)).map_err(tiff_err)?;
    let mut image = encoder
        .new_image::<Gray32Float>(width, height)
        .map_err(tiff_err)?;
    let dir = image.encoder();
    dir.write_tag(
        Tag::ModelPixelScaleTag,
        &[grid.cell_m, grid.cell_m, 0.0][..],
    )
    .map_err(tiff_err)?;
    dir.write_tag(
        Tag::ModelTiepointTag,
        &[0.0, 0.0, 0.0, grid.x_min, grid.y_max(), 0.0][..],
    )
    .map_err(tiff_err)?;
    let citation_len = SITE_FRAME_CITATION.len() as u16;
    let keys: [u16; 20] = [
        1,
        1,
        0,
        4, // directory version, key revision 1.0, four keys
        geokey::MODEL_TYPE,
        0,
        1,
        geokey::USER_DEFINED,
        geokey::RASTER_TYPE,
        0,
        1,
        geokey::PIXEL_IS_AREA,
        geokey::CITATION,
        geokey::ASCII_PARAMS_TAG,
        citation_len,
        0,
        geokey::PROJ_LINEAR_UNITS,
        0,
        1,
        geokey::LINEAR_METRE,
    ];
    dir.write_tag(Tag::GeoKeyDirectoryTag, &keys[..])
        .map_err(tiff_err)?;
    dir.write_tag(Tag::GeoAsciiParamsTag, SITE_FRAME_CITATION)
        .map_err(tiff_err)?;
    dir.write_tag(Tag::GdalNodata, "nan").map_err(tiff_err)?;
    image.write_data(samples).map_err(tiff_err)?;
    Ok(())
}

/// Reads one georeferenced float raster: its geometry in S and its samples, north-up row-major,
/// with the declared nodata value (if numeric) turned into NaN.
pub fn read_raster(path: &Path) -> Result<(GridGeometry, Vec<f32>), DemFileError> {
    let tiff_err = |source| DemFileError::Tiff {
        path: path.to_owned(),
        source,
    };
    let geo_err = |what: String| DemFileError::Georeferencing {
        path: path.to_owned(),
        what,
    };
    let file = File::open(path).map_err(|source| DemFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut decoder = Decoder::new(BufReader::new(file)).map_err(tiff_err)?;
    let (width, height) = decoder.dimensions().map_err(tiff_err)?;
    let scale = decoder
        .find_tag(Tag::ModelPixelScaleTag)
        .map_err(tiff_err)?
        .ok_or_else(|| geo_err("no ModelPixelScaleTag (33550): not a GeoTIFF DEM".into()))?
        .into_f64_vec()
        .map_err(tiff_err)?;
    let tiepoint = decoder
        .find_tag(Tag::ModelTiepointTag)
        .map_err(tiff_err)?
        .ok_or_else(|| geo_err("no ModelTiepointTag (33922): not a GeoTIFF DEM".into()))?
        .into_f64_vec()
        .map_err(tiff_err)?;
    if scale.len() < 2 || tiepoint.len() < 6 {
        return Err(geo_err(format!(
            "ModelPixelScaleTag has {} values (needs 3), ModelTiepointTag {} (needs 6)",
            scale.len(),
            tiepoint.len()
        )));
    }
    let (sx, sy) = (scale[0], scale[1]);
    if !(sx > 0.0 && sy > 0.0 && sx.is_finite()) {
        return Err(geo_err(format!(
            "pixel scale ({sx}, {sy}) must be positive (north-up rows)"
        )));
    }
    if (sx - sy).abs() > 1e-9 * sx {
        return Err(geo_err(format!(
            "cells must be square, pixel scale is ({sx}, {sy})"
        )));
    }
    let raster_type = match decoder
        .find_tag(Tag::GeoKeyDirectoryTag)
        .map_err(tiff_err)?
    {
        Some(v) => geokey_value(&v.into_u16_vec().map_err(tiff_err)?, geokey::RASTER_TYPE),
        None => None,
    };
    // Raster space → model space: x = X + (i − I)·s, y = Y − (j − J)·s. Pixel-is-point puts
    // integer raster coordinates at cell centres, so the outer corner is half a cell further out.
    let half = if raster_type == Some(geokey::PIXEL_IS_POINT) {
        0.5
    } else {
        0.0
    };
    let (ti, tj, tx, ty) = (tiepoint[0], tiepoint[1], tiepoint[3], tiepoint[4]);
    let x_min = tx - (ti + half) * sx;
    let y_max = ty + (tj + half) * sx;
    let y_min = y_max - f64::from(height) * sx;
    let grid =
        GridGeometry::new(x_min, y_min, sx, width as usize, height as usize).map_err(|source| {
            DemFileError::Grid {
                path: path.to_owned(),
                source,
            }
        })?;
    let nodata = match decoder.find_tag(Tag::GdalNodata).map_err(tiff_err)? {
        Some(v) => v
            .into_string()
            .ok()
            .and_then(|s| s.trim().trim_end_matches('\0').parse::<f64>().ok()),
        None => None,
    };
    let mut samples = float_samples(&mut decoder, path)?;
    if let Some(nd) = nodata.filter(|v| v.is_finite()) {
        let nd = nd as f32;
        samples
            .iter_mut()
            .filter(|z| **z == nd)
            .for_each(|z| *z = f32::NAN);
    }
    Ok((grid, samples))
}

/// Reads a one-band float TIFF (float32 or float64 samples) with or without georeferencing:
/// its width, height and samples, north-up row-major as stored. For rasters whose geometry is
/// given elsewhere (a simulator scene's terrain file); a DEM is read with [`read_dem`].
pub fn read_float_tiff(path: &Path) -> Result<(usize, usize, Vec<f32>), DemFileError> {
    let file = File::open(path).map_err(|source| DemFileError::Io {
        path: path.to_owned(),
        source,
    })?;
    let mut decoder = Decoder::new(BufReader::new(file)).map_err(|source| DemFileError::Tiff {
        path: path.to_owned(),
        source,
    })?;
    let (width, height) = decoder.dimensions().map_err(|source| DemFileError::Tiff {
        path: path.to_owned(),
        source,
    })?;
    let samples = float_samples(&mut decoder, path)?;
    Ok((width as usize, height as usize, samples))
}

/// The decoder's one band of float samples (float64 narrowed to f32), checked to fill the image.
fn float_samples<R: std::io::Read + std::io::Seek>(
    decoder: &mut Decoder<R>,
    path: &Path,
) -> Result<Vec<f32>, DemFileError> {
    let tiff_err = |source| DemFileError::Tiff {
        path: path.to_owned(),
        source,
    };
    let (width, height) = decoder.dimensions().map_err(tiff_err)?;
    let colortype = decoder.colortype().map_err(tiff_err)?;
    let samples = match decoder.read_image().map_err(tiff_err)? {
        DecodingResult::F32(v) => v,
        DecodingResult::F64(v) => v.into_iter().map(|z| z as f32).collect(),
        _ => {
            return Err(DemFileError::SampleType {
                path: path.to_owned(),
                found: format!("{colortype:?} integer samples"),
            });
        }
    };
    if samples.len() != width as usize * height as usize {
        return Err(DemFileError::SampleType {
            path: path.to_owned(),
            found: format!(
                "{colortype:?} ({} samples for {width} x {height})",
                samples.len()
            ),
        });
    }
    Ok(samples)
}

fn geokey_value(dir: &[u16], key: u16) -> Option<u16> {
    let n = usize::from(*dir.get(3)?);
    dir.get(4..4 + 4 * n)?
        .chunks_exact(4)
        .find(|k| k[0] == key && k[1] == 0)
        .map(|k| k[3])
}

#[cfg(test)]
mod tests;
