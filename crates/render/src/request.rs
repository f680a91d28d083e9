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
//!  "mode": "composite", "window": null, "iso": null, "crop": null, "clip": [], "skip": "all", "gradient_cache": "brick", "isa": "auto", "threads": null,
//!  "ert": 0.99, "jitter": 0, "reference": false, "tile": 64}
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
/// Narrowest field of view of the perspective camera, degrees.
pub const MIN_FOV: f64 = 1.0;
/// Widest field of view of the perspective camera, degrees (an endoscope's is about 120°).
pub const MAX_FOV: f64 = 160.0;
/// Largest eye coordinate, mm (ten metres: beyond any scanner's field).
pub const MAX_EYE: f64 = 1e4;
/// Largest thread count.
pub const MAX_THREADS: usize = 1024;
/// Tile edges accepted, pixels (a tile's rays are numbered in 14 bits of the render core's sample keys).
pub const TILE_RANGE: std::ops::RangeInclusive<u32> = 4..=128;

/// The jitter seed of a default request (any seed removes the rings; this one is what frames use unless told).
pub const DEFAULT_JITTER_SEED: u64 = 0;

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

/// How samples along a ray make a pixel (PyVista's and VTK's names).
///
/// The three projections reduce the interpolated data values of a ray's samples to one value, shown through
/// the request's [`Window`] as grey, or without a window through the transfer function's colour and opacity
/// at that value. Which samples count is decided as for compositing, by the transfer function's opacity: a
/// sample of zero opacity is skipped (so the paper's skipping applies unchanged). With a window, the opacity
/// is the window's own ramp (`maximum`: values above its lower end count; `minimum`: values below its upper
/// end; `average`: every sample), so that the skipped samples never change the grey.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BlendMode {
    /// Front-to-back compositing of classified, shaded samples.
    #[default]
    Composite,
    /// Maximum intensity projection (MIP): the largest value along the ray.
    Maximum,
    /// Minimum intensity projection (MinIP): the smallest value along the ray.
    Minimum,
    /// Average intensity projection: the mean of the values along the ray.
    Average,
    /// The shaded surface where the data value first reaches [`RenderRequest::iso`] along the ray,
    /// coloured by the transfer function at that value.
    Isosurface,
}

impl BlendMode {
    /// True for the intensity projections (a value per ray, no compositing, no shading).
    pub fn is_projection(self) -> bool {
        matches!(
            self,
            BlendMode::Maximum | BlendMode::Minimum | BlendMode::Average
        )
    }
}

/// A grey-level window in data units (Hounsfield units for CT): values at `level − width/2` and below are
/// black, at `level + width/2` and above white, linear in between.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    /// Centre, data units.
    pub level: f64,
    /// Width, data units (positive).
    pub width: f64,
}

impl Window {
    /// Lowest value shown above black, data units.
    pub fn low(&self) -> f64 {
        self.level - 0.5 * self.width
    }
    /// Grey of data value `v`, in `[0, 1]`.
    pub fn grey(&self, v: f64) -> f64 {
        ((v - self.low()) / self.width).clamp(0.0, 1.0)
    }
}

/// Largest magnitude of a window's level or width, data units.
pub const MAX_WINDOW: f64 = 1e12;

/// Clip planes a request may hold (a box's six faces, or six planes of any orientation).
pub const MAX_CLIP_PLANES: usize = 6;
/// Largest magnitude of a crop bound or clip plane offset, mm or voxels.
pub const MAX_CLIP_COORD: f64 = 1e9;

/// In which coordinates a crop box is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CropSpace {
    /// Patient coordinates (DICOM LPS), mm: a box aligned with the patient's axes.
    #[default]
    Patient,
    /// Voxel indices (`0 ..= n − 1` spans the volume on each axis): a box aligned with the voxel grid.
    Voxel,
}

/// A crop box: only what lies inside it (bounds included) is rendered; rays enter at its surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Crop {
    /// Coordinates of `min` and `max`.
    #[serde(default)]
    pub space: CropSpace,
    /// Lower corner (x, y, z), mm or voxels.
    pub min: [f64; 3],
    /// Upper corner (x, y, z), mm or voxels.
    pub max: [f64; 3],
}

/// A clip plane in patient coordinates (LPS, mm): it keeps the points `p` with `normal · p ≥ d` (the normal
/// points into the kept half) and removes the rest.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClipPlane {
    /// Direction into the kept half-space (any length but zero).
    pub normal: [f64; 3],
    /// Offset, mm (along the unit normal times the normal's length).
    pub d: f64,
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
    /// Grey-level window of the intensity projections (`None`: the transfer function's colours); composite
    /// frames ignore it.
    pub window: Option<Window>,
    /// The iso value of `isosurface` frames, data units (HU for CT).
    pub iso: Option<f64>,
    /// Crop box (`None`: the whole volume).
    pub crop: Option<Crop>,
    /// Clip planes (at most [`MAX_CLIP_PLANES`]); everything on their far side is removed.
    pub clip: Vec<ClipPlane>,
    /// How the renderer's label volume shows (`None`: not at all); composite frames only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub labels: Option<crate::labels::Labels>,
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
    /// Seed of a per-pixel jitter of the first sample along each ray, a fraction of a step that depends on
    /// the pixel and the seed alone (so a frame is reproducible, and the reference applies the same offsets):
    /// it turns the wood-grain rings of a fixed sampling lattice into fine noise. `None`: no jitter, every
    /// ray's first sample at its entry into the volume. On ([`DEFAULT_JITTER_SEED`]) by default.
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
            window: None,
            iso: None,
            crop: None,
            clip: Vec::new(),
            labels: None,
            skip: Skip::All,
            gradient_cache: GradientCache::Brick,
            isa: Isa::Auto,
            threads: None,
            ert: 0.99,
            jitter: Some(DEFAULT_JITTER_SEED),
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
    /// The labels part is unusable.
    #[error("`labels`: {0}")]
    Labels(String),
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
        if let Some(w) = self.window {
            if !(w.level.is_finite() && w.level.abs() <= MAX_WINDOW) {
                return Err(out_of_range(
                    "window.level",
                    w.level,
                    format!("finite, at most {MAX_WINDOW:e} in magnitude (data units)"),
                ));
            }
            if !(w.width > 0.0 && w.width <= MAX_WINDOW) {
                return Err(out_of_range(
                    "window.width",
                    w.width,
                    format!("> 0 and at most {MAX_WINDOW:e} (data units)"),
                ));
            }
        }
        match (self.mode, self.iso) {
            (BlendMode::Isosurface, None) => {
                return Err(out_of_range(
                    "iso",
                    "none",
                    "an iso value (data units) for mode isosurface",
                ))
            }
            (_, Some(v)) if !(v.is_finite() && v.abs() <= MAX_WINDOW) => {
                return Err(out_of_range(
                    "iso",
                    v,
                    format!("finite, at most {MAX_WINDOW:e} in magnitude (data units)"),
                ))
            }
            _ => {}
        }
        if let Some(c) = self.crop {
            for i in 0..3 {
                let ok = |v: f64| v.is_finite() && v.abs() <= MAX_CLIP_COORD;
                if !(ok(c.min[i]) && ok(c.max[i]) && c.min[i] < c.max[i]) {
                    return Err(out_of_range(
                        "crop",
                        format!("{:?}..{:?}", c.min, c.max),
                        format!(
                            "finite bounds of at most {MAX_CLIP_COORD:e}, min < max on every axis"
                        ),
                    ));
                }
            }
        }
        if self.clip.len() > MAX_CLIP_PLANES {
            return Err(out_of_range(
                "clip",
                format!("{} planes", self.clip.len()),
                format!("at most {MAX_CLIP_PLANES} planes"),
            ));
        }
        for p in &self.clip {
            let n2: f64 = p.normal.iter().map(|v| v * v).sum();
            if !(p.normal.iter().all(|v| v.is_finite()) && n2 > 0.0 && n2.is_finite()) {
                return Err(out_of_range(
                    "clip.normal",
                    format!("{:?}", p.normal),
                    "a finite vector other than zero",
                ));
            }
            if !(p.d.is_finite() && p.d.abs() <= MAX_CLIP_COORD) {
                return Err(out_of_range(
                    "clip.d",
                    p.d,
                    format!("finite, at most {MAX_CLIP_COORD:e} mm"),
                ));
            }
        }
        if let Some(l) = &self.labels {
            if self.mode != BlendMode::Composite {
                return Err(RequestError::Labels(format!(
                    "labels show in mode composite only, not {}",
                    format!("{:?}", self.mode).to_lowercase()
                )));
            }
            l.validate().map_err(RequestError::Labels)?;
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

    /// The transfer function and classification order that frames of this request classify with (what
    /// [`crate::Renderer::prepare`] should be given to warm their caches): the request's own; for an
    /// intensity projection post-classification, and with a window the window's ramp as the opacity; for an
    /// isosurface post-classification and a step at the iso value.
    pub fn classification_tf(&self) -> Result<(TransferFunction, ClassifyMode), TfError> {
        let tf = self.tf.resolve()?;
        Ok(match (self.mode, self.iso) {
            (m, _) if m.is_projection() => (
                crate::project::projection_tf(self.mode, self.window, &tf),
                ClassifyMode::Post,
            ),
            (BlendMode::Isosurface, Some(iso)) => {
                (crate::iso::iso_tf(iso, &tf), ClassifyMode::Post)
            }
            _ => (tf, self.classification),
        })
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
impl Variants for crate::labels::LabelDisplay {
    const VARIANTS: &'static [Self] = &[Self::Color, Self::Mask, Self::Surfaces];
    const NAMES: &'static [&'static str] = &["color", "mask", "surfaces"];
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
    const VARIANTS: &'static [Self] = &[
        BlendMode::Composite,
        BlendMode::Maximum,
        BlendMode::Minimum,
        BlendMode::Average,
        BlendMode::Isosurface,
    ];
    const NAMES: &'static [&'static str] =
        &["composite", "maximum", "minimum", "average", "isosurface"];
}
impl Variants for CropSpace {
    const VARIANTS: &'static [Self] = &[CropSpace::Patient, CropSpace::Voxel];
    const NAMES: &'static [&'static str] = &["patient", "voxel"];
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
    const VARIANTS: &'static [Self] = &[
        crate::camera::Projection::Orthographic,
        crate::camera::Projection::Perspective,
    ];
    const NAMES: &'static [&'static str] = &["orthographic", "perspective"];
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
            (
                "crop",
                RenderRequest {
                    crop: Some(Crop {
                        space: CropSpace::Voxel,
                        min: [0.0, 10.0, 0.0],
                        max: [5.0, 10.0, 5.0],
                    }),
                    ..ok.clone()
                },
            ),
            (
                "clip",
                RenderRequest {
                    clip: vec![
                        ClipPlane {
                            normal: [1.0, 0.0, 0.0],
                            d: 0.0
                        };
                        7
                    ],
                    ..ok.clone()
                },
            ),
            (
                "clip.normal",
                RenderRequest {
                    clip: vec![ClipPlane {
                        normal: [0.0; 3],
                        d: 0.0,
                    }],
                    ..ok.clone()
                },
            ),
            (
                "clip.d",
                RenderRequest {
                    clip: vec![ClipPlane {
                        normal: [0.0, 1.0, 0.0],
                        d: f64::INFINITY,
                    }],
                    ..ok.clone()
                },
            ),
            (
                "iso",
                RenderRequest {
                    mode: BlendMode::Isosurface,
                    ..ok.clone()
                },
            ),
            (
                "iso",
                RenderRequest {
                    mode: BlendMode::Isosurface,
                    iso: Some(f64::NAN),
                    ..ok.clone()
                },
            ),
            (
                "window.width",
                RenderRequest {
                    window: Some(Window {
                        level: 40.0,
                        width: 0.0,
                    }),
                    ..ok.clone()
                },
            ),
            (
                "window.level",
                RenderRequest {
                    window: Some(Window {
                        level: f64::NAN,
                        width: 400.0,
                    }),
                    ..ok.clone()
                },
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
        names_match_serde::<CropSpace>();
        names_match_serde::<Isa>();
        names_match_serde::<GradientFilter>();
        names_match_serde::<ClassifyMode>();
        names_match_serde::<crate::camera::Projection>();
        names_match_serde::<crate::labels::LabelDisplay>();
    }
}
