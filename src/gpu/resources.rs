//! Buffers and bindings shared by the kernel hosts: creation helpers, the chunk plan of the
//! per-voxel arrays, rank packing, dispatch grids and readback.

use wgpu::util::DeviceExt;

use super::device::Gpu;
use super::layout;
use crate::error::{GpuError, Result};

/// Threads per workgroup of every kernel but the renderer's (`@workgroup_size(64)`).
pub const WORKGROUP: u32 = 64;

/// A storage buffer holding `contents`, with `extra` usages.
pub fn storage(gpu: &Gpu, label: &str, contents: &[u8], extra: wgpu::BufferUsages) -> wgpu::Buffer {
    gpu.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: wgpu::BufferUsages::STORAGE | extra,
        })
}

/// A uniform buffer holding `contents`.
pub fn uniform(gpu: &Gpu, label: &str, contents: &[u8]) -> wgpu::Buffer {
    gpu.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: wgpu::BufferUsages::UNIFORM,
        })
}

/// An uninitialised (zeroed) buffer.
pub fn empty(gpu: &Gpu, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage,
        mapped_at_creation: false,
    })
}

/// The whole of `buffer` at `binding`.
pub fn bind(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buffer.as_entire_binding(),
    }
}

/// A compute-stage buffer binding of bind group layouts.
pub fn layout_entry(
    binding: u32,
    ty: wgpu::BufferBindingType,
    dynamic: bool,
) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: dynamic,
            min_binding_size: None,
        },
        count: None,
    }
}

pub const READ: wgpu::BufferBindingType = wgpu::BufferBindingType::Storage { read_only: true };
pub const WRITE: wgpu::BufferBindingType = wgpu::BufferBindingType::Storage { read_only: false };
pub const UNIFORM: wgpu::BufferBindingType = wgpu::BufferBindingType::Uniform;

/// A command encoder holding one compute pass that `record` fills, both labelled `label`.
pub fn encode_pass(
    gpu: &Gpu,
    label: &str,
    record: impl FnOnce(&mut wgpu::ComputePass<'_>),
) -> wgpu::CommandEncoder {
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(label),
            timestamp_writes: None,
        });
        record(&mut pass);
    }
    encoder
}

/// A bind group of whole buffers at bindings 0, 1, … of `layout`.
pub fn bind_buffers(
    gpu: &Gpu,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<_> = (0u32..).zip(buffers).map(|(i, b)| bind(i, b)).collect();
    gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// Workgroups (x, y) of `lanes` invocations covering `threads` invocations, x within the
/// adapter's per-dimension limit (the kernels compute their index as (y·x + x)·lanes + lane).
pub fn grid(gpu: &Gpu, threads: u32, lanes: u32) -> (u32, u32) {
    let groups = threads.div_ceil(lanes).max(1);
    let x = groups.min(gpu.device.limits().max_compute_workgroups_per_dimension);
    (x, groups.div_ceil(x))
}

/// How the per-voxel arrays are split so that none exceeds one storage binding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chunks {
    /// Voxels per chunk (the last may hold fewer).
    pub voxels: usize,
    pub count: usize,
}

impl Chunks {
    /// The largest per-voxel array is the normals, 12 bytes a voxel. One chunk when everything
    /// fits; else chunks of whole z-slices (an even number of voxels, so 16-bit ranks pack two to
    /// a word inside each chunk).
    pub fn plan(dims: [usize; 3], binding_limit: u64, storage_buffers: u32) -> Result<Chunks> {
        let n = dims.iter().product::<usize>();
        let per_chunk = (binding_limit / 12) as usize;
        if n <= per_chunk {
            return Ok(Chunks {
                voxels: n.max(1),
                count: 1,
            });
        }
        let slice = dims[0] * dims[1];
        let mut slices = per_chunk / slice;
        if slice % 2 == 1 && slices % 2 == 1 {
            slices -= 1;
        }
        if slices == 0 {
            return Err(GpuError::Limit(format!(
                "one {}×{} slice of normals ({} bytes) exceeds the storage-binding limit of {binding_limit} bytes",
                dims[0], dims[1], 12 * slice
            ))
            .into());
        }
        let voxels = slices * slice;
        let count = n.div_ceil(voxels);
        // Tables, overflow and spill, then three arrays per chunk.
        let needed = layout::CHUNK_BINDING as usize + 3 * count;
        if needed > storage_buffers as usize {
            return Err(GpuError::Limit(format!(
                "the volume needs {count} chunks ({needed} storage bindings); the adapter allows {storage_buffers}"
            ))
            .into());
        }
        Ok(Chunks { voxels, count })
    }

    /// The voxel range of each chunk.
    pub fn ranges(&self, n: usize) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        (0..self.count).map(move |c| c * self.voxels..((c + 1) * self.voxels).min(n))
    }
}

/// Two 16-bit ranks per word, the first in the low half.
pub fn pack16(values: impl Iterator<Item = u32>) -> Vec<u32> {
    let v: Vec<u32> = values.collect();
    v.chunks(2)
        .map(|c| c[0] | (c.get(1).copied().unwrap_or(0) << 16))
        .collect()
}

/// Copies `size` bytes at `offset` of a COPY_SRC buffer back to the host.
pub fn read_buffer(gpu: &Gpu, buffer: &wgpu::Buffer, offset: u64, size: u64) -> Result<Vec<u8>> {
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("vicinity.readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("vicinity.readback"),
        });
    encoder.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
    gpu.queue.submit([encoder.finish()]);
    read_mapped(gpu, &staging)
}

/// The contents of a MAP_READ buffer whose writes have been submitted: maps it and waits.
pub fn read_mapped(gpu: &Gpu, staging: &wgpu::Buffer) -> Result<Vec<u8>> {
    let (tx, rx) = std::sync::mpsc::channel();
    staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    gpu.wait()?;
    let failed = |e: &dyn std::fmt::Display| GpuError::Other(format!("readback: {e}"));
    rx.recv().map_err(|e| failed(&e))?.map_err(|e| failed(&e))?;
    let bytes = staging
        .get_mapped_range(..)
        .map_err(|e| failed(&e))?
        .to_vec();
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_hold_whole_even_slices_and_respect_the_binding_count() {
        let mib128 = 128 << 20;
        // Fits: one chunk of everything (200³ normals are 96 MB).
        let c = Chunks::plan([200, 200, 200], mib128, 16).unwrap();
        assert_eq!((c.voxels, c.count), (8_000_000, 1));
        // 256³ normals are 201 MB: two chunks of 170 slices on lavapipe's 128 MiB.
        let c = Chunks::plan([256, 256, 256], mib128, 16).unwrap();
        assert_eq!((c.voxels, c.count), (170 * 65536, 2));
        // 512³ on a 128 MiB binding: 42 slices of 512² per chunk, 13 chunks, 44 bindings.
        let c = Chunks::plan([512, 512, 512], mib128, 64).unwrap();
        assert_eq!((c.voxels, c.count), (42 * 512 * 512, 13));
        assert!(Chunks::plan([512, 512, 512], mib128, 32)
            .unwrap_err()
            .to_string()
            .contains("13 chunks"));
        // Odd slices: an even number of them per chunk.
        let c = Chunks::plan([5, 7, 9], 12 * 35 * 5, 16).unwrap();
        assert_eq!((c.voxels, c.count), (4 * 35, 3));
        let ranges: Vec<_> = c.ranges(315).collect();
        assert_eq!(ranges, vec![0..140, 140..280, 280..315]);
    }
}
