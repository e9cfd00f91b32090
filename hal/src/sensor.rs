//! Plausibility checks of sensor values at the HAL boundary (issue 16, item 4).
//!
//! A device that answers is not a device that is right: a NaN tether tension fails every `>`
//! comparison of a safety limit, so the rover would drive on. Every reading the flight software
//! acts on therefore passes one of these checks first, through the `*_checked` methods of the
//! device traits ([`Tether::read_checked`](crate::Tether::read_checked),
//! [`PanTiltUnit::read_angles_checked`](crate::PanTiltUnit::read_angles_checked),
//! [`RoverDrive::status_checked`](crate::RoverDrive::status_checked)). A value that is not
//! finite, or outside what the device can physically report, is
//! [`ErrorKind::SensorFault`]: the lander treats it like any other fault of that device (safe
//! mode, an event naming the device).

use crate::{DriveStatus, ErrorKind, PanTilt, PanTiltLimits, TetherReading};

/// Encoder angles may read this far outside the mechanical limits before they are implausible,
/// radians (≈ 3°: an overshoot at a hard stop, an encoder zero a little off).
pub const ENCODER_LIMIT_MARGIN_RAD: f32 = 0.05;

/// The tether may read this much longer than its cable before the reading is implausible,
/// metres (the reel's own measurement error).
pub const TETHER_LENGTH_MARGIN_M: f32 = 0.5;

/// Largest tether tension any reading can show, newtons: far past every limit the lander
/// accepts, so only a broken sensor reads more.
pub const MAX_PLAUSIBLE_TENSION_N: f32 = 10_000.0;

/// Largest motion left that a drive can report, metres or radians: a rover motion is bounded by
/// the tether (tens of metres) and a turn by a few turns.
pub const MAX_PLAUSIBLE_REMAINING: f32 = 1_000.0;

impl TetherReading {
    /// The reading, if both values are finite, the tension lies in
    /// `0 ..= `[`MAX_PLAUSIBLE_TENSION_N`] and the payout in `0 ..= max_length_m +`
    /// [`TETHER_LENGTH_MARGIN_M`]; otherwise [`ErrorKind::SensorFault`].
    pub fn checked(self, max_length_m: f32) -> Result<Self, ErrorKind> {
        let payout_ok = (0.0..=max_length_m + TETHER_LENGTH_MARGIN_M).contains(&self.payout_m);
        let tension_ok = (0.0..=MAX_PLAUSIBLE_TENSION_N).contains(&self.tension_n);
        // `contains` is false for NaN; an infinite bound (a NaN or infinite cable length) lets
        // an infinite payout through, hence the explicit finiteness test.
        if payout_ok && tension_ok && self.payout_m.is_finite() {
            Ok(self)
        } else {
            Err(ErrorKind::SensorFault)
        }
    }
}

impl PanTilt {
    /// The angles, if both are finite and within `limits` widened by
    /// [`ENCODER_LIMIT_MARGIN_RAD`]; otherwise [`ErrorKind::SensorFault`].
    pub fn checked(self, limits: &PanTiltLimits) -> Result<Self, ErrorKind> {
        let m = ENCODER_LIMIT_MARGIN_RAD;
        let widened = PanTiltLimits {
            pan_min: limits.pan_min - m,
            pan_max: limits.pan_max + m,
            tilt_min: limits.tilt_min - m,
            tilt_max: limits.tilt_max + m,
        };
        if self.pan.is_finite() && self.tilt.is_finite() && widened.contains(self) {
            Ok(self)
        } else {
            Err(ErrorKind::SensorFault)
        }
    }
}

impl DriveStatus {
    /// The status, if a motion's remaining amount is finite and at most
    /// [`MAX_PLAUSIBLE_REMAINING`] in size; otherwise [`ErrorKind::SensorFault`].
    pub fn checked(self) -> Result<Self, ErrorKind> {
        match self {
            Self::Moving { remaining }
                if !(-MAX_PLAUSIBLE_REMAINING..=MAX_PLAUSIBLE_REMAINING).contains(&remaining) =>
            {
                Err(ErrorKind::SensorFault)
            }
            other => Ok(other),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BAD: [f32; 3] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];

    #[test]
    fn tether_readings_must_be_finite_and_physical() {
        let ok = TetherReading {
            payout_m: 12.0,
            tension_n: 3.0,
        };
        assert_eq!(ok.checked(40.0), Ok(ok));
        // At the cable's end (the simulator reads exactly its length) and just past it.
        let full = TetherReading {
            payout_m: 40.0 + TETHER_LENGTH_MARGIN_M,
            ..ok
        };
        assert_eq!(full.checked(40.0), Ok(full));
        for payout_m in [-0.01, 40.0 + TETHER_LENGTH_MARGIN_M + 0.01] {
            let r = TetherReading { payout_m, ..ok };
            assert_eq!(r.checked(40.0), Err(ErrorKind::SensorFault), "{r:?}");
        }
        for tension_n in [-0.01, MAX_PLAUSIBLE_TENSION_N * 1.01] {
            let r = TetherReading { tension_n, ..ok };
            assert_eq!(r.checked(40.0), Err(ErrorKind::SensorFault), "{r:?}");
        }
        for v in BAD {
            let a = TetherReading { payout_m: v, ..ok };
            let b = TetherReading { tension_n: v, ..ok };
            assert_eq!(a.checked(40.0), Err(ErrorKind::SensorFault));
            assert_eq!(b.checked(40.0), Err(ErrorKind::SensorFault));
            // A broken cable length does not let an infinite payout through.
            let inf = TetherReading {
                payout_m: f32::INFINITY,
                ..ok
            };
            assert_eq!(inf.checked(v), Err(ErrorKind::SensorFault));
        }
    }

    #[test]
    fn encoder_angles_must_be_finite_and_near_the_limits() {
        let limits = PanTiltLimits {
            pan_min: -3.0,
            pan_max: 3.0,
            tilt_min: -0.5,
            tilt_max: 1.2,
        };
        let edge = PanTilt {
            pan: 3.0 + ENCODER_LIMIT_MARGIN_RAD,
            tilt: -0.5 - ENCODER_LIMIT_MARGIN_RAD,
        };
        assert_eq!(edge.checked(&limits), Ok(edge));
        let past = PanTilt {
            pan: 3.0 + 2.0 * ENCODER_LIMIT_MARGIN_RAD,
            tilt: 0.0,
        };
        assert_eq!(past.checked(&limits), Err(ErrorKind::SensorFault));
        for v in BAD {
            let a = PanTilt { pan: v, tilt: 0.0 };
            let b = PanTilt { pan: 0.0, tilt: v };
            assert_eq!(a.checked(&limits), Err(ErrorKind::SensorFault));
            assert_eq!(b.checked(&limits), Err(ErrorKind::SensorFault));
        }
    }

    #[test]
    fn drive_status_remaining_must_be_finite_and_bounded() {
        let moving = DriveStatus::Moving { remaining: -0.3 };
        assert_eq!(moving.checked(), Ok(moving));
        assert_eq!(DriveStatus::Idle.checked(), Ok(DriveStatus::Idle));
        for remaining in [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e6] {
            let s = DriveStatus::Moving { remaining };
            assert_eq!(s.checked(), Err(ErrorKind::SensorFault), "{s:?}");
        }
    }
}
