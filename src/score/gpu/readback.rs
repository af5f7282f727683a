//! A submission's results back on the host: map the one readback buffer, split it into
//! scores, codes and counts, and apply the exact fix-up every engine shares
//! ([`crate::score::decide`]) to the patches the kernel flagged as near a threshold or tie.

use crate::score::decide::redecide_patches;
use crate::score::{ImageScore, Job, ScoreParams};
use crate::store::PatchStore;
use crate::{Error, Result};
use std::sync::mpsc;

/// One batch's raw results: per patch a score and a code (class in the low byte, a
/// non-zero high part where the patch needs re-deciding), then per job the counts.
pub(super) struct Raw {
    scores: Vec<f32>,
    codes: Vec<u32>,
    counts: Vec<u32>,
}

/// Waits for the submission and reads `readback`: `values` scores, `values` codes, then
/// the counts.
pub(super) fn read(device: &wgpu::Device, readback: &wgpu::Buffer, values: usize) -> Result<Raw> {
    let (tx, rx) = mpsc::channel();
    readback.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::gpu(format!("wait for the device: {e}")))?;
    rx.recv()
        .map_err(|_| Error::gpu("readback callback never ran"))?
        .map_err(|e| Error::gpu(format!("map the readback buffer: {e}")))?;
    let raw = {
        let view = readback
            .slice(..)
            .get_mapped_range()
            .map_err(|e| Error::gpu(format!("read the readback buffer: {e}")))?;
        let n = values * 4;
        Raw {
            scores: bytemuck::pod_collect_to_vec(&view[..n]),
            codes: bytemuck::pod_collect_to_vec(&view[n..2 * n]),
            counts: bytemuck::pod_collect_to_vec(&view[2 * n..]),
        }
    };
    readback.unmap();
    Ok(raw)
}

impl Raw {
    /// Each job's result: the kernel's classes, scores and counts, with its flagged
    /// patches re-decided in f64.
    pub fn decide(
        &self,
        store: &PatchStore,
        jobs: &[Job<'_>],
        params: &ScoreParams,
        block_of: &[u32],
    ) -> Vec<ImageScore> {
        let p = store.patches();
        let classes = params.sigma.len();
        let per_job = classes * (1 + params.split * params.split);
        jobs.iter()
            .enumerate()
            .map(|(b, job)| {
                let codes = &self.codes[b * p..(b + 1) * p];
                let counts = &self.counts[b * per_job..(b + 1) * per_job];
                let mut out = ImageScore {
                    class: codes.iter().map(|&c| (c & 0xff) as u8).collect(),
                    score: self.scores[b * p..(b + 1) * p].to_vec(),
                    counts: counts[..classes].to_vec(),
                    block_counts: counts[classes..].to_vec(),
                    redecided: 0,
                };
                let near: Vec<usize> = (0..p).filter(|&i| codes[i] >> 8 != 0).collect();
                redecide_patches(store, job, &params.sigma, block_of, &near, &mut out);
                out
            })
            .collect()
    }
}
