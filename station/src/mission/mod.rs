//! The mission file (TOML, `robust-mission/1`): the survey plan, the points of reference (PORs)
//! to visit, the rover's safety limits and the daemon's timing. The orchestration reads it and
//! turns it into telecommands.
//!
//! ```toml
//! format = "robust-mission/1"
//!
//! [survey]
//! plan_id = 1
//! # Explicit positions; leave out for the lander's default plan.
//! positions = [{ ring = 0, segment = 0, pan_deg = -30.0, tilt_deg = 20.0 }]
//!
//! [rover]
//! x_m = 3.0
//! y_m = -1.0
//! heading_deg = 0.0
//!
//! [[pors]]
//! x_m = 5.0
//! y_m = 1.0
//!
//! [limits]
//! max_deviation_m = 0.3
//!
//! [daemon]
//! command_timeout_s = 3.0
//! ```

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::daemon::StationConfig;

/// The `format` string of the mission file.
pub const MISSION_FORMAT: &str = "robust-mission/1";

/// Why a mission file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    /// The file could not be read.
    #[error("cannot read mission file {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML of the mission format.
    #[error("mission file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said (it names the field).
        message: String,
    },
    /// The file declares a format this reader does not know.
    #[error("mission file {path} has format {found:?}; this reader knows only {MISSION_FORMAT:?}")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// The format it declares.
        found: String,
    },
    /// A value is out of its range.
    #[error("mission file {path}: {field} = {value} is out of range ({why})")]
    OutOfRange {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// Its value.
        value: f64,
        /// The range.
        why: &'static str,
    },
}

/// One survey position of the mission file.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurveyPositionSpec {
    /// Ring index (by tilt).
    pub ring: u8,
    /// Segment index within the ring (by pan).
    pub segment: u8,
    /// Commanded pan, degrees.
    pub pan_deg: f64,
    /// Commanded tilt, degrees (positive looks down).
    pub tilt_deg: f64,
}

/// The survey section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurveySpec {
    /// Plan identifier echoed in the lander's events.
    #[serde(default = "default_plan_id")]
    pub plan_id: u16,
    /// Positions in capture order; empty for the lander's default plan.
    #[serde(default)]
    pub positions: Vec<SurveyPositionSpec>,
}

fn default_plan_id() -> u16 {
    1
}

/// A point of reference the scientists chose, in the site frame S.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PorSpec {
    /// x in S, metres.
    pub x_m: f64,
    /// y in S, metres.
    pub y_m: f64,
}

/// Where the rover stands at the start (where it was deployed), in S: the lander's first LED
/// fix looks for it there.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoverStartSpec {
    /// x in S, metres.
    pub x_m: f64,
    /// y in S, metres.
    pub y_m: f64,
    /// Heading, degrees counter-clockwise from +x.
    pub heading_deg: f64,
}

impl Default for RoverStartSpec {
    /// The deployment position of the default site (the simulator's default rover start).
    fn default() -> Self {
        Self {
            x_m: 3.0,
            y_m: -1.0,
            heading_deg: 0.0,
        }
    }
}

/// The rover's safety limits (each optional: the lander's default where left out).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSpec {
    /// Largest distance from the planned track, metres.
    pub max_deviation_m: Option<f64>,
    /// Largest heading error, degrees.
    pub max_heading_error_deg: Option<f64>,
    /// Largest tether payout, metres.
    pub max_tether_payout_m: Option<f64>,
    /// Largest tether tension, newtons.
    pub max_tether_tension_n: Option<f64>,
    /// Most consecutive failed LED fixes.
    pub max_lost_fixes: Option<u8>,
    /// Longest straight drive between fixes, metres.
    pub max_drive_step_m: Option<f64>,
}

impl LimitsSpec {
    /// The limits to uplink: each field the mission sets, the rest from `base` (the lander's
    /// defaults, or what was uplinked before).
    pub fn over(&self, base: protocol::SafetyLimits) -> protocol::SafetyLimits {
        protocol::SafetyLimits {
            max_deviation_m: self
                .max_deviation_m
                .map_or(base.max_deviation_m, |v| v as f32),
            max_heading_error_rad: self
                .max_heading_error_deg
                .map_or(base.max_heading_error_rad, |v| v.to_radians() as f32),
            max_tether_payout_m: self
                .max_tether_payout_m
                .map_or(base.max_tether_payout_m, |v| v as f32),
            max_tether_tension_n: self
                .max_tether_tension_n
                .map_or(base.max_tether_tension_n, |v| v as f32),
            max_lost_fixes: self.max_lost_fixes.unwrap_or(base.max_lost_fixes),
            max_drive_step_m: self
                .max_drive_step_m
                .map_or(base.max_drive_step_m, |v| v as f32),
        }
    }
}

/// The daemon's timing (defaults suit a link with a few seconds of round trip).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonSpec {
    /// Wait for a telecommand's acknowledgement before sending it again, seconds.
    pub command_timeout_s: f64,
    /// Times a telecommand is sent before giving up.
    pub command_attempts: u32,
    /// Quiet time of an image transfer before its gaps are requested again, seconds.
    pub nak_idle_s: f64,
    /// Wait after a request trigger for chunks the link reordered, seconds.
    pub nak_grace_s: f64,
}

impl DaemonSpec {
    /// The daemon configuration of this timing (the rest at the daemon's defaults).
    pub fn station_config(&self) -> StationConfig {
        StationConfig {
            command_timeout: Duration::from_secs_f64(self.command_timeout_s),
            command_attempts: self.command_attempts,
            nak_idle: Duration::from_secs_f64(self.nak_idle_s),
            nak_grace: Duration::from_secs_f64(self.nak_grace_s),
            ..StationConfig::default()
        }
    }
}

impl Default for DaemonSpec {
    fn default() -> Self {
        Self {
            command_timeout_s: 6.0,
            command_attempts: 5,
            nak_idle_s: 4.0,
            nak_grace_s: 1.0,
        }
    }
}

/// A whole mission file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    /// Always [`MISSION_FORMAT`].
    pub format: String,
    /// The survey.
    pub survey: SurveySpec,
    /// Where the rover starts.
    #[serde(default)]
    pub rover: RoverStartSpec,
    /// The points of reference to visit, in order.
    #[serde(default)]
    pub pors: Vec<PorSpec>,
    /// Rover safety limits.
    #[serde(default)]
    pub limits: LimitsSpec,
    /// Daemon timing.
    #[serde(default)]
    pub daemon: DaemonSpec,
}

impl MissionFile {
    /// Reads and checks a mission file.
    pub fn load(path: &Path) -> Result<Self, MissionError> {
        let text = std::fs::read_to_string(path).map_err(|source| MissionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and checks mission text; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, MissionError> {
        let value: toml::Value = toml::from_str(text).map_err(|e| MissionError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let found = value.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if found != MISSION_FORMAT {
            return Err(MissionError::UnknownFormat {
                path: path.to_path_buf(),
                found: found.to_string(),
            });
        }
        let file: MissionFile = toml::from_str(text).map_err(|e| MissionError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        file.check(path)?;
        Ok(file)
    }

    fn check(&self, path: &Path) -> Result<(), MissionError> {
        let range = |field: String, value: f64, ok: bool, why: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(MissionError::OutOfRange {
                    path: path.to_path_buf(),
                    field,
                    value,
                    why,
                })
            }
        };
        for (i, p) in self.survey.positions.iter().enumerate() {
            range(
                format!("survey.positions[{i}].pan_deg"),
                p.pan_deg,
                p.pan_deg.is_finite() && p.pan_deg.abs() <= 360.0,
                "degrees within ±360",
            )?;
            range(
                format!("survey.positions[{i}].tilt_deg"),
                p.tilt_deg,
                p.tilt_deg.is_finite() && p.tilt_deg.abs() <= 90.0,
                "degrees within ±90",
            )?;
        }
        for (i, p) in self.pors.iter().enumerate() {
            for (name, v) in [("x_m", p.x_m), ("y_m", p.y_m)] {
                range(
                    format!("pors[{i}].{name}"),
                    v,
                    v.is_finite() && v.abs() <= 100.0,
                    "metres within ±100 of the lander",
                )?;
            }
        }
        let r = &self.rover;
        for (name, v, limit) in [
            ("rover.x_m", r.x_m, 100.0),
            ("rover.y_m", r.y_m, 100.0),
            ("rover.heading_deg", r.heading_deg, 360.0),
        ] {
            range(
                name.into(),
                v,
                v.is_finite() && v.abs() <= limit,
                "within ±100 m of the lander, heading within ±360°",
            )?;
        }
        let l = &self.limits;
        for (name, v) in [
            ("limits.max_deviation_m", l.max_deviation_m),
            ("limits.max_heading_error_deg", l.max_heading_error_deg),
            ("limits.max_tether_payout_m", l.max_tether_payout_m),
            ("limits.max_tether_tension_n", l.max_tether_tension_n),
            ("limits.max_drive_step_m", l.max_drive_step_m),
        ] {
            if let Some(v) = v {
                range(
                    name.into(),
                    v,
                    v.is_finite() && v > 0.0 && v <= 1000.0,
                    "a positive number (at most 1000)",
                )?;
            }
        }
        if let Some(n) = l.max_lost_fixes {
            range(
                "limits.max_lost_fixes".into(),
                f64::from(n),
                (1..=protocol::MAX_LOST_FIXES_LIMIT).contains(&n),
                "from 1 to protocol::MAX_LOST_FIXES_LIMIT (20)",
            )?;
        }
        let d = &self.daemon;
        for (name, v) in [
            ("daemon.command_timeout_s", d.command_timeout_s),
            ("daemon.nak_idle_s", d.nak_idle_s),
            ("daemon.nak_grace_s", d.nak_grace_s),
        ] {
            range(
                name.into(),
                v,
                v.is_finite() && v > 0.0,
                "a positive number of seconds",
            )?;
        }
        range(
            "daemon.command_attempts".into(),
            f64::from(d.command_attempts),
            d.command_attempts >= 1,
            "at least 1",
        )?;
        Ok(())
    }

    /// The daemon configuration the file asks for.
    pub fn station_config(&self) -> StationConfig {
        self.daemon.station_config()
    }

    /// The rover's expected start pose, in the uplink's form.
    pub fn rover_start(&self) -> protocol::PlanarPose {
        protocol::PlanarPose {
            x: self.rover.x_m as f32,
            y: self.rover.y_m as f32,
            heading: self.rover.heading_deg.to_radians() as f32,
        }
    }

    /// The survey as a telecommand.
    pub fn survey_telecommand(&self) -> protocol::Telecommand {
        let mut positions = heapless::Vec::new();
        for p in self
            .survey
            .positions
            .iter()
            .take(protocol::MAX_SURVEY_POSITIONS)
        {
            // `take` keeps within the capacity, so the push cannot fail.
            let _ = positions.push(protocol::SurveyPosition {
                ring: p.ring,
                segment: p.segment,
                pan_tilt: protocol::PanTilt {
                    pan: p.pan_deg.to_radians() as f32,
                    tilt: p.tilt_deg.to_radians() as f32,
                },
            });
        }
        protocol::Telecommand::SurveyPlan(protocol::SurveyPlan {
            plan_id: self.survey.plan_id,
            positions,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
format = "robust-mission/1"
[survey]
plan_id = 3
positions = [{ ring = 0, segment = 1, pan_deg = -30.0, tilt_deg = 20.0 }]
[rover]
x_m = 2.5
[[pors]]
x_m = 5.0
y_m = 1.0
[daemon]
command_timeout_s = 2.0
"#;

    #[test]
    fn parses_mission_and_builds_the_survey_telecommand() {
        let m = MissionFile::parse(GOOD, Path::new("m.toml")).unwrap();
        assert_eq!(m.pors.len(), 1);
        assert_eq!(
            (m.rover.x_m, m.rover.y_m),
            (2.5, -1.0),
            "y from the default"
        );
        assert_eq!(m.rover_start().x, 2.5);
        assert_eq!(m.station_config().command_timeout, Duration::from_secs(2));
        let protocol::Telecommand::SurveyPlan(plan) = m.survey_telecommand() else {
            panic!("not a survey plan");
        };
        assert_eq!(plan.plan_id, 3);
        assert!((plan.positions[0].pan_tilt.pan - (-30f32).to_radians()).abs() < 1e-6);
    }

    #[test]
    fn rejects_unknown_format_unknown_field_and_bad_range_by_name() {
        let e = MissionFile::parse(&GOOD.replace("/1", "/7"), Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("robust-mission/7"), "{e}");
        let e = MissionFile::parse(&GOOD.replace("plan_id", "plan_idx"), Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("plan_idx"), "{e}");
        let e = MissionFile::parse(&GOOD.replace("20.0", "120.0"), Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("survey.positions[0].tilt_deg"), "{e}");
        let e = MissionFile::parse(
            &GOOD.replace("x_m = 2.5", "x_m = 250.0"),
            Path::new("m.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("rover.x_m"), "{e}");
    }

    #[test]
    fn limits_override_only_the_fields_the_mission_sets_and_reject_bad_values_by_name() {
        let text = format!("{GOOD}[limits]\nmax_deviation_m = 0.1\nmax_heading_error_deg = 10.0\n");
        let m = MissionFile::parse(&text, Path::new("m.toml")).unwrap();
        let base = protocol::SafetyLimits {
            max_deviation_m: 0.25,
            max_heading_error_rad: 0.35,
            max_tether_payout_m: 30.0,
            max_tether_tension_n: 20.0,
            max_lost_fixes: 3,
            max_drive_step_m: 0.5,
        };
        let l = m.limits.over(base);
        assert_eq!(l.max_deviation_m, 0.1);
        assert!((l.max_heading_error_rad - 10f32.to_radians()).abs() < 1e-6);
        assert_eq!(l.max_tether_payout_m, 30.0, "kept from the base");
        assert_eq!(l.max_lost_fixes, 3, "kept from the base");
        let bad = format!("{GOOD}[limits]\nmax_tether_payout_m = -1.0\n");
        let e = MissionFile::parse(&bad, Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("limits.max_tether_payout_m"), "{e}");
        let bad = format!("{GOOD}[limits]\nmax_lost_fixes = 0\n");
        let e = MissionFile::parse(&bad, Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("limits.max_lost_fixes"), "{e}");
    }
}
