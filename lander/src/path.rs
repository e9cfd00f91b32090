//! Path execution (paper section 1.2, DESIGN section 5.3): follow the uplinked list of poses by
//! turn-then-drive steps, re-localise the rover from its LEDs after each step, correct the next
//! step from the measured pose, and stop when a safety limit is passed: cross-track or heading
//! deviation, tether payout or tension, repeated lost fixes, a drive fault or a drive that does
//! not move the rover.
//!
//! A step drives at most `max_drive_step_m`, so a long segment is several steps, each corrected
//! from a fresh fix; a pose counts as reached within [`ARRIVAL_TOLERANCE_M`]; at the last pose the
//! rover also turns to the pose's heading. A fix off the commanded heading is retaken (it counts
//! as a lost fix) before the path stops on the heading: one wrong LED assignment must not end it.

use hal::Error as _;
use hal::{DriveStatus, Duration, Instant, RoverDrive, Tether};
use heapless::Vec;
use protocol::{MAX_LOST_FIXES_LIMIT, MAX_PATH_POSES, PlanarPose, SafetyLimits, StopReason};

use crate::localise::{Device, HardwareFault};
use crate::rover_fix::RoverFix;

/// A pose counts as reached when the rover is this close, metres.
pub const ARRIVAL_TOLERANCE_M: f32 = 0.02;
/// The final heading counts as reached within this, radians (≈ 2°).
pub const ARRIVAL_HEADING_TOLERANCE_RAD: f32 = 0.035;
/// Smaller turns than this are skipped, radians.
pub const MIN_TURN_RAD: f32 = 0.01;
/// Most turn-drive-fix steps spent on one pose before the path stops.
pub const MAX_STEPS_PER_POSE: u8 = 12;
/// A drive that moves the rover less than this fraction of what was commanded is a stall.
pub const MIN_PROGRESS_FRACTION: f32 = 0.2;
/// Drives shorter than this are not checked for progress, metres.
pub const PROGRESS_CHECK_MIN_M: f32 = 0.05;

/// What the executor wants next.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum PathRequest {
    /// Localise the rover; it is expected near this pose.
    Localise(PlanarPose),
    /// A motion is under way or just started; poll again.
    Moving,
    /// The path is done.
    Completed,
    /// Stop the path for this reason.
    Stop(StopReason),
    /// A device failed.
    Fault(HardwareFault),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Turn { then_drive: f32 },
    Drive { commanded: f32 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    NeedFix,
    Moving { motion: Motion, deadline: Instant },
}

/// A path being executed.
#[derive(Debug, Clone)]
pub struct PathRun {
    path_id: u16,
    poses: Vec<PlanarPose, MAX_PATH_POSES>,
    /// Index of the pose being driven to.
    target: usize,
    phase: Phase,
    predicted: PlanarPose,
    /// Pose at the start of the last motion (the last fix).
    last_fix: Option<PlanarPose>,
    /// Heading the last motion should have left the rover in.
    expected_heading: Option<f32>,
    /// Start of the segment being driven, for the cross-track deviation.
    segment_start: PlanarPose,
    lost_fixes: u8,
    steps_on_pose: u8,
    /// Cross-track deviation at the last fix, metres.
    pub deviation_m: f32,
}

/// Angle wrapped to (−π, π].
pub fn wrap_angle(a: f32) -> f32 {
    libm::remainderf(a, core::f32::consts::TAU)
}

impl PathRun {
    /// Starts a run over `poses` (the first is where the rover is expected to start).
    pub fn new(path_id: u16, poses: Vec<PlanarPose, MAX_PATH_POSES>) -> Self {
        let first = poses.first().copied().unwrap_or_default();
        Self {
            path_id,
            poses,
            target: 1,
            phase: Phase::NeedFix,
            predicted: first,
            last_fix: None,
            expected_heading: None,
            segment_start: first,
            lost_fixes: 0,
            steps_on_pose: 0,
            deviation_m: 0.0,
        }
    }

    /// The path identifier.
    pub fn path_id(&self) -> u16 {
        self.path_id
    }

    /// Index of the pose being driven to.
    pub fn target_index(&self) -> u16 {
        self.target.min(usize::from(u16::MAX)) as u16
    }

    /// Number of poses.
    pub fn total_poses(&self) -> u16 {
        self.poses.len().min(usize::from(u16::MAX)) as u16
    }

    /// Where the rover should be now.
    pub fn predicted(&self) -> PlanarPose {
        self.predicted
    }

    /// Advances a motion in progress, checking the tether and the drive; call every poll while
    /// the last request was [`PathRequest::Moving`].
    pub fn poll_motion<D: RoverDrive, T: Tether>(
        &mut self,
        limits: &SafetyLimits,
        drive: &mut D,
        tether: &mut T,
        drive_timeout: Duration,
        now: Instant,
    ) -> PathRequest {
        let Phase::Moving { motion, deadline } = self.phase else {
            return PathRequest::Localise(self.predicted);
        };
        match tether.read_checked() {
            Ok(t) if t.payout_m > limits.max_tether_payout_m => {
                return PathRequest::Stop(StopReason::TetherPayout);
            }
            Ok(t) if t.tension_n > limits.max_tether_tension_n => {
                return PathRequest::Stop(StopReason::TetherTension);
            }
            Ok(_) => {}
            Err(kind) => return fault(Device::Tether, kind),
        }
        let status = match drive.status_checked() {
            Ok(s) => s,
            Err(kind) => return fault(Device::Drive, kind),
        };
        match status {
            DriveStatus::Faulted(_) => PathRequest::Stop(StopReason::DriveFault),
            DriveStatus::Moving { .. } if now >= deadline => {
                PathRequest::Stop(StopReason::DriveFault)
            }
            DriveStatus::Moving { .. } => PathRequest::Moving,
            DriveStatus::Idle => match motion {
                Motion::Turn { then_drive } if then_drive > 0.0 => {
                    if let Err(e) = drive.start_drive(then_drive) {
                        return fault(Device::Drive, e.kind());
                    }
                    let (s, c) = libm::sincosf(self.predicted.heading);
                    self.predicted.x += c * then_drive;
                    self.predicted.y += s * then_drive;
                    self.phase = Phase::Moving {
                        motion: Motion::Drive {
                            commanded: then_drive,
                        },
                        deadline: now + drive_timeout,
                    };
                    PathRequest::Moving
                }
                _ => {
                    self.phase = Phase::NeedFix;
                    PathRequest::Localise(self.predicted)
                }
            },
        }
    }

    /// Takes a fresh fix (or the failure to get one) and decides the next motion.
    pub fn on_fix<D: RoverDrive>(
        &mut self,
        fix: Option<&RoverFix>,
        limits: &SafetyLimits,
        drive: &mut D,
        drive_timeout: Duration,
        now: Instant,
    ) -> PathRequest {
        // A fix with a NaN in it would pass every limit below: it counts as lost.
        let Some(fix) = fix.filter(|f| f.is_finite()) else {
            return self.retake(limits, StopReason::LostFix);
        };
        let measured = PlanarPose {
            x: fix.position.x,
            y: fix.position.y,
            heading: fix.heading,
        };
        // Limits against the plan: cross-track distance from the segment, heading against what
        // the last motion commanded.
        let Some(&target) = self.poses.get(self.target) else {
            return PathRequest::Completed;
        };
        self.deviation_m = cross_track(&self.segment_start, &target, &measured);
        if self.deviation_m > limits.max_deviation_m {
            return PathRequest::Stop(StopReason::Deviation);
        }
        if let Some(expected) = self.expected_heading
            && libm::fabsf(wrap_angle(measured.heading - expected)) > limits.max_heading_error_rad
        {
            // One fix off the commanded heading may be a wrong LED assignment (two well-seen
            // LEDs and a stray candidate fit a tilted rover turned tens of degrees), which a
            // retake with fresh image noise does not repeat: it counts as a lost fix and is
            // retaken without moving.
            return self.retake(limits, StopReason::Heading);
        }
        self.lost_fixes = 0;
        if let (Some(before), Phase::NeedFix) = (self.last_fix, self.phase) {
            let commanded = distance(&before, &self.predicted);
            let moved = distance(&before, &measured);
            if commanded > PROGRESS_CHECK_MIN_M && moved < MIN_PROGRESS_FRACTION * commanded {
                return PathRequest::Stop(StopReason::DriveFault);
            }
        }
        self.last_fix = Some(measured);
        self.predicted = measured;
        self.next_motion(measured, limits, drive, drive_timeout, now)
    }

    /// A fix lost, or not trusted (`reason`): localise again where the rover is predicted,
    /// without moving, or stop for `reason` once more than `max_lost_fixes` (at most
    /// [`MAX_LOST_FIXES_LIMIT`]) fixes in a row were lost or not trusted.
    fn retake(&mut self, limits: &SafetyLimits, reason: StopReason) -> PathRequest {
        self.lost_fixes = self.lost_fixes.saturating_add(1);
        if self.lost_fixes > limits.max_lost_fixes.min(MAX_LOST_FIXES_LIMIT) {
            return PathRequest::Stop(reason);
        }
        PathRequest::Localise(self.predicted)
    }

    fn next_motion<D: RoverDrive>(
        &mut self,
        measured: PlanarPose,
        limits: &SafetyLimits,
        drive: &mut D,
        drive_timeout: Duration,
        now: Instant,
    ) -> PathRequest {
        // Bounded: each pass either starts a motion or advances to the next pose.
        for _ in 0..self.poses.len().saturating_add(1) {
            let Some(&target) = self.poses.get(self.target) else {
                return PathRequest::Completed;
            };
            let last = self.target + 1 >= self.poses.len();
            let dist = distance(&measured, &target);
            if dist <= ARRIVAL_TOLERANCE_M {
                let heading_error = wrap_angle(target.heading - measured.heading);
                if last && libm::fabsf(heading_error) > ARRIVAL_HEADING_TOLERANCE_RAD {
                    return self.start(heading_error, 0.0, limits, drive, drive_timeout, now);
                }
                self.segment_start = target;
                self.target += 1;
                self.steps_on_pose = 0;
                continue;
            }
            self.steps_on_pose = self.steps_on_pose.saturating_add(1);
            if self.steps_on_pose > MAX_STEPS_PER_POSE {
                return PathRequest::Stop(StopReason::Deviation);
            }
            let bearing = libm::atan2f(target.y - measured.y, target.x - measured.x);
            let turn = wrap_angle(bearing - measured.heading);
            let step = dist.min(limits.max_drive_step_m.max(ARRIVAL_TOLERANCE_M));
            return self.start(turn, step, limits, drive, drive_timeout, now);
        }
        PathRequest::Completed
    }

    fn start<D: RoverDrive>(
        &mut self,
        turn: f32,
        drive_m: f32,
        _limits: &SafetyLimits,
        drive: &mut D,
        drive_timeout: Duration,
        now: Instant,
    ) -> PathRequest {
        self.predicted.heading = wrap_angle(self.predicted.heading + turn);
        self.expected_heading = Some(self.predicted.heading);
        let deadline = now + drive_timeout;
        if libm::fabsf(turn) >= MIN_TURN_RAD {
            if let Err(e) = drive.start_turn(turn) {
                return fault(Device::Drive, e.kind());
            }
            self.phase = Phase::Moving {
                motion: Motion::Turn {
                    then_drive: drive_m,
                },
                deadline,
            };
        } else if drive_m > 0.0 {
            if let Err(e) = drive.start_drive(drive_m) {
                return fault(Device::Drive, e.kind());
            }
            let (s, c) = libm::sincosf(self.predicted.heading);
            self.predicted.x += c * drive_m;
            self.predicted.y += s * drive_m;
            self.phase = Phase::Moving {
                motion: Motion::Drive { commanded: drive_m },
                deadline,
            };
        } else {
            self.phase = Phase::NeedFix;
            return PathRequest::Localise(self.predicted);
        }
        PathRequest::Moving
    }
}

fn distance(a: &PlanarPose, b: &PlanarPose) -> f32 {
    libm::hypotf(b.x - a.x, b.y - a.y)
}

/// Distance of `p` from the segment `a`–`b` (to the nearer end past either end).
pub fn cross_track(a: &PlanarPose, b: &PlanarPose, p: &PlanarPose) -> f32 {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.x - a.x) * dx + (p.y - a.y) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    libm::hypotf(p.x - (a.x + t * dx), p.y - (a.y + t * dy))
}

fn fault(device: Device, kind: hal::ErrorKind) -> PathRequest {
    PathRequest::Fault(HardwareFault { device, kind })
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::{ErrorKind, ErrorType, TetherReading};
    use nalgebra::Point3;

    /// A drive that completes every motion at once and counts what it was told.
    #[derive(Default)]
    struct Drive {
        turns: u32,
        drives: u32,
    }

    impl ErrorType for Drive {
        type Error = ErrorKind;
    }

    impl RoverDrive for Drive {
        fn start_turn(&mut self, _angle: f32) -> Result<(), ErrorKind> {
            self.turns += 1;
            Ok(())
        }
        fn start_drive(&mut self, _distance: f32) -> Result<(), ErrorKind> {
            self.drives += 1;
            Ok(())
        }
        fn status(&mut self) -> Result<DriveStatus, ErrorKind> {
            Ok(DriveStatus::Idle)
        }
        fn stop(&mut self) -> Result<(), ErrorKind> {
            Ok(())
        }
    }

    struct Slack;

    impl ErrorType for Slack {
        type Error = ErrorKind;
    }

    impl Tether for Slack {
        fn read(&mut self) -> Result<TetherReading, ErrorKind> {
            Ok(TetherReading::default())
        }
        fn max_length_m(&self) -> f32 {
            100.0
        }
    }

    fn limits() -> SafetyLimits {
        SafetyLimits {
            max_deviation_m: 0.3,
            max_heading_error_rad: 0.35,
            max_tether_payout_m: 50.0,
            max_tether_tension_n: 50.0,
            max_lost_fixes: 3,
            max_drive_step_m: 0.25,
        }
    }

    fn fix(x: f32, heading: f32) -> RoverFix {
        RoverFix {
            position: Point3::new(x, 0.0, 0.0),
            heading,
            pitch: 0.0,
            roll: 0.0,
            sigma_position_m: 0.003,
            sigma_heading_rad: 0.01,
            residual_rms_m: 0.005,
            leds_used: 0b1111,
        }
    }

    /// A run along x from the origin that has taken its first fix and driven its first step.
    fn after_first_step(drive: &mut Drive) -> PathRun {
        let mut poses = Vec::new();
        for x in [0.0, 1.0] {
            poses
                .push(PlanarPose {
                    x,
                    y: 0.0,
                    heading: 0.0,
                })
                .unwrap();
        }
        let mut run = PathRun::new(7, poses);
        let (l, t, now) = (limits(), Duration::from_secs(60), Instant::default());
        let first = run.on_fix(Some(&fix(0.0, 0.0)), &l, drive, t, now);
        assert_eq!(first, PathRequest::Moving);
        let done = run.poll_motion(&l, drive, &mut Slack, t, now);
        assert!(matches!(done, PathRequest::Localise(_)), "{done:?}");
        run
    }

    /// `n` fixes at (x, 0) 0.5 rad off the commanded heading: each is retaken.
    fn suspect_fixes(run: &mut PathRun, drive: &mut Drive, x: f32, n: u8) {
        let (l, t, now) = (limits(), Duration::from_secs(60), Instant::default());
        for _ in 0..n {
            let r = run.on_fix(Some(&fix(x, 0.5)), &l, drive, t, now);
            assert!(matches!(r, PathRequest::Localise(_)), "{r:?}");
        }
    }

    #[test]
    fn one_fix_off_the_commanded_heading_is_retaken_and_a_good_retake_continues() {
        let mut drive = Drive::default();
        let mut run = after_first_step(&mut drive);
        let (l, t, now) = (limits(), Duration::from_secs(60), Instant::default());
        // A wrong assignment 70° off: retaken where the rover is predicted, no motion.
        let wrong = run.on_fix(Some(&fix(0.25, -1.22)), &l, &mut drive, t, now);
        assert_eq!(wrong, PathRequest::Localise(run.predicted()));
        assert_eq!(drive.drives, 1, "no motion on a suspect fix");
        let good = run.on_fix(Some(&fix(0.25, 0.0)), &l, &mut drive, t, now);
        assert_eq!(good, PathRequest::Moving);
        assert_eq!(drive.drives, 2);
    }

    #[test]
    fn a_heading_error_that_the_retakes_confirm_stops_the_path_on_the_heading() {
        let mut drive = Drive::default();
        let mut run = after_first_step(&mut drive);
        let (l, t, now) = (limits(), Duration::from_secs(60), Instant::default());
        suspect_fixes(&mut run, &mut drive, 0.25, l.max_lost_fixes);
        let last = run.on_fix(Some(&fix(0.25, 0.5)), &l, &mut drive, t, now);
        assert_eq!(last, PathRequest::Stop(StopReason::Heading));
        assert_eq!(drive.drives, 1);
    }

    #[test]
    fn a_good_fix_resets_the_retakes_and_no_limit_lets_a_path_retake_forever() {
        let mut drive = Drive::default();
        let mut run = after_first_step(&mut drive);
        let (l, t, now) = (limits(), Duration::from_secs(60), Instant::default());
        suspect_fixes(&mut run, &mut drive, 0.25, l.max_lost_fixes);
        // A good fix: the count starts again, so as many suspect fixes again do not stop it.
        assert_eq!(
            run.on_fix(Some(&fix(0.25, 0.0)), &l, &mut drive, t, now),
            PathRequest::Moving
        );
        let _ = run.poll_motion(&l, &mut drive, &mut Slack, t, now);
        suspect_fixes(&mut run, &mut drive, 0.5, l.max_lost_fixes);
        // A limit past the lander's cap is held to the cap.
        let mut drive = Drive::default();
        let mut run = after_first_step(&mut drive);
        let open = SafetyLimits {
            max_lost_fixes: u8::MAX,
            ..l
        };
        let stopped = (0..=MAX_LOST_FIXES_LIMIT).any(|_| {
            run.on_fix(None, &open, &mut drive, t, now) == PathRequest::Stop(StopReason::LostFix)
        });
        assert!(
            stopped,
            "never stopped after {} lost fixes",
            MAX_LOST_FIXES_LIMIT + 1
        );
    }
}
