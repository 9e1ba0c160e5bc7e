//! Expert (BiG-MRTA) and Feas-Rnd on the variants of docs/spec.md 7.1 and 7.2, local engine,
//! the scenarios `mrta eval --cells NxM` draws (sample i: seed 10000000 + i), one core:
//!
//! `cargo run --release -p mrta-common --example variants -- [N] [M] [SAMPLES]`
//!
//! Prints one line per preset and variant: mean completion rate and its standard deviation
//! over the samples, per method. (`mrta eval --online/--fleet` does the same with any policy,
//! ONNX files included, and the paired statistics.)

use mrta_common::decision::BuiltinPolicy;
use mrta_common::env::Env;
use mrta_common::local::{run, Quiet};
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;
use mrta_common::variant::{Fleet, Variant};

fn arg(n: usize, default: u64) -> u64 {
    std::env::args()
        .nth(n)
        .and_then(|a| a.parse().ok())
        .unwrap_or(default)
}

fn main() -> Result<(), String> {
    let (tasks, robots, samples) = (arg(1, 50) as usize, arg(2, 6) as u32, arg(3, 20));
    let half = robots / 2;
    let mix: Fleet = format!(
        "{half}:speed=0.02,capacity=3,max_range=3;{}:speed=0.007,capacity=9",
        robots - half
    )
    .parse()?;
    let variants = [
        Variant::default(),
        Variant {
            online: Some(0.5),
            fleet: None,
        },
        Variant {
            online: None,
            fleet: Some(mix.clone()),
        },
        Variant {
            online: Some(0.5),
            fleet: Some(mix),
        },
    ];
    println!("{tasks}x{robots}, {samples} samples (seeds 10000000..), completion mean +- sd");
    for preset in Preset::ALL {
        for variant in &variants {
            let mut line = format!("{preset} {:<60}", format!("[{}]", variant.label()));
            for policy in [BuiltinPolicy::Expert, BuiltinPolicy::FeasRnd] {
                let rates: Vec<f64> = (0..samples)
                    .map(|i| {
                        let seed = 10_000_000 + i;
                        let mut s = preset.generate(tasks, robots, seed);
                        variant.apply(&mut s, seed)?;
                        let env = Env::new(&s);
                        let brains = (0..env.robots)
                            .map(|k| RobotBrain::new(&env, k, policy.instantiate(seed, k)))
                            .collect();
                        let ep = run(&env, brains, &mut Quiet);
                        Ok(ep.world.tasks_done() as f64 / tasks as f64)
                    })
                    .collect::<Result<_, String>>()?;
                let n = rates.len() as f64;
                let mean = rates.iter().sum::<f64>() / n;
                let sd = (rates.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
                let name = match policy {
                    BuiltinPolicy::Expert => "expert",
                    BuiltinPolicy::FeasRnd => "feas-rnd",
                };
                line += &format!("  {name} {:5.1} % +- {:4.1}", 100.0 * mean, 100.0 * sd);
            }
            println!("{line}");
        }
    }
    Ok(())
}
