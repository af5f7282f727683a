//! The wgpu scoring engine: the fused WGSL kernels of `shaders/` behind [`ScoreEngine`].
//!
//! Device creation ([`GpuContext`]) is kept apart from the work ([`GpuEngine`]), so tests
//! and tools can hand in their own (lavapipe) device. One call of [`GpuEngine::score`]
//! scores every job in one submission: the jobs' exemplars go into one buffer with per-job
//! column ranges, the patch rows of each job become tasks of the fused kernel (one dispatch
//! per patch slab), a counts kernel follows, and one readback returns classes, scores and
//! counts. Patches that lie within epsilon of a threshold or a tie are re-decided on the
//! host in f64 through the shared [`crate::score::decide`](mod@crate::score::decide), so the decisions equal the CPU
//! engine's.
//!
//! Normalisation happens on upload, never per pair: exemplar rows are the unit rows of
//! [`ExemplarSet::unit`](crate::score::ExemplarSet::unit), and each patch's `1/‖x‖` comes from [`PatchStore`] (computed once
//! in f64), and scales the max of raw dots in the kernel's epilogue.
//!
//! The store is streamed in slabs of whole rows that each fit one storage binding and one
//! buffer (the adapter's limits, or a smaller forced limit); slabs are uploaded on first
//! use and cached by [`PatchStore::id`], so the simulator's per-step calls re-upload
//! nothing.

mod context;
mod layout;
mod plan;
mod readback;
mod slabs;

pub use context::{adapter_label, list_adapters, AdapterPreference, GpuContext};
pub use slabs::DEFAULT_CACHE_BUDGET_BYTES;

use layout::CountUniform;
use plan::Plan;
use slabs::StoreCache;

use super::shaders::Kernel;
use super::{BackendKind, ImageScore, Job, ScoreEngine, ScoreParams};
use crate::store::PatchStore;
use crate::{Error, Result};
use std::sync::Mutex;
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
        slabs::slab_rows(self.chunk_limit, dim4)
    }

    /// Scores one batch of jobs in one submission.
    fn score_batch(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
        block_of: &[u32],
    ) -> Result<Vec<ImageScore>> {
        let limits = self.device.limits();
        let plan = Plan::new(
            store,
            jobs,
            &params.sigma,
            self.slab_rows(store.dim().div_ceil(4))?,
            self.variant.rows_per_workgroup() as usize,
            limits.max_compute_workgroups_per_dimension as usize,
        )?;
        let mut cache = self
            .cache
            .lock()
            .map_err(|_| Error::gpu("upload cache poisoned by an earlier panic"))?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let work = self.submit(&mut cache, store, jobs.len(), params, block_of, &plan);
        let caught = pop_scope(validation, "validation").and(pop_scope(oom, "out of memory"));
        drop(cache);
        let readback = match (work, caught) {
            (Err(e), _) | (Ok(_), Err(e)) => return Err(e),
            (Ok(b), Ok(())) => b,
        };
        let raw = readback::read(&self.device, &readback, jobs.len() * store.patches())?;
        Ok(raw.decide(store, jobs, params, block_of))
    }

    /// Uploads what `plan` needs, encodes its dispatches and the counts pass, submits, and
    /// returns the readback buffer the results are copied into.
    fn submit(
        &self,
        cache: &mut Option<StoreCache>,
        store: &PatchStore,
        n_jobs: usize,
        params: &ScoreParams,
        block_of: &[u32],
        plan: &Plan,
    ) -> Result<wgpu::Buffer> {
        let dim4 = store.dim().div_ceil(4);
        let p = store.patches();
        let classes = params.sigma.len();
        let blocks = params.split * params.split;
        let slab_rows = self.slab_rows(dim4)?;
        slabs::ensure_slabs(
            &self.device,
            self.cache_budget,
            cache,
            store,
            slab_rows,
            &plan.needed,
        );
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
        let align = dev.limits().min_uniform_buffer_offset_alignment.max(16) as u64;
        let uniforms = plan.uniforms(dim4, params.epsilon, align as usize);
        let uniform_buf = init("score params", &uniforms, wgpu::BufferUsages::UNIFORM);
        let ex_buf = init("exemplars", bytemuck::cast_slice(&plan.exemplars), storage);
        let task_buf = init("tasks", bytemuck::cast_slice(&plan.tasks), storage);
        let range_buf = init("class ranges", bytemuck::cast_slice(&plan.ranges), storage);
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
        let out_bytes = (n_jobs * p * 4) as u64;
        let count_bytes = (n_jobs * classes * (1 + blocks) * 4) as u64;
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
        let bind_groups: Vec<wgpu::BindGroup> = plan
            .dispatches
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let slab = c.slab(d.slab);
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
            for (bg, d) in bind_groups.iter().zip(&plan.dispatches) {
                pass.set_bind_group(0, bg, &[]);
                pass.dispatch_workgroups(d.groups_x, d.tasks, 1);
            }
            pass.set_pipeline(&self.counts_pipeline);
            pass.set_bind_group(0, &count_bg, &[]);
            pass.dispatch_workgroups(n_jobs as u32, 1, 1);
        }
        enc.copy_buffer_to_buffer(&score_buf, 0, &readback, 0, out_bytes);
        enc.copy_buffer_to_buffer(&code_buf, 0, &readback, out_bytes, out_bytes);
        enc.copy_buffer_to_buffer(&count_buf, 0, &readback, 2 * out_bytes, count_bytes);
        self.queue.submit([enc.finish()]);
        Ok(readback)
    }
}

fn entry(binding: u32, buffer: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buffer.as_entire_binding(),
    }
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

    fn score_checked(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
        block_of: &[u32],
    ) -> Result<Vec<ImageScore>> {
        let dim4 = store.dim().div_ceil(4);
        let classes = params.sigma.len();
        let blocks = params.split * params.split;
        let mut out = Vec::with_capacity(jobs.len());
        let limits = self.device.limits();
        let plan = plan::batches(
            &limits,
            self.chunk_limit,
            jobs,
            dim4,
            store.patches(),
            classes,
            blocks,
        )?;
        for range in plan {
            out.extend(self.score_batch(store, &jobs[range], params, block_of)?);
        }
        Ok(out)
    }
}
