//! The complete guided sampling routine at one path vertex: one-sample MIS (balance heuristic)
//! of BSDF sampling and guide sampling, with the density the integrator divides by.
//!
//! With probability `bsdf_fraction` = c the BSDF samples the direction, otherwise the guide: the
//! learnt incident-radiance mixture of the vertex's record (`vorba`) or its product with the
//! BSDF's lobe mixture (`product`). Either way a non-delta direction ω has the density
//! `c·p_bsdf(ω) + (1 − c)·p_guide(ω)` and the weight `f·|cos|/that`. A delta lobe chosen by the BSDF
//! has weight `bs.weight / c`: the guide never produces that direction, so its share of the
//! one-sample estimator is the BSDF's alone (Vorba's `GuidedBRDF`). Guide samples that leave the
//! chart count as failed samples (zero contribution), and the guide densities are those of the
//! untruncated mixtures, so the estimator stays unbiased.
//!
//! What a vertex costs is what decides whether guiding wins at equal time, so the routine does
//! the least it can: one BSDF evaluation per direction (a BSDF sample's f·|cos| is its weight
//! times its density), no guide density where the MIS weight does not need one (a delta light,
//! or f = 0), and the frozen guides in their render-time form ([`guiding::distribution`]): for
//! `product`, the pair terms of the product, whose density is L·F/M and which are sampled by
//! picking a pair and drawing from its Gaussian, instead of forming every product component.

use guiding::sdtree::DTree;
use guiding::{Gmm, GuideMixture, LambertDisk, LobeMixture, ProductTerms};

use crate::bsdf::{flags, Bsdf, TransportMode};
use crate::geometry::SurfaceInteraction;
use crate::integrator::trace::{Scatter, ScatterSample};
use crate::math::{Frame, Vec2, Vec3};
use crate::sampler::Sampler;
use crate::spectrum::Rgb;

/// What guides a vertex: a mixture in a chart of its own frame (z = the record's normal), or a
/// quadtree over the world sphere.
#[derive(Clone, Copy, Debug)]
pub enum Guide<'a> {
    /// No guide: BSDF sampling alone.
    None,
    /// A record's incident-radiance mixture as training learns it (the photons and importons of
    /// Vorba et al. 2014's passes, guided by the other field).
    Radiance {
        /// The chart's frame (world).
        frame: Frame,
        /// The mixture in the Lambert disk of `frame`.
        mixture: &'a Gmm,
    },
    /// A frozen record's incident-radiance mixture (`vorba`).
    Learnt {
        /// The chart's frame (world).
        frame: Frame,
        /// The mixture in the Lambert disk of `frame`.
        mixture: &'a GuideMixture<{ guiding::MAX_COMPONENTS }>,
    },
    /// A frozen record's reduced incident-radiance mixture (`product` at diffuse vertices: f is
    /// constant there, so this is the product).
    Reduced {
        /// The chart's frame (world).
        frame: Frame,
        /// The mixture in the Lambert disk of `frame`.
        mixture: &'a GuideMixture<4>,
    },
    /// The product of the reduced radiance mixture and the BSDF lobe (Herholz et al. 2016).
    Product {
        /// The chart's frame (world).
        frame: Frame,
        /// The reduced radiance mixture in the Lambert disk of `frame`.
        radiance: &'a GuideMixture<4>,
        /// The lobe-table bin's mixture (rotated into the chart by `terms`).
        lobe: &'a LobeMixture,
        /// The product's terms.
        terms: &'a ProductTerms,
    },
    /// A quadtree over the world sphere (`ppg`, Müller et al. 2017): no frame, world directions.
    Tree {
        /// The leaf's sampling tree.
        tree: &'a DTree,
    },
}

impl Guide<'_> {
    /// Whether there is a guide distribution.
    #[inline]
    pub fn is_some(&self) -> bool {
        !matches!(self, Guide::None)
    }

    /// Density per unit solid angle of [`Guide::sample`] at the world direction `d`.
    #[inline]
    pub fn pdf(&self, d: Vec3) -> f32 {
        match self {
            Guide::None => 0.0,
            Guide::Radiance { frame, mixture } => mixture.pdf_dir(&LambertDisk, frame.to_local(d).to_array()),
            Guide::Learnt { frame, mixture } => mixture.pdf_dir(frame.to_local(d).to_array()),
            Guide::Reduced { frame, mixture } => mixture.pdf_dir(frame.to_local(d).to_array()),
            Guide::Product { frame, radiance, lobe, terms } => {
                terms.pdf_dir(radiance, lobe, frame.to_local(d).to_array())
            }
            Guide::Tree { tree } => tree.pdf(d.to_array()),
        }
    }

    /// [`Guide::sample`] with the guide's density at the direction when it comes for free
    /// (the quadtree's descent), else `None` for it.
    #[inline]
    pub fn sample_with_pdf(&self, u: [f32; 3]) -> Option<(Vec3, Option<f32>)> {
        match self {
            Guide::Tree { tree } => {
                let (d, pdf) = tree.sample_with_pdf(u);
                let d = Vec3::from(d);
                d.is_finite().then_some((d, Some(pdf)))
            }
            _ => self.sample(u).map(|d| (d, None)),
        }
    }

    /// A world direction from the guide, or `None` (no guide, or a sample outside the chart).
    #[inline]
    pub fn sample(&self, u: [f32; 3]) -> Option<Vec3> {
        let (frame, local) = match self {
            Guide::None => return None,
            Guide::Tree { tree } => {
                let d = Vec3::from(tree.sample(u));
                return d.is_finite().then_some(d);
            }
            Guide::Radiance { frame, mixture } => (frame, mixture.sample_dir(&LambertDisk, u)?),
            Guide::Learnt { frame, mixture } => (frame, mixture.sample_dir(u)?),
            Guide::Reduced { frame, mixture } => (frame, mixture.sample_dir(u)?),
            Guide::Product { frame, radiance, lobe, terms } => (frame, terms.sample_dir(radiance, lobe, u)?),
        };
        let d = frame.to_world(Vec3::from(local));
        d.is_finite().then_some(d)
    }
}

/// The guided BSDF of one vertex.
pub struct GuidedBsdf<'a> {
    /// The material.
    pub bsdf: &'a Bsdf,
    /// Radiance (camera paths, importons) or importance (photons).
    pub mode: TransportMode,
    /// Surface uv.
    pub uv: Vec2,
    /// The shading frame (world).
    pub shading: Frame,
    /// Direction towards the previous vertex, in the shading frame.
    pub wi: Vec3,
    /// The guide.
    pub guide: Guide<'a>,
    /// Probability c of BSDF sampling when there is a guide.
    pub bsdf_fraction: f32,
}

impl<'a> GuidedBsdf<'a> {
    /// The guided BSDF of `bsdf` at `si`, in transport `mode`.
    #[inline]
    pub fn at(
        si: &SurfaceInteraction,
        bsdf: &'a Bsdf,
        mode: TransportMode,
        guide: Guide<'a>,
        bsdf_fraction: f32,
    ) -> Self {
        GuidedBsdf { bsdf, mode, uv: si.uv, shading: si.sh, wi: si.wi, guide, bsdf_fraction }
    }

    /// The probability c of choosing BSDF sampling at this vertex: `bsdf_fraction` with a
    /// guide, 1 without one.
    #[inline]
    fn bsdf_probability(&self) -> f32 {
        if self.guide.is_some() {
            self.bsdf_fraction
        } else {
            1.0
        }
    }

    /// Sample a direction: `u_sel` chooses the strategy, `u1, u2` feed it. One BSDF evaluation
    /// per direction: a BSDF sample's f·|cos| is its weight times its density.
    pub fn sample(&self, u_sel: f32, u1: f32, u2: Vec2) -> Option<ScatterSample> {
        let c = self.bsdf_probability();
        if u_sel < c {
            let bs = self.bsdf.sample(self.mode, self.uv, self.wi, u1, u2)?;
            let d = self.shading.to_world(bs.wo);
            if bs.lobe & flags::DELTA != 0 {
                return Some(ScatterSample {
                    d,
                    wo: bs.wo,
                    weight: bs.weight / c,
                    pdf: bs.pdf * c,
                    eta: bs.eta,
                    delta: true,
                });
            }
            if c >= 1.0 {
                return Some(ScatterSample { d, wo: bs.wo, weight: bs.weight, pdf: bs.pdf, eta: bs.eta, delta: false });
            }
            // f/(c·p_bsdf + (1 − c)·p_guide) = weight·p_bsdf/that, at most weight/c.
            let pdf = c * bs.pdf + (1.0 - c) * self.guide.pdf(d);
            if !(pdf > 0.0) || !pdf.is_finite() {
                return None;
            }
            let weight = bs.weight * (bs.pdf / pdf);
            (crate::spectrum::is_finite(weight) && weight != Rgb::ZERO).then_some(ScatterSample {
                d,
                wo: bs.wo,
                weight,
                pdf,
                eta: bs.eta,
                delta: false,
            })
        } else {
            let (d, guide_pdf) = self.guide.sample_with_pdf([u1, u2.x, u2.y])?;
            let wo = self.shading.to_local(d);
            let (f, bsdf_pdf) = self.bsdf.eval_pdf(self.mode, self.uv, self.wi, wo);
            if f == Rgb::ZERO {
                return None;
            }
            let pdf = c * bsdf_pdf + (1.0 - c) * guide_pdf.unwrap_or_else(|| self.guide.pdf(d));
            if !(pdf > 0.0) || !pdf.is_finite() {
                return None;
            }
            let weight = f / pdf;
            // η only steers Russian roulette (any value keeps it unbiased). The mixture guides
            // cover wi's hemisphere and guide no transmissive material, so their directions are
            // reflections: 1. (`ppg`'s quadtree spans the sphere; a transmitted direction it
            // proposes gets 1 too, which only changes the survival probability.)
            crate::spectrum::is_finite(weight).then_some(ScatterSample { d, wo, weight, pdf, eta: 1.0, delta: false })
        }
    }

    /// f·|cos| and the combined density of [`GuidedBsdf::sample`] at the world direction `d`
    /// (non-delta part). The guide's density is only evaluated when `need_pdf` and f ≠ 0 (the
    /// density is then unused: a delta light's MIS weight is 1, a zero f contributes nothing).
    #[inline]
    pub fn eval_pdf_if(&self, d: Vec3, need_pdf: bool) -> (Rgb, f32) {
        let wo = self.shading.to_local(d);
        let (f, bsdf_pdf) = self.bsdf.eval_pdf(self.mode, self.uv, self.wi, wo);
        let c = self.bsdf_probability();
        if c >= 1.0 || !need_pdf || f == Rgb::ZERO {
            return (f, bsdf_pdf);
        }
        (f, c * bsdf_pdf + (1.0 - c) * self.guide.pdf(d))
    }

    /// f·|cos| and the combined density of [`GuidedBsdf::sample`] at the world direction `d`
    /// (non-delta part).
    pub fn eval_pdf(&self, d: Vec3) -> (Rgb, f32) {
        self.eval_pdf_if(d, true)
    }

    /// The combined density at the world direction `d`.
    pub fn pdf(&self, d: Vec3) -> f32 {
        let wo = self.shading.to_local(d);
        let bsdf_pdf = self.bsdf.pdf(self.mode, self.uv, self.wi, wo);
        let c = self.bsdf_probability();
        if c >= 1.0 {
            bsdf_pdf
        } else {
            c * bsdf_pdf + (1.0 - c) * self.guide.pdf(d)
        }
    }
}

impl Scatter for GuidedBsdf<'_> {
    type Note = ();

    #[inline(always)]
    fn eval_pdf(&self, _si: &SurfaceInteraction, d: Vec3, need_pdf: bool) -> (Rgb, f32) {
        self.eval_pdf_if(d, need_pdf)
    }

    #[inline(always)]
    fn sample(&self, _si: &SurfaceInteraction, sampler: &mut Sampler) -> Option<(ScatterSample, ())> {
        let u_strategy = sampler.next_1d();
        let u1 = sampler.next_1d();
        let u2 = sampler.next_2d();
        GuidedBsdf::sample(self, u_strategy, u1, u2).map(|s| (s, ()))
    }
}
