//! Each rule of docs/spec.md on small hand-made scenarios, through the public API of the core.

use mrta_common::decision::{Expert, Scripted};
use mrta_common::env::{Env, Target};
use mrta_common::local::{LocalEngine, Quiet};
use mrta_common::robot::RobotBrain;
use mrta_common::scenario::{RobotsSpec, Scenario, TaskSpec, SCENARIO_FORMAT};
use mrta_common::world::{Action, World};

/// Depot at the origin; speed 0.01 km/s so 0.1 km takes 10 s.
fn scenario(tasks: &[(f64, f64, u32, f64)], robots: u32, capacity: u32) -> Scenario {
    let s = Scenario {
        format: SCENARIO_FORMAT.to_string(),
        depot: [0.0, 0.0],
        tasks: tasks
            .iter()
            .map(|&(x, y, demand, deadline)| TaskSpec {
                x,
                y,
                demand,
                deadline,
                release: 0.0,
            })
            .collect(),
        robots: RobotsSpec {
            count: robots,
            speed: 0.01,
            max_range: 4.0,
            capacity,
            overrides: Vec::new(),
        },
        comm_range: None,
        failures: Vec::new(),
        withheld: None,
    };
    s.validate().expect("hand-made scenario is valid");
    s
}

fn scripted(env: &Env, scripts: Vec<Vec<Option<u32>>>) -> Vec<RobotBrain> {
    scripts
        .into_iter()
        .enumerate()
        .map(|(k, s)| RobotBrain::new(env, k as u32, Box::new(Scripted::new(s))))
        .collect()
}

fn experts(env: &Env) -> Vec<RobotBrain> {
    (0..env.robots)
        .map(|k| RobotBrain::new(env, k, Box::new(Expert)))
        .collect()
}

fn log(decisions: &[mrta_common::result::Decision]) -> Vec<(f64, u32, String, Option<u32>)> {
    decisions
        .iter()
        .map(|d| (d.time, d.robot, d.action.clone(), d.task))
        .collect()
}

#[test]
fn a_delivery_after_the_deadline_delivers_nothing() {
    // Task 1 is 50 s away with deadline 40; task 2 keeps the episode going.
    let s = scenario(&[(0.5, 0.0, 3, 40.0), (0.0, 0.1, 1, 500.0)], 1, 6);
    let env = Env::new(&s);
    let mut world = World::new(&env);
    let ev = world.next_event(&env).expect("first event");
    assert_eq!((ev.time, ev.robot), (0.0, 0));
    // The decision rules would never send it (not feasible), so drive the world directly.
    let mut brain = RobotBrain::new(&env, 0, Box::new(Expert));
    brain.begin(&env, &ev);
    assert_eq!(
        brain.propose(&env, &ev),
        Action::Task(2),
        "task 1 is infeasible"
    );
    world.apply(&env, 0, Action::Task(1));
    let ev = world.next_event(&env).expect("arrival");
    assert_eq!(ev.time, 50.0);
    let a = ev.task_arrival.expect("arrival at a task");
    assert_eq!((a.task, a.delivered, a.remaining), (1, 0, 3));
    assert_eq!(world.remaining[0], 3);
    assert_eq!(world.robots[0].payload, 6, "nothing left the robot");
    assert_eq!(world.done_at[0], None);
}

#[test]
fn a_delivery_on_the_deadline_counts() {
    let s = scenario(&[(0.5, 0.0, 3, 50.0), (0.0, 0.1, 1, 500.0)], 1, 6);
    let env = Env::new(&s);
    let mut world = World::new(&env);
    world.next_event(&env).expect("first event");
    world.apply(&env, 0, Action::Task(1));
    let a = world
        .next_event(&env)
        .and_then(|e| e.task_arrival)
        .expect("arrival");
    assert_eq!((a.delivered, a.remaining), (3, 0));
    assert_eq!(world.done_at[0], Some(50.0));
}

#[test]
fn two_robots_partial_deliveries_complete_a_task() {
    // Demand 10, capacity 6: robot 0 brings 6, robot 1 the other 4.
    let s = scenario(&[(0.3, 0.0, 10, 500.0)], 2, 6);
    let env = Env::new(&s);
    let brains = scripted(&env, vec![vec![Some(1)], vec![Some(1)]]);
    let (ep, brains) = LocalEngine::new(&env, brains).run(&mut Quiet);
    let log = log(&ep.decisions);
    assert_eq!(log[0], (0.0, 0, "task".into(), Some(1)));
    assert_eq!(
        log[1],
        (0.0, 1, "task".into(), Some(1)),
        "4 units still open"
    );
    assert_eq!(ep.world.done_at[0], Some(30.0));
    assert_eq!(ep.world.remaining[0], 0);
    // Both arrive at t = 30 (robot 0 first, by seq): 6 then 4.
    assert_eq!(
        ep.world.robots[0].payload + ep.world.robots[1].payload,
        12 - 10
    );
    assert_eq!(brains[1].know.tasks[0].remaining, 0);
}

#[test]
fn a_depot_visit_refills() {
    // One robot, capacity 6, demand 10: task, depot (empty), task again, depot, retire.
    let s = scenario(&[(0.3, 0.4, 10, 500.0)], 1, 6);
    let env = Env::new(&s);
    let mut engine = LocalEngine::new(&env, experts(&env));
    let mut seen_refill = false;
    while let Some(ev) = engine.begin_event() {
        let robot = &engine.world.robots[0];
        if robot.location() == env.depot && ev.time > 0.0 {
            assert_eq!(robot.range, env.max_range);
            assert_eq!(robot.payload, env.capacity);
            seen_refill = true;
        }
        engine.finish_event(&ev, &mut Quiet);
    }
    let actions: Vec<String> = engine.decisions.iter().map(|d| d.action.clone()).collect();
    // The arrival that completes the task is itself a decision (back to the depot); the episode
    // ends at the next event, everything being done.
    assert_eq!(actions, ["task", "depot", "task", "depot"]);
    assert!(seen_refill);
    // 0.5 km each way: at the task at 50 s, back at 100 s, at the task again at 150 s.
    assert_eq!(engine.world.done_at[0], Some(150.0));
    assert_eq!(
        engine.world.robots[0].range,
        4.0 - 0.5 - 0.5,
        "refilled at 100 s"
    );
}

#[test]
fn a_home_robot_without_a_task_waits_for_the_next_event_then_retires() {
    let s = scenario(&[(0.3, 0.4, 10, 500.0)], 2, 6);
    let env = Env::new(&s);
    // Robot 1 proposes nothing while a task is feasible: it waits until robot 0 arrives (50 s).
    let brains = scripted(&env, vec![vec![Some(1)], vec![None, None, None]]);
    let (ep, _) = LocalEngine::new(&env, brains).run(&mut Quiet);
    let log = log(&ep.decisions);
    assert_eq!(log[0], (0.0, 0, "task".into(), Some(1)));
    assert_eq!(log[1], (0.0, 1, "wait".into(), None));
    // At 50 s robot 0 decides first (lower seq), then robot 1, which waits again until 100 s.
    assert_eq!(log[2], (50.0, 0, "depot".into(), None));
    assert_eq!(log[3], (50.0, 1, "wait".into(), None));
    assert_eq!(
        log[4],
        (100.0, 0, "retire".into(), None),
        "script exhausted, home"
    );
    // Robot 1 decides at 100 s with no event left after it: its wait becomes a retirement.
    assert_eq!(log[5], (100.0, 1, "retire".into(), None));
    assert_eq!(log.len(), 6);
    assert!(ep.world.robots.iter().all(|r| r.retired));
}

#[test]
fn a_home_robot_with_nothing_feasible_retires() {
    // The only task cannot be reached before its deadline.
    let s = scenario(&[(0.9, 0.0, 1, 10.0)], 1, 6);
    let env = Env::new(&s);
    let ep = mrta_common::local::run(&env, experts(&env), &mut Quiet);
    assert_eq!(log(&ep.decisions), [(0.0, 0, "retire".to_string(), None)]);
}

#[test]
fn the_episode_ends_when_every_task_is_done_or_late() {
    let s = scenario(&[(0.1, 0.0, 1, 500.0)], 3, 6);
    let env = Env::new(&s);
    let ep = mrta_common::local::run(&env, experts(&env), &mut Quiet);
    // Robot 0 takes the task; 1 and 2 have nothing open and retire; at 10 s robot 0 completes
    // it and decides (depot); the episode ends before its next event, at 20 s.
    let log = log(&ep.decisions);
    assert_eq!(log.len(), 4, "{log:?}");
    assert_eq!(log[3], (10.0, 0, "depot".to_string(), None));
    assert_eq!(ep.world.now(), 10.0);
    assert_eq!(ep.world.done_at[0], Some(10.0));
}

#[test]
fn the_comm_range_keeps_a_far_robots_choice_unknown_until_an_exchange() {
    // Two tasks far apart in opposite directions; 0.1 km range.
    let mut s = scenario(
        &[
            (0.6, 0.0, 2, 500.0),
            (-0.6, 0.0, 2, 500.0),
            (0.6, 0.1, 2, 500.0),
        ],
        2,
        6,
    );
    s.comm_range = Some(0.1);
    let env = Env::new(&s);
    let mut engine = LocalEngine::new(&env, experts(&env));
    // t = 0: both at the depot, in range of each other.
    for _ in 0..2 {
        assert!(engine.step(&mut Quiet));
    }
    let first = engine.brains[0].know.robots[0];
    assert_eq!(
        engine.brains[1].know.robots[0], first,
        "at the depot they talked"
    );
    assert_ne!(
        engine.decisions[0].task, engine.decisions[1].task,
        "they split the tasks"
    );
    // Robot 0 arrives at its task (1.2 km from robot 1) and chooses again: unknown to robot 1.
    let ev = engine.begin_event().expect("arrival");
    assert_eq!(ev.robot, engine.decisions[0].robot);
    engine.finish_event(&ev, &mut Quiet);
    let r0 = engine.brains[0].know.robots[0];
    assert!(r0.stamp.newer_than(&first.stamp));
    assert_eq!(
        engine.brains[1].know.robots[0], first,
        "robot 1 still has the t = 0 record"
    );
    // With unlimited range the same choice is known at once.
    let mut s2 = s.clone();
    s2.comm_range = None;
    let env2 = Env::new(&s2);
    let mut engine2 = LocalEngine::new(&env2, experts(&env2));
    for _ in 0..3 {
        assert!(engine2.step(&mut Quiet));
    }
    assert_eq!(
        engine2.brains[1].know.robots[0],
        engine2.brains[0].know.robots[0]
    );
}

/// SPEC 3 on a whole episode with a 0.1 km range: after step 1 the deciding robot holds the
/// current record of every robot in range, and robots out of range do go stale.
#[test]
fn an_exchange_brings_the_current_record_of_every_robot_in_range() {
    let s = mrta_common::preset::Preset::Capamtd.generate(50, 6, 5);
    let env = Env::new(&s);
    let mut engine = LocalEngine::new(&env, experts(&env));
    let (mut in_range_later, mut stale) = (0, 0);
    while let Some(ev) = engine.begin_event() {
        let r = ev.robot as usize;
        let here = engine.brains[r].position(ev.time);
        for k in 0..engine.brains.len() {
            if k == r {
                continue;
            }
            let theirs = engine.brains[k].know.robots[k];
            let mine = engine.brains[r].know.robots[k];
            if env.in_comm_range(here, engine.brains[k].position(ev.time)) {
                assert_eq!(
                    mine, theirs,
                    "event {}: robot {r} in range of {k}",
                    ev.index
                );
                in_range_later += usize::from(ev.time > 0.0);
            } else if mine != theirs {
                stale += 1;
            }
        }
        engine.finish_event(&ev, &mut Quiet);
    }
    assert!(in_range_later > 0, "robots met after t = 0");
    assert!(stale > 0, "the range filter kept something unknown");
}

#[test]
fn outstanding_demand_counts_a_delivery_under_way_once() {
    // Demand 10; robot 0 leaves with 6 at t = 0. Robot 1 (knowing it) sees 4 outstanding and
    // goes too; robot 2 sees 10 - 6 - 6 < 0 -> nothing open and retires.
    let s = scenario(&[(0.3, 0.0, 10, 500.0)], 3, 6);
    let env = Env::new(&s);
    let brains = scripted(&env, vec![vec![Some(1)], vec![Some(1)], vec![Some(1)]]);
    let mut engine = LocalEngine::new(&env, brains);
    assert!(engine.step(&mut Quiet));
    let ev = engine.begin_event().expect("robot 1 at t = 0");
    engine.finish_event(&ev, &mut Quiet);
    assert_eq!(engine.brains[1].workspace().outstanding, [4]);
    assert_eq!(engine.decisions[1].task, Some(1));
    let ev = engine.begin_event().expect("robot 2 at t = 0");
    engine.finish_event(&ev, &mut Quiet);
    assert_eq!(engine.brains[2].workspace().outstanding, [0]);
    assert_eq!(engine.decisions[2].action, "retire");
    // Merging the same records again does not count them twice.
    let k = engine.brains[0].know.clone();
    engine.brains[2].know.merge(&k);
    engine.brains[2].know.merge(&k);
    let mut u = Vec::new();
    engine.brains[2].know.outstanding(&mut u);
    assert_eq!(u, [0]);
}

#[test]
fn the_tie_break_makes_identical_robots_at_t0_take_different_tasks() {
    // Four identical tasks on a circle around the depot; four identical robots, each deciding on
    // the initial knowledge alone (no one knows another's choice). Each solves the same bigraph
    // with itself as row 0: without the tie-break every weight is equal and every robot would
    // take the same task.
    let r = 0.2;
    let tasks: Vec<(f64, f64, u32, f64)> = (0..4)
        .map(|j| {
            let a = std::f64::consts::FRAC_PI_2 * j as f64;
            (r * a.cos(), r * a.sin(), 6, 400.0)
        })
        .collect();
    let mut s = scenario(&tasks, 4, 6);
    // Make the four tasks exactly equidistant so that the weights tie exactly.
    for t in &mut s.tasks {
        let (x, y) = (t.x, t.y);
        t.x = if x.abs() > 0.1 { x.signum() * r } else { 0.0 };
        t.y = if y.abs() > 0.1 { y.signum() * r } else { 0.0 };
    }
    let env = Env::new(&s);
    let mut world = World::new(&env);
    let ev = world.next_event(&env).expect("t = 0");
    let mut chosen: Vec<u32> = (0..4)
        .map(|k| {
            let mut brain = RobotBrain::new(&env, k, Box::new(Expert));
            let ev = mrta_common::world::Event { robot: k, ..ev };
            match brain.propose(&env, &ev) {
                Action::Task(i) => i,
                other => panic!("robot {k} took {other:?}"),
            }
        })
        .collect();
    chosen.sort_unstable();
    chosen.dedup();
    assert_eq!(chosen, [1, 2, 3, 4]);
}

#[test]
fn the_robots_own_state_matches_the_worlds_truth() {
    for preset in mrta_common::preset::Preset::ALL {
        let s = preset.generate(40, 5, 11);
        let env = Env::new(&s);
        let mut engine = LocalEngine::new(&env, experts(&env));
        while let Some(ev) = engine.begin_event() {
            let r = ev.robot as usize;
            assert_eq!(engine.brains[r].state, engine.world.robots[r]);
            engine.finish_event(&ev, &mut Quiet);
        }
        for (b, w) in engine.brains.iter().zip(&engine.world.robots) {
            assert_eq!(b.state.range, w.range);
            assert_eq!(b.state.payload, w.payload);
            assert!(b.state.range >= -1e-12, "no robot overdraws its range");
        }
        let _ = Target::Depot;
    }
}
