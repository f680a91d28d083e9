//! Pre-processing: QBH and min–max octree per brick.

use brickcast_volume::{Addressing, BrickedVolume, BRICK};
use rayon::prelude::*;

/// Bins of the quantized binary histogram.
pub const QBH_BINS: usize = 32;
/// Nodes per octree level under the brick: 8 (16³ cells), 64 (8³), 512 (4³).
pub const LEVEL_NODES: [usize; 3] = [8, 64, 512];
/// Min–max pairs stored per brick: the brick itself and its three levels.
pub const NODES_PER_BRICK: usize = 1 + 8 + 64 + 512;
/// Offset of each level's pairs in a brick's block: brick at 0, level 0 at 1, level 1 at 9, level 2 at 73.
const LEVEL_OFFSET: [usize; 3] = [1, 9, 73];
/// Edge of a level-2 node, in cells.
const L2_EDGE: usize = 4;

/// Index of the level-2 node that holds cell `c` (brick-local, 0..32 per axis), in the hierarchical order:
/// `(level-0 child << 6) | (level-1 child << 3) | level-2 child`, each child index `x | y << 1 | z << 2`.
#[inline(always)]
pub fn node_index(c: [usize; 3]) -> usize {
    let bit = |s: usize| ((c[0] >> s) & 1) | (((c[1] >> s) & 1) << 1) | (((c[2] >> s) & 1) << 2);
    (bit(4) << 6) | (bit(3) << 3) | bit(2)
}

/// Brick-local origin (in cells) of level-2 node `i`.
#[inline]
pub fn node_origin(level: usize, i: usize) -> [usize; 3] {
    let mut o = [0usize; 3];
    for l in 0..=level {
        let child = (i >> (3 * (level - l))) & 7;
        let edge = 16 >> l;
        o[0] += (child & 1) * edge;
        o[1] += ((child >> 1) & 1) * edge;
        o[2] += ((child >> 2) & 1) * edge;
    }
    o
}

/// Per-brick statistics, computed once at load.
///
/// # Invariants
/// - `minmax[b * NODES_PER_BRICK + n]` bounds every voxel an interpolation inside node `n` of brick `b` touches:
///   for a node of cells `[o, o + s)` that is the voxels `[o, o + s]` (clamped to the volume).
/// - `qbh[b]` bit `i` is set iff one of those voxels of the brick falls in bin `i`.
#[derive(Debug)]
pub struct BrickStats {
    minmax: Vec<[u16; 2]>,
    qbh: Vec<u32>,
    stored_lo: u16,
    stored_hi: u16,
}

impl BrickStats {
    /// Computes the statistics of every brick, in parallel.
    pub fn build(vol: &BrickedVolume) -> Self {
        let addr = Addressing::new(vol);
        let (lo, hi) = vol.stored_range();
        let data = vol.data();
        // QBH bin of every stored value, so the per-voxel work is one table lookup.
        let bin_of: Vec<u8> = (lo..=hi).map(|v| qbh_bin(v, lo, hi) as u8).collect();
        const E: usize = BRICK + 1;
        // Filled in place, brick by brick: no per-brick vectors and no second copy of the octrees (a 9 GB volume's
        // octrees are 340 MB).
        let mut minmax = vec![[u16::MAX, 0u16]; vol.brick_count() * NODES_PER_BRICK];
        let mut qbh = vec![0u32; vol.brick_count()];
        minmax
            .par_chunks_mut(NODES_PER_BRICK)
            .zip(qbh.par_iter_mut())
            .enumerate()
            .for_each_init(
                || vec![0u16; E * E * E],
                |block, (b, (mm, q))| {
                    let bc = vol.brick_coords(b);
                    let base = bc.map(|c| c * BRICK);
                    // The brick's voxels plus the +1 margin on the far faces (neighbour bricks, clamped at the border).
                    for z in 0..E {
                        for y in 0..E {
                            let row = addr.y[base[1] + y + 1] + addr.z[base[2] + z + 1];
                            let out = &mut block[(z * E + y) * E..(z * E + y + 1) * E];
                            for (x, o) in out.iter_mut().enumerate() {
                                *o = data[row + addr.x[base[0] + x + 1]];
                            }
                        }
                    }
                    let mut bits = 0u32;
                    for &v in block.iter() {
                        bits |= 1 << bin_of[(v - lo) as usize];
                    }
                    *q = bits;
                    for n in 0..LEVEL_NODES[2] {
                        let o = node_origin(2, n);
                        let (mut nlo, mut nhi) = (u16::MAX, 0u16);
                        for z in 0..=L2_EDGE {
                            for y in 0..=L2_EDGE {
                                let r = ((o[2] + z) * E + o[1] + y) * E + o[0];
                                for &v in &block[r..r + L2_EDGE + 1] {
                                    nlo = nlo.min(v);
                                    nhi = nhi.max(v);
                                }
                            }
                        }
                        mm[LEVEL_OFFSET[2] + n] = [nlo, nhi];
                    }
                    // Parents are the union of their children (which already carry the margin).
                    for level in (0..2).rev() {
                        for n in 0..LEVEL_NODES[level] {
                            let mut r = [u16::MAX, 0u16];
                            for c in 0..8 {
                                let ch = mm[LEVEL_OFFSET[level + 1] + n * 8 + c];
                                r = [r[0].min(ch[0]), r[1].max(ch[1])];
                            }
                            mm[LEVEL_OFFSET[level] + n] = r;
                        }
                    }
                    let mut r = [u16::MAX, 0u16];
                    for c in 0..8 {
                        let ch = mm[LEVEL_OFFSET[0] + c];
                        r = [r[0].min(ch[0]), r[1].max(ch[1])];
                    }
                    mm[0] = r;
                },
            );
        Self {
            minmax,
            qbh,
            stored_lo: lo,
            stored_hi: hi,
        }
    }

    /// Number of bricks.
    pub fn brick_count(&self) -> usize {
        self.qbh.len()
    }
    /// Stored range of the volume (the QBH bins divide it).
    pub fn stored_range(&self) -> (u16, u16) {
        (self.stored_lo, self.stored_hi)
    }
    /// Range of brick `b` (margin included).
    #[inline]
    pub fn brick_range(&self, b: usize) -> [u16; 2] {
        self.minmax[b * NODES_PER_BRICK]
    }
    /// Range of node `n` of `level` in brick `b`.
    #[inline]
    pub fn node_range(&self, b: usize, level: usize, n: usize) -> [u16; 2] {
        self.minmax[b * NODES_PER_BRICK + LEVEL_OFFSET[level] + n]
    }
    /// The QBH of brick `b`.
    #[inline]
    pub fn qbh(&self, b: usize) -> u32 {
        self.qbh[b]
    }
    /// QBH bin of stored value `v`.
    #[inline]
    pub fn bin(&self, v: u16) -> usize {
        qbh_bin(v, self.stored_lo, self.stored_hi)
    }
    /// Bytes of the QBHs.
    pub fn qbh_bytes(&self) -> u64 {
        (self.qbh.len() * 4) as u64
    }
    /// Bytes of the min–max octrees.
    pub fn minmax_bytes(&self) -> u64 {
        (self.minmax.len() * 4) as u64
    }
}

/// 32 equal bins over `[lo, hi]`.
#[inline]
pub(crate) fn qbh_bin(v: u16, lo: u16, hi: u16) -> usize {
    let span = (hi as u32 - lo as u32) + 1;
    ((v.saturating_sub(lo) as u32 * QBH_BINS as u32) / span).min(QBH_BINS as u32 - 1) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use brickcast_testing::volume_from_fn;

    #[test]
    fn node_index_and_origin_agree() {
        for n in 0..512 {
            let o = node_origin(2, n);
            for dz in 0..4 {
                for dy in 0..4 {
                    for dx in 0..4 {
                        assert_eq!(node_index([o[0] + dx, o[1] + dy, o[2] + dz]), n);
                    }
                }
            }
        }
        // The eight level-2 children of a level-1 node are consecutive.
        assert_eq!(node_origin(1, 5), node_origin(2, 5 * 8));
    }

    #[test]
    fn octree_and_qbh_match_brute_force() {
        let dims = [45, 70, 33];
        let v = volume_from_fn(dims, |x, y, z| {
            ((x * 37.0 + y * 11.0 + z * z * 3.0) % 4000.0) + if x > 40.0 { 3000.0 } else { 0.0 }
        });
        let bv = v.bricks();
        let s = BrickStats::build(bv);
        let (lo, hi) = bv.stored_range();
        for b in 0..bv.brick_count() {
            let bc = bv.brick_coords(b);
            for level in 0..3 {
                for n in 0..LEVEL_NODES[level] {
                    let o = node_origin(level, n);
                    let edge = 16 >> level;
                    let mut r = [u16::MAX, 0];
                    for z in 0..=edge {
                        for y in 0..=edge {
                            for x in 0..=edge {
                                let p =
                                    [0, 1, 2].map(|i| (bc[i] * 32 + o[i] + [x, y, z][i]) as i64);
                                let val = bv.voxel_clamped(p[0], p[1], p[2]);
                                r = [r[0].min(val), r[1].max(val)];
                            }
                        }
                    }
                    assert_eq!(
                        s.node_range(b, level, n),
                        r,
                        "brick {b} level {level} node {n}"
                    );
                }
            }
            let mut q = 0u32;
            let mut r = [u16::MAX, 0];
            for z in 0..=32 {
                for y in 0..=32 {
                    for x in 0..=32 {
                        let val = bv.voxel_clamped(
                            (bc[0] * 32 + x) as i64,
                            (bc[1] * 32 + y) as i64,
                            (bc[2] * 32 + z) as i64,
                        );
                        q |= 1 << qbh_bin(val, lo, hi);
                        r = [r[0].min(val), r[1].max(val)];
                    }
                }
            }
            assert_eq!(s.qbh(b), q);
            assert_eq!(s.brick_range(b), r);
        }
    }
}
