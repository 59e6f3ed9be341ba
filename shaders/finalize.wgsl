// vicinity.finalize: Ẽ = Σ L·c / Σ L_max·c per voxel, 1 where the denominator is 0 (SPEC Eq. 1).
// The CPU mirror is `cpu::finalize`. Dispatched once per chunk of the per-voxel arrays.

@group(0) @binding(0) var<uniform> g: Globals;
@group(0) @binding(1) var<storage, read> accum: array<f32>;
@group(0) @binding(2) var<storage, read_write> light: array<f32>;

@compute @workgroup_size(64)
fn finalize(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.y * groups.x * 64u + gid.x;
    if i >= arrayLength(&light) {
        return;
    }
    let num = accum[2u * i];
    let den = accum[2u * i + 1u];
    light[i] = select(1.0, clamp(num / den, 0.0, 1.0), den > 0.0);
}
