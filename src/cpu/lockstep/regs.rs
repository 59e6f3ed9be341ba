//! The W lanes of a group as registers ([`X`]): lane operations over [`Simd`] registers.

use super::*;

/// Lane operations of [`X`], each applying one [`Simd`] operation register by register in a
/// plain loop: no closure stands between the group's code and the intrinsic (see
/// [`Simd::regs`]).
macro_rules! lane_ops {
    ($($(#[$doc:meta])* $name:ident($($o:ident),*) => $op:path),* $(,)?) => {
        $(
            $(#[$doc])*
            #[inline(always)]
            pub(super) fn $name(self, $($o: Self),*) -> Self {
                let mut out = self;
                for (r, reg) in out.0.as_mut().iter_mut().enumerate() {
                    *reg = $op(*reg, $($o.reg(r)),*);
                }
                out
            }
        )*
    };
}

/// Lane operations of [`X`] on each register alone, with any count the operation takes for all
/// lanes (the shifts'), in a plain loop as [`lane_ops`].
macro_rules! reg_ops {
    ($($(#[$doc:meta])* $name:ident($($n:ident: $t:ty),*) => $op:path),* $(,)?) => {
        $(
            $(#[$doc])*
            #[inline(always)]
            pub(super) fn $name(self, $($n: $t),*) -> Self {
                let mut out = self;
                for reg in out.0.as_mut() {
                    *reg = $op(*reg, $($n),*);
                }
                out
            }
        )*
    };
}

/// The W lanes of a group as W / [`Simd::LANES`] registers.
pub(super) struct X<S: Simd>(pub(super) S::Regs);

impl<S: Simd> Clone for X<S> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<S: Simd> Copy for X<S> {}

impl<S: Simd> X<S> {
    #[inline(always)]
    pub(super) fn reg(&self, r: usize) -> S::R {
        self.0.as_ref()[r]
    }
    #[inline(always)]
    pub(super) fn splat(v: i32) -> Self {
        X(S::regs(S::splat(v)))
    }
    #[inline(always)]
    pub(super) fn load(a: &Lane<i32>) -> Self {
        let mut out = X::<S>::splat(0);
        for (r, reg) in out.0.as_mut().iter_mut().enumerate() {
            *reg = S::load(&a[r * S::LANES..]);
        }
        out
    }
    #[inline(always)]
    pub(super) fn store(self) -> Lane<i32> {
        let mut out = [0; W];
        for (r, &reg) in self.0.as_ref().iter().enumerate() {
            S::store(reg, &mut out[r * S::LANES..]);
        }
        out
    }
    lane_ops! {
        add(o) => S::add,
        sub(o) => S::sub,
        mul(o) => S::mul,
        and(o) => S::and,
        or(o) => S::or,
        /// self & !o.
        and_not(o) => S::and_not,
        min(o) => S::min,
        max(o) => S::max,
        gt(o) => S::gt,
        eq(o) => S::eq,
        /// self where the mask is set, else b.
        select(a, b) => S::select,
    }
    reg_ops! {
        abs() => S::abs,
        /// self << n in every lane (0 ≤ n < 32).
        shl(n: u32) => S::shl,
        /// self >> n in every lane, shifting in zeros (0 ≤ n < 32).
        shr(n: u32) => S::shr,
        /// 1 << self per lane (0 ≤ self < 32).
        pow2() => S::pow2,
        /// ⌊log₂⌋ per lane, as [`Simd::ilog2`].
        ilog2() => S::ilog2,
    }
    #[inline(always)]
    pub(super) fn not(self) -> Self {
        X::splat(-1).and_not(self)
    }
    #[inline(always)]
    pub(super) fn any(self) -> bool {
        let regs = self.0.as_ref();
        let mut all = regs[0];
        for &reg in &regs[1..] {
            all = S::or(all, reg);
        }
        S::any(all)
    }
    /// table[min(index, len − 1)] per lane.
    #[inline(always)]
    pub(super) fn gather(table: &[i32], index: Self) -> Self {
        let mut out = index;
        for reg in out.0.as_mut() {
            *reg = S::gather(table, *reg);
        }
        out
    }
}
