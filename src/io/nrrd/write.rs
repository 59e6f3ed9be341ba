//! The NRRD writer: NRRD0005 with the input's geometry, attached or gzip-compressed.

use std::path::Path;

use crate::error::Result;
use crate::files::Payload;
use crate::volume::{Geometry, LightVolume, Samples, ScalarType, Volume};

fn nrrd_type_name(t: ScalarType) -> &'static str {
    match t {
        ScalarType::U8 => "uint8",
        ScalarType::I8 => "int8",
        ScalarType::U16 => "uint16",
        ScalarType::I16 => "int16",
        ScalarType::U32 => "uint32",
        ScalarType::I32 => "int32",
        ScalarType::F32 => "float",
        ScalarType::F64 => "double",
    }
}

/// Writes a light volume as NRRD float32, carrying its geometry.
pub fn write(path: &Path, light: &LightVolume, gzip: bool) -> Result<()> {
    write_samples(
        path,
        light.dims,
        &Samples::F32(light.values.clone()),
        &light.geometry,
        gzip,
        false,
    )
}

/// Writes any volume as NRRD0005 (used for round-trip tests and conversions).
pub fn write_volume(path: &Path, volume: &Volume, gzip: bool, big_endian: bool) -> Result<()> {
    write_samples(
        path,
        volume.dims(),
        volume.samples(),
        &volume.geometry,
        gzip,
        big_endian,
    )
}

fn write_samples(
    path: &Path,
    dims: [usize; 3],
    samples: &Samples,
    g: &Geometry,
    gzip: bool,
    big_endian: bool,
) -> Result<()> {
    crate::io::check_writable(path, dims, samples.len(), g)?;
    let data = samples.to_bytes(big_endian);
    write_payload(
        path,
        dims,
        g,
        samples.scalar_type(),
        &Payload::Bytes(&data),
        gzip,
        big_endian,
    )
}

/// Writes a NRRD0005 file of `dims` samples of type `ty` in the byte order `big_endian` names,
/// from `payload` (the caller has checked its length).
pub(crate) fn write_payload(
    path: &Path,
    dims: [usize; 3],
    g: &Geometry,
    ty: ScalarType,
    payload: &Payload,
    gzip: bool,
    big_endian: bool,
) -> Result<()> {
    let mut header = String::from("NRRD0005\n# Complete NRRD file format specification at:\n# http://teem.sourceforge.net/nrrd/format.html\n");
    header += &format!("type: {}\ndimension: 3\n", nrrd_type_name(ty));
    match &g.space {
        Some(space) => header += &format!("space: {space}\n"),
        None => header += "space dimension: 3\n",
    }
    header += &format!("sizes: {} {} {}\n", dims[0], dims[1], dims[2]);
    let dirs: Vec<String> = (0..3)
        .map(|a| {
            let v = g.axes[a].map(|x| x * g.spacing[a]);
            format!("({},{},{})", v[0], v[1], v[2])
        })
        .collect();
    header += &format!("space directions: {}\n", dirs.join(" "));
    header += "kinds: domain domain domain\n";
    header += &format!("endian: {}\n", if big_endian { "big" } else { "little" });
    header += &format!("encoding: {}\n", if gzip { "gzip" } else { "raw" });
    header += &format!(
        "space origin: ({},{},{})\n\n",
        g.origin[0], g.origin[1], g.origin[2]
    );
    crate::io::write_atomic(path, |out| {
        out.write_all(header.as_bytes())?;
        if gzip {
            let mut enc = flate2::write::GzEncoder::new(out, flate2::Compression::new(6));
            payload.copy_to(&mut enc)?;
            enc.finish()?;
        } else {
            payload.copy_to(out)?;
        }
        Ok(())
    })
}
