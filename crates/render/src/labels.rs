//! Label volumes (segmentations) over the intensity volume: placed on its grid by world coordinates, looked
//! up per sample by the nearest voxel (labels are never interpolated across values), each label with a
//! colour, an opacity and a visibility.
//!
//! Three displays ([`LabelDisplay`]):
//! - `color`: the intensity volume as its transfer function classifies it, each labelled sample in its
//!   label's colour (shaded as before), its opacity times the label's; unlabelled samples unchanged.
//! - `mask`: only the samples of visible labels, in the transfer function's colours.
//! - `surfaces`: the intensity hidden; the visible labels' boundaries as shaded surfaces in the labels'
//!   colours: the isosurface at one half of the visible labels' indicator volume, refined between samples
//!   (an isosurface frame of a derived 0/1000 volume, so every skip of isosurfaces applies).
//!
//! How the accelerations stay exact: a label only lowers a sample's opacity (a factor in `[0, 1]`) or
//! changes its colour, so every region that the transfer function makes transparent (the bricks, octree
//! nodes and CIC cells that are skipped) stays transparent; the label is looked up by the sample's cell and
//! weights, which the reference renderer and the ray caster compute alike, with the same scalar code.
//!
//! # Table formats
//! JSON (`--label-colors table.json`), colours in `[0, 1]`, every field but `value` optional:
//! ```json
//! {"labels": [{"value": 1, "name": "spleen", "color": [0.62, 0.42, 0.35], "opacity": 1, "visible": true}]}
//! ```
//! 3D Slicer's colour table text (`.ctbl`, `.txt`): `value name r g b a` per line, components `0..=255`,
//! `#` comments; the alpha is the label's opacity. Label 0 is the background whatever a table says about it:
//! the display decides how it shows.

use brickcast_volume::{BrickedVolumeBuilder, Mat4, ValueEncoding, Volume};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Most distinct labels other than the background in one label volume (a slot per label in a byte).
pub const MAX_LABELS: usize = 255;
/// Most entries of a label table.
pub const MAX_TABLE: usize = 65536;

/// How a label volume shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelDisplay {
    /// The intensity volume, coloured by label where labelled.
    #[default]
    Color,
    /// The intensity volume inside the visible labels only, in the transfer function's colours.
    Mask,
    /// The visible labels' surfaces alone, shaded, in their colours.
    Surfaces,
}

/// One label's look. Labels without an entry take the default palette ([`palette`]), opacity 1, visible.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelEntry {
    /// The label value, as stored in the label file.
    pub value: u32,
    /// A name, for lists (not used in rendering).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Colour, components in `[0, 1]`; `None`: the default palette's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub color: Option<[f32; 3]>,
    /// A factor in `[0, 1]` on the opacity of the label's samples.
    #[serde(default = "one")]
    pub opacity: f32,
    /// Whether the label shows at all.
    #[serde(default = "yes")]
    pub visible: bool,
}

fn one() -> f32 {
    1.0
}
fn yes() -> bool {
    true
}

impl LabelEntry {
    /// An entry for `value` with the default look.
    pub fn new(value: u32) -> Self {
        Self {
            value,
            name: None,
            color: None,
            opacity: 1.0,
            visible: true,
        }
    }
}

/// The labels part of a render request: how the renderer's label volume shows.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Labels {
    /// Colour, mask or surfaces.
    pub display: LabelDisplay,
    /// Looks of individual labels (the others: palette colour, opacity 1, visible unless `hide_others`).
    pub table: Vec<LabelEntry>,
    /// Hide the labels the table does not list.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub hide_others: bool,
}

impl Labels {
    /// The entry of `value`, if the table has one.
    pub fn entry(&self, value: u32) -> Option<&LabelEntry> {
        self.table.iter().find(|e| e.value == value)
    }

    /// Whether label `value` shows (label 0, the background, is the display's business).
    pub fn visible(&self, value: u32) -> bool {
        self.entry(value)
            .map(|e| e.visible && e.opacity > 0.0)
            .unwrap_or(!self.hide_others)
    }

    /// The colour of label `value`: its entry's, else the palette's.
    pub fn color(&self, value: u32) -> [f32; 3] {
        self.entry(value)
            .and_then(|e| e.color)
            .unwrap_or_else(|| palette(value))
    }

    /// Checks every entry; `field` names the request field in errors.
    pub(crate) fn validate(&self) -> Result<(), String> {
        if self.table.len() > MAX_TABLE {
            return Err(format!("{} entries; at most {MAX_TABLE}", self.table.len()));
        }
        let mut seen = std::collections::HashSet::new();
        for e in &self.table {
            if !seen.insert(e.value) {
                return Err(format!("label {} has two entries", e.value));
            }
            if !(0.0..=1.0).contains(&e.opacity) {
                return Err(format!(
                    "label {}: opacity {} is not in [0, 1]",
                    e.value, e.opacity
                ));
            }
            if let Some(c) = e.color {
                if !c.iter().all(|v| (0.0..=1.0).contains(v)) {
                    return Err(format!(
                        "label {}: colour {c:?} has a component outside [0, 1]",
                        e.value
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The default colour of label `value`: hues a golden angle apart (neighbouring label values, often
/// neighbouring organs, get distinct hues), fairly saturated and bright.
pub fn palette(value: u32) -> [f32; 3] {
    // Golden-ratio conjugate: consecutive hues as far apart as possible on the circle.
    let h = ((value as f64 * 0.618_033_988_749_895 + 0.08) % 1.0) * 6.0;
    let (s, v) = (0.6, 0.95);
    let (i, f) = (h.floor() as u32 % 6, h - h.floor());
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let rgb = match i {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    };
    rgb.map(|c| c as f32)
}

/// Why a label volume or table cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LabelError {
    /// A value that is not a label (labels are whole numbers ≥ 0).
    #[error("label volume: value {value} is not a label (labels are whole numbers from 0 to {max})", max = u32::MAX)]
    NotALabel {
        /// The data value found.
        value: f64,
    },
    /// More distinct labels than a byte holds.
    #[error("label volume: {found} distinct labels besides 0; at most {MAX_LABELS} are supported")]
    TooMany {
        /// Distinct non-zero labels found.
        found: usize,
    },
    /// No labelled voxel falls inside the intensity volume.
    #[error("label volume: none of its {labelled} labelled voxels lies inside the scan (by world coordinates): is it the segmentation of another scan?")]
    NoOverlap {
        /// Labelled voxels in the label file.
        labelled: u64,
    },
    /// The label volume's geometry is unusable.
    #[error("label volume: world_from_voxel is singular")]
    Singular,
    /// The per-voxel label slots do not fit in memory.
    #[error("label volume: cannot allocate {bytes} bytes for the scan's {voxels} voxels")]
    OutOfMemory {
        /// Bytes asked for.
        bytes: u64,
        /// Voxels of the intensity grid.
        voxels: u64,
    },
    /// The label volume is for an intensity volume of other dimensions.
    #[error("label volume of {labels:?} voxels over a scan of {scan:?} voxels")]
    Dims {
        /// The label volume's grid.
        labels: [usize; 3],
        /// The scan's.
        scan: [usize; 3],
    },
    /// A label table file that cannot be read.
    #[error("label table {path}: {reason}")]
    Table {
        /// The file.
        path: String,
        /// What is wrong, with the line where there is one.
        reason: String,
    },
}

/// A label volume placed on an intensity volume's grid: a label slot per voxel of the scan.
///
/// # Invariants
/// - `slots.len() == dims[0]·dims[1]·dims[2]`, x fastest; every slot `< values.len() ≤ MAX_LABELS + 1`.
/// - `values[0] == 0` (the background) and `values` ascending; `counts[s]` voxels hold slot `s`.
#[derive(Clone, Debug)]
pub struct LabelVolume {
    dims: [usize; 3],
    slots: Vec<u8>,
    values: Vec<u32>,
    counts: Vec<u64>,
    /// Per brick of the scan's layout, the slots its samples may look up (the brick's voxels and the next
    /// voxel on each high side, which its cells' corners reach): a bit per slot.
    bricks: Vec<[u64; 4]>,
}

impl LabelVolume {
    /// Places `labels` on the grid of `scan` by world coordinates: each voxel of the scan takes the label of
    /// the label volume's voxel nearest to its centre (0 outside the label volume). The label values are
    /// `labels`' data values (its rescale applied), whole numbers ≥ 0.
    pub fn place(scan: &Volume, labels: &Volume) -> Result<Self, LabelError> {
        // label_from_scan = label_from_world · world_from_scan.
        let inv = labels
            .world_from_voxel()
            .inverse()
            .ok_or(LabelError::Singular)?;
        let m = mat4_mul(&inv, scan.world_from_voxel());
        // Stored label value → label value, for the stored values present.
        let enc = labels.encoding();
        let (lo, hi) = labels.stored_range();
        let mut present = vec![false; hi as usize + 1];
        let ld = labels.dims();
        let lb = labels.bricks();
        let mut labelled = 0u64;
        for z in 0..ld[2] {
            for y in 0..ld[1] {
                for x in 0..ld[0] {
                    let v = lb.voxel([x, y, z]);
                    present[v as usize] = true;
                }
            }
        }
        let mut value_of = vec![0u32; hi as usize + 1];
        for s in lo..=hi {
            if !present[s as usize] {
                continue;
            }
            value_of[s as usize] = label_value(enc, s)?;
        }
        let mut values: Vec<u32> = (lo..=hi)
            .filter(|&s| present[s as usize])
            .map(|s| value_of[s as usize])
            .filter(|&v| v != 0)
            .collect();
        values.sort_unstable();
        values.dedup();
        if values.len() > MAX_LABELS {
            return Err(LabelError::TooMany {
                found: values.len(),
            });
        }
        values.insert(0, 0);
        let slot_of: Vec<u8> = value_of
            .iter()
            .map(|v| values.binary_search(v).map(|s| s as u8).unwrap_or(0))
            .collect();
        for z in 0..ld[2] {
            for y in 0..ld[1] {
                for x in 0..ld[0] {
                    labelled += (slot_of[lb.voxel([x, y, z]) as usize] != 0) as u64;
                }
            }
        }
        let d = scan.dims();
        let mut slots = alloc_slots(d)?;
        let plane = d[0] * d[1];
        slots.par_chunks_mut(plane).enumerate().for_each(|(z, sl)| {
            for y in 0..d[1] {
                let row = &mut sl[y * d[0]..(y + 1) * d[0]];
                let q0 = m.transform_point([0.0, y as f64, z as f64]);
                let dq = m.transform_vector([1.0, 0.0, 0.0]);
                for (x, out) in row.iter_mut().enumerate() {
                    let q = [0, 1, 2].map(|i| q0[i] + x as f64 * dq[i]);
                    // The nearest label voxel: its centre within half a voxel on every axis.
                    let n = q.map(|v| (v + 0.5).floor());
                    let inside = (0..3).all(|i| n[i] >= 0.0 && n[i] < ld[i] as f64);
                    *out = if inside {
                        slot_of[lb.voxel([n[0] as usize, n[1] as usize, n[2] as usize]) as usize]
                    } else {
                        0
                    };
                }
            }
        });
        let v = Self::from_slots(d, slots, values);
        if labelled > 0 && v.counts[1..].iter().all(|&c| c == 0) {
            return Err(LabelError::NoOverlap { labelled });
        }
        Ok(v)
    }

    /// A label volume on a grid of `dims` from a function of the voxel (for derived and synthetic labels).
    pub fn from_fn(
        dims: [usize; 3],
        label: impl Fn([usize; 3]) -> u32 + Sync,
    ) -> Result<Self, LabelError> {
        let mut slots = alloc_slots(dims)?;
        let mut values = vec![0u32];
        // Values first (a pass over the grid), then slots.
        let mut seen = std::collections::BTreeSet::new();
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let v = label([x, y, z]);
                    if v != 0 && seen.insert(v) && seen.len() > MAX_LABELS {
                        return Err(LabelError::TooMany { found: seen.len() });
                    }
                }
            }
        }
        values.extend(seen);
        let plane = dims[0] * dims[1];
        slots.par_chunks_mut(plane).enumerate().for_each(|(z, sl)| {
            for (i, out) in sl.iter_mut().enumerate() {
                let v = label([i % dims[0], i / dims[0], z]);
                *out = values.binary_search(&v).map(|s| s as u8).unwrap_or(0);
            }
        });
        Ok(Self::from_slots(dims, slots, values))
    }

    fn from_slots(dims: [usize; 3], slots: Vec<u8>, values: Vec<u32>) -> Self {
        let counts = slots
            .par_chunks(1 << 20)
            .map(|c| {
                let mut n = vec![0u64; values.len()];
                for &s in c {
                    n[s as usize] += 1;
                }
                n
            })
            .reduce(
                || vec![0u64; values.len()],
                |mut a, b| {
                    a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                    a
                },
            );
        let bricks = brick_slots(dims, &slots);
        Self {
            dims,
            slots,
            values,
            counts,
            bricks,
        }
    }

    /// The grid, voxels (the scan's).
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The labels present on the scan's grid with their voxel counts, background (0) first.
    pub fn labels(&self) -> impl Iterator<Item = (u32, u64)> + '_ {
        self.values.iter().copied().zip(self.counts.iter().copied())
    }

    /// The label at voxel `p` of the scan's grid; `None` outside it.
    pub fn label_at(&self, p: [usize; 3]) -> Option<u32> {
        let d = self.dims;
        if (0..3).any(|i| p[i] >= d[i]) {
            return None;
        }
        Some(self.values[self.slots[(p[2] * d[1] + p[1]) * d[0] + p[0]] as usize])
    }

    /// Bytes of the placed labels: a byte per voxel of the scan, and 32 per brick for the labels each holds.
    pub fn bytes(&self) -> u64 {
        self.slots.len() as u64 + (self.values.len() * 12) as u64 + (self.bricks.len() * 32) as u64
    }

    /// The indicator volume of the labels `show` keeps: stored 1000 where the voxel's label shows, 0
    /// elsewhere, on `scan`'s geometry (what the `surfaces` display renders an isosurface of at 500).
    pub(crate) fn indicator(&self, scan: &Volume, show: &[bool]) -> Result<Volume, String> {
        let d = self.dims;
        let mut b = BrickedVolumeBuilder::new(d, u64::MAX).map_err(|e| e.to_string())?;
        b.fill_slices::<(), _>(|w| {
            let plane = d[0] * d[1];
            let sl = &self.slots[w.z * plane..(w.z + 1) * plane];
            for (o, &s) in w.values.iter_mut().zip(sl) {
                *o = if show[s as usize] { INDICATOR } else { 0 };
            }
            Ok(())
        })
        .map_err(|()| "cannot fill the indicator volume".to_string())?;
        Volume::new(
            b.finish(),
            scan.spacing(),
            *scan.world_from_voxel(),
            ValueEncoding::identity(),
        )
        .map_err(|e| e.to_string())
    }

    /// The per-slot look of a frame's labels.
    pub(crate) fn look(&self, style: &Labels) -> LabelLook<'_> {
        let mut factor = [0f32; 256];
        let mut color = [None; 256];
        for (s, &v) in self.values.iter().enumerate() {
            if s == 0 {
                // The background: as the transfer function has it when coloured, hidden otherwise.
                factor[0] = (style.display == LabelDisplay::Color) as u8 as f32;
                continue;
            }
            factor[s] = match style.entry(v) {
                Some(e) if e.visible => e.opacity,
                Some(_) => 0.0,
                None if style.hide_others => 0.0,
                None => 1.0,
            };
            if style.display != LabelDisplay::Mask {
                color[s] = Some(style.color(v));
            }
        }
        // A brick none of whose labels shows holds no visible sample: it is skipped like a transparent one.
        let hidden = self
            .bricks
            .iter()
            .map(|set| {
                !(0..self.values.len()).any(|s| set[s >> 6] >> (s & 63) & 1 == 1 && factor[s] > 0.0)
            })
            .collect();
        LabelLook {
            slots: &self.slots,
            dims: self.dims,
            factor,
            color,
            surfaces: style.display == LabelDisplay::Surfaces,
            hidden,
        }
    }

    /// Which slots show under `style` (the background never does in `surfaces`).
    pub(crate) fn shown(&self, style: &Labels) -> Vec<bool> {
        self.values
            .iter()
            .enumerate()
            .map(|(s, &v)| s > 0 && style.visible(v))
            .collect()
    }
}

/// Per brick of a volume of `dims`, the set of slots among its voxels and the next voxel on each high side.
fn brick_slots(dims: [usize; 3], slots: &[u8]) -> Vec<[u64; 4]> {
    use brickcast_volume::BRICK;
    let counts = dims.map(|d| d.div_ceil(BRICK));
    (0..counts[0] * counts[1] * counts[2])
        .into_par_iter()
        .map(|b| {
            let c = [
                b % counts[0],
                (b / counts[0]) % counts[1],
                b / (counts[0] * counts[1]),
            ];
            let lo = c.map(|c| c * BRICK);
            let hi: [usize; 3] = std::array::from_fn(|i| (lo[i] + BRICK + 1).min(dims[i]));
            let mut set = [0u64; 4];
            for z in lo[2]..hi[2] {
                for y in lo[1]..hi[1] {
                    let row = (z * dims[1] + y) * dims[0];
                    for &s in &slots[row + lo[0]..row + hi[0]] {
                        set[(s >> 6) as usize] |= 1 << (s & 63);
                    }
                }
            }
            set
        })
        .collect()
}

/// The indicator volume's value inside shown labels (stored units; its isosurface is at half of it).
pub(crate) const INDICATOR: u16 = 1000;

fn alloc_slots(d: [usize; 3]) -> Result<Vec<u8>, LabelError> {
    if d.contains(&0) {
        return Err(LabelError::Dims { labels: d, scan: d });
    }
    let voxels = d
        .iter()
        .try_fold(1u64, |a, &n| a.checked_mul(n as u64))
        .filter(|&v| usize::try_from(v).is_ok())
        .ok_or(LabelError::OutOfMemory {
            bytes: u64::MAX,
            voxels: u64::MAX,
        })?;
    let mut slots = Vec::new();
    slots
        .try_reserve_exact(voxels as usize)
        .map_err(|_| LabelError::OutOfMemory {
            bytes: voxels,
            voxels,
        })?;
    slots.resize(voxels as usize, 0);
    Ok(slots)
}

/// The label of stored value `s`: its data value, which must be a whole number ≥ 0. A float label file is
/// stored in 16 bits over its range (the readers' quantization, steps of `slope` < 1): its whole numbers
/// come back within half a step of themselves, and distinct ones stay distinct.
fn label_value(enc: ValueEncoding, s: u16) -> Result<u32, LabelError> {
    let v = enc.to_value(s as f64);
    let r = v.round();
    let tolerance = if enc.slope.abs() < 1.0 {
        enc.slope.abs() * 0.5 + 1e-9
    } else {
        1e-6
    };
    if (v - r).abs() > tolerance || r < 0.0 || r > u32::MAX as f64 {
        return Err(LabelError::NotALabel { value: v });
    }
    Ok(r as u32)
}

fn mat4_mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut m = [[0.0; 4]; 4];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a.m[i][k] * b.m[k][j]).sum();
        }
    }
    Mat4 { m }
}

/// A frame's label lookup: the placed slots and each slot's opacity factor and colour.
pub(crate) struct LabelLook<'a> {
    slots: &'a [u8],
    dims: [usize; 3],
    /// Opacity factor per slot (0: hidden).
    factor: [f32; 256],
    /// Colour per slot (`None`: the transfer function's).
    color: [Option<[f32; 3]>; 256],
    /// Surfaces: the colour of a hit is the heaviest shown corner's.
    surfaces: bool,
    /// Per brick: no label of it shows (every sample's opacity factor is 0).
    hidden: Vec<bool>,
}

impl LabelLook<'_> {
    /// True when no sample of brick `b` shows under the labels.
    #[inline(always)]
    pub fn brick_hidden(&self, b: usize) -> bool {
        self.hidden[b]
    }

    #[inline(always)]
    fn slot(&self, c: [i32; 3], corner: usize) -> usize {
        debug_assert!(c.iter().all(|&v| v >= 0));
        // Corners past the last voxel (weight 0 there) read the last voxel, as the bricks' padding does.
        let p: [usize; 3] =
            std::array::from_fn(|i| (c[i] as usize + ((corner >> i) & 1)).min(self.dims[i] - 1));
        let d = self.dims;
        self.slots[(p[2] * d[1] + p[1]) * d[0] + p[0]] as usize
    }

    /// A composited sample's colour and opacity under its label: the label of the cell corner nearest to
    /// the sample (weights `f` in cell `c`), whose opacity factor multiplies `a` and whose colour, if it has
    /// one, replaces `rgb`.
    #[inline(always)]
    pub fn sample(&self, c: [i32; 3], f: [f32; 3], rgb: [f32; 3], a: f32) -> ([f32; 3], f32) {
        let q =
            (f[0] >= 0.5) as usize | ((f[1] >= 0.5) as usize) << 1 | ((f[2] >= 0.5) as usize) << 2;
        let s = self.slot(c, q);
        (self.color[s].unwrap_or(rgb), a * self.factor[s])
    }

    /// The colour of an indicator surface's hit in cell `c` at weights `f`: that of the shown corner of
    /// largest trilinear weight (the first such corner on ties); `None` when no corner shows.
    pub fn surface_color(&self, c: [i32; 3], f: [f32; 3]) -> Option<[f32; 3]> {
        debug_assert!(self.surfaces);
        let mut best: Option<(f32, usize)> = None;
        for q in 0..8 {
            let s = self.slot(c, q);
            if self.factor[s] == 0.0 || s == 0 {
                continue;
            }
            let w: f32 = (0..3)
                .map(|i| if (q >> i) & 1 == 1 { f[i] } else { 1.0 - f[i] })
                .product();
            if best.is_none_or(|(bw, _)| w > bw) {
                best = Some((w, s));
            }
        }
        best.and_then(|(_, s)| self.color[s])
    }
}

/// Reads a label table: 3D Slicer's colour table text, or JSON (an object with `labels`, or the array).
pub fn read_table(path: &std::path::Path) -> Result<Vec<LabelEntry>, LabelError> {
    let name = path.display().to_string();
    let err = |reason: String| LabelError::Table {
        path: name.clone(),
        reason,
    };
    let meta = std::fs::metadata(path).map_err(|e| err(e.to_string()))?;
    // A colour table has a line per label; a few MB is generous.
    const MAX_TABLE_BYTES: u64 = 16 << 20;
    if meta.len() > MAX_TABLE_BYTES {
        return Err(err(format!(
            "{} bytes; a label table is at most {MAX_TABLE_BYTES}",
            meta.len()
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    parse_table(&text).map_err(err)
}

/// Parses a label table's text (see [`read_table`]).
pub fn parse_table(text: &str) -> Result<Vec<LabelEntry>, String> {
    let t = text.trim_start();
    let entries = if t.starts_with('{') || t.starts_with('[') {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct File {
            labels: Vec<LabelEntry>,
        }
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Either {
            File(File),
            List(Vec<LabelEntry>),
        }
        match serde_json::from_str::<Either>(t) {
            Ok(Either::File(f)) => f.labels,
            Ok(Either::List(l)) => l,
            Err(_) => {
                // Say what is wrong with the object form, the documented one.
                let e = serde_json::from_str::<File>(t)
                    .err()
                    .map(|e| e.to_string())
                    .unwrap_or_default();
                return Err(format!("not a label table in JSON: {e}"));
            }
        }
    } else {
        parse_slicer(text)?
    };
    let l = Labels {
        table: entries,
        ..Labels::default()
    };
    l.validate()?;
    Ok(l.table)
}

/// 3D Slicer's colour table text: `value name r g b a`, components 0–255.
fn parse_slicer(text: &str) -> Result<Vec<LabelEntry>, String> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let bad = |what: &str| format!("line {}: {what}: `{line}`", n + 1);
        if f.len() < 6 {
            return Err(bad("expected `value name r g b a`"));
        }
        let value: u32 = f[0].parse().map_err(|_| bad("the value is not a label"))?;
        let mut c = [0f32; 4];
        for (i, s) in f[f.len() - 4..].iter().enumerate() {
            let v: u16 = s
                .parse()
                .ok()
                .filter(|v| *v <= 255)
                .ok_or_else(|| bad("a colour component is not 0..=255"))?;
            c[i] = v as f32 / 255.0;
        }
        out.push(LabelEntry {
            value,
            name: Some(f[1..f.len() - 4].join(" ")),
            color: Some([c[0], c[1], c[2]]),
            opacity: c[3],
            visible: true,
        });
        if out.len() > MAX_TABLE {
            return Err(format!("more than {MAX_TABLE} labels"));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slicer_tables_parse_with_names_colours_and_opacity() {
        let t = parse_table(
            "# Color table file\n# 3 values\n0 Background 0 0 0 0\n1 spleen 157 108 162 255\n\n2 kidney right 185 102 83 128\n",
        )
        .unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(t[1].name.as_deref(), Some("spleen"));
        assert_eq!(t[2].name.as_deref(), Some("kidney right"));
        assert_eq!(
            t[1].color,
            Some([157.0 / 255.0, 108.0 / 255.0, 162.0 / 255.0])
        );
        assert!((t[2].opacity - 128.0 / 255.0).abs() < 1e-6);
        for bad in ["1 a 1 2 3", "x a 1 2 3 4", "1 a 1 2 300 4"] {
            let e = parse_table(bad).unwrap_err();
            assert!(e.contains("line 1"), "{e}");
        }
        assert!(parse_table("1 a 1 2 3 4\n1 b 1 2 3 4")
            .unwrap_err()
            .contains("two entries"));
    }

    #[test]
    fn json_tables_parse_and_refuse_bad_entries() {
        let t = parse_table(r#"{"labels": [{"value": 5, "color": [1, 0, 0], "visible": false}]}"#)
            .unwrap();
        assert_eq!(
            t,
            vec![LabelEntry {
                color: Some([1.0, 0.0, 0.0]),
                visible: false,
                ..LabelEntry::new(5)
            }]
        );
        assert_eq!(
            parse_table(r#"[{"value": 5}]"#).unwrap(),
            vec![LabelEntry::new(5)]
        );
        assert!(parse_table(r#"{"labels": [{"value": 5, "opacity": 2}]}"#)
            .unwrap_err()
            .contains("opacity"));
        assert!(
            parse_table(r#"{"labels": [{"value": 5, "colour": [1, 0, 0]}]}"#)
                .unwrap_err()
                .contains("colour")
        );
    }

    #[test]
    fn the_palette_gives_neighbouring_labels_distinct_colours() {
        for v in 0..300 {
            let (a, b) = (palette(v), palette(v + 1));
            assert!(a.iter().chain(&b).all(|c| (0.0..=1.0).contains(c)));
            let d: f32 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
            assert!(d > 0.15, "{v}: {a:?} vs {b:?}");
        }
    }

    #[test]
    fn the_nearest_corner_decides_a_sample_label() {
        let v = LabelVolume::from_fn([4, 4, 4], |p| (p[0] >= 2) as u32 * 7).unwrap();
        assert_eq!(v.labels().collect::<Vec<_>>(), vec![(0, 32), (7, 32)]);
        let style = Labels {
            display: LabelDisplay::Mask,
            ..Labels::default()
        };
        let look = v.look(&style);
        // Cell x = 1: corners at x = 1 (background, hidden in a mask) and x = 2 (label 7).
        let rgb = [0.1, 0.2, 0.3];
        assert_eq!(look.sample([1, 0, 0], [0.49, 0.9, 0.9], rgb, 0.5).1, 0.0);
        assert_eq!(
            look.sample([1, 0, 0], [0.5, 0.1, 0.1], rgb, 0.5),
            (rgb, 0.5)
        );
        // The last voxel's cell reads no further than the grid.
        assert_eq!(look.sample([3, 3, 3], [0.0, 0.0, 0.0], rgb, 0.5).1, 0.5);
    }
}
