//! 1-D transfer functions in a plain-text format:
//!
//! ```text
//! # value  opacity  [red green blue]     (one control point per line, values increasing)
//! -1000    0
//! 300      0
//! 400      0.8      0.9 0.85 0.8
//! 3000     1        1 1 1
//! ```
//!
//! Blank lines and `#` comments are ignored. Opacity (in [0, 1]) and colour (in [0, 1], white
//! when left out) are linear between control points and constant beyond the first and last.

use std::path::Path;

use crate::error::{Error, Result};

/// One control point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlPoint {
    pub value: f64,
    pub opacity: f64,
    pub color: [f64; 3],
}

/// A piecewise-linear transfer function.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    pub points: Vec<ControlPoint>,
}

impl TransferFunction {
    /// Reads a transfer function file.
    pub fn read(path: &Path) -> Result<TransferFunction> {
        // A binary file is bad input (exit 2), not an I/O failure.
        let bytes = crate::files::read_file(path)?;
        let text = String::from_utf8(bytes)
            .map_err(|_| Error::format(path, "is not a text file (not UTF-8)"))?;
        Self::parse(&text).map_err(|m| Error::format(path, m))
    }

    /// Parses the text format; the error names the line.
    pub fn parse(text: &str) -> std::result::Result<TransferFunction, String> {
        let mut points: Vec<ControlPoint> = Vec::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let fields: Option<Vec<f64>> =
                line.split_whitespace().map(|t| t.parse().ok()).collect();
            let bad = |why: &str| format!("line {}: {why}: {line:?}", n + 1);
            let f = fields.ok_or_else(|| bad("expected numbers"))?;
            if f.len() != 2 && f.len() != 5 {
                return Err(bad("expected VALUE OPACITY [RED GREEN BLUE]"));
            }
            if f.iter().any(|x| !x.is_finite()) {
                return Err(bad("numbers must be finite"));
            }
            let unit = |x: f64| (0.0..=1.0).contains(&x);
            if !f[1..].iter().all(|&x| unit(x)) {
                return Err(bad("opacity and colour must lie in [0, 1]"));
            }
            if points.last().is_some_and(|p| p.value > f[0]) {
                return Err(bad("values must not decrease"));
            }
            points.push(ControlPoint {
                value: f[0],
                opacity: f[1],
                color: if f.len() == 5 {
                    [f[2], f[3], f[4]]
                } else {
                    [1.0; 3]
                },
            });
        }
        if points.is_empty() {
            return Err("no control points".into());
        }
        Ok(TransferFunction { points })
    }

    /// The closed value ranges where the opacity can be positive: what a view through this
    /// transfer function samples (see [`crate::subset`]).
    pub fn visible_ranges(&self) -> Vec<[f64; 2]> {
        let p = &self.points;
        // Public fields allow no points at all: nothing is visible (it panicked).
        if p.is_empty() {
            return Vec::new();
        }
        let mut ranges: Vec<[f64; 2]> = Vec::new();
        let mut push = |lo: f64, hi: f64| match ranges.last_mut() {
            Some(last) if last[1] >= lo => last[1] = last[1].max(hi),
            _ => ranges.push([lo, hi]),
        };
        if p[0].opacity > 0.0 {
            push(-f64::MAX, p[0].value);
        }
        for w in p.windows(2) {
            if w[0].opacity > 0.0 || w[1].opacity > 0.0 {
                push(w[0].value, w[1].value);
            }
        }
        if p[p.len() - 1].opacity > 0.0 {
            push(p[p.len() - 1].value, f64::MAX);
        }
        ranges
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn visible_ranges_cover_every_positive_opacity() {
        let tf = TransferFunction::parse("# bone\n-1000 0\n300 0\n400 0.8 0.9 0.8 0.7\n3000 1\n")
            .unwrap();
        assert_eq!(tf.visible_ranges(), vec![[300.0, f64::MAX]]);
        let tf = TransferFunction::parse("0 0\n10 0.5\n20 0\n30 0\n40 0.2\n50 0").unwrap();
        assert_eq!(tf.visible_ranges(), vec![[0.0, 20.0], [30.0, 50.0]]);
        let tf = TransferFunction::parse("5 1").unwrap();
        assert_eq!(tf.visible_ranges(), vec![[-f64::MAX, f64::MAX]]);
        assert!(TransferFunction::parse("0 0\n10 0")
            .unwrap()
            .visible_ranges()
            .is_empty());
    }

    #[test]
    fn malformed_lines_are_named() {
        for (text, needle) in [
            ("0 0\n5 x", "line 2"),
            ("0 2", "[0, 1]"),
            ("10 0\n5 0", "decrease"),
            ("1 0 1", "VALUE OPACITY"),
            ("", "no control points"),
            ("0 nan", "finite"),
        ] {
            let e = TransferFunction::parse(text).unwrap_err();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }
}
