//! Host of `shaders/texels.wgsl` (`vicinity.texels`): the renderer hand-off, Ẽ copied on the
//! device into a 3D texture, chunk by chunk (each chunk is a run of whole z-slices), with no round
//! trip through host memory.

use super::device::{Gpu, PipelineKey, Scopes};
use super::layout::{Kernel, TexelParams};
use super::resources::{bind_buffers, empty, encode_pass, grid, uniform, WORKGROUP};
use super::GpuLight;
use crate::error::Result;

/// Texel format of the light texture handed to a renderer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LightFormat {
    /// Half the memory; Ẽ rounded to 11 significant bits (relative error ≤ 2⁻¹¹).
    R16Float,
    R32Float,
}

/// Copies a light volume into a new 3D texture of `format` (usage TEXTURE_BINDING | COPY_SRC |
/// COPY_DST).
pub fn light_texture(gpu: &Gpu, light: &GpuLight, format: LightFormat) -> Result<wgpu::Texture> {
    let scopes = Scopes::open(gpu);
    let texture = fill(gpu, light, format);
    scopes.finish(gpu, "texels")?;
    texture
}

fn fill(gpu: &Gpu, light: &GpuLight, format: LightFormat) -> Result<wgpu::Texture> {
    let [nx, ny, nz] = light.dims.map(|d| d as u32);
    let half = format == LightFormat::R16Float;
    let texel_bytes = if half { 2 } else { 4 };
    let pitch_bytes = (nx * texel_bytes).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
        * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let texture = gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("vicinity.light_texture"),
        size: wgpu::Extent3d {
            width: nx,
            height: ny,
            depth_or_array_layers: nz,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D3,
        format: if half {
            wgpu::TextureFormat::R16Float
        } else {
            wgpu::TextureFormat::R32Float
        },
        usage: wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let pipeline = gpu.pipeline(&PipelineKey::plain(Kernel::Texels, "vicinity.texels"), None)?;
    let slice = (nx * ny) as usize;
    let mut z0 = 0u32;
    for buffer in &light.buffers {
        let slices = (buffer.size() as usize / 4 / slice) as u32;
        let params = TexelParams {
            nx,
            ny,
            nz: slices,
            pitch_words: pitch_bytes / 4,
            half: half as u32,
            ..Default::default()
        };
        let words = params.pitch_words as u64 * ny as u64 * slices as u64;
        let params_buf = uniform(gpu, "vicinity.texel_params", bytemuck::bytes_of(&params));
        let staging = empty(
            gpu,
            "vicinity.texels",
            4 * words,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        );
        let buffers = [&params_buf, buffer, &staging];
        let group = bind_buffers(gpu, "vicinity.texels", &pipeline.layout, &buffers);
        let mut encoder = encode_pass(gpu, "vicinity.texels", |pass| {
            pass.set_pipeline(&pipeline.pipeline);
            pass.set_bind_group(0, &group, &[]);
            let (x, y) = grid(gpu, words as u32, WORKGROUP);
            pass.dispatch_workgroups(x, y, 1);
        });
        encoder.copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo {
                buffer: &staging,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(pitch_bytes),
                    rows_per_image: Some(ny),
                },
            },
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x: 0, y: 0, z: z0 },
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::Extent3d {
                width: nx,
                height: ny,
                depth_or_array_layers: slices,
            },
        );
        gpu.queue.submit([encoder.finish()]);
        z0 += slices;
    }
    Ok(texture)
}
