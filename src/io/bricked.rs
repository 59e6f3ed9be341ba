//! Writing a light volume a brick at a time, for bricked runs whose output does not fit in
//! memory.
//!
//! The values go, as each brick's core is computed, into an unnamed temporary file in the
//! output's folder (created exclusively; it has no name, so it vanishes with the process, however
//! that ends). [`BrickedOutput::finish`] then writes the output from it through the same writers
//! and the same atomic publish as [`super::write`]: a run that fails or is interrupted leaves no
//! output and no temporary file behind, and a finished one is byte-identical to what `write`
//! gives of the same values.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::grid::Bounds;
use crate::volume::{Geometry, ScalarType};

/// A light volume being written brick by brick.
#[derive(Debug)]
pub struct BrickedOutput {
    path: PathBuf,
    gzip: bool,
    dims: [usize; 3],
    geometry: Geometry,
    values: File,
    written: u64,
}

impl BrickedOutput {
    /// Checks `path` as [`super::check_output`] does (format, sizes, geometry, a writable
    /// folder), for a grid of up to [`crate::volume::MAX_BRICKED_VOXELS`] voxels, and makes the
    /// temporary file of its values.
    pub fn create(
        path: &Path,
        dims: [usize; 3],
        geometry: &Geometry,
        gzip: bool,
    ) -> Result<BrickedOutput> {
        let voxels =
            crate::volume::checked_voxel_count_within(dims, crate::volume::MAX_BRICKED_VOXELS)
                .map_err(|e| Error::format(path, format!("not written: {e}")))?;
        super::check_output(path, dims, geometry, gzip)?;
        let (dir, _) = crate::files::split(path)?;
        let values = tempfile::tempfile_in(dir).map_err(|e| Error::io(path, e))?;
        values
            .set_len(voxels as u64 * 4)
            .map_err(|e| Error::io(path, e))?;
        Ok(BrickedOutput {
            path: path.to_path_buf(),
            gzip,
            dims,
            geometry: geometry.clone(),
            values,
            written: 0,
        })
    }

    /// Writes the values of the box `bounds` (inclusive, in the grid's indices; x fastest).
    pub fn write_box(&mut self, values: &[f32], bounds: Bounds) -> Result<()> {
        let dims = self.dims;
        let box_dims = bounds.map(|[lo, hi]| hi.wrapping_add(1).wrapping_sub(lo));
        let fits = (0..3).all(|a| bounds[a][0] <= bounds[a][1] && bounds[a][1] < dims[a]);
        if !fits || values.len() != box_dims.iter().product::<usize>() {
            return Err(Error::InvalidParameter(format!(
                "{} values for box {bounds:?} of a grid of {dims:?}",
                values.len()
            )));
        }
        let [[x0, _], [y0, y1], [z0, z1]] = bounds;
        let mut rows = values.chunks_exact(box_dims[0]);
        let mut bytes = Vec::with_capacity(box_dims[0] * 4);
        for z in z0..=z1 {
            for y in y0..=y1 {
                let row = rows.next().expect("a row per box row");
                bytes.clear();
                bytes.extend(row.iter().flat_map(|v| v.to_le_bytes()));
                let voxel = (z as u64 * dims[1] as u64 + y as u64) * dims[0] as u64 + x0 as u64;
                write_all_at(&self.values, &bytes, voxel * 4)
                    .map_err(|e| Error::io(&self.path, e))?;
            }
        }
        self.written += values.len() as u64;
        Ok(())
    }

    /// Writes the output (see the module docs), once every voxel has been written.
    pub fn finish(self) -> Result<()> {
        let voxels = self.dims.iter().map(|&n| n as u64).product::<u64>();
        if self.written != voxels {
            return Err(Error::InvalidParameter(format!(
                "{}: {} of {voxels} voxels were written",
                self.path.display(),
                self.written
            )));
        }
        super::write_payload(
            &self.path,
            self.dims,
            &self.geometry,
            ScalarType::F32,
            &crate::files::Payload::File(&self.values, voxels * 4),
            self.gzip,
        )
    }
}

#[cfg(unix)]
fn write_all_at(file: &File, bytes: &[u8], at: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::write_all_at(file, bytes, at)
}

#[cfg(not(unix))]
fn write_all_at(mut file: &File, bytes: &[u8], at: u64) -> std::io::Result<()> {
    use std::io::{Seek, SeekFrom, Write};
    file.seek(SeekFrom::Start(at))?;
    file.write_all(bytes)
}
