//! Crop boxes and clip planes, as half-spaces in voxel space: the ray setup shortens each ray to the part
//! inside all of them (so rays enter at the clipped surface), and pre-rendering culls the bricks outside.

use crate::request::{ClipPlane, Crop, CropSpace};
use brickcast_volume::{Volume, BRICK};

/// Voxels by which a brick must lie outside a half-space to be culled: far more than the rounding of a ray's
/// clipped interval (f32 parameters, well under a thousandth of a voxel), so that no sample of a kept ray
/// can fall in a culled brick.
const CULL_MARGIN: f64 = 1.0;

/// A frame's half-spaces `n · v ≥ e` in voxel coordinates `v`.
///
/// # Invariants
/// Every normal is finite and non-zero (the request's validation).
#[derive(Clone, Debug, Default)]
pub(crate) struct Clipper {
    planes: Vec<([f64; 3], f64)>,
}

impl Clipper {
    /// The half-spaces of `crop` and `clip` over `volume`; `None` when there are none.
    pub fn new(crop: Option<&Crop>, clip: &[ClipPlane], volume: &Volume) -> Option<Self> {
        if crop.is_none() && clip.is_empty() {
            return None;
        }
        let w = volume.world_from_voxel();
        let (m, t) = (w.linear(), w.translation());
        // A patient-space half-space n · p ≥ d is (Mᵀ n) · v ≥ d − n · t in voxel space (p = M v + t).
        let from_patient = |n: [f64; 3], d: f64| {
            let nv = m.transpose().mul_vec(n);
            (nv, d - (n[0] * t[0] + n[1] * t[1] + n[2] * t[2]))
        };
        let mut planes = Vec::new();
        if let Some(c) = crop {
            for axis in 0..3 {
                let mut lo = [0.0; 3];
                lo[axis] = 1.0;
                let hi = lo.map(|v: f64| -v);
                match c.space {
                    CropSpace::Voxel => {
                        planes.push((lo, c.min[axis]));
                        planes.push((hi, -c.max[axis]));
                    }
                    CropSpace::Patient => {
                        planes.push(from_patient(lo, c.min[axis]));
                        planes.push(from_patient(hi, -c.max[axis]));
                    }
                }
            }
        }
        for p in clip {
            planes.push(from_patient(p.normal, p.d));
        }
        Some(Self { planes })
    }

    /// Shortens the ray `o + t·dir` (voxel space, as the ray setup computes it) to the part inside every
    /// half-space: raises `t_in`, lowers `t_out`; false when a plane parallel to the ray leaves it outside.
    #[inline]
    pub fn clip(&self, o: [f32; 3], dir: [f32; 3], t_in: &mut f32, t_out: &mut f32) -> bool {
        for (n, e) in &self.planes {
            let dot = |a: [f32; 3]| n[0] * a[0] as f64 + n[1] * a[1] as f64 + n[2] * a[2] as f64;
            let (ov, dv) = (dot(o), dot(dir));
            if dv == 0.0 {
                if ov < *e {
                    return false;
                }
                continue;
            }
            // Where the ray crosses the plane; it enters the half-space there when moving along the normal.
            let t = ((e - ov) / dv) as f32;
            if dv > 0.0 {
                if t > *t_in {
                    *t_in = t;
                }
            } else if t < *t_out {
                *t_out = t;
            }
        }
        true
    }

    /// True when brick `b` (brick coordinates) lies wholly outside one of the half-spaces, by more than
    /// [`CULL_MARGIN`]: no ray has a sample in it.
    pub fn culls(&self, b: [usize; 3]) -> bool {
        let lo = b.map(|c| (c * BRICK) as f64 - CULL_MARGIN);
        let hi = b.map(|c| ((c + 1) * BRICK) as f64 + CULL_MARGIN);
        self.planes.iter().any(|(n, e)| {
            // The box's corner farthest along the normal: if even it is outside, all of the box is.
            let far: f64 = (0..3)
                .map(|i| n[i] * if n[i] > 0.0 { hi[i] } else { lo[i] })
                .sum();
            far < *e
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_in_voxels_and_in_millimetres_agree_and_clip_rays() {
        let v = brickcast_testing::volume_from_fn([64, 64, 64], |x, _, _| x);
        let w = *v.world_from_voxel();
        let vox = Crop {
            space: CropSpace::Voxel,
            min: [10.0, 0.0, 0.0],
            max: [20.0, 63.0, 63.0],
        };
        let mm = Crop {
            space: CropSpace::Patient,
            min: w.transform_point([10.0, 0.0, 0.0]),
            max: w.transform_point([20.0, 63.0, 63.0]),
        };
        for crop in [vox, mm] {
            let c = Clipper::new(Some(&crop), &[], &v).unwrap();
            // A ray along +x through the middle: inside from x = 10 to x = 20.
            let (mut t_in, mut t_out) = (0.0f32, 63.0f32);
            assert!(c.clip([0.0, 30.0, 30.0], [1.0, 0.0, 0.0], &mut t_in, &mut t_out));
            assert!(
                (t_in - 10.0).abs() < 1e-4 && (t_out - 20.0).abs() < 1e-4,
                "{t_in} {t_out}"
            );
            // Brick 0 (x 0..32) holds the box; brick 1 (x 32..64) lies beyond x = 20.
            assert!(!c.culls([0, 0, 0]) && c.culls([1, 0, 0]));
        }
        // A clip plane keeping y ≥ 40 voxels (in mm) culls the bricks below y = 32 − margin.
        let y40 = w.transform_point([0.0, 40.0, 0.0])[1];
        let c = Clipper::new(
            None,
            &[ClipPlane {
                normal: [0.0, 1.0, 0.0],
                d: y40,
            }],
            &v,
        )
        .unwrap();
        assert!(c.culls([0, 0, 0]) && !c.culls([0, 1, 0]));
        // A ray running in the plane's removed half, parallel to it, is removed.
        let (mut a, mut b) = (0.0f32, 63.0f32);
        assert!(!c.clip([0.0, 10.0, 5.0], [1.0, 0.0, 0.0], &mut a, &mut b));
        assert!(Clipper::new(None, &[], &v).is_none());
    }
}
