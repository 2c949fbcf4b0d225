//! The grids of directions the inspector pictures distributions on, in a local frame
//! (z = the vertex's normal).

use std::f32::consts::{PI, SQRT_2};

use guiding::{Chart, LambertDisk};

use crate::math::Vec3;

/// A picture of the sphere of directions, row 0 at the top.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// The equal-area Lambert disk of the upper hemisphere (`size`×`size` pixels, every pixel
    /// inside the disk the same solid angle; the chart the mixtures live in): the normal at the
    /// centre, the horizon on the rim, local +x to the right and +y up.
    Disk {
        /// Pixels per side.
        size: u32,
    },
    /// The whole sphere in latitude-longitude: rows are polar angle θ from the normal (top row)
    /// to the opposite pole (bottom row), columns azimuth φ from 0 to 2π about the normal.
    LatLong {
        /// Columns (φ).
        width: u32,
        /// Rows (θ).
        height: u32,
    },
}

impl View {
    /// Short name for files and tables (`disk`, `latlong`).
    pub fn name(&self) -> &'static str {
        match self {
            View::Disk { .. } => "disk",
            View::LatLong { .. } => "latlong",
        }
    }

    /// Columns.
    pub fn width(&self) -> u32 {
        match *self {
            View::Disk { size } => size,
            View::LatLong { width, .. } => width,
        }
    }

    /// Rows.
    pub fn height(&self) -> u32 {
        match *self {
            View::Disk { size } => size,
            View::LatLong { height, .. } => height,
        }
    }

    /// Pixels.
    pub fn len(&self) -> usize {
        self.width() as usize * self.height() as usize
    }

    /// Whether the view has no pixel.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether pixel (x, y) pictures directions (disk corners do not).
    pub fn inside(&self, x: u32, y: u32) -> bool {
        self.direction(x, y, 0.5, 0.5).is_some()
    }

    /// The local direction at offset (u, v) ∈ [0, 1)² inside pixel (x, y); `None` outside the
    /// domain (around the disk).
    pub fn direction(&self, x: u32, y: u32, u: f32, v: f32) -> Option<Vec3> {
        match *self {
            View::Disk { size } => {
                let s = size as f32;
                let px = ((x as f32 + u) / s * 2.0 - 1.0) * SQRT_2;
                let py = (1.0 - (y as f32 + v) / s * 2.0) * SQRT_2;
                LambertDisk.to_dir([px, py]).map(Vec3::from)
            }
            View::LatLong { width, height } => {
                let theta = (y as f32 + v) / height as f32 * PI;
                let phi = (x as f32 + u) / width as f32 * 2.0 * PI;
                let (st, ct) = theta.sin_cos();
                let (sp, cp) = phi.sin_cos();
                Some(Vec3::new(st * cp, st * sp, ct))
            }
        }
    }

    /// The pixel picturing the local direction `d` (unit), if any.
    pub fn pixel_of(&self, d: Vec3) -> Option<(u32, u32)> {
        let clamp = |v: f32, n: u32| (v.max(0.0) as u32).min(n - 1);
        match *self {
            View::Disk { size } => {
                let p = LambertDisk.to_chart(d.to_array())?;
                let s = size as f32;
                let x = (p[0] / SQRT_2 + 1.0) * 0.5 * s;
                let y = (1.0 - p[1] / SQRT_2) * 0.5 * s;
                Some((clamp(x, size), clamp(y, size)))
            }
            View::LatLong { width, height } => {
                if !d.is_finite() {
                    return None;
                }
                let theta = d.z.clamp(-1.0, 1.0).acos();
                let phi = d.y.atan2(d.x).rem_euclid(2.0 * PI);
                Some((clamp(phi / (2.0 * PI) * width as f32, width), clamp(theta / PI * height as f32, height)))
            }
        }
    }

    /// Solid angle of pixel (x, y) in steradians (0 outside the domain). Disk pixels whose centre
    /// is inside count whole: the Lambert map has unit Jacobian, so each is (2√2/size)² sr.
    pub fn solid_angle(&self, x: u32, y: u32) -> f64 {
        match *self {
            View::Disk { size } => {
                if self.inside(x, y) {
                    (8.0 / (size as f64 * size as f64)) * (LambertDisk.jacobian() as f64)
                } else {
                    0.0
                }
            }
            View::LatLong { width, height } => {
                let t0 = y as f64 / height as f64 * std::f64::consts::PI;
                let t1 = (y + 1) as f64 / height as f64 * std::f64::consts::PI;
                2.0 * std::f64::consts::PI / width as f64 * (t0.cos() - t1.cos())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solid_angles_cover_the_domain() {
        let ll = View::LatLong { width: 40, height: 20 };
        let total: f64 = (0..20).flat_map(|y| (0..40).map(move |x| (x, y))).map(|(x, y)| ll.solid_angle(x, y)).sum();
        assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-9, "{total}");
        // The disk's inside pixels approximate the hemisphere's 2π (the rim's pixels are whole).
        let disk = View::Disk { size: 128 };
        let total: f64 =
            (0..128).flat_map(|y| (0..128).map(move |x| (x, y))).map(|(x, y)| disk.solid_angle(x, y)).sum();
        assert!((total / (2.0 * std::f64::consts::PI) - 1.0).abs() < 0.01, "{total}");
    }

    #[test]
    fn pixel_of_inverts_direction() {
        for view in [View::Disk { size: 33 }, View::LatLong { width: 48, height: 24 }] {
            for y in 0..view.height() {
                for x in 0..view.width() {
                    if let Some(d) = view.direction(x, y, 0.5, 0.5) {
                        assert!((d.length() - 1.0).abs() < 1e-5);
                        assert_eq!(view.pixel_of(d), Some((x, y)), "{view:?} at ({x}, {y})");
                    }
                }
            }
        }
        // Orientation: the disk's centre is the normal, its top row +y, the lat-long top row too.
        let d = View::Disk { size: 64 }.direction(32, 0, 0.0, 0.5).unwrap();
        assert!(d.y > 0.99, "{d:?}");
        assert!(View::LatLong { width: 8, height: 8 }.direction(3, 0, 0.5, 0.0).unwrap().z > 0.999);
        assert!(View::Disk { size: 64 }.direction(0, 0, 0.5, 0.5).is_none());
    }
}
