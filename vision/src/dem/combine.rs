//! Per-cell combination of the height candidates of all pairs: the best-seeing pair wins, pairs
//! that agree with it within 3σ are merged by inverse-variance weighting.

use rayon::prelude::*;

/// How many combined sigmas apart a candidate may be from the best one and still be merged.
pub const AGREEMENT_SIGMAS: f32 = 3.0;

/// One pair's height for one DEM cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Sample index of the cell (row-major, north-up).
    pub index: u32,
    /// Height, metres in S.
    pub z: f32,
    /// One-sigma uncertainty, metres (positive).
    pub sigma: f32,
}

/// Combines candidates into (heights, sigmas) of `cells` samples, NaN where no candidate falls.
/// Candidates with an index beyond `cells` or a non-positive sigma are ignored.
pub fn combine_candidates(mut candidates: Vec<Candidate>, cells: usize) -> (Vec<f32>, Vec<f32>) {
    candidates.retain(|c| (c.index as usize) < cells && c.sigma > 0.0 && c.z.is_finite());
    candidates.par_sort_unstable_by_key(|c| c.index);
    let mut heights = vec![f32::NAN; cells];
    let mut sigma = vec![f32::NAN; cells];
    for run in candidates.chunk_by(|a, b| a.index == b.index) {
        let Some(best) = run.iter().min_by(|a, b| a.sigma.total_cmp(&b.sigma)) else {
            continue;
        };
        let (mut sw, mut swz) = (0.0f64, 0.0f64);
        for c in run {
            let limit = AGREEMENT_SIGMAS * (c.sigma * c.sigma + best.sigma * best.sigma).sqrt();
            if (c.z - best.z).abs() <= limit {
                let w = 1.0 / f64::from(c.sigma * c.sigma);
                sw += w;
                swz += w * f64::from(c.z);
            }
        }
        let i = best.index as usize;
        heights[i] = (swz / sw) as f32;
        sigma[i] = (1.0 / sw.sqrt()) as f32;
    }
    (heights, sigma)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreeing_candidates_merge_and_outliers_are_dropped() {
        let c = |index, z, sigma| Candidate { index, z, sigma };
        let (h, s) = combine_candidates(
            vec![
                c(1, 1.0, 0.01),
                c(1, 1.01, 0.01),
                c(1, 2.0, 0.02),
                c(0, 0.5, 0.1),
            ],
            3,
        );
        assert!((h[1] - 1.005).abs() < 1e-5, "{h:?}");
        assert!((s[1] - 0.01 / 2f32.sqrt()).abs() < 1e-5);
        assert!((h[0] - 0.5).abs() < 1e-6);
        assert!(h[2].is_nan() && s[2].is_nan());
    }
}
