//! The flags several commands share, as clap groups flattened into each command, with their
//! defaults taken from the library, so that a flag is spelled, documented and defaulted once.

use crate::score::backend::BackendChoice;
use crate::sim::budget::{cache_bytes, default_cache_mib};
use crate::sim::SimConfig;
use crate::survey::context::ContextParams;
use crate::survey::policy::StuckRule;
use crate::survey::scorer::Thresholds;
use crate::util::choice::Choice;
use clap::builder::{PossibleValue, PossibleValuesParser};
use std::sync::OnceLock;

/// `list` joined with commas, as a list flag is typed: the text of a list default.
pub fn list_text<T: std::fmt::Display>(list: impl IntoIterator<Item = T>) -> String {
    list.into_iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",")
}

/// `--sigma`'s default as typed, `0.3,0.1`: [`Thresholds::default`].
pub fn sigma_default() -> &'static str {
    static TEXT: OnceLock<String> = OnceLock::new();
    TEXT.get_or_init(|| Thresholds::default().flag_text())
}

/// The survey settings `demo`, `simulate` and `online` share: the context buffer and the
/// stuck rule.
#[derive(Debug, Clone, clap::Args)]
pub struct SurveyArgs {
    /// What a greedy trial boxed in by visited cells does.
    #[arg(long, value_parser = choice::<StuckRule>(), default_value_t = StuckRule::default())]
    pub stuck: StuckRule,
    /// Context patches sampled per buffer update, K.
    #[arg(long, default_value_t = ContextParams::DEFAULT_K)]
    pub k: usize,
    /// Context buffer capacity, M (a multiple of K).
    #[arg(long, default_value_t = ContextParams::DEFAULT_CAPACITY)]
    pub capacity: usize,
    /// Target patches an observation needs to update a running buffer, τ.
    #[arg(long, default_value_t = ContextParams::DEFAULT_TAU)]
    pub tau: u32,
}

impl SurveyArgs {
    /// Checks the flags, naming them as typed, and copies the settings into `cfg`.
    pub fn apply(&self, cfg: &mut SimConfig) -> crate::Result<()> {
        cfg.survey.context =
            ContextParams::new_named(self.k, self.capacity, self.tau, "--k", "--capacity")?;
        cfg.survey.stuck = self.stuck;
        Ok(())
    }
}

/// The survey's two thresholds, `--sigma target,context`.
#[derive(Debug, Clone, clap::Args)]
pub struct SigmaArgs {
    /// Thresholds σ_target,σ_context (the paper's, for DINOv2: 0.3,0.1). Other models need
    /// their own: the descriptor model's unrelated patches reach cosine 0.1 easily.
    #[arg(long, value_delimiter = ',', default_value = sigma_default())]
    pub sigma: Vec<f32>,
}

impl SigmaArgs {
    /// The checked thresholds, named `--sigma` in errors.
    pub fn thresholds(&self) -> crate::Result<Thresholds> {
        Thresholds::from_slice("--sigma", &self.sigma)
    }
}

/// The scoring backend, `--backend`.
#[derive(Debug, Clone, clap::Args)]
pub struct BackendArgs {
    /// Scoring backend: wgpu on a hardware GPU, the CPU engine otherwise (auto).
    #[arg(long, value_parser = choice::<BackendChoice>(), default_value_t = BackendChoice::default())]
    pub backend: BackendChoice,
}

/// The master seed of a run, `--seed`.
#[derive(Debug, Clone, clap::Args)]
pub struct SeedArgs {
    /// Master seed.
    #[arg(long, default_value_t = SimConfig::DEFAULT_SEED)]
    pub seed: u64,
}

/// The simulator's cache cap, `--cache-mib`.
#[derive(Debug, Clone, clap::Args)]
pub struct CacheArgs {
    /// Memory cap of the simulator's pair-score cache, in MiB (default 4096, or half this
    /// machine's memory if less); past it, scores are evicted and computed again when
    /// needed (same results, more scoring).
    #[arg(long, value_name = "N")]
    pub cache_mib: Option<usize>,
}

impl CacheArgs {
    /// The cap in bytes, checked and named `--cache-mib`.
    pub fn bytes(&self) -> crate::Result<usize> {
        cache_bytes(
            "--cache-mib",
            self.cache_mib.unwrap_or_else(default_cache_mib),
        )
    }
}

/// Checks `--trials` before the simulator's own check, which names its field `trials`.
pub fn check_trials(trials: usize) -> crate::Result<()> {
    if trials == 0 {
        return Err(crate::Error::config("--trials", 0, "must be ≥ 1"));
    }
    Ok(())
}

/// A flag's values from a library [`Choice`]: its names, each with its help line, parsed
/// as clap parses any list of possible values (the same messages for a wrong one).
#[derive(Clone)]
pub struct ChoiceParser<T>(std::marker::PhantomData<T>);

/// The value parser of a flag that takes one of `T`'s names.
pub fn choice<T: Choice>() -> ChoiceParser<T> {
    ChoiceParser(std::marker::PhantomData)
}

impl<T: Choice> ChoiceParser<T> {
    fn possible(&self) -> Vec<PossibleValue> {
        T::every()
            .iter()
            .map(|v| match v.choice_help() {
                "" => PossibleValue::new(v.choice_name()),
                help => PossibleValue::new(v.choice_name()).help(help),
            })
            .collect()
    }
}

impl<T: Choice> clap::builder::TypedValueParser for ChoiceParser<T> {
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<T, clap::Error> {
        let name = PossibleValuesParser::new(self.possible()).parse_ref(cmd, arg, value)?;
        Ok(T::from_choice_name(&name).expect("a possible value names a choice"))
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(self.possible().into_iter()))
    }
}
