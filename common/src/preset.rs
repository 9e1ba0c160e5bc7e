//! The two presets of SPEC 1 and a seeded generator for them.

use std::fmt;
use std::str::FromStr;

use crate::rng::{StableRng, Stream};
use crate::scenario::{RobotsSpec, Scenario, TaskSpec, SCENARIO_FORMAT};

/// A scenario family from one of the source papers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// BiG-CAM: tau in [165, 550], capacity 6, unlimited communication.
    Bigcam,
    /// CAPAM-TD: tau in [150, 600], capacity 5, communication range 0.1 km.
    Capamtd,
}

/// The fixed parameters of a preset.
#[derive(Clone, Copy, Debug)]
pub struct PresetParams {
    pub deadline_lo: f64,
    pub deadline_hi: f64,
    pub capacity: u32,
    pub comm_range: Option<f64>,
    pub tasks: usize,
    pub robots: u32,
}

pub const SPEED: f64 = 0.01;
pub const MAX_RANGE: f64 = 4.0;
pub const DEMAND_MAX: u64 = 10;

impl Preset {
    pub const ALL: [Preset; 2] = [Preset::Bigcam, Preset::Capamtd];

    pub fn params(self) -> PresetParams {
        match self {
            Preset::Bigcam => PresetParams {
                deadline_lo: 165.0,
                deadline_hi: 550.0,
                capacity: 6,
                comm_range: None,
                tasks: 50,
                robots: 6,
            },
            Preset::Capamtd => PresetParams {
                deadline_lo: 150.0,
                deadline_hi: 600.0,
                capacity: 5,
                comm_range: Some(0.1),
                tasks: 50,
                robots: 6,
            },
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Preset::Bigcam => "bigcam",
            Preset::Capamtd => "capamtd",
        }
    }

    /// Draws a scenario: depot, then each task's x, y, demand, deadline in task order, all from
    /// the scenario stream of `seed`. The order of draws is part of the format's stability.
    pub fn generate(self, tasks: usize, robots: u32, seed: u64) -> Scenario {
        let p = self.params();
        let mut rng = StableRng::new(seed, Stream::Scenario);
        let depot = [rng.unit(), rng.unit()];
        let tasks = (0..tasks)
            .map(|_| {
                let x = rng.unit();
                let y = rng.unit();
                let demand = 1 + rng.below(DEMAND_MAX) as u32;
                let deadline = rng.uniform(p.deadline_lo, p.deadline_hi);
                TaskSpec {
                    x,
                    y,
                    demand,
                    deadline,
                    release: 0.0,
                }
            })
            .collect();
        Scenario {
            format: SCENARIO_FORMAT.to_string(),
            depot,
            tasks,
            robots: RobotsSpec {
                count: robots,
                speed: SPEED,
                max_range: MAX_RANGE,
                capacity: p.capacity,
                overrides: Vec::new(),
            },
            comm_range: p.comm_range,
            failures: Vec::new(),
            withheld: None,
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown preset {s:?}; known: bigcam, capamtd"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_scenarios_are_valid_and_follow_the_preset() {
        for preset in Preset::ALL {
            let p = preset.params();
            let s = preset.generate(200, 9, 42);
            s.validate().expect("generated scenario is valid");
            assert_eq!(s.tasks.len(), 200);
            assert_eq!(s.robots.count, 9);
            assert_eq!(s.comm_range, p.comm_range);
            for t in &s.tasks {
                assert!((0.0..1.0).contains(&t.x) && (0.0..1.0).contains(&t.y));
                assert!((1..=10).contains(&t.demand));
                assert!((p.deadline_lo..p.deadline_hi).contains(&t.deadline));
            }
            assert!(s.tasks.iter().any(|t| t.demand == 1));
            assert!(s.tasks.iter().any(|t| t.demand == 10));
        }
    }

    #[test]
    fn same_seed_same_bytes_other_seed_other_scenario() {
        let a = Preset::Bigcam.generate(50, 6, 7).to_json();
        let b = Preset::Bigcam.generate(50, 6, 7).to_json();
        let c = Preset::Bigcam.generate(50, 6, 8).to_json();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
