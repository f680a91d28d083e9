//! The fuzz targets: each reader of untrusted input, called as the command line and the viewer call it.

use crate::seeds::Seed;
use crate::{Outcome, LIMIT_BYTES};
use brickcast_formats::{RawSpec, ReadOptions, SampleType};
use brickcast_render::{Camera, RenderRequest, Renderer, TransferFunction, Zoom};
use brickcast_viewer::protocol::ClientMsg;
use brickcast_volume::Volume;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A reader of untrusted input.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Target {
    /// DICOM files (the pre-scan, dicom-rs's parser, the slice reader).
    Dicom,
    /// NIfTI-1/2, plain and gzip.
    Nifti,
    /// NRRD: attached raw and gzip data, detached headers with file lists.
    Nrrd,
    /// MetaImage: .mha (plain and zlib) and .mhd with a detached file.
    MetaImage,
    /// Raw files with the command line's layout flags (`--raw-dims`, `--raw-type`, `--raw-endian`,
    /// `--spacing`), which are mutated with the data.
    Raw,
    /// Transfer-function JSON (`--tf FILE`, the viewer's `tf`), classified and rendered when accepted.
    Tf,
    /// The viewer's WebSocket messages, rendered on a small volume when they are views.
    Protocol,
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 7] = [
        Target::Dicom,
        Target::Nifti,
        Target::Nrrd,
        Target::MetaImage,
        Target::Raw,
        Target::Tf,
        Target::Protocol,
    ];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Target::Dicom => "dicom",
            Target::Nifti => "nifti",
            Target::Nrrd => "nrrd",
            Target::MetaImage => "metaimage",
            Target::Raw => "raw",
            Target::Tf => "tf",
            Target::Protocol => "protocol",
        }
    }

    /// The extension saved inputs get.
    pub fn extension(self) -> &'static str {
        match self {
            Target::Dicom => "dcm",
            Target::Nifti => "nii",
            Target::Nrrd => "nrrd",
            Target::MetaImage => "mha",
            Target::Raw => "rawspec",
            Target::Tf | Target::Protocol => "json",
        }
    }
}

/// A worker's state: its folder, and for the JSON targets a renderer over a small volume.
pub(crate) struct Context {
    dir: PathBuf,
    renderer: Option<Renderer<Arc<Volume>>>,
}

/// Largest image edge rendered for an accepted view (the request's own limits are validated first).
const RENDER_EDGE: u32 = 24;

impl Context {
    pub(crate) fn new(target: Target, dir: &Path) -> anyhow::Result<Self> {
        let renderer = matches!(target, Target::Tf | Target::Protocol)
            .then(|| {
                brickcast_formats::load("demo:24x20x16", &ReadOptions::default(), &|_, _| {})
                    .map(|(v, _)| Renderer::new(Arc::new(v)))
            })
            .transpose()?;
        Ok(Self {
            dir: dir.to_path_buf(),
            renderer,
        })
    }

    /// Gives one input to the target's reader.
    pub(crate) fn run(&mut self, seed: &Seed, input: &[u8]) -> anyhow::Result<Outcome> {
        Ok(match seed.name.as_str() {
            "tf.json" => self.tf(input),
            "msg.json" => self.protocol(input),
            "x.raw" => self.raw(input)?,
            name => {
                let p = self.dir.join(name);
                std::fs::write(&p, input)?;
                load(&p, &options())
            }
        })
    }

    fn tf(&self, input: &[u8]) -> Outcome {
        let text = String::from_utf8_lossy(input);
        let tf = match TransferFunction::from_json(&text).and_then(|tf| tf.validate().map(|_| tf)) {
            Ok(tf) => tf,
            Err(e) => return Outcome::Refused(e.to_string()),
        };
        let r = self
            .renderer
            .as_ref()
            .expect("a renderer for the tf target");
        let _ = brickcast_render::tf::transparency_warning(&tf, r.volume());
        let req = RenderRequest {
            width: 12,
            height: 12,
            tf: tf.into(),
            threads: Some(1),
            ..Default::default()
        };
        match r.render(&req) {
            Ok(_) => Outcome::Accepted,
            Err(e) => Outcome::Refused(e.to_string()),
        }
    }

    fn protocol(&self, input: &[u8]) -> Outcome {
        let text = String::from_utf8_lossy(input);
        let msg = match ClientMsg::parse(&text) {
            Ok(m) => m,
            Err(e) => return Outcome::Refused(e.to_string()),
        };
        let r = self
            .renderer
            .as_ref()
            .expect("a renderer for the protocol target");
        let req = match msg {
            ClientMsg::View(v) => {
                // The view as the session renders it, at a small size: zoom scaled as the session scales it.
                let (w, h) = (v.width.min(RENDER_EDGE), v.height.min(RENDER_EDGE));
                RenderRequest {
                    width: w,
                    height: h,
                    camera: Camera {
                        zoom: match v.camera.zoom {
                            Zoom::Factor(z) => Zoom::Factor(z * w as f64 / v.width as f64),
                            Zoom::Fit => Zoom::Fit,
                        },
                        ..v.camera
                    },
                    threads: Some(1),
                    ..Default::default()
                }
            }
            ClientMsg::Settings { request } => {
                match brickcast_viewer::protocol::apply_settings(
                    &RenderRequest::default(),
                    &request,
                ) {
                    Ok(req) => RenderRequest {
                        width: req.width.min(RENDER_EDGE),
                        height: req.height.min(RENDER_EDGE),
                        threads: Some(1),
                        ..req
                    },
                    Err(e) => return Outcome::Refused(e.to_string()),
                }
            }
            ClientMsg::Tf { tf } => RenderRequest {
                width: 12,
                height: 12,
                tf: tf.into(),
                threads: Some(1),
                ..Default::default()
            },
            ClientMsg::List { .. } | ClientMsg::Open { .. } | ClientMsg::Labels { .. } => {
                return Outcome::Accepted
            }
        };
        match r.render(&req) {
            Ok(_) => Outcome::Accepted,
            Err(e) => Outcome::Refused(e.to_string()),
        }
    }

    fn raw(&self, input: &[u8]) -> anyhow::Result<Outcome> {
        if input.len() < 8 {
            return Ok(Outcome::Refused("shorter than the layout bytes".into()));
        }
        let (spec, spacing) = raw_spec(&input[..8]);
        let p = self.dir.join("x.raw");
        std::fs::write(&p, &input[8..])?;
        let opts = ReadOptions {
            raw: Some(spec),
            spacing,
            ..options()
        };
        Ok(load(&p, &opts))
    }
}

/// The command line's raw flags from 8 layout bytes: dims (byte 255 = 2^20, a huge claim), sample type,
/// byte order, and `--spacing` (none, zero, NaN, negative, or a positive value).
fn raw_spec(b: &[u8]) -> (RawSpec, Option<[f64; 3]>) {
    let dim = |v: u8| if v == 255 { 1 << 20 } else { v as usize % 40 };
    const TYPES: [SampleType; 8] = [
        SampleType::U8,
        SampleType::I8,
        SampleType::U16,
        SampleType::I16,
        SampleType::U32,
        SampleType::I32,
        SampleType::F32,
        SampleType::F64,
    ];
    let spacing = match b[5] {
        0 => None,
        1 => Some([0.0, 1.0, 1.0]),
        2 => Some([f64::NAN, 1.0, 1.0]),
        3 => Some([-1.0, 1.0, f64::INFINITY]),
        v => Some([v as f64 / 16.0, 1.0, 2.0]),
    };
    (
        RawSpec {
            dims: [dim(b[0]), dim(b[1]), dim(b[2])],
            sample: TYPES[b[3] as usize % 8],
            big_endian: b[4] & 1 == 1,
        },
        spacing,
    )
}

fn options() -> ReadOptions {
    ReadOptions {
        limit_bytes: LIMIT_BYTES,
        ..Default::default()
    }
}

fn load(p: &Path, opts: &ReadOptions) -> Outcome {
    let s = p.to_string_lossy();
    match brickcast_formats::load(&s, opts, &brickcast_formats::no_progress) {
        Ok(_) => Outcome::Accepted,
        Err(e) => {
            // The whole chain, as the command line prints it.
            let m = e.chain();
            // Named without the run's scratch folder, so that runs compare (detached files name it too).
            let dir = p
                .parent()
                .map(|d| d.to_string_lossy().into_owned())
                .unwrap_or_default();
            Outcome::Refused(m.replace(s.as_ref(), "INPUT").replace(&dir, "DIR"))
        }
    }
}
