//! The built-in phantom `demo`: a deterministic procedural CT head in Hounsfield units.
//!
//! Patient axes follow DICOM (LPS): voxel x runs to the patient's left, y to posterior, z to superior, so the face
//! is at low y and the top of the head at high z. The phantom fills a 230 mm cube whatever its dimensions.
//! Structures: air (−1000 HU), scalp and face soft tissue (40 HU), skull and mandible (cortical bone, 1200 HU),
//! cervical spine (800 HU), brain (grey/white 30–40 HU), ventricles (CSF, 5 HU), eyes (10 HU) and contrast-filled
//! arteries (carotids and a circle of Willis, 350 HU). Edges are smoothed over about 2.5 voxels.

use crate::{FormatError, LoadReport, Progress, ReadOptions};
use brickcast_volume::{BrickedVolumeBuilder, Mat3, Mat4, ValueEncoding, Volume};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// Default phantom dimensions, in voxels.
pub const DEFAULT_DIMS: [usize; 3] = [256, 256, 256];
/// Edge of the phantom's cube, in mm.
pub const EXTENT_MM: f64 = 230.0;
/// Hounsfield units of air.
pub const HU_AIR: f64 = -1000.0;
/// Hounsfield units of the skull.
pub const HU_BONE: f64 = 1200.0;
/// Hounsfield units of contrast-filled vessels.
pub const HU_VESSEL: f64 = 350.0;
/// Hounsfield units of soft tissue (scalp, face).
pub const HU_SOFT: f64 = 40.0;

/// Parses `demo` or `demo:XxYxZ`.
pub fn parse_demo_dims(input: &str) -> Result<[usize; 3], FormatError> {
    let Some(spec) = input.strip_prefix("demo:") else {
        return Ok(DEFAULT_DIMS);
    };
    let parts: Vec<&str> = spec.split('x').collect();
    let bad = || {
        FormatError::field(
            Path::new(input),
            "demo size",
            format!("`{spec}` is not XxYxZ with sizes 2..=4096"),
        )
    };
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut d = [0usize; 3];
    for (i, p) in parts.iter().enumerate() {
        d[i] = p.parse().map_err(|_| bad())?;
        if !(2..=4096).contains(&d[i]) {
            return Err(bad());
        }
    }
    Ok(d)
}

/// Signed, roughly normalized distance outside an axis-aligned ellipsoid (negative inside), in units of its radii.
#[inline]
fn ellipsoid(p: [f64; 3], c: [f64; 3], r: [f64; 3]) -> f64 {
    let q = [
        (p[0] - c[0]) / r[0],
        (p[1] - c[1]) / r[1],
        (p[2] - c[2]) / r[2],
    ];
    (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt() - 1.0
}

/// Distance from `p` to the segment `a`–`b` minus `radius` (all in normalized units).
#[inline]
fn capsule(p: [f64; 3], a: [f64; 3], b: [f64; 3], radius: f64) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ap = [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
    let t = ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2])
        / (ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2]))
        .clamp(0.0, 1.0);
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - radius
}

/// The phantom's value in HU at normalized position `p ∈ [-1, 1]³`; `h` is one voxel in normalized units.
pub fn hu_at(p: [f64; 3], h: f64, seed: u64) -> f64 {
    // Coverage of a shape from its signed distance (normalized units), smoothed over ~2.5 voxels.
    let cover = |d: f64| (0.5 - d / (2.5 * h)).clamp(0.0, 1.0);
    let mut v = HU_AIR;
    let mut paint = |d: f64, hu: f64| {
        let s = cover(d);
        if s > 0.0 {
            v += (hu - v) * s;
        }
    };
    let head_c = [0.0, 0.0, 0.0];
    let head_r = [0.72, 0.84, 0.86];
    let scale = |r: [f64; 3], s: f64| [r[0] * s, r[1] * s, r[2] * s];
    let rmin = 0.72;
    // Scalp and face.
    paint(ellipsoid(p, head_c, head_r) * rmin, HU_SOFT);
    paint(
        ellipsoid(p, [0.0, -0.84, -0.05], [0.07, 0.12, 0.16]) * 0.07,
        HU_SOFT,
    ); // nose
    paint(
        ellipsoid(p, [0.0, 0.05, -0.62], [0.55, 0.62, 0.3]) * 0.3,
        HU_SOFT,
    ); // jaw and neck tissue
    paint(
        capsule(p, [0.0, 0.25, -1.2], [0.0, 0.25, -0.5], 0.28),
        HU_SOFT,
    ); // neck
       // Skull: a shell above the skull base, with holes for the orbits and the nose.
    let outer = ellipsoid(p, head_c, scale(head_r, 0.95)) * rmin;
    let inner = ellipsoid(p, head_c, scale(head_r, 0.87)) * rmin;
    let base = -0.34 - p[2];
    let orbit_l = ellipsoid(p, [0.28, -0.7, 0.02], [0.15, 0.2, 0.13]) * 0.13;
    let orbit_r = ellipsoid(p, [-0.28, -0.7, 0.02], [0.15, 0.2, 0.13]) * 0.13;
    let nasal = ellipsoid(p, [0.0, -0.75, -0.2], [0.07, 0.2, 0.11]) * 0.07;
    let skull = outer
        .max(-inner)
        .max(base)
        .max(-orbit_l)
        .max(-orbit_r)
        .max(-nasal);
    paint(
        skull,
        HU_BONE + 40.0 * (p[2] * 9.0).sin() * (p[0] * 7.0).cos(),
    );
    // Face bones: upper jaw (maxilla) arc, cheekbones (zygomatic arches), and the mandible (body and rami).
    let bone_r = 0.045;
    let mut face = f64::INFINITY;
    let chain = |pts: &[[f64; 3]], r: f64| {
        pts.windows(2)
            .map(|w| capsule(p, w[0], w[1], r))
            .fold(f64::INFINITY, f64::min)
    };
    for sx in [-1.0, 1.0] {
        face = face.min(chain(
            &[
                [0.0, -0.64, -0.42],
                [sx * 0.22, -0.56, -0.4],
                [sx * 0.34, -0.3, -0.38],
            ],
            bone_r,
        ));
        face = face.min(chain(
            &[
                [sx * 0.36, -0.6, -0.12],
                [sx * 0.6, -0.35, -0.14],
                [sx * 0.64, -0.05, -0.16],
            ],
            0.035,
        ));
        face = face.min(chain(
            &[
                [0.0, -0.62, -0.66],
                [sx * 0.25, -0.5, -0.62],
                [sx * 0.4, -0.15, -0.58],
                [sx * 0.44, -0.05, -0.3],
            ],
            bone_r,
        ));
    }
    paint(face, HU_BONE);
    // Cervical spine.
    paint(
        capsule(p, [0.0, 0.33, -1.2], [0.0, 0.3, -0.35], 0.09),
        800.0,
    );
    // Brain with grey/white texture, ventricles.
    let brain = ellipsoid(p, [0.0, 0.0, 0.02], scale(head_r, 0.85)) * rmin;
    paint(
        brain.max(base - 0.02),
        30.0 + 8.0 * ((p[0] * 23.0).sin() * (p[1] * 19.0).sin() * (p[2] * 17.0).sin()),
    );
    paint(
        ellipsoid(p, [0.1, 0.0, 0.15], [0.06, 0.28, 0.12]) * 0.06,
        5.0,
    );
    paint(
        ellipsoid(p, [-0.1, 0.0, 0.15], [0.06, 0.28, 0.12]) * 0.06,
        5.0,
    );
    // Eyes.
    paint(
        ellipsoid(p, [0.28, -0.68, 0.02], [0.11, 0.11, 0.11]) * 0.11,
        10.0,
    );
    paint(
        ellipsoid(p, [-0.28, -0.68, 0.02], [0.11, 0.11, 0.11]) * 0.11,
        10.0,
    );
    // Contrast-filled arteries: carotids rising to a ring (circle of Willis) and two middle cerebral arteries.
    let r = 0.018;
    let mut vessel = capsule(p, [0.2, 0.05, -1.2], [0.14, 0.02, -0.25], r);
    vessel = vessel.min(capsule(p, [-0.2, 0.05, -1.2], [-0.14, 0.02, -0.25], r));
    let ring = {
        let rr = ((p[0] * p[0] + (p[1] - 0.02) * (p[1] - 0.02)).sqrt() - 0.14).abs();
        (rr * rr + (p[2] + 0.25) * (p[2] + 0.25)).sqrt() - r
    };
    vessel = vessel.min(ring);
    vessel = vessel.min(capsule(p, [0.14, 0.02, -0.25], [0.5, 0.05, 0.0], r * 0.8));
    vessel = vessel.min(capsule(p, [-0.14, 0.02, -0.25], [-0.5, 0.05, 0.0], r * 0.8));
    vessel = vessel.min(capsule(p, [0.0, -0.12, -0.25], [0.0, -0.3, 0.45], r * 0.7));
    paint(vessel, HU_VESSEL);
    // Deterministic acquisition noise, ±6 HU, where there is tissue.
    if v > -900.0 {
        let mut x = seed
            ^ (p[0].to_bits().rotate_left(17))
            ^ (p[1].to_bits().rotate_left(31))
            ^ p[2].to_bits();
        x ^= x >> 33;
        x = x.wrapping_mul(0xff51afd7ed558ccd);
        x ^= x >> 33;
        v += ((x >> 40) as f64 / (1u64 << 24) as f64 - 0.5) * 12.0;
    }
    v
}

/// Stored values are `HU + 1024`, clamped to 12 bits.
pub const ENCODING: ValueEncoding = ValueEncoding {
    slope: 1.0,
    intercept: -1024.0,
};

/// Voxel spacing of a phantom of `dims` voxels, in mm.
pub fn spacing(dims: [usize; 3]) -> [f64; 3] {
    dims.map(|n| EXTENT_MM / n as f64)
}

/// `world_from_voxel` of a phantom: axis-aligned LPS, centred on the origin.
pub fn world_from_voxel(dims: [usize; 3]) -> Mat4 {
    let s = spacing(dims);
    let t = [0, 1, 2].map(|i| -0.5 * (dims[i] as f64 - 1.0) * s[i]);
    Mat4::from_linear_translation(&Mat3::diag(s), t)
}

/// Generates the phantom.
pub fn generate(
    dims: [usize; 3],
    limit_bytes: u64,
    progress: Progress<'_>,
) -> Result<Volume, FormatError> {
    let path = Path::new("demo");
    let mut b =
        BrickedVolumeBuilder::new(dims, limit_bytes).map_err(|e| FormatError::volume(path, e))?;
    let done = AtomicU64::new(0);
    let h = 2.0 / (dims.iter().copied().max().unwrap_or(2) as f64 - 1.0).max(1.0);
    let norm = |i: usize, n: usize| 2.0 * i as f64 / (n as f64 - 1.0).max(1.0) - 1.0;
    b.fill_slices::<(), _>(|w| {
        let pz = norm(w.z, dims[2]);
        for y in 0..dims[1] {
            let py = norm(y, dims[1]);
            for x in 0..dims[0] {
                let hu = hu_at([norm(x, dims[0]), py, pz], h, 0x5eed);
                w.values[y * dims[0] + x] =
                    (hu - ENCODING.intercept).round().clamp(0.0, 4095.0) as u16;
            }
        }
        progress(done.fetch_add(1, Ordering::Relaxed) + 1, dims[2] as u64);
        Ok(())
    })
    .expect("infallible fill");
    let mut v = Volume::new(b.finish(), spacing(dims), world_from_voxel(dims), ENCODING)
        .map_err(|e| FormatError::volume(path, e))?;
    v.metadata.modality = Some("CT".into());
    v.metadata.description = Some("brickcast procedural head phantom".into());
    Ok(v)
}

pub(crate) fn load(
    dims: [usize; 3],
    opts: &ReadOptions,
    progress: Progress<'_>,
) -> Result<(Volume, LoadReport), FormatError> {
    let v = generate(dims, opts.limit_bytes, progress)?;
    Ok((
        v,
        LoadReport {
            format: "phantom".into(),
            dtype: "u16".into(),
            rescale: [1.0, -1024.0],
            files_read: 0,
            ..Default::default()
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_dims_parse() {
        assert_eq!(parse_demo_dims("demo").unwrap(), [256, 256, 256]);
        assert_eq!(
            parse_demo_dims("demo:512x512x1200").unwrap(),
            [512, 512, 1200]
        );
        assert!(parse_demo_dims("demo:0x1x1").is_err());
        assert!(parse_demo_dims("demo:12x12").is_err());
    }

    #[test]
    fn anatomy_is_where_it_should_be() {
        let h = 0.01;
        assert!(hu_at([0.0, 0.0, 0.0], h, 1) < 100.0); // brain, not bone
        assert!(hu_at([0.0, 0.0, 0.78], h, 1) > 900.0); // skull at the vertex (superior)
        assert!(hu_at([0.0, -0.9, -0.05], h, 1) > -200.0); // the nose is anterior (low y)
        assert!(hu_at([0.0, 0.9, -0.05], h, 1) < -900.0); // nothing sticks out at the back
        assert!(hu_at([0.95, 0.95, 0.95], h, 1) < -900.0); // air in the corner
    }
}
