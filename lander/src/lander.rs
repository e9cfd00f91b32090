//! The lander: one object driven by [`Lander::poll`] (DESIGN section 5). Each poll handles what
//! arrived on the link, advances the current activity by one bounded step, samples housekeeping
//! when it is due, and hands the link as much telemetry as it takes, by priority.
//!
//! Modes: idle, surveying (or capturing), localising, driving, safe. Abort works from any mode;
//! any hardware fault stops every mechanism and enters safe mode with an event saying which
//! device failed and how. Telecommand handling is in [`crate::commands`].

use hal::{Board, Instant, MassMemory, ObjectId, PanTilt, PanTiltUnit, Tether, TetherReading};
use heapless::Vec;
use nalgebra::Point3;
use protocol::{
    ActivityOutcome, AuthKey, Deframer, Event, EventCode, EventValue, Housekeeping,
    MAX_EVENT_VALUES, MissionTime, Mode, PathProgress, PathState, PlanarPose, PoseFix, Severity,
    StopReason, TelecommandVerifier,
};

use crate::activity_log::ActivityLog;
use crate::config::LanderConfig;
use crate::downlink::{Downlink, DownlinkNotice};
use crate::localise::{Device, HardwareFault, Localisation, LocaliseError};
use crate::outbox::{Outbox, Queued};
use crate::path::PathRun;
use crate::path_upload::PathUpload;
use crate::persistence::HighWaterMark;
use crate::rover_fix::RoverFix;
use crate::survey::SurveyRun;

/// What the lander is doing.
#[allow(clippy::large_enum_variant)] // no heap: the biggest activity is the survey's encoder
pub(crate) enum Activity {
    None,
    Survey(SurveyRun),
    Localise(Localisation),
    Path {
        run: PathRun,
        localisation: Option<Localisation>,
    },
}

/// The flight software.
pub struct Lander<'s> {
    pub(crate) config: LanderConfig,
    pub(crate) scratch: &'s mut [u16],
    pub(crate) verifier: TelecommandVerifier,
    pub(crate) deframer: Deframer,
    pub(crate) outbox: Outbox,
    pub(crate) downlink: Downlink,
    pub(crate) mode: Mode,
    pub(crate) activity: Activity,
    pub(crate) path: Option<PathUpload>,
    pub(crate) accepted: u32,
    pub(crate) rejected: u32,
    /// Frames dropped unanswered because they failed authentication, since boot.
    pub(crate) unauthenticated: u32,
    /// Earliest time of the next [`EventCode::UnauthenticatedFrames`] event.
    pub(crate) next_unauthenticated_event: Instant,
    /// NAKs of stale telecommands sent in this poll.
    pub(crate) stale_naks: u8,
    next_housekeeping: Instant,
    pub(crate) next_image_id: u32,
    /// The persisted anti-replay ceiling (`None` until the non-volatile memory was read).
    pub(crate) counters: Option<HighWaterMark>,
    /// The persisted image-id ceiling (`None` until the non-volatile memory was read).
    pub(crate) image_ids: Option<HighWaterMark>,
    /// The persisted telemetry-counter ceiling (`None` until the non-volatile memory was read).
    pub(crate) telemetry_counters: Option<HighWaterMark>,
    /// Records found corrupt (bit n: record n), lost until a new key is confirmed.
    pub(crate) lost_records: u8,
    /// Whether the key records were read (telecommands are refused until they are).
    pub(crate) keys_restored: bool,
    /// Whether the pending-key record read as never written: no re-keying ever began, so the
    /// provisioned key was never retired (a lost active-key record may then still re-key).
    pub(crate) never_rekeyed: bool,
    /// Whether the whole mass-memory directory was read into the image table.
    pub(crate) images_restored: bool,
    pub(crate) last_encoder: PanTilt,
    pub(crate) last_tether: TetherReading,
    pub(crate) last_fix: Option<RoverFix>,
    safe_reason: Option<HardwareFault>,
    /// Whether the first poll has stopped every mechanism.
    booted: bool,
    /// The last stop that could not be confirmed, retried every poll until it is.
    stop_unconfirmed: Option<HardwareFault>,
    pub(crate) activities: ActivityLog,
    /// Time of the current poll.
    clock: Instant,
}

impl<'s> Lander<'s> {
    /// Boots the lander in idle mode with `key` (the provisioned telecommand key; one copy,
    /// moved in) and `scratch` as its image buffer (one full frame at least for a survey; a
    /// quarter of it is the largest localisation region). Restores what the board's
    /// non-volatile memory and mass memory kept across the reset ([`crate::persistence`]).
    pub fn boot<B: Board>(
        config: LanderConfig,
        key: AuthKey,
        scratch: &'s mut [u16],
        hw: &mut B,
        now: Instant,
    ) -> Self {
        let mut lander = Self::fresh(config, key, scratch, now);
        lander.restore(hw);
        lander
    }

    fn fresh(config: LanderConfig, key: AuthKey, scratch: &'s mut [u16], now: Instant) -> Self {
        // Counter 0 until the persisted telemetry counter is read; nothing is sent before.
        let outbox = Outbox::new(key.telemetry_key(), 0);
        let verifier = TelecommandVerifier::new(key);
        let mut lander = Self {
            next_housekeeping: now,
            config,
            scratch,
            verifier,
            deframer: Deframer::new(),
            outbox,
            downlink: Downlink::new(),
            mode: Mode::Idle,
            activity: Activity::None,
            path: None,
            accepted: 0,
            rejected: 0,
            unauthenticated: 0,
            next_unauthenticated_event: now,
            stale_naks: 0,
            next_image_id: 1,
            counters: None,
            image_ids: None,
            telemetry_counters: None,
            lost_records: 0,
            keys_restored: false,
            never_rekeyed: false,
            images_restored: false,
            last_encoder: PanTilt::default(),
            last_tether: TetherReading::default(),
            last_fix: None,
            safe_reason: None,
            booted: false,
            stop_unconfirmed: None,
            activities: ActivityLog::new(),
            clock: now,
        };
        lander.event(Severity::Info, EventCode::Boot, &[]);
        lander
    }

    /// Reports the board the flight software runs on: a second [`EventCode::Boot`] event
    /// carrying `values` (the board's identity and boot facts). Only a board build calls it;
    /// the lander linked into the host simulator never does, so the ground can tell which ran.
    pub fn report_board(&mut self, values: &[EventValue]) {
        self.event(Severity::Info, EventCode::Boot, values);
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Why the lander is in safe mode after a hardware fault, if it is.
    pub fn safe_reason(&self) -> Option<HardwareFault> {
        self.safe_reason
    }

    /// The last rover fix.
    pub fn last_fix(&self) -> Option<RoverFix> {
        self.last_fix
    }

    /// The head model in use.
    pub fn head(&self) -> Option<&crate::head_model::HeadModel> {
        self.config.head.as_ref()
    }

    /// The configuration in use (including limits changed by telecommand).
    pub fn config(&self) -> &LanderConfig {
        &self.config
    }

    /// Telecommands accepted and rejected so far.
    pub fn command_counts(&self) -> (u32, u32) {
        (self.accepted, self.rejected)
    }

    /// Number of images held in mass memory for downlink.
    pub fn images_stored(&self) -> usize {
        self.downlink.stored()
    }

    /// Whether all telemetry and image data has gone out.
    pub fn downlink_idle(&self) -> bool {
        self.outbox.is_idle() && self.downlink.is_drained()
    }

    /// One bounded step of everything.
    pub fn poll<B: Board>(&mut self, hw: &mut B, now: Instant) {
        self.clock = self.clock.max(now);
        if !self.booted {
            // After a reset (a watchdog mid-drive) the mechanisms may still be moving.
            self.booted = true;
            if !self.stop_mechanisms(hw)
                && let Some(fault) = self.stop_unconfirmed
            {
                self.enter_safe(hw, fault);
            }
        } else if self.stop_unconfirmed.is_some() {
            self.stop_mechanisms(hw);
        }
        self.retry_restore(hw);
        self.receive(hw, now);
        self.step_activity(hw, now);
        self.housekeeping(hw, now);
        match self
            .downlink
            .tick(now, self.config.ack_timeout, self.config.max_announcements)
        {
            Some(DownlinkNotice::Announce(m)) => self.outbox.push(Queued::Manifest(m)),
            Some(DownlinkNotice::GaveUp(id)) => self.event(
                Severity::Warning,
                EventCode::ImageDeleted,
                &[EventValue::U32(id), EventValue::U32(0)],
            ),
            None => {}
        }
        let time = MissionTime::from_micros(now.micros);
        let ceiling = self.telemetry_ceiling(hw.nv());
        let downlink = &mut self.downlink;
        let devices = hw.devices();
        let memory = devices.memory;
        if let Err(e) = self.outbox.flush(devices.link, time, ceiling, || {
            downlink.next_chunk(memory, now)
        }) {
            let fault = HardwareFault::of(Device::Link, &e);
            self.enter_safe(hw, fault);
        }
    }

    fn housekeeping<B: Board>(&mut self, hw: &mut B, now: Instant) {
        let period = self.config.housekeeping_period;
        if period.micros == 0 || now < self.next_housekeeping {
            return;
        }
        self.next_housekeeping = now + period;
        match hw.pan_tilt().read_angles_checked() {
            Ok(a) => self.last_encoder = a,
            Err(kind) => {
                let fault = HardwareFault {
                    device: Device::PanTilt,
                    kind,
                };
                self.enter_safe(hw, fault);
            }
        }
        match hw.tether().read_checked() {
            Ok(t) => self.last_tether = t,
            Err(kind) => {
                let fault = HardwareFault {
                    device: Device::Tether,
                    kind,
                };
                self.enter_safe(hw, fault);
            }
        }
        if self.outbox.has_housekeeping() {
            return;
        }
        let sample = Housekeeping {
            mode: self.mode,
            encoder: protocol::PanTilt {
                pan: self.last_encoder.pan,
                tilt: self.last_encoder.tilt,
            },
            tether_payout_m: self.last_tether.payout_m,
            tether_tension_n: self.last_tether.tension_n,
            free_memory_bytes: hw.memory().free_bytes(),
            images_stored: self.downlink.stored().min(usize::from(u16::MAX)) as u16,
            commands_accepted: self.accepted,
            commands_rejected: self.rejected,
            frames_dropped: self.deframer.stats().dropped(),
            frames_unauthenticated: self.unauthenticated,
            packets_sent: self.outbox.packets_sent,
            last_command_counter: self.verifier.last_accepted().unwrap_or(0),
            last_activity: self.activities.report(),
        };
        self.outbox.push(Queued::Housekeeping(sample));
    }

    /// Stops every mechanism, drops the activity and enters safe mode with an event. The same
    /// fault again while already in safe mode (a dead link fails every poll) only repeats the
    /// stop: its event was sent once.
    pub(crate) fn enter_safe<B: Board>(&mut self, hw: &mut B, fault: HardwareFault) {
        self.stop_mechanisms(hw);
        if self.mode == Mode::Safe && self.safe_reason == Some(fault) {
            return;
        }
        if let Activity::Path { run, .. } = &self.activity {
            self.outbox.push(Queued::Progress(PathProgress {
                path_id: run.path_id(),
                pose_index: run.target_index(),
                total_poses: run.total_poses(),
                state: PathState::Stopped(StopReason::HardwareFault),
                deviation_m: run.deviation_m,
                tether_payout_m: self.last_tether.payout_m,
            }));
        }
        let code = match fault.device {
            Device::PanTilt => EventCode::PanTiltFault,
            Device::Drive => EventCode::DriveFault,
            Device::Tether => EventCode::TetherFault,
            Device::Link => EventCode::LinkFault,
            Device::Leds => EventCode::RoverFixLost,
            Device::Memory if fault.kind == hal::ErrorKind::Full => EventCode::StorageFull,
            Device::Camera | Device::Memory => EventCode::CaptureFailed,
        };
        self.event(
            Severity::Critical,
            code,
            &[
                EventValue::U32(fault.device as u32),
                EventValue::U32(error_kind_code(fault.kind)),
            ],
        );
        self.safe_reason = Some(fault);
        self.discard_open_image(hw);
        self.end_activity(ActivityOutcome::Stopped(StopReason::HardwareFault));
        self.activity = Activity::None;
        self.set_mode(Mode::Safe);
    }

    /// Stops the drive, the pan-tilt and the LEDs, each retried up to [`crate::safe_stop::STOP_ATTEMPTS`] times,
    /// and confirms the drive stopped by its status. A stop that cannot be confirmed is a
    /// critical [`EventCode::StopUnconfirmed`] (once, until it is confirmed) and is tried again
    /// every poll. Returns whether every stop was confirmed.
    pub(crate) fn stop_mechanisms<B: Board>(&mut self, hw: &mut B) -> bool {
        let failure = crate::safe_stop::stop_all(hw);
        if let Some(f) = failure
            && self.stop_unconfirmed != Some(f)
        {
            self.event(
                Severity::Critical,
                EventCode::StopUnconfirmed,
                &[
                    EventValue::U32(f.device as u32),
                    EventValue::U32(error_kind_code(f.kind)),
                ],
            );
        }
        self.stop_unconfirmed = failure;
        failure.is_none()
    }

    /// Deletes the image a survey dropped part-way was writing (unsealed, it would hold memory
    /// and never be announced).
    pub(crate) fn discard_open_image<B: Board>(&mut self, hw: &mut B) {
        if let Activity::Survey(run) = &self.activity
            && let Some(id) = run.open_image()
        {
            let _ = hw.memory().delete(id);
        }
    }

    /// Ends the running activity with `outcome` and returns to idle.
    pub(crate) fn finish_activity(&mut self, outcome: ActivityOutcome) {
        self.end_activity(outcome);
        self.activity = Activity::None;
        self.set_mode(Mode::Idle);
    }

    /// Records how the running activity's command ended and acknowledges its completion.
    pub(crate) fn end_activity(&mut self, outcome: ActivityOutcome) {
        let outbox = &mut self.outbox;
        self.activities
            .end(outcome, self.clock, |ack| outbox.push(Queued::Ack(ack)));
    }

    pub(crate) fn set_mode(&mut self, mode: Mode) {
        if self.mode != mode {
            self.mode = mode;
            self.event(
                Severity::Info,
                EventCode::ModeChanged,
                &[EventValue::U32(mode_code(mode))],
            );
        }
        if mode != Mode::Safe {
            self.safe_reason = None;
        }
    }

    pub(crate) fn event(&mut self, severity: Severity, code: EventCode, values: &[EventValue]) {
        let mut v: Vec<EventValue, MAX_EVENT_VALUES> = Vec::new();
        for value in values.iter().take(MAX_EVENT_VALUES) {
            let _ = v.push(*value);
        }
        self.outbox.push(Queued::Event(Event {
            severity,
            code,
            values: v,
        }));
    }

    pub(crate) fn report_fix(&mut self, fix: &RoverFix) {
        self.last_fix = Some(*fix);
        let sp = fix.sigma_position_m * fix.sigma_position_m;
        let sh = fix.sigma_heading_rad * fix.sigma_heading_rad;
        self.outbox.push(Queued::PoseFix(PoseFix {
            pose: PlanarPose {
                x: fix.position.x,
                y: fix.position.y,
                heading: fix.heading,
            },
            z_m: fix.position.z,
            pitch: fix.pitch,
            roll: fix.roll,
            // Upper triangle of the (x, y, heading) covariance: xx, xy, xθ, yy, yθ, θθ.
            covariance: [sp, 0.0, 0.0, sp, 0.0, sh],
            leds_used: fix.leds_used,
            residual_m: fix.residual_rms_m,
        }));
    }

    pub(crate) fn fix_lost(&mut self, error: LocaliseError) {
        self.event(
            Severity::Warning,
            EventCode::RoverFixLost,
            &[EventValue::U32(localise_code(error))],
        );
    }

    /// Starts a localisation for the rover predicted at `pose`.
    pub(crate) fn start_localisation(&mut self, pose: PlanarPose) {
        let z = self.config.rover_ground_z_m + led_height(&self.config);
        self.activity = Activity::Localise(Localisation::new(
            Point3::new(pose.x, pose.y, z),
            Some(pose.heading),
        ));
        self.set_mode(Mode::Localising);
    }

    /// Starts executing `run`.
    pub(crate) fn start_path(&mut self, run: PathRun) {
        let first = run.predicted();
        let z = self.config.rover_ground_z_m + led_height(&self.config);
        self.activity = Activity::Path {
            run,
            localisation: Some(Localisation::new(
                Point3::new(first.x, first.y, z),
                Some(first.heading),
            )),
        };
        self.set_mode(Mode::Driving);
    }

    /// Deletes an acknowledged image from memory.
    pub(crate) fn delete_image<M: MassMemory>(&mut self, memory: &mut M, image_id: u32) {
        let _ = memory.delete(ObjectId(image_id));
        let _ = memory.delete(crate::persistence::manifest_object(image_id));
        self.event(
            Severity::Info,
            EventCode::ImageDeleted,
            &[EventValue::U32(image_id)],
        );
    }
}

/// Mean LED height above the rover's ground point: what the head aims at.
pub(crate) fn led_height(config: &LanderConfig) -> f32 {
    let leds = &config.localise.layout.leds;
    if leds.is_empty() {
        return 0.0;
    }
    leds.iter().map(|p| p.z).sum::<f32>() / leds.len() as f32
}

/// Numeric mode for event values (index in [`Mode`]).
pub fn mode_code(mode: Mode) -> u32 {
    match mode {
        Mode::Idle => 0,
        Mode::Surveying => 1,
        Mode::Capturing => 2,
        Mode::Localising => 3,
        Mode::Driving => 4,
        Mode::Safe => 5,
        _ => u32::MAX,
    }
}

/// Numeric stop reason for event values (index in [`StopReason`]).
pub fn stop_code(reason: StopReason) -> u32 {
    match reason {
        StopReason::Aborted => 0,
        StopReason::Deviation => 1,
        StopReason::Heading => 2,
        StopReason::TetherPayout => 3,
        StopReason::TetherTension => 4,
        StopReason::LostFix => 5,
        StopReason::DriveFault => 6,
        StopReason::HardwareFault => 7,
        _ => u32::MAX,
    }
}

/// Numeric device error kind for event values.
pub fn error_kind_code(kind: hal::ErrorKind) -> u32 {
    match kind {
        hal::ErrorKind::Timeout => 0,
        hal::ErrorKind::Busy => 1,
        hal::ErrorKind::OutOfRange => 2,
        hal::ErrorKind::Stalled => 3,
        hal::ErrorKind::SensorFault => 4,
        hal::ErrorKind::Full => 5,
        hal::ErrorKind::NotFound => 6,
        _ => 7,
    }
}

/// Numeric localisation failure for event values.
pub fn localise_code(error: LocaliseError) -> u32 {
    match error {
        LocaliseError::NotCalibrated => 0,
        LocaliseError::NotInView => 1,
        LocaliseError::ScratchTooSmall => 2,
        LocaliseError::Spots(_) => 3,
        LocaliseError::Fit(_) => 4,
        LocaliseError::SettleTimeout => 5,
        LocaliseError::Hardware(_) => 6,
    }
}
