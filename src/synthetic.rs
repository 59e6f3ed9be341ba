//! Deterministic synthetic volumes for benchmarks and tests.

use crate::volume::{Samples, Volume};

/// A CT-like head phantom of n³ voxels (u16): air, a soft-tissue ellipsoid, a bone shell with
/// holes (orbits), a denser inner structure, and a little deterministic noise, so lines see the
/// plateaus, ramps and ties of real scans. An edge below 2 is taken as 2 (the phantom needs a
/// centre and a boundary; 0 panicked and 1 divided by zero).
pub fn phantom(n: usize) -> Volume {
    let n = n.max(2);
    let c = (n as f64 - 1.0) / 2.0;
    let mut v = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = [i, j, k].map(|x| (x as f64 - c) / c);
                let r = (p[0] * p[0] / 0.8 + p[1] * p[1] + p[2] * p[2] / 0.9).sqrt();
                let orbit = ((p[0] - 0.35).powi(2) + (p[1] - 0.75).powi(2) + (p[2] - 0.2).powi(2))
                    .sqrt()
                    < 0.18
                    || ((p[0] + 0.35).powi(2) + (p[1] - 0.75).powi(2) + (p[2] - 0.2).powi(2))
                        .sqrt()
                        < 0.18;
                let mut rho = if r > 0.95 {
                    0.0
                } else if r > 0.85 {
                    500.0 // skin and soft tissue
                } else if r > 0.75 && !orbit {
                    1150.0 + 200.0 * (p[2] * 7.0).sin() // bone, varying
                } else {
                    520.0 + 60.0 * (p[0] * 11.0).sin() * (p[1] * 9.0).cos() // brain
                };
                if (p[0] * p[0] + (p[1] + 0.2).powi(2) + p[2] * p[2]).sqrt() < 0.12 {
                    rho = 900.0;
                }
                let noise = (hash(i, j, k) % 17) as f64;
                v.push((rho + noise) as u16);
            }
        }
    }
    Volume::from_samples([n, n, n], Samples::U16(v)).expect("phantom sizes are valid")
}

fn hash(i: usize, j: usize, k: usize) -> u64 {
    let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^ (h >> 32)
}

/// A u8 volume, 1 where `inside(i, j, k)` holds (voxel indices as f64) and 0 elsewhere.
pub fn solid(dims: [usize; 3], inside: impl Fn(glam::DVec3) -> bool) -> Volume {
    let v = positions(dims).map(|p| inside(p) as u8).collect();
    Volume::from_samples(dims, Samples::U8(v)).expect("synthetic sizes are valid")
}

/// An f32 volume sampling `f(i, j, k)` (voxel indices as f64).
pub fn field(dims: [usize; 3], f: impl Fn(glam::DVec3) -> f64) -> Volume {
    let v = positions(dims).map(|p| f(p) as f32).collect();
    Volume::from_samples(dims, Samples::F32(v)).expect("synthetic sizes are valid")
}

/// Voxel indices (i, j, k) as f64, x fastest.
fn positions(dims: [usize; 3]) -> impl Iterator<Item = glam::DVec3> {
    (0..dims[2]).flat_map(move |k| {
        (0..dims[1]).flat_map(move |j| {
            (0..dims[0]).map(move |i| glam::DVec3::new(i as f64, j as f64, k as f64))
        })
    })
}
