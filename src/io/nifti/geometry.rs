//! Where a NIfTI volume sits: the sform or the qform, as ITK chooses between them, with pixdim
//! spacing in millimetres.

use super::*;

/// A voxel-to-world matrix in NIfTI's RAS frame: rows of (linear part | offset).
pub(super) type Affine = [[f64; 4]; 3];

/// Where the grid lies, chosen from the qform and sform as ITK chooses (`itkNiftiImageIO`,
/// `SetImageIOOrientationFromNIfTI`): neither set, the identity in LPS at the origin; else the
/// sform where it is a rotation with scaling (no shear) and either there is no qform, its code
/// is scanner (1), or it matches the qform; else the qform; a sheared sform without a qform is
/// refused. Spacing is pixdim (as ITK: a scale in the sform that disagrees is left out), and
/// lengths are converted to mm from `xyzt_units` (metres and microns; unknown is mm).
pub(super) fn geometry(path: &Path, h: &Header) -> Result<Geometry> {
    let scale = match h.space_units {
        1 => 1000.0,
        3 => 0.001,
        _ => 1.0,
    };
    let matrix = if h.qform_code == 0 && h.sform_code == 0 {
        None
    } else {
        Some(chosen_form(path, h)?)
    };
    let mut g = Geometry {
        nifti_codes: Some([
            h.qform_code.clamp(0, i16::MAX as i32) as i16,
            h.sform_code.clamp(0, i16::MAX as i32) as i16,
        ]),
        ..Geometry::default()
    };
    for axis in 0..3 {
        let pixdim = h.pixdim[axis + 1].abs();
        let column = matrix.map_or(0.0, |m| length(column(&m, axis)));
        g.spacing[axis] = scale
            * if pixdim.is_finite() && pixdim > 0.0 {
                pixdim
            } else if column.is_finite() && column > 0.0 {
                column
            } else {
                1.0
            };
    }
    match matrix {
        // ITK's reading of a NIfTI with no transform (nifti1_io's "method 1" has no frame).
        None => g.space = Some(crate::io::metaimage::SPACE.into()),
        Some(m) => {
            for axis in 0..3 {
                let c = column(&m, axis);
                let len = length(c);
                if !(len.is_finite() && len > 0.0) {
                    return Err(Error::format(
                        path,
                        format!("the chosen transform's column {axis} has no length"),
                    ));
                }
                g.axes[axis] = c.map(|x| x / len);
            }
            g.origin = [m[0][3], m[1][3], m[2][3]].map(|x| x * scale);
            g.space = Some(SPACE.into());
        }
    }
    Ok(g)
}

pub(super) fn column(m: &Affine, axis: usize) -> [f64; 3] {
    [m[0][axis], m[1][axis], m[2][axis]]
}

pub(super) fn length(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The sform or the qform, whichever ITK uses (see [`geometry`]); at least one code is set.
pub(super) fn chosen_form(path: &Path, h: &Header) -> Result<Affine> {
    let q = qform(h);
    let s = if h.sform_code > 0 {
        h.srow
    } else {
        [[0.0; 4]; 3]
    };
    // ITK first takes the sform where it equals the qform element for element.
    let similar = (0..3).all(|r| (0..3).all(|c| (s[r][c] - q[r][c]).abs() <= 1e-5))
        && (0..3).map(|r| (s[r][3] - q[r][3]).abs()).sum::<f64>() <= 1e-7;
    let mut use_sform = h.sform_code > 0 && similar;
    if !use_sform && h.sform_code > 0 && rigid(&s) {
        use_sform = h.qform_code <= 0 || h.sform_code == 1 || same_placement(&s, &q);
    }
    if use_sform {
        Ok(s)
    } else if h.qform_code > 0 {
        Ok(q)
    } else {
        Err(Error::format(
            path,
            "the sform is sheared or singular (not a rotation with spacing) and there is no qform: \
             its axes are not orthonormal, which no output format (nor ITK) can carry",
        ))
    }
}

/// Whether a matrix is invertible and its columns, normalised, are orthonormal to 1e-4 (ITK's
/// test for an sform it can use).
pub(super) fn rigid(m: &Affine) -> bool {
    let cols: [[f64; 3]; 3] = std::array::from_fn(|a| column(m, a));
    let lengths = cols.map(length);
    if lengths.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return false;
    }
    let unit: [[f64; 3]; 3] = std::array::from_fn(|a| cols[a].map(|x| x / lengths[a]));
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    (0..3).all(|i| (0..3).all(|j| (dot(unit[i], unit[j]) - f64::from(i == j)).abs() <= 1e-4))
}

/// Whether two matrices place the grid alike: the same axes, scales and offset to 1e-4.
pub(super) fn same_placement(a: &Affine, b: &Affine) -> bool {
    (0..3).all(|axis| {
        let (ca, cb) = (column(a, axis), column(b, axis));
        let (la, lb) = (length(ca), length(cb));
        (la - lb).abs() <= 1e-4 && (0..3).all(|r| (ca[r] / la - cb[r] / lb).abs() <= 1e-4)
    }) && (0..3).all(|r| (a[r][3] - b[r][3]).abs() <= 1e-4)
}

/// The qform's matrix (nifti1_io's `nifti_quatern_to_mat44`; without a qform code, its
/// spacing-only matrix, which ITK compares the sform with).
pub(super) fn qform(h: &Header) -> Affine {
    let d = |i: usize| {
        let p = h.pixdim[i];
        if p > 0.0 {
            p
        } else {
            1.0
        }
    };
    if h.qform_code <= 0 {
        return [
            [d(1), 0.0, 0.0, 0.0],
            [0.0, d(2), 0.0, 0.0],
            [0.0, 0.0, d(3), 0.0],
        ];
    }
    let [b, c, dq] = h.quatern;
    let a = (1.0 - (b * b + c * c + dq * dq)).max(0.0).sqrt();
    let rot = [
        [
            a * a + b * b - c * c - dq * dq,
            2.0 * (b * c - a * dq),
            2.0 * (b * dq + a * c),
        ],
        [
            2.0 * (b * c + a * dq),
            a * a + c * c - b * b - dq * dq,
            2.0 * (c * dq - a * b),
        ],
        [
            2.0 * (b * dq - a * c),
            2.0 * (c * dq + a * b),
            a * a + dq * dq - c * c - b * b,
        ],
    ];
    let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
    let scale = [d(1), d(2), d(3) * qfac];
    std::array::from_fn(|r| {
        [
            rot[r][0] * scale[0],
            rot[r][1] * scale[1],
            rot[r][2] * scale[2],
            h.qoffset[r],
        ]
    })
}
