//! The kinematic chain the joint refinement ([`super::bundle`]) moves and its observation model:
//! the chain's 13-parameter local chart, the camera-from-L0 transforms of a view, and the
//! projection of a point with its derivative. The refinement's loop and its normal equations
//! ([`super::normal_equations`]) both build on this.

use nalgebra::{DVector, Isometry3, Matrix2x3, Point2, Point3, Unit, Vector2, Vector3};

use super::epipolar::{perturb_relative_pose, tangent_basis};
use super::views::{AxesInLeftFrame, Side};
use formats::head::CameraIntrinsics;

/// Number of chain parameters.
pub(super) const CHAIN: usize = 13;
/// Parameters per view when its encoder readings are corrected (pan, tilt).
pub(super) const PER_VIEW: usize = 2;
/// Columns of one observation's Jacobian: the chain and its own view's corrections.
pub(super) const LOCAL: usize = CHAIN + PER_VIEW;
/// Central-difference step of the chain and encoder derivatives.
pub(super) const STEP: f64 = 1e-6;
/// One observation: a track's point seen in one camera of one view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Track (point) index.
    pub track: usize,
    /// View index.
    pub view: usize,
    /// Camera.
    pub side: Side,
    /// Measured pixel.
    pub pixel: Point2<f64>,
}

/// The chain being refined.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chain {
    /// `left_from_right`, its translation length fixed.
    pub left_from_right: Isometry3<f64>,
    /// Pan and tilt axes in L0.
    pub axes: AxesInLeftFrame,
}

fn perturb_line(
    direction: &Unit<Vector3<f64>>,
    point: &Point3<f64>,
    p: &[f64],
) -> (Unit<Vector3<f64>>, Point3<f64>) {
    let (e1, e2) = tangent_basis(direction);
    let d = Unit::new_normalize(direction.into_inner() + e1 * p[0] + e2 * p[1]);
    (d, point + e1 * p[2] + e2 * p[3])
}

impl Chain {
    /// The chain after a 13-parameter step in its local chart.
    pub(super) fn perturbed(&self, p: &[f64]) -> Chain {
        let left_from_right =
            perturb_relative_pose(&self.left_from_right, &DVector::from_column_slice(&p[0..5]));
        let (tilt_direction, tilt_point) =
            perturb_line(&self.axes.tilt_direction, &self.axes.tilt_point, &p[5..9]);
        let (pan_direction, pan_point) =
            perturb_line(&self.axes.pan_direction, &self.axes.pan_point, &p[9..13]);
        Chain {
            left_from_right,
            axes: AxesInLeftFrame {
                pan_direction,
                pan_point,
                tilt_direction,
                tilt_point,
            },
        }
    }

    /// Camera-from-L0 transforms of both cameras of one view at encoder angles (pan, tilt).
    pub(super) fn view_from_l0(&self, pan: f64, tilt: f64) -> [Isometry3<f64>; 2] {
        let left_from_l0 = self.axes.l0_from_left(pan, tilt).inverse();
        [left_from_l0, self.left_from_right.inverse() * left_from_l0]
    }

    /// Camera-from-L0 transforms for every view and side.
    pub(super) fn camera_from_l0(&self, encoders: &[(f64, f64)]) -> Vec<[Isometry3<f64>; 2]> {
        encoders
            .iter()
            .map(|&(pan, tilt)| self.view_from_l0(pan, tilt))
            .collect()
    }
}

pub(super) fn side_index(side: Side) -> usize {
    match side {
        Side::Left => 0,
        Side::Right => 1,
    }
}

/// Residual (projection − measurement) and the derivative of the projection with respect to the
/// point in L0.
pub(super) fn project(
    camera: &CameraIntrinsics,
    camera_from_l0: &Isometry3<f64>,
    point: &Point3<f64>,
    pixel: &Point2<f64>,
) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
    let pc = camera_from_l0 * point;
    if pc.z <= 1e-6 {
        return None;
    }
    let inv_z = 1.0 / pc.z;
    let u = camera.fx * pc.x * inv_z + camera.cx;
    let v = camera.fy * pc.y * inv_z + camera.cy;
    let jp = Matrix2x3::new(
        camera.fx * inv_z,
        0.0,
        -camera.fx * pc.x * inv_z * inv_z,
        0.0,
        camera.fy * inv_z,
        -camera.fy * pc.y * inv_z * inv_z,
    );
    let r = camera_from_l0.rotation.to_rotation_matrix().into_inner();
    Some((Vector2::new(u - pixel.x, v - pixel.y), jp * r))
}
