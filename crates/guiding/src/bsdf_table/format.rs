//! The binary format of a [`BsdfTable`] ([`BsdfTable::to_bytes`], [`BsdfTable::from_bytes`]),
//! little endian through the crate's shared [`crate::binary`] writer, reader and checksum.

use super::{BinFit, BsdfTable, LobeGmm, TableConfig, TableError};
use crate::binary::{fnv1a64, Reader, Truncated, Writer};
use std::path::Path;

const MAGIC: &[u8; 8] = b"PGBSDFT\0";
const FORMAT_VERSION: u32 = 1;

/// Appends the configuration: the eight counts as u32, `em_tolerance` (f64), `kl_tolerance`
/// (f32), `seed` (u64), then the roughness rows (f32 each). Also the configuration's part of
/// a [`super::TableStore`] key and file name.
pub(super) fn put_config(w: &mut Writer, c: &TableConfig) {
    for v in [
        c.theta_bins,
        c.phi_bins,
        c.roughness.len(),
        c.max_components,
        c.fit_samples,
        c.validation_samples,
        c.em_iterations,
        c.refine_iterations,
    ] {
        w.u32(v as u32);
    }
    w.f64(c.em_tolerance);
    w.f32(c.kl_tolerance);
    w.u64(c.seed);
    w.f32s(&c.roughness);
}

impl From<Truncated> for TableError {
    fn from(_: Truncated) -> Self {
        TableError::Format("truncated".to_string())
    }
}

fn get_config(r: &mut Reader) -> Result<TableConfig, TableError> {
    let mut v = [0usize; 8];
    for x in &mut v {
        *x = r.u32()? as usize;
    }
    let em_tolerance = r.f64()?;
    let kl_tolerance = r.f32()?;
    let seed = r.u64()?;
    if v[2] > 1024 {
        return Err(TableError::Format("too many roughness rows".to_string()));
    }
    let mut roughness = Vec::with_capacity(v[2]);
    for _ in 0..v[2] {
        roughness.push(r.f32()?);
    }
    Ok(TableConfig {
        theta_bins: v[0],
        phi_bins: v[1],
        roughness,
        max_components: v[3],
        fit_samples: v[4],
        validation_samples: v[5],
        em_iterations: v[6],
        refine_iterations: v[7],
        em_tolerance,
        kl_tolerance,
        seed,
    })
}

impl BsdfTable {
    /// The table in the versioned binary format (see [`BsdfTable::from_bytes`]).
    ///
    /// Layout, little endian: the magic `PGBSDFT\0`, the format version (u32), the
    /// configuration, the key (u32 length + UTF-8), then per bin the component count (u8),
    /// albedo, KL and its standard error (f32), and per component the weight, mean and
    /// precision `[xx, xy, yy]` (six f32); last, the FNV-1a 64 checksum of everything before.
    pub fn to_bytes(&self) -> Vec<u8> {
        let c = &self.config;
        let mut w = Writer::with_capacity(64 + self.bins.len() * (13 + 24 * 4));
        w.bytes(MAGIC);
        w.u32(FORMAT_VERSION);
        put_config(&mut w, c);
        w.u32(self.key.len() as u32);
        w.bytes(self.key.as_bytes());
        for b in &self.bins {
            let m = &b.mixture;
            w.u8(m.len() as u8);
            w.f32s(&[b.albedo, b.kl, b.kl_se]);
            for i in 0..m.len() {
                let (mean, prec) = (m.mean(i), m.precision(i));
                w.f32s(&[m.weight(i), mean[0], mean[1], prec[0], prec[1], prec[2]]);
            }
        }
        let h = fnv1a64(&w.0);
        w.u64(h);
        w.0
    }

    /// Reads a table written by [`BsdfTable::to_bytes`]. Refuses (with
    /// [`TableError::Format`]) a wrong magic or version, a checksum mismatch, truncated or
    /// trailing data, an invalid configuration, and any component that is not finite, has a
    /// non-positive weight or a precision that is not positive definite, or a mixture whose
    /// weights do not sum to one.
    pub fn from_bytes(bytes: &[u8]) -> Result<BsdfTable, TableError> {
        let bad = |m: &str| TableError::Format(m.to_string());
        if bytes.len() < MAGIC.len() + 4 + 8 {
            return Err(bad("too short"));
        }
        if &bytes[..MAGIC.len()] != MAGIC {
            return Err(bad("not a BSDF table (bad magic)"));
        }
        let (body, tail) = bytes.split_at(bytes.len() - 8);
        let version = u32::from_le_bytes(bytes[MAGIC.len()..MAGIC.len() + 4].try_into().map_err(|_| bad("short"))?);
        if version != FORMAT_VERSION {
            return Err(TableError::Format(format!("format version {version}, expected {FORMAT_VERSION}")));
        }
        let stored = u64::from_le_bytes(tail.try_into().map_err(|_| bad("short"))?);
        if fnv1a64(body) != stored {
            return Err(bad("checksum mismatch (corrupt or truncated)"));
        }
        let mut r = Reader::new(body, 0);
        r.take(MAGIC.len() + 4)?; // magic and version, checked above
        let config = get_config(&mut r)?;
        config.validate().map_err(|e| TableError::Format(e.to_string()))?;
        let key_len = r.u32()? as usize;
        if key_len > 1 << 16 {
            return Err(bad("key too long"));
        }
        let key = String::from_utf8(r.take(key_len)?.to_vec()).map_err(|_| bad("key is not UTF-8"))?;
        let n = config.theta_bins * config.phi_bins * config.roughness.len();
        if n > 1 << 22 {
            return Err(bad("too many bins"));
        }
        let mut bins = Vec::with_capacity(n);
        for _ in 0..n {
            let k = r.u8()? as usize;
            if k > config.max_components {
                return Err(bad("more components than max_components"));
            }
            let (albedo, kl, kl_se) = (r.f32()?, r.f32()?, r.f32()?);
            if !(albedo >= 0.0) || !albedo.is_finite() || !kl.is_finite() || !kl_se.is_finite() {
                return Err(bad("invalid albedo or KL"));
            }
            let mut m = LobeGmm::new();
            let mut sum = 0.0;
            for _ in 0..k {
                let v = [r.f32()?, r.f32()?, r.f32()?, r.f32()?, r.f32()?, r.f32()?];
                if v.iter().any(|x| !x.is_finite()) || !(v[0] > 0.0) || v[0] > 1.0 {
                    return Err(bad("invalid component"));
                }
                m.push_precision(v[0], [v[1], v[2]], [v[3], v[4], v[5]])
                    .ok_or_else(|| bad("precision not positive definite"))?;
                sum += v[0];
            }
            if k > 0 && !((sum - 1.0).abs() < 1e-4) {
                return Err(bad("weights do not sum to one"));
            }
            bins.push(BinFit { mixture: m, albedo, kl, kl_se });
        }
        if r.remaining() != 0 {
            return Err(bad("trailing data"));
        }
        Ok(Self::assemble(key, config, bins))
    }

    /// Writes [`BsdfTable::to_bytes`] to `path` (through a temporary file renamed into place).
    pub fn save(&self, path: &Path) -> Result<(), TableError> {
        let tmp = path.with_extension(format!("tmp{}", std::process::id()));
        std::fs::write(&tmp, self.to_bytes())?;
        std::fs::rename(&tmp, path).inspect_err(|_| {
            let _ = std::fs::remove_file(&tmp);
        })?;
        Ok(())
    }

    /// Reads a table saved by [`BsdfTable::save`].
    pub fn load(path: &Path) -> Result<BsdfTable, TableError> {
        let bytes = std::fs::read(path)?;
        Self::from_bytes(&bytes)
    }
}
