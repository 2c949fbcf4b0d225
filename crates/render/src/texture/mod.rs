//! Textures (`bitmap`, `checkerboard`) and constant colours, looked up by surface uv.
//!
//! INTERFACE CONTRACT — the signatures below are used by properties, BSDFs and emitters.

use std::sync::Arc;

use crate::error::Result;
use crate::math::Vec2;
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;

/// A texture: constant, or shared image data.
#[derive(Clone, Debug)]
pub enum Texture {
    /// A constant colour.
    Constant(Rgb),
    /// Placeholder for image-backed textures.
    Shared(Arc<()>),
}

impl Texture {
    /// A constant texture.
    pub fn constant(c: Rgb) -> Texture {
        Texture::Constant(c)
    }

    /// Build from a `<texture type="...">` element (file names relative to `props.location`'s file).
    pub fn from_props(props: &Properties) -> Result<Texture> {
        Err(props.plugin_error("textures are not implemented yet"))
    }

    /// The colour at `uv`.
    pub fn eval(&self, _uv: Vec2) -> Rgb {
        match self {
            Texture::Constant(c) => *c,
            Texture::Shared(_) => Rgb::ZERO,
        }
    }

    /// A scalar at `uv` (Mitsuba's `eval_1`: the mean of the channels for colour data).
    pub fn eval_1(&self, uv: Vec2) -> f32 {
        let c = self.eval(uv);
        (c.x + c.y + c.z) / 3.0
    }

    /// The mean colour over the uv square (for light power estimates).
    pub fn mean(&self) -> Rgb {
        match self {
            Texture::Constant(c) => *c,
            Texture::Shared(_) => Rgb::ZERO,
        }
    }

    /// True for a constant texture.
    pub fn is_constant(&self) -> bool {
        matches!(self, Texture::Constant(_))
    }
}
