//! The learnt BSDF sampling fraction: PPG's `AdamOptimizer` (Kingma and Ba 2014) and
//! `DTreeWrapper::optimizeBsdfSamplingFraction`.
//!
//! The fraction is `logistic(θ)` of one trainable variable θ per S-tree leaf. Each record
//! contributes a one-sample estimate of the gradient of a loss between the normalised product
//! `radiance · f·cos` and the mixture density `m = frac·bsdf_pdf + (1 − frac)·dtree_pdf`:
//! `−(product / m)^k (bsdf_pdf − dtree_pdf) / wo_pdf`, with k = 1 for the KL divergence and
//! k = 2 for the variance, chained through the logistic and with the L2 regulariser `0.01·θ`.
//!
//! PPG computes in single precision; the state here is double precision (it is a handful of
//! numbers per leaf), which changes nothing but rounding.

use super::{FractionLoss, SdRecord};

/// Adam's hyper-parameters, as PPG sets them (`AdamOptimizer{0.01f}`).
const LEARNING_RATE: f64 = 0.01;
const BATCH_SIZE: f64 = 1.0;
const EPSILON: f64 = 1e-8;
const BETA1: f64 = 0.9;
const BETA2: f64 = 0.999;
/// Bound of the variable (PPG: the logistic of ±20 is already extreme).
const VARIABLE_BOUND: f64 = 20.0;
/// Weight of the L2 regulariser's gradient (`0.01 · θ`).
const L2_REGULARISATION: f64 = 0.01;

/// The learnt BSDF sampling fraction (PPG's per-D-tree Adam optimiser): learning rate 0.01,
/// β1 = 0.9, β2 = 0.999, ε = 1e-8, batch size 1, variable clamped to [−20, 20], fraction the
/// logistic of the variable (0.5 initially).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Adam {
    iter: u64,
    first_moment: f64,
    second_moment: f64,
    variable: f64,
    batch_accumulation: f64,
    batch_gradient: f64,
}

/// The logistic function.
fn logistic(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl Adam {
    /// A fresh optimiser: variable 0, fraction 0.5.
    pub fn new() -> Adam {
        Adam::default()
    }

    /// A fresh optimiser whose fraction starts at `fraction` (clamped to the variable's bound).
    pub fn with_fraction(fraction: f32) -> Adam {
        let f = (fraction as f64).clamp(1e-9, 1.0 - 1e-9);
        Adam { variable: (f / (1.0 - f)).ln().clamp(-VARIABLE_BOUND, VARIABLE_BOUND), ..Adam::default() }
    }

    /// The trainable variable θ, in [−20, 20].
    pub fn variable(&self) -> f32 {
        self.variable as f32
    }

    /// The BSDF sampling fraction, `logistic(θ)`.
    pub fn fraction(&self) -> f32 {
        logistic(self.variable) as f32
    }

    /// Number of Adam steps taken.
    pub fn steps(&self) -> u64 {
        self.iter
    }

    /// Add a gradient with a statistical weight to the batch; step on the batch's weighted mean
    /// once its weight exceeds the batch size (PPG's `append`, strictly greater: with unit
    /// weights every second record steps).
    pub fn append(&mut self, gradient: f64, weight: f64) {
        self.batch_gradient += gradient * weight;
        self.batch_accumulation += weight;
        if self.batch_accumulation > BATCH_SIZE {
            self.step(self.batch_gradient / self.batch_accumulation);
            self.batch_gradient = 0.0;
            self.batch_accumulation = 0.0;
        }
    }

    /// One Adam step on `gradient` (PPG's `step`). A non-finite gradient is ignored: PPG would
    /// store a NaN variable forever (its clamp does not catch NaN).
    pub fn step(&mut self, gradient: f64) {
        if !gradient.is_finite() {
            return;
        }
        self.iter += 1;
        let t = self.iter as f64;
        let rate = LEARNING_RATE * (1.0 - BETA2.powf(t)).sqrt() / (1.0 - BETA1.powf(t));
        self.first_moment = BETA1 * self.first_moment + (1.0 - BETA1) * gradient;
        self.second_moment = BETA2 * self.second_moment + (1.0 - BETA2) * gradient * gradient;
        self.variable -= rate * self.first_moment / (self.second_moment.sqrt() + EPSILON);
        self.variable = self.variable.clamp(-VARIABLE_BOUND, VARIABLE_BOUND);
    }

    /// The gradient of the regularised loss with respect to θ for one record, `None` when it is
    /// not finite (e.g. a zero mixture density).
    pub(crate) fn loss_gradient(&self, rec: &SdRecord, ratio_power: i32) -> Option<f64> {
        self.sample_gradient(rec.product, rec.wo_pdf, rec.bsdf_pdf, rec.dtree_pdf, ratio_power)
    }

    /// The same gradient from one sample's values: the scalar `product` (radiance × f·cos), the
    /// density `wo_pdf` it was sampled with, and the BSDF's and the guide's densities of it
    /// (`ratio_power` 1: KL divergence, 2: variance). `None` when it is not finite.
    pub fn sample_gradient(
        &self,
        product: f32,
        wo_pdf: f32,
        bsdf_pdf: f32,
        guide_pdf: f32,
        ratio_power: i32,
    ) -> Option<f64> {
        let theta = self.variable;
        let fraction = logistic(theta);
        let (bsdf, dtree) = (bsdf_pdf as f64, guide_pdf as f64);
        let mix = fraction * bsdf + (1.0 - fraction) * dtree;
        let ratio = (product as f64 / mix).powi(ratio_power);
        let dloss_dfraction = -ratio / wo_pdf as f64 * (bsdf - dtree);
        let dloss_dvariable = dloss_dfraction * fraction * (1.0 - fraction);
        let g = L2_REGULARISATION * theta + dloss_dvariable;
        g.is_finite().then_some(g)
    }

    /// PPG's `optimizeBsdfSamplingFraction`: append the record's loss gradient with its
    /// statistical weight. Does nothing for [`FractionLoss::None`].
    pub(crate) fn optimize(&mut self, rec: &SdRecord, loss: FractionLoss) {
        let power = match loss {
            FractionLoss::None => return,
            FractionLoss::Kl => 1,
            FractionLoss::Variance => 2,
        };
        // Deviation: PPG appends whatever comes out; a non-finite gradient or weight would
        // poison the batch, so such records are skipped.
        if let Some(g) = self.loss_gradient(rec, power) {
            if rec.weight.is_finite() {
                self.append(g, rec.weight as f64);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use chi2::Uniform;

    fn record(product: f32, wo: f32, bsdf: f32, dtree: f32) -> SdRecord {
        SdRecord {
            leaf: 0,
            d: [0.0, 0.0, 1.0],
            radiance: 1.0,
            wo_pdf: wo,
            bsdf_pdf: bsdf,
            dtree_pdf: dtree,
            product,
            weight: 1.0,
        }
    }

    #[test]
    fn sdtree_adam_first_steps_and_batches() {
        let mut a = Adam::new();
        assert_eq!(a.fraction(), 0.5);
        // Batch size 1 with ">": the first unit-weight gradient waits, the second steps on the mean.
        a.append(3.0, 1.0);
        assert_eq!(a.steps(), 0);
        a.append(1.0, 1.0);
        assert_eq!(a.steps(), 1);
        // First step: bias-corrected rate 0.01·sqrt(0.001)/0.1, m = 0.1 g, v = 0.001 g²: the
        // variable moves by 0.01 against the gradient's sign whatever its size.
        let g: f64 = 2.0;
        let want = -0.01 * (0.001f64).sqrt() / 0.1 * 0.1 * g / ((0.001 * g * g).sqrt() + 1e-8);
        assert!((a.variable - want).abs() < 1e-12, "{} vs {want}", a.variable);
        assert!((want + 0.01).abs() < 1e-8);
        // Non-finite gradients do not poison the state.
        let before = a;
        a.step(f64::NAN);
        a.step(f64::INFINITY);
        assert_eq!(a, before);
    }

    #[test]
    fn sdtree_adam_variable_is_clamped() {
        let mut a = Adam::new();
        for _ in 0..5000 {
            a.step(-1e6);
            assert!(a.variable().abs() <= 20.0);
        }
        assert_eq!(a.variable(), 20.0);
        for _ in 0..10_000 {
            a.step(1e30);
            assert!(a.variable().abs() <= 20.0);
        }
        assert_eq!(a.variable(), -20.0);
        assert!(a.fraction() > 0.0 && a.fraction() < 1e-8);
    }

    /// The loss gradient against central differences of the per-record losses whose
    /// expectations are PPG's: KL `−(p/wo)·ln m`, variance `p²/(m·wo)`, plus `0.005·θ²`.
    #[test]
    fn sdtree_adam_gradient_matches_finite_differences() {
        let rec = record(2.5, 0.7, 1.3, 0.4);
        let (p, wo, b, d) = (2.5f64, 0.7f64, 1.3f64, 0.4f64);
        for theta in [-3.0, -0.5, 0.0, 0.8, 4.0] {
            let a = Adam { variable: theta, ..Adam::new() };
            let mix = |t: f64| {
                let f = logistic(t);
                f * b + (1.0 - f) * d
            };
            let kl = |t: f64| -(p / wo) * mix(t).ln() + 0.005 * t * t;
            let var = |t: f64| p * p / (mix(t) * wo) + 0.005 * t * t;
            let h = 1e-5;
            for (power, loss) in [(1, &kl as &dyn Fn(f64) -> f64), (2, &var)] {
                let fd = (loss(theta + h) - loss(theta - h)) / (2.0 * h);
                let g = a.loss_gradient(&rec, power).unwrap();
                assert!((g - fd).abs() < 1e-6 * (1.0 + fd.abs()), "θ {theta}, k {power}: {g} vs {fd}");
            }
        }
        assert!(Adam::new().loss_gradient(&record(1.0, 1.0, 0.0, 0.0), 1).is_none());
    }

    /// On-line learning on [0, 1] with product ∝ 2x: sampling by the current fraction from
    /// `target` (= 2x, the product's shape) or `other` (uniform); the fraction of the matching
    /// strategy must grow towards 1.
    fn learn(bsdf_matches: bool, loss: FractionLoss) -> Adam {
        let mut rng = Uniform::new(17);
        let mut a = Adam::new();
        for _ in 0..20_000 {
            let f = a.fraction() as f64;
            let (u, v) = (rng.next_f32() as f64, rng.next_f32() as f64);
            let from_bsdf = u < f;
            let from_target = from_bsdf == bsdf_matches;
            let x = if from_target { v.sqrt().max(1e-6) } else { v.max(1e-6) };
            let (target, other) = (2.0 * x, 1.0);
            let (bsdf, dtree) = if bsdf_matches { (target, other) } else { (other, target) };
            let wo = f * bsdf + (1.0 - f) * dtree;
            let rec = record((3.0 * target) as f32, wo as f32, bsdf as f32, dtree as f32);
            a.optimize(&rec, loss);
            assert!(a.variable().abs() <= 20.0);
        }
        a
    }

    #[test]
    fn sdtree_adam_learns_the_matching_strategy() {
        for loss in [FractionLoss::Kl, FractionLoss::Variance] {
            let a = learn(true, loss);
            assert!(a.fraction() > 0.85, "{loss:?}: BSDF matches, fraction {}", a.fraction());
            let a = learn(false, loss);
            assert!(a.fraction() < 0.15, "{loss:?}: D-tree matches, fraction {}", a.fraction());
        }
        let a = learn(true, FractionLoss::None);
        assert_eq!(a.fraction(), 0.5);
        assert_eq!(a.steps(), 0);
    }
}
