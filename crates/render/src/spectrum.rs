//! Colours: linear RGB triples (Mitsuba 3's RGB mode).

/// Linear RGB radiance, reflectance or weight.
pub type Rgb = glam::Vec3;

/// Luminance of linear sRGB/Rec.709 primaries (Mitsuba's `luminance`).
#[inline]
pub fn luminance(c: Rgb) -> f32 {
    c.x * 0.212671 + c.y * 0.715160 + c.z * 0.072169
}

/// True when every channel is finite.
#[inline]
pub fn is_finite(c: Rgb) -> bool {
    c.x.is_finite() && c.y.is_finite() && c.z.is_finite()
}

/// sRGB transfer function, decoding (8-bit texture value in [0,1] to linear).
#[inline]
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// sRGB transfer function, encoding (linear to display value in [0,1]).
#[inline]
pub fn linear_to_srgb(v: f32) -> f32 {
    if v <= 0.0031308 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}
