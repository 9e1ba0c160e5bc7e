//! The one-step lookahead over the expert (ours, not the papers'): a centralised reference for
//! `mrta eval` and a teacher for training.
//!
//! At each decision the deciding robot tries each candidate action: the whole system (the
//! world and every robot's state and knowledge) is forked, the robot takes the action, every
//! robot decides by the expert from there on, and the fork runs to the end of the episode. The
//! robot takes the action whose continuation completes the most tasks; a tie keeps the
//! expert's own action. It is the rollout algorithm of dynamic programming with BiG-MRTA as
//! the base policy: the episode is deterministic and the expert's own action is always tried,
//! so the continuation of the action taken is a trajectory the next decision tries again (its
//! expert action), and the tasks the lookahead completes never fall below the expert's own
//! episode (tested). This rests on the expert being stateless and deterministic: its decision
//! depends only on the robot's knowledge, its state and the event.
//!
//! It is not a decentralised method: the forks see the true world and every robot's knowledge.
//! Its cost is one episode of the expert per candidate per decision.

use crate::decision::{expert_edge, is_home, Expert, Policy};
use crate::env::Env;
use crate::local::{Episode, LocalEngine, Observer, Quiet};
use crate::robot::RobotBrain;
use crate::world::{Action, Event};

/// How many actions each decision tries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Options {
    /// Feasible tasks tried per decision: the deciding robot's heaviest by its own expert
    /// incentive (0: all of them). The expert's own action and the SPEC 4 rule's action for
    /// no task are tried as well.
    pub candidates: usize,
    /// Whether a robot at home with a feasible task may wait (or retire) where the expert
    /// takes a task: false (`lookahead-busy`) tries the rule's action for no task only when
    /// the robot is away from home (a return to the depot), so the lookahead never teaches a
    /// wait at home the expert would not make.
    pub home_waits: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            candidates: 8,
            home_waits: true,
        }
    }
}

/// `lookahead:` followed by something that is not a count of candidates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BadCount;

/// The method's name: `lookahead`, or `lookahead:K`.
pub const NAME: &str = "lookahead";

/// The name of the lookahead without waits at home ([`Options::home_waits`] false):
/// `lookahead-busy`, or `lookahead-busy:K`.
pub const BUSY: &str = "lookahead-busy";

impl Options {
    /// `lookahead` (the default candidates) or `lookahead:K` (K; 0 = every feasible task), the
    /// same with `lookahead-busy`; `Ok(None)` for any other name, an error for a name and `:`
    /// without a count.
    pub fn parse(name: &str) -> Result<Option<Options>, BadCount> {
        let (rest, home_waits) = if let Some(rest) = name.strip_prefix(BUSY) {
            (rest, false)
        } else if let Some(rest) = name.strip_prefix(NAME) {
            (rest, true)
        } else {
            return Ok(None);
        };
        let candidates = match rest.strip_prefix(':') {
            None if rest.is_empty() => Options::default().candidates,
            None => return Ok(None),
            Some(k) => k.parse().map_err(|_| BadCount)?,
        };
        Ok(Some(Options {
            candidates,
            home_waits,
        }))
    }

    /// The method's name without the count: [`NAME`] or [`BUSY`].
    pub fn method(&self) -> &'static str {
        if self.home_waits {
            NAME
        } else {
            BUSY
        }
    }

    /// The name [`Options::parse`] reads back.
    pub fn name(&self) -> String {
        format!("{}:{}", self.method(), self.candidates)
    }
}

/// One action tried at a decision and the tasks its continuation completes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tried {
    pub action: Action,
    pub done: usize,
}

/// What the lookahead saw at one decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The expert's own action.
    pub expert: Action,
    /// The action taken.
    pub chosen: Action,
    /// Every action tried, the expert's first.
    pub tried: Vec<Tried>,
}

/// Counts over an episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    pub decisions: u64,
    /// Decisions with more than one action to try.
    pub choices: u64,
    /// Forked continuations run (the expert's action continues the trajectory being followed
    /// and is not forked again, except at the first choice).
    pub forks: u64,
    /// Decisions where the action taken is not the expert's.
    pub changed: u64,
}

fn expert_brains(env: &Env) -> Vec<RobotBrain> {
    (0..env.robots)
        .map(|k| RobotBrain::new(env, k, Box::new(Expert)))
        .collect()
}

/// The tasks done at the end of the episode if robot `ev.robot` takes `action` now and every
/// robot follows the expert afterwards.
fn continuation(engine: &LocalEngine<'_>, ev: &Event, action: Action) -> usize {
    let mut expert = |_k: u32| -> Box<dyn Policy> { Box::new(Expert) };
    let mut fork = engine.fork(&mut expert);
    fork.finish_event_as(ev, action, &mut Quiet);
    while fork.step(&mut Quiet) {}
    fork.world.tasks_done()
}

/// The actions decision `ev` tries, the expert's (`expert`) first: then the rule's action for
/// no task (unless `opts.home_waits` is false and the robot is home with a feasible task),
/// then the feasible tasks by the robot's own expert incentive, heaviest first.
fn candidates(
    env: &Env,
    brain: &RobotBrain,
    ev: &Event,
    expert: Action,
    opts: &Options,
) -> Vec<Action> {
    let ws = brain.workspace();
    let mut out = vec![expert];
    let none = brain.resolve(env, ev, None);
    let idle_at_home = !ws.feasible.is_empty() && is_home(env, ev.robot, &brain.state);
    if none != expert && (opts.home_waits || !idle_at_home) {
        out.push(none);
    }
    let k = opts.candidates;
    let mut tasks: Vec<(f64, u32)> = match ws.rows.first() {
        Some(row) if ws.own_row => ws
            .feasible
            .iter()
            .map(|&i| (expert_edge(env, row, i).unwrap_or(0.0), i))
            .collect(),
        _ => ws.feasible.iter().map(|&i| (0.0, i)).collect(),
    };
    tasks.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let k = if k == 0 {
        tasks.len()
    } else {
        k.min(tasks.len())
    };
    for &(_, i) in &tasks[..k] {
        if Action::Task(i) != expert {
            out.push(Action::Task(i));
        }
    }
    out
}

/// The decision among `actions` (the expert's first), each valued by `value(n, action)`: the
/// tasks its continuation completes, and whether that took a fork. The first of the most, so
/// the expert's action unless another completes more; a single action is not valued. Counts
/// the decision, the choice, the forks and a change in `stats`.
fn decide(
    expert: Action,
    actions: &[Action],
    stats: &mut Stats,
    mut value: impl FnMut(usize, Action) -> (usize, bool),
) -> Step {
    let tried: Vec<Tried> = if actions.len() == 1 {
        vec![Tried {
            action: expert,
            done: 0,
        }]
    } else {
        stats.choices += 1;
        actions
            .iter()
            .enumerate()
            .map(|(n, &action)| {
                let (done, forked) = value(n, action);
                stats.forks += u64::from(forked);
                Tried { action, done }
            })
            .collect()
    };
    let best = tried
        .iter()
        .fold(tried[0], |b, t| if t.done > b.done { *t } else { b });
    stats.decisions += 1;
    stats.changed += u64::from(best.action != expert);
    Step {
        expert,
        chosen: best.action,
        tried,
    }
}

/// Runs an episode by the lookahead. `on_step` sees the engine before each decision is
/// applied (the deciding robot's brain holds the expert's workspace of that decision), the
/// event and what was tried; `observer` times each whole decision, lookahead included.
pub fn run(
    env: &Env,
    opts: &Options,
    observer: &mut dyn Observer,
    on_step: &mut dyn FnMut(&LocalEngine<'_>, &Event, &Step),
) -> (Episode, Stats) {
    let mut engine = LocalEngine::new(env, expert_brains(env));
    let mut stats = Stats::default();
    // The tasks done at the end of the trajectory being followed (the last choice's best
    // continuation): the expert's action at the next choice continues it, so its fork can be
    // skipped (debug builds run it and check that it ends the same).
    let mut following: Option<usize> = None;
    while let Some(ev) = engine.begin_event() {
        observer.decision_started();
        let r = ev.robot as usize;
        let expert = engine.brains[r].propose(env, &ev);
        let actions = candidates(env, &engine.brains[r], &ev, expert, opts);
        let step = decide(expert, &actions, &mut stats, |n, action| match following {
            Some(done) if n == 0 => {
                debug_assert_eq!(done, continuation(&engine, &ev, action));
                (done, false)
            }
            _ => (continuation(&engine, &ev, action), true),
        });
        if step.tried.len() > 1 {
            following = step.tried.iter().map(|t| t.done).max();
        }
        observer.decision_finished();
        on_step(&engine, &ev, &step);
        engine.finish_event_as(&ev, step.chosen, observer);
    }
    let (episode, _) = engine.run(&mut Quiet);
    (episode, stats)
}

/// The lookahead's labels on the states of another policy's episode (DAgger's data: the
/// states a learner visits, labelled by its teacher). Every robot decides by its own brain's
/// policy (`brains`), and at each decision the deciding robot's choices are valued as [`run`]
/// values them (the expert's action, the rule's action for no task, the K heaviest feasible
/// tasks, and the followed policy's own action if it is none of those; every robot on the
/// expert after it): `on_step` sees the engine before the decision is applied, the event, the
/// deciding robot forked onto the expert (its workspace holds the expert's view of the
/// decision) and what was tried (`chosen` is the lookahead's choice; the engine applies the
/// followed policy's, `followed`). No continuation is reused here: the trajectory followed is
/// not the lookahead's, so every action tried is forked.
pub fn label_following(
    env: &Env,
    opts: &Options,
    brains: Vec<RobotBrain>,
    on_step: &mut dyn FnMut(&LocalEngine<'_>, &Event, &RobotBrain, &Step, Action),
) -> (Episode, Stats) {
    let mut engine = LocalEngine::new(env, brains);
    let mut stats = Stats::default();
    while let Some(ev) = engine.begin_event() {
        let r = ev.robot as usize;
        let mut expert_brain = engine.brains[r].fork(env, Box::new(Expert));
        let expert = expert_brain.propose(env, &ev);
        let followed = engine.brains[r].propose(env, &ev);
        let mut actions = candidates(env, &expert_brain, &ev, expert, opts);
        if !actions.contains(&followed) {
            actions.push(followed);
        }
        let step = decide(expert, &actions, &mut stats, |_, action| {
            (continuation(&engine, &ev, action), true)
        });
        on_step(&engine, &ev, &expert_brain, &step, followed);
        engine.finish_event_as(&ev, followed, &mut Quiet);
    }
    let (episode, _) = engine.run(&mut Quiet);
    (episode, stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;

    fn env_of(preset: Preset, tasks: usize, robots: u32, seed: u64) -> Env {
        let s = preset.generate(tasks, robots, seed);
        Env::new(&s)
    }

    #[test]
    fn the_lookahead_never_completes_fewer_tasks_than_the_expert_and_its_steps_are_consistent() {
        let mut gained = 0;
        for seed in 0..6 {
            let env = env_of(Preset::Bigcam, 20, 4, seed);
            let expert = crate::local::run(&env, expert_brains(&env), &mut Quiet);
            let mut last_best = 0;
            let mut checked = 0;
            let mut changed = 0;
            let (episode, stats) = run(
                &env,
                &Options {
                    candidates: 0,
                    ..Options::default()
                },
                &mut Quiet,
                &mut |_, _, step| {
                    if step.tried.len() > 1 {
                        let best = step.tried.iter().map(|t| t.done).max().expect("tried");
                        // The expert's action continues the trajectory the last decision chose.
                        if last_best > 0 {
                            assert_eq!(step.tried[0].done, last_best, "{step:?}");
                        }
                        assert_eq!(step.tried[0].action, step.expert);
                        let chosen = step.tried.iter().find(|t| t.action == step.chosen);
                        assert_eq!(chosen.expect("the chosen action was tried").done, best);
                        if step.chosen != step.expert {
                            assert!(best > step.tried[0].done);
                            changed += 1;
                        }
                        last_best = best;
                        checked += 1;
                    }
                },
            );
            assert!(checked > 0);
            assert_eq!(episode.world.tasks_done(), last_best, "seed {seed}");
            assert!(episode.world.tasks_done() >= expert.world.tasks_done());
            gained += episode.world.tasks_done() - expert.world.tasks_done();
            assert_eq!(stats.decisions as usize, episode.decisions.len());
            assert_eq!((stats.choices, stats.changed), (checked, changed));
            // Every action tried but the followed trajectory's (its expert action) is a fork.
            assert!(stats.forks >= stats.choices && stats.forks > 0);
        }
        // On these worlds the lookahead finds better plans than the expert's.
        assert!(gained > 0, "the lookahead gained nothing on six worlds");
    }

    /// `lookahead-busy` never tries a wait or retirement at home while a task is feasible,
    /// unless it is the expert's own action, and still never completes fewer tasks than the
    /// expert; the plain lookahead tries such waits on the same worlds (so the option is what
    /// keeps them out).
    #[test]
    fn the_busy_lookahead_tries_no_wait_at_home_the_expert_would_not_make() {
        let idle = |a: Action| matches!(a, Action::Wait { .. } | Action::Retire);
        let (mut plain_waits, mut busy_choices) = (0, 0);
        for seed in 0..4 {
            let env = env_of(Preset::Bigcam, 24, 6, seed);
            let expert = crate::local::run(&env, expert_brains(&env), &mut Quiet);
            for home_waits in [true, false] {
                let opts = Options {
                    candidates: 3,
                    home_waits,
                };
                let (episode, _) = run(&env, &opts, &mut Quiet, &mut |engine, ev, step| {
                    let brain = &engine.brains[ev.robot as usize];
                    let at_home = !brain.workspace().feasible.is_empty()
                        && is_home(&env, ev.robot, &brain.state);
                    let waits = step.tried[1..]
                        .iter()
                        .filter(|t| at_home && idle(t.action))
                        .count();
                    if home_waits {
                        plain_waits += waits;
                    } else {
                        assert_eq!(waits, 0, "seed {seed}: {step:?}");
                        busy_choices += usize::from(step.tried.len() > 1);
                    }
                });
                assert!(episode.world.tasks_done() >= expert.world.tasks_done());
            }
        }
        assert!(
            plain_waits > 0,
            "the plain lookahead never tried a wait at home"
        );
        assert!(busy_choices > 0);
    }

    #[test]
    fn lookahead_names_parse_and_print_back() {
        for (name, candidates, home_waits) in [
            ("lookahead", 8, true),
            ("lookahead:0", 0, true),
            ("lookahead-busy", 8, false),
            ("lookahead-busy:4", 4, false),
        ] {
            let opts = Options::parse(name).expect("parses").expect("a lookahead");
            assert_eq!((opts.candidates, opts.home_waits), (candidates, home_waits));
            assert_eq!(Options::parse(&opts.name()), Ok(Some(opts)));
        }
        for other in ["expert", "lookaheads", "lookahead-busyx", "look"] {
            assert_eq!(Options::parse(other), Ok(None), "{other}");
        }
        for bad in ["lookahead:", "lookahead:x", "lookahead-busy:-1"] {
            assert_eq!(Options::parse(bad), Err(BadCount), "{bad}");
        }
    }

    #[test]
    fn on_a_world_with_releases_failures_and_a_comm_range_the_lookahead_stays_exact() {
        for seed in 0..3 {
            let mut s = Preset::Capamtd.generate(25, 4, seed);
            crate::variant::release_online(&mut s, 0.4, seed);
            s.failures = vec![
                crate::scenario::FailureSpec {
                    robot: 1,
                    time: None,
                    event: Some(6),
                },
                crate::scenario::FailureSpec {
                    robot: 3,
                    time: Some(200.0),
                    event: None,
                },
            ];
            s.validate().expect("a valid variant");
            let env = Env::new(&s);
            assert!(!env.releases.is_empty() && env.comm_range.is_some());
            let expert = crate::local::run(&env, expert_brains(&env), &mut Quiet);
            let mut last_best = None;
            let (episode, _) = run(
                &env,
                &Options {
                    candidates: 0,
                    ..Options::default()
                },
                &mut Quiet,
                &mut |_, _, step| {
                    if step.tried.len() > 1 {
                        if let Some(best) = last_best {
                            assert_eq!(step.tried[0].done, best, "seed {seed}: {step:?}");
                        }
                        last_best = step.tried.iter().map(|t| t.done).max();
                    }
                },
            );
            assert_eq!(Some(episode.world.tasks_done()), last_best, "seed {seed}");
            assert!(episode.world.tasks_done() >= expert.world.tasks_done());
            assert_eq!(episode.world.failures().len(), 2, "seed {seed}");
        }
    }

    #[test]
    fn a_fork_continues_exactly_as_the_engine_would() {
        let env = env_of(Preset::Bigcam, 30, 5, 3);
        let whole = crate::local::run(&env, expert_brains(&env), &mut Quiet);
        let mut engine = LocalEngine::new(&env, expert_brains(&env));
        for _ in 0..12 {
            assert!(engine.step(&mut Quiet));
        }
        let mut expert = |_k: u32| -> Box<dyn Policy> { Box::new(Expert) };
        let (rest, _) = engine.fork(&mut expert).run(&mut Quiet);
        assert_eq!(rest.decisions[..], whole.decisions[12..]);
        assert_eq!(rest.world.done_at, whole.world.done_at);
        // Mid-event, as the lookahead forks: after the arrival and the first exchange.
        let ev = engine.begin_event().expect("an event");
        let action = engine.brains[ev.robot as usize].propose(&env, &ev);
        let mut fork = engine.fork(&mut expert);
        fork.finish_event_as(&ev, action, &mut Quiet);
        let (rest, _) = fork.run(&mut Quiet);
        assert_eq!(rest.decisions[..], whole.decisions[12..]);
        assert_eq!(rest.world.done_at, whole.world.done_at);
    }
    #[test]
    fn labels_on_another_policys_states_follow_that_policy_and_value_its_choices() {
        use crate::decision::BuiltinPolicy;
        for seed in 0..3 {
            let env = env_of(Preset::Bigcam, 20, 4, seed);
            let brains = |p: BuiltinPolicy| -> Vec<RobotBrain> {
                (0..env.robots)
                    .map(|k| RobotBrain::new(&env, k, p.instantiate(seed, k)))
                    .collect()
            };
            // Following the expert: its own episode, and the expert's action at every decision
            // is valued at what that episode completes.
            let own = crate::local::run(&env, brains(BuiltinPolicy::Expert), &mut Quiet);
            let mut choices = 0;
            let (episode, stats) = label_following(
                &env,
                &Options {
                    candidates: 0,
                    ..Options::default()
                },
                brains(BuiltinPolicy::Expert),
                &mut |_, _, expert_brain, step, followed| {
                    assert_eq!(followed, step.expert);
                    assert!(expert_brain.workspace().open.len() <= env.num_tasks());
                    if step.tried.len() > 1 {
                        assert_eq!(step.tried[0].done, own.world.tasks_done(), "{step:?}");
                        let best = step.tried.iter().map(|t| t.done).max().expect("tried");
                        let chosen = step.tried.iter().find(|t| t.action == step.chosen);
                        assert_eq!(chosen.expect("tried").done, best);
                        choices += 1;
                    }
                },
            );
            assert!(choices > 0);
            assert_eq!(episode.decisions, own.decisions, "seed {seed}");
            assert_eq!(stats.decisions as usize, own.decisions.len());
            // No continuation is reused: at least two forks per choice.
            assert_eq!(stats.choices, choices);
            assert!(stats.forks >= 2 * stats.choices);
            // Following Feas-Rnd: its own episode; its action is always one of those tried,
            // valued exactly as a fork that takes it and then runs the expert.
            let rnd = crate::local::run(&env, brains(BuiltinPolicy::FeasRnd), &mut Quiet);
            let mut checked = 0;
            let (episode, _) = label_following(
                &env,
                &Options {
                    candidates: 2,
                    ..Options::default()
                },
                brains(BuiltinPolicy::FeasRnd),
                &mut |engine, ev, _, step, followed| {
                    let t = step.tried.iter().find(|t| t.action == followed);
                    let t = t.expect("the followed action is tried");
                    if step.tried.len() > 1 {
                        assert_eq!(t.done, continuation(engine, ev, followed));
                        checked += 1;
                    }
                },
            );
            assert!(checked > 0);
            assert_eq!(episode.decisions, rnd.decisions, "seed {seed}");
        }
    }
}
