//! Textures (`bitmap`, `checkerboard`) and constant colours, looked up by surface uv.
//!
//! INTERFACE CONTRACT — the signatures below are used by properties, BSDFs and emitters.
//!
//! Image files are read by [`image_io`] ([`load_rgb_image`]), which the environment emitter uses
//! too.

pub mod bitmap;
pub mod checkerboard;
pub mod image_io;

use std::sync::Arc;

pub use bitmap::{BitmapTexture, FilterType, WrapMode};
pub use checkerboard::Checkerboard;
pub use image_io::{load_image, load_rgb_image, RgbImage};

use crate::error::Result;
use crate::math::{Mat4, Vec2};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;

/// A texture: constant, or shared image data.
#[derive(Clone, Debug)]
pub enum Texture {
    /// A constant colour.
    Constant(Rgb),
    /// An image (`bitmap`).
    Bitmap(Arc<BitmapTexture>),
    /// A `checkerboard`.
    Checkerboard(Arc<Checkerboard>),
}

impl Texture {
    /// A constant texture.
    pub fn constant(c: Rgb) -> Texture {
        Texture::Constant(c)
    }

    /// Build from a `<texture type="...">` element (file names relative to `props.location`'s file).
    pub fn from_props(props: &Properties) -> Result<Texture> {
        match props.plugin.as_str() {
            "bitmap" => Ok(Texture::Bitmap(Arc::new(BitmapTexture::from_props(props)?))),
            "checkerboard" => Ok(Texture::Checkerboard(Arc::new(Checkerboard::from_props(props)?))),
            other => {
                Err(props
                    .plugin_error(format!("unsupported texture type \"{other}\" (supported: bitmap, checkerboard)")))
            }
        }
    }

    /// The colour at `uv`.
    pub fn eval(&self, uv: Vec2) -> Rgb {
        match self {
            Texture::Constant(c) => *c,
            Texture::Bitmap(b) => b.eval(uv),
            Texture::Checkerboard(c) => c.eval(uv),
        }
    }

    /// A scalar at `uv` (Mitsuba's `eval_1`): the mean of the channels for a constant colour, the
    /// luminance (or the grey value) for a bitmap, and Mitsuba's own rule for the checkerboard.
    pub fn eval_1(&self, uv: Vec2) -> f32 {
        match self {
            Texture::Constant(c) => (c.x + c.y + c.z) / 3.0,
            Texture::Bitmap(b) => b.eval_1(uv),
            Texture::Checkerboard(c) => c.eval_1(uv),
        }
    }

    /// The smallest and largest value [`Texture::eval_1`] can return (the range of the
    /// texels; filtering interpolates between them).
    pub fn range_1(&self) -> (f32, f32) {
        match self {
            Texture::Constant(_) => {
                let v = self.eval_1(Vec2::ZERO);
                (v, v)
            }
            Texture::Bitmap(b) => b.range_1(),
            Texture::Checkerboard(c) => c.range_1(),
        }
    }

    /// The mean colour over the uv square (for light power estimates).
    pub fn mean(&self) -> Rgb {
        match self {
            Texture::Constant(c) => *c,
            Texture::Bitmap(b) => b.mean(),
            Texture::Checkerboard(c) => c.mean(),
        }
    }

    /// True for a constant texture.
    pub fn is_constant(&self) -> bool {
        matches!(self, Texture::Constant(_))
    }
}

/// An affine map of uv coordinates (Mitsuba's `to_uv`, a 3×3 homogeneous transform).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UvTransform {
    /// Row-major 2×3 matrix: `u' = m[0]·u + m[1]·v + m[2]`, `v' = m[3]·u + m[4]·v + m[5]`.
    pub m: [f32; 6],
}

impl UvTransform {
    /// The identity.
    pub const IDENTITY: UvTransform = UvTransform { m: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0] };

    /// From a 4×4 transform as the XML gives it: the upper-left 2×2 block and the first two
    /// entries of the translation column (Mitsuba's `Transform4f → Transform3f` extraction).
    pub fn from_mat4(m: &Mat4) -> UvTransform {
        UvTransform { m: [m.x_axis.x, m.y_axis.x, m.w_axis.x, m.x_axis.y, m.y_axis.y, m.w_axis.y] }
    }

    /// Apply to `uv`.
    #[inline]
    pub fn apply(&self, uv: Vec2) -> Vec2 {
        if *self == UvTransform::IDENTITY {
            return uv;
        }
        let m = &self.m;
        Vec2::new(m[0] * uv.x + m[1] * uv.y + m[2], m[3] * uv.x + m[4] * uv.y + m[5])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Location;
    use crate::math::Vec3;

    #[test]
    fn constant_texture_and_unknown_plugins() {
        let t = Texture::constant(Rgb::new(0.3, 0.6, 0.9));
        assert!(t.is_constant());
        assert_eq!(t.eval(Vec2::new(5.0, -2.0)), Rgb::new(0.3, 0.6, 0.9));
        assert!((t.eval_1(Vec2::ZERO) - 0.6).abs() < 1e-6);
        assert_eq!(t.mean(), Rgb::new(0.3, 0.6, 0.9));
        let p = Properties::new("noise", Location::new("x.xml", Some(3)));
        let e = Texture::from_props(&p).unwrap_err().to_string();
        assert!(e.contains("noise") && e.contains("x.xml:3"), "{e}");
    }

    #[test]
    fn uv_transform_from_mat4() {
        let m = Mat4::from_translation(Vec3::new(0.25, -1.0, 7.0))
            * Mat4::from_rotation_z(std::f32::consts::FRAC_PI_2)
            * Mat4::from_scale(Vec3::new(2.0, 3.0, 5.0));
        let t = UvTransform::from_mat4(&m);
        // (u, v) → scale (2u, 3v) → rotate 90° (−3v, 2u) → translate (−3v + 0.25, 2u − 1).
        let p = t.apply(Vec2::new(0.5, 0.25));
        assert!((p - Vec2::new(-0.75 + 0.25, 1.0 - 1.0)).length() < 1e-6, "{p:?}");
        assert_eq!(UvTransform::from_mat4(&Mat4::IDENTITY), UvTransform::IDENTITY);
    }
}
