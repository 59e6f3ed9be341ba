//! The CPU sweep (§3.3.2): [`Sweeper`] runs one sweep with a [`Walk`]. The default is the
//! lockstep walk of [`super::lockstep`] (32 lines at a time in SIMD lanes); this module holds the
//! line-by-line walk it replaced, kept as the baseline it is tested against bit for bit
//! (`tests/walks.rs`) and timed against (`vicinity bench`): one call of `sweep_line` per
//! discrete line, in parallel over lines, shaped like the GPU kernel `shaders/sweep.wgsl` (one
//! invocation per line and sense).
//!
//! ## The walk
//! A line's voxels are numbered p = 0..m in the sense being served. The blocker of u = p is the
//! first v > p with ρ(v) ≥ ρ(u) that the step heuristic does not excuse. The heuristic can excuse
//! v only within K = ⌊D/s_a⌋ steps (each step moves s_a along the dominant axis), so:
//!
//! 1. the K voxels after u are tested one by one (rank, then the exact integer heuristic);
//! 2. beyond them, the blocker is simply the first v ≥ p + K + 1 with ρ(v) ≥ ρ(u). Walking the
//!    line backwards, a stack (the *chain*) holds the records of the suffix starting K + 1 voxels
//!    ahead of u: the positions whose rank exceeds every rank before them, nearest on top with
//!    ranks strictly increasing downwards. The first v with ρ(v) ≥ ρ(u) is always such a record,
//!    so it is the first chain entry (from the top) with rank ≥ rank(u).
//!
//! Pushing a voxel pops the entries it hides (rank ≤ its own), so each voxel is pushed and popped
//! once and a query scans only entries that a push within the next K steps pops: O(K + 1)
//! amortised per voxel, independent of r. Entries more than R = ⌊r/λ⌋ steps ahead can only ever
//! answer "unblocked within r" and are dropped from the bottom, so the chain never holds more
//! than R − K entries (the bound the GPU's fixed-depth stack is sized by) nor more entries than
//! the line has distinct values.
//!
//! Both senses of the line are walked in turn by one call, serving ω and −ω of the pair (the GPU
//! walks each sense in its own dispatch, so two invocations never add into one voxel at once).

use rayon::prelude::*;

use glam::DVec3;

use std::sync::OnceLock;

use super::lockstep::{self, Isa, Layout, NeedBits};
use super::sums::{Order, Sums, YFirst};
use crate::field::{Field, Ranks, SKIP_NORMAL};
use crate::heuristic::{quantize_normal, StepTest};
use crate::lines::LineSet;
use crate::params::{Occlusion, Resolved};

/// How the CPU walks the lines of a sweep. Every walk gives the same sums, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Walk {
    /// One line at a time with the stack below: the baseline, kept to test and time against.
    Scalar,
    /// [`lockstep::LANES`] adjacent lines at a time (see [`super::lockstep`]).
    Lockstep(Isa),
}

impl Walk {
    /// The fastest walk this CPU supports (detected at run time).
    pub fn best() -> Walk {
        Walk::Lockstep(Isa::detect())
    }

    /// Every walk this CPU can run.
    pub fn supported() -> Vec<Walk> {
        [
            Walk::Scalar,
            Walk::Lockstep(Isa::Portable),
            Walk::Lockstep(Isa::Sse2),
            Walk::Lockstep(Isa::Neon),
            Walk::Lockstep(Isa::Avx2),
            Walk::Lockstep(Isa::Avx512),
        ]
        .into_iter()
        .filter(|w| match w {
            Walk::Scalar => true,
            Walk::Lockstep(isa) => isa.is_supported(),
        })
        .collect()
    }
}

impl std::fmt::Display for Walk {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Walk::Scalar => f.write_str("scalar"),
            Walk::Lockstep(isa) => write!(f, "lockstep-{}", isa.name()),
        }
    }
}

impl std::str::FromStr for Walk {
    type Err = crate::error::Error;

    /// The names [`Walk`]'s `Display` writes: `scalar`, `lockstep-portable`, `lockstep-sse2`,
    /// `lockstep-neon`, `lockstep-avx2`, `lockstep-avx512`.
    fn from_str(s: &str) -> crate::error::Result<Walk> {
        match s {
            "scalar" => Ok(Walk::Scalar),
            "lockstep-portable" => Ok(Walk::Lockstep(Isa::Portable)),
            "lockstep-sse2" => Ok(Walk::Lockstep(Isa::Sse2)),
            "lockstep-neon" => Ok(Walk::Lockstep(Isa::Neon)),
            "lockstep-avx2" => Ok(Walk::Lockstep(Isa::Avx2)),
            "lockstep-avx512" => Ok(Walk::Lockstep(Isa::Avx512)),
            _ => Err(crate::error::Error::InvalidParameter(format!(
                "unknown CPU walk {s:?}: expected scalar, lockstep-portable, lockstep-sse2, lockstep-neon, lockstep-avx2 or lockstep-avx512"
            ))),
        }
    }
}

/// Runs single sweeps on the CPU (one direction pair each) over a prepared field.
pub struct Sweeper<'a> {
    field: &'a Field,
    resolved: &'a Resolved,
    walk: Walk,
    /// The field with y fastest, made on the first lockstep sweep along x.
    y_first: OnceLock<YFirst>,
    /// Which voxels need light, in the field's order and in the y-first copy's, for a field
    /// that leaves some out ([`Field::needed`]); made on the first lockstep sweep that uses one.
    needs: [OnceLock<Option<NeedBits>>; 2],
}

impl<'a> Sweeper<'a> {
    /// Sweeps with the fastest walk this CPU supports.
    pub fn new(field: &'a Field, resolved: &'a Resolved) -> Self {
        Sweeper::with_walk(field, resolved, Walk::best())
    }

    /// Sweeps with `walk`; a lockstep walk this CPU lacks falls back to the portable one.
    pub fn with_walk(field: &'a Field, resolved: &'a Resolved, walk: Walk) -> Self {
        let walk = match walk {
            Walk::Lockstep(isa) if !isa.is_supported() => Walk::Lockstep(Isa::Portable),
            w => w,
        };
        Sweeper {
            field,
            resolved,
            walk,
            y_first: OnceLock::new(),
            needs: Default::default(),
        }
    }

    /// The walk this sweeper uses.
    pub fn walk(&self) -> Walk {
        self.walk
    }

    /// Adds the sweep of the pair ±w into `sums` (Σ L·c, Σ L_max·c per voxel).
    pub fn sweep(&self, w: DVec3, sums: &mut Sums) {
        let field = self.field;
        let lines = field.lines(w);
        let mut consts = SweepConsts::new(&lines, self.resolved);
        consts.floor = field.floor;
        let isa = match self.walk {
            Walk::Lockstep(isa) if lockstep::fits(&consts) => isa,
            _ => {
                let accum = sums.in_order(Order::Plain);
                return match &field.ranks {
                    Ranks::U8(r) => sweep(&consts, r, field, accum),
                    Ranks::U16(r) => sweep(&consts, r, field, accum),
                    Ranks::U32(r) => sweep(&consts, r, field, accum),
                };
            }
        };
        let [nx, ny, _] = field.dims;
        // Along x, adjacent lanes are lines with adjacent y keys: adjacent in memory only in the
        // y-first copy.
        let y_first = lines.axis == 0 && ny > 1;
        let (ranks, normals, base_index, strides, order);
        let y_base: Vec<i64>;
        if y_first {
            let copy = self.y_first.get_or_init(|| YFirst::new(field));
            let plane = (nx * ny) as i64;
            y_base = (0..lines.base_index.len())
                .map(|t| {
                    (t as i64 - lines.t_origin as i64) * ny as i64
                        + lines.offsets[0][t] as i64
                        + lines.offsets[1][t] as i64 * plane
                })
                .collect();
            (ranks, normals, base_index) = (&copy.ranks, &copy.normals[..], &y_base[..]);
            (strides, order) = ([1, plane], Order::YFirst);
        } else {
            (ranks, normals, base_index) =
                (&field.ranks, &field.normals[..], &lines.base_index[..]);
            (strides, order) = (lines.strides, Order::Plain);
        }
        let needs = self.needs[(order == Order::YFirst) as usize]
            .get_or_init(|| field.needed.is_some().then(|| NeedBits::new(normals)))
            .as_ref();
        let accum = sums.in_order(order);
        macro_rules! run {
            ($r:expr) => {
                lockstep::sweep(
                    &consts,
                    Layout {
                        ranks: $r,
                        normals,
                        base_index,
                        strides,
                        needs,
                    },
                    accum,
                    isa,
                )
            };
        }
        match ranks {
            Ranks::U8(r) => run!(r),
            Ranks::U16(r) => run!(r),
            Ranks::U32(r) => run!(r),
        }
    }
}

/// Per-sweep constants.
#[derive(Debug, Clone)]
pub struct SweepConsts<'a> {
    pub lines: &'a LineSet,
    pub occlusion: Occlusion,
    /// Vicinity radius r in physical units.
    pub radius: f64,
    /// R = the largest k with k·λ ≤ r.
    pub reach: usize,
    pub step_test: Option<&'a StepTest>,
    /// K, the heuristic window along this sweep's dominant axis (0 without the heuristic).
    pub lag: usize,
    /// Ranks below this neither need light nor block (see [`Field::floor`]); 0 walks all.
    pub floor: u32,
    /// For each t and k in 1..=K: the fixed-point displacement from line voxel t to t + k when
    /// it passes the distance test (the same for every line of the sweep), at t·K + k − 1.
    pub(crate) near: Vec<Option<[i32; 3]>>,
}

impl<'a> SweepConsts<'a> {
    pub fn new(lines: &'a LineSet, resolved: &'a Resolved) -> Self {
        let step_test = resolved.step_test.as_ref();
        let lag = resolved.lag(lines.axis);
        let n_a = lines.base_index.len();
        let near = match step_test {
            Some(test) => (0..n_a)
                .flat_map(|t| (1..=lag).map(move |k| (t, k)))
                .map(|(t, k)| {
                    (t + k < n_a)
                        .then(|| test.near(displacement(lines, t as u32, (t + k) as u32)))
                        .flatten()
                })
                .collect(),
            None => Vec::new(),
        };
        SweepConsts {
            lines,
            occlusion: resolved.occlusion,
            radius: resolved.radius,
            reach: resolved.reach(lines.step),
            step_test,
            lag,
            floor: 0,
            near,
        }
    }
}

/// Rank types: u8, u16 or u32.
pub trait Rank: Copy + Ord + Default + Send + Sync + Into<u32> + 'static {}
impl Rank for u8 {}
impl Rank for u16 {}
impl Rank for u32 {}

/// Σ L·c and Σ L_max·c per voxel.
pub type Accum = [f64; 2];

/// Adds one sweep (ω and −ω) into `accum`, in parallel over the lines.
pub fn sweep<R: Rank>(consts: &SweepConsts, ranks: &[R], field: &Field, accum: &mut [Accum]) {
    let target = SharedAccum(accum.as_mut_ptr());
    (0..consts.lines.line_count())
        .into_par_iter()
        .with_min_len(32)
        .for_each_init(Scratch::default, |scratch, line| {
            sweep_line(consts, line, ranks, field, scratch, &target)
        });
}

/// A raw pointer to the accumulators, shared by the line workers.
pub(crate) struct SharedAccum(pub(crate) *mut Accum);
// SAFETY: the lines of one LineSet are disjoint (each voxel lies on exactly one line, tested in
// `lines::tests` for every direction count on odd sizes), so no two workers touch one element.
unsafe impl Sync for SharedAccum {}

/// Per-worker buffers, reused from line to line.
#[derive(Default)]
struct Scratch<R> {
    index: Vec<usize>,
    rank: Vec<R>,
    /// Weight of each voxel in the two senses: (c, 0) or (0, −c) for c = N·ω, (1, 1) when flat.
    weight: Vec<[f64; 2]>,
    /// Fixed-point normal for the step heuristic; None for a flat voxel.
    normal: Vec<Option<[i32; 3]>>,
    sum: Vec<Accum>,
    chain: Vec<(u32, R)>,
}

fn sweep_line<R: Rank>(
    consts: &SweepConsts,
    line: usize,
    ranks: &[R],
    field: &Field,
    s: &mut Scratch<R>,
    target: &SharedAccum,
) {
    let lines = consts.lines;
    let Some(l) = lines.line(line) else { return };
    let omega = lines.omega;
    let m = l.len();
    s.index.clear();
    s.rank.clear();
    s.weight.clear();
    s.normal.clear();
    let heuristic = consts.step_test.is_some();
    let (normals, needed) = (&field.normals, field.needed.as_deref());
    for &base in &lines.base_index[l.start..l.end] {
        let idx = (base + l.shift) as usize;
        let r = ranks[idx];
        // Light not needed: reading the normal would be wasted.
        let skip = needed.is_some_and(|needed| !needed[idx]);
        let n = if skip { SKIP_NORMAL } else { normals[idx] };
        s.index.push(idx);
        s.rank.push(r);
        let c = n[0] as f64 * omega.x + n[1] as f64 * omega.y + n[2] as f64 * omega.z;
        let flat = n == [0.0; 3];
        s.weight.push(if skip {
            [0.0, 0.0]
        } else if flat {
            [1.0, 1.0]
        } else {
            [c.max(0.0), (-c).max(0.0)]
        });
        if heuristic {
            s.normal.push((!flat && !skip).then(|| quantize_normal(n)));
        }
    }
    // Only voxels with light to compute are queried; the walk of each sense starts R steps
    // past the last of them (nothing further can block one) and ends at the first.
    let needed = |w: &[f64; 2]| w[0] > 0.0 || w[1] > 0.0;
    let (Some(first), Some(last)) = (
        s.weight.iter().position(needed),
        s.weight.iter().rposition(needed),
    ) else {
        return;
    };
    s.sum.clear();
    s.sum.resize(m, [0.0; 2]);
    // L_max measures to where the line leaves the grid, past a cropped walk's end.
    let [span_start, span_end] = lines.line_span(line);
    let reach = consts.reach;
    let forward = [first, (last + reach).min(m - 1)];
    let reverse = [m - 1 - last, (m - 1 - first + reach).min(m - 1)];
    walk::<R, false>(consts, l.start, m, span_end - 1 - l.start, forward, s);
    walk::<R, true>(consts, l.start, m, l.end - 1 - span_start, reverse, s);
    for (&idx, sum) in s.index.iter().zip(&s.sum) {
        // SAFETY: `idx` lies on this line only (see `SharedAccum`).
        unsafe {
            let a = &mut *target.0.add(idx);
            a[0] += sum[0];
            a[1] += sum[1];
        }
    }
}

/// Resolves every voxel of one sense of a line: ω when `REVERSE` is false (walk position p is
/// line voxel p), −ω when it is true (walk position p is line voxel m − 1 − p). `t0` is the
/// dominant-axis index of line voxel 0; the line runs on for `tail` − p steps past position p
/// (m − 1 − p unless the walk is cropped). Positions `range[0]..=range[1]` are walked, and
/// queried where their weight is positive.
#[inline(always)]
fn walk<R: Rank, const REVERSE: bool>(
    consts: &SweepConsts,
    t0: usize,
    m: usize,
    tail: usize,
    range: [usize; 2],
    s: &mut Scratch<R>,
) {
    let at = |p: usize| if REVERSE { m - 1 - p } else { p };
    let sense = REVERSE as usize;
    let lines = consts.lines;
    let step = lines.step;
    let reach = consts.reach;
    let lag = consts.lag;
    let window = lag.min(reach);
    let Scratch {
        rank,
        weight,
        normal,
        sum,
        chain,
        ..
    } = s;
    chain.clear();
    let mut bottom = 0usize;
    for p in (range[0]..=range[1]).rev() {
        // The chain covers the suffix starting `lag + 1` voxels ahead of p.
        let q = p + lag + 1;
        // Voxels below the floor block no voxel that is computed: left off the chain.
        if q < m && rank[at(q)].into() >= consts.floor {
            let rq = rank[at(q)];
            while chain.len() > bottom && chain[chain.len() - 1].1 <= rq {
                chain.pop();
            }
            chain.push((q as u32, rq));
        }
        while bottom < chain.len() && chain[bottom].0 as usize > p + reach {
            bottom += 1;
        }
        if bottom == chain.len() {
            chain.clear();
            bottom = 0;
        }

        let j = at(p);
        let wgt = weight[j][sense];
        if wgt <= 0.0 {
            continue;
        }
        let ru = rank[j];
        // Voxels past a cropped walk's end are below every needed value: never blockers.
        let ahead = m - 1 - p;
        // 1. The heuristic window, voxel by voxel.
        let mut blocker = None;
        for k in 1..=window.min(ahead) {
            let v = at(p + k);
            if rank[v] < ru {
                continue;
            }
            let excused = match (consts.step_test, normal.get(j).copied().flatten()) {
                (Some(test), Some(nq)) => {
                    // Displacements between u and v are symmetric: look up the pair by the lower t.
                    let t = t0 + j.min(v);
                    consts.near[t * lag + k - 1].is_some_and(|d| test.in_tangent_plane(nq, d))
                }
                _ => false,
            };
            if !excused {
                blocker = Some(k);
                break;
            }
        }
        // 2. Beyond the window: the first chain record at least as dense as u.
        if blocker.is_none() {
            blocker = chain[bottom..]
                .iter()
                .rev()
                .find(|e| e.1 >= ru)
                .map(|e| e.0 as usize - p);
        }
        let (light, light_max) = match consts.occlusion {
            Occlusion::Binary => (if blocker.is_some() { 0.0 } else { 1.0 }, 1.0),
            Occlusion::Partial => {
                let light_max = consts.radius.min((tail - p) as f64 * step);
                (blocker.map_or(light_max, |k| k as f64 * step), light_max)
            }
        };
        sum[j][0] += light * wgt;
        sum[j][1] += light_max * wgt;
    }
}

/// Voxel displacement (x, y, z) from the line voxel at t_u to the one at t_v.
#[inline]
pub fn displacement(lines: &LineSet, tu: u32, tv: u32) -> [i32; 3] {
    let (tu, tv) = (tu as usize, tv as usize);
    let mut d = [0i32; 3];
    d[lines.axis] = tv as i32 - tu as i32;
    for s in 0..2 {
        d[lines.others[s]] = lines.offsets[s][tv] - lines.offsets[s][tu];
    }
    d
}
