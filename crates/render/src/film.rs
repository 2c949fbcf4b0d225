//! The `hdrfilm` film: size, reconstruction filter, accumulation and EXR/PNG output.
//! (Filled in by the renderer core.)

use crate::error::Result;
use crate::scene::properties::Properties;

/// The film's reconstruction filter (Mitsuba's `rfilter`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Filter {
    /// `box`: radius 0.5, each sample counts only in its own pixel.
    Box,
}

/// Film size and filter as the scene declares them.
#[derive(Clone, Debug)]
pub struct FilmSpec {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Reconstruction filter.
    pub filter: Filter,
}

impl FilmSpec {
    /// Build from `<film type="hdrfilm">` and its optional nested `<rfilter>` plugin name/properties.
    pub fn from_props(props: &Properties, rfilter: Option<&Properties>) -> Result<FilmSpec> {
        let _ = rfilter;
        Ok(FilmSpec { width: props.int("width", 768)? as u32, height: props.int("height", 576)? as u32, filter: Filter::Box })
    }
}
