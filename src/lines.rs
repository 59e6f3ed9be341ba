//! Covering the volume with disjoint translated discrete lines (§3.3.1, SPEC "Discrete lines").
//!
//! For one direction ω the base line is t ↦ (t, o_b(t), o_c(t)) along the dominant axis a, with
//! o_b(t) = round_half_away_from_zero(t·m_b) computed once in f64. Every translate of it by an
//! integer key (k_b, k_c) in the two other axes is a line; each voxel q lies on exactly one,
//! keyed by q_b − o_b(q_a). The tables built here are what every backend walks, so all of them
//! see the same lines.

use glam::DVec3;

/// The lines of one sweep: a direction ω (oriented so that walking a line by increasing t goes in
/// the sense of ω) and the tables that enumerate its translated discrete lines.
#[derive(Debug, Clone)]
pub struct LineSet {
    /// Unit direction, oriented so that its index-space component along `axis` is positive.
    pub omega: DVec3,
    /// The dominant axis a.
    pub axis: usize,
    /// The two other axes, lower first.
    pub others: [usize; 2],
    /// Physical length of one step along a line: λ = s_a / |ω_a|.
    pub step: f64,
    /// o_b(t) and o_c(t) for t in 0..n_a.
    pub offsets: [Vec<i32>; 2],
    /// Smallest key along each other axis.
    pub key_min: [i32; 2],
    /// Number of keys along each other axis.
    pub key_count: [usize; 2],
    /// For each key of each other axis, the range of t (start, end) to walk: where that axis
    /// stays inside the grid, or inside the crop box of [`LineSet::crop`].
    pub key_ranges: [Vec<[u32; 2]>; 2],
    /// For each key, the range of t where that axis stays inside the whole grid: where the line
    /// really ends, which L_max measures to even when the walk is cropped.
    pub spans: [Vec<[u32; 2]>; 2],
    /// Linear voxel index of the base line at t, before the key's translation is added.
    pub base_index: Vec<i64>,
    /// Linear-index stride of each other axis.
    pub strides: [i64; 2],
    /// The dominant-axis index of the grid's first voxel: 0, or a brick's offset in the whole
    /// grid after [`LineSet::rebase`] (t stays the whole grid's; the voxel at t lies at
    /// t − `t_origin` along the axis in the grid walked).
    pub t_origin: usize,
}

/// ω in index space: one unit of ω moves δ_a = ω_a / s_a voxels along axis a.
fn index_delta(omega: DVec3, spacing: [f64; 3]) -> [f64; 3] {
    [
        omega.x / spacing[0],
        omega.y / spacing[1],
        omega.z / spacing[2],
    ]
}

/// The dominant axis of the lines of direction `omega` (either sense) on a grid of `spacing`:
/// the largest |δ| in index space, ties to the lower axis.
pub fn dominant_axis(omega: DVec3, spacing: [f64; 3]) -> usize {
    largest(index_delta(omega, spacing))
}

/// The axis of the largest |δ|, ties to the lower axis.
fn largest(delta: [f64; 3]) -> usize {
    let mut axis = 0;
    for b in 1..3 {
        if delta[b].abs() > delta[axis].abs() {
            axis = b;
        }
    }
    axis
}

impl LineSet {
    /// Builds the line tables for direction `omega` (either sense of the pair) on a grid.
    pub fn new(omega: DVec3, dims: [usize; 3], spacing: [f64; 3]) -> LineSet {
        let delta = index_delta(omega, spacing);
        let axis = largest(delta);
        let omega = if delta[axis] < 0.0 { -omega } else { omega };
        let delta = delta.map(|d| if delta[axis] < 0.0 { -d } else { d });
        let others = match axis {
            0 => [1, 2],
            1 => [0, 2],
            _ => [0, 1],
        };
        let n_a = dims[axis];
        let stride = [1i64, dims[0] as i64, (dims[0] * dims[1]) as i64];
        let offsets = others.map(|b| {
            let m = delta[b] / delta[axis];
            (0..n_a)
                .map(|t| (t as f64 * m).round() as i32)
                .collect::<Vec<i32>>()
        });
        let mut key_min = [0i32; 2];
        let mut key_count = [0usize; 2];
        let mut key_ranges: [Vec<[u32; 2]>; 2] = [Vec::new(), Vec::new()];
        for (s, &b) in others.iter().enumerate() {
            let o = &offsets[s];
            let (lo, hi) = (*o.iter().min().unwrap(), *o.iter().max().unwrap());
            let n_b = dims[b] as i32;
            // Keys k with 0 <= k + o(t) < n_b for some t.
            key_min[s] = -hi;
            key_count[s] = (n_b + hi - lo) as usize;
            let increasing = o[n_a - 1] >= o[0];
            key_ranges[s] = (0..key_count[s])
                .map(|i| {
                    let k = key_min[s] + i as i32;
                    t_range(o, increasing, -k, n_b - 1 - k)
                })
                .collect();
        }
        let base_index = (0..n_a)
            .map(|t| {
                t as i64 * stride[axis]
                    + offsets[0][t] as i64 * stride[others[0]]
                    + offsets[1][t] as i64 * stride[others[1]]
            })
            .collect();
        LineSet {
            omega,
            axis,
            others,
            step: spacing[axis] / omega[axis].abs(),
            offsets,
            key_min,
            key_count,
            spans: key_ranges.clone(),
            key_ranges,
            base_index,
            strides: [stride[others[0]], stride[others[1]]],
            t_origin: 0,
        }
    }

    /// The whole grid's lines, already cropped to a sub-grid of size `dims` that starts at
    /// voxel `offset` of it, re-expressed in the sub-grid's voxel indices: a brick walks exactly
    /// the whole run's lines, with the same keys, t and spans (so L_max still measures to where a
    /// line leaves the whole grid). Offsets become sub-grid coordinates of the base line, and
    /// `base_index` the sub-grid's linear index (meaningless, and never read, at a t outside it).
    pub fn rebase(mut self, offset: [usize; 3], dims: [usize; 3]) -> LineSet {
        let stride = [1i64, dims[0] as i64, (dims[0] * dims[1]) as i64];
        let [b, c] = self.others;
        for (s, &axis) in self.others.iter().enumerate() {
            self.offsets[s]
                .iter_mut()
                .for_each(|o| *o -= offset[axis] as i32);
        }
        let origin = offset[self.axis] as i64;
        for (t, index) in self.base_index.iter_mut().enumerate() {
            *index = (t as i64 - origin) * stride[self.axis]
                + self.offsets[0][t] as i64 * stride[b]
                + self.offsets[1][t] as i64 * stride[c];
        }
        self.strides = [stride[b], stride[c]];
        self.t_origin = offset[self.axis];
        self
    }

    /// The same lines walked only inside `bounds` (inclusive voxel ranges per axis; a range with
    /// lo > hi crops everything away). Each line keeps its key, voxels and [`LineSet::line_span`],
    /// so a walk of the cropped part sees exactly the voxels of the full line that lie in the box.
    pub fn crop(&self, bounds: [[usize; 2]; 3]) -> LineSet {
        let mut out = self.clone();
        let [lo_a, hi_a] = bounds[self.axis];
        for (s, &b) in self.others.iter().enumerate() {
            let o = &self.offsets[s];
            let increasing = o.last() >= o.first();
            let [lo_b, hi_b] = bounds[b].map(|x| x as i32);
            let walk: Vec<[u32; 2]> = (0..self.key_count[s])
                .map(|i| {
                    let k = self.key_min[s] + i as i32;
                    let [t0, t1] = t_range(o, increasing, lo_b - k, hi_b - k);
                    let (t0, t1) = (t0.max(lo_a as u32), t1.min(hi_a as u32 + 1));
                    [t0, t1.max(t0)]
                })
                .collect();
            // Keys whose crop is empty lie at both ends (the ranges move monotonically with k).
            let first = walk.iter().position(|r| r[0] < r[1]);
            let last = walk.iter().rposition(|r| r[0] < r[1]);
            let (first, last) = match (first, last) {
                (Some(f), Some(l)) if lo_a <= hi_a => (f, l + 1),
                _ => (0, 0),
            };
            out.key_min[s] = self.key_min[s] + first as i32;
            out.key_count[s] = last - first;
            out.key_ranges[s] = walk[first..last].to_vec();
            out.spans[s] = self.spans[s][first..last].to_vec();
        }
        out
    }

    /// The t range of line `line` in the whole grid (its walk may be cropped to less).
    #[inline]
    pub fn line_span(&self, line: usize) -> [usize; 2] {
        let i0 = line % self.key_count[0];
        let i1 = line / self.key_count[0];
        let [s0, e0] = self.spans[0][i0];
        let [s1, e1] = self.spans[1][i1];
        [s0.max(s1) as usize, e0.min(e1) as usize]
    }

    /// Number of line keys (some keys have empty lines).
    pub fn line_count(&self) -> usize {
        self.key_count[0] * self.key_count[1]
    }

    /// The line with key number `line` (0..line_count, first other axis fastest): its t range
    /// and the linear index offset to add to `base_index[t]`. None when the line is empty.
    #[inline]
    pub fn line(&self, line: usize) -> Option<Line> {
        let i0 = line % self.key_count[0];
        let i1 = line / self.key_count[0];
        let [s0, e0] = self.key_ranges[0][i0];
        let [s1, e1] = self.key_ranges[1][i1];
        let (start, end) = (s0.max(s1), e0.min(e1));
        (start < end).then(|| Line {
            start: start as usize,
            end: end as usize,
            shift: (self.key_min[0] + i0 as i32) as i64 * self.strides[0]
                + (self.key_min[1] + i1 as i32) as i64 * self.strides[1],
        })
    }
}

/// One translated discrete line: voxels `base_index[t] + shift` for t in start..end, in the
/// sense of ω.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Line {
    pub start: usize,
    pub end: usize,
    pub shift: i64,
}

impl Line {
    pub fn len(&self) -> usize {
        self.end - self.start
    }

    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// The t for which `lo <= o(t) <= hi`, for a monotone table o: a contiguous range.
fn t_range(o: &[i32], increasing: bool, lo: i32, hi: i32) -> [u32; 2] {
    let (start, end) = if increasing {
        (
            o.partition_point(|&x| x < lo),
            o.partition_point(|&x| x <= hi),
        )
    } else {
        (
            o.partition_point(|&x| x > hi),
            o.partition_point(|&x| x >= lo),
        )
    };
    [start as u32, end.max(start) as u32]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::directions::DirectionSet;

    fn key_of(set: &LineSet, q: [usize; 3], t: usize) -> (i32, i32) {
        (
            q[set.others[0]] as i32 - set.offsets[0][t],
            q[set.others[1]] as i32 - set.offsets[1][t],
        )
    }

    /// Every voxel on exactly one line, lines in order of t, and each line's voxels keyed as SPEC
    /// says (q_b − o_b(q_a) constant along the line).
    fn check_covering(dims: [usize; 3], spacing: [f64; 3], directions: usize) {
        let n = dims.iter().product::<usize>();
        for &w in DirectionSet::icosphere(directions).unwrap().pairs() {
            let set = LineSet::new(w, dims, spacing);
            let mut seen = vec![0u8; n];
            for l in 0..set.line_count() {
                let Some(line) = set.line(l) else { continue };
                let mut key = None;
                for t in line.start..line.end {
                    let idx = (set.base_index[t] + line.shift) as usize;
                    assert!(idx < n);
                    seen[idx] += 1;
                    let q = [
                        idx % dims[0],
                        (idx / dims[0]) % dims[1],
                        idx / (dims[0] * dims[1]),
                    ];
                    assert_eq!(q[set.axis], t);
                    let k = key_of(&set, q, t);
                    assert_eq!(*key.get_or_insert(k), k);
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "{dims:?} {w}");
        }
    }

    #[test]
    fn every_voxel_on_exactly_one_line_for_all_10242_directions() {
        for dims in [[1, 1, 7], [2, 3, 5], [17, 1, 33], [7, 1, 1], [1, 6, 1]] {
            check_covering(dims, [1.0, 1.0, 1.0], 10242);
        }
        check_covering([9, 4, 11], [0.3, 0.3, 5.0], 10242);
    }

    #[test]
    fn directions_along_axes_and_sense() {
        let set = LineSet::new(DVec3::new(0.0, 0.0, -1.0), [3, 4, 5], [1.0, 2.0, 0.5]);
        assert_eq!(set.axis, 2);
        assert_eq!(set.omega, DVec3::Z);
        assert_eq!(set.step, 0.5);
        assert_eq!(set.line_count(), 12);
        // Anisotropic spacing changes the dominant axis: x is dominant in index space here.
        let w = DVec3::new(1.0, 0.0, 1.0).normalize();
        let set = LineSet::new(w, [8, 8, 8], [0.5, 1.0, 1.0]);
        assert_eq!(set.axis, 0);
        assert!((set.step - 0.5 * 2f64.sqrt()).abs() < 1e-12);
        // Ties go to the lower axis.
        let set = LineSet::new(w, [8, 8, 8], [1.0, 1.0, 1.0]);
        assert_eq!(set.axis, 0);
    }
}
