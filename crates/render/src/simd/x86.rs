//! The x86-64 backends: AVX2 (eight lanes) and AVX-512 (sixteen lanes).
//!
//! # Safety
//! Every intrinsic here needs its instruction set. The tokens [`Avx2`] and [`Avx512`] are only made by their
//! `detect`, after `is_x86_feature_detected!` confirmed the instructions; every vector value is made by a
//! token's method (there is no other constructor), so an operation on a value runs on a CPU that has the
//! instructions. Memory is touched only by loads of slices checked to be long enough and by gathers whose
//! indices are clamped into their slice first.

use super::{Simd, WithSimd, MAX_LANES};
use std::arch::x86_64::*;
use std::ops::{Add, BitAnd, BitOr, BitXor, Div, Mul, Not, Sub};

/// Proof that the CPU has AVX2, BMI1, BMI2 and POPCNT (the eight-lane backend).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx2(());

/// Proof that the CPU has AVX-512F, BW, DQ and VL and the AVX2 backend's instructions (the sixteen-lane
/// backend).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Avx512(());

impl Avx2 {
    /// The eight lanes of `i` as unsigned numbers, two per 64-bit extract (cheaper than a store and eight
    /// reloads, which wait on the store).
    ///
    /// The eight-lane gathers are built from these and plain loads: on AMD Zen 3 a hardware gather of eight
    /// costs more than eight loads (measured: 20 against 15 cycles for eight 32-bit values, 20 against 10 for
    /// eight pairs). Zen 2, and Intel cores with the microcode mitigation of gather data sampling, are reported
    /// to gather more slowly still (not measured here).
    #[inline(always)]
    fn lanes_u32(self, i: __m256i) -> [u32; 8] {
        // SAFETY: AVX2 (the token), no memory access.
        let e: [u64; 4] = unsafe {
            let lo = _mm256_castsi256_si128(i);
            let hi = _mm256_extracti128_si256::<1>(i);
            [
                _mm_cvtsi128_si64(lo) as u64,
                _mm_extract_epi64::<1>(lo) as u64,
                _mm_cvtsi128_si64(hi) as u64,
                _mm_extract_epi64::<1>(hi) as u64,
            ]
        };
        [
            e[0] as u32,
            (e[0] >> 32) as u32,
            e[1] as u32,
            (e[1] >> 32) as u32,
            e[2] as u32,
            (e[2] >> 32) as u32,
            e[3] as u32,
            (e[3] >> 32) as u32,
        ]
    }

    /// The token, when this CPU has AVX2, BMI1, BMI2 and POPCNT.
    pub fn detect() -> Option<Self> {
        (is_x86_feature_detected!("avx2")
            && is_x86_feature_detected!("bmi1")
            && is_x86_feature_detected!("bmi2")
            && is_x86_feature_detected!("popcnt"))
        .then_some(Self(()))
    }
}

impl Avx512 {
    /// The sixteen lanes of `i` as unsigned numbers, two per 64-bit extract.
    ///
    /// The sixteen-lane gathers are built from these and plain loads, as the AVX2 ones are, except
    /// `gather_u16x4`. On AMD Zen 5 (2026-12-24) the loads gave 7–8% fewer cycles per frame in the render core
    /// (chest CT, ct-bone, 512², step 0.5; each gather tried both ways), although in a C loop of independent
    /// gathers the two were close (sixteen 32-bit values: 3.3 ns by `vpgatherdd`, 3.1–3.8 ns by loads); the
    /// four-`u16` reads of `gather_u16x4` were slower as loads than as two 64-bit gathers, and stay gathers.
    #[inline(always)]
    fn lanes_u32(self, i: __m512i) -> [u32; 16] {
        // SAFETY: AVX-512F (the token), no memory access.
        let e: [u64; 8] = unsafe {
            let q = [
                _mm512_castsi512_si128(i),
                _mm512_extracti32x4_epi32::<1>(i),
                _mm512_extracti32x4_epi32::<2>(i),
                _mm512_extracti32x4_epi32::<3>(i),
            ];
            [
                _mm_cvtsi128_si64(q[0]) as u64,
                _mm_extract_epi64::<1>(q[0]) as u64,
                _mm_cvtsi128_si64(q[1]) as u64,
                _mm_extract_epi64::<1>(q[1]) as u64,
                _mm_cvtsi128_si64(q[2]) as u64,
                _mm_extract_epi64::<1>(q[2]) as u64,
                _mm_cvtsi128_si64(q[3]) as u64,
                _mm_extract_epi64::<1>(q[3]) as u64,
            ]
        };
        let mut out = [0u32; 16];
        for k in 0..8 {
            out[2 * k] = e[k] as u32;
            out[2 * k + 1] = (e[k] >> 32) as u32;
        }
        out
    }

    /// The floats `t[at[l]]` and `t[at[l] + 1]` for the sixteen lanes `l`: the first ones, then the second.
    ///
    /// # Safety
    /// AVX-512F; for every lane, `t + at[l]` and the float after it must be readable.
    #[inline(always)]
    unsafe fn pairs(self, t: *const f32, at: &[u32; 16]) -> (F16, F16) {
        // SAFETY: the caller's contract; `movsd` and `movhpd` need no alignment.
        unsafe {
            let pair = |l: usize| t.add(at[l] as usize).cast::<f64>();
            // q[j] holds the pairs of lanes 2j and 2j + 1.
            let q = [
                _mm_loadh_pd(_mm_load_sd(pair(0)), pair(1)),
                _mm_loadh_pd(_mm_load_sd(pair(2)), pair(3)),
                _mm_loadh_pd(_mm_load_sd(pair(4)), pair(5)),
                _mm_loadh_pd(_mm_load_sd(pair(6)), pair(7)),
                _mm_loadh_pd(_mm_load_sd(pair(8)), pair(9)),
                _mm_loadh_pd(_mm_load_sd(pair(10)), pair(11)),
                _mm_loadh_pd(_mm_load_sd(pair(12)), pair(13)),
                _mm_loadh_pd(_mm_load_sd(pair(14)), pair(15)),
            ];
            // u's 128-bit parts hold lanes 0–1, 4–5, 8–9, 12–13; v's the lanes after each.
            let u = join4(q[0], q[2], q[4], q[6]);
            let v = join4(q[1], q[3], q[5], q[7]);
            (
                F16(_mm512_shuffle_ps::<0x88>(u, v)),
                F16(_mm512_shuffle_ps::<0xDD>(u, v)),
            )
        }
    }

    /// The token, when this CPU has AVX-512F, BW, DQ and VL (and so AVX2).
    pub fn detect() -> Option<Self> {
        (is_x86_feature_detected!("avx512f")
            && is_x86_feature_detected!("avx512bw")
            && is_x86_feature_detected!("avx512dq")
            && is_x86_feature_detected!("avx512vl")
            && Avx2::detect().is_some())
        .then_some(Self(()))
    }
}

// The entries are never inlined, so that a job started from inside another ([`Simd::outline`]) is compiled
// as a function of its own.
#[inline(never)]
#[target_feature(enable = "avx2,bmi1,bmi2,popcnt")]
fn with_avx2<W: WithSimd>(s: Avx2, w: W) -> W::Output {
    w.with(s)
}

#[inline(never)]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,bmi1,bmi2,popcnt")]
fn with_avx512<W: WithSimd>(s: Avx512, w: W) -> W::Output {
    w.with(s)
}

/// Runs `w` compiled for AVX2.
#[inline]
pub(crate) fn run_avx2<W: WithSimd>(s: Avx2, w: W) -> W::Output {
    // SAFETY: the token exists only when the CPU has AVX2, BMI1, BMI2 and POPCNT.
    unsafe { with_avx2(s, w) }
}

/// Runs `w` compiled for AVX-512.
#[inline]
pub(crate) fn run_avx512<W: WithSimd>(s: Avx512, w: W) -> W::Output {
    // SAFETY: the token exists only when the CPU has the AVX-512 subsets named in `with_avx512` and AVX2.
    unsafe { with_avx512(s, w) }
}

/// Implements the `std::ops` operators of a vector type by one intrinsic each.
macro_rules! ops {
    ($ty:ident, $($tr:ident $m:ident $intr:ident),*) => {$(
        impl $tr for $ty {
            type Output = $ty;
            #[inline(always)]
            fn $m(self, b: $ty) -> $ty {
                // SAFETY: a value of this type exists only on a CPU with its instruction set (module docs).
                $ty(unsafe { $intr(self.0, b.0) })
            }
        }
    )*};
}

/// `$set(g(0), g(1), …, g(15))`: a vector of sixteen lanes from a lane function (a macro, not a loop over a
/// closure: the lanes become one `setr`).
macro_rules! setr16 {
    ($set:ident, $g:ident) => {
        $set(
            $g(0),
            $g(1),
            $g(2),
            $g(3),
            $g(4),
            $g(5),
            $g(6),
            $g(7),
            $g(8),
            $g(9),
            $g(10),
            $g(11),
            $g(12),
            $g(13),
            $g(14),
            $g(15),
        )
    };
}

// ---- AVX-512 ----------------------------------------------------------------------------------------------

/// Sixteen `f32` lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct F16(__m512);
/// Sixteen `i32` lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct I16(__m512i);
/// A mask of sixteen lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct M16(__mmask16);

ops!(F16, Add add _mm512_add_ps, Sub sub _mm512_sub_ps, Mul mul _mm512_mul_ps, Div div _mm512_div_ps);
ops!(I16, Add add _mm512_add_epi32, Sub sub _mm512_sub_epi32, BitAnd bitand _mm512_and_si512,
    BitOr bitor _mm512_or_si512, BitXor bitxor _mm512_xor_si512);

impl BitAnd for M16 {
    type Output = M16;
    #[inline(always)]
    fn bitand(self, b: M16) -> M16 {
        M16(self.0 & b.0)
    }
}
impl BitOr for M16 {
    type Output = M16;
    #[inline(always)]
    fn bitor(self, b: M16) -> M16 {
        M16(self.0 | b.0)
    }
}
impl Not for M16 {
    type Output = M16;
    #[inline(always)]
    fn not(self) -> M16 {
        M16(!self.0)
    }
}

impl Simd for Avx512 {
    const LANES: usize = 16;
    #[inline(always)]
    fn outline<W: WithSimd>(self, w: W) -> W::Output {
        run_avx512(self, w)
    }
    type F = F16;
    type I = I16;
    type M = M16;

    #[inline(always)]
    fn f_splat(self, x: f32) -> F16 {
        // SAFETY: AVX-512F (the token), no memory access.
        F16(unsafe { _mm512_set1_ps(x) })
    }
    #[inline(always)]
    fn f_load(self, v: &[f32]) -> F16 {
        assert!(v.len() >= 16);
        // SAFETY: AVX-512F; `v` holds at least 16 floats, and `loadu` needs no alignment.
        F16(unsafe { _mm512_loadu_ps(v.as_ptr()) })
    }
    #[inline(always)]
    fn f_lanes(self, a: F16) -> [f32; MAX_LANES] {
        let mut out = [0f32; MAX_LANES];
        // SAFETY: AVX-512F; `out` is 16 writable floats.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), a.0) };
        out
    }
    #[inline(always)]
    fn f_min(self, a: F16, b: F16) -> F16 {
        // `vminps` returns its second operand unless the first is smaller: `a < b ? a : b`.
        // SAFETY: AVX-512F, no memory access.
        F16(unsafe { _mm512_min_ps(a.0, b.0) })
    }
    #[inline(always)]
    fn f_max(self, a: F16, b: F16) -> F16 {
        // SAFETY: AVX-512F, no memory access.
        F16(unsafe { _mm512_max_ps(a.0, b.0) })
    }
    #[inline(always)]
    fn f_sqrt(self, a: F16) -> F16 {
        // SAFETY: AVX-512F, no memory access.
        F16(unsafe { _mm512_sqrt_ps(a.0) })
    }
    #[inline(always)]
    fn f_abs(self, a: F16) -> F16 {
        // SAFETY: AVX-512F, no memory access.
        F16(unsafe { _mm512_abs_ps(a.0) })
    }
    #[inline(always)]
    fn f_lt(self, a: F16, b: F16) -> M16 {
        // SAFETY: AVX-512F, no memory access.
        M16(unsafe { _mm512_cmp_ps_mask::<_CMP_LT_OQ>(a.0, b.0) })
    }
    #[inline(always)]
    fn f_gt(self, a: F16, b: F16) -> M16 {
        // SAFETY: AVX-512F, no memory access.
        M16(unsafe { _mm512_cmp_ps_mask::<_CMP_GT_OQ>(a.0, b.0) })
    }
    #[inline(always)]
    fn f_select(self, m: M16, a: F16, b: F16) -> F16 {
        // SAFETY: AVX-512F, no memory access; the blend takes its second operand where the mask is set.
        F16(unsafe { _mm512_mask_blend_ps(m.0, b.0, a.0) })
    }
    #[inline(always)]
    fn f_to_i(self, a: F16) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_cvttps_epi32(a.0) })
    }

    #[inline(always)]
    fn i_splat(self, x: i32) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_set1_epi32(x) })
    }
    #[inline(always)]
    fn i_load(self, v: &[i32]) -> I16 {
        assert!(v.len() >= 16);
        // SAFETY: AVX-512F; `v` holds at least 16 integers, and `loadu` needs no alignment.
        I16(unsafe { _mm512_loadu_si512(v.as_ptr().cast()) })
    }
    #[inline(always)]
    fn i_lanes(self, a: I16) -> [i32; MAX_LANES] {
        let mut out = [0i32; MAX_LANES];
        // SAFETY: AVX-512F; `out` is 16 writable integers.
        unsafe { _mm512_storeu_si512(out.as_mut_ptr().cast(), a.0) };
        out
    }
    #[inline(always)]
    fn i_to_f(self, a: I16) -> F16 {
        // SAFETY: AVX-512F, no memory access.
        F16(unsafe { _mm512_cvtepi32_ps(a.0) })
    }
    #[inline(always)]
    fn i_shl<const S: u32>(self, a: I16) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_sllv_epi32(a.0, _mm512_set1_epi32(S as i32)) })
    }
    #[inline(always)]
    fn i_shr<const S: u32>(self, a: I16) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_srlv_epi32(a.0, _mm512_set1_epi32(S as i32)) })
    }
    #[inline(always)]
    fn i_shrv(self, a: I16, b: I16) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_srlv_epi32(a.0, b.0) })
    }
    #[inline(always)]
    fn i_eq(self, a: I16, b: I16) -> M16 {
        // SAFETY: AVX-512F, no memory access.
        M16(unsafe { _mm512_cmpeq_epi32_mask(a.0, b.0) })
    }
    #[inline(always)]
    fn i_lt_u(self, a: I16, b: I16) -> M16 {
        // SAFETY: AVX-512F, no memory access.
        M16(unsafe { _mm512_cmplt_epu32_mask(a.0, b.0) })
    }
    #[inline(always)]
    fn i_lt(self, a: I16, b: I16) -> M16 {
        // SAFETY: AVX-512F, no memory access.
        M16(unsafe { _mm512_cmplt_epi32_mask(a.0, b.0) })
    }
    #[inline(always)]
    fn i_select(self, m: M16, a: I16, b: I16) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_mask_blend_epi32(m.0, b.0, a.0) })
    }

    #[inline(always)]
    fn i_add_if(self, m: M16, a: I16, b: I16) -> I16 {
        // SAFETY: AVX-512F, no memory access; masked-off lanes keep `a`.
        I16(unsafe { _mm512_mask_add_epi32(a.0, m.0, a.0, b.0) })
    }
    #[inline(always)]
    fn m_bits(self, m: M16) -> u32 {
        m.0 as u32
    }
    #[inline(always)]
    fn m_first(self, n: usize) -> M16 {
        debug_assert!(n <= 16);
        M16(((1u32 << n) - 1) as u16)
    }
    #[inline(always)]
    fn m_from_bits(self, bits: u32) -> M16 {
        M16(bits as u16)
    }

    #[inline(always)]
    fn f_store(self, a: F16, out: &mut [f32]) {
        assert!(out.len() >= 16);
        // SAFETY: AVX-512F; `out` has room for 16 floats, and `storeu` needs no alignment.
        unsafe { _mm512_storeu_ps(out.as_mut_ptr(), a.0) }
    }
    #[inline(always)]
    fn i_store(self, a: I16, out: &mut [i32]) {
        assert!(out.len() >= 16);
        // SAFETY: AVX-512F; `out` has room for 16 integers, and `storeu` needs no alignment.
        unsafe { _mm512_storeu_si512(out.as_mut_ptr().cast(), a.0) }
    }
    #[inline(always)]
    fn i_compress(self, m: M16, a: I16) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_maskz_compress_epi32(m.0, a.0) })
    }
    #[inline(always)]
    fn compress_plan(self, m: M16) -> I16 {
        // The lane numbers compressed: one compress for any number of vectors, each then a permute (on Zen 5
        // four compresses cost about twice this plan and four permutes, 2026-12-24).
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe {
            let iota = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
            _mm512_maskz_compress_epi32(m.0, iota)
        })
    }
    #[inline(always)]
    fn f_compress_by(self, plan: I16, a: F16) -> F16 {
        // SAFETY: AVX-512F, no memory access; the permute uses the low four bits of each index.
        F16(unsafe { _mm512_permutexvar_ps(plan.0, a.0) })
    }
    #[inline(always)]
    fn i_compress_by(self, plan: I16, a: I16) -> I16 {
        // SAFETY: AVX-512F, no memory access.
        I16(unsafe { _mm512_permutexvar_epi32(plan.0, a.0) })
    }
    #[inline(always)]
    fn load_u16(self, t: &[u16], at: usize) -> I16 {
        assert!(at.checked_add(16).is_some_and(|e| e <= t.len()));
        // SAFETY: AVX-512F; `t[at..at + 16]` is in bounds (checked above), `loadu` needs no alignment.
        I16(unsafe { _mm512_cvtepu16_epi32(_mm256_loadu_si256(t.as_ptr().add(at).cast())) })
    }
    #[inline(always)]
    fn load_u16_rows(self, t: &[u16], rows: &[usize; 9]) -> Option<[I16; 27]> {
        if !super::rows_fit(t.len(), rows, Self::LANES + 2) {
            return None;
        }
        // SAFETY: AVX-512F, no memory access.
        let mut out = [I16(unsafe { _mm512_setzero_si512() }); 27];
        for (r, &at) in rows.iter().enumerate() {
            for dx in 0..3 {
                // SAFETY: AVX-512F; `t[at + dx..][..16]` lies in `t[at..at + 18]`, in bounds (checked above);
                // `loadu` needs no alignment.
                out[3 * r + dx] = I16(unsafe {
                    _mm512_cvtepu16_epi32(_mm256_loadu_si256(t.as_ptr().add(at + dx).cast()))
                });
            }
        }
        Some(out)
    }
    #[inline(always)]
    fn table8(self, t: &[i32; 8], i: I16) -> I16 {
        // The eight entries in both halves of the register, so that the permute's four index bits give
        // `t[i & 7]`.
        // SAFETY: AVX-512F; `t` is 8 readable integers (one unaligned 32-byte load).
        I16(unsafe {
            let t8 = _mm256_loadu_si256(t.as_ptr().cast());
            _mm512_permutexvar_epi32(i.0, _mm512_broadcast_i64x4(t8))
        })
    }
    #[inline(always)]
    fn table16(self, t: &[i32; 16], i: I16) -> I16 {
        // SAFETY: AVX-512F; `t` is 16 readable integers; the permute uses the low four bits of each index.
        I16(unsafe { _mm512_permutexvar_epi32(i.0, _mm512_loadu_si512(t.as_ptr().cast())) })
    }
    #[inline(always)]
    fn table32(self, t: &[u32; 32], i: I16) -> I16 {
        // SAFETY: AVX-512F; `t` is 32 readable integers (two unaligned 64-byte loads); the two-source permute
        // uses the low five bits of each index.
        I16(unsafe {
            let lo = _mm512_loadu_si512(t.as_ptr().cast());
            let hi = _mm512_loadu_si512(t.as_ptr().add(16).cast());
            _mm512_permutex2var_epi32(lo, i.0, hi)
        })
    }
    #[inline(always)]
    fn gather_f32x2(self, t: &[f32], i: I16) -> (F16, F16) {
        assert!(t.len() >= 2 && t.len() <= i32::MAX as usize);
        // SAFETY: AVX-512F. Indices are clamped (as unsigned) to `len − 2`, so each 8-byte load at `t + i`
        // covers `t[i]` and `t[i + 1]`, both in bounds.
        unsafe {
            let at = self.lanes_u32(_mm512_min_epu32(i.0, _mm512_set1_epi32(t.len() as i32 - 2)));
            self.pairs(t.as_ptr(), &at)
        }
    }
    #[inline(always)]
    fn gather_f32x6(self, t: &[f32], i: I16) -> [F16; 6] {
        assert!(t.len() >= 8 && t.len() <= i32::MAX as usize);
        // Sixteen plain loads of eight floats, one per lane, transposed.
        // SAFETY: AVX-512F/DQ. Indices are clamped (as unsigned) to `len − 8`, so each load of eight floats at
        // `t + i` lies inside `t`; `loadu` needs no alignment.
        unsafe {
            let at = self.lanes_u32(_mm512_min_epu32(i.0, _mm512_set1_epi32(t.len() as i32 - 8)));
            let p = t.as_ptr();
            // Row r holds lane r's eight floats in its low half and lane r + 8's in its high half (a macro,
            // not a closure: a closure would be compiled without AVX-512).
            macro_rules! row {
                ($r:literal) => {
                    _mm512_insertf32x8::<1>(
                        _mm512_castps256_ps512(_mm256_loadu_ps(p.add(at[$r] as usize))),
                        _mm256_loadu_ps(p.add(at[$r + 8] as usize)),
                    )
                };
            }
            let r = [
                row!(0),
                row!(1),
                row!(2),
                row!(3),
                row!(4),
                row!(5),
                row!(6),
                row!(7),
            ];
            // The AVX2 backend's 8×8 transpose in each half: pairs of rows interleaved, then pairs of pairs
            // (both within 128-bit parts); then the parts put in lane order.
            let t0 = _mm512_unpacklo_ps(r[0], r[1]);
            let t1 = _mm512_unpackhi_ps(r[0], r[1]);
            let t2 = _mm512_unpacklo_ps(r[2], r[3]);
            let t3 = _mm512_unpackhi_ps(r[2], r[3]);
            let t4 = _mm512_unpacklo_ps(r[4], r[5]);
            let t5 = _mm512_unpackhi_ps(r[4], r[5]);
            let t6 = _mm512_unpacklo_ps(r[6], r[7]);
            let t7 = _mm512_unpackhi_ps(r[6], r[7]);
            let s0 = _mm512_shuffle_ps::<0x44>(t0, t2);
            let s1 = _mm512_shuffle_ps::<0xEE>(t0, t2);
            let s2 = _mm512_shuffle_ps::<0x44>(t1, t3);
            let s3 = _mm512_shuffle_ps::<0xEE>(t1, t3);
            let s4 = _mm512_shuffle_ps::<0x44>(t4, t6);
            let s5 = _mm512_shuffle_ps::<0xEE>(t4, t6);
            let s6 = _mm512_shuffle_ps::<0x44>(t5, t7);
            let s7 = _mm512_shuffle_ps::<0xEE>(t5, t7);
            // s_k's parts: lanes 0–3 (or 4–7) at float k and k + 4, then lanes 8–11 (or 12–15) at both.
            let lo = _mm512_setr_epi32(0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27);
            let hi = _mm512_setr_epi32(4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31);
            [
                F16(_mm512_permutex2var_ps(s0, lo, s4)),
                F16(_mm512_permutex2var_ps(s1, lo, s5)),
                F16(_mm512_permutex2var_ps(s2, lo, s6)),
                F16(_mm512_permutex2var_ps(s3, lo, s7)),
                F16(_mm512_permutex2var_ps(s0, hi, s4)),
                F16(_mm512_permutex2var_ps(s1, hi, s5)),
            ]
        }
    }
    #[inline(always)]
    fn gather_f32(self, t: &[f32], i: I16, m: M16) -> F16 {
        assert!(!t.is_empty() && t.len() <= i32::MAX as usize);
        // SAFETY: AVX-512F. Indices are clamped (as unsigned) to `len − 1` < 2^31, so every lane's read is
        // inside `t` (masked-off lanes read too, and are cleared).
        F16(unsafe {
            let at = self.lanes_u32(_mm512_min_epu32(i.0, _mm512_set1_epi32(t.len() as i32 - 1)));
            let g = |l: usize| *t.get_unchecked(at[l] as usize);
            let v = setr16!(_mm512_setr_ps, g);
            _mm512_maskz_mov_ps(m.0, v)
        })
    }
    #[inline(always)]
    fn gather_u32(self, t: &[u32], i: I16, m: M16) -> I16 {
        assert!(!t.is_empty() && t.len() <= i32::MAX as usize);
        // SAFETY: as `gather_f32`.
        I16(unsafe {
            let at = self.lanes_u32(_mm512_min_epu32(i.0, _mm512_set1_epi32(t.len() as i32 - 1)));
            let g = |l: usize| *t.get_unchecked(at[l] as usize) as i32;
            let v = setr16!(_mm512_setr_epi32, g);
            _mm512_maskz_mov_epi32(m.0, v)
        })
    }
    #[inline(always)]
    fn gather_u16x2(self, t: &[u16], o: usize, i: I16, m: M16) -> I16 {
        let (lo, hi) = span_bounds(t.len(), o, 2);
        // SAFETY: AVX-512F. `o ≤ len − 2` (checked by `span_bounds`), so `t.as_ptr() + o` is in bounds;
        // indices are clamped to [lo, hi], so every lane reads the four bytes at `o + i` and `o + i + 1`,
        // both in `0..len` (unaligned; masked-off lanes are cleared after).
        I16(unsafe {
            let i = _mm512_max_epi32(i.0, _mm512_set1_epi32(lo));
            let i = _mm512_min_epi32(i, _mm512_set1_epi32(hi));
            let at = self.lanes_u32(i);
            let base = t.as_ptr().add(o);
            let g = |l: usize| {
                base.offset(at[l] as i32 as isize)
                    .cast::<i32>()
                    .read_unaligned()
            };
            let v = setr16!(_mm512_setr_epi32, g);
            _mm512_maskz_mov_epi32(m.0, v)
        })
    }
    #[inline(always)]
    fn gather_u16x4(self, t: &[u16], o: usize, i: I16, m: M16) -> (I16, I16) {
        let (lo, hi) = span_bounds(t.len(), o, 4);
        // SAFETY: AVX-512F. `o ≤ len − 4` (checked by `span_bounds`), so `t.as_ptr() + o` is in bounds;
        // indices are clamped to [lo, hi], so every active lane reads the eight bytes at `o + i ..= o + i + 3`,
        // all in `0..len` (byte offsets `2·i` stay within ±4 GiB of the base); masked-off lanes read nothing.
        unsafe {
            let i = _mm512_max_epi32(i.0, _mm512_set1_epi32(lo));
            let i = _mm512_min_epi32(i, _mm512_set1_epi32(hi));
            let base = t.as_ptr().add(o).cast::<i64>();
            let zero = _mm512_setzero_si512();
            let a =
                _mm512_mask_i32gather_epi64::<2>(zero, m.0 as u8, _mm512_castsi512_si256(i), base);
            let b = _mm512_mask_i32gather_epi64::<2>(
                zero,
                (m.0 >> 8) as u8,
                _mm512_extracti64x4_epi64::<1>(i),
                base,
            );
            // Lanes 0–7 are quadruples in `a`, lanes 8–15 in `b`: the first pairs are the even words.
            let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
            let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
            (
                I16(_mm512_permutex2var_epi32(a, even, b)),
                I16(_mm512_permutex2var_epi32(a, odd, b)),
            )
        }
    }
    #[inline(always)]
    fn prefetch_u16(self, t: &[u16], o: usize, i: I16) {
        let l = self.i_lanes(i);
        for &x in &l[..16] {
            super::prefetch_one(t, o, x);
        }
    }
}

/// One 512-bit vector of four 128-bit parts, `a` lowest.
#[inline(always)]
fn join4(a: __m128d, b: __m128d, c: __m128d, d: __m128d) -> __m512 {
    // SAFETY: callers run only with the AVX-512 token (AVX-512F/DQ); no memory access.
    unsafe {
        let lo = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(a), b);
        let hi = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(c), d);
        _mm512_castpd_ps(_mm512_insertf64x4::<1>(_mm512_castpd256_pd512(lo), hi))
    }
}

/// The range `[lo, hi]` of indices `i` relative to `o` for which the `n` elements `o + i .. o + i + n` lie in a
/// slice of `len`, as `i32` (clamped to what `i32` holds).
///
/// # Panics
/// When `len < n` or `o > len − n`.
#[inline(always)]
fn span_bounds(len: usize, o: usize, n: usize) -> (i32, i32) {
    assert!(len >= n && o <= len - n);
    let lo = (-(o as i64)).max(i32::MIN as i64) as i32;
    let hi = ((len - n - o) as i64).min(i32::MAX as i64) as i32;
    (lo, hi)
}

/// Per eight-lane mask, the byte indices of its set lanes in order (then zeros): 2 KiB, a load per compress
/// (`pdep`/`pext` would do it in registers, but take hundreds of cycles on AMD CPUs before Zen 3).
static COMPRESS: [u64; 256] = {
    let mut t = [0u64; 256];
    let mut bits = 0;
    while bits < 256 {
        let (mut lane, mut n) = (0, 0);
        while lane < 8 {
            if bits >> lane & 1 == 1 {
                t[bits] |= (lane as u64) << (8 * n);
                n += 1;
            }
            lane += 1;
        }
        bits += 1;
    }
    t
};

/// The permutation that moves the lanes set in `bits` (eight lanes) to the front, in order.
#[inline(always)]
fn compress_indices(_: Avx2, bits: u32) -> __m256i {
    let packed = COMPRESS[(bits & 0xff) as usize];
    // SAFETY: AVX2 (callers hold the AVX2 token), no memory access.
    unsafe { _mm256_cvtepu8_epi32(_mm_cvtsi64_si128(packed as i64)) }
}

// ---- AVX2 -------------------------------------------------------------------------------------------------

/// Eight `f32` lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct F8(__m256);
/// Eight `i32` lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct I8(__m256i);
/// A mask of eight lanes: all bits of a lane set or clear.
#[derive(Clone, Copy, Debug)]
pub(crate) struct M8(__m256i);

ops!(F8, Add add _mm256_add_ps, Sub sub _mm256_sub_ps, Mul mul _mm256_mul_ps, Div div _mm256_div_ps);
ops!(I8, Add add _mm256_add_epi32, Sub sub _mm256_sub_epi32, BitAnd bitand _mm256_and_si256,
    BitOr bitor _mm256_or_si256, BitXor bitxor _mm256_xor_si256);
ops!(M8, BitAnd bitand _mm256_and_si256, BitOr bitor _mm256_or_si256);

impl Not for M8 {
    type Output = M8;
    #[inline(always)]
    fn not(self) -> M8 {
        // SAFETY: a mask exists only on a CPU with AVX2 (module docs); no memory access.
        M8(unsafe { _mm256_xor_si256(self.0, _mm256_set1_epi32(-1)) })
    }
}

impl Simd for Avx2 {
    const LANES: usize = 8;
    #[inline(always)]
    fn outline<W: WithSimd>(self, w: W) -> W::Output {
        run_avx2(self, w)
    }
    type F = F8;
    type I = I8;
    type M = M8;

    #[inline(always)]
    fn f_splat(self, x: f32) -> F8 {
        // SAFETY: AVX (the token), no memory access.
        F8(unsafe { _mm256_set1_ps(x) })
    }
    #[inline(always)]
    fn f_load(self, v: &[f32]) -> F8 {
        assert!(v.len() >= 8);
        // SAFETY: AVX; `v` holds at least 8 floats, and `loadu` needs no alignment.
        F8(unsafe { _mm256_loadu_ps(v.as_ptr()) })
    }
    #[inline(always)]
    fn f_lanes(self, a: F8) -> [f32; MAX_LANES] {
        let mut out = [0f32; MAX_LANES];
        // SAFETY: AVX; `out` has room for 8 floats.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), a.0) };
        out
    }
    #[inline(always)]
    fn f_min(self, a: F8, b: F8) -> F8 {
        // SAFETY: AVX, no memory access (`a < b ? a : b`, as `vminps`).
        F8(unsafe { _mm256_min_ps(a.0, b.0) })
    }
    #[inline(always)]
    fn f_max(self, a: F8, b: F8) -> F8 {
        // SAFETY: AVX, no memory access.
        F8(unsafe { _mm256_max_ps(a.0, b.0) })
    }
    #[inline(always)]
    fn f_sqrt(self, a: F8) -> F8 {
        // SAFETY: AVX, no memory access.
        F8(unsafe { _mm256_sqrt_ps(a.0) })
    }
    #[inline(always)]
    fn f_abs(self, a: F8) -> F8 {
        // Clearing the sign bit.
        // SAFETY: AVX, no memory access.
        F8(unsafe { _mm256_and_ps(a.0, _mm256_castsi256_ps(_mm256_set1_epi32(i32::MAX))) })
    }
    #[inline(always)]
    fn f_lt(self, a: F8, b: F8) -> M8 {
        // SAFETY: AVX, no memory access.
        M8(unsafe { _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(a.0, b.0)) })
    }
    #[inline(always)]
    fn f_gt(self, a: F8, b: F8) -> M8 {
        // SAFETY: AVX, no memory access.
        M8(unsafe { _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(a.0, b.0)) })
    }
    #[inline(always)]
    fn f_select(self, m: M8, a: F8, b: F8) -> F8 {
        // SAFETY: AVX, no memory access; `blendv` takes its second operand where the mask's sign bit is set.
        F8(unsafe { _mm256_blendv_ps(b.0, a.0, _mm256_castsi256_ps(m.0)) })
    }
    #[inline(always)]
    fn f_to_i(self, a: F8) -> I8 {
        // SAFETY: AVX, no memory access.
        I8(unsafe { _mm256_cvttps_epi32(a.0) })
    }

    #[inline(always)]
    fn i_splat(self, x: i32) -> I8 {
        // SAFETY: AVX, no memory access.
        I8(unsafe { _mm256_set1_epi32(x) })
    }
    #[inline(always)]
    fn i_load(self, v: &[i32]) -> I8 {
        assert!(v.len() >= 8);
        // SAFETY: AVX; `v` holds at least 8 integers, and `loadu` needs no alignment.
        I8(unsafe { _mm256_loadu_si256(v.as_ptr().cast()) })
    }
    #[inline(always)]
    fn i_lanes(self, a: I8) -> [i32; MAX_LANES] {
        let mut out = [0i32; MAX_LANES];
        // SAFETY: AVX; `out` has room for 8 integers.
        unsafe { _mm256_storeu_si256(out.as_mut_ptr().cast(), a.0) };
        out
    }
    #[inline(always)]
    fn i_to_f(self, a: I8) -> F8 {
        // SAFETY: AVX, no memory access.
        F8(unsafe { _mm256_cvtepi32_ps(a.0) })
    }
    #[inline(always)]
    fn i_shl<const S: u32>(self, a: I8) -> I8 {
        // SAFETY: AVX2, no memory access.
        I8(unsafe { _mm256_sllv_epi32(a.0, _mm256_set1_epi32(S as i32)) })
    }
    #[inline(always)]
    fn i_shr<const S: u32>(self, a: I8) -> I8 {
        // SAFETY: AVX2, no memory access.
        I8(unsafe { _mm256_srlv_epi32(a.0, _mm256_set1_epi32(S as i32)) })
    }
    #[inline(always)]
    fn i_shrv(self, a: I8, b: I8) -> I8 {
        // SAFETY: AVX2, no memory access.
        I8(unsafe { _mm256_srlv_epi32(a.0, b.0) })
    }
    #[inline(always)]
    fn i_eq(self, a: I8, b: I8) -> M8 {
        // SAFETY: AVX2, no memory access.
        M8(unsafe { _mm256_cmpeq_epi32(a.0, b.0) })
    }
    #[inline(always)]
    fn i_lt_u(self, a: I8, b: I8) -> M8 {
        // Unsigned order is signed order with the sign bits flipped.
        // SAFETY: AVX2, no memory access.
        M8(unsafe {
            let flip = _mm256_set1_epi32(i32::MIN);
            _mm256_cmpgt_epi32(_mm256_xor_si256(b.0, flip), _mm256_xor_si256(a.0, flip))
        })
    }
    #[inline(always)]
    fn i_lt(self, a: I8, b: I8) -> M8 {
        // SAFETY: AVX2, no memory access.
        M8(unsafe { _mm256_cmpgt_epi32(b.0, a.0) })
    }
    #[inline(always)]
    fn i_select(self, m: M8, a: I8, b: I8) -> I8 {
        // SAFETY: AVX2, no memory access; lanes of a mask are all ones or all zeros.
        I8(unsafe { _mm256_blendv_epi8(b.0, a.0, m.0) })
    }

    #[inline(always)]
    fn i_add_if(self, m: M8, a: I8, b: I8) -> I8 {
        // SAFETY: AVX2, no memory access; a mask lane is all ones or all zeros.
        I8(unsafe { _mm256_add_epi32(a.0, _mm256_and_si256(b.0, m.0)) })
    }
    #[inline(always)]
    fn m_bits(self, m: M8) -> u32 {
        // SAFETY: AVX, no memory access.
        unsafe { _mm256_movemask_ps(_mm256_castsi256_ps(m.0)) as u32 }
    }
    #[inline(always)]
    fn m_first(self, n: usize) -> M8 {
        debug_assert!(n <= 8);
        // SAFETY: AVX2, no memory access.
        M8(unsafe {
            _mm256_cmpgt_epi32(
                _mm256_set1_epi32(n as i32),
                _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
            )
        })
    }

    #[inline(always)]
    fn f_store(self, a: F8, out: &mut [f32]) {
        assert!(out.len() >= 8);
        // SAFETY: AVX; `out` has room for 8 floats, and `storeu` needs no alignment.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), a.0) }
    }
    #[inline(always)]
    fn i_store(self, a: I8, out: &mut [i32]) {
        assert!(out.len() >= 8);
        // SAFETY: AVX; `out` has room for 8 integers, and `storeu` needs no alignment.
        unsafe { _mm256_storeu_si256(out.as_mut_ptr().cast(), a.0) }
    }
    #[inline(always)]
    fn i_compress(self, m: M8, a: I8) -> I8 {
        self.i_compress_by(self.compress_plan(m), a)
    }
    #[inline(always)]
    fn compress_plan(self, m: M8) -> I8 {
        I8(compress_indices(self, self.m_bits(m)))
    }
    #[inline(always)]
    fn f_compress_by(self, plan: I8, a: F8) -> F8 {
        // SAFETY: AVX2, no memory access.
        F8(unsafe { _mm256_permutevar8x32_ps(a.0, plan.0) })
    }
    #[inline(always)]
    fn i_compress_by(self, plan: I8, a: I8) -> I8 {
        // SAFETY: AVX2, no memory access.
        I8(unsafe { _mm256_permutevar8x32_epi32(a.0, plan.0) })
    }
    #[inline(always)]
    fn load_u16(self, t: &[u16], at: usize) -> I8 {
        assert!(at.checked_add(8).is_some_and(|e| e <= t.len()));
        // SAFETY: AVX2; `t[at..at + 8]` is in bounds (checked above), `loadu` needs no alignment.
        I8(unsafe { _mm256_cvtepu16_epi32(_mm_loadu_si128(t.as_ptr().add(at).cast())) })
    }
    #[inline(always)]
    fn load_u16_rows(self, t: &[u16], rows: &[usize; 9]) -> Option<[I8; 27]> {
        if !super::rows_fit(t.len(), rows, Self::LANES + 2) {
            return None;
        }
        // SAFETY: AVX, no memory access.
        let mut out = [I8(unsafe { _mm256_setzero_si256() }); 27];
        for (r, &at) in rows.iter().enumerate() {
            for dx in 0..3 {
                // SAFETY: AVX2; `t[at + dx..][..8]` lies in `t[at..at + 10]`, in bounds (checked above);
                // `loadu` needs no alignment.
                out[3 * r + dx] = I8(unsafe {
                    _mm256_cvtepu16_epi32(_mm_loadu_si128(t.as_ptr().add(at + dx).cast()))
                });
            }
        }
        Some(out)
    }
    #[inline(always)]
    fn table8(self, t: &[i32; 8], i: I8) -> I8 {
        // SAFETY: AVX2; `t` is 8 readable integers; the permute uses the low three bits of each index.
        I8(unsafe { _mm256_permutevar8x32_epi32(_mm256_loadu_si256(t.as_ptr().cast()), i.0) })
    }
    #[inline(always)]
    fn table16(self, t: &[i32; 16], i: I8) -> I8 {
        // Two eight-entry permutes (each uses the index's low three bits), chosen by bit 3.
        // SAFETY: AVX2; `t` is 16 readable integers.
        I8(unsafe {
            let lo = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(t.as_ptr().cast()), i.0);
            let hi = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(t.as_ptr().add(8).cast()), i.0);
            let eight = _mm256_set1_epi32(8);
            let upper = _mm256_cmpeq_epi32(_mm256_and_si256(i.0, eight), eight);
            _mm256_blendv_epi8(lo, hi, upper)
        })
    }
    #[inline(always)]
    fn table32(self, t: &[u32; 32], i: I8) -> I8 {
        // Four eight-entry permutes (each uses the index's low three bits), chosen by bits 3 and 4.
        // SAFETY: AVX2; `t` is 32 readable integers (four unaligned 32-byte loads).
        I8(unsafe {
            let p = t.as_ptr();
            let q0 = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(p.cast()), i.0);
            let q1 = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(p.add(8).cast()), i.0);
            let q2 = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(p.add(16).cast()), i.0);
            let q3 = _mm256_permutevar8x32_epi32(_mm256_loadu_si256(p.add(24).cast()), i.0);
            let eight = _mm256_set1_epi32(8);
            let sixteen = _mm256_set1_epi32(16);
            let b3 = _mm256_cmpeq_epi32(_mm256_and_si256(i.0, eight), eight);
            let b4 = _mm256_cmpeq_epi32(_mm256_and_si256(i.0, sixteen), sixteen);
            let low = _mm256_blendv_epi8(q0, q1, b3);
            let high = _mm256_blendv_epi8(q2, q3, b3);
            _mm256_blendv_epi8(low, high, b4)
        })
    }
    #[inline(always)]
    fn gather_f32x2(self, t: &[f32], i: I8) -> (F8, F8) {
        assert!(t.len() >= 2 && t.len() <= i32::MAX as usize);
        // SAFETY: AVX2. Indices are clamped (as unsigned) to `len − 2`, so each 8-byte load at `t + i` covers
        // `t[i]` and `t[i + 1]`, both in bounds; `movsd` and `movhpd` need no alignment.
        unsafe {
            let at = self.lanes_u32(_mm256_min_epu32(i.0, _mm256_set1_epi32(t.len() as i32 - 2)));
            let p = t.as_ptr();
            let pair = |l: usize| p.add(at[l] as usize).cast::<f64>();
            // q[j] holds the pairs of lanes 2j and 2j + 1: a, b, a', b'.
            let q = [
                _mm_loadh_pd(_mm_load_sd(pair(0)), pair(1)),
                _mm_loadh_pd(_mm_load_sd(pair(2)), pair(3)),
                _mm_loadh_pd(_mm_load_sd(pair(4)), pair(5)),
                _mm_loadh_pd(_mm_load_sd(pair(6)), pair(7)),
            ];
            // Lanes 0–3 in the low halves, 4–7 in the high ones; then the first and second floats of the pairs.
            let u = _mm256_castpd_ps(_mm256_insertf128_pd::<1>(
                _mm256_castpd128_pd256(q[0]),
                q[2],
            ));
            let v = _mm256_castpd_ps(_mm256_insertf128_pd::<1>(
                _mm256_castpd128_pd256(q[1]),
                q[3],
            ));
            (
                F8(_mm256_shuffle_ps::<0x88>(u, v)),
                F8(_mm256_shuffle_ps::<0xDD>(u, v)),
            )
        }
    }
    #[inline(always)]
    fn gather_f32x6(self, t: &[f32], i: I8) -> [F8; 6] {
        assert!(t.len() >= 8 && t.len() <= i32::MAX as usize);
        // Eight plain loads of eight floats, one per lane, transposed (on CPUs without fast gathers these cost
        // about half of the six gathers that would fetch the same floats).
        // SAFETY: AVX2. Indices are clamped (as unsigned) to `len − 8`, so each load of eight floats at
        // `t + i` lies inside `t`; `loadu` needs no alignment.
        unsafe {
            let at = self.lanes_u32(_mm256_min_epu32(i.0, _mm256_set1_epi32(t.len() as i32 - 8)));
            let p = t.as_ptr();
            let r: [__m256; 8] = [
                _mm256_loadu_ps(p.add(at[0] as usize)),
                _mm256_loadu_ps(p.add(at[1] as usize)),
                _mm256_loadu_ps(p.add(at[2] as usize)),
                _mm256_loadu_ps(p.add(at[3] as usize)),
                _mm256_loadu_ps(p.add(at[4] as usize)),
                _mm256_loadu_ps(p.add(at[5] as usize)),
                _mm256_loadu_ps(p.add(at[6] as usize)),
                _mm256_loadu_ps(p.add(at[7] as usize)),
            ];
            // An 8×8 transpose, of which the first six rows are kept: pairs of rows interleaved, then pairs of
            // pairs, then the 128-bit halves (lanes 0–3 from rows 0–3, lanes 4–7 from rows 4–7).
            let t0 = _mm256_unpacklo_ps(r[0], r[1]);
            let t1 = _mm256_unpackhi_ps(r[0], r[1]);
            let t2 = _mm256_unpacklo_ps(r[2], r[3]);
            let t3 = _mm256_unpackhi_ps(r[2], r[3]);
            let t4 = _mm256_unpacklo_ps(r[4], r[5]);
            let t5 = _mm256_unpackhi_ps(r[4], r[5]);
            let t6 = _mm256_unpacklo_ps(r[6], r[7]);
            let t7 = _mm256_unpackhi_ps(r[6], r[7]);
            let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
            let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
            let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
            let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
            let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
            let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
            let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
            let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
            [
                F8(_mm256_permute2f128_ps::<0x20>(s0, s4)),
                F8(_mm256_permute2f128_ps::<0x20>(s1, s5)),
                F8(_mm256_permute2f128_ps::<0x20>(s2, s6)),
                F8(_mm256_permute2f128_ps::<0x20>(s3, s7)),
                F8(_mm256_permute2f128_ps::<0x31>(s0, s4)),
                F8(_mm256_permute2f128_ps::<0x31>(s1, s5)),
            ]
        }
    }
    #[inline(always)]
    fn m_from_bits(self, bits: u32) -> M8 {
        // Lane i tests bit i.
        // SAFETY: AVX2, no memory access.
        M8(unsafe {
            let b = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
            _mm256_cmpeq_epi32(_mm256_and_si256(_mm256_set1_epi32(bits as i32), b), b)
        })
    }
    #[inline(always)]
    fn gather_f32(self, t: &[f32], i: I8, m: M8) -> F8 {
        assert!(!t.is_empty() && t.len() <= i32::MAX as usize);
        // SAFETY: AVX2. Indices are clamped (as unsigned) to `len − 1` < 2^31, so every lane's read is inside
        // `t` (masked-off lanes read too, and are cleared).
        F8(unsafe {
            let at = self.lanes_u32(_mm256_min_epu32(i.0, _mm256_set1_epi32(t.len() as i32 - 1)));
            let g = |l: usize| *t.get_unchecked(at[l] as usize);
            let v = _mm256_setr_ps(g(0), g(1), g(2), g(3), g(4), g(5), g(6), g(7));
            // Masked-off lanes read (in bounds) and are cleared.
            _mm256_and_ps(v, _mm256_castsi256_ps(m.0))
        })
    }
    #[inline(always)]
    fn gather_u32(self, t: &[u32], i: I8, m: M8) -> I8 {
        assert!(!t.is_empty() && t.len() <= i32::MAX as usize);
        // SAFETY: as `gather_f32`.
        I8(unsafe {
            let at = self.lanes_u32(_mm256_min_epu32(i.0, _mm256_set1_epi32(t.len() as i32 - 1)));
            let g = |l: usize| *t.get_unchecked(at[l] as usize) as i32;
            let v = _mm256_setr_epi32(g(0), g(1), g(2), g(3), g(4), g(5), g(6), g(7));
            _mm256_and_si256(v, m.0)
        })
    }
    #[inline(always)]
    fn gather_u16x2(self, t: &[u16], o: usize, i: I8, m: M8) -> I8 {
        let (lo, hi) = span_bounds(t.len(), o, 2);
        // SAFETY: AVX2. As the AVX-512 version: `o ≤ len − 2`, indices clamped to [lo, hi], so every lane
        // reads two `u16` inside `t` (unaligned; masked-off lanes are cleared after).
        I8(unsafe {
            let i = _mm256_max_epi32(i.0, _mm256_set1_epi32(lo));
            let i = _mm256_min_epi32(i, _mm256_set1_epi32(hi));
            let at = self.lanes_u32(i);
            let base = t.as_ptr().add(o);
            let g = |l: usize| {
                base.offset(at[l] as i32 as isize)
                    .cast::<i32>()
                    .read_unaligned()
            };
            let v = _mm256_setr_epi32(g(0), g(1), g(2), g(3), g(4), g(5), g(6), g(7));
            _mm256_and_si256(v, m.0)
        })
    }
    #[inline(always)]
    fn gather_u16x4(self, t: &[u16], o: usize, i: I8, m: M8) -> (I8, I8) {
        let (lo, hi) = span_bounds(t.len(), o, 4);
        // SAFETY: AVX2. As the AVX-512 version: `o ≤ len − 4`, indices clamped to [lo, hi], so every active
        // lane reads four `u16` inside `t`; masked-off lanes (their 64-bit mask lanes widened from the 32-bit
        // ones) read nothing.
        unsafe {
            let i = _mm256_max_epi32(i.0, _mm256_set1_epi32(lo));
            let i = _mm256_min_epi32(i, _mm256_set1_epi32(hi));
            let base = t.as_ptr().add(o).cast::<i64>();
            let zero = _mm256_setzero_si256();
            let ma = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(m.0));
            let mb = _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(m.0));
            let a = _mm256_mask_i32gather_epi64::<2>(zero, base, _mm256_castsi256_si128(i), ma);
            let b =
                _mm256_mask_i32gather_epi64::<2>(zero, base, _mm256_extracti128_si256::<1>(i), mb);
            // Per vector, the first pairs (even words) to the low half, then the halves put in lane order.
            let split = _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7);
            let (a, b) = (
                _mm256_permutevar8x32_epi32(a, split),
                _mm256_permutevar8x32_epi32(b, split),
            );
            (
                I8(_mm256_permute2x128_si256::<0x20>(a, b)),
                I8(_mm256_permute2x128_si256::<0x31>(a, b)),
            )
        }
    }
    #[inline(always)]
    fn prefetch_u16(self, t: &[u16], o: usize, i: I8) {
        let l = self.i_lanes(i);
        for &x in &l[..8] {
            super::prefetch_one(t, o, x);
        }
    }
}
