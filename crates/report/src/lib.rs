//! [`Info`]: what `brickcast info --json` prints about a loaded scan, and the Python package's
//! `Volume.info`. One type, so the two cannot drift apart.
#![deny(unsafe_code)]
#![warn(missing_docs)]

use brickcast_accel::{AccelBytes, ClassifyMode};
use brickcast_formats::LoadReport;
use brickcast_render::{tf::Units, Renderer, TransferFunction};
use brickcast_volume::Volume;
use serde::Serialize;
use std::ops::Deref;

/// A loaded scan described: its file, geometry, values, bricks and acceleration memory.
#[derive(Clone, Debug, Serialize)]
pub struct Info {
    /// What was loaded (a path, `demo`, or `numpy`).
    pub input: String,
    /// The reader: `dicom`, `nifti`, `nrrd`, `metaimage`, `raw`, `phantom`, `numpy`.
    pub format: String,
    /// A DICOM series' transfer syntax (UID and name).
    pub transfer_syntax: Option<brickcast_formats::TransferSyntax>,
    /// Modality as the file states it.
    pub modality: Option<String>,
    /// Series or file description.
    pub description: Option<String>,
    /// Voxels along x, y, z.
    pub dims: [usize; 3],
    /// Voxel spacing, mm.
    pub spacing: [f64; 3],
    /// Voxel indices to patient coordinates (LPS, mm), row-major.
    pub world_from_voxel: [[f64; 4]; 4],
    /// Sample type of the source (`u16`, `i32`, `float32`, ...).
    pub dtype: String,
    /// Range of data values (HU for CT).
    pub value_range: [f64; 2],
    /// Range of stored `u16` values.
    pub stored_range: [u16; 2],
    /// `[slope, intercept]`: data value = stored × slope + intercept.
    pub encoding: [f64; 2],
    /// `[slope, intercept]` the file asked for: data value = raw × slope + intercept.
    pub rescale: [f64; 2],
    /// DICOM series found (empty for other formats).
    pub series: Vec<brickcast_formats::SeriesInfo>,
    /// Index of the chosen series in `series`.
    pub chosen_series: Option<usize>,
    /// Files whose data went into the volume.
    pub files_read: usize,
    /// Files looked at and not used.
    pub files_skipped: usize,
    /// The files not used, with the reason.
    pub skipped: Vec<(String, String)>,
    /// Things the user should know (resampling applied, quantization, ...).
    pub notes: Vec<String>,
    /// Surprises (an assumed orientation, non-finite voxels).
    pub warnings: Vec<String>,
    /// Seconds the load took.
    pub load_s: f64,
    /// Peak resident memory of the process right after loading, bytes.
    pub load_peak_rss_bytes: Option<u64>,
    /// Peak resident memory of the process after the acceleration structures are built (for a TF that shows
    /// every brick: the worst case), bytes.
    pub peak_rss_bytes: Option<u64>,
    /// `peak_rss_bytes` over the voxels' bytes (`voxel_bytes`).
    pub peak_rss_over_voxel_bytes: Option<f64>,
    /// Seconds the pre-processing (per-brick statistics) took.
    pub preprocess_s: f64,
    /// Bricks along x, y, z.
    pub bricks: [usize; 3],
    /// Bricks in all.
    pub brick_count: usize,
    /// Bytes of the voxels, 2 per voxel.
    pub voxel_bytes: u64,
    /// Bytes of the bricked storage, padding included.
    pub storage_bytes: u64,
    /// Bytes of each acceleration structure, every brick visible (the worst case).
    pub accel: AccelBytes,
    /// Their sum.
    pub accel_bytes: u64,
    /// Their sum as a percentage of `storage_bytes`.
    pub accel_percent: f64,
}

impl Info {
    /// Describes `vol`, loaded as `r` says in `load_s` seconds, whose pre-processing took `preprocess_s`
    /// and whose acceleration structures take `accel` ([`worst_case_accel`]). The memory fields are `None`
    /// and `input` empty: the caller knows them.
    pub fn new(
        vol: &Volume,
        r: &LoadReport,
        load_s: f64,
        preprocess_s: f64,
        accel: &AccelBytes,
    ) -> Self {
        let (lo, hi) = vol.stored_range();
        let (vlo, vhi) = vol.value_range();
        Self {
            input: String::new(),
            format: r.format.clone(),
            transfer_syntax: r.transfer_syntax.clone(),
            modality: vol.metadata.modality.clone(),
            description: vol.metadata.description.clone(),
            dims: vol.dims(),
            spacing: vol.spacing(),
            world_from_voxel: vol.world_from_voxel().m,
            dtype: r.dtype.clone(),
            value_range: [vlo, vhi],
            stored_range: [lo, hi],
            encoding: [vol.encoding().slope, vol.encoding().intercept],
            rescale: r.rescale,
            series: r.series.clone(),
            chosen_series: r.chosen_series,
            files_read: r.files_read,
            files_skipped: r.files_skipped.len(),
            skipped: r
                .files_skipped
                .iter()
                .map(|(p, w)| (p.display().to_string(), w.clone()))
                .collect(),
            notes: r.notes.clone(),
            warnings: r.warnings.clone(),
            load_s,
            load_peak_rss_bytes: None,
            peak_rss_bytes: None,
            peak_rss_over_voxel_bytes: None,
            preprocess_s,
            bricks: vol.bricks().brick_counts(),
            brick_count: vol.bricks().brick_count(),
            voxel_bytes: vol.voxel_bytes(),
            storage_bytes: vol.storage_bytes(),
            accel: *accel,
            accel_bytes: accel.total(),
            accel_percent: 100.0 * accel.total() as f64 / vol.storage_bytes() as f64,
        }
    }

    /// Sets the peak-memory fields: `at_load` measured right after loading, the current peak now.
    pub fn with_peak_memory(mut self, at_load: Option<u64>) -> Self {
        self.load_peak_rss_bytes = at_load;
        self.peak_rss_bytes = peak_rss_bytes();
        self.peak_rss_over_voxel_bytes = self
            .peak_rss_bytes
            .map(|p| p as f64 / self.voxel_bytes as f64);
        self
    }
}

/// The acceleration structures' bytes at their worst case: `r` prepared for a transfer function that shows
/// every brick. This changes `r`'s current classification (its cache keeps the earlier ones).
pub fn worst_case_accel<V: Deref<Target = Volume>>(r: &Renderer<V>) -> AccelBytes {
    let all = TransferFunction {
        name: "all".into(),
        units: Units::Fraction,
        opacity: vec![[0.0, 1.0]],
        color: vec![[0.0, 1.0, 1.0, 1.0]],
        shading: Default::default(),
        gradient_opacity: Vec::new(),
    };
    r.prepare(&all, ClassifyMode::Post, 1.0)
        .expect("a valid transfer function and step");
    r.accel_bytes()
}

/// Peak resident memory of this process so far (Linux `VmHWM`), bytes; `None` where the system does not say.
pub fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}
