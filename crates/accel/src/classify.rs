//! TF-dependent classification of bricks and octree nodes.

use crate::stats::{BrickStats, LEVEL_NODES, QBH_BINS};
use rayon::prelude::*;

/// Which stored values a transfer function gives non-zero opacity.
///
/// # Invariants
/// `prefix[k]` is the number of visible stored values in `[lo, lo + k)`; `prefix.len() == hi - lo + 2`.
#[derive(Clone, Debug)]
pub struct OpacityTable {
    lo: u16,
    hi: u16,
    prefix: Vec<u32>,
    bins: u32,
}

impl OpacityTable {
    /// Builds the table from the opacity of every stored value in `[lo, hi]` (`alpha[i]` for `lo + i`).
    /// `bin` maps a stored value to its QBH bin.
    pub fn new(lo: u16, alpha: &[f32], bin: impl Fn(u16) -> usize) -> Self {
        assert!(!alpha.is_empty(), "opacity table needs at least one entry");
        let hi = lo as usize + alpha.len() - 1;
        assert!(
            hi <= u16::MAX as usize,
            "opacity table beyond the u16 range"
        );
        let mut prefix = Vec::with_capacity(alpha.len() + 1);
        let mut count = 0u32;
        let mut bins = 0u32;
        prefix.push(0);
        for (i, &a) in alpha.iter().enumerate() {
            if a != 0.0 {
                count += 1;
                bins |= 1 << bin((lo as usize + i) as u16);
            }
            prefix.push(count);
        }
        Self {
            lo,
            hi: hi as u16,
            prefix,
            bins,
        }
    }
    /// True when every stored value in `[a, b]` has zero opacity (values outside the table count as invisible).
    #[inline(always)]
    pub fn invisible(&self, a: u16, b: u16) -> bool {
        debug_assert!(a <= b);
        let a = a.max(self.lo);
        let b = b.min(self.hi);
        if a > b {
            return true;
        }
        self.prefix[(b - self.lo) as usize + 1] == self.prefix[(a - self.lo) as usize]
    }
    /// The prefix counts and the lowest value they cover: value `v` in `[lo, hi]` is visible iff
    /// `prefix[v − lo + 1] > prefix[v − lo]`, and `[a, b]` holds no visible value iff
    /// `prefix[b − lo + 1] == prefix[a − lo]` (for vector lookups).
    pub fn prefix(&self) -> (&[u32], u16) {
        (&self.prefix, self.lo)
    }
    /// QBH bins that hold a visible value.
    pub fn bins(&self) -> u32 {
        self.bins
    }
    /// Stored values whose visibility differs between `self` and `other` lie in the returned table's visible set.
    pub fn changed(&self, other: &OpacityTable) -> OpacityTable {
        let lo = self.lo.min(other.lo);
        let hi = self.hi.max(other.hi);
        let vis = |t: &OpacityTable, v: u16| !t.invisible(v, v);
        let diff: Vec<f32> = (lo..=hi)
            .map(|v| {
                if vis(self, v) != vis(other, v) {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        OpacityTable::new(lo, &diff, |_| 0)
    }
}

/// Post-classification interpolates values (so min–max tests apply); pre-classification interpolates classified
/// colours at the grid points (so the QBH test applies too, and is exact per bin).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum ClassifyMode {
    /// Interpolate, then classify.
    #[default]
    Post,
    /// Classify the grid points, then interpolate.
    Pre,
}

/// State of a level-0 node (2 bits).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeState {
    /// Every value in the node is invisible.
    Transparent = 0,
    /// Every level-2 descendant may be visible.
    Opaque = 1,
    /// Some descendants are transparent.
    Mixed = 2,
}

/// One brick's classification, copied out of [`Classification`] (66 bytes).
#[derive(Clone, Copy, Debug)]
pub struct BrickNodes {
    /// Level-2 bits: node `n` is bit `n & 63` of word `n >> 6`.
    pub l2: [u64; 8],
    /// Level-0 states, 2 bits per node.
    pub l0: u16,
}

impl BrickNodes {
    /// True when level-2 node `n` (0..512) may hold visible data.
    #[inline(always)]
    pub fn node_visible(&self, n: usize) -> bool {
        (self.l2[n >> 6 & 7] >> (n & 63)) & 1 != 0
    }
    /// True when level-0 node `i` (0..8) is transparent.
    #[inline(always)]
    pub fn level0_transparent(&self, i: usize) -> bool {
        (self.l0 >> (2 * (i & 7))) & 3 == NodeState::Transparent as u16
    }
    /// True when level-1 node `n` (0..64) is transparent (its byte of level-2 bits is 0).
    #[inline(always)]
    pub fn level1_transparent(&self, n: usize) -> bool {
        (self.l2[n >> 3 & 7] >> ((n & 7) * 8)) as u8 == 0
    }
}

/// Per-TF classification of every brick's octree.
///
/// # Invariants
/// - Level-2 bit `n` of brick `b` is 0 only if every value of node `n` is invisible.
/// - A level-1 node is transparent iff its byte of level-2 bits is 0.
/// - A brick is transparent iff its four level-0 states are all `Transparent`.
#[derive(Debug)]
pub struct Classification {
    l2: Vec<[u64; 8]>,
    l0: Vec<u16>,
}

impl Classification {
    /// Classifies every brick against `table`, in parallel.
    pub fn new(stats: &BrickStats, table: &OpacityTable, mode: ClassifyMode) -> Self {
        let bins = table.bins();
        let per: Vec<([u64; 8], u16)> = (0..stats.brick_count())
            .into_par_iter()
            .map(|b| {
                let r = stats.brick_range(b);
                let brick_invisible = table.invisible(r[0], r[1])
                    || (mode == ClassifyMode::Pre && stats.qbh(b) & bins == 0);
                let mut l2 = [0u64; 8];
                let mut l0 = 0u16;
                if brick_invisible {
                    return (l2, l0);
                }
                for n in 0..LEVEL_NODES[2] {
                    let r = stats.node_range(b, 2, n);
                    if !table.invisible(r[0], r[1]) {
                        l2[n >> 6] |= 1 << (n & 63);
                    }
                }
                for (i, &word) in l2.iter().enumerate() {
                    // Level-0 node i owns level-2 nodes 64i..64i+64: one u64.
                    let r = stats.node_range(b, 0, i);
                    let state = if word == 0 || table.invisible(r[0], r[1]) {
                        NodeState::Transparent
                    } else if word == u64::MAX {
                        NodeState::Opaque
                    } else {
                        NodeState::Mixed
                    };
                    l0 |= (state as u16) << (2 * i);
                }
                // A level-0 node found transparent by its own range clears its level-2 bits too.
                for (i, word) in l2.iter_mut().enumerate() {
                    if (l0 >> (2 * i)) & 3 == NodeState::Transparent as u16 {
                        *word = 0;
                    }
                }
                (l2, l0)
            })
            .collect();
        let (l2, l0) = per.into_iter().unzip();
        let _ = QBH_BINS;
        Self { l2, l0 }
    }

    /// True when brick `b` may hold visible data.
    #[inline(always)]
    pub fn brick_visible(&self, b: usize) -> bool {
        self.l0[b] != 0
    }
    /// State of level-0 node `i` of brick `b`.
    #[inline]
    pub fn level0(&self, b: usize, i: usize) -> NodeState {
        match (self.l0[b] >> (2 * i)) & 3 {
            0 => NodeState::Transparent,
            1 => NodeState::Opaque,
            _ => NodeState::Mixed,
        }
    }
    /// The byte of level-2 bits of level-1 node `n` (0..64) of brick `b`: 0 means transparent.
    #[inline]
    pub fn level1_byte(&self, b: usize, n: usize) -> u8 {
        (self.l2[b][n >> 3] >> ((n & 7) * 8)) as u8
    }
    /// Brick `b`'s level-2 bits and level-0 states, for loops that test many nodes of one brick.
    #[inline(always)]
    pub fn brick_nodes(&self, b: usize) -> BrickNodes {
        BrickNodes {
            l2: self.l2[b],
            l0: self.l0[b],
        }
    }
    /// True when level-2 node `n` of brick `b` may hold visible data.
    #[inline(always)]
    pub fn node_visible(&self, b: usize, n: usize) -> bool {
        (self.l2[b][n >> 6] >> (n & 63)) & 1 != 0
    }
    /// Bytes of the classification: 64 bytes of level-2 bits and 2 bytes of level-0 states per brick.
    pub fn bytes(&self) -> u64 {
        (self.l2.len() * 64 + self.l0.len() * 2) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::node_origin;
    use brickcast_testing::volume_from_fn;

    fn ramp_table(lo: u16, hi: u16, from: u16) -> OpacityTable {
        let alpha: Vec<f32> = (lo..=hi)
            .map(|v| if v >= from { 0.5 } else { 0.0 })
            .collect();
        OpacityTable::new(lo, &alpha, |_| 0)
    }

    #[test]
    fn range_test_matches_brute_force() {
        let alpha: Vec<f32> = (0..300)
            .map(|v| {
                if (100..120).contains(&v) || v == 250 {
                    0.1
                } else {
                    0.0
                }
            })
            .collect();
        let t = OpacityTable::new(10, &alpha, |_| 0);
        for a in 0..330u16 {
            for b in a..330u16 {
                let brute =
                    (a..=b).all(|v| !(10..=309).contains(&v) || alpha[(v - 10) as usize] == 0.0);
                assert_eq!(t.invisible(a, b), brute, "[{a}, {b}]");
            }
        }
    }

    #[test]
    fn classification_is_conservative_and_exact_for_ranges() {
        let dims = [64, 40, 50];
        let v = volume_from_fn(dims, |x, y, z| {
            if (x - 30.0).powi(2) + (y - 20.0).powi(2) + (z - 25.0).powi(2) < 100.0 {
                2000.0
            } else {
                100.0 + x
            }
        });
        let s = BrickStats::build(v.bricks());
        let (lo, hi) = s.stored_range();
        let t = ramp_table(lo, hi, 1000);
        let c = Classification::new(&s, &t, ClassifyMode::Post);
        let bv = v.bricks();
        for b in 0..bv.brick_count() {
            let bc = bv.brick_coords(b);
            let mut any_brick = false;
            for n in 0..512 {
                let o = node_origin(2, n);
                let mut any = false;
                for z in 0..=4 {
                    for y in 0..=4 {
                        for x in 0..=4 {
                            let p = [0, 1, 2].map(|i| (bc[i] * 32 + o[i] + [x, y, z][i]) as i64);
                            any |= bv.voxel_clamped(p[0], p[1], p[2]) >= 1000;
                        }
                    }
                }
                assert_eq!(c.node_visible(b, n), any, "brick {b} node {n}");
                any_brick |= any;
                assert_eq!(
                    c.level1_byte(b, n / 8) != 0,
                    (0..8).any(|k| c.node_visible(b, n / 8 * 8 + k))
                );
            }
            assert_eq!(c.brick_visible(b), any_brick);
        }
    }

    #[test]
    fn pre_classification_uses_the_qbh() {
        // Two value clusters far apart: min–max says visible, the QBH knows the gap is empty.
        let v = volume_from_fn([32, 32, 32], |x, _, _| if x < 16.0 { 0.0 } else { 4000.0 });
        let s = BrickStats::build(v.bricks());
        let (lo, hi) = s.stored_range();
        let alpha: Vec<f32> = (lo..=hi)
            .map(|v| if (1900..2100).contains(&v) { 1.0 } else { 0.0 })
            .collect();
        let t = OpacityTable::new(lo, &alpha, |v| s.bin(v));
        assert!(Classification::new(&s, &t, ClassifyMode::Post).brick_visible(0));
        assert!(!Classification::new(&s, &t, ClassifyMode::Pre).brick_visible(0));
    }
}
