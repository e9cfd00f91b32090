//! ROBUST ground segment (DESIGN section 6): the link daemon and mission archive, and the vision
//! pipeline from survey images to calibration, terrain model and rover path. Each stage is a
//! module with typed inputs and outputs, usable from the CLI on files and from the daemon.
#![warn(missing_docs)]
pub mod archive;
pub mod calib;
pub mod daemon;
pub mod dem;
pub mod dem_raster;
#[cfg(feature = "sim")]
pub mod demo;
pub mod geotiff;
pub mod head;
pub mod image;
pub mod mission;
pub mod plan;
pub mod products;
pub mod rectify;
pub mod stereo;
pub mod survey;
