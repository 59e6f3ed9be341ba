//! Headerless raw volumes, described on the command line.

use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::{
    checked_voxel_count_within, Geometry, Samples, ScalarType, Volume, MAX_VOXELS,
};

/// What a raw file cannot say about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct RawSpec {
    pub dims: [usize; 3],
    pub scalar_type: ScalarType,
    pub spacing: [f64; 3],
    pub big_endian: bool,
}

/// Reads a raw file whose length must be exactly sizes × sample size.
pub fn read(path: &Path, spec: &RawSpec) -> Result<Volume> {
    check(path, spec, MAX_VOXELS)?;
    let bytes = super::read_file(path)?;
    let samples = Samples::from_bytes(spec.scalar_type, &bytes, spec.big_endian)
        .map_err(|e| Error::format(path, e.to_string()))?;
    Volume::new(spec.dims, samples, geometry(spec)).map_err(|e| Error::format(path, e.to_string()))
}

/// The layout of a raw file (see [`crate::io::layout`]): its samples from byte 0, after the
/// checks [`read`] makes, for a grid of up to [`crate::volume::MAX_BRICKED_VOXELS`] voxels.
pub fn layout(path: &Path, spec: &RawSpec) -> Result<super::layout::RawLayout> {
    check(path, spec, crate::volume::MAX_BRICKED_VOXELS)?;
    Ok(super::layout::RawLayout {
        path: path.to_path_buf(),
        data: path.to_path_buf(),
        start: 0,
        dims: spec.dims,
        stored: spec.scalar_type,
        big_endian: spec.big_endian,
        scaling: None,
        geometry: geometry(spec),
    })
}

fn geometry(spec: &RawSpec) -> Geometry {
    Geometry {
        spacing: spec.spacing,
        ..Geometry::default()
    }
}

/// Refuses a grid over `limit` voxels, and a file whose length is not its sizes × sample size.
fn check(path: &Path, spec: &RawSpec, limit: usize) -> Result<()> {
    super::regular(path)?;
    let count = checked_voxel_count_within(spec.dims, limit)
        .map_err(|e| Error::format(path, e.to_string()))?;
    let needed = count * spec.scalar_type.size();
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if len != needed as u64 {
        return Err(Error::format(
            path,
            format!(
                "holds {len} bytes, but {}×{}×{} {} samples need {needed}",
                spec.dims[0],
                spec.dims[1],
                spec.dims[2],
                spec.scalar_type.name()
            ),
        ));
    }
    Ok(())
}
