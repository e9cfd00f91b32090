//! Planar track geometry of the traverse: thinning a planned path to the waypoints the lander
//! drives between, cross-track deviation of an executed track from the planned one, and the
//! rover's own footprint taken out of the DEM it was surveyed standing on. Pure functions.

use formats::dem_raster::{ElevationMap, GridGeometry};
use planning::PlanarPose;

/// Distance from `p` to the segment `a`–`b` (to `a` when the segment is a point).
pub fn distance_to_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p.0 - (a.0 + t * dx)).hypot(p.1 - (a.1 + t * dy))
}

/// Distance from `p` to the polyline through `line` (infinite for an empty line).
pub fn distance_to_polyline(p: (f64, f64), line: &[(f64, f64)]) -> f64 {
    match line {
        [] => f64::INFINITY,
        [a] => (p.0 - a.0).hypot(p.1 - a.1),
        _ => line
            .windows(2)
            .map(|w| distance_to_segment(p, w[0], w[1]))
            .fold(f64::INFINITY, f64::min),
    }
}

/// The waypoints the lander drives between: the planned poses with every pose dropped whose
/// removal keeps the polyline within `tolerance_m` of it (Douglas–Peucker on x, y), the first and
/// last always kept with their headings. The lander turns towards each next waypoint and drives
/// straight, so only where the track bends matters; the heading of an interior waypoint is the
/// direction to the next one.
pub fn waypoints(poses: &[PlanarPose], tolerance_m: f64) -> Vec<PlanarPose> {
    if poses.len() <= 2 {
        return poses.to_vec();
    }
    let mut keep = vec![false; poses.len()];
    keep[0] = true;
    keep[poses.len() - 1] = true;
    // Explicit stack of index ranges: bounded by the number of poses.
    let mut stack = vec![(0usize, poses.len() - 1)];
    while let Some((first, last)) = stack.pop() {
        let (a, b) = (
            (poses[first].x, poses[first].y),
            (poses[last].x, poses[last].y),
        );
        let farthest = (first + 1..last)
            .map(|i| (i, distance_to_segment((poses[i].x, poses[i].y), a, b)))
            .max_by(|x, y| x.1.total_cmp(&y.1));
        if let Some((i, d)) = farthest
            && d > tolerance_m
        {
            keep[i] = true;
            stack.push((first, i));
            stack.push((i, last));
        }
    }
    let kept: Vec<PlanarPose> = poses
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(p, _)| *p)
        .collect();
    // Drop repeated positions (turns in place): the start keeps the rover's heading, a later
    // waypoint the heading of the last pose at its place.
    let mut out: Vec<PlanarPose> = Vec::with_capacity(kept.len());
    for p in kept {
        let is_start = out.len() == 1;
        match out.last_mut() {
            Some(q) if (p.x - q.x).hypot(p.y - q.y) < 1e-6 => {
                if !is_start {
                    *q = p;
                }
            }
            _ => out.push(p),
        }
    }
    let n = out.len();
    for i in 0..n.saturating_sub(1) {
        let (a, b) = (out[i], out[i + 1]);
        if i > 0 {
            out[i].heading = (b.y - a.y).atan2(b.x - a.x);
        }
    }
    out
}

/// Cross-track deviation of a track from a planned polyline.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Deviation {
    /// Largest distance of a track point from the planned polyline, metres.
    pub max_m: f64,
    /// Mean distance, metres.
    pub mean_m: f64,
    /// Track points measured.
    pub points: usize,
}

/// Cross-track deviation of `track` from the polyline `planned` (`None` for an empty track).
pub fn deviation(track: &[(f64, f64)], planned: &[(f64, f64)]) -> Option<Deviation> {
    if track.is_empty() || planned.is_empty() {
        return None;
    }
    let d: Vec<f64> = track
        .iter()
        .map(|p| distance_to_polyline(*p, planned))
        .collect();
    Some(Deviation {
        max_m: d.iter().copied().fold(0.0, f64::max),
        mean_m: d.iter().sum::<f64>() / d.len() as f64,
        points: d.len(),
    })
}

/// A seen cell near the rover with a σ over this × the ring's median is in the body's shadow
/// ([`mask_rover`]).
pub const ROVER_SHADOW_SIGMA_RATIO: f32 = 3.0;

/// What [`mask_rover`] changed.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RoverMask {
    /// Height of the plane put under the rover (at its centre), metres.
    pub ground_z_m: f64,
    /// Cells replaced: under the body, and around it those its body hid (unseen, or in its
    /// sight shadow).
    pub cells: usize,
}

/// Takes the rover, which stood in the survey, out of the DEM: cells within `body_m` of its
/// centre (the body seen as terrain) are replaced, and within `shadow_m` the cells its body hid
/// from the head (unseen, or seen with a σ over [`ROVER_SHADOW_SIGMA_RATIO`] × the ring's
/// median: the DEM's shadow pass found them behind the body) filled, by the plane fitted to the
/// DEM's seen ground in the ring `body_m`…`ring_m` around it (the ring's cells in the body's
/// shadow left out); their sigma becomes the ring's median (the ring's largest would be the
/// body's own shadow; kept where the ring has no finite σ). `None` when the ring has too few
/// cells.
pub fn mask_rover(
    dem: &mut ElevationMap,
    centre: (f64, f64),
    body_m: f64,
    shadow_m: f64,
    ring_m: f64,
) -> Option<RoverMask> {
    let g = *dem.grid();
    let reach = shadow_m.max(ring_m);
    let cells = cells_within(&g, centre, reach);
    let heights = dem.heights();
    let sigma_of = |i: usize| {
        dem.sigma()
            .and_then(|s| s.get(i))
            .copied()
            .filter(|s| s.is_finite())
    };
    let ring: Vec<_> = cells
        .iter()
        .filter(|&&(i, _, _, r)| r >= body_m && r <= ring_m && heights[i].is_finite())
        .collect();
    // The ring's median σ first, so that the plane is fitted to the ring's seen ground only and
    // not to the body's shadow in it (heights there are upper bounds).
    let mut ring_sigmas: Vec<f32> = ring.iter().filter_map(|c| sigma_of(c.0)).collect();
    ring_sigmas.sort_by(f32::total_cmp);
    let ring_sigma = ring_sigmas.get(ring_sigmas.len() / 2).copied();
    let shadowed = |i: usize| match (sigma_of(i), ring_sigma) {
        (Some(s), Some(m)) => s > ROVER_SHADOW_SIGMA_RATIO * m,
        _ => false,
    };
    // Least-squares plane z = a + b·dx + c·dy over the ring's unshadowed cells.
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Vector3::<f64>::zeros();
    let mut n = 0usize;
    for &&(i, x, y, _) in ring.iter().filter(|c| !shadowed(c.0)) {
        let v = nalgebra::Vector3::new(1.0, x - centre.0, y - centre.1);
        ata += v * v.transpose();
        atb += v * f64::from(heights[i]);
        n += 1;
    }
    if n < 20 {
        return None;
    }
    let coef = ata.lu().solve(&atb)?;
    let replace: Vec<(usize, f64, f64)> = cells
        .iter()
        .filter(|&&(i, _, _, r)| {
            r < body_m || (r <= shadow_m && (!heights[i].is_finite() || shadowed(i)))
        })
        .map(|&(i, x, y, _)| (i, x, y))
        .collect();
    for &(i, x, y) in &replace {
        let z = coef[0] + coef[1] * (x - centre.0) + coef[2] * (y - centre.1);
        dem.heights_mut()[i] = z as f32;
        if let (Some(s), Some(m)) = (dem.sigma_mut(), ring_sigma) {
            s[i] = m;
        }
    }
    let changed = replace.len();
    Some(RoverMask {
        ground_z_m: coef[0],
        cells: changed,
    })
}

/// (index, x, y, distance) of the cells whose centres lie within `radius` of `centre`.
fn cells_within(g: &GridGeometry, centre: (f64, f64), radius: f64) -> Vec<(usize, f64, f64, f64)> {
    let (c, r) = g.grid_coords(centre.0, centre.1);
    let span = (radius / g.cell_m).ceil() as i64 + 1;
    let mut out = Vec::new();
    for row in (r as i64 - span)..=(r as i64 + span) {
        for col in (c as i64 - span)..=(c as i64 + span) {
            if row < 0 || col < 0 {
                continue;
            }
            let (col, row) = (col as usize, row as usize);
            let Some(i) = g.index(col, row) else {
                continue;
            };
            let (x, y) = g.cell_centre(col, row);
            let d = (x - centre.0).hypot(y - centre.1);
            if d <= radius {
                out.push((i, x, y, d));
            }
        }
    }
    out
}

/// The part of `dem` (heights and sigma) inside x_min…x_max, y_min…y_max, on whole cells of
/// the same grid; `None` when the window misses the grid.
pub fn crop(dem: &ElevationMap, x: (f64, f64), y: (f64, f64)) -> Option<ElevationMap> {
    let g = *dem.grid();
    let col0 = ((x.0 - g.x_min) / g.cell_m).floor().max(0.0) as usize;
    let col1 = (((x.1 - g.x_min) / g.cell_m).ceil() as usize).min(g.width);
    let row0 = ((g.y_max() - y.1) / g.cell_m).floor().max(0.0) as usize;
    let row1 = (((g.y_max() - y.0) / g.cell_m).ceil() as usize).min(g.height);
    if col1 <= col0 || row1 <= row0 {
        return None;
    }
    let (w, h) = (col1 - col0, row1 - row0);
    let sub = GridGeometry::new(
        g.x_min + col0 as f64 * g.cell_m,
        g.y_max() - row1 as f64 * g.cell_m,
        g.cell_m,
        w,
        h,
    )
    .ok()?;
    let take = |src: &[f32]| -> Vec<f32> {
        (row0..row1)
            .flat_map(|row| {
                src[row * g.width + col0..row * g.width + col1]
                    .iter()
                    .copied()
            })
            .collect()
    };
    let map = ElevationMap::new(sub, take(dem.heights())).ok()?;
    match dem.sigma() {
        Some(s) => map.with_sigma(take(s)).ok(),
        None => Some(map),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, heading: f64) -> PlanarPose {
        PlanarPose { x, y, heading }
    }

    #[test]
    fn waypoints_keep_the_bends_and_drop_collinear_and_in_place_poses() {
        let poses = [
            pose(0.0, 0.0, 0.0),
            pose(0.0, 0.0, 0.3),
            pose(0.5, 0.0, 0.0),
            pose(1.0, 0.0, 0.0),
            pose(1.0, 0.0, 1.57),
            pose(1.0, 0.5, 1.57),
            pose(1.0, 1.0, 2.0),
        ];
        let w = waypoints(&poses, 0.01);
        let xy: Vec<(f64, f64)> = w.iter().map(|p| (p.x, p.y)).collect();
        assert_eq!(xy, vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]);
        assert_eq!(w[0].heading, 0.0, "the start keeps the rover's heading");
        assert!((w[1].heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(w[2].heading, 2.0, "goal keeps its heading");
        // Every dropped pose is within the tolerance of the waypoint polyline.
        for p in &poses {
            assert!(distance_to_polyline((p.x, p.y), &xy) <= 0.01);
        }
    }

    #[test]
    fn deviation_is_the_distance_to_the_nearest_planned_segment() {
        let planned = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)];
        let d = deviation(&[(1.0, 0.1), (2.3, 1.0), (1.0, -0.2)], &planned).unwrap();
        assert!((d.max_m - 0.3).abs() < 1e-12, "{d:?}");
        assert!((d.mean_m - 0.2).abs() < 1e-12, "{d:?}");
        assert!(deviation(&[], &planned).is_none());
    }

    #[test]
    fn rover_mask_puts_the_fitted_plane_under_the_body_and_in_its_shadow() {
        let g = GridGeometry::new(0.0, 0.0, 0.02, 100, 100).unwrap();
        let mut heights = Vec::new();
        for row in 0..100 {
            for col in 0..100 {
                let (x, y) = g.cell_centre(col, row);
                let ground = 0.1 + 0.05 * x - 0.02 * y;
                let r = (x - 1.0).hypot(y - 1.0);
                heights.push(if r < 0.2 {
                    (ground + 0.12) as f32
                } else if r < 0.3 && x > 1.0 {
                    f32::NAN
                } else {
                    ground as f32
                });
            }
        }
        let mut dem = ElevationMap::new(g, heights).unwrap();
        let mask = mask_rover(&mut dem, (1.0, 1.0), 0.25, 0.4, 0.6).unwrap();
        assert!(
            (mask.ground_z_m - (0.1 + 0.05 - 0.02)).abs() < 1e-4,
            "{mask:?}"
        );
        for (i, h) in dem.heights().iter().enumerate() {
            let (x, y) = g.cell_centre(i % 100, i / 100);
            if (x - 1.0).hypot(y - 1.0) < 0.4 {
                let ground = 0.1 + 0.05 * x - 0.02 * y;
                assert!((f64::from(*h) - ground).abs() < 1e-4, "({x}, {y}): {h}");
            }
        }
    }

    #[test]
    fn rover_mask_fills_the_body_s_sight_shadow_and_gives_the_ring_s_median_sigma() {
        // Flat ground at 0.1 m with σ 5 mm; behind the body (x > 1.0), out to 0.5 m, the DEM
        // holds the body's shadow: heights 0.05 m high with σ 0.1 m from the shadow pass.
        let g = GridGeometry::new(0.0, 0.0, 0.02, 100, 100).unwrap();
        let (mut heights, mut sigma) = (Vec::new(), Vec::new());
        for row in 0..100 {
            for col in 0..100 {
                let (x, y) = g.cell_centre(col, row);
                let r = (x - 1.0).hypot(y - 1.0);
                let behind = x > 1.0 && r < 0.5;
                heights.push(if behind { 0.15 } else { 0.1 });
                sigma.push(if behind { 0.1 } else { 0.005 });
            }
        }
        let mut dem = ElevationMap::new(g, heights)
            .unwrap()
            .with_sigma(sigma)
            .unwrap();
        mask_rover(&mut dem, (1.0, 1.0), 0.25, 0.45, 0.6).unwrap();
        let at = |x: f64, y: f64| {
            let (c, r) = g.cell_of(x, y).unwrap();
            let i = r * 100 + c;
            (dem.heights()[i], dem.sigma().unwrap()[i])
        };
        // In the shadow within 0.45 m: the ring's seen ground (its shadowed part left out of the
        // fit) and the ring's median σ, not the shadow's.
        for (x, y) in [(1.3, 1.0), (1.2, 1.2), (1.1, 0.95)] {
            let (h, s) = at(x, y);
            assert!(
                (h - 0.1).abs() < 1e-4 && s == 0.005,
                "({x}, {y}): {h} m, σ {s}"
            );
        }
        // Past 0.45 m the shadow stays: it is terrain the planner must treat with its σ.
        assert_eq!(at(1.47, 1.0), (0.15, 0.1));
    }

    #[test]
    fn crop_keeps_the_cells_of_the_window_on_the_same_grid() {
        let g = GridGeometry::new(-1.0, -1.0, 0.5, 4, 4).unwrap();
        let dem = ElevationMap::new(g, (0..16).map(|v| v as f32).collect()).unwrap();
        let c = crop(&dem, (-0.4, 0.4), (0.1, 0.9)).unwrap();
        assert_eq!((c.grid().width, c.grid().height), (2, 2));
        assert_eq!((c.grid().x_min, c.grid().y_min), (-0.5, 0.0));
        assert_eq!(c.heights(), &[1.0, 2.0, 5.0, 6.0]);
        assert!(crop(&dem, (5.0, 6.0), (0.0, 1.0)).is_none());
    }
}
