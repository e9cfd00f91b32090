//! Epipolar geometry of the stereo head from pooled correspondences (paper, section 2.1): the
//! fundamental matrix by RANSAC on the normalised eight-point algorithm, E = Kᵀ F K, its
//! decomposition into R and t, and the Levenberg–Marquardt refinement of (R, t) on
//! point-to-epipolar-line distances, with the baseline fixed to its known length.
//!
//! Convention: a correspondence is (left pixel, right pixel) and `m_leftᵀ F m_right = 0`, so
//! `E = [t]× R` with (R, t) = `left_from_right` (DESIGN section 3).

use nalgebra::{
    DVector, Isometry3, Matrix3, Point2, SMatrix, Translation3, Unit, UnitQuaternion, Vector3,
};
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use super::lm::{LmConfig, minimise};
use formats::head::CameraIntrinsics;

/// A left-right correspondence in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// Pixel in the left image.
    pub left: Point2<f64>,
    /// Pixel in the right image.
    pub right: Point2<f64>,
}

/// Settings of the robust estimates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacConfig {
    /// Inlier threshold on the point-to-epipolar-line (Sampson) distance, pixels.
    pub threshold_px: f64,
    /// Probability of drawing at least one all-inlier sample.
    pub confidence: f64,
    /// Sample limit.
    pub max_iterations: usize,
    /// Seed of the sampler, for reproducible runs.
    pub seed: u64,
}

impl Default for RansacConfig {
    fn default() -> Self {
        RansacConfig {
            threshold_px: 1.0,
            confidence: 0.9999,
            max_iterations: 5000,
            seed: 5,
        }
    }
}

/// A robust model with its inliers.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustFit<M> {
    /// The model.
    pub model: M,
    /// Indices of the correspondences within the threshold.
    pub inliers: Vec<usize>,
    /// Samples drawn.
    pub iterations: usize,
}

/// Sampson distance (first-order point-to-epipolar-line distance, pixels) of a correspondence.
pub fn sampson_distance(f: &Matrix3<f64>, c: &Correspondence) -> f64 {
    let l = c.left.to_homogeneous();
    let r = c.right.to_homogeneous();
    let fr = f * r;
    let ftl = f.transpose() * l;
    let e = l.dot(&fr);
    let denom = fr.x * fr.x + fr.y * fr.y + ftl.x * ftl.x + ftl.y * ftl.y;
    if denom <= 0.0 {
        f64::INFINITY
    } else {
        e.abs() / denom.sqrt()
    }
}

/// Distances of the left point to its epipolar line and of the right point to its, pixels.
pub fn epipolar_distances(f: &Matrix3<f64>, c: &Correspondence) -> (f64, f64) {
    let l = c.left.to_homogeneous();
    let r = c.right.to_homogeneous();
    let line_in_left = f * r;
    let line_in_right = f.transpose() * l;
    let e = l.dot(&line_in_left);
    let dl = e / line_in_left.xy().norm().max(1e-300);
    let dr = e / line_in_right.xy().norm().max(1e-300);
    (dl, dr)
}

/// Hartley normalisation: a similarity moving the centroid to 0 and the mean distance to √2.
fn normaliser(points: impl Iterator<Item = Point2<f64>> + Clone) -> Matrix3<f64> {
    let n = points.clone().count().max(1) as f64;
    let centroid = points
        .clone()
        .fold(Vector3::zeros(), |a, p| a + p.to_homogeneous())
        / n;
    let mean_dist = points
        .map(|p| ((p.x - centroid.x).powi(2) + (p.y - centroid.y).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    let s = std::f64::consts::SQRT_2 / mean_dist.max(1e-12);
    Matrix3::new(
        s,
        0.0,
        -s * centroid.x,
        0.0,
        s,
        -s * centroid.y,
        0.0,
        0.0,
        1.0,
    )
}

/// The normalised eight-point estimate of F from eight or more correspondences, rank 2 enforced.
pub fn eight_point(correspondences: &[Correspondence]) -> Option<Matrix3<f64>> {
    if correspondences.len() < 8 {
        return None;
    }
    let tl = normaliser(correspondences.iter().map(|c| c.left));
    let tr = normaliser(correspondences.iter().map(|c| c.right));
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for c in correspondences {
        let l = tl * c.left.to_homogeneous();
        let r = tr * c.right.to_homogeneous();
        // lᵀ F r = Σ l_i F_ij r_j, F row-major.
        let row = SMatrix::<f64, 9, 1>::from_fn(|k, _| l[k / 3] * r[k % 3]);
        ata += row * row.transpose();
    }
    let f_normalised = smallest_eigenvector_as_matrix(&ata)?;
    let svd = f_normalised.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut s = svd.singular_values;
    s[2] = 0.0;
    let f_rank2 = u * Matrix3::from_diagonal(&s) * v_t;
    let f = tl.transpose() * f_rank2 * tr;
    let norm = f.norm();
    (norm > 0.0 && f.iter().all(|x| x.is_finite())).then(|| f / norm)
}

/// The eigenvector of the smallest eigenvalue of a symmetric 9 × 9 matrix, as a row-major 3 × 3.
pub fn smallest_eigenvector_as_matrix(ata: &SMatrix<f64, 9, 9>) -> Option<Matrix3<f64>> {
    let eig = ata.symmetric_eigen();
    let (k, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let v = eig.eigenvectors.column(k);
    Some(Matrix3::from_fn(|i, j| v[3 * i + j]))
}

/// Number of RANSAC samples needed for the confidence at this inlier ratio.
pub fn required_iterations(
    inlier_ratio: f64,
    sample_size: i32,
    confidence: f64,
    limit: usize,
) -> usize {
    let good = inlier_ratio.clamp(1e-6, 1.0).powi(sample_size);
    if good >= 1.0 - 1e-12 {
        return 1;
    }
    let n = (1.0 - confidence).ln() / (1.0 - good).ln();
    if n.is_finite() {
        (n.ceil() as usize).clamp(1, limit)
    } else {
        limit
    }
}

/// MSAC score (truncated squared distance) and inliers of a fundamental matrix.
pub fn score_fundamental(
    f: &Matrix3<f64>,
    correspondences: &[Correspondence],
    threshold: f64,
) -> (f64, Vec<usize>) {
    let t2 = threshold * threshold;
    let mut cost = 0.0;
    let mut inliers = Vec::new();
    for (i, c) in correspondences.iter().enumerate() {
        let d = sampson_distance(f, c);
        let d2 = d * d;
        if d2 < t2 {
            inliers.push(i);
            cost += d2;
        } else {
            cost += t2;
        }
    }
    (cost, inliers)
}

/// F by RANSAC over eight-point samples (MSAC scoring), then re-estimated from its inliers until
/// the inlier set stops changing.
pub fn ransac_fundamental(
    correspondences: &[Correspondence],
    config: &RansacConfig,
    rng: &mut ChaCha8Rng,
) -> Option<RobustFit<Matrix3<f64>>> {
    let n = correspondences.len();
    if n < 8 {
        return None;
    }
    let mut best: Option<(f64, Matrix3<f64>, Vec<usize>)> = None;
    let mut needed = config.max_iterations;
    let mut iterations = 0;
    let mut sample_buf = Vec::with_capacity(8);
    while iterations < needed {
        iterations += 1;
        sample_buf.clear();
        sample_buf.extend(sample(rng, n, 8).into_iter().map(|i| correspondences[i]));
        let Some(f) = eight_point(&sample_buf) else {
            continue;
        };
        let (cost, inliers) = score_fundamental(&f, correspondences, config.threshold_px);
        if best.as_ref().is_none_or(|b| cost < b.0) {
            needed = required_iterations(
                inliers.len() as f64 / n as f64,
                8,
                config.confidence,
                config.max_iterations,
            );
            best = Some((cost, f, inliers));
        }
    }
    let (_, mut f, mut inliers) = best?;
    for _ in 0..5 {
        let subset: Vec<Correspondence> = inliers.iter().map(|&i| correspondences[i]).collect();
        let Some(refit) = eight_point(&subset) else {
            break;
        };
        let (_, refit_inliers) = score_fundamental(&refit, correspondences, config.threshold_px);
        if refit_inliers.len() < inliers.len() {
            break;
        }
        let same = refit_inliers == inliers;
        f = refit;
        inliers = refit_inliers;
        if same {
            break;
        }
    }
    Some(RobustFit {
        model: f,
        inliers,
        iterations,
    })
}

/// The four (R, t) of an essential matrix (t unit).
pub fn decompose_essential(e: &Matrix3<f64>) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    let svd = e.svd(true, true);
    let (Some(mut u), Some(mut v_t)) = (svd.u, svd.v_t) else {
        return Vec::new();
    };
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v_t.determinant() < 0.0 {
        v_t = -v_t;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let t = u.column(2).into_owned();
    let r1 = u * w * v_t;
    let r2 = u * w.transpose() * v_t;
    vec![(r1, t), (r1, -t), (r2, t), (r2, -t)]
}

/// Depths of a correspondence in the left and right cameras for p_left = R p_right + t
/// (least-squares ray intersection on normalised coordinates).
pub fn depths(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    xl: &Vector3<f64>,
    xr: &Vector3<f64>,
) -> Option<(f64, f64)> {
    // λl xl − λr R xr = t.
    let a = xl;
    let b = -(r * xr);
    let (aa, ab, bb) = (a.dot(a), a.dot(&b), b.dot(&b));
    let (at, bt) = (a.dot(t), b.dot(t));
    let det = aa * bb - ab * ab;
    if det.abs() < 1e-15 {
        return None;
    }
    Some(((bb * at - ab * bt) / det, (aa * bt - ab * at) / det))
}

/// The relative pose (left_from_right, with the translation scaled to `baseline_m`) of an
/// essential matrix, choosing among the four decompositions the one that puts most
/// correspondences in front of both cameras.
pub fn pose_from_essential(
    e: &Matrix3<f64>,
    camera: &CameraIntrinsics,
    correspondences: &[Correspondence],
    baseline_m: f64,
) -> Option<Isometry3<f64>> {
    let k_inv = camera.k_inverse();
    let rays: Vec<(Vector3<f64>, Vector3<f64>)> = correspondences
        .iter()
        .map(|c| {
            (
                k_inv * c.left.to_homogeneous(),
                k_inv * c.right.to_homogeneous(),
            )
        })
        .collect();
    let (r, t) = decompose_essential(e).into_iter().max_by_key(|(r, t)| {
        rays.iter()
            .filter(|(xl, xr)| depths(r, t, xl, xr).is_some_and(|(a, b)| a > 0.0 && b > 0.0))
            .count()
    })?;
    let rotation = UnitQuaternion::from_matrix(&r);
    Some(Isometry3::from_parts(
        Translation3::from(t * baseline_m),
        rotation,
    ))
}

/// The fundamental matrix of a relative pose.
pub fn fundamental_of(left_from_right: &Isometry3<f64>, camera: &CameraIntrinsics) -> Matrix3<f64> {
    let k_inv = camera.k_inverse();
    let e = left_from_right.translation.vector.cross_matrix()
        * left_from_right.rotation.to_rotation_matrix().matrix();
    k_inv.transpose() * e * k_inv
}

/// An orthonormal pair spanning the plane perpendicular to a unit vector.
pub fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = n.cross(&helper).normalize();
    let e2 = n.cross(&e1);
    (e1, e2)
}

/// The relative pose after a 5-parameter perturbation: rotation vector (3, applied on the left)
/// and a tangent step of the translation direction (2); the length stays the same.
pub fn perturb_relative_pose(base: &Isometry3<f64>, p: &DVector<f64>) -> Isometry3<f64> {
    let length = base.translation.vector.norm();
    let dir = base.translation.vector / length.max(1e-300);
    let (e1, e2) = tangent_basis(&dir);
    let t = (dir + p[3] * e1 + p[4] * e2).normalize() * length;
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(p[0], p[1], p[2])) * base.rotation;
    Isometry3::from_parts(Translation3::from(t), rotation)
}

/// Levenberg–Marquardt on the point-to-epipolar-line distances (both images) of the given
/// correspondences, over the rotation and the direction of the baseline (paper, section 2.1.2),
/// with a Huber loss of scale `huber_px`.
pub fn refine_relative_pose(
    start: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    correspondences: &[Correspondence],
    huber_px: f64,
) -> Isometry3<f64> {
    let residuals = |p: &DVector<f64>| {
        let f = fundamental_of(&perturb_relative_pose(start, p), camera);
        let mut r = DVector::zeros(2 * correspondences.len());
        for (i, c) in correspondences.iter().enumerate() {
            let (dl, dr) = epipolar_distances(&f, c);
            r[2 * i] = dl;
            r[2 * i + 1] = dr;
        }
        r
    };
    let config = LmConfig {
        huber_scale: huber_px,
        max_iterations: 30,
        ..LmConfig::default()
    };
    let outcome = minimise(DVector::zeros(5), residuals, &config);
    perturb_relative_pose(start, &outcome.params)
}

/// Angle between the rotation axes of two rotations (radians, 0…π/2 treating opposite axes as
/// the same line is *not* done: opposite axes give π) and the difference of their angles.
pub fn rotation_axis_angle_errors(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> (f64, f64) {
    let axis = |q: &UnitQuaternion<f64>| q.axis().unwrap_or(Unit::new_unchecked(Vector3::z()));
    let cos = axis(a).dot(&axis(b)).clamp(-1.0, 1.0);
    (cos.acos(), (a.angle() - b.angle()).abs())
}

/// The seeded sampler every robust estimate uses, so runs are reproducible.
pub fn fresh_rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    ChaCha8Rng::seed_from_u64(seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    pub(crate) fn synthetic_pose() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.498, 0.01, -0.03),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.003, -0.1745, 0.002)),
        )
    }

    fn camera() -> CameraIntrinsics {
        CameraIntrinsics {
            width: 1024,
            height: 1024,
            fx: 2517.0,
            fy: 2517.0,
            cx: 511.5,
            cy: 511.5,
        }
    }

    /// Correspondences of random points 3 to 15 m away seen by both cameras, with pixel noise and
    /// a share of outliers.
    fn correspondences(noise: f64, outliers: f64, n: usize) -> Vec<Correspondence> {
        use rand_distr::{Distribution, Normal};
        let mut rng = fresh_rng(7);
        let pose = synthetic_pose();
        let cam = camera();
        let gauss = Normal::new(0.0, noise.max(1e-12)).unwrap();
        let mut out = Vec::new();
        while out.len() < n {
            let p_left = nalgebra::Point3::new(
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
                rng.gen_range(6.0..15.0),
            );
            let p_right = pose.inverse_transform_point(&p_left);
            let (Some(l), Some(mut r)) = (cam.project(&p_left), cam.project(&p_right)) else {
                continue;
            };
            if !cam.contains(&l) || !cam.contains(&r) {
                continue;
            }
            if rng.r#gen::<f64>() < outliers {
                r = Point2::new(rng.gen_range(0.0..1024.0), rng.gen_range(0.0..1024.0));
            }
            let l = Point2::new(l.x + gauss.sample(&mut rng), l.y + gauss.sample(&mut rng));
            let r = Point2::new(r.x + gauss.sample(&mut rng), r.y + gauss.sample(&mut rng));
            out.push(Correspondence { left: l, right: r });
        }
        out
    }

    #[test]
    fn eight_point_is_exact_without_noise() {
        let c = correspondences(0.0, 0.0, 50);
        let f = eight_point(&c).unwrap();
        let worst = c
            .iter()
            .map(|c| sampson_distance(&f, c))
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "worst Sampson distance {worst}");
    }

    #[test]
    fn paper_route_recovers_rotation_within_five_hundredths_of_a_degree() {
        let c = correspondences(0.3, 0.3, 1500);
        let mut rng = fresh_rng(1);
        let fit = ransac_fundamental(&c, &RansacConfig::default(), &mut rng).unwrap();
        assert!(fit.inliers.len() > 900, "{} inliers", fit.inliers.len());
        let e = camera().k_matrix().transpose() * fit.model * camera().k_matrix();
        let inliers: Vec<_> = fit.inliers.iter().map(|&i| c[i]).collect();
        let pose = pose_from_essential(&e, &camera(), &inliers, 0.5).unwrap();
        let refined = refine_relative_pose(&pose, &camera(), &inliers, 1.0);
        let truth = synthetic_pose();
        let (axis, angle) = rotation_axis_angle_errors(&refined.rotation, &truth.rotation);
        assert!(
            angle.to_degrees() < 0.05,
            "angle error {}°",
            angle.to_degrees()
        );
        assert!(axis.to_degrees() < 0.5, "axis error {}°", axis.to_degrees());
        let t_err =
            (refined.translation.vector.normalize() - truth.translation.vector.normalize()).norm();
        assert!(t_err < 0.01, "baseline direction off by {t_err}");
        assert!((refined.translation.vector.norm() - 0.5).abs() < 1e-12);
    }
}
