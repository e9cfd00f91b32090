//! The paper's DEM construction (section 3.2, Fig. 9): per cell, the vertical line through the
//! cell centre is projected into one pair, and its intersection with the terrain is found through
//! the left disparity map.
//!
//! For a point P(z) = (x, y, z) of the line, two disparities are compared at its left pixel
//! (u(z), v(z)): its own, `d_line(z)` (the disparity P(z) would have), and the measured one,
//! `D(u(z), v(z))` (the disparity of the terrain the left camera sees through that pixel). Above
//! the terrain the visible surface lies behind P(z), so `g(z) = d_line(z) − D > 0`; below it, the
//! surface in front, `g < 0`. The shadow curve of the paper is the right-image projection of the
//! points triangulated along the line's left projection; where it meets the line's own right
//! projection, `g = 0`. The line is walked from the top of the relief band down in steps of
//! [`LINE_STEP_PX`] along its projection, D is read bilinearly, and the first sign change of g is
//! the height, interpolated linearly between the two samples.
//!
//! Unseen cells: a crossing is only accepted between samples on one continuous surface (the
//! disparities of the four pixels around each sample and of the two samples agree within
//! `DemParams::continuity_px`, at most [`MAX_GAP_SAMPLES`] unknown samples bridged). A cell
//! hidden from the left camera behind a rock meets the rock's silhouette instead: g jumps from
//! positive to negative across a disparity discontinuity, and the cell stays unseen. A cell hidden
//! from the right camera has no left disparity (the matcher's left–right check) and stays unseen.
//!
//! Cells behind small relief are hidden without any disparity jump the matcher could show (at
//! grazing sight lines a bump of centimetres hides decimetres of ground behind a sub-pixel
//! disparity step, smoothed over the matching window): the reconstructed surface there lies
//! nearly along the ray. Crossings where
//! the sight meets the reconstructed surface at less than [`MIN_GRAZING_RAD`] are refused. The
//! surface's direction comes from the disparities just above and below the crossing's pixel, or,
//! where those are unknown (next to an invalid band), from the line's own samples around the
//! crossing (`DemParams::surface_from_line`). Every refusal has its cause ([`Refusal`],
//! [`line_outcomes`]) so that lost cells can be counted by cause (BENCHMARKS.md, DEM).
//!
//! Height sigma ([`height_sigma`]): a disparity error δ moves the crossing by δ / |dg/dz|, with the
//! slope dg/dz measured on the curve itself over ± [`SLOPE_SPAN_PX`] (it holds both the line's own
//! disparity rate and the terrain's slope as seen by this pair), δ the matcher's
//! `DemParams::disparity_sigma_px`; in quadrature, the relief the matching window cannot resolve
//! over the pixel's ground footprint along the sight ([`unresolved_relief_m`] of
//! [`pixel_footprint_m`], a self-affine power law), which grows as the sight grazes the terrain.
//!
//! The line is sampled at the cell centre whatever the cell size (the construction makes regular
//! DEMs at any resolution, interpolating in the disparity map when cells are finer than pixels).

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use super::{Candidate, DemParams};
use crate::rectify::{GroundPlaneWarp, RectifiedPair};
use crate::stereo::DisparityMap;
use formats::dem_raster::GridGeometry;

/// Spacing of the samples along the projected vertical line, rectified left pixels.
pub const LINE_STEP_PX: f64 = 0.5;

/// Most samples along one vertical line (a 1 m relief band 1.5 m from a 1024² camera projects to
/// about 900 px).
pub const MAX_LINE_SAMPLES: usize = 4096;

/// Most consecutive unknown samples bridged at a crossing.
pub const MAX_GAP_SAMPLES: usize = 4;

/// Half the span of the curve over which the crossing's slope dg/dz is measured, pixels.
pub const SLOPE_SPAN_PX: f64 = 2.0;

/// Least share of the bilinear weight that known disparities must carry at a sample.
pub const MIN_KNOWN_WEIGHT: f64 = 0.25;

/// Default least angle between the line of sight and the reconstructed surface at the crossing
/// (`DemParams::min_grazing_rad`), radians; also the floor of the grazing angle in
/// [`pixel_footprint_m`].
/// Behind a rock the matcher interpolates the disparity across the occlusion edge, which
/// reconstructs a surface lying along the grazing ray (within a few pixel angles of it); real
/// terrain seen from the head meets the ray at least at the depression angle less its back slope.
pub const MIN_GRAZING_RAD: f64 = 0.02;

/// Half spans (rows) tried in turn for the surface direction at a crossing, the widest first.
const GRAZING_SPANS_PX: [f64; 3] = [2.0, 1.0, 0.5];

/// Smallest |dg/dz| accepted, residual pixels per metre (a line seen end-on gives no height).
const MIN_SLOPE_PX_PER_M: f64 = 1e-3;

/// Spacing of the rays that bound a pair's footprint on the grid, pixels.
const FOOTPRINT_STEP_PX: usize = 16;

/// Margin added around a pair's footprint, metres.
const FOOTPRINT_MARGIN_M: f64 = 0.5;

/// Relief the matcher cannot resolve over a ground footprint of 1 m along the sight, metres:
/// a matching window spans several pixels, and where the sight grazes the terrain each pixel
/// covers a long strip of it, whose relief the window smooths into one disparity. The relief of
/// natural (self-affine) terrain over a length `F` grows as `F^H` ([`RELIEF_EXPONENT`]), so the
/// term is `RELIEF_AT_1_M · (F / 1 m)^H` with `F` = [`pixel_footprint_m`], added to the height
/// sigma in quadrature. Fitted with [`RELIEF_EXPONENT`] and `DemParams::disparity_sigma_px` on
/// the 384² and 1024² small surveys of scene seed 2 (median |error|/σ in every band near 0.674);
/// checked on seed 1 (the CI test at 384², the full-size survey at 1024², BENCHMARKS.md DEM).
/// Session 2's linear law (0.10 · F, fitted on one resolution) was 1.3× optimistic at 1024².
pub const RELIEF_AT_1_M: f64 = 0.082;

/// Exponent H of the unresolved relief's growth with footprint length (self-affine terrain;
/// the simulator's fractal relief, amplitude ratio 0.55 per octave, has H = log2(1/0.55) ≈ 0.86).
pub const RELIEF_EXPONENT: f64 = 0.8;

/// Why a pair gives no height for a cell on its vertical line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Refusal {
    /// The line's projection misses the pair's left image.
    OffImage,
    /// No sample of the line has a usable disparity (unknown, left–right invalid, at an edge).
    NoDisparity,
    /// The first usable sample is already under the surface.
    StartsBelow,
    /// The line stays above the surface as far as its samples have disparities.
    NoCrossing,
    /// The sign change of g bridges more than [`MAX_GAP_SAMPLES`] unknown samples.
    LongGap,
    /// The sign change of g is across a disparity step (a silhouette).
    DisparityStep,
    /// The crossing lies outside the slant distance band.
    OutOfRange,
    /// The curve's slope dg/dz at the crossing is unknown or too small.
    NoSlope,
    /// The reconstructed surface's direction at the crossing is unknown.
    NoSurface,
    /// The sight meets the reconstructed surface at less than `DemParams::min_grazing_rad`.
    Grazing,
}

/// What the vertical line gives for one cell: its index and the height, or why none.
pub type LineOutcome = (u32, Result<LineHeight, Refusal>);

/// A pair's geometry as the vertical-line walk needs it: S → rectified left frame, the rectified
/// camera and the ground-plane transform.
#[derive(Debug, Clone, Copy)]
struct LineCamera {
    rect_from_site: Isometry3<f64>,
    f: f64,
    cx: f64,
    cy: f64,
    fb: f64,
    dcx: f64,
    warp: Option<GroundPlaneWarp>,
    width: f64,
    height: f64,
}

impl LineCamera {
    fn new(rp: &RectifiedPair) -> Self {
        let r = &rp.rectification;
        let rect_from_left = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            nalgebra::UnitQuaternion::from_rotation_matrix(&r.rect_from_left),
        );
        Self {
            rect_from_site: rect_from_left * rp.site_from_left.inverse(),
            f: r.left.fx,
            cx: r.left.cx,
            cy: r.left.cy,
            fb: r.left.fx * r.baseline_m,
            dcx: r.left.cx - r.right.cx,
            warp: rp.warp,
            width: f64::from(r.left.width),
            height: f64::from(r.left.height),
        }
    }

    /// Left pixel and geometric residual disparity of a point in the rectified frame.
    fn project(&self, p: &Point3<f64>) -> Option<(f64, f64, f64)> {
        if p.z <= 1e-6 {
            return None;
        }
        let u = self.f * p.x / p.z + self.cx;
        let v = self.f * p.y / p.z + self.cy;
        let d = self.fb / p.z + self.dcx;
        let r = self.warp.map_or(d, |w| w.residual_disparity(u, v, d));
        Some((u, v, r))
    }
}

/// One sample of the line: height, g, measured residual disparity, and its left pixel.
#[derive(Debug, Clone, Copy)]
struct Sample {
    z: f64,
    g: f64,
    measured: f64,
    u: f64,
    v: f64,
}

/// A height the vertical line gives for a cell, with its sigma and the sigma's two terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineHeight {
    /// Height, metres in S.
    pub z: f64,
    /// One-sigma uncertainty, metres ([`height_sigma`] of the terms below).
    pub sigma: f64,
    /// The disparity sigma moved through the curve's slope, metres.
    pub stereo_sigma: f64,
    /// The pixel's ground footprint along the sight ([`pixel_footprint_m`]), metres.
    pub footprint_m: f64,
}

impl LineHeight {
    /// The cell candidate of this height for cell `index` (σ kept positive, as combining needs).
    pub fn candidate(&self, index: u32) -> Candidate {
        Candidate {
            index,
            z: self.z as f32,
            sigma: (self.sigma as f32).max(f32::MIN_POSITIVE),
        }
    }
}

/// Length of terrain along the line of sight that one pixel covers, metres: `range / (f · sin θ)`
/// for a camera of focal length `f_px` whose sight meets the surface at an angle of sine
/// `grazing_sin` (bounded below by the sine of [`MIN_GRAZING_RAD`]).
pub fn pixel_footprint_m(range_m: f64, f_px: f64, grazing_sin: f64) -> f64 {
    range_m / (f_px * grazing_sin.max(MIN_GRAZING_RAD.sin()))
}

/// Height sigma of a crossing: the disparity sigma moved through the curve's slope `dg/dz`
/// (pixels per metre), and the unresolved relief over the pixel footprint
/// ([`unresolved_relief_m`]), in quadrature.
pub fn height_sigma(sigma_d_px: f64, slope_px_per_m: f64, footprint_m: f64) -> f64 {
    let stereo = sigma_d_px / slope_px_per_m.abs();
    stereo.hypot(unresolved_relief_m(footprint_m))
}

/// Relief the matcher cannot resolve over a footprint of `footprint_m` along the sight, metres:
/// [`RELIEF_AT_1_M`] · footprint^[`RELIEF_EXPONENT`].
pub fn unresolved_relief_m(footprint_m: f64) -> f64 {
    RELIEF_AT_1_M * footprint_m.max(0.0).powf(RELIEF_EXPONENT)
}

/// The height candidates of one pair for the cells of `params.grid` whose vertical line it sees
/// (rayon across grid rows).
pub fn line_candidates(
    rp: &RectifiedPair,
    disp: &DisparityMap,
    params: &DemParams,
) -> Vec<Candidate> {
    over_footprint(rp, disp, params, |index, height| {
        height.ok().map(|h| h.candidate(index))
    })
}

/// What the vertical line gives for every cell of the pair's footprint: (cell index, height
/// and sigma or why none), for diagnosing lost cells; [`line_candidates`] keeps the heights.
pub fn line_outcomes(
    rp: &RectifiedPair,
    disp: &DisparityMap,
    params: &DemParams,
) -> Vec<LineOutcome> {
    over_footprint(rp, disp, params, |index, height| Some((index, height)))
}

/// `keep` of the vertical line's outcome for every cell of the pair's footprint (cell index,
/// height or why none), rayon across grid rows.
fn over_footprint<T: Send>(
    rp: &RectifiedPair,
    disp: &DisparityMap,
    params: &DemParams,
    keep: impl Fn(u32, Result<LineHeight, Refusal>) -> Option<T> + Sync,
) -> Vec<T> {
    let camera = LineCamera::new(rp);
    let grid = &params.grid;
    let Some((c0, c1, r0, r1)) = footprint_cells(rp, grid, params) else {
        return Vec::new();
    };
    (r0..r1)
        .into_par_iter()
        .flat_map_iter(|row| {
            let (camera, keep) = (&camera, &keep);
            (c0..c1).filter_map(move |col| {
                let (x, y) = grid.cell_centre(col, row);
                let index = (row * grid.width + col) as u32;
                keep(index, cell_height(camera, disp, x, y, params))
            })
        })
        .collect()
}

/// Column and row ranges (half-open) of the grid cells the pair's left image can see within the
/// relief and distance bands, from rays every [`FOOTPRINT_STEP_PX`] over the image.
fn footprint_cells(
    rp: &RectifiedPair,
    grid: &GridGeometry,
    params: &DemParams,
) -> Option<(usize, usize, usize, usize)> {
    let r = &rp.rectification;
    let site_from_rect =
        rp.site_from_left.rotation.to_rotation_matrix() * r.rect_from_left.inverse();
    let origin = Point3::from(rp.site_from_left.translation.vector);
    let (w, h) = (r.left.width as usize, r.left.height as usize);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let us = (0..w)
        .step_by(FOOTPRINT_STEP_PX)
        .chain([w.saturating_sub(1)]);
    for u in us {
        let vs = (0..h)
            .step_by(FOOTPRINT_STEP_PX)
            .chain([h.saturating_sub(1)]);
        for v in vs {
            let ray = site_from_rect
                * Vector3::new(
                    (u as f64 - r.left.cx) / r.left.fx,
                    (v as f64 - r.left.cy) / r.left.fy,
                    1.0,
                )
                .normalize();
            for z in [params.relief_m.0, params.relief_m.1] {
                let far = params.distance_m.1;
                let t = if ray.z < -1e-12 {
                    ((z - origin.z) / ray.z).min(far)
                } else {
                    far
                };
                if t <= 0.0 {
                    continue;
                }
                let p = origin + ray * t;
                (x0, x1, y0, y1) = (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y));
            }
        }
    }
    if x0 > x1 {
        return None;
    }
    let m = FOOTPRINT_MARGIN_M;
    let (ca, ra) = grid.grid_coords(x0 - m, y1 + m);
    let (cb, rb) = grid.grid_coords(x1 + m, y0 - m);
    let clamp_c = |c: f64| (c.max(0.0) as usize).min(grid.width);
    let clamp_r = |r: f64| (r.max(0.0) as usize).min(grid.height);
    let (c0, c1, r0, r1) = (
        clamp_c(ca.floor()),
        clamp_c(cb.ceil()),
        clamp_r(ra.floor()),
        clamp_r(rb.ceil()),
    );
    (c0 < c1 && r0 < r1).then_some((c0, c1, r0, r1))
}

/// Bilinear residual disparity at (u, v) over the known ones of its four neighbours (weights
/// renormalised; at least [`MIN_KNOWN_WEIGHT`] of the weight known); `None` outside the map,
/// with too few known neighbours, or where they span more than `continuity` pixels (a surface
/// edge).
fn disparity_at(disp: &DisparityMap, u: f64, v: f64, continuity: f32) -> Option<f64> {
    let (w, h) = (disp.width(), disp.height());
    if !(u >= 0.0 && v >= 0.0) {
        return None;
    }
    let (u0, v0) = (u.floor() as usize, v.floor() as usize);
    if u0 + 1 >= w || v0 + 1 >= h {
        return None;
    }
    let (fu, fv) = (u - u0 as f64, v - v0 as f64);
    let q = [
        (disp.at(u0, v0), (1.0 - fu) * (1.0 - fv)),
        (disp.at(u0 + 1, v0), fu * (1.0 - fv)),
        (disp.at(u0, v0 + 1), (1.0 - fu) * fv),
        (disp.at(u0 + 1, v0 + 1), fu * fv),
    ];
    let (mut lo, mut hi, mut sw, mut swd) = (f32::INFINITY, f32::NEG_INFINITY, 0.0, 0.0);
    for (d, weight) in q {
        if d.is_finite() {
            (lo, hi) = (lo.min(d), hi.max(d));
            sw += weight;
            swd += weight * f64::from(d);
        }
    }
    (sw >= MIN_KNOWN_WEIGHT && hi - lo <= continuity).then(|| swd / sw)
}

/// Height and sigma of the terrain on the vertical line through (x, y), as this pair sees it.
fn cell_height(
    camera: &LineCamera,
    disp: &DisparityMap,
    x: f64,
    y: f64,
    params: &DemParams,
) -> Result<LineHeight, Refusal> {
    let (z_lo, z_hi) = params.relief_m;
    let base = camera.rect_from_site * Point3::new(x, y, 0.0);
    let up = camera.rect_from_site.rotation * Vector3::z();
    let at = |z: f64| base + up * z;
    let (ut, vt, _) = camera.project(&at(z_hi)).ok_or(Refusal::OffImage)?;
    let (ub, vb, _) = camera.project(&at(z_lo)).ok_or(Refusal::OffImage)?;
    let (w, h) = (camera.width, camera.height);
    if (ut < 0.0 && ub < 0.0)
        || (vt < 0.0 && vb < 0.0)
        || (ut >= w && ub >= w)
        || (vt >= h && vb >= h)
    {
        return Err(Refusal::OffImage);
    }
    let length = (ut - ub).hypot(vt - vb);
    let n = ((length / LINE_STEP_PX).ceil() as usize + 1).clamp(2, MAX_LINE_SAMPLES);
    let dz = (z_hi - z_lo) / (n - 1) as f64;
    let sample = |k: usize| -> Option<Sample> {
        let z = z_hi - dz * k as f64;
        let (u, v, r) = camera.project(&at(z))?;
        let measured = disparity_at(disp, u, v, params.continuity_px)?;
        Some(Sample {
            z,
            g: r - measured,
            measured,
            u,
            v,
        })
    };
    let mut last: Option<(usize, Sample)> = None;
    for k in 0..n {
        let Some(s) = sample(k) else { continue };
        match last {
            Some((j, prev)) if prev.g > 0.0 && s.g <= 0.0 => {
                if k - j > MAX_GAP_SAMPLES + 1 {
                    return Err(Refusal::LongGap);
                }
                if (s.measured - prev.measured).abs()
                    > f64::from(params.continuity_px) * (k - j) as f64
                {
                    return Err(Refusal::DisparityStep);
                }
                let t = prev.g / (prev.g - s.g);
                let z = prev.z + (s.z - prev.z) * t;
                return finish(camera, disp, params, &at, z, (j, k), &sample);
            }
            None if s.g <= 0.0 => return Err(Refusal::StartsBelow),
            _ => last = Some((k, s)),
        }
    }
    Err(if last.is_some() {
        Refusal::NoCrossing
    } else {
        Refusal::NoDisparity
    })
}

/// Checks the distance band at the crossing height `z` (between samples `j` and `k`) and turns
/// the slope of g there into the height sigma.
fn finish(
    camera: &LineCamera,
    disp: &DisparityMap,
    params: &DemParams,
    at: &impl Fn(f64) -> Point3<f64>,
    z: f64,
    (j, k): (usize, usize),
    sample: &impl Fn(usize) -> Option<Sample>,
) -> Result<LineHeight, Refusal> {
    let p = at(z);
    let range = p.coords.norm();
    if range < params.distance_m.0 || range > params.distance_m.1 {
        return Err(Refusal::OutOfRange);
    }
    // Slope of g over ± SLOPE_SPAN_PX around the crossing, falling back to the bracket.
    let span = (SLOPE_SPAN_PX / LINE_STEP_PX).ceil() as usize;
    let wide = j
        .checked_sub(span)
        .and_then(|a| Some((sample(a)?, sample(k + span)?)));
    let (a, b) = match wide {
        Some(pair) => pair,
        None => (
            sample(j).ok_or(Refusal::NoSlope)?,
            sample(k).ok_or(Refusal::NoSlope)?,
        ),
    };
    let slope = (a.g - b.g) / (a.z - b.z);
    if slope.is_nan() || slope.abs() < MIN_SLOPE_PX_PER_M {
        return Err(Refusal::NoSlope);
    }
    // The surface direction across rows at the crossing's pixel, or else between the line's own
    // samples around the crossing (the same surface points, sampled along the line's projection).
    let grazing_sin = GRAZING_SPANS_PX
        .iter()
        .find_map(|&span| grazing_sine(camera, disp, params, &p, span))
        .or_else(|| {
            params
                .surface_from_line
                .then(|| sight_surface_sine(camera, &p, &a, &b))
                .flatten()
        })
        .ok_or(Refusal::NoSurface)?;
    if grazing_sin < params.min_grazing_rad.sin() {
        return Err(Refusal::Grazing);
    }
    let footprint = pixel_footprint_m(range, camera.f, grazing_sin);
    let stereo_sigma = params.disparity_sigma_px / slope.abs();
    Ok(LineHeight {
        z,
        sigma: height_sigma(params.disparity_sigma_px, slope, footprint),
        stereo_sigma,
        footprint_m: footprint,
    })
}

/// The point of the rectified frame that left pixel (u, v) with measured residual disparity
/// `r` triangulates to.
fn rectified_point(camera: &LineCamera, u: f64, v: f64, r: f64) -> Option<Point3<f64>> {
    let d = camera.warp.map_or(r, |w| w.rectified_disparity(u, v, r)) - camera.dcx;
    if d.is_nan() || d <= 0.0 {
        return None;
    }
    let z = camera.fb / d;
    Some(Point3::new(
        (u - camera.cx) * z / camera.f,
        (v - camera.cy) * z / camera.f,
        z,
    ))
}

/// Sine of the angle between the sight to `p` and the chord between two triangulated points.
fn chord_sine(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> Option<f64> {
    let tangent = b - a;
    let norm = tangent.norm();
    (norm > 0.0).then(|| tangent.cross(&p.coords.normalize()).norm() / norm)
}

/// Sine of the angle between the sight to `p` and the surface through the terrain points the
/// line's samples `a` and `b` measure (their own pixels and disparities).
fn sight_surface_sine(camera: &LineCamera, p: &Point3<f64>, a: &Sample, b: &Sample) -> Option<f64> {
    let pa = rectified_point(camera, a.u, a.v, a.measured)?;
    let pb = rectified_point(camera, b.u, b.v, b.measured)?;
    chord_sine(p, &pa, &pb)
}

/// Sine of the angle between the line of sight to `p` (rectified frame, camera at the origin)
/// and the surface the disparity map reconstructs there: the points triangulated ± `span` rows
/// above and below p's left pixel give the surface's direction in the sight's vertical
/// plane. `None` where those pixels have no disparity.
fn grazing_sine(
    camera: &LineCamera,
    disp: &DisparityMap,
    params: &DemParams,
    p: &Point3<f64>,
    span: f64,
) -> Option<f64> {
    let (u, v, _) = camera.project(p)?;
    let continuity = params.continuity_px;
    let point = |v: f64| rectified_point(camera, u, v, disparity_at(disp, u, v, continuity)?);
    chord_sine(p, &point(v - span)?, &point(v + span)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_disparity_interpolates_a_ramp_and_refuses_edges_and_holes() {
        // A ramp d = 0.1 u + 0.05 v on 8 × 8 pixels.
        let values: Vec<f32> = (0..64)
            .map(|i| 0.1 * (i % 8) as f32 + 0.05 * (i / 8) as f32)
            .collect();
        let mut disp = DisparityMap::new(8, 8, values).unwrap();
        let d = disparity_at(&disp, 2.25, 3.5, 1.0).unwrap();
        assert!((d - (0.1 * 2.25 + 0.05 * 3.5)).abs() < 1e-6, "{d}");
        assert!(disparity_at(&disp, -0.1, 3.0, 1.0).is_none());
        assert!(disparity_at(&disp, 7.5, 3.0, 1.0).is_none());
        // One unknown neighbour far from the sample: the others carry it.
        disp.values_mut()[3 * 8 + 3] = f32::NAN;
        let d = disparity_at(&disp, 2.1, 2.1, 1.0).unwrap();
        assert!((d - (0.1 * 2.1 + 0.05 * 2.1)).abs() < 0.01, "{d}");
        // Right on the unknown pixel: too little known weight.
        assert!(disparity_at(&disp, 2.95, 2.95, 1.0).is_none());
        // A step of 2 px between neighbours is a surface edge.
        disp.values_mut()[5 * 8 + 6] = 5.0;
        assert!(disparity_at(&disp, 5.5, 4.5, 1.0).is_none());
    }

    #[test]
    fn height_sigma_grows_with_grazing_footprint() {
        // Facing the sight (sin θ = 1) at 10 m with f = 1000 px: 1 cm footprint, stereo term
        // 0.25 px / 50 px/m = 5 mm dominates the relief over 1 cm (0.082 · 0.01^0.8 = 2 mm).
        let facing = height_sigma(0.25, 50.0, pixel_footprint_m(10.0, 1000.0, 1.0));
        let stereo_only = 0.005f64.hypot(unresolved_relief_m(0.01));
        assert!((facing - stereo_only).abs() < 1e-9, "{facing}");
        assert!((facing - 0.005).abs() < 6e-4, "{facing}");
        // Grazing at sin θ = 0.05: 20 cm footprint, relief term 2 cm dominates.
        let grazing = height_sigma(0.25, 50.0, pixel_footprint_m(10.0, 1000.0, 0.05));
        let relief = RELIEF_AT_1_M * 0.2f64.powf(RELIEF_EXPONENT);
        assert!((grazing - 0.005f64.hypot(relief)).abs() < 1e-9, "{grazing}");
        assert!(grazing > 3.0 * facing);
    }
}
