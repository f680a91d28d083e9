//! The cell invisibility cache (paper §5.4): one bit per cell, set when a ray finds the cell's eight corners
//! invisible, so later rays skip it with one bit test.

use crate::{BrickStats, Classification, OpacityTable};
use brickcast_volume::BRICK_VOXELS;
use std::sync::atomic::{AtomicU64, Ordering};

/// Words of CIC bits per brick (one bit per cell, 32³ cells): cell `c` is bit `c & 63` of word `c >> 6`.
/// (64-bit words: a brick pass copies a brick's bits with half the loads 32-bit words took.)
const WORDS: usize = BRICK_VOXELS / 64;

/// Per-brick invisibility bits, allocated only for bricks that the current classification calls visible.
///
/// # Invariants
/// A set bit means every sample in the cell has zero opacity under the transfer function of the last
/// [`Cic::update`]. Bits are only ever set by [`Cic::mark`] (atomic OR) and cleared by `update`.
#[derive(Debug, Default)]
pub struct Cic {
    bricks: Vec<Option<Box<[AtomicU64]>>>,
}

impl Cic {
    /// An empty cache for `brick_count` bricks.
    pub fn new(brick_count: usize) -> Self {
        Self {
            bricks: (0..brick_count).map(|_| None).collect(),
        }
    }

    /// Follows a TF change: allocates bits for newly visible bricks, frees those of invisible bricks, and resets
    /// only the bricks whose value range meets a value whose visibility changed (`changed`, None = all).
    /// Returns the number of bricks reset.
    pub fn update(
        &mut self,
        stats: &BrickStats,
        class: &Classification,
        changed: Option<&OpacityTable>,
    ) -> usize {
        let mut reset = 0;
        for (b, slot) in self.bricks.iter_mut().enumerate() {
            if !class.brick_visible(b) {
                *slot = None;
                continue;
            }
            match slot {
                None => *slot = Some((0..WORDS).map(|_| AtomicU64::new(0)).collect()),
                Some(bits) => {
                    let r = stats.brick_range(b);
                    if changed.is_none_or(|c| !c.invisible(r[0], r[1])) {
                        for w in bits.iter() {
                            w.store(0, Ordering::Relaxed);
                        }
                        reset += 1;
                    }
                }
            }
        }
        reset
    }

    /// Drops every bit (as after a change of classification mode).
    pub fn clear(&mut self) {
        for s in &mut self.bricks {
            *s = None;
        }
    }

    /// The bits of brick `b` (None when the brick is invisible under the current classification), for loops
    /// that test many cells of one brick.
    #[inline(always)]
    pub fn brick_bits(&self, b: usize) -> Option<&[AtomicU64]> {
        self.bricks[b].as_deref()
    }

    /// True when cell `cell` of a brick's bits (from [`Cic::brick_bits`]) is marked.
    #[inline(always)]
    pub fn bit(bits: &[AtomicU64], cell: usize) -> bool {
        (bits[cell >> 6].load(Ordering::Relaxed) >> (cell & 63)) & 1 != 0
    }

    /// Marks cell `cell` of a brick's bits (from [`Cic::brick_bits`]) invisible.
    #[inline(always)]
    pub fn set_bit(bits: &[AtomicU64], cell: usize) {
        bits[cell >> 6].fetch_or(1u64 << (cell & 63), Ordering::Relaxed);
    }

    /// True when cell `cell` (brick-local linear index, x fastest) of brick `b` is known invisible.
    #[inline(always)]
    pub fn is_invisible(&self, b: usize, cell: usize) -> bool {
        match &self.bricks[b] {
            Some(bits) => (bits[cell >> 6].load(Ordering::Relaxed) >> (cell & 63)) & 1 != 0,
            None => false,
        }
    }

    /// Records that cell `cell` of brick `b` is invisible.
    #[inline]
    pub fn mark(&self, b: usize, cell: usize) {
        if let Some(bits) = &self.bricks[b] {
            bits[cell >> 6].fetch_or(1u64 << (cell & 63), Ordering::Relaxed);
        }
    }

    /// Number of cells marked invisible.
    pub fn marked(&self) -> u64 {
        self.bricks
            .iter()
            .flatten()
            .map(|b| {
                b.iter()
                    .map(|w| w.load(Ordering::Relaxed).count_ones() as u64)
                    .sum::<u64>()
            })
            .sum()
    }

    /// Bytes: the bits of allocated bricks plus one slot pointer per brick.
    pub fn bytes(&self) -> u64 {
        let slots = self.bricks.len() * std::mem::size_of::<Option<Box<[AtomicU64]>>>();
        let bits = self.bricks.iter().flatten().count() * WORDS * 8;
        (slots + bits) as u64
    }
}
