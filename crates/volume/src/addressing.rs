//! Neighbour access across brick faces by per-axis offset tables instead of aprons.

use crate::{BrickedVolume, BRICK, BRICK_SHIFT, BRICK_VOXELS};

/// Per-axis offset tables: the storage index of voxel `(x, y, z)` is `x[x+1] + y[y+1] + z[z+1]`.
///
/// Coordinates from −1 to `n` are accepted and clamped to the volume, so stencils at the border
/// (gradients, interpolation at the last grid point) need no special cases. Offsets are `usize`: any storage
/// the allocator can hold is addressable (no 2^32-voxel limit).
///
/// # Invariants
/// Each table covers coordinates `-1 ..= 32·bricks + 1` (the padded extent plus one on each side), so any
/// brick-local stencil of any brick is addressable.
#[derive(Clone, Debug)]
pub struct Addressing {
    /// Offsets along x, indexed by `x + 1`.
    pub x: Vec<usize>,
    /// Offsets along y, indexed by `y + 1`.
    pub y: Vec<usize>,
    /// Offsets along z, indexed by `z + 1`.
    pub z: Vec<usize>,
}

impl Addressing {
    /// Builds the tables for a volume.
    pub fn new(v: &BrickedVolume) -> Self {
        let [bx, by, _] = v.brick_counts();
        let dims = v.dims();
        let counts = v.brick_counts();
        let table = |axis: usize, brick_stride: usize, voxel_stride: usize| -> Vec<usize> {
            let n = dims[axis];
            (-1i64..=(counts[axis] * BRICK) as i64 + 1)
                .map(|i| {
                    let c = i.clamp(0, n as i64 - 1) as usize;
                    (c >> BRICK_SHIFT) * brick_stride + (c & (BRICK - 1)) * voxel_stride
                })
                .collect()
        };
        Self {
            x: table(0, BRICK_VOXELS, 1),
            y: table(1, bx * BRICK_VOXELS, BRICK),
            z: table(2, bx * by * BRICK_VOXELS, BRICK * BRICK),
        }
    }

    /// Storage index of voxel `(x, y, z)` (clamped to the volume), each in `-1 ..= 32·bricks + 1`.
    #[inline(always)]
    pub fn index(&self, x: i32, y: i32, z: i32) -> usize {
        self.x[(x + 1) as usize] + self.y[(y + 1) as usize] + self.z[(z + 1) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BrickedVolumeBuilder;

    #[test]
    fn tables_match_direct_access_across_brick_faces() {
        let dims = [70, 33, 65];
        let mut b = BrickedVolumeBuilder::new(dims, u64::MAX).unwrap();
        b.fill_slices::<(), _>(|w| {
            for (i, v) in w.values.iter_mut().enumerate() {
                *v = (i * 3 + w.z * 11) as u16;
            }
            Ok(())
        })
        .unwrap();
        let v = b.finish();
        let a = Addressing::new(&v);
        for z in -1..=65 {
            for y in -1..=33 {
                for x in -1..=70 {
                    assert_eq!(
                        v.data()[a.index(x, y, z)],
                        v.voxel_clamped(x as i64, y as i64, z as i64),
                        "at {x},{y},{z}"
                    );
                }
            }
        }
    }
}
