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
    pub transposed: u32,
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

/// The fallback's indirect dispatch arguments in `sweep.wgsl` (written by the ring walks that
/// overflow; the fallback's own bind group puts a spare buffer there, since a buffer read as
/// indirect arguments cannot be bound for writing in the same dispatch).
pub const FALLBACK_GROUPS_BINDING: u32 = 5;

/// First binding of the per-voxel chunk arrays in `sweep.wgsl`; chunk c uses three from
/// `CHUNK_BINDING + 3c` on: ranks, normals, accum.
pub const CHUNK_BINDING: u32 = 6;

/// The WGSL kernels, one name each: `shaders/NAME.wgsl`, its entry point, its pipeline label
/// `vicinity.NAME`, its host module `gpu::NAME` and its CPU mirror `cpu::NAME`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    Sweep,
    Finalize,
    Texels,
    Render,
    Stream,
    Lockstep,
    Merge,
}

impl Kernel {
    pub const ALL: [Kernel; 7] = [
        Kernel::Sweep,
        Kernel::Finalize,
        Kernel::Texels,
        Kernel::Render,
        Kernel::Stream,
        Kernel::Lockstep,
        Kernel::Merge,
    ];

    /// The file stem, entry point and the suffix of the pipeline label.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Sweep => "sweep",
            Kernel::Finalize => "finalize",
            Kernel::Texels => "texels",
            Kernel::Render => "render",
            Kernel::Stream => "stream",
            Kernel::Lockstep => "lockstep",
            Kernel::Merge => "merge",
        }
    }

    fn body(self) -> &'static str {
        match self {
            Kernel::Sweep => include_str!("../../shaders/sweep.wgsl"),
            Kernel::Finalize => include_str!("../../shaders/finalize.wgsl"),
            Kernel::Texels => include_str!("../../shaders/texels.wgsl"),
            Kernel::Render => include_str!("../../shaders/render.wgsl"),
            Kernel::Stream => include_str!("../../shaders/stream.wgsl"),
            Kernel::Lockstep => include_str!("../../shaders/lockstep.wgsl"),
            Kernel::Merge => include_str!("../../shaders/merge.wgsl"),
        }
    }
}

/// The memory accesses of `shaders/sweep.wgsl`, one per load or store instruction of a buffer or
/// of the walk's stack, in the order they appear in the kernel: the WGSL names them `SITE_NAME`
/// (generated from this list), and with `TRACE` on counts each one's accesses so the trace
/// model ([`crate::gpu::trace`]) can be checked against the kernel itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Site {
    Range0Start,
    Range0End,
    Range1Start,
    Range1End,
    Span0Start,
    Span1Start,
    Span0End,
    Span1End,
    ScanVoxel,
    ScanNormal,
    TrimPos,
    AheadVoxel,
    AheadRank,
    PopRank,
    PushPos,
    PushRank,
    Voxel,
    Rank,
    NormalX,
    NormalY,
    NormalZ,
    WindowVoxel,
    WindowRank,
    Offset0Ahead,
    Offset0Here,
    Offset1Ahead,
    Offset1Here,
    StepX,
    StepY,
    StepZ,
    ScanRank,
    ScanPos,
    SumLoad,
    SumStore,
    MaxLoad,
    MaxStore,
}

/// What a [`Site`] reads or writes, and how its traced index addresses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Space {
    /// `tables` (line tables, key ranges and spans, step-test tables): a 4-byte word index.
    Tables,
    /// A voxel's rank: traced by voxel index (two ranks a word when packed).
    Ranks,
    /// A normal component: 4-byte word index 3·voxel + axis.
    Normals,
    /// A sum: 4-byte word index 2·voxel + (0: Σ L·c, 1: Σ L_max·c).
    Sums,
    /// The walk's stack: a ring slot (private memory) or a `spill` word (the fallback).
    Stack,
}

impl Site {
    pub const ALL: [Site; 36] = [
        Site::Range0Start,
        Site::Range0End,
        Site::Range1Start,
        Site::Range1End,
        Site::Span0Start,
        Site::Span1Start,
        Site::Span0End,
        Site::Span1End,
        Site::ScanVoxel,
        Site::ScanNormal,
        Site::TrimPos,
        Site::AheadVoxel,
        Site::AheadRank,
        Site::PopRank,
        Site::PushPos,
        Site::PushRank,
        Site::Voxel,
        Site::Rank,
        Site::NormalX,
        Site::NormalY,
        Site::NormalZ,
        Site::WindowVoxel,
        Site::WindowRank,
        Site::Offset0Ahead,
        Site::Offset0Here,
        Site::Offset1Ahead,
        Site::Offset1Here,
        Site::StepX,
        Site::StepY,
        Site::StepZ,
        Site::ScanRank,
        Site::ScanPos,
        Site::SumLoad,
        Site::SumStore,
        Site::MaxLoad,
        Site::MaxStore,
    ];

    /// The WGSL constant's name without its `SITE_` prefix.
    pub fn name(self) -> &'static str {
        match self {
            Site::Range0Start => "RANGE0_START",
            Site::Range0End => "RANGE0_END",
            Site::Range1Start => "RANGE1_START",
            Site::Range1End => "RANGE1_END",
            Site::Span0Start => "SPAN0_START",
            Site::Span1Start => "SPAN1_START",
            Site::Span0End => "SPAN0_END",
            Site::Span1End => "SPAN1_END",
            Site::ScanVoxel => "SCAN_VOXEL",
            Site::ScanNormal => "SCAN_NORMAL",
            Site::TrimPos => "TRIM_POS",
            Site::AheadVoxel => "AHEAD_VOXEL",
            Site::AheadRank => "AHEAD_RANK",
            Site::PopRank => "POP_RANK",
            Site::PushPos => "PUSH_POS",
            Site::PushRank => "PUSH_RANK",
            Site::Voxel => "VOXEL",
            Site::Rank => "RANK",
            Site::NormalX => "NORMAL_X",
            Site::NormalY => "NORMAL_Y",
            Site::NormalZ => "NORMAL_Z",
            Site::WindowVoxel => "WINDOW_VOXEL",
            Site::WindowRank => "WINDOW_RANK",
            Site::Offset0Ahead => "OFFSET0_AHEAD",
            Site::Offset0Here => "OFFSET0_HERE",
            Site::Offset1Ahead => "OFFSET1_AHEAD",
            Site::Offset1Here => "OFFSET1_HERE",
            Site::StepX => "STEP_X",
            Site::StepY => "STEP_Y",
            Site::StepZ => "STEP_Z",
            Site::ScanRank => "SCAN_RANK",
            Site::ScanPos => "SCAN_POS",
            Site::SumLoad => "SUM_LOAD",
            Site::SumStore => "SUM_STORE",
            Site::MaxLoad => "MAX_LOAD",
            Site::MaxStore => "MAX_STORE",
        }
    }

    pub fn space(self) -> Space {
        match self {
            Site::Range0Start => Space::Tables,
            Site::Range0End => Space::Tables,
            Site::Range1Start => Space::Tables,
            Site::Range1End => Space::Tables,
            Site::Span0Start => Space::Tables,
            Site::Span1Start => Space::Tables,
            Site::Span0End => Space::Tables,
            Site::Span1End => Space::Tables,
            Site::ScanVoxel => Space::Tables,
            Site::ScanNormal => Space::Normals,
            Site::TrimPos => Space::Stack,
            Site::AheadVoxel => Space::Tables,
            Site::AheadRank => Space::Ranks,
            Site::PopRank => Space::Stack,
            Site::PushPos => Space::Stack,
            Site::PushRank => Space::Stack,
            Site::Voxel => Space::Tables,
            Site::Rank => Space::Ranks,
            Site::NormalX => Space::Normals,
            Site::NormalY => Space::Normals,
            Site::NormalZ => Space::Normals,
            Site::WindowVoxel => Space::Tables,
            Site::WindowRank => Space::Ranks,
            Site::Offset0Ahead => Space::Tables,
            Site::Offset0Here => Space::Tables,
            Site::Offset1Ahead => Space::Tables,
            Site::Offset1Here => Space::Tables,
            Site::StepX => Space::Tables,
            Site::StepY => Space::Tables,
            Site::StepZ => Space::Tables,
            Site::ScanRank => Space::Stack,
            Site::ScanPos => Space::Stack,
            Site::SumLoad => Space::Sums,
            Site::SumStore => Space::Sums,
            Site::MaxLoad => Space::Sums,
            Site::MaxStore => Space::Sums,
        }
    }

    pub fn is_store(self) -> bool {
        matches!(
            self,
            Site::PushPos | Site::PushRank | Site::SumStore | Site::MaxStore
        )
    }
}

/// Words of `Overflow.trace`: count, Σ index and Σ hash per site, padded to an even number so
/// the overflow entries after it keep their 8-byte alignment.
pub const TRACE_WORDS: usize = (3 * Site::ALL.len()).next_multiple_of(2);

/// Constants the kernels share with the host, written into every kernel from the Rust values so
/// they cannot drift (`tests/gpu_layout.rs` reads them back out of naga's module).
pub fn constants() -> String {
    format!(
        "// Generated by src/gpu/layout.rs from the host's constants.\n\
         const FIXED_ONE: i32 = {};\n\
         const SKIP_NORMAL_ABOVE: f32 = {:?};\n\
         const OPAQUE: f32 = {:?};\n",
        crate::heuristic::ONE,
        crate::field::SKIP_NORMAL_ABOVE,
        crate::render::OPAQUE,
    ) + &site_constants()
}

/// `const SITE_NAME: u32 = i;` for every [`Site`], and `TRACE_WORDS`.
fn site_constants() -> String {
    let mut code = format!("const TRACE_WORDS: u32 = {TRACE_WORDS}u;\n");
    for (i, site) in Site::ALL.iter().enumerate() {
        code += &format!("const SITE_{}: u32 = {i}u;\n", site.name());
    }
    code
}

/// The WGSL source of a kernel: the generated constants and the shared structs prepended (one
/// include step, no copies), its ring depth and, for the sweep, the bindings and accessors of
/// `chunks` per-voxel chunks substituted.
pub fn shader_source(kernel: Kernel, depth: u32, chunks: u32) -> String {
    let shared = include_str!("../../shaders/shared/params.wgsl");
    // The sweep kernels share the walk (and its bindings and chunk accessors).
    let walk = match kernel {
        Kernel::Sweep | Kernel::Lockstep => include_str!("../../shaders/shared/walk.wgsl"),
        _ => "",
    };
    format!("{}{shared}\n{walk}\n{}", constants(), kernel.body())
        .replace("{{DEPTH}}", &depth.to_string())
        .replace("{{CHUNKS}}", &chunk_code(chunks))
}

/// Bindings ranks_c, normals_c, accum_c for each chunk, and accessors that pick the chunk by a
/// switch (WGSL cannot index bindings).
fn chunk_code(chunks: u32) -> String {
    let mut code = String::new();
    let (mut rank, mut normal) = (String::new(), String::new());
    let (mut accumulate, mut accumulate2) = (String::new(), String::new());
    for c in 0..chunks {
        let b = CHUNK_BINDING + 3 * c;
        code += &format!(
            "@group(0) @binding({b}) var<storage, read> ranks_{c}: array<u32>;\n\
             @group(0) @binding({}) var<storage, read> normals_{c}: array<f32>;\n\
             @group(0) @binding({}) var<storage, read_write> accum_{c}: array<vec2<f32>>;\n",
            b + 1,
            b + 2
        );
        rank += &format!("        case {c}u: {{ return ranks_{c}[i]; }}\n");
        normal += &format!("        case {c}u: {{ return normals_{c}[i]; }}\n");
        accumulate +=
            &format!("        case {c}u: {{ accum_{c}[i].x += a; accum_{c}[i].y += b; }}\n");
        accumulate2 += &format!("        case {c}u: {{ accum_{c}[i] += ab; }}\n");
    }
    code += &format!(
        "fn chunk_rank(c: u32, i: u32) -> u32 {{\n    switch c {{\n{rank}        default: {{ return 0u; }}\n    }}\n}}\n\
         fn chunk_normal(c: u32, i: u32) -> f32 {{\n    switch c {{\n{normal}        default: {{ return 0.0; }}\n    }}\n}}\n\
         fn chunk_accumulate(c: u32, i: u32, a: f32, b: f32) {{\n    switch c {{\n{accumulate}        default: {{}}\n    }}\n}}\n\
         fn chunk_accumulate2(c: u32, i: u32, ab: vec2<f32>) {{\n    switch c {{\n{accumulate2}        default: {{}}\n    }}\n}}\n"
    );
    code
}
