//! Patch embeddings of a set of images, held as one dense `[images, patches, dim]` f32 array.
//!
//! Every engine scores against a `PatchStore`, so the checks that make scoring well defined
//! (finite values, a square patch grid) happen once, here, and each patch's inverse norm is
//! computed once instead of per exemplar pair. [`file`](mod@file) is the on-disk store that `embed`
//! writes and that hands its embeddings over as a `PatchStore`.

pub mod file;
pub mod provenance;

use crate::{Error, Result};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

static NEXT_STORE_ID: AtomicU64 = AtomicU64::new(1);

/// Validated patch embeddings, row-major `[images, patches, dim]`.
#[derive(Debug)]
pub struct PatchStore {
    id: u64,
    images: usize,
    patches: usize,
    dim: usize,
    data: Backing,
    inv_norms: Vec<f32>,
}

/// Where the f32 values live: owned, or borrowed from a memory-mapped f32 store file.
#[derive(Debug)]
enum Backing {
    Owned(Vec<f32>),
    Mapped {
        map: Arc<memmap2::Mmap>,
        offset: usize,
        len: usize,
    },
}

impl Backing {
    fn as_slice(&self) -> &[f32] {
        match self {
            Backing::Owned(v) => v,
            // Alignment and bounds were checked in `PatchStore::mapped`.
            Backing::Mapped { map, offset, len } => {
                bytemuck::cast_slice(&map[*offset..*offset + *len * 4])
            }
        }
    }
}

impl PatchStore {
    /// Takes ownership of `data`, refusing NaN or Inf and a length that does not match the
    /// shape. `what` names the source (a file and tensor) in any error.
    pub fn new(
        what: &str,
        data: Vec<f32>,
        images: usize,
        patches: usize,
        dim: usize,
    ) -> Result<Self> {
        Self::validated(what, Backing::Owned(data), images, patches, dim)
    }

    /// Borrows `[images, patches, dim]` little-endian f32 values at byte `offset` of a
    /// memory-mapped file, without copying them. Falls back to a copy where the offset is not
    /// 4-byte aligned.
    pub fn mapped(
        what: &str,
        map: Arc<memmap2::Mmap>,
        offset: usize,
        images: usize,
        patches: usize,
        dim: usize,
    ) -> Result<Self> {
        let len = images * patches * dim;
        let end = offset.checked_add(len * 4).filter(|&e| e <= map.len());
        if end.is_none() {
            return Err(Error::input(
                what,
                format!(
                    "shape [{images}, {patches}, {dim}] needs {} bytes at offset {offset}; the file has {}",
                    len * 4,
                    map.len()
                ),
            ));
        }
        let backing = if cfg!(target_endian = "little")
            && (map.as_ptr() as usize + offset).is_multiple_of(4)
        {
            Backing::Mapped { map, offset, len }
        } else {
            Backing::Owned(
                map[offset..offset + len * 4]
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect(),
            )
        };
        Self::validated(what, backing, images, patches, dim)
    }

    fn validated(
        what: &str,
        data: Backing,
        images: usize,
        patches: usize,
        dim: usize,
    ) -> Result<Self> {
        if images == 0 || patches == 0 || dim == 0 {
            return Err(Error::input(
                what,
                format!("shape [{images}, {patches}, {dim}] has an empty axis"),
            ));
        }
        let values = data.as_slice();
        if values.len() != images * patches * dim {
            return Err(Error::input(
                what,
                format!(
                    "holds {} values, shape [{images}, {patches}, {dim}] needs {}",
                    values.len(),
                    images * patches * dim
                ),
            ));
        }
        check_finite(what, values, patches * dim, "image", Some(dim))?;
        let inv_norms = values.chunks_exact(dim).map(inverse_norm).collect();
        Ok(Self {
            id: NEXT_STORE_ID.fetch_add(1, Ordering::Relaxed),
            images,
            patches,
            dim,
            data,
            inv_norms,
        })
    }

    /// A process-unique id, so a backend can keep an uploaded copy keyed by store.
    pub fn id(&self) -> u64 {
        self.id
    }
    pub fn images(&self) -> usize {
        self.images
    }
    pub fn patches(&self) -> usize {
        self.patches
    }
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// All embeddings, row-major `[images, patches, dim]`.
    pub fn data(&self) -> &[f32] {
        self.data.as_slice()
    }
    /// Whether the values are borrowed from a memory-mapped file rather than owned.
    pub fn is_mapped(&self) -> bool {
        matches!(self.data, Backing::Mapped { .. })
    }
    /// The `[patches, dim]` block of one image.
    pub fn image(&self, image: usize) -> &[f32] {
        let n = self.patches * self.dim;
        &self.data()[image * n..(image + 1) * n]
    }
    /// One patch's embedding.
    pub fn patch(&self, image: usize, patch: usize) -> &[f32] {
        let start = (image * self.patches + patch) * self.dim;
        &self.data()[start..start + self.dim]
    }
    /// `1/‖x‖` per patch of one image, 0 for a zero vector.
    pub fn inv_norms(&self, image: usize) -> &[f32] {
        &self.inv_norms[image * self.patches..(image + 1) * self.patches]
    }
    /// `1/‖x‖` for every patch, `[images, patches]`.
    pub fn all_inv_norms(&self) -> &[f32] {
        &self.inv_norms
    }
    /// Patches whose vector is all zero (the values are finite, so exactly those with
    /// `1/‖x‖ = 0`): how many, and the first as (image, patch).
    pub fn zero_vectors(&self) -> (usize, Option<(usize, usize)>) {
        let (count, first) = zero_rows(&self.inv_norms, 1);
        (count, first.map(|i| (i / self.patches, i % self.patches)))
    }
}

/// Rows of `dim` values that are all zero: how many, and the first one's index.
pub fn zero_rows(data: &[f32], dim: usize) -> (usize, Option<usize>) {
    let mut found = (0, None);
    for (i, row) in data.chunks_exact(dim.max(1)).enumerate() {
        if row.iter().all(|&v| v == 0.0) {
            found.0 += 1;
            found.1 = found.1.or(Some(i));
        }
    }
    found
}

/// The one-line warning for `count` zero vectors in `what`, the first at `first`: a zero
/// vector has cosine 0 with everything, so it matches nothing. `None` for none.
pub fn zero_vectors_warning(what: &str, count: usize, first: &str) -> Option<String> {
    (count > 0).then(|| {
        let s = if count == 1 { " is" } else { "s are" };
        format!("warning: {what}: {count} vector{s} all zero (first: {first}); they match nothing")
    })
}

/// `1/‖x‖` computed in f64, or 0 where the norm is 0 (a zero vector has cosine 0).
pub fn inverse_norm(x: &[f32]) -> f32 {
    let n2: f64 = x.iter().map(|&v| (v as f64) * (v as f64)).sum();
    if n2 > 0.0 {
        (1.0 / n2.sqrt()) as f32
    } else {
        0.0
    }
}

/// Refuses NaN and Inf, naming the first offending row. `row_len` values form one row named
/// `row_name`; where `dim` is given the position inside the row is split into (patch, dim).
pub fn check_finite(
    what: &str,
    data: &[f32],
    row_len: usize,
    row_name: &str,
    dim: Option<usize>,
) -> Result<()> {
    if let Some(pos) = data.iter().position(|v| !v.is_finite()) {
        let row = pos / row_len.max(1);
        let inner = pos % row_len.max(1);
        let at = match dim {
            Some(d) => format!("{row_name} {row}, patch {}, dim {}", inner / d, inner % d),
            None => format!("{row_name} {row}, index {inner}"),
        };
        return Err(Error::input(
            what,
            format!("holds {} at {at}; NaN and Inf are refused", data[pos]),
        ));
    }
    Ok(())
}

/// The side of a square patch grid, or an error naming `what` when `patches` is not a square.
pub fn grid_side(what: &str, patches: usize) -> Result<usize> {
    let side = (patches as f64).sqrt().round() as usize;
    if side * side != patches {
        return Err(Error::input(
            what,
            format!("has {patches} patches per image, which is not a square grid side²"),
        ));
    }
    Ok(side)
}
