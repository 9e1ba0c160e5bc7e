//! One robot's side of the swarm protocol, as a state machine with no I/O: messages in,
//! messages out. The zenoh shell of the robot-node binary feeds it; the tests feed it directly.
//!
//! SPEC 3's exchange at event e of robot r, with the delivery of step 3 deferred: after event x
//! every robot that took part in it knows K_x, the decider's knowledge right after its
//! decision, but only the decider holds it (in its [`History`]). So at event e:
//! - the world's `Event` names the robots that hold knowledge of the robots in r's range (r
//!   included) that r lacks, and the world `Call`s each of them, naming the snapshot x and the
//!   events whose records r does not know of;
//! - each holder answers at once with a `Reply` to r: the records of its snapshot x stamped in
//!   those events;
//! - r begins the event (its arrival), merges the replies (some may come before its `Event`),
//!   decides, keeps its knowledge as the snapshot of e, and sends its `Choice`. The robots in
//!   range now know K_e; none of them is woken to be told.
//!
//! Every merge is a per-record "larger stamp wins", so the order in which replies arrive does
//! not matter, and r's knowledge when it decides is exactly the local engine's: the merge of
//! what every robot in range knew after all events before e.

use mrta_common::env::{Env, Target};
use mrta_common::geom::Point;
use mrta_common::measure::timed;
use mrta_common::robot::RobotBrain;
use mrta_common::scenario::TaskSpec;
use mrta_common::world::Event;

use crate::delta::{Delta, History};
use crate::wire::{Msg, NodeStats};

/// Where a message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    World,
    Robot(u32),
    /// Every robot (one put on the key that matches every robot's own: the world's `Release`).
    Robots,
}

/// A message to send.
#[derive(Debug, Clone, PartialEq)]
pub struct Out {
    pub to: Dest,
    pub msg: Msg,
}

/// This robot's event under way: waiting for the replies of the holders the world called.
#[derive(Debug)]
struct Own {
    event: Event,
    /// Holders called, ascending, each with its reply once it came.
    replies: Vec<(u32, Option<Delta>)>,
    /// What the world served for holders that failed (checked).
    rescued: Delta,
}

/// An `Event` message, checked, not begun yet.
#[derive(Debug)]
struct Start {
    event: Event,
    from: Vec<u32>,
    keep: u64,
    rescued: Delta,
}

/// A message this robot refuses (it is logged and dropped; the robot carries on).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("robot {robot} refuses a {kind}: {why}")]
pub struct Refused {
    pub robot: u32,
    pub kind: &'static str,
    pub why: String,
}

/// One robot of the swarm.
pub struct Node {
    env: Env,
    brain: RobotBrain,
    history: History,
    own: Option<Own>,
    /// Replies that came before their event: (event index, from, delta).
    early: Vec<(u64, u32, Delta)>,
    /// The last event index the world sent (events come in increasing order).
    last_index: Option<u64>,
    /// Release announcements taken (SPEC 7.2).
    released: u32,
    /// Failure announcements taken (SPEC 7.3).
    failed: u32,
    /// Set when the world announced this robot's own failure: it must crash at once.
    crashed: bool,
    /// This robot's event, when it came before some release or failure announcement it
    /// counts; started once they are all in.
    held: Option<Start>,
    stop: Option<Option<String>>,
    pub stats: NodeStats,
}

impl std::fmt::Debug for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Node")
            .field("robot", &self.brain.id)
            .field("waiting_for", &self.waiting_for())
            .finish_non_exhaustive()
    }
}

impl Node {
    /// `brain` built exactly as the local engine builds it.
    pub fn new(env: Env, brain: RobotBrain) -> Self {
        let history = History::new(&brain.know);
        Node {
            env,
            brain,
            history,
            own: None,
            early: Vec::new(),
            last_index: None,
            released: 0,
            failed: 0,
            crashed: false,
            held: None,
            stop: None,
            stats: NodeStats::default(),
        }
    }

    pub fn id(&self) -> u32 {
        self.brain.id
    }

    /// Whether the world announced this robot's own failure (SPEC 7.3): the process must crash
    /// at once, without a goodbye; the node takes no message any more.
    pub fn crashed(&self) -> bool {
        self.crashed
    }

    pub fn brain(&self) -> &RobotBrain {
        &self.brain
    }

    /// This robot's knowledge after each of its decisions still wanted.
    pub fn history(&self) -> &History {
        &self.history
    }

    /// `Some(error)` once the world said Stop (`error` set when the run failed).
    pub fn stopped(&self) -> Option<&Option<String>> {
        self.stop.as_ref()
    }

    fn refuse(&self, kind: &'static str, why: impl Into<String>) -> Refused {
        Refused {
            robot: self.brain.id,
            kind,
            why: why.into(),
        }
    }

    fn check_peer(&self, kind: &'static str, k: u32) -> Result<(), Refused> {
        if k == self.brain.id || k >= self.env.robots {
            return Err(self.refuse(kind, format!("robot {k} is not a peer")));
        }
        Ok(())
    }

    /// Takes one message; what it makes possible is appended to `out`. A refused message
    /// changes nothing.
    pub fn handle(&mut self, msg: Msg, out: &mut Vec<Out>) -> Result<(), Refused> {
        let kind = msg.kind();
        if self.crashed {
            return Err(self.refuse(kind, "this robot has failed"));
        }
        match msg {
            Msg::Event {
                event,
                from,
                keep,
                rescued,
            } => self.event(
                kind,
                Start {
                    event,
                    from,
                    keep,
                    rescued,
                },
                out,
            )?,
            Msg::Call {
                index,
                robot,
                snapshot,
                events,
            } => {
                self.check_peer(kind, robot)?;
                let delta = self
                    .history
                    .delta(snapshot, &events)
                    .map_err(|e| self.refuse(kind, e.to_string()))?;
                out.push(Out {
                    to: Dest::Robot(robot),
                    msg: Msg::Reply {
                        index,
                        from: self.brain.id,
                        delta,
                    },
                });
            }
            Msg::Reply { index, from, delta } => {
                self.incoming(kind, index, from, delta, false, out)?
            }
            Msg::Rescue { index, from, delta } => {
                self.incoming(kind, index, from, delta, true, out)?
            }
            Msg::Release {
                task,
                time,
                x,
                y,
                demand,
                deadline,
            } => {
                let spec = TaskSpec {
                    x,
                    y,
                    demand,
                    deadline,
                    release: time,
                };
                self.release(kind, task, &spec, out)?
            }
            Msg::Fail { robot, time, x, y } => {
                self.fail(kind, robot, time, Point::new(x, y), out)?
            }
            Msg::Stop { error } => self.stop = Some(error),
            Msg::Choice { .. } | Msg::Bye { .. } | Msg::Hello { .. } => {
                return Err(self.refuse(kind, "it is for the world"));
            }
        }
        Ok(())
    }

    /// A reply for an event of this robot: from the holder (`Reply`), or the world's answer for
    /// a holder that failed (`Rescue`; one that finds the holder's own reply taken changes
    /// nothing).
    fn incoming(
        &mut self,
        kind: &'static str,
        index: u64,
        from: u32,
        delta: Delta,
        rescue: bool,
        out: &mut Vec<Out>,
    ) -> Result<(), Refused> {
        self.check_peer(kind, from)?;
        delta
            .check(&self.brain.know)
            .map_err(|e| self.refuse(kind, e.to_string()))?;
        if rescue {
            // The holder's own reply may have come first, and the event may even be over.
            let taken = match &self.own {
                Some(own) if own.event.index == index => {
                    own.replies.iter().any(|(h, d)| *h == from && d.is_some())
                }
                _ if self.last_index.is_some_and(|last| index <= last) => true,
                _ => self.early.iter().any(|(e, f, _)| (*e, *f) == (index, from)),
            };
            if taken {
                return Ok(());
            }
        }
        match &self.own {
            Some(own) if own.event.index == index => self.reply(kind, from, delta, out)?,
            _ if self.last_index.is_none_or(|last| index > last) => {
                // Its event is still on the way: the call took a shorter path.
                if self.early.iter().any(|(e, f, _)| (*e, *f) == (index, from)) {
                    return Err(self.refuse(kind, format!("a second reply from robot {from}")));
                }
                if self.early.len() >= self.env.robots as usize {
                    return Err(self.refuse(kind, "too many replies before their event"));
                }
                self.early.push((index, from, delta));
            }
            _ => return Err(self.refuse(kind, format!("event {index} is over"))),
        }
        Ok(())
    }

    /// A reply for the event under way.
    fn reply(
        &mut self,
        kind: &'static str,
        from: u32,
        delta: Delta,
        out: &mut Vec<Out>,
    ) -> Result<(), Refused> {
        // Why it does not fit, if it does not; otherwise its place among the holders.
        let fit = match &self.own {
            None => Err("no event is under way".to_string()),
            Some(own) => match own.replies.binary_search_by_key(&from, |(h, _)| *h) {
                Err(_) => Err(format!("robot {from} was not called")),
                Ok(at) if own.replies[at].1.is_some() => {
                    Err(format!("a second reply from robot {from}"))
                }
                Ok(at) => delta
                    .check_stamps(&self.brain.know, own.event.index, own.event.time)
                    .map(|()| at)
                    .map_err(|e| e.to_string()),
            },
        };
        let at = fit.map_err(|why| self.refuse(kind, why))?;
        let Some(own) = self.own.as_mut() else {
            return Ok(());
        };
        own.replies[at].1 = Some(delta);
        if own.replies.iter().all(|(_, d)| d.is_some()) {
            self.decide(out);
        }
        Ok(())
    }

    /// The world's announcement of a task's release (SPEC 7.2): the task's first record. A
    /// task the scenario does not release at that time, or one released already, is refused.
    fn release(
        &mut self,
        kind: &'static str,
        task: u32,
        spec: &TaskSpec,
        out: &mut Vec<Out>,
    ) -> Result<(), Refused> {
        if let Err(e) = self.env.announce(task, spec) {
            return Err(self.refuse(kind, e.to_string()));
        }
        if !self.brain.release(&self.env, task) {
            return Err(self.refuse(kind, format!("task {task} is released already")));
        }
        self.released += 1;
        self.resume(out);
        Ok(())
    }

    /// The world's announcement of a robot's failure (SPEC 7.3): its record becomes the
    /// failure record here; this robot's own failure means it crashes.
    fn fail(
        &mut self,
        kind: &'static str,
        robot: u32,
        time: f64,
        at: Point,
        out: &mut Vec<Out>,
    ) -> Result<(), Refused> {
        if robot == self.brain.id {
            self.crashed = true;
            return Ok(());
        }
        self.check_peer(kind, robot)?;
        // A failure record (stamp event +inf) is written only by an announcement.
        if self.brain.know.robots[robot as usize].stamp.event == i64::MAX {
            return Err(self.refuse(kind, format!("robot {robot} has failed already")));
        }
        if !(time.is_finite() && time >= 0.0 && at.x.is_finite() && at.y.is_finite()) {
            return Err(self.refuse(kind, format!("a failure at t = {time} at {at:?}")));
        }
        self.brain.know.fail(robot, at, time);
        self.failed += 1;
        self.resume(out);
        Ok(())
    }

    /// Starts the held event once every announcement it counts is in.
    fn resume(&mut self, out: &mut Vec<Out>) {
        let ready = self
            .held
            .as_ref()
            .is_some_and(|h| h.event.released == self.released && h.event.failed == self.failed);
        if ready {
            if let Some(start) = self.held.take() {
                self.start(start, out);
            }
        }
    }

    /// This robot's decision event: begin it, then wait for the replies, or decide at once.
    /// An event that counts releases this robot was not told of yet waits for them.
    fn event(
        &mut self,
        kind: &'static str,
        start: Start,
        out: &mut Vec<Out>,
    ) -> Result<(), Refused> {
        let Start {
            event,
            ref from,
            keep,
            ref rescued,
        } = start;
        if event.robot != self.brain.id {
            return Err(self.refuse(kind, format!("it is robot {}'s", event.robot)));
        }
        if let Some(own) = &self.own {
            return Err(self.refuse(kind, format!("event {} is under way", own.event.index)));
        }
        if let Some(held) = &self.held {
            return Err(self.refuse(kind, format!("event {} is waiting", held.event.index)));
        }
        if event.failed < self.failed || event.failed >= self.env.robots {
            return Err(self.refuse(
                kind,
                format!(
                    "it counts {} failures, {} were announced, of {} robots",
                    event.failed, self.failed, self.env.robots
                ),
            ));
        }
        if event.released < self.released {
            return Err(self.refuse(
                kind,
                format!(
                    "it counts {} releases, {} were announced",
                    event.released, self.released
                ),
            ));
        }
        if event.released as usize > self.env.releases.len() {
            return Err(self.refuse(
                kind,
                format!(
                    "it counts {} releases, the scenario has {}",
                    event.released,
                    self.env.releases.len()
                ),
            ));
        }
        if self.last_index.is_some_and(|last| event.index <= last) {
            return Err(self.refuse(
                kind,
                format!(
                    "event {} is not after event {:?}",
                    event.index, self.last_index
                ),
            ));
        }
        if !from.windows(2).all(|w| w[0] < w[1]) {
            return Err(self.refuse(kind, "holders are not ascending"));
        }
        for &h in from {
            self.check_peer(kind, h)?;
        }
        rescued
            .check(&self.brain.know)
            .and_then(|()| rescued.check_stamps(&self.brain.know, event.index, event.time))
            .map_err(|e| self.refuse(kind, format!("rescued records: {e}")))?;
        if keep > event.index {
            return Err(self.refuse(kind, format!("keep {keep} is after this event")));
        }
        if let Some(a) = event.task_arrival {
            let going = self.brain.state.target;
            if going != Some(Target::Task(a.task)) {
                return Err(self.refuse(
                    kind,
                    format!("an arrival at task {} while going to {going:?}", a.task),
                ));
            }
        }
        if event.released > self.released || event.failed > self.failed {
            self.held = Some(start);
        } else {
            self.start(start, out);
        }
        Ok(())
    }

    /// Begins this robot's event (checked, every release and failure it counts taken).
    fn start(&mut self, start: Start, out: &mut Vec<Out>) {
        let Start {
            event,
            from,
            keep,
            rescued,
        } = start;
        let kind = "Event";
        self.last_index = Some(event.index);
        self.history.forget_before(keep);
        self.brain.begin(&self.env, &event);
        let index = event.index;
        self.own = Some(Own {
            event,
            replies: from.into_iter().map(|h| (h, None)).collect(),
            rescued,
        });
        // Replies that came first: this event's are taken, earlier ones were strays.
        let early = std::mem::take(&mut self.early);
        for (e, f, delta) in early {
            if e == index {
                // One from a robot that was not called is a stray: dropped.
                let _ = self.reply(kind, f, delta, out);
            } else if e > index {
                self.early.push((e, f, delta));
            }
        }
        if self.own.as_ref().is_some_and(|o| o.replies.is_empty()) {
            self.decide(out);
        }
    }

    /// Merges the replies, decides, keeps the snapshot, sends the choice.
    fn decide(&mut self, out: &mut Vec<Out>) {
        let Some(own) = self.own.take() else {
            return;
        };
        for (_, delta) in &own.replies {
            // Each passed `Delta::check` when it came in, so merging cannot fail.
            if let Some(d) = delta {
                let _ = d.merge_into(&mut self.brain.know);
            }
        }
        let _ = own.rescued.merge_into(&mut self.brain.know);
        let event = own.event;
        let before = self.brain.policy_fallbacks();
        let (action, seconds) = timed(|| self.brain.decide(&self.env, &event));
        let fallback = self.brain.policy_fallbacks() > before;
        self.stats.decisions += 1;
        self.history.record(event.index, &self.brain.know);
        out.push(Out {
            to: Dest::World,
            msg: Msg::Choice {
                index: event.index,
                robot: self.brain.id,
                action,
                seconds,
                fallback,
            },
        });
    }

    /// What this robot is blocked on, if it has work it cannot do yet.
    pub fn waiting_for(&self) -> Option<String> {
        if let Some(held) = &self.held {
            return Some(format!(
                "release announcements for event {} ({} of {}), failure announcements ({} of {})",
                held.event.index,
                self.released,
                held.event.released,
                self.failed,
                held.event.failed
            ));
        }
        let own = self.own.as_ref()?;
        let missing: Vec<String> = own
            .replies
            .iter()
            .filter(|(_, d)| d.is_none())
            .map(|(h, _)| h.to_string())
            .collect();
        Some(format!(
            "replies of event {} from robots {}",
            own.event.index,
            missing.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use mrta_common::decision::BuiltinPolicy;
    use mrta_common::preset::Preset;
    use mrta_common::world::Action;

    use super::*;

    fn node(robot: u32) -> Node {
        let env = Env::new(&Preset::Bigcam.generate(5, 3, 1));
        let brain = RobotBrain::new(&env, robot, BuiltinPolicy::Expert.instantiate(1, robot));
        Node::new(env, brain)
    }

    fn event(index: u64, robot: u32) -> Event {
        Event {
            index,
            time: 0.0,
            robot,
            task_arrival: None,
            wait_until: None,
            released: 0,
            release_pending: false,
            failed: 0,
        }
    }

    fn own_event(index: u64, robot: u32, from: Vec<u32>) -> Msg {
        Msg::Event {
            event: event(index, robot),
            from,
            keep: 0,
            rescued: Delta::default(),
        }
    }

    fn call(index: u64, robot: u32, snapshot: u64, events: Vec<(u64, u64)>) -> Msg {
        Msg::Call {
            index,
            robot,
            snapshot,
            events,
        }
    }

    /// Robot 1 decides event 0 with nobody to hear from; robot 0, at event 1, waits for the
    /// reply of robot 1, which the world called for its snapshot of event 0, and then decides
    /// knowing robot 1's plan. The reply may come before or after the event.
    #[test]
    fn a_decider_merges_the_reply_of_every_holder_called_before_deciding() {
        for reply_first in [false, true] {
            let (mut n0, mut n1) = (node(0), node(1));
            let mut out = Vec::new();
            n1.handle(own_event(0, 1, vec![]), &mut out)
                .expect("event 0");
            let [Out {
                to: Dest::World,
                msg: Msg::Choice { index: 0, .. },
            }] = out.as_slice()
            else {
                panic!("robot 1 decides at once: {out:?}");
            };
            let plan = n1.brain().know.robots[1];
            assert_eq!(plan.stamp.event, 0, "robot 1's new plan");
            assert!(n1.history().snapshots().eq([0]));
            out.clear();

            n1.handle(call(1, 0, 0, vec![(0, 0)]), &mut out)
                .expect("call");
            let [Out {
                to: Dest::Robot(0),
                msg:
                    reply @ Msg::Reply {
                        index: 1,
                        from: 1,
                        delta,
                    },
            }] = out.as_slice()
            else {
                panic!("a reply to robot 0: {out:?}");
            };
            assert_eq!(delta.robots, vec![(1, plan)], "the records of event 0");
            assert!(delta.tasks.is_empty());
            let reply = reply.clone();
            out.clear();
            if reply_first {
                n0.handle(reply.clone(), &mut out).expect("early reply");
                assert!(out.is_empty());
                n0.handle(own_event(1, 0, vec![1]), &mut out)
                    .expect("event 1");
            } else {
                n0.handle(own_event(1, 0, vec![1]), &mut out)
                    .expect("event 1");
                assert!(out.is_empty(), "waits for robot 1");
                let waiting = n0.waiting_for().expect("blocked");
                assert!(waiting.contains("event 1 from robots 1"), "{waiting}");
                n0.handle(reply.clone(), &mut out).expect("reply");
            }
            assert!(matches!(
                out.as_slice(),
                [Out {
                    to: Dest::World,
                    msg: Msg::Choice {
                        index: 1,
                        robot: 0,
                        ..
                    }
                }]
            ));
            assert_eq!(n0.brain().know.robots[1], plan);
            assert!(n0.waiting_for().is_none());
            assert!(n0.handle(reply, &mut out).is_err(), "the event is over");
        }
    }

    /// SPEC 7.2: an event that counts a release this robot was not told of waits for the
    /// world's announcement; announcements that do not fit the scenario are refused.
    #[test]
    fn an_event_waits_for_the_release_announcements_it_counts() {
        let mut s = Preset::Bigcam.generate(5, 3, 1);
        s.tasks[1].release = 10.0;
        s.validate().expect("valid");
        // The robot runs on the robots' copy: task 2's facts come only with its announcement.
        let env = Env::new(&s.robots_copy());
        assert_eq!(env.withheld, [2]);
        assert!(env.task(2).pos.x.is_nan());
        let brain = RobotBrain::new(&env, 1, BuiltinPolicy::Expert.instantiate(1, 1));
        let mut n = Node::new(env, brain);
        let mut out = Vec::new();
        let t = s.tasks[1].clone();
        let release = |task, time| Msg::Release {
            task,
            time,
            x: t.x,
            y: t.y,
            demand: t.demand,
            deadline: t.deadline,
        };
        let mut ev = event(0, 1);
        ev.time = 12.0;
        ev.released = 1;
        let msg = Msg::Event {
            event: ev,
            from: vec![],
            keep: 0,
            rescued: Delta::default(),
        };
        n.handle(msg.clone(), &mut out).expect("held");
        assert!(out.is_empty(), "waits for the announcement");
        let waiting = n.waiting_for().expect("blocked");
        assert!(
            waiting.contains("release announcements for event 0 (0 of 1)"),
            "{waiting}"
        );
        assert!(n.handle(msg, &mut out).is_err(), "one event at a time");
        assert!(!n.brain().know.released[1]);
        assert!(
            n.handle(release(3, 10.0), &mut out).is_err(),
            "task 3 has no release"
        );
        assert!(n.handle(release(9, 10.0), &mut out).is_err(), "no task 9");
        assert!(n.handle(release(0, 10.0), &mut out).is_err(), "no task 0");
        let late = Msg::Release {
            task: 2,
            time: t.deadline + 1.0,
            x: t.x,
            y: t.y,
            demand: t.demand,
            deadline: t.deadline,
        };
        assert!(
            n.handle(late, &mut out).is_err(),
            "released after its deadline"
        );
        let empty = Msg::Release {
            task: 2,
            time: 10.0,
            x: t.x,
            y: t.y,
            demand: 0,
            deadline: t.deadline,
        };
        assert!(n.handle(empty, &mut out).is_err(), "demand 0");
        assert!(out.is_empty());
        assert!(!n.brain().know.released[1]);
        n.handle(release(2, 10.0), &mut out)
            .expect("the announcement");
        assert!(n.brain().know.released[1]);
        assert_eq!(
            n.env.task(2).pos,
            t.pos(),
            "the facts are the announcement's"
        );
        assert_eq!(n.brain().know.tasks[1].remaining, t.demand);
        assert_eq!(n.brain().know.tasks[1].stamp.time, 10.0);
        assert!(
            matches!(
                out.as_slice(),
                [Out {
                    to: Dest::World,
                    msg: Msg::Choice { index: 0, .. }
                }]
            ),
            "then it decides: {out:?}"
        );
        assert!(n.handle(release(2, 10.0), &mut out).is_err(), "a replay");
        let mut stale = event(1, 1);
        stale.released = 0;
        let stale = Msg::Event {
            event: stale,
            from: vec![],
            keep: 0,
            rescued: Delta::default(),
        };
        assert!(
            n.handle(stale, &mut out).is_err(),
            "counts fewer than announced"
        );
        let mut over = event(1, 1);
        over.released = 2;
        let over = Msg::Event {
            event: over,
            from: vec![],
            keep: 0,
            rescued: Delta::default(),
        };
        assert!(
            n.handle(over, &mut out).is_err(),
            "more than the scenario has"
        );

        // A robot-node given the full scenario checks the announcement against it.
        let env = Env::new(&s);
        let brain = RobotBrain::new(&env, 1, BuiltinPolicy::Expert.instantiate(1, 1));
        let mut n = Node::new(env, brain);
        let e = n
            .handle(release(2, 10.5), &mut out)
            .expect_err("not at that time");
        assert!(e.why.contains("release 10"), "{e}");
        n.handle(release(2, 10.0), &mut out)
            .expect("as the file says");
    }

    #[test]
    fn messages_that_do_not_fit_are_refused_and_change_nothing() {
        let mut n = node(1);
        let mut out = Vec::new();
        assert!(
            n.handle(call(5, 1, 0, vec![]), &mut out).is_err(),
            "for itself"
        );
        assert!(
            n.handle(call(5, 7, 0, vec![]), &mut out).is_err(),
            "no robot 7"
        );
        assert!(
            n.handle(call(5, 0, 0, vec![]), &mut out).is_err(),
            "no snapshot yet"
        );
        assert!(
            n.handle(own_event(3, 0, vec![]), &mut out).is_err(),
            "robot 0's"
        );
        assert!(
            n.handle(own_event(3, 1, vec![1]), &mut out).is_err(),
            "from itself"
        );
        assert!(
            n.handle(own_event(3, 1, vec![2, 0]), &mut out).is_err(),
            "holders not ascending"
        );
        let reply = |index, from| Msg::Reply {
            index,
            from,
            delta: Delta::default(),
        };
        let mut arrival = event(3, 1);
        arrival.task_arrival = Some(mrta_common::world::TaskArrival {
            task: 2,
            delivered: 1,
            remaining: 0,
        });
        let arrival = Msg::Event {
            event: arrival,
            from: vec![],
            keep: 0,
            rescued: Delta::default(),
        };
        assert!(
            n.handle(arrival, &mut out).is_err(),
            "it is not going to task 2"
        );
        assert!(out.is_empty());

        n.handle(own_event(3, 1, vec![0]), &mut out)
            .expect("event 3");
        assert!(out.is_empty(), "waits for robot 0");
        assert!(
            n.handle(own_event(4, 1, vec![]), &mut out).is_err(),
            "3 under way"
        );
        assert!(
            n.handle(reply(3, 2), &mut out).is_err(),
            "robot 2 was not called"
        );
        assert!(n.handle(reply(2, 0), &mut out).is_err(), "event 2 is over");
        let mut forged = n.brain().know.tasks[0];
        forged.stamp = mrta_common::knowledge::Stamp::new(0.0, 3);
        let forged = Msg::Reply {
            index: 3,
            from: 0,
            delta: Delta {
                robots: vec![],
                tasks: vec![(1, forged)],
            },
        };
        assert!(
            n.handle(forged, &mut out).is_err(),
            "a record of event 3 itself"
        );
        assert!(out.is_empty() && n.waiting_for().is_some());
        n.handle(reply(3, 0), &mut out).expect("the reply");
        assert_eq!(out.len(), 1, "the choice");
        assert!(n.handle(reply(3, 0), &mut out).is_err(), "event 3 is over");
        assert!(n.history().snapshots().eq([3]));
        // Its snapshot is served; ranges that are not ascending are not.
        out.clear();
        n.handle(call(5, 0, 3, vec![(0, 3)]), &mut out)
            .expect("call");
        assert!(n
            .handle(call(5, 0, 3, vec![(2, 3), (0, 1)]), &mut out)
            .is_err());
        assert!(
            n.handle(own_event(2, 1, vec![]), &mut out).is_err(),
            "backwards"
        );
        let stray = Msg::Choice {
            index: 3,
            robot: 1,
            action: Action::Depot,
            seconds: 0.0,
            fallback: false,
        };
        assert!(
            n.handle(stray, &mut out).is_err(),
            "choices are the world's"
        );
        assert_eq!(out.len(), 1, "only the reply to the call");
        // Early replies are bounded.
        for k in 0..2 {
            n.handle(reply(9, [0, 2][k]), &mut out).expect("early");
        }
        assert!(n.handle(reply(9, 0), &mut out).is_err(), "a second one");
        n.handle(reply(10, 0), &mut out).expect("early");
        assert!(
            n.handle(reply(11, 0), &mut out).is_err(),
            "more than robots"
        );
        assert!(n.stopped().is_none());
    }
}
