use super::*;

/// A box 0.3 m high on flat ground, 5.0–5.5 m along x from an eye 1.2 m up at the origin.
fn box_scene() -> (GridGeometry, Vec<f32>, Vec<f32>) {
    let grid = GridGeometry {
        x_min: 0.0,
        y_min: -2.0,
        cell_m: 0.05,
        width: 200,
        height: 80,
    };
    let mut heights = vec![0.0f32; grid.len()];
    set_strip(&grid, &mut heights, |x| {
        (5.0..5.5).contains(&x).then_some(0.3)
    });
    (grid, heights, vec![0.005f32; 80 * 200])
}

/// Sets the height of the cells with |y| < 0.5 m (the box's strip) where `at(x)` gives one.
fn set_strip(grid: &GridGeometry, heights: &mut [f32], at: impl Fn(f64) -> Option<f32>) {
    for row in 0..grid.height {
        for col in 0..grid.width {
            let (x, y) = grid.cell_centre(col, row);
            if let Some(h) = at(x).filter(|_| y.abs() < 0.5) {
                heights[row * grid.width + col] = h;
            }
        }
    }
}

#[test]
fn cells_behind_a_box_get_a_large_sigma_and_cells_before_it_do_not() {
    let (grid, mut heights, sigma) = box_scene();
    let eye = Viewpoints::on_axis(1.2);
    // The shadow of the box's top edge (tangent at its far edge, 5.5 m) ends at
    // 5.5 · 1.2 / 0.9 = 7.33 m. The matcher's smoothing puts the first 0.3 m behind the box
    // on a ramp from its top down to the ground; the deeper shadow is unseen.
    set_strip(&grid, &mut heights, |x| {
        (5.5..7.33).contains(&x).then(|| {
            if x < 5.8 {
                (0.3 * (5.8 - x) / 0.3) as f32
            } else {
                f32::NAN
            }
        })
    });
    let (new, raised) = shadow_sigma(&heights, &sigma, &grid, &eye, &ShadowParams::default());
    let at = |x: f64, y: f64| {
        let (c, r) = grid.cell_of(x, y).unwrap();
        (heights[r * grid.width + c], new[r * grid.width + c])
    };
    // On the ramp behind the box (the true ground is at 0): the error is within 3σ.
    for x in [5.575, 5.625, 5.675, 5.725] {
        let (h, s) = at(x, 0.0);
        assert!(h > 0.05 && 3.0 * s >= h, "x {x}: height {h}, σ {s}");
    }
    // Before the box, beside it and beyond its shadow: the σ is untouched.
    for (x, y) in [(2.0, 0.0), (4.5, 0.0), (6.5, 1.5), (9.0, 0.0)] {
        assert_eq!(at(x, y).1, 0.005, "({x}, {y})");
    }
    assert!(raised >= 5 * 20, "{raised}");
}

#[test]
fn cells_at_the_edge_of_an_unseen_hole_in_a_shadow_reach_the_hole_s_possible_ground() {
    let (grid, mut heights, sigma) = box_scene();
    let eye = Viewpoints::on_axis(1.2);
    // The box's shadow (5.5–7.33 m) is unseen up to 7.0 m and filled at the ground level
    // beyond: a hidden hollow 1.5 m long whose bottom the data cannot bound. Out in the open
    // at 3.0–3.5 m, a hole with no shadow.
    set_strip(&grid, &mut heights, |x| {
        ((5.5..7.0).contains(&x) || (3.0..3.5).contains(&x)).then_some(f32::NAN)
    });
    // The hole bound alone (no crest slope).
    let params = ShadowParams {
        crest_slope: 0.0,
        ..ShadowParams::default()
    };
    let (new, _) = shadow_sigma(&heights, &sigma, &grid, &eye, &params);
    let at = |x: f64| {
        let (c, r) = grid.cell_of(x, 0.0).unwrap();
        new[r * grid.width + c]
    };
    // The hole is 1.5 m long: its ground may lie 0.5 · 1.5 / 2 = 0.375 m down.
    let bound = (params.hole_slope * 0.5 * 1.5 / params.sigmas_to_ground) as f32;
    for x in [7.025, 7.125, 7.225] {
        assert!((at(x) - bound).abs() < 0.02, "x {x}: σ {}", at(x));
    }
    for x in [2.925, 3.525, 7.625] {
        assert_eq!(at(x), 0.005, "x {x}");
    }
}

#[test]
fn a_cell_deep_in_a_box_s_shadow_gets_sigma_from_the_crest_slope() {
    let (grid, heights, sigma) = box_scene();
    let eye = Viewpoints::on_axis(1.2);
    // Filled at the ground (0) all through the shadow: at 6.5 m the sight passes through the
    // box, whose nearest point to the eye (5.0 m, 0.3 m high) is 1.5 m back. The ground
    // there may lie 1 × (1.5 − 0.3) m under the box's top, 0.9 m below 0, but no lower than
    // the relief floor, −0.5 m: σ = (0 − (−0.5)) / 2.
    let at = |new: &[f32]| {
        let (c, r) = grid.cell_of(6.525, 0.0).unwrap();
        new[r * grid.width + c]
    };
    let params = ShadowParams {
        crest_slope: 1.0,
        ..ShadowParams::default()
    };
    let (new, _) = shadow_sigma(&heights, &sigma, &grid, &eye, &params);
    let back = 6.525 - 5.0;
    let ground =
        (0.3 - params.crest_slope * (back - params.crest_free_m)).max(params.ground_floor_m);
    let expected = -ground / params.sigmas_to_ground;
    assert!(
        (f64::from(at(&new)) - expected).abs() < 0.01,
        "σ {}",
        at(&new)
    );
    // Without the crest slope the window's ground is the cell's own: σ unchanged.
    let flat = ShadowParams {
        crest_slope: 0.0,
        ..params
    };
    assert_eq!(
        at(&shadow_sigma(&heights, &sigma, &grid, &eye, &flat).0),
        0.005
    );
}

#[test]
fn flat_ground_far_out_with_a_far_band_sigma_keeps_it() {
    // 10–20 m from an eye 1.53 m up, σ 2 cm: the sight to each cell stays within 2σ of the
    // ground for up to 0.5 m before it, and that alone is no shadow.
    let grid = GridGeometry {
        x_min: 10.0,
        y_min: -1.0,
        cell_m: 0.05,
        width: 200,
        height: 40,
    };
    let heights = vec![0.0f32; grid.len()];
    let sigma = vec![0.02f32; grid.len()];
    let eye = Viewpoints::on_axis(1.53);
    let (new, raised) = shadow_sigma(&heights, &sigma, &grid, &eye, &ShadowParams::default());
    assert_eq!(raised, 0);
    assert_eq!(new, sigma);
}

#[test]
fn lowest_around_is_the_window_minimum_skipping_unseen_cells() {
    let grid = GridGeometry {
        x_min: 0.0,
        y_min: 0.0,
        cell_m: 0.05,
        width: 23,
        height: 17,
    };
    let heights: Vec<f32> = (0..grid.len())
        .map(|i| {
            if i % 7 == 3 {
                f32::NAN
            } else {
                ((i * 37 % 101) as f32 - 50.0) * 0.01
            }
        })
        .collect();
    for window in [0, 1, 3, 30] {
        let fast = lowest_around(&heights, &grid, window);
        for (i, got) in fast.iter().enumerate() {
            let (col, row) = (i % grid.width, i / grid.width);
            let mut low = f32::INFINITY;
            for r in row.saturating_sub(window)..=(row + window).min(grid.height - 1) {
                for c in col.saturating_sub(window)..=(col + window).min(grid.width - 1) {
                    let h = heights[r * grid.width + c];
                    if h.is_finite() {
                        low = low.min(h);
                    }
                }
            }
            assert_eq!(*got, low, "window {window}, cell ({col}, {row})");
        }
    }
}

#[test]
fn inputs_that_do_not_match_the_grid_leave_sigma_as_it_was() {
    let (grid, heights, sigma) = box_scene();
    let eye = Viewpoints::on_axis(1.2);
    let huge = ShadowParams {
        ground_window_m: 1e12,
        ..ShadowParams::default()
    };
    for (h, s) in [(&heights[..], &[][..]), (&heights[..10], &sigma[..10])] {
        assert_eq!(shadow_sigma(h, s, &grid, &eye, &huge), (s.to_vec(), 0));
    }
    let flat = GridGeometry {
        cell_m: 0.0,
        ..grid
    };
    assert_eq!(
        shadow_sigma(&heights, &sigma, &flat, &eye, &huge),
        (sigma.clone(), 0)
    );
    // A window wider than the grid is the whole grid.
    let (new, _) = shadow_sigma(&heights, &sigma, &grid, &eye, &huge);
    assert_eq!(new.len(), grid.len());
}

#[test]
fn flat_ground_gets_no_inflated_sigma() {
    let (grid, _, sigma) = box_scene();
    let heights = vec![0.0f32; grid.len()];
    let (new, raised) = shadow_sigma(
        &heights,
        &sigma,
        &grid,
        &Viewpoints::on_axis(1.2),
        &ShadowParams::default(),
    );
    assert_eq!(raised, 0);
    assert_eq!(new, sigma);
}
