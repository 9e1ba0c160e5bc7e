//! The `mrta` command as a user runs it: determinism of files, refusals of bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn mrta(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mrta"))
        .args(args)
        .output()
        .expect("mrta runs")
}

fn path(dir: &Path, name: &str) -> PathBuf {
    dir.join(name)
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "mrta failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_same_seed_gives_byte_identical_scenario_and_result_files() {
    let dir = tempfile::tempdir().expect("temp dir");
    for preset in ["bigcam", "capamtd"] {
        let (a, b) = (path(dir.path(), "a.json"), path(dir.path(), "b.json"));
        for p in [&a, &b] {
            ok(&mrta(&[
                "generate",
                "--preset",
                preset,
                "--tasks",
                "50",
                "--robots",
                "6",
                "--seed",
                "7",
                "--out",
                s(p),
            ]));
        }
        let sa = std::fs::read(&a).expect("a");
        assert_eq!(sa, std::fs::read(&b).expect("b"), "{preset} scenario");
        for policy in ["expert", "feas-rnd"] {
            let (ra, rb) = (path(dir.path(), "ra.json"), path(dir.path(), "rb.json"));
            for r in [&ra, &rb] {
                ok(&mrta(&[
                    "run",
                    "--scenario",
                    s(&a),
                    "--policy",
                    policy,
                    "--engine",
                    "local",
                    "--seed",
                    "3",
                    "--out",
                    s(r),
                    "--quiet",
                ]));
            }
            let text = std::fs::read(&ra).expect("ra");
            assert_eq!(
                text,
                std::fs::read(&rb).expect("rb"),
                "{preset} {policy} result"
            );
            let v: serde_json::Value = serde_json::from_slice(&text).expect("result is JSON");
            assert_eq!(v["format"], "mrta-ct-result/1");
            assert_eq!(v["tasks_total"], 50);
            assert!(v["decisions"].as_array().is_some_and(|d| !d.is_empty()));
        }
        // Another seed draws another scenario.
        ok(&mrta(&[
            "generate",
            "--preset",
            preset,
            "--seed",
            "8",
            "--out",
            s(&b),
        ]));
        assert_ne!(sa, std::fs::read(&b).expect("b"));
    }
}

#[test]
fn run_without_flags_runs_the_default_scenario() {
    let out = mrta(&[]);
    ok(&out);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("tasks done"), "{text}");
    assert!(text.contains("50 tasks x 6 robots"), "{text}");
}

#[test]
fn a_preset_run_and_a_comm_range_override() {
    let dir = tempfile::tempdir().expect("temp dir");
    let r = path(dir.path(), "r.json");
    ok(&mrta(&[
        "run",
        "--preset",
        "capamtd",
        "--tasks",
        "30",
        "--robots",
        "4",
        "--seed",
        "3",
        "--comm-range",
        "none",
        "--out",
        s(&r),
    ]));
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&r).expect("result")).expect("json");
    assert_eq!(v["produced_by"]["comm_range"], serde_json::Value::Null);
    assert_eq!(v["tasks_total"], 30);
    let out = mrta(&["run", "--comm-range", "far", "--out", s(&r)]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--comm-range"));
}

#[test]
fn mrta_run_runs_the_lookahead_on_the_local_engine_only() {
    let dir = tempfile::tempdir().expect("temp dir");
    let done = |policy: &str| -> u64 {
        let r = path(dir.path(), &format!("{}.json", policy.replace(':', "-")));
        let args = ["run", "--engine", "local", "--tasks", "30", "--robots", "4"];
        ok(&mrta(
            &[
                &args[..],
                &["--seed", "2", "--policy", policy, "--out", s(&r)],
            ]
            .concat(),
        ));
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&r).expect("result")).expect("json");
        assert_eq!(v["tasks_total"], 30);
        v["tasks_done"].as_u64().expect("tasks done")
    };
    let expert = done("expert");
    assert!(done("lookahead") >= expert);
    assert!(done("lookahead:0") >= expert);
    assert!(done("lookahead-busy:2") >= expert);
    let busy = std::fs::read(path(dir.path(), "lookahead-busy-2.json")).expect("result");
    let busy: serde_json::Value = serde_json::from_slice(&busy).expect("json");
    assert_eq!(
        busy["produced_by"]["policies"][0], "lookahead-busy",
        "{busy}"
    );
    let r = path(dir.path(), "swarm.json");
    let out = mrta(&[
        "run",
        "--engine",
        "swarm",
        "--policy",
        "lookahead",
        "--out",
        s(&r),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--engine local only"), "{err}");
    assert!(!r.exists());
}

const GOOD: &str = r#"{
  "format": "mrta-ct/1",
  "depot": [0.42, 0.17],
  "tasks": [ { "x": 0.9, "y": 0.3, "demand": 4, "deadline": 312.5 },
             { "x": 0.1, "y": 0.2, "demand": 2, "deadline": 400.0 } ],
  "robots": { "count": 2, "speed": 0.01, "max_range": 4.0, "capacity": 6 },
  "comm_range": null
}"#;

#[test]
fn bad_scenario_files_are_refused_naming_the_field_and_leave_no_result() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cases: [(&str, &str, &str, &str); 7] = [
        (
            "non-finite coordinate",
            "\"x\": 0.1",
            "\"x\": 1e999",
            "tasks[1].x",
        ),
        (
            "demand 0",
            "\"demand\": 4",
            "\"demand\": 0",
            "tasks[0].demand",
        ),
        (
            "zero robots",
            "\"count\": 2",
            "\"count\": 0",
            "robots.count",
        ),
        ("unknown format tag", "mrta-ct/1", "mrta-ct/7", "format"),
        ("missing field", ", \"deadline\": 400.0", "", "deadline"),
        (
            "negative speed",
            "\"speed\": 0.01",
            "\"speed\": -0.01",
            "robots.speed",
        ),
        ("not JSON", "{", "{{", "scenario"),
    ];
    let good = path(dir.path(), "good.json");
    std::fs::write(&good, GOOD).expect("write");
    let r = path(dir.path(), "r.json");
    ok(&mrta(&[
        "run",
        "--scenario",
        s(&good),
        "--out",
        s(&r),
        "--quiet",
    ]));
    std::fs::remove_file(&r).expect("remove");
    for (what, from, to, field) in cases {
        let text = GOOD.replacen(from, to, 1);
        assert_ne!(text, GOOD, "{what}: the case edits the file");
        let bad = path(dir.path(), "bad.json");
        std::fs::write(&bad, &text).expect("write");
        let out = mrta(&["run", "--scenario", s(&bad), "--out", s(&r)]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: refused");
        assert!(err.contains(field), "{what}: message names {field}: {err}");
        assert!(
            err.contains("bad.json"),
            "{what}: message names the file: {err}"
        );
        assert!(!r.exists(), "{what}: no result file left behind");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .expect("list")
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
            .collect();
        assert!(leftovers.is_empty(), "{what}: no temporary file left");
    }
    let out = mrta(&[
        "run",
        "--scenario",
        s(&good),
        "--policy",
        "oracle",
        "--out",
        s(&r),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--policy"));
    assert!(!r.exists());
}

// ---- Input bounds (issue 17): refused at once, naming the field, leaving no output ----

mod support;

use std::process::Stdio;
use std::time::{Duration, Instant};

/// A refusal must come at once; a run that hangs (reading a FIFO, /dev/zero) is killed here.
const REFUSAL_LIMIT: Duration = Duration::from_secs(20);
/// What "at once" means on a loaded CI machine (the issue asks for a second; measured: tens
/// of milliseconds).
const PROMPT: Duration = Duration::from_secs(5);

/// `mrta ARGS..` with the wait bounded; the output and how long it took.
fn mrta_bounded(args: &[&str]) -> (Output, Duration) {
    let start = Instant::now();
    let child = Command::new(support::MRTA)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("mrta starts");
    let out = support::wait_bounded(child, REFUSAL_LIMIT, &format!("mrta {}", args.join(" ")));
    (out, start.elapsed())
}

/// `mrta ARGS..` is refused promptly with exit code `code`, a message that contains every one
/// of `names`, and `no_file` does not exist afterwards.
fn refused(args: &[&str], code: i32, names: &[&str], no_file: &Path) -> String {
    let (out, took) = mrta_bounded(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let what = args.join(" ");
    assert_eq!(out.status.code(), Some(code), "{what}: exit code; {err}");
    for n in names {
        assert!(err.contains(n), "{what}: the message names {n:?}: {err}");
    }
    assert!(!no_file.exists(), "{what}: no output file");
    assert!(took < PROMPT, "{what}: refused after {took:?}");
    err
}

fn no_temporary_files(dir: &Path) {
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .expect("list")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("tmp"))
        .collect();
    assert!(
        leftovers.is_empty(),
        "no temporary file left: {leftovers:?}"
    );
}

#[test]
fn scenarios_beyond_the_bounds_are_refused_at_once_naming_the_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let r = path(dir.path(), "r.json");
    let cases: [(&str, &str, &str); 9] = [
        (
            "\"count\": 2",
            "\"count\": 10001",
            "robots.count: must be <= 10000, got 10001",
        ),
        (
            "\"count\": 2",
            "\"count\": 100000000",
            "robots.count: must be <= 10000",
        ),
        (
            "\"x\": 0.9",
            "\"x\": 1000001",
            "tasks[0].x: must be within [-1e6, 1e6] km",
        ),
        (
            "[0.42, 0.17]",
            "[-1e7, 0.17]",
            "depot[0]: must be within [-1e6, 1e6] km",
        ),
        (
            "\"speed\": 0.01",
            "\"speed\": 1e300",
            "robots.speed: must be <= 1000 km/s, got 1e300",
        ),
        (
            "\"max_range\": 4.0",
            "\"max_range\": 2e6",
            "robots.max_range: must be <= 1e6 km",
        ),
        (
            "\"comm_range\": null",
            "\"comm_range\": 2e6",
            "comm_range: must be <= 1e6 km",
        ),
        (
            "\"deadline\": 400.0",
            "\"deadline\": 2e9",
            "tasks[1].deadline: must be <= 1e9 s",
        ),
        ("\"demand\": 4", "\"demand\": 4294967296", "tasks[0].demand"),
    ];
    for (from, to, want) in cases {
        let text = GOOD.replacen(from, to, 1);
        assert_ne!(text, GOOD, "{to}: the case edits the file");
        let bad = path(dir.path(), "bad.json");
        std::fs::write(&bad, &text).expect("write");
        for engine in ["local", "swarm"] {
            refused(
                &[
                    "run",
                    "--scenario",
                    s(&bad),
                    "--out",
                    s(&r),
                    "--engine",
                    engine,
                ],
                1,
                &[want, "bad.json"],
                &r,
            );
        }
    }
    // More than 100000 tasks.
    let task = r#"{ "x": 0.5, "y": 0.5, "demand": 1, "deadline": 100 }"#;
    let many = GOOD.replacen(
        r#"{ "x": 0.9, "y": 0.3, "demand": 4, "deadline": 312.5 },"#,
        &format!("{task},").repeat(100_000),
        1,
    );
    let bad = path(dir.path(), "many.json");
    std::fs::write(&bad, many).expect("write");
    refused(
        &[
            "run",
            "--scenario",
            s(&bad),
            "--out",
            s(&r),
            "--engine",
            "local",
        ],
        1,
        &[
            "many.json",
            "tasks: must hold at most 100000 tasks, got 100001",
        ],
        &r,
    );
    // The command-line override of the range is bounded too.
    refused(
        &[
            "run",
            "--comm-range",
            "2e6",
            "--out",
            s(&r),
            "--engine",
            "local",
        ],
        2,
        &["--comm-range"],
        &r,
    );
    no_temporary_files(dir.path());
}

#[test]
fn counts_beyond_the_bounds_are_refused_on_the_command_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = path(dir.path(), "s.json");
    for (flag, value) in [
        ("--robots", "10001"),
        ("--robots", "100000000"),
        ("--robots", "0"),
        ("--tasks", "100001"),
        ("--tasks", "100000000000"),
    ] {
        refused(
            &["generate", flag, value, "--out", s(&out)],
            2,
            &[flag, value],
            &out,
        );
        refused(
            &["run", flag, value, "--engine", "local", "--out", s(&out)],
            2,
            &[flag, value],
            &out,
        );
    }
    // At the bounds: a scenario is drawn (running it is another matter: see docs/spec-notes.md).
    let (o, _) = mrta_bounded(&[
        "generate",
        "--tasks",
        "100000",
        "--robots",
        "10000",
        "--out",
        s(&out),
    ]);
    ok(&o);
    let text = std::fs::read_to_string(&out).expect("scenario");
    let scenario = mrta_common::Scenario::from_json(&text).expect("valid at the bounds");
    assert_eq!(
        (scenario.tasks.len(), scenario.robots.count),
        (100_000, 10_000)
    );
}

#[test]
fn special_and_oversized_files_are_refused_before_reading() {
    let dir = tempfile::tempdir().expect("temp dir");
    let r = path(dir.path(), "r.json");
    let good = path(dir.path(), "good.json");
    std::fs::write(&good, GOOD).expect("write");
    let link = |name: &str, to: &Path| {
        let p = path(dir.path(), name);
        std::os::unix::fs::symlink(to, &p).expect("symlink");
        p
    };
    let zero = Path::new("/dev/zero");
    let fifo = path(dir.path(), "fifo");
    let made = Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|st| st.success());
    assert!(made, "mkfifo");
    let zero_onnx = link("zero.onnx", zero);
    let zero_json = link("zero-config.json", zero);
    let fifo_onnx = link("fifo.onnx", &fifo);
    let fifo_json = link("fifo-config.json", &fifo);
    let sparse = |name: &str, len: u64| {
        let p = path(dir.path(), name);
        std::fs::File::create(&p)
            .and_then(|f| f.set_len(len))
            .expect("sparse file");
        p
    };
    let big_scenario = sparse("big.json", (64 << 20) + 1);
    let big_onnx = sparse("big.onnx", (512 << 20) + 1);
    let big_config = sparse("big-config.json", (1 << 20) + 1);
    let zenoh_fifo = link("z.json5", &fifo);
    let local = ["--engine", "local", "--out", s(&r)];
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["--scenario", "/dev/zero"],
            vec!["scenario file /dev/zero is not a regular file (a character device)"],
        ),
        (
            vec!["--scenario", s(&fifo)],
            vec!["scenario file", "is not a regular file (a FIFO)"],
        ),
        (
            vec!["--scenario", s(&big_scenario)],
            vec!["big.json", "over the cap of 67108864 bytes (64 MiB)"],
        ),
        (
            vec!["--policy", s(&zero_onnx)],
            vec![
                "--policy",
                "zero.onnx",
                "not a regular file (a character device)",
            ],
        ),
        (
            vec!["--policy", s(&fifo_onnx)],
            vec!["--policy", "fifo.onnx", "not a regular file (a FIFO)"],
        ),
        (
            vec!["--policy", s(&big_onnx)],
            vec![
                "--policy",
                "big.onnx",
                "over the cap of 536870912 bytes (512 MiB)",
            ],
        ),
        (
            vec!["--policy", s(&zero_json)],
            vec![
                "--policy",
                "zero-config.json",
                "not a regular file (a character device)",
            ],
        ),
        (
            vec!["--policy", s(&fifo_json)],
            vec![
                "--policy",
                "fifo-config.json",
                "not a regular file (a FIFO)",
            ],
        ),
        (
            vec!["--policy", s(&big_config)],
            vec![
                "--policy",
                "big-config.json",
                "over the cap of 1048576 bytes (1 MiB)",
            ],
        ),
    ];
    for (args, names) in &cases {
        let mut all = vec!["run"];
        all.extend(args);
        if !args.contains(&"--scenario") {
            all.extend(["--scenario", s(&good)]);
        }
        all.extend(local);
        refused(&all, 1, names, &r);
    }
    // The zenoh config is checked before any child process starts.
    for z in [zero, zenoh_fifo.as_path()] {
        refused(
            &[
                "run",
                "--scenario",
                s(&good),
                "--engine",
                "swarm",
                "--zenoh-config",
                s(z),
                "--out",
                s(&r),
            ],
            1,
            &["--zenoh-config", "is not a regular file"],
            &r,
        );
    }
    // `mrta policy inspect` reads through the same check.
    refused(
        &["policy", "inspect", s(&zero_onnx)],
        1,
        &["zero.onnx", "not a regular file"],
        &r,
    );
    no_temporary_files(dir.path());
}

/// The extremes every bound allows (speed 1000 km/s, coordinates and range 1e6 km, deadlines
/// 1e9 s, demand and capacity u32::MAX) run to the end on the local engine, with every kind
/// of policy, without a panic or an overflow (this binary is a debug build: overflow checks
/// are on).
#[test]
fn scenarios_at_the_bounds_run_to_the_end() {
    let dir = tempfile::tempdir().expect("temp dir");
    let max = u32::MAX;
    let extreme = format!(
        r#"{{
  "format": "mrta-ct/1",
  "depot": [1e6, 1e6],
  "tasks": [
    {{ "x": 1e6, "y": 1e6, "demand": {max}, "deadline": 1e9 }},
    {{ "x": 6e5, "y": 1e6, "demand": {max}, "deadline": 1e9 }},
    {{ "x": 5e5, "y": 1e6, "demand": 7, "deadline": 1e9 }},
    {{ "x": -1e6, "y": -1e6, "demand": 1, "deadline": 1e9 }},
    {{ "x": 1e6, "y": 999999.999999999, "demand": {max}, "deadline": 0 }},
    {{ "x": 1e6, "y": 0, "demand": {max}, "deadline": 5e8 }}
  ],
  "robots": {{ "count": 3, "speed": 1000, "max_range": 1e6, "capacity": {max} }},
  "comm_range": 1e6
}}"#
    );
    // Capacity 1 and a range of 0: many trips, and a radio that reaches only the same spot.
    let small = extreme
        .replace(&format!("\"capacity\": {max}"), "\"capacity\": 1")
        .replace(&format!("\"demand\": {max}"), "\"demand\": 3")
        .replace("\"comm_range\": 1e6", "\"comm_range\": 0");
    let tiny = GOOD
        .replace("\"speed\": 0.01", "\"speed\": 5e-324")
        .replace("\"max_range\": 4.0", "\"max_range\": 5e-324");
    for (name, text) in [("extreme", &extreme), ("small", &small), ("tiny", &tiny)] {
        let scenario = path(dir.path(), &format!("{name}.json"));
        std::fs::write(&scenario, text).expect("write");
        for policy in [
            "expert",
            "feas-rnd",
            support::EXPERT_ONNX,
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../policies/bigcam-ppo-50x6.onnx"
            ),
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../policies/capam-ppo-50x6.onnx"
            ),
        ] {
            let r = path(dir.path(), "r.json");
            let (out, _) = mrta_bounded(&[
                "run",
                "--scenario",
                s(&scenario),
                "--policy",
                policy,
                "--engine",
                "local",
                "--out",
                s(&r),
                "--quiet",
            ]);
            ok(&out);
            let result = support::read_result(&r);
            assert_eq!(result.tasks_total, if name == "tiny" { 2 } else { 6 });
            assert!(!result.decisions.is_empty(), "{name} {policy}");
            assert!(
                result.decisions.iter().all(|d| d.time.is_finite()),
                "{name} {policy}"
            );
            if name != "tiny" {
                assert!(!result.tasks[3].done, "{name} {policy}: out of range");
                if policy == "expert" {
                    // The heaviest edge: the task on the depot, served at t = 0.
                    assert_eq!(result.tasks[0].done_at, Some(0.0), "{name}");
                }
            }
            std::fs::remove_file(&r).expect("remove");
        }
    }
}

/// `mrta generate --online SHARE --fleet MIX` (SPEC 7.1, 7.2): seeded like the rest, the
/// preset's draw unchanged beneath, and a bad value refused naming the bad part.
#[test]
fn generate_draws_mixed_fleets_and_online_tasks() {
    let dir = tempfile::tempdir().expect("temp dir");
    let args = [
        "generate",
        "--preset",
        "capamtd",
        "--tasks",
        "20",
        "--seed",
        "3",
        "--online",
        "0.5",
        "--fleet",
        "2:speed=0.02,capacity=3; 3",
    ];
    let a = mrta(&args);
    ok(&a);
    let b = mrta(&args);
    assert_eq!(a.stdout, b.stdout, "one seed, one file");
    let text = String::from_utf8_lossy(&a.stdout);
    let sc = mrta_common::Scenario::from_json(&text).expect("valid");
    assert_eq!(sc.robots.count, 5, "the mix defines the count");
    assert_eq!(sc.robots.overrides.len(), 2);
    assert_eq!(sc.robots.values()[1].capacity, 3);
    assert_eq!(sc.robots.values()[2].capacity, 5, "the preset's");
    assert_eq!(sc.tasks.iter().filter(|t| t.release > 0.0).count(), 10);
    let plain = mrta(&[
        "generate", "--preset", "capamtd", "--tasks", "20", "--robots", "5", "--seed", "3",
    ]);
    ok(&plain);
    let p =
        mrta_common::Scenario::from_json(&String::from_utf8_lossy(&plain.stdout)).expect("valid");
    for (x, y) in sc.tasks.iter().zip(&p.tasks) {
        assert_eq!(
            (x.x, x.y, x.demand, x.deadline),
            (y.x, y.y, y.demand, y.deadline)
        );
    }
    // Runs on the local engine.
    let file = path(dir.path(), "s.json");
    std::fs::write(&file, text.as_bytes()).expect("write");
    ok(&mrta(&[
        "run",
        "--scenario",
        s(&file),
        "--engine",
        "local",
        "--quiet",
    ]));

    let out = path(dir.path(), "never.json");
    refused(
        &["generate", "--fleet", "2:speed=0.02;x", "--out", s(&out)],
        2,
        &["--fleet", "group 2"],
        &out,
    );
    refused(
        &["generate", "--fleet", "2:capacity=0", "--out", s(&out)],
        2,
        &["group 1", "capacity: must be >= 1"],
        &out,
    );
    refused(
        &[
            "generate",
            "--robots",
            "4",
            "--fleet",
            "2;3",
            "--out",
            s(&out),
        ],
        1,
        &["--fleet \"2;3\" has 5 robots, --robots says 4"],
        &out,
    );
    refused(
        &["generate", "--online", "1.5", "--out", s(&out)],
        2,
        &["--online", "from 0 to 1"],
        &out,
    );

    // The robots' copy: the online tasks withheld, and refused by everything but a robot-node.
    let copy = path(dir.path(), "robots.json");
    ok(&mrta(&[
        "robots-copy",
        "--scenario",
        s(&file),
        "--out",
        s(&copy),
    ]));
    let c = mrta_common::files::read_robots_scenario(&copy).expect("valid");
    assert_eq!(c.tasks.len(), 10);
    assert!(c.tasks.iter().all(|t| t.release == 0.0));
    assert_eq!(c.withheld.as_ref().map(|w| w.ids.len()), Some(10));
    assert_eq!(c.alpha(), sc.alpha());
    let result = path(dir.path(), "never-result.json");
    let key = path(dir.path(), "key");
    ok(&mrta(&["key", "--out", s(&key)]));
    let world = [
        "--run-id",
        "copy",
        "--key-file",
        s(&key),
        "--zenoh-config",
        "/nonexistent",
    ];
    for (command, more) in [("run", &[][..]), ("world-sim", &world[..])] {
        let args: Vec<&str> = [command, "--scenario", s(&copy), "--out", s(&result)]
            .into_iter()
            .chain(more.iter().copied())
            .collect();
        refused(&args, 1, &["is a robots' copy", "robots.json"], &result);
    }
}

/// SPEC 7.3 on the command line: a scenario with failures (one by time, one never reached)
/// runs on the local engine, which lists them in the result file, and on the swarm engine,
/// whose result file is the same but for the engine's name.
#[test]
fn failures_run_on_both_engines_and_are_listed_in_the_result() {
    let dir = tempfile::tempdir().expect("temp dir");
    let plain = mrta(&["generate", "--tasks", "20", "--robots", "4", "--seed", "2"]);
    ok(&plain);
    let mut sc =
        mrta_common::Scenario::from_json(&String::from_utf8_lossy(&plain.stdout)).expect("valid");
    sc.failures = vec![
        mrta_common::scenario::FailureSpec {
            robot: 1,
            time: Some(100.0),
            event: None,
        },
        mrta_common::scenario::FailureSpec {
            robot: 3,
            time: None,
            event: Some(1_000_000),
        },
    ];
    let file = path(dir.path(), "s.json");
    std::fs::write(&file, sc.to_json()).expect("write");
    let out = path(dir.path(), "r.json");
    ok(&mrta(&[
        "run",
        "--scenario",
        s(&file),
        "--engine",
        "local",
        "--out",
        s(&out),
        "--quiet",
    ]));
    let r: mrta_common::result::RunResult =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("read")).expect("result");
    assert_eq!(r.failures.len(), 2);
    let (first, never) = (&r.failures[0], &r.failures[1]);
    assert_eq!((first.robot, first.time), (1, Some(100.0)));
    assert!(r.decisions[first.event as usize..]
        .iter()
        .all(|d| d.robot != 1 && d.time >= 100.0));
    assert!(r.decisions[..first.event as usize]
        .iter()
        .all(|d| d.time < 100.0));
    assert_eq!((never.robot, never.time, never.event), (3, None, r.events));

    let swarm_out = path(dir.path(), "swarm.json");
    ok(&mrta(&[
        "run",
        "--scenario",
        s(&file),
        "--engine",
        "swarm",
        "--out",
        s(&swarm_out),
        "--quiet",
    ]));
    let local = std::fs::read_to_string(&out).expect("local result");
    let swarm = std::fs::read_to_string(&swarm_out).expect("swarm result");
    assert_eq!(
        swarm.replace("\"engine\": \"swarm\"", "\"engine\": \"local\""),
        local
    );
}

/// `mrta analyze topology`: the operator of a scenario as `mrta-td/1` JSON, the same numbers
/// as the library computes; bad parameters are refused and leave no file.
#[test]
fn analyze_topology_writes_the_operator_of_every_task() {
    use mrta_common::topology::{normalise, TaskFacts, TdParams, TopoGraph};
    let dir = tempfile::tempdir().expect("tempdir");
    let scenario = dir.path().join("s.json");
    let out = dir.path().join("td.json");
    let (s, o) = (
        scenario.to_str().expect("utf-8"),
        out.to_str().expect("utf-8"),
    );
    support::ok(
        &support::mrta_bounded(&[
            "generate", "--preset", "capamtd", "--tasks", "60", "--seed", "3", "--out", s,
        ]),
        "generate",
    );
    support::ok(
        &support::mrta_bounded(&[
            "analyze",
            "topology",
            "--scenario",
            s,
            "--hops",
            "1",
            "--out",
            o,
        ]),
        "analyze topology",
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("written")).expect("JSON");
    assert_eq!(doc["format"], "mrta-td/1");
    assert_eq!(doc["radius"], 0.3);
    assert_eq!(doc["hops"], 1);
    let sc = mrta_common::files::read_scenario(&scenario).expect("scenario");
    let g = TopoGraph::compute(
        &normalise(&TaskFacts::of_tasks(&sc.tasks)),
        TdParams::new(0.3, 1).expect("valid"),
    );
    let diagrams = doc["diagrams"].as_array().expect("diagrams");
    let graph = doc["task_graph"].as_array().expect("task_graph");
    assert_eq!((diagrams.len(), graph.len()), (60, 60));
    for i in 0..60 {
        let d = diagrams[i].as_array().expect("a diagram");
        assert_eq!(d.len(), g.diagrams[i].len());
        for (p, q) in d.iter().zip(&g.diagrams[i]) {
            assert_eq!(p[0].as_f64(), Some(q[0]));
            assert_eq!(p[1].as_f64(), Some(q[1]));
        }
        let row = graph[i].as_array().expect("a row");
        assert_eq!(row.len(), 60);
        for (j, v) in row.iter().enumerate() {
            assert_eq!(v.as_f64(), Some(g.weight(i, j)), "task_graph[{i}][{j}]");
        }
    }
    assert!(g.entries() > 0);
    let bad = dir.path().join("bad.json");
    let refused = support::mrta_bounded(&[
        "analyze",
        "topology",
        "--scenario",
        s,
        "--radius=-1",
        "--out",
        bad.to_str().expect("utf-8"),
    ]);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("radius must be a finite number > 0"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    assert!(!bad.exists(), "no file after a refusal");
}

#[test]
fn solve_writes_a_plan_that_replays_to_its_claim_and_refuses_bad_input() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario = path(dir.path(), "s.json");
    let plan_path = path(dir.path(), "plan.json");
    ok(&mrta(&[
        "generate",
        "--preset",
        "capamtd",
        "--tasks",
        "6",
        "--robots",
        "2",
        "--seed",
        "3",
        "--out",
        s(&scenario),
    ]));
    let out = mrta(&[
        "solve",
        "--scenario",
        s(&scenario),
        "--time-limit",
        "30",
        "--out",
        s(&plan_path),
    ]);
    ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("tasks done") && err.contains("expert"),
        "{err}"
    );
    let text = std::fs::read_to_string(&plan_path).expect("plan");
    let plan = mrta_exact::Plan::from_json(&text).expect("a plan file");
    // Exactly the issue's fields, in its order.
    let value: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(value.as_object().expect("object").len(), 6, "{text}");
    let at: Vec<usize> = [
        "format",
        "tasks_done",
        "optimal",
        "bound",
        "seconds",
        "routes",
    ]
    .iter()
    .map(|k| text.find(&format!("\"{k}\":")).expect("field"))
    .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{text}");
    assert!(text.contains("\"format\": \"mrta-ct-plan/1\""));
    let sc = mrta_common::files::read_scenario(&scenario).expect("scenario");
    let env = mrta_common::env::Env::new(&sc);
    let r = mrta_exact::replay(&env, &plan.routes).expect("the plan keeps the rules");
    assert_eq!(r.tasks_done, plan.tasks_done);
    assert!(plan.optimal && plan.bound == plan.tasks_done, "{text}");
    assert_eq!(plan.routes.len(), 2);
    // To standard output without --out; the summary goes to standard error.
    let out = mrta(&["solve", "--scenario", s(&scenario), "-q"]);
    ok(&out);
    let again =
        mrta_exact::Plan::from_json(&String::from_utf8_lossy(&out.stdout)).expect("stdout plan");
    assert_eq!(again.tasks_done, plan.tasks_done);
    assert!(!String::from_utf8_lossy(&out.stderr).contains("tasks done"));
    // Refusals name the input and leave no file.
    let none = path(dir.path(), "none.json");
    let missing = path(dir.path(), "missing.json");
    refused(
        &["solve", "--scenario", s(&missing), "--out", s(&none)],
        1,
        &["--scenario", "missing.json"],
        &none,
    );
    for bad in ["0", "-1", "nan", "1e9", "x"] {
        let limit = format!("--time-limit={bad}");
        refused(
            &[
                "solve",
                "--scenario",
                s(&scenario),
                &limit,
                "--out",
                s(&none),
            ],
            2,
            &["--time-limit"],
            &none,
        );
    }
    let big = path(dir.path(), "big.json");
    ok(&mrta(&[
        "generate",
        "--preset",
        "capamtd",
        "--tasks",
        "500",
        "--robots",
        "60",
        "--out",
        s(&big),
    ]));
    refused(
        &["solve", "--scenario", s(&big), "--out", s(&none)],
        1,
        &["big.json", "too large"],
        &none,
    );
    no_temporary_files(dir.path());
    let help = String::from_utf8_lossy(&mrta(&["solve", "--help"]).stdout).into_owned();
    for word in [
        "--scenario",
        "--time-limit",
        "--out",
        "mrta-ct-plan/1",
        "bound",
        "expert",
    ] {
        assert!(help.contains(word), "help names {word}: {help}");
    }
}
