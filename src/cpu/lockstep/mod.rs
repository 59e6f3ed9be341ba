//! The CPU sweep in SIMD lockstep (§3.3.2): [`LANES`] adjacent lines of a sweep walked together,
//! one lane per line. It computes exactly what the line-by-line walk of [`super::sweep`] does,
//! bit for bit; that walk stays as the baseline it is tested and timed against.
//!
//! ## Why lockstep works
//! The lines of a sweep are translates of one base line, so the lines with consecutive keys along
//! the first other axis have, at every step t of the dominant axis, voxels that differ by that
//! axis's stride: consecutive in memory when it is x. A group of them is walked with one t for all
//! lanes; each lane keeps its own t range (where its line is inside the grid or crop box).
//!
//! Sweeps along x read a copy of ranks and normals with y fastest ([`super::sums`]), so lanes
//! are adjacent in memory in every sweep. Each group copies its voxels into t-major rows of W
//! lanes (prefetching the rows ahead: each step lands in a new row or plane, which the hardware
//! prefetcher does not follow), works on those, and adds its terms back at the end.
//!
//! ## Why a range-maximum search instead of the stack
//! The walk's chain is a per-line stack whose pops depend on the data: it cannot run in lanes.
//! The same question, "the first v past the heuristic window with ρ(v) ≥ ρ(u), within R steps",
//! is answered by a sparse table of range maxima over the group's ranks (level j holds the maximum
//! over 2ʲ consecutive steps, per lane). Per step, for all lanes at once:
//!
//! 1. the K window voxels and `EXTRA` (2) more (all R steps when R ≤ K + 8) are tested as masks
//!    (rank, then within the window the exact integer step test), nearest first, a register of
//!    lanes at a time until each of its lanes has its blocker: each is one row load, and most
//!    blockers lie that near. A voxel's weight is nonzero in one sense only (unless it is
//!    flat), so each lane walks the sense it needs and one pass serves both (flat voxels walk
//!    −ω in a second);
//! 2. lanes still open with a range left within R are queued.
//!
//! Then the group's queue is searched W at a time, in lockstep. The whole range of each search
//! is checked with two table reads, two blocks of 2ʲ that cover it (half of the searches find
//! nothing and end there; the others are kept, in order, with compress stores). A kept search
//! starts past its near block if that block holds only lower ranks, so its blocker lies within
//! the next 2ʲ steps, and descends the levels below j: at each, the block of 2ᴸ from its
//! position is skipped if it lies in the range and holds only lower ranks. That is ⌊log₂(R − K)⌋
//! reads per search whatever the blocker's distance, the same for every lane, so no lane waits
//! or needs refilling and one group of W searches overlaps the next. It is the part of the cost
//! that grows with r, with the table's depth (see docs/performance.md).
//!
//! Both senses are resolved from the one table (a block of 2ʲ steps ending at p is the block
//! starting at p − 2ʲ + 1), so it is built once per group and sweep pair. Its levels stop at
//! ⌊log₂(R − K)⌋. The terms are then formed and added exactly as the line walk adds them.
//!
//! Ranks are stored biased (top bit flipped, `load::biased`), so that one signed compare orders
//! them on every instruction set (SSE2 and AVX2 have no unsigned compare).
//!
//! ## Views that need few voxels
//! A run limited to needed voxels ([`crate::subset`], bricks' halos) marks the others with
//! [`SKIP_NORMAL`]. A group resolves only the steps from the first to the last where some lane
//! needs light (none: the group ends after its copy-in), builds the table only within R of
//! those, and forms and adds no terms at steps where no lane needs any: the lockstep form of
//! the line walk's "start R past the last needed voxel, stop at the first".
//!
//! ## Where each stage lives
//! - this file: the sweep over groups ([`sweep`]), a group's lane ranges and buffers, and
//!   `group`, which runs the stages below in order;
//! - `load`: which steps a group needs (need bits, or the copied normals) and the copy-in of
//!   ranks and normals into t-major rows;
//! - `window`: one step of every lane, the weights and the heuristic window tested voxel by
//!   voxel, queuing what it leaves open;
//! - `table`: the range-maximum table's levels, built only within R of the needed steps;
//! - `queue`: the queued searches, the keep pass and the lockstep descent of the levels;
//! - `terms`: L·c and L_max·c of both senses, added into the sums;
//! - `regs`: the W lanes of a group as SIMD registers;
//! - `stages`: the time of each stage, recorded for `vicinity bench --stages`.

use rayon::prelude::*;

#[cfg(target_arch = "aarch64")]
use super::lanes::Neon;
use super::lanes::{prefetch, Portable, Simd};
#[cfg(target_arch = "x86_64")]
use super::lanes::{Avx2, Avx512, Sse2};
use super::sweep::{Accum, Rank, SharedAccum, SweepConsts};
use crate::field::{SKIP_NORMAL, SKIP_NORMAL_ABOVE};
use crate::heuristic::quantize;
use crate::params::Occlusion;

mod load;
mod queue;
mod regs;
pub mod stages;
mod table;
mod terms;
mod window;

use load::{load, needed_rows, needed_steps, prefetch_lines, Normals, PREFETCH_AHEAD, SKIP_ROW};
use queue::{search, Queue};
use regs::X;
use stages::{Clock, Stage};
use table::{build_levels, Rows};
use terms::add_terms;
use window::{classify, Bounds};

/// Lines walked together by one group: four AVX2 registers of 32-bit lanes (two of AVX-512), so
/// several independent chains of gathers are in flight. Measured on the 2-core dev VM: 5–15%
/// faster than 16 lanes and than 64 with AVX2, and 16 and 64 were slower again with AVX-512.
pub const LANES: usize = super::lanes::GROUP;
const W: usize = LANES;

type Lane<T> = [T; W];

/// Lane l holds l.
const LANE_INDEX: Lane<i32> = {
    let mut index = [0; W];
    let mut l = 0;
    while l < W {
        index[l] = l as i32;
        l += 1;
    }
    index
};

/// The instruction set a lockstep sweep runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// Plain Rust that the compiler may vectorise for the build target; runs anywhere.
    Portable,
    /// x86-64 SSE2, the baseline of every x86-64 CPU: four lanes a register, the operations SSE2
    /// lacks built from those it has (no detection needed).
    Sse2,
    /// aarch64 NEON (Advanced SIMD), the baseline of every aarch64 CPU: four lanes a register,
    /// with table lookups for the compress stores.
    Neon,
    /// x86-64 AVX2: the same code compiled for AVX2, with hardware gathers for the table reads.
    Avx2,
    /// x86-64 AVX-512 (F, VL, BW, DQ): 16 lanes a register, 32 registers, mask compares.
    Avx512,
}

impl Isa {
    /// The fastest instruction set this CPU has (detected at run time).
    pub fn detect() -> Isa {
        [Isa::Avx512, Isa::Avx2, Isa::Sse2, Isa::Neon]
            .into_iter()
            .find(|isa| isa.is_supported())
            .unwrap_or(Isa::Portable)
    }

    /// Whether this CPU can run it.
    pub fn is_supported(self) -> bool {
        match self {
            Isa::Portable => true,
            Isa::Sse2 => cfg!(target_arch = "x86_64"),
            Isa::Neon => cfg!(target_arch = "aarch64"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                Isa::Avx2.is_supported()
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512dq")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Isa::Avx2 | Isa::Avx512 => false,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Sse2 => "sse2",
            Isa::Neon => "neon",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// Longest line the lockstep walk takes: positions and table offsets are 32-bit lane values, and
/// ⌊log₂⌋ is taken through f32. Longer lines (a grid over 16 M voxels along one axis) go through
/// the line-by-line walk.
pub const MAX_LINE: usize = 1 << 22;

/// Whether the lockstep walk can take the lines of `consts`.
pub fn fits(consts: &SweepConsts) -> bool {
    consts.lines.base_index.len() <= MAX_LINE
}

/// Where a sweep's voxels are: the rank and normal arrays, and the linear index of each line
/// voxel as `base_index[t] + key_b·strides[0] + key_c·strides[1]`. The plain layout is the
/// volume's (x fastest, the tables of [`crate::lines::LineSet`]); for sweeps along x, the
/// sweeper passes a copy with y fastest, so adjacent lanes are adjacent in memory there too.
pub struct Layout<'a, R> {
    pub ranks: &'a [R],
    pub normals: &'a [[f32; 3]],
    pub base_index: &'a [i64],
    pub strides: [i64; 2],
    /// Which voxels need light, in the same order, for a run that leaves some out (None: every
    /// voxel whose normal is not [`SKIP_NORMAL`] may, and groups find out from their normals).
    pub needs: Option<&'a NeedBits>,
}

/// One bit per voxel of a layout, set where it needs light (its normal is not
/// [`SKIP_NORMAL`]): a group of a run limited to needed voxels reads a word per step to find
/// the steps it resolves, before it copies any rank or normal in.
pub struct NeedBits(Vec<u64>);

impl NeedBits {
    /// The bits of `normals`.
    pub fn new(normals: &[[f32; 3]]) -> NeedBits {
        NeedBits(
            normals
                .par_chunks(64)
                .map(|chunk| {
                    chunk.iter().enumerate().fold(0u64, |bits, (i, n)| {
                        bits | (((n[0] <= SKIP_NORMAL_ABOVE) as u64) << i)
                    })
                })
                .collect(),
        )
    }

    /// The W bits from voxel `first` (lane l: bit l); voxels outside the layout read 0.
    #[inline(always)]
    fn lanes(&self, first: i64) -> u64 {
        const { assert!(W <= 64) };
        let word = |i: i64| usize::try_from(i).ok().and_then(|i| self.0.get(i)).copied();
        let (at, bit) = (first.div_euclid(64), first.rem_euclid(64) as u32);
        let low = word(at).unwrap_or(0) >> bit;
        let high = match bit {
            0 => 0,
            _ => word(at + 1).unwrap_or(0) << (64 - bit),
        };
        (low | high) & (u64::MAX >> (64 - W))
    }
}

/// Adds one sweep (ω and −ω) into `accum` (in `layout`'s order), in parallel over groups of
/// lines. `isa` must be supported by this CPU ([`Isa::is_supported`]); the caller checks
/// [`fits`].
pub fn sweep<R: Rank>(consts: &SweepConsts, layout: Layout<R>, accum: &mut [Accum], isa: Isa) {
    assert!(isa.is_supported() && fits(consts));
    assert!(accum.len() == layout.normals.len() && layout.ranks.len() == accum.len());
    let x = Ctx::new(consts, layout);
    let target = SharedAccum(accum.as_mut_ptr());
    let groups = x.per_row * consts.lines.key_count[1];
    let contiguous = x.stride == 1;
    (0..groups).into_par_iter().with_min_len(4).for_each_init(
        Scratch::default,
        |scratch, g| match (isa, contiguous) {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: AVX-512 F/VL/BW/DQ were detected above (`is_supported`).
            (Isa::Avx512, true) => unsafe { group_avx512::<R, true>(&x, g, scratch, &target) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Isa::Avx512, false) => unsafe { group_avx512::<R, false>(&x, g, scratch, &target) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: AVX2 was detected above (`is_supported`).
            (Isa::Avx2, true) => unsafe { group_avx2::<R, true>(&x, g, scratch, &target) },
            #[cfg(target_arch = "x86_64")]
            // SAFETY: as above.
            (Isa::Avx2, false) => unsafe { group_avx2::<R, false>(&x, g, scratch, &target) },
            #[cfg(target_arch = "x86_64")]
            (Isa::Sse2, true) => group::<R, Sse2, true>(&x, g, scratch, &target),
            #[cfg(target_arch = "x86_64")]
            (Isa::Sse2, false) => group::<R, Sse2, false>(&x, g, scratch, &target),
            #[cfg(target_arch = "aarch64")]
            (Isa::Neon, true) => group::<R, Neon, true>(&x, g, scratch, &target),
            #[cfg(target_arch = "aarch64")]
            (Isa::Neon, false) => group::<R, Neon, false>(&x, g, scratch, &target),
            (_, true) => group::<R, Portable, true>(&x, g, scratch, &target),
            (_, false) => group::<R, Portable, false>(&x, g, scratch, &target),
        },
    );
}

/// The reach, window and table depth of one sweep, in steps.
struct Levels {
    /// R, capped at the line length (nothing further is ever read).
    reach: i32,
    /// K, the heuristic window's extent (the search starts K + 1 steps away).
    lag: i32,
    /// min(K, R): window voxels tested one by one.
    window: i32,
    /// Highest table level: ⌊log₂(R − K)⌋ (0 when nothing lies beyond the window).
    levels: usize,
}

impl Levels {
    /// Steps tested one by one from each voxel: the window and `EXTRA` more, within R; the whole
    /// reach where it ends within `WHOLE` steps past the window (then no search runs and no
    /// table level is built).
    fn direct(&self) -> i32 {
        let extra = if self.reach <= self.lag + WHOLE {
            WHOLE
        } else {
            EXTRA
        };
        (self.lag + extra).min(self.reach).max(self.window)
    }

    /// Where a search past those starts, in steps from the voxel.
    fn first(&self) -> i32 {
        self.lag.max(self.direct()) + 1
    }

    fn new(consts: &SweepConsts) -> Levels {
        let n_a = consts.lines.base_index.len();
        let reach = consts.reach.min(n_a) as i32;
        // K ≤ MAX_WINDOW; it is also the stride of the `near` table, so it is not capped.
        let lag = consts.lag as i32;
        let span = (reach - lag).max(1) as u32;
        Levels {
            reach,
            lag,
            window: lag.min(reach),
            levels: span.ilog2() as usize,
        }
    }
}

/// What every group of one sweep shares.
struct Ctx<'a, R> {
    c: &'a SweepConsts<'a>,
    ranks: &'a [R],
    normals: &'a [[f32; 3]],
    base_index: &'a [i64],
    strides: [i64; 2],
    omega: [f64; 3],
    steps: Levels,
    /// Groups per key of the second other axis.
    per_row: usize,
    /// Linear-index distance between adjacent lanes.
    stride: i64,
    tangent: i32,
    /// The step test's displacement pairs at each step t and k in 1..=K, at t·K + k − 1 (see
    /// [`window::Displacements`]): the same for every group of the sweep, so formed once here.
    pairs: Vec<window::Displacements>,
    needs: Option<&'a NeedBits>,
}

impl<'a, R: Rank> Ctx<'a, R> {
    fn new(c: &'a SweepConsts<'a>, layout: Layout<'a, R>) -> Self {
        let o = c.lines.omega;
        Ctx {
            c,
            ranks: layout.ranks,
            normals: layout.normals,
            base_index: layout.base_index,
            strides: layout.strides,
            omega: [o.x, o.y, o.z],
            steps: Levels::new(c),
            per_row: c.lines.key_count[0].div_ceil(W),
            stride: layout.strides[0],
            tangent: c.step_test.map_or(0, |t| t.tangent),
            pairs: window::Displacements::table(c),
            needs: layout.needs,
        }
    }
}

/// [`group`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn group_avx2<R: Rank, const CONTIGUOUS: bool>(
    x: &Ctx<R>,
    g: usize,
    scratch: &mut Scratch,
    target: &SharedAccum,
) {
    group::<R, Avx2, CONTIGUOUS>(x, g, scratch, target)
}

/// [`group`] with 16-lane AVX-512 registers (F, VL, BW, DQ): two registers per group instead of
/// four, 32 of them instead of 16 (nothing spills in the window and search loops), mask
/// registers for the compares, one-instruction unsigned compares. On the dev VM, 20% faster
/// than [`group_avx2`] from the registers alone (the AVX2 code compiled for AVX-512) and 10–12%
/// more from the 16-lane width (docs/performance.md).
///
/// # Safety
/// The CPU must support AVX-512 F, VL, BW and DQ.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512vl,avx512bw,avx512dq")]
unsafe fn group_avx512<R: Rank, const CONTIGUOUS: bool>(
    x: &Ctx<R>,
    g: usize,
    scratch: &mut Scratch,
    target: &SharedAccum,
) {
    group::<R, Avx512, CONTIGUOUS>(x, g, scratch, target)
}

/// The lanes of one group: each line's walked t range (empty lanes have start = end = 0) and the
/// t range where it is inside the whole grid (what L_max measures to).
struct Lanes {
    start: Lane<i32>,
    end: Lane<i32>,
    span_start: Lane<i32>,
    span_end: Lane<i32>,
    /// Linear-index offset of lane 0 (add `base_index[t]`).
    shift: i64,
    /// The t range that some lane walks, and the one that every lane walks.
    any: [i32; 2],
    all: [i32; 2],
}

impl Lanes {
    fn new<R>(x: &Ctx<R>, g: usize) -> Option<Lanes> {
        let lines = x.c.lines;
        let i1 = g / x.per_row;
        let i0 = (g % x.per_row) * W;
        let lanes = (lines.key_count[0] - i0).min(W);
        let [s1, e1] = lines.key_ranges[1][i1];
        let [t1, u1] = lines.spans[1][i1];
        let mut out = Lanes {
            start: [0; W],
            end: [0; W],
            span_start: [0; W],
            span_end: [0; W],
            shift: (lines.key_min[0] + i0 as i32) as i64 * x.strides[0]
                + (lines.key_min[1] + i1 as i32) as i64 * x.strides[1],
            any: [i32::MAX, i32::MIN],
            all: [i32::MIN, i32::MAX],
        };
        for l in 0..W {
            let (s, e) = if l < lanes {
                let [s0, e0] = lines.key_ranges[0][i0 + l];
                let [t0, u0] = lines.spans[0][i0 + l];
                out.span_start[l] = t0.max(t1) as i32;
                out.span_end[l] = u0.min(u1) as i32;
                (s0.max(s1) as i32, e0.min(e1) as i32)
            } else {
                (0, 0)
            };
            if s < e {
                out.start[l] = s;
                out.end[l] = e;
                out.any = [out.any[0].min(s), out.any[1].max(e)];
            }
            out.all = [out.all[0].max(s), out.all[1].min(e)];
        }
        (out.any[0] < out.any[1]).then_some(out)
    }

    /// Which of the [`Simd::LANES`] lanes from lane l are inside their line at step t, as a
    /// register mask.
    #[inline(always)]
    fn inside<S: Simd>(&self, t: i32, l: usize) -> S::R {
        let started = S::gt(S::splat(t + 1), S::load(&self.start[l..]));
        S::and(started, S::gt(S::load(&self.end[l..]), S::splat(t)))
    }

    /// Which lanes are inside their line at step t, one bit per lane (bit l: lane l), by vector
    /// compares.
    #[inline(always)]
    fn active_bits<S: Simd>(&self, t: i32) -> u32 {
        // A plain loop, not a fold: a closure does not inherit the caller's target features, and
        // the intrinsics in it were left as calls.
        let mut bits = 0;
        for l in (0..W).step_by(S::LANES) {
            bits |= S::bits(self.inside::<S>(t, l)) << l;
        }
        bits
    }

    /// The linear index of lane 0's voxel [`PREFETCH_AHEAD`] steps after t (at most the last
    /// step): the row to prefetch at step t.
    #[inline(always)]
    fn ahead<R>(&self, x: &Ctx<R>, t: i32) -> usize {
        let ahead = (t + PREFETCH_AHEAD).min(self.any[1] - 1);
        (x.base_index[ahead as usize] + self.shift).max(0) as usize
    }

    #[inline(always)]
    fn all_active(&self, t: i32) -> bool {
        self.all[0] <= t && t < self.all[1]
    }
}

/// Per-worker buffers, reused from group to group: the group's voxels copied in t-major order
/// with the lanes contiguous, whatever the sweep's dominant axis.
#[derive(Default)]
pub(crate) struct Scratch {
    /// The range-max table; level 0 is the ranks.
    table: Vec<i32>,
    /// Per step, the normals' x, y and z components of the W lanes.
    normals: Vec<Normals>,
    /// Weights of each voxel in the senses ω and −ω.
    weights: [Vec<f64>; 2],
    /// Steps to each voxel's blocker in the two senses (0: none within R).
    blockers: [Vec<i32>; 2],
    /// Voxels the window left open whose range past it holds a blocker, per sense.
    queues: [Queue; 2],
    /// The group's terms of this sweep, added to the accumulators at the end.
    sums: Vec<Accum>,
    /// Per step, whether any lane needs light there.
    needs: Vec<bool>,
}

impl Scratch {
    /// Grows the buffers for a group of `n_t` steps whose table holds `size` entries.
    #[inline(always)]
    fn fit(&mut self, n_t: usize, size: usize) {
        if self.table.len() < size {
            self.table.resize(size, 0);
        }
        let voxels = n_t * W;
        if self.normals.len() < n_t {
            self.normals.resize(n_t, SKIP_ROW);
            self.needs.resize(n_t, false);
        }
        if self.weights[0].len() < voxels {
            self.weights.iter_mut().for_each(|w| w.resize(voxels, 0.0));
            self.blockers.iter_mut().for_each(|b| b.resize(voxels, 0));
            self.sums.resize(voxels, [0.0; 2]);
        }
    }
}

/// Walks one group: copies its voxels in, builds its range-max table, resolves both senses of
/// every voxel, and adds the terms to the accumulators.
#[inline(always)]
fn group<R: Rank, S: Simd, const CONTIGUOUS: bool>(
    x: &Ctx<R>,
    g: usize,
    scratch: &mut Scratch,
    target: &SharedAccum,
) {
    let Some(lanes) = Lanes::new(x, g) else {
        return;
    };
    let mut clock = Clock::start();
    let n_t = (lanes.any[1] - lanes.any[0]) as usize;
    let levels = x.steps.levels.min(n_t.ilog2() as usize);
    let size = (levels + 1) * n_t * W;
    scratch.fit(n_t, size);
    let voxels = n_t * W;
    let Scratch {
        table,
        normals,
        weights,
        blockers,
        queues,
        sums,
        needs,
    } = scratch;
    let table = &mut table[..size];
    let normals = &mut normals[..n_t];
    // Only the steps from the first to the last where a lane needs light are resolved (a view
    // limited to needed voxels leaves most groups and steps out), and only the ranks within R
    // of those can block one of them. Where the run has need bits, only those ranks and the
    // resolved steps' normals are copied in.
    let reach = x.steps.reach as usize;
    let around =
        |[first, last]: [usize; 2]| [first.saturating_sub(reach), (last + reach + 1).min(n_t)];
    let bits = x.needs.filter(|_| CONTIGUOUS);
    let (first, last, read) = if let Some(bits) = bits {
        let Some(steps) = needed_steps::<R, S>(x, &lanes, bits, needs) else {
            return;
        };
        let read = around(steps);
        load::<R, S, CONTIGUOUS>(x, &lanes, table, normals, read, steps);
        (steps[0], steps[1], read)
    } else {
        load::<R, S, CONTIGUOUS>(x, &lanes, table, normals, [0, n_t], [0, n_t - 1]);
        let Some(steps) = needed_rows(normals) else {
            return;
        };
        needs[steps[0]..=steps[1]].fill(true);
        (steps[0], steps[1], around(steps))
    };
    clock.lap(Stage::CopyIn);
    // The window reads level 0 only; the levels above are built once it has queued searches.
    let rows = Rows { table, n_t };
    let bounds = Bounds {
        start: X::load(&lanes.start),
        end: X::load(&lanes.end),
        all: lanes.all,
    };
    queues.iter_mut().for_each(|q| q.reset(voxels));
    let [forward, reverse] = blockers;
    let t0 = lanes.any[0];
    let resolved = t0 + first as i32..t0 + last as i32 + 1;
    for t in resolved.clone() {
        let r = (t - t0) as usize * W;
        let rows_at = r..r + W;
        if !needs[(t - t0) as usize] {
            continue;
        }
        needs[(t - t0) as usize] = classify::<R, S>(
            x,
            &bounds,
            lanes.any[0],
            &rows,
            t,
            &normals[(t - lanes.any[0]) as usize],
            weights
                .each_mut()
                .map(|w| (&mut w[rows_at.clone()]).try_into().unwrap()),
            [
                (&mut forward[rows_at.clone()]).try_into().unwrap(),
                (&mut reverse[rows_at]).try_into().unwrap(),
            ],
            queues,
        );
    }
    clock.lap(Stage::Window);
    if queues.iter().any(|q| q.len > 0) {
        build_levels(table, n_t, levels, read);
        clock.lap(Stage::Table);
        let rows = Rows { table, n_t };
        let top = x.steps.levels.min(levels) as i32;
        let [ahead, behind] = queues;
        let at = (&lanes, &x.steps);
        search::<S, false>(&rows, ahead, at, &mut forward[..voxels], top);
        search::<S, true>(&rows, behind, at, &mut reverse[..voxels], top);
        clock.lap(Stage::Searches);
    }
    let blockers = [&forward[..voxels], &reverse[..voxels]];
    let weights = weights.each_ref().map(|w| &w[..voxels]);
    let terms_of = (weights, blockers, &mut sums[..voxels]);
    add_terms::<R, S, CONTIGUOUS>(x, &lanes, resolved, needs, terms_of, target);
    clock.lap(Stage::Terms);
}

/// Steps past the heuristic window that are tested directly before a search is queued. Each
/// is a row test for the whole group; a search costs a table read per level. Measured on the
/// dev VM (cthead, r = 100): 0 and 8 (the best when searches refilled lanes one by one) are
/// 6–9% slower than 2; 3 and 4 are within 2% of it, and so is 3 on 256³.
const EXTRA: i32 = 2;

/// A reach that ends within this many steps past the window is tested directly, whole: 4–5%
/// faster than searching past `EXTRA` at r = 8 and 10 on cthead (K = 3), as rows are cheaper
/// than the table levels a search needs.
const WHOLE: i32 = 8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn need_bits_read_the_w_voxels_from_any_start() {
        // Every third voxel needs light, except a run of them; starts across word boundaries,
        // before the first voxel and past the last.
        let normals: Vec<[f32; 3]> = (0..300)
            .map(|i| {
                if i % 3 == 0 && !(100..140).contains(&i) {
                    [0.0, 0.0, 1.0]
                } else {
                    SKIP_NORMAL
                }
            })
            .collect();
        let bits = NeedBits::new(&normals);
        for first in -70i64..330 {
            let expected = (0..W as i64).fold(0u64, |m, l| {
                let i = first + l;
                let need =
                    (0..normals.len() as i64).contains(&i) && normals[i as usize] != SKIP_NORMAL;
                m | ((need as u64) << l)
            });
            assert_eq!(bits.lanes(first), expected, "from voxel {first}");
        }
    }
}
