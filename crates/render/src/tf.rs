//! Transfer functions in data units, their JSON format, the built-in presets, and the lookup table over stored
//! values that the ray loop uses.
//!
//! # JSON format
//! ```json
//! {
//!   "name": "ct-bone",
//!   "units": "data",
//!   "opacity": [[112, 0.0], [3071, 1.0]],
//!   "color": [[112, 0.9, 0.82, 0.7], [3071, 1.0, 1.0, 1.0]],
//!   "shading": {"ambient": 0.15, "diffuse": 0.75, "specular": 0.3, "shininess": 24, "min_gradient": 0},
//!   "gradient_opacity": [[0, 0.0], [60, 1.0]]
//! }
//! ```
//! - `units`: `data` (the default: data units such as HU) or `fraction` (0 = the volume's minimum value,
//!   1 = its maximum; for MR, whose intensities have no fixed scale).
//! - `opacity`: piecewise-linear `[x, alpha]` points, x ascending, alpha in [0, 1] *per voxel of ray length*
//!   (the opacity unit distance is one voxel); the step correction `α' = 1 − (1 − α)^Δ` is applied for you.
//! - `color`: piecewise-linear `[x, r, g, b]` points, components in [0, 1]. Beyond the end points both
//!   functions hold their end values.
//! - `shading`: Blinn–Phong coefficients of the headlight (all optional). `min_gradient` (data units per mm,
//!   default 0): below this gradient magnitude the shading fades linearly to unshaded (the colour times
//!   `ambient + diffuse`, as if facing the light), so that noise in flat regions, whose gradients point
//!   anywhere, does not speckle; 0 leaves only samples without any gradient unshaded.
//! - `gradient_opacity` (optional; VTK's gradient opacity): piecewise-linear `[g, factor]` points, `g` the
//!   gradient magnitude in data units per mm (ascending, ≥ 0), `factor` in [0, 1] multiplying each sample's
//!   opacity (after the step correction), holding its end values beyond the end points. A ramp up from 0
//!   keeps the boundaries between tissues and makes their homogeneous insides transparent. It applies to
//!   compositing (`mode` `composite`), shaded or not.

use brickcast_accel::OpacityTable;
use brickcast_volume::Volume;
use serde::{Deserialize, Serialize};

/// Blinn–Phong coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Shading {
    /// Ambient weight.
    pub ambient: f32,
    /// Diffuse weight.
    pub diffuse: f32,
    /// Specular weight (white highlights).
    pub specular: f32,
    /// Specular exponent.
    pub shininess: f32,
    /// Gradient magnitude (data units per mm) below which shading fades to unshaded; 0: none (then left out
    /// of the JSON).
    #[serde(skip_serializing_if = "is_zero")]
    pub min_gradient: f32,
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

impl Default for Shading {
    fn default() -> Self {
        Self {
            ambient: 0.15,
            diffuse: 0.75,
            specular: 0.3,
            shininess: 24.0,
            min_gradient: 0.0,
        }
    }
}

/// Units of a transfer function's x axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    /// Data units (HU for CT).
    #[default]
    Data,
    /// Fraction of the volume's value range.
    Fraction,
}

/// A transfer function: piecewise-linear opacity and colour over data values, plus shading coefficients.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TransferFunction {
    /// Name shown to users.
    #[serde(default)]
    pub name: String,
    /// Units of the x values.
    #[serde(default)]
    pub units: Units,
    /// `[x, alpha]` points.
    pub opacity: Vec<[f64; 2]>,
    /// `[x, r, g, b]` points.
    pub color: Vec<[f64; 4]>,
    /// Shading coefficients.
    #[serde(default)]
    pub shading: Shading,
    /// `[gradient magnitude (data units per mm), opacity factor]` points; empty: no gradient opacity.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub gradient_opacity: Vec<[f64; 2]>,
}

/// Why a transfer function is rejected.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TfError {
    /// Not valid JSON for the format.
    #[error("transfer function JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// Structurally valid but unusable.
    #[error("transfer function `{name}`: {reason}")]
    Invalid {
        /// The TF's name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// No preset of that name.
    #[error("no transfer function preset `{0}` (presets: ct-bone, ct-soft-tissue, ct-vessels, mr-default)")]
    UnknownPreset(String),
}

/// Names of the built-in presets.
pub const PRESETS: [&str; 4] = ["ct-bone", "ct-soft-tissue", "ct-vessels", "mr-default"];

impl TransferFunction {
    /// A built-in preset by name.
    pub fn preset(name: &str) -> Result<Self, TfError> {
        let (units, opacity, color, shading): (Units, Vec<[f64; 2]>, Vec<[f64; 4]>, Shading) =
            match name {
                // The paper's Figure 8 ramp: opacity 0 up to stored 1136 (112 HU), linear to 1 at 4095 (3071 HU).
                "ct-bone" => (
                    Units::Data,
                    vec![[112.0, 0.0], [3071.0, 1.0]],
                    vec![
                        [112.0, 0.85, 0.72, 0.58],
                        [500.0, 0.96, 0.9, 0.8],
                        [3071.0, 1.0, 1.0, 1.0],
                    ],
                    Shading::default(),
                ),
                // Translucent skin and muscle, opaque bone.
                "ct-soft-tissue" => (
                    Units::Data,
                    vec![
                        [-600.0, 0.0],
                        [-400.0, 0.004],
                        [-100.0, 0.004],
                        [20.0, 0.012],
                        [80.0, 0.02],
                        [200.0, 0.02],
                        [400.0, 0.7],
                        [3071.0, 0.95],
                    ],
                    vec![
                        [-400.0, 0.9, 0.65, 0.5],
                        [20.0, 0.85, 0.45, 0.35],
                        [80.0, 0.75, 0.25, 0.2],
                        [250.0, 0.95, 0.88, 0.78],
                        [3071.0, 1.0, 1.0, 1.0],
                    ],
                    Shading {
                        ambient: 0.2,
                        diffuse: 0.7,
                        specular: 0.2,
                        shininess: 16.0,
                        ..Shading::default()
                    },
                ),
                // Contrast-filled vessels (~200–600 HU) in red, bone faint and white.
                "ct-vessels" => (
                    Units::Data,
                    vec![
                        [130.0, 0.0],
                        [220.0, 0.35],
                        [600.0, 0.8],
                        [900.0, 0.15],
                        [3071.0, 0.3],
                    ],
                    vec![
                        [130.0, 0.7, 0.1, 0.08],
                        [400.0, 0.95, 0.25, 0.15],
                        [800.0, 0.95, 0.85, 0.75],
                        [3071.0, 1.0, 1.0, 1.0],
                    ],
                    Shading {
                        ambient: 0.2,
                        diffuse: 0.7,
                        specular: 0.4,
                        shininess: 32.0,
                        ..Shading::default()
                    },
                ),
                // MR: intensities have no fixed scale, so the preset is in fractions of the value range.
                "mr-default" => (
                    Units::Fraction,
                    vec![[0.08, 0.0], [0.25, 0.02], [0.5, 0.15], [1.0, 0.6]],
                    vec![
                        [0.0, 0.55, 0.45, 0.4],
                        [0.4, 0.85, 0.75, 0.65],
                        [1.0, 1.0, 1.0, 0.95],
                    ],
                    Shading::default(),
                ),
                other => return Err(TfError::UnknownPreset(other.into())),
            };
        Ok(Self {
            name: name.into(),
            units,
            opacity,
            color,
            shading,
            gradient_opacity: Vec::new(),
        })
    }

    /// Parses the JSON format above and validates it.
    pub fn from_json(s: &str) -> Result<Self, TfError> {
        let tf: Self = serde_json::from_str(s)?;
        tf.validate()?;
        Ok(tf)
    }

    /// Serializes to the JSON format.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("TF serializes")
    }

    /// Checks points are finite, ascending and in range.
    pub fn validate(&self) -> Result<(), TfError> {
        let bad = |r: String| {
            Err(TfError::Invalid {
                name: self.name.clone(),
                reason: r,
            })
        };
        if self.opacity.is_empty() || self.color.is_empty() {
            return bad("needs at least one opacity and one colour point".into());
        }
        if self.opacity.len() > 4096 || self.color.len() > 4096 {
            return bad("more than 4096 points".into());
        }
        for w in self.opacity.windows(2) {
            if w[1][0] < w[0][0] {
                return bad(format!(
                    "opacity x values must ascend ({} after {})",
                    w[1][0], w[0][0]
                ));
            }
        }
        for w in self.color.windows(2) {
            if w[1][0] < w[0][0] {
                return bad(format!(
                    "colour x values must ascend ({} after {})",
                    w[1][0], w[0][0]
                ));
            }
        }
        if self
            .opacity
            .iter()
            .flatten()
            .chain(self.color.iter().flatten())
            .any(|v| !v.is_finite())
        {
            return bad("non-finite value".into());
        }
        if self.opacity.iter().any(|p| !(0.0..=1.0).contains(&p[1]))
            || self
                .color
                .iter()
                .any(|p| p[1..].iter().any(|c| !(0.0..=1.0).contains(c)))
        {
            return bad("opacity and colour components must lie in [0, 1]".into());
        }
        let s = self.shading;
        if [
            s.ambient,
            s.diffuse,
            s.specular,
            s.shininess,
            s.min_gradient,
        ]
        .iter()
        .any(|v| !v.is_finite() || *v < 0.0)
            || s.shininess > 1000.0
        {
            return bad("shading coefficients must be finite, ≥ 0 (shininess ≤ 1000)".into());
        }
        let g = &self.gradient_opacity;
        if g.len() > 4096 {
            return bad("more than 4096 gradient opacity points".into());
        }
        if g.iter().flatten().any(|v| !v.is_finite()) {
            return bad("non-finite gradient opacity value".into());
        }
        if g.iter().any(|p| p[0] < 0.0 || !(0.0..=1.0).contains(&p[1])) {
            return bad(
                "gradient opacity points need a magnitude ≥ 0 and a factor in [0, 1]".into(),
            );
        }
        if let Some(w) = g.windows(2).find(|w| w[1][0] < w[0][0]) {
            return bad(format!(
                "gradient opacity magnitudes must ascend ({} after {})",
                w[1][0], w[0][0]
            ));
        }
        Ok(())
    }

    fn eval<const N: usize>(points: &[[f64; N]], x: f64) -> [f64; N] {
        let first = points[0];
        let last = points[points.len() - 1];
        if x <= first[0] {
            return first;
        }
        if x >= last[0] {
            return last;
        }
        let i = points.partition_point(|p| p[0] <= x);
        let (a, b) = (points[i - 1], points[i]);
        let t = if b[0] > a[0] {
            (x - a[0]) / (b[0] - a[0])
        } else {
            1.0
        };
        let mut r = a;
        for k in 1..N {
            r[k] = a[k] + (b[k] - a[k]) * t;
        }
        r[0] = x;
        r
    }

    /// Opacity per voxel of ray length at data value `x`.
    pub fn alpha(&self, x: f64) -> f64 {
        Self::eval(&self.opacity, x)[1]
    }
    /// The gradient opacity factor at gradient magnitude `g` (data units per mm); 1 without one.
    pub fn gradient_factor(&self, g: f64) -> f64 {
        if self.gradient_opacity.is_empty() {
            1.0
        } else {
            Self::eval(&self.gradient_opacity, g)[1]
        }
    }
    /// Colour at data value `x`.
    pub fn rgb(&self, x: f64) -> [f64; 3] {
        let c = Self::eval(&self.color, x);
        [c[1], c[2], c[3]]
    }
}

/// How a transfer function's x axis maps stored values of `volume`: `x(stored)`.
fn x_of(tf: &TransferFunction, volume: &Volume) -> impl Fn(u16) -> f64 {
    let enc = volume.encoding();
    let range = volume.value_range();
    let units = tf.units;
    move |s: u16| x_of_value(units, range, enc.to_value(s as f64))
}

/// A transfer function's x for data value `v` of a volume whose data range is `(vmin, vmax)`.
pub(crate) fn x_of_value(units: Units, (vmin, vmax): (f64, f64), v: f64) -> f64 {
    match units {
        Units::Data => v,
        Units::Fraction => {
            if vmax > vmin {
                (v - vmin) / (vmax - vmin)
            } else {
                0.0
            }
        }
    }
}

/// Which stored values of `volume` the transfer function gives non-zero opacity: the table every
/// classification (bricks, octree nodes, CIC) tests against. It depends on the TF alone, not on the step:
/// a value is visible when its opacity is positive before the step correction (which keeps positive opacities
/// positive, or rounds the tiniest to zero: either way the table stays conservative).
pub fn visibility(
    tf: &TransferFunction,
    volume: &Volume,
    bin: impl Fn(u16) -> usize,
) -> OpacityTable {
    let (lo, hi) = volume.stored_range();
    let x = x_of(tf, volume);
    let vis: Vec<f32> = (lo..=hi)
        .map(|s| if tf.alpha(x(s)) > 0.0 { 1.0 } else { 0.0 })
        .collect();
    OpacityTable::new(lo, &vis, bin)
}

/// Below this fraction of a transfer function's highest opacity, the most opaque value of a volume is
/// reported as "nearly transparent" by [`transparency_warning`].
pub const FAINT_FRACTION: f64 = 0.1;

/// A warning when `tf` shows nothing or almost nothing of `volume`: zero opacity at every value (the image
/// is black), or at most [`FAINT_FRACTION`] of the TF's highest opacity (an 8-bit volume, 0..255, under a CT
/// preset in HU reaches 5% of `ct-bone`'s). `None` otherwise.
pub fn transparency_warning(tf: &TransferFunction, volume: &Volume) -> Option<String> {
    let (lo, hi) = volume.stored_range();
    let x = x_of(tf, volume);
    let most = (lo..=hi).map(|s| tf.alpha(x(s))).fold(0.0, f64::max);
    let peak = tf.opacity.iter().map(|p| p[1]).fold(0.0, f64::max);
    let (vmin, vmax) = volume.value_range();
    let hint = if tf.units == Units::Data {
        "; the CT presets expect Hounsfield units (a TF in units \"fraction\" follows any range)"
    } else {
        ""
    };
    if most <= 0.0 {
        Some(format!(
            "transfer function `{}` gives zero opacity over the volume's whole value range {vmin}..{vmax} \
             (data units): the image will be black{hint}",
            tf.name
        ))
    } else if most < FAINT_FRACTION * peak {
        Some(format!(
            "transfer function `{}` is nearly transparent over the volume's value range {vmin}..{vmax} \
             (data units): its opacity there reaches {:.1}% of its highest{hint}",
            tf.name,
            100.0 * most / peak
        ))
    } else {
        None
    }
}

/// Smallest opacity or colour kept in a [`Lut`]; smaller ones are zero. Below `f32::MIN_POSITIVE` they would be
/// denormal floats, which the CPU handles about a hundred times slower, and they cannot change an 8-bit image.
const LUT_FLOOR: f32 = f32::MIN_POSITIVE;

/// The transfer function sampled at every stored value of a volume, opacity corrected for the step: the
/// step-dependent table of the ray loop. Channels are separate arrays so that vector gathers read one each.
///
/// # Invariants
/// - Entry `i` is stored value `lo + i`; there are `hi − lo + 2` entries (the last repeats `hi`), so linear
///   interpolation at any value in `[lo, hi]` stays in the table.
/// - An entry's opacity is positive only if [`visibility`] marks its value visible.
/// - No entry is a denormal float.
#[derive(Clone, Debug)]
pub struct Lut {
    /// Lowest stored value.
    pub lo: u16,
    /// Opacity per entry, corrected for the step.
    pub alpha: Vec<f32>,
    /// Colour per entry, interleaved: red, green and blue of entry `i` at `3i`, `3i + 1`, `3i + 2` (an entry and
    /// the next are six consecutive floats, one load per lane), then two floats of padding.
    pub rgb: Vec<f32>,
    /// Sample distance the opacity is corrected for, in voxels.
    pub step: f32,
}

impl Lut {
    /// Samples `tf` over the volume's stored range for sample distance `step` (voxels, positive).
    pub fn new(tf: &TransferFunction, volume: &Volume, step: f32) -> Self {
        debug_assert!(step > 0.0 && step.is_finite(), "step must be positive");
        let (lo, hi) = volume.stored_range();
        let x_of = x_of(tf, volume);
        let n = (hi - lo) as usize + 1;
        let mut lut = Self {
            lo,
            alpha: Vec::with_capacity(n + 1),
            rgb: Vec::with_capacity(3 * (n + 1) + 2),
            step,
        };
        let floor = |v: f32| if v < LUT_FLOOR { 0.0 } else { v };
        for s in lo..=hi {
            let x = x_of(s);
            let a = tf.alpha(x).clamp(0.0, 1.0);
            // α' = 1 − (1 − α)^Δ, computed without cancellation so small opacities stay non-zero.
            let corrected = if a >= 1.0 {
                1.0
            } else {
                -((step as f64) * (-a).ln_1p()).exp_m1()
            };
            lut.alpha.push(floor(corrected as f32));
            let c = tf.rgb(x).map(|c| floor(c as f32));
            lut.rgb.extend_from_slice(&c);
        }
        // One entry more, a copy of the last (so that entry `i + 1` exists for every value), and the padding.
        lut.alpha.push(lut.alpha[n - 1]);
        let last = lut.rgb.len() - 3;
        lut.rgb.extend_from_within(last..);
        lut.rgb.extend_from_slice(&[0.0; 2]);
        lut
    }

    /// The colour of entry `i`.
    #[inline(always)]
    pub fn rgb(&self, i: usize) -> [f32; 3] {
        [self.rgb[3 * i], self.rgb[3 * i + 1], self.rgb[3 * i + 2]]
    }

    /// Bytes of the table.
    pub fn bytes(&self) -> u64 {
        ((self.alpha.len() + self.rgb.len()) * 4) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue12_a_tf_that_shows_nothing_is_reported() {
        let bone = TransferFunction::preset("ct-bone").unwrap();
        let ramp = |top: f64| {
            brickcast_testing::volume_from_fn([16, 16, 16], move |x, _, _| x / 15.0 * top)
        };
        // Values 0..100 lie below the bone ramp's start (112): black.
        let w = transparency_warning(&bone, &ramp(100.0)).expect("a warning");
        assert!(w.contains("zero opacity") && w.contains("0..100"), "{w}");
        // 8-bit data under a HU preset: 4.8% of the ramp's opacity at most.
        let w = transparency_warning(&bone, &ramp(255.0)).expect("a warning");
        assert!(
            w.contains("nearly transparent") && w.contains("4.8%"),
            "{w}"
        );
        // Values in HU up to 3000: shown.
        assert_eq!(transparency_warning(&bone, &ramp(3000.0)), None);
    }

    #[test]
    fn presets_validate_and_round_trip() {
        for p in PRESETS {
            let tf = TransferFunction::preset(p).unwrap();
            tf.validate().unwrap();
            assert_eq!(TransferFunction::from_json(&tf.to_json()).unwrap(), tf);
        }
        assert!(TransferFunction::preset("nope").is_err());
    }

    #[test]
    fn bone_ramp_is_the_papers() {
        let tf = TransferFunction::preset("ct-bone").unwrap();
        assert_eq!(tf.alpha(112.0), 0.0);
        assert_eq!(tf.alpha(-1000.0), 0.0);
        assert!((tf.alpha(3071.0) - 1.0).abs() < 1e-12);
        assert!((tf.alpha(1591.5) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn bad_json_is_an_error() {
        assert!(TransferFunction::from_json("{").is_err());
        assert!(TransferFunction::from_json(
            r#"{"opacity": [[1, 0.5], [0, 0.2]], "color": [[0, 1, 1, 1]]}"#
        )
        .is_err());
        assert!(
            TransferFunction::from_json(r#"{"opacity": [[0, 2.0]], "color": [[0, 1, 1, 1]]}"#)
                .is_err()
        );
        assert!(
            TransferFunction::from_json(r#"{"opacity": [], "color": [[0, 1, 1, 1]]}"#).is_err()
        );
    }
}
