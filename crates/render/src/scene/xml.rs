//! Mitsuba 3 XML scene files, parsed to a plugin tree (`XmlTree`) without instantiating anything.
//!
//! The format is Mitsuba 3's (`src/core/parser.cpp` is the specification):
//!
//! - The root is `<scene version="x.y.z">`; versions 2.x and 3.x are accepted (files older than
//!   2.0 use camelCase parameter names that this loader does not translate, and are refused).
//! - Object tags: `scene shape bsdf texture emitter sensor film sampler rfilter integrator medium
//!   phase volume`, each with `type` (required), optional `id` and optional `name`. A
//!   `<spectrum type="...">` is a texture object, as in Mitsuba. Objects without `name` are stored
//!   in their parent under generated names `_arg_N`.
//! - Property tags (`name` required): `float integer boolean string rgb spectrum point vector
//!   transform`. `rgb` takes one or three values; `spectrum value="v"` with a single value is a
//!   float (wavelength lists and `filename` spectra are refused: RGB mode only); `point`/`vector`
//!   take `value="x, y, z"` (or one value for all three) or `x= y= z=` attributes, all three
//!   required. Lists separate values by commas and/or white space.
//! - `<transform name>` holds `translate` (`x y z`, default 0, or `value`), `rotate` (`angle` in
//!   degrees, required; axis `x y z` or `value`), `scale` (`x y z`, default 1, or `value`: one
//!   value scales uniformly), `lookat` (`origin`, `target`, optional `up`; Mitsuba's camera
//!   frame: columns left = normalize(up × dir), up' = dir × left, dir, origin) and `matrix`
//!   (`value` with 16 row-major values, or 9 for the upper-left 3×3). They compose in document
//!   order: each new operation multiplies from the left (M = op · M). Arithmetic is in f64. As in
//!   Mitsuba, the rotation axis is used as given (not normalised).
//! - `<ref id>` (optionally `name`) refers to an object declared anywhere in the file (references
//!   are resolved after parsing, as in Mitsuba); `<alias id as>` gives an object a second id.
//! - `<default name value>` declares a parameter unless the caller already gave it (`-D`); `$name`
//!   in any attribute is replaced by its value (longest names first, `\$` escapes a dollar). An
//!   undefined `$name` is an error, and so is a caller-given parameter the scene never uses (both
//!   as in Mitsuba).
//! - `<include filename>` (relative to the including file) parses another file: if its root is a
//!   `<scene>`, its children join the including element; otherwise its root object becomes a child
//!   (named by the include's `name`). Includes nest up to 15 deep.
//! - Limits that Mitsuba does not have, so that no file can exhaust the stack, memory or time:
//!   elements nest at most 256 deep (across includes); `$name` substitution may make an attribute
//!   at most 1 MiB long (and scan at most 256 MiB of text per scene); a `<!DOCTYPE>` is accepted
//!   but entity declarations (`<!ENTITY>`) are refused: Mitsuba's XML parser (pugixml) does not
//!   expand them either, and their expansion is unbounded ("billion laughs").
//!
//! Every error names the file and line.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use glam::{DMat4, DVec3, DVec4};

use crate::error::{Error, Location, Result};
use crate::math::{Mat4, Vec3};
use crate::spectrum::Rgb;

/// Maximum nesting depth of `<include>`.
pub const MAX_INCLUDE_DEPTH: usize = 15;

/// Deepest nesting of elements accepted, counted across included files. The XML parser and this
/// loader recurse once per level, so an unbounded depth would overflow the stack; real scenes
/// nest a handful of levels.
pub const MAX_NESTING_DEPTH: usize = 256;

/// Longest attribute value that `$name` substitution may produce.
pub const MAX_SUBSTITUTED_LEN: usize = 1 << 20;

/// Total text that `$name` substitution may scan while parsing one scene (all files together).
/// Substituted values can grow exponentially (each `<default>` value may use the previous ones
/// twice), so without a budget a small file could take unbounded time and memory.
const SUBSTITUTION_BUDGET: usize = 256 << 20;

/// The kinds of object tag.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObjectKind {
    /// `<scene>`
    Scene,
    /// `<shape>`
    Shape,
    /// `<bsdf>`
    Bsdf,
    /// `<texture>` (or `<spectrum type=...>`)
    Texture,
    /// `<emitter>`
    Emitter,
    /// `<sensor>`
    Sensor,
    /// `<film>`
    Film,
    /// `<sampler>`
    Sampler,
    /// `<rfilter>`
    Rfilter,
    /// `<integrator>`
    Integrator,
    /// `<medium>`
    Medium,
    /// `<phase>`
    Phase,
    /// `<volume>`
    Volume,
}

impl ObjectKind {
    /// The kind for an object tag name.
    pub fn from_tag(tag: &str) -> Option<ObjectKind> {
        Some(match tag {
            "scene" => ObjectKind::Scene,
            "shape" => ObjectKind::Shape,
            "bsdf" => ObjectKind::Bsdf,
            "texture" => ObjectKind::Texture,
            "emitter" => ObjectKind::Emitter,
            "sensor" => ObjectKind::Sensor,
            "film" => ObjectKind::Film,
            "sampler" => ObjectKind::Sampler,
            "rfilter" => ObjectKind::Rfilter,
            "integrator" => ObjectKind::Integrator,
            "medium" => ObjectKind::Medium,
            "phase" => ObjectKind::Phase,
            "volume" => ObjectKind::Volume,
            _ => return None,
        })
    }

    /// The tag name.
    pub fn tag(self) -> &'static str {
        match self {
            ObjectKind::Scene => "scene",
            ObjectKind::Shape => "shape",
            ObjectKind::Bsdf => "bsdf",
            ObjectKind::Texture => "texture",
            ObjectKind::Emitter => "emitter",
            ObjectKind::Sensor => "sensor",
            ObjectKind::Film => "film",
            ObjectKind::Sampler => "sampler",
            ObjectKind::Rfilter => "rfilter",
            ObjectKind::Integrator => "integrator",
            ObjectKind::Medium => "medium",
            ObjectKind::Phase => "phase",
            ObjectKind::Volume => "volume",
        }
    }
}

/// A parameter value as the XML gives it.
#[derive(Clone, Debug, PartialEq)]
pub enum XmlValue {
    /// `<boolean>`
    Bool(bool),
    /// `<integer>`
    Int(i64),
    /// `<float>` or a single-valued `<spectrum>`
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
    /// A nested object: an index into `XmlTree::nodes`.
    Object(usize),
    /// A `<ref>`: the id and the index of the node it names (filled in once parsing is done).
    Ref {
        /// The referenced id.
        id: String,
        /// Index into `XmlTree::nodes`.
        target: usize,
    },
}

/// One parameter of an object, in document order.
#[derive(Clone, Debug)]
pub struct XmlProp {
    /// The `name` attribute, or a generated `_arg_N` for unnamed nested objects and references.
    pub name: String,
    /// Its value.
    pub value: XmlValue,
    /// Index into `XmlTree::files` of the file holding the tag (for objects merged from an
    /// included `<scene>`, the included file).
    pub file: usize,
    /// 1-based line of the tag in that file.
    pub line: u32,
}

/// One object element.
#[derive(Clone, Debug)]
pub struct XmlNode {
    /// Which tag.
    pub kind: ObjectKind,
    /// The `type` attribute (`scene` for the root).
    pub plugin: String,
    /// The `id` attribute.
    pub id: Option<String>,
    /// Index into `XmlTree::files` of the file that declares it.
    pub file: usize,
    /// 1-based line of its start tag.
    pub line: u32,
    /// Its parameters and children, in document order.
    pub props: Vec<XmlProp>,
}

/// A parsed scene: all objects, the root first.
#[derive(Clone, Debug)]
pub struct XmlTree {
    /// Files read; `files[0]` is the scene file (or `<base_dir>/<string>` for `parse_str`).
    pub files: Vec<PathBuf>,
    /// Every object element; `nodes[0]` is the root `<scene>`.
    pub nodes: Vec<XmlNode>,
    /// Object ids (and aliases) to node indices.
    pub ids: HashMap<String, usize>,
}

impl XmlTree {
    /// The root `<scene>`.
    pub fn root(&self) -> &XmlNode {
        &self.nodes[0]
    }

    /// The scene file.
    pub fn main_file(&self) -> &Path {
        &self.files[0]
    }

    /// Where node `i` starts.
    pub fn location(&self, i: usize) -> Location {
        let n = &self.nodes[i];
        Location::new(self.files[n.file].clone(), Some(n.line))
    }

    /// Where parameter `prop` of node `i` is.
    pub fn prop_location(&self, prop: &XmlProp) -> Location {
        Location::new(self.files[prop.file].clone(), Some(prop.line))
    }

    /// The node a nested object or reference stands for.
    pub fn target(&self, v: &XmlValue) -> Option<usize> {
        match v {
            XmlValue::Object(i) => Some(*i),
            XmlValue::Ref { target, .. } => Some(*target),
            _ => None,
        }
    }

    /// The node with this id.
    pub fn by_id(&self, id: &str) -> Option<&XmlNode> {
        self.ids.get(id).map(|&i| &self.nodes[i])
    }
}

/// Parse a scene file. `overrides` are Mitsuba's `-D name=value` parameters; they take precedence
/// over the file's `<default>`s.
pub fn parse_file(path: &Path, overrides: &[(String, String)]) -> Result<XmlTree> {
    let text = read_text(path)?;
    let mut p = Parser::new(overrides)?;
    p.parse_document(&text, path, 0, None)?;
    p.finish()
}

/// Parse a scene given as text. Relative paths (includes, and later meshes and images) resolve
/// against `base_dir`; errors name the pseudo-file `<base_dir>/<string>`.
pub fn parse_str(xml: &str, base_dir: &Path, overrides: &[(String, String)]) -> Result<XmlTree> {
    let path = base_dir.join("<string>");
    let mut p = Parser::new(overrides)?;
    p.parse_document(xml, &path, 0, None)?;
    p.finish()
}

fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::in_file(path, format!("cannot read file: {e}")))?;
    String::from_utf8(bytes).map_err(|e| {
        let line = 1 + e.as_bytes()[..e.utf8_error().valid_up_to()].iter().filter(|&&b| b == b'\n').count();
        Error::at(Location::new(path, Some(line as u32)), "file is not valid UTF-8")
    })
}

/// A `$name` substitution.
struct Param {
    /// `$name`
    key: String,
    value: String,
    used: bool,
}

/// Where an included file's contents go.
#[derive(Clone)]
struct IncludeTarget {
    parent: usize,
    name: Option<String>,
}

/// Per-file state.
struct FileCtx<'a> {
    path: &'a Path,
    file: usize,
    line_starts: Vec<usize>,
    depth: usize,
}

impl FileCtx<'_> {
    fn line(&self, pos: usize) -> u32 {
        self.line_starts.partition_point(|&s| s <= pos) as u32
    }
    fn err(&self, line: u32, msg: impl Into<String>) -> Error {
        Error::at(Location::new(self.path, Some(line)), msg)
    }
}

struct Parser {
    tree: XmlTree,
    /// Sorted by key length, longest first.
    params: Vec<Param>,
    /// Per node: how many generated `_arg_N` names it has handed out.
    generated: Vec<usize>,
    /// Current element nesting depth (across included files).
    depth: usize,
    /// Bytes that `$name` substitution has scanned so far.
    substitution_work: usize,
    /// (node, parameter name) of every parameter added so far, to find duplicates in constant
    /// time (a scene root may have hundreds of thousands of children).
    prop_names: HashSet<(usize, String)>,
}

type Attrs = Vec<(String, String)>;

fn attr<'a>(attrs: &'a Attrs, name: &str) -> Option<&'a str> {
    attrs.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
}

impl Parser {
    fn new(overrides: &[(String, String)]) -> Result<Parser> {
        let mut params: Vec<Param> = Vec::new();
        for (k, v) in overrides {
            let ok = !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
            if !ok {
                return Err(Error::msg(format!("invalid parameter name '{k}' (use letters, digits and '_')")));
            }
            let key = format!("${k}");
            if let Some(p) = params.iter_mut().find(|p| p.key == key) {
                p.value = v.clone();
            } else {
                params.push(Param { key, value: v.clone(), used: false });
            }
        }
        params.sort_by_key(|p| std::cmp::Reverse(p.key.len()));
        Ok(Parser {
            tree: XmlTree { files: Vec::new(), nodes: Vec::new(), ids: HashMap::new() },
            params,
            generated: Vec::new(),
            depth: 0,
            substitution_work: 0,
            prop_names: HashSet::new(),
        })
    }

    fn finish(mut self) -> Result<XmlTree> {
        self.resolve_refs()?;
        self.check_cycles()?;
        if let Some(p) = self.params.iter().find(|p| !p.used) {
            return Err(Error::in_file(
                self.tree.main_file(),
                format!("parameter '{}={}' was given but the scene never uses it", &p.key[1..], p.value),
            ));
        }
        Ok(self.tree)
    }

    fn resolve_refs(&mut self) -> Result<()> {
        let tree = &mut self.tree;
        for ni in 0..tree.nodes.len() {
            for pi in 0..tree.nodes[ni].props.len() {
                let prop = &tree.nodes[ni].props[pi];
                let XmlValue::Ref { id, .. } = &prop.value else {
                    continue;
                };
                let Some(&t) = tree.ids.get(id) else {
                    return Err(Error::at(tree.prop_location(prop), format!("reference to unknown id '{id}'")));
                };
                if let XmlValue::Ref { target, .. } = &mut tree.nodes[ni].props[pi].value {
                    *target = t;
                }
            }
        }
        Ok(())
    }

    /// Refuse reference cycles (an object that contains itself).
    fn check_cycles(&self) -> Result<()> {
        let tree = &self.tree;
        // 0 = unvisited, 1 = on the stack, 2 = done.
        let mut state = vec![0u8; tree.nodes.len()];
        for start in 0..tree.nodes.len() {
            if state[start] != 0 {
                continue;
            }
            // Iterative DFS: (node, next prop index).
            let mut stack: Vec<(usize, usize)> = vec![(start, 0)];
            state[start] = 1;
            while let Some(&mut (n, ref mut pi)) = stack.last_mut() {
                if *pi >= tree.nodes[n].props.len() {
                    state[n] = 2;
                    stack.pop();
                    continue;
                }
                let prop = &tree.nodes[n].props[*pi];
                *pi += 1;
                if let Some(t) = tree.target(&prop.value) {
                    match state[t] {
                        0 => {
                            state[t] = 1;
                            stack.push((t, 0));
                        }
                        1 => {
                            let name =
                                tree.nodes[t].id.clone().unwrap_or_else(|| format!("<{}>", tree.nodes[t].kind.tag()));
                            return Err(Error::at(
                                tree.prop_location(prop),
                                format!("circular reference: '{name}' contains itself"),
                            ));
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(())
    }

    /// Mitsuba's `$name` substitution on one attribute value.
    fn substitute(&mut self, value: &str, ctx: &FileCtx, line: u32) -> Result<String> {
        if !value.contains('$') {
            return Ok(value.to_string());
        }
        let mut s = value.to_string();
        for p in self.params.iter_mut() {
            if !s.contains('$') {
                break;
            }
            self.substitution_work += s.len();
            if self.substitution_work > SUBSTITUTION_BUDGET {
                return Err(ctx.err(
                    line,
                    format!(
                        "parameter substitution takes too much work (over {} MiB of text in this scene): \
                         <default> values that use each other?",
                        SUBSTITUTION_BUDGET >> 20
                    ),
                ));
            }
            if !s.contains(&p.key) {
                continue;
            }
            let mut out = String::with_capacity(s.len());
            let mut rest = s.as_str();
            while let Some(pos) = rest.find(&p.key) {
                let escaped =
                    pos > 0 && rest.as_bytes()[pos - 1] == b'\\' || pos == 0 && out.as_bytes().last() == Some(&b'\\');
                out.push_str(&rest[..pos]);
                let insert = if escaped { &p.key } else { &p.value };
                if out.len() + insert.len() + rest.len() - pos - p.key.len() > MAX_SUBSTITUTED_LEN {
                    return Err(ctx.err(
                        line,
                        format!(
                            "substituting ${} makes an attribute longer than {} MiB",
                            &p.key[1..],
                            MAX_SUBSTITUTED_LEN >> 20
                        ),
                    ));
                }
                out.push_str(insert);
                if !escaped {
                    p.used = true;
                }
                rest = &rest[pos + p.key.len()..];
            }
            out.push_str(rest);
            s = out;
        }
        let b = s.as_bytes();
        for (i, &c) in b.iter().enumerate() {
            if c == b'$' && !(i > 0 && b[i - 1] == b'\\') {
                let name: String = s[i + 1..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
                return Err(ctx.err(line, format!("undefined parameter ${name} (declare it with <default> or -D)")));
            }
        }
        Ok(s.replace("\\$", "$"))
    }

    fn attrs(&mut self, node: roxmltree::Node, ctx: &FileCtx, line: u32) -> Result<Attrs> {
        let mut out = Vec::new();
        for a in node.attributes() {
            let v = self.substitute(a.value(), ctx, line)?;
            out.push((a.name().to_string(), v));
        }
        Ok(out)
    }

    fn new_node(&mut self, kind: ObjectKind, plugin: String, id: Option<String>, file: usize, line: u32) -> usize {
        self.tree.nodes.push(XmlNode { kind, plugin, id, file, line, props: Vec::new() });
        self.generated.push(0);
        self.tree.nodes.len() - 1
    }

    fn gen_name(&mut self, parent: usize) -> String {
        let n = self.generated[parent];
        self.generated[parent] += 1;
        format!("_arg_{n}")
    }

    fn add_prop(&mut self, parent: usize, prop: XmlProp, ctx: &FileCtx) -> Result<()> {
        let p = &mut self.tree.nodes[parent];
        debug_assert_eq!(prop.file, ctx.file);
        if !self.prop_names.insert((parent, prop.name.clone())) {
            return Err(ctx.err(
                prop.line,
                format!("parameter '{}' of <{} type=\"{}\"> given twice", prop.name, p.kind.tag(), p.plugin),
            ));
        }
        p.props.push(prop);
        Ok(())
    }

    fn register_id(&mut self, id: &str, node: usize, ctx: &FileCtx, line: u32) -> Result<()> {
        if id.is_empty() {
            return Err(ctx.err(line, "empty id"));
        }
        if let Some(&prev) = self.tree.ids.get(id) {
            let n = &self.tree.nodes[prev];
            let first = format!("{}:{}", self.tree.files[n.file].display(), n.line);
            return Err(ctx.err(line, format!("duplicate id '{id}' (first declared at {first})")));
        }
        self.tree.ids.insert(id.to_string(), node);
        Ok(())
    }

    /// Parse one XML document into the tree: the scene file (`target` None) or an include.
    fn parse_document(&mut self, text: &str, path: &Path, depth: usize, target: Option<IncludeTarget>) -> Result<()> {
        let mut line_starts = vec![0usize];
        line_starts.extend(text.bytes().enumerate().filter(|(_, b)| *b == b'\n').map(|(i, _)| i + 1));
        let file = self.tree.files.len();
        self.tree.files.push(path.to_path_buf());
        let ctx = FileCtx { path, file, line_starts, depth };

        scan_markup(text).map_err(|(pos, m)| ctx.err(ctx.line(pos), m))?;
        let opts = roxmltree::ParsingOptions { allow_dtd: true, ..Default::default() };
        let doc = roxmltree::Document::parse_with_options(text, opts)
            .map_err(|e| ctx.err(e.pos().row, format!("XML syntax error: {e}")))?;
        let root = doc.root_element();
        let line = ctx.line(root.range().start);
        let tag = root.tag_name().name().to_string();
        let attrs = self.attrs(root, &ctx, line)?;

        let Some(version) = attr(&attrs, "version") else {
            return Err(ctx.err(line, format!("missing version attribute in root element <{tag}>")));
        };
        check_version(version).map_err(|m| ctx.err(line, m))?;

        match target {
            None => {
                if tag != "scene" {
                    return Err(ctx.err(line, format!("the root element must be <scene>, not <{tag}>")));
                }
                check_attrs(&attrs, &["version", "type", "id", "name"], &[], &tag, &ctx, line)?;
                let id = attr(&attrs, "id").map(str::to_string);
                let idx = self.new_node(ObjectKind::Scene, "scene".into(), id.clone(), file, line);
                if let Some(id) = id {
                    self.register_id(&id, idx, &ctx, line)?;
                }
                for child in root.children().filter(|c| c.is_element()) {
                    self.parse_element(&ctx, child, idx, None)?;
                }
            }
            Some(t) if tag == "scene" => {
                check_attrs(&attrs, &["version", "type", "id", "name"], &[], &tag, &ctx, line)?;
                for child in root.children().filter(|c| c.is_element()) {
                    if is_property_tag(child.tag_name().name()) {
                        let l = ctx.line(child.range().start);
                        return Err(ctx.err(
                            l,
                            format!("<{}> directly inside an included <scene> is not allowed", child.tag_name().name()),
                        ));
                    }
                    self.parse_element(&ctx, child, t.parent, None)?;
                }
            }
            Some(t) => {
                if ObjectKind::from_tag(&tag).is_none() {
                    return Err(
                        ctx.err(line, format!("an included file's root must be <scene> or an object, not <{tag}>"))
                    );
                }
                self.parse_element(&ctx, root, t.parent, Some(t.name.clone()))?;
            }
        }
        Ok(())
    }

    /// Parse one element inside object `parent`. `name_override` is set for the root object of an
    /// included file (the include's `name`, possibly none).
    fn parse_element(
        &mut self,
        ctx: &FileCtx,
        node: roxmltree::Node,
        parent: usize,
        name_override: Option<Option<String>>,
    ) -> Result<()> {
        if self.depth >= MAX_NESTING_DEPTH {
            let line = ctx.line(node.range().start);
            return Err(ctx.err(line, format!("elements nested more than {MAX_NESTING_DEPTH} deep (across includes)")));
        }
        self.depth += 1;
        let r = self.parse_element_inner(ctx, node, parent, name_override);
        self.depth -= 1;
        r
    }

    fn parse_element_inner(
        &mut self,
        ctx: &FileCtx,
        node: roxmltree::Node,
        parent: usize,
        name_override: Option<Option<String>>,
    ) -> Result<()> {
        let line = ctx.line(node.range().start);
        let tag = node.tag_name().name();
        let mut attrs = self.attrs(node, ctx, line)?;
        let is_root_of_include = name_override.is_some();
        if is_root_of_include {
            // The version attribute of an included root object was checked already.
            attrs.retain(|(n, _)| n != "version");
        }

        let kind = if tag == "spectrum" && attr(&attrs, "type").is_some() {
            Some(ObjectKind::Texture)
        } else {
            ObjectKind::from_tag(tag)
        };

        if let Some(kind) = kind {
            if kind == ObjectKind::Scene {
                return Err(ctx.err(line, "<scene> cannot be nested (use <include>)"));
            }
            check_attrs(&attrs, &["type", "id", "name"], &["type"], tag, ctx, line)?;
            let plugin = attr(&attrs, "type").unwrap_or_default().to_string();
            if plugin.is_empty() {
                return Err(ctx.err(line, format!("<{tag}>: empty type")));
            }
            let id = attr(&attrs, "id").map(str::to_string);
            let idx = self.new_node(kind, plugin, id.clone(), ctx.file, line);
            if let Some(id) = id {
                self.register_id(&id, idx, ctx, line)?;
            }
            let name = match name_override {
                Some(n) => n,
                None => attr(&attrs, "name").map(str::to_string),
            };
            let name = match name {
                Some(n) if !n.is_empty() => n,
                _ => self.gen_name(parent),
            };
            self.add_prop(parent, XmlProp { name, value: XmlValue::Object(idx), file: ctx.file, line }, ctx)?;
            for child in node.children().filter(|c| c.is_element()) {
                self.parse_element(ctx, child, idx, None)?;
            }
            return Ok(());
        }

        // Everything else has no element children, except <transform>.
        if tag != "transform" {
            if let Some(c) = node.children().find(|c| c.is_element()) {
                let l = ctx.line(c.range().start);
                return Err(ctx.err(l, format!("<{}> cannot appear inside <{tag}>", c.tag_name().name())));
            }
        }
        let err = |m: String| ctx.err(line, m);

        let value = match tag {
            "float" | "integer" | "boolean" | "string" | "rgb" | "spectrum" | "point" | "vector" => {
                parse_property(tag, &attrs, ctx, line)?
            }
            "transform" => {
                check_attrs(&attrs, &["name"], &["name"], tag, ctx, line)?;
                let mut m = DMat4::IDENTITY;
                for op in node.children().filter(|c| c.is_element()) {
                    let l = ctx.line(op.range().start);
                    if let Some(c) = op.children().find(|c| c.is_element()) {
                        let l2 = ctx.line(c.range().start);
                        return Err(ctx.err(
                            l2,
                            format!("<{}> cannot appear inside <{}>", c.tag_name().name(), op.tag_name().name()),
                        ));
                    }
                    let op_attrs = self.attrs(op, ctx, l)?;
                    let t = parse_transform_op(op.tag_name().name(), &op_attrs, ctx, l)?;
                    m = t * m;
                }
                let m32 = m.as_mat4();
                if !m32.is_finite() {
                    return Err(err("transform is not finite in single precision".into()));
                }
                XmlValue::Transform(m32)
            }
            "ref" => {
                check_attrs(&attrs, &["id", "name"], &["id"], tag, ctx, line)?;
                XmlValue::Ref { id: attr(&attrs, "id").unwrap_or_default().to_string(), target: usize::MAX }
            }
            "include" => {
                check_attrs(&attrs, &["filename", "name"], &["filename"], tag, ctx, line)?;
                let fname = attr(&attrs, "filename").unwrap_or_default();
                let p = Path::new(fname);
                let inc =
                    if p.is_absolute() { p.to_path_buf() } else { ctx.path.parent().unwrap_or(Path::new("")).join(p) };
                if ctx.depth + 1 > MAX_INCLUDE_DEPTH {
                    return Err(err(format!(
                        "<include>: more than {MAX_INCLUDE_DEPTH} nested includes (recursive include?)"
                    )));
                }
                if !inc.is_file() {
                    return Err(err(format!("included file '{}' not found", inc.display())));
                }
                let text = read_text(&inc)?;
                let target = IncludeTarget { parent, name: attr(&attrs, "name").map(str::to_string) };
                let here = format!("{}:{}", ctx.path.display(), line);
                return self.parse_document(&text, &inc, ctx.depth + 1, Some(target)).map_err(|mut e| {
                    if !e.message.contains("(included from ") {
                        e.message = format!("{} (included from {here})", e.message);
                    }
                    e
                });
            }
            "default" => {
                check_attrs(&attrs, &["name", "value"], &["name", "value"], tag, ctx, line)?;
                let name = attr(&attrs, "name").unwrap_or_default();
                if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                    return Err(err(format!("<default>: invalid parameter name '{name}'")));
                }
                let key = format!("${name}");
                if !self.params.iter().any(|p| p.key == key) {
                    let pos = self.params.partition_point(|p| p.key.len() >= key.len());
                    let value = attr(&attrs, "value").unwrap_or_default().to_string();
                    self.params.insert(pos, Param { key, value, used: true });
                }
                return Ok(());
            }
            "alias" => {
                check_attrs(&attrs, &["id", "as"], &["id", "as"], tag, ctx, line)?;
                let src = attr(&attrs, "id").unwrap_or_default();
                let dst = attr(&attrs, "as").unwrap_or_default().to_string();
                let Some(&t) = self.tree.ids.get(src) else {
                    return Err(err(format!("<alias>: unknown id '{src}'")));
                };
                self.register_id(&dst, t, ctx, line)?;
                return Ok(());
            }
            "path" => {
                return Err(err(
                    "<path> (extra search paths) is not supported; give paths relative to the scene file".into()
                ))
            }
            "translate" | "rotate" | "scale" | "lookat" | "matrix" => {
                return Err(err(format!("<{tag}> can only appear inside <transform>")));
            }
            _ => return Err(err(format!("unknown element <{tag}>"))),
        };

        let name = match attr(&attrs, "name") {
            Some(n) if !n.is_empty() => n.to_string(),
            Some(_) => return Err(err(format!("<{tag}>: empty name"))),
            None => self.gen_name(parent), // only <ref> gets here without a name
        };
        self.add_prop(parent, XmlProp { name, value, file: ctx.file, line }, ctx)
    }
}

/// Check a document before it goes to the XML parser: elements may nest at most
/// `MAX_NESTING_DEPTH` deep (the parser recurses once per level) and entities may not be declared
/// (their expansion is unbounded). Returns the byte offset and message of the first problem.
///
/// The nesting estimate never falls below the true depth of any prefix the parser would accept:
/// comments, CDATA sections and processing instructions are skipped as the parser skips them,
/// quoted attribute values may contain `>` and `/`, and an end tag is counted only where it
/// really is one (raw `<` cannot occur in text or attribute values).
fn scan_markup(text: &str) -> std::result::Result<(), (usize, String)> {
    let b = text.as_bytes();
    let find = |from: usize, pat: &[u8]| -> usize {
        b[from.min(b.len())..].windows(pat.len()).position(|w| w == pat).map_or(b.len(), |p| from + p + pat.len())
    };
    let mut depth = 0usize;
    let mut i = 0;
    while let Some(off) = b[i..].iter().position(|&c| c == b'<') {
        let at = i + off;
        let rest = &b[at..];
        if rest.starts_with(b"<!--") {
            i = find(at + 4, b"-->");
        } else if rest.starts_with(b"<![CDATA[") {
            i = find(at + 9, b"]]>");
        } else if rest.starts_with(b"<?") {
            i = find(at + 2, b"?>");
        } else if rest.starts_with(b"<!ENTITY") {
            return Err((
                at,
                "entity declarations (<!ENTITY>) are not supported (Mitsuba does not expand them either)".into(),
            ));
        } else if rest.starts_with(b"<!") {
            // <!DOCTYPE, and <!ELEMENT / <!ATTLIST in its internal subset.
            i = at + 2;
        } else if rest.starts_with(b"</") {
            depth = depth.saturating_sub(1);
            i = at + 2;
        } else {
            depth += 1;
            if depth > MAX_NESTING_DEPTH {
                return Err((at, format!("elements nested more than {MAX_NESTING_DEPTH} deep")));
            }
            // Find the end of the start tag, skipping quoted attribute values.
            let mut j = at + 1;
            let mut quote = None;
            while j < b.len() {
                let c = b[j];
                match quote {
                    Some(q) if c == q => quote = None,
                    Some(_) => {}
                    None if c == b'"' || c == b'\'' => quote = Some(c),
                    None if c == b'>' => {
                        if b[j - 1] == b'/' {
                            depth -= 1;
                        }
                        break;
                    }
                    // A raw '<' ends a malformed tag (the parser stops there).
                    None if c == b'<' => break,
                    None => {}
                }
                if quote.is_some() && c == b'<' {
                    // Not allowed in attribute values: the parser stops there too.
                    break;
                }
                j += 1;
            }
            i = j.min(b.len());
            if i < b.len() && b[i] == b'>' {
                i += 1;
            }
        }
        if i >= b.len() {
            break;
        }
    }
    Ok(())
}

fn is_property_tag(tag: &str) -> bool {
    matches!(tag, "float" | "integer" | "boolean" | "string" | "rgb" | "point" | "vector" | "transform")
}

/// Accept versions 2.x.y and 3.x.y.
fn check_version(v: &str) -> std::result::Result<(), String> {
    let parts: Vec<&str> = v.trim().split('.').collect();
    let nums: Option<Vec<u32>> = parts.iter().map(|p| p.parse::<u32>().ok()).collect();
    match nums {
        Some(n) if !n.is_empty() && n.len() <= 3 => {
            if n[0] == 2 || n[0] == 3 {
                Ok(())
            } else {
                Err(format!("unsupported scene version \"{v}\" (this loader reads Mitsuba 2.x and 3.x scenes)"))
            }
        }
        _ => Err(format!("invalid version number \"{v}\"")),
    }
}

fn check_attrs(attrs: &Attrs, allowed: &[&str], required: &[&str], tag: &str, ctx: &FileCtx, line: u32) -> Result<()> {
    for (n, _) in attrs {
        if !allowed.contains(&n.as_str()) {
            return Err(ctx.err(line, format!("unexpected attribute \"{n}\" in <{tag}>")));
        }
    }
    for r in required {
        if attr(attrs, r).is_none() {
            return Err(ctx.err(line, format!("missing attribute \"{r}\" in <{tag}>")));
        }
    }
    Ok(())
}

/// Split a list of numbers at commas and white space.
fn tokens(s: &str) -> Vec<&str> {
    s.split(|c: char| c == ',' || c.is_whitespace()).filter(|t| !t.is_empty()).collect()
}

fn parse_f64(s: &str) -> Option<f64> {
    let v: f64 = s.trim().parse().ok()?;
    if v.is_nan() {
        None
    } else {
        Some(v)
    }
}

fn parse_finite(s: &str, what: &str, tag: &str, ctx: &FileCtx, line: u32) -> Result<f64> {
    match parse_f64(s) {
        Some(v) if v.is_finite() => Ok(v),
        _ => Err(ctx.err(line, format!("<{tag}>: cannot parse {what} \"{s}\" as a finite number"))),
    }
}

/// Parse `count` numbers from a list.
fn parse_list(s: &str, counts: &[usize], tag: &str, ctx: &FileCtx, line: u32) -> Result<Vec<f64>> {
    let t = tokens(s);
    if !counts.contains(&t.len()) {
        let want: Vec<String> = counts.iter().map(|c| c.to_string()).collect();
        return Err(
            ctx.err(line, format!("<{tag}>: expected {} values, got {} in \"{s}\"", want.join(" or "), t.len()))
        );
    }
    t.iter().map(|x| parse_finite(x, "value", tag, ctx, line)).collect()
}

/// `value="x, y, z"` (or one value for all three) or `x= y= z=` attributes; missing components
/// take `default` (None: all three required).
fn parse_xyz(attrs: &Attrs, default: Option<f64>, tag: &str, ctx: &FileCtx, line: u32) -> Result<DVec3> {
    if let Some(v) = attr(attrs, "value") {
        if attr(attrs, "x").is_some() || attr(attrs, "y").is_some() || attr(attrs, "z").is_some() {
            return Err(ctx.err(line, format!("<{tag}>: give either \"value\" or \"x\"/\"y\"/\"z\", not both")));
        }
        let l = parse_list(v, &[1, 3], tag, ctx, line)?;
        return Ok(if l.len() == 1 { DVec3::splat(l[0]) } else { DVec3::new(l[0], l[1], l[2]) });
    }
    let mut out = [0.0; 3];
    for (i, c) in ["x", "y", "z"].iter().enumerate() {
        out[i] = match (attr(attrs, c), default) {
            (Some(s), _) => parse_finite(s, c, tag, ctx, line)?,
            (None, Some(d)) => d,
            (None, None) => return Err(ctx.err(line, format!("missing attribute \"{c}\" (or \"value\") in <{tag}>"))),
        };
    }
    Ok(DVec3::from_array(out))
}

/// `v` in single precision, which must still be finite (values are parsed as f64).
fn single_precision(v: DVec3, tag: &str, ctx: &FileCtx, line: u32) -> Result<Vec3> {
    let f = v.as_vec3();
    if !f.is_finite() {
        return Err(ctx
            .err(line, format!("<{tag}>: value ({:e}, {:e}, {:e}) is too large for single precision", v.x, v.y, v.z)));
    }
    Ok(f)
}

fn parse_property(tag: &str, attrs: &Attrs, ctx: &FileCtx, line: u32) -> Result<XmlValue> {
    let value = || attr(attrs, "value").unwrap_or_default();
    Ok(match tag {
        "float" => {
            check_attrs(attrs, &["name", "value"], &["name", "value"], tag, ctx, line)?;
            match parse_f64(value()) {
                Some(v) => XmlValue::Float(v),
                None => return Err(ctx.err(line, format!("<float>: cannot parse \"{}\" as a number", value()))),
            }
        }
        "integer" => {
            check_attrs(attrs, &["name", "value"], &["name", "value"], tag, ctx, line)?;
            match value().trim().parse::<i64>() {
                Ok(v) => XmlValue::Int(v),
                Err(_) => return Err(ctx.err(line, format!("<integer>: cannot parse \"{}\" as an integer", value()))),
            }
        }
        "boolean" => {
            check_attrs(attrs, &["name", "value"], &["name", "value"], tag, ctx, line)?;
            let v = value().trim();
            if v.eq_ignore_ascii_case("true") {
                XmlValue::Bool(true)
            } else if v.eq_ignore_ascii_case("false") {
                XmlValue::Bool(false)
            } else {
                return Err(ctx.err(line, format!("<boolean>: \"{v}\" is neither \"true\" nor \"false\"")));
            }
        }
        "string" => {
            check_attrs(attrs, &["name", "value"], &["name", "value"], tag, ctx, line)?;
            XmlValue::String(value().to_string())
        }
        "rgb" => {
            check_attrs(attrs, &["name", "value"], &["name", "value"], tag, ctx, line)?;
            let l = parse_list(value(), &[1, 3], tag, ctx, line)?;
            let c = if l.len() == 1 { DVec3::splat(l[0]) } else { DVec3::new(l[0], l[1], l[2]) };
            XmlValue::Rgb(single_precision(c, tag, ctx, line)?)
        }
        "spectrum" => {
            check_attrs(attrs, &["name", "value", "filename"], &["name"], tag, ctx, line)?;
            if attr(attrs, "filename").is_some() {
                return Err(ctx.err(
                    line,
                    "<spectrum filename=...>: spectral data files are not supported (RGB mode); use <rgb>",
                ));
            }
            let v = value();
            if v.contains(':') {
                return Err(ctx.err(
                    line,
                    format!("<spectrum>: wavelength:value lists (\"{v}\") are not supported in RGB mode; use <rgb>"),
                ));
            }
            let l = tokens(v);
            if l.len() != 1 {
                return Err(
                    ctx.err(line, format!("<spectrum>: expected a single value, got \"{v}\" (use <rgb> for colours)"))
                );
            }
            XmlValue::Float(parse_finite(l[0], "value", tag, ctx, line)?)
        }
        "point" | "vector" => {
            check_attrs(attrs, &["name", "value", "x", "y", "z"], &["name"], tag, ctx, line)?;
            let v = single_precision(parse_xyz(attrs, None, tag, ctx, line)?, tag, ctx, line)?;
            if tag == "point" {
                XmlValue::Point(v)
            } else {
                XmlValue::Vector(v)
            }
        }
        _ => return Err(ctx.err(line, format!("unknown element <{tag}>"))),
    })
}

/// Mitsuba's `coordinate_system`: a unit vector orthogonal to unit `n` (the frame's `s` axis).
fn orthogonal(n: DVec3) -> DVec3 {
    let sign = 1.0f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x)
}

/// Rodrigues' rotation by `theta` radians about `a`, exactly as Mitsuba (Dr.Jit's `rotate`)
/// computes it: the axis is *not* normalised, so only unit axes give a pure rotation.
fn rotation(a: DVec3, theta: f64) -> DMat4 {
    let (s, c) = theta.sin_cos();
    let t = 1.0 - c;
    let rows = [
        [c + a.x * a.x * t, a.x * a.y * t - a.z * s, a.x * a.z * t + a.y * s],
        [a.y * a.x * t + a.z * s, c + a.y * a.y * t, a.y * a.z * t - a.x * s],
        [a.z * a.x * t - a.y * s, a.z * a.y * t + a.x * s, c + a.z * a.z * t],
    ];
    DMat4::from_cols(
        DVec4::new(rows[0][0], rows[1][0], rows[2][0], 0.0),
        DVec4::new(rows[0][1], rows[1][1], rows[2][1], 0.0),
        DVec4::new(rows[0][2], rows[1][2], rows[2][2], 0.0),
        DVec4::W,
    )
}

fn parse_transform_op(tag: &str, attrs: &Attrs, ctx: &FileCtx, line: u32) -> Result<DMat4> {
    Ok(match tag {
        "translate" => {
            check_attrs(attrs, &["value", "x", "y", "z"], &[], tag, ctx, line)?;
            DMat4::from_translation(parse_xyz(attrs, Some(0.0), tag, ctx, line)?)
        }
        "scale" => {
            check_attrs(attrs, &["value", "x", "y", "z"], &[], tag, ctx, line)?;
            DMat4::from_scale(parse_xyz(attrs, Some(1.0), tag, ctx, line)?)
        }
        "rotate" => {
            check_attrs(attrs, &["value", "x", "y", "z", "angle"], &["angle"], tag, ctx, line)?;
            let axis = parse_xyz(attrs, Some(0.0), tag, ctx, line)?;
            if axis == DVec3::ZERO {
                return Err(ctx.err(line, "<rotate>: the rotation axis cannot be zero"));
            }
            let angle = parse_finite(attr(attrs, "angle").unwrap_or_default(), "angle", tag, ctx, line)?;
            rotation(axis, angle.to_radians())
        }
        "lookat" => {
            check_attrs(attrs, &["origin", "target", "up"], &["origin", "target"], tag, ctx, line)?;
            let vec = |name: &str| -> Result<DVec3> {
                let l = parse_list(attr(attrs, name).unwrap_or_default(), &[3], tag, ctx, line)?;
                Ok(DVec3::new(l[0], l[1], l[2]))
            };
            let origin = vec("origin")?;
            let target = vec("target")?;
            let dir = (target - origin).normalize();
            let mut up = match attr(attrs, "up") {
                Some(s) if !s.trim().is_empty() => vec("up")?,
                _ => DVec3::ZERO,
            };
            if up == DVec3::ZERO {
                up = orthogonal(dir);
            }
            let left = up.cross(dir).normalize();
            let new_up = dir.cross(left);
            let m = DMat4::from_cols(left.extend(0.0), new_up.extend(0.0), dir.extend(0.0), origin.extend(1.0));
            if !m.is_finite() {
                return Err(ctx.err(
                    line,
                    "<lookat>: invalid transformation (origin equals target, or up is parallel to the view direction)",
                ));
            }
            m
        }
        "matrix" => {
            check_attrs(attrs, &["value"], &["value"], tag, ctx, line)?;
            let v = parse_list(attr(attrs, "value").unwrap_or_default(), &[16, 9], tag, ctx, line)?;
            let n = if v.len() == 16 { 4 } else { 3 };
            let mut rows = [DVec4::X, DVec4::Y, DVec4::Z, DVec4::W];
            for (i, row) in rows.iter_mut().enumerate().take(n) {
                for j in 0..n {
                    row[j] = v[i * n + j];
                }
            }
            DMat4::from_cols(rows[0], rows[1], rows[2], rows[3]).transpose()
        }
        _ => return Err(ctx.err(line, format!("unexpected <{tag}> inside <transform>"))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn parse(xml: &str) -> Result<XmlTree> {
        parse_str(xml, Path::new("/tmp/scene-test"), &[])
    }

    fn parse_d(xml: &str, d: &[(&str, &str)]) -> Result<XmlTree> {
        let d: Vec<(String, String)> = d.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect();
        parse_str(xml, Path::new("/tmp/scene-test"), &d)
    }

    fn prop<'a>(t: &'a XmlTree, node: usize, name: &str) -> &'a XmlValue {
        &t.nodes[node].props.iter().find(|p| p.name == name).unwrap_or_else(|| panic!("no {name}")).value
    }

    fn transform_of(t: &XmlTree, node: usize) -> Mat4 {
        match prop(t, node, "to_world") {
            XmlValue::Transform(m) => *m,
            v => panic!("{v:?}"),
        }
    }

    /// A unique temporary directory for file-based tests.
    fn temp_dir(tag: &str) -> PathBuf {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static N: AtomicUsize = AtomicUsize::new(0);
        let d = std::env::temp_dir().join(format!(
            "pathguide-xml-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn expect_err(xml: &str, line: u32, needle: &str) {
        match parse(xml) {
            Ok(_) => panic!("expected an error containing '{needle}'"),
            Err(e) => {
                assert_eq!(e.location.line, Some(line), "{e}");
                assert_eq!(e.location.file.as_deref(), Some(Path::new("/tmp/scene-test/<string>")), "{e}");
                assert!(e.to_string().contains(needle), "'{e}' lacks '{needle}'");
                assert!(!e.to_string().contains('\n'));
            }
        }
    }

    #[test]
    fn properties_and_objects() {
        let t = parse(
            r#"<scene version="3.0.0">
  <bsdf type="diffuse" id="white">
    <rgb name="reflectance" value="0.1, 0.2 0.3"/>
  </bsdf>
  <shape type="sphere">
    <float name="radius" value="2.5"/>
    <integer name="n" value=" 7 "/>
    <boolean name="flip_normals" value="TRUE"/>
    <string name="s" value="a b"/>
    <point name="center" x="1" y="2" z="3"/>
    <vector name="v" value="4"/>
    <spectrum name="sp" value="0.25"/>
    <rgb name="grey" value="0.5"/>
    <ref id="white"/>
    <emitter type="area"><rgb name="radiance" value="1,2,3"/></emitter>
  </shape>
</scene>"#,
        )
        .unwrap();
        assert_eq!(t.nodes.len(), 4);
        assert_eq!(t.root().kind, ObjectKind::Scene);
        let bsdf = t.ids["white"];
        assert_eq!(t.nodes[bsdf].kind, ObjectKind::Bsdf);
        assert_eq!(t.nodes[bsdf].line, 2);
        assert_eq!(prop(&t, bsdf, "reflectance"), &XmlValue::Rgb(Vec3::new(0.1, 0.2, 0.3)));
        let shape = 2;
        assert_eq!(t.nodes[shape].plugin, "sphere");
        assert_eq!(prop(&t, shape, "radius"), &XmlValue::Float(2.5));
        assert_eq!(prop(&t, shape, "n"), &XmlValue::Int(7));
        assert_eq!(prop(&t, shape, "flip_normals"), &XmlValue::Bool(true));
        assert_eq!(prop(&t, shape, "s"), &XmlValue::String("a b".into()));
        assert_eq!(prop(&t, shape, "center"), &XmlValue::Point(Vec3::new(1.0, 2.0, 3.0)));
        assert_eq!(prop(&t, shape, "v"), &XmlValue::Vector(Vec3::splat(4.0)));
        assert_eq!(prop(&t, shape, "sp"), &XmlValue::Float(0.25));
        assert_eq!(prop(&t, shape, "grey"), &XmlValue::Rgb(Vec3::splat(0.5)));
        // Unnamed children get generated names in order.
        assert_eq!(prop(&t, shape, "_arg_0"), &XmlValue::Ref { id: "white".into(), target: bsdf });
        assert_eq!(prop(&t, shape, "_arg_1"), &XmlValue::Object(3));
        assert_eq!(t.nodes[3].kind, ObjectKind::Emitter);
        assert_eq!(t.nodes[3].line, 15);
        // Root children are in document order.
        let kids: Vec<usize> = t.root().props.iter().filter_map(|p| t.target(&p.value)).collect();
        assert_eq!(kids, vec![1, 2]);
    }

    #[test]
    fn references_resolve_forward_and_named() {
        let t = parse(
            r#"<scene version="3.0.0">
  <bsdf type="diffuse"><ref name="reflectance" id="tex"/></bsdf>
  <texture type="checkerboard" id="tex"/>
  <alias id="tex" as="tex2"/>
</scene>"#,
        )
        .unwrap();
        let tex = t.ids["tex"];
        assert_eq!(t.ids["tex2"], tex);
        assert_eq!(prop(&t, 1, "reflectance"), &XmlValue::Ref { id: "tex".into(), target: tex });
    }

    #[test]
    fn defaults_and_substitution() {
        let xml = r#"<scene version="3.0.0">
  <default name="spp" value="64"/>
  <default name="sppx" value="5"/>
  <default name="res" value="256"/>
  <sensor type="$cam">
    <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
    <film type="hdrfilm">
      <integer name="width" value="$sppx"/>
      <string name="s" value="a$res\$res"/>
    </film>
  </sensor>
</scene>"#;
        let t = parse_d(xml, &[("cam", "perspective")]).unwrap();
        let sensor = 1;
        assert_eq!(t.nodes[sensor].plugin, "perspective");
        assert_eq!(prop(&t, 2, "sample_count"), &XmlValue::Int(64));
        // The longer name wins over its prefix.
        assert_eq!(prop(&t, 3, "width"), &XmlValue::Int(5));
        assert_eq!(prop(&t, 3, "s"), &XmlValue::String("a256$res".into()));
        // Overrides beat defaults.
        let t = parse_d(xml, &[("cam", "perspective"), ("spp", "16")]).unwrap();
        assert_eq!(prop(&t, 2, "sample_count"), &XmlValue::Int(16));
        // Undefined parameters and unused overrides are errors.
        let e = parse(xml).unwrap_err();
        assert_eq!(e.location.line, Some(5));
        assert!(e.message.contains("$cam"), "{e}");
        let e = parse_d(xml, &[("cam", "perspective"), ("bogus", "1")]).unwrap_err();
        assert!(e.message.contains("bogus"), "{e}");
        assert!(parse_d(xml, &[("cam", "perspective"), ("bad name", "1")]).is_err());
    }

    fn apply(m: &Mat4, p: Vec3) -> Vec3 {
        m.transform_point3(p)
    }

    #[test]
    fn transforms_compose_in_document_order() {
        let t = parse(
            r#"<scene version="3.0.0">
  <shape type="a"><transform name="to_world">
    <translate x="1" y="2" z="3"/>
    <scale value="2"/>
  </transform></shape>
  <shape type="b"><transform name="to_world">
    <scale x="2" y="3"/>
    <rotate z="1" angle="90"/>
    <translate value="0, 0, 5"/>
  </transform></shape>
  <shape type="c"><transform name="to_world">
    <matrix value="1 2 3 4  5 6 7 8  9 10 11 12  0 0 0 1"/>
  </transform></shape>
  <shape type="d"><transform name="to_world">
    <matrix value="0 -1 0, 1 0 0, 0 0 1"/>
    <translate x="1"/>
  </transform></shape>
  <shape type="e"><transform name="to_world">
    <rotate value="1 0 0" angle="90"/>
  </transform></shape>
</scene>"#,
        )
        .unwrap();
        let close = |a: Vec3, b: Vec3| (a - b).length() < 1e-5;
        // a: translate then scale: p -> 2 (p + t).
        let m = transform_of(&t, 1);
        assert!(close(apply(&m, Vec3::new(1.0, 1.0, 1.0)), Vec3::new(4.0, 6.0, 8.0)));
        // b: scale (2,3,1), rotate 90° about z (x -> y, y -> -x), translate z by 5.
        let m = transform_of(&t, 2);
        // (1,1,1) -> (2,3,1) -> (-3,2,1) -> (-3,2,6)
        assert!(close(apply(&m, Vec3::new(1.0, 1.0, 1.0)), Vec3::new(-3.0, 2.0, 6.0)), "{:?}", apply(&m, Vec3::ONE));
        // c: row-major matrix.
        let m = transform_of(&t, 3);
        assert!(close(apply(&m, Vec3::new(1.0, 0.0, 0.0)), Vec3::new(1.0 + 4.0, 5.0 + 8.0, 9.0 + 12.0)));
        assert!(close(apply(&m, Vec3::new(0.0, 1.0, 0.0)), Vec3::new(2.0 + 4.0, 6.0 + 8.0, 10.0 + 12.0)));
        // d: 3x3 matrix (x -> y, y -> -x), then translate x by 1.
        let m = transform_of(&t, 4);
        assert!(close(apply(&m, Vec3::new(1.0, 0.0, 0.0)), Vec3::new(1.0, 1.0, 0.0)));
        assert!(close(apply(&m, Vec3::new(0.0, 1.0, 0.0)), Vec3::new(0.0, 0.0, 0.0)));
        // e: right-handed rotation about x: y -> z.
        let m = transform_of(&t, 5);
        assert!(close(apply(&m, Vec3::new(0.0, 1.0, 0.0)), Vec3::new(0.0, 0.0, 1.0)));
    }

    #[test]
    fn rotation_matches_rodrigues() {
        // Unit axes: a proper rotation, the same as glam's.
        let axis = DVec3::new(1.0, -2.0, 0.5).normalize();
        let r = rotation(axis, 0.7);
        assert!(r.abs_diff_eq(DMat4::from_axis_angle(axis, 0.7), 1e-12));
        assert!((r.determinant() - 1.0).abs() < 1e-12);
        // 90° about z maps x to y; about y maps z to x.
        assert!(rotation(DVec3::Z, FRAC_PI_2).transform_point3(DVec3::X).abs_diff_eq(DVec3::Y, 1e-12));
        assert!(rotation(DVec3::Y, FRAC_PI_2).transform_point3(DVec3::Z).abs_diff_eq(DVec3::X, 1e-12));
        // A non-unit axis is used as given: about (0,0,2) by 90°, x -> (0, 2, 0) (the sin term
        // scales with |a|) and z -> (0, 0, 4) (c + a_z² (1 - c)).
        let r = rotation(DVec3::new(0.0, 0.0, 2.0), FRAC_PI_2);
        assert!(r.transform_point3(DVec3::X).abs_diff_eq(DVec3::new(0.0, 2.0, 0.0), 1e-12));
        assert!(r.transform_point3(DVec3::Z).abs_diff_eq(DVec3::new(0.0, 0.0, 4.0), 1e-12));
    }

    #[test]
    fn lookat_follows_mitsuba() {
        let t = parse(
            r#"<scene version="3.0.0">
  <sensor type="perspective"><transform name="to_world">
    <lookat origin="1, 2, 3" target="1, 2, 4" up="0, 1, 0"/>
  </transform></sensor>
  <sensor type="perspective"><transform name="to_world">
    <lookat origin="0 0 0" target="0 -1 0"/>
  </transform></sensor>
</scene>"#,
        )
        .unwrap();
        let m = transform_of(&t, 1);
        // dir = +z, left = up × dir = y × z = x, new_up = dir × left = z × x = y.
        let expect =
            Mat4::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 2.0, 3.0, 1.0]);
        assert!(m.abs_diff_eq(expect, 1e-6), "{m:?}");
        // Without up: any orthonormal frame whose z column is the view direction.
        let m = transform_of(&t, 2);
        let (x, y, z) = (m.x_axis.truncate(), m.y_axis.truncate(), m.z_axis.truncate());
        assert!((z - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-6);
        assert!(x.dot(y).abs() < 1e-6 && x.dot(z).abs() < 1e-6 && (x.length() - 1.0).abs() < 1e-6);
        assert!((x.cross(y) - z).length() < 1e-6);
    }

    #[test]
    fn version_and_root_checks() {
        assert!(parse(r#"<scene version="2.1.0"/>"#).is_ok());
        assert!(parse(r#"<scene version="3.5"/>"#).is_ok());
        expect_err("<scene/>", 1, "missing version");
        expect_err(r#"<scene version="0.6.0"/>"#, 1, "unsupported scene version");
        expect_err(r#"<scene version="abc"/>"#, 1, "invalid version");
        expect_err(r#"<bsdf version="3.0.0" type="diffuse"/>"#, 1, "root element must be <scene>");
        expect_err("<scene version=\"3.0.0\">\n<shape type=\"obj\">\n</scene>", 3, "XML syntax error");
        expect_err("", 1, "XML syntax error");
    }

    #[test]
    fn malformed_elements_are_errors_with_lines() {
        let cases: &[(&str, u32, &str)] = &[
            ("<foo/>", 2, "unknown element <foo>"),
            ("<shape type=\"obj\">\n<float name=\"x\" value=\"abc\"/></shape>", 3, "cannot parse \"abc\""),
            ("<shape type=\"obj\"><integer name=\"x\" value=\"1.5\"/></shape>", 2, "as an integer"),
            ("<shape type=\"obj\"><boolean name=\"x\" value=\"yes\"/></shape>", 2, "neither"),
            ("<shape type=\"obj\"><rgb name=\"x\" value=\"1 2\"/></shape>", 2, "expected 1 or 3 values"),
            ("<shape type=\"obj\"><rgb name=\"x\" value=\"1 2 nan\"/></shape>", 2, "finite number"),
            ("<shape type=\"obj\"><spectrum name=\"x\" value=\"400:1, 500:2\"/></shape>", 2, "wavelength"),
            ("<shape type=\"obj\"><spectrum name=\"x\" filename=\"a.spd\"/></shape>", 2, "not supported"),
            ("<shape type=\"obj\"><point name=\"x\" x=\"1\" y=\"2\"/></shape>", 2, "missing attribute \"z\""),
            ("<shape type=\"obj\"><point name=\"x\" value=\"1\" x=\"1\"/></shape>", 2, "not both"),
            ("<shape type=\"obj\"><float value=\"1\"/></shape>", 2, "missing attribute \"name\""),
            ("<shape type=\"obj\"><float name=\"a\" value=\"1\" foo=\"2\"/></shape>", 2, "unexpected attribute \"foo\""),
            ("<shape/>", 2, "missing attribute \"type\""),
            ("<shape type=\"obj\"><float name=\"a\" value=\"1\"/>\n<float name=\"a\" value=\"2\"/></shape>", 3, "given twice"),
            ("<bsdf type=\"a\" id=\"x\"/>\n<bsdf type=\"b\" id=\"x\"/>", 3, "duplicate id 'x'"),
            ("<shape type=\"obj\">\n<ref id=\"nothing\"/></shape>", 3, "unknown id 'nothing'"),
            ("<translate x=\"1\"/>", 2, "only appear inside <transform>"),
            ("<shape type=\"o\"><transform name=\"t\"><rotate angle=\"10\"/></transform></shape>", 2, "axis cannot be zero"),
            ("<shape type=\"o\"><transform name=\"t\"><rotate x=\"1\"/></transform></shape>", 2, "missing attribute \"angle\""),
            ("<shape type=\"o\"><transform name=\"t\">\n<matrix value=\"1 2 3\"/></transform></shape>", 3, "16 or 9"),
            ("<shape type=\"o\"><transform name=\"t\"><lookat origin=\"0 0 0\" target=\"0 0 0\"/></transform></shape>", 2, "invalid"),
            ("<shape type=\"o\"><transform name=\"t\"><lookat origin=\"0 0 0\" target=\"0 1 0\" up=\"0 1 0\"/></transform></shape>", 2, "invalid"),
            ("<shape type=\"o\"><transform name=\"t\"><float name=\"a\" value=\"1\"/></transform></shape>", 2, "unexpected <float>"),
            ("<shape type=\"o\"><float name=\"a\" value=\"1\"><float name=\"b\" value=\"1\"/></float></shape>", 2, "cannot appear inside <float>"),
            ("<include filename=\"does-not-exist.xml\"/>", 2, "not found"),
            ("<alias id=\"nope\" as=\"x\"/>", 2, "unknown id"),
            ("<default name=\"\" value=\"1\"/>", 2, "invalid parameter name"),
            ("<path value=\".\"/>", 2, "not supported"),
            ("<shape type=\"o\"><float name=\"a\" value=\"$undefined\"/></shape>", 2, "undefined parameter $undefined"),
            ("<scene version=\"3.0.0\"/>", 2, "cannot be nested"),
            ("<bsdf type=\"twosided\" id=\"a\"><ref id=\"a\"/></bsdf>", 2, "circular reference"),
        ];
        for (body, line, needle) in cases {
            let xml = format!("<scene version=\"3.0.0\">\n{body}\n</scene>");
            expect_err(&xml, *line, needle);
        }
    }

    /// Fuzzing regression (`xml` target, "assertion failed: c.is_finite()"): values are parsed in
    /// f64 and stored in f32; one finite in f64 but not in f32 became an infinite colour.
    #[test]
    fn values_beyond_single_precision_are_errors() {
        let cases: &[(&str, &str)] = &[
            ("<rgb name=\"x\" value=\"0.201e308 1 1\"/>", "<rgb>: value (2.01e307, 1e0, 1e0) is too large"),
            ("<rgb name=\"x\" value=\"-4e38\"/>", "too large for single precision"),
            ("<point name=\"x\" x=\"1\" y=\"1e39\" z=\"0\"/>", "<point>: value (1e0, 1e39, 0e0) is too large"),
            ("<vector name=\"x\" value=\"1e300\"/>", "too large for single precision"),
        ];
        for (body, needle) in cases {
            expect_err(&format!("<scene version=\"3.0.0\">\n<shape type=\"obj\">\n{body}</shape></scene>"), 3, needle);
        }
        // The largest f32 is fine.
        let t = parse(
            "<scene version=\"3.0.0\"><shape type=\"o\"><rgb name=\"x\" value=\"3.4028235e38\"/></shape></scene>",
        )
        .unwrap();
        assert_eq!(prop(&t, 1, "x"), &XmlValue::Rgb(Vec3::splat(f32::MAX)));
    }

    /// Duplicate parameters are found in constant time: a root with 100 000 children (a large
    /// exported scene) and an object with 50 000 parameters took quadratic time before.
    #[test]
    fn many_children_and_parameters_parse_in_linear_time() {
        let mut xml = String::from("<scene version=\"3.0.0\">");
        xml += &"<bsdf type=\"a\"/>".repeat(100_000);
        xml += "<shape type=\"s\">";
        for i in 0..50_000 {
            xml += &format!("<float name=\"p{i}\" value=\"1\"/>");
        }
        xml += "</shape></scene>";
        let start = std::time::Instant::now();
        let t = parse(&xml).unwrap();
        assert!(start.elapsed().as_secs_f64() < 2.0, "{:?}", start.elapsed());
        assert_eq!(t.root().props.len(), 100_001);
        assert_eq!(t.root().props[99_999].name, "_arg_99999");
        assert_eq!(t.nodes[100_001].props.len(), 50_000);
        // Duplicates are still found, in whichever node they are.
        xml.insert_str(xml.len() - "</shape></scene>".len(), "<float name=\"p17\" value=\"2\"/>");
        assert!(parse(&xml).unwrap_err().message.contains("parameter 'p17' of <shape type=\"s\"> given twice"));
    }

    /// `<scene>` holding `n` nested `<bsdf>`s.
    fn nested(n: usize) -> String {
        format!("<scene version=\"3.0.0\">{}{}</scene>", "<bsdf type=\"a\">".repeat(n), "</bsdf>".repeat(n))
    }

    /// Stack-overflow regression (found while fuzzing: the XML parser recurses once per level and
    /// so does this loader): deep nesting is an error.
    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        // The root counts: 255 levels inside <scene> are the most.
        let t = parse(&nested(MAX_NESTING_DEPTH - 1)).unwrap();
        assert_eq!(t.nodes.len(), MAX_NESTING_DEPTH);
        for n in [MAX_NESTING_DEPTH, 100_000] {
            let e = parse(&nested(n)).unwrap_err();
            assert!(e.message.contains("nested more than 256 deep"), "{n}: {e}");
            assert_eq!(e.location.line, Some(1));
        }
        // Unclosed tags count as well (the parser would recurse before finding the error).
        let e = parse(&format!("<scene version=\"3.0.0\">\n{}", "<bsdf type=\"a\">".repeat(300))).unwrap_err();
        assert!(e.message.contains("nested more than"), "{e}");
        assert_eq!(e.location.line, Some(2));
        // Self-closing tags, markup in comments, CDATA and PIs, and '>' or '/>' in attribute values
        // do not nest.
        let mut xml =
            String::from("<?xml version=\"1.0\"?>\n<!DOCTYPE scene>\n<scene version=\"3.0.0\"><shape type=\"a\">");
        for i in 0..400 {
            xml += &format!("<string name=\"s{i}\" value=\"a/>b>\"/><!-- <x><y> --><?pi <z> ?>");
        }
        xml += &format!("<![CDATA[{}]]></shape></scene>", "<q>".repeat(400));
        let t = parse(&xml).unwrap();
        assert_eq!(t.nodes[1].props.len(), 400);
    }

    #[test]
    fn nesting_depth_counts_across_includes() {
        let dir = temp_dir("deep-include");
        let inner = 150;
        std::fs::write(
            dir.join("inner.xml"),
            format!(
                "<bsdf version=\"3.0.0\" type=\"i\">{}{}</bsdf>",
                "<bsdf type=\"a\">".repeat(inner),
                "</bsdf>".repeat(inner)
            ),
        )
        .unwrap();
        let main = |outer: usize| {
            format!(
                "<scene version=\"3.0.0\">{}<include filename=\"inner.xml\"/>{}</scene>",
                "<bsdf type=\"a\">".repeat(outer),
                "</bsdf>".repeat(outer)
            )
        };
        std::fs::write(dir.join("ok.xml"), main(50)).unwrap();
        assert!(parse_file(&dir.join("ok.xml"), &[]).is_ok());
        // Each file alone is shallow enough, together they are not.
        std::fs::write(dir.join("deep.xml"), main(150)).unwrap();
        let e = parse_file(&dir.join("deep.xml"), &[]).unwrap_err();
        assert!(e.message.contains("nested more than 256 deep (across includes)"), "{e}");
        assert_eq!(e.location.file.as_deref(), Some(dir.join("inner.xml").as_path()));
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Entity declarations are refused: their expansion is unbounded (and Mitsuba's parser does
    /// not expand them). A DOCTYPE without them is fine.
    #[test]
    fn entity_declarations_are_refused() {
        let e =
            parse("<?xml version=\"1.0\"?>\n<!DOCTYPE scene [\n<!ENTITY v \"3.0.0\">\n]>\n<scene version=\"&v;\"/>")
                .unwrap_err();
        assert!(e.message.contains("entity declarations"), "{e}");
        assert_eq!(e.location.line, Some(3));
        // A "billion laughs" document within the XML parser's own reference limits (10 levels,
        // 255 references): about 40 MB of text from 2.7 kB.
        let mut xml = String::from("<!DOCTYPE scene [<!ENTITY l0 \"");
        xml += &"x".repeat(1000);
        xml += "\">";
        xml += &format!("<!ENTITY l1 \"{}\">]>", "&l0;".repeat(250));
        xml += &format!("<scene version=\"3.0.0\"><shape type=\"a\">{}</shape></scene>", "&l1;".repeat(160));
        let start = std::time::Instant::now();
        assert!(parse(&xml).unwrap_err().message.contains("entity declarations"));
        assert!(start.elapsed().as_secs_f64() < 0.5, "{:?}", start.elapsed());
        assert!(parse("<!DOCTYPE scene>\n<scene version=\"3.0.0\"/>").is_ok());
        assert!(parse(
            "<!DOCTYPE scene [ <!ELEMENT scene ANY> <!-- <!ENTITY x \"y\"> --> ]>\n<scene version=\"3.0.0\"/>"
        )
        .is_ok());
        // Predefined entities and character references still work.
        let t = parse(
            "<scene version=\"3.0.0\"><shape type=\"a\"><string name=\"s\" value=\"&lt;&amp;&#x41;\"/></shape></scene>",
        )
        .unwrap();
        assert_eq!(prop(&t, 1, "s"), &XmlValue::String("<&A".into()));
    }

    /// Memory/time regression: each `<default>` value may use the previous one twice, so 40 lines
    /// of defaults asked for 2^44 bytes (found while fuzzing the substitution code).
    #[test]
    fn parameter_substitution_is_bounded() {
        let mut xml = String::from("<scene version=\"3.0.0\">\n<default name=\"a\" value=\"xxxxxxxxxxxxxxxx\"/>\n");
        let mut prev = "a".to_string();
        for i in 0..40 {
            xml += &format!("<default name=\"b{i}\" value=\"${prev}${prev}\"/>\n");
            prev = format!("b{i}");
        }
        xml += "</scene>";
        let start = std::time::Instant::now();
        let e = parse(&xml).unwrap_err();
        assert!(start.elapsed().as_secs_f64() < 1.0, "{:?}", start.elapsed());
        assert!(e.message.contains("longer than 1 MiB"), "{e}");
        // b_i (line i + 3) is 16 · 2^(i+1) bytes long: b15 is exactly 1 MiB, b16 (line 19) too long.
        assert_eq!(e.location.line, Some(19), "{e}");
        assert!(e.message.contains("$b15"), "{e}");
        // The scanning budget: a 600 kB value that keeps a dollar (written `\\$`, stored `\$`), so
        // that every later parameter scans it again, substituted into attributes that 100 more
        // parameters then scan: 60 MB per attribute.
        let mut xml =
            format!("<scene version=\"3.0.0\">\n<default name=\"big\" value=\"{}\\\\$\"/>\n", "x".repeat(600_000));
        for i in 0..100 {
            xml += &format!("<default name=\"p{i}\" value=\"1\"/>\n");
        }
        xml += "<shape type=\"a\">\n";
        for i in 0..10 {
            xml += &format!("<string name=\"s{i}\" value=\"$big\"/>\n");
        }
        xml += "</shape></scene>";
        let start = std::time::Instant::now();
        let e = parse(&xml).unwrap_err();
        assert!(start.elapsed().as_secs_f64() < 1.0, "{:?}", start.elapsed());
        assert!(e.message.contains("too much work"), "{e}");
        // s0 is on line 104; the fifth attribute (s4) goes over 256 MB.
        assert_eq!(e.location.line, Some(108), "{e}");
    }

    #[test]
    fn includes_merge_scenes_and_nest_objects() {
        let dir = temp_dir("include");
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(
            dir.join("sub/materials.xml"),
            "<scene version=\"3.0.0\">\n  <default name=\"refl\" value=\"0.25\"/>\n  <bsdf type=\"diffuse\" id=\"m\">\n    <float name=\"reflectance\" value=\"$refl\"/>\n  </bsdf>\n</scene>",
        )
        .unwrap();
        std::fs::write(dir.join("sub/tex.xml"), "<texture version=\"3.0.0\" type=\"checkerboard\"/>").unwrap();
        std::fs::write(
            dir.join("main.xml"),
            r#"<scene version="3.0.0">
  <include filename="sub/materials.xml"/>
  <bsdf type="diffuse" id="n">
    <include filename="sub/tex.xml" name="reflectance"/>
  </bsdf>
  <shape type="sphere"><ref id="m"/></shape>
</scene>"#,
        )
        .unwrap();
        let t = parse_file(&dir.join("main.xml"), &[]).unwrap();
        let m = t.ids["m"];
        assert_eq!(t.files[t.nodes[m].file], dir.join("sub/materials.xml"));
        assert_eq!(t.nodes[m].line, 3);
        assert_eq!(prop(&t, m, "reflectance"), &XmlValue::Float(0.25));
        // The included bsdf is a child of the root, in order.
        let kids: Vec<usize> = t.root().props.iter().filter_map(|p| t.target(&p.value)).collect();
        assert_eq!(kids.len(), 3);
        assert_eq!(kids[0], m);
        let n = t.ids["n"];
        let XmlValue::Object(tex) = prop(&t, n, "reflectance") else { panic!() };
        assert_eq!(t.nodes[*tex].kind, ObjectKind::Texture);
        assert_eq!(t.nodes[*tex].plugin, "checkerboard");
        // Errors in included files name that file and the include site.
        std::fs::write(dir.join("bad.xml"), "<scene version=\"3.0.0\">\n\n<bogus/>\n</scene>").unwrap();
        std::fs::write(dir.join("main2.xml"), "<scene version=\"3.0.0\">\n<include filename=\"bad.xml\"/>\n</scene>")
            .unwrap();
        let e = parse_file(&dir.join("main2.xml"), &[]).unwrap_err();
        assert_eq!(e.location.file.as_deref(), Some(dir.join("bad.xml").as_path()));
        assert_eq!(e.location.line, Some(3));
        assert!(e.message.contains("main2.xml:2"), "{e}");
        // Recursive includes stop.
        std::fs::write(dir.join("loop.xml"), "<scene version=\"3.0.0\">\n<include filename=\"loop.xml\"/>\n</scene>")
            .unwrap();
        let e = parse_file(&dir.join("loop.xml"), &[]).unwrap_err();
        assert!(e.message.contains("nested includes"), "{e}");
        // Duplicate ids across files.
        std::fs::write(
            dir.join("dup.xml"),
            "<scene version=\"3.0.0\">\n<include filename=\"sub/materials.xml\"/>\n<bsdf type=\"diffuse\" id=\"m\"/>\n</scene>",
        )
        .unwrap();
        let e = parse_file(&dir.join("dup.xml"), &[]).unwrap_err();
        assert_eq!(e.location.line, Some(3));
        assert!(e.message.contains("duplicate id 'm'") && e.message.contains("materials.xml:3"), "{e}");
        // A missing file.
        let e = parse_file(&dir.join("nope.xml"), &[]).unwrap_err();
        assert!(e.to_string().contains("nope.xml"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn shared_scenes_parse() {
        let root = Path::new("/work/shared/scenes");
        let Ok(entries) = std::fs::read_dir(root) else {
            eprintln!("no shared scenes here; skipping");
            return;
        };
        let mut n = 0;
        for e in entries.flatten() {
            let path = e.path().join("scene.xml");
            if !path.is_file() {
                continue;
            }
            let t = parse_file(&path, &[("spp".into(), "8".into())]).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
            let kinds: Vec<ObjectKind> =
                t.root().props.iter().filter_map(|p| t.target(&p.value)).map(|i| t.nodes[i].kind).collect();
            assert!(kinds.contains(&ObjectKind::Sensor), "{}", path.display());
            assert!(kinds.contains(&ObjectKind::Integrator), "{}", path.display());
            assert!(kinds.contains(&ObjectKind::Shape), "{}", path.display());
            // The sampler's sample count came from the override.
            let sensor = t.nodes.iter().position(|n| n.kind == ObjectKind::Sensor).unwrap();
            let sampler = t.nodes[sensor]
                .props
                .iter()
                .filter_map(|p| t.target(&p.value))
                .find(|&i| t.nodes[i].kind == ObjectKind::Sampler)
                .unwrap();
            assert_eq!(prop(&t, sampler, "sample_count"), &XmlValue::Int(8));
        }
        assert!(n >= 4, "found only {n} scenes");
    }
}
