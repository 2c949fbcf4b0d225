//! Saving and loading a trained [`GuidingField`] in a versioned binary format.
//!
//! All numbers are little-endian; floats are stored by their bits, so a round trip is exact.
//!
//! ```text
//! header   magic "PGCACHE\0" (8 bytes)
//!          format version u32                       (FORMAT_VERSION; checked before anything else)
//!          crate version: length u8 (≤ 64), UTF-8 bytes
//!          payload length u64
//!          payload checksum u64                     (FNV-1a 64 of the payload)
//!          header checksum u64                      (FNV-1a 64 of the header bytes before it)
//! payload  configuration (every FieldConfig value), bounds (6 f32), passes u32,
//!          record count u64, then the records, RECORD_BYTES each:
//!            position 3 f32, normal 3 f32, radius f32,
//!            stats: particles u64, weight sum f64, weighted distance f64, search radius f32,
//!                   last found u32, undersampled u8, created pass u32, updates u32,
//!            EM state: component count u8, MAX_COMPONENTS (8) lanes × (weight, mean x, mean y, precision xx,
//!                   xy, yy, log normaliser) f32, 8 log weights, 6 × 8 statistics, mean weight
//!                   f32, k u64, n cap u64, generator state u64
//! ```
//!
//! A file is refused, never trusted, with a [`PersistError`]: wrong magic, another format or
//! crate version, truncation, a length that does not match the data, a checksum mismatch, or
//! any value a live field cannot hold (non-finite numbers, non-unit normals, radii outside the
//! configured range, mixtures that are not normalised or not positive definite, statistics that
//! do not match the configuration). Nothing is allocated from a stored length before the length
//! has been checked against the bytes actually present. The record frames (rebuilt from the
//! normals), the pre-reduced mixtures and the lookup structure are derived data, recomputed on
//! loading; the particles of the last pass and the queued queries are not saved, so a loaded
//! field answers lookups and can continue training with new passes.

use crate::binary::{fnv1a64, Reader, Truncated, Writer};
use crate::cache::{Bounds, FieldConfig, FieldError, Frame, GuidingField, Record, RecordStats};
use crate::chart::Domain;
use crate::em::{EmConfig, EmRaw, EmState};
use crate::gmm::{Gmm, MAX_COMPONENTS};
use crate::reduce::reduce;
use std::fmt;
use std::io::{Read, Write};
use std::path::Path;

/// Magic bytes at the start of a saved field.
pub const MAGIC: [u8; 8] = *b"PGCACHE\0";
/// Version of the binary layout.
pub const FORMAT_VERSION: u32 = 3;
/// The version of this crate, which must match the saving crate's.
pub const CRATE_VERSION: &str = env!("CARGO_PKG_VERSION");
/// Bytes per stored record.
pub const RECORD_BYTES: usize =
    7 * 4 + (8 + 8 + 8 + 4 + 4 + 1 + 4 + 4) + 1 + MAX_COMPONENTS * 4 * (7 + 1 + 6) + 4 + 3 * 8;

/// Why a saved field was refused.
#[derive(Debug)]
pub enum PersistError {
    /// Reading or writing failed.
    Io(std::io::Error),
    /// The data does not start with [`MAGIC`].
    NotAFieldFile,
    /// Another binary layout.
    UnsupportedFormat {
        /// Version in the file.
        found: u32,
        /// Version this crate reads.
        expected: u32,
    },
    /// Saved by another version of the crate.
    CrateVersionMismatch {
        /// Version in the file.
        found: String,
        /// This crate's version.
        expected: &'static str,
    },
    /// The data ends before the structure it announces.
    Truncated {
        /// Bytes the structure needs (at least).
        needed: u64,
        /// Bytes present.
        available: u64,
    },
    /// The data is damaged or inconsistent (what was wrong).
    Corrupt(String),
    /// The stored configuration or bounds are not valid.
    InvalidConfig(FieldError),
}

impl fmt::Display for PersistError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PersistError::Io(e) => write!(f, "guiding field file: I/O error: {e}"),
            PersistError::NotAFieldFile => write!(f, "not a guiding field file (bad magic bytes)"),
            PersistError::UnsupportedFormat { found, expected } => {
                write!(f, "guiding field file has format version {found}, this build reads version {expected}")
            }
            PersistError::CrateVersionMismatch { found, expected } => {
                write!(f, "guiding field file was written by guiding {found}, this is guiding {expected}")
            }
            PersistError::Truncated { needed, available } => {
                write!(f, "guiding field file is truncated: needs at least {needed} bytes, has {available}")
            }
            PersistError::Corrupt(what) => write!(f, "guiding field file is corrupt: {what}"),
            PersistError::InvalidConfig(e) => write!(f, "guiding field file holds an invalid configuration: {e}"),
        }
    }
}

impl std::error::Error for PersistError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            PersistError::Io(e) => Some(e),
            PersistError::InvalidConfig(e) => Some(e),
            _ => None,
        }
    }
}

impl From<std::io::Error> for PersistError {
    fn from(e: std::io::Error) -> Self {
        PersistError::Io(e)
    }
}

fn corrupt(what: impl Into<String>) -> PersistError {
    PersistError::Corrupt(what.into())
}

impl From<Truncated> for PersistError {
    fn from(t: Truncated) -> Self {
        PersistError::Truncated { needed: t.needed, available: t.available }
    }
}

/// A flag byte: 0 or 1, anything else is corruption.
fn get_bool(r: &mut Reader) -> Result<bool, PersistError> {
    match r.u8()? {
        0 => Ok(false),
        1 => Ok(true),
        _ => Err(corrupt("a flag is neither 0 nor 1")),
    }
}

fn put_config(w: &mut Writer, c: &FieldConfig) {
    let e = &c.em;
    w.u32(e.components as u32);
    w.f32s(&[e.alpha]);
    w.u32(e.batch_size);
    w.f32s(&[e.prior_a, e.prior_b, e.prior_v, e.min_determinant, e.init_variance, e.tolerance]);
    w.u32(e.max_sweeps);
    match e.domain {
        Domain::Rect { min, max } => {
            w.u8(0);
            w.f32s(&[min[0], min[1], max[0], max[1]]);
        }
        Domain::Disk { radius } => {
            w.u8(1);
            w.f32s(&[radius, 0.0, 0.0, 0.0]);
        }
    }
    w.u32(c.knn as u32);
    w.f32s(&[c.size_mult, c.min_radius, c.max_radius, c.kl_threshold, c.search_clamp_min, c.search_clamp_max]);
    w.u32(c.undersampled_coef);
    w.u8(c.neighbour_clamping as u8);
    w.f32s(&[c.neighbour_dot, c.filter_direction_dot, c.filter_normal_dot]);
    w.u32(c.reduce_components as u32);
    w.f32(c.reduce_tau);
    w.u32(c.max_rounds);
    w.u8(c.parallax as u8);
    w.u64(c.seed);
}

fn get_config(r: &mut Reader) -> Result<FieldConfig, PersistError> {
    let components = r.u32()? as usize;
    let alpha = r.f32()?;
    let batch_size = r.u32()?;
    let [prior_a, prior_b, prior_v, min_determinant, init_variance, tolerance] = r.f32s()?;
    let max_sweeps = r.u32()?;
    let tag = r.u8()?;
    let d: [f32; 4] = r.f32s()?;
    let domain = match tag {
        0 => Domain::Rect { min: [d[0], d[1]], max: [d[2], d[3]] },
        1 => Domain::Disk { radius: d[0] },
        _ => return Err(corrupt("unknown chart domain")),
    };
    let em = EmConfig {
        components,
        alpha,
        batch_size,
        prior_a,
        prior_b,
        prior_v,
        min_determinant,
        init_variance,
        tolerance,
        max_sweeps,
        domain,
    };
    let knn = r.u32()? as usize;
    let [size_mult, min_radius, max_radius, kl_threshold, search_clamp_min, search_clamp_max] = r.f32s()?;
    let undersampled_coef = r.u32()?;
    let neighbour_clamping = get_bool(r)?;
    let [neighbour_dot, filter_direction_dot, filter_normal_dot] = r.f32s()?;
    let reduce_components = r.u32()? as usize;
    let reduce_tau = r.f32()?;
    let max_rounds = r.u32()?;
    let parallax = get_bool(r)?;
    let seed = r.u64()?;
    Ok(FieldConfig {
        em,
        knn,
        size_mult,
        min_radius,
        max_radius,
        kl_threshold,
        search_clamp_min,
        search_clamp_max,
        undersampled_coef,
        neighbour_clamping,
        neighbour_dot,
        filter_direction_dot,
        filter_normal_dot,
        reduce_components,
        reduce_tau,
        max_rounds,
        parallax,
        seed,
    })
}

fn put_record(w: &mut Writer, rec: &Record) {
    w.f32s(&rec.position);
    w.f32s(&rec.frame.normal);
    w.f32(rec.radius);
    let s = &rec.stats;
    w.u64(s.particles);
    w.f64(s.weight_sum);
    w.f64(s.weighted_distance);
    w.f32(s.search_radius);
    w.u32(s.last_found);
    w.u8(s.undersampled as u8);
    w.u32(s.created_pass);
    w.u32(s.updates);
    let raw = rec.em.to_raw();
    let m = &raw.mixture;
    w.u8(m.len() as u8);
    for i in 0..MAX_COMPONENTS {
        if i < m.len() {
            let (mean, prec) = (m.mean(i), m.precision(i));
            w.f32s(&[m.weight(i), mean[0], mean[1], prec[0], prec[1], prec[2], m.log_norm(i)]);
        } else {
            w.f32s(&[0.0; 7]);
        }
    }
    for a in [&raw.log_weight, &raw.s0, &raw.s1x, &raw.s1y, &raw.s2xx, &raw.s2xy, &raw.s2yy] {
        w.f32s(a);
    }
    w.f32(raw.mean_weight);
    w.u64(raw.k);
    w.u64(raw.n_cap);
    w.u64(raw.rng);
}

/// Reads and validates one record.
fn get_record(r: &mut Reader, field: &GuidingField) -> Result<Record, PersistError> {
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    let position: [f32; 3] = r.f32s()?;
    let normal: [f32; 3] = r.f32s()?;
    let radius = r.f32()?;
    if !finite(&position) || !finite(&normal) {
        return Err(corrupt("a record position or normal is not finite"));
    }
    let len2 = normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2];
    if !((len2 - 1.0).abs() < 1e-4) {
        return Err(corrupt("a record normal is not unit length"));
    }
    let (lo, hi) = field.radius_range();
    if !(radius >= lo * (1.0 - 1e-6) && radius <= hi * (1.0 + 1e-6)) {
        return Err(corrupt("a record radius is outside the configured range"));
    }
    let stats = RecordStats {
        particles: r.u64()?,
        weight_sum: r.f64()?,
        weighted_distance: r.f64()?,
        search_radius: r.f32()?,
        last_found: r.u32()?,
        undersampled: get_bool(r)?,
        created_pass: r.u32()?,
        updates: r.u32()?,
    };
    // Counters far beyond any real training (2^53 particles, 2^31 passes) are corrupt; the
    // bound also keeps later increments from overflowing.
    if stats.particles > 1 << 53 || stats.updates > 1 << 31 || stats.created_pass > 1 << 31 {
        return Err(corrupt("record counters out of range"));
    }
    if !(stats.weight_sum >= 0.0)
        || !stats.weight_sum.is_finite()
        || !(stats.weighted_distance >= 0.0)
        || !(stats.search_radius >= 0.0)
        || !stats.search_radius.is_finite()
    {
        return Err(corrupt("record statistics out of range"));
    }
    let len = r.u8()? as usize;
    if len == 0 || len > MAX_COMPONENTS {
        return Err(corrupt("a mixture has an invalid component count"));
    }
    let mut mixture = Gmm::new();
    let mut wsum = 0.0f64;
    for i in 0..MAX_COMPONENTS {
        let [w, mx, my, pxx, pxy, pyy, ln]: [f32; 7] = r.f32s()?;
        if i >= len {
            if [w, mx, my, pxx, pxy, pyy, ln].iter().any(|v| v.to_bits() != 0) {
                return Err(corrupt("an unused mixture lane is not zero"));
            }
            continue;
        }
        let det = pxx * pyy - pxy * pxy;
        if !finite(&[w, mx, my, pxx, pxy, pyy, ln]) || !(w >= 0.0) || !(pxx > 0.0) || !(pyy > 0.0) || !(det > 0.0) {
            return Err(corrupt("a mixture component is invalid"));
        }
        let want_ln = 0.5 * (det as f64).ln() - crate::gmm::LN_2PI as f64;
        if (ln as f64 - want_ln).abs() > 1e-3 * (1.0 + want_ln.abs()) {
            return Err(corrupt("a mixture normaliser does not match its precision"));
        }
        wsum += w as f64;
        mixture.push_raw(w, [mx, my], [pxx, pxy, pyy], ln);
    }
    if (wsum - 1.0).abs() > 1e-4 {
        return Err(corrupt("mixture weights do not sum to one"));
    }
    let log_weight = r.f32s()?;
    let s0 = r.f32s()?;
    let s1x = r.f32s()?;
    let s1y = r.f32s()?;
    let s2xx = r.f32s()?;
    let s2xy = r.f32s()?;
    let s2yy = r.f32s()?;
    let mean_weight = r.f32()?;
    let k = r.u64()?;
    let n_cap = r.u64()?;
    let rng = r.u64()?;
    if k > 1 << 53 {
        return Err(corrupt("an EM sample count is out of range"));
    }
    let raw = EmRaw { mixture, log_weight, s0, s1x, s1y, s2xx, s2xy, s2yy, mean_weight, k, n_cap, rng };
    let em = EmState::from_raw(field.config().em.clone(), raw)
        .ok_or_else(|| corrupt("an EM state does not match the configuration"))?;
    let c = field.config();
    let reduced = reduce(em.mixture(), c.reduce_components, c.reduce_tau as f64).0;
    Ok(Record { position, frame: Frame::from_normal(normal), radius, em, reduced, stats })
}

impl GuidingField {
    /// The field in the binary format (see [`crate::persist`]).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut p = Writer::with_capacity(256 + self.records.len() * RECORD_BYTES);
        put_config(&mut p, &self.config);
        p.f32s(&self.bounds.min);
        p.f32s(&self.bounds.max);
        p.u32(self.pass);
        p.u64(self.records.len() as u64);
        for rec in &self.records {
            put_record(&mut p, rec);
        }
        let payload = p.0;
        let mut h = Writer::with_capacity(payload.len() + 128);
        h.bytes(&MAGIC);
        h.u32(FORMAT_VERSION);
        h.u8(CRATE_VERSION.len() as u8);
        h.bytes(CRATE_VERSION.as_bytes());
        h.u64(payload.len() as u64);
        h.u64(fnv1a64(&payload));
        let hc = fnv1a64(&h.0);
        h.u64(hc);
        h.bytes(&payload);
        h.0
    }

    /// Writes the field (see [`crate::persist`]).
    pub fn save(&self, mut out: impl Write) -> Result<(), PersistError> {
        out.write_all(&self.to_bytes())?;
        out.flush()?;
        Ok(())
    }

    /// Writes the field to a file.
    pub fn save_file(&self, path: impl AsRef<Path>) -> Result<(), PersistError> {
        let f = std::fs::File::create(path)?;
        self.save(std::io::BufWriter::new(f))
    }

    /// Reads a field written by [`GuidingField::save`] (the whole stream).
    pub fn load(mut input: impl Read) -> Result<GuidingField, PersistError> {
        let mut data = Vec::new();
        input.read_to_end(&mut data)?;
        GuidingField::from_bytes(&data)
    }

    /// Reads a field from a file.
    pub fn load_file(path: impl AsRef<Path>) -> Result<GuidingField, PersistError> {
        GuidingField::load(std::io::BufReader::new(std::fs::File::open(path)?))
    }

    /// Parses and validates a field from the bytes of [`GuidingField::to_bytes`].
    pub fn from_bytes(data: &[u8]) -> Result<GuidingField, PersistError> {
        let mut r = Reader::new(data, 0);
        // Magic and format version first: their place never changes between versions.
        let magic: [u8; 8] = r.array().map_err(|_| {
            if data.len() < MAGIC.len() && MAGIC.starts_with(data) {
                PersistError::Truncated { needed: MAGIC.len() as u64, available: data.len() as u64 }
            } else {
                PersistError::NotAFieldFile
            }
        })?;
        if magic != MAGIC {
            return Err(PersistError::NotAFieldFile);
        }
        let format = r.u32()?;
        if format != FORMAT_VERSION {
            return Err(PersistError::UnsupportedFormat { found: format, expected: FORMAT_VERSION });
        }
        let vlen = r.u8()? as usize;
        if vlen > 64 {
            return Err(corrupt("crate version string too long"));
        }
        let version = r.take(vlen)?;
        let payload_len = r.u64()?;
        let payload_sum = r.u64()?;
        let header_end = r.pos();
        let header_sum = r.u64()?;
        if fnv1a64(&data[..header_end]) != header_sum {
            return Err(corrupt("header checksum mismatch"));
        }
        if version != CRATE_VERSION.as_bytes() {
            return Err(PersistError::CrateVersionMismatch {
                found: String::from_utf8_lossy(version).into_owned(),
                expected: CRATE_VERSION,
            });
        }
        let available = r.remaining() as u64;
        if payload_len > available {
            return Err(PersistError::Truncated { needed: r.pos() as u64 + payload_len, available: data.len() as u64 });
        }
        if payload_len < available {
            return Err(corrupt("trailing bytes after the payload"));
        }
        let payload = &data[r.pos()..];
        if fnv1a64(payload) != payload_sum {
            return Err(corrupt("payload checksum mismatch"));
        }
        let mut p = Reader::new(payload, r.pos());
        let config = get_config(&mut p)?;
        let bounds = Bounds { min: p.f32s()?, max: p.f32s()? };
        let pass = p.u32()?;
        if pass > 1 << 31 {
            return Err(corrupt("pass count out of range"));
        }
        let count = p.u64()?;
        // The count must match the bytes present before anything is allocated from it.
        if count.checked_mul(RECORD_BYTES as u64) != Some(p.remaining() as u64) {
            return Err(corrupt(format!("record count {count} does not match the payload size")));
        }
        let mut field = GuidingField::new(config.clone(), bounds).map_err(PersistError::InvalidConfig)?;
        if *field.config() != config {
            return Err(corrupt("stored EM configuration is not in its canonical (clamped) form"));
        }
        let mut records = Vec::with_capacity(count as usize);
        for _ in 0..count {
            records.push(get_record(&mut p, &field)?);
        }
        field = GuidingField::from_parts(config, bounds, pass, records).map_err(PersistError::InvalidConfig)?;
        Ok(field)
    }
}

#[cfg(test)]
mod tests;
