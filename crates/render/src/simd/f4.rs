//! Four-lane `f32` arithmetic for the per-sample gradient work (interpolating eight four-lane corner gradients
//! and transforming the result), written as packed SSE operations on x86-64 and as plain arrays elsewhere.
//!
//! The compiler's auto-vectorizer splits this arithmetic across corners instead of lanes; the explicit form
//! performs, per lane, exactly the IEEE operations of the scalar code (no fused multiply-add), so results are
//! bit-identical to it (the tests below compare the two).
#![allow(unsafe_code)]
#![warn(clippy::undocumented_unsafe_blocks)]

/// Four `f32` lanes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct F4(imp::V);

#[cfg(target_arch = "x86_64")]
mod imp {
    use std::arch::x86_64::*;
    pub type V = __m128;

    // Every block below calls SSE/SSE2 intrinsics, which are part of the x86-64 baseline: available on every
    // CPU this code runs on. Only `load` and `to_array` touch memory, through references to four `f32`s.
    #[inline(always)]
    pub fn load(v: &[f32; 4]) -> V {
        // SAFETY: baseline SSE; `v` is 16 readable bytes and `loadu` needs no alignment.
        unsafe { _mm_loadu_ps(v.as_ptr()) }
    }
    #[inline(always)]
    pub fn splat(x: f32) -> V {
        // SAFETY: baseline SSE, no memory access.
        unsafe { _mm_set1_ps(x) }
    }
    #[inline(always)]
    pub fn add(a: V, b: V) -> V {
        // SAFETY: baseline SSE, no memory access.
        unsafe { _mm_add_ps(a, b) }
    }
    #[inline(always)]
    pub fn sub(a: V, b: V) -> V {
        // SAFETY: baseline SSE, no memory access.
        unsafe { _mm_sub_ps(a, b) }
    }
    #[inline(always)]
    pub fn mul(a: V, b: V) -> V {
        // SAFETY: baseline SSE, no memory access.
        unsafe { _mm_mul_ps(a, b) }
    }
    /// Lane `L` in every lane.
    #[inline(always)]
    pub fn broadcast<const L: i32>(a: V) -> V {
        // The shuffle immediate repeats lane L four times (two bits per destination lane).
        // SAFETY: baseline SSE, no memory access.
        unsafe {
            match L {
                0 => _mm_shuffle_ps::<0x00>(a, a),
                1 => _mm_shuffle_ps::<0x55>(a, a),
                2 => _mm_shuffle_ps::<0xaa>(a, a),
                _ => _mm_shuffle_ps::<0xff>(a, a),
            }
        }
    }
    #[inline(always)]
    pub fn to_array(a: V) -> [f32; 4] {
        let mut out = [0f32; 4];
        // SAFETY: baseline SSE; `out` is 16 writable bytes and `storeu` needs no alignment.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), a) };
        out
    }
}

#[cfg(not(target_arch = "x86_64"))]
mod imp {
    pub type V = [f32; 4];
    #[inline(always)]
    pub fn load(v: &[f32; 4]) -> V {
        *v
    }
    #[inline(always)]
    pub fn splat(x: f32) -> V {
        [x; 4]
    }
    #[inline(always)]
    pub fn add(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] + b[i])
    }
    #[inline(always)]
    pub fn sub(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] - b[i])
    }
    #[inline(always)]
    pub fn mul(a: V, b: V) -> V {
        std::array::from_fn(|i| a[i] * b[i])
    }
    #[inline(always)]
    pub fn broadcast<const L: i32>(a: V) -> V {
        [a[L as usize]; 4]
    }
    #[inline(always)]
    pub fn to_array(a: V) -> [f32; 4] {
        a
    }
}

impl F4 {
    /// The four lanes of `v`.
    #[inline(always)]
    pub fn load(v: &[f32; 4]) -> Self {
        Self(imp::load(v))
    }
    /// `x` in every lane.
    #[inline(always)]
    pub fn splat(x: f32) -> Self {
        Self(imp::splat(x))
    }
    /// Lane `L` in every lane.
    #[inline(always)]
    pub fn broadcast<const L: i32>(self) -> Self {
        Self(imp::broadcast::<L>(self.0))
    }
    /// `self + (b − self) · t` per lane, in that order (as the scalar `lerp`).
    #[inline(always)]
    pub fn lerp(self, b: Self, t: Self) -> Self {
        Self(imp::add(self.0, imp::mul(imp::sub(b.0, self.0), t.0)))
    }
    /// `self · b + c` per lane: a multiply, then an add (two roundings, as in the scalar code).
    #[inline(always)]
    pub fn mul_add(self, b: Self, c: Self) -> Self {
        Self(imp::add(imp::mul(self.0, b.0), c.0))
    }
    /// `self · b` per lane.
    #[inline(always)]
    pub fn mul(self, b: Self) -> Self {
        Self(imp::mul(self.0, b.0))
    }
    /// The lanes as an array.
    #[inline(always)]
    pub fn to_array(self) -> [f32; 4] {
        imp::to_array(self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(rnd: &mut impl FnMut() -> f64) -> [f32; 4] {
        std::array::from_fn(|_| (rnd() * 2000.0 - 1000.0) as f32)
    }

    /// Every operation equals its scalar counterpart bit for bit.
    #[test]
    fn packed_operations_equal_scalar_ones() {
        let mut rnd = brickcast_testing::uniform_rng(0x9e37_79b9_7f4a_7c15);
        for _ in 0..10_000 {
            let (a, b, c) = (values(&mut rnd), values(&mut rnd), values(&mut rnd));
            let t = c[0] / 1000.0;
            let bits = |v: [f32; 4]| v.map(f32::to_bits);
            let lerp = F4::load(&a).lerp(F4::load(&b), F4::splat(t)).to_array();
            let want: [f32; 4] = std::array::from_fn(|i| a[i] + (b[i] - a[i]) * t);
            assert_eq!(bits(lerp), bits(want));
            let ma = F4::load(&a).mul_add(F4::load(&b), F4::load(&c)).to_array();
            let want: [f32; 4] = std::array::from_fn(|i| a[i] * b[i] + c[i]);
            assert_eq!(bits(ma), bits(want));
            let m = F4::load(&a).mul(F4::load(&b)).to_array();
            let want: [f32; 4] = std::array::from_fn(|i| a[i] * b[i]);
            assert_eq!(bits(m), bits(want));
            let v = F4::load(&a);
            assert_eq!(bits(v.broadcast::<0>().to_array()), bits([a[0]; 4]));
            assert_eq!(bits(v.broadcast::<1>().to_array()), bits([a[1]; 4]));
            assert_eq!(bits(v.broadcast::<2>().to_array()), bits([a[2]; 4]));
            assert_eq!(bits(v.broadcast::<3>().to_array()), bits([a[3]; 4]));
        }
    }
}
