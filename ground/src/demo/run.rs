//! The demo's orchestration: each stage of the mission in order against the simulated lander,
//! each logged with tracing and shown with a progress bar, timed in wall and mission time.
//!
//! Survey (uplinked plan) → downlink → archive → export survey directory → calibrate → uplink
//! calibration → DEM from the downlinked survey and that calibration → (products and the DEM's
//! figures against the truth, beside the traverse) → traverse ([`super::traverse`]): start fix,
//! plan each leg, uplink, execute, follow, compare.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::error::{DemoError, files};

mod mission_stages;

use super::report::{DemoReport, LinkRecord};
use super::sim_lander::SimLander;
use super::stages::Stages;
use formats::head::HeadModel;
use station::daemon::{LinkSpec, RunningDaemon, StationConfig, write_random_key};
use station::mission::{
    LimitsSpec, MISSION_FORMAT, MissionFile, PorSpec, SurveyPositionSpec, SurveySpec,
};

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
    /// Serve the operator's console at this address while the mission runs (127.0.0.1:8080;
    /// any non-loopback address needs the token printed at start).
    #[arg(long, value_name = "ADDR")]
    pub console: Option<std::net::SocketAddr>,
    /// Wait for the operator to click and approve each leg on the console instead of driving
    /// the mission's points of reference (needs --console).
    #[arg(long, requires = "console")]
    pub operator: bool,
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
        crate::cli::logging::init("info");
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
        // The simulated lander's own copy (keys are not `Clone`).
        let lander_key = station::daemon::load_key(&key_path)?;
        let result = self.run_mission(&scene, &mission, (key, lander_key), started);
        let _ = std::fs::remove_file(&key_path);
        let report = result?;
        report.write(out).map_err(files)?;
        Ok(report)
    }

    fn run_mission(
        &self,
        scene: &sim_hw::Scene,
        mission: &MissionFile,
        (key, lander_key): (protocol::AuthKey, protocol::AuthKey),
        started: Instant,
    ) -> Result<DemoReport, DemoError> {
        let out = &self.out;
        let archive_dir = out.join("archive");
        let lander = SimLander::start(scene, lander_key, self.speedup)?;
        let config: StationConfig = mission.station_config();
        let mut daemon = RunningDaemon::start(
            LinkSpec::Tcp(lander.addr().to_string()),
            &archive_dir,
            key,
            config,
        )?;
        let mission_console = match self.console {
            Some(addr) => Some(
                crate::operator::MissionConsole::start(
                    daemon.runtime(),
                    addr,
                    daemon.handle().clone(),
                    &archive_dir,
                    self.operator,
                )
                .map_err(|e| DemoError::Stage {
                    stage: "console",
                    why: e.to_string(),
                })?,
            ),
            None => None,
        };
        let mut stages = Stages::new();
        let pairs = mission.survey.positions.len();
        let images = 2 * pairs;

        let mission_end =
            mission_stages::survey_and_downlink(&mut daemon, &lander, mission, &mut stages)?;
        let exported = mission_stages::export(
            out,
            &archive_dir,
            &lander,
            mission,
            mission_end,
            &mut stages,
        )?;
        let calibrated = mission_stages::calibration(out, &exported, &lander, &mut stages)?;
        let mut not_run: Vec<(String, String)> = Vec::new();
        let (dem_record, traverse) = match &calibrated.estimate {
            Some(model) => mission_stages::terrain_and_traverse(
                self,
                &mut daemon,
                &lander,
                mission,
                model,
                &calibrated,
                &exported.truth_file,
                &mut stages,
                &mut not_run,
                mission_console.as_ref(),
            )?,
            None => {
                not_run.push(("DEM and traverse".into(), "calibration failed".into()));
                (None, None)
            }
        };
        let (joint, paper) = (calibrated.joint, calibrated.paper);
        let (stored_images, compressed, identical) = (
            exported.stored_images,
            exported.compressed,
            exported.identical,
        );

        drop(mission_console);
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
            images: stored_images,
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
