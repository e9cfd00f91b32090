//! Hardware traits of the ROBUST lander (DESIGN sections 2 and 5).
//!
//! Every piece of lander hardware is a trait here, in the style of embedded-hal 1.0: each device
//! trait has [`ErrorType`] as a supertrait, whose associated error implements [`Error`] and maps to
//! a `#[non_exhaustive]` [`ErrorKind`]; methods take `&mut self`. The flight software (`lander`)
//! is generic over these traits; `sim-hw` implements them on a simulated site, and real drivers
//! would implement the same traits.
//!
//! The lander is a poll-driven state machine, so every operation that takes physical time (a
//! pan-tilt slew, a rover move) is split into *start* and *poll status*: no method blocks for
//! longer than it takes to move bytes.
//!
//! Units are SI throughout: radians, metres, newtons, seconds (as [`Instant`] microseconds).
//! Frames follow DESIGN section 3: angles are encoder angles of the pan-tilt unit, rover motions are
//! in the rover frame R (x forward, y left, z up; positive turn is counter-clockwise seen from
//! above).
//!
//! [`Hardware`] bundles one of each device so the lander can borrow them independently; it is a
//! [`Board`], the one bound the lander names.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

mod board;
mod camera;
mod error;
mod link;
mod memory;
mod nv_store;
mod pan_tilt;
mod rover;
pub mod sensor;
mod time;

pub use board::{Board, Devices};
pub use camera::{CameraSide, ImageFormat, Roi, StereoCamera};
pub use error::{Error, ErrorKind, ErrorType};
pub use link::Link;
pub use memory::{MassMemory, ObjectId};
pub use nv_store::{
    MAX_RECORD_LEN, NonVolatileMemory, RecordError, RecordId, RecordStore, SLOT_LEN,
};
pub use pan_tilt::{EncoderCounts, EncoderScale, PanTilt, PanTiltLimits, PanTiltUnit};
pub use rover::{DriveFault, DriveStatus, GpioLeds, RoverDrive, RoverLeds, Tether, TetherReading};
pub use time::{Clock, Duration, Instant};

/// One of each lander device, owned or borrowed, so the flight software can use several of them
/// at once (capture while the memory stores, drive while the tether is read).
///
/// The fields are public: the lander borrows each one separately.
pub struct Hardware<P, C, L, D, T, M, V, N> {
    /// The pan-tilt unit carrying the stereo head.
    pub pan_tilt: P,
    /// The stereo camera pair.
    pub camera: C,
    /// The rover's LEDs (switched over the tether).
    pub leds: L,
    /// The rover's drive (tracks).
    pub drive: D,
    /// The tether between lander and rover.
    pub tether: T,
    /// Mass memory for stored images.
    pub memory: M,
    /// Non-volatile memory for the lander's records (anti-replay counter, image ids, keys).
    pub nv: V,
    /// The radio link to the ground.
    pub link: N,
}

impl<P, C, L, D, T, M, V, N> Hardware<P, C, L, D, T, M, V, N>
where
    P: PanTiltUnit,
    C: StereoCamera,
    L: RoverLeds,
    D: RoverDrive,
    T: Tether,
    M: MassMemory,
    V: NonVolatileMemory,
    N: Link,
{
    /// Bundles the devices.
    #[allow(clippy::too_many_arguments)] // one per device
    pub fn new(
        pan_tilt: P,
        camera: C,
        leds: L,
        drive: D,
        tether: T,
        memory: M,
        nv: V,
        link: N,
    ) -> Self {
        Self {
            pan_tilt,
            camera,
            leds,
            drive,
            tether,
            memory,
            nv,
            link,
        }
    }
}
