//! `TransferFunction`: the renderer's transfer function ([`brickcast_render::TransferFunction`]) for Python.

use crate::errors::{raise, ErrorKind};
use brickcast_render::tf::{Shading, TfError, Units};
use brickcast_render::TransferFunction;
use pyo3::prelude::*;

/// A transfer function: piecewise-linear opacity and colour over data values (or fractions of the value
/// range), with Blinn–Phong shading coefficients. Immutable; `with_shading` gives a changed copy.
#[pyclass(module = "brickcast._native", name = "TransferFunction", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct PyTransferFunction {
    pub tf: TransferFunction,
}

fn tf_error(py: Python<'_>, e: &TfError) -> PyErr {
    raise(py, ErrorKind::InvalidRequest, crate::errors::chain(e))
}

fn units(py: Python<'_>, u: &str) -> PyResult<Units> {
    match u {
        "data" => Ok(Units::Data),
        "fraction" => Ok(Units::Fraction),
        o => Err(raise(
            py,
            ErrorKind::InvalidRequest,
            format!("units `{o}` are neither \"data\" nor \"fraction\""),
        )),
    }
}

#[pymethods]
impl PyTransferFunction {
    /// A transfer function from `points` (`(value, opacity)` pairs) and `colors` (`(value, r, g, b)`,
    /// components 0..1; default white), in `units` `"data"` (HU for CT) or `"fraction"` of the value range.
    #[new]
    /// `gradient_opacity`: `(gradient magnitude in data units per mm, factor 0..1)` points multiplying the
    /// opacity (VTK's gradient opacity); `min_gradient`: the magnitude below which shading fades out.
    #[pyo3(signature = (points, colors = None, *, units = "data", name = "custom", ambient = None,
                        diffuse = None, specular = None, specular_power = None, gradient_opacity = None,
                        min_gradient = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        points: Vec<(f64, f64)>,
        colors: Option<Vec<(f64, f64, f64, f64)>>,
        units: &str,
        name: &str,
        ambient: Option<f32>,
        diffuse: Option<f32>,
        specular: Option<f32>,
        specular_power: Option<f32>,
        gradient_opacity: Option<Vec<(f64, f64)>>,
        min_gradient: Option<f32>,
    ) -> PyResult<Self> {
        let first = points.first().map_or(0.0, |p| p.0);
        let tf = TransferFunction {
            name: name.into(),
            units: self::units(py, units)?,
            opacity: points.iter().map(|&(x, a)| [x, a]).collect(),
            color: colors
                .map(|c| c.iter().map(|&(x, r, g, b)| [x, r, g, b]).collect())
                .unwrap_or_else(|| vec![[first, 1.0, 1.0, 1.0]]),
            shading: Shading::default(),
            gradient_opacity: Vec::new(),
        };
        Self { tf }
            .with_shading(py, ambient, diffuse, specular, specular_power)?
            .with_gradient_opacity(py, gradient_opacity, min_gradient)
    }

    /// A copy with another gradient opacity (`(magnitude, factor)` points, `[]` for none) and/or
    /// `min_gradient` (data units per mm).
    #[pyo3(signature = (points = None, min_gradient = None))]
    fn with_gradient_opacity(
        &self,
        py: Python<'_>,
        points: Option<Vec<(f64, f64)>>,
        min_gradient: Option<f32>,
    ) -> PyResult<Self> {
        let mut tf = self.tf.clone();
        if let Some(p) = points {
            tf.gradient_opacity = p.iter().map(|&(g, f)| [g, f]).collect();
        }
        if let Some(m) = min_gradient {
            tf.shading.min_gradient = m;
        }
        tf.validate().map_err(|e| tf_error(py, &e))?;
        Ok(Self { tf })
    }

    /// The gradient magnitude (data units per mm) below which shading fades to unshaded.
    #[getter]
    fn min_gradient(&self) -> f32 {
        self.tf.shading.min_gradient
    }

    /// The gradient opacity points, `(magnitude in data units per mm, factor)`; empty for none.
    #[getter]
    fn gradient_opacity(&self) -> Vec<(f64, f64)> {
        self.tf
            .gradient_opacity
            .iter()
            .map(|p| (p[0], p[1]))
            .collect()
    }

    /// A built-in transfer function (`brickcast.presets()` lists them).
    #[staticmethod]
    fn preset(py: Python<'_>, name: &str) -> PyResult<Self> {
        TransferFunction::preset(name)
            .map(|tf| Self { tf })
            .map_err(|e| tf_error(py, &e))
    }

    /// A transfer function from its JSON (the format `brickcast tf` prints and `--tf FILE` reads).
    #[staticmethod]
    fn from_json(py: Python<'_>, text: &str) -> PyResult<Self> {
        TransferFunction::from_json(text)
            .map(|tf| Self { tf })
            .map_err(|e| tf_error(py, &e))
    }

    /// The JSON of this transfer function.
    fn to_json(&self) -> String {
        self.tf.to_json()
    }

    /// A copy with the shading coefficients given changed (PyVista's names: `ambient`, `diffuse`,
    /// `specular`, `specular_power`).
    #[pyo3(signature = (ambient = None, diffuse = None, specular = None, specular_power = None))]
    fn with_shading(
        &self,
        py: Python<'_>,
        ambient: Option<f32>,
        diffuse: Option<f32>,
        specular: Option<f32>,
        specular_power: Option<f32>,
    ) -> PyResult<Self> {
        let mut tf = self.tf.clone();
        let s = &mut tf.shading;
        for (dst, v) in [
            (&mut s.ambient, ambient),
            (&mut s.diffuse, diffuse),
            (&mut s.specular, specular),
            (&mut s.shininess, specular_power),
        ] {
            if let Some(v) = v {
                *dst = v;
            }
        }
        tf.validate().map_err(|e| tf_error(py, &e))?;
        Ok(Self { tf })
    }

    /// The name shown to users.
    #[getter]
    fn name(&self) -> String {
        self.tf.name.clone()
    }

    /// `"data"` or `"fraction"`.
    #[getter]
    fn units(&self) -> &'static str {
        match self.tf.units {
            Units::Data => "data",
            Units::Fraction => "fraction",
        }
    }

    /// The opacity points, `(value, opacity)`.
    #[getter]
    fn points(&self) -> Vec<(f64, f64)> {
        self.tf.opacity.iter().map(|p| (p[0], p[1])).collect()
    }

    /// The colour points, `(value, r, g, b)`.
    #[getter]
    fn colors(&self) -> Vec<(f64, f64, f64, f64)> {
        self.tf
            .color
            .iter()
            .map(|p| (p[0], p[1], p[2], p[3]))
            .collect()
    }

    /// The shading coefficients: `ambient`, `diffuse`, `specular`, `specular_power`.
    #[getter]
    fn shading(&self) -> std::collections::BTreeMap<&'static str, f32> {
        let s = self.tf.shading;
        [
            ("ambient", s.ambient),
            ("diffuse", s.diffuse),
            ("specular", s.specular),
            ("specular_power", s.shininess),
        ]
        .into_iter()
        .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "TransferFunction({:?}, {} opacity points, {} colour points, units={:?})",
            self.tf.name,
            self.tf.opacity.len(),
            self.tf.color.len(),
            self.units()
        )
    }
}
