//! The device a GPU run uses: opening an adapter (or wrapping a renderer's device), the pipeline
//! cache, and turning wgpu's errors into [`GpuError`]s.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use super::layout::{shader_source, Kernel};
use crate::error::{Error, GpuError, Result};

/// A wgpu device and queue, with what the adapter says about itself and the pipelines built on
/// it so far.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// Errors outside any error scope (wgpu's default handler panics on them): recorded here
    /// and turned into an `Error` by the next call that checks.
    uncaptured: Arc<Mutex<Option<String>>>,
    pipelines: Mutex<HashMap<PipelineKey, Arc<Pipeline>>>,
    modules: Mutex<HashMap<(Kernel, u32, u32), wgpu::ShaderModule>>,
    built: AtomicUsize,
    overrides: Mutex<HashMap<Kernel, String>>,
}

/// What specialises a compute pipeline: the kernel, the label of this variant, the constants
/// substituted into its source (ring depth, chunk count) and its pipeline-overridable constants.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct PipelineKey {
    pub kernel: Kernel,
    /// `vicinity.NAME` or a variant of it (`vicinity.sweep_fallback`).
    pub label: &'static str,
    pub depth: u32,
    pub chunks: u32,
    /// WGSL `override` constants, each 0, 1 or 2.
    pub constants: Vec<(&'static str, u32)>,
}

impl PipelineKey {
    /// The key of a kernel with nothing substituted or overridden.
    pub fn plain(kernel: Kernel, label: &'static str) -> PipelineKey {
        PipelineKey {
            kernel,
            label,
            depth: 1,
            chunks: 0,
            constants: Vec::new(),
        }
    }
}

/// A cached pipeline and the layout of its bind group 0.
pub struct Pipeline {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

impl Gpu {
    /// Opens an adapter: any (lavapipe counts) or, with `hardware_only`, only a real GPU. No such
    /// adapter is [`Error::BackendUnavailable`]; one that will not give a device is a
    /// [`GpuError`].
    pub fn new(hardware_only: bool) -> Result<Gpu> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
        Gpu::open(&instance, hardware_only, None).map(|(gpu, _)| gpu)
    }

    /// Opens an adapter of `instance` that can present to `surface` (a window's): the same
    /// ranking as [`Gpu::new`], lavapipe included. Returns the adapter too, for the surface's
    /// capabilities.
    pub fn for_surface(
        instance: &wgpu::Instance,
        surface: &wgpu::Surface<'_>,
    ) -> Result<(Gpu, wgpu::Adapter)> {
        Gpu::open(instance, false, Some(surface))
    }

    fn open(
        instance: &wgpu::Instance,
        hardware_only: bool,
        surface: Option<&wgpu::Surface<'_>>,
    ) -> Result<(Gpu, wgpu::Adapter)> {
        /// Where an address-space limit is set: that a driver may need more than it leaves.
        fn address_space_hint() -> Option<String> {
            crate::host::address_space_headroom().map(|left| {
                format!(
                    "; under this process's address-space limit (ulimit -v), with {} left, a \
                     Vulkan driver may not load: raise the limit, or use --backend cpu",
                    crate::host::human(left)
                )
            })
        }
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let rank = |a: &wgpu::Adapter| match a.get_info().device_type {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu | wgpu::DeviceType::Other => 2,
            wgpu::DeviceType::Cpu => 3,
        };
        let adapter = adapters
            .into_iter()
            .filter(|a| !hardware_only || rank(a) < 3)
            .filter(|a| surface.is_none_or(|s| a.is_surface_supported(s)))
            .min_by_key(rank)
            .ok_or_else(|| {
                let hint = address_space_hint().unwrap_or_else(|| {
                    " (install a Vulkan driver, e.g. Mesa lavapipe: apt-get install \
                     mesa-vulkan-drivers libvulkan1)"
                        .into()
                });
                Error::BackendUnavailable(if hardware_only {
                    "no hardware GPU adapter found".into()
                } else if surface.is_some() {
                    format!("no GPU adapter can present to this window{hint}")
                } else {
                    format!("no GPU adapter found{hint}")
                })
            })?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vicinity"),
            // Timestamps where granted: the sweep times its passes with them.
            required_features: adapter.features() & wgpu::Features::TIMESTAMP_QUERY,
            required_limits: wgpu::Limits {
                max_compute_workgroup_storage_size: limits.max_compute_workgroup_storage_size,
                max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
                max_buffer_size: limits.max_buffer_size,
                max_storage_buffers_per_shader_stage: limits.max_storage_buffers_per_shader_stage,
                ..wgpu::Limits::downlevel_defaults()
            },
            ..Default::default()
        }))
        .map_err(|e| {
            let hint = address_space_hint().unwrap_or_default();
            GpuError::Other(format!("{}: requesting a device: {e}{hint}", info.name))
        })?;
        let gpu = Gpu::from_device(device, queue, info);
        let sink = gpu.uncaptured.clone();
        gpu.device
            .on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut slot) = sink.lock() {
                    slot.get_or_insert_with(|| e.to_string());
                }
            }));
        Ok((gpu, adapter))
    }

    /// Wraps a device and queue the caller already owns (a renderer's). Its uncaptured-error
    /// handler stays the caller's; vicinity's own work runs inside error scopes.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Gpu {
        Gpu {
            device,
            queue,
            info,
            uncaptured: Default::default(),
            pipelines: Default::default(),
            modules: Default::default(),
            built: AtomicUsize::new(0),
            overrides: Default::default(),
        }
    }

    /// The first error raised outside an error scope since the last check, if any.
    pub fn take_uncaptured_error(&self) -> Option<String> {
        self.uncaptured.lock().ok().and_then(|mut e| e.take())
    }

    /// "name (type, driver driver_info)".
    pub fn adapter_description(&self) -> String {
        format!(
            "{} ({:?}, {} {})",
            self.info.name, self.info.device_type, self.info.driver, self.info.driver_info
        )
    }

    /// Whether the adapter is a software rasteriser (lavapipe, SwiftShader).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// How many compute pipelines this device has built: each key once, however many runs use it.
    pub fn pipelines_built(&self) -> usize {
        self.built.load(Ordering::Relaxed)
    }

    /// Replaces a kernel's source for pipelines built from now on (tests inject broken kernels to
    /// check that a validation error is reported, never turned into a CPU result). None restores
    /// the real kernel. Clears the cache.
    #[doc(hidden)]
    pub fn override_kernel(&self, kernel: Kernel, source: Option<String>) {
        let mut overrides = self.overrides.lock().expect("override lock");
        match source {
            Some(s) => overrides.insert(kernel, s),
            None => overrides.remove(&kernel),
        };
        self.pipelines.lock().expect("pipeline lock").clear();
        self.modules.lock().expect("module lock").clear();
    }

    /// The pipeline for `key`, built on first use. `layout` gives the bind group layout's
    /// entries, or None to take the one wgpu derives from the shader. A build that wgpu rejects
    /// is a [`GpuError::Validation`] and is not cached.
    pub fn pipeline(
        &self,
        key: &PipelineKey,
        layout: Option<&[wgpu::BindGroupLayoutEntry]>,
    ) -> Result<Arc<Pipeline>> {
        if let Some(p) = self.pipelines.lock().expect("pipeline lock").get(key) {
            return Ok(p.clone());
        }
        let device = &self.device;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self.module(key.kernel, key.depth, key.chunks);
        let explicit = layout.map(|entries| {
            device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(key.label),
                entries,
            })
        });
        let pipeline_layout = explicit.as_ref().map(|l| {
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(key.label),
                bind_group_layouts: &[Some(l)],
                immediate_size: 0,
            })
        });
        let constants: Vec<(&str, f64)> =
            key.constants.iter().map(|&(n, v)| (n, v as f64)).collect();
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(key.label),
            layout: pipeline_layout.as_ref(),
            module: &module,
            entry_point: Some(key.kernel.name()),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                ..Default::default()
            },
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Validation(format!("{}: {e}", key.label)).into());
        }
        let layout = explicit.unwrap_or_else(|| pipeline.get_bind_group_layout(0));
        let built = Arc::new(Pipeline { pipeline, layout });
        self.built.fetch_add(1, Ordering::Relaxed);
        self.pipelines
            .lock()
            .expect("pipeline lock")
            .insert(key.clone(), built.clone());
        Ok(built)
    }

    fn module(&self, kernel: Kernel, depth: u32, chunks: u32) -> wgpu::ShaderModule {
        let mut modules = self.modules.lock().expect("module lock");
        modules
            .entry((kernel, depth, chunks))
            .or_insert_with(|| {
                let source = match self.overrides.lock().expect("override lock").get(&kernel) {
                    Some(s) => s.clone(),
                    None => shader_source(kernel, depth, chunks),
                };
                self.device
                    .create_shader_module(wgpu::ShaderModuleDescriptor {
                        label: Some(kernel.name()),
                        source: wgpu::ShaderSource::Wgsl(source.into()),
                    })
            })
            .clone()
    }

    /// Runs the callbacks of work the device has finished, without blocking.
    pub fn poll(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Poll)
            .map(|_| ())
            .map_err(|e| GpuError::Lost(e.to_string()).into())
    }

    /// Waits until the queue is idle.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Lost(e.to_string()).into())
    }
}

/// Validation and out-of-memory scopes around a piece of GPU work: [`Scopes::finish`] turns what
/// they caught, and any uncaptured error, into a typed error.
pub struct Scopes {
    validation: wgpu::ErrorScopeGuard,
    oom: wgpu::ErrorScopeGuard,
}

impl Scopes {
    pub fn open(gpu: &Gpu) -> Scopes {
        let validation = gpu.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let oom = gpu.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        Scopes { validation, oom }
    }

    /// The first error of the work, most specific first.
    pub fn finish(self, gpu: &Gpu, what: &str) -> Result<()> {
        let oom = pollster::block_on(self.oom.pop());
        let validation = pollster::block_on(self.validation.pop());
        if let Some(e) = oom {
            return Err(GpuError::OutOfMemory(format!("{what}: {e}")).into());
        }
        if let Some(e) = validation {
            return Err(GpuError::Validation(format!("{what}: {e}")).into());
        }
        if let Some(e) = gpu.take_uncaptured_error() {
            return Err(GpuError::Other(format!("{what}: {e}")).into());
        }
        Ok(())
    }
}
