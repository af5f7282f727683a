//! What one submission runs, worked out on the host before anything touches the device:
//! how jobs split into batches that fit the bindings, every job's exemplars packed into
//! one buffer with per-class row ranges, each job's patch rows cut into tasks per slab,
//! and the dispatches (one per slab and group of tasks) with their uniforms.

use super::layout::{ClassRange, ScoreUniform, Task};
use super::slabs::pad_rows;
use crate::score::Job;
use crate::store::PatchStore;
use crate::util::memory::human_bytes;
use crate::{Error, Result};
use std::collections::HashSet;
use std::ops::Range;

/// Splits jobs into batches whose exemplars, outputs and counts each fit one binding of
/// `chunk_limit` bytes, and whose results fit one readback buffer.
pub(super) fn batches(
    limits: &wgpu::Limits,
    chunk_limit: u64,
    jobs: &[Job<'_>],
    dim4: usize,
    patches: usize,
    classes: usize,
    blocks: usize,
) -> Result<Vec<Range<usize>>> {
    let lim = chunk_limit;
    let max_jobs = limits.max_compute_workgroups_per_dimension as usize;
    let max_readback = limits.max_buffer_size;
    let out_bytes = (patches * 4) as u64;
    let count_bytes = (classes * (1 + blocks) * 4) as u64;
    if out_bytes > lim || count_bytes > lim || 2 * out_bytes + count_bytes > max_readback {
        return Err(Error::gpu(format!(
            "one image's {patches} results or counts exceed the {} per binding",
            human_bytes(lim as u128)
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
                "job {j}: {rows} exemplars need {}, over the {} per binding",
                human_bytes(bytes as u128),
                human_bytes(lim as u128)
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

/// One dispatch of the score kernel: `tasks` tasks from `task_base`, all on slab `slab`,
/// with `groups_x` workgroups along the rows.
#[derive(Debug, Clone, Copy)]
pub(super) struct Dispatch {
    pub slab: usize,
    pub task_base: u32,
    pub tasks: u32,
    pub groups_x: u32,
}

/// The host-side contents of one submission.
pub(super) struct Plan {
    /// Unit exemplar rows of every job, padded to vec4s; never empty (a binding cannot be).
    pub exemplars: Vec<f32>,
    pub ranges: Vec<ClassRange>,
    pub tasks: Vec<Task>,
    pub dispatches: Vec<Dispatch>,
    /// Slabs some task reads.
    pub needed: HashSet<usize>,
}

impl Plan {
    /// Plans one batch of jobs on slabs of `slab_rows` rows, for a kernel that covers
    /// `rows_per_wg` rows per workgroup, with at most `max_groups` per dimension.
    pub fn new(
        store: &PatchStore,
        jobs: &[Job<'_>],
        sigma: &[f32],
        slab_rows: usize,
        rows_per_wg: usize,
        max_groups: usize,
    ) -> Result<Self> {
        let (exemplars, ranges, class_base) = pack_exemplars(store.dim(), jobs, sigma);
        let p = store.patches();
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
        let needed = (0..n_slabs).filter(|&s| !per_slab[s].is_empty()).collect();
        let mut tasks: Vec<Task> = Vec::new();
        let mut dispatches = Vec::new();
        for (slab, list) in per_slab.iter().enumerate() {
            for group in list.chunks(max_groups) {
                let max_rows = group.iter().map(|t| t.rows as usize).max().unwrap_or(0);
                let x = max_rows.div_ceil(rows_per_wg);
                if x > max_groups {
                    return Err(Error::gpu(format!(
                        "{max_rows} rows need {x} workgroups, over the {max_groups} per dimension"
                    )));
                }
                dispatches.push(Dispatch {
                    slab,
                    task_base: tasks.len() as u32,
                    tasks: group.len() as u32,
                    groups_x: x as u32,
                });
                tasks.extend_from_slice(group);
            }
        }
        Ok(Self {
            exemplars,
            ranges,
            tasks,
            dispatches,
            needed,
        })
    }

    /// Every dispatch's [`ScoreUniform`], each at a multiple of `align` bytes.
    pub fn uniforms(&self, dim4: usize, epsilon: f32, align: usize) -> Vec<u8> {
        let mut bytes = vec![0u8; align * self.dispatches.len()];
        for (i, d) in self.dispatches.iter().enumerate() {
            let u = ScoreUniform {
                task_base: d.task_base,
                dim4: dim4 as u32,
                epsilon,
                _pad: 0,
            };
            bytes[i * align..i * align + 16].copy_from_slice(bytemuck::bytes_of(&u));
        }
        bytes
    }
}

/// Every job's unit exemplar rows in one buffer, with absolute class row ranges and each
/// job's first range.
fn pack_exemplars(
    dim: usize,
    jobs: &[Job<'_>],
    sigma: &[f32],
) -> (Vec<f32>, Vec<ClassRange>, Vec<u32>) {
    let dim4 = dim.div_ceil(4);
    let mut exemplars: Vec<f32> = Vec::new();
    let mut ranges: Vec<ClassRange> = Vec::new();
    let mut class_base = Vec::with_capacity(jobs.len());
    for job in jobs {
        class_base.push(ranges.len() as u32);
        for (set, &sigma) in job.classes.iter().zip(sigma) {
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
        exemplars.resize(4, 0.0);
    }
    (exemplars, ranges, class_base)
}
