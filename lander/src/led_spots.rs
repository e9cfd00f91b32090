//! LED spots from an on/off image pair (paper section 1.2: "differencing the images with the LEDs
//! turned on with background images yields the coordinates of the LEDs").
//!
//! The difference `on − off` over a region of interest cancels the terrain, the sun and any fixed
//! hot pixel; what remains is the LEDs, noise, and whatever changed between the two exposures (a
//! reflection of an LED on a rock, say, which the pose fit rejects later). The noise is measured
//! on the difference itself (median absolute deviation via a fixed histogram), the threshold is a
//! multiple of it, and spots are the 8-connected components above it, found in one pass over the
//! rows with a bounded union-find table, each with its intensity-weighted sub-pixel centroid and
//! the centroid's standard deviation under the measured noise. A component with separate maxima
//! is split at them (two LEDs seen nearly in line), but maxima, and components, closer than the
//! expected size of one LED's image are fragments of one LED and are merged: a saturated LED over
//! a changing background (the rover's edge) and the noise in its flat core and tails show many
//! maxima of the difference. Memory: a few kilobytes of stack, independent of the region's size.

use hal::Roi;
use heapless::Vec;

mod split;
use split::{Difference, find_peaks, peak_spot};
pub use split::{MAX_PEAKS, SADDLE_FRACTION, SPLIT_CENTROID_SIGMA_PX, WINDOW_SIGMA_PX};

/// Most spots reported from one image (the strongest are kept).
pub const MAX_SPOTS: usize = 16;
/// Most connected-component labels in one region; more means the region is cluttered.
pub const MAX_LABELS: usize = 96;
/// Most above-threshold runs in one row.
pub const MAX_RUNS_PER_ROW: usize = 48;
/// Bins of the |difference| histogram used to measure the noise.
pub const NOISE_HISTOGRAM_BINS: usize = 512;
/// Normal-distribution factor from median absolute deviation to standard deviation.
const MAD_TO_SIGMA: f32 = 1.4826;
/// Smallest centroid standard deviation reported, pixels (quantisation and model error).
pub const MIN_CENTROID_SIGMA_PX: f32 = 0.02;

/// Maxima of the difference, and spots, closer than this many standard deviations of one LED's
/// image are parts of one LED: two equal Gaussians closer than 2 σ show no dip between them, so
/// a dip there is noise (in an LED's top and its tails).
pub const LED_MERGE_SIGMAS: f32 = 2.0;
/// The same for a spot with saturated pixels ([`MIN_SATURATED_PIXELS`]): its core is flat and
/// wider than σ, and the difference there only shows the background under the LED (the
/// rover's edges), so its maxima spread wider (up to 2.5 σ measured in sim-hw's LED images).
pub const SATURATED_MERGE_SIGMAS: f32 = 3.0;

/// Standard deviation of one LED's image at `range_m`, pixels: its emitting area (radius
/// `led_radius_m` seen at focal length `focal_px`) spread by the optics' PSF.
pub fn led_image_sigma_px(params: &SpotParams, focal_px: f32, range_m: f32) -> f32 {
    let disc = if range_m > 0.0 && range_m.is_finite() {
        params.led_radius_m * focal_px / range_m
    } else {
        0.0
    };
    let sigma = libm::sqrtf(disc * disc + params.psf_sigma_px * params.psf_sigma_px);
    if sigma.is_finite() { sigma } else { 0.0 }
}

/// How spots are told from noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotParams {
    /// Threshold as a multiple of the measured noise standard deviation.
    pub k_sigma: f32,
    /// Smallest threshold in grey levels, whatever the noise.
    pub min_threshold: f32,
    /// Smallest spot, pixels.
    pub min_pixels: u32,
    /// Largest spot, pixels.
    pub max_pixels: u32,
    /// Size of an LED's glow as a Gaussian standard deviation, metres (with the range, the size
    /// of its image). sim-hw models the glow as a Gaussian of this σ; for a real LED seen as a
    /// uniform disc of radius a, it is a / 2.
    pub led_radius_m: f32,
    /// Standard deviation of the optics' point-spread function, pixels.
    pub psf_sigma_px: f32,
}

impl Default for SpotParams {
    fn default() -> Self {
        Self {
            k_sigma: 6.0,
            min_threshold: 4.0,
            min_pixels: 1,
            max_pixels: 4000,
            led_radius_m: 0.006,
            psf_sigma_px: 0.6,
        }
    }
}

/// One LED spot in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spot {
    /// Sub-pixel column of the centroid, full-image pixels.
    pub u: f32,
    /// Sub-pixel row of the centroid, full-image pixels.
    pub v: f32,
    /// Sum of the difference over the spot, grey levels.
    pub flux: f32,
    /// Number of pixels above the threshold.
    pub pixels: u32,
    /// Standard deviation of the centroid under the measured noise, pixels (each axis).
    pub sigma_px: f32,
}

/// Why no spots could be extracted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum SpotError {
    /// A buffer is shorter than the region.
    BufferTooShort,
    /// More components than [`MAX_LABELS`] or runs than [`MAX_RUNS_PER_ROW`] in a row: the
    /// difference is not a few LEDs (the scene changed, or the threshold is far too low).
    Cluttered,
}

/// The spots found in one region, and the noise they were judged against.
#[derive(Debug, Clone, PartialEq)]
pub struct SpotList {
    /// Spots, strongest first.
    pub spots: Vec<Spot, MAX_SPOTS>,
    /// Measured noise of the difference, grey levels (1 σ).
    pub noise_sigma: f32,
    /// Threshold used, grey levels.
    pub threshold: f32,
}

/// One pixel's on − off, grey levels.
fn pixel_difference(on: u16, off: u16) -> f32 {
    (i32::from(on) - i32::from(off)) as f32
}

/// The noise standard deviation of `on − off`, from the median absolute difference.
pub fn difference_noise(on: &[u16], off: &[u16]) -> f32 {
    let mut histogram = [0u32; NOISE_HISTOGRAM_BINS];
    let mut n = 0u32;
    for (a, b) in on.iter().zip(off.iter()) {
        let d = (i32::from(*a) - i32::from(*b)).unsigned_abs() as usize;
        let bin = d.min(NOISE_HISTOGRAM_BINS - 1);
        if let Some(h) = histogram.get_mut(bin) {
            *h = h.saturating_add(1);
        }
        n = n.saturating_add(1);
    }
    if n == 0 {
        return 0.0;
    }
    // Median of |d| with linear interpolation inside the bin (integer differences spread over
    // [bin − 0.5, bin + 0.5)), so a noise of one grey level is not rounded to 0 or 1.
    let half = n as f32 * 0.5;
    let mut below = 0u32;
    for (bin, &count) in histogram.iter().enumerate() {
        let next = below.saturating_add(count);
        if next as f32 >= half && count > 0 {
            let within = (half - below as f32) / count as f32;
            let lower = if bin == 0 { 0.0 } else { bin as f32 - 0.5 };
            let width = if bin == 0 { 0.5 } else { 1.0 };
            return MAD_TO_SIGMA * (lower + within * width);
        }
        below = next;
    }
    MAD_TO_SIGMA * NOISE_HISTOGRAM_BINS as f32
}

/// Running sums of one component.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    n: u32,
    w: f32,
    wx: f32,
    wy: f32,
    x: f32,
    y: f32,
    xx: f32,
    yy: f32,
    /// Bounding box, region pixels, inclusive: (x0, y0, x1, y1).
    bbox: (u16, u16, u16, u16),
    /// Pixels whose on value saturated.
    saturated: u32,
}

impl Moments {
    /// Standard deviation of the weighted centroid (cu, cv) under pixel noise `noise_sigma`:
    /// Var(centroid) = σ² Σ (x − c)² / W², per axis; the larger axis.
    fn centroid_sigma(&self, cu: f32, cv: f32, noise_sigma: f32) -> f32 {
        let n = self.n as f32;
        let sxx = (self.xx - 2.0 * cu * self.x + n * cu * cu).max(0.0);
        let syy = (self.yy - 2.0 * cv * self.y + n * cv * cv).max(0.0);
        noise_sigma * libm::sqrtf(sxx.max(syy)) / self.w
    }

    fn add(&mut self, x: f32, y: f32, w: f32) {
        let (px, py) = (x as u16, y as u16);
        self.bbox = if self.n == 0 {
            (px, py, px, py)
        } else {
            let b = self.bbox;
            (b.0.min(px), b.1.min(py), b.2.max(px), b.3.max(py))
        };
        self.n = self.n.saturating_add(1);
        self.w += w;
        self.wx += w * x;
        self.wy += w * y;
        self.x += x;
        self.y += y;
        self.xx += x * x;
        self.yy += y * y;
    }
    fn merge(&mut self, o: &Moments) {
        if o.n > 0 {
            self.bbox = if self.n == 0 {
                o.bbox
            } else {
                let (a, b) = (self.bbox, o.bbox);
                (a.0.min(b.0), a.1.min(b.1), a.2.max(b.2), a.3.max(b.3))
            };
        }
        self.n = self.n.saturating_add(o.n);
        self.saturated = self.saturated.saturating_add(o.saturated);
        self.w += o.w;
        self.wx += o.wx;
        self.wy += o.wy;
        self.x += o.x;
        self.y += o.y;
        self.xx += o.xx;
        self.yy += o.yy;
    }
}

#[derive(Debug, Clone, Copy)]
struct Run {
    start: u16,
    end: u16,
    label: u8,
}

/// Union-find over component labels with their moments.
struct Components {
    parent: [u8; MAX_LABELS],
    moments: [Moments; MAX_LABELS],
    used: usize,
}

impl Components {
    fn new() -> Self {
        Self {
            parent: [0; MAX_LABELS],
            moments: [Moments::default(); MAX_LABELS],
            used: 0,
        }
    }
    fn create(&mut self) -> Option<u8> {
        let label = self.used;
        let parent = self.parent.get_mut(label)?;
        *parent = label as u8;
        self.used += 1;
        Some(label as u8)
    }
    fn root(&self, mut label: u8) -> u8 {
        // Parents always point to a smaller or equal label, so this ends within MAX_LABELS steps.
        for _ in 0..MAX_LABELS {
            match self.parent.get(usize::from(label)) {
                Some(&p) if p != label => label = p,
                _ => break,
            }
        }
        label
    }
    fn union(&mut self, a: u8, b: u8) -> u8 {
        let (ra, rb) = (self.root(a), self.root(b));
        if ra == rb {
            return ra;
        }
        let (keep, gone) = if ra < rb { (ra, rb) } else { (rb, ra) };
        let moved = self
            .moments
            .get(usize::from(gone))
            .copied()
            .unwrap_or_default();
        if let Some(m) = self.moments.get_mut(usize::from(keep)) {
            m.merge(&moved);
        }
        if let Some(p) = self.parent.get_mut(usize::from(gone)) {
            *p = keep;
        }
        keep
    }
}

/// Finds the LED spots in `roi` from the `on` and `off` exposures (row-major, `roi.width` a row).
/// `led_sigma_px` is the expected standard deviation of one LED's image
/// ([`led_image_sigma_px`]); maxima and spots closer than [`LED_MERGE_SIGMAS`] of it
/// ([`SATURATED_MERGE_SIGMAS`] when saturated) are one LED (0: every dip between two maxima
/// splits them). `full_scale` is the sensor's largest value (`2^bits − 1`): an on pixel within
/// [`SATURATION_MARGIN_DIVISOR`]-th of it is saturated.
pub fn find_spots(
    on: &[u16],
    off: &[u16],
    roi: Roi,
    params: &SpotParams,
    led_sigma_px: f32,
    full_scale: u16,
) -> Result<SpotList, SpotError> {
    let width = usize::from(roi.width);
    let pixels = roi.pixels();
    let (Some(on), Some(off)) = (on.get(..pixels), off.get(..pixels)) else {
        return Err(SpotError::BufferTooShort);
    };
    if width == 0 || roi.height == 0 {
        // An empty region has no spots (and rows of no pixels cannot be walked).
        return Ok(SpotList {
            spots: Vec::new(),
            noise_sigma: 0.0,
            threshold: params.min_threshold,
        });
    }
    let noise_sigma = difference_noise(on, off);
    let threshold = (params.k_sigma * noise_sigma).max(params.min_threshold);
    let saturated_at = full_scale.saturating_sub(full_scale / SATURATION_MARGIN_DIVISOR);
    let mut components = Components::new();
    let mut previous: Vec<Run, MAX_RUNS_PER_ROW> = Vec::new();
    let mut current: Vec<Run, MAX_RUNS_PER_ROW> = Vec::new();
    for (row, (on_row, off_row)) in on.chunks(width).zip(off.chunks(width)).enumerate() {
        current.clear();
        let mut run_start: Option<usize> = None;
        // One extra step past the row end closes a run that touches the right edge.
        for col in 0..=width {
            let d = match (on_row.get(col), off_row.get(col)) {
                (Some(a), Some(b)) => pixel_difference(*a, *b),
                _ => f32::NEG_INFINITY,
            };
            let lit = d > threshold;
            match (lit, run_start) {
                (true, None) => run_start = Some(col),
                (false, Some(start)) => {
                    run_start = None;
                    let label = label_run(&mut components, &previous, start, col)?;
                    let root = components.root(label);
                    if let Some(m) = components.moments.get_mut(usize::from(root)) {
                        for x in start..col {
                            let w = match (on_row.get(x), off_row.get(x)) {
                                (Some(a), Some(b)) => pixel_difference(*a, *b),
                                _ => 0.0,
                            };
                            m.add(x as f32, row as f32, w);
                            if on_row.get(x).is_some_and(|&v| v >= saturated_at) {
                                m.saturated = m.saturated.saturating_add(1);
                            }
                        }
                    }
                    current
                        .push(Run {
                            start: start as u16,
                            end: col as u16,
                            label: root,
                        })
                        .map_err(|_| SpotError::Cluttered)?;
                }
                _ => {}
            }
        }
        core::mem::swap(&mut previous, &mut current);
    }
    merge_close_components(&mut components, led_sigma_px);
    let difference = Difference {
        on,
        off,
        width,
        threshold,
    };
    let mut spots: Vec<Spot, MAX_SPOTS> = Vec::new();
    for label in 0..components.used {
        if components.root(label as u8) != label as u8 {
            continue;
        }
        let Some(m) = components.moments.get(label) else {
            continue;
        };
        if m.n < params.min_pixels || m.n > params.max_pixels || m.w <= 0.0 {
            continue;
        }
        // Two LEDs seen nearly in line merge into one component: split it at its peaks.
        let peaks = find_peaks(&difference, m.bbox, merge_radius_px(m, led_sigma_px));
        if peaks.len() >= 2 {
            for peak in &peaks {
                if let Some(spot) = peak_spot(
                    on,
                    off,
                    width,
                    m.bbox,
                    &peaks,
                    peak,
                    threshold,
                    noise_sigma,
                    WINDOW_SIGMA_PX.max(led_sigma_px),
                    roi,
                ) {
                    insert_strongest(&mut spots, spot);
                }
            }
            continue;
        }
        let cu = m.wx / m.w;
        let cv = m.wy / m.w;
        let sigma = m.centroid_sigma(cu, cv, noise_sigma);
        let spot = Spot {
            u: cu + f32::from(roi.x),
            v: cv + f32::from(roi.y),
            flux: m.w,
            pixels: m.n,
            sigma_px: sigma.max(MIN_CENTROID_SIGMA_PX),
        };
        insert_strongest(&mut spots, spot);
    }
    Ok(SpotList {
        spots,
        noise_sigma,
        threshold,
    })
}

/// A spot with at least this many saturated on pixels is a saturated LED.
pub const MIN_SATURATED_PIXELS: u32 = 4;
/// An on pixel within full scale / this of the sensor's full scale counts as saturated (a
/// clipped pixel may sit a little under full scale after black-level or column offsets).
pub const SATURATION_MARGIN_DIVISOR: u16 = 100;

/// Within this distance of a component's maxima, or centroid, lie fragments of the same LED,
/// pixels ([`LED_MERGE_SIGMAS`], [`SATURATED_MERGE_SIGMAS`]).
fn merge_radius_px(m: &Moments, led_sigma_px: f32) -> f32 {
    let sigmas = if m.saturated >= MIN_SATURATED_PIXELS {
        SATURATED_MERGE_SIGMAS
    } else {
        LED_MERGE_SIGMAS
    };
    (sigmas * led_sigma_px).max(0.0)
}

/// Joins the components whose centroids are closer than the merge radius of either (see
/// [`merge_radius_px`]): fragments of one LED.
fn merge_close_components(components: &mut Components, led_sigma_px: f32) {
    if led_sigma_px <= 0.0 {
        return;
    }
    let used = components.used.min(MAX_LABELS);
    for a in 0..used {
        for b in (a + 1)..used {
            let (ra, rb) = (components.root(a as u8), components.root(b as u8));
            if ra == rb {
                continue;
            }
            let (Some(ma), Some(mb)) = (
                components.moments.get(usize::from(ra)),
                components.moments.get(usize::from(rb)),
            ) else {
                continue;
            };
            if ma.w <= 0.0 || mb.w <= 0.0 {
                continue;
            }
            let merge_px = merge_radius_px(ma, led_sigma_px).max(merge_radius_px(mb, led_sigma_px));
            let (dx, dy) = (ma.wx / ma.w - mb.wx / mb.w, ma.wy / ma.w - mb.wy / mb.w);
            if dx * dx + dy * dy < merge_px * merge_px {
                components.union(ra, rb);
            }
        }
    }
}

/// Joins the run `[start, end)` to the components of the 8-connected runs above it; returns its
/// label.
fn label_run(
    components: &mut Components,
    previous: &[Run],
    start: usize,
    end: usize,
) -> Result<u8, SpotError> {
    let mut label: Option<u8> = None;
    for run in previous {
        // 8-connectivity: touching diagonally counts.
        let touches = usize::from(run.start) <= end && start <= usize::from(run.end);
        if touches {
            label = Some(match label {
                None => components.root(run.label),
                Some(l) => components.union(l, run.label),
            });
        }
    }
    match label {
        Some(l) => Ok(l),
        None => components.create().ok_or(SpotError::Cluttered),
    }
}

/// Keeps the `MAX_SPOTS` strongest spots, sorted by flux, strongest first.
fn insert_strongest(spots: &mut Vec<Spot, MAX_SPOTS>, spot: Spot) {
    let position = spots
        .iter()
        .position(|s| s.flux < spot.flux)
        .unwrap_or(spots.len());
    if spots.is_full() {
        if position >= spots.len() {
            return;
        }
        spots.pop();
    }
    // Cannot fail: there is room and position ≤ len.
    let _ = spots.insert(position, spot);
}

#[cfg(test)]
mod tests;
