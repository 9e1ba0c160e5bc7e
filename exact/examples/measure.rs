//! Solve times, plans and bounds of `mrta solve` on the capamtd draws of `mrta eval`.
//!
//! `cargo run --release -p mrta-exact --example measure -- CELLS SEEDS SECONDS`, e.g.
//! `-- 8x2,12x2,25x2 3 300`: for each cell (tasks x robots) the first SEEDS evaluation seeds
//! (10000000, 10000001, ...: the scenarios of `mrta generate --preset capamtd --tasks N
//! --robots M --seed S`), one solve each with a limit of SECONDS, one line per solve.

use mrta_common::env::Env;
use mrta_common::preset::Preset;
use mrta_exact::{solve, Options};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cells = args.first().map_or("8x2", String::as_str);
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let seconds: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(60.0);
    println!("cell\tseed\tuseful\ttrip_sets\tcomplete\texpert\tplan\tbound\toptimal\tseconds\tsearches\tnodes\tstatus");
    for cell in cells.split(',') {
        let (n, m) = cell.split_once('x').expect("cells look like 25x2");
        let (n, m): (usize, u32) = (n.parse().expect("tasks"), m.parse().expect("robots"));
        for seed in 10_000_000..10_000_000 + seeds {
            let env = Env::new(&Preset::Capamtd.generate(n, m, seed));
            let opts = Options {
                time_limit: seconds,
                ..Options::default()
            };
            let s = solve(&env, &opts).expect("solve");
            println!(
                "{cell}\t{seed}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t{:.2}\t{}\t{}\t{}",
                s.useful,
                s.trip_sets,
                s.complete,
                s.expert_done,
                s.plan.tasks_done,
                s.plan.bound,
                s.plan.optimal,
                s.plan.seconds,
                s.searches,
                s.nodes,
                s.status
            );
        }
    }
}
