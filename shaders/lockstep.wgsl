// vicinity.lockstep: the GPU form of the CPU's lockstep walk. A workgroup of LANES invocations
// takes LANES consecutive line keys of one sweep and sense, the first key varying fastest, so in
// sweeps not dominant along x neighbouring lanes hold neighbouring voxels of the grid. Every lane
// walks its own line (shaders/shared/walk.wgsl) but all step through the same t together: at a
// step the lanes read the same line-table entries and neighbouring ranks, normals and sums.
// Lanes outside their walk idle. The stack lives in workgroup memory, [slot][lane].

const LANES: u32 = 32u;

// The ring's depth, substituted by the host (sized to the workgroup storage the device grants).
const DEPTH: u32 = {{DEPTH}}u;

var<workgroup> stack_pos_wg: array<u32, DEPTH * LANES>;
var<workgroup> stack_rank_wg: array<u32, DEPTH * LANES>;
// The workgroup's first step (largest c + 1) and ¬(last step): see `lockstep`.
var<workgroup> first_step: atomic<u32>;
var<workgroup> last_step_not: atomic<u32>;
var<private> lane: u32;

// Traced by ring slot, as the line kernel's ring.
fn stack_pos(i: u32, site: u32) -> u32 {
    let at = i % DEPTH;
    trace(site, at);
    return stack_pos_wg[at * LANES + lane];
}

fn stack_rank(i: u32, site: u32) -> u32 {
    let at = i % DEPTH;
    trace(site, at);
    return stack_rank_wg[at * LANES + lane];
}

fn stack_set(i: u32, pos: u32, rank: u32) {
    let at = i % DEPTH;
    trace(SITE_PUSH_POS, at);
    trace(SITE_PUSH_RANK, at);
    stack_pos_wg[at * LANES + lane] = pos;
    stack_rank_wg[at * LANES + lane] = rank;
}

fn stack_full(entries: u32) -> bool {
    return entries == DEPTH;
}

// Steps are numbered by c, which falls by one per step in both senses: t in the sense of ω
// (walks go from the line's far end down), REVERSED − t against it.
const REVERSED: u32 = 0x40000000u;

@compute @workgroup_size(32)
fn lockstep(
    @builtin(local_invocation_index) local: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) groups: vec3<u32>,
) {
    lane = local;
    let id = (wid.y * groups.x + wid.x) * LANES + local;
    budget = g.loop_budget;
    let reverse = s.sense == 1u;
    var l: Line;
    var w: Walk;
    var walking = false;
    // The lane's steps c_hi down to c_lo (its walk positions p_hi down to p_lo).
    var c_hi = 0u;
    var c_lo = 0u;
    if id < s.line_count {
        if TRACE {
            trace_walk = 2u * id + s.sense;
        }
        l = line_of(id);
        if l.len > 0u {
            let range = walk_range(l, reverse, &w);
            if range == EXHAUSTED {
                atomicAdd(&overflow.exhausted, 1u);
            }
            walking = range == 1;
        }
    }
    if walking {
        if reverse {
            // t = start + m − 1 − p.
            c_hi = REVERSED - (l.start + l.len - 1u - w.p_hi);
            c_lo = REVERSED - (l.start + l.len - 1u - w.p_lo);
        } else {
            c_hi = l.start + w.p_hi;
            c_lo = l.start + w.p_lo;
        }
        atomicMax(&first_step, c_hi + 1u);
        atomicMax(&last_step_not, ~c_lo);
    }
    workgroupBarrier();
    let first = atomicLoad(&first_step);
    if first == 0u {
        return;
    }
    let c_first = first - 1u;
    let c_last = ~atomicLoad(&last_step_not);
    for (var n = 0u; n <= c_first - c_last; n++) {
        if !spend(LOOPS_PER_STEP) {
            if walking {
                atomicAdd(&overflow.exhausted, 1u);
            }
            return;
        }
        let c = c_first - n;
        if walking && c <= c_hi && c >= c_lo {
            trace_at(2u, n);
            let p = w.p_hi - (c_hi - c);
            let at = walk_step(l, reverse, i32(l.len) - 1, p, &w);
            if at >= 0 {
                record_overflow(id, s.sense, at);
                walking = false;
            } else if at == EXHAUSTED {
                atomicAdd(&overflow.exhausted, 1u);
                walking = false;
            }
        }
    }
}
