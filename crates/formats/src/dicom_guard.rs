//! A pre-scan of a DICOM file's element structure, run before dicom-rs parses it: every declared value length
//! must fit in the bytes that remain, so a corrupted length can never make the parser allocate gigabytes
//! (dicom-rs allocates a value's declared length before reading it).

use std::io::Read;
use std::path::Path;

/// Bytes of a file read for the scan at first; the whole file is read only when the header is longer.
const HEAD_BYTES: usize = 64 << 10;
/// Deepest sequence nesting accepted.
const MAX_DEPTH: usize = 16;
const UNDEFINED: u32 = 0xffff_ffff;
/// Every value representation of PS3.5 (two letters each).
const KNOWN_VRS: &[u8] = b"AEASATCSDADSDTFLFDISLOLTOBODOFOLOVOWPNSHSLSQSSSTSVTMUCUIULUNURUSUTUV";

struct Scan<'a> {
    d: &'a [u8],
    /// Size of the whole file (the buffer may hold only its head).
    file_len: u64,
    big: bool,
    explicit: bool,
    ts: String,
    /// Byte offset and length of the top-level native PixelData value, when found.
    pixel: PixelSpan,
}

/// Offset and length of a native PixelData value, bytes.
pub(crate) type PixelSpan = Option<(u64, u32)>;

enum Stop {
    /// Reached the pixel data (or the end of what needs checking).
    Done,
    /// The buffer ended before the structure did: read the whole file and rescan.
    NeedMore,
}

impl Scan<'_> {
    fn u16(&self, p: usize, big: bool) -> u16 {
        let a = [self.d[p], self.d[p + 1]];
        if big {
            u16::from_be_bytes(a)
        } else {
            u16::from_le_bytes(a)
        }
    }
    fn u32(&self, p: usize, big: bool) -> u32 {
        let a = [self.d[p], self.d[p + 1], self.d[p + 2], self.d[p + 3]];
        if big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    }

    /// Walks elements from `pos` to `end` (or to a delimiter when `end` is None); returns the position after.
    fn walk(
        &mut self,
        mut pos: usize,
        end: Option<u64>,
        depth: usize,
        top: bool,
    ) -> Result<Result<usize, Stop>, String> {
        if depth > MAX_DEPTH {
            return Err(format!("sequences nested deeper than {MAX_DEPTH}"));
        }
        loop {
            if let Some(e) = end {
                if pos as u64 >= e {
                    return Ok(Ok(pos));
                }
            }
            if pos as u64 + 8 > self.file_len {
                return if end.is_none() && !top {
                    Err("sequence not terminated before the end of the file".into())
                } else {
                    Ok(Ok(pos))
                };
            }
            if pos + 12 > self.d.len() {
                return Ok(Err(Stop::NeedMore));
            }
            let meta = top && self.u16(pos, false) == 0x0002;
            let (big, explicit) = if meta {
                (false, true)
            } else {
                (self.big, self.explicit)
            };
            let group = self.u16(pos, big);
            let elem = self.u16(pos + 2, big);
            if group == 0xfffe {
                let len = self.u32(pos + 4, big);
                pos += 8;
                match elem {
                    0xe00d | 0xe0dd => return Ok(Ok(pos)),
                    0xe000 if len == UNDEFINED => match self.walk(pos, None, depth + 1, false)? {
                        Ok(p) => pos = p,
                        Err(s) => return Ok(Err(s)),
                    },
                    0xe000 => {
                        self.fits(pos, len, "item")?;
                        match self.walk(pos, Some(pos as u64 + len as u64), depth + 1, false)? {
                            Ok(_) => pos += len as usize,
                            Err(s) => return Ok(Err(s)),
                        }
                    }
                    _ => {
                        return Err(format!(
                            "unexpected delimiter (FFFE,{elem:04X}) at byte {}",
                            pos - 8
                        ))
                    }
                }
                continue;
            }
            let (vr, len, header) = if explicit {
                let vr = [self.d[pos + 4], self.d[pos + 5]];
                if !KNOWN_VRS.chunks(2).any(|k| k == vr) {
                    return Err(format!(
                        "element ({group:04X},{elem:04X}) at byte {pos} has unknown VR {:?}",
                        String::from_utf8_lossy(&vr)
                    ));
                }
                let long = matches!(
                    &vr,
                    b"OB"
                        | b"OD"
                        | b"OF"
                        | b"OL"
                        | b"OV"
                        | b"OW"
                        | b"SQ"
                        | b"UC"
                        | b"UN"
                        | b"UR"
                        | b"UT"
                        | b"SV"
                        | b"UV"
                );
                if long {
                    (vr, self.u32(pos + 8, big), 12)
                } else {
                    (vr, self.u16(pos + 6, big) as u32, 8)
                }
            } else {
                (*b"??", self.u32(pos + 4, big), 8)
            };
            let start = pos + header;
            let unit = match &vr {
                b"SS" | b"US" | b"OW" => 2,
                b"SL" | b"UL" | b"FL" | b"AT" | b"OL" | b"OF" => 4,
                b"FD" | b"SV" | b"UV" | b"OD" | b"OV" => 8,
                _ => 1,
            };
            if len != UNDEFINED && len % unit != 0 {
                // The parser would read whole values and lose its place in the stream.
                return Err(format!("element ({group:04X},{elem:04X}) at byte {pos}: length {len} is not a multiple of {unit} for VR {}", String::from_utf8_lossy(&vr)));
            }
            if meta && elem == 0x0010 && len != UNDEFINED && start + (len as usize) <= self.d.len()
            {
                let ts: String = String::from_utf8_lossy(&self.d[start..start + len as usize])
                    .trim_matches(|c: char| c == '\0' || c == ' ')
                    .into();
                self.big = ts == "1.2.840.10008.1.2.2";
                self.explicit = ts != "1.2.840.10008.1.2";
                self.ts = ts;
            }
            if top && !meta && !self.ts.is_empty() && self.ts == "1.2.840.10008.1.2.1.99" {
                // Deflated data set: the structure is compressed; dicom-rs inflates it and lengths are checked there.
                return Ok(Err(Stop::Done));
            }
            let pixel = top && group == 0x7fe0 && elem == 0x0010;
            if len == UNDEFINED {
                // A sequence, or encapsulated pixel data, delimited by items.
                match self.walk(start, None, depth + 1, false)? {
                    Ok(p) => pos = p,
                    Err(s) => return Ok(Err(s)),
                }
                if pixel {
                    return Ok(Err(Stop::Done));
                }
                continue;
            }
            self.fits(start, len, &format!("element ({group:04X},{elem:04X})"))?;
            if pixel {
                self.pixel = Some((start as u64, len));
                return Ok(Err(Stop::Done));
            }
            if &vr == b"SQ" {
                if start + len as usize > self.d.len() {
                    return Ok(Err(Stop::NeedMore));
                }
                if let Err(s) =
                    self.walk(start, Some(start as u64 + len as u64), depth + 1, false)?
                {
                    return Ok(Err(s));
                }
            }
            pos = start + len as usize;
        }
    }

    fn fits(&self, pos: usize, len: u32, what: &str) -> Result<(), String> {
        if pos as u64 + len as u64 > self.file_len {
            return Err(format!(
                "{what} at byte {pos} declares {len} bytes, more than the {} left in the file",
                self.file_len.saturating_sub(pos as u64)
            ));
        }
        Ok(())
    }
}

/// Checks that `path` looks like a DICOM file whose declared lengths all fit in it; returns the byte offset
/// and length of its native (defined-length) PixelData value when there is one.
pub(crate) fn check(path: &Path) -> Result<PixelSpan, String> {
    let mut f = std::fs::File::open(path).map_err(|e| format!("cannot open: {e}"))?;
    let file_len = f.metadata().map_err(|e| format!("cannot stat: {e}"))?.len();
    let mut head = Vec::with_capacity(HEAD_BYTES.min(file_len as usize));
    (&mut f)
        .take(HEAD_BYTES as u64)
        .read_to_end(&mut head)
        .map_err(|e| format!("cannot read: {e}"))?;
    if head.len() < 132 || &head[128..132] != b"DICM" {
        return Err("not a DICOM file (no DICM preamble)".into());
    }
    let run = |d: &[u8]| -> Result<(Result<usize, Stop>, PixelSpan), String> {
        let mut s = Scan {
            d,
            file_len,
            big: false,
            explicit: true,
            ts: String::new(),
            pixel: None,
        };
        let r = s.walk(132, None, 0, true)?;
        Ok((r, s.pixel))
    };
    match run(&head)? {
        (Err(Stop::NeedMore), _) => {
            let all = std::fs::read(path).map_err(|e| format!("cannot read: {e}"))?;
            Ok(run(&all)?.1)
        }
        (_, pixel) => Ok(pixel),
    }
}
