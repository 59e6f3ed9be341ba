//! Helpers shared by the integration tests: a seeded generator and random volumes.
#![allow(dead_code)]

#[cfg(feature = "cli")]
pub mod process;

use glam::DVec3;
use vicinity::{Geometry, Samples, Volume};

/// Creates `path` as a sparse file of `len` zero bytes (a GiB of them uses no disk).
pub fn zeros_file(path: &std::path::Path, len: u64) {
    std::fs::File::create(path).unwrap().set_len(len).unwrap();
}

/// Gzip-compresses bytes (for building test files).
pub fn gz(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// SplitMix64: small, seedable, and the same on every machine.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    /// Uniform in lo..=hi.
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next_u64() % (hi - lo + 1) as u64) as usize
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
    pub fn direction(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let l = v.length();
            if l > 0.1 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

/// A random volume: random sizes with at most `max_voxels`, random anisotropic spacing, and
/// values that are either u8-quantised blobs (many ties) or floats.
pub fn random_volume(rng: &mut Rng, max_edge: usize, max_voxels: usize) -> Volume {
    let dims = loop {
        let d = [
            rng.int(1, max_edge),
            rng.int(1, max_edge),
            rng.int(1, max_edge),
        ];
        if d.iter().product::<usize>() <= max_voxels {
            break d;
        }
    };
    let spacing = if rng.chance(0.3) {
        [1.0; 3]
    } else {
        [
            rng.range(0.3, 3.0),
            rng.range(0.3, 3.0),
            rng.range(0.3, 3.0),
        ]
    };
    let n: usize = dims.iter().product();
    // A smooth field (a few random blobs) plus noise, so normals vary like real data.
    let blobs: Vec<(DVec3, f64, f64)> = (0..rng.int(1, 4))
        .map(|_| {
            let c = DVec3::new(
                rng.range(0.0, dims[0] as f64),
                rng.range(0.0, dims[1] as f64),
                rng.range(0.0, dims[2] as f64),
            );
            (c, rng.range(2.0, 12.0), rng.range(-1.0, 2.0))
        })
        .collect();
    let noise = rng.range(0.0, 0.6);
    let mut field = Vec::with_capacity(n);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let p = DVec3::new(i as f64, j as f64, k as f64);
                let mut v = 0.0;
                for (c, r, a) in &blobs {
                    v += a * (-(p - *c).length_squared() / (r * r)).exp();
                }
                field.push(v + noise * rng.range(-1.0, 1.0));
            }
        }
    }
    let samples = match rng.int(0, 2) {
        0 => {
            // u8 with few levels: plateaus and ties everywhere.
            let levels = rng.int(2, 12) as f64;
            Samples::U8(
                field
                    .iter()
                    .map(|v| ((v + 1.5) / 4.0 * levels).clamp(0.0, 255.0) as u8)
                    .collect(),
            )
        }
        1 => Samples::F32(field.iter().map(|&v| v as f32).collect()),
        _ => Samples::I16(field.iter().map(|v| (v * 300.0) as i16).collect()),
    };
    let geometry = Geometry {
        spacing,
        ..Geometry::default()
    };
    Volume::new(dims, samples, geometry).unwrap()
}

/// One sample array of every type, with values spread over each type's range.
pub fn all_types(n: usize) -> Vec<Samples> {
    let i = |k: usize| k as i64 * 7919 % 1000 - 500;
    vec![
        Samples::U8((0..n).map(|k| (k * 37 % 256) as u8).collect()),
        Samples::I8((0..n).map(|k| (i(k) % 128) as i8).collect()),
        Samples::U16((0..n).map(|k| (k * 7919 % 65536) as u16).collect()),
        Samples::I16((0..n).map(|k| (i(k) * 60) as i16).collect()),
        Samples::U32(
            (0..n)
                .map(|k| (k as u32).wrapping_mul(2_654_435_761))
                .collect(),
        ),
        Samples::I32((0..n).map(|k| (i(k) * 4_000_000) as i32).collect()),
        Samples::F32((0..n).map(|k| (i(k) as f32) * 0.37e-3).collect()),
        Samples::F64((0..n).map(|k| (i(k) as f64) * 1.1e100).collect()),
    ]
}

/// The test GPU (any adapter, lavapipe counts). With CI=true a missing adapter is a failure;
/// elsewhere the GPU part of a test is skipped with a message.
#[cfg(feature = "gpu")]
pub fn gpu() -> Option<vicinity::gpu::Gpu> {
    match vicinity::gpu::Gpu::new(false) {
        Ok(g) => Some(g),
        Err(e) if std::env::var("CI").as_deref() == Ok("true") => {
            panic!("CI=true but no GPU adapter: {e}")
        }
        Err(e) => {
            eprintln!("SKIPPED: {e}");
            None
        }
    }
}

/// A volume from `../shared/data`, or None (with a message) where that folder lacks it.
#[allow(dead_code)] // not every test file reads shared data
pub fn shared_volume(name: &str) -> Option<Volume> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .join(name);
    if !path.exists() {
        eprintln!("skipping: {} is absent", path.display());
        return None;
    }
    Some(vicinity::io::read(&path).unwrap())
}
