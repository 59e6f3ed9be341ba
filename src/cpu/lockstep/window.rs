//! A step of every lane: the weights, the heuristic window tested voxel by voxel, and what is
//! left queued for a search.

use super::*;

/// A group's lane ranges, in registers.
pub(super) struct Bounds<S: Simd> {
    pub(super) start: X<S>,
    pub(super) end: X<S>,
    /// The t range that every lane walks ([`Lanes::all`]).
    pub(super) all: [i32; 2],
}

/// Step t of every lane: forms the weights, resolves what the heuristic window decides, and
/// queues the rest. `blockers` gets the window's blocker (or 0) in each sense. Returns whether
/// any lane needs light at t.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn classify<R: Rank, S: Simd>(
    x: &Ctx<R>,
    bounds: &Bounds<S>,
    t0: i32,
    rows: &Rows,
    t: i32,
    n: &Normals,
    weights: [&mut Lane<f64>; 2],
    blockers: [&mut Lane<i32>; 2],
    queues: &mut [Queue; 2],
) -> bool {
    // Weights in the two senses, as the line walk forms them: (c, 0) or (0, −c) for c = N·ω,
    // (1, 1) when flat, (0, 0) when not needed.
    let [ox, oy, oz] = x.omega;
    let heuristic = x.c.step_test.is_some();
    let mut tested = [0i32; W];
    let mut need = [[0i32; W]; 2];
    let mut q = [[0i32; W]; 2];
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
        (weights[0][l], weights[1][l]) = (w[0], w[1]);
        need[0][l] = -((w[0] > 0.0) as i32);
        need[1][l] = -((w[1] > 0.0) as i32);
        tested[l] = -((heuristic & !skip & !flat) as i32);
        // x and y as the 16-bit halves of one lane, z alone (|q| ≤ 2¹⁴): see `Voxel`.
        [q[0][l], q[1][l]] = pack16([quantize(a), quantize(b), quantize(c)]);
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
        normal: [X::load(&q[0]), X::load(&q[1])],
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

/// The voxels of one step: their t, ranks, fixed-point normals and where the step test applies.
/// A normal's x and y are the low and high 16-bit halves of one lane and its z the low half of
/// another (its high half 0), so the step test's dot product is two [`Simd::dot16`]: every
/// component lies within ±2¹⁴ and every displacement's within ±(2¹⁴ + 1), so each product and
/// the sum are exact, the line walk's i32 dot bit for bit.
pub(super) struct Voxel<S: Simd> {
    pub(super) t: i32,
    pub(super) rank: X<S>,
    pub(super) normal: [X<S>; 2],
    pub(super) tested: X<S>,
}

/// A vector's x and y as the low and high 16-bit halves of one lane and its z as the low half
/// of another, as [`Voxel`] holds its normals.
#[inline(always)]
fn pack16([x, y, z]: [i32; 3]) -> [i32; 2] {
    [(x & 0xffff) | (y << 16), z & 0xffff]
}

/// The step test's displacements from step t at one k in the two senses, to t + k and to
/// t − k, each [`pack16`]ed: forward xy, z, then reverse xy, z; 0 in a sense that has none (the
/// step lies outside every line, or fails the distance test). `has` holds, per sense, −1 where
/// it has one and 0 where not: a lane mask once splat, so that the window picks each lane's
/// without a branch on which senses have one.
#[derive(Clone, Copy)]
pub(super) struct Displacements {
    packed: [i32; 4],
    has: [i32; 2],
}

impl Displacements {
    /// Every step's pairs for k in 1..=K, at t·K + k − 1, from the sweep's displacements
    /// (which hold a pair once, by its lower t). Empty without the step test.
    pub(super) fn table(c: &SweepConsts) -> Vec<Displacements> {
        if c.step_test.is_none() {
            return Vec::new();
        }
        let (lag, n_a) = (c.lag, c.lines.base_index.len());
        let at = |low: usize, k: usize| c.near[low * lag + k - 1];
        (0..n_a)
            .flat_map(|t| (1..=lag).map(move |k| (t, k)))
            .map(|(t, k)| {
                let forward = at(t, k);
                let reverse = t.checked_sub(k).and_then(|low| at(low, k));
                let (f, r) = (forward.unwrap_or_default(), reverse.unwrap_or_default());
                let ([fxy, fz], [rxy, rz]) = (pack16(f), pack16(r));
                Displacements {
                    packed: [fxy, fz, rxy, rz],
                    has: [-(forward.is_some() as i32), -(reverse.is_some() as i32)],
                }
            })
            .collect()
    }
}

/// The heuristic window of each lane in `need`, toward higher t where `ahead` is set (the ω
/// sense) and toward lower t elsewhere: returns the steps to the blocker it finds, or 0; lanes
/// it leaves open with a range past it go to the queue of their sense. The window's voxels and
/// the `EXTRA` after it are tested one by one, nearest first: each is a row load, and most
/// blockers past the window lie just past it, so fewer searches are queued. Where `INTERIOR`,
/// every lane's line covers the steps tested.
///
/// The walk runs a register at a time, each ending once none of its lanes is still open
/// inside its line: what one register's walk keeps live fits the registers of every
/// instruction set (the whole group's does not, with SSE2 and AVX2, and spilled).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(super) fn window<R: Rank, S: Simd, const INTERIOR: bool>(
    x: &Ctx<R>,
    bounds: &Bounds<S>,
    t0: i32,
    rows: &Rows,
    u: &Voxel<S>,
    need: X<S>,
    ahead: X<S>,
    queues: &mut [Queue; 2],
) -> Lane<i32> {
    let zero = X::<S>::splat(0);
    if !need.any() {
        return [0; W];
    }
    let t = u.t;
    let n_t = rows.n_t as i32;
    let Levels { reach, lag, .. } = x.steps;
    let direct = x.steps.direct();
    // (Only the steps the walk reaches, k ≤ `direct`.)
    let tested = if x.c.step_test.is_some() {
        lag.min(direct)
    } else {
        0
    };
    // The step test's displacements from t in the two senses. One that reaches past the
    // group's steps is harmless: no lane is inside its line there, so no lane has a hit for it
    // to excuse.
    let pairs = &x.pairs[(t * lag) as usize..][..tested as usize];
    let mut blocker = zero;
    for r in 0..W / S::LANES {
        let (need, ahead) = (need.reg(r), ahead.reg(r));
        if !S::any(need) {
            continue;
        }
        let (all, none) = (S::splat(-1), S::splat(0));
        let mut found = none;
        let mut open = need;
        for k in 1..=direct {
            let (vf, vr) = (t + k, t - k);
            let (in_f, in_r) = (INTERIOR || vf - t0 < n_t, INTERIOR || vr >= t0);
            if !in_f && !in_r {
                break;
            }
            // Outside the group's steps no lane is inside its line; within `INTERIOR` windows
            // every lane is.
            let rank_f = if in_f {
                rows.rank::<S>((vf - t0) as usize, r)
            } else {
                none
            };
            let rank_r = if in_r {
                rows.rank::<S>((vr - t0) as usize, r)
            } else {
                none
            };
            let inside = if INTERIOR {
                all
            } else {
                let inside_f = if in_f {
                    S::gt(bounds.end.reg(r), S::splat(vf))
                } else {
                    none
                };
                let inside_r = if in_r {
                    S::and_not(all, S::gt(bounds.start.reg(r), S::splat(vr)))
                } else {
                    none
                };
                S::select(ahead, inside_f, inside_r)
            };
            // Biased ranks compare as signed numbers (see `load::biased`).
            let higher = S::gt(u.rank.reg(r), S::select(ahead, rank_f, rank_r));
            let mut hit = S::and_not(S::and(open, inside), higher);
            if let Some(d) = pairs.get(k as usize - 1).filter(|d| d.has != [0, 0]) {
                // Lanes whose sense has a displacement at k.
                let has = S::select(ahead, S::splat(d.has[0]), S::splat(d.has[1]));
                let [fxy, fz, rxy, rz] = d.packed;
                let dxy = S::select(ahead, S::splat(fxy), S::splat(rxy));
                let dz = S::select(ahead, S::splat(fz), S::splat(rz));
                // (By reference: destructuring `u.normal` copied both groups of registers on
                // the stack at every step.)
                let [nxy, nz] = &u.normal;
                let dot = S::add(S::dot16(nxy.reg(r), dxy), S::dot16(nz.reg(r), dz));
                let steep = S::gt(S::abs(dot), S::splat(x.tangent));
                let excused = S::and_not(S::and(u.tested.reg(r), has), steep);
                hit = S::and_not(hit, excused);
            }
            found = S::select(hit, S::splat(k), found);
            open = S::and_not(if INTERIOR { open } else { S::and(open, inside) }, hit);
            if !S::any(open) {
                break;
            }
        }
        blocker.0.as_mut()[r] = found;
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
