//! Reward curves: the percent of a site's ground-truth target area sampled against time, as
//! a percent of the lawnmower's length, averaged over trials.

/// Time points of every curve: the integers 0 to 100 (percent of the lawnmower's length).
pub const TIME_POINTS: usize = 101;

/// One curve of `curves.csv`: a (site, species, policy, context) configuration.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RewardCurve {
    pub site: String,
    pub species: String,
    /// `lawnmower`, `target`, `ec`, `target+ec`, `segmentation` or `segmentation+target`.
    pub policy: String,
    /// `fixed`, `running`, or `none` where the policy uses no context buffer.
    pub context: String,
    /// Mean over trials of the percent of target sampled, at time_pct 0..=100.
    pub mean_pct: Vec<f64>,
    /// Population standard deviation over trials, at time_pct 0..=100.
    pub std_pct: Vec<f64>,
    /// Trials behind the curve (1 for the deterministic lawnmower).
    pub trials: usize,
}
