//! The environment-context buffer (Eq. 9–11): a bounded FIFO of non-target patch
//! embeddings, sampled from the target image and, when running, from every observation
//! that scores strongly for the target.

use crate::score::ExemplarSet;
use crate::{Error, Result};
use rand::Rng;
use std::collections::VecDeque;

/// How the buffer evolves during a survey.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContextMode {
    /// Initialised from the target image and never updated.
    Fixed,
    /// Initialised the same way, then K patches pushed after each observation with
    /// Φ_target ≥ τ, FIFO to M.
    Running,
}

impl ContextMode {
    pub fn name(self) -> &'static str {
        match self {
            ContextMode::Fixed => "fixed",
            ContextMode::Running => "running",
        }
    }
}

/// Buffer sizes and the update rule's threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContextParams {
    /// Patches sampled per initialisation or update, K (default 25).
    pub k: usize,
    /// Capacity, M (default 200).
    pub capacity: usize,
    /// Target patches an observation needs before it updates a running buffer, τ (default 5).
    pub tau: u32,
}

impl Default for ContextParams {
    fn default() -> Self {
        Self {
            k: 25,
            capacity: 200,
            tau: 5,
        }
    }
}

impl ContextParams {
    pub fn validate(&self) -> Result<()> {
        if self.k == 0 {
            return Err(Error::config("context k", self.k, "must be ≥ 1"));
        }
        if self.capacity < self.k {
            return Err(Error::config(
                "context capacity",
                self.capacity,
                format!("must be ≥ k ({})", self.k),
            ));
        }
        Ok(())
    }
}

/// A FIFO of at most `capacity` embeddings, with its exemplar set kept current.
#[derive(Debug, Clone)]
pub struct ContextBuffer {
    capacity: usize,
    dim: usize,
    rows: VecDeque<Vec<f32>>,
    set: ExemplarSet,
    version: u64,
}

impl ContextBuffer {
    pub fn new(capacity: usize, dim: usize) -> Self {
        Self {
            capacity,
            dim,
            rows: VecDeque::with_capacity(capacity),
            set: ExemplarSet::new("context buffer", Vec::new(), dim.max(1))
                .expect("an empty set is valid"),
            version: 0,
        }
    }

    /// Appends rows in order, dropping the oldest beyond capacity (a capacity-0 buffer stays
    /// empty). A row of the wrong dim
    /// refuses the whole push and leaves the buffer unchanged.
    pub fn push<'a>(&mut self, rows: impl IntoIterator<Item = &'a [f32]>) -> Result<()> {
        let rows: Vec<&[f32]> = rows.into_iter().collect();
        if let Some(bad) = rows.iter().find(|r| r.len() != self.dim) {
            return Err(Error::input(
                "context buffer",
                format!(
                    "row of dim {} pushed into a buffer of dim {}",
                    bad.len(),
                    self.dim
                ),
            ));
        }
        if rows.is_empty() || self.capacity == 0 {
            return Ok(());
        }
        let set = ExemplarSet::from_rows(
            "context buffer",
            self.rows
                .iter()
                .map(|r| r.as_slice())
                .chain(rows.iter().copied())
                .skip((self.rows.len() + rows.len()).saturating_sub(self.capacity)),
            self.dim,
        )?;
        for row in rows {
            if self.rows.len() == self.capacity {
                self.rows.pop_front();
            }
            self.rows.push_back(row.to_vec());
        }
        self.set = set;
        self.version += 1;
        Ok(())
    }

    /// The buffer as an exemplar class, oldest row first.
    pub fn exemplars(&self) -> &ExemplarSet {
        &self.set
    }
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
    /// Increases on every change, so a cached score can tell it is stale.
    pub fn version(&self) -> u64 {
        self.version
    }
    /// The rows, oldest first.
    pub fn rows(&self) -> impl Iterator<Item = &[f32]> {
        self.rows.iter().map(|r| r.as_slice())
    }
}

/// A uniformly random order of the indices `0..n` (Fisher–Yates).
pub fn random_order<R: Rng>(n: usize, rng: &mut R) -> Vec<u32> {
    let mut order: Vec<u32> = (0..n as u32).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    order
}

/// The first `k` patches in `order` whose class is not `target_class` (all of them when
/// fewer exist). With a uniformly random order this is a uniform sample without
/// replacement of the non-target patches (Eq. 10–11's Sample_K).
pub fn first_non_target(class: &[u8], target_class: u8, order: &[u32], k: usize) -> Vec<u32> {
    order
        .iter()
        .copied()
        .filter(|&p| class[p as usize] != target_class)
        .take(k)
        .collect()
}

/// Samples up to `k` distinct patch indices whose class is not `target_class`, uniformly
/// without replacement (all of them when fewer than `k` exist).
pub fn sample_non_target<R: Rng>(
    class: &[u8],
    target_class: u8,
    k: usize,
    rng: &mut R,
) -> Vec<usize> {
    let order = random_order(class.len(), rng);
    first_non_target(class, target_class, &order, k)
        .into_iter()
        .map(|p| p as usize)
        .collect()
}
