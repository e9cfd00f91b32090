//! True visibility of the terrain from a survey (issue 6, completeness): which DEM cells the true
//! surface lets the stereo head see.
//!
//! A cell is **visible** when its true surface point (cell centre at the true height) appears in
//! both cameras of at least one pair, on the sensor and not occluded by terrain or rover body
//! ([`World::visible_in`], an exact ray cast against the heightfield); **hidden** when it
//! projects onto both sensors of some pair but is occluded in every such pair; **outside** when no
//! pair has it on both sensors. Angles are the *true* pan and tilt of each pair (as
//! [`SurveyOutput::true_angles`](crate::survey::SurveyOutput::true_angles) records them).

use nalgebra::Point3;
use rayon::prelude::*;

use crate::head::Side;
use crate::world::World;

/// How the true terrain lets a survey see one surface point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Visibility {
    /// No pair has the point on both sensors.
    Outside,
    /// Some pair has it on both sensors, but terrain or rover occludes it from a camera of every
    /// such pair.
    Hidden,
    /// Seen unoccluded by both cameras of at least one pair.
    Visible,
}

/// Least distance between a pair's pan angle and a point's azimuth, beyond which the point cannot
/// be in that pair's images (half the widest sensor diagonal angle is far below this), radians.
const AZIMUTH_CULL_RAD: f64 = 1.2;

/// The visibility of the point `p` of S from the pairs taken at true `angles` (pan, tilt),
/// radians.
pub fn point_visibility(world: &World, angles: &[(f64, f64)], p: &Point3<f64>) -> Visibility {
    let head = &world.head;
    let on_sensor = |side: Side, pan: f64, tilt: f64| {
        head.project(side, pan, tilt, p)
            .is_some_and(|px| head.camera.contains(&px))
    };
    let mut result = Visibility::Outside;
    for &(pan, tilt) in angles {
        if !on_sensor(Side::Left, pan, tilt) || !on_sensor(Side::Right, pan, tilt) {
            continue;
        }
        if world.visible_in(Side::Left, pan, tilt, p) && world.visible_in(Side::Right, pan, tilt, p)
        {
            return Visibility::Visible;
        }
        result = Visibility::Hidden;
    }
    result
}

/// The visibility of every cell centre of a north-up grid (row 0 at the largest y, DESIGN DEM
/// convention: centre `(x_min + (col + ½)·cell, y_min + (height − row − ½)·cell)`), each at its
/// true height, from the pairs at true `angles`; row-major, rayon across rows. Cells off the
/// terrain are [`Visibility::Outside`].
pub fn grid_visibility(
    world: &World,
    angles: &[(f64, f64)],
    x_min: f64,
    y_min: f64,
    cell_m: f64,
    width: usize,
    height: usize,
) -> Vec<Visibility> {
    let y_max = y_min + height as f64 * cell_m;
    let centre = Point3::from(world.head.site_from_left_at_zero.translation.vector);
    (0..height)
        .into_par_iter()
        .flat_map_iter(|row| {
            let y = y_max - (row as f64 + 0.5) * cell_m;
            (0..width).map(move |col| {
                let x = x_min + (col as f64 + 0.5) * cell_m;
                if !world.terrain.contains(x, y) {
                    return Visibility::Outside;
                }
                let azimuth = (y - centre.y).atan2(x - centre.x);
                let near: Vec<(f64, f64)> = angles
                    .iter()
                    .copied()
                    .filter(|&(pan, _)| angle_between(pan, azimuth) < AZIMUTH_CULL_RAD)
                    .collect();
                let p = Point3::new(x, y, world.true_height(x, y));
                point_visibility(world, &near, &p)
            })
        })
        .collect()
}

/// Absolute difference of two angles, in [0, π].
fn angle_between(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Scene;

    #[test]
    fn a_point_behind_a_wall_of_terrain_is_hidden_and_an_open_one_visible() {
        let mut scene = Scene::preset("default").unwrap().with_image_size(64);
        scene.rover.present = false;
        let world = World::new(&scene).unwrap();
        let tilt = 20f64.to_radians();
        let angles = [(0.0, tilt)];
        // A point on the surface in front of the head at the image centre's range.
        let head_z = world.head.site_from_left_at_zero.translation.vector.z;
        let range = head_z / tilt.tan();
        let open = Point3::new(range, 0.0, world.true_height(range, 0.0));
        assert_eq!(
            point_visibility(&world, &angles, &open),
            Visibility::Visible
        );
        // The same spot 30 cm under the ground: on the sensors but behind the terrain.
        let buried = Point3::new(range, 0.0, open.z - 0.3);
        assert_eq!(
            point_visibility(&world, &angles, &buried),
            Visibility::Hidden
        );
        // Behind the head.
        let behind = Point3::new(-range, 0.0, world.true_height(-range, 0.0));
        assert_eq!(
            point_visibility(&world, &angles, &behind),
            Visibility::Outside
        );
    }
}
