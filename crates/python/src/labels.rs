//! Label volumes (segmentations) placed on a scan: `brickcast.load_labels` makes one, `brickcast.render`
//! and `brickcast.Renderer` show it.

use crate::errors::{raise, ErrorKind};
use crate::volume::PyVolume;
use brickcast_render::{LabelVolume, Renderer};
use brickcast_volume::Volume;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use std::sync::{Arc, OnceLock};

/// A segmentation placed on a scan's grid by world coordinates (each scan voxel holds the label of the
/// nearest label voxel). `brickcast.load_labels` makes one.
#[pyclass(module = "brickcast._native", name = "LabelMap", frozen)]
pub struct PyLabelMap {
    pub labels: Arc<LabelVolume>,
    scan: Py<PyVolume>,
    /// The renderer `brickcast.render` uses for the scan with these labels.
    renderer: OnceLock<Renderer<Arc<Volume>>>,
}

impl PyLabelMap {
    /// The voxels of the scan the labels are placed on.
    pub fn scan_volume(&self) -> Arc<Volume> {
        self.scan.get().volume.clone()
    }

    /// A renderer of the scan with these labels (call without the GIL).
    pub fn renderer(&self) -> Renderer<Arc<Volume>> {
        let v = self.scan.get();
        Renderer::with_stats(v.volume.clone(), v.stats())
            .expect("statistics of the same volume")
            .with_labels(self.labels.clone())
            .expect("placed on this scan")
    }
}

#[pymethods]
impl PyLabelMap {
    /// The scan the labels are placed on.
    #[getter]
    fn volume(&self, py: Python<'_>) -> Py<PyVolume> {
        self.scan.clone_ref(py)
    }

    /// The labels on the scan's grid and their voxel counts, `[(value, voxels), …]` ascending (the
    /// background, 0, left out).
    #[getter]
    fn labels(&self) -> Vec<(u32, u64)> {
        self.labels
            .labels()
            .filter(|&(v, n)| v != 0 && n > 0)
            .collect()
    }

    /// The placed labels as a `uint32` array on the scan's grid: `array[x, y, z]` (`axes="xyz"`) or
    /// `array[z, y, x]` (`"zyx"`, C order).
    #[pyo3(signature = (axes = "xyz"))]
    fn to_numpy<'py>(&self, py: Python<'py>, axes: &str) -> PyResult<Bound<'py, PyAny>> {
        let zyx = match axes {
            "xyz" => false,
            "zyx" => true,
            o => {
                return Err(raise(
                    py,
                    ErrorKind::InvalidArray,
                    format!("axes `{o}` are neither \"xyz\" nor \"zyx\""),
                ))
            }
        };
        let d = self.labels.dims();
        let v: Vec<u32> = py.detach(|| {
            let mut v = Vec::with_capacity(d[0] * d[1] * d[2]);
            for z in 0..d[2] {
                for y in 0..d[1] {
                    for x in 0..d[0] {
                        v.push(self.labels.label_at([x, y, z]).unwrap_or(0));
                    }
                }
            }
            v
        });
        let a = PyArray1::from_vec(py, v)
            .reshape([d[2], d[1], d[0]])?
            .into_any();
        if zyx {
            Ok(a)
        } else {
            a.call_method0("transpose")
        }
    }

    /// Renders `request` (a render request's JSON) of the scan with these labels; see `Renderer.render`.
    #[pyo3(name = "_render", signature = (request, dtype = "uint8"))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        request: &str,
        dtype: &str,
    ) -> PyResult<(Bound<'py, PyAny>, String)> {
        let r = py.detach(|| self.renderer.get_or_init(|| self.renderer()));
        crate::render_frame(py, r, request, dtype)
    }

    fn __repr__(&self) -> String {
        let n = self.labels().len();
        format!(
            "LabelMap({n} labels on a {:?} grid, {} bytes)",
            self.labels.dims(),
            self.labels.bytes()
        )
    }
}

/// Places the segmentation `labels` (integer label values) on `volume` by world coordinates.
#[pyfunction]
pub fn place_labels(
    py: Python<'_>,
    volume: &Bound<'_, PyVolume>,
    labels: &Bound<'_, PyVolume>,
) -> PyResult<PyLabelMap> {
    let (v, l) = (volume.get(), labels.get());
    let placed = py
        .detach(|| LabelVolume::place(&v.volume, &l.volume))
        .map_err(|e| {
            let kind = match e {
                brickcast_render::LabelError::OutOfMemory { .. } => ErrorKind::Os,
                _ => ErrorKind::InvalidArray,
            };
            raise(
                py,
                kind,
                format!("labels {}: {}", l.input, crate::errors::chain(&e)),
            )
        })?;
    Ok(PyLabelMap {
        labels: Arc::new(placed),
        scan: volume.clone().unbind(),
        renderer: OnceLock::new(),
    })
}

/// A label table file (JSON or a 3D Slicer colour table) as the render request's `labels.table` JSON.
#[pyfunction]
pub fn read_label_table(py: Python<'_>, path: std::path::PathBuf) -> PyResult<String> {
    let t = brickcast_render::labels::read_table(&path)
        .map_err(|e| raise(py, ErrorKind::Read, crate::errors::chain(&e)))?;
    Ok(serde_json::to_string(&t).expect("entries serialize"))
}
