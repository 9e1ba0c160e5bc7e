//! The world's truth and clock (SPEC 2): robots' legs, range, payload, tasks' remaining demand,
//! and the event queue ordered by (time, seq).

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;

use serde::{Deserialize, Serialize};

use crate::env::{Env, Leg, Target};
use crate::geom::Point;
use crate::scenario::FailAt;

/// What a robot chose at a decision, as the world applies it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Action {
    Task(u32),
    Depot,
    /// Decide again at `until`, the earliest pending event time strictly later than now.
    Wait {
        until: f64,
    },
    Retire,
}

impl Action {
    /// Where the robot goes: a task or the depot; `None` for a wait or retirement.
    pub fn target(self) -> Option<Target> {
        match self {
            Action::Task(i) => Some(Target::Task(i)),
            Action::Depot => Some(Target::Depot),
            Action::Wait { .. } | Action::Retire => None,
        }
    }
}

/// A scheduled event: a robot's decision, or a task's release (SPEC 7.2).
#[derive(Clone, Copy, Debug)]
struct Pending {
    time: f64,
    seq: u64,
    /// The deciding robot, or the released task.
    who: u32,
    release: bool,
}

impl PartialEq for Pending {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Pending {
    fn cmp(&self, o: &Self) -> Ordering {
        self.time.total_cmp(&o.time).then(self.seq.cmp(&o.seq))
    }
}

/// What the world tells a robot about its arrival at a task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskArrival {
    pub task: u32,
    /// Units delivered (0 when late or the task was already done).
    pub delivered: u32,
    /// True remaining demand after the delivery.
    pub remaining: u32,
}

/// A decision event as handed to the deciding robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// 0, 1, 2, ... in processing order; the decision log's index.
    pub index: u64,
    pub time: f64,
    pub robot: u32,
    /// Set when the robot has just arrived at a task.
    pub task_arrival: Option<TaskArrival>,
    /// The earliest pending event time strictly later than `time`, if any: where a wait ends.
    pub wait_until: Option<f64>,
    /// Release events taken before this event (SPEC 7.2): the tasks
    /// `World::released()[..released]` exist for every robot now.
    pub released: u32,
    /// Whether a release event is still pending (SPEC 7.2: a home robot without a feasible
    /// task waits instead of retiring).
    pub release_pending: bool,
    /// Failures applied before this event (SPEC 7.3): the robots of `World::failures()[..failed]`
    /// have failed for every robot now.
    pub failed: u32,
}

/// One robot's physical state: the world holds the truth of every robot, and each robot holds
/// an exact copy of its own, kept by the same two transitions (`arrive`, `depart`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotState {
    pub leg: Leg,
    /// Where the current leg goes, `None` while standing still.
    pub target: Option<Target>,
    /// R_k: range left until the next depot visit.
    pub range: f64,
    /// c_k: payload on board.
    pub payload: u32,
    pub retired: bool,
}

impl RobotState {
    /// Robot k at the depot, full (its own max range and capacity), at t = 0.
    pub fn start(env: &Env, k: u32) -> Self {
        let own = env.robot(k);
        RobotState {
            leg: Leg::still(env.depot, 0.0),
            target: None,
            range: own.max_range,
            payload: own.capacity,
            retired: false,
        }
    }

    /// Where the robot is (or will be, at the end of its leg).
    pub fn location(&self) -> crate::geom::Point {
        self.leg.to
    }

    /// Ends robot k's current leg at its arrival time t; at the depot it refills to its own
    /// max range and capacity (SPEC 2, 7.1). Returns the target reached, `None` after a wait.
    /// Deliveries are the world's to decide.
    pub fn arrive(&mut self, env: &Env, k: u32, t: f64) -> Option<Target> {
        let target = self.target.take()?;
        self.leg = Leg::still(self.leg.to, t);
        if target == Target::Depot {
            let own = env.robot(k);
            self.range = own.max_range;
            self.payload = own.capacity;
        }
        Some(target)
    }

    /// Starts what `action` says for robot k at time t: a leg at its own speed (range drops by
    /// its length), or standing still. Returns the time of the robot's next decision, `None`
    /// after retiring.
    pub fn depart(&mut self, env: &Env, k: u32, t: f64, action: Action) -> Option<f64> {
        let here = self.leg.to;
        let target = match action {
            Action::Task(i) => Target::Task(i),
            Action::Depot => Target::Depot,
            Action::Wait { until } => {
                self.leg = Leg::still(here, t);
                return Some(until);
            }
            Action::Retire => {
                self.leg = Leg::still(here, t);
                self.retired = true;
                return None;
            }
        };
        let to = env.target_pos(target);
        let d = here.dist(to);
        let arrival = env.arrival(k, t, d);
        self.leg = Leg {
            from: here,
            to,
            departure: t,
            arrival,
        };
        self.target = Some(target);
        self.range -= d;
        Some(arrival)
    }
}

/// The world: the truth and the clock.
#[derive(Clone, Debug)]
pub struct World {
    pub robots: Vec<RobotState>,
    pub remaining: Vec<u32>,
    pub done_at: Vec<Option<f64>>,
    queue: BinaryHeap<Reverse<Pending>>,
    next_seq: u64,
    events: u64,
    now: f64,
    /// The tasks released so far (SPEC 7.2), in the order of their release events.
    released: Vec<u32>,
    /// Release events not taken yet.
    releases_pending: usize,
    /// Failures not applied yet (SPEC 7.3): (robot, when).
    failures_due: Vec<(u32, FailAt)>,
    /// The failures applied so far, in the order applied.
    failed: Vec<Failure>,
    /// Whether robot k has failed, `[k]`.
    down: Vec<bool>,
}

/// A robot failure the world applied (SPEC 7.3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Failure {
    pub robot: u32,
    /// t_f.
    pub time: f64,
    /// Decisions logged before it.
    pub event: u64,
    /// Where the robot stopped.
    pub at: Point,
}

impl World {
    /// All robots at the depot, full; decisions at t = 0 with seq = k; then each task with a
    /// release time a release event, seq M, M + 1, ... in task-id order (SPEC 7.2).
    pub fn new(env: &Env) -> Self {
        let m = env.robots;
        let decisions = (0..m).map(|k| Pending {
            time: 0.0,
            seq: u64::from(k),
            who: k,
            release: false,
        });
        let releases = env
            .releases
            .iter()
            .zip(u64::from(m)..)
            .map(|(&i, seq)| Pending {
                time: env.task(i).release,
                seq,
                who: i,
                release: true,
            });
        let queue: BinaryHeap<_> = decisions.chain(releases).map(Reverse).collect();
        World {
            robots: (0..m).map(|k| RobotState::start(env, k)).collect(),
            remaining: env.tasks.iter().map(|t| t.demand).collect(),
            done_at: vec![None; env.num_tasks()],
            next_seq: queue.len() as u64,
            queue,
            events: 0,
            now: 0.0,
            released: Vec::with_capacity(env.releases.len()),
            releases_pending: env.releases.len(),
            failures_due: env.failures.clone(),
            failed: Vec::new(),
            down: vec![false; m as usize],
        }
    }

    /// The failures applied so far, in the order applied (SPEC 7.3).
    pub fn failures(&self) -> &[Failure] {
        &self.failed
    }

    /// Whether robot k has failed.
    #[inline]
    pub fn is_down(&self, k: usize) -> bool {
        self.down[k]
    }

    /// Makes robot `robot` fail `at` (a crash the swarm's world observed), instead of any
    /// failure the scenario had it due for. A robot that has failed already is left as it is.
    pub fn schedule_failure(&mut self, robot: u32, at: FailAt) {
        if self.down.get(robot as usize).copied().unwrap_or(true) {
            return;
        }
        self.failures_due.retain(|&(k, _)| k != robot);
        self.failures_due.push((robot, at));
    }

    /// Applies the failures due before the next queued event, `next` (SPEC 7.3), in order of
    /// t_f, then robot id. Returns whether any was applied.
    fn apply_due_failures(&mut self, next: Pending) -> bool {
        let events = self.events;
        let mut due: Vec<(f64, u32)> = Vec::new();
        self.failures_due.retain(|&(k, at)| {
            let t_f = match at {
                FailAt::Time(t) if t <= next.time => t,
                FailAt::Event(e) if e <= events && !next.release => next.time,
                _ => return true,
            };
            due.push((t_f, k));
            false
        });
        if due.is_empty() {
            return false;
        }
        due.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (t_f, k) in due {
            let robot = &mut self.robots[k as usize];
            let at = robot.leg.position(t_f);
            robot.leg = Leg::still(at, t_f);
            robot.target = None;
            robot.retired = true;
            self.down[k as usize] = true;
            self.queue.retain(|Reverse(p)| p.release || p.who != k);
            self.failed.push(Failure {
                robot: k,
                time: t_f,
                event: events,
                at,
            });
        }
        true
    }

    /// The scheduled failures never applied (the episode ended first), in the scenario's order.
    pub fn failures_not_applied(&self) -> impl Iterator<Item = u32> + '_ {
        self.failures_due.iter().map(|&(k, _)| k)
    }

    /// The tasks released so far, in the order of their release events (SPEC 7.2).
    pub fn released(&self) -> &[u32] {
        &self.released
    }

    /// Simulated time of the last event taken.
    pub fn now(&self) -> f64 {
        self.now
    }

    /// Events taken so far.
    pub fn events(&self) -> u64 {
        self.events
    }

    pub fn tasks_done(&self) -> usize {
        self.done_at.iter().filter(|d| d.is_some()).count()
    }

    /// Whether the episode is over at time t: every task done or past its deadline.
    fn over_at(&self, env: &Env, t: f64) -> bool {
        self.remaining
            .iter()
            .zip(&env.tasks)
            .all(|(&w, task)| w == 0 || task.deadline < t)
    }

    /// Takes the release events due before the next decision (SPEC 7.2: they go to
    /// [`World::released`]), then the decision: applies the robot's arrival (delivery or depot
    /// refill), and says what the robot learns. `None` ends the episode (SPEC 2; the end check
    /// comes before every event, releases included).
    pub fn next_event(&mut self, env: &Env) -> Option<Event> {
        let next = loop {
            let Reverse(next) = *self.queue.peek()?;
            if !self.failures_due.is_empty() && self.apply_due_failures(next) {
                continue;
            }
            if self.over_at(env, next.time) {
                return None;
            }
            self.queue.pop();
            self.now = next.time;
            if !next.release {
                break next;
            }
            self.released.push(next.who);
            self.releases_pending -= 1;
        };
        let t = next.time;
        let k = next.who as usize;
        let robot = &mut self.robots[k];
        let mut task_arrival = None;
        if let Some(Target::Task(i)) = robot.arrive(env, next.who, t) {
            let idx = i as usize - 1;
            let w = &mut self.remaining[idx];
            let mut delivered = 0;
            if *w > 0 && t <= env.tasks[idx].deadline {
                delivered = (*w).min(robot.payload);
                *w -= delivered;
                robot.payload -= delivered;
                if *w == 0 {
                    self.done_at[idx] = Some(t);
                }
            }
            task_arrival = Some(TaskArrival {
                task: i,
                delivered,
                remaining: *w,
            });
        }
        let wait_until = self
            .queue
            .iter()
            .map(|Reverse(p)| p.time)
            .filter(|&pt| pt > t)
            .min_by(f64::total_cmp);
        let index = self.events;
        self.events += 1;
        Some(Event {
            index,
            time: t,
            robot: next.who,
            task_arrival,
            wait_until,
            released: self.released.len() as u32,
            release_pending: self.releases_pending > 0,
            failed: self.failed.len() as u32,
        })
    }

    fn schedule(&mut self, robot: u32, time: f64) {
        self.queue.push(Reverse(Pending {
            time,
            seq: self.next_seq,
            who: robot,
            release: false,
        }));
        self.next_seq += 1;
    }

    /// Applies robot k's choice at the current time and schedules its next decision.
    pub fn apply(&mut self, env: &Env, k: u32, action: Action) {
        if let Some(next) = self.robots[k as usize].depart(env, k, self.now, action) {
            self.schedule(k, next);
        }
    }
}
