//! The INPUT argument and reader options shared by every command, and `info`'s report.

use anyhow::Result;
use brickcast_formats::{LoadReport, RawSpec, ReadOptions, SampleType};
use brickcast_volume::Volume;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

#[derive(Args, Clone)]
pub(crate) struct InputArgs {
    /// A DICOM folder or file, .nii/.nii.gz, .nrrd/.nhdr, .mha/.mhd, a raw file (with --raw-dims), or `demo` /
    /// `demo:XxYxZ` for the built-in phantom.
    #[arg(default_value = "demo")]
    pub input: String,
    /// DICOM: which series (as listed by `info`; default: the one with the most slices).
    #[arg(long)]
    pub series: Option<usize>,
    /// DICOM: refuse variable slice spacing instead of resampling it.
    #[arg(long)]
    pub no_resample: bool,
    /// Raw input: dimensions X,Y,Z.
    #[arg(long, value_parser = parse_dims3)]
    pub raw_dims: Option<[usize; 3]>,
    /// Raw input: sample type (u8, i8, u16, i16, u32, i32, f32, f64).
    #[arg(long, default_value = "u16")]
    pub raw_type: String,
    /// Raw input: byte order (little or big).
    #[arg(long, default_value = "little")]
    pub raw_endian: String,
    /// Voxel spacing SX,SY,SZ in mm (overrides the file's; for raw input).
    #[arg(long, value_parser = parse_spacing)]
    pub spacing: Option<[f64; 3]>,
    /// Largest volume to allocate, in MiB.
    #[arg(long, default_value_t = brickcast_formats::DEFAULT_LIMIT_BYTES >> 20)]
    pub max_mib: u64,
}

fn parse_dims3(s: &str) -> Result<[usize; 3], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|t| t.trim().parse::<usize>().map_err(|e| format!("`{t}`: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if *x > 0 && *y > 0 && *z > 0 => Ok([*x, *y, *z]),
        _ => Err(format!("`{s}` is not X,Y,Z with positive sizes")),
    }
}

fn parse_spacing(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|e| format!("`{t}`: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if [x, y, z].iter().all(|v| v.is_finite() && **v > 0.0) => Ok([*x, *y, *z]),
        _ => Err(format!(
            "`{s}` is not SX,SY,SZ with finite positive spacings"
        )),
    }
}

/// Loads `input`, with a progress bar on stderr when it is a terminal.
fn load_with_bar(
    input: &str,
    opts: &ReadOptions,
) -> Result<(Volume, LoadReport), brickcast_formats::FormatError> {
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new(0);
        b.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {elapsed}")
                .expect("template")
                .progress_chars("=> "),
        );
        b.set_message(format!("loading {input}"));
        // Only shown for loads that last: indicatif draws after the first tick.
        b.enable_steady_tick(std::time::Duration::from_millis(500));
        Some(b)
    } else {
        None
    };
    let progress = |done: u64, total: u64| {
        if let Some(b) = &bar {
            b.set_length(total);
            b.set_position(done);
        }
    };
    let r = brickcast_formats::load(input, opts, &progress);
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    r
}

/// Loads the segmentation at `path` (any format the readers take) and places it on `scan`'s grid by world
/// coordinates.
pub(crate) fn load_labels(
    path: &std::path::Path,
    scan: &Volume,
    max_mib: u64,
) -> Result<brickcast_render::LabelVolume> {
    use anyhow::Context;
    let opts = ReadOptions {
        limit_bytes: max_mib.saturating_mul(1 << 20),
        ..Default::default()
    };
    let name = path.to_string_lossy();
    let (labels, report) =
        load_with_bar(&name, &opts).with_context(|| format!("--labels {name}"))?;
    for w in &report.warnings {
        eprintln!("brickcast: warning: --labels: {w}");
    }
    brickcast_render::LabelVolume::place(scan, &labels).with_context(|| format!("--labels {name}"))
}

impl InputArgs {
    pub(crate) fn options(&self) -> Result<ReadOptions> {
        let raw = match self.raw_dims {
            Some(dims) => {
                let Some(sample) = SampleType::parse(&self.raw_type) else {
                    crate::usage!(
                        "--raw-type `{}` is not one of u8, i8, u16, i16, u32, i32, f32, f64",
                        self.raw_type
                    )
                };
                let big_endian = match self.raw_endian.as_str() {
                    "little" => false,
                    "big" => true,
                    o => crate::usage!("--raw-endian `{o}` is neither little nor big"),
                };
                Some(RawSpec {
                    dims,
                    sample,
                    big_endian,
                })
            }
            None => None,
        };
        Ok(ReadOptions {
            series: self.series,
            resample: !self.no_resample,
            raw,
            spacing: self.spacing,
            limit_bytes: self.max_mib.saturating_mul(1 << 20),
            data_root: None,
        })
    }

    /// Loads the input, with a progress bar on stderr when it is a terminal.
    pub(crate) fn load(&self) -> Result<(Volume, LoadReport)> {
        let opts = self.options()?;
        let r = load_with_bar(&self.input, &opts);
        let (vol, report) = r?;
        for w in &report.warnings {
            eprintln!("brickcast: warning: {w}");
        }
        Ok((vol, report))
    }
}

/// Seconds to read every file under `input` (a file or a folder, recursively) into memory, in parallel: the
/// floor a loader of the same bytes is compared with. `None` for inputs that are not files (`demo`).
pub(crate) fn raw_read_seconds(input: &str) -> Option<f64> {
    use rayon::prelude::*;
    let p = std::path::Path::new(input);
    let mut files = Vec::new();
    fn walk(d: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
        if let Ok(rd) = std::fs::read_dir(d) {
            for e in rd.flatten() {
                match e.file_type() {
                    Ok(t) if t.is_dir() => walk(&e.path(), out),
                    Ok(t) if t.is_file() => out.push(e.path()),
                    _ => {}
                }
            }
        }
    }
    if p.is_dir() {
        walk(p, &mut files);
    } else if p.is_file() {
        files.push(p.to_path_buf());
    } else {
        return None;
    }
    let t = std::time::Instant::now();
    let bytes: usize = files
        .par_iter()
        .map(|f| std::fs::read(f).map(|v| v.len()).unwrap_or(0))
        .sum();
    std::hint::black_box(bytes);
    Some(t.elapsed().as_secs_f64())
}

pub(crate) fn print_info(o: &brickcast_report::Info) {
    outln!("format          {}", o.format);
    if let Some(ts) = &o.transfer_syntax {
        outln!("transfer syntax {} ({})", ts.uid, ts.name);
    }
    if let Some(m) = &o.modality {
        outln!("modality        {m}");
    }
    if let Some(d) = &o.description {
        outln!("description     {d}");
    }
    outln!(
        "dimensions      {} x {} x {} voxels",
        o.dims[0],
        o.dims[1],
        o.dims[2]
    );
    outln!(
        "spacing         {:.6} x {:.6} x {:.6} mm",
        o.spacing[0],
        o.spacing[1],
        o.spacing[2]
    );
    outln!("world_from_voxel (patient LPS, mm):");
    for row in &o.world_from_voxel[..3] {
        outln!(
            "                [{:>11.6} {:>11.6} {:>11.6} {:>12.6}]",
            row[0],
            row[1],
            row[2],
            row[3]
        );
    }
    outln!(
        "data type       {} (rescale: value = raw * {} + {})",
        o.dtype,
        o.rescale[0],
        o.rescale[1]
    );
    outln!(
        "value range     {} .. {} (data units{})",
        o.value_range[0],
        o.value_range[1],
        if o.modality.as_deref() == Some("CT") {
            ", HU"
        } else {
            ""
        }
    );
    outln!(
        "stored as       u16 {} .. {}, value = stored * {} + {}",
        o.stored_range[0],
        o.stored_range[1],
        o.encoding[0],
        o.encoding[1]
    );
    if !o.series.is_empty() {
        outln!("series          {} found:", o.series.len());
        for (i, s) in o.series.iter().enumerate() {
            let mark = if Some(i) == o.chosen_series { "*" } else { " " };
            outln!(
                "              {mark} [{i}] {} slices {}x{} {:?} {}",
                s.slices,
                s.size[0],
                s.size[1],
                s.description,
                s.uid
            );
        }
    }
    outln!(
        "files           {} read, {} skipped",
        o.files_read,
        o.files_skipped
    );
    for (p, why) in o.skipped.iter().take(20) {
        outln!("                skipped {p}: {why}");
    }
    if o.skipped.len() > 20 {
        outln!("                ... and {} more", o.skipped.len() - 20);
    }
    for n in &o.notes {
        outln!("note            {n}");
    }
    for w in &o.warnings {
        outln!("warning         {w}");
    }
    outln!("load time       {:.3} s", o.load_s);
    if let Some(p) = o.load_peak_rss_bytes {
        outln!(
            "load memory     peak resident {} bytes = {:.2}x the bricked volume",
            p,
            p as f64 / o.storage_bytes as f64
        );
    }
    if let Some(p) = o.peak_rss_bytes {
        outln!(
            "peak memory     {} bytes = {:.2}x the voxels' bytes, acceleration structures included",
            p,
            p as f64 / o.voxel_bytes as f64
        );
    }
    outln!(
        "bricks          {} x {} x {} = {} bricks of 32^3",
        o.bricks[0],
        o.bricks[1],
        o.bricks[2],
        o.brick_count
    );
    outln!(
        "volume bytes    {} voxels, {} bricked storage (padding included)",
        o.voxel_bytes,
        o.storage_bytes
    );
    let a = &o.accel;
    outln!("acceleration    {} bytes = {:.2}% of the bricked volume (every brick visible, the worst case)", o.accel_bytes, o.accel_percent);
    outln!(
        "                QBH {}, min-max octree {}, classification {}, CIC {}, transparent blocks {}",
        a.qbh,
        a.minmax_octree,
        a.classification,
        a.cic,
        a.brick_blocks
    );
    outln!("pre-processing  {:.3} s", o.preprocess_s);
}
