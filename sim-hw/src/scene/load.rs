//! Reading and writing a scene file, and the built-in presets.

use std::path::Path;

use super::*;

/// Names of the built-in scene presets.
pub const PRESETS: [&str; 2] = ["default", "calibration"];

impl Scene {
    /// Parses and validates a scene from TOML text.
    pub fn from_toml(text: &str) -> Result<Scene, SimError> {
        let scene: Scene = toml::from_str(text).map_err(|e| SimError::Scene(e.to_string()))?;
        scene.validate()?;
        Ok(scene)
    }

    /// Reads, parses and validates a scene file.
    pub fn load(path: &Path) -> Result<Scene, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_owned(),
            source,
        })?;
        Scene::from_toml(&text).map_err(|e| match e {
            SimError::Scene(msg) => SimError::Scene(format!("{}: {msg}", path.display())),
            other => other,
        })
    }

    /// The scene as TOML text.
    pub fn to_toml(&self) -> Result<String, SimError> {
        toml::to_string(self).map_err(|e| SimError::Scene(e.to_string()))
    }

    /// A built-in scene by name: "default" (the paper's site and survey) or "calibration" (the
    /// paper's synthetic calibration experiment, section 2.3: flat ground with a planetary
    /// texture, nine pairs = three tilt rings × three pan segments, 10° relative rotation about
    /// the cameras' y axis).
    pub fn preset(name: &str) -> Result<Scene, SimError> {
        match name {
            "default" => Ok(Scene::default()),
            "calibration" => Ok(Scene::calibration_preset()),
            other => Err(SimError::Scene(format!(
                "unknown preset {other:?}; known presets: {}",
                PRESETS.join(", ")
            ))),
        }
    }

    fn calibration_preset() -> Scene {
        let mut s = Scene::default();
        // 10° between the optical axes: each camera toed in by 5°.
        s.head.vergence_distance_m = 0.5 * s.head.baseline_m / 5.0_f64.to_radians().tan();
        s.perturbation.relative_rotation_deg = 0.0;
        s.perturbation.relative_translation_deg = 0.0;
        s.terrain.kind = TerrainKind::Flat;
        s.terrain.half_extent_m = 60.0;
        s.terrain.cell_m = 0.5;
        s.texture.kind = TextureKind::Image;
        s.texture.image_m_per_px = 0.015;
        s.rover.present = false;
        s.sun.cast_shadows = false;
        s.sun.elevation_deg = 50.0;
        // The image's sparse bright points should not saturate.
        s.sensor.exposure = 1.6;
        let mut pairs = Vec::new();
        for tilt in [14.0, 24.0, 34.0] {
            for pan in [-12.0, 0.0, 12.0] {
                pairs.push([pan, tilt]);
            }
        }
        s.survey.pairs_deg = Some(pairs);
        s
    }

    /// Scales the image size to `size` × `size` pixels, keeping the field of view (so the focal
    /// length scales with it).
    pub fn with_image_size(mut self, size: u32) -> Scene {
        self.camera.width = size;
        self.camera.height = size;
        self
    }
}
