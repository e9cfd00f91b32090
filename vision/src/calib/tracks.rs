//! Tracks for the joint refinement: every image position of one surface point across the
//! survey, found by union-find over the stereo and between-view matches, each re-measured against
//! one anchor patch, with the point's starting position from the paper's estimate.

use nalgebra::Point3;

use super::bundle::{Chain, Observation};
use super::ncc::refine_position;
use super::views::{AxesInLeftFrame, Side, StereoPoint, View, ViewMatches};
use formats::head::CameraIntrinsics;

/// Reprojection error of one observation under a chain, pixels (infinite behind the camera).
pub fn reprojection_error(
    camera: &CameraIntrinsics,
    chain: &Chain,
    encoders: &[(f64, f64)],
    points: &[Point3<f64>],
    o: &Observation,
) -> f64 {
    let (pan, tilt) = encoders[o.view];
    let left_from_l0 = chain.axes.l0_from_left(pan, tilt).inverse();
    let cam_from_l0 = match o.side {
        Side::Left => left_from_l0,
        Side::Right => chain.left_from_right.inverse() * left_from_l0,
    };
    camera
        .project(&(cam_from_l0 * points[o.track]))
        .map_or(f64::INFINITY, |m| (m - o.pixel).norm())
}

/// Tracks by union-find over (view, camera, corner) linked by stereo and between-view matches;
/// a track that meets one image twice is dropped, and every track starts from a stereo point.
pub fn build_tracks(
    views: &[View],
    stereo: &[Vec<StereoPoint>],
    view_matches: &[ViewMatches],
    axes: &AxesInLeftFrame,
) -> (Vec<Point3<f64>>, Vec<Observation>) {
    // Node numbering: per image an offset.
    let mut offsets = Vec::with_capacity(2 * views.len() + 1);
    let mut total = 0;
    for v in views {
        offsets.push(total);
        total += v.left.features.len();
        offsets.push(total);
        total += v.right.features.len();
    }
    let image_of = |view: usize, side: Side| 2 * view + usize::from(side == Side::Right);
    let node = |view: usize, side: Side, corner: usize| offsets[image_of(view, side)] + corner;
    let mut parent: Vec<usize> = (0..total).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let union = |parent: &mut Vec<usize>, a: usize, b: usize| {
        let (ra, rb) = (find(parent, a), find(parent, b));
        if ra != rb {
            parent[ra] = rb;
        }
    };
    for (vi, points) in stereo.iter().enumerate() {
        for s in points {
            union(
                &mut parent,
                node(vi, Side::Left, s.left),
                node(vi, Side::Right, s.right),
            );
        }
    }
    for vm in view_matches {
        for m in &vm.matches {
            union(
                &mut parent,
                node(vm.a, vm.side_a, m.a),
                node(vm.b, vm.side_b, m.b),
            );
        }
    }
    // Group members per root.
    let mut members: std::collections::HashMap<usize, Vec<(usize, Side, usize)>> =
        Default::default();
    for (vi, v) in views.iter().enumerate() {
        for side in [Side::Left, Side::Right] {
            for c in 0..v.image(side).features.len() {
                let r = find(&mut parent, node(vi, side, c));
                members.entry(r).or_default().push((vi, side, c));
            }
        }
    }
    let mut stereo_of: std::collections::HashMap<(usize, usize), &StereoPoint> = Default::default();
    for (vi, points) in stereo.iter().enumerate() {
        for s in points {
            stereo_of.insert((vi, s.left), s);
        }
    }
    let mut roots: Vec<usize> = members.keys().copied().collect();
    roots.sort_unstable();
    let mut points = Vec::new();
    let mut observations = Vec::new();
    for root in roots {
        let list = &members[&root];
        if list.len() < 2 {
            continue;
        }
        let mut images: Vec<usize> = list.iter().map(|&(v, s, _)| image_of(v, s)).collect();
        images.sort_unstable();
        if images.windows(2).any(|w| w[0] == w[1]) {
            continue;
        }
        let Some(seed) = list
            .iter()
            .filter(|&&(_, s, _)| s == Side::Left)
            .find_map(|&(v, _, c)| stereo_of.get(&(v, c)).map(|sp| (v, *sp)))
        else {
            continue;
        };
        let (v, sp) = seed;
        // Every observation is re-measured against the anchor's patch (the seed's left corner),
        // so all of a track's pixels mark the same surface point to the matcher's precision
        // instead of carrying each detection's own corner bias.
        let anchor = &views[v].left.features.patches[sp.left];
        let track = points.len();
        let mut track_obs = Vec::with_capacity(list.len());
        for &(vi, side, c) in list {
            let image = views[vi].image(side);
            let corner = image.features.points[c];
            let pixel = if vi == v && side == Side::Left {
                Some(corner)
            } else {
                refine_position(anchor, &image.samples(), &corner)
            };
            if let Some(pixel) = pixel {
                track_obs.push(Observation {
                    track,
                    view: vi,
                    side,
                    pixel,
                });
            }
        }
        if track_obs.len() < 2 {
            continue;
        }
        points.push(axes.l0_from_left(views[v].pan, views[v].tilt) * sp.point);
        observations.extend(track_obs);
    }
    (points, observations)
}
