//! The result file of SPEC 5.

use serde::{Deserialize, Serialize};

use crate::files::sha256_hex;
use crate::scenario::Scenario;
use crate::world::{Action, World};

pub const RESULT_FORMAT: &str = "mrta-ct-result/1";

/// One entry of the decision log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    pub time: f64,
    pub robot: u32,
    /// `task`, `depot`, `wait` or `retire`.
    pub action: String,
    /// Set only when `action` is `task`.
    pub task: Option<u32>,
}

impl Decision {
    pub fn new(time: f64, robot: u32, action: Action) -> Self {
        let (name, task) = match action {
            Action::Task(i) => ("task", Some(i)),
            Action::Depot => ("depot", None),
            Action::Wait { .. } => ("wait", None),
            Action::Retire => ("retire", None),
        };
        Decision {
            time,
            robot,
            action: name.to_string(),
            task,
        }
    }
}

/// A task's end state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskOutcome {
    pub id: u32,
    pub done: bool,
    pub done_at: Option<f64>,
    pub remaining: u32,
}

/// A robot failure as the result file lists it (SPEC 7.3): give it back as `{robot, event}`
/// to re-run the episode exactly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailureOutcome {
    pub robot: u32,
    /// t_f; `None` for a failure that never came (the episode ended first).
    pub time: Option<f64>,
    /// Decisions logged before it (all of them, for one that never came).
    pub event: u64,
}

/// What produced a result: enough to reproduce it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `mrta <version>`.
    pub producer: String,
    pub engine: String,
    /// Policy name per robot.
    pub policies: Vec<String>,
    pub seed: u64,
    /// SHA-256 of the scenario's canonical JSON.
    pub scenario_sha256: String,
    pub comm_range: Option<f64>,
}

impl Provenance {
    /// What produced a run of `scenario` by `engine` with these per-robot policy names and run
    /// seed; the scenario is named by the SHA-256 of its canonical JSON.
    pub fn new(engine: &str, policies: Vec<String>, seed: u64, scenario: &Scenario) -> Self {
        Provenance {
            producer: format!("mrta {}", env!("CARGO_PKG_VERSION")),
            engine: engine.to_string(),
            policies,
            seed,
            scenario_sha256: sha256_hex(scenario.to_json().as_bytes()),
            comm_range: scenario.comm_range,
        }
    }
}

/// The result file. Fields beyond SPEC 5 (`produced_by`, `events`, `end_time`) are additions the
/// spec allows; nothing in it depends on the wall clock, so one seed gives one file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub format: String,
    pub tasks_total: usize,
    pub tasks_done: usize,
    pub completion_rate: f64,
    pub produced_by: Provenance,
    /// Decision events taken.
    pub events: u64,
    /// Simulated time of the last event.
    pub end_time: f64,
    /// Decisions that fell back to the expert rule because a learned policy's output was
    /// unusable (NaN, infinite or non-positive weights); 0 for the built-in policies.
    #[serde(default)]
    pub fallbacks: u64,
    pub tasks: Vec<TaskOutcome>,
    /// The scenario's robot failures (SPEC 7.3), applied ones first in the order applied, then
    /// those that never came; written only when the scenario has some.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub failures: Vec<FailureOutcome>,
    pub decisions: Vec<Decision>,
}

impl RunResult {
    pub fn to_json(&self) -> String {
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }
}

/// The outcome of an episode, whichever engine ran it: the final world and the decision log.
#[derive(Debug)]
pub struct Episode {
    pub world: World,
    pub decisions: Vec<Decision>,
}

impl Episode {
    /// The result file of this episode.
    pub fn result(&self, produced_by: Provenance) -> RunResult {
        let tasks: Vec<TaskOutcome> = self
            .world
            .remaining
            .iter()
            .zip(&self.world.done_at)
            .enumerate()
            .map(|(idx, (&remaining, &done_at))| TaskOutcome {
                id: idx as u32 + 1,
                done: done_at.is_some(),
                done_at,
                remaining,
            })
            .collect();
        let done = self.world.tasks_done();
        let total = tasks.len();
        RunResult {
            format: RESULT_FORMAT.to_string(),
            tasks_total: total,
            tasks_done: done,
            completion_rate: if total == 0 {
                0.0
            } else {
                done as f64 / total as f64
            },
            produced_by,
            events: self.world.events(),
            end_time: self.world.now(),
            fallbacks: 0,
            tasks,
            failures: self
                .world
                .failures()
                .iter()
                .map(|f| FailureOutcome {
                    robot: f.robot,
                    time: Some(f.time),
                    event: f.event,
                })
                .chain(
                    self.world
                        .failures_not_applied()
                        .map(|robot| FailureOutcome {
                            robot,
                            time: None,
                            event: self.world.events(),
                        }),
                )
                .collect(),
            decisions: self.decisions.clone(),
        }
    }
}
