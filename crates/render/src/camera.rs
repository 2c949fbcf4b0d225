//! The `perspective` sensor with Mitsuba 3's conventions.
//!
//! Parameters: `fov` (degrees), `fov_axis` (`x`, `y`, `diagonal`, `smaller`, `larger`; default
//! `x`), `near_clip` (1e-2), `far_clip` (1e4), `to_world` (camera to world; the camera looks down
//! its local +z, local +x is image left, +y up), `principal_point_offset_x/y` (fractions of the
//! film size). `focal_length` (e.g. "50mm") is accepted instead of `fov`, as in Mitsuba.

use crate::error::Result;
use crate::geometry::Ray;
use crate::math::{Mat4, Vec2, Vec3};
use crate::scene::properties::Properties;

/// A pinhole camera.
#[derive(Clone, Debug)]
pub struct Camera {
    to_world: Mat4,
    origin: Vec3,
    /// tan(fov_x / 2).
    tan_half_x: f32,
    /// width / height.
    aspect: f32,
    near_clip: f32,
    far_clip: f32,
    offset: Vec2,
}

/// Mitsuba's `parse_fov`: the horizontal field of view in degrees.
fn fov_x_degrees(fov: f32, axis: &str, aspect: f32) -> Option<f32> {
    let to_deg = |r: f32| r.to_degrees();
    let half = (0.5 * fov.to_radians()).tan();
    Some(match axis {
        "x" => fov,
        "y" => to_deg(2.0 * (half * aspect).atan()),
        "diagonal" => {
            let diagonal = 2.0 * half;
            let width = diagonal / (1.0 + 1.0 / (aspect * aspect)).sqrt();
            to_deg(2.0 * (width * 0.5).atan())
        }
        "smaller" => {
            if aspect > 1.0 {
                to_deg(2.0 * (half * aspect).atan())
            } else {
                fov
            }
        }
        "larger" => {
            if aspect > 1.0 {
                fov
            } else {
                to_deg(2.0 * (half * aspect).atan())
            }
        }
        _ => return None,
    })
}

impl Camera {
    /// Build from a `<sensor type="perspective">` element for a film of `width`×`height`.
    pub fn from_props(props: &Properties, width: u32, height: u32) -> Result<Camera> {
        if props.plugin != "perspective" {
            return Err(props.plugin_error("only the 'perspective' sensor is supported"));
        }
        let aspect = width as f32 / height as f32;
        let axis = props.string("fov_axis", "x")?;
        let fov =
            match (props.float_opt("fov")?, props.string_opt("focal_length")?) {
                (Some(_), Some(_)) => return Err(props.plugin_error("give either 'fov' or 'focal_length', not both")),
                (Some(f), None) => f,
                (None, focal) => {
                    // Mitsuba: a 35 mm-equivalent focal length over the diagonal of a 36×24 mm film.
                    let s = focal.unwrap_or_else(|| "50mm".to_string());
                    let mm: f32 =
                        s.trim().trim_end_matches("mm").trim().parse().map_err(|_| {
                            props.error("focal_length", format!("cannot parse '{s}' (want e.g. \"50mm\")"))
                        })?;
                    if !(mm > 0.0) {
                        return Err(props.error("focal_length", "must be positive"));
                    }
                    let diagonal_mm = (36.0f32 * 36.0 + 24.0 * 24.0).sqrt();
                    let fov_diag = 2.0 * (diagonal_mm / (2.0 * mm)).atan().to_degrees();
                    fov_x_degrees(fov_diag, "diagonal", aspect).unwrap_or(fov_diag)
                }
            };
        if !(fov > 0.0 && fov < 180.0) {
            return Err(props.error("fov", format!("must be in (0, 180) degrees, got {fov}")));
        }
        let fov_x = fov_x_degrees(fov, &axis, aspect).ok_or_else(|| {
            props.error("fov_axis", format!("unknown axis '{axis}' (x, y, diagonal, smaller, larger)"))
        })?;
        let near_clip = props.float("near_clip", 1e-2)?;
        let far_clip = props.float("far_clip", 1e4)?;
        if !(near_clip > 0.0 && far_clip > near_clip) {
            return Err(props.plugin_error("need 0 < near_clip < far_clip"));
        }
        let to_world = props.transform("to_world")?;
        if !to_world.is_finite() || to_world.determinant() == 0.0 {
            return Err(props.error("to_world", "singular or non-finite transform"));
        }
        let offset =
            Vec2::new(props.float("principal_point_offset_x", 0.0)?, props.float("principal_point_offset_y", 0.0)?);
        Ok(Camera {
            to_world,
            origin: to_world.transform_point3(Vec3::ZERO),
            tan_half_x: (0.5 * fov_x.to_radians()).tan(),
            aspect,
            near_clip,
            far_clip,
            offset,
        })
    }

    /// A camera at `origin` looking at `target` (for tests and built-in scenes).
    pub fn look_at(origin: Vec3, target: Vec3, up: Vec3, fov_x: f32, width: u32, height: u32) -> Camera {
        let dir = (target - origin).normalize();
        let left = up.cross(dir).normalize();
        let new_up = dir.cross(left);
        let to_world = Mat4::from_cols(left.extend(0.0), new_up.extend(0.0), dir.extend(0.0), origin.extend(1.0));
        Camera {
            to_world,
            origin,
            tan_half_x: (0.5 * fov_x.to_radians()).tan(),
            aspect: width as f32 / height as f32,
            near_clip: 1e-2,
            far_clip: 1e4,
            offset: Vec2::ZERO,
        }
    }

    /// The primary ray through the film position `film` in [0,1]² (x right, y down).
    #[inline]
    pub fn generate_ray(&self, film: Vec2) -> Ray {
        let sx = film.x - self.offset.x;
        let sy = film.y - self.offset.y;
        // Mitsuba's camera_to_sample: local +x is image left, +y is image up.
        let x = (1.0 - 2.0 * sx) * self.tan_half_x;
        let y = (1.0 - 2.0 * sy) / self.aspect * self.tan_half_x;
        let d_local = Vec3::new(x, y, 1.0).normalize();
        let d = self.to_world.transform_vector3(d_local).normalize();
        let inv_z = 1.0 / d_local.z;
        let near_t = self.near_clip * inv_z;
        let o = self.origin + d * near_t;
        Ray { o, d, tmax: (self.far_clip - self.near_clip) * inv_z }
    }

    /// The film position in [0,1]² (x right, y down) at which the point `p` appears, the
    /// inverse of [`Camera::generate_ray`], with its distance along the view axis; `None` for a
    /// point behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(Vec2, f32)> {
        let local = self.to_world.inverse().transform_point3(p);
        if !(local.z > 0.0) || !local.is_finite() {
            return None;
        }
        let x = local.x / local.z / self.tan_half_x;
        let y = local.y / local.z * self.aspect / self.tan_half_x;
        Some((Vec2::new(0.5 * (1.0 - x) + self.offset.x, 0.5 * (1.0 - y) + self.offset.y), local.z))
    }

    /// Camera position.
    pub fn origin(&self) -> Vec3 {
        self.origin
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn project_inverts_generate_ray() {
        let mut cam = Camera::look_at(Vec3::new(1.0, 2.0, 3.0), Vec3::ZERO, Vec3::Y, 50.0, 64, 48);
        cam.offset = Vec2::new(0.1, -0.05);
        for &(fx, fy, t) in &[(0.5, 0.5, 1.0), (0.1, 0.9, 2.5), (0.93, 0.02, 0.3)] {
            let ray = cam.generate_ray(Vec2::new(fx, fy));
            let (f, _) = cam.project(ray.o + ray.d * t).unwrap();
            assert!((f.x - fx).abs() < 1e-4 && (f.y - fy).abs() < 1e-4, "{f:?} vs ({fx}, {fy})");
        }
        assert!(cam.project(cam.origin() - (Vec3::ZERO - cam.origin())).is_none());
    }

    #[test]
    fn fov_axes_agree_with_their_definitions() {
        // For aspect 2, the vertical half-angle tangent is half the horizontal one.
        let fx = fov_x_degrees(40.0, "y", 2.0).unwrap();
        let ty = (0.5 * 40.0f32.to_radians()).tan();
        let tx = (0.5 * fx.to_radians()).tan();
        assert!((tx / ty - 2.0).abs() < 1e-4);
        assert_eq!(fov_x_degrees(40.0, "smaller", 2.0), fov_x_degrees(40.0, "y", 2.0));
        assert_eq!(fov_x_degrees(40.0, "larger", 2.0), Some(40.0));
        // diagonal: tan of the half-diagonal angle equals the half-diagonal of the image plane.
        let fd = fov_x_degrees(60.0, "diagonal", 1.5).unwrap();
        let tx = (0.5 * fd.to_radians()).tan();
        let ty = tx / 1.5;
        assert!(((tx * tx + ty * ty).sqrt() - (30.0f32.to_radians()).tan()).abs() < 1e-4);
        assert!(fov_x_degrees(40.0, "z", 1.0).is_none());
    }

    #[test]
    fn image_corners_map_to_the_expected_sides() {
        let cam = Camera::look_at(Vec3::ZERO, Vec3::Z, Vec3::Y, 90.0, 100, 100);
        let center = cam.generate_ray(Vec2::new(0.5, 0.5));
        assert!((center.d - Vec3::Z).length() < 1e-5);
        // Left of the image is the camera's left: up × dir = Y × Z = +X.
        let left = cam.generate_ray(Vec2::new(0.0, 0.5));
        assert!(left.d.x > 0.0);
        let top = cam.generate_ray(Vec2::new(0.5, 0.0));
        assert!(top.d.y > 0.0);
        // 90° horizontal fov: the left edge is at 45°.
        assert!((left.d.x - left.d.z).abs() < 1e-5);
    }
}
