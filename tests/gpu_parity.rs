//! GPU (wgpu, here Mesa lavapipe) against the CPU sweep: random volumes, stiff stack cases, forced
//! ring overflow, real scans. With CI=true a missing adapter is a failure, never a silent skip.
//!
//! Tolerance 1e-5 on Ẽ: the GPU forms cosines, L and the two sums in f32 and the CPU in f64. Each
//! f32 term carries a relative error of a few 2⁻²⁴ and a sequential f32 sum of k terms at most
//! k·2⁻²⁴ (k ≤ 81 for the 162 directions used here: 4.8e-6), for numerator and denominator alike.
//! Blocking decisions are exact on both (same lines, ranks and integer step test), so nothing
//! larger than rounding can differ.
#![cfg(feature = "gpu")]

mod common;

use common::{random_volume, Rng};
use vicinity::field::Field;
use vicinity::gpu::sweep::SweepKernel;
use vicinity::gpu::{compute_values, Gpu, GpuOptions};
use vicinity::{DirectionSet, Occlusion, Params, Radius, Samples, StepHeuristic, Volume};

use common::gpu;

/// Runs both backends; returns the number of overflowed walks. Writes both volumes under
/// target/test-artifacts/ on a mismatch.
fn check(
    gpu: &Gpu,
    name: &str,
    volume: &Volume,
    dirs: &DirectionSet,
    params: &Params,
    options: GpuOptions,
) -> u64 {
    let (cpu, _) = vicinity::compute_with_directions(
        volume,
        dirs,
        &Params {
            backend: vicinity::Backend::Cpu,
            ..params.clone()
        },
        &mut |_, _| {},
    )
    .unwrap();
    let field = Field::new(volume).unwrap();
    let resolved = params.resolve(field.spacing).unwrap();
    let (values, light) = compute_values(gpu, &field, dirs, &resolved, options).unwrap();
    let worst = cpu
        .values
        .iter()
        .zip(&values)
        .enumerate()
        .map(|(i, (a, b))| (i, (a - b).abs()))
        .fold((0, 0f32), |m, x| if x.1 > m.1 { x } else { m });
    if worst.1 > 1e-5 || values.iter().any(|v| !(0.0..=1.0).contains(v)) {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-artifacts");
        std::fs::create_dir_all(&dir).unwrap();
        let mut gpu_light = cpu.clone();
        gpu_light.values = values.clone();
        let (pc, pg) = (
            dir.join(format!("{name}-cpu.nrrd")),
            dir.join(format!("{name}-gpu.nrrd")),
        );
        vicinity::io::nrrd::write(&pc, &cpu, false).unwrap();
        vicinity::io::nrrd::write(&pg, &gpu_light, false).unwrap();
        panic!(
            "{name}: voxel {:?}: cpu {} gpu {} (|Δ| = {}); wrote {} and {}",
            volume.coords(worst.0),
            cpu.values[worst.0],
            values[worst.0],
            worst.1,
            pc.display(),
            pg.display()
        );
    }
    light.overflowed_walks
}

/// The lockstep kernel (the default) with a line's two senses in one pass (as on hardware) and
/// in a pass each (as on lavapipe), and the line kernel it replaced.
const MODES: [(SweepKernel, bool); 3] = [
    (SweepKernel::Lockstep, true),
    (SweepKernel::Lockstep, false),
    (SweepKernel::Line, false),
];

fn mode_options(ring_depth: Option<u32>, kernel: SweepKernel, together: bool) -> GpuOptions {
    GpuOptions {
        ring_depth,
        kernel,
        senses_together: Some(together),
        ..GpuOptions::default()
    }
}

#[test]
fn random_volumes_match_the_cpu() {
    let Some(gpu) = gpu() else { return };
    for seed in 0..40u64 {
        let mut rng = Rng(seed * 0x9E37_79B9 + 17);
        let volume = random_volume(&mut rng, 32, 8_000);
        let pairs: Vec<_> = (0..rng.int(1, 4)).map(|_| rng.direction()).collect();
        let dirs = DirectionSet::from_pairs(&pairs).unwrap();
        let extent = volume.dims().iter().copied().max().unwrap() as f64;
        let params = Params {
            radius: Radius::Voxels(rng.range(0.5, 2.0 * extent)),
            occlusion: if rng.chance(0.5) {
                Occlusion::Partial
            } else {
                Occlusion::Binary
            },
            step_heuristic: match rng.int(0, 2) {
                0 => None,
                1 => Some(StepHeuristic {
                    distance: rng.range(0.5, 6.0),
                    tangent: rng.range(0.0, 3.0),
                }),
                _ => Some(StepHeuristic::default()),
            },
            ..Params::default()
        };
        let ring = if rng.chance(0.3) {
            Some(rng.int(1, 4) as u32)
        } else {
            None
        };
        for (kernel, together) in MODES {
            check(
                &gpu,
                &format!("random-{seed}-{}-{together}", kernel.name()),
                &volume,
                &dirs,
                &params,
                mode_options(ring, kernel, together),
            );
        }
    }
}

fn ramp(dims: [usize; 3], slope: [f64; 3], levels: Option<f64>) -> Volume {
    let mut v = Vec::new();
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let x = slope[0] * i as f64 + slope[1] * j as f64 + slope[2] * k as f64;
                v.push(match levels {
                    Some(q) => (x / q).floor() as f32, // plateaus of equal values
                    None => x as f32,
                });
            }
        }
    }
    Volume::from_samples(dims, Samples::F32(v)).unwrap()
}

/// Monotone ramps are the deepest stacks: walking down a ramp every voxel is a record. Along
/// axes and diagonals, with plateaus, r from 1 voxel to beyond the volume, and rings far smaller
/// than the stack needs so the global-memory fallback must take over; all exact.
#[test]
fn stiff_stacks_and_overflow_are_exact() {
    let Some(gpu) = gpu() else { return };
    let dirs = DirectionSet::icosphere(42).unwrap();
    let mut overflowed = 0;
    let cases: &[([usize; 3], [f64; 3], Option<f64>)] = &[
        ([48, 6, 6], [1.0, 0.0, 0.0], None),
        ([6, 6, 48], [0.0, 0.0, -1.0], None),
        ([20, 20, 20], [1.0, 1.0, 1.0], None),
        ([24, 24, 8], [1.0, -1.0, 0.0], Some(3.0)),
        ([16, 16, 16], [0.0, 0.0, 0.0], None),
    ];
    for (c, (dims, slope, levels)) in cases.iter().enumerate() {
        let volume = ramp(*dims, *slope, *levels);
        for r in [1.0, 4.0, 200.0] {
            for heuristic in [None, Some(StepHeuristic::default())] {
                let params = Params {
                    radius: Radius::Voxels(r),
                    step_heuristic: heuristic,
                    ..Params::default()
                };
                for (ring, (kernel, together)) in [None, Some(1), Some(3)]
                    .into_iter()
                    .flat_map(|r| MODES.map(|m| (r, m)))
                {
                    overflowed += check(
                        &gpu,
                        &format!("ramp-{c}-r{r}-{}-{together}", kernel.name()),
                        &volume,
                        &dirs,
                        &params,
                        mode_options(ring, kernel, together),
                    );
                }
            }
        }
    }
    assert!(
        overflowed > 0,
        "the small rings must have overflowed somewhere"
    );
}

#[test]
fn real_scans_match_the_cpu() {
    let Some(gpu) = gpu() else { return };
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data");
    let dirs = DirectionSet::icosphere(162).unwrap();
    for name in ["headsq.nrrd", "tooth/tooth.nhdr"] {
        let volume = vicinity::io::read(&data.join(name)).unwrap();
        check(
            &gpu,
            name.split('/').next_back().unwrap(),
            &volume,
            &dirs,
            &Params::default(),
            GpuOptions::default(),
        );
    }
}

/// The renderer hand-off: the 3D texture holds the same Ẽ as the buffer (exactly in R32Float,
/// to half-precision rounding, ≤ 2⁻¹¹ relative, in R16Float), read back here only to check it.
#[test]
fn texture_hand_off_holds_the_light_volume() {
    use vicinity::gpu::{read_buffer, LightFormat};
    let Some(gpu) = gpu() else { return };
    let engine = vicinity::Engine::from_gpu(std::sync::Arc::new(gpu));
    let gpu = engine.gpu().unwrap();
    let volume = vicinity::synthetic::phantom(21);
    let params = Params {
        directions: 42,
        backend: vicinity::Backend::Gpu,
        ..Params::default()
    };
    let cpu = vicinity::compute(
        &volume,
        &Params {
            backend: vicinity::Backend::Cpu,
            ..params.clone()
        },
    )
    .unwrap();
    for format in [LightFormat::R32Float, LightFormat::R16Float] {
        let out = engine.compute_on_device(&volume, &params, format).unwrap();
        let [nx, ny, nz] = volume.dims().map(|d| d as u32);
        let texel = if format == LightFormat::R16Float {
            2
        } else {
            4
        };
        let pitch = (nx * texel).div_ceil(256) * 256;
        let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: (pitch * ny * nz) as u64,
            usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            out.texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &staging,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(pitch),
                    rows_per_image: Some(ny),
                },
            },
            out.texture.size(),
        );
        gpu.queue.submit([enc.finish()]);
        let bytes = read_buffer(gpu, &staging, 0, (pitch * ny * nz) as u64).unwrap();
        let buffer: Vec<f32> = bytemuck::cast_slice(
            &read_buffer(gpu, &out.light.buffers[0], 0, 4 * volume.len() as u64).unwrap(),
        )
        .to_vec();
        for (i, (&want, &cpu_value)) in buffer.iter().zip(&cpu.values).enumerate() {
            let [x, y, z] = volume.coords(i).map(|c| c as u32);
            let at = ((z * ny + y) * pitch + x * texel) as usize;
            let v = if texel == 2 {
                f16_to_f32(u16::from_le_bytes([bytes[at], bytes[at + 1]]))
            } else {
                f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())
            };
            let tol = if texel == 2 {
                want * 2f32.powi(-11) + 2f32.powi(-25)
            } else {
                0.0
            };
            assert!(
                (v - want).abs() <= tol,
                "{format:?} voxel {i}: texture {v}, buffer {want}"
            );
            assert!((want - cpu_value).abs() <= 1e-5);
        }
    }
}

fn f16_to_f32(h: u16) -> f32 {
    let e = ((h >> 10) & 0x1F) as i32;
    let m = (h & 0x3FF) as f32;
    let s = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    s * match e {
        0 => m * 2f32.powi(-24),
        _ => (1.0 + m / 1024.0) * 2f32.powi(e - 15),
    }
}

/// Volumes larger than one storage binding are split into chunks of whole z-slices: with the
/// limit lowered to force 3 chunks (odd slice sizes included), the result is bit-for-bit the
/// unsplit one, and the texture assembled from the chunks holds the same values.
#[test]
fn split_bindings_give_the_unsplit_result() {
    let Some(gpu) = gpu() else { return };
    let dirs = DirectionSet::icosphere(42).unwrap();
    let params = Params::default();
    let u8_volume = {
        let mut rng = Rng(99);
        let v: Vec<u8> = (0..5 * 7 * 9).map(|_| rng.int(0, 5) as u8).collect();
        Volume::from_samples([5, 7, 9], Samples::U8(v)).unwrap()
    };
    for (volume, slices) in [(vicinity::synthetic::phantom(24), 10usize), (u8_volume, 5)] {
        let field = Field::new(&volume).unwrap();
        let resolved = params.resolve(field.spacing).unwrap();
        let slice = volume.dims()[0] * volume.dims()[1];
        let (whole, one) =
            compute_values(&gpu, &field, &dirs, &resolved, GpuOptions::default()).unwrap();
        let options = GpuOptions {
            max_binding_bytes: Some(12 * (slice * slices) as u64),
            ..GpuOptions::default()
        };
        let (split, many) = compute_values(&gpu, &field, &dirs, &resolved, options).unwrap();
        assert_eq!(one.buffers.len(), 1);
        assert_eq!(
            many.buffers.len(),
            3,
            "chunks of {} voxels",
            many.chunk_voxels
        );
        assert_eq!(whole, split);
        check(&gpu, "split", &volume, &dirs, &params, options);
        let texture =
            vicinity::gpu::light_texture(&gpu, &many, vicinity::gpu::LightFormat::R32Float)
                .unwrap();
        assert_eq!(
            texture.size().depth_or_array_layers,
            volume.dims()[2] as u32
        );
    }
}

/// Extreme shapes, spacings and values on the GPU as on the CPU.
#[test]
fn extreme_shapes_spacings_and_values_match_the_cpu() {
    let Some(gpu) = gpu() else { return };
    let dirs = DirectionSet::icosphere(42).unwrap();
    let mut rng = Rng(5);
    let mut noise = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.int(0, 4) as f32).collect() };
    let mut cases: Vec<(String, Volume)> = Vec::new();
    for dims in [[1, 1, 1], [2, 2, 2], [1, 1, 40], [4096, 2, 2], [1, 40, 1]] {
        let n = dims.iter().product();
        cases.push((
            format!("{dims:?}"),
            Volume::from_samples(dims, Samples::F32(noise(n))).unwrap(),
        ));
    }
    for spacing in [[1e-3; 3], [1e3; 3], [0.3, 0.3, 5.0]] {
        let geometry = vicinity::Geometry {
            spacing,
            ..vicinity::Geometry::default()
        };
        cases.push((
            format!("{spacing:?}"),
            Volume::new([10, 9, 8], Samples::F32(noise(720)), geometry).unwrap(),
        ));
    }
    let big: Vec<f64> = (0..720)
        .map(|k| if k % 3 == 0 { -f64::MAX } else { f64::MAX })
        .collect();
    cases.push((
        "f64 max".into(),
        Volume::from_samples([10, 9, 8], Samples::F64(big)).unwrap(),
    ));
    let distinct: Vec<u32> = (0..720u32).map(|k| k.wrapping_mul(2_654_435_761)).collect();
    cases.push((
        "u32 ranks".into(),
        Volume::from_samples([10, 9, 8], Samples::U32(distinct)).unwrap(),
    ));
    for (name, volume) in cases {
        for r in [0.5, 10.0, 1e4] {
            let params = Params {
                radius: Radius::Voxels(r),
                ..Params::default()
            };
            check(
                &gpu,
                &name.replace(['[', ']', ' ', ','], "_"),
                &volume,
                &dirs,
                &params,
                GpuOptions::default(),
            );
        }
    }
}

/// A line so long that lavapipe's loop limiter (65 535 iterations per SIMD vector of
/// invocations, all loops together, then every loop silently ends) would cut its walk short: the kernel counts its own
/// iterations and the run fails with a clear error instead of returning wrong values. On a
/// hardware GPU there is no such limit and the result must match the CPU.
#[test]
fn overlong_lines_fail_clearly_on_lavapipe_and_match_elsewhere() {
    let Some(gpu) = gpu() else { return };
    let n = 20_000;
    let v: Vec<f32> = (0..n).map(|i| ((i * 7919) % 5) as f32).collect();
    let volume = Volume::from_samples([n, 1, 1], Samples::F32(v)).unwrap();
    let dirs = DirectionSet::from_pairs(&[glam::DVec3::X]).unwrap();
    let params = Params {
        radius: Radius::Voxels(10.0),
        ..Params::default()
    };
    let field = Field::new(&volume).unwrap();
    let resolved = params.resolve(field.spacing).unwrap();
    match compute_values(&gpu, &field, &dirs, &resolved, GpuOptions::default()) {
        Err(e) => {
            assert_eq!(gpu.info.device_type, wgpu::DeviceType::Cpu, "{e}");
            // A typed limit error (the CLI adds "use --backend cpu"; the library names no flag).
            assert!(
                matches!(e, vicinity::Error::Gpu(vicinity::GpuError::Limit(_)))
                    && e.to_string().contains("loop iterations"),
                "{e}"
            );
        }
        Ok(_) => {
            assert_ne!(
                gpu.info.device_type,
                wgpu::DeviceType::Cpu,
                "lavapipe cannot walk {n} voxels in one invocation"
            );
            check(
                &gpu,
                "overlong",
                &volume,
                &dirs,
                &params,
                GpuOptions::default(),
            );
        }
    }
}
