//! The robot-node process of the swarm engine: one process is one robot. It holds its own state
//! and knowledge (a `mrta_common::robot::RobotBrain`, built as the local engine builds it),
//! decides with the same `common` code, and talks only over zenoh: to the world-sim, which tells
//! it when its events come and what it found on arrival, and to the peers the world names.
//!
//! The protocol itself (the `Node` state machine, the wire, the keys) is `mrta-swarm`'s; this
//! crate is the shell that runs it over zenoh with a policy from `mrta-policy`. `main.rs` parses
//! [`Args`] and calls [`run`]; `mrta robot-node` calls the same function.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context};
use mrta_common::env::Env;
use mrta_common::files::{read_robots_scenario, sha256_hex};
use mrta_common::robot::RobotBrain;
use mrta_swarm::keys::Keys;
use mrta_swarm::net::{self, Net, Role, Seal};
use mrta_swarm::node::{Dest, Node, Out};
use mrta_swarm::seconds;
use mrta_swarm::wire::{Auth, Msg};
use tokio::sync::mpsc;
use tracing::{debug, warn};

/// One robot of a swarm run: the flags (shared with the launcher, which builds them).
pub use mrta_swarm::args::RobotArgs as Args;

/// What `robot-node --help` says the binary is.
pub const ABOUT: &str = "One robot of an MRTA-CT swarm run";

/// Runs one robot until the world says Stop. Errors when a promised message does not come in
/// time or the world-sim disappears.
pub fn run(args: Args) -> anyhow::Result<()> {
    release_clean_file_pages();
    mrta_policy::model::set_stage_hook(release_clean_file_pages);
    let scenario = read_robots_scenario(&args.run.scenario)?;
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
        sample: args.sampling.sample,
        epsilon: args.sampling.epsilon,
    };
    let spec = mrta_policy::PolicySpec::parse(&args.policy, sampling)
        .with_context(|| format!("--policy {}", args.policy))?;
    spec.check_robots(env.robots)
        .with_context(|| format!("--policy {}", args.policy))?;
    if let Some(dir) = &args.td_cache {
        spec.share_td_through(dir);
    }
    let keys = Keys::new(&args.run.run_id)?;
    // Before the lifeline takes over standard input.
    let seal = Seal {
        auth: Auth::new(args.run.run_key()?, &args.run.run_id),
        limit: args.run.message_limit(&env),
    };
    let timeout = seconds("--timeout", args.run.timeout)?;
    let config = args.run.zenoh.config(Role::Client, seal.limit)?;
    if args.run.lifeline {
        exit_on_lifeline(args.robot);
    }
    let brain = RobotBrain::new(
        &env,
        args.robot,
        spec.instantiate(args.run.seed, args.robot),
    );
    let node = Node::new(env, brain);
    release_freed_memory();
    release_clean_file_pages();
    let handshake = Handshake {
        scenario: sha256_hex(scenario.to_json().as_bytes()),
        seed: args.run.seed,
    };
    net::runtime()?.block_on(serve(
        node,
        keys,
        seal,
        config,
        timeout,
        handshake,
        args.drill_late_bye,
    ))
}

/// Gives the memory freed by loading the policy back to the system before zenoh starts. The
/// loading's copies of the weights (file bytes, protobuf, tract's intermediate graphs) are
/// freed by then, but glibc keeps freed memory in the main thread's arena, where zenoh's
/// threads (which allocate in arenas of their own) never reuse it: the process's peak RSS was
/// the load's peak plus zenoh's. Trimmed, the peak is the larger of the two.
#[allow(unsafe_code)]
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free heap pages to the system; no pointer changes.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Unmaps the pages of this program's file that the process has touched so far and never
/// written (`madvise(MADV_DONTNEED)` on the executable's private, non-writable mappings
/// that hold no anonymous page, by `/proc/self/smaps`; Linux only): its machine code (`r-xp`)
/// and its read-only data (`r--p`: the dynamic relocations, which the loader reads once at
/// start, constants, unwinding tables). Called before the policy is loaded, so that the
/// load's peak does not hold what the dynamic loader and the start-up read (the 2.4 MB of
/// relocations first); between the load's stages (`mrta_policy::model::set_stage_hook`), so
/// that each stage's code leaves before the next runs; after loading, so that the robot's
/// resident set holds the code the decisions and zenoh use and not the loader's (tract's
/// optimiser alone touches about 12 MiB of code); and once the zenoh session is open. The pages are the file's, unmodified, so a page used again is mapped
/// again from the page cache with the same bytes; a mapping with a page of its own (the
/// relocated `.data.rel.ro`, the writable data) is left alone.
#[allow(unsafe_code)]
fn release_clean_file_pages() {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::MetadataExt;
        let (Ok(exe), Ok(smaps)) = (
            std::fs::metadata("/proc/self/exe"),
            std::fs::read_to_string("/proc/self/smaps"),
        ) else {
            return;
        };
        for (a, b) in clean_file_mappings(&smaps, exe.ino()) {
            // SAFETY: a private mapping of the executable's file without write rights whose
            // pages are all still the file's (no anonymous or swapped page: nothing was ever
            // written to it, and nothing can be without write rights): after MADV_DONTNEED
            // its pages fault back in from the file with the same bytes. (A debugger's
            // breakpoints in those pages would be lost; robot-nodes do not run under one in
            // a swarm run.)
            unsafe {
                libc::madvise(a as *mut libc::c_void, b - a, libc::MADV_DONTNEED);
            }
        }
    }
}

/// The address ranges of `smaps` (the text of `/proc/PID/smaps`) that map the file with inode
/// `inode` privately, readable but not writable, with no anonymous (written, copied) or
/// swapped page.
fn clean_file_mappings(smaps: &str, inode: u64) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    // The mapping being read: its range if it qualifies so far.
    let mut current: Option<(usize, usize)> = None;
    let mut finish = |current: &mut Option<(usize, usize)>| {
        if let Some(r) = current.take() {
            out.push(r);
        }
    };
    for line in smaps.lines() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let is_header = fields
            .first()
            .is_some_and(|f| f.contains('-') && !f.ends_with(':'));
        if is_header {
            finish(&mut current);
            // range, perms, offset, device, inode, path.
            let (Some(range), Some(&perms), Some(ino)) =
                (fields.first(), fields.get(1), fields.get(4))
            else {
                continue;
            };
            let ours = ino.parse::<u64>().is_ok_and(|i| i != 0 && i == inode);
            if !ours || !(perms == "r-xp" || perms == "r--p") {
                continue;
            }
            let Some((a, b)) = range.split_once('-') else {
                continue;
            };
            if let (Ok(a), Ok(b)) = (usize::from_str_radix(a, 16), usize::from_str_radix(b, 16)) {
                current = (a < b).then_some((a, b));
            }
        } else if let (Some(&key), Some(kib)) = (fields.first(), fields.get(1)) {
            // A page written through a private mapping becomes anonymous (and may be swapped
            // out). `Private_Dirty` would not tell: it also counts the file's own pages while
            // the page cache has not written them back (a binary just built).
            let private = matches!(key, "Anonymous:" | "Swap:");
            if private && *kib != "0" {
                current = None;
            }
        }
    }
    finish(&mut current);
    out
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
    /// Messages refused: bad tag or garbage, or not fitting the protocol state.
    refused: u64,
    /// The largest message sent, in bytes.
    largest: u64,
    over: bool,
    /// `--drill-late-bye`: the Bye waits here for the main task, which withdraws the
    /// liveliness token first.
    late_bye: Option<Option<Msg>>,
}

struct Links {
    session: zenoh::Session,
    seal: Seal,
    world: zenoh::key_expr::KeyExpr<'static>,
    robots: Vec<zenoh::key_expr::KeyExpr<'static>>,
}

impl Links {
    fn key(&self, to: Dest) -> &zenoh::key_expr::KeyExpr<'static> {
        match to {
            Dest::World => &self.world,
            Dest::Robot(k) => &self.robots[k as usize],
            Dest::Robots => unreachable!("only the world sends to every robot"),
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
    let Ok(mut guard) = shared.lock() else {
        return;
    };
    let s = &mut *guard;
    let msg = match links.seal.open(bytes) {
        Ok(m) => m,
        Err(e) => {
            s.refused += 1;
            warn!(robot = me, "refusing a message on its key: {e}");
            return;
        }
    };
    if s.over {
        return;
    }
    match s.node.handle(msg, &mut s.out) {
        Ok(()) => s.accepted += 1,
        Err(e) => {
            s.refused += 1;
            warn!("{e}");
        }
    }
    if s.node.crashed() {
        crash(me);
    }
    for o in std::mem::take(&mut s.out) {
        match links.seal.send(&links.session, links.key(o.to), &o.msg) {
            Ok(n) => {
                s.messages += 1;
                s.bytes += n as u64;
                s.largest = s.largest.max(n as u64);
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
            stats.refused = s.refused;
            stats.largest = s.largest;
            let brain = s.node.brain();
            let bye = Msg::Bye {
                robot: me,
                policy: brain.policy_name().to_string(),
                fallbacks: brain.policy_fallbacks(),
                stats,
            };
            match &mut s.late_bye {
                Some(held) => *held = Some(bye),
                None => {
                    if let Err(e) = links.seal.send(&links.session, &links.world, &bye) {
                        warn!(robot = me, "{e:#}");
                    }
                }
            }
        }
        let _ = signals.send(Signal::Stopped(error));
    }
}

/// What a robot's `Hello` tells the world besides its policy, for the check before event 0.
#[derive(Debug, Clone)]
pub struct Handshake {
    /// SHA-256 of the robot's scenario (canonical JSON).
    pub scenario: String,
    pub seed: u64,
}

/// This robot fails as its scenario schedules (SPEC 7.3): a real crash, SIGKILL to itself:
/// no goodbye, no flush, no destructor; the world learns it from its liveliness token.
// One of the two unsafe blocks of the workspace (which denies unsafe code; the other is
// `release_freed_memory`): std has no way to send a signal, and a crash must be a real one.
#[allow(unsafe_code)]
fn crash(me: u32) -> ! {
    warn!(
        robot = me,
        "failing as the scenario schedules (SPEC 7.3): SIGKILL to itself"
    );
    // SAFETY: kill(2) on this process's own pid with SIGKILL touches no memory; it does not
    // return.
    unsafe {
        libc::kill(libc::getpid(), libc::SIGKILL);
    }
    std::process::abort()
}

/// The robot over zenoh until the world says Stop. The work happens in the subscription's
/// callback; this task only watches: a robot blocked on a promised message with no progress
/// for a whole `timeout` fails with what it waits for, and so does the loss of the world-sim.
/// With `late_bye` (the drill `--drill-late-bye`) the token is withdrawn before the Bye.
pub async fn serve(
    node: Node,
    keys: Keys,
    seal: Seal,
    config: zenoh::Config,
    timeout: Duration,
    handshake: Handshake,
    late_bye: bool,
) -> anyhow::Result<()> {
    let me = node.id();
    let m = node.brain().know.robots.len() as u32;
    let net = Net::open(config, timeout).await?;
    let links = Arc::new(Links {
        session: net.session.clone(),
        seal,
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
        refused: 0,
        largest: 0,
        over: false,
        late_bye: late_bye.then_some(None),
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
    // Whether the world-sim's token was ever seen: a robot whose world never comes (or left
    // before this robot joined) gives up after `timeout`.
    let world_seen = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let _world = net
        .watch_alive(&keys.world_alive(), {
            let world_seen = world_seen.clone();
            move |_, up| {
                if up {
                    world_seen.store(true, std::sync::atomic::Ordering::Relaxed);
                    debug!(robot = me, "world-sim is up");
                } else {
                    let _ = tx.send(Signal::Failed(anyhow::anyhow!(
                        "robot {me}: the world-sim left the run (its liveliness token disappeared)"
                    )));
                }
            }
        })
        .await?;
    // Subscribed: the token says when this robot leaves, the sealed Hello that it is ready
    // (a token carries no tag, so anyone could declare one).
    let token = net.declare_alive(&keys.robot_alive(me)).await?;
    // The session is open and every declaration made: the code that did it (zenoh's
    // configuration, link and session set-up) runs no more.
    release_clean_file_pages();
    let hello = Msg::Hello {
        robot: me,
        policy: shared
            .lock()
            .map(|s| s.node.brain().policy_name().to_string())
            .unwrap_or_default(),
        scenario: handshake.scenario.clone(),
        seed: handshake.seed,
    };
    links.seal.send(&net.session, &links.world, &hello)?;
    let mut seen = u64::MAX;
    // Through intermediate routers the world's subscription may reach this robot's router
    // after the first Hello: say it again until the world's first message comes.
    let mut again = tokio::time::interval(Duration::from_millis(500));
    again.tick().await;
    // The watchdog's own clock (a sleep made anew at each turn of the loop would never end
    // while the Hello ticks).
    let mut watchdog = tokio::time::interval(timeout);
    watchdog.tick().await;
    let result = loop {
        tokio::select! {
            _ = again.tick() => {
                let quiet = shared.lock().is_ok_and(|s| s.accepted == 0 && !s.over);
                if quiet {
                    if let Err(e) = links.seal.send(&net.session, &links.world, &hello) {
                        debug!(robot = me, "{e:#}");
                    }
                }
            }
            signal = rx.recv() => match signal {
                Some(Signal::Stopped(error)) => {
                    match error {
                        // Fenced: this robot was declared failed and the run went on.
                        Some(e) if e.starts_with(&format!("robot {me} was declared failed")) => {
                            warn!(robot = me, "the world stopped this robot: {e}");
                        }
                        Some(e) => debug!(robot = me, "the run failed: {e}"),
                        None => {}
                    }
                    break Ok(());
                }
                Some(Signal::Failed(e)) => break Err(e),
                None => break Err(anyhow::anyhow!("robot {me}: the zenoh session closed")),
            },
            _ = watchdog.tick() => {
                // The world-sim's router (or this host's) gone: no token loss may ever come.
                if net.session.info().routers_zid().await.next().is_none() {
                    break Err(anyhow::anyhow!(
                        "robot {me}: connected to no zenoh router (the world-sim's, or this \
                         host's, is gone)"
                    ));
                }
                let Ok(s) = shared.lock() else {
                    break Err(anyhow::anyhow!("robot {me}: a callback panicked"));
                };
                if let Some(what) = s.node.waiting_for() {
                    if s.accepted == seen {
                        break Err(anyhow::anyhow!("robot {me}: no {what} within {timeout:?}"));
                    }
                }
                if !world_seen.load(std::sync::atomic::Ordering::Relaxed) {
                    break Err(anyhow::anyhow!(
                        "robot {me}: no world-sim of this run within {timeout:?} (its liveliness \
                         token never appeared)"
                    ));
                }
                seen = s.accepted;
            }
        }
    };
    let late_bye = match shared.lock() {
        Ok(mut s) => {
            s.over = true;
            s.late_bye.take().flatten()
        }
        Err(_) => None,
    };
    if let Some(bye) = late_bye {
        // The drill: the world sees this robot's token go, then its Bye.
        if let Err(e) = token.undeclare().await {
            warn!(robot = me, "cannot withdraw the liveliness token: {e}");
        }
        tokio::time::sleep(LATE_BYE).await;
        if let Err(e) = links.seal.send(&net.session, &links.world, &bye) {
            warn!(robot = me, "{e:#}");
        }
    }
    net.close(timeout).await;
    result
}

/// How long `--drill-late-bye` holds the Bye after withdrawing the token: long enough for the
/// world to see the token go first on one host.
const LATE_BYE: Duration = Duration::from_millis(500);

#[cfg(all(test, target_os = "linux"))]
mod tests {
    /// This process's resident file-backed pages (RssFile), KiB.
    fn rss_file_kib() -> u64 {
        std::fs::read_to_string("/proc/self/status")
            .expect("status")
            .lines()
            .find_map(|l| l.strip_prefix("RssFile:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .expect("RssFile")
    }

    /// Which mappings of `smaps` are dropped: the executable's read-only private ones whose
    /// pages are all the file's (dirty in the page cache too: a binary just built); not one
    /// with an anonymous or swapped page (the relocated data), not a writable or shared one,
    /// not another file's or anonymous memory.
    #[test]
    fn only_clean_read_only_mappings_of_the_executable_are_dropped() {
        let smaps = "\
55f0000000-55f0001000 r--p 00000000 fd:01 77 /bin/robot
Rss:                   4 kB
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  0 kB
55f0001000-55f0003000 r-xp 00001000 fd:01 77 /bin/robot
Rss:                   8 kB
Private_Dirty:         8 kB
Anonymous:             0 kB
Swap:                  0 kB
55f0003000-55f0004000 r--p 00003000 fd:01 77 /bin/robot
Private_Dirty:         4 kB
Anonymous:             4 kB
55f0004000-55f0005000 r--p 00004000 fd:01 77 /bin/robot
Private_Dirty:         0 kB
Anonymous:             0 kB
Swap:                  8 kB
55f0005000-55f0006000 rw-p 00005000 fd:01 77 /bin/robot
Private_Dirty:         0 kB
55f0006000-55f0007000 r-xp 00000000 fd:01 78 /lib/libc.so.6
Private_Dirty:         0 kB
7f00000000-7f00001000 r--p 00000000 00:00 0
Private_Dirty:         0 kB
7f00001000-7f00002000 r--s 00000000 fd:01 77 /bin/robot
Private_Dirty:         0 kB
";
        assert_eq!(
            super::clean_file_mappings(smaps, 77),
            vec![(0x55f0000000, 0x55f0001000), (0x55f0001000, 0x55f0003000)]
        );
        assert!(super::clean_file_mappings(smaps, 0).is_empty(), "anonymous");
    }

    /// Unmapping the touched clean pages lowers the resident file pages, and the code that
    /// runs afterwards (here, the SPEC's tie-break and a scenario's generation) still gives
    /// the same results.
    #[test]
    fn releasing_clean_file_pages_keeps_the_program_working() {
        let before_values: Vec<f64> = (0..50)
            .map(|i| mrta_common::decision::tie_break(3, i))
            .collect();
        let scenario = mrta_common::preset::Preset::Bigcam.generate(40, 5, 7);
        let before = rss_file_kib();
        super::release_clean_file_pages();
        let after = rss_file_kib();
        assert!(after < before, "RssFile {before} KiB -> {after} KiB");
        let after_values: Vec<f64> = (0..50)
            .map(|i| mrta_common::decision::tie_break(3, i))
            .collect();
        assert_eq!(before_values, after_values);
        assert_eq!(
            mrta_common::preset::Preset::Bigcam
                .generate(40, 5, 7)
                .to_json(),
            scenario.to_json()
        );
    }
}
