//! Helpers shared by the whole-system tests: the real `mrta` binary, bounded waits, result
//! files, process checks (`mod.rs`); ONNX policy builders (`policy.rs`). Each test target uses
//! part of them.

#![allow(dead_code, unused_imports)]

pub mod policy;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use mrta_common::result::{Decision, RunResult};
use mrta_launch::swarm::{free_port, SwarmOptions};

pub const MRTA: &str = env!("CARGO_BIN_EXE_mrta");
/// Bound of one `mrta run` in these tests.
pub const RUN_LIMIT: Duration = Duration::from_secs(180);

/// Waits for a child at most `limit`; kills it (and so, through their lifelines, its own
/// children) if it takes longer.
pub fn wait_bounded(child: Child, limit: Duration, what: &str) -> Output {
    let pid = child.id().to_string();
    wait_or_kill(child, limit, what, &pid)
}

/// [`wait_bounded`] for a child started in a process group of its own
/// (`CommandExt::process_group(0)`): on timeout the whole group is killed, so a program that
/// starts helpers (a browser) leaves none behind.
pub fn wait_bounded_group(child: Child, limit: Duration, what: &str) -> Output {
    let group = format!("-{}", child.id());
    wait_or_kill(child, limit, what, &group)
}

fn wait_or_kill(child: Child, limit: Duration, what: &str, kill_target: &str) -> Output {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.expect("wait for the child"),
        Err(_) => {
            let _ = Command::new("kill")
                .args(["-9", "--", kill_target])
                .status();
            panic!("{what} did not finish within {limit:?}");
        }
    }
}

pub fn mrta_run(args: &[&str]) -> Child {
    mrta(std::iter::once("run").chain(args.iter().copied()))
}

/// `mrta ARGS..` started with no standard input and its output piped.
pub fn mrta<S: AsRef<std::ffi::OsStr>>(args: impl IntoIterator<Item = S>) -> Child {
    spawn(args, Stdio::piped(), Stdio::piped())
}

/// The binary with `args`, no standard input, and these outputs.
fn spawn<S: AsRef<std::ffi::OsStr>>(
    args: impl IntoIterator<Item = S>,
    stdout: Stdio,
    stderr: Stdio,
) -> Child {
    Command::new(MRTA)
        .args(args)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .expect("mrta starts")
}

/// [`mrta`] with its standard error written to `log` (and its output dropped): for the
/// processes a test starts and does not read, whose piped output would fill and block them.
/// [`logs`] reads the files back for a failure message.
pub fn mrta_logged<S: AsRef<std::ffi::OsStr>>(
    args: impl IntoIterator<Item = S>,
    log: &std::path::Path,
) -> Child {
    let file = std::fs::File::create(log).expect("a log file for the child");
    spawn(args, Stdio::null(), Stdio::from(file))
}

/// The last 4 KiB of each log file, named, for a failure message.
pub fn logs(paths: &[std::path::PathBuf]) -> String {
    let mut out = String::new();
    for p in paths {
        let text = std::fs::read(p).unwrap_or_default();
        let tail = &text[text.len().saturating_sub(4096)..];
        out.push_str(&format!(
            "--- {}:\n{}\n",
            p.display(),
            String::from_utf8_lossy(tail)
        ));
    }
    out
}

/// [`mrta`] waited for at most `RUN_LIMIT` (killed after that, failing the test).
pub fn mrta_bounded(args: &[&str]) -> Output {
    wait_bounded(mrta(args), RUN_LIMIT, &format!("mrta {}", args.join(" ")))
}

pub fn ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

pub fn read_result(path: &Path) -> RunResult {
    let text = std::fs::read_to_string(path).expect("result file");
    serde_json::from_str(&text).expect("result file parses")
}

/// Entry for entry, every f64 bit for bit.
pub fn assert_same_log(swarm: &[Decision], local: &[Decision], what: &str) {
    assert!(!local.is_empty(), "{what}: an empty log proves nothing");
    assert_eq!(swarm.len(), local.len(), "{what}: decision count");
    for (n, (a, b)) in swarm.iter().zip(local).enumerate() {
        assert_eq!(a, b, "{what}: decision {n}");
        assert_eq!(
            a.time.to_bits(),
            b.time.to_bits(),
            "{what}: decision {n} time"
        );
    }
}

/// Pids of live processes whose command line mentions `needle`.
pub fn processes_with(needle: &str) -> Vec<u32> {
    let mut pids = Vec::new();
    for entry in std::fs::read_dir("/proc").expect("/proc").flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        if String::from_utf8_lossy(&cmdline).contains(needle) && pid != std::process::id() {
            pids.push(pid);
        }
    }
    pids
}

pub fn unique_run_id(tag: &str) -> String {
    format!(
        "test-{tag}-{}-{}",
        std::process::id(),
        free_port().expect("port")
    )
}

pub fn options(run_id: &str, port: u16) -> SwarmOptions {
    SwarmOptions {
        program: Some(MRTA.into()),
        run_id: Some(run_id.to_string()),
        endpoint: Some(format!("tcp/127.0.0.1:{port}")),
        timeout: 20.0,
        startup_timeout: 60.0,
        ..SwarmOptions::default()
    }
}
/// The shipped expert-incentive file (alpha 550 s: the bigcam preset's).
pub const EXPERT_ONNX: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../policies/expert-incentive-bigcam.onnx"
);

/// Runs `mrta run --engine ENGINE --out DIR/ENGINE-TAG.json --quiet ARGS..` to success; the
/// result file's path.
pub fn run_to_file(dir: &Path, engine: &str, tag: &str, args: &[&str]) -> PathBuf {
    let out = dir.join(format!("{engine}-{tag}.json"));
    let mut all = vec![
        "--engine",
        engine,
        "--out",
        out.to_str().expect("utf-8"),
        "--quiet",
    ];
    all.extend_from_slice(args);
    let what = format!("{engine} run {tag}");
    ok(&wait_bounded(mrta_run(&all), RUN_LIMIT, &what), &what);
    out
}

/// The swarm's and the local engine's result files of the same arguments: equal decision logs
/// bit for bit, and equal files (fallbacks, policy names and all) but for the engine's name.
pub fn swarm_equals_local(dir: &Path, tag: &str, args: &[&str]) -> RunResult {
    let swarm = run_to_file(dir, "swarm", tag, args);
    let local = run_to_file(dir, "local", tag, args);
    let (a, b) = (read_result(&swarm), read_result(&local));
    assert_same_log(&a.decisions, &b.decisions, tag);
    let text_a = std::fs::read_to_string(&swarm).expect("swarm result");
    let text_b = std::fs::read_to_string(&local).expect("local result");
    assert_eq!(
        text_a.replace("\"engine\": \"swarm\"", "\"engine\": \"local\""),
        text_b,
        "{tag}: the result files differ beyond the engine's name"
    );
    b
}

/// `mrta policy write ARGS..` to success.
pub fn policy_write(args: &[&str]) {
    let out = wait_bounded(
        Command::new(MRTA)
            .args(["policy", "write"])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("mrta starts"),
        RUN_LIMIT,
        "mrta policy write",
    );
    ok(&out, "mrta policy write");
}

/// A bigcam 50x6 preset scenario drawn with `seed` (which also seeds the robots).
pub fn bigcam_50x6(seed: &str) -> Vec<&str> {
    vec![
        "--preset", "bigcam", "--tasks", "50", "--robots", "6", "--seed", seed,
    ]
}

/// Children killed (SIGKILL) and reaped when dropped: when the test ends, also on failure.
pub struct Reap(pub Vec<Child>);

impl Drop for Reap {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
