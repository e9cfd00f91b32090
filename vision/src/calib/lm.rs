//! A small dense Levenberg–Marquardt solver with a robust (Huber) loss, by iteratively
//! reweighted least squares.
//!
//! The calibration problems solved with it are tiny (5 parameters for the relative pose, 6 for a
//! camera pose) and need a robust loss, which the `levenberg-marquardt` crate does not offer;
//! the Jacobian is by central differences, which at this size costs nothing worth an analytic
//! derivation. The whole-chain refinement with thousands of points has its own sparse solver
//! (`bundle`).

use nalgebra::{DMatrix, DVector};

/// Settings of a solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmConfig {
    /// Iteration limit.
    pub max_iterations: usize,
    /// Residuals larger than this (in their own units) get Huber's linear weight.
    pub huber_scale: f64,
    /// Stop when the relative decrease of the cost falls below this.
    pub tolerance: f64,
    /// Step used for the central-difference Jacobian.
    pub jacobian_step: f64,
}

impl Default for LmConfig {
    fn default() -> Self {
        LmConfig {
            max_iterations: 50,
            huber_scale: 1.0,
            tolerance: 1e-10,
            jacobian_step: 1e-6,
        }
    }
}

/// Result of a solve.
#[derive(Clone, Debug, PartialEq)]
pub struct LmOutcome {
    /// Final parameters.
    pub params: DVector<f64>,
    /// Robust cost at the start.
    pub initial_cost: f64,
    /// Robust cost at the end.
    pub final_cost: f64,
    /// Iterations done.
    pub iterations: usize,
}

/// Huber weight of a residual for IRLS: 1 inside the scale, `scale / |r|` outside.
pub fn huber_weight(r: f64, scale: f64) -> f64 {
    let a = r.abs();
    if a <= scale { 1.0 } else { scale / a }
}

/// Huber loss of a residual (half of the square inside the scale).
pub fn huber_loss(r: f64, scale: f64) -> f64 {
    let a = r.abs();
    if a <= scale {
        0.5 * a * a
    } else {
        scale * (a - 0.5 * scale)
    }
}

fn robust_cost(r: &DVector<f64>, scale: f64) -> f64 {
    r.iter().map(|&x| huber_loss(x, scale)).sum()
}

/// Minimises `Σ huber(rᵢ(p))` from `start`. `residuals` must return a vector of the same length
/// for every parameter vector; parameters are perturbations in whatever local chart the caller
/// uses (the caller re-centres its chart after the solve if it likes).
pub fn minimise<F>(start: DVector<f64>, residuals: F, config: &LmConfig) -> LmOutcome
where
    F: Fn(&DVector<f64>) -> DVector<f64>,
{
    let n = start.len();
    let mut params = start;
    let mut r = residuals(&params);
    let initial_cost = robust_cost(&r, config.huber_scale);
    let mut cost = initial_cost;
    let mut lambda = 1e-3;
    let mut iterations = 0;
    for _ in 0..config.max_iterations {
        iterations += 1;
        let m = r.len();
        let mut jacobian = DMatrix::<f64>::zeros(m, n);
        for k in 0..n {
            let mut plus = params.clone();
            let mut minus = params.clone();
            plus[k] += config.jacobian_step;
            minus[k] -= config.jacobian_step;
            let column = (residuals(&plus) - residuals(&minus)) / (2.0 * config.jacobian_step);
            jacobian.set_column(k, &column);
        }
        let weights =
            DVector::from_iterator(m, r.iter().map(|&x| huber_weight(x, config.huber_scale)));
        let mut jtwj = DMatrix::<f64>::zeros(n, n);
        let mut jtwr = DVector::<f64>::zeros(n);
        for i in 0..m {
            let row = jacobian.row(i);
            let w = weights[i];
            jtwj += w * row.transpose() * row;
            jtwr += w * r[i] * row.transpose();
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtwj.clone();
            for k in 0..n {
                a[(k, k)] += lambda * (jtwj[(k, k)].max(1e-12));
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&(-&jtwr))) else {
                lambda *= 10.0;
                continue;
            };
            let candidate = &params + &step;
            let r_new = residuals(&candidate);
            let new_cost = robust_cost(&r_new, config.huber_scale);
            if new_cost < cost {
                let decrease = (cost - new_cost) / cost.max(1e-300);
                params = candidate;
                r = r_new;
                cost = new_cost;
                lambda = (lambda * 0.3).max(1e-12);
                improved = true;
                if decrease < config.tolerance {
                    return LmOutcome {
                        params,
                        initial_cost,
                        final_cost: cost,
                        iterations,
                    };
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    LmOutcome {
        params,
        initial_cost,
        final_cost: cost,
        iterations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_line_despite_gross_outliers() {
        // y = 2x + 1 sampled with a few gross outliers: Huber keeps the fit within 0.05.
        let xs: Vec<f64> = (0..40).map(f64::from).collect();
        let ys: Vec<f64> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| 2.0 * x + 1.0 + if i % 10 == 3 { 50.0 } else { 0.0 })
            .collect();
        let out = minimise(
            DVector::from_vec(vec![0.0, 0.0]),
            |p| {
                DVector::from_iterator(
                    xs.len(),
                    xs.iter().zip(&ys).map(|(x, y)| p[0] * x + p[1] - y),
                )
            },
            &LmConfig {
                huber_scale: 0.5,
                ..LmConfig::default()
            },
        );
        assert!((out.params[0] - 2.0).abs() < 0.05, "{}", out.params);
        assert!((out.params[1] - 1.0).abs() < 0.5, "{}", out.params);
    }
}
