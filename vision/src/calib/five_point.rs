//! The direct essential-matrix route: the five-point minimal solver inside a locally optimised
//! RANSAC (LO-RANSAC), possible because K is known.
//!
//! The solver follows Stewénius, Engels and Nistér, "Recent developments on direct relative
//! orientation" (ISPRS J. 2006): E lies in the four-dimensional null space of the five epipolar
//! constraints, `E = x X + y Y + z Z + W`; the cubic constraints `det E = 0` and
//! `2 E Eᵀ E − tr(E Eᵀ) E = 0` are ten equations in the twenty monomials of degree ≤ 3 in
//! (x, y, z); Gauss–Jordan elimination expresses the ten cubic monomials in the ten others, which
//! gives the 10 × 10 action matrix of multiplication by x, whose real eigenvectors are the (up to
//! ten) solutions.
//!
//! LO-RANSAC (Chum, Matas and Kittler, 2003): whenever a sample gives a new best model, the model
//! is refined by Levenberg–Marquardt on its inliers before the score is compared, which brings the
//! number of samples close to the theoretical one and the final model close to the optimum.

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Vector3};
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;

use super::epipolar::{
    Correspondence, RansacConfig, RobustFit, fundamental_of, pose_from_essential,
    refine_relative_pose, required_iterations, score_fundamental,
};
use formats::head::CameraIntrinsics;

/// Polynomial of degree ≤ 3 in (x, y, z), dense over exponents.
#[derive(Clone, Copy, Default)]
struct Poly([[[f64; 4]; 4]; 4]);

impl Poly {
    fn linear(x: f64, y: f64, z: f64, one: f64) -> Poly {
        let mut p = Poly::default();
        p.0[1][0][0] = x;
        p.0[0][1][0] = y;
        p.0[0][0][1] = z;
        p.0[0][0][0] = one;
        p
    }

    fn mul(&self, other: &Poly) -> Poly {
        let mut out = Poly::default();
        for a in 0..4 {
            for b in 0..4 - a {
                for c in 0..4 - a - b {
                    let s = self.0[a][b][c];
                    if s == 0.0 {
                        continue;
                    }
                    for d in 0..4 - a - b - c {
                        for e in 0..4 - a - b - c - d {
                            for f in 0..4 - a - b - c - d - e {
                                out.0[a + d][b + e][c + f] += s * other.0[d][e][f];
                            }
                        }
                    }
                }
            }
        }
        out
    }

    fn add(&self, other: &Poly, scale: f64) -> Poly {
        let mut out = *self;
        for a in 0..4 {
            for b in 0..4 {
                for c in 0..4 {
                    out.0[a][b][c] += scale * other.0[a][b][c];
                }
            }
        }
        out
    }
}

/// The twenty monomials: ten cubic ones, then the basis of the quotient ring.
const MONOMIALS: [(usize, usize, usize); 20] = [
    (3, 0, 0),
    (2, 1, 0),
    (2, 0, 1),
    (1, 2, 0),
    (1, 1, 1),
    (1, 0, 2),
    (0, 3, 0),
    (0, 2, 1),
    (0, 1, 2),
    (0, 0, 3),
    // Basis: x², xy, xz, y², yz, z², x, y, z, 1.
    (2, 0, 0),
    (1, 1, 0),
    (1, 0, 1),
    (0, 2, 0),
    (0, 1, 1),
    (0, 0, 2),
    (1, 0, 0),
    (0, 1, 0),
    (0, 0, 1),
    (0, 0, 0),
];

fn monomial_index(e: (usize, usize, usize)) -> Option<usize> {
    MONOMIALS.iter().position(|&m| m == e)
}

/// Essential matrices consistent with five correspondences in normalised coordinates
/// (`xlᵀ E xr = 0`); up to ten.
#[allow(clippy::needless_range_loop)] // matrix indices read clearer than iterators here
pub fn five_point(left: &[Vector3<f64>; 5], right: &[Vector3<f64>; 5]) -> Vec<Matrix3<f64>> {
    // Null space of the 5 × 9 constraint matrix (padded to 9 × 9 for a full SVD).
    let mut q = SMatrix::<f64, 9, 9>::zeros();
    for k in 0..5 {
        for i in 0..3 {
            for j in 0..3 {
                q[(k, 3 * i + j)] = left[k][i] * right[k][j];
            }
        }
    }
    let svd = q.svd(false, true);
    let Some(v_t) = svd.v_t else {
        return Vec::new();
    };
    let mut order: Vec<usize> = (0..9).collect();
    order.sort_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]));
    let basis: Vec<SVector<f64, 9>> = order[..4].iter().map(|&r| v_t.row(r).transpose()).collect();

    let e_poly: Vec<Poly> = (0..9)
        .map(|k| Poly::linear(basis[0][k], basis[1][k], basis[2][k], basis[3][k]))
        .collect();
    let e = |i: usize, j: usize| &e_poly[3 * i + j];

    let mut equations: Vec<Poly> = Vec::with_capacity(10);
    // det E.
    let det = e(0, 0)
        .mul(&e(1, 1).mul(e(2, 2)).add(&e(1, 2).mul(e(2, 1)), -1.0))
        .add(
            &e(0, 1).mul(&e(1, 0).mul(e(2, 2)).add(&e(1, 2).mul(e(2, 0)), -1.0)),
            -1.0,
        )
        .add(
            &e(0, 2).mul(&e(1, 0).mul(e(2, 1)).add(&e(1, 1).mul(e(2, 0)), -1.0)),
            1.0,
        );
    equations.push(det);
    // 2 E Eᵀ E − tr(E Eᵀ) E.
    let mut eet = [[Poly::default(); 3]; 3];
    for (i, row) in eet.iter_mut().enumerate() {
        for (j, entry) in row.iter_mut().enumerate() {
            for k in 0..3 {
                *entry = entry.add(&e(i, k).mul(e(j, k)), 1.0);
            }
        }
    }
    let trace = eet[0][0].add(&eet[1][1], 1.0).add(&eet[2][2], 1.0);
    for i in 0..3 {
        for j in 0..3 {
            let mut p = Poly::default();
            for (k, eet_row) in eet[i].iter().enumerate() {
                p = p.add(&eet_row.mul(e(k, j)), 2.0);
            }
            equations.push(p.add(&trace.mul(e(i, j)), -1.0));
        }
    }

    let mut m = SMatrix::<f64, 10, 20>::zeros();
    for (r, eq) in equations.iter().enumerate() {
        for (c, &(a, b, d)) in MONOMIALS.iter().enumerate() {
            m[(r, c)] = eq.0[a][b][d];
        }
    }
    let a: SMatrix<f64, 10, 10> = m.fixed_view::<10, 10>(0, 0).into_owned();
    let b: SMatrix<f64, 10, 10> = m.fixed_view::<10, 10>(0, 10).into_owned();
    let Some(c) = a.lu().solve(&b) else {
        return Vec::new();
    };

    // Action matrix of multiplication by x on the basis vector.
    let mut action = SMatrix::<f64, 10, 10>::zeros();
    for r in 0..10 {
        let (ea, eb, ec) = MONOMIALS[10 + r];
        let Some(target) = monomial_index((ea + 1, eb, ec)) else {
            return Vec::new();
        };
        if target < 10 {
            for j in 0..10 {
                action[(r, j)] = -c[(target, j)];
            }
        } else {
            action[(r, target - 10)] = 1.0;
        }
    }

    let mut solutions = Vec::new();
    for lambda in action.complex_eigenvalues().iter() {
        if lambda.im.abs() > 1e-8 * (1.0 + lambda.re.abs()) {
            continue;
        }
        let shifted = action - SMatrix::<f64, 10, 10>::identity() * lambda.re;
        let svd = shifted.svd(false, true);
        let Some(v_t) = svd.v_t else { continue };
        let Some((k, _)) = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
        else {
            continue;
        };
        let v = v_t.row(k);
        if v[9].abs() < 1e-12 {
            continue;
        }
        let (x, y, z) = (v[6] / v[9], v[7] / v[9], v[8] / v[9]);
        let vec_e = basis[0] * x + basis[1] * y + basis[2] * z + basis[3];
        let e = Matrix3::from_fn(|i, j| vec_e[3 * i + j]);
        let norm = e.norm();
        if norm > 0.0 && e.iter().all(|v| v.is_finite()) {
            solutions.push(e / norm);
        }
    }
    solutions
}

/// Largest number of local optimisations one run may do (each is a small LM solve).
const MAX_LOCAL_OPTIMISATIONS: usize = 8;

/// The relative pose by LO-RANSAC over five-point samples (MSAC scoring in pixels), ending with
/// the same LM refinement on all inliers as the paper's route.
pub fn ransac_essential(
    correspondences: &[Correspondence],
    camera: &CameraIntrinsics,
    baseline_m: f64,
    config: &RansacConfig,
    rng: &mut ChaCha8Rng,
) -> Option<RobustFit<Isometry3<f64>>> {
    let n = correspondences.len();
    if n < 5 {
        return None;
    }
    let k_inv = camera.k_inverse();
    let k = camera.k_matrix();
    let normalised: Vec<(Vector3<f64>, Vector3<f64>)> = correspondences
        .iter()
        .map(|c| {
            (
                k_inv * c.left.to_homogeneous(),
                k_inv * c.right.to_homogeneous(),
            )
        })
        .collect();
    let mut best: Option<(f64, Isometry3<f64>, Vec<usize>)> = None;
    let mut needed = config.max_iterations;
    let mut iterations = 0;
    let mut local_optimisations = 0;
    while iterations < needed {
        iterations += 1;
        let picked = sample(rng, n, 5);
        let mut left = [Vector3::zeros(); 5];
        let mut right = [Vector3::zeros(); 5];
        for (slot, i) in picked.iter().enumerate() {
            left[slot] = normalised[i].0;
            right[slot] = normalised[i].1;
        }
        for e in five_point(&left, &right) {
            let f = k_inv.transpose() * e * k_inv;
            let (cost, inliers) = score_fundamental(&f, correspondences, config.threshold_px);
            if best.as_ref().is_some_and(|b| cost >= b.0) {
                continue;
            }
            let subset: Vec<Correspondence> = inliers.iter().map(|&i| correspondences[i]).collect();
            let Some(mut pose) =
                pose_from_essential(&(k.transpose() * f * k), camera, &subset, baseline_m)
            else {
                continue;
            };
            let (mut cost, mut inliers) = (cost, inliers);
            if local_optimisations < MAX_LOCAL_OPTIMISATIONS && subset.len() >= 5 {
                local_optimisations += 1;
                let refined = refine_relative_pose(&pose, camera, &subset, config.threshold_px);
                let (c2, i2) = score_fundamental(
                    &fundamental_of(&refined, camera),
                    correspondences,
                    config.threshold_px,
                );
                if c2 < cost {
                    pose = refined;
                    cost = c2;
                    inliers = i2;
                }
            }
            needed = required_iterations(
                inliers.len() as f64 / n as f64,
                5,
                config.confidence,
                config.max_iterations,
            );
            best = Some((cost, pose, inliers));
        }
    }
    let (_, pose, inliers) = best?;
    let subset: Vec<Correspondence> = inliers.iter().map(|&i| correspondences[i]).collect();
    let refined = refine_relative_pose(&pose, camera, &subset, config.threshold_px);
    let (_, inliers) = score_fundamental(
        &fundamental_of(&refined, camera),
        correspondences,
        config.threshold_px,
    );
    Some(RobustFit {
        model: refined,
        inliers,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    #[test]
    fn five_point_contains_the_true_essential_matrix() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.5, 0.02, -0.01),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.17, 0.03)),
        );
        let points = [
            Point3::new(0.3, -0.2, 5.0),
            Point3::new(-1.0, 0.4, 7.0),
            Point3::new(0.8, 0.9, 9.0),
            Point3::new(-0.5, -0.7, 4.0),
            Point3::new(1.2, 0.1, 12.0),
        ];
        let mut left = [Vector3::zeros(); 5];
        let mut right = [Vector3::zeros(); 5];
        for (i, p) in points.iter().enumerate() {
            left[i] = p.coords / p.z;
            let pr = pose.inverse_transform_point(p);
            right[i] = pr.coords / pr.z;
        }
        let truth =
            pose.translation.vector.cross_matrix() * pose.rotation.to_rotation_matrix().matrix();
        let truth = truth / truth.norm();
        let solutions = five_point(&left, &right);
        assert!(!solutions.is_empty());
        let best = solutions
            .iter()
            .map(|e| (e - truth).norm().min((e + truth).norm()))
            .fold(f64::INFINITY, f64::min);
        assert!(best < 1e-6, "closest solution off by {best}");
    }
}
