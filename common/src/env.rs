//! The static side of a scenario in the form every engine computes with.

use crate::geom::Point;
pub use crate::scenario::RobotValues;
use crate::scenario::{check_task, FailAt, Scenario, ScenarioError, TaskSpec};

/// A task's fixed facts. Task ids start at 1; `Env::tasks[i - 1]` is task i.
#[derive(Clone, Copy, Debug)]
pub struct TaskInfo {
    pub pos: Point,
    pub deadline: f64,
    pub demand: u32,
    /// d(x_i, depot), computed once.
    pub to_depot: f64,
    /// When it is released (SPEC 7.2); 0: from the start.
    pub release: f64,
}

/// Everything about a scenario that never changes during an episode.
#[derive(Clone, Debug)]
pub struct Env {
    pub depot: Point,
    pub tasks: Vec<TaskInfo>,
    pub robots: u32,
    /// The `robots` defaults. Every rule uses a robot's own values ([`Env::robot`]); these
    /// are its values only when no override names it (SPEC 7.1).
    pub speed: f64,
    pub max_range: f64,
    pub capacity: u32,
    /// Robot k's speed, max range and capacity, `[k]` (SPEC 7.1).
    pub fleet: Vec<RobotValues>,
    /// Whether some robot's values differ from the defaults.
    pub mixed: bool,
    /// The tasks with a release event (release > 0), ascending id: the order of their seq
    /// numbers (SPEC 7.2).
    pub releases: Vec<u32>,
    pub comm_range: Option<f64>,
    /// The latest deadline (SPEC 4.1).
    pub alpha: f64,
    /// The scheduled robot failures (SPEC 7.3), in the scenario's order.
    pub failures: Vec<(u32, FailAt)>,
    /// The tasks of a robots' copy not announced yet ([`Env::announce`]), ascending: their
    /// facts are unknown (NaN) until then.
    pub withheld: Vec<u32>,
}

/// The facts of a task a robot has not been told of: NaN wherever a number would be used, so
/// that a rule reading them before the announcement cannot go unnoticed (the swarm == local
/// tests compare every bit of the log).
const WITHHELD: TaskInfo = TaskInfo {
    pos: Point {
        x: f64::NAN,
        y: f64::NAN,
    },
    deadline: f64::NAN,
    demand: 0,
    to_depot: f64::NAN,
    release: f64::NAN,
};

/// Why an announced task does not fit this robot's scenario.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum AnnounceError {
    #[error("task {0} has no release event")]
    NoRelease(u32),
    #[error("task {id} is {problem}")]
    Differs { id: u32, problem: String },
    #[error(transparent)]
    Invalid(#[from] ScenarioError),
}

impl Env {
    /// The scenario must have passed `Scenario::validate`.
    pub fn new(s: &Scenario) -> Self {
        let depot = s.depot();
        let fleet = s.robots.values();
        let default = RobotValues {
            speed: s.robots.speed,
            max_range: s.robots.max_range,
            capacity: s.robots.capacity,
        };
        let info = |t: &TaskSpec| TaskInfo {
            pos: t.pos(),
            deadline: t.deadline,
            demand: t.demand,
            to_depot: t.pos().dist(depot),
            release: t.release,
        };
        let withheld: &[u32] = s.withheld.as_ref().map_or(&[], |w| &w.ids);
        let mut listed = s.tasks.iter();
        let tasks = (1..=s.num_tasks() as u32)
            .map(|id| match withheld.binary_search(&id) {
                Ok(_) => WITHHELD,
                Err(_) => listed.next().map_or(WITHHELD, info),
            })
            .collect();
        let mut releases: Vec<u32> = (1..)
            .zip(&tasks)
            .filter(|(_, t): &(u32, &TaskInfo)| t.release > 0.0)
            .map(|(id, _)| id)
            .chain(withheld.iter().copied())
            .collect();
        releases.sort_unstable();
        Env {
            depot,
            tasks,
            robots: s.robots.count,
            speed: s.robots.speed,
            max_range: s.robots.max_range,
            capacity: s.robots.capacity,
            mixed: fleet.iter().any(|v| *v != default),
            fleet,
            releases,
            failures: s.failures.iter().map(|f| (f.robot, f.at())).collect(),
            withheld: withheld.to_vec(),
            comm_range: s.comm_range,
            alpha: s.alpha(),
        }
    }

    /// What the world announced of task `id` at its release (SPEC 7.2): a withheld task takes
    /// these facts; one this robot knew from its file must match them bit for bit.
    pub fn announce(&mut self, id: u32, task: &TaskSpec) -> Result<(), AnnounceError> {
        if self.releases.binary_search(&id).is_err() {
            return Err(AnnounceError::NoRelease(id));
        }
        check_task(|name| format!("task {id}'s {name}"), task)?;
        if task.release <= 0.0 || task.deadline > self.alpha {
            return Err(AnnounceError::Differs {
                id,
                problem: format!(
                    "announced released at {} with deadline {}: a release must be > 0 and the \
                     deadline no later than alpha ({})",
                    task.release, task.deadline, self.alpha
                ),
            });
        }
        let depot = self.depot;
        let slot = &mut self.tasks[id as usize - 1];
        if let Ok(at) = self.withheld.binary_search(&id) {
            *slot = TaskInfo {
                pos: task.pos(),
                deadline: task.deadline,
                demand: task.demand,
                to_depot: task.pos().dist(depot),
                release: task.release,
            };
            self.withheld.remove(at);
            return Ok(());
        }
        let same = slot.pos.x.to_bits() == task.x.to_bits()
            && slot.pos.y.to_bits() == task.y.to_bits()
            && slot.demand == task.demand
            && slot.deadline.to_bits() == task.deadline.to_bits()
            && slot.release.to_bits() == task.release.to_bits();
        if !same {
            return Err(AnnounceError::Differs {
                id,
                problem: format!(
                    "announced as ({}, {}), demand {}, deadline {}, release {}, but this \
                     robot's scenario has ({}, {}), demand {}, deadline {}, release {}",
                    task.x,
                    task.y,
                    task.demand,
                    task.deadline,
                    task.release,
                    slot.pos.x,
                    slot.pos.y,
                    slot.demand,
                    slot.deadline,
                    slot.release
                ),
            });
        }
        Ok(())
    }

    /// Task `id` as a scenario file writes it (what the world announces at its release).
    pub fn spec(&self, id: u32) -> TaskSpec {
        let t = self.task(id);
        TaskSpec {
            x: t.pos.x,
            y: t.pos.y,
            demand: t.demand,
            deadline: t.deadline,
            release: t.release,
        }
    }

    pub fn num_tasks(&self) -> usize {
        self.tasks.len()
    }

    /// Task `id` (>= 1).
    #[inline]
    pub fn task(&self, id: u32) -> &TaskInfo {
        &self.tasks[id as usize - 1]
    }

    /// Where a target is.
    pub fn target_pos(&self, target: Target) -> Point {
        match target {
            Target::Depot => self.depot,
            Target::Task(i) => self.task(i).pos,
        }
    }

    /// Robot k's speed, max range and capacity (SPEC 7.1).
    #[inline]
    pub fn robot(&self, k: u32) -> &RobotValues {
        &self.fleet[k as usize]
    }

    /// Arrival time of robot k's leg: `departure + distance / v_k` (SPEC 2, 7.1).
    #[inline]
    pub fn arrival(&self, k: u32, departure: f64, distance: f64) -> f64 {
        departure + distance / self.fleet[k as usize].speed
    }

    /// Whether two robots at these positions exchange knowledge.
    #[inline]
    pub fn in_comm_range(&self, a: Point, b: Point) -> bool {
        match self.comm_range {
            None => true,
            Some(c) => a.dist(b) <= c,
        }
    }
}

/// Where a robot goes: a task (id >= 1) or the depot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Target {
    Depot,
    Task(u32),
}

/// A stretch of travel, or (from == to, departure == arrival) standing still.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Leg {
    pub from: Point,
    pub to: Point,
    pub departure: f64,
    pub arrival: f64,
}

impl Leg {
    pub fn still(at: Point, t: f64) -> Self {
        Leg {
            from: at,
            to: at,
            departure: t,
            arrival: t,
        }
    }

    /// Position at time t (SPEC 3): the endpoints outside the leg, else
    /// `from + (to - from) * ((t - departure) / (arrival - departure))`.
    pub fn position(&self, t: f64) -> Point {
        if t >= self.arrival {
            self.to
        } else if t <= self.departure {
            self.from
        } else {
            self.from.lerp(
                self.to,
                (t - self.departure) / (self.arrival - self.departure),
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;

    /// A robots' copy knows nothing of a withheld task until its announcement, which must fit:
    /// a task with a release event, valid facts, a deadline within alpha; a task the robot's
    /// file lists must be announced exactly as listed.
    #[test]
    fn announcements_fill_withheld_tasks_and_must_match_listed_ones() {
        let mut full = Preset::Bigcam.generate(6, 2, 3);
        full.tasks[1].release = 7.5;
        full.tasks[4].release = 1.0;
        full.validate().expect("valid");
        let reference = Env::new(&full);
        let mut env = Env::new(&full.robots_copy());
        assert_eq!(
            (env.withheld.clone(), env.releases.clone()),
            (vec![2, 5], vec![2, 5])
        );
        assert_eq!(env.num_tasks(), 6);
        assert_eq!(env.alpha.to_bits(), reference.alpha.to_bits());
        assert!(env.task(2).pos.x.is_nan() && env.task(2).deadline.is_nan());
        assert_eq!(
            env.task(3).pos,
            reference.task(3).pos,
            "listed tasks keep their ids"
        );
        assert_eq!(env.task(6).pos, reference.task(6).pos);

        let mut wrong = reference.spec(2);
        assert_eq!(env.announce(1, &wrong), Err(AnnounceError::NoRelease(1)));
        wrong.deadline = reference.alpha * 2.0;
        assert!(matches!(
            env.announce(2, &wrong),
            Err(AnnounceError::Differs { .. })
        ));
        wrong = reference.spec(2);
        wrong.demand = 0;
        let e = env.announce(2, &wrong).expect_err("demand 0");
        assert!(
            e.to_string().starts_with("task 2's demand: must be >= 1"),
            "{e}"
        );
        assert_eq!(
            env.withheld,
            [2, 5],
            "a refused announcement changes nothing"
        );

        env.announce(2, &reference.spec(2)).expect("fits");
        assert_eq!(env.withheld, [5]);
        let (a, b) = (env.task(2), reference.task(2));
        assert_eq!(
            (a.pos, a.deadline, a.demand, a.to_depot.to_bits(), a.release),
            (b.pos, b.deadline, b.demand, b.to_depot.to_bits(), b.release)
        );
        env.announce(2, &reference.spec(2))
            .expect("a repeat matches");
        let mut moved = reference.spec(2);
        moved.x += 1e-9;
        let e = env.announce(2, &moved).expect_err("moved");
        assert!(
            e.to_string().contains("but this robot's scenario has"),
            "{e}"
        );

        let mut listed = Env::new(&full);
        listed.announce(5, &reference.spec(5)).expect("as listed");
        let mut late = reference.spec(5);
        late.release = 2.0;
        assert!(listed.announce(5, &late).is_err());
    }
}
