//! The learnt distribution (`pathguide.train`, `pathguide.Guiding`) over `render::inspect`.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use render::inspect::{self, InspectSettings, LearntField};
use render::scene::Scene;

use crate::{error, prepare, run_interruptible, worker_pool};
use render::integrator::check_budget;
// SplitMix64 (Steele, Lea and Flood 2014), the workspace's one: the documented generator of
// [`PyGuiding::sample`]. The state starts at the seed; each draw adds 0x9E3779B97F4A7C15 and
// mixes the state; a uniform float is the top 24 bits of a draw times 2⁻²⁴ (in [0, 1)).
use splitmix::SplitMix64;

/// Directions `(N, 3)` and their densities `(N,)`.
type Samples<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>);

/// A 3-vector argument (any sequence or array of 3 numbers).
fn vec3(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<[f32; 3]> {
    let a = float32_array(py, obj)?;
    let a: PyReadonlyArray1<f32> =
        a.extract().map_err(|_| PyValueError::new_err(format!("{what} must be 3 numbers (x, y, z)")))?;
    match a.as_slice()? {
        [x, y, z] => Ok([*x, *y, *z]),
        other => Err(PyValueError::new_err(format!("{what} must be 3 numbers (x, y, z), got {}", other.len()))),
    }
}

/// `numpy.ascontiguousarray(obj, dtype=numpy.float32)`.
fn float32_array<'py>(py: Python<'py>, obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let np = py.import("numpy")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", np.getattr("float32")?)?;
    np.call_method("ascontiguousarray", (obj,), Some(&kwargs))
}

/// A learnt guiding distribution, from :func:`train`.
///
/// For ``vorba``, ``product`` and ``guided`` it is the trained radiance field (records with validity radii,
/// each holding a learnt mixture of incident radiance over the sphere of directions); for ``ppg``
/// the SD-tree whose quadtrees guided the kept iteration. Positions, normals and directions are in
/// world space; directions point away from the surface, towards where the light comes from.
#[pyclass(module = "pathguide._native", name = "Guiding", frozen)]
pub struct PyGuiding {
    field: Arc<LearntField>,
    scene: Arc<Scene>,
}

#[pymethods]
impl PyGuiding {
    /// The integrator that learnt it: ``"vorba"``, ``"product"``, ``"guided"`` or ``"ppg"``.
    #[getter]
    fn integrator(&self) -> &'static str {
        self.field.name()
    }

    /// Write the field as a guiding cache file that ``render(..., load_guiding=path)`` and
    /// ``pathguide render --load-guiding`` read (``vorba``/``product``/``guided`` only: ``ppg`` has no cache
    /// format and raises ``PathguideError``).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let (field, scene) = (self.field.clone(), self.scene.clone());
        py.allow_threads(move || field.save(&scene, &path)).map_err(error)
    }

    /// Density per steradian of the learnt incident-radiance distribution at ``position`` with
    /// unit ``normal`` (the side the light arrives from), for each row of ``directions`` (an
    /// ``(N, 3)`` array of unit world directions). Returns an ``(N,)`` float32 array; 0 where
    /// nothing was learnt (no valid record near ``position``).
    fn pdf<'py>(
        &self,
        py: Python<'py>,
        position: &Bound<'py, PyAny>,
        normal: &Bound<'py, PyAny>,
        directions: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let p = vec3(py, position, "position")?;
        let n = vec3(py, normal, "normal")?;
        let d = float32_array(py, directions)?;
        let shape: Vec<usize> = d.getattr("shape")?.extract()?;
        if shape.len() != 2 || shape[1] != 3 {
            return Err(PyValueError::new_err(format!("directions must be an (N, 3) array, got shape {shape:?}")));
        }
        let d: PyReadonlyArray2<f32> = d.extract()?;
        let dirs: Vec<[f32; 3]> = d.as_array().rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
        let field = self.field.clone();
        let pdfs = py.allow_threads(move || dirs.iter().map(|d| field.pdf(p, n, *d)).collect::<Vec<f32>>());
        Ok(PyArray1::from_vec(py, pdfs))
    }

    /// Draw ``count`` directions from the learnt distribution at ``position`` with unit
    /// ``normal``. Returns ``(directions, pdfs)``: an ``(count, 3)`` float32 array of unit world
    /// directions and the ``(count,)`` densities :meth:`pdf` gives them. A failed draw (no record
    /// at ``position``) gives a NaN direction with density 0.
    ///
    /// The uniforms come from SplitMix64 seeded with ``seed`` (state = seed; a draw adds
    /// 0x9E3779B97F4A7C15 and mixes; a uniform is the top 24 bits × 2⁻²⁴); sample ``i`` uses draws
    /// ``3i, 3i+1, 3i+2``, so the same seed gives the same directions on every machine.
    #[pyo3(signature = (position, normal, count, seed = 0))]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        position: &Bound<'py, PyAny>,
        normal: &Bound<'py, PyAny>,
        count: usize,
        seed: u64,
    ) -> PyResult<Samples<'py>> {
        let p = vec3(py, position, "position")?;
        let n = vec3(py, normal, "normal")?;
        let field = self.field.clone();
        let (dirs, pdfs) = py.allow_threads(move || {
            let mut rng = SplitMix64::new(seed);
            let mut dirs = Vec::with_capacity(count * 3);
            let mut pdfs = Vec::with_capacity(count);
            for _ in 0..count {
                let u = [rng.next_f32(), rng.next_f32(), rng.next_f32()];
                match field.sample(p, n, u) {
                    Some((d, pdf)) => {
                        dirs.extend_from_slice(&d);
                        pdfs.push(pdf);
                    }
                    None => {
                        dirs.extend_from_slice(&[f32::NAN; 3]);
                        pdfs.push(0.0);
                    }
                }
            }
            (dirs, pdfs)
        });
        let dirs = PyArray1::from_vec(py, dirs).reshape([count, 3])?;
        Ok((dirs, PyArray1::from_vec(py, pdfs)))
    }

    /// The spatial records: a dict of ``position`` ``(N, 3)``, ``normal`` ``(N, 3)`` and
    /// ``radius`` ``(N,)`` float32 arrays. ``vorba``/``product``/``guided``: the records' validity spheres;
    /// ``ppg``: the S-tree leaves (box centre, normal 0, radius half the box diagonal).
    fn records<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let records = self.field.records();
        let k = records.len();
        let position: Vec<f32> = records.iter().flat_map(|r| r.position).collect();
        let normal: Vec<f32> = records.iter().flat_map(|r| r.normal).collect();
        let radius: Vec<f32> = records.iter().map(|r| r.radius).collect();
        let d = PyDict::new(py);
        d.set_item("position", PyArray1::from_vec(py, position).reshape([k, 3])?)?;
        d.set_item("normal", PyArray1::from_vec(py, normal).reshape([k, 3])?)?;
        d.set_item("radius", PyArray1::from_vec(py, radius))?;
        Ok(d)
    }

    /// What ``pathguide inspect`` pictures, as arrays: at the first non-delta vertex seen
    /// through ``pixel`` ``(x, y)``, the learnt incident-radiance distribution, the BSDF lobe
    /// mixture, their reduced product, the density the integrator samples, and the brute-force
    /// truth (``truth_spp`` path samples per direction pixel), each a density per steradian.
    ///
    /// Returns a dict: ``"disk"`` and ``"latlong"`` map names (``learnt``, ``bsdf_mixture``,
    /// ``bsdf``, ``product``, ``sampling``, ``truth_radiance``, ``truth_radiance_all``, ``truth_product``,
    /// ``truth_full``;
    /// those that apply) to float32 arrays of ``disk_size``² or ``latlong`` ``(width, height)``
    /// pixels (row 0 at the top, NaN outside the disk); ``"correlations"`` maps
    /// ``"view:a:b"`` to the solid-angle weighted Pearson correlation of maps ``a`` and ``b``;
    /// ``"vertex"`` (position, normal, depth), ``"record"`` (or None), ``"guide"``, ``"target"``
    /// and ``"notes"``. The disk is the equal-area Lambert disk of the hemisphere around the
    /// vertex's normal; the lat-long view covers the sphere, polar angle down the rows.
    /// Interruptible with Ctrl-C; the GIL is released meanwhile.
    #[pyo3(signature = (pixel, truth_spp = 256, disk_size = 64, latlong = (128, 64), seed = 0, threads = None))]
    #[allow(clippy::too_many_arguments)]
    fn inspect<'py>(
        &self,
        py: Python<'py>,
        pixel: (u32, u32),
        truth_spp: u32,
        disk_size: u32,
        latlong: (u32, u32),
        seed: u64,
        threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyDict>> {
        check_budget(None, None, threads).map_err(error)?;
        let pool = worker_pool(threads)?;
        let (field, scene) = (self.field.clone(), self.scene.clone());
        let settings = InspectSettings { disk_size, latlong, truth_spp, seed };
        let ins = run_interruptible(py, pool, move || inspect::inspect(&scene, &field, pixel, &settings, &|_| ()))?;
        let out = PyDict::new(py);
        for view in ["disk", "latlong"] {
            let maps = PyDict::new(py);
            for m in ins.maps.iter().filter(|m| m.view.name() == view) {
                let (w, h) = (m.view.width() as usize, m.view.height() as usize);
                maps.set_item(m.name, PyArray1::from_vec(py, m.values.clone()).reshape([h, w])?)?;
            }
            out.set_item(view, maps)?;
        }
        let correlations = PyDict::new(py);
        for c in &ins.correlations {
            correlations.set_item(format!("{}:{}:{}", c.view.name(), c.a, c.b), c.value)?;
        }
        out.set_item("correlations", correlations)?;
        let vertex = PyDict::new(py);
        vertex.set_item("position", ins.vertex.si.p.to_array().to_vec())?;
        vertex.set_item("normal", ins.vertex.normal().to_array().to_vec())?;
        vertex.set_item("depth", ins.vertex.depth)?;
        out.set_item("vertex", vertex)?;
        match ins.record {
            Some(r) => {
                let record = PyDict::new(py);
                record.set_item("position", r.position.to_vec())?;
                record.set_item("normal", r.normal.to_vec())?;
                record.set_item("radius", r.radius)?;
                record.set_item("index", ins.record_index)?;
                out.set_item("record", record)?;
            }
            None => out.set_item("record", py.None())?,
        }
        out.set_item("guide", &ins.guide)?;
        out.set_item("target", &ins.target)?;
        out.set_item("notes", ins.notes.clone())?;
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!("Guiding('{}', {} records)", self.field.name(), self.field.records().len())
    }
}

/// Learn the guiding distribution of ``integrator`` on ``scene`` as a render with the same
/// arguments would, without rendering the final image: ``vorba`` and ``product`` run their
/// photon/importon training passes (or read ``load_guiding``), ``guided`` renders (it learns from
/// its camera paths) and keeps its field, ``ppg`` renders its iterations and keeps the SD-tree. ``path`` learns nothing: ``PathguideError``.
///
/// Arguments as for :func:`render` (``time`` bounds the training as in a render with that
/// budget; ``spp`` matters for ``ppg`` only). Returns a :class:`Guiding`. Interruptible with
/// Ctrl-C; the GIL is released meanwhile.
#[pyfunction]
#[pyo3(signature = (scene, integrator = Some("product".to_string()), spp = None, time = None, seed = 0, threads = None, load_guiding = None, **options))]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    integrator: Option<String>,
    spp: Option<i64>,
    time: Option<f64>,
    seed: u64,
    threads: Option<usize>,
    load_guiding: Option<PathBuf>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyGuiding> {
    let job = prepare(py, scene, integrator, spp, time, seed, threads, load_guiding, None, options)?;
    let scene = job.scene.clone();
    let (field, _) =
        job.run(py, |scene, integrator, settings| LearntField::train(scene, integrator, settings, &|_| ()))?;
    Ok(PyGuiding { field: Arc::new(field), scene })
}

/// Add the guiding API to the module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyGuiding>()?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    Ok(())
}
