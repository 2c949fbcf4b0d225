//! Checkerboard texture (`checkerboard`), with Mitsuba 3's meaning.
//!
//! | Parameter | Type              | Meaning |
//! |-----------|-------------------|---------|
//! | `color0`  | texture or colour | Colour of the squares where both uv fractions are on the same side of ½. Default 0.4. |
//! | `color1`  | texture or colour | Colour of the other squares. Default 0.2. |
//! | `to_uv`   | transform         | Affine map applied to the surface uv before deciding the square (2×2 block + translation of a 4×4 matrix). Default identity, i.e. a 2×2 board over the uv square. |
//!
//! With `(u', v') = to_uv(uv)` and `mu = frac(u') > ½`, `mv = frac(v') > ½`, `eval` returns
//! `color0` where `mu == mv` and `color1` elsewhere; the nested textures are looked up at the
//! original uv. Mitsuba 3.9's `eval_1` uses the opposite assignment (`color0` where `mu != mv`);
//! `eval_1` reproduces that so that scalar uses (e.g. roughness) match Mitsuba's renders.
//! `mean` is the average of the two colours' means.

use super::{Texture, UvTransform};
use crate::error::Result;
use crate::math::Vec2;
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;

/// A two-colour checkerboard.
#[derive(Clone, Debug)]
pub struct Checkerboard {
    color0: Texture,
    color1: Texture,
    to_uv: UvTransform,
}

impl Checkerboard {
    /// A checkerboard of two textures.
    pub fn new(color0: Texture, color1: Texture, to_uv: UvTransform) -> Checkerboard {
        Checkerboard { color0, color1, to_uv }
    }

    /// Build from a `<texture type="checkerboard">` element.
    pub fn from_props(props: &Properties) -> Result<Checkerboard> {
        let color0 = props.texture("color0", Rgb::splat(0.4))?;
        let color1 = props.texture("color1", Rgb::splat(0.2))?;
        let to_uv = UvTransform::from_mat4(&props.transform("to_uv")?);
        Ok(Checkerboard { color0, color1, to_uv })
    }

    /// `(frac(u') > ½, frac(v') > ½)` of the transformed uv.
    #[inline]
    fn halves(&self, uv: Vec2) -> (bool, bool) {
        let p = self.to_uv.apply(uv);
        let f = p - p.floor();
        (f.x > 0.5, f.y > 0.5)
    }

    /// The colour at `uv`.
    pub fn eval(&self, uv: Vec2) -> Rgb {
        let (mu, mv) = self.halves(uv);
        if mu == mv {
            self.color0.eval(uv)
        } else {
            self.color1.eval(uv)
        }
    }

    /// A scalar at `uv`, with Mitsuba 3.9's (swapped) assignment of the two colours.
    pub fn eval_1(&self, uv: Vec2) -> f32 {
        let (mu, mv) = self.halves(uv);
        if mu != mv {
            self.color0.eval_1(uv)
        } else {
            self.color1.eval_1(uv)
        }
    }

    /// The smallest and largest value [`Checkerboard::eval_1`] can return.
    pub fn range_1(&self) -> (f32, f32) {
        let (a, b) = (self.color0.range_1(), self.color1.range_1());
        (a.0.min(b.0), a.1.max(b.1))
    }

    /// The average of the two colours' means.
    pub fn mean(&self) -> Rgb {
        0.5 * (self.color0.mean() + self.color1.mean())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Location;
    use crate::math::{Mat4, Vec3};
    use crate::scene::properties::Value;

    #[test]
    fn defaults_squares_and_eval_1_quirk() {
        let props = Properties::new("checkerboard", Location::new("s.xml", Some(1)));
        let t = Texture::from_props(&props).unwrap();
        props.check_unused().unwrap();
        assert!(!t.is_constant());
        let (c0, c1) = (Rgb::splat(0.4), Rgb::splat(0.2));
        assert_eq!(t.eval(Vec2::new(0.25, 0.25)), c0);
        assert_eq!(t.eval(Vec2::new(0.75, 0.75)), c0);
        assert_eq!(t.eval(Vec2::new(0.75, 0.25)), c1);
        assert_eq!(t.eval(Vec2::new(0.25, 0.75)), c1);
        // Periodic, also for negative uv: frac(−0.25) = 0.75.
        assert_eq!(t.eval(Vec2::new(-0.25, 0.25)), c1);
        assert_eq!(t.eval(Vec2::new(1.25, 2.75)), c1);
        // Exactly ½ belongs to the lower half.
        assert_eq!(t.eval(Vec2::new(0.5, 0.5)), c0);
        // eval_1 swaps the colours, as Mitsuba 3.9 does.
        assert_eq!(t.eval_1(Vec2::new(0.25, 0.25)), 0.2);
        assert_eq!(t.eval_1(Vec2::new(0.75, 0.25)), 0.4);
        assert!((t.mean() - Rgb::splat(0.3)).abs().max_element() < 1e-7);
    }

    #[test]
    fn colours_and_to_uv() {
        let mut props = Properties::new("checkerboard", Location::new("s.xml", Some(1)));
        props.set("color0", Value::Rgb(Rgb::new(1.0, 0.0, 0.0)), Some(2)).unwrap();
        props.set("color1", Value::Float(0.5), Some(3)).unwrap();
        props.set("to_uv", Value::Transform(Mat4::from_scale(Vec3::new(4.0, 4.0, 1.0))), Some(4)).unwrap();
        let t = Texture::from_props(&props).unwrap();
        props.check_unused().unwrap();
        // uv (0.2, 0.05) → (0.8, 0.2): mu = true, mv = false → color1.
        assert_eq!(t.eval(Vec2::new(0.2, 0.05)), Rgb::splat(0.5));
        // uv (0.2, 0.2) → (0.8, 0.8) → color0.
        assert_eq!(t.eval(Vec2::new(0.2, 0.2)), Rgb::new(1.0, 0.0, 0.0));
        // eval_1 of a constant colour is its channel mean (Mitsuba's srgb texture), swapped squares.
        assert!((t.eval_1(Vec2::new(0.2, 0.05)) - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(t.eval_1(Vec2::new(0.2, 0.2)), 0.5);
    }
}
