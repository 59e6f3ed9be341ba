// Structs shared by the vicinity kernels.
// Keep in sync with `Globals` and `SweepParams` in src/gpu/layout.rs (checked by
// `tests/gpu_layout.rs` against naga's layout of these structs).

// Per run.
struct Globals {
    voxel_count: u32,
    // 1: all-or-nothing occlusion, 0: partial.
    binary: u32,
    // 1: step heuristic on.
    heuristic: u32,
    // Fixed-point tangent threshold (src/heuristic.rs).
    tangent_q: i32,
    // Largest |Δ| in the heuristic tables; each axis's table has 2·max_steps + 1 entries.
    max_steps: u32,
    // Invocations of the fallback kernel (grid-stride over the overflow list).
    fallback_threads: u32,
    // Entries of each fallback invocation's global-memory stack.
    fallback_depth: u32,
    // Voxels per chunk of the per-voxel arrays (all but the last chunk are full).
    chunk_voxels: u32,
    // Where the step-test tables start in `tables`.
    lut_offset: u32,
    // Loop iterations one invocation may run before the walk gives up and reports it: lavapipe
    // ends every loop of an invocation after 65 535 iterations in all, silently; u32::MAX elsewhere.
    loop_budget: u32,
    // Ranks below this neither need light nor block a voxel that does (src/field.rs).
    floor: u32,
}

// Per sweep (one direction pair), at a 256-byte dynamic offset.
struct SweepParams {
    omega_x: f32,
    omega_y: f32,
    omega_z: f32,
    // λ: physical length of one step.
    step: f32,
    radius: f32,
    // R: the largest k with k·λ ≤ r.
    reach: u32,
    // K: heuristic window along this sweep's dominant axis (0 without the heuristic).
    lag: u32,
    axis: u32,
    other0: u32,
    other1: u32,
    key_count0: u32,
    key_count1: u32,
    key_min0: i32,
    key_min1: i32,
    stride0: u32,
    stride1: u32,
    // Where this sweep's base_index, o_0 and o_1 tables start in `tables` (n_a entries each).
    table_offset: u32,
    n_a: u32,
    // Where this sweep's key ranges (start, end pairs) start in `ranges`, per other axis.
    range_offset0: u32,
    range_offset1: u32,
    line_count: u32,
    // 0: walk the lines in the sense of ω, 1: of −ω (the line kernel: one dispatch each, so no
    // two invocations ever add into the same voxel at once, flat voxels being served by both
    // senses; the lockstep kernel reads slot 0 and walks both senses itself).
    sense: u32,
    // Where this sweep's key spans (the t range in the whole grid, which L_max measures to when
    // the walk is cropped to a box) start in `tables`, per other axis.
    span_offset0: u32,
    span_offset1: u32,
    // 1: an x-dominant sweep of the lockstep kernel, its voxel indices those of the y-fastest
    // copy of the per-voxel arrays (y + ny·(x + nx·z)), bound in place of the x-fastest ones.
    transposed: u32,
}

// Texel packing for the 3D texture hand-off (vicinity.texels).
struct TexelParams {
    nx: u32,
    ny: u32,
    nz: u32,
    // Row pitch of the staging buffer in u32 words (a multiple of 64: 256 bytes).
    pitch_words: u32,
    // 1: R16Float (two texels per word), 0: R32Float.
    half: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Per image (render.wgsl). Keep in sync with `RenderParams` in src/render/mod.rs.
struct RenderParams {
    width: u32,
    height: u32,
    // 0: isosurface, 1: volume rendering.
    mode: u32,
    // 0 phong, 1 vicinity, 2 modulated, 3 separate.
    shading: u32,
    nx: u32,
    ny: u32,
    nz: u32,
    max_steps: u32,
    // sx, sy, sz, and the step along a ray.
    spacing: vec4<f32>,
    // (n − 1)·s per axis, and the voxel width w.
    extent: vec4<f32>,
    // Centre of the image plane, and the far end of every ray.
    plane: vec4<f32>,
    // Half the view's width along the image's x axis.
    right: vec4<f32>,
    // Half the view's height along the image's y axis.
    up: vec4<f32>,
    // Unit view direction, and the isovalue scaled to [0, 1].
    forward: vec4<f32>,
    // Unit direction towards the light, and the specular exponent.
    light: vec4<f32>,
    // k_e, k_d, k_s, and the bisection steps refining a crossing.
    coeffs: vec4<f32>,
    background: vec4<f32>,
    surface: vec4<f32>,
}
