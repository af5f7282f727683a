//! [`RunObserver`]: hooks into the simulator's one lockstep loop, so a study can watch a
//! run, and read what the survey cannot see (ground truth beside each push, the buffer over
//! a trial), without a copy of the loop that could drift from it. An observer gets shared
//! references only: it cannot change a run.

use crate::site::{Cell, Site};
use crate::survey::clicks::Clicks;
use crate::survey::context::{SampleBank, SampleId};
use crate::survey::policy::PolicyId;
use crate::survey::{Seen, Survey};

/// Who one trial of the run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrialInfo {
    /// The policy's index in the run's policies, and its id.
    pub policy_index: usize,
    pub policy: PolicyId,
    /// The trial's number within its policy (its random streams' index).
    pub trial: usize,
    /// The cell of step 0.
    pub start: Cell,
}

/// One trial as the loop holds it, read-only.
pub struct TrialState<'r> {
    pub info: &'r TrialInfo,
    pub survey: &'r Survey,
    /// The cell of each step so far, step 0 the start cell.
    pub path: &'r [Cell],
    /// Cumulative reward after n visits, n = 0..=path.len().
    pub cum: &'r [f64],
}

/// Every trial of the run, in run order (policy order, then trial number).
#[derive(Clone, Copy)]
pub struct Trials<'r>(pub(super) &'r [super::Trial]);

impl<'r> Trials<'r> {
    pub fn len(&self) -> usize {
        self.0.len()
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
    /// The trial at `index` in run order.
    pub fn get(&self, index: usize) -> TrialState<'r> {
        self.0[index].state()
    }
    pub fn iter(&self) -> impl Iterator<Item = TrialState<'r>> + 'r {
        self.0.iter().map(super::Trial::state)
    }
}

/// The run once its trials are built, before step 0.
pub struct RunStart<'r> {
    pub site: &'r Site,
    pub species: usize,
    pub clicks: &'r Clicks,
    /// The initial sample every trial's buffer starts with.
    pub initial: SampleId,
    pub samples: &'r SampleBank,
    pub trials: Trials<'r>,
}

/// One trial at one step.
pub struct TrialStep<'r> {
    /// The trial's index in run order.
    pub index: usize,
    pub step: usize,
    /// Where the step's image is taken.
    pub cell: Cell,
    pub state: TrialState<'r>,
    /// Every sample drawn so far, to resolve the buffer's ids.
    pub samples: &'r SampleBank,
}

/// Hooks the simulator calls, in order, from its sequential parts; each defaults to nothing.
/// Per step `t` of `cells`: [`visited`](Self::visited) for every trial, then
/// [`progress`](Self::progress)`(1)`; unless `t` is the last step, [`recorded`](Self::recorded)
/// for every trial; then, once every trial has planned, [`stepped`](Self::stepped).
pub trait RunObserver {
    /// Once the trials are built.
    fn started(&mut self, _run: &RunStart<'_>) {}
    /// After a trial is rewarded `gain` for step `at.step` at `at.cell`, before its image is
    /// observed: the buffer is the one the observation will score against.
    fn visited(&mut self, _at: &TrialStep<'_>, _gain: f64) {}
    /// After a trial observed `image` at `at.cell` (`seen`: its counts, the planner's values
    /// and whether the buffer took a sample), before it plans: the survey shows the cell
    /// visited and the updated buffer, and still stands at `at.cell`.
    fn recorded(&mut self, _at: &TrialStep<'_>, _image: usize, _seen: &Seen) {}
    /// After every trial has taken step `step` (and, but for the last step, moved).
    fn stepped(&mut self, _step: usize, _trials: Trials<'_>) {}
    /// Steps advanced.
    fn progress(&mut self, _steps: u64) {}
}

/// An observer that forwards progress to a callback and watches nothing else.
pub struct Progress<'f>(pub &'f dyn Fn(u64));

impl RunObserver for Progress<'_> {
    fn progress(&mut self, steps: u64) {
        (self.0)(steps)
    }
}
