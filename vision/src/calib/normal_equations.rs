//! One track's share of the joint refinement's normal equations ([`super::bundle`]): the
//! finite-difference transforms of the chain and the encoder corrections at the current state,
//! and per track the point block, the parameter–point block and the parameter block on just the
//! parameters the track touches (the chain and the corrections of the views it is seen in), so
//! the Schur complement costs the track's own size, not the whole problem's.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Point3, SMatrix, Vector2, Vector3};
use rayon::prelude::*;

use super::chain::{CHAIN, Chain, LOCAL, Observation, PER_VIEW, STEP, project, side_index};
use super::lm::huber_weight;
use formats::head::CameraIntrinsics;

/// One track's share of the normal equations, on the parameters it touches.
pub(super) struct TrackBlock {
    /// Point block.
    pub(super) v: Matrix3<f64>,
    /// Point gradient.
    pub(super) gx: Vector3<f64>,
    /// Global indices of the parameters the track touches (the chain, then its views').
    pub(super) index: Vec<usize>,
    /// Parameter–point block, `index.len()` × 3.
    pub(super) w: DMatrix<f64>,
    /// Parameter block.
    pub(super) u: DMatrix<f64>,
    /// Parameter gradient.
    pub(super) gt: DVector<f64>,
}

/// Finite-difference transforms of the current state: per chain parameter and per view's
/// corrections, the views' transforms at +STEP and −STEP.
pub(super) struct Perturbed {
    chain: Vec<[Vec<[Isometry3<f64>; 2]>; 2]>,
    encoder: Vec<[[[Isometry3<f64>; 2]; 2]; PER_VIEW]>,
}

pub(super) fn perturbed_transforms(chain: &Chain, encoders: &[(f64, f64)]) -> Perturbed {
    let chain_columns = (0..CHAIN)
        .map(|k| {
            let mut p = [0.0; CHAIN];
            p[k] = STEP;
            let plus = chain.perturbed(&p).camera_from_l0(encoders);
            p[k] = -STEP;
            let minus = chain.perturbed(&p).camera_from_l0(encoders);
            [plus, minus]
        })
        .collect();
    let encoder = encoders
        .iter()
        .map(|&(pan, tilt)| {
            [
                [
                    chain.view_from_l0(pan + STEP, tilt),
                    chain.view_from_l0(pan - STEP, tilt),
                ],
                [
                    chain.view_from_l0(pan, tilt + STEP),
                    chain.view_from_l0(pan, tilt - STEP),
                ],
            ]
        })
        .collect();
    Perturbed {
        chain: chain_columns,
        encoder,
    }
}

/// A track's normal-equation block at the current state.
#[allow(clippy::too_many_arguments)]
pub(super) fn track_block(
    camera: &CameraIntrinsics,
    observations: &[Observation],
    obs: &[usize],
    point: &Point3<f64>,
    base: &[[Isometry3<f64>; 2]],
    perturbed: &Perturbed,
    refine_encoders: bool,
    huber: f64,
) -> TrackBlock {
    // The views this track touches, in order, and the global indices of its parameters.
    let mut views: Vec<usize> = obs.iter().map(|&i| observations[i].view).collect();
    views.sort_unstable();
    views.dedup();
    let mut index: Vec<usize> = (0..CHAIN).collect();
    if refine_encoders {
        for &v in &views {
            index.extend((0..PER_VIEW).map(|j| CHAIN + PER_VIEW * v + j));
        }
    }
    let k = index.len();
    let mut b = TrackBlock {
        v: Matrix3::zeros(),
        gx: Vector3::zeros(),
        index,
        w: DMatrix::zeros(k, 3),
        u: DMatrix::zeros(k, k),
        gt: DVector::zeros(k),
    };
    let difference = |t: &[Isometry3<f64>; 2], u: &[Isometry3<f64>; 2], o: &Observation| {
        let s = side_index(o.side);
        match (
            project(camera, &t[s], point, &o.pixel),
            project(camera, &u[s], point, &o.pixel),
        ) {
            (Some((rp, _)), Some((rm, _))) => (rp - rm) / (2.0 * STEP),
            _ => Vector2::zeros(),
        }
    };
    for &i in obs {
        let o = &observations[i];
        let s = side_index(o.side);
        let Some((r, jp)) = project(camera, &base[o.view][s], point, &o.pixel) else {
            continue;
        };
        let mut jt = SMatrix::<f64, 2, LOCAL>::zeros();
        for c in 0..CHAIN {
            let [plus, minus] = &perturbed.chain[c];
            jt.set_column(c, &difference(&plus[o.view], &minus[o.view], o));
        }
        // Where this view's corrections sit in the block.
        let mut local: Vec<usize> = (0..CHAIN).collect();
        if refine_encoders {
            let at = views.iter().position(|&v| v == o.view).unwrap_or(0);
            for j in 0..PER_VIEW {
                let [plus, minus] = &perturbed.encoder[o.view][j];
                jt.set_column(CHAIN + j, &difference(plus, minus, o));
                local.push(CHAIN + PER_VIEW * at + j);
            }
        }
        let weight = huber_weight(r.norm(), huber);
        b.v += weight * jp.transpose() * jp;
        b.gx += weight * jp.transpose() * r;
        let wt = weight * jt.transpose() * jp;
        let ut = weight * jt.transpose() * jt;
        let gt = weight * jt.transpose() * r;
        for (a, &la) in local.iter().enumerate() {
            for c in 0..3 {
                b.w[(la, c)] += wt[(a, c)];
            }
            b.gt[la] += gt[a];
            for (d, &ld) in local.iter().enumerate() {
                b.u[(la, ld)] += ut[(a, d)];
            }
        }
    }
    b
}

/// The parameter block and gradient of all tracks together, `n` parameters.
pub(super) fn assemble(blocks: &[TrackBlock], n: usize) -> (DMatrix<f64>, DVector<f64>) {
    let mut u = DMatrix::<f64>::zeros(n, n);
    let mut gt = DVector::<f64>::zeros(n);
    for b in blocks {
        for (a, &ga) in b.index.iter().enumerate() {
            gt[ga] += b.gt[a];
            for (d, &gd) in b.index.iter().enumerate() {
                u[(ga, gd)] += b.u[(a, d)];
            }
        }
    }
    (u, gt)
}

/// The points' share of the reduced camera system: `−Σ W V⁻¹ Wᵀ` and `Σ W V⁻¹ g_x` over the
/// tracks with an invertible (damped) point block `v_inv`.
pub(super) fn eliminate_points(
    blocks: &[TrackBlock],
    v_inv: &[Option<Matrix3<f64>>],
    n: usize,
) -> (DMatrix<f64>, DVector<f64>) {
    blocks
        .par_iter()
        .zip(v_inv)
        .fold(
            || (DMatrix::<f64>::zeros(n, n), DVector::<f64>::zeros(n)),
            |(mut s, mut rhs), (b, vi)| {
                if let Some(vi) = vi {
                    let wv = &b.w * vi;
                    let swap = &wv * b.w.transpose();
                    let g = &wv * b.gx;
                    for (a, &ga) in b.index.iter().enumerate() {
                        rhs[ga] += g[a];
                        for (d, &gd) in b.index.iter().enumerate() {
                            s[(ga, gd)] -= swap[(a, d)];
                        }
                    }
                }
                (s, rhs)
            },
        )
        .reduce(
            || (DMatrix::<f64>::zeros(n, n), DVector::<f64>::zeros(n)),
            |(s1, r1), (s2, r2)| (s1 + s2, r1 + r2),
        )
}
