//! The rover pose from triangulated LED candidates (paper section 1.2).
//!
//! Candidates are 3-D points in S, one per left/right spot pairing that passed the epipolar test;
//! some are not LEDs (a reflection, a hot pixel, a second bright spot, a wrong pairing). The fit
//! finds which candidate is which LED of the known layout by hypothesise-and-verify: every pair of
//! candidates whose 3-D distance matches the distance of a pair of layout LEDs gives a planar
//! hypothesis (x, y, heading); the hypothesis explaining the most candidates wins. The winner is
//! refined with a 3-D rigid fit (Kabsch) of the layout to its candidates, dropping the worst
//! residual while it is past the outlier limit. Bounded: at most [`MAX_CANDIDATES`]² ×
//! [`MAX_LEDS`]² hypotheses, each checked in `MAX_LEDS × MAX_CANDIDATES` steps.

use heapless::Vec;
use nalgebra::{Matrix3, Matrix6, Point3, Rotation3, Vector3, Vector6};

/// Most LEDs on the rover (the `hal` LED mask is 8 bits).
pub const MAX_LEDS: usize = 8;
/// Most candidate points considered in one fix.
pub const MAX_CANDIDATES: usize = 16;
/// Fewest LEDs a fix needs (a rigid 3-D pose needs three non-collinear points).
pub const MIN_LEDS_FOR_FIX: usize = 3;
/// Most distinct LED assignments refined in 3-D in one fix.
pub const MAX_PROPOSALS: usize = 24;

/// The known LED positions in the rover frame R (x forward, y left, z up), metres.
#[derive(Debug, Clone, PartialEq)]
pub struct LedLayout {
    /// One point per LED, in LED index order.
    pub leds: Vec<Point3<f32>, MAX_LEDS>,
}

/// Why a layout was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum LayoutError {
    /// Fewer than [`MIN_LEDS_FOR_FIX`] LEDs, or a coordinate that is not finite.
    TooFewLeds,
    /// All LEDs lie on one line: the heading about that line cannot be observed.
    Collinear,
}

impl LedLayout {
    /// Checks a layout: at least three finite, non-collinear LEDs.
    pub fn new(leds: &[Point3<f32>]) -> Result<Self, LayoutError> {
        let mut v = Vec::new();
        for p in leds {
            if !p.iter().all(|c| c.is_finite()) {
                return Err(LayoutError::TooFewLeds);
            }
            v.push(*p).map_err(|_| LayoutError::TooFewLeds)?;
        }
        if v.len() < MIN_LEDS_FOR_FIX {
            return Err(LayoutError::TooFewLeds);
        }
        let (Some(a), Some(b)) = (v.first(), v.get(1)) else {
            return Err(LayoutError::TooFewLeds);
        };
        let ab = b - a;
        let spread = v
            .iter()
            .map(|p| (p - a).cross(&ab).norm())
            .fold(0.0, f32::max);
        if spread < 1e-4 * ab.norm_squared().max(1e-6) {
            return Err(LayoutError::Collinear);
        }
        Ok(Self { leds: v })
    }
}

/// One triangulated LED candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Position in S, metres.
    pub site: Point3<f32>,
    /// Index of its left spot (a spot is used by at most one LED).
    pub left_spot: u8,
    /// Index of its right spot.
    pub right_spot: u8,
    /// Standard deviation of the position along the line of sight (the depth), metres.
    pub sigma_m: f32,
    /// Standard deviation across the line of sight, metres.
    pub sigma_lateral_m: f32,
    /// Unit line of sight from the camera to the point, in S.
    pub line_of_sight: Vector3<f32>,
}

/// Tolerances of the fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitParams {
    /// A hypothesis explains a candidate closer than this to a transformed LED, metres.
    pub match_tolerance_m: f32,
    /// After the rigid fit, a candidate farther than this from its LED is an outlier, metres
    /// (or farther than `outlier_k_sigma` of its own standard deviation, if that is larger).
    pub outlier_limit_m: f32,
    /// Outlier limit as a multiple of a candidate's standard deviation.
    pub outlier_k_sigma: f32,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            match_tolerance_m: 0.08,
            outlier_limit_m: 0.02,
            outlier_k_sigma: 4.0,
        }
    }
}

/// A rover pose fix in S with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoverFix {
    /// Origin of R (centre of the footprint on the ground) in S, metres.
    pub position: Point3<f32>,
    /// Heading: angle of R's x axis in S's xy-plane from S's x axis, radians, counter-clockwise.
    pub heading: f32,
    /// Pitch: rotation about R's y axis, right-handed (nose down positive), radians.
    pub pitch: f32,
    /// Roll: rotation about R's x axis, right-handed (left side up positive), radians.
    pub roll: f32,
    /// Standard deviation of x and y, metres.
    pub sigma_position_m: f32,
    /// Standard deviation of the heading, radians.
    pub sigma_heading_rad: f32,
    /// Root-mean-square distance of the used candidates from their LEDs, metres.
    pub residual_rms_m: f32,
    /// Bit `i` set when LED `i` was used.
    pub leds_used: u8,
}

/// Most iterations of the 3 × 3 SVD of the Kabsch fit (a well-posed 3 × 3 converges in well
/// under 20).
pub const SVD_MAX_ITERATIONS: usize = 64;

impl RoverFix {
    /// Whether every value is finite and both standard deviations are non-negative: a fix
    /// that is not is never reported nor acted on (a NaN deviation passes every limit).
    pub fn is_finite(&self) -> bool {
        let values = [
            self.heading,
            self.pitch,
            self.roll,
            self.sigma_position_m,
            self.sigma_heading_rad,
            self.residual_rms_m,
        ];
        self.position.iter().all(|v| v.is_finite())
            && values.iter().all(|v| v.is_finite())
            && self.sigma_position_m >= 0.0
            && self.sigma_heading_rad >= 0.0
    }
}

/// Why no fix came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum FixError {
    /// Fewer than [`MIN_LEDS_FOR_FIX`] candidates match the layout.
    TooFewLeds {
        /// Number of LEDs matched.
        matched: u8,
    },
    /// The rigid fit did not converge to a proper rotation.
    Degenerate,
    /// A candidate, the fit or its covariance is not finite (NaN or infinite input).
    NotFinite,
}

/// One LED-to-candidate assignment: `assignment[led] = Some(candidate index)`.
type Assignment = [Option<u8>; MAX_LEDS];

/// Two fits whose residuals differ by less than this are equally good, metres: a symmetric
/// layout (a rectangle of LEDs at one height) fits as well turned by 180°, and only the
/// predicted heading can tell which is right.
pub const RESIDUAL_TIE_M: f32 = 0.003;

/// Fits the layout to the candidates. Among equally good fits the one with the heading nearest
/// `prior_heading` wins (the heading the rover is expected to have, if known).
pub fn fit_rover(
    layout: &LedLayout,
    candidates: &[Candidate],
    params: &FitParams,
    prior_heading: Option<f32>,
) -> Result<RoverFix, FixError> {
    let candidates = candidates
        .get(..candidates.len().min(MAX_CANDIDATES))
        .unwrap_or(&[]);
    // Distinct assignments proposed by the planar hypotheses, with how many LEDs each explains.
    // (assignment, planar cost), the cheapest kept when there are more than fit.
    let mut proposals: Vec<(Assignment, f32), MAX_PROPOSALS> = Vec::new();
    let mut best_count = 0usize;
    for (a, ca) in candidates.iter().enumerate() {
        for (b, cb) in candidates.iter().enumerate() {
            if a == b || ca.left_spot == cb.left_spot || ca.right_spot == cb.right_spot {
                continue;
            }
            let d_cand = (cb.site - ca.site).norm();
            for (i, li) in layout.leds.iter().enumerate() {
                for (j, lj) in layout.leds.iter().enumerate() {
                    if i == j {
                        continue;
                    }
                    let d_led = (lj - li).norm();
                    if libm::fabsf(d_cand - d_led) > params.match_tolerance_m {
                        continue;
                    }
                    // Planar hypothesis mapping LED i to candidate a and j's direction to b's.
                    let heading = libm::atan2f(cb.site.y - ca.site.y, cb.site.x - ca.site.x)
                        - libm::atan2f(lj.y - li.y, lj.x - li.x);
                    let (s, c) = libm::sincosf(heading);
                    let tx = ca.site.x - (c * li.x - s * li.y);
                    let ty = ca.site.y - (s * li.x + c * li.y);
                    let (assignment, count, cost) =
                        assign(layout, candidates, params, |p: &Point3<f32>| {
                            (c * p.x - s * p.y + tx, s * p.x + c * p.y + ty)
                        });
                    if count < MIN_LEDS_FOR_FIX || count < best_count {
                        continue;
                    }
                    if count > best_count {
                        proposals.clear();
                        best_count = count;
                    }
                    if proposals.iter().any(|(p, _)| *p == assignment) {
                        continue;
                    }
                    if let Err(entry) = proposals.push((assignment, cost)) {
                        // Full: the new proposal replaces the costliest one if it is cheaper.
                        let worst = proposals
                            .iter()
                            .enumerate()
                            .max_by(|x, y| x.1.1.total_cmp(&y.1.1))
                            .map(|(i, p)| (i, p.1));
                        if let Some((i, worst_cost)) = worst
                            && entry.1 < worst_cost
                            && let Some(slot) = proposals.get_mut(i)
                        {
                            *slot = entry;
                        }
                    }
                }
            }
        }
    }
    if best_count < MIN_LEDS_FOR_FIX {
        return Err(FixError::TooFewLeds {
            matched: best_count as u8,
        });
    }
    // The planar hypotheses cannot see height, so a symmetric layout gives several proposals
    // (a rectangle turned by 180°, say); the 3-D rigid fit tells them apart.
    let mut best: Result<RoverFix, FixError> = Err(FixError::TooFewLeds { matched: 0 });
    for (assignment, _) in proposals.iter() {
        let fix = refine(layout, candidates, params, *assignment);
        best = match (best, fix) {
            (Ok(b), Ok(f)) => {
                let (nb, nf) = (b.leds_used.count_ones(), f.leds_used.count_ones());
                let tie = libm::fabsf(f.residual_rms_m - b.residual_rms_m) < RESIDUAL_TIE_M;
                let closer = |x: &RoverFix| {
                    prior_heading.map_or(0.0, |h| {
                        libm::fabsf(libm::remainderf(x.heading - h, core::f32::consts::TAU))
                    })
                };
                let better = if tie && prior_heading.is_some() {
                    closer(&f) < closer(&b)
                } else {
                    f.residual_rms_m < b.residual_rms_m
                };
                if nf > nb || (nf == nb && better) {
                    Ok(f)
                } else {
                    Ok(b)
                }
            }
            (Err(_), f) => f,
            (b, Err(_)) => b,
        };
    }
    best
}

/// Assigns each LED the nearest unused candidate (in the xy-plane) under a planar hypothesis;
/// returns the assignment, how many LEDs it explains and the sum of their squared distances.
fn assign(
    layout: &LedLayout,
    candidates: &[Candidate],
    params: &FitParams,
    site_xy_from_rover: impl Fn(&Point3<f32>) -> (f32, f32),
) -> (Assignment, usize, f32) {
    let mut assignment: Assignment = [None; MAX_LEDS];
    let mut predicted = [(0.0f32, 0.0f32); MAX_LEDS];
    for (slot, p) in predicted.iter_mut().zip(layout.leds.iter()) {
        *slot = site_xy_from_rover(p);
    }
    let mut used_left = 0u32;
    let mut used_right = 0u32;
    let mut count = 0;
    let mut cost = 0.0;
    let tol2 = params.match_tolerance_m * params.match_tolerance_m;
    // Closest pair first over all (LED, candidate) pairs, so that an LED that is not seen does
    // not take the candidate of a neighbour. At most MAX_LEDS rounds.
    for _ in 0..layout.leds.len() {
        let mut nearest: Option<(usize, usize, f32)> = None;
        for (led, &(x, y)) in predicted.iter().enumerate().take(layout.leds.len()) {
            if assignment.get(led).copied().flatten().is_some() {
                continue;
            }
            for (k, c) in candidates.iter().enumerate() {
                if used_left & bit(c.left_spot) != 0 || used_right & bit(c.right_spot) != 0 {
                    continue;
                }
                let d2 = (c.site.x - x) * (c.site.x - x) + (c.site.y - y) * (c.site.y - y);
                if d2 < tol2 && nearest.is_none_or(|(_, _, best)| d2 < best) {
                    nearest = Some((led, k, d2));
                }
            }
        }
        let Some((led, k, d2)) = nearest else {
            break;
        };
        if let (Some(slot), Some(c)) = (assignment.get_mut(led), candidates.get(k)) {
            *slot = Some(k as u8);
            used_left |= bit(c.left_spot);
            used_right |= bit(c.right_spot);
            count += 1;
            cost += d2;
        }
    }
    (assignment, count, cost)
}

fn bit(index: u8) -> u32 {
    1u32.checked_shl(u32::from(index)).unwrap_or(0)
}

/// Rigid 3-D fit of the assigned LEDs, dropping the worst outlier while one is past the limit.
fn refine(
    layout: &LedLayout,
    candidates: &[Candidate],
    params: &FitParams,
    mut assignment: Assignment,
) -> Result<RoverFix, FixError> {
    for _ in 0..MAX_LEDS {
        let (rotation, translation) = kabsch(layout, candidates, &assignment)?;
        let fit = residuals(
            layout,
            candidates,
            params,
            &assignment,
            &rotation,
            &translation,
        );
        let (n, sum2, sigma2) = (fit.n, fit.sum2, fit.sigma2);
        if n < MIN_LEDS_FOR_FIX {
            return Err(FixError::TooFewLeds { matched: n as u8 });
        }
        if fit.max > 1.0 {
            if n == MIN_LEDS_FOR_FIX {
                return Err(FixError::TooFewLeds {
                    matched: (n - 1) as u8,
                });
            }
            // One bad point drags the whole fit, so its own residual need not be the largest:
            // drop the LED whose removal leaves the best fit of the others.
            let mut drop: Option<(usize, f32)> = None;
            for led in 0..MAX_LEDS {
                if assignment.get(led).copied().flatten().is_none() {
                    continue;
                }
                let mut trial = assignment;
                if let Some(slot) = trial.get_mut(led) {
                    *slot = None;
                }
                let Ok((r, t)) = kabsch(layout, candidates, &trial) else {
                    continue;
                };
                let worst = residuals(layout, candidates, params, &trial, &r, &t).max;
                if drop.is_none_or(|(_, w)| worst < w) {
                    drop = Some((led, worst));
                }
            }
            match drop.and_then(|(led, _)| assignment.get_mut(led)) {
                Some(slot) => *slot = None,
                None => return Err(FixError::Degenerate),
            }
            continue;
        }
        let nf = n as f32;
        let residual_rms = libm::sqrtf(sum2 / nf);
        // Position: mean point error shrinks as 1/√n; the residual scatter bounds it from below.
        let point_sigma = libm::sqrtf(sigma2 / nf).max(residual_rms);
        let sigma_position = point_sigma / libm::sqrtf(nf);
        // Heading: lateral error over the LEDs' spread about their centroid.
        let mut centroid = Vector3::zeros();
        let mut leds_used = 0u8;
        for (led, slot) in assignment.iter().enumerate() {
            if let (Some(_), Some(p)) = (slot, layout.leds.get(led)) {
                centroid += p.coords;
                leds_used |= 1u8.checked_shl(led as u32).unwrap_or(0);
            }
        }
        centroid /= nf;
        let mut spread2 = 0.0;
        for (led, slot) in assignment.iter().enumerate() {
            if let (Some(_), Some(p)) = (slot, layout.leds.get(led)) {
                let d = p.coords - centroid;
                spread2 += d.x * d.x + d.y * d.y;
            }
        }
        let sigma_heading = point_sigma / libm::sqrtf(spread2.max(1e-6));
        // Stereo points are far more precise across the line of sight than along it: weight
        // the fit by each point's inverse covariance.
        let (rotation, translation, covariance) =
            weighted_refine(layout, candidates, &assignment, rotation, translation);
        let (sigma_position, sigma_heading) = match covariance {
            Some(c) => (
                libm::sqrtf(c.m44.max(c.m55).max(0.0)).max(residual_rms / libm::sqrtf(nf)),
                libm::sqrtf(c.m33.max(0.0)),
            ),
            None => (sigma_position, sigma_heading),
        };
        let m = rotation.matrix();
        let heading = libm::atan2f(m[(1, 0)], m[(0, 0)]);
        let pitch = -libm::asinf(m[(2, 0)].clamp(-1.0, 1.0));
        let roll = libm::atan2f(m[(2, 1)], m[(2, 2)]);
        let fix = RoverFix {
            position: Point3::from(translation),
            heading,
            pitch,
            roll,
            sigma_position_m: sigma_position,
            sigma_heading_rad: sigma_heading,
            residual_rms_m: residual_rms,
            leds_used,
        };
        return if fix.is_finite() {
            Ok(fix)
        } else {
            Err(FixError::NotFinite)
        };
    }
    Err(FixError::Degenerate)
}

/// Gauss–Newton iterations of the weighted fit.
const WEIGHTED_ITERATIONS: usize = 6;

/// Refines a rigid fit by minimising Σ rᵢᵀ Wᵢ rᵢ with Wᵢ the inverse covariance of candidate i
/// (σ_depth along its line of sight, σ_lateral across); returns the pose and the 6 × 6
/// covariance of (rotation about x, y, z of S; translation), if the problem is well posed.
fn weighted_refine(
    layout: &LedLayout,
    candidates: &[Candidate],
    assignment: &Assignment,
    mut rotation: Rotation3<f32>,
    mut translation: Vector3<f32>,
) -> (Rotation3<f32>, Vector3<f32>, Option<Matrix6<f32>>) {
    let mut covariance = None;
    for _ in 0..WEIGHTED_ITERATIONS {
        let mut h = Matrix6::<f32>::zeros();
        let mut g = Vector6::<f32>::zeros();
        for (led, slot) in assignment.iter().enumerate() {
            let (Some(k), Some(p)) = (slot, layout.leds.get(led)) else {
                continue;
            };
            let Some(c) = candidates.get(usize::from(*k)) else {
                continue;
            };
            let lateral = c.sigma_lateral_m.max(1e-5);
            let depth = c.sigma_m.max(lateral);
            let d = c.line_of_sight;
            let w = Matrix3::identity() / (lateral * lateral)
                + d * d.transpose() * (1.0 / (depth * depth) - 1.0 / (lateral * lateral));
            let q = rotation * p.coords;
            let r = q + translation - c.site.coords;
            // d(residual)/d(ω) = −[q]×, d(residual)/d(τ) = I.
            let mut j = nalgebra::Matrix3x6::<f32>::zeros();
            j.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(-q.cross_matrix()));
            j.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&Matrix3::identity());
            let jt_w = j.transpose() * w;
            h += jt_w * j;
            g += jt_w * r;
        }
        let Some(chol) = h.cholesky() else {
            return (rotation, translation, None);
        };
        let step = chol.solve(&g);
        if !step.iter().all(|v| v.is_finite()) {
            return (rotation, translation, None);
        }
        let omega = Vector3::new(-step.x, -step.y, -step.z);
        rotation = Rotation3::new(omega) * rotation;
        translation -= Vector3::new(step.w, step.a, step.b);
        covariance = Some(chol.inverse());
    }
    (rotation, translation, covariance)
}

/// Residual statistics of a rigid fit over the assigned LEDs.
struct Residuals {
    /// Number of assigned LEDs.
    n: usize,
    /// Largest residual over its outlier limit (above 1: an outlier).
    max: f32,
    /// Sum of squared residuals, m².
    sum2: f32,
    /// Sum of the candidates' variances, m².
    sigma2: f32,
}

fn residuals(
    layout: &LedLayout,
    candidates: &[Candidate],
    params: &FitParams,
    assignment: &Assignment,
    rotation: &Rotation3<f32>,
    translation: &Vector3<f32>,
) -> Residuals {
    let mut out = Residuals {
        n: 0,
        max: 0.0,
        sum2: 0.0,
        sigma2: 0.0,
    };
    for (led, slot) in assignment.iter().enumerate() {
        let (Some(k), Some(p)) = (slot, layout.leds.get(led)) else {
            continue;
        };
        let Some(c) = candidates.get(usize::from(*k)) else {
            continue;
        };
        let r = (rotation * p.coords + translation - c.site.coords).norm();
        out.sum2 += r * r;
        out.sigma2 += c.sigma_m * c.sigma_m;
        out.n += 1;
        let limit = params
            .outlier_limit_m
            .max(params.outlier_k_sigma * c.sigma_m);
        out.max = out.max.max(r / limit.max(f32::MIN_POSITIVE));
    }
    out
}

/// Least-squares rotation and translation with `site = R · rover + t` (Kabsch, via SVD).
fn kabsch(
    layout: &LedLayout,
    candidates: &[Candidate],
    assignment: &Assignment,
) -> Result<(Rotation3<f32>, Vector3<f32>), FixError> {
    let mut n = 0.0f32;
    let mut mean_r = Vector3::zeros();
    let mut mean_s = Vector3::zeros();
    let pairs = || {
        assignment.iter().enumerate().filter_map(|(led, slot)| {
            let p = layout.leds.get(led)?;
            let c = candidates.get(usize::from((*slot)?))?;
            Some((p.coords, c.site.coords))
        })
    };
    for (r, s) in pairs() {
        mean_r += r;
        mean_s += s;
        n += 1.0;
    }
    if n < MIN_LEDS_FOR_FIX as f32 {
        return Err(FixError::TooFewLeds { matched: n as u8 });
    }
    mean_r /= n;
    mean_s /= n;
    let mut h = Matrix3::zeros();
    for (r, s) in pairs() {
        h += (r - mean_r) * (s - mean_s).transpose();
    }
    // Capped: nalgebra's plain `svd` iterates until convergence, which NaN never reaches.
    if !h.iter().all(|x| x.is_finite()) {
        return Err(FixError::NotFinite);
    }
    let Some(svd) = h.try_svd(true, true, f32::EPSILON, SVD_MAX_ITERATIONS) else {
        return Err(FixError::Degenerate);
    };
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(FixError::Degenerate);
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant();
    let correction =
        Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, if d < 0.0 { -1.0 } else { 1.0 }));
    let r = v * correction * u.transpose();
    if !r.iter().all(|x| x.is_finite()) {
        return Err(FixError::Degenerate);
    }
    let rotation = Rotation3::from_matrix_unchecked(r);
    let translation = mean_s - rotation * mean_r;
    Ok((rotation, translation))
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod symmetric_tests;
