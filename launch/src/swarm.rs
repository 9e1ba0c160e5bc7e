//! `mrta run --engine swarm`: starts a world-sim and one robot-node process per robot (this
//! binary again, through its hidden `world-sim` and `robot-node` commands), shows progress,
//! and returns the world's result. Every child ends when the run ends, fails, or is
//! interrupted: each is killed and reaped on every path out of [`run_swarm`], and each also
//! exits by itself when this process dies (its standard input, held here, closes).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use mrta_common::result::{Provenance, RunResult};
use mrta_common::Scenario;
use mrta_policy::Sampling;
use mrta_robot_node::net::{Role, ZenohArgs};
use mrta_world_sim::SwarmStats;
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::{Child, Command};
use tokio::sync::broadcast;
use tokio::task::JoinSet;

use crate::files::sha256_hex;

/// How a swarm run is started. `Default` is what `mrta run --engine swarm` uses.
#[derive(Debug, Clone)]
pub struct SwarmOptions {
    /// The multi-call `mrta` binary to start the children from [default: this executable].
    pub program: Option<PathBuf>,
    /// Run id, the key prefix `mrta/<run_id>/` [default: unique per process and run].
    pub run_id: Option<String>,
    /// The world-sim's router endpoint [default: `tcp/127.0.0.1:<free port>`].
    pub endpoint: Option<String>,
    /// Seconds any process waits for a message the protocol promises.
    pub timeout: f64,
    /// Seconds the world waits for every robot to come up.
    pub startup_timeout: f64,
    /// Draw progress (events, simulated time) on standard error.
    pub progress: bool,
    /// Failure drill for tests: SIGKILL robot `.0` once the world reports `.1` events done.
    pub kill_robot_at: Option<(u32, u64)>,
    /// ONNX policies: greedy or drawn (`--sample`, `--epsilon`), passed to every robot-node.
    pub sampling: Sampling,
    /// The user's zenoh flags: `--zenoh-config` goes to every child; `--listen` and `--connect`
    /// to the world-sim, in addition to the loopback endpoint its robots connect to.
    pub zenoh: ZenohArgs,
}

impl Default for SwarmOptions {
    fn default() -> Self {
        SwarmOptions {
            program: None,
            run_id: None,
            endpoint: None,
            timeout: 30.0,
            startup_timeout: 120.0,
            progress: false,
            kill_robot_at: None,
            sampling: Sampling::default(),
            zenoh: ZenohArgs::default(),
        }
    }
}

/// A finished swarm run.
#[derive(Debug, Clone)]
pub struct SwarmRun {
    pub result: RunResult,
    /// What the world-sim measured, robots' reports included.
    pub stats: SwarmStats,
    /// From starting the world-sim to every robot being ready (processes started, sessions
    /// open, subscribed).
    pub startup_seconds: f64,
    /// From starting the world-sim to every child having exited.
    pub total_seconds: f64,
    pub run_id: String,
}

impl SwarmRun {
    /// Every decision's compute time, robot by robot.
    pub fn decision_seconds(&self) -> Vec<f64> {
        self.stats
            .robots
            .iter()
            .flatten()
            .flat_map(|s| s.decide_seconds.iter().copied())
            .collect()
    }
}

/// zenoh's threads in a child (see the constant), unless the user set ZENOH_RUNTIME.
fn zenoh_runtime(cmd: &mut Command) {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        cmd.env("ZENOH_RUNTIME", mrta_robot_node::net::SWARM_ZENOH_RUNTIME);
    }
}

/// A port that was free a moment ago on 127.0.0.1.
pub fn free_port() -> anyhow::Result<u16> {
    let l = TcpListener::bind("127.0.0.1:0").context("cannot find a free TCP port")?;
    Ok(l.local_addr()?.port())
}

fn default_run_id() -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static COUNT: AtomicU32 = AtomicU32::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!(
        "r{}-{}-{nanos:x}",
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    )
}

/// A folder removed when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs one episode on the swarm engine. `policy` is a `--policy` value (a built-in name, an
/// ONNX file, a per-robot config); each robot-node loads it and refuses a bad one before the
/// run starts (`mrta run` checks it here first). The result names the policy each robot
/// reported running, and the sum of their fallbacks.
pub fn run_swarm(
    scenario: &Scenario,
    policy: &str,
    seed: u64,
    opts: &SwarmOptions,
) -> anyhow::Result<SwarmRun> {
    // A zenoh config file that does not parse is refused before any process starts.
    opts.zenoh.config(Role::Router)?;
    opts.zenoh.config(Role::Client)?;
    let program = match &opts.program {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("cannot find this executable")?,
    };
    let run_id = opts.run_id.clone().unwrap_or_else(default_run_id);
    mrta_robot_node::net::check_run_id(&run_id)?;
    let endpoint = match &opts.endpoint {
        Some(e) => e.clone(),
        None => format!("tcp/127.0.0.1:{}", free_port()?),
    };
    let dir = TempDir(std::env::temp_dir().join(format!("mrta-swarm-{run_id}")));
    std::fs::create_dir_all(&dir.0)
        .with_context(|| format!("cannot create {}", dir.0.display()))?;
    let scenario_json = scenario.to_json();
    let scenario_path = dir.0.join("scenario.json");
    std::fs::write(&scenario_path, &scenario_json)
        .with_context(|| format!("cannot write {}", scenario_path.display()))?;
    let launch = Launch {
        program,
        run_id: run_id.clone(),
        endpoint,
        scenario: scenario_path,
        dir: dir.0.clone(),
        policy: policy.to_string(),
        seed,
        robots: scenario.robots.count,
        opts: opts.clone(),
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    let (mut result, stats, startup_seconds, total_seconds) = runtime.block_on(launch.run())?;
    result.produced_by = Provenance {
        producer: format!("mrta {}", env!("CARGO_PKG_VERSION")),
        engine: "swarm".to_string(),
        // What the robots reported in their Byes (the world-sim loads no policy).
        policies: std::mem::take(&mut result.produced_by.policies),
        seed,
        scenario_sha256: sha256_hex(scenario_json.as_bytes()),
        comm_range: scenario.comm_range,
    };
    Ok(SwarmRun {
        result,
        stats,
        startup_seconds,
        total_seconds,
        run_id,
    })
}

struct Launch {
    program: PathBuf,
    run_id: String,
    endpoint: String,
    scenario: PathBuf,
    dir: PathBuf,
    policy: String,
    seed: u64,
    robots: u32,
    opts: SwarmOptions,
}

/// What ended the wait on the world-sim.
enum Ended {
    World(std::io::Result<ExitStatus>),
    Robot(u32, String),
    Signal(&'static str),
}

fn describe(status: &std::io::Result<ExitStatus>) -> String {
    match status {
        Ok(s) => s.to_string(),
        Err(e) => format!("cannot wait for it: {e}"),
    }
}

impl Launch {
    fn common_args(&self, cmd: &mut Command) {
        if let Some(file) = &self.opts.zenoh.zenoh_config {
            cmd.arg("--zenoh-config").arg(file);
        }
        cmd.arg("--scenario")
            .arg(&self.scenario)
            .arg("--seed")
            .arg(self.seed.to_string())
            .arg("--run-id")
            .arg(&self.run_id)
            .arg("--timeout")
            .arg(self.opts.timeout.to_string())
            .arg("--lifeline")
            .stdin(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true);
    }

    fn spawn_robot(&self, k: u32) -> anyhow::Result<Child> {
        let mut cmd = Command::new(&self.program);
        cmd.arg("robot-node").arg("--robot").arg(k.to_string());
        self.common_args(&mut cmd);
        cmd.arg("--policy").arg(&self.policy);
        if self.opts.sampling.sample {
            cmd.arg("--sample");
        }
        cmd.arg("--epsilon")
            .arg(self.opts.sampling.epsilon.to_string());
        zenoh_runtime(&mut cmd);
        cmd.arg("--connect")
            .arg(&self.endpoint)
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("cannot start robot-node {k} ({})", self.program.display()))
    }

    async fn run(self) -> anyhow::Result<(RunResult, SwarmStats, f64, f64)> {
        let started = Instant::now();
        let out = self.dir.join("result.json");
        let stats_path = self.dir.join("stats.json");
        let mut cmd = Command::new(&self.program);
        cmd.arg("world-sim");
        self.common_args(&mut cmd);
        zenoh_runtime(&mut cmd);
        for e in &self.opts.zenoh.listen {
            cmd.arg("--listen").arg(e);
        }
        for e in &self.opts.zenoh.connect {
            cmd.arg("--connect").arg(e);
        }
        cmd.arg("--listen")
            .arg(&self.endpoint)
            .arg("--startup-timeout")
            .arg(self.opts.startup_timeout.to_string())
            .arg("--out")
            .arg(&out)
            .arg("--stats")
            .arg(&stats_path)
            .arg("--status")
            .stdout(Stdio::piped());
        let mut world = cmd
            .spawn()
            .with_context(|| format!("cannot start world-sim ({})", self.program.display()))?;
        let stdout = world
            .stdout
            .take()
            .ok_or_else(|| anyhow!("world-sim has no status pipe"))?;
        let mut lines = BufReader::new(stdout).lines();
        // `wait` closes stdin: hold it here, as the world-sim's lifeline.
        let _lifeline = world.stdin.take();

        // Robots are owned by tasks that end when their process does, or kill it on a word
        // here (`None`: all; `Some(k)`: robot k) or when the sender is gone.
        let (kill, _) = broadcast::channel::<Option<u32>>(16);
        let mut robots: JoinSet<(u32, std::io::Result<ExitStatus>)> = JoinSet::new();
        let mut interrupt = Signals::new()?;

        let mut world_error: Option<String> = None;
        let mut ready_at: Option<f64> = None;
        let mut drawn = Instant::now();
        let mut killed: Option<u32> = None;
        let ended = loop {
            tokio::select! {
                line = lines.next_line() => match line {
                    Ok(Some(line)) => {
                        let (word, rest) = line.split_once(' ').unwrap_or((line.as_str(), ""));
                        match word {
                            "listening" => {
                                for k in 0..self.robots {
                                    let mut child = self.spawn_robot(k)?;
                                    let mut stop = kill.subscribe();
                                    robots.spawn(async move {
                                        // `wait` closes stdin: hold it here, as the lifeline.
                                        let _lifeline = child.stdin.take();
                                        loop {
                                            tokio::select! {
                                                s = child.wait() => return (k, s),
                                                w = stop.recv() => match w {
                                                    Ok(Some(j)) if j != k => {}
                                                    _ => { let _ = child.start_kill(); }
                                                },
                                            }
                                        }
                                    });
                                }
                            }
                            "ready" => ready_at = Some(started.elapsed().as_secs_f64()),
                            "progress" => {
                                let mut it = rest.split(' ');
                                let events: u64 = it.next().and_then(|v| v.parse().ok()).unwrap_or(0);
                                let time: f64 = it.next().and_then(|v| v.parse().ok()).unwrap_or(0.0);
                                if let Some((k, n)) = self.opts.kill_robot_at {
                                    if killed.is_none() && events >= n {
                                        killed = Some(k);
                                        let _ = kill.send(Some(k));
                                    }
                                }
                                if self.opts.progress && drawn.elapsed() > Duration::from_millis(100) {
                                    drawn = Instant::now();
                                    eprint!("\r  events {events}, simulated time {time:.1} s   ");
                                }
                            }
                            "error" => world_error = Some(rest.to_string()),
                            _ => tracing::warn!("world-sim said {line:?}"),
                        }
                    }
                    // The world closed its status pipe: it is exiting.
                    Ok(None) | Err(_) => break Ended::World(world.wait().await),
                },
                Some(joined) = robots.join_next() => {
                    let (k, status) = joined.unwrap_or((u32::MAX, Err(std::io::Error::other("task failed"))));
                    // Before the run started the world cannot tell, so say it here; during
                    // the run the world sees the robot's liveliness go and reports it.
                    if ready_at.is_none() && killed != Some(k) {
                        break Ended::Robot(k, describe(&status));
                    }
                    tracing::debug!("robot-node {k} exited: {}", describe(&status));
                }
                s = interrupt.next() => break Ended::Signal(s),
            }
        };
        if self.opts.progress {
            eprintln!();
        }
        let outcome = match ended {
            Ended::World(Ok(s)) if s.success() => Ok(()),
            Ended::World(status) => Err(match world_error {
                Some(e) => anyhow!("the swarm run failed: {e}"),
                None => anyhow!("world-sim ended: {}", describe(&status)),
            }),
            Ended::Robot(k, how) => Err(anyhow!(
                "robot-node {k} exited before the run started: {how}"
            )),
            Ended::Signal(s) => Err(anyhow!(
                "interrupted ({s}): every process of the run was stopped"
            )),
        };
        // On success the robots are leaving on their own (the world said Stop and collected
        // their reports); give them a moment, then kill whatever is left, and reap everyone.
        let grace = if outcome.is_ok() {
            Duration::from_secs_f64(self.opts.timeout)
        } else {
            let _ = kill.send(None);
            let _ = world.start_kill();
            Duration::from_secs(10)
        };
        let reaped =
            tokio::time::timeout(grace, async { while robots.join_next().await.is_some() {} })
                .await;
        if reaped.is_err() {
            let _ = kill.send(None);
            while robots.join_next().await.is_some() {}
        }
        let _ = world.wait().await;
        outcome?;
        let total = started.elapsed().as_secs_f64();
        let result: RunResult = read_json(&out)?;
        let stats: SwarmStats = read_json(&stats_path)?;
        Ok((result, stats, ready_at.unwrap_or(f64::NAN), total))
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("world-sim wrote no {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid", path.display()))
}

/// Ctrl-C and SIGTERM.
struct Signals {
    int: tokio::signal::unix::Signal,
    term: tokio::signal::unix::Signal,
}

impl Signals {
    fn new() -> anyhow::Result<Self> {
        use tokio::signal::unix::{signal, SignalKind};
        Ok(Signals {
            int: signal(SignalKind::interrupt()).context("cannot watch SIGINT")?,
            term: signal(SignalKind::terminate()).context("cannot watch SIGTERM")?,
        })
    }

    async fn next(&mut self) -> &'static str {
        tokio::select! {
            _ = self.int.recv() => "SIGINT",
            _ = self.term.recv() => "SIGTERM",
        }
    }
}

/// One line of the swarm benchmark: a swarm episode next to the local engine on one scenario.
#[derive(Debug, Clone)]
pub struct SwarmBenchRow {
    pub preset: &'static str,
    /// The `--policy` value.
    pub policy: String,
    pub tasks: usize,
    pub robots: u32,
    pub decisions: usize,
    /// Median wall time of the local engine's whole episode.
    pub local_seconds: f64,
    /// Swarm: starting the processes until every robot is ready.
    pub startup_seconds: f64,
    /// Swarm: event 0 to the last choice (the world-sim's clock).
    pub episode_seconds: f64,
    /// Swarm: from starting the world-sim to every child having exited.
    pub total_seconds: f64,
    /// Swarm: the robots' decisions alone (knowledge to action, summed over robots); the
    /// rest of the episode is messaging.
    pub decide_seconds: f64,
    pub messages_per_decision: f64,
    pub bytes_per_decision: f64,
    /// The largest robot-node peak RSS (VmHWM), MiB.
    pub max_robot_rss_mib: f64,
    /// Whether the swarm's decision log and fallback count equal the local engine's.
    pub equal: bool,
}

/// Runs each size once on the swarm and `local_reps` times on the local engine (median), same
/// scenario, policy (a `--policy` value, used with `opts.sampling`), seed `seed`.
pub fn bench(
    preset: mrta_common::preset::Preset,
    sizes: &[(usize, u32)],
    seed: u64,
    local_reps: usize,
    policy: &str,
    opts: &SwarmOptions,
) -> anyhow::Result<Vec<SwarmBenchRow>> {
    let spec = mrta_policy::PolicySpec::parse(policy, opts.sampling)
        .with_context(|| format!("--policy {policy}"))?;
    let mut rows = Vec::new();
    for &(tasks, robots) in sizes {
        let scenario = preset.generate(tasks, robots, seed);
        let mut local_times = Vec::new();
        let mut local = None;
        for _ in 0..local_reps.max(1) {
            let t = Instant::now();
            let (r, _) = crate::run::run_local_with(
                &scenario,
                &|seed, k| spec.instantiate(seed, k),
                seed,
                false,
            );
            local_times.push(t.elapsed().as_secs_f64());
            local = Some(r);
        }
        let local = local.ok_or_else(|| anyhow!("no local run"))?;
        let swarm = run_swarm(&scenario, policy, seed, opts)?;
        let n = swarm.result.decisions.len().max(1) as f64;
        rows.push(SwarmBenchRow {
            preset: preset.name(),
            policy: policy.to_string(),
            tasks,
            robots,
            decisions: swarm.result.decisions.len(),
            local_seconds: crate::run::median(&mut local_times),
            startup_seconds: swarm.startup_seconds,
            episode_seconds: swarm.stats.episode_seconds,
            total_seconds: swarm.total_seconds,
            decide_seconds: swarm.decision_seconds().iter().sum(),
            messages_per_decision: swarm.stats.messages() as f64 / n,
            bytes_per_decision: swarm.stats.bytes() as f64 / n,
            max_robot_rss_mib: swarm.stats.max_robot_rss_kib() as f64 / 1024.0,
            equal: swarm.result.decisions == local.decisions
                && swarm.result.fallbacks == local.fallbacks,
        });
    }
    Ok(rows)
}

/// The benchmark as a table.
pub fn bench_table(rows: &[SwarmBenchRow]) -> String {
    let policy = rows.first().map_or("-", |r| r.policy.as_str());
    let mut s = format!(
        "swarm episode vs local engine (policy {policy}; swarm: one run, local: median)\n\
         preset   size     decisions  local s  startup s  episode s  decide s  total s  x local  msgs/dec  bytes/dec  robot RSS MiB  equal\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{:<8} {:<8} {:>9}  {:>7.3}  {:>9.3}  {:>9.3}  {:>8.3}  {:>7.3}  {:>7.1}  {:>8.1}  {:>9.0}  {:>13.1}  {}\n",
            r.preset,
            format!("{}x{}", r.tasks, r.robots),
            r.decisions,
            r.local_seconds,
            r.startup_seconds,
            r.episode_seconds,
            r.decide_seconds,
            r.total_seconds,
            r.episode_seconds / r.local_seconds,
            r.messages_per_decision,
            r.bytes_per_decision,
            r.max_robot_rss_mib,
            if r.equal { "yes" } else { "NO" },
        ));
    }
    s
}
