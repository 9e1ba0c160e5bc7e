//! `mrta generate` and `mrta run`.

use std::time::{Duration, Instant};

use anyhow::Context;
use mrta_common::decision::BuiltinPolicy;
use mrta_common::env::Env;
use mrta_common::local::{self, Observer};
use mrta_common::result::{Provenance, RunResult};
use mrta_common::robot::RobotBrain;
use mrta_common::Scenario;

use mrta_common::files::{read_scenario, write_atomic};
use mrta_common::measure::{median, DecisionTimer};

use crate::cli::{Engine, GenerateArgs, RunArgs};

pub fn generate(args: &GenerateArgs) -> anyhow::Result<()> {
    let json = args.preset.generate(args.seed)?.to_json();
    match &args.out {
        Some(path) => Ok(write_atomic(path, &json)?),
        None => {
            print!("{json}");
            Ok(())
        }
    }
}

/// `mrta key`: a new run key, owner-only, never over an existing file.
pub fn write_key(args: &crate::cli::KeyArgs) -> anyhow::Result<()> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let key = mrta_swarm::wire::RunKey::generate()
        .map_err(|e| anyhow::anyhow!("cannot draw a key: {e}"))?;
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&args.out)
        .with_context(|| format!("cannot create key file {}", args.out.display()))?;
    let written = writeln!(file, "{}", key.to_hex()).and_then(|()| file.sync_all());
    if let Err(e) = written {
        let _ = std::fs::remove_file(&args.out);
        return Err(e).with_context(|| format!("cannot write key file {}", args.out.display()));
    }
    Ok(())
}

/// `mrta router`: a zenoh router and nothing else, until killed (or its stdin closes).
pub fn router(args: &crate::cli::RouterArgs) -> anyhow::Result<()> {
    use mrta_swarm::net::{self, Net, Role};
    let config = args.zenoh.config(Role::Router, args.max_message_size)?;
    if args.lifeline {
        net::exit_when_stdin_closes("router".to_string());
    }
    net::runtime()?.block_on(async {
        let _net = Net::open(config, Duration::from_secs(30)).await?;
        std::future::pending::<anyhow::Result<()>>().await
    })
}

/// `mrta robots-copy`: the scenario without its online tasks, written whole or not at all.
pub fn robots_copy(args: &crate::cli::RobotsCopyArgs) -> anyhow::Result<()> {
    let scenario = read_scenario(&args.scenario)?;
    write_atomic(&args.out, scenario.robots_copy().to_json())?;
    Ok(())
}

/// Decision compute times (common's one clock) and, on a terminal, a progress line (events,
/// simulated time, tasks done) at most every 200 ms.
#[derive(Default)]
pub struct Progress {
    pub timer: DecisionTimer,
    /// Show progress on standard error.
    pub show: bool,
    last_shown: Option<Instant>,
}

impl Observer for Progress {
    fn decision_started(&mut self) {
        self.timer.decision_started();
    }
    fn decision_finished(&mut self) {
        self.timer.decision_finished();
    }
    fn event_done(&mut self, world: &mrta_common::world::World) {
        if !self.show {
            return;
        }
        let now = Instant::now();
        if self
            .last_shown
            .is_some_and(|t| now.duration_since(t).as_millis() < 200)
        {
            return;
        }
        self.last_shown = Some(now);
        eprint!(
            "\r  events {:>7}  simulated t = {:>7.1} s  tasks done {:>5}/{}",
            world.events(),
            world.now(),
            world.tasks_done(),
            world.remaining.len()
        );
    }
}

impl Progress {
    /// Clears the progress line, if one was shown.
    pub fn finish(&self) {
        if self.last_shown.is_some() {
            eprint!("\r{:72}\r", "");
        }
    }
}

/// The scenario a run uses: the file, or the preset draw; with the comm-range override applied.
pub fn scenario_for(args: &RunArgs) -> anyhow::Result<Scenario> {
    let mut scenario = match &args.scenario {
        Some(path) => read_scenario(path)?,
        None => args.preset.generate(args.seed)?,
    };
    if let Some(c) = args.comm_range {
        scenario.comm_range = c.0;
    }
    scenario.validate().context("scenario is not valid")?;
    Ok(scenario)
}

/// Runs one episode with the local engine and a built-in policy.
pub fn run_local(scenario: &Scenario, policy: BuiltinPolicy, seed: u64) -> (RunResult, Vec<f64>) {
    run_local_with(
        scenario,
        &|seed, k| policy.instantiate(seed, k),
        seed,
        false,
    )
}

/// Runs one episode with the local engine; `make(seed, k)` gives robot k its policy. Returns the
/// result and the decision times; shows progress on standard error if `progress`.
pub fn run_local_with(
    scenario: &Scenario,
    make: &dyn Fn(u64, u32) -> Box<dyn mrta_common::decision::Policy>,
    seed: u64,
    progress: bool,
) -> (RunResult, Vec<f64>) {
    let env = Env::new(scenario);
    let brains: Vec<RobotBrain> = (0..env.robots)
        .map(|k| RobotBrain::new(&env, k, make(seed, k)))
        .collect();
    let policies = brains.iter().map(|b| b.policy_name().to_string()).collect();
    let mut progress = Progress {
        show: progress,
        ..Default::default()
    };
    let (episode, brains) = local::LocalEngine::new(&env, brains).run(&mut progress);
    progress.finish();
    let produced_by = Provenance::new(Engine::Local.name(), policies, seed, scenario);
    let mut result = episode.result(produced_by);
    result.fallbacks = brains.iter().map(|b| b.policy_fallbacks()).sum();
    (result, progress.timer.seconds)
}

/// An episode of the one-step lookahead over the expert (`mrta eval --methods lookahead`; a
/// centralised reference, `mrta_common::lookahead`), on the local engine, and its decision
/// times (each decision's whole lookahead).
pub fn run_lookahead(
    scenario: &Scenario,
    opts: &mrta_common::lookahead::Options,
    seed: u64,
) -> (RunResult, Vec<f64>, mrta_common::lookahead::Stats) {
    let env = Env::new(scenario);
    let mut progress = Progress::default();
    let (episode, stats) =
        mrta_common::lookahead::run(&env, opts, &mut progress, &mut |_, _, _| {});
    let policies = vec![opts.method().to_string(); env.robots as usize];
    let produced_by = Provenance::new(Engine::Local.name(), policies, seed, scenario);
    (episode.result(produced_by), progress.timer.seconds, stats)
}

/// `lookahead` (8 candidate tasks per decision) or `lookahead:K` (K; 0 = every feasible task),
/// and the same as `lookahead-busy` (no waits at home where the expert takes a task).
pub fn parse_lookahead(policy: &str) -> anyhow::Result<Option<mrta_common::lookahead::Options>> {
    mrta_common::lookahead::Options::parse(policy).map_err(|_| {
        anyhow::anyhow!(
            "{policy:?}: expected `lookahead` or `lookahead:K` (K candidate tasks per \
             decision, 0 for all), or the same as `lookahead-busy` (no waits at home where the \
             expert takes a task)"
        )
    })
}

/// `mrta run`: everything is checked before anything runs or is written.
pub fn run(args: &RunArgs) -> anyhow::Result<RunResult> {
    let scenario = scenario_for(args)?;
    if let Some(opts) = parse_lookahead(&args.policy)? {
        anyhow::ensure!(
            args.engine == Engine::Local,
            "--policy {}: the lookahead is centralised (it forks the whole system at every \
             decision); it runs on --engine local only",
            args.policy
        );
        let (result, mut times, _) = run_lookahead(&scenario, &opts, args.seed);
        return finish(args, &scenario, result, &mut times);
    }
    let sampling = mrta_policy::Sampling {
        sample: args.sampling.sample,
        epsilon: args.sampling.epsilon,
    };
    let spec = mrta_policy::PolicySpec::parse(&args.policy, sampling)
        .with_context(|| format!("--policy {}", args.policy))?;
    spec.check_robots(scenario.robots.count)
        .with_context(|| format!("--policy {}", args.policy))?;
    let zenoh = args.zenoh();
    if args.engine == Engine::Local
        && (!zenoh.to_args().is_empty()
            || args.max_message_size.is_some()
            || args.robot_program.is_some())
    {
        anyhow::bail!(
            "--zenoh-config, --listen, --connect, --max-message-size and --robot-program apply \
             to --engine swarm only"
        );
    }
    // The children read it; refuse a FIFO, a device or an oversized file here, before any starts.
    mrta_common::files::check_config(zenoh.zenoh_config.as_deref(), "--zenoh-config")?;
    let (result, mut times) = match args.engine {
        Engine::Local => run_local_with(
            &scenario,
            &|seed, k| spec.instantiate(seed, k),
            args.seed,
            !args.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
        ),
        Engine::Swarm => {
            let opts = crate::swarm::SwarmOptions {
                progress: !args.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr()),
                sampling,
                zenoh,
                max_message_size: args.max_message_size,
                robot_program: args.robot_program.clone(),
                ..Default::default()
            };
            let run = crate::swarm::run_swarm(&scenario, &args.policy, args.seed, &opts)?;
            // Every robot-node loaded the same value: its report must name what this process
            // loaded (a robot that read another file would show another SHA-256).
            for (k, name) in run.result.produced_by.policies.iter().enumerate() {
                let want = spec.policy_name(k as u32);
                if *name != want {
                    anyhow::bail!("robot-node {k} ran policy {name:?}, expected {want:?}");
                }
            }
            let times = run.stats.decision_seconds();
            (run.result, times)
        }
    };
    finish(args, &scenario, result, &mut times)
}

/// The end of `mrta run`: the viewer page, the result file, the summary.
fn finish(
    args: &RunArgs,
    scenario: &Scenario,
    result: RunResult,
    times: &mut [f64],
) -> anyhow::Result<RunResult> {
    // The viewer is made before anything is written: a run whose page cannot be made leaves
    // no file.
    let page = match &args.view {
        Some(path) => {
            let labels = crate::view::Labels {
                scenario: args
                    .scenario
                    .as_ref()
                    .map_or("preset draw".to_string(), |p| p.display().to_string()),
                result: args
                    .out
                    .as_ref()
                    .map_or("mrta run".to_string(), |p| p.display().to_string()),
            };
            Some((path, crate::view::page_for_run(scenario, &result, &labels)?))
        }
        None => None,
    };
    if let Some(path) = &args.out {
        write_atomic(path, result.to_json())?;
    }
    if let Some((path, html)) = &page {
        write_atomic(path, html)?;
    }
    if !args.quiet {
        println!(
            "{} tasks x {} robots, policy {}, engine {}, comm range {}",
            result.tasks_total,
            scenario.robots.count,
            args.policy,
            args.engine.name(),
            scenario
                .comm_range
                .map_or("unlimited".to_string(), |c| format!("{c} km")),
        );
        println!(
            "tasks done {}/{} ({:.1}%), decisions {}, median compute per decision {:.1} us",
            result.tasks_done,
            result.tasks_total,
            100.0 * result.completion_rate,
            result.decisions.len(),
            median(times) * 1e6,
        );
        if let Some(path) = &args.out {
            println!("result written to {}", path.display());
        }
        if let Some(path) = &args.view {
            println!("episode viewer written to {}", path.display());
        }
    }
    Ok(result)
}
