//! The wgpu backend, one host module per kernel: `sweep` (one compute invocation per discrete
//! line and sense: `shaders/lockstep.wgsl`, lanes of 32 neighbouring lines stepping together
//! with their stacks in workgroup memory, or `shaders/sweep.wgsl`, each line on its own with a
//! private ring; a global-memory fallback for walks whose fixed-depth stack overflows),
//! `finalize` (the ratio of Eq. 1), `texels` (the renderer's 3D texture) and `render`; `trace`
//! models what the sweep kernels ask of memory; `device` opens adapters and caches pipelines,
//! `resources` holds the buffer helpers and `layout` the `#[repr(C)]` mirrors of the WGSL
//! structs, the generated constants and the kernels' access sites. The direction set, line
//! tables and step-test tables come from the CPU (`lines.rs`, `heuristic.rs`), so the GPU walks
//! exactly the lines the CPU walks and makes the same integer heuristic decisions.
//!
//! Most callers go through [`crate::Engine`]; these functions are its GPU half, public for tests,
//! benchmarks and renderers that manage their own fields.

pub mod device;
pub mod finalize;
pub mod layout;
pub mod render;
pub mod resources;
pub mod sweep;
pub mod texels;
pub mod trace;

pub use device::Gpu;
pub use resources::{read_buffer, read_mapped, Chunks};
pub use sweep::{GpuOptions, MAX_RING_DEPTH};
pub use texels::{light_texture, LightFormat};

use crate::cancel::Cancel;
use crate::directions::DirectionSet;
use crate::error::Result;
use crate::field::Field;
use crate::params::Resolved;

/// A light volume that stays on the device.
pub struct GpuLight {
    /// Ẽ per voxel as f32, x fastest (usage STORAGE | COPY_SRC), in chunks of `chunk_voxels`
    /// voxels (one buffer unless the volume exceeds one storage binding). Chunks hold whole
    /// z-slices when there are several.
    pub buffers: Vec<wgpu::Buffer>,
    pub chunk_voxels: usize,
    pub dims: [usize; 3],
    /// Line walks (one sense of one line) that overflowed the ring and were redone exactly.
    pub overflowed_walks: u64,
    pub ring_depth: u32,
}

/// A light volume on the renderer's device: the f32 buffer and a 3D texture of it.
pub struct DeviceLight {
    pub light: GpuLight,
    /// 3D texture, `dims` texels, usage TEXTURE_BINDING | COPY_SRC | COPY_DST.
    pub texture: wgpu::Texture,
}

/// Runs every sweep on the GPU, then the ratio; the result stays in device buffers; `cancel`
/// stops it before its next submission ([`crate::Error::Cancelled`]). Errors are
/// typed ([`crate::GpuError`]): a validation error, out-of-memory or a lost device is never a
/// partial result.
pub fn compute_light(
    gpu: &Gpu,
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
    cancel: Option<&Cancel>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<GpuLight> {
    run_sweeps(
        gpu,
        field,
        directions,
        resolved,
        options,
        (cancel, progress),
        |sweeps, overflowed| {
            let buffers = finalize::finalize(gpu, sweeps, field.len())?;
            Ok(GpuLight {
                buffers,
                chunk_voxels: sweeps.chunks.voxels,
                dims: field.dims,
                overflowed_walks: overflowed,
                ring_depth: sweeps.ring_depth,
            })
        },
    )
}

/// Runs every sweep (with a cancel switch and a progress callback), then `then` on the
/// accumulators (and the count of overflowed walks), inside error scopes: what they catch explains a failure better than its consequences do.
pub(crate) fn run_sweeps<T>(
    gpu: &Gpu,
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
    (cancel, progress): (Option<&Cancel>, &mut dyn FnMut(usize, usize)),
    then: impl FnOnce(&sweep::Sweeps, u64) -> Result<T>,
) -> Result<T> {
    let scopes = device::Scopes::open(gpu);
    let run = (|| {
        let sweeps = sweep::Sweeps::new(gpu, field, directions, resolved, options)?;
        let overflowed = sweeps.run(gpu, cancel, progress)?;
        then(&sweeps, overflowed)
    })();
    scopes.finish(gpu, "sweep")?;
    run
}

/// The two sums of every voxel (Σ L·c, Σ L_max·c, accumulated in f32 on the device) over the
/// sweeps of `directions`, read back before the ratio: a direction shard's part.
pub fn compute_sums(
    gpu: &Gpu,
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
    cancel: Option<&Cancel>,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<[f64; 2]>> {
    run_sweeps(
        gpu,
        field,
        directions,
        resolved,
        options,
        (cancel, progress),
        |sweeps, _| {
            let sums: Vec<[f32; 2]> = read_chunks(gpu, &sweeps.accum, field.len())?;
            Ok(sums.into_iter().map(|p| p.map(f64::from)).collect())
        },
    )
}

/// As [`compute_light`], reading Ẽ back to the host.
pub fn compute_values(
    gpu: &Gpu,
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
) -> Result<(Vec<f32>, GpuLight)> {
    let light = compute_light(
        gpu,
        field,
        directions,
        resolved,
        options,
        None,
        &mut |_, _| {},
    )?;
    Ok((read_light(gpu, &light)?, light))
}

/// Ẽ of a light volume on the device, read back to the host, chunk by chunk.
pub fn read_light(gpu: &Gpu, light: &GpuLight) -> Result<Vec<f32>> {
    read_chunks(gpu, &light.buffers, light.dims.iter().product())
}

/// The values of per-chunk buffers, read back and joined in order (`len` of them in all).
fn read_chunks<T: bytemuck::Pod>(
    gpu: &Gpu,
    buffers: &[wgpu::Buffer],
    len: usize,
) -> Result<Vec<T>> {
    let mut values = Vec::with_capacity(len);
    for buffer in buffers {
        let bytes = read_buffer(gpu, buffer, 0, buffer.size())?;
        values.extend_from_slice(bytemuck::cast_slice(&bytes));
    }
    Ok(values)
}
