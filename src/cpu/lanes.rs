//! Eight 32-bit lanes, the width of one AVX2 register: the few operations the lockstep sweep
//! needs, written once for any target (`Portable`, plain arrays the compiler may vectorise) and
//! once with AVX2 intrinsics (`Avx2`). The sweep is generic over them, so both run the same
//! algorithm; masks are lanes of all ones (true) or zeros (false), as AVX2 compares give them.
//!
//! The AVX2 methods are `#[inline(always)]` and only ever run inside a function compiled with
//! `#[target_feature(enable = "avx2")]` or with AVX2 and AVX-512 (see `lockstep::group_avx2` and
//! `lockstep::group_avx512`), so their intrinsics inline into AVX2 code. That is the invariant
//! their `unsafe` blocks rely on. Compiled for AVX-512, the same intrinsics get 32 registers and
//! mask compares; no separate 512-bit implementation is needed for that.

/// Operations on eight 32-bit lanes, held in `Self::R`.
pub(crate) trait Simd: Copy {
    type R: Copy;
    fn splat(x: i32) -> Self::R;
    fn load(a: &[i32; 8]) -> Self::R;
    fn store(r: Self::R) -> [i32; 8];
    fn add(a: Self::R, b: Self::R) -> Self::R;
    fn sub(a: Self::R, b: Self::R) -> Self::R;
    fn mul(a: Self::R, b: Self::R) -> Self::R;
    fn and(a: Self::R, b: Self::R) -> Self::R;
    fn or(a: Self::R, b: Self::R) -> Self::R;
    /// a & !b.
    fn and_not(a: Self::R, b: Self::R) -> Self::R;
    fn min(a: Self::R, b: Self::R) -> Self::R;
    fn max(a: Self::R, b: Self::R) -> Self::R;
    fn abs(a: Self::R) -> Self::R;
    /// Lanes where a > b (signed).
    fn gt(a: Self::R, b: Self::R) -> Self::R;
    fn eq(a: Self::R, b: Self::R) -> Self::R;
    /// Lanes where a ≥ b as unsigned numbers.
    fn ge_unsigned(a: Self::R, b: Self::R) -> Self::R;
    /// a where the mask is set, else b.
    fn select(mask: Self::R, a: Self::R, b: Self::R) -> Self::R;
    /// a << n per lane (0 ≤ n < 32).
    fn shl(a: Self::R, n: Self::R) -> Self::R;
    fn any(mask: Self::R) -> bool;
    /// One bit per lane: bit l is set where lane l of the mask is.
    fn bits(mask: Self::R) -> u32;
    /// table[min(index, len − 1)] per lane (indices as unsigned).
    fn gather(table: &[i32], index: Self::R) -> Self::R;
}

#[derive(Clone, Copy)]
pub(crate) struct Portable;

/// Portable operations on (a, b), lane by lane.
macro_rules! lanewise {
    ($($name:ident => |$x:ident, $y:ident| $e:expr),* $(,)?) => {
        $(
            #[inline(always)]
            fn $name(a: Self::R, b: Self::R) -> Self::R {
                std::array::from_fn(|l| {
                    let ($x, $y) = (a[l], b[l]);
                    $e
                })
            }
        )*
    };
}

const fn mask(b: bool) -> i32 {
    if b {
        -1
    } else {
        0
    }
}

impl Simd for Portable {
    type R = [i32; 8];
    lanewise! {
        add => |x, y| x.wrapping_add(y),
        sub => |x, y| x.wrapping_sub(y),
        mul => |x, y| x.wrapping_mul(y),
        and => |x, y| x & y,
        or => |x, y| x | y,
        and_not => |x, y| x & !y,
        min => |x, y| x.min(y),
        max => |x, y| x.max(y),
        gt => |x, y| mask(x > y),
        eq => |x, y| mask(x == y),
        ge_unsigned => |x, y| mask(x as u32 >= y as u32),
    }
    #[inline(always)]
    fn splat(x: i32) -> Self::R {
        [x; 8]
    }
    #[inline(always)]
    fn load(a: &[i32; 8]) -> Self::R {
        *a
    }
    #[inline(always)]
    fn store(r: Self::R) -> [i32; 8] {
        r
    }
    #[inline(always)]
    fn abs(a: Self::R) -> Self::R {
        a.map(i32::wrapping_abs)
    }
    #[inline(always)]
    fn select(m: Self::R, a: Self::R, b: Self::R) -> Self::R {
        std::array::from_fn(|l| if m[l] != 0 { a[l] } else { b[l] })
    }
    #[inline(always)]
    fn shl(a: Self::R, n: Self::R) -> Self::R {
        std::array::from_fn(|l| a[l] << (n[l] as u32 & 31))
    }
    #[inline(always)]
    fn any(m: Self::R) -> bool {
        m.iter().any(|&x| x != 0)
    }
    #[inline(always)]
    fn bits(m: Self::R) -> u32 {
        (0..8).fold(0, |b, l| b | ((m[l] != 0) as u32) << l)
    }
    #[inline(always)]
    fn gather(table: &[i32], index: Self::R) -> Self::R {
        let last = table.len() - 1;
        index.map(|i| table[(i as u32 as usize).min(last)])
    }
}

/// Asks for the cache line holding `p` ahead of its use (a hint: never faults, may do nothing).
/// The steps of a sweep land in a new row or plane of the volume each time, which the hardware
/// prefetcher does not follow.
#[inline(always)]
pub(crate) fn prefetch<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of x86-64; a prefetch reads nothing and cannot fault, whatever `p` is.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::Avx2;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::Simd;

    #[derive(Clone, Copy)]
    pub(crate) struct Avx2;

    /// Operations that are one intrinsic of (a, b).
    macro_rules! binary {
        ($($name:ident => $intrinsic:ident),* $(,)?) => {
            $(
                #[inline(always)]
                fn $name(a: Self::R, b: Self::R) -> Self::R {
                    // SAFETY: see below.
                    unsafe { $intrinsic(a, b) }
                }
            )*
        };
    }

    // SAFETY (every block below): AVX2 is present, because these methods only run inside
    // functions compiled with `target_feature(enable = "avx2")` after run-time detection (see
    // the module docs); the loads and stores touch exactly the 8 lanes of the arrays passed.
    impl Simd for Avx2 {
        type R = __m256i;
        binary! {
            add => _mm256_add_epi32,
            sub => _mm256_sub_epi32,
            mul => _mm256_mullo_epi32,
            and => _mm256_and_si256,
            or => _mm256_or_si256,
            min => _mm256_min_epi32,
            max => _mm256_max_epi32,
            gt => _mm256_cmpgt_epi32,
            eq => _mm256_cmpeq_epi32,
        }
        #[inline(always)]
        fn splat(x: i32) -> Self::R {
            unsafe { _mm256_set1_epi32(x) }
        }
        #[inline(always)]
        fn load(a: &[i32; 8]) -> Self::R {
            unsafe { _mm256_loadu_si256(a.as_ptr() as *const __m256i) }
        }
        #[inline(always)]
        fn store(r: Self::R) -> [i32; 8] {
            let mut out = [0i32; 8];
            unsafe { _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, r) };
            out
        }
        #[inline(always)]
        fn and_not(a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm256_andnot_si256(b, a) }
        }
        #[inline(always)]
        fn abs(a: Self::R) -> Self::R {
            unsafe { _mm256_abs_epi32(a) }
        }
        #[inline(always)]
        fn ge_unsigned(a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm256_cmpeq_epi32(_mm256_max_epu32(a, b), a) }
        }
        #[inline(always)]
        fn select(m: Self::R, a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm256_blendv_epi8(b, a, m) }
        }
        #[inline(always)]
        fn shl(a: Self::R, n: Self::R) -> Self::R {
            unsafe { _mm256_sllv_epi32(a, n) }
        }
        #[inline(always)]
        fn any(m: Self::R) -> bool {
            unsafe { _mm256_movemask_epi8(m) != 0 }
        }
        #[inline(always)]
        fn bits(m: Self::R) -> u32 {
            unsafe { _mm256_movemask_ps(_mm256_castsi256_ps(m)) as u32 }
        }
        #[inline(always)]
        fn gather(table: &[i32], index: Self::R) -> Self::R {
            let last = (table.len() - 1).min(i32::MAX as usize) as i32;
            // SAFETY: as above; the clamp keeps every read inside `table`.
            unsafe {
                let i = _mm256_min_epu32(index, _mm256_set1_epi32(last));
                _mm256_i32gather_epi32::<4>(table.as_ptr(), i)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every AVX2 operation gives what the portable one does, on values chosen to include the
    /// signed and unsigned extremes.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_lanes_match_portable_lanes() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        // SAFETY: AVX2 was detected just above.
        unsafe { check_avx2() }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn check_avx2() {
        type P = Portable;
        type A = Avx2;
        let values = [0, 1, -1, 7, i32::MIN, i32::MAX, 1 << 20, -(1 << 20)];
        let a: [i32; 8] = values;
        let mut b = values;
        b.rotate_left(3);
        let n = [0, 1, 2, 5, 31, 3, 4, 30];
        let (va, vb, vn) = (A::load(&a), A::load(&b), A::load(&n));
        let table: Vec<i32> = (0..100).map(|i| i * 3 - 7).collect();
        let index = [0, 5, 99, 100, -1, 50, 7, 1 << 30];
        let pairs: [(&str, [i32; 8], [i32; 8]); 15] = [
            ("add", A::store(A::add(va, vb)), P::add(a, b)),
            ("sub", A::store(A::sub(va, vb)), P::sub(a, b)),
            ("mul", A::store(A::mul(va, vb)), P::mul(a, b)),
            ("and", A::store(A::and(va, vb)), P::and(a, b)),
            ("or", A::store(A::or(va, vb)), P::or(a, b)),
            ("and_not", A::store(A::and_not(va, vb)), P::and_not(a, b)),
            ("min", A::store(A::min(va, vb)), P::min(a, b)),
            ("max", A::store(A::max(va, vb)), P::max(a, b)),
            ("abs", A::store(A::abs(va)), P::abs(a)),
            ("gt", A::store(A::gt(va, vb)), P::gt(a, b)),
            ("eq", A::store(A::eq(va, va)), P::eq(a, a)),
            (
                "ge_unsigned",
                A::store(A::ge_unsigned(va, vb)),
                P::ge_unsigned(a, b),
            ),
            (
                "select",
                A::store(A::select(A::gt(va, vb), va, vb)),
                P::select(P::gt(a, b), a, b),
            ),
            ("shl", A::store(A::shl(va, vn)), P::shl(a, n)),
            (
                "gather",
                A::store(A::gather(&table, A::load(&index))),
                P::gather(&table, index),
            ),
        ];
        for (name, got, want) in pairs {
            assert_eq!(got, want, "{name}");
        }
        assert_eq!(A::any(va), P::any(a));
        let m = P::gt(a, b);
        assert_eq!(A::bits(A::load(&m)), P::bits(m));
        assert_eq!(
            P::bits(m),
            (0..8).filter(|&l| a[l] > b[l]).map(|l| 1 << l).sum()
        );
        assert!(!A::any(A::splat(0)) && !P::any(P::splat(0)));
    }
}
