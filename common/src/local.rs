//! The local engine: one process drives the world and every robot's decision logic, exactly per
//! SPEC, each robot seeing only its own knowledge. It is the reference the swarm must equal.

use crate::channel;
use crate::decision::Policy;
use crate::env::Env;
use crate::result::Decision;
pub use crate::result::Episode;
use crate::robot::RobotBrain;
use crate::world::{Action, Event, World};

/// Hooks for the imperative shell: the one place wall-clock time may enter is measuring how long
/// decisions take, and progress display. Both default to nothing.
pub trait Observer {
    /// Called right before a robot decides.
    fn decision_started(&mut self) {}
    /// Called right after it decided.
    fn decision_finished(&mut self) {}
    /// Called after every event.
    fn event_done(&mut self, _world: &World) {}
}

/// An observer that observes nothing.
pub struct Quiet;
impl Observer for Quiet {}

/// Two distinct elements of a slice, mutably.
fn pair_mut<T>(v: &mut [T], a: usize, b: usize) -> (&mut T, &mut T) {
    assert_ne!(a, b);
    if a < b {
        let (lo, hi) = v.split_at_mut(b);
        (&mut lo[a], &mut hi[0])
    } else {
        let (lo, hi) = v.split_at_mut(a);
        (&mut hi[0], &mut lo[b])
    }
}

/// The engine, steppable event by event (tests and benchmarks look inside between steps).
#[derive(Debug)]
pub struct LocalEngine<'e> {
    env: &'e Env,
    pub world: World,
    /// `brains[k]` is robot k. Their knowledge changes only through the engine (see `snap`).
    pub brains: Vec<RobotBrain>,
    pub decisions: Vec<Decision>,
    /// The robots in range of the current event's robot.
    in_range: Vec<usize>,
    /// How many of the world's released tasks every robot has been given.
    released: usize,
    /// How many of the world's failures every robot has been given.
    failed: usize,
    /// Which robots know the same, so that a merge that would change nothing is skipped. A
    /// snapshot is the deciding robot's knowledge at the end of an event (with the releases
    /// and failures since, which every robot receives alike); `snap[k]` names the one robot k
    /// knows exactly (between events every robot that has not failed does; during an event
    /// the decider knows its own and more), `u64::MAX` for a failed robot. A robot that knows
    /// exactly the snapshot another robot's knowledge contains adds nothing to it.
    snap: Vec<u64>,
    /// The next snapshot's name.
    next_snap: u64,
    /// The current event's decider: where its knowledge may differ from its snapshot.
    changed: Changed,
}

/// The record slots the deciding robot's knowledge may have changed in since the start of the
/// event (its arrival, the merges of step 1, its own plan): step 3 copies only those to a
/// robot that holds the decider's snapshot.
#[derive(Debug, Clone, Default)]
struct Changed {
    robots: Vec<u32>,
    tasks: Vec<u32>,
}

impl<'e> LocalEngine<'e> {
    pub fn new(env: &'e Env, brains: Vec<RobotBrain>) -> Self {
        assert_eq!(brains.len(), env.robots as usize, "one brain per robot");
        assert!(
            brains.iter().enumerate().all(|(k, b)| b.id as usize == k),
            "brains[k] is robot k"
        );
        LocalEngine {
            env,
            world: World::new(env),
            in_range: Vec::with_capacity(brains.len()),
            brains,
            decisions: Vec::new(),
            released: 0,
            failed: 0,
            // Every robot starts with the same knowledge: snapshot 0.
            snap: vec![0; env.robots as usize],
            next_snap: 1,
            changed: Changed::default(),
        }
    }

    /// Takes the next event up to the deciding robot's choice: the arrival, and step 1 of the
    /// SPEC 3 exchange (robots in range send what they know). `None` ends the episode.
    pub fn begin_event(&mut self) -> Option<Event> {
        let env = self.env;
        let next = self.world.next_event(env);
        self.take_releases();
        self.take_failures();
        let ev = next?;
        let r = ev.robot as usize;
        self.changed.robots.clear();
        self.changed.tasks.clear();
        self.brains[r].begin(env, &ev);
        // Its arrival may have added a record: the task's.
        if let Some(a) = ev.task_arrival {
            self.changed.tasks.push(a.task - 1);
        }
        debug_assert_eq!(
            self.brains[r].state, self.world.robots[r],
            "robot {r} knows its own state"
        );
        let here = self.brains[r].position(ev.time);
        let (brains, world) = (&self.brains, &self.world);
        channel::peers_in_range(
            env,
            r,
            brains.len(),
            here,
            |k| (!world.is_down(k)).then(|| brains[k].position(ev.time)),
            &mut self.in_range,
        );
        for &k in &self.in_range {
            let (me, peer) = pair_mut(&mut self.brains, r, k);
            if self.snap[k] == self.snap[r] {
                // k knows exactly a snapshot that r's knowledge contains.
                debug_assert!(me.know.covers(&peer.know), "robot {r} covers robot {k}");
                continue;
            }
            let changed = &mut self.changed;
            me.know
                .merge_noting(&peer.know, &mut changed.robots, &mut changed.tasks);
        }
        Some(ev)
    }

    /// Gives every robot the record of each task the world released since the last call
    /// (SPEC 7.2: a command centre's broadcast, whatever the comm range).
    fn take_releases(&mut self) {
        let released = self.world.released();
        if released.len() == self.released {
            return;
        }
        for &task in &released[self.released..] {
            for brain in &mut self.brains {
                brain.release(self.env, task);
            }
        }
        self.released = released.len();
    }

    /// Gives every other robot the failure record of each robot that failed since the last
    /// call (SPEC 7.3: a network-wide loss of liveliness, whatever the comm range).
    fn take_failures(&mut self) {
        let failures = self.world.failures();
        for f in &failures[self.failed..] {
            for brain in &mut self.brains {
                if brain.id != f.robot {
                    brain.know.fail(f.robot, f.at, f.time);
                }
            }
            // The only robot without that record: it knows no snapshot now. (It never takes
            // part in an event again.)
            self.snap[f.robot as usize] = u64::MAX;
        }
        self.failed = failures.len();
    }

    /// Finishes event `ev`: step 2 (the robot chooses), the world applies the choice, step 3
    /// (the robot sends what it knows, its new plan included, to the same robots).
    pub fn finish_event(&mut self, ev: &Event, observer: &mut dyn Observer) {
        let r = ev.robot as usize;
        observer.decision_started();
        let action = self.brains[r].decide(self.env, ev);
        observer.decision_finished();
        self.apply(ev, action, observer);
    }

    /// Finishes event `ev` as [`LocalEngine::finish_event`] does, with `action` chosen outside
    /// the robot's policy ([`RobotBrain::decide_as`]).
    pub fn finish_event_as(&mut self, ev: &Event, action: Action, observer: &mut dyn Observer) {
        self.brains[ev.robot as usize].decide_as(self.env, ev, action);
        self.apply(ev, action, observer);
    }

    /// The engine as it is now, every robot deciding from here on by `policy(k)`; its
    /// decision log starts empty.
    pub fn fork(&self, policy: &mut dyn FnMut(u32) -> Box<dyn Policy>) -> LocalEngine<'e> {
        LocalEngine {
            env: self.env,
            world: self.world.clone(),
            brains: self
                .brains
                .iter()
                .map(|b| b.fork(self.env, policy(b.id)))
                .collect(),
            decisions: Vec::new(),
            in_range: self.in_range.clone(),
            released: self.released,
            failed: self.failed,
            snap: self.snap.clone(),
            next_snap: self.next_snap,
            changed: self.changed.clone(),
        }
    }

    fn apply(&mut self, ev: &Event, action: Action, observer: &mut dyn Observer) {
        let r = ev.robot as usize;
        self.world.apply(self.env, ev.robot, action);
        // r's knowledge now is a new snapshot. Each robot in range gave r all it knew at the
        // start of the event and has not changed since, so after the merge it knows exactly
        // what r knows. One that holds exactly r's snapshot of the start of the event differs
        // from r only where r changed since: those records are copied.
        let base = self.snap[r];
        self.changed.robots.push(r as u32);
        let x = self.next_snap;
        self.next_snap += 1;
        self.snap[r] = x;
        for &k in &self.in_range {
            let (me, peer) = pair_mut(&mut self.brains, r, k);
            if self.snap[k] == base {
                let changed = &self.changed;
                peer.know
                    .copy_records(&me.know, &changed.robots, &changed.tasks);
            } else {
                peer.know.merge(&me.know);
            }
            debug_assert!(peer.know == me.know, "robot {k} knows what robot {r} knows");
            self.snap[k] = x;
        }
        self.decisions
            .push(Decision::new(ev.time, ev.robot, action));
        observer.event_done(&self.world);
    }

    /// One whole event; `false` once the episode has ended.
    pub fn step(&mut self, observer: &mut dyn Observer) -> bool {
        match self.begin_event() {
            Some(ev) => {
                self.finish_event(&ev, observer);
                true
            }
            None => false,
        }
    }

    /// Runs to the end of the episode.
    pub fn run(mut self, observer: &mut dyn Observer) -> (Episode, Vec<RobotBrain>) {
        while self.step(observer) {}
        (
            Episode {
                world: self.world,
                decisions: self.decisions,
            },
            self.brains,
        )
    }
}

/// Runs an episode to its end. `brains[k]` must be robot k.
pub fn run(env: &Env, brains: Vec<RobotBrain>, observer: &mut dyn Observer) -> Episode {
    LocalEngine::new(env, brains).run(observer).0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;
    use crate::scenario::FailureSpec;
    use crate::variant::release_online;

    /// The merges `begin_event` skips change nothing: after it, the deciding robot's knowledge
    /// covers every robot's in range (what merging them all would give), on episodes with
    /// unlimited and short ranges, tasks released online and robots failing; and after the
    /// event every robot in range knows exactly what the decider knows, also those that got
    /// only the records the decider changed. A skip taken on a stale snapshot fails the first
    /// check; a changed record left out of the copy, the second.
    #[test]
    fn skipped_merges_would_change_nothing() {
        let mut skipped = 0;
        for (preset, tasks, robots, seed) in [
            (Preset::Bigcam, 60, 8, 1),
            (Preset::Capamtd, 80, 10, 2),
            (Preset::Capamtd, 60, 12, 3),
        ] {
            let mut s = preset.generate(tasks, robots, seed);
            release_online(&mut s, 0.4, seed);
            s.failures = vec![
                FailureSpec {
                    robot: 1,
                    time: None,
                    event: Some(15),
                },
                FailureSpec {
                    robot: 3,
                    time: Some(120.0),
                    event: None,
                },
            ];
            let env = Env::new(&s);
            let mut engine = LocalEngine::new(&env, RobotBrain::experts(&env, seed));
            let mut events = 0;
            while let Some(ev) = engine.begin_event() {
                let r = ev.robot as usize;
                for &k in &engine.in_range {
                    assert!(
                        engine.brains[r].know.covers(&engine.brains[k].know),
                        "{preset} {tasks}x{robots}: event {events}, robot {r} lacks what robot \
                         {k} knows"
                    );
                    skipped += usize::from(engine.snap[k] == engine.snap[r]);
                }
                engine.finish_event(&ev, &mut Quiet);
                for &k in &engine.in_range {
                    assert_eq!(engine.brains[k].know, engine.brains[r].know);
                }
                events += 1;
            }
            assert!(events > 50, "{preset}: {events} events");
        }
        assert!(skipped > 100, "the skip was taken {skipped} times");
    }
}
