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
use mrta_common::files::write_atomic;
use mrta_common::result::{Provenance, RunResult};
use mrta_common::Scenario;
use mrta_policy::Sampling;
use mrta_swarm::args::{RobotArgs, RunFlags, SamplingFlags, WorldArgs};
use mrta_swarm::keys::check_run_id;
use mrta_swarm::net::{Role, ZenohArgs, SWARM_ZENOH_RUNTIME};
use mrta_swarm::stats::SwarmStats;
use mrta_swarm::status::Status;
use mrta_swarm::wire::{message_limit, RunKey};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::process::ChildStdin;
use tokio::process::{Child, Command};
use tokio::sync::broadcast;
use tokio::task::JoinSet;

/// How a swarm run is started. `Default` is what `mrta run --engine swarm` uses.
#[derive(Debug, Clone)]
pub struct SwarmOptions {
    /// The multi-call `mrta` binary to start the children from [default: this executable].
    pub program: Option<PathBuf>,
    /// A robot-node binary of its own to start the robots from, without the `robot-node`
    /// subcommand [default: `program robot-node`].
    pub robot_program: Option<PathBuf>,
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
    /// Failure drill for tests, exact: the world holds event `.0` once it is started and this
    /// process SIGKILLs `.1` (its decider, a holder it calls, or a robot), then the run goes on.
    pub kill_at_hold: Option<(u64, Victim)>,
    /// With `kill_at_hold`: called (on its own thread, waited for) once the world holds the
    /// event and before the victim is killed, so a test acts at an exact point of the run.
    pub at_hold: Option<HoldHook>,
    /// Failure drill for tests: SIGSTOP robot `.0` once the world reports `.1` events done (a
    /// hung robot: its link stays open, and only the lease tells).
    pub stop_robot_at: Option<(u32, u64)>,
    /// Failure drill for tests: SIGKILL the world-sim once it reports this many events done
    /// (the run fails: a swarm survives its robots, not its world).
    pub kill_world_at: Option<u64>,
    /// Failure drill for tests: a robot the world declares failed is not SIGKILLed, and one
    /// `stop_robot_at` stopped gets SIGCONT instead: it wakes up in a run that went on
    /// without it, and the world fences it (tells it to stop).
    pub wake_failed: bool,
    /// Failure drill for tests: this robot withdraws its liveliness token before it sends its
    /// Bye (robot-node `--drill-late-bye`).
    pub late_bye: Option<u32>,
    /// ONNX policies: greedy or drawn (`--sample`, `--epsilon`), passed to every robot-node.
    pub sampling: Sampling,
    /// The run's message limit in bytes [default: `wire::message_limit` of the scenario].
    pub max_message_size: Option<usize>,
    /// The user's zenoh flags: `--zenoh-config` goes to every child; `--listen` and `--connect`
    /// to the world-sim, in addition to the loopback endpoint its robots connect to.
    pub zenoh: ZenohArgs,
}

impl Default for SwarmOptions {
    fn default() -> Self {
        SwarmOptions {
            program: None,
            robot_program: None,
            run_id: None,
            endpoint: None,
            timeout: 30.0,
            startup_timeout: 120.0,
            progress: false,
            kill_robot_at: None,
            kill_world_at: None,
            stop_robot_at: None,
            kill_at_hold: None,
            at_hold: None,
            wake_failed: false,
            late_bye: None,
            sampling: Sampling::default(),
            max_message_size: None,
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
    /// How each robot-node ended, by robot: its exit status (`exit status: 0`, `signal: 9
    /// (SIGKILL)`, ...), as the launcher saw it.
    pub robot_exits: Vec<Option<String>>,
}

/// What [`Launch::run`] measured.
struct Ran {
    result: RunResult,
    stats: SwarmStats,
    startup_seconds: f64,
    total_seconds: f64,
    robot_exits: Vec<Option<String>>,
}

/// zenoh's threads in a child (see the constant), unless the user set ZENOH_RUNTIME.
fn zenoh_runtime(cmd: &mut Command) {
    if std::env::var_os("ZENOH_RUNTIME").is_none() {
        cmd.env("ZENOH_RUNTIME", SWARM_ZENOH_RUNTIME);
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

/// What a test does while the world holds an event (`SwarmOptions::at_hold`): given the held
/// event's index.
#[derive(Clone)]
pub struct HoldHook(pub std::sync::Arc<dyn Fn(u64) + Send + Sync>);

impl std::fmt::Debug for HoldHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("HoldHook")
    }
}

/// Whom the exact kill drill ([`SwarmOptions::kill_at_hold`]) kills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Victim {
    /// The robot deciding the held event, before its choice.
    Decider,
    /// A holder the decider waits for.
    Holder,
    Robot(u32),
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
    let limit = opts
        .max_message_size
        .unwrap_or_else(|| message_limit(scenario.tasks.len(), scenario.robots.count as usize));
    opts.zenoh.config(Role::Router, limit)?;
    opts.zenoh.config(Role::Client, limit)?;
    let program = match &opts.program {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("cannot find this executable")?,
    };
    // Absolute, so that a bare name is this file and not one found on PATH.
    let robot_program = match &opts.robot_program {
        Some(p) => Some(
            std::fs::canonicalize(p)
                .ok()
                .filter(|p| p.is_file())
                .with_context(|| {
                    format!(
                        "--robot-program {}: no such file (build it with `cargo build --release`: \
                     target/release/robot-node)",
                        p.display()
                    )
                })?,
        ),
        None => None,
    };
    let run_id = opts.run_id.clone().unwrap_or_else(default_run_id);
    check_run_id(&run_id)?;
    let endpoint = match &opts.endpoint {
        Some(e) => e.clone(),
        None => format!("tcp/127.0.0.1:{}", free_port()?),
    };
    let dir = TempDir(std::env::temp_dir().join(format!("mrta-swarm-{run_id}")));
    std::fs::create_dir_all(&dir.0)
        .with_context(|| format!("cannot create {}", dir.0.display()))?;
    let scenario_path = dir.0.join("scenario.json");
    write_atomic(&scenario_path, scenario.to_json())?;
    // The robots get the robots' copy: a task released online reaches them only in the
    // world's announcement (SPEC 7.2).
    let robots_path = dir.0.join("robots.json");
    write_atomic(&robots_path, scenario.robots_copy().to_json())?;
    // The run's key: drawn here, handed to each child on the standard input this process
    // holds (never on a command line or in the environment).
    let key = RunKey::generate().map_err(|e| anyhow!("cannot draw the run's key: {e}"))?;
    let launch = Launch {
        key,
        program,
        run_id: run_id.clone(),
        endpoint,
        scenario: scenario_path,
        robots_scenario: robots_path,
        dir: dir.0.clone(),
        policy: policy.to_string(),
        seed,
        robots: scenario.robots.count,
        opts: SwarmOptions {
            robot_program,
            ..opts.clone()
        },
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")?;
    let Ran {
        mut result,
        stats,
        startup_seconds,
        total_seconds,
        robot_exits,
    } = runtime.block_on(launch.run())?;
    // The policies are what the robots reported in their Byes (the world-sim loads none).
    let policies = std::mem::take(&mut result.produced_by.policies);
    result.produced_by = Provenance::new("swarm", policies, seed, scenario);
    Ok(SwarmRun {
        result,
        stats,
        startup_seconds,
        total_seconds,
        run_id,
        robot_exits,
    })
}

struct Launch {
    key: RunKey,
    program: PathBuf,
    run_id: String,
    endpoint: String,
    scenario: PathBuf,
    /// The robots' copy of the scenario, what every robot-node reads.
    robots_scenario: PathBuf,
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

/// Keeps how a robot-node ended.
fn note_exit(
    exits: &mut [Option<String>],
    joined: Result<(u32, std::io::Result<ExitStatus>), tokio::task::JoinError>,
) {
    if let Ok((k, status)) = joined {
        if let Some(slot) = exits.get_mut(k as usize) {
            *slot = Some(describe(&status));
        }
    }
}

impl Launch {
    /// The flags every child shares; `zenoh` is the child's own endpoints.
    fn run_flags(&self, zenoh: ZenohArgs) -> RunFlags {
        RunFlags {
            scenario: self.scenario.clone(),
            seed: self.seed,
            run_id: self.run_id.clone(),
            timeout: self.opts.timeout,
            lifeline: true,
            key_file: None,
            key_stdin: true,
            max_message_size: self.opts.max_message_size,
            zenoh,
        }
    }

    /// A child: this program with `command` and `args`, its standard input held (the
    /// lifeline), killed when dropped, zenoh's threads set.
    fn child(&self, command: &str, args: Vec<String>) -> Command {
        self.command(&self.program, Some(command), args)
    }

    /// [`Launch::child`] from `program`, with the subcommand if there is one.
    fn command(&self, program: &Path, command: Option<&str>, args: Vec<String>) -> Command {
        let mut cmd = Command::new(program);
        cmd.args(command)
            .args(args)
            .stdin(Stdio::piped())
            .stderr(Stdio::inherit())
            .kill_on_drop(true);
        zenoh_runtime(&mut cmd);
        cmd
    }

    fn spawn_robot(&self, k: u32) -> anyhow::Result<Child> {
        // A robot connects to the world-sim's router only; the user's config goes to all.
        let zenoh = ZenohArgs {
            connect: vec![self.endpoint.clone()],
            listen: Vec::new(),
            zenoh_config: self.opts.zenoh.zenoh_config.clone(),
            lease: self.opts.zenoh.lease,
        };
        let args = RobotArgs {
            robot: k,
            run: RunFlags {
                scenario: self.robots_scenario.clone(),
                ..self.run_flags(zenoh)
            },
            policy: self.policy.clone(),
            sampling: SamplingFlags {
                sample: self.opts.sampling.sample,
                epsilon: self.opts.sampling.epsilon,
            },
            td_cache: Some(self.dir.join("td")),
            drill_late_bye: self.opts.late_bye == Some(k),
        };
        let (mut cmd, program) = match &self.opts.robot_program {
            Some(p) => (self.command(p, None, args.to_args()), p),
            None => (self.child("robot-node", args.to_args()), &self.program),
        };
        cmd.stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("cannot start robot-node {k} ({})", program.display()))
    }

    async fn run(self) -> anyhow::Result<Ran> {
        let started = Instant::now();
        let out = self.dir.join("result.json");
        let stats_path = self.dir.join("stats.json");
        // The world-sim listens on the user's endpoints and on the one its robots connect to.
        let mut zenoh = self.opts.zenoh.clone();
        zenoh.listen.push(self.endpoint.clone());
        let args = WorldArgs {
            run: self.run_flags(zenoh),
            startup_timeout: self.opts.startup_timeout,
            out: Some(out.clone()),
            stats: Some(stats_path.clone()),
            status: true,
            drill_hold: self.opts.kill_at_hold.map(|(e, _)| e),
        };
        let mut world = self
            .child("world-sim", args.to_args())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start world-sim ({})", self.program.display()))?;
        let stdout = world
            .stdout
            .take()
            .ok_or_else(|| anyhow!("world-sim has no status pipe"))?;
        let mut lines = BufReader::new(stdout).lines();
        // `wait` closes stdin: hold it here, as the world-sim's lifeline, after the key.
        let key_line = format!("{}\n", self.key.to_hex());
        let _lifeline = hand_key(world.stdin.take(), &key_line).await;

        // Robots are owned by tasks that end when their process does, or kill it on a word
        // here (`None`: all; `Some(k)`: robot k) or when the sender is gone.
        let (kill, _) = broadcast::channel::<Option<u32>>(16);
        let mut robots: JoinSet<(u32, std::io::Result<ExitStatus>)> = JoinSet::new();
        let mut interrupt = Signals::new()?;

        let mut world_error: Option<String> = None;
        let mut ready_at: Option<f64> = None;
        let mut drawn = Instant::now();
        let mut killed: Option<u32> = None;
        let mut pids: Vec<Option<u32>> = Vec::new();
        let mut exits: Vec<Option<String>> = vec![None; self.robots as usize];
        let mut stopped = false;
        let ended = loop {
            tokio::select! {
                line = lines.next_line() => match line {
                    Ok(Some(line)) => match line.parse::<Status>() {
                        Ok(Status::Listening) => {
                            for k in 0..self.robots {
                                let mut child = self.spawn_robot(k)?;
                                pids.push(child.id());
                                let mut stop = kill.subscribe();
                                // The key at once, so the robot starts as soon as it is
                                // spawned: robots that all waited for their keys would all
                                // connect at once, beyond the router's pending accepts.
                                let lifeline = hand_key(child.stdin.take(), &key_line).await;
                                robots.spawn(async move {
                                    // `wait` closes stdin: hold it here, as the lifeline.
                                    let _lifeline = lifeline;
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
                        Ok(Status::Ready) => ready_at = Some(started.elapsed().as_secs_f64()),
                        Ok(Status::Progress { events, time }) => {
                            if let Some((k, n)) = self.opts.stop_robot_at {
                                if !stopped && events >= n {
                                    stopped = true;
                                    if let Some(Some(pid)) = pids.get(k as usize) {
                                        let _ = std::process::Command::new("kill")
                                            .args(["-STOP", &pid.to_string()])
                                            .status();
                                    }
                                }
                            }
                            if self.opts.kill_world_at.is_some_and(|n| events >= n) {
                                let _ = world.start_kill();
                            }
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
                        Ok(Status::Held { event, decider, holders }) => {
                            if let Some(hook) = &self.opts.at_hold {
                                // On a thread of its own (the hook may run a runtime), waited
                                // for: the world stays at this event meanwhile.
                                let hook = hook.0.clone();
                                let _ = std::thread::spawn(move || hook(event)).join();
                            }
                            let victim = match self.opts.kill_at_hold.map(|(_, v)| v) {
                                Some(Victim::Decider) => Some(decider),
                                // The first holder called, or (none called) another robot.
                                Some(Victim::Holder) => holders
                                    .first()
                                    .copied()
                                    .or(Some((decider + 1) % self.robots)),
                                Some(Victim::Robot(k)) => Some(k),
                                None => None,
                            };
                            if let Some(k) = victim {
                                let _ = kill.send(Some(k));
                            }
                        }
                        Ok(Status::Failed { robot }) if self.opts.wake_failed => {
                            let stopped_one = self.opts.stop_robot_at.map(|(k, _)| k);
                            if stopped && stopped_one == Some(robot) {
                                if let Some(Some(pid)) = pids.get(robot as usize) {
                                    let _ = std::process::Command::new("kill")
                                        .args(["-CONT", &pid.to_string()])
                                        .status();
                                }
                            }
                        }
                        Ok(Status::Failed { robot }) => {
                            // SPEC 7.3, as scheduled: the robot is told and crashes on its
                            // own; SIGKILL makes sure. A robot declared failed for a lost
                            // token may still run (hung, or cut off): it goes too.
                            let _ = kill.send(Some(robot));
                        }
                        Ok(Status::Error(e)) => world_error = Some(e),
                        Err(e) => tracing::warn!("world-sim said something else: {e}"),
                    },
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
                    if let Some(slot) = exits.get_mut(k as usize) {
                        *slot = Some(describe(&status));
                    }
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
        let reaped = tokio::time::timeout(grace, async {
            while let Some(j) = robots.join_next().await {
                note_exit(&mut exits, j);
            }
        })
        .await;
        if reaped.is_err() {
            let _ = kill.send(None);
            while let Some(j) = robots.join_next().await {
                note_exit(&mut exits, j);
            }
        }
        let _ = world.wait().await;
        outcome?;
        let total = started.elapsed().as_secs_f64();
        let result: RunResult = read_json(&out)?;
        let stats: SwarmStats = read_json(&stats_path)?;
        Ok(Ran {
            result,
            stats,
            startup_seconds: ready_at.unwrap_or(f64::NAN),
            total_seconds: total,
            robot_exits: exits,
        })
    }
}

/// Writes the run's key line to a child's standard input and returns the pipe, to be held
/// open as the child's lifeline. A child that cannot take it fails on its own (it exits, and
/// the launcher sees that).
async fn hand_key(stdin: Option<ChildStdin>, key_line: &str) -> Option<ChildStdin> {
    let mut stdin = stdin?;
    if let Err(e) = stdin.write_all(key_line.as_bytes()).await {
        tracing::debug!("cannot hand the run key to a child: {e}");
    }
    let _ = stdin.flush().await;
    Some(stdin)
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
