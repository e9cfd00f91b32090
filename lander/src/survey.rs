//! The survey sequencer (paper section 1.2, DESIGN section 5.1): for each (ring, segment) of the
//! plan, command the pan-tilt, wait until it settles (with a timeout), read the encoders, capture
//! left and right, compress each image losslessly row by row into mass memory (a bounded number
//! of rows per poll) and hand back its manifest with the encoder angles and capture time.
//!
//! One full frame of caller-provided scratch is enough: with room for two frames the pair is
//! exposed at once ([`hal::StereoCamera::capture_pair`]), otherwise left then right at the same
//! head position.

use crc::Digest;
use hal::Error as _;
use hal::{
    CameraSide, Duration, ErrorKind, Instant, MassMemory, ObjectId, PanTilt, PanTiltLimits,
    PanTiltUnit, StereoCamera,
};
use heapless::Vec;
use protocol::codec::{CodecError, Encoder, ImageHeader, line_buffer_len, max_row_len};
use protocol::{
    Camera, CameraSelection, CodecId, ImageManifest, MAX_SURVEY_POSITIONS, MissionTime,
    SurveyPosition,
};

use crate::localise::{Device, HardwareFault};

/// Widest image the survey compresses (the paper's 1024-pixel CCD).
pub const MAX_IMAGE_WIDTH: usize = 1024;
/// Line buffer of the encoder.
const LINE_LEN: usize = line_buffer_len(MAX_IMAGE_WIDTH);
/// Longest coded row.
const ROW_BYTES: usize = max_row_len(MAX_IMAGE_WIDTH, 16);

/// The CRC-32 of image transfer, as a static so a running digest can borrow it.
static IMAGE_CRC: crc::Crc<u32> = protocol::IMAGE_CRC;

/// Default survey (paper section 1.2, DESIGN section 3): two tilt rings covering the ground from
/// about 1.4 m to past 20 m with the 23° field of view, 18 pan segments of 20° each.
pub const DEFAULT_RING_TILTS_RAD: [f32; 2] = [0.2705, 0.6109];
/// Pan step between segments of the default survey, radians (20°: 3° overlap at 23°).
pub const DEFAULT_PAN_STEP_RAD: f32 = 0.349_066;
/// Segments per ring of the default survey.
pub const DEFAULT_SEGMENTS: u8 = 18;

/// The default survey plan for the paper's geometry, clipped to the pan-tilt limits.
pub fn default_plan(limits: &PanTiltLimits) -> Vec<SurveyPosition, MAX_SURVEY_POSITIONS> {
    let mut plan = Vec::new();
    for (ring, &tilt) in DEFAULT_RING_TILTS_RAD.iter().enumerate() {
        for segment in 0..DEFAULT_SEGMENTS {
            let pan = -core::f32::consts::PI + DEFAULT_PAN_STEP_RAD * (f32::from(segment) + 0.5);
            let pan_tilt = PanTilt { pan, tilt };
            if limits.contains(pan_tilt) {
                let _ = plan.push(SurveyPosition {
                    ring: ring as u8,
                    segment,
                    pan_tilt: protocol::PanTilt { pan, tilt },
                });
            }
        }
    }
    plan
}

/// Why a survey stopped early without a hardware fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum SurveyError {
    /// Mass memory is full.
    StorageFull,
    /// The pan-tilt did not settle in time.
    SettleTimeout,
    /// The camera format cannot be compressed (too wide, or a bad bit depth).
    UnsupportedFormat,
    /// The scratch buffer does not hold a frame.
    ScratchTooSmall,
    /// The downlink cannot track another image.
    TooManyImages,
}

/// What one step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum SurveyOutcome {
    /// Still working.
    Busy,
    /// An image is stored and sealed: announce it. The flag says whether its manifest object
    /// was written too (without it the image does not survive a reset).
    Stored(ImageManifest, bool),
    /// Every position is done.
    Done,
    /// Stopped early.
    Failed(SurveyError),
    /// A device failed.
    Fault(HardwareFault),
}

/// The image being compressed into mass memory.
struct Compression {
    encoder: Encoder<[u16; LINE_LEN]>,
    manifest: ImageManifest,
    crc: Digest<'static, u32>,
    /// Offset of the image in the scratch buffer, pixels.
    offset: usize,
}

#[allow(clippy::large_enum_variant)] // no heap: the encoder lives where the step does
enum Step {
    Command,
    Settling { deadline: Instant },
    Capture,
    NextImage,
    Compress(Compression),
}

/// A survey (or a single capture) in progress.
pub struct SurveyRun {
    plan_id: u16,
    positions: Vec<SurveyPosition, MAX_SURVEY_POSITIONS>,
    cameras: CameraSelection,
    index: usize,
    step: Step,
    /// Camera images still to compress at this position: camera, scratch offset, and whether
    /// it has been exposed yet.
    queued: Vec<(Camera, usize, bool), 2>,
    encoder_angles: PanTilt,
    captured_at: Instant,
}

/// Tuning of the survey.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyConfig {
    /// Longest wait for the pan-tilt to settle.
    pub settle_timeout: Duration,
    /// Image rows compressed per poll.
    pub rows_per_poll: usize,
}

impl SurveyRun {
    /// A run over `positions` with the given cameras.
    pub fn new(
        plan_id: u16,
        positions: Vec<SurveyPosition, MAX_SURVEY_POSITIONS>,
        cameras: CameraSelection,
    ) -> Self {
        Self {
            plan_id,
            positions,
            cameras,
            index: 0,
            step: Step::Command,
            queued: Vec::new(),
            encoder_angles: PanTilt::default(),
            captured_at: Instant::default(),
        }
    }

    /// The plan identifier.
    pub fn plan_id(&self) -> u16 {
        self.plan_id
    }

    /// The image object being written, if one is (created, not yet sealed): what a survey
    /// dropped part-way must delete.
    pub fn open_image(&self) -> Option<ObjectId> {
        match &self.step {
            Step::Compress(job) => Some(ObjectId(job.manifest.image_id)),
            _ => None,
        }
    }

    /// Number of positions done so far.
    pub fn positions_done(&self) -> usize {
        self.index
    }

    /// Advances one bounded step. `next_image_id` is called for each image created; the
    /// manifest's `pair_id` is the position's first image id.
    #[allow(clippy::too_many_arguments)]
    pub fn poll<P: PanTiltUnit, C: StereoCamera, M: MassMemory>(
        &mut self,
        config: &SurveyConfig,
        pan_tilt: &mut P,
        camera: &mut C,
        memory: &mut M,
        scratch: &mut [u16],
        mut next_image_id: impl FnMut(&mut M) -> Option<u32>,
        now: Instant,
    ) -> SurveyOutcome {
        let Some(position) = self.positions.get(self.index).copied() else {
            return SurveyOutcome::Done;
        };
        let target = PanTilt {
            pan: position.pan_tilt.pan,
            tilt: position.pan_tilt.tilt,
        };
        match &mut self.step {
            Step::Command => {
                if let Err(e) = pan_tilt.command(target) {
                    return fault(Device::PanTilt, e.kind());
                }
                self.step = Step::Settling {
                    deadline: now + config.settle_timeout,
                };
                SurveyOutcome::Busy
            }
            Step::Settling { deadline } => match pan_tilt.is_settled() {
                Ok(true) => {
                    self.step = Step::Capture;
                    SurveyOutcome::Busy
                }
                Ok(false) if now >= *deadline => {
                    let _ = pan_tilt.stop();
                    SurveyOutcome::Failed(SurveyError::SettleTimeout)
                }
                Ok(false) => SurveyOutcome::Busy,
                Err(e) => fault(Device::PanTilt, e.kind()),
            },
            Step::Capture => {
                match pan_tilt.read_angles_checked() {
                    Ok(a) => self.encoder_angles = a,
                    Err(kind) => return fault(Device::PanTilt, kind),
                }
                self.captured_at = now;
                let format = camera.format();
                let pixels = format.pixels();
                let roi = format.full_frame();
                self.queued.clear();
                let both = self.cameras == CameraSelection::Both;
                let (first, second) = scratch.split_at_mut(pixels.min(scratch.len()));
                if first.len() < pixels {
                    return SurveyOutcome::Failed(SurveyError::ScratchTooSmall);
                }
                if both && second.len() >= pixels {
                    let right = second.get_mut(..pixels).unwrap_or_default();
                    if let Err(e) = camera.capture_pair(roi, first, right) {
                        return fault(Device::Camera, e.kind());
                    }
                    let _ = self.queued.push((Camera::Left, 0, true));
                    let _ = self.queued.push((Camera::Right, pixels, true));
                } else {
                    match self.cameras {
                        CameraSelection::Right => {
                            let _ = self.queued.push((Camera::Right, 0, false));
                        }
                        CameraSelection::Left => {
                            let _ = self.queued.push((Camera::Left, 0, false));
                        }
                        CameraSelection::Both => {
                            let _ = self.queued.push((Camera::Left, 0, false));
                            let _ = self.queued.push((Camera::Right, 0, false));
                        }
                    }
                }
                self.start_next(format, camera, memory, scratch, &mut next_image_id)
            }
            Step::NextImage => {
                let format = camera.format();
                self.start_next(format, camera, memory, scratch, &mut next_image_id)
            }
            Step::Compress(job) => {
                let format = camera.format();
                let width = usize::from(format.width);
                let mut out = [0u8; ROW_BYTES];
                for _ in 0..config.rows_per_poll.max(1) {
                    if job.encoder.is_complete() {
                        break;
                    }
                    let start = job.offset + job.encoder.rows_done() * width;
                    let id = ObjectId(job.manifest.image_id);
                    let Some(row) = scratch.get_mut(start..start + width) else {
                        return abandon(
                            memory,
                            id,
                            SurveyOutcome::Failed(SurveyError::ScratchTooSmall),
                        );
                    };
                    let Some(n) = encode_saturating(&mut job.encoder, row, &mut out) else {
                        return abandon(
                            memory,
                            id,
                            SurveyOutcome::Failed(SurveyError::UnsupportedFormat),
                        );
                    };
                    let coded = out.get(..n).unwrap_or_default();
                    if let Err(e) = memory.append(id, coded) {
                        return abandon(memory, id, memory_failure(e.kind()));
                    }
                    job.crc.update(coded);
                    job.manifest.byte_len = job.manifest.byte_len.saturating_add(n as u32);
                }
                if !job.encoder.is_complete() {
                    return SurveyOutcome::Busy;
                }
                let Step::Compress(job) = core::mem::replace(&mut self.step, Step::NextImage)
                else {
                    return SurveyOutcome::Busy;
                };
                let mut manifest = job.manifest;
                manifest.crc32 = job.crc.finalize();
                let id = ObjectId(manifest.image_id);
                // The manifest goes first: a reset between the two leaves a whole image with its
                // manifest (sealed at boot), never a sealed image without one.
                let kept = crate::persistence::store_manifest(memory, &manifest).is_ok();
                if let Err(e) = memory.seal(id) {
                    let _ = memory.delete(crate::persistence::manifest_object(id.0));
                    return abandon(memory, id, memory_failure(e.kind()));
                }
                SurveyOutcome::Stored(manifest, kept)
            }
        }
    }

    /// Starts compressing the next queued image, or moves to the next position.
    fn start_next<C: StereoCamera, M: MassMemory>(
        &mut self,
        format: hal::ImageFormat,
        camera_device: &mut C,
        memory: &mut M,
        scratch: &mut [u16],
        next_image_id: &mut impl FnMut(&mut M) -> Option<u32>,
    ) -> SurveyOutcome {
        if self.queued.is_empty() {
            self.index += 1;
            self.step = Step::Command;
            return SurveyOutcome::Busy;
        }
        let (camera, offset, exposed) = self.queued.remove(0);
        if !exposed {
            // One frame of scratch: expose this side now, at the same head position.
            let side = match camera {
                Camera::Left => CameraSide::Left,
                Camera::Right => CameraSide::Right,
            };
            let Some(frame) = scratch.get_mut(offset..offset + format.pixels()) else {
                return SurveyOutcome::Failed(SurveyError::ScratchTooSmall);
            };
            if let Err(e) = camera_device.capture(side, format.full_frame(), frame) {
                return fault(Device::Camera, e.kind());
            }
        }
        let width = usize::from(format.width);
        if width > MAX_IMAGE_WIDTH {
            return SurveyOutcome::Failed(SurveyError::UnsupportedFormat);
        }
        let Ok(header) = ImageHeader::new(width, usize::from(format.height), format.bits) else {
            return SurveyOutcome::Failed(SurveyError::UnsupportedFormat);
        };
        let Some(image_id) = next_image_id(memory) else {
            return SurveyOutcome::Failed(SurveyError::TooManyImages);
        };
        let capacity = u32::try_from(header.max_encoded_len()).unwrap_or(u32::MAX);
        if let Err(e) = memory.create(ObjectId(image_id), capacity) {
            return memory_failure(e.kind());
        }
        let id = ObjectId(image_id);
        let mut head = [0u8; protocol::codec::HEADER_LEN];
        let Ok(n) = header.emit(&mut head) else {
            return abandon(
                memory,
                id,
                SurveyOutcome::Failed(SurveyError::UnsupportedFormat),
            );
        };
        if let Err(e) = memory.append(id, head.get(..n).unwrap_or_default()) {
            return abandon(memory, id, memory_failure(e.kind()));
        }
        let Ok(encoder) = Encoder::new(header, [0u16; LINE_LEN]) else {
            return abandon(
                memory,
                id,
                SurveyOutcome::Failed(SurveyError::UnsupportedFormat),
            );
        };
        let mut crc = IMAGE_CRC.digest();
        crc.update(head.get(..n).unwrap_or_default());
        let position = self.positions.get(self.index).copied();
        let commanded = position.map(|p| p.pan_tilt).unwrap_or_default();
        let manifest = ImageManifest {
            image_id,
            pair_id: self.pair_id(image_id, camera),
            camera,
            ring: position.map_or(0, |p| p.ring),
            segment: position.map_or(0, |p| p.segment),
            encoder: protocol::PanTilt {
                pan: self.encoder_angles.pan,
                tilt: self.encoder_angles.tilt,
            },
            commanded,
            captured_at: MissionTime::from_micros(self.captured_at.micros),
            width: format.width,
            height: format.height,
            bits_per_pixel: format.bits,
            codec: CodecId::Lossless,
            byte_len: n as u32,
            crc32: 0,
        };
        self.step = Step::Compress(Compression {
            encoder,
            manifest,
            crc,
            offset,
        });
        SurveyOutcome::Busy
    }

    fn pair_id(&self, image_id: u32, camera: Camera) -> u32 {
        // Left and right of one position get consecutive ids; the pair id is the left one's.
        match (camera, self.cameras) {
            (Camera::Right, CameraSelection::Both) => image_id.saturating_sub(1),
            _ => image_id,
        }
    }
}

/// Encodes one row; a pixel past the sensor's full scale (a camera glitch, which the codec
/// refuses) is taken as saturated and the row encoded again, so one bad pixel does not end the
/// survey. `None` if the row still cannot be encoded.
fn encode_saturating(
    encoder: &mut Encoder<[u16; LINE_LEN]>,
    row: &mut [u16],
    out: &mut [u8],
) -> Option<usize> {
    match encoder.encode_row(&*row, out) {
        Ok(n) => Some(n),
        Err(CodecError::SampleOutOfRange { max, .. }) => {
            for p in row.iter_mut() {
                *p = (*p).min(max);
            }
            encoder.encode_row(&*row, out).ok()
        }
        Err(_) => None,
    }
}

/// Deletes the unsealed object of an image that will never be completed (it would otherwise
/// hold memory and, after a reset, look like an image), then hands back `outcome`.
fn abandon<M: MassMemory>(memory: &mut M, id: ObjectId, outcome: SurveyOutcome) -> SurveyOutcome {
    let _ = memory.delete(id);
    outcome
}

fn fault(device: Device, kind: ErrorKind) -> SurveyOutcome {
    SurveyOutcome::Fault(HardwareFault { device, kind })
}

fn memory_failure(kind: ErrorKind) -> SurveyOutcome {
    if kind == ErrorKind::Full {
        SurveyOutcome::Failed(SurveyError::StorageFull)
    } else {
        fault(Device::Memory, kind)
    }
}
