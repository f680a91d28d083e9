//! `Volume` and `load`: scans from files and from numpy arrays, and back to numpy.

use crate::errors::{self, raise, ErrorKind};
use brickcast_accel::BrickStats;
use brickcast_formats::array::{volume_from_rows, ArraySample};
use brickcast_formats::{LoadReport, RawSpec, ReadOptions, SampleType};
use brickcast_volume::{Mat3, Mat4, Volume};
use numpy::ndarray::{s, ArrayView3, Axis};
use numpy::{
    Element, PyArray1, PyArray3, PyArrayDescrMethods, PyArrayMethods, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use rayon::prelude::*;
use std::sync::{Arc, OnceLock};

/// Default allocation limit, MiB (the command line's `--max-mib` default).
const DEFAULT_MAX_MIB: u64 = brickcast_formats::DEFAULT_LIMIT_BYTES >> 20;

/// A scan, immutable: dimensions, geometry (`world_from_voxel`, patient LPS mm), values and bricked voxels.
///
/// `Volume(array, spacing=None, origin=None, direction=None, *, affine=None, space="LPS", axes="xyz",
/// rescale=None, max_mib=16384)` makes one from a 3-d numpy array of any integer or float dtype (bool,
/// uint8 … uint64, int8 … int64, float32, float64), in C or Fortran order or any strides, copied once:
/// into the bricks. `axes="xyz"` reads `array[x, y, z]` (nibabel, PyVista), `"zyx"` `array[z, y, x]`
/// (SimpleITK/ITK, pydicom slice stacks). The geometry is ITK's: `spacing` (mm), `origin`, `direction`
/// (3 × 3 or SimpleITK's flat 9-tuple; column j is index axis j in patient coordinates), or a 4 × 4
/// voxel-to-world `affine`; `space="RAS"` for NIfTI/nibabel affines (turned into LPS). `rescale=(slope,
/// intercept)`: data value = sample × slope + intercept, for a file's unscaled samples. 8- and 16-bit
/// integers keep their values; wider integers and floats are stored in 16 bits over their range, as the file
/// readers store them. Non-finite values are a `BrickcastWarning`. The `affine` maps (x, y, z) indices
/// whatever `axes` says; `direction` must be orthonormal. The array must not change while it is read (the
/// GIL is released then). `brickcast.load` reads files.
#[pyclass(module = "brickcast._native", name = "Volume", frozen)]
pub struct PyVolume {
    pub volume: Arc<Volume>,
    pub report: LoadReport,
    /// What it was loaded from (a path, `demo`, or `numpy`).
    pub input: String,
    load_s: f64,
    /// The pre-processing (per-brick statistics) and its seconds, built on first use, shared by renderers.
    stats: OnceLock<(Arc<BrickStats>, f64)>,
    /// `info`'s JSON, made on first use.
    info: OnceLock<String>,
    /// The renderer `brickcast.render` uses for this volume (caches kept between its calls).
    renderer: OnceLock<brickcast_render::Renderer<Arc<Volume>>>,
}

impl PyVolume {
    fn new(volume: Volume, report: LoadReport, input: String, load_s: f64) -> Self {
        Self {
            volume: Arc::new(volume),
            report,
            input,
            load_s,
            stats: OnceLock::new(),
            info: OnceLock::new(),
            renderer: OnceLock::new(),
        }
    }

    /// The per-brick statistics (built once; call without the GIL).
    pub fn stats(&self) -> Arc<BrickStats> {
        self.stats
            .get_or_init(|| {
                let t = std::time::Instant::now();
                let s = Arc::new(BrickStats::build(self.volume.bricks()));
                (s, t.elapsed().as_secs_f64())
            })
            .0
            .clone()
    }

    /// `info`'s JSON (made once; without the GIL).
    fn info_json(&self, py: Python<'_>) -> String {
        py.detach(|| {
            self.info
                .get_or_init(|| {
                    let stats = self.stats();
                    let preprocess_s = self.stats.get().map_or(0.0, |s| s.1);
                    let r = brickcast_render::Renderer::with_stats(&*self.volume, stats)
                        .expect("statistics of the same volume");
                    let accel = brickcast_report::worst_case_accel(&r);
                    let mut info = brickcast_report::Info::new(
                        &self.volume,
                        &self.report,
                        self.load_s,
                        preprocess_s,
                        &accel,
                    )
                    .with_peak_memory(None);
                    info.input = self.input.clone();
                    serde_json::to_string(&info).expect("info serializes")
                })
                .clone()
        })
    }
}

/// Three finite positive spacings, mm.
fn spacing3(py: Python<'_>, kind: ErrorKind, s: &[f64]) -> PyResult<[f64; 3]> {
    match s {
        [x, y, z] if [x, y, z].iter().all(|v| v.is_finite() && **v > 0.0) => Ok([*x, *y, *z]),
        _ => Err(raise(
            py,
            kind,
            format!("spacing {s:?} is not three finite positive values (mm)"),
        )),
    }
}

/// `obj` as `n` floats (any sequence or array of that many numbers, nested or not).
fn floats(py: Python<'_>, obj: &Bound<'_, PyAny>, n: usize, what: &str) -> PyResult<Vec<f64>> {
    let np = py.import("numpy")?;
    let flat = np
        .call_method1("asarray", (obj, "float64"))
        .and_then(|a| a.call_method0("ravel"))
        .and_then(|a| a.call_method0("tolist"))
        .and_then(|l| l.extract::<Vec<f64>>())
        .map_err(|e| {
            raise(
                py,
                ErrorKind::InvalidArray,
                format!("{what} is not {n} numbers: {e}"),
            )
        })?;
    if flat.len() != n || flat.iter().any(|v| !v.is_finite()) {
        return Err(raise(
            py,
            ErrorKind::InvalidArray,
            format!("{what} must be {n} finite numbers, got {flat:?}"),
        ));
    }
    Ok(flat)
}

/// `world_from_voxel` and spacing from ITK-style spacing/origin/direction or from a 4 × 4 affine.
fn geometry(
    py: Python<'_>,
    spacing: Option<&Bound<'_, PyAny>>,
    origin: Option<&Bound<'_, PyAny>>,
    direction: Option<&Bound<'_, PyAny>>,
    affine: Option<&Bound<'_, PyAny>>,
    space: &str,
) -> PyResult<([f64; 3], Mat4)> {
    // RAS (NIfTI, nibabel) to LPS: x and y change sign.
    let flip = match space {
        "LPS" => [1.0, 1.0, 1.0],
        "RAS" => [-1.0, -1.0, 1.0],
        o => {
            return Err(raise(
                py,
                ErrorKind::InvalidArray,
                format!("space `{o}` is neither \"LPS\" nor \"RAS\""),
            ))
        }
    };
    if let Some(a) = affine {
        if spacing.is_some() || origin.is_some() || direction.is_some() {
            return Err(raise(
                py,
                ErrorKind::InvalidArray,
                "give either `affine` or `spacing`/`origin`/`direction`, not both".into(),
            ));
        }
        let v = floats(py, a, 16, "affine")?;
        if v[12..] != [0.0, 0.0, 0.0, 1.0] {
            return Err(raise(
                py,
                ErrorKind::InvalidArray,
                format!("affine's last row {:?} is not (0, 0, 0, 1)", &v[12..]),
            ));
        }
        let m: [[f64; 4]; 4] = std::array::from_fn(|i| {
            std::array::from_fn(|j| v[i * 4 + j] * flip.get(i).copied().unwrap_or(1.0))
        });
        let spacing: [f64; 3] =
            std::array::from_fn(|j| (0..3).map(|i| m[i][j] * m[i][j]).sum::<f64>().sqrt());
        let spacing = spacing3(py, ErrorKind::InvalidArray, &spacing).map_err(|_| {
            raise(
                py,
                ErrorKind::InvalidArray,
                format!("affine {m:?} is singular"),
            )
        })?;
        return Ok((spacing, Mat4 { m }));
    }
    let sp = match spacing {
        Some(s) => {
            let v = floats(py, s, 3, "spacing")?;
            spacing3(py, ErrorKind::InvalidArray, &v)?
        }
        None => [1.0; 3],
    };
    let o = match origin {
        Some(o) => floats(py, o, 3, "origin")?,
        None => vec![0.0; 3],
    };
    let d = match direction {
        Some(d) => floats(py, d, 9, "direction")?,
        None => vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
    };
    // ITK's direction is orthonormal (the spacing is apart from it): a scaled matrix would scale twice.
    let orthonormal = (0..3).all(|a| {
        (0..3).all(|b| {
            let dot: f64 = (0..3).map(|i| d[i * 3 + a] * d[i * 3 + b]).sum();
            (dot - if a == b { 1.0 } else { 0.0 }).abs() < 1e-4
        })
    });
    if !orthonormal {
        return Err(raise(
            py,
            ErrorKind::InvalidArray,
            format!(
                "direction {d:?} is not orthonormal (a rotation or reflection; the voxel size goes in \
                 `spacing`, or give a 4 x 4 `affine`)"
            ),
        ));
    }
    // ITK's direction: row i is world axis i, column j index axis j.
    let cols: [[f64; 3]; 3] =
        std::array::from_fn(|j| std::array::from_fn(|i| d[i * 3 + j] * sp[j] * flip[i]));
    let origin = std::array::from_fn(|i| o[i] * flip[i]);
    Ok((
        sp,
        Mat4::from_linear_translation(&Mat3::from_cols(cols), origin),
    ))
}

/// Builds the volume from `view` (axes x, y, z) without the GIL.
fn convert<T: Element + Copy + Sync, U: ArraySample>(
    py: Python<'_>,
    view: ArrayView3<'_, T>,
    sample: impl Fn(T) -> U + Sync,
    rescale: [f64; 2],
    spacing: [f64; 3],
    world_from_voxel: Mat4,
    limit_bytes: u64,
) -> PyResult<(Volume, brickcast_formats::NonFinite)> {
    let dims = [
        view.len_of(Axis(0)),
        view.len_of(Axis(1)),
        view.len_of(Axis(2)),
    ];
    let r = py.detach(|| {
        volume_from_rows(
            dims,
            |y, z| view.slice(s![.., y, z]).into_iter().map(|&v| sample(v)),
            rescale,
            spacing,
            world_from_voxel,
            limit_bytes,
        )
    });
    r.map_err(|e| raise(py, ErrorKind::InvalidArray, errors::chain(&e)))
}

/// `axes` as "is it array[z, y, x]".
fn axes_zyx(py: Python<'_>, axes: &str) -> PyResult<bool> {
    match axes {
        "xyz" => Ok(false),
        "zyx" => Ok(true),
        o => Err(raise(
            py,
            ErrorKind::InvalidArray,
            format!("axes `{o}` are neither \"xyz\" (array[x, y, z]) nor \"zyx\" (array[z, y, x])"),
        )),
    }
}

/// `array` (of element type `T`) borrowed for reading.
fn readonly<'py, T: Element>(
    py: Python<'py>,
    array: &Bound<'py, PyAny>,
) -> PyResult<numpy::PyReadonlyArray3<'py, T>> {
    array.cast::<PyArray3<T>>()?.try_readonly().map_err(|e| {
        raise(
            py,
            ErrorKind::InvalidArray,
            format!("the array cannot be read: {e}"),
        )
    })
}

/// The dtypes a volume may come from, as numpy names them.
const DTYPES: &str =
    "bool, uint8, int8, uint16, int16, uint32, int32, uint64, int64, float32, float64";

#[pymethods]
impl PyVolume {
    /// A volume from a 3-d numpy array (see the Python docs of `brickcast.Volume`).
    #[new]
    #[pyo3(signature = (array, spacing = None, origin = None, direction = None, *, affine = None,
                        space = "LPS", axes = "xyz", rescale = None, max_mib = DEFAULT_MAX_MIB))]
    #[allow(clippy::too_many_arguments)]
    fn py_new(
        py: Python<'_>,
        array: &Bound<'_, PyAny>,
        spacing: Option<&Bound<'_, PyAny>>,
        origin: Option<&Bound<'_, PyAny>>,
        direction: Option<&Bound<'_, PyAny>>,
        affine: Option<&Bound<'_, PyAny>>,
        space: &str,
        axes: &str,
        rescale: Option<&Bound<'_, PyAny>>,
        max_mib: u64,
    ) -> PyResult<Self> {
        let rescale = match rescale {
            None => [1.0, 0.0],
            Some(r) => match floats(py, r, 2, "rescale")?[..] {
                [m, b] if m != 0.0 => [m, b],
                _ => {
                    return Err(raise(
                        py,
                        ErrorKind::InvalidArray,
                        "rescale is (slope, intercept) with a non-zero slope".into(),
                    ))
                }
            },
        };
        let t = std::time::Instant::now();
        // Array-likes that are not arrays but make one (nibabel's ArrayProxy, memmaps of other libraries)
        // are materialized by their own `__array__`; plain sequences are not guessed at.
        let materialized;
        let array = if array.cast::<PyUntypedArray>().is_err() && array.hasattr("__array__")? {
            materialized = py.import("numpy")?.call_method1("asanyarray", (array,))?;
            &materialized
        } else {
            array
        };
        let arr = array.cast::<PyUntypedArray>().map_err(|_| {
            let ty = array
                .get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_default();
            raise(
                py,
                ErrorKind::InvalidArray,
                format!(
                    "a volume is made from a numpy array, not a `{ty}` (numpy.asarray makes one)"
                ),
            )
        })?;
        let shape = arr.shape().to_vec();
        if shape.len() != 3 {
            return Err(raise(
                py,
                ErrorKind::InvalidArray,
                format!(
                    "a volume is a 3-d array; this one has {} dimensions (shape {shape:?})",
                    shape.len()
                ),
            ));
        }
        if shape.contains(&0) {
            return Err(raise(
                py,
                ErrorKind::InvalidArray,
                format!("the array is empty (shape {shape:?})"),
            ));
        }
        let zyx = axes_zyx(py, axes)?;
        let (sp, world_from_voxel) = geometry(py, spacing, origin, direction, affine, space)?;
        let limit = max_mib.saturating_mul(1 << 20);
        let dtype = arr.dtype();
        // A numpy bool may hold any byte (`u8_array.view(bool)`), which a Rust `bool` must not: bools are read
        // as their bytes, non-zero meaning true.
        let is_bool = dtype.is_equiv_to(&numpy::dtype::<bool>(py));
        let bytes;
        let array = if is_bool {
            bytes = array.call_method1("view", ("uint8",))?;
            &bytes
        } else {
            array
        };
        macro_rules! try_types {
            ($($t:ty => $name:literal),*) => {{
                $(
                    if !is_bool && dtype.is_equiv_to(&numpy::dtype::<$t>(py)) {
                        let ro = readonly::<$t>(py, array)?;
                        let view = ro.as_array();
                        let view = if zyx { view.reversed_axes() } else { view };
                        Some((convert(py, view, |v: $t| v, rescale, sp, world_from_voxel, limit)?, $name))
                    } else
                )*
                { None }
            }};
        }
        let bool_volume = if is_bool {
            let ro = readonly::<u8>(py, array)?;
            let view = ro.as_array();
            let view = if zyx { view.reversed_axes() } else { view };
            Some((
                convert(
                    py,
                    view,
                    |v: u8| (v != 0) as u8,
                    rescale,
                    sp,
                    world_from_voxel,
                    limit,
                )?,
                "bool",
            ))
        } else {
            None
        };
        let Some(((vol, non_finite), dtype_name)) = bool_volume.or(try_types!(
            u8 => "u8", i8 => "i8", u16 => "u16", i16 => "i16", u32 => "u32", i32 => "i32",
            u64 => "u64", i64 => "i64", f32 => "f32", f64 => "f64"
        )) else {
            let name = dtype.str().map(|s| s.to_string()).unwrap_or_default();
            return Err(raise(
                py,
                ErrorKind::InvalidArray,
                format!(
                    "dtype {name} is not one a volume is made from ({DTYPES}, in native byte order; \
                     array.astype(...) converts)"
                ),
            ));
        };
        let (lo, hi) = vol.value_range();
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(raise(
                py,
                ErrorKind::InvalidArray,
                "the values span more than a float64 holds (their range overflows); scale them down".into(),
            ));
        }
        let mut report = LoadReport {
            format: "numpy".into(),
            dtype: dtype_name.into(),
            rescale,
            ..Default::default()
        };
        if let Some(w) = non_finite.warning() {
            let category = py
                .import("brickcast._errors")?
                .getattr("BrickcastWarning")?;
            PyErr::warn(
                py,
                &category,
                &std::ffi::CString::new(w.clone()).unwrap_or_default(),
                1,
            )?;
            report.warnings.push(w);
        }
        Ok(Self::new(
            vol,
            report,
            "numpy".into(),
            t.elapsed().as_secs_f64(),
        ))
    }

    /// Voxels along x, y, z.
    #[getter]
    fn dims(&self) -> (usize, usize, usize) {
        let d = self.volume.dims();
        (d[0], d[1], d[2])
    }

    /// Voxel spacing, mm.
    #[getter]
    fn spacing(&self) -> (f64, f64, f64) {
        let s = self.volume.spacing();
        (s[0], s[1], s[2])
    }

    /// The 4 × 4 map from voxel indices to patient coordinates (LPS, mm).
    #[getter]
    fn world_from_voxel<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let m = self.volume.world_from_voxel().m;
        Ok(
            PyArray1::from_vec(py, m.iter().flatten().copied().collect())
                .reshape([4, 4])?
                .into_any(),
        )
    }

    /// `(min, max)` of the data values (HU for CT).
    #[getter]
    fn value_range(&self) -> (f64, f64) {
        self.volume.value_range()
    }

    /// What `brickcast info --json` prints for this scan: format, geometry, values, series, bricks and the
    /// bytes of the acceleration structures.
    #[getter]
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let text = self.info_json(py);
        py.import("json")?.call_method1("loads", (text,))
    }

    /// Renders `request` (a render request's JSON) with this volume's own renderer; see `Renderer.render`
    /// (`brickcast.render` is the public way).
    #[pyo3(name = "_render", signature = (request, dtype = "uint8"))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        request: &str,
        dtype: &str,
    ) -> PyResult<(Bound<'py, PyAny>, String)> {
        let r = py.detach(|| {
            self.renderer.get_or_init(|| {
                brickcast_render::Renderer::with_stats(self.volume.clone(), self.stats())
                    .expect("statistics of the same volume")
            })
        });
        crate::render_frame(py, r, request, dtype)
    }

    /// The voxels in data units: `array[x, y, z]` (`axes="xyz"`, Fortran order) or `array[z, y, x]`
    /// (`"zyx"`, C order), one buffer either way. Integer data (integral slope and intercept) come back in
    /// the narrowest of uint8, int16, uint16, int32 that holds them; others as float32.
    #[pyo3(signature = (axes = "xyz"))]
    fn to_numpy<'py>(&self, py: Python<'py>, axes: &str) -> PyResult<Bound<'py, PyAny>> {
        let zyx = axes_zyx(py, axes)?;
        let e = self.volume.encoding();
        let (lo, hi) = self.volume.value_range();
        let integral = e.slope.fract() == 0.0 && e.intercept.fract() == 0.0;
        let d = self.volume.dims();
        macro_rules! out {
            ($t:ty) => {{
                let v = py.detach(|| voxels(&self.volume, |s| e.to_value(s as f64) as $t));
                PyArray1::from_vec(py, v)
                    .reshape([d[2], d[1], d[0]])?
                    .into_any()
            }};
        }
        let a = if integral && lo >= 0.0 && hi <= u8::MAX as f64 {
            out!(u8)
        } else if integral && lo >= i16::MIN as f64 && hi <= i16::MAX as f64 {
            out!(i16)
        } else if integral && lo >= 0.0 && hi <= u16::MAX as f64 {
            out!(u16)
        } else if integral && lo >= i32::MIN as f64 && hi <= i32::MAX as f64 {
            out!(i32)
        } else {
            out!(f32)
        };
        if zyx {
            Ok(a)
        } else {
            a.call_method0("transpose")
        }
    }

    /// Writes the volume as MetaImage (`.mha`) or NRRD (`.nrrd`) in data units (`brickcast convert`).
    fn save(&self, py: Python<'_>, path: std::path::PathBuf) -> PyResult<()> {
        py.detach(|| brickcast_formats::write(&self.volume, &path))
            .map(|_| ())
            .map_err(|e| errors::format(py, &e))
    }

    fn __repr__(&self) -> String {
        let d = self.volume.dims();
        let s = self.volume.spacing();
        let (lo, hi) = self.volume.value_range();
        let mut out = format!(
            "brickcast.Volume({}: {} x {} x {} voxels of {:.4} x {:.4} x {:.4} mm, {}, values {lo} .. {hi}",
            self.input, d[0], d[1], d[2], s[0], s[1], s[2], self.report.format
        );
        if let Some(m) = &self.volume.metadata.modality {
            out.push_str(&format!(", {m}"));
        }
        if let Some(ts) = &self.report.transfer_syntax {
            out.push_str(&format!(", {}", ts.name));
        }
        out.push_str(&format!(
            ", {} MB bricked)",
            self.volume.storage_bytes() / 1_000_000
        ));
        out
    }
}

/// Every voxel through `f`, x fastest then y then z.
fn voxels<T: Send + Default + Clone>(vol: &Volume, f: impl Fn(u16) -> T + Sync) -> Vec<T> {
    let d = vol.dims();
    let plane = d[0] * d[1];
    let mut out = vec![T::default(); plane * d[2]];
    let b = vol.bricks();
    out.par_chunks_mut(plane).enumerate().for_each(|(z, s)| {
        for (y, row) in s.chunks_exact_mut(d[0]).enumerate() {
            for (x, o) in row.iter_mut().enumerate() {
                *o = f(b.voxel([x, y, z]));
            }
        }
    });
    out
}

/// Reads a scan: anything the command line reads (see the Python docs of `brickcast.load`).
#[pyfunction]
#[pyo3(signature = (path, *, series = None, resample = true, raw_dims = None, raw_type = "u16",
                    raw_endian = "little", spacing = None, max_mib = DEFAULT_MAX_MIB, progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn load(
    py: Python<'_>,
    path: std::path::PathBuf,
    series: Option<usize>,
    resample: bool,
    raw_dims: Option<(usize, usize, usize)>,
    raw_type: &str,
    raw_endian: &str,
    spacing: Option<Vec<f64>>,
    max_mib: u64,
    progress: Option<Py<PyAny>>,
) -> PyResult<PyVolume> {
    let usage = |m: String| raise(py, ErrorKind::InvalidRequest, m);
    let raw = match raw_dims {
        Some((x, y, z)) => {
            if x == 0 || y == 0 || z == 0 {
                return Err(usage(format!("raw_dims ({x}, {y}, {z}) must be positive")));
            }
            let Some(sample) = SampleType::parse(raw_type) else {
                return Err(usage(format!(
                    "raw_type `{raw_type}` is not one of u8, i8, u16, i16, u32, i32, f32, f64"
                )));
            };
            let big_endian = match raw_endian {
                "little" => false,
                "big" => true,
                o => return Err(usage(format!("raw_endian `{o}` is neither little nor big"))),
            };
            Some(RawSpec {
                dims: [x, y, z],
                sample,
                big_endian,
            })
        }
        None => None,
    };
    let spacing = spacing
        .map(|s| spacing3(py, ErrorKind::InvalidRequest, &s))
        .transpose()?;
    let opts = ReadOptions {
        series,
        resample,
        raw,
        spacing,
        limit_bytes: max_mib.saturating_mul(1 << 20),
        data_root: None,
    };
    let input = path.to_string_lossy().into_owned();
    let t = std::time::Instant::now();
    let r = match &progress {
        None => {
            py.detach(|| brickcast_formats::load(&input, &opts, &brickcast_formats::no_progress))
        }
        Some(cb) => {
            // The loader's threads send their progress here; this thread, the caller's, calls the callback
            // in order (at most once per percent), so the callback may use brickcast itself, and Ctrl-C is
            // seen. Its first exception (or the interrupt) is raised once the load has ended.
            let (tx, rx) = std::sync::mpsc::channel::<(u64, u64)>();
            // Only this thread receives; the mutex makes the receiver shareable with `detach`.
            let rx = std::sync::Mutex::new(rx);
            let mut failed: Option<PyErr> = None;
            let r = std::thread::scope(|s| {
                let (input, opts) = (&input, &opts);
                let loader = s.spawn(move || {
                    let send = |done: u64, total: u64| {
                        let _ = tx.send((done, total));
                    };
                    brickcast_formats::load(input, opts, &send)
                });
                let mut last = None;
                loop {
                    let msg = py.detach(|| {
                        rx.lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .recv_timeout(std::time::Duration::from_millis(100))
                    });
                    match msg {
                        Ok((done, total)) => {
                            let pct = done.saturating_mul(100).checked_div(total).unwrap_or(100);
                            if failed.is_none() && last.is_none_or(|l| pct > l) {
                                last = Some(pct);
                                if let Err(e) = cb.call1(py, (done, total)) {
                                    failed = Some(e);
                                }
                            }
                        }
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
                    }
                    if failed.is_none() {
                        failed = py.check_signals().err();
                    }
                }
                py.detach(|| loader.join())
            });
            if let Some(e) = failed {
                return Err(e);
            }
            match r {
                Ok(r) => r,
                Err(p) => std::panic::resume_unwind(p),
            }
        }
    };
    let load_s = t.elapsed().as_secs_f64();
    let (vol, rep) = r.map_err(|e| errors::format(py, &e))?;
    if !rep.warnings.is_empty() {
        let category = py
            .import("brickcast._errors")?
            .getattr("BrickcastWarning")?;
        for w in &rep.warnings {
            PyErr::warn(
                py,
                &category,
                &std::ffi::CString::new(w.clone()).unwrap_or_default(),
                1,
            )?;
        }
    }
    Ok(PyVolume::new(vol, rep, input, load_s))
}
