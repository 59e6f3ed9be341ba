//! The stiff and extreme case suite. Every case's behaviour is defined in docs/exactness.md ("Stiff and
//! extreme inputs") and asserted here: the CPU sweep equals the brute-force oracle within 1e-6,
//! the GPU kernel (lavapipe in CI) equals the CPU within its f32 bound, Ẽ is never NaN and never
//! outside [0, 1]; or the input is refused with an error that names it.

mod common;

use common::Rng;
use glam::DVec3;
use vicinity::cpu::oracle::Oracle;
use vicinity::field::Field;
use vicinity::{
    Backend, DirectionSet, Error, Geometry, Occlusion, Params, Radius, Samples, StepHeuristic,
    Volume,
};

/// |Ẽ_gpu − Ẽ_cpu| allowed for N directions. The GPU sums L·c and L_max·c in f32 over at most N
/// terms, each term within 4u of its exact value (L = t·λ, c = N·ω and the product, each rounded
/// once, u = 2⁻²⁴); recursive summation of k positive terms adds (k − 1)u relative, so each sum
/// is within (N + 3)u relative and their ratio Ẽ ≤ 1 within (2N + 7)u. The CPU sums in f64 and
/// rounds Ẽ once to f32 (u/2 more).
fn f32_bound(directions: usize) -> f64 {
    (2.0 * directions as f64 + 7.5) * f64::powi(2.0, -24)
}

#[cfg(feature = "gpu")]
fn gpu() -> Option<&'static vicinity::gpu::Gpu> {
    static GPU: std::sync::OnceLock<Option<vicinity::gpu::Gpu>> = std::sync::OnceLock::new();
    GPU.get_or_init(common::gpu).as_ref()
}

/// The GPU's Ẽ, or None where no adapter (outside CI) or where lavapipe refuses a line too long
/// for its loop limit (the documented clear error).
#[cfg(feature = "gpu")]
fn gpu_values(volume: &Volume, dirs: &DirectionSet, params: &Params) -> Option<Vec<f32>> {
    let gpu = gpu()?;
    let field = Field::new(volume).unwrap();
    let resolved = params.resolve(volume.spacing()).unwrap();
    let options = vicinity::gpu::GpuOptions::default();
    match vicinity::gpu::compute_values(gpu, &field, dirs, &resolved, options) {
        Ok((values, _)) => Some(values),
        Err(e) if e.to_string().contains("loop iterations") => None,
        Err(e) => panic!("GPU failed: {e}"),
    }
}

#[cfg(not(feature = "gpu"))]
fn gpu_values(_: &Volume, _: &DirectionSet, _: &Params) -> Option<Vec<f32>> {
    None
}

fn check(name: &str, volume: &Volume, params: &Params) {
    check_with(
        name,
        volume,
        &DirectionSet::icosphere(162).unwrap(),
        params,
        true,
    )
}

/// Oracle = CPU sweep everywhere, and GPU = CPU when `on_gpu`.
fn check_with(name: &str, volume: &Volume, dirs: &DirectionSet, params: &Params, on_gpu: bool) {
    let dirs = dirs.clone();
    let cpu = Params {
        backend: Backend::Cpu,
        ..params.clone()
    };
    let (light, _) =
        vicinity::compute_with_directions(volume, &dirs, &cpu, &mut |_, _| {}).unwrap();
    let field = Field::new(volume).unwrap();
    let oracle = Oracle::new(volume, &field, &dirs, &cpu)
        .unwrap()
        .light_volume();
    for (i, (&got, &want)) in light.values.iter().zip(&oracle).enumerate() {
        assert!((0.0..=1.0).contains(&got), "{name}: voxel {i} = {got}");
        assert!(
            (got as f64 - want).abs() <= 1e-6,
            "{name}: voxel {:?}: sweep {got}, oracle {want}",
            volume.coords(i)
        );
    }
    if let Some(gpu) = on_gpu.then(|| gpu_values(volume, &dirs, &cpu)).flatten() {
        let bound = f32_bound(dirs.len());
        for (i, (&g, &c)) in gpu.iter().zip(&light.values).enumerate() {
            assert!((0.0..=1.0).contains(&g), "{name}: GPU voxel {i} = {g}");
            assert!(
                (g as f64 - c as f64).abs() <= bound,
                "{name}: voxel {:?}: GPU {g}, CPU {c}",
                volume.coords(i)
            );
        }
    }
}

fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut rng = Rng(seed);
    (0..n).map(|_| rng.int(0, 4) as f32).collect()
}

#[test]
fn degenerate_and_elongated_shapes() {
    for dims in [
        [1, 1, 1],
        [2, 2, 2],
        [1, 1, 40],
        [40, 1, 1],
        [1, 40, 1],
        [4096, 2, 2],
        [3, 1, 200],
    ] {
        let n = dims.iter().product();
        let v = Volume::from_samples(dims, Samples::F32(noise(n, n as u64))).unwrap();
        for r in [0.5, 3.0, 1e4] {
            // Swept across, 4096×2×2 has ~1.7·10⁷ (mostly empty) line keys per sweep: 11 s a
            // run on lavapipe, so the GPU runs it at one radius.
            let on_gpu = dims[0] < 4096 || r == 3.0;
            check_with(
                &format!("{dims:?} r={r}"),
                &v,
                &DirectionSet::icosphere(162).unwrap(),
                &Params {
                    radius: Radius::Voxels(r),
                    ..Params::default()
                },
                on_gpu,
            );
        }
    }
}

#[test]
fn spacing_from_1e_minus_3_to_1e3_and_strongly_anisotropic() {
    let dims = [12, 10, 9];
    for spacing in [[1e-3; 3], [1e3; 3], [0.3, 0.3, 5.0], [1e-3, 1.0, 1e3]] {
        let v = Volume::new(
            dims,
            Samples::F32(noise(1080, 7)),
            Geometry {
                spacing,
                ..Geometry::default()
            },
        )
        .unwrap();
        for h in [None, Some(StepHeuristic::default())] {
            check(
                &format!("spacing {spacing:?}"),
                &v,
                &Params {
                    radius: Radius::Voxels(20.0),
                    step_heuristic: h,
                    ..Params::default()
                },
            );
        }
    }
}

#[test]
fn values_at_the_limits_of_their_types() {
    let dims = [7, 6, 5];
    let n = 210;
    let pick = |k: usize, lo: f64, hi: f64| if (k * 7919).is_multiple_of(3) { lo } else { hi };
    let cases: Vec<(&str, Samples)> = vec![
        (
            "u16 65535",
            Samples::U16((0..n).map(|k| pick(k, 0.0, 65535.0) as u16).collect()),
        ),
        (
            "i16 -32768",
            Samples::I16((0..n).map(|k| pick(k, -32768.0, 32767.0) as i16).collect()),
        ),
        (
            "f32 1e-30",
            Samples::F32((0..n).map(|k| pick(k, 0.0, 1e-30) as f32).collect()),
        ),
        (
            "f32 1e30",
            Samples::F32((0..n).map(|k| pick(k, -1e30, 1e30) as f32).collect()),
        ),
        (
            "f32 subnormal",
            Samples::F32(
                (0..n)
                    .map(|k| if k % 3 == 0 { 1e-45 } else { 0.0 })
                    .collect(),
            ),
        ),
        (
            "f64 max",
            Samples::F64((0..n).map(|k| pick(k, -f64::MAX, f64::MAX)).collect()),
        ),
        (
            "u32 distinct",
            Samples::U32(
                (0..n as u32)
                    .map(|k| k.wrapping_mul(2_654_435_761))
                    .collect(),
            ),
        ),
    ];
    for (name, samples) in cases {
        let v = Volume::from_samples(dims, samples).unwrap();
        for n in Field::new(&v).unwrap().normals {
            assert!(n.iter().all(|c| c.is_finite()), "{name}: normal {n:?}");
        }
        check(
            name,
            &v,
            &Params {
                radius: Radius::Voxels(10.0),
                ..Params::default()
            },
        );
    }
}

#[test]
fn plateaus_checkerboards_and_constant_volumes() {
    let dims = [9, 8, 7];
    let board: Vec<u8> = (0..504)
        .map(|i| (((i % 9) + (i / 9 % 8) + (i / 72)) % 2) as u8)
        .collect();
    let constant = vec![5u8; 504];
    for (name, v) in [("checkerboard", board), ("constant", constant)] {
        let vol = Volume::from_samples(dims, Samples::U8(v)).unwrap();
        for occlusion in [vicinity::Occlusion::Partial, vicinity::Occlusion::Binary] {
            check(
                name,
                &vol,
                &Params {
                    radius: Radius::Voxels(6.0),
                    occlusion,
                    ..Params::default()
                },
            );
        }
    }
}

/// Monotone ramps give the deepest stacks: along a line every voxel is denser than the last, so
/// nothing is ever popped in one sense and everything in the other. Along each axis, a face and a
/// body diagonal, rising and falling, with a radius past the volume (every entry stays live).
#[test]
fn monotone_ramps_along_axes_and_diagonals() {
    let dims = [11, 10, 9];
    for slope in [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        [1.0, 1.0, 0.0],
        [1.0, -1.0, 1.0],
        [-1.0, -1.0, -1.0],
    ] {
        let mut v = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    v.push(
                        (slope[0] * i as f64 + slope[1] * j as f64 + slope[2] * k as f64) as f32,
                    );
                }
            }
        }
        let volume = Volume::from_samples(dims, Samples::F32(v)).unwrap();
        for occlusion in [Occlusion::Partial, Occlusion::Binary] {
            check(
                &format!("ramp {slope:?} {occlusion:?}"),
                &volume,
                &Params {
                    radius: Radius::Voxels(40.0),
                    occlusion,
                    ..Params::default()
                },
            );
        }
    }
}

/// Equal-value plateaus: wide terraces of three levels, where every voxel ties with its
/// neighbours and ties block (ρ(v) ≥ ρ(u)).
#[test]
fn equal_value_plateaus() {
    let dims = [16, 12, 10];
    let v: Vec<u8> = (0..16 * 12 * 10)
        .map(|n| ((n % 16) / 6 + (n / 192) / 4) as u8)
        .collect();
    let volume = Volume::from_samples(dims, Samples::U8(v)).unwrap();
    for heuristic in [None, Some(StepHeuristic::default())] {
        check(
            "plateaus",
            &volume,
            &Params {
                radius: Radius::Voxels(8.0),
                step_heuristic: heuristic,
                ..Params::default()
            },
        );
    }
}

/// r = 0, negative and non-finite radii are refused by name (r = 0 would leave every voxel
/// unlit by definition); r below one voxel and far beyond the volume are computed (above).
#[test]
fn degenerate_radii_are_refused() {
    let volume = Volume::from_samples([3, 3, 3], Samples::U8(vec![1; 27])).unwrap();
    for r in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let params = Params {
            radius: Radius::Voxels(r),
            ..Params::default()
        };
        let e = vicinity::compute(&volume, &params).unwrap_err();
        assert!(
            matches!(e, Error::InvalidParameter(_)) && e.to_string().contains("radius"),
            "r = {r}: {e}"
        );
    }
}

/// NaN and ±∞ are refused with the first such voxel named; nothing is computed.
#[test]
fn non_finite_values_are_refused_with_the_voxel_named() {
    for (bad, at) in [
        (f32::NAN, [2, 1, 0]),
        (f32::INFINITY, [0, 0, 3]),
        (f32::NEG_INFINITY, [4, 2, 1]),
    ] {
        let dims = [5, 3, 4];
        let mut v = vec![1.0f32; 60];
        v[at[0] + 5 * (at[1] + 3 * at[2])] = bad;
        let volume = Volume::from_samples(dims, Samples::F32(v)).unwrap();
        for backend in [Backend::Cpu, Backend::Auto] {
            let params = Params {
                backend,
                ..Params::default()
            };
            match vicinity::compute(&volume, &params).unwrap_err() {
                Error::NonFinite { voxel, value, .. } => {
                    assert_eq!(voxel, at, "{bad}");
                    assert!(value.is_nan() == bad.is_nan());
                }
                e => panic!("{bad}: {e}"),
            }
        }
    }
}

/// 10242 directions: the GPU's f32 sums stay within the bound of [`f32_bound`] of the CPU's f64
/// sums (which equal the oracle), on noisy data with many ties. Naive f32 summation suffices: the
/// measured difference is printed and is far inside the bound, so no compensated sum is used.
#[test]
fn ten_thousand_directions_keep_f32_sums_within_their_bound() {
    let dims = [9, 8, 7];
    let volume = Volume::from_samples(dims, Samples::F32(noise(504, 11))).unwrap();
    let dirs = DirectionSet::icosphere(10242).unwrap();
    let params = Params {
        radius: Radius::Voxels(12.0),
        backend: Backend::Cpu,
        ..Params::default()
    };
    let (cpu, _) =
        vicinity::compute_with_directions(&volume, &dirs, &params, &mut |_, _| {}).unwrap();
    // The CPU against the oracle in f64 at a sample of voxels (the oracle is O(n·s·r)).
    let field = Field::new(&volume).unwrap();
    let oracle = Oracle::new(&volume, &field, &dirs, &params).unwrap();
    for i in (0..volume.len()).step_by(17) {
        let want = oracle.vicinity(volume.coords(i));
        assert!((cpu.values[i] as f64 - want).abs() <= 1e-6, "voxel {i}");
    }
    let Some(gpu) = gpu_values(&volume, &dirs, &params) else {
        return;
    };
    let worst = gpu
        .iter()
        .zip(&cpu.values)
        .map(|(g, c)| (*g as f64 - *c as f64).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "10242 directions: max |GPU − CPU| = {worst:.3e}, bound {:.3e}",
        f32_bound(10242)
    );
    assert!(worst <= f32_bound(10242), "{worst}");
}

/// Directions exactly along the axes and the diagonals, and slopes of exactly 1/2 whose line
/// offsets t·m land on .5 (SPEC: round half away from zero), plus the dominant-axis ties of
/// |δ_x| = |δ_y| (the lower axis wins): the same lines on every backend and in the oracle.
#[test]
fn directions_along_axes_diagonals_and_rounding_ties() {
    let pairs = [
        DVec3::X,
        DVec3::Y,
        DVec3::Z,
        DVec3::new(1.0, 1.0, 0.0).normalize(),
        DVec3::new(1.0, -1.0, 0.0).normalize(),
        DVec3::new(1.0, 1.0, 1.0).normalize(),
        DVec3::new(1.0, -1.0, -1.0).normalize(),
        DVec3::new(2.0, 1.0, 0.0).normalize(),
        DVec3::new(0.0, 2.0, -1.0).normalize(),
        DVec3::new(2.0, 1.0, 1.0).normalize(),
    ];
    let dirs = DirectionSet::from_pairs(&pairs).unwrap();
    let dims = [9, 8, 7];
    for (name, spacing) in [("isotropic", [1.0; 3]), ("0.3×0.3×5", [0.3, 0.3, 5.0])] {
        let volume = Volume::new(
            dims,
            Samples::F32(noise(504, 5)),
            Geometry {
                spacing,
                ..Geometry::default()
            },
        )
        .unwrap();
        check_with(
            name,
            &volume,
            &dirs,
            &Params {
                radius: Radius::Voxels(6.0),
                ..Params::default()
            },
            true,
        );
    }
}
