//! The CPU mirror of `shaders/render.wgsl`: a loop over pixels (rows in parallel) calling the
//! same per-pixel functions in f32, operation for operation, so the two can be held side by side.

use glam::{Vec3, Vec4};
use rayon::prelude::*;

use crate::render::{Frame, Image, RenderParams, Scene, OPAQUE};

/// Renders `frame` of `scene`.
pub fn render(scene: &Scene, frame: &Frame) -> Image {
    let p = &frame.params;
    let k = Kernel {
        p,
        values: &scene.values,
        light: &scene.light,
        table: &frame.table,
    };
    let (w, h) = (p.width as usize, p.height as usize);
    let mut pixels = vec![[0.0f32; 4]; w * h];
    pixels.par_chunks_mut(w).enumerate().for_each(|(py, row)| {
        for (px, out) in row.iter_mut().enumerate() {
            *out = k.trace(px as u32, py as u32).to_array();
        }
    });
    Image {
        width: p.width,
        height: p.height,
        pixels,
    }
}

/// Ẽ at the physical points `points` ((i·sx, j·sy, k·sz) frame, x first) of the isosurface of
/// `iso` (in the volume's own units) of `scene`, by the renderers' own lookup (trilinear over the
/// cell's corners at or above the isovalue, their weights renormalised; see [`crate::render`]):
/// what a mesh of that isosurface (marching cubes, as napari shows it) is shaded with, so that it
/// shows the light the ray caster shows. The scene must hold its light volume.
pub fn light_at(scene: &Scene, iso: f64, points: &[[f32; 3]]) -> crate::Result<Vec<f32>> {
    if scene.light.len() != scene.values.len() {
        return Err(crate::Error::InvalidVolume(
            "sampling the light needs the scene's light volume".into(),
        ));
    }
    let [nx, ny, nz] = scene.dims.map(|n| n as u32);
    let [sx, sy, sz] = scene.spacing.map(|s| s as f32);
    let p = RenderParams {
        nx,
        ny,
        nz,
        spacing: [sx, sy, sz, 0.0],
        ..RenderParams::default()
    };
    let k = Kernel {
        p: &p,
        values: &scene.values,
        light: &scene.light,
        table: &[],
    };
    // The threshold as `Frame::new` gives the kernels (forward.w).
    let threshold = scene.scaled(iso) as f32;
    Ok(points
        .iter()
        .map(|&q| k.sample_light(Vec3::from(q), threshold))
        .collect())
}

fn v3(a: [f32; 4]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

/// WGSL `mix`: a·(1 − t) + b·t.
fn mix(a: f32, b: f32, t: f32) -> f32 {
    a * (1.0 - t) + b * t
}

fn mix3(a: Vec3, b: Vec3, t: f32) -> Vec3 {
    a * (1.0 - t) + b * t
}

fn trilinear(c: [f32; 8], f: Vec3) -> f32 {
    let c00 = mix(c[0], c[1], f.x);
    let c10 = mix(c[2], c[3], f.x);
    let c01 = mix(c[4], c[5], f.x);
    let c11 = mix(c[6], c[7], f.x);
    mix(mix(c00, c10, f.y), mix(c01, c11, f.y), f.z)
}

struct Kernel<'a> {
    p: &'a RenderParams,
    values: &'a [f32],
    light: &'a [f32],
    table: &'a [[f32; 4]],
}

impl Kernel<'_> {
    fn index(&self, i: u32, j: u32, k: u32) -> usize {
        (i + self.p.nx * (j + self.p.ny * k)) as usize
    }

    fn value_at(&self, i: u32, j: u32, k: u32) -> f32 {
        self.values[self.index(i, j, k)]
    }

    /// The cell's lower corner and the fractions within it.
    fn cell(&self, p: Vec3) -> ([u32; 3], Vec3) {
        let n = Vec3::new(self.p.nx as f32, self.p.ny as f32, self.p.nz as f32);
        let q = (p / v3(self.p.spacing)).clamp(Vec3::ZERO, n - 1.0);
        let base = q.floor().min(n - 2.0);
        ([base.x as u32, base.y as u32, base.z as u32], q - base)
    }

    fn corners(&self, b: [u32; 3], get: impl Fn(usize) -> f32) -> [f32; 8] {
        let [x, y, z] = b;
        [
            get(self.index(x, y, z)),
            get(self.index(x + 1, y, z)),
            get(self.index(x, y + 1, z)),
            get(self.index(x + 1, y + 1, z)),
            get(self.index(x, y, z + 1)),
            get(self.index(x + 1, y, z + 1)),
            get(self.index(x, y + 1, z + 1)),
            get(self.index(x + 1, y + 1, z + 1)),
        ]
    }

    fn sample_value(&self, p: Vec3) -> f32 {
        let (b, f) = self.cell(p);
        trilinear(self.corners(b, |i| self.values[i]), f)
    }

    /// Ẽ at `p` from the cell's corners whose value is at least `threshold`, with their
    /// trilinear weights renormalised (every corner when none is).
    fn sample_light(&self, p: Vec3, threshold: f32) -> f32 {
        let (b, f) = self.cell(p);
        let g = 1.0 - f;
        let weights = [
            g.x * g.y * g.z,
            f.x * g.y * g.z,
            g.x * f.y * g.z,
            f.x * f.y * g.z,
            g.x * g.y * f.z,
            f.x * g.y * f.z,
            g.x * f.y * f.z,
            f.x * f.y * f.z,
        ];
        let values = self.corners(b, |i| self.values[i]);
        let light = self.corners(b, |i| self.light[i]);
        let (mut sum, mut weight) = (0.0f32, 0.0f32);
        for c in 0..8 {
            if values[c] >= threshold {
                sum += weights[c] * light[c];
                weight += weights[c];
            }
        }
        if weight > 0.0 {
            sum / weight
        } else {
            trilinear(light, f)
        }
    }

    /// SPEC "Normals": central differences in physical units, one-sided at a border.
    fn gradient_at(&self, i: u32, j: u32, k: u32) -> Vec3 {
        let p = self.p;
        let (x0, x1) = (i.saturating_sub(1), (i + 1).min(p.nx - 1));
        let (y0, y1) = (j.saturating_sub(1), (j + 1).min(p.ny - 1));
        let (z0, z1) = (k.saturating_sub(1), (k + 1).min(p.nz - 1));
        Vec3::new(
            (self.value_at(x1, j, k) - self.value_at(x0, j, k)) / ((x1 - x0) as f32 * p.spacing[0]),
            (self.value_at(i, y1, k) - self.value_at(i, y0, k)) / ((y1 - y0) as f32 * p.spacing[1]),
            (self.value_at(i, j, z1) - self.value_at(i, j, z0)) / ((z1 - z0) as f32 * p.spacing[2]),
        )
    }

    fn sample_gradient(&self, p: Vec3) -> Vec3 {
        let ([x, y, z], f) = self.cell(p);
        let g = |i, j, k| self.gradient_at(i, j, k);
        let g00 = mix3(g(x, y, z), g(x + 1, y, z), f.x);
        let g10 = mix3(g(x, y + 1, z), g(x + 1, y + 1, z), f.x);
        let g01 = mix3(g(x, y, z + 1), g(x + 1, y, z + 1), f.x);
        let g11 = mix3(g(x, y + 1, z + 1), g(x + 1, y + 1, z + 1), f.x);
        mix3(mix3(g00, g10, f.y), mix3(g01, g11, f.y), f.z)
    }

    /// I at `p` for a ray going along `dir`; Ẽ from the corners at or above `threshold`.
    fn shade(&self, p: Vec3, dir: Vec3, threshold: f32) -> f32 {
        let view = -dir;
        let g = self.sample_gradient(p);
        // Scale before squaring, so that no gradient underflows or overflows.
        let m = g.x.abs().max(g.y.abs().max(g.z.abs()));
        let mut n = view;
        if m > 0.0 {
            let s = g / m;
            n = -s / s.dot(s).sqrt();
        }
        if n.dot(view) < 0.0 {
            n = -n;
        }
        let l = v3(self.p.light);
        let shininess = self.p.light[3];
        let h = (l + view) / (l + view).dot(l + view).sqrt();
        let nl = n.dot(l).max(0.0);
        let spec = if nl > 0.0 {
            n.dot(h).max(0.0).powf(shininess)
        } else {
            0.0
        };
        let kd = self.p.coeffs[1] * nl;
        let ks = self.p.coeffs[2] * spec;
        match self.p.shading {
            0 => (kd + ks).min(1.0),
            1 => self.sample_light(p, threshold),
            2 => {
                let e = self.sample_light(p, threshold);
                (e * kd + e.powf(shininess) * ks).min(1.0)
            }
            _ => {
                let e = self.sample_light(p, threshold);
                (self.p.coeffs[0] * e + kd + ks).min(1.0)
            }
        }
    }

    /// The ray's parameter range inside the box of voxel centres (empty: t0 > t1).
    fn slab(&self, origin: Vec3, dir: Vec3) -> (f32, f32) {
        let (mut t0, mut t1) = (0.0f32, self.p.plane[3]);
        for a in 0..3 {
            let (o, d, e) = (origin[a], dir[a], self.p.extent[a]);
            if d.abs() < 1e-12 {
                if o < 0.0 || o > e {
                    return (1.0, 0.0);
                }
            } else {
                let ta = (0.0 - o) / d;
                let tb = (e - o) / d;
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        (t0, t1)
    }

    fn lookup(&self, v: f32) -> Vec4 {
        let last = self.table.len() as u32 - 1;
        let x = v.clamp(0.0, 1.0) * last as f32;
        let i = (x as u32).min(last);
        let j = (i + 1).min(last);
        let (a, b) = (
            Vec4::from_array(self.table[i as usize]),
            Vec4::from_array(self.table[j as usize]),
        );
        let t = x - i as f32;
        a * (1.0 - t) + b * t
    }

    fn trace(&self, px: u32, py: u32) -> Vec4 {
        let p = self.p;
        let sx = 2.0 * (px as f32 + 0.5) / p.width as f32 - 1.0;
        let sy = 1.0 - 2.0 * (py as f32 + 0.5) / p.height as f32;
        let origin = v3(p.plane) + sx * v3(p.right) + sy * v3(p.up);
        let dir = v3(p.forward);
        let background = v3(p.background).extend(1.0);
        let (t0, t1) = self.slab(origin, dir);
        if t0 > t1 {
            return background;
        }
        let h = p.spacing[3];
        let steps = (((t1 - t0) / h).ceil() as u32).min(p.max_steps);
        if p.mode == 0 {
            let iso = p.forward[3];
            let mut prev = self.sample_value(origin + t0 * dir) - iso;
            for i in 1..=steps {
                let ti = (t0 + i as f32 * h).min(t1);
                let cur = self.sample_value(origin + ti * dir) - iso;
                if prev < 0.0 && cur >= 0.0 {
                    let mut lo = (t0 + (i - 1) as f32 * h).min(t1);
                    let mut hi = ti;
                    for _ in 0..p.coeffs[3] as u32 {
                        let mid = 0.5 * (lo + hi);
                        if self.sample_value(origin + mid * dir) - iso >= 0.0 {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    let intensity = self.shade(origin + hi * dir, dir, iso);
                    return (v3(p.surface) * intensity).extend(1.0);
                }
                prev = cur;
            }
            return background;
        }
        let mut colour = Vec3::ZERO;
        let mut alpha = 0.0f32;
        let exponent = h / p.extent[3];
        for i in 0..=steps {
            let q = origin + (t0 + i as f32 * h).min(t1) * dir;
            let s = self.lookup(self.sample_value(q));
            if s.w > 0.0 {
                let a = 1.0 - (1.0 - s.w.min(1.0)).powf(exponent);
                let c = s.truncate() * self.shade(q, dir, -1.0);
                colour += (1.0 - alpha) * a * c;
                alpha += (1.0 - alpha) * a;
                if alpha >= OPAQUE {
                    break;
                }
            }
        }
        (colour + (1.0 - alpha) * v3(p.background)).extend(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Geometry, Samples, Volume};

    /// A 2×2×2 volume: value 10 on the x = 1 face, 0 on the x = 0 face; light 0.1·(corner + 1).
    fn cell() -> Scene {
        let values = (0..8)
            .map(|c| if c % 2 == 1 { 10.0 } else { 0.0 })
            .collect();
        let geometry = Geometry {
            spacing: [2.0, 1.0, 1.0],
            ..Geometry::default()
        };
        let volume = Volume::new([2, 2, 2], Samples::F32(values), geometry).unwrap();
        let light: Vec<f32> = (0..8).map(|c| 0.1 * (c as f32 + 1.0)).collect();
        Scene::new(&volume, Some(&light)).unwrap()
    }

    #[test]
    fn light_at_renormalises_over_the_corners_at_or_above_the_isovalue() {
        let scene = cell();
        // The cell's centre, x = 1 (physical, half of sx = 2): every corner weighs 1/8, and the
        // four on the x = 1 face (odd corners: light 0.2, 0.4, 0.6, 0.8) are at or above 5.
        let got = light_at(&scene, 5.0, &[[1.0, 0.5, 0.5]]).unwrap();
        assert!((got[0] - 0.5).abs() < 1e-6, "{got:?}");
        // At (0.5, 0, 0) the x weights are 3/4 (x = 0) and 1/4 (x = 1); only corner 1
        // (light 0.2) is material, so its renormalised weight is 1.
        let got = light_at(&scene, 5.0, &[[0.5, 0.0, 0.0]]).unwrap();
        assert!((got[0] - 0.2).abs() < 1e-6, "{got:?}");
        // An isovalue above every corner: all eight, trilinear (0.1·(1 + 1/4·1) at that point).
        let got = light_at(&scene, 20.0, &[[0.5, 0.0, 0.0]]).unwrap();
        assert!((got[0] - 0.125).abs() < 1e-6, "{got:?}");
    }

    #[test]
    fn light_at_needs_the_light_volume() {
        let mut scene = cell();
        scene.light.clear();
        assert!(light_at(&scene, 5.0, &[[0.0; 3]]).is_err());
    }
}
