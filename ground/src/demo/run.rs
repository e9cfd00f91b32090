//! The demo's orchestration: each stage of the mission in order against the simulated lander,
//! each logged with tracing and shown with a progress bar, timed in wall and mission time.
//!
//! Survey (uplinked plan) → downlink → archive → export survey directory → calibrate → uplink
//! calibration → DEM from the downlinked survey and that calibration → (products and the DEM's
//! figures against the truth, beside the traverse) → traverse ([`super::traverse`]): start fix,
//! plan each leg, uplink, execute, follow, compare.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use protocol::{CommandStatus, EventCode, Telecommand};

use super::dem_check::dem_figures;
use super::error::{DemoError, files};
use super::report::{CalibrationErrorRecord, DemRecord, DemoReport, LinkRecord};
use super::sim_lander::SimLander;
use super::stages::Stages;
use super::traverse::TraverseRecord;
use formats::head::{CalibrationFile, HeadModel};
use formats::survey::Survey;
use station::archive::{Archive, SurveyGeometry, export_survey};
use station::daemon::{LinkSpec, RunningDaemon, StationConfig, StationNotice, write_random_key};
use station::mission::{
    LimitsSpec, MISSION_FORMAT, MissionFile, PorSpec, SurveyPositionSpec, SurveySpec,
};
use vision::calib::pipeline::{CalibrationConfig, CalibrationInput, calibrate};
use vision::dem::{DemParams, build_dem};
use vision::products::{ProductOptions, orthophoto_from_survey, write_products};

/// Longest wall time any one stage may take before the demo gives up on it.
const STAGE_TIMEOUT: Duration = Duration::from_secs(1200);
/// Half the side of the DEM around the pan axis, metres (the survey reaches 20 m).
const DEM_HALF_EXTENT_M: f64 = 20.0;
/// DEM cells this close to the rover's true start are left out of the figures: the rover stood
/// in the survey and is not part of the true terrain, metres.
const ROVER_EXCLUSION_M: f64 = 0.6;
/// The demo's points of reference in S, metres: a few metres out in front of the head, in view
/// of both cameras and well within the tether, on the default site's open ground.
const DEMO_PORS_M: [(f64, f64); 2] = [(4.6, -0.4), (5.2, 0.5)];

/// Arguments of `ground demo`.
#[derive(Clone, Debug, clap::Args)]
pub struct DemoArgs {
    /// Directory for the archive, the products and the report.
    #[arg(long)]
    pub out: PathBuf,
    /// Image size in pixels (square); the paper's is 1024.
    #[arg(long, default_value_t = 1024, hide = true)]
    pub image_size: u32,
    /// Simulated seconds per wall second, at most.
    #[arg(long, default_value_t = 1000.0, hide = true)]
    pub speedup: f64,
    /// DEM cell side, metres. 5 cm by default: the rover is 34 cm long and the planner's
    /// lattice steps are 5 and 15 cm; `ground dem`'s 2 cm costs the full-size demo about a
    /// minute more of DEM and products.
    #[arg(long, default_value_t = 0.05, hide = true)]
    pub dem_cell: f64,
    /// Use only the first N survey positions.
    #[arg(long, hide = true)]
    pub max_pairs: Option<usize>,
}

/// The demo's mission: the scene's survey plan, the rover where the scene deploys it, and
/// [`DEMO_PORS_M`].
fn demo_mission(scene: &sim_hw::Scene, max_pairs: Option<usize>) -> MissionFile {
    let plan = sim_hw::SurveyPlan::from_scene(scene);
    let positions = plan
        .positions
        .iter()
        .take(
            max_pairs
                .unwrap_or(usize::MAX)
                .min(protocol::MAX_SURVEY_POSITIONS),
        )
        .map(|p| SurveyPositionSpec {
            ring: p.ring as u8,
            segment: p.segment as u8,
            pan_deg: p.pan.to_degrees(),
            tilt_deg: p.tilt.to_degrees(),
        })
        .collect();
    MissionFile {
        format: MISSION_FORMAT.into(),
        survey: SurveySpec {
            plan_id: 1,
            positions,
        },
        rover: station::mission::RoverStartSpec {
            x_m: scene.rover.start_x_m,
            y_m: scene.rover.start_y_m,
            heading_deg: scene.rover.start_heading_deg,
        },
        pors: DEMO_PORS_M
            .iter()
            .map(|&(x_m, y_m)| PorSpec { x_m, y_m })
            .collect(),
        limits: LimitsSpec {
            max_deviation_m: Some(0.2),
            ..LimitsSpec::default()
        },
        daemon: DEMO_DAEMON,
    }
}

/// The demo's daemon timing: a quicker command timeout and one more attempt than the default,
/// and a short reorder grace because the simulated link runs `speedup` times faster (its 0.5 s
/// reorder delay is a few ms here). The hardware-in-the-loop tests use it too.
pub const DEMO_DAEMON: station::mission::DaemonSpec = station::mission::DaemonSpec {
    command_timeout_s: 3.0,
    command_attempts: 6,
    nak_idle_s: 4.0,
    nak_grace_s: 0.05,
};

/// The ground's calibration in the uplink's form (f32, DESIGN section 8 fields).
pub fn uplink_calibration(model: &HeadModel) -> protocol::Calibration {
    let transform = |iso: &nalgebra::Isometry3<f64>| {
        let r = iso.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = iso.translation.vector;
        protocol::RigidTransform {
            rotation: [
                [m[(0, 0)] as f32, m[(0, 1)] as f32, m[(0, 2)] as f32],
                [m[(1, 0)] as f32, m[(1, 1)] as f32, m[(1, 2)] as f32],
                [m[(2, 0)] as f32, m[(2, 1)] as f32, m[(2, 2)] as f32],
            ],
            translation_m: [t.x as f32, t.y as f32, t.z as f32],
        }
    };
    let c = model.camera;
    let d = model.tilt_axis.direction;
    let p = model.tilt_axis.point;
    protocol::Calibration {
        camera: protocol::CameraIntrinsics {
            width: c.width.min(u32::from(u16::MAX)) as u16,
            height: c.height.min(u32::from(u16::MAX)) as u16,
            fx: c.fx as f32,
            fy: c.fy as f32,
            cx: c.cx as f32,
            cy: c.cy as f32,
        },
        left_from_right: transform(&model.left_from_right),
        site_from_left_at_zero: transform(&model.site_from_left_at_zero),
        tilt_axis: protocol::TiltAxis {
            direction: [d.x as f32, d.y as f32, d.z as f32],
            point_m: [p.x as f32, p.y as f32, p.z as f32],
        },
    }
}

impl DemoArgs {
    /// Runs the demo and writes its products and report into `--out`.
    pub fn run(&self) -> Result<DemoReport, DemoError> {
        station::daemon::init_logging();
        let started = Instant::now();
        let out = &self.out;
        std::fs::create_dir_all(out).map_err(files)?;
        let scene = sim_hw::Scene::default().with_image_size(self.image_size);
        let mission = demo_mission(&scene, self.max_pairs);
        let mission_text = toml::to_string_pretty(&mission).map_err(files)?;
        std::fs::write(out.join("mission.toml"), mission_text).map_err(files)?;
        // A fresh key for this run, outside the output directory, removed at the end.
        let key_path = std::env::temp_dir().join(format!("robust-demo-{}.key", std::process::id()));
        let key = write_random_key(&key_path)?;
        let result = self.run_mission(&scene, &mission, key, started);
        let _ = std::fs::remove_file(&key_path);
        let report = result?;
        report.write(out).map_err(files)?;
        Ok(report)
    }

    fn run_mission(
        &self,
        scene: &sim_hw::Scene,
        mission: &MissionFile,
        key: protocol::AuthKey,
        started: Instant,
    ) -> Result<DemoReport, DemoError> {
        let out = &self.out;
        let archive_dir = out.join("archive");
        let lander = SimLander::start(scene, key.clone(), self.speedup)?;
        let config: StationConfig = mission.station_config();
        let mut daemon = RunningDaemon::start(
            LinkSpec::Tcp(lander.addr().to_string()),
            &archive_dir,
            key,
            config,
        )?;
        let mut stages = Stages::new();
        let now = || lander.view().now_s;
        let pairs = mission.survey.positions.len();
        let images = 2 * pairs;

        // Survey and downlink: the plan goes up, pairs come down as the head moves on.
        let bar = stages.begin("survey", images as u64, now());
        let answer = daemon.command(mission.survey_telecommand())?;
        if answer != Some(CommandStatus::Accepted) {
            return Err(DemoError::Stage {
                stage: "survey",
                why: format!("the lander answered {answer:?} to the survey plan"),
            });
        }
        let deadline = Instant::now() + STAGE_TIMEOUT;
        // The survey is over when the lander says so: every housekeeping sample carries its
        // last finished activity (so losing the one SurveyCompleted event or the one Completed
        // acknowledgement does not matter); either of those counts too.
        let plan_id = mission.survey.plan_id;
        let mut survey_done = false;
        loop {
            for n in daemon.drain_notices() {
                match &n {
                    StationNotice::Event(_, e) => {
                        survey_done |= e.code == EventCode::SurveyCompleted;
                    }
                    StationNotice::Housekeeping(_, hk) => {
                        if let Some(a) = hk.last_activity
                            && a.kind == protocol::ActivityKind::Survey
                            && a.id == plan_id
                        {
                            // A survey that failed or stopped is acknowledged `Completed` too
                            // (it ended); only housekeeping says how, so stop waiting here.
                            if a.outcome != protocol::ActivityOutcome::Completed {
                                return Err(DemoError::Stage {
                                    stage: "survey",
                                    why: format!("the survey ended {:?}", a.outcome),
                                });
                            }
                            survey_done = true;
                        }
                    }
                    StationNotice::CommandAnswered {
                        kind: "SurveyPlan",
                        status: CommandStatus::Completed,
                        ..
                    } => survey_done = true,
                    _ => {}
                }
            }
            let s = daemon.snapshot()?;
            bar.set_position(s.images_acknowledged as u64);
            bar.set_message(format!(
                "{} KiB down, {} NAKs",
                s.stats.bytes_down / 1024,
                s.stats.retransmission_requests
            ));
            let view = lander.view();
            if survey_done && s.images_complete >= images && view.images_stored == 0 {
                break;
            }
            if Instant::now() > deadline {
                return Err(DemoError::Stage {
                    stage: "survey",
                    why: format!("not finished after {STAGE_TIMEOUT:?}: {s:?}, lander {view:?}"),
                });
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        stages.end(
            "survey+downlink",
            now(),
            format!("{pairs} pairs captured, {images} images archived and acknowledged"),
        );
        let mission_end = now();

        // Archive check and export (a second connection to the archive: WAL lets it read while
        // the daemon keeps writing housekeeping).
        let bar = stages.begin("export", 0, mission_end);
        let archive = Archive::open(&archive_dir)?;
        let stored = lander.stored_images();
        let mut identical = stored.len() == images;
        let mut compressed = 0u64;
        for (id, bytes) in &stored {
            compressed += bytes.len() as u64;
            identical &= archive.image_bytes(*id).ok().as_ref() == Some(bytes);
        }
        bar.set_message("decoding and writing PNGs");
        let truth_file =
            CalibrationFile::from_json(&lander.truth_calibration().to_string()).map_err(files)?;
        let geometry = SurveyGeometry {
            camera: truth_file.camera,
            baseline_m: truth_file.baseline_m,
            head_height_m: truth_file.head_height_m,
        };
        let survey_dir = out.join("survey");
        export_survey(&archive, &geometry, &survey_dir)?;
        drop(archive);
        std::fs::write(
            out.join("truth.json"),
            serde_json::to_string_pretty(lander.truth_calibration()).map_err(files)?,
        )
        .map_err(files)?;
        stages.end(
            "export",
            now(),
            format!("survey directory with {pairs} pairs, PNGs decoded from the archive"),
        );

        // Calibration from the downlinked images alone.
        let bar = stages.begin("calibrate", 0, now());
        let survey = Survey::load(&survey_dir).map_err(files)?;
        let input = CalibrationInput::from_survey(&survey)?;
        let progress_bar = bar.clone();
        let calibration = calibrate(&input, &CalibrationConfig::default(), &move |stage| {
            progress_bar.set_message(stage.name().to_string());
        });
        let (joint, paper, cal_outcome, estimate) = match calibration {
            Ok(c) => {
                let truth = truth_file.to_model().map_err(files)?;
                let joint =
                    CalibrationErrorRecord::from(vision::calib::report::compare(&c.joint, &truth));
                let paper =
                    CalibrationErrorRecord::from(vision::calib::report::compare(&c.paper, &truth));
                let file =
                    CalibrationFile::from_model(&c.joint, vision::calib::report::residuals(&c));
                file.save(&out.join("calibration.json")).map_err(files)?;
                let outcome = format!(
                    "tilt axis {:.3}°, pan axis {:.3}°, baseline direction {:.3}° from truth",
                    joint.tilt_axis_deg, joint.pan_axis_deg, joint.baseline_direction_deg
                );
                (Some(joint), Some(paper), outcome, Some(c.joint))
            }
            Err(e) => (None, None, format!("failed: {e}"), None),
        };
        stages.end("calibrate", now(), cal_outcome);

        // The calibration goes up for the lander's LED localisation.
        let mut not_run: Vec<(String, String)> = Vec::new();
        let mut dem_record = None;
        let mut traverse: Option<TraverseRecord> = None;
        if let Some(model) = &estimate {
            stages.begin("uplink-calibration", 0, now());
            let answer = daemon.command(Telecommand::SetCalibration(uplink_calibration(model)))?;
            stages.end(
                "uplink-calibration",
                now(),
                format!("lander answered {answer:?}"),
            );
            if answer != Some(CommandStatus::Accepted) {
                not_run.push(("traverse".into(), format!("calibration uplink: {answer:?}")));
            }
            // The DEM from the downlinked survey with the calibration as written and uplinked.
            stages.begin("dem", survey.pairs().len() as u64, now());
            let model = HeadModel::load(&out.join("calibration.json")).map_err(files)?;
            let params = DemParams::around_head(DEM_HALF_EXTENT_M, self.dem_cell)?;
            let result = build_dem(&survey, &model, &params)?;
            let filled = result
                .dem
                .heights()
                .iter()
                .filter(|h| h.is_finite())
                .count();
            let filled_share = filled as f64 / result.dem.heights().len().max(1) as f64;
            stages.end(
                "dem",
                now(),
                format!(
                    "{} × {} cells of {} m from {} pairs, {:.1} % filled",
                    params.grid.width,
                    params.grid.height,
                    self.dem_cell,
                    result.pairs.len(),
                    100.0 * filled_share
                ),
            );
            // Products and the figures against the truth run beside the traverse.
            let products_dir = out.join("products");
            std::fs::create_dir_all(&products_dir).map_err(files)?;
            let truth_model = truth_file.to_model().map_err(files)?;
            let rover0 = lander
                .true_track()
                .first()
                .map(|s| (s.pose.x, s.pose.y))
                .unwrap_or((f64::NAN, f64::NAN));
            let terrain = lander.true_terrain();
            let calibrated = answer == Some(CommandStatus::Accepted);
            let (products, traversed) = std::thread::scope(|scope| {
                let products = scope.spawn(|| {
                    let t0 = Instant::now();
                    let ortho = orthophoto_from_survey(&result.dem, &survey, &model)?;
                    let paths = write_products(
                        &products_dir,
                        &result.dem,
                        &ortho,
                        &ProductOptions::default(),
                    )?;
                    let true_height = |x: f64, y: f64| {
                        if terrain.contains(x, y) {
                            terrain.height(x, y)
                        } else {
                            f64::NAN
                        }
                    };
                    let near_rover =
                        |x: f64, y: f64| (x - rover0.0).hypot(y - rover0.1) < ROVER_EXCLUSION_M;
                    let bands = dem_figures(
                        &result.dem,
                        &survey,
                        &truth_model,
                        &true_height,
                        &near_rover,
                    );
                    Ok::<_, DemoError>((paths, bands, t0.elapsed().as_secs_f64()))
                });
                let traversed = if calibrated {
                    Some(super::traverse::run(
                        &mut daemon,
                        &lander,
                        mission,
                        &result.dem,
                        &products_dir,
                        &mut stages,
                    ))
                } else {
                    None
                };
                let products = products
                    .join()
                    .unwrap_or_else(|_| Err(files("the products thread panicked")));
                (products, traversed)
            });
            let (paths, bands, products_wall) = products?;
            let relative =
                |p: &std::path::Path| p.strip_prefix(out).unwrap_or(p).display().to_string();
            let mut written = vec![
                relative(&paths.dem),
                relative(&paths.hillshade),
                relative(&paths.ortho),
            ];
            written.extend(paths.sigma.as_deref().map(relative));
            written.extend(paths.mesh.as_deref().map(relative));
            stages.record_overlapped(
                "products+dem-check",
                products_wall,
                format!(
                    "{} written; RMSE {} (beside the traverse)",
                    written.join(", "),
                    bands
                        .iter()
                        .map(|b| format!("{:.2} cm at {}–{} m", 100.0 * b.rmse_m, b.from_m, b.to_m))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            );
            dem_record = Some(DemRecord {
                cell_m: self.dem_cell,
                width: params.grid.width,
                height: params.grid.height,
                filled_share,
                bands,
                products: written,
            });
            traverse = traversed.transpose()?;
        } else {
            not_run.push(("DEM and traverse".into(), "calibration failed".into()));
        }

        let snapshot = daemon.snapshot()?;
        let view = lander.view();
        let stats = daemon.stop()?;
        lander.stop();
        let useful = snapshot.stats.image_payload_bytes + snapshot.stats.telemetry_payload_bytes;
        let sent = view.downlink_sent_bytes.max(1);
        let useful_share = useful as f64 / sent as f64;
        Ok(DemoReport {
            image_size: self.image_size,
            pairs,
            images: stored.len(),
            compressed_bytes: compressed,
            raw_bytes: 2 * u64::from(self.image_size) * u64::from(self.image_size) * images as u64,
            images_byte_identical: identical,
            stages: stages.records,
            stages_not_run: not_run,
            dem: dem_record,
            traverse,
            calibration_joint: joint,
            calibration_paper: paper,
            link: LinkRecord {
                downlink_bytes_sent: view.downlink_sent_bytes,
                uplink_bytes_sent: view.uplink_sent_bytes,
                useful_bytes: useful,
                useful_share,
                overhead_share: 1.0 - useful_share,
                downlink_frames_lost: view.downlink_lost,
                downlink_frames_corrupted: view.downlink_corrupted,
                daemon: stats,
            },
            mission_time_s: view.now_s,
            wall_time_s: started.elapsed().as_secs_f64(),
            speedup: self.speedup,
        })
    }
}
