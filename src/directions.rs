//! Sample directions (§3.1, SPEC "Directions"): the vertices of a subdivided icosahedron.
//!
//! The set is symmetric, so it is stored as one direction of each antipodal pair; a line sweep
//! walks its lines once in each sense and serves both ω and −ω.

use std::collections::HashMap;

use glam::DVec3;

use crate::error::{Error, Result, Setting, SETTING};

/// Direction counts of icosphere levels 0..=5.
pub const ICOSPHERE_COUNTS: [usize; 6] = [12, 42, 162, 642, 2562, 10242];

/// A symmetric set of unit directions, held as one direction per antipodal pair.
#[derive(Debug, Clone, PartialEq)]
pub struct DirectionSet {
    pairs: Vec<DVec3>,
}

impl DirectionSet {
    /// The icosphere with `count` directions (one of [`ICOSPHERE_COUNTS`]).
    pub fn icosphere(count: usize) -> Result<DirectionSet> {
        let level = ICOSPHERE_COUNTS
            .iter()
            .position(|&c| c == count)
            .ok_or_else(|| {
                Error::setting(
                    None,
                    Setting::Directions,
                    format!("{SETTING} {count} is not an icosphere size; use one of {ICOSPHERE_COUNTS:?}"),
                )
            })?;
        Ok(DirectionSet::from_symmetric(&icosphere_vertices(level)))
    }

    /// The set {±ω} for the given directions (normalised; zero or non-finite ones are refused).
    pub fn from_pairs(directions: &[DVec3]) -> Result<DirectionSet> {
        let pairs = directions
            .iter()
            .map(|d| {
                let n = d.normalize_or_zero();
                if n == DVec3::ZERO || !n.is_finite() {
                    Err(Error::InvalidParameter(format!(
                        "direction {d} has no length"
                    )))
                } else {
                    Ok(n)
                }
            })
            .collect::<Result<Vec<_>>>()?;
        if pairs.is_empty() {
            return Err(Error::InvalidParameter("no directions given".into()));
        }
        Ok(DirectionSet { pairs })
    }

    /// Splits a set known to be symmetric into pairs (keeps the first of each pair met).
    fn from_symmetric(all: &[DVec3]) -> DirectionSet {
        // `+ 0.0` folds −0.0 into 0.0: the negation of (0, 1, φ) must find (0, −1, −φ).
        let key = |v: DVec3| {
            [
                (v.x + 0.0).to_bits(),
                (v.y + 0.0).to_bits(),
                (v.z + 0.0).to_bits(),
            ]
        };
        let index: HashMap<_, _> = all.iter().enumerate().map(|(i, &v)| (key(v), i)).collect();
        let mut taken = vec![false; all.len()];
        let mut pairs = Vec::with_capacity(all.len() / 2);
        for (i, &v) in all.iter().enumerate() {
            if taken[i] {
                continue;
            }
            let j = *index
                .get(&key(-v))
                .expect("icosphere vertices come in exact antipodal pairs");
            taken[i] = true;
            taken[j] = true;
            pairs.push(v);
        }
        DirectionSet { pairs }
    }

    /// Shard `index` of `count` (0-based): the pairs from `index·P/count` up to the next
    /// shard's first, P pairs in all, so the shards split the set into nearly equal, contiguous
    /// runs that hold every pair once. Refuses `index ≥ count` and more shards than pairs.
    pub fn shard(&self, index: usize, count: usize) -> Result<DirectionSet> {
        let p = self.pairs.len();
        if count == 0 || index >= count || count > p {
            return Err(Error::InvalidParameter(format!(
                "shard {index}/{count}: expected 0 ≤ index < count ≤ {p} (the direction pairs \
                 of this set; indices start at 0, as Slurm's --array=0-{} gives them)",
                count.max(1) - 1
            )));
        }
        let at = |i: usize| i * p / count;
        Ok(DirectionSet {
            pairs: self.pairs[at(index)..at(index + 1)].to_vec(),
        })
    }

    /// One direction of each antipodal pair.
    pub fn pairs(&self) -> &[DVec3] {
        &self.pairs
    }

    /// Number of directions (twice the number of pairs).
    pub fn len(&self) -> usize {
        2 * self.pairs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Every direction, ω and −ω of each pair in turn.
    pub fn all(&self) -> Vec<DVec3> {
        self.pairs.iter().flat_map(|&d| [d, -d]).collect()
    }
}

/// Vertices of the icosphere of `level`: the icosahedron's 12, then each level splits every
/// triangle in four and normalises the new edge midpoints.
pub fn icosphere_vertices(level: usize) -> Vec<DVec3> {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut verts: Vec<DVec3> = [
        (-1.0, phi, 0.0),
        (1.0, phi, 0.0),
        (-1.0, -phi, 0.0),
        (1.0, -phi, 0.0),
        (0.0, -1.0, phi),
        (0.0, 1.0, phi),
        (0.0, -1.0, -phi),
        (0.0, 1.0, -phi),
        (phi, 0.0, -1.0),
        (phi, 0.0, 1.0),
        (-phi, 0.0, -1.0),
        (-phi, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[usize; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut midpoint: HashMap<(usize, usize), usize> = HashMap::new();
        let mut mid = |a: usize, b: usize, verts: &mut Vec<DVec3>| {
            *midpoint.entry((a.min(b), a.max(b))).or_insert_with(|| {
                // a + b is commutative in floating point, so antipodal edges give exactly
                // antipodal midpoints and the set stays symmetric to the last bit.
                verts.push((verts[a] + verts[b]).normalize());
                verts.len() - 1
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let ab = mid(a, b, &mut verts);
            let bc = mid(b, c, &mut verts);
            let ca = mid(c, a, &mut verts);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    verts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_have_the_spec_counts_and_are_symmetric_unit_vectors() {
        for (level, &count) in ICOSPHERE_COUNTS.iter().enumerate() {
            let v = icosphere_vertices(level);
            assert_eq!(v.len(), count);
            let set = DirectionSet::icosphere(count).unwrap();
            assert_eq!(set.len(), count);
            let all = set.all();
            for d in &all {
                assert!((d.length() - 1.0).abs() < 1e-15);
            }
            // Every vertex appears exactly once among the pairs and their negations.
            let mut keys: Vec<_> = all
                .iter()
                .map(|d| {
                    [
                        (d.x + 0.0).to_bits(),
                        (d.y + 0.0).to_bits(),
                        (d.z + 0.0).to_bits(),
                    ]
                })
                .collect();
            keys.sort();
            keys.dedup();
            assert_eq!(keys.len(), count);
        }
    }

    #[test]
    fn icosphere_is_evenly_spread() {
        // Sum of directions of a symmetric set is exactly zero; the mean of z² is 1/3 for a
        // uniform set (each level keeps it within a few percent).
        let v = icosphere_vertices(3);
        let mean_z2: f64 = v.iter().map(|d| d.z * d.z).sum::<f64>() / v.len() as f64;
        assert!((mean_z2 - 1.0 / 3.0).abs() < 0.01, "{mean_z2}");
    }

    #[test]
    fn other_counts_are_refused() {
        let err = DirectionSet::icosphere(100).unwrap_err().to_string();
        assert!(err.contains("100") && err.contains("642"), "{err}");
    }
}
