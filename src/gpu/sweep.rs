//! Host of the sweep kernels, `shaders/lockstep.wgsl` (`vicinity.lockstep`, every run's) and
//! `shaders/sweep.wgsl` (`vicinity.sweep`, and `vicinity.sweep_fallback` for both), on the walk
//! of `shaders/shared/walk.wgsl`: the per-sweep tables, the per-voxel chunks (and the lockstep
//! kernel's y-fastest copy for x-dominant sweeps, merged by `shaders/merge.wgsl`), and the
//! dispatches of every sweep (both senses in one lockstep pass, or a line-kernel pass per
//! sense), with one wait per run.
//!
//! ## The stack's depth
//! A stack entry is a position p' ≥ p + K + 1 ahead of the walk that is still within reach,
//! p' ≤ p + R with R = ⌊r/λ⌋, so at most R − K entries are ever live (and never more than the
//! line has distinct values). The ring is sized to the largest R − K over the run's sweeps,
//! capped at [`MAX_RING_DEPTH`]; only lines with more live entries than that (long monotone ramps
//! with a large r) overflow, and they are redone exactly by the fallback.

use std::num::NonZeroU64;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use super::device::{Gpu, Pipeline, PipelineKey};
use super::layout::{self, Globals, Kernel, Site, SweepParams};
use super::resources::{
    bind, bind_buffers, empty, grid, layout_entry, pack16, read_buffer, storage, uniform, Chunks,
    READ, UNIFORM, WORKGROUP, WRITE,
};
use crate::cancel::Cancel;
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
/// short of that, reporting the walk instead of silently computing a wrong value. The limiter
/// is one scalar per SIMD vector of invocations (8 on a 256-bit llvmpipe), so lanes looping
/// unevenly can reach it before any lane's own count does: the margin here covers the walks the
/// tests take, with the lockstep kernel's senses in a pass each (see
/// [`GpuOptions::senses_together`]).
const SOFTWARE_LOOP_BUDGET: u32 = 60_000;
/// Sweeps recorded per submission: keeps each submission short enough for a desktop GPU's
/// watchdog on large volumes.
const SWEEPS_PER_SUBMIT: usize = 8;

/// What the host records and waits for in one run of the sweep kernel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HostCounts {
    /// Compute dispatches (ring walks and fallbacks).
    pub dispatches: u64,
    /// Buffer clears between dispatches.
    pub clears: u64,
    /// Queue submissions (the counters' readback included).
    pub submits: u64,
    /// Blocking waits for the device (the counters' readback included).
    pub waits: u64,
    /// Dispatches merging the y-fastest copy's sums (one per chunk, only where the lockstep
    /// kernel swept along x; not in [`host_counts`]).
    pub merges: u64,
}

/// What [`Sweeps::run`] records for `sweeps` sweeps of `passes_per_sweep` passes each
/// ([`GpuOptions::passes_per_sweep`]), `fallback_sweeps` of which have walks that can overflow
/// the ring ([`SweepTables::live_bound`] deeper than it): per pass a ring dispatch (lockstep
/// walking both senses, or one sense), and in those sweeps an indirect fallback dispatch (of
/// no workgroups unless a walk overflowed) and two clears (the overflow list and the fallback's
/// dispatch size); a submission per [`SWEEPS_PER_SUBMIT`] sweeps, none waited for; one more
/// submission to read the counters and timestamps back, and the run's one blocking wait.
pub fn host_counts(passes_per_sweep: u64, sweeps: usize, fallback_sweeps: usize) -> HostCounts {
    let batches = sweeps.div_ceil(SWEEPS_PER_SUBMIT) as u64;
    let passes = passes_per_sweep * sweeps as u64;
    let fallbacks = passes_per_sweep * fallback_sweeps as u64;
    HostCounts {
        dispatches: passes + fallbacks,
        clears: 2 * fallbacks,
        submits: batches + 1,
        waits: 1,
        merges: 0,
    }
}

/// The sweep kernels: how invocations are laid over lines and where the stack lives.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub enum SweepKernel {
    /// `vicinity.lockstep`: 32 neighbouring line keys a workgroup, stepping through the same t;
    /// the stack in workgroup memory; normals as planes, both sums in one access.
    #[default]
    Lockstep,
    /// `vicinity.sweep`: each invocation walks its line from its own end; the ring in private
    /// memory (the kernel before `lockstep`, kept to compare them).
    Line,
}

impl SweepKernel {
    pub const ALL: [SweepKernel; 2] = [SweepKernel::Lockstep, SweepKernel::Line];

    pub fn name(self) -> &'static str {
        match self {
            SweepKernel::Lockstep => "lockstep",
            SweepKernel::Line => "line",
        }
    }

    /// The kernel a run on `gpu` uses: lockstep, unless `VICINITY_GPU_KERNEL` names the other
    /// (`line`; to compare them, or on lavapipe, where stepping lines together only adds
    /// iterations: measured slower there, see docs/performance.md). Every run and test on
    /// lavapipe uses the kernel hardware runs, with its senses in a pass each there
    /// ([`GpuOptions::senses_together`]).
    pub fn preferred(_gpu: &Gpu) -> SweepKernel {
        match std::env::var("VICINITY_GPU_KERNEL").as_deref() {
            Ok("line") => SweepKernel::Line,
            _ => SweepKernel::Lockstep,
        }
    }

    /// Normals as three planes per chunk (`SOA` in the WGSL).
    pub fn planar_normals(self) -> bool {
        self == SweepKernel::Lockstep
    }

    /// Invocations per workgroup.
    pub fn lanes(self) -> u32 {
        match self {
            SweepKernel::Lockstep => LOCKSTEP_LANES,
            SweepKernel::Line => WORKGROUP,
        }
    }
}

/// Lanes of a `vicinity.lockstep` workgroup (`LANES` in the WGSL).
pub const LOCKSTEP_LANES: u32 = 32;

/// The deepest lockstep stack `limit` bytes of workgroup storage hold (two u32 per entry and
/// lane, and the two step counters), at most [`MAX_RING_DEPTH`].
pub fn lockstep_depth_within(limit: u32) -> u32 {
    (limit.saturating_sub(8) / (8 * LOCKSTEP_LANES)).min(MAX_RING_DEPTH)
}

/// The stack depth a run uses: the deepest any sweep needs, within the kernel's room (and
/// `forced` when a test sets it).
pub fn ring_depth(
    kernel: SweepKernel,
    needed: u32,
    forced: Option<u32>,
    workgroup_storage: u32,
) -> u32 {
    let room = match kernel {
        SweepKernel::Lockstep => lockstep_depth_within(workgroup_storage),
        SweepKernel::Line => MAX_RING_DEPTH,
    };
    forced.unwrap_or(needed).min(room).max(1)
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
    /// Count every access of every kernel site (`TRACE` in the WGSL; [`super::trace`]), for
    /// checking the trace model against the kernel. Off in every real run.
    pub trace: bool,
    /// The sweep kernel.
    pub kernel: SweepKernel,
    /// The lockstep kernel walks a line's two senses in one invocation (one pass per sweep)
    /// rather than in a pass each; None: together, except on software adapters. lavapipe ends
    /// every loop once a SIMD vector of 8 invocations has looped 65 535 times in all, counted
    /// per vector, not per invocation, so the kernel's own count (`loop_budget`) can fall short
    /// of it when lanes loop unevenly; a pass per sense halves what one invocation loops, and
    /// is measured exact on every parity test there (both senses together is on short lines).
    pub senses_together: Option<bool>,
}

impl GpuOptions {
    /// Whether this run's kernel walks both senses in one pass (`software`: on lavapipe).
    pub fn both_senses(&self, software: bool) -> bool {
        self.kernel == SweepKernel::Lockstep && self.senses_together.unwrap_or(!software)
    }

    /// Passes per sweep: 1 with [`GpuOptions::both_senses`], else one per sense.
    pub fn passes_per_sweep(&self, software: bool) -> u64 {
        if self.both_senses(software) {
            1
        } else {
            2
        }
    }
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
    /// Per sweep: whether a walk can overflow the ring (else no fallback is recorded).
    may_overflow: Vec<bool>,
    /// Dynamic-offset stride of the per-sweep slots.
    align: usize,
    max_len: u32,
    /// Passes per sweep: 1 where the lockstep kernel walks both senses in one.
    passes: u64,
    /// Invocations per workgroup of the sweep kernel.
    lanes: u32,
    overflow: wgpu::Buffer,
    fallback_groups: wgpu::Buffer,
    group: wgpu::BindGroup,
    fallback_group: wgpu::BindGroup,
    /// The lockstep kernel's x-dominant sweeps: the same, over the y-fastest copy of the
    /// per-voxel arrays, its sums merged into `accum` after the last sweep.
    transposed: Option<Transposed>,
    sweep: Arc<Pipeline>,
    fallback: Arc<Pipeline>,
    /// What the last [`Sweeps::run`] recorded and waited for.
    pub host: std::cell::Cell<HostCounts>,
    /// The last run's passes on the device, from timestamps (None where the device has none).
    pub kernel_seconds: std::cell::Cell<Option<f64>>,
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
        let lockstep = options.kernel == SweepKernel::Lockstep;
        let tables = SweepTables::build(field, directions, resolved, lockstep);
        let ring_depth = ring_depth(
            options.kernel,
            tables.needed_depth,
            options.ring_depth,
            limits.max_compute_workgroup_storage_size,
        );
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
        let globals = Globals {
            fallback_threads,
            fallback_depth: max_len,
            chunk_voxels: chunks.voxels as u32,
            lut_offset: tables.lut_offset,
            ..globals(gpu, field, resolved)
        };
        let (sweep, fallback) = pipelines(gpu, field, resolved, options, ring_depth, &chunks)?;
        let align = limits.min_uniform_buffer_offset_alignment.max(256) as usize;
        let globals = uniform(gpu, "vicinity.globals", bytemuck::bytes_of(&globals));
        let plan = Plan {
            align,
            fallback_threads,
            max_len,
            planar: options.kernel.planar_normals(),
        };
        let buffers = upload(gpu, field, &tables, &chunks, plan);
        let bind = |fallback| {
            bind_group(
                gpu,
                &sweep.layout,
                &globals,
                &buffers,
                &buffers.chunks,
                fallback,
            )
        };
        let (group, fallback_group) = (bind(false), bind(true));
        let transposed = match tables.sweeps.iter().any(|s| s.transposed == 1) {
            true => Some(Transposed::new(
                gpu, field, &chunks, &sweep, &globals, &buffers,
            )?),
            false => None,
        };
        Ok(Sweeps {
            chunks,
            ring_depth,
            accum: buffers.chunks.into_iter().map(|[_, _, a]| a).collect(),
            globals,
            may_overflow: tables.live_bound.iter().map(|&l| l > ring_depth).collect(),
            params: tables.sweeps,
            align,
            max_len,
            passes: options.passes_per_sweep(gpu.is_software()),
            lanes: options.kernel.lanes(),
            overflow: buffers.overflow,
            fallback_groups: buffers.fallback_groups,
            group,
            fallback_group,
            transposed,
            sweep,
            fallback,
            host: Default::default(),
            kernel_seconds: Default::default(),
        })
    }

    /// Dispatches every sweep, in one pass (the line kernel: a pass per sense) of the ring walk
    /// and then, where a walk can overflow the ring, the fallback for the walks that did,
    /// dispatched indirectly, in
    /// submissions of [`SWEEPS_PER_SUBMIT`] sweeps that nothing waits for; `progress(done, total)` follows them as the device reports
    /// them done. One blocking wait at the end reads the counters (and the passes' timestamps,
    /// where the device has them) back. Returns the number of walks the fallback redid, or
    /// [`crate::Error::Cancelled`] before the next submission once `cancel` is set.
    pub fn run(
        &self,
        gpu: &Gpu,
        cancel: Option<&Cancel>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<u64> {
        let total = self.params.len();
        let indices: Vec<usize> = (0..total).collect();
        let mut host = HostCounts::default();
        let senses = self.passes as usize;
        let timer = Timer::new(gpu, senses * total);
        let done = Arc::new(AtomicUsize::new(0));
        let mut reported = 0;
        for batch in indices.chunks(SWEEPS_PER_SUBMIT) {
            crate::cancel::check(cancel)?;
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("vicinity.sweeps"),
                });
            for &i in batch {
                for sense in 0..senses {
                    {
                        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                            label: Some("vicinity.sweep"),
                            timestamp_writes: timer.as_ref().map(|t| t.writes(senses * i + sense)),
                        });
                        let offset = ((2 * i + sense) * self.align) as u32;
                        let (group, fallback_group) = match &self.transposed {
                            Some(t) if self.params[i].transposed == 1 => {
                                (&t.group, &t.fallback_group)
                            }
                            _ => (&self.group, &self.fallback_group),
                        };
                        pass.set_bind_group(0, group, &[offset]);
                        pass.set_pipeline(&self.sweep.pipeline);
                        let (x, y) = grid(gpu, self.params[i].line_count, self.lanes);
                        pass.dispatch_workgroups(x, y, 1);
                        host.dispatches += 1;
                        if self.may_overflow[i] {
                            pass.set_bind_group(0, fallback_group, &[offset]);
                            pass.set_pipeline(&self.fallback.pipeline);
                            pass.dispatch_workgroups_indirect(&self.fallback_groups, 0);
                            host.dispatches += 1;
                        }
                    }
                    // The overflow list and the fallback's size start empty for the next walk
                    // (the running total stays); no walk of a sweep that cannot overflow
                    // writes either.
                    if self.may_overflow[i] {
                        encoder.clear_buffer(&self.overflow, 0, Some(4));
                        encoder.clear_buffer(&self.fallback_groups, 0, Some(4));
                        host.clears += 2;
                    }
                }
            }
            gpu.queue.submit([encoder.finish()]);
            host.submits += 1;
            let (finished, last) = (done.clone(), batch[batch.len() - 1] + 1);
            gpu.queue.on_submitted_work_done(move || {
                finished.fetch_max(last, Ordering::Relaxed);
            });
            gpu.poll()?;
            let now = done.load(Ordering::Relaxed);
            if now > reported {
                reported = now;
                progress(now, total);
            }
        }
        let (counters, ticks) = self.read_back(gpu, timer, &mut host)?;
        host.submits += 1;
        host.waits += 1;
        if reported < total {
            progress(total, total);
        }
        self.host.set(host);
        self.kernel_seconds
            .set(ticks.map(|t| t * gpu.queue.get_timestamp_period() as f64 * 1e-9));
        self.counters(gpu, counters)
    }

    /// The overflow counters and the passes' total timestamp ticks, copied in one submission and
    /// read after the run's one wait.
    fn read_back(
        &self,
        gpu: &Gpu,
        timer: Option<Timer>,
        host: &mut HostCounts,
    ) -> Result<([u32; 4], Option<f64>)> {
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vicinity.sweep_readback"),
            });
        if let Some(t) = &self.transposed {
            host.merges += t.merge_into(gpu, &mut encoder, &self.accum);
        }
        let counters = empty(
            gpu,
            "vicinity.sweep_counters",
            16,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        encoder.copy_buffer_to_buffer(&self.overflow, 0, &counters, 0, 16);
        if let Some(t) = &timer {
            t.resolve(&mut encoder);
        }
        gpu.queue.submit([encoder.finish()]);
        let mut mapped = vec![map_read(&counters)];
        if let Some(t) = &timer {
            mapped.push(map_read(&t.staging));
        }
        gpu.wait()?;
        let mut views = Vec::new();
        for (buffer, rx) in mapped {
            rx.recv()
                .map_err(|e| GpuError::Other(format!("readback: {e}")))?
                .map_err(|e| GpuError::Other(format!("readback: {e}")))?;
            let view = buffer
                .get_mapped_range(..)
                .map_err(|e| GpuError::Other(format!("readback: {e}")))?;
            views.push(view.to_vec());
        }
        let words: &[u32] = bytemuck::cast_slice(&views[0]);
        let ticks = timer
            .as_ref()
            .map(|t| t.ticks(bytemuck::cast_slice(&views[1])));
        Ok(([words[0], words[1], words[2], words[3]], ticks))
    }

    /// Per [`Site`]: accesses, Σ index and Σ hash, as the kernel counted them (all zero unless
    /// the run was traced).
    pub fn trace_counts(&self, gpu: &Gpu) -> Result<Vec<[u32; 3]>> {
        let bytes = read_buffer(gpu, &self.overflow, 16, 4 * layout::TRACE_WORDS as u64)?;
        let words: &[u32] = bytemuck::cast_slice(&bytes);
        Ok((0..Site::ALL.len())
            .map(|i| [words[3 * i], words[3 * i + 1], words[3 * i + 2]])
            .collect())
    }

    /// Walks redone by the fallback; an error when the loop budget ran out.
    fn counters(&self, gpu: &Gpu, counters: [u32; 4]) -> Result<u64> {
        let word = |i: usize| counters[i];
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
        layout_entry(layout::FALLBACK_GROUPS_BINDING, WRITE, false),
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
    let lockstep = options.kernel == SweepKernel::Lockstep;
    let key = |kernel, label, fallback: Option<bool>| {
        let mut constants = vec![
            ("PACKED", !matches!(field.ranks, Ranks::U32(_)) as u32),
            ("BINARY", choice(resolved.occlusion == Occlusion::Binary)),
            ("HEURISTIC", choice(resolved.step_test.is_some())),
            ("SUBSET", choice(field.needed.is_some())),
            ("TRACE", options.trace as u32),
            // The fallback reads the normals as the run's kernel laid them out.
            ("SOA", options.kernel.planar_normals() as u32),
            ("PAIRED", (lockstep && fallback.is_none()) as u32),
        ];
        if lockstep && fallback.is_none() {
            constants.push(("BOTH", options.both_senses(gpu.is_software()) as u32));
        }
        if let Some(f) = fallback {
            constants.push(("FALLBACK", f as u32));
        }
        PipelineKey {
            kernel,
            label,
            depth: ring_depth,
            chunks: chunks.count as u32,
            constants,
        }
    };
    let sweep = if lockstep {
        key(Kernel::Lockstep, "vicinity.lockstep", None)
    } else {
        key(Kernel::Sweep, "vicinity.sweep", Some(false))
    };
    Ok((
        gpu.pipeline(&sweep, Some(&entries))?,
        gpu.pipeline(
            &key(Kernel::Sweep, "vicinity.sweep_fallback", Some(true)),
            Some(&entries),
        )?,
    ))
}

/// Buffers of the sweep bind group.
struct Buffers {
    sweep_params: wgpu::Buffer,
    tables: wgpu::Buffer,
    overflow: wgpu::Buffer,
    spill: wgpu::Buffer,
    /// The fallback's indirect dispatch (x, 1, 1), and a spare buffer bound in its place while
    /// the fallback reads it as arguments.
    fallback_groups: wgpu::Buffer,
    spare: wgpu::Buffer,
    /// Per chunk: ranks, normals, accum.
    chunks: Vec<[wgpu::Buffer; 3]>,
}

/// How [`upload`] lays the buffers out.
struct Plan {
    /// Dynamic-offset stride of the per-sweep slots.
    align: usize,
    fallback_threads: u32,
    max_len: u32,
    /// Normals as planes (the lockstep kernel).
    planar: bool,
}

fn upload(gpu: &Gpu, field: &Field, tables: &SweepTables, chunks: &Chunks, plan: Plan) -> Buffers {
    let Plan {
        align,
        fallback_threads,
        max_len,
        planar,
    } = plan;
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
    let mut overflow_init = vec![0u32; 4 + layout::TRACE_WORDS + 2 * capacity as usize];
    overflow_init[2] = capacity;
    let chunk_bufs = upload_chunks(gpu, field, chunks, planar, false);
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
        fallback_groups: storage(
            gpu,
            "vicinity.fallback_groups",
            bytemuck::cast_slice(&[0u32, 1, 1]),
            wgpu::BufferUsages::INDIRECT | wgpu::BufferUsages::COPY_DST,
        ),
        spare: empty(gpu, "vicinity.spare", 16, wgpu::BufferUsages::STORAGE),
        chunks: chunk_bufs,
    }
}

/// Per chunk: ranks, normals (planes when `planar`) and empty sums, x fastest or (`y_first`) in
/// the y-fastest order y + ny·(x + nx·z) within each chunk (chunks are whole z-slices).
fn upload_chunks(
    gpu: &Gpu,
    field: &Field,
    chunks: &Chunks,
    planar: bool,
    y_first: bool,
) -> Vec<[wgpu::Buffer; 3]> {
    let none = wgpu::BufferUsages::empty();
    let [nx, ny, _] = field.dims;
    chunks
        .ranges(field.len())
        .map(|range| {
            let order: Vec<usize> = if y_first {
                let slices = range.len() / (nx * ny);
                let first = range.start;
                (0..slices)
                    .flat_map(|z| {
                        (0..nx)
                            .flat_map(move |x| (0..ny).map(move |y| first + x + nx * (y + ny * z)))
                    })
                    .collect()
            } else {
                range.clone().collect()
            };
            let words: Vec<u32> = match &field.ranks {
                Ranks::U8(r) => pack16(order.iter().map(|&i| r[i] as u32)),
                Ranks::U16(r) => pack16(order.iter().map(|&i| r[i] as u32)),
                Ranks::U32(r) => order.iter().map(|&i| r[i]).collect(),
            };
            let normals: Vec<f32> = if planar {
                (0..3)
                    .flat_map(|a| order.iter().map(move |&i| field.normals[i][a]))
                    .collect()
            } else {
                order.iter().flat_map(|&i| field.normals[i]).collect()
            };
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
        .collect()
}

/// What every run's globals hold of the field and the parameters (the chunk, table and
/// fallback sizes are the run's).
fn globals(gpu: &Gpu, field: &Field, resolved: &Resolved) -> Globals {
    let step_test = resolved.step_test.as_ref();
    Globals {
        voxel_count: field.len() as u32,
        binary: (resolved.occlusion == Occlusion::Binary) as u32,
        heuristic: step_test.is_some() as u32,
        tangent_q: step_test.map_or(0, |t| t.tangent),
        max_steps: step_test.map_or(0, |t| t.max_steps as u32),
        fallback_threads: 0,
        fallback_depth: 0,
        loop_budget: if gpu.is_software() {
            SOFTWARE_LOOP_BUDGET
        } else {
            u32::MAX
        },
        chunk_voxels: 0,
        lut_offset: 0,
        floor: field.floor,
    }
}

/// The y-fastest copy the lockstep kernel's x-dominant sweeps walk, and the merge of its sums.
struct Transposed {
    group: wgpu::BindGroup,
    fallback_group: wgpu::BindGroup,
    /// Σ L·c, Σ L_max·c per chunk, y fastest.
    accum: Vec<wgpu::Buffer>,
    merge: Arc<Pipeline>,
    /// (nx, ny, 0, 0).
    dims: wgpu::Buffer,
}

impl Transposed {
    /// Uploads the y-fastest copy of `field`'s per-voxel arrays and binds it beside `buffers`.
    fn new(
        gpu: &Gpu,
        field: &Field,
        chunks: &Chunks,
        sweep: &Pipeline,
        globals: &wgpu::Buffer,
        buffers: &Buffers,
    ) -> Result<Transposed> {
        let copy = upload_chunks(gpu, field, chunks, true, true);
        Ok(Transposed {
            group: bind_group(gpu, &sweep.layout, globals, buffers, &copy, false),
            fallback_group: bind_group(gpu, &sweep.layout, globals, buffers, &copy, true),
            merge: merge_pipeline(gpu)?,
            dims: uniform(
                gpu,
                "vicinity.merge_dims",
                bytemuck::cast_slice(&[field.dims[0] as u32, field.dims[1] as u32, 0, 0]),
            ),
            accum: copy.into_iter().map(|[_, _, a]| a).collect(),
        })
    }

    /// Records the merge of every chunk's y-fastest sums into `accum`; returns the dispatches.
    fn merge_into(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        accum: &[wgpu::Buffer],
    ) -> u64 {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("vicinity.merge"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.merge.pipeline);
        for (t, a) in self.accum.iter().zip(accum) {
            let group = bind_buffers(
                gpu,
                "vicinity.merge",
                &self.merge.layout,
                &[&self.dims, t, a],
            );
            pass.set_bind_group(0, &group, &[]);
            let (x, y) = grid(gpu, (a.size() / 8) as u32, WORKGROUP);
            pass.dispatch_workgroups(x, y, 1);
        }
        self.accum.len() as u64
    }
}

fn merge_pipeline(gpu: &Gpu) -> Result<Arc<Pipeline>> {
    let entries = [
        layout_entry(0, UNIFORM, false),
        layout_entry(1, READ, false),
        layout_entry(2, WRITE, false),
    ];
    gpu.pipeline(
        &super::device::PipelineKey::plain(Kernel::Merge, "vicinity.merge"),
        Some(&entries),
    )
}

/// The sweep's bind group over `chunks`; the fallback's binds the spare buffer where the ring
/// walks write the fallback's dispatch size.
fn bind_group(
    gpu: &Gpu,
    layout: &wgpu::BindGroupLayout,
    globals: &wgpu::Buffer,
    b: &Buffers,
    chunks: &[[wgpu::Buffer; 3]],
    fallback: bool,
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
        bind(
            layout::FALLBACK_GROUPS_BINDING,
            if fallback {
                &b.spare
            } else {
                &b.fallback_groups
            },
        ),
    ];
    for (c, bufs) in chunks.iter().enumerate() {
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

/// Everything the sweep kernel reads per sweep, built once on the CPU (and read by the trace
/// model as the kernel reads it).
pub(crate) struct SweepTables {
    /// One i32 buffer: every sweep's base_index, o_0 and o_1 tables, then every sweep's key
    /// ranges, then the step-test tables (from `lut_offset`).
    pub tables: Vec<i32>,
    /// Per-sweep constants (one sense; the host writes a slot per sense).
    pub sweeps: Vec<SweepParams>,
    /// Per sweep, the most stack entries a walk can hold at once: min(R − K, n_a − K − 1), as
    /// an entry lies K + 1 to R steps ahead of the walk and within its line (n_a positions at
    /// most). A walk whose ring is at least this deep never overflows.
    pub live_bound: Vec<u32>,
    /// The largest live bound over the sweeps: a ring this deep never overflows.
    pub needed_depth: u32,
    /// The most line keys of any sweep.
    pub max_lines: usize,
    pub lut_offset: u32,
}

impl SweepTables {
    /// With `y_first`, the x-dominant sweeps index the y-fastest copy of the per-voxel arrays
    /// (`transposed`), so that neighbouring keys (along y) are neighbouring voxels.
    pub fn build(
        field: &Field,
        directions: &DirectionSet,
        resolved: &Resolved,
        y_first: bool,
    ) -> SweepTables {
        let [nx, ny, _] = field.dims.map(|d| d as i64);
        let mut tables: Vec<i32> = Vec::new();
        let mut ranges: Vec<i32> = Vec::new();
        let mut sweeps: Vec<SweepParams> = Vec::new();
        let mut live_bound = Vec::new();
        let mut max_lines = 0usize;
        for &w in directions.pairs() {
            let set = field.lines(w);
            let reach = resolved.reach(set.step);
            let lag = resolved.lag(set.axis);
            let live = reach
                .saturating_sub(lag)
                .min(set.base_index.len().saturating_sub(lag + 1));
            live_bound.push(live.min(u32::MAX as usize) as u32);
            let table_offset = tables.len() as u32;
            // y + ny·(x + nx·z) for x = t (in the grid walked), y = o_0(t), z = o_1(t).
            let transposed = y_first && set.axis == 0;
            let strides = if transposed {
                [1, nx * ny]
            } else {
                set.strides
            };
            if transposed {
                let origin = set.t_origin as i64;
                tables.extend((0..set.base_index.len()).map(|t| {
                    ((t as i64 - origin) * ny
                        + set.offsets[0][t] as i64
                        + set.offsets[1][t] as i64 * nx * ny) as i32
                }));
            } else {
                tables.extend(set.base_index.iter().map(|&b| b as i32));
            }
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
                stride0: strides[0] as u32,
                stride1: strides[1] as u32,
                table_offset,
                n_a: set.base_index.len() as u32,
                range_offset0,
                range_offset1,
                span_offset0,
                span_offset1,
                line_count: set.line_count() as u32,
                transposed: transposed as u32,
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
            needed_depth: live_bound.iter().copied().max().unwrap_or(0).max(1),
            live_bound,
            max_lines,
            lut_offset,
        }
    }
}

/// Timestamps at the start and end of every pass of a run, where the device has them.
struct Timer {
    sets: Vec<wgpu::QuerySet>,
    passes: usize,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
}

/// Passes per query set (two timestamps each, `wgpu::QUERY_SET_MAX_QUERIES` in all).
const PASSES_PER_SET: usize = wgpu::QUERY_SET_MAX_QUERIES as usize / 2;

impl Timer {
    fn new(gpu: &Gpu, passes: usize) -> Option<Timer> {
        if !gpu
            .device
            .features()
            .contains(wgpu::Features::TIMESTAMP_QUERY)
            || passes == 0
        {
            return None;
        }
        let sets = (0..passes.div_ceil(PASSES_PER_SET))
            .map(|k| {
                gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("vicinity.sweep_timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: (2 * (passes - k * PASSES_PER_SET).min(PASSES_PER_SET)) as u32,
                })
            })
            .collect();
        let bytes = 16 * passes as u64;
        Some(Timer {
            sets,
            passes,
            resolve: empty(
                gpu,
                "vicinity.sweep_timestamps",
                bytes,
                wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            ),
            staging: empty(
                gpu,
                "vicinity.sweep_timestamps_read",
                bytes,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
        })
    }

    fn writes(&self, pass: usize) -> wgpu::ComputePassTimestampWrites<'_> {
        let at = 2 * (pass % PASSES_PER_SET) as u32;
        wgpu::ComputePassTimestampWrites {
            query_set: &self.sets[pass / PASSES_PER_SET],
            beginning_of_pass_write_index: Some(at),
            end_of_pass_write_index: Some(at + 1),
        }
    }

    /// Copies every timestamp to the staging buffer (each set's at a multiple of 256 bytes).
    fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        for (k, set) in self.sets.iter().enumerate() {
            let count = 2 * (self.passes - k * PASSES_PER_SET).min(PASSES_PER_SET) as u32;
            let offset = (16 * k * PASSES_PER_SET) as u64;
            encoder.resolve_query_set(set, 0..count, &self.resolve, offset);
        }
        encoder.copy_buffer_to_buffer(&self.resolve, 0, &self.staging, 0, self.resolve.size());
    }

    /// Σ (end − start) over the passes, in ticks.
    fn ticks(&self, stamps: &[u64]) -> f64 {
        stamps
            .chunks_exact(2)
            .map(|p| p[1].saturating_sub(p[0]) as f64)
            .sum()
    }
}

/// Starts mapping `buffer` for reading; the receiver gets the result once the device has polled.
fn map_read(
    buffer: &wgpu::Buffer,
) -> (
    &wgpu::Buffer,
    std::sync::mpsc::Receiver<std::result::Result<(), wgpu::BufferAsyncError>>,
) {
    let (tx, rx) = std::sync::mpsc::channel();
    buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    (buffer, rx)
}
