//! ROBUST file formats and the models they carry (DESIGN section 8), shared by the simulator and
//! every ground crate so that each format has one reader and one writer:
//!
//! - [`survey`]: the survey directory (`robust-survey/1`, `survey.json` and the image pairs);
//! - [`head`]: the f64 kinematic head model; [`calibration`]: its file (`robust-calibration/1`);
//! - [`dem_raster`] and [`geotiff`]: the DEM raster and its GeoTIFF reader and writer
//!   (`robust-dem/1`);
//! - [`image`]: the one grey image type;
//! - [`path_file`]: the rover path file (`robust-path/1`) and its records.
#![warn(missing_docs)]
pub mod calibration;
pub mod dem_raster;
pub mod geotiff;
pub mod head;
pub mod image;
pub mod path_file;
pub mod survey;
