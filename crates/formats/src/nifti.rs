//! NIfTI-1 (`.nii`, `.nii.gz`) and NIfTI-2 single-file images.
//!
//! World coordinates in NIfTI are RAS; brickcast's patient space is LPS (as DICOM), so x and y are negated.
//! The sform is used when `sform_code > 0`, else the qform when `qform_code > 0`, else the pixdim scaling.

use crate::convert::{check_spacing, volume_from_stream, SampleType};
use crate::util::is_gzip;
use crate::{FormatError, LoadReport, ReadOptions};
use brickcast_volume::{Mat3, Mat4, Volume};
use std::io::Read;
use std::path::Path;

struct Header {
    dims: [usize; 3],
    sample: SampleType,
    big_endian: bool,
    pixdim: [f64; 4],
    vox_offset: usize,
    slope: f64,
    inter: f64,
    qform_code: i32,
    sform_code: i32,
    quat: [f64; 3],
    qoffset: [f64; 3],
    srow: [[f64; 4]; 3],
}

fn rd_i16(b: &[u8], o: usize, be: bool) -> i16 {
    let a = [b[o], b[o + 1]];
    if be {
        i16::from_be_bytes(a)
    } else {
        i16::from_le_bytes(a)
    }
}
fn rd_i32(b: &[u8], o: usize, be: bool) -> i32 {
    let a = [b[o], b[o + 1], b[o + 2], b[o + 3]];
    if be {
        i32::from_be_bytes(a)
    } else {
        i32::from_le_bytes(a)
    }
}
fn rd_i64(b: &[u8], o: usize, be: bool) -> i64 {
    let a: [u8; 8] = b[o..o + 8].try_into().expect("8 bytes");
    if be {
        i64::from_be_bytes(a)
    } else {
        i64::from_le_bytes(a)
    }
}
fn rd_f32(b: &[u8], o: usize, be: bool) -> f64 {
    let a = [b[o], b[o + 1], b[o + 2], b[o + 3]];
    (if be {
        f32::from_be_bytes(a)
    } else {
        f32::from_le_bytes(a)
    }) as f64
}
fn rd_f64(b: &[u8], o: usize, be: bool) -> f64 {
    let a: [u8; 8] = b[o..o + 8].try_into().expect("8 bytes");
    if be {
        f64::from_be_bytes(a)
    } else {
        f64::from_le_bytes(a)
    }
}

fn sample_type(path: &Path, code: i32) -> Result<SampleType, FormatError> {
    Ok(match code {
        2 => SampleType::U8,
        4 => SampleType::I16,
        8 => SampleType::I32,
        16 => SampleType::F32,
        64 => SampleType::F64,
        256 => SampleType::I8,
        512 => SampleType::U16,
        768 => SampleType::U32,
        _ => {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: format!("NIfTI datatype {code}"),
            })
        }
    })
}

fn dims_from(path: &Path, raw: &[i64]) -> Result<[usize; 3], FormatError> {
    let ndim = raw[0];
    if !(1..=7).contains(&ndim) {
        return Err(FormatError::field(
            path,
            "dim[0]",
            format!("{ndim} is not in 1..=7"),
        ));
    }
    let mut d = [1usize; 3];
    for i in 1..=ndim as usize {
        let v = raw[i];
        if v < 1 {
            return Err(FormatError::field(
                path,
                format!("dim[{i}]"),
                format!("{v} must be ≥ 1"),
            ));
        }
        if i <= 3 {
            d[i - 1] = usize::try_from(v)
                .map_err(|_| FormatError::field(path, format!("dim[{i}]"), "too large"))?;
        } else if v != 1 {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: format!("NIfTI dim[{i}] = {v} (only 3D volumes)"),
            });
        }
    }
    Ok(d)
}

fn parse_header(path: &Path, b: &[u8]) -> Result<Header, FormatError> {
    let too_short = |n: usize| FormatError::Truncated {
        path: path.into(),
        what: "NIfTI header".into(),
        expected: n as u64,
        actual: b.len() as u64,
    };
    if b.len() < 348 {
        return Err(too_short(348));
    }
    let le = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    let be = i32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    let (v2, big) = match (le, be) {
        (348, _) => (false, false),
        (_, 348) => (false, true),
        (540, _) => (true, false),
        (_, 540) => (true, true),
        _ => {
            return Err(FormatError::field(
                path,
                "sizeof_hdr",
                format!("{le} is neither 348 (NIfTI-1) nor 540 (NIfTI-2)"),
            ))
        }
    };
    if !v2 {
        let magic = &b[344..348];
        if magic != b"n+1\0" && magic != b"ni1\0" {
            return Err(FormatError::field(
                path,
                "magic",
                format!("{magic:?} is not n+1"),
            ));
        }
        if magic == b"ni1\0" {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: "two-file NIfTI (.hdr/.img)".into(),
            });
        }
        let raw: Vec<i64> = (0..8).map(|i| rd_i16(b, 40 + 2 * i, big) as i64).collect();
        let datatype = rd_i16(b, 70, big) as i32;
        let pixdim = [
            rd_f32(b, 76, big),
            rd_f32(b, 80, big),
            rd_f32(b, 84, big),
            rd_f32(b, 88, big),
        ];
        let vox = rd_f32(b, 108, big);
        if !vox.is_finite() || vox < 0.0 || vox > (1u64 << 40) as f64 {
            return Err(FormatError::field(
                path,
                "vox_offset",
                format!("{vox} is not a valid offset"),
            ));
        }
        let srow = [0, 1, 2].map(|r| [0, 1, 2, 3].map(|c| rd_f32(b, 280 + 16 * r + 4 * c, big)));
        Ok(Header {
            dims: dims_from(path, &raw)?,
            sample: sample_type(path, datatype)?,
            big_endian: big,
            pixdim,
            vox_offset: (vox as usize).max(352),
            slope: rd_f32(b, 112, big),
            inter: rd_f32(b, 116, big),
            qform_code: rd_i16(b, 252, big) as i32,
            sform_code: rd_i16(b, 254, big) as i32,
            quat: [
                rd_f32(b, 256, big),
                rd_f32(b, 260, big),
                rd_f32(b, 264, big),
            ],
            qoffset: [
                rd_f32(b, 268, big),
                rd_f32(b, 272, big),
                rd_f32(b, 276, big),
            ],
            srow,
        })
    } else {
        if b.len() < 540 {
            return Err(too_short(540));
        }
        let raw: Vec<i64> = (0..8).map(|i| rd_i64(b, 16 + 8 * i, big)).collect();
        let datatype = rd_i16(b, 12, big) as i32;
        let pixdim = [
            rd_f64(b, 104, big),
            rd_f64(b, 112, big),
            rd_f64(b, 120, big),
            rd_f64(b, 128, big),
        ];
        let vox = rd_i64(b, 168, big);
        let vox_offset = usize::try_from(vox)
            .map_err(|_| FormatError::field(path, "vox_offset", format!("{vox} is negative")))?;
        let srow = [0, 1, 2].map(|r| [0, 1, 2, 3].map(|c| rd_f64(b, 400 + 32 * r + 8 * c, big)));
        Ok(Header {
            dims: dims_from(path, &raw)?,
            sample: sample_type(path, datatype)?,
            big_endian: big,
            pixdim,
            vox_offset: vox_offset.max(544),
            slope: rd_f64(b, 176, big),
            inter: rd_f64(b, 184, big),
            qform_code: rd_i32(b, 344, big),
            sform_code: rd_i32(b, 348, big),
            quat: [
                rd_f64(b, 352, big),
                rd_f64(b, 360, big),
                rd_f64(b, 368, big),
            ],
            qoffset: [
                rd_f64(b, 376, big),
                rd_f64(b, 384, big),
                rd_f64(b, 392, big),
            ],
            srow,
        })
    }
}

/// The RAS affine of the header (sform, then qform, then pixdim).
fn ras_from_voxel(path: &Path, h: &Header, spacing: [f64; 3]) -> Result<Mat4, FormatError> {
    if h.sform_code > 0 {
        let l = Mat3 {
            m: [0, 1, 2].map(|r| [h.srow[r][0], h.srow[r][1], h.srow[r][2]]),
        };
        let t = [h.srow[0][3], h.srow[1][3], h.srow[2][3]];
        return Ok(Mat4::from_linear_translation(&l, t));
    }
    if h.qform_code > 0 {
        let [b, c, d] = h.quat;
        let a2 = 1.0 - (b * b + c * c + d * d);
        if !a2.is_finite() || a2 <= -1e-6 {
            return Err(FormatError::field(
                path,
                "quatern_b/c/d",
                format!("{:?} is not a unit quaternion part", h.quat),
            ));
        }
        let a = a2.max(0.0).sqrt();
        let r = Mat3 {
            m: [
                [
                    a * a + b * b - c * c - d * d,
                    2.0 * (b * c - a * d),
                    2.0 * (b * d + a * c),
                ],
                [
                    2.0 * (b * c + a * d),
                    a * a + c * c - b * b - d * d,
                    2.0 * (c * d - a * b),
                ],
                [
                    2.0 * (b * d - a * c),
                    2.0 * (c * d + a * b),
                    a * a + d * d - b * b - c * c,
                ],
            ],
        };
        let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
        let l = r.mul(&Mat3::diag([spacing[0], spacing[1], spacing[2] * qfac]));
        return Ok(Mat4::from_linear_translation(&l, h.qoffset));
    }
    Ok(Mat4::from_linear_translation(
        &Mat3::diag(spacing),
        [0.0; 3],
    ))
}

pub(crate) fn load(path: &Path, opts: &ReadOptions) -> Result<(Volume, LoadReport), FormatError> {
    // Only the header is read up front; the voxels are streamed slice by slice into the bricked storage.
    let gz = {
        let mut magic = [0u8; 2];
        let mut f = std::fs::File::open(path).map_err(|e| FormatError::io(path, e))?;
        let n = f.read(&mut magic).map_err(|e| FormatError::io(path, e))?;
        is_gzip(&magic[..n])
    };
    let mut head = Vec::with_capacity(544);
    open_stream(path, gz)?
        .take(544)
        .read_to_end(&mut head)
        .map_err(|e| FormatError::field(path, "header", format!("cannot read: {e}")))?;
    let h = parse_header(path, &head)?;
    let spacing = check_spacing(
        path,
        "pixdim[1..3]",
        [h.pixdim[1].abs(), h.pixdim[2].abs(), h.pixdim[3].abs()],
    )?;
    crate::convert::checked_data_len(path, h.dims, h.sample, opts)?;
    let (slope, inter) = if h.slope == 0.0 || !h.slope.is_finite() {
        (1.0, 0.0)
    } else {
        (h.slope, if h.inter.is_finite() { h.inter } else { 0.0 })
    };
    let ras = ras_from_voxel(path, &h, spacing)?;
    let lps_from_ras = Mat4::from_linear_translation(&Mat3::diag([-1.0, -1.0, 1.0]), [0.0; 3]);
    let lps = mat4_mul(&lps_from_ras, &ras);
    let spacing_eff = column_norms(&lps);
    let voxels = || -> Result<Box<dyn Read>, FormatError> {
        let mut r = open_stream(path, gz)?;
        let skipped = std::io::copy(
            &mut (&mut r).take(h.vox_offset as u64),
            &mut std::io::sink(),
        )
        .map_err(|e| {
            FormatError::field(path, "vox_offset", format!("cannot read up to it: {e}"))
        })?;
        if skipped < h.vox_offset as u64 {
            return Err(FormatError::Truncated {
                path: path.into(),
                what: "NIfTI header and extensions".into(),
                expected: h.vox_offset as u64,
                actual: skipped,
            });
        }
        Ok(r)
    };
    let (vol, non_finite) = volume_from_stream(
        path,
        voxels,
        h.sample,
        h.big_endian,
        h.dims,
        [slope, inter],
        spacing_eff,
        lps,
        opts,
    )?;
    let mut report = LoadReport::file("nifti", h.sample, [slope, inter], 1);
    if h.sform_code <= 0 && h.qform_code <= 0 {
        report.warnings.push(format!(
            "{}: sform_code and qform_code are 0 (no orientation): the voxel axes were taken as patient \
             right-to-left, anterior-to-posterior, inferior-to-superior (NIfTI's identity, pixdim spacing)",
            path.display()
        ));
    }
    report.warnings.extend(non_finite.warning());
    Ok((vol, report))
}

/// The file's bytes, inflated when gzip-compressed.
fn open_stream(path: &Path, gz: bool) -> Result<Box<dyn Read>, FormatError> {
    let f = std::io::BufReader::with_capacity(
        64 << 10,
        std::fs::File::open(path).map_err(|e| FormatError::io(path, e))?,
    );
    Ok(if gz {
        Box::new(flate2::read::MultiGzDecoder::new(f))
    } else {
        Box::new(f)
    })
}

pub(crate) fn mat4_mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let l = a.linear().mul(&b.linear());
    let t = a.transform_point(b.translation());
    Mat4::from_linear_translation(&l, t)
}

/// Lengths of the columns of the linear part: the voxel spacing an affine implies, in mm.
pub(crate) fn column_norms(m: &Mat4) -> [f64; 3] {
    let l = m.linear();
    [0, 1, 2].map(|j| {
        let c = l.col(j);
        (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
    })
}
