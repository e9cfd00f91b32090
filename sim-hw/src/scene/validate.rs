//! The range checks of a scene: one function per section of the file, each naming the field
//! that is out of range as `section.field`.

use super::*;

impl Scene {
    /// Checks every value against its documented range; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        self.validate_camera()?;
        self.validate_head()?;
        self.validate_perturbation()?;
        self.validate_pan_tilt()?;
        self.validate_terrain()?;
        self.validate_texture()?;
        self.validate_sun()?;
        self.validate_sensor()?;
        self.validate_survey()?;
        self.validate_rover()?;
        self.validate_tether()?;
        self.validate_link()?;
        Ok(())
    }

    /// Checks the `[camera]` section; the error names the field.
    fn validate_camera(&self) -> Result<(), SimError> {
        let c = &self.camera;
        check_range("camera.width", f64::from(c.width), 8.0, 8192.0)?;
        check_range("camera.height", f64::from(c.height), 8.0, 8192.0)?;
        check_range("camera.fov_deg", c.fov_deg, 1.0, 120.0)?;
        if c.bits != 8 && c.bits != 12 {
            return Err(out_of_range("camera.bits", c.bits, "8 or 12"));
        }
        check_range(
            "camera.samples_per_axis",
            f64::from(c.samples_per_axis),
            1.0,
            8.0,
        )?;
        Ok(())
    }

    /// Checks the `[head]` section; the error names the field.
    fn validate_head(&self) -> Result<(), SimError> {
        let h = &self.head;
        check_range("head.height_m", h.height_m, 0.1, 10.0)?;
        check_range("head.baseline_m", h.baseline_m, 0.01, 5.0)?;
        check_range("head.vergence_distance_m", h.vergence_distance_m, 0.2, 1e6)?;
        check_range("head.rig_forward_m", h.rig_forward_m, -1.0, 1.0)?;
        check_range("head.rig_up_m", h.rig_up_m, -1.0, 1.0)?;
        check_range("head.tilt_axis_forward_m", h.tilt_axis_forward_m, -1.0, 1.0)?;
        Ok(())
    }

    /// Checks the `[perturbation]` section; the error names the field.
    fn validate_perturbation(&self) -> Result<(), SimError> {
        let p = &self.perturbation;
        check_range(
            "perturbation.tilt_axis_direction_deg",
            p.tilt_axis_direction_deg,
            0.0,
            10.0,
        )?;
        check_range(
            "perturbation.tilt_axis_offset_m",
            p.tilt_axis_offset_m,
            0.0,
            0.1,
        )?;
        check_range(
            "perturbation.mount_rotation_deg",
            p.mount_rotation_deg,
            0.0,
            10.0,
        )?;
        check_range(
            "perturbation.mount_translation_m",
            p.mount_translation_m,
            0.0,
            0.1,
        )?;
        check_range(
            "perturbation.relative_rotation_deg",
            p.relative_rotation_deg,
            0.0,
            10.0,
        )?;
        check_range(
            "perturbation.relative_translation_deg",
            p.relative_translation_deg,
            0.0,
            10.0,
        )?;
        Ok(())
    }

    /// Checks the `[pan_tilt]` section; the error names the field.
    fn validate_pan_tilt(&self) -> Result<(), SimError> {
        let pt = &self.pan_tilt;
        check_range("pan_tilt.slew_rate_deg_s", pt.slew_rate_deg_s, 0.01, 360.0)?;
        check_range("pan_tilt.settle_time_s", pt.settle_time_s, 0.0, 60.0)?;
        check_range(
            "pan_tilt.encoder_counts_per_rev",
            f64::from(pt.encoder_counts_per_rev),
            16.0,
            f64::from(1u32 << 30),
        )?;
        check_range("pan_tilt.encoder_noise_deg", pt.encoder_noise_deg, 0.0, 1.0)?;
        check_range(
            "pan_tilt.pointing_error_deg",
            pt.pointing_error_deg,
            0.0,
            5.0,
        )?;
        check_range("pan_tilt.pan_min_deg", pt.pan_min_deg, -360.0, 0.0)?;
        check_range("pan_tilt.pan_max_deg", pt.pan_max_deg, 0.0, 360.0)?;
        check_range("pan_tilt.tilt_min_deg", pt.tilt_min_deg, -90.0, 0.0)?;
        check_range("pan_tilt.tilt_max_deg", pt.tilt_max_deg, 0.0, 90.0)?;
        Ok(())
    }

    /// Checks the `[terrain]` section; the error names the field.
    fn validate_terrain(&self) -> Result<(), SimError> {
        let t = &self.terrain;
        check_range("terrain.half_extent_m", t.half_extent_m, 1.0, 200.0)?;
        check_range("terrain.cell_m", t.cell_m, 0.002, 2.0)?;
        let cells = 2.0 * t.half_extent_m / t.cell_m;
        if cells > 8192.0 {
            return Err(out_of_range(
                "terrain.cell_m",
                t.cell_m,
                "large enough that 2·half_extent_m/cell_m ≤ 8192",
            ));
        }
        check_range("terrain.relief_rms_m", t.relief_rms_m, 0.0, 5.0)?;
        check_range(
            "terrain.relief_wavelength_m",
            t.relief_wavelength_m,
            0.01,
            1000.0,
        )?;
        check_range("terrain.relief_roughness", t.relief_roughness, 0.0, 1.0)?;
        check_range(
            "terrain.rock_density_per_m2",
            t.rock_density_per_m2,
            0.0,
            10.0,
        )?;
        check_range(
            "terrain.rock_diameter_min_m",
            t.rock_diameter_min_m,
            0.001,
            10.0,
        )?;
        check_range(
            "terrain.rock_diameter_max_m",
            t.rock_diameter_max_m,
            t.rock_diameter_min_m,
            10.0,
        )?;
        check_range(
            "terrain.rock_size_exponent",
            t.rock_size_exponent,
            0.1,
            10.0,
        )?;
        check_range(
            "terrain.crater_count",
            f64::from(t.crater_count),
            0.0,
            1000.0,
        )?;
        check_range(
            "terrain.crater_radius_min_m",
            t.crater_radius_min_m,
            0.01,
            50.0,
        )?;
        check_range(
            "terrain.crater_radius_max_m",
            t.crater_radius_max_m,
            t.crater_radius_min_m,
            50.0,
        )?;
        check_range("terrain.clear_radius_m", t.clear_radius_m, 0.0, 100.0)?;
        if t.kind == TerrainKind::Tiff && t.tiff_path.is_none() {
            return Err(SimError::Scene(
                "terrain.tiff_path is required when terrain.kind = \"tiff\"".into(),
            ));
        }
        Ok(())
    }

    /// Checks the `[texture]` section; the error names the field.
    fn validate_texture(&self) -> Result<(), SimError> {
        let x = &self.texture;
        check_range("texture.image_m_per_px", x.image_m_per_px, 1e-4, 10.0)?;
        check_range("texture.mean_albedo", x.mean_albedo, 0.0, 1.0)?;
        check_range("texture.image_floor", x.image_floor, 0.0, 1.0)?;
        check_range("texture.contrast", x.contrast, 0.0, 1.0)?;
        check_range("texture.feature_m", x.feature_m, 0.01, 1000.0)?;
        Ok(())
    }

    /// Checks the `[sun]` section; the error names the field.
    fn validate_sun(&self) -> Result<(), SimError> {
        let s = &self.sun;
        check_range("sun.azimuth_deg", s.azimuth_deg, -360.0, 360.0)?;
        check_range("sun.elevation_deg", s.elevation_deg, 0.5, 90.0)?;
        check_range("sun.ambient", s.ambient, 0.0, 1.0)?;
        Ok(())
    }

    /// Checks the `[sensor]` section; the error names the field.
    fn validate_sensor(&self) -> Result<(), SimError> {
        let n = &self.sensor;
        check_range("sensor.exposure", n.exposure, 0.0, 1000.0)?;
        check_range("sensor.full_well_e", n.full_well_e, 1.0, 1e7)?;
        check_range("sensor.read_noise_e", n.read_noise_e, 0.0, 1e5)?;
        Ok(())
    }

    /// Checks the `[survey]` section; the error names the field.
    fn validate_survey(&self) -> Result<(), SimError> {
        let pt = &self.pan_tilt;
        let v = &self.survey;
        check_range("survey.near_range_m", v.near_range_m, 0.1, 100.0)?;
        check_range("survey.far_range_m", v.far_range_m, v.near_range_m, 1000.0)?;
        check_range("survey.ring_overlap", v.ring_overlap, 0.0, 0.9)?;
        check_range("survey.segment_overlap", v.segment_overlap, 0.0, 0.9)?;
        check_range(
            "survey.pan_min_deg",
            v.pan_min_deg,
            pt.pan_min_deg,
            pt.pan_max_deg,
        )?;
        check_range(
            "survey.pan_max_deg",
            v.pan_max_deg,
            v.pan_min_deg,
            pt.pan_max_deg,
        )?;
        if let Some(pairs) = &v.pairs_deg {
            if pairs.is_empty() {
                return Err(SimError::Scene("survey.pairs_deg must not be empty".into()));
            }
            for [pan, tilt] in pairs {
                check_range(
                    "survey.pairs_deg (pan)",
                    *pan,
                    pt.pan_min_deg,
                    pt.pan_max_deg,
                )?;
                check_range(
                    "survey.pairs_deg (tilt)",
                    *tilt,
                    pt.tilt_min_deg,
                    pt.tilt_max_deg,
                )?;
            }
        }
        Ok(())
    }

    /// Checks the `[rover]` section; the error names the field.
    fn validate_rover(&self) -> Result<(), SimError> {
        let t = &self.terrain;
        let r = &self.rover;
        check_range(
            "rover.start_x_m",
            r.start_x_m,
            -t.half_extent_m,
            t.half_extent_m,
        )?;
        check_range(
            "rover.start_y_m",
            r.start_y_m,
            -t.half_extent_m,
            t.half_extent_m,
        )?;
        check_range(
            "rover.start_heading_deg",
            r.start_heading_deg,
            -360.0,
            360.0,
        )?;
        check_range("rover.length_m", r.length_m, 0.02, 5.0)?;
        check_range("rover.width_m", r.width_m, 0.02, 5.0)?;
        check_range("rover.height_m", r.height_m, 0.01, 5.0)?;
        if r.leds_m.len() > 8 {
            return Err(out_of_range(
                "rover.leds_m",
                r.leds_m.len(),
                "at most 8 LEDs",
            ));
        }
        for led in &r.leds_m {
            if !led.iter().all(|v| v.is_finite() && v.abs() < 5.0) {
                return Err(out_of_range(
                    "rover.leds_m",
                    format!("{led:?}"),
                    "within 5 m of R",
                ));
            }
        }
        check_range("rover.led_radius_m", r.led_radius_m, 1e-4, 0.1)?;
        check_range("rover.led_brightness", r.led_brightness, 0.0, 100.0)?;
        check_range("rover.speed_m_s", r.speed_m_s, 1e-4, 10.0)?;
        check_range("rover.turn_rate_deg_s", r.turn_rate_deg_s, 0.01, 360.0)?;
        check_range("rover.slip_fraction", r.slip_fraction, -0.5, 0.9)?;
        check_range("rover.slip_random", r.slip_random, 0.0, 0.5)?;
        check_range("rover.turn_slip_fraction", r.turn_slip_fraction, -0.5, 0.9)?;
        check_range("rover.heading_drift_deg", r.heading_drift_deg, 0.0, 45.0)?;
        for &i in &r.dead_leds {
            if usize::from(i) >= r.leds_m.len() {
                return Err(out_of_range(
                    "rover.dead_leds",
                    i,
                    "an index into rover.leds_m",
                ));
            }
        }
        Ok(())
    }

    /// Checks the `[tether]` section; the error names the field.
    fn validate_tether(&self) -> Result<(), SimError> {
        let e = &self.tether;
        check_range("tether.anchor_x_m", e.anchor_x_m, -10.0, 10.0)?;
        check_range("tether.anchor_y_m", e.anchor_y_m, -10.0, 10.0)?;
        check_range("tether.max_length_m", e.max_length_m, 0.1, 1000.0)?;
        check_range("tether.drag_n_per_m", e.drag_n_per_m, 0.0, 100.0)?;
        check_range("tether.taut_tension_n", e.taut_tension_n, 0.0, 1e4)?;
        if let Some(snag) = e.snag_at_m {
            check_range("tether.snag_at_m", snag, 0.0, e.max_length_m)?;
        }
        Ok(())
    }

    /// Checks the `[link]` section; the error names the field.
    fn validate_link(&self) -> Result<(), SimError> {
        let l = &self.link;
        check_range("link.downlink_bps", l.downlink_bps, 1.0, 1e10)?;
        check_range("link.uplink_bps", l.uplink_bps, 1.0, 1e10)?;
        check_range("link.latency_s", l.latency_s, 0.0, 3600.0)?;
        check_range("link.loss", l.loss, 0.0, 1.0)?;
        check_range("link.bit_error_rate", l.bit_error_rate, 0.0, 0.5)?;
        check_range("link.duplication", l.duplication, 0.0, 1.0)?;
        check_range("link.reorder", l.reorder, 0.0, 1.0)?;
        check_range("link.reorder_delay_s", l.reorder_delay_s, 0.0, 3600.0)?;
        check_range("link.queue_bytes", l.queue_bytes as f64, 16.0, 1e9)?;
        check_range("link.max_packet_bytes", l.max_packet_bytes as f64, 8.0, 1e7)?;
        for o in &l.outages_s {
            if !(o[0].is_finite() && o[1].is_finite() && o[0] <= o[1]) {
                return Err(out_of_range(
                    "link.outages_s",
                    format!("{o:?}"),
                    "[start, end] with start ≤ end",
                ));
            }
        }
        Ok(())
    }
}

fn out_of_range(field: &str, value: impl std::fmt::Display, range: &str) -> SimError {
    SimError::Scene(format!(
        "{field} = {value} is out of range: must be {range}"
    ))
}

fn check_range(field: &str, value: f64, min: f64, max: f64) -> Result<(), SimError> {
    if value.is_finite() && value >= min && value <= max {
        Ok(())
    } else {
        Err(out_of_range(field, value, &format!("in [{min}, {max}]")))
    }
}
