//! File reading helpers with bounded allocation.

use crate::FormatError;
use std::io::Read;
use std::path::Path;

/// The path of a detached header's data file `name` (relative to the header's folder, or absolute), refused
/// when `opts.data_root` is set and the file lies outside it.
pub(crate) fn detached_path(
    header: &Path,
    field: &str,
    name: &str,
    opts: &crate::ReadOptions,
) -> Result<std::path::PathBuf, FormatError> {
    let p = header.parent().unwrap_or(Path::new(".")).join(name);
    if let Some(root) = &opts.data_root {
        let canon = p.canonicalize().map_err(|e| FormatError::io(&p, e))?;
        let root = root.canonicalize().map_err(|e| FormatError::io(root, e))?;
        if !canon.starts_with(&root) {
            return Err(FormatError::field(
                header,
                field,
                format!("`{name}` lies outside the folder scans may be read from"),
            ));
        }
        // The path checked is the path read (a link swapped in afterwards cannot lead out).
        return Ok(canon);
    }
    Ok(p)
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

/// Reads the head of a file: at most `cap` bytes. Returns the bytes and the file's length.
pub(crate) fn read_head(path: &Path, cap: usize) -> Result<(Vec<u8>, u64), FormatError> {
    let f = std::fs::File::open(path).map_err(|e| FormatError::io(path, e))?;
    let len = f.metadata().map_err(|e| FormatError::io(path, e))?.len();
    let mut head = Vec::with_capacity(cap.min(len as usize));
    f.take(cap as u64)
        .read_to_end(&mut head)
        .map_err(|e| FormatError::io(path, e))?;
    Ok((head, len))
}

/// How the bytes of one data segment are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Codec {
    /// As they are.
    Raw,
    /// gzip stream.
    Gzip,
    /// zlib stream.
    Zlib,
}

/// One run of voxel bytes: `len` bytes that start `skip` bytes into the (decoded) stream found at `offset`
/// in `path`.
#[derive(Clone, Debug)]
pub(crate) struct Segment {
    pub path: std::path::PathBuf,
    pub offset: u64,
    pub codec: Codec,
    pub skip: u64,
    pub len: u64,
}

/// Reads segments one after the other, each exactly `len` bytes long (a short one is an `UnexpectedEof` error
/// naming its file), opening one file at a time.
pub(crate) struct Segments {
    segs: Vec<Segment>,
    next: usize,
    cur: Option<(Box<dyn Read>, u64)>,
}

impl Segments {
    pub(crate) fn new(segs: Vec<Segment>) -> Self {
        Self {
            segs,
            next: 0,
            cur: None,
        }
    }

    fn open(s: &Segment) -> std::io::Result<Box<dyn Read>> {
        use std::io::{Seek, SeekFrom};
        let mut f = std::fs::File::open(&s.path)?;
        f.seek(SeekFrom::Start(s.offset))?;
        let f = std::io::BufReader::with_capacity(64 << 10, f);
        let mut r: Box<dyn Read> = match s.codec {
            Codec::Raw => Box::new(f),
            Codec::Gzip => Box::new(flate2::read::MultiGzDecoder::new(f)),
            Codec::Zlib => Box::new(flate2::read::ZlibDecoder::new(f)),
        };
        let skipped = std::io::copy(&mut (&mut r).take(s.skip), &mut std::io::sink())?;
        if skipped < s.skip {
            return Err(std::io::Error::new(
                std::io::ErrorKind::UnexpectedEof,
                format!("{}: shorter than its byte skip", s.path.display()),
            ));
        }
        Ok(Box::new(r.take(s.len)))
    }
}

impl Read for Segments {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        loop {
            if self.cur.is_none() {
                let Some(s) = self.segs.get(self.next) else {
                    return Ok(0);
                };
                self.cur = Some((Self::open(s)?, 0));
                self.next += 1;
            }
            let (r, got) = self.cur.as_mut().expect("segment open");
            let n = r.read(buf)?;
            if n > 0 {
                *got += n as u64;
                return Ok(n);
            }
            let s = &self.segs[self.next - 1];
            if *got < s.len {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::UnexpectedEof,
                    format!("{}: {} of {} data bytes", s.path.display(), got, s.len),
                ));
            }
            self.cur = None;
        }
    }
}
