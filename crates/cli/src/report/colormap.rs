//! The perceptual colour map of the relMSE maps: viridis (van der Walt & Smith, matplotlib),
//! as its nine standard sRGB anchors (R's `viridis(9)`), interpolated linearly in sRGB. The
//! page draws its colour bar as a CSS gradient over the same anchors (CSS gradients also
//! interpolate in sRGB), so bar and maps agree.

/// sRGB anchors of viridis at t = 0, 1/8, …, 1.
pub const VIRIDIS: [[u8; 3]; 9] = [
    [0x44, 0x01, 0x54],
    [0x47, 0x2d, 0x7b],
    [0x3b, 0x52, 0x8b],
    [0x2c, 0x72, 0x8e],
    [0x21, 0x90, 0x8c],
    [0x27, 0xad, 0x81],
    [0x5d, 0xc8, 0x63],
    [0xaa, 0xdc, 0x32],
    [0xfd, 0xe7, 0x25],
];

/// The colour non-finite pixels get in a relMSE map (not in viridis, so it stands out).
pub const NONFINITE: [u8; 3] = [0xff, 0x00, 0xff];

/// Viridis at `t` in [0, 1] (clamped; NaN maps to 0), as sRGB values in [0, 255] before
/// rounding.
pub fn viridis_f(t: f64) -> [f64; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [0, 1, 2].map(|c| a[c] as f64 + (b[c] as f64 - a[c] as f64) * f)
}

/// Viridis at `t` as 8-bit sRGB.
pub fn viridis(t: f64) -> [u8; 3] {
    viridis_f(t).map(|v| v.round() as u8)
}

/// The anchors as CSS colours, for the page's gradient.
pub fn css_stops() -> Vec<String> {
    VIRIDIS.iter().map(|c| format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use render::spectrum::srgb_to_linear;

    /// Relative luminance of an sRGB colour given in [0, 255].
    fn luminance(c: [f64; 3]) -> f64 {
        let l = c.map(|v| srgb_to_linear((v / 255.0) as f32) as f64);
        0.2126 * l[0] + 0.7152 * l[1] + 0.0722 * l[2]
    }

    #[test]
    fn endpoints_are_viridis() {
        assert_eq!(viridis(0.0), [0x44, 0x01, 0x54]);
        assert_eq!(viridis(1.0), [0xfd, 0xe7, 0x25]);
        assert_eq!(viridis(0.5), [0x21, 0x90, 0x8c]);
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(7.0), viridis(1.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
        assert_eq!(css_stops()[0], "#440154");
    }

    /// The map itself (before 8-bit rounding, which makes steps of ±1 code unavoidable) is
    /// monotone in luminance.
    #[test]
    fn luminance_increases_monotonically() {
        let mut last = -1.0;
        for i in 0..=1000 {
            let l = luminance(viridis_f(i as f64 / 1000.0));
            assert!(l >= last, "luminance drops at t = {}: {l} < {last}", i as f64 / 1000.0);
            last = l;
        }
        // From dark to bright, by a wide margin.
        assert!(luminance(viridis_f(0.0)) < 0.03 && luminance(viridis_f(1.0)) > 0.75);
        // The magenta marker is not a colour of the map.
        assert!((0..=1000).all(|i| viridis(i as f64 / 1000.0) != NONFINITE));
    }
}
