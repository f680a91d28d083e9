//! Rust errors as the exception classes of `brickcast._errors`, with the whole error chain as the message.

use pyo3::prelude::*;

/// Which exception class an error becomes.
#[derive(Clone, Copy, Debug)]
pub enum ErrorKind {
    /// `brickcast.Error`: anything else (a frame that could not be rendered).
    Error,
    /// `brickcast.ReadError` (an `OSError`): a scan could not be read.
    Read,
    /// `brickcast.ResourceError` (an `OSError`): the system refused (a port, a thread pool).
    Os,
    /// `brickcast.InvalidRequest` (a `ValueError`): a setting or transfer function is refused.
    InvalidRequest,
    /// `brickcast.InvalidArray` (a `ValueError`): an array or its geometry is refused.
    InvalidArray,
}

impl ErrorKind {
    fn class(self) -> &'static str {
        match self {
            Self::Error => "Error",
            Self::Read => "ReadError",
            Self::Os => "ResourceError",
            Self::InvalidRequest => "InvalidRequest",
            Self::InvalidArray => "InvalidArray",
        }
    }
}

/// The exception of `kind` with `message`.
pub fn raise(py: Python<'_>, kind: ErrorKind, message: String) -> PyErr {
    let made = py
        .import("brickcast._errors")
        .and_then(|m| m.getattr(kind.class()))
        .and_then(|c| c.call1((message,)));
    match made {
        Ok(e) => PyErr::from_value(e),
        // The Python layer is missing (the native module imported on its own): the import error says so.
        Err(e) => e,
    }
}

pub use brickcast_formats::error_chain as chain;

/// A refused render request.
pub fn request(py: Python<'_>, e: &brickcast_render::RequestError) -> PyErr {
    raise(py, ErrorKind::InvalidRequest, chain(e))
}

/// A frame that could not be rendered.
pub fn render(py: Python<'_>, e: &brickcast_render::RenderError) -> PyErr {
    let kind = match e {
        brickcast_render::RenderError::Request(_) | brickcast_render::RenderError::NoLabels => {
            ErrorKind::InvalidRequest
        }
        brickcast_render::RenderError::Threads { .. } => ErrorKind::Os,
        _ => ErrorKind::Error,
    };
    raise(py, kind, chain(e))
}

/// A scan that could not be read.
pub fn format(py: Python<'_>, e: &brickcast_formats::FormatError) -> PyErr {
    raise(py, ErrorKind::Read, e.chain())
}
