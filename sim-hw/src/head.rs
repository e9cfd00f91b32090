//! The true stereo head on its pan-tilt unit (DESIGN section 3, paper sections 1.1 and 2).
//!
//! Two pinhole cameras with intrinsics [`Intrinsics`], the right one at `left_from_right` in the
//! left camera's frame, on the chain
//!
//! ```text
//! site_from_left(pan, tilt) = R_pan(pan) · R_tilt(tilt) · site_from_left_at_zero
//! ```
//!
//! [`HeadModel::from_scene`] builds the *true*, landing-perturbed head: the nominal design (toe-in
//! vergence, rig ahead of and above the tilt axis) with the tilt-axis direction and offset, the
//! rig's mount and the right camera's relative pose each perturbed by the configured magnitude in
//! a seeded random direction. The site frame S is then fixed exactly as DESIGN section 3 defines
//! it from these true parameters: z along the pan axis, origin `head_height` below the point of
//! the pan axis closest to the tilt axis, x along the left optical axis at encoder zero made
//! horizontal. So the world is built in S and every product can be compared with it directly.

use nalgebra::{Isometry3, Point2, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::scene::Scene;
use crate::{RngStream, rng_for};

/// Pinhole intrinsics shared by both cameras, pixels; (0, 0) is the centre of the top-left pixel.
/// Field names are those of the `camera` object of the survey and calibration files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Square-pixel intrinsics with the principal point at the image centre and the given
    /// horizontal field of view in degrees (23° at 1024 px gives f ≈ 2517 px).
    pub fn from_fov(width: u32, height: u32, fov_deg: f64) -> Intrinsics {
        let fx = 0.5 * f64::from(width) / (0.5 * fov_deg.to_radians()).tan();
        Intrinsics {
            width,
            height,
            fx,
            fy: fx,
            cx: 0.5 * (f64::from(width) - 1.0),
            cy: 0.5 * (f64::from(height) - 1.0),
        }
    }

    /// Projects a point in the camera frame (x right, y down, z forward); `None` behind the camera.
    pub fn project(&self, p_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if p_camera.z <= 1e-12 {
            return None;
        }
        Some(Point2::new(
            self.fx * p_camera.x / p_camera.z + self.cx,
            self.fy * p_camera.y / p_camera.z + self.cy,
        ))
    }

    /// The viewing direction of pixel (u, v) in the camera frame, with z = 1 (not unit length).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }

    /// Whether (u, v) lies on the sensor (within half a pixel of the outer pixel centres).
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x <= f64::from(self.width) - 0.5
            && pixel.y <= f64::from(self.height) - 0.5
    }
}

/// The tilt axis at encoder zero: a line in S.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltAxis {
    /// Unit direction; positive tilt is right-handed about it (looks down for +y).
    pub direction: Unit<Vector3<f64>>,
    /// A point on the axis, metres in S: the foot of the common perpendicular with the pan axis.
    pub point: Point3<f64>,
}

impl TiltAxis {
    /// The rigid motion of a right-handed rotation by `angle` about this line.
    pub fn rotation(&self, angle: f64) -> Isometry3<f64> {
        let rotation = UnitQuaternion::from_axis_angle(&self.direction, angle);
        let translation = self.point.coords - rotation * self.point.coords;
        Isometry3::from_parts(Translation3::from(translation), rotation)
    }
}

/// Which camera of the pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left (reference) camera.
    Left,
    /// The right camera.
    Right,
}

/// The complete head: intrinsics and the (true) extrinsic chain.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadModel {
    /// Intrinsics of both cameras.
    pub camera: Intrinsics,
    /// Pose of the right camera in the left camera's frame; its translation is `baseline_m` long.
    pub left_from_right: Isometry3<f64>,
    /// Pose of the left camera in S at encoder zero.
    pub site_from_left_at_zero: Isometry3<f64>,
    /// The tilt axis at encoder zero, in S.
    pub tilt_axis: TiltAxis,
    /// Height of the head above the nominal ground, metres (defines the origin of S).
    pub head_height_m: f64,
}

/// The rotation R_pan(pan) about z of S (the pan axis).
pub fn pan_rotation(pan: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pan),
    )
}

impl HeadModel {
    /// The true (perturbed) head of a scene, deterministic for its seed.
    pub fn from_scene(scene: &Scene) -> HeadModel {
        Self::build(scene, true)
    }

    /// The head as designed, without the landing perturbation (what the lander knows before
    /// calibration).
    pub fn nominal(scene: &Scene) -> HeadModel {
        Self::build(scene, false)
    }

    fn build(scene: &Scene, perturbed: bool) -> HeadModel {
        let h = &scene.head;
        let p = &scene.perturbation;
        let mut rng = rng_for(scene.seed, RngStream::Head);
        let scale = if perturbed { 1.0 } else { 0.0 };
        // Provisional frame P: S before the azimuth of the left optical axis is removed.
        // Tilt axis: nominally +y through (tilt_axis_forward, 0, height).
        let y = Vector3::y_axis();
        let direction =
            random_rotation_perpendicular(&mut rng, &y, scale * p.tilt_axis_direction_deg)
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
            random_rotation_perpendicular(&mut rng, &t_unit, scale * p.relative_translation_deg)
                * t;
        let r_new = random_rotation(&mut rng, scale * p.relative_rotation_deg)
            * nominal_left_from_right.rotation;
        let left_from_right = Isometry3::from_parts(Translation3::from(t_new), r_new);

        // S: remove the azimuth of the left optical axis.
        let axis = p_from_left.rotation * Vector3::z();
        let azimuth = axis.y.atan2(axis.x);
        let site_from_p = pan_rotation(-azimuth);
        HeadModel {
            camera: Intrinsics::from_fov(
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

    /// Baseline: the distance between the camera centres, metres.
    pub fn baseline_m(&self) -> f64 {
        self.left_from_right.translation.vector.norm()
    }

    /// The rigid motion `R_pan(pan) · R_tilt(tilt)` of the unit at these angles, acting on S.
    pub fn site_from_head_motion(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        pan_rotation(pan) * self.tilt_axis.rotation(tilt)
    }

    /// Pose of the left camera in S at the given pan and tilt (radians, true angles).
    pub fn site_from_left(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        self.site_from_head_motion(pan, tilt) * self.site_from_left_at_zero
    }

    /// Pose of the right camera in S at the given pan and tilt.
    pub fn site_from_right(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        self.site_from_left(pan, tilt) * self.left_from_right
    }

    /// Pose of either camera in S.
    pub fn site_from_camera(&self, side: Side, pan: f64, tilt: f64) -> Isometry3<f64> {
        match side {
            Side::Left => self.site_from_left(pan, tilt),
            Side::Right => self.site_from_right(pan, tilt),
        }
    }

    /// Projects a point of S into one camera at (pan, tilt); `None` behind it. The pixel may lie
    /// off the sensor (check with [`Intrinsics::contains`]).
    pub fn project(
        &self,
        side: Side,
        pan: f64,
        tilt: f64,
        p_site: &Point3<f64>,
    ) -> Option<Point2<f64>> {
        let camera_from_site = self.site_from_camera(side, pan, tilt).inverse();
        self.camera.project(&(camera_from_site * p_site))
    }

    /// The model as the fields of a `robust-calibration/1` file (DESIGN section 8).
    pub fn calibration_json(&self) -> serde_json::Value {
        serde_json::json!({
            "format": "robust-calibration/1",
            "camera": self.camera,
            "baseline_m": self.baseline_m(),
            "head_height_m": self.head_height_m,
            "left_from_right": isometry_rows(&self.left_from_right),
            "site_from_left_at_zero": isometry_rows(&self.site_from_left_at_zero),
            "tilt_axis": {
                "direction": [self.tilt_axis.direction.x, self.tilt_axis.direction.y, self.tilt_axis.direction.z],
                "point_m": [self.tilt_axis.point.x, self.tilt_axis.point.y, self.tilt_axis.point.z],
            },
            "residuals": {},
        })
    }
}

/// A rigid transform as a row-major 4 × 4 matrix (the file form of DESIGN section 8).
pub fn isometry_rows(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = iso.to_homogeneous();
    let mut rows = [[0.0; 4]; 4];
    for (r, row) in rows.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    rows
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
        let k = Intrinsics::from_fov(1024, 1024, 23.0);
        assert!((k.fx - 2516.6).abs() < 0.5, "{}", k.fx);
        assert_eq!(k.cx, 511.5);
    }

    #[test]
    fn site_frame_matches_its_definition() {
        let head = HeadModel::from_scene(&Scene::default());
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
        let nominal = HeadModel::nominal(&Scene::default());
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
        let head = HeadModel::nominal(&Scene::default());
        let fwd = |pan: f64, tilt: f64| head.site_from_left(pan, tilt).rotation * Vector3::z();
        assert!(fwd(0.0, 0.3).z < -0.25);
        assert!(fwd(0.3, 0.0).y > 0.25);
    }

    #[test]
    fn projection_inverts_the_pixel_ray() {
        let head = HeadModel::from_scene(&Scene::default());
        let pose = head.site_from_right(0.4, 0.5);
        let ray = pose.rotation * head.camera.ray(100.25, 700.75);
        let p = Point3::from(pose.translation.vector + ray * 3.0);
        let px = head.project(Side::Right, 0.4, 0.5, &p).unwrap();
        assert!((px.x - 100.25).abs() < 1e-9 && (px.y - 700.75).abs() < 1e-9);
    }
}
