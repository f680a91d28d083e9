//! The project's only `unsafe` code: SIMD lanes for the render core, chosen at run time.
//!
//! [`Simd`] is the vocabulary the sampling and integration code is written in: `f32` lanes ([`Simd::F`]),
//! `i32` lanes ([`Simd::I`]) and lane masks ([`Simd::M`]), with exactly the IEEE operations of the scalar code
//! per lane (no fused multiply-add, no approximate reciprocals), so every backend computes the same bits. It
//! has three implementations:
//!
//! - [`Scalar`]: one lane of plain Rust arithmetic, for every CPU (the twin the others are tested against);
//! - `Avx2`: eight lanes of AVX2 (x86-64);
//! - `Avx512`: sixteen lanes of AVX-512F/BW/DQ/VL (x86-64).
//!
//! A backend's token (a zero-sized value) exists only after the CPU was checked to have its instructions
//! ([`Isa::available`]); vector values exist only through a token, which is what makes the operators on them
//! sound. Code generic over `S: Simd` is marked `#[inline(always)]` and reaches the CPU through [`dispatch`],
//! whose per-backend entry points carry `#[target_feature]`, so that the whole generic kernel is compiled with
//! the backend's instruction set (one dispatch decision per frame: the caller picks the backend once and calls
//! the entry point for every tile).
//!
//! That inlining is also why the generic code uses no closures and no `array::map`/`from_fn` on vectors: a
//! closure is a function of its own, compiled without the backend's instruction set, and every intrinsic in it
//! becomes a call (measured: the AVX-512 path was three times slower than the scalar one that way).
//!
//! Gathers clamp every index into the slice they read before touching memory, so a wrong index is a wrong
//! value, never an out-of-bounds read.
#![allow(unsafe_code)]
#![warn(clippy::undocumented_unsafe_blocks)]

mod f4;
mod scalar;
#[cfg(target_arch = "x86_64")]
mod x86;

pub(crate) use f4::F4;
pub(crate) use scalar::Scalar;
#[cfg(target_arch = "x86_64")]
pub(crate) use x86::{Avx2, Avx512};

use std::ops::{Add, BitAnd, BitOr, BitXor, Div, Mul, Not, Sub};

/// Most lanes of any backend: the size of the lane arrays that [`Simd::f_lanes`] and friends fill.
pub(crate) const MAX_LANES: usize = 16;

/// An instruction set for the render core.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Isa {
    /// The best one this CPU has (AVX-512, else AVX2, else scalar).
    #[default]
    Auto,
    /// Portable scalar code, one sample at a time: every CPU.
    Scalar,
    /// Eight lanes of AVX2 (x86-64).
    Avx2,
    /// Sixteen lanes of AVX-512 (x86-64 with AVX-512F, BW, DQ and VL).
    Avx512,
}

impl Isa {
    /// The concrete instruction sets, slowest first.
    pub const CONCRETE: [Isa; 3] = [Isa::Scalar, Isa::Avx2, Isa::Avx512];

    /// The name used on the command line and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Auto => "auto",
            Isa::Scalar => "scalar",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// True when this CPU can run the instruction set (`Auto` and `Scalar` always can).
    pub fn available(self) -> bool {
        match self {
            Isa::Auto | Isa::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => Avx2::detect().is_some(),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => Avx512::detect().is_some(),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// `Auto` resolved to the best available instruction set; others unchanged.
    pub fn resolve(self) -> Isa {
        match self {
            Isa::Auto => *Self::CONCRETE
                .iter()
                .rev()
                .find(|i| i.available())
                .unwrap_or(&Isa::Scalar),
            other => other,
        }
    }

    /// What the CPU lacks for this instruction set, for error messages.
    pub fn requirement(self) -> &'static str {
        match self {
            Isa::Avx2 => "an x86-64 CPU with AVX2",
            Isa::Avx512 => "an x86-64 CPU with AVX-512F, BW, DQ and VL",
            _ => "nothing",
        }
    }
}

impl std::str::FromStr for Isa {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [Isa::Auto, Isa::Scalar, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .find(|i| i.name() == s)
            .ok_or_else(|| format!("`{s}` is not one of auto, scalar, avx2, avx512"))
    }
}

/// True when every row of [`Simd::load_u16_rows`] (`rows[r] ..` for `width` values) lies inside a slice of
/// `len`.
#[inline(always)]
pub(crate) fn rows_fit(len: usize, rows: &[usize; 9], width: usize) -> bool {
    rows.iter()
        .all(|&r| r.checked_add(width).is_some_and(|e| e <= len))
}

/// Lanes of `f32`, `i32` and masks, and the operations the render core needs on them.
///
/// # Invariants
/// - Every `f32` operation is the single IEEE operation of the same name, lane by lane, rounded to nearest:
///   results equal the scalar code's bit for bit. [`Simd::f_min`] and [`Simd::f_max`] are `a < b ? a : b` and
///   `a > b ? a : b` (the SSE semantics); callers never pass NaN.
/// - Integer arithmetic wraps (two's complement), as the hardware does.
/// - Gathers read only inside the slice they are given (indices are clamped first); masked-off lanes read
///   nothing and yield zero. A read of several elements (`gather_u16x2`, `gather_u16x4`) that would pass
///   either end of the slice is clamped whole, so it returns other elements: callers keep such reads inside
///   the slice (see `cast::sample::cell_corner_gradients` and `gather_u16`).
pub(crate) trait Simd: Copy + Send + Sync + 'static {
    /// Lanes per vector.
    const LANES: usize;
    /// Runs `w` with this backend in a function of its own, never inlined into the caller, compiled with the
    /// backend's instruction set: a stage so run keeps its code and register allocation whatever the code
    /// around it.
    fn outline<W: WithSimd>(self, w: W) -> W::Output;
    /// `f32` lanes.
    type F: Copy
        + Add<Output = Self::F>
        + Sub<Output = Self::F>
        + Mul<Output = Self::F>
        + Div<Output = Self::F>;
    /// `i32` lanes (also read as `u32` by the unsigned operations).
    type I: Copy
        + Add<Output = Self::I>
        + Sub<Output = Self::I>
        + BitAnd<Output = Self::I>
        + BitOr<Output = Self::I>
        + BitXor<Output = Self::I>;
    /// A mask of lanes.
    type M: Copy + BitAnd<Output = Self::M> + BitOr<Output = Self::M> + Not<Output = Self::M>;

    /// `x` in every lane.
    fn f_splat(self, x: f32) -> Self::F;
    /// The first [`Simd::LANES`] values of `v`.
    fn f_load(self, v: &[f32]) -> Self::F;
    /// The lanes, in the first [`Simd::LANES`] entries.
    fn f_lanes(self, a: Self::F) -> [f32; MAX_LANES];
    /// `a < b ? a : b` per lane.
    fn f_min(self, a: Self::F, b: Self::F) -> Self::F;
    /// `a > b ? a : b` per lane.
    fn f_max(self, a: Self::F, b: Self::F) -> Self::F;
    /// Square root (correctly rounded).
    fn f_sqrt(self, a: Self::F) -> Self::F;
    /// Absolute value.
    fn f_abs(self, a: Self::F) -> Self::F;
    /// `a < b` per lane.
    fn f_lt(self, a: Self::F, b: Self::F) -> Self::M;
    /// `a > b` per lane.
    fn f_gt(self, a: Self::F, b: Self::F) -> Self::M;
    /// `m ? a : b` per lane.
    fn f_select(self, m: Self::M, a: Self::F, b: Self::F) -> Self::F;
    /// Truncation towards zero (callers pass values in `i32` range).
    fn f_to_i(self, a: Self::F) -> Self::I;

    /// `x` in every lane.
    fn i_splat(self, x: i32) -> Self::I;
    /// The first [`Simd::LANES`] values of `v`.
    fn i_load(self, v: &[i32]) -> Self::I;
    /// The lanes, in the first [`Simd::LANES`] entries.
    fn i_lanes(self, a: Self::I) -> [i32; MAX_LANES];
    /// Conversion to `f32` (exact below 2^24).
    fn i_to_f(self, a: Self::I) -> Self::F;
    /// Logical shift left by `S` bits.
    fn i_shl<const S: u32>(self, a: Self::I) -> Self::I;
    /// Logical (unsigned) shift right by `S` bits.
    fn i_shr<const S: u32>(self, a: Self::I) -> Self::I;
    /// Per-lane logical shift right of `a` by `b` bits (`b < 32`).
    fn i_shrv(self, a: Self::I, b: Self::I) -> Self::I;
    /// `a == b` per lane.
    fn i_eq(self, a: Self::I, b: Self::I) -> Self::M;
    /// `a < b` per lane, as unsigned numbers.
    fn i_lt_u(self, a: Self::I, b: Self::I) -> Self::M;
    /// `a < b` per lane, as signed numbers (one instruction on every backend; [`Simd::i_lt_u`] takes three on
    /// AVX2).
    fn i_lt(self, a: Self::I, b: Self::I) -> Self::M;
    /// `m ? a : b` per lane.
    fn i_select(self, m: Self::M, a: Self::I, b: Self::I) -> Self::I;
    /// `m ? a + b : a` per lane.
    fn i_add_if(self, m: Self::M, a: Self::I, b: Self::I) -> Self::I;

    /// The mask as bits, lane 0 in bit 0.
    fn m_bits(self, m: Self::M) -> u32;
    /// The first `n` lanes (`n ≤ LANES`).
    fn m_first(self, n: usize) -> Self::M;
    /// The lanes whose bits are set (lane 0 in bit 0).
    fn m_from_bits(self, bits: u32) -> Self::M;

    /// Stores the lanes into the first [`Simd::LANES`] entries of `out`.
    fn f_store(self, a: Self::F, out: &mut [f32]);
    /// Stores the lanes into the first [`Simd::LANES`] entries of `out`.
    fn i_store(self, a: Self::I, out: &mut [i32]);
    /// The lanes of `m` moved to the front, in order (the lanes after them unspecified).
    fn i_compress(self, m: Self::M, a: Self::I) -> Self::I;
    /// The moves of [`Simd::i_compress`] by mask `m`, to apply to several vectors: a lane index per lane.
    fn compress_plan(self, m: Self::M) -> Self::I;
    /// The lanes of the mask that made `plan` ([`Simd::compress_plan`]) moved to the front, in order (the lanes
    /// after them unspecified).
    fn f_compress_by(self, plan: Self::I, a: Self::F) -> Self::F;
    /// [`Simd::i_compress`] by the mask that made `plan` ([`Simd::compress_plan`]).
    fn i_compress_by(self, plan: Self::I, a: Self::I) -> Self::I;
    /// `t[at ..][..LANES]`, zero-extended: consecutive `u16` values.
    fn load_u16(self, t: &[u16], at: usize) -> Self::I;
    /// A 3 × 3 × 3 stencil of runs: `out[3r + dx]` is [`Simd::load_u16`]`(t, rows[r] + dx)` for the nine rows
    /// `r` and `dx` in `0 ..= 2`; `None` (nothing read) when a row's `LANES + 2` values would leave `t`. One
    /// check per row instead of one per load.
    fn load_u16_rows(self, t: &[u16], rows: &[usize; 9]) -> Option<[Self::I; 27]>;
    /// `t[i & 7]` per lane: a lookup in a table held in one register (one permute; [`Simd::table16`] takes
    /// three or four on AVX2).
    fn table8(self, t: &[i32; 8], i: Self::I) -> Self::I;
    /// `t[i & 15]` per lane: a lookup in a table held in registers.
    fn table16(self, t: &[i32; 16], i: Self::I) -> Self::I;
    /// `t[i & 31]` per lane: a lookup in a 32-entry table (two registers, one permute on AVX-512).
    fn table32(self, t: &[u32; 32], i: Self::I) -> Self::I;

    /// `t[i]` per active lane.
    fn gather_f32(self, t: &[f32], i: Self::I, m: Self::M) -> Self::F;
    /// `(t[i], t[i + 1])` per lane (every lane reads; `i` is clamped to `0 ..= len − 2`).
    fn gather_f32x2(self, t: &[f32], i: Self::I) -> (Self::F, Self::F);
    /// `t[i + j]` for `j` in `0..6` per lane: six consecutive floats, such as two neighbouring points' `x, y, z`
    /// (every lane reads; `i` is clamped to `0 ..= len − 8`, so a table ends two floats past its last six).
    fn gather_f32x6(self, t: &[f32], i: Self::I) -> [Self::F; 6];
    /// `t[i]` per active lane.
    fn gather_u32(self, t: &[u32], i: Self::I, m: Self::M) -> Self::I;
    /// `t[o + i] | t[o + i + 1] << 16` per active lane: two neighbouring `u16` in one read (`i` may be negative).
    fn gather_u16x2(self, t: &[u16], o: usize, i: Self::I, m: Self::M) -> Self::I;
    /// Four neighbouring `u16` in one read per active lane: `(t[o + i] | t[o + i + 1] << 16,
    /// t[o + i + 2] | t[o + i + 3] << 16)` (`i` may be negative; it is clamped so that the four lie in `t`).
    fn gather_u16x4(self, t: &[u16], o: usize, i: Self::I, m: Self::M) -> (Self::I, Self::I);
    /// Asks the CPU to bring the cache line of `t[o + i]` closer, for each lane. A hint: it reads nothing
    /// that the program sees, never faults and changes no result.
    fn prefetch_u16(self, t: &[u16], o: usize, i: Self::I);
}

/// A prefetch of the cache line holding `t[o + i]`: the one instruction behind every backend's
/// [`Simd::prefetch_u16`]. The address is not clamped (a prefetch never faults).
#[inline(always)]
pub(crate) fn prefetch_one(t: &[u16], o: usize, i: i32) {
    let p = t.as_ptr().wrapping_add(o).wrapping_offset(i as isize);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE (part of x86-64). A prefetch is a hint: it reads nothing the program observes and never
    // faults, whatever the address (`p` is only computed, with wrapping arithmetic, never dereferenced).
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// A prefetch of the cache line holding `t[i]` into the second-level cache. A hint, as [`prefetch_one`]: it
/// reads nothing the program observes and never faults.
#[inline(always)]
pub(crate) fn prefetch_l2(t: &[u16], i: usize) {
    let p = t.as_ptr().wrapping_add(i);
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE (part of x86-64). A prefetch is a hint: it reads nothing the program observes and never
    // faults, whatever the address (`p` is only computed, with wrapping arithmetic, never dereferenced).
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T1 }>(p.cast());
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// Code to run with a backend: the render core implements this for a tile and hands it to [`dispatch`].
pub(crate) trait WithSimd {
    /// What it returns.
    type Output;
    /// Runs with backend `s`; implementations are `#[inline(always)]`, so that they compile with the
    /// backend's instruction set.
    fn with<S: Simd>(self, s: S) -> Self::Output;
}

/// Runs `w` with the backend of `isa` (`Auto` resolved first). The caller checked [`Isa::available`]; an
/// unavailable one runs on [`Scalar`] (never on instructions the CPU lacks).
#[inline]
pub(crate) fn dispatch<W: WithSimd>(isa: Isa, w: W) -> W::Output {
    match isa.resolve() {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => match Avx512::detect() {
            Some(s) => x86::run_avx512(s, w),
            None => w.with(Scalar),
        },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => match Avx2::detect() {
            Some(s) => x86::run_avx2(s, w),
            None => w.with(Scalar),
        },
        _ => w.with(Scalar),
    }
}

/// Time-stamp counter (diagnostics while profiling; 0 elsewhere).
#[inline(always)]
pub(crate) fn cycles() -> u64 {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `rdtsc` is part of x86-64 and touches no memory.
    unsafe {
        std::arch::x86_64::_rdtsc()
    }
    #[cfg(not(target_arch = "x86_64"))]
    0
}

#[cfg(test)]
pub(crate) mod tests;
