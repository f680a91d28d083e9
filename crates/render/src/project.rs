//! The intensity projections (maximum, minimum, average): a ray's samples reduced to one value, and that
//! value made a pixel. Shared by the reference renderer and the ray caster, which call these functions on
//! the same samples in the same order, so their images are equal.
//!
//! Which samples count is the classification's business (a sample of zero opacity is skipped, by either
//! renderer and by every acceleration); [`projection_tf`] gives a window the opacity that makes that exact:
//! the samples it drops could not change the window's grey.

use crate::request::{BlendMode, Window};
use crate::tf::{self, TransferFunction, Units};
use brickcast_volume::Volume;

/// Per-frame constants of a projection.
#[derive(Clone, Debug)]
pub(crate) struct Projector {
    /// The reduction, in stored units: a data-unit maximum is a stored-unit minimum when the encoding's
    /// slope is negative.
    op: Op,
    /// Grey window, or the transfer function's colours.
    out: Output,
    /// The grey of a ray that counted no sample: white for a minimum (every sample was white), black
    /// otherwise — by the mode in data units, whatever `op` is in stored units.
    empty_grey: f32,
    /// Stored value → data value: `stored · slope + intercept`.
    slope: f64,
    intercept: f64,
    /// A running maximum at or above this (stored units) cannot change the pixel; a minimum at or below
    /// `stop_min`. The ray stops there (the projections' early ray termination).
    stop_max: f64,
    stop_min: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Op {
    Max,
    Min,
    Mean,
}

#[derive(Clone, Debug)]
enum Output {
    Grey(Window),
    Colour {
        tf: TransferFunction,
        /// The volume's data range, for transfer functions in units `fraction`.
        range: (f64, f64),
    },
}

/// The march's bound of a ray that has counted nothing, and the table entry that no bound lets pass: below
/// every value's entry (at least −65535), and equal to itself as a float (no entry is above it).
pub(crate) const NO_BOUND: i32 = i32::MIN;

/// A ray's running projection.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ProjState {
    /// Maximum, minimum or sum of the samples' values so far, stored units.
    pub v: f64,
    /// Samples counted.
    pub n: u32,
}

impl ProjState {
    /// Nothing counted yet.
    pub const EMPTY: ProjState = ProjState { v: 0.0, n: 0 };
}

/// The transfer function whose opacity decides which samples a projection counts: with a window, the
/// window's ramp (`maximum`: values above its lower end, where the grey is above black; `minimum`: below its
/// upper end; `average`: every value); without, `tf` itself.
pub(crate) fn projection_tf(
    mode: BlendMode,
    window: Option<Window>,
    tf: &TransferFunction,
) -> TransferFunction {
    let Some(w) = window else {
        return tf.clone();
    };
    let (lo, hi) = (w.low(), w.low() + w.width);
    let opacity = match mode {
        BlendMode::Maximum => vec![[lo, 0.0], [hi, 1.0]],
        BlendMode::Minimum => vec![[lo, 1.0], [hi, 0.0]],
        _ => vec![[lo, 1.0], [hi, 1.0]],
    };
    TransferFunction {
        name: format!("window {} / {}", w.level, w.width),
        units: Units::Data,
        opacity,
        color: vec![[lo, 1.0, 1.0, 1.0]],
        shading: Default::default(),
        gradient_opacity: Vec::new(),
    }
}

impl Projector {
    /// The projection `mode` (not `composite`) of `volume`, shown through `window` or `tf`.
    pub fn new(mode: BlendMode, window: Option<Window>, tf: &TransferFunction, v: &Volume) -> Self {
        debug_assert!(mode.is_projection());
        let enc = v.encoding();
        let (slope, intercept) = (enc.slope, enc.intercept);
        let op = match (mode, slope < 0.0) {
            (BlendMode::Average, _) => Op::Mean,
            (BlendMode::Maximum, false) | (BlendMode::Minimum, true) => Op::Max,
            _ => Op::Min,
        };
        let (lo, hi) = v.stored_range();
        let data = |s: f64| s * slope + intercept;
        // Without a window the pixel is the TF at the value: only the volume's extremes cannot be passed.
        let (mut stop_max, mut stop_min) = (hi as f64, lo as f64);
        if let Some(w) = window {
            // With one, any value whose grey is white (maximum) or black (minimum) ends the ray: search the
            // stored values for the first such (the grey is monotonic in the stored value).
            let white = |s: u16| w.grey(data(s as f64)) >= 1.0;
            let black = |s: u16| w.grey(data(s as f64)) <= 0.0;
            let (top, bottom): (&dyn Fn(u16) -> bool, &dyn Fn(u16) -> bool) = if slope < 0.0 {
                (&black, &white)
            } else {
                (&white, &black)
            };
            if let Some(s) = (lo..=hi).find(|&s| top(s)) {
                stop_max = s as f64;
            }
            if let Some(s) = (lo..=hi).rev().find(|&s| bottom(s)) {
                stop_min = s as f64;
            }
        }
        Self {
            op,
            out: match window {
                Some(w) => Output::Grey(w),
                None => Output::Colour {
                    tf: tf.clone(),
                    range: v.value_range(),
                },
            },
            empty_grey: if mode == BlendMode::Minimum { 1.0 } else { 0.0 },
            slope,
            intercept,
            stop_max,
            stop_min,
        }
    }

    /// Adds a sample of value `v` (stored units, interpolated) to the ray's projection; true when no later
    /// sample can change the pixel (the ray may stop).
    #[inline(always)]
    pub fn add(&self, st: &mut ProjState, v: f32) -> bool {
        let v = v as f64;
        match self.op {
            Op::Max => {
                if st.n == 0 || v > st.v {
                    st.v = v;
                }
                st.n += 1;
                st.v >= self.stop_max
            }
            Op::Min => {
                if st.n == 0 || v < st.v {
                    st.v = v;
                }
                st.n += 1;
                st.v <= self.stop_min
            }
            Op::Mean => {
                st.v += v;
                st.n += 1;
                false
            }
        }
    }

    /// True when no sample with a value in `range` (stored units, inclusive) can change `st`: the maximum is
    /// at least the range's top, or the minimum at most its bottom. Never for the average, whose every
    /// sample counts.
    #[inline(always)]
    pub fn settled(&self, st: &ProjState, range: [u16; 2]) -> bool {
        st.n > 0
            && match self.op {
                Op::Max => range[1] as f64 <= st.v,
                Op::Min => range[0] as f64 >= st.v,
                Op::Mean => false,
            }
    }

    /// True when the march may skip samples by octree node values (the maximum and minimum; the average
    /// counts every sample).
    pub fn skips_nodes(&self) -> bool {
        self.op != Op::Mean
    }

    /// A node's entry in the march's table for a node of value range `range`: its maximum for a maximum,
    /// its minimum negated for a minimum, so that a sample may change the ray only where
    /// `entry > lane_bound` (as floats); [`NO_BOUND`] for a node with no visible value, which no sample
    /// passes.
    #[inline(always)]
    pub fn node_entry(&self, range: [u16; 2], visible: bool) -> u32 {
        if !visible {
            return NO_BOUND as u32;
        }
        match self.op {
            Op::Min => (-(range[0] as i32)) as u32,
            _ => range[1] as u32,
        }
    }

    /// The march's lane bound of a ray whose projection is `st` (see [`Projector::node_entry`]).
    #[inline(always)]
    pub fn lane_bound(&self, st: &ProjState) -> f32 {
        match (st.n, self.op) {
            (0, _) => NO_BOUND as f32,
            (_, Op::Min) => -(st.v as f32),
            _ => st.v as f32,
        }
    }

    /// The pixel of a ray that entered the volume with projection `st` (premultiplied RGBA).
    pub fn pixel(&self, st: &ProjState) -> [f32; 4] {
        let value = if st.n == 0 {
            None
        } else {
            let s = match self.op {
                Op::Mean => st.v / st.n as f64,
                _ => st.v,
            };
            Some(s * self.slope + self.intercept)
        };
        match &self.out {
            Output::Grey(w) => {
                // No sample counted: every sample was black (maximum, average of nothing) or white (minimum).
                let g = match value {
                    Some(v) => w.grey(v) as f32,
                    None => self.empty_grey,
                };
                [g, g, g, 1.0]
            }
            Output::Colour { tf, range } => {
                let Some(v) = value else {
                    return [0.0; 4];
                };
                let x = tf::x_of_value(tf.units, *range, v);
                let a = tf.alpha(x).clamp(0.0, 1.0);
                let c = tf.rgb(x);
                [
                    (c[0] * a) as f32,
                    (c[1] * a) as f32,
                    (c[2] * a) as f32,
                    a as f32,
                ]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_grey_and_the_opacity_that_decides_what_counts() {
        let w = Window {
            level: 40.0,
            width: 400.0,
        };
        assert_eq!(w.grey(-160.0), 0.0);
        assert_eq!(w.grey(240.0), 1.0);
        assert!((w.grey(40.0) - 0.5).abs() < 1e-12);
        let tf = TransferFunction::preset("ct-bone").unwrap();
        let max = projection_tf(BlendMode::Maximum, Some(w), &tf);
        // A value counts for the maximum exactly where its grey is above black.
        for v in [-1000.0, -160.0, -159.9, 0.0, 240.0, 3000.0] {
            assert_eq!(max.alpha(v) > 0.0, w.grey(v) > 0.0, "{v}");
        }
        let min = projection_tf(BlendMode::Minimum, Some(w), &tf);
        for v in [-1000.0, -160.0, 239.9, 240.0, 3000.0] {
            assert_eq!(min.alpha(v) > 0.0, w.grey(v) < 1.0, "{v}");
        }
        let avg = projection_tf(BlendMode::Average, Some(w), &tf);
        assert!([-5000.0, 0.0, 5000.0].iter().all(|&v| avg.alpha(v) > 0.0));
        assert_eq!(projection_tf(BlendMode::Maximum, None, &tf), tf);
        for t in [max, min, avg] {
            t.validate().unwrap();
        }
    }

    #[test]
    fn reductions_and_their_stops() {
        let vol = brickcast_testing::volume_from_fn([8, 8, 8], |x, _, _| x * 100.0);
        let enc = vol.encoding();
        let stored = |d: f64| ((d - enc.intercept) / enc.slope) as f32;
        let w = Some(Window {
            level: 350.0,
            width: 500.0,
        });
        let tf = TransferFunction::preset("ct-bone").unwrap();
        let p = Projector::new(BlendMode::Maximum, w, &tf, &vol);
        let mut st = ProjState::EMPTY;
        assert!(!p.add(&mut st, stored(200.0)));
        assert!(!p.add(&mut st, stored(100.0)));
        assert!((p.pixel(&st)[0] - 0.2).abs() < 1e-3);
        // At 600 (the window's top) the grey is white: nothing later can change it.
        assert!(p.add(&mut st, stored(600.0)));
        assert_eq!(p.pixel(&st), [1.0; 4]);
        let p = Projector::new(BlendMode::Minimum, w, &tf, &vol);
        assert_eq!(p.pixel(&ProjState::EMPTY), [1.0; 4], "no sample: all white");
        let mut st = ProjState::EMPTY;
        assert!(!p.add(&mut st, stored(300.0)));
        assert!(p.add(&mut st, stored(50.0)));
        assert_eq!(p.pixel(&st), [0.0, 0.0, 0.0, 1.0]);
        let p = Projector::new(BlendMode::Average, w, &tf, &vol);
        let mut st = ProjState::EMPTY;
        for d in [200.0, 400.0, 300.0] {
            assert!(!p.add(&mut st, stored(d)));
        }
        // The mean, 300, is 200 above the window's bottom (100): 0.4 of its width.
        assert!((p.pixel(&st)[0] - 0.4).abs() < 1e-3);
        // Through the TF: its colour and opacity at the value, premultiplied.
        let p = Projector::new(BlendMode::Maximum, None, &tf, &vol);
        let mut st = ProjState::EMPTY;
        p.add(&mut st, stored(700.0));
        let px = p.pixel(&st);
        let a = tf.alpha(700.0) as f32;
        assert!((px[3] - a).abs() < 1e-3 && px[3] > 0.0, "{px:?}");
        assert_eq!(p.pixel(&ProjState::EMPTY), [0.0; 4]);
    }

    /// Review of issue #14's change: with a negative rescale slope the stored-unit reduction is swapped, the
    /// data-unit meaning is not (an empty maximum is black, an empty minimum white, the maximum the largest
    /// data value).
    #[test]
    fn issue14_negative_slopes_keep_the_data_meaning() {
        let flipped = brickcast_testing::volume_from_fn_encoded(
            [8, 8, 8],
            brickcast_volume::ValueEncoding {
                slope: -1.0,
                intercept: 1000.0,
            },
            |x, _, _| x * 100.0,
        );
        let w = Some(Window {
            level: 500.0,
            width: 1000.0,
        });
        let tf = TransferFunction::preset("ct-bone").unwrap();
        let max = Projector::new(BlendMode::Maximum, w, &tf, &flipped);
        let min = Projector::new(BlendMode::Minimum, w, &tf, &flipped);
        assert_eq!(max.pixel(&ProjState::EMPTY), [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(min.pixel(&ProjState::EMPTY), [1.0; 4]);
        // Stored 100 and 700 are data 900 and 300: the maximum is 900 (grey 0.9), the minimum 300 (0.3).
        for (p, want) in [(&max, 0.9f32), (&min, 0.3)] {
            let mut st = ProjState::EMPTY;
            p.add(&mut st, 100.0);
            p.add(&mut st, 700.0);
            assert!((p.pixel(&st)[0] - want).abs() < 1e-6, "{:?}", p.pixel(&st));
        }
    }
}
