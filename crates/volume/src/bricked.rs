//! Bricked `u16` storage and its builder.

use crate::memory::Voxels;
use crate::{VolumeError, BRICK, BRICK_SHIFT, BRICK_VOXELS};
use rayon::prelude::*;

/// Voxels of a volume in 32³ bricks, padded at the far edges by replicating the border voxel.
///
/// # Invariants
/// - `data.len() == brick_counts.product() * BRICK_VOXELS`.
/// - Padding voxels equal the nearest in-volume voxel (so min/max over storage equal those over the volume).
#[derive(Debug)]
pub struct BrickedVolume {
    dims: [usize; 3],
    brick_counts: [usize; 3],
    data: Voxels,
    range: (u16, u16),
}

impl BrickedVolume {
    /// Dimensions in voxels.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// Bricks per axis.
    pub fn brick_counts(&self) -> [usize; 3] {
        self.brick_counts
    }
    /// Total number of bricks.
    pub fn brick_count(&self) -> usize {
        self.brick_counts.iter().product()
    }
    /// Linear index of brick `(bx, by, bz)` (x fastest).
    #[inline]
    pub fn brick_index(&self, b: [usize; 3]) -> usize {
        (b[2] * self.brick_counts[1] + b[1]) * self.brick_counts[0] + b[0]
    }
    /// The brick coordinates of linear index `i`.
    #[inline]
    pub fn brick_coords(&self, i: usize) -> [usize; 3] {
        let bx = self.brick_counts[0];
        let by = self.brick_counts[1];
        [i % bx, (i / bx) % by, i / (bx * by)]
    }
    /// The raw storage, brick after brick.
    #[inline]
    pub fn data(&self) -> &[u16] {
        &self.data
    }
    /// The voxels of one brick, x fastest.
    pub fn brick(&self, i: usize) -> &[u16] {
        &self.data[i * BRICK_VOXELS..(i + 1) * BRICK_VOXELS]
    }
    /// Stored value at `(x, y, z)`, coordinates clamped to the volume.
    #[inline]
    pub fn voxel_clamped(&self, x: i64, y: i64, z: i64) -> u16 {
        let c = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
        self.voxel([c(x, self.dims[0]), c(y, self.dims[1]), c(z, self.dims[2])])
    }
    /// Stored value at `p` (which must be inside the volume).
    #[inline]
    pub fn voxel(&self, p: [usize; 3]) -> u16 {
        debug_assert!(p[0] < self.dims[0] && p[1] < self.dims[1] && p[2] < self.dims[2]);
        let b = self.brick_index([
            p[0] >> BRICK_SHIFT,
            p[1] >> BRICK_SHIFT,
            p[2] >> BRICK_SHIFT,
        ]);
        let m = BRICK - 1;
        self.data[b * BRICK_VOXELS + (((p[2] & m) * BRICK + (p[1] & m)) * BRICK + (p[0] & m))]
    }
    /// Range of stored values.
    pub fn stored_range(&self) -> (u16, u16) {
        self.range
    }
    /// Bytes of storage, padding included.
    pub fn storage_bytes(&self) -> u64 {
        (self.data.len() * 2) as u64
    }
}

/// Builds a [`BrickedVolume`] slice by slice, in parallel over layers of bricks.
pub struct BrickedVolumeBuilder {
    dims: [usize; 3],
    brick_counts: [usize; 3],
    data: Voxels,
}

/// Given to the fill callback: the slice index and a row-major `nx·ny` buffer to fill.
pub struct SliceWriter<'a> {
    /// Slice index (z), in voxels.
    pub z: usize,
    /// The slice, x fastest, `nx·ny` stored values; initially zero.
    pub values: &'a mut [u16],
}

impl BrickedVolumeBuilder {
    /// Checks the dimensions against `limit_bytes` (with checked arithmetic) and allocates zeroed storage.
    pub fn new(dims: [usize; 3], limit_bytes: u64) -> Result<Self, VolumeError> {
        let d64 = dims.map(|d| d as u64);
        if dims.contains(&0) {
            return Err(VolumeError::InvalidDims {
                dims: d64,
                reason: "every dimension must be at least 1",
            });
        }
        let brick_counts = dims.map(|d| d.div_ceil(BRICK));
        let bytes = brick_counts
            .iter()
            .try_fold(1u64, |a, &b| a.checked_mul(b as u64))
            .and_then(|n| n.checked_mul(BRICK_VOXELS as u64 * 2))
            .ok_or(VolumeError::InvalidDims {
                dims: d64,
                reason: "size overflows",
            })?;
        if bytes > limit_bytes || usize::try_from(bytes).is_err() {
            return Err(VolumeError::TooLarge {
                dims: d64,
                bytes,
                limit: limit_bytes,
            });
        }
        let data =
            Voxels::zeroed((bytes / 2) as usize).map_err(|source| VolumeError::OutOfMemory {
                dims: d64,
                bytes,
                source,
            })?;
        Ok(Self {
            dims,
            brick_counts,
            data,
        })
    }

    /// Dimensions in voxels.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Bricks per axis.
    pub fn brick_counts(&self) -> [usize; 3] {
        self.brick_counts
    }

    /// The storage of the brick at brick coordinates `b` (`x + 32·y + 1024·z` within it), initially zero; `None`
    /// outside the volume. For writers that produce a brick at a time or only some bricks: the storage is
    /// allocated zeroed and lazily, so bricks never written cost no memory until they are read.
    ///
    /// The caller keeps [`BrickedVolume`]'s invariant at the far faces: padding voxels of a brick that sticks
    /// out of the volume must hold the nearest in-volume voxel (`finish` replicates only the z padding, from
    /// the last slice).
    pub fn brick_mut(&mut self, b: [usize; 3]) -> Option<&mut [u16]> {
        let c = self.brick_counts;
        if (0..3).any(|i| b[i] >= c[i]) {
            return None;
        }
        let i = (b[2] * c[1] + b[1]) * c[0] + b[0];
        Some(&mut self.data[i * BRICK_VOXELS..(i + 1) * BRICK_VOXELS])
    }

    /// Fills every slice by calling `fill` once per slice, in parallel over layers of 32 slices (over the slices
    /// of a layer when there are fewer layers than threads). The first error stops the fill and is returned.
    pub fn fill_slices<E, F>(&mut self, fill: F) -> Result<(), E>
    where
        E: Send,
        F: Fn(SliceWriter<'_>) -> Result<(), E> + Sync,
    {
        let (dims, counts) = (self.dims, self.brick_counts);
        let layer_len = counts[0] * counts[1] * BRICK_VOXELS;
        let threads = rayon::current_num_threads();
        if counts[2] < threads {
            // Fewer layers than threads (a thin volume: 20 compressed slices are one layer): the slices of each
            // layer are filled in parallel, `threads` at a time, so scratch stays at `threads` slices.
            let plane = dims[0] * dims[1];
            let mut group = vec![vec![0u16; plane]; threads];
            for (layer, chunk) in self.data.chunks_mut(layer_len).enumerate() {
                let z0 = layer * BRICK;
                let zn = BRICK.min(dims[2] - z0);
                for g0 in (0..zn).step_by(threads) {
                    let k = threads.min(zn - g0);
                    group[..k]
                        .par_iter_mut()
                        .enumerate()
                        .try_for_each(|(i, slice)| {
                            slice.fill(0);
                            fill(SliceWriter {
                                z: z0 + g0 + i,
                                values: slice,
                            })
                        })?;
                    for (i, slice) in group[..k].iter().enumerate() {
                        scatter_slice(
                            chunk,
                            g0 + i,
                            slice,
                            [dims[0], dims[1]],
                            [counts[0], counts[1]],
                        );
                    }
                }
            }
            return Ok(());
        }
        self.data
            .par_chunks_mut(layer_len)
            .enumerate()
            .try_for_each_init(
                || vec![0u16; dims[0] * dims[1]],
                |slice, (layer, chunk)| {
                    fill_layer(chunk, layer, slice, dims, counts, &mut |w| fill(w))
                },
            )
    }

    /// Fills every slice in order, z = 0, 1, …, on the calling thread: for sources that can only be read
    /// sequentially (a compressed stream). Holds one slice of scratch.
    pub fn fill_slices_in_order<E>(
        &mut self,
        mut fill: impl FnMut(SliceWriter<'_>) -> Result<(), E>,
    ) -> Result<(), E> {
        let (dims, counts) = (self.dims, self.brick_counts);
        let layer_len = counts[0] * counts[1] * BRICK_VOXELS;
        let mut slice = vec![0u16; dims[0] * dims[1]];
        for (layer, chunk) in self.data.chunks_mut(layer_len).enumerate() {
            fill_layer(chunk, layer, &mut slice, dims, counts, &mut fill)?;
        }
        Ok(())
    }

    /// Pads the far edges, computes the value range and freezes the storage.
    pub fn finish(mut self) -> BrickedVolume {
        let [_, _, nz] = self.dims;
        let [bx, by, bz] = self.brick_counts;
        // Replicate the last slice into the z padding of the last brick layer.
        let zl_last = (nz - 1) % BRICK;
        if zl_last + 1 < BRICK {
            let layer = &mut self.data[(bz - 1) * bx * by * BRICK_VOXELS..];
            for brick in layer.chunks_mut(BRICK_VOXELS) {
                let plane = BRICK * BRICK;
                let (src, rest) = brick.split_at_mut((zl_last + 1) * plane);
                let last = &src[zl_last * plane..];
                for dst in rest.chunks_mut(plane) {
                    dst.copy_from_slice(last);
                }
            }
        }
        let range = self
            .data
            .par_chunks(1 << 16)
            .map(|c| {
                c.iter()
                    .fold((u16::MAX, 0u16), |(lo, hi), &v| (lo.min(v), hi.max(v)))
            })
            .reduce(|| (u16::MAX, 0), |a, b| (a.0.min(b.0), a.1.max(b.1)));
        BrickedVolume {
            dims: self.dims,
            brick_counts: self.brick_counts,
            data: self.data,
            range,
        }
    }
}

/// Fills the (up to) 32 slices of brick layer `layer` through `fill`.
fn fill_layer<E>(
    chunk: &mut [u16],
    layer: usize,
    slice: &mut [u16],
    [nx, ny, nz]: [usize; 3],
    [bx, by, _]: [usize; 3],
    fill: &mut impl FnMut(SliceWriter<'_>) -> Result<(), E>,
) -> Result<(), E> {
    for zl in 0..BRICK {
        let z = layer * BRICK + zl;
        if z >= nz {
            break;
        }
        slice.fill(0);
        fill(SliceWriter { z, values: slice })?;
        scatter_slice(chunk, zl, slice, [nx, ny], [bx, by]);
    }
    Ok(())
}

/// Writes slice `zl` of a brick layer, replicating the last column and row into the x and y padding.
fn scatter_slice(
    layer: &mut [u16],
    zl: usize,
    slice: &[u16],
    [nx, ny]: [usize; 2],
    [bx, by]: [usize; 2],
) {
    for ybrick in 0..by {
        for xbrick in 0..bx {
            let base = (ybrick * bx + xbrick) * BRICK_VOXELS + zl * BRICK * BRICK;
            for yl in 0..BRICK {
                let y = (ybrick * BRICK + yl).min(ny - 1);
                let row = &slice[y * nx..(y + 1) * nx];
                let dst = &mut layer[base + yl * BRICK..base + (yl + 1) * BRICK];
                let x0 = xbrick * BRICK;
                let n = BRICK.min(nx - x0);
                dst[..n].copy_from_slice(&row[x0..x0 + n]);
                let last = row[nx - 1];
                dst[n..].fill(last);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn build(dims: [usize; 3]) -> BrickedVolume {
        let mut b = BrickedVolumeBuilder::new(dims, u64::MAX).unwrap();
        b.fill_slices::<(), _>(|w| {
            for (i, v) in w.values.iter_mut().enumerate() {
                *v = (i + w.z * 7) as u16;
            }
            Ok(())
        })
        .unwrap();
        b.finish()
    }

    /// A brick written through `brick_mut` reads back voxel by voxel; bricks outside the volume are `None`.
    #[test]
    fn brick_mut_writes_one_brick() {
        let mut b = BrickedVolumeBuilder::new([64, 64, 64], u64::MAX).unwrap();
        assert_eq!(b.brick_counts(), [2, 2, 2]);
        assert!(b.brick_mut([2, 0, 0]).is_none());
        assert!(b.brick_mut([0, 0, 2]).is_none());
        for (i, v) in b.brick_mut([1, 0, 1]).unwrap().iter_mut().enumerate() {
            *v = i as u16;
        }
        let v = b.finish();
        assert_eq!(v.voxel([32 + 5, 7, 32 + 9]), (5 + 32 * 7 + 1024 * 9) as u16);
        assert_eq!(v.voxel([5, 7, 9]), 0);
        assert_eq!(v.stored_range(), (0, (BRICK_VOXELS - 1) as u16));
    }

    #[test]
    fn voxels_round_trip_and_padding_replicates() {
        let dims = [37, 33, 40];
        let v = build(dims);
        for z in 0..40 {
            for y in 0..33 {
                for x in 0..37 {
                    assert_eq!(v.voxel([x, y, z]), ((y * 37 + x) + z * 7) as u16);
                }
            }
        }
        // Every stored value (padding included) is one of the volume's values, so the range is exact.
        assert_eq!(v.stored_range(), (0, (32 * 37 + 36 + 39 * 7) as u16));
        // Padding of the last brick replicates the border voxel.
        let last = v.brick(v.brick_index([1, 1, 1]));
        assert_eq!(last[BRICK_VOXELS - 1], v.voxel([36, 32, 39]));
        assert_eq!(v.voxel_clamped(-5, 100, 100), v.voxel([0, 32, 39]));
    }

    #[test]
    fn rejects_zero_and_huge_dims() {
        assert!(BrickedVolumeBuilder::new([0, 1, 1], u64::MAX).is_err());
        assert!(BrickedVolumeBuilder::new([usize::MAX, usize::MAX, 2], u64::MAX).is_err());
        assert!(matches!(
            BrickedVolumeBuilder::new([1024, 1024, 1024], 1 << 30),
            Err(VolumeError::TooLarge { .. })
        ));
    }
}
