//! The world-sim process of the swarm engine: owns the truth and the clock (SPEC 2) through
//! `mrta_swarm::referee::Referee`, and is the zenoh router the robots connect to. It tells a robot when
//! its decision event comes and what it found on arrival, names the robots in comm range, waits
//! for the choice, and schedules the next event. It never decides for a robot and never passes
//! knowledge between robots.
//!
//! The protocol (the `Referee`, the wire, the keys, the status lines) is `mrta-swarm`'s; this
//! crate is the shell that runs it over zenoh. `main.rs` parses [`Args`] and calls [`run`];
//! `mrta world-sim` calls the same function.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use mrta_common::env::Env;
use mrta_common::files::{read_scenario, sha256_hex, write_atomic};
use mrta_common::result::Provenance;
use mrta_swarm::keys::Keys;
use mrta_swarm::net::{self, Net, Role, Seal};
use mrta_swarm::node::{Dest, Out};
use mrta_swarm::referee::Referee;
use mrta_swarm::seconds;
use mrta_swarm::status::{Status, StatusOut};
use mrta_swarm::wire::{Auth, Msg};
use tokio::sync::mpsc;
use tracing::{debug, warn};

/// The world of a swarm run: the flags (shared with the launcher, which builds them).
pub use mrta_swarm::args::WorldArgs as Args;
pub use mrta_swarm::stats::{RobotReport, SwarmStats};

/// What `world-sim --help` says the binary is.
pub const ABOUT: &str = "The world of an MRTA-CT swarm run";

/// Runs the world of one swarm run to its end and writes the result.
pub fn run(args: Args) -> anyhow::Result<()> {
    let scenario = read_scenario(&args.run.scenario)?;
    let env = Env::new(&scenario);
    let keys = Keys::new(&args.run.run_id)?;
    // Before the lifeline takes over standard input.
    let seal = Seal {
        auth: Auth::new(args.run.run_key()?, &args.run.run_id),
        limit: args.run.message_limit(&env),
    };
    let timeout = seconds("--timeout", args.run.timeout)?;
    let startup = seconds("--startup-timeout", args.startup_timeout)?;
    let config = args.run.zenoh.config(Role::Router, seal.limit)?;
    if args.run.lifeline {
        net::exit_when_stdin_closes("world-sim".to_string());
    }
    let status = StatusOut(args.status);
    let referee = Referee::new(env.clone());
    let handshake = Handshake {
        scenario_sha: [
            sha256_hex(scenario.to_json().as_bytes()),
            sha256_hex(scenario.robots_copy().to_json().as_bytes()),
        ],
        seed: args.run.seed,
    };
    let opts = Serve {
        timeout,
        startup,
        status,
        handshake,
        drill_hold: args.drill_hold,
    };
    let outcome = net::runtime()?.block_on(serve(referee, &keys, seal, config, &opts));
    let (referee, stats, reports) = match outcome {
        Ok(v) => v,
        Err(e) => {
            status.say(&Status::Error(format!("{e:#}")));
            return Err(e);
        }
    };
    if stats.refused() > 0 {
        warn!(
            "refused messages: {} on the world's key, {} on the robots' keys (bad tag, garbage, \
             or not fitting the protocol; none was applied)",
            stats.world_refused,
            stats.refused() - stats.world_refused
        );
    }
    let policies = reports.iter().map(|b| b.policy.clone()).collect();
    let produced_by = Provenance::new("swarm", policies, args.run.seed, &scenario);
    let mut result = referee.into_episode().result(produced_by);
    result.fallbacks = reports.iter().map(|b| b.fallbacks).sum();
    let result = result.to_json();
    match &args.out {
        Some(path) => write_atomic(path, &result)?,
        None => print!("{result}"),
    }
    if let Some(path) = &args.stats {
        let json = serde_json::to_string_pretty(&stats).context("stats to JSON")?;
        write_atomic(path, &json)?;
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
    /// Robots whose sealed Hello came: subscribed and ready.
    hello: Vec<bool>,
    /// After the episode: robots that said Bye or left.
    settled: Vec<bool>,
    stats: SwarmStats,
    reports: Vec<Option<RobotReport>>,
    out: Vec<Out>,
    opened: Instant,
    started: Option<Instant>,
    /// Choices applied: the watchdog's sign of progress.
    accepted: u64,
    /// Per robot, the policy its Hello named and the fallbacks its choices reported: the
    /// result's, also for a robot that fails before its Bye.
    policies: Vec<String>,
    fallbacks: Vec<u64>,
    /// What every robot's Hello must say: the SHA-256 of the scenario (the full one, or its
    /// robots' copy) and the seed.
    scenario_sha: [String; 2],
    seed: u64,
    /// The last message refused on the world's key, for the start-up error.
    last_refusal: Option<String>,
    /// Robots the world failed as scheduled (SPEC 7.3) whose liveliness token is still up,
    /// and the messages of the next event, held until those tokens are gone.
    crashing: Vec<u32>,
    held: Vec<Out>,
    /// The drill hold: the event to hold, and whether it is being held.
    drill_hold: Option<u64>,
    holding: bool,
}

impl Shared {
    /// A message refused: counted, logged, never applied.
    fn refuse(&mut self, why: std::fmt::Arguments<'_>) {
        self.stats.world_refused += 1;
        warn!("world-sim refuses {why}");
        self.last_refusal = Some(why.to_string());
    }
}

struct Links {
    session: zenoh::Session,
    seal: Seal,
    robots: Vec<zenoh::key_expr::KeyExpr<'static>>,
    all: zenoh::key_expr::KeyExpr<'static>,
    keys: Keys,
    status: StatusOut,
    signals: mpsc::UnboundedSender<Signal>,
}

impl Links {
    fn send(&self, s: &mut Shared, to: Dest, msg: &Msg) -> anyhow::Result<()> {
        let key = match to {
            Dest::Robot(k) => &self.robots[k as usize],
            // One put on the key that matches every robot's own key (a `Release`).
            Dest::Robots => &self.all,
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
        let n = self.seal.send(&self.session, key, msg)?;
        s.stats.world_messages += 1;
        s.stats.world_bytes += n as u64;
        s.stats.world_largest = s.stats.world_largest.max(n as u64);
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

    /// A robot the run has declared failed shows up again (its token comes back, or a message
    /// of its own arrives: a hung robot that woke up, a link that healed): it is fenced. Its
    /// messages are refused, and it alone is told to stop, so it exits instead of acting on a
    /// run that went on without it (issue 12).
    fn fence(&self, s: &mut Shared, k: u32, how: &str) {
        warn!("robot {k}, declared failed, {how}: fenced (told to stop)");
        s.stats.fenced += 1;
        let stop = Msg::Stop {
            error: Some(format!(
                "robot {k} was declared failed (SPEC 7.3) and the run went on without it"
            )),
        };
        if let Err(e) = self.send(s, Dest::Robot(k), &stop) {
            warn!("{e:#}");
        }
    }

    fn fail(&self, s: &mut Shared, e: anyhow::Error) {
        self.stop(s, Some(&e));
        let _ = self.signals.send(Signal::Failed(e));
    }

    /// Starts the next event, or ends the episode. A robot that fails as scheduled before it
    /// (SPEC 7.3) is told so, crashes, and the event goes out once its liveliness token is gone.
    fn advance(&self, s: &mut Shared) {
        let next = s.referee.start_next(&mut s.out).is_some();
        self.dispatch(s, next);
    }

    /// Sends what the referee put out: the announcements at once (a robot that fails as
    /// scheduled is told so and its report is made here), the rest once no robot is still to
    /// crash; `more` false: the episode is over.
    fn dispatch(&self, s: &mut Shared, more: bool) {
        let mut outs = std::mem::take(&mut s.out).into_iter();
        // The announcements (releases, failures) come first, then the event's messages.
        for o in outs.by_ref() {
            let failing = match &o.msg {
                Msg::Fail { robot, .. } => Some(*robot),
                Msg::Release { .. } => None,
                _ => {
                    s.held.push(o);
                    break;
                }
            };
            if let Err(e) = self.send(s, o.to, &o.msg) {
                return self.fail(s, e);
            }
            if let Some(k) = failing {
                if s.alive[k as usize] {
                    s.crashing.push(k);
                }
                self.status.say(&Status::Failed { robot: k });
                // Its report is the world's: the policy its Hello named, the fallbacks its
                // choices counted.
                s.reports[k as usize] = Some(RobotReport {
                    policy: s.policies[k as usize].clone(),
                    fallbacks: s.fallbacks[k as usize],
                });
            }
        }
        s.held.extend(outs);
        if let Some(ev) = s.referee.current().copied() {
            if more && s.drill_hold == Some(ev.index) {
                s.drill_hold = None;
                s.holding = true;
                let holders = s
                    .held
                    .iter()
                    .filter_map(|o| match (&o.msg, o.to) {
                        (Msg::Call { .. }, Dest::Robot(h)) => Some(h),
                        _ => None,
                    })
                    .collect();
                self.status.say(&Status::Held {
                    event: ev.index,
                    decider: ev.robot,
                    holders,
                });
            }
        }
        match more {
            true => self.release_held(s),
            false => {
                s.held.clear();
                s.stats.episode_seconds = s.started.map_or(0.0, |t| t.elapsed().as_secs_f64());
                self.stop(s, None);
                let _ = self.signals.send(Signal::EpisodeOver);
                // A robot that failed sends no Bye: settled once its token is gone.
                for k in 0..s.alive.len() as u32 {
                    if s.referee.world().is_down(k as usize) && !s.crashing.contains(&k) {
                        self.settle(s, k);
                    }
                }
            }
        }
    }

    /// Sends the held messages of the next event once no robot is still to crash.
    fn release_held(&self, s: &mut Shared) {
        if !s.crashing.is_empty() || s.holding {
            return;
        }
        for o in std::mem::take(&mut s.held) {
            if let Err(e) = self.send(s, o.to, &o.msg) {
                return self.fail(s, e);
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
        s.alive[k as usize] = up;
        // A token carries no tag: before its sealed Hello, a robot's token means nothing (a
        // session without the key may declare and drop one). Once a robot's own token is up,
        // zenoh keeps the key alive until every token on it is gone, so a token that
        // disappears after the Hello is the robot's own.
        match s.phase {
            Phase::Starting if !up && s.hello[k as usize] => self.fail(
                s,
                anyhow!(
                    "robot {k} left the run before it started (its liveliness token disappeared)"
                ),
            ),
            Phase::Running | Phase::Stopping if !up && s.crashing.contains(&k) => {
                // A scheduled failure (SPEC 7.3): the robot crashed as told.
                s.crashing.retain(|&j| j != k);
                debug!("robot {k} crashed as scheduled");
                if s.phase == Phase::Running {
                    self.release_held(s);
                } else {
                    self.settle(s, k);
                }
            }
            _ if !up && s.referee.world().is_down(k as usize) => {
                debug!("robot {k}, failed, is gone");
            }
            Phase::Running | Phase::Stopping
                if up && s.referee.world().is_down(k as usize) && !s.crashing.contains(&k) =>
            {
                self.fence(s, k, "is back (its liveliness token)");
            }
            Phase::Running if !up => {
                // A crash nobody scheduled (SPEC 7.3, issue 12): the robot fails before the
                // next decision it could make, and the run goes on without it.
                let at = s.referee.current().map_or(String::new(), |ev| {
                    format!(" during event {} (t = {} s)", ev.index, ev.time)
                });
                warn!("robot {k} left the run{at}: its liveliness token disappeared; it fails");
                // The drill hold ends with the first robot lost.
                s.holding = false;
                if s.referee.current().is_some_and(|ev| ev.robot == k) {
                    // Its event is taken back: what is held of it goes with it.
                    s.held.clear();
                }
                let more = s.referee.robot_lost(k, &mut s.out);
                self.dispatch(s, more);
            }
            // A robot's token may reach the world before its Bye (through a router they travel
            // apart): it is settled by its Bye, or the wait for the reports runs out.
            Phase::Stopping if !up && s.reports[k as usize].is_none() => {
                debug!("robot {k}'s token is gone before its Bye: waiting for the Bye");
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
        let Ok(mut guard) = shared.lock() else {
            return;
        };
        let s = &mut *guard;
        let msg = match self.seal.open(bytes) {
            Ok(m) => m,
            Err(e) => return s.refuse(format_args!("a message on {}: {e}", self.keys.world())),
        };
        match (s.phase, msg) {
            (
                Phase::Starting,
                Msg::Hello {
                    robot,
                    policy,
                    scenario,
                    seed,
                },
            ) if (robot as usize) < s.hello.len() => {
                let mut differs = Vec::new();
                if !s.scenario_sha.contains(&scenario) {
                    differs.push(format!(
                        "its scenario has SHA-256 {scenario}, this run's {} (robots' copy {})",
                        s.scenario_sha[0], s.scenario_sha[1]
                    ));
                }
                if seed != s.seed {
                    differs.push(format!("its seed is {seed}, this run's {}", s.seed));
                }
                if !differs.is_empty() {
                    return self.fail(
                        s,
                        anyhow!(
                            "robot {robot} does not belong to this run: {}",
                            differs.join("; ")
                        ),
                    );
                }
                s.hello[robot as usize] = true;
                s.policies[robot as usize] = policy;
                if s.hello.iter().all(|&h| h) {
                    s.phase = Phase::Running;
                    s.stats.robots_ready_seconds = s.opened.elapsed().as_secs_f64();
                    self.status.say(&Status::Ready);
                    let _ = self.signals.send(Signal::Ready);
                    s.started = Some(Instant::now());
                    self.advance(s);
                }
            }
            (Phase::Running, Msg::Choice { robot, .. })
                if s.referee.world().is_down(robot as usize) && !s.crashing.contains(&robot) =>
            {
                s.refuse(format_args!("a Choice of robot {robot}, which has failed"));
                self.fence(s, robot, "sent a Choice");
            }
            (
                Phase::Running,
                Msg::Choice {
                    index,
                    robot,
                    action,
                    seconds,
                    fallback,
                },
            ) => match s.referee.choice(index, robot, action) {
                Ok(()) => {
                    s.accepted += 1;
                    s.fallbacks[robot as usize] += u64::from(fallback);
                    s.stats.decide_seconds[robot as usize].push(seconds);
                    s.stats.events += 1;
                    self.status.say(&Status::Progress {
                        events: s.stats.events,
                        time: s.referee.world().now(),
                    });
                    self.advance(s);
                }
                Err(e) => s.refuse(format_args!("{e}")),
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
            // A robot says Hello again until the world's first message reaches it.
            (_, Msg::Hello { robot, .. }) if s.hello.get(robot as usize) == Some(&true) => {}
            (phase, other) => s.refuse(format_args!(
                "a {} on {} ({phase:?})",
                other.kind(),
                self.keys.world()
            )),
        }
    }
}

/// How the world serves a run: the waits, the status lines, the handshake.
#[derive(Debug, Clone)]
pub struct Serve {
    /// The longest wait for a promised message.
    pub timeout: Duration,
    /// The longest wait for every robot's Hello.
    pub startup: Duration,
    pub status: StatusOut,
    pub handshake: Handshake,
    /// The drill hold (`--drill-hold`).
    pub drill_hold: Option<u64>,
}

/// What every robot's `Hello` must say (checked before event 0).
#[derive(Debug, Clone)]
pub struct Handshake {
    /// SHA-256 of the scenario's canonical JSON, and of its robots' copy.
    pub scenario_sha: [String; 2],
    pub seed: u64,
}

/// The world over zenoh: waits for every robot, runs the episode, says Stop and collects each
/// robot's report (policy name, fallbacks: a run without every report fails) and measurements. The work happens in the subscription callbacks (a choice arrives, the
/// next event goes out, on zenoh's receiving thread); this task only watches: no robot within
/// `startup`, or no choice for a whole `timeout`, fails the run with what did not arrive.
pub async fn serve(
    referee: Referee,
    keys: &Keys,
    seal: Seal,
    config: zenoh::Config,
    opts: &Serve,
) -> anyhow::Result<(Referee, SwarmStats, Vec<RobotReport>)> {
    let Serve {
        timeout,
        startup,
        ref status,
        ref handshake,
        ..
    } = *opts;
    let m = referee.env().robots;
    let opened = Instant::now();
    let net = Net::open(config, timeout).await?;
    let (tx, mut rx) = mpsc::unbounded_channel();
    let links = Arc::new(Links {
        session: net.session.clone(),
        seal,
        robots: (0..m)
            .map(|k| net::key(keys.robot(k)))
            .collect::<anyhow::Result<Vec<_>>>()?,
        all: net::key(keys.all_robots())?,
        keys: keys.clone(),
        status: *status,
        signals: tx,
    });
    let shared = Arc::new(Mutex::new(Shared {
        referee,
        phase: Phase::Starting,
        alive: vec![false; m as usize],
        hello: vec![false; m as usize],
        settled: vec![false; m as usize],
        stats: SwarmStats {
            robots: vec![None; m as usize],
            decide_seconds: vec![Vec::new(); m as usize],
            ..SwarmStats::default()
        },
        reports: vec![None; m as usize],
        out: Vec::new(),
        opened,
        started: None,
        accepted: 0,
        policies: vec![String::new(); m as usize],
        scenario_sha: handshake.scenario_sha.clone(),
        seed: handshake.seed,
        last_refusal: None,
        fallbacks: vec![0; m as usize],
        crashing: Vec::new(),
        held: Vec::new(),
        drill_hold: opts.drill_hold,
        holding: false,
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
    status.say(&Status::Listening);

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
                // Robots whose token is up but whose Hello this world could not open are
                // named apart: a robot-node of another build (another wire version) or with
                // another key.
                let (mut up, mut absent) = (Vec::new(), Vec::new());
                if let Ok(s) = shared.lock() {
                    for k in (0..m as usize).filter(|&k| !s.hello[k]) {
                        if s.alive[k] { up.push(k.to_string()) } else { absent.push(k.to_string()) }
                    }
                }
                let refused = shared.lock().ok().and_then(|s| {
                    s.last_refusal.clone().map(|r| format!("; {} messages refused, the last: {r}", s.stats.world_refused))
                }).unwrap_or_default();
                let mut parts = Vec::new();
                if !up.is_empty() {
                    parts.push(format!(
                        "robots {} are up (liveliness token) but sent no Hello this world-sim \
                         could open (another wire version, or another key)",
                        up.join(", ")
                    ));
                }
                if !absent.is_empty() {
                    parts.push(format!(
                        "robots {} never came up (a robot-node joins after loading and \
                         preparing its policy: a topological file computes its task graph \
                         first; world-sim --startup-timeout gives them longer)",
                        absent.join(", ")
                    ));
                }
                break Err(fail(anyhow!(
                    "not every robot was ready within {startup:?} (no sealed Hello on {}): {}{refused}",
                    keys.world(),
                    parts.join("; ")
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
