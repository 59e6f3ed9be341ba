// vicinity.stream: the memory traffic a sweep cannot avoid, as one coalesced pass: every voxel's
// rank (two a word) and normal read, its two sums read and written. `vicinity gpu-bench` times
// it beside the sweep kernel to say what fraction of the device's streaming rate a sweep reaches.
// The CPU mirror is `bench::streaming_seconds`.

@group(0) @binding(0) var<storage, read> ranks: array<u32>;
@group(0) @binding(1) var<storage, read> normals: array<f32>;
@group(0) @binding(2) var<storage, read_write> sums: array<vec2<f32>>;

@compute @workgroup_size(64)
fn stream(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.y * groups.x * 64u + gid.x;
    if i >= arrayLength(&sums) {
        return;
    }
    let rank = (ranks[i >> 1u] >> ((i & 1u) * 16u)) & 0xFFFFu;
    let n = vec3<f32>(normals[3u * i], normals[3u * i + 1u], normals[3u * i + 2u]);
    sums[i] += vec2<f32>(f32(rank & 1u) * n.x, n.y + n.z);
}
