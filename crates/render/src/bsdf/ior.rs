//! Named indices of refraction: Mitsuba 3's dielectric IOR table (`include/mitsuba/render/ior.h`)
//! and its measured conductor presets (`data/ior/<name>.{eta,k}.spd`) converted to RGB the way
//! Mitsuba's RGB mode converts them.
//!
//! The RGB values of the conductor presets were computed (offline, in double precision) with the
//! exact procedure of Mitsuba's `spectrum_list_to_srgb(wavelengths, values, bounded = false,
//! d65 = false)`, which `complex_ior_from_file` uses in RGB mode: 1000 equally spaced wavelengths
//! over [360, 830] nm, skipping those outside the measured range, linear interpolation of the
//! data, the CIE 1931 2° tables of Mitsuba (95 samples, 5 nm, linearly interpolated), scaling by
//! (830 − 360) / (106.7502593994140625 · 1000), Mitsuba's XYZ → linear sRGB matrix, and clamping
//! negative channels to zero. They have not been compared with a running Mitsuba 3; the tests
//! check them against handbook normal-incidence reflectances.

use crate::error::Result;
use crate::scene::properties::Properties;
use crate::spectrum::Rgb;

/// Mitsuba's table of named dielectric IORs (Hecht, Optics; ~589 nm, 0–20 °C).
pub const IOR_TABLE: [(&str, f32); 23] = [
    ("vacuum", 1.0),
    ("helium", 1.000036),
    ("hydrogen", 1.000132),
    ("air", 1.000277),
    ("carbon dioxide", 1.00045),
    ("water", 1.3330),
    ("acetone", 1.36),
    ("ethanol", 1.361),
    ("carbon tetrachloride", 1.461),
    ("glycerol", 1.4729),
    ("benzene", 1.501),
    ("silicone oil", 1.52045),
    ("bromine", 1.661),
    ("water ice", 1.31),
    ("fused quartz", 1.458),
    ("pyrex", 1.470),
    ("acrylic glass", 1.49),
    ("polypropylene", 1.49),
    ("bk7", 1.5046),
    ("sodium chloride", 1.544),
    ("amber", 1.55),
    ("pet", 1.5750),
    ("diamond", 2.419),
];

/// Look a named IOR up (case-insensitive, as Mitsuba).
pub fn lookup_ior_name(name: &str) -> Option<f32> {
    let lower = name.to_lowercase();
    IOR_TABLE.iter().find(|(n, _)| *n == lower).map(|(_, v)| *v)
}

/// An IOR parameter given as a `<float>` or as a `<string>` naming a material of
/// [`IOR_TABLE`]; `default` (a table name) when absent.
pub fn lookup_ior(props: &Properties, name: &str, default: &str) -> Result<f32> {
    let value = match props.float_opt(name) {
        Ok(Some(v)) => return Ok(v),
        Ok(None) => default.to_string(),
        Err(_) => match props.string_opt(name) {
            Ok(Some(s)) => s,
            _ => return Err(props.error(name, "an index of refraction must be a float or the name of a material")),
        },
    };
    lookup_ior_name(&value).ok_or_else(|| {
        let names: Vec<&str> = IOR_TABLE.iter().map(|(n, _)| *n).collect();
        props.error(
            name,
            format!(
                "unable to find an IOR value for \"{}\"; valid choices are: {}",
                value.to_lowercase(),
                names.join(", ")
            ),
        )
    })
}

/// Look a conductor preset up by its exact (case-sensitive) Mitsuba name; returns (η, k).
pub fn conductor_preset(name: &str) -> Option<(Rgb, Rgb)> {
    CONDUCTOR_PRESETS.iter().find(|(n, ..)| *n == name).map(|(_, e, k)| (Rgb::from_array(*e), Rgb::from_array(*k)))
}

/// The names of all conductor presets (without `none`).
pub fn conductor_preset_names() -> impl Iterator<Item = &'static str> {
    CONDUCTOR_PRESETS.iter().map(|(n, ..)| *n)
}

/// Mitsuba's measured conductor presets in RGB: (name, η, k).
#[rustfmt::skip]
pub const CONDUCTOR_PRESETS: [(&str, [f32; 3], [f32; 3]); 71] = [
    ("Ag", [0.1552762, 0.116727956, 0.13838764], [4.8283544, 3.1222224, 2.1469011]),
    ("Al", [1.6575009, 0.8804047, 0.52124447], [9.223811, 6.269502, 4.837004]),
    ("AlAs", [3.605296, 3.2329378, 2.2163186], [6.794373e-04, 0.0, 0.007512709]),
    ("AlAs_palik", [3.605296, 3.2329378, 2.2163186], [6.794373e-04, 0.0, 0.007512709]),
    ("AlSb", [0.0, 4.1393747, 4.6692543], [0.0, 0.09400908, 1.30057]),
    ("AlSb_palik", [0.0, 4.1393747, 4.6692543], [0.0, 0.09400908, 1.30057]),
    ("Au", [0.14303598, 0.37530708, 1.4420453], [3.982997, 2.3855565, 1.6033592]),
    ("Be", [4.1850123, 3.1850293, 2.7840612], [3.835466, 3.0101223, 2.868994]),
    ("Be_palik", [4.1850123, 3.1850293, 2.7840612], [3.835466, 3.0101223, 2.868994]),
    ("Cr", [4.3696675, 2.9165053, 1.6549046], [5.206547, 4.231306, 3.7546988]),
    ("CsI", [2.1448996, 1.7023189, 1.6624272], [0.0, 0.0, 0.0]),
    ("CsI_palik", [2.1448996, 1.7023189, 1.6624272], [0.0, 0.0, 0.0]),
    ("Cu", [0.20100547, 0.9237495, 1.1022154], [3.9132621, 2.4530451, 2.1420898]),
    ("Cu2O", [3.5517726, 2.9498696, 2.7518754], [0.11420702, 0.19389686, 0.6061339]),
    ("Cu2O_palik", [3.5517726, 2.9498696, 2.7518754], [0.11420702, 0.19389686, 0.6061339]),
    ("CuO", [3.247541, 2.4478052, 2.2102196], [0.52108955, 0.57003075, 0.72217894]),
    ("CuO_palik", [3.247541, 2.4478052, 2.2102196], [0.52108955, 0.57003075, 0.72217894]),
    ("Cu_palik", [0.21322851, 0.9197154, 1.1024108], [3.9218733, 2.4573317, 2.136584]),
    ("Hg", [2.3989387, 1.440028, 0.9095704], [6.327587, 4.371925, 3.4217637]),
    ("HgTe", [4.77904, 3.2311962, 2.6599011], [1.6316127, 1.5808104, 1.7292874]),
    ("HgTe_palik", [4.77904, 3.2311962, 2.6599011], [1.6316127, 1.5808104, 1.7292874]),
    ("Hg_palik", [2.3989387, 1.440028, 0.9095704], [6.327587, 4.371925, 3.4217637]),
    ("Ir", [3.0863, 2.0821905, 1.6179146], [5.592153, 4.067088, 3.267312]),
    ("Ir_palik", [3.0863, 2.0821905, 1.6179146], [5.592153, 4.067088, 3.267312]),
    ("K", [0.06404319, 0.046409767, 0.038184915], [2.1041996, 1.34894, 0.9131259]),
    ("K_palik", [0.06404319, 0.046409767, 0.038184915], [2.1041996, 1.34894, 0.9131259]),
    ("Li", [0.26579094, 0.19561832, 0.22094862], [3.540155, 2.3111234, 1.6686072]),
    ("Li_palik", [0.26579094, 0.19561832, 0.22094862], [3.540155, 2.3111234, 1.6686072]),
    ("MgO", [2.0895839, 1.6507235, 1.594879], [4.3326952e-12, 0.0, 2.4986457e-11]),
    ("MgO_palik", [2.0895839, 1.6507235, 1.594879], [4.3326952e-12, 0.0, 2.4986457e-11]),
    ("Mo", [4.483974, 3.5251307, 2.7763104], [4.1114373, 3.420827, 3.1506073]),
    ("Mo_palik", [4.483974, 3.5251307, 2.7763104], [4.1114373, 3.420827, 3.1506073]),
    ("Na_palik", [0.060269356, 0.056140948, 0.061988432], [3.1792734, 2.1124904, 1.5790411]),
    ("Nb", [3.420074, 2.7900932, 2.3956294], [3.4413946, 2.7376661, 2.5797458]),
    ("Nb_palik", [3.420074, 2.7900932, 2.3956294], [3.4413946, 2.7376661, 2.5797458]),
    ("Ni_palik", [2.3673046, 1.6633731, 1.4670781], [4.4988117, 3.050153, 2.3454392]),
    ("Rh", [2.5857935, 1.8602164, 1.5542634], [6.7822604, 4.702987, 3.976073]),
    ("Rh_palik", [2.5857935, 1.8602164, 1.5542634], [6.7822604, 4.702987, 3.976073]),
    ("Se", [4.0583115, 2.842935, 2.8208535], [0.75404954, 0.6384435, 0.52180755]),
    ("Se-e", [5.722849, 4.165736, 4.0813384], [0.8711363, 1.1051575, 1.5653203]),
    ("Se-e_palik", [5.722849, 4.165736, 4.0813384], [0.8711363, 1.1051575, 1.5653203]),
    ("Se_palik", [4.0583115, 2.842935, 2.8208535], [0.75404954, 0.6384435, 0.52180755]),
    ("SiC", [3.1723416, 2.5259717, 2.4793706], [7.5376636e-07, 0.0, 1.0192531e-05]),
    ("SiC_palik", [3.1723416, 2.5259717, 2.4793706], [7.5376636e-07, 0.0, 1.0192531e-05]),
    ("SnTe", [4.5242496, 1.981645, 1.2815913], [0.0, 0.0, 0.0]),
    ("SnTe_palik", [4.5242496, 1.981645, 1.2815913], [0.0, 0.0, 0.0]),
    ("Ta", [2.062721, 2.3929389, 2.6279287], [2.4083598, 1.7414864, 1.9470278]),
    ("Ta_palik", [2.062721, 2.3929389, 2.6279287], [2.4083598, 1.7414864, 1.9470278]),
    ("Te", [7.3902335, 4.482105, 2.637106], [3.2560222, 3.5270588, 3.2920542]),
    ("Te-e", [7.508907, 4.2964287, 2.3699877], [5.5839286, 4.947205, 3.9975922]),
    ("Te-e_palik", [7.508907, 4.2964287, 2.3699877], [5.5839286, 4.947205, 3.9975922]),
    ("Te_palik", [7.3902335, 4.482105, 2.637106], [3.2560222, 3.5270588, 3.2920542]),
    ("ThF4", [1.8307136, 1.4422286, 1.3876476], [0.0, 0.0, 0.0]),
    ("ThF4_palik", [1.8307136, 1.4422286, 1.3876476], [0.0, 0.0, 0.0]),
    ("TiC", [3.7005284, 2.8374221, 2.582287], [3.265635, 2.3515892, 2.1727905]),
    ("TiC_palik", [3.7005284, 2.8374221, 2.582287], [3.265635, 2.3515892, 2.1727905]),
    ("TiN", [1.6484497, 1.150516, 1.3798234], [3.368328, 1.9434981, 1.1020677]),
    ("TiN_palik", [1.6484497, 1.150516, 1.3798234], [3.368328, 1.9434981, 1.1020677]),
    ("TiO2", [3.45661, 2.8017359, 2.905175], [1.0526484e-04, 0.0, 6.528865e-04]),
    ("TiO2-e", [3.1065645, 2.5131683, 2.5824444], [2.9751605e-05, 0.0, 1.8269809e-04]),
    ("TiO2-e_palik", [3.1065645, 2.5131683, 2.5824444], [2.9751605e-05, 0.0, 1.8269809e-04]),
    ("TiO2_palik", [3.45661, 2.8017359, 2.905175], [1.0526484e-04, 0.0, 6.528865e-04]),
    ("VC", [3.657566, 2.752736, 2.532672], [3.0683007, 2.1986873, 1.9631927]),
    ("VC_palik", [3.657566, 2.752736, 2.532672], [3.0683007, 2.1986873, 1.9631927]),
    ("VN", [2.8656023, 2.119189, 1.9400911], [3.0322425, 2.0561156, 1.6163063]),
    ("VN_palik", [2.8656023, 2.119189, 1.9400911], [3.0322425, 2.0561156, 1.6163063]),
    ("V_palik", [4.277582, 3.5129488, 2.7610714], [3.4913008, 2.8894548, 3.111522]),
    ("W", [4.3708167, 3.3002465, 2.9984074], [3.5006406, 2.604874, 2.2732332]),
    ("a-C", [2.9440458, 2.2271364, 1.9681617], [0.8874649, 0.7992985, 0.81529]),
    ("d-C", [2.7087197, 2.3188257, 2.2288976], [0.0, 0.0, 0.0]),
    ("d-C_palik", [2.7087197, 2.3188257, 2.2288976], [0.0, 0.0, 0.0]),
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bsdf::fresnel::conductor_normal_reflectance;

    #[test]
    fn named_iors() {
        assert_eq!(lookup_ior_name("BK7"), Some(1.5046));
        assert_eq!(lookup_ior_name("water ice"), Some(1.31));
        assert_eq!(lookup_ior_name("unobtainium"), None);
        assert_eq!(IOR_TABLE.len(), 23);
    }

    /// Normal-incidence reflectances of the common metals against well-known physical facts
    /// (handbook ranges over the visible spectrum): silver and aluminium are bright and nearly
    /// neutral, gold and copper are red-heavy with a dark blue channel, chromium is a grey ~0.6–0.7.
    #[test]
    fn conductor_presets_are_physical() {
        let r = |n: &str| {
            let (e, k) = conductor_preset(n).unwrap();
            conductor_normal_reflectance(e, k)
        };
        let within = |n: &str, lo: [f32; 3], hi: [f32; 3]| {
            let v = r(n);
            for c in 0..3 {
                assert!(v[c] >= lo[c] && v[c] <= hi[c], "{n}: R = {v}, channel {c} not in [{}, {}]", lo[c], hi[c]);
            }
        };
        within("Ag", [0.93, 0.93, 0.88], [0.99, 0.99, 0.97]);
        within("Al", [0.88, 0.88, 0.88], [0.95, 0.95, 0.95]);
        within("Au", [0.92, 0.65, 0.30], [0.99, 0.88, 0.45]);
        within("Cu", [0.90, 0.55, 0.45], [0.99, 0.75, 0.65]);
        within("Cr", [0.55, 0.55, 0.55], [0.75, 0.75, 0.75]);
        for (n, e, k) in CONDUCTOR_PRESETS {
            assert!(e.iter().chain(k.iter()).all(|v| v.is_finite() && *v >= 0.0), "{n}");
            assert!(conductor_preset_names().any(|m| m == n));
        }
        assert!(conductor_preset("none").is_none());
    }
}
