//! The solver against an independent brute force on tiny instances, the expert's plan against
//! the world, and degenerate inputs.

use std::collections::{BTreeMap, HashSet};

use mrta_common::env::Env;
use mrta_common::preset::Preset;
use mrta_common::rng::{StableRng, Stream};
use mrta_common::scenario::{RobotsSpec, Scenario, TaskSpec, SCENARIO_FORMAT};

use crate::expert::{expert_routes, useful};
use crate::plan::replay;
use crate::search::{Bits, Instance};
use crate::solve::{solve, Options, SolveError, Subsets};

/// The brute force: every route of one robot (trips of distinct tasks, each reached by its
/// deadline, with the range test of the plan rules at every task stop), reduced to what the
/// deliveries depend on, the multiset of each trip's task set; then every combination of one
/// route per robot, scored by the largest set of tasks whose demand the trips can cover.
/// Shares nothing with the search but the distance formula and the world's travel arithmetic.
mod brute {
    use super::*;

    /// Every reachable multiset of trip task sets (bit masks) of one robot, sorted.
    pub fn robot_routes(env: &Env) -> HashSet<Vec<u32>> {
        let mut out = HashSet::new();
        let mut trips = Vec::new();
        dfs(env, 0, 0.0, env.max_range, 0, &mut trips, &mut out);
        out
    }

    fn record(trips: &[u32], current: u32, out: &mut HashSet<Vec<u32>>) {
        let mut sig: Vec<u32> = trips.to_vec();
        if current != 0 {
            sig.push(current);
        }
        sig.sort_unstable();
        out.insert(sig);
    }

    /// At node `at` (0 = depot) at time `t` with `range` left, on a trip that has visited
    /// `current` (a mask of tasks), after the closed trips `trips`.
    fn dfs(
        env: &Env,
        at: usize,
        t: f64,
        range: f64,
        current: u32,
        trips: &mut Vec<u32>,
        out: &mut HashSet<Vec<u32>>,
    ) {
        record(trips, current, out);
        let here = if at == 0 {
            env.depot
        } else {
            env.tasks[at - 1].pos
        };
        for j in 1..=env.num_tasks() {
            if current & (1 << (j - 1)) != 0 {
                continue;
            }
            let task = &env.tasks[j - 1];
            let leg = here.dist(task.pos);
            let arrive = env.arrival(0, t, leg);
            if arrive > task.deadline || leg + task.to_depot > range {
                continue;
            }
            dfs(
                env,
                j,
                arrive,
                range - leg,
                current | (1 << (j - 1)),
                trips,
                out,
            );
        }
        if current != 0 {
            let back = env.arrival(0, t, here.dist(env.depot));
            trips.push(current);
            dfs(env, 0, back, env.max_range, 0, trips, out);
            trips.pop();
        }
    }

    /// The most tasks these trips can complete: a set S of tasks can be completed iff every
    /// subset T of S demands no more than the capacity of the trips that visit some task of T
    /// (supply and demand on a bipartite graph with unlimited arcs: Gale's condition).
    pub fn best_of(env: &Env, trips: &[u32]) -> usize {
        let n = env.num_tasks();
        let cap = u64::from(env.capacity);
        let mut best = 0;
        for s in 0u32..(1 << n) {
            let size = s.count_ones() as usize;
            if size <= best {
                continue;
            }
            // Every nonempty subset t of s.
            let mut t = s;
            let mut ok = true;
            while t != 0 {
                let need: u64 = (0..n)
                    .filter(|i| t & (1 << i) != 0)
                    .map(|i| u64::from(env.tasks[i].demand))
                    .sum();
                let supply = trips.iter().filter(|&&m| m & t != 0).count() as u64 * cap;
                if need > supply {
                    ok = false;
                    break;
                }
                t = (t - 1) & s;
            }
            if ok {
                best = size;
            }
        }
        best
    }

    /// The optimum over every combination of one route per robot.
    pub fn optimum(env: &Env) -> usize {
        let routes: Vec<Vec<u32>> = robot_routes(env).into_iter().collect();
        let mut combined: HashSet<Vec<u32>> = routes.iter().cloned().collect();
        for _ in 1..env.robots {
            let mut next = HashSet::new();
            for a in &combined {
                for b in &routes {
                    let mut c: Vec<u32> = a.iter().chain(b).copied().collect();
                    c.sort_unstable();
                    next.insert(c);
                }
            }
            combined = next;
        }
        let mut memo: BTreeMap<Vec<u32>, usize> = BTreeMap::new();
        combined
            .into_iter()
            .map(|c| *memo.entry(c.clone()).or_insert_with(|| best_of(env, &c)))
            .max()
            .unwrap_or(0)
    }
}

/// A tiny random instance: depot in the middle, `n` tasks, `m` robots, short deadlines so that
/// a robot makes a few trips at most; some draws make the range bind.
fn tiny(n: usize, m: u32, seed: u64) -> Scenario {
    let mut rng = StableRng::new(seed, Stream::Scenario);
    let tasks = (0..n)
        .map(|_| TaskSpec {
            x: rng.unit(),
            y: rng.unit(),
            demand: 1 + rng.below(6) as u32,
            deadline: rng.uniform(40.0, 220.0),
            release: 0.0,
        })
        .collect();
    Scenario {
        format: SCENARIO_FORMAT.into(),
        depot: [0.5, 0.5],
        tasks,
        robots: RobotsSpec {
            count: m,
            speed: 0.01,
            max_range: if seed.is_multiple_of(3) { 1.2 } else { 4.0 },
            capacity: 3,
            overrides: Vec::new(),
        },
        comm_range: None,
        failures: Vec::new(),
        withheld: None,
    }
}

fn quick() -> Options {
    Options {
        time_limit: 30.0,
        ..Options::default()
    }
}

#[test]
fn the_solver_matches_the_brute_force_on_tiny_instances() {
    let mut nonzero = 0;
    let mut above_expert = 0;
    for seed in 0..14u64 {
        let (n, m) = match seed % 4 {
            0 => (5, 1),
            1 => (3, 2),
            2 => (4, 2),
            _ => (4, 1),
        };
        let s = tiny(n, m, seed);
        let env = Env::new(&s);
        let want = brute::optimum(&env);
        let got = solve(&env, &quick()).expect("solve");
        let r = replay(&env, &got.plan.routes).expect("the plan keeps the rules");
        assert_eq!(
            r.tasks_done, got.plan.tasks_done,
            "seed {seed}: claim vs replay"
        );
        assert_eq!(
            got.plan.tasks_done, want,
            "seed {seed} ({n}x{m}): solver vs brute force"
        );
        assert!(got.plan.optimal, "seed {seed}: {}", got.status);
        assert!(
            got.root_bound >= want,
            "seed {seed}: the energy bound cuts the optimum"
        );
        assert_eq!(got.plan.bound, want, "seed {seed}");
        assert!(got.plan.tasks_done >= got.expert_done, "seed {seed}");
        nonzero += usize::from(want > 0);
        above_expert += usize::from(want > got.expert_done);
    }
    // The draws are not all trivial: most complete something, and the optimum beats the
    // expert on some.
    assert!(nonzero >= 10, "{nonzero}");
    assert!(above_expert >= 1, "{above_expert}");
}

#[test]
fn the_brute_force_counts_shared_and_split_deliveries() {
    // One task of demand 5 with capacity 3 needs two trips (or two robots); a second task
    // next to it shares the second trip's spare units.
    let mut s = tiny(2, 1, 1);
    s.tasks[0] = TaskSpec {
        x: 0.7,
        y: 0.5,
        demand: 5,
        deadline: 100.0,
        release: 0.0,
    };
    s.tasks[1] = TaskSpec {
        x: 0.7,
        y: 0.55,
        demand: 1,
        deadline: 100.0,
        release: 0.0,
    };
    let env = Env::new(&s);
    // 20 s out, 20 s back: two trips by 100 s reach 6 units of supply for 6 units of demand.
    assert_eq!(brute::optimum(&env), 2);
    assert_eq!(solve(&env, &quick()).expect("solve").plan.tasks_done, 2);
    s.tasks[0].deadline = 50.0;
    let env = Env::new(&s);
    assert_eq!(brute::optimum(&env), 1);
    s.robots.count = 2;
    let env = Env::new(&s);
    assert_eq!(brute::optimum(&env), 2);
    assert_eq!(solve(&env, &quick()).expect("solve").plan.tasks_done, 2);
}

#[test]
fn the_expert_plan_replays_to_the_expert_result() {
    for (preset, n, m, seed) in [
        (Preset::Capamtd, 10, 2, 1),
        (Preset::Capamtd, 8, 3, 2),
        (Preset::Bigcam, 10, 2, 3),
    ] {
        let s = preset.generate(n, m, seed);
        let env = Env::new(&s);
        let (done, raw) = expert_routes(&env, seed);
        assert_eq!(replay(&env, &raw).expect("raw").tasks_done, done);
        let kept = useful(&env, &raw);
        let r = replay(&env, &kept).expect("useful");
        assert_eq!(r.tasks_done, done, "{preset:?} {n}x{m}");
    }
}

#[test]
fn no_reachable_task_gives_a_valid_empty_plan() {
    let mut s = tiny(3, 2, 5);
    for t in &mut s.tasks {
        t.deadline = 1.0;
    }
    let env = Env::new(&s);
    let got = solve(&env, &quick()).expect("solve");
    assert_eq!(got.plan.tasks_done, 0);
    assert!(got.plan.optimal);
    assert_eq!(got.plan.bound, 0);
    assert_eq!(got.plan.routes.len(), 2);
    assert!(got
        .plan
        .routes
        .iter()
        .all(|r| r.iter().all(|s| s.deliver == 0)));
    assert_eq!(replay(&env, &got.plan.routes).expect("valid").tasks_done, 0);
    // No tasks at all; and tasks out of range.
    s.tasks.clear();
    let got = solve(&Env::new(&s), &quick()).expect("solve");
    assert_eq!((got.plan.tasks_done, got.plan.bound), (0, 0));
    let mut s = tiny(3, 1, 6);
    s.robots.max_range = 0.1;
    let got = solve(&Env::new(&s), &quick()).expect("solve");
    assert_eq!((got.plan.tasks_done, got.plan.bound), (0, 0));
}

/// Moore and Hodgson's rule against enumeration of every task set, on the condition it
/// solves (one capacity per deadline, every robot from t = 0, the largest one-way time of all
/// useful tasks as the last trip's allowance); and the bound holds for every set the search's
/// own condition accepts.
#[test]
fn the_count_bound_is_the_most_tasks_the_energy_condition_lets_through() {
    for seed in 0..40u64 {
        let (n, m) = (4 + (seed % 9) as usize, 1 + (seed % 3) as u32);
        let mut s = Preset::Capamtd.generate(n, m, 100 + seed);
        // Tight deadlines so that the condition binds.
        for t in &mut s.tasks {
            t.deadline *= 0.4;
        }
        let env = Env::new(&s);
        let inst = Instance::new(&env, 1_000).expect("instance");
        let n = inst.tasks.len();
        let tmax = inst.tasks.iter().map(|t| t.out).fold(0.0, f64::max);
        let mut by_deadline: Vec<usize> = (0..n).collect();
        by_deadline.sort_by(|&a, &b| inst.tasks[a].deadline.total_cmp(&inst.tasks[b].deadline));
        let mut best = 0;
        let mut best_search = 0;
        for set in 0u64..(1 << n) {
            let mut need = 0.0;
            let ok = by_deadline
                .iter()
                .filter(|&&i| set & 1 << i != 0)
                .all(|&i| {
                    let t = &inst.tasks[i];
                    need += f64::from(t.demand) * t.unit_cost;
                    need <= f64::from(m) * (t.deadline + t.deadline.min(tmax)) * (1.0 + 1e-9) + 1e-9
                });
            if ok {
                best = best.max(set.count_ones() as usize);
            }
            if inst.passes_at_start(set) {
                best_search = best_search.max(set.count_ones() as usize);
            }
        }
        assert_eq!(
            inst.count_bound(),
            best,
            "seed {seed}: {n} tasks, {m} robots"
        );
        assert!(best_search <= best, "seed {seed}");
    }
}

#[test]
fn subsets_and_bits_enumerate_what_they_say() {
    for (n, k) in [(0, 0), (5, 0), (5, 2), (6, 6), (10, 4), (4, 5)] {
        let all: Vec<u64> = Subsets::new(n, k).collect();
        let want: Vec<u64> = (0u64..(1 << n))
            .filter(|s| s.count_ones() as usize == k)
            .collect();
        assert_eq!(all, want, "{n} choose {k}");
    }
    // At the largest instance (63 tasks), by count.
    assert_eq!(Subsets::new(63, 1).count(), 63);
    assert_eq!(Subsets::new(63, 62).count(), 63);
    assert_eq!(Subsets::new(63, 63).count(), 1);
    assert_eq!(Bits(0b1011_0001).collect::<Vec<_>>(), vec![0, 4, 5, 7]);
    assert_eq!(Bits::full(64), u64::MAX);
}

#[test]
fn the_trip_family_is_complete_unless_the_budget_cuts_it() {
    let s = tiny(5, 1, 1);
    let env = Env::new(&s);
    let full = Instance::new(&env, u64::MAX).expect("instance");
    assert!(full.complete);
    assert_eq!(full.max_size, 3.min(full.tasks.len()));
    assert!(full.tasks.len() >= 4, "the draw serves most tasks");
    // Every set the brute force's trips visit is there, and nothing else.
    let robot = brute::robot_routes(&env);
    let mut visited: Vec<u32> = robot.iter().flatten().copied().collect();
    visited.sort_unstable();
    visited.dedup();
    let small: Vec<u32> = visited
        .into_iter()
        .filter(|m| m.count_ones() <= full.capacity)
        .collect();
    let ids: Vec<u32> = full.tasks.iter().map(|t| t.id).collect();
    let mut have: Vec<u32> = full
        .trips
        .iter()
        .map(|t| Bits(t.mask).fold(0u32, |m, i| m | 1 << (ids[i] - 1)))
        .collect();
    have.sort_unstable();
    assert_eq!(have, small);
    let cut = Instance::new(&env, full.sequences - 1).expect("instance");
    assert!(!cut.complete);
    assert!(cut.max_size < full.max_size);
}

#[test]
fn fleets_the_solver_does_not_model_are_refused() {
    let mut s = tiny(3, 2, 1);
    s.tasks[1].release = 10.0;
    let e = solve(&Env::new(&s), &quick()).expect_err("online");
    assert!(matches!(e, SolveError::Unsupported(_)), "{e}");
    assert!(e.to_string().contains("released online"), "{e}");
}
