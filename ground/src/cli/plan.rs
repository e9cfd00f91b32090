//! `ground plan`: plan a path on a DEM file and write the path file and the planning PNGs.
//!
//! `ground plan --dem DIR/dem.tif --start x,y,heading --goal x,y,heading --out path.json`
//! writes `path.json` (`robust-path/1`), `path_cost.png` (the travel cost map) and
//! `path_hillshade.png` (the path over the hillshade) beside it. Headings are radians
//! counter-clockwise from +x of S, or degrees with a `d` suffix (`90d`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use thiserror::Error;

use formats::geotiff::{DemFileError, read_dem};
use planning::path_file::PathFileError;
use planning::render::{cost_map_image, path_image, save_png};
use planning::{PlanError, PlanarPose, PlannedPath, Planner, PlannerConfig, SearchMode};

/// Arguments of `ground plan`.
#[derive(Debug, Clone, Args)]
pub struct PlanArgs {
    /// The DEM GeoTIFF (with its sibling JSON and sigma raster when present).
    #[arg(long)]
    pub dem: PathBuf,
    /// Start pose "x,y,heading" in S (metres, radians or degrees with a `d` suffix).
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,HEADING")]
    pub start: PoseArg,
    /// Goal pose "x,y,heading".
    #[arg(long, allow_hyphen_values = true, value_name = "X,Y,HEADING")]
    pub goal: PoseArg,
    /// The path file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Planner configuration (TOML with the sections rover, limits, tether, cost_map, lattice,
    /// corridor); defaults when absent.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Search over the whole map instead of the corridor (the reference search).
    #[arg(long)]
    pub full_resolution: bool,
    /// Tether length, metres (overrides the configuration).
    #[arg(long)]
    pub tether_m: Option<f64>,
}

/// Why `ground plan` failed.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PlanCommandError {
    /// The configuration file could not be read or parsed.
    #[error("{path}: {reason}")]
    Config {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The DEM could not be read.
    #[error(transparent)]
    Dem(#[from] DemFileError),
    /// No path.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The path file could not be written.
    #[error(transparent)]
    PathFile(#[from] PathFileError),
    /// A PNG could not be written.
    #[error("{path}")]
    Png {
        /// The file.
        path: PathBuf,
        /// Why.
        source: image::ImageError,
    },
}

/// A pose on the command line, "x,y,heading" (heading in radians, or degrees with a `d`
/// suffix), parsed by clap so that a malformed pose gets a usage message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseArg(pub PlanarPose);

/// A pose argument that is not "x,y,heading" with finite numbers.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error(
    "expected x,y,heading (metres, then radians or degrees with a `d` suffix, e.g. 1.5,-2,90d)"
)]
pub struct PoseArgError;

impl std::str::FromStr for PoseArg {
    type Err = PoseArgError;

    fn from_str(value: &str) -> Result<Self, PoseArgError> {
        let parts: Vec<&str> = value.split(',').map(str::trim).collect();
        let [x, y, h] = parts[..] else {
            return Err(PoseArgError);
        };
        let num = |s: &str| s.parse::<f64>().ok().filter(|v| v.is_finite());
        let heading = match h.strip_suffix('d') {
            Some(deg) => num(deg).map(f64::to_radians),
            None => num(h),
        };
        match (num(x), num(y), heading) {
            (Some(x), Some(y), Some(heading)) => Ok(PoseArg(PlanarPose { x, y, heading })),
            _ => Err(PoseArgError),
        }
    }
}

/// What `ground plan` did, for the one-line report.
#[derive(Debug, Clone)]
pub struct PlanSummary {
    /// The plan.
    pub plan: PlannedPath,
    /// Files written.
    pub written: Vec<PathBuf>,
    /// Seconds spent building the cost map.
    pub cost_map_s: f64,
}

impl std::fmt::Display for PlanSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = &self.plan;
        let s = &p.simulation;
        write!(
            f,
            "{} poses, {:.2} m, cost {:.2} ({}, cost map {:.2} s, corridor {:.3} s, search {:.3} s, {} states, {} re-plans); max tilt {:.1}°, min tip margin {:.1}°, min clearance {:.3} m, max step {:.3} m; wrote {}",
            p.poses.len(),
            p.length_m,
            p.cost,
            p.mode,
            self.cost_map_s,
            p.corridor_s,
            p.refine_s,
            p.expanded,
            p.replans,
            s.max_tilt_rad.to_degrees(),
            s.min_tip_margin_rad.to_degrees(),
            s.min_clearance_m,
            s.max_step_m,
            self.written
                .iter()
                .map(|w| w.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// Runs `ground plan`.
pub fn run(args: &PlanArgs) -> Result<PlanSummary, PlanCommandError> {
    let (start, goal) = (args.start.0, args.goal.0);
    let mut config = match &args.config {
        Some(path) => {
            let cfg_err = |reason: String| PlanCommandError::Config {
                path: path.clone(),
                reason,
            };
            let text = std::fs::read_to_string(path).map_err(|e| cfg_err(e.to_string()))?;
            toml::from_str::<PlannerConfig>(&text).map_err(|e| cfg_err(e.to_string()))?
        }
        None => PlannerConfig::default(),
    };
    if let Some(t) = args.tether_m {
        config.tether.length_m = t;
    }
    let dem = read_dem(&args.dem)?;
    let t0 = Instant::now();
    let planner = Planner::new(&dem, config);
    let cost_map_s = t0.elapsed().as_secs_f64();
    let mut written = Vec::new();
    let cost_png = sibling(&args.out, "cost");
    save_png(&cost_map_image(planner.cost_map()), &cost_png).map_err(|source| {
        PlanCommandError::Png {
            path: cost_png.clone(),
            source,
        }
    })?;
    written.push(cost_png);
    let mode = if args.full_resolution {
        SearchMode::FullResolution
    } else {
        SearchMode::Hierarchical
    };
    let result = planner.plan(start, goal, mode);
    let overlay_png = sibling(&args.out, "hillshade");
    save_png(&path_image(&dem, result.as_ref().ok()), &overlay_png).map_err(|source| {
        PlanCommandError::Png {
            path: overlay_png.clone(),
            source,
        }
    })?;
    written.push(overlay_png);
    let plan = result?;
    plan.to_path_file(start, goal, &args.dem.display().to_string())
        .write(&args.out)?;
    written.insert(0, args.out.clone());
    Ok(PlanSummary {
        plan,
        written,
        cost_map_s,
    })
}

/// `DIR/path.json` → `DIR/path_<what>.png`.
fn sibling(out: &Path, what: &str) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "path".to_owned());
    out.with_file_name(format!("{stem}_{what}.png"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_poses_in_radians_and_degrees() {
        let pose = |s: &str| s.parse::<PoseArg>().map(|p| p.0);
        let p = pose("1.5,-2,90d").unwrap();
        assert_eq!((p.x, p.y), (1.5, -2.0));
        assert!((p.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(pose("1, 2, 0.5").unwrap().heading, 0.5);
        assert_eq!(pose("1,2"), Err(PoseArgError));
        assert_eq!(pose("1,x,0"), Err(PoseArgError));
        assert_eq!(pose("1,2,inf"), Err(PoseArgError));
    }
}
