//! Host of `shaders/sweep.wgsl` (`vicinity.sweep` and `vicinity.sweep_fallback`): the per-sweep
//! tables, the per-voxel chunks, and the dispatches of every sweep, sense by sense.
//!
//! ## The ring's depth
//! A stack entry is a position p' ≥ p + K + 1 ahead of the walk that is still within reach,
//! p' ≤ p + R with R = ⌊r/λ⌋, so at most R − K entries are ever live (and never more than the
//! line has distinct values). The ring is sized to the largest R − K over the run's sweeps,
//! capped at [`MAX_RING_DEPTH`]; only lines with more live entries than that (long monotone ramps
//! with a large r) overflow, and they are redone exactly by the fallback.

use std::num::NonZeroU64;
use std::sync::Arc;

use super::device::{Gpu, Pipeline, PipelineKey};
use super::layout::{self, Globals, Kernel, SweepParams};
use super::resources::{
    bind, empty, grid, layout_entry, pack16, read_buffer, storage, uniform, Chunks, READ, UNIFORM,
    WORKGROUP, WRITE,
};
use crate::directions::DirectionSet;
use crate::error::{GpuError, Result};
use crate::field::{Field, Ranks};
use crate::params::{Occlusion, Resolved};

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

/// The sweeps of one run, uploaded and bound: [`Sweeps::new`] prepares, [`Sweeps::run`]
/// dispatches, after which `accum` holds the two f32 sums of every voxel.
pub struct Sweeps {
    pub chunks: Chunks,
    pub ring_depth: u32,
    /// Σ L·c, Σ L_max·c interleaved, per chunk.
    pub accum: Vec<wgpu::Buffer>,
    pub globals: wgpu::Buffer,
    params: Vec<SweepParams>,
    /// Dynamic-offset stride of the per-sweep slots.
    align: usize,
    fallback_threads: u32,
    max_len: u32,
    overflow: wgpu::Buffer,
    group: wgpu::BindGroup,
    sweep: Arc<Pipeline>,
    fallback: Arc<Pipeline>,
}

impl Sweeps {
    pub fn new(
        gpu: &Gpu,
        field: &Field,
        directions: &DirectionSet,
        resolved: &Resolved,
        options: GpuOptions,
    ) -> Result<Sweeps> {
        let limits = gpu.device.limits();
        let tables = SweepTables::build(field, directions, resolved);
        let ring_depth = options
            .ring_depth
            .unwrap_or(tables.needed_depth.min(MAX_RING_DEPTH))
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
        if 4 * tables.tables.len() as u64 > limits.max_storage_buffer_binding_size {
            return Err(GpuError::Limit(format!(
                "line tables need {} bytes, more than one storage binding ({})",
                4 * tables.tables.len(),
                limits.max_storage_buffer_binding_size
            ))
            .into());
        }
        // Each fallback invocation's stack holds a whole line: (position, rank) pairs.
        let fallback_threads = ((limits.max_storage_buffer_binding_size / (8 * max_len as u64))
            .min(MAX_FALLBACK_THREADS as u64) as u32
            / WORKGROUP
            * WORKGROUP)
            .max(WORKGROUP);
        let step_test = resolved.step_test.as_ref();
        let globals = Globals {
            voxel_count: field.len() as u32,
            binary: (resolved.occlusion == Occlusion::Binary) as u32,
            heuristic: step_test.is_some() as u32,
            tangent_q: step_test.map_or(0, |t| t.tangent),
            max_steps: step_test.map_or(0, |t| t.max_steps as u32),
            fallback_threads,
            fallback_depth: max_len,
            loop_budget: if gpu.is_software() {
                SOFTWARE_LOOP_BUDGET
            } else {
                u32::MAX
            },
            chunk_voxels: chunks.voxels as u32,
            lut_offset: tables.lut_offset,
            floor: field.floor,
        };
        let (sweep, fallback) = pipelines(gpu, field, resolved, options, ring_depth, &chunks)?;
        let align = limits.min_uniform_buffer_offset_alignment.max(256) as usize;
        let globals = uniform(gpu, "vicinity.globals", bytemuck::bytes_of(&globals));
        let buffers = upload(
            gpu,
            field,
            &tables,
            &chunks,
            align,
            fallback_threads,
            max_len,
        );
        let group = bind_group(gpu, &sweep.layout, &globals, &buffers);
        Ok(Sweeps {
            chunks,
            ring_depth,
            accum: buffers.chunks.into_iter().map(|[_, _, a]| a).collect(),
            globals,
            params: tables.sweeps,
            align,
            fallback_threads,
            max_len,
            overflow: buffers.overflow,
            group,
            sweep,
            fallback,
        })
    }

    /// Dispatches every sweep, each sense in its own pass (ring walk, then the fallback for the
    /// walks that overflowed), calling `progress(done, total)` after each submission. Returns
    /// the number of walks the fallback redid.
    pub fn run(&self, gpu: &Gpu, progress: &mut dyn FnMut(usize, usize)) -> Result<u64> {
        let total = self.params.len();
        let indices: Vec<usize> = (0..total).collect();
        for batch in indices.chunks(SWEEPS_PER_SUBMIT) {
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("vicinity.sweeps"),
                });
            for &i in batch {
                for sense in 0..2 {
                    {
                        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                            label: Some("vicinity.sweep"),
                            timestamp_writes: None,
                        });
                        let offset = ((2 * i + sense) * self.align) as u32;
                        pass.set_bind_group(0, &self.group, &[offset]);
                        pass.set_pipeline(&self.sweep.pipeline);
                        let (x, y) = grid(gpu, self.params[i].line_count);
                        pass.dispatch_workgroups(x, y, 1);
                        pass.set_pipeline(&self.fallback.pipeline);
                        pass.dispatch_workgroups(self.fallback_threads / WORKGROUP, 1, 1);
                    }
                    // The overflow list starts empty for the next walk (the running total stays).
                    encoder.clear_buffer(&self.overflow, 0, Some(4));
                }
            }
            gpu.queue.submit([encoder.finish()]);
            gpu.wait()?;
            progress(batch[batch.len() - 1] + 1, total);
        }
        self.counters(gpu)
    }

    /// Walks redone by the fallback; an error when the loop budget ran out.
    fn counters(&self, gpu: &Gpu) -> Result<u64> {
        let counters = read_buffer(gpu, &self.overflow, 0, 16)?;
        let word = |i: usize| u32::from_le_bytes(counters[4 * i..4 * i + 4].try_into().unwrap());
        if word(3) > 0 {
            return Err(GpuError::Limit(format!(
                "{} line walks of up to {} voxels need more loop iterations than {} runs in one invocation (lavapipe stops every loop after 65 535 in all)",
                word(3),
                self.max_len,
                gpu.info.name
            ))
            .into());
        }
        Ok(word(1) as u64)
    }
}

/// The ring and fallback pipelines, specialised for this run (or generic).
fn pipelines(
    gpu: &Gpu,
    field: &Field,
    resolved: &Resolved,
    options: GpuOptions,
    ring_depth: u32,
    chunks: &Chunks,
) -> Result<(Arc<Pipeline>, Arc<Pipeline>)> {
    let mut entries = vec![
        layout_entry(0, UNIFORM, false),
        layout_entry(1, UNIFORM, true),
        layout_entry(2, READ, false),
        layout_entry(3, WRITE, false),
        layout_entry(4, WRITE, false),
    ];
    for c in 0..chunks.count as u32 {
        let b = layout::CHUNK_BINDING + 3 * c;
        entries.extend([
            layout_entry(b, READ, false),
            layout_entry(b + 1, READ, false),
            layout_entry(b + 2, WRITE, false),
        ]);
    }
    let choice = |on: bool| if options.generic { 2 } else { on as u32 };
    let key = |label, fallback: bool| PipelineKey {
        kernel: Kernel::Sweep,
        label,
        depth: ring_depth,
        chunks: chunks.count as u32,
        constants: vec![
            ("FALLBACK", fallback as u32),
            ("PACKED", !matches!(field.ranks, Ranks::U32(_)) as u32),
            ("BINARY", choice(resolved.occlusion == Occlusion::Binary)),
            ("HEURISTIC", choice(resolved.step_test.is_some())),
            ("SUBSET", choice(field.needed.is_some())),
        ],
    };
    Ok((
        gpu.pipeline(&key("vicinity.sweep", false), Some(&entries))?,
        gpu.pipeline(&key("vicinity.sweep_fallback", true), Some(&entries))?,
    ))
}

/// Buffers of the sweep bind group.
struct Buffers {
    sweep_params: wgpu::Buffer,
    tables: wgpu::Buffer,
    overflow: wgpu::Buffer,
    spill: wgpu::Buffer,
    /// Per chunk: ranks, normals, accum.
    chunks: Vec<[wgpu::Buffer; 3]>,
}

fn upload(
    gpu: &Gpu,
    field: &Field,
    tables: &SweepTables,
    chunks: &Chunks,
    align: usize,
    fallback_threads: u32,
    max_len: u32,
) -> Buffers {
    // Two slots per sweep: its lines walked in the sense of ω, then of −ω.
    let mut sweep_bytes = vec![0u8; 2 * align * tables.sweeps.len()];
    for (i, sp) in tables.sweeps.iter().enumerate() {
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
    let none = wgpu::BufferUsages::empty();
    // Every walk of the widest sweep could overflow: the list never runs out. A walk records
    // at most one entry, and a sweep has at most one non-empty line per voxel, however many
    // keys its box spans (a long thin volume swept across has millions of empty keys).
    let capacity = 2 * tables.max_lines.min(field.len()).max(1) as u32;
    let mut overflow_init = vec![0u32; 4 + 2 * capacity as usize];
    overflow_init[2] = capacity;
    let n = field.len();
    let chunk_bufs = chunks
        .ranges(n)
        .map(|range| {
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
            [
                storage(gpu, "vicinity.ranks", bytemuck::cast_slice(&words), none),
                storage(
                    gpu,
                    "vicinity.normals",
                    bytemuck::cast_slice(&normals),
                    none,
                ),
                empty(
                    gpu,
                    "vicinity.accum",
                    8 * range.len() as u64,
                    // COPY_SRC: a direction shard reads its sums back (`gpu::compute_sums`).
                    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                ),
            ]
        })
        .collect();
    Buffers {
        sweep_params: uniform(gpu, "vicinity.sweep_params", &sweep_bytes),
        tables: storage(
            gpu,
            "vicinity.tables",
            bytemuck::cast_slice(&tables.tables),
            none,
        ),
        overflow: storage(
            gpu,
            "vicinity.overflow",
            bytemuck::cast_slice(&overflow_init),
            wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
        ),
        spill: empty(
            gpu,
            "vicinity.spill",
            (fallback_threads as u64) * 2 * max_len as u64 * 4,
            wgpu::BufferUsages::STORAGE,
        ),
        chunks: chunk_bufs,
    }
}

fn bind_group(
    gpu: &Gpu,
    layout: &wgpu::BindGroupLayout,
    globals: &wgpu::Buffer,
    b: &Buffers,
) -> wgpu::BindGroup {
    let mut entries = vec![
        bind(0, globals),
        wgpu::BindGroupEntry {
            binding: 1,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &b.sweep_params,
                offset: 0,
                size: NonZeroU64::new(std::mem::size_of::<SweepParams>() as u64),
            }),
        },
        bind(2, &b.tables),
        bind(3, &b.overflow),
        bind(4, &b.spill),
    ];
    for (c, bufs) in b.chunks.iter().enumerate() {
        let at = layout::CHUNK_BINDING + 3 * c as u32;
        entries.extend([
            bind(at, &bufs[0]),
            bind(at + 1, &bufs[1]),
            bind(at + 2, &bufs[2]),
        ]);
    }
    gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("vicinity.sweep"),
        layout,
        entries: &entries,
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
    fn build(field: &Field, directions: &DirectionSet, resolved: &Resolved) -> SweepTables {
        let mut tables: Vec<i32> = Vec::new();
        let mut ranges: Vec<i32> = Vec::new();
        let mut sweeps: Vec<SweepParams> = Vec::new();
        let mut needed_depth = 1u32;
        let mut max_lines = 0usize;
        for &w in directions.pairs() {
            let set = field.lines(w);
            let reach = resolved.reach(set.step);
            let lag = resolved.lag(set.axis);
            needed_depth =
                needed_depth.max(reach.saturating_sub(lag).min(u32::MAX as usize) as u32);
            let table_offset = tables.len() as u32;
            tables.extend(set.base_index.iter().map(|&b| b as i32));
            tables.extend(&set.offsets[0]);
            tables.extend(&set.offsets[1]);
            let mut append = |rows: &[[u32; 2]]| {
                let at = ranges.len() as u32;
                ranges.extend(rows.iter().flatten().map(|&x| x as i32));
                at
            };
            let [range_offset0, range_offset1] = [0, 1].map(|s| append(&set.key_ranges[s]));
            let [span_offset0, span_offset1] = [0, 1].map(|s| append(&set.spans[s]));
            max_lines = max_lines.max(set.line_count());
            sweeps.push(SweepParams {
                omega_x: set.omega.x as f32,
                omega_y: set.omega.y as f32,
                omega_z: set.omega.z as f32,
                step: set.step as f32,
                radius: resolved.radius as f32,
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
        match &resolved.step_test {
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
