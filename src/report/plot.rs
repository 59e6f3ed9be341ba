//! The report's plot: one log-log panel per scene, RMS error against seconds, a curve per
//! backend, occlusion method and variant, each point labelled with its direction count. Drawn
//! with the bitmap font of `render::font`, so it needs no font files.

use image::{Rgb, RgbImage};

use super::{curves, Row};
use crate::render::font;

const PANEL_W: u32 = 420;
const PANEL_H: u32 = 300;
const COLUMNS: u32 = 3;
const MARGIN_L: u32 = 62;
const MARGIN_R: u32 = 12;
const MARGIN_T: u32 = 26;
const MARGIN_B: u32 = 52;
const PALETTE: [[u8; 3]; 6] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [255, 127, 14],
    [148, 103, 189],
    [140, 86, 75],
];

/// The plot of `rows` (zero errors and times cannot sit on a log axis and are left out).
pub fn draw(rows: &[Row]) -> RgbImage {
    let mut scenes: Vec<&str> = Vec::new();
    for r in rows {
        if !scenes.contains(&r.scene.as_str()) {
            scenes.push(&r.scene);
        }
    }
    let count = scenes.len().max(1) as u32;
    let columns = count.min(COLUMNS);
    let lines = count.div_ceil(COLUMNS);
    let mut image = RgbImage::from_pixel(columns * PANEL_W, lines * PANEL_H, Rgb([255; 3]));
    let all = curves(rows);
    for (s, scene) in scenes.iter().enumerate() {
        let x0 = (s as u32 % COLUMNS) * PANEL_W;
        let y0 = (s as u32 / COLUMNS) * PANEL_H;
        let mine: Vec<&(String, Vec<&Row>)> = all
            .iter()
            .filter(|(_, c)| c.first().is_some_and(|r| r.scene == *scene))
            .collect();
        panel(&mut image, x0, y0, scene, &mine);
    }
    image
}

fn decade_range(values: impl Iterator<Item = f64>) -> Option<(i32, i32)> {
    let (lo, hi) = values
        .filter(|v| *v > 0.0 && v.is_finite())
        .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    (lo <= hi).then(|| {
        let a = lo.log10().floor() as i32;
        let b = (hi.log10().ceil() as i32).max(a + 1);
        (a, b)
    })
}

fn panel(image: &mut RgbImage, x0: u32, y0: u32, title: &str, curves: &[&(String, Vec<&Row>)]) {
    let black = [0, 0, 0];
    let grey = [215, 215, 215];
    let (pl, pt) = (x0 + MARGIN_L, y0 + MARGIN_T);
    let (pw, ph) = (PANEL_W - MARGIN_L - MARGIN_R, PANEL_H - MARGIN_T - MARGIN_B);
    font::draw(image, title, pl as i64, (y0 + 8) as i64, 1, black);
    let points = || curves.iter().flat_map(|(_, c)| c.iter());
    let (Some((xa, xb)), Some((ya, yb))) = (
        decade_range(points().map(|r| r.seconds)),
        decade_range(points().map(|r| r.rms)),
    ) else {
        font::draw(
            image,
            "NO POSITIVE VALUES",
            pl as i64,
            (pt + 20) as i64,
            1,
            black,
        );
        return;
    };
    let to_px = |x: f64, y: f64| {
        let u = (x.log10() - xa as f64) / (xb - xa) as f64;
        let v = (y.log10() - ya as f64) / (yb - ya) as f64;
        (pl as f64 + u * pw as f64, pt as f64 + (1.0 - v) * ph as f64)
    };
    for d in xa..=xb {
        let (x, _) = to_px(10f64.powi(d), 10f64.powi(ya));
        line(image, (x, pt as f64), (x, (pt + ph) as f64), grey);
        let label = format!("1E{d}");
        let w = font::width(&label, 1) as f64;
        font::draw(
            image,
            &label,
            (x - w / 2.0) as i64,
            (pt + ph + 5) as i64,
            1,
            black,
        );
    }
    for d in ya..=yb {
        let (_, y) = to_px(10f64.powi(xa), 10f64.powi(d));
        line(image, (pl as f64, y), ((pl + pw) as f64, y), grey);
        let label = format!("1E{d}");
        let w = font::width(&label, 1) as i64;
        font::draw(image, &label, pl as i64 - w - 4, y as i64 - 3, 1, black);
    }
    rect(image, pl, pt, pw, ph, black);
    font::draw(
        image,
        "SECONDS",
        (pl + pw / 2 - 21) as i64,
        (pt + ph + 16) as i64,
        1,
        black,
    );
    font::draw(image, "RMS", (x0 + 4) as i64, (pt - 12) as i64, 1, black);
    for (c, (key, rows)) in curves.iter().enumerate() {
        let colour = PALETTE[c % PALETTE.len()];
        let pts: Vec<(f64, f64, usize)> = rows
            .iter()
            .filter(|r| r.seconds > 0.0 && r.rms > 0.0)
            .map(|r| {
                let (x, y) = to_px(r.seconds, r.rms);
                (x, y, r.directions)
            })
            .collect();
        for w in pts.windows(2) {
            line(image, (w[0].0, w[0].1), (w[1].0, w[1].1), colour);
        }
        for &(x, y, n) in &pts {
            rect(
                image,
                (x as u32).saturating_sub(2),
                (y as u32).saturating_sub(2),
                4,
                4,
                colour,
            );
            if c == 0 {
                font::draw(image, &n.to_string(), x as i64 + 4, y as i64 - 9, 1, colour);
            }
        }
        let legend = key
            .split("; ")
            .nth(1)
            .unwrap_or(key)
            .replace(" default", "");
        let ly = (y0 + PANEL_H - 24 + 10 * (c as u32 / 2)) as i64;
        let lx = (pl + (c as u32 % 2) * (pw / 2)) as i64;
        font::draw(image, &legend, lx + 10, ly, 1, colour);
        for dx in 0..7 {
            put(image, lx + dx, ly + 3, colour);
        }
    }
}

fn put(image: &mut RgbImage, x: i64, y: i64, colour: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < image.width() && (y as u32) < image.height() {
        image.put_pixel(x as u32, y as u32, Rgb(colour));
    }
}

fn line(image: &mut RgbImage, a: (f64, f64), b: (f64, f64), colour: [u8; 3]) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        put(
            image,
            (a.0 + t * (b.0 - a.0)).round() as i64,
            (a.1 + t * (b.1 - a.1)).round() as i64,
            colour,
        );
    }
}

fn rect(image: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, colour: [u8; 3]) {
    let (x, y, w, h) = (x as f64, y as f64, w as f64, h as f64);
    line(image, (x, y), (x + w, y), colour);
    line(image, (x, y + h), (x + w, y + h), colour);
    line(image, (x, y), (x, y + h), colour);
    line(image, (x + w, y), (x + w, y + h), colour);
}
