//! Tests of saving and loading fields.

use super::*;
use crate::cache::tests::{disk_particles, train, Scene};

/// A small trained field (a few records).
fn small_field() -> GuidingField {
    let mut rng = chi2::Uniform::new(3);
    let bounds = Bounds { min: [0.0; 3], max: [10.0; 3] };
    // Six components: the unused mixture lanes are part of the format and checked too.
    let mut config = FieldConfig::default();
    config.em.components = 6;
    let mut field = GuidingField::new(config, bounds).unwrap();
    let f = Frame::from_normal([0.0, 0.0, 1.0]);
    let g = crate::gmm::tests::disk_mixtures()[1].1;
    let mut ps = disk_particles(&mut rng, [5.0, 5.0, 5.0], &f, 0.05, 300, &g, 1.0);
    ps.extend(disk_particles(&mut rng, [5.5, 5.0, 5.0], &f, 0.05, 300, &g, 2.0));
    field.add_particles(&ps);
    field.end_pass();
    field.query_or_create([5.0, 5.0, 5.0], [0.0, 0.0, 1.0]);
    field.query_or_create([5.5, 5.0, 5.0], [0.0, 0.0, 1.0]);
    field.flush();
    assert_eq!(field.records().len(), 2);
    field
}

/// Rewrites the checksums of a (modified) file so that only the semantic checks can refuse it.
fn reseal(mut data: Vec<u8>) -> Vec<u8> {
    let vlen = data[12] as usize;
    let at = 13 + vlen;
    let payload_start = at + 24;
    let payload_len = (data.len() - payload_start) as u64;
    data[at..at + 8].copy_from_slice(&payload_len.to_le_bytes());
    let ps = fnv1a64(&data[payload_start..]);
    data[at + 8..at + 16].copy_from_slice(&ps.to_le_bytes());
    let hs = fnv1a64(&data[..at + 16]);
    data[at + 16..at + 24].copy_from_slice(&hs.to_le_bytes());
    data
}

fn payload_start(data: &[u8]) -> usize {
    13 + data[12] as usize + 24
}

#[test]
fn round_trip_is_bit_identical() {
    let scene = Scene::new();
    let field = train(&scene, 2, 15_000, 800);
    let bytes = field.to_bytes();
    let loaded = GuidingField::from_bytes(&bytes).unwrap();
    assert_eq!(loaded.to_bytes(), bytes);
    assert_eq!(loaded.records(), field.records());
    assert_eq!(loaded.config(), field.config());
    assert_eq!(loaded.pass(), field.pass());
    assert_eq!(loaded.bounds(), field.bounds());
    // The rebuilt lookup structure answers as the original.
    let mut rng = chi2::Uniform::new(5);
    for (p, n) in scene.queries(77, 5000) {
        let p = crate::cache::tests::v_add(p, n, 0.01 * (rng.next_f32() - 0.5));
        assert_eq!(loaded.lookup(p, n).map(|r| r.index), field.lookup(p, n).map(|r| r.index));
    }
    // Through a file.
    let path = std::env::temp_dir().join(format!("pathguide-field-{}.bin", std::process::id()));
    field.save_file(&path).unwrap();
    let from_file = GuidingField::load_file(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(from_file.to_bytes(), bytes);
    assert!(matches!(GuidingField::load_file(&path), Err(PersistError::Io(_))));
    // A loaded field continues training.
    let mut cont = loaded;
    cont.add_particles(&scene.particles(9, 5000));
    let r = cont.end_pass();
    assert!(r.refreshed > 0);
}

#[test]
fn truncated_files_are_refused_at_every_length() {
    let bytes = small_field().to_bytes();
    // Configuration 57 + 66 bytes, bounds 24, passes 4, count 8, two records.
    assert_eq!(bytes.len(), payload_start(&bytes) + 123 + 36 + 2 * RECORD_BYTES);
    for len in 0..bytes.len() {
        match GuidingField::from_bytes(&bytes[..len]) {
            Err(PersistError::Truncated { needed, available }) => {
                assert_eq!(available, len as u64);
                assert!(needed > available);
            }
            Err(e) => panic!("length {len}: {e}"),
            Ok(_) => panic!("length {len}: accepted"),
        }
    }
    // Trailing bytes are refused too.
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(matches!(GuidingField::from_bytes(&longer), Err(PersistError::Corrupt(_))));
}

#[test]
fn every_flipped_byte_is_detected() {
    let bytes = small_field().to_bytes();
    let ps = payload_start(&bytes);
    for i in 0..bytes.len() {
        for flip in [0x01u8, 0x80] {
            let mut d = bytes.clone();
            d[i] ^= flip;
            let e = match GuidingField::from_bytes(&d) {
                Ok(_) => panic!("byte {i} ^ {flip:#x}: accepted"),
                Err(e) => e,
            };
            let ok = match i {
                0..8 => matches!(e, PersistError::NotAFieldFile),
                8..12 => matches!(e, PersistError::UnsupportedFormat { .. }),
                // The version length moves every later field: a checksum or length error.
                _ if i < ps => matches!(e, PersistError::Corrupt(_) | PersistError::Truncated { .. }),
                _ => matches!(e, PersistError::Corrupt(ref m) if m.contains("checksum")),
            };
            assert!(ok, "byte {i} ^ {flip:#x}: {e}");
        }
    }
}

#[test]
fn other_versions_are_refused() {
    let bytes = small_field().to_bytes();
    let mut d = bytes.clone();
    let other = FORMAT_VERSION + 1;
    d[8..12].copy_from_slice(&other.to_le_bytes());
    match GuidingField::from_bytes(&d) {
        Err(e @ PersistError::UnsupportedFormat { found, expected: FORMAT_VERSION }) if found == other => {
            assert!(e.to_string().contains(&format!("format version {other}")), "{e}");
        }
        other => panic!("{other:?}"),
    }
    // Another crate version, with consistent checksums.
    let vlen = bytes[12] as usize;
    let mut d = bytes[..12].to_vec();
    d.push(5);
    d.extend_from_slice(b"9.9.9");
    d.extend_from_slice(&bytes[13 + vlen..]);
    match GuidingField::from_bytes(&reseal(d)) {
        Err(e @ PersistError::CrateVersionMismatch { .. }) => {
            assert!(e.to_string().contains("9.9.9") && e.to_string().contains(CRATE_VERSION), "{e}");
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(GuidingField::from_bytes(b"not a field file at all"), Err(PersistError::NotAFieldFile)));
    assert!(matches!(GuidingField::from_bytes(b"PGCA"), Err(PersistError::Truncated { .. })));
    assert!(matches!(GuidingField::from_bytes(b"XY"), Err(PersistError::NotAFieldFile)));
}

#[test]
fn inconsistent_contents_are_refused_even_with_valid_checksums() {
    let bytes = small_field().to_bytes();
    let ps = payload_start(&bytes);
    let records_at = bytes.len() - 2 * RECORD_BYTES;
    let count_at = records_at - 8;
    let set = |d: &mut Vec<u8>, at: usize, v: &[u8]| d[at..at + v.len()].copy_from_slice(v);
    let expect_corrupt = |d: Vec<u8>, what: &str| match GuidingField::from_bytes(&reseal(d)) {
        Err(PersistError::Corrupt(m)) => assert!(m.contains(what), "{what}: got {m}"),
        other => panic!("{what}: {other:?}"),
    };
    // A huge record count: refused before any allocation.
    let mut d = bytes.clone();
    set(&mut d, count_at, &u64::MAX.to_le_bytes());
    expect_corrupt(d, "record count");
    let mut d = bytes.clone();
    set(&mut d, count_at, &3u64.to_le_bytes());
    expect_corrupt(d, "record count");
    // A record with a NaN position, a non-unit normal, a radius out of range.
    let mut d = bytes.clone();
    set(&mut d, records_at, &f32::NAN.to_le_bytes());
    expect_corrupt(d, "not finite");
    let mut d = bytes.clone();
    set(&mut d, records_at + 12, &0.5f32.to_le_bytes());
    expect_corrupt(d, "unit length");
    let mut d = bytes.clone();
    set(&mut d, records_at + 24, &1e3f32.to_le_bytes());
    expect_corrupt(d, "radius");
    let mut d = bytes.clone();
    set(&mut d, records_at + 24, &f32::NAN.to_le_bytes());
    expect_corrupt(d, "radius");
    // Mixture: component count, weights, precision, an unused lane.
    let mix_at = records_at + 28 + 41;
    let mut d = bytes.clone();
    d[mix_at] = 17;
    expect_corrupt(d, "component count");
    let mut d = bytes.clone();
    d[mix_at] = 0;
    expect_corrupt(d, "component count");
    let mut d = bytes.clone();
    set(&mut d, mix_at + 1, &0.9f32.to_le_bytes());
    expect_corrupt(d, "sum to one");
    let mut d = bytes.clone();
    set(&mut d, mix_at + 1 + 12, &(-1.0f32).to_le_bytes());
    expect_corrupt(d, "component is invalid");
    let mut d = bytes.clone();
    set(&mut d, mix_at + 1 + 24, &7.0f32.to_le_bytes());
    expect_corrupt(d, "normaliser");
    let mut d = bytes.clone();
    set(&mut d, mix_at + 1 + (MAX_COMPONENTS - 1) * 28, &1.0f32.to_le_bytes());
    expect_corrupt(d, "unused mixture lane");
    // A statistic that is not finite.
    let mut d = bytes.clone();
    set(&mut d, mix_at + 1 + MAX_COMPONENTS * 28 + MAX_COMPONENTS * 4, &f32::INFINITY.to_le_bytes());
    expect_corrupt(d, "EM state");
    // An EM sample count beyond any training (it would overflow when training continues).
    let mut d = bytes.clone();
    set(
        &mut d,
        mix_at + 1 + MAX_COMPONENTS * 28 + MAX_COMPONENTS * 4 + 6 * MAX_COMPONENTS * 4 + 4,
        &u64::MAX.to_le_bytes(),
    );
    expect_corrupt(d, "sample count");
    let mut d = bytes.clone();
    set(&mut d, records_at + 28, &u64::MAX.to_le_bytes());
    expect_corrupt(d, "counters");
    // A flag that is not 0 or 1.
    let mut d = bytes.clone();
    d[records_at + 28 + 32] = 2;
    expect_corrupt(d, "flag");
    // An invalid configuration (knn = 0; it follows the 56 bytes of the EM settings).
    let mut d = bytes.clone();
    set(&mut d, ps + 4 * 10 + 1 + 16, &0u32.to_le_bytes());
    match GuidingField::from_bytes(&reseal(d)) {
        Err(e @ PersistError::InvalidConfig(_)) => assert!(e.to_string().contains("knn"), "{e}"),
        other => panic!("{other:?}"),
    }
    // An EM configuration that is not in its clamped form (α = 2).
    let mut d = bytes.clone();
    set(&mut d, ps + 4, &2.0f32.to_le_bytes());
    expect_corrupt(d, "canonical");
}

#[test]
fn errors_display_clearly() {
    let msgs = [
        PersistError::NotAFieldFile.to_string(),
        PersistError::UnsupportedFormat { found: 3, expected: 1 }.to_string(),
        PersistError::Truncated { needed: 10, available: 4 }.to_string(),
        PersistError::Corrupt("payload checksum mismatch".into()).to_string(),
        PersistError::Io(std::io::Error::other("disk on fire")).to_string(),
    ];
    assert!(msgs[0].contains("magic"));
    assert!(msgs[1].contains('3') && msgs[1].contains('1'));
    assert!(msgs[2].contains("10") && msgs[2].contains('4'));
    assert!(msgs[3].contains("checksum"));
    assert!(msgs[4].contains("disk on fire"));
}
