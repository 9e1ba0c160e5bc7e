//! Solve times, plans and bounds of `mrta solve` on the capamtd draws of `mrta eval`.
//!
//! `cargo run --release -p mrta-exact --example measure -- CELLS SEEDS SECONDS`, e.g.
//! `-- 8x2,12x2,25x2 3 300` (optionally then the probe budget and the restarts, e.g.
//! `4000 3`, the defaults): for each cell (tasks x robots) the first SEEDS evaluation seeds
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
    let defaults = Options::default();
    // Optional: the local search's node budget per probe and its noisy restarts.
    let probe_nodes: u64 = args
        .get(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or(defaults.probe_nodes);
    let restarts: u64 = args
        .get(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(defaults.restarts);
    println!("cell\tseed\tuseful\ttrip_sets\tcomplete\texpert\tplan\tbound\toptimal\tseconds\tsearches\tnodes\tstatus");
    for cell in cells.split(',') {
        let (n, m) = cell.split_once('x').expect("cells look like 25x2");
        let (n, m): (usize, u32) = (n.parse().expect("tasks"), m.parse().expect("robots"));
        for seed in 10_000_000..10_000_000 + seeds {
            let env = Env::new(&Preset::Capamtd.generate(n, m, seed));
            let opts = Options {
                time_limit: seconds,
                probe_nodes,
                restarts,
                ..defaults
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
