//! Copy-in: which steps a group needs ([`needed_steps`], from the need bits or the normals) and
//! copying its ranks and normals into t-major rows of W lanes, with prefetching.

use super::*;

/// The first and last step of a group (relative) where some lane needs light, from the run's
/// need bits; `needs` gets, for each of the group's steps, whether any lane does. None when no
/// lane needs any.
#[inline(always)]
pub(super) fn needed_steps<R, S: Simd>(
    x: &Ctx<R>,
    lanes: &Lanes,
    bits: &NeedBits,
    needs: &mut [bool],
) -> Option<[usize; 2]> {
    let [t0, t1] = lanes.any;
    let at = |t: i32| {
        let b = bits.lanes(x.base_index[t as usize] + lanes.shift);
        if lanes.all_active(t) {
            b
        } else {
            b & u64::from(lanes.active_bits::<S>(t))
        }
    };
    let mut steps: Option<[usize; 2]> = None;
    for (r, t) in (t0..t1).enumerate() {
        needs[r] = at(t) != 0;
        if needs[r] {
            steps = Some([steps.map_or(r, |[first, _]| first), r]);
        }
    }
    steps
}

/// The first and last step of a group (relative) where some lane needs light: its normal is
/// not [`SKIP_NORMAL`]. None when no lane needs any.
#[inline(always)]
pub(super) fn needed_rows(normals: &[Normals]) -> Option<[usize; 2]> {
    let needs = |n: &Normals| n[0].iter().any(|&a| a <= SKIP_NORMAL_ABOVE);
    let first = normals.iter().position(needs)?;
    let last = normals.iter().rposition(needs)?;
    Some([first, last])
}

/// The normals of one step, a component at a time.
pub(super) type Normals = [Lane<f32>; 3];

/// The normals of a step where no lane has a voxel: [`SKIP_NORMAL`], needing no light.
pub(super) const SKIP_ROW: Normals = [
    [SKIP_NORMAL[0]; W],
    [SKIP_NORMAL[1]; W],
    [SKIP_NORMAL[2]; W],
];

/// A rank as the table holds it: its u32 bits with the top bit flipped, so that comparing two
/// as signed numbers (one instruction on every instruction set, where SSE2 and AVX2 have no
/// unsigned compare) orders them as the ranks.
#[inline(always)]
pub(super) fn biased<R: Rank>(rank: R) -> i32 {
    (Into::<u32>::into(rank) ^ 1 << 31) as i32
}

/// Steps ahead that [`load`] and the adding of the terms prefetch along contiguous rows.
pub(super) const PREFETCH_AHEAD: i32 = 4;

/// Copies the group's ranks ([`biased`]) into level 0 of the table and its normals into
/// `normals`, t-major with the lanes contiguous. Where a lane has no voxel the rank is 0 (never
/// read as one: every read is bounded by the lane's own range) and the normal [`SKIP_NORMAL`]
/// (no light needed). Contiguous lanes are copied a row of W at a time; strided ones a line at a
/// time, which walks memory in order along the dominant axis x.
///
/// Contiguous lanes copy only the ranks of the relative steps `read` and the normals of the
/// steps `resolved` (inclusive); strided ones copy every step.
#[inline(always)]
pub(super) fn load<R: Rank, S: Simd, const CONTIGUOUS: bool>(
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
                copy_row::<R, S>(x, base as usize, row, nrow, with_normal);
            } else if base >= 0 && base as usize + W <= x.ranks.len() {
                // A row partly inside the grid: its lanes outside (whose voxels lie in the
                // neighbouring row or plane) are copied too, then overwritten: cheaper than
                // testing each lane as it is copied.
                copy_row::<R, S>(x, base as usize, row, nrow, with_normal);
                clear_outside::<S>(lanes, t, row, nrow, with_normal);
            } else {
                let active = lanes.active_bits::<S>(t);
                for l in 0..W {
                    let i = (base + l as i64) as usize;
                    let on = active >> l & 1 != 0;
                    row[l] = if on { biased(x.ranks[i]) } else { 0 };
                    if with_normal {
                        let n = if on { x.normals[i] } else { SKIP_NORMAL };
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
                table[r * W + l] = biased(x.ranks[i]);
                for (out, &n) in normals[r].iter_mut().zip(&x.normals[i]) {
                    out[l] = n;
                }
            }
        }
    }
}

/// Copies the W ranks ([`biased`]) and, `with_normal`, normals from linear index `b` on into a
/// row of the table and of the normals.
#[inline(always)]
fn copy_row<R: Rank, S: Simd>(
    x: &Ctx<R>,
    b: usize,
    row: &mut [i32],
    nrow: &mut Normals,
    with_normal: bool,
) {
    // (As arrays of W: over the slices, the loop was unrolled into 32 scalar copies.)
    let (out, ranks): (&mut Lane<i32>, &Lane<R>) = (
        (&mut row[..W]).try_into().unwrap(),
        x.ranks[b..b + W].try_into().unwrap(),
    );
    for l in 0..W {
        out[l] = biased(ranks[l]);
    }
    if with_normal {
        let [nx, ny, nz] = nrow;
        for l in (0..W).step_by(S::LANES) {
            S::deinterleave(
                &x.normals[b + l..],
                [&mut nx[l..], &mut ny[l..], &mut nz[l..]],
            );
        }
    }
}

/// Sets the lanes of a row that lie outside their line at step t to rank 0 and, `with_normal`,
/// [`SKIP_NORMAL`]: a register at a time, by blends, in fewer instructions than a loop over the
/// lanes outside (such rows are common at the ends of an oblique sweep's groups).
#[inline(always)]
fn clear_outside<S: Simd>(
    lanes: &Lanes,
    t: i32,
    row: &mut [i32],
    nrow: &mut Normals,
    with_normal: bool,
) {
    // (Splat where used: an intrinsic in `map`'s closure would not inherit the target feature.)
    let skip = SKIP_NORMAL.map(|c| c.to_bits() as i32);
    for l in (0..W).step_by(S::LANES) {
        let inside = lanes.inside::<S>(t, l);
        S::store(
            S::select(inside, S::load(&row[l..]), S::splat(0)),
            &mut row[l..],
        );
        if with_normal {
            for (c, skip) in skip.iter().enumerate() {
                // SAFETY: [f32; W] and [i32; W] have one size and alignment, and every bit
                // pattern is valid for both.
                let bits = unsafe { &mut *(&mut nrow[c] as *mut Lane<f32>).cast::<Lane<i32>>() };
                S::store(
                    S::select(inside, S::load(&bits[l..]), S::splat(*skip)),
                    &mut bits[l..],
                );
            }
        }
    }
}

/// Prefetches every cache line of `count` values from `p` (a row of lanes is seldom aligned to
/// a line, so it spans one line more than its size in lines).
#[inline(always)]
pub(super) fn prefetch_lines<T>(p: *const T, count: usize) {
    const LINE: usize = 64;
    let offset = p as usize % LINE;
    let first = p.cast::<u8>().wrapping_sub(offset);
    for line in (0..offset + count * std::mem::size_of::<T>()).step_by(LINE) {
        prefetch(first.wrapping_add(line));
    }
}
