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

const HEAD_C: [f64; 3] = [0.0, 0.0, 0.0];
const HEAD_R: [f64; 3] = [0.72, 0.84, 0.86];
/// The head's smallest radius: ellipsoid distances are scaled by a shape's smallest radius.
const RMIN: f64 = 0.72;
const NOSE: ([f64; 3], [f64; 3]) = ([0.0, -0.84, -0.05], [0.07, 0.12, 0.16]);
const JAW: ([f64; 3], [f64; 3]) = ([0.0, 0.05, -0.62], [0.55, 0.62, 0.3]);
const NECK: ([f64; 3], [f64; 3], f64) = ([0.0, 0.25, -1.2], [0.0, 0.25, -0.5], 0.28);
/// Skull shell: the head ellipsoid scaled by these (outer, inner).
const SKULL: (f64, f64) = (0.95, 0.87);
const ORBIT: ([f64; 3], [f64; 3]) = ([0.28, -0.7, 0.02], [0.15, 0.2, 0.13]);
const NASAL: ([f64; 3], [f64; 3]) = ([0.0, -0.75, -0.2], [0.07, 0.2, 0.11]);
/// Face bones (for the patient's left; mirrored in x for the right): maxilla, zygomatic arch, mandible, each a
/// chain of capsules of the given radius.
const FACE_BONE_R: f64 = 0.045;
const MAXILLA: [[f64; 3]; 3] = [
    [0.0, -0.64, -0.42],
    [0.22, -0.56, -0.4],
    [0.34, -0.3, -0.38],
];
const ZYGOMA: [[f64; 3]; 3] = [
    [0.36, -0.6, -0.12],
    [0.6, -0.35, -0.14],
    [0.64, -0.05, -0.16],
];
const ZYGOMA_R: f64 = 0.035;
const MANDIBLE: [[f64; 3]; 4] = [
    [0.0, -0.62, -0.66],
    [0.25, -0.5, -0.62],
    [0.4, -0.15, -0.58],
    [0.44, -0.05, -0.3],
];
const SPINE: ([f64; 3], [f64; 3], f64) = ([0.0, 0.33, -1.2], [0.0, 0.3, -0.35], 0.09);
const BRAIN: ([f64; 3], f64) = ([0.0, 0.0, 0.02], 0.85);
const VENTRICLE: ([f64; 3], [f64; 3]) = ([0.1, 0.0, 0.15], [0.06, 0.28, 0.12]);
const EYE: ([f64; 3], [f64; 3]) = ([0.28, -0.68, 0.02], [0.11, 0.11, 0.11]);
/// Vessel radius; the ring (circle of Willis) about `RING_C` of radius `RING_R` in the axial plane.
const VESSEL_R: f64 = 0.018;
const RING_C: [f64; 3] = [0.0, 0.02, -0.25];
const RING_R: f64 = 0.14;
/// Capsules of the arteries: ends and radius as a fraction of `VESSEL_R`.
const ARTERIES: [([f64; 3], [f64; 3], f64); 5] = [
    ([0.2, 0.05, -1.2], [0.14, 0.02, -0.25], 1.0),
    ([-0.2, 0.05, -1.2], [-0.14, 0.02, -0.25], 1.0),
    ([0.14, 0.02, -0.25], [0.5, 0.05, 0.0], 0.8),
    ([-0.14, 0.02, -0.25], [-0.5, 0.05, 0.0], 0.8),
    ([0.0, -0.12, -0.25], [0.0, -0.3, 0.45], 0.7),
];

/// The shapes [`hu_at_masked`] paints, in order; bit `g` of a mask enables group `g`.
const GROUPS: usize = 13;
const G_SCALP: u32 = 0;
const G_NOSE: u32 = 1;
const G_JAW: u32 = 2;
const G_NECK: u32 = 3;
const G_SKULL: u32 = 4;
const G_FACE: u32 = 5;
const G_SPINE: u32 = 6;
const G_BRAIN: u32 = 7;
const G_VENT_L: u32 = 8;
const G_VENT_R: u32 = 9;
const G_EYE_L: u32 = 10;
const G_EYE_R: u32 = 11;
const G_VESSELS: u32 = 12;
/// Every group.
const ALL_GROUPS: u32 = (1 << GROUPS) - 1;

/// `c` mirrored to the patient's right when `sx` is −1.
fn mirror(c: [f64; 3], sx: f64) -> [f64; 3] {
    [c[0] * sx, c[1], c[2]]
}

/// The phantom's value in HU at normalized position `p ∈ [-1, 1]³`; `h` is one voxel in normalized units.
pub fn hu_at(p: [f64; 3], h: f64, seed: u64) -> f64 {
    hu_at_masked(p, h, seed, ALL_GROUPS)
}

/// [`hu_at`] painting only the groups in `mask`. Equal to `hu_at` (bit for bit) whenever every group left out
/// covers nothing at `p`, which holds outside the group's box in [`group_boxes`].
fn hu_at_masked(p: [f64; 3], h: f64, seed: u64, mask: u32) -> f64 {
    // Coverage of a shape from its signed distance (normalized units), smoothed over ~2.5 voxels.
    let cover = |d: f64| (0.5 - d / (2.5 * h)).clamp(0.0, 1.0);
    let mut v = HU_AIR;
    let mut paint = |d: f64, hu: f64| {
        let s = cover(d);
        if s > 0.0 {
            v += (hu - v) * s;
        }
    };
    let on = |g: u32| mask >> g & 1 == 1;
    let scale = |r: [f64; 3], s: f64| [r[0] * s, r[1] * s, r[2] * s];
    // Scalp and face.
    if on(G_SCALP) {
        paint(ellipsoid(p, HEAD_C, HEAD_R) * RMIN, HU_SOFT);
    }
    if on(G_NOSE) {
        paint(ellipsoid(p, NOSE.0, NOSE.1) * 0.07, HU_SOFT);
    }
    if on(G_JAW) {
        // Jaw and neck tissue.
        paint(ellipsoid(p, JAW.0, JAW.1) * 0.3, HU_SOFT);
    }
    if on(G_NECK) {
        paint(capsule(p, NECK.0, NECK.1, NECK.2), HU_SOFT);
    }
    let base = -0.34 - p[2];
    // Skull: a shell above the skull base, with holes for the orbits and the nose.
    if on(G_SKULL) {
        let outer = ellipsoid(p, HEAD_C, scale(HEAD_R, SKULL.0)) * RMIN;
        let inner = ellipsoid(p, HEAD_C, scale(HEAD_R, SKULL.1)) * RMIN;
        let orbit_l = ellipsoid(p, ORBIT.0, ORBIT.1) * 0.13;
        let orbit_r = ellipsoid(p, mirror(ORBIT.0, -1.0), ORBIT.1) * 0.13;
        let nasal = ellipsoid(p, NASAL.0, NASAL.1) * 0.07;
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
    }
    // Face bones: upper jaw (maxilla) arc, cheekbones (zygomatic arches), and the mandible (body and rami).
    if on(G_FACE) {
        let mut face = f64::INFINITY;
        let chain = |pts: &[[f64; 3]], sx: f64, r: f64| {
            pts.windows(2)
                .map(|w| capsule(p, mirror(w[0], sx), mirror(w[1], sx), r))
                .fold(f64::INFINITY, f64::min)
        };
        for sx in [-1.0, 1.0] {
            face = face.min(chain(&MAXILLA, sx, FACE_BONE_R));
            face = face.min(chain(&ZYGOMA, sx, ZYGOMA_R));
            face = face.min(chain(&MANDIBLE, sx, FACE_BONE_R));
        }
        paint(face, HU_BONE);
    }
    // Cervical spine.
    if on(G_SPINE) {
        paint(capsule(p, SPINE.0, SPINE.1, SPINE.2), 800.0);
    }
    // Brain with grey/white texture, ventricles.
    if on(G_BRAIN) {
        let brain = ellipsoid(p, BRAIN.0, scale(HEAD_R, BRAIN.1)) * RMIN;
        paint(
            brain.max(base - 0.02),
            30.0 + 8.0 * ((p[0] * 23.0).sin() * (p[1] * 19.0).sin() * (p[2] * 17.0).sin()),
        );
    }
    if on(G_VENT_L) {
        paint(ellipsoid(p, VENTRICLE.0, VENTRICLE.1) * 0.06, 5.0);
    }
    if on(G_VENT_R) {
        paint(
            ellipsoid(p, mirror(VENTRICLE.0, -1.0), VENTRICLE.1) * 0.06,
            5.0,
        );
    }
    // Eyes.
    if on(G_EYE_L) {
        paint(ellipsoid(p, EYE.0, EYE.1) * 0.11, 10.0);
    }
    if on(G_EYE_R) {
        paint(ellipsoid(p, mirror(EYE.0, -1.0), EYE.1) * 0.11, 10.0);
    }
    // Contrast-filled arteries: carotids rising to a ring (circle of Willis) and two middle cerebral arteries.
    if on(G_VESSELS) {
        let r = VESSEL_R;
        let mut vessel = capsule(p, ARTERIES[0].0, ARTERIES[0].1, r * ARTERIES[0].2);
        vessel = vessel.min(capsule(p, ARTERIES[1].0, ARTERIES[1].1, r * ARTERIES[1].2));
        let ring = {
            let (dx, dy, dz) = (p[0] - RING_C[0], p[1] - RING_C[1], p[2] - RING_C[2]);
            let rr = ((dx * dx + dy * dy).sqrt() - RING_R).abs();
            (rr * rr + dz * dz).sqrt() - r
        };
        vessel = vessel.min(ring);
        for a in &ARTERIES[2..] {
            vessel = vessel.min(capsule(p, a.0, a.1, r * a.2));
        }
        paint(vessel, HU_VESSEL);
    }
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

/// An axis-aligned box `[lo, hi]` per axis, normalized units.
type Box3 = [[f64; 2]; 3];

/// Per group, a box outside which the group covers nothing (its distance is at least the `1.25·h` where
/// coverage reaches zero), for voxel size `h`. Each box is widened by a relative `1e-6` and an absolute
/// `1e-9`, far more than the rounding of the distances.
fn group_boxes(h: f64) -> [Box3; GROUPS] {
    let t = 1.25 * h;
    let widen =
        |b: Box3| b.map(|[lo, hi]| [lo - 1e-6 * lo.abs() - 1e-9, hi + 1e-6 * hi.abs() + 1e-9]);
    // `ellipsoid(p, c, r) * s < t` needs `|q| < 1 + t/s`, so `|p_i − c_i| < r_i·(1 + t/s)`.
    let ell = |c: [f64; 3], r: [f64; 3], s: f64| -> Box3 {
        std::array::from_fn(|i| {
            let e = r[i] * (1.0 + t / s);
            [c[i] - e, c[i] + e]
        })
    };
    // `capsule(p, a, b, r) < t` needs `p` within `r + t` of the segment.
    let cap = |a: [f64; 3], b: [f64; 3], r: f64| -> Box3 {
        std::array::from_fn(|i| [a[i].min(b[i]) - r - t, a[i].max(b[i]) + r + t])
    };
    let union = |a: Box3, b: Box3| -> Box3 {
        std::array::from_fn(|i| [a[i][0].min(b[i][0]), a[i][1].max(b[i][1])])
    };
    let scale = |r: [f64; 3], s: f64| [r[0] * s, r[1] * s, r[2] * s];
    let empty: Box3 = [[f64::INFINITY, f64::NEG_INFINITY]; 3];
    let mut face = empty;
    for sx in [-1.0, 1.0] {
        for (pts, r) in [
            (&MAXILLA[..], FACE_BONE_R),
            (&ZYGOMA[..], ZYGOMA_R),
            (&MANDIBLE[..], FACE_BONE_R),
        ] {
            for w in pts.windows(2) {
                face = union(face, cap(mirror(w[0], sx), mirror(w[1], sx), r));
            }
        }
    }
    // The ring: within `VESSEL_R + t` of a circle of radius `RING_R` in the plane z = RING_C.z.
    let e = RING_R + VESSEL_R + t;
    let mut vessels: Box3 = [
        [RING_C[0] - e, RING_C[0] + e],
        [RING_C[1] - e, RING_C[1] + e],
        [RING_C[2] - VESSEL_R - t, RING_C[2] + VESSEL_R + t],
    ];
    for a in &ARTERIES {
        vessels = union(vessels, cap(a.0, a.1, VESSEL_R * a.2));
    }
    [
        ell(HEAD_C, HEAD_R, RMIN),
        ell(NOSE.0, NOSE.1, 0.07),
        ell(JAW.0, JAW.1, 0.3),
        cap(NECK.0, NECK.1, NECK.2),
        // The skull's distance is at least the outer ellipsoid's.
        ell(HEAD_C, scale(HEAD_R, SKULL.0), RMIN),
        face,
        cap(SPINE.0, SPINE.1, SPINE.2),
        // The brain's distance is at least its ellipsoid's.
        ell(BRAIN.0, scale(HEAD_R, BRAIN.1), RMIN),
        ell(VENTRICLE.0, VENTRICLE.1, 0.06),
        ell(mirror(VENTRICLE.0, -1.0), VENTRICLE.1, 0.06),
        ell(EYE.0, EYE.1, 0.11),
        ell(mirror(EYE.0, -1.0), EYE.1, 0.11),
        vessels,
    ]
    .map(widen)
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
    let stored = |hu: f64| (hu - ENCODING.intercept).round().clamp(0.0, 4095.0) as u16;
    let air = stored(HU_AIR);
    let boxes = group_boxes(h);
    b.fill_slices::<(), _>(|w| {
        let pz = norm(w.z, dims[2]);
        for y in 0..dims[1] {
            let py = norm(y, dims[1]);
            // The groups whose boxes the row crosses, with their x ranges: only they are painted.
            let row: Vec<(u32, [f64; 2])> = (0..GROUPS as u32)
                .filter(|&g| {
                    let b = &boxes[g as usize];
                    (b[1][0]..=b[1][1]).contains(&py) && (b[2][0]..=b[2][1]).contains(&pz)
                })
                .map(|g| (g, boxes[g as usize][0]))
                .collect();
            for x in 0..dims[0] {
                let px = norm(x, dims[0]);
                let mask = row
                    .iter()
                    .filter(|(_, r)| (r[0]..=r[1]).contains(&px))
                    .fold(0, |m, (g, _)| m | 1 << g);
                w.values[y * dims[0] + x] = if mask == 0 {
                    air
                } else {
                    stored(hu_at_masked([px, py, pz], h, 0x5eed, mask))
                };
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

    /// Painting only the groups whose boxes hold a point gives exactly the value of painting all of them, on
    /// a fine grid, at several voxel sizes.
    #[test]
    fn group_boxes_leave_values_unchanged() {
        for n in [64usize, 200, 1100] {
            let h = 2.0 / (n as f64 - 1.0);
            let boxes = group_boxes(h);
            let mut rnd = brickcast_testing::uniform_rng(n as u64);
            let mut culled = 0;
            for _ in 0..100_000 {
                let p = [0, 1, 2].map(|_| rnd() * 2.0 - 1.0);
                let mask = (0..GROUPS as u32)
                    .filter(|&g| {
                        (0..3).all(|i| {
                            (boxes[g as usize][i][0]..=boxes[g as usize][i][1]).contains(&p[i])
                        })
                    })
                    .fold(0, |m, g| m | 1 << g);
                culled += (mask != ALL_GROUPS) as usize;
                assert_eq!(
                    hu_at_masked(p, h, 9, mask).to_bits(),
                    hu_at(p, h, 9).to_bits(),
                    "{p:?} (mask {mask:#b})"
                );
            }
            assert!(culled > 50_000, "the boxes cull little: {culled}");
        }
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
