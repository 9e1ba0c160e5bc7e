//! The world-sim process of the swarm engine: owns the truth and the clock (SPEC 2) through
//! [`referee::Referee`], and is the zenoh router the robots connect to. It tells a robot when
//! its decision event comes and what it found on arrival, names the robots in comm range, waits
//! for the choice, and schedules the next event. It never decides for a robot and never passes
//! knowledge between robots.
//!
//! `main.rs` parses [`Args`] and calls [`run`]; `mrta world-sim` calls the same function.

pub mod referee;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use mrta_common::env::Env;
use mrta_common::result::Provenance;
use mrta_common::wire::{self, Msg, NodeStats};
use mrta_robot_node::net::{self, Keys, Net, Role, ZenohArgs};
use mrta_robot_node::node::{Dest, Out};
use serde::{Deserialize, Serialize};
use tokio::sync::mpsc;
use tracing::{debug, warn};

use referee::Referee;

/// The world of a swarm run.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Scenario file (JSON, SPEC 1): the same file every robot-node reads.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Seed of the run (recorded in the result).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run id: every key of the run is under `mrta/<RUN_ID>/`.
    #[arg(long)]
    pub run_id: String,
    /// Seconds to wait for a robot's choice before the run fails.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Seconds to wait for every robot to come up (its liveliness token) before event 0.
    #[arg(long, default_value_t = 120.0)]
    pub startup_timeout: f64,
    /// Result file (JSON, SPEC 5) [default: standard output].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Measurements file (JSON): wall times, messages, bytes, robot-node memory.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Write status lines for the launcher on standard output.
    #[arg(long, hide = true)]
    pub status: bool,
    /// Exit when standard input closes (the launcher holds it open).
    #[arg(long, hide = true)]
    pub lifeline: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The standalone binary's entry point.
#[derive(Debug, clap::Parser)]
#[command(
    name = "world-sim",
    version,
    about = "The world of an MRTA-CT swarm run"
)]
pub struct Cli {
    #[command(flatten)]
    pub args: Args,
}

/// What a swarm run measured (wall clock; nothing here is in the result file).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SwarmStats {
    /// From the router's session being open to every robot's liveliness token.
    pub robots_ready_seconds: f64,
    /// From event 0 to the last choice.
    pub episode_seconds: f64,
    pub events: u64,
    /// Messages and bytes the world-sim sent (events, calls, stops).
    pub world_messages: u64,
    pub world_bytes: u64,
    /// What each robot reported when it left; `None` for a robot that did not.
    pub robots: Vec<Option<NodeStats>>,
}

impl SwarmStats {
    /// Every message of the run: the world's and the robots'.
    pub fn messages(&self) -> u64 {
        self.world_messages
            + self
                .robots
                .iter()
                .flatten()
                .map(|s| s.messages)
                .sum::<u64>()
    }
    pub fn bytes(&self) -> u64 {
        self.world_bytes + self.robots.iter().flatten().map(|s| s.bytes).sum::<u64>()
    }
    /// The largest robot-node peak RSS, KiB.
    pub fn max_robot_rss_kib(&self) -> u64 {
        self.robots
            .iter()
            .flatten()
            .map(|s| s.max_rss_kib)
            .max()
            .unwrap_or(0)
    }
}

/// What a robot said about itself when it left (its Bye): what the result file needs from it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotReport {
    /// The name of the policy it ran (`expert`, `onnx:NAME sha256:..`, ...).
    pub policy: String,
    /// Its decisions that fell back to the expert rule.
    pub fallbacks: u64,
}

/// Status lines on standard output, for the launcher: `listening`, `ready`,
/// `progress <events> <simulated time>`, `error <message>`.
pub struct Status(pub bool);

impl Status {
    fn say(&self, line: std::fmt::Arguments<'_>) {
        if self.0 {
            let mut out = std::io::stdout().lock();
            let _ = writeln!(out, "{line}");
            let _ = out.flush();
        }
    }
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    // Through a temporary file and a rename: a reader never sees half a file.
    let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, path))
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Runs the world of one swarm run to its end and writes the result.
pub fn run(args: Args) -> anyhow::Result<()> {
    let scenario = mrta_robot_node::read_scenario(&args.scenario)?;
    let env = Env::new(&scenario);
    let keys = Keys::new(&args.run_id)?;
    let timeout = mrta_robot_node::seconds("--timeout", args.timeout)?;
    let startup = mrta_robot_node::seconds("--startup-timeout", args.startup_timeout)?;
    let config = args.zenoh.config(Role::Router)?;
    if args.lifeline {
        net::exit_when_stdin_closes("world-sim".to_string());
    }
    let status = Status(args.status);
    let referee = Referee::new(env.clone());
    let outcome =
        net::runtime()?.block_on(serve(referee, &keys, config, timeout, startup, &status));
    let (referee, stats, reports) = match outcome {
        Ok(v) => v,
        Err(e) => {
            status.say(format_args!(
                "error {}",
                format!("{e:#}").replace('\n', " ")
            ));
            return Err(e);
        }
    };
    let produced_by = Provenance {
        producer: format!("mrta-world-sim {}", env!("CARGO_PKG_VERSION")),
        engine: "swarm".to_string(),
        policies: reports.iter().map(|b| b.policy.clone()).collect(),
        seed: args.seed,
        scenario_sha256: String::new(),
        comm_range: scenario.comm_range,
    };
    let mut result = referee.into_episode().result(produced_by);
    result.fallbacks = reports.iter().map(|b| b.fallbacks).sum();
    let result = result.to_json();
    match &args.out {
        Some(path) => write_file(path, &result)?,
        None => print!("{result}"),
    }
    if let Some(path) = &args.stats {
        let json = serde_json::to_string_pretty(&stats).context("stats to JSON")?;
        write_file(path, &json)?;
    }
    Ok(())
}

/// Where the run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Waiting for every robot's liveliness token.
    Starting,
    Running,
    /// The episode ended; collecting the robots' Byes.
    Stopping,
    Over,
}

/// What the callbacks tell the world's main task.
#[derive(Debug)]
enum Signal {
    Ready,
    EpisodeOver,
    /// Every robot said Bye or left.
    Settled,
    Failed(anyhow::Error),
}

/// The world's state, shared by the zenoh callbacks that do the work and the watchdog.
struct Shared {
    referee: Referee,
    phase: Phase,
    alive: Vec<bool>,
    /// After the episode: robots that said Bye or left.
    settled: Vec<bool>,
    stats: SwarmStats,
    reports: Vec<Option<RobotReport>>,
    out: Vec<Out>,
    opened: Instant,
    started: Option<Instant>,
    /// Choices applied: the watchdog's sign of progress.
    accepted: u64,
}

struct Links {
    session: zenoh::Session,
    robots: Vec<zenoh::key_expr::KeyExpr<'static>>,
    all: zenoh::key_expr::KeyExpr<'static>,
    keys: Keys,
    status: Status,
    signals: mpsc::UnboundedSender<Signal>,
}

impl Links {
    fn send(&self, s: &mut Shared, to: Dest, msg: &Msg) -> anyhow::Result<()> {
        let key = match to {
            Dest::Robot(k) => &self.robots[k as usize],
            Dest::World => unreachable!("the world does not send to itself"),
        };
        self.put(s, key, msg)
    }

    fn put(
        &self,
        s: &mut Shared,
        key: &zenoh::key_expr::KeyExpr<'static>,
        msg: &Msg,
    ) -> anyhow::Result<()> {
        let n = net::send(&self.session, key, msg)?;
        s.stats.world_messages += 1;
        s.stats.world_bytes += n as u64;
        Ok(())
    }

    /// Ends the run: Stop to every robot, with the error when it failed.
    fn stop(&self, s: &mut Shared, error: Option<&anyhow::Error>) {
        let text = error.map(|e| format!("{e:#}"));
        s.phase = match error {
            Some(_) => Phase::Over,
            None => Phase::Stopping,
        };
        // One put on the key that matches every robot's own key.
        if let Err(e) = self.put(s, &self.all, &Msg::Stop { error: text }) {
            warn!("{e:#}");
        }
    }

    fn fail(&self, s: &mut Shared, e: anyhow::Error) {
        self.stop(s, Some(&e));
        let _ = self.signals.send(Signal::Failed(e));
    }

    /// Starts the next event, or ends the episode.
    fn advance(&self, s: &mut Shared) {
        match s.referee.start_next(&mut s.out) {
            Some(_) => {
                for o in std::mem::take(&mut s.out) {
                    if let Err(e) = self.send(s, o.to, &o.msg) {
                        return self.fail(s, e);
                    }
                }
            }
            None => {
                s.stats.episode_seconds = s.started.map_or(0.0, |t| t.elapsed().as_secs_f64());
                self.stop(s, None);
                let _ = self.signals.send(Signal::EpisodeOver);
            }
        }
    }

    fn on_alive(&self, shared: &Mutex<Shared>, key: &str, up: bool) {
        let Ok(mut guard) = shared.lock() else {
            return;
        };
        let s = &mut *guard;
        let m = s.alive.len();
        let Some(k) = self.keys.robot_of(key).filter(|&k| (k as usize) < m) else {
            warn!("ignoring liveliness token {key}: not a robot of this run");
            return;
        };
        let was = std::mem::replace(&mut s.alive[k as usize], up);
        match s.phase {
            Phase::Starting if up => {
                if s.alive.iter().all(|&a| a) {
                    s.phase = Phase::Running;
                    s.stats.robots_ready_seconds = s.opened.elapsed().as_secs_f64();
                    self.status.say(format_args!("ready"));
                    let _ = self.signals.send(Signal::Ready);
                    s.started = Some(Instant::now());
                    self.advance(s);
                }
            }
            Phase::Starting if was => self.fail(
                s,
                anyhow!(
                    "robot {k} left the run before it started (its liveliness token disappeared)"
                ),
            ),
            Phase::Running if !up => {
                let at = s.referee.current().map_or(String::new(), |ev| {
                    format!(" at event {} (t = {} s)", ev.index, ev.time)
                });
                self.fail(
                    s,
                    anyhow!("robot {k} left the run{at}: its liveliness token disappeared"),
                );
            }
            Phase::Stopping if !up => self.settle(s, k),
            _ => debug!("liveliness of robot {k}: {up}"),
        }
    }

    fn settle(&self, s: &mut Shared, k: u32) {
        s.settled[k as usize] = true;
        if s.settled.iter().all(|&b| b) {
            s.phase = Phase::Over;
            let _ = self.signals.send(Signal::Settled);
        }
    }

    fn on_message(&self, shared: &Mutex<Shared>, bytes: &[u8]) {
        let msg = match wire::decode(bytes) {
            Ok(m) => m,
            Err(e) => {
                warn!("world-sim ignores a message on {}: {e}", self.keys.world());
                return;
            }
        };
        let Ok(mut guard) = shared.lock() else {
            return;
        };
        let s = &mut *guard;
        match (s.phase, msg) {
            (
                Phase::Running,
                Msg::Choice {
                    index,
                    robot,
                    action,
                },
            ) => match s.referee.choice(index, robot, action) {
                Ok(()) => {
                    s.accepted += 1;
                    s.stats.events += 1;
                    self.status.say(format_args!(
                        "progress {} {}",
                        s.stats.events,
                        s.referee.world().now()
                    ));
                    self.advance(s);
                }
                Err(e) => warn!("world-sim {e}"),
            },
            (
                Phase::Stopping,
                Msg::Bye {
                    robot,
                    policy,
                    fallbacks,
                    stats,
                },
            ) if (robot as usize) < s.alive.len() => {
                s.stats.robots[robot as usize] = Some(stats);
                s.reports[robot as usize] = Some(RobotReport { policy, fallbacks });
                self.settle(s, robot);
            }
            (phase, other) => warn!(
                "world-sim ignores a {} on {} ({phase:?})",
                other.kind(),
                self.keys.world()
            ),
        }
    }
}

/// The world over zenoh: waits for every robot, runs the episode, says Stop and collects each
/// robot's report (policy name, fallbacks: a run without every report fails) and measurements. The work happens in the subscription callbacks (a choice arrives, the
/// next event goes out, on zenoh's receiving thread); this task only watches: no robot within
/// `startup`, or no choice for a whole `timeout`, fails the run with what did not arrive.
pub async fn serve(
    referee: Referee,
    keys: &Keys,
    config: zenoh::Config,
    timeout: Duration,
    startup: Duration,
    status: &Status,
) -> anyhow::Result<(Referee, SwarmStats, Vec<RobotReport>)> {
    let m = referee.env().robots;
    let opened = Instant::now();
    let net = Net::open(config, timeout).await?;
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Arc::new(Links {
        session: net.session.clone(),
        robots: (0..m)
            .map(|k| net::key(keys.robot(k)))
            .collect::<anyhow::Result<Vec<_>>>()?,
        all: net::key(keys.all_robots())?,
        keys: keys.clone(),
        status: Status(status.0),
        signals: tx,
    });
    let shared = Arc::new(Mutex::new(Shared {
        referee,
        phase: Phase::Starting,
        alive: vec![false; m as usize],
        settled: vec![false; m as usize],
        stats: SwarmStats {
            robots: vec![None; m as usize],
            ..SwarmStats::default()
        },
        reports: vec![None; m as usize],
        out: Vec::new(),
        opened,
        started: None,
        accepted: 0,
    }));
    let _sub = {
        let (shared, links) = (shared.clone(), links.clone());
        net.subscribe(&keys.world(), move |bytes| links.on_message(&shared, bytes))
            .await?
    };
    let _alive = {
        let (shared, links) = (shared.clone(), links.clone());
        net.watch_alive(&keys.robots_alive(), move |key, up| {
            links.on_alive(&shared, key, up)
        })
        .await?
    };
    let _token = net.declare_alive(&keys.world_alive()).await?;
    status.say(format_args!("listening"));

    let fail = |e: anyhow::Error| {
        if let Ok(mut s) = shared.lock() {
            if matches!(s.phase, Phase::Starting | Phase::Running) {
                links.stop(&mut s, Some(&e));
            }
        }
        e
    };
    // Every robot up.
    let startup_over = tokio::time::sleep(startup);
    tokio::pin!(startup_over);
    let mut outcome: anyhow::Result<()> = loop {
        tokio::select! {
            signal = rx.recv() => match signal {
                Some(Signal::Ready) => break Ok(()),
                Some(Signal::Failed(e)) => break Err(e),
                Some(other) => debug!("{other:?} before the run started"),
                None => break Err(anyhow!("the zenoh session closed")),
            },
            () = &mut startup_over => {
                let missing: Vec<String> = shared.lock().map(|s| {
                    (0..m as usize).filter(|&k| !s.alive[k]).map(|k| k.to_string()).collect()
                }).unwrap_or_default();
                break Err(fail(anyhow!(
                    "robots {} did not come up within {startup:?} (no liveliness token on {})",
                    missing.join(", "),
                    keys.robots_alive()
                )));
            }
        }
    };
    // The episode, watched.
    let mut seen = u64::MAX;
    while outcome.is_ok() {
        tokio::select! {
            signal = rx.recv() => match signal {
                Some(Signal::EpisodeOver) => break,
                Some(Signal::Failed(e)) => outcome = Err(e),
                Some(other) => debug!("{other:?} during the run"),
                None => outcome = Err(anyhow!("the zenoh session closed")),
            },
            () = tokio::time::sleep(timeout) => {
                let Ok(s) = shared.lock() else {
                    outcome = Err(anyhow!("a world-sim callback panicked"));
                    break;
                };
                if s.phase == Phase::Running && s.accepted == seen {
                    let what = s.referee.current().map_or("no event".to_string(), |ev| {
                        format!("no choice of event {} from robot {}", ev.index, ev.robot)
                    });
                    drop(s);
                    outcome = Err(fail(anyhow!("{what} within {timeout:?}")));
                } else {
                    seen = s.accepted;
                }
            }
        }
    }
    // The robots' reports and measurements, bounded.
    if outcome.is_ok() {
        let settled = tokio::time::timeout(timeout, async {
            loop {
                match rx.recv().await {
                    Some(Signal::Settled) | None => break,
                    Some(other) => debug!("{other:?} after the run"),
                }
            }
        })
        .await;
        if settled.is_err() {
            warn!("not every robot said Bye within {timeout:?}");
        }
    }
    net.close(timeout).await;
    outcome?;
    let mut s = shared
        .lock()
        .map_err(|_| anyhow!("a world-sim callback panicked"))?;
    let missing: Vec<String> = (0..m as usize)
        .filter(|&k| s.reports[k].is_none())
        .map(|k| k.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(anyhow!(
            "robots {} left without their report (Bye) within {timeout:?}: the result file \
             needs each robot's policy name and fallback count",
            missing.join(", ")
        ));
    }
    let reports = std::mem::take(&mut s.reports)
        .into_iter()
        .flatten()
        .collect();
    let fresh = Referee::new(s.referee.env().clone());
    Ok((
        std::mem::replace(&mut s.referee, fresh),
        std::mem::take(&mut s.stats),
        reports,
    ))
}
