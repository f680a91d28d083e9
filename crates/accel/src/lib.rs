//! Acceleration structures of the paper (§5), all per brick and all conservative: a structure may call an
//! invisible region visible, never the reverse.
//!
//! - [`BrickStats`] (pre-processing, once per volume): per brick the quantized binary histogram (QBH) and a
//!   3-level min–max octree (8 nodes of 16³, 64 of 8³, 512 of 4³ cells) plus the brick's own range, every range
//!   including the +1 voxel margin that trilinear interpolation of the region's cells touches.
//! - [`OpacityTable`]: which stored values a transfer function makes visible, as a prefix count (the paper's
//!   summed-area table) for O(1) range tests, and as 32 QBH bins.
//! - [`Classification`] (per TF): 1 bit per level-2 node, 2 bits per level-0 node; level 1 is the byte of its
//!   eight level-2 children.
//! - [`Cic`]: the cell invisibility cache, 1 bit per cell, set concurrently with atomic OR.
//! - [`projection`]: template-based octree projection into a z-buffer of first possibly-visible depths.
//! - [`order`]: front-to-back brick orders for the eight view octants.
#![deny(unsafe_code)]
#![warn(missing_docs)]
// Loops over the three axes index several arrays at once; an index reads best there.
#![allow(clippy::needless_range_loop)]

mod cic;
mod classify;
pub mod order;
pub mod projection;
mod stats;

pub use cic::Cic;
pub use classify::{BrickNodes, Classification, ClassifyMode, NodeState, OpacityTable};
pub use stats::{node_index, BrickStats, LEVEL_NODES, NODES_PER_BRICK, QBH_BINS};

/// Bytes of every volume-proportional acceleration structure, as counted by the structures themselves.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct AccelBytes {
    /// Quantized binary histograms.
    pub qbh: u64,
    /// Min–max octrees (brick range included).
    pub minmax_octree: u64,
    /// TF-dependent octree classification.
    pub classification: u64,
    /// Cell invisibility cache (allocated only for bricks visible under the current TF) and its slot table.
    pub cic: u64,
    /// The map of blocks of 2³ bricks none of which is visible (one bit per block; the ray loop jumps them
    /// whole).
    pub brick_blocks: u64,
}

impl AccelBytes {
    /// Sum of all parts.
    pub fn total(&self) -> u64 {
        self.qbh + self.minmax_octree + self.classification + self.cic + self.brick_blocks
    }
}
