//! The trace model of the sweep kernel: what `shaders/sweep.wgsl` asks of memory, derived from
//! the line tables, the data and the kernel's control flow, with no GPU.
//!
//! [`Model`] walks every line exactly as an invocation of the kernel does, over the same tables
//! ([`SweepTables`], the buffer the host uploads), and reports every access the kernel makes at
//! each of its [`Site`]s: the index it touches, and where in the invocation it happens (the walk,
//! the step of the loop, the pass of an inner loop). Two views of that stream:
//!
//! - [`model_counts`]: per site, the number of accesses, Σ index and Σ of a hash of (index, walk,
//!   step, pass), wrapping. The kernel compiled with `TRACE` counts the same three numbers itself
//!   ([`kernel_counts`]); `tests/gpu_trace.rs` asserts they are equal on lavapipe, so a kernel
//!   change that moves, adds or drops an access fails until the model follows it.
//! - [`trace_sweeps`]: the SIMT view. 32 consecutive invocations form a warp and execute a site
//!   together at the same step and pass (lanes outside their line are masked); the distinct
//!   32-byte sectors that one such request touches are what the memory system must fetch. That
//!   gives, exactly under this grouping, requested sectors per site and per sweep, bytes per
//!   voxel and sweep, memory instructions and lane utilisation. A DRAM figure on top of it is an
//!   **estimate** (see [`SweepTrace::dram_bytes`]).
//!
//! What the grouping assumes: warps of 32 (NVIDIA; AMD's wave64 would merge pairs), lanes that
//! reconverge after every loop (the pass numbers line up), and, for the ring in private memory,
//! NVIDIA's local-memory layout (word w of lane l at (w·32 + l)·4 in the warp's block). Fallback
//! walks are assigned to invocations in line order (on the device the order of the overflow list
//! is that of the atomics).

use std::sync::atomic::{AtomicU64, Ordering};

use glam::DVec3;
use rayon::prelude::*;

use super::layout::{Site, Space, SweepParams};
use super::sweep::{ring_depth, GpuOptions, HostCounts, SweepKernel, SweepTables};
use crate::directions::DirectionSet;
use crate::field::{Field, Ranks, SKIP_NORMAL_ABOVE};
use crate::heuristic::ONE as FIXED_ONE;
use crate::params::Resolved;

/// The workgroup storage the model assumes the device grants (lavapipe's; an H100 grants more,
/// and both size the lockstep stack at [`super::MAX_RING_DEPTH`]).
pub const WORKGROUP_STORAGE: u32 = 32 * 1024;

/// `REVERSED` of shaders/lockstep.wgsl: steps against ω are numbered REVERSED − t.
const REVERSED: i64 = 0x4000_0000;

/// Bytes of one memory sector.
pub const SECTOR: u64 = 32;
/// Lanes of one warp.
pub const WARP: usize = 32;

/// Per [`Site`] (in [`Site::ALL`] order): accesses, Σ index and Σ hash, all wrapping u32, as the
/// kernel's `TRACE` counters hold them.
pub type SiteCounts = Vec<[u32; 3]>;

/// The per-site counters of the kernel itself: the run with `TRACE` on, read back.
pub fn kernel_counts(
    gpu: &super::Gpu,
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
) -> crate::Result<SiteCounts> {
    let options = GpuOptions {
        trace: true,
        ..options
    };
    after_run(gpu, field, directions, resolved, options, |sweeps| {
        sweeps.trace_counts(gpu)
    })
}

/// What the host recorded and waited for in a real run of the sweep kernel.
pub fn host_measured(
    gpu: &super::Gpu,
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
) -> crate::Result<HostCounts> {
    after_run(gpu, field, directions, resolved, options, |sweeps| {
        Ok(sweeps.host.get())
    })
}

/// A real run of the sweeps, then `then` on them.
fn after_run<T>(
    gpu: &super::Gpu,
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
    then: impl FnOnce(&super::sweep::Sweeps) -> crate::Result<T>,
) -> crate::Result<T> {
    let mut quiet = |_, _| {};
    super::run_sweeps(
        gpu,
        field,
        directions,
        resolved,
        options,
        (None, &mut quiet),
        |s, _| then(s),
    )
}

/// The model's per-site counters for the same run (same ring depth rule as the host's).
pub fn model_counts(
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
) -> SiteCounts {
    let model = Model::new(field, directions, resolved, options);
    let mut counts = vec![[0u32; 3]; Site::ALL.len()];
    let mut sink = |a: Access| {
        let c = &mut counts[a.site as usize];
        c[0] = c[0].wrapping_add(1);
        c[1] = c[1].wrapping_add(a.index);
        c[2] = c[2].wrapping_add(a.hash());
    };
    for sweep in 0..model.tables.sweeps.len() {
        let params = [0, 1].map(|sense| model.params(sweep, sense));
        let mut entries = Vec::new();
        let lines: Vec<u32> = (0..params[0].line_count).collect();
        for group in lines.chunks(WARP) {
            let group = model.group_senses(&params, &[0, 1], group, &mut |_, _, a| sink(a));
            entries.extend(group.entries);
        }
        for e in entries {
            model.fallback_entry(&params, e, &mut sink);
        }
    }
    counts
}

/// What [`Model::group_senses`] gives: the fallback's entries, Σ of every lane's steps and Σ
/// of the group's steps, over the senses walked.
#[derive(Debug, Default)]
pub struct GroupSenses {
    pub entries: Vec<Entry>,
    pub lane_steps: u64,
    pub warp_steps: u64,
}

/// An entry of the fallback's list: the rest of line `id` in `sense`, from position `at` down;
/// with `both` (the lockstep kernel hands a line over for both senses when its walk along ω
/// overflowed) then the whole walk against ω.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Entry {
    pub id: u32,
    pub sense: u32,
    pub at: u32,
    pub both: bool,
}

/// One access of the kernel: the site, the index it touches (see [`Space`]) and where the
/// invocation is.
#[derive(Debug, Clone, Copy)]
pub struct Access {
    pub site: Site,
    pub index: u32,
    /// line · 2 + sense.
    pub walk: u32,
    /// phase << 24 | step: phase 0 the line's tables, 1 the needed-voxel scan, 2 the walk.
    pub time: u32,
    /// Pass of the inner loop (0 outside one).
    pub pass: u32,
}

impl Access {
    /// The kernel's `mix32(index ^ mix32(walk ^ mix32(time ^ pass · φ)))`.
    pub fn hash(&self) -> u32 {
        mix32(
            self.index ^ mix32(self.walk ^ mix32(self.time ^ self.pass.wrapping_mul(0x9e37_79b9))),
        )
    }
}

fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

/// The kernel's view of one run: the uploaded tables, the per-voxel data and the pipeline's
/// choices.
pub struct Model<'a> {
    tables: SweepTables,
    ranks: &'a Ranks,
    normals: &'a [[f32; 3]],
    floor: u32,
    heuristic: bool,
    subset: bool,
    packed: bool,
    tangent_q: i32,
    max_steps: i32,
    /// The ring's depth (the kernel's DEPTH).
    pub depth: u32,
    pub kernel: SweepKernel,
    /// The lockstep kernel walks both senses in one invocation (as on hardware, unless the
    /// options say otherwise: [`GpuOptions::both_senses`]).
    pub both: bool,
    /// The longest line: entries of each fallback invocation's stack.
    max_len: u64,
    dims: [usize; 3],
}

/// A line as `line_of` returns it.
#[derive(Debug, Clone, Copy)]
struct Line {
    start: u32,
    len: u32,
    shift: i32,
}

impl Line {
    const EMPTY: Line = Line {
        start: 0,
        len: 0,
        shift: 0,
    };
}

/// The walk's place, as the kernel's trace_* privates hold it.
struct Cursor<'s, S> {
    sink: &'s mut S,
    walk: u32,
    time: u32,
    pass: u32,
    /// Steps of the walk so far.
    steps: u64,
    /// Added to the walk's steps: where this lane's walk starts in its workgroup's common steps
    /// (the lockstep kernel; 0 in the line kernel).
    offset: u32,
}

impl<S: FnMut(Access)> Cursor<'_, S> {
    fn new(sink: &mut S, walk: u32) -> Cursor<'_, S> {
        Cursor {
            sink,
            walk,
            time: 0,
            pass: 0,
            steps: 0,
            offset: 0,
        }
    }

    fn at(&mut self, phase: u32, step: u32) {
        let step = if phase == 2 { step + self.offset } else { step };
        self.time = (phase << 24) | step;
        self.pass = 0;
        self.steps += (phase == 2) as u64;
    }

    fn trace(&mut self, site: Site, index: u32) {
        (self.sink)(Access {
            site,
            index,
            walk: self.walk,
            time: self.time,
            pass: self.pass,
        });
    }
}

impl<'a> Model<'a> {
    pub fn new(
        field: &'a Field,
        directions: &DirectionSet,
        resolved: &Resolved,
        options: GpuOptions,
    ) -> Model<'a> {
        let tables = SweepTables::build(
            field,
            directions,
            resolved,
            options.kernel == SweepKernel::Lockstep,
        );
        let depth = ring_depth(
            options.kernel,
            tables.needed_depth,
            options.ring_depth,
            WORKGROUP_STORAGE,
        );
        let step_test = resolved.step_test.as_ref();
        Model {
            ranks: &field.ranks,
            normals: &field.normals,
            floor: field.floor,
            heuristic: step_test.is_some(),
            subset: field.needed.is_some(),
            packed: !matches!(field.ranks, Ranks::U32(_)),
            tangent_q: step_test.map_or(0, |t| t.tangent),
            max_steps: step_test.map_or(0, |t| t.max_steps as i32),
            depth,
            kernel: options.kernel,
            both: options.both_senses(false),
            max_len: field.dims.iter().copied().max().unwrap_or(1) as u64,
            dims: field.dims,
            tables,
        }
    }

    /// Sweeps of the run (direction pairs).
    pub fn sweeps(&self) -> usize {
        self.tables.sweeps.len()
    }

    /// Sweeps whose walks can overflow the ring: the host records a fallback only for them.
    pub fn fallback_sweeps(&self) -> usize {
        self.tables
            .live_bound
            .iter()
            .filter(|&&l| l > self.depth)
            .count()
    }

    /// What the host records and waits for in the run this model is of (the ring depth rule as
    /// the host's, the adapter a hardware one).
    pub fn host_counts(&self, options: GpuOptions) -> HostCounts {
        super::sweep::host_counts(
            options.passes_per_sweep(false),
            self.sweeps(),
            self.fallback_sweeps(),
        )
    }

    /// The slot of sweep `i` for one sense, as the host writes it.
    pub fn params(&self, i: usize, sense: u32) -> SweepParams {
        SweepParams {
            sense,
            ..self.tables.sweeps[i]
        }
    }

    fn table(&self, at: u32, site: Site, c: &mut Cursor<impl FnMut(Access)>) -> i32 {
        c.trace(site, at);
        self.tables.tables[at as usize]
    }

    /// The voxel (x fastest) at index `idx` of the arrays sweep `s` reads: the y-fastest copy's
    /// y + ny·(x + nx·z) for a transposed sweep.
    fn voxel_at(&self, s: &SweepParams, idx: u32) -> usize {
        let i = idx as usize;
        if s.transposed == 0 {
            return i;
        }
        let [nx, ny, _] = self.dims;
        let (y, x, z) = (i % ny, (i / ny) % nx, i / (nx * ny));
        x + nx * (y + ny * z)
    }

    fn normal(&self, s: &SweepParams, idx: u32) -> [f32; 3] {
        self.normals[self.voxel_at(s, idx)]
    }

    fn rank(
        &self,
        s: &SweepParams,
        idx: u32,
        site: Site,
        c: &mut Cursor<impl FnMut(Access)>,
    ) -> u32 {
        c.trace(site, idx);
        let i = self.voxel_at(s, idx);
        match self.ranks {
            Ranks::U8(r) => r[i] as u32,
            Ranks::U16(r) => r[i] as u32,
            Ranks::U32(r) => r[i],
        }
    }

    fn line_of(&self, s: &SweepParams, id: u32, c: &mut Cursor<impl FnMut(Access)>) -> Line {
        c.at(0, 0);
        let i0 = id % s.key_count0;
        let i1 = id / s.key_count0;
        let r0 = [
            self.table(s.range_offset0 + 2 * i0, Site::Range0Start, c) as u32,
            self.table(s.range_offset0 + 2 * i0 + 1, Site::Range0End, c) as u32,
        ];
        let r1 = [
            self.table(s.range_offset1 + 2 * i1, Site::Range1Start, c) as u32,
            self.table(s.range_offset1 + 2 * i1 + 1, Site::Range1End, c) as u32,
        ];
        let start = r0[0].max(r1[0]);
        let end = r0[1].min(r1[1]);
        let shift = (s.key_min0.wrapping_add(i0 as i32))
            .wrapping_mul(s.stride0 as i32)
            .wrapping_add((s.key_min1.wrapping_add(i1 as i32)).wrapping_mul(s.stride1 as i32));
        // The spans only set L_max; the kernel loads them all the same.
        self.table(s.span_offset0 + 2 * i0, Site::Span0Start, c);
        self.table(s.span_offset1 + 2 * i1, Site::Span1Start, c);
        self.table(s.span_offset0 + 2 * i0 + 1, Site::Span0End, c);
        self.table(s.span_offset1 + 2 * i1 + 1, Site::Span1End, c);
        Line {
            start,
            len: end.saturating_sub(start),
            shift,
        }
    }

    fn voxel(
        &self,
        s: &SweepParams,
        l: Line,
        j: u32,
        site: Site,
        c: &mut Cursor<impl FnMut(Access)>,
    ) -> u32 {
        self.table(s.table_offset + l.start + j, site, c)
            .wrapping_add(l.shift) as u32
    }

    /// The kernel's `excused`, with `displacement` inlined.
    fn excused(
        &self,
        s: &SweepParams,
        l: Line,
        (ju, jv): (u32, u32),
        nq: [i32; 3],
        c: &mut Cursor<impl FnMut(Access)>,
    ) -> bool {
        let tu = s.table_offset + l.start + ju;
        let tv = s.table_offset + l.start + jv;
        let mut d = [0i32; 3];
        d[s.axis as usize] = jv as i32 - ju as i32;
        d[s.other0 as usize] = self.table(tv + s.n_a, Site::Offset0Ahead, c)
            - self.table(tu + s.n_a, Site::Offset0Here, c);
        d[s.other1 as usize] = self.table(tv + 2 * s.n_a, Site::Offset1Ahead, c)
            - self.table(tu + 2 * s.n_a, Site::Offset1Here, c);
        let m = self.max_steps;
        if d.iter().any(|x| x.abs() > m) {
            return false;
        }
        let w = 2 * m + 1;
        let lut = self.tables.lut_offset as i32;
        let q = [
            self.table((lut + d[0] + m) as u32, Site::StepX, c),
            self.table((lut + w + d[1] + m) as u32, Site::StepY, c),
            self.table((lut + 2 * w + d[2] + m) as u32, Site::StepZ, c),
        ];
        let qq = q[0] * q[0] + q[1] * q[1] + q[2] * q[2];
        if qq > FIXED_ONE * FIXED_ONE {
            return false;
        }
        (nq[0] * q[0] + nq[1] * q[1] + nq[2] * q[2]).abs() <= self.tangent_q
    }

    /// The invocations of one workgroup's lines `ids` (at most [`WARP`]) in the run's kernel:
    /// each line's tables and range, then its walk, at the step the kernel takes it (all lanes of
    /// the lockstep kernel step through the same t). `sink` gets (lane, access); the walks whose
    /// stack overflowed go to `overflowed` as (line, position). Returns each lane's steps and the
    /// steps the group as a whole loops.
    ///
    /// Lanes in `skip` (sorted) do nothing: the lockstep kernel's lines handed over to the
    /// fallback in the first sense.
    pub fn group_walks(
        &self,
        s: &SweepParams,
        ids: &[u32],
        skip: &[u32],
        sink: &mut impl FnMut(usize, Access),
        overflowed: &mut Vec<(u32, u32)>,
    ) -> (Vec<u64>, u64) {
        let reverse = s.sense == 1;
        let mut lanes = Vec::with_capacity(ids.len());
        for (lane, &id) in ids.iter().enumerate() {
            if skip.binary_search(&id).is_ok() {
                lanes.push((id, Line::EMPTY, None));
                continue;
            }
            let mut to_lane = |a: Access| sink(lane, a);
            let mut c = Cursor::new(&mut to_lane, 2 * id + s.sense);
            let l = self.line_of(s, id, &mut c);
            let range = if l.len == 0 {
                None
            } else {
                self.range(s, l, &mut c)
            };
            lanes.push((id, l, range));
        }
        // The step number c of walk position p (lockstep.wgsl).
        let step_of = |l: &Line, p: u32| -> i64 {
            if reverse {
                REVERSED - (l.start + l.len - 1 - p) as i64
            } else {
                (l.start + p) as i64
            }
        };
        let walked = lanes.iter().filter_map(|(_, l, r)| r.map(|r| (l, r)));
        let first = walked.clone().map(|(l, r)| step_of(l, r.1)).max();
        let last = walked.map(|(l, r)| step_of(l, r.0)).min();
        let lockstep = self.kernel == SweepKernel::Lockstep;
        let mut steps = vec![0u64; ids.len()];
        for (lane, &(id, l, range)) in lanes.iter().enumerate() {
            let Some(range) = range else { continue };
            let mut to_lane = |a: Access| sink(lane, a);
            let mut c = Cursor::new(&mut to_lane, 2 * id + s.sense);
            if lockstep {
                c.offset = (first.unwrap_or(0) - step_of(&l, range.1)) as u32;
            }
            let mut stack = vec![(0u32, 0u32); self.depth as usize];
            let at = self.walk(
                s,
                l,
                range,
                l.len as i64 - 1,
                Stack::Ring(&mut stack),
                &mut c,
            );
            if let Some(at) = at {
                overflowed.push((id, at));
            }
            steps[lane] = c.steps;
        }
        let group = match (lockstep, first, last) {
            (true, Some(f), Some(l)) => (f - l + 1) as u64,
            _ => steps.iter().copied().max().unwrap_or(0),
        };
        (steps, group)
    }

    /// One workgroup's lines `ids` in `senses` as the run's kernel walks them: in a dispatch
    /// each, or ([`Model::both`]) one sense after the other, a line whose walk along ω
    /// overflowed handed to the fallback for both. `sink` gets (sense, lane, access).
    pub fn group_senses(
        &self,
        params: &[SweepParams; 2],
        senses: &[u32],
        ids: &[u32],
        sink: &mut impl FnMut(u32, usize, Access),
    ) -> GroupSenses {
        let mut out = GroupSenses::default();
        let mut handed = Vec::new();
        for &sense in senses {
            let mut overflowed = Vec::new();
            let (steps, group) = self.group_walks(
                &params[sense as usize],
                ids,
                &handed,
                &mut |lane, a| sink(sense, lane, a),
                &mut overflowed,
            );
            out.lane_steps += steps.iter().sum::<u64>();
            out.warp_steps += group;
            let both = self.both && sense == 0;
            out.entries.extend(overflowed.iter().map(|&(id, at)| Entry {
                id,
                sense,
                at,
                both,
            }));
            if both {
                handed = overflowed.iter().map(|e| e.0).collect();
                handed.sort_unstable();
            }
        }
        out
    }

    /// The fallback's walks of one entry; the steps they walked.
    pub fn fallback_entry(
        &self,
        params: &[SweepParams; 2],
        e: Entry,
        sink: &mut impl FnMut(Access),
    ) -> u64 {
        let mut steps = self.fallback_walk(&params[e.sense as usize], e.id, Some(e.at), sink);
        if e.both {
            steps += self.fallback_walk(&params[1], e.id, None, sink);
        }
        steps
    }

    /// The fallback's walk of line `id` (global stack, writing positions ≤ `limit`, all of them
    /// for None); the steps it walked.
    pub fn fallback_walk(
        &self,
        s: &SweepParams,
        id: u32,
        limit: Option<u32>,
        sink: &mut impl FnMut(Access),
    ) -> u64 {
        let mut c = Cursor::new(sink, 2 * id + s.sense);
        let l = self.line_of(s, id, &mut c);
        if let Some(range) = self.range(s, l, &mut c) {
            let mut stack = Vec::new();
            let limit = limit.map_or(l.len as i64 - 1, |at| at as i64);
            self.walk(s, l, range, limit, Stack::Spill(&mut stack), &mut c);
        }
        c.steps
    }

    /// The kernel's `walk_range`: the walk positions (p_lo, p_hi), None for nothing to walk.
    fn range(
        &self,
        s: &SweepParams,
        l: Line,
        c: &mut Cursor<impl FnMut(Access)>,
    ) -> Option<(u32, u32)> {
        let m = l.len;
        let reverse = s.sense == 1;
        if !self.subset {
            return Some((0, m - 1));
        }
        let (mut first, mut last) = (m, 0u32);
        for j in 0..m {
            c.at(1, j);
            let idx = self.voxel(s, l, j, Site::ScanVoxel, c);
            c.trace(Site::ScanNormal, 3 * idx);
            if self.normal(s, idx)[0] <= SKIP_NORMAL_ABOVE {
                first = first.min(j);
                last = j;
            }
        }
        if first == m {
            return None;
        }
        let (lo, hi) = if reverse {
            (m - 1 - last, m - 1 - first)
        } else {
            (first, last)
        };
        Some((lo, (m - 1).min(hi + s.reach.min(m))))
    }

    /// The loop of the kernels' walks over `walk_step`; see shaders/shared/walk.wgsl.
    fn walk(
        &self,
        s: &SweepParams,
        l: Line,
        (p_lo, p_hi): (u32, u32),
        limit: i64,
        mut stack: Stack,
        c: &mut Cursor<impl FnMut(Access)>,
    ) -> Option<u32> {
        let m = l.len;
        let reverse = s.sense == 1;
        let mut span = (0u32, 0u32);
        for p in (p_lo..=p_hi).rev() {
            c.at(2, p_hi - p);
            if !self.advance((s, l), p, &mut span, &mut stack, c) {
                return Some(p);
            }
            if p as i64 > limit {
                continue;
            }
            let j = if reverse { m - 1 - p } else { p };
            let idx = self.voxel(s, l, j, Site::Voxel, c);
            let ru = self.rank(s, idx, Site::Rank, c);
            if self.subset && ru < self.floor {
                continue;
            }
            c.trace(Site::NormalX, 3 * idx);
            c.trace(Site::NormalY, 3 * idx + 1);
            c.trace(Site::NormalZ, 3 * idx + 2);
            let n = self.normal(s, idx);
            if self.subset && n[0] > SKIP_NORMAL_ABOVE {
                continue;
            }
            let sense = if reverse { -1.0f32 } else { 1.0 };
            let weight = if n == [0.0; 3] {
                1.0
            } else {
                sense * (n[0] * s.omega_x + n[1] * s.omega_y + n[2] * s.omega_z)
            };
            // Not `weight > 0`: a NaN weight continues in the kernel too.
            if weight <= 0.0 {
                continue;
            }
            self.search((s, l), (p, j, ru), n, span, &stack, c);
            c.trace(Site::SumLoad, 2 * idx);
            c.trace(Site::SumStore, 2 * idx);
            // The lockstep kernel reads and writes both sums in one access (PAIRED).
            if matches!(stack, Stack::Ring(_)) && self.kernel == SweepKernel::Lockstep {
                continue;
            }
            c.trace(Site::MaxLoad, 2 * idx + 1);
            c.trace(Site::MaxStore, 2 * idx + 1);
        }
        None
    }

    /// One step's stack upkeep before the voxel at `p`: trims the entries beyond the reach,
    /// then pushes the voxel `lag + 1` ahead (popping the entries it hides) where it can
    /// occlude; false where the ring is full (the walk overflows at `p`).
    fn advance(
        &self,
        (s, l): (&SweepParams, Line),
        p: u32,
        (bottom, top): &mut (u32, u32),
        stack: &mut Stack,
        c: &mut Cursor<impl FnMut(Access)>,
    ) -> bool {
        let m = l.len;
        let mut trims = 0;
        while *bottom < *top && stack.pos(*bottom, Site::TrimPos, c) > p + s.reach {
            *bottom += 1;
            trims += 1;
            c.pass = trims;
        }
        c.pass = 0;
        let q = p + s.lag + 1;
        let mut rq = 0;
        if q < m {
            let j = if s.sense == 1 { m - 1 - q } else { q };
            let idx = self.voxel(s, l, j, Site::AheadVoxel, c);
            rq = self.rank(s, idx, Site::AheadRank, c);
        }
        if q >= m || (self.subset && rq < self.floor) {
            return true;
        }
        let mut pops = 0;
        while *top > *bottom && stack.rank(*top - 1, Site::PopRank, c) <= rq {
            *top -= 1;
            pops += 1;
            c.pass = pops;
        }
        c.pass = 0;
        if q > p + s.reach {
            *bottom = *top;
        } else {
            if matches!(stack, Stack::Ring(_)) && *top - *bottom == self.depth {
                return false;
            }
            stack.set(*top, q, rq, c);
            *top += 1;
        }
        true
    }

    /// The search for what occludes the voxel at `p` (index `j`, rank `ru`, normal `n`): the
    /// window's `lag` voxels ahead, then, where none blocks, the stack's entries from the top,
    /// down to the first of rank at least `ru`.
    fn search(
        &self,
        (s, l): (&SweepParams, Line),
        (p, j, ru): (u32, u32, u32),
        n: [f32; 3],
        (bottom, top): (u32, u32),
        stack: &Stack,
        c: &mut Cursor<impl FnMut(Access)>,
    ) {
        let m = l.len;
        let reverse = s.sense == 1;
        let window = s.lag.min(s.reach);
        let flat = n == [0.0; 3];
        let ahead = m - 1 - p;
        let nq = n.map(|x| (x * FIXED_ONE as f32).round_ties_even() as i32);
        let mut blocker = 0;
        for k in 1..=window.min(ahead) {
            c.pass = k - 1;
            let jv = if reverse { m - 1 - (p + k) } else { p + k };
            let v = self.voxel(s, l, jv, Site::WindowVoxel, c);
            if self.rank(s, v, Site::WindowRank, c) < ru {
                continue;
            }
            if self.heuristic && !flat && self.excused(s, l, (j, jv), nq, c) {
                continue;
            }
            blocker = k;
            break;
        }
        c.pass = 0;
        if blocker == 0 {
            for i in (bottom + 1..=top).rev() {
                c.pass = top - i;
                if stack.rank(i - 1, Site::ScanRank, c) >= ru {
                    stack.pos(i - 1, Site::ScanPos, c);
                    break;
                }
            }
        }
        c.pass = 0;
    }
}

/// The walk's stack: the ring (slot i % depth) or the fallback's global stack (entry i).
enum Stack<'s> {
    Ring(&'s mut [(u32, u32)]),
    Spill(&'s mut Vec<(u32, u32)>),
}

impl Stack<'_> {
    fn slot(&self, i: u32) -> u32 {
        match self {
            Stack::Ring(r) => i % r.len() as u32,
            Stack::Spill(_) => i,
        }
    }

    fn entry(&self, slot: u32) -> (u32, u32) {
        match self {
            Stack::Ring(r) => r[slot as usize],
            Stack::Spill(v) => v[slot as usize],
        }
    }

    fn pos(&self, i: u32, site: Site, c: &mut Cursor<impl FnMut(Access)>) -> u32 {
        let at = self.slot(i);
        c.trace(site, at);
        self.entry(at).0
    }

    fn rank(&self, i: u32, site: Site, c: &mut Cursor<impl FnMut(Access)>) -> u32 {
        let at = self.slot(i);
        c.trace(site, at);
        self.entry(at).1
    }

    fn set(&mut self, i: u32, pos: u32, rank: u32, c: &mut Cursor<impl FnMut(Access)>) {
        let at = self.slot(i);
        c.trace(Site::PushPos, at);
        c.trace(Site::PushRank, at);
        match self {
            Stack::Ring(r) => r[at as usize] = (pos, rank),
            Stack::Spill(v) => {
                if v.len() <= at as usize {
                    v.resize(at as usize + 1, (0, 0));
                }
                v[at as usize] = (pos, rank);
            }
        }
    }
}

/// What kind of lines a sweep has, by its direction in index space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SweepClass {
    /// Along a grid axis: every line is a row of the grid.
    Axis(usize),
    /// Dominant along an axis, not a diagonal.
    Oblique(usize),
    /// Equal steps along all three axes.
    Diagonal,
}

impl SweepClass {
    pub fn of(omega: DVec3, spacing: [f64; 3]) -> SweepClass {
        let d = [
            omega.x / spacing[0],
            omega.y / spacing[1],
            omega.z / spacing[2],
        ]
        .map(f64::abs);
        let axis = crate::lines::dominant_axis(omega, spacing);
        let others: Vec<f64> = (0..3)
            .filter(|&b| b != axis)
            .map(|b| d[b] / d[axis])
            .collect();
        if others.iter().all(|&m| m < 1e-9) {
            SweepClass::Axis(axis)
        } else if others.iter().all(|&m| (m - 1.0).abs() < 1e-9) {
            SweepClass::Diagonal
        } else {
            SweepClass::Oblique(axis)
        }
    }

    pub fn name(self) -> String {
        const AXES: [&str; 3] = ["x", "y", "z"];
        match self {
            SweepClass::Axis(a) => format!("{} axis", AXES[a]),
            SweepClass::Oblique(a) => format!("{}-dominant oblique", AXES[a]),
            SweepClass::Diagonal => "diagonal".into(),
        }
    }
}

/// Warp-level figures of one site over a sweep.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SiteTrace {
    /// Lane accesses.
    pub accesses: u64,
    /// Warp-level requests: (warp, step, pass) groups with at least one active lane.
    pub requests: u64,
    /// Distinct 32-byte sectors summed over those requests.
    pub sectors: u64,
}

impl SiteTrace {
    fn add(&mut self, o: &SiteTrace) {
        self.accesses += o.accesses;
        self.requests += o.requests;
        self.sectors += o.sectors;
    }
}

/// The SIMT figures of one sweep (both senses) of the line kernel.
#[derive(Debug, Clone)]
pub struct SweepTrace {
    pub omega: DVec3,
    pub class: SweepClass,
    pub kernel: SweepKernel,
    /// Per site, in [`Site::ALL`] order: the ring kernel's dispatches (its stack sites are the
    /// ring in private memory) and the fallback's (its stack is `spill`, global memory).
    pub ring: Vec<SiteTrace>,
    pub fallback: Vec<SiteTrace>,
    /// Warps per sense (32 line keys each, empty lines included), summed over the senses.
    pub warps: u64,
    /// Σ over warps of the walk's steps: of each lane (active lanes), and of the warp's longest
    /// lane (32 lanes each).
    pub lane_steps: u64,
    pub warp_steps: u64,
    /// Walks the ring could not hold (redone by the fallback).
    pub overflowed: u64,
    /// Distinct sectors of global memory read and written in each dispatch, summed over them.
    pub footprint_read: u64,
    pub footprint_written: u64,
}

impl SweepTrace {
    /// Global-memory sectors requested: every site of both kernels but the ring's.
    pub fn global_sectors(&self) -> u64 {
        let ring: u64 = Site::ALL
            .iter()
            .zip(&self.ring)
            .filter(|(s, _)| s.space() != Space::Stack)
            .map(|(_, t)| t.sectors)
            .sum();
        ring + self.fallback.iter().map(|t| t.sectors).sum::<u64>()
    }

    /// Sectors the line kernel's ring in private memory asks of local memory (NVIDIA's layout;
    /// 0 for the lockstep kernel, whose stack is in workgroup memory).
    pub fn local_sectors(&self) -> u64 {
        if self.kernel == SweepKernel::Lockstep {
            return 0;
        }
        self.stack(|t| t.sectors)
    }

    /// Requests of the lockstep kernel's stack in workgroup memory (on chip).
    pub fn workgroup_requests(&self) -> u64 {
        if self.kernel != SweepKernel::Lockstep {
            return 0;
        }
        self.stack(|t| t.requests)
    }

    fn stack(&self, figure: impl Fn(&SiteTrace) -> u64) -> u64 {
        Site::ALL
            .iter()
            .zip(&self.ring)
            .filter(|(s, _)| s.space() == Space::Stack)
            .map(|(_, t)| figure(t))
            .sum()
    }

    /// Memory instructions a warp issues (requests), global and local.
    pub fn requests(&self) -> u64 {
        self.ring
            .iter()
            .chain(&self.fallback)
            .map(|t| t.requests)
            .sum()
    }

    /// **Estimate**: DRAM bytes if L2 keeps what a wave reuses within one dispatch (its lines
    /// step together, so a voxel read K + 1 steps ahead is read again K + 1 steps later) and
    /// nothing from one dispatch to the next: every global sector touched is read once and every
    /// sector stored written once, per dispatch (the lockstep kernel's one per sweep walks both
    /// senses; the line kernel has one per sense).
    pub fn dram_bytes(&self) -> u64 {
        SECTOR * (self.footprint_read + self.footprint_written)
    }

    pub fn lane_utilisation(&self) -> f64 {
        self.lane_steps as f64 / (WARP as u64 * self.warp_steps).max(1) as f64
    }
}

/// Where one access lands: its memory (0 tables, 1 ranks, 2 normals, 3 sums, 4 the line
/// kernel's ring in local memory, 5 spill, 6 the lockstep kernel's stack in workgroup memory)
/// and byte address. Normals as planes are addressed as one chunk's.
fn address(model: &Model, a: &Access, lane: u64, thread: u64, fallback: bool) -> (u64, u64) {
    let i = a.index as u64;
    let planar = model.kernel.planar_normals();
    match a.site.space() {
        Space::Tables => (0, 4 * i),
        Space::Ranks => (1, if model.packed { 4 * (i >> 1) } else { 4 * i }),
        Space::Normals if planar => (2, 4 * ((i % 3) * model.normals.len() as u64 + i / 3)),
        Space::Normals => (2, 4 * i),
        Space::Sums => (3, 4 * i),
        Space::Stack => {
            let word = match a.site {
                Site::TrimPos | Site::PushPos | Site::ScanPos => 0,
                _ => 1,
            };
            let slot = (word * model.depth as u64 + i) * WARP as u64 + lane;
            if fallback {
                (5, 4 * (thread * 2 * model.max_len + 2 * i + word))
            } else if model.kernel == SweepKernel::Lockstep {
                (6, 4 * slot)
            } else {
                (4, 4 * slot)
            }
        }
    }
}

/// Bitsets of the sectors touched in one sense, per global memory.
struct Footprint {
    read: Vec<Vec<AtomicU64>>,
    written: Vec<Vec<AtomicU64>>,
}

impl Footprint {
    fn new(sectors: [u64; 4]) -> Footprint {
        let sets = || {
            sectors
                .iter()
                .map(|&n| (0..n.div_ceil(64) + 1).map(|_| AtomicU64::new(0)).collect())
                .collect()
        };
        Footprint {
            read: sets(),
            written: sets(),
        }
    }

    fn mark(&self, space: u64, sector: u64, store: bool) {
        let sets = if store { &self.written } else { &self.read };
        if let Some(set) = sets.get(space as usize) {
            if let Some(word) = set.get((sector / 64) as usize) {
                word.fetch_or(1 << (sector % 64), Ordering::Relaxed);
            }
        }
    }

    fn count(sets: &[Vec<AtomicU64>]) -> u64 {
        sets.iter()
            .flatten()
            .map(|w| w.load(Ordering::Relaxed).count_ones() as u64)
            .sum()
    }
}

/// What one warp of one dispatch added.
#[derive(Default)]
struct WarpTotals {
    sites: Vec<SiteTrace>,
    lane_steps: u64,
    warp_steps: u64,
    overflowed: Vec<Entry>,
}

impl WarpTotals {
    fn merge(mut self, o: WarpTotals) -> WarpTotals {
        if self.sites.is_empty() {
            self.sites = vec![SiteTrace::default(); Site::ALL.len()];
        }
        for (a, b) in self.sites.iter_mut().zip(&o.sites) {
            a.add(b);
        }
        self.lane_steps += o.lane_steps;
        self.warp_steps += o.warp_steps;
        self.overflowed.extend(o.overflowed);
        self
    }
}

/// Groups one warp's accesses into requests: `events` holds (dense time, site | pass | memory |
/// sector) of every lane.
fn warp_requests(
    mut events: Vec<(u32, u64)>,
    buckets: usize,
    footprint: &Footprint,
    sites: &mut [SiteTrace],
) {
    // Counting sort by time, then each step's accesses sorted by site, pass and sector.
    let mut starts = vec![0usize; buckets + 1];
    for &(t, _) in &events {
        starts[t as usize + 1] += 1;
    }
    for b in 0..buckets {
        starts[b + 1] += starts[b];
    }
    let mut sorted = vec![0u64; events.len()];
    let mut next = starts.clone();
    for &(t, v) in &events {
        sorted[next[t as usize]] = v;
        next[t as usize] += 1;
    }
    events.clear();
    for b in 0..buckets {
        let step = &mut sorted[starts[b]..starts[b + 1]];
        step.sort_unstable();
        let mut i = 0;
        while i < step.len() {
            let group = step[i] >> GROUP_SHIFT;
            let site = (group >> PASS_BITS) as usize;
            let store = Site::ALL[site].is_store();
            let t = &mut sites[site];
            t.requests += 1;
            let mut last = None;
            while i < step.len() && step[i] >> GROUP_SHIFT == group {
                t.accesses += 1;
                let v = step[i] & ((1 << GROUP_SHIFT) - 1);
                if last != Some(v) {
                    t.sectors += 1;
                    footprint.mark(v >> SECTOR_BITS, v & ((1 << SECTOR_BITS) - 1), store);
                    last = Some(v);
                }
                i += 1;
            }
        }
    }
}

const SECTOR_BITS: u32 = 39;
const GROUP_SHIFT: u32 = SECTOR_BITS + 3;
const PASS_BITS: u32 = 16;

fn pack(site: Site, pass: u32, (space, byte): (u64, u64)) -> u64 {
    let pass = pass.min((1 << PASS_BITS) - 1) as u64;
    ((site as u64) << (GROUP_SHIFT + PASS_BITS))
        | (pass << GROUP_SHIFT)
        | (space << SECTOR_BITS)
        | (byte / SECTOR).min((1 << SECTOR_BITS) - 1)
}

impl Model<'_> {
    /// The dense time index of an access: the tables (0), the scan's steps, the walk's steps.
    fn dense_time(&self, time: u32) -> u32 {
        let step = time & 0xFF_FFFF;
        match time >> 24 {
            0 => 0,
            1 => 1 + step,
            _ => 1 + self.max_len as u32 + step,
        }
    }

    fn buckets(&self) -> usize {
        2 + 2 * self.max_len as usize
    }

    /// The SIMT trace of sweep `i`, both senses.
    pub fn trace_sweep(&self, i: usize, omega: DVec3, spacing: [f64; 3]) -> SweepTrace {
        let n = self.normals.len() as u64;
        let rank_bytes = if self.packed { 2 } else { 4 };
        let global = [
            4 * self.tables.tables.len() as u64,
            rank_bytes * n + 4,
            12 * n,
            8 * n,
        ]
        .map(|b| b.div_ceil(SECTOR));
        let mut trace = SweepTrace {
            omega,
            class: SweepClass::of(omega, spacing),
            kernel: self.kernel,
            ring: vec![SiteTrace::default(); Site::ALL.len()],
            fallback: vec![SiteTrace::default(); Site::ALL.len()],
            warps: 0,
            lane_steps: 0,
            warp_steps: 0,
            overflowed: 0,
            footprint_read: 0,
            footprint_written: 0,
        };
        let params = [0, 1].map(|sense| self.params(i, sense));
        // Both senses in one dispatch: what L2 keeps spans them.
        let lockstep = self.both;
        let dispatches = if lockstep { 1 } else { 2 };
        let warps = params[0].line_count.div_ceil(WARP as u32);
        for dispatch in 0..dispatches {
            let footprint = Footprint::new(global);
            let senses: &[u32] = if lockstep { &[0, 1] } else { &[dispatch] };
            let ring = (0..warps)
                .into_par_iter()
                .map(|w| {
                    let ids: Vec<u32> = (w * WARP as u32
                        ..params[0].line_count.min((w + 1) * WARP as u32))
                        .collect();
                    self.trace_warp(&params, senses, &ids, None, &footprint)
                })
                .reduce(WarpTotals::default, WarpTotals::merge);
            let mut entries = ring.overflowed.clone();
            entries.sort_unstable();
            let fallback = entries
                .par_chunks(WARP)
                .enumerate()
                .map(|(w, chunk)| {
                    self.trace_warp(&params, senses, &[], Some((w * WARP, chunk)), &footprint)
                })
                .reduce(WarpTotals::default, WarpTotals::merge);
            for (a, b) in trace.ring.iter_mut().zip(&ring.sites) {
                a.add(b);
            }
            for (a, b) in trace.fallback.iter_mut().zip(&fallback.sites) {
                a.add(b);
            }
            trace.warps += (senses.len() as u32 * warps) as u64;
            trace.lane_steps += ring.lane_steps + fallback.lane_steps;
            trace.warp_steps += ring.warp_steps + fallback.warp_steps;
            trace.overflowed += entries.iter().map(|e| 1 + e.both as u64).sum::<u64>();
            trace.footprint_read += Footprint::count(&footprint.read);
            trace.footprint_written += Footprint::count(&footprint.written);
        }
        trace
    }

    /// One warp of one dispatch: lines `ids` of the ring kernel in `senses` (one by one), or
    /// with `fallback` (first thread, entries) the fallback's walks of them.
    fn trace_warp(
        &self,
        params: &[SweepParams; 2],
        senses: &[u32],
        ids: &[u32],
        fallback: Option<(usize, &[Entry])>,
        footprint: &Footprint,
    ) -> WarpTotals {
        let mut totals = WarpTotals {
            sites: vec![SiteTrace::default(); Site::ALL.len()],
            ..WarpTotals::default()
        };
        match fallback {
            None => {
                // Per sense: its accesses are requests of their own dispatch or walk.
                let mut events: [Vec<(u32, u64)>; 2] = Default::default();
                let mut sink = |sense: u32, lane: usize, a: Access| {
                    let at = address(self, &a, lane as u64, 0, false);
                    events[sense as usize]
                        .push((self.dense_time(a.time), pack(a.site, a.pass, at)));
                };
                let group = self.group_senses(params, senses, ids, &mut sink);
                totals.lane_steps = group.lane_steps;
                totals.warp_steps = group.warp_steps;
                totals.overflowed = group.entries;
                for e in events {
                    warp_requests(e, self.buckets(), footprint, &mut totals.sites);
                }
            }
            Some((first, entries)) => {
                let mut events: Vec<(u32, u64)> = Vec::new();
                for (lane, &e) in entries.iter().enumerate() {
                    let thread = (first + lane) as u64;
                    let mut sink = |a: Access| {
                        let at = address(self, &a, lane as u64, thread, true);
                        events.push((self.dense_time(a.time), pack(a.site, a.pass, at)));
                    };
                    let steps = self.fallback_entry(params, e, &mut sink);
                    totals.lane_steps += steps;
                    totals.warp_steps = totals.warp_steps.max(steps);
                }
                warp_requests(events, self.buckets(), footprint, &mut totals.sites);
            }
        }
        totals
    }
}

/// The SIMT trace of every sweep of `directions` (a sample of a run's, typically).
pub fn trace_sweeps(
    field: &Field,
    directions: &DirectionSet,
    resolved: &Resolved,
    options: GpuOptions,
) -> Vec<SweepTrace> {
    let model = Model::new(field, directions, resolved, options);
    directions
        .pairs()
        .iter()
        .enumerate()
        .map(|(i, &w)| model.trace_sweep(i, w, field.spacing))
        .collect()
}

impl SweepTrace {
    /// The figures of several sweeps added up (class and direction of the first).
    pub fn total<'t>(traces: impl IntoIterator<Item = &'t SweepTrace>) -> Option<SweepTrace> {
        let mut traces = traces.into_iter();
        let mut total = traces.next()?.clone();
        for t in traces {
            for (a, b) in total.ring.iter_mut().zip(&t.ring) {
                a.add(b);
            }
            for (a, b) in total.fallback.iter_mut().zip(&t.fallback) {
                a.add(b);
            }
            total.warps += t.warps;
            total.lane_steps += t.lane_steps;
            total.warp_steps += t.warp_steps;
            total.overflowed += t.overflowed;
            total.footprint_read += t.footprint_read;
            total.footprint_written += t.footprint_written;
        }
        Some(total)
    }
}
