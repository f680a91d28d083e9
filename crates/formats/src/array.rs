//! Volumes from samples already in memory (the Python package's numpy arrays), stored as the file readers
//! store the same sample type: a `u8`/`i8`/`u16`/`i16` array keeps its values (shifted by the type's
//! minimum when signed), wider integers and floats are stored by their range. So an array read from a file by
//! another library (nibabel, SimpleITK) becomes the same stored volume as [`crate::load`] of that file.

use crate::convert::{NonFinite, StoragePlan};
use brickcast_volume::{BrickedVolumeBuilder, Mat4, ValueEncoding, Volume, VolumeError};
use rayon::prelude::*;

/// A sample type an array may hold.
pub trait ArraySample: Copy + Send + Sync + 'static {
    /// The type's whole range when it is stored without a range scan (8- and 16-bit integers), as the
    /// file readers store it.
    const FIXED: Option<(f64, f64)>;
    /// True for floating-point types (stored by their finite range, quantized to 16 bits).
    const FLOAT: bool;
    /// The sample as a number.
    fn value(self) -> f64;
    /// The stored value of a sample of a type with a [`ArraySample::FIXED`] range: the sample minus the
    /// range's whole-number `offset`, in integer arithmetic (what the storage plan computes, without the
    /// float round trip).
    #[inline]
    fn shifted(self, offset: i32) -> u16 {
        (self.value() as i32 - offset) as u16
    }
}

macro_rules! sample {
    ($t:ty, $fixed:expr, $float:expr) => {
        impl ArraySample for $t {
            const FIXED: Option<(f64, f64)> = $fixed;
            const FLOAT: bool = $float;
            #[inline]
            fn value(self) -> f64 {
                self as f64
            }
        }
    };
}
macro_rules! narrow {
    ($t:ty, $lo:expr, $hi:expr) => {
        impl ArraySample for $t {
            const FIXED: Option<(f64, f64)> = Some(($lo, $hi));
            const FLOAT: bool = false;
            #[inline]
            fn value(self) -> f64 {
                self as f64
            }
            #[inline]
            fn shifted(self, offset: i32) -> u16 {
                (self as i32 - offset) as u16
            }
        }
    };
}
narrow!(u8, 0.0, 255.0);
narrow!(i8, -128.0, 127.0);
narrow!(u16, 0.0, 65535.0);
narrow!(i16, -32768.0, 32767.0);
sample!(u32, None, false);
sample!(i32, None, false);
sample!(u64, None, false);
sample!(i64, None, false);
sample!(f32, None, true);
sample!(f64, None, true);

impl ArraySample for bool {
    const FIXED: Option<(f64, f64)> = Some((0.0, 255.0));
    const FLOAT: bool = false;
    #[inline]
    fn value(self) -> f64 {
        self as u8 as f64
    }
    #[inline]
    fn shifted(self, offset: i32) -> u16 {
        (self as i32 - offset) as u16
    }
}

/// Builds a volume of `dims` voxels whose row `y` of slice `z` is `row(y, z)` (`dims[0]` samples, x
/// increasing), with data value = sample × `rescale[0]` + `rescale[1]` (a file's slope and intercept). The samples are read once to find the range of types without a fixed one, then once into
/// the bricks; nothing but one slice per thread is held besides the bricks.
///
/// # Invariants
/// `row(y, z)` yields exactly `dims[0]` samples for every `y < dims[1]`, `z < dims[2]` (a shorter row
/// leaves zeros).
pub fn volume_from_rows<T, I, F>(
    dims: [usize; 3],
    row: F,
    rescale: [f64; 2],
    spacing: [f64; 3],
    world_from_voxel: Mat4,
    limit_bytes: u64,
) -> Result<(Volume, NonFinite), VolumeError>
where
    T: ArraySample,
    I: Iterator<Item = T>,
    F: Fn(usize, usize) -> I + Sync,
{
    let total = dims.iter().map(|&d| d as u64).product::<u64>();
    let mut non_finite = NonFinite {
        total,
        ..Default::default()
    };
    // The allocation limit is checked before anything is read.
    let mut b = BrickedVolumeBuilder::new(dims, limit_bytes)?;
    let plan = match T::FIXED {
        Some((lo, hi)) => StoragePlan::for_values(false, lo, hi),
        None => {
            // The finite range and the non-finite counts, slice by slice in parallel.
            let scan = (0..dims[2])
                .into_par_iter()
                .map(|z| {
                    let mut s = (f64::INFINITY, f64::NEG_INFINITY, [0u64; 3]);
                    for y in 0..dims[1] {
                        for v in row(y, z) {
                            let v = v.value();
                            if v.is_finite() {
                                s.0 = s.0.min(v);
                                s.1 = s.1.max(v);
                            } else if v.is_nan() {
                                s.2[0] += 1;
                            } else if v > 0.0 {
                                s.2[1] += 1;
                            } else {
                                s.2[2] += 1;
                            }
                        }
                    }
                    s
                })
                .reduce(
                    || (f64::INFINITY, f64::NEG_INFINITY, [0u64; 3]),
                    |a, b| {
                        (
                            a.0.min(b.0),
                            a.1.max(b.1),
                            std::array::from_fn(|i| a.2[i] + b.2[i]),
                        )
                    },
                );
            [non_finite.nan, non_finite.pos_inf, non_finite.neg_inf] = scan.2;
            let (lo, hi) = if scan.0.is_finite() && scan.1.is_finite() {
                (scan.0, scan.1)
            } else {
                (0.0, 0.0)
            };
            StoragePlan::for_values(T::FLOAT, lo, hi)
        }
    };
    // Fixed-range types are stored with a whole-number shift (a plan of scale 1).
    let shift = T::FIXED.map(|_| plan.offset as i32);
    debug_assert!(shift.is_none() || plan.scale == 1.0);
    b.fill_slices(|w| {
        for (y, out) in w.values.chunks_exact_mut(dims[0]).enumerate() {
            match shift {
                Some(offset) => {
                    for (o, v) in out.iter_mut().zip(row(y, w.z)) {
                        *o = v.shifted(offset);
                    }
                }
                None => {
                    for (o, v) in out.iter_mut().zip(row(y, w.z)) {
                        *o = plan.store(v.value());
                    }
                }
            }
        }
        Ok::<(), VolumeError>(())
    })?;
    let encoding: ValueEncoding = plan.encoding(rescale[0], rescale[1]);
    Ok((
        Volume::new(b.finish(), spacing, world_from_voxel, encoding)?,
        non_finite,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn build<T: ArraySample>(
        dims: [usize; 3],
        f: impl Fn(usize, usize, usize) -> T + Sync,
    ) -> Volume {
        let f = &f;
        volume_from_rows(
            dims,
            |y, z| (0..dims[0]).map(move |x| f(x, y, z)),
            [1.0, 0.0],
            [1.0; 3],
            Mat4::identity(),
            1 << 30,
        )
        .unwrap()
        .0
    }

    #[test]
    fn narrow_integers_keep_their_values_as_the_readers_store_them() {
        let v = build([40, 3, 2], |x, y, z| (x as i16 - 20) * (y + z) as i16);
        assert_eq!(v.encoding().intercept, -32768.0);
        assert_eq!(v.bricks().voxel([0, 2, 1]), (32768 - 60) as u16);
        assert_eq!(v.value_range(), (-60.0, 57.0));
    }

    #[test]
    fn floats_are_stored_by_their_finite_range_and_non_finite_ones_counted() {
        let (v, nf) = volume_from_rows(
            [4, 1, 1],
            |_, _| [0.5f32, f32::NAN, 2.5, f32::INFINITY].into_iter(),
            [2.0, 1.0],
            [1.0; 3],
            Mat4::identity(),
            1 << 20,
        )
        .unwrap();
        assert_eq!((nf.nan, nf.pos_inf, nf.neg_inf, nf.total), (1, 1, 0, 4));
        let (lo, hi) = v.value_range();
        assert!((lo - 2.0).abs() < 1e-9 && (hi - 6.0).abs() < 1e-9);
    }

    #[test]
    fn the_allocation_limit_is_an_error() {
        let r = volume_from_rows(
            [64, 64, 64],
            |_, _| std::iter::repeat_n(0u8, 64),
            [1.0, 0.0],
            [1.0; 3],
            Mat4::identity(),
            1000,
        );
        assert!(r.is_err());
    }
}
