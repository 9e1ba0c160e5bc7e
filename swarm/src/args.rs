//! The flags of the swarm's two binaries: the ones they share ([`RunFlags`], flattened into
//! each), and each one's own ([`WorldArgs`], [`RobotArgs`]). The launcher builds these values
//! and passes them on with `to_args()`, so a flag is spelled in one place only.

use std::io::{BufRead, Read};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use mrta_common::files::read_bounded;

use crate::net::ZenohArgs;
use crate::wire::{message_limit, RunKey};
use mrta_common::env::Env;

/// A standalone binary's command line: `name --version`, `--help` with `about`, and the flags
/// `A`; exits with clap's message on a bad one.
pub fn parse_standalone<A: clap::Args + clap::FromArgMatches>(
    name: &'static str,
    about: &'static str,
) -> A {
    let command = clap::Command::new(name)
        .version(env!("CARGO_PKG_VERSION"))
        .about(about);
    let matches = A::augment_args(command).get_matches();
    A::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
}

/// A binary's exit code for what its `run` returned, with the error (and its causes) on
/// standard error.
pub fn exit_code(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The flags every process of one swarm run is started with.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RunFlags {
    /// Scenario file (JSON, docs/spec.md section 1): the same file for the world-sim and every
    /// robot-node.
    #[arg(long)]
    pub scenario: PathBuf,
    /// Seed of the run: seeds each robot's own generator; recorded in the result.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run id: every key of the run is under `mrta/<RUN_ID>/`.
    #[arg(long)]
    pub run_id: String,
    /// Seconds to wait for a message the protocol promises (a robot's choice, a peer's reply)
    /// before the run fails.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Exit when standard input closes (the launcher holds it open).
    #[arg(long, hide = true)]
    pub lifeline: bool,
    /// File holding the run's key, 64 hexadecimal digits (`mrta key --out FILE` makes one):
    /// the same file for the world-sim and every robot-node of the run. Every message is
    /// sealed with it; messages without it are refused.
    #[arg(long, value_name = "FILE", required_unless_present = "key_stdin")]
    pub key_file: Option<PathBuf>,
    /// Read the run's key from the first line of standard input (how the launcher passes it).
    #[arg(long, hide = true, conflicts_with = "key_file")]
    pub key_stdin: bool,
    /// Largest message in bytes any process of the run sends or accepts (zenoh drops larger
    /// ones on receipt) [default: twice the largest knowledge reply the scenario allows, at
    /// least 1 MiB]. The same value on every process of the run.
    #[arg(long, value_name = "BYTES", value_parser = parse_message_size)]
    pub max_message_size: Option<usize>,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// `--max-message-size`: 64 KiB (one zenoh batch: smaller messages are never cut) to 1 GiB.
pub fn parse_message_size(s: &str) -> Result<usize, String> {
    const MIN: usize = 1 << 16;
    const MAX: usize = 1 << 30;
    match s.parse::<usize>() {
        Ok(n) if (MIN..=MAX).contains(&n) => Ok(n),
        Ok(n) => Err(format!("between {MIN} and {MAX} bytes, got {n}")),
        Err(e) => Err(format!("expected a number of bytes, got {s:?}: {e}")),
    }
}

impl RunFlags {
    /// The flags as command-line arguments, to start a child process with.
    pub fn to_args(&self) -> Vec<String> {
        let mut out = vec![
            "--scenario".to_string(),
            self.scenario.display().to_string(),
            "--seed".to_string(),
            self.seed.to_string(),
            "--run-id".to_string(),
            self.run_id.clone(),
            "--timeout".to_string(),
            self.timeout.to_string(),
        ];
        if self.lifeline {
            out.push("--lifeline".to_string());
        }
        if let Some(p) = &self.key_file {
            out.extend(["--key-file".to_string(), p.display().to_string()]);
        }
        if self.key_stdin {
            out.push("--key-stdin".to_string());
        }
        if let Some(n) = self.max_message_size {
            out.extend(["--max-message-size".to_string(), n.to_string()]);
        }
        out.extend(self.zenoh.to_args());
        out
    }

    /// The largest message of the run, in bytes: `--max-message-size`, or
    /// [`message_limit`] of the scenario's size.
    pub fn message_limit(&self, env: &Env) -> usize {
        self.max_message_size
            .unwrap_or_else(|| message_limit(env.tasks.len(), env.robots as usize))
    }

    /// The run's key: from the first line of standard input (`--key-stdin`), or from
    /// `--key-file`. Read before anything else uses standard input.
    pub fn run_key(&self) -> anyhow::Result<RunKey> {
        if self.key_stdin {
            let mut line = String::new();
            std::io::stdin()
                .lock()
                .take(KEY_FILE_MAX)
                .read_line(&mut line)
                .context("--key-stdin: cannot read the run key from standard input")?;
            return RunKey::from_hex(&line).context("--key-stdin");
        }
        let Some(path) = &self.key_file else {
            bail!("no run key: give --key-file FILE (the same file to every process of the run)");
        };
        let text = read_bounded(path, KEY_FILE_MAX, "key file")?;
        RunKey::from_hex(&String::from_utf8_lossy(&text))
            .with_context(|| format!("--key-file {}", path.display()))
    }
}

/// A key file is one line; anything longer is not one.
const KEY_FILE_MAX: u64 = 1024;

/// The world of a swarm run.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct WorldArgs {
    #[command(flatten)]
    pub run: RunFlags,
    /// Seconds to wait for every robot to come up (its liveliness token) before event 0.
    #[arg(long, default_value_t = 120.0)]
    pub startup_timeout: f64,
    /// Result file (JSON, docs/spec.md section 5) [default: standard output].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Measurements file (JSON): wall times, messages, bytes, robot-node memory.
    #[arg(long)]
    pub stats: Option<PathBuf>,
    /// Write status lines for the launcher on standard output (`crate::status`).
    #[arg(long, hide = true)]
    pub status: bool,
    /// Failure drill for tests: hold event EVENT's messages, say `held` on the status lines,
    /// and go on once some robot's token has gone (a kill at an exact point of the protocol).
    #[arg(long, hide = true, value_name = "EVENT")]
    pub drill_hold: Option<u64>,
}

impl WorldArgs {
    /// The flags as command-line arguments (after the command name).
    pub fn to_args(&self) -> Vec<String> {
        let mut out = self.run.to_args();
        out.extend([
            "--startup-timeout".to_string(),
            self.startup_timeout.to_string(),
        ]);
        if let Some(p) = &self.out {
            out.extend(["--out".to_string(), p.display().to_string()]);
        }
        if let Some(p) = &self.stats {
            out.extend(["--stats".to_string(), p.display().to_string()]);
        }
        if let Some(e) = self.drill_hold {
            out.extend(["--drill-hold".to_string(), e.to_string()]);
        }
        if self.status {
            out.push("--status".to_string());
        }
        out
    }
}

/// One robot of a swarm run.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RobotArgs {
    /// This robot's id: 0 to robots - 1.
    #[arg(long)]
    pub robot: u32,
    #[command(flatten)]
    pub run: RunFlags,
    /// Policy: `expert` (BiG-MRTA), `feas-rnd`, an ONNX policy file (`FILE.onnx`, see
    /// docs/policy-contract.md) or a per-robot config (`FILE.json`, see docs/policy.md). A file
    /// is loaded and checked once, before this robot says it is ready.
    #[arg(long, default_value = "expert")]
    pub policy: String,
    #[command(flatten)]
    pub sampling: SamplingFlags,
    /// A folder where the robots of this host share CAPAM-TD's topological task graph: the
    /// first computes it, the others read it (docs/topology.md; `mrta run --engine swarm` gives
    /// its run folder). Without it each robot computes its own.
    #[arg(long, value_name = "DIR")]
    pub td_cache: Option<PathBuf>,
    /// Failure drill for tests: after the world's Stop, withdraw the liveliness token first
    /// and send the Bye half a second later (the order a router may deliver them in).
    #[arg(long, hide = true)]
    pub drill_late_bye: bool,
}

/// How an ONNX policy acts: greedily, or drawing from its distribution. `mrta run` and every
/// robot-node take these flags.
#[derive(Debug, Clone, Copy, PartialEq, clap::Args)]
pub struct SamplingFlags {
    /// ONNX policies: draw from the policy (LogNormal weights, or softmax over scores) instead
    /// of taking the mean / argmax, with each robot's seeded generator.
    #[arg(long)]
    pub sample: bool,
    /// With --sample: the probability per decision of drawing rather than acting greedily
    /// (epsilon-greedy, as in the BiG-CAM paper).
    #[arg(long, default_value_t = 1.0)]
    pub epsilon: f64,
}

impl Default for SamplingFlags {
    fn default() -> Self {
        SamplingFlags {
            sample: false,
            epsilon: 1.0,
        }
    }
}

impl SamplingFlags {
    /// The flags as command-line arguments.
    pub fn to_args(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.sample {
            out.push("--sample".to_string());
        }
        out.extend(["--epsilon".to_string(), self.epsilon.to_string()]);
        out
    }
}

impl RobotArgs {
    /// The flags as command-line arguments (after the command name).
    pub fn to_args(&self) -> Vec<String> {
        let mut out = vec!["--robot".to_string(), self.robot.to_string()];
        out.extend(self.run.to_args());
        out.extend(["--policy".to_string(), self.policy.clone()]);
        out.extend(self.sampling.to_args());
        if let Some(dir) = &self.td_cache {
            out.extend(["--td-cache".to_string(), dir.display().to_string()]);
        }
        if self.drill_late_bye {
            out.push("--drill-late-bye".to_string());
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    enum Both {
        World(WorldArgs),
        Robot(RobotArgs),
    }

    fn flags() -> RunFlags {
        RunFlags {
            scenario: PathBuf::from("/tmp/a b/s.json"),
            seed: 7,
            run_id: "r1".to_string(),
            timeout: 2.5,
            lifeline: true,
            key_file: Some(PathBuf::from("/tmp/run.key")),
            key_stdin: false,
            max_message_size: Some(1 << 20),
            zenoh: ZenohArgs {
                connect: vec!["tcp/127.0.0.1:1".to_string()],
                listen: vec!["tcp/127.0.0.1:2".to_string(), "tcp/127.0.0.1:3".to_string()],
                zenoh_config: Some(PathBuf::from("z.json5")),
                lease: Some(1.5),
            },
        }
    }

    fn parse(command: &str, args: Vec<String>) -> Both {
        let argv = ["test".to_string(), command.to_string()]
            .into_iter()
            .chain(args);
        Both::try_parse_from(argv).expect("to_args parses back")
    }

    #[test]
    fn world_flags_round_trip() {
        let w = WorldArgs {
            run: flags(),
            startup_timeout: 9.0,
            out: Some(PathBuf::from("r.json")),
            stats: None,
            status: true,
            drill_hold: Some(7),
        };
        match parse("world", w.to_args()) {
            Both::World(back) => assert_eq!(back, w),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn robot_flags_round_trip() {
        for sample in [false, true] {
            let r = RobotArgs {
                robot: 3,
                run: RunFlags {
                    lifeline: !sample,
                    key_file: None,
                    key_stdin: true,
                    zenoh: ZenohArgs::default(),
                    ..flags()
                },
                policy: "policies/x.onnx".to_string(),
                sampling: SamplingFlags {
                    sample,
                    epsilon: 0.2,
                },
                td_cache: sample.then(|| PathBuf::from("run/td")),
                drill_late_bye: sample,
            };
            match parse("robot", r.to_args()) {
                Both::Robot(back) => assert_eq!(back, r),
                other => panic!("{other:?}"),
            }
        }
    }
}
