//! The GPU renderer: `shaders/render.wgsl`, one invocation per pixel, writing linear RGBA to a
//! storage buffer that is read back. Its CPU mirror is `render::cpu`.

use wgpu::util::DeviceExt;

use super::{bind, gpu_error, read_buffer, Gpu};
use crate::error::{Error, Result};
use crate::render::{Frame, Image, Scene};

/// Renders `frame` of `scene` on `gpu`.
pub fn render(gpu: &Gpu, scene: &Scene, frame: &Frame) -> Result<Image> {
    let device = &gpu.device;
    let p = frame.params;
    let pixels = p.width as u64 * p.height as u64;
    let limit = device.limits().max_storage_buffer_binding_size;
    let volume_bytes = 4 * scene.values.len() as u64;
    if volume_bytes > limit || 16 * pixels > limit {
        return Err(Error::BackendUnavailable(format!(
            "GPU renderer: a {volume_bytes}-byte volume or a {}-byte image exceeds this adapter's storage binding limit of {limit} bytes",
            16 * pixels
        )));
    }
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let storage = |label, bytes: &[u8]| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytes,
            usage: wgpu::BufferUsages::STORAGE,
        })
    };
    let params = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("vicinity.render_params"),
        contents: bytemuck::bytes_of(&p),
        usage: wgpu::BufferUsages::UNIFORM,
    });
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
    let output = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("vicinity.render_pixels"),
        size: 16 * pixels,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("vicinity.render"),
        source: wgpu::ShaderSource::Wgsl(super::layout::shader_source("render", 1, 0).into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("vicinity.render"),
        layout: None,
        module: &module,
        entry_point: Some("render_main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("vicinity.render"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            bind(0, &params),
            bind(1, &values),
            bind(2, &light),
            bind(3, &table),
            bind(4, &output),
        ],
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("vicinity.render"),
    });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("vicinity.render"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(p.width.div_ceil(8), p.height.div_ceil(8), 1);
    }
    gpu.queue.submit([encoder.finish()]);
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(gpu_error("render", e));
    }
    let bytes = read_buffer(gpu, &output, 0, 16 * pixels)?;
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
