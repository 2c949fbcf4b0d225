//! Scenes: Mitsuba 3 XML loading (`xml`, `loader`, `properties`, mesh readers) and the runtime
//! `Scene` that integrators query.

pub mod loader;
pub mod obj;
pub mod ply;
pub mod properties;
pub mod xml;

use std::path::{Path, PathBuf};

use crate::bsdf::Bsdf;
use crate::camera::Camera;
use crate::emitter::{Emitter, EmitterSample, LightSampler};
use crate::film::FilmSpec;
use crate::geometry::{Accel, Ray, Shape, SurfaceInteraction};
use crate::math::{Aabb, Vec2, Vec3};
use properties::Properties;

/// The `<integrator>` element: its plugin name and parameters, parsed by the integrator itself.
#[derive(Clone, Debug)]
pub struct IntegratorSpec {
    /// Plugin name, e.g. `path`.
    pub plugin: String,
    /// Its parameters.
    pub props: Properties,
}

/// A loaded scene, ready to render.
pub struct Scene {
    /// The scene file.
    pub path: PathBuf,
    /// All shapes; a hit's `shape` indexes this.
    pub shapes: Vec<Shape>,
    /// All BSDFs; `Shape::bsdf` indexes this.
    pub bsdfs: Vec<Bsdf>,
    /// All emitters; `Shape::emitter` indexes this.
    pub emitters: Vec<Emitter>,
    /// Indices of the environment emitters (`constant`, `envmap`).
    pub environment: Vec<u32>,
    /// The ray-tracing structure.
    pub accel: Accel,
    /// The camera.
    pub camera: Camera,
    /// The `<sensor>` element's properties (to rebuild the camera for another resolution).
    pub sensor_props: Properties,
    /// Film size and filter.
    pub film: FilmSpec,
    /// `sample_count` of the sensor's sampler.
    pub spp: u32,
    /// The integrator the scene asks for.
    pub integrator: IntegratorSpec,
    /// Chooses emitters for next-event estimation.
    pub light_sampler: LightSampler,
    /// Bounds of all shapes.
    pub bbox: Aabb,
}

impl Scene {
    /// Load a Mitsuba 3 XML scene file. `overrides` are Mitsuba's `-D name=value` parameters.
    pub fn load(path: &Path, overrides: &[(String, String)]) -> crate::Result<Scene> {
        loader::build_scene(&xml::parse_file(path, overrides)?)
    }

    /// Load a scene given as XML text; relative paths resolve against `base_dir`.
    pub fn load_from_str(xml: &str, base_dir: &Path, overrides: &[(String, String)]) -> crate::Result<Scene> {
        loader::build_scene(&xml::parse_str(xml, base_dir, overrides)?)
    }

    /// Closest surface hit along `ray`.
    #[inline]
    pub fn intersect(&self, ray: &Ray) -> Option<SurfaceInteraction> {
        let hit = self.accel.intersect(ray)?;
        Some(self.shapes[hit.shape as usize].interaction(ray, &hit, hit.shape))
    }

    /// True if anything blocks `ray` before `ray.tmax`.
    #[inline]
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.accel.occluded(ray)
    }

    /// Choose an emitter by power and sample a direction to it from `ref_p`.
    /// The returned sample's `pdf` includes the selection probability and `weight` is divided by
    /// it; the emitter's index comes with it. Visibility is not tested.
    pub fn sample_emitter_direction(&self, ref_p: Vec3, u_sel: f32, u: Vec2) -> Option<(EmitterSample, u32)> {
        let (idx, sel_pdf) = self.light_sampler.sample(u_sel)?;
        let mut s = self.emitters[idx].sample_direction(&self.shapes, ref_p, u)?;
        if !(sel_pdf > 0.0) {
            return None;
        }
        s.pdf *= sel_pdf;
        s.weight /= sel_pdf;
        Some((s, idx as u32))
    }

    /// Solid-angle density with which `sample_emitter_direction` would pick point `p` (normal `n`)
    /// on emitter `emitter`, or direction `d` toward an environment emitter, selection included.
    pub fn pdf_emitter_direction(&self, emitter: u32, ref_p: Vec3, p: Vec3, n: Vec3, d: Vec3) -> f32 {
        let e = &self.emitters[emitter as usize];
        if e.is_delta() {
            return 0.0;
        }
        self.light_sampler.pmf(emitter as usize) * e.pdf_direction(&self.shapes, ref_p, p, n, d)
    }
}

impl Scene {
    /// Change the film resolution, rebuilding the camera for the new aspect ratio.
    pub fn set_resolution(&mut self, width: u32, height: u32) -> crate::error::Result<()> {
        self.camera = Camera::from_props(&self.sensor_props, width, height)?;
        self.film.width = width;
        self.film.height = height;
        Ok(())
    }
}
