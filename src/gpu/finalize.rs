//! Host of `shaders/finalize.wgsl` (`vicinity.finalize`): Ẽ from the two sums of every voxel,
//! chunk by chunk. Its CPU mirror is `cpu::finalize`.

use super::device::{Gpu, PipelineKey};
use super::layout::Kernel;
use super::resources::{
    bind_buffers, empty, encode_pass, grid, layout_entry, READ, UNIFORM, WORKGROUP, WRITE,
};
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
    let encoder = encode_pass(gpu, "vicinity.finalize", |pass| {
        pass.set_pipeline(&pipeline.pipeline);
        for ((accum, out), range) in sweeps.accum.iter().zip(&light).zip(&ranges) {
            let buffers = [&sweeps.globals, accum, out];
            let group = bind_buffers(gpu, "vicinity.finalize", &pipeline.layout, &buffers);
            pass.set_bind_group(0, &group, &[]);
            let (x, y) = grid(gpu, range.len() as u32, WORKGROUP);
            pass.dispatch_workgroups(x, y, 1);
        }
    });
    gpu.queue.submit([encoder.finish()]);
    Ok(light)
}
