//! The plan file (`mrta-ct-plan/1`) and its replay under the world rules.
//!
//! A plan is one list of stops per robot. Robot k starts at the depot at t = 0, full, and goes
//! through its stops in order: it arrives at a stop no earlier than the previous stop's arrival
//! plus the travel time (`Env::arrival`, the world's own arithmetic), and may wait. At the depot
//! (node 0) it refills range and payload. At task i it delivers `deliver` units out of its
//! payload; they count only if it arrives by the task's deadline. Range is checked as the world
//! checks a feasible task (SPEC 3): the leg plus the way back must fit in the range left before
//! the leg. A task is done iff the units delivered by its deadline reach its demand.
//!
//! [`replay`] refuses a plan that breaks a rule (too early, out of range, more than the payload,
//! more units to a task than its demand, an unknown node) and otherwise counts the tasks done:
//! that count, not a solver's claim, is what a plan file's `tasks_done` must say.

use mrta_common::env::Env;
use mrta_common::geom::Point;
use serde::{Deserialize, Serialize};

/// The format tag of a plan file.
pub const PLAN_FORMAT: &str = "mrta-ct-plan/1";

/// One stop of a robot's route: node 0 is the depot, node i >= 1 is task i.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stop {
    pub node: u32,
    /// Arrival time, s.
    pub arrive: f64,
    /// Units delivered at a task (0 at the depot).
    pub deliver: u32,
}

/// The plan file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub format: String,
    /// Tasks done when the plan is replayed under the world rules.
    pub tasks_done: usize,
    /// Whether the solver proved that no plan completes more tasks.
    pub optimal: bool,
    /// The solver's upper bound on the tasks any plan completes (= tasks_done when optimal).
    pub bound: usize,
    /// Wall time of the solve, s.
    pub seconds: f64,
    /// `routes[k]`: robot k's stops, in order.
    pub routes: Vec<Vec<Stop>>,
}

impl Plan {
    pub fn to_json(&self) -> String {
        // Plain data with derived impls: serializing cannot fail.
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    pub fn from_json(text: &str) -> Result<Plan, String> {
        let plan: Plan = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if plan.format != PLAN_FORMAT {
            return Err(format!(
                "format: expected \"{PLAN_FORMAT}\", got \"{}\"",
                plan.format
            ));
        }
        Ok(plan)
    }
}

/// Why a plan breaks the world rules. Robots and stops are 0-based indices into `routes`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("the plan has {got} routes, the scenario {want} robots")]
    Robots { got: usize, want: usize },
    #[error(
        "robot {robot} stop {stop}: node {node} is neither the depot nor a task (1..={tasks})"
    )]
    Node {
        robot: usize,
        stop: usize,
        node: u32,
        tasks: usize,
    },
    #[error(
        "robot {robot} stop {stop}: arrives at {arrive} s, before it can (earliest {earliest} s)"
    )]
    TooEarly {
        robot: usize,
        stop: usize,
        arrive: f64,
        earliest: f64,
    },
    #[error("robot {robot} stop {stop}: task {node} is out of range (leg {leg} km + way back {back} km > {left} km left)")]
    Range {
        robot: usize,
        stop: usize,
        node: u32,
        leg: f64,
        back: f64,
        left: f64,
    },
    #[error("robot {robot} stop {stop}: delivers {deliver} units with {payload} on board")]
    Payload {
        robot: usize,
        stop: usize,
        deliver: u32,
        payload: u32,
    },
    #[error("robot {robot} stop {stop}: delivers {deliver} units at the depot")]
    DepotDelivery {
        robot: usize,
        stop: usize,
        deliver: u32,
    },
    #[error("task {task}: the plan delivers {delivered} units, its demand is {demand}")]
    OverDelivery {
        task: u32,
        delivered: u64,
        demand: u32,
    },
}

/// What a replay gives.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    pub tasks_done: usize,
    /// `done[i - 1]`: task i's demand arrived by its deadline.
    pub done: Vec<bool>,
    /// Units delivered by the deadline, per task.
    pub on_time: Vec<u64>,
}

/// Replays `routes` under the world rules of `env` (see the module doc).
pub fn replay(env: &Env, routes: &[Vec<Stop>]) -> Result<Replay, PlanError> {
    let n = env.num_tasks();
    if routes.len() != env.robots as usize {
        return Err(PlanError::Robots {
            got: routes.len(),
            want: env.robots as usize,
        });
    }
    let mut on_time = vec![0u64; n];
    let mut total = vec![0u64; n];
    for (robot, route) in routes.iter().enumerate() {
        let k = robot as u32;
        let values = *env.robot(k);
        let mut at: Point = env.depot;
        let mut t = 0.0f64;
        let mut range = values.max_range;
        let mut payload = values.capacity;
        for (stop, s) in route.iter().enumerate() {
            if s.node as usize > n {
                return Err(PlanError::Node {
                    robot,
                    stop,
                    node: s.node,
                    tasks: n,
                });
            }
            let to = if s.node == 0 {
                env.depot
            } else {
                env.task(s.node).pos
            };
            let leg = at.dist(to);
            let earliest = env.arrival(k, t, leg);
            if s.arrive.is_nan() || s.arrive < earliest {
                return Err(PlanError::TooEarly {
                    robot,
                    stop,
                    arrive: s.arrive,
                    earliest,
                });
            }
            if s.node == 0 {
                if s.deliver != 0 {
                    return Err(PlanError::DepotDelivery {
                        robot,
                        stop,
                        deliver: s.deliver,
                    });
                }
                range = values.max_range;
                payload = values.capacity;
            } else {
                let task = env.task(s.node);
                // The world's feasibility test, in its arithmetic (SPEC 3).
                if leg + task.to_depot > range {
                    return Err(PlanError::Range {
                        robot,
                        stop,
                        node: s.node,
                        leg,
                        back: task.to_depot,
                        left: range,
                    });
                }
                range -= leg;
                if s.deliver > payload {
                    return Err(PlanError::Payload {
                        robot,
                        stop,
                        deliver: s.deliver,
                        payload,
                    });
                }
                payload -= s.deliver;
                let idx = s.node as usize - 1;
                total[idx] += u64::from(s.deliver);
                if s.arrive <= task.deadline {
                    on_time[idx] += u64::from(s.deliver);
                }
            }
            at = to;
            t = s.arrive;
        }
    }
    for (idx, &d) in total.iter().enumerate() {
        if d > u64::from(env.tasks[idx].demand) {
            return Err(PlanError::OverDelivery {
                task: idx as u32 + 1,
                delivered: d,
                demand: env.tasks[idx].demand,
            });
        }
    }
    let done: Vec<bool> = on_time
        .iter()
        .zip(&env.tasks)
        .map(|(&d, t)| d >= u64::from(t.demand))
        .collect();
    Ok(Replay {
        tasks_done: done.iter().filter(|&&d| d).count(),
        done,
        on_time,
    })
}

/// Sets every stop's arrival to the earliest the world allows (no waiting): a plan's tasks and
/// deliveries only gain from arriving earlier, since deadlines are upper limits only.
pub fn earliest_arrivals(env: &Env, routes: &mut [Vec<Stop>]) {
    for (k, route) in (0u32..).zip(routes) {
        let mut at = env.depot;
        let mut t = 0.0;
        for s in route.iter_mut() {
            let to = if s.node == 0 {
                env.depot
            } else {
                env.task(s.node).pos
            };
            s.arrive = env.arrival(k, t, at.dist(to));
            at = to;
            t = s.arrive;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_common::scenario::{RobotsSpec, Scenario, TaskSpec, SCENARIO_FORMAT};

    /// Depot at the origin; task 1 at 1 km east (100 s away), demand 4, deadline 150 s; task 2
    /// at 1 km north, demand 2, deadline 90 s (unreachable in time); range 2.5 km, capacity 3.
    fn env() -> Env {
        Env::new(&Scenario {
            format: SCENARIO_FORMAT.into(),
            depot: [0.0, 0.0],
            tasks: vec![
                TaskSpec {
                    x: 1.0,
                    y: 0.0,
                    demand: 4,
                    deadline: 150.0,
                    release: 0.0,
                },
                TaskSpec {
                    x: 0.0,
                    y: 1.0,
                    demand: 2,
                    deadline: 90.0,
                    release: 0.0,
                },
            ],
            robots: RobotsSpec {
                count: 2,
                speed: 0.01,
                max_range: 2.5,
                capacity: 3,
                overrides: Vec::new(),
            },
            comm_range: None,
            failures: Vec::new(),
            withheld: None,
        })
    }

    fn stop(node: u32, arrive: f64, deliver: u32) -> Stop {
        Stop {
            node,
            arrive,
            deliver,
        }
    }

    #[test]
    fn two_robots_complete_a_task_together_and_waiting_is_allowed() {
        let e = env();
        let routes = vec![
            vec![stop(1, 100.0, 3), stop(0, 200.0, 0)],
            vec![stop(1, 130.0, 1)],
        ];
        let r = replay(&e, &routes).expect("valid");
        assert_eq!(r.tasks_done, 1);
        assert_eq!(r.done, vec![true, false]);
        // One unit short: not done.
        let short = vec![vec![stop(1, 100.0, 3)], vec![]];
        assert_eq!(replay(&e, &short).expect("valid").tasks_done, 0);
    }

    #[test]
    fn late_units_do_not_count() {
        let e = env();
        let routes = vec![vec![stop(1, 100.0, 3)], vec![stop(1, 151.0, 1)]];
        let r = replay(&e, &routes).expect("valid");
        assert_eq!(r.tasks_done, 0);
        assert_eq!(r.on_time, vec![3, 0]);
        // Task 2 cannot be reached by 90 s: the delivery is made, and counts nothing.
        let r = replay(&e, &[vec![stop(2, 100.0, 2)], vec![]]).expect("valid");
        assert_eq!(r.tasks_done, 0);
    }

    #[test]
    fn rule_breaking_plans_are_refused() {
        let e = env();
        assert!(matches!(
            replay(&e, &[vec![stop(1, 99.0, 1)], vec![]]),
            Err(PlanError::TooEarly { .. })
        ));
        assert!(matches!(
            replay(&e, &[vec![stop(1, f64::NAN, 1)], vec![]]),
            Err(PlanError::TooEarly { .. })
        ));
        // 1 km out, then 1.41 km to task 2 and 1 km back: 3.41 km > 2.5 km.
        assert!(matches!(
            replay(&e, &[vec![stop(1, 100.0, 1), stop(2, 300.0, 1)], vec![]]),
            Err(PlanError::Range { stop: 1, .. })
        ));
        // With a depot stop between, range and payload are refilled.
        assert!(replay(
            &e,
            &[
                vec![stop(1, 100.0, 3), stop(0, 200.0, 0), stop(2, 400.0, 1)],
                vec![]
            ]
        )
        .is_ok());
        assert!(matches!(
            replay(&e, &[vec![stop(1, 100.0, 3), stop(1, 100.0, 1)], vec![]]),
            Err(PlanError::Payload { .. })
        ));
        assert!(matches!(
            replay(&e, &[vec![stop(1, 100.0, 3)], vec![stop(1, 100.0, 2)]]),
            Err(PlanError::OverDelivery { task: 1, .. })
        ));
        assert!(matches!(
            replay(&e, &[vec![stop(3, 100.0, 1)], vec![]]),
            Err(PlanError::Node { node: 3, .. })
        ));
        assert!(matches!(
            replay(&e, &[vec![stop(0, 0.0, 1)], vec![]]),
            Err(PlanError::DepotDelivery { .. })
        ));
        assert!(matches!(
            replay(&e, &[vec![]]),
            Err(PlanError::Robots { got: 1, want: 2 })
        ));
    }

    #[test]
    fn earliest_arrivals_follow_the_world_clock_and_the_file_round_trips() {
        let e = env();
        let mut routes = vec![vec![stop(1, 0.0, 3), stop(0, 0.0, 0)], vec![]];
        earliest_arrivals(&e, &mut routes);
        assert_eq!(routes[0][0].arrive, e.arrival(0, 0.0, 1.0));
        assert_eq!(routes[0][1].arrive, e.arrival(0, routes[0][0].arrive, 1.0));
        let plan = Plan {
            format: PLAN_FORMAT.into(),
            tasks_done: 0,
            optimal: false,
            bound: 1,
            seconds: 0.5,
            routes,
        };
        assert_eq!(Plan::from_json(&plan.to_json()).expect("parse"), plan);
        let wrong = plan.to_json().replace(PLAN_FORMAT, "mrta-ct-plan/0");
        assert!(Plan::from_json(&wrong)
            .expect_err("format")
            .contains("format"));
    }
}
