//! Sample types on disk and their conversion to the volume's `u16` storage.

use crate::{FormatError, ReadOptions};
use brickcast_volume::{BrickedVolumeBuilder, Mat4, ValueEncoding, Volume};
use std::path::Path;

/// A sample type as files store it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SampleType {
    /// Unsigned 8-bit.
    U8,
    /// Signed 8-bit.
    I8,
    /// Unsigned 16-bit.
    U16,
    /// Signed 16-bit.
    I16,
    /// Unsigned 32-bit.
    U32,
    /// Signed 32-bit.
    I32,
    /// 32-bit float.
    F32,
    /// 64-bit float.
    F64,
}

impl SampleType {
    /// Bytes per sample.
    pub fn size(self) -> usize {
        match self {
            Self::U8 | Self::I8 => 1,
            Self::U16 | Self::I16 => 2,
            Self::U32 | Self::I32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
    /// Short name (`u16`, `f32`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::U8 => "u8",
            Self::I8 => "i8",
            Self::U16 => "u16",
            Self::I16 => "i16",
            Self::U32 => "u32",
            Self::I32 => "i32",
            Self::F32 => "f32",
            Self::F64 => "f64",
        }
    }
    /// Parses a short name as the command line takes it.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "u8" => Self::U8,
            "i8" => Self::I8,
            "u16" => Self::U16,
            "i16" => Self::I16,
            "u32" => Self::U32,
            "i32" => Self::I32,
            "f32" => Self::F32,
            "f64" => Self::F64,
            _ => return None,
        })
    }
    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }
    /// Reads sample `i` of `bytes` as f64.
    #[inline]
    pub fn get(self, bytes: &[u8], i: usize, big_endian: bool) -> f64 {
        let s = self.size();
        let b = &bytes[i * s..(i + 1) * s];
        macro_rules! rd {
            ($t:ty) => {{
                let a = b.try_into().expect("slice of sample size");
                (if big_endian {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Self::U8 => b[0] as f64,
            Self::I8 => b[0] as i8 as f64,
            Self::U16 => rd!(u16),
            Self::I16 => rd!(i16),
            Self::U32 => rd!(u32),
            Self::I32 => rd!(i32),
            Self::F32 => rd!(f32),
            Self::F64 => rd!(f64),
        }
    }
}

/// How raw samples become stored `u16`: `stored = round((raw - offset) * scale)`, clamped to `0..=top`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StoragePlan {
    pub offset: f64,
    pub scale: f64,
    /// The stored value of the range's top (+inf and anything above it are stored as this).
    pub top: f64,
}

impl StoragePlan {
    /// Chooses the plan for samples in `[lo, hi]`: integers that fit keep their values (shifted when
    /// negative); wider ranges and floats are quantized to the full 16 bits.
    pub fn for_range(sample: SampleType, lo: f64, hi: f64) -> Self {
        Self::for_values(sample.is_float(), lo, hi)
    }
    /// [`StoragePlan::for_range`] for integer (`float` false) or floating-point samples of any width.
    pub fn for_values(float: bool, lo: f64, hi: f64) -> Self {
        let (offset, scale) = if !float && lo >= 0.0 && hi <= 65535.0 {
            (0.0, 1.0)
        } else if !float && hi - lo <= 65535.0 {
            (lo, 1.0)
        } else if hi > lo {
            // Halved, so that a span wider than f64 (-1e308 ..= 1e308) stays finite; the quotient is the
            // same as 65535 / (hi - lo) wherever that does not overflow.
            (lo, 32767.5 / (hi * 0.5 - lo * 0.5))
        } else {
            (lo, 1.0)
        };
        let mut plan = Self {
            offset,
            scale,
            top: 65535.0,
        };
        plan.top = plan.scaled(hi).round().clamp(0.0, 65535.0);
        plan
    }
    /// `(raw - offset) * scale`, computed on halves (exactly the same product wherever the difference does
    /// not overflow; finite where it would).
    #[inline]
    fn scaled(&self, raw: f64) -> f64 {
        (raw * 0.5 - self.offset * 0.5) * (self.scale * 2.0)
    }
    /// The stored value of a raw sample (NaN maps to 0, +inf to the top).
    #[inline]
    pub fn store(&self, raw: f64) -> u16 {
        let v = self.scaled(raw).round();
        if v.is_nan() {
            0
        } else {
            v.max(0.0).min(self.top) as u16
        }
    }
    /// The encoding of stored values given the file's `value = raw * slope + intercept`.
    pub fn encoding(&self, slope: f64, intercept: f64) -> ValueEncoding {
        ValueEncoding {
            slope: slope / self.scale,
            intercept: self.offset * slope + intercept,
        }
    }
}

/// The non-finite samples of a float volume (the value range is that of the finite ones).
///
/// # Invariants
/// The rule, as `StoragePlan::store` applies it over the finite range `lo..=hi`: NaN and -inf are stored
/// as `lo`, +inf as `hi`; a volume without a finite sample is stored as zeros (value 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NonFinite {
    /// NaN samples.
    pub nan: u64,
    /// +inf samples.
    pub pos_inf: u64,
    /// -inf samples.
    pub neg_inf: u64,
    /// Samples in all.
    pub total: u64,
}

impl NonFinite {
    /// The warning to give, if any sample was not finite.
    pub fn warning(&self) -> Option<String> {
        let n = self.nan + self.pos_inf + self.neg_inf;
        if n == 0 {
            return None;
        }
        let counts = format!(
            "{n} of {} voxels are not finite ({} NaN, {} +inf, {} -inf)",
            self.total, self.nan, self.pos_inf, self.neg_inf
        );
        Some(if n == self.total {
            format!(
                "{counts}: no voxel has a value, the volume is stored as zeros and renders blank"
            )
        } else {
            format!(
                "{counts}: the value range is that of the finite voxels; NaN and -inf are stored as its \
                 minimum, +inf as its maximum"
            )
        })
    }
}

/// Checks `dims` and the sample size against the data length and the limit; returns the byte count needed.
pub(crate) fn checked_data_len(
    path: &Path,
    dims: [usize; 3],
    sample: SampleType,
    opts: &ReadOptions,
) -> Result<usize, FormatError> {
    let n = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .and_then(|n| n.checked_mul(sample.size()))
        .ok_or_else(|| FormatError::field(path, "dims", format!("{dims:?} overflows")))?;
    if dims.contains(&0) {
        return Err(FormatError::field(
            path,
            "dims",
            format!("{dims:?} has a zero dimension"),
        ));
    }
    if n as u64 > opts.limit_bytes {
        return Err(FormatError::field(
            path,
            "dims",
            format!(
                "{dims:?} of {} needs {n} bytes, over the allocation limit of {} bytes",
                sample.name(),
                opts.limit_bytes
            ),
        ));
    }
    Ok(n)
}

/// Builds a volume from a stream of x-fastest samples, slice by slice, holding one slice of the source at a
/// time. `open` yields the stream positioned at the first voxel; it is called a second time when the sample
/// type is wider than 16 bits, after a first pass that finds the value range of the finite samples for the
/// storage plan and counts the others ([`NonFinite`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn volume_from_stream<R: std::io::Read>(
    path: &Path,
    open: impl Fn() -> Result<R, FormatError>,
    sample: SampleType,
    big_endian: bool,
    dims: [usize; 3],
    rescale: [f64; 2],
    spacing: [f64; 3],
    world_from_voxel: Mat4,
    opts: &ReadOptions,
) -> Result<(Volume, NonFinite), FormatError> {
    let plane = dims[0] * dims[1];
    let mut non_finite = NonFinite {
        total: (plane * dims[2]) as u64,
        ..Default::default()
    };
    let slice_bytes = plane * sample.size();
    let mut buf = vec![0u8; slice_bytes];
    let truncated = |z: usize, e: std::io::Error| FormatError::Truncated {
        path: path.to_path_buf(),
        what: format!("voxel data of slice {z} ({e})"),
        expected: (dims[2] * slice_bytes) as u64,
        actual: (z * slice_bytes) as u64,
    };
    let plan = match sample {
        // Narrow integers keep their values without a range scan (shifted by the type's minimum if signed).
        SampleType::U8 => StoragePlan::for_range(sample, 0.0, 255.0),
        SampleType::I8 => StoragePlan::for_range(sample, -128.0, 127.0),
        SampleType::U16 => StoragePlan::for_range(sample, 0.0, 65535.0),
        SampleType::I16 => StoragePlan::for_range(sample, -32768.0, 32767.0),
        _ => {
            let mut r = open()?;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for z in 0..dims[2] {
                r.read_exact(&mut buf).map_err(|e| truncated(z, e))?;
                for i in 0..plane {
                    let v = sample.get(&buf, i, big_endian);
                    if v.is_finite() {
                        lo = lo.min(v);
                        hi = hi.max(v);
                    } else if v.is_nan() {
                        non_finite.nan += 1;
                    } else if v > 0.0 {
                        non_finite.pos_inf += 1;
                    } else {
                        non_finite.neg_inf += 1;
                    }
                }
            }
            if !(lo.is_finite() && hi.is_finite()) {
                (lo, hi) = (0.0, 0.0);
            }
            StoragePlan::for_range(sample, lo, hi)
        }
    };
    let mut b = BrickedVolumeBuilder::new(dims, opts.limit_bytes)
        .map_err(|e| FormatError::volume(path, e))?;
    let mut r = open()?;
    // Narrow integers with a whole-number shift convert exactly in integer arithmetic (the same values as
    // `plan.store`), without a per-voxel type dispatch and float round trip.
    let shift = (plan.scale == 1.0 && plan.offset.fract() == 0.0).then_some(plan.offset as i32);
    b.fill_slices_in_order(|w| {
        r.read_exact(&mut buf).map_err(|e| truncated(w.z, e))?;
        let rd2 = |c: &[u8]| {
            let a = [c[0], c[1]];
            if big_endian {
                u16::from_be_bytes(a)
            } else {
                u16::from_le_bytes(a)
            }
        };
        match (sample, shift) {
            (SampleType::U8, Some(o)) => {
                for (v, &x) in w.values.iter_mut().zip(&buf) {
                    *v = (x as i32 - o) as u16;
                }
            }
            (SampleType::I8, Some(o)) => {
                for (v, &x) in w.values.iter_mut().zip(&buf) {
                    *v = (x as i8 as i32 - o) as u16;
                }
            }
            (SampleType::U16, Some(o)) => {
                for (v, c) in w.values.iter_mut().zip(buf.chunks_exact(2)) {
                    *v = (rd2(c) as i32 - o) as u16;
                }
            }
            (SampleType::I16, Some(o)) => {
                for (v, c) in w.values.iter_mut().zip(buf.chunks_exact(2)) {
                    *v = (rd2(c) as i16 as i32 - o) as u16;
                }
            }
            _ => {
                for (i, v) in w.values.iter_mut().enumerate() {
                    *v = plan.store(sample.get(&buf, i, big_endian));
                }
            }
        }
        Ok(())
    })?;
    let spacing = opts.spacing.unwrap_or(spacing);
    let vol = Volume::new(
        b.finish(),
        spacing,
        world_from_voxel,
        plan.encoding(rescale[0], rescale[1]),
    )
    .map_err(|e| FormatError::volume(path, e))?;
    Ok((vol, non_finite))
}

/// `world_from_voxel` for axis-aligned LPS geometry with the given spacing and origin.
pub(crate) fn axis_aligned(spacing: [f64; 3], origin: [f64; 3]) -> Mat4 {
    Mat4::from_linear_translation(&brickcast_volume::Mat3::diag(spacing), origin)
}

/// Validates a spacing triple read from a header.
pub(crate) fn check_spacing(
    path: &Path,
    field: &str,
    s: [f64; 3],
) -> Result<[f64; 3], FormatError> {
    if s.iter().any(|v| !v.is_finite() || *v <= 0.0) {
        return Err(FormatError::field(
            path,
            field,
            format!("spacing {s:?} must be finite and > 0"),
        ));
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plans_keep_integers_and_quantize_floats() {
        let p = StoragePlan::for_range(SampleType::I16, -1500.0, 2121.0);
        assert_eq!(p.store(-1500.0), 0);
        assert_eq!(
            p.encoding(1.0, 0.0).to_value(p.store(2121.0) as f64),
            2121.0
        );
        let p = StoragePlan::for_range(SampleType::U16, 0.0, 2979.0);
        assert_eq!(p.store(2979.0), 2979);
        let p = StoragePlan::for_range(SampleType::F32, -1.0, 1.0);
        assert_eq!(p.store(1.0), 65535);
        assert_eq!(p.store(f64::NAN), 0);
        let e = p.encoding(1.0, 0.0);
        assert!((e.to_value(65535.0) - 1.0).abs() < 1e-9);
        // A range wider than f64 can span is still a plan, not a NaN bound.
        let p = StoragePlan::for_range(SampleType::F64, -1e308, 1e308);
        assert_eq!(
            (p.store(-1e308), p.store(0.0), p.store(1e308)),
            (0, 32768, 65535)
        );
    }
}
