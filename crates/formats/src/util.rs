//! File reading helpers with bounded allocation.

use crate::FormatError;
use std::io::Read;
use std::path::Path;

/// Reads a whole file, refusing files larger than `limit` bytes.
pub(crate) fn read_file(path: &Path, limit: u64) -> Result<Vec<u8>, FormatError> {
    let meta = std::fs::metadata(path).map_err(|e| FormatError::io(path, e))?;
    if meta.len() > limit {
        return Err(FormatError::field(
            path,
            "file size",
            format!(
                "{} bytes, over the allocation limit of {limit} bytes",
                meta.len()
            ),
        ));
    }
    std::fs::read(path).map_err(|e| FormatError::io(path, e))
}

/// Inflates gzip (`gzip == true`) or zlib data, producing at most `max_out` bytes; more is an error.
pub(crate) fn inflate(
    path: &Path,
    data: &[u8],
    gzip: bool,
    max_out: usize,
) -> Result<Vec<u8>, FormatError> {
    let mut out = Vec::with_capacity(max_out.min(1 << 30));
    let cap = max_out as u64 + 1;
    let res = if gzip {
        flate2::read::MultiGzDecoder::new(data)
            .take(cap)
            .read_to_end(&mut out)
    } else {
        flate2::read::ZlibDecoder::new(data)
            .take(cap)
            .read_to_end(&mut out)
    };
    res.map_err(|e| FormatError::field(path, "compressed data", format!("cannot inflate: {e}")))?;
    if out.len() > max_out {
        return Err(FormatError::field(
            path,
            "compressed data",
            format!("inflates to more than the {max_out} bytes the header describes"),
        ));
    }
    Ok(out)
}

/// True when `data` starts with the gzip magic.
pub(crate) fn is_gzip(data: &[u8]) -> bool {
    data.starts_with(&[0x1f, 0x8b])
}

/// Parses `n` whitespace-separated numbers.
pub(crate) fn parse_numbers<const N: usize>(
    path: &Path,
    field: &str,
    s: &str,
) -> Result<[f64; N], FormatError> {
    let v: Vec<f64> = s
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| t.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| FormatError::field(path, field, format!("`{s}`: {e}")))?;
    v.try_into().map_err(|v: Vec<f64>| {
        FormatError::field(
            path,
            field,
            format!("`{s}`: expected {N} numbers, found {}", v.len()),
        )
    })
}

/// Parses three positive integer dimensions.
pub(crate) fn parse_dims(path: &Path, field: &str, s: &str) -> Result<[usize; 3], FormatError> {
    let v: Vec<usize> = s
        .split_whitespace()
        .map(|t| t.parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|e| FormatError::field(path, field, format!("`{s}`: {e}")))?;
    let d: [usize; 3] = match v.len() {
        3 => [v[0], v[1], v[2]],
        2 => [v[0], v[1], 1],
        n => {
            return Err(FormatError::field(
                path,
                field,
                format!("`{s}`: expected 3 sizes, found {n}"),
            ))
        }
    };
    if d.contains(&0) {
        return Err(FormatError::field(
            path,
            field,
            format!("`{s}`: a size is zero"),
        ));
    }
    Ok(d)
}
