//! The little-endian byte writer, bounds-checked reader and FNV-1a checksum shared by the crate's
//! two binary formats: saved guiding fields ([`crate::persist`]) and BSDF tables
//! ([`crate::bsdf_table`]). Floats are written by their bits, so a round trip is exact.
//!
//! The formats themselves (magic, versions, layouts) stay with their owners; what they share is
//! how numbers become bytes and back, and that reading past the end is an error value
//! ([`Truncated`]), never a panic, which each format turns into its own error.

/// FNV-1a, 64 bits. Every step is a bijection of the state, so any single changed byte changes
/// the result.
pub(crate) fn fnv1a64(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Appends little-endian numbers to a byte vector.
#[derive(Debug, Default)]
pub(crate) struct Writer(pub(crate) Vec<u8>);

impl Writer {
    /// An empty writer with room for `n` bytes.
    pub(crate) fn with_capacity(n: usize) -> Self {
        Writer(Vec::with_capacity(n))
    }
    /// Raw bytes.
    pub(crate) fn bytes(&mut self, v: &[u8]) {
        self.0.extend_from_slice(v);
    }
    pub(crate) fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    pub(crate) fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    pub(crate) fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    pub(crate) fn f32s(&mut self, v: &[f32]) {
        v.iter().for_each(|&x| self.f32(x));
    }
}

/// A read past the end of the data: how many bytes the read needed (counted from the start of
/// the whole file) and how many there are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Truncated {
    /// Bytes the read needed, from the start of the file.
    pub(crate) needed: u64,
    /// Bytes present, from the start of the file.
    pub(crate) available: u64,
}

/// Reads little-endian numbers from a byte slice, refusing to read past its end.
pub(crate) struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
    /// Offset of `data` in the whole file (for error messages).
    base: usize,
}

impl<'a> Reader<'a> {
    /// A reader of `data` from its first byte; `base` is the offset of `data` in the file.
    pub(crate) fn new(data: &'a [u8], base: usize) -> Self {
        Reader { data, pos: 0, base }
    }
    /// The position of the next byte within `data`.
    pub(crate) fn pos(&self) -> usize {
        self.pos
    }
    /// Bytes not read yet.
    pub(crate) fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }
    /// The next `n` bytes.
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], Truncated> {
        if self.remaining() < n {
            return Err(Truncated {
                needed: (self.base as u64).saturating_add(self.pos as u64).saturating_add(n as u64),
                available: (self.base + self.data.len()) as u64,
            });
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    pub(crate) fn array<const N: usize>(&mut self) -> Result<[u8; N], Truncated> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    pub(crate) fn u8(&mut self) -> Result<u8, Truncated> {
        Ok(self.take(1)?[0])
    }
    pub(crate) fn u32(&mut self) -> Result<u32, Truncated> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    pub(crate) fn u64(&mut self) -> Result<u64, Truncated> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    pub(crate) fn f32(&mut self) -> Result<f32, Truncated> {
        Ok(f32::from_bits(self.u32()?))
    }
    pub(crate) fn f64(&mut self) -> Result<f64, Truncated> {
        Ok(f64::from_bits(self.u64()?))
    }
    pub(crate) fn f32s<const N: usize>(&mut self) -> Result<[f32; N], Truncated> {
        let mut a = [0f32; N];
        for v in &mut a {
            *v = self.f32()?;
        }
        Ok(a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The FNV-1a 64 test vectors of the algorithm's authors (Fowler, Noll, Vo: "FNV-1a" of "",
    /// "a" and "foobar").
    #[test]
    fn fnv1a64_matches_the_published_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn numbers_round_trip_and_reads_stop_at_the_end() {
        let mut w = Writer::default();
        w.u8(7);
        w.u32(0xdead_beef);
        w.u64(u64::MAX - 3);
        w.f32(-0.0);
        w.f64(f64::MIN_POSITIVE);
        w.f32s(&[1.5, f32::INFINITY]);
        w.bytes(b"xy");
        assert_eq!(w.0.len(), 1 + 4 + 8 + 4 + 8 + 8 + 2);
        assert_eq!(&w.0[1..5], &[0xef, 0xbe, 0xad, 0xde], "little endian");
        let mut r = Reader::new(&w.0, 100);
        assert_eq!(r.u8(), Ok(7));
        assert_eq!(r.u32(), Ok(0xdead_beef));
        assert_eq!(r.u64(), Ok(u64::MAX - 3));
        assert_eq!(r.f32().unwrap().to_bits(), (-0.0f32).to_bits());
        assert_eq!(r.f64(), Ok(f64::MIN_POSITIVE));
        assert_eq!(r.f32s::<2>(), Ok([1.5, f32::INFINITY]));
        assert_eq!(r.remaining(), 2);
        // Past the end: an error that counts from the start of the file, and nothing consumed.
        assert_eq!(r.u32(), Err(Truncated { needed: 100 + 33 + 4, available: 100 + 35 }));
        assert_eq!(r.take(2), Ok(&b"xy"[..]));
        assert_eq!(r.u8(), Err(Truncated { needed: 136, available: 135 }));
        assert!(r.take(usize::MAX).is_err());
    }
}
