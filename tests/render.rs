//! The renderers: scenes with a known image (closed forms derived here), the paper's panels on a
//! well and a flat face, and the GPU kernel against its CPU mirror on a real CT. With CI=true a
//! missing GPU adapter is a failure, never a silent skip.

mod common;

use glam::DVec3;
use vicinity::render::{figure, Frame, Image, Lighting, Mode, RenderOptions, Scene, Shading, View};
use vicinity::synthetic::field;
use vicinity::{Params, Radius};

fn options(mode: Mode, shading: Shading, view: View) -> RenderOptions {
    RenderOptions {
        mode,
        shading,
        view,
        lighting: Lighting {
            azimuth: 0.0,
            elevation: 0.0,
            k_d: 1.0,
            k_s: 0.0,
            ..Lighting::default()
        },
        ..RenderOptions::default()
    }
}

fn render_cpu(scene: &Scene, options: &RenderOptions) -> Image {
    vicinity::cpu::render::render(scene, &Frame::new(scene, options).unwrap())
}

fn grey(image: &Image, x: u32, y: u32) -> f32 {
    image.pixels[(y * image.width + x) as usize][0]
}

/// Writes the image under target/test-artifacts/ and returns the path, for failure messages.
fn artifact(name: &str, image: &Image) -> String {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.png"));
    figure::write_png(&path, &figure::to_rgb_image(image)).unwrap();
    path.display().to_string()
}

/// A ball of radius R under a headlight, orthographic: the hit at image radius ρ has
/// N·L = √(1 − ρ²/R²), so the image is brightest at the centre and falls off as that closed form.
/// The field is the signed distance R − |p − c|, whose trilinear interpolation and central
/// differences are exact up to O(h²/R): 0.03 at R = 18 voxels, away from the rim.
#[test]
fn ball_under_a_headlight_follows_the_closed_form() {
    let (n, radius) = (48usize, 18.0);
    let centre = DVec3::splat((n - 1) as f64 / 2.0);
    let volume = field([n; 3], |p| radius - (p - centre).length());
    let scene = Scene::new(&volume, None).unwrap();
    let size = 97;
    for (azimuth, elevation) in [(0.0, 0.0), (37.0, 21.0), (-120.0, -60.0), (0.0, 90.0)] {
        let view = View {
            azimuth,
            elevation,
            width: size,
            height: size,
            ..View::default()
        };
        let image = render_cpu(&scene, &options(Mode::Iso(0.0), Shading::Phong, view));
        let frame = Frame::new(&scene, &options(Mode::Iso(0.0), Shading::Phong, view)).unwrap();
        let half = (frame.params.right[0].powi(2)
            + frame.params.right[1].powi(2)
            + frame.params.right[2].powi(2))
        .sqrt() as f64;
        let mut brightest = (0.0f32, 0, 0);
        let mut worst = 0.0f64;
        for y in 0..size {
            for x in 0..size {
                let i = grey(&image, x, y);
                if i > brightest.0 {
                    brightest = (i, x, y);
                }
                let sx = (2.0 * (x as f64 + 0.5) / size as f64 - 1.0) * half;
                let sy = (1.0 - 2.0 * (y as f64 + 0.5) / size as f64) * half;
                let rho = (sx * sx + sy * sy).sqrt() / radius;
                if rho < 0.9 {
                    worst = worst.max((i as f64 - (1.0 - rho * rho).sqrt()).abs());
                } else if rho > 1.05 {
                    assert_eq!(i, 0.0, "({x}, {y}) outside the ball is background");
                }
            }
        }
        let path = artifact(&format!("ball-{azimuth}-{elevation}"), &image);
        assert!(
            worst < 0.03,
            "view {azimuth},{elevation}: off the closed form by {worst} ({path})"
        );
        let (_, bx, by) = brightest;
        let c = size / 2;
        assert!(
            bx.abs_diff(c) <= 1 && by.abs_diff(c) <= 1,
            "view {azimuth},{elevation}: brightest at ({bx}, {by}), not the centre ({path})"
        );
    }
}

/// The least Ẽ of a voxel on a flat face, derived as in `tests/continuum.rs`: nothing lies above
/// the face, so only directions whose discrete line runs along the face's own voxel layer past
/// the step heuristic's 3 voxel widths are blocked. Such a line stays in the layer for at most
/// 1/m steps (m the slope towards the normal), so it needs m < 1/3: elevation below atan(1/3),
/// which carries sin²(atan(1/3)) = 0.1 of Σ c over the hemisphere.
const FLAT_FACE_MIN: f32 = 0.9;

/// A slab with a cylindrical well in its top face, seen from above under a headlight. The flat
/// top has Ẽ ≈ 1 (at least [`FLAT_FACE_MIN`]); the well's bottom sees the sky only through the
/// opening (half-angle atan(6/12), sin²α = 0.2 of the light), so Ẽ there is far lower. Phong sees
/// two flat faces facing the light: equal.
#[test]
fn a_well_is_dark_at_the_bottom_in_vicinity_but_not_in_phong() {
    let dims = [41, 41, 30];
    let (centre, a, top, bottom) = (DVec3::new(20.0, 20.0, 0.0), 6.0, 22.0, 10.0);
    let volume = field(dims, |p| {
        let d = DVec3::new(p.x - centre.x, p.y - centre.y, 0.0).length();
        let solid = p.z <= top && (p.z <= bottom || d > a);
        solid as u8 as f64
    });
    let params = Params {
        directions: 642,
        radius: Radius::Voxels(40.0),
        ..Params::default()
    };
    let light = vicinity::compute(&volume, &params).unwrap();
    let scene = Scene::new(&volume, Some(&light.values)).unwrap();
    let view = View {
        azimuth: 0.0,
        elevation: 90.0,
        width: 121,
        height: 121,
        zoom: 1.5,
        ..View::default()
    };
    let mode = Mode::Iso(0.5);
    let vicinity = render_cpu(&scene, &options(mode.clone(), Shading::Vicinity, view));
    let phong = render_cpu(&scene, &options(mode.clone(), Shading::Phong, view));
    let modulated = render_cpu(&scene, &options(mode, Shading::Modulated, view));
    let paths = [
        artifact("well-vicinity", &vicinity),
        artifact("well-phong", &phong),
    ];
    // Image centre: the well's axis. Rim: the top face, half-way from the well to the edge.
    let frame = Frame::new(&scene, &options(Mode::Iso(0.5), Shading::Phong, view)).unwrap();
    let half = frame
        .params
        .right
        .iter()
        .take(3)
        .map(|c| c * c)
        .sum::<f32>()
        .sqrt() as f64;
    let pixels_per_voxel = 121.0 / (2.0 * half);
    let c = 60;
    let rim = c + ((a + 7.0) * pixels_per_voxel) as u32;
    let at = |image: &Image| (grey(image, c, c), grey(image, rim, c), grey(image, c, rim));
    let (v_bottom, v_rim, v_rim2) = at(&vicinity);
    let (p_bottom, p_rim, _) = at(&phong);
    let (m_bottom, m_rim, _) = at(&modulated);
    eprintln!("well: vicinity bottom {v_bottom} rim {v_rim} {v_rim2}; phong {p_bottom} {p_rim}");
    assert!(
        v_rim >= FLAT_FACE_MIN && v_rim2 >= FLAT_FACE_MIN,
        "flat top Ẽ = {v_rim}, {v_rim2} ({paths:?})"
    );
    assert!(v_bottom < 0.7, "well bottom Ẽ = {v_bottom} ({paths:?})");
    assert!(
        (p_bottom - p_rim).abs() < 0.01 && p_rim > 0.99,
        "phong bottom {p_bottom} rim {p_rim} ({paths:?})"
    );
    // Modulated = Ẽ·k_d·N·L with N·L = 1 on both faces.
    assert!((m_bottom - v_bottom).abs() < 0.01 && (m_rim - v_rim).abs() < 0.01);

    // Every model at once on the two faces, under the headlight (N·L = N·H = 1 on a face that
    // looks up at the camera), with a specular term: the closed forms of SPEC §3.4 in terms of
    // the vicinity panel's Ẽ. Tolerance 0.01: the faces' normals are exact up to f32 rounding.
    let lighting = Lighting {
        azimuth: 0.0,
        elevation: 0.0,
        k_e: 0.3,
        k_d: 0.4,
        k_s: 0.2,
        shininess: 8.0,
    };
    let shaded = |shading| {
        let o = RenderOptions {
            lighting,
            ..options(Mode::Iso(0.5), shading, view)
        };
        at(&render_cpu(&scene, &o))
    };
    for (e, phong, modulated, separate) in [
        (
            v_bottom,
            shaded(Shading::Phong).0,
            shaded(Shading::Modulated).0,
            shaded(Shading::Separate).0,
        ),
        (
            v_rim,
            shaded(Shading::Phong).1,
            shaded(Shading::Modulated).1,
            shaded(Shading::Separate).1,
        ),
    ] {
        assert!((phong - 0.6).abs() < 0.01, "phong {phong}");
        let want = e * 0.4 + e.powf(8.0) * 0.2;
        assert!(
            (modulated - want).abs() < 0.01,
            "modulated {modulated}, Ẽ {e}: {want}"
        );
        let want = 0.3 * e + 0.6;
        assert!(
            (separate - want).abs() < 0.01,
            "separate {separate}, Ẽ {e}: {want}"
        );
    }
}

/// A half-space z ≤ h seen from above at an angle: Ẽ ≈ 1 over its whole face (at least
/// [`FLAT_FACE_MIN`]), and exactly 1 where the face is seen at a voxel whose lines all leave it.
#[test]
fn a_flat_top_face_has_full_light() {
    let volume = field([24, 24, 24], |p| (p.z <= 12.0) as u8 as f64);
    let params = Params {
        directions: 162,
        ..Params::default()
    };
    let light = vicinity::compute(&volume, &params).unwrap();
    let scene = Scene::new(&volume, Some(&light.values)).unwrap();
    let view = View {
        azimuth: 30.0,
        elevation: 60.0,
        width: 64,
        height: 64,
        zoom: 2.0,
        ..View::default()
    };
    let image = render_cpu(&scene, &options(Mode::Iso(0.5), Shading::Vicinity, view));
    let path = artifact("flat-top", &image);
    let lit: Vec<f32> = image
        .pixels
        .iter()
        .map(|p| p[0])
        .filter(|&g| g > 0.0)
        .collect();
    assert!(lit.len() > 64 * 64 / 2, "the face fills the view ({path})");
    let darkest = lit.iter().cloned().fold(1.0f32, f32::min);
    let mean = lit.iter().sum::<f32>() / lit.len() as f32;
    eprintln!("flat face: darkest {darkest}, mean {mean}");
    assert!(
        darkest >= FLAT_FACE_MIN,
        "darkest Ẽ on the face {darkest} ({path})"
    );
}

/// Anisotropic spacing keeps the physical aspect: a ball of radius 15 mm sampled at
/// 1 × 1.5 × 3 mm renders as a disc 30 mm across in both image directions, from the side and
/// from above (a voxel-index aspect would make it 1.5 or 3 times taller than wide).
#[test]
fn anisotropic_spacing_keeps_the_aspect() {
    let spacing = [1.0, 1.5, 3.0];
    let dims = [40, 27, 14];
    let centre = DVec3::new(19.5, 13.0 * 1.5, 6.5 * 3.0);
    let samples = field(dims, |p| {
        let q = DVec3::new(p.x * spacing[0], p.y * spacing[1], p.z * spacing[2]);
        15.0 - (q - centre).length()
    });
    let volume = vicinity::Volume::new(
        dims,
        samples.samples().clone(),
        vicinity::Geometry {
            spacing,
            ..vicinity::Geometry::default()
        },
    )
    .unwrap();
    let scene = Scene::new(&volume, None).unwrap();
    for (azimuth, elevation) in [(0.0, 0.0), (90.0, 0.0), (0.0, 90.0)] {
        let view = View {
            azimuth,
            elevation,
            width: 120,
            height: 120,
            ..View::default()
        };
        // A green background tells a ray that missed from a hit lit at a grazing angle (black).
        let o = RenderOptions {
            background: [0.0, 1.0, 0.0],
            ..options(Mode::Iso(0.0), Shading::Phong, view)
        };
        let image = render_cpu(&scene, &o);
        let lit = |x: u32, y: u32| image.pixels[(y * 120 + x) as usize][1] != 1.0;
        let columns = (0..120).filter(|&x| (0..120).any(|y| lit(x, y))).count();
        let rows = (0..120).filter(|&y| (0..120).any(|x| lit(x, y))).count();
        let path = artifact(&format!("aspect-{azimuth}-{elevation}"), &image);
        // 30 mm across at 120 px per 2·33.77 mm: pixel centres within ±26.65 px of the
        // centre, 54 of them. The interpolated field's silhouette lies up to ~0.1 mm inside the
        // sphere, so a pixel whose centre is that close to the edge may drop on each side.
        for (what, n) in [("columns", columns), ("rows", rows)] {
            assert!(
                (52..=54).contains(&n),
                "view {azimuth},{elevation}: {n} {what}, not 54 ± 2 ({path})"
            );
        }
    }
}

#[test]
fn bad_options_are_refused() {
    let volume = field([4, 4, 4], |p| p.x);
    let scene = Scene::new(&volume, None).unwrap();
    let base = options(Mode::Iso(1.0), Shading::Phong, View::default());
    let cases = [
        RenderOptions {
            shading: Shading::Modulated,
            ..base.clone()
        },
        RenderOptions {
            mode: Mode::Iso(f64::NAN),
            ..base.clone()
        },
        RenderOptions {
            step: 0.0,
            ..base.clone()
        },
        RenderOptions {
            view: View {
                width: 0,
                ..View::default()
            },
            ..base.clone()
        },
        RenderOptions {
            view: View {
                zoom: -1.0,
                ..View::default()
            },
            ..base.clone()
        },
    ];
    for case in cases {
        let e = Frame::new(&scene, &case).unwrap_err().to_string();
        assert!(e.contains("invalid parameter"), "{e}");
    }
    let flat = field([1, 8, 8], |p| p.y);
    assert!(Scene::new(&flat, None)
        .unwrap_err()
        .to_string()
        .contains("at least 2 voxels"));
    let nan = field([3, 3, 3], |p| if p.x == 1.0 { f64::NAN } else { 0.0 });
    assert!(Scene::new(&nan, None)
        .unwrap_err()
        .to_string()
        .contains("voxel (1, 0, 0)"));
    assert!(Scene::new(&volume, Some(&[1.0; 5])).is_err());
}

#[cfg(feature = "gpu")]
mod gpu {
    use super::common::gpu;
    use super::*;
    use vicinity::gpu::render::Renderer;
    use vicinity::gpu::Gpu;
    use vicinity::render::RenderParams;
    use vicinity::tf::TransferFunction;

    /// Bounds between the renderers: the mean of |Δ| over all 8-bit channels below 1/255, and no
    /// channel off by more than 1/255. The kernel and its mirror run the same f32 operations; they
    /// differ only by rounding (fused multiply-adds, sqrt, pow), which moves a channel across a
    /// rounding boundary of the 8-bit output at most.
    const MEAN_BOUND: f64 = 1.0 / 255.0;
    const MAX_BOUND: u8 = 1;

    fn compare(gpu: &Gpu, name: &str, scene: &Scene, options: &RenderOptions) -> (f64, u8, f64) {
        let frame = Frame::new(scene, options).unwrap();
        let a = vicinity::cpu::render::render(scene, &frame);
        let b = vicinity::gpu::render::render(gpu, scene, &frame).unwrap();
        let (qa, qb) = (a.to_rgb8(), b.to_rgb8());
        let diffs: Vec<u8> = qa.iter().zip(&qb).map(|(x, y)| x.abs_diff(*y)).collect();
        let mean = diffs.iter().map(|&d| d as f64).sum::<f64>() / diffs.len() as f64 / 255.0;
        let max = diffs.iter().copied().max().unwrap_or(0);
        let over = diffs.iter().filter(|&&d| d > 2).count() as f64 / diffs.len() as f64;
        if mean >= MEAN_BOUND || max > MAX_BOUND {
            eprintln!(
                "{name}: mean {mean:.2e}, max {max}/255, {over:.2e} above 2/255: {} {}",
                artifact(&format!("{name}-cpu"), &a),
                artifact(&format!("{name}-gpu"), &b)
            );
        }
        (mean, max, over)
    }

    /// The built-in CT head (the real `headsq`), isosurfaces of skin and bone and a volume
    /// rendering, every shading model, two views: GPU and CPU agree within the bounds above.
    #[test]
    fn gpu_and_cpu_renderers_agree_on_a_real_ct() {
        let Some(gpu) = gpu() else { return };
        let bytes =
            std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/data/headsq.nrrd")).unwrap();
        let volume =
            vicinity::io::nrrd::read_bytes(std::path::Path::new("headsq"), &bytes).unwrap();
        let params = Params {
            directions: 42,
            backend: vicinity::Backend::Cpu,
            ..Params::default()
        };
        let light = vicinity::compute(&volume, &params).unwrap();
        let scene = Scene::new(&volume, Some(&light.values)).unwrap();
        let tf = TransferFunction::parse("400 0\n600 0.3 0.9 0.7 0.6\n1100 0.3\n1300 0.9 1 1 1")
            .unwrap();
        let mut worst = (0.0f64, 0u8, 0.0f64);
        for (m, mode) in [Mode::Iso(500.0), Mode::Iso(1150.0), Mode::Volume(tf)]
            .into_iter()
            .enumerate()
        {
            for shading in [
                Shading::Phong,
                Shading::Vicinity,
                Shading::Modulated,
                Shading::Separate,
            ] {
                for (azimuth, elevation, roll) in [(-90.0, 10.0, 180.0), (35.0, -40.0, 0.0)] {
                    let options = RenderOptions {
                        mode: mode.clone(),
                        shading,
                        view: View {
                            azimuth,
                            elevation,
                            roll,
                            width: 96,
                            height: 80,
                            zoom: 1.2,
                        },
                        ..RenderOptions::default()
                    };
                    let name = format!("headsq-{m}-{shading:?}-{azimuth}");
                    let (mean, max, over) = compare(&gpu, &name, &scene, &options);
                    assert!(mean < MEAN_BOUND, "{name}: mean {mean}");
                    assert!(max <= MAX_BOUND, "{name}: a channel {max}/255 off");
                    worst = (worst.0.max(mean), worst.1.max(max), worst.2.max(over));
                }
            }
        }
        eprintln!(
            "worst: mean {:.2e}, max {}/255, {:.2e} of channels above 2/255",
            worst.0, worst.1, worst.2
        );
    }

    /// A resident renderer, as a viewer holds one: frame after frame (other isovalues, views and
    /// sizes, a volume rendering, then a new light volume) each equals a fresh render of the same
    /// frame bit for bit, and the CPU mirror within the bounds above. The scene is uploaded once:
    /// a frame writes only its parameters and table, a new light volume only itself.
    #[test]
    fn a_resident_renderer_draws_each_frame_as_a_fresh_one() {
        let Some(gpu) = gpu() else { return };
        let n = 32usize;
        let centre = DVec3::new(15.5, 15.5, 12.0);
        // A ball on a slab: the slab shades the ball's underside, so the light volume matters.
        let volume = field([n; 3], |p| {
            let ball = 9.0 - (p - centre).length();
            let slab = 3.0 - p.z;
            ball.max(slab)
        });
        let light_of = |directions| {
            let params = Params {
                directions,
                radius: Radius::Voxels(12.0),
                backend: vicinity::Backend::Cpu,
                ..Params::default()
            };
            vicinity::compute(&volume, &params).unwrap().values
        };
        let (coarse, fine) = (light_of(12), light_of(42));
        let scene = Scene::new(&volume, Some(&coarse)).unwrap();
        let fine_scene = Scene::new(&volume, Some(&fine)).unwrap();
        let tf = TransferFunction::parse("-2 0\n0 0.6 1 0.8 0.6\n9 0.9").unwrap();
        let view = |azimuth, elevation, width, height| View {
            azimuth,
            elevation,
            width,
            height,
            ..View::default()
        };
        let frames = [
            (Mode::Iso(0.0), Shading::Modulated, view(30.0, 20.0, 48, 40)),
            (Mode::Iso(4.0), Shading::Modulated, view(30.0, 20.0, 48, 40)),
            (Mode::Iso(4.0), Shading::Phong, view(-60.0, 45.0, 48, 40)),
            (
                Mode::Volume(tf),
                Shading::Vicinity,
                view(-60.0, 45.0, 33, 57),
            ),
            (
                Mode::Iso(0.0),
                Shading::Separate,
                view(100.0, -30.0, 64, 64),
            ),
        ];
        let voxels = (n * n * n) as u64;
        let mut renderer = Renderer::new(&gpu, &scene).unwrap();
        let mut expected_bytes = 2 * 4 * voxels;
        assert_eq!(renderer.bytes_uploaded(), expected_bytes);
        let mut images: Vec<Image> = Vec::new();
        for (i, (mode, shading, view)) in frames.iter().enumerate() {
            let options = RenderOptions {
                mode: mode.clone(),
                shading: *shading,
                view: *view,
                ..RenderOptions::default()
            };
            let frame = Frame::new(&scene, &options).unwrap();
            let resident = renderer.image(&gpu, &frame).unwrap();
            let fresh = vicinity::gpu::render::render(&gpu, &scene, &frame).unwrap();
            assert!(resident == fresh, "frame {i} differs from a fresh render");
            let (mean, max, _) = compare(&gpu, &format!("resident-{i}"), &scene, &options);
            assert!(
                mean < MEAN_BOUND && max <= MAX_BOUND,
                "frame {i}: {mean} {max}"
            );
            expected_bytes += (std::mem::size_of::<RenderParams>() + 16 * frame.table.len()) as u64;
            assert_eq!(renderer.bytes_uploaded(), expected_bytes, "frame {i}");
            images.push(resident);
        }
        // The parameters do reach the kernel: the isovalue alone changes the image.
        assert!(
            images[0] != images[1],
            "iso 0 and iso 4 drew the same image"
        );

        // The finer light volume replaces the coarse one in place.
        renderer.set_light(&gpu, &fine).unwrap();
        expected_bytes += 4 * voxels;
        let options = RenderOptions::default();
        let options = RenderOptions {
            mode: Mode::Iso(0.0),
            view: view(30.0, 20.0, 48, 40),
            ..options
        };
        let frame = Frame::new(&fine_scene, &options).unwrap();
        let resident = renderer.image(&gpu, &frame).unwrap();
        let fresh = vicinity::gpu::render::render(&gpu, &fine_scene, &frame).unwrap();
        assert!(resident == fresh, "after set_light");
        assert!(
            resident != images[0],
            "the finer light volume changed nothing"
        );
        expected_bytes += (std::mem::size_of::<RenderParams>() + 16) as u64;
        assert_eq!(renderer.bytes_uploaded(), expected_bytes);
    }

    /// A frame of another scene, shading that needs a light volume the renderer lacks, and a light
    /// volume of the wrong size are refused; setting one makes the shading drawable.
    #[test]
    fn a_resident_renderer_refuses_what_does_not_fit_its_scene() {
        let Some(gpu) = gpu() else { return };
        let ball = |n: usize| {
            let c = DVec3::splat((n - 1) as f64 / 2.0);
            field([n; 3], move |p| 5.0 - (p - c).length())
        };
        let (small, large) = (ball(12), ball(16));
        let scene = Scene::new(&small, None).unwrap();
        let mut renderer = Renderer::new(&gpu, &scene).unwrap();
        assert!(!renderer.has_light());
        let lit = Scene::new(&large, Some(&vec![0.5; 16 * 16 * 16])).unwrap();
        let options = RenderOptions {
            mode: Mode::Iso(0.0),
            ..RenderOptions::default()
        };
        let other = Frame::new(&lit, &options).unwrap();
        let e = renderer.draw(&gpu, &other).unwrap_err().to_string();
        assert!(e.contains("16×16×16 scene drawn on a 12×12×12"), "{e}");

        let light = vec![0.75f32; 12 * 12 * 12];
        let small_lit = Scene::new(&small, Some(&light)).unwrap();
        let frame = Frame::new(&small_lit, &options).unwrap();
        let e = renderer.draw(&gpu, &frame).unwrap_err().to_string();
        assert!(e.contains("needs a light volume"), "{e}");
        let e = renderer
            .set_light(&gpu, &light[1..])
            .unwrap_err()
            .to_string();
        assert!(e.contains("1727 voxels but the scene 1728"), "{e}");

        renderer.set_light(&gpu, &light).unwrap();
        let image = renderer.image(&gpu, &frame).unwrap();
        let fresh = vicinity::gpu::render::render(&gpu, &small_lit, &frame).unwrap();
        assert!(image == fresh);
    }

    /// The analytic ball on the GPU matches the closed form as the CPU mirror does.
    #[test]
    fn gpu_renders_the_ball_like_the_cpu() {
        let Some(gpu) = gpu() else { return };
        let n = 40usize;
        let centre = DVec3::splat((n - 1) as f64 / 2.0);
        let volume = field([n; 3], |p| 15.0 - (p - centre).length());
        let scene = Scene::new(&volume, None).unwrap();
        let view = View {
            azimuth: 20.0,
            elevation: 30.0,
            width: 64,
            height: 64,
            ..View::default()
        };
        let (mean, max, _) = compare(
            &gpu,
            "ball",
            &scene,
            &options(Mode::Iso(0.0), Shading::Phong, view),
        );
        assert!(
            mean < MEAN_BOUND && max <= MAX_BOUND,
            "mean {mean}, max {max}"
        );
    }
}
