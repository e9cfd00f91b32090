//! Telecommand validation and execution (DESIGN section 4). By the time a command gets here it
//! has passed the protocol's CRC, authentication and anti-replay checks, so it runs at most once.
//! Each handler checks everything first and changes state only when the whole command is valid;
//! the result is the acknowledgement: accepted, or rejected with a specific reason.

use hal::{Board, Instant, MassMemory, PanTiltUnit, StereoCamera, Tether};
use heapless::Vec;
use nalgebra::{Point3, Vector3};
use protocol::{
    Calibration, CameraSelection, EventCode, EventValue, MAX_SURVEY_POSITIONS, Mode, PathChunk,
    PlanarPose, RejectReason, Severity, SurveyPosition, Telecommand,
};

use crate::config::{MIN_HOUSEKEEPING_PERIOD_MS, limits_valid};
use crate::head_model::{HeadModel, Intrinsics, isometry_from_parts};
use crate::lander::{Activity, Lander};
use crate::path::PathRun;
use crate::path_upload::{ChunkOutcome, PathUpload};
use crate::survey::{SurveyRun, default_plan};

impl Lander<'_> {
    /// Validates and executes one authenticated telecommand.
    pub(crate) fn execute<B: Board>(
        &mut self,
        command: Telecommand,
        hw: &mut B,
        _now: Instant,
    ) -> Result<(), RejectReason> {
        match command {
            Telecommand::Ping { token } => {
                self.outbox.push(crate::outbox::Queued::Pong(token));
                Ok(())
            }
            Telecommand::SurveyPlan(plan) => self.start_survey(plan, hw),
            Telecommand::CaptureAt(capture) => self.start_capture(capture, hw),
            Telecommand::SetCalibration(calibration) => {
                if matches!(self.mode, Mode::Localising | Mode::Driving) {
                    return Err(RejectReason::WrongMode);
                }
                let head = head_from_calibration(&calibration, hw.camera().format())
                    .ok_or(RejectReason::InvalidParameter)?;
                self.config.head = Some(head);
                self.event(Severity::Info, EventCode::CalibrationUpdated, &[]);
                Ok(())
            }
            Telecommand::UploadPathChunk(chunk) => {
                if self.mode == Mode::Driving {
                    return Err(RejectReason::WrongMode);
                }
                self.accept_path_chunk(&chunk, hw.tether().max_length_m())
            }
            Telecommand::ExecutePath { path_id } => self.execute_path(path_id, hw),
            Telecommand::Abort => self.abort(hw),
            Telecommand::SetLimits(limits) => {
                if !limits_valid(&limits) {
                    return Err(RejectReason::InvalidParameter);
                }
                self.config.limits = limits;
                self.event(Severity::Info, EventCode::LimitsUpdated, &[]);
                Ok(())
            }
            Telecommand::RequestRetransmission(request) => {
                self.downlink.request(&request).map_err(|e| match e {
                    crate::downlink::DownlinkError::UnknownImage => RejectReason::UnknownImage,
                    _ => RejectReason::InvalidParameter,
                })
            }
            Telecommand::AcknowledgeImage { image_id } => {
                self.downlink
                    .acknowledge(image_id)
                    .map_err(|_| RejectReason::UnknownImage)?;
                self.delete_image(hw.memory(), image_id);
                Ok(())
            }
            Telecommand::SetHousekeepingPeriod { period_ms } => {
                if period_ms != 0 && period_ms < MIN_HOUSEKEEPING_PERIOD_MS {
                    return Err(RejectReason::InvalidParameter);
                }
                self.config.housekeeping_period = hal::Duration::from_millis(u64::from(period_ms));
                Ok(())
            }
            Telecommand::Rekey(rekey) => self.rekey(hw, &rekey),
            Telecommand::LocaliseRover { predicted } => {
                self.require_idle()?;
                if self.config.head.is_none() {
                    return Err(RejectReason::NotCalibrated);
                }
                if !pose_in_site(&predicted, self.config.site_radius_m) {
                    return Err(RejectReason::InvalidParameter);
                }
                self.start_localisation(predicted);
                Ok(())
            }
        }
    }

    /// `SurveyPlan`: the default plan when it has no positions; checked against the pan-tilt
    /// limits, memory and scratch before the survey starts.
    fn start_survey<B: Board>(
        &mut self,
        plan: protocol::SurveyPlan,
        hw: &mut B,
    ) -> Result<(), RejectReason> {
        self.require_idle()?;
        let positions = if plan.positions.is_empty() {
            default_plan(&hw.pan_tilt().limits())
        } else {
            plan.positions
        };
        self.check_capture(&positions, 2, hw)?;
        self.activity = Activity::Survey(SurveyRun::new(
            plan.plan_id,
            positions,
            CameraSelection::Both,
        ));
        self.set_mode(Mode::Surveying);
        self.event(
            Severity::Info,
            EventCode::SurveyStarted,
            &[EventValue::U32(u32::from(plan.plan_id))],
        );
        Ok(())
    }

    /// `CaptureAt`: one position, one or both cameras.
    fn start_capture<B: Board>(
        &mut self,
        capture: protocol::CaptureAt,
        hw: &mut B,
    ) -> Result<(), RejectReason> {
        self.require_idle()?;
        let mut positions: Vec<SurveyPosition, MAX_SURVEY_POSITIONS> = Vec::new();
        let _ = positions.push(SurveyPosition {
            ring: 0,
            segment: 0,
            pan_tilt: capture.pan_tilt,
        });
        let images = if capture.cameras == CameraSelection::Both {
            2
        } else {
            1
        };
        self.check_capture(&positions, images, hw)?;
        self.activity = Activity::Survey(SurveyRun::new(0, positions, capture.cameras));
        self.set_mode(Mode::Capturing);
        Ok(())
    }

    /// `ExecutePath`: the whole uploaded path, a calibration, and tether for its length.
    fn execute_path<B: Board>(&mut self, path_id: u16, hw: &mut B) -> Result<(), RejectReason> {
        self.require_idle()?;
        let upload = self.path.as_ref().ok_or(RejectReason::PathIncomplete)?;
        if upload.path_id() != path_id || !upload.is_complete() {
            return Err(RejectReason::PathIncomplete);
        }
        if self.config.head.is_none() {
            return Err(RejectReason::NotCalibrated);
        }
        if upload.poses().len() < 2 {
            return Err(RejectReason::InvalidParameter);
        }
        // The tether pays out along the travelled path: what is out already plus the
        // path's length must stay within the cable and the payout limit.
        let length: f32 = upload
            .poses()
            .windows(2)
            .map(|w| match w {
                [a, b] => libm::hypotf(b.x - a.x, b.y - a.y),
                _ => 0.0,
            })
            .sum();
        let payout = hw
            .tether()
            .read_checked()
            .map_err(|_| RejectReason::HardwareFault)?;
        let allowed = hw
            .tether()
            .max_length_m()
            .min(self.config.limits.max_tether_payout_m);
        if payout.payout_m + length > allowed || !length.is_finite() {
            return Err(RejectReason::InvalidParameter);
        }
        let run = PathRun::new(path_id, upload.path());
        self.start_path(run);
        self.event(
            Severity::Info,
            EventCode::PathStarted,
            &[EventValue::U32(u32::from(path_id))],
        );
        Ok(())
    }

    /// `Abort`: stops everything and ends the activity, from any mode.
    fn abort<B: Board>(&mut self, hw: &mut B) -> Result<(), RejectReason> {
        self.stop_mechanisms(hw);
        if let Activity::Path { run, .. } = &self.activity {
            self.outbox
                .push(crate::outbox::Queued::Progress(protocol::PathProgress {
                    path_id: run.path_id(),
                    pose_index: run.target_index(),
                    total_poses: run.total_poses(),
                    state: protocol::PathState::Stopped(protocol::StopReason::Aborted),
                    deviation_m: run.deviation_m,
                    tether_payout_m: self.last_tether.payout_m,
                }));
        }
        self.discard_open_image(hw);
        self.finish_activity(protocol::ActivityOutcome::Stopped(
            protocol::StopReason::Aborted,
        ));
        Ok(())
    }

    fn require_idle(&self) -> Result<(), RejectReason> {
        if self.mode == Mode::Idle {
            Ok(())
        } else {
            Err(RejectReason::WrongMode)
        }
    }

    /// A capture plan must stay within the pan-tilt limits and fit the memory and the scratch.
    fn check_capture<B: Board>(
        &self,
        positions: &[SurveyPosition],
        images_per_position: usize,
        hw: &mut B,
    ) -> Result<(), RejectReason> {
        let limits = hw.pan_tilt().limits();
        let inside = positions.iter().all(|p| {
            limits.contains(hal::PanTilt {
                pan: p.pan_tilt.pan,
                tilt: p.pan_tilt.tilt,
            })
        });
        if positions.is_empty() || !inside {
            return Err(RejectReason::InvalidParameter);
        }
        let format = hw.camera().format();
        if self.scratch.len() < format.pixels() {
            return Err(RejectReason::InvalidParameter);
        }
        // Worst case a compressed image is as large as the raw one.
        let raw = (format.pixels() as u64) * u64::from(format.bits).div_ceil(8);
        let images = (positions.len() * images_per_position) as u64;
        let free = u64::from(hw.memory().free_bytes());
        let slots = (crate::downlink::MAX_STORED_IMAGES - self.downlink.stored()) as u64;
        if raw.saturating_mul(images) > free || images > slots {
            return Err(RejectReason::InvalidParameter);
        }
        Ok(())
    }

    /// Path chunks must arrive in order; a chunk resent with the same content is an accepted
    /// duplicate ([`crate::path_upload`]). Poses must be finite, within the site and within
    /// reach of the tether. Nothing is stored unless the whole chunk is valid.
    fn accept_path_chunk(&mut self, chunk: &PathChunk, tether_m: f32) -> Result<(), RejectReason> {
        let reach = self.config.site_radius_m.min(tether_m);
        if !chunk.poses.iter().all(|p| pose_in_site(p, reach)) {
            return Err(RejectReason::InvalidParameter);
        }
        let outcome = PathUpload::accept(&mut self.path, chunk)?;
        if outcome != ChunkOutcome::Duplicate {
            // A changed path: a later copy of the ended activity's command is a new command.
            self.activities.forget_ended();
        }
        Ok(())
    }
}

fn pose_in_site(p: &PlanarPose, radius: f32) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.heading.is_finite() && libm::hypotf(p.x, p.y) <= radius
}

/// The head model from an uplinked calibration, or `None` when any part is unusable.
pub fn head_from_calibration(c: &Calibration, sensor: hal::ImageFormat) -> Option<HeadModel> {
    if c.camera.width != sensor.width || c.camera.height != sensor.height {
        return None;
    }
    let left_from_right =
        isometry_from_parts(c.left_from_right.rotation, c.left_from_right.translation_m).ok()?;
    let site_from_left_at_zero = isometry_from_parts(
        c.site_from_left_at_zero.rotation,
        c.site_from_left_at_zero.translation_m,
    )
    .ok()?;
    let d = c.tilt_axis.direction;
    let p = c.tilt_axis.point_m;
    HeadModel::new(
        Intrinsics {
            fx: c.camera.fx,
            fy: c.camera.fy,
            cx: c.camera.cx,
            cy: c.camera.cy,
        },
        left_from_right,
        site_from_left_at_zero,
        Vector3::new(d[0], d[1], d[2]),
        Point3::new(p[0], p[1], p[2]),
    )
    .ok()
}
