//! `mrta solve`: the offline optimum of a scenario (mrta-exact), written as a plan file.

use anyhow::Context;
use mrta_common::env::Env;
use mrta_common::files::{read_scenario, write_atomic};
use mrta_exact::{Options, Solved};

use crate::cli::SolveArgs;

/// Reads the scenario, solves it, writes the plan; everything is checked before the file is
/// written, and the file is written whole or not at all.
pub fn run(args: &SolveArgs) -> anyhow::Result<Solved> {
    let scenario = read_scenario(&args.scenario).context("--scenario")?;
    let env = Env::new(&scenario);
    let opts = Options {
        time_limit: args.time_limit,
        seed: args.seed,
        ..Options::default()
    };
    let quiet = args.quiet;
    let mut progress = |line: &str| {
        if !quiet {
            eprintln!("mrta solve: {line}");
        }
    };
    let solved = mrta_exact::solve_reporting(&env, &opts, &mut progress)
        .with_context(|| format!("--scenario {}", args.scenario.display()))?;
    let json = solved.plan.to_json();
    match &args.out {
        Some(path) => write_atomic(path, &json).context("--out")?,
        None => print!("{json}"),
    }
    if !args.quiet {
        let p = &solved.plan;
        let how = if p.optimal {
            "optimal".to_string()
        } else {
            format!("bound {}", p.bound)
        };
        eprintln!(
            "{} tasks x {} robots: tasks done {} ({how}), expert {}, {:.1} s; {} useful tasks, \
             {} trip sets{}, {} searches, {} nodes; {}",
            env.num_tasks(),
            env.robots,
            p.tasks_done,
            solved.expert_done,
            p.seconds,
            solved.useful,
            solved.trip_sets,
            if solved.complete { "" } else { " (not all)" },
            solved.searches,
            solved.nodes,
            solved.status,
        );
        if let Some(path) = &args.out {
            eprintln!("plan written to {}", path.display());
        }
    }
    Ok(solved)
}
