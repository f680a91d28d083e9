//! Writers: a volume as MetaImage (`.mha`, one file) or NRRD (`.nrrd`, attached), for other tools (VTK, ITK,
//! 3D Slicer) to read. Values are written in data units (HU for CT): `int16` when they are whole numbers
//! that fit, `uint16` likewise, `float32` otherwise. Geometry: spacing, origin and direction cosines from
//! `world_from_voxel`, in LPS.

use crate::FormatError;
use brickcast_volume::Volume;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The element type written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WriteType {
    /// Signed 16-bit.
    I16,
    /// Unsigned 16-bit.
    U16,
    /// 32-bit float.
    F32,
}

/// The narrowest type that holds every data value of `volume` exactly.
pub fn write_type(volume: &Volume) -> WriteType {
    let e = volume.encoding();
    let (lo, hi) = volume.value_range();
    let whole = e.slope.fract() == 0.0 && e.intercept.fract() == 0.0;
    if whole && lo >= i16::MIN as f64 && hi <= i16::MAX as f64 {
        WriteType::I16
    } else if whole && lo >= 0.0 && hi <= u16::MAX as f64 {
        WriteType::U16
    } else {
        WriteType::F32
    }
}

/// Direction cosines (columns) of the voxel axes.
fn directions(volume: &Volume) -> [[f64; 3]; 3] {
    let lin = volume.world_from_voxel().linear();
    [0, 1, 2].map(|j| {
        let c = lin.col(j);
        let n = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        c.map(|v| v / n)
    })
}

/// Streams the voxels slice by slice, x fastest, little-endian.
fn write_voxels(volume: &Volume, ty: WriteType, w: &mut impl Write) -> std::io::Result<()> {
    let d = volume.dims();
    let e = volume.encoding();
    let b = volume.bricks();
    let size = if ty == WriteType::F32 { 4 } else { 2 };
    let mut row = vec![0u8; d[0] * size];
    for z in 0..d[2] {
        for y in 0..d[1] {
            for x in 0..d[0] {
                let s = b.voxel([x, y, z]);
                let v = e.to_value(s as f64);
                let o = &mut row[x * size..(x + 1) * size];
                match ty {
                    WriteType::I16 => o.copy_from_slice(&(v as i16).to_le_bytes()),
                    WriteType::U16 => o.copy_from_slice(&(v as u16).to_le_bytes()),
                    WriteType::F32 => o.copy_from_slice(&(v as f32).to_le_bytes()),
                }
            }
            w.write_all(&row)?;
        }
    }
    Ok(())
}

fn nums(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Writes `volume` to `path` as MetaImage (`.mha`/`.mhd` names both give one `.mha`-style file) or NRRD
/// (`.nrrd`), chosen by the extension.
pub fn write(volume: &Volume, path: &Path) -> Result<WriteType, FormatError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    let nrrd = if name.ends_with(".nrrd") {
        true
    } else if name.ends_with(".mha") {
        false
    } else {
        return Err(FormatError::field(
            path,
            "file name",
            "the output must end in .mha or .nrrd",
        ));
    };
    let ty = write_type(volume);
    let f = std::fs::File::create(path).map_err(|e| FormatError::io(path, e))?;
    let mut w = BufWriter::with_capacity(1 << 20, f);
    let d = volume.dims();
    let s = volume.spacing();
    let o = volume.world_from_voxel().translation();
    let dir = directions(volume);
    let head = if nrrd {
        let t = match ty {
            WriteType::I16 => "short",
            WriteType::U16 => "unsigned short",
            WriteType::F32 => "float",
        };
        let vecs = [0, 1, 2]
            .map(|j| {
                let c = dir[j].map(|v| v * s[j]);
                format!("({},{},{})", c[0], c[1], c[2])
            })
            .join(" ");
        format!(
            "NRRD0004\n# written by brickcast\ntype: {t}\ndimension: 3\nspace: left-posterior-superior\n\
             sizes: {} {} {}\nspace directions: {vecs}\nkinds: domain domain domain\nendian: little\n\
             encoding: raw\nspace origin: ({},{},{})\n\n",
            d[0], d[1], d[2], o[0], o[1], o[2]
        )
    } else {
        let t = match ty {
            WriteType::I16 => "MET_SHORT",
            WriteType::U16 => "MET_USHORT",
            WriteType::F32 => "MET_FLOAT",
        };
        // MetaImage stores the direction cosines column by column.
        let m: Vec<f64> = dir.iter().flatten().copied().collect();
        format!(
            "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
             CompressedData = False\nTransformMatrix = {}\nOffset = {}\nCenterOfRotation = 0 0 0\n\
             AnatomicalOrientation = RAI\nElementSpacing = {}\nDimSize = {} {} {}\nElementType = {t}\n\
             ElementDataFile = LOCAL\n",
            nums(&m),
            nums(&o),
            nums(&s),
            d[0],
            d[1],
            d[2]
        )
    };
    let io = |e| FormatError::io(path, e);
    w.write_all(head.as_bytes()).map_err(io)?;
    write_voxels(volume, ty, &mut w).map_err(io)?;
    w.flush().map_err(io)?;
    Ok(ty)
}
