//! The searches past the window: the queue of a group's open lanes, the keep pass that drops
//! those whose whole range holds no blocker, and the lockstep descent of the table's levels.

use super::*;

/// Searches still to run, each queued as its voxel's place t·W + lane in the group (relative
/// t): its rank and its range past the window follow from that ([`Queue::keep_blocked`]).
/// The slots are sized once per group for every voxel (`reset`), so a push is one store.
#[derive(Default)]
pub(super) struct Queue {
    pub(super) slots: Vec<i32>,
    pub(super) len: usize,
    /// The searches [`Queue::keep_blocked`] kept.
    pub(super) kept: Kept,
}

/// Kept searches, a field at a time: each one's position (the first step of its range not
/// known to hold only lower ranks), the far end of its range (relative steps), the voxel's rank
/// and its slot.
#[derive(Default)]
pub(super) struct Kept {
    pub(super) pos: Vec<i32>,
    pub(super) far: Vec<i32>,
    pub(super) rank: Vec<i32>,
    pub(super) slot: Vec<i32>,
    pub(super) len: usize,
}

impl Queue {
    /// Empties the queue and makes room for a search per voxel of a group of `voxels`.
    #[inline]
    pub(super) fn reset(&mut self, voxels: usize) {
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
    pub(super) fn push<S: Simd>(&mut self, mask: S::R, slots: S::R) {
        self.len += S::compress(mask, slots, &mut self.slots[self.len..]);
    }

    /// Forms the queued searches, W at a time, and keeps, in order, those whose whole range
    /// holds a blocker (a rank at least the voxel's), checked with two reads of `table` each:
    /// the blocks of 2ʲ at either end, which cover the range. The others find none. Each kept
    /// search starts at its near end, or past its near block where that holds only lower ranks
    /// (see [`search`]).
    #[inline(always)]
    pub(super) fn keep_blocked<S: Simd, const REVERSE: bool>(
        &mut self,
        table: &[i32],
        plane: i32,
        lanes: &Lanes,
        steps: &Levels,
    ) -> &Kept {
        let (one, zero) = (X::<S>::splat(1), X::<S>::splat(0));
        let (first, reach) = (X::<S>::splat(steps.first()), X::<S>::splat(steps.reach));
        let planes = X::<S>::splat(plane);
        // A relative t times W (a power of two) is a shift.
        let (lane_bits, lane_shift) = (X::splat(W as i32 - 1), W.ilog2());
        // Each lane's end of its line in the sense walked, relative to the group's first step.
        let line_end = if REVERSE { &lanes.start } else { &lanes.end };
        let t0 = X::<S>::splat(lanes.any[0]);
        let k = &mut self.kept;
        k.len = 0;
        for i in (0..self.len).step_by(W) {
            let valid = X::splat((self.len - i) as i32).gt(X::load(&LANE_INDEX));
            // Past the queue's end the slots are stale: read slot 0 there (and keep none).
            let slot = valid.select(X::load(self.slots[i..i + W].try_into().unwrap()), zero);
            let (t, lane) = (slot.shr(lane_shift), slot.and(lane_bits));
            let edge = X::gather(line_end, lane).sub(t0);
            let (near, far) = if REVERSE {
                (t.sub(first), t.sub(reach).max(edge))
            } else {
                (t.add(first), t.add(reach).min(edge.sub(one)))
            };
            let (lo, hi) = if REVERSE { (far, near) } else { (near, far) };
            let j = hi.sub(lo).add(one).ilog2();
            let size = j.pow2();
            let level = j.mul(planes).add(lane);
            let low = X::gather(table, level.add(lo.shl(lane_shift)));
            let high = X::gather(table, level.add(hi.sub(size).add(one).shl(lane_shift)));
            let rank = X::gather(table, slot);
            let (near_block, far_block) = if REVERSE { (high, low) } else { (low, high) };
            // Blocks that hold only lower ranks (biased ranks compare as signed numbers: see
            // `load::biased`).
            let (clear_near, clear_far) = (rank.gt(near_block), rank.gt(far_block));
            let keep = valid.and_not(clear_near.and(clear_far));
            let past = if REVERSE {
                near.sub(size)
            } else {
                near.add(size)
            };
            let pos = clear_near.select(past, near);
            for r in 0..W / S::LANES {
                let (order, n) = S::order(keep.reg(r));
                let at = k.len;
                S::compress_with(order, pos.reg(r), &mut k.pos[at..]);
                S::compress_with(order, far.reg(r), &mut k.far[at..]);
                S::compress_with(order, rank.reg(r), &mut k.rank[at..]);
                S::compress_with(order, slot.reg(r), &mut k.slot[at..]);
                k.len += n;
            }
        }
        &self.kept
    }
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
pub(super) fn search<S: Simd, const REVERSE: bool>(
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
    let (lane_bits, lane_shift) = (X::splat(W as i32 - 1), W.ilog2());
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
            let index = X::splat(level * plane).add(block.shl(lane_shift)).add(lane);
            let m = X::gather(table, inside.select(index, zero));
            let pass = inside.and(rank.gt(m));
            let moved = if REVERSE { p.sub(size) } else { p.add(size) };
            p = pass.select(moved, p);
        }
        let steps = p.sub(slot.shr(lane_shift)).abs().store();
        let slots = slot.store();
        for l in 0..W.min(kept.len - i) {
            out[slots[l] as usize] = steps[l];
        }
    }
}
