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
        let c = Arc::new(Classified {
            units: tf.units,
            opacity: tf.opacity.clone(),
            mode,
            visibility,
            class,
            cic,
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
