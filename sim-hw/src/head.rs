//! The true stereo head on its pan-tilt unit (DESIGN section 3, paper sections 1.1 and 2).
//!
//! Two pinhole cameras with intrinsics [`CameraIntrinsics`], the right one at `left_from_right` in the
//! left camera's frame, on the chain
//!
//! ```text
//! site_from_left(pan, tilt) = R_pan(pan) · R_tilt(tilt) · site_from_left_at_zero
//! ```
//!
//! The model itself, its projection and its calibration file are `formats::head` (one f64 head
//! model for the simulator and the ground); this module builds the simulator's heads.
//!
//! [`true_head`] builds the *true*, landing-perturbed head: the nominal design (toe-in
//! vergence, rig ahead of and above the tilt axis) with the tilt-axis direction and offset, the
//! rig's mount and the right camera's relative pose each perturbed by the configured magnitude in
//! a seeded random direction. The site frame S is then fixed exactly as DESIGN section 3 defines
//! it from these true parameters: z along the pan axis, origin `head_height` below the point of
//! the pan axis closest to the tilt axis, x along the left optical axis at encoder zero made
//! horizontal. So the world is built in S and every product can be compared with it directly.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;

pub use formats::head::{CameraIntrinsics, HeadModel, Side, TiltAxis, pan_rotation};

use crate::scene::Scene;
use crate::{RngStream, rng_for};

/// The true (perturbed) head of a scene, deterministic for its seed.
pub fn true_head(scene: &Scene) -> HeadModel {
    build_head(scene, true)
}

/// The head as designed, without the landing perturbation (what the lander knows before
/// calibration).
pub fn nominal_head(scene: &Scene) -> HeadModel {
    build_head(scene, false)
}

fn build_head(scene: &Scene, perturbed: bool) -> HeadModel {
    let h = &scene.head;
    let p = &scene.perturbation;
    let mut rng = rng_for(scene.seed, RngStream::Head);
    let scale = if perturbed { 1.0 } else { 0.0 };
    // Provisional frame P: S before the azimuth of the left optical axis is removed.
    // Tilt axis: nominally +y through (tilt_axis_forward, 0, height).
    let y = Vector3::y_axis();
    let direction = random_rotation_perpendicular(&mut rng, &y, scale * p.tilt_axis_direction_deg)
        * y.into_inner();
    let direction = Unit::new_normalize(direction);
    let offset = h.tilt_axis_forward_m + scale * p.tilt_axis_offset_m * random_sign(&mut rng);
    // Foot of the common perpendicular: (0, 0, h) moved along −(z × d), i.e. forward for d = y.
    let normal = Unit::new_normalize(Vector3::z().cross(&direction));
    let tilt_point = Point3::new(0.0, 0.0, h.height_m) - offset * normal.into_inner();

    // Cameras at encoder zero in P: base orientation maps camera (x right, y down, z forward)
    // to (−y, −z, +x); each camera is toed in by half the vergence angle.
    let base = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    let toe_in = (0.5 * h.baseline_m / h.vergence_distance_m).atan();
    let rig_centre = tilt_point + Vector3::new(h.rig_forward_m, 0.0, h.rig_up_m);
    let camera_pose = |lateral: f64, yaw: f64| {
        Isometry3::from_parts(
            Translation3::from(rig_centre.coords + Vector3::new(0.0, lateral, 0.0)),
            UnitQuaternion::from_rotation_matrix(
                &(Rotation3::from_axis_angle(&Vector3::z_axis(), yaw) * base),
            ),
        )
    };
    let p_from_left_nominal = camera_pose(0.5 * h.baseline_m, -toe_in);
    let p_from_right_nominal = camera_pose(-0.5 * h.baseline_m, toe_in);

    // The rig on its mount: rotated about its centre and shifted.
    let mount_rotation = random_rotation(&mut rng, scale * p.mount_rotation_deg);
    let mount_shift = random_unit(&mut rng) * (scale * p.mount_translation_m);
    let p_from_p_mount = Isometry3::from_parts(
        Translation3::from(rig_centre.coords + mount_shift),
        mount_rotation,
    ) * Isometry3::from_parts(
        Translation3::from(-rig_centre.coords),
        UnitQuaternion::identity(),
    );
    let p_from_left = p_from_p_mount * p_from_left_nominal;
    let nominal_left_from_right = p_from_left_nominal.inverse() * p_from_right_nominal;

    // The right camera relative to the left: rotation and baseline direction perturbed, the
    // baseline length kept.
    let t = nominal_left_from_right.translation.vector;
    let t_unit = Unit::new_normalize(t);
    let t_new =
        random_rotation_perpendicular(&mut rng, &t_unit, scale * p.relative_translation_deg) * t;
    let r_new = random_rotation(&mut rng, scale * p.relative_rotation_deg)
        * nominal_left_from_right.rotation;
    let left_from_right = Isometry3::from_parts(Translation3::from(t_new), r_new);

    // S: remove the azimuth of the left optical axis.
    let axis = p_from_left.rotation * Vector3::z();
    let azimuth = axis.y.atan2(axis.x);
    let site_from_p = pan_rotation(-azimuth);
    HeadModel {
        camera: CameraIntrinsics::from_fov(
            scene.camera.width,
            scene.camera.height,
            scene.camera.fov_deg,
        ),
        left_from_right,
        site_from_left_at_zero: site_from_p * p_from_left,
        tilt_axis: TiltAxis {
            direction: Unit::new_normalize(site_from_p.rotation * direction.into_inner()),
            point: site_from_p * tilt_point,
        },
        head_height_m: h.height_m,
    }
}

fn random_unit(rng: &mut impl Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
            rng.sample::<f64, _>(StandardNormal),
        );
        let n = v.norm();
        if n > 1e-6 {
            return v / n;
        }
    }
}

fn random_sign(rng: &mut impl Rng) -> f64 {
    if rng.r#gen::<bool>() { 1.0 } else { -1.0 }
}

/// A rotation by exactly `deg` degrees about a random axis.
fn random_rotation(rng: &mut impl Rng, deg: f64) -> UnitQuaternion<f64> {
    let axis = Unit::new_normalize(random_unit(rng));
    UnitQuaternion::from_axis_angle(&axis, deg.to_radians())
}

/// A rotation by exactly `deg` degrees about a random axis perpendicular to `v` (so `v` tilts by
/// `deg`).
fn random_rotation_perpendicular(
    rng: &mut impl Rng,
    v: &Unit<Vector3<f64>>,
    deg: f64,
) -> UnitQuaternion<f64> {
    let w = random_unit(rng);
    let perp = w - v.into_inner() * v.dot(&w);
    let axis = if perp.norm() > 1e-6 {
        Unit::new_normalize(perp)
    } else {
        Unit::new_normalize(
            v.into_inner().cross(&Vector3::x()) + v.into_inner().cross(&Vector3::y()),
        )
    };
    UnitQuaternion::from_axis_angle(&axis, deg.to_radians())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_intrinsics_are_the_papers() {
        let k = CameraIntrinsics::from_fov(1024, 1024, 23.0);
        assert!((k.fx - 2516.6).abs() < 0.5, "{}", k.fx);
        assert_eq!(k.cx, 511.5);
    }

    #[test]
    fn site_frame_matches_its_definition() {
        let head = true_head(&Scene::default());
        // x of S is the left optical axis at zero, made horizontal.
        let axis = head.site_from_left_at_zero.rotation * Vector3::z();
        assert!(axis.y.abs() < 1e-12, "{axis:?}");
        assert!(axis.x > 0.0);
        // The tilt axis's closest point to the pan axis is at z = head height, on its normal.
        let d = head.tilt_axis.direction.into_inner();
        let p = head.tilt_axis.point.coords;
        let n = Vector3::z().cross(&d).normalize();
        let along_normal = p - Vector3::new(0.0, 0.0, head.head_height_m);
        assert!((along_normal - n * along_normal.dot(&n)).norm() < 1e-12);
        assert!((head.baseline_m() - 0.5).abs() < 1e-12);
        // Perturbed by the configured magnitude: tilt axis 0.5° from horizontal-ish nominal.
        let nominal = nominal_head(&Scene::default());
        let rel =
            (head.left_from_right.rotation.inverse() * nominal.left_from_right.rotation).angle();
        assert!(
            (rel.to_degrees() - 0.3).abs() < 1e-9,
            "{}",
            rel.to_degrees()
        );
    }

    #[test]
    fn positive_tilt_looks_down_and_positive_pan_looks_left() {
        let head = nominal_head(&Scene::default());
        let fwd = |pan: f64, tilt: f64| head.site_from_left(pan, tilt).rotation * Vector3::z();
        assert!(fwd(0.0, 0.3).z < -0.25);
        assert!(fwd(0.3, 0.0).y > 0.25);
    }

    #[test]
    fn projection_inverts_the_pixel_ray() {
        let head = true_head(&Scene::default());
        let pose = head.site_from_right(0.4, 0.5);
        let ray = pose.rotation * head.camera.ray_at_unit_depth(100.25, 700.75);
        let p = Point3::from(pose.translation.vector + ray * 3.0);
        let px = head.project(Side::Right, 0.4, 0.5, &p).unwrap();
        assert!((px.x - 100.25).abs() < 1e-9 && (px.y - 700.75).abs() < 1e-9);
    }
}
