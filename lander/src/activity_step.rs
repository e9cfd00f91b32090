//! The running activity's step of each poll (DESIGN section 5): survey, localisation and path
//! execution advance by one bounded step, and what each step produced (a stored image, a fix,
//! a finished path, a fault) becomes telemetry, a mode change or safe mode.

use hal::{Board, Instant, MassMemory, ObjectId};
use nalgebra::Point3;
use protocol::{ActivityOutcome, EventCode, EventValue, Mode, PathProgress, PathState, Severity};

use crate::lander::{Activity, Lander, led_height, stop_code};
use crate::localise::{Device, HardwareFault, Localisation, LocaliseError, LocaliseOutcome};
use crate::outbox::Queued;
use crate::path::PathRequest;
use crate::persistence::reserve_image_id;
use crate::rover_fix::RoverFix;
use crate::survey::{SurveyConfig, SurveyError, SurveyOutcome};

/// Attempts to find a free image id before a capture gives up.
const IMAGE_ID_ATTEMPTS: usize = 16;

impl Lander<'_> {
    pub(crate) fn step_activity<B: Board>(&mut self, hw: &mut B, now: Instant) {
        match &mut self.activity {
            Activity::None => {}
            Activity::Survey(run) => {
                let config = SurveyConfig {
                    settle_timeout: self.config.settle_timeout,
                    rows_per_poll: self.config.rows_per_poll,
                };
                let next_id = &mut self.next_image_id;
                let image_ids = &mut self.image_ids;
                let room = self.downlink.has_room();
                let d = hw.devices();
                let nv = d.nv;
                let outcome = run.poll(
                    &config,
                    d.pan_tilt,
                    d.camera,
                    d.memory,
                    self.scratch,
                    |memory: &mut B::Memory| {
                        let id = allocate_image_id(next_id, memory, room)?;
                        reserve_image_id(&mut *nv, image_ids, id).then_some(id)
                    },
                    now,
                );
                let plan_id = u32::from(run.plan_id());
                self.on_survey(outcome, plan_id, hw);
            }
            Activity::Localise(localisation) => {
                let d = hw.devices();
                let outcome = localisation.poll(
                    self.config.head.as_ref(),
                    &self.config.localise,
                    d.pan_tilt,
                    d.camera,
                    d.leds,
                    self.scratch,
                    now,
                );
                match outcome {
                    LocaliseOutcome::Busy => {}
                    LocaliseOutcome::Fixed(fix, _) => {
                        self.report_fix(&fix);
                        self.finish_activity(ActivityOutcome::Completed);
                    }
                    LocaliseOutcome::Failed(error) => {
                        if let Some(fault) = hardware_of(error) {
                            self.enter_safe(hw, fault);
                        } else {
                            self.fix_lost(error);
                            self.finish_activity(ActivityOutcome::Failed);
                        }
                    }
                }
            }
            Activity::Path { run, localisation } => {
                let limits = self.config.limits;
                let timeout = self.config.drive_timeout;
                let mut fixed: Option<RoverFix> = None;
                let mut lost: Option<LocaliseError> = None;
                let d = hw.devices();
                let request = match localisation {
                    Some(l) => match l.poll(
                        self.config.head.as_ref(),
                        &self.config.localise,
                        &mut *d.pan_tilt,
                        &mut *d.camera,
                        &mut *d.leds,
                        self.scratch,
                        now,
                    ) {
                        LocaliseOutcome::Busy => None,
                        LocaliseOutcome::Fixed(fix, _) => {
                            fixed = Some(fix);
                            *localisation = None;
                            Some(run.on_fix(Some(&fix), &limits, &mut *d.drive, timeout, now))
                        }
                        LocaliseOutcome::Failed(error) => match hardware_of(error) {
                            Some(fault) => Some(PathRequest::Fault(fault)),
                            None => {
                                *localisation = None;
                                lost = Some(error);
                                Some(run.on_fix(None, &limits, &mut *d.drive, timeout, now))
                            }
                        },
                    },
                    None => {
                        Some(run.poll_motion(&limits, &mut *d.drive, &mut *d.tether, timeout, now))
                    }
                };
                let progress = PathProgress {
                    path_id: run.path_id(),
                    pose_index: run.target_index(),
                    total_poses: run.total_poses(),
                    state: PathState::Running,
                    deviation_m: run.deviation_m,
                    tether_payout_m: self.last_tether.payout_m,
                };
                if let Some(fix) = fixed {
                    self.report_fix(&fix);
                    self.outbox.push(Queued::Progress(progress));
                }
                if let Some(error) = lost {
                    self.fix_lost(error);
                }
                if let Some(request) = request {
                    self.on_path_request(request, progress, hw);
                }
            }
        }
    }

    fn on_survey<B: Board>(&mut self, outcome: SurveyOutcome, plan_id: u32, hw: &mut B) {
        match outcome {
            SurveyOutcome::Busy => {}
            SurveyOutcome::Stored(manifest, kept) => {
                // Without its manifest object the image would not survive a reset; it is still
                // sent now (a warning says so).
                if !kept {
                    self.event(
                        Severity::Warning,
                        EventCode::StorageFull,
                        &[EventValue::U32(manifest.image_id), EventValue::U32(3)],
                    );
                }
                // Room was checked when the id was allocated.
                let _ = self.downlink.add(manifest);
                self.outbox.push(Queued::Manifest(manifest));
                self.event(
                    Severity::Info,
                    EventCode::ImageStored,
                    &[
                        EventValue::U32(manifest.image_id),
                        EventValue::U32(manifest.byte_len),
                    ],
                );
            }
            SurveyOutcome::Done => {
                self.event(
                    Severity::Info,
                    EventCode::SurveyCompleted,
                    &[EventValue::U32(plan_id)],
                );
                self.finish_activity(ActivityOutcome::Completed);
            }
            SurveyOutcome::Failed(SurveyError::SettleTimeout) => {
                let fault = HardwareFault {
                    device: Device::PanTilt,
                    kind: hal::ErrorKind::Timeout,
                };
                self.enter_safe(hw, fault);
            }
            SurveyOutcome::Failed(error) => {
                let code = match error {
                    SurveyError::StorageFull | SurveyError::TooManyImages => EventCode::StorageFull,
                    _ => EventCode::CaptureFailed,
                };
                self.event(
                    Severity::Warning,
                    code,
                    &[EventValue::U32(plan_id), EventValue::U32(error as u32)],
                );
                self.finish_activity(ActivityOutcome::Failed);
            }
            SurveyOutcome::Fault(fault) => self.enter_safe(hw, fault),
        }
    }

    fn on_path_request<B: Board>(
        &mut self,
        request: PathRequest,
        mut progress: PathProgress,
        hw: &mut B,
    ) {
        match request {
            PathRequest::Moving => {}
            PathRequest::Localise(pose) => {
                let z = self.config.rover_ground_z_m + led_height(&self.config);
                if let Activity::Path { localisation, .. } = &mut self.activity {
                    *localisation = Some(Localisation::new(
                        Point3::new(pose.x, pose.y, z),
                        Some(pose.heading),
                    ));
                }
            }
            PathRequest::Completed => {
                progress.state = PathState::Completed;
                progress.pose_index = progress.total_poses;
                self.outbox.push(Queued::Progress(progress));
                self.event(
                    Severity::Info,
                    EventCode::PathCompleted,
                    &[EventValue::U32(u32::from(progress.path_id))],
                );
                self.finish_activity(ActivityOutcome::Completed);
            }
            PathRequest::Stop(reason) => {
                self.stop_mechanisms(hw);
                progress.state = PathState::Stopped(reason);
                self.outbox.push(Queued::Progress(progress));
                self.event(
                    Severity::Error,
                    EventCode::PathStopped,
                    &[
                        EventValue::U32(u32::from(progress.path_id)),
                        EventValue::U32(stop_code(reason)),
                        EventValue::F32(progress.deviation_m),
                    ],
                );
                self.end_activity(ActivityOutcome::Stopped(reason));
                self.activity = Activity::None;
                self.set_mode(Mode::Safe);
            }
            PathRequest::Fault(fault) => self.enter_safe(hw, fault),
        }
    }
}

fn allocate_image_id<M: MassMemory>(next: &mut u32, memory: &mut M, room: bool) -> Option<u32> {
    if !room {
        return None;
    }
    for _ in 0..IMAGE_ID_ATTEMPTS {
        let id = (*next).max(1);
        *next = id.wrapping_add(1);
        // Only "no such object" means free: a memory that fails to answer says nothing of the
        // id, and reusing it could overwrite an image not yet downlinked.
        if let Err(e) = memory.len(ObjectId(id))
            && hal::Error::kind(&e) == hal::ErrorKind::NotFound
        {
            return Some(id);
        }
    }
    None
}

fn hardware_of(error: LocaliseError) -> Option<HardwareFault> {
    match error {
        LocaliseError::Hardware(fault) => Some(fault),
        LocaliseError::SettleTimeout => Some(HardwareFault {
            device: Device::PanTilt,
            kind: hal::ErrorKind::Timeout,
        }),
        _ => None,
    }
}
