//! The store's patch rows on the device. The store is cut into slabs of whole rows that
//! each fit one storage binding and one buffer; a slab is uploaded on first use and kept,
//! keyed by [`PatchStore::id`], until the cache budget needs its room, so the simulator's
//! per-step calls re-upload nothing.

use crate::store::PatchStore;
use crate::util::memory::human_bytes;
use crate::{Error, Result};
use std::collections::HashSet;
use wgpu::util::DeviceExt;

/// Default bytes of patch slabs kept on the device between calls.
pub const DEFAULT_CACHE_BUDGET_BYTES: u64 = 1 << 30;

/// The uploaded slabs of one store.
pub(super) struct StoreCache {
    store_id: u64,
    dim4: usize,
    slab_rows: usize,
    slabs: Vec<Option<Slab>>,
    bytes: u64,
}

pub(super) struct Slab {
    pub patches: wgpu::Buffer,
    pub inv_norms: wgpu::Buffer,
    bytes: u64,
}

impl StoreCache {
    /// Slab `s`, which [`ensure_slabs`] must have uploaded.
    pub fn slab(&self, s: usize) -> &Slab {
        self.slabs[s].as_ref().expect("needed slabs are uploaded")
    }
}

/// Patch rows per slab: as many `dim4`-vec4 rows as fit `chunk_limit` bytes, and few enough
/// that every index the kernels compute stays inside u32.
pub(super) fn slab_rows(chunk_limit: u64, dim4: usize) -> Result<usize> {
    let row_bytes = dim4 as u64 * 16;
    let rows = chunk_limit / row_bytes;
    if rows == 0 {
        return Err(Error::gpu(format!(
            "one patch row of {} exceeds the {} per binding",
            human_bytes(row_bytes as u128),
            human_bytes(chunk_limit as u128)
        )));
    }
    Ok(rows.min(u32::MAX as u64 / dim4 as u64) as usize)
}

/// Makes sure slabs `needed` of `store` are on `device`, evicting unneeded slabs while
/// over `budget` bytes. A cache of another store or slab shape starts afresh.
pub(super) fn ensure_slabs(
    device: &wgpu::Device,
    budget: u64,
    cache: &mut Option<StoreCache>,
    store: &PatchStore,
    slab_rows: usize,
    needed: &HashSet<usize>,
) {
    let dim = store.dim();
    let dim4 = dim.div_ceil(4);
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
        for (i, slot) in c.slabs.iter_mut().enumerate() {
            if c.bytes + bytes <= budget {
                break;
            }
            if !needed.contains(&i) {
                if let Some(old) = slot.take() {
                    c.bytes -= old.bytes;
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
        let init = |label: &str, contents: &[u8]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage: wgpu::BufferUsages::STORAGE,
            })
        };
        let patches = init("patch slab", bytemuck::cast_slice(rows));
        let inv_norms = init(
            "patch inverse norms",
            bytemuck::cast_slice(&store.all_inv_norms()[first..end]),
        );
        c.bytes += bytes;
        c.slabs[s] = Some(Slab {
            patches,
            inv_norms,
            bytes,
        });
    }
}

/// Copies `[n, dim]` rows into `[n, width]` rows padded with zeros (zeros add nothing to a
/// dot product).
pub(super) fn pad_rows(rows: &[f32], dim: usize, width: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows.len() / dim * width);
    for row in rows.chunks_exact(dim) {
        out.extend_from_slice(row);
        out.resize(out.len() + width - dim, 0.0);
    }
    out
}
