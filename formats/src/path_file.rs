//! The path file `robust-path/1` (DESIGN section 8): the ordered rover poses in S the lander is to
//! drive, rotate-then-translate from each pose to the next (forward, or backwards when `reverse`),
//! with what the planner and the simulation found along it. The planner (crate `planning`) makes
//! it from a planned path; the poses, the search mode and the attitude are its records.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The path format this module writes and reads.
pub const PATH_FORMAT: &str = "robust-path/1";

/// A planar rover pose in S: position in metres, heading in radians counter-clockwise from +x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanarPose {
    /// x in S, metres.
    pub x: f64,
    /// y in S, metres.
    pub y: f64,
    /// Heading, radians.
    pub heading: f64,
}

/// Which search to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchMode {
    /// Corridor first, then the lattice search inside it (the paper's hierarchy).
    Hierarchical,
    /// The lattice search over the whole map (the reference).
    FullResolution,
}

impl std::fmt::Display for SearchMode {
    /// The mode as written in the path file (`hierarchical`, `full_resolution`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Hierarchical => "hierarchical",
            Self::FullResolution => "full_resolution",
        })
    }
}

/// The rover's attitude and safety figures at one planar pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Attitude {
    /// Height of the footprint centre on the rest plane, metres in S.
    pub z_m: f64,
    /// Pitch, nose up positive, radians.
    pub pitch_rad: f64,
    /// Roll, left side up positive, radians.
    pub roll_rad: f64,
    /// Tilt of the rover's z axis from vertical, radians.
    pub tilt_rad: f64,
    /// Tip-over stability margin, radians.
    pub tip_margin_rad: f64,
    /// Least belly clearance above the terrain, metres (negative: the belly hits the ground).
    pub clearance_m: f64,
    /// Largest step along a track, metres.
    pub step_m: f64,
}

/// One pose of the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PathFilePose {
    /// x in S, metres.
    pub x: f64,
    /// y in S, metres.
    pub y: f64,
    /// Heading, radians counter-clockwise from +x of S.
    pub heading: f64,
    /// The move to this pose drives backwards.
    #[serde(default)]
    pub reverse: bool,
    /// Cost of the move to this pose.
    #[serde(default)]
    pub step_cost: f64,
    /// Tether paid out at this pose, metres.
    #[serde(default)]
    pub tether_used_m: f64,
    /// Simulated attitude at this pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude: Option<Attitude>,
}

/// Summary of the simulation in the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimulationSummary {
    /// Largest tilt, radians.
    pub max_tilt_rad: f64,
    /// Smallest tip-over margin, radians.
    pub min_tip_margin_rad: f64,
    /// Smallest belly clearance, metres.
    pub min_clearance_m: f64,
    /// Largest step under a track, metres.
    pub max_step_m: f64,
    /// Tether paid out at the goal, metres.
    pub tether_used_m: f64,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PathFile {
    /// Always [`PATH_FORMAT`].
    pub format: String,
    /// "S".
    pub frame: String,
    /// The poses, start first.
    pub poses: Vec<PathFilePose>,
    /// Total cost.
    pub cost: f64,
    /// Length driven, metres.
    pub length_m: f64,
    /// The start asked for (the first pose is its lattice state).
    pub requested_start: PlanarPose,
    /// The goal asked for.
    pub requested_goal: PlanarPose,
    /// The DEM planned on.
    #[serde(default)]
    pub dem: String,
    /// The search used.
    pub mode: SearchMode,
    /// Re-plans after refused simulations.
    #[serde(default)]
    pub replans: usize,
    /// The simulation of the path.
    pub simulation: SimulationSummary,
}

/// Why a path file could not be written or read.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PathFileError {
    /// The file could not be opened, read or written.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid JSON of this format.
    #[error("{path}: bad path file")]
    Json {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// The file declares a format this reader does not know.
    #[error("{path}: path format is {found:?}, this reader knows only {PATH_FORMAT:?}")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// The format it declares.
        found: String,
    },
}

impl PathFile {
    /// Writes the file as pretty JSON.
    pub fn write(&self, path: &Path) -> Result<(), PathFileError> {
        let text = serde_json::to_string_pretty(self).map_err(|source| PathFileError::Json {
            path: path.to_owned(),
            source,
        })?;
        std::fs::write(path, text).map_err(|source| PathFileError::Io {
            path: path.to_owned(),
            source,
        })
    }

    /// Reads a path file, rejecting an unknown format version by name.
    pub fn read(path: &Path) -> Result<Self, PathFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| PathFileError::Io {
            path: path.to_owned(),
            source,
        })?;
        let json = |source| PathFileError::Json {
            path: path.to_owned(),
            source,
        };
        let value: serde_json::Value = serde_json::from_str(&text).map_err(json)?;
        let found = value.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if found != PATH_FORMAT {
            return Err(PathFileError::UnknownFormat {
                path: path.to_owned(),
                found: found.to_owned(),
            });
        }
        serde_json::from_value(value).map_err(json)
    }
}
