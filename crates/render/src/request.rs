//! [`RenderRequest`]: everything that determines a frame, in one serde type.
//!
//! The command line's flags, the viewer's protocol, `bench` and the Python package all build this type, and
//! [`RenderRequest::validate`] is the one place where every range and limit is checked. The renderer validates
//! every request it is given, so a request that got past no front end still cannot reach the ray loop with a
//! NaN angle or a zero step.
//!
//! # JSON
//! Every field has a default, so `{}` is the default frame (512 × 512, anterior view, `ct-bone`, step 0.5):
//! ```json
//! {"width": 800, "height": 600,
//!  "camera": {"projection": "orthographic", "azimuth": 30, "elevation": 10, "roll": 0, "zoom": "fit",
//!             "pan": [0, 0]},
//!  "tf": "ct-soft-tissue", "step": 0.5, "gradient": "neumann", "shading": true, "classification": "post",
//!  "mode": "composite", "skip": "all", "gradient_cache": "brick", "isa": "auto", "threads": null,
//!  "ert": 0.99, "jitter": null, "reference": false, "tile": 64}
//! ```
//! `tf` is a preset name or a transfer function object in the format of [`crate::tf`]; `zoom` is `"fit"` or
//! pixels per voxel.

use crate::camera::Camera;
use crate::gradient::GradientFilter;
use crate::simd::Isa;
use crate::tf::{TfError, TransferFunction};
use brickcast_accel::ClassifyMode;
use serde::{Deserialize, Serialize};

/// Sample distances accepted, voxels.
pub const STEP_RANGE: std::ops::RangeInclusive<f32> = 0.01..=16.0;
/// Largest image edge, pixels.
pub const MAX_EDGE: u32 = 16384;
/// Largest image, pixels (a frame's floating-point image is 16 bytes per pixel: 1 GiB at this size).
pub const MAX_PIXELS: u64 = 8192 * 8192;
/// Largest zoom factor, pixels per voxel.
pub const MAX_ZOOM: f64 = 1000.0;
/// Largest magnitude of an angle, degrees (any finite angle would do; this keeps them meaningful).
pub const MAX_ANGLE: f64 = 1e6;
/// Largest magnitude of a pan, pixels.
pub const MAX_PAN: f64 = 1e7;
/// Largest thread count.
pub const MAX_THREADS: usize = 1024;
/// Tile edges accepted, pixels (a tile's rays are numbered in 14 bits of the render core's sample keys).
pub const TILE_RANGE: std::ops::RangeInclusive<u32> = 4..=128;

/// Which transparent regions are skipped (the paper's Figure 10 columns).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Skip {
    /// Nothing skipped (all bricks processed).
    None,
    /// Transparent bricks removed (TBR).
    Bricks,
    /// TBR plus octree projection and transparent octree nodes (OPR).
    Octree,
    /// TBR + OPR + cell invisibility cache (CIC).
    #[default]
    All,
}

/// Gradient caching scheme (the paper's Figure 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GradientCache {
    /// Every sample computes its eight corner gradients.
    None,
    /// Gradients kept while a ray stays in one cell.
    Cell,
    /// Gradients kept for the brick being processed (33³ per thread).
    #[default]
    Brick,
}

/// How samples along a ray make a pixel. Compositing is the paper's (and the only one today); maximum,
/// minimum and average intensity projection and isosurfaces are to join it here.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BlendMode {
    /// Front-to-back compositing of classified, shaded samples.
    #[default]
    Composite,
}

/// A transfer function: a preset's name, or the function itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TfSpec {
    /// A built-in preset ([`crate::tf::PRESETS`]).
    Preset(String),
    /// A transfer function in the JSON format of [`crate::tf`].
    Custom(TransferFunction),
}

impl Default for TfSpec {
    fn default() -> Self {
        TfSpec::Preset("ct-bone".into())
    }
}

impl TfSpec {
    /// The transfer function (a preset looked up, a custom one validated).
    pub fn resolve(&self) -> Result<TransferFunction, TfError> {
        match self {
            TfSpec::Preset(name) => TransferFunction::preset(name),
            TfSpec::Custom(tf) => tf.validate().map(|()| tf.clone()),
        }
    }
}

impl From<TransferFunction> for TfSpec {
    fn from(tf: TransferFunction) -> Self {
        TfSpec::Custom(tf)
    }
}

/// Everything that determines a frame.
///
/// # Invariants
/// A request the renderer accepts passed [`RenderRequest::validate`]: every number finite and in range, the
/// transfer function valid, the instruction set available.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderRequest {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Where the viewer is and what it sees.
    pub camera: Camera,
    /// Transfer function.
    pub tf: TfSpec,
    /// Object sample distance, voxels.
    pub step: f32,
    /// Gradient filter.
    pub gradient: GradientFilter,
    /// Blinn–Phong shading with the transfer function's coefficients.
    pub shading: bool,
    /// Classification order.
    pub classification: ClassifyMode,
    /// How samples make a pixel.
    pub mode: BlendMode,
    /// Skipping of transparent regions.
    pub skip: Skip,
    /// Gradient caching.
    pub gradient_cache: GradientCache,
    /// Instruction set of the render core.
    pub isa: Isa,
    /// Worker threads (`None`: every core of the current thread pool).
    pub threads: Option<usize>,
    /// Early ray termination: a ray stops once its opacity reaches this.
    pub ert: f32,
    /// Seed of a per-pixel jitter of the first sample (`None`: no jitter).
    pub jitter: Option<u64>,
    /// Use the reference renderer (one thread, nothing skipped or cached): the image every acceleration must
    /// reproduce.
    pub reference: bool,
    /// Image tile edge, pixels (the unit of parallel work).
    pub tile: u32,
}

impl Default for RenderRequest {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            camera: Camera::default(),
            tf: TfSpec::default(),
            step: 0.5,
            gradient: GradientFilter::Neumann,
            shading: true,
            classification: ClassifyMode::Post,
            mode: BlendMode::Composite,
            skip: Skip::All,
            gradient_cache: GradientCache::Brick,
            isa: Isa::Auto,
            threads: None,
            ert: 0.99,
            jitter: None,
            reference: false,
            tile: 64,
        }
    }
}

/// Why a request is refused.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RequestError {
    /// A number outside its range.
    #[error("`{field}` = {value} is out of range: {expected}")]
    OutOfRange {
        /// The field, as in the JSON.
        field: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: String,
    },
    /// The transfer function is unusable.
    #[error("`tf`: {0}")]
    Tf(#[from] TfError),
    /// The instruction set asked for is not on this CPU.
    #[error("`isa` = {isa}: this CPU cannot run it (it needs {needs})")]
    IsaUnavailable {
        /// The instruction set asked for.
        isa: &'static str,
        /// What it needs.
        needs: &'static str,
    },
    /// Not JSON of this type.
    #[error("render request JSON: `{field}`: {source}")]
    Json {
        /// The field refused, as a path (`camera.azimuth`; `.` for the request itself).
        field: String,
        /// What serde said.
        source: serde_json::Error,
    },
}

fn out_of_range(
    field: &'static str,
    value: impl ToString,
    expected: impl ToString,
) -> RequestError {
    RequestError::OutOfRange {
        field,
        value: value.to_string(),
        expected: expected.to_string(),
    }
}

impl RenderRequest {
    /// Parses a request from JSON (unknown fields are errors) and validates it.
    pub fn from_json(text: &str) -> Result<Self, RequestError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let r: Self = serde_path_to_error::deserialize(de).map_err(|e| RequestError::Json {
            field: e.path().to_string(),
            source: e.into_inner(),
        })?;
        r.validate()?;
        Ok(r)
    }

    /// Checks every field; the one place where the ranges are.
    pub fn validate(&self) -> Result<(), RequestError> {
        for (field, v) in [("width", self.width), ("height", self.height)] {
            if !(1..=MAX_EDGE).contains(&v) {
                return Err(out_of_range(field, v, format!("1 ..= {MAX_EDGE} pixels")));
            }
        }
        let pixels = self.width as u64 * self.height as u64;
        if pixels > MAX_PIXELS {
            return Err(out_of_range(
                "width × height",
                pixels,
                format!("at most {MAX_PIXELS} pixels"),
            ));
        }
        self.camera.validate()?;
        self.tf.resolve()?;
        if !STEP_RANGE.contains(&self.step) {
            return Err(out_of_range(
                "step",
                self.step,
                format!("{} ..= {} voxels", STEP_RANGE.start(), STEP_RANGE.end()),
            ));
        }
        if !(self.ert > 0.0 && self.ert <= 1.0) {
            return Err(out_of_range("ert", self.ert, "(0, 1]"));
        }
        if let Some(t) = self.threads {
            if !(1..=MAX_THREADS).contains(&t) {
                return Err(out_of_range("threads", t, format!("1 ..= {MAX_THREADS}")));
            }
        }
        if !TILE_RANGE.contains(&self.tile) {
            return Err(out_of_range(
                "tile",
                self.tile,
                format!("{} ..= {} pixels", TILE_RANGE.start(), TILE_RANGE.end()),
            ));
        }
        if !self.isa.available() {
            return Err(RequestError::IsaUnavailable {
                isa: self.isa.name(),
                needs: self.isa.requirement(),
            });
        }
        Ok(())
    }

    /// The request with another camera.
    pub fn with_camera(mut self, camera: Camera) -> Self {
        self.camera = camera;
        self
    }

    /// The request with another image size.
    pub fn with_size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }
}

/// The variants of a request enum and their names in JSON and on the command line (the serde names; a test
/// checks they agree), for help texts and parsers.
pub trait Variants: Sized + Copy + Serialize + for<'de> Deserialize<'de> + 'static {
    /// Every variant, in the order help texts list them.
    const VARIANTS: &'static [Self];
    /// Their names, in the same order.
    const NAMES: &'static [&'static str];

    /// Parses one of [`Variants::NAMES`].
    fn parse_name(s: &str) -> Result<Self, String> {
        match Self::NAMES.iter().position(|n| *n == s) {
            Some(i) => Ok(Self::VARIANTS[i]),
            None => Err(format!("`{s}` is not one of {}", Self::NAMES.join(", "))),
        }
    }
}

impl Variants for Skip {
    const VARIANTS: &'static [Self] = &[Skip::None, Skip::Bricks, Skip::Octree, Skip::All];
    const NAMES: &'static [&'static str] = &["none", "bricks", "octree", "all"];
}
impl Variants for GradientCache {
    const VARIANTS: &'static [Self] = &[
        GradientCache::None,
        GradientCache::Cell,
        GradientCache::Brick,
    ];
    const NAMES: &'static [&'static str] = &["none", "cell", "brick"];
}
impl Variants for BlendMode {
    const VARIANTS: &'static [Self] = &[BlendMode::Composite];
    const NAMES: &'static [&'static str] = &["composite"];
}
impl Variants for Isa {
    const VARIANTS: &'static [Self] = &[Isa::Auto, Isa::Scalar, Isa::Avx2, Isa::Avx512];
    const NAMES: &'static [&'static str] = &["auto", "scalar", "avx2", "avx512"];
}
impl Variants for GradientFilter {
    const VARIANTS: &'static [Self] = &[
        GradientFilter::Central,
        GradientFilter::Sobel,
        GradientFilter::Neumann,
    ];
    const NAMES: &'static [&'static str] = &["central", "sobel", "neumann"];
}
impl Variants for ClassifyMode {
    const VARIANTS: &'static [Self] = &[ClassifyMode::Post, ClassifyMode::Pre];
    const NAMES: &'static [&'static str] = &["post", "pre"];
}
impl Variants for crate::camera::Projection {
    const VARIANTS: &'static [Self] = &[crate::camera::Projection::Orthographic];
    const NAMES: &'static [&'static str] = &["orthographic"];
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Zoom;

    #[test]
    fn defaults_validate_and_round_trip_through_json() {
        let r = RenderRequest::default();
        r.validate().unwrap();
        let text = serde_json::to_string(&r).unwrap();
        assert_eq!(RenderRequest::from_json(&text).unwrap(), r);
        assert_eq!(RenderRequest::from_json("{}").unwrap(), r);
        let custom = RenderRequest {
            tf: TransferFunction::preset("mr-default").unwrap().into(),
            camera: Camera {
                zoom: Zoom::Factor(2.5),
                azimuth: 30.0,
                ..Camera::default()
            },
            ..r
        };
        let text = serde_json::to_string(&custom).unwrap();
        assert_eq!(RenderRequest::from_json(&text).unwrap(), custom);
    }

    #[test]
    fn every_bad_field_is_a_typed_error_naming_it() {
        let ok = RenderRequest::default();
        let cases: Vec<(&str, RenderRequest)> = vec![
            (
                "width",
                RenderRequest {
                    width: 0,
                    ..ok.clone()
                },
            ),
            (
                "height",
                RenderRequest {
                    height: MAX_EDGE + 1,
                    ..ok.clone()
                },
            ),
            ("width × height", ok.clone().with_size(MAX_EDGE, MAX_EDGE)),
            (
                "step",
                RenderRequest {
                    step: 0.0,
                    ..ok.clone()
                },
            ),
            (
                "step",
                RenderRequest {
                    step: f32::NAN,
                    ..ok.clone()
                },
            ),
            (
                "step",
                RenderRequest {
                    step: -1.0,
                    ..ok.clone()
                },
            ),
            (
                "ert",
                RenderRequest {
                    ert: 0.0,
                    ..ok.clone()
                },
            ),
            (
                "threads",
                RenderRequest {
                    threads: Some(0),
                    ..ok.clone()
                },
            ),
            (
                "tile",
                RenderRequest {
                    tile: 0,
                    ..ok.clone()
                },
            ),
            (
                "azimuth",
                ok.clone().with_camera(Camera {
                    azimuth: f64::NAN,
                    ..Camera::default()
                }),
            ),
            (
                "elevation",
                ok.clone().with_camera(Camera {
                    elevation: f64::INFINITY,
                    ..Camera::default()
                }),
            ),
            (
                "roll",
                ok.clone().with_camera(Camera {
                    roll: -f64::INFINITY,
                    ..Camera::default()
                }),
            ),
            (
                "zoom",
                ok.clone().with_camera(Camera {
                    zoom: Zoom::Factor(0.0),
                    ..Camera::default()
                }),
            ),
            (
                "zoom",
                ok.clone().with_camera(Camera {
                    zoom: Zoom::Factor(f64::NAN),
                    ..Camera::default()
                }),
            ),
            (
                "pan",
                ok.clone().with_camera(Camera {
                    pan: [f64::NAN, 0.0],
                    ..Camera::default()
                }),
            ),
        ];
        for (field, r) in cases {
            match r.validate() {
                Err(RequestError::OutOfRange { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        let bad_tf = RenderRequest {
            tf: TfSpec::Preset("nope".into()),
            ..ok.clone()
        };
        assert!(matches!(bad_tf.validate(), Err(RequestError::Tf(_))));
        assert!(
            RenderRequest::from_json(r#"{"stepp": 1}"#).is_err(),
            "unknown fields are refused"
        );
        assert!(RenderRequest::from_json(r#"{"skip": "sometimes"}"#).is_err());
    }

    fn names_match_serde<T: Variants + PartialEq + std::fmt::Debug>() {
        assert_eq!(T::VARIANTS.len(), T::NAMES.len());
        for (v, n) in T::VARIANTS.iter().zip(T::NAMES) {
            assert_eq!(serde_json::to_value(v).unwrap(), serde_json::json!(n));
            assert_eq!(T::parse_name(n).unwrap(), *v);
        }
        assert!(T::parse_name("no-such-thing").is_err());
    }

    #[test]
    fn enum_names_are_the_serde_names() {
        names_match_serde::<Skip>();
        names_match_serde::<GradientCache>();
        names_match_serde::<BlendMode>();
        names_match_serde::<Isa>();
        names_match_serde::<GradientFilter>();
        names_match_serde::<ClassifyMode>();
        names_match_serde::<crate::camera::Projection>();
    }
}
