//! Samples from NRRD data bytes: raw in either byte order, or ascii.

use std::path::Path;

use super::{parse_f64, NrrdType};
use crate::error::{Error, Result};
use crate::volume::{Samples, ScalarType};

pub(super) fn decode(ty: NrrdType, bytes: &[u8], big_endian: bool, path: &Path) -> Result<Samples> {
    match ty {
        NrrdType::Scalar(t) => Samples::from_bytes(t, bytes, big_endian)
            .map_err(|e| Error::format(path, e.to_string())),
        NrrdType::I64 | NrrdType::U64 => bytes
            .chunks_exact(8)
            .map(|c| {
                let a: [u8; 8] = c.try_into().expect("8-byte chunk");
                let (as_f64, exact) = if ty == NrrdType::I64 {
                    let v = if big_endian {
                        i64::from_be_bytes(a)
                    } else {
                        i64::from_le_bytes(a)
                    };
                    (v as f64, v.unsigned_abs() <= 1 << 53)
                } else {
                    let v = if big_endian {
                        u64::from_be_bytes(a)
                    } else {
                        u64::from_le_bytes(a)
                    };
                    (v as f64, v <= 1 << 53)
                };
                exact.then_some(as_f64)
            })
            .collect::<Option<Vec<f64>>>()
            .map(Samples::F64)
            .ok_or_else(|| {
                Error::format(
                    path,
                    "64-bit integer values beyond ±2^53 cannot be represented exactly",
                )
            }),
    }
}

pub(super) fn parse_ascii(path: &Path, data: &[u8], ty: NrrdType, count: usize) -> Result<Samples> {
    let text =
        std::str::from_utf8(data).map_err(|_| Error::format(path, "ascii data is not text"))?;
    let mut values = Vec::with_capacity(count.min(data.len() / 2 + 1));
    for tok in text
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
    {
        if values.len() == count {
            return Err(Error::format(
                path,
                format!("ascii data holds more than the {count} values declared"),
            ));
        }
        let v = parse_f64(tok)
            .ok_or_else(|| Error::format(path, format!("ascii value {tok:?} is not a number")))?;
        values.push(v);
    }
    if values.len() < count {
        return Err(Error::format(
            path,
            format!("truncated: {} ascii values, {count} declared", values.len()),
        ));
    }
    let t = match ty {
        NrrdType::Scalar(t) => t,
        _ => ScalarType::F64,
    };
    macro_rules! ints {
        ($t:ty, $v:ident) => {
            values
                .iter()
                .map(|&x| {
                    (x.fract() == 0.0 && x >= <$t>::MIN as f64 && x <= <$t>::MAX as f64)
                        .then_some(x as $t)
                })
                .collect::<Option<Vec<$t>>>()
                .map(Samples::$v)
        };
    }
    let samples = match t {
        ScalarType::U8 => ints!(u8, U8),
        ScalarType::I8 => ints!(i8, I8),
        ScalarType::U16 => ints!(u16, U16),
        ScalarType::I16 => ints!(i16, I16),
        ScalarType::U32 => ints!(u32, U32),
        ScalarType::I32 => ints!(i32, I32),
        ScalarType::F32 => Some(Samples::F32(values.iter().map(|&x| x as f32).collect())),
        ScalarType::F64 => Some(Samples::F64(values)),
    };
    samples.ok_or_else(|| {
        Error::format(
            path,
            format!("ascii value out of range for type {}", t.name()),
        )
    })
}
