//! Reward curves: the percent of a site's ground-truth target area sampled against time, as
//! a percent of the lawnmower's length, averaged over trials.

/// Time points of every curve: the integers 0 to 100 (percent of the lawnmower's length).
pub const TIME_POINTS: usize = 101;

/// One curve of `curves.csv`: a (site, species, policy, context) configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardCurve {
    pub site: String,
    pub species: String,
    /// The policy; its `policy_name()` and `context_name()` are `curves.csv`'s `policy` and
    /// `context` columns.
    pub policy: crate::survey::policy::PolicyId,
    /// Mean over trials of the percent of target sampled, at time_pct 0..=100.
    pub mean_pct: Vec<f64>,
    /// Population standard deviation over trials, at time_pct 0..=100.
    pub std_pct: Vec<f64>,
    /// Trials behind the curve (1 for the deterministic lawnmower).
    pub trials: usize,
}

/// The times (percent of the lawnmower's length) at which tables and summaries report
/// each curve.
pub const TABLE_TIMES: [usize; 4] = [25, 40, 50, 100];
