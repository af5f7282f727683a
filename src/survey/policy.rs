//! Policies: a planner kind, the signal it follows and the context buffer behind the
//! signal. [`PolicyId`] is the typed name that travels into curves, plots and tests; it
//! reads and writes the `--policies` syntax and `curves.csv`'s `policy` and `context`
//! columns.

use crate::survey::context::ContextMode;
use crate::survey::planner::{planner_kind, PlannerKind, PLANNER_NAMES};
use crate::{Error, Result};
use std::sync::Arc;

/// What the greedy policy follows in each neighbour's sub-block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Signal {
    /// Φ_target.
    Target,
    /// Φ_context.
    Ec,
    /// w_t·Φ_target + w_c·Φ_context.
    TargetEc,
    /// Patches the substrate head calls hard substrate.
    Segmentation,
    /// Hard-substrate patches plus Φ_target.
    SegmentationTarget,
}

impl Signal {
    pub const ALL: [Signal; 5] = [
        Signal::Target,
        Signal::Ec,
        Signal::TargetEc,
        Signal::Segmentation,
        Signal::SegmentationTarget,
    ];

    /// The name used in `curves.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Signal::Target => "target",
            Signal::Ec => "ec",
            Signal::TargetEc => "target+ec",
            Signal::Segmentation => "segmentation",
            Signal::SegmentationTarget => "segmentation+target",
        }
    }

    /// Whether the signal depends on the class decisions, and so on the context buffer
    /// (Φ_target does too: a patch that matches the context better is not target).
    pub fn uses_context(self) -> bool {
        self != Signal::Segmentation
    }

    /// Whether the signal counts hard-substrate patches (needs a substrate head).
    pub fn counts_hard_patches(self) -> bool {
        matches!(self, Signal::Segmentation | Signal::SegmentationTarget)
    }

    /// The signal of one sub-block from its counts.
    pub fn value(self, target: u32, context: u32, hard: u32, w: SignalWeights) -> f64 {
        let (t, c, h) = (target as f64, context as f64, hard as f64);
        match self {
            Signal::Target => t,
            Signal::Ec => c,
            Signal::TargetEc => w.target * t + w.context * c,
            Signal::Segmentation => h,
            Signal::SegmentationTarget => h + w.target * t,
        }
    }
}

/// Weights of the combined signals (both 1 by default).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SignalWeights {
    pub target: f64,
    pub context: f64,
}

impl Default for SignalWeights {
    fn default() -> Self {
        Self {
            target: 1.0,
            context: 1.0,
        }
    }
}

/// What the greedy policy does when it is boxed in by visited cells.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub enum StuckRule {
    /// A seeded random step to any in-grid neighbour (default).
    #[default]
    RandomStep,
    /// One step toward the nearest unvisited cell (Chebyshev distance, lowest index on ties).
    NearestUnvisited,
}

impl StuckRule {
    pub const ALL: [StuckRule; 2] = [StuckRule::RandomStep, StuckRule::NearestUnvisited];

    /// The name `--stuck` and the experiment file's `stuck` take.
    pub fn name(self) -> &'static str {
        match self {
            StuckRule::RandomStep => "random-step",
            StuckRule::NearestUnvisited => "nearest-unvisited",
        }
    }

    /// The rule named `name` (as [`Self::name`] spells it).
    pub fn from_name(name: &str) -> Option<StuckRule> {
        <Self as crate::util::choice::Choice>::from_choice_name(name)
    }
}

crate::util::choice::named_choice!(StuckRule, {
    StuckRule::RandomStep => "A seeded random step to any in-grid neighbour (default)",
    StuckRule::NearestUnvisited => "One step toward the nearest unvisited cell (Chebyshev distance, lowest index on ties)",
});

/// The typed name of a policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PolicyId {
    /// The planner kind's name (`greedy`, `lawnmower`, …).
    pub planner: &'static str,
    /// The signal it follows; `None` for planners that follow none (the lawnmower).
    pub signal: Option<Signal>,
    /// The context buffer; `None` where the signal uses none.
    pub context: Option<ContextMode>,
}

impl PolicyId {
    /// The lawnmower baseline.
    pub const LAWNMOWER: PolicyId = PolicyId {
        planner: "lawnmower",
        signal: None,
        context: None,
    };

    /// A greedy policy.
    pub fn greedy(signal: Signal, context: Option<ContextMode>) -> Self {
        PolicyId {
            planner: "greedy",
            signal: Some(signal),
            context,
        }
    }

    /// `curves.csv`'s `policy` column: the bare signal for greedy, `planner:signal` for
    /// other planners, the planner alone where it follows no signal.
    pub fn policy_name(&self) -> String {
        match (self.planner, self.signal) {
            (_, None) => self.planner.to_string(),
            ("greedy", Some(s)) => s.name().to_string(),
            (p, Some(s)) => format!("{p}:{}", s.name()),
        }
    }

    /// `curves.csv`'s `context` column: `fixed`, `running` (`running-novel` and
    /// `running-keep` for the study variants) or `none`.
    pub fn context_name(&self) -> &'static str {
        self.context.map_or("none", |c| c.name())
    }

    /// The name of this policy's trial RNG streams.
    pub fn stream_name(&self) -> String {
        format!("{}/{}", self.policy_name(), self.context_name())
    }

    /// Reads back `curves.csv`'s two columns.
    pub fn from_columns(policy: &str, context: &str) -> Result<Self> {
        let item = if context == "none" {
            policy.to_string()
        } else {
            format!("{policy}:{context}")
        };
        let parsed = parse_item(&item)?;
        match parsed.as_slice() {
            [one] => Ok(one.id),
            _ => Err(Error::config("policy", item, "names more than one policy")),
        }
    }
}

impl std::fmt::Display for PolicyId {
    /// The `--policies` syntax, which [`parse_policies`] reads back.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.context {
            Some(c) => write!(f, "{}:{}", self.policy_name(), c.name()),
            None => write!(f, "{}", self.policy_name()),
        }
    }
}

/// A runnable policy: its id and the planner kind that makes its planners.
#[derive(Debug, Clone)]
pub struct Policy {
    pub id: PolicyId,
    pub planner: Arc<dyn PlannerKind>,
}

impl Policy {
    /// A policy of `planner` following `signal` with a `context` buffer.
    pub fn new(
        planner: Arc<dyn PlannerKind>,
        signal: Option<Signal>,
        context: Option<ContextMode>,
    ) -> Self {
        Policy {
            id: PolicyId {
                planner: planner.name(),
                signal,
                context,
            },
            planner,
        }
    }

    /// The lawnmower baseline.
    pub fn lawnmower() -> Self {
        Self::new(
            planner_kind("lawnmower").expect("the lawnmower is registered"),
            None,
            None,
        )
    }

    /// Every policy of the paper: the lawnmower, then each greedy signal with Fixed and
    /// Running buffers where the signal uses one.
    pub fn paper() -> Vec<Policy> {
        let greedy = planner_kind("greedy").expect("greedy is registered");
        let mut out = vec![Self::lawnmower()];
        for signal in Signal::ALL {
            for context in modes_of(signal, None).expect("no mode given") {
                out.push(Self::new(greedy.clone(), Some(signal), context));
            }
        }
        out
    }

    /// Whether a trial of this policy needs class decisions.
    pub fn uses_classes(&self) -> bool {
        self.id.context.is_some()
    }
}

/// The buffer modes a signal runs with: both where it uses a buffer and none is named.
fn modes_of(
    signal: Signal,
    mode: Option<&str>,
) -> std::result::Result<Vec<Option<ContextMode>>, String> {
    match (signal.uses_context(), mode) {
        (false, None) => Ok(vec![None]),
        (false, Some(_)) => Err(format!("{} does not use a context buffer", signal.name())),
        (true, None) => Ok(vec![Some(ContextMode::Fixed), Some(ContextMode::Running)]),
        (true, Some(m)) => match ContextMode::from_name(m) {
            Some(mode) => Ok(vec![Some(mode)]),
            None => {
                Err("the buffer mode must be `fixed` or `running` (or a study variant: `running-novel`, `running-keep`)".into())
            }
        },
    }
}

/// One `--policies` item: `lawnmower`, `SIGNAL[:MODE]` (greedy), or
/// `PLANNER:SIGNAL[:MODE]`.
fn parse_item(item: &str) -> Result<Vec<Policy>> {
    let bad = |why: String| Error::config("--policies", item, why);
    let parts: Vec<&str> = item.split(':').collect();
    let (planner, rest) = match planner_kind(parts[0]) {
        Some(kind) => (kind, &parts[1..]),
        None => (
            planner_kind("greedy").expect("greedy is registered"),
            &parts[..],
        ),
    };
    if !planner.uses_signal() {
        return match rest {
            [] => Ok(vec![Policy::new(planner, None, None)]),
            _ => Err(bad(format!("{} follows no signal", planner.name()))),
        };
    }
    let (name, mode) = match rest {
        [name] => (*name, None),
        [name, mode] => (*name, Some(*mode)),
        _ => {
            return Err(bad(
                "write PLANNER:SIGNAL:MODE, SIGNAL:MODE or SIGNAL".into()
            ))
        }
    };
    let signal = Signal::ALL
        .into_iter()
        .find(|s| s.name() == name)
        .ok_or_else(|| {
            let known: Vec<&str> = Signal::ALL.iter().map(|s| s.name()).collect();
            bad(format!(
                "unknown policy; planners: {}; signals: {}",
                PLANNER_NAMES.join(", "),
                known.join(", ")
            ))
        })?;
    let modes = modes_of(signal, mode).map_err(bad)?;
    Ok(modes
        .into_iter()
        .map(|context| Policy::new(planner.clone(), Some(signal), context))
        .collect())
}

/// The vehicle's policy unless told otherwise (`online --policy`), in `--policies` syntax:
/// the paper's method.
pub const VEHICLE_POLICY: &str = "target+ec:running";

/// Parses exactly one policy (such as `online --policy`); `flag` names it in errors.
pub fn parse_policy(flag: &str, item: &str) -> Result<Policy> {
    let mut parsed = parse_item(item.trim())?;
    match parsed.len() {
        1 => Ok(parsed.remove(0)),
        _ => Err(Error::config(
            flag,
            item,
            "names both buffers; add `:fixed` or `:running`",
        )),
    }
}

/// The warning for a `flag` that was given but names no policy (`--policies ""`), which
/// runs the paper's set; `None` when it names one or was not given.
pub fn empty_policies_notice(flag: &str, items: &[String]) -> Option<String> {
    (!items.is_empty() && items.iter().all(|s| s.trim().is_empty()))
        .then(|| format!("warning: {flag} names no policy, so the paper's policies run"))
}

/// Parses `--policies` (or an experiment file's `policies`); empty means
/// [`Policy::paper`]. The lawnmower always runs, first: it sets the time budget.
pub fn parse_policies(items: &[String]) -> Result<Vec<Policy>> {
    let items: Vec<&str> = items
        .iter()
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .collect();
    if items.is_empty() {
        return Ok(Policy::paper());
    }
    let mut out = vec![Policy::lawnmower()];
    for item in items {
        for policy in parse_item(item)? {
            if !out.iter().any(|p| p.id == policy.id) {
                out.push(policy);
            }
        }
    }
    Ok(out)
}
