//! The range-maximum table of a group: level j holds the maximum over 2ʲ consecutive steps.

use super::*;

/// Level j of the table holds the maximum of level j − 1 over [p, p + 2ʲ) (of biased ranks, so
/// as signed numbers: see [`super::load::biased`]), where that block lies inside the steps
/// `read` (elsewhere it is stale and never read: every search's range lies
/// within R of a step that needs light, so inside `read`).
#[inline(always)]
pub(super) fn build_levels(table: &mut [i32], n_t: usize, levels: usize, read: [usize; 2]) {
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
            *out = a.max(b);
        }
    }
}

/// The range-max table of one group.
pub(super) struct Rows<'a> {
    pub(super) table: &'a [i32],
    pub(super) n_t: usize,
}

impl Rows<'_> {
    /// Level-0 row at relative step `r`: the ranks of every lane.
    #[inline(always)]
    pub(super) fn ranks<S: Simd>(&self, r: usize) -> X<S> {
        X::load(self.table[r * W..r * W + W].try_into().unwrap())
    }

    /// Register `reg` of the level-0 row at relative step `r`.
    #[inline(always)]
    pub(super) fn rank<S: Simd>(&self, r: usize, reg: usize) -> S::R {
        S::load(&self.table[r * W + reg * S::LANES..])
    }
}
