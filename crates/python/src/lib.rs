//! `brickcast._native`: the Python package's compiled core over the brickcast libraries. The Python layer
//! (`python/brickcast/`) maps keyword arguments onto the one render request type
//! ([`brickcast_render::RenderRequest`], passed here as its JSON) and wraps frames as images.
//!
//! Every entry point releases the GIL while it loads, converts or renders; every error becomes one of the
//! exception classes of `brickcast._errors` carrying the whole error chain.
#![deny(unsafe_code)]

mod errors;
mod labels;
mod tf;
mod volume;

use brickcast_render::{RenderRequest, Renderer};
use brickcast_volume::Volume;
use errors::{raise, ErrorKind};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use std::sync::Arc;
use volume::PyVolume;

/// A renderer over one volume: classification, its caches and per-thread scratch are kept between frames.
/// Frames may be rendered from several Python threads at once.
#[pyclass(module = "brickcast._native", name = "Renderer", frozen)]
struct PyRenderer {
    renderer: Arc<Renderer<Arc<Volume>>>,
}

#[pymethods]
impl PyRenderer {
    /// A renderer of `volume`, sharing its pre-processing (per-brick statistics), with `labels` (placed on
    /// `volume`) if given.
    #[new]
    #[pyo3(signature = (volume, labels = None))]
    fn new(
        py: Python<'_>,
        volume: &Bound<'_, PyVolume>,
        labels: Option<&Bound<'_, labels::PyLabelMap>>,
    ) -> PyResult<Self> {
        let v = volume.get();
        let renderer = match labels {
            Some(l) => {
                let l = l.get();
                if !Arc::ptr_eq(&l.scan_volume(), &v.volume) {
                    return Err(raise(
                        py,
                        ErrorKind::InvalidRequest,
                        "the labels are placed on another volume".into(),
                    ));
                }
                py.detach(|| l.renderer())
            }
            None => {
                let stats = py.detach(|| v.stats());
                Renderer::with_stats(v.volume.clone(), stats)
                    .expect("statistics of the same volume")
            }
        };
        Ok(Self {
            renderer: Arc::new(renderer),
        })
    }

    /// Renders the frame `request` (a render request's JSON) describes. Returns the image, `(H, W, 4)`
    /// RGBA `uint8` (colour premultiplied, as composited over black) or linear `float32` for `dtype`
    /// `"float32"`, and a JSON object with the frame's zoom, instruction set and counters.
    #[pyo3(signature = (request, dtype = "uint8"))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        request: &str,
        dtype: &str,
    ) -> PyResult<(Bound<'py, PyAny>, String)> {
        render_frame(py, &self.renderer, request, dtype)
    }
}

/// Renders `request` on `renderer`; see [`PyRenderer::render`].
fn render_frame<'py>(
    py: Python<'py>,
    renderer: &Renderer<Arc<Volume>>,
    request: &str,
    dtype: &str,
) -> PyResult<(Bound<'py, PyAny>, String)> {
    if !matches!(dtype, "uint8" | "float32") {
        return Err(raise(
            py,
            ErrorKind::InvalidRequest,
            format!("dtype `{dtype}` is neither \"uint8\" nor \"float32\""),
        ));
    }
    let req = RenderRequest::from_json(request).map_err(|e| errors::request(py, &e))?;
    let t = std::time::Instant::now();
    let frame = py
        .detach(|| renderer.render(&req))
        .map_err(|e| errors::render(py, &e))?;
    let frame_s = t.elapsed().as_secs_f64();
    let (w, h) = (frame.image.width, frame.image.height);
    let meta = serde_json::json!({
        "zoom": frame.zoom, "isa": frame.isa, "frame_s": frame_s, "counters": frame.counters,
    })
    .to_string();
    let image = if dtype == "uint8" {
        let px = py.detach(|| frame.image.to_rgba8());
        PyArray1::from_vec(py, px).reshape([h, w, 4])?.into_any()
    } else {
        let px: Vec<f32> = frame.image.pixels.into_iter().flatten().collect();
        PyArray1::from_vec(py, px).reshape([h, w, 4])?.into_any()
    };
    Ok((image, meta))
}

/// A PNG of an `(H, W, 4)` or `(H, W, 3)` `uint8` image (for Jupyter's `_repr_png_` and `Image.save`).
#[pyfunction]
fn encode_png<'py>(
    py: Python<'py>,
    image: PyReadonlyArray3<'py, u8>,
) -> PyResult<Bound<'py, PyBytes>> {
    let shape = image.shape();
    let (h, w, c) = (shape[0], shape[1], shape[2]);
    if !matches!(c, 3 | 4) {
        return Err(raise(
            py,
            ErrorKind::InvalidArray,
            format!("a PNG needs an (H, W, 3) or (H, W, 4) image; this one is {shape:?}"),
        ));
    }
    if u32::try_from(w).is_err() || u32::try_from(h).is_err() {
        return Err(raise(
            py,
            ErrorKind::InvalidArray,
            format!("image {shape:?} is too large for a PNG"),
        ));
    }
    // Contiguous row-major bytes, whatever the array's strides.
    let bytes: Vec<u8> = image.as_array().iter().copied().collect();
    let out = py.detach(|| brickcast_viewer::image::png_channels(&bytes, w, h, c));
    Ok(PyBytes::new(py, &out))
}

/// Starts the web viewer over `volume` on a background thread; returns its URL. The server runs until the
/// interpreter exits.
#[pyfunction]
#[pyo3(signature = (volume, host = "127.0.0.1", port = 0, name = None, root = None))]
fn view(
    py: Python<'_>,
    volume: &Bound<'_, PyVolume>,
    host: &str,
    port: u16,
    name: Option<String>,
    root: Option<std::path::PathBuf>,
) -> PyResult<String> {
    let root = root
        .map(|r| {
            brickcast_viewer::root::Root::new(&r)
                .map_err(|e| raise(py, ErrorKind::Read, format!("root {}: {e}", r.display())))
        })
        .transpose()?;
    let ip: std::net::IpAddr = host.parse().map_err(|_| {
        raise(
            py,
            ErrorKind::InvalidRequest,
            format!("host `{host}` is not an IP address"),
        )
    })?;
    let v = volume.get();
    let name = name.unwrap_or_else(|| v.input.clone());
    let addr = py
        .detach(|| {
            let loaded =
                brickcast_viewer::Loaded::shared(v.volume.clone(), v.stats(), &v.report, &name);
            let state = brickcast_viewer::AppState::new(
                loaded,
                root,
                brickcast_formats::ReadOptions::default(),
            );
            brickcast_viewer::spawn(std::net::SocketAddr::new(ip, port), state)
        })
        .map_err(|e| {
            raise(
                py,
                ErrorKind::Os,
                format!("starting the viewer on {host}:{port}: {e}"),
            )
        })?;
    Ok(format!("http://{addr}/"))
}

/// The names of the built-in transfer functions.
#[pyfunction]
fn presets() -> Vec<&'static str> {
    brickcast_render::tf::PRESETS.to_vec()
}

/// The default render request as JSON (every field with its default).
#[pyfunction]
fn default_request() -> String {
    serde_json::to_string(&RenderRequest::default()).expect("a request serializes")
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<PyVolume>()?;
    m.add_class::<PyRenderer>()?;
    m.add_class::<tf::PyTransferFunction>()?;
    m.add_class::<labels::PyLabelMap>()?;
    m.add_function(wrap_pyfunction!(labels::place_labels, m)?)?;
    m.add_function(wrap_pyfunction!(labels::read_label_table, m)?)?;
    m.add_function(wrap_pyfunction!(volume::load, m)?)?;
    m.add_function(wrap_pyfunction!(encode_png, m)?)?;
    m.add_function(wrap_pyfunction!(view, m)?)?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(default_request, m)?)?;
    Ok(())
}
