//! Rover localisation from its LEDs (paper section 1.2, DESIGN section 5.2).
//!
//! The activity points the head at the predicted rover position, waits for the pan-tilt to
//! settle (with a timeout), reads the encoders, plans a region of interest in each camera around
//! the predicted rover, captures the pair with the LEDs off and with them on, and then runs the
//! pipeline of [`locate_rover`]: spots in both differences ([`crate::led_spots`]), pairing across
//! left and right with the epipolar constraint, triangulation, transform to S with the pan-tilt
//! model and the encoder angles, and the pose fit to the LED layout ([`crate::rover_fix`]).
//!
//! The four region buffers are cut from one caller-provided scratch slice, so the largest region
//! is a quarter of it.

use hal::Error as _;
use hal::{
    CameraSide, Duration, ErrorKind, Instant, PanTilt, PanTiltUnit, Roi, RoverLeds, StereoCamera,
};
use heapless::Vec;
use nalgebra::Point3;

use crate::head_model::HeadModel;
use crate::led_spots::{SpotError, SpotList, SpotParams, find_spots, led_image_sigma_px};
use crate::rover_fix::{
    Candidate, FitParams, FixError, LedLayout, MAX_CANDIDATES, RoverFix, fit_rover,
};

/// Smallest half-width of a region of interest, pixels.
pub const MIN_ROI_HALF_PX: f32 = 24.0;

/// How localisation is tuned (all configuration values, settable before launch).
#[derive(Debug, Clone, PartialEq)]
pub struct LocaliseConfig {
    /// The LEDs in the rover frame.
    pub layout: LedLayout,
    /// Radius around the predicted position the rover may be in, metres (sizes the ROI).
    pub search_radius_m: f32,
    /// Largest epipolar distance of a left/right pairing, pixels.
    pub epipolar_tolerance_px: f32,
    /// Spot detection.
    pub spots: SpotParams,
    /// Pose fit.
    pub fit: FitParams,
    /// Longest wait for the pan-tilt to settle.
    pub settle_timeout: Duration,
}

/// Why a localisation gave no fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum LocaliseError {
    /// The head model has not been uplinked.
    NotCalibrated,
    /// The predicted rover position does not project into both cameras.
    NotInView,
    /// The scratch buffer cannot hold four regions of the needed size.
    ScratchTooSmall,
    /// Spot extraction failed.
    Spots(SpotError),
    /// The pose fit failed.
    Fit(FixError),
    /// The pan-tilt did not settle in time.
    SettleTimeout,
    /// A device failed; the lander goes to safe mode.
    Hardware(HardwareFault),
}

/// Which device failed, and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HardwareFault {
    /// The device.
    pub device: Device,
    /// The device's error kind.
    pub kind: ErrorKind,
}

/// The lander's devices, for fault reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Device {
    /// Pan-tilt unit.
    PanTilt,
    /// Stereo camera.
    Camera,
    /// Rover LEDs.
    Leds,
    /// Rover drive.
    Drive,
    /// Tether sensors.
    Tether,
    /// Mass memory.
    Memory,
    /// Radio link.
    Link,
}

impl HardwareFault {
    /// A fault of `device` from its error.
    pub fn of(device: Device, error: &impl hal::Error) -> Self {
        Self {
            device,
            kind: error.kind(),
        }
    }
}

/// The two regions of interest of one localisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoiPair {
    /// Region in the left image.
    pub left: Roi,
    /// Region in the right image.
    pub right: Roi,
    /// The target's range from the left camera the regions were sized for, metres (it also
    /// sizes one LED's image, [`capture_spots`]).
    pub range_m: f32,
}

/// Regions around the projections of `target_site` at the encoder angles `angles`, sized for
/// `search_radius_m` at the target's range, limited to `max_pixels` each and to the sensor.
pub fn plan_rois(
    head: &HeadModel,
    angles: PanTilt,
    target_site: &Point3<f32>,
    search_radius_m: f32,
    sensor: hal::ImageFormat,
    max_pixels: usize,
) -> Result<RoiPair, LocaliseError> {
    let p_left = head
        .site_from_left(angles)
        .inverse_transform_point(target_site);
    let range = p_left.coords.norm();
    let half = (head.intrinsics.fx * search_radius_m / range.max(0.1)).max(MIN_ROI_HALF_PX);
    // Largest square that fits the scratch share.
    let max_half = libm::sqrtf(max_pixels as f32) * 0.5;
    let half = half.min(max_half);
    if half < 1.0 {
        return Err(LocaliseError::ScratchTooSmall);
    }
    let mut rois = [sensor.full_frame(); 2];
    for (roi, side) in rois.iter_mut().zip([CameraSide::Left, CameraSide::Right]) {
        let (u, v) = head
            .project(side, &p_left)
            .ok_or(LocaliseError::NotInView)?;
        *roi = clip_square(u, v, half, sensor).ok_or(LocaliseError::NotInView)?;
    }
    let [left, right] = rois;
    Ok(RoiPair {
        left,
        right,
        range_m: range,
    })
}

fn clip_square(u: f32, v: f32, half: f32, sensor: hal::ImageFormat) -> Option<Roi> {
    let (w, h) = (f32::from(sensor.width), f32::from(sensor.height));
    if !(u.is_finite() && v.is_finite()) {
        return None;
    }
    let x0 = (u - half).max(0.0);
    let y0 = (v - half).max(0.0);
    let x1 = (u + half).min(w);
    let y1 = (v + half).min(h);
    if x1 - x0 < 2.0 || y1 - y0 < 2.0 {
        return None;
    }
    let roi = Roi {
        x: x0 as u16,
        y: y0 as u16,
        width: (x1 - x0) as u16,
        height: (y1 - y0) as u16,
    };
    roi.fits(&sensor).then_some(roi)
}

/// The images of one localisation: LEDs off and on, in each region.
pub struct LedImages<'a> {
    /// Left region, LEDs on.
    pub left_on: &'a [u16],
    /// Left region, LEDs off.
    pub left_off: &'a [u16],
    /// Right region, LEDs on.
    pub right_on: &'a [u16],
    /// Right region, LEDs off.
    pub right_off: &'a [u16],
    /// The sensor's largest value (`ImageFormat::full_scale`): saturated LED pixels.
    pub full_scale: u16,
}

/// The pipeline after capture: spots, epipolar pairing, triangulation, transform to S, fit.
pub fn locate_rover(
    head: &HeadModel,
    angles: PanTilt,
    rois: &RoiPair,
    images: &LedImages<'_>,
    config: &LocaliseConfig,
    prior_heading: Option<f32>,
) -> Result<RoverFix, LocaliseError> {
    let candidates = led_candidates(head, angles, rois, images, config)?;
    fit_rover(&config.layout, &candidates, &config.fit, prior_heading).map_err(LocaliseError::Fit)
}

/// The spots of one capture in the left and right differences, fragments of one LED merged at
/// the LED image size expected at the planned range.
pub fn capture_spots(
    head: &HeadModel,
    rois: &RoiPair,
    images: &LedImages<'_>,
    config: &LocaliseConfig,
) -> Result<(SpotList, SpotList), LocaliseError> {
    let led_sigma = led_image_sigma_px(&config.spots, head.intrinsics.fx, rois.range_m);
    let left = find_spots(
        images.left_on,
        images.left_off,
        rois.left,
        &config.spots,
        led_sigma,
        images.full_scale,
    )
    .map_err(LocaliseError::Spots)?;
    let right = find_spots(
        images.right_on,
        images.right_off,
        rois.right,
        &config.spots,
        led_sigma,
        images.full_scale,
    )
    .map_err(LocaliseError::Spots)?;
    Ok((left, right))
}

/// The LED candidates of one capture, in S: spots in both differences, every left/right
/// pairing within the epipolar tolerance, triangulated (the fit's input).
pub fn led_candidates(
    head: &HeadModel,
    angles: PanTilt,
    rois: &RoiPair,
    images: &LedImages<'_>,
    config: &LocaliseConfig,
) -> Result<Vec<Candidate, MAX_CANDIDATES>, LocaliseError> {
    let (left, right) = capture_spots(head, rois, images, config)?;
    let site_from_left = head.site_from_left(angles);
    let baseline = head.baseline_m();
    let f = head.intrinsics.fx;
    let mut candidates: Vec<Candidate, MAX_CANDIDATES> = Vec::new();
    // Every pairing within the epipolar tolerance is a candidate: LEDs at one height share an
    // epipolar line, and the layout fit decides which pairing is right.
    for (i, l) in left.spots.iter().enumerate() {
        for (j, r) in right.spots.iter().enumerate() {
            if head.epipolar_distance_px((l.u, l.v), (r.u, r.v)) > config.epipolar_tolerance_px {
                continue;
            }
            let Some(p_left) = head.triangulate((l.u, l.v), (r.u, r.v)) else {
                continue;
            };
            // Depth error from disparity error: σ_Z = Z² σ_d / (f b), σ_d = √(σ_l² + σ_r²).
            let z = p_left.z;
            let sigma_d = libm::sqrtf(l.sigma_px * l.sigma_px + r.sigma_px * r.sigma_px);
            let sigma_m = z * z * sigma_d / (f * baseline);
            let sigma_lateral_m = z * l.sigma_px.max(r.sigma_px) / f;
            let site = site_from_left * p_left;
            let camera_site = site_from_left.translation.vector;
            let line_of_sight = (site.coords - camera_site)
                .try_normalize(1e-6)
                .unwrap_or_else(nalgebra::Vector3::x);
            let candidate = Candidate {
                site,
                left_spot: i as u8,
                right_spot: j as u8,
                sigma_m,
                sigma_lateral_m,
                line_of_sight,
            };
            if candidates.push(candidate).is_err() {
                break;
            }
        }
    }
    Ok(candidates)
}

/// Where a localisation is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    Aim,
    Settling { deadline: Instant },
    Capture,
}

/// What one step of the activity produced.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum LocaliseOutcome {
    /// Still working.
    Busy,
    /// A fix, with the encoder angles it was taken at.
    Fixed(RoverFix, PanTilt),
    /// No fix.
    Failed(LocaliseError),
}

/// One localisation in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Localisation {
    target: Point3<f32>,
    heading: Option<f32>,
    step: Step,
}

impl Localisation {
    /// Starts a localisation of a rover expected at `predicted` (x, y in S; z the height the
    /// head aims at) with the heading it is expected to have, if known (it decides between
    /// fits a symmetric LED layout cannot tell apart).
    pub fn new(predicted: Point3<f32>, heading: Option<f32>) -> Self {
        Self {
            target: predicted,
            heading,
            step: Step::Aim,
        }
    }

    /// Advances one bounded step: a command, a status check, or the capture and the pipeline.
    #[allow(clippy::too_many_arguments)]
    pub fn poll<P: PanTiltUnit, C: StereoCamera, L: RoverLeds>(
        &mut self,
        head: Option<&HeadModel>,
        config: &LocaliseConfig,
        pan_tilt: &mut P,
        camera: &mut C,
        leds: &mut L,
        scratch: &mut [u16],
        now: Instant,
    ) -> LocaliseOutcome {
        let Some(head) = head else {
            return LocaliseOutcome::Failed(LocaliseError::NotCalibrated);
        };
        match self.step {
            Step::Aim => {
                let target = head.aim_at(&self.target, &pan_tilt.limits());
                if let Err(e) = pan_tilt.command(target) {
                    return hardware(Device::PanTilt, e.kind());
                }
                self.step = Step::Settling {
                    deadline: now + config.settle_timeout,
                };
                LocaliseOutcome::Busy
            }
            Step::Settling { deadline } => match pan_tilt.is_settled() {
                Ok(true) => {
                    self.step = Step::Capture;
                    LocaliseOutcome::Busy
                }
                Ok(false) if now >= deadline => {
                    // A head that never settles is a pan-tilt fault, not a lost fix.
                    let _ = pan_tilt.stop();
                    LocaliseOutcome::Failed(LocaliseError::SettleTimeout)
                }
                Ok(false) => LocaliseOutcome::Busy,
                Err(e) => hardware(Device::PanTilt, e.kind()),
            },
            Step::Capture => {
                let angles = match pan_tilt.read_angles_checked() {
                    Ok(a) => a,
                    Err(kind) => return hardware(Device::PanTilt, kind),
                };
                let quarter = scratch.len() / 4;
                let rois = match plan_rois(
                    head,
                    angles,
                    &self.target,
                    config.search_radius_m,
                    camera.format(),
                    quarter,
                ) {
                    Ok(r) => r,
                    Err(e) => return LocaliseOutcome::Failed(e),
                };
                let (first, rest) = scratch.split_at_mut(quarter);
                let (second, rest) = rest.split_at_mut(quarter);
                let (third, fourth) = rest.split_at_mut(quarter);
                let (lp, rp) = (rois.left.pixels(), rois.right.pixels());
                let (Some(left_off), Some(left_on), Some(right_off), Some(right_on)) = (
                    first.get_mut(..lp),
                    second.get_mut(..lp),
                    third.get_mut(..rp),
                    fourth.get_mut(..rp),
                ) else {
                    return LocaliseOutcome::Failed(LocaliseError::ScratchTooSmall);
                };
                if let Err(e) = leds.all_off() {
                    return hardware(Device::Leds, e.kind());
                }
                if let Err(e) = capture_rois(camera, &rois, left_off, right_off) {
                    return hardware(Device::Camera, e);
                }
                if let Err(e) = leds.all_on() {
                    return hardware(Device::Leds, e.kind());
                }
                let captured = capture_rois(camera, &rois, left_on, right_on);
                if let Err(e) = leds.all_off() {
                    return hardware(Device::Leds, e.kind());
                }
                if let Err(e) = captured {
                    return hardware(Device::Camera, e);
                }
                let images = LedImages {
                    left_on,
                    left_off,
                    right_on,
                    right_off,
                    full_scale: camera.format().full_scale(),
                };
                match locate_rover(head, angles, &rois, &images, config, self.heading) {
                    Ok(fix) => LocaliseOutcome::Fixed(fix, angles),
                    Err(e) => LocaliseOutcome::Failed(e),
                }
            }
        }
    }
}

fn hardware(device: Device, kind: ErrorKind) -> LocaliseOutcome {
    LocaliseOutcome::Failed(LocaliseError::Hardware(HardwareFault { device, kind }))
}

/// Captures the two regions (one exposure per camera, since the regions differ).
fn capture_rois<C: StereoCamera>(
    camera: &mut C,
    rois: &RoiPair,
    left: &mut [u16],
    right: &mut [u16],
) -> Result<(), ErrorKind> {
    camera
        .capture(CameraSide::Left, rois.left, left)
        .map_err(|e| e.kind())?;
    camera
        .capture(CameraSide::Right, rois.right, right)
        .map_err(|e| e.kind())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::head_model::tests::paper_head;

    #[test]
    fn regions_carry_the_targets_range_also_when_clipped_at_the_sensor_edge() {
        let head = paper_head();
        let angles = PanTilt {
            pan: 0.0,
            tilt: 0.3,
        };
        let sensor = hal::ImageFormat {
            width: 1024,
            height: 1024,
            bits: 8,
        };
        for range in [3.4f32, 5.0, 8.0] {
            // A target on the left camera's axis at `range`.
            let target = head.site_from_left(angles) * Point3::new(0.0, 0.0, range);
            let rois = plan_rois(&head, angles, &target, 0.6, sensor, 100 * 100).unwrap();
            assert!(
                (rois.range_m - range).abs() < 1e-3 * range,
                "{rois:?} vs {range}"
            );
        }
        // Near the right edge of the left image: the region is clipped, the range is kept.
        let p = Point3::new(0.58, 0.0, 3.0);
        let target = head.site_from_left(angles) * p;
        let rois = plan_rois(&head, angles, &target, 0.6, sensor, 100 * 100).unwrap();
        assert!(rois.left.width < rois.left.height, "{rois:?}");
        assert!((rois.range_m - p.coords.norm()).abs() < 1e-3, "{rois:?}");
    }
}
