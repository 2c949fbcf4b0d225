//! Building the runtime `Scene` from a parsed plugin tree (`xml::XmlTree`), with Mitsuba 3's
//! meaning for every element.
//!
//! Top level (children of `<scene>`), in document order:
//! - `<shape>`: `obj`, `ply` (see `obj.rs`, `ply.rs`), `rectangle`, `cube`, `disk`, `sphere`.
//!   Common parameters: `to_world` (transform, identity), `flip_normals` (boolean, false),
//!   `silhouette_sampling_weight` (float, accepted and ignored: differentiable rendering only).
//!   Mesh shapes (`obj ply rectangle cube`) also take `face_normals` (boolean, false); `obj` and
//!   `ply` take `filename` (required) and `flip_tex_coords` (true for obj, false for ply).
//!   `sphere` takes `center` (point, 0) and `radius` (float, 1), composed with `to_world` as
//!   to_world · translate(center) · scale(radius); the result must be a similarity (rotation,
//!   uniform scale, translation), else the shape is refused (Mitsuba only warns).
//!   Children: at most one `<bsdf>` (inline or `<ref>`) and at most one `<emitter type="area">`.
//!   Without a BSDF a shape gets Mitsuba's default: `diffuse` with reflectance 0.5, or 0 when the
//!   shape is an emitter (Mitsuba's `Shape` constructor does exactly this).
//! - `<bsdf>`, `<texture>`: built (so errors surface even if unused) and shared by reference.
//!   Nested BSDFs reach their parent's `Properties` as `Value::Bsdf` (under their `name`, or a
//!   generated `_arg_N`), textures as `Value::Texture`.
//! - `<emitter>`: `constant`/`envmap` (anything whose `is_environment()` is true) also become
//!   `Scene::environment`; at most one environment emitter, as in Mitsuba. A top-level `area`
//!   emitter exists only through the shapes that `<ref>` it (as in Mitsuba); one that no shape
//!   refers to is refused.
//! - `<sensor>`: the first one is the camera (`Camera::from_props`), later ones are checked only.
//!   Children: `<film>` (only `hdrfilm`; default: an `hdrfilm` with default parameters, 768×576)
//!   with an optional `<rfilter>`, and `<sampler>` (only `independent`; `sample_count`, default
//!   4, becomes `Scene::spp`; `seed` is accepted and ignored). With no sensor at all, a
//!   `perspective` camera with `fov` 45 at the origin looking down +z is used (Mitsuba 3 itself
//!   refuses to render such a scene).
//! - `<integrator>`: at most one (as in Mitsuba), default `path`; its parameters are passed on
//!   unparsed as `IntegratorSpec`.
//! - Scene parameters (`<boolean name="allow_thread_reordering">` and the other acceleration
//!   tuning flags Mitsuba accepts) are accepted and ignored; anything else is refused.
//!
//! Media, phase functions, volumes and shape groups are refused. Every plugin's `Properties` get
//! `Location::new(xml_file, Some(line))`, and `check_unused` runs after each plugin is built, so
//! unknown parameters are errors naming file and line.
//!
//! Relative `filename`s in included files resolve as in Mitsuba against the main scene's folder
//! first, then against the included file's own folder.
//!
//! Not in Mitsuba: chains of objects inside (or referenced by) other objects may be at most
//! `MAX_OBJECT_DEPTH` (256) long, so that no scene can overflow the stack.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::bsdf::Bsdf;
use crate::camera::Camera;
use crate::emitter::{Emitter, LightSampler};
use crate::error::{Error, Location, Result};
use crate::film::FilmSpec;
use crate::geometry::{builders, Accel, Shape, ShapeKind};
use crate::math::{Aabb, Mat4, Vec3};
use crate::scene::obj::{self, ObjOptions};
use crate::scene::ply::{self, PlyOptions};
use crate::scene::properties::{Properties, Value};
use crate::scene::xml::{ObjectKind, XmlTree, XmlValue};
use crate::scene::{IntegratorSpec, Scene};
use crate::spectrum::Rgb;
use crate::texture::Texture;

/// Build the scene described by `tree`.
pub fn build_scene(tree: &XmlTree) -> Result<Scene> {
    Builder::new(tree).build()
}

/// A nested object that is not passed to the plugin as a value.
struct Child {
    node: usize,
    /// Where the nested tag (or its `<ref>`) is.
    file: usize,
    line: u32,
}

struct Builder<'t> {
    tree: &'t XmlTree,
    bsdf_cache: HashMap<usize, Arc<Bsdf>>,
    bsdf_slot: HashMap<usize, u32>,
    texture_cache: HashMap<usize, Texture>,
    /// Default BSDF slots: [non-emitting, emitting].
    default_bsdf: [Option<u32>; 2],
    bsdfs: Vec<Bsdf>,
    shapes: Vec<Shape>,
    emitters: Vec<Emitter>,
    environment: Vec<u32>,
    /// How many `props_of` calls are active (objects nested in, or referenced by, objects).
    depth: usize,
    /// Nodes that some `<shape>` contains or refers to (computed on first use).
    shape_children: Option<HashSet<usize>>,
}

/// Deepest chain of objects inside (or referenced by) objects that a scene may have. Building
/// recurses once per level, so a long chain of `<ref>`s (which the XML nesting limit does not
/// bound) would otherwise overflow the stack.
pub const MAX_OBJECT_DEPTH: usize = crate::scene::xml::MAX_NESTING_DEPTH;

const ALL_KINDS: &[ObjectKind] = &[
    ObjectKind::Scene,
    ObjectKind::Shape,
    ObjectKind::Bsdf,
    ObjectKind::Texture,
    ObjectKind::Emitter,
    ObjectKind::Sensor,
    ObjectKind::Film,
    ObjectKind::Sampler,
    ObjectKind::Rfilter,
    ObjectKind::Integrator,
    ObjectKind::Medium,
    ObjectKind::Phase,
    ObjectKind::Volume,
];

/// Scene-level parameters Mitsuba accepts that do not matter here.
const IGNORED_SCENE_PARAMS: &[&str] = &[
    "allow_thread_reordering",
    "compact_acceleration_structures",
    "embree_use_robust_intersections",
    "kd_intersection_cost",
    "kd_traversal_cost",
    "kd_empty_space_bonus",
    "kd_stop_prims",
    "kd_max_depth",
    "kd_min_max_bins",
    "kd_clip",
    "kd_retract_bad_splits",
    "kd_exact_primitive_threshold",
];

fn loc_string(loc: &Location) -> String {
    loc.to_string().trim_end_matches(": ").to_string()
}

impl<'t> Builder<'t> {
    fn new(tree: &'t XmlTree) -> Builder<'t> {
        Builder {
            tree,
            bsdf_cache: HashMap::new(),
            bsdf_slot: HashMap::new(),
            texture_cache: HashMap::new(),
            default_bsdf: [None, None],
            bsdfs: Vec::new(),
            shapes: Vec::new(),
            emitters: Vec::new(),
            environment: Vec::new(),
            depth: 0,
            shape_children: None,
        }
    }

    /// An error at child `c`'s tag.
    fn child_error(&self, c: &Child, msg: impl Into<String>) -> Error {
        Error::at(Location::new(self.tree.files[c.file].clone(), Some(c.line)), msg)
    }

    /// `<kind type="plugin">` for messages.
    fn describe(&self, node: usize) -> String {
        let n = &self.tree.nodes[node];
        format!("<{} type=\"{}\">", n.kind.tag(), n.plugin)
    }

    /// Error for child `c` of `parent` that may not be there.
    fn unexpected_child(&self, parent: usize, c: &Child) -> Error {
        self.child_error(c, format!("{} cannot appear inside {}", self.describe(c.node), self.describe(parent)))
    }

    /// Resolve a relative `filename` of an included file the way Mitsuba's file resolver would.
    fn resolve_string(&self, file: usize, name: &str, s: &str) -> String {
        if file == 0 || name != "filename" || Path::new(s).is_absolute() {
            return s.to_string();
        }
        let main_dir = self.tree.files[0].parent().unwrap_or(Path::new(""));
        let own_dir = self.tree.files[file].parent().unwrap_or(Path::new(""));
        for dir in [main_dir, own_dir] {
            let p = dir.join(s);
            if p.exists() {
                return p.to_string_lossy().into_owned();
            }
        }
        s.to_string()
    }

    /// The `Properties` of `node`: its simple parameters, and its nested textures and BSDFs as
    /// values unless their kind is in `keep`; all other nested objects come back as children.
    fn props_of(&mut self, node: usize, keep: &[ObjectKind]) -> Result<(Properties, Vec<Child>)> {
        if self.depth >= MAX_OBJECT_DEPTH {
            return Err(Error::at(
                self.tree.location(node),
                format!("objects nested in (or referenced by) each other more than {MAX_OBJECT_DEPTH} deep"),
            ));
        }
        self.depth += 1;
        let r = self.props_of_inner(node, keep);
        self.depth -= 1;
        r
    }

    fn props_of_inner(&mut self, node: usize, keep: &[ObjectKind]) -> Result<(Properties, Vec<Child>)> {
        let tree = self.tree;
        let n = &tree.nodes[node];
        let mut props = Properties::new(n.plugin.clone(), Location::new(tree.files[n.file].clone(), Some(n.line)));
        props.id = n.id.clone();
        let mut children = Vec::new();
        for p in &n.props {
            let value = match &p.value {
                XmlValue::Bool(b) => Value::Bool(*b),
                XmlValue::Int(i) => Value::Int(*i),
                XmlValue::Float(f) => Value::Float(*f),
                XmlValue::String(s) => Value::String(self.resolve_string(n.file, &p.name, s)),
                XmlValue::Rgb(c) => Value::Rgb(*c),
                XmlValue::Point(v) => Value::Point(*v),
                XmlValue::Vector(v) => Value::Vector(*v),
                XmlValue::Transform(m) => Value::Transform(*m),
                XmlValue::Object(t) | XmlValue::Ref { target: t, .. } => {
                    let kind = tree.nodes[*t].kind;
                    if keep.contains(&kind) {
                        children.push(Child { node: *t, file: p.file, line: p.line });
                        continue;
                    }
                    match kind {
                        ObjectKind::Texture => Value::Texture(self.texture(*t)?),
                        ObjectKind::Bsdf => Value::Bsdf(self.bsdf(*t)?),
                        _ => {
                            children.push(Child { node: *t, file: p.file, line: p.line });
                            continue;
                        }
                    }
                }
            };
            // A parameter from another (included) file has no line in this node's file.
            let line = if p.file == n.file { Some(p.line) } else { None };
            props.set(p.name.clone(), value, line)?;
        }
        Ok((props, children))
    }

    /// `props_of` for a plugin that takes no nested objects but textures and BSDFs.
    fn leaf_props(&mut self, node: usize) -> Result<Properties> {
        let (props, children) = self.props_of(node, &[])?;
        if let Some(c) = children.first() {
            return Err(self.unexpected_child(node, c));
        }
        Ok(props)
    }

    fn bsdf(&mut self, node: usize) -> Result<Arc<Bsdf>> {
        if let Some(b) = self.bsdf_cache.get(&node) {
            return Ok(b.clone());
        }
        let props = self.leaf_props(node)?;
        let b = Arc::new(Bsdf::from_props(&props)?);
        props.check_unused()?;
        self.bsdf_cache.insert(node, b.clone());
        Ok(b)
    }

    fn texture(&mut self, node: usize) -> Result<Texture> {
        if let Some(t) = self.texture_cache.get(&node) {
            return Ok(t.clone());
        }
        let props = self.leaf_props(node)?;
        let t = Texture::from_props(&props)?;
        props.check_unused()?;
        self.texture_cache.insert(node, t.clone());
        Ok(t)
    }

    /// The `Scene::bsdfs` index of BSDF node `node`.
    fn bsdf_index(&mut self, node: usize) -> Result<u32> {
        if let Some(&i) = self.bsdf_slot.get(&node) {
            return Ok(i);
        }
        let b = self.bsdf(node)?;
        let i = self.bsdfs.len() as u32;
        self.bsdfs.push((*b).clone());
        self.bsdf_slot.insert(node, i);
        Ok(i)
    }

    /// Mitsuba's default BSDF for a shape without one: diffuse, reflectance 0.5 (0 for emitters).
    fn default_bsdf(&mut self, emitting: bool, location: &Location) -> Result<u32> {
        if let Some(i) = self.default_bsdf[emitting as usize] {
            return Ok(i);
        }
        let mut props = Properties::new("diffuse", location.clone());
        let r = if emitting { 0.0 } else { 0.5 };
        props.set("reflectance", Value::Rgb(Rgb::splat(r)), location.line)?;
        let b = Bsdf::from_props(&props)?;
        props.check_unused()?;
        let i = self.bsdfs.len() as u32;
        self.bsdfs.push(b);
        self.default_bsdf[emitting as usize] = Some(i);
        Ok(i)
    }

    fn shape(&mut self, node: usize) -> Result<()> {
        let (props, children) = self.props_of(node, &[ObjectKind::Bsdf])?;
        let mut bsdf_node = None;
        let mut emitter_node = None;
        for c in &children {
            let slot = match self.tree.nodes[c.node].kind {
                ObjectKind::Bsdf => &mut bsdf_node,
                ObjectKind::Emitter => &mut emitter_node,
                ObjectKind::Medium => {
                    return Err(self.child_error(c, "participating media (interior/exterior) are not supported"))
                }
                _ => return Err(self.unexpected_child(node, c)),
            };
            if slot.is_some() {
                let what = self.tree.nodes[c.node].kind.tag();
                return Err(self.child_error(c, format!("a shape can have only one <{what}>")));
            }
            *slot = Some(c.node);
        }

        let (kind, flip_normals) = shape_geometry(&props)?;
        props.check_unused()?;

        let emitter_props = match emitter_node {
            Some(e) => {
                let ep = self.leaf_props(e)?;
                if ep.plugin != "area" {
                    return Err(ep.plugin_error("only 'area' emitters can be attached to a shape"));
                }
                Some(ep)
            }
            None => None,
        };
        let bsdf = match bsdf_node {
            Some(b) => self.bsdf_index(b)?,
            None => self.default_bsdf(emitter_props.is_some(), &props.location)?,
        };
        let shape_index = self.shapes.len() as u32;
        let emitter = match emitter_props {
            Some(ep) => {
                let e = Emitter::from_props(&ep, Some(shape_index))?;
                ep.check_unused()?;
                self.emitters.push(e);
                Some(self.emitters.len() as u32 - 1)
            }
            None => None,
        };
        self.shapes.push(Shape::new(kind, bsdf, emitter, flip_normals));
        Ok(())
    }

    fn emitter(&mut self, node: usize) -> Result<()> {
        let tree = self.tree;
        if tree.nodes[node].plugin == "area" {
            // As in Mitsuba, a top-level area emitter only exists through the shapes that refer to
            // it; one that no shape uses is refused here (Mitsuba ignores it silently).
            // One pass over the tree for all area emitters (a scene may have thousands).
            let used = self.shape_children.get_or_insert_with(|| {
                tree.nodes
                    .iter()
                    .filter(|n| n.kind == ObjectKind::Shape)
                    .flat_map(|n| n.props.iter().filter_map(|p| tree.target(&p.value)))
                    .collect()
            });
            if used.contains(&node) {
                return Ok(());
            }
            return Err(Error::at(
                tree.location(node),
                "an area emitter must be nested in (or referenced by) a <shape>",
            ));
        }
        let props = self.leaf_props(node)?;
        let e = Emitter::from_props(&props, None)?;
        props.check_unused()?;
        let idx = self.emitters.len() as u32;
        if e.is_environment() {
            if !self.environment.is_empty() {
                return Err(props.plugin_error("only one environment emitter can be specified per scene"));
            }
            self.environment.push(idx);
        }
        self.emitters.push(e);
        Ok(())
    }

    /// A `<sensor>`: its camera, film and sample count.
    fn sensor(&mut self, node: usize) -> Result<(Camera, FilmSpec, u32, Properties)> {
        let (props, children) = self.props_of(node, &[])?;
        let mut film_node = None;
        let mut sampler_node = None;
        for c in &children {
            let slot = match self.tree.nodes[c.node].kind {
                ObjectKind::Film => &mut film_node,
                ObjectKind::Sampler => &mut sampler_node,
                _ => return Err(self.unexpected_child(node, c)),
            };
            if slot.is_some() {
                let what = self.tree.nodes[c.node].kind.tag();
                return Err(self.child_error(c, format!("a sensor can have only one <{what}>")));
            }
            *slot = Some(c.node);
        }

        let (film_props, rfilter_props) = match film_node {
            Some(f) => {
                let (fp, fchildren) = self.props_of(f, &[])?;
                if fp.plugin != "hdrfilm" {
                    return Err(fp.plugin_error("only the 'hdrfilm' film is supported"));
                }
                let mut rfilter = None;
                for c in &fchildren {
                    if self.tree.nodes[c.node].kind != ObjectKind::Rfilter {
                        return Err(self.unexpected_child(f, c));
                    }
                    if rfilter.is_some() {
                        return Err(self.child_error(c, "a film can have only one <rfilter>"));
                    }
                    rfilter = Some(self.leaf_props(c.node)?);
                }
                (fp, rfilter)
            }
            None => (Properties::new("hdrfilm", props.location.clone()), None),
        };
        let film = FilmSpec::from_props(&film_props, rfilter_props.as_ref())?;
        film_props.check_unused()?;
        if let Some(r) = &rfilter_props {
            r.check_unused()?;
        }
        if film.width == 0 || film.height == 0 {
            return Err(film_props.plugin_error(format!("invalid film size {}x{}", film.width, film.height)));
        }

        let spp = match sampler_node {
            Some(s) => {
                let sp = self.leaf_props(s)?;
                if sp.plugin != "independent" {
                    return Err(sp.plugin_error("only the 'independent' sampler is supported"));
                }
                let n = sp.int("sample_count", 4)?;
                if !(1..=u32::MAX as i64).contains(&n) {
                    return Err(sp.error("sample_count", format!("must be a positive 32-bit count, got {n}")));
                }
                let seed = sp.int("seed", 0)?;
                if !(0..=u32::MAX as i64).contains(&seed) {
                    return Err(sp.error("seed", format!("must be an unsigned 32-bit value, got {seed}")));
                }
                sp.check_unused()?;
                n as u32
            }
            None => 4,
        };

        let camera = Camera::from_props(&props, film.width, film.height)?;
        props.check_unused()?;
        Ok((camera, film, spp, props))
    }

    fn build(mut self) -> Result<Scene> {
        let tree = self.tree;
        let main = tree.main_file().to_path_buf();
        let (scene_props, children) = self.props_of(0, ALL_KINDS)?;
        for name in IGNORED_SCENE_PARAMS {
            // Any accessor marks the parameter as used, whatever its type.
            let _ = scene_props.bool(name, false);
        }
        scene_props.check_unused()?;

        let mut sensor: Option<(Camera, FilmSpec, u32, Properties)> = None;
        let mut integrator: Option<IntegratorSpec> = None;
        let mut built_shapes: HashSet<usize> = HashSet::new();
        for c in &children {
            match tree.nodes[c.node].kind {
                ObjectKind::Shape => {
                    if built_shapes.insert(c.node) {
                        self.shape(c.node)?;
                    }
                }
                ObjectKind::Bsdf => {
                    self.bsdf(c.node)?;
                }
                ObjectKind::Texture => {
                    self.texture(c.node)?;
                }
                ObjectKind::Emitter => self.emitter(c.node)?,
                ObjectKind::Sensor => {
                    let s = self.sensor(c.node)?;
                    if sensor.is_none() {
                        sensor = Some(s);
                    }
                }
                ObjectKind::Integrator => {
                    let (props, ichildren) = self.props_of(c.node, &[])?;
                    if let Some(ic) = ichildren.first() {
                        return Err(self.unexpected_child(c.node, ic));
                    }
                    if let Some(prev) = &integrator {
                        return Err(self.child_error(
                            c,
                            format!(
                                "only one <integrator> can be specified per scene (the first is at {})",
                                loc_string(&prev.props.location)
                            ),
                        ));
                    }
                    integrator = Some(IntegratorSpec { plugin: props.plugin.clone(), props });
                }
                ObjectKind::Medium | ObjectKind::Phase | ObjectKind::Volume => {
                    return Err(self.child_error(
                        c,
                        format!("{} is not supported (no participating media)", self.describe(c.node)),
                    ));
                }
                ObjectKind::Film | ObjectKind::Sampler => {
                    return Err(self.child_error(c, format!("{} must be inside a <sensor>", self.describe(c.node))));
                }
                ObjectKind::Rfilter => {
                    return Err(self.child_error(c, format!("{} must be inside a <film>", self.describe(c.node))));
                }
                ObjectKind::Scene => return Err(self.unexpected_child(0, c)),
            }
        }

        let (camera, film, spp, sensor_props) = match sensor {
            Some(s) => s,
            None => {
                // Not Mitsuba 3 (which refuses to render without a sensor): a 45° camera at the origin.
                let loc = Location::new(main.clone(), None);
                let mut props = Properties::new("perspective", loc.clone());
                props.set("fov", Value::Float(45.0), None)?;
                let film_props = Properties::new("hdrfilm", loc);
                let film = FilmSpec::from_props(&film_props, None)?;
                let camera = Camera::from_props(&props, film.width, film.height)?;
                (camera, film, 4, props)
            }
        };
        let integrator = integrator.unwrap_or_else(|| IntegratorSpec {
            plugin: "path".into(),
            props: Properties::new("path", Location::new(main.clone(), None)),
        });

        let Builder { shapes, bsdfs, mut emitters, environment, .. } = self;
        let accel = Accel::with_options(&shapes, false).map_err(|e| e.with_file(&main))?;
        let mut bbox = Aabb::EMPTY;
        for s in &shapes {
            bbox.union(&s.bbox());
        }
        for e in emitters.iter_mut() {
            e.set_scene_bounds(&bbox);
        }
        let powers: Vec<f32> = emitters
            .iter()
            .map(|e| {
                let p = e.power(&shapes);
                if p.is_finite() && p > 0.0 {
                    p
                } else {
                    0.0
                }
            })
            .collect();
        let light_sampler = LightSampler::new(&powers);
        Ok(Scene {
            path: main,
            shapes,
            bsdfs,
            emitters,
            environment,
            accel,
            camera,
            sensor_props,
            film,
            spp,
            integrator,
            light_sampler,
            bbox,
        })
    }
}

/// The file a `filename` parameter names, relative to the XML file that gave it.
fn resolve_file(props: &Properties) -> Result<PathBuf> {
    let Some(f) = props.string_opt("filename")? else {
        return Err(props.plugin_error("missing required parameter 'filename'"));
    };
    let p = Path::new(&f);
    let path = if p.is_absolute() {
        p.to_path_buf()
    } else {
        props.location.file.as_deref().and_then(Path::parent).unwrap_or(Path::new("")).join(p)
    };
    if !path.is_file() {
        return Err(props.error("filename", format!("file \"{}\" not found", path.display())));
    }
    Ok(path)
}

/// The geometry of a `<shape>` and its `flip_normals`, from its parameters (children aside).
pub fn shape_geometry(props: &Properties) -> Result<(ShapeKind, bool)> {
    let to_world = props.transform("to_world")?;
    if !to_world.is_finite() {
        return Err(props.error("to_world", "transform is not finite"));
    }
    let flip_normals = props.bool("flip_normals", false)?;
    let _ = props.float("silhouette_sampling_weight", 1.0)?;
    let at = |e: Error| {
        e.with_file(props.location.file.as_deref().unwrap_or(Path::new(""))).with_line(props.location.line.unwrap_or(0))
    };
    let kind = match props.plugin.as_str() {
        "obj" | "ply" => {
            let face_normals = props.bool("face_normals", false)?;
            let is_obj = props.plugin == "obj";
            let flip_tex_coords = props.bool("flip_tex_coords", is_obj)?;
            let path = resolve_file(props)?;
            let mesh = if is_obj {
                obj::load_obj(&path, &to_world, ObjOptions { face_normals, flip_tex_coords })?
            } else {
                ply::load_ply(&path, &to_world, PlyOptions { face_normals, flip_tex_coords })?
            };
            ShapeKind::Mesh(mesh)
        }
        "rectangle" | "cube" => {
            let face_normals = props.bool("face_normals", false)?;
            let mut mesh =
                if props.plugin == "cube" { builders::cube(&to_world) } else { builders::rectangle(&to_world) }
                    .map_err(at)?;
            if face_normals {
                mesh.normals.clear();
            }
            ShapeKind::Mesh(mesh)
        }
        "disk" => builders::disk(&to_world).map_err(at)?,
        "sphere" => {
            let center = props.point("center", Vec3::ZERO)?;
            let radius = props.float("radius", 1.0)?;
            if !(radius > 0.0 && radius.is_finite()) {
                return Err(props.error("radius", format!("must be positive, got {radius}")));
            }
            let m = to_world * Mat4::from_translation(center) * Mat4::from_scale(Vec3::splat(radius));
            let (c, r) = similarity_center_radius(&m).ok_or_else(|| {
                props.error("to_world", "a sphere's to_world may only rotate, translate and scale uniformly")
            })?;
            ShapeKind::Sphere { center: c, radius: r }
        }
        other => {
            return Err(props.plugin_error(format!(
                "unknown shape type '{other}' (supported: obj, ply, rectangle, cube, disk, sphere)"
            )))
        }
    };
    Ok((kind, flip_normals))
}

/// Centre and radius of the unit sphere under `m`, if `m` is a similarity transform.
fn similarity_center_radius(m: &Mat4) -> Option<(Vec3, f32)> {
    let c = m.transform_point3(Vec3::ZERO);
    let (ax, ay, az) = (m.transform_vector3(Vec3::X), m.transform_vector3(Vec3::Y), m.transform_vector3(Vec3::Z));
    let r = ax.length();
    let tol = 1e-4 * r;
    let ok = r > 0.0
        && r.is_finite()
        && c.is_finite()
        && (ay.length() - r).abs() <= tol
        && (az.length() - r).abs() <= tol
        && ax.dot(ay).abs() <= tol * r
        && ax.dot(az).abs() <= tol * r
        && ay.dot(az).abs() <= tol * r
        && m.row(3).abs_diff_eq(glam::Vec4::W, 1e-6);
    ok.then_some((c, r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::xml;

    fn temp_dir(tag: &str) -> PathBuf {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static N: AtomicUsize = AtomicUsize::new(0);
        let d = std::env::temp_dir().join(format!(
            "pathguide-loader-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn load(xml: &str) -> Result<Scene> {
        Scene::load_from_str(xml, Path::new("/tmp/loader-test"), &[])
    }

    /// Error from building `xml` (which must fail), checked for line and text.
    fn expect_err(xml: &str, line: u32, needle: &str) {
        match load(xml) {
            Ok(_) => panic!("expected an error containing '{needle}'"),
            Err(e) => {
                assert_eq!(e.location.line, Some(line), "{e}");
                assert!(e.location.file.is_some(), "{e}");
                assert!(e.to_string().contains(needle), "'{e}' lacks '{needle}'");
            }
        }
    }

    fn props(plugin: &str, entries: Vec<(&str, Value)>) -> Properties {
        let mut p = Properties::new(plugin, Location::new("/tmp/loader-test/x.xml", Some(7)));
        for (i, (n, v)) in entries.into_iter().enumerate() {
            p.set(n, v, Some(8 + i as u32)).unwrap();
        }
        p
    }

    /// Stack-overflow regression: a chain of objects referring to the previous one (which the XML
    /// nesting limit does not bound) is an error, not a crash.
    #[test]
    fn long_reference_chains_are_an_error_not_a_stack_overflow() {
        // t0 refers to t1, which refers to t2...: building t0 (the first top-level object) walks
        // the whole chain before any plugin is constructed.
        let chain = |n: usize| {
            let mut xml = String::from("<scene version=\"3.0.0\">\n");
            for i in 0..n - 1 {
                xml += &format!(
                    "<texture type=\"checkerboard\" id=\"t{i}\"><ref name=\"color0\" id=\"t{}\"/></texture>\n",
                    i + 1
                );
            }
            xml += &format!("<texture type=\"checkerboard\" id=\"t{}\"/>\n</scene>", n - 1);
            xml
        };
        let e = load(&chain(20_000)).err().expect("a 20000-long chain must be refused");
        assert!(e.message.contains("more than 256 deep"), "{e}");
        // The first object too deep: t256, declared on line 258.
        assert_eq!(e.location.line, Some(258), "{e}");
        // A shorter chain is not refused for its depth (the plugins may still refuse it).
        if let Err(e) = load(&chain(MAX_OBJECT_DEPTH)) {
            assert!(!e.message.contains("deep"), "{e}");
        }
    }

    /// Whether a top-level area emitter is used by a shape is found with one pass over the tree,
    /// not one per emitter (quadratic before: 20 000 emitters took seconds).
    #[test]
    fn many_area_emitters_are_checked_in_linear_time() {
        let n = 20_000;
        let mut xml = String::from("<scene version=\"3.0.0\">\n");
        for i in 0..n {
            xml += &format!("<emitter type=\"area\" id=\"e{i}\"><rgb name=\"radiance\" value=\"1\"/></emitter>\n");
        }
        for i in 0..n {
            xml += &format!("<shape type=\"sphere\"><ref id=\"e{i}\"/></shape>\n");
        }
        xml += "</scene>";
        let start = std::time::Instant::now();
        // The plugins (stubs, perhaps) may refuse the shapes, but not the emitters as unused.
        if let Err(e) = load(&xml) {
            assert!(!e.message.contains("must be nested in"), "{e}");
        }
        assert!(start.elapsed().as_secs_f64() < 2.0, "{:?}", start.elapsed());
        // Only the shapes' references count.
        let e = load("<scene version=\"3.0.0\">\n<emitter type=\"area\" id=\"a\"/>\n<bsdf type=\"diffuse\"><ref id=\"a\"/></bsdf></scene>")
            .err()
            .expect("an area emitter that no shape uses is refused");
        assert!(e.message.contains("must be nested in"), "{e}");
        assert_eq!(e.location.line, Some(2));
    }

    #[test]
    fn sensor_film_sampler_and_integrator() {
        let s = load(
            r#"<scene version="3.0.0">
  <default name="spp" value="12"/>
  <integrator type="volpath"><integer name="max_depth" value="5"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="60"/>
    <transform name="to_world"><lookat origin="0 0 -5" target="0 0 0" up="0 1 0"/></transform>
    <sampler type="independent"><integer name="sample_count" value="$spp"/><integer name="seed" value="3"/></sampler>
    <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="32"/></film>
  </sensor>
</scene>"#,
        )
        .unwrap();
        assert_eq!(s.spp, 12);
        assert_eq!((s.film.width, s.film.height), (64, 32));
        assert_eq!(s.integrator.plugin, "volpath");
        assert_eq!(s.integrator.props.int("max_depth", 0).unwrap(), 5);
        assert_eq!(s.integrator.props.location.line, Some(3));
        assert!((s.camera.origin() - Vec3::new(0.0, 0.0, -5.0)).length() < 1e-6);
        assert!(s.shapes.is_empty() && s.emitters.is_empty() && s.environment.is_empty());
        assert!(s.light_sampler.sample(0.5).is_none());
        assert_eq!(s.path, Path::new("/tmp/loader-test/<string>"));
    }

    #[test]
    fn defaults_without_sensor_or_integrator() {
        let s = load(r#"<scene version="3.0.0"/>"#).unwrap();
        assert_eq!(s.spp, 4);
        assert_eq!((s.film.width, s.film.height), (768, 576));
        assert_eq!(s.integrator.plugin, "path");
        assert_eq!(s.camera.origin(), Vec3::ZERO);
        // fov 45 along x, looking down +z.
        let r = s.camera.generate_ray(glam::Vec2::new(0.0, 0.5));
        let half = r.d.x.atan2(r.d.z).to_degrees();
        assert!((half - 22.5).abs() < 1e-3, "{half}");
        // A sensor without sampler and film gets the defaults too.
        let s = load(
            r#"<scene version="3.0.0"><sensor type="perspective"><float name="fov" value="30"/></sensor></scene>"#,
        )
        .unwrap();
        assert_eq!(s.spp, 4);
        assert_eq!((s.film.width, s.film.height), (768, 576));
    }

    #[test]
    fn scene_level_errors() {
        let cases: &[(&str, u32, &str)] = &[
            ("<sensor type=\"perspective\">\n<sampler type=\"stratified\"/></sensor>", 3, "only the 'independent' sampler"),
            ("<sensor type=\"perspective\"><sampler type=\"independent\">\n<integer name=\"sample_count\" value=\"0\"/></sampler></sensor>", 3, "sample_count"),
            ("<sensor type=\"perspective\"><sampler type=\"independent\">\n<integer name=\"bogus\" value=\"1\"/></sampler></sensor>", 3, "bogus"),
            ("<sensor type=\"perspective\">\n<float name=\"fov\" value=\"40\"/>\n<float name=\"bogus\" value=\"1\"/></sensor>", 4, "bogus"),
            ("<sensor type=\"perspective\">\n<film type=\"specfilm\"/></sensor>", 3, "hdrfilm"),
            ("<sensor type=\"perspective\"><film type=\"hdrfilm\"/>\n<film type=\"hdrfilm\"/></sensor>", 3, "only one <film>"),
            ("<sensor type=\"perspective\">\n<shape type=\"sphere\"/></sensor>", 3, "cannot appear inside <sensor"),
            ("<sensor type=\"orthographic\"/>", 2, "perspective"),
            ("<integrator type=\"path\"/>\n<integrator type=\"path\"/>", 3, "only one <integrator>"),
            ("<medium type=\"homogeneous\"/>", 2, "not supported"),
            ("<film type=\"hdrfilm\"/>", 2, "inside a <sensor>"),
            ("<rfilter type=\"box\"/>", 2, "inside a <film>"),
            ("<emitter type=\"area\"/>", 2, "nested in (or referenced by) a <shape>"),
            ("<emitter type=\"area\" id=\"e\"/>\n<shape type=\"sphere\"><ref id=\"e\"/><ref id=\"e\"/></shape>", 3, "only one <emitter>"),
            ("<float name=\"bogus\" value=\"1\"/>", 2, "bogus"),
            ("<shape type=\"shapegroup\"/>", 2, "unknown shape type 'shapegroup'"),
            ("<shape type=\"sphere\">\n<bsdf type=\"diffuse\"/>\n<bsdf type=\"diffuse\"/></shape>", 4, "only one <bsdf>"),
            ("<shape type=\"sphere\">\n<emitter type=\"area\"/>\n<emitter type=\"area\"/></shape>", 4, "only one <emitter>"),
            ("<shape type=\"sphere\">\n<sensor type=\"perspective\"/></shape>", 3, "cannot appear inside <shape"),
            ("<shape type=\"sphere\">\n<medium type=\"homogeneous\" name=\"interior\"/></shape>", 3, "media"),
            ("<shape type=\"obj\"/>", 2, "missing required parameter 'filename'"),
            ("<shape type=\"obj\">\n<string name=\"filename\" value=\"missing.obj\"/></shape>", 3, "not found"),
            ("<shape type=\"sphere\">\n<float name=\"radius\" value=\"-1\"/></shape>", 3, "must be positive"),
            ("<shape type=\"sphere\">\n<float name=\"bogus\" value=\"1\"/></shape>", 3, "bogus"),
            ("<shape type=\"sphere\">\n<transform name=\"to_world\"><scale x=\"2\"/></transform></shape>", 3, "uniformly"),
            ("<shape type=\"sphere\">\n<string name=\"radius\" value=\"1\"/></shape>", 3, "must be a float"),
        ];
        for (body, line, needle) in cases {
            let xml = format!("<scene version=\"3.0.0\">\n{body}\n</scene>");
            expect_err(&xml, *line, needle);
        }
    }

    #[test]
    fn sphere_folds_uniform_transforms() {
        let p = props(
            "sphere",
            vec![
                ("center", Value::Point(Vec3::new(1.0, 0.0, 0.0))),
                ("radius", Value::Float(2.0)),
                (
                    "to_world",
                    Value::Transform(
                        Mat4::from_translation(Vec3::new(0.0, 5.0, 0.0))
                            * Mat4::from_rotation_z(std::f32::consts::FRAC_PI_2)
                            * Mat4::from_scale(Vec3::splat(3.0)),
                    ),
                ),
                ("flip_normals", Value::Bool(true)),
            ],
        );
        let (kind, flip) = shape_geometry(&p).unwrap();
        p.check_unused().unwrap();
        assert!(flip);
        let ShapeKind::Sphere { center, radius } = kind else { panic!("{kind:?}") };
        // centre (1,0,0): scaled by 3 -> (3,0,0), rotated 90° about z -> (0,3,0), translated -> (0,8,0).
        assert!((center - Vec3::new(0.0, 8.0, 0.0)).length() < 1e-5, "{center:?}");
        assert!((radius - 6.0).abs() < 1e-5);
        // Shear is refused.
        let shear =
            Mat4::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        let p = props("sphere", vec![("to_world", Value::Transform(shear))]);
        assert!(shape_geometry(&p).is_err());
        // Defaults: unit sphere at the origin.
        let (kind, flip) = shape_geometry(&props("sphere", vec![])).unwrap();
        assert!(!flip);
        assert!(matches!(kind, ShapeKind::Sphere { center, radius } if center == Vec3::ZERO && radius == 1.0));
    }

    #[test]
    fn mesh_shapes_resolve_files_against_the_xml() {
        let dir = temp_dir("mesh");
        std::fs::create_dir_all(dir.join("meshes")).unwrap();
        std::fs::write(dir.join("meshes/tri.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0.25\nf 1/1 2/1 3/1\n").unwrap();
        std::fs::write(
            dir.join("meshes/tri.ply"),
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float u\nproperty float v\n\
             element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 0 0.25\n1 0 0 0 0.25\n0 1 0 0 0.25\n3 0 1 2\n",
        )
        .unwrap();
        let mk = |plugin: &str, extra: Vec<(&str, Value)>| {
            let mut p = Properties::new(plugin, Location::new(dir.join("scene.xml"), Some(3)));
            p.set("filename", Value::String(format!("meshes/tri.{plugin}")), Some(4)).unwrap();
            for (n, v) in extra {
                p.set(n, v, Some(5)).unwrap();
            }
            p
        };
        // obj flips v by default, ply does not.
        for (plugin, v) in [("obj", 0.75), ("ply", 0.25)] {
            let p = mk(plugin, vec![]);
            let (kind, _) = shape_geometry(&p).unwrap();
            p.check_unused().unwrap();
            let ShapeKind::Mesh(m) = kind else { panic!() };
            assert_eq!(m.indices, vec![[0, 1, 2]]);
            assert_eq!(m.uvs[0].y, v, "{plugin}");
            assert_eq!(m.normals.len(), 3);
            assert!((m.normals[0] - Vec3::Z).length() < 1e-6);
            let p = mk(
                plugin,
                vec![("face_normals", Value::Bool(true)), ("flip_tex_coords", Value::Bool(plugin == "ply"))],
            );
            let (kind, _) = shape_geometry(&p).unwrap();
            let ShapeKind::Mesh(m) = kind else { panic!() };
            assert!(m.normals.is_empty());
            assert_eq!(m.uvs[0].y, 1.0 - v, "{plugin}");
        }
        // Errors inside the mesh file name the mesh file.
        std::fs::write(dir.join("meshes/bad.obj"), "v 0 0 0\nf 1 2 3\n").unwrap();
        let mut p = Properties::new("obj", Location::new(dir.join("scene.xml"), Some(3)));
        p.set("filename", Value::String("meshes/bad.obj".into()), Some(4)).unwrap();
        let e = shape_geometry(&p).unwrap_err();
        assert_eq!(e.location.file.as_deref(), Some(dir.join("meshes/bad.obj").as_path()));
        assert_eq!(e.location.line, Some(2));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn properties_carry_location_id_and_values() {
        let tree = xml::parse_str(
            r#"<scene version="3.0.0">
  <shape type="sphere" id="ball">
    <float name="radius" value="2"/>
    <transform name="to_world"><translate x="1"/></transform>
    <string name="s" value="x"/>
  </shape>
</scene>"#,
            Path::new("/tmp/loader-test"),
            &[],
        )
        .unwrap();
        let mut b = Builder::new(&tree);
        let (p, children) = b.props_of(1, &[]).unwrap();
        assert!(children.is_empty());
        assert_eq!(p.plugin, "sphere");
        assert_eq!(p.id.as_deref(), Some("ball"));
        assert_eq!(p.location, Location::new("/tmp/loader-test/<string>", Some(2)));
        assert_eq!(p.float("radius", 0.0).unwrap(), 2.0);
        assert_eq!(p.transform("to_world").unwrap(), Mat4::from_translation(Vec3::X));
        assert_eq!(p.string("s", "").unwrap(), "x");
        p.check_unused().unwrap();
    }

    /// Random damage to a scene never panics the parser or the builder.
    #[test]
    fn mutated_scenes_never_panic() {
        let base = r#"<scene version="3.0.0">
  <default name="spp" value="8"/>
  <integrator type="path"><integer name="max_depth" value="4"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="40"/>
    <transform name="to_world"><lookat origin="0,0,-4" target="0,0,0" up="0,1,0"/><scale value="2"/></transform>
    <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="16"/><rfilter type="box"/></film>
  </sensor>
  <bsdf type="diffuse" id="w"><rgb name="reflectance" value="0.5, 0.5, 0.5"/></bsdf>
  <shape type="sphere"><point name="center" x="0" y="1" z="2"/><float name="radius" value="0.5"/><ref id="w"/>
    <emitter type="area"><rgb name="radiance" value="1"/></emitter></shape>
  <shape type="obj"><string name="filename" value="x.obj"/><transform name="to_world"><matrix value="1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/></transform></shape>
</scene>"#;
        let bytes = base.as_bytes();
        let alphabet = b"<>/=\"$ ,.-0123456789aeimnrstxyz\n";
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rand = move |n: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % n as u64) as usize
        };
        let dir = Path::new("/tmp/loader-test-nonexistent");
        for cut in (0..bytes.len()).step_by(3) {
            if let Ok(s) = std::str::from_utf8(&bytes[..cut]) {
                if let Ok(t) = xml::parse_str(s, dir, &[]) {
                    let _ = build_scene(&t);
                }
            }
        }
        for _ in 0..2000 {
            let mut b = bytes.to_vec();
            for _ in 0..1 + rand(4) {
                let i = rand(b.len());
                match rand(3) {
                    0 => b[i] = alphabet[rand(alphabet.len())],
                    1 => {
                        b.remove(i);
                    }
                    _ => b.insert(i, alphabet[rand(alphabet.len())]),
                }
            }
            let Ok(s) = String::from_utf8(b) else {
                continue;
            };
            if let Ok(t) = xml::parse_str(&s, dir, &[]) {
                let _ = build_scene(&t);
            }
        }
    }

    /// The full build of the shared scenes. It needs the real plugins: while the skeleton's stubs
    /// are in place (the scene loader's own worktree, where `Bsdf::from_props` refuses everything)
    /// it is skipped; after integration every scene must load.
    #[test]
    fn shared_scenes_build() {
        let probe = Properties::new("diffuse", Location::new("probe.xml", Some(1)));
        if Bsdf::from_props(&probe).is_err_and(|e| e.message.contains("not implemented yet")) {
            eprintln!("plugin stubs in place: skipping the full build of the shared scenes");
            return;
        }
        let Ok(entries) = std::fs::read_dir("/work/shared/scenes") else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path().join("scene.xml");
            if !path.is_file() {
                continue;
            }
            let s = Scene::load(&path, &[("spp".into(), "4".into())]).unwrap_or_else(|e| panic!("{e}"));
            assert!(!s.shapes.is_empty(), "{}", path.display());
            assert!(!s.emitters.is_empty(), "{}", path.display());
            assert_eq!(s.spp, 4);
            assert!(!s.bbox.is_empty());
            assert!(s.shapes.iter().all(|sh| (sh.bsdf as usize) < s.bsdfs.len()));
        }
    }
}
