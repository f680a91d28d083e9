//! DICOM series: grouping by SeriesInstanceUID, slice sorting by position along the slice normal, geometry from
//! ImageOrientationPatient / ImagePositionPatient, rescale, and resampling of variable slice spacing.

use crate::{FormatError, LoadReport, Progress, ReadOptions, SeriesInfo};
use brickcast_volume::{BrickedVolumeBuilder, Mat3, Mat4, ValueEncoding, Volume};
use dicom_dictionary_std::tags;
use dicom_object::{DefaultDicomObject, OpenFileOptions};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Transfer syntaxes whose pixel data are stored uncompressed.
const NATIVE_TS: &[(&str, bool)] = &[
    ("1.2.840.10008.1.2", false),
    ("1.2.840.10008.1.2.1", false),
    ("1.2.840.10008.1.2.1.99", false),
    ("1.2.840.10008.1.2.2", true),
];
/// SOP classes that never hold a slice of a volume.
const NOT_IMAGE_SOP: &[(&str, &str)] = &[
    ("1.2.840.10008.1.3.10", "DICOMDIR (media storage directory)"),
    ("1.2.840.10008.5.1.4.1.1.7", "secondary capture"),
    ("1.2.840.10008.5.1.4.1.1.88.11", "structured report"),
    ("1.2.840.10008.5.1.4.1.1.88.22", "structured report"),
    ("1.2.840.10008.5.1.4.1.1.88.33", "structured report"),
];

/// Relative tolerance on slice spacing before it counts as variable.
const SPACING_TOLERANCE: f64 = 0.01;
/// Positions closer than this along the normal are duplicates, in mm.
const DUPLICATE_MM: f64 = 1e-3;

/// What pass 1 learns from one file's header.
#[derive(Clone, Debug)]
struct SliceHeader {
    path: PathBuf,
    series_uid: String,
    description: String,
    modality: String,
    rows: usize,
    cols: usize,
    bits_allocated: u16,
    bits_stored: u16,
    signed: bool,
    slope: f64,
    intercept: f64,
    ipp: [f64; 3],
    iop: [f64; 6],
    pixel_spacing: [f64; 2],
    big_endian: bool,
    /// Offset and length of the native PixelData value in the file (from the pre-scan).
    pixel: crate::dicom_guard::PixelSpan,
}

fn trim(s: &str) -> String {
    s.trim_matches(|c: char| c == '\0' || c.is_whitespace())
        .to_string()
}

fn get_str(obj: &DefaultDicomObject, tag: dicom_core::Tag) -> Option<String> {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.to_str().ok())
        .map(|s| trim(&s))
}
fn get_f64s(obj: &DefaultDicomObject, tag: dicom_core::Tag) -> Option<Vec<f64>> {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.to_multi_float64().ok())
}
fn get_u16(obj: &DefaultDicomObject, tag: dicom_core::Tag) -> Option<u16> {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.to_int::<u16>().ok())
}

fn tag_name(tag: dicom_core::Tag) -> String {
    format!("({:04X},{:04X})", tag.group(), tag.element())
}

fn open(
    path: &Path,
    header_only: bool,
) -> Result<(DefaultDicomObject, Option<(u64, u32)>), String> {
    let pixel = crate::dicom_guard::check(path)?;
    let opts = OpenFileOptions::new();
    let opts = if header_only {
        opts.read_until(tags::PIXEL_DATA)
    } else {
        opts
    };
    // A malformed file must never take the process down: a parser panic becomes "not readable".
    let r = std::panic::catch_unwind(|| opts.open_file(path));
    match r {
        Ok(Ok(o)) => Ok((o, pixel)),
        Ok(Err(e)) => Err(format!("not a readable DICOM file: {e}")),
        Err(_) => Err("not a readable DICOM file: the parser failed".into()),
    }
}

/// Pass 1 on one file: either a slice header or the reason to skip it.
fn read_header(path: &Path) -> Result<SliceHeader, String> {
    let (obj, pixel) = open(path, true)?;
    let sop = trim(&obj.meta().media_storage_sop_class_uid);
    if let Some((_, why)) = NOT_IMAGE_SOP.iter().find(|(uid, _)| *uid == sop) {
        return Err(format!("{why}, not a slice"));
    }
    let ts = trim(obj.meta().transfer_syntax());
    let Some(&(_, big_endian)) = NATIVE_TS.iter().find(|(uid, _)| *uid == ts) else {
        return Err(format!("compressed transfer syntax {ts} is not supported (only native uncompressed pixel data)"));
    };
    let rows = get_u16(&obj, tags::ROWS).ok_or("no Rows (0028,0010): not an image")? as usize;
    let cols = get_u16(&obj, tags::COLUMNS).ok_or("no Columns (0028,0011): not an image")? as usize;
    if rows == 0 || cols == 0 {
        return Err("Rows or Columns is zero".into());
    }
    let spp = get_u16(&obj, tags::SAMPLES_PER_PIXEL).unwrap_or(1);
    if spp != 1 {
        return Err(format!("SamplesPerPixel {spp} (colour image), not a slice"));
    }
    if let Some(frames) = get_str(&obj, tags::NUMBER_OF_FRAMES) {
        if frames.parse::<u32>().unwrap_or(1) > 1 {
            return Err(format!(
                "multi-frame image ({frames} frames) is not supported"
            ));
        }
    }
    let bits_allocated =
        get_u16(&obj, tags::BITS_ALLOCATED).ok_or("no BitsAllocated (0028,0100)")?;
    if bits_allocated != 8 && bits_allocated != 16 {
        return Err(format!(
            "BitsAllocated {bits_allocated} is not supported (8 or 16)"
        ));
    }
    let bits_stored = get_u16(&obj, tags::BITS_STORED).unwrap_or(bits_allocated);
    if bits_stored == 0 || bits_stored > bits_allocated {
        return Err(format!(
            "BitsStored {bits_stored} does not fit BitsAllocated {bits_allocated}"
        ));
    }
    let ipp = get_f64s(&obj, tags::IMAGE_POSITION_PATIENT)
        .ok_or("no ImagePositionPatient (0020,0032): not a slice of a volume")?;
    let iop = get_f64s(&obj, tags::IMAGE_ORIENTATION_PATIENT)
        .ok_or("no ImageOrientationPatient (0020,0037): not a slice of a volume")?;
    let ps = get_f64s(&obj, tags::PIXEL_SPACING).ok_or("no PixelSpacing (0028,0030)")?;
    if ipp.len() != 3 || iop.len() != 6 || ps.len() != 2 {
        return Err("ImagePositionPatient, ImageOrientationPatient or PixelSpacing has the wrong number of values".into());
    }
    if ipp.iter().chain(&iop).chain(&ps).any(|v| !v.is_finite()) || ps.iter().any(|v| *v <= 0.0) {
        return Err("geometry tags hold non-finite or non-positive values".into());
    }
    let slope = get_f64s(&obj, tags::RESCALE_SLOPE)
        .and_then(|v| v.first().copied())
        .unwrap_or(1.0);
    let intercept = get_f64s(&obj, tags::RESCALE_INTERCEPT)
        .and_then(|v| v.first().copied())
        .unwrap_or(0.0);
    if !slope.is_finite() || slope == 0.0 || !intercept.is_finite() {
        return Err(format!(
            "RescaleSlope {slope} / RescaleIntercept {intercept} are not usable"
        ));
    }
    Ok(SliceHeader {
        path: path.to_path_buf(),
        series_uid: get_str(&obj, tags::SERIES_INSTANCE_UID).unwrap_or_default(),
        description: get_str(&obj, tags::SERIES_DESCRIPTION).unwrap_or_default(),
        modality: get_str(&obj, tags::MODALITY).unwrap_or_default(),
        rows,
        cols,
        bits_allocated,
        bits_stored,
        signed: get_u16(&obj, tags::PIXEL_REPRESENTATION).unwrap_or(0) == 1,
        slope,
        intercept,
        ipp: [ipp[0], ipp[1], ipp[2]],
        iop: [iop[0], iop[1], iop[2], iop[3], iop[4], iop[5]],
        pixel_spacing: [ps[0], ps[1]],
        big_endian,
        pixel,
    })
}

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

/// Converts one slice's pixel data to stored values. The value is read straight from its offset found by the
/// pre-scan; only files without one (deflated data sets) go through a full parse.
fn decode_pixels(h: &SliceHeader, offset: i64, out: &mut [u16]) -> Result<(), FormatError> {
    let field = tag_name(tags::PIXEL_DATA);
    let bytes: Vec<u8> = match h.pixel {
        Some((at, len)) => {
            use std::io::{Read, Seek, SeekFrom};
            let mut f = std::fs::File::open(&h.path).map_err(|e| FormatError::io(&h.path, e))?;
            f.seek(SeekFrom::Start(at))
                .map_err(|e| FormatError::io(&h.path, e))?;
            let mut v = Vec::with_capacity(len as usize);
            f.take(len as u64)
                .read_to_end(&mut v)
                .map_err(|e| FormatError::io(&h.path, e))?;
            v
        }
        None => {
            let (obj, _) =
                open(&h.path, false).map_err(|r| FormatError::field(&h.path, "file", r))?;
            let el = obj
                .element(tags::PIXEL_DATA)
                .map_err(|_| FormatError::field(&h.path, &field, "missing"))?;
            let b = el.to_bytes().map_err(|e| {
                FormatError::field(&h.path, &field, format!("not native pixel data: {e}"))
            })?;
            b.into_owned()
        }
    };
    let n = h.rows * h.cols;
    let bpp = (h.bits_allocated / 8) as usize;
    if bytes.len() < n * bpp {
        return Err(FormatError::Truncated {
            path: h.path.clone(),
            what: format!("PixelData {field}"),
            expected: (n * bpp) as u64,
            actual: bytes.len() as u64,
        });
    }
    let bs = h.bits_stored as u32;
    debug_assert!((1..=16).contains(&bs));
    let s16 = 16 - bs;
    let mask = (0xffffu32 >> s16) as u16;
    let shift = offset as i32;
    // Unsigned: keep the stored bits. Signed: sign-extend from BitsStored, then shift by 2^(BitsStored−1),
    // which lands exactly in [0, 2^BitsStored).
    let unsigned = |raw: u16| raw & mask;
    let signed = |raw: u16| ((((raw << s16) as i16) >> s16) as i32 + shift) as u16;
    let out = &mut out[..n];
    let words = |big: bool| {
        bytes[..2 * n].chunks_exact(2).map(move |c| {
            if big {
                u16::from_be_bytes([c[0], c[1]])
            } else {
                u16::from_le_bytes([c[0], c[1]])
            }
        })
    };
    match (bpp, h.signed) {
        (1, false) => out
            .iter_mut()
            .zip(&bytes[..n])
            .for_each(|(o, &b)| *o = unsigned(b as u16)),
        (1, true) => out
            .iter_mut()
            .zip(&bytes[..n])
            .for_each(|(o, &b)| *o = signed(b as u16)),
        (_, false) => out
            .iter_mut()
            .zip(words(h.big_endian))
            .for_each(|(o, w)| *o = unsigned(w)),
        (_, true) => out
            .iter_mut()
            .zip(words(h.big_endian))
            .for_each(|(o, w)| *o = signed(w)),
    }
    Ok(())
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
        if let Err(reason) = read_header(&wanted) {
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
    let headers: Vec<Result<SliceHeader, (PathBuf, String)>> = files
        .par_iter()
        .map(|p| {
            let size = std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
            if size > opts.limit_bytes {
                return Err((
                    p.clone(),
                    format!("{size} bytes, over the allocation limit"),
                ));
            }
            read_header(p).map_err(|r| (p.clone(), r))
        })
        .collect();
    let mut report = LoadReport {
        format: "dicom".into(),
        ..Default::default()
    };
    let mut by_series: BTreeMap<String, Vec<SliceHeader>> = BTreeMap::new();
    for h in headers {
        match h {
            Ok(h) => by_series.entry(h.series_uid.clone()).or_default().push(h),
            Err(s) => report.files_skipped.push(s),
        }
    }
    // Split each series by slice size; the size with the most slices is the volume, the others are skipped.
    let mut series: Vec<(SeriesInfo, Vec<SliceHeader>)> = Vec::new();
    for (uid, slices) in by_series {
        let mut by_size: BTreeMap<(usize, usize), Vec<SliceHeader>> = BTreeMap::new();
        for s in slices {
            by_size.entry((s.cols, s.rows)).or_default().push(s);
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
                        s.path,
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
            .position(|s| s.1.iter().any(|h| &h.path == f))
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
                s.path.clone(),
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
                path: s.path.clone(),
                reason: format!(
                    "ImageOrientationPatient {:?} differs from {:?} in {}",
                    s.iop,
                    first.iop,
                    first.path.display()
                ),
            });
        }
        if (s.bits_allocated, s.bits_stored, s.signed)
            != (first.bits_allocated, first.bits_stored, first.signed)
        {
            return Err(FormatError::Inconsistent {
                path: s.path.clone(),
                reason: "BitsAllocated / BitsStored / PixelRepresentation differ between slices"
                    .into(),
            });
        }
        if (s.slope - first.slope).abs() > 1e-9 || (s.intercept - first.intercept).abs() > 1e-9 {
            return Err(FormatError::Unsupported {
                path: s.path.clone(),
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
                path: s.path.clone(),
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
            &first.path,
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
        if let Some(last) = kept.last() {
            if (dot(s.ipp, normal) - dot(last.ipp, normal)).abs() < DUPLICATE_MM {
                dups += 1;
                report.files_skipped.push((
                    s.path,
                    format!(
                        "duplicate slice position {:.3} mm (same as {})",
                        dot(last.ipp, normal),
                        last.path.display()
                    ),
                ));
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
    let dims = [first.cols, first.rows, nz];
    // Signed data are shifted so that stored values are non-negative.
    let offset: i64 = if first.signed {
        1i64 << (first.bits_stored - 1)
    } else {
        0
    };
    let encoding = ValueEncoding {
        slope: first.slope,
        intercept: first.intercept - offset as f64 * first.slope,
    };
    let mut builder = BrickedVolumeBuilder::new(dims, opts.limit_bytes)
        .map_err(|e| FormatError::volume(dirpath, e))?;
    let done = AtomicU64::new(0);
    let plane = dims[0] * dims[1];
    match uniform {
        None => builder.fill_slices(|w| {
            decode_pixels(&slices[w.z], offset, w.values)?;
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, nz as u64);
            Ok::<(), FormatError>(())
        })?,
        Some(_) => {
            // Variable spacing: decode every slice, then interpolate linearly along the normal.
            let decoded: Vec<Vec<u16>> = slices
                .par_iter()
                .map(|s| {
                    let mut v = vec![0u16; plane];
                    decode_pixels(s, offset, &mut v)?;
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
        if first.signed { "i" } else { "u" },
        first.bits_allocated
    );
    report.rescale = [first.slope, first.intercept];
    report.files_read = n;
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
