//! The simulated site: terrain, albedo, sun, the true head, the rover and any test markers, all in
//! the site frame S. Everything a test judges against (the true DEM, the head model, the rover
//! pose and its LED positions, visibility) is read from here.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::SimError;
use crate::head::{HeadModel, Side};
use crate::heightfield::Heightfield;
use crate::rover::RoverSim;
use crate::scene::Scene;
use crate::terrain::build_terrain;
use crate::texture::Albedo;

/// A small glowing sphere the renderer draws with correct occlusion: a test marker or an LED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Glow {
    /// Centre, metres in S.
    pub position: Point3<f64>,
    /// Radius: the angular half-width of the glow is radius / distance (plus a PSF), metres.
    pub radius_m: f64,
    /// Peak brightness, fraction of full scale.
    pub brightness: f64,
}

/// An oriented box of the rover body, for rendering and occlusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyBox {
    /// Pose of the box centre (axes along its edges) in S.
    pub site_from_box: Isometry3<f64>,
    /// Half extents along the box axes, metres.
    pub half: Vector3<f64>,
    /// Albedo of its faces.
    pub albedo: f64,
}

/// Where a ray met the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceHit {
    /// Ray parameter of the hit (metres for a unit direction).
    pub t: f64,
    /// The point, metres in S.
    pub point: Point3<f64>,
    /// Unit shading normal.
    pub normal: Vector3<f64>,
    /// Albedo of a rover body face; `None` for terrain (whose albedo is the texture's).
    pub body_albedo: Option<f64>,
}

/// The whole simulated site.
#[derive(Debug, Clone)]
pub struct World {
    /// The scene it was built from.
    pub scene: Scene,
    /// The true terrain surface.
    pub terrain: Heightfield,
    /// The ground albedo.
    pub albedo: Albedo,
    /// The true (perturbed) head.
    pub head: HeadModel,
    /// The rover, when the scene has one.
    pub rover: Option<RoverSim>,
    /// Extra glowing markers (tests place them).
    pub markers: Vec<Glow>,
}

impl World {
    /// Builds the site a scene describes (validating it first).
    pub fn new(scene: &Scene) -> Result<World, SimError> {
        scene.validate()?;
        let terrain = build_terrain(scene)?;
        let albedo = Albedo::from_scene(scene)?;
        let rover = scene.rover.present.then(|| RoverSim::new(scene, &terrain));
        Ok(World {
            scene: scene.clone(),
            terrain,
            albedo,
            head: crate::head::true_head(scene),
            rover,
            markers: Vec::new(),
        })
    }

    /// Unit vector towards the sun in S.
    pub fn sun_direction(&self) -> Vector3<f64> {
        let (az, el) = (
            self.scene.sun.azimuth_deg.to_radians(),
            self.scene.sun.elevation_deg.to_radians(),
        );
        Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
    }

    /// The rover body as boxes in S (empty without a rover).
    pub fn body_boxes(&self) -> Vec<BodyBox> {
        let Some(rover) = &self.rover else {
            return Vec::new();
        };
        let site_from_rover = rover.pose().site_from_rover();
        rover
            .body_boxes()
            .iter()
            .map(|(centre, half, albedo)| BodyBox {
                site_from_box: site_from_rover
                    * Isometry3::translation(centre.x, centre.y, centre.z),
                half: *half,
                albedo: *albedo,
            })
            .collect()
    }

    /// Everything that glows now: the markers and the lit LEDs.
    pub fn glows(&self) -> Vec<Glow> {
        let mut out = self.markers.clone();
        if let Some(rover) = &self.rover {
            let c = rover.config();
            for (i, p) in rover.leds_in_site().into_iter().enumerate() {
                if rover.led_lit(i) {
                    out.push(Glow {
                        position: p,
                        radius_m: c.led_radius_m,
                        brightness: c.led_brightness,
                    });
                }
            }
        }
        out
    }

    /// The true terrain height at (x, y) in S, metres.
    pub fn true_height(&self, x: f64, y: f64) -> f64 {
        self.terrain.height(x, y)
    }

    /// The true DEM on a north-up grid of cell centres (DESIGN section 3): row 0 at the largest
    /// y; NaN outside the terrain.
    pub fn true_dem(
        &self,
        x_min: f64,
        y_min: f64,
        cell: f64,
        width: usize,
        height: usize,
    ) -> Vec<f32> {
        self.terrain.sample_grid(x_min, y_min, cell, width, height)
    }

    /// The first thing the ray meets within `t_max`: terrain or rover body.
    pub fn cast(
        &self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        boxes: &[BodyBox],
        t_max: f64,
    ) -> Option<SurfaceHit> {
        let terrain = self.terrain.intersect(origin, direction, 0.0, t_max);
        let mut best = terrain.map(|h| (h.t, None::<(Vector3<f64>, f64)>));
        for b in boxes {
            if let Some((t, n)) = ray_box(origin, direction, b)
                && t <= t_max
                && best.as_ref().is_none_or(|(bt, _)| t < *bt)
            {
                best = Some((t, Some((n, b.albedo))));
            }
        }
        best.map(|(t, body)| {
            let point = origin + direction * t;
            match body {
                Some((normal, albedo)) => SurfaceHit {
                    t,
                    point,
                    normal,
                    body_albedo: Some(albedo),
                },
                None => SurfaceHit {
                    t,
                    point,
                    normal: self.terrain.normal(point.x, point.y),
                    body_albedo: None,
                },
            }
        })
    }

    /// Whether the straight segment between two points of S is free of terrain and rover body
    /// (the last and first `margin_m` metres are not checked, so surface points can be tested).
    pub fn line_of_sight(&self, from: &Point3<f64>, to: &Point3<f64>, margin_m: f64) -> bool {
        let d = to - from;
        let len = d.norm();
        if len <= 2.0 * margin_m {
            return true;
        }
        let dir = d / len;
        self.cast(
            &(from + dir * margin_m),
            &dir,
            &self.body_boxes(),
            len - 2.0 * margin_m,
        )
        .is_none()
    }

    /// Whether a point of S appears in one camera at (pan, tilt) (true angles): on the sensor and
    /// not hidden by terrain or rover (a point on the surface counts as seen).
    pub fn visible_in(&self, side: Side, pan: f64, tilt: f64, p_site: &Point3<f64>) -> bool {
        let Some(px) = self.head.project(side, pan, tilt, p_site) else {
            return false;
        };
        if !self.head.camera.contains(&px) {
            return false;
        }
        let centre = Point3::from(
            self.head
                .site_from_camera(side, pan, tilt)
                .translation
                .vector,
        );
        self.line_of_sight(&centre, p_site, 2e-3)
    }

    /// Whether a point of S could be seen from the head at all: unobstructed from the left
    /// camera centre at encoder zero pointing (the head moves only centimetres as it pans and
    /// tilts).
    pub fn visible_from_head(&self, p_site: &Point3<f64>) -> bool {
        let centre = Point3::from(self.head.site_from_left_at_zero.translation.vector);
        self.line_of_sight(&centre, p_site, 2e-3)
    }
}

/// Ray against an oriented box: entry t and outward face normal in S.
pub fn ray_box(
    origin: &Point3<f64>,
    direction: &Vector3<f64>,
    b: &BodyBox,
) -> Option<(f64, Vector3<f64>)> {
    // Quick reject by the bounding sphere.
    let to_centre = b.site_from_box.translation.vector - origin.coords;
    let along = to_centre.dot(direction);
    if to_centre.norm_squared() - along * along > b.half.norm_squared()
        && to_centre.norm_squared() > b.half.norm_squared()
    {
        return None;
    }
    let inv = b.site_from_box.inverse();
    let o = inv * origin;
    let d = inv.rotation * direction;
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut axis = 0;
    let mut sign = 1.0;
    for k in 0..3 {
        if d[k].abs() < 1e-300 {
            if o[k].abs() > b.half[k] {
                return None;
            }
            continue;
        }
        let (a, c) = ((-b.half[k] - o[k]) / d[k], (b.half[k] - o[k]) / d[k]);
        let (near, far) = if a < c { (a, c) } else { (c, a) };
        if near > t0 {
            t0 = near;
            axis = k;
            sign = -d[k].signum();
        }
        t1 = t1.min(far);
    }
    if t0 > t1 || t0 <= 0.0 {
        return None;
    }
    let mut n = Vector3::zeros();
    n[axis] = sign;
    Some((t0, b.site_from_box.rotation * n))
}
