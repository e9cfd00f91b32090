//! Planning pictures: the travel cost map, and the path drawn over a hillshade of the DEM with the
//! corridor tinted (north-up, +x to the right, one pixel per DEM cell).

use std::path::Path;

use image::{Rgb, RgbImage};

use super::PlannedPath;
use super::cost_map::TravelCostMap;
use formats::dem_raster::ElevationMap;

/// Hillshade of a DEM, 0..1 (NaN where unseen): light from azimuth 315° (north-west), 45° up.
pub fn hillshade(dem: &ElevationMap) -> Vec<f32> {
    let g = dem.grid();
    let (w, h) = (g.width, g.height);
    let z = dem.heights();
    let (az, alt) = (315f64.to_radians(), 45f64.to_radians());
    // Sun direction in S: azimuth clockwise from north (+y).
    let sun = [az.sin() * alt.cos(), az.cos() * alt.cos(), alt.sin()];
    (0..w * h)
        .map(|i| {
            let (c, r) = (i % w, i / w);
            let at = |c: usize, r: usize| f64::from(z[r * w + c]);
            let (cl, cr) = (c.saturating_sub(1), (c + 1).min(w - 1));
            let (ru, rd) = (r.saturating_sub(1), (r + 1).min(h - 1));
            let dzdx = (at(cr, r) - at(cl, r)) / ((cr - cl).max(1) as f64 * g.cell_m);
            // Rows grow towards −y.
            let dzdy = (at(c, ru) - at(c, rd)) / ((rd - ru).max(1) as f64 * g.cell_m);
            let n = [-dzdx, -dzdy, 1.0];
            let len = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
            let shade = (n[0] * sun[0] + n[1] * sun[1] + n[2] * sun[2]) / len;
            if shade.is_nan() {
                f32::NAN
            } else {
                shade.max(0.0) as f32
            }
        })
        .collect()
}

/// Colour of a soft cost relative to `top`: green (cheap) → yellow → red (dear).
fn ramp(t: f32) -> Rgb<u8> {
    let t = t.clamp(0.0, 1.0);
    if t < 0.5 {
        Rgb([(510.0 * t) as u8, 200, 40])
    } else {
        Rgb([255, (200.0 * (2.0 - 2.0 * t)) as u8, 40])
    }
}

/// The cost map as a picture: impassable cells dark red, unseen cells dark blue-grey.
pub fn cost_map_image(map: &TravelCostMap) -> RgbImage {
    let g = map.grid();
    let mut sorted: Vec<f32> = map.costs().to_vec();
    sorted.sort_by(f32::total_cmp);
    let top = sorted[(sorted.len() * 99) / 100].max(1e-6);
    RgbImage::from_fn(g.width as u32, g.height as u32, |c, r| {
        let i = r as usize * g.width + c as usize;
        let b = map.blocked()[i];
        if b & super::cost_map::BlockReasons::UNSEEN != 0 {
            Rgb([40, 45, 70])
        } else if b != 0 {
            Rgb([110, 0, 0])
        } else {
            ramp(map.costs()[i] / top)
        }
    })
}

/// The hillshade with the corridor tinted blue and the path drawn in red, start green, goal cyan.
pub fn path_image(dem: &ElevationMap, plan: Option<&PlannedPath>) -> RgbImage {
    let g = *dem.grid();
    let shade = hillshade(dem);
    let mut img = RgbImage::from_fn(g.width as u32, g.height as u32, |c, r| {
        let s = shade[r as usize * g.width + c as usize];
        if s.is_nan() {
            Rgb([20, 20, 50])
        } else {
            let v = (40.0 + 200.0 * s) as u8;
            Rgb([v, v, v])
        }
    });
    let Some(plan) = plan else {
        return img;
    };
    if let Some(corridor) = &plan.corridor {
        for (i, inside) in corridor.mask.iter().enumerate() {
            if *inside {
                let p = img.get_pixel_mut((i % g.width) as u32, (i / g.width) as u32);
                p.0[2] = p.0[2].saturating_add(60);
            }
        }
    }
    let px = |x: f64, y: f64| {
        let (c, r) = g.grid_coords(x, y);
        (c, r)
    };
    let mut plot = |c: f64, r: f64, colour: Rgb<u8>, radius: i64| {
        for dr in -radius..=radius {
            for dc in -radius..=radius {
                let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                if cc >= 0 && rr >= 0 && (cc as usize) < g.width && (rr as usize) < g.height {
                    img.put_pixel(cc as u32, rr as u32, colour);
                }
            }
        }
    };
    let thick = ((0.01 / g.cell_m).round() as i64).max(1);
    for pair in plan.poses.windows(2) {
        let (a, b) = (
            px(pair[0].pose.x, pair[0].pose.y),
            px(pair[1].pose.x, pair[1].pose.y),
        );
        let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let f = k as f64 / n as f64;
            plot(
                a.0 + f * (b.0 - a.0),
                a.1 + f * (b.1 - a.1),
                Rgb([230, 30, 30]),
                thick,
            );
        }
    }
    let mark = ((0.04 / g.cell_m).round() as i64).max(2);
    if let (Some(s), Some(e)) = (plan.poses.first(), plan.poses.last()) {
        let (sc, sr) = px(s.pose.x, s.pose.y);
        plot(sc, sr, Rgb([30, 220, 30]), mark);
        let (ec, er) = px(e.pose.x, e.pose.y);
        plot(ec, er, Rgb([30, 220, 220]), mark);
    }
    img
}

/// Writes an image as PNG.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), image::ImageError> {
    img.save_with_format(path, image::ImageFormat::Png)
}
