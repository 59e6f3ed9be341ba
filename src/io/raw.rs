//! Headerless raw volumes, described on the command line.

use std::path::Path;

use crate::error::{Error, Result};
use crate::volume::{checked_voxel_count, Geometry, Samples, ScalarType, Volume};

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
    let count = checked_voxel_count(spec.dims).map_err(|e| Error::format(path, e.to_string()))?;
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
    let bytes = super::read_file(path)?;
    let samples = Samples::from_bytes(spec.scalar_type, &bytes, spec.big_endian)
        .map_err(|e| Error::format(path, e.to_string()))?;
    let geometry = Geometry {
        spacing: spec.spacing,
        ..Geometry::default()
    };
    Volume::new(spec.dims, samples, geometry).map_err(|e| Error::format(path, e.to_string()))
}
