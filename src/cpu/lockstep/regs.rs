//! The W lanes of a group as registers ([`X`]): lane operations over [`Simd`] registers.

use super::*;

/// Two-operand lane operations of [`X`], each applying one [`Simd`] operation register by
/// register.
macro_rules! lane_ops {
    ($($(#[$doc:meta])* $name:ident => $op:path),* $(,)?) => {
        $(
            $(#[$doc])*
            #[inline(always)]
            pub(super) fn $name(self, o: Self) -> Self {
                self.zip(o, $op)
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
        X(S::regs(|_| S::splat(v)))
    }
    #[inline(always)]
    pub(super) fn load(a: &Lane<i32>) -> Self {
        X(S::regs(|r| S::load(&a[r * S::LANES..])))
    }
    #[inline(always)]
    pub(super) fn store(self) -> Lane<i32> {
        let mut out = [0; W];
        for (r, &reg) in self.0.as_ref().iter().enumerate() {
            S::store(reg, &mut out[r * S::LANES..]);
        }
        out
    }
    #[inline(always)]
    pub(super) fn zip(self, o: Self, f: impl Fn(S::R, S::R) -> S::R) -> Self {
        X(S::regs(|r| f(self.reg(r), o.reg(r))))
    }
    #[inline(always)]
    pub(super) fn map(self, f: impl Fn(S::R) -> S::R) -> Self {
        X(S::regs(|r| f(self.reg(r))))
    }
    lane_ops! {
        add => S::add,
        sub => S::sub,
        mul => S::mul,
        and => S::and,
        or => S::or,
        /// self & !o.
        and_not => S::and_not,
        min => S::min,
        max => S::max,
        gt => S::gt,
        eq => S::eq,
        /// Lanes where self ≥ o as ranks (unsigned).
        ge_rank => S::ge_unsigned,
    }
    #[inline(always)]
    pub(super) fn not(self) -> Self {
        X::splat(-1).and_not(self)
    }
    #[inline(always)]
    pub(super) fn select(self, a: Self, b: Self) -> Self {
        X(S::regs(|r| S::select(self.reg(r), a.reg(r), b.reg(r))))
    }
    #[inline(always)]
    pub(super) fn any(self) -> bool {
        let regs = self.0.as_ref();
        S::any(regs[1..].iter().fold(regs[0], |a, &b| S::or(a, b)))
    }
    #[inline(always)]
    pub(super) fn gather(table: &[i32], index: Self) -> Self {
        index.map(|i| S::gather(table, i))
    }
}
