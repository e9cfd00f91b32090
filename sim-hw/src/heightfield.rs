//! A heightfield in S: heights on a square grid, read as the continuous bilinear surface through
//! them, with a max-height mipmap for fast ray casting.
//!
//! The surface is exactly the bilinear interpolation of the grid, so a ray meets it at a
//! quadratic root inside one cell: the renderer solves that root in closed form (no stair-steps
//! at grazing angles, no holes), and the true DEM sampled on any other grid is the same surface.
//! The mipmap level k holds, for each block of 2^k × 2^k cells, the highest vertex; a ray that
//! stays above that height over a block skips it whole (the maximum-mipmap traversal of Tevs,
//! Ihrke and Seidel, 2008).

use nalgebra::{Point3, Vector3};

use crate::SimError;
use crate::noise::fast_floor;

/// Upper bound on traversal steps of one ray; a ray that needs more is reported as a miss.
const MAX_TRAVERSAL_STEPS: usize = 1 << 16;
/// Padding of the bounding box in z, metres: a flat field has zero height range, and a ray must
/// still enter it before it meets the surface.
const Z_PAD_M: f64 = 1e-6;

/// Heights on a grid of vertices `(x0 + i·cell, y0 + j·cell)`, row-major by j.
#[derive(Debug, Clone)]
pub struct Heightfield {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    heights: Vec<f32>,
    /// mips[k][(j >> k)·w_k + (i >> k)]: max vertex height over block k of cells.
    mips: Vec<MipLevel>,
    z_min: f64,
    z_max: f64,
}

#[derive(Debug, Clone)]
struct MipLevel {
    width: usize,
    height: usize,
    max: Vec<f32>,
}

/// Where a ray met a surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter: the point is `origin + t · direction`.
    pub t: f64,
    /// The point, metres in S.
    pub point: Point3<f64>,
}

impl Heightfield {
    /// A heightfield from `nx × ny` vertex heights (row-major by y), the first at `(x0, y0)`.
    pub fn new(
        x0: f64,
        y0: f64,
        cell: f64,
        nx: usize,
        ny: usize,
        heights: Vec<f32>,
    ) -> Result<Self, SimError> {
        if nx < 2 || ny < 2 || heights.len() != nx * ny || !(cell > 0.0 && cell.is_finite()) {
            return Err(SimError::Terrain(format!(
                "heightfield needs at least 2 × 2 vertices and a positive cell; got {nx} × {ny}, {} heights, cell {cell}",
                heights.len()
            )));
        }
        if let Some(bad) = heights.iter().position(|h| !h.is_finite()) {
            return Err(SimError::Terrain(format!(
                "heightfield vertex {bad} is not finite (NaN or infinite heights are not a surface)"
            )));
        }
        let mut hf = Heightfield {
            x0,
            y0,
            cell,
            nx,
            ny,
            heights,
            mips: Vec::new(),
            z_min: 0.0,
            z_max: 0.0,
        };
        hf.build_mips();
        Ok(hf)
    }

    fn build_mips(&mut self) {
        let (cw, ch) = (self.nx - 1, self.ny - 1);
        let mut base = vec![0.0f32; cw * ch];
        for j in 0..ch {
            for i in 0..cw {
                let a = self.heights[j * self.nx + i];
                let b = self.heights[j * self.nx + i + 1];
                let c = self.heights[(j + 1) * self.nx + i];
                let d = self.heights[(j + 1) * self.nx + i + 1];
                base[j * cw + i] = a.max(b).max(c).max(d);
            }
        }
        let mut mips = vec![MipLevel {
            width: cw,
            height: ch,
            max: base,
        }];
        while let Some(last) = mips.last() {
            if last.width == 1 && last.height == 1 {
                break;
            }
            let w = last.width.div_ceil(2);
            let h = last.height.div_ceil(2);
            let mut max = vec![f32::NEG_INFINITY; w * h];
            for j in 0..last.height {
                for i in 0..last.width {
                    let m = &mut max[(j / 2) * w + i / 2];
                    *m = m.max(last.max[j * last.width + i]);
                }
            }
            mips.push(MipLevel {
                width: w,
                height: h,
                max,
            });
        }
        self.mips = mips;
        let (lo, hi) = self
            .heights
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &h| {
                (lo.min(h), hi.max(h))
            });
        self.z_min = f64::from(lo);
        self.z_max = f64::from(hi);
    }

    /// Grid spacing, metres.
    pub fn cell(&self) -> f64 {
        self.cell
    }

    /// (x_min, y_min, x_max, y_max) of the surface, metres in S.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        (
            self.x0,
            self.y0,
            self.x0 + (self.nx - 1) as f64 * self.cell,
            self.y0 + (self.ny - 1) as f64 * self.cell,
        )
    }

    /// Lowest and highest vertex, metres.
    pub fn z_range(&self) -> (f64, f64) {
        (self.z_min, self.z_max)
    }

    fn vertex(&self, i: usize, j: usize) -> f64 {
        f64::from(self.heights[j.min(self.ny - 1) * self.nx + i.min(self.nx - 1)])
    }

    /// Cell index and fractional position of (x, y), clamped onto the grid.
    fn locate(&self, x: f64, y: f64) -> (usize, usize, f64, f64) {
        let gx = ((x - self.x0) / self.cell).clamp(0.0, (self.nx - 1) as f64);
        let gy = ((y - self.y0) / self.cell).clamp(0.0, (self.ny - 1) as f64);
        let i = (fast_floor(gx) as usize).min(self.nx - 2);
        let j = (fast_floor(gy) as usize).min(self.ny - 2);
        (i, j, gx - i as f64, gy - j as f64)
    }

    /// Whether (x, y) lies on the surface's extent.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let (x0, y0, x1, y1) = self.extent();
        x >= x0 && x <= x1 && y >= y0 && y <= y1
    }

    /// The height of the bilinear surface at (x, y), metres; clamped to the edge outside.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let (i, j, u, v) = self.locate(x, y);
        let h00 = self.vertex(i, j);
        let h10 = self.vertex(i + 1, j);
        let h01 = self.vertex(i, j + 1);
        let h11 = self.vertex(i + 1, j + 1);
        h00 * (1.0 - u) * (1.0 - v) + h10 * u * (1.0 - v) + h01 * (1.0 - u) * v + h11 * u * v
    }

    /// A smooth shading normal at (x, y): the bilinear interpolation of central-difference
    /// vertex gradients (the surface itself is only C0 across cell edges).
    pub fn normal(&self, x: f64, y: f64) -> Vector3<f64> {
        let (i, j, u, v) = self.locate(x, y);
        let grad = |i: usize, j: usize| {
            let (il, ir) = (i.saturating_sub(1), (i + 1).min(self.nx - 1));
            let (jd, ju) = (j.saturating_sub(1), (j + 1).min(self.ny - 1));
            let gx =
                (self.vertex(ir, j) - self.vertex(il, j)) / ((ir - il).max(1) as f64 * self.cell);
            let gy =
                (self.vertex(i, ju) - self.vertex(i, jd)) / ((ju - jd).max(1) as f64 * self.cell);
            (gx, gy)
        };
        let g00 = grad(i, j);
        let g10 = grad(i + 1, j);
        let g01 = grad(i, j + 1);
        let g11 = grad(i + 1, j + 1);
        let w = [(1.0 - u) * (1.0 - v), u * (1.0 - v), (1.0 - u) * v, u * v];
        let gx = w[0] * g00.0 + w[1] * g10.0 + w[2] * g01.0 + w[3] * g11.0;
        let gy = w[0] * g00.1 + w[1] * g10.1 + w[2] * g01.1 + w[3] * g11.1;
        Vector3::new(-gx, -gy, 1.0).normalize()
    }

    /// The first intersection of the ray `origin + t · direction`, t in (t_min, t_max), with the
    /// surface, by max-mipmap traversal and an exact root in the final cell.
    pub fn intersect(
        &self,
        origin: &Point3<f64>,
        direction: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Option<Hit> {
        // Ray in grid units for x, y; metres for z.
        let ox = (origin.x - self.x0) / self.cell;
        let oy = (origin.y - self.y0) / self.cell;
        let dx = direction.x / self.cell;
        let dy = direction.y / self.cell;
        let (oz, dz) = (origin.z, direction.z);
        let cw = (self.nx - 1) as f64;
        let ch = (self.ny - 1) as f64;
        // Clip to the bounding box of the surface.
        let (mut t0, mut t1) = (t_min, t_max);
        for (o, d, lo, hi) in [
            (ox, dx, 0.0, cw),
            (oy, dy, 0.0, ch),
            (oz, dz, self.z_min - Z_PAD_M, self.z_max + Z_PAD_M),
        ] {
            if d.abs() < 1e-300 {
                if o < lo || o > hi {
                    return None;
                }
            } else {
                let (a, b) = ((lo - o) / d, (hi - o) / d);
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
        }
        if t0 > t1 {
            return None;
        }
        // A nudge of 1e-7 cells along the ray decides which cell a boundary point is in.
        let nudge = (1e-7 / dx.abs().max(dy.abs()).max(1e-300)).min(1e-6);
        let (inv_dx, inv_dy) = (1.0 / dx, 1.0 / dy);
        let top = self.mips.len() - 1;
        // A ray that starts close above the surface (a shadow ray) would only descend from the
        // top level to its first cell: start low instead and let the skips climb.
        let start = origin + direction * t0;
        let clearance = start.z - self.height(start.x, start.y);
        let mut level = if clearance < 16.0 * self.cell { 0 } else { top };
        let mut t = t0;
        for _ in 0..MAX_TRAVERSAL_STEPS {
            if t > t1 {
                return None;
            }
            let mip = &self.mips[level];
            let s = (1u64 << level) as f64;
            let inv_s = 1.0 / s;
            let tp = t + nudge;
            let ix = (fast_floor((ox + tp * dx) * inv_s).max(0.0) as usize).min(mip.width - 1);
            let iy = (fast_floor((oy + tp * dy) * inv_s).max(0.0) as usize).min(mip.height - 1);
            let tx = if dx > 0.0 {
                ((ix as f64 + 1.0) * s - ox) * inv_dx
            } else if dx < 0.0 {
                (ix as f64 * s - ox) * inv_dx
            } else {
                f64::INFINITY
            };
            let ty = if dy > 0.0 {
                ((iy as f64 + 1.0) * s - oy) * inv_dy
            } else if dy < 0.0 {
                (iy as f64 * s - oy) * inv_dy
            } else {
                f64::INFINITY
            };
            let t_exit = tx.min(ty).min(t1);
            let z_low = (oz + t * dz).min(oz + t_exit * dz);
            if z_low > f64::from(mip.max[iy * mip.width + ix]) {
                t = t_exit.max(t + nudge);
                level = (level + 1).min(top);
                continue;
            }
            if level == 0 {
                if let Some(th) = self.cell_root(ix, iy, ox, oy, oz, dx, dy, dz, t, t_exit) {
                    return Some(Hit {
                        t: th,
                        point: origin + direction * th,
                    });
                }
                t = t_exit.max(t + nudge);
                level = (level + 1).min(top);
                continue;
            }
            level -= 1;
        }
        None
    }

    /// The smallest t in [ta, tb] where the ray meets the bilinear patch of cell (i, j).
    #[allow(clippy::too_many_arguments)]
    fn cell_root(
        &self,
        i: usize,
        j: usize,
        ox: f64,
        oy: f64,
        oz: f64,
        dx: f64,
        dy: f64,
        dz: f64,
        ta: f64,
        tb: f64,
    ) -> Option<f64> {
        let h00 = self.vertex(i, j);
        let h10 = self.vertex(i + 1, j);
        let h01 = self.vertex(i, j + 1);
        let h11 = self.vertex(i + 1, j + 1);
        // Local coordinates relative to ta: u = u0 + du·s, v = v0 + dv·s, s = t − ta.
        let u0 = ox + ta * dx - i as f64;
        let v0 = oy + ta * dy - j as f64;
        let z0 = oz + ta * dz;
        let (a1, a2, a3) = (h10 - h00, h01 - h00, h00 - h10 - h01 + h11);
        // f(s) = z(s) − h(s) = c + b s + a s².
        let c = z0 - (h00 + a1 * u0 + a2 * v0 + a3 * u0 * v0);
        let b = dz - (a1 * dx + a2 * dy + a3 * (u0 * dy + v0 * dx));
        let a = -a3 * dx * dy;
        let len = tb - ta;
        if c <= 0.0 {
            // Starts on or under the surface (a ray grazing a cell edge): hit at once.
            return Some(ta);
        }
        let mut best: Option<f64> = None;
        let mut consider = |s: f64| {
            if (0.0..=len).contains(&s) && best.is_none_or(|b| s < b) {
                best = Some(s);
            }
        };
        if a.abs() < 1e-14 * (b.abs() + c.abs()).max(1e-300) {
            if b.abs() > 0.0 {
                consider(-c / b);
            }
        } else {
            let disc = b * b - 4.0 * a * c;
            if disc >= 0.0 {
                let sq = disc.sqrt();
                // Numerically stable roots.
                let q = -0.5 * (b + b.signum() * sq);
                if q != 0.0 {
                    consider(q / a);
                    consider(c / q);
                }
            }
        }
        best.map(|s| ta + s)
    }

    /// Whether the straight segment from `a` to `b` passes above the surface (ends excluded by
    /// `margin_m` metres, so a point on the ground can see and be seen).
    pub fn segment_clear(&self, a: &Point3<f64>, b: &Point3<f64>, margin_m: f64) -> bool {
        let d = b - a;
        let len = d.norm();
        if len <= 2.0 * margin_m {
            return true;
        }
        let dir = d / len;
        self.intersect(a, &dir, margin_m, len - margin_m).is_none()
    }

    /// Heights sampled at cell centres of a north-up grid (row 0 at the largest y, DESIGN DEM
    /// convention): `x_min + (col + ½)·cell`, `y_max − (row + ½)·cell`. NaN outside the surface.
    pub fn sample_grid(
        &self,
        x_min: f64,
        y_min: f64,
        cell: f64,
        width: usize,
        height: usize,
    ) -> Vec<f32> {
        let y_max = y_min + height as f64 * cell;
        let mut out = Vec::with_capacity(width * height);
        for row in 0..height {
            let y = y_max - (row as f64 + 0.5) * cell;
            for col in 0..width {
                let x = x_min + (col as f64 + 0.5) * cell;
                out.push(if self.contains(x, y) {
                    self.height(x, y) as f32
                } else {
                    f32::NAN
                });
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bumpy() -> Heightfield {
        let (nx, ny) = (65, 49);
        let mut h = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (i as f64 * 0.1, j as f64 * 0.1);
                h.push(
                    (0.3 * (1.7 * x).sin() * (1.3 * y).cos() + 0.05 * ((i * 7 + j * 3) % 5) as f64)
                        as f32,
                );
            }
        }
        Heightfield::new(-3.2, -2.4, 0.1, nx, ny, h).unwrap()
    }

    #[test]
    fn mipmap_traversal_finds_the_same_hit_as_a_fine_march() {
        let hf = bumpy();
        let mut checked = 0;
        for k in 0..400 {
            let a = k as f64 * 0.0157;
            let origin = Point3::new(-3.0 + 0.01 * k as f64, -2.0, 1.2);
            let dir =
                Vector3::new(a.cos(), a.sin().abs() + 0.2, -0.05 - 0.002 * k as f64).normalize();
            let hit = hf.intersect(&origin, &dir, 0.0, 100.0);
            // Reference: march in tiny steps, then bisect.
            let mut t = 0.0;
            let mut reference = None;
            while t < 100.0 {
                let p = origin + dir * (t + 1e-4);
                if !hf.contains(p.x, p.y) {
                    break;
                }
                if p.z <= hf.height(p.x, p.y) {
                    let (mut lo, mut hi) = (t, t + 1e-4);
                    for _ in 0..60 {
                        let m = 0.5 * (lo + hi);
                        let q = origin + dir * m;
                        if q.z <= hf.height(q.x, q.y) {
                            hi = m
                        } else {
                            lo = m
                        }
                    }
                    reference = Some(hi);
                    break;
                }
                t += 1e-4;
            }
            match (hit, reference) {
                (Some(h), Some(r)) => {
                    assert!((h.t - r).abs() < 2e-4, "ray {k}: {} vs {r}", h.t);
                    assert!((h.point.z - hf.height(h.point.x, h.point.y)).abs() < 1e-9);
                    checked += 1;
                }
                (None, None) => {}
                (h, r) => panic!("ray {k}: traversal {h:?} vs march {r:?}"),
            }
        }
        assert!(checked > 150, "{checked}");
    }

    #[test]
    fn rejects_non_finite_heights() {
        assert!(Heightfield::new(0.0, 0.0, 1.0, 2, 2, vec![0.0, f32::NAN, 0.0, 0.0]).is_err());
        assert!(Heightfield::new(0.0, 0.0, 1.0, 2, 2, vec![0.0; 3]).is_err());
    }
}
