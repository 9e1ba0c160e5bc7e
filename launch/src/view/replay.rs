//! What a result file implies, by replaying its decision log through the world of SPEC 2: each
//! robot's legs (departure, arrival, target), what every arrival delivered, and who was in
//! range of whom at each event. Nothing needs adding to the result file: the scenario and the
//! decisions fix all of it. A log that does not replay is refused.

use mrta_common::channel;
use mrta_common::env::{Env, Target};
use mrta_common::files::sha256_hex;
use mrta_common::result::{Episode, FailureOutcome, RunResult, RESULT_FORMAT};
use mrta_common::scenario::FailAt;
use mrta_common::world::{Action, World};
use mrta_common::Scenario;

/// One leg of a robot, as the world ran it.
#[derive(Clone, Debug, PartialEq)]
pub struct Leg {
    /// The index in the decision log of the decision that started it.
    pub decision: usize,
    pub robot: u32,
    pub departure: f64,
    pub arrival: f64,
    pub target: Target,
    /// What the arrival did: `None` if the episode ended first; at a task, the units delivered
    /// (0 when late or the task was already done); at the depot, 0 (the robot refilled).
    pub delivered: Option<u32>,
}

/// An episode as the viewer draws it.
#[derive(Clone, Debug)]
pub struct Replay {
    /// Every leg, in decision-log order.
    pub legs: Vec<Leg>,
    /// Per decision, the robots in the decider's comm range (ascending), when the range is
    /// limited; empty when it is unlimited (everyone is in range at every event).
    pub peers: Vec<Vec<u32>>,
    /// The comm range the episode ran with (the result's, which may override the scenario's).
    pub comm_range: Option<f64>,
    /// Failures applied (SPEC 7.3): robot and t_f, in the order applied.
    pub failures: Vec<(u32, f64)>,
}

/// Why a result cannot be shown with a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("its format is {0:?}, expected {want:?}", want = RESULT_FORMAT)]
    Format(String),
    #[error(
        "it was not produced from this scenario: it names scenario SHA-256 {result}, the \
         scenario (with the result's comm range, {comm}) has {scenario}"
    )]
    Foreign {
        result: String,
        scenario: String,
        comm: String,
    },
    #[error("its comm range is not valid: {0}")]
    CommRange(String),
    #[error("decision {index} does not replay: {why}")]
    Decision { index: usize, why: String },
    #[error("the log stops after {decisions} decisions, but the episode goes on (next: robot {robot} at t = {time} s)")]
    Truncated {
        decisions: usize,
        robot: u32,
        time: f64,
    },
    #[error("the replayed episode disagrees with the file: {0}")]
    Outcome(String),
    #[error("its failures (SPEC 7.3) do not replay: the file lists {listed}, the world applied {applied}")]
    Failures { listed: String, applied: String },
}

fn decision_error(index: usize, why: impl Into<String>) -> ReplayError {
    ReplayError::Decision {
        index,
        why: why.into(),
    }
}

/// The action a logged decision stands for at event `ev`, checked against the scenario.
fn action_of(
    env: &Env,
    index: usize,
    d: &mrta_common::result::Decision,
    wait_until: Option<f64>,
) -> Result<Action, ReplayError> {
    let no_task = |name: &str| match d.task {
        None => Ok(()),
        Some(i) => Err(decision_error(
            index,
            format!("action {name} names task {i}"),
        )),
    };
    match d.action.as_str() {
        "task" => match d.task {
            Some(i) if i >= 1 && i as usize <= env.num_tasks() => Ok(Action::Task(i)),
            Some(i) => Err(decision_error(
                index,
                format!(
                    "task {i} does not exist (the scenario has {})",
                    env.num_tasks()
                ),
            )),
            None => Err(decision_error(index, "action task without a task")),
        },
        "depot" => no_task("depot").map(|()| Action::Depot),
        "wait" => {
            no_task("wait")?;
            match wait_until {
                Some(until) => Ok(Action::Wait { until }),
                None => Err(decision_error(
                    index,
                    "a wait with no later event pending (the engine logs that as retire)",
                )),
            }
        }
        "retire" => no_task("retire").map(|()| Action::Retire),
        other => Err(decision_error(index, format!("unknown action {other:?}"))),
    }
}

/// Replays `result`'s decision log on `scenario`. Refuses a result of another scenario (by the
/// SHA-256 it names), a log whose events are not the world's next events, one that stops
/// early, and one whose outcome (tasks done, when, what remains) is not the file's.
///
/// Failures (SPEC 7.3): the scenario's own apply as it says; a failure the file lists that the
/// scenario does not schedule (one the swarm observed) is given back as `{robot, event}`. The
/// failures the world applies must be the file's.
pub fn replay(scenario: &Scenario, result: &RunResult) -> Result<Replay, ReplayError> {
    if result.format != RESULT_FORMAT {
        return Err(ReplayError::Format(result.format.clone()));
    }
    // The scenario as run: `mrta run --comm-range` may have overridden the file's range.
    let mut as_run = scenario.clone();
    as_run.comm_range = result.produced_by.comm_range;
    as_run
        .validate()
        .map_err(|e| ReplayError::CommRange(e.to_string()))?;
    let sha = sha256_hex(as_run.to_json().as_bytes());
    if sha != result.produced_by.scenario_sha256 {
        return Err(ReplayError::Foreign {
            result: result.produced_by.scenario_sha256.clone(),
            scenario: sha,
            comm: as_run
                .comm_range
                .map_or("unlimited".into(), |c| format!("{c} km")),
        });
    }
    let env = Env::new(&as_run);
    let mut world = World::new(&env);
    for f in &result.failures {
        if f.time.is_some() && !as_run.failures.iter().any(|s| s.robot == f.robot) {
            world.schedule_failure(f.robot, FailAt::Event(f.event));
        }
    }
    let mut legs: Vec<Leg> = Vec::new();
    // Per robot, its leg under way (an index into `legs`).
    let mut under_way: Vec<Option<usize>> = vec![None; env.robots as usize];
    let mut peers = Vec::new();
    let mut in_range = Vec::new();
    for (index, d) in result.decisions.iter().enumerate() {
        let Some(ev) = world.next_event(&env) else {
            return Err(decision_error(index, "the episode had already ended"));
        };
        if ev.robot != d.robot || ev.time.to_bits() != d.time.to_bits() {
            return Err(decision_error(
                index,
                format!(
                    "the log has robot {} at t = {} s, the world's next event is robot {} at t = {} s",
                    d.robot, d.time, ev.robot, ev.time
                ),
            ));
        }
        let r = ev.robot as usize;
        if let Some(leg) = under_way[r].take() {
            let leg = &mut legs[leg];
            leg.delivered = Some(match (leg.target, ev.task_arrival) {
                (Target::Task(i), Some(a)) if a.task == i => a.delivered,
                (Target::Depot, None) => 0,
                _ => return Err(decision_error(index, "an arrival the world did not make")),
            });
        }
        if env.comm_range.is_some() {
            let robots = &world.robots;
            let here = robots[r].leg.position(ev.time);
            channel::peers_in_range(
                &env,
                r,
                robots.len(),
                here,
                |k| (!world.is_down(k)).then(|| robots[k].leg.position(ev.time)),
                &mut in_range,
            );
            peers.push(in_range.iter().map(|&k| k as u32).collect());
        }
        let action = action_of(&env, index, d, ev.wait_until)?;
        world.apply(&env, ev.robot, action);
        let target = match action {
            Action::Task(i) => Target::Task(i),
            Action::Depot => Target::Depot,
            Action::Wait { .. } | Action::Retire => continue,
        };
        under_way[r] = Some(legs.len());
        legs.push(Leg {
            decision: index,
            robot: ev.robot,
            departure: ev.time,
            arrival: world.robots[r].leg.arrival,
            target,
            delivered: None,
        });
    }
    let decisions = result.decisions.len();
    if let Some(ev) = world.next_event(&env) {
        return Err(ReplayError::Truncated {
            decisions,
            robot: ev.robot,
            time: ev.time,
        });
    }
    check_outcome(&world, result)?;
    let mut outcome = Episode {
        world,
        decisions: Vec::new(),
    }
    .result(result.produced_by.clone())
    .failures;
    let listed = |f: &[FailureOutcome]| {
        let all: Vec<String> = f
            .iter()
            .map(|f| match f.time {
                Some(t) => format!("robot {} at t = {t} s before decision {}", f.robot, f.event),
                None => format!("robot {} never", f.robot),
            })
            .collect();
        if all.is_empty() {
            "none".to_string()
        } else {
            all.join(", ")
        }
    };
    // A failure the swarm observed is given back above, so the world lists it as applied.
    outcome.sort_by_key(|f| (f.time.is_none(), f.event, f.robot));
    let mut in_file = result.failures.clone();
    in_file.sort_by_key(|f| (f.time.is_none(), f.event, f.robot));
    let same = outcome.len() == in_file.len()
        && outcome.iter().zip(&in_file).all(|(a, b)| {
            a.robot == b.robot
                && a.event == b.event
                && a.time.map(f64::to_bits) == b.time.map(f64::to_bits)
        });
    if !same {
        return Err(ReplayError::Failures {
            listed: listed(&in_file),
            applied: listed(&outcome),
        });
    }
    Ok(Replay {
        legs,
        peers,
        comm_range: env.comm_range,
        failures: outcome
            .iter()
            .filter_map(|f| f.time.map(|t| (f.robot, t)))
            .collect(),
    })
}

/// The file's outcome must be the replayed world's: per task done, when and what remains; the
/// totals, the event count and the end time.
fn check_outcome(world: &World, result: &RunResult) -> Result<(), ReplayError> {
    let bad = |what: String| Err(ReplayError::Outcome(what));
    if result.tasks.len() != world.remaining.len() || result.tasks_total != world.remaining.len() {
        return bad(format!(
            "{} tasks in the file, {} in the scenario",
            result.tasks.len(),
            world.remaining.len()
        ));
    }
    for (idx, t) in result.tasks.iter().enumerate() {
        let (remaining, done_at) = (world.remaining[idx], world.done_at[idx]);
        if t.id as usize != idx + 1
            || t.remaining != remaining
            || t.done != done_at.is_some()
            || t.done_at.map(f64::to_bits) != done_at.map(f64::to_bits)
        {
            return bad(format!(
                "tasks[{idx}] (task {}): the file says done {}, done_at {:?}, remaining {}; the \
                 replay gives done {}, done_at {done_at:?}, remaining {remaining}",
                t.id,
                t.done,
                t.done_at,
                t.remaining,
                done_at.is_some()
            ));
        }
    }
    if result.tasks_done != world.tasks_done() {
        return bad(format!(
            "tasks_done {}, the replay gives {}",
            result.tasks_done,
            world.tasks_done()
        ));
    }
    if result.events != result.decisions.len() as u64 || result.end_time != world.now() {
        return bad(format!(
            "events {} and end_time {} s, the replay gives {} and {} s",
            result.events,
            result.end_time,
            result.decisions.len(),
            world.now()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_common::decision::BuiltinPolicy;
    use mrta_common::preset::Preset;

    fn episode(preset: Preset, tasks: usize, robots: u32, seed: u64) -> (Scenario, RunResult) {
        let s = preset.generate(tasks, robots, seed);
        let (r, _) = crate::run::run_local(&s, BuiltinPolicy::Expert, seed);
        (s, r)
    }

    #[test]
    fn legs_are_the_decisions_that_move_with_the_worlds_arrivals() {
        let (s, r) = episode(Preset::Bigcam, 30, 4, 3);
        let rep = replay(&s, &r).expect("a run replays on its own scenario");
        let moves: Vec<usize> = r
            .decisions
            .iter()
            .enumerate()
            .filter(|(_, d)| d.action == "task" || d.action == "depot")
            .map(|(n, _)| n)
            .collect();
        assert!(moves.len() > 10, "enough legs to mean something");
        assert_eq!(
            rep.legs.iter().map(|l| l.decision).collect::<Vec<_>>(),
            moves
        );
        let env = Env::new(&s);
        let mut from = [env.depot; 4];
        let mut delivered = vec![0u32; s.num_tasks()];
        for leg in &rep.legs {
            let d = &r.decisions[leg.decision];
            assert_eq!((leg.robot, leg.departure), (d.robot, d.time));
            let to = env.target_pos(leg.target);
            match leg.target {
                Target::Task(i) => assert_eq!(d.task, Some(i)),
                Target::Depot => assert_eq!(d.action, "depot"),
            }
            // SPEC 2: arrival = departure + distance / v, from where the last leg ended.
            let k = leg.robot as usize;
            assert_eq!(
                leg.arrival,
                env.arrival(leg.robot, leg.departure, from[k].dist(to))
            );
            from[k] = to;
            // The robot's next decision is at the arrival (if the episode got there).
            let next = r.decisions[leg.decision + 1..]
                .iter()
                .find(|n| n.robot == leg.robot);
            match (next, leg.delivered) {
                (Some(n), Some(_)) => assert_eq!(n.time, leg.arrival),
                (None, None) => assert!(leg.arrival >= r.end_time),
                (n, got) => panic!("leg {leg:?}: next decision {n:?}, delivered {got:?}"),
            }
            if let (Target::Task(i), Some(units)) = (leg.target, leg.delivered) {
                delivered[i as usize - 1] += units;
            }
        }
        // What the arrivals delivered is what the tasks lost.
        for (t, spec) in r.tasks.iter().zip(&s.tasks) {
            assert_eq!(delivered[t.id as usize - 1], spec.demand - t.remaining);
        }
        assert!(rep.peers.is_empty(), "unlimited range: no per-event peers");
    }

    #[test]
    fn with_a_limited_range_each_event_has_its_peers_in_range() {
        let (s, r) = episode(Preset::Capamtd, 30, 6, 1);
        assert_eq!(s.comm_range, Some(0.1));
        let rep = replay(&s, &r).expect("replays");
        assert_eq!(rep.peers.len(), r.decisions.len());
        // At t = 0 everyone is at the depot, so in range of everyone.
        assert_eq!(rep.peers[0], vec![1, 2, 3, 4, 5]);
        assert!(
            rep.peers.iter().any(|p| p.len() < 5),
            "later, some robots are out of range"
        );
        for (p, d) in rep.peers.iter().zip(&r.decisions) {
            assert!(!p.contains(&d.robot) && p.windows(2).all(|w| w[0] < w[1]));
        }
    }

    #[test]
    fn a_result_of_another_scenario_is_refused() {
        let (s, _) = episode(Preset::Bigcam, 20, 3, 1);
        let (_, other) = episode(Preset::Bigcam, 20, 3, 2);
        let err = replay(&s, &other).expect_err("foreign result");
        assert!(matches!(err, ReplayError::Foreign { .. }), "{err}");
        assert!(err.to_string().contains("not produced from this scenario"));
    }

    #[test]
    fn a_comm_range_override_is_taken_from_the_result() {
        let mut s = Preset::Bigcam.generate(20, 3, 4);
        let file = s.clone();
        s.comm_range = Some(0.2);
        let (r, _) = crate::run::run_local(&s, BuiltinPolicy::Expert, 4);
        let rep = replay(&file, &r).expect("the file's scenario, run with --comm-range");
        assert_eq!(rep.comm_range, Some(0.2));
        assert_eq!(rep.peers.len(), r.decisions.len());
    }

    #[test]
    fn a_log_that_does_not_replay_is_refused() {
        let (s, r) = episode(Preset::Bigcam, 20, 3, 5);
        let n = r.decisions.len();
        assert!(n > 6);
        let refused = |r: &RunResult| replay(&s, r).expect_err("refused").to_string();

        let mut swapped = r.clone();
        swapped.decisions.swap(3, n - 2);
        assert!(refused(&swapped).contains("does not replay"));

        let mut late = r.clone();
        late.decisions[4].time += 1e-9;
        assert!(refused(&late).contains("decision 4 does not replay"));

        let mut truncated = r.clone();
        truncated.decisions.truncate(n - 1);
        assert!(refused(&truncated).contains("the episode goes on"));

        let mut longer = r.clone();
        longer.decisions.push(r.decisions[n - 1].clone());
        assert!(refused(&longer).contains("already ended"));

        let mut nowhere = r.clone();
        let first = nowhere
            .decisions
            .iter()
            .position(|d| d.action == "task")
            .expect("a task decision");
        nowhere.decisions[first].task = Some(21);
        assert!(refused(&nowhere).contains("task 21 does not exist"));

        let mut unknown = r.clone();
        unknown.decisions[0].action = "fly".into();
        assert!(refused(&unknown).contains("unknown action"));

        let mut boasting = r.clone();
        let open = boasting
            .tasks
            .iter()
            .position(|t| !t.done)
            .expect("a task not done");
        boasting.tasks[open].done = true;
        boasting.tasks[open].done_at = Some(1.0);
        boasting.tasks_done += 1;
        assert!(refused(&boasting).contains("disagrees with the file"));

        let mut wrong_format = r.clone();
        wrong_format.format = "mrta-ct-result/0".into();
        assert!(refused(&wrong_format).contains("format"));

        // SPEC 7.3: a scenario's failures replay, and a file whose failures are not the
        // world's is refused.
        let run_on = |sc: &Scenario| crate::run::run_local(sc, BuiltinPolicy::Expert, 1).0;
        let mut fs = s.clone();
        fs.failures = vec![mrta_common::scenario::FailureSpec {
            robot: 1,
            time: Some(40.0),
            event: None,
        }];
        let fr = run_on(&fs);
        assert_eq!(fr.failures.len(), 1);
        let rep = replay(&fs, &fr).expect("the failure replays");
        assert_eq!(rep.failures, [(1, 40.0)]);
        let mut moved = fr.clone();
        moved.failures[0].event += 1;
        let err = replay(&fs, &moved).expect_err("not the world's failure");
        assert!(err.to_string().contains("do not replay"), "{err}");
        // One the scenario does not schedule (the swarm observed it) replays by event index.
        let observed = mrta_common::scenario::FailureSpec {
            robot: 2,
            time: None,
            event: Some(fr.failures[0].event + 3),
        };
        let mut both = fs.clone();
        both.failures.push(observed);
        let br = run_on(&both);
        let mut as_observed = br.clone();
        as_observed.produced_by.scenario_sha256 = fr.produced_by.scenario_sha256.clone();
        let rep = replay(&fs, &as_observed).expect("an observed failure replays");
        assert_eq!(rep.failures.len(), 2);
        assert_eq!(rep.failures[1].0, 2);
    }
}
