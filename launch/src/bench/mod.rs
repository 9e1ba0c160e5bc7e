//! `mrta bench`: medians measured on this machine, never asserted in tests.
//!
//! The machine may be shared and noisy: every figure is a median over repetitions, and the
//! comparisons worth quoting are ratios measured in the same run.

pub mod episode;
pub mod matching;
pub mod peer;
pub mod swarm;
pub mod wire;

use anyhow::{bail, Context};

use crate::cli::{BenchArgs, BenchWhat};

/// Parses `50x6,100x12` into (tasks, robots) pairs.
pub fn parse_sizes(s: &str) -> anyhow::Result<Vec<(usize, u32)>> {
    s.split(',')
        .map(|part| {
            let (t, r) = part
                .trim()
                .split_once('x')
                .with_context(|| format!("--sizes: {part:?} is not TASKSxROBOTS"))?;
            let tasks: usize = t
                .parse()
                .with_context(|| format!("--sizes: bad task count in {part:?}"))?;
            let robots: u32 = r
                .parse()
                .with_context(|| format!("--sizes: bad robot count in {part:?}"))?;
            if tasks == 0 || robots == 0 {
                bail!("--sizes: {part:?} needs at least one task and one robot");
            }
            if tasks > mrta_common::scenario::MAX_TASKS
                || robots > mrta_common::scenario::MAX_ROBOTS
            {
                bail!(
                    "--sizes: {part:?} is over the bounds of a scenario ({} tasks, {} robots)",
                    mrta_common::scenario::MAX_TASKS,
                    mrta_common::scenario::MAX_ROBOTS
                );
            }
            Ok((tasks, robots))
        })
        .collect()
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let sizes = parse_sizes(&args.sizes)?;
    let all = args.what == BenchWhat::All;
    println!(
        "mrta bench on {} core(s); medians over repetitions; machine may be shared\n",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    if all || args.what == BenchWhat::Decision {
        for phase in [episode::Phase::Middle, episode::Phase::Start] {
            let rows = episode::decisions(&sizes, args.reps, phase);
            println!("{}", episode::decision_table(&rows, phase));
            if args.peer && phase == episode::Phase::Start {
                println!("{}", peer::table(&rows, args.reps));
            }
        }
    }
    if all || args.what == BenchWhat::Episode {
        println!(
            "{}",
            episode::episode_table(&episode::episodes(&sizes, args.reps.div_ceil(6)))
        );
    }
    if all || args.what == BenchWhat::Matching {
        println!("{}", matching::table(&matching::run(args.reps)));
    }
    if all || args.what == BenchWhat::Topology {
        // The operator depends on the task count only: the robots of --sizes are ignored.
        let mut tasks: Vec<usize> = sizes.iter().map(|&(t, _)| t).collect();
        tasks.dedup();
        println!(
            "{}",
            mrta_common::topology::bench::table(&mrta_common::topology::bench::run(
                &tasks,
                args.reps.div_ceil(6)
            ))
        );
    }
    if all || args.what == BenchWhat::Wire {
        println!("{}", wire::table(&wire::run(args.reps)));
    }
    // Not part of `all`: it starts hundreds of processes and takes minutes at the large sizes.
    if args.what == BenchWhat::Swarm {
        let opts = crate::swarm::SwarmOptions {
            robot_program: args.robot_program.clone(),
            ..Default::default()
        };
        for preset in mrta_common::preset::Preset::ALL {
            let rows = swarm::bench(preset, &sizes, 0, 3, &args.policy, &opts)?;
            println!("{}", swarm::bench_table(&rows));
        }
    }
    Ok(())
}
