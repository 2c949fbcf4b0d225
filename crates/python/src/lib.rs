//! `pathguide._native`: the Python bindings of the pathguide renderer (PyO3 + numpy).
//!
//! The pure-Python package `pathguide` (python/pathguide) re-exports everything here. Renders
//! run on a worker thread with their own rayon pool while the calling thread waits without the
//! GIL, checking for signals (Ctrl-C) every few milliseconds; an interrupt sets the render's
//! [`Cancel`] flag, waits for the worker to stop and raises `KeyboardInterrupt`.

mod guiding;

use std::path::PathBuf;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use render::film::Image;
use render::integrator::stats::{stats_fields, StatValue, StatsContext, STATS_KEYS};
use render::integrator::{self, check_budget, Cancel, Integrator, RenderOutput, RenderSettings};
use render::metrics::ReferenceNoise;
use render::scene::Scene;

create_exception!(
    _native,
    PathguideError,
    PyRuntimeError,
    "An error reported by the pathguide renderer: the renderer's one-line message, naming the file \
     and line where known (e.g. a scene that cannot be read, an unknown integrator or parameter, an \
     invalid sample count)."
);

/// The renderer's error as a Python exception.
pub(crate) fn error(e: render::Error) -> PyErr {
    PathguideError::new_err(e.to_string())
}

/// How often the waiting thread checks for signals.
const POLL: Duration = Duration::from_millis(20);

/// A loaded Mitsuba 3 scene.
///
/// ``Scene(path, defines=None, resolution=None)`` reads the scene file ``path`` (XML, Mitsuba 3
/// format). ``defines`` sets scene ``<default>`` parameters as Mitsuba's (and the CLI's) ``-D
/// name=value`` does; values may be ``str``, ``int``, ``float`` or ``bool``. ``resolution``
/// ``(width, height)`` overrides the film size (as ``--resolution WxH``).
///
/// Raises ``PathguideError`` with the renderer's one-line message (file and line) when the scene
/// cannot be loaded. A scene can be rendered many times, also from several threads.
#[pyclass(module = "pathguide._native", name = "Scene", frozen)]
pub struct PyScene {
    pub(crate) scene: Arc<Scene>,
    path: PathBuf,
    load_seconds: f64,
    /// The `defines` it was loaded with, as strings.
    defines: Vec<(String, String)>,
    /// The `resolution` override it was loaded with.
    resolution: Option<(u32, u32)>,
}

#[pymethods]
impl PyScene {
    #[new]
    #[pyo3(signature = (path, defines = None, resolution = None))]
    fn new(
        py: Python<'_>,
        path: PathBuf,
        defines: Option<&Bound<'_, PyDict>>,
        resolution: Option<(i64, i64)>,
    ) -> PyResult<PyScene> {
        let defines = match defines {
            Some(d) => key_values(d)?,
            None => Vec::new(),
        };
        let resolution = resolution
            .map(|(w, h)| {
                let max = render::film::MAX_FILM_SIDE as i64;
                if (1..=max).contains(&w) && (1..=max).contains(&h) {
                    Ok((w as u32, h as u32))
                } else {
                    Err(PyValueError::new_err(format!(
                        "resolution must be (width, height) with integers between 1 and {max}, got ({w}, {h})"
                    )))
                }
            })
            .transpose()?;
        let start = Instant::now();
        let p = path.clone();
        let d = defines.clone();
        let scene = py
            .allow_threads(move || {
                let mut scene = Scene::load(&p, &d)?;
                if let Some((w, h)) = resolution {
                    scene.set_resolution(w, h)?;
                }
                Ok(scene)
            })
            .map_err(error)?;
        Ok(PyScene { scene: Arc::new(scene), path, load_seconds: start.elapsed().as_secs_f64(), defines, resolution })
    }

    /// The ``defines`` the scene was loaded with (values as the strings the renderer was given).
    #[getter]
    fn defines<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.defines {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// The ``resolution`` override ``(width, height)`` the scene was loaded with, or ``None``.
    #[getter]
    fn resolution(&self) -> Option<(u32, u32)> {
        self.resolution
    }

    /// Film width in pixels.
    #[getter]
    fn width(&self) -> u32 {
        self.scene.film.width
    }

    /// Film height in pixels.
    #[getter]
    fn height(&self) -> u32 {
        self.scene.film.height
    }

    /// The scene file, as given.
    #[getter]
    fn path(&self) -> String {
        self.path.display().to_string()
    }

    /// The scene's sample count per pixel (its sampler's ``sample_count``), what ``render`` uses
    /// when neither ``spp`` nor ``time`` is given.
    #[getter]
    fn spp(&self) -> u32 {
        self.scene.spp.max(1)
    }

    /// The name of the scene's own ``<integrator>`` plugin.
    #[getter]
    fn integrator(&self) -> String {
        self.scene.integrator.plugin.clone()
    }

    /// Seconds it took to load the scene.
    #[getter]
    fn load_seconds(&self) -> f64 {
        self.load_seconds
    }

    fn __repr__(&self) -> String {
        format!("Scene('{}', {}x{})", self.path.display(), self.scene.film.width, self.scene.film.height)
    }
}

/// The result of :func:`render`.
///
/// Attributes:
///     image: the rendered linear RGB image, an ``(height, width, 3)`` C-contiguous ``float32``
///         numpy array, row 0 at the top.
///     variance: the per-pixel variance estimate of ``image`` (same shape and type).
///     stats: a dict with exactly the keys and meaning of ``pathguide render --stats`` JSON (see
///         ``STATS_KEYS``); ``output`` is ``None`` as nothing was written.
///     spp: the samples per pixel rendered (for ``ppg``: of the kept last iteration).
#[pyclass(module = "pathguide._native", name = "RenderResult", frozen)]
pub struct RenderResult {
    #[pyo3(get)]
    image: Py<PyArray3<f32>>,
    #[pyo3(get)]
    variance: Py<PyArray3<f32>>,
    #[pyo3(get)]
    stats: Py<PyDict>,
    #[pyo3(get)]
    spp: u32,
}

#[pymethods]
impl RenderResult {
    fn __repr__(&self, py: Python<'_>) -> String {
        let shape = self.image.bind(py).shape().to_vec();
        format!("RenderResult(image {}x{}, spp {})", shape[1], shape[0], self.spp)
    }
}

/// A Python option or define value as the string the CLI would be given: ``True`` → ``"true"``,
/// ints and floats as Python prints them (``str()``), strings and paths as they are.
fn option_string(key: &str, v: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(b) = v.downcast::<PyBool>() {
        return Ok(if b.is_true() { "true" } else { "false" }.to_string());
    }
    if v.is_instance_of::<PyInt>() || v.is_instance_of::<PyFloat>() || v.is_instance_of::<PyString>() {
        return Ok(v.str()?.to_string());
    }
    if let Ok(p) = v.extract::<PathBuf>() {
        return Ok(p.display().to_string());
    }
    // numpy scalars and other numbers.
    if let Ok(i) = v.extract::<i64>() {
        return Ok(i.to_string());
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(PyFloat::new(v.py(), f).str()?.to_string());
    }
    Err(PyTypeError::new_err(format!(
        "value of '{key}' must be a bool, int, float or str, not {}",
        v.get_type().name()?
    )))
}

/// `key=value` pairs of a dict, values as [`option_string`].
fn key_values(d: &Bound<'_, PyDict>) -> PyResult<Vec<(String, String)>> {
    d.iter()
        .map(|(k, v)| {
            let k: String = k.extract().map_err(|_| PyTypeError::new_err("option and define names must be str"))?;
            let v = option_string(&k, &v)?;
            Ok((k, v))
        })
        .collect()
}

/// The scene argument of `render`/`train`: a `Scene`, or a path to load.
fn scene_arg(py: Python<'_>, scene: &Bound<'_, PyAny>) -> PyResult<Py<PyScene>> {
    if let Ok(s) = scene.downcast::<PyScene>() {
        return Ok(s.clone().unbind());
    }
    let path: PathBuf = scene
        .extract()
        .map_err(|_| PyTypeError::new_err("scene must be a pathguide.Scene or a path to a scene file"))?;
    Py::new(py, PyScene::new(py, path, None, None)?)
}

/// Everything a render or a training needs, checked as the CLI checks it.
pub(crate) struct Job {
    pub(crate) scene: Arc<Scene>,
    pub(crate) scene_path: PathBuf,
    pub(crate) load_seconds: f64,
    pub(crate) integrator: Integrator,
    pub(crate) settings: RenderSettings,
    pub(crate) pool: rayon::ThreadPool,
}

/// What the statistics of a job need once its pool has run it ([`Job::run`]).
pub(crate) struct Ran {
    scene_path: PathBuf,
    integrator: &'static str,
    width: u32,
    height: u32,
    threads: usize,
    load_seconds: f64,
}

impl Job {
    /// Run `work` on the job's scene, integrator and settings in its thread pool, interruptibly
    /// ([`run_interruptible`]).
    pub(crate) fn run<T: Send + 'static>(
        self,
        py: Python<'_>,
        work: impl FnOnce(&Scene, &Integrator, &RenderSettings) -> render::Result<T> + Send + 'static,
    ) -> PyResult<(T, Ran)> {
        let ran = Ran {
            scene_path: self.scene_path,
            integrator: self.integrator.name(),
            width: self.scene.film.width,
            height: self.scene.film.height,
            threads: self.pool.current_num_threads(),
            load_seconds: self.load_seconds,
        };
        let (scene, integrator, settings) = (self.scene, self.integrator, self.settings);
        let out = run_interruptible(py, self.pool, move || work(&scene, &integrator, &settings))?;
        Ok((out, ran))
    }
}

impl Ran {
    /// The render's statistics (``STATS_KEYS``), as the CLI's `--stats` writes them.
    fn stats<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
        started: Instant,
        out: &RenderOutput,
    ) -> PyResult<Bound<'py, PyDict>> {
        let context = StatsContext {
            integrator: self.integrator,
            scene: &self.scene_path,
            output: None,
            width: self.width,
            height: self.height,
            seed,
            threads: self.threads,
            seconds_loading: self.load_seconds,
            seconds_wall: self.load_seconds + started.elapsed().as_secs_f64(),
        };
        stats_dict(py, &stats_fields(&context, out))
    }
}

/// Build the integrator and settings of a render, with the CLI's checks and messages.
#[allow(clippy::too_many_arguments)]
pub(crate) fn prepare(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    integrator: Option<String>,
    spp: Option<i64>,
    time: Option<f64>,
    seed: u64,
    threads: Option<usize>,
    load_guiding: Option<PathBuf>,
    save_guiding: Option<PathBuf>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Job> {
    let start = Instant::now();
    if spp.is_some() && time.is_some() {
        return Err(PyValueError::new_err("spp and time exclude each other: give one of them"));
    }
    check_budget(spp, time, threads).map_err(error)?;
    let options = match options {
        Some(d) => key_values(d)?,
        None => Vec::new(),
    };
    let scene = scene_arg(py, scene)?;
    let scene = scene.get();
    let name = integrator.unwrap_or_else(|| scene.scene.integrator.plugin.clone());
    let integrator = Integrator::new(&name, Some(&scene.scene.integrator.props), &options).map_err(|e| {
        let e = if e.location.file.is_none() { e.with_file(&scene.path) } else { e };
        error(e)
    })?;
    if load_guiding.is_some() || save_guiding.is_some() {
        integrator.entry().require_cache("--save-guiding and --load-guiding need").map_err(error)?;
    }
    let settings = RenderSettings {
        spp: spp.map_or(scene.scene.spp.max(1), |s| s as u32),
        time_budget: time,
        seed,
        spp_per_pass: 0,
        load_guiding,
        save_guiding,
        first_sample: 0,
    };
    let pool = worker_pool(threads)?;
    Ok(Job {
        scene: scene.scene.clone(),
        scene_path: scene.path.clone(),
        load_seconds: scene.load_seconds + start.elapsed().as_secs_f64(),
        integrator,
        settings,
        pool,
    })
}

/// The worker threads of a render: `threads` of them, or one per core.
pub(crate) fn worker_pool(threads: Option<usize>) -> PyResult<rayon::ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new().thread_name(|i| format!("pathguide-{i}"));
    if let Some(t) = threads {
        b = b.num_threads(t);
    }
    b.build().map_err(|e| error(render::Error::msg(format!("cannot start worker threads: {e}"))))
}

/// Run `work` on a worker thread inside `pool`, with a [`Cancel`] flag installed, while this
/// thread waits without the GIL and checks for signals between short waits. A signal whose
/// handler raises (Ctrl-C: `KeyboardInterrupt`) cancels the work, waits for the worker to stop
/// and is raised here.
pub(crate) fn run_interruptible<T: Send + 'static>(
    py: Python<'_>,
    pool: rayon::ThreadPool,
    work: impl FnOnce() -> render::Result<T> + Send + 'static,
) -> PyResult<T> {
    let cancel = Cancel::new();
    let flag = cancel.clone();
    let (tx, rx) = mpsc::channel();
    let worker = std::thread::Builder::new()
        .name("pathguide-render".into())
        .spawn(move || {
            let result = pool.install(|| flag.scope(work));
            let _ = tx.send(result);
        })
        .map_err(|e| PathguideError::new_err(format!("cannot start the render thread: {e}")))?;
    let mut rx = rx;
    loop {
        // `Receiver` is `Send` but not `Sync`: move it into the GIL-free wait and back.
        let (received, back) = py.allow_threads(move || (rx.recv_timeout(POLL), rx));
        rx = back;
        match received {
            Ok(result) => {
                let _ = py.allow_threads(|| worker.join());
                return result.map_err(error);
            }
            Err(RecvTimeoutError::Disconnected) => {
                let _ = py.allow_threads(|| worker.join());
                return Err(PathguideError::new_err("internal error: the render thread panicked"));
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
        if let Err(e) = py.check_signals() {
            cancel.cancel();
            let _ = py.allow_threads(|| worker.join());
            return Err(e);
        }
    }
}

/// An image as an `(height, width, 3)` float32 array.
pub(crate) fn image_to_array<'py>(py: Python<'py>, image: &Image) -> Bound<'py, PyArray3<f32>> {
    let (w, h) = (image.width as usize, image.height as usize);
    Array3::from_shape_fn((h, w, 3), |(y, x, c)| image.data[y * w + x][c]).into_pyarray(py)
}

/// An `(height, width, 3)` array (any real dtype, converted to float32) or a path to an OpenEXR
/// file as an image; `what` names the argument in errors.
fn image_arg(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<ImageArg> {
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        let path: PathBuf = obj.extract()?;
        let image = Image::read_exr(&path).map_err(error)?;
        return Ok((image, Some(path.display().to_string())));
    }
    let np = py.import("numpy")?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", np.getattr("float32")?)?;
    let array = np.call_method("ascontiguousarray", (obj,), Some(&kwargs))?;
    let ndim: usize = array.getattr("ndim")?.extract()?;
    let shape: Vec<usize> = array.getattr("shape")?.extract()?;
    if ndim != 3 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array of shape (height, width, 3), got shape {shape:?}"
        )));
    }
    let a: PyReadonlyArray3<f32> = array.extract()?;
    let v = a.as_array();
    let (h, w) = (shape[0], shape[1]);
    let max = render::film::MAX_FILM_SIDE as usize;
    if w > max || h > max {
        return Err(PyValueError::new_err(format!("{what} is larger than {max} pixels on a side")));
    }
    let mut image = Image::new(w as u32, h as u32);
    for y in 0..h {
        for x in 0..w {
            image.data[y * w + x] = render::spectrum::Rgb::new(v[[y, x, 0]], v[[y, x, 1]], v[[y, x, 2]]);
        }
    }
    Ok((image, None))
}

/// An image argument and the file it was read from (`None` for an array).
type ImageArg = (Image, Option<String>);

/// The test and reference images of a comparison, of equal size.
fn image_pair(py: Python<'_>, test: &Bound<'_, PyAny>, reference: &Bound<'_, PyAny>) -> PyResult<(ImageArg, ImageArg)> {
    let t = image_arg(py, test, "test")?;
    let r = image_arg(py, reference, "reference")?;
    if (t.0.width, t.0.height) != (r.0.width, r.0.height) {
        return Err(PyValueError::new_err(format!(
            "test and reference differ in shape: ({}, {}, 3) vs ({}, {}, 3)",
            t.0.height, t.0.width, r.0.height, r.0.width
        )));
    }
    Ok((t, r))
}

/// The shared statistics as a Python dict.
fn stats_dict<'py>(py: Python<'py>, fields: &[(&'static str, StatValue)]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in fields {
        match v {
            StatValue::UInt(i) => d.set_item(k, i)?,
            StatValue::Float(f) => d.set_item(k, f)?,
            StatValue::Str(s) => d.set_item(k, s)?,
            StatValue::Null => d.set_item(k, py.None())?,
            StatValue::Floats(v) => d.set_item(k, PyList::new(py, v)?)?,
            StatValue::Passes(p) => {
                let list = PyList::empty(py);
                for (seconds, spp) in p {
                    let pass = PyDict::new(py);
                    pass.set_item("seconds", seconds)?;
                    pass.set_item("spp", spp)?;
                    list.append(pass)?;
                }
                d.set_item(k, list)?
            }
        }
    }
    Ok(d)
}

/// Render a scene.
///
/// Args:
///     scene: a :class:`Scene`, or the path of a scene file to load.
///     integrator: ``"path"``, ``"vorba"``, ``"product"``, ``"guided"`` or ``"ppg"`` (``None``: the scene's own).
///     spp: samples per pixel. With neither ``spp`` nor ``time`` the scene's sample count is
///         used, as by the CLI.
///     time: wall-clock budget in seconds, training included: whole passes are rendered until it
///         is spent (excludes ``spp``).
///     seed: the random seed. The same scene, seed and sample count give a bit-identical image at
///         any thread count.
///     threads: worker threads (``None``: one per core).
///     load_guiding: guided integrators: render with the guiding cache in this file instead of
///         training (``--load-guiding``).
///     save_guiding: guided integrators: write the trained guiding cache to this file
///         (``--save-guiding``).
///     chunks: sample-count renders: render the samples in at most this many passes of
///         ``ceil(spp / chunks)`` samples per pixel, each summed on its own and merged in order —
///         the order ``pathguide.distributed.render(..., chunks=chunks)`` merges its chunks in, so
///         both give the same image bit for bit (``None``: the renderer's own passes, which a
///         distributed render with ``chunks=None`` uses too).
///     **options: integrator parameters, as ``--opt key=value`` (e.g. ``max_depth=8,
///         passes=5, bsdf_fraction=0.3``); ``True``/``False`` become ``"true"``/``"false"``, numbers
///         are passed as Python prints them.
///
/// Returns:
///     RenderResult: the image, its variance, the statistics and the sample count.
///
/// Raises:
///     PathguideError: with the renderer's one-line message (bad scene, unknown integrator or
///         parameter, ``spp`` or ``time`` out of range, unreadable cache ...).
///     KeyboardInterrupt: on Ctrl-C; the render stops within a tile row and returns nothing.
///
/// The GIL is released while rendering.
#[pyfunction]
#[pyo3(name = "render", signature = (scene, integrator = Some("product".to_string()), spp = None, time = None, seed = 0, threads = None, load_guiding = None, save_guiding = None, chunks = None, **options))]
#[allow(clippy::too_many_arguments)]
fn render_py(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    integrator: Option<String>,
    spp: Option<i64>,
    time: Option<f64>,
    seed: u64,
    threads: Option<usize>,
    load_guiding: Option<PathBuf>,
    save_guiding: Option<PathBuf>,
    chunks: Option<i64>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<RenderResult> {
    let started = Instant::now();
    let mut job = prepare(py, scene, integrator, spp, time, seed, threads, load_guiding, save_guiding, options)?;
    if let Some(c) = chunks {
        job.settings.spp_per_pass = chunk_spp(c, job.settings.spp, time)?;
    }
    let (out, ran) =
        job.run(py, |scene, integrator, settings| integrator::render(scene, integrator, settings, &|_| ()))?;
    let stats = ran.stats(py, seed, started, &out)?;
    Ok(RenderResult {
        image: image_to_array(py, &out.image).unbind(),
        variance: image_to_array(py, &out.variance).unbind(),
        stats: stats.unbind(),
        spp: out.spp,
    })
}

/// Samples per pixel of a pass when `spp` samples are split into at most `chunks` passes.
fn chunk_spp(chunks: i64, spp: u32, time: Option<f64>) -> PyResult<u32> {
    if time.is_some() {
        return Err(PyValueError::new_err("chunks needs a sample count (spp), not a time budget"));
    }
    if chunks < 1 || chunks > integrator::MAX_SPP as i64 {
        return Err(PyValueError::new_err(format!(
            "chunks must be between 1 and {}, got {chunks}",
            integrator::MAX_SPP
        )));
    }
    Ok(spp.div_ceil(chunks as u32))
}

/// The sample ranges ``[(first, end), ...]`` of the passes a local render with these arguments
/// sums in order (see ``render(chunks=...)``): the chunks of ``pathguide.distributed.render``.
#[pyfunction]
#[pyo3(name = "_sample_passes", signature = (scene, integrator, spp, chunks = None, load_guiding = None, **options))]
fn sample_passes_py(
    py: Python<'_>,
    scene: &Bound<'_, PyAny>,
    integrator: Option<String>,
    spp: Option<i64>,
    chunks: Option<i64>,
    load_guiding: Option<PathBuf>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Vec<(u64, u64)>> {
    let mut job = prepare(py, scene, integrator, spp, None, 0, Some(1), load_guiding, None, options)?;
    if let Some(c) = chunks {
        job.settings.spp_per_pass = chunk_spp(c, job.settings.spp, None)?;
    }
    integrator::sample_passes(&job.scene, &job.integrator, &job.settings).map_err(error)
}

/// Render the samples ``first .. first + spp`` of every pixel in one pass; returns the film's
/// exact sums (``Film::to_bytes``) and the render's statistics (``STATS_KEYS``). One chunk of
/// ``pathguide.distributed.render``; interruptible like :func:`render`.
#[pyfunction]
#[pyo3(name = "_render_chunk", signature = (scene, integrator, first, spp, seed = 0, threads = None, load_guiding = None, **options))]
#[allow(clippy::too_many_arguments)]
fn render_chunk_py<'py>(
    py: Python<'py>,
    scene: &Bound<'py, PyAny>,
    integrator: Option<String>,
    first: u64,
    spp: i64,
    seed: u64,
    threads: Option<usize>,
    load_guiding: Option<PathBuf>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyDict>)> {
    let started = Instant::now();
    let mut job = prepare(py, scene, integrator, Some(spp), None, seed, threads, load_guiding, None, options)?;
    job.settings.first_sample = first;
    job.settings.spp_per_pass = job.settings.spp;
    let ((out, film), ran) = job.run(py, |scene, integrator, settings| {
        integrator::render_film(scene, integrator, settings, &|_| ()).map(|(o, f)| (o, f.to_bytes()))
    })?;
    let stats = ran.stats(py, seed, started, &out)?;
    Ok((PyBytes::new(py, &film), stats))
}

/// Films (``_render_chunk``'s bytes) added in the order they are given, from a zero film: the
/// merge of ``pathguide.distributed.render``.
#[pyclass(module = "pathguide._native", name = "_FilmSum")]
pub struct FilmSum {
    film: Option<render::film::Film>,
    merged: usize,
}

#[pymethods]
impl FilmSum {
    #[new]
    fn new() -> FilmSum {
        FilmSum { film: None, merged: 0 }
    }

    /// Add the next film (the films must come in chunk order).
    fn add(&mut self, py: Python<'_>, film: &[u8]) -> PyResult<()> {
        let next = py.allow_threads(|| render::film::Film::from_bytes(film)).map_err(error)?;
        // From a zero film, as the local render's passes are.
        let film = self.film.get_or_insert_with(|| {
            render::film::Film::new(&render::film::FilmSpec {
                width: next.width,
                height: next.height,
                filter: next.filter,
            })
        });
        py.allow_threads(|| film.merge_film(&next)).map_err(error)?;
        self.merged += 1;
        Ok(())
    }

    /// Films merged so far.
    #[getter]
    fn merged(&self) -> usize {
        self.merged
    }

    /// The developed image and variance with ``stats`` (``image_mean`` is set from the image)
    /// and ``spp`` as a :class:`RenderResult`.
    fn result(&self, py: Python<'_>, stats: &Bound<'_, PyDict>, spp: u32) -> PyResult<RenderResult> {
        let film = self.film.as_ref().ok_or_else(|| PyValueError::new_err("no film was merged"))?;
        let (image, variance) = py.allow_threads(|| (film.develop(), film.develop_variance()));
        stats.set_item("image_mean", PyList::new(py, image.mean())?)?;
        Ok(RenderResult {
            image: image_to_array(py, &image).unbind(),
            variance: image_to_array(py, &variance).unbind(),
            stats: stats.clone().unbind(),
            spp,
        })
    }
}

/// The `halves` argument of `relmse`/`compare`: a pair `(a, b)` of arrays or paths of the
/// reference's size, and the noise estimate from them; the files they were read from.
fn halves_arg(
    py: Python<'_>,
    halves: Option<&Bound<'_, PyAny>>,
    reference: &Image,
) -> PyResult<Option<(ReferenceNoise, [Option<String>; 2])>> {
    let Some(h) = halves.filter(|h| !h.is_none()) else { return Ok(None) };
    let pair: Vec<Bound<'_, PyAny>> = match h.extract() {
        Ok(v) if !h.is_instance_of::<PyString>() => v,
        _ => return Err(PyValueError::new_err("halves must be a pair (a, b) of arrays or paths")),
    };
    if pair.len() != 2 {
        return Err(PyValueError::new_err(format!(
            "halves must be a pair (a, b) of arrays or paths, got {} items",
            pair.len()
        )));
    }
    let mut images = Vec::with_capacity(2);
    for (k, obj) in pair.iter().enumerate() {
        let what = format!("halves[{k}]");
        let (img, path) = image_arg(py, obj, &what)?;
        if (img.width, img.height) != (reference.width, reference.height) {
            return Err(PyValueError::new_err(format!(
                "{}{what} and reference differ in shape: ({}, {}, 3) vs ({}, {}, 3)",
                path.as_ref().map(|p| format!("{p}: ")).unwrap_or_default(),
                img.height,
                img.width,
                reference.height,
                reference.width
            )));
        }
        images.push((img, path));
    }
    let noise =
        ReferenceNoise::from_halves(&images[0].0, &images[1].0).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let [(_, pa), (_, pb)]: [ImageArg; 2] = images.try_into().map_err(|_| PyValueError::new_err("two halves"))?;
    Ok(Some((noise, [pa, pb])))
}

/// relMSE of ``test`` against ``reference``: the mean over pixels and channels of
/// (I−R)²/(R²+0.01), the renderer's own metric (``render::metrics``, what ``pathguide compare``
/// and ``pathguide bench`` report). With ``trimmed=True`` the largest 0.1 % of the per-value errors
/// are dropped first (Ruppert et al. 2020).
///
/// With ``halves=(a, b)``, the reference's two independent halves (R = (a+b)/2, each with half
/// its samples), the result is the *noise-corrected* relMSE, the reference's own noise removed:
/// the mean of ((I−R)² − (a−b)²/4)/(R²+0.01) (trimmed: over the values the trimmed relMSE keeps,
/// i.e. the largest 0.1 % of the plain per-value errors dropped). It can be ≤ 0 when the render's
/// error is below the reference's noise. Unlike ``pathguide compare``, nothing is looked for
/// beside a reference file: pass the halves.
///
/// ``test``, ``reference`` and the halves are ``(height, width, 3)`` arrays (float32 or float64;
/// computed from their float32 values) or paths to OpenEXR files. Non-finite values count as an
/// error of 0.
///
/// Raises:
///     ValueError: when the shapes differ or are not ``(height, width, 3)``, or ``halves`` is not
///         a pair.
#[pyfunction]
#[pyo3(signature = (test, reference, trimmed = false, halves = None))]
fn relmse(
    py: Python<'_>,
    test: &Bound<'_, PyAny>,
    reference: &Bound<'_, PyAny>,
    trimmed: bool,
    halves: Option<&Bound<'_, PyAny>>,
) -> PyResult<f64> {
    let ((t, _), (r, _)) = image_pair(py, test, reference)?;
    let noise = halves_arg(py, halves, &r)?;
    let m = render::metrics::relmse_all(&t, &r, noise.as_ref().map(|n| &n.0))
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(match (trimmed, noise.is_some()) {
        (false, false) => m.plain,
        (true, false) => m.trimmed,
        (false, true) => m.corrected.unwrap_or(f64::NAN),
        (true, true) => m.trimmed_corrected.unwrap_or(f64::NAN),
    })
}

/// All the metrics of ``pathguide compare --json``, as a dict with the same keys: ``test`` and
/// ``reference`` (the file paths, ``None`` for arrays), ``relmse``, ``relmse_trimmed``,
/// ``relmse_corrected`` and ``relmse_trimmed_corrected`` (noise-corrected, see :func:`relmse`;
/// ``None`` without ``halves``), ``reference_halves`` (``None`` without halves, else the two
/// file paths, ``None`` for arrays), ``relmse_definition``, ``mse`` (mean (I−R)²), ``mape`` (mean
/// \|I−R\|/(\|R\|+0.01)), ``mean_ratio``, ``mean_test``, ``mean_reference`` (per channel) and
/// ``nonfinite_values``.
///
/// Arguments as for :func:`relmse`. Raises ``ValueError`` when the shapes differ.
#[pyfunction]
#[pyo3(signature = (test, reference, halves = None))]
fn compare<'py>(
    py: Python<'py>,
    test: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyAny>,
    halves: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let ((t, tp), (r, rp)) = image_pair(py, test, reference)?;
    let noise = halves_arg(py, halves, &r)?;
    let c = render::metrics::compare_with_noise(&t, &r, noise.as_ref().map(|n| &n.0))
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("test", tp)?;
    d.set_item("reference", rp)?;
    d.set_item("relmse", c.relmse)?;
    d.set_item("relmse_trimmed", c.relmse_trimmed)?;
    d.set_item("relmse_corrected", c.relmse_corrected)?;
    d.set_item("relmse_trimmed_corrected", c.relmse_trimmed_corrected)?;
    match &noise {
        Some((_, paths)) => d.set_item("reference_halves", PyList::new(py, paths.clone())?)?,
        None => d.set_item("reference_halves", py.None())?,
    }
    // One constant with `pathguide compare --json`.
    d.set_item("relmse_definition", render::metrics::COMPARE_DEFINITION)?;
    d.set_item("mse", c.mse)?;
    d.set_item("mape", c.mape)?;
    d.set_item("mean_ratio", PyList::new(py, c.mean_ratio)?)?;
    d.set_item("mean_test", PyList::new(py, c.mean_test)?)?;
    d.set_item("mean_reference", PyList::new(py, c.mean_reference)?)?;
    d.set_item("nonfinite_values", c.nonfinite_values)?;
    Ok(d)
}

/// Read the RGB channels of an OpenEXR file as an ``(height, width, 3)`` float32 array (the
/// reader the renderer uses for references and textures: alpha and other channels are ignored,
/// a lone Y channel is broadcast). Raises ``PathguideError`` naming the file if it cannot be read.
#[pyfunction]
fn read_exr<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let image = py.allow_threads(|| Image::read_exr(&path)).map_err(error)?;
    Ok(image_to_array(py, &image))
}

/// Write an ``(height, width, 3)`` array (converted to float32) as a float32 linear RGB OpenEXR
/// file, atomically (a temporary file, then a rename), as ``pathguide render -o`` does.
#[pyfunction]
fn write_exr(py: Python<'_>, path: PathBuf, array: &Bound<'_, PyAny>) -> PyResult<()> {
    let (image, _) = image_arg(py, array, "array")?;
    py.allow_threads(|| image.write_exr(&path)).map_err(error)
}

/// The integrators, from the renderer's registry: one dict each, in the order of
/// ``INTEGRATORS``, with ``name``, ``summary``, ``learns`` (bool), ``cache`` (it has a guiding
/// cache: ``save_guiding``/``load_guiding``, ``pathguide.train``), ``inspectable``,
/// ``benched_by_default`` and ``options``: a list of dicts with ``name``, ``default`` (a string,
/// as ``--opt`` takes it, or a rule in words) and ``doc``.
#[pyfunction]
fn integrators(py: Python<'_>) -> PyResult<Vec<Bound<'_, pyo3::types::PyDict>>> {
    use pyo3::types::PyDict;
    integrator::registry::REGISTRY
        .iter()
        .map(|e| {
            let d = PyDict::new(py);
            d.set_item("name", e.name)?;
            d.set_item("summary", e.summary)?;
            d.set_item("learns", e.learns())?;
            d.set_item("cache", e.has_cache())?;
            d.set_item("inspectable", e.inspectable)?;
            d.set_item("benched_by_default", e.benched_by_default)?;
            let options = e
                .options()
                .map(|o| {
                    let od = PyDict::new(py);
                    od.set_item("name", o.name)?;
                    od.set_item("default", o.default.to_string())?;
                    od.set_item("doc", o.doc)?;
                    Ok(od)
                })
                .collect::<PyResult<Vec<_>>>()?;
            d.set_item("options", options)?;
            Ok(d)
        })
        .collect()
}

/// The pathguide renderer's native module (see the `pathguide` package).
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("PathguideError", py.get_type::<PathguideError>())?;
    m.add("STATS_KEYS", PyTuple::new(py, STATS_KEYS)?)?;
    m.add("INTEGRATORS", PyTuple::new(py, integrator::registry::names())?)?;
    m.add("RELMSE_DEFINITION", render::metrics::RELMSE_DEFINITION)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyScene>()?;
    m.add_class::<RenderResult>()?;
    m.add_function(wrap_pyfunction!(render_py, m)?)?;
    m.add_function(wrap_pyfunction!(render_chunk_py, m)?)?;
    m.add_function(wrap_pyfunction!(sample_passes_py, m)?)?;
    m.add_class::<FilmSum>()?;
    m.add_function(wrap_pyfunction!(integrators, m)?)?;
    m.add_function(wrap_pyfunction!(relmse, m)?)?;
    m.add_function(wrap_pyfunction!(compare, m)?)?;
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(write_exr, m)?)?;
    guiding::register(m)?;
    Ok(())
}
