//! The accumulators of a CPU run, and the copy of the field with y fastest that sweeps along x
//! walk (see [`super::lockstep`]): there the lanes of a group, lines with consecutive y keys, are
//! adjacent in memory as they are for every other sweep in the volume's own order.
//!
//! The sums of a voxel stay one running f64 sum, added to in sweep order whatever order it is
//! held in: [`Sums::in_order`] moves the values (unchanged) between the two orders when a sweep
//! needs the other one, so every walk adds the same terms in the same order and the results stay
//! bit-identical. Directions in icosphere order switch between x and non-x sweeps at about one
//! pair in five, and a switch costs one pass over the sums.

use rayon::prelude::*;

use super::sweep::Accum;
use crate::field::{Field, Ranks};

/// How a per-voxel array is ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// The volume's own: x fastest, then y, then z.
    Plain,
    /// y fastest, then x, then z.
    YFirst,
}

/// Σ L·c and Σ L_max·c of every voxel, in either [`Order`].
#[derive(Debug, Clone)]
pub struct Sums {
    data: Vec<Accum>,
    dims: [usize; 3],
    order: Order,
}

impl Sums {
    /// Zero sums for a grid of `dims`.
    pub fn new(dims: [usize; 3]) -> Sums {
        // Written, not allocated zeroed: zeroed pages are mapped to the shared zero page when
        // first read, and the first write to each then costs a fault and a TLB shootdown on
        // every core. Making cthead's sums and moving them to y-first order took 395 ms
        // allocated zeroed and takes 72 ms written (dev VM).
        let n = dims.iter().product();
        let mut data = Vec::with_capacity(n);
        data.resize(n, [0.0; 2]);
        Sums {
            data,
            dims,
            order: Order::Plain,
        }
    }

    /// The sums in `order`, rearranged first if they are held in the other one.
    pub fn in_order(&mut self, order: Order) -> &mut [Accum] {
        if order != self.order {
            reorder(&mut self.data, self.dims, self.order);
            self.order = order;
        }
        &mut self.data
    }

    /// The sums in the volume's order.
    pub fn into_plain(mut self) -> Vec<Accum> {
        self.in_order(Order::Plain);
        self.data
    }
}

/// Rearranges `data` (one value per voxel of `dims`) from order `from` to the other one, a z
/// slice at a time.
pub fn reorder<T: Copy + Send + Sync>(data: &mut [T], dims: [usize; 3], from: Order) {
    let [nx, ny, _] = dims;
    if nx == 0 || ny == 0 {
        return;
    }
    data.par_chunks_mut(nx * ny)
        .for_each_init(Vec::new, |copy: &mut Vec<T>, slice| {
            copy.clear();
            copy.extend_from_slice(slice);
            // Plain index x + nx·y, y-first index y + ny·x.
            let (fast, slow) = match from {
                Order::Plain => (nx, ny),
                Order::YFirst => (ny, nx),
            };
            // Tiles keep both sides' reads and writes within a few cache lines.
            const TILE: usize = 16;
            for s0 in (0..slow).step_by(TILE) {
                for f0 in (0..fast).step_by(TILE) {
                    for s in s0..(s0 + TILE).min(slow) {
                        for f in f0..(f0 + TILE).min(fast) {
                            slice[s + slow * f] = copy[f + fast * s];
                        }
                    }
                }
            }
        });
}

/// A copy of a field's ranks and normals in [`Order::YFirst`].
pub struct YFirst {
    pub ranks: Ranks,
    pub normals: Vec<[f32; 3]>,
}

impl YFirst {
    pub fn new(field: &Field) -> YFirst {
        fn copy<T: Copy + Send + Sync>(v: &[T], dims: [usize; 3]) -> Vec<T> {
            let mut v = v.to_vec();
            reorder(&mut v, dims, Order::Plain);
            v
        }
        let d = field.dims;
        YFirst {
            ranks: match &field.ranks {
                Ranks::U8(r) => Ranks::U8(copy(r, d)),
                Ranks::U16(r) => Ranks::U16(copy(r, d)),
                Ranks::U32(r) => Ranks::U32(copy(r, d)),
            },
            normals: copy(&field.normals, d),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reordering_moves_every_value_to_its_y_first_place_and_back() {
        for dims in [[5, 3, 2], [1, 7, 3], [8, 1, 2], [17, 33, 1], [40, 40, 3]] {
            let [nx, ny, nz] = dims;
            let plain: Vec<usize> = (0..nx * ny * nz).collect();
            let mut v = plain.clone();
            reorder(&mut v, dims, Order::Plain);
            for z in 0..nz {
                for y in 0..ny {
                    for x in 0..nx {
                        assert_eq!(v[y + ny * (x + nx * z)], x + nx * (y + ny * z));
                    }
                }
            }
            reorder(&mut v, dims, Order::YFirst);
            assert_eq!(v, plain);
        }
    }
}
