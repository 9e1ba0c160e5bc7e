//! The world's side of the swarm protocol, with no I/O: it owns `mrta_common::world::World`
//! (truth and clock), names who is in comm range at each event (the radio channel), and applies
//! the choices the robots send. It passes no knowledge between robots.
//!
//! Besides the truth it keeps channel metadata, no knowledge: who met whom. Per robot, the
//! last event it took part in (as decider or in range); per event, who decided it; and per
//! snapshot, which events it knows of, as a vector clock (per robot, its latest decision known:
//! a robot's knowledge grows, so knowing one of its decisions means knowing every earlier one).
//! After event x every robot that took part in it knows K_x, the decider's knowledge right
//! after its decision, and the decider holds it (docs/swarm.md, "deferred delivery"). So the
//! world can tell a decider who holds what the robots in its range know, and tell each holder
//! which events' records the decider lacks, without ever seeing a record.

use std::collections::{BTreeMap, BTreeSet};

use mrta_common::channel;
use mrta_common::env::Env;
use mrta_common::knowledge::{RobotRecord, Stamp, TaskRecord};
use mrta_common::result::{Decision, Episode};
use mrta_common::robot::plan_record;
use mrta_common::scenario::FailAt;
use mrta_common::world::{Action, Event, World};

use crate::delta::Delta;
use crate::node::{Dest, Out, Refused};
use crate::wire::Msg;

/// Per robot, the latest of its decisions (event index) known; -1 for none.
type Clock = Vec<i64>;

/// What starting an event changed beyond the append-only records: enough to take it back.
#[derive(Debug)]
struct Journal {
    world: World,
    last: Vec<Option<u64>>,
    /// The decider's `holds` before the event.
    holds: Clock,
    /// Snapshots whose reference count went down, and those freed (with their clock).
    unrefd: Vec<u64>,
    freed: Vec<(u64, Clock)>,
    calls: u64,
    rescued: u64,
}

/// The world-sim's state between messages.
#[derive(Debug)]
pub struct Referee {
    env: Env,
    world: World,
    decisions: Vec<Decision>,
    /// The event whose choice is awaited.
    current: Option<Event>,
    /// Per robot, the index of the last event it took part in (decider or in range); `None`
    /// before its first: everyone starts with the same knowledge.
    last: Vec<Option<u64>>,
    /// Per event so far, its decider, and how many robots' last event it is.
    decider: Vec<u32>,
    refs: Vec<u32>,
    /// Per event while some robot's last event, the events its snapshot knows of.
    clock: Vec<Option<Clock>>,
    /// Per robot, the events it decided, ascending.
    decided: Vec<Vec<u64>>,
    /// Per robot, the events that the knowledge it holds itself knows of (its latest
    /// snapshot's).
    holds: Vec<Clock>,
    /// Per robot, the events it decided that are still some robot's last event: the
    /// snapshots it may be asked for.
    live: Vec<BTreeSet<u64>>,
    /// Calls made so far.
    calls: u64,
    /// Releases announced so far (SPEC 7.2).
    announced: usize,
    /// Per robot, whether its failure was announced (SPEC 7.3).
    failure_announced: Vec<bool>,
    /// What the event under way changed, to take it back if its decider is lost before its
    /// choice ([`Referee::robot_lost`]).
    journal: Option<Journal>,
    /// The calls of the event under way: (holder, snapshot, events), for a holder lost while
    /// its reply is awaited.
    calls_now: Vec<(u32, Vec<u64>, Clock)>,
    /// Per event, the decider's plan record, as the world computes it from its truth (the
    /// robot computes the same): with `arrivals`, what lets the world answer for a holder
    /// that failed.
    plans: Vec<RobotRecord>,
    /// Per task, the records made at arrivals there: (event, record), ascending.
    arrivals: Vec<Vec<(u64, TaskRecord)>>,
    /// Records the world served for holders that failed, so far.
    rescued: u64,
}

impl Referee {
    pub fn new(env: Env) -> Self {
        let world = World::new(&env);
        let m = env.robots as usize;
        Referee {
            arrivals: vec![Vec::new(); env.num_tasks()],
            env,
            world,
            decisions: Vec::new(),
            current: None,
            last: vec![None; m],
            decider: Vec::new(),
            refs: Vec::new(),
            clock: Vec::new(),
            decided: vec![Vec::new(); m],
            holds: vec![vec![-1; m]; m],
            live: vec![BTreeSet::new(); m],
            calls: 0,
            announced: 0,
            failure_announced: vec![false; m],
            journal: None,
            calls_now: Vec::new(),
            plans: Vec::new(),
            rescued: 0,
        }
    }

    pub fn env(&self) -> &Env {
        &self.env
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The event whose choice is awaited.
    pub fn current(&self) -> Option<&Event> {
        self.current.as_ref()
    }

    /// Where robot k's knowledge is held: (the decider of its last event, that event), or
    /// `None` while it still has the initial knowledge.
    pub fn held(&self, k: u32) -> Option<(u32, u64)> {
        let x = self.last[k as usize]?;
        Some((self.decider[x as usize], x))
    }

    /// The events `known` knows of and `holder` does not, ascending.
    fn unknown(&self, holder: &Clock, known: &Clock) -> Vec<u64> {
        let mut events = Vec::new();
        for ((decided, &had), &has) in self.decided.iter().zip(holder).zip(known) {
            let from = decided.partition_point(|&e| e as i64 <= had);
            let to = decided.partition_point(|&e| e as i64 <= has);
            events.extend_from_slice(&decided[from..to.max(from)]);
        }
        events.sort_unstable();
        events
    }

    /// Takes the next event and appends its messages to `out`: a `Call` to each robot that
    /// holds knowledge that the decider lacks of the robots within comm range of it at the
    /// event's time (true positions), its own included, then the decider's `Event`. `None`
    /// when the episode is over.
    ///
    /// Robot k knows K_x for x = last(k), held by d(x). The decider r holds its latest
    /// snapshot: it lacks the records of the events K_x knows of and that snapshot does not.
    /// A holder is called once, for the latest of its snapshots needed (its own grow), and for
    /// the events no holder called before it covers; one with nothing to add is not called.
    ///
    /// Release events taken before it (SPEC 7.2) come first: a `Release` to every robot for
    /// each, whatever the comm range (the event counts them, so a robot that gets its event
    /// first waits for them).
    pub fn start_next(&mut self, out: &mut Vec<Out>) -> Option<Event> {
        debug_assert!(self.current.is_none(), "the last choice was applied");
        self.journal = Some(Journal {
            world: self.world.clone(),
            last: self.last.clone(),
            holds: Vec::new(),
            unrefd: Vec::new(),
            freed: Vec::new(),
            calls: self.calls,
            rescued: self.rescued,
        });
        self.calls_now.clear();
        let next = self.world.next_event(&self.env);
        for &task in &self.world.released()[self.announced..] {
            out.push(Out {
                to: Dest::Robots,
                msg: {
                    let t = self.env.spec(task);
                    Msg::Release {
                        task,
                        time: t.release,
                        x: t.x,
                        y: t.y,
                        demand: t.demand,
                        deadline: t.deadline,
                    }
                },
            });
        }
        self.announced = self.world.released().len();
        for i in 0..self.world.failures().len() {
            let f = self.world.failures()[i];
            if std::mem::replace(&mut self.failure_announced[f.robot as usize], true) {
                continue;
            }
            out.push(Out {
                to: Dest::Robots,
                msg: Msg::Fail {
                    robot: f.robot,
                    time: f.time,
                    x: f.at.x,
                    y: f.at.y,
                },
            });
            // Its knowledge is nobody's concern any more.
            if let Some(x) = self.last[f.robot as usize].take() {
                self.unref(x);
            }
        }
        let Some(ev) = next else {
            self.journal = None;
            return None;
        };
        if let Some(a) = ev.task_arrival {
            self.arrivals[a.task as usize - 1].push((
                ev.index,
                TaskRecord {
                    remaining: a.remaining,
                    observed_at: ev.time,
                    stamp: Stamp::new(ev.time, ev.index),
                },
            ));
        }
        let e = ev.index;
        assert_eq!(
            e as usize,
            self.decider.len(),
            "events are numbered in order"
        );
        let r = ev.robot as usize;
        let t = ev.time;
        let robots = &self.world.robots;
        let here = robots[r].leg.position(t);
        // The decider and the robots in its range (the order does not matter below).
        let mut group = Vec::with_capacity(robots.len());
        channel::peers_in_range(
            &self.env,
            r,
            robots.len(),
            here,
            |k| (!self.world.is_down(k)).then(|| robots[k].leg.position(t)),
            &mut group,
        );
        group.push(r);
        let m = self.env.robots as usize;
        let mut clock = vec![-1; m];
        let mut latest = BTreeMap::new();
        for &k in &group {
            if let Some(x) = self.last[k] {
                let known = self.clock[x as usize]
                    .as_ref()
                    .expect("a last event is live");
                for (c, &k) in clock.iter_mut().zip(known) {
                    *c = (*c).max(k);
                }
                let h = self.decider[x as usize];
                if h != ev.robot {
                    let l = latest.entry(h).or_insert(x);
                    *l = x.max(*l);
                }
            }
        }
        clock[r] = e as i64;
        // The largest snapshots first: they cover the most.
        let mut holders: Vec<(u64, u32)> = latest.into_iter().map(|(h, x)| (x, h)).collect();
        holders.sort_unstable_by(|a, b| b.cmp(a));
        let mut covered = BTreeSet::new();
        let mut from = Vec::new();
        let mut rescued = Delta::default();
        for (x, h) in holders {
            let known = self.clock[x as usize]
                .as_ref()
                .expect("a last event is live");
            let events: Vec<u64> = self
                .unknown(&self.holds[r], known)
                .into_iter()
                .filter(|&s| covered.insert(s))
                .collect();
            if events.is_empty() {
                continue;
            }
            if self.world.is_down(h as usize) {
                // SPEC 7.3: what the failed holder would have sent, from the world's truth.
                self.rescue(known, &events, &mut rescued);
                continue;
            }
            from.push(h);
            out.push(Out {
                to: Dest::Robot(h),
                msg: Msg::Call {
                    index: e,
                    robot: ev.robot,
                    snapshot: x,
                    events: ranges(&events),
                },
            });
            self.calls_now.push((h, events, known.clone()));
        }
        from.sort_unstable();
        self.calls += from.len() as u64;
        // Everyone in the group now knows K_e, held by r.
        self.decider.push(ev.robot);
        self.decided[r].push(e);
        self.refs.push(group.len() as u32);
        self.clock.push(Some(clock.clone()));
        let before = std::mem::replace(&mut self.holds[r], clock);
        if let Some(j) = self.journal.as_mut() {
            j.holds = before;
        }
        self.live[r].insert(e);
        for &k in &group {
            if let Some(x) = self.last[k].replace(e) {
                self.unref(x);
            }
        }
        self.rescued += rescued.len() as u64;
        let keep = self.live[r].first().copied().unwrap_or(e);
        out.push(Out {
            to: Dest::Robot(ev.robot),
            msg: Msg::Event {
                event: ev,
                from,
                keep,
                rescued,
            },
        });
        self.current = Some(ev);
        Some(ev)
    }

    /// Calls made so far (one per holder and event).
    pub fn calls(&self) -> u64 {
        self.calls
    }

    /// Records the world served for holders that failed, so far.
    pub fn rescued(&self) -> u64 {
        self.rescued
    }

    /// One robot fewer has event x as its last.
    fn unref(&mut self, x: u64) {
        let refs = &mut self.refs[x as usize];
        *refs -= 1;
        let freed = if *refs == 0 {
            self.live[self.decider[x as usize] as usize].remove(&x);
            self.clock[x as usize].take()
        } else {
            None
        };
        if let Some(j) = self.journal.as_mut() {
            j.unrefd.push(x);
            if let Some(c) = freed {
                j.freed.push((x, c));
            }
        }
    }

    /// Takes back the event under way (its decider was lost before its choice): the world and
    /// the channel metadata as they were before it started. The announcements it sent stand
    /// (they are true: the event's releases and failures come again, and are not re-sent).
    fn undo(&mut self) {
        let Some((j, ev)) = self.journal.take().zip(self.current.take()) else {
            return;
        };
        let e = ev.index as usize;
        let r = ev.robot as usize;
        self.world = j.world;
        self.last = j.last;
        // What the event appended.
        self.decider.truncate(e);
        self.refs.truncate(e);
        self.clock.truncate(e);
        self.decided[r].retain(|&x| (x as usize) < e);
        self.live[r].remove(&ev.index);
        self.holds[r] = j.holds;
        if let Some(a) = ev.task_arrival {
            self.arrivals[a.task as usize - 1].retain(|(y, _)| (*y as usize) < e);
        }
        // What it released.
        for x in j.unrefd {
            self.refs[x as usize] += 1;
        }
        for (x, c) in j.freed {
            self.live[self.decider[x as usize] as usize].insert(x);
            self.clock[x as usize] = Some(c);
        }
        self.calls = j.calls;
        self.rescued = j.rescued;
        self.calls_now.clear();
    }

    /// Robot k is gone (its liveliness token disappeared) without a failure the scenario
    /// schedules: it fails (SPEC 7.3) just before the next decision the world can still give
    /// it. If it was the decider of the event under way and its choice has not come, that
    /// event is taken back and started again without it; if it was a holder called for it,
    /// the world answers for it (`Rescue`). Appends the messages to send to `out`; `false`
    /// once the episode is over.
    pub fn robot_lost(&mut self, k: u32, out: &mut Vec<Out>) -> bool {
        if k >= self.env.robots || self.world.is_down(k as usize) {
            return self.current.is_some();
        }
        match self.current {
            Some(ev) if ev.robot == k => {
                self.undo();
                self.world.schedule_failure(k, FailAt::Event(ev.index));
                self.start_next(out).is_some()
            }
            Some(ev) => {
                self.world.schedule_failure(k, FailAt::Event(ev.index + 1));
                if let Some(at) = self.calls_now.iter().position(|c| c.0 == k) {
                    // The snapshot's clock as the call named it (it may be freed since).
                    let (_, events, known) = self.calls_now.remove(at);
                    let mut delta = Delta::default();
                    self.rescue(&known, &events, &mut delta);
                    self.rescued += delta.len() as u64;
                    out.push(Out {
                        to: Dest::Robot(ev.robot),
                        msg: Msg::Rescue {
                            index: ev.index,
                            from: k,
                            delta,
                        },
                    });
                }
                true
            }
            None => {
                self.world
                    .schedule_failure(k, FailAt::Event(self.world.events()));
                false
            }
        }
    }

    /// Appends to `into` what a holder would send from its snapshot of event x (whose clock is
    /// `known`) for `events`
    /// (ascending): per record slot, the snapshot's record, if it was made at one of them.
    /// Every record is made at an event from facts the world applied itself (a plan record
    /// from the choice and the robot's true state, a task record from the arrival), and the
    /// snapshot's record of a slot is the one made at the latest event it knows of that wrote
    /// it. A failed robot's slot is left out: the decider holds its failure record, which
    /// supersedes every other.
    fn rescue(&self, known: &Clock, events: &[u64], into: &mut Delta) {
        let wanted = |e: u64| events.binary_search(&e).is_ok();
        for (j, &c) in known.iter().enumerate() {
            if self.world.is_down(j) {
                continue;
            }
            if let Ok(c) = u64::try_from(c) {
                if let (true, Some(rec)) = (wanted(c), self.plans.get(c as usize)) {
                    into.robots.push((j as u32, *rec));
                }
            }
        }
        for (i, made) in self.arrivals.iter().enumerate() {
            let latest = made
                .iter()
                .rev()
                // The event being started (its own arrival) is in no earlier snapshot.
                .filter(|(y, _)| (*y as usize) < self.decider.len())
                .find(|(y, _)| *y as i64 <= known[self.decider[*y as usize] as usize]);
            if let Some(&(y, rec)) = latest {
                if wanted(y) {
                    into.tasks.push((i as u32 + 1, rec));
                }
            }
        }
    }

    fn refuse(&self, why: String) -> Refused {
        Refused {
            robot: u32::MAX,
            kind: "Choice",
            why,
        }
    }

    /// Applies the awaited choice. Anything else (another event, another robot, a task that
    /// does not exist, a wait that does not end where the event said) is refused untouched.
    pub fn choice(&mut self, index: u64, robot: u32, action: Action) -> Result<(), Refused> {
        let Some(ev) = self.current else {
            return Err(self.refuse(format!("no choice is awaited (got event {index})")));
        };
        if index != ev.index || robot != ev.robot {
            return Err(self.refuse(format!(
                "awaiting event {} of robot {}, got event {index} of robot {robot}",
                ev.index, ev.robot
            )));
        }
        match action {
            Action::Task(i) if i == 0 || i as usize > self.env.num_tasks() => {
                return Err(self.refuse(format!("task {i} does not exist")));
            }
            Action::Task(i)
                if self.env.task(i).release > 0.0 && !self.world.released().contains(&i) =>
            {
                return Err(self.refuse(format!("task {i} is not released yet")));
            }
            Action::Wait { until } if ev.wait_until.map(f64::to_bits) != Some(until.to_bits()) => {
                return Err(self.refuse(format!(
                    "a wait until {until} at an event whose wait ends at {:?}",
                    ev.wait_until
                )));
            }
            _ => {}
        }
        let payload = self.world.robots[robot as usize].payload;
        self.world.apply(&self.env, robot, action);
        let plan = plan_record(
            &ev,
            payload,
            &self.world.robots[robot as usize],
            action.target(),
        );
        debug_assert_eq!(self.plans.len() as u64, ev.index);
        self.plans.push(plan);
        self.decisions.push(Decision::new(ev.time, robot, action));
        self.current = None;
        Ok(())
    }

    /// The episode so far: the world and the decision log.
    pub fn into_episode(self) -> Episode {
        Episode {
            world: self.world,
            decisions: self.decisions,
        }
    }
}

/// Ascending event indices as inclusive ranges of consecutive ones.
fn ranges(events: &[u64]) -> Vec<(u64, u64)> {
    let mut out: Vec<(u64, u64)> = Vec::new();
    for &e in events {
        match out.last_mut() {
            Some((_, hi)) if *hi + 1 == e => *hi = e,
            _ => out.push((e, e)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::collections::VecDeque;

    use crate::node::Node;
    use crate::wire;
    use mrta_common::decision::BuiltinPolicy;
    use mrta_common::local::{LocalEngine, Quiet};
    use mrta_common::preset::Preset;
    use mrta_common::rng::{StableRng, Stream};
    use mrta_common::robot::RobotBrain;
    use mrta_common::Scenario;

    use super::*;

    /// Every message of the in-memory run is sealed and opened as on the network.
    fn auth() -> wire::Auth {
        wire::Auth::new(wire::RunKey([7; 32]), "in-memory")
    }

    /// A link per (sender, receiver), FIFO like a zenoh link; delivery picks a random link.
    struct Bus {
        /// Node index m is the world.
        links: Vec<VecDeque<Vec<u8>>>,
        m: usize,
        bytes: usize,
        messages: usize,
    }

    impl Bus {
        fn push(&mut self, from: usize, o: Out) {
            let to = match o.to {
                Dest::World => self.m..self.m + 1,
                Dest::Robot(k) => k as usize..k as usize + 1,
                Dest::Robots => 0..self.m,
            };
            let bytes = wire::encode(&auth(), &o.msg);
            self.bytes += bytes.len();
            self.messages += 1;
            for to in to {
                self.links[from * (self.m + 1) + to].push_back(bytes.clone());
            }
        }
    }

    /// The whole protocol in one thread, every message through encode/decode and delivered in
    /// a random interleaving of FIFO links: the decision log equals the local engine's.
    fn swarm_equals_local(preset: Preset, tasks: usize, robots: u32, seed: u64, policy: &str) {
        let scenario = preset.generate(tasks, robots, seed);
        scenario_equals_local(
            &scenario,
            seed,
            policy,
            &format!("{preset:?} {tasks}x{robots}"),
        );
    }

    /// Returns the records the world served for failed holders.
    fn scenario_equals_local(scenario: &Scenario, seed: u64, policy: &str, name: &str) -> u64 {
        crashes_equal_local(scenario, seed, policy, name, &[])
    }

    /// The same with robots lost at the given delivery steps, unscheduled: the world learns it
    /// as from a lost liveliness token ([`Referee::robot_lost`]); what the lost robot had sent
    /// may still arrive (or not: messages to it are dropped). The local engine then runs with
    /// the failures the world applied given back as `{robot, event}`.
    fn crashes_equal_local(
        scenario: &Scenario,
        seed: u64,
        policy: &str,
        name: &str,
        crashes: &[(usize, u32)],
    ) -> u64 {
        let env = Env::new(scenario);
        let policy = BuiltinPolicy::parse(policy).expect("policy");

        let m = env.robots as usize;
        // The robots run on the robots' copy: they learn an online task from its `Release`.
        let copy = Env::new(&scenario.robots_copy());
        assert_eq!(
            copy.withheld, copy.releases,
            "{name}: every release withheld"
        );
        let mut nodes: Vec<Node> = (0..env.robots)
            .map(|k| RobotBrain::new(&copy, k, policy.instantiate(seed, k)))
            .map(|b| Node::new(copy.clone(), b))
            .collect();
        let mut referee = Referee::new(env.clone());
        let mut bus = Bus {
            links: (0..(m + 1) * (m + 1)).map(|_| VecDeque::new()).collect(),
            m,
            bytes: 0,
            messages: 0,
        };
        let mut rng = StableRng::new(seed, Stream::Robot(1000));
        let mut lost = vec![false; m];
        let mut step = 0usize;
        // Records sent in replies, and those the receiver did not hold already.
        let (mut sent, mut lacked) = (0usize, 0usize);
        let mut out = Vec::new();
        let mut running = referee.start_next(&mut out).is_some();
        for o in out.drain(..) {
            bus.push(m, o);
        }
        while running {
            let busy: Vec<usize> = (0..bus.links.len())
                .filter(|&l| !bus.links[l].is_empty())
                .collect();
            assert!(!busy.is_empty(), "deadlock: {nodes:?}");
            let l = busy[rng.below(busy.len() as u64) as usize];
            let bytes = bus.links[l].pop_front().expect("non-empty");
            let to = l % (m + 1);
            let msg = wire::decode(&auth(), &bytes).expect("own encoding decodes");
            step += 1;
            for &(_, who) in crashes.iter().filter(|(at, _)| *at == step) {
                // A robot id, or DECIDER (the current event's), or HOLDER (one it waits for).
                let k = match who {
                    DECIDER => referee.current().map(|ev| ev.robot),
                    HOLDER => referee.calls_now.first().map(|c| c.0),
                    k => Some(k),
                };
                let Some(k) = k.filter(|&k| !referee.world().is_down(k as usize)) else {
                    continue;
                };
                if !std::mem::replace(&mut lost[k as usize], true) {
                    running = referee.robot_lost(k, &mut out);
                    for o in out.drain(..) {
                        bus.push(m, o);
                    }
                }
            }
            if !running {
                break;
            }
            if to < m && (nodes[to].crashed() || lost[to]) {
                // A crashed process: what reaches it is lost.
                continue;
            }
            if to == m {
                let Msg::Choice {
                    index,
                    robot,
                    action,
                    ..
                } = msg
                else {
                    panic!("the world gets choices only, got {msg:?}");
                };
                if let Err(e) = referee.choice(index, robot, action) {
                    // Only a lost robot's choice, overtaken by its loss, may be refused.
                    assert!(lost[robot as usize], "{name}: {e}");
                    continue;
                }
                running = referee.start_next(&mut out).is_some();
                for o in out.drain(..) {
                    bus.push(m, o);
                }
            } else {
                if let Msg::Reply { index, delta, .. } = &msg {
                    // A task record the decider's own arrival at this event superseded
                    // counts as lacked: the holder could not know of it.
                    let know = &nodes[to].brain().know;
                    let own = *index as i64;
                    // A failed robot's old record (from a snapshot before its failure) is
                    // superseded by its failure record: not counted.
                    let down = |k: u32| referee.world().is_down(k as usize);
                    sent += delta.len() - delta.robots.iter().filter(|(k, _)| down(*k)).count();
                    lacked += (delta.robots.iter())
                        .filter(|(k, r)| {
                            !down(*k) && r.stamp.newer_than(&know.robots[*k as usize].stamp)
                        })
                        .count();
                    lacked += (delta.tasks.iter())
                        .filter(|(i, t)| {
                            let held = know.tasks[*i as usize - 1].stamp;
                            held.event == own || t.stamp.newer_than(&held)
                        })
                        .count();
                }
                nodes[to].handle(msg, &mut out).expect("accepted");
                for o in out.drain(..) {
                    bus.push(to, o);
                }
            }
        }
        // Nothing is in flight after the last choice but the announcements of releases taken
        // before the end check (SPEC 7.2): no process is woken for nothing.
        for l in 0..bus.links.len() {
            while let Some(bytes) = bus.links[l].pop_front() {
                let msg = wire::decode(&auth(), &bytes).expect("own encoding decodes");
                assert!(
                    matches!(msg, Msg::Release { .. } | Msg::Fail { .. }),
                    "messages after the end: {msg:?}"
                );
                if l % (m + 1) == m || nodes[l % (m + 1)].crashed() || lost[l % (m + 1)] {
                    continue;
                }
                nodes[l % (m + 1)].handle(msg, &mut out).expect("accepted");
                assert!(out.is_empty());
            }
        }
        // The local engine with the failures the world applied: the scenario's own as it
        // schedules them, the lost robots' at the event index the world gave them.
        let mut as_run = scenario.clone();
        for f in referee.world().failures() {
            if !as_run.failures.iter().any(|s| s.robot == f.robot) {
                as_run.failures.push(mrta_common::scenario::FailureSpec {
                    robot: f.robot,
                    time: None,
                    event: Some(f.event),
                });
            }
        }
        let env = Env::new(&as_run);
        let brains = (0..env.robots)
            .map(|k| RobotBrain::new(&env, k, policy.instantiate(seed, k)))
            .collect();
        let (reference, twins) = LocalEngine::new(&env, brains).run(&mut Quiet);
        // The first decision that differs, if any, said before the knowledge is compared.
        let first = (0..referee.decisions.len().min(reference.decisions.len()))
            .find(|&n| referee.decisions[n] != reference.decisions[n]);
        assert!(
            first.is_none(),
            "{name}: decision {first:?} differs: swarm {:?}, local {:?}; failures {:?}",
            first.map(|n| &referee.decisions[n]),
            first.map(|n| &reference.decisions[n]),
            referee.world().failures()
        );
        let calls = referee.calls();
        let decisions = referee.decisions.len() as u64;
        if scenario.comm_range.is_none() {
            // Everyone is in range at every event, so everyone's knowledge is the last
            // event's: at most one call per decision, to the last decider.
            assert!(
                calls <= decisions,
                "{calls} calls for {decisions} decisions"
            );
        }
        // Replies carry what the decider lacks: with unlimited range exactly that, else
        // hardly more (a record it superseded from elsewhere).
        if scenario.comm_range.is_none() {
            assert_eq!(lacked, sent, "records sent that the decider held");
        } else {
            assert!(lacked * 10 >= sent * 9, "{lacked} of {sent} records lacked");
        }
        // Every robot's knowledge, where it is held, is exactly what its local twin knows:
        // that held since its last event, plus the releases since, which it took itself.
        let failures = referee.world().failures().to_vec();
        for f in &failures {
            let k = f.robot as usize;
            assert!(nodes[k].crashed() || lost[k], "{name}: robot {k} crashed");
        }
        assert!(
            lost.iter()
                .enumerate()
                .all(|(k, &l)| !l || referee.world().is_down(k)),
            "{name}: every lost robot failed"
        );
        for twin in &twins {
            if referee.world().is_down(twin.id as usize) {
                continue;
            }
            let mut know = match referee.held(twin.id) {
                Some((h, x)) => nodes[h as usize]
                    .history()
                    .snapshot(x)
                    .expect("the snapshot is kept"),
                None => nodes[twin.id as usize].brain().know.clone(),
            };
            for &task in referee.world().released() {
                know.release(&env, task);
            }
            for f in failures.iter().filter(|f| f.robot != twin.id) {
                know.fail(f.robot, f.at, f.time);
            }
            let own = &nodes[twin.id as usize].brain().know;
            assert_eq!(own.released, twin.know.released, "robot {}", twin.id);
            assert_eq!(know, twin.know, "robot {}", twin.id);
        }
        let rescued = referee.rescued();
        let episode = referee.into_episode();
        let failed = |e: &Episode| -> Vec<(u32, u64, u64)> {
            e.world
                .failures()
                .iter()
                .map(|f| (f.robot, f.event, f.time.to_bits()))
                .collect()
        };
        assert_eq!(failed(&episode), failed(&reference), "{name}: failures");
        assert_eq!(episode.decisions.len(), reference.decisions.len());
        for (n, (a, b)) in episode
            .decisions
            .iter()
            .zip(&reference.decisions)
            .enumerate()
        {
            assert_eq!(a, b, "decision {n}");
            assert_eq!(a.time.to_bits(), b.time.to_bits(), "decision {n} time bits");
        }
        eprintln!(
            "{name} seed {seed}: {} decisions, {:.1} messages and {:.0} bytes per decision, {calls} calls, {lacked} of {sent} records sent lacked",
            episode.decisions.len(),
            bus.messages as f64 / episode.decisions.len() as f64,
            bus.bytes as f64 / episode.decisions.len() as f64
        );
        rescued
    }

    #[test]
    fn protocol_equals_local_engine_unlimited_range() {
        for seed in 0..3 {
            swarm_equals_local(Preset::Bigcam, 50, 6, seed, "expert");
        }
        swarm_equals_local(Preset::Bigcam, 30, 5, 7, "feas-rnd");
    }

    #[test]
    fn protocol_equals_local_engine_short_range() {
        for seed in 0..3 {
            swarm_equals_local(Preset::Capamtd, 50, 6, seed, "expert");
        }
        swarm_equals_local(Preset::Capamtd, 100, 12, 4, "expert");
        swarm_equals_local(Preset::Capamtd, 40, 8, 5, "feas-rnd");
        // Many holders per event, snapshots kept for long: more interleavings.
        for seed in 10..20 {
            swarm_equals_local(Preset::Capamtd, 60, 10, seed, "expert");
        }
    }

    /// SPEC 7.1, 7.2: mixed fleets and tasks released online, both presets, both built-in
    /// policies.
    #[test]
    fn protocol_equals_local_engine_mixed_and_online() {
        use mrta_common::variant::{Fleet, Variant};
        let fleet: Fleet = "3:speed=0.02,capacity=3,max_range=3;3:speed=0.008,capacity=9"
            .parse()
            .expect("mix");
        for preset in Preset::ALL {
            for seed in 0..4 {
                for (online, fleet) in [
                    (Some(0.5), None),
                    (None, Some(fleet.clone())),
                    (Some(0.3), Some(fleet.clone())),
                ] {
                    let variant = Variant { online, fleet };
                    let mut s = preset.generate(50, 6, seed);
                    variant.apply(&mut s, seed).expect("6 robots");
                    assert_eq!(s.has_releases(), online.is_some());
                    let name = format!("{preset:?} 50x6 {}", variant.label());
                    let policy = if seed == 3 { "feas-rnd" } else { "expert" };
                    scenario_equals_local(&s, seed, policy, &name);
                }
            }
        }
    }

    const DECIDER: u32 = u32::MAX;
    const HOLDER: u32 = u32::MAX - 1;

    /// Crashes nobody scheduled (issue 12): robots lost at random moments of the message
    /// flow, the current decider before its choice, a holder the decider waits for; both
    /// presets; the run goes on, and the local engine given the failures the world applied
    /// (as `{robot, event}`) gives the same log, failures and survivors' knowledge.
    #[test]
    fn protocol_survives_unscheduled_crashes() {
        let mut rescued = 0;
        for preset in Preset::ALL {
            for seed in 0..6u64 {
                let s = preset.generate(40, 7, seed);
                let mut rng = StableRng::new(seed, Stream::Robot(99));
                let mut crashes = vec![
                    (1 + rng.below(150) as usize, DECIDER),
                    (1 + rng.below(150) as usize, HOLDER),
                    (1 + rng.below(250) as usize, rng.below(7) as u32),
                ];
                if seed % 2 == 0 {
                    crashes.push((1 + rng.below(250) as usize, DECIDER));
                }
                let name = format!("{preset:?} 40x7 seed {seed} crashes {crashes:?}");
                let policy = if seed == 5 { "feas-rnd" } else { "expert" };
                rescued += crashes_equal_local(&s, seed, policy, &name, &crashes);
            }
        }
        assert!(
            rescued > 0,
            "some lost holder's records were served by the world"
        );
    }

    /// SPEC 7.3: robots that crash at scheduled points (by time and by event index, on a leg,
    /// at the depot, before the first decision, as a holder others depend on), both presets,
    /// both built-in policies; the knowledge they held for others is served by the world.
    #[test]
    fn protocol_equals_local_engine_with_failures() {
        use mrta_common::scenario::FailureSpec;
        let mut rescued = 0;
        for preset in Preset::ALL {
            for seed in 0..5u64 {
                let mut s = preset.generate(50, 8, seed);
                let alpha = s.alpha();
                let mut rng = StableRng::new(seed, Stream::Robot(77));
                s.failures = vec![
                    FailureSpec {
                        robot: 1,
                        time: Some(alpha * rng.uniform(0.05, 0.35)),
                        event: None,
                    },
                    FailureSpec {
                        robot: 4,
                        time: None,
                        event: Some(8 + rng.below(40)),
                    },
                    FailureSpec {
                        robot: 6,
                        time: None,
                        event: Some(if seed == 2 { 0 } else { 60 + rng.below(60) }),
                    },
                ];
                if seed == 4 {
                    // All but one robot fail.
                    for k in [0, 2, 3, 5, 7] {
                        s.failures.push(FailureSpec {
                            robot: k,
                            time: Some(alpha * 0.1 * f64::from(k + 1)),
                            event: None,
                        });
                    }
                }
                s.validate().expect("valid failures");
                let name = format!("{preset:?} 50x8 seed {seed} with failures");
                let policy = if seed == 3 { "feas-rnd" } else { "expert" };
                rescued += scenario_equals_local(&s, seed, policy, &name);
            }
        }
        assert!(
            rescued > 0,
            "some failed holder's records were served by the world"
        );
    }

    #[test]
    fn a_choice_that_is_not_awaited_is_refused() {
        let env = Env::new(&Preset::Bigcam.generate(5, 2, 0));
        let mut referee = Referee::new(env);
        assert!(referee.choice(0, 0, Action::Depot).is_err());
        let mut out = Vec::new();
        let ev = referee.start_next(&mut out).expect("event 0");
        // Everyone starts with the same knowledge: nobody to call.
        assert_eq!(out.len(), 1, "the event to robot 0 only");
        assert!(
            matches!(&out[0].msg, Msg::Event { from, keep: 0, .. } if from.is_empty()),
            "{out:?}"
        );
        assert!(referee
            .choice(ev.index + 1, ev.robot, Action::Depot)
            .is_err());
        assert!(referee
            .choice(ev.index, ev.robot + 1, Action::Depot)
            .is_err());
        assert!(referee.choice(ev.index, ev.robot, Action::Task(6)).is_err());
        assert!(referee.choice(ev.index, ev.robot, Action::Task(0)).is_err());
        assert!(referee
            .choice(ev.index, ev.robot, Action::Wait { until: 123.0 })
            .is_err());
        assert!(referee.current().is_some());
        referee
            .choice(ev.index, ev.robot, Action::Task(1))
            .expect("the awaited choice");
        assert!(referee.current().is_none());
    }
}
