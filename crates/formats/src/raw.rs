//! Headerless raw volumes described on the command line.

use crate::convert::{check_spacing, volume_from_stream};
use crate::util::{Codec, Segment, Segments};
use crate::{FormatError, LoadReport, RawSpec, ReadOptions};
use std::path::Path;

pub(crate) fn load(
    path: &Path,
    spec: &RawSpec,
    opts: &ReadOptions,
) -> Result<(brickcast_volume::Volume, LoadReport), FormatError> {
    let len = crate::convert::checked_data_len(path, spec.dims, spec.sample, opts)?;
    let size = std::fs::metadata(path)
        .map_err(|e| FormatError::io(path, e))?
        .len();
    if size != len as u64 {
        return Err(FormatError::field(
            path,
            "--raw-dims",
            format!(
                "{:?} of {} need {len} bytes, the file has {}",
                spec.dims,
                spec.sample.name(),
                size
            ),
        ));
    }
    let spacing = check_spacing(path, "--spacing", opts.spacing.unwrap_or([1.0; 3]))?;
    let wfv = crate::convert::axis_aligned(spacing, [0.0; 3]);
    let seg = Segment {
        path: path.into(),
        offset: 0,
        codec: Codec::Raw,
        skip: 0,
        len: len as u64,
    };
    let (vol, non_finite) = volume_from_stream(
        path,
        || Ok(Segments::new(vec![seg.clone()])),
        spec.sample,
        spec.big_endian,
        spec.dims,
        [1.0, 0.0],
        spacing,
        wfv,
        opts,
    )?;
    let mut report = LoadReport::file("raw", spec.sample, [1.0, 0.0], 1);
    report.warnings.extend(non_finite.warning());
    Ok((vol, report))
}
