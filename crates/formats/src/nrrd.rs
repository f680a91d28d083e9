//! NRRD (`.nrrd` with attached data, `.nhdr` with detached data): raw and gzip encodings, endianness,
//! `space directions` / `space origin` / `spacings`, and `data file` lists (`LIST` and the `%d` pattern form).

use crate::convert::{check_spacing, volume_from_stream, SampleType};
use crate::util::{parse_dims, parse_numbers, read_head, Codec, Segment, Segments};
use crate::{FormatError, LoadReport, ReadOptions};
use brickcast_volume::{Mat3, Mat4, Volume};
use std::collections::HashMap;
use std::path::Path;

/// Longest NRRD header read, bytes.
const HEAD_CAP: usize = 1 << 20;

fn sample_type(path: &Path, t: &str) -> Result<SampleType, FormatError> {
    Ok(match t.trim() {
        "signed char" | "int8" | "int8_t" => SampleType::I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => SampleType::U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => {
            SampleType::I16
        }
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => {
            SampleType::U16
        }
        "int" | "signed int" | "int32" | "int32_t" => SampleType::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => SampleType::U32,
        "float" => SampleType::F32,
        "double" => SampleType::F64,
        other => {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: format!("NRRD type `{other}`"),
            })
        }
    })
}

/// Parses `(a,b,c)` vectors; `none` entries are skipped.
fn parse_vectors(path: &Path, field: &str, s: &str) -> Result<Vec<[f64; 3]>, FormatError> {
    let mut out = Vec::new();
    for part in s.split(')') {
        let p = part.trim();
        if p.is_empty() || p == "none" {
            continue;
        }
        let inner = p.trim_start_matches("none").trim().trim_start_matches('(');
        out.push(parse_numbers::<3>(path, field, inner)?);
    }
    Ok(out)
}

pub(crate) fn load(path: &Path, opts: &ReadOptions) -> Result<(Volume, LoadReport), FormatError> {
    // The header is at most HEAD_CAP bytes; attached data after it are streamed, never read whole.
    let (file, _) = read_head(path, HEAD_CAP)?;
    if !file.starts_with(b"NRRD000") {
        return Err(FormatError::field(
            path,
            "magic",
            "file does not start with NRRD000x",
        ));
    }
    // Header: lines up to the first empty line (or end of file for a detached header).
    let mut fields: HashMap<String, String> = HashMap::new();
    let mut pos = 0usize;
    let mut data_start = file.len();
    let mut first = true;
    while pos < file.len() {
        let end = file[pos..]
            .iter()
            .position(|&c| c == b'\n')
            .map(|e| pos + e)
            .unwrap_or(file.len());
        let line = String::from_utf8_lossy(&file[pos..end])
            .trim_end_matches('\r')
            .to_string();
        pos = end + 1;
        if first {
            first = false;
            continue;
        }
        if line.is_empty() {
            data_start = pos.min(file.len());
            break;
        }
        if line.starts_with('#') || line.contains(":=") {
            continue;
        }
        if let Some((k, v)) = line.split_once(':') {
            let key = k.trim().to_lowercase();
            if key == "data file" || key == "datafile" {
                // LIST form: the file names follow, one per line, to the end of the header.
                if v.trim().starts_with("LIST") {
                    let rest = String::from_utf8_lossy(&file[pos.min(file.len())..]).to_string();
                    fields.insert("data file list".into(), rest);
                    data_start = file.len();
                    fields.insert("data file".into(), v.trim().to_string());
                    break;
                }
            }
            fields.insert(key, v.trim().to_string());
        }
    }
    let get = |k: &str| fields.get(k).map(String::as_str);
    let dimension: usize = get("dimension")
        .ok_or_else(|| FormatError::field(path, "dimension", "missing"))?
        .parse()
        .map_err(|e| FormatError::field(path, "dimension", format!("{e}")))?;
    if !(2..=3).contains(&dimension) {
        return Err(FormatError::Unsupported {
            path: path.into(),
            what: format!("NRRD dimension {dimension} (only 2 or 3)"),
        });
    }
    let dims = parse_dims(
        path,
        "sizes",
        get("sizes").ok_or_else(|| FormatError::field(path, "sizes", "missing"))?,
    )?;
    let sample = sample_type(
        path,
        get("type").ok_or_else(|| FormatError::field(path, "type", "missing"))?,
    )?;
    let big_endian = match get("endian") {
        Some("big") => true,
        Some("little") | None => false,
        Some(o) => {
            return Err(FormatError::field(
                path,
                "endian",
                format!("`{o}` is neither little nor big"),
            ))
        }
    };
    let encoding =
        get("encoding").ok_or_else(|| FormatError::field(path, "encoding", "missing"))?;
    let gzip = match encoding {
        "raw" => false,
        "gzip" | "gz" => true,
        other => {
            return Err(FormatError::Unsupported {
                path: path.into(),
                what: format!("NRRD encoding `{other}`"),
            })
        }
    };
    let data_len = crate::convert::checked_data_len(path, dims, sample, opts)?;

    // Geometry: space directions (+ space origin) or spacings.
    let (linear, mut origin) = if let Some(sd) = get("space directions") {
        let v = parse_vectors(path, "space directions", sd)?;
        if v.len() < dimension.min(3) {
            return Err(FormatError::field(
                path,
                "space directions",
                format!("{} vectors for dimension {dimension}", v.len()),
            ));
        }
        let c2 = if v.len() > 2 { v[2] } else { [0.0, 0.0, 1.0] };
        (Mat3::from_cols([v[0], v[1], c2]), [0.0; 3])
    } else {
        let s = match get("spacings") {
            Some(s) if dimension == 3 => parse_numbers::<3>(path, "spacings", s)?,
            Some(s) => {
                let [a, b] = parse_numbers::<2>(path, "spacings", s)?;
                [a, b, 1.0]
            }
            None => [1.0; 3],
        };
        (Mat3::diag(check_spacing(path, "spacings", s)?), [0.0; 3])
    };
    if let Some(o) = get("space origin") {
        origin = parse_numbers::<3>(
            path,
            "space origin",
            o.trim().trim_start_matches('(').trim_end_matches(')'),
        )?;
    }
    // brickcast's world is LPS; convert RAS-based spaces.
    let flip = match get("space").unwrap_or("") {
        "right-anterior-superior" | "RAS" | "3D-right-handed" => [-1.0, -1.0, 1.0],
        "left-anterior-superior" | "LAS" => [1.0, -1.0, 1.0],
        _ => [1.0, 1.0, 1.0],
    };
    let f = Mat3::diag(flip);
    let lin = f.mul(&linear);
    let org = f.mul_vec(origin);
    let wfv = Mat4::from_linear_translation(&lin, org);
    let spacing = check_spacing(
        path,
        "space directions",
        [0, 1, 2].map(|j| {
            let c = lin.col(j);
            (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
        }),
    )?;
    let skip: usize = match get("byte skip") {
        Some(s) => s.parse().map_err(|_| {
            FormatError::field(
                path,
                "byte skip",
                format!("`{s}` (only non-negative counts)"),
            )
        })?,
        None => 0,
    };

    let codec = if gzip { Codec::Gzip } else { Codec::Raw };
    let segments: Vec<Segment> = match get("data file") {
        None => {
            if data_start >= file.len() && file.len() >= HEAD_CAP {
                return Err(FormatError::field(
                    path,
                    "header",
                    format!("longer than {HEAD_CAP} bytes"),
                ));
            }
            vec![Segment {
                path: path.into(),
                offset: data_start as u64,
                codec,
                skip: skip as u64,
                len: data_len as u64,
            }]
        }
        Some(spec) => {
            let names = data_file_names(path, spec, get("data file list"), dims[2])?;
            let per_file = (data_len / names.len()) as u64;
            names
                .iter()
                .map(|n| {
                    Ok(Segment {
                        path: crate::util::detached_path(path, "data file", n, opts)?,
                        offset: 0,
                        codec,
                        skip: skip as u64,
                        len: per_file,
                    })
                })
                .collect::<Result<Vec<_>, FormatError>>()?
        }
    };
    let files_read = segments.len();
    let (vol, non_finite) = volume_from_stream(
        path,
        || Ok(Segments::new(segments.clone())),
        sample,
        big_endian,
        dims,
        [1.0, 0.0],
        spacing,
        wfv,
        opts,
    )?;
    let mut report = LoadReport::file("nrrd", sample, [1.0, 0.0], files_read);
    if get("space directions").is_none() {
        report.warnings.push(format!(
            "{}: no `space directions` (no orientation): identity assumed, the voxel axes taken as patient \
             left, posterior, superior (LPS)",
            path.display()
        ));
    }
    report.warnings.extend(non_finite.warning());
    Ok((vol, report))
}

/// File names of a detached header: one name, a `%d` pattern `fmt min max step [subdim]`, or a LIST.
fn data_file_names(
    path: &Path,
    spec: &str,
    list: Option<&str>,
    nz: usize,
) -> Result<Vec<String>, FormatError> {
    let names: Vec<String> = if spec.starts_with("LIST") {
        list.unwrap_or("")
            .lines()
            .map(|l| l.trim().to_string())
            .filter(|l| !l.is_empty())
            .collect()
    } else {
        let parts: Vec<&str> = spec.split_whitespace().collect();
        if parts.len() >= 4 && parts[0].contains('%') {
            let num = |i: usize| -> Result<i64, FormatError> {
                parts[i].parse::<i64>().map_err(|e| {
                    FormatError::field(path, "data file", format!("`{}`: {e}", parts[i]))
                })
            };
            let (min, max, step) = (num(1)?, num(2)?, num(3)?);
            let span = max.checked_sub(min).filter(|_| step != 0).map(|d| d / step);
            if span.is_none_or(|s| s < 0 || s as u64 + 1 != nz as u64) {
                return Err(FormatError::field(
                    path,
                    "data file",
                    format!("`{spec}` does not give {nz} files"),
                ));
            }
            let count = ((max - min) / step + 1) as usize;
            (0..count)
                .map(|i| format_pattern(parts[0], min + i as i64 * step))
                .collect::<Result<_, _>>()
                .map_err(|r| FormatError::field(path, "data file", r))?
        } else {
            vec![spec.to_string()]
        }
    };
    if names.is_empty() || (names.len() > 1 && names.len() != nz) {
        return Err(FormatError::field(
            path,
            "data file",
            format!("{} files for {nz} slices", names.len()),
        ));
    }
    Ok(names)
}

/// Expands one `%d` / `%03d` style conversion.
fn format_pattern(pat: &str, v: i64) -> Result<String, String> {
    let start = pat.find('%').ok_or("no % in pattern")?;
    let rest = &pat[start + 1..];
    let dpos = rest.find('d').ok_or("only %d patterns are supported")?;
    let spec = &rest[..dpos];
    let width: usize = if spec.is_empty() {
        0
    } else {
        spec.trim_start_matches('0')
            .parse()
            .map_err(|_| format!("bad width `{spec}`"))?
    };
    if width > 32 {
        return Err(format!("width {width} too large"));
    }
    let zero = spec.starts_with('0');
    let num = if zero {
        format!("{v:0width$}")
    } else {
        format!("{v:width$}")
    };
    Ok(format!("{}{}{}", &pat[..start], num, &rest[dpos + 1..]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_expand() {
        assert_eq!(format_pattern("quarter.%d", 7).unwrap(), "quarter.7");
        assert_eq!(format_pattern("s%03d.raw", 7).unwrap(), "s007.raw");
    }
}
