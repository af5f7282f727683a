//! The environment-context buffer (Eq. 9–11): a bounded FIFO of *samples*, each the K
//! non-target patches of one image: the initial sample from the target image and, when
//! running, one from every observation that scores strongly for the target. Beside the
//! paper's rule, two variants its text allows ("alternative buffer update strategies"),
//! as options for the studies: push only from an image not sampled before, and never
//! evict the initial sample.

use crate::score::ExemplarSet;
use crate::util::seeds::Key;
use crate::{Error, Result};
use rand::Rng;
use std::collections::{HashMap, VecDeque};

/// The class id of the target (class 1; 0 is none, 2 is context).
pub const TARGET_CLASS: u8 = 1;
/// The class id of environment context.
pub const CONTEXT_CLASS: u8 = 2;

/// How the buffer evolves during a survey.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ContextMode {
    /// Initialised from the target image and never updated.
    Fixed,
    /// Initialised the same way, then K patches pushed after each observation with
    /// Φ_target ≥ τ, FIFO to M (the paper's rule).
    Running,
    /// As Running, but an image already sampled in this survey is not sampled again
    /// (a revisit, or the clicked image, is not a new sighting of the target).
    RunningNovel,
    /// As Running, but the FIFO never evicts the initial sample: pushes cycle through the
    /// other M/K − 1 slots.
    RunningKeep,
}

impl ContextMode {
    /// Every mode, in `--policies` order.
    pub const ALL: [ContextMode; 4] = [
        ContextMode::Fixed,
        ContextMode::Running,
        ContextMode::RunningNovel,
        ContextMode::RunningKeep,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ContextMode::Fixed => "fixed",
            ContextMode::Running => "running",
            ContextMode::RunningNovel => "running-novel",
            ContextMode::RunningKeep => "running-keep",
        }
    }

    /// The mode named `name` in `--policies` and `curves.csv`.
    pub fn from_name(name: &str) -> Option<ContextMode> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Whether the buffer is updated during the survey.
    pub fn updates(self) -> bool {
        self != ContextMode::Fixed
    }
}

/// Buffer sizes and the update rule's threshold: built only through a checking constructor
/// (K ≥ 1, M a multiple of K), so a value that exists is valid.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ContextParams {
    k: usize,
    capacity: usize,
    tau: u32,
}

impl Default for ContextParams {
    /// The paper's K, M and τ.
    fn default() -> Self {
        Self {
            k: Self::DEFAULT_K,
            capacity: Self::DEFAULT_CAPACITY,
            tau: Self::DEFAULT_TAU,
        }
    }
}

impl ContextParams {
    /// The paper's K: the default of every command's `--k` and of an experiment's sweep.
    pub const DEFAULT_K: usize = 25;
    /// The paper's M (`--capacity`).
    pub const DEFAULT_CAPACITY: usize = 200;
    /// The paper's τ (`--tau`).
    pub const DEFAULT_TAU: u32 = 5;

    /// K, M and τ, refused unless K ≥ 1 and M is a multiple of K.
    pub fn new(k: usize, capacity: usize, tau: u32) -> Result<Self> {
        Self::new_named(k, capacity, tau, "context k", "context capacity")
    }

    /// [`Self::new`], naming K and M in errors as the user wrote them (`--k`, `--capacity`).
    pub fn new_named(
        k: usize,
        capacity: usize,
        tau: u32,
        k_name: &str,
        capacity_name: &str,
    ) -> Result<Self> {
        let params = Self { k, capacity, tau };
        params.check(k_name, capacity_name)?;
        Ok(params)
    }

    /// Patches sampled per initialisation or update, K.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Capacity, M.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Target patches an observation needs before it updates a running buffer, τ.
    pub fn tau(&self) -> u32 {
        self.tau
    }

    fn check(&self, k_name: &str, capacity_name: &str) -> Result<()> {
        if self.k == 0 {
            return Err(Error::config(k_name, self.k, "must be ≥ 1"));
        }
        if self.capacity < self.k {
            return Err(Error::config(
                capacity_name,
                self.capacity,
                format!("must be ≥ {k_name} ({})", self.k),
            ));
        }
        if !self.capacity.is_multiple_of(self.k) {
            return Err(Error::config(
                capacity_name,
                self.capacity,
                format!(
                    "must be a multiple of {k_name} ({}): the buffer holds whole samples",
                    self.k
                ),
            ));
        }
        Ok(())
    }
}

/// The warning for a K (`flag`) above the patches per image: every context sample then
/// holds fewer than K patches.
pub fn k_above_patches_notice(flag: &str, k: usize, patches: usize) -> Option<String> {
    (k > patches).then(|| {
        format!(
            "warning: {flag} {k} is above the {patches} patches per image, so every context \
             sample is short"
        )
    })
}

/// Names one sample: K non-target patches of one image, held by a [`SampleBank`].
pub type SampleId = u32;

/// The buffer: a FIFO of at most `M/K` samples. A sample enters and leaves whole.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ContextBuffer {
    capacity: usize,
    samples: VecDeque<SampleId>,
    /// The initial sample (the front) is never evicted.
    keep_initial: bool,
}

impl ContextBuffer {
    /// A buffer of `params.capacity / params.k` samples, holding the initial sample.
    pub fn new(params: &ContextParams, initial: SampleId) -> Self {
        Self {
            capacity: (params.capacity / params.k).max(1),
            samples: VecDeque::from([initial]),
            keep_initial: false,
        }
    }

    /// The same buffer, whose FIFO never evicts the initial sample.
    pub fn keeping_initial(mut self) -> Self {
        self.keep_initial = true;
        self
    }

    /// Pushes a sample, dropping the oldest beyond capacity (the oldest after the initial
    /// one where it is kept); returns the one dropped.
    pub fn push(&mut self, sample: SampleId) -> Option<SampleId> {
        self.samples.push_back(sample);
        if self.samples.len() <= self.capacity {
            return None;
        }
        match (self.keep_initial, self.capacity) {
            (false, _) => self.samples.pop_front(),
            // M = K with the initial sample kept: nothing else fits.
            (true, 1) => self.samples.pop_back(),
            (true, _) => self.samples.remove(1),
        }
    }

    /// The live samples, oldest first.
    pub fn live(&self) -> Vec<SampleId> {
        self.samples.iter().copied().collect()
    }
    pub fn len(&self) -> usize {
        self.samples.len()
    }
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
    /// The most samples it holds, M/K.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

/// Every sample drawn in one survey (or one simulated site and species), by the one rule
/// the vehicle and the simulator share: the sample of image I is the first K patches with
/// ĉ ≠ target in a seeded order fixed for I, so every trial that pushes from I under the
/// same decisions pushes the same sample, and its scores can be shared.
#[derive(Debug)]
pub struct SampleBank {
    key: Key,
    k: usize,
    dim: usize,
    orders: HashMap<usize, Vec<u32>>,
    ids: HashMap<(usize, Vec<u32>), SampleId>,
    sets: Vec<ExemplarSet>,
    patches: Vec<(usize, Vec<u32>)>,
}

impl SampleBank {
    /// `key` seeds the per-image orders; `k` patches per sample of dimension `dim`.
    pub fn new(key: Key, k: usize, dim: usize) -> Self {
        Self {
            key,
            k,
            dim,
            orders: HashMap::new(),
            ids: HashMap::new(),
            sets: Vec::new(),
            patches: Vec::new(),
        }
    }

    /// The sample of `image` given the classes of its patches; `row(q)` is patch q's
    /// embedding. Returns its id, creating it on first use.
    pub fn draw<'a>(
        &mut self,
        image: usize,
        class: &[u8],
        row: impl Fn(usize) -> &'a [f32],
    ) -> Result<SampleId> {
        let key = self.key;
        let order = self
            .orders
            .entry(image)
            .or_insert_with(|| sample_order(&key, image, class.len()));
        let picks = first_non_target(class, TARGET_CLASS, order, self.k);
        if let Some(&id) = self.ids.get(&(image, picks.clone())) {
            return Ok(id);
        }
        let set = ExemplarSet::from_rows(
            "context sample",
            picks.iter().map(|&q| row(q as usize)),
            self.dim,
        )?;
        let id = self.sets.len() as SampleId;
        self.sets.push(set);
        self.ids.insert((image, picks.clone()), id);
        self.patches.push((image, picks));
        Ok(id)
    }

    /// The exemplars of a sample.
    pub fn set(&self, id: SampleId) -> &ExemplarSet {
        &self.sets[id as usize]
    }
    /// The image a sample came from and its patches there.
    pub fn patches(&self, id: SampleId) -> (usize, &[u32]) {
        let (image, picks) = &self.patches[id as usize];
        (*image, picks)
    }
    /// Samples drawn so far.
    pub fn len(&self) -> usize {
        self.sets.len()
    }
    pub fn is_empty(&self) -> bool {
        self.sets.is_empty()
    }
}

/// The seeded order in which image `image`'s patches are considered for its sample.
pub fn sample_order(key: &Key, image: usize, patches: usize) -> Vec<u32> {
    random_order(patches, &mut key.rng("sample-order", image as u64))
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
