//! How the render core reads voxels: [`BrickAccess`], one type between the ray loop and the storage.

use crate::{Addressing, BrickedVolume, BRICK, BRICK_SHIFT};

/// Brick-local coordinates a [`BrickWindow`] covers per axis: `-1 ..= 33` (a cell's corners and a gradient
/// stencil at any grid point of the brick, `0 ..= 32`, reach one voxel further).
pub const WINDOW_EDGE: usize = BRICK + 3;

/// Read access to a bricked volume, brick by brick, with 64-bit addressing.
///
/// The ray loop reads voxels only through this type: per brick a [`BrickWindow`] (the brick and the voxels
/// around it that its cells and gradient stencils touch) for vector gathers, and [`BrickAccess::index`] for
/// single voxels anywhere. Storage today is one in-memory array; out-of-core and compressed bricks are meant to
/// come in behind these same calls.
///
/// # Invariants
/// `index` and every window address the same storage the same way: voxel `(x, y, z)` outside the volume reads
/// as the nearest voxel inside it (clamped), which is also what the padding of edge bricks holds.
#[derive(Debug)]
pub struct BrickAccess<'a> {
    vol: &'a BrickedVolume,
    addr: Addressing,
}

/// Brick `b` and its neighbourhood as offsets from the brick's first voxel.
///
/// The storage index of brick-local voxel `(x, y, z)`, each in `-1 ..= 33`, is
/// `origin + ox[x + 1] + oy[y + 1] + oz[z + 1]` (clamped to the volume as [`Addressing`] is). The offsets are
/// `i32` so that vector gathers can add them; [`BrickAccess::window`] only makes a window whose every sum fits.
#[derive(Clone, Debug)]
pub struct BrickWindow {
    /// Storage index of the brick's voxel `(0, 0, 0)`.
    pub origin: usize,
    /// Offsets along x, indexed by local `x + 1`.
    pub ox: [i32; WINDOW_EDGE],
    /// Offsets along y, indexed by local `y + 1`.
    pub oy: [i32; WINDOW_EDGE],
    /// Offsets along z, indexed by local `z + 1`.
    pub oz: [i32; WINDOW_EDGE],
    /// Per axis, the offset from local 31 to local 32 (the next brick's first voxel, or 0 at the volume's
    /// end): `o[33] − o[32]`.
    pub step31: [i32; 3],
}

impl<'a> BrickAccess<'a> {
    /// Access to `vol` (builds its offset tables).
    pub fn new(vol: &'a BrickedVolume) -> Self {
        Self {
            vol,
            addr: Addressing::new(vol),
        }
    }

    /// The volume read.
    pub fn volume(&self) -> &'a BrickedVolume {
        self.vol
    }

    /// The storage every index and window refers to (brick after brick, 64-bit indices).
    #[inline(always)]
    pub fn storage(&self) -> &'a [u16] {
        self.vol.data()
    }

    /// Dimensions in voxels.
    pub fn dims(&self) -> [usize; 3] {
        self.vol.dims()
    }

    /// Bricks per axis.
    pub fn brick_counts(&self) -> [usize; 3] {
        self.vol.brick_counts()
    }

    /// The offset tables.
    pub fn addressing(&self) -> &Addressing {
        &self.addr
    }

    /// Storage index of voxel `(x, y, z)`, each in `-1 ..= 32·bricks + 1`, clamped to the volume.
    #[inline(always)]
    pub fn index(&self, x: i32, y: i32, z: i32) -> usize {
        self.addr.index(x, y, z)
    }

    /// Stored value of voxel `(x, y, z)` (clamped to the volume).
    #[inline(always)]
    pub fn voxel(&self, x: i32, y: i32, z: i32) -> u16 {
        self.vol.data()[self.index(x, y, z)]
    }

    /// Stored values at cell `c`'s eight corners; corner `i` is offset `(i & 1, i >> 1 & 1, i >> 2 & 1)`.
    #[inline(always)]
    pub fn corners(&self, c: [i32; 3]) -> [u16; 8] {
        let a = &self.addr;
        let d = self.vol.data();
        // Inside one brick: the corners lie at constant strides (edge bricks' padding replicates the border, so
        // this agrees with the clamped addressing).
        if (c[0] & 31) <= 30 && (c[1] & 31) <= 30 && (c[2] & 31) <= 30 {
            let i = self.index(c[0], c[1], c[2]);
            let w = &d[i..=i + 1057];
            return [w[0], w[1], w[32], w[33], w[1024], w[1025], w[1056], w[1057]];
        }
        let (x, y, z) = (c[0] as usize + 1, c[1] as usize + 1, c[2] as usize + 1);
        let (x0, x1) = (a.x[x], a.x[x + 1]);
        let (y0, y1) = (a.y[y], a.y[y + 1]);
        let (z0, z1) = (a.z[z], a.z[z + 1]);
        let r00 = y0 + z0;
        let r10 = y1 + z0;
        let r01 = y0 + z1;
        let r11 = y1 + z1;
        [
            d[r00 + x0],
            d[r00 + x1],
            d[r10 + x0],
            d[r10 + x1],
            d[r01 + x0],
            d[r01 + x1],
            d[r11 + x0],
            d[r11 + x1],
        ]
    }

    /// Linear index of the brick holding voxel `c` (inside the volume's bricks).
    #[inline(always)]
    pub fn brick_of(&self, c: [i32; 3]) -> usize {
        let n = self.vol.brick_counts();
        let b = c.map(|v| (v as usize) >> BRICK_SHIFT);
        (b[2] * n[1] + b[1]) * n[0] + b[0]
    }

    /// Storage index of brick `b`'s first voxel (its local `(0, 0, 0)`).
    #[inline]
    pub fn brick_origin(&self, b: usize) -> usize {
        let base = self.vol.brick_coords(b).map(|c| c * BRICK);
        self.addr.x[base[0] + 1] + self.addr.y[base[1] + 1] + self.addr.z[base[2] + 1]
    }

    /// The window of brick `b`, or `None` when its neighbourhood lies too far apart in storage for `i32`
    /// offsets (bricks per slice beyond about 32 000; the caller then reads through [`BrickAccess::index`]).
    pub fn window(&self, b: usize) -> Option<BrickWindow> {
        let bc = self.vol.brick_coords(b);
        let base = bc.map(|c| c * BRICK);
        let rel = |t: &[usize], b0: usize| -> Option<[i32; WINDOW_EDGE]> {
            // Local coordinate l = -1 ..= 33 is table index b0 + l + 1.
            let o = t[b0 + 1] as i64;
            let mut out = [0i32; WINDOW_EDGE];
            for (i, v) in out.iter_mut().enumerate() {
                *v = i32::try_from(t[b0 + i] as i64 - o).ok()?;
            }
            Some(out)
        };
        let ox = rel(&self.addr.x, base[0])?;
        let oy = rel(&self.addr.y, base[1])?;
        let oz = rel(&self.addr.z, base[2])?;
        // Every sum of three offsets must fit too.
        let span =
            |t: &[i32; WINDOW_EDGE]| t.iter().map(|v| v.unsigned_abs() as u64).max().unwrap_or(0);
        if span(&ox) + span(&oy) + span(&oz) > i32::MAX as u64 {
            return None;
        }
        Some(BrickWindow {
            origin: self.brick_origin(b),
            step31: [ox[33] - ox[32], oy[33] - oy[32], oz[33] - oz[32]],
            ox,
            oy,
            oz,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BrickedVolumeBuilder;

    fn volume(dims: [usize; 3]) -> BrickedVolume {
        let mut b = BrickedVolumeBuilder::new(dims, u64::MAX).unwrap();
        b.fill_slices::<(), _>(|w| {
            for (i, v) in w.values.iter_mut().enumerate() {
                *v = (i * 7 + w.z * 13) as u16;
            }
            Ok(())
        })
        .unwrap();
        b.finish()
    }

    /// Windows and corners read what the clamped addressing reads, across every brick face and the volume's
    /// far edges (dims that are and are not multiples of 32).
    #[test]
    fn windows_and_corners_match_the_addressing() {
        for dims in [[70, 33, 65], [64, 32, 40]] {
            let v = volume(dims);
            let a = BrickAccess::new(&v);
            for b in 0..v.brick_count() {
                let w = a.window(b).expect("small volumes fit");
                let base = v.brick_coords(b).map(|c| (c * BRICK) as i32);
                for z in -1..=33 {
                    for y in -1..=33 {
                        for x in -1..=33 {
                            let i = w.origin as i64
                                + (w.ox[(x + 1) as usize]
                                    + w.oy[(y + 1) as usize]
                                    + w.oz[(z + 1) as usize])
                                    as i64;
                            let g = [base[0] + x, base[1] + y, base[2] + z];
                            assert_eq!(
                                v.data()[i as usize],
                                v.voxel_clamped(g[0] as i64, g[1] as i64, g[2] as i64),
                                "brick {b} local {x},{y},{z}"
                            );
                        }
                    }
                }
                assert_eq!(w.step31[0], w.ox[33] - w.ox[32]);
            }
            let d = dims.map(|n| n as i32);
            for z in 0..d[2] {
                for y in 0..d[1] {
                    for x in 0..d[0] {
                        let c = a.corners([x, y, z]);
                        for (i, &got) in c.iter().enumerate() {
                            let q = [
                                x + (i & 1) as i32,
                                y + (i >> 1 & 1) as i32,
                                z + (i >> 2 & 1) as i32,
                            ];
                            assert_eq!(got, v.voxel_clamped(q[0] as i64, q[1] as i64, q[2] as i64));
                        }
                    }
                }
            }
        }
    }
}
