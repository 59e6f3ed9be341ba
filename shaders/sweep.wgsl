// vicinity.sweep: one invocation per discrete line key of one sweep and one sense, 64 to a
// workgroup; each walks its own line from its own end (shaders/shared/walk.wgsl) with a ring of
// DEPTH stack entries in private memory (on NVIDIA that is local memory: off-chip, cached). With
// FALLBACK = true (vicinity.sweep_fallback) it redoes the walks any sweep kernel's stack could not
// hold, with a stack in `spill`.

override FALLBACK: bool = false;

// The ring's depth, substituted by the host (WGSL private arrays need a constant size).
const DEPTH: u32 = {{DEPTH}}u;

var<private> ring_pos: array<u32, DEPTH>;
var<private> ring_rank: array<u32, DEPTH>;
// Base of this invocation's global stack in `spill` (fallback only).
var<private> spill_base: u32;

// The stack's entry i: a ring slot (i % DEPTH), or the fallback's entry i, the word pair at
// spill_base + 2i of `spill`. Traced by slot (so by entry, whichever invocation walks it).
fn stack_slot(i: u32) -> u32 {
    if FALLBACK {
        return i;
    }
    return i % DEPTH;
}

fn stack_pos(i: u32, site: u32) -> u32 {
    let at = stack_slot(i);
    trace(site, at);
    if FALLBACK {
        return spill[spill_base + 2u * at];
    }
    return ring_pos[at];
}

fn stack_rank(i: u32, site: u32) -> u32 {
    let at = stack_slot(i);
    trace(site, at);
    if FALLBACK {
        return spill[spill_base + 2u * at + 1u];
    }
    return ring_rank[at];
}

fn stack_set(i: u32, pos: u32, rank: u32) {
    let at = stack_slot(i);
    trace(SITE_PUSH_POS, at);
    trace(SITE_PUSH_RANK, at);
    if FALLBACK {
        spill[spill_base + 2u * at] = pos;
        spill[spill_base + 2u * at + 1u] = rank;
    } else {
        ring_pos[at] = pos;
        ring_rank[at] = rank;
    }
}

fn stack_full(entries: u32) -> bool {
    return !FALLBACK && entries == DEPTH;
}

// Walks one sense of a line, writing positions p ≤ limit. Returns the position at which the ring
// overflowed (nothing at or below it written), −1 when done, or EXHAUSTED.
fn walk(l: Line, reverse: bool, limit: i32) -> i32 {
    var w: Walk;
    let range = walk_range(l, reverse, &w);
    if range != 1 {
        return range;
    }
    for (var pi = i32(w.p_hi); pi >= i32(w.p_lo); pi--) {
        if !spend(LOOPS_PER_STEP) {
            return EXHAUSTED;
        }
        trace_at(2u, w.p_hi - u32(pi));
        let at = walk_step(l, reverse, limit, u32(pi), &w);
        if at != -1 {
            return at;
        }
    }
    return -1;
}

@compute @workgroup_size(64)
fn sweep(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let threads = groups.x * 64u;
    let id = gid.y * threads + gid.x;
    budget = g.loop_budget;
    if FALLBACK {
        // Grid-stride over the walks that overflowed their ring.
        spill_base = id * 2u * g.fallback_depth;
        let count = min(atomicLoad(&overflow.count), overflow.capacity);
        for (var e = id; e < count; e += g.fallback_threads) {
            if !spend(1u) {
                atomicAdd(&overflow.exhausted, 1u);
                return;
            }
            let entry = overflow.entries[e];
            let sense = entry.y & 1u;
            if TRACE {
                trace_walk = 2u * entry.x + sense;
            }
            var l = line_of(entry.x);
            if walk(l, sense == 1u, i32(entry.y >> 2u)) == EXHAUSTED {
                atomicAdd(&overflow.exhausted, 1u);
                return;
            }
            if (entry.y & BOTH_SENSES) != 0u {
                if TRACE {
                    trace_walk = 2u * entry.x + 1u;
                }
                l = line_of(entry.x);
                if walk(l, true, i32(l.len) - 1) == EXHAUSTED {
                    atomicAdd(&overflow.exhausted, 1u);
                    return;
                }
            }
        }
        return;
    }
    if id >= s.line_count {
        return;
    }
    if TRACE {
        trace_walk = 2u * id + s.sense;
    }
    let l = line_of(id);
    if l.len == 0u {
        return;
    }
    let at = walk(l, s.sense == 1u, i32(l.len) - 1);
    if at >= 0 {
        record_overflow(id, s.sense, at);
    } else if at == EXHAUSTED {
        atomicAdd(&overflow.exhausted, 1u);
    }
}
