//! The wgpu backend: one compute invocation per discrete line (`shaders/sweep.wgsl`), a
//! global-memory fallback for walks whose fixed-depth ring overflows, and a finalize pass
//! (`shaders/finalize.wgsl`). The direction set, line tables and step-test tables come from the
//! CPU (`lines.rs`, `heuristic.rs`), so the GPU walks exactly the lines the CPU walks and makes
//! the same integer heuristic decisions.
//!
//! ## The ring's depth
//! A stack entry is a position p' ≥ p + K + 1 ahead of the walk that is still within reach,
//! p' ≤ p + R with R = ⌊r/λ⌋, so at most R − K entries are ever live (and never more than the
//! line has distinct values). The ring is sized to the largest R − K over the run's sweeps,
//! capped at [`MAX_RING_DEPTH`]; only lines with more live entries than that (long monotone ramps
//! with a large r) overflow, and they are redone exactly by the fallback.

pub mod layout;
pub mod render;

use std::num::NonZeroU64;

use wgpu::util::DeviceExt;

use crate::cpu::sweep::reach_steps;
use crate::directions::DirectionSet;
use crate::error::{Error, Result};
use crate::field::{Field, Ranks};
use crate::heuristic::StepTest;
use crate::params::{Occlusion, Params};
use layout::{Globals, SweepParams};

/// Largest ring depth compiled into the kernel (entries of 8 bytes in private memory).
pub const MAX_RING_DEPTH: u32 = 64;
/// Most invocations of the fallback kernel (fewer when their stacks would exceed one binding).
const MAX_FALLBACK_THREADS: u32 = 4096;
/// lavapipe (llvmpipe's gallivm) ends every loop of an invocation once all its loops together
/// have run 65 535 iterations (`LP_MAX_TGSI_LOOP_ITERATIONS`, "shared between every loop"),
/// without any error. On such software adapters the kernel counts its own iterations and stops
/// short of that, reporting the walk instead of silently computing a wrong value.
const SOFTWARE_LOOP_BUDGET: u32 = 60_000;
/// Sweeps recorded per submission: keeps each submission short enough for a desktop GPU's
/// watchdog on large volumes.
const SWEEPS_PER_SUBMIT: usize = 8;
const WORKGROUP: u32 = 64;

/// A wgpu device and queue, with what the adapter says about itself.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// Errors outside any error scope (wgpu's default handler panics on them): recorded here
    /// and turned into an `Error` by the next call that checks.
    uncaptured: std::sync::Arc<std::sync::Mutex<Option<String>>>,
}

impl Gpu {
    /// Opens an adapter: any (lavapipe counts) or, with `hardware_only`, only a real GPU.
    pub fn new(hardware_only: bool) -> Result<Gpu> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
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
            .min_by_key(rank)
            .ok_or_else(|| {
                Error::BackendUnavailable(if hardware_only {
                    "no hardware GPU adapter found".into()
                } else {
                    "no GPU adapter found (install a Vulkan driver, e.g. Mesa lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)".into()
                })
            })?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vicinity"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits {
                max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
                max_buffer_size: limits.max_buffer_size,
                max_storage_buffers_per_shader_stage: limits.max_storage_buffers_per_shader_stage,
                ..wgpu::Limits::downlevel_defaults()
            },
            ..Default::default()
        }))
        .map_err(|e| Error::BackendUnavailable(format!("{}: {e}", info.name)))?;
        let gpu = Gpu::from_device(device, queue, info);
        let sink = gpu.uncaptured.clone();
        gpu.device
            .on_uncaptured_error(std::sync::Arc::new(move |e: wgpu::Error| {
                if let Ok(mut slot) = sink.lock() {
                    slot.get_or_insert_with(|| e.to_string());
                }
            }));
        Ok(gpu)
    }

    /// Wraps a device and queue the caller already owns (a renderer's). Its uncaptured-error
    /// handler stays the caller's; vicinity's own work runs inside error scopes.
    pub fn from_device(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Gpu {
        Gpu {
            device,
            queue,
            info,
            uncaptured: Default::default(),
        }
    }

    /// The first error raised outside an error scope since the last check, if any.
    pub fn take_uncaptured_error(&self) -> Option<String> {
        self.uncaptured.lock().ok().and_then(|mut e| e.take())
    }

    /// "name (driver driver_info)".
    pub fn adapter_description(&self) -> String {
        format!(
            "{} ({:?}, {} {})",
            self.info.name, self.info.device_type, self.info.driver, self.info.driver_info
        )
    }
}

/// Knobs of the GPU run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GpuOptions {
    /// Force the ring depth (tests use tiny rings to exercise the fallback); None sizes it from r.
    pub ring_depth: Option<u32>,
    /// Lower the largest storage binding used (tests split small volumes); None: the adapter's.
    pub max_binding_bytes: Option<u64>,
    /// Read occlusion method, heuristic and subset from uniforms at run time instead of
    /// specialising the pipeline for them (to measure what specialising saves).
    pub generic: bool,
}

/// A light volume that stays on the device.
pub struct GpuLight {
    /// Ẽ per voxel as f32, x fastest (usage STORAGE | COPY_SRC), in chunks of `chunk_voxels`
    /// voxels (one buffer unless the volume exceeds one storage binding). Chunks hold whole
    /// z-slices when there are several.
    pub buffers: Vec<wgpu::Buffer>,
    pub chunk_voxels: usize,
    pub dims: [usize; 3],
    /// Line walks (one sense of one line) that overflowed the ring and were redone exactly.
    pub overflowed_walks: u64,
    pub ring_depth: u32,
}

fn gpu_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::BackendUnavailable(format!("GPU {what}: {e}"))
}

/// Runs every sweep on the GPU; the result stays in a device buffer.
pub fn compute_light(
    gpu: &Gpu,
    field: &Field,
    directions: &DirectionSet,
    params: &Params,
    radius: f64,
    options: GpuOptions,
) -> Result<GpuLight> {
    let device = &gpu.device;
    let n = field.len();
    let limits = device.limits();
    let step_test = params
        .step_heuristic
        .map(|h| StepTest::new(h, field.spacing, field.voxel_width));

    let SweepTables {
        tables,
        sweeps,
        needed_depth,
        max_lines,
        lut_offset,
    } = SweepTables::build(field, directions, step_test.as_ref(), radius);
    let ring_depth = options
        .ring_depth
        .unwrap_or(needed_depth.min(MAX_RING_DEPTH))
        .max(1);
    let max_len = field.dims.iter().copied().max().unwrap_or(1) as u32;

    let binding_limit = options
        .max_binding_bytes
        .unwrap_or(u64::MAX)
        .min(limits.max_storage_buffer_binding_size);
    let chunks = Chunks::plan(
        field.dims,
        binding_limit,
        limits.max_storage_buffers_per_shader_stage,
    )?;
    if 4 * tables.len() as u64 > limits.max_storage_buffer_binding_size {
        return Err(Error::BackendUnavailable(format!(
            "line tables need {} bytes, more than one storage binding ({})",
            4 * tables.len(),
            limits.max_storage_buffer_binding_size
        )));
    }
    let packed = !matches!(field.ranks, Ranks::U32(_));
    // Each fallback invocation's stack holds a whole line: (position, rank) pairs.
    let fallback_threads = ((limits.max_storage_buffer_binding_size / (8 * max_len as u64))
        .min(MAX_FALLBACK_THREADS as u64) as u32
        / WORKGROUP
        * WORKGROUP)
        .max(WORKGROUP);
    let globals = Globals {
        voxel_count: n as u32,
        binary: (params.occlusion == Occlusion::Binary) as u32,
        heuristic: step_test.is_some() as u32,
        tangent_q: step_test.as_ref().map_or(0, |t| t.tangent),
        max_steps: step_test.as_ref().map_or(0, |t| t.max_steps as u32),
        fallback_threads,
        fallback_depth: max_len,
        loop_budget: if gpu.info.device_type == wgpu::DeviceType::Cpu {
            SOFTWARE_LOOP_BUDGET
        } else {
            u32::MAX
        },
        chunk_voxels: chunks.voxels as u32,
        lut_offset,
        floor: field.floor,
    };

    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let storage = |label: &str, contents: &[u8], extra: wgpu::BufferUsages| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents,
            usage: wgpu::BufferUsages::STORAGE | extra,
        })
    };
    let empty = |label: &str, size: u64, usage: wgpu::BufferUsages| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage,
            mapped_at_creation: false,
        })
    };
    let align = limits.min_uniform_buffer_offset_alignment.max(256) as usize;
    // Two slots per sweep: its lines walked in the sense of ω, then of −ω.
    let mut sweep_bytes = vec![0u8; 2 * align * sweeps.len()];
    for (i, sp) in sweeps.iter().enumerate() {
        for sense in 0..2 {
            let at = (2 * i + sense) * align;
            let slot = SweepParams {
                sense: sense as u32,
                ..*sp
            };
            sweep_bytes[at..at + std::mem::size_of::<SweepParams>()]
                .copy_from_slice(bytemuck::bytes_of(&slot));
        }
    }
    let globals_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("vicinity.globals"),
        contents: bytemuck::bytes_of(&globals),
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let sweep_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("vicinity.sweep_params"),
        contents: &sweep_bytes,
        usage: wgpu::BufferUsages::UNIFORM,
    });
    let none = wgpu::BufferUsages::empty();
    let tables_buf = storage("vicinity.tables", bytemuck::cast_slice(&tables), none);
    // Every walk of the widest sweep could overflow: the list never runs out. A walk records
    // at most one entry, and a sweep has at most one non-empty line per voxel, however many
    // keys its box spans (a long thin volume swept across has millions of empty keys).
    let capacity = 2 * max_lines.min(n).max(1) as u32;
    let mut overflow_init = vec![0u32; 4 + 2 * capacity as usize];
    overflow_init[2] = capacity;
    let overflow_buf = storage(
        "vicinity.overflow",
        bytemuck::cast_slice(&overflow_init),
        wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
    );
    let spill_buf = empty(
        "vicinity.spill",
        (fallback_threads as u64) * 2 * max_len as u64 * 4,
        wgpu::BufferUsages::STORAGE,
    );
    // Per-voxel arrays, chunk by chunk.
    let mut chunk_bufs = Vec::new();
    let mut light_bufs = Vec::new();
    for range in chunks.ranges(n) {
        let words: Vec<u32> = match &field.ranks {
            Ranks::U8(r) => pack16(r[range.clone()].iter().map(|&x| x as u32)),
            Ranks::U16(r) => pack16(r[range.clone()].iter().map(|&x| x as u32)),
            Ranks::U32(r) => r[range.clone()].to_vec(),
        };
        let normals: Vec<f32> = field.normals[range.clone()]
            .iter()
            .flatten()
            .copied()
            .collect();
        let len = range.len() as u64;
        chunk_bufs.push([
            storage("vicinity.ranks", bytemuck::cast_slice(&words), none),
            storage("vicinity.normals", bytemuck::cast_slice(&normals), none),
            empty("vicinity.accum", 8 * len, wgpu::BufferUsages::STORAGE),
        ]);
        light_bufs.push(empty(
            "vicinity.light",
            4 * len,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        ));
    }

    let sweep_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("vicinity.sweep"),
        source: wgpu::ShaderSource::Wgsl(
            layout::shader_source("sweep", ring_depth, chunks.count as u32).into(),
        ),
    });
    let finalize_module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("vicinity.finalize"),
        source: wgpu::ShaderSource::Wgsl(layout::shader_source("finalize", 1, 0).into()),
    });
    let entry =
        |binding: u32, ty: wgpu::BufferBindingType, dynamic: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty,
                has_dynamic_offset: dynamic,
                min_binding_size: None,
            },
            count: None,
        };
    let read = wgpu::BufferBindingType::Storage { read_only: true };
    let write = wgpu::BufferBindingType::Storage { read_only: false };
    let uniform = wgpu::BufferBindingType::Uniform;
    let mut sweep_entries = vec![
        entry(0, uniform, false),
        entry(1, uniform, true),
        entry(2, read, false),
        entry(3, write, false),
        entry(4, write, false),
    ];
    for c in 0..chunks.count as u32 {
        let b = layout::CHUNK_BINDING + 3 * c;
        sweep_entries.extend([
            entry(b, read, false),
            entry(b + 1, read, false),
            entry(b + 2, write, false),
        ]);
    }
    let sweep_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("vicinity.sweep"),
        entries: &sweep_entries,
    });
    let finalize_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("vicinity.finalize"),
        entries: &[
            entry(0, uniform, false),
            entry(1, read, false),
            entry(2, write, false),
        ],
    });
    let pipeline = |label: &str,
                    layout: &wgpu::BindGroupLayout,
                    module: &wgpu::ShaderModule,
                    entry_point: &str,
                    constants: &[(&str, f64)]| {
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(label),
            bind_group_layouts: &[Some(layout)],
            immediate_size: 0,
        });
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(label),
            layout: Some(&pl),
            module,
            entry_point: Some(entry_point),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants,
                ..Default::default()
            },
            cache: None,
        })
    };
    let flag = |on: bool| if on { 1.0 } else { 0.0 };
    let choice = |on: bool| if options.generic { 2.0 } else { flag(on) };
    let specialised = |fallback: bool| {
        [
            ("FALLBACK", flag(fallback)),
            ("PACKED", flag(packed)),
            ("BINARY", choice(params.occlusion == Occlusion::Binary)),
            ("HEURISTIC", choice(step_test.is_some())),
            ("SUBSET", choice(field.needed.is_some())),
        ]
    };
    let sweep_pipeline = pipeline(
        "vicinity.sweep",
        &sweep_layout,
        &sweep_module,
        "sweep",
        &specialised(false),
    );
    let fallback_pipeline = pipeline(
        "vicinity.sweep_fallback",
        &sweep_layout,
        &sweep_module,
        "sweep",
        &specialised(true),
    );
    let finalize_pipeline = pipeline(
        "vicinity.finalize",
        &finalize_layout,
        &finalize_module,
        "finalize",
        &[],
    );

    let mut group_entries = vec![
        bind(0, &globals_buf),
        wgpu::BindGroupEntry {
            binding: 1,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &sweep_buf,
                offset: 0,
                size: NonZeroU64::new(std::mem::size_of::<SweepParams>() as u64),
            }),
        },
        bind(2, &tables_buf),
        bind(3, &overflow_buf),
        bind(4, &spill_buf),
    ];
    for (c, bufs) in chunk_bufs.iter().enumerate() {
        let b = layout::CHUNK_BINDING + 3 * c as u32;
        group_entries.extend([
            bind(b, &bufs[0]),
            bind(b + 1, &bufs[1]),
            bind(b + 2, &bufs[2]),
        ]);
    }
    let sweep_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("vicinity.sweep"),
        layout: &sweep_layout,
        entries: &group_entries,
    });
    let finalize_groups: Vec<wgpu::BindGroup> = chunk_bufs
        .iter()
        .zip(&light_bufs)
        .map(|(bufs, light)| {
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("vicinity.finalize"),
                layout: &finalize_layout,
                entries: &[bind(0, &globals_buf), bind(1, &bufs[2]), bind(2, light)],
            })
        })
        .collect();

    let max_groups = limits.max_compute_workgroups_per_dimension;
    let grid = |threads: u32| {
        let groups = threads.div_ceil(WORKGROUP).max(1);
        let x = groups.min(max_groups);
        (x, groups.div_ceil(x))
    };
    for chunk in (0..sweeps.len())
        .collect::<Vec<_>>()
        .chunks(SWEEPS_PER_SUBMIT)
    {
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("vicinity.sweeps"),
        });
        for &i in chunk {
            for sense in 0..2 {
                {
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("vicinity.sweep"),
                        timestamp_writes: None,
                    });
                    let offset = ((2 * i + sense) * align) as u32;
                    pass.set_bind_group(0, &sweep_group, &[offset]);
                    pass.set_pipeline(&sweep_pipeline);
                    let (x, y) = grid(sweeps[i].line_count);
                    pass.dispatch_workgroups(x, y, 1);
                    pass.set_pipeline(&fallback_pipeline);
                    pass.dispatch_workgroups(fallback_threads / WORKGROUP, 1, 1);
                }
                // The overflow list starts empty for the next walk (the running total stays).
                encoder.clear_buffer(&overflow_buf, 0, Some(4));
            }
        }
        gpu.queue.submit([encoder.finish()]);
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| gpu_error("device lost or timed out", e))?;
    }
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("vicinity.finalize"),
    });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("vicinity.finalize"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&finalize_pipeline);
        for (group, range) in finalize_groups.iter().zip(chunks.ranges(n)) {
            pass.set_bind_group(0, group, &[]);
            let (x, y) = grid(range.len() as u32);
            pass.dispatch_workgroups(x, y, 1);
        }
    }
    gpu.queue.submit([encoder.finish()]);
    if let Some(e) = pollster::block_on(oom.pop()) {
        return Err(gpu_error("out of memory", e));
    }
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(gpu_error("validation", e));
    }
    if let Some(e) = gpu.take_uncaptured_error() {
        return Err(gpu_error("error", e));
    }
    let counters = read_buffer(gpu, &overflow_buf, 0, 16)?;
    let word = |i: usize| u32::from_le_bytes(counters[4 * i..4 * i + 4].try_into().unwrap());
    let total = word(1) as u64;
    if word(3) > 0 {
        return Err(Error::BackendUnavailable(format!(
            "{} line walks of up to {max_len} voxels need more loop iterations than {} runs in one invocation (lavapipe stops every loop after 65 535 in all); use --backend cpu",
            word(3),
            gpu.info.name
        )));
    }
    Ok(GpuLight {
        buffers: light_bufs,
        chunk_voxels: chunks.voxels,
        dims: field.dims,
        overflowed_walks: total,
        ring_depth,
    })
}

/// Everything the sweep kernel reads per sweep, built once on the CPU.
struct SweepTables {
    /// One i32 buffer: every sweep's base_index, o_0 and o_1 tables, then every sweep's key
    /// ranges, then the step-test tables (from `lut_offset`).
    tables: Vec<i32>,
    /// Per-sweep constants (one sense; the host writes a slot per sense).
    sweeps: Vec<SweepParams>,
    /// The largest R − K over the sweeps: a ring this deep never overflows.
    needed_depth: u32,
    /// The most line keys of any sweep.
    max_lines: usize,
    lut_offset: u32,
}

impl SweepTables {
    fn build(
        field: &Field,
        directions: &DirectionSet,
        step_test: Option<&StepTest>,
        radius: f64,
    ) -> SweepTables {
        let mut tables: Vec<i32> = Vec::new();
        let mut ranges: Vec<i32> = Vec::new();
        let mut sweeps: Vec<SweepParams> = Vec::new();
        let mut needed_depth = 1u32;
        let mut max_lines = 0usize;
        for &w in directions.pairs() {
            let set = field.lines(w);
            let reach = reach_steps(radius, set.step);
            let lag = step_test.map_or(0, |t| t.window[set.axis]);
            needed_depth =
                needed_depth.max(reach.saturating_sub(lag).min(u32::MAX as usize) as u32);
            let table_offset = tables.len() as u32;
            tables.extend(set.base_index.iter().map(|&b| b as i32));
            tables.extend(&set.offsets[0]);
            tables.extend(&set.offsets[1]);
            let range_offset0 = ranges.len() as u32;
            ranges.extend(set.key_ranges[0].iter().flatten().map(|&x| x as i32));
            let range_offset1 = ranges.len() as u32;
            ranges.extend(set.key_ranges[1].iter().flatten().map(|&x| x as i32));
            let span_offset0 = ranges.len() as u32;
            ranges.extend(set.spans[0].iter().flatten().map(|&x| x as i32));
            let span_offset1 = ranges.len() as u32;
            ranges.extend(set.spans[1].iter().flatten().map(|&x| x as i32));
            max_lines = max_lines.max(set.line_count());
            sweeps.push(SweepParams {
                omega_x: set.omega.x as f32,
                omega_y: set.omega.y as f32,
                omega_z: set.omega.z as f32,
                step: set.step as f32,
                radius: radius as f32,
                reach: reach.min(u32::MAX as usize / 2) as u32,
                lag: lag as u32,
                axis: set.axis as u32,
                other0: set.others[0] as u32,
                other1: set.others[1] as u32,
                key_count0: set.key_count[0] as u32,
                key_count1: set.key_count[1] as u32,
                key_min0: set.key_min[0],
                key_min1: set.key_min[1],
                stride0: set.strides[0] as u32,
                stride1: set.strides[1] as u32,
                table_offset,
                n_a: set.base_index.len() as u32,
                range_offset0,
                range_offset1,
                span_offset0,
                span_offset1,
                line_count: set.line_count() as u32,
                ..SweepParams::default()
            });
        }
        // Key ranges follow the line tables in the same buffer, then the step-test tables.
        let table_len = tables.len() as u32;
        for sp in &mut sweeps {
            sp.range_offset0 += table_len;
            sp.range_offset1 += table_len;
            sp.span_offset0 += table_len;
            sp.span_offset1 += table_len;
        }
        tables.extend(&ranges);
        let lut_offset = tables.len() as u32;
        match step_test {
            Some(t) => tables.extend(t.table.iter().flatten()),
            None => tables.extend([0, 0, 0]),
        }
        SweepTables {
            tables,
            sweeps,
            needed_depth,
            max_lines,
            lut_offset,
        }
    }
}

fn bind(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buffer.as_entire_binding(),
    }
}

/// How the per-voxel arrays are split so that none exceeds one storage binding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chunks {
    /// Voxels per chunk (the last may hold fewer).
    pub voxels: usize,
    pub count: usize,
}

impl Chunks {
    /// The largest per-voxel array is the normals, 12 bytes a voxel. One chunk when everything
    /// fits; else chunks of whole z-slices (an even number of voxels, so 16-bit ranks pack two to
    /// a word inside each chunk).
    pub fn plan(dims: [usize; 3], binding_limit: u64, storage_buffers: u32) -> Result<Chunks> {
        let n = dims.iter().product::<usize>();
        let per_chunk = (binding_limit / 12) as usize;
        if n <= per_chunk {
            return Ok(Chunks {
                voxels: n.max(1),
                count: 1,
            });
        }
        let slice = dims[0] * dims[1];
        let mut slices = per_chunk / slice;
        if slice % 2 == 1 && slices % 2 == 1 {
            slices -= 1;
        }
        if slices == 0 {
            return Err(Error::BackendUnavailable(format!(
                "one {}×{} slice of normals ({} bytes) exceeds the storage-binding limit of {binding_limit} bytes",
                dims[0], dims[1], 12 * slice
            )));
        }
        let voxels = slices * slice;
        let count = n.div_ceil(voxels);
        // Tables, overflow and spill, then three arrays per chunk.
        let needed = layout::CHUNK_BINDING as usize + 3 * count;
        if needed > storage_buffers as usize {
            return Err(Error::BackendUnavailable(format!(
                "the volume needs {count} chunks ({needed} storage bindings); the adapter allows {storage_buffers}"
            )));
        }
        Ok(Chunks { voxels, count })
    }

    /// The voxel range of each chunk.
    pub fn ranges(&self, n: usize) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        (0..self.count).map(move |c| c * self.voxels..((c + 1) * self.voxels).min(n))
    }
}

/// Two 16-bit ranks per word, the first in the low half.
fn pack16(values: impl Iterator<Item = u32>) -> Vec<u32> {
    let v: Vec<u32> = values.collect();
    v.chunks(2)
        .map(|c| c[0] | (c.get(1).copied().unwrap_or(0) << 16))
        .collect()
}

/// Copies `size` bytes at `offset` of a COPY_SRC buffer back to the host.
pub fn read_buffer(gpu: &Gpu, buffer: &wgpu::Buffer, offset: u64, size: u64) -> Result<Vec<u8>> {
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("vicinity.readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("vicinity.readback"),
        });
    encoder.copy_buffer_to_buffer(buffer, offset, &staging, 0, size);
    gpu.queue.submit([encoder.finish()]);
    let (tx, rx) = std::sync::mpsc::channel();
    staging.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    gpu.device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| gpu_error("device lost or timed out", e))?;
    rx.recv()
        .map_err(|e| gpu_error("readback", e))?
        .map_err(|e| gpu_error("readback", e))?;
    let bytes = staging
        .get_mapped_range(..)
        .map_err(|e| gpu_error("readback", e))?
        .to_vec();
    Ok(bytes)
}

/// Runs on the GPU and reads Ẽ back.
pub fn compute_values(
    gpu: &Gpu,
    field: &Field,
    directions: &DirectionSet,
    params: &Params,
    radius: f64,
    options: GpuOptions,
) -> Result<(Vec<f32>, GpuLight)> {
    let light = compute_light(gpu, field, directions, params, radius, options)?;
    let mut values = Vec::with_capacity(field.len());
    for buffer in &light.buffers {
        let bytes = read_buffer(gpu, buffer, 0, buffer.size())?;
        values.extend_from_slice(bytemuck::cast_slice(&bytes));
    }
    Ok((values, light))
}

/// Texel format of the light texture handed to a renderer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LightFormat {
    /// Half the memory; Ẽ rounded to 11 significant bits (relative error ≤ 2⁻¹¹).
    R16Float,
    R32Float,
}

/// A light volume on the renderer's device: the f32 buffer and a 3D texture of it.
pub struct DeviceLight {
    pub light: GpuLight,
    /// 3D texture, `dims` texels, usage TEXTURE_BINDING | COPY_SRC | COPY_DST.
    pub texture: wgpu::Texture,
}

/// The library call for renderers: computes the light volume of `volume` on `gpu` (which may
/// wrap the renderer's own device, see [`Gpu::from_device`]) and leaves it there as a buffer and
/// a 3D texture, with no round trip through host memory.
pub fn compute_on_device(
    gpu: &Gpu,
    volume: &crate::volume::Volume,
    params: &Params,
    format: LightFormat,
) -> Result<DeviceLight> {
    let field = Field::new(volume)?;
    let radius = params.validate(field.voxel_width)?;
    let directions = DirectionSet::icosphere(params.directions)?;
    let light = compute_light(
        gpu,
        &field,
        &directions,
        params,
        radius,
        GpuOptions::default(),
    )?;
    let texture = light_texture(gpu, &light, format)?;
    Ok(DeviceLight { light, texture })
}

/// Copies a light volume into a new 3D texture of `format`, on the device, chunk by chunk (each
/// chunk is a run of whole z-slices).
pub fn light_texture(gpu: &Gpu, light: &GpuLight, format: LightFormat) -> Result<wgpu::Texture> {
    let device = &gpu.device;
    let [nx, ny, nz] = light.dims.map(|d| d as u32);
    let half = format == LightFormat::R16Float;
    let texel_bytes = if half { 2 } else { 4 };
    let pitch_bytes = (nx * texel_bytes).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
        * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("vicinity.light_texture"),
        size: wgpu::Extent3d {
            width: nx,
            height: ny,
            depth_or_array_layers: nz,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D3,
        format: if half {
            wgpu::TextureFormat::R16Float
        } else {
            wgpu::TextureFormat::R32Float
        },
        usage: wgpu::TextureUsages::TEXTURE_BINDING
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("vicinity.texels"),
        source: wgpu::ShaderSource::Wgsl(layout::shader_source("texels", 1, 0).into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("vicinity.texels"),
        layout: None,
        module: &module,
        entry_point: Some("texels_main"),
        compilation_options: Default::default(),
        cache: None,
    });
    let slice = (nx * ny) as usize;
    let mut z0 = 0u32;
    for buffer in &light.buffers {
        let slices = (buffer.size() as usize / 4 / slice) as u32;
        let params = layout::TexelParams {
            nx,
            ny,
            nz: slices,
            pitch_words: pitch_bytes / 4,
            half: half as u32,
            ..Default::default()
        };
        let words = params.pitch_words as u64 * ny as u64 * slices as u64;
        let params_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("vicinity.texel_params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("vicinity.texels"),
            size: 4 * words,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("vicinity.texels"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[bind(0, &params_buf), bind(1, buffer), bind(2, &staging)],
        });
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("vicinity.texels"),
        });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("vicinity.texels"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &group, &[]);
            let groups = (words as u32).div_ceil(WORKGROUP).max(1);
            let x = groups.min(device.limits().max_compute_workgroups_per_dimension);
            pass.dispatch_workgroups(x, groups.div_ceil(x), 1);
        }
        encoder.copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo {
                buffer: &staging,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(pitch_bytes),
                    rows_per_image: Some(ny),
                },
            },
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: 0,
                origin: wgpu::Origin3d { x: 0, y: 0, z: z0 },
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::Extent3d {
                width: nx,
                height: ny,
                depth_or_array_layers: slices,
            },
        );
        gpu.queue.submit([encoder.finish()]);
        z0 += slices;
    }
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(gpu_error("validation", e));
    }
    Ok(texture)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_hold_whole_even_slices_and_respect_the_binding_count() {
        let mib128 = 128 << 20;
        // Fits: one chunk of everything (200³ normals are 96 MB).
        let c = Chunks::plan([200, 200, 200], mib128, 16).unwrap();
        assert_eq!((c.voxels, c.count), (8_000_000, 1));
        // 256³ normals are 201 MB: two chunks of 170 slices on lavapipe's 128 MiB.
        let c = Chunks::plan([256, 256, 256], mib128, 16).unwrap();
        assert_eq!((c.voxels, c.count), (170 * 65536, 2));
        // 512³ on a 128 MiB binding: 42 slices of 512² per chunk, 13 chunks, 44 bindings.
        let c = Chunks::plan([512, 512, 512], mib128, 64).unwrap();
        assert_eq!((c.voxels, c.count), (42 * 512 * 512, 13));
        assert!(Chunks::plan([512, 512, 512], mib128, 32)
            .unwrap_err()
            .to_string()
            .contains("13 chunks"));
        // Odd slices: an even number of them per chunk.
        let c = Chunks::plan([5, 7, 9], 12 * 35 * 5, 16).unwrap();
        assert_eq!((c.voxels, c.count), (4 * 35, 3));
        let ranges: Vec<_> = c.ranges(315).collect();
        assert_eq!(ranges, vec![0..140, 140..280, 280..315]);
    }
}
