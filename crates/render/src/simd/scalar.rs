//! The portable backend: one lane of plain Rust arithmetic. No `unsafe`: it is here so that the three backends
//! sit side by side.

use super::{Simd, WithSimd, MAX_LANES};
use std::ops::{Add, BitAnd, BitOr, BitXor, Sub};

/// The scalar backend (one lane), for every CPU.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Scalar;

/// One `i32` lane with wrapping arithmetic, as the vector backends have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct W(pub i32);

impl Add for W {
    type Output = W;
    #[inline(always)]
    fn add(self, b: W) -> W {
        W(self.0.wrapping_add(b.0))
    }
}
impl Sub for W {
    type Output = W;
    #[inline(always)]
    fn sub(self, b: W) -> W {
        W(self.0.wrapping_sub(b.0))
    }
}
impl BitAnd for W {
    type Output = W;
    #[inline(always)]
    fn bitand(self, b: W) -> W {
        W(self.0 & b.0)
    }
}
impl BitOr for W {
    type Output = W;
    #[inline(always)]
    fn bitor(self, b: W) -> W {
        W(self.0 | b.0)
    }
}
impl BitXor for W {
    type Output = W;
    #[inline(always)]
    fn bitxor(self, b: W) -> W {
        W(self.0 ^ b.0)
    }
}

/// `t[i]` with `i` clamped into `t` (read as unsigned, as the vector gathers do).
#[inline(always)]
fn clamped<T: Copy>(t: &[T], i: i32) -> T {
    t[(i as u32 as usize).min(t.len() - 1)]
}

/// [`Simd::outline`] of the scalar backend.
#[inline(never)]
fn outlined_scalar<W: WithSimd>(s: Scalar, w: W) -> W::Output {
    w.with(s)
}

impl Simd for Scalar {
    const LANES: usize = 1;
    #[inline(always)]
    fn outline<W: WithSimd>(self, w: W) -> W::Output {
        outlined_scalar(self, w)
    }
    type F = f32;
    type I = W;
    type M = bool;

    #[inline(always)]
    fn f_splat(self, x: f32) -> f32 {
        x
    }
    #[inline(always)]
    fn f_load(self, v: &[f32]) -> f32 {
        v[0]
    }
    #[inline(always)]
    fn f_lanes(self, a: f32) -> [f32; MAX_LANES] {
        let mut out = [0.0; MAX_LANES];
        out[0] = a;
        out
    }
    #[inline(always)]
    fn f_min(self, a: f32, b: f32) -> f32 {
        if a < b {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn f_max(self, a: f32, b: f32) -> f32 {
        if a > b {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn f_sqrt(self, a: f32) -> f32 {
        a.sqrt()
    }
    #[inline(always)]
    fn f_abs(self, a: f32) -> f32 {
        a.abs()
    }
    #[inline(always)]
    fn f_lt(self, a: f32, b: f32) -> bool {
        a < b
    }
    #[inline(always)]
    fn f_gt(self, a: f32, b: f32) -> bool {
        a > b
    }
    #[inline(always)]
    fn f_select(self, m: bool, a: f32, b: f32) -> f32 {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn f_to_i(self, a: f32) -> W {
        W(a as i32)
    }

    #[inline(always)]
    fn i_splat(self, x: i32) -> W {
        W(x)
    }
    #[inline(always)]
    fn i_load(self, v: &[i32]) -> W {
        W(v[0])
    }
    #[inline(always)]
    fn i_lanes(self, a: W) -> [i32; MAX_LANES] {
        let mut out = [0; MAX_LANES];
        out[0] = a.0;
        out
    }
    #[inline(always)]
    fn i_to_f(self, a: W) -> f32 {
        a.0 as f32
    }
    #[inline(always)]
    fn i_shl<const S: u32>(self, a: W) -> W {
        W(((a.0 as u32) << S) as i32)
    }
    #[inline(always)]
    fn i_shr<const S: u32>(self, a: W) -> W {
        W(((a.0 as u32) >> S) as i32)
    }
    #[inline(always)]
    fn i_shrv(self, a: W, b: W) -> W {
        W(((a.0 as u32) >> (b.0 as u32 & 31)) as i32)
    }
    #[inline(always)]
    fn i_eq(self, a: W, b: W) -> bool {
        a.0 == b.0
    }
    #[inline(always)]
    fn i_lt_u(self, a: W, b: W) -> bool {
        (a.0 as u32) < (b.0 as u32)
    }
    #[inline(always)]
    fn i_lt(self, a: W, b: W) -> bool {
        a.0 < b.0
    }
    #[inline(always)]
    fn i_select(self, m: bool, a: W, b: W) -> W {
        if m {
            a
        } else {
            b
        }
    }

    #[inline(always)]
    fn i_add_if(self, m: bool, a: W, b: W) -> W {
        if m {
            a + b
        } else {
            a
        }
    }
    #[inline(always)]
    fn m_bits(self, m: bool) -> u32 {
        m as u32
    }
    #[inline(always)]
    fn m_first(self, n: usize) -> bool {
        n > 0
    }
    #[inline(always)]
    fn m_from_bits(self, bits: u32) -> bool {
        bits & 1 != 0
    }

    #[inline(always)]
    fn f_store(self, a: f32, out: &mut [f32]) {
        out[0] = a;
    }
    #[inline(always)]
    fn i_store(self, a: W, out: &mut [i32]) {
        out[0] = a.0;
    }
    #[inline(always)]
    fn i_compress(self, _m: bool, a: W) -> W {
        a
    }
    #[inline(always)]
    fn compress_plan(self, _m: bool) -> W {
        W(0)
    }
    #[inline(always)]
    fn f_compress_by(self, _plan: W, a: f32) -> f32 {
        a
    }
    #[inline(always)]
    fn i_compress_by(self, _plan: W, a: W) -> W {
        a
    }
    #[inline(always)]
    fn load_u16(self, t: &[u16], at: usize) -> W {
        W(t[at] as i32)
    }
    #[inline(always)]
    fn load_u16_rows(self, t: &[u16], rows: &[usize; 9]) -> Option<[W; 27]> {
        if !super::rows_fit(t.len(), rows, Self::LANES + 2) {
            return None;
        }
        let mut out = [W(0); 27];
        for (r, &at) in rows.iter().enumerate() {
            for dx in 0..3 {
                out[3 * r + dx] = self.load_u16(t, at + dx);
            }
        }
        Some(out)
    }
    #[inline(always)]
    fn table8(self, t: &[i32; 8], i: W) -> W {
        W(t[(i.0 & 7) as usize])
    }
    #[inline(always)]
    fn table16(self, t: &[i32; 16], i: W) -> W {
        W(t[(i.0 & 15) as usize])
    }
    #[inline(always)]
    fn table32(self, t: &[u32; 32], i: W) -> W {
        W(t[(i.0 & 31) as usize] as i32)
    }
    #[inline(always)]
    fn gather_f32x2(self, t: &[f32], i: W) -> (f32, f32) {
        let at = (i.0 as u32 as usize).min(t.len() - 2);
        (t[at], t[at + 1])
    }
    #[inline(always)]
    fn gather_f32x6(self, t: &[f32], i: W) -> [f32; 6] {
        let at = (i.0 as u32 as usize).min(t.len() - 8);
        [t[at], t[at + 1], t[at + 2], t[at + 3], t[at + 4], t[at + 5]]
    }
    #[inline(always)]
    fn gather_f32(self, t: &[f32], i: W, m: bool) -> f32 {
        if m {
            clamped(t, i.0)
        } else {
            0.0
        }
    }
    #[inline(always)]
    fn gather_u32(self, t: &[u32], i: W, m: bool) -> W {
        if m {
            W(clamped(t, i.0) as i32)
        } else {
            W(0)
        }
    }
    #[inline(always)]
    fn gather_u16x2(self, t: &[u16], o: usize, i: W, m: bool) -> W {
        if !m {
            return W(0);
        }
        // The same clamp as the vector gathers: the pair starts in [0, len − 2].
        let at = (o as i64 + i.0 as i64).clamp(0, t.len() as i64 - 2) as usize;
        W((t[at] as u32 | (t[at + 1] as u32) << 16) as i32)
    }
    #[inline(always)]
    fn gather_u16x4(self, t: &[u16], o: usize, i: W, m: bool) -> (W, W) {
        if !m {
            return (W(0), W(0));
        }
        // The same clamp as the vector gathers: the four start in [0, len − 4].
        let at = (o as i64 + i.0 as i64).clamp(0, t.len() as i64 - 4) as usize;
        let pair = |a: usize| W((t[a] as u32 | (t[a + 1] as u32) << 16) as i32);
        (pair(at), pair(at + 2))
    }
    #[inline(always)]
    fn prefetch_u16(self, t: &[u16], o: usize, i: W) {
        super::prefetch_one(t, o, i.0);
    }
}
