//! The engine's contract: one open policy, pipelines built once per device, a renderer's own
//! device honouring every parameter, and GPU failures that are errors, never CPU results.

mod common;

use vicinity::{Backend, Engine, Params, RunOptions};

#[test]
fn cpu_engine_reports_cpu_and_auto_falls_back_only_without_an_adapter() {
    let engine = Engine::new(Backend::Cpu).unwrap();
    assert_eq!(engine.backend(), Backend::Cpu);
    assert!(engine.warnings().is_empty() && engine.adapter().is_none());
    let auto = Engine::new(Backend::Auto).unwrap();
    match auto.backend() {
        // No hardware adapter here: the CPU, and the run says why.
        Backend::Cpu => {
            assert_eq!(auto.warnings().len(), 1, "{:?}", auto.warnings());
            assert!(auto.warnings()[0].contains("computing on the CPU"));
            let volume = vicinity::synthetic::phantom(8);
            let params = Params {
                directions: 12,
                ..Params::default()
            };
            let (_, stats) = auto
                .run(&volume, &params, RunOptions::default(), &mut |_, _| {})
                .unwrap();
            assert_eq!(stats.backend, Backend::Cpu);
            assert_eq!(stats.warnings, auto.warnings());
        }
        Backend::Gpu => assert!(auto.warnings().is_empty()),
        Backend::Auto => panic!("an open engine is never Auto"),
    }
}

#[cfg(feature = "gpu")]
mod gpu {
    use std::sync::Arc;

    use super::*;
    use vicinity::gpu::layout::{shader_source, Kernel};
    use vicinity::gpu::LightFormat;
    use vicinity::render::{Mode, RenderOptions, Scene, Shading, View};
    use vicinity::{DirectionSet, Error, GpuError, Needed};

    /// The f32 bound of `tests/extremes.rs`: GPU sums in f32 against CPU sums in f64 over N
    /// directions differ in Ẽ by at most (2N + 7.5)·2⁻²⁴.
    fn f32_bound(directions: usize) -> f64 {
        (2.0 * directions as f64 + 7.5) * f64::powi(2.0, -24)
    }

    fn headsq() -> vicinity::Volume {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/data/headsq.nrrd");
        vicinity::io::read(std::path::Path::new(path)).unwrap()
    }

    fn engine() -> Option<Engine> {
        common::gpu().map(|g| Engine::from_gpu(Arc::new(g)))
    }

    /// A three-panel figure builds the render pipeline once; a 642-direction run builds the
    /// lockstep, fallback, merge (of the y-fastest copy's sums) and finalize pipelines once each
    /// (not once per sweep or per run); the texture hand-off adds the texels pipeline, once.
    #[test]
    fn every_pipeline_is_built_once() {
        let Some(engine) = engine() else { return };
        let gpu = engine.gpu().unwrap();
        assert_eq!(gpu.pipelines_built(), 0);
        let volume = vicinity::synthetic::phantom(12);
        let params = Params::default();
        assert_eq!(params.directions, 642);
        let light = engine.compute(&volume, &params).unwrap();
        let sweep = ["lockstep", "sweep_fallback", "merge", "finalize"];
        assert_eq!(gpu.pipelines_built(), 4, "{sweep:?}");
        engine.compute(&volume, &params).unwrap();
        assert_eq!(gpu.pipelines_built(), 4, "a second run reuses them");

        let scene = Scene::new(&volume, Some(&light.values)).unwrap();
        let (lo, hi) = volume.samples().range().unwrap();
        for shading in [Shading::Vicinity, Shading::Phong, Shading::Modulated] {
            let options = RenderOptions {
                mode: Mode::Iso(0.5 * (lo + hi)),
                shading,
                view: View {
                    width: 32,
                    height: 32,
                    ..View::default()
                },
                ..RenderOptions::default()
            };
            engine.render(&scene, &options).unwrap();
        }
        assert_eq!(
            gpu.pipelines_built(),
            5,
            "one render pipeline for three panels"
        );

        let small = Params {
            directions: 12,
            ..Params::default()
        };
        for format in [LightFormat::R32Float, LightFormat::R16Float] {
            engine.compute_on_device(&volume, &small, format).unwrap();
        }
        assert_eq!(
            gpu.pipelines_built(),
            6,
            "one texels pipeline for both formats"
        );
    }

    /// A renderer creates its own device; vicinity computes on it with an `--iso`-style subset
    /// and gets the CPU's values: within the f32 bound on needed voxels, exactly 1 elsewhere.
    #[test]
    fn a_renderers_device_computes_the_needed_voxels_as_the_cpu_does() {
        if common::gpu().is_none() {
            return;
        }
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        let adapter = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
            .into_iter()
            .next()
            .expect("an adapter");
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("the renderer's device"),
            required_limits: adapter.limits(),
            ..Default::default()
        }))
        .unwrap();
        let engine = Engine::from_device(device, queue, adapter.get_info());
        assert_eq!(engine.backend(), Backend::Gpu);
        let volume = headsq();
        let iso = 1150.0;
        let params = Params {
            directions: 42,
            needed: Needed::Values(vec![[iso, iso]]),
            ..Params::default()
        };
        let cpu = Engine::cpu().compute(&volume, &params).unwrap();
        let (gpu, stats) = engine
            .run(&volume, &params, RunOptions::default(), &mut |_, _| {})
            .unwrap();
        let subset = stats.subset.as_ref().expect("a subset run");
        assert!(subset.computed > 0 && subset.skipped > 0, "{subset:?}");
        let mut computed = 0;
        for (i, (c, g)) in cpu.values.iter().zip(&gpu.values).enumerate() {
            assert!(
                (*c as f64 - *g as f64).abs() <= f32_bound(42),
                "voxel {i}: cpu {c} gpu {g}"
            );
            if *c != 1.0 {
                computed += 1;
            } else {
                assert_eq!(*g, 1.0, "voxel {i}");
            }
        }
        assert!(computed > 1000, "{computed} voxels below 1");
        // The same through the texture hand-off: the device buffer holds those values.
        let out = engine
            .compute_on_device(&volume, &params, LightFormat::R32Float)
            .unwrap();
        let mut on_device = Vec::new();
        for b in &out.light.buffers {
            let bytes = vicinity::gpu::read_buffer(engine.gpu().unwrap(), b, 0, b.size()).unwrap();
            on_device.extend_from_slice(bytemuck::cast_slice::<u8, f32>(&bytes));
        }
        assert_eq!(on_device, gpu.values);
    }

    /// A kernel that fails validation under `auto` is a typed error, never a CPU result; the
    /// real kernel works again on the same engine afterwards.
    #[test]
    fn an_injected_validation_error_under_auto_is_an_error() {
        if common::gpu().is_none() {
            return;
        }
        // `auto` with software adapters allowed, so lavapipe serves as the GPU here.
        let engine = Engine::open(Backend::Auto, true).unwrap();
        assert_eq!(engine.backend(), Backend::Gpu);
        let gpu = engine.gpu().unwrap();
        let broken = shader_source(Kernel::Sweep, 4, 1) + "\nfn broken() -> u32 { return 1.5; }\n";
        gpu.override_kernel(Kernel::Sweep, Some(broken));
        let volume = vicinity::synthetic::phantom(10);
        let params = Params {
            directions: 12,
            backend: Backend::Auto,
            ..Params::default()
        };
        match engine.run(&volume, &params, RunOptions::default(), &mut |_, _| {}) {
            Err(Error::Gpu(GpuError::Validation(message))) => {
                assert!(message.contains("vicinity.sweep"), "{message}")
            }
            Err(e) => panic!("expected a validation error, got {e}"),
            Ok((_, stats)) => panic!("expected an error, got a {} result", stats.backend),
        }
        gpu.override_kernel(Kernel::Sweep, None);
        let dirs = DirectionSet::icosphere(12).unwrap();
        let options = RunOptions {
            directions: Some(&dirs),
            ..RunOptions::default()
        };
        let (light, stats) = engine
            .run(&volume, &params, options, &mut |_, _| {})
            .unwrap();
        assert_eq!(stats.backend, Backend::Gpu);
        let cpu = Engine::cpu().compute(&volume, &params).unwrap();
        for (c, g) in cpu.values.iter().zip(&light.values) {
            assert!((*c as f64 - *g as f64).abs() <= f32_bound(12));
        }
    }
}
