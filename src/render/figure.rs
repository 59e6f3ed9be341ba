//! Figures: panels side by side under captions (the paper's Fig. 2), mid-slices of a volume, and
//! PNG output (written atomically: a failed write leaves no file).

use std::path::Path;

use super::{font, quantize, Image};
use crate::error::{Error, Result};
use crate::volume::Volume;

/// Height of the caption strip above each panel.
const CAPTION_H: u32 = 24;
const CAPTION_SCALE: u32 = 2;

/// Panels side by side, each under its caption, on black.
pub fn compose(panels: &[(String, Image)]) -> image::RgbImage {
    let width: u32 = panels.iter().map(|(_, p)| p.width).sum();
    let height = panels.iter().map(|(_, p)| p.height).max().unwrap_or(0) + CAPTION_H;
    let mut out = image::RgbImage::new(width.max(1), height);
    let mut x0 = 0;
    for (caption, panel) in panels {
        let rgb = panel.to_rgb8();
        for y in 0..panel.height {
            for x in 0..panel.width {
                let i = 3 * (y * panel.width + x) as usize;
                out.put_pixel(
                    x0 + x,
                    CAPTION_H + y,
                    image::Rgb([rgb[i], rgb[i + 1], rgb[i + 2]]),
                );
            }
        }
        let mut scale = CAPTION_SCALE;
        while scale > 1 && font::width(caption, scale) > panel.width {
            scale -= 1;
        }
        let tx = x0 as i64 + (panel.width as i64 - font::width(caption, scale) as i64) / 2;
        let ty = ((CAPTION_H - font::GLYPH_H * scale) / 2) as i64;
        font::draw(&mut out, caption, tx, ty, scale, [230, 230, 230]);
        x0 += panel.width;
    }
    out
}

/// One image as an RGB buffer.
pub fn to_rgb_image(image: &Image) -> image::RgbImage {
    image::RgbImage::from_raw(image.width, image.height, image.to_rgb8())
        .expect("an Image holds width × height pixels")
}

/// Writes `image` as a PNG at `path`, atomically.
pub fn write_png(path: &Path, image: &image::RgbImage) -> Result<()> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| Error::format(path, format!("PNG encoding failed: {e}")))?;
    crate::files::write_atomic(path, |w| w.write_all(&bytes))
}

use image::ImageEncoder;

/// The axial (xy at the middle z), coronal (xz at the middle y) and sagittal (yz at the middle x)
/// slices of `volume`, side by side under captions, each resampled to its physical aspect and
/// `height` pixels high, grey from `window` (values below black, above white).
pub fn slices(volume: &Volume, window: [f64; 2], height: u32) -> image::RgbImage {
    let [nx, ny, nz] = volume.dims();
    let s = volume.spacing();
    let at = |i: usize, j: usize, k: usize| volume.samples().get_f64(i + nx * (j + ny * k));
    let grey = |v: f64| {
        let t = if window[1] > window[0] {
            (v - window[0]) / (window[1] - window[0])
        } else {
            1.0
        };
        quantize(t as f32)
    };
    // (caption, physical width, physical height, sampler over (u, v) in [0, 1]², v up).
    type Sampler<'a> = Box<dyn Fn(f64, f64) -> f64 + 'a>;
    let index = |t: f64, n: usize| ((t * n as f64) as usize).min(n - 1);
    let views: [(&str, f64, f64, Sampler); 3] = [
        (
            "AXIAL (Z MID)",
            nx as f64 * s[0],
            ny as f64 * s[1],
            Box::new(move |u, v| at(index(u, nx), index(v, ny), nz / 2)),
        ),
        (
            "CORONAL (Y MID)",
            nx as f64 * s[0],
            nz as f64 * s[2],
            Box::new(move |u, v| at(index(u, nx), ny / 2, index(v, nz))),
        ),
        (
            "SAGITTAL (X MID)",
            ny as f64 * s[1],
            nz as f64 * s[2],
            Box::new(move |u, v| at(nx / 2, index(u, ny), index(v, nz))),
        ),
    ];
    let panels: Vec<(String, Image)> = views
        .iter()
        .map(|(caption, pw, ph, sample)| {
            let w = ((height as f64 * pw / ph).round() as u32).clamp(1, 4 * height);
            let pixels = (0..height)
                .flat_map(|y| (0..w).map(move |x| (x, y)))
                .map(|(x, y)| {
                    let u = (x as f64 + 0.5) / w as f64;
                    let v = 1.0 - (y as f64 + 0.5) / height as f64;
                    let g = grey(sample(u, v)) as f32 / 255.0;
                    [g, g, g, 1.0]
                })
                .collect();
            (
                caption.to_string(),
                Image {
                    width: w,
                    height,
                    pixels,
                },
            )
        })
        .collect();
    compose(&panels)
}

/// Images stacked top to bottom (each left-aligned on black).
pub fn stack(images: &[image::RgbImage]) -> image::RgbImage {
    let width = images.iter().map(|i| i.width()).max().unwrap_or(1);
    let height = images.iter().map(|i| i.height()).sum::<u32>().max(1);
    let mut out = image::RgbImage::new(width, height);
    let mut y0 = 0;
    for image in images {
        for (x, y, p) in image.enumerate_pixels() {
            out.put_pixel(x, y0 + y, *p);
        }
        y0 += image.height();
    }
    out
}
