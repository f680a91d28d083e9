//! Readers for the scans clinics and labs produce: DICOM series, NIfTI-1, NRRD, MetaImage, raw, and the built-in
//! phantom `demo`. Every reader yields one [`Volume`] (voxels as `u16` with a [`ValueEncoding`](brickcast_volume::ValueEncoding)) and a
//! [`LoadReport`] of what was read and skipped.
//!
//! Headers are untrusted: every size is checked with checked arithmetic against [`ReadOptions::limit_bytes`]
//! before anything is allocated, and every failure is a [`FormatError`] that names the file and the field.
#![deny(unsafe_code)]

pub mod array;
mod convert;
mod dicom;
mod error;
mod metaimage;
mod nifti;
mod nrrd;
pub mod phantom;
mod raw;
mod util;
mod write;

use brickcast_volume::Volume;
pub use convert::{NonFinite, SampleType};
pub use dicom::TransferSyntax;
pub use error::{error_chain, FormatError};
use std::path::{Path, PathBuf};
pub use write::{write, write_type, WriteType};

/// Default allocation limit for one volume's storage, in bytes (16 GiB).
pub const DEFAULT_LIMIT_BYTES: u64 = 16 << 30;

/// Layout of a headerless raw file.
#[derive(Clone, Debug)]
pub struct RawSpec {
    /// Dimensions in voxels.
    pub dims: [usize; 3],
    /// Sample type on disk.
    pub sample: SampleType,
    /// True for big-endian samples.
    pub big_endian: bool,
}

/// Options shared by every reader.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// Which DICOM series to take (index into [`LoadReport::series`]); default: the one with the most slices.
    pub series: Option<usize>,
    /// Resample a DICOM series with variable slice spacing onto a uniform grid (default); when false, an error.
    pub resample: bool,
    /// Treat the input as a headerless raw file with this layout.
    pub raw: Option<RawSpec>,
    /// Voxel spacing in mm, overriding the file's (and required for raw input unless 1 mm is right).
    pub spacing: Option<[f64; 3]>,
    /// Largest volume storage to allocate, in bytes.
    pub limit_bytes: u64,
    /// Where a detached header's data files (NRRD `data file`, MetaImage `ElementDataFile`) must lie, links
    /// followed: the viewer's `--root`. `None` (the command line): wherever the header points, relative to its
    /// folder (`../raw/x.raw`) or absolute; the user named the header.
    pub data_root: Option<PathBuf>,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            series: None,
            resample: true,
            raw: None,
            spacing: None,
            limit_bytes: DEFAULT_LIMIT_BYTES,
            data_root: None,
        }
    }
}

/// One image series found in a DICOM folder.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SeriesInfo {
    /// SeriesInstanceUID.
    pub uid: String,
    /// SeriesDescription, if any.
    pub description: String,
    /// Number of slices (files) in the series.
    pub slices: usize,
    /// Columns × rows of its slices.
    pub size: [usize; 2],
}

/// What a load did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct LoadReport {
    /// `dicom`, `nifti`, `nrrd`, `metaimage`, `raw` or `phantom`.
    pub format: String,
    /// Sample type as stored in the file (`u16`, `i32`, ...).
    pub dtype: String,
    /// The rescale the file asked for (`value = raw * slope + intercept`).
    pub rescale: [f64; 2],
    /// Files whose data went into the volume.
    pub files_read: usize,
    /// Files looked at and not used, with the reason.
    pub files_skipped: Vec<(PathBuf, String)>,
    /// DICOM series found (empty for other formats).
    pub series: Vec<SeriesInfo>,
    /// Index of the chosen series in `series`.
    pub chosen_series: Option<usize>,
    /// The transfer syntax of a DICOM series (of its first slice); `None` for other formats.
    pub transfer_syntax: Option<TransferSyntax>,
    /// Things the user should know (resampling applied, gaps, ...).
    pub notes: Vec<String>,
    /// Surprises the user must be told about, on stderr and in the viewer's status: an orientation that was
    /// assumed, non-finite voxels.
    pub warnings: Vec<String>,
}

impl LoadReport {
    /// The report of a single-volume file format.
    pub(crate) fn file(
        format: &str,
        sample: SampleType,
        rescale: [f64; 2],
        files_read: usize,
    ) -> Self {
        Self {
            format: format.into(),
            dtype: sample.name().into(),
            rescale,
            files_read,
            ..Default::default()
        }
    }
}

/// Progress callback: `(done, total)` units of work.
pub type Progress<'a> = &'a (dyn Fn(u64, u64) + Sync);

/// Loads `input`: `demo` or `demo:XxYxZ`, a DICOM folder or file, `.nii`/`.nii.gz`, `.nrrd`/`.nhdr`,
/// `.mha`/`.mhd`, or a raw file when `opts.raw` is set.
pub fn load(
    input: &str,
    opts: &ReadOptions,
    progress: Progress<'_>,
) -> Result<(Volume, LoadReport), FormatError> {
    if let Some(rest) = input.strip_prefix("demo") {
        if rest.is_empty() || rest.starts_with(':') {
            let dims = phantom::parse_demo_dims(input)?;
            return phantom::load(dims, opts, progress);
        }
    }
    let path = Path::new(input);
    if let Some(spec) = &opts.raw {
        return raw::load(path, spec, opts);
    }
    let meta = std::fs::metadata(path).map_err(|e| FormatError::io(path, e))?;
    if meta.is_dir() {
        return dicom::load(path, opts, progress);
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if name.ends_with(".nii") || name.ends_with(".nii.gz") {
        nifti::load(path, opts)
    } else if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        nrrd::load(path, opts)
    } else if name.ends_with(".mha") || name.ends_with(".mhd") {
        metaimage::load(path, opts)
    } else {
        // Anything else is taken as one file of a DICOM series (its folder is searched for the rest).
        dicom::load(path, opts, progress)
    }
}

/// A progress callback that does nothing.
pub fn no_progress(_: u64, _: u64) {}
