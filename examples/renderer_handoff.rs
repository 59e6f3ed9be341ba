//! A renderer that owns its wgpu device hands it to vicinity and gets the light volume back as a
//! GPU buffer and a 3D texture, ready to bind, with no copy through host memory.
//!
//! `cargo run --release --example renderer_handoff [VOLUME.nrrd]`

use vicinity::gpu::{Gpu, LightFormat};
use vicinity::{Engine, Needed, Params};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/data/headsq.nrrd").into());
    let volume = vicinity::io::read(std::path::Path::new(&path))?;

    // Stand-in for the renderer's own device and queue (any adapter, lavapipe included).
    let renderer = Gpu::new(false)?;
    let (device, queue, info) = (renderer.device, renderer.queue, renderer.info);

    // Hand them over; vicinity records its passes on them and builds each pipeline once.
    let engine = Engine::from_device(device, queue, info);
    // Only the voxels a view of the bone surface samples (every other voxel holds 1).
    let params = Params {
        directions: 162,
        needed: Needed::Values(vec![[1150.0, 1150.0]]),
        ..Params::default()
    };
    let out = engine.compute_on_device(&volume, &params, LightFormat::R16Float)?;

    // A renderer would now create a view and bind it next to its density texture:
    let _view = out
        .texture
        .create_view(&wgpu::TextureViewDescriptor::default());
    let size = out.texture.size();
    println!(
        "{path}: light volume on {} as a {}×{}×{} {:?} texture and {} bytes of f32 buffers ({} walks redone from global memory)",
        engine.adapter().unwrap_or_default(),
        size.width,
        size.height,
        size.depth_or_array_layers,
        out.texture.format(),
        out.light.buffers.iter().map(|b| b.size()).sum::<u64>(),
        out.light.overflowed_walks
    );
    Ok(())
}
