// vicinity.lockstep: the GPU form of the CPU's lockstep walk. A workgroup of LANES invocations
// takes LANES consecutive line keys of one sweep, the first key varying fastest, so in
// sweeps not dominant along x neighbouring lanes hold neighbouring voxels of the grid. Every lane
// walks its own line (shaders/shared/walk.wgsl) but all step through the same t together: at a
// step the lanes read the same line-table entries and neighbouring ranks, normals and sums.
// Lanes outside their walk idle. One invocation walks its line in both senses, one after the
// other (a voxel's sums are only ever added to by its own line's invocation), or with
// BOTH = false the slot's sense only. The stack lives in
// workgroup memory, [slot][lane].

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

// Both senses in one invocation (one pass per sweep), or only the slot's `s.sense` (a pass per
// sense; see `GpuOptions::senses_together`).
override BOTH: bool = true;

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
    // A walk whose stack overflowed in the sense of ω leaves its line to the fallback for both
    // senses (an entry marked BOTH_SENSES), so no two invocations of the fallback's one dispatch
    // add into the same voxel (flat voxels are lit from both senses).
    var handed_over = false;
    var spent = false;
    for (var k = 0u; k < select(1u, 2u, BOTH); k++) {
        let sense = select(s.sense, k, BOTH);
        let reverse = sense == 1u;
        if local == 0u {
            atomicStore(&first_step, 0u);
            atomicStore(&last_step_not, 0u);
        }
        workgroupBarrier();
        var l: Line;
        var w: Walk;
        var walking = false;
        // The lane's steps c_hi down to c_lo (its walk positions p_hi down to p_lo).
        var c_hi = 0u;
        var c_lo = 0u;
        if id < s.line_count && !handed_over && !spent {
            if TRACE {
                trace_walk = 2u * id + sense;
            }
            l = line_of(id);
            if l.len > 0u {
                let range = walk_range(l, reverse, &w);
                if range == EXHAUSTED {
                    atomicAdd(&overflow.exhausted, 1u);
                    spent = true;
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
        let c_last = ~atomicLoad(&last_step_not);
        // Every lane has read the step range before lane 0 clears it for the next sense.
        workgroupBarrier();
        // first == 0: no lane walks in this sense.
        let c_first = first - 1u;
        for (var n = 0u; first != 0u && n <= c_first - c_last; n++) {
            if !spend(LOOPS_PER_STEP) {
                if walking {
                    atomicAdd(&overflow.exhausted, 1u);
                }
                spent = true;
                break;
            }
            let c = c_first - n;
            if walking && c <= c_hi && c >= c_lo {
                trace_at(2u, n);
                let p = w.p_hi - (c_hi - c);
                let at = walk_step(l, reverse, i32(l.len) - 1, p, &w);
                if at >= 0 {
                    record_overflow(id, sense | select(0u, BOTH_SENSES, BOTH && !reverse), at);
                    handed_over = true;
                    walking = false;
                } else if at == EXHAUSTED {
                    atomicAdd(&overflow.exhausted, 1u);
                    spent = true;
                    walking = false;
                }
            }
        }
    }
}
