//! What every swarm process shares about zenoh: the flags, the session config, and a session
//! wrapper that sends [`Msg`]s and hands samples to callbacks; and the process plumbing every
//! child of a run shares (runtime, lifeline, logging, memory). The key layout is
//! [`crate::keys`].

use std::path::PathBuf;
use std::time::Duration;

use crate::wire::{self, Auth, Msg};
use anyhow::{bail, Context};
use zenoh::key_expr::KeyExpr;
use zenoh::qos::CongestionControl;
use zenoh::sample::{Locality, SampleKind};
use zenoh::{Session, Wait};

/// The endpoint world-sim listens on and robots connect to when no flag says otherwise.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// zenoh flags, the same in every binary of the swarm.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct ZenohArgs {
    /// Endpoint to connect to, e.g. `tcp/192.168.1.10:7447` (repeatable). Robots connect to the
    /// world-sim's router [default for robot-node: tcp/127.0.0.1:7447].
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. `tcp/0.0.0.0:7447` to accept robots from other hosts
    /// (repeatable) [default for world-sim: tcp/127.0.0.1:7447].
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// zenoh configuration file (JSON5), the base of the session's config. Without it: multicast
    /// scouting off, no scouting delay. The mode (router for world-sim, client for robot-node)
    /// applies unless the file sets one; --connect and --listen are added on top.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Seconds without a word from a peer after which zenoh closes the link to it (its lease;
    /// keep-alives go four times per lease): how long a hung or stopped robot takes to be
    /// declared failed [default: 2; replaces the file's value].
    #[arg(long, value_name = "SECONDS")]
    pub lease: Option<f64>,
}

/// The lease when `--lease` is not given, seconds.
pub const DEFAULT_LEASE: f64 = 2.0;

/// Room for zenoh's framing of one message (key expression, headers, fragment headers) on
/// top of the run's message limit, in the receivers' `max_message_size`.
const ZENOH_FRAMING: usize = 64 * 1024;

/// Which side of the swarm a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// world-sim: a router that robots connect to.
    Router,
    /// robot-node: a client of the router.
    Client,
}

/// `["a","b"]`, with every item checked to be a plain endpoint string.
fn json_list(items: &[String]) -> anyhow::Result<String> {
    let mut out = String::from("[");
    for (n, item) in items.iter().enumerate() {
        if item.contains(['"', '\\']) || item.chars().any(char::is_control) {
            bail!("endpoint {item:?} has characters an endpoint cannot have");
        }
        if n > 0 {
            out.push(',');
        }
        out.push('"');
        out.push_str(item);
        out.push('"');
    }
    out.push(']');
    Ok(out)
}

impl ZenohArgs {
    /// The session config for `role`, dropping received messages over `max_message` bytes
    /// (the run's limit, [`crate::wire::message_limit`]; it replaces any value the file sets).
    pub fn config(&self, role: Role, max_message: usize) -> anyhow::Result<zenoh::Config> {
        mrta_common::files::check_config(self.zenoh_config.as_deref(), "--zenoh-config")?;
        let z = |e: zenoh::Error| anyhow::anyhow!("{e}");
        let mut config = match &self.zenoh_config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(z)
                .with_context(|| format!("--zenoh-config {}", path.display()))?,
            None => {
                let mut c = zenoh::Config::default();
                c.insert_json5("scouting/multicast/enabled", "false")
                    .map_err(z)?;
                c.insert_json5("scouting/delay", "0").map_err(z)?;
                if role == Role::Client {
                    // Retry the router for a while, so that hosts may start in any order.
                    c.insert_json5("connect/timeout_ms", "10000").map_err(z)?;
                }
                c
            }
        };
        let mode_set = config
            .get_json("mode")
            .map(|m| m.trim() != "null")
            .unwrap_or(false);
        if self.zenoh_config.is_none() || !mode_set {
            let mode = match role {
                Role::Router => "\"router\"",
                Role::Client => "\"client\"",
            };
            config.insert_json5("mode", mode).map_err(z)?;
        }
        let (connect, listen) = match role {
            Role::Client if self.connect.is_empty() && self.zenoh_config.is_none() => {
                (vec![DEFAULT_ENDPOINT.to_string()], self.listen.clone())
            }
            Role::Router if self.listen.is_empty() && self.zenoh_config.is_none() => {
                (self.connect.clone(), vec![DEFAULT_ENDPOINT.to_string()])
            }
            _ => (self.connect.clone(), self.listen.clone()),
        };
        let lease = self.lease.unwrap_or(DEFAULT_LEASE);
        if !(lease.is_finite() && (0.1..=3600.0).contains(&lease)) {
            bail!("--lease {lease}: must be a number of seconds from 0.1 to 3600");
        }
        config
            .insert_json5(
                "transport/link/tx/lease",
                &((lease * 1000.0).round() as u64).to_string(),
            )
            .map_err(z)
            .context("--lease")?;
        config
            .insert_json5("transport/link/tx/keep_alive", "4")
            .map_err(z)
            .context("--lease")?;
        // zenoh's own framing (key expression, headers) comes on top of our bytes.
        config
            .insert_json5(
                "transport/link/rx/max_message_size",
                &max_message.saturating_add(ZENOH_FRAMING).to_string(),
            )
            .map_err(z)
            .context("--max-message-size")?;
        if !connect.is_empty() {
            config
                .insert_json5("connect/endpoints", &json_list(&connect)?)
                .map_err(z)
                .context("--connect")?;
        }
        if !listen.is_empty() {
            config
                .insert_json5("listen/endpoints", &json_list(&listen)?)
                .map_err(z)
                .context("--listen")?;
        }
        Ok(config)
    }

    /// The flags as command-line arguments, to pass on to a child process.
    pub fn to_args(&self) -> Vec<String> {
        let mut out = Vec::new();
        for c in &self.connect {
            out.extend(["--connect".to_string(), c.clone()]);
        }
        for l in &self.listen {
            out.extend(["--listen".to_string(), l.clone()]);
        }
        if let Some(p) = &self.zenoh_config {
            out.extend(["--zenoh-config".to_string(), p.display().to_string()]);
        }
        if let Some(l) = self.lease {
            out.extend(["--lease".to_string(), l.to_string()]);
        }
        out
    }
}

/// A zenoh session of the swarm.
pub struct Net {
    pub session: Session,
}

fn zerr(e: zenoh::Error) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

/// Parses a key that was built by [`Keys`].
pub fn key(k: String) -> anyhow::Result<KeyExpr<'static>> {
    KeyExpr::try_from(k).map_err(zerr)
}

/// How a process of the run seals what it sends and bounds what it accepts: the run's key and
/// its message limit ([`wire::message_limit`]).
#[derive(Debug, Clone)]
pub struct Seal {
    pub auth: Auth,
    pub limit: usize,
}

impl Seal {
    /// Sends a message that must arrive (congestion control Block), right away, from any
    /// thread (zenoh callbacks included). Returns its size in bytes. A message over the run's
    /// limit is not sent: every receiver would drop it.
    pub fn send(
        &self,
        session: &Session,
        key: &KeyExpr<'static>,
        msg: &Msg,
    ) -> anyhow::Result<usize> {
        let bytes = self.seal(msg)?;
        let n = bytes.len();
        session
            .put(key, bytes)
            .congestion_control(CongestionControl::Block)
            .allowed_destination(Locality::Remote)
            .wait()
            .map_err(zerr)
            .with_context(|| format!("cannot send {} to {key}", msg.kind()))?;
        Ok(n)
    }

    /// The bytes of `msg`, sealed; an error if they are over the run's limit.
    pub fn seal(&self, msg: &Msg) -> anyhow::Result<Vec<u8>> {
        let bytes = wire::encode(&self.auth, msg);
        if bytes.len() > self.limit {
            bail!(
                "a {} of {} bytes is over the run's message limit of {} bytes \
                 (--max-message-size raises it, on every process of the run)",
                msg.kind(),
                bytes.len(),
                self.limit
            );
        }
        Ok(bytes)
    }

    /// The message in `bytes`, if it is one of this run's (its tag checks out).
    pub fn open(&self, bytes: &[u8]) -> Result<Msg, wire::WireError> {
        wire::decode(&self.auth, bytes)
    }
}

impl Net {
    /// Opens a session, bounded by `timeout`.
    pub async fn open(config: zenoh::Config, timeout: Duration) -> anyhow::Result<Self> {
        let session = tokio::time::timeout(timeout, zenoh::open(config))
            .await
            .map_err(|_| anyhow::anyhow!("zenoh session did not open within {timeout:?}"))?
            .map_err(zerr)
            .context("cannot open the zenoh session")?;
        Ok(Net { session })
    }

    /// Subscribes to `key`: `f` gets every sample's bytes, on zenoh's receiving thread. That is
    /// where the swarm does its work: one thread hop less per message than a channel would
    /// cost, and the protocol itself bounds what is in flight.
    pub async fn subscribe(
        &self,
        key: &str,
        f: impl Fn(&[u8]) + Send + Sync + 'static,
    ) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
        self.session
            .declare_subscriber(key.to_string())
            .callback(move |sample| f(&sample.payload().to_bytes()))
            .await
            .map_err(zerr)
            .with_context(|| format!("cannot subscribe to {key}"))
    }

    /// Watches liveliness tokens on `key`, existing ones included: `f(key, up)`.
    pub async fn watch_alive(
        &self,
        key: &str,
        f: impl Fn(&str, bool) + Send + Sync + 'static,
    ) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
        self.session
            .liveliness()
            .declare_subscriber(key.to_string())
            .history(true)
            .callback(move |sample| f(sample.key_expr().as_str(), sample.kind() == SampleKind::Put))
            .await
            .map_err(zerr)
            .with_context(|| format!("cannot watch liveliness on {key}"))
    }

    /// Declares this process's liveliness token.
    pub async fn declare_alive(
        &self,
        key: &str,
    ) -> anyhow::Result<zenoh::liveliness::LivelinessToken> {
        self.session
            .liveliness()
            .declare_token(key.to_string())
            .await
            .map_err(zerr)
            .with_context(|| format!("cannot declare liveliness token {key}"))
    }

    /// Closes the session: what was sent is flushed first.
    pub async fn close(self, timeout: Duration) {
        let _ = tokio::time::timeout(timeout, self.session.close()).await;
    }
}

/// zenoh's own threads in a swarm process (the `ZENOH_RUNTIME` variable, read by zenoh at
/// start): receiving, accepting and timers share one worker, on which the process also does
/// its work (in the subscription callback), so that a message costs one thread hop less. In
/// the world-sim that worker also routes. Sending keeps its own thread: a callback that
/// blocks on a full queue must not stop the thread that drains it. The swarm is bound by the
/// latency of its chain of messages, not by throughput: at 500x120 this took the world-sim's
/// episode about 10 % down (docs/swarm.md).
pub const SWARM_ZENOH_RUNTIME: &str =
    "(rx: (handover: app), acc: (handover: app), net: (handover: app), app: (worker_threads: 1))";

/// The tokio runtime every swarm process runs on (zenoh needs a multi-thread one).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .context("cannot start the tokio runtime")
}

/// Peak resident set size of this process (VmHWM) in KiB, 0 where /proc does not say.
pub fn max_rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// Ends the process when its standard input reaches end of file: the launcher holds the other
/// end, so a launcher that dies (even by SIGKILL) takes its children with it.
pub fn exit_when_stdin_closes(what: String) {
    std::thread::spawn(move || {
        let mut sink = [0u8; 64];
        let mut stdin = std::io::stdin();
        loop {
            match std::io::Read::read(&mut stdin, &mut sink) {
                Ok(0) | Err(_) => break,
                Ok(_) => {}
            }
        }
        eprintln!("{what}: the launcher is gone (standard input closed), exiting");
        std::process::exit(3);
    });
}

/// Logs to standard error through `tracing`, `RUST_LOG` to tune, warnings by default.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delta::Delta;
    use crate::wire::RunKey;
    use mrta_common::knowledge::{Stamp, TaskRecord};

    #[test]
    fn every_session_drops_what_is_over_the_limit_and_nothing_over_it_is_sent() {
        for role in [Role::Router, Role::Client] {
            let config = ZenohArgs::default().config(role, 1 << 20).expect("config");
            let got = config
                .get_json("transport/link/rx/max_message_size")
                .expect("set");
            assert_eq!(got.trim(), ((1 << 20) + ZENOH_FRAMING).to_string());
        }
        let seal = Seal {
            auth: Auth::new(RunKey([1; 32]), "limit"),
            limit: 1000,
        };
        let record = TaskRecord {
            remaining: 1,
            observed_at: 0.0,
            stamp: Stamp::new(1.0, 3),
        };
        let reply = |n: u32| Msg::Reply {
            index: 4,
            from: 0,
            delta: Delta {
                robots: Vec::new(),
                tasks: (1..=n).map(|i| (i, record)).collect(),
            },
        };
        assert!(seal.seal(&reply(10)).is_ok());
        let e = seal.seal(&reply(100)).expect_err("over the limit");
        assert!(
            format!("{e}").contains("--max-message-size"),
            "the error names the flag: {e}"
        );
    }
}
