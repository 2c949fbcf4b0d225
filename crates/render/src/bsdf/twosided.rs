//! Two-sided adapter (`twosided`): makes one-sided reflection models reflect on both sides.
//!
//! | Parameter            | Type    | Meaning |
//! |----------------------|---------|---------|
//! | (nested BSDF)        | bsdf    | One nested BSDF used for both sides, or two: front then back (in document order) |
//! | `allow_transmission` | boolean | Permit nested BSDFs with transmission lobes (default false: refused) |
//!
//! With one nested BSDF, a query from the back (`wi.z < 0`) is answered by the nested model with
//! both directions mirrored through the surface (z negated). With two, the back one is used,
//! likewise mirrored, for `wi.z < 0`, and `wi.z = 0` is black.

use std::sync::Arc;

use crate::bsdf::{flags, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// The two-sided adapter.
#[derive(Clone, Debug)]
pub struct TwoSided {
    /// The front BSDF.
    pub front: Arc<Bsdf>,
    /// The back BSDF, if distinct from the front one.
    pub back: Option<Arc<Bsdf>>,
}

#[inline]
fn flip(v: Vec3) -> Vec3 {
    Vec3::new(v.x, v.y, -v.z)
}

impl TwoSided {
    /// From `<bsdf type="twosided">` with its nested BSDFs.
    pub fn from_props(props: &Properties) -> Result<TwoSided> {
        let nested = props.bsdfs();
        let allow_transmission = props.bool("allow_transmission", false)?;
        let (front, back) = match nested.len() {
            0 => return Err(props.plugin_error("a nested one-sided material is required")),
            1 => (nested[0].clone(), None),
            2 => (nested[0].clone(), Some(nested[1].clone())),
            _ => return Err(props.plugin_error("at most two nested BSDFs can be specified")),
        };
        let t = TwoSided { front, back };
        let transmission = flags::DIFFUSE_TRANSMISSION | flags::GLOSSY_TRANSMISSION | flags::DELTA_TRANSMISSION;
        if !allow_transmission && t.flags() & transmission != 0 {
            return Err(props.plugin_error("only materials without a transmission component can be nested"));
        }
        Ok(t)
    }

    /// Union of the nested flags, without `FRONT_SIDE` (both sides now reflect).
    pub fn flags(&self) -> u32 {
        let f = self.front.flags() | self.back.as_ref().map_or(0, |b| b.flags());
        f & !flags::FRONT_SIDE
    }

    /// Sample the side `wi` is on.
    pub fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        match &self.back {
            None => {
                let mut s = self.front.sample(mode, uv, Vec3::new(wi.x, wi.y, wi.z.abs()), u1, u2)?;
                if wi.z < 0.0 {
                    s.wo.z = -s.wo.z;
                }
                Some(s)
            }
            Some(back) => {
                if wi.z > 0.0 {
                    self.front.sample(mode, uv, wi, u1, u2)
                } else if wi.z < 0.0 {
                    let mut s = back.sample(mode, uv, flip(wi), u1, u2)?;
                    s.wo = flip(s.wo);
                    Some(s)
                } else {
                    None
                }
            }
        }
    }

    /// f·|cos θo| of the side `wi` is on.
    pub fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        match self.side(wi, wo) {
            Some((b, wi, wo)) => b.eval(mode, uv, wi, wo),
            None => Rgb::ZERO,
        }
    }

    /// Density of `sample`.
    pub fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        match self.side(wi, wo) {
            Some((b, wi, wo)) => b.pdf(mode, uv, wi, wo),
            None => 0.0,
        }
    }

    /// `eval` and `pdf` together.
    pub fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        match self.side(wi, wo) {
            Some((b, wi, wo)) => b.eval_pdf(mode, uv, wi, wo),
            None => (Rgb::ZERO, 0.0),
        }
    }

    /// The nested BSDF answering a query and the directions to give it.
    #[inline]
    fn side(&self, wi: Vec3, wo: Vec3) -> Option<(&Bsdf, Vec3, Vec3)> {
        match &self.back {
            None => {
                // wo.z takes the sign relative to wi's side; wi is moved to the front.
                let wo = Vec3::new(wo.x, wo.y, if wi.z < 0.0 { -wo.z } else { wo.z });
                Some((&self.front, Vec3::new(wi.x, wi.y, wi.z.abs()), wo))
            }
            Some(back) => {
                if wi.z > 0.0 {
                    Some((&self.front, wi, wo))
                } else if wi.z < 0.0 {
                    Some((back, flip(wi), flip(wo)))
                } else {
                    None
                }
            }
        }
    }
}

impl BsdfModel for TwoSided {
    #[inline]
    fn flags(&self) -> u32 {
        TwoSided::flags(self)
    }
    #[inline]
    fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        TwoSided::sample(self, mode, uv, wi, u1, u2)
    }
    #[inline]
    fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        TwoSided::eval(self, mode, uv, wi, wo)
    }
    #[inline]
    fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        TwoSided::pdf(self, mode, uv, wi, wo)
    }
    #[inline]
    fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        TwoSided::eval_pdf(self, mode, uv, wi, wo)
    }
    fn sides(&self) -> Sides<'_> {
        match &self.back {
            Some(back) => Sides::Distinct(&self.front, back),
            None => Sides::Mirrored(&self.front),
        }
    }
    #[inline]
    fn specular_roughness(&self, uv: Vec2, wi: Vec3) -> f32 {
        match (&self.back, wi.z < 0.0) {
            (Some(back), true) => back.specular_roughness(uv, -wi),
            _ => self.front.specular_roughness(uv, wi),
        }
    }
    fn anisotropic(&self) -> bool {
        self.front.anisotropic()
    }
    fn textured_roughness(&self) -> Option<&Texture> {
        // The lobe tables ask each side's BSDF (`sides`).
        None
    }
    fn with_roughness(&self, side: usize, alpha: f32) -> Bsdf {
        // Without a distinct back, the front serves both sides.
        match (side, &self.back) {
            (1, Some(back)) => {
                TwoSided { front: self.front.clone(), back: Some(Arc::new(back.with_roughness(0, alpha))) }.into()
            }
            (_, back) => TwoSided { front: Arc::new(self.front.with_roughness(0, alpha)), back: back.clone() }.into(),
        }
    }
}
