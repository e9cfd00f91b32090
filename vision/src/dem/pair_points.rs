//! One pair's contribution to the DEM: rectify with the ground-plane transform, match, and turn
//! the disparities into one height candidate per cell, by the paper's vertical-line construction
//! ([`super::vertical_line`]) or by the forward construction here: valid disparities become points
//! of S with a height sigma, splatted into cells.

use nalgebra::{Point3, Vector3};

use super::vertical_line::LineOutcome;
use super::{Candidate, Construction, DemError, DemParams, PairContribution, PairObserver};
use crate::rectify::{RectifiedPair, RectifyError, disparity_ranges};
use crate::stereo::{DisparityMap, StereoDisparities, StereoParams, match_pair};
use formats::dem_raster::GridGeometry;
use formats::head::HeadModel;
use formats::image::GreyImage;
use formats::survey::{Survey, SurveyPair};

/// Most points interpolated between two neighbouring pixels.
pub const MAX_SUBSTEPS: usize = 32;

/// Sampling step of the rectified image when finding the search range, pixels.
const RANGE_STEP_PX: usize = 8;

/// Disparities added on each side of the predicted search range, pixels.
const RANGE_MARGIN_PX: i32 = 2;

/// The disparity search range of a rectified pair with the ground-plane transform: the range
/// `params`' relief and distance bands predict, widened by `RANGE_MARGIN_PX` on each side
/// (`None` when no terrain of those bands is in view).
pub fn search_range(
    rp: &RectifiedPair,
    params: &DemParams,
) -> Result<Option<(i32, i32)>, RectifyError> {
    let ranges = disparity_ranges(
        &rp.rectification,
        &rp.site_from_left,
        params.relief_m,
        params.distance_m,
        RANGE_STEP_PX,
    )?;
    Ok(ranges.map(|r| {
        let (lo, hi) = r.transformed;
        (
            lo.floor() as i32 - RANGE_MARGIN_PX,
            hi.ceil() as i32 + RANGE_MARGIN_PX,
        )
    }))
}

/// A triangulated pixel: its point of S, the displacement of that point along its ray for one
/// sigma of disparity, and the measured disparity.
#[derive(Debug, Clone, Copy)]
struct SitePoint {
    p: Point3<f64>,
    delta: Vector3<f64>,
    d: f32,
}

/// Per-cell running sums of one pair: count, Σz, Σz², Σ one-sigma displacement, Σ extra
/// variance (interpolation between samples).
#[derive(Debug, Clone, Copy, Default)]
struct CellSums {
    n: f64,
    z: f64,
    zz: f64,
    delta: Vector3<f64>,
    extra: f64,
}

/// The height candidates of one pair for the cells of `params.grid` it reaches, by
/// `params.construction`; `on_pair` sees the pair's disparity map first.
pub fn pair_candidates(
    survey: &Survey,
    model: &HeadModel,
    pair: &SurveyPair,
    params: &DemParams,
    on_pair: &PairObserver<'_>,
) -> Result<(PairContribution, Vec<Candidate>), DemError> {
    let (rp, disparities, search) = matched_pair(survey, model, pair, params)?;
    on_pair(pair, &disparities.left)?;
    let candidates = match params.construction {
        Construction::VerticalLine => {
            super::vertical_line::line_candidates(&rp, &disparities.left, params)
        }
        Construction::Splat => {
            let points = site_points(&rp, &disparities.left, params);
            splat(&points, disparities.left.width(), &params.grid, params)
        }
    };
    Ok((
        PairContribution {
            id: pair.id.clone(),
            search_range: search,
            density: disparities.left.density(),
            cells: candidates.len(),
        },
        candidates,
    ))
}

/// The vertical-line outcome of every cell of one pair's footprint (cell index, height and
/// sigma or why none) under each of `variants` (the pair matched once, with the first's
/// settings), to find where cells are lost and compare settings on the same disparities;
/// [`pair_candidates`] builds the DEM.
pub fn pair_line_outcomes(
    survey: &Survey,
    model: &HeadModel,
    pair: &SurveyPair,
    variants: &[DemParams],
) -> Result<Vec<Vec<LineOutcome>>, DemError> {
    let Some(first) = variants.first() else {
        return Err(DemError::BadParams(
            "no parameter variants to compare".into(),
        ));
    };
    let (rp, disparities, _) = matched_pair(survey, model, pair, first)?;
    Ok(variants
        .iter()
        .map(|params| super::vertical_line::line_outcomes(&rp, &disparities.left, params))
        .collect())
}

/// Rectifies a pair with the ground-plane transform and matches it over the search range the
/// relief and distance bands predict (returned with the disparities).
fn matched_pair(
    survey: &Survey,
    model: &HeadModel,
    pair: &SurveyPair,
    params: &DemParams,
) -> Result<(RectifiedPair, StereoDisparities, (i32, i32)), DemError> {
    let (left, right) = survey.load_images(pair)?;
    let rectify_err = |source| DemError::Rectify {
        pair: pair.id.clone(),
        source,
    };
    let pad = params.frame_padding_px;
    let padded = padded_model(model, pad);
    let (left, right) = (padded_image(&left, pad), padded_image(&right, pad));
    let rp = RectifiedPair::new(&padded, pair.pan_rad, pair.tilt_rad, &left, &right, true)
        .map_err(rectify_err)?;
    let search = search_range(&rp, params)
        .map_err(rectify_err)?
        .ok_or_else(|| DemError::NoTerrain(pair.id.clone()))?;
    let stereo = StereoParams {
        min_disp: search.0,
        max_disp: search.1,
        ..params.stereo
    };
    let disparities =
        match_pair(&rp.left, &rp.right, &stereo).map_err(|source| DemError::Stereo {
            pair: pair.id.clone(),
            source,
        })?;
    Ok((rp, disparities, search))
}

/// `model` with its camera's sensor grown by `pad` pixels on every side (the principal point
/// moved with it), the camera of [`padded_image`]'s images.
fn padded_model(model: &HeadModel, pad: usize) -> HeadModel {
    let mut padded = model.clone();
    let grow = u32::try_from(2 * pad).unwrap_or(u32::MAX);
    padded.camera.width = padded.camera.width.saturating_add(grow);
    padded.camera.height = padded.camera.height.saturating_add(grow);
    padded.camera.cx += pad as f64;
    padded.camera.cy += pad as f64;
    padded
}

/// `image` inside a border of `pad` blank (0) pixels on every side: rectification rotates the
/// image, and without the border the rectified frame would cut off the original's corners and
/// edges (the matcher treats blank samples as fill, not texture).
fn padded_image(image: &GreyImage, pad: usize) -> GreyImage {
    if pad == 0 {
        return image.clone();
    }
    let w = image.width + 2 * pad;
    let mut out = GreyImage::zeros(w, image.height + 2 * pad, image.bits);
    for (row, src) in image.pixels.chunks_exact(image.width.max(1)).enumerate() {
        let start = (row + pad) * w + pad;
        out.pixels[start..start + image.width].copy_from_slice(src);
    }
    out
}

/// Triangulates every valid disparity inside the distance band (row-major, `None` elsewhere).
fn site_points(
    rp: &RectifiedPair,
    disp: &DisparityMap,
    params: &DemParams,
) -> Vec<Option<SitePoint>> {
    let camera = Point3::from(rp.site_from_left.translation.vector);
    let sd = params.disparity_sigma_px;
    let (w, h) = (disp.width(), disp.height());
    let mut out = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let d = disp.at(u, v);
            out.push(site_point(rp, u as f64, v as f64, d, sd).filter(|s| {
                let r = (s.p - camera).norm();
                r >= params.distance_m.0 && r <= params.distance_m.1
            }));
        }
    }
    out
}

fn site_point(rp: &RectifiedPair, u: f64, v: f64, d: f32, sd: f64) -> Option<SitePoint> {
    if !d.is_finite() {
        return None;
    }
    let dm = f64::from(d);
    let p = rp.point_in_site(u, v, dm)?;
    let p_plus = rp.point_in_site(u, v, dm + sd)?;
    let p_minus = rp.point_in_site(u, v, dm - sd)?;
    let delta = 0.5 * (p_plus - p_minus);
    (delta.iter().chain(p.coords.iter()).all(|c| c.is_finite())).then_some(SitePoint {
        p,
        delta,
        d,
    })
}

/// Drops the points, and points interpolated between neighbouring pixels on one surface, into
/// the grid, and returns one candidate per reached cell.
fn splat(
    points: &[Option<SitePoint>],
    width: usize,
    grid: &GridGeometry,
    params: &DemParams,
) -> Vec<Candidate> {
    let mut sums = vec![CellSums::default(); grid.len()];
    let mut add = |p: &Point3<f64>, delta: &Vector3<f64>, extra: f64| {
        if let Some(i) = grid.cell_of(p.x, p.y).and_then(|(c, r)| grid.index(c, r)) {
            let s = &mut sums[i];
            s.n += 1.0;
            s.z += p.z;
            s.zz += p.z * p.z;
            s.delta += delta;
            s.extra += extra * extra;
        }
    };
    let spacing = 0.5 * grid.cell_m;
    for (i, a) in points.iter().enumerate() {
        let Some(a) = a else { continue };
        add(&a.p, &a.delta, 0.0);
        let right = (i % width + 1 < width).then(|| i + 1);
        let below = Some(i + width).filter(|&j| j < points.len());
        for j in [right, below].into_iter().flatten() {
            let Some(b) = &points[j] else { continue };
            if (a.d - b.d).abs() > params.continuity_px {
                continue;
            }
            let gap = ((b.p.x - a.p.x).powi(2) + (b.p.y - a.p.y).powi(2)).sqrt();
            let n = ((gap / spacing).ceil() as usize).clamp(1, MAX_SUBSTEPS);
            for k in 1..n {
                let t = k as f64 / n as f64;
                let p = a.p + (b.p - a.p) * t;
                // The surface between two samples is unknown at the scale of their gap: up to
                // the height step times the distance to the nearer sample.
                let delta = a.delta + (b.delta - a.delta) * t;
                let between = (b.p.z - a.p.z).abs() * t.min(1.0 - t);
                add(&p, &delta, between);
            }
        }
    }
    candidates_of(&sums, grid)
}

/// One candidate per reached cell. The height error at a fixed cell from a disparity error is
/// the vertical part of the point's displacement along its ray minus the terrain's rise over its
/// horizontal part, `δz − ∇z·δxy`, with the slope ∇z from this pair's neighbouring cells; the
/// spread of heights inside the cell and the interpolation term are added in quadrature.
fn candidates_of(sums: &[CellSums], grid: &GridGeometry) -> Vec<Candidate> {
    let (w, h) = (grid.width, grid.height);
    let mean = |c: usize, r: usize| {
        let s = &sums[r * w + c];
        (s.n > 0.0).then(|| s.z / s.n)
    };
    // Central (or one-sided) difference of this pair's heights along one grid axis, per metre.
    let slope = |c: usize, r: usize, dc: isize, dr: isize| -> f64 {
        let at = |k: isize| {
            let (cc, rr) = (c as isize + k * dc, r as isize + k * dr);
            (cc >= 0 && rr >= 0 && (cc as usize) < w && (rr as usize) < h)
                .then(|| mean(cc as usize, rr as usize))
                .flatten()
        };
        match (at(-1), at(0), at(1)) {
            (Some(a), _, Some(b)) => (b - a) / (2.0 * grid.cell_m),
            (Some(a), Some(m), None) => (m - a) / grid.cell_m,
            (None, Some(m), Some(b)) => (b - m) / grid.cell_m,
            _ => 0.0,
        }
    };
    let mut out = Vec::new();
    for r in 0..h {
        for c in 0..w {
            let s = &sums[r * w + c];
            if s.n <= 0.0 {
                continue;
            }
            let z = s.z / s.n;
            let spread = (s.zz / s.n - z * z).max(0.0);
            let delta = s.delta / s.n;
            // Columns run to +x; rows run to −y.
            let (gx, gy) = (slope(c, r, 1, 0), -slope(c, r, 0, 1));
            let stereo = delta.z - gx * delta.x - gy * delta.y;
            let variance = stereo * stereo + spread + s.extra / s.n;
            out.push(Candidate {
                index: (r * w + c) as u32,
                z: z as f32,
                sigma: (variance.sqrt() as f32).max(f32::MIN_POSITIVE),
            });
        }
    }
    out
}
