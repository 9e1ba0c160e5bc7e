//! The one seam between `mrta eval` and the rest of the `mrta` command: loading a method,
//! running one episode on either engine, and the shared file helpers. Everything else under
//! `eval/` sees only the types defined here, so a change to the engines' entry points is a
//! change to this file alone.

use std::time::Instant;

use mrta_common::measure::median;
use mrta_common::Scenario;
use mrta_policy::{PolicySpec, Sampling};

use crate::cli::Engine;

/// The method name of the offline optimum (`mrta solve`).
pub const EXACT: &str = "exact";

/// The offline optimum runs on cells of at most this many tasks; larger cells leave it out.
pub const EXACT_MAX_TASKS: usize = 25;

/// What a method runs.
enum Kind {
    /// A policy, on the engine of the evaluation.
    Policy(PolicySpec),
    /// The offline optimum of `mrta solve` (mrta-exact), under a time limit per scenario.
    Exact,
    /// The one-step lookahead over the expert (centralised; local engine whatever `--engine`).
    Lookahead(mrta_common::lookahead::Options),
}

/// A method, loaded and checked: its `--policy` value and what it parsed to.
pub struct Method {
    /// The column `method` of results.csv.
    pub label: String,
    /// The `mrta run --policy` value, or `exact`.
    pub policy: String,
    kind: Kind,
}

impl Method {
    /// Parses and loads `policy` as `mrta run --policy` does (greedy: a per-robot config may
    /// set `sample`), or takes `exact`; a bad name or file is refused here, before any
    /// episode runs.
    pub fn load(label: &str, policy: &str) -> anyhow::Result<Method> {
        let kind = if policy == EXACT {
            Kind::Exact
        } else if let Some(opts) = crate::run::parse_lookahead(policy)? {
            Kind::Lookahead(opts)
        } else {
            Kind::Policy(PolicySpec::parse(policy, Sampling::default())?)
        };
        Ok(Method {
            label: label.to_string(),
            policy: policy.to_string(),
            kind,
        })
    }

    /// Whether this is the offline optimum.
    pub fn is_exact(&self) -> bool {
        matches!(self.kind, Kind::Exact)
    }

    /// The policy files it loaded, as (path, sha256), each once (none for a built-in rule).
    pub fn files(&self) -> Vec<(String, String)> {
        match &self.kind {
            Kind::Policy(spec) => spec
                .files()
                .into_iter()
                .map(|f| (f.path, f.sha256))
                .collect(),
            Kind::Exact | Kind::Lookahead(_) => Vec::new(),
        }
    }

    /// Refuses a per-robot config that names a robot the cell does not have.
    pub fn check_robots(&self, robots: u32) -> anyhow::Result<()> {
        match &self.kind {
            Kind::Policy(spec) => Ok(spec.check_robots(robots)?),
            Kind::Exact | Kind::Lookahead(_) => Ok(()),
        }
    }
}

/// What one finished episode measured.
#[derive(Clone, Debug, PartialEq)]
pub struct Measured {
    pub completion_rate: f64,
    pub tasks_done: u64,
    pub tasks_total: u64,
    pub decisions: u64,
    /// Compute spent in decisions, summed over the episode (as `mrta run` measures it).
    pub decide_s_total: f64,
    /// Median compute per decision (NaN without decisions).
    pub decide_s_median: f64,
    /// Wall time of the whole episode (for the swarm: processes started to all exited).
    pub episode_s: f64,
    /// The offline optimum only: the solver's upper bound on tasks done (= tasks_done when
    /// proven optimal).
    pub bound: Option<u64>,
}

/// Why an episode has no result.
#[derive(Debug)]
pub enum Failure {
    /// The episode failed; the message is its error chain.
    Error(String),
    /// The user interrupted the run (Ctrl-C, SIGTERM during a swarm episode): the evaluation
    /// stops and writes no row for it.
    Interrupted(String),
}

/// Runs one episode of `method` on `scenario` with run seed `seed`. `drill` is the failure
/// drill of the tests: the local engine fails at once, the swarm's world-sim is killed after
/// the first event (a real failure path: the swarm survives robots, not its world).
pub fn run_episode(
    scenario: &Scenario,
    method: &Method,
    seed: u64,
    engine: Engine,
    drill: bool,
    exact_time_limit: f64,
) -> Result<Measured, Failure> {
    let started = Instant::now();
    let spec = match &method.kind {
        Kind::Policy(spec) => spec,
        Kind::Exact => {
            if drill {
                return Err(drilled());
            }
            return run_exact(scenario, seed, exact_time_limit);
        }
        Kind::Lookahead(opts) => {
            if drill {
                return Err(drilled());
            }
            // Centralised: the local engine, whatever `engine`.
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                crate::run::run_lookahead(scenario, opts, seed)
            }));
            let (result, times, _) = run.map_err(|p| Failure::Error(panic_message(&*p)))?;
            let (done, total) = (result.tasks_done, result.tasks_total);
            return Ok(measured(
                done,
                total,
                result.decisions.len(),
                times,
                started,
            ));
        }
    };
    let (done, total, decisions, times) = match engine {
        Engine::Local => {
            if drill {
                return Err(drilled());
            }
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                crate::run::run_local_with(scenario, &|s, k| spec.instantiate(s, k), seed, false)
            }));
            let (result, times) = run.map_err(|p| Failure::Error(panic_message(&*p)))?;
            (
                result.tasks_done,
                result.tasks_total,
                result.decisions.len(),
                times,
            )
        }
        Engine::Swarm => {
            let opts = crate::swarm::SwarmOptions {
                kill_world_at: drill.then_some(1),
                ..Default::default()
            };
            let run =
                crate::swarm::run_swarm(scenario, &method.policy, seed, &opts).map_err(|e| {
                    let text = one_line(&format!("{e:#}"));
                    if text.starts_with("interrupted (") {
                        Failure::Interrupted(text)
                    } else {
                        Failure::Error(text)
                    }
                })?;
            // As `mrta run`: every robot-node must have run what this process loaded.
            for (k, name) in run.result.produced_by.policies.iter().enumerate() {
                let want = spec.policy_name(k as u32);
                if *name != want {
                    return Err(Failure::Error(format!(
                        "robot-node {k} ran policy {name:?}, expected {want:?}"
                    )));
                }
            }
            let times = run.stats.decision_seconds();
            (
                run.result.tasks_done,
                run.result.tasks_total,
                run.result.decisions.len(),
                times,
            )
        }
    };
    Ok(measured(done, total, decisions, times, started))
}

/// What an episode of `decisions` decisions timed `times` measured, `started` when it began.
fn measured(
    done: usize,
    total: usize,
    decisions: usize,
    mut times: Vec<f64>,
    started: Instant,
) -> Measured {
    let episode_s = started.elapsed().as_secs_f64();
    let decide_s_total = times.iter().sum();
    Measured {
        completion_rate: if total == 0 {
            0.0
        } else {
            done as f64 / total as f64
        },
        tasks_done: done as u64,
        tasks_total: total as u64,
        decisions: decisions as u64,
        decide_s_total,
        decide_s_median: median(&mut times),
        episode_s,
        bound: None,
    }
}

/// The failure of the drill (`--drill-fail`).
fn drilled() -> Failure {
    Failure::Error("failure drill (--drill-fail): this episode was made to fail".into())
}

/// The offline optimum of `scenario` (the expert's warm start with run seed `seed`): its
/// plan's tasks done, its bound, the solve time as the decision time of one decision-free
/// episode.
fn run_exact(scenario: &Scenario, seed: u64, time_limit: f64) -> Result<Measured, Failure> {
    let started = Instant::now();
    let env = mrta_common::env::Env::new(scenario);
    let opts = mrta_exact::Options {
        time_limit,
        seed,
        ..mrta_exact::Options::default()
    };
    let solved = mrta_exact::solve(&env, &opts)
        .map_err(|e| Failure::Error(one_line(&format!("exact: {e}"))))?;
    let total = env.num_tasks() as u64;
    let done = solved.plan.tasks_done as u64;
    Ok(Measured {
        completion_rate: if total == 0 {
            0.0
        } else {
            done as f64 / total as f64
        },
        tasks_done: done,
        tasks_total: total,
        decisions: 0,
        decide_s_total: solved.plan.seconds,
        decide_s_median: f64::NAN,
        episode_s: started.elapsed().as_secs_f64(),
        bound: Some(solved.plan.bound as u64),
    })
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    let text = if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".to_string()
    };
    one_line(&format!("the episode panicked: {text}"))
}

/// An error chain on one line (a CSV field never holds a line break).
pub fn one_line(text: &str) -> String {
    text.split(['\n', '\r'])
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" | ")
}
