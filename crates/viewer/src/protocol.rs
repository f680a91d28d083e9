//! The WebSocket protocol between the page and the server.
//!
//! The page sends JSON text messages ([`ClientMsg`]); the server answers with JSON text messages
//! ([`ServerMsg`]) and with frames as binary messages: a little-endian `u32` header length, the
//! [`FrameHeader`] as JSON, then the encoded image (JPEG or PNG).
//!
//! # Invariants
//! - Every client message is validated ([`ClientMsg::validate`]) before it touches the renderer.
//! - One render is in flight per connection; a newer view replaces an older one that has not started.

use brickcast_render::{Camera, Counters, RenderRequest, TransferFunction};
use serde::{Deserialize, Serialize};

/// Largest text message accepted, bytes (bigger ones get an error reply; see also the hard limit).
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024;
/// Messages above this size close the connection (the WebSocket layer refuses them), bytes.
pub const HARD_MESSAGE_BYTES: usize = 1024 * 1024;
/// Largest number of points in a transfer function sent by a client.
pub const MAX_TF_POINTS: usize = 256;

/// A view request: the camera and image size of the session's render request, for one frame.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ViewReq {
    /// Client's id for the request (echoed in the frame header; used to measure latency).
    #[serde(default)]
    pub id: u64,
    /// The camera, as in [`RenderRequest::camera`] (zoom in pixels per voxel of the full-size image).
    #[serde(default)]
    pub camera: Camera,
    /// Full image width, pixels.
    pub width: u32,
    /// Full image height, pixels.
    pub height: u32,
    /// The user is interacting: render fewer rays (and a larger step), encode as JPEG.
    #[serde(default)]
    pub interactive: bool,
}

/// What the page sends.
#[derive(Clone, Debug, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum ClientMsg {
    /// Render this view (latest wins).
    View(ViewReq),
    /// Use this transfer function.
    Tf {
        /// The transfer function.
        tf: TransferFunction,
    },
    /// Set these fields of the session's [`RenderRequest`] (`step`, `gradient`, `shading`, `classification`,
    /// `skip`, `gradient_cache`, `isa`, …): the request's own names and values; unknown fields are refused.
    Settings {
        /// The fields, as in the request's JSON.
        request: serde_json::Map<String, serde_json::Value>,
    },
    /// List a folder under the root (`""` = the root itself).
    List {
        /// Folder relative to the root, `/`-separated.
        #[serde(default)]
        dir: String,
    },
    /// Open a scan under the root (relative path), or `:demo` for the built-in phantom.
    Open {
        /// Path relative to the root, `/`-separated.
        path: String,
    },
    /// Open a segmentation under the root as the current scan's label volume (placed by world
    /// coordinates); its labels show once the request's `labels` says how.
    Labels {
        /// Path relative to the root, `/`-separated.
        path: String,
    },
}

/// A client message that is not acceptable.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProtocolError {
    /// Not JSON, or not one of the messages.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// Over [`MAX_MESSAGE_BYTES`].
    #[error("message of {bytes} bytes is over the limit of {limit} bytes")]
    TooLarge {
        /// Size received.
        bytes: usize,
        /// The limit.
        limit: usize,
    },
    /// A field out of range.
    #[error("field `{field}`: {why}")]
    Field {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        why: String,
    },
}

fn field(field: &'static str, why: impl Into<String>) -> ProtocolError {
    ProtocolError::Field {
        field,
        why: why.into(),
    }
}

impl ClientMsg {
    /// Parses and validates one text message.
    pub fn parse(text: &str) -> Result<Self, ProtocolError> {
        if text.len() > MAX_MESSAGE_BYTES {
            return Err(ProtocolError::TooLarge {
                bytes: text.len(),
                limit: MAX_MESSAGE_BYTES,
            });
        }
        let m: ClientMsg =
            serde_json::from_str(text).map_err(|e| ProtocolError::Malformed(e.to_string()))?;
        m.validate()?;
        Ok(m)
    }

    /// Checks every field: views and settings by the render request's own validation.
    pub fn validate(&self) -> Result<(), ProtocolError> {
        match self {
            ClientMsg::View(v) => {
                RenderRequest {
                    camera: v.camera,
                    width: v.width,
                    height: v.height,
                    ..Default::default()
                }
                .validate()
                .map_err(request_error)?;
            }
            ClientMsg::Tf { tf } => {
                if tf.opacity.len() > MAX_TF_POINTS || tf.color.len() > MAX_TF_POINTS {
                    return Err(field("tf", format!("more than {MAX_TF_POINTS} points")));
                }
                tf.validate().map_err(|e| field("tf", e.to_string()))?;
            }
            ClientMsg::Settings { request } => {
                apply_settings(&RenderRequest::default(), request)?;
            }
            ClientMsg::List { dir } => check_rel("dir", dir)?,
            ClientMsg::Open { path } | ClientMsg::Labels { path } => check_rel("path", path)?,
        }
        Ok(())
    }
}

/// A render request's error as the protocol's.
fn request_error(e: brickcast_render::RequestError) -> ProtocolError {
    match e {
        brickcast_render::RequestError::OutOfRange { field: f, .. } => field(f, e.to_string()),
        other => field("request", other.to_string()),
    }
}

/// `base` with the fields of `settings` set (the request's JSON names; unknown fields refused), validated.
pub fn apply_settings(
    base: &RenderRequest,
    settings: &serde_json::Map<String, serde_json::Value>,
) -> Result<RenderRequest, ProtocolError> {
    let mut value =
        serde_json::to_value(base).map_err(|e| ProtocolError::Malformed(e.to_string()))?;
    let obj = value
        .as_object_mut()
        .ok_or_else(|| ProtocolError::Malformed("request is not an object".into()))?;
    for (k, v) in settings {
        obj.insert(k.clone(), v.clone());
    }
    let req: RenderRequest =
        serde_json::from_value(value).map_err(|e| field("request", e.to_string()))?;
    req.validate().map_err(request_error)?;
    Ok(req)
}

fn check_rel(name: &'static str, p: &str) -> Result<(), ProtocolError> {
    if p.len() > 4096 || p.contains('\0') {
        return Err(field(name, "not a usable path"));
    }
    Ok(())
}

/// The volume as the page shows it.
#[derive(Clone, Debug, Serialize)]
pub struct VolumeInfo {
    /// What was opened (`demo` or the path relative to the root).
    pub name: String,
    /// Format of the file.
    pub format: String,
    /// A DICOM series' transfer syntax, by name (`JPEG-LS Lossless Image Compression`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub transfer_syntax: Option<String>,
    /// Voxels per axis.
    pub dims: [usize; 3],
    /// mm.
    pub spacing: [f64; 3],
    /// Patient coordinates (LPS, mm) of voxel indices, row-major 4 × 4 (what crop boxes and clip planes in
    /// patient space are measured against).
    pub world_from_voxel: [[f64; 4]; 4],
    /// `CT`, `MR`, ...
    pub modality: Option<String>,
    /// Series description.
    pub description: Option<String>,
    /// Smallest and largest data value (HU for CT).
    pub value_range: [f64; 2],
    /// Bytes of the bricked voxels.
    pub bytes: u64,
    /// What the reader had to assume or could not represent (no orientation, non-finite voxels).
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// A label volume as the page lists it.
#[derive(Clone, Debug, Serialize)]
pub struct LabelsInfo {
    /// The label file, as opened (relative to the root) or given.
    pub name: String,
    /// Its labels on the scan's grid (the background left out), ascending.
    pub labels: Vec<LabelItem>,
}

/// One label of a [`LabelsInfo`].
#[derive(Clone, Debug, Serialize)]
pub struct LabelItem {
    /// The label value.
    pub value: u32,
    /// Voxels of the scan's grid that hold it.
    pub voxels: u64,
    /// Its name, from a colour table.
    pub name: Option<String>,
    /// Its colour (a colour table's, else the default palette's), components in [0, 1].
    pub color: [f32; 3],
    /// Its opacity factor from a colour table (1 without).
    pub opacity: f32,
    /// Whether a colour table shows it (true without).
    pub visible: bool,
}

impl LabelsInfo {
    /// The list of `labels` with the names and colours of `table` (entries of other values ignored).
    pub fn new(
        name: &str,
        labels: &brickcast_render::LabelVolume,
        table: &[brickcast_render::LabelEntry],
    ) -> Self {
        let style = brickcast_render::Labels {
            table: table.to_vec(),
            ..Default::default()
        };
        Self {
            name: name.into(),
            labels: labels
                .labels()
                .filter(|&(v, n)| v != 0 && n > 0)
                .map(|(value, voxels)| LabelItem {
                    value,
                    voxels,
                    name: style.entry(value).and_then(|e| e.name.clone()),
                    color: style.color(value),
                    opacity: style.entry(value).map_or(1.0, |e| e.opacity),
                    visible: style.entry(value).is_none_or(|e| e.visible),
                })
                .collect(),
        }
    }
}

/// The volume's histogram in data units.
#[derive(Clone, Debug, Serialize)]
pub struct Histogram {
    /// Data value of the left edge of bin 0.
    pub lo: f64,
    /// Data value of the right edge of the last bin.
    pub hi: f64,
    /// Voxels per bin.
    pub counts: Vec<u64>,
}

/// An entry of a folder listing.
#[derive(Clone, Debug, Serialize)]
pub struct Entry {
    /// File or folder name.
    pub name: String,
    /// Path relative to the root, `/`-separated (send it back in `open` or `list`).
    pub path: String,
    /// `dir` (a folder), `dicom` (a folder holding DICOM files) or `file` (a scan file).
    pub kind: &'static str,
}

/// What the server sends as text.
#[derive(Clone, Debug, Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum ServerMsg {
    /// First message on a connection.
    Hello {
        /// Built-in presets by name.
        presets: Vec<TransferFunction>,
        /// The transfer function in use.
        tf: TransferFunction,
        /// The render request in use (camera and size are the page's).
        request: Box<RenderRequest>,
        /// The instruction sets this server's CPU can run (`auto` first).
        isas: Vec<&'static str>,
        /// Whether `open` is available (a root was given).
        can_open: bool,
    },
    /// A volume is loaded (at connection and after `open`).
    Volume {
        /// Its description (boxed: the largest variant by far).
        info: Box<VolumeInfo>,
        /// Its histogram.
        histogram: Histogram,
        /// The transfer function now in use (a default for the modality after an `open`).
        tf: TransferFunction,
    },
    /// A label volume is placed on the scan (after `labels`, and at connection when the server was given one).
    Labels {
        /// Its labels.
        info: LabelsInfo,
    },
    /// A folder listing.
    Listing {
        /// The folder, relative to the root.
        dir: String,
        /// Its entries: folders first, then files, by name.
        entries: Vec<Entry>,
    },
    /// Loading progress.
    Progress {
        /// What is loading.
        path: String,
        /// Units done.
        done: u64,
        /// Units in all.
        total: u64,
    },
    /// A request was refused or failed; the connection stays usable.
    Error {
        /// What went wrong.
        message: String,
    },
}

/// The header of a binary frame message.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FrameHeader {
    /// The id of the view request it answers.
    pub id: u64,
    /// Encoded image width, pixels.
    pub width: usize,
    /// Encoded image height, pixels.
    pub height: usize,
    /// Full-size width the page should display it at.
    pub display_width: usize,
    /// Full-size height.
    pub display_height: usize,
    /// `jpeg` or `png`.
    pub format: String,
    /// Rendered with reduced rays and step.
    pub interactive: bool,
    /// Sample distance used, voxels.
    pub step: f32,
    /// Display pixels per voxel (the zoom `fit` resolved to, for the page's wheel zoom).
    pub zoom: f64,
    /// The perspective camera's eye, patient mm (where a fly-through starts from an orbit).
    #[serde(default)]
    pub eye: Option<[f64; 3]>,
    /// Milliseconds of rendering (pre-rendering included).
    pub render_ms: f64,
    /// Milliseconds of encoding.
    pub encode_ms: f64,
    /// The instruction set the frame ran on.
    #[serde(default)]
    pub isa: String,
    /// Warnings the status line shows: the volume's, and a transfer function that shows nothing.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// Renderer counters of the frame.
    pub counters: Counters,
}

impl FrameHeader {
    /// Packs the header and the image into one binary message.
    pub fn pack(&self, image: &[u8]) -> Vec<u8> {
        let head = serde_json::to_vec(self).expect("header serializes");
        let mut out = Vec::with_capacity(4 + head.len() + image.len());
        out.extend_from_slice(&(head.len() as u32).to_le_bytes());
        out.extend_from_slice(&head);
        out.extend_from_slice(image);
        out
    }

    /// Splits a binary message into its header and image (the inverse of [`FrameHeader::pack`]).
    pub fn unpack(msg: &[u8]) -> Option<(FrameHeader, &[u8])> {
        let n = u32::from_le_bytes(msg.get(..4)?.try_into().ok()?) as usize;
        let head = msg.get(4..4usize.checked_add(n)?)?;
        let h = serde_json::from_slice(head).ok()?;
        Some((h, &msg[4 + n..]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn malformed_messages_are_errors() {
        for bad in [
            "",
            "{",
            "null",
            "[]",
            r#"{"type":"nope"}"#,
            r#"{"type":"view"}"#,
            r#"{"type":"view","width":0,"height":10}"#,
            r#"{"type":"view","width":100000,"height":10}"#,
            r#"{"type":"view","width":10,"height":10,"camera":{"zoom":-1}}"#,
            r#"{"type":"view","width":10,"height":10,"camera":{"azimuth":1e400}}"#,
            r#"{"type":"view","width":10,"height":10,"extra":1}"#,
            r#"{"type":"settings","request":{"step":0}}"#,
            r#"{"type":"settings","request":{"stepp":1}}"#,
            r#"{"type":"settings","request":{"isa":"avx9000"}}"#,
            r#"{"type":"tf","tf":{"opacity":[],"color":[]}}"#,
            r#"{"type":"tf","tf":{"opacity":[[1,2]],"color":[[0,1,1,1]]}}"#,
            r#"{"type":"open"}"#,
            r#"{"type":"open","path":"a\u0000b"}"#,
        ] {
            assert!(ClientMsg::parse(bad).is_err(), "accepted {bad}");
        }
        let big = format!(
            r#"{{"type":"list","dir":"{}"}}"#,
            "a".repeat(MAX_MESSAGE_BYTES)
        );
        assert!(matches!(
            ClientMsg::parse(&big),
            Err(ProtocolError::TooLarge { .. })
        ));
    }

    #[test]
    fn good_messages_parse() {
        let m = ClientMsg::parse(
            r#"{"type":"view","id":3,"camera":{"azimuth":30},"width":512,"height":400,"interactive":true}"#,
        )
        .unwrap();
        let ClientMsg::View(v) = m else { panic!() };
        assert_eq!(
            (v.id, v.width, v.height, v.interactive),
            (3, 512, 400, true)
        );
        let tf = TransferFunction::preset("ct-bone").unwrap();
        let text = format!(r#"{{"type":"tf","tf":{}}}"#, tf.to_json());
        assert!(matches!(ClientMsg::parse(&text), Ok(ClientMsg::Tf { .. })));
        assert!(ClientMsg::parse(
            r#"{"type":"settings","request":{"gradient":"sobel","step":1,"skip":"octree"}}"#
        )
        .is_ok());
    }

    #[test]
    fn frame_header_round_trips() {
        let h = FrameHeader {
            id: 7,
            width: 2,
            height: 3,
            display_width: 4,
            display_height: 6,
            format: "png".into(),
            interactive: false,
            step: 0.5,
            zoom: 1.0,
            eye: Some([1.0, 2.0, 3.0]),
            render_ms: 1.0,
            encode_ms: 2.0,
            isa: "scalar".into(),
            warnings: vec!["w".into()],
            counters: Counters::default(),
        };
        let m = h.pack(b"abc");
        let (h2, img) = FrameHeader::unpack(&m).unwrap();
        assert_eq!((h2.id, h2.width, img), (7, 2, &b"abc"[..]));
        assert!(FrameHeader::unpack(&m[..3]).is_none());
        assert!(FrameHeader::unpack(&[255, 255, 255, 255, 0]).is_none());
    }
}
