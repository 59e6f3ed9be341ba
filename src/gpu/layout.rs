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
    pub chunk_voxels: u32,
    pub lut_offset: u32,
    pub loop_budget: u32,
    pub floor: u32,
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
    pub sense: u32,
    pub span_offset0: u32,
    pub span_offset1: u32,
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

/// First binding of the per-voxel chunk arrays in `sweep.wgsl`; chunk c uses three from
/// `CHUNK_BINDING + 3c` on: ranks, normals, accum.
pub const CHUNK_BINDING: u32 = 5;

/// The WGSL source of a kernel with the shared structs prepended (one include step, no copies),
/// its ring depth and, for the sweep, the bindings and accessors of `chunks` per-voxel chunks.
pub fn shader_source(kernel: &str, depth: u32, chunks: u32) -> String {
    let shared = include_str!("../../shaders/shared/params.wgsl");
    let body = match kernel {
        "sweep" => include_str!("../../shaders/sweep.wgsl"),
        "finalize" => include_str!("../../shaders/finalize.wgsl"),
        "texels" => include_str!("../../shaders/texels.wgsl"),
        "render" => include_str!("../../shaders/render.wgsl"),
        other => panic!("no kernel {other}"),
    };
    format!(
        "{shared}\n{}",
        body.replace("{{DEPTH}}", &depth.to_string())
            .replace("{{CHUNKS}}", &chunk_code(chunks))
    )
}

/// Bindings ranks_c, normals_c, accum_c for each chunk, and accessors that pick the chunk by a
/// switch (WGSL cannot index bindings).
fn chunk_code(chunks: u32) -> String {
    let mut code = String::new();
    let (mut rank, mut normal, mut accumulate) = (String::new(), String::new(), String::new());
    for c in 0..chunks {
        let b = CHUNK_BINDING + 3 * c;
        code += &format!(
            "@group(0) @binding({b}) var<storage, read> ranks_{c}: array<u32>;\n\
             @group(0) @binding({}) var<storage, read> normals_{c}: array<f32>;\n\
             @group(0) @binding({}) var<storage, read_write> accum_{c}: array<f32>;\n",
            b + 1,
            b + 2
        );
        rank += &format!("        case {c}u: {{ return ranks_{c}[i]; }}\n");
        normal += &format!("        case {c}u: {{ return normals_{c}[i]; }}\n");
        accumulate += &format!(
            "        case {c}u: {{ accum_{c}[2u * i] += a; accum_{c}[2u * i + 1u] += b; }}\n"
        );
    }
    code += &format!(
        "fn chunk_rank(c: u32, i: u32) -> u32 {{\n    switch c {{\n{rank}        default: {{ return 0u; }}\n    }}\n}}\n\
         fn chunk_normal(c: u32, i: u32) -> f32 {{\n    switch c {{\n{normal}        default: {{ return 0.0; }}\n    }}\n}}\n\
         fn chunk_accumulate(c: u32, i: u32, a: f32, b: f32) {{\n    switch c {{\n{accumulate}        default: {{}}\n    }}\n}}\n"
    );
    code
}
