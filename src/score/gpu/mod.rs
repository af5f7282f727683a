//! The wgpu scoring engine: the fused WGSL kernels of `shaders/` behind [`ScoreEngine`].
//!
//! Device creation ([`GpuContext`]) is kept apart from the work ([`GpuEngine`]), so tests
//! and tools can hand in their own (lavapipe) device. One call of [`GpuEngine::score`]
//! scores every job in one submission: the jobs' exemplars go into one buffer with per-job
//! column ranges, the patch rows of each job become tasks of the fused kernel (one dispatch
//! per patch slab), a counts kernel follows, and one readback returns classes, scores and
//! counts. Patches that lie within epsilon of a threshold or a tie are re-decided on the
//! host in f64 ([`redecide`]), so the decisions equal the CPU engine's.
//!
//! Normalisation happens on upload, never per pair: exemplar rows are the unit rows of
//! [`ExemplarSet::unit`], and each patch's `1/‖x‖` comes from [`PatchStore`] (computed once
//! in f64), and scales the max of raw dots in the kernel's epilogue.
//!
//! The store is streamed in slabs of whole rows that each fit one storage binding and one
//! buffer (the adapter's limits, or a smaller forced limit); slabs are uploaded on first
//! use and cached by [`PatchStore::id`], so the simulator's per-step calls re-upload
//! nothing.

mod context;
mod layout;

pub use context::{adapter_label, list_adapters, AdapterPreference, GpuContext};
use layout::{ClassRange, CountUniform, ScoreUniform, Task};

use super::shaders::Kernel;
use super::{
    block_of_patch, redecide, validate_jobs, BackendKind, ImageScore, Job, ScoreEngine, ScoreParams,
};
use crate::store::PatchStore;
use crate::{Error, Result};
use std::collections::HashSet;
use std::sync::{mpsc, Mutex};
use wgpu::util::DeviceExt;

/// The fused score kernel variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// Register tiles without workgroup memory or barriers: for CPU adapters (lavapipe).
    RegisterTile,
    /// Workgroup tiles in shared memory: for real GPUs.
    WorkgroupTile,
    /// Workgroup tiles with the row reduction by subgroup shuffles.
    WorkgroupTileSubgroup,
}

impl Variant {
    /// Register tiles on a CPU adapter; otherwise workgroup tiles, with subgroups where
    /// the device has them and every subgroup size fits the kernel.
    pub fn for_device(info: &wgpu::AdapterInfo, device: &wgpu::Device) -> Self {
        if info.device_type == wgpu::DeviceType::Cpu {
            Variant::RegisterTile
        } else if subgroups_fit(info, device) {
            Variant::WorkgroupTileSubgroup
        } else {
            Variant::WorkgroupTile
        }
    }

    fn kernel(self) -> Kernel {
        match self {
            Variant::RegisterTile => Kernel::ScoreRegTile,
            Variant::WorkgroupTile => Kernel::ScoreTiled,
            Variant::WorkgroupTileSubgroup => Kernel::ScoreTiledSubgroup,
        }
    }

    /// Patch rows one workgroup of the kernel covers.
    fn rows_per_workgroup(self) -> u32 {
        match self {
            Variant::RegisterTile => 16 * 8,
            Variant::WorkgroupTile | Variant::WorkgroupTileSubgroup => 64,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Variant::RegisterTile => "register-tile",
            Variant::WorkgroupTile => "workgroup-tile",
            Variant::WorkgroupTileSubgroup => "workgroup-tile+subgroups",
        }
    }
}

/// The subgroup kernel needs 8 adjacent lanes per row group: sizes 8..=128, powers of 2.
fn subgroups_fit(info: &wgpu::AdapterInfo, device: &wgpu::Device) -> bool {
    device.features().contains(wgpu::Features::SUBGROUP)
        && info.subgroup_min_size >= 8
        && info.subgroup_max_size <= 128
        && info.subgroup_min_size.is_power_of_two()
        && info.subgroup_max_size.is_power_of_two()
}

/// Default bytes of patch slabs kept on the device between calls.
pub const DEFAULT_CACHE_BUDGET_BYTES: u64 = 1 << 30;

/// The uploaded slabs of one store.
struct StoreCache {
    store_id: u64,
    dim4: usize,
    slab_rows: usize,
    slabs: Vec<Option<Slab>>,
    bytes: u64,
}

struct Slab {
    patches: wgpu::Buffer,
    inv_norms: wgpu::Buffer,
    bytes: u64,
}

/// The wgpu backend. Build it with [`GpuEngine::from_context`] or [`GpuEngine::new`].
pub struct GpuEngine {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    variant: Variant,
    score_pipeline: wgpu::ComputePipeline,
    counts_pipeline: wgpu::ComputePipeline,
    /// Bytes per storage binding and per buffer this engine uses: the adapter's limits, or
    /// less when forced by [`GpuEngine::with_chunk_limit_bytes`].
    chunk_limit: u64,
    cache_budget: u64,
    cache: Mutex<Option<StoreCache>>,
}

impl std::fmt::Debug for GpuEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuEngine")
            .field("adapter", &adapter_label(&self.info))
            .field("variant", &self.variant)
            .field("chunk_limit", &self.chunk_limit)
            .finish()
    }
}

/// Waits for an error scope and turns a caught error into [`Error::Gpu`].
fn pop_scope(scope: wgpu::ErrorScopeGuard, what: &str) -> Result<()> {
    match pollster::block_on(scope.pop()) {
        None => Ok(()),
        Some(e) => Err(Error::gpu(format!("{what}: {e}"))),
    }
}

impl GpuEngine {
    /// An engine on a context from [`GpuContext::new`].
    pub fn from_context(ctx: GpuContext) -> Result<Self> {
        Self::new(ctx.device, ctx.queue, ctx.info)
    }

    /// An engine on any device; the kernel variant follows the adapter type.
    pub fn new(device: wgpu::Device, queue: wgpu::Queue, info: wgpu::AdapterInfo) -> Result<Self> {
        // Errors outside our scopes would panic by default; report them instead. Every
        // operation of the engine runs inside scopes, so this should stay silent.
        device.on_uncaptured_error(std::sync::Arc::new(|e| {
            eprintln!("reefscout: uncaptured wgpu error: {e}");
        }));
        let variant = Variant::for_device(&info, &device);
        let limits = device.limits();
        let chunk_limit = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let counts_pipeline = make_pipeline(&device, Kernel::Counts)?;
        let score_pipeline = make_pipeline(&device, variant.kernel())?;
        Ok(Self {
            device,
            queue,
            info,
            variant,
            score_pipeline,
            counts_pipeline,
            chunk_limit,
            cache_budget: DEFAULT_CACHE_BUDGET_BYTES,
            cache: Mutex::new(None),
        })
    }

    /// Forces a kernel variant (tests run the workgroup-tiled kernels on lavapipe this way).
    pub fn with_variant(mut self, variant: Variant) -> Result<Self> {
        if variant == Variant::WorkgroupTileSubgroup && !subgroups_fit(&self.info, &self.device) {
            return Err(Error::gpu(format!(
                "{} has no subgroups of 8..=128 lanes",
                adapter_label(&self.info)
            )));
        }
        self.score_pipeline = make_pipeline(&self.device, variant.kernel())?;
        self.variant = variant;
        Ok(self)
    }

    /// Caps the bytes per storage binding and per buffer below the device's limits, so a
    /// test can force the chunked path on a small store. Clears the upload cache.
    pub fn with_chunk_limit_bytes(mut self, bytes: u64) -> Self {
        let limits = self.device.limits();
        self.chunk_limit = bytes
            .min(limits.max_storage_buffer_binding_size)
            .min(limits.max_buffer_size)
            .max(16);
        self.cache = Mutex::new(None);
        self
    }

    /// Caps the bytes of patch slabs kept uploaded between calls (default
    /// [`DEFAULT_CACHE_BUDGET_BYTES`]); slabs a call needs are uploaded regardless.
    pub fn with_cache_budget_bytes(mut self, bytes: u64) -> Self {
        self.cache_budget = bytes;
        self
    }

    pub fn variant(&self) -> Variant {
        self.variant
    }
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }
    /// Bytes per binding and per buffer in use.
    pub fn chunk_limit_bytes(&self) -> u64 {
        self.chunk_limit
    }

    /// Slabs of patch rows the store is split into at the current chunk limit.
    pub fn slab_count(&self, store: &PatchStore) -> Result<usize> {
        let rows = self.slab_rows(store.dim().div_ceil(4))?;
        Ok((store.images() * store.patches()).div_ceil(rows))
    }

    fn slab_rows(&self, dim4: usize) -> Result<usize> {
        let row_bytes = dim4 as u64 * 16;
        let rows = self.chunk_limit / row_bytes;
        if rows == 0 {
            return Err(Error::gpu(format!(
                "one patch row of {row_bytes} bytes exceeds the {} bytes per binding",
                self.chunk_limit
            )));
        }
        // Keep every index the kernels compute inside u32.
        Ok(rows.min(u32::MAX as u64 / dim4 as u64) as usize)
    }

    /// Makes sure slabs `needed` of `store` are on the device, evicting unneeded slabs
    /// while over the cache budget.
    fn ensure_slabs(
        &self,
        cache: &mut Option<StoreCache>,
        store: &PatchStore,
        needed: &HashSet<usize>,
    ) -> Result<()> {
        let dim = store.dim();
        let dim4 = dim.div_ceil(4);
        let slab_rows = self.slab_rows(dim4)?;
        let total_rows = store.images() * store.patches();
        let fresh = match cache {
            Some(c) => c.store_id != store.id() || c.dim4 != dim4 || c.slab_rows != slab_rows,
            None => true,
        };
        if fresh {
            *cache = Some(StoreCache {
                store_id: store.id(),
                dim4,
                slab_rows,
                slabs: (0..total_rows.div_ceil(slab_rows)).map(|_| None).collect(),
                bytes: 0,
            });
        }
        let c = cache.as_mut().expect("cache set above");
        let mut want: Vec<usize> = needed.iter().copied().collect();
        want.sort_unstable();
        for s in want {
            if c.slabs[s].is_some() {
                continue;
            }
            let first = s * slab_rows;
            let end = ((s + 1) * slab_rows).min(total_rows);
            let bytes = ((end - first) * (dim4 * 16 + 4)) as u64;
            if c.bytes + bytes > self.cache_budget {
                for (i, slot) in c.slabs.iter_mut().enumerate() {
                    if c.bytes + bytes <= self.cache_budget {
                        break;
                    }
                    if !needed.contains(&i) {
                        if let Some(old) = slot.take() {
                            c.bytes -= old.bytes;
                        }
                    }
                }
            }
            let raw = &store.data()[first * dim..end * dim];
            let padded;
            let rows: &[f32] = if dim.is_multiple_of(4) {
                raw
            } else {
                padded = pad_rows(raw, dim, dim4 * 4);
                &padded
            };
            let patches = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("patch slab"),
                    contents: bytemuck::cast_slice(rows),
                    usage: wgpu::BufferUsages::STORAGE,
                });
            let inv_norms = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("patch inverse norms"),
                    contents: bytemuck::cast_slice(&store.all_inv_norms()[first..end]),
                    usage: wgpu::BufferUsages::STORAGE,
                });
            c.bytes += bytes;
            c.slabs[s] = Some(Slab {
                patches,
                inv_norms,
                bytes,
            });
        }
        Ok(())
    }

    /// Splits jobs into batches whose exemplars, outputs and counts each fit one binding.
    fn batches(
        &self,
        jobs: &[Job<'_>],
        dim4: usize,
        patches: usize,
        classes: usize,
        blocks: usize,
    ) -> Result<Vec<std::ops::Range<usize>>> {
        let lim = self.chunk_limit;
        let limits = self.device.limits();
        let max_jobs = limits.max_compute_workgroups_per_dimension as usize;
        // One readback buffer holds a batch's scores, codes and counts.
        let max_readback = limits.max_buffer_size;
        let out_bytes = (patches * 4) as u64;
        let count_bytes = (classes * (1 + blocks) * 4) as u64;
        if out_bytes > lim || count_bytes > lim || 2 * out_bytes + count_bytes > max_readback {
            return Err(Error::gpu(format!(
                "one image's {patches} results or counts exceed the {lim} bytes per binding"
            )));
        }
        let mut out = Vec::new();
        let mut start = 0;
        let (mut ex, mut n) = (0u64, 0usize);
        for (j, job) in jobs.iter().enumerate() {
            let rows: usize = job.classes.iter().map(|s| s.len()).sum();
            let bytes = (rows * dim4 * 16) as u64;
            if bytes > lim {
                return Err(Error::gpu(format!(
                    "job {j}: {rows} exemplars need {bytes} bytes, over the {lim} bytes per binding"
                )));
            }
            let fits = ex + bytes <= lim
                && (n as u64 + 1) * out_bytes <= lim
                && (n as u64 + 1) * count_bytes <= lim
                && (n as u64 + 1) * (2 * out_bytes + count_bytes) <= max_readback
                && n < max_jobs;
            if !fits {
                out.push(start..j);
                start = j;
                ex = 0;
                n = 0;
            }
            ex += bytes;
            n += 1;
        }
        out.push(start..jobs.len());
        Ok(out)
    }

    /// Scores one batch of jobs in one submission.
    fn score_batch(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
        block_of: &[u32],
    ) -> Result<Vec<ImageScore>> {
        let dim = store.dim();
        let dim4 = dim.div_ceil(4);
        let p = store.patches();
        let classes = params.sigma.len();
        let blocks = params.split * params.split;
        let slab_rows = self.slab_rows(dim4)?;
        let limits = self.device.limits();
        let max_groups = limits.max_compute_workgroups_per_dimension as usize;

        // Exemplars of every job in one buffer, with absolute class row ranges.
        let mut exemplars: Vec<f32> = Vec::new();
        let mut ranges: Vec<ClassRange> = Vec::new();
        let mut class_base = Vec::with_capacity(jobs.len());
        for job in jobs {
            class_base.push(ranges.len() as u32);
            for (set, &sigma) in job.classes.iter().zip(&params.sigma) {
                let lo = (exemplars.len() / (dim4 * 4)) as u32;
                if dim.is_multiple_of(4) {
                    exemplars.extend_from_slice(set.unit());
                } else {
                    exemplars.extend(pad_rows(set.unit(), dim, dim4 * 4));
                }
                let hi = (exemplars.len() / (dim4 * 4)) as u32;
                ranges.push(ClassRange {
                    lo,
                    hi,
                    sigma,
                    _pad: 0,
                });
            }
        }
        if exemplars.is_empty() {
            exemplars.resize(4, 0.0); // a binding cannot be empty
        }

        // Tasks, grouped by slab.
        let n_slabs = (store.images() * p).div_ceil(slab_rows);
        let mut per_slab: Vec<Vec<Task>> = vec![Vec::new(); n_slabs];
        for (b, job) in jobs.iter().enumerate() {
            let g0 = job.image * p;
            let g1 = g0 + p;
            for (s, tasks) in per_slab
                .iter_mut()
                .enumerate()
                .take((g1 - 1) / slab_rows + 1)
                .skip(g0 / slab_rows)
            {
                let lo = g0.max(s * slab_rows);
                let hi = g1.min((s + 1) * slab_rows);
                tasks.push(Task {
                    row_start: (lo - s * slab_rows) as u32,
                    rows: (hi - lo) as u32,
                    out_start: (b * p + lo - g0) as u32,
                    class_base: class_base[b],
                    n_classes: job.classes.len() as u32,
                    _pad: [0; 3],
                });
            }
        }
        let needed: HashSet<usize> = (0..n_slabs).filter(|&s| !per_slab[s].is_empty()).collect();

        // Dispatches: (slab, first task, tasks, workgroups along x).
        let rows_per_wg = self.variant.rows_per_workgroup() as usize;
        let mut tasks: Vec<Task> = Vec::new();
        let mut dispatches: Vec<(usize, u32, u32, u32)> = Vec::new();
        for (s, list) in per_slab.iter().enumerate() {
            for group in list.chunks(max_groups) {
                let max_rows = group.iter().map(|t| t.rows as usize).max().unwrap_or(0);
                let x = max_rows.div_ceil(rows_per_wg);
                if x > max_groups {
                    return Err(Error::gpu(format!(
                        "{max_rows} rows need {x} workgroups, over the {max_groups} per dimension"
                    )));
                }
                dispatches.push((s, tasks.len() as u32, group.len() as u32, x as u32));
                tasks.extend_from_slice(group);
            }
        }
        let align = limits.min_uniform_buffer_offset_alignment.max(16) as u64;
        let mut uniforms = vec![0u8; (align as usize) * dispatches.len()];
        for (i, &(_, base, _, _)) in dispatches.iter().enumerate() {
            let u = ScoreUniform {
                task_base: base,
                dim4: dim4 as u32,
                epsilon: params.epsilon,
                _pad: 0,
            };
            let at = i * align as usize;
            uniforms[at..at + 16].copy_from_slice(bytemuck::bytes_of(&u));
        }

        let mut cache = self
            .cache
            .lock()
            .map_err(|_| Error::gpu("upload cache poisoned by an earlier panic"))?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let work = (|| -> Result<wgpu::Buffer> {
            self.ensure_slabs(&mut cache, store, &needed)?;
            let c = cache.as_ref().expect("ensure_slabs fills the cache");
            let dev = &self.device;
            let init = |label: &str, contents: &[u8], usage: wgpu::BufferUsages| {
                dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents,
                    usage,
                })
            };
            let storage = wgpu::BufferUsages::STORAGE;
            let uniform_buf = init("score params", &uniforms, wgpu::BufferUsages::UNIFORM);
            let ex_buf = init("exemplars", bytemuck::cast_slice(&exemplars), storage);
            let task_buf = init("tasks", bytemuck::cast_slice(&tasks), storage);
            let range_buf = init("class ranges", bytemuck::cast_slice(&ranges), storage);
            let block_buf = init("block of patch", bytemuck::cast_slice(block_of), storage);
            let count_uniform = CountUniform {
                patches: p as u32,
                classes: classes as u32,
                blocks: blocks as u32,
                _pad: 0,
            };
            let count_u_buf = init(
                "count params",
                bytemuck::bytes_of(&count_uniform),
                wgpu::BufferUsages::UNIFORM,
            );
            let out_bytes = (jobs.len() * p * 4) as u64;
            let count_bytes = (jobs.len() * classes * (1 + blocks) * 4) as u64;
            let out_usage = storage | wgpu::BufferUsages::COPY_SRC;
            let mk = |label: &str, size: u64, usage: wgpu::BufferUsages| {
                dev.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage,
                    mapped_at_creation: false,
                })
            };
            let score_buf = mk("scores", out_bytes, out_usage);
            let code_buf = mk("codes", out_bytes, out_usage);
            let count_buf = mk(
                "counts",
                count_bytes,
                out_usage | wgpu::BufferUsages::COPY_DST,
            );
            let readback = mk(
                "readback",
                2 * out_bytes + count_bytes,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            );

            let score_layout = self.score_pipeline.get_bind_group_layout(0);
            let bind_groups: Vec<wgpu::BindGroup> = dispatches
                .iter()
                .enumerate()
                .map(|(i, &(s, _, _, _))| {
                    let slab = c.slabs[s].as_ref().expect("needed slabs are uploaded");
                    dev.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: Some("score"),
                        layout: &score_layout,
                        entries: &[
                            wgpu::BindGroupEntry {
                                binding: 0,
                                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                    buffer: &uniform_buf,
                                    offset: i as u64 * align,
                                    size: wgpu::BufferSize::new(16),
                                }),
                            },
                            entry(1, &slab.patches),
                            entry(2, &slab.inv_norms),
                            entry(3, &ex_buf),
                            entry(4, &task_buf),
                            entry(5, &range_buf),
                            entry(6, &score_buf),
                            entry(7, &code_buf),
                        ],
                    })
                })
                .collect();
            let count_bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("counts"),
                layout: &self.counts_pipeline.get_bind_group_layout(0),
                entries: &[
                    entry(0, &count_u_buf),
                    entry(1, &code_buf),
                    entry(2, &block_buf),
                    entry(3, &count_buf),
                ],
            });

            let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("score"),
            });
            enc.clear_buffer(&count_buf, 0, None);
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("score"),
                    timestamp_writes: None,
                });
                pass.set_pipeline(&self.score_pipeline);
                for (bg, &(_, _, n_tasks, x)) in bind_groups.iter().zip(&dispatches) {
                    pass.set_bind_group(0, bg, &[]);
                    pass.dispatch_workgroups(x, n_tasks, 1);
                }
                pass.set_pipeline(&self.counts_pipeline);
                pass.set_bind_group(0, &count_bg, &[]);
                pass.dispatch_workgroups(jobs.len() as u32, 1, 1);
            }
            enc.copy_buffer_to_buffer(&score_buf, 0, &readback, 0, out_bytes);
            enc.copy_buffer_to_buffer(&code_buf, 0, &readback, out_bytes, out_bytes);
            enc.copy_buffer_to_buffer(&count_buf, 0, &readback, 2 * out_bytes, count_bytes);
            self.queue.submit([enc.finish()]);
            Ok(readback)
        })();
        let caught = pop_scope(validation, "validation").and(pop_scope(oom, "out of memory"));
        drop(cache);
        let readback = match (work, caught) {
            (Err(e), _) | (Ok(_), Err(e)) => return Err(e),
            (Ok(b), Ok(())) => b,
        };

        let (tx, rx) = mpsc::channel();
        readback.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::gpu(format!("wait for the device: {e}")))?;
        rx.recv()
            .map_err(|_| Error::gpu("readback callback never ran"))?
            .map_err(|e| Error::gpu(format!("map the readback buffer: {e}")))?;
        let (scores, codes, counts) = {
            let view = readback
                .slice(..)
                .get_mapped_range()
                .map_err(|e| Error::gpu(format!("read the readback buffer: {e}")))?;
            let n = jobs.len() * p * 4;
            let scores: Vec<f32> = bytemuck::pod_collect_to_vec(&view[..n]);
            let codes: Vec<u32> = bytemuck::pod_collect_to_vec(&view[n..2 * n]);
            let counts: Vec<u32> = bytemuck::pod_collect_to_vec(&view[2 * n..]);
            (scores, codes, counts)
        };
        readback.unmap();

        let per_job = classes * (1 + blocks);
        Ok(jobs
            .iter()
            .enumerate()
            .map(|(b, job)| {
                let codes = &codes[b * p..(b + 1) * p];
                let mut class: Vec<u8> = codes.iter().map(|&c| (c & 0xff) as u8).collect();
                let mut score = scores[b * p..(b + 1) * p].to_vec();
                let cnt = &counts[b * per_job..(b + 1) * per_job];
                let mut counts = cnt[..classes].to_vec();
                let mut block_counts = cnt[classes..].to_vec();
                let mut redecided = 0;
                for (i, &code) in codes.iter().enumerate() {
                    if code >> 8 == 0 {
                        continue;
                    }
                    redecided += 1;
                    let (c, s) = redecide(store.patch(job.image, i), &job.classes, &params.sigma);
                    let old = class[i];
                    if c != old {
                        let blk = block_of[i] as usize * classes;
                        if old > 0 {
                            counts[old as usize - 1] -= 1;
                            block_counts[blk + old as usize - 1] -= 1;
                        }
                        if c > 0 {
                            counts[c as usize - 1] += 1;
                            block_counts[blk + c as usize - 1] += 1;
                        }
                    }
                    class[i] = c;
                    score[i] = s;
                }
                ImageScore {
                    class,
                    score,
                    counts,
                    block_counts,
                    redecided,
                }
            })
            .collect())
    }
}

fn entry(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buffer.as_entire_binding(),
    }
}

/// Copies `[n, dim]` rows into `[n, width]` rows padded with zeros (zeros add nothing to a
/// dot product).
fn pad_rows(rows: &[f32], dim: usize, width: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() / dim * width);
    for row in rows.chunks_exact(dim) {
        out.extend_from_slice(row);
        out.resize(out.len() + width - dim, 0.0);
    }
    out
}

fn make_pipeline(device: &wgpu::Device, kernel: Kernel) -> Result<wgpu::ComputePipeline> {
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(kernel.file()),
        source: wgpu::ShaderSource::Wgsl(kernel.source().into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(kernel.file()),
        layout: None,
        module: &module,
        entry_point: Some(kernel.entry()),
        compilation_options: Default::default(),
        cache: None,
    });
    pop_scope(scope, kernel.file())?;
    Ok(pipeline)
}

impl ScoreEngine for GpuEngine {
    fn kind(&self) -> BackendKind {
        BackendKind::Gpu
    }

    fn describe(&self) -> String {
        format!(
            "gpu: {} [{}]",
            adapter_label(&self.info),
            self.variant.as_str()
        )
    }

    fn score(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
    ) -> Result<Vec<ImageScore>> {
        if jobs.is_empty() {
            return Ok(Vec::new());
        }
        let side = validate_jobs(store, jobs, params)?;
        let block_of = block_of_patch(side, params.split);
        let dim4 = store.dim().div_ceil(4);
        let classes = params.sigma.len();
        let blocks = params.split * params.split;
        let mut out = Vec::with_capacity(jobs.len());
        for range in self.batches(jobs, dim4, store.patches(), classes, blocks)? {
            out.extend(self.score_batch(store, &jobs[range], params, &block_of)?);
        }
        Ok(out)
    }
}
