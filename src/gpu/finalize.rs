//! Host of `shaders/finalize.wgsl` (`vicinity.finalize`): Ẽ from the two sums of every voxel,
//! chunk by chunk. Its CPU mirror is `cpu::finalize`.

use super::device::{Gpu, PipelineKey};
use super::layout::Kernel;
use super::resources::{bind, empty, grid, layout_entry, READ, UNIFORM, WRITE};
use super::sweep::Sweeps;
use crate::error::Result;

/// Ẽ per voxel of `n`, in one f32 buffer per chunk of `sweeps` (usage STORAGE | COPY_SRC).
pub fn finalize(gpu: &Gpu, sweeps: &Sweeps, n: usize) -> Result<Vec<wgpu::Buffer>> {
    let entries = [
        layout_entry(0, UNIFORM, false),
        layout_entry(1, READ, false),
        layout_entry(2, WRITE, false),
    ];
    let pipeline = gpu.pipeline(
        &PipelineKey::plain(Kernel::Finalize, "vicinity.finalize"),
        Some(&entries),
    )?;
    let ranges: Vec<_> = sweeps.chunks.ranges(n).collect();
    let light: Vec<wgpu::Buffer> = ranges
        .iter()
        .map(|range| {
            empty(
                gpu,
                "vicinity.light",
                4 * range.len() as u64,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            )
        })
        .collect();
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("vicinity.finalize"),
        });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("vicinity.finalize"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&pipeline.pipeline);
        for ((accum, out), range) in sweeps.accum.iter().zip(&light).zip(&ranges) {
            let group = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("vicinity.finalize"),
                layout: &pipeline.layout,
                entries: &[bind(0, &sweeps.globals), bind(1, accum), bind(2, out)],
            });
            pass.set_bind_group(0, &group, &[]);
            let (x, y) = grid(gpu, range.len() as u32);
            pass.dispatch_workgroups(x, y, 1);
        }
    }
    gpu.queue.submit([encoder.finish()]);
    Ok(light)
}
