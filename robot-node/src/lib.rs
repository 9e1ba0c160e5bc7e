//! The robot-node process of the swarm engine: one process is one robot. It holds its own state
//! and knowledge (a `mrta_common::robot::RobotBrain`, built as the local engine builds it),
//! decides with the same `common` code, and talks only over zenoh: to the world-sim, which tells
//! it when its events come and what it found on arrival, and to the peers the world names.
//!
//! `main.rs` parses [`Args`] and calls [`run`]; `mrta robot-node` calls the same function.

pub mod net;
pub mod node;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context};
use mrta_common::env::Env;
use mrta_common::robot::RobotBrain;
use mrta_common::wire::{self, Msg};
use mrta_common::Scenario;
use tokio::sync::mpsc;
use tracing::{debug, warn};

use net::{Keys, Net, Role, ZenohArgs};
use node::{Dest, Node, Out};

/// One robot of a swarm run.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// This robot's id: 0 to robots - 1.
    #[arg(long)]
    pub robot: u32,
    /// Scenario file (JSON, SPEC 1): the same file the world-sim reads.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Policy: `expert` (BiG-MRTA), `feas-rnd`, an ONNX policy file (`FILE.onnx`, see
    /// POLICY.md) or a per-robot config (`FILE.json`, see docs/policy.md). A file is loaded and
    /// checked once, before this robot says it is ready.
    #[arg(long, default_value = "expert")]
    pub policy: String,
    /// ONNX policies: draw from the policy instead of taking the mean / argmax, with this
    /// robot's seeded generator (as `mrta run --sample`).
    #[arg(long)]
    pub sample: bool,
    /// With --sample: the probability per decision of drawing rather than acting greedily.
    #[arg(long, default_value_t = 1.0)]
    pub epsilon: f64,
    /// Seed of the run: seeds this robot's own generator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run id: every key of the run is under `mrta/<RUN_ID>/`.
    #[arg(long)]
    pub run_id: String,
    /// Seconds to wait for a message the protocol promises before giving up.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Exit when standard input closes (the launcher holds it open).
    #[arg(long, hide = true)]
    pub lifeline: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// The standalone binary's entry point.
#[derive(Debug, clap::Parser)]
#[command(
    name = "robot-node",
    version,
    about = "One robot of an MRTA-CT swarm run"
)]
pub struct Cli {
    #[command(flatten)]
    pub args: Args,
}

/// Reads and validates a scenario file; the error names the file and the field.
pub fn read_scenario(path: &Path) -> anyhow::Result<Scenario> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read scenario file {}", path.display()))?;
    Scenario::from_json(&text)
        .with_context(|| format!("scenario file {} is not valid", path.display()))
}

/// Seconds as a duration, refusing what is not a positive finite number.
pub fn seconds(flag: &str, s: f64) -> anyhow::Result<Duration> {
    if !(s.is_finite() && s > 0.0) {
        bail!("{flag}: expected a positive number of seconds, got {s}");
    }
    Ok(Duration::from_secs_f64(s))
}

/// Runs one robot until the world says Stop. Errors when a promised message does not come in
/// time or the world-sim disappears.
pub fn run(args: Args) -> anyhow::Result<()> {
    let scenario = read_scenario(&args.scenario)?;
    let env = Env::new(&scenario);
    if args.robot >= env.robots {
        bail!(
            "--robot {}: the scenario has robots 0..{}",
            args.robot,
            env.robots
        );
    }
    // Loaded (and a bad file refused) before any session opens: the world never sees this
    // robot ready with a policy it cannot run. The message is the local engine's.
    let sampling = mrta_policy::Sampling {
        sample: args.sample,
        epsilon: args.epsilon,
    };
    let spec = mrta_policy::PolicySpec::parse(&args.policy, sampling)
        .with_context(|| format!("--policy {}", args.policy))?;
    spec.check_robots(env.robots)
        .with_context(|| format!("--policy {}", args.policy))?;
    let keys = Keys::new(&args.run_id)?;
    let timeout = seconds("--timeout", args.timeout)?;
    let config = args.zenoh.config(Role::Client)?;
    if args.lifeline {
        exit_on_lifeline(args.robot);
    }
    let brain = RobotBrain::new(&env, args.robot, spec.instantiate(args.seed, args.robot));
    let node = Node::new(env, brain);
    net::runtime()?.block_on(serve(node, keys, config, timeout))
}

fn exit_on_lifeline(robot: u32) {
    net::exit_when_stdin_closes(format!("robot-node {robot}"));
}

/// What the subscription callbacks tell the robot's main task.
#[derive(Debug)]
enum Signal {
    /// The world said Stop (with its error when the run failed); the Bye is sent.
    Stopped(Option<String>),
    Failed(anyhow::Error),
}

/// The robot's state, shared by the zenoh callback that does the work and the watchdog.
struct Shared {
    node: Node,
    out: Vec<Out>,
    /// Messages the node took in (refused ones excluded): the watchdog's sign of progress.
    accepted: u64,
    messages: u64,
    bytes: u64,
    over: bool,
}

struct Links {
    session: zenoh::Session,
    world: zenoh::key_expr::KeyExpr<'static>,
    robots: Vec<zenoh::key_expr::KeyExpr<'static>>,
}

impl Links {
    fn key(&self, to: Dest) -> &zenoh::key_expr::KeyExpr<'static> {
        match to {
            Dest::World => &self.world,
            Dest::Robot(k) => &self.robots[k as usize],
        }
    }
}

/// One message from the robot's key: decode, step the node, send what it says, on zenoh's
/// receiving thread.
fn on_message(
    bytes: &[u8],
    shared: &Mutex<Shared>,
    links: &Links,
    signals: &mpsc::UnboundedSender<Signal>,
    me: u32,
) {
    let msg = match wire::decode(bytes) {
        Ok(m) => m,
        Err(e) => {
            warn!(robot = me, "ignoring a message on its keys: {e}");
            return;
        }
    };
    let Ok(mut guard) = shared.lock() else {
        return;
    };
    let s = &mut *guard;
    if s.over {
        return;
    }
    match s.node.handle(msg, &mut s.out) {
        Ok(()) => s.accepted += 1,
        Err(e) => warn!("{e}"),
    }
    for o in std::mem::take(&mut s.out) {
        match net::send(&links.session, links.key(o.to), &o.msg) {
            Ok(n) => {
                s.messages += 1;
                s.bytes += n as u64;
            }
            Err(e) => {
                s.over = true;
                let _ = signals.send(Signal::Failed(e));
                return;
            }
        }
    }
    if let Some(error) = s.node.stopped().cloned() {
        s.over = true;
        // After a run that ended well, the robot's measurements; protocol traffic only in the
        // counters (the Bye itself is not counted).
        if error.is_none() {
            let mut stats = std::mem::take(&mut s.node.stats);
            stats.messages = s.messages;
            stats.bytes = s.bytes;
            stats.max_rss_kib = net::max_rss_kib();
            let brain = s.node.brain();
            let bye = Msg::Bye {
                robot: me,
                policy: brain.policy_name().to_string(),
                fallbacks: brain.policy_fallbacks(),
                stats,
            };
            if let Err(e) = net::send(&links.session, &links.world, &bye) {
                warn!(robot = me, "{e:#}");
            }
        }
        let _ = signals.send(Signal::Stopped(error));
    }
}

/// The robot over zenoh until the world says Stop. The work happens in the subscription's
/// callback; this task only watches: a robot blocked on a promised message with no progress
/// for a whole `timeout` fails with what it waits for, and so does the loss of the world-sim.
pub async fn serve(
    node: Node,
    keys: Keys,
    config: zenoh::Config,
    timeout: Duration,
) -> anyhow::Result<()> {
    let me = node.id();
    let m = node.brain().know.robots.len() as u32;
    let net = Net::open(config, timeout).await?;
    let links = Arc::new(Links {
        session: net.session.clone(),
        world: net::key(keys.world())?,
        robots: (0..m)
            .map(|k| net::key(keys.robot(k)))
            .collect::<anyhow::Result<Vec<_>>>()?,
    });
    let shared = Arc::new(Mutex::new(Shared {
        node,
        out: Vec::new(),
        accepted: 0,
        messages: 0,
        bytes: 0,
        over: false,
    }));
    let (tx, mut rx) = mpsc::unbounded_channel();
    // The robot's own key: the world and its peers send to it.
    let _sub = {
        let (shared, links, tx) = (shared.clone(), links.clone(), tx.clone());
        net.subscribe(&keys.robot(me), move |bytes| {
            on_message(bytes, &shared, &links, &tx, me)
        })
        .await?
    };
    let _world = net
        .watch_alive(&keys.world_alive(), move |_, up| {
            if up {
                debug!(robot = me, "world-sim is up");
            } else {
                let _ = tx.send(Signal::Failed(anyhow::anyhow!(
                    "robot {me}: the world-sim left the run (its liveliness token disappeared)"
                )));
            }
        })
        .await?;
    // Subscribed: now the world may start.
    let _token = net.declare_alive(&keys.robot_alive(me)).await?;
    let mut seen = u64::MAX;
    let result = loop {
        tokio::select! {
            signal = rx.recv() => match signal {
                Some(Signal::Stopped(error)) => {
                    if let Some(e) = error {
                        debug!(robot = me, "the run failed: {e}");
                    }
                    break Ok(());
                }
                Some(Signal::Failed(e)) => break Err(e),
                None => break Err(anyhow::anyhow!("robot {me}: the zenoh session closed")),
            },
            () = tokio::time::sleep(timeout) => {
                let Ok(s) = shared.lock() else {
                    break Err(anyhow::anyhow!("robot {me}: a callback panicked"));
                };
                if let Some(what) = s.node.waiting_for() {
                    if s.accepted == seen {
                        break Err(anyhow::anyhow!("robot {me}: no {what} within {timeout:?}"));
                    }
                }
                seen = s.accepted;
            }
        }
    };
    if let Ok(mut s) = shared.lock() {
        s.over = true;
    }
    net.close(timeout).await;
    result
}
