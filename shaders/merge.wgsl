// vicinity.merge: adds the sums that the lockstep kernel's x-dominant sweeps gathered in the
// y-fastest copy of a chunk (accum_t, index y + ny·(x + nx·z)) into the chunk's x-fastest sums,
// voxel by voxel; one dispatch per chunk, after the last sweep. The CPU mirror is the y-first
// copy's merge in src/cpu/sums.rs.

// (nx, ny, 0, 0)
@group(0) @binding(0) var<uniform> dims: vec4<u32>;
@group(0) @binding(1) var<storage, read> accum_t: array<vec2<f32>>;
@group(0) @binding(2) var<storage, read_write> accum: array<vec2<f32>>;

@compute @workgroup_size(64)
fn merge(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.y * groups.x * 64u + gid.x;
    if i >= arrayLength(&accum) {
        return;
    }
    let nx = dims.x;
    let ny = dims.y;
    let x = i % nx;
    let y = (i / nx) % ny;
    let z = i / (nx * ny);
    accum[i] += accum_t[y + ny * (x + nx * z)];
}
