//! Pre-rendering state that outlives frames, each part cached and invalidated only by what it depends on:
//!
//! - [`Classified`] depends on the transfer function's *opacity* (points and units) and the classification
//!   order: which stored values are visible, the octree classification, and the cell invisibility cache. A
//!   colour or shading edit keeps it, CIC and all.
//! - [`Lut`] (the step table) depends on the whole transfer function and the step: opacity corrected for the
//!   step, and colour. The viewer's interactive frames (twice the step) and still frames use two tables over
//!   one classification, so switching between them re-classifies nothing.

use crate::tf::{self, Lut, TransferFunction, Units};
use brickcast_accel::{BrickStats, Cic, Classification, ClassifyMode, OpacityTable};
use brickcast_volume::Volume;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Step tables kept (an interactive and a still step for a couple of transfer functions).
const TABLES_KEPT: usize = 4;

/// The transfer-function-dependent classification.
pub(crate) struct Classified {
    units: Units,
    opacity: Vec<[f64; 2]>,
    pub mode: ClassifyMode,
    /// Which stored values are visible.
    pub visibility: OpacityTable,
    pub class: Classification,
    pub cic: Cic,
    /// Which blocks of 2³ bricks hold no brick that may be visible.
    pub blocks: BlockMap,
}

/// Per block of 2 × 2 × 2 bricks (a box of 64³ cells aligned at multiples of 64), whether every brick in it is
/// transparent: a ray whose sample lies in such a block jumps out of the whole block at once (one jump where
/// brick by brick would take up to three), landing on the same first sample of a brick that may be visible.
///
/// # Invariants
/// Bit `b` of `bits` is set iff no brick of block `b` (blocks numbered x fastest, `counts` per axis) is
/// visible by the classification it was built from.
pub(crate) struct BlockMap {
    counts: [usize; 3],
    bits: Vec<u64>,
}

/// Cells per block edge, as a shift: two bricks.
pub(crate) const BLOCK_SHIFT: u32 = brickcast_volume::BRICK_SHIFT as u32 + 1;

impl BlockMap {
    /// The blocks of a volume of `bricks` bricks per axis, classified by `class`.
    pub fn new(class: &Classification, bricks: [usize; 3]) -> Self {
        let (counts, words) = Self::size(bricks);
        // Every block transparent until one of its bricks is not.
        let mut bits = vec![u64::MAX; words];
        for z in 0..bricks[2] {
            for y in 0..bricks[1] {
                for x in 0..bricks[0] {
                    if class.brick_visible((z * bricks[1] + y) * bricks[0] + x) {
                        let b = ((z / 2) * counts[1] + y / 2) * counts[0] + x / 2;
                        bits[b / 64] &= !(1 << (b % 64));
                    }
                }
            }
        }
        Self { counts, bits }
    }

    /// True when the block holding `cell` (inside the volume) has no brick that may be visible.
    #[inline(always)]
    pub fn transparent(&self, cell: [i32; 3]) -> bool {
        let c = cell.map(|v| (v as u32 >> BLOCK_SHIFT) as usize);
        debug_assert!((0..3).all(|a| c[a] < self.counts[a]));
        let b = (c[2] * self.counts[1] + c[1]) * self.counts[0] + c[0];
        self.bits
            .get(b / 64)
            .is_some_and(|w| w >> (b % 64) & 1 == 1)
    }

    /// Bytes of the map.
    pub fn bytes(&self) -> u64 {
        (self.bits.len() * 8) as u64
    }

    /// Bytes of the map of a volume of `bricks` bricks per axis.
    pub fn bytes_for(bricks: [usize; 3]) -> u64 {
        (Self::size(bricks).1 * 8) as u64
    }

    /// Blocks per axis and 64-bit words of the map of a volume of `bricks` bricks per axis.
    fn size(bricks: [usize; 3]) -> ([usize; 3], usize) {
        let counts = bricks.map(|n| n.div_ceil(2));
        (counts, (counts[0] * counts[1] * counts[2]).div_ceil(64))
    }
}

impl Classified {
    fn matches(&self, tf: &TransferFunction, mode: ClassifyMode) -> bool {
        self.mode == mode && self.units == tf.units && self.opacity == tf.opacity
    }
}

/// What a classification cost.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct ClassifyReport {
    /// Seconds to build the visibility table and classify every brick's octree.
    pub seconds: f64,
    /// Bricks that may hold visible data.
    pub visible_bricks: usize,
    /// Bricks whose CIC was reset (incrementally: only bricks whose value range meets a value whose visibility
    /// changed); `None` when the CIC started empty.
    pub cic_reset: Option<usize>,
}

/// What preparing a frame did.
#[derive(Clone, Copy, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct PrepareReport {
    /// The classification, when this frame had to classify (a new opacity or classification order).
    pub classified: Option<ClassifyReport>,
    /// Seconds to build the step table, when this frame had to (a new transfer function or step).
    pub table_s: Option<f64>,
}

struct Table {
    tf: TransferFunction,
    step: f32,
    lut: Arc<Lut>,
}

/// The renderer's caches.
#[derive(Default)]
pub(crate) struct Prepared {
    classified: Mutex<Option<Arc<Classified>>>,
    tables: Mutex<Vec<Table>>,
}

impl Prepared {
    /// The classification for `tf` and `mode`, classified now if the cached one is for another opacity.
    pub fn classified(
        &self,
        stats: &BrickStats,
        volume: &Volume,
        tf: &TransferFunction,
        mode: ClassifyMode,
    ) -> (Arc<Classified>, Option<ClassifyReport>) {
        let mut slot = self.classified.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(c) = slot.as_ref().filter(|c| c.matches(tf, mode)) {
            return (c.clone(), None);
        }
        let t = Instant::now();
        let visibility = tf::visibility(tf, volume, |v| stats.bin(v));
        let class = Classification::new(stats, &visibility, mode);
        // The CIC is reused and reset incrementally when no frame in flight holds the old classification (and
        // the order is the same); otherwise it starts empty.
        let old = slot.take().and_then(|c| Arc::try_unwrap(c).ok());
        let (mut cic, changed) = match old {
            Some(o) if o.mode == mode => {
                let changed = o.visibility.changed(&visibility);
                (o.cic, Some(changed))
            }
            _ => (Cic::new(stats.brick_count()), None),
        };
        let reset = cic.update(stats, &class, changed.as_ref());
        let visible_bricks = (0..stats.brick_count())
            .filter(|&b| class.brick_visible(b))
            .count();
        let blocks = BlockMap::new(&class, volume.bricks().brick_counts());
        let c = Arc::new(Classified {
            units: tf.units,
            opacity: tf.opacity.clone(),
            mode,
            visibility,
            class,
            cic,
            blocks,
        });
        *slot = Some(c.clone());
        let report = ClassifyReport {
            seconds: t.elapsed().as_secs_f64(),
            visible_bricks,
            cic_reset: changed.map(|_| reset),
        };
        (c, Some(report))
    }

    /// The step table for `tf` and `step`, built now if none is cached; with its build time when built.
    pub fn table(
        &self,
        volume: &Volume,
        tf: &TransferFunction,
        step: f32,
    ) -> (Arc<Lut>, Option<f64>) {
        let mut tables = self.tables.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = tables.iter().position(|t| {
            t.step == step
                && t.tf.opacity == tf.opacity
                && t.tf.color == tf.color
                && t.tf.units == tf.units
        }) {
            // Most recently used last.
            let t = tables.remove(i);
            let lut = t.lut.clone();
            tables.push(t);
            return (lut, None);
        }
        let t = Instant::now();
        let lut = Arc::new(Lut::new(tf, volume, step));
        if tables.len() == TABLES_KEPT {
            tables.remove(0);
        }
        tables.push(Table {
            tf: tf.clone(),
            step,
            lut: lut.clone(),
        });
        (lut, Some(t.elapsed().as_secs_f64()))
    }

    /// The current classification, if any.
    pub fn current(&self) -> Option<Arc<Classified>> {
        self.classified
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use brickcast_testing::volume_from_fn;

    /// Every cell's block is transparent exactly when no brick of its 2³ block is visible, on a volume whose
    /// brick counts are odd (partial blocks at the far faces) with visible data in two separate spots.
    #[test]
    fn block_map_marks_blocks_without_visible_bricks() {
        let dims = [150, 100, 70];
        let v = volume_from_fn(dims, |x, y, z| {
            if (x - 20.0).abs() < 5.0 && (y - 80.0).abs() < 5.0 && z < 10.0 || x > 140.0 && z > 60.0
            {
                2000.0
            } else {
                100.0
            }
        });
        let stats = BrickStats::build(v.bricks());
        let (lo, hi) = stats.stored_range();
        let alpha: Vec<f32> = (lo..=hi)
            .map(|s| if s >= 1000 { 0.5 } else { 0.0 })
            .collect();
        let table = OpacityTable::new(lo, &alpha, |_| 0);
        let class = Classification::new(&stats, &table, ClassifyMode::Post);
        let counts = v.bricks().brick_counts();
        let map = BlockMap::new(&class, counts);
        assert_eq!(map.bytes(), BlockMap::bytes_for(counts));
        let mut seen = [0usize; 2];
        for z in (0..dims[2] as i32).step_by(7) {
            for y in (0..dims[1] as i32).step_by(5) {
                for x in (0..dims[0] as i32).step_by(3) {
                    let block = [x, y, z].map(|c| (c >> BLOCK_SHIFT) as usize);
                    let mut any = false;
                    for b in 0..counts[0] * counts[1] * counts[2] {
                        let bc = [
                            b % counts[0],
                            b / counts[0] % counts[1],
                            b / (counts[0] * counts[1]),
                        ];
                        if bc.iter().zip(&block).all(|(c, k)| c / 2 == *k) {
                            any |= class.brick_visible(b);
                        }
                    }
                    assert_eq!(map.transparent([x, y, z]), !any, "cell {x} {y} {z}");
                    seen[any as usize] += 1;
                }
            }
        }
        // Both kinds occur.
        assert!(seen[0] > 0 && seen[1] > 0, "{seen:?}");
    }
}
