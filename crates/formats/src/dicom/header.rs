//! Pass 1 of a DICOM load: one file's header becomes one slice header per frame (a single-frame slice, or every
//! frame of a multi-frame file: RT dose grids, Enhanced CT/MR).

use super::guard::{self, PixelData, PixelSpan};
use super::syntax::{self, Encoding, TransferSyntax};
use dicom_core::Tag;
use dicom_dictionary_std::tags;
use dicom_object::{DefaultDicomObject, InMemDicomObject, OpenFileOptions};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// SOP classes that never hold a slice of a volume.
const NOT_IMAGE_SOP: &[(&str, &str)] = &[
    ("1.2.840.10008.1.3.10", "DICOMDIR (media storage directory)"),
    ("1.2.840.10008.5.1.4.1.1.7", "secondary capture"),
    ("1.2.840.10008.5.1.4.1.1.88.11", "structured report"),
    ("1.2.840.10008.5.1.4.1.1.88.22", "structured report"),
    ("1.2.840.10008.5.1.4.1.1.88.33", "structured report"),
];
/// Most frames accepted in one file.
const MAX_FRAMES: usize = 1 << 16;

/// What one file's header says about its pixel data, shared by its frames.
#[derive(Debug)]
pub(crate) struct FileInfo {
    pub path: PathBuf,
    pub ts: TransferSyntax,
    pub encoding: Encoding,
    pub rows: usize,
    pub cols: usize,
    /// 8, 16 or 32.
    pub bits_allocated: u16,
    pub bits_stored: u16,
    pub signed: bool,
    /// Where the pixel data lie (from the pre-scan; `None` in a deflated data set).
    pub pixel: PixelSpan,
    /// NumberOfFrames (1 for single-frame files).
    pub frames: usize,
    /// For encapsulated pixel data: the fragments of each frame.
    pub frame_fragments: Vec<Range<usize>>,
}

/// One slice of a volume: a single-frame file, or one frame of a multi-frame file.
#[derive(Clone, Debug)]
pub(crate) struct SliceHeader {
    pub file: Arc<FileInfo>,
    /// Frame index in the file (0 for single-frame files).
    pub frame: usize,
    /// SeriesInstanceUID, plus `#` and the stack key where one file holds several images per position.
    pub series_uid: String,
    pub description: String,
    pub modality: String,
    pub slope: f64,
    pub intercept: f64,
    pub ipp: [f64; 3],
    pub iop: [f64; 6],
    pub pixel_spacing: [f64; 2],
}

impl SliceHeader {
    pub fn path(&self) -> &Path {
        &self.file.path
    }
    /// `file` or `file frame N` for messages.
    pub fn name(&self) -> String {
        if self.file.frames == 1 {
            self.path().display().to_string()
        } else {
            format!("{} frame {}", self.path().display(), self.frame)
        }
    }
}

impl FileInfo {
    /// Bytes of one uncompressed frame.
    pub fn frame_bytes(&self) -> usize {
        self.rows * self.cols * (self.bits_allocated / 8) as usize
    }
}

pub(crate) fn trim(s: &str) -> String {
    s.trim_matches(|c: char| c == '\0' || c.is_whitespace())
        .to_string()
}

/// An element's value as text; a UN element (a VR some writers leave unknown) is read as the text it holds.
fn text(e: &dicom_object::mem::InMemElement) -> Option<String> {
    if e.vr() == dicom_core::VR::UN {
        let b = e.to_bytes().ok()?;
        return Some(String::from_utf8_lossy(&b).into_owned());
    }
    e.to_str().ok().map(|s| s.into_owned())
}

fn get_str(obj: &InMemDicomObject, tag: Tag) -> Option<String> {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(text)
        .map(|s| trim(&s))
}
fn get_f64s(obj: &InMemDicomObject, tag: Tag) -> Option<Vec<f64>> {
    let e = obj.element_opt(tag).ok().flatten()?;
    if e.vr() == dicom_core::VR::UN {
        // Numbers as text (DS, IS): the dictionary's VR of every numeric tag read here.
        return text(e)?
            .split('\\')
            .map(|v| trim(v).parse::<f64>().ok())
            .collect();
    }
    e.to_multi_float64().ok()
}
fn get_f64(obj: &InMemDicomObject, tag: Tag) -> Option<f64> {
    get_f64s(obj, tag).and_then(|v| v.first().copied())
}
fn get_u16(obj: &InMemDicomObject, tag: Tag) -> Option<u16> {
    let e = obj.element_opt(tag).ok().flatten()?;
    if e.vr() == dicom_core::VR::UN {
        // US in the data set's little-endian byte order.
        let b = e.to_bytes().ok()?;
        return (b.len() == 2).then(|| u16::from_le_bytes([b[0], b[1]]));
    }
    e.to_int::<u16>().ok()
}
/// The items of a sequence.
fn items(obj: &InMemDicomObject, tag: Tag) -> &[InMemDicomObject] {
    obj.element_opt(tag)
        .ok()
        .flatten()
        .and_then(|e| e.items())
        .unwrap_or(&[])
}
/// The first item of a sequence.
fn item(obj: &InMemDicomObject, tag: Tag) -> Option<&InMemDicomObject> {
    items(obj, tag).first()
}

pub(crate) fn tag_name(tag: Tag) -> String {
    format!("({:04X},{:04X})", tag.group(), tag.element())
}

/// Opens a file after the pre-scan; `header_only` stops before the pixel data. Returns the object, where
/// its pixel data lie, and its transfer syntax with the way to read it.
pub(crate) fn open(
    path: &Path,
    header_only: bool,
) -> Result<(DefaultDicomObject, PixelSpan, TransferSyntax, Encoding), String> {
    let (pixel, uid) = guard::check(path)?;
    // A syntax brickcast cannot read is refused by its name, before dicom-rs (which refuses UIDs it does not
    // know by the UID alone).
    let (ts, encoding) = syntax::lookup(&uid);
    let Some(encoding) = encoding else {
        return Err(syntax::refusal(&ts));
    };
    let opts = OpenFileOptions::new();
    let opts = if header_only {
        opts.read_until(tags::PIXEL_DATA)
    } else {
        opts
    };
    // A malformed file must never take the process down: a parser panic becomes "not readable".
    let r = std::panic::catch_unwind(|| opts.open_file(path));
    match r {
        Ok(Ok(o)) => Ok((o, pixel, ts, encoding)),
        Ok(Err(e)) => Err(format!("not a readable DICOM file: {e}")),
        Err(_) => Err("not a readable DICOM file: the parser failed".into()),
    }
}

/// Which fragments make each frame: by the basic offset table, one fragment per frame, or all fragments for
/// a single frame.
fn frame_fragments(
    frames: usize,
    offsets: &[u32],
    fragments: &[(u64, u32)],
) -> Result<Vec<Range<usize>>, String> {
    if fragments.is_empty() {
        return Err("encapsulated pixel data hold no fragments".into());
    }
    if frames == 1 {
        return Ok(std::iter::once(0..fragments.len()).collect());
    }
    if !offsets.is_empty() {
        if offsets.len() != frames {
            return Err(format!(
                "the basic offset table has {} entries for {frames} frames",
                offsets.len()
            ));
        }
        // Offsets count from the first fragment's item header: each fragment is 8 header bytes plus its value.
        let mut starts = Vec::with_capacity(frames);
        let (mut at, mut k) = (0u64, 0usize);
        for (i, &o) in offsets.iter().enumerate() {
            while k < fragments.len() && at < o as u64 {
                at += 8 + fragments[k].1 as u64;
                k += 1;
            }
            if at != o as u64 || k >= fragments.len() || starts.last().is_some_and(|&s| s >= k) {
                return Err(format!(
                    "basic offset table entry {i} ({o}) is not the start of a fragment"
                ));
            }
            starts.push(k);
        }
        let ends = starts[1..].iter().copied().chain([fragments.len()]);
        return Ok(starts
            .iter()
            .copied()
            .zip(ends)
            .map(|(a, b)| a..b)
            .collect());
    }
    if fragments.len() == frames {
        return Ok((0..frames).map(|i| i..i + 1).collect());
    }
    Err(format!(
        "{} fragments for {frames} frames and no basic offset table: cannot tell the frames apart",
        fragments.len()
    ))
}

/// The geometry and value transform of one frame.
struct FrameGeometry {
    ipp: [f64; 3],
    iop: [f64; 6],
    ps: [f64; 2],
    slope: f64,
    intercept: f64,
    /// Separates images at the same positions (stack, frame type, echo, time); empty for most files.
    stack: String,
}

/// Reads the geometry of frame `i` of `frames`: the per-frame functional group, else the shared one, else the
/// top-level attribute.
/// `per` is the frame's item of PerFrameFunctionalGroupsSequence, `shared` that of the shared groups.
fn frame_geometry(
    obj: &InMemDicomObject,
    per: Option<&InMemDicomObject>,
    shared: Option<&InMemDicomObject>,
    i: usize,
    frames: usize,
    grid_offsets: Option<&[f64]>,
) -> Result<FrameGeometry, String> {
    // The functional group macro `seq` of this frame (per-frame first, then shared).
    let group = |seq: Tag| {
        per.and_then(|p| item(p, seq))
            .or_else(|| shared.and_then(|s| item(s, seq)))
    };
    let from = |seq: Tag, tag: Tag| {
        group(seq)
            .and_then(|g| get_f64s(g, tag))
            .or_else(|| get_f64s(obj, tag))
    };
    let ipp = from(tags::PLANE_POSITION_SEQUENCE, tags::IMAGE_POSITION_PATIENT)
        .ok_or("no ImagePositionPatient (0020,0032): not a slice of a volume")?;
    let iop = from(
        tags::PLANE_ORIENTATION_SEQUENCE,
        tags::IMAGE_ORIENTATION_PATIENT,
    )
    .ok_or("no ImageOrientationPatient (0020,0037): not a slice of a volume")?;
    let ps = from(tags::PIXEL_MEASURES_SEQUENCE, tags::PIXEL_SPACING)
        .ok_or("no PixelSpacing (0028,0030)")?;
    if ipp.len() != 3 || iop.len() != 6 || ps.len() != 2 {
        return Err(
            "ImagePositionPatient, ImageOrientationPatient or PixelSpacing has the wrong number of values".into(),
        );
    }
    let mut ipp = [ipp[0], ipp[1], ipp[2]];
    let iop = [iop[0], iop[1], iop[2], iop[3], iop[4], iop[5]];
    if let Some(g) = grid_offsets {
        // RT dose: frame i lies GridFrameOffsetVector[i] − [0] mm from the first along the normal.
        let n = super::cross([iop[0], iop[1], iop[2]], [iop[3], iop[4], iop[5]]);
        let d = g[i] - g[0];
        ipp = [ipp[0] + n[0] * d, ipp[1] + n[1] * d, ipp[2] + n[2] * d];
    }
    let pvt = tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE;
    let first = |v: Vec<f64>| v.first().copied();
    let slope = from(pvt, tags::RESCALE_SLOPE)
        .and_then(first)
        .unwrap_or(1.0);
    let intercept = from(pvt, tags::RESCALE_INTERCEPT)
        .and_then(first)
        .unwrap_or(0.0);
    // Images that share positions in one file: stack, frame type (magnitude/phase), echo, time.
    let mut stack = Vec::new();
    if frames > 1 {
        let content = group(tags::FRAME_CONTENT_SEQUENCE);
        if let Some(s) = content.and_then(|c| get_str(c, tags::STACK_ID)) {
            stack.push(format!("stack {s}"));
        }
        for seq in [
            tags::MR_IMAGE_FRAME_TYPE_SEQUENCE,
            tags::CT_IMAGE_FRAME_TYPE_SEQUENCE,
        ] {
            if let Some(t) = group(seq).and_then(|g| get_str(g, tags::FRAME_TYPE)) {
                stack.push(t.replace('\\', "/"));
            }
        }
        if let Some(e) =
            group(tags::MR_ECHO_SEQUENCE).and_then(|g| get_f64(g, tags::EFFECTIVE_ECHO_TIME))
        {
            stack.push(format!("TE {e}"));
        }
        if let Some(t) = content.and_then(|c| get_str(c, tags::TEMPORAL_POSITION_INDEX)) {
            stack.push(format!("time {t}"));
        }
    }
    Ok(FrameGeometry {
        ipp,
        iop,
        ps: [ps[0], ps[1]],
        slope,
        intercept,
        stack: stack.join(" "),
    })
}

/// Pass 1 on one file: its slices (one per frame) or the reason to skip it.
pub(crate) fn read_file(path: &Path) -> Result<Vec<SliceHeader>, String> {
    let (obj, pixel, ts, encoding) = open(path, true)?;
    let sop = trim(&obj.meta().media_storage_sop_class_uid);
    if let Some((_, why)) = NOT_IMAGE_SOP.iter().find(|(uid, _)| *uid == sop) {
        return Err(format!("{why}, not a slice"));
    }
    let rows = get_u16(&obj, tags::ROWS).ok_or("no Rows (0028,0010): not an image")? as usize;
    let cols = get_u16(&obj, tags::COLUMNS).ok_or("no Columns (0028,0011): not an image")? as usize;
    if rows == 0 || cols == 0 {
        return Err("Rows or Columns is zero".into());
    }
    let spp = get_u16(&obj, tags::SAMPLES_PER_PIXEL).unwrap_or(1);
    if spp != 1 {
        return Err(format!("SamplesPerPixel {spp} (colour image), not a slice"));
    }
    let frames = match get_str(&obj, tags::NUMBER_OF_FRAMES) {
        None => 1,
        Some(s) if s.is_empty() => 1,
        Some(s) => match s.parse::<usize>() {
            Ok(n) if (1..=MAX_FRAMES).contains(&n) => n,
            _ => {
                return Err(format!(
                    "NumberOfFrames (0028,0008) {s:?} is not 1..{MAX_FRAMES}"
                ))
            }
        },
    };
    let bits_allocated =
        get_u16(&obj, tags::BITS_ALLOCATED).ok_or("no BitsAllocated (0028,0100)")?;
    if !matches!(bits_allocated, 8 | 16 | 32) {
        return Err(format!(
            "BitsAllocated {bits_allocated} is not supported (8, 16 or 32)"
        ));
    }
    let bits_stored = get_u16(&obj, tags::BITS_STORED).unwrap_or(bits_allocated);
    if bits_stored == 0 || bits_stored > bits_allocated {
        return Err(format!(
            "BitsStored {bits_stored} does not fit BitsAllocated {bits_allocated}"
        ));
    }
    let mut info = FileInfo {
        path: path.to_path_buf(),
        ts,
        encoding,
        rows,
        cols,
        bits_allocated,
        bits_stored,
        signed: get_u16(&obj, tags::PIXEL_REPRESENTATION).unwrap_or(0) == 1,
        pixel,
        frames,
        frame_fragments: Vec::new(),
    };
    // The pixel data must be what the transfer syntax says, and hold every frame.
    match (&info.pixel, encoding) {
        (Some(PixelData::Native { len, .. }), Encoding::Native { .. }) => {
            let need = (info.frame_bytes() as u64).saturating_mul(frames as u64);
            if (*len as u64) < need {
                return Err(format!(
                    "PixelData (7FE0,0010) holds {len} bytes; {frames} frame(s) of {cols}x{rows} need {need}"
                ));
            }
        }
        (Some(PixelData::Encapsulated { offsets, fragments }), Encoding::Encapsulated(_)) => {
            info.frame_fragments = frame_fragments(frames, offsets, fragments)?;
        }
        (None, Encoding::Deflated) if frames == 1 => {}
        (None, Encoding::Deflated) => {
            return Err("multi-frame deflated data sets are not supported".into())
        }
        (None, _) => return Err("no PixelData (7FE0,0010): not an image".into()),
        (Some(PixelData::Native { .. }), _) => {
            return Err(format!(
                "native pixel data in a file of transfer syntax {} ({}), which encapsulates them",
                info.ts.uid, info.ts.name
            ))
        }
        (Some(PixelData::Encapsulated { .. }), _) => {
            return Err(format!(
                "encapsulated pixel data in a file of transfer syntax {} ({})",
                info.ts.uid, info.ts.name
            ))
        }
    }
    let grid = get_f64s(&obj, tags::GRID_FRAME_OFFSET_VECTOR);
    let grid = match grid {
        Some(g) if frames > 1 => {
            if g.len() != frames || g.iter().any(|v| !v.is_finite()) {
                return Err(format!(
                    "GridFrameOffsetVector (3004,000C) has {} values for {frames} frames",
                    g.len()
                ));
            }
            Some(g)
        }
        _ => None,
    };
    let per_frame = items(&obj, tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE);
    if !per_frame.is_empty() && per_frame.len() != frames {
        return Err(format!(
            "PerFrameFunctionalGroupsSequence (5200,9230) has {} items for {frames} frames",
            per_frame.len()
        ));
    }
    let shared = item(&obj, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
    if frames > 1 && grid.is_none() && per_frame.is_empty() {
        return Err(format!(
            "multi-frame image ({frames} frames) without per-frame positions (no PerFrameFunctionalGroupsSequence \
             or GridFrameOffsetVector)"
        ));
    }
    // RT dose: stored values × DoseGridScaling are Gy.
    let dose_scaling = get_f64(&obj, tags::DOSE_GRID_SCALING).unwrap_or(1.0);
    if !dose_scaling.is_finite() || dose_scaling <= 0.0 {
        return Err(format!(
            "DoseGridScaling (3004,000E) {dose_scaling} is not usable"
        ));
    }
    let series_uid = get_str(&obj, tags::SERIES_INSTANCE_UID).unwrap_or_default();
    let description = get_str(&obj, tags::SERIES_DESCRIPTION).unwrap_or_default();
    let modality = get_str(&obj, tags::MODALITY).unwrap_or_default();
    let file = Arc::new(info);
    let mut out = Vec::with_capacity(frames);
    for i in 0..frames {
        let g = frame_geometry(&obj, per_frame.get(i), shared, i, frames, grid.as_deref())?;
        if g.ipp
            .iter()
            .chain(&g.iop)
            .chain(&g.ps)
            .any(|v| !v.is_finite())
            || g.ps.iter().any(|v| *v <= 0.0)
        {
            return Err("geometry tags hold non-finite or non-positive values".into());
        }
        let slope = g.slope * dose_scaling;
        if !slope.is_finite() || slope == 0.0 || !g.intercept.is_finite() {
            return Err(format!(
                "RescaleSlope {} / RescaleIntercept {} are not usable",
                g.slope, g.intercept
            ));
        }
        let (series_uid, description) = if g.stack.is_empty() {
            (series_uid.clone(), description.clone())
        } else {
            (
                format!("{series_uid}#{}", g.stack),
                format!("{description} [{}]", g.stack).trim().to_string(),
            )
        };
        out.push(SliceHeader {
            file: file.clone(),
            frame: i,
            series_uid,
            description,
            modality: modality.clone(),
            slope,
            intercept: g.intercept,
            ipp: g.ipp,
            iop: g.iop,
            pixel_spacing: g.ps,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_by_offset_table_by_count_or_one() {
        let frags = [(100, 10), (118, 6), (132, 20), (160, 4)];
        assert_eq!(frame_fragments(1, &[], &frags).unwrap(), vec![(0..4)]);
        assert_eq!(
            frame_fragments(4, &[], &frags).unwrap(),
            [0..1, 1..2, 2..3, 3..4]
        );
        // Offsets 0, 18+14=32 (the third fragment): frames of 2 and 2 fragments.
        assert_eq!(frame_fragments(2, &[0, 32], &frags).unwrap(), [0..2, 2..4]);
        assert!(frame_fragments(2, &[0, 31], &frags).is_err());
        assert!(frame_fragments(2, &[0, 0], &frags).is_err());
        assert!(frame_fragments(2, &[0, 1000], &frags).is_err());
        assert!(frame_fragments(3, &[], &frags).is_err());
        assert!(frame_fragments(1, &[], &[]).is_err());
    }
}
