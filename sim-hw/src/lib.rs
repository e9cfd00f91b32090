//! Simulated ROBUST hardware and planetary site (issue 3): the ground truth every vision and
//! planning result is judged by, and the hardware the flight software runs against.
//!
//! Everything lives in the site frame S of DESIGN section 3, built from the *true* (landing-
//! perturbed) head parameters, so products compare with the truth without any alignment.
//!
//! # Library API
//!
//! - [`Scene`]: the whole scene as TOML (`Scene::default()` is the paper's geometry,
//!   [`Scene::preset`]`("calibration")` the paper's synthetic calibration experiment,
//!   [`Scene::load`], [`Scene::from_toml`], [`Scene::with_image_size`] for small test images).
//! - [`World`]: terrain ([`Heightfield`]), albedo, the true head ([`HeadModel`]), the rover
//!   ([`RoverSim`]) and test markers ([`Glow`]); truth queries: [`World::true_height`],
//!   [`World::true_dem`] (north-up grid, as the DEM files), [`World::visible_in`],
//!   [`World::visible_from_head`], [`World::line_of_sight`], rover pose and LED positions in S via
//!   [`RoverSim::pose`] and [`RoverSim::leds_in_site`].
//! - Head model: [`HeadModel::site_from_left`], [`HeadModel::site_from_right`],
//!   [`HeadModel::project`], `left_from_right`, [`CameraIntrinsics`], and
//!   [`HeadModel::calibration_json`] (the `robust-calibration/1` fields), all from `formats::head`;
//!   [`head::true_head`] and [`head::nominal_head`] build them from a scene.
//! - Rendering: [`render`] one camera or [`render_pair`] both at true (pan, tilt) into a
//!   [`GreyImage`].
//! - Survey: [`SurveyPlan::from_scene`] (rings and segments) and [`write_survey`], which writes
//!   `survey.json`, the PNGs, `truth.json`, `nominal.json`, `truth_dem.tif` and `truth_dem.json`
//!   (DESIGN section 8).
//! - Devices: [`PanTiltSim`] (slew, settle, encoders, pointing error, faults), [`RoverSim`]
//!   (drive, slip, gravity-model pose, LEDs, tether), [`LinkEmulator`] (bandwidth, latency, loss,
//!   bit errors, duplication, reordering, outages, in simulated time) and [`relay`] (the same
//!   emulator between TCP sockets).
//! - [`hardware`]: one [`hardware::SimHardware`] that implements every `hal` trait on a shared
//!   simulated world in simulated time.
//! - [`device_server`]: those devices served over the device wire to the lander firmware on the
//!   emulated board (issue 15).
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

pub mod device_server;
pub mod hardware;
pub mod head;
pub mod heightfield;
pub mod link;
pub mod noise;
pub mod nv_memory;
pub mod pan_tilt;
pub mod qemu_board;
pub mod relay;
pub mod render;
pub mod rover;
pub mod scene;
pub mod survey;
pub mod terrain;
pub mod texture;
pub mod visibility;
pub mod world;

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use formats::image::GreyImage;
pub use head::{CameraIntrinsics, HeadModel, Side, TiltAxis};
pub use heightfield::Heightfield;
pub use link::{LinkChannel, LinkEmulator, LinkStats};
pub use nv_memory::SimNvMemory;
pub use pan_tilt::PanTiltSim;
pub use render::{PixelRect, RenderOptions, render, render_region};
pub use rover::{RoverPose, RoverSim};
pub use scene::Scene;
pub use survey::{SurveyPlan, SurveyPosition, write_survey};
pub use world::{Glow, World};

/// Renders both cameras at true angles (pan, tilt), radians; `capture` keys the sensor noise.
pub fn render_pair(world: &World, pan: f64, tilt: f64, capture: u64) -> (GreyImage, GreyImage) {
    let options = RenderOptions {
        noise_key: Some(capture),
        parallel: true,
    };
    (
        render(world, Side::Left, pan, tilt, &options),
        render(world, Side::Right, pan, tilt, &options),
    )
}

/// Everything that can go wrong in the simulator; each message names the field or file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The scene file is malformed or a value is out of range.
    #[error("scene: {0}")]
    Scene(String),
    /// The terrain could not be built or loaded.
    #[error("terrain: {0}")]
    Terrain(String),
    /// The texture image could not be loaded.
    #[error("texture: {0}")]
    Texture(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// An image or raster could not be encoded.
    #[error("{path}: {what}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        what: String,
    },
    /// A survey image could not be written.
    #[error(transparent)]
    Image(#[from] formats::image::ImageError),
    /// The survey file could not be written.
    #[error(transparent)]
    Survey(#[from] formats::survey::SurveyError),
    /// A calibration file (truth or nominal) could not be made.
    #[error(transparent)]
    Calibration(#[from] formats::head::HeadModelError),
    /// The true DEM could not be written, or a terrain TIFF read.
    #[error(transparent)]
    Dem(#[from] formats::geotiff::DemFileError),
}

/// Independent random streams of one seed, so that changing one part of a scene does not change
/// the random draws of another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RngStream {
    /// Landing perturbation of the head.
    Head,
    /// Craters and rocks.
    Terrain,
    /// Pan-tilt pointing error and encoder noise.
    PanTilt,
    /// Rover slip.
    Rover,
    /// Link faults, downlink.
    Downlink,
    /// Link faults, uplink.
    Uplink,
}

/// The seeded generator of one stream.
pub fn rng_for(seed: u64, stream: RngStream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream as u64 + 1);
    rng
}
