//! Expert decisions from mid-episode states, and whole local episodes.

use std::fmt::Write;
use std::time::Instant;

use mrta_common::env::Env;
use mrta_common::local::{LocalEngine, Quiet};
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;
use mrta_common::Scenario;

use super::matching::lsap_matching;
use mrta_common::measure::median;

/// The BiG-CAM paper's Table I, BiG-MRTA seconds per decision, where it gives one.
pub fn paper_seconds(tasks: usize, robots: u32) -> Option<f64> {
    match (tasks, robots) {
        (50, 6) => Some(0.004),
        (250, 30) => Some(0.07),
        (500, 60) => Some(0.40),
        (500, 120) => Some(0.90),
        _ => None,
    }
}

fn experts(env: &Env) -> Vec<RobotBrain> {
    RobotBrain::experts(env, 0)
}

pub fn scenario(tasks: usize, robots: u32) -> Scenario {
    Preset::Bigcam.generate(tasks, robots, 1)
}

/// One size's decision timings.
#[derive(Debug, Clone)]
pub struct DecisionRow {
    pub tasks: usize,
    pub robots: u32,
    /// Decision states sampled (consecutive events from the middle of the episode).
    pub states: usize,
    /// Of which with at least one feasible task (the ones that build and match a bigraph).
    pub with_matching: usize,
    /// Median over states of each state's median decision time, seconds.
    pub median_s: f64,
    /// The same over the states with a matching.
    pub median_matching_s: f64,
    /// The first state's median (from the start: robot 0 at t = 0, every robot at the depot
    /// and every task open, the state the numpy peer times).
    pub first_s: f64,
    /// Median bigraph size over states with a matching: rows, columns, edges.
    pub graph: (usize, usize, usize),
    /// Median time of the matching alone on those bigraphs: ours, and `lsap` (dense).
    pub matcher_s: f64,
    pub lsap_s: f64,
    /// Bigraphs on which our optimal total and lsap's differ (beyond 1e-9 relative): must be 0.
    pub disagree: usize,
}

/// Where in the episode decision states are sampled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The first 64 events: every task open, the largest bigraphs.
    Start,
    /// 64 events from the middle of the episode (by event count).
    Middle,
}

/// Times `propose` (knowledge -> incentive -> matching -> action) on up to 64 consecutive
/// decision states of an expert episode of each size, `reps` times each.
pub fn decisions(sizes: &[(usize, u32)], reps: usize, phase: Phase) -> Vec<DecisionRow> {
    let reps = reps.max(1);
    sizes
        .iter()
        .map(|&(tasks, robots)| {
            let s = scenario(tasks, robots);
            let env = Env::new(&s);
            let total = mrta_common::local::run(&env, experts(&env), &mut Quiet)
                .decisions
                .len();
            let mut engine = LocalEngine::new(&env, experts(&env));
            let skip = match phase {
                Phase::Start => 0,
                Phase::Middle => total / 2,
            };
            for _ in 0..skip {
                engine.step(&mut Quiet);
            }
            let (mut all, mut hard, mut matcher, mut lsap) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            let mut shapes = (Vec::new(), Vec::new(), Vec::new());
            let mut times = Vec::with_capacity(reps);
            let mut disagree = 0;
            while all.len() < 64 {
                let Some(ev) = engine.begin_event() else {
                    break;
                };
                let brain = &mut engine.brains[ev.robot as usize];
                brain.propose(&env, &ev); // warm the buffers
                times.clear();
                for _ in 0..reps {
                    let t = Instant::now();
                    std::hint::black_box(brain.propose(&env, &ev));
                    times.push(t.elapsed().as_secs_f64());
                }
                let m = median(&mut times);
                all.push(m);
                let ws = brain.workspace();
                if !ws.feasible.is_empty() {
                    hard.push(m);
                    let g = &ws.graph;
                    shapes.0.push(g.rows() as f64);
                    shapes.1.push(g.cols() as f64);
                    shapes.2.push(g.num_edges() as f64);
                    let mut solver = mrta_common::matching::Matcher::new();
                    solver.solve(g);
                    times.clear();
                    for _ in 0..reps {
                        let t = Instant::now();
                        std::hint::black_box(solver.solve(g));
                        times.push(t.elapsed().as_secs_f64());
                    }
                    matcher.push(median(&mut times));
                    times.clear();
                    for _ in 0..reps.min(9) {
                        let t = Instant::now();
                        std::hint::black_box(lsap_matching(g));
                        times.push(t.elapsed().as_secs_f64());
                    }
                    lsap.push(median(&mut times));
                    let ours = mrta_common::matching::total_weight(g, solver.solve(g));
                    let theirs = mrta_common::matching::total_weight(g, &lsap_matching(g));
                    let same = match (ours, theirs) {
                        (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs())),
                        _ => false,
                    };
                    disagree += usize::from(!same);
                }
                engine.finish_event(&ev, &mut Quiet);
            }
            let first_s = all.first().copied().unwrap_or(f64::NAN);
            DecisionRow {
                tasks,
                robots,
                states: all.len(),
                with_matching: hard.len(),
                first_s,
                median_s: median(&mut all),
                median_matching_s: median(&mut hard),
                graph: (
                    median(&mut shapes.0) as usize,
                    median(&mut shapes.1) as usize,
                    median(&mut shapes.2) as usize,
                ),
                matcher_s: median(&mut matcher),
                lsap_s: median(&mut lsap),
                disagree,
            }
        })
        .collect()
}

pub fn decision_table(rows: &[DecisionRow], phase: Phase) -> String {
    let mut out = format!(
        "Expert decision (knowledge -> incentive -> matching -> action), bigcam preset, seed 1,\n\
         up to 64 consecutive states from {}; per-state median, then median over states\n\n\
         | tasks x robots | states (with matching) | median all | median with matching | paper (BiG-MRTA) | paper / ours | bigraph robots x tasks, edges | matching: ours | matching: lsap | totals differ |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
        match phase {
            Phase::Start => "the start of the episode",
            Phase::Middle => "the middle of the episode",
        }
    );
    for r in rows {
        let paper = paper_seconds(r.tasks, r.robots);
        let _ = writeln!(
            out,
            "| {}x{} | {} ({}) | {:.1} us | {:.1} us | {} | {} | {}x{}, {} | {:.1} us | {:.1} us | {} |",
            r.tasks,
            r.robots,
            r.states,
            r.with_matching,
            r.median_s * 1e6,
            r.median_matching_s * 1e6,
            paper.map_or("-".into(), |p| format!("{p} s")),
            paper.map_or("-".into(), |p| format!("{:.0}x", p / r.median_matching_s)),
            r.graph.0,
            r.graph.1,
            r.graph.2,
            r.matcher_s * 1e6,
            r.lsap_s * 1e6,
            r.disagree,
        );
    }
    out
}

/// One size's whole-episode timing.
#[derive(Debug, Clone)]
pub struct EpisodeRow {
    pub tasks: usize,
    pub robots: u32,
    pub decisions: usize,
    pub completion: f64,
    pub median_s: f64,
}

/// Whole local expert episodes, `reps` times each (median).
pub fn episodes(sizes: &[(usize, u32)], reps: usize) -> Vec<EpisodeRow> {
    sizes
        .iter()
        .map(|&(tasks, robots)| {
            let s = scenario(tasks, robots);
            let env = Env::new(&s);
            let mut times = Vec::new();
            let mut last = None;
            for _ in 0..reps.max(1) {
                let brains = experts(&env);
                let t = Instant::now();
                let ep = mrta_common::local::run(&env, brains, &mut Quiet);
                times.push(t.elapsed().as_secs_f64());
                last = Some(ep);
            }
            let (decisions, completion) = last.map_or((0, 0.0), |ep| {
                (
                    ep.decisions.len(),
                    ep.world.tasks_done() as f64 / tasks as f64,
                )
            });
            EpisodeRow {
                tasks,
                robots,
                decisions,
                completion,
                median_s: median(&mut times),
            }
        })
        .collect()
}

pub fn episode_table(rows: &[EpisodeRow]) -> String {
    let mut out = String::from(
        "Whole local episode (expert, bigcam preset, seed 1)\n\n\
         | tasks x robots | decisions | completion | median wall | per decision |\n|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            out,
            "| {}x{} | {} | {:.1}% | {:.2} ms | {:.1} us |",
            r.tasks,
            r.robots,
            r.decisions,
            100.0 * r.completion,
            r.median_s * 1e3,
            r.median_s * 1e6 / r.decisions.max(1) as f64,
        );
    }
    out
}
