//! Wall time per phase of a long command, so its summary can say where the time went.

use std::time::Instant;

/// Each phase's name and wall seconds, in order.
pub struct Laps {
    last: Instant,
    phases: Vec<(&'static str, f64)>,
}

impl Laps {
    pub fn start() -> Self {
        Self {
            last: Instant::now(),
            phases: Vec::new(),
        }
    }

    /// Ends the phase that ran since the last lap (or the start) and names it.
    pub fn lap(&mut self, phase: &'static str) {
        let now = Instant::now();
        self.phases
            .push((phase, now.duration_since(self.last).as_secs_f64()));
        self.last = now;
    }

    pub fn into_phases(self) -> Vec<(&'static str, f64)> {
        self.phases
    }
}
