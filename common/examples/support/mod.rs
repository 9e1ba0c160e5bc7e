//! What the examples share: their arguments and the benchmarks' expert team.

use mrta_common::env::Env;
use mrta_common::local::LocalEngine;
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;
use mrta_common::Scenario;

/// Positional argument `n` as a whole number, or `default` when it is not given.
pub fn arg(n: usize, default: u64) -> u64 {
    std::env::args().nth(n).map_or(default, |a| {
        a.parse()
            .unwrap_or_else(|_| panic!("argument {n}: {a:?} is not a whole number"))
    })
}

/// The scenario `mrta bench decision` times: the bigcam preset, seed 1.
pub fn bench_scenario(tasks: usize, robots: u32) -> Scenario {
    Preset::Bigcam.generate(tasks, robots, 1)
}

/// The local engine with an expert team (run seed 0, as `mrta bench decision`).
pub fn expert_engine(env: &Env) -> LocalEngine<'_> {
    LocalEngine::new(env, RobotBrain::experts(env, 0))
}
