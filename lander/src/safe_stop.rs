//! Stopping the mechanisms and confirming that they stopped (issue 16, item 6).
//!
//! Safe mode is only safe if the rover really stands still: a stop command lost on the tether,
//! or a drive that answers "stopped" and keeps moving, must not pass for a stop. Each stop is
//! retried up to [`STOP_ATTEMPTS`] times, and the drive's own status must then say it is not
//! moving. What cannot be confirmed is reported to the caller, which makes it a critical event
//! and tries again on the next poll.

use hal::{Board, DriveStatus, PanTiltUnit, RoverDrive, RoverLeds};

use crate::localise::{Device, HardwareFault};

/// Attempts at each stop (drive, pan-tilt, LEDs) in one call before it counts as unconfirmed.
pub const STOP_ATTEMPTS: usize = 3;

/// Stops the drive, then the pan-tilt, then switches the LEDs off, each with retries. Returns
/// the first device that could not be confirmed stopped: with the kind of its last error, or
/// [`hal::ErrorKind::Busy`] for a drive that still reports a motion after every stop.
pub fn stop_all<B: Board>(hw: &mut B) -> Option<HardwareFault> {
    // Every device is tried even when an earlier one fails: a stuck drive is no reason to leave
    // the head slewing.
    let drive = stop_drive(hw.drive()).err();
    let pan_tilt = retry(|| hw.pan_tilt().stop().map_err(|e| hal::Error::kind(&e))).err();
    let leds = retry(|| hw.leds().all_off().map_err(|e| hal::Error::kind(&e))).err();
    let fault =
        |device, kind: Option<hal::ErrorKind>| kind.map(|kind| HardwareFault { device, kind });
    fault(Device::Drive, drive)
        .or(fault(Device::PanTilt, pan_tilt))
        .or(fault(Device::Leds, leds))
}

/// Stops the drive and confirms by its status that it is not moving (idle, or stopped by a
/// fault of its own).
fn stop_drive<D: RoverDrive>(drive: &mut D) -> Result<(), hal::ErrorKind> {
    retry(|| {
        drive.stop().map_err(|e| hal::Error::kind(&e))?;
        match drive.status_checked()? {
            DriveStatus::Idle | DriveStatus::Faulted(_) => Ok(()),
            DriveStatus::Moving { .. } => Err(hal::ErrorKind::Busy),
        }
    })
}

/// Runs `attempt` until it succeeds, at most [`STOP_ATTEMPTS`] times; the last error if none
/// did.
fn retry(mut attempt: impl FnMut() -> Result<(), hal::ErrorKind>) -> Result<(), hal::ErrorKind> {
    let mut last = hal::ErrorKind::Other;
    for _ in 0..STOP_ATTEMPTS {
        match attempt() {
            Ok(()) => return Ok(()),
            Err(kind) => last = kind,
        }
    }
    Err(last)
}
