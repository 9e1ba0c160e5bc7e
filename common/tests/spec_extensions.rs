//! SPEC 7.1 (mixed fleets) and 7.2 (tasks released online), rule by rule, on small hand-made
//! scenarios through the public API of the core.

mod support;

use mrta_common::decision::{is_home, tie_break, Expert, Row, Scripted};
use mrta_common::env::{Env, RobotValues};
use mrta_common::geom::Point;
use mrta_common::knowledge::{Stamp, TaskRecord};
use mrta_common::local::{LocalEngine, Quiet};
use mrta_common::robot::RobotBrain;
use mrta_common::scenario::{RobotOverride, Scenario};
use support::scenario;

fn with_override(mut s: Scenario, o: RobotOverride) -> Scenario {
    s.robots.overrides.push(o);
    s.validate().expect("hand-made override is valid");
    s
}

fn experts(env: &Env) -> Vec<RobotBrain> {
    (0..env.robots)
        .map(|k| RobotBrain::new(env, k, Box::new(Expert)))
        .collect()
}

type Log = Vec<(f64, u32, String, Option<u32>)>;

fn log(decisions: &[mrta_common::result::Decision]) -> Log {
    decisions
        .iter()
        .map(|d| (d.time, d.robot, d.action.clone(), d.task))
        .collect()
}

fn entry(
    time: f64,
    robot: u32,
    action: &str,
    task: Option<u32>,
) -> (f64, u32, String, Option<u32>) {
    (time, robot, action.to_string(), task)
}

fn run_experts(s: &Scenario) -> Log {
    let env = Env::new(s);
    log(&mrta_common::local::run(&env, experts(&env), &mut Quiet).decisions)
}

/// SPEC 7.2: a home robot with no feasible task waits while a release is pending (instead of
/// retiring, as SPEC 4 alone says), and takes the task once it is released.
#[test]
fn a_home_robot_waits_for_a_pending_release_instead_of_retiring() {
    let online = scenario(&[(0.1, 0.0, 2, 500.0, 100.0)], 1);
    assert_eq!(
        run_experts(&online),
        [
            entry(0.0, 0, "wait", None),
            entry(100.0, 0, "task", Some(1)),
            entry(110.0, 0, "depot", None),
        ]
    );
    // The same task from the start: taken at once.
    let offline = scenario(&[(0.1, 0.0, 2, 500.0, 0.0)], 1);
    assert_eq!(
        run_experts(&offline),
        [
            entry(0.0, 0, "task", Some(1)),
            entry(10.0, 0, "depot", None)
        ]
    );
}

/// The wait lasts until the earliest pending event (a release counts as one), and once no
/// release is pending a home robot with nothing to do retires as before.
#[test]
fn a_wait_ends_at_the_next_event_and_retirement_comes_once_no_release_is_pending() {
    let s = scenario(&[(0.1, 0.0, 1, 500.0, 0.0), (0.2, 0.0, 1, 500.0, 100.0)], 2);
    assert_eq!(
        run_experts(&s),
        [
            entry(0.0, 0, "task", Some(1)),
            // Nothing open for robot 1 (robot 0 carries the one unit): it waits for the next
            // event, robot 0's arrival.
            entry(0.0, 1, "wait", None),
            entry(10.0, 0, "depot", None),
            entry(10.0, 1, "wait", None),
            // Home, nothing open, the release pending: both wait, until 100 s.
            entry(20.0, 0, "wait", None),
            entry(20.0, 1, "wait", None),
            // The release comes first at 100 s (its seq is below every later decision's). The
            // matching gives task 2 to robot 1's row (tie-break); robot 0, home with no event
            // after it and no release pending, retires.
            entry(100.0, 0, "retire", None),
            entry(100.0, 1, "task", Some(2)),
            entry(120.0, 1, "depot", None),
        ]
    );
}

/// SPEC 7.2: a release at the same time as a decision comes first (release events are
/// numbered right after the initial decisions), so the deciding robot already knows the task,
/// with the record the release wrote: initial demand, observed at the release, stamp
/// (release, -1).
#[test]
fn a_release_at_the_time_of_a_decision_comes_before_it() {
    let tasks = [(0.5, 0.0, 1, 500.0, 0.0), (0.5, 0.1, 1, 500.0, 50.0)];
    let s = scenario(&tasks, 1);
    let env = Env::new(&s);
    assert_eq!(env.releases, [2]);
    let mut engine = LocalEngine::new(&env, experts(&env));
    let ev = engine.begin_event().expect("t = 0");
    assert!(ev.release_pending && ev.released == 0);
    assert!(!engine.brains[0].know.released[1], "not released yet");
    engine.finish_event(&ev, &mut Quiet);
    assert_eq!(engine.brains[0].workspace().open, [1], "task 2 is not open");
    let ev = engine.begin_event().expect("the arrival at 50 s");
    assert_eq!((ev.time, ev.released, ev.release_pending), (50.0, 1, false));
    assert_eq!(engine.world.released(), [2]);
    assert!(engine.brains[0].know.released[1]);
    assert_eq!(
        engine.brains[0].know.tasks[1],
        TaskRecord {
            remaining: 1,
            observed_at: 50.0,
            stamp: Stamp {
                time: 50.0,
                event: -1
            },
        }
    );
    engine.finish_event(&ev, &mut Quiet);
    assert_eq!(
        log(&engine.decisions),
        [
            entry(0.0, 0, "task", Some(1)),
            entry(50.0, 0, "task", Some(2))
        ]
    );
    // Released a moment after the decision: not seen; the robot goes home first.
    let mut later = tasks;
    later[1].4 = 50.5;
    let log = run_experts(&scenario(&later, 1));
    assert_eq!(
        log[..3],
        [
            entry(0.0, 0, "task", Some(1)),
            entry(50.0, 0, "depot", None),
            entry(100.0, 0, "task", Some(2)),
        ]
    );
}

/// Nobody sees an unreleased task: no column, no policy, no Feas-Rnd draw. An episode whose
/// only task is not released yet is not over (an unreleased task is not done).
#[test]
fn an_unreleased_task_exists_for_no_robot() {
    let s = scenario(&[(0.1, 0.0, 1, 500.0, 30.0), (0.1, 0.1, 1, 500.0, 0.0)], 1);
    let env = Env::new(&s);
    let policy = mrta_common::decision::BuiltinPolicy::FeasRnd.instantiate(3, 0);
    let brains = vec![RobotBrain::new(&env, 0, policy)];
    let mut engine = LocalEngine::new(&env, brains);
    let ev = engine.begin_event().expect("t = 0");
    engine.finish_event(&ev, &mut Quiet);
    let ws = engine.brains[0].workspace();
    assert_eq!(
        (ws.open.as_slice(), ws.feasible.as_slice()),
        (&[2][..], &[2][..])
    );
    assert_eq!(engine.decisions[0].task, Some(2));
    let (ep, _) = engine.run(&mut Quiet);
    assert_eq!(
        ep.world.done_at.iter().flatten().count(),
        2,
        "{:?}",
        log(&ep.decisions)
    );
}

/// SPEC 7.1: a fast robot's projection in another robot's bigraph uses its own speed (the time
/// of its projection through the depot, and f of its edges), max range and capacity.
#[test]
fn a_fast_robots_projection_in_another_robots_bigraph() {
    let s = with_override(
        scenario(&[(0.2, 0.0, 2, 500.0, 0.0), (0.0, 0.3, 1, 40.0, 0.0)], 2),
        RobotOverride {
            robot: 0,
            speed: Some(0.02),
            max_range: None,
            capacity: Some(2),
        },
    );
    let env = Env::new(&s);
    assert!(env.mixed);
    assert_eq!(
        *env.robot(0),
        RobotValues {
            speed: 0.02,
            max_range: 4.0,
            capacity: 2
        }
    );
    let brains = vec![
        RobotBrain::new(&env, 0, Box::new(Scripted::new(vec![Some(1)]))),
        RobotBrain::new(&env, 1, Box::new(Expert)),
    ];
    let mut engine = LocalEngine::new(&env, brains);
    assert!(engine.step(&mut Quiet));
    assert_eq!(
        engine.world.robots[0].leg.arrival, 10.0,
        "0.2 km at 0.02 km/s"
    );
    let ev = engine.begin_event().expect("robot 1 at t = 0");
    engine.finish_event(&ev, &mut Quiet);
    let ws = engine.brains[1].workspace();
    // Robot 0 carries its 2 units to task 1 (demand 2): empty, it is projected through the
    // depot at its own speed: 10 s + 0.2 km / 0.02 km/s, with its own range and capacity.
    assert_eq!(
        ws.rows[1],
        Row {
            robot: 0,
            start: Point::new(0.0, 0.0),
            time: 20.0,
            range: 4.0,
            payload: 2,
        }
    );
    // Task 2 (0.3 km away, deadline 40): robot 0's row reaches it at 20 + 15 = 35 s (at the
    // default speed it would be 50 s: no edge); robot 1's own row at 30 s.
    assert_eq!(ws.open, [2]);
    let l = 4.0 - 0.3 - 0.3;
    let alpha = 500.0;
    assert_eq!(
        ws.graph.weight(1, 0),
        Some(l * (-35.0f64 / alpha).exp() * tie_break(0, 2))
    );
    assert_eq!(
        ws.graph.weight(0, 0),
        Some(l * (-30.0f64 / alpha).exp() * tie_break(1, 2))
    );
    assert_eq!(engine.decisions[1].task, Some(2));
    // The initial robot records hold each robot's own max range and capacity.
    let first = mrta_common::knowledge::Knowledge::initial(&env);
    assert_eq!((first.robots[0].payload, first.robots[1].payload), (2, 6));
}

/// SPEC 7.1: at the depot a robot refills to its own capacity and max range, and "home"
/// compares with its own values.
#[test]
fn an_override_of_capacity_and_range_at_the_depot_refill() {
    let s = with_override(
        scenario(&[(0.3, 0.4, 4, 500.0, 0.0)], 1),
        RobotOverride {
            robot: 0,
            speed: None,
            max_range: Some(3.0),
            capacity: Some(2),
        },
    );
    let env = Env::new(&s);
    let mut engine = LocalEngine::new(&env, experts(&env));
    let mut refills = 0;
    while let Some(ev) = engine.begin_event() {
        let robot = engine.world.robots[0];
        if robot.location() == env.depot && ev.time > 0.0 {
            assert_eq!((robot.range, robot.payload), (3.0, 2), "its own values");
            assert!(is_home(&env, 0, &robot));
            refills += 1;
        }
        engine.finish_event(&ev, &mut Quiet);
    }
    assert_eq!(refills, 1);
    // 2 units per trip of 0.5 km each way: the task is done on the second trip.
    assert_eq!(
        log(&engine.decisions),
        [
            entry(0.0, 0, "task", Some(1)),
            entry(50.0, 0, "depot", None),
            entry(100.0, 0, "task", Some(1)),
            entry(150.0, 0, "depot", None),
        ]
    );
    assert_eq!(engine.world.done_at[0], Some(150.0));
    assert_eq!(engine.world.robots[0].range, 3.0 - 0.5 - 0.5);

    // Home with its own capacity 2 and nothing feasible: it retires (with the default 6 it
    // would not be home and would go to the depot).
    let unreachable = with_override(
        scenario(&[(0.9, 0.0, 1, 10.0, 0.0)], 1),
        RobotOverride {
            robot: 0,
            speed: None,
            max_range: None,
            capacity: Some(2),
        },
    );
    assert_eq!(run_experts(&unreachable), [entry(0.0, 0, "retire", None)]);
}

/// A slow robot's own feasibility uses its own speed.
#[test]
fn feasibility_uses_the_deciding_robots_speed() {
    // 0.3 km, deadline 40 s: 30 s at the default speed, 60 s at 0.005 km/s.
    let tasks = [(0.3, 0.0, 1, 40.0, 0.0)];
    let slow = with_override(
        scenario(&tasks, 1),
        RobotOverride {
            robot: 0,
            speed: Some(0.005),
            max_range: None,
            capacity: None,
        },
    );
    assert_eq!(run_experts(&slow), [entry(0.0, 0, "retire", None)]);
    assert_eq!(
        run_experts(&scenario(&tasks, 1))[0],
        entry(0.0, 0, "task", Some(1))
    );
}
