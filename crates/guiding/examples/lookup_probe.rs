use guiding::{FrozenField, FrozenMixture, GuidingField};
use std::time::Instant;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let bytes = std::fs::read(&args[1]).unwrap();
    let field = GuidingField::from_bytes(&bytes[20..]).unwrap();
    let q = std::fs::read(&args[2]).unwrap();
    let qs: Vec<([f32; 3], [f32; 3])> = q
        .chunks_exact(24)
        .map(|c| {
            let f = |i: usize| f32::from_le_bytes(c[i * 4..i * 4 + 4].try_into().unwrap());
            ([f(0), f(1), f(2)], [f(3), f(4), f(5)])
        })
        .collect();
    let frozen: FrozenField<4> = field.freeze(FrozenMixture::Reduced);
    println!("records {} memory {} queries {}", frozen.len(), frozen.memory_bytes(), qs.len());
    for rep in 0..5 {
        let t = Instant::now();
        let mut hits = 0u64;
        let mut acc = 0f32;
        for (p, n) in &qs {
            if let Some(r) = frozen.lookup(*p, *n) {
                hits += 1;
                acc += r.mixture.pdf([0.1, 0.2]);
            }
        }
        let ns = t.elapsed().as_nanos() as f64 / qs.len() as f64;
        println!("rep {rep}: {ns:.1} ns/lookup (+pdf), hits {hits} {acc}");
    }
    for rep in 0..3 {
        let t = Instant::now();
        let mut hits = 0u64;
        for (p, n) in &qs {
            if field.lookup(*p, *n).is_some() {
                hits += 1;
            }
        }
        println!(
            "training-field lookup rep {rep}: {:.1} ns, hits {hits}",
            t.elapsed().as_nanos() as f64 / qs.len() as f64
        );
    }
    // Shuffled order (random access), as a bound.
    let mut idx: Vec<usize> = (0..qs.len()).collect();
    let mut s = 12345u64;
    for i in (1..idx.len()).rev() {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let j = (s >> 33) as usize % (i + 1);
        idx.swap(i, j);
    }
    let t = Instant::now();
    let mut hits = 0u64;
    for &i in &idx {
        if frozen.lookup(qs[i].0, qs[i].1).is_some() {
            hits += 1;
        }
    }
    println!("shuffled: {:.1} ns/lookup, hits {hits}", t.elapsed().as_nanos() as f64 / qs.len() as f64);
}
