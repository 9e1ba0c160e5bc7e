//! What the hand-made SPEC 7 tests share.

use mrta_common::scenario::{RobotsSpec, Scenario, TaskSpec, SCENARIO_FORMAT};

/// Depot at the origin; default speed 0.01 km/s (0.1 km takes 10 s), range 4, capacity 6.
/// Tasks are (x, y, demand, deadline, release).
pub fn scenario(tasks: &[(f64, f64, u32, f64, f64)], robots: u32) -> Scenario {
    let s = Scenario {
        format: SCENARIO_FORMAT.to_string(),
        depot: [0.0, 0.0],
        tasks: tasks
            .iter()
            .map(|&(x, y, demand, deadline, release)| TaskSpec {
                x,
                y,
                demand,
                deadline,
                release,
            })
            .collect(),
        robots: RobotsSpec {
            count: robots,
            speed: 0.01,
            max_range: 4.0,
            capacity: 6,
            overrides: Vec::new(),
        },
        comm_range: None,
        failures: Vec::new(),
        withheld: None,
    };
    s.validate().expect("hand-made scenario is valid");
    s
}
