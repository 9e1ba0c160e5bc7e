//! `mrta solve`: the expert's plan first, then larger task sets by local search, then the proof.

use std::time::{Duration, Instant};

use mrta_common::env::Env;

use crate::expert;
use crate::plan::{earliest_arrivals, replay, Plan, PlanError, Stop, PLAN_FORMAT};
use crate::search::{Bits, Instance, InstanceError, Outcome, Strategy, Trip};

/// How to solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// Wall-clock limit of the whole solve, s.
    pub time_limit: f64,
    /// Run seed of the expert episode that starts the search.
    pub seed: u64,
    /// Search nodes one feasibility check of the local search may take.
    pub probe_nodes: u64,
    /// Restarts of a local-search probe with noisy trip orders, after the three fixed ones.
    pub restarts: u64,
    /// Trip orders the instance may enumerate (past it, trips are limited to fewer tasks and
    /// no proof is possible).
    pub sequence_budget: u64,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            time_limit: 60.0,
            seed: 0,
            probe_nodes: 4000,
            restarts: 3,
            sequence_budget: 20_000_000,
        }
    }
}

/// Why no plan was made.
#[derive(Debug, thiserror::Error)]
pub enum SolveError {
    #[error(transparent)]
    Instance(#[from] InstanceError),
    #[error(
        "the exact solver plans for a fleet of alike robots with every task known from the \
         start and no failures; this scenario has {0} (SPEC 7)"
    )]
    Unsupported(&'static str),
    #[error("the expert's own plan fails its replay (a bug): {0}")]
    ExpertReplay(PlanError),
    #[error("a plan of the search fails its replay (a bug): {0}")]
    SearchReplay(PlanError),
    #[error("a plan of the search does not complete task {0} on replay, which it claimed (a bug)")]
    SearchClaim(u32),
}

/// What else a report may want besides the plan.
#[derive(Clone, Debug)]
pub struct Solved {
    pub plan: Plan,
    /// Tasks the expert's episode completed (where the search starts).
    pub expert_done: usize,
    /// The upper bound before any search: the energy condition over all tasks.
    pub root_bound: usize,
    /// Tasks some trip can serve on time.
    pub useful: usize,
    /// Trip sets and orders enumerated; whether they are all the trips there are.
    pub trip_sets: usize,
    pub sequences: u64,
    pub complete: bool,
    /// Feasibility searches and their nodes, in all.
    pub searches: u64,
    pub nodes: u64,
    /// How the solve ended, in words.
    pub status: String,
}

/// Trip sets of at most this many tasks in the local search (all of them in the proof).
const PROBE_SIZE: usize = 3;

/// Solves `env`: the plan that completes the most tasks, proven optimal or the best found in
/// the time limit with an upper bound, never worse than the expert's episode.
pub fn solve(env: &Env, opts: &Options) -> Result<Solved, SolveError> {
    solve_reporting(env, opts, &mut |_| {})
}

/// [`solve`], telling `progress` of each better plan and of the start of the proof (one line
/// each, for a user watching a long solve).
pub fn solve_reporting(
    env: &Env,
    opts: &Options,
    progress: &mut dyn FnMut(&str),
) -> Result<Solved, SolveError> {
    let started = Instant::now();
    let until = started + Duration::from_secs_f64(opts.time_limit.max(0.0));
    if env.mixed {
        return Err(SolveError::Unsupported("a mixed fleet"));
    }
    if !env.releases.is_empty() {
        return Err(SolveError::Unsupported("tasks released online"));
    }
    if !env.failures.is_empty() {
        return Err(SolveError::Unsupported("scheduled robot failures"));
    }
    let mut inst = Instance::new(env, opts.sequence_budget)?;
    let root_bound = inst.count_bound();
    let (expert_done, raw) = expert::expert_routes(env, opts.seed);
    let expert_routes = expert::useful(env, &raw);
    let expert_replay = replay(env, &expert_routes).map_err(SolveError::ExpertReplay)?;
    // The expert's completed tasks are useful ones: some visit reached each on time.
    let mut best_set: u64 = (0..inst.tasks.len())
        .filter(|&i| expert_replay.done[inst.tasks[i].id as usize - 1])
        .fold(0, |m, i| m | 1 << i);
    let mut best_routes = expert_routes;
    let mut best = expert_replay.tasks_done;
    progress(&format!(
        "{} useful tasks, {} trip sets{}; the expert's plan: {best} tasks; bound {root_bound}",
        inst.tasks.len(),
        inst.trips.len(),
        if inst.complete { "" } else { " (not all)" }
    ));
    let better = |best: usize, how: &str, progress: &mut dyn FnMut(&str)| {
        progress(&format!(
            "a plan of {best} tasks ({how}) after {:.1} s",
            started.elapsed().as_secs_f64()
        ))
    };

    // Local search: add a task to the best set, or trade one for two.
    let n = inst.tasks.len();
    let by_cost: Vec<usize> = {
        let mut v: Vec<usize> = (0..n).collect();
        v.sort_by(|&a, &b| {
            let ca = f64::from(inst.tasks[a].demand) * inst.tasks[a].unit_cost;
            let cb = f64::from(inst.tasks[b].demand) * inst.tasks[b].unit_cost;
            ca.total_cmp(&cb)
        });
        v
    };
    let probe = |inst: &mut Instance, set: u64| -> Option<Vec<Vec<Trip>>> {
        if !inst.passes_at_start(set) {
            return None;
        }
        let restarts = (0..opts.restarts).map(Strategy::Noisy);
        Strategy::ALL
            .into_iter()
            .chain(restarts)
            .find_map(|strategy| {
                match inst.feasible(set, PROBE_SIZE, opts.probe_nodes, until, strategy) {
                    Outcome::Found(trips) => Some(trips),
                    _ => None,
                }
            })
    };
    'improve: while best < root_bound && Instant::now() < until {
        for &i in by_cost.iter().filter(|&&i| best_set & 1 << i == 0) {
            if let Some(trips) = probe(&mut inst, best_set | 1 << i) {
                best_set |= 1 << i;
                (best_routes, best) = accept(env, &inst, best_set, &trips)?;
                better(best, "local search", progress);
                continue 'improve;
            }
        }
        for &j in by_cost.iter().rev().filter(|&&j| best_set & 1 << j != 0) {
            let base = best_set & !(1 << j);
            for (a, &i) in by_cost
                .iter()
                .enumerate()
                .filter(|(_, &i)| best_set & 1 << i == 0)
            {
                for &i2 in by_cost[a + 1..]
                    .iter()
                    .filter(|&&i2| best_set & 1 << i2 == 0)
                {
                    if Instant::now() >= until {
                        break 'improve;
                    }
                    let set = base | 1 << i | 1 << i2;
                    if let Some(trips) = probe(&mut inst, set) {
                        best_set = set;
                        (best_routes, best) = accept(env, &inst, set, &trips)?;
                        better(best, "local search", progress);
                        continue 'improve;
                    }
                }
            }
        }
        break;
    }

    // The proof: no set of best + 1 tasks can be completed (then no larger one can either,
    // since dropping a task's deliveries keeps a plan valid). Exact only with every trip.
    let mut optimal = best >= root_bound;
    let status;
    if optimal {
        status = format!("optimal: the energy bound is {root_bound}");
    } else if !inst.complete {
        status = format!(
            "not proven: trips enumerated up to {} tasks only (budget {} orders)",
            inst.max_size, opts.sequence_budget
        );
    } else {
        'prove: loop {
            let k = best + 1;
            progress(&format!(
                "proof: deciding every set of {k} tasks ({:.1} s; refuting all proves {best})",
                started.elapsed().as_secs_f64()
            ));
            let mut refuted = true;
            for set in Subsets::new(n, k) {
                if Instant::now() >= until {
                    refuted = false;
                    break;
                }
                if !inst.passes_at_start(set) {
                    continue;
                }
                // Quick looks first by each strategy; then the exhaustive search.
                let quick = Strategy::ALL.into_iter().find_map(|strategy| {
                    match inst.feasible(set, inst.max_size, opts.probe_nodes, until, strategy) {
                        Outcome::Found(trips) => Some(Outcome::Found(trips)),
                        Outcome::Infeasible => Some(Outcome::Infeasible),
                        Outcome::Unknown => None,
                    }
                });
                let outcome = match quick {
                    Some(o) => o,
                    None => inst.feasible(set, inst.max_size, u64::MAX, until, Strategy::Urgent),
                };
                match outcome {
                    Outcome::Infeasible => {}
                    Outcome::Found(trips) => {
                        (best_routes, best) = accept(env, &inst, set, &trips)?;
                        better(best, "proof search", progress);
                        if best >= root_bound {
                            optimal = true;
                            status = format!("optimal: the energy bound is {root_bound}");
                            break 'prove;
                        }
                        continue 'prove;
                    }
                    Outcome::Unknown => {
                        refuted = false;
                        break;
                    }
                }
            }
            if refuted {
                optimal = true;
                status = format!("optimal: no set of {k} tasks can be completed");
            } else {
                status = format!("time limit: sets of {k} tasks not all refuted");
            }
            break;
        }
    }
    let bound = if optimal { best } else { root_bound.max(best) };
    let plan = Plan {
        format: PLAN_FORMAT.to_string(),
        tasks_done: best,
        optimal,
        bound,
        seconds: started.elapsed().as_secs_f64(),
        routes: best_routes,
    };
    Ok(Solved {
        plan,
        expert_done,
        root_bound,
        useful: n,
        trip_sets: inst.trips.len(),
        sequences: inst.sequences,
        complete: inst.complete,
        searches: inst.counters.searches,
        nodes: inst.counters.nodes,
        status,
    })
}

/// A found plan as routes, replayed: it must complete exactly `set`.
fn accept(
    env: &Env,
    inst: &Instance,
    set: u64,
    trips: &[Vec<Trip>],
) -> Result<(Vec<Vec<Stop>>, usize), SolveError> {
    let routes = routes_of(env, inst, trips);
    let r = replay(env, &routes).map_err(SolveError::SearchReplay)?;
    if let Some(i) = Bits(set).find(|&i| !r.done[inst.tasks[i].id as usize - 1]) {
        return Err(SolveError::SearchClaim(inst.tasks[i].id));
    }
    Ok((routes, r.tasks_done))
}

/// Each robot's trips as plan stops: the visits with their units, then the depot; arrivals
/// the earliest the world allows.
pub fn routes_of(env: &Env, inst: &Instance, trips: &[Vec<Trip>]) -> Vec<Vec<Stop>> {
    let mut routes: Vec<Vec<Stop>> = trips
        .iter()
        .map(|robot| {
            robot
                .iter()
                .flat_map(|trip| {
                    trip.visits
                        .iter()
                        .map(|&(i, q)| Stop {
                            node: inst.tasks[i as usize].id,
                            arrive: 0.0,
                            deliver: q,
                        })
                        .chain(std::iter::once(Stop {
                            node: 0,
                            arrive: 0.0,
                            deliver: 0,
                        }))
                })
                .collect()
        })
        .collect();
    earliest_arrivals(env, &mut routes);
    routes
}

/// Every k-subset of n elements as a mask, in increasing order (Gosper's hack).
pub struct Subsets {
    next: Option<u64>,
    n: usize,
}

impl Subsets {
    pub fn new(n: usize, k: usize) -> Self {
        // n < 64: the step below needs a bit above the highest element.
        let next = (k <= n && n < 64).then(|| Bits::full(k));
        Subsets { next, n }
    }
}

impl Iterator for Subsets {
    type Item = u64;
    fn next(&mut self) -> Option<u64> {
        let x = self.next?;
        self.next = if x == 0 {
            None
        } else {
            let c = x & x.wrapping_neg();
            let r = x + c;
            let y = (((r ^ x) >> 2) / c) | r;
            (y >> self.n == 0).then_some(y)
        };
        Some(x)
    }
}
