//! The tethered rover (paper section 1.1: the Nanokhod): its LEDs, its tracks and its tether.
//!
//! Motions are in the rover frame R (x forward, y left, z up): a turn in place by a signed angle
//! (positive counter-clockwise seen from above) and a straight drive by a signed distance
//! (positive forward). Both start at once and are followed with [`RoverDrive::status`].

use crate::{Error as _, ErrorType};

/// The rover's LEDs, observed by the stereo head to find the rover (paper section 1.2).
pub trait RoverLeds: ErrorType {
    /// Number of LEDs on the rover body (at most 8).
    fn count(&self) -> u8;

    /// Switches the LEDs: bit `i` of `mask` on means LED `i` lit; bits past
    /// [`count`](Self::count) are ignored.
    fn set(&mut self, mask: u8) -> Result<(), Self::Error>;

    /// Switches every LED on.
    fn all_on(&mut self) -> Result<(), Self::Error> {
        self.set(u8::MAX)
    }

    /// Switches every LED off.
    fn all_off(&mut self) -> Result<(), Self::Error> {
        self.set(0)
    }
}

/// LEDs wired to one digital output line, all switched together (a real board's GPIO).
pub struct GpioLeds<P> {
    /// The output pin driving the LED line.
    pub pin: P,
    /// Number of LEDs on the line.
    pub count: u8,
}

impl<P: embedded_hal::digital::OutputPin> ErrorType for GpioLeds<P> {
    type Error = crate::ErrorKind;
}

impl<P: embedded_hal::digital::OutputPin> RoverLeds for GpioLeds<P> {
    fn count(&self) -> u8 {
        self.count
    }
    fn set(&mut self, mask: u8) -> Result<(), Self::Error> {
        let result = if mask == 0 {
            self.pin.set_low()
        } else {
            self.pin.set_high()
        };
        result.map_err(|_| crate::ErrorKind::Other)
    }
}

/// Why the drive stopped on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum DriveFault {
    /// The tracks turn but the rover does not move, or the motors are blocked.
    Stuck,
    /// Motor current or temperature past its limit.
    Overload,
    /// No answer from the rover over the tether.
    NoResponse,
}

/// What the drive is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveStatus {
    /// Not moving; the last motion (if any) completed.
    Idle,
    /// A motion is under way; `remaining` is what is left of it (radians for a turn, metres for a
    /// drive) by the rover's odometry.
    Moving {
        /// Remaining angle (rad) or distance (m) of the current motion, by odometry.
        remaining: f32,
    },
    /// Stopped by a fault.
    Faulted(DriveFault),
}

/// The rover's tracks.
pub trait RoverDrive: ErrorType {
    /// Starts a turn in place by `angle` radians (positive counter-clockwise from above).
    fn start_turn(&mut self, angle: f32) -> Result<(), Self::Error>;

    /// Starts a straight drive by `distance` metres (positive forward).
    fn start_drive(&mut self, distance: f32) -> Result<(), Self::Error>;

    /// What the drive is doing now.
    fn status(&mut self) -> Result<DriveStatus, Self::Error>;

    /// Stops at once.
    fn stop(&mut self) -> Result<(), Self::Error>;

    /// [`status`](Self::status), checked plausible ([`DriveStatus::checked`]): a remaining
    /// motion that is not finite is [`ErrorKind::SensorFault`](crate::ErrorKind::SensorFault).
    fn status_checked(&mut self) -> Result<DriveStatus, crate::ErrorKind> {
        self.status().map_err(|e| e.kind())?.checked()
    }
}

/// One reading of the tether sensors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TetherReading {
    /// Cable paid out from the lander's reel, metres.
    pub payout_m: f32,
    /// Cable tension at the reel, newtons.
    pub tension_n: f32,
}

/// The tether that carries power and data to the rover.
pub trait Tether: ErrorType {
    /// Reads payout and tension.
    fn read(&mut self) -> Result<TetherReading, Self::Error>;

    /// The cable's total length, metres: the rover can never be further along its path.
    fn max_length_m(&self) -> f32;

    /// [`read`](Self::read), checked plausible ([`TetherReading::checked`] against
    /// [`max_length_m`](Self::max_length_m)): a NaN, infinite, negative or impossible value is
    /// [`ErrorKind::SensorFault`](crate::ErrorKind::SensorFault).
    fn read_checked(&mut self) -> Result<TetherReading, crate::ErrorKind> {
        let reading = self.read().map_err(|e| e.kind())?;
        reading.checked(self.max_length_m())
    }
}

impl<T: RoverLeds + ?Sized> RoverLeds for &mut T {
    fn count(&self) -> u8 {
        T::count(self)
    }
    fn set(&mut self, mask: u8) -> Result<(), Self::Error> {
        T::set(self, mask)
    }
}

impl<T: RoverDrive + ?Sized> RoverDrive for &mut T {
    fn start_turn(&mut self, angle: f32) -> Result<(), Self::Error> {
        T::start_turn(self, angle)
    }
    fn start_drive(&mut self, distance: f32) -> Result<(), Self::Error> {
        T::start_drive(self, distance)
    }
    fn status(&mut self) -> Result<DriveStatus, Self::Error> {
        T::status(self)
    }
    fn stop(&mut self) -> Result<(), Self::Error> {
        T::stop(self)
    }
}

impl<T: Tether + ?Sized> Tether for &mut T {
    fn read(&mut self) -> Result<TetherReading, Self::Error> {
        T::read(self)
    }
    fn max_length_m(&self) -> f32 {
        T::max_length_m(self)
    }
}
