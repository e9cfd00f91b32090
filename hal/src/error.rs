//! The error pattern shared by every device trait (embedded-hal 1.0 style).

use core::fmt::Debug;

/// A device error: anything `Debug` that can say which kind of failure it is.
pub trait Error: Debug {
    /// The generic kind of this error, for code that handles any device.
    fn kind(&self) -> ErrorKind;
}

/// What kind of failure a device reports. The flight software decides from the kind whether to
/// retry, or to go to safe mode and say why.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device did not answer or finish in the time it is allowed.
    Timeout,
    /// The device is busy with an earlier request; try again later.
    Busy,
    /// A requested value is outside what the device can do (an angle past a limit, an ROI outside
    /// the sensor, a buffer too small).
    OutOfRange,
    /// A mechanism is blocked: a stalled motor, a stuck track, a snagged tether.
    Stalled,
    /// A sensor reports a value that cannot be right (a stuck encoder, a dead LED).
    SensorFault,
    /// A storage device is full.
    Full,
    /// The named object does not exist.
    NotFound,
    /// The device failed in some other way.
    Other,
}

impl Error for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// Supertrait of every device trait: names the device's error type.
pub trait ErrorType {
    /// The error this device returns.
    type Error: Error;
}

impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}
