//! The lander: one object driven by [`Lander::poll`] (DESIGN section 5). Each poll handles what
//! arrived on the link, advances the current activity by one bounded step, samples housekeeping
//! when it is due, and hands the link as much telemetry as it takes, by priority.
//!
//! Modes: idle, surveying (or capturing), localising, driving, safe. Abort works from any mode;
//! any hardware fault stops every mechanism and enters safe mode with an event saying which
//! device failed and how. Telecommand handling is in [`crate::commands`].

use hal::{
    Board, Instant, Link, MassMemory, ObjectId, PanTilt, PanTiltUnit, Tether, TetherReading,
};
use heapless::Vec;
use nalgebra::Point3;
use protocol::{
    ActivityOutcome, AuthKey, CommandAck, CommandStatus, DeframeEvent, Deframer, Event, EventCode,
    EventValue, Housekeeping, MAX_EVENT_VALUES, MTU, MissionTime, Mode, PathProgress, PathState,
    PlanarPose, PoseFix, Severity, StopReason, TelecommandVerifier,
};

use crate::activity_log::{ActivityCommand, ActivityLog, CommandId, Duplicate, completed};
use crate::config::{LanderConfig, RX_BYTES_PER_POLL};
use crate::downlink::{Downlink, DownlinkNotice};
use crate::localise::{Device, HardwareFault, Localisation, LocaliseError, LocaliseOutcome};
use crate::outbox::{Outbox, Queued};
use crate::path::{PathRequest, PathRun};
use crate::path_upload::PathUpload;
use crate::persistence::{HighWaterMark, reserve_image_id};
use crate::rover_fix::RoverFix;
use crate::survey::{SurveyConfig, SurveyError, SurveyOutcome, SurveyRun};

/// Attempts to find a free image id before a capture gives up.
const IMAGE_ID_ATTEMPTS: usize = 16;
/// Shortest time between two [`EventCode::UnauthenticatedFrames`] events.
pub const UNAUTHENTICATED_EVENT_PERIOD: hal::Duration = hal::Duration::from_secs(60);
/// Most NAKs for authentic but stale or malformed telecommands (a replayed copy) in one poll;
/// more are counted as rejected and not answered.
pub const STALE_NAKS_PER_POLL: u8 = 4;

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
    deframer: Deframer,
    pub(crate) outbox: Outbox,
    pub(crate) downlink: Downlink,
    pub(crate) mode: Mode,
    pub(crate) activity: Activity,
    pub(crate) path: Option<PathUpload>,
    pub(crate) accepted: u32,
    pub(crate) rejected: u32,
    /// Frames dropped unanswered because they failed authentication, since boot.
    unauthenticated: u32,
    /// Earliest time of the next [`EventCode::UnauthenticatedFrames`] event.
    next_unauthenticated_event: Instant,
    /// NAKs of stale telecommands sent in this poll.
    stale_naks: u8,
    next_housekeeping: Instant,
    pub(crate) next_image_id: u32,
    /// The persisted anti-replay ceiling (`None` until the non-volatile memory was read).
    pub(crate) counters: Option<HighWaterMark>,
    /// The persisted image-id ceiling (`None` until the non-volatile memory was read).
    pub(crate) image_ids: Option<HighWaterMark>,
    last_encoder: PanTilt,
    pub(crate) last_tether: TetherReading,
    last_fix: Option<RoverFix>,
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
        let verifier = TelecommandVerifier::new(key);
        let mut lander = Self {
            next_housekeeping: now,
            config,
            scratch,
            verifier,
            deframer: Deframer::new(),
            outbox: Outbox::new(),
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
        let downlink = &mut self.downlink;
        let devices = hw.devices();
        let memory = devices.memory;
        if let Err(e) = self
            .outbox
            .flush(devices.link, time, || downlink.next_chunk(memory, now))
        {
            let fault = HardwareFault::of(Device::Link, &e);
            self.enter_safe(hw, fault);
        }
    }

    fn receive<B: Board>(&mut self, hw: &mut B, now: Instant) {
        let mut bytes = [0u8; 256];
        let mut packet = [0u8; MTU];
        let mut budget = RX_BYTES_PER_POLL;
        self.stale_naks = 0;
        while budget > 0 {
            let want = budget.min(bytes.len());
            let n = match hw.link().read(bytes.get_mut(..want).unwrap_or_default()) {
                Ok(n) => n.min(want),
                Err(e) => {
                    let fault = HardwareFault::of(Device::Link, &e);
                    self.enter_safe(hw, fault);
                    return;
                }
            };
            if n == 0 {
                break;
            }
            budget -= n;
            for &byte in bytes.get(..n).unwrap_or_default() {
                let mut len = None;
                if let Some(DeframeEvent::Frame(frame)) = self.deframer.push(byte)
                    && let Some(dst) = packet.get_mut(..frame.len())
                {
                    dst.copy_from_slice(frame);
                    len = Some(frame.len());
                }
                if let Some(len) = len {
                    self.handle_packet(packet.get(..len).unwrap_or_default(), hw, now);
                }
            }
        }
    }

    fn handle_packet<B: Board>(&mut self, bytes: &[u8], hw: &mut B, now: Instant) {
        let mut then_completed = None;
        let key_id_before = self.verifier.key_id();
        let (sequence_count, counter, status) =
            match protocol::parse_telecommand(bytes, &mut self.verifier) {
                Ok((header, command)) => {
                    // Persisted before the command takes effect: after a reset it is refused.
                    let persisted = self.persist_counter(hw, header.counter);
                    self.persist_confirmed_key(hw, key_id_before);
                    let id = CommandId {
                        sequence_count: header.primary.sequence_count,
                        counter: header.counter,
                    };
                    let activity = ActivityCommand::of(&command, telecommand_payload(bytes));
                    // (A path chunk forgets the ended activity itself, unless it is a duplicate.)
                    let changes_state = matches!(
                        command,
                        protocol::Telecommand::SetCalibration(_)
                            | protocol::Telecommand::SetLimits(_)
                    );
                    let window = self.config.duplicate_window;
                    let duplicate = match &activity {
                        Some(a) => self.activities.check(a, id, now, window),
                        None => Duplicate::No,
                    };
                    let status = match (persisted, duplicate) {
                        (Err(reason), _) => Err(reason),
                        // A copy sent again because its acknowledgement was lost: accepted
                        // again, not executed again.
                        (Ok(()), Duplicate::OfRunning) => Ok(()),
                        (Ok(()), Duplicate::OfEnded) => {
                            let outcome = self
                                .activities
                                .report()
                                .map_or(ActivityOutcome::Completed, |r| r.outcome);
                            then_completed = Some(completed(id, outcome));
                            Ok(())
                        }
                        (Ok(()), Duplicate::No) => self.execute(command, hw, now).inspect(|()| {
                            if let Some(a) = activity {
                                self.activities.begin(a, id);
                            } else if changes_state {
                                self.activities.forget_ended();
                            }
                        }),
                    };
                    let status = match status {
                        Ok(()) => CommandStatus::Accepted,
                        Err(reason) => CommandStatus::Rejected(reason),
                    };
                    (header.primary.sequence_count, header.counter, status)
                }
                Err(error) if !passed_authentication(&error) => {
                    // Not from the ground (or damaged on the way): nothing in it can be trusted,
                    // not even the sequence count to answer, so it is counted and dropped. A NAK
                    // for each would let a flood crowd real acknowledgements and events out of
                    // the downlink queue.
                    self.drop_unauthenticated(now);
                    return;
                }
                Err(error) => {
                    // Authentic but stale or malformed: the ground needs the NAK (a "replayed"
                    // answer proves an earlier copy was accepted), but a recorded frame replayed
                    // in a flood gets at most `STALE_NAKS_PER_POLL` answers a poll.
                    self.rejected = self.rejected.saturating_add(1);
                    if self.stale_naks >= STALE_NAKS_PER_POLL {
                        return;
                    }
                    self.stale_naks += 1;
                    let sequence = match (bytes.get(2), bytes.get(3)) {
                        (Some(&a), Some(&b)) => u16::from_be_bytes([a & 0x3f, b]),
                        _ => 0,
                    };
                    let counter = match bytes.get(15..19) {
                        Some(&[a, b, c, d]) => u32::from_be_bytes([a, b, c, d]),
                        _ => 0,
                    };
                    let reason = protocol::RejectReason::from(error);
                    self.outbox.push(Queued::Ack(CommandAck {
                        sequence_count: sequence,
                        counter,
                        status: CommandStatus::Rejected(reason),
                    }));
                    return;
                }
            };
        match status {
            CommandStatus::Rejected(_) => self.rejected = self.rejected.saturating_add(1),
            _ => self.accepted = self.accepted.saturating_add(1),
        }
        self.outbox.push(Queued::Ack(CommandAck {
            sequence_count,
            counter,
            status,
        }));
        if let Some(ack) = then_completed {
            self.outbox.push(Queued::Ack(ack));
        }
    }

    /// Counts an unauthenticated frame; says so in an event at most once per
    /// [`UNAUTHENTICATED_EVENT_PERIOD`].
    fn drop_unauthenticated(&mut self, now: Instant) {
        self.unauthenticated = self.unauthenticated.saturating_add(1);
        if now >= self.next_unauthenticated_event {
            self.next_unauthenticated_event = now + UNAUTHENTICATED_EVENT_PERIOD;
            self.event(
                Severity::Warning,
                EventCode::UnauthenticatedFrames,
                &[EventValue::U32(self.unauthenticated)],
            );
        }
    }

    fn step_activity<B: Board>(&mut self, hw: &mut B, now: Instant) {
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
            SurveyOutcome::Stored(manifest) => {
                // Without its manifest object the image would not survive a reset; it is still
                // sent now (a warning says so).
                if crate::persistence::store_manifest(hw.memory(), &manifest).is_err() {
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
    fn end_activity(&mut self, outcome: ActivityOutcome) {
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

    fn report_fix(&mut self, fix: &RoverFix) {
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

    fn fix_lost(&mut self, error: LocaliseError) {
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

/// The payload bytes of an authenticated telecommand packet (between its secondary header and
/// its tag); empty if the packet is shorter than its overhead.
fn telecommand_payload(packet: &[u8]) -> &[u8] {
    use protocol::packet::{CRC_LEN, TC_OVERHEAD};
    let start = TC_OVERHEAD - protocol::TAG_LEN - CRC_LEN;
    let end = packet.len().saturating_sub(protocol::TAG_LEN + CRC_LEN);
    packet.get(start..end).unwrap_or_default()
}

/// Whether a telecommand refused with `error` had a valid tag (it failed a later check: the
/// anti-replay counter or the payload). Anything else, including any error this version does
/// not know, is treated as unauthenticated.
fn passed_authentication(error: &protocol::Error) -> bool {
    use protocol::Error as E;
    matches!(
        error,
        E::ReplayedCounter { .. }
            | E::OldCounter { .. }
            | E::EmptyPayload
            | E::UnknownMessageType(_)
            | E::MalformedPayload(_)
            | E::TrailingPayloadBytes { .. }
    )
}

/// Mean LED height above the rover's ground point: what the head aims at.
fn led_height(config: &LanderConfig) -> f32 {
    let leds = &config.localise.layout.leds;
    if leds.is_empty() {
        return 0.0;
    }
    leds.iter().map(|p| p.z).sum::<f32>() / leds.len() as f32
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
