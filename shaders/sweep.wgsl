// vicinity.sweep: one invocation per discrete line of one sweep (§3.3.2); the CPU mirror is
// `sweep_line` in src/cpu/sweep.rs, which documents the walk. Each invocation walks its line in
// both senses with a fixed-depth stack (a ring of DEPTH entries in private memory) and adds
// L·cosθ and L_max·cosθ of every voxel it serves into `accum`.
//
// Exactness when the ring is too small: the stack holds only entries within r, so a full ring
// with every entry still in reach is the one case where an entry would be lost. The walk then
// stops before writing anything wrong, and records (line, sense, position) in `overflow`; the
// same shader compiled with FALLBACK = true (vicinity.sweep_fallback) redoes those walks with a
// global-memory stack deep enough for any line, writing only the positions the first walk did not.

override FALLBACK: bool = false;
// Ranks packed two per u32 (at most 65 536 distinct values).
override PACKED: bool = false;
// The ring's depth, substituted by the host (WGSL private arrays need a constant size).
const DEPTH: u32 = {{DEPTH}}u;

struct Overflow {
    count: atomic<u32>,
    total: atomic<u32>,
    capacity: u32,
    _pad: u32,
    // (line, sense | first unwritten position << 1)
    entries: array<vec2<u32>>,
}

@group(0) @binding(0) var<uniform> g: Globals;
@group(0) @binding(1) var<uniform> s: SweepParams;
@group(0) @binding(2) var<storage, read> ranks: array<u32>;
@group(0) @binding(3) var<storage, read> normals: array<f32>;
@group(0) @binding(4) var<storage, read> tables: array<i32>;
@group(0) @binding(5) var<storage, read> ranges: array<u32>;
@group(0) @binding(6) var<storage, read> lut: array<i32>;
@group(0) @binding(7) var<storage, read_write> accum: array<f32>;
@group(0) @binding(8) var<storage, read_write> overflow: Overflow;
@group(0) @binding(9) var<storage, read_write> spill: array<u32>;

var<private> ring_pos: array<u32, DEPTH>;
var<private> ring_rank: array<u32, DEPTH>;
// Base of this invocation's global stack in `spill` (fallback only).
var<private> spill_base: u32;

fn stack_pos(i: u32) -> u32 {
    if FALLBACK {
        return spill[spill_base + 2u * i];
    }
    return ring_pos[i % DEPTH];
}

fn stack_rank(i: u32) -> u32 {
    if FALLBACK {
        return spill[spill_base + 2u * i + 1u];
    }
    return ring_rank[i % DEPTH];
}

fn stack_set(i: u32, pos: u32, rank: u32) {
    if FALLBACK {
        spill[spill_base + 2u * i] = pos;
        spill[spill_base + 2u * i + 1u] = rank;
    } else {
        ring_pos[i % DEPTH] = pos;
        ring_rank[i % DEPTH] = rank;
    }
}

fn rank_of(idx: u32) -> u32 {
    if PACKED {
        return (ranks[idx >> 1u] >> ((idx & 1u) * 16u)) & 0xFFFFu;
    }
    return ranks[idx];
}

fn normal_of(idx: u32) -> vec3<f32> {
    return vec3<f32>(normals[3u * idx], normals[3u * idx + 1u], normals[3u * idx + 2u]);
}

struct Line {
    start: u32,
    len: u32,
    shift: i32,
}

fn line_of(id: u32) -> Line {
    let i0 = id % s.key_count0;
    let i1 = id / s.key_count0;
    let r0 = vec2<u32>(ranges[s.range_offset0 + 2u * i0], ranges[s.range_offset0 + 2u * i0 + 1u]);
    let r1 = vec2<u32>(ranges[s.range_offset1 + 2u * i1], ranges[s.range_offset1 + 2u * i1 + 1u]);
    let start = max(r0.x, r1.x);
    let end = min(r0.y, r1.y);
    let shift = (s.key_min0 + i32(i0)) * i32(s.stride0) + (s.key_min1 + i32(i1)) * i32(s.stride1);
    return Line(start, select(0u, end - start, end > start), shift);
}

// Linear voxel index of line position j (t = start + j).
fn voxel(l: Line, j: u32) -> u32 {
    return u32(tables[s.table_offset + l.start + j] + l.shift);
}

// Voxel displacement (x, y, z) from line position ju to jv.
fn displacement(l: Line, ju: u32, jv: u32) -> vec3<i32> {
    let tu = s.table_offset + l.start + ju;
    let tv = s.table_offset + l.start + jv;
    var d = vec3<i32>(0, 0, 0);
    d[s.axis] = i32(jv) - i32(ju);
    d[s.other0] = tables[tv + s.n_a] - tables[tu + s.n_a];
    d[s.other1] = tables[tv + 2u * s.n_a] - tables[tu + 2u * s.n_a];
    return d;
}

// The integer step test of src/heuristic.rs.
fn excused(nq: vec3<i32>, d: vec3<i32>) -> bool {
    let m = i32(g.max_steps);
    if any(abs(d) > vec3<i32>(m)) {
        return false;
    }
    let w = 2 * m + 1;
    let q = vec3<i32>(lut[d.x + m], lut[w + d.y + m], lut[2 * w + d.z + m]);
    if dot(q, q) > FIXED_ONE * FIXED_ONE {
        return false;
    }
    return abs(dot(nq, q)) <= g.tangent_q;
}

// Walks one sense of a line (reverse: −ω), writing positions p ≤ limit. Returns the position at
// which the ring overflowed (nothing at or below it written), or −1.
fn walk(l: Line, reverse: bool, limit: i32) -> i32 {
    let m = l.len;
    let omega = vec3<f32>(s.omega_x, s.omega_y, s.omega_z);
    let sense = select(1.0, -1.0, reverse);
    let window = min(s.lag, s.reach);
    var bottom = 0u;
    var top = 0u;
    for (var pi = i32(m) - 1; pi >= 0; pi--) {
        let p = u32(pi);
        // Drop entries beyond r: they can only answer "unblocked within r".
        while bottom < top && stack_pos(bottom) > p + s.reach {
            bottom++;
        }
        // The stack covers the suffix starting lag + 1 voxels ahead of p.
        let q = p + s.lag + 1u;
        if q < m {
            let rq = rank_of(voxel(l, select(q, m - 1u - q, reverse)));
            while top > bottom && stack_rank(top - 1u) <= rq {
                top--;
            }
            if q > p + s.reach {
                bottom = top;
            } else {
                if !FALLBACK && top - bottom == DEPTH {
                    return pi;
                }
                stack_set(top, q, rq);
                top++;
            }
        }
        if pi > limit {
            continue;
        }
        let j = select(p, m - 1u - p, reverse);
        let idx = voxel(l, j);
        let n = normal_of(idx);
        let flat = all(n == vec3<f32>(0.0));
        let weight = select(sense * dot(n, omega), 1.0, flat);
        if weight <= 0.0 {
            continue;
        }
        let ru = rank_of(idx);
        let ahead = m - 1u - p;
        let nq = vec3<i32>(round(n * f32(FIXED_ONE)));
        var blocker = 0u;
        for (var k = 1u; k <= min(window, ahead); k++) {
            let jv = select(p + k, m - 1u - (p + k), reverse);
            if rank_of(voxel(l, jv)) < ru {
                continue;
            }
            if g.heuristic == 1u && !flat && excused(nq, displacement(l, j, jv)) {
                continue;
            }
            blocker = k;
            break;
        }
        if blocker == 0u {
            for (var i = top; i > bottom; i--) {
                if stack_rank(i - 1u) >= ru {
                    blocker = stack_pos(i - 1u) - p;
                    break;
                }
            }
        }
        var light: f32;
        var light_max: f32;
        if g.binary == 1u {
            light = select(1.0, 0.0, blocker != 0u);
            light_max = 1.0;
        } else {
            light_max = min(s.radius, f32(ahead) * s.step);
            light = select(light_max, f32(blocker) * s.step, blocker != 0u);
        }
        accum[2u * idx] += light * weight;
        accum[2u * idx + 1u] += light_max * weight;
    }
    return -1;
}

fn record_overflow(line: u32, sense: u32, at: i32) {
    atomicAdd(&overflow.total, 1u);
    let slot = atomicAdd(&overflow.count, 1u);
    if slot < overflow.capacity {
        overflow.entries[slot] = vec2<u32>(line, sense | (u32(at) << 1u));
    }
}

@compute @workgroup_size(64)
fn sweep(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let threads = groups.x * 64u;
    let id = gid.y * threads + gid.x;
    if FALLBACK {
        // Grid-stride over the walks that overflowed their ring.
        spill_base = id * 2u * g.fallback_depth;
        let count = min(atomicLoad(&overflow.count), overflow.capacity);
        for (var e = id; e < count; e += g.fallback_threads) {
            let entry = overflow.entries[e];
            let l = line_of(entry.x);
            walk(l, (entry.y & 1u) == 1u, i32(entry.y >> 1u));
        }
        return;
    }
    if id >= s.line_count {
        return;
    }
    let l = line_of(id);
    if l.len == 0u {
        return;
    }
    let forward = walk(l, false, i32(l.len) - 1);
    if forward >= 0 {
        record_overflow(id, 0u, forward);
    }
    let backward = walk(l, true, i32(l.len) - 1);
    if backward >= 0 {
        record_overflow(id, 1u, backward);
    }
}
