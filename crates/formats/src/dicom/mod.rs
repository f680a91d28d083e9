//! DICOM series: grouping by SeriesInstanceUID, slice sorting by position along the slice normal, geometry from
//! ImageOrientationPatient / ImagePositionPatient, rescale, and resampling of variable slice spacing.

mod codec;
mod guard;
mod header;
mod syntax;

pub use syntax::TransferSyntax;

use crate::convert::{SampleType, StoragePlan};
use crate::{FormatError, LoadReport, Progress, ReadOptions, SeriesInfo};
use brickcast_volume::{BrickedVolumeBuilder, Mat3, Mat4, ValueEncoding, Volume};
use dicom_dictionary_std::tags;
use guard::PixelData;
use header::{open, read_file, tag_name, FileInfo, SliceHeader};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use syntax::Encoding;

/// Relative tolerance on slice spacing before it counts as variable.
const SPACING_TOLERANCE: f64 = 0.01;
/// Positions closer than this along the normal are duplicates, in mm.
const DUPLICATE_MM: f64 = 1e-3;

fn collect_files(dir: &Path, out: &mut Vec<PathBuf>, depth: usize) -> Result<(), FormatError> {
    if depth > 32 {
        return Ok(());
    }
    let rd = std::fs::read_dir(dir).map_err(|e| FormatError::io(dir, e))?;
    for entry in rd {
        let entry = entry.map_err(|e| FormatError::io(dir, e))?;
        let ft = entry
            .file_type()
            .map_err(|e| FormatError::io(&entry.path(), e))?;
        if ft.is_dir() {
            collect_files(&entry.path(), out, depth + 1)?;
        } else if ft.is_file() {
            out.push(entry.path());
        }
    }
    Ok(())
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// How a slice's samples become stored values.
#[derive(Clone, Copy, Debug)]
enum Conv {
    /// 8- and 16-bit samples: the stored bits, signed ones shifted up by this (2^(BitsStored−1)).
    Shift(i64),
    /// 32-bit samples: quantized into 16 bits by the series' value range.
    Plan(StoragePlan),
}

/// Reads frame `h.frame`'s samples into `bytes` as the file stores them uncompressed (decoding encapsulated
/// frames); returns whether they are big endian.
fn frame_bytes(h: &SliceHeader, bytes: &mut Vec<u8>) -> Result<bool, FormatError> {
    use std::io::{Read, Seek, SeekFrom};
    let f = &h.file;
    let field = || format!("{} frame {}", tag_name(tags::PIXEL_DATA), h.frame);
    let fb = f.frame_bytes();
    let open_file = || std::fs::File::open(&f.path).map_err(|e| FormatError::io(&f.path, e));
    let read = |file: &mut std::fs::File, at: u64, len: usize, into: &mut Vec<u8>| {
        file.seek(SeekFrom::Start(at))
            .map_err(|e| FormatError::io(&f.path, e))?;
        let start = into.len();
        into.reserve(len);
        file.take(len as u64)
            .read_to_end(into)
            .map_err(|e| FormatError::io(&f.path, e))?;
        if into.len() - start < len {
            return Err(FormatError::Truncated {
                path: f.path.clone(),
                what: field(),
                expected: len as u64,
                actual: (into.len() - start) as u64,
            });
        }
        Ok(())
    };
    bytes.clear();
    match (&f.pixel, f.encoding) {
        (Some(PixelData::Native { at, .. }), Encoding::Native { big_endian }) => {
            read(&mut open_file()?, at + (h.frame * fb) as u64, fb, bytes)?;
            Ok(big_endian)
        }
        (Some(PixelData::Encapsulated { fragments, .. }), Encoding::Encapsulated(codec)) => {
            let (mut file, mut stream) = (open_file()?, Vec::new());
            for &(at, len) in &fragments[f.frame_fragments[h.frame].clone()] {
                read(&mut file, at, len as usize, &mut stream)?;
            }
            let spec = codec::FrameSpec {
                rows: f.rows,
                cols: f.cols,
                bits_allocated: f.bits_allocated,
            };
            // A decoder that panics on a malformed codestream refuses the frame instead of ending the process.
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                codec::decode(codec, &stream, &spec, bytes)
            }))
            .unwrap_or_else(|_| Err("the decoder failed on this codestream".into()));
            r.map_err(|e| {
                FormatError::field(
                    &f.path,
                    field(),
                    format!("{} ({}): {e}", f.ts.name, f.ts.uid),
                )
            })?;
            Ok(false)
        }
        _ => {
            // A deflated data set: dicom-rs inflates the whole file.
            let (obj, ..) =
                open(&f.path, false).map_err(|r| FormatError::field(&f.path, "file", r))?;
            let el = obj
                .element(tags::PIXEL_DATA)
                .map_err(|_| FormatError::field(&f.path, field(), "missing"))?;
            let b = el.to_bytes().map_err(|e| {
                FormatError::field(&f.path, field(), format!("not native pixel data: {e}"))
            })?;
            if b.len() < fb {
                return Err(FormatError::Truncated {
                    path: f.path.clone(),
                    what: field(),
                    expected: fb as u64,
                    actual: b.len() as u64,
                });
            }
            bytes.extend_from_slice(&b[..fb]);
            Ok(false)
        }
    }
}

/// The sample type of a 32-bit series.
fn wide_sample(f: &FileInfo) -> SampleType {
    if f.signed {
        SampleType::I32
    } else {
        SampleType::U32
    }
}

/// Converts one slice's pixel data to stored values.
fn decode_pixels(h: &SliceHeader, conv: Conv, out: &mut [u16]) -> Result<(), FormatError> {
    let mut bytes = Vec::new();
    let big = frame_bytes(h, &mut bytes)?;
    let f = &h.file;
    let n = f.rows * f.cols;
    debug_assert_eq!(bytes.len(), f.frame_bytes());
    let out = &mut out[..n];
    let shift = match conv {
        Conv::Plan(plan) => {
            let t = wide_sample(f);
            for (i, o) in out.iter_mut().enumerate() {
                *o = plan.store(t.get(&bytes, i, big));
            }
            return Ok(());
        }
        Conv::Shift(s) => s as i32,
    };
    let bs = f.bits_stored as u32;
    debug_assert!((1..=16).contains(&bs));
    let s16 = 16 - bs;
    let mask = (0xffffu32 >> s16) as u16;
    // Unsigned: keep the stored bits. Signed: sign-extend from BitsStored, then shift by 2^(BitsStored−1),
    // which lands exactly in [0, 2^BitsStored).
    let unsigned = |raw: u16| raw & mask;
    let signed = |raw: u16| ((((raw << s16) as i16) >> s16) as i32 + shift) as u16;
    let words = |big: bool| {
        bytes[..2 * n].chunks_exact(2).map(move |c| {
            if big {
                u16::from_be_bytes([c[0], c[1]])
            } else {
                u16::from_le_bytes([c[0], c[1]])
            }
        })
    };
    match (f.bits_allocated, f.signed) {
        (8, false) => out
            .iter_mut()
            .zip(&bytes[..n])
            .for_each(|(o, &b)| *o = unsigned(b as u16)),
        (8, true) => out
            .iter_mut()
            .zip(&bytes[..n])
            .for_each(|(o, &b)| *o = signed(b as u16)),
        (_, false) => out
            .iter_mut()
            .zip(words(big))
            .for_each(|(o, w)| *o = unsigned(w)),
        (_, true) => out
            .iter_mut()
            .zip(words(big))
            .for_each(|(o, w)| *o = signed(w)),
    }
    Ok(())
}

/// The range of a 32-bit series' samples and the greatest common divisor of their distances from its
/// minimum, in one decoding pass (the second stores them).
fn wide_range(slices: &[SliceHeader]) -> Result<(f64, f64, u64), FormatError> {
    fn gcd(mut a: u64, mut b: u64) -> u64 {
        while b != 0 {
            (a, b) = (b, a % b);
        }
        a
    }
    // Per slice: its minimum, maximum and the divisor of its distances from its own minimum; two slices' samples
    // then lie on the grid of gcd(g_a, g_b, |lo_a − lo_b|) from either minimum.
    let (lo, hi, g) = slices
        .par_iter()
        .map(|h| {
            let mut bytes = Vec::new();
            let big = frame_bytes(h, &mut bytes)?;
            let t = wide_sample(&h.file);
            let v: Vec<i64> = (0..h.file.rows * h.file.cols)
                .map(|i| t.get(&bytes, i, big) as i64)
                .collect();
            let lo = v.iter().copied().min().unwrap_or(0);
            let hi = v.iter().copied().max().unwrap_or(0);
            Ok((lo, hi, v.iter().fold(0, |g, &x| gcd(g, x.abs_diff(lo)))))
        })
        .try_reduce(
            || (i64::MAX, i64::MIN, 0),
            |a, b| {
                if a.0 > a.1 {
                    return Ok(b);
                }
                if b.0 > b.1 {
                    return Ok(a);
                }
                Ok((
                    a.0.min(b.0),
                    a.1.max(b.1),
                    gcd(gcd(a.2, b.2), a.0.abs_diff(b.0)),
                ))
            },
        )?;
    Ok((lo as f64, hi as f64, g))
}

pub(crate) fn load(
    input: &Path,
    opts: &ReadOptions,
    progress: Progress<'_>,
) -> Result<(Volume, LoadReport), FormatError> {
    let (dir, wanted_file) = if input.is_dir() {
        (input.to_path_buf(), None)
    } else {
        // A bare file name (`000001.dcm`) has the empty path as its parent: the folder is the current one.
        let dir = match input.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        // Named as the folder listing names it, so that it is found among the listed files.
        let wanted = input
            .file_name()
            .map_or_else(|| input.to_path_buf(), |n| dir.join(n));
        // A file that is not a DICOM slice is refused by its own reason, before its folder is searched.
        if let Err(reason) = read_file(&wanted) {
            let reason = if reason.starts_with("not a DICOM file") {
                format!(
                    "not a scan brickcast reads: no known extension (.nii, .nii.gz, .nrrd, .nhdr, .mha, .mhd; \
                     raw data needs --raw-dims) and {reason}"
                )
            } else {
                reason
            };
            return Err(FormatError::NoVolume {
                path: input.into(),
                reason,
            });
        }
        (dir, Some(wanted))
    };
    let mut files = Vec::new();
    if wanted_file.is_some() {
        for e in std::fs::read_dir(&dir)
            .map_err(|e| FormatError::io(&dir, e))?
            .flatten()
        {
            if e.file_type().map(|t| t.is_file()).unwrap_or(false) {
                files.push(e.path());
            }
        }
    } else {
        collect_files(&dir, &mut files, 0)?;
    }
    files.sort();
    if files.is_empty() {
        return Err(FormatError::NoVolume {
            path: input.into(),
            reason: "the folder holds no files".into(),
        });
    }
    // Pass 1: headers only, in parallel.
    let headers: Vec<Result<Vec<SliceHeader>, (PathBuf, String)>> = files
        .par_iter()
        .map(|p| {
            let size = std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
            if size > opts.limit_bytes {
                return Err((
                    p.clone(),
                    format!("{size} bytes, over the allocation limit"),
                ));
            }
            read_file(p).map_err(|r| (p.clone(), r))
        })
        .collect();
    let mut report = LoadReport {
        format: "dicom".into(),
        ..Default::default()
    };
    let mut by_series: BTreeMap<String, Vec<SliceHeader>> = BTreeMap::new();
    for h in headers {
        match h {
            Ok(frames) => {
                for h in frames {
                    by_series.entry(h.series_uid.clone()).or_default().push(h);
                }
            }
            Err(s) => report.files_skipped.push(s),
        }
    }
    // Split each series by slice size; the size with the most slices is the volume, the others are skipped.
    let mut series: Vec<(SeriesInfo, Vec<SliceHeader>)> = Vec::new();
    for (uid, slices) in by_series {
        let mut by_size: BTreeMap<(usize, usize), Vec<SliceHeader>> = BTreeMap::new();
        for s in slices {
            by_size
                .entry((s.file.cols, s.file.rows))
                .or_default()
                .push(s);
        }
        let best = by_size
            .iter()
            .max_by_key(|(_, v)| v.len())
            .map(|(k, _)| *k)
            .expect("non-empty series");
        let mut main = Vec::new();
        for (size, v) in by_size {
            if size == best {
                main = v;
            } else {
                for s in v {
                    report.files_skipped.push((
                        s.path().to_path_buf(),
                        format!(
                            "{}x{} slice in a series of {}x{} slices (scout or localizer)",
                            size.0, size.1, best.0, best.1
                        ),
                    ));
                }
            }
        }
        let info = SeriesInfo {
            uid,
            description: main[0].description.clone(),
            slices: main.len(),
            size: [best.0, best.1],
        };
        series.push((info, main));
    }
    series.sort_by(|a, b| b.0.slices.cmp(&a.0.slices).then(a.0.uid.cmp(&b.0.uid)));
    report.series = series.iter().map(|s| s.0.clone()).collect();
    if series.is_empty() {
        let why = report
            .files_skipped
            .first()
            .map(|(p, r)| format!("{}: {r}", p.display()))
            .unwrap_or_default();
        return Err(FormatError::NoVolume {
            path: input.into(),
            reason: format!(
                "no DICOM image slices among {} files (first: {why})",
                files.len()
            ),
        });
    }
    let chosen = match (opts.series, &wanted_file) {
        (Some(n), _) => {
            if n >= series.len() {
                return Err(FormatError::field(
                    input,
                    "--series",
                    format!("{n} is out of range: {} series found", series.len()),
                ));
            }
            n
        }
        (None, Some(f)) => series
            .iter()
            .position(|s| s.1.iter().any(|h| h.path() == f))
            .ok_or_else(|| FormatError::NoVolume {
                path: f.clone(),
                reason: report
                    .files_skipped
                    .iter()
                    .find(|(p, _)| p == f)
                    .map(|(_, r)| r.clone())
                    .unwrap_or_else(|| "not a slice".into()),
            })?,
        (None, None) => 0,
    };
    report.chosen_series = Some(chosen);
    let (_, mut slices) = series.swap_remove(chosen);
    for (i, (info, other)) in series.iter().enumerate() {
        let _ = i;
        for s in other {
            report.files_skipped.push((
                s.path().to_path_buf(),
                format!("belongs to another series ({})", info.uid),
            ));
        }
    }
    let first = slices[0].clone();
    let dirpath = dir.as_path();
    // Consistency of everything that defines the volume.
    for s in &slices {
        if s.iop
            .iter()
            .zip(&first.iop)
            .any(|(a, b)| (a - b).abs() > 1e-3)
        {
            return Err(FormatError::Inconsistent {
                path: s.path().to_path_buf(),
                reason: format!(
                    "ImageOrientationPatient {:?} differs from {:?} in {}",
                    s.iop,
                    first.iop,
                    first.name()
                ),
            });
        }
        if (s.file.bits_allocated, s.file.bits_stored, s.file.signed)
            != (
                first.file.bits_allocated,
                first.file.bits_stored,
                first.file.signed,
            )
        {
            return Err(FormatError::Inconsistent {
                path: s.path().to_path_buf(),
                reason: "BitsAllocated / BitsStored / PixelRepresentation differ between slices"
                    .into(),
            });
        }
        if (s.slope - first.slope).abs() > 1e-9 || (s.intercept - first.intercept).abs() > 1e-9 {
            return Err(FormatError::Unsupported {
                path: s.path().to_path_buf(),
                what: format!(
                    "RescaleSlope/Intercept varying between slices ({}/{} vs {}/{})",
                    s.slope, s.intercept, first.slope, first.intercept
                ),
            });
        }
        if s.pixel_spacing
            .iter()
            .zip(&first.pixel_spacing)
            .any(|(a, b)| (a - b).abs() > 1e-4)
        {
            return Err(FormatError::Inconsistent {
                path: s.path().to_path_buf(),
                reason: "PixelSpacing differs between slices".into(),
            });
        }
    }
    let row_dir = [first.iop[0], first.iop[1], first.iop[2]];
    let col_dir = [first.iop[3], first.iop[4], first.iop[5]];
    let normal = cross(row_dir, col_dir);
    let nlen = dot(normal, normal).sqrt();
    if nlen.is_nan() || nlen <= 0.5 {
        return Err(FormatError::field(
            first.path(),
            tag_name(tags::IMAGE_ORIENTATION_PATIENT),
            format!("{:?} is not two orthonormal directions", first.iop),
        ));
    }
    let normal = normal.map(|c| c / nlen);
    // Sort by position along the normal, never by file name.
    slices.sort_by(|a, b| dot(a.ipp, normal).total_cmp(&dot(b.ipp, normal)));
    let mut kept: Vec<SliceHeader> = Vec::with_capacity(slices.len());
    let mut dups = 0;
    for s in slices {
        if let Some(last) = kept.last_mut() {
            if (dot(s.ipp, normal) - dot(last.ipp, normal)).abs() < DUPLICATE_MM {
                dups += 1;
                // Of two slices at one position, the file the user named is the one kept.
                let (keep, drop) = if wanted_file.as_deref() == Some(s.path()) {
                    (s, last.clone())
                } else {
                    (last.clone(), s)
                };
                report.files_skipped.push((
                    drop.path().to_path_buf(),
                    format!(
                        "duplicate slice position {:.3} mm (same as {})",
                        dot(keep.ipp, normal),
                        keep.name()
                    ),
                ));
                *last = keep;
                continue;
            }
        }
        kept.push(s);
    }
    if dups > 0 {
        report
            .notes
            .push(format!("{dups} duplicate slice position(s) dropped"));
    }
    let slices = kept;
    let n = slices.len();
    let pos: Vec<f64> = slices.iter().map(|s| dot(s.ipp, normal)).collect();
    let mut gaps: Vec<f64> = pos.windows(2).map(|w| w[1] - w[0]).collect();
    let uniform = if n >= 2 {
        let mut sorted = gaps.clone();
        sorted.sort_by(f64::total_cmp);
        // The median of an even count is the mean of the two middle gaps (the upper one alone, 93 of the
        // gaps 4 and 93 mm, would fold three slices spanning 97 mm into two).
        let m = sorted.len();
        let median = if m % 2 == 1 {
            sorted[m / 2]
        } else {
            0.5 * (sorted[m / 2 - 1] + sorted[m / 2])
        };
        let variable = gaps
            .iter()
            .any(|g| (g - median).abs() > SPACING_TOLERANCE * median);
        if variable {
            let min = sorted[0];
            let max = sorted[sorted.len() - 1];
            let missing: Vec<usize> = gaps
                .iter()
                .enumerate()
                .filter(|(_, g)| {
                    **g > 1.5 * median && ((*g / median).round() - *g / median).abs() < 0.1
                })
                .map(|(i, _)| i)
                .collect();
            let what = if !missing.is_empty() {
                format!(
                    "missing slice(s): gap after slice {} ({} mm, median spacing {median:.3} mm)",
                    missing
                        .iter()
                        .map(|i| i.to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                    gaps[missing[0]]
                )
            } else {
                format!("variable slice spacing {min:.3}..{max:.3} mm (median {median:.3} mm)")
            };
            if !opts.resample {
                return Err(FormatError::Inconsistent {
                    path: dirpath.into(),
                    reason: format!("{what}; --no-resample forbids resampling"),
                });
            }
            // The grid runs from the first slice to the last: as many steps of about the median as fit.
            let extent = pos[n - 1] - pos[0];
            let nz = ((extent / median).round() as usize + 1).max(2);
            report.notes.push(format!(
                "{what}: resampled onto a uniform grid of {nz} slices {:.3} mm apart",
                extent / (nz - 1) as f64
            ));
            Some(nz)
        } else {
            None
        }
    } else {
        gaps.push(1.0);
        None
    };
    let in_plane = [first.pixel_spacing[1], first.pixel_spacing[0]];
    let (nz, step_vec) = match uniform {
        None if n >= 2 => (
            n,
            sub(slices[n - 1].ipp, slices[0].ipp).map(|c| c / (n - 1) as f64),
        ),
        None => (1, normal.map(|c| c * first.pixel_spacing[0])),
        Some(nz) => (
            nz,
            sub(slices[n - 1].ipp, slices[0].ipp).map(|c| c / (nz - 1) as f64),
        ),
    };
    let dims = [first.file.cols, first.file.rows, nz];
    // Signed data are shifted so that stored values are non-negative; 32-bit data are quantized by their range.
    let (conv, encoding) = if first.file.bits_allocated == 32 {
        let (lo, hi, g) = wide_range(&slices)?;
        let plan = if g > 1 && (hi - lo) / g as f64 <= 65535.0 {
            // Values on a coarser grid (a dose grid of whole mGy in µGy units): stored exactly, in its steps.
            StoragePlan {
                offset: lo,
                scale: 1.0 / g as f64,
                top: (hi - lo) / g as f64,
            }
        } else {
            StoragePlan::for_range(wide_sample(&first.file), lo, hi)
        };
        if plan.scale != 1.0 && g as f64 * plan.scale != 1.0 {
            report.notes.push(format!(
                "32-bit values {lo}..{hi} quantized to 16 bits (steps of {:.6} data units)",
                first.slope / plan.scale
            ));
        }
        (
            Conv::Plan(plan),
            plan.encoding(first.slope, first.intercept),
        )
    } else {
        let offset: i64 = if first.file.signed {
            1i64 << (first.file.bits_stored - 1)
        } else {
            0
        };
        let encoding = ValueEncoding {
            slope: first.slope,
            intercept: first.intercept - offset as f64 * first.slope,
        };
        (Conv::Shift(offset), encoding)
    };
    let mut builder = BrickedVolumeBuilder::new(dims, opts.limit_bytes)
        .map_err(|e| FormatError::volume(dirpath, e))?;
    let done = AtomicU64::new(0);
    let plane = dims[0] * dims[1];
    match uniform {
        None => builder.fill_slices(|w| {
            decode_pixels(&slices[w.z], conv, w.values)?;
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, nz as u64);
            Ok::<(), FormatError>(())
        })?,
        Some(_) => {
            // Variable spacing: decode every slice, then interpolate linearly along the normal.
            let decoded: Vec<Vec<u16>> = slices
                .par_iter()
                .map(|s| {
                    let mut v = vec![0u16; plane];
                    decode_pixels(s, conv, &mut v)?;
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1, n as u64);
                    Ok(v)
                })
                .collect::<Result<_, FormatError>>()?;
            let p0 = pos[0];
            let dz = (pos[n - 1] - p0) / (nz - 1) as f64;
            builder.fill_slices::<FormatError, _>(|w| {
                let target = p0 + w.z as f64 * dz;
                let hi = pos.partition_point(|p| *p < target).clamp(1, n - 1);
                let t = ((target - pos[hi - 1]) / (pos[hi] - pos[hi - 1])).clamp(0.0, 1.0);
                let (a, b) = (&decoded[hi - 1], &decoded[hi]);
                for (i, o) in w.values.iter_mut().enumerate() {
                    *o = (a[i] as f64 + (b[i] as f64 - a[i] as f64) * t).round() as u16;
                }
                Ok(())
            })?;
        }
    }
    let linear = Mat3::from_cols([
        row_dir.map(|c| c * in_plane[0]),
        col_dir.map(|c| c * in_plane[1]),
        step_vec,
    ]);
    let wfv = Mat4::from_linear_translation(&linear, slices[0].ipp);
    let zlen = dot(step_vec, step_vec).sqrt();
    let spacing = opts.spacing.unwrap_or([in_plane[0], in_plane[1], zlen]);
    let mut vol = Volume::new(builder.finish(), spacing, wfv, encoding)
        .map_err(|e| FormatError::volume(dirpath, e))?;
    vol.metadata.modality = Some(first.modality.clone()).filter(|m| !m.is_empty());
    vol.metadata.description = Some(first.description.clone()).filter(|m| !m.is_empty());
    report.dtype = format!(
        "{}{}",
        if first.file.signed { "i" } else { "u" },
        first.file.bits_allocated
    );
    report.rescale = [first.slope, first.intercept];
    let mut files_read: Vec<&Path> = slices.iter().map(|s| s.path()).collect();
    files_read.sort();
    files_read.dedup();
    report.files_read = files_read.len();
    let ts = &slices[0].file.ts;
    report.transfer_syntax = Some(ts.clone());
    if slices.iter().any(|s| s.file.ts != *ts) {
        report.notes.push(format!(
            "the slices use more than one transfer syntax (the first: {} {})",
            ts.uid, ts.name
        ));
    }
    let tilt = (dot(step_vec.map(|c| c / zlen), normal))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    if tilt > 0.5 {
        report.notes.push(format!(
            "gantry tilt {tilt:.1}°: world_from_voxel is sheared"
        ));
    }
    Ok((vol, report))
}
