//! SPEC 7.3 (robot failures), rule by rule, on small hand-made scenarios through the public API
//! of the core.

mod support;

use mrta_common::decision::Expert;
use mrta_common::env::Env;
use mrta_common::geom::Point;
use mrta_common::local::{LocalEngine, Quiet};
use mrta_common::result::{FailureOutcome, Provenance};
use mrta_common::robot::RobotBrain;
use mrta_common::scenario::{FailureSpec, Scenario};

/// Depot at the origin; speed 0.01 km/s (0.1 km takes 10 s), range 4, capacity 6. Tasks are
/// (x, y, demand, deadline).
fn scenario(tasks: &[(f64, f64, u32, f64)], robots: u32, failures: Vec<FailureSpec>) -> Scenario {
    let tasks: Vec<_> = tasks
        .iter()
        .map(|&(x, y, d, t)| (x, y, d, t, 0.0))
        .collect();
    let mut s = support::scenario(&tasks, robots);
    s.failures = failures;
    s.validate().expect("hand-made failures are valid");
    s
}

fn at_time(robot: u32, t: f64) -> FailureSpec {
    FailureSpec {
        robot,
        time: Some(t),
        event: None,
    }
}

fn at_event(robot: u32, e: u64) -> FailureSpec {
    FailureSpec {
        robot,
        time: None,
        event: Some(e),
    }
}

type Log = Vec<(f64, u32, String, Option<u32>)>;

fn entry(
    time: f64,
    robot: u32,
    action: &str,
    task: Option<u32>,
) -> (f64, u32, String, Option<u32>) {
    (time, robot, action.to_string(), task)
}

/// The log and the result's failures of the expert on `s`.
fn run(s: &Scenario) -> (Log, Vec<FailureOutcome>, Vec<bool>) {
    let env = Env::new(s);
    let brains = (0..env.robots)
        .map(|k| RobotBrain::new(&env, k, Box::new(Expert)))
        .collect();
    let episode = mrta_common::local::run(&env, brains, &mut Quiet);
    let result = episode.result(Provenance::new("local", vec![], 0, s));
    let log = result
        .decisions
        .iter()
        .map(|d| (d.time, d.robot, d.action.clone(), d.task))
        .collect();
    let done = result.tasks.iter().map(|t| t.done).collect();
    (log, result.failures, done)
}

fn outcome(robot: u32, time: Option<f64>, event: u64) -> FailureOutcome {
    FailureOutcome { robot, time, event }
}

/// Two tasks, each of which one robot serves alone (demand 6 = capacity): 0.5 km out (50 s)
/// and 0.1 km out (10 s).
const TWO_TASKS: [(f64, f64, u32, f64); 2] = [(0.5, 0.0, 6, 1000.0), (0.0, 0.1, 6, 1000.0)];

/// Without failures robot 0 serves the far task, robot 1 the near one, then retires.
#[test]
fn without_failures_each_robot_serves_one_task() {
    let (log, failures, done) = run(&scenario(&TWO_TASKS, 2, vec![]));
    assert_eq!(
        log,
        [
            entry(0.0, 0, "task", Some(1)),
            entry(0.0, 1, "task", Some(2)),
            entry(10.0, 1, "depot", None),
            entry(20.0, 1, "retire", None),
            entry(50.0, 0, "depot", None),
        ]
    );
    assert!(failures.is_empty());
    assert_eq!(done, [true, true]);
}

/// A failure by time on a leg: robot 0 stops at t_f = 20 s, 0.2 km out, never arrives and
/// delivers nothing. It happens just before the first event at or after 20 s (robot 1's, back
/// at the depot), and robot 1, which now holds robot 0's failure record (no payload on its
/// way), re-plans task 1 instead of retiring, and serves it.
#[test]
fn a_failure_on_a_leg_is_re_planned_by_the_peer() {
    let (log, failures, done) = run(&scenario(&TWO_TASKS, 2, vec![at_time(0, 20.0)]));
    assert_eq!(
        log,
        [
            entry(0.0, 0, "task", Some(1)),
            entry(0.0, 1, "task", Some(2)),
            entry(10.0, 1, "depot", None),
            entry(20.0, 1, "task", Some(1)),
            entry(70.0, 1, "depot", None),
        ]
    );
    assert_eq!(failures, [outcome(0, Some(20.0), 3)]);
    assert_eq!(done, [true, true], "task 1 served by robot 1 at 70 s");
    // Robot 1 fails at 5 s on its way to task 2: its arrival at 10 s never comes, and robot 0
    // serves task 2 after task 1.
    let (log, failures, done) = run(&scenario(&TWO_TASKS, 2, vec![at_time(1, 5.0)]));
    assert_eq!(
        log,
        [
            entry(0.0, 0, "task", Some(1)),
            entry(0.0, 1, "task", Some(2)),
            entry(50.0, 0, "depot", None),
            entry(100.0, 0, "task", Some(2)),
            entry(110.0, 0, "depot", None),
        ]
    );
    assert_eq!(failures, [outcome(1, Some(5.0), 2)]);
    assert_eq!(done, [true, true]);
}

/// The failure given back by event index (3: after three decisions are logged) gives the same
/// log: t_f is then the time of the event that would have been decision 3 (robot 1's at 20 s).
#[test]
fn a_failure_by_event_index_replays_a_failure_by_time() {
    let (by_time, _, _) = run(&scenario(&TWO_TASKS, 2, vec![at_time(0, 20.0)]));
    let (by_event, failures, done) = run(&scenario(&TWO_TASKS, 2, vec![at_event(0, 3)]));
    assert_eq!(by_event, by_time);
    assert_eq!(failures, [outcome(0, Some(20.0), 3)]);
    assert_eq!(done, [true, true]);
}

/// Event 0: robot 0 fails at t = 0 at the depot, before deciding anything; robot 1 is the only
/// one to decide, and serves both tasks.
#[test]
fn a_failure_before_the_first_decision() {
    let (log, failures, done) = run(&scenario(&TWO_TASKS, 2, vec![at_event(0, 0)]));
    assert!(
        log.iter().all(|d| d.1 == 1),
        "robot 0 never decides: {log:?}"
    );
    assert_eq!(failures, [outcome(0, Some(0.0), 0)]);
    assert_eq!(done, [true, true]);
}

/// A failure that never comes (the episode ends first) does nothing and is listed with no
/// time and the number of decisions logged.
#[test]
fn a_failure_after_the_end_is_listed_as_not_applied() {
    let (plain, _, _) = run(&scenario(&TWO_TASKS, 2, vec![]));
    for failure in [at_time(1, 1e6), at_event(1, 1000)] {
        let (log, failures, _) = run(&scenario(&TWO_TASKS, 2, vec![failure]));
        assert_eq!(log, plain);
        assert_eq!(failures, [outcome(1, None, plain.len() as u64)]);
    }
}

/// The end check at an event's time comes after the failures due before that event: robot 1
/// (retired at once: nothing for it) fails at 15 s, before robot 0's return at 20 s, where the
/// episode ends (the task was served at 10 s); the failure is applied and listed.
#[test]
fn failures_due_before_the_last_event_are_applied_before_the_end_check() {
    let s = scenario(&[(0.1, 0.0, 6, 100.0)], 2, vec![at_time(1, 15.0)]);
    let (log, failures, done) = run(&s);
    assert_eq!(
        log,
        [
            entry(0.0, 0, "task", Some(1)),
            entry(0.0, 1, "retire", None),
            entry(10.0, 0, "depot", None),
        ]
    );
    assert_eq!(done, [true]);
    assert_eq!(failures, [outcome(1, Some(15.0), 3)]);
}

/// Failures due before the same event are applied in order of t_f, then robot id; a robot's
/// record at every other robot becomes the failure record (no target, its position at t_f,
/// range and payload 0, retired, stamp (t_f, +inf)), which no later merge replaces.
#[test]
fn failures_before_one_event_apply_in_order_and_supersede_every_record() {
    let tasks = [
        (0.5, 0.0, 2, 1000.0),
        (0.0, 0.5, 2, 1000.0),
        (0.3, 0.4, 2, 1000.0),
    ];
    let s = scenario(
        &tasks,
        4,
        vec![at_time(2, 20.0), at_event(1, 4), at_time(0, 20.0)],
    );
    let env = Env::new(&s);
    let brains = (0..env.robots)
        .map(|k| RobotBrain::new(&env, k, Box::new(Expert)))
        .collect();
    let mut engine = LocalEngine::new(&env, brains);
    let mut steps = 0;
    while engine.world.failures().is_empty() && engine.step(&mut Quiet) {
        steps += 1;
    }
    assert_eq!(
        steps, 4,
        "the initial decisions, then the failures before decision 4"
    );
    let order: Vec<(u32, f64)> = engine
        .world
        .failures()
        .iter()
        .map(|f| (f.robot, f.time))
        .collect();
    // Robots 0 and 2 at 20 s (by id), then robot 1 at the time of decision 4 (>= 20 s: the
    // first arrival).
    assert_eq!(order[..2], [(0, 20.0), (2, 20.0)]);
    assert_eq!(order[2].0, 1);
    assert!(order[2].1 >= 20.0, "{order:?}");
    for f in engine.world.failures() {
        let record = engine.brains[3].know.robots[f.robot as usize];
        assert_eq!(record.target, None);
        assert_eq!(record.dest, f.at);
        assert_eq!((record.departure, record.arrival), (f.time, f.time));
        assert_eq!(
            (record.range_after, record.payload, record.retired),
            (0.0, 0, true)
        );
        assert_eq!((record.stamp.time, record.stamp.event), (f.time, i64::MAX));
        assert!(engine.world.is_down(f.robot as usize));
    }
    // Robot 0 was on its way to a task at 20 s: it stopped on the leg, short of the task.
    let stopped = engine.world.failures()[0].at;
    assert!(
        stopped.dist(Point::new(0.0, 0.0)) > 0.0 && stopped.dist(Point::new(0.0, 0.0)) < 0.5,
        "{stopped:?}"
    );
    while engine.step(&mut Quiet) {}
    assert!(
        engine.decisions[steps..].iter().all(|d| d.robot == 3),
        "only robot 3 decides"
    );
    let record = engine.brains[3].know.robots[0];
    assert_eq!(
        record.stamp.event,
        i64::MAX,
        "still the failure record at the end"
    );
}

/// A failed robot takes part in no exchange: with a limited comm range, a robot that fails at
/// the depot is never in range of anyone, though it stands where everyone passes.
#[test]
fn a_failed_robot_is_in_nobodys_range() {
    let mut s = scenario(&TWO_TASKS, 2, vec![at_event(0, 0)]);
    s.comm_range = Some(0.05);
    let env = Env::new(&s);
    let brains = (0..env.robots)
        .map(|k| RobotBrain::new(&env, k, Box::new(Expert)))
        .collect();
    let mut engine = LocalEngine::new(&env, brains);
    while engine.step(&mut Quiet) {}
    // Robot 0's own knowledge never heard of robot 1's plan (no exchange reached it).
    assert_eq!(
        engine.brains[0].know.robots[1].stamp.event, -1,
        "only the initial record"
    );
    assert!(engine.decisions.iter().all(|d| d.robot == 1));
}

/// Refusals name the field: a robot index beyond the team, a robot that fails twice, neither
/// or both of time and event, a time that is not finite and > 0.
#[test]
fn bad_failures_are_refused_naming_the_field() {
    let base = scenario(&TWO_TASKS, 2, vec![]);
    let cases = [
        (
            vec![at_time(2, 1.0)],
            "failures[0].robot: must be a robot index below robots.count (2), got 2",
        ),
        (
            vec![at_time(1, 1.0), at_event(1, 3)],
            "failures[1].robot: robot 1 fails twice (first at failures[0])",
        ),
        (
            vec![FailureSpec {
                robot: 0,
                time: None,
                event: None,
            }],
            "failures[0]: must give exactly one of time and event",
        ),
        (
            vec![FailureSpec {
                robot: 0,
                time: Some(1.0),
                event: Some(1),
            }],
            "failures[0]: must give exactly one of time and event",
        ),
        (
            vec![at_time(0, 0.0)],
            "failures[0].time: must be finite and > 0, got 0",
        ),
        (
            vec![at_time(0, f64::INFINITY)],
            "failures[0].time: must be finite and > 0, got inf",
        ),
    ];
    for (failures, message) in cases {
        let mut s = base.clone();
        s.failures = failures;
        assert_eq!(s.validate().expect_err(message).to_string(), message);
    }
    let text = base.to_json().replace(
        "\"comm_range\": null",
        "\"comm_range\": null, \"failures\": [{\"robot\": 1, \"event\": 7}, {\"robot\": 0, \"time\": 2.5}]",
    );
    let parsed = Scenario::from_json(&text).expect("valid");
    assert_eq!(parsed.failures, [at_event(1, 7), at_time(0, 2.5)]);
    assert_eq!(
        Scenario::from_json(&parsed.to_json()).expect("round trip"),
        parsed
    );
    assert!(
        !base.to_json().contains("failures"),
        "not written when empty"
    );
}
