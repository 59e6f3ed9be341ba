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
//!    (rank, then within the window the exact integer step test), nearest first, until every
//!    lane has its blocker: each is one row load, and most blockers lie that near. A voxel's weight is nonzero in one sense
//!    only (unless it is flat), so each lane walks the sense it needs and one pass serves both
//!    (flat voxels walk −ω in a second);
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
//! ## Views that need few voxels
//! A run limited to needed voxels ([`crate::subset`], bricks' halos) marks the others with
//! [`SKIP_NORMAL`]. A group resolves only the steps from the first to the last where some lane
//! needs light (none: the group ends after its copy-in), builds the table only within R of
//! those, and forms and adds no terms at steps where no lane needs any: the lockstep form of
//! the line walk's "start R past the last needed voxel, stop at the first".

use rayon::prelude::*;

use super::lanes::{prefetch, Portable, Simd};
#[cfg(target_arch = "x86_64")]
use super::lanes::{Avx2, Avx512};
use super::sweep::{Accum, Rank, SharedAccum, SweepConsts};
use crate::field::{SKIP_NORMAL, SKIP_NORMAL_ABOVE};
use crate::heuristic::quantize;
use crate::params::Occlusion;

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
    /// x86-64 AVX2: the same code compiled for AVX2, with hardware gathers for the table reads.
    Avx2,
    /// x86-64 AVX-512 (F, VL, BW, DQ): 16 lanes a register, 32 registers, mask compares.
    Avx512,
}

impl Isa {
    /// The fastest instruction set this CPU has (detected at run time).
    pub fn detect() -> Isa {
        [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .find(|isa| isa.is_supported())
            .unwrap_or(Isa::Portable)
    }

    /// Whether this CPU can run it.
    pub fn is_supported(self) -> bool {
        match self {
            Isa::Portable => true,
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

/// Two-operand lane operations of [`X`], each applying one [`Simd`] operation register by
/// register.
macro_rules! lane_ops {
    ($($(#[$doc:meta])* $name:ident => $op:path),* $(,)?) => {
        $(
            $(#[$doc])*
            #[inline(always)]
            fn $name(self, o: Self) -> Self {
                self.zip(o, $op)
            }
        )*
    };
}

/// The W lanes of a group as W / [`Simd::LANES`] registers.
struct X<S: Simd>(S::Regs);

impl<S: Simd> Clone for X<S> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<S: Simd> Copy for X<S> {}

impl<S: Simd> X<S> {
    #[inline(always)]
    fn reg(&self, r: usize) -> S::R {
        self.0.as_ref()[r]
    }
    #[inline(always)]
    fn splat(v: i32) -> Self {
        X(S::regs(|_| S::splat(v)))
    }
    #[inline(always)]
    fn load(a: &Lane<i32>) -> Self {
        X(S::regs(|r| S::load(&a[r * S::LANES..])))
    }
    #[inline(always)]
    fn store(self) -> Lane<i32> {
        let mut out = [0; W];
        for (r, &reg) in self.0.as_ref().iter().enumerate() {
            S::store(reg, &mut out[r * S::LANES..]);
        }
        out
    }
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(S::R, S::R) -> S::R) -> Self {
        X(S::regs(|r| f(self.reg(r), o.reg(r))))
    }
    #[inline(always)]
    fn map(self, f: impl Fn(S::R) -> S::R) -> Self {
        X(S::regs(|r| f(self.reg(r))))
    }
    lane_ops! {
        add => S::add,
        sub => S::sub,
        mul => S::mul,
        and => S::and,
        or => S::or,
        /// self & !o.
        and_not => S::and_not,
        min => S::min,
        max => S::max,
        gt => S::gt,
        eq => S::eq,
        /// Lanes where self ≥ o as ranks (unsigned).
        ge_rank => S::ge_unsigned,
    }
    #[inline(always)]
    fn not(self) -> Self {
        X::splat(-1).and_not(self)
    }
    #[inline(always)]
    fn select(self, a: Self, b: Self) -> Self {
        X(S::regs(|r| S::select(self.reg(r), a.reg(r), b.reg(r))))
    }
    #[inline(always)]
    fn any(self) -> bool {
        let regs = self.0.as_ref();
        S::any(regs[1..].iter().fold(regs[0], |a, &b| S::or(a, b)))
    }
    #[inline(always)]
    fn gather(table: &[i32], index: Self) -> Self {
        index.map(|i| S::gather(table, i))
    }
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

    #[inline(always)]
    fn active(&self, t: i32) -> Lane<bool> {
        std::array::from_fn(|l| self.start[l] <= t && t < self.end[l])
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
    /// Weights (ω, −ω) of each voxel.
    weights: Vec<[f64; 2]>,
    /// Steps to each voxel's blocker in the two senses (0: none within R).
    blockers: [Vec<i32>; 2],
    /// Voxels the window left open whose range past it holds a blocker, per sense.
    queues: [Queue; 2],
    /// The group's terms of this sweep, added to the accumulators at the end.
    sums: Vec<Accum>,
    /// Per step, whether any lane needs light there.
    needs: Vec<bool>,
}

/// Searches still to run, each queued as its voxel's place t·W + lane in the group (relative
/// t): its rank and its range past the window follow from that ([`Queue::keep_blocked`]).
/// The slots are sized once per group for every voxel (`reset`), so a push is one store.
#[derive(Default)]
struct Queue {
    slots: Vec<i32>,
    len: usize,
    /// The searches [`Queue::keep_blocked`] kept.
    kept: Kept,
}

/// Kept searches, a field at a time: each one's position (the first step of its range not
/// known to hold only lower ranks), the far end of its range (relative steps), the voxel's rank
/// and its slot.
#[derive(Default)]
struct Kept {
    pos: Vec<i32>,
    far: Vec<i32>,
    rank: Vec<i32>,
    slot: Vec<i32>,
    len: usize,
}

impl Queue {
    /// Empties the queue and makes room for a search per voxel of a group of `voxels`.
    fn reset(&mut self, voxels: usize) {
        // A push, and a kept register, write a whole register (see `push`, `keep_blocked`).
        if self.slots.len() < voxels + W {
            self.slots.resize(voxels + W, 0);
            let k = &mut self.kept;
            for field in [&mut k.pos, &mut k.far, &mut k.rank, &mut k.slot] {
                field.resize(voxels + W, 0);
            }
        }
        self.len = 0;
    }

    /// Queues the lanes of `slots` where `mask` is set.
    #[inline(always)]
    fn push<S: Simd>(&mut self, mask: S::R, slots: S::R) {
        self.len += S::compress(mask, slots, &mut self.slots[self.len..]);
    }

    /// Forms the queued searches, W at a time, and keeps, in order, those whose whole range
    /// holds a blocker (a rank at least the voxel's), checked with two reads of `table` each:
    /// the blocks of 2ʲ at either end, which cover the range. The others find none. Each kept
    /// search starts at its near end, or past its near block where that holds only lower ranks
    /// (see [`search`]).
    #[inline(always)]
    fn keep_blocked<S: Simd, const REVERSE: bool>(
        &mut self,
        table: &[i32],
        plane: i32,
        lanes: &Lanes,
        steps: &Levels,
    ) -> &Kept {
        let (one, zero) = (X::<S>::splat(1), X::<S>::splat(0));
        let (first, reach) = (X::<S>::splat(steps.first()), X::<S>::splat(steps.reach));
        let (width, planes) = (X::<S>::splat(W as i32), X::<S>::splat(plane));
        let (lane_bits, lane_shift) = (X::splat(W as i32 - 1), X::splat(W.ilog2() as i32));
        // Each lane's end of its line in the sense walked, relative to the group's first step.
        let line_end = if REVERSE { &lanes.start } else { &lanes.end };
        let t0 = X::<S>::splat(lanes.any[0]);
        let k = &mut self.kept;
        k.len = 0;
        for i in (0..self.len).step_by(W) {
            let valid = X::splat((self.len - i) as i32).gt(X::load(&LANE_INDEX));
            // Past the queue's end the slots are stale: read slot 0 there (and keep none).
            let slot = valid.select(X::load(self.slots[i..i + W].try_into().unwrap()), zero);
            let (t, lane) = (slot.zip(lane_shift, S::shr), slot.and(lane_bits));
            let edge = X::gather(line_end, lane).sub(t0);
            let (near, far) = if REVERSE {
                (t.sub(first), t.sub(reach).max(edge))
            } else {
                (t.add(first), t.add(reach).min(edge.sub(one)))
            };
            let (lo, hi) = if REVERSE { (far, near) } else { (near, far) };
            let j = hi.sub(lo).add(one).map(S::ilog2);
            let size = one.zip(j, S::shl);
            let level = j.mul(planes).add(lane);
            let low = X::gather(table, level.add(lo.mul(width)));
            let high = X::gather(table, level.add(hi.sub(size).add(one).mul(width)));
            let rank = X::gather(table, slot);
            let (near_block, far_block) = if REVERSE { (high, low) } else { (low, high) };
            let in_near = near_block.ge_rank(rank);
            let keep = valid.and(in_near.or(far_block.ge_rank(rank)));
            let past = if REVERSE {
                near.sub(size)
            } else {
                near.add(size)
            };
            let pos = in_near.select(near, past);
            for r in 0..W / S::LANES {
                let m = keep.reg(r);
                let at = k.len;
                S::compress(m, pos.reg(r), &mut k.pos[at..]);
                S::compress(m, far.reg(r), &mut k.far[at..]);
                S::compress(m, rank.reg(r), &mut k.rank[at..]);
                k.len += S::compress(m, slot.reg(r), &mut k.slot[at..]);
            }
        }
        &self.kept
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
    let n_t = (lanes.any[1] - lanes.any[0]) as usize;
    let levels = x.steps.levels.min(n_t.ilog2() as usize);
    let size = (levels + 1) * n_t * W;
    let Scratch {
        table,
        normals,
        weights,
        blockers,
        queues,
        sums,
        needs,
    } = scratch;
    if table.len() < size {
        table.resize(size, 0);
    }
    let voxels = n_t * W;
    if normals.len() < n_t {
        normals.resize(n_t, SKIP_ROW);
        needs.resize(n_t, false);
    }
    if weights.len() < voxels {
        weights.resize(voxels, [0.0; 2]);
        blockers.iter_mut().for_each(|b| b.resize(voxels, 0));
        sums.resize(voxels, [0.0; 2]);
    }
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
        let Some(steps) = needed_steps(x, &lanes, bits, needs) else {
            return;
        };
        let read = around(steps);
        load::<R, CONTIGUOUS>(x, &lanes, table, normals, read, steps);
        (steps[0], steps[1], read)
    } else {
        load::<R, CONTIGUOUS>(x, &lanes, table, normals, [0, n_t], [0, n_t - 1]);
        let Some(steps) = needed_rows(normals) else {
            return;
        };
        needs[steps[0]..=steps[1]].fill(true);
        (steps[0], steps[1], around(steps))
    };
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
            (&mut weights[rows_at.clone()]).try_into().unwrap(),
            [
                (&mut forward[rows_at.clone()]).try_into().unwrap(),
                (&mut reverse[rows_at]).try_into().unwrap(),
            ],
            queues,
        );
    }
    if queues.iter().any(|q| q.len > 0) {
        build_levels(table, n_t, levels, read);
        let rows = Rows { table, n_t };
        let top = x.steps.levels.min(levels) as i32;
        let [ahead, behind] = queues;
        let at = (&lanes, &x.steps);
        search::<S, false>(&rows, ahead, at, &mut forward[..voxels], top);
        search::<S, true>(&rows, behind, at, &mut reverse[..voxels], top);
    }
    // Contiguous lanes add each step's terms to the accumulators as they are formed; strided
    // ones keep them and add them a line at a time, in memory order. A step where no lane
    // needs light adds nothing.
    for t in resolved.clone() {
        let r = (t - t0) as usize * W;
        let mut row = [[0.0; 2]; W];
        if !needs[(t - t0) as usize] {
            if !CONTIGUOUS {
                sums[r..r + W].copy_from_slice(&row);
            }
            continue;
        }
        terms(
            x,
            &lanes,
            t,
            weights[r..r + W].try_into().unwrap(),
            [
                forward[r..r + W].try_into().unwrap(),
                reverse[r..r + W].try_into().unwrap(),
            ],
            &mut row,
        );
        if CONTIGUOUS {
            // The sums a few rows on (see `load`).
            prefetch_lines(target.0.wrapping_add(lanes.ahead(x, t)), W);
            add_row(x, &lanes, t, &row, target);
        } else {
            sums[r..r + W].copy_from_slice(&row);
        }
    }
    if !CONTIGUOUS {
        add_lines(x, &lanes, resolved, &sums[..voxels], target);
    }
}

/// The first and last step of a group (relative) where some lane needs light, from the run's
/// need bits; `needs` gets, for each step between, whether any lane does. None when no lane
/// needs any.
#[inline(always)]
fn needed_steps<R>(
    x: &Ctx<R>,
    lanes: &Lanes,
    bits: &NeedBits,
    needs: &mut [bool],
) -> Option<[usize; 2]> {
    let [t0, t1] = lanes.any;
    let active_bits = |t: i32| {
        lanes
            .active(t)
            .iter()
            .enumerate()
            .fold(0u64, |m, (l, &a)| m | ((a as u64) << l))
    };
    let at = |t: i32| {
        let b = bits.lanes(x.base_index[t as usize] + lanes.shift);
        if lanes.all_active(t) {
            b
        } else {
            b & active_bits(t)
        }
    };
    let first = (t0..t1).find(|&t| at(t) != 0)?;
    let last = (first..t1).rev().find(|&t| at(t) != 0)?;
    for t in first..=last {
        needs[(t - t0) as usize] = at(t) != 0;
    }
    Some([(first - t0) as usize, (last - t0) as usize])
}

/// The first and last step of a group (relative) where some lane needs light: its normal is
/// not [`SKIP_NORMAL`]. None when no lane needs any.
#[inline(always)]
fn needed_rows(normals: &[Normals]) -> Option<[usize; 2]> {
    let needs = |n: &Normals| n[0].iter().any(|&a| a <= SKIP_NORMAL_ABOVE);
    let first = normals.iter().position(needs)?;
    let last = normals.iter().rposition(needs)?;
    Some([first, last])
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

/// The normals of one step, a component at a time.
type Normals = [Lane<f32>; 3];

/// The normals of a step where no lane has a voxel: [`SKIP_NORMAL`], needing no light.
const SKIP_ROW: Normals = [
    [SKIP_NORMAL[0]; W],
    [SKIP_NORMAL[1]; W],
    [SKIP_NORMAL[2]; W],
];

/// Steps ahead that [`load`] and the adding of the terms prefetch along contiguous rows.
const PREFETCH_AHEAD: i32 = 4;

/// Copies the group's ranks (as u32 bits) into level 0 of the table and its normals into
/// `normals`, t-major with the lanes contiguous. Where a lane has no voxel the rank is 0 (never
/// read as one: every read is bounded by the lane's own range) and the normal [`SKIP_NORMAL`]
/// (no light needed). Contiguous lanes are copied a row of W at a time; strided ones a line at a
/// time, which walks memory in order along the dominant axis x.
///
/// Contiguous lanes copy only the ranks of the relative steps `read` and the normals of the
/// steps `resolved` (inclusive); strided ones copy every step.
#[inline(always)]
fn load<R: Rank, const CONTIGUOUS: bool>(
    x: &Ctx<R>,
    lanes: &Lanes,
    table: &mut [i32],
    normals: &mut [Normals],
    read: [usize; 2],
    resolved: [usize; 2],
) {
    let base_index = x.base_index;
    let [t0, t1] = lanes.any;
    if CONTIGUOUS {
        let with_normals = t0 + resolved[0] as i32..t0 + resolved[1] as i32 + 1;
        for t in t0 + read[0] as i32..t0 + read[1] as i32 {
            let r = (t - t0) as usize * W;
            let (row, nrow) = (&mut table[r..r + W], &mut normals[(t - t0) as usize]);
            let base = base_index[t as usize] + lanes.shift;
            // The rows ahead: each step lands in a new row or plane, which the hardware
            // prefetcher does not follow. (The sums are prefetched as the terms are added: a
            // core has only so many line fills in flight, and this loop does little else.)
            let i = lanes.ahead(x, t);
            let with_normal = with_normals.contains(&t);
            prefetch_lines(x.ranks.as_ptr().wrapping_add(i), W);
            if with_normal {
                prefetch_lines(x.normals.as_ptr().wrapping_add(i), W);
            }
            if lanes.all_active(t) {
                let b = base as usize;
                for (out, &rank) in row.iter_mut().zip(&x.ranks[b..b + W]) {
                    *out = Into::<u32>::into(rank) as i32;
                }
                if with_normal {
                    for (l, n) in x.normals[b..b + W].iter().enumerate() {
                        for c in 0..3 {
                            nrow[c][l] = n[c];
                        }
                    }
                }
            } else {
                let active = lanes.active(t);
                for l in 0..W {
                    let i = (base + l as i64) as usize;
                    row[l] = if active[l] {
                        Into::<u32>::into(x.ranks[i]) as i32
                    } else {
                        0
                    };
                    if with_normal {
                        let n = if active[l] { x.normals[i] } else { SKIP_NORMAL };
                        for c in 0..3 {
                            nrow[c][l] = n[c];
                        }
                    }
                }
            }
        }
    } else {
        let n = (t1 - t0) as usize * W;
        table[..n].fill(0);
        normals.fill(SKIP_ROW);
        for l in 0..W {
            let shift = lanes.shift + l as i64 * x.stride;
            for t in lanes.start[l]..lanes.end[l] {
                let i = (base_index[t as usize] + shift) as usize;
                let r = (t - t0) as usize;
                table[r * W + l] = Into::<u32>::into(x.ranks[i]) as i32;
                for (out, &n) in normals[r].iter_mut().zip(&x.normals[i]) {
                    out[l] = n;
                }
            }
        }
    }
}

/// Prefetches every cache line of `count` values from `p` (a row of lanes is seldom aligned to
/// a line, so it spans one line more than its size in lines).
#[inline(always)]
fn prefetch_lines<T>(p: *const T, count: usize) {
    const LINE: usize = 64;
    let offset = p as usize % LINE;
    let first = p.cast::<u8>().wrapping_sub(offset);
    for line in (0..offset + count * std::mem::size_of::<T>()).step_by(LINE) {
        prefetch(first.wrapping_add(line));
    }
}

/// Adds the terms of contiguous row t into the accumulators.
#[inline(always)]
fn add_row<R: Rank>(x: &Ctx<R>, lanes: &Lanes, t: i32, row: &Lane<Accum>, target: &SharedAccum) {
    let base = x.base_index[t as usize] + lanes.shift;
    // SAFETY (both blocks): each voxel written lies on lane l's line, and each line belongs to
    // this group only (see `SharedAccum`). Adding +0.0 (a lane that needed nothing) changes no
    // sum: sums are +0.0 or positive.
    if lanes.all_active(t) {
        let out = unsafe { std::slice::from_raw_parts_mut(target.0.add(base as usize), W) };
        for (a, s) in out.iter_mut().zip(row) {
            a[0] += s[0];
            a[1] += s[1];
        }
    } else {
        let active = lanes.active(t);
        for l in 0..W {
            if active[l] {
                let a = unsafe { &mut *target.0.add((base + l as i64) as usize) };
                a[0] += row[l][0];
                a[1] += row[l][1];
            }
        }
    }
}

/// Adds the group's terms (t-major) into the accumulators a line at a time, for lanes that are
/// not adjacent in memory.
#[inline(always)]
fn add_lines<R: Rank>(
    x: &Ctx<R>,
    lanes: &Lanes,
    steps: std::ops::Range<i32>,
    sums: &[Accum],
    target: &SharedAccum,
) {
    let t0 = lanes.any[0];
    for l in 0..W {
        let shift = lanes.shift + l as i64 * x.stride;
        for t in lanes.start[l].max(steps.start)..lanes.end[l].min(steps.end) {
            // SAFETY: as in `add_row`.
            let a = unsafe { &mut *target.0.add((x.base_index[t as usize] + shift) as usize) };
            let s = sums[(t - t0) as usize * W + l];
            a[0] += s[0];
            a[1] += s[1];
        }
    }
}

/// Level j of the table holds the maximum of level j − 1 over [p, p + 2ʲ), where that block lies
/// inside the steps `read` (elsewhere it is stale and never read: every search's range lies
/// within R of a step that needs light, so inside `read`).
#[inline(always)]
fn build_levels(table: &mut [i32], n_t: usize, levels: usize, read: [usize; 2]) {
    for j in 1..=levels {
        let half = (1 << (j - 1)) * W;
        let Some(end) = (read[1] + 1).checked_sub(1 << j).filter(|&e| e > read[0]) else {
            break;
        };
        let (below, this) = table.split_at_mut(j * n_t * W);
        let below = &below[(j - 1) * n_t * W..];
        let span = read[0] * W..end * W;
        let (low, high) = (
            &below[span.clone()],
            &below[span.start + half..span.end + half],
        );
        for ((out, &a), &b) in this[span].iter_mut().zip(low).zip(high) {
            *out = (a as u32).max(b as u32) as i32;
        }
    }
}

/// The range-max table of one group.
struct Rows<'a> {
    table: &'a [i32],
    n_t: usize,
}

impl Rows<'_> {
    /// Level-0 row at relative step `r`: the ranks of every lane.
    #[inline(always)]
    fn ranks<S: Simd>(&self, r: usize) -> X<S> {
        X::load(self.table[r * W..r * W + W].try_into().unwrap())
    }
}

/// A group's lane ranges, in registers.
struct Bounds<S: Simd> {
    start: X<S>,
    end: X<S>,
    /// The t range that every lane walks ([`Lanes::all`]).
    all: [i32; 2],
}

/// Step t of every lane: forms the weights, resolves what the heuristic window decides, and
/// queues the rest. `blockers` gets the window's blocker (or 0) in each sense. Returns whether
/// any lane needs light at t.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn classify<R: Rank, S: Simd>(
    x: &Ctx<R>,
    bounds: &Bounds<S>,
    t0: i32,
    rows: &Rows,
    t: i32,
    n: &Normals,
    weights: &mut Lane<[f64; 2]>,
    blockers: [&mut Lane<i32>; 2],
    queues: &mut [Queue; 2],
) -> bool {
    // Weights in the two senses, as the line walk forms them: (c, 0) or (0, −c) for c = N·ω,
    // (1, 1) when flat, (0, 0) when not needed.
    let [ox, oy, oz] = x.omega;
    let heuristic = x.c.step_test.is_some();
    let mut tested = [0i32; W];
    let mut need = [[0i32; W]; 2];
    let mut q = [[0i32; W]; 3];
    // Branch-free, so that the loop vectorises.
    for l in 0..W {
        let (a, b, c) = (n[0][l], n[1][l], n[2][l]);
        let skip = a > SKIP_NORMAL_ABOVE;
        let flat = (a == 0.0) & (b == 0.0) & (c == 0.0);
        let cos = a as f64 * ox + b as f64 * oy + c as f64 * oz;
        let w = [cos.max(0.0), (-cos).max(0.0)].map(|w| {
            if skip {
                0.0
            } else if flat {
                1.0
            } else {
                w
            }
        });
        weights[l] = w;
        need[0][l] = -((w[0] > 0.0) as i32);
        need[1][l] = -((w[1] > 0.0) as i32);
        tested[l] = -((heuristic & !skip & !flat) as i32);
        q[0][l] = quantize(a);
        q[1][l] = quantize(b);
        q[2][l] = quantize(c);
    }
    let [forward, reverse] = blockers;
    if need[0].iter().chain(&need[1]).all(|&m| m == 0) {
        *forward = [0; W];
        *reverse = [0; W];
        return false;
    }
    let u = Voxel {
        t,
        rank: rows.ranks((t - t0) as usize),
        normal: q.map(|c| X::load(&c)),
        tested: X::load(&tested),
    };
    // One pass walks each lane in the sense its weight needs (ω where it needs ω); flat voxels,
    // which need both, walk −ω in a second pass.
    let (ahead, behind) = (X::<S>::load(&need[0]), X::<S>::load(&need[1]));
    let direct = x.steps.direct();
    let interior = bounds.all[0] <= t - direct && t + direct < bounds.all[1];
    // (A macro, not a closure: closures do not inherit the caller's target features, so the
    // intrinsics would not inline.)
    macro_rules! walk {
        ($need:expr, $ahead:expr) => {
            X::load(&if interior {
                window::<R, S, true>(x, bounds, t0, rows, &u, $need, $ahead, queues)
            } else {
                window::<R, S, false>(x, bounds, t0, rows, &u, $need, $ahead, queues)
            })
        };
    }
    let found = walk!(ahead.or(behind), ahead);
    let zero = X::splat(0);
    *forward = ahead.select(found, zero).store();
    let both = ahead.and(behind);
    let found = if both.any() {
        both.select(walk!(both, zero), found)
    } else {
        found
    };
    *reverse = ahead.and_not(both).select(zero, found).store();
    true
}

/// The terms of each sense at step t, exactly as the line walk adds them:
/// Σ = (0 + L·w_ω) + L·w_−ω.
#[inline(always)]
fn terms<R>(
    x: &Ctx<R>,
    lanes: &Lanes,
    t: i32,
    weights: &Lane<[f64; 2]>,
    blockers: [&Lane<i32>; 2],
    out: &mut Lane<Accum>,
) {
    let step = x.c.lines.step;
    let radius = x.c.radius;
    let binary = x.c.occlusion == Occlusion::Binary;
    let term = |blocker: i32, ahead: i32, w: f64| -> [f64; 2] {
        let light_max = if binary {
            1.0
        } else {
            radius.min(ahead as f64 * step)
        };
        let blocked = if binary { 0.0 } else { blocker as f64 * step };
        let light = if blocker > 0 { blocked } else { light_max };
        let on = w > 0.0;
        [
            if on { light * w } else { 0.0 },
            if on { light_max * w } else { 0.0 },
        ]
    };
    for l in 0..W {
        let f = term(blockers[0][l], lanes.span_end[l] - 1 - t, weights[l][0]);
        let r = term(blockers[1][l], t - lanes.span_start[l], weights[l][1]);
        out[l] = [f[0] + r[0], f[1] + r[1]];
    }
}

/// The voxels of one step: their t, ranks, fixed-point normals and where the step test applies.
struct Voxel<S: Simd> {
    t: i32,
    rank: X<S>,
    normal: [X<S>; 3],
    tested: X<S>,
}

/// The heuristic window of each lane in `need`, toward higher t where `ahead` is set (the ω
/// sense) and toward lower t elsewhere: returns the steps to the blocker it finds, or 0; lanes
/// it leaves open with a range past it go to the queue of their sense. The window's voxels and
/// the `EXTRA` after it are tested one by one, nearest first: each is a row load, and most
/// blockers past the window lie just past it, so fewer searches are queued; the walk ends once
/// no lane is still open inside its line. Where `INTERIOR`, every lane's line covers the steps
/// tested.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn window<R: Rank, S: Simd, const INTERIOR: bool>(
    x: &Ctx<R>,
    bounds: &Bounds<S>,
    t0: i32,
    rows: &Rows,
    u: &Voxel<S>,
    need: X<S>,
    ahead: X<S>,
    queues: &mut [Queue; 2],
) -> Lane<i32> {
    let zero = X::splat(0);
    if !need.any() {
        return [0; W];
    }
    let t = u.t;
    let n_t = rows.n_t as i32;
    let Levels { reach, lag, .. } = x.steps;
    let direct = x.steps.direct();
    let all = X::splat(-1);
    let mut blocker = zero;
    let mut open = need;
    for k in 1..=direct {
        let (vf, vr) = (t + k, t - k);
        let (in_f, in_r) = (INTERIOR || vf - t0 < n_t, INTERIOR || vr >= t0);
        if !in_f && !in_r {
            break;
        }
        // Outside the group's steps no lane is inside its line; within `INTERIOR` windows every
        // lane is.
        let rank_f = if in_f {
            rows.ranks((vf - t0) as usize)
        } else {
            zero
        };
        let rank_r = if in_r {
            rows.ranks((vr - t0) as usize)
        } else {
            zero
        };
        let inside = if INTERIOR {
            all
        } else {
            let inside_f = if in_f {
                bounds.end.gt(X::splat(vf))
            } else {
                zero
            };
            let inside_r = if in_r {
                bounds.start.gt(X::splat(vr)).not()
            } else {
                zero
            };
            ahead.select(inside_f, inside_r)
        };
        let mut hit = open
            .and(inside)
            .and(ahead.select(rank_f, rank_r).ge_rank(u.rank));
        if x.c.step_test.is_some() && k <= lag {
            // Displacements are symmetric: the pair is looked up by its lower t.
            let at = |low: i32| x.c.near[low as usize * lag as usize + k as usize - 1];
            let df = if in_f { at(t) } else { None };
            let dr = if in_r { at(vr) } else { None };
            if df.is_some() || dr.is_some() {
                let has = |d: Option<[i32; 3]>| X::splat(-(d.is_some() as i32));
                let (df, dr, has) = (
                    df.unwrap_or_default(),
                    dr.unwrap_or_default(),
                    ahead.select(has(df), has(dr)),
                );
                let d = |c: usize| ahead.select(X::splat(df[c]), X::splat(dr[c]));
                let [n0, n1, n2] = u.normal;
                let dot = n0.mul(d(0)).add(n1.mul(d(1))).add(n2.mul(d(2)));
                let excused = u
                    .tested
                    .and(has)
                    .and_not(dot.map(S::abs).gt(X::splat(x.tangent)));
                hit = hit.and_not(excused);
            }
        }
        blocker = hit.select(X::splat(k), blocker);
        open = if INTERIOR { open } else { open.and(inside) }.and_not(hit);
        if !open.any() {
            break;
        }
    }
    // The range past those, from its near end to its far end, relative to t0.
    let first = x.steps.first();
    let (near_f, far_f) = (
        X::splat(t + first),
        X::splat(t + reach).min(bounds.end.sub(X::splat(1))),
    );
    let (near_r, far_r) = (X::splat(t - first), X::splat(t - reach).max(bounds.start));
    let empty = ahead.select(near_f.gt(far_f), far_r.gt(near_r));
    let pending = need.and(blocker.eq(zero)).and_not(empty);
    if pending.any() {
        let slots = X::<S>::splat((t - t0) * W as i32).add(X::load(&LANE_INDEX));
        let [qf, qr] = queues;
        for r in 0..W / S::LANES {
            let (p, a) = (pending.reg(r), ahead.reg(r));
            qf.push::<S>(S::and(p, a), slots.reg(r));
            qr.push::<S>(S::and_not(p, a), slots.reg(r));
        }
    }
    blocker.store()
}

/// Runs the queued searches of one sense, W at a time in lockstep. [`Queue::keep_blocked`]
/// has checked each one's range with two blocks of 2ʲ and placed it at the first step the near
/// block leaves open; the blocker then lies within 2ʲ steps of it, and a descent through the
/// levels below j finds it: at each level the block of 2ᴸ steps from the position is skipped
/// when it lies within the range and holds only lower ranks. Every search takes the same
/// reads, one per level, so the lanes need no bookkeeping and the groups of W overlap. Writes
/// the steps to each blocker into `out` at its slot (slots of searches that find none keep
/// their 0).
#[inline(always)]
fn search<S: Simd, const REVERSE: bool>(
    rows: &Rows,
    queue: &mut Queue,
    (lanes, steps): (&Lanes, &Levels),
    out: &mut [i32],
    top: i32,
) {
    let table = rows.table;
    let plane = (rows.n_t * W) as i32;
    let kept = queue.keep_blocked::<S, REVERSE>(table, plane, lanes, steps);
    let one = X::<S>::splat(1);
    let zero = X::<S>::splat(0);
    let width = X::<S>::splat(W as i32);
    let (lane_bits, lane_shift) = (X::splat(W as i32 - 1), X::splat(W.ilog2() as i32));
    for i in (0..kept.len).step_by(W) {
        // (A macro, not a closure: see `classify`.)
        macro_rules! field {
            ($f:ident) => {
                X::<S>::load(kept.$f[i..i + W].try_into().unwrap())
            };
        }
        let (mut p, far, rank, slot) = (field!(pos), field!(far), field!(rank), field!(slot));
        let lane = slot.and(lane_bits);
        for level in (0..top).rev() {
            let size = X::splat(1 << level);
            let (block, inside) = if REVERSE {
                let block = p.sub(size).add(one);
                (block, far.gt(block).not())
            } else {
                (p, p.add(size).sub(one).gt(far).not())
            };
            let index = X::splat(level * plane).add(block.mul(width)).add(lane);
            let m = X::gather(table, inside.select(index, zero));
            let pass = inside.and_not(m.ge_rank(rank));
            let moved = if REVERSE { p.sub(size) } else { p.add(size) };
            p = pass.select(moved, p);
        }
        let steps = p.sub(slot.zip(lane_shift, S::shr)).map(S::abs).store();
        let slots = slot.store();
        for l in 0..W.min(kept.len - i) {
            out[slots[l] as usize] = steps[l];
        }
    }
}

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
