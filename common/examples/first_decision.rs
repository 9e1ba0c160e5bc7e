//! The expert's first decision of an episode (robot 0 at t = 0, every robot at the depot,
//! every task open: the state `mrta bench decision --peer` gives the numpy + scipy peer),
//! repeated, for instruction counts under callgrind, which the machine's load does not move:
//!
//!     cargo build --release -p mrta-common --example first_decision
//!     valgrind --tool=callgrind target/release/examples/first_decision 100 12 5000
//!
//! Arguments: tasks, robots (the bigcam preset, seed 1, as `mrta bench decision`), repeats,
//! and optionally a number of events to play first (0: the first decision; 63: the last of
//! the 64 start-of-episode states `mrta bench decision` times).
//! Prints the chosen action, the median time of one decision and of its matching alone.

use std::time::Instant;

use mrta_common::env::Env;
use mrta_common::local::Quiet;
use mrta_common::matching::Matcher;
use mrta_common::measure::median;

mod support;
use support::{arg, bench_scenario, expert_engine};

fn main() {
    let (tasks, robots, reps) = (arg(1, 100) as usize, arg(2, 12) as u32, arg(3, 5000));
    let skip = arg(4, 0);
    let scenario = bench_scenario(tasks, robots);
    let env = Env::new(&scenario);
    let mut engine = expert_engine(&env);
    for played in 0..skip {
        assert!(
            engine.step(&mut Quiet),
            "the episode ended after {played} events"
        );
    }
    let ev = engine
        .begin_event()
        .unwrap_or_else(|| panic!("the episode ended after {skip} events"));
    let brain = &mut engine.brains[ev.robot as usize];
    let action = brain.propose(&env, &ev);
    let mut times = Vec::with_capacity(reps as usize);
    for _ in 0..reps {
        let t = Instant::now();
        std::hint::black_box(brain.propose(&env, &ev));
        times.push(t.elapsed().as_secs_f64());
    }
    let decision = median(&mut times);
    let graph = &brain.workspace().graph;
    let mut matcher = Matcher::new();
    times.clear();
    for _ in 0..reps {
        let t = Instant::now();
        std::hint::black_box(matcher.solve(graph));
        times.push(t.elapsed().as_secs_f64());
    }
    println!(
        "{tasks}x{robots}: robot {} -> {action:?}, median {:.2} us over {reps}, of which the \
         matching of its {} x {} graph ({} edges) {:.2} us",
        ev.robot,
        decision * 1e6,
        graph.rows(),
        graph.cols(),
        graph.num_edges(),
        median(&mut times) * 1e6
    );
}
