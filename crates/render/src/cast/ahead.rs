//! The voxels of a tile's next brick pass, brought into the second-level cache while the current pass runs.
//!
//! A brick pass reads its brick's voxels at random (a gather per corner), and at long steps most of those
//! reads miss every cache: the volume is larger than the last-level cache and a frame touches each brick's
//! lines once or twice. The next pass's brick is known when a pass starts, and so are the parts of it that
//! may be visible (its level-2 octree nodes, 4³ voxels), so the cache lines of their rows are asked for ahead
//! of time. A burst of hundreds of prefetches stalls the core on its miss buffers (measured: it cost more
//! than it saved), so they are spread: a few lines at each hand-over of the march.
//!
//! A prefetch is a hint: nothing here changes a result.

use brickcast_accel::BrickNodes;
use brickcast_volume::BRICK;

/// Storage `u16`s per 64-byte cache line (a brick's row of 32 voxels is one line).
const LINE_VOXELS: usize = 32;
/// Rows of a brick's slice, voxels of its slices.
const SLICE_VOXELS: usize = BRICK * BRICK;
/// Rows and slices per level-2 node (4³ voxels).
const NODE_EDGE: usize = 4;
/// Level-2 nodes per brick edge.
const NODES: usize = BRICK / NODE_EDGE;

/// The cache lines of one brick still to prefetch.
///
/// # Invariants
/// - Bit `y + 8z` of `blocks` is set while the lines of rows `4y ..= 4y + 3` of slices `4z ..= 4z + 3` of the
///   brick starting at storage index `origin` are not all asked for; of the lowest such block, those of
///   slices `4z .. 4z + slice` have been.
pub(crate) struct Ahead {
    origin: usize,
    blocks: u64,
    slice: u32,
}

impl Ahead {
    /// Nothing to prefetch.
    pub fn none() -> Self {
        Self {
            origin: 0,
            blocks: 0,
            slice: 0,
        }
    }

    /// The rows of the brick at storage index `origin` that its level-2 nodes `nodes` may need (none when the
    /// brick is transparent).
    pub fn new(origin: usize, nodes: &BrickNodes) -> Self {
        let mut blocks = 0u64;
        // Node n's bits interleave x, y, z (x lowest): each word of 64 nodes is one octant (bits 6..9 of n).
        for (o, &w) in nodes.l2.iter().enumerate() {
            if w == 0 {
                continue;
            }
            // Folded over x: each node's bit ORed onto the one of its row with x bits 0 and 3 clear.
            let w = (w | w >> 1) & 0x5555_5555_5555_5555;
            let w = (w | w >> 8) & 0x0055_0055_0055_0055;
            for b in [
                0usize, 2, 4, 6, 16, 18, 20, 22, 32, 34, 36, 38, 48, 50, 52, 54,
            ] {
                if w >> b & 1 != 0 {
                    let y = (b >> 1 & 1) | (b >> 4 & 1) << 1 | (o >> 1 & 1) << 2;
                    let z = (b >> 2 & 1) | (b >> 5 & 1) << 1 | (o >> 2 & 1) << 2;
                    blocks |= 1 << (y + NODES * z);
                }
            }
        }
        Self {
            origin,
            blocks,
            slice: 0,
        }
    }

    /// True when some line is still to be asked for.
    #[inline(always)]
    pub fn pending(&self) -> bool {
        self.blocks != 0
    }

    /// Asks for the lines of up to `n` more slices of a block (four consecutive lines each) of `storage`.
    #[inline(always)]
    pub fn issue(&mut self, storage: &[u16], n: u32) {
        self.each_line(n, |at| crate::simd::prefetch_l2(storage, at));
    }

    /// The storage index of each line of up to `n` more block slices, given to `f`; what [`Self::issue`]
    /// prefetches.
    #[inline(always)]
    fn each_line(&mut self, n: u32, mut f: impl FnMut(usize)) {
        for _ in 0..n {
            if self.blocks == 0 {
                return;
            }
            let b = self.blocks.trailing_zeros() as usize;
            let (by, bz) = (b % NODES, b / NODES);
            let at = self.origin
                + (NODE_EDGE * bz + self.slice as usize) * SLICE_VOXELS
                + NODE_EDGE * by * LINE_VOXELS;
            for line in 0..NODE_EDGE {
                f(at + line * LINE_VOXELS);
            }
            self.slice += 1;
            if self.slice == NODE_EDGE as u32 {
                self.slice = 0;
                self.blocks &= self.blocks - 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    /// Level-2 bits with node `n` set for each `n` in `nodes`.
    fn bits(nodes: &[usize]) -> BrickNodes {
        let mut l2 = [0u64; 8];
        for &n in nodes {
            l2[n >> 6] |= 1 << (n & 63);
        }
        BrickNodes { l2, l0: 0 }
    }

    /// Brick-local coordinates of level-2 node `n` (its index interleaves x, y, z, x lowest).
    fn node_coords(n: usize) -> [usize; 3] {
        let mut c = [0; 3];
        for bit in 0..9 {
            c[bit % 3] |= (n >> bit & 1) << (bit / 3);
        }
        c
    }

    /// Every line the brick's visible nodes' voxels lie in, brute force.
    fn expected(origin: usize, nodes: &[usize]) -> BTreeSet<usize> {
        let mut lines = BTreeSet::new();
        for &n in nodes {
            let [_, y, z] = node_coords(n).map(|v| v * NODE_EDGE);
            for pz in z..z + NODE_EDGE {
                for py in y..y + NODE_EDGE {
                    lines.insert(origin + pz * SLICE_VOXELS + py * LINE_VOXELS);
                }
            }
        }
        lines
    }

    #[test]
    fn prefetches_exactly_the_lines_of_visible_nodes() {
        let origin = 3 * BRICK * BRICK * BRICK;
        // None, one node, a corner node, a scattered set, every node.
        let scattered: Vec<usize> = (0..512).filter(|n| (n * 37) % 11 < 3).collect();
        let all: Vec<usize> = (0..512).collect();
        for nodes in [vec![], vec![5], vec![511], scattered, all] {
            let mut a = Ahead::new(origin, &bits(&nodes));
            assert_eq!(a.pending(), !nodes.is_empty());
            let mut got = Vec::new();
            // A few slices at a time, as the march asks.
            while a.pending() {
                a.each_line(3, |at| got.push(at));
            }
            let unique: BTreeSet<usize> = got.iter().copied().collect();
            assert_eq!(unique.len(), got.len(), "no line asked for twice");
            assert_eq!(unique, expected(origin, &nodes));
        }
        assert!(!Ahead::none().pending());
    }

    #[test]
    fn prefetch_hints_outside_the_storage_do_not_fault() {
        // The last brick of a small storage, and indices past its end: hints only, never read.
        let storage = vec![7u16; 2 * BRICK * BRICK * BRICK];
        let mut a = Ahead::new(storage.len() - 100, &bits(&[0, 200, 511]));
        while a.pending() {
            a.issue(&storage, 4);
        }
        crate::simd::prefetch_l2(&storage, usize::MAX / 4);
        assert!(storage.iter().all(|&v| v == 7));
    }
}
