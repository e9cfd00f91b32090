//! ROBUST ground vision (DESIGN section 6): from survey images to the head's calibration, rectified
//! pairs, dense disparity, the DEM and its products. Each stage is a module with typed inputs,
//! outputs and errors, used by the `ground` command line on files and by the demo.
#![warn(missing_docs)]
pub mod calib;
pub mod dem;
pub mod products;
pub mod rectify;
pub mod stereo;
