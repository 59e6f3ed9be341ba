//! Host of `shaders/render.wgsl` (`vicinity.render`): one invocation per pixel, writing linear
//! RGBA to a storage buffer. Its CPU mirror is `cpu::render`.
//!
//! A [`Renderer`] keeps a scene resident on the device, the way a viewer needs it: the volume
//! and its light volume are uploaded once, and a frame is one dispatch that writes only the
//! frame's parameters and transfer-function table. [`render`] is one frame of a fresh one.

use std::sync::Arc;

use super::device::{Gpu, Pipeline, PipelineKey, Scopes};
use super::layout::Kernel;
use super::resources::{empty, encode_pass, read_buffer, storage};
use crate::error::{Error, GpuError, Result};
use crate::render::{Frame, Image, RenderParams, Scene, TF_SIZE};

/// Renders `frame` of `scene` on `gpu`.
pub fn render(gpu: &Gpu, scene: &Scene, frame: &Frame) -> Result<Image> {
    Renderer::new(gpu, scene)?.image(gpu, frame)
}

/// Bytes of one pixel of the output (linear RGBA, f32).
const PIXEL_BYTES: u64 = 16;

/// A scene resident on a device, drawn frame by frame.
pub struct Renderer {
    dims: [usize; 3],
    params: wgpu::Buffer,
    values: wgpu::Buffer,
    /// Ẽ per voxel, or one placeholder value while the scene has no light volume.
    light: wgpu::Buffer,
    has_light: bool,
    /// Room for [`TF_SIZE`] entries; a frame binds as many as its table holds (the kernel reads
    /// the table's length with `arrayLength`).
    table: wgpu::Buffer,
    pixels: Option<wgpu::Buffer>,
    pipeline: Arc<Pipeline>,
    /// The bind group of the current light, table length and image size.
    group: Option<(Binding, wgpu::BindGroup)>,
    uploaded: u64,
}

/// What a bind group was built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Binding {
    table_len: usize,
    pixels: u64,
    has_light: bool,
}

impl Renderer {
    /// Uploads `scene` (its values and, when it has one, its light volume).
    pub fn new(gpu: &Gpu, scene: &Scene) -> Result<Renderer> {
        let limit = gpu.device.limits().max_storage_buffer_binding_size;
        let volume_bytes = 4 * scene.values.len() as u64;
        if volume_bytes > limit {
            return Err(GpuError::Limit(format!(
                "renderer: a {volume_bytes}-byte volume exceeds this adapter's storage binding limit of {limit} bytes"
            ))
            .into());
        }
        let scopes = Scopes::open(gpu);
        let copy = wgpu::BufferUsages::COPY_DST;
        let values = storage(
            gpu,
            "vicinity.render_values",
            bytemuck::cast_slice(&scene.values),
            wgpu::BufferUsages::empty(),
        );
        let has_light = !scene.light.is_empty();
        let light = if has_light {
            storage(
                gpu,
                "vicinity.render_light",
                bytemuck::cast_slice(&scene.light),
                copy,
            )
        } else {
            storage(
                gpu,
                "vicinity.render_light",
                bytemuck::bytes_of(&1.0f32),
                copy,
            )
        };
        let params = empty(
            gpu,
            "vicinity.render_params",
            std::mem::size_of::<RenderParams>() as u64,
            wgpu::BufferUsages::UNIFORM | copy,
        );
        let table = empty(
            gpu,
            "vicinity.render_table",
            PIXEL_BYTES * TF_SIZE as u64,
            wgpu::BufferUsages::STORAGE | copy,
        );
        let pipeline = gpu.pipeline(&PipelineKey::plain(Kernel::Render, "vicinity.render"), None);
        scopes.finish(gpu, "renderer setup")?;
        Ok(Renderer {
            dims: scene.dims,
            params,
            values,
            light,
            has_light,
            table,
            pixels: None,
            pipeline: pipeline?,
            group: None,
            uploaded: volume_bytes + 4 * scene.light.len() as u64,
        })
    }

    /// Replaces the light volume (a finer direction set, or the first one of a scene that had
    /// none): one upload of `light`, which holds one Ẽ per voxel.
    pub fn set_light(&mut self, gpu: &Gpu, light: &[f32]) -> Result<()> {
        let voxels = self.dims.iter().product::<usize>();
        if light.len() != voxels {
            return Err(Error::InvalidVolume(format!(
                "the light volume has {} voxels but the scene {voxels}",
                light.len()
            )));
        }
        let bytes: &[u8] = bytemuck::cast_slice(light);
        if self.has_light {
            gpu.queue.write_buffer(&self.light, 0, bytes);
        } else {
            let copy = wgpu::BufferUsages::COPY_DST;
            self.light = storage(gpu, "vicinity.render_light", bytes, copy);
            self.has_light = true;
        }
        self.uploaded += bytes.len() as u64;
        Ok(())
    }

    /// Whether the scene has a light volume (the shading models other than phong need one).
    pub fn has_light(&self) -> bool {
        self.has_light
    }

    /// Bytes written to the device since this renderer was made: the scene once, then each
    /// frame's parameters and table, and each light volume set.
    pub fn bytes_uploaded(&self) -> u64 {
        self.uploaded
    }

    /// Records and submits `frame`; returns the buffer of its pixels (linear RGBA, f32, row 0 at
    /// the top; usage STORAGE | COPY_SRC), valid until the next frame.
    pub fn draw(&mut self, gpu: &Gpu, frame: &Frame) -> Result<&wgpu::Buffer> {
        let p = frame.params;
        let dims = [p.nx, p.ny, p.nz].map(|n| n as usize);
        if dims != self.dims {
            return Err(Error::InvalidParameter(format!(
                "a frame of a {}×{}×{} scene drawn on a {}×{}×{} one",
                dims[0], dims[1], dims[2], self.dims[0], self.dims[1], self.dims[2]
            )));
        }
        if p.shading != 0 && !self.has_light {
            return Err(Error::InvalidParameter(
                "this frame's shading needs a light volume, and the renderer has none".into(),
            ));
        }
        if frame.table.is_empty() || frame.table.len() > TF_SIZE {
            return Err(Error::InvalidParameter(format!(
                "a transfer-function table of {} entries (1..{TF_SIZE})",
                frame.table.len()
            )));
        }
        let pixels = p.width as u64 * p.height as u64;
        let limit = gpu.device.limits().max_storage_buffer_binding_size;
        if PIXEL_BYTES * pixels > limit {
            return Err(GpuError::Limit(format!(
                "renderer: a {}-byte image exceeds this adapter's storage binding limit of {limit} bytes",
                PIXEL_BYTES * pixels
            ))
            .into());
        }
        let scopes = Scopes::open(gpu);
        let want = Binding {
            table_len: frame.table.len(),
            pixels,
            has_light: self.has_light,
        };
        if self.pixels.as_ref().map(|b| b.size()) != Some(PIXEL_BYTES * pixels) {
            self.pixels = Some(empty(
                gpu,
                "vicinity.render_pixels",
                PIXEL_BYTES * pixels,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            ));
            self.group = None;
        }
        let output = self.pixels.as_ref().expect("made above");
        if self.group.as_ref().map(|(b, _)| *b) != Some(want) {
            let table_bytes = std::num::NonZeroU64::new(PIXEL_BYTES * want.table_len as u64);
            let entries = [
                (0, self.params.as_entire_binding()),
                (1, self.values.as_entire_binding()),
                (2, self.light.as_entire_binding()),
                (
                    3,
                    wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &self.table,
                        offset: 0,
                        size: table_bytes,
                    }),
                ),
                (4, output.as_entire_binding()),
            ]
            .map(|(binding, resource)| wgpu::BindGroupEntry { binding, resource });
            let group = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("vicinity.render"),
                layout: &self.pipeline.layout,
                entries: &entries,
            });
            self.group = Some((want, group));
        }
        let group = &self.group.as_ref().expect("made above").1;
        let table: &[u8] = bytemuck::cast_slice(&frame.table);
        gpu.queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
        gpu.queue.write_buffer(&self.table, 0, table);
        self.uploaded += (std::mem::size_of::<RenderParams>() + table.len()) as u64;
        let pipeline = &self.pipeline.pipeline;
        let encoder = encode_pass(gpu, "vicinity.render", |pass| {
            pass.set_pipeline(pipeline);
            pass.set_bind_group(0, group, &[]);
            pass.dispatch_workgroups(p.width.div_ceil(8), p.height.div_ceil(8), 1);
        });
        gpu.queue.submit([encoder.finish()]);
        scopes.finish(gpu, "render")?;
        Ok(output)
    }

    /// The buffer the last frame was drawn into (see [`Renderer::draw`]); None before the first.
    pub fn pixels(&self) -> Option<&wgpu::Buffer> {
        self.pixels.as_ref()
    }

    /// Draws `frame` and reads its image back.
    pub fn image(&mut self, gpu: &Gpu, frame: &Frame) -> Result<Image> {
        let (width, height) = (frame.params.width, frame.params.height);
        let buffer = self.draw(gpu, frame)?;
        let bytes = read_buffer(gpu, buffer, 0, buffer.size())?;
        let floats: &[f32] = bytemuck::cast_slice(&bytes);
        Ok(Image {
            width,
            height,
            pixels: floats
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect(),
        })
    }
}
