//! Reading a box of a volume from its file without reading the rest: for bricked runs of
//! volumes larger than memory, and past [`crate::volume::MAX_VOXELS`].
//!
//! A [`RawLayout`] is what a header says about uncompressed samples: which file holds them,
//! where voxel (0, 0, 0) of the chosen frame starts, the sizes, sample type, byte order, any
//! NIfTI scaling and the geometry. [`open`] gives one for NRRD (raw encoding, attached or
//! detached), NIfTI (`.nii`, `.hdr`/`.img`), MetaImage (`LOCAL` or a detached data file) and
//! headerless raw files, with every check the whole-file reader makes of the header and of the
//! file's length; compressed or ASCII data, line skips and DICOM series have none (they are read
//! whole). [`RawLayout::read_box`] then reads the rows of one box with positioned reads and
//! decodes them exactly as the whole-file reader decodes the volume.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::{Geometry, Samples, ScalarType, Volume};

/// Where a volume's uncompressed samples lie in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct RawLayout {
    /// The file the volume was opened as (named in errors).
    pub path: PathBuf,
    /// The file holding the samples: `path` itself, or a detached data file.
    pub data: PathBuf,
    /// The byte offset in `data` of voxel (0, 0, 0) of the chosen frame.
    pub start: u64,
    pub dims: [usize; 3],
    /// The samples as stored.
    pub stored: ScalarType,
    pub big_endian: bool,
    /// NIfTI's `scl_slope · x + scl_inter`, applied as the whole-file reader applies it (the
    /// samples become f64).
    pub scaling: Option<(f64, f64)>,
    pub geometry: Geometry,
}

impl RawLayout {
    /// Voxels in the grid.
    pub fn voxels(&self) -> usize {
        self.dims.iter().product()
    }

    /// The sample type a box is read as (f64 when scaled).
    pub fn sample_type(&self) -> ScalarType {
        if self.scaling.is_some() {
            ScalarType::F64
        } else {
            self.stored
        }
    }

    /// Every file the layout reads: what an output must not overwrite.
    pub fn sources(&self) -> Vec<PathBuf> {
        let mut files = vec![self.path.clone()];
        if self.data != self.path {
            files.push(self.data.clone());
        }
        files
    }

    /// The voxels inside `bounds` (inclusive, in the grid's indices) as a volume of their own,
    /// with the same spacing and axes and its origin at the box's first voxel: what
    /// [`crate::grid::sub_volume`] gives of the whole volume, read from the file.
    pub fn read_box(&self, bounds: crate::grid::Bounds) -> Result<Volume> {
        let dims = self.dims;
        if (0..3).any(|a| bounds[a][0] > bounds[a][1] || bounds[a][1] >= dims[a]) {
            return Err(Error::InvalidParameter(format!(
                "box {bounds:?} is not inside a grid of {dims:?}"
            )));
        }
        let box_dims = bounds.map(|[lo, hi]| hi + 1 - lo);
        crate::volume::checked_voxel_count(box_dims)
            .map_err(|e| Error::format(&self.path, format!("a brick of {e}")))?;
        let size = self.stored.size() as u64;
        let [[x0, _], [y0, y1], [z0, z1]] = bounds;
        let file = File::open(&self.data).map_err(|e| super::input_error(&self.data, e))?;
        let mut bytes = vec![0u8; box_dims.iter().product::<usize>() * size as usize];
        // Rows of the box that lie one after another in the file are read in one go: a whole
        // plane when the box spans x and y, else runs of whole rows, else one row at a time.
        let row = box_dims[0] * size as usize;
        let rows_at_once = if box_dims[0] == dims[0] {
            box_dims[1]
        } else {
            1
        };
        let mut chunks = bytes.chunks_exact_mut(row * rows_at_once);
        for z in z0..=z1 {
            for y in (y0..=y1).step_by(rows_at_once) {
                let voxel = ((z as u64 * dims[1] as u64) + y as u64) * dims[0] as u64 + x0 as u64;
                let chunk = chunks.next().expect("a chunk per run of rows");
                read_exact_at(&file, chunk, self.start + voxel * size).map_err(|e| {
                    Error::format(
                        &self.data,
                        format!("cannot read voxels of row y = {y}, z = {z}: {e}"),
                    )
                })?;
            }
        }
        let mut samples = Samples::from_bytes(self.stored, &bytes, self.big_endian)
            .map_err(|e| Error::format(&self.path, e.to_string()))?;
        if let Some((slope, inter)) = self.scaling {
            samples = Samples::F64(samples.to_f64().iter().map(|v| v * slope + inter).collect());
        }
        let geometry = crate::grid::shifted(&self.geometry, bounds.map(|[lo, _]| lo));
        Volume::new(box_dims, samples, geometry)
            .map_err(|e| Error::format(&self.path, e.to_string()))
    }
}

#[cfg(unix)]
fn read_exact_at(file: &File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, at)
}

#[cfg(not(unix))]
fn read_exact_at(mut file: &File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    file.seek(SeekFrom::Start(at))?;
    file.read_exact(buf)
}

/// The layout of the volume at `path`, with the choices in `options`, when its samples lie
/// uncompressed in a file; None when they do not (compressed or ASCII data, a line skip, a DICOM
/// series: read those whole). A header the whole-file reader would refuse is refused with its
/// error; a grid may have up to [`crate::volume::MAX_BRICKED_VOXELS`] voxels.
pub fn open(path: &Path, options: &super::ReadOptions) -> Result<Option<RawLayout>> {
    match super::Format::detect(path)? {
        super::Format::Nrrd if options.frame.is_none() && options.series.is_none() => {
            super::nrrd::layout(path)
        }
        super::Format::Nifti if options.series.is_none() => super::nifti::layout(path, options),
        super::Format::MetaImage if options.series.is_none() => {
            super::metaimage::layout(path, options)
        }
        // A choice that does not apply, or a DICOM series: the whole-file reader says so.
        _ => Ok(None),
    }
}
