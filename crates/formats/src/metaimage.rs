//! MetaImage (`.mha` with local data, `.mhd` with a data file): ElementType, ElementSpacing, DimSize,
//! TransformMatrix (or Orientation / Rotation), Offset (or Position / Origin), CompressedData (zlib),
//! BinaryDataByteOrderMSB, HeaderSize. ITK writes its geometry in LPS, which is brickcast's world.

use crate::convert::{check_spacing, volume_from_stream, SampleType};
use crate::util::{is_gzip, parse_dims, parse_numbers, read_head, Codec, Segment, Segments};
use crate::{FormatError, LoadReport, ReadOptions};
use brickcast_volume::{Mat3, Mat4, Volume};
use std::collections::HashMap;
use std::path::Path;

/// Longest MetaImage header read, bytes.
const HEAD_CAP: usize = 1 << 20;

fn sample_type(path: &Path, t: &str) -> Result<SampleType, FormatError> {
    Ok(match t {
        "MET_CHAR" => SampleType::I8,
        "MET_UCHAR" => SampleType::U8,
        "MET_SHORT" => SampleType::I16,
        "MET_USHORT" => SampleType::U16,
        "MET_INT" | "MET_LONG" => SampleType::I32,
        "MET_UINT" | "MET_ULONG" => SampleType::U32,
        "MET_FLOAT" => SampleType::F32,
        "MET_DOUBLE" => SampleType::F64,
        other => {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: format!("MetaImage ElementType `{other}`"),
            })
        }
    })
}

pub(crate) fn load(path: &Path, opts: &ReadOptions) -> Result<(Volume, LoadReport), FormatError> {
    // The header is at most HEAD_CAP bytes; the data after it (or in its file) are streamed.
    let (file, file_len) = read_head(path, HEAD_CAP)?;
    let mut fields: HashMap<String, String> = HashMap::new();
    let mut pos = 0usize;
    let mut data_start = None;
    while pos < file.len() {
        let end = file[pos..]
            .iter()
            .position(|&c| c == b'\n')
            .map(|e| pos + e)
            .unwrap_or(file.len());
        let line = String::from_utf8_lossy(&file[pos..end]).trim().to_string();
        pos = (end + 1).min(file.len());
        if let Some((k, v)) = line.split_once('=') {
            let key = k.trim().to_string();
            let val = v.trim().to_string();
            let is_data = key == "ElementDataFile";
            fields.insert(key, val);
            if is_data {
                data_start = Some(pos);
                break;
            }
        } else if !line.is_empty() {
            return Err(FormatError::field(
                path,
                "header",
                format!(
                    "line `{}` is not `Key = Value`",
                    line.chars().take(60).collect::<String>()
                ),
            ));
        }
    }
    let get = |k: &str| fields.get(k).map(String::as_str);
    let data_file = get("ElementDataFile")
        .ok_or_else(|| FormatError::field(path, "ElementDataFile", "missing"))?;
    let ndims: usize = get("NDims")
        .ok_or_else(|| FormatError::field(path, "NDims", "missing"))?
        .parse()
        .map_err(|e| FormatError::field(path, "NDims", format!("{e}")))?;
    if !(2..=3).contains(&ndims) {
        return Err(FormatError::Unsupported {
            path: path.into(),
            what: format!("MetaImage NDims {ndims} (only 2 or 3)"),
        });
    }
    let dims = parse_dims(
        path,
        "DimSize",
        get("DimSize").ok_or_else(|| FormatError::field(path, "DimSize", "missing"))?,
    )?;
    if let Some(c) = get("ElementNumberOfChannels") {
        if c != "1" {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: format!("ElementNumberOfChannels {c}"),
            });
        }
    }
    let sample = sample_type(
        path,
        get("ElementType").ok_or_else(|| FormatError::field(path, "ElementType", "missing"))?,
    )?;
    let big_endian = matches!(
        get("BinaryDataByteOrderMSB").or(get("ElementByteOrderMSB")),
        Some("True") | Some("true")
    );
    let compressed = matches!(get("CompressedData"), Some("True") | Some("true"));
    let spacing = match get("ElementSpacing").or(get("ElementSize")) {
        Some(s) if ndims == 3 => check_spacing(
            path,
            "ElementSpacing",
            parse_numbers::<3>(path, "ElementSpacing", s)?,
        )?,
        Some(s) => {
            let [a, b] = parse_numbers::<2>(path, "ElementSpacing", s)?;
            check_spacing(path, "ElementSpacing", [a, b, 1.0])?
        }
        None => [1.0; 3],
    };
    let dir = match get("TransformMatrix")
        .or(get("Orientation"))
        .or(get("Rotation"))
    {
        Some(s) if ndims == 3 => {
            let m = parse_numbers::<9>(path, "TransformMatrix", s)?;
            // MetaImage stores the direction cosines column by column.
            Mat3::from_cols([[m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]])
        }
        _ => Mat3::identity(),
    };
    let origin = match get("Offset").or(get("Position")).or(get("Origin")) {
        Some(s) if ndims == 3 => parse_numbers::<3>(path, "Offset", s)?,
        _ => [0.0; 3],
    };
    let wfv = Mat4::from_linear_translation(&dir.mul(&Mat3::diag(spacing)), origin);
    let data_len = crate::convert::checked_data_len(path, dims, sample, opts)?;

    let (data_path, base, data_file_len, files_read) = if data_file == "LOCAL" {
        let Some(start) = data_start else {
            return Err(FormatError::field(
                path,
                "ElementDataFile",
                format!("not found in the first {HEAD_CAP} bytes"),
            ));
        };
        (path.to_path_buf(), start as u64, file_len, 1)
    } else {
        if data_file.contains('%') || data_file.starts_with("LIST") {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: format!("ElementDataFile `{data_file}` (file lists)"),
            });
        }
        let p = crate::util::detached_path(path, "ElementDataFile", data_file, opts)?;
        let len = std::fs::metadata(&p)
            .map_err(|e| FormatError::io(&p, e))?
            .len();
        (p, 0, len, 2)
    };
    let mut seg = Segment {
        path: data_path,
        offset: base,
        codec: Codec::Raw,
        skip: 0,
        len: data_len as u64,
    };
    if compressed {
        let (magic, _) = read_head(&seg.path, (seg.offset + 2) as usize)?;
        seg.codec = if is_gzip(magic.get(seg.offset as usize..).unwrap_or(&[])) {
            Codec::Gzip
        } else {
            Codec::Zlib
        };
    }
    if let Some(hs) = get("HeaderSize") {
        let hs: i64 = hs
            .parse()
            .map_err(|e| FormatError::field(path, "HeaderSize", format!("{e}")))?;
        if hs == -1 && !compressed {
            // -1: the data are the last bytes of the file.
            seg.offset = data_file_len.saturating_sub(data_len as u64).max(base);
        } else if hs >= 0 {
            seg.skip = hs as u64;
        }
    }
    let (vol, non_finite) = volume_from_stream(
        path,
        || Ok(Segments::new(vec![seg.clone()])),
        sample,
        big_endian,
        dims,
        [1.0, 0.0],
        spacing,
        wfv,
        opts,
    )?;
    let mut report = LoadReport::file("metaimage", sample, [1.0, 0.0], files_read);
    if ["TransformMatrix", "Orientation", "Rotation"]
        .iter()
        .all(|k| get(k).is_none())
    {
        report.warnings.push(format!(
            "{}: no TransformMatrix (no orientation): identity assumed, the voxel axes taken as patient \
             left, posterior, superior (LPS)",
            path.display()
        ));
    }
    report.warnings.extend(non_finite.warning());
    Ok((vol, report))
}
