//! The stages of the demo's mission, one function each, in the order [`super::DemoArgs`] runs
//! them: survey and downlink, archive check and export, calibration, and the DEM with its products
//! beside the traverse.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use protocol::{CommandStatus, EventCode, Telecommand};

use super::super::dem_check::dem_figures;
use super::super::error::{DemoError, answer_text, files};
use super::super::report::{CalibrationErrorRecord, DemRecord};
use super::super::sim_lander::SimLander;
use super::super::stages::Stages;
use super::super::traverse::TraverseRecord;
use super::{DEM_HALF_EXTENT_M, ROVER_EXCLUSION_M, STAGE_TIMEOUT, uplink_calibration};
use formats::calibration::CalibrationFile;
use formats::head::HeadModel;
use formats::survey::Survey;
use station::archive::{Archive, SurveyGeometry, export_survey};
use station::daemon::{RunningDaemon, StationNotice};
use station::mission::MissionFile;
use vision::calib::pipeline::{CalibrationConfig, CalibrationInput, calibrate};
use vision::dem::{DemParams, build_dem};
use vision::products::{ProductOptions, orthophoto_from_survey, write_products};

/// Survey and downlink: the plan goes up, pairs come down as the head moves on, until the lander
/// says the survey is over and every image is archived and acknowledged. Returns the mission time
/// at the end, seconds.
pub(super) fn survey_and_downlink(
    daemon: &mut RunningDaemon,
    lander: &SimLander,
    mission: &MissionFile,
    stages: &mut Stages,
) -> Result<f64, DemoError> {
    let now = || lander.view().now_s;
    let pairs = mission.survey.positions.len();
    let images = 2 * pairs;
    let bar = stages.begin("survey", images as u64, now());
    let answer = daemon.command(mission.survey_telecommand())?;
    if answer != Some(CommandStatus::Accepted) {
        return Err(DemoError::Stage {
            stage: "survey",
            why: format!(
                "the lander answered {} to the survey plan",
                answer_text(answer)
            ),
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
                                why: format!("the survey ended: {}", a.outcome),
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
                why: format!(
                    "not finished after {} s: {} of {images} images archived, {} still \
                     stored on the lander",
                    STAGE_TIMEOUT.as_secs(),
                    s.images_complete,
                    view.images_stored
                ),
            });
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    stages.end(
        "survey+downlink",
        now(),
        format!("{pairs} pairs captured, {images} images archived and acknowledged"),
    );
    Ok(now())
}

/// What the export found and wrote.
pub(super) struct Exported {
    /// Images the lander stored.
    pub(super) stored_images: usize,
    /// Their compressed bytes.
    pub(super) compressed: u64,
    /// Whether every archived image is byte for byte the one the lander stored.
    pub(super) identical: bool,
    /// The simulator's true calibration.
    pub(super) truth_file: CalibrationFile,
    /// The exported survey directory.
    pub(super) survey_dir: PathBuf,
}

/// Archive check and export: the archive's images against the lander's, then the survey
/// directory and `truth.json` in `out`.
pub(super) fn export(
    out: &Path,
    archive_dir: &Path,
    lander: &SimLander,
    mission: &MissionFile,
    mission_end: f64,
    stages: &mut Stages,
) -> Result<Exported, DemoError> {
    let now = || lander.view().now_s;
    let pairs = mission.survey.positions.len();
    let images = 2 * pairs;
    let bar = stages.begin("export", 0, mission_end);
    let archive = Archive::open(archive_dir)?;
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

    Ok(Exported {
        stored_images: stored.len(),
        compressed,
        identical,
        truth_file,
        survey_dir,
    })
}

/// What the calibration stage gives the rest.
pub(super) struct Calibrated {
    /// The survey the calibration read (the DEM reads it too).
    pub(super) survey: Survey,
    /// The joint estimate's errors against the truth.
    pub(super) joint: Option<CalibrationErrorRecord>,
    /// The paper's estimate's errors against the truth.
    pub(super) paper: Option<CalibrationErrorRecord>,
    /// The joint estimate, written as `calibration.json`; `None` when the calibration failed.
    pub(super) estimate: Option<HeadModel>,
}

/// Calibration from the downlinked images alone; a failed calibration is reported, not an error.
pub(super) fn calibration(
    out: &Path,
    exported: &Exported,
    lander: &SimLander,
    stages: &mut Stages,
) -> Result<Calibrated, DemoError> {
    let now = || lander.view().now_s;
    let (survey_dir, truth_file) = (&exported.survey_dir, &exported.truth_file);
    let bar = stages.begin("calibrate", 0, now());
    let survey = Survey::load(survey_dir).map_err(files)?;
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
            let file = CalibrationFile::from_model(&c.joint, vision::calib::report::residuals(&c));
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

    Ok(Calibrated {
        survey,
        joint,
        paper,
        estimate,
    })
}

/// The calibration goes up for the lander's LED localisation; the DEM from the downlinked survey
/// with that calibration; then its products and figures against the truth beside the traverse.
/// A stage that cannot run is added to `not_run`.
#[allow(clippy::too_many_arguments)]
pub(super) fn terrain_and_traverse(
    args: &super::DemoArgs,
    daemon: &mut RunningDaemon,
    lander: &SimLander,
    mission: &MissionFile,
    model: &HeadModel,
    calibrated: &Calibrated,
    truth_file: &CalibrationFile,
    stages: &mut Stages,
    not_run: &mut Vec<(String, String)>,
    console: Option<&crate::operator::MissionConsole>,
) -> Result<(Option<DemRecord>, Option<TraverseRecord>), DemoError> {
    let now = || lander.view().now_s;
    let out = &args.out;
    let survey = &calibrated.survey;
    stages.begin("uplink-calibration", 0, now());
    let answer = daemon.command(Telecommand::SetCalibration(uplink_calibration(model)))?;
    stages.end(
        "uplink-calibration",
        now(),
        format!("lander answered {}", answer_text(answer)),
    );
    if answer != Some(CommandStatus::Accepted) {
        not_run.push((
            "traverse".into(),
            format!("calibration uplink: {}", answer_text(answer)),
        ));
    }
    // The DEM from the downlinked survey with the calibration as written and uplinked.
    stages.begin("dem", survey.pairs().len() as u64, now());
    let model = HeadModel::load(&out.join("calibration.json")).map_err(files)?;
    let params = DemParams::around_head(DEM_HALF_EXTENT_M, args.dem_cell)?;
    let result = build_dem(survey, &model, &params)?;
    if let Some(c) = console {
        c.console.set_dem(&result.dem);
    }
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
            args.dem_cell,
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
            let ortho = orthophoto_from_survey(&result.dem, survey, &model)?;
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
            let bands = dem_figures(&result.dem, survey, &truth_model, &true_height, &near_rover);
            Ok::<_, DemoError>((paths, bands, t0.elapsed().as_secs_f64()))
        });
        let traversed = if calibrated {
            Some(super::super::traverse::run(
                daemon,
                lander,
                mission,
                &result.dem,
                &products_dir,
                stages,
                console,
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
    let relative = |p: &std::path::Path| p.strip_prefix(out).unwrap_or(p).display().to_string();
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
    let dem_record = Some(DemRecord {
        cell_m: args.dem_cell,
        width: params.grid.width,
        height: params.grid.height,
        filled_share,
        bands,
        products: written,
    });
    let traverse = traversed.transpose()?;
    Ok((dem_record, traverse))
}
