//! Where the matching's answer depends on the solver's path: plays an expert episode (the
//! bigcam preset, seed 1, as `mrta bench decision`) and solves every decision's bigraph twice,
//! with `Matcher::solve` (price guess when it pays) and `Matcher::solve_from_zero`, and prints
//! the decisions whose two matchings differ, with both totals (row order sums):
//!
//!     cargo run --release -p mrta-common --example tie_probe -- 500 120
//!
//! Arguments: tasks, robots, and at most how many events to play (default: all). Both answers
//! are optimal to within rounding; see docs/spec-notes.md, "Matching ties".

use mrta_common::env::Env;
use mrta_common::local::Quiet;
use mrta_common::matching::{total_weight, Matcher};

mod support;
use support::{arg, bench_scenario, expert_engine};

fn main() {
    let (tasks, robots, limit) = (arg(1, 500) as usize, arg(2, 120) as u32, arg(3, u64::MAX));
    let scenario = bench_scenario(tasks, robots);
    let env = Env::new(&scenario);
    let mut engine = expert_engine(&env);
    let (mut guessed, mut plain) = (Matcher::new(), Matcher::new());
    let (mut events, mut differ, mut own_differs) = (0u64, 0, 0);
    while events < limit {
        let Some(ev) = engine.begin_event() else {
            break;
        };
        let brain = &mut engine.brains[ev.robot as usize];
        brain.propose(&env, &ev);
        let g = &brain.workspace().graph;
        if g.rows() > 0 {
            let a = guessed.solve(g).to_vec();
            let b = plain.solve_from_zero(g).to_vec();
            if a != b {
                let total = |m: &[Option<usize>]| total_weight(g, m).expect("a valid matching");
                let (ta, tb) = (total(&a), total(&b));
                let rows = a.iter().zip(&b).filter(|(x, y)| x != y).count();
                println!(
                    "event {events} (robot {}): {} x {}, {} edges; {rows} rows differ, the \
                     decider's column {:?} / {:?}; totals {ta:.17e} / {tb:.17e} (relative \
                     difference {:.1e})",
                    ev.robot,
                    g.rows(),
                    g.cols(),
                    g.num_edges(),
                    a[0],
                    b[0],
                    (ta - tb) / ta.abs().max(f64::MIN_POSITIVE)
                );
                differ += 1;
                own_differs += usize::from(a[0] != b[0]);
            }
        }
        engine.finish_event(&ev, &mut Quiet);
        events += 1;
    }
    println!(
        "{tasks}x{robots}: {events} events, {differ} with two different matchings, {own_differs} \
         of them with a different column for the decider"
    );
}
