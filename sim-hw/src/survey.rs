//! The survey (paper section 1.2, Fig. 2; issue 3, item 7): rings by tilt from the far range in,
//! each divided into segments by pan, neighbours overlapping; run on the simulated pan-tilt unit
//! (so each pair carries the encoder readings, not the commands) and written as the survey
//! directory of DESIGN section 8 with the ground truth beside it.

use std::path::{Path, PathBuf};

use formats::dem_raster::{ElevationMap, GridGeometry};
use formats::geotiff::write_dem;
use formats::survey::{SURVEY_FORMAT, Survey, SurveyFile, SurveyPair};

use crate::head::nominal_head;
use crate::pan_tilt::PanTiltSim;
use crate::scene::Scene;
use crate::world::World;
use crate::{SimError, render_pair};

/// Exposure and read-out time of one stereo capture, seconds.
const CAPTURE_TIME_S: f64 = 0.2;
/// Default cell of the written true DEM, metres.
pub const TRUTH_DEM_CELL_M: f64 = 0.05;

/// One commanded position of the survey.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyPosition {
    /// Pair id, from 0 in survey order.
    pub id: u32,
    /// Ring index, 0 = outermost (smallest tilt).
    pub ring: u32,
    /// Segment index within the ring, 0 = smallest pan.
    pub segment: u32,
    /// Commanded pan, radians.
    pub pan: f64,
    /// Commanded tilt, radians.
    pub tilt: f64,
}

/// The ordered list of survey positions.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyPlan {
    /// Positions in capture order (ring by ring).
    pub positions: Vec<SurveyPosition>,
}

impl SurveyPlan {
    /// The plan of a scene: its explicit `pairs_deg`, or rings and segments covering
    /// `near_range_m`…`far_range_m` (slant range from the cameras) over the pan span with the
    /// configured overlaps.
    pub fn from_scene(scene: &Scene) -> SurveyPlan {
        if let Some(pairs) = &scene.survey.pairs_deg {
            let list: Vec<(f64, f64)> = pairs
                .iter()
                .map(|[p, t]| (p.to_radians(), t.to_radians()))
                .collect();
            return SurveyPlan::from_pairs(&list);
        }
        let s = &scene.survey;
        let k = nominal_head(scene).camera;
        let half_v = (0.5 * f64::from(k.height) / k.fy).atan();
        let tan_half_h = 0.5 * f64::from(k.width) / k.fx;
        let camera_height = scene.head.height_m + scene.head.rig_up_m;
        let depression = |range: f64| (camera_height / range).clamp(-1.0, 1.0).asin();
        let (top, bottom) = (depression(s.far_range_m), depression(s.near_range_m));
        let step = 2.0 * half_v * (1.0 - s.ring_overlap);
        let mut positions = Vec::new();
        let mut tilt = top + half_v;
        let mut ring = 0;
        loop {
            // Narrowest pan footprint of this ring: its top row.
            let width = 2.0 * (tan_half_h / (tilt.cos() + (half_v.tan()) * tilt.sin())).atan();
            let pan_step = width * (1.0 - s.segment_overlap);
            let (lo, hi) = (s.pan_min_deg.to_radians(), s.pan_max_deg.to_radians());
            let span = hi - lo;
            let full_circle = span >= std::f64::consts::TAU - 1e-9;
            let pans: Vec<f64> = if full_circle {
                let n = (std::f64::consts::TAU / pan_step).ceil().max(1.0) as usize;
                (0..n)
                    .map(|i| lo + i as f64 * std::f64::consts::TAU / n as f64)
                    .collect()
            } else if span <= 0.0 {
                vec![lo]
            } else {
                let n = (span / pan_step).ceil() as usize + 1;
                (0..n)
                    .map(|i| lo + span * i as f64 / (n - 1) as f64)
                    .collect()
            };
            for (segment, pan) in pans.into_iter().enumerate() {
                positions.push(SurveyPosition {
                    id: positions.len() as u32,
                    ring,
                    segment: segment as u32,
                    pan,
                    tilt,
                });
            }
            if tilt + half_v >= bottom || ring >= 16 {
                break;
            }
            tilt += step;
            ring += 1;
        }
        SurveyPlan { positions }
    }

    /// A plan from explicit (pan, tilt) radians: rings are the distinct tilts in increasing
    /// order, segments the pans within a ring in increasing order; capture order as given.
    pub fn from_pairs(pairs: &[(f64, f64)]) -> SurveyPlan {
        let mut tilts: Vec<f64> = pairs.iter().map(|p| p.1).collect();
        tilts.sort_by(f64::total_cmp);
        tilts.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        let positions = pairs
            .iter()
            .enumerate()
            .map(|(id, &(pan, tilt))| {
                let ring = tilts
                    .iter()
                    .position(|t| (t - tilt).abs() < 1e-9)
                    .unwrap_or(0);
                let mut pans: Vec<f64> = pairs
                    .iter()
                    .filter(|p| (p.1 - tilt).abs() < 1e-9)
                    .map(|p| p.0)
                    .collect();
                pans.sort_by(f64::total_cmp);
                let segment = pans.iter().position(|p| *p == pan).unwrap_or(0);
                SurveyPosition {
                    id: id as u32,
                    ring: ring as u32,
                    segment: segment as u32,
                    pan,
                    tilt,
                }
            })
            .collect();
        SurveyPlan { positions }
    }
}

/// What [`write_survey`] wrote, with the true angles of each pair.
#[derive(Debug, Clone)]
pub struct SurveyOutput {
    /// The pair records as in `survey.json`.
    pub pairs: Vec<SurveyPair>,
    /// True (pan, tilt) of each pair, radians.
    pub true_angles: Vec<(f64, f64)>,
    /// The directory.
    pub dir: PathBuf,
}

/// Runs `plan` on the simulated pan-tilt unit and writes the survey directory: `survey.json`,
/// `pair_NNN_left.png` / `_right.png` (8-bit, or 16-bit holding 12-bit values × 16),
/// `truth.json` (the true calibration in `robust-calibration/1` fields plus the true angles, the
/// rover pose and LED positions), `nominal.json` (the head as designed, the ground's prior) and
/// `truth_dem.tif` + `truth_dem.json` (the true terrain, north-up, `truth_dem_cell_m` cells over
/// the terrain extent).
pub fn write_survey(
    dir: &Path,
    world: &World,
    plan: &SurveyPlan,
    truth_dem_cell_m: f64,
) -> Result<SurveyOutput, SimError> {
    std::fs::create_dir_all(dir).map_err(|source| SimError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let scene = &world.scene;
    let mut pan_tilt = PanTiltSim::new(scene);
    let mut now = 0.0;
    let mut pairs = Vec::new();
    let mut true_angles = Vec::new();
    for pos in &plan.positions {
        pan_tilt.command(pos.pan, pos.tilt, now).map_err(|_| {
            SimError::Scene(format!(
                "survey pair {}: ({}, {}) rad is outside the pan-tilt limits",
                pos.id, pos.pan, pos.tilt
            ))
        })?;
        now = pan_tilt.settled_at_s();
        let (pan_enc, tilt_enc) = pan_tilt.read_angles(now);
        let (pan_true, tilt_true) = pan_tilt.true_angles(now);
        let (left, right) = render_pair(world, pan_true, tilt_true, u64::from(pos.id));
        let names = (
            format!("pair_{:03}_left.png", pos.id),
            format!("pair_{:03}_right.png", pos.id),
        );
        left.save_png(&dir.join(&names.0))?;
        right.save_png(&dir.join(&names.1))?;
        pairs.push(SurveyPair {
            id: pos.id.to_string(),
            ring: pos.ring,
            segment: pos.segment,
            pan_rad: pan_enc,
            tilt_rad: tilt_enc,
            pan_commanded_rad: pos.pan,
            tilt_commanded_rad: pos.tilt,
            time_s: now,
            left: names.0,
            right: names.1,
        });
        true_angles.push((pan_true, tilt_true));
        now += CAPTURE_TIME_S;
    }
    let survey = SurveyFile {
        format: SURVEY_FORMAT.to_owned(),
        camera: world.head.camera,
        baseline_m: world.head.baseline_m(),
        head_height_m: world.head.head_height_m,
        pairs,
    };
    Survey::write(dir, &survey)?;
    let pairs = survey.pairs;

    let mut truth = world.head.calibration_json()?;
    if let Some(obj) = truth.as_object_mut() {
        obj.insert("seed".into(), scene.seed.into());
        obj.insert(
            "pairs_true".into(),
            serde_json::json!(plan.positions
                .iter()
                .zip(&true_angles)
                .map(|(p, (pan, tilt))| serde_json::json!({"id": p.id, "pan_rad": pan, "tilt_rad": tilt}))
                .collect::<Vec<_>>()),
        );
        if let Some(rover) = &world.rover {
            let pose = rover.pose();
            let leds: Vec<[f64; 3]> = rover
                .leds_in_site()
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect();
            obj.insert(
                "rover".into(),
                serde_json::json!({
                    "x": pose.x, "y": pose.y, "z": pose.z,
                    "heading": pose.heading, "pitch": pose.pitch, "roll": pose.roll,
                    "leds_in_rover_m": rover.leds_in_rover(),
                    "leds_in_site_m": leds,
                }),
            );
        }
        obj.insert("truth_dem".into(), "truth_dem.tif".into());
    }
    write_json(&dir.join("truth.json"), &truth)?;
    write_json(
        &dir.join("nominal.json"),
        &nominal_head(scene).calibration_json()?,
    )?;

    let (x0, y0, x1, y1) = world.terrain.extent();
    let cell = truth_dem_cell_m.max(1e-3);
    let grid = GridGeometry {
        x_min: x0,
        y_min: y0,
        cell_m: cell,
        width: ((x1 - x0) / cell).floor().max(1.0) as usize,
        height: ((y1 - y0) / cell).floor().max(1.0) as usize,
    };
    let heights = world.true_dem(grid.x_min, grid.y_min, grid.cell_m, grid.width, grid.height);
    let truth_dem = ElevationMap::new(grid, heights).map_err(|e| SimError::Encode {
        path: dir.join("truth_dem.tif"),
        what: e.to_string(),
    })?;
    write_dem(&dir.join("truth_dem.tif"), &truth_dem)?;
    Ok(SurveyOutput {
        pairs,
        true_angles,
        dir: dir.to_owned(),
    })
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<(), SimError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| SimError::Encode {
        path: path.to_owned(),
        what: e.to_string(),
    })?;
    std::fs::write(path, text).map_err(|source| SimError::Io {
        path: path.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_plan_covers_near_to_far_range_with_overlapping_rings() {
        let scene = Scene::default();
        let plan = SurveyPlan::from_scene(&scene);
        let rings = plan.positions.iter().map(|p| p.ring).max().unwrap() + 1;
        assert!((3..=4).contains(&rings), "{rings} rings");
        let first = plan.positions[0];
        // Outermost ring's top edge reaches 20 m: tilt − half FOV = asin(1.6 / 20).
        let top = first.tilt - 11.5f64.to_radians();
        assert!(
            (top - (1.6f64 / 20.0).asin()).abs() < 0.01,
            "{}",
            top.to_degrees()
        );
        assert!(plan.positions.len() > 15, "{}", plan.positions.len());
    }

    #[test]
    fn explicit_pairs_get_rings_by_tilt_and_segments_by_pan() {
        let plan = SurveyPlan::from_pairs(&[(0.2, 0.5), (-0.2, 0.5), (0.0, 0.3)]);
        assert_eq!((plan.positions[0].ring, plan.positions[0].segment), (1, 1));
        assert_eq!((plan.positions[1].ring, plan.positions[1].segment), (1, 0));
        assert_eq!((plan.positions[2].ring, plan.positions[2].segment), (0, 0));
    }
}
