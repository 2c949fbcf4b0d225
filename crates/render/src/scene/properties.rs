//! The parameters of one plugin instance, as the XML gave them (Mitsuba's `Properties`).
//!
//! Every accessor marks its parameter as used; `check_unused` then refuses any parameter no plugin
//! asked for, as Mitsuba does, naming the file and line.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::bsdf::Bsdf;
use crate::error::{Error, Location, Result};
use crate::math::{Mat4, Vec3};
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// One parameter value.
#[derive(Clone, Debug)]
pub enum Value {
    /// `<boolean>`
    Bool(bool),
    /// `<integer>`
    Int(i64),
    /// `<float>` (or a single-valued `<spectrum>`)
    Float(f64),
    /// `<string>`
    String(String),
    /// `<rgb>`
    Rgb(Rgb),
    /// `<point>`
    Point(Vec3),
    /// `<vector>`
    Vector(Vec3),
    /// `<transform>`
    Transform(Mat4),
    /// A nested `<texture>`.
    Texture(Texture),
    /// A nested or referenced `<bsdf>`.
    Bsdf(Arc<Bsdf>),
}

impl Value {
    fn kind(&self) -> &'static str {
        match self {
            Value::Bool(_) => "boolean",
            Value::Int(_) => "integer",
            Value::Float(_) => "float",
            Value::String(_) => "string",
            Value::Rgb(_) => "rgb",
            Value::Point(_) => "point",
            Value::Vector(_) => "vector",
            Value::Transform(_) => "transform",
            Value::Texture(_) => "texture",
            Value::Bsdf(_) => "bsdf",
        }
    }
}

/// A flag that can be set through `&self` from any thread (properties live in the shared scene).
#[derive(Debug, Default)]
struct Used(AtomicBool);

impl Used {
    fn get(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
    fn set(&self, v: bool) {
        self.0.store(v, Ordering::Relaxed)
    }
}

impl Clone for Used {
    fn clone(&self) -> Self {
        Used(AtomicBool::new(self.get()))
    }
}

#[derive(Clone, Debug)]
struct Entry {
    name: String,
    value: Value,
    line: Option<u32>,
    used: Used,
}

/// The parameters of one plugin instance.
#[derive(Clone, Debug)]
pub struct Properties {
    /// The plugin name (`type="..."`), e.g. `roughconductor`.
    pub plugin: String,
    /// The element's `id`, if any.
    pub id: Option<String>,
    /// Where the element starts.
    pub location: Location,
    entries: Vec<Entry>,
}

/// The names of the parameters asked for on this thread (tests only: the integrator registry
/// checks that its option tables list every parameter the settings read).
#[cfg(test)]
pub(crate) fn asked_names() -> std::cell::RefMut<'static, Vec<String>> {
    thread_local! {
        static ASKED: &'static std::cell::RefCell<Vec<String>> = Box::leak(Box::default());
    }
    ASKED.with(|a| a.borrow_mut())
}

impl Properties {
    /// Empty properties for `plugin` declared at `location`.
    pub fn new(plugin: impl Into<String>, location: Location) -> Properties {
        Properties { plugin: plugin.into(), id: None, location, entries: Vec::new() }
    }

    /// Add a parameter; a name given twice is an error. Nested objects without a name attribute
    /// are stored under unique generated names starting with `_`.
    pub fn set(&mut self, name: impl Into<String>, value: Value, line: Option<u32>) -> Result<()> {
        let name = name.into();
        if self.entries.iter().any(|e| e.name == name) {
            return Err(self.error_line(line, format!("parameter '{}' of '{}' given twice", name, self.plugin)));
        }
        self.entries.push(Entry { name, value, line, used: Used::default() });
        Ok(())
    }

    /// Set a parameter, replacing any earlier value of that name (command-line overrides).
    pub fn replace(&mut self, name: &str, value: Value) {
        self.entries.retain(|e| e.name != name);
        self.entries.push(Entry { name: name.to_string(), value, line: None, used: Used::default() });
    }

    /// True if a parameter with this name exists.
    pub fn has(&self, name: &str) -> bool {
        self.entries.iter().any(|e| e.name == name)
    }

    fn entry(&self, name: &str) -> Option<&Entry> {
        #[cfg(test)]
        asked_names().push(name.to_string());
        let e = self.entries.iter().find(|e| e.name == name)?;
        e.used.set(true);
        Some(e)
    }

    fn error_line(&self, line: Option<u32>, msg: String) -> Error {
        let mut loc = self.location.clone();
        if line.is_some() {
            loc.line = line;
        }
        Error::at(loc, msg)
    }

    /// An error about parameter `name` (at its line if it exists, else at the plugin's).
    pub fn error(&self, name: &str, msg: impl Into<String>) -> Error {
        let line = self.entries.iter().find(|e| e.name == name).and_then(|e| e.line);
        self.error_line(line, format!("{} '{}': {}", self.plugin, name, msg.into()))
    }

    /// An error about the plugin as a whole.
    pub fn plugin_error(&self, msg: impl Into<String>) -> Error {
        self.error_line(None, format!("{}: {}", self.plugin, msg.into()))
    }

    fn wrong_type(&self, e: &Entry, want: &str) -> Error {
        self.error_line(
            e.line,
            format!("parameter '{}' of '{}' must be a {}, not a {}", e.name, self.plugin, want, e.value.kind()),
        )
    }

    /// A float parameter (integers are accepted), if given.
    pub fn float_opt(&self, name: &str) -> Result<Option<f32>> {
        match self.entry(name) {
            None => Ok(None),
            Some(e) => match &e.value {
                Value::Float(v) => Ok(Some(*v as f32)),
                Value::Int(v) => Ok(Some(*v as f32)),
                _ => Err(self.wrong_type(e, "float")),
            },
        }
    }

    /// A float parameter with a default.
    pub fn float(&self, name: &str, default: f32) -> Result<f32> {
        Ok(self.float_opt(name)?.unwrap_or(default))
    }

    /// An integer parameter, if given.
    pub fn int_opt(&self, name: &str) -> Result<Option<i64>> {
        match self.entry(name) {
            None => Ok(None),
            Some(e) => match &e.value {
                Value::Int(v) => Ok(Some(*v)),
                Value::Float(v) if v.fract() == 0.0 => Ok(Some(*v as i64)),
                _ => Err(self.wrong_type(e, "integer")),
            },
        }
    }

    /// An integer parameter with a default.
    pub fn int(&self, name: &str, default: i64) -> Result<i64> {
        Ok(self.int_opt(name)?.unwrap_or(default))
    }

    /// A boolean parameter with a default.
    pub fn bool(&self, name: &str, default: bool) -> Result<bool> {
        match self.entry(name) {
            None => Ok(default),
            Some(e) => match &e.value {
                Value::Bool(v) => Ok(*v),
                _ => Err(self.wrong_type(e, "boolean")),
            },
        }
    }

    /// A string parameter, if given.
    pub fn string_opt(&self, name: &str) -> Result<Option<String>> {
        match self.entry(name) {
            None => Ok(None),
            Some(e) => match &e.value {
                Value::String(v) => Ok(Some(v.clone())),
                _ => Err(self.wrong_type(e, "string")),
            },
        }
    }

    /// A string parameter with a default.
    pub fn string(&self, name: &str, default: &str) -> Result<String> {
        Ok(self.string_opt(name)?.unwrap_or_else(|| default.to_string()))
    }

    /// A colour given as `<rgb>` or as a single `<float>`/`<spectrum>` value, if given.
    pub fn rgb_opt(&self, name: &str) -> Result<Option<Rgb>> {
        match self.entry(name) {
            None => Ok(None),
            Some(e) => match &e.value {
                Value::Rgb(v) => Ok(Some(*v)),
                Value::Float(v) => Ok(Some(Rgb::splat(*v as f32))),
                Value::Int(v) => Ok(Some(Rgb::splat(*v as f32))),
                _ => Err(self.wrong_type(e, "rgb")),
            },
        }
    }

    /// A colour with a default.
    pub fn rgb(&self, name: &str, default: Rgb) -> Result<Rgb> {
        Ok(self.rgb_opt(name)?.unwrap_or(default))
    }

    /// A `<point>` (or `<vector>`), if given.
    pub fn point_opt(&self, name: &str) -> Result<Option<Vec3>> {
        match self.entry(name) {
            None => Ok(None),
            Some(e) => match &e.value {
                Value::Point(v) | Value::Vector(v) => Ok(Some(*v)),
                _ => Err(self.wrong_type(e, "point")),
            },
        }
    }

    /// A `<point>` with a default.
    pub fn point(&self, name: &str, default: Vec3) -> Result<Vec3> {
        Ok(self.point_opt(name)?.unwrap_or(default))
    }

    /// A `<vector>` (or `<point>`) with a default.
    pub fn vector(&self, name: &str, default: Vec3) -> Result<Vec3> {
        self.point(name, default)
    }

    /// A `<transform>`, if given.
    pub fn transform_opt(&self, name: &str) -> Result<Option<Mat4>> {
        match self.entry(name) {
            None => Ok(None),
            Some(e) => match &e.value {
                Value::Transform(m) => Ok(Some(*m)),
                _ => Err(self.wrong_type(e, "transform")),
            },
        }
    }

    /// A `<transform>`, identity by default.
    pub fn transform(&self, name: &str) -> Result<Mat4> {
        Ok(self.transform_opt(name)?.unwrap_or(Mat4::IDENTITY))
    }

    /// A texture parameter: a nested texture, or an `<rgb>`/`<float>` constant, if given.
    pub fn texture_opt(&self, name: &str) -> Result<Option<Texture>> {
        match self.entry(name) {
            None => Ok(None),
            Some(e) => match &e.value {
                Value::Texture(t) => Ok(Some(t.clone())),
                Value::Rgb(v) => Ok(Some(Texture::constant(*v))),
                Value::Float(v) => Ok(Some(Texture::constant(Rgb::splat(*v as f32)))),
                Value::Int(v) => Ok(Some(Texture::constant(Rgb::splat(*v as f32)))),
                _ => Err(self.wrong_type(e, "texture")),
            },
        }
    }

    /// A texture parameter with a constant default.
    pub fn texture(&self, name: &str, default: Rgb) -> Result<Texture> {
        Ok(self.texture_opt(name)?.unwrap_or_else(|| Texture::constant(default)))
    }

    /// Every nested BSDF, in document order (named ones included), marked as used.
    pub fn bsdfs(&self) -> Vec<Arc<Bsdf>> {
        self.entries
            .iter()
            .filter_map(|e| match &e.value {
                Value::Bsdf(b) => {
                    e.used.set(true);
                    Some(b.clone())
                }
                _ => None,
            })
            .collect()
    }

    /// Every nested texture that was given without a parameter name (generated `_` names).
    pub fn unnamed_textures(&self) -> Vec<Texture> {
        self.entries
            .iter()
            .filter(|e| e.name.starts_with('_'))
            .filter_map(|e| match &e.value {
                Value::Texture(t) => {
                    e.used.set(true);
                    Some(t.clone())
                }
                _ => None,
            })
            .collect()
    }

    /// Refuse the first parameter that no accessor asked for.
    pub fn check_unused(&self) -> Result<()> {
        for e in &self.entries {
            if !e.used.get() {
                let what = if e.name.starts_with('_') {
                    format!("unexpected nested {} in '{}'", e.value.kind(), self.plugin)
                } else {
                    format!("unknown parameter '{}' ({}) of plugin '{}'", e.name, e.value.kind(), self.plugin)
                };
                return Err(self.error_line(e.line, what));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accessors_and_unused_check() {
        let mut p = Properties::new("diffuse", Location::new("a.xml", Some(3)));
        p.set("alpha", Value::Float(0.25), Some(4)).unwrap();
        p.set("bogus", Value::Int(1), Some(5)).unwrap();
        assert_eq!(p.float("alpha", 1.0).unwrap(), 0.25);
        assert_eq!(p.float("beta", 1.0).unwrap(), 1.0);
        let err = p.check_unused().unwrap_err();
        assert_eq!(err.location.line, Some(5));
        assert!(err.to_string().contains("bogus"), "{err}");
        assert!(p.set("alpha", Value::Float(1.0), Some(6)).is_err());
        assert!(p.string_opt("alpha").is_err());
    }
}
