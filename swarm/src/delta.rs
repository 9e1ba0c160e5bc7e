//! Knowledge deltas: what one robot sends another instead of its whole knowledge (SPEC 3 allows
//! it, "as long as every merge ends the same").
//!
//! A [`Delta`] holds the records a receiver may lack; merging keeps the record with the larger
//! stamp, so a record left out that the receiver holds or supersedes changes nothing.
//!
//! The swarm defers the delivery of what a decider sends its peers after its choice (SPEC 3
//! step 3): the decider keeps its knowledge as it was right after each of its decisions (a
//! [`History`]: the knowledge now and, per slot, the records it replaced and when), and gives
//! a robot that next needs one of those snapshots the records it lacks: the world, which knows
//! who met whom (no knowledge), names the events whose records those are. The unit tests below
//! check snapshots and deltas against whole copies.

use serde::{Deserialize, Serialize};

use mrta_common::knowledge::{Knowledge, RobotRecord, Stamp, TaskRecord};

/// Records one robot sends another: robot records by robot id, task records by task id (>= 1).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Delta {
    pub robots: Vec<(u32, RobotRecord)>,
    pub tasks: Vec<(u32, TaskRecord)>,
}

/// A delta that names a robot or task the receiver's scenario does not have.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeltaError {
    #[error("delta names robot {id}, but the scenario has robots 0..{count}")]
    Robot { id: u32, count: usize },
    #[error("delta names task {id}, but the scenario has tasks 1..={count}")]
    Task { id: u32, count: usize },
    #[error("delta holds a record stamped (t = {time}, event {event}), not of an event before event {before} (t = {at})")]
    Late {
        time: f64,
        event: i64,
        before: u64,
        at: f64,
    },
    #[error("delta holds a record stamped (t = {time}, event {event}) that is out of order with the held (t = {held_time}, event {held_event})")]
    Order {
        time: f64,
        event: i64,
        held_time: f64,
        held_event: i64,
    },
}

impl Delta {
    pub fn is_empty(&self) -> bool {
        self.robots.is_empty() && self.tasks.is_empty()
    }

    /// Records held.
    pub fn len(&self) -> usize {
        self.robots.len() + self.tasks.len()
    }

    /// Checks every id against the receiver's knowledge, so that a delta from the wire can never
    /// index out of bounds.
    pub fn check(&self, know: &Knowledge) -> Result<(), DeltaError> {
        let count = know.robots.len();
        if let Some(&(id, _)) = self.robots.iter().find(|(id, _)| *id as usize >= count) {
            return Err(DeltaError::Robot { id, count });
        }
        let count = know.tasks.len();
        if let Some(&(id, _)) = self
            .tasks
            .iter()
            .find(|(id, _)| *id == 0 || *id as usize > count)
        {
            return Err(DeltaError::Task { id, count });
        }
        Ok(())
    }

    /// Checks every stamp for a receiver at its event `index` (time `t`): made at an earlier
    /// event (0 <= event < index, time finite and <= t), and in the same (time, event) order
    /// as the record held in its slot, as every real stamp is (events are numbered in time
    /// order). A forged record could otherwise win its slot for good.
    pub fn check_stamps(&self, know: &Knowledge, index: u64, t: f64) -> Result<(), DeltaError> {
        let held = |slot: Option<&Stamp>| slot.copied().unwrap_or(Stamp::INITIAL);
        let robots = self.robots.iter().map(|(k, r)| {
            (
                r.stamp,
                held(know.robots.get(*k as usize).map(|h| &h.stamp)),
            )
        });
        let tasks = self.tasks.iter().map(|(i, r)| {
            let slot = (*i as usize).checked_sub(1).and_then(|i| know.tasks.get(i));
            (r.stamp, held(slot.map(|h| &h.stamp)))
        });
        for (stamp, held) in robots.chain(tasks) {
            let early = u64::try_from(stamp.event).is_ok_and(|e| e < index);
            if !(early && stamp.time.is_finite() && stamp.time <= t) {
                return Err(DeltaError::Late {
                    time: stamp.time,
                    event: stamp.event,
                    before: index,
                    at: t,
                });
            }
            if stamp.event.cmp(&held.event) != stamp.order(&held) {
                return Err(DeltaError::Order {
                    time: stamp.time,
                    event: stamp.event,
                    held_time: held.time,
                    held_event: held.event,
                });
            }
        }
        Ok(())
    }

    /// Merges the delta: per record, the larger stamp wins (`Knowledge::merge`'s rule, through
    /// `offer_robot` / `offer_task`). Returns how many records changed; on an id error nothing
    /// changes.
    pub fn merge_into(&self, know: &mut Knowledge) -> Result<usize, DeltaError> {
        self.check(know)?;
        let mut changed = 0;
        for &(k, rec) in &self.robots {
            changed += usize::from(know.offer_robot(k, rec));
        }
        for &(i, rec) in &self.tasks {
            changed += usize::from(know.offer_task(i, rec));
        }
        Ok(changed)
    }
}

/// Why a holder cannot answer a call.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CallError {
    #[error("no snapshot of event {0} is kept (kept: {1})")]
    Snapshot(u64, String),
    #[error("event ranges are not ascending and disjoint: {0:?}")]
    Ranges(Vec<(u64, u64)>),
}

/// Whether `ranges` (inclusive) are ascending and disjoint.
pub fn ranges_ok(ranges: &[(u64, u64)]) -> bool {
    ranges.iter().all(|(lo, hi)| lo <= hi) && ranges.windows(2).all(|w| w[0].1 < w[1].0)
}

/// Whether event `e` (a stamp's event index; -1 for the initial knowledge) is in one of the
/// ascending disjoint inclusive `ranges`.
pub fn in_ranges(ranges: &[(u64, u64)], e: i64) -> bool {
    let Ok(e) = u64::try_from(e) else {
        return false;
    };
    let i = ranges.partition_point(|(_, hi)| *hi < e);
    ranges.get(i).is_some_and(|(lo, _)| *lo <= e)
}

/// One robot's knowledge as it was right after each of its decisions still wanted: the
/// knowledge after the latest one, and per slot the records that later decisions replaced,
/// each with the event of the decision that replaced it (ascending).
#[derive(Clone, Debug)]
pub struct History {
    now: Knowledge,
    robots: Vec<Vec<(u64, RobotRecord)>>,
    tasks: Vec<Vec<(u64, TaskRecord)>>,
    /// Per task released after t = 0 (SPEC 7.2), the first snapshot that knew of it.
    released_at: Vec<Option<u64>>,
    snapshots: std::collections::BTreeSet<u64>,
}

impl History {
    /// A history with no snapshot yet; `know` is the robot's knowledge now.
    pub fn new(know: &Knowledge) -> Self {
        History {
            now: know.clone(),
            robots: vec![Vec::new(); know.robots.len()],
            tasks: vec![Vec::new(); know.tasks.len()],
            released_at: vec![None; know.tasks.len()],
            snapshots: Default::default(),
        }
    }

    /// Keeps `know` (the robot's knowledge right after its decision of event `event`) as the
    /// snapshot of `event`. Events must come in increasing order.
    pub fn record(&mut self, event: u64, know: &Knowledge) {
        debug_assert!(self.snapshots.last().is_none_or(|&l| l < event));
        for ((held, new), past) in self
            .now
            .robots
            .iter_mut()
            .zip(&know.robots)
            .zip(&mut self.robots)
        {
            if held.stamp != new.stamp {
                past.push((event, *held));
                *held = *new;
            }
        }
        for ((held, new), past) in self
            .now
            .tasks
            .iter_mut()
            .zip(&know.tasks)
            .zip(&mut self.tasks)
        {
            if held.stamp != new.stamp {
                past.push((event, *held));
                *held = *new;
            }
        }
        for ((held, &new), at) in self
            .now
            .released
            .iter_mut()
            .zip(&know.released)
            .zip(&mut self.released_at)
        {
            if new && !*held {
                *held = true;
                *at = Some(event);
            }
        }
        self.snapshots.insert(event);
    }

    /// Forgets the snapshots of events before `keep` and what only they needed: a record
    /// replaced at event v is the value of snapshot x only if v > x.
    pub fn forget_before(&mut self, keep: u64) {
        self.snapshots = self.snapshots.split_off(&keep);
        for past in &mut self.robots {
            past.retain(|(v, _)| *v > keep);
        }
        for past in &mut self.tasks {
            past.retain(|(v, _)| *v > keep);
        }
    }

    /// The snapshots kept, ascending.
    pub fn snapshots(&self) -> impl Iterator<Item = u64> + '_ {
        self.snapshots.iter().copied()
    }

    /// Records replaced after `event`, per slot, or the record held now.
    fn at<'a, R>(past: &'a [(u64, R)], now: &'a R, event: u64) -> &'a R {
        let i = past.partition_point(|(v, _)| *v <= event);
        past.get(i).map_or(now, |(_, r)| r)
    }

    fn check(&self, event: u64) -> Result<(), CallError> {
        if self.snapshots.contains(&event) {
            return Ok(());
        }
        let kept: Vec<String> = self.snapshots.iter().map(u64::to_string).collect();
        Err(CallError::Snapshot(event, kept.join(", ")))
    }

    /// The knowledge right after the decision of `event`.
    pub fn snapshot(&self, event: u64) -> Result<Knowledge, CallError> {
        self.check(event)?;
        Ok(Knowledge {
            robots: (self.now.robots.iter().zip(&self.robots))
                .map(|(now, past)| *Self::at(past, now, event))
                .collect(),
            tasks: (self.now.tasks.iter().zip(&self.tasks))
                .map(|(now, past)| *Self::at(past, now, event))
                .collect(),
            released: (self.now.released.iter().zip(&self.released_at))
                .map(|(&now, at)| now && at.is_none_or(|at| at <= event))
                .collect(),
        })
    }

    /// The records of the snapshot of `event` whose stamp's event is in `ranges` (ascending,
    /// disjoint, inclusive).
    pub fn delta(&self, event: u64, ranges: &[(u64, u64)]) -> Result<Delta, CallError> {
        self.check(event)?;
        if !ranges_ok(ranges) {
            return Err(CallError::Ranges(ranges.to_vec()));
        }
        let mut delta = Delta::default();
        for (k, (now, past)) in self.now.robots.iter().zip(&self.robots).enumerate() {
            let rec = Self::at(past, now, event);
            if in_ranges(ranges, rec.stamp.event) {
                delta.robots.push((k as u32, *rec));
            }
        }
        for (i, (now, past)) in self.now.tasks.iter().zip(&self.tasks).enumerate() {
            let rec = Self::at(past, now, event);
            if in_ranges(ranges, rec.stamp.event) {
                delta.tasks.push((i as u32 + 1, *rec));
            }
        }
        Ok(delta)
    }

    /// Records kept for past snapshots (memory, for tests and measurements).
    pub fn replaced(&self) -> usize {
        self.robots.iter().map(Vec::len).sum::<usize>()
            + self.tasks.iter().map(Vec::len).sum::<usize>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_common::env::{Env, Target};
    use mrta_common::geom::Point;
    use mrta_common::knowledge::Stamp;
    use mrta_common::preset::Preset;
    use mrta_common::rng::{StableRng, Stream};

    /// A robot's knowledge after a random fresh record (its own plan, or a task it observed).
    fn fresh(rng: &mut StableRng, know: &mut Knowledge, me: u32, event: u64, tasks: u64) {
        let t = event as f64 * 0.5;
        let stamp = Stamp::new(t, event);
        if rng.below(2) == 0 {
            know.offer_robot(
                me,
                RobotRecord {
                    target: Some(Target::Task(1 + rng.below(tasks) as u32)),
                    departure: t,
                    arrival: t + rng.unit(),
                    dest: Point::new(rng.unit(), rng.unit()),
                    range_after: rng.unit(),
                    payload: rng.below(6) as u32,
                    retired: false,
                    stamp,
                },
            );
        } else {
            know.offer_task(
                1 + rng.below(tasks) as u32,
                TaskRecord {
                    remaining: rng.below(10) as u32,
                    observed_at: t,
                    stamp,
                },
            );
        }
    }

    /// Robots make records and merge each other's whole knowledge at random; one of them keeps
    /// a history of its knowledge after each of its "decisions" and forgets old ones at random.
    /// Every kept snapshot equals the copy taken at the time; its delta for random event ranges
    /// holds exactly the copy's records stamped in them; with every event since a robot's
    /// newest stamp, merging it equals merging the whole copy.
    #[test]
    fn history_snapshots_and_deltas_equal_whole_knowledge_merges() {
        for seed in 0..20 {
            let env = Env::new(&Preset::Bigcam.generate(12, 5, seed));
            let m = env.robots as usize;
            let mut rng = StableRng::new(seed, Stream::Robot(99));
            let mut know = vec![Knowledge::initial(&env); m];
            let mut history = History::new(&know[0]);
            let mut copies = std::collections::BTreeMap::new();
            let (mut sent, mut whole) = (0usize, 0usize);
            for event in 0..300u64 {
                let a = rng.below(m as u64) as usize;
                match rng.below(4) {
                    0 => fresh(&mut rng, &mut know[a], a as u32, event, 12),
                    1 => {
                        let b = rng.below(m as u64) as usize;
                        let from = know[b].clone();
                        know[a].merge(&from);
                    }
                    2 => {
                        // Robot 0 decides: new records, then its snapshot.
                        fresh(&mut rng, &mut know[0], 0, event, 12);
                        history.record(event, &know[0]);
                        copies.insert(event, know[0].clone());
                    }
                    _ => {
                        if let Some(&first) = copies.keys().next() {
                            if rng.below(4) == 0 {
                                let keep = first + rng.below(event - first + 1);
                                history.forget_before(keep);
                                copies = copies.split_off(&keep);
                            }
                        }
                    }
                }
                assert!(history.snapshots().eq(copies.keys().copied()));
                for (&x, copy) in &copies {
                    assert_eq!(
                        &history.snapshot(x).expect("kept"),
                        copy,
                        "seed {seed} x {x}"
                    );
                    // Random ranges: exactly the copy's records stamped in them.
                    let lo = rng.below(x + 1);
                    let ranges = [(lo, lo + rng.below(3)), (lo + 5, lo + 5 + rng.below(9))];
                    let delta = history.delta(x, &ranges).expect("kept");
                    let mut expect = Delta::default();
                    for (k, r) in copy.robots.iter().enumerate() {
                        if in_ranges(&ranges, r.stamp.event) {
                            expect.robots.push((k as u32, *r));
                        }
                    }
                    for (i, t) in copy.tasks.iter().enumerate() {
                        if in_ranges(&ranges, t.stamp.event) {
                            expect.tasks.push((i as u32 + 1, *t));
                        }
                    }
                    assert_eq!(delta, expect, "seed {seed} x {x} {ranges:?}");
                    // Every event: merging equals the whole merge (initial records are
                    // everyone's); the records after robot b's newest stamp are a fraction.
                    let b = rng.below(m as u64) as usize;
                    let delta = history.delta(x, &[(0, x)]).expect("kept");
                    let mut merged = know[b].clone();
                    let mut full = know[b].clone();
                    delta.merge_into(&mut merged).expect("ids in range");
                    full.merge(copy);
                    assert_eq!(merged, full, "seed {seed}: delta merge == whole merge");
                    let newest = (know[b].robots.iter().map(|r| r.stamp.event))
                        .chain(know[b].tasks.iter().map(|t| t.stamp.event))
                        .max()
                        .unwrap_or(-1);
                    let since = (newest + 1) as u64;
                    let recent = history.delta(x, &[(since, x.max(since))]).expect("kept");
                    sent += recent.len();
                    whole += copy.robots.len() + copy.tasks.len();
                }
            }
            assert!(
                sent * 2 < whole,
                "recent records are a fraction: {sent} of {whole}"
            );
            assert!(history.delta(1_000, &[]).is_err(), "no such snapshot");
        }
    }

    #[test]
    fn a_call_with_bad_ranges_or_snapshot_is_refused() {
        let env = Env::new(&Preset::Bigcam.generate(3, 2, 1));
        let know = Knowledge::initial(&env);
        let mut history = History::new(&know);
        history.record(4, &know);
        for bad in [vec![(3, 2)], vec![(0, 2), (2, 5)], vec![(4, 6), (0, 1)]] {
            assert_eq!(history.delta(4, &bad), Err(CallError::Ranges(bad.clone())));
        }
        assert_eq!(history.delta(4, &[(0, 4)]), Ok(Delta::default()));
        let e = history.delta(3, &[]).expect_err("no snapshot 3");
        assert_eq!(e.to_string(), "no snapshot of event 3 is kept (kept: 4)");
        history.forget_before(5);
        assert!(history.snapshot(4).is_err());
        assert!(in_ranges(&[(2, 3), (7, 7)], 7));
        assert!(!in_ranges(&[(2, 3), (7, 7)], 5));
        assert!(
            !in_ranges(&[(0, 3)], -1),
            "the initial knowledge is everyone's"
        );
    }

    #[test]
    fn a_delta_with_a_stamp_no_real_record_has_is_refused() {
        let env = Env::new(&Preset::Bigcam.generate(3, 2, 1));
        let mut know = Knowledge::initial(&env);
        let mut rec = know.tasks[0];
        rec.stamp = Stamp::new(5.0, 3);
        know.offer_task(1, rec);
        let delta = |time, event| Delta {
            robots: vec![],
            tasks: vec![(
                1,
                TaskRecord {
                    remaining: 0,
                    observed_at: time,
                    stamp: Stamp { time, event },
                },
            )],
        };
        assert_eq!(delta(6.0, 4).check_stamps(&know, 9, 10.0), Ok(()));
        assert_eq!(
            delta(1.0, 2).check_stamps(&know, 9, 10.0),
            Ok(()),
            "older, in order"
        );
        for (time, event) in [
            (6.0, 9),
            (6.0, i64::MAX),
            (11.0, 4),
            (f64::NAN, 4),
            (6.0, -1),
        ] {
            assert!(
                matches!(
                    delta(time, event).check_stamps(&know, 9, 10.0),
                    Err(DeltaError::Late { .. })
                ),
                "({time}, {event})"
            );
        }
        // Later event, earlier time than the held (5.0, 3): out of order.
        assert!(matches!(
            delta(4.0, 4).check_stamps(&know, 9, 10.0),
            Err(DeltaError::Order { .. })
        ));
        assert!(matches!(
            delta(6.0, 2).check_stamps(&know, 9, 10.0),
            Err(DeltaError::Order { .. })
        ));
    }

    #[test]
    fn a_delta_naming_a_missing_robot_or_task_is_refused_untouched() {
        let env = Env::new(&Preset::Bigcam.generate(3, 2, 1));
        let mut know = Knowledge::initial(&env);
        let rec = know.robots[0];
        let task = know.tasks[0];
        let bad_robot = Delta {
            robots: vec![(2, rec)],
            tasks: vec![],
        };
        assert_eq!(
            bad_robot.merge_into(&mut know),
            Err(DeltaError::Robot { id: 2, count: 2 })
        );
        for id in [0, 4] {
            let bad_task = Delta {
                robots: vec![],
                tasks: vec![(id, task)],
            };
            assert_eq!(
                bad_task.merge_into(&mut know),
                Err(DeltaError::Task { id, count: 3 })
            );
        }
        assert_eq!(know, Knowledge::initial(&env));
    }
}
