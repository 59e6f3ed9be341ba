//! Rendering a volume with its light volume: isosurface ray casting and direct volume rendering,
//! shaded with the models of §3.4 (the paper's Fig. 2: vicinity values alone, diffuse plus
//! specular, and their product).
//!
//! Two renderers compute the same image: the WGSL kernel `shaders/render.wgsl` (`gpu::render`)
//! and its CPU mirror `cpu::render`, a loop over pixels calling the per-pixel function in f32
//! with the same operations in the same order. Both read a [`Frame`] (camera, shading, and the
//! [`RenderParams`] bytes the kernel gets) built once on the host; [`crate::Engine::render`]
//! picks the one of its backend. This module holds only the description of an image, so the
//! renderers depend on it and it on neither.
//!
//! What a ray does (SPEC "Grid": voxel (i, j, k) sits at (i·sx, j·sy, k·sz), so anisotropic
//! spacing keeps its aspect):
//! - The camera is orthographic, looking at the centre of the box spanned by the voxel centres,
//!   and frames the box's bounding sphere in the shorter image side (`zoom` scales that).
//! - Samples are trilinear in the values, scaled to [0, 1] by the volume's range (an affine map,
//!   so crossings are unchanged and f32 holds any input), every `step` voxel widths along the ray.
//! - Isosurface: the first sample at or above the isovalue after one below it (a ray that enters
//!   the box inside the material shows it only after leaving it), refined by bisection between
//!   the two samples. Normals are the trilinearly interpolated SPEC gradients (central
//!   differences), N = −g/|g| turned towards the viewer. Ẽ at the hit is interpolated
//!   trilinearly over the cell's corners at or above the isovalue, their weights renormalised: a
//!   corner below it measured its light against its own, lower value, so the surface's own
//!   material occludes it (an air voxel over a flat face holds Ẽ near 0 and would halve the
//!   face's Ẽ = 1). Volume rendering interpolates over all eight corners.
//! - Volume rendering: a 1-D transfer function ([`crate::tf`]) tabulated at [`TF_SIZE`] entries over
//!   the value range; opacity is per voxel width and corrected for the step; front-to-back
//!   compositing stops once the opacity reaches [`OPAQUE`].
//! - Shading with L towards the light, V towards the viewer, H = (L + V)/|L + V|, Ẽ the light
//!   volume (SPEC §3.4): phong I = k_d·(N·L)⁺ + k_s·(N·H)ⁿ; vicinity I = Ẽ; modulated
//!   I = Ẽ·k_d·(N·L)⁺ + Ẽⁿ·k_s·(N·H)ⁿ; separate I = k_e·Ẽ + k_d·(N·L)⁺ + k_s·(N·H)ⁿ (clamped to 1).
//!   The specular term is 0 where N·L ≤ 0. A sample with a zero gradient takes N = V.

pub mod figure;
pub mod font;
pub mod presets;

use crate::error::{Error, Result};
use crate::tf::TransferFunction;
use crate::volume::Volume;

/// Entries of the tabulated transfer function.
pub const TF_SIZE: usize = 1024;
/// Accumulated opacity at which front-to-back compositing stops.
pub const OPAQUE: f32 = 0.99;
/// Bisection steps refining an isosurface crossing between two samples (2⁻¹² of a step).
pub const REFINE_STEPS: u32 = 12;
/// Most samples along one ray; a finer step is widened to keep within it (lavapipe ends an
/// invocation's loops after 65 535 iterations in all, see `gpu`).
pub const MAX_STEPS: u32 = 16_384;

/// How a surface point is lit (§3.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shading {
    /// Diffuse plus specular: I = k_d·N·L + k_s·(N·H)ⁿ.
    Phong,
    /// The vicinity value alone: I = Ẽ.
    Vicinity,
    /// The paper's model: I = Ẽ·k_d·N·L + Ẽⁿ·k_s·(N·H)ⁿ.
    Modulated,
    /// Uniform light as its own term: I = k_e·Ẽ + k_d·N·L + k_s·(N·H)ⁿ.
    Separate,
}

impl Shading {
    fn code(self) -> u32 {
        match self {
            Shading::Phong => 0,
            Shading::Vicinity => 1,
            Shading::Modulated => 2,
            Shading::Separate => 3,
        }
    }

    /// Whether the model reads the light volume.
    pub fn needs_light(self) -> bool {
        self != Shading::Phong
    }

    /// The caption of a figure panel.
    pub fn label(self) -> &'static str {
        match self {
            Shading::Phong => "DIFFUSE + SPECULAR",
            Shading::Vicinity => "VICINITY VALUES",
            Shading::Modulated => "VICINITY SHADING",
            Shading::Separate => "SEPARATE (KE)",
        }
    }
}

/// What a ray looks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    /// The isosurface at this value.
    Iso(f64),
    /// Direct volume rendering through a transfer function.
    Volume(TransferFunction),
}

impl Mode {
    /// The voxels a view in this mode samples: what a light volume for it must compute.
    pub fn needed(&self) -> crate::subset::Needed {
        use crate::subset::Needed;
        match self {
            Mode::Iso(v) => Needed::Values(vec![[*v, *v]]),
            Mode::Volume(tf) => Needed::Values(tf.visible_ranges()),
        }
    }
}

/// Camera and image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Degrees about the volume's z axis, from +x towards +y.
    pub azimuth: f64,
    /// Degrees from the xy-plane towards +z (90 looks down −z).
    pub elevation: f64,
    /// Degrees the image turns clockwise about the view direction (180 turns a volume whose
    /// z axis points down, such as `headsq`, upright).
    pub roll: f64,
    /// 1 frames the volume's bounding sphere in the shorter image side; 2 shows half as much.
    pub zoom: f64,
    pub width: u32,
    pub height: u32,
}

impl Default for View {
    fn default() -> Self {
        View {
            azimuth: -90.0,
            elevation: 10.0,
            roll: 0.0,
            zoom: 1.0,
            width: 400,
            height: 400,
        }
    }
}

/// The light source and the shading coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lighting {
    /// Degrees of the light to the right of the view direction (0: from the camera).
    pub azimuth: f64,
    /// Degrees of the light above the view direction.
    pub elevation: f64,
    pub k_e: f64,
    pub k_d: f64,
    pub k_s: f64,
    /// Specular exponent n.
    pub shininess: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting {
            azimuth: -25.0,
            elevation: 25.0,
            k_e: 0.5,
            k_d: 0.8,
            k_s: 0.3,
            shininess: 24.0,
        }
    }
}

/// Everything an image depends on besides the volumes.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    pub mode: Mode,
    pub shading: Shading,
    pub view: View,
    pub lighting: Lighting,
    /// Sample spacing along a ray, in voxel widths.
    pub step: f64,
    /// Colour of an isosurface (linear RGB in [0, 1]).
    pub surface: [f32; 3],
    pub background: [f32; 3],
}

impl RenderOptions {
    /// Checks what does not depend on the scene (image size, view, step, lighting), so a caller
    /// can refuse bad options before computing a light volume for them.
    pub fn validate(&self) -> Result<()> {
        let v = &self.view;
        let l = &self.lighting;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if v.width == 0 || v.height == 0 || v.width > 8192 || v.height > 8192 {
            return Err(Error::InvalidParameter(format!(
                "image size {}×{} must be 1..8192 on each side",
                v.width, v.height
            )));
        }
        if !positive(v.zoom)
            || ![v.azimuth, v.elevation, v.roll]
                .iter()
                .all(|a| a.is_finite())
        {
            return Err(Error::InvalidParameter(format!(
                "view {},{} roll {} zoom {}: angles must be finite and zoom positive",
                v.azimuth, v.elevation, v.roll, v.zoom
            )));
        }
        if !positive(self.step) {
            return Err(Error::InvalidParameter(format!(
                "ray step {} must be positive",
                self.step
            )));
        }
        let coeffs = [l.k_e, l.k_d, l.k_s];
        if coeffs.iter().any(|&k| !(k.is_finite() && k >= 0.0)) || !positive(l.shininess) {
            return Err(Error::InvalidParameter(format!(
                "k_e {}, k_d {}, k_s {} must be finite and ≥ 0, n {} positive",
                l.k_e, l.k_d, l.k_s, l.shininess
            )));
        }
        if !l.azimuth.is_finite() || !l.elevation.is_finite() {
            return Err(Error::InvalidParameter(
                "light angles must be finite".into(),
            ));
        }
        Ok(())
    }
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            mode: Mode::Iso(0.5),
            shading: Shading::Modulated,
            view: View::default(),
            lighting: Lighting::default(),
            step: 0.5,
            surface: [1.0, 1.0, 1.0],
            background: [0.0, 0.0, 0.0],
        }
    }
}

/// Per-image constants, byte for byte the WGSL `RenderParams` of `shaders/shared/params.wgsl`.
/// Keep in sync: `tests/gpu_layout.rs` checks sizes and offsets against naga's layout.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(feature = "gpu", derive(bytemuck::Pod, bytemuck::Zeroable))]
pub struct RenderParams {
    pub width: u32,
    pub height: u32,
    /// 0: isosurface, 1: volume rendering.
    pub mode: u32,
    /// 0 phong, 1 vicinity, 2 modulated, 3 separate.
    pub shading: u32,
    pub nx: u32,
    pub ny: u32,
    pub nz: u32,
    pub max_steps: u32,
    /// sx, sy, sz, and the step along a ray (physical).
    pub spacing: [f32; 4],
    /// (n − 1)·s per axis (the box of voxel centres), and the voxel width w.
    pub extent: [f32; 4],
    /// Centre of the image plane, and the far end of every ray (t).
    pub plane: [f32; 4],
    /// Half the view's width along the image's x axis.
    pub right: [f32; 4],
    /// Half the view's height along the image's y axis (up).
    pub up: [f32; 4],
    /// Unit view direction, and the isovalue scaled to [0, 1].
    pub forward: [f32; 4],
    /// Unit direction towards the light, and the specular exponent n.
    pub light: [f32; 4],
    /// k_e, k_d, k_s, and the refinement steps of a crossing.
    pub coeffs: [f32; 4],
    pub background: [f32; 4],
    pub surface: [f32; 4],
}

/// A volume prepared for rendering: values scaled to [0, 1] in f32, Ẽ in f32.
#[derive(Debug, Clone)]
pub struct Scene {
    pub dims: [usize; 3],
    pub spacing: [f64; 3],
    /// (ρ − min)/(max − min), x fastest (all 0 for a constant volume).
    pub values: Vec<f32>,
    /// Ẽ per voxel; empty when rendering without a light volume (phong only).
    pub light: Vec<f32>,
    /// The value range the scaling maps to [0, 1].
    pub range: [f64; 2],
}

impl Scene {
    /// Prepares `volume` and, when given, its light volume (the same sizes).
    pub fn new(volume: &Volume, light: Option<&[f32]>) -> Result<Scene> {
        let dims = volume.dims();
        if dims.iter().any(|&n| n < 2) {
            return Err(Error::InvalidVolume(format!(
                "rendering needs at least 2 voxels along every axis, not {}×{}×{}",
                dims[0], dims[1], dims[2]
            )));
        }
        volume.check_finite()?;
        let (lo, hi) = volume
            .samples()
            .range()
            .expect("a finite, non-empty volume has a range");
        let values = volume.samples().to_f64();
        let scaled = values.iter().map(|&v| unit(v, lo, hi) as f32).collect();
        let light = match light {
            Some(l) if l.len() != values.len() => {
                return Err(Error::InvalidVolume(format!(
                    "the light volume has {} voxels but the volume {}",
                    l.len(),
                    values.len()
                )))
            }
            Some(l) => l.to_vec(),
            None => Vec::new(),
        };
        Ok(Scene {
            dims,
            spacing: volume.spacing(),
            values: scaled,
            light,
            range: [lo, hi],
        })
    }

    /// A value of the volume on the [0, 1] scale the renderers use.
    pub fn scaled(&self, value: f64) -> f64 {
        unit(value, self.range[0], self.range[1])
    }
}

/// (v − lo)/(hi − lo), halving first: the difference of two finite f64 can overflow.
fn unit(v: f64, lo: f64, hi: f64) -> f64 {
    let span = 0.5 * hi - 0.5 * lo;
    if span > 0.0 {
        (0.5 * v - 0.5 * lo) / span
    } else {
        0.0
    }
}

/// The host-side plan of one image: its parameters and transfer-function table.
#[derive(Debug, Clone)]
pub struct Frame {
    pub params: RenderParams,
    /// RGBA at [`TF_SIZE`] evenly spaced scaled values (one transparent entry for isosurfaces).
    pub table: Vec<[f32; 4]>,
}

impl Frame {
    pub fn new(scene: &Scene, options: &RenderOptions) -> Result<Frame> {
        options.validate()?;
        let v = &options.view;
        let l = &options.lighting;
        if options.shading.needs_light() && scene.light.is_empty() {
            return Err(Error::InvalidParameter(format!(
                "{:?} shading needs a light volume",
                options.shading
            )));
        }
        let (mode, iso, table) = match &options.mode {
            Mode::Iso(value) => {
                if !value.is_finite() {
                    return Err(Error::InvalidParameter(format!(
                        "isovalue {value} must be finite"
                    )));
                }
                (0, scene.scaled(*value), vec![[0.0; 4]])
            }
            Mode::Volume(tf) if tf.points.is_empty() => {
                return Err(Error::InvalidParameter(
                    "a transfer function needs at least one control point".into(),
                ))
            }
            Mode::Volume(tf) => (1, 0.0, tabulate(tf, scene)),
        };

        let s = scene.spacing;
        let ext: [f64; 3] = std::array::from_fn(|a| (scene.dims[a] - 1) as f64 * s[a]);
        let w = s[0].min(s[1]).min(s[2]);
        let radius = 0.5 * (ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]).sqrt();
        let (az, el) = (v.azimuth.to_radians(), v.elevation.to_radians());
        let to_camera = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        let forward = to_camera.map(|c| -c);
        let level = [-az.sin(), az.cos(), 0.0];
        let level_up = cross(level, forward);
        // Turning the image clockwise by `roll` turns the camera's axes anticlockwise.
        let (sr, cr) = v.roll.to_radians().sin_cos();
        let right: [f64; 3] = std::array::from_fn(|a| cr * level[a] + sr * level_up[a]);
        let up: [f64; 3] = std::array::from_fn(|a| cr * level_up[a] - sr * level[a]);
        let half = radius / v.zoom;
        let (fw, fh) = (v.width as f64, v.height as f64);
        let half_w = half * (fw / fh).max(1.0);
        let half_h = half * (fh / fw).max(1.0);
        let centre = ext.map(|e| 0.5 * e);
        let plane: [f64; 3] = std::array::from_fn(|a| centre[a] - 2.0 * radius * forward[a]);
        let (laz, lel) = (l.azimuth.to_radians(), l.elevation.to_radians());
        let towards_light: [f64; 3] = std::array::from_fn(|a| {
            lel.cos() * laz.cos() * to_camera[a]
                + lel.cos() * laz.sin() * right[a]
                + lel.sin() * up[a]
        });
        let diagonal = 2.0 * radius;
        let step = (options.step * w).max(diagonal / MAX_STEPS as f64);
        let v4 = |x: [f64; 3], w: f64| [x[0] as f32, x[1] as f32, x[2] as f32, w as f32];
        let c3 = |c: [f32; 3]| [c[0], c[1], c[2], 1.0];
        Ok(Frame {
            params: RenderParams {
                width: v.width,
                height: v.height,
                mode,
                shading: options.shading.code(),
                nx: scene.dims[0] as u32,
                ny: scene.dims[1] as u32,
                nz: scene.dims[2] as u32,
                max_steps: MAX_STEPS,
                spacing: v4(s, step),
                extent: v4(ext, w),
                plane: v4(plane, 4.0 * radius),
                right: v4(right.map(|c| c * half_w), 0.0),
                up: v4(up.map(|c| c * half_h), 0.0),
                forward: v4(forward, iso),
                light: v4(towards_light, l.shininess),
                coeffs: [
                    l.k_e as f32,
                    l.k_d as f32,
                    l.k_s as f32,
                    REFINE_STEPS as f32,
                ],
                background: c3(options.background),
                surface: c3(options.surface),
            },
            table,
        })
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The transfer function at [`TF_SIZE`] evenly spaced values of the scene's range.
fn tabulate(tf: &TransferFunction, scene: &Scene) -> Vec<[f32; 4]> {
    let [lo, hi] = scene.range;
    let p = &tf.points;
    (0..TF_SIZE)
        .map(|i| {
            let x = lo + (hi - lo) * i as f64 / (TF_SIZE - 1) as f64;
            let k = p.partition_point(|q| q.value <= x);
            let (rgb, a) = if k == 0 {
                (p[0].color, p[0].opacity)
            } else if k == p.len() {
                (p[k - 1].color, p[k - 1].opacity)
            } else {
                let (q0, q1) = (&p[k - 1], &p[k]);
                let t = if q1.value > q0.value {
                    (x - q0.value) / (q1.value - q0.value)
                } else {
                    1.0
                };
                let lerp = |a: f64, b: f64| a + (b - a) * t;
                (
                    std::array::from_fn(|c| lerp(q0.color[c], q1.color[c])),
                    lerp(q0.opacity, q1.opacity),
                )
            };
            [rgb[0] as f32, rgb[1] as f32, rgb[2] as f32, a as f32]
        })
        .collect()
}

/// An image of linear RGBA in [0, 1], row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[f32; 4]>,
}

impl Image {
    /// 8-bit RGB, each channel rounded from [0, 1].
    pub fn to_rgb8(&self) -> Vec<u8> {
        self.pixels
            .iter()
            .flat_map(|p| [p[0], p[1], p[2]].map(quantize))
            .collect()
    }
}

/// A channel in [0, 1] as 8 bits.
pub fn quantize(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0).round() as u8
}
