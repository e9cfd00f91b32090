//! The lander's board: one device of each kind, as one trait with an associated type per
//! device, so the flight software names a single bound (`B: Board`) instead of seven.

use crate::{
    Hardware, Link, MassMemory, NonVolatileMemory, PanTiltUnit, RoverDrive, RoverLeds,
    StereoCamera, Tether,
};

/// Every device of a board, each borrowed mutably on its own, so several can be used at once
/// (capture while the memory stores, drive while the tether is read).
pub struct Devices<'a, B: Board + ?Sized> {
    /// The pan-tilt unit carrying the stereo head.
    pub pan_tilt: &'a mut B::PanTilt,
    /// The stereo camera pair.
    pub camera: &'a mut B::Camera,
    /// The rover's LEDs.
    pub leds: &'a mut B::Leds,
    /// The rover's drive.
    pub drive: &'a mut B::Drive,
    /// The tether.
    pub tether: &'a mut B::Tether,
    /// Mass memory.
    pub memory: &'a mut B::Memory,
    /// Non-volatile record memory.
    pub nv: &'a mut B::NonVolatile,
    /// The radio link.
    pub link: &'a mut B::Link,
}

/// A lander board: what the flight software runs on.
pub trait Board {
    /// The pan-tilt unit.
    type PanTilt: PanTiltUnit;
    /// The stereo camera pair.
    type Camera: StereoCamera;
    /// The rover's LEDs.
    type Leds: RoverLeds;
    /// The rover's drive.
    type Drive: RoverDrive;
    /// The tether sensors.
    type Tether: Tether;
    /// Mass memory.
    type Memory: MassMemory;
    /// Non-volatile record memory.
    type NonVolatile: NonVolatileMemory;
    /// The radio link.
    type Link: Link;

    /// All devices at once, borrowed apart.
    fn devices(&mut self) -> Devices<'_, Self>;

    /// The pan-tilt unit.
    fn pan_tilt(&mut self) -> &mut Self::PanTilt {
        self.devices().pan_tilt
    }
    /// The stereo camera pair.
    fn camera(&mut self) -> &mut Self::Camera {
        self.devices().camera
    }
    /// The rover's LEDs.
    fn leds(&mut self) -> &mut Self::Leds {
        self.devices().leds
    }
    /// The rover's drive.
    fn drive(&mut self) -> &mut Self::Drive {
        self.devices().drive
    }
    /// The tether sensors.
    fn tether(&mut self) -> &mut Self::Tether {
        self.devices().tether
    }
    /// Mass memory.
    fn memory(&mut self) -> &mut Self::Memory {
        self.devices().memory
    }
    /// Non-volatile record memory.
    fn nv(&mut self) -> &mut Self::NonVolatile {
        self.devices().nv
    }
    /// The radio link.
    fn link(&mut self) -> &mut Self::Link {
        self.devices().link
    }
}

impl<P, C, L, D, T, M, V, N> Board for Hardware<P, C, L, D, T, M, V, N>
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
    type PanTilt = P;
    type Camera = C;
    type Leds = L;
    type Drive = D;
    type Tether = T;
    type Memory = M;
    type NonVolatile = V;
    type Link = N;

    fn devices(&mut self) -> Devices<'_, Self> {
        Devices {
            pan_tilt: &mut self.pan_tilt,
            camera: &mut self.camera,
            leds: &mut self.leds,
            drive: &mut self.drive,
            tether: &mut self.tether,
            memory: &mut self.memory,
            nv: &mut self.nv,
            link: &mut self.link,
        }
    }
}
