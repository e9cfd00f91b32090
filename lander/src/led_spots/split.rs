//! Splitting one component of the difference at its separate maxima: two LEDs seen nearly in
//! line merge into one component above the threshold, and each maximum with a dip of the
//! difference between it and the others (and farther than the merge radius of one LED's image)
//! gets its own spot, centred by a Gaussian window over the pixels nearer to it than to the
//! others.

use hal::Roi;
use heapless::Vec;

use super::{Moments, Spot, pixel_difference};

/// Smallest centroid standard deviation of a spot split from a merged pair, pixels (the
/// crosstalk of two PSFs two or three pixels apart).
pub const SPLIT_CENTROID_SIGMA_PX: f32 = 0.15;
/// Narrowest Gaussian window of a split spot's centroid, pixels (about the PSF's; an LED image
/// larger than that widens it to its own standard deviation).
pub const WINDOW_SIGMA_PX: f32 = 1.0;
/// Iterations of the windowed centroid.
const WINDOW_ITERATIONS: usize = 5;
/// Most peaks looked for in one component.
pub const MAX_PEAKS: usize = 6;
/// Two maxima are separate LEDs when the difference dips below this fraction of the smaller
/// peak on the line between them (a saturated plateau does not dip).
pub const SADDLE_FRACTION: f32 = 0.9;

/// The difference of one region, for the search of its maxima.
pub(super) struct Difference<'a> {
    pub(super) on: &'a [u16],
    pub(super) off: &'a [u16],
    pub(super) width: usize,
    pub(super) threshold: f32,
}

impl Difference<'_> {
    /// The difference at a region pixel (0 outside).
    fn at(&self, x: usize, y: usize) -> f32 {
        diff(self.on, self.off, self.width, x, y)
    }
}

/// The difference at a region pixel (0 outside).
fn diff(on: &[u16], off: &[u16], width: usize, x: usize, y: usize) -> f32 {
    let i = y * width + x;
    match (on.get(i), off.get(i)) {
        (Some(a), Some(b)) if x < width => pixel_difference(*a, *b),
        _ => 0.0,
    }
}

/// Separate local maxima of the difference inside `bbox` (region pixels, inclusive).
pub(super) fn find_peaks(
    difference: &Difference<'_>,
    bbox: (u16, u16, u16, u16),
    merge_px: f32,
) -> Vec<(u16, u16, f32), MAX_PEAKS> {
    let mut peaks: Vec<(u16, u16, f32), MAX_PEAKS> = Vec::new();
    let (x0, y0, x1, y1) = (
        usize::from(bbox.0),
        usize::from(bbox.1),
        usize::from(bbox.2),
        usize::from(bbox.3),
    );
    if x1 == x0 && y1 == y0 {
        return peaks;
    }
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = difference.at(x, y);
            if d <= difference.threshold {
                continue;
            }
            let mut is_max = true;
            for (dx, dy) in [
                (-1i32, -1i32),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                if nx < 0 || ny < 0 {
                    continue;
                }
                if difference.at(nx as usize, ny as usize) > d {
                    is_max = false;
                    break;
                }
            }
            if !is_max {
                continue;
            }
            let candidate = (x as u16, y as u16, d);
            // A maximum joined to a known peak without a dip, or within one LED's image of it,
            // is part of it.
            let joined = peaks.iter().position(|p| {
                let (dx, dy) = (
                    f32::from(p.0) - f32::from(candidate.0),
                    f32::from(p.1) - f32::from(candidate.1),
                );
                dx * dx + dy * dy < merge_px * merge_px || !dips_between(difference, p, &candidate)
            });
            match joined {
                Some(i) => {
                    if let Some(p) = peaks.get_mut(i)
                        && candidate.2 > p.2
                    {
                        *p = candidate;
                    }
                }
                None => {
                    if peaks.push(candidate).is_err() {
                        break;
                    }
                }
            }
        }
    }
    peaks
}

/// Whether the difference dips below [`SADDLE_FRACTION`] of the smaller peak on the line
/// between two peaks.
fn dips_between(difference: &Difference<'_>, a: &(u16, u16, f32), b: &(u16, u16, f32)) -> bool {
    let (dx, dy) = (
        f32::from(b.0) - f32::from(a.0),
        f32::from(b.1) - f32::from(a.1),
    );
    let steps = libm::fabsf(dx).max(libm::fabsf(dy)) as usize;
    if steps < 2 {
        return false;
    }
    let floor = SADDLE_FRACTION * a.2.min(b.2);
    (1..steps).any(|k| {
        let t = k as f32 / steps as f32;
        let x = libm::roundf(f32::from(a.0) + t * dx) as usize;
        let y = libm::roundf(f32::from(a.1) + t * dy) as usize;
        difference.at(x, y) < floor
    })
}

/// The spot of one peak of a split component: the weighted centroid of the above-threshold
/// pixels of the box nearer to this peak than to any other.
#[allow(clippy::too_many_arguments)]
pub(super) fn peak_spot(
    on: &[u16],
    off: &[u16],
    width: usize,
    bbox: (u16, u16, u16, u16),
    peaks: &[(u16, u16, f32)],
    peak: &(u16, u16, f32),
    threshold: f32,
    noise_sigma: f32,
    window_sigma: f32,
    roi: Roi,
) -> Option<Spot> {
    let d2 = |p: &(u16, u16, f32), x: usize, y: usize| {
        let (dx, dy) = (x as f32 - f32::from(p.0), y as f32 - f32::from(p.1));
        dx * dx + dy * dy
    };
    // Gaussian-windowed centroid (iterated from the peak pixel) over the pixels nearer this
    // peak than any other: the window suppresses the neighbour's tail.
    let (mut cu, mut cv) = (f32::from(peak.0), f32::from(peak.1));
    let mut m = Moments::default();
    for _ in 0..WINDOW_ITERATIONS {
        m = Moments::default();
        let (mut wx, mut wy, mut w) = (0.0f32, 0.0f32, 0.0f32);
        for y in usize::from(bbox.1)..=usize::from(bbox.3) {
            for x in usize::from(bbox.0)..=usize::from(bbox.2) {
                let d = diff(on, off, width, x, y);
                if d <= threshold {
                    continue;
                }
                let mine = d2(peak, x, y);
                if !peaks.iter().all(|p| d2(p, x, y) >= mine) {
                    continue;
                }
                let (dx, dy) = (x as f32 - cu, y as f32 - cv);
                let g = libm::expf(-(dx * dx + dy * dy) / (2.0 * window_sigma * window_sigma));
                wx += g * d * x as f32;
                wy += g * d * y as f32;
                w += g * d;
                m.add(x as f32, y as f32, d);
            }
        }
        if w <= 0.0 {
            return None;
        }
        cu = wx / w;
        cv = wy / w;
    }
    if m.w <= 0.0 {
        return None;
    }
    let sigma = m.centroid_sigma(cu, cv, noise_sigma);
    Some(Spot {
        u: cu + f32::from(roi.x),
        v: cv + f32::from(roi.y),
        flux: m.w,
        pixels: m.n,
        // The neighbour's tail pulls a split centroid: say so in its uncertainty.
        sigma_px: sigma.max(SPLIT_CENTROID_SIGMA_PX),
    })
}
