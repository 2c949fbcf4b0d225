//! Blended material (`blendbsdf`): a linear combination of two nested BSDFs.
//!
//! | Parameter     | Type             | Meaning |
//! |---------------|------------------|---------|
//! | `weight`      | float or texture | Blend weight w in [0, 1] (clamped): 0 gives the first nested BSDF, 1 the second (default 0.5) |
//! | (nested BSDF) | bsdf             | Exactly two, in document order |
//!
//! f = (1 − w) f₀ + w f₁. Sampling picks a component with probability 1 − w or w and reports the
//! mixture's density and weight (Mitsuba 3.9's), so MIS sees the density of the whole blend. A
//! delta lobe of a component is reported with its own probability times the component's
//! selection probability (Mitsuba adds the other component's smooth density to it; see the
//! module docs of `bsdf`).

use std::sync::Arc;

use crate::bsdf::{flags, Bsdf, BsdfModel, BsdfSample, Sides, TransportMode};
use crate::error::Result;
use crate::math::{Vec2, Vec3};
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// A blend of two BSDFs.
#[derive(Clone, Debug)]
pub struct BlendBsdf {
    /// The weight of the second component (texture, clamped to [0, 1] where read).
    pub weight: Texture,
    /// The components (w = 0 gives the first, w = 1 the second).
    pub bsdfs: [Arc<Bsdf>; 2],
}

impl BlendBsdf {
    /// From `<bsdf type="blendbsdf">` with its two nested BSDFs.
    pub fn from_props(props: &Properties) -> Result<BlendBsdf> {
        let nested = props.bsdfs();
        let weight = props.texture("weight", Rgb::splat(0.5))?;
        match <[Arc<Bsdf>; 2]>::try_from(nested) {
            Ok(bsdfs) => Ok(BlendBsdf { weight, bsdfs }),
            Err(n) => Err(props.plugin_error(format!("two nested BSDFs must be specified (found {})", n.len()))),
        }
    }

    /// The blend weight at `uv`, clamped to [0, 1] as in Mitsuba (NaN gives 0).
    #[inline]
    pub fn weight_at(&self, uv: Vec2) -> f32 {
        self.weight.eval_1(uv).clamp(0.0, 1.0).max(0.0)
    }
}

impl BsdfModel for BlendBsdf {
    fn flags(&self) -> u32 {
        self.bsdfs[0].flags() | self.bsdfs[1].flags()
    }

    fn sample(&self, mode: TransportMode, uv: Vec2, wi: Vec3, u1: f32, u2: Vec2) -> Option<BsdfSample> {
        let w = self.weight_at(uv);
        // The chosen component, its selection probability and u1 rescaled for its own choice.
        let (chosen, p_chosen, u1) = if u1 < w { (1, w, u1 / w) } else { (0, 1.0 - w, (u1 - w) / (1.0 - w)) };
        let mut s = self.bsdfs[chosen].sample(mode, uv, wi, u1.min(1.0 - f32::EPSILON / 2.0), u2)?;
        if s.lobe & flags::DELTA != 0 {
            s.pdf *= p_chosen;
            return Some(s);
        }
        // f·cos of the chosen component from its sample; the other one evaluated.
        let f_chosen = s.weight * s.pdf;
        let (f_other, pdf_other) = self.bsdfs[1 - chosen].eval_pdf(mode, uv, wi, s.wo);
        let p_other = 1.0 - p_chosen;
        let pdf = p_chosen * s.pdf + p_other * pdf_other;
        if !(pdf > 0.0) {
            return None;
        }
        s.weight = (f_chosen * p_chosen + f_other * p_other) / pdf;
        s.pdf = pdf;
        Some(s)
    }

    fn eval(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> Rgb {
        let w = self.weight_at(uv);
        self.bsdfs[0].eval(mode, uv, wi, wo) * (1.0 - w) + self.bsdfs[1].eval(mode, uv, wi, wo) * w
    }

    fn pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> f32 {
        let w = self.weight_at(uv);
        self.bsdfs[0].pdf(mode, uv, wi, wo) * (1.0 - w) + self.bsdfs[1].pdf(mode, uv, wi, wo) * w
    }

    fn eval_pdf(&self, mode: TransportMode, uv: Vec2, wi: Vec3, wo: Vec3) -> (Rgb, f32) {
        let w = self.weight_at(uv);
        let (f0, p0) = self.bsdfs[0].eval_pdf(mode, uv, wi, wo);
        let (f1, p1) = self.bsdfs[1].eval_pdf(mode, uv, wi, wo);
        (f0 * (1.0 - w) + f1 * w, p0 * (1.0 - w) + p1 * w)
    }

    // The table is fitted to the blend as a whole (its sampling is exact), one-sided: a blend of
    // two-sided components gets no back table (radiance-only guiding there).
    fn sides(&self) -> Sides<'_> {
        Sides::One
    }

    /// The components' roughness where their weight is positive: infinity if either present
    /// component has a diffuse part (guiding helps it), else the smaller one.
    fn specular_roughness(&self, uv: Vec2, wi: Vec3) -> f32 {
        let w = self.weight_at(uv);
        let present = [w < 1.0, w > 0.0];
        let (mut least, mut diffuse) = (f32::INFINITY, false);
        for (b, _) in self.bsdfs.iter().zip(present).filter(|(_, p)| *p) {
            let r = b.specular_roughness(uv, wi);
            diffuse |= r == f32::INFINITY;
            least = least.min(r);
        }
        if diffuse {
            f32::INFINITY
        } else {
            least
        }
    }

    fn anisotropic(&self) -> bool {
        self.bsdfs[0].anisotropic() || self.bsdfs[1].anisotropic()
    }

    // The weight varies too; one row, fitted at the table's uv.
    fn textured_roughness(&self) -> Option<&Texture> {
        None
    }

    fn with_roughness(&self, _side: usize, _alpha: f32) -> Bsdf {
        self.clone().into()
    }
}
