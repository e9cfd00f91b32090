//! The scene file: one TOML document describes a whole simulated site (issue 3, item 1).
//!
//! Every section and field has a default (the paper's geometry, DESIGN section 3), so an empty
//! file is the default scene. Field names carry their unit (`_m`, `_deg`, `_s`, `_bps`, ...).
//! Unknown fields are rejected by serde with the field's name; [`Scene::validate`] rejects values
//! out of range, naming the field as `section.field`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::SimError;

mod load;
mod validate;

pub use load::PRESETS;

/// A whole simulated scene. `Scene::default()` is the paper's setup.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    /// Seed of every random draw (terrain, perturbation, noise, slip, link); same seed, same bytes.
    pub seed: u64,
    /// The two cameras (intrinsics and pixel format).
    pub camera: CameraConfig,
    /// The nominal head geometry.
    pub head: HeadConfig,
    /// Magnitudes of the landing perturbation of the head.
    pub perturbation: PerturbationConfig,
    /// Pan-tilt unit dynamics, encoders and faults.
    pub pan_tilt: PanTiltConfig,
    /// The heightfield.
    pub terrain: TerrainConfig,
    /// The albedo of the ground.
    pub texture: TextureConfig,
    /// The sun.
    pub sun: SunConfig,
    /// Sensor radiometry and noise.
    pub sensor: SensorConfig,
    /// The survey plan: rings and segments.
    pub survey: SurveyConfig,
    /// The rover, its LEDs, slip and faults.
    pub rover: RoverConfig,
    /// The tether.
    pub tether: TetherConfig,
    /// The link emulator.
    pub link: LinkConfig,
}

impl Default for Scene {
    fn default() -> Self {
        Self {
            seed: 1,
            camera: CameraConfig::default(),
            head: HeadConfig::default(),
            perturbation: PerturbationConfig::default(),
            pan_tilt: PanTiltConfig::default(),
            terrain: TerrainConfig::default(),
            texture: TextureConfig::default(),
            sun: SunConfig::default(),
            sensor: SensorConfig::default(),
            survey: SurveyConfig::default(),
            rover: RoverConfig::default(),
            tether: TetherConfig::default(),
            link: LinkConfig::default(),
        }
    }
}

/// Camera intrinsics and pixel format; both cameras are identical.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width, pixels (default 1024).
    pub width: u32,
    /// Image height, pixels (default 1024).
    pub height: u32,
    /// Horizontal field of view, degrees (default 23); square pixels, so fy = fx.
    pub fov_deg: f64,
    /// Bits per pixel: 8 or 12 (default 8).
    pub bits: u8,
    /// Supersampling: rays per pixel along each axis (default 1).
    pub samples_per_axis: u32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 1024,
            height: 1024,
            fov_deg: 23.0,
            bits: 8,
            samples_per_axis: 1,
        }
    }
}

/// Nominal (as designed) head geometry, before the landing perturbation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeadConfig {
    /// Height of the tilt axis above the nominal ground, metres (default 1.5).
    pub height_m: f64,
    /// Distance between the camera centres, metres (default 0.5).
    pub baseline_m: f64,
    /// Distance ahead of the rig at which the toed-in optical axes cross, metres (default 7.7,
    /// which gives the paper's −100…500 px disparity range between 1.9 m and 20 m).
    pub vergence_distance_m: f64,
    /// Rig centre ahead of the tilt axis at encoder zero, metres (default 0.1).
    pub rig_forward_m: f64,
    /// Rig centre above the tilt axis at encoder zero, metres (default 0.1).
    pub rig_up_m: f64,
    /// Nominal tilt axis ahead of the pan axis, metres (default 0.05).
    pub tilt_axis_forward_m: f64,
}

impl Default for HeadConfig {
    fn default() -> Self {
        Self {
            height_m: 1.5,
            baseline_m: 0.5,
            vergence_distance_m: 7.7,
            rig_forward_m: 0.1,
            rig_up_m: 0.1,
            tilt_axis_forward_m: 0.05,
        }
    }
}

/// Magnitudes of the landing perturbation (paper section 2); each is drawn with this exact
/// magnitude in a seeded random direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbationConfig {
    /// Tilt of the tilt-axis direction away from nominal, degrees (default 0.5).
    pub tilt_axis_direction_deg: f64,
    /// Shift of the tilt axis, metres (default 0.005).
    pub tilt_axis_offset_m: f64,
    /// Rotation of the stereo rig on the head, degrees (default 0.5).
    pub mount_rotation_deg: f64,
    /// Shift of the stereo rig on the head, metres (default 0.005).
    pub mount_translation_m: f64,
    /// Rotation of the right camera relative to the left, degrees (default 0.3).
    pub relative_rotation_deg: f64,
    /// Change of the baseline direction (its length stays the baseline), degrees (default 0.3).
    pub relative_translation_deg: f64,
}

impl Default for PerturbationConfig {
    fn default() -> Self {
        Self {
            tilt_axis_direction_deg: 0.5,
            tilt_axis_offset_m: 0.005,
            mount_rotation_deg: 0.5,
            mount_translation_m: 0.005,
            relative_rotation_deg: 0.3,
            relative_translation_deg: 0.3,
        }
    }
}

/// Pan-tilt unit: dynamics, encoders, pointing error and faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PanTiltConfig {
    /// Slew rate of each axis, degrees per second (default 10).
    pub slew_rate_deg_s: f64,
    /// Time to stop vibrating after reaching the target, seconds (default 0.5).
    pub settle_time_s: f64,
    /// Encoder resolution, counts per revolution (default 131072 = 17 bits).
    pub encoder_counts_per_rev: u32,
    /// Standard deviation of encoder reading noise, degrees (default 0.002).
    pub encoder_noise_deg: f64,
    /// Standard deviation of reached minus commanded angle, degrees (default 0.05).
    pub pointing_error_deg: f64,
    /// Smallest pan angle, degrees (default −180).
    pub pan_min_deg: f64,
    /// Largest pan angle, degrees (default 180).
    pub pan_max_deg: f64,
    /// Smallest tilt angle, degrees (default −30).
    pub tilt_min_deg: f64,
    /// Largest tilt angle, degrees (default 90).
    pub tilt_max_deg: f64,
    /// Fault: the motors are stalled (commands are accepted but the head does not move).
    pub fault_stall: bool,
    /// Fault: the encoders are stuck at their reading when the fault was set.
    pub fault_stuck_encoder: bool,
}

impl Default for PanTiltConfig {
    fn default() -> Self {
        Self {
            slew_rate_deg_s: 10.0,
            settle_time_s: 0.5,
            encoder_counts_per_rev: 131_072,
            encoder_noise_deg: 0.002,
            pointing_error_deg: 0.05,
            pan_min_deg: -180.0,
            pan_max_deg: 180.0,
            tilt_min_deg: -30.0,
            tilt_max_deg: 90.0,
            fault_stall: false,
            fault_stuck_encoder: false,
        }
    }
}

/// What the heightfield is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TerrainKind {
    /// Fractal relief with scattered rocks and craters.
    Rocky,
    /// The plane z = 0 (the paper's planar calibration experiment, section 2.3).
    Flat,
    /// Heights from a float32 TIFF (`tiff_path`), `cell_m` apart, centred on the pan axis.
    Tiff,
}

/// The heightfield in S.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TerrainConfig {
    /// rocky, flat or tiff (default rocky).
    pub kind: TerrainKind,
    /// The heightfield covers [−h, h]² around the pan axis, metres (default 24).
    pub half_extent_m: f64,
    /// Grid spacing of the heightfield, metres (default 0.02).
    pub cell_m: f64,
    /// RMS height of the fractal relief, metres (default 0.08).
    pub relief_rms_m: f64,
    /// Longest wavelength of the fractal relief, metres (default 8).
    pub relief_wavelength_m: f64,
    /// Amplitude ratio between successive octaves of the relief, 0..1 (default 0.55).
    pub relief_roughness: f64,
    /// Rocks per square metre (default 3).
    pub rock_density_per_m2: f64,
    /// Smallest rock diameter, metres (default 0.04).
    pub rock_diameter_min_m: f64,
    /// Largest rock diameter, metres (default 1.0).
    pub rock_diameter_max_m: f64,
    /// Exponent of the power-law size distribution N(>D) ∝ D^−k (default 1.7).
    pub rock_size_exponent: f64,
    /// Number of craters (default 6).
    pub crater_count: u32,
    /// Smallest crater radius, metres (default 0.5).
    pub crater_radius_min_m: f64,
    /// Largest crater radius, metres (default 2.5).
    pub crater_radius_max_m: f64,
    /// No rocks or craters closer than this to the pan axis (the lander), metres (default 1.0).
    pub clear_radius_m: f64,
    /// Path of the float32 TIFF for kind = "tiff".
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tiff_path: Option<PathBuf>,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        Self {
            kind: TerrainKind::Rocky,
            half_extent_m: 24.0,
            cell_m: 0.02,
            relief_rms_m: 0.08,
            relief_wavelength_m: 8.0,
            relief_roughness: 0.55,
            rock_density_per_m2: 3.0,
            rock_diameter_min_m: 0.04,
            rock_diameter_max_m: 1.0,
            rock_size_exponent: 1.7,
            crater_count: 6,
            crater_radius_min_m: 0.5,
            crater_radius_max_m: 2.5,
            clear_radius_m: 1.0,
            tiff_path: None,
        }
    }
}

/// Where the albedo comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TextureKind {
    /// Seeded fractal noise.
    Procedural,
    /// A grey image (`image_path`, or the built-in Kaguya lunar image when absent), mirrored and
    /// repeated over the ground; its square root is used (a photograph is radiance under harsh
    /// light, not albedo), lifted by `image_floor`.
    Image,
}

/// The albedo of the ground.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TextureConfig {
    /// procedural or image (default procedural).
    pub kind: TextureKind,
    /// Grey image for kind = "image" (PNG, PGM, TIFF, JPEG); absent = built-in Kaguya image.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub image_path: Option<PathBuf>,
    /// Ground size of one image pixel, metres (default 0.02).
    pub image_m_per_px: f64,
    /// Albedo where the image is black, as a fraction of the mean, 0..1 (default 0.5); the
    /// procedural noise modulates the image too, so its shadows still carry texture.
    pub image_floor: f64,
    /// Mean albedo, 0..1 (default 0.25).
    pub mean_albedo: f64,
    /// Relative albedo variation, 0..1 (default 0.35).
    pub contrast: f64,
    /// Longest wavelength of the procedural albedo, metres (default 2).
    pub feature_m: f64,
}

impl Default for TextureConfig {
    fn default() -> Self {
        Self {
            kind: TextureKind::Procedural,
            image_path: None,
            image_m_per_px: 0.02,
            image_floor: 0.5,
            mean_albedo: 0.25,
            contrast: 0.35,
            feature_m: 2.0,
        }
    }
}

/// The sun.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SunConfig {
    /// Azimuth in S, counter-clockwise from +x, degrees (default 100).
    pub azimuth_deg: f64,
    /// Elevation above the horizon, degrees (default 35).
    pub elevation_deg: f64,
    /// Ambient (sky and terrain) light as a fraction of direct sun, 0..1 (default 0.04).
    pub ambient: f64,
    /// Whether terrain and rover cast shadows (default true).
    pub cast_shadows: bool,
}

impl Default for SunConfig {
    fn default() -> Self {
        Self {
            azimuth_deg: 100.0,
            elevation_deg: 35.0,
            ambient: 0.04,
            cast_shadows: true,
        }
    }
}

/// Sensor radiometry and noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Full-scale fraction per unit of albedo × irradiance (default 2.5).
    pub exposure: f64,
    /// Whether shot and read noise are added (default true).
    pub noise: bool,
    /// Electrons at full scale, for shot noise (default 20000).
    pub full_well_e: f64,
    /// Read noise, electrons RMS (default 15).
    pub read_noise_e: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            exposure: 2.5,
            noise: true,
            full_well_e: 20_000.0,
            read_noise_e: 15.0,
        }
    }
}

/// The survey plan: rings by tilt, segments by pan (paper section 1.2, Fig. 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurveyConfig {
    /// The nearest ground to record, slant range from the cameras, metres (default 1.9).
    pub near_range_m: f64,
    /// The farthest ground to record, metres (default 20).
    pub far_range_m: f64,
    /// Overlap between neighbouring rings, fraction of the field of view (default 0.25).
    pub ring_overlap: f64,
    /// Overlap between neighbouring segments, fraction of the pan footprint (default 0.3).
    pub segment_overlap: f64,
    /// Pan angle of the first segment's centre, degrees (default −90).
    pub pan_min_deg: f64,
    /// Pan angle of the last segment's centre, degrees (default 90).
    pub pan_max_deg: f64,
    /// Explicit (pan, tilt) positions in degrees; when present they replace rings and segments.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pairs_deg: Option<Vec<[f64; 2]>>,
}

impl Default for SurveyConfig {
    fn default() -> Self {
        Self {
            near_range_m: 1.9,
            far_range_m: 20.0,
            ring_overlap: 0.25,
            segment_overlap: 0.3,
            pan_min_deg: -90.0,
            pan_max_deg: 90.0,
            pairs_deg: None,
        }
    }
}

/// The tracked rover (the Nanokhod).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoverConfig {
    /// Whether the rover is in the scene (default true).
    pub present: bool,
    /// Start position x in S, metres (default 3).
    pub start_x_m: f64,
    /// Start position y in S, metres (default −1).
    pub start_y_m: f64,
    /// Start heading, counter-clockwise from +x, degrees (default 0).
    pub start_heading_deg: f64,
    /// Body length along x of R, metres (default 0.34).
    pub length_m: f64,
    /// Body width along y of R, metres (default 0.26).
    pub width_m: f64,
    /// Body height, metres (default 0.12).
    pub height_m: f64,
    /// LED positions in R, metres (default four on the top corners of the payload cab).
    pub leds_m: Vec<[f64; 3]>,
    /// LED radius, metres (default 0.006).
    pub led_radius_m: f64,
    /// LED peak brightness as a fraction of full scale (default 1.5, saturating).
    pub led_brightness: f64,
    /// Straight-drive speed, metres per second (default 0.02).
    pub speed_m_s: f64,
    /// Turn-in-place rate, degrees per second (default 5).
    pub turn_rate_deg_s: f64,
    /// Systematic slip: fraction of commanded distance not travelled (default 0.03).
    pub slip_fraction: f64,
    /// Random slip: standard deviation of the travelled fraction per metre (default 0.01).
    pub slip_random: f64,
    /// Systematic turn slip: fraction of commanded angle not turned (default 0.02).
    pub turn_slip_fraction: f64,
    /// Random heading drift while driving, degrees per square-root metre (default 0.5).
    pub heading_drift_deg: f64,
    /// Fault: the tracks turn but the rover does not move.
    pub fault_stuck: bool,
    /// Fault: indices of LEDs that never light.
    pub dead_leds: Vec<u8>,
}

impl Default for RoverConfig {
    fn default() -> Self {
        Self {
            present: true,
            start_x_m: 3.0,
            start_y_m: -1.0,
            start_heading_deg: 0.0,
            length_m: 0.34,
            width_m: 0.26,
            height_m: 0.12,
            leds_m: vec![
                [0.10, 0.07, 0.126],
                [0.10, -0.07, 0.126],
                [-0.10, 0.07, 0.126],
                [-0.10, -0.07, 0.126],
            ],
            led_radius_m: 0.006,
            led_brightness: 1.5,
            speed_m_s: 0.02,
            turn_rate_deg_s: 5.0,
            slip_fraction: 0.03,
            slip_random: 0.01,
            turn_slip_fraction: 0.02,
            heading_drift_deg: 0.5,
            fault_stuck: false,
            dead_leds: Vec::new(),
        }
    }
}

/// The tether between lander and rover.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TetherConfig {
    /// Where the tether leaves the lander, x in S, metres (default 0.3).
    pub anchor_x_m: f64,
    /// Where the tether leaves the lander, y in S, metres (default 0).
    pub anchor_y_m: f64,
    /// Total cable length, metres (default 25).
    pub max_length_m: f64,
    /// Tension from dragging the laid cable, newtons per metre paid out (default 0.05).
    pub drag_n_per_m: f64,
    /// Tension when the cable is pulled taut, newtons (default 30).
    pub taut_tension_n: f64,
    /// Fault: the cable snags when this much is paid out, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub snag_at_m: Option<f64>,
}

impl Default for TetherConfig {
    fn default() -> Self {
        Self {
            anchor_x_m: 0.3,
            anchor_y_m: 0.0,
            max_length_m: 25.0,
            drag_n_per_m: 0.05,
            taut_tension_n: 30.0,
            snag_at_m: None,
        }
    }
}

/// The link emulator (the idea of smoltcp's `FaultInjector`), in simulated time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Lander-to-ground bandwidth, bits per second (default 64000).
    pub downlink_bps: f64,
    /// Ground-to-lander bandwidth, bits per second (default 8000).
    pub uplink_bps: f64,
    /// One-way latency, seconds (default 1.3, the Moon).
    pub latency_s: f64,
    /// Probability that a packet is lost (default 0.01).
    pub loss: f64,
    /// Probability that a bit is flipped (default 1e-6).
    pub bit_error_rate: f64,
    /// Probability that a packet is delivered twice (default 0.001).
    pub duplication: f64,
    /// Probability that a packet is held back and overtaken (default 0.01).
    pub reorder: f64,
    /// Extra delay of a held-back packet, seconds (default 0.5).
    pub reorder_delay_s: f64,
    /// Transmit queue of each end, bytes: what `writable` can grant (default 65536).
    pub queue_bytes: usize,
    /// Largest packet, bytes: a longer frame is cut into pieces of this size (default 4096).
    pub max_packet_bytes: usize,
    /// Outages as [start, end) in seconds of simulated time: nothing gets through (default none).
    pub outages_s: Vec<[f64; 2]>,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            downlink_bps: 64_000.0,
            uplink_bps: 8_000.0,
            latency_s: 1.3,
            loss: 0.01,
            bit_error_rate: 1e-6,
            duplication: 0.001,
            reorder: 0.01,
            reorder_delay_s: 0.5,
            queue_bytes: 65_536,
            max_packet_bytes: 4096,
            outages_s: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests;
