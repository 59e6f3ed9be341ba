//! The terms: L·c and L_max·c of each lane's voxel in both senses, added into the sums.

use super::*;

/// Adds the terms of contiguous row t into the accumulators.
#[inline(always)]
pub(super) fn add_row<R: Rank, S: Simd>(
    x: &Ctx<R>,
    lanes: &Lanes,
    t: i32,
    row: &Lane<Accum>,
    target: &SharedAccum,
) {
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
        // Only the active lanes, found from their bits: a lane outside its line may hold a voxel
        // of another group's line, which another thread may be adding to.
        let mut active = lanes.active_bits::<S>(t);
        while active != 0 {
            let l = active.trailing_zeros() as usize;
            active &= active - 1;
            let a = unsafe { &mut *target.0.add((base + l as i64) as usize) };
            a[0] += row[l][0];
            a[1] += row[l][1];
        }
    }
}

/// Adds the group's terms (t-major) into the accumulators a line at a time, for lanes that are
/// not adjacent in memory.
#[inline(always)]
pub(super) fn add_lines<R: Rank>(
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

/// The terms of each sense at step t, exactly as the line walk adds them:
/// Σ = (0 + L·w_ω) + L·w_−ω.
#[inline(always)]
pub(super) fn terms<R>(
    x: &Ctx<R>,
    lanes: &Lanes,
    t: i32,
    weights: [&Lane<f64>; 2],
    blockers: [&Lane<i32>; 2],
    out: &mut Lane<Accum>,
) {
    if x.c.occlusion == Occlusion::Binary {
        terms_of::<R, true>(x, lanes, t, weights, blockers, out)
    } else {
        terms_of::<R, false>(x, lanes, t, weights, blockers, out)
    }
}

/// [`terms`] for binary occlusion or not. Every choice is between two f64 values on an f64
/// compare, and there is no `f64::min` (whose NaN rule costs instructions; no operand is NaN
/// here, so a compare gives the same bits), so that the loop vectorises with SSE2 too, where
/// it otherwise ran a lane at a time with branches.
#[inline(always)]
fn terms_of<R, const BINARY: bool>(
    x: &Ctx<R>,
    lanes: &Lanes,
    t: i32,
    weights: [&Lane<f64>; 2],
    blockers: [&Lane<i32>; 2],
    out: &mut Lane<Accum>,
) {
    let step = x.c.lines.step;
    let radius = x.c.radius;
    let term = |blocker: i32, ahead: i32, w: f64| -> [f64; 2] {
        let (blocked, light_max) = if BINARY {
            (0.0, 1.0)
        } else {
            let reach = ahead as f64 * step;
            let light_max = if reach < radius { reach } else { radius };
            (blocker as f64 * step, light_max)
        };
        // Blockers are steps (> 0) or 0 for none.
        let light = if blocker as f64 > 0.0 {
            blocked
        } else {
            light_max
        };
        // A sense the line walk skips (w = 0) gives ±0 here, which changes no sum: light is
        // finite, and a ±0 added to a sum (+0 or positive) leaves it as it was.
        [light * w, light_max * w]
    };
    for l in 0..W {
        let f = term(blockers[0][l], lanes.span_end[l] - 1 - t, weights[0][l]);
        let r = term(blockers[1][l], t - lanes.span_start[l], weights[1][l]);
        out[l] = [f[0] + r[0], f[1] + r[1]];
    }
}

/// Forms the terms of the `resolved` steps where some lane `needs` light and adds them to the
/// accumulators: contiguous lanes as each step's terms are formed, strided ones kept in `sums`
/// and added a line at a time, in memory order. A step where no lane needs light adds nothing.
#[inline(always)]
pub(super) fn add_terms<R: Rank, S: Simd, const CONTIGUOUS: bool>(
    x: &Ctx<R>,
    lanes: &Lanes,
    resolved: std::ops::Range<i32>,
    needs: &[bool],
    (weights, [forward, reverse], sums): ([&[f64]; 2], [&[i32]; 2], &mut [Accum]),
    target: &SharedAccum,
) {
    let t0 = lanes.any[0];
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
            lanes,
            t,
            weights.map(|w| w[r..r + W].try_into().unwrap()),
            [
                forward[r..r + W].try_into().unwrap(),
                reverse[r..r + W].try_into().unwrap(),
            ],
            &mut row,
        );
        if CONTIGUOUS {
            // The sums a few rows on (see `load`).
            prefetch_lines(target.0.wrapping_add(lanes.ahead(x, t)), W);
            add_row::<R, S>(x, lanes, t, &row, target);
        } else {
            sums[r..r + W].copy_from_slice(&row);
        }
    }
    if !CONTIGUOUS {
        add_lines(x, lanes, resolved, sums, target);
    }
}
