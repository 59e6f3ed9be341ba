//! Where a lockstep sweep's time goes: the wall time of each stage of every group, summed over
//! the threads, while recording is on (`vicinity bench --stages`). Off, a group reads one flag.
//!
//! Recording is process-wide: sweeps running beside the one measured add to the same totals.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
use std::time::Instant;

/// The stages of a group, in the order it runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Finding the steps some lane needs, copying ranks and normals into rows.
    CopyIn,
    /// The weights and the heuristic window of every step, queuing what it leaves open.
    Window,
    /// The range-maximum table's levels above the ranks.
    Table,
    /// The keep pass and the lockstep descent of the queued searches.
    Searches,
    /// Forming the terms and adding them into the sums.
    Terms,
}

impl Stage {
    pub const ALL: [Stage; 5] = [
        Stage::CopyIn,
        Stage::Window,
        Stage::Table,
        Stage::Searches,
        Stage::Terms,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::CopyIn => "copy-in",
            Stage::Window => "window and queue",
            Stage::Table => "table levels",
            Stage::Searches => "keep pass and searches",
            Stage::Terms => "terms",
        }
    }
}

static RECORDING: AtomicBool = AtomicBool::new(false);
static NANOS: [AtomicU64; 5] = [const { AtomicU64::new(0) }; 5];

/// Starts recording from zero (`true`) or stops it (`false`).
pub fn record(on: bool) {
    if on {
        NANOS.iter().for_each(|n| n.store(0, Relaxed));
    }
    RECORDING.store(on, Relaxed);
}

/// Seconds recorded in each stage (in [`Stage::ALL`]'s order), summed over threads.
pub fn recorded() -> [f64; 5] {
    std::array::from_fn(|s| NANOS[s].load(Relaxed) as f64 * 1e-9)
}

/// A group's stopwatch: each lap charges the time since the last to a stage.
pub(super) struct Clock(Option<Instant>);

impl Clock {
    #[inline(always)]
    pub(super) fn start() -> Clock {
        Clock(RECORDING.load(Relaxed).then(Instant::now))
    }

    #[inline(always)]
    pub(super) fn lap(&mut self, stage: Stage) {
        if let Some(last) = &mut self.0 {
            let now = Instant::now();
            let nanos = now.duration_since(*last).as_nanos() as u64;
            NANOS[stage as usize].fetch_add(nanos, Relaxed);
            *last = now;
        }
    }
}
