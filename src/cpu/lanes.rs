//! Registers of 32-bit lanes and the few operations the lockstep sweep needs, written five
//! times: for any target (`Portable`, arrays of eight the compiler may vectorise), with the
//! baseline intrinsics of x86-64 (`Sse2`, four lanes) and of aarch64 (`Neon`, four), and with
//! AVX2 (`Avx2`, eight) and AVX-512 intrinsics (`Avx512`, sixteen). The sweep is generic over
//! them, so all run the same algorithm on a group of [`GROUP`] lanes (eight registers of four,
//! four of eight or two of sixteen); masks are lanes of all ones (true) or zeros (false), as
//! SSE2, AVX2 and NEON compares give them.
//!
//! The AVX2 and AVX-512 methods are `#[inline(always)]` and only ever run inside a function
//! compiled with the matching `#[target_feature]` after run-time detection (see
//! `lockstep::group_avx2` and `lockstep::group_avx512`), so their intrinsics inline into that
//! code. That is the invariant their `unsafe` blocks rely on. SSE2 and NEON are part of their
//! architectures, so theirs need no detection.

/// Lanes of a lockstep group: the registers of [`Simd::Regs`] hold this many together.
pub(crate) const GROUP: usize = 32;

/// Operations on [`Simd::LANES`] 32-bit lanes, held in `Self::R`.
pub(crate) trait Simd: Copy {
    type R: Copy;
    /// Lanes per register.
    const LANES: usize;
    /// The registers of one group of [`GROUP`] lanes.
    type Regs: Copy + AsRef<[Self::R]> + AsMut<[Self::R]>;
    /// The registers of a group, each `r`. (No closure builds them: a closure does not inherit
    /// the caller's target features, and the intrinsics called in one may not inline.)
    fn regs(r: Self::R) -> Self::Regs;
    fn splat(x: i32) -> Self::R;
    /// The first [`Simd::LANES`] values of `a`.
    fn load(a: &[i32]) -> Self::R;
    /// Into the first [`Simd::LANES`] values of `out`.
    fn store(r: Self::R, out: &mut [i32]);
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
    /// Per lane, the two 16-bit halves of a times those of b, as signed numbers, summed: exact
    /// wherever no half is −2¹⁵ (one instruction, `pmaddwd`, on x86).
    fn dot16(a: Self::R, b: Self::R) -> Self::R;
    /// Lanes where a > b (signed).
    fn gt(a: Self::R, b: Self::R) -> Self::R;
    fn eq(a: Self::R, b: Self::R) -> Self::R;
    /// a where the mask is set, else b.
    fn select(mask: Self::R, a: Self::R, b: Self::R) -> Self::R;
    /// a << n in every lane (0 ≤ n < 32): one count for all lanes, as for [`Simd::shr`].
    fn shl(a: Self::R, n: u32) -> Self::R;
    /// 1 << n per lane (0 ≤ n < 32).
    fn pow2(n: Self::R) -> Self::R;
    /// a >> n in every lane, shifting in zeros (0 ≤ n < 32): one count for all lanes, which
    /// SSE2 and NEON shift by in one instruction.
    fn shr(a: Self::R, n: u32) -> Self::R;
    /// The exponent of a as f32, unbiased: ⌊log₂ a⌋ for 0 < a < 2²⁴ (where the conversion is
    /// exact), the same bits on every implementation for any a.
    fn ilog2(a: Self::R) -> Self::R;
    fn any(mask: Self::R) -> bool;
    /// One bit per lane: bit l is set where lane l of the mask is.
    fn bits(mask: Self::R) -> u32;
    /// table[min(index, len − 1)] per lane (indices as unsigned).
    fn gather(table: &[i32], index: Self::R) -> Self::R;
    /// Where each lane of `values` goes when the lanes of `mask` are packed (see
    /// [`Simd::compress_with`]), and how many there are: formed once for several registers
    /// packed by the same mask.
    type Order: Copy;
    fn order(mask: Self::R) -> (Self::Order, usize);
    /// Writes the lanes of `values` that `order`'s mask has set, in lane order, to the front of
    /// `out` (which must hold [`Simd::LANES`] values: the rest of them are left unspecified).
    fn compress_with(order: Self::Order, values: Self::R, out: &mut [i32]);
    /// Writes the lanes of `values` where the mask is set, in lane order, to the front of
    /// `out` (which must hold [`Simd::LANES`] values: the rest of them are left unspecified)
    /// and returns how many there are.
    #[inline(always)]
    fn compress(mask: Self::R, values: Self::R, out: &mut [i32]) -> usize {
        let (order, n) = Self::order(mask);
        Self::compress_with(order, values, out);
        n
    }
    /// The x, y and z components of the [`Simd::LANES`] normals of `normals` into the front of
    /// the three rows of `out`.
    #[inline(always)]
    fn deinterleave(normals: &[[f32; 3]], out: [&mut [f32]; 3]) {
        let [x, y, z] = out;
        for (l, n) in normals[..Self::LANES].iter().enumerate() {
            (x[l], y[l], z[l]) = (n[0], n[1], n[2]);
        }
    }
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

/// All ones where b, else zeros.
#[inline(always)]
const fn mask(b: bool) -> i32 {
    -(b as i32)
}

/// a where the mask (all ones or zeros) is set, else b, bitwise.
#[inline(always)]
const fn choose(m: i32, a: i32, b: i32) -> i32 {
    (a & m) | (b & !m)
}

impl Simd for Portable {
    type R = [i32; 8];
    const LANES: usize = 8;
    type Order = u32;
    type Regs = [Self::R; GROUP / 8];
    #[inline(always)]
    fn regs(r: Self::R) -> Self::Regs {
        [r; GROUP / 8]
    }
    // Written as the baseline's instructions do it (SSE2 on x86-64 has no lane select, min or
    // max of 32-bit lanes): compares give masks, and masks choose bitwise, so
    // that every operation vectorises instead of becoming a branch or a scalar loop per lane.
    lanewise! {
        add => |x, y| x.wrapping_add(y),
        sub => |x, y| x.wrapping_sub(y),
        mul => |x, y| x.wrapping_mul(y),
        and => |x, y| x & y,
        or => |x, y| x | y,
        and_not => |x, y| x & !y,
        min => |x, y| choose(mask(x > y), y, x),
        max => |x, y| choose(mask(x > y), x, y),
        gt => |x, y| mask(x > y),
        eq => |x, y| mask(x == y),
    }
    #[inline(always)]
    fn splat(x: i32) -> Self::R {
        [x; 8]
    }
    #[inline(always)]
    fn load(a: &[i32]) -> Self::R {
        a[..8].try_into().unwrap()
    }
    #[inline(always)]
    fn store(r: Self::R, out: &mut [i32]) {
        out[..8].copy_from_slice(&r);
    }
    #[inline(always)]
    fn abs(a: Self::R) -> Self::R {
        a.map(i32::wrapping_abs)
    }
    #[inline(always)]
    fn dot16(a: Self::R, b: Self::R) -> Self::R {
        let half = |x: i32, h: u32| (x >> (16 * h)) as i16 as i32;
        std::array::from_fn(|l| {
            let (x, y) = (a[l], b[l]);
            (half(x, 0) * half(y, 0)).wrapping_add(half(x, 1) * half(y, 1))
        })
    }
    #[inline(always)]
    fn select(m: Self::R, a: Self::R, b: Self::R) -> Self::R {
        std::array::from_fn(|l| choose(m[l], a[l], b[l]))
    }
    #[inline(always)]
    fn shl(a: Self::R, n: u32) -> Self::R {
        a.map(|x| x << (n & 31))
    }
    #[inline(always)]
    fn pow2(n: Self::R) -> Self::R {
        n.map(|n| 1 << (n as u32 & 31))
    }
    #[inline(always)]
    fn shr(a: Self::R, n: u32) -> Self::R {
        a.map(|x| ((x as u32) >> (n & 31)) as i32)
    }
    #[inline(always)]
    fn ilog2(a: Self::R) -> Self::R {
        a.map(|x| ((x as f32).to_bits() >> 23) as i32 - 127)
    }
    #[inline(always)]
    fn any(m: Self::R) -> bool {
        m.iter().fold(0, |a, &x| a | x) != 0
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
    #[inline(always)]
    fn order(m: Self::R) -> (u32, usize) {
        let bits = Self::bits(m);
        (bits, bits.count_ones() as usize)
    }
    /// Branch-free: every lane is written at the next free place, which moves on past the
    /// lanes kept (a branch per lane would mispredict on about half of them).
    #[inline(always)]
    fn compress_with(bits: u32, values: Self::R, out: &mut [i32]) {
        let out = &mut out[..8];
        let mut n = 0;
        for (l, &v) in values.iter().enumerate() {
            out[n.min(7)] = v;
            n += (bits >> l & 1) as usize;
        }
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

/// Operations of the intrinsic implementations that are one intrinsic of (a, b); each use sits
/// in an impl whose SAFETY comment covers it.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
macro_rules! binary {
    ($($name:ident => $intrinsic:ident),* $(,)?) => {
        $(
            #[inline(always)]
            fn $name(a: Self::R, b: Self::R) -> Self::R {
                // SAFETY: see the impl this expands in.
                unsafe { $intrinsic(a, b) }
            }
        )*
    };
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx2::Avx2;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{Simd, GROUP};

    #[derive(Clone, Copy)]
    pub(crate) struct Avx2;

    // SAFETY (every block below): AVX2 is present, because these methods only run inside
    // functions compiled with `target_feature(enable = "avx2")` after run-time detection (see
    // the module docs); the loads and stores touch exactly the 8 lanes of the arrays passed.
    impl Simd for Avx2 {
        type R = __m256i;
        const LANES: usize = 8;
        type Order = __m256i;
        type Regs = [Self::R; GROUP / 8];
        #[inline(always)]
        fn regs(r: Self::R) -> Self::Regs {
            [r; GROUP / 8]
        }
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
            dot16 => _mm256_madd_epi16,
        }
        #[inline(always)]
        fn splat(x: i32) -> Self::R {
            unsafe { _mm256_set1_epi32(x) }
        }
        #[inline(always)]
        fn load(a: &[i32]) -> Self::R {
            let a = &a[..8];
            unsafe { _mm256_loadu_si256(a.as_ptr() as *const __m256i) }
        }
        #[inline(always)]
        fn store(r: Self::R, out: &mut [i32]) {
            let out = &mut out[..8];
            unsafe { _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, r) };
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
        fn select(m: Self::R, a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm256_blendv_epi8(b, a, m) }
        }
        #[inline(always)]
        fn shl(a: Self::R, n: u32) -> Self::R {
            unsafe { _mm256_sll_epi32(a, _mm_cvtsi32_si128(n as i32)) }
        }
        #[inline(always)]
        fn pow2(n: Self::R) -> Self::R {
            unsafe { _mm256_sllv_epi32(_mm256_set1_epi32(1), n) }
        }
        #[inline(always)]
        fn shr(a: Self::R, n: u32) -> Self::R {
            unsafe { _mm256_srl_epi32(a, _mm_cvtsi32_si128(n as i32)) }
        }
        #[inline(always)]
        fn ilog2(a: Self::R) -> Self::R {
            unsafe {
                let bits = _mm256_castps_si256(_mm256_cvtepi32_ps(a));
                _mm256_sub_epi32(_mm256_srli_epi32::<23>(bits), _mm256_set1_epi32(127))
            }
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
        /// The permutation from a table: per mask of 8 bits, the kept lanes' indices as
        /// nibbles (lowest first), spread to lanes by a broadcast and shifts.
        #[inline(always)]
        fn order(mask: Self::R) -> (__m256i, usize) {
            let bits = Self::bits(mask);
            unsafe {
                let packed = _mm256_set1_epi32(KEPT_LANES[bits as usize] as i32);
                let shifts = _mm256_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28);
                let index =
                    _mm256_and_si256(_mm256_srlv_epi32(packed, shifts), _mm256_set1_epi32(15));
                (index, bits.count_ones() as usize)
            }
        }
        #[inline(always)]
        fn compress_with(index: __m256i, values: Self::R, out: &mut [i32]) {
            Self::store(unsafe { _mm256_permutevar8x32_epi32(values, index) }, out)
        }
        /// Eight normals as three registers x0 y0 z0 x1 | y1 z1 x2 y2 | … : each component is
        /// in lanes 3k + c of the three together, so two blends gather a component's eight
        /// values into one register (out of order) and one permute orders them.
        #[inline(always)]
        fn deinterleave(normals: &[[f32; 3]], out: [&mut [f32]; 3]) {
            let flat = normals[..8].as_flattened();
            let [x, y, z] = out;
            let (x, y, z) = (&mut x[..8], &mut y[..8], &mut z[..8]);
            unsafe {
                let a = _mm256_loadu_ps(flat.as_ptr());
                let b = _mm256_loadu_ps(flat.as_ptr().add(8));
                let c = _mm256_loadu_ps(flat.as_ptr().add(16));
                // x: lanes 0, 3, 6 of a, 1, 4, 7 of b, 2, 5 of c.
                let xs = _mm256_blend_ps::<0b0010_0100>(_mm256_blend_ps::<0b1001_0010>(a, b), c);
                // y: lanes 1, 4, 7 of a, 2, 5 of b, 0, 3, 6 of c.
                let ys = _mm256_blend_ps::<0b0100_1001>(_mm256_blend_ps::<0b0010_0100>(a, b), c);
                // z: lanes 2, 5 of a, 0, 3, 6 of b, 1, 4, 7 of c.
                let zs = _mm256_blend_ps::<0b1001_0010>(_mm256_blend_ps::<0b0100_1001>(a, b), c);
                let xs = _mm256_permutevar8x32_ps(xs, _mm256_setr_epi32(0, 3, 6, 1, 4, 7, 2, 5));
                let ys = _mm256_permutevar8x32_ps(ys, _mm256_setr_epi32(1, 4, 7, 2, 5, 0, 3, 6));
                let zs = _mm256_permutevar8x32_ps(zs, _mm256_setr_epi32(2, 5, 0, 3, 6, 1, 4, 7));
                _mm256_storeu_ps(x.as_mut_ptr(), xs);
                _mm256_storeu_ps(y.as_mut_ptr(), ys);
                _mm256_storeu_ps(z.as_mut_ptr(), zs);
            }
        }
    }

    /// For each mask of 8 lanes, the lanes it keeps in order, a nibble each from the lowest.
    const KEPT_LANES: [u32; 256] = {
        let mut table = [0; 256];
        let mut mask = 0;
        while mask < 256 {
            let (mut lane, mut n, mut packed) = (0, 0, 0u32);
            while lane < 8 {
                if mask >> lane & 1 == 1 {
                    packed |= (lane as u32) << (4 * n);
                    n += 1;
                }
                lane += 1;
            }
            table[mask] = packed;
            mask += 1;
        }
        table
    };
}

#[cfg(target_arch = "x86_64")]
pub(crate) use sse2::Sse2;

#[cfg(target_arch = "x86_64")]
mod sse2 {
    use std::arch::x86_64::*;

    use super::{Simd, GROUP};

    /// Four lanes in one SSE2 register: the x86-64 baseline, so it runs on every x86-64 CPU
    /// without detection. SSE2 lacks 32-bit multiplies, min, max, blends, per-lane shifts,
    /// gathers and compress stores; each is built from what it has below, the same bits as the
    /// portable lanes (checked in the tests).
    #[derive(Clone, Copy)]
    pub(crate) struct Sse2;

    // SAFETY (every block below): SSE2 is part of x86-64, so every intrinsic here is available
    // on any CPU this code runs on; loads and stores touch exactly 4 lanes of the slices passed
    // (checked by slicing).
    impl Simd for Sse2 {
        type R = __m128i;
        const LANES: usize = 4;
        type Order = u32;
        type Regs = [Self::R; GROUP / 4];
        #[inline(always)]
        fn regs(r: Self::R) -> Self::Regs {
            [r; GROUP / 4]
        }
        binary! {
            add => _mm_add_epi32,
            sub => _mm_sub_epi32,
            and => _mm_and_si128,
            or => _mm_or_si128,
            gt => _mm_cmpgt_epi32,
            eq => _mm_cmpeq_epi32,
            dot16 => _mm_madd_epi16,
        }
        #[inline(always)]
        fn splat(x: i32) -> Self::R {
            unsafe { _mm_set1_epi32(x) }
        }
        #[inline(always)]
        fn load(a: &[i32]) -> Self::R {
            let a = &a[..4];
            unsafe { _mm_loadu_si128(a.as_ptr() as *const __m128i) }
        }
        #[inline(always)]
        fn store(r: Self::R, out: &mut [i32]) {
            let out = &mut out[..4];
            unsafe { _mm_storeu_si128(out.as_mut_ptr() as *mut __m128i, r) };
        }
        /// The low 32 bits of the products, from the two 64-bit products of even and of odd
        /// lanes (`pmuludq`): the low half of a product is the same signed or unsigned.
        #[inline(always)]
        fn mul(a: Self::R, b: Self::R) -> Self::R {
            unsafe {
                let even = _mm_mul_epu32(a, b);
                let odd = _mm_mul_epu32(_mm_srli_epi64::<32>(a), _mm_srli_epi64::<32>(b));
                _mm_unpacklo_epi32(
                    _mm_shuffle_epi32::<0b00_00_10_00>(even),
                    _mm_shuffle_epi32::<0b00_00_10_00>(odd),
                )
            }
        }
        #[inline(always)]
        fn and_not(a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm_andnot_si128(b, a) }
        }
        #[inline(always)]
        fn min(a: Self::R, b: Self::R) -> Self::R {
            Self::select(Self::gt(a, b), b, a)
        }
        #[inline(always)]
        fn max(a: Self::R, b: Self::R) -> Self::R {
            Self::select(Self::gt(a, b), a, b)
        }
        /// (a ^ s) − s for s the sign of a (all ones where negative): |a|, wrapping at i32::MIN.
        #[inline(always)]
        fn abs(a: Self::R) -> Self::R {
            unsafe {
                let sign = _mm_srai_epi32::<31>(a);
                _mm_sub_epi32(_mm_xor_si128(a, sign), sign)
            }
        }
        #[inline(always)]
        fn select(m: Self::R, a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm_or_si128(_mm_and_si128(m, a), _mm_andnot_si128(m, b)) }
        }
        #[inline(always)]
        fn shl(a: Self::R, n: u32) -> Self::R {
            unsafe { _mm_sll_epi32(a, _mm_cvtsi32_si128(n as i32)) }
        }
        #[inline(always)]
        fn shr(a: Self::R, n: u32) -> Self::R {
            unsafe { _mm_srl_epi32(a, _mm_cvtsi32_si128(n as i32)) }
        }
        /// 2ⁿ built as an f32 (exponent n + 127) and converted: exact for n ≤ 30, and for
        /// n = 31 the conversion overflows to 0x8000_0000, which is 1 << 31.
        #[inline(always)]
        fn pow2(n: Self::R) -> Self::R {
            unsafe {
                let exponent = _mm_slli_epi32::<23>(_mm_add_epi32(n, _mm_set1_epi32(127)));
                _mm_cvttps_epi32(_mm_castsi128_ps(exponent))
            }
        }
        #[inline(always)]
        fn ilog2(a: Self::R) -> Self::R {
            unsafe {
                let bits = _mm_castps_si128(_mm_cvtepi32_ps(a));
                _mm_sub_epi32(_mm_srli_epi32::<23>(bits), _mm_set1_epi32(127))
            }
        }
        #[inline(always)]
        fn any(m: Self::R) -> bool {
            unsafe { _mm_movemask_epi8(m) != 0 }
        }
        #[inline(always)]
        fn bits(m: Self::R) -> u32 {
            unsafe { _mm_movemask_ps(_mm_castsi128_ps(m)) as u32 }
        }
        /// A lane at a time (SSE2 has no gather).
        #[inline(always)]
        fn gather(table: &[i32], index: Self::R) -> Self::R {
            let last = table.len() - 1;
            let mut i = [0; 4];
            Self::store(index, &mut i);
            let at = |l: usize| table[(i[l] as u32 as usize).min(last)];
            unsafe { _mm_setr_epi32(at(0), at(1), at(2), at(3)) }
        }
        #[inline(always)]
        fn order(m: Self::R) -> (u32, usize) {
            let bits = Self::bits(m);
            (bits, bits.count_ones() as usize)
        }
        /// Branch-free, a lane at a time, as the portable compress (SSE2 has no permute by
        /// lane indices).
        #[inline(always)]
        fn compress_with(bits: u32, values: Self::R, out: &mut [i32]) {
            let out = &mut out[..4];
            let mut v = [0; 4];
            Self::store(values, &mut v);
            let mut n = 0;
            for (l, &v) in v.iter().enumerate() {
                out[n.min(3)] = v;
                n += (bits >> l & 1) as usize;
            }
        }
    }
}

#[cfg(target_arch = "aarch64")]
pub(crate) use neon::Neon;

#[cfg(target_arch = "aarch64")]
mod neon {
    use std::arch::aarch64::*;

    use super::{Simd, GROUP};

    /// Four lanes in one NEON register: aarch64's baseline, so it runs on every aarch64 CPU
    /// without detection. NEON has multiplies, min and max, bit selects and per-lane shifts;
    /// gathers are a lane at a time, and compress stores one byte table lookup
    /// (`tbl`) from a table of the 16 masks.
    #[derive(Clone, Copy)]
    pub(crate) struct Neon;

    /// A compare of (a, b), its unsigned mask reinterpreted.
    macro_rules! neon_compare {
        ($($name:ident => $intrinsic:ident),* $(,)?) => {
            $(
                #[inline(always)]
                fn $name(a: Self::R, b: Self::R) -> Self::R {
                    // SAFETY: see the impl this expands in.
                    unsafe { vreinterpretq_s32_u32($intrinsic(a, b)) }
                }
            )*
        };
    }

    // SAFETY (every block below): NEON is part of aarch64 (the `neon` target feature is on for
    // every aarch64 target Rust builds for), so every intrinsic here is available on any CPU
    // this code runs on; loads and stores touch exactly 4 lanes of the slices passed (checked
    // by slicing).
    impl Simd for Neon {
        type R = int32x4_t;
        const LANES: usize = 4;
        type Order = uint8x16_t;
        type Regs = [Self::R; GROUP / 4];
        #[inline(always)]
        fn regs(r: Self::R) -> Self::Regs {
            [r; GROUP / 4]
        }
        binary! {
            add => vaddq_s32,
            sub => vsubq_s32,
            mul => vmulq_s32,
            and => vandq_s32,
            or => vorrq_s32,
            and_not => vbicq_s32,
            min => vminq_s32,
            max => vmaxq_s32,
        }
        neon_compare! {
            gt => vcgtq_s32,
            eq => vceqq_s32,
        }
        #[inline(always)]
        fn splat(x: i32) -> Self::R {
            unsafe { vdupq_n_s32(x) }
        }
        #[inline(always)]
        fn load(a: &[i32]) -> Self::R {
            let a = &a[..4];
            unsafe { vld1q_s32(a.as_ptr()) }
        }
        #[inline(always)]
        fn store(r: Self::R, out: &mut [i32]) {
            let out = &mut out[..4];
            unsafe { vst1q_s32(out.as_mut_ptr(), r) };
        }
        /// Wrapping at i32::MIN, as `wrapping_abs` (`abs`, not the saturating `sqabs`).
        #[inline(always)]
        fn abs(a: Self::R) -> Self::R {
            unsafe { vabsq_s32(a) }
        }
        /// The halves' products widened to 32 bits (`smull`, `smull2`: lane 2l holds the low
        /// halves' product of lane l, 2l + 1 the high halves'), then added in pairs (`addp`).
        #[inline(always)]
        fn dot16(a: Self::R, b: Self::R) -> Self::R {
            unsafe {
                let (a, b) = (vreinterpretq_s16_s32(a), vreinterpretq_s16_s32(b));
                let low = vmull_s16(vget_low_s16(a), vget_low_s16(b));
                let high = vmull_high_s16(a, b);
                vpaddq_s32(low, high)
            }
        }
        #[inline(always)]
        fn select(m: Self::R, a: Self::R, b: Self::R) -> Self::R {
            unsafe { vbslq_s32(vreinterpretq_u32_s32(m), a, b) }
        }
        #[inline(always)]
        fn shl(a: Self::R, n: u32) -> Self::R {
            unsafe { vshlq_s32(a, vdupq_n_s32(n as i32)) }
        }
        /// A shift by −n (`ushl` shifts right by negative counts).
        #[inline(always)]
        fn shr(a: Self::R, n: u32) -> Self::R {
            unsafe {
                let a = vreinterpretq_u32_s32(a);
                vreinterpretq_s32_u32(vshlq_u32(a, vdupq_n_s32(-(n as i32))))
            }
        }
        #[inline(always)]
        fn pow2(n: Self::R) -> Self::R {
            unsafe { vshlq_s32(vdupq_n_s32(1), n) }
        }
        /// `scvtf` rounds to nearest, as `as f32` does and `cvtdq2ps` under x86's default
        /// rounding, so the exponent has the same bits on every implementation.
        #[inline(always)]
        fn ilog2(a: Self::R) -> Self::R {
            unsafe {
                let bits = vreinterpretq_u32_f32(vcvtq_f32_s32(a));
                let exponent = vreinterpretq_s32_u32(vshrq_n_u32::<23>(bits));
                vsubq_s32(exponent, vdupq_n_s32(127))
            }
        }
        #[inline(always)]
        fn any(m: Self::R) -> bool {
            unsafe { vmaxvq_u32(vreinterpretq_u32_s32(m)) != 0 }
        }
        #[inline(always)]
        fn bits(m: Self::R) -> u32 {
            unsafe {
                let weights = vld1q_u32([1, 2, 4, 8].as_ptr());
                vaddvq_u32(vandq_u32(vreinterpretq_u32_s32(m), weights))
            }
        }
        /// A lane at a time (NEON has no gather).
        #[inline(always)]
        fn gather(table: &[i32], index: Self::R) -> Self::R {
            let last = table.len() - 1;
            let mut i = [0; 4];
            Self::store(index, &mut i);
            let v = i.map(|i| table[(i as u32 as usize).min(last)]);
            Self::load(&v)
        }
        /// The byte indices that pack the kept lanes to the front, from [`KEPT_BYTES`].
        #[inline(always)]
        fn order(m: Self::R) -> (uint8x16_t, usize) {
            let bits = Self::bits(m);
            let index = unsafe { vld1q_u8(KEPT_BYTES[bits as usize].as_ptr()) };
            (index, bits.count_ones() as usize)
        }
        #[inline(always)]
        fn compress_with(index: uint8x16_t, values: Self::R, out: &mut [i32]) {
            let packed = unsafe { vqtbl1q_u8(vreinterpretq_u8_s32(values), index) };
            Self::store(unsafe { vreinterpretq_s32_u8(packed) }, out)
        }
        /// `ld3` loads four normals and splits their components in one instruction.
        #[inline(always)]
        fn deinterleave(normals: &[[f32; 3]], out: [&mut [f32]; 3]) {
            let flat = &normals[..4].as_flattened();
            let [x, y, z] = out;
            let (x, y, z) = (&mut x[..4], &mut y[..4], &mut z[..4]);
            unsafe {
                let v = vld3q_f32(flat.as_ptr());
                vst1q_f32(x.as_mut_ptr(), v.0);
                vst1q_f32(y.as_mut_ptr(), v.1);
                vst1q_f32(z.as_mut_ptr(), v.2);
            }
        }
    }

    /// For each mask of 4 lanes, the bytes of the lanes it keeps, in order, then zeros (lanes
    /// past the kept ones are unspecified).
    const KEPT_BYTES: [[u8; 16]; 16] = {
        let mut table = [[0; 16]; 16];
        let mut mask = 0;
        while mask < 16 {
            let (mut lane, mut n) = (0, 0);
            while lane < 4 {
                if mask >> lane & 1 == 1 {
                    let mut b = 0;
                    while b < 4 {
                        table[mask][4 * n + b] = (4 * lane + b) as u8;
                        b += 1;
                    }
                    n += 1;
                }
                lane += 1;
            }
            mask += 1;
        }
        table
    };
}

#[cfg(target_arch = "x86_64")]
pub(crate) use avx512::Avx512;

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{Simd, GROUP};

    /// Sixteen lanes in one AVX-512 register; masks are lanes of all ones or zeros, as for AVX2,
    /// made from and turned back into mask registers (AVX-512 DQ), which the compiler folds.
    #[derive(Clone, Copy)]
    pub(crate) struct Avx512;

    /// Compares that give a mask register, as a vector mask.
    macro_rules! compare {
        ($($name:ident => $intrinsic:ident),* $(,)?) => {
            $(
                #[inline(always)]
                fn $name(a: Self::R, b: Self::R) -> Self::R {
                    // SAFETY: see below.
                    unsafe { _mm512_movm_epi32($intrinsic(a, b)) }
                }
            )*
        };
    }

    // SAFETY (every block below): AVX-512 F and DQ are present, because these methods only run
    // inside functions compiled with `target_feature(enable = "avx512f,…")` after run-time
    // detection (see `lockstep::group_avx512`); loads and stores touch exactly 16 lanes of the
    // slices passed (checked by slicing).
    impl Simd for Avx512 {
        type R = __m512i;
        const LANES: usize = 16;
        type Order = __mmask16;
        type Regs = [Self::R; GROUP / 16];
        #[inline(always)]
        fn regs(r: Self::R) -> Self::Regs {
            [r; GROUP / 16]
        }
        binary! {
            add => _mm512_add_epi32,
            sub => _mm512_sub_epi32,
            mul => _mm512_mullo_epi32,
            and => _mm512_and_si512,
            or => _mm512_or_si512,
            min => _mm512_min_epi32,
            max => _mm512_max_epi32,
            dot16 => _mm512_madd_epi16,
        }
        compare! {
            gt => _mm512_cmpgt_epi32_mask,
            eq => _mm512_cmpeq_epi32_mask,
        }
        #[inline(always)]
        fn splat(x: i32) -> Self::R {
            unsafe { _mm512_set1_epi32(x) }
        }
        #[inline(always)]
        fn load(a: &[i32]) -> Self::R {
            let a = &a[..16];
            unsafe { _mm512_loadu_si512(a.as_ptr() as *const __m512i) }
        }
        #[inline(always)]
        fn store(r: Self::R, out: &mut [i32]) {
            let out = &mut out[..16];
            unsafe { _mm512_storeu_si512(out.as_mut_ptr() as *mut __m512i, r) };
        }
        #[inline(always)]
        fn and_not(a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm512_andnot_si512(b, a) }
        }
        #[inline(always)]
        fn abs(a: Self::R) -> Self::R {
            unsafe { _mm512_abs_epi32(a) }
        }
        #[inline(always)]
        fn shl(a: Self::R, n: u32) -> Self::R {
            unsafe { _mm512_sll_epi32(a, _mm_cvtsi32_si128(n as i32)) }
        }
        #[inline(always)]
        fn shr(a: Self::R, n: u32) -> Self::R {
            unsafe { _mm512_srl_epi32(a, _mm_cvtsi32_si128(n as i32)) }
        }
        #[inline(always)]
        fn pow2(n: Self::R) -> Self::R {
            unsafe { _mm512_sllv_epi32(_mm512_set1_epi32(1), n) }
        }
        #[inline(always)]
        fn ilog2(a: Self::R) -> Self::R {
            unsafe {
                let bits = _mm512_castps_si512(_mm512_cvtepi32_ps(a));
                _mm512_sub_epi32(_mm512_srli_epi32::<23>(bits), _mm512_set1_epi32(127))
            }
        }
        #[inline(always)]
        fn select(m: Self::R, a: Self::R, b: Self::R) -> Self::R {
            unsafe { _mm512_mask_blend_epi32(_mm512_movepi32_mask(m), b, a) }
        }
        #[inline(always)]
        fn any(m: Self::R) -> bool {
            unsafe { _mm512_movepi32_mask(m) != 0 }
        }
        #[inline(always)]
        fn bits(m: Self::R) -> u32 {
            unsafe { _mm512_movepi32_mask(m) as u32 }
        }
        #[inline(always)]
        fn gather(table: &[i32], index: Self::R) -> Self::R {
            let last = (table.len() - 1).min(i32::MAX as usize) as i32;
            // SAFETY: as above; the clamp keeps every read inside `table`.
            unsafe {
                let i = _mm512_min_epu32(index, _mm512_set1_epi32(last));
                _mm512_i32gather_epi32::<4>(i, table.as_ptr())
            }
        }
        #[inline(always)]
        fn order(mask: Self::R) -> (__mmask16, usize) {
            let m = unsafe { _mm512_movepi32_mask(mask) };
            (m, m.count_ones() as usize)
        }
        #[inline(always)]
        fn compress_with(m: __mmask16, values: Self::R, out: &mut [i32]) {
            let out = &mut out[..16];
            // SAFETY: as above; the store writes the 16 values of `out`.
            unsafe {
                let packed = _mm512_maskz_compress_epi32(m, values);
                _mm512_storeu_si512(out.as_mut_ptr() as *mut __m512i, packed);
            }
        }
        #[inline(always)]
        fn deinterleave(normals: &[[f32; 3]], out: [&mut [f32]; 3]) {
            // Two halves of eight, with AVX2 (present wherever AVX-512 is, and enabled in the
            // same functions).
            let [x, y, z] = out;
            let (xs, ys, zs) = (x.split_at_mut(8), y.split_at_mut(8), z.split_at_mut(8));
            super::Avx2::deinterleave(&normals[..8], [xs.0, ys.0, zs.0]);
            super::Avx2::deinterleave(&normals[8..16], [xs.1, ys.1, zs.1]);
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
        if !crate::cpu::lockstep::Isa::Avx2.is_supported() {
            return;
        }
        // SAFETY: AVX2 was detected just above.
        unsafe { check_avx2() }
    }

    /// Every SSE2 operation gives what the portable one does (SSE2 is x86-64's baseline).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn sse2_lanes_match_portable_lanes() {
        check::<Sse2>()
    }

    /// Every NEON operation gives what the portable one does (NEON is aarch64's baseline).
    #[cfg(target_arch = "aarch64")]
    #[test]
    fn neon_lanes_match_portable_lanes() {
        check::<Neon>()
    }

    /// `dot16` is the sum of the halves' products, for halves from −2¹⁵ + 1 to 2¹⁵ − 1.
    #[test]
    fn dot16_sums_the_products_of_the_halves() {
        let halves = [0, 1, -1, 16_385, -16_385, 32_767, -32_767, 12_345];
        for (i, &a0) in halves.iter().enumerate() {
            for &b0 in &halves {
                let (a1, b1) = (halves[(i + 3) % 8], -b0 / 2);
                let pack = |lo: i32, hi: i32| (lo & 0xffff) | (hi << 16);
                let got = Portable::dot16([pack(a0, a1); 8], [pack(b0, b1); 8]);
                assert_eq!(got, [a0 * b0 + a1 * b1; 8], "({a0}, {a1})·({b0}, {b1})");
            }
        }
    }

    /// `ilog2` is ⌊log₂ a⌋ for every a the sweep takes it of (1 ≤ a < 2²⁴): each power of two,
    /// the values either side of it, and a spread between.
    #[test]
    fn ilog2_is_the_floor_of_log2_below_2_pow_24() {
        let powers = (0..24).flat_map(|k| [(1 << k) - 1, 1 << k, (1 << k) + 1]);
        let spread = (1..(1 << 24)).step_by(9_973);
        for a in powers.chain(spread).filter(|&a| (1..1 << 24).contains(&a)) {
            let got = Portable::ilog2([a; 8]);
            assert_eq!(got, [(a as u32).ilog2() as i32; 8], "ilog2({a})");
        }
    }

    /// Every AVX-512 operation gives what the portable one does on each half of its 16 lanes.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx512_lanes_match_portable_lanes() {
        if !crate::cpu::lockstep::Isa::Avx512.is_supported() {
            eprintln!("no AVX-512 on this CPU: its lanes are not checked here");
            return;
        }
        // SAFETY: AVX-512 F/VL/BW/DQ were detected just above.
        unsafe { check_avx512() }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn check_avx2() {
        check::<Avx2>()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512vl,avx512bw,avx512dq")]
    unsafe fn check_avx512() {
        check::<Avx512>()
    }

    /// The first `A::LANES` of 16 values.
    fn stored<A: Simd>(r: A::R) -> Vec<i32> {
        let mut out = [0; 16];
        A::store(r, &mut out);
        out[..A::LANES].to_vec()
    }

    /// A portable operation on each eight of 16 values, the first `lanes` of them kept.
    fn halves(lanes: usize, f: impl Fn(usize) -> [i32; 8]) -> Vec<i32> {
        [f(0), f(1)].concat()[..lanes].to_vec()
    }

    /// Two operands of 16 lanes: the extremes and small values, in different orders.
    fn operands() -> ([i32; 16], [i32; 16]) {
        let values = [0, 1, -1, 7, i32::MIN, i32::MAX, 1 << 20, -(1 << 20)];
        let rotated = |k: usize| {
            let mut v = values;
            v.rotate_left(k);
            v
        };
        let a: [i32; 16] = [values, rotated(5)].concat().try_into().unwrap();
        let b: [i32; 16] = [rotated(3), rotated(1)].concat().try_into().unwrap();
        (a, b)
    }

    /// Every operation of `A` against the portable one, and its masks.
    #[inline(always)]
    fn check<A: Simd>() {
        check_ops::<A>();
        check_masks::<A>();
        check_deinterleave::<A>();
        check_deinterleave::<Portable>();
    }

    /// `deinterleave` puts component c of normal l at row c, place l, from any start.
    #[inline(always)]
    fn check_deinterleave<A: Simd>() {
        let normals: Vec<[f32; 3]> = (0..40)
            .map(|i| [i as f32, -(i as f32) - 0.5, 1000.0 + i as f32])
            .collect();
        for start in 0..normals.len() - A::LANES {
            let mut rows = [[f32::NAN; 16]; 3];
            let [x, y, z] = &mut rows;
            A::deinterleave(&normals[start..], [x, y, z]);
            for (l, n) in normals[start..start + A::LANES].iter().enumerate() {
                let got = [rows[0][l], rows[1][l], rows[2][l]];
                assert_eq!(got, *n, "normal {l} from {start}");
            }
        }
    }

    /// Each lane-wise operation of `A` gives the portable one's lanes.
    #[inline(always)]
    fn check_ops<A: Simd>() {
        type P = Portable;
        let (a, b) = operands();
        let n = [0, 1, 2, 5, 31, 3, 4, 30, 7, 0, 31, 16, 1, 9, 2, 8];
        #[rustfmt::skip]
        let index = [0, 5, 99, 100, -1, 50, 7, 1 << 30, 98, 1, 2, 3, 101, -7, 64, 33];
        let eight =
            |v: &[i32; 16], h: usize| -> [i32; 8] { v[h * 8..h * 8 + 8].try_into().unwrap() };
        let (va, vb, vn) = (A::load(&a), A::load(&b), A::load(&n));
        let table: Vec<i32> = (0..100).map(|i| i * 3 - 7).collect();
        let l = A::LANES;
        let p2 =
            |f: fn([i32; 8], [i32; 8]) -> [i32; 8]| halves(l, |h| f(eight(&a, h), eight(&b, h)));
        let pairs: [(&str, Vec<i32>, Vec<i32>); 16] = [
            ("dot16", stored::<A>(A::dot16(va, vb)), p2(P::dot16)),
            ("add", stored::<A>(A::add(va, vb)), p2(P::add)),
            ("sub", stored::<A>(A::sub(va, vb)), p2(P::sub)),
            ("mul", stored::<A>(A::mul(va, vb)), p2(P::mul)),
            ("and", stored::<A>(A::and(va, vb)), p2(P::and)),
            ("or", stored::<A>(A::or(va, vb)), p2(P::or)),
            ("and_not", stored::<A>(A::and_not(va, vb)), p2(P::and_not)),
            ("min", stored::<A>(A::min(va, vb)), p2(P::min)),
            ("max", stored::<A>(A::max(va, vb)), p2(P::max)),
            (
                "abs",
                stored::<A>(A::abs(va)),
                halves(l, |h| P::abs(eight(&a, h))),
            ),
            ("gt", stored::<A>(A::gt(va, vb)), p2(P::gt)),
            (
                "eq",
                stored::<A>(A::eq(va, va)),
                halves(l, |h| P::eq(eight(&a, h), eight(&a, h))),
            ),
            (
                "select",
                stored::<A>(A::select(A::gt(va, vb), va, vb)),
                p2(|a, b| P::select(P::gt(a, b), a, b)),
            ),
            (
                "pow2",
                stored::<A>(A::pow2(vn)),
                halves(l, |h| P::pow2(eight(&n, h))),
            ),
            (
                "ilog2",
                stored::<A>(A::ilog2(va)),
                halves(l, |h| P::ilog2(eight(&a, h))),
            ),
            (
                "gather",
                stored::<A>(A::gather(&table, A::load(&index))),
                halves(l, |h| P::gather(&table, eight(&index, h))),
            ),
        ];
        for (name, got, want) in pairs {
            assert_eq!(got, want, "{name}");
        }
        for count in [0, 1, 5, 16, 31] {
            let shl = halves(l, |h| P::shl(eight(&a, h), count));
            let shr = halves(l, |h| P::shr(eight(&a, h), count));
            assert_eq!(stored::<A>(A::shl(va, count)), shl, "shl {count}");
            assert_eq!(stored::<A>(A::shr(va, count)), shr, "shr {count}");
        }
    }

    /// `any`, `bits` and `compress` of `A`'s masks.
    #[inline(always)]
    fn check_masks<A: Simd>() {
        type P = Portable;
        let (a, b) = operands();
        let (va, vb, l) = (A::load(&a), A::load(&b), A::LANES);
        let eight = |v: &[i32; 16]| -> [i32; 8] { v[..8].try_into().unwrap() };
        assert!(A::any(va) && !A::any(A::splat(0)) && !P::any(P::splat(0)));
        let m = A::gt(va, vb);
        let want =
            |lanes: usize| -> u32 { (0..lanes).filter(|&i| a[i] > b[i]).map(|i| 1 << i).sum() };
        assert_eq!(A::bits(m), want(l));
        assert_eq!(P::bits(P::gt(eight(&a), eight(&b))), want(8));
        // One lane set, in each position: `any` and `bits` see it.
        for i in 0..l {
            let mut one = [0; 16];
            one[i] = -1;
            assert!(A::any(A::load(&one)));
            assert_eq!(A::bits(A::load(&one)), 1 << i);
        }
        // `compress` keeps the masked lanes in order, for every mask of the first eight lanes
        // (and the other lanes' bits set alternately).
        for pattern in 0..256u32 {
            let bits = pattern | if pattern % 2 == 0 { 0xaa00 } else { 0x5500 };
            let mask: [i32; 16] = std::array::from_fn(|i| -((bits >> i & 1) as i32));
            let want: Vec<i32> = (0..l).filter(|&i| mask[i] != 0).map(|i| a[i]).collect();
            let mut out = [i32::MIN; 16];
            let n = A::compress(A::load(&mask), va, &mut out);
            assert_eq!(out[..n], want[..], "compress {bits:#x}");
        }
    }
}
