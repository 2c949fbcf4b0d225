//! Four f32 lanes, the width every x86-64 (SSE2) and AArch64 (NEON) core has: the render-time
//! kernels (mixture densities, product terms, record lookups) are written with it so that they
//! are vectorised by construction rather than by the optimiser's choice.
//!
//! On x86-64 the lanes are an SSE register (SSE2 is part of the baseline, so no feature
//! detection is needed); elsewhere a plain array whose operations the compiler maps to the
//! target's vectors. Both give bit-identical results: every operation is the IEEE one, lane by
//! lane, and nothing is fused.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Runs SSE/SSE2 intrinsics. They are `unsafe` only because they carry `#[target_feature]`;
/// SSE and SSE2 are part of the x86-64 baseline every x86-64 CPU has, so they are always
/// available here.
#[cfg(target_arch = "x86_64")]
macro_rules! sse {
    ($e:expr) => {
        // SAFETY: SSE and SSE2 are always present on x86-64 (see the macro's doc).
        unsafe { $e }
    };
}

/// Four f32 lanes.
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub(crate) struct F4(#[cfg(target_arch = "x86_64")] __m128, #[cfg(not(target_arch = "x86_64"))] [f32; 4]);

/// A lane mask: all bits set where a comparison held.
#[derive(Clone, Copy, Debug)]
#[repr(transparent)]
pub(crate) struct M4(F4);

#[cfg(target_arch = "x86_64")]
impl F4 {
    #[inline(always)]
    pub(crate) fn splat(v: f32) -> F4 {
        F4(sse!(_mm_set1_ps(v)))
    }
    #[inline(always)]
    pub(crate) fn new(a: [f32; 4]) -> F4 {
        F4(sse!(_mm_setr_ps(a[0], a[1], a[2], a[3])))
    }
    #[inline(always)]
    pub(crate) fn to_array(self) -> [f32; 4] {
        let mut out = [0f32; 4];
        // SAFETY: `out` holds four f32, the store is unaligned, and SSE is baseline on x86-64.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), self.0) };
        out
    }
    #[inline(always)]
    pub(crate) fn sqrt(self) -> F4 {
        F4(sse!(_mm_sqrt_ps(self.0)))
    }
    #[inline(always)]
    pub(crate) fn max(self, o: F4) -> F4 {
        F4(sse!(_mm_max_ps(self.0, o.0)))
    }
    #[inline(always)]
    pub(crate) fn min(self, o: F4) -> F4 {
        F4(sse!(_mm_min_ps(self.0, o.0)))
    }
    #[inline(always)]
    pub(crate) fn lt(self, o: F4) -> M4 {
        M4(F4(sse!(_mm_cmplt_ps(self.0, o.0))))
    }
    #[inline(always)]
    pub(crate) fn le(self, o: F4) -> M4 {
        M4(F4(sse!(_mm_cmple_ps(self.0, o.0))))
    }
    #[inline(always)]
    pub(crate) fn eq(self, o: F4) -> M4 {
        M4(F4(sse!(_mm_cmpeq_ps(self.0, o.0))))
    }
    /// Lanes of `a` where `m`, else of `b`.
    #[inline(always)]
    pub(crate) fn select(m: M4, a: F4, b: F4) -> F4 {
        F4(sse!(_mm_or_ps(_mm_and_ps(m.0 .0, a.0), _mm_andnot_ps(m.0 .0, b.0))))
    }
    /// The lanes as the bits of four i32 (and back: [`F4::from_bits`]).
    #[inline(always)]
    pub(crate) fn bits(self) -> [i32; 4] {
        let mut out = [0i32; 4];
        // SAFETY: `out` holds four i32, the store is unaligned, and SSE2 is baseline on x86-64.
        unsafe { _mm_storeu_si128(out.as_mut_ptr().cast(), _mm_castps_si128(self.0)) };
        out
    }
    #[inline(always)]
    pub(crate) fn from_bits(b: [i32; 4]) -> F4 {
        F4(sse!(_mm_castsi128_ps(_mm_setr_epi32(b[0], b[1], b[2], b[3]))))
    }
    /// Lanes whose bits as i32 are less than those of `o` (signed comparison).
    #[inline(always)]
    pub(crate) fn lt_bits(self, o: F4) -> M4 {
        M4(F4(sse!(_mm_castsi128_ps(_mm_cmplt_epi32(_mm_castps_si128(self.0), _mm_castps_si128(o.0))))))
    }
    /// 2^n for integral lanes n in [−126, 127], built in the exponent bits.
    #[inline(always)]
    fn pow2i(n: F4) -> F4 {
        F4(sse!(_mm_castsi128_ps(_mm_slli_epi32::<23>(_mm_add_epi32(_mm_cvttps_epi32(n.0), _mm_set1_epi32(127))))))
    }
    /// The transpose of four rows of four lanes.
    #[inline(always)]
    pub(crate) fn transpose(r: [F4; 4]) -> [F4; 4] {
        sse!({
            let t0 = _mm_unpacklo_ps(r[0].0, r[1].0);
            let t1 = _mm_unpacklo_ps(r[2].0, r[3].0);
            let t2 = _mm_unpackhi_ps(r[0].0, r[1].0);
            let t3 = _mm_unpackhi_ps(r[2].0, r[3].0);
            [F4(_mm_movelh_ps(t0, t1)), F4(_mm_movehl_ps(t1, t0)), F4(_mm_movelh_ps(t2, t3)), F4(_mm_movehl_ps(t3, t2))]
        })
    }
}

#[cfg(target_arch = "x86_64")]
impl M4 {
    #[inline(always)]
    pub(crate) fn and(self, o: M4) -> M4 {
        M4(F4(sse!(_mm_and_ps(self.0 .0, o.0 .0))))
    }
    #[inline(always)]
    pub(crate) fn or(self, o: M4) -> M4 {
        M4(F4(sse!(_mm_or_ps(self.0 .0, o.0 .0))))
    }
}

#[cfg(target_arch = "x86_64")]
macro_rules! binary {
    ($trait:ident, $method:ident, $intrinsic:ident) => {
        impl std::ops::$trait for F4 {
            type Output = F4;
            #[inline(always)]
            fn $method(self, o: F4) -> F4 {
                F4(sse!($intrinsic(self.0, o.0)))
            }
        }
    };
}
#[cfg(target_arch = "x86_64")]
binary!(Add, add, _mm_add_ps);
#[cfg(target_arch = "x86_64")]
binary!(Sub, sub, _mm_sub_ps);
#[cfg(target_arch = "x86_64")]
binary!(Mul, mul, _mm_mul_ps);
#[cfg(target_arch = "x86_64")]
binary!(Div, div, _mm_div_ps);

#[cfg(not(target_arch = "x86_64"))]
impl F4 {
    #[inline(always)]
    fn map(self, f: impl Fn(f32) -> f32) -> F4 {
        F4(self.0.map(f))
    }
    #[inline(always)]
    fn zip(self, o: F4, f: impl Fn(f32, f32) -> f32) -> F4 {
        F4([f(self.0[0], o.0[0]), f(self.0[1], o.0[1]), f(self.0[2], o.0[2]), f(self.0[3], o.0[3])])
    }
    #[inline(always)]
    fn mask(self, o: F4, f: impl Fn(f32, f32) -> bool) -> M4 {
        M4(self.zip(o, |a, b| f32::from_bits(if f(a, b) { u32::MAX } else { 0 })))
    }
    #[inline(always)]
    pub(crate) fn splat(v: f32) -> F4 {
        F4([v; 4])
    }
    #[inline(always)]
    pub(crate) fn new(a: [f32; 4]) -> F4 {
        F4(a)
    }
    #[inline(always)]
    pub(crate) fn to_array(self) -> [f32; 4] {
        self.0
    }
    #[inline(always)]
    pub(crate) fn sqrt(self) -> F4 {
        self.map(f32::sqrt)
    }
    /// As SSE's `maxps`: the second operand when either is NaN.
    #[inline(always)]
    pub(crate) fn max(self, o: F4) -> F4 {
        self.zip(o, |a, b| if a > b { a } else { b })
    }
    /// As SSE's `minps`: the second operand when either is NaN.
    #[inline(always)]
    pub(crate) fn min(self, o: F4) -> F4 {
        self.zip(o, |a, b| if a < b { a } else { b })
    }
    #[inline(always)]
    pub(crate) fn lt(self, o: F4) -> M4 {
        self.mask(o, |a, b| a < b)
    }
    #[inline(always)]
    pub(crate) fn le(self, o: F4) -> M4 {
        self.mask(o, |a, b| a <= b)
    }
    #[inline(always)]
    pub(crate) fn eq(self, o: F4) -> M4 {
        self.mask(o, |a, b| a == b)
    }
    #[inline(always)]
    pub(crate) fn select(m: M4, a: F4, b: F4) -> F4 {
        let bits = |x: F4| x.0.map(f32::to_bits);
        let (m, a, b) = (bits(m.0), bits(a), bits(b));
        F4(std::array::from_fn(|l| f32::from_bits((m[l] & a[l]) | (!m[l] & b[l]))))
    }
    #[inline(always)]
    pub(crate) fn bits(self) -> [i32; 4] {
        self.0.map(|v| v.to_bits() as i32)
    }
    #[inline(always)]
    pub(crate) fn from_bits(b: [i32; 4]) -> F4 {
        F4(b.map(|v| f32::from_bits(v as u32)))
    }
    #[inline(always)]
    pub(crate) fn lt_bits(self, o: F4) -> M4 {
        let (a, b) = (self.bits(), o.bits());
        M4(F4(std::array::from_fn(|l| f32::from_bits(if a[l] < b[l] { u32::MAX } else { 0 }))))
    }
    #[inline(always)]
    fn pow2i(n: F4) -> F4 {
        n.map(|v| f32::from_bits(((v as i32 + 127) as u32) << 23))
    }
    #[inline(always)]
    pub(crate) fn transpose(r: [F4; 4]) -> [F4; 4] {
        std::array::from_fn(|i| F4([r[0].0[i], r[1].0[i], r[2].0[i], r[3].0[i]]))
    }
}

#[cfg(not(target_arch = "x86_64"))]
impl M4 {
    #[inline(always)]
    pub(crate) fn and(self, o: M4) -> M4 {
        M4(F4::from_bits(std::array::from_fn(|l| self.0.bits()[l] & o.0.bits()[l])))
    }
    #[inline(always)]
    pub(crate) fn or(self, o: M4) -> M4 {
        M4(F4::from_bits(std::array::from_fn(|l| self.0.bits()[l] | o.0.bits()[l])))
    }
}

#[cfg(not(target_arch = "x86_64"))]
macro_rules! binary {
    ($trait:ident, $method:ident, $op:tt) => {
        impl std::ops::$trait for F4 {
            type Output = F4;
            #[inline(always)]
            fn $method(self, o: F4) -> F4 {
                self.zip(o, |a, b| a $op b)
            }
        }
    };
}
#[cfg(not(target_arch = "x86_64"))]
binary!(Add, add, +);
#[cfg(not(target_arch = "x86_64"))]
binary!(Sub, sub, -);
#[cfg(not(target_arch = "x86_64"))]
binary!(Mul, mul, *);
#[cfg(not(target_arch = "x86_64"))]
binary!(Div, div, /);

impl F4 {
    /// The sum of the lanes, as `(l0 + l2) + (l1 + l3)`.
    #[inline(always)]
    pub(crate) fn sum(self) -> f32 {
        let a = self.to_array();
        (a[0] + a[2]) + (a[1] + a[3])
    }

    /// e^x lane by lane for the render-time densities: [`crate::gmm::fast_exp`]'s range
    /// reduction by ln 2 and flushing (0 below e⁻⁸⁷, so no subnormal is ever formed; ∞ above
    /// f32::MAX) with a shorter polynomial evaluated with a short dependency chain (Estrin's
    /// scheme): the Taylor polynomial of degree 6, whose truncation error is below
    /// r⁷/7! ≤ 1.2e−7 for |r| ≤ ln 2/2. A vertex evaluates a few of these one after the other,
    /// so the latency of the chain is what it pays. The relative error stays below 4e−7 (tested
    /// against f64). NaN lanes give an unspecified finite value (callers check their input).
    #[inline(always)]
    pub(crate) fn exp(self) -> F4 {
        const LOG2E: f32 = std::f32::consts::LOG2_E;
        const LN2_HI: f32 = 0.693_359_4;
        const LN2_LO: f32 = -2.121_944_4e-4;
        const ROUND: f32 = 12_582_912.0; // 1.5·2²³
        let lo = F4::splat(-87.0);
        let hi = F4::splat(88.722_84);
        let xc = self.max(lo).min(hi);
        let t = xc * F4::splat(LOG2E) + F4::splat(ROUND);
        let n = t - F4::splat(ROUND);
        let r = (xc - n * F4::splat(LN2_HI)) - n * F4::splat(LN2_LO);
        let r2 = r * r;
        let r4 = r2 * r2;
        let p01 = F4::splat(1.0) + r;
        let p23 = F4::splat(0.5) + r * F4::splat(1.0 / 6.0);
        let p45 = F4::splat(1.0 / 24.0) + r * F4::splat(1.0 / 120.0);
        let p = (p01 + r2 * p23) + r4 * (p45 + r2 * F4::splat(1.0 / 720.0));
        // 2ⁿ as 2^⌊n/2⌋·2^⌈n/2⌉, both factors normal for n in [−126, 128].
        let half = (n * F4::splat(0.5)).floor_small();
        let y = p * F4::pow2i(half) * F4::pow2i(n - half);
        let y = F4::select(self.lt(lo), F4::splat(0.0), y);
        F4::select(hi.lt(self), F4::splat(f32::INFINITY), y)
    }

    /// ⌊x⌋ for lanes of magnitude below 2²³ (the exponent halves of [`F4::exp`]): the
    /// truncation, one less for a negative non-integer.
    #[inline(always)]
    fn floor_small(self) -> F4 {
        let t = self.trunc_small();
        F4::select(self.lt(t), t - F4::splat(1.0), t)
    }

    /// Truncation towards zero of lanes of magnitude below 2³¹.
    #[inline(always)]
    fn trunc_small(self) -> F4 {
        #[cfg(target_arch = "x86_64")]
        {
            F4(sse!(_mm_cvtepi32_ps(_mm_cvttps_epi32(self.0))))
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            self.map(f32::trunc)
        }
    }
}

/// Hint the processor to fetch the cache line at `p` into all cache levels (no effect on results;
/// a no-op where the hint is not available).
#[inline(always)]
pub(crate) fn prefetch(p: *const u8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch never faults, whatever the address.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast())
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}
