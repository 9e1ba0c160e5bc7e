//! What one robot knows of the others and of the tasks (SPEC 3), and how knowledge merges.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use crate::env::{Env, Target};
use crate::geom::Point;

/// When a record was made: the (time, event index) of the decision that made it.
/// The initial knowledge is stamped (0, -1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stamp {
    pub time: f64,
    pub event: i64,
}

impl Stamp {
    pub const INITIAL: Stamp = Stamp {
        time: 0.0,
        event: -1,
    };

    pub fn new(time: f64, event: u64) -> Self {
        Stamp {
            time,
            event: event as i64,
        }
    }

    /// Lexicographic order on (time, event).
    #[inline]
    pub fn order(&self, other: &Stamp) -> Ordering {
        self.time
            .total_cmp(&other.time)
            .then(self.event.cmp(&other.event))
    }

    /// `self > other`. Events are taken in (time, seq) order and numbered in that order, so
    /// comparing event indices gives the lexicographic (time, event) order; the merge loop
    /// relies on that for speed, and debug builds check it.
    #[inline]
    pub fn newer_than(&self, other: &Stamp) -> bool {
        let newer = self.event > other.event;
        debug_assert_eq!(
            newer,
            self.order(other) == Ordering::Greater,
            "{self:?} vs {other:?}"
        );
        newer
    }
}

/// What a robot last announced about its plan.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotRecord {
    /// `None` for a robot that waits or has retired.
    pub target: Option<Target>,
    pub departure: f64,
    pub arrival: f64,
    /// The leg's end point (the robot's location when it waits or retires).
    pub dest: Point,
    /// Remaining range at the end of the leg.
    pub range_after: f64,
    /// Payload when it left.
    pub payload: u32,
    pub retired: bool,
    pub stamp: Stamp,
}

/// A task's remaining demand as someone observed it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskRecord {
    pub remaining: u32,
    pub observed_at: f64,
    pub stamp: Stamp,
}

/// One robot's knowledge: a record per robot (by id) and per task (`tasks[i - 1]` is task i).
///
/// A task not released yet (SPEC 7.2) has no record: its slot in `tasks` holds a placeholder
/// that nothing reads (`released[i - 1]` is false), until the release event writes its first
/// record. Every robot gains that record at the same event, so no merge ever meets a
/// placeholder on one side and a record on the other.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Knowledge {
    pub robots: Vec<RobotRecord>,
    pub tasks: Vec<TaskRecord>,
    /// `released[i - 1]`: task i exists for this robot.
    pub released: Vec<bool>,
}

impl Knowledge {
    /// Everyone at the depot, full (its own max range and capacity, SPEC 7.1), at t = 0; every
    /// task released at t = 0 at its initial demand, the others without a record yet.
    pub fn initial(env: &Env) -> Self {
        Knowledge {
            robots: (0..env.robots)
                .map(|k| {
                    let own = env.robot(k);
                    RobotRecord {
                        target: Some(Target::Depot),
                        departure: 0.0,
                        arrival: 0.0,
                        dest: env.depot,
                        range_after: own.max_range,
                        payload: own.capacity,
                        retired: false,
                        stamp: Stamp::INITIAL,
                    }
                })
                .collect(),
            tasks: env
                .tasks
                .iter()
                .map(|t| TaskRecord {
                    // No record of an unreleased task is held (SPEC 7.2); this placeholder is
                    // never read, and a robots' copy does not know the demand anyway.
                    remaining: if t.release <= 0.0 { t.demand } else { 0 },
                    observed_at: 0.0,
                    stamp: Stamp::INITIAL,
                })
                .collect(),
            released: env.tasks.iter().map(|t| t.release <= 0.0).collect(),
        }
    }

    /// Robot k has failed at `t_f`, stopped at `at` (SPEC 7.3): its record becomes the
    /// failure record, which supersedes every record of k (stamp (t_f, +inf)).
    pub fn fail(&mut self, k: u32, at: Point, t_f: f64) {
        self.robots[k as usize] = RobotRecord {
            target: None,
            departure: t_f,
            arrival: t_f,
            dest: at,
            range_after: 0.0,
            payload: 0,
            retired: true,
            stamp: Stamp {
                time: t_f,
                event: i64::MAX,
            },
        };
    }

    /// The release event of task `id` (SPEC 7.2): its first record, initial demand observed at
    /// the release time, stamp (release, -1). Returns false (and changes nothing) if the task
    /// was released already.
    pub fn release(&mut self, env: &Env, id: u32) -> bool {
        let idx = id as usize - 1;
        if self.released[idx] {
            return false;
        }
        let task = env.task(id);
        self.tasks[idx] = TaskRecord {
            remaining: task.demand,
            observed_at: task.release,
            stamp: Stamp {
                time: task.release,
                event: -1,
            },
        };
        self.released[idx] = true;
        true
    }

    /// Keeps, per robot and per task, the record with the larger stamp. Returns how many records
    /// changed. Merging is commutative and idempotent: a stamp names exactly one record.
    pub fn merge(&mut self, other: &Knowledge) -> usize {
        self.merge_each(other, |_| {}, |_| {})
    }

    /// [`Knowledge::merge`], noting the index of every robot and task record it replaced.
    pub fn merge_noting(&mut self, other: &Knowledge, robots: &mut Vec<u32>, tasks: &mut Vec<u32>) {
        self.merge_each(other, |k| robots.push(k), |i| tasks.push(i));
    }

    /// The merge, calling `robot(k)` / `task(i - 1)` for each record replaced; returns how
    /// many were.
    #[inline]
    fn merge_each(
        &mut self,
        other: &Knowledge,
        mut robot: impl FnMut(u32),
        mut task: impl FnMut(u32),
    ) -> usize {
        let mut changed = 0;
        for (k, (mine, theirs)) in self.robots.iter_mut().zip(&other.robots).enumerate() {
            if theirs.stamp.newer_than(&mine.stamp) {
                *mine = *theirs;
                robot(k as u32);
                changed += 1;
            }
        }
        for (i, (mine, theirs)) in self.tasks.iter_mut().zip(&other.tasks).enumerate() {
            if theirs.stamp.newer_than(&mine.stamp) {
                *mine = *theirs;
                task(i as u32);
                changed += 1;
            }
        }
        changed
    }

    /// Copies `from`'s robot records at `robots` and task records at `tasks` (indices).
    pub fn copy_records(&mut self, from: &Knowledge, robots: &[u32], tasks: &[u32]) {
        for &k in robots {
            self.robots[k as usize] = from.robots[k as usize];
        }
        for &i in tasks {
            self.tasks[i as usize] = from.tasks[i as usize];
        }
    }

    /// Whether merging `other` into this knowledge would change nothing: no record of
    /// `other` is newer than the one held.
    pub fn covers(&self, other: &Knowledge) -> bool {
        let mut robots = self.robots.iter().zip(&other.robots);
        let mut tasks = self.tasks.iter().zip(&other.tasks);
        robots.all(|(mine, theirs)| !theirs.stamp.newer_than(&mine.stamp))
            && tasks.all(|(mine, theirs)| !theirs.stamp.newer_than(&mine.stamp))
    }

    /// Installs a robot record if it is newer than the one held. Returns whether it was.
    pub fn offer_robot(&mut self, k: u32, rec: RobotRecord) -> bool {
        let slot = &mut self.robots[k as usize];
        let newer = rec.stamp.newer_than(&slot.stamp);
        if newer {
            *slot = rec;
        }
        newer
    }

    /// Installs a task record for task `id` if it is newer than the one held.
    pub fn offer_task(&mut self, id: u32, rec: TaskRecord) -> bool {
        let slot = &mut self.tasks[id as usize - 1];
        let newer = rec.stamp.newer_than(&slot.stamp);
        if newer {
            *slot = rec;
        }
        newer
    }

    /// Outstanding demand u_i (SPEC 3) of every task into `out` (`out[i - 1]` is task i):
    /// the recorded remaining demand minus the departure payload of every robot record headed
    /// to i that arrives after the task record was observed, clamped at 0.
    pub fn outstanding(&self, out: &mut Vec<u32>) {
        out.clear();
        out.extend(self.tasks.iter().map(|t| t.remaining));
        for r in &self.robots {
            if let Some(Target::Task(i)) = r.target {
                let idx = i as usize - 1;
                if r.arrival > self.tasks[idx].observed_at {
                    out[idx] = out[idx].saturating_sub(r.payload);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;

    fn record(target: Option<Target>, arrival: f64, payload: u32, stamp: Stamp) -> RobotRecord {
        RobotRecord {
            target,
            departure: 0.0,
            arrival,
            dest: Point::new(0.0, 0.0),
            range_after: 1.0,
            payload,
            retired: false,
            stamp,
        }
    }

    #[test]
    fn merge_keeps_larger_stamp_and_is_order_free() {
        let env = Env::new(&Preset::Bigcam.generate(3, 3, 1));
        let base = Knowledge::initial(&env);
        let mut a = base.clone();
        let mut b = base.clone();
        a.offer_robot(
            1,
            record(Some(Target::Task(2)), 50.0, 3, Stamp::new(10.0, 4)),
        );
        b.offer_robot(
            1,
            record(Some(Target::Task(3)), 60.0, 2, Stamp::new(10.0, 3)),
        );
        b.offer_task(
            2,
            TaskRecord {
                remaining: 1,
                observed_at: 20.0,
                stamp: Stamp::new(20.0, 7),
            },
        );
        let mut ab = a.clone();
        ab.merge(&b);
        let mut ba = b.clone();
        ba.merge(&a);
        assert_eq!(ab, ba);
        assert_eq!(ab.robots[1].target, Some(Target::Task(2)));
        assert_eq!(ab.tasks[1].remaining, 1);
        assert_eq!(ab.merge(&ba), 0, "merging twice changes nothing");
        // An older record is refused.
        assert!(!ab.offer_robot(1, record(None, 0.0, 0, Stamp::new(9.0, 1))));
    }

    /// SPEC 3: a delivery under way counts once, and stops counting once the task record is
    /// newer than the arrival.
    #[test]
    fn outstanding_counts_a_delivery_under_way_once() {
        let env = Env::new(&Preset::Bigcam.generate(2, 3, 1));
        let mut k = Knowledge::initial(&env);
        let w = k.tasks[0].remaining;
        k.offer_task(
            1,
            TaskRecord {
                remaining: 8,
                observed_at: 5.0,
                stamp: Stamp::new(5.0, 2),
            },
        );
        k.offer_robot(
            0,
            record(Some(Target::Task(1)), 30.0, 3, Stamp::new(6.0, 3)),
        );
        let mut u = Vec::new();
        k.outstanding(&mut u);
        assert_eq!(u[0], 5, "8 remaining minus 3 under way (initial {w})");
        // The same record merged again from another robot does not count twice.
        let other = k.clone();
        k.merge(&other);
        k.outstanding(&mut u);
        assert_eq!(u[0], 5);
        // A second robot on its way counts too, clamped at zero.
        k.offer_robot(
            1,
            record(Some(Target::Task(1)), 40.0, 6, Stamp::new(7.0, 4)),
        );
        k.outstanding(&mut u);
        assert_eq!(u[0], 0);
        // Once someone observed the task after robot 0 arrived, robot 0's payload is in the record.
        k.offer_task(
            1,
            TaskRecord {
                remaining: 5,
                observed_at: 30.0,
                stamp: Stamp::new(30.0, 9),
            },
        );
        k.outstanding(&mut u);
        assert_eq!(u[0], 0, "robot 1 still on its way with 6");
        k.offer_robot(1, record(None, 45.0, 0, Stamp::new(45.0, 10)));
        k.outstanding(&mut u);
        assert_eq!(u[0], 5);
        assert_eq!(u[1], k.tasks[1].remaining);
    }
}
