//! Scalar volumes: sizes, sample type, and the geometry that places the grid in the world.
//!
//! All computation happens in the grid's own frame (SPEC "Grid"): voxel (i, j, k) sits at
//! (i·sx, j·sy, k·sz). Origin and axis directions are only carried through to the output so that
//! viewers open the light volume aligned with its input.

use crate::error::{Error, Result};

/// The largest volume accepted, in voxels (1024³). A header claiming more is refused before
/// anything is allocated; the engine needs about 40 bytes of working memory per voxel.
pub const MAX_VOXELS: usize = 1 << 30;

/// The largest grid a bricked run from a file accepts, in voxels (2⁴⁰, 16384³ or 10 000³ with
/// room to spare): only one brick at a time is held, and each brick stays under [`MAX_VOXELS`].
/// The line tables index voxels with 32-bit steps, so no axis may exceed [`MAX_AXIS`] either.
pub const MAX_BRICKED_VOXELS: usize = 1 << 40;

/// The longest axis a bricked run accepts.
pub const MAX_AXIS: usize = 1 << 24;

/// The sample types a volume may hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScalarType {
    U8,
    I8,
    U16,
    I16,
    U32,
    I32,
    F32,
    F64,
}

impl ScalarType {
    /// Bytes per sample.
    pub fn size(self) -> usize {
        match self {
            ScalarType::U8 | ScalarType::I8 => 1,
            ScalarType::U16 | ScalarType::I16 => 2,
            ScalarType::U32 | ScalarType::I32 | ScalarType::F32 => 4,
            ScalarType::F64 => 8,
        }
    }

    /// The short name used on the command line (`u8`, `i16`, `f32`, …).
    pub fn name(self) -> &'static str {
        match self {
            ScalarType::U8 => "u8",
            ScalarType::I8 => "i8",
            ScalarType::U16 => "u16",
            ScalarType::I16 => "i16",
            ScalarType::U32 => "u32",
            ScalarType::I32 => "i32",
            ScalarType::F32 => "f32",
            ScalarType::F64 => "f64",
        }
    }

    /// Parses a short name as written by [`ScalarType::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "u8" => ScalarType::U8,
            "i8" => ScalarType::I8,
            "u16" => ScalarType::U16,
            "i16" => ScalarType::I16,
            "u32" => ScalarType::U32,
            "i32" => ScalarType::I32,
            "f32" => ScalarType::F32,
            "f64" => ScalarType::F64,
            _ => return None,
        })
    }
}

/// Sample storage, x fastest, then y, then z.
#[derive(Debug, Clone, PartialEq)]
pub enum Samples {
    U8(Vec<u8>),
    I8(Vec<i8>),
    U16(Vec<u16>),
    I16(Vec<i16>),
    U32(Vec<u32>),
    I32(Vec<i32>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

/// Runs `$body` with `$v` bound to the typed sample vector. The body is expanded once per type,
/// so casts like `x as f64` are no-ops for f64: callers allow `clippy::unnecessary_cast`.
macro_rules! each_samples {
    ($samples:expr, $v:ident => $body:expr) => {
        match $samples {
            Samples::U8($v) => $body,
            Samples::I8($v) => $body,
            Samples::U16($v) => $body,
            Samples::I16($v) => $body,
            Samples::U32($v) => $body,
            Samples::I32($v) => $body,
            Samples::F32($v) => $body,
            Samples::F64($v) => $body,
        }
    };
}
pub(crate) use each_samples;

impl Samples {
    pub fn len(&self) -> usize {
        each_samples!(self, v => v.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn scalar_type(&self) -> ScalarType {
        match self {
            Samples::U8(_) => ScalarType::U8,
            Samples::I8(_) => ScalarType::I8,
            Samples::U16(_) => ScalarType::U16,
            Samples::I16(_) => ScalarType::I16,
            Samples::U32(_) => ScalarType::U32,
            Samples::I32(_) => ScalarType::I32,
            Samples::F32(_) => ScalarType::F32,
            Samples::F64(_) => ScalarType::F64,
        }
    }

    /// Sample `index` as f64: exact for every supported type.
    #[allow(clippy::unnecessary_cast)]
    pub fn get_f64(&self, index: usize) -> f64 {
        each_samples!(self, v => v[index] as f64)
    }

    /// All samples as f64 (exact for every supported type).
    #[allow(clippy::unnecessary_cast)]
    pub fn to_f64(&self) -> Vec<f64> {
        each_samples!(self, v => v.iter().map(|&x| x as f64).collect())
    }

    /// Decodes `count` samples of type `ty` from raw bytes in the given byte order.
    /// Refuses bytes that are not a whole number of samples (3 bytes of f32 gave 0 samples).
    pub fn from_bytes(ty: ScalarType, bytes: &[u8], big_endian: bool) -> Result<Samples> {
        if !bytes.len().is_multiple_of(ty.size()) {
            return Err(Error::InvalidVolume(format!(
                "{} bytes are not a whole number of {}-byte {} samples",
                bytes.len(),
                ty.size(),
                ty.name()
            )));
        }
        macro_rules! decode {
            ($t:ty, $variant:ident) => {{
                const N: usize = std::mem::size_of::<$t>();
                Samples::$variant(
                    bytes
                        .chunks_exact(N)
                        .map(|c| {
                            let a: [u8; N] = c.try_into().expect("chunks_exact yields N bytes");
                            if big_endian {
                                <$t>::from_be_bytes(a)
                            } else {
                                <$t>::from_le_bytes(a)
                            }
                        })
                        .collect(),
                )
            }};
        }
        Ok(match ty {
            ScalarType::U8 => Samples::U8(bytes.to_vec()),
            ScalarType::I8 => Samples::I8(bytes.iter().map(|&b| b as i8).collect()),
            ScalarType::U16 => decode!(u16, U16),
            ScalarType::I16 => decode!(i16, I16),
            ScalarType::U32 => decode!(u32, U32),
            ScalarType::I32 => decode!(i32, I32),
            ScalarType::F32 => decode!(f32, F32),
            ScalarType::F64 => decode!(f64, F64),
        })
    }

    /// Encodes the samples as bytes in the given byte order.
    pub fn to_bytes(&self, big_endian: bool) -> Vec<u8> {
        each_samples!(self, v => v
            .iter()
            .flat_map(|x| if big_endian { x.to_be_bytes().to_vec() } else { x.to_le_bytes().to_vec() })
            .collect())
    }

    /// The smallest and largest sample (None for an empty or all-NaN set).
    #[allow(clippy::unnecessary_cast)]
    pub fn range(&self) -> Option<(f64, f64)> {
        each_samples!(self, v => v.iter().map(|&x| x as f64).filter(|x| !x.is_nan()).fold(None, |acc, x| match acc {
            None => Some((x, x)),
            Some((lo, hi)) => Some((f64::min(lo, x), f64::max(hi, x))),
        }))
    }
}

/// Where the grid sits in the world: only carried to the output, never used in computation.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// Distance between voxel centres along each index axis, in physical units (mm), all > 0.
    pub spacing: [f64; 3],
    /// World position of voxel (0, 0, 0).
    pub origin: [f64; 3],
    /// Unit world direction of each index axis (`axes[0]` is the direction of increasing i).
    pub axes: [[f64; 3]; 3],
    /// The NRRD `space` name of the world frame (e.g. `left-posterior-superior`). None: not
    /// declared, which every reader here and ITK take as left-posterior-superior (see
    /// [`crate::io::geometry_in`]).
    pub space: Option<String>,
    /// NIfTI's qform and sform codes, as a NIfTI input declared them (what its world frame is:
    /// 0 none, 1 scanner, 2 aligned, 3 Talairach, 4 MNI152, 5 template), so that a NIfTI output
    /// says the same. None: not from a NIfTI file (written as scanner, 1 and 1).
    pub nifti_codes: Option<[i16; 2]>,
}

/// Spacings and coordinates outside [1e-30, 1e30] are refused on output: every format we write
/// stores them (NIfTI-1 as float32, whose normal range this is), and our readers refuse what they
/// would become (0, a subnormal or an infinity).
pub const GEOMETRY_RANGE: [f64; 2] = [1e-30, 1e30];

impl Geometry {
    /// Refuses a geometry no format can carry: spacing outside [`GEOMETRY_RANGE`] or not
    /// finite, an origin coordinate not finite or beyond it, an axis not finite or not of unit
    /// length, or axes not orthogonal (a sheared grid, which ITK refuses: both within 0.1%, as
    /// DICOM orientations are stored to few digits). Public fields let any value in; writers
    /// call this first. A `space` must be a name NRRD defines ([`space_dimension`]).
    pub fn validate(&self) -> Result<()> {
        let [lo, hi] = GEOMETRY_RANGE;
        let bad = |m: String| Err(Error::InvalidVolume(m));
        if let Some(s) = self
            .spacing
            .iter()
            .find(|s| !(s.is_finite() && **s >= lo && **s <= hi))
        {
            return bad(format!(
                "spacing {s} must be finite and within {lo:e}..{hi:e}"
            ));
        }
        if let Some(o) = self
            .origin
            .iter()
            .find(|o| !(o.is_finite() && o.abs() <= hi))
        {
            return bad(format!(
                "origin coordinate {o} must be finite and within ±{hi:e}"
            ));
        }
        for (i, a) in self.axes.iter().enumerate() {
            let len = a.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(a.iter().all(|x| x.is_finite()) && (len - 1.0).abs() <= 1e-3) {
                return bad(format!("axis {i} {a:?} must be a finite unit vector"));
            }
        }
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            let (a, b) = (self.axes[i], self.axes[j]);
            let cos = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            if cos.abs() > 1e-3 {
                return bad(format!(
                    "axes {i} and {j} are not orthogonal (cosine {cos:.4}): a sheared grid, which ITK and Slicer cannot place"
                ));
            }
        }
        // Written into headers as it is: a name NRRD defines, never a line break or a stranger.
        if let Some(space) = self
            .space
            .as_deref()
            .filter(|s| space_dimension(s).is_none())
        {
            return bad(format!(
                "space {space:?} is not a NRRD space (e.g. \"left-posterior-superior\", \"RAS\")"
            ));
        }
        Ok(())
    }
}

/// The dimension of a NRRD space name (case-insensitive; the names NRRD0005 defines), or None
/// for a name it does not define.
pub fn space_dimension(space: &str) -> Option<usize> {
    Some(match space.to_ascii_lowercase().as_str() {
        "right-anterior-superior"
        | "ras"
        | "left-anterior-superior"
        | "las"
        | "left-posterior-superior"
        | "lps"
        | "scanner-xyz"
        | "3d-right-handed"
        | "3d-left-handed" => 3,
        "right-anterior-superior-time"
        | "ras-time"
        | "left-anterior-superior-time"
        | "las-time"
        | "left-posterior-superior-time"
        | "lps-time"
        | "scanner-xyz-time"
        | "3d-right-handed-time"
        | "3d-left-handed-time" => 4,
        _ => return None,
    })
}

impl Default for Geometry {
    fn default() -> Self {
        Geometry {
            spacing: [1.0; 3],
            origin: [0.0; 3],
            axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            space: None,
            nifti_codes: None,
        }
    }
}

/// A scalar volume ρ: sizes, samples (x fastest) and geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Volume {
    dims: [usize; 3],
    samples: Samples,
    pub geometry: Geometry,
}

impl Volume {
    /// Builds a volume, checking that the sizes are non-zero and sane, the samples match them and
    /// the spacing is positive and finite.
    pub fn new(dims: [usize; 3], samples: Samples, geometry: Geometry) -> Result<Volume> {
        let count = checked_voxel_count(dims)?;
        if samples.len() != count {
            return Err(Error::InvalidVolume(format!(
                "{}×{}×{} needs {count} samples, got {}",
                dims[0],
                dims[1],
                dims[2],
                samples.len()
            )));
        }
        check_spacing(geometry.spacing)?;
        Ok(Volume {
            dims,
            samples,
            geometry,
        })
    }

    /// A volume with unit spacing at the origin.
    pub fn from_samples(dims: [usize; 3], samples: Samples) -> Result<Volume> {
        Volume::new(dims, samples, Geometry::default())
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    pub fn samples(&self) -> &Samples {
        &self.samples
    }

    /// The samples, taking them out of the volume (no copy).
    pub fn into_samples(self) -> Samples {
        self.samples
    }

    pub fn spacing(&self) -> [f64; 3] {
        self.geometry.spacing
    }

    /// Linear index of voxel (i, j, k).
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// Voxel coordinates of a linear index.
    pub fn coords(&self, index: usize) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        [index % nx, (index / nx) % ny, index / (nx * ny)]
    }

    /// Refuses NaN and ±∞, naming the first such voxel (SPEC "Input values").
    #[allow(clippy::unnecessary_cast)]
    pub fn check_finite(&self) -> Result<()> {
        let first = each_samples!(&self.samples, v => v
            .iter()
            .position(|&x| !(x as f64).is_finite()));
        match first {
            None => Ok(()),
            Some(index) => Err(Error::NonFinite {
                origin: None,
                voxel: self.coords(index),
                value: self.samples.get_f64(index),
            }),
        }
    }
}

/// The number of voxels of `dims`, refusing zero sizes, overflow and volumes over [`MAX_VOXELS`].
pub fn checked_voxel_count(dims: [usize; 3]) -> Result<usize> {
    checked_voxel_count_within(dims, MAX_VOXELS)
}

/// As [`checked_voxel_count`] with another limit: [`MAX_BRICKED_VOXELS`] for a grid that is
/// only ever read a brick at a time (whose axes must then be at most [`MAX_AXIS`] too).
pub fn checked_voxel_count_within(dims: [usize; 3], limit: usize) -> Result<usize> {
    if limit > MAX_VOXELS {
        if let Some(d) = dims.iter().find(|&&d| d > MAX_AXIS) {
            return Err(Error::InvalidVolume(format!(
                "an axis of {d} voxels exceeds the limit of {MAX_AXIS} per axis"
            )));
        }
    }
    if dims.contains(&0) {
        return Err(Error::InvalidVolume(format!(
            "sizes {}×{}×{} include a zero",
            dims[0], dims[1], dims[2]
        )));
    }
    let count = dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
    match count {
        Some(n) if n <= limit => Ok(n),
        // A grid a bricked run takes, refused for a run held whole: say so.
        Some(n) if n <= MAX_BRICKED_VOXELS && limit < MAX_BRICKED_VOXELS => {
            Err(Error::InvalidVolume(format!(
                "sizes {}×{}×{} exceed the limit of {limit} voxels of a volume held whole; a \
                 bricked run takes up to {MAX_BRICKED_VOXELS}",
                dims[0], dims[1], dims[2]
            )))
        }
        // Beyond what any run takes (the limits are MAX_VOXELS or MAX_BRICKED_VOXELS).
        _ => Err(Error::InvalidVolume(format!(
            "sizes {}×{}×{} exceed the limit of {} voxels of any run",
            dims[0],
            dims[1],
            dims[2],
            limit.max(MAX_BRICKED_VOXELS)
        ))),
    }
}

fn check_spacing(spacing: [f64; 3]) -> Result<()> {
    if spacing.iter().all(|s| s.is_finite() && *s > 0.0) {
        Ok(())
    } else {
        Err(Error::InvalidVolume(format!(
            "spacing {spacing:?} must be finite and positive"
        )))
    }
}

/// Ẽ per voxel, in [0, 1], on the input's grid.
#[derive(Debug, Clone, PartialEq)]
pub struct LightVolume {
    pub dims: [usize; 3],
    pub geometry: Geometry,
    pub values: Vec<f32>,
}

impl LightVolume {
    /// The light volume as a float32 [`Volume`] with its input's geometry, ready for
    /// [`crate::io::write`].
    pub fn into_volume(self) -> Result<Volume> {
        Volume::new(self.dims, Samples::F32(self.values), self.geometry)
    }

    /// A light volume read back from a file (`origin`, named in errors) for a volume of sizes
    /// `dims`: refused unless the sizes match and every value lies in [0, 1].
    pub fn from_volume(
        volume: Volume,
        origin: &std::path::Path,
        dims: [usize; 3],
    ) -> Result<LightVolume> {
        if volume.dims() != dims {
            let [a, b, c] = volume.dims();
            let [x, y, z] = dims;
            return Err(Error::format(
                origin,
                format!("light volume is {a}×{b}×{c} but the volume is {x}×{y}×{z}"),
            ));
        }
        let values = volume.samples().to_f64();
        if let Some(i) = values.iter().position(|v| !(0.0..=1.0).contains(v)) {
            return Err(Error::format(
                origin,
                format!(
                    "value {} at voxel {i} is not a light value in [0, 1]",
                    values[i]
                ),
            ));
        }
        Ok(LightVolume {
            dims,
            geometry: volume.geometry.clone(),
            values: values.iter().map(|&v| v as f32).collect(),
        })
    }
}
