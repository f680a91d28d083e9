//! The immutable volume of brickcast: voxels stored as `u16` in 32³ bricks, with spacing, orientation and
//! the encoding that maps stored values to data units (Hounsfield units for CT).
//!
//! # Layout
//! Bricks of [`BRICK`]³ voxels are stored contiguously, voxels inside a brick in x-fastest order and bricks in the
//! volume in x-fastest order. Edge bricks are padded to full size by replicating the border voxel. There are no
//! aprons: a sample whose stencil crosses a brick face is fetched from the neighbour brick through per-axis offset
//! tables ([`Addressing`]), so the volume costs exactly its voxels plus padding.
#![deny(unsafe_code)]
#![warn(missing_docs)]
// Loops over the three axes index several arrays at once; an index reads best there.
#![allow(clippy::needless_range_loop)]

mod access;
mod addressing;
mod bricked;
mod encoding;
mod geometry;
mod memory;

pub use access::{BrickAccess, BrickWindow, WINDOW_EDGE};
pub use addressing::Addressing;
pub use bricked::{BrickedVolume, BrickedVolumeBuilder, SliceWriter};
pub use encoding::ValueEncoding;
pub use geometry::{Mat3, Mat4};

/// Edge length of a brick, in voxels.
pub const BRICK: usize = 32;
/// log2 of [`BRICK`].
pub const BRICK_SHIFT: usize = 5;
/// Voxels in one brick.
pub const BRICK_VOXELS: usize = BRICK * BRICK * BRICK;

/// Errors raised when a volume cannot be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VolumeError {
    /// A dimension is zero or the total size overflows.
    #[error("invalid volume dimensions {dims:?}: {reason}")]
    InvalidDims {
        /// The dimensions asked for, in voxels.
        dims: [u64; 3],
        /// Why they are rejected.
        reason: &'static str,
    },
    /// The storage would exceed the allocation limit.
    #[error("volume of {dims:?} voxels needs {bytes} bytes of storage, over the allocation limit of {limit} bytes")]
    TooLarge {
        /// The dimensions asked for, in voxels.
        dims: [u64; 3],
        /// Bytes the bricked storage needs.
        bytes: u64,
        /// The allocation limit in force, in bytes.
        limit: u64,
    },
    /// The OS refused the storage's memory.
    #[error("cannot allocate {bytes} bytes of storage for a volume of {dims:?} voxels: {source}")]
    OutOfMemory {
        /// The dimensions asked for, in voxels.
        dims: [u64; 3],
        /// Bytes the bricked storage needs.
        bytes: u64,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Spacing must be finite and positive.
    #[error("invalid voxel spacing {spacing:?} mm: each must be finite and > 0")]
    InvalidSpacing {
        /// The spacing given, in mm.
        spacing: [f64; 3],
    },
    /// The orientation matrix is singular or not finite.
    #[error("world_from_voxel is singular or not finite: {matrix:?}")]
    InvalidOrientation {
        /// The matrix given.
        matrix: Box<[[f64; 4]; 4]>,
    },
}

/// Free-form metadata carried along with a volume (shown by `info`).
#[derive(Clone, Debug, Default)]
pub struct Metadata {
    /// Modality as the file states it (`CT`, `MR`, ...), if any.
    pub modality: Option<String>,
    /// Series or file description, if any.
    pub description: Option<String>,
}

/// An immutable scan: dimensions, geometry, encoding and bricked voxels.
///
/// # Invariants
/// - `dims` are all ≥ 1 and the storage holds `ceil(dims / 32)` bricks per axis.
/// - `spacing` is finite and positive, `world_from_voxel` is invertible.
/// - `data value = stored * encoding.slope + encoding.intercept`.
#[derive(Debug)]
pub struct Volume {
    bricks: BrickedVolume,
    spacing: [f64; 3],
    world_from_voxel: Mat4,
    encoding: ValueEncoding,
    /// What the file said about the scan.
    pub metadata: Metadata,
}

impl Volume {
    /// Assembles a volume from its bricked voxels and geometry.
    pub fn new(
        bricks: BrickedVolume,
        spacing: [f64; 3],
        world_from_voxel: Mat4,
        encoding: ValueEncoding,
    ) -> Result<Self, VolumeError> {
        if spacing.iter().any(|s| !s.is_finite() || *s <= 0.0) {
            return Err(VolumeError::InvalidSpacing { spacing });
        }
        if world_from_voxel.inverse().is_none() {
            return Err(VolumeError::InvalidOrientation {
                matrix: Box::new(world_from_voxel.m),
            });
        }
        Ok(Self {
            bricks,
            spacing,
            world_from_voxel,
            encoding,
            metadata: Metadata::default(),
        })
    }

    /// Dimensions in voxels.
    pub fn dims(&self) -> [usize; 3] {
        self.bricks.dims()
    }
    /// Voxel spacing in mm.
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    /// The affine map from voxel indices to patient coordinates (LPS, mm).
    pub fn world_from_voxel(&self) -> &Mat4 {
        &self.world_from_voxel
    }
    /// How stored values map to data units.
    pub fn encoding(&self) -> ValueEncoding {
        self.encoding
    }
    /// The bricked voxels.
    pub fn bricks(&self) -> &BrickedVolume {
        &self.bricks
    }
    /// Range of stored values over all voxels (padding excluded), computed at build time.
    pub fn stored_range(&self) -> (u16, u16) {
        self.bricks.stored_range()
    }
    /// Range of data values (e.g. HU) over all voxels.
    pub fn value_range(&self) -> (f64, f64) {
        let (lo, hi) = self.stored_range();
        (
            self.encoding.to_value(lo as f64),
            self.encoding.to_value(hi as f64),
        )
    }
    /// Bytes of the voxels themselves, `nx·ny·nz·2`.
    pub fn voxel_bytes(&self) -> u64 {
        let d = self.dims();
        (d[0] * d[1] * d[2] * 2) as u64
    }
    /// Bytes of the bricked storage, padding included: what the volume occupies in memory.
    pub fn storage_bytes(&self) -> u64 {
        self.bricks.storage_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn volume_rejects_bad_spacing() {
        let b = BrickedVolumeBuilder::new([2, 2, 2], u64::MAX)
            .unwrap()
            .finish();
        let e = Volume::new(
            b,
            [1.0, 0.0, 1.0],
            Mat4::identity(),
            ValueEncoding::identity(),
        );
        assert!(matches!(e, Err(VolumeError::InvalidSpacing { .. })));
    }
}
