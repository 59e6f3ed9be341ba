//! Host mirrors of the WGSL structs in `shaders/shared/params.wgsl`. Keep in sync: the test
//! `tests/gpu_layout.rs` compares these sizes and offsets with naga's layout of the WGSL.

use bytemuck::{Pod, Zeroable};

/// Per-run constants (WGSL `Globals`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct Globals {
    pub voxel_count: u32,
    pub binary: u32,
    pub heuristic: u32,
    pub tangent_q: i32,
    pub max_steps: u32,
    pub fallback_threads: u32,
    pub fallback_depth: u32,
    pub _pad0: u32,
}

/// Per-sweep constants (WGSL `SweepParams`), one per 256-byte dynamic-offset slot.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct SweepParams {
    pub omega_x: f32,
    pub omega_y: f32,
    pub omega_z: f32,
    pub step: f32,
    pub radius: f32,
    pub reach: u32,
    pub lag: u32,
    pub axis: u32,
    pub other0: u32,
    pub other1: u32,
    pub key_count0: u32,
    pub key_count1: u32,
    pub key_min0: i32,
    pub key_min1: i32,
    pub stride0: u32,
    pub stride1: u32,
    pub table_offset: u32,
    pub n_a: u32,
    pub range_offset0: u32,
    pub range_offset1: u32,
    pub line_count: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// Texel packing constants (WGSL `TexelParams`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, Pod, Zeroable)]
pub struct TexelParams {
    pub nx: u32,
    pub ny: u32,
    pub nz: u32,
    pub pitch_words: u32,
    pub half: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// The WGSL sources, with the shared structs prepended (one include step, no copies).
pub fn shader_source(kernel: &str, depth: u32) -> String {
    let shared = include_str!("../../shaders/shared/params.wgsl");
    let body = match kernel {
        "sweep" => include_str!("../../shaders/sweep.wgsl"),
        "finalize" => include_str!("../../shaders/finalize.wgsl"),
        "texels" => include_str!("../../shaders/texels.wgsl"),
        other => panic!("no kernel {other}"),
    };
    format!(
        "{shared}\n{}",
        body.replace("{{DEPTH}}", &depth.to_string())
    )
}
