//! Held-out evaluation: completion rates of policies on the same unseen scenarios.

use mrta_common::env::Env;
use mrta_common::local;
use mrta_common::robot::RobotBrain;
use mrta_common::scenario::Scenario;
use mrta_policy::{PolicySpec, Sampling};
use serde::{Deserialize, Serialize};

/// First seed of the held-out scenarios: far from the training (0..) and validation seeds
/// (`mrta train` refuses counts that would make the ranges meet; PPO rollouts start at
/// 2 000 000, so at most 1 000 000 held-out scenarios stay apart from them).
pub const HELD_OUT_SEED: u64 = 1_000_000;
/// First seed of the validation scenarios (loss curve).
pub const VALIDATION_SEED: u64 = 500_000;

/// Mean and (population) standard deviation of per-scenario completion rates, in percent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub policy: String,
    pub mean: f64,
    pub std: f64,
    pub scenarios: usize,
}

impl Stats {
    pub fn of(policy: &str, rates: &[f64]) -> Stats {
        let n = rates.len().max(1) as f64;
        let mean = rates.iter().sum::<f64>() / n;
        let var = rates.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
        Stats {
            policy: policy.to_string(),
            mean,
            std: var.sqrt(),
            scenarios: rates.len(),
        }
    }
}

impl std::fmt::Display for Stats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {:.2} % +- {:.2} over {} scenarios",
            self.policy, self.mean, self.std, self.scenarios
        )
    }
}

/// The completion rate (percent) of one local episode per scenario, every robot running
/// `spec`, seeded with `seed`.
pub fn completion(spec: &PolicySpec, scenarios: &[Scenario], seed: u64) -> Vec<f64> {
    scenarios
        .iter()
        .map(|scenario| {
            let env = Env::new(scenario);
            let brains = (0..env.robots)
                .map(|k| RobotBrain::new(&env, k, spec.instantiate(seed, k)))
                .collect();
            let episode = local::run(&env, brains, &mut local::Quiet);
            let done = episode.world.done_at.iter().filter(|d| d.is_some()).count();
            100.0 * done as f64 / episode.world.done_at.len().max(1) as f64
        })
        .collect()
}

/// [`completion`] of the policy `value` (`expert`, `feas-rnd`, a file), summarised.
pub fn evaluate(value: &str, scenarios: &[Scenario], seed: u64) -> anyhow::Result<Stats> {
    let spec = PolicySpec::parse(value, Sampling::default())?;
    Ok(Stats::of(value, &completion(&spec, scenarios, seed)))
}
