//! Image files into linear float RGB: PNG, JPEG, TGA, BMP (the `image` crate), OpenEXR (the `exr`
//! crate) and Radiance RGBE/HDR.
//!
//! Conventions follow Mitsuba 3's `Bitmap`: 8- and 16-bit images are sRGB-encoded (decoded to
//! linear unless `raw` is asked for), float images (EXR, HDR) are linear. Grey images keep one
//! channel (broadcast to RGB, flagged by `RgbImage::grey`); alpha is dropped without
//! premultiplication or division, as Mitsuba's conversion to RGB does. Row 0 is the top row of the
//! file.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::spectrum::srgb_to_linear;

/// A decoded image: linear RGB pixels in row-major order, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width × height` pixels, `data[y * width + x]`.
    pub data: Vec<Vec3>,
    /// True if the file held a single (grey) colour channel, broadcast to all three.
    pub grey: bool,
}

impl RgbImage {
    /// The pixel at column `x`, row `y` (both must be in range).
    #[inline]
    pub fn get(&self, x: u32, y: u32) -> Vec3 {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Grow to at least `min_width × min_height` by replicating the last column and row
    /// (Mitsuba's `Bitmap::pad_to`).
    pub fn pad_to(&mut self, min_width: u32, min_height: u32) {
        let (w, h) = (self.width.max(min_width), self.height.max(min_height));
        if w == self.width && h == self.height {
            return;
        }
        let mut data = Vec::with_capacity(w as usize * h as usize);
        for y in 0..h {
            let sy = y.min(self.height - 1);
            for x in 0..w {
                data.push(self.get(x.min(self.width - 1), sy));
            }
        }
        self.width = w;
        self.height = h;
        self.data = data;
    }
}

/// Load an image as linear RGB (sRGB-decoded if it is an 8/16-bit image). The environment map
/// and the bitmap texture (with `raw = false`) read images this way.
pub fn load_rgb_image(path: &Path) -> Result<RgbImage> {
    load_image(path, false)
}

/// Load an image; with `raw`, 8/16-bit values are only normalised to [0, 1] (no sRGB decoding).
/// Float formats (EXR, HDR) are always returned as stored.
pub fn load_image(path: &Path, raw: bool) -> Result<RgbImage> {
    let fail = |msg: String| Error::in_file(path, msg);
    let mut magic = [0u8; 4];
    {
        let mut f = File::open(path).map_err(|e| fail(format!("cannot open image: {e}")))?;
        let mut n = 0;
        while n < 4 {
            match f.read(&mut magic[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) => return Err(fail(format!("cannot read image: {e}"))),
            }
        }
    }
    let img = if magic == [0x76, 0x2f, 0x31, 0x01] { read_exr(path)? } else { read_with_image_crate(path, raw)? };
    if img.width == 0 || img.height == 0 {
        return Err(fail("image has no pixels".into()));
    }
    if img.data.iter().any(|p| !p.is_finite()) {
        return Err(fail("image contains NaN or infinite pixel values".into()));
    }
    Ok(img)
}

fn read_with_image_crate(path: &Path, raw: bool) -> Result<RgbImage> {
    use image::DynamicImage as D;
    let fail = |msg: String| Error::in_file(path, msg);
    let file = File::open(path).map_err(|e| fail(format!("cannot open image: {e}")))?;
    let reader = image::ImageReader::new(BufReader::new(file))
        .with_guessed_format()
        .map_err(|e| fail(format!("cannot read image: {e}")))?;
    if reader.format().is_none() {
        return Err(fail("unrecognised image format (supported: PNG, JPEG, OpenEXR, Radiance HDR, TGA, BMP)".into()));
    }
    let dynimg = reader.decode().map_err(|e| fail(format!("cannot decode image: {e}")))?;
    let (width, height) = (dynimg.width(), dynimg.height());
    let lut8: Vec<f32> =
        (0..256).map(|i| if raw { i as f32 / 255.0 } else { srgb_to_linear(i as f32 / 255.0) }).collect();
    let dec16 = |v: u16| {
        let x = v as f32 / 65535.0;
        if raw {
            x
        } else {
            srgb_to_linear(x)
        }
    };
    let g8 = |v: u8| Vec3::splat(lut8[v as usize]);
    let rgb8 = |p: &[u8]| Vec3::new(lut8[p[0] as usize], lut8[p[1] as usize], lut8[p[2] as usize]);
    let rgb16 = |p: &[u16]| Vec3::new(dec16(p[0]), dec16(p[1]), dec16(p[2]));
    let (data, grey): (Vec<Vec3>, bool) = match &dynimg {
        D::ImageLuma8(b) => (b.pixels().map(|p| g8(p.0[0])).collect(), true),
        D::ImageLumaA8(b) => (b.pixels().map(|p| g8(p.0[0])).collect(), true),
        D::ImageRgb8(b) => (b.pixels().map(|p| rgb8(&p.0)).collect(), false),
        D::ImageRgba8(b) => (b.pixels().map(|p| rgb8(&p.0)).collect(), false),
        D::ImageLuma16(b) => (b.pixels().map(|p| Vec3::splat(dec16(p.0[0]))).collect(), true),
        D::ImageLumaA16(b) => (b.pixels().map(|p| Vec3::splat(dec16(p.0[0]))).collect(), true),
        D::ImageRgb16(b) => (b.pixels().map(|p| rgb16(&p.0)).collect(), false),
        D::ImageRgba16(b) => (b.pixels().map(|p| rgb16(&p.0)).collect(), false),
        D::ImageRgb32F(b) => (b.pixels().map(|p| Vec3::from_array(p.0)).collect(), false),
        D::ImageRgba32F(b) => (b.pixels().map(|p| Vec3::new(p.0[0], p.0[1], p.0[2])).collect(), false),
        // Formats the enabled decoders do not produce today; convert generically (float = linear).
        other => (other.to_rgb32f().pixels().map(|p| Vec3::from_array(p.0)).collect(), false),
    };
    Ok(RgbImage { width, height, data, grey })
}

/// Read an OpenEXR image (R, G, B; or Y, or a single channel, broadcast), linear.
pub fn read_exr(path: &Path) -> Result<RgbImage> {
    use exr::prelude::{read, ReadChannels, ReadLayers, Vec2};
    let fail = |msg: String| Error::in_file(path, msg);
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| fail(format!("cannot read OpenEXR image: {e}")))?;
    let layer = &image.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    let channels = &layer.channel_data.list;
    // Find a channel by its name, unprefixed first, then as the last component of a layered name.
    let find = |want: &str| -> Option<usize> {
        let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();
        names
            .iter()
            .position(|n| n.eq_ignore_ascii_case(want))
            .or_else(|| names.iter().position(|n| n.rsplit('.').next().is_some_and(|s| s.eq_ignore_ascii_case(want))))
    };
    let pick: Vec<usize> = match (find("R"), find("G"), find("B"), find("Y")) {
        (Some(r), Some(g), Some(b), _) => vec![r, g, b],
        (_, _, _, Some(y)) => vec![y],
        _ if channels.len() == 1 => vec![0],
        _ => {
            let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();
            return Err(fail(format!("OpenEXR image has no R,G,B or Y channels (found {})", names.join(", "))));
        }
    };
    for &c in &pick {
        let ch = &channels[c];
        if ch.sampling != Vec2(1, 1) {
            return Err(fail(format!("OpenEXR channel '{}' is subsampled, which is not supported", ch.name)));
        }
        if ch.sample_data.len() != w * h {
            return Err(fail(format!("OpenEXR channel '{}' has the wrong number of samples", ch.name)));
        }
    }
    let n = w * h;
    let mut data = vec![Vec3::ZERO; n];
    let grey = pick.len() == 1;
    for (k, &c) in pick.iter().enumerate() {
        for (i, v) in channels[c].sample_data.values_as_f32().enumerate().take(n) {
            if grey {
                data[i] = Vec3::splat(v);
            } else {
                data[i][k] = v;
            }
        }
    }
    Ok(RgbImage { width: w as u32, height: h as u32, data, grey })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A fresh scratch directory for one test.
    pub(crate) fn scratch_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("pathguide-texture-{}-{}", std::process::id(), name));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn png_8bit_is_srgb_decoded_unless_raw() {
        let dir = scratch_dir("png8");
        let path = dir.join("a.png");
        // 2×1: (0, 10, 128) and (255, 200, 1)
        let img = image::RgbImage::from_raw(2, 1, vec![0, 10, 128, 255, 200, 1]).unwrap();
        img.save(&path).unwrap();
        let lin = load_rgb_image(&path).unwrap();
        assert_eq!((lin.width, lin.height, lin.grey), (2, 1, false));
        // Reference values of the sRGB EOTF: 10/255/12.92; ((128/255+0.055)/1.055)^2.4; ...
        let expect = [Vec3::new(0.0, 0.003_035_27, 0.215_860_5), Vec3::new(1.0, 0.577_580_4, 0.000_303_527)];
        for (a, b) in lin.data.iter().zip(expect) {
            assert!((*a - b).abs().max_element() < 1e-5, "{a:?} vs {b:?}");
        }
        let raw = load_image(&path, true).unwrap();
        assert!((raw.data[0] - Vec3::new(0.0, 10.0 / 255.0, 128.0 / 255.0)).abs().max_element() < 1e-6);
        assert!((raw.data[1] - Vec3::new(1.0, 200.0 / 255.0, 1.0 / 255.0)).abs().max_element() < 1e-6);
    }

    #[test]
    fn png_grey_alpha_and_16bit() {
        let dir = scratch_dir("png16");
        // Grey + alpha: alpha is ignored, grey broadcast.
        let p = dir.join("ga.png");
        image::GrayAlphaImage::from_raw(1, 2, vec![128, 0, 255, 7]).unwrap().save(&p).unwrap();
        let g = load_rgb_image(&p).unwrap();
        assert!(g.grey);
        assert!((g.data[0] - Vec3::splat(0.215_860_5)).abs().max_element() < 1e-5);
        assert_eq!(g.data[1], Vec3::ONE);
        // RGBA: alpha dropped, colour not premultiplied.
        let p = dir.join("rgba.png");
        image::RgbaImage::from_raw(1, 1, vec![255, 0, 255, 0]).unwrap().save(&p).unwrap();
        assert_eq!(load_rgb_image(&p).unwrap().data[0], Vec3::new(1.0, 0.0, 1.0));
        // 16-bit RGB.
        let p = dir.join("rgb16.png");
        let buf: image::ImageBuffer<image::Rgb<u16>, Vec<u16>> =
            image::ImageBuffer::from_raw(1, 1, vec![65535, 32768, 0]).unwrap();
        buf.save(&p).unwrap();
        let c = load_rgb_image(&p).unwrap().data[0];
        let mid = ((32768.0f64 / 65535.0 + 0.055) / 1.055).powf(2.4) as f32;
        assert!((c - Vec3::new(1.0, mid, 0.0)).abs().max_element() < 1e-5, "{c:?}");
        let r = load_image(&p, true).unwrap().data[0];
        assert!((r.y - 32768.0 / 65535.0).abs() < 1e-6);
    }

    #[test]
    fn jpeg_is_srgb_decoded() {
        let dir = scratch_dir("jpeg");
        let p = dir.join("a.jpg");
        let img = image::RgbImage::from_pixel(8, 8, image::Rgb([200, 100, 50]));
        img.save(&p).unwrap();
        let lin = load_rgb_image(&p).unwrap();
        assert_eq!((lin.width, lin.height, lin.grey), (8, 8, false));
        // Lossy: compare in the encoded domain within a few code values.
        let srgb = |v: f32| {
            if v <= 0.0031308 {
                12.92 * v
            } else {
                1.055 * v.powf(1.0 / 2.4) - 0.055
            }
        };
        let c = lin.get(3, 4);
        for (got, want) in [(c.x, 200.0), (c.y, 100.0), (c.z, 50.0)] {
            assert!((srgb(got) * 255.0 - want).abs() < 4.0, "{c:?}");
        }
    }

    #[test]
    fn exr_round_trip_is_linear_and_exact() {
        let dir = scratch_dir("exr");
        let p = dir.join("a.exr");
        let value = |x: usize, y: usize| (x as f32 * 0.5 + 0.25, y as f32 * 3.0, 10.0 + (x * 7 + y) as f32);
        exr::prelude::write_rgb_file(&p, 3, 2, value).unwrap();
        let img = load_rgb_image(&p).unwrap();
        assert_eq!((img.width, img.height, img.grey), (3, 2, false));
        for y in 0..2 {
            for x in 0..3 {
                let (r, g, b) = value(x, y);
                assert_eq!(img.get(x as u32, y as u32), Vec3::new(r, g, b), "pixel {x},{y}");
            }
        }
        // raw has no effect on float data.
        assert_eq!(load_image(&p, true).unwrap(), img);
    }

    #[test]
    fn hdr_round_trip_within_rgbe_precision() {
        let dir = scratch_dir("hdr");
        let p = dir.join("a.hdr");
        let px = [image::Rgb([0.5f32, 2.0, 100.0]), image::Rgb([0.0, 0.125, 1.0])];
        let f = std::fs::File::create(&p).unwrap();
        image::codecs::hdr::HdrEncoder::new(f).encode(&px, 2, 1).unwrap();
        let img = load_rgb_image(&p).unwrap();
        for (a, b) in img.data.iter().zip(px) {
            let b = Vec3::from_array(b.0);
            // RGBE shares one exponent: error relative to the largest channel.
            assert!((*a - b).abs().max_element() <= 0.01 * b.max_element(), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn missing_and_corrupt_files_name_the_file() {
        let dir = scratch_dir("bad");
        let missing = dir.join("nope.png");
        let e = load_rgb_image(&missing).unwrap_err();
        assert!(e.to_string().contains("nope.png"), "{e}");
        let corrupt = dir.join("corrupt.png");
        std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\n garbage garbage").unwrap();
        let e = load_rgb_image(&corrupt).unwrap_err();
        assert!(e.to_string().contains("corrupt.png"), "{e}");
        let text = dir.join("text.jpg");
        std::fs::write(&text, b"hello").unwrap();
        let e = load_rgb_image(&text).unwrap_err();
        assert!(e.to_string().contains("text.jpg"), "{e}");
        let bad_exr = dir.join("bad.exr");
        std::fs::write(&bad_exr, [0x76, 0x2f, 0x31, 0x01, 2, 0, 0, 0]).unwrap();
        let e = load_rgb_image(&bad_exr).unwrap_err();
        assert!(e.to_string().contains("bad.exr"), "{e}");
    }

    #[test]
    fn pad_replicates_last_row_and_column() {
        let mut img = RgbImage { width: 1, height: 2, data: vec![Vec3::splat(1.0), Vec3::splat(2.0)], grey: true };
        img.pad_to(2, 3);
        assert_eq!((img.width, img.height), (2, 3));
        let v: Vec<f32> = img.data.iter().map(|p| p.x).collect();
        assert_eq!(v, vec![1.0, 1.0, 2.0, 2.0, 2.0, 2.0]);
    }
}
