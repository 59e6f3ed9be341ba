//! Host of `shaders/render.wgsl` (`vicinity.render`): one invocation per pixel, writing linear
//! RGBA to a storage buffer that is read back. Its CPU mirror is `cpu::render`.

use super::device::{Gpu, PipelineKey, Scopes};
use super::layout::Kernel;
use super::resources::{bind_buffers, empty, encode_pass, read_buffer, storage, uniform};
use crate::error::{GpuError, Result};
use crate::render::{Frame, Image, Scene};

/// Renders `frame` of `scene` on `gpu`.
pub fn render(gpu: &Gpu, scene: &Scene, frame: &Frame) -> Result<Image> {
    let device = &gpu.device;
    let p = frame.params;
    let pixels = p.width as u64 * p.height as u64;
    let limit = device.limits().max_storage_buffer_binding_size;
    let volume_bytes = 4 * scene.values.len() as u64;
    if volume_bytes > limit || 16 * pixels > limit {
        return Err(GpuError::Limit(format!(
            "renderer: a {volume_bytes}-byte volume or a {}-byte image exceeds this adapter's storage binding limit of {limit} bytes",
            16 * pixels
        ))
        .into());
    }
    let scopes = Scopes::open(gpu);
    let pixels_buf = draw(gpu, scene, frame);
    scopes.finish(gpu, "render")?;
    let bytes = read_buffer(gpu, &pixels_buf?, 0, 16 * pixels)?;
    let floats: &[f32] = bytemuck::cast_slice(&bytes);
    Ok(Image {
        width: p.width,
        height: p.height,
        pixels: floats
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect(),
    })
}

/// Records and submits the image; returns the buffer of its pixels.
fn draw(gpu: &Gpu, scene: &Scene, frame: &Frame) -> Result<wgpu::Buffer> {
    let p = frame.params;
    let pixels = p.width as u64 * p.height as u64;
    let none = wgpu::BufferUsages::empty();
    let storage = |label, bytes: &[u8]| storage(gpu, label, bytes, none);
    let params = uniform(gpu, "vicinity.render_params", bytemuck::bytes_of(&p));
    let values = storage(
        "vicinity.render_values",
        bytemuck::cast_slice(&scene.values),
    );
    // A phong image reads no light volume; bind one placeholder value.
    let light = if scene.light.is_empty() {
        storage("vicinity.render_light", bytemuck::bytes_of(&1.0f32))
    } else {
        storage("vicinity.render_light", bytemuck::cast_slice(&scene.light))
    };
    let table = storage("vicinity.render_table", bytemuck::cast_slice(&frame.table));
    let output = empty(
        gpu,
        "vicinity.render_pixels",
        16 * pixels,
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    );
    let pipeline = gpu.pipeline(&PipelineKey::plain(Kernel::Render, "vicinity.render"), None)?;
    let buffers = [&params, &values, &light, &table, &output];
    let group = bind_buffers(gpu, "vicinity.render", &pipeline.layout, &buffers);
    let encoder = encode_pass(gpu, "vicinity.render", |pass| {
        pass.set_pipeline(&pipeline.pipeline);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(p.width.div_ceil(8), p.height.div_ceil(8), 1);
    });
    gpu.queue.submit([encoder.finish()]);
    Ok(output)
}
