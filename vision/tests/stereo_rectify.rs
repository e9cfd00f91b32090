//! Rectification and the ground-plane transform (paper, section 3.1) against exact geometry, and
//! end to end through dense stereo on a pair rendered from a textured ground plane.

use std::f64::consts::PI;

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

use formats::head::{CameraIntrinsics, HeadModel, TiltAxis};
use formats::image::GreyImage;
use vision::rectify::{GroundPlaneWarp, RectifiedPair, StereoRectification, disparity_ranges};
use vision::stereo::{StereoParams, match_pair};

/// The paper's head (DESIGN section 3): 23° field of view over `size` pixels, 0.5 m baseline,
/// toe-in so the optical axes cross 7.7 m ahead, cameras 1.5 m above the ground, with a small
/// landing tilt so nothing is exactly axis-aligned.
fn default_head(size: u32) -> HeadModel {
    let f = 0.5 * f64::from(size) / (11.5f64.to_radians()).tan();
    let c = 0.5 * (f64::from(size) - 1.0);
    let camera = CameraIntrinsics {
        width: size,
        height: size,
        fx: f,
        fy: f,
        cx: c,
        cy: c,
    };
    let toe_in = (0.25f64 / 7.7).atan();
    // Head frame = left camera orientation turned back by the toe-in; cameras at ±0.25 m on x.
    let head_from_left = Isometry3::from_parts(
        Translation3::new(-0.25, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), toe_in),
    );
    let head_from_right = Isometry3::from_parts(
        Translation3::new(0.25, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -toe_in),
    );
    let left_from_right = head_from_left.inverse() * head_from_right;
    // Head frame axes (x right, y down, z forward) in S (x forward, y left, z up), head centre on
    // the pan axis 1.5 m up, perturbed by a landing tilt of 1.5° about an oblique axis.
    let site_from_head_rotation = Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    let landing = UnitQuaternion::from_axis_angle(
        &Unit::new_normalize(Vector3::new(1.0, 2.0, 0.0)),
        1.5f64.to_radians(),
    );
    let site_from_head = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.5),
        landing * UnitQuaternion::from_rotation_matrix(&site_from_head_rotation),
    );
    HeadModel {
        camera,
        left_from_right,
        site_from_left_at_zero: site_from_head * head_from_left,
        tilt_axis: TiltAxis {
            direction: Unit::new_normalize(landing * Vector3::y()),
            point: Point3::new(0.0, 0.0, 1.5),
        },
        head_height_m: 1.5,
    }
}

#[test]
fn rectified_epipolar_lines_are_rows_and_disparity_gives_depth() {
    let head = default_head(1024);
    let rect = StereoRectification::new(&head.camera, &head.left_from_right).unwrap();
    let (pan, tilt) = (0.4, 20f64.to_radians());
    let site_from_left = head.site_from_left(pan, tilt);
    let mut checked = 0;
    for i in 0..400 {
        // Points spread over the view between 2 and 20 m.
        let t = i as f64;
        let depth = 2.0 + 18.0 * ((t * 0.618).fract());
        let x = (((t * 0.377).fract()) - 0.5) * 0.35 * depth;
        let y = (((t * 0.859).fract()) - 0.5) * 0.35 * depth;
        let p_left = Point3::new(x, y, depth);
        let p_site = site_from_left * p_left;
        let (Some(l), Some(r)) = (
            head.project_left(pan, tilt, &p_site),
            head.project_right(pan, tilt, &p_site),
        ) else {
            continue;
        };
        let lr = rect.left_rectified(&l).unwrap();
        let rr = rect.right_rectified(&r).unwrap();
        assert!(
            (lr.y - rr.y).abs() < 1e-6,
            "rows differ: {} vs {}",
            lr.y,
            rr.y
        );
        let p_rect = rect.rect_from_left * p_left;
        let d = lr.x - rr.x;
        assert!((d - rect.disparity_of(&p_rect)).abs() < 1e-6);
        let back = rect.triangulate(lr.x, lr.y, d).unwrap();
        assert!((back - p_rect).norm() < 1e-9 * depth.max(1.0) * 1e3);
        // And the maps back to the original images are inverses.
        let l_back = rect.left_original(&lr).unwrap();
        assert!((l_back - l).norm() < 1e-6);
        checked += 1;
    }
    assert!(checked > 300, "only {checked} points checked");
}

#[test]
fn ground_plane_warp_gives_plane_zero_disparity_and_inverts() {
    let head = default_head(1024);
    let rect = StereoRectification::new(&head.camera, &head.left_from_right).unwrap();
    let site_from_left = head.site_from_left(-1.0, 25f64.to_radians());
    let warp = GroundPlaneWarp::new(&rect, &site_from_left, 0.0).unwrap();
    let rect_from_site =
        |p: &Point3<f64>| rect.rect_from_left * site_from_left.inverse_transform_point(p);
    for (x, y) in [(3.0, -1.0), (4.0, 0.5), (2.5, 0.8)] {
        // A ground point in front of the rotated head: rotate (x, y) by the pan.
        let (s, c) = (-1.0f64).sin_cos();
        let p = Point3::new(c * x - s * y, s * x + c * y, 0.0);
        let pr = rect_from_site(&p);
        let uv = rect.left.project(&pr).unwrap();
        let d = rect.disparity_of(&pr);
        assert!((warp.plane_disparity(uv.x, uv.y) - d).abs() < 1e-6);
        assert!(warp.residual_disparity(uv.x, uv.y, d).abs() < 1e-6);
        // A point 0.3 m above: positive residual, and the residual maps back exactly.
        let q = rect_from_site(&Point3::new(p.x, p.y, 0.3));
        let uq = rect.left.project(&q).unwrap();
        let dq = rect.disparity_of(&q);
        let res = warp.residual_disparity(uq.x, uq.y, dq);
        assert!(res > 1.0, "raised point has residual {res}");
        assert!((warp.rectified_disparity(uq.x, uq.y, res) - dq).abs() < 1e-9);
    }
}

#[test]
fn default_survey_disparity_range_shrinks_with_ground_plane_transform() {
    // The paper: −100…500 px for terrain between about 1.9 m and 20 m from the cameras before the
    // transform. Three rings at 40°, 21° and 4° of tilt cover that band.
    let head = default_head(1024);
    let rect = StereoRectification::new(&head.camera, &head.left_from_right).unwrap();
    let mut before = (f64::MAX, f64::MIN);
    let mut after = [(f64::MAX, f64::MIN); 3];
    let reliefs = [(-0.1, 0.1), (-0.2, 0.3), (-0.3, 0.5)];
    for tilt in [40f64, 21.0, 4.0] {
        let site_from_left = head.site_from_left(0.0, tilt.to_radians());
        let flat = disparity_ranges(&rect, &site_from_left, (0.0, 0.0), (1.9, 20.0), 8)
            .unwrap()
            .unwrap();
        assert!(flat.transformed.0.abs() < 1e-6 && flat.transformed.1.abs() < 1e-6);
        before = (
            before.0.min(flat.rectified.0),
            before.1.max(flat.rectified.1),
        );
        print!(
            "tilt {tilt}°: rectified {:.0}…{:.0} px;",
            flat.rectified.0, flat.rectified.1
        );
        for (band, range) in reliefs.iter().zip(after.iter_mut()) {
            let rough = disparity_ranges(&rect, &site_from_left, *band, (1.9, 20.0), 8)
                .unwrap()
                .unwrap();
            print!(
                " relief {band:?} m → {:.0}…{:.0} px;",
                rough.transformed.0, rough.transformed.1
            );
            *range = (
                range.0.min(rough.transformed.0),
                range.1.max(rough.transformed.1),
            );
        }
        println!();
    }
    println!("survey: before {before:.0?} px, after per relief band {after:.0?} px");
    assert!(
        (-130.0..-70.0).contains(&before.0),
        "least disparity {}",
        before.0
    );
    assert!(
        (450.0..560.0).contains(&before.1),
        "largest disparity {}",
        before.1
    );
    // ±0.1 m of relief needs a small fraction of the original range.
    assert!(
        after[0].1 - after[0].0 < 0.2 * (before.1 - before.0),
        "{:?}",
        after[0]
    );
}

/// Smooth random texture on the ground, metres → [0, 1].
fn ground_texture(x: f64, y: f64) -> f64 {
    let hash = |i: i64, j: i64| {
        let h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        ((h ^ (h >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9) >> 40) as f64 / (1u64 << 24) as f64
    };
    let noise = |x: f64, y: f64| {
        let (i, j) = (x.floor(), y.floor());
        let (fx, fy) = (x - i, y - j);
        let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
        let (i, j) = (i as i64, j as i64);
        let top = hash(i, j) * (1.0 - sx) + hash(i + 1, j) * sx;
        let bottom = hash(i, j + 1) * (1.0 - sx) + hash(i + 1, j + 1) * sx;
        top * (1.0 - sy) + bottom * sy
    };
    0.55 * noise(x / 0.06, y / 0.06)
        + 0.3 * noise(x / 0.2, y / 0.2)
        + 0.15 * (0.5 + 0.5 * (x * 2.0 * PI).sin())
}

/// Renders the plane z = 0 as seen by one camera at `site_from_camera`.
fn render_plane(camera: &CameraIntrinsics, site_from_camera: &Isometry3<f64>) -> GreyImage {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let origin = site_from_camera.translation.vector;
    let mut pixels = vec![0u16; w * h];
    for v in 0..h {
        for u in 0..w {
            // 2 × 2 supersampling against aliasing.
            let mut sum = 0.0;
            for (du, dv) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                let ray = site_from_camera.rotation
                    * camera
                        .ray(&Point2::new(u as f64 + du, v as f64 + dv))
                        .into_inner();
                let s = -origin.z / ray.z;
                let hit = origin + s * ray;
                sum += if s > 0.0 {
                    ground_texture(hit.x, hit.y)
                } else {
                    0.0
                };
            }
            pixels[v * w + u] = (sum / 4.0 * 255.0).round() as u16;
        }
    }
    GreyImage::from_pixels(w, h, 8, pixels).unwrap()
}

#[test]
fn stereo_on_transformed_pair_recovers_flat_ground() {
    // A 192 × 192 version of the head looking down at 30°: the ground-plane transform must bring
    // the plane to disparity ≈ 0, and heights triangulated back into S must be ≈ 0.
    let head = default_head(192);
    let (pan, tilt) = (0.3, 30f64.to_radians());
    let left = render_plane(&head.camera, &head.site_from_left(pan, tilt));
    let right = render_plane(&head.camera, &head.site_from_right(pan, tilt));
    let pair = RectifiedPair::new(&head, pan, tilt, &left, &right, true).unwrap();
    let disp = match_pair(&pair.left, &pair.right, &StereoParams::new(-6, 6)).unwrap();
    let (w, h) = (disp.left.width(), disp.left.height());
    let mut residuals = Vec::new();
    let mut heights = Vec::new();
    for v in 10..h - 10 {
        for u in 10..w - 10 {
            let d = disp.left.at(u, v);
            if !d.is_finite() {
                continue;
            }
            residuals.push(f64::from(d).abs());
            let p = pair
                .point_in_site(u as f64, v as f64, f64::from(d))
                .unwrap();
            heights.push(p.z.abs());
        }
    }
    let n_inner = (w - 20) * (h - 20);
    let density = residuals.len() as f64 / n_inner as f64;
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let p90 = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() * 9 / 10]
    };
    let (mr, mh, h90) = (
        median(&mut residuals),
        median(&mut heights),
        p90(&mut heights),
    );
    println!(
        "density {density:.3}, median |residual| {mr:.3} px, median |z| {mh:.4} m, 90th pct {h90:.4} m"
    );
    assert!(density > 0.7, "density {density}");
    assert!(mr < 0.1, "median residual {mr}");
    assert!(mh < 0.005, "median height error {mh} m");
    assert!(h90 < 0.01, "90th percentile height error {h90} m");
}
