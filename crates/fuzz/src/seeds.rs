//! Seeds: real headers from `../shared/data` with their voxel data cut to 8 × 8 × 8 (or a few slices), and
//! the presets and messages of the JSON targets.

use crate::mutate::Layout;
use crate::targets::Target;
use anyhow::{Context, Result};
use std::io::{Read, Write};
use std::path::Path;

/// One seed input.
pub(crate) struct Seed {
    /// The file name the input is written as (its extension picks the reader).
    pub name: String,
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// Bytes of header at its start (where most mutations go).
    pub head: usize,
    /// How its header is laid out.
    pub layout: Layout,
    /// Files the input refers to (detached data), written once beside it.
    pub companions: Vec<(String, Vec<u8>)>,
}

fn seed(name: &str, bytes: Vec<u8>, head: usize, layout: Layout) -> Seed {
    Seed {
        name: name.into(),
        head: head.min(bytes.len()),
        bytes,
        layout,
        companions: Vec::new(),
    }
}

fn read(data: &Path, rel: &str) -> Result<Vec<u8>> {
    let p = data.join(rel);
    std::fs::read(&p).with_context(|| format!("reading seed {}", p.display()))
}

fn gunzip(bytes: &[u8]) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(bytes).read_to_end(&mut out)?;
    Ok(out)
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).expect("in memory");
    e.finish().expect("in memory")
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).expect("in memory");
    e.finish().expect("in memory")
}

/// A voxel pattern of `n` bytes (a ramp, so that value ranges are not empty).
fn voxels(n: usize) -> Vec<u8> {
    (0..n).map(|i| (i * 7 % 251) as u8).collect()
}

/// The text header of a NRRD or MetaImage file: up to the blank line (NRRD) or the `ElementDataFile` line.
fn text_header(bytes: &[u8], end_marker: &[u8]) -> Result<String> {
    let end = bytes
        .windows(end_marker.len())
        .position(|w| w == end_marker)
        .context("no end of header")?
        + end_marker.len();
    Ok(String::from_utf8_lossy(&bytes[..end]).into_owned())
}

/// Replaces the value of `key` (`key: v` or `Key = v` lines), adding the line if it is missing.
fn set_line(header: &str, key: &str, sep: &str, value: &str) -> String {
    let mut found = false;
    let mut out: Vec<String> = header
        .lines()
        .map(|l| {
            if l.trim_start().starts_with(key)
                && l[l.find(key).unwrap_or(0) + key.len()..]
                    .trim_start()
                    .starts_with(sep.trim())
            {
                found = true;
                format!("{key}{sep}{value}")
            } else {
                l.to_string()
            }
        })
        .collect();
    if !found {
        // Before the header's last line (NRRD's blank line, MetaImage's ElementDataFile).
        let at = out.len().saturating_sub(1);
        out.insert(at, format!("{key}{sep}{value}"));
    }
    let mut s = out.join("\n");
    s.push('\n');
    s
}

fn nrrd_type_size(header: &str) -> usize {
    let t = header
        .lines()
        .find_map(|l| l.strip_prefix("type:"))
        .unwrap_or("short")
        .trim();
    match t {
        "uchar" | "unsigned char" | "uint8" | "signed char" | "int8" | "char" => 1,
        "short" | "ushort" | "unsigned short" | "int16" | "uint16" | "short int" => 2,
        "double" | "int64" | "uint64" => 8,
        _ => 4,
    }
}

fn met_type_size(header: &str) -> usize {
    let t = header
        .lines()
        .find_map(|l| l.split_once('=').filter(|(k, _)| k.trim() == "ElementType"))
        .map(|(_, v)| v.trim())
        .unwrap_or("MET_SHORT");
    match t {
        "MET_UCHAR" | "MET_CHAR" => 1,
        "MET_SHORT" | "MET_USHORT" => 2,
        "MET_DOUBLE" => 8,
        _ => 4,
    }
}

/// A NIfTI-1 file from a real header (extensions included) with dims set to 8 × 8 × 8.
fn nifti_small(full: &[u8]) -> Result<Vec<u8>> {
    anyhow::ensure!(full.len() >= 352, "NIfTI seed too short");
    let vox_offset = f32::from_le_bytes(full[108..112].try_into()?) as usize;
    let bitpix = i16::from_le_bytes(full[72..74].try_into()?) as usize;
    let start = vox_offset.max(352).min(full.len());
    let mut out = full[..start].to_vec();
    for (k, v) in [(40, 3i16), (42, 8), (44, 8), (46, 8), (48, 1)] {
        out[k..k + 2].copy_from_slice(&v.to_le_bytes());
    }
    out.extend(voxels(512 * bitpix.max(8) / 8));
    Ok(out)
}

/// The seeds of `target`.
pub(crate) fn seeds(target: Target, data: &Path) -> Result<Vec<Seed>> {
    Ok(match target {
        Target::Dicom => {
            let mut v = Vec::new();
            for f in [
                "MR_small.dcm",
                "MR_small_bigendian.dcm",
                "MR_small_implicit.dcm",
                "CT_small.dcm",
                "rtdose.dcm",
                "MR_small_RLE.dcm",
                "693_J2KI.dcm",
                // Issue #13: every codec's codestream is mutated too (a quarter of the edits land past the
                // header, in the fragments).
                "MR_small_jp2klossless.dcm",
                "MR_small_jpeg_ls_lossless.dcm",
                "rtdose_rle.dcm",
            ] {
                let b = read(data, &format!("pydicom-codec-samples/{f}"))?;
                v.push(seed("x.dcm", b, 4096, Layout::Binary));
            }
            v
        }
        Target::Nifti => {
            let mut v = Vec::new();
            for f in ["totalseg-ct-nifti/example_seg.nii.gz", "prism-avm-cta-nifti/AVM.nii.gz"] {
                let small = nifti_small(&gunzip(&read(data, f)?)?)?;
                v.push(seed("x.nii.gz", gzip(&small), 64, Layout::Binary));
                v.push(seed("x.nii", small, 352, Layout::Binary));
            }
            v
        }
        Target::Nrrd => {
            let b = read(data, "pyradiomics-brain-mr-nrrd/brain1_label.nrrd")?;
            let h = text_header(&b, b"\n\n")?;
            let h = set_line(&h, "sizes", ": ", "8 8 8");
            let n = 512 * nrrd_type_size(&h);
            let raw = set_line(&h, "encoding", ": ", "raw");
            let raw = format!("{}\n", raw.trim_end());
            let gz = format!("{}\n", set_line(&h, "encoding", ": ", "gzip").trim_end());
            let mut v = vec![
                seed("x.nrrd", [raw.as_bytes(), b"\n", &voxels(n)].concat(), raw.len(), Layout::Text),
                seed(
                    "x.nrrd",
                    [gz.as_bytes(), b"\n", &gzip(&voxels(n))].concat(),
                    gz.len(),
                    Layout::Text,
                ),
            ];
            // A detached header over four of its real slices.
            let q = String::from_utf8(read(data, "vtk-headsq-raw/quarter.nhdr")?)?;
            let q = set_line(&q, "sizes", ": ", "64 64 4");
            let q = set_line(&q, "data file", ": ", "quarter.%d 1 4 1");
            let mut s = seed("quarter.nhdr", q.clone().into_bytes(), q.len(), Layout::Text);
            for i in 1..=4 {
                let name = format!("quarter.{i}");
                s.companions
                    .push((name.clone(), read(data, &format!("vtk-headsq-raw/{name}"))?));
            }
            v.push(s);
            v
        }
        Target::MetaImage => {
            let b = read(data, "vtkjs-lidc2-ct-mha/LIDC2.mha")?;
            let h = text_header(&b, b"ElementDataFile = LOCAL\n")?;
            let h = set_line(&h, "DimSize", " = ", "8 8 8");
            let n = 512 * met_type_size(&h);
            let plain = set_line(&h, "CompressedData", " = ", "False");
            let plain: String = plain
                .lines()
                .filter(|l| !l.starts_with("CompressedDataSize"))
                .map(|l| format!("{l}\n"))
                .collect();
            let z = zlib(&voxels(n));
            let packed = set_line(&h, "CompressedDataSize", " = ", &z.len().to_string());
            let detached = plain.replace("ElementDataFile = LOCAL", "ElementDataFile = x.raw");
            let mut d = seed("x.mhd", detached.clone().into_bytes(), detached.len(), Layout::Text);
            d.companions.push(("x.raw".into(), voxels(n)));
            vec![
                seed("x.mha", [plain.as_bytes(), &voxels(n)].concat(), plain.len(), Layout::Text),
                seed("x.mha", [packed.as_bytes(), &z].concat(), packed.len(), Layout::Text),
                d,
            ]
        }
        Target::Raw => {
            // 8 bytes of layout (see `targets::raw_spec`), then the file's bytes.
            let mut v = Vec::new();
            for (ty, size) in [(2u8, 2usize), (0, 1), (6, 4), (3, 2), (7, 8)] {
                let mut b = vec![8, 8, 8, ty, 0, 0, 0, 0];
                b.extend(voxels(512 * size));
                v.push(seed("x.raw", b, 8, Layout::Binary));
            }
            // Floats with NaN and infinities among them.
            let mut b = vec![4, 4, 4, 6, 0, 0, 0, 0];
            for i in 0..64 {
                let f = match i % 9 {
                    0 => f32::NAN,
                    4 => f32::INFINITY,
                    7 => f32::NEG_INFINITY,
                    _ => i as f32,
                };
                b.extend(f.to_le_bytes());
            }
            v.push(seed("x.raw", b, 8, Layout::Binary));
            v
        }
        Target::Tf => brickcast_render::tf::PRESETS
            .iter()
            .map(|p| {
                let json = brickcast_render::TransferFunction::preset(p)
                    .expect("a preset")
                    .to_json();
                seed("tf.json", json.into_bytes(), usize::MAX, Layout::Text)
            })
            .collect(),
        Target::Protocol => [
            r#"{"type":"view","id":3,"camera":{"azimuth":30.5,"elevation":-10,"roll":0,"zoom":"fit","pan":[4,-2]},"width":32,"height":24,"interactive":true}"#,
            r#"{"type":"view","id":4,"camera":{"azimuth":-720,"zoom":2.5},"width":16,"height":16}"#,
            r#"{"type":"settings","request":{"step":0.75,"gradient":"sobel","shading":false,"classification":"pre","skip":"octree","gradient_cache":"cell","isa":"scalar"}}"#,
            r#"{"type":"settings","request":{"ert":0.9,"tile":16,"threads":1}}"#,
            r#"{"type":"tf","tf":{"name":"t","units":"fraction","opacity":[[0.2,0],[0.9,0.8]],"color":[[0,1,0.5,0.2],[1,1,1,1]],"shading":{"ambient":0.1,"diffuse":0.7,"specular":0.2,"shininess":16}}}"#,
            r#"{"type":"list","dir":"scans/ct"}"#,
            r#"{"type":"open","path":":demo"}"#,
        ]
        .iter()
        .map(|m| seed("msg.json", m.as_bytes().to_vec(), usize::MAX, Layout::Text))
        .collect(),
    })
}
