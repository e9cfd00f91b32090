//! The pan-tilt unit that carries the stereo head (DESIGN section 3, paper section 1.1).
//!
//! Positive pan turns the view to the left (right-handed about the site's z axis, which is the pan
//! axis); positive tilt looks down. The unit is commanded in radians, reports its position through
//! encoders, and the encoders, not the commands, say where the head is: the reached angle differs
//! from the commanded one.

use crate::{Error as _, ErrorType};

/// A pan and tilt angle pair, radians.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PanTilt {
    /// Pan angle, radians, positive to the left.
    pub pan: f32,
    /// Tilt angle, radians, positive looking down.
    pub tilt: f32,
}

/// Raw encoder readings, counts from the encoder zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EncoderCounts {
    /// Pan encoder, counts.
    pub pan: i32,
    /// Tilt encoder, counts.
    pub tilt: i32,
}

/// How encoder counts convert to angles: `angle = counts · rad_per_count`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderScale {
    /// Radians per pan encoder count.
    pub pan_rad_per_count: f32,
    /// Radians per tilt encoder count.
    pub tilt_rad_per_count: f32,
}

impl EncoderScale {
    /// Converts raw counts to encoder angles in radians.
    pub fn to_angles(&self, counts: EncoderCounts) -> PanTilt {
        PanTilt {
            pan: counts.pan as f32 * self.pan_rad_per_count,
            tilt: counts.tilt as f32 * self.tilt_rad_per_count,
        }
    }
}

/// The mechanical range of the unit, radians, inclusive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PanTiltLimits {
    /// Smallest pan angle, radians.
    pub pan_min: f32,
    /// Largest pan angle, radians.
    pub pan_max: f32,
    /// Smallest tilt angle, radians.
    pub tilt_min: f32,
    /// Largest tilt angle, radians.
    pub tilt_max: f32,
}

impl PanTiltLimits {
    /// Whether `target` lies within the limits (a NaN angle never does).
    pub fn contains(&self, target: PanTilt) -> bool {
        (self.pan_min..=self.pan_max).contains(&target.pan)
            && (self.tilt_min..=self.tilt_max).contains(&target.tilt)
    }
}

/// A pan-tilt unit with encoders.
pub trait PanTiltUnit: ErrorType {
    /// Starts a slew towards `target` (radians, encoder angles) and returns at once.
    ///
    /// Fails with [`ErrorKind::OutOfRange`](crate::ErrorKind::OutOfRange) outside
    /// [`limits`](Self::limits).
    fn command(&mut self, target: PanTilt) -> Result<(), Self::Error>;

    /// Whether the last commanded slew has finished and the head has stopped vibrating.
    ///
    /// Fails with [`ErrorKind::Stalled`](crate::ErrorKind::Stalled) when a motor is blocked.
    fn is_settled(&mut self) -> Result<bool, Self::Error>;

    /// Reads the raw encoder counts.
    fn read_counts(&mut self) -> Result<EncoderCounts, Self::Error>;

    /// The conversion from counts to radians.
    fn scale(&self) -> EncoderScale;

    /// The mechanical limits, radians.
    fn limits(&self) -> PanTiltLimits;

    /// Stops any motion at once.
    fn stop(&mut self) -> Result<(), Self::Error>;

    /// Reads the encoders as angles in radians (counts times [`scale`](Self::scale)).
    fn read_angles(&mut self) -> Result<PanTilt, Self::Error> {
        let counts = self.read_counts()?;
        Ok(self.scale().to_angles(counts))
    }

    /// [`read_angles`](Self::read_angles), checked plausible ([`PanTilt::checked`] against
    /// [`limits`](Self::limits)): a non-finite angle (a NaN scale) or one far past the limits is
    /// [`ErrorKind::SensorFault`](crate::ErrorKind::SensorFault).
    fn read_angles_checked(&mut self) -> Result<PanTilt, crate::ErrorKind> {
        let angles = self.read_angles().map_err(|e| e.kind())?;
        angles.checked(&self.limits())
    }
}

impl<T: PanTiltUnit + ?Sized> PanTiltUnit for &mut T {
    fn command(&mut self, target: PanTilt) -> Result<(), Self::Error> {
        T::command(self, target)
    }
    fn is_settled(&mut self) -> Result<bool, Self::Error> {
        T::is_settled(self)
    }
    fn read_counts(&mut self) -> Result<EncoderCounts, Self::Error> {
        T::read_counts(self)
    }
    fn scale(&self) -> EncoderScale {
        T::scale(self)
    }
    fn limits(&self) -> PanTiltLimits {
        T::limits(self)
    }
    fn stop(&mut self) -> Result<(), Self::Error> {
        T::stop(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_reject_nan_and_outside() {
        let l = PanTiltLimits {
            pan_min: -3.0,
            pan_max: 3.0,
            tilt_min: -0.5,
            tilt_max: 1.2,
        };
        assert!(l.contains(PanTilt {
            pan: 0.0,
            tilt: 1.2
        }));
        assert!(!l.contains(PanTilt {
            pan: 3.01,
            tilt: 0.0
        }));
        assert!(!l.contains(PanTilt {
            pan: f32::NAN,
            tilt: 0.0
        }));
        assert!(!l.contains(PanTilt {
            pan: 0.0,
            tilt: -0.6
        }));
    }

    #[test]
    fn scale_converts_counts_to_radians() {
        let s = EncoderScale {
            pan_rad_per_count: 1e-4,
            tilt_rad_per_count: 2e-4,
        };
        let a = s.to_angles(EncoderCounts {
            pan: 10_000,
            tilt: -500,
        });
        assert!((a.pan - 1.0).abs() < 1e-6);
        assert!((a.tilt + 0.1).abs() < 1e-6);
    }
}
