//! Writing NIfTI-1: the header (sform and qform from the geometry, in RAS) and the payload.

use super::*;

pub(super) fn datatype_code(t: ScalarType) -> i16 {
    match t {
        ScalarType::U8 => 2,
        ScalarType::I16 => 4,
        ScalarType::I32 => 8,
        ScalarType::F32 => 16,
        ScalarType::F64 => 64,
        ScalarType::I8 => 256,
        ScalarType::U16 => 512,
        ScalarType::U32 => 768,
    }
}

/// Writes a volume as a single-file NIfTI-1 (`.nii`, gzip-compressed for `.nii.gz`), its geometry
/// in the RAS frame as both an sform and, when the axes are orthonormal, a qform, with the
/// codes a NIfTI input declared ([`Geometry::nifti_codes`]; else 1, scanner). A NIfTI input with
/// neither form is written with neither again, so that every reader places the output as it
/// placed the input (ITK and nibabel differ there). NIfTI-1 stores geometry as float32:
/// spacing, origin and axes round to 24 bits.
pub fn write(path: &Path, volume: &Volume, gzip: bool) -> Result<()> {
    crate::io::check_writable(path, volume.dims(), volume.len(), &volume.geometry)?;
    let data = volume.samples().to_bytes(false);
    write_payload(
        path,
        volume.dims(),
        &volume.geometry,
        volume.samples().scalar_type(),
        &crate::files::Payload::Bytes(&data),
        gzip,
    )
}

/// As [`write`], for `dims` samples of type `ty` (little-endian) in `payload` (the caller has
/// checked its length).
pub(crate) fn write_payload(
    path: &Path,
    dims: [usize; 3],
    geometry: &Geometry,
    ty: ScalarType,
    payload: &crate::files::Payload,
    gzip: bool,
) -> Result<()> {
    let g = crate::io::geometry_in(geometry, SPACE);
    let [qform_code, sform_code] = match geometry.nifti_codes {
        Some([0, 0]) if without_transform(geometry) => [0, 0],
        Some([q, s]) if q > 0 || s > 0 => [q, s],
        _ => [1, 1],
    };
    let mut h = vec![0u8; 352];
    let mut put = |at: usize, bytes: &[u8]| h[at..at + bytes.len()].copy_from_slice(bytes);
    put(0, &348i32.to_le_bytes());
    put(38, b"r");
    let dim: [i16; 8] = [3, 0, 0, 0, 1, 1, 1, 1];
    for (i, d) in dim.iter().enumerate() {
        put(40 + 2 * i, &d.to_le_bytes());
    }
    for (i, &d) in dims.iter().enumerate() {
        let d = i16::try_from(d).map_err(|_| {
            Error::format(
                path,
                format!("NIfTI-1 sizes are at most 32767; this volume has {d}"),
            )
        })?;
        put(42 + 2 * i, &d.to_le_bytes());
    }
    put(70, &datatype_code(ty).to_le_bytes());
    put(72, &((ty.size() * 8) as i16).to_le_bytes());
    let (quatern, qfac) = quaternion(&g.axes).unzip();
    // Without a qform the sform must say where the grid is.
    let sform_code = if quatern.is_none() && sform_code == 0 {
        qform_code.max(1)
    } else {
        sform_code
    };
    let pixdim = [
        qfac.unwrap_or(1.0),
        g.spacing[0],
        g.spacing[1],
        g.spacing[2],
        1.0,
        0.0,
        0.0,
        0.0,
    ];
    for (i, p) in pixdim.iter().enumerate() {
        put(76 + 4 * i, &(*p as f32).to_le_bytes());
    }
    put(108, &352f32.to_le_bytes());
    put(112, &1f32.to_le_bytes());
    put(123, &[2]); // xyzt_units: millimetres
    let descrip = b"vicinity";
    put(148, descrip);
    if let (Some(q), true) = (quatern, qform_code > 0) {
        put(252, &qform_code.to_le_bytes());
        for (i, v) in q.iter().enumerate() {
            put(256 + 4 * i, &(*v as f32).to_le_bytes());
        }
        for (i, v) in g.origin.iter().enumerate() {
            put(268 + 4 * i, &(*v as f32).to_le_bytes());
        }
    }
    put(254, &sform_code.to_le_bytes());
    for row in (0..3).filter(|_| sform_code > 0) {
        let srow = [
            g.axes[0][row] * g.spacing[0],
            g.axes[1][row] * g.spacing[1],
            g.axes[2][row] * g.spacing[2],
            g.origin[row],
        ];
        for (c, v) in srow.iter().enumerate() {
            put(280 + 16 * row + 4 * c, &(*v as f32).to_le_bytes());
        }
    }
    put(344, b"n+1\0");
    crate::io::write_atomic(path, |out| {
        if gzip {
            let mut enc = flate2::write::GzEncoder::new(out, flate2::Compression::new(6));
            enc.write_all(&h)?;
            payload.copy_to(&mut enc)?;
            enc.finish()?;
        } else {
            out.write_all(&h)?;
            payload.copy_to(out)?;
        }
        Ok(())
    })
}

/// Whether `g` is what a NIfTI with neither qform nor sform places (ITK: the identity in LPS at
/// the origin), so that one can be written for it.
pub(super) fn without_transform(g: &Geometry) -> bool {
    let lps = crate::io::geometry_in(g, crate::io::metaimage::SPACE);
    lps.origin == [0.0; 3] && lps.axes == Geometry::default().axes
}

/// The qform quaternion (b, c, d) and qfac of the axes, when they are orthonormal
/// (after nifti1_io's `nifti_mat44_to_quatern`).
pub(super) fn quaternion(axes: &[[f64; 3]; 3]) -> Option<([f64; 3], f64)> {
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            if (dot(axes[i], axes[j]) - want).abs() > 1e-6 {
                return None;
            }
        }
    }
    // r[row][col], column = axis.
    let mut r: [[f64; 3]; 3] = std::array::from_fn(|row| std::array::from_fn(|col| axes[col][row]));
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    let qfac = if det < 0.0 {
        for row in &mut r {
            row[2] = -row[2];
        }
        -1.0
    } else {
        1.0
    };
    let trace = r[0][0] + r[1][1] + r[2][2] + 1.0;
    let (mut a, mut b, mut c, mut d);
    if trace > 0.5 {
        a = 0.5 * trace.sqrt();
        b = 0.25 * (r[2][1] - r[1][2]) / a;
        c = 0.25 * (r[0][2] - r[2][0]) / a;
        d = 0.25 * (r[1][0] - r[0][1]) / a;
    } else {
        let xd = 1.0 + r[0][0] - r[1][1] - r[2][2];
        let yd = 1.0 + r[1][1] - r[0][0] - r[2][2];
        let zd = 1.0 + r[2][2] - r[0][0] - r[1][1];
        if xd > 1.0 {
            b = 0.5 * xd.sqrt();
            c = 0.25 * (r[0][1] + r[1][0]) / b;
            d = 0.25 * (r[0][2] + r[2][0]) / b;
            a = 0.25 * (r[2][1] - r[1][2]) / b;
        } else if yd > 1.0 {
            c = 0.5 * yd.sqrt();
            b = 0.25 * (r[0][1] + r[1][0]) / c;
            d = 0.25 * (r[1][2] + r[2][1]) / c;
            a = 0.25 * (r[0][2] - r[2][0]) / c;
        } else {
            d = 0.5 * zd.sqrt();
            b = 0.25 * (r[0][2] + r[2][0]) / d;
            c = 0.25 * (r[1][2] + r[2][1]) / d;
            a = 0.25 * (r[1][0] - r[0][1]) / d;
        }
        if a < 0.0 {
            (a, b, c, d) = (-a, -b, -c, -d);
        }
    }
    let _ = a;
    Some(([b, c, d], qfac))
}
