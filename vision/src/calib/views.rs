//! The survey as the calibration sees it: each stereo pair ("view") with its encoder angles, its
//! described corners, its stereo matches and their 3-D points, and the matches between the
//! images of neighbouring views (paper, sections 2.1.1 and 2.2.1).

use nalgebra::{Isometry3, Point2, Point3, Unit, Vector3};

use super::image_features::ImageFeatures;
use super::ncc::{Match, MatchConfig};
use super::rigid::triangulate;
use formats::head::{CameraIntrinsics, rotation_about_line};

/// Which camera of the head.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Side {
    /// The left (reference) camera.
    Left,
    /// The right camera.
    Right,
}

/// One stereo pair of the survey with its features.
#[derive(Clone, Debug)]
pub struct View {
    /// The pair's id in the survey.
    pub id: String,
    /// Ring index (by tilt).
    pub ring: u32,
    /// Segment index (by pan).
    pub segment: u32,
    /// Pan encoder reading, radians.
    pub pan: f64,
    /// Tilt encoder reading, radians.
    pub tilt: f64,
    /// Left image features.
    pub left: ImageFeatures,
    /// Right image features.
    pub right: ImageFeatures,
}

impl View {
    /// The features of one camera.
    pub fn image(&self, side: Side) -> &ImageFeatures {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

/// A stereo correspondence of a view with its triangulated point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoPoint {
    /// Corner index in the left image.
    pub left: usize,
    /// Corner index in the right image.
    pub right: usize,
    /// Left pixel.
    pub left_px: Point2<f64>,
    /// Right pixel.
    pub right_px: Point2<f64>,
    /// The point in this view's left camera frame, metres.
    pub point: Point3<f64>,
}

/// Triangulates a view's stereo matches, keeping those in front of both cameras and nearer than
/// `max_depth_m`.
pub fn triangulate_view(
    matches: &[Match],
    left_from_right: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    max_depth_m: f64,
) -> Vec<StereoPoint> {
    matches
        .iter()
        .filter_map(|m| {
            let point = triangulate(left_from_right, camera, &m.point_a, &m.point_b)?;
            (point.z < max_depth_m).then_some(StereoPoint {
                left: m.a,
                right: m.b,
                left_px: m.point_a,
                right_px: m.point_b,
                point,
            })
        })
        .collect()
}

/// The head's kinematics written in the left camera frame at encoder zero (L0), where they have no
/// gauge: the two axes as lines, and the relative pose of the cameras. The pose of a view's left
/// camera in L0 is `P(pan) · T(tilt)`, the screw motions about the pan and tilt lines.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxesInLeftFrame {
    /// Pan axis direction (positive pan right-handed about it).
    pub pan_direction: Unit<Vector3<f64>>,
    /// A point of the pan axis.
    pub pan_point: Point3<f64>,
    /// Tilt axis direction (positive tilt right-handed about it).
    pub tilt_direction: Unit<Vector3<f64>>,
    /// A point of the tilt axis.
    pub tilt_point: Point3<f64>,
}

impl AxesInLeftFrame {
    /// The nominal axes for a relative pose: a level head at encoder zero with both axes through
    /// the midpoint of the camera centres, the pan axis vertical (−y of a level camera) and the
    /// tilt axis horizontal, perpendicular to the bisector of the optical axes. Offsets of the
    /// real rig from the axes are a few centimetres and only shift predictions by parallax.
    pub fn nominal(left_from_right: &Isometry3<f64>) -> AxesInLeftFrame {
        let up = Vector3::new(0.0, -1.0, 0.0);
        let right_axis = left_from_right.rotation * Vector3::z();
        let forward = (Vector3::z() + right_axis).normalize();
        let forward_level = (forward - up * forward.dot(&up)).normalize();
        let tilt = up.cross(&forward_level).normalize();
        let centre = Point3::from(0.5 * left_from_right.translation.vector);
        AxesInLeftFrame {
            pan_direction: Unit::new_normalize(up),
            pan_point: centre,
            tilt_direction: Unit::new_normalize(tilt),
            tilt_point: centre,
        }
    }

    /// The screw motion about the pan axis by `angle`.
    pub fn pan_motion(&self, angle: f64) -> Isometry3<f64> {
        rotation_about_line(&self.pan_point, &self.pan_direction, angle)
    }

    /// The screw motion about the tilt axis by `angle`.
    pub fn tilt_motion(&self, angle: f64) -> Isometry3<f64> {
        rotation_about_line(&self.tilt_point, &self.tilt_direction, angle)
    }

    /// Pose of a view's left camera in L0.
    pub fn l0_from_left(&self, pan: f64, tilt: f64) -> Isometry3<f64> {
        self.pan_motion(pan) * self.tilt_motion(tilt)
    }
}

/// Matches between one image of view `a` and one image of view `b`.
#[derive(Clone, Debug)]
pub struct ViewMatches {
    /// Index of the first view.
    pub a: usize,
    /// Camera of the first view.
    pub side_a: Side,
    /// Index of the second view.
    pub b: usize,
    /// Camera of the second view.
    pub side_b: Side,
    /// Corner matches (`a` indexes the first image's corners).
    pub matches: Vec<Match>,
}

/// Matches the stereo-triangulated corners of view `a` into an image of view `b`, predicting each
/// position from its 3-D point, the current kinematics and each view's (pan, tilt) in
/// `encoders`, within `half_window_px`.
#[allow(clippy::too_many_arguments)]
pub fn match_between_views(
    views: &[View],
    encoders: &[(f64, f64)],
    stereo: &[Vec<StereoPoint>],
    a: usize,
    side_a: Side,
    b: usize,
    side_b: Side,
    axes: &AxesInLeftFrame,
    left_from_right: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    half_window_px: f64,
    config: &MatchConfig,
) -> ViewMatches {
    let (va, vb) = (&views[a], &views[b]);
    let ((pan_a, tilt_a), (pan_b, tilt_b)) = (encoders[a], encoders[b]);
    let b_from_a_left =
        axes.l0_from_left(pan_b, tilt_b).inverse() * axes.l0_from_left(pan_a, tilt_a);
    let camb_from_lefta = match side_b {
        Side::Left => b_from_a_left,
        Side::Right => left_from_right.inverse() * b_from_a_left,
    };
    // A's corner → its 3-D point in A's left frame.
    let mut point_of: std::collections::HashMap<(i64, i64), Point3<f64>> = Default::default();
    let key = |p: &Point2<f64>| ((p.x * 64.0).round() as i64, (p.y * 64.0).round() as i64);
    let corners = &va.image(side_a).features.points;
    for s in &stereo[a] {
        let corner = match side_a {
            Side::Left => s.left,
            Side::Right => s.right,
        };
        point_of.insert(key(&corners[corner]), s.point);
    }
    let predict = |p: &Point2<f64>| -> Option<Point2<f64>> {
        let x = point_of.get(&key(p))?;
        let m = camera.project(&(camb_from_lefta * x))?;
        camera.contains(&m).then_some(m)
    };
    let matches = va.image(side_a).match_predicted(
        vb.image(side_b),
        predict,
        half_window_px,
        half_window_px,
        config,
    );
    ViewMatches {
        a,
        side_a,
        b,
        side_b,
        matches,
    }
}
