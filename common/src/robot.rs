//! One robot's decision logic: its own state, its knowledge and its policy. The local engine
//! runs M of these in one process; each robot-node process runs one, unchanged.

use crate::decision::{resolve, BuiltinPolicy, Pending, Policy, View, Workspace};
use crate::env::{Env, Target};
use crate::geom::Point;
use crate::knowledge::{Knowledge, RobotRecord, Stamp, TaskRecord};
use crate::world::{Action, Event, RobotState};

/// A robot's mind.
pub struct RobotBrain {
    pub id: u32,
    /// Its own state, known exactly: kept by the same transitions the world applies.
    pub state: RobotState,
    pub know: Knowledge,
    policy: Box<dyn Policy>,
    ws: Workspace,
}

impl std::fmt::Debug for RobotBrain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotBrain")
            .field("id", &self.id)
            .field("state", &self.state)
            .field("policy", &self.policy.name())
            .finish_non_exhaustive()
    }
}

impl RobotBrain {
    /// One BiG-MRTA (expert) brain per robot of `env`, run seed `seed`: the local engine's
    /// team of the benchmarks and the examples.
    pub fn experts(env: &Env, seed: u64) -> Vec<RobotBrain> {
        (0..env.robots)
            .map(|k| RobotBrain::new(env, k, BuiltinPolicy::Expert.instantiate(seed, k)))
            .collect()
    }

    pub fn new(env: &Env, id: u32, mut policy: Box<dyn Policy>) -> Self {
        let know = Knowledge::initial(env);
        policy.prepare(env, &know);
        RobotBrain {
            id,
            state: RobotState::start(env, id),
            know,
            policy,
            ws: Workspace::with_capacity(env.robots as usize, env.num_tasks()),
        }
    }

    pub fn policy_name(&self) -> &str {
        self.policy.name()
    }

    /// Decisions in which the policy failed and the expert rule decided instead.
    pub fn policy_fallbacks(&self) -> u64 {
        self.policy.fallbacks()
    }

    /// Position at time t (on a leg: interpolated).
    pub fn position(&self, t: f64) -> Point {
        self.state.leg.position(t)
    }

    /// The release event of task `id` (SPEC 7.2): the task's first record. False if it was
    /// released already.
    pub fn release(&mut self, env: &Env, id: u32) -> bool {
        self.know.release(env, id)
    }

    /// The start of event `ev`: ends the leg (refill at the depot) and turns what the world said
    /// about a task arrival into the robot's payload and a fresh task record.
    pub fn begin(&mut self, env: &Env, ev: &Event) {
        let reached = self.state.arrive(env, self.id, ev.time);
        if let (Some(Target::Task(i)), Some(a)) = (reached, ev.task_arrival) {
            debug_assert_eq!(a.task, i, "the world reports the task the robot went to");
            self.state.payload -= a.delivered.min(self.state.payload);
            self.know.offer_task(
                i,
                TaskRecord {
                    remaining: a.remaining,
                    observed_at: ev.time,
                    stamp: Stamp::new(ev.time, ev.index),
                },
            );
        }
    }

    /// What this robot sees when it decides at time `t`.
    pub fn view<'a>(&'a self, env: &'a Env, t: f64) -> View<'a> {
        View {
            env,
            me: self.id,
            t,
            know: &self.know,
            own: &self.state,
        }
    }

    /// What the robot would do at event `ev`: knowledge -> policy -> SPEC 4 rule. Changes
    /// neither its state nor its knowledge (only its scratch buffers and policy generator).
    pub fn propose(&mut self, env: &Env, ev: &Event) -> Action {
        let view = View {
            env,
            me: self.id,
            t: ev.time,
            know: &self.know,
            own: &self.state,
        };
        self.ws.prepare(&view);
        let proposal = self.policy.choose(&view, &mut self.ws);
        self.resolve(env, ev, proposal)
    }

    /// The SPEC 4 rule's action for `proposal` at event `ev`, on the feasible tasks of the
    /// last workspace prepared (this event's, after [`RobotBrain::propose`]).
    pub fn resolve(&self, env: &Env, ev: &Event, proposal: Option<u32>) -> Action {
        let pending = Pending {
            wait_until: ev.wait_until,
            release: ev.release_pending,
        };
        resolve(
            env,
            self.id,
            &self.state,
            &self.ws.feasible,
            proposal,
            pending,
        )
    }

    /// Decides at event `ev` (after `begin` and after merging what peers in range sent):
    /// proposes, then commits the action to its own state and records its new plan in its
    /// knowledge. Returns the action for the world.
    pub fn decide(&mut self, env: &Env, ev: &Event) -> Action {
        let action = self.propose(env, ev);
        self.commit(env, ev, action);
        action
    }

    /// Decides `action` at event `ev`, chosen outside the policy (the lookahead of
    /// [`crate::lookahead`] tries each of the robot's actions this way): commits it as
    /// [`RobotBrain::decide`] commits the policy's. The caller makes sure it is one the SPEC 4
    /// rule could have given (a feasible task, or the rule's action for no task).
    pub fn decide_as(&mut self, env: &Env, ev: &Event, action: Action) {
        self.commit(env, ev, action);
    }

    /// This robot's state and knowledge with another policy and fresh scratch buffers: the
    /// robot as it is now, deciding from here on by `policy`.
    pub fn fork(&self, env: &Env, mut policy: Box<dyn Policy>) -> RobotBrain {
        policy.prepare(env, &self.know);
        RobotBrain {
            id: self.id,
            state: self.state,
            know: self.know.clone(),
            policy,
            ws: Workspace::with_capacity(env.robots as usize, env.num_tasks()),
        }
    }

    fn commit(&mut self, env: &Env, ev: &Event, action: Action) {
        let t = ev.time;
        let payload = self.state.payload;
        self.state.depart(env, self.id, t, action);
        let record = plan_record(ev, payload, &self.state, action.target());
        self.know.offer_robot(self.id, record);
    }

    /// The workspace of the last decision (open, feasible, rows, bigraph), for tools and tests.
    pub fn workspace(&self) -> &Workspace {
        &self.ws
    }
}

/// The record of the plan a robot made at event `ev`: `payload` on board when it left, `after`
/// its state once the action is applied, `target` where it goes (`None` for a wait or
/// retirement). The swarm's world builds the same record from its truth (docs/swarm.md,
/// "Robot failures").
pub fn plan_record(
    ev: &Event,
    payload: u32,
    after: &RobotState,
    target: Option<Target>,
) -> RobotRecord {
    RobotRecord {
        target,
        departure: ev.time,
        arrival: after.leg.arrival,
        dest: after.leg.to,
        range_after: after.range,
        payload,
        retired: after.retired,
        stamp: Stamp::new(ev.time, ev.index),
    }
}
