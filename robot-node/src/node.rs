//! One robot's side of the swarm protocol, as a state machine with no I/O: messages in,
//! messages out. The zenoh shell in `lib.rs` feeds it; the tests feed it directly.
//!
//! SPEC 3's exchange at event e of robot r, with the delivery of step 3 deferred: after event x
//! every robot that took part in it knows K_x, the decider's knowledge right after its
//! decision, but only the decider holds it (in its [`History`]). So at event e:
//! - the world's `Event` names, for the robots in r's range (r included), whose knowledge r
//!   does not hold yet: pairs (holder h, event x), h the decider of x;
//! - r begins the event (its arrival), sends each holder a `Pull` with the digest of its own
//!   knowledge, and each holder answers at once with a `Reply`: the records of its snapshot x
//!   newer than the digest;
//! - r merges the replies, decides, keeps its knowledge as the snapshot of e, and sends its
//!   `Choice`. The robots in range now know K_e; none of them is woken to be told.
//!
//! Every merge is a per-record "larger stamp wins", so the order in which replies arrive does
//! not matter, and r's knowledge when it decides is exactly the local engine's: the merge of
//! what every robot in range knew after all events before e.

use std::time::Instant;

use mrta_common::delta::{self, Delta, History};
use mrta_common::env::Env;
use mrta_common::robot::RobotBrain;
use mrta_common::wire::{Msg, NodeStats};
use mrta_common::world::Event;

/// Where a message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    World,
    Robot(u32),
}

/// A message to send.
#[derive(Debug, Clone, PartialEq)]
pub struct Out {
    pub to: Dest,
    pub msg: Msg,
}

/// This robot's event under way: waiting for the replies of the holders it pulled from.
#[derive(Debug)]
struct Own {
    event: Event,
    /// Holders pulled from, ascending, each with its reply once it came.
    replies: Vec<(u32, Option<Delta>)>,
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
    /// The last event index the world sent (events come in increasing order).
    last_index: Option<u64>,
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
            last_index: None,
            stop: None,
            stats: NodeStats::default(),
        }
    }

    pub fn id(&self) -> u32 {
        self.brain.id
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
        match msg {
            Msg::Event { event, fetch, keep } => self.event(kind, event, fetch, keep, out)?,
            Msg::Pull {
                index,
                from,
                snapshot,
                digest,
            } => {
                self.check_peer(kind, from)?;
                let delta = self
                    .history
                    .delta(snapshot, &digest)
                    .map_err(|e| self.refuse(kind, e.to_string()))?;
                out.push(Out {
                    to: Dest::Robot(from),
                    msg: Msg::Reply {
                        index,
                        from: self.brain.id,
                        delta,
                    },
                });
            }
            Msg::Reply { index, from, delta } => {
                delta
                    .check(&self.brain.know)
                    .map_err(|e| self.refuse(kind, e.to_string()))?;
                let Some(own) = self.own.as_mut().filter(|o| o.event.index == index) else {
                    return Err(self.refuse(kind, format!("no pull of event {index} is open")));
                };
                let Ok(at) = own.replies.binary_search_by_key(&from, |(h, _)| *h) else {
                    return Err(self.refuse(kind, format!("robot {from} was not pulled from")));
                };
                if own.replies[at].1.is_some() {
                    return Err(self.refuse(kind, format!("a second reply from robot {from}")));
                }
                own.replies[at].1 = Some(delta);
                if own.replies.iter().all(|(_, d)| d.is_some()) {
                    self.decide(out);
                }
            }
            Msg::Stop { error } => self.stop = Some(error),
            Msg::Choice { .. } | Msg::Bye { .. } => {
                return Err(self.refuse(kind, "it is for the world"));
            }
        }
        Ok(())
    }

    /// This robot's decision event: begin it, then pull what it lacks, or decide at once.
    fn event(
        &mut self,
        kind: &'static str,
        event: Event,
        fetch: Vec<(u32, u64)>,
        keep: u64,
        out: &mut Vec<Out>,
    ) -> Result<(), Refused> {
        if event.robot != self.brain.id {
            return Err(self.refuse(kind, format!("it is robot {}'s", event.robot)));
        }
        if let Some(own) = &self.own {
            return Err(self.refuse(kind, format!("event {} is under way", own.event.index)));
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
        if !fetch.windows(2).all(|w| w[0].0 < w[1].0) {
            return Err(self.refuse(kind, "holders are not ascending"));
        }
        for &(h, x) in &fetch {
            self.check_peer(kind, h)?;
            if x >= event.index {
                return Err(self.refuse(kind, format!("event {x} is not before this one")));
            }
        }
        if keep > event.index {
            return Err(self.refuse(kind, format!("keep {keep} is after this event")));
        }
        self.last_index = Some(event.index);
        self.history.forget_before(keep);
        self.brain.begin(&self.env, &event);
        let digest = delta::digest(&self.brain.know);
        for &(h, snapshot) in &fetch {
            out.push(Out {
                to: Dest::Robot(h),
                msg: Msg::Pull {
                    index: event.index,
                    from: self.brain.id,
                    snapshot,
                    digest: digest.clone(),
                },
            });
        }
        self.own = Some(Own {
            event,
            replies: fetch.into_iter().map(|(h, _)| (h, None)).collect(),
        });
        if fetch_done(self.own.as_ref()) {
            self.decide(out);
        }
        Ok(())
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
        let event = own.event;
        let started = Instant::now();
        let action = self.brain.decide(&self.env, &event);
        self.stats
            .decide_seconds
            .push(started.elapsed().as_secs_f64());
        self.stats.decisions += 1;
        self.history.record(event.index, &self.brain.know);
        out.push(Out {
            to: Dest::World,
            msg: Msg::Choice {
                index: event.index,
                robot: self.brain.id,
                action,
            },
        });
    }

    /// What this robot is blocked on, if it has work it cannot do yet.
    pub fn waiting_for(&self) -> Option<String> {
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

fn fetch_done(own: Option<&Own>) -> bool {
    own.is_some_and(|o| o.replies.iter().all(|(_, d)| d.is_some()))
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
        }
    }

    fn own_event(index: u64, robot: u32, fetch: Vec<(u32, u64)>) -> Msg {
        Msg::Event {
            event: event(index, robot),
            fetch,
            keep: 0,
        }
    }

    /// Robot 1 decides event 0 with nothing to fetch; robot 0, at event 1, pulls robot 1's
    /// snapshot of event 0, waits for the reply, and then decides knowing robot 1's plan.
    #[test]
    fn a_decider_pulls_each_snapshot_it_lacks_before_deciding() {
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

        n0.handle(own_event(1, 0, vec![(1, 0)]), &mut out)
            .expect("event 1");
        let [Out {
            to: Dest::Robot(1),
            msg: pull @ Msg::Pull { snapshot: 0, .. },
        }] = out.as_slice()
        else {
            panic!("a pull to robot 1: {out:?}");
        };
        let pull = pull.clone();
        out.clear();
        let waiting = n0.waiting_for().expect("blocked");
        assert!(waiting.contains("event 1 from robots 1"), "{waiting}");

        n1.handle(pull, &mut out).expect("pull");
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
        assert_eq!(delta.robots, vec![(1, plan)], "only what robot 0 lacks");
        assert!(delta.tasks.is_empty());
        let reply = reply.clone();
        out.clear();
        n0.handle(reply.clone(), &mut out).expect("reply");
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

    #[test]
    fn messages_that_do_not_fit_are_refused_and_change_nothing() {
        let mut n = node(1);
        let mut out = Vec::new();
        let pull = |from, snapshot, slots| Msg::Pull {
            index: 5,
            from,
            snapshot,
            digest: vec![-1; slots],
        };
        assert!(
            n.handle(pull(1, 0, 8), &mut out).is_err(),
            "not from itself"
        );
        assert!(n.handle(pull(7, 0, 8), &mut out).is_err(), "no robot 7");
        assert!(
            n.handle(pull(0, 0, 8), &mut out).is_err(),
            "no snapshot yet"
        );
        assert!(
            n.handle(own_event(3, 0, vec![]), &mut out).is_err(),
            "robot 0's"
        );
        assert!(
            n.handle(own_event(3, 1, vec![(1, 0)]), &mut out).is_err(),
            "fetch from itself"
        );
        assert!(
            n.handle(own_event(3, 1, vec![(2, 0), (0, 1)]), &mut out)
                .is_err(),
            "holders not ascending"
        );
        assert!(
            n.handle(own_event(3, 1, vec![(0, 3)]), &mut out).is_err(),
            "a snapshot not before the event"
        );
        let reply = Msg::Reply {
            index: 3,
            from: 0,
            delta: Delta::default(),
        };
        assert!(n.handle(reply.clone(), &mut out).is_err(), "no pull open");
        assert!(out.is_empty());

        n.handle(own_event(3, 1, vec![(0, 2)]), &mut out)
            .expect("event 3");
        assert_eq!(out.len(), 1, "one pull");
        out.clear();
        assert!(
            n.handle(own_event(4, 1, vec![]), &mut out).is_err(),
            "3 under way"
        );
        let stranger = Msg::Reply {
            index: 3,
            from: 2,
            delta: Delta::default(),
        };
        assert!(
            n.handle(stranger, &mut out).is_err(),
            "robot 2 was not pulled"
        );
        n.handle(reply, &mut out).expect("the reply");
        assert_eq!(out.len(), 1, "the choice");
        assert!(n.history().snapshots().eq([3]));
        // Its snapshot is served; a digest of the wrong length is not.
        out.clear();
        n.handle(pull(0, 3, 8), &mut out).expect("pull");
        assert!(n.handle(pull(0, 3, 7), &mut out).is_err(), "digest length");
        assert!(
            n.handle(own_event(2, 1, vec![]), &mut out).is_err(),
            "backwards"
        );
        let stray = Msg::Choice {
            index: 3,
            robot: 1,
            action: Action::Depot,
        };
        assert!(
            n.handle(stray, &mut out).is_err(),
            "choices are the world's"
        );
        assert_eq!(out.len(), 1, "only the reply to the pull");
        assert!(n.stopped().is_none());
    }
}
