//! A pre-scan of a DICOM file's element structure, run before dicom-rs parses it: every declared value length
//! must fit in the bytes that remain, so a corrupted length can never make the parser allocate gigabytes
//! (dicom-rs allocates a value's declared length before reading it).

use std::io::Read;
use std::path::Path;

/// Bytes of a file read for the scan at first; the whole file is read only when the header is longer.
const HEAD_BYTES: usize = 64 << 10;
/// Most bytes accepted after a native pixel data value (padding, a few trailing elements).
const MAX_TRAILER_BYTES: u64 = 16 << 20;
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
    pixel: Option<(u64, u32)>,
    /// Still in the file meta group (group 0002, explicit little endian, only at the start of the file).
    in_meta: bool,
    /// Walking the elements after the pixel data: no meta group, and a second PixelData is an element like any.
    trailer: bool,
}

/// Where a file's pixel data lie, as the pre-scan found them (byte offsets in the file).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum PixelData {
    /// A native (defined-length) PixelData value.
    Native { at: u64, len: u32 },
    /// Encapsulated pixel data: the basic offset table's entries and every fragment's value (offset, length).
    Encapsulated {
        offsets: Vec<u32>,
        fragments: Vec<(u64, u32)>,
    },
}

/// The pixel data of a file, when the pre-scan found them (not in a deflated data set).
pub(crate) type PixelSpan = Option<PixelData>;

/// Most fragments accepted in one file's encapsulated pixel data.
const MAX_FRAGMENTS: usize = 1 << 20;

enum Stop {
    /// Reached the pixel data (or the end of what needs checking).
    Done,
    /// The buffer ended before the structure did: read the whole file and rescan.
    NeedMore,
    /// Reached encapsulated pixel data whose first item starts at this byte.
    Encapsulated(u64),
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
            if pos + 8 > self.d.len() {
                return Ok(Err(Stop::NeedMore));
            }
            let meta = top && self.in_meta && self.u16(pos, false) == 0x0002;
            if top && !meta {
                self.in_meta = false;
            }
            let (big, explicit) = if meta {
                (false, true)
            } else {
                (self.big, self.explicit)
            };
            let group = self.u16(pos, big);
            let elem = self.u16(pos + 2, big);
            if group == 0xfffe {
                if top {
                    // Items and delimiters belong inside sequences and encapsulated pixel data; at the top level
                    // one would end the scan early while dicom-rs read on.
                    return Err(format!(
                        "item or delimiter (FFFE,{elem:04X}) at byte {pos} outside any sequence"
                    ));
                }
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
                    if pos + 12 > self.d.len() {
                        // A long-VR header needs 12 bytes; past the end of the whole file it is cut off.
                        if self.d.len() as u64 >= self.file_len {
                            return Err(format!(
                                "element ({group:04X},{elem:04X}) at byte {pos} is cut off by the end of the file"
                            ));
                        }
                        return Ok(Err(Stop::NeedMore));
                    }
                    (vr, self.u32(pos + 8, big), 12)
                } else {
                    (vr, self.u16(pos + 6, big) as u32, 8)
                }
            } else {
                // Implicit VR: the VR the dictionary gives (as dicom-rs takes it), so that lengths are checked
                // against its unit all the same.
                (implicit_vr(group, elem), self.u32(pos + 4, big), 8)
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
            if group == 0x0000 {
                // Command elements belong to network messages, never to a file's data set; dicom-rs reserves
                // memory by what it reads there (a mutated tag turned into (0000,0000) made it reserve 3 GiB).
                return Err(format!(
                    "command element ({group:04X},{elem:04X}) at byte {pos} in the data set"
                ));
            }
            if elem == 0x0000 && len != 4 {
                // A group length is one UL; dicom-rs reserves memory by a longer one's contents (a 50-byte
                // (00FF,0000) of text made it reserve 3.6 GiB).
                return Err(format!(
                    "group length ({group:04X},0000) at byte {pos} is {len} bytes long, not 4"
                ));
            }
            let pixel = top && !self.trailer && group == 0x7fe0 && elem == 0x0010;
            if pixel && len == UNDEFINED {
                // Encapsulated: items of compressed fragments, never elements (a JPEG 2000 codestream read as
                // elements was "unknown VR"). Their headers are walked in the file by `fragments`.
                return Ok(Err(Stop::Encapsulated(start as u64)));
            }
            if len == UNDEFINED {
                // A sequence delimited by items.
                match self.walk(start, None, depth + 1, false)? {
                    Ok(p) => pos = p,
                    Err(s) => return Ok(Err(s)),
                }
                continue;
            }
            self.fits(start, len, &format!("element ({group:04X},{elem:04X})"))?;
            if pixel {
                self.pixel = Some((start as u64, len));
                return Ok(Err(Stop::Done));
            }
            // In implicit VR the dictionary says which elements are sequences, as it tells dicom-rs, which
            // parses their items (and allocates their elements' lengths) too.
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

/// The VR the standard dictionary gives `(group,elem)` (what an implicit-VR parser assumes), as two letters;
/// `??` when it has none or it depends on the data (OB or OW pixel data).
fn implicit_vr(group: u16, elem: u16) -> [u8; 2] {
    use dicom_core::dictionary::{DataDictionary, VirtualVr};
    match dicom_dictionary_std::StandardDataDictionary
        .by_tag(dicom_core::Tag(group, elem))
        .map(|e| e.vr)
    {
        Some(VirtualVr::Exact(vr)) => {
            let b = vr.to_bytes();
            [b[0], b[1]]
        }
        _ => *b"??",
    }
}

/// Checks that `path` looks like a DICOM file whose declared lengths all fit in it; returns where its pixel
/// data lie (native or encapsulated) and the transfer syntax UID of its meta group.
pub(crate) fn check(path: &Path) -> Result<(PixelSpan, String), String> {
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
    // The scan's result, the native pixel data span, and the data set's encoding (big endian, explicit VR).
    type Scanned = (Result<usize, Stop>, Option<(u64, u32)>, bool, bool, String);
    let run = |d: &[u8]| -> Result<Scanned, String> {
        let mut s = Scan {
            d,
            file_len,
            big: false,
            explicit: true,
            ts: String::new(),
            pixel: None,
            in_meta: true,
            trailer: false,
        };
        let r = s.walk(132, None, 0, true)?;
        Ok((r, s.pixel, s.big, s.explicit, s.ts))
    };
    let (r, native, big, explicit, ts) = match run(&head)? {
        (Err(Stop::NeedMore), ..) => {
            let all = std::fs::read(path).map_err(|e| format!("cannot read: {e}"))?;
            match run(&all)? {
                // The whole file cannot need more: the structure ran past its end.
                (Err(Stop::NeedMore), ..) => {
                    return Err("the element structure runs past the end of the file".into())
                }
                s => s,
            }
        }
        s => s,
    };
    let (pixel, end) = match (r, native) {
        (Err(Stop::Encapsulated(first)), _) => {
            let (p, end) = fragments(&mut f, first, file_len, big)?;
            (Some(p), end)
        }
        (_, Some((at, len))) => (Some(PixelData::Native { at, len }), at + len as u64),
        _ => (None, file_len),
    };
    // Elements after the pixel data are parsed too (dicom-rs reads on past it when the data set is out of
    // order): their lengths must fit as well.
    if end < file_len {
        let trailer = file_len - end;
        if trailer > MAX_TRAILER_BYTES {
            return Err(format!(
                "{trailer} bytes after the pixel data (at most {MAX_TRAILER_BYTES} are accepted)"
            ));
        }
        use std::io::{Seek, SeekFrom};
        f.seek(SeekFrom::Start(end))
            .map_err(|e| format!("cannot seek: {e}"))?;
        let mut t = Vec::with_capacity(trailer as usize);
        (&mut f)
            .take(trailer)
            .read_to_end(&mut t)
            .map_err(|e| format!("cannot read: {e}"))?;
        let mut s = Scan {
            d: &t,
            file_len: t.len() as u64,
            big,
            explicit,
            ts: String::new(),
            pixel: None,
            in_meta: false,
            trailer: true,
        };
        // As a top level: it ends with the file. Whole, it cannot need more.
        let r = s
            .walk(0, None, 0, true)
            .map_err(|e| format!("after the pixel data (byte {end} on): {e}"))?;
        if let Err(Stop::NeedMore) = r {
            return Err("the elements after the pixel data run past the end of the file".into());
        }
    }
    Ok((pixel, ts))
}

/// Walks the items of encapsulated pixel data from byte `at` (the first item: the basic offset table) to the
/// sequence delimiter, reading only their 8-byte headers; returns the table, the fragments and the byte after
/// the delimiter.
fn fragments(
    f: &mut std::fs::File,
    mut at: u64,
    file_len: u64,
    big: bool,
) -> Result<(PixelData, u64), String> {
    use std::io::{Seek, SeekFrom};
    let mut read = |pos: u64, buf: &mut [u8]| -> Result<(), String> {
        f.seek(SeekFrom::Start(pos))
            .and_then(|_| f.read_exact(buf))
            .map_err(|e| format!("encapsulated pixel data: cannot read byte {pos}: {e}"))
    };
    let word = |b: &[u8]| {
        let a = [b[0], b[1], b[2], b[3]];
        if big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    };
    let half = |b: &[u8]| {
        if big {
            u16::from_be_bytes([b[0], b[1]])
        } else {
            u16::from_le_bytes([b[0], b[1]])
        }
    };
    let mut offsets = None;
    let mut frags = Vec::new();
    loop {
        if at + 8 > file_len {
            return Err(format!(
                "encapsulated pixel data end at byte {at} without a sequence delimiter"
            ));
        }
        let mut h = [0u8; 8];
        read(at, &mut h)?;
        let (group, elem, len) = (half(&h[..2]), half(&h[2..4]), word(&h[4..]));
        match (group, elem) {
            (0xfffe, 0xe0dd) => return Ok((PixelData::Encapsulated { offsets: offsets.unwrap_or_default(), fragments: frags }, at + 8)),
            (0xfffe, 0xe000) => {}
            _ => {
                return Err(format!(
                    "encapsulated pixel data: ({group:04X},{elem:04X}) at byte {at} where an item belongs"
                ))
            }
        }
        if len == UNDEFINED || at + 8 + len as u64 > file_len {
            return Err(format!(
                "encapsulated pixel data: the item at byte {at} declares {len} bytes, more than the {} left in the file",
                file_len.saturating_sub(at + 8)
            ));
        }
        if offsets.is_none() {
            // The first item is the basic offset table: one 32-bit offset per frame (or empty).
            if len % 4 != 0 {
                return Err(format!(
                    "basic offset table at byte {at} is {len} bytes, not a multiple of 4"
                ));
            }
            let mut t = vec![0u8; len as usize];
            read(at + 8, &mut t)?;
            offsets = Some(t.chunks_exact(4).map(word).collect());
        } else {
            if frags.len() >= MAX_FRAGMENTS {
                return Err(format!(
                    "encapsulated pixel data hold more than {MAX_FRAGMENTS} fragments"
                ));
            }
            frags.push((at + 8, len));
        }
        at += 8 + len as u64;
    }
}
