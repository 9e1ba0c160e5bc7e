//! The search behind `mrta solve`: trips, the energy bound, and the feasibility of a task set.
//!
//! A plan completes a set S of tasks iff its trips deliver every demand of S by the deadlines.
//! [`Instance::feasible`] decides that for one S by depth-first search over the robots'
//! decisions in time order; [`Instance::energy_ok`] is the necessary condition that prunes it
//! (and, over all tasks, gives the upper bound [`Instance::count_bound`]). Why the search is
//! exact, and what each pruning rests on, is in docs/exact.md; in short:
//!
//! - waiting never helps (deadlines are upper limits only), so every robot leaves the depot
//!   again as soon as it is back, and a trip visits its tasks by the shortest order that is on
//!   time from its start;
//! - delivering more never hurts (the remaining demand only shrinks), so a trip delivers
//!   min(payload, what its tasks still need), at least one unit to each task it visits, and a
//!   robot with a trip to make does not stop;
//! - robots are identical: a state is the remaining demands and the multiset of the times the
//!   robots are back at the depot; a state whose whole subtree failed is remembered.

use std::collections::HashMap;
use std::time::Instant;

use mrta_common::env::Env;

/// Tasks an instance may hold (task sets are 64-bit masks, and the proof's enumeration of
/// sets needs a spare bit).
pub const MAX_TASKS: usize = 63;

/// A task that some trip can serve on time ("useful": reachable by its deadline from the
/// depot at t = 0, and with the way back within the range).
#[derive(Clone, Debug)]
pub struct Task {
    /// The scenario's task id (>= 1).
    pub id: u32,
    pub demand: u32,
    pub deadline: f64,
    /// Travel time from the depot, s.
    pub out: f64,
    /// A lower bound on the robot time per unit delivered to this task: 2 out / capacity
    /// (a trip carries at most `capacity` units and lasts at least the round trip to each task
    /// it visits), sharpened when every trip is known (`sharpen_unit_costs`).
    pub unit_cost: f64,
}

/// One order of visiting a trip's tasks, from the depot and back.
#[derive(Clone, Debug)]
pub struct Order {
    /// Local task indices, in visiting order.
    pub seq: Vec<u8>,
    /// Length of each leg, the one from the depot first, km.
    legs: Vec<f64>,
    /// Length of the way back to the depot, km.
    back: f64,
    /// Return time of the trip started at t = 0, s.
    duration: f64,
    /// Latest start at which every visit is on time, to within rounding (the search checks
    /// each start exactly).
    latest: f64,
}

/// A set of tasks one trip can visit, with its useful orders: by increasing duration, each
/// on time from later starts than every shorter one.
#[derive(Clone, Debug)]
pub struct TripSet {
    pub mask: u64,
    pub orders: Vec<Order>,
}

/// One trip of a found plan.
#[derive(Clone, Debug, PartialEq)]
pub struct Trip {
    /// Local task indices in visiting order, with the units delivered at each.
    pub visits: Vec<(u8, u32)>,
}

/// What a feasibility search concluded.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// A plan completing the set: each robot's trips, in order.
    Found(Vec<Vec<Trip>>),
    /// No plan completes the set (proven only if the trips searched were all of them).
    Infeasible,
    /// The node budget or the time ran out first.
    Unknown,
}

/// Counters of the searches run on an instance.
#[derive(Clone, Copy, Debug, Default)]
pub struct Counters {
    pub searches: u64,
    pub nodes: u64,
}

/// The static side of a solve: useful tasks, their trips, the robots.
pub struct Instance<'e> {
    env: &'e Env,
    pub tasks: Vec<Task>,
    pub robots: usize,
    pub capacity: u32,
    /// Every trip set of at most `max_size` tasks.
    pub trips: Vec<TripSet>,
    pub max_size: usize,
    /// Whether `trips` holds every set a trip can visit (sizes up to min(capacity, tasks)):
    /// then [`Outcome::Infeasible`] is a proof.
    pub complete: bool,
    /// Orders enumerated.
    pub sequences: u64,
    /// Local task indices by deadline, earliest first.
    by_deadline: Vec<u8>,
    /// Every task's whole demand, and every robot at the depot at t = 0: the start state.
    demands: Vec<u32>,
    at_start: Vec<f64>,
    pub counters: Counters,
}

/// Why an instance cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InstanceError {
    #[error(
        "too large for the exact search: {0} tasks can be served on time, it handles at most \
         {MAX_TASKS} (it is meant for small instances)"
    )]
    TooLarge(usize),
}

impl<'e> Instance<'e> {
    /// The useful tasks of `env` and every trip over them of at most min(capacity, tasks)
    /// visits, unless that takes more than `sequence_budget` orders: then the largest trip
    /// size that fits, and `complete` is false. The robots must be alike (robot 0's values).
    pub fn new(env: &'e Env, sequence_budget: u64) -> Result<Self, InstanceError> {
        let values = *env.robot(0);
        let capacity = values.capacity;
        let tasks: Vec<Task> = (1..=env.num_tasks() as u32)
            .filter_map(|id| {
                let t = env.task(id);
                let out = env.arrival(0, 0.0, t.to_depot);
                // Lenient by a hair: a task kept that no trip can serve only costs time.
                let useful = out <= t.deadline + slack(t.deadline)
                    && t.to_depot + t.to_depot <= values.max_range * (1.0 + 1e-12);
                useful.then(|| Task {
                    id,
                    demand: t.demand,
                    deadline: t.deadline,
                    out,
                    unit_cost: 2.0 * out / f64::from(capacity),
                })
            })
            .collect();
        if tasks.len() > MAX_TASKS {
            return Err(InstanceError::TooLarge(tasks.len()));
        }
        let mut by_deadline: Vec<u8> = (0..tasks.len() as u8).collect();
        by_deadline.sort_by(|&a, &b| {
            tasks[a as usize]
                .deadline
                .total_cmp(&tasks[b as usize].deadline)
        });
        let mut inst = Instance {
            env,
            robots: env.robots as usize,
            capacity,
            trips: Vec::new(),
            max_size: 0,
            complete: false,
            sequences: 0,
            by_deadline,
            demands: tasks.iter().map(|t| t.demand).collect(),
            at_start: vec![0.0; env.robots as usize],
            counters: Counters::default(),
            tasks,
        };
        let full = (capacity as usize).min(inst.tasks.len());
        for size in (0..=full).rev() {
            if let Some((trips, sequences)) = inst.enumerate(size, sequence_budget) {
                inst.trips = trips;
                inst.sequences = sequences;
                inst.max_size = size;
                inst.complete = size == full;
                break;
            }
        }
        if inst.complete {
            inst.sharpen_unit_costs();
        }
        Ok(inst)
    }

    /// With every trip known, a unit delivered to task i costs at least the least, over the
    /// trip sets T that contain i, of T's shortest duration over the most units T can carry,
    /// min(capacity, sum of T's demands): a trip that carries L units is charged at most
    /// L x (its duration / L), its duration. Never below 2 out / capacity, and well above it
    /// for a task whose small demand cannot fill a trip alone and has no partner nearby.
    /// Only valid when the trip family is complete (docs/exact.md).
    fn sharpen_unit_costs(&mut self) {
        let mut best: Vec<f64> = vec![f64::INFINITY; self.tasks.len()];
        for set in &self.trips {
            let Some(shortest) = set.orders.first() else {
                continue;
            };
            let load: u32 = Bits(set.mask).map(|i| self.tasks[i].demand).sum();
            let per_unit = shortest.duration / f64::from(load.min(self.capacity));
            for i in Bits(set.mask) {
                best[i] = best[i].min(per_unit);
            }
        }
        for (t, b) in self.tasks.iter_mut().zip(best) {
            // Every useful task is a trip set of its own, so `b` is finite; the max keeps the
            // plain bound should rounding put it a hair below.
            t.unit_cost = t.unit_cost.max(b);
        }
    }

    fn pos(&self, local: u8) -> mrta_common::geom::Point {
        self.env.task(self.tasks[local as usize].id).pos
    }

    fn to_depot(&self, local: u8) -> f64 {
        self.env.task(self.tasks[local as usize].id).to_depot
    }

    #[inline]
    fn arrival(&self, t: f64, distance: f64) -> f64 {
        self.env.arrival(0, t, distance)
    }

    /// Every order of at most `size` tasks that is on time from t = 0 and keeps the range
    /// test at every stop, grouped by set; `None` past `budget` orders.
    fn enumerate(&self, size: usize, budget: u64) -> Option<(Vec<TripSet>, u64)> {
        let mut walk = Walk {
            by_mask: HashMap::new(),
            count: 0,
            budget,
            size,
            seq: Vec::with_capacity(size),
            legs: Vec::with_capacity(size),
        };
        if !self.extend(&mut walk, 0.0, self.env.robot(0).max_range) {
            return None;
        }
        let mut trips: Vec<TripSet> = walk
            .by_mask
            .into_iter()
            .map(|(mask, mut orders)| {
                // By duration, ties by sequence: the same list whatever the walk's order.
                orders.sort_by(|a, b| a.duration.total_cmp(&b.duration).then(a.seq.cmp(&b.seq)));
                let mut kept: Vec<Order> = Vec::new();
                for o in orders {
                    // Dropped only when a kept, no longer order is on time from clearly later
                    // starts (the margin keeps near ties, which rounding could reverse).
                    let dominated = kept.iter().any(|k| k.latest >= o.latest + 1e-9);
                    if !dominated {
                        kept.push(o);
                    }
                }
                TripSet { mask, orders: kept }
            })
            .collect();
        trips.sort_by_key(|t| (t.mask.count_ones(), t.mask));
        Some((trips, walk.count))
    }

    /// Extends `walk.seq` (arrived at time `t` with `left` km of range) by every next task;
    /// false once past the budget.
    fn extend(&self, walk: &mut Walk, t: f64, left: f64) -> bool {
        if walk.seq.len() == walk.size {
            return true;
        }
        let here = walk.seq.last().map_or(self.env.depot, |&l| self.pos(l));
        let mask = walk.seq.iter().fold(0u64, |m, &i| m | 1 << i);
        for j in 0..self.tasks.len() as u8 {
            if mask & 1 << j != 0 {
                continue;
            }
            let leg = here.dist(self.pos(j));
            let arrive = self.arrival(t, leg);
            if arrive > self.tasks[j as usize].deadline || leg + self.to_depot(j) > left {
                continue;
            }
            walk.count += 1;
            if walk.count > walk.budget {
                return false;
            }
            walk.seq.push(j);
            walk.legs.push(leg);
            let order = self.order_of(&walk.seq, &walk.legs);
            let kept = walk.by_mask.entry(mask | 1 << j).or_default();
            // Most sets have few useful orders: a dominated one is not even stored.
            if !kept
                .iter()
                .any(|k| k.duration <= order.duration && k.latest >= order.latest + 1e-9)
            {
                kept.push(order);
            }
            let ok = self.extend(walk, arrive, left - leg);
            walk.seq.pop();
            walk.legs.pop();
            if !ok {
                return false;
            }
        }
        true
    }

    fn order_of(&self, seq: &[u8], legs: &[f64]) -> Order {
        let mut t = 0.0;
        let mut latest = f64::INFINITY;
        for (&i, &leg) in seq.iter().zip(legs) {
            t = self.arrival(t, leg);
            latest = latest.min(self.tasks[i as usize].deadline - t);
        }
        let back = seq.last().map_or(0.0, |&l| self.to_depot(l));
        Order {
            seq: seq.to_vec(),
            legs: legs.to_vec(),
            back,
            duration: self.arrival(t, back),
            latest,
        }
    }

    /// The return time of `order` started at `start`, if every visit is on time (the world's
    /// arithmetic, leg by leg, as the plan replay computes it).
    fn run_order(&self, order: &Order, start: f64) -> Option<f64> {
        if start > order.latest + 1e-6 {
            return None;
        }
        let mut t = start;
        for (&i, &leg) in order.seq.iter().zip(&order.legs) {
            t = self.arrival(t, leg);
            if t > self.tasks[i as usize].deadline {
                return None;
            }
        }
        Some(self.arrival(t, order.back))
    }

    /// The energy condition: robots back at the depot at `free` (one entry per robot still
    /// working) can deliver the remaining demands `r` of the tasks in `open` by their deadlines
    /// only if, for every deadline tau, the robot time the units due by tau cost (at least
    /// `unit_cost` each) fits in what the robots have before tau: per robot, tau - f, plus at
    /// most min(max out, tau - f) for its last trip, which need not come back before tau. Also
    /// every open task must be reachable by its deadline. Necessary, not sufficient.
    pub fn energy_ok(&self, r: &[u32], open: u64, free: &[f64]) -> bool {
        if open == 0 {
            return true;
        }
        let first = free.iter().copied().fold(f64::INFINITY, f64::min);
        if !first.is_finite() {
            return false;
        }
        let mut tmax = 0.0f64;
        for i in Bits(open) {
            let t = &self.tasks[i];
            // The direct leg, with a margin: a path through other tasks can be an ulp faster.
            if self.arrival(first, self.to_depot(i as u8)) > t.deadline + slack(t.deadline) {
                return false;
            }
            tmax = tmax.max(t.out);
        }
        let mut need = 0.0;
        for &i in &self.by_deadline {
            if open & (1 << i) == 0 {
                continue;
            }
            let t = &self.tasks[i as usize];
            need += f64::from(r[i as usize]) * t.unit_cost;
            let tau = t.deadline;
            let cap: f64 = free
                .iter()
                .map(|&f| {
                    let a = tau - f;
                    if a > 0.0 {
                        a + a.min(tmax)
                    } else {
                        0.0
                    }
                })
                .sum();
            // A relative margin for rounding: the bound must never cut a real plan.
            if need > cap * (1.0 + 1e-9) + 1e-9 {
                return false;
            }
        }
        true
    }

    /// The energy condition for the whole demand of `set` from the start state.
    pub fn passes_at_start(&self, set: u64) -> bool {
        self.energy_ok(&self.demands, set, &self.at_start)
    }

    /// The most tasks whose whole demand passes the energy condition from the start (every
    /// robot at the depot at t = 0): an upper bound on the tasks any plan completes. The
    /// condition is one capacity per deadline on the sum of `demand x unit_cost` over the
    /// chosen tasks due by then, so the most tasks is Moore and Hodgson's rule: take the tasks
    /// by deadline and, whenever the capacity at the current deadline is exceeded, drop the
    /// costliest taken so far (tested against enumeration).
    pub fn count_bound(&self) -> usize {
        let all: u64 = Bits::full(self.tasks.len());
        let tmax = self.tasks.iter().map(|t| t.out).fold(0.0, f64::max);
        let m = self.robots as f64;
        let mut taken: Vec<f64> = Vec::new();
        let mut need = 0.0;
        for &i in &self.by_deadline {
            if all & (1 << i) == 0 {
                continue;
            }
            let t = &self.tasks[i as usize];
            let p = f64::from(t.demand) * t.unit_cost;
            taken.push(p);
            need += p;
            let tau = t.deadline;
            let cap = m * (tau + tau.min(tmax));
            while need > cap * (1.0 + 1e-9) + 1e-9 {
                let (at, _) = taken
                    .iter()
                    .enumerate()
                    .max_by(|a, b| a.1.total_cmp(b.1))
                    .expect("taken is not empty while need > 0");
                need -= taken.swap_remove(at);
            }
        }
        taken.len()
    }

    /// Decides whether a plan completes every task of `set` (local mask), using the trip sets
    /// of at most `max_size` tasks, within `budget` search nodes and until `until`.
    pub fn feasible(
        &mut self,
        set: u64,
        max_size: usize,
        budget: u64,
        until: Instant,
        strategy: Strategy,
    ) -> Outcome {
        let sets: Vec<usize> = (0..self.trips.len())
            .filter(|&s| {
                let m = self.trips[s].mask;
                m & !set == 0 && m.count_ones() as usize <= max_size
            })
            .collect();
        let mut r = vec![0u32; self.tasks.len()];
        for i in Bits(set) {
            r[i] = self.tasks[i].demand;
        }
        let mut search = Search {
            inst: self,
            sets,
            nodes: 0,
            budget,
            until,
            stopped: false,
            failed: HashMap::new(),
            remembered: 0,
            strategy,
            path: vec![Vec::new(); self.robots],
        };
        let mut free = vec![0.0; self.robots];
        let found = search.dfs(&mut free, &mut r, set);
        let (nodes, stopped, path) = (search.nodes, search.stopped, search.path);
        self.counters.searches += 1;
        self.counters.nodes += nodes;
        if found {
            Outcome::Found(path)
        } else if stopped {
            Outcome::Unknown
        } else {
            Outcome::Infeasible
        }
    }
}

/// A rounding margin for a comparison with a deadline, s.
fn slack(deadline: f64) -> f64 {
    1e-9 * deadline.abs().max(1.0)
}

/// The bits of a mask, lowest first.
#[derive(Clone, Copy)]
pub struct Bits(pub u64);

impl Bits {
    pub fn full(n: usize) -> u64 {
        if n >= 64 {
            u64::MAX
        } else {
            (1u64 << n) - 1
        }
    }
}

impl Iterator for Bits {
    type Item = usize;
    fn next(&mut self) -> Option<usize> {
        if self.0 == 0 {
            return None;
        }
        let i = self.0.trailing_zeros() as usize;
        self.0 &= self.0 - 1;
        Some(i)
    }
}

/// The state of [`Instance::enumerate`].
struct Walk {
    by_mask: HashMap<u64, Vec<Order>>,
    count: u64,
    budget: u64,
    size: usize,
    seq: Vec<u8>,
    legs: Vec<f64>,
}

/// States remembered as failed, at most (then no more are added).
const MEMO_LIMIT: usize = 2_000_000;

/// Failed states remembered per vector of remaining demands, at most.
const MEMO_PER_DEMAND: usize = 32;

struct Search<'a, 'e> {
    inst: &'a Instance<'e>,
    sets: Vec<usize>,
    nodes: u64,
    budget: u64,
    until: Instant,
    stopped: bool,
    /// Failed states: per vector of remaining demands, the sorted times the robots were back.
    failed: HashMap<Vec<u32>, Vec<Vec<f64>>>,
    remembered: usize,
    strategy: Strategy,
    path: Vec<Vec<Trip>>,
}

/// The order in which a feasibility search tries a robot's trips. Every strategy tries every
/// trip (the search stays exact); they differ in which plan they meet first, so a set that
/// one misses within a node budget another may find.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    /// Trips with the most urgent open task first (least slack: deadline minus travel from
    /// the depot), then the most units per second.
    Urgent,
    /// The most units per second first.
    Rate,
    /// Trips with the most urgent open task first, then the earliest return.
    UrgentShort,
    /// As `Urgent`, with each trip set's rate scaled by a factor in [0.5, 1.5) drawn from
    /// the set and the seed: a restart that meets other plans first.
    Noisy(u64),
}

impl Strategy {
    pub const ALL: [Strategy; 3] = [Strategy::Urgent, Strategy::Rate, Strategy::UrgentShort];

    /// A factor in [0.5, 1.5) from the trip set `s` and `seed` (SplitMix64's finaliser).
    fn noise(seed: u64, s: usize) -> f64 {
        let mut z = seed ^ (s as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        0.5 + (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Candidate {
    set: usize,
    order: usize,
    end: f64,
    q: Vec<u32>,
    urgent: bool,
    rate: f64,
}

impl Search<'_, '_> {
    /// Whether a state with these demands and robots back no earlier than some failed one's
    /// (both sorted; +inf for a robot that stopped) is known to fail: a robot back later can do
    /// nothing that it could not do back earlier (waiting never helps).
    fn known_failed(&self, key: &[u32], sorted: &[f64]) -> bool {
        self.failed.get(key).is_some_and(|list| {
            list.iter()
                .any(|f| f.iter().zip(sorted).all(|(a, b)| a <= b))
        })
    }

    fn remember_failed(&mut self, key: Vec<u32>, sorted: Vec<f64>) {
        if self.remembered >= MEMO_LIMIT {
            return;
        }
        let list = self.failed.entry(key).or_default();
        // The new state dominates those it is no later than: they go.
        list.retain(|f| !sorted.iter().zip(f).all(|(a, b)| a <= b));
        if list.len() < MEMO_PER_DEMAND {
            list.push(sorted);
            self.remembered += 1;
        }
    }

    /// Whether the robots, back at the depot at `free` (+inf: stopped), can still deliver `r`
    /// to the tasks of `open`. On success `path` holds the plan.
    fn dfs(&mut self, free: &mut [f64], r: &mut [u32], open: u64) -> bool {
        if open == 0 {
            return true;
        }
        self.nodes += 1;
        if self.nodes > self.budget
            || (self.nodes.is_multiple_of(256) && Instant::now() >= self.until)
        {
            self.stopped = true;
            return false;
        }
        if self.stopped {
            return false;
        }
        let working: Vec<f64> = free.iter().copied().filter(|f| f.is_finite()).collect();
        if !self.inst.energy_ok(r, open, &working) {
            return false;
        }
        // The memo key: the remaining demands (free times are compared, not hashed).
        let key = r.to_vec();
        let mut sorted = free.to_vec();
        sorted.sort_by(f64::total_cmp);
        if self.known_failed(&key, &sorted) {
            return false;
        }
        // The robot back first (the lowest index among ties: robots are alike).
        let (k, start) = free
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, f)| f.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("energy_ok holds, so some robot works");
        let cands = self.candidates(start, r, open);
        let found = if cands.is_empty() {
            // No trip to make: this robot stops.
            free[k] = f64::INFINITY;
            let found = self.dfs(free, r, open);
            free[k] = start;
            found
        } else {
            let mut found = false;
            for c in cands {
                let inst = self.inst;
                let order = &inst.trips[c.set].orders[c.order];
                let mut now_open = open;
                for (&i, &q) in order.seq.iter().zip(&c.q) {
                    r[i as usize] -= q;
                    if r[i as usize] == 0 {
                        now_open &= !(1 << i);
                    }
                }
                free[k] = c.end;
                self.path[k].push(Trip {
                    visits: order.seq.iter().copied().zip(c.q.iter().copied()).collect(),
                });
                if self.dfs(free, r, now_open) {
                    found = true;
                    break;
                }
                self.path[k].pop();
                free[k] = start;
                for (&i, &q) in order.seq.iter().zip(&c.q) {
                    r[i as usize] += q;
                }
                if self.stopped {
                    break;
                }
            }
            found
        };
        if !found && !self.stopped {
            self.remember_failed(key, sorted);
        }
        found
    }

    /// Every trip the robot back at `start` can make: a set of open tasks, its shortest order
    /// on time from `start`, and each way to deliver min(payload, their remaining demand) with
    /// at least one unit to each. The most urgent open task's trips come first, then those
    /// that deliver the most per second.
    fn candidates(&self, start: f64, r: &[u32], open: u64) -> Vec<Candidate> {
        let inst = self.inst;
        let urgent = Bits(open)
            .min_by(|&a, &b| {
                let sa = inst.tasks[a].deadline - inst.tasks[a].out;
                let sb = inst.tasks[b].deadline - inst.tasks[b].out;
                sa.total_cmp(&sb)
            })
            .map_or(0, |i| 1u64 << i);
        let mut out = Vec::new();
        for &s in &self.sets {
            let set = &inst.trips[s];
            if set.mask & !open != 0 {
                continue;
            }
            // The earliest return from this start among the orders on time (not the shortest
            // from t = 0, which rounding could put an ulp behind).
            let Some((o, end)) = set
                .orders
                .iter()
                .enumerate()
                .filter_map(|(o, order)| inst.run_order(order, start).map(|e| (o, e)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
            else {
                continue;
            };
            let order = &set.orders[o];
            let need: Vec<u32> = order.seq.iter().map(|&i| r[i as usize]).collect();
            let total: u32 = need.iter().sum();
            let load = inst.capacity.min(total);
            let rate = f64::from(load) / (end - start).max(1e-9);
            splits(&need, load, &mut Vec::new(), &mut |q| {
                out.push(Candidate {
                    set: s,
                    order: o,
                    end,
                    q: q.to_vec(),
                    urgent: set.mask & urgent != 0,
                    rate,
                })
            });
        }
        match self.strategy {
            Strategy::Urgent => {
                out.sort_by(|a, b| b.urgent.cmp(&a.urgent).then(b.rate.total_cmp(&a.rate)))
            }
            Strategy::Rate => out.sort_by(|a, b| b.rate.total_cmp(&a.rate)),
            Strategy::UrgentShort => {
                out.sort_by(|a, b| b.urgent.cmp(&a.urgent).then(a.end.total_cmp(&b.end)))
            }
            Strategy::Noisy(seed) => {
                for c in &mut out {
                    c.rate *= Strategy::noise(seed, c.set);
                }
                out.sort_by(|a, b| b.urgent.cmp(&a.urgent).then(b.rate.total_cmp(&a.rate)))
            }
        }
        out
    }
}

/// Calls `f` with every q, 1 <= q[j] <= need[j], summing to `load`.
fn splits(need: &[u32], load: u32, prefix: &mut Vec<u32>, f: &mut dyn FnMut(&[u32])) {
    let j = prefix.len();
    if j == need.len() {
        if load == 0 {
            f(prefix);
        }
        return;
    }
    let rest = (need.len() - j - 1) as u32;
    let rest_max: u32 = need[j + 1..].iter().sum();
    // At least one unit for each later task, at most what they need.
    let lo = 1.max(load.saturating_sub(rest_max));
    let hi = need[j].min(load.saturating_sub(rest));
    for q in lo..=hi {
        prefix.push(q);
        splits(need, load - q, prefix, f);
        prefix.pop();
    }
}
