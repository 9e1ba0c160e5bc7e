//! `mrta eval` as a user runs it: rows, summary, resume, refusals, failed episodes, reports,
//! and the t-tests against scipy (a fixture computed once by tests/eval_data/scipy_ttests.py).

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use mrta_launch::eval::{stats, COLUMNS};
use support::{mrta_bounded, MRTA};

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

fn text(out: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn ok(out: &Output) {
    assert!(out.status.success(), "mrta failed: {}", text(out));
}

fn policy(name: &str) -> String {
    format!("{}/../policies/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// results.csv as (header, rows of fields); this test's fields hold no quotes.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).expect("results.csv");
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("header")
        .split(',')
        .map(String::from)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("json")).expect("valid json")
}

const SMALL: [&str; 6] = ["eval", "--cells", "10x2,12x3", "--samples", "3", "-q"];

fn small_eval(out: &Path, methods: &str, extra: &[&str]) -> Output {
    let mut args: Vec<&str> = SMALL.to_vec();
    args.extend(["--engine", "local", "--methods", methods, "--out", s(out)]);
    args.extend(extra);
    mrta_bounded(&args)
}

#[test]
fn small_cells_give_every_row_paired_seeds_and_a_summary_equal_to_the_csv() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e");
    let onnx = policy("expert-incentive-bigcam.onnx");
    let methods = format!("expert,rnd=feas-rnd,{onnx}");
    ok(&small_eval(&out, &methods, &["--jobs", "2"]));
    let (header, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(header, COLUMNS);
    assert_eq!(
        &header[..10],
        [
            "cell",
            "scenario",
            "method",
            "completion_rate",
            "tasks_done",
            "tasks_total",
            "decisions",
            "decide_s_total",
            "decide_s_median",
            "episode_s"
        ]
    );
    // 2 cells x 3 scenarios x 3 methods, in plan order (cell, scenario, method).
    assert_eq!(rows.len(), 18);
    let labels = ["expert", "rnd", "expert-incentive-bigcam"];
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), COLUMNS.len(), "{r:?}");
        assert_eq!(r[0], if i < 9 { "10x2" } else { "12x3" });
        assert_eq!(r[1], (10_000_000 + (i % 9) / 3).to_string());
        assert_eq!(r[2], labels[i % 3]);
        assert_eq!(r[10], "", "no error");
        let done: f64 = r[4].parse().expect("tasks_done");
        let total: f64 = r[5].parse().expect("tasks_total");
        assert_eq!(total, if i < 9 { 10.0 } else { 12.0 });
        assert_eq!(r[3].parse::<f64>().expect("rate"), done / total);
        assert!(r[7].parse::<f64>().expect("decide_s_total") >= 0.0);
        assert!(r[9].parse::<f64>().expect("episode_s") > 0.0);
    }
    // A row is the episode `mrta run` gives for the same preset, size and seed.
    let r = dir.path().join("r.json");
    ok(&mrta_bounded(&[
        "run",
        "--preset",
        "bigcam",
        "--tasks",
        "12",
        "--robots",
        "3",
        "--seed",
        "10000002",
        "--policy",
        "feas-rnd",
        "--engine",
        "local",
        "--out",
        s(&r),
        "-q",
    ]));
    let run = json(&r);
    let row = rows
        .iter()
        .find(|r| r[0] == "12x3" && r[1] == "10000002" && r[2] == "rnd")
        .expect("row");
    assert_eq!(row[4], run["tasks_done"].to_string());
    assert_eq!(
        row[6],
        run["decisions"]
            .as_array()
            .expect("decisions")
            .len()
            .to_string()
    );
    // summary.json: each method's statistics are those of its CSV rows.
    let sum = json(&out.join("summary.json"));
    assert_eq!(sum["format"], "mrta-eval/1");
    let cells = sum["cells"].as_array().expect("cells");
    assert_eq!(cells.len(), 2);
    for c in cells {
        let cell = c["cell"].as_str().expect("cell");
        let of = |m: &str| -> Vec<f64> {
            rows.iter()
                .filter(|r| r[0] == cell && r[2] == m)
                .map(|r| r[3].parse().expect("rate"))
                .collect()
        };
        for m in labels {
            let v = of(m);
            let d = &c["methods"][m];
            assert_eq!(d["n"], 3);
            let mean = v.iter().sum::<f64>() / 3.0;
            let got = d["mean"].as_f64().expect("mean");
            assert!((got - mean).abs() < 1e-12, "{cell} {m}: {got} vs {mean}");
            let max = v.iter().copied().fold(f64::MIN, f64::max);
            assert_eq!(d["max"].as_f64(), Some(max));
        }
        // Every pair, tested on the paired scenarios.
        let tests = c["tests"].as_array().expect("tests");
        assert_eq!(tests.len(), 3);
        for t in tests {
            let (a, b) = (t["a"].as_str().expect("a"), t["b"].as_str().expect("b"));
            assert_eq!(t["n"], 3);
            let want = stats::paired(&of(a), &of(b));
            assert_eq!(t["t"].as_f64(), want.t, "{cell} {a} {b}");
            assert_eq!(t["p"].as_f64(), want.p, "{cell} {a} {b}");
            let w = stats::welch(&of(a), &of(b));
            assert_eq!(t["welch_p"].as_f64(), w.p, "{cell} {a} {b}");
        }
    }
    // The same command gives the same deterministic columns (whatever --jobs).
    let again = dir.path().join("f");
    ok(&small_eval(&again, &methods, &["--jobs", "1"]));
    let (_, rows2) = read_csv(&again.join("results.csv"));
    let det = |r: &Vec<String>| r[..7].to_vec();
    assert_eq!(
        rows.iter().map(det).collect::<Vec<_>>(),
        rows2.iter().map(det).collect::<Vec<_>>()
    );
}

#[test]
fn resume_runs_only_the_missing_rows_and_ends_as_an_uninterrupted_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let full = dir.path().join("full");
    ok(&small_eval(&full, "expert,feas-rnd", &[]));
    let full_text = std::fs::read_to_string(full.join("results.csv")).expect("csv");
    // An interrupted run: rows 3 and 8 missing, a row cut off mid-write at the end.
    let cut = dir.path().join("cut");
    std::fs::create_dir(&cut).expect("dir");
    let lines: Vec<&str> = full_text.lines().collect();
    let mut partial: String = lines
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 3 && *i != 8)
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    partial.push_str(&lines[3][..12]);
    std::fs::write(cut.join("results.csv"), &partial).expect("write");
    // Without --resume an existing results.csv is refused and left alone.
    let refused = small_eval(&cut, "expert,feas-rnd", &[]);
    assert!(!refused.status.success());
    assert!(text(&refused).contains("--resume"), "{}", text(&refused));
    let out = mrta_bounded(&[
        "eval",
        "--cells",
        "10x2,12x3",
        "--samples",
        "3",
        "--engine",
        "local",
        "--methods",
        "expert,feas-rnd",
        "--out",
        s(&cut),
        "--resume",
    ]);
    ok(&out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("12 episodes (10 kept, 2 run)"),
        "{}",
        text(&out)
    );
    let resumed = std::fs::read_to_string(cut.join("results.csv")).expect("csv");
    let rlines: Vec<&str> = resumed.lines().collect();
    assert_eq!(rlines.len(), lines.len());
    for (i, (a, b)) in lines.iter().zip(&rlines).enumerate() {
        if i == 3 || i == 8 {
            // Run again: the deterministic columns equal, the timings are new.
            let det = |l: &str| l.split(',').take(7).collect::<Vec<_>>().join(",");
            assert_eq!(det(a), det(b), "line {i}");
        } else {
            // Kept: the very same bytes, timings included.
            assert_eq!(a, b, "line {i}");
        }
    }
    // More samples later: the first three are kept, sample 3 is new.
    let more = mrta_bounded(&[
        "eval",
        "--cells",
        "10x2,12x3",
        "--samples",
        "4",
        "--engine",
        "local",
        "--methods",
        "expert,feas-rnd",
        "--out",
        s(&cut),
        "--resume",
    ]);
    ok(&more);
    assert!(
        String::from_utf8_lossy(&more.stdout).contains("16 episodes (12 kept, 4 run)"),
        "{}",
        text(&more)
    );
    // Another method list cannot resume this file.
    let other = mrta_bounded(&[
        "eval",
        "--cells",
        "10x2,12x3",
        "--samples",
        "4",
        "--engine",
        "local",
        "--methods",
        "expert",
        "--out",
        s(&cut),
        "--resume",
    ]);
    assert!(!other.status.success());
    assert!(
        text(&other).contains("not in this evaluation"),
        "{}",
        text(&other)
    );
}

#[test]
fn resume_refuses_a_method_whose_policy_file_changed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("p.onnx");
    std::fs::copy(policy("expert-incentive-bigcam.onnx"), &file).expect("copy");
    let out = dir.path().join("out");
    let with_p = format!("expert,p={}", s(&file));
    let eval = |methods: &str, samples: &str, resume: bool| {
        let mut args = vec![
            "eval",
            "--cells",
            "10x2",
            "--samples",
            samples,
            "--engine",
            "local",
            "--methods",
            methods,
            "--out",
            s(&out),
        ];
        if resume {
            args.push("--resume");
        }
        mrta_bounded(&args)
    };
    ok(&eval(&with_p, "1", false));
    let recorded = json(&out.join("methods.json"));
    assert_eq!(recorded["format"], "mrta-eval-methods/1");
    let sha = recorded["methods"][1]["files"][0]["sha256"]
        .as_str()
        .expect("sha256")
        .to_string();
    assert_eq!(sha.len(), 64);
    assert_eq!(recorded["methods"][0]["files"], serde_json::json!([]));
    assert_eq!(
        json(&out.join("summary.json"))["methods"][1]["files"][0]["sha256"],
        sha.as_str()
    );
    // The same file resumes.
    ok(&eval(&with_p, "2", true));
    // Another network under the same label and path: refused, results.csv left alone.
    let before = std::fs::read(out.join("results.csv")).expect("csv");
    std::fs::copy(policy("capam-ppo-50x6.onnx"), &file).expect("copy");
    let refused = eval(&with_p, "3", true);
    assert!(!refused.status.success());
    let msg = text(&refused);
    assert!(
        msg.contains("method p:") && msg.contains("mix two policies") && msg.contains(&sha[..12]),
        "{msg}"
    );
    assert_eq!(std::fs::read(out.join("results.csv")).expect("csv"), before);
    // A run of an older build (no methods.json) is resumed on trust, with a note.
    std::fs::remove_file(out.join("methods.json")).expect("rm");
    let trusted = eval(&with_p, "3", true);
    ok(&trusted);
    assert!(
        text(&trusted).contains("no methods.json"),
        "{}",
        text(&trusted)
    );
}

#[test]
fn bad_input_is_refused_before_any_episode_naming_it_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).expect("dir");
    let bad_dir = dir.path().join("bad");
    std::fs::create_dir(&bad_dir).expect("dir");
    std::fs::write(bad_dir.join("s1.json"), "{\"format\": \"mrta-ct/1\"}").expect("write");
    let garbage = dir.path().join("garbage.onnx");
    std::fs::write(&garbage, b"not an onnx file").expect("write");
    let cases: Vec<(Vec<String>, String)> = vec![
        (
            vec![
                "--cells".into(),
                "10x2".into(),
                "--methods".into(),
                "expert,nosuch".into(),
            ],
            "nosuch".into(),
        ),
        (
            vec![
                "--cells".into(),
                "10x2".into(),
                "--methods".into(),
                "expert,missing.onnx".into(),
            ],
            "missing.onnx".into(),
        ),
        (
            vec![
                "--cells".into(),
                "10x2".into(),
                "--methods".into(),
                s(&garbage).into(),
            ],
            "garbage.onnx".into(),
        ),
        (
            vec![
                "--cells".into(),
                "10x2".into(),
                "--methods".into(),
                "a=expert,a=feas-rnd".into(),
            ],
            "twice".into(),
        ),
        (vec!["--cells".into(), "10x0".into()], "10x0".into()),
        (vec!["--cells".into(), "10x2,ten".into()], "ten".into()),
        (
            vec!["--scenarios".into(), s(&empty).into()],
            "no scenario file".into(),
        ),
        (
            vec!["--scenarios".into(), s(&bad_dir).into()],
            "s1.json".into(),
        ),
        (
            vec!["--scenarios".into(), s(&dir.path().join("none")).into()],
            "none".into(),
        ),
    ];
    for (i, (args, needle)) in cases.iter().enumerate() {
        let out_dir = dir.path().join(format!("out{i}"));
        let mut all: Vec<&str> = vec!["eval", "--out", s(&out_dir)];
        all.extend(args.iter().map(String::as_str));
        let out = mrta_bounded(&all);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(
            text(&out).contains(needle.as_str()),
            "{args:?}: {}",
            text(&out)
        );
        assert!(!out_dir.exists(), "{args:?} wrote {}", out_dir.display());
    }
}

#[test]
fn a_failing_episode_is_a_row_with_its_error_and_a_non_zero_exit() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e");
    let run = small_eval(&out, "expert,feas-rnd", &["--drill-fail", "10000001"]);
    assert!(
        !run.status.success(),
        "a failed episode must fail the command"
    );
    assert!(
        text(&run).contains("4 of 12 episodes failed"),
        "{}",
        text(&run)
    );
    let (_, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(rows.len(), 12);
    for r in &rows {
        if r[1] == "10000001" {
            assert!(r[10].contains("failure drill"), "{r:?}");
            assert!(r[3..10].iter().all(String::is_empty), "{r:?}");
        } else {
            assert_eq!(r[10], "");
        }
    }
    let sum = json(&out.join("summary.json"));
    assert_eq!(sum["failed"], 4);
    assert_eq!(sum["cells"][0]["methods"]["expert"]["n"], 2);
    assert_eq!(sum["cells"][0]["tests"][0]["n"], 2);
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(md.contains("Failed episodes"), "{md}");
    // Resume runs the failed rows again (without the drill they finish).
    ok(&small_eval(&out, "expert,feas-rnd", &["--resume"]));
    let (_, rows) = read_csv(&out.join("results.csv"));
    assert!(rows.iter().all(|r| r[10].is_empty()));
}

#[test]
fn t_tests_match_scipy_to_1e_6() {
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("eval_data/scipy_ttests.json")).expect("fixture");
    let cases = fixture["cases"].as_array().expect("cases");
    assert!(cases.len() >= 6);
    let v = |x: &serde_json::Value| -> Vec<f64> {
        x.as_array()
            .expect("array")
            .iter()
            .map(|y| y.as_f64().expect("number"))
            .collect()
    };
    for c in cases {
        let (a, b) = (v(&c["a"]), v(&c["b"]));
        let name = c["name"].as_str().expect("name");
        let w = stats::welch(&a, &b);
        let wt = c["welch_t"].as_f64().expect("welch_t");
        assert!(
            (w.t.expect("t") - wt).abs() <= 1e-9 * wt.abs().max(1.0),
            "{name}"
        );
        let wp = c["welch_p"].as_f64().expect("welch_p");
        assert!(
            (w.p.expect("p") - wp).abs() < 1e-6,
            "{name}: {:?} vs {wp}",
            w.p
        );
        if let Some(t) = c["t"].as_f64() {
            let r = stats::paired(&a, &b);
            assert!(
                (r.t.expect("t") - t).abs() <= 1e-9 * t.abs().max(1.0),
                "{name}"
            );
            let p = c["p"].as_f64().expect("p");
            assert!(
                (r.p.expect("p") - p).abs() < 1e-6,
                "{name}: {:?} vs {p}",
                r.p
            );
            // Small p-values are right in relative terms too, not only below 1e-6.
            if p > 1e-300 {
                assert!(
                    (r.p.expect("p") - p).abs() <= 1e-6 * p.max(1e-12) || p > 1e-6,
                    "{name}: {:?} vs {p}",
                    r.p
                );
            }
        }
    }
}

/// Every element of an XML text, by name (the test's own small check that it parses).
fn elements(xml: &str) -> Vec<String> {
    let options = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..Default::default()
    };
    let doc = roxmltree::Document::parse_with_options(xml, options).expect("well-formed XML");
    doc.descendants()
        .filter(|n| n.is_element())
        .map(|n| n.tag_name().name().to_string())
        .collect()
}

#[test]
fn the_svg_and_html_are_well_formed_and_load_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e");
    ok(&small_eval(&out, "expert,feas-rnd", &[]));
    let svg = std::fs::read_to_string(out.join("boxplots.svg")).expect("svg");
    let names = elements(&svg);
    assert_eq!(names[0], "svg");
    let panels = svg.matches("<g class=\"panel\">").count();
    assert_eq!(panels, 2, "a panel per cell");
    assert_eq!(
        svg.matches("<g class=\"box\">").count(),
        4,
        "a box per method per cell"
    );
    assert!(
        svg.contains("completion (%)") && svg.contains(">method<"),
        "axes labelled"
    );
    let html = std::fs::read_to_string(out.join("report.html")).expect("html");
    let names = elements(&html);
    assert!(names.iter().any(|n| n == "table"));
    assert!(names.iter().any(|n| n == "svg"), "the box plots inline");
    for (what, file) in [("svg", &svg), ("html", &html)] {
        for bad in ["<script", "<link", "src=", "href=", "url(", "@import"] {
            assert!(!file.contains(bad), "{what} holds {bad}");
        }
        // The one http is the SVG namespace name, which is never fetched.
        let http = file.matches("http").count();
        let ns = file.matches("xmlns=\"http://www.w3.org/2000/svg\"").count();
        assert_eq!(http, ns, "{what} names a network address");
    }
    let md = std::fs::read_to_string(out.join("report.md")).expect("md");
    for needle in [
        "10x2",
        "12x3",
        "paired t",
        "Welch p",
        "Table I",
        "boxplots.svg",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle}");
    }
}

#[test]
fn the_swarm_engine_gives_the_local_engines_rows() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (local, swarm) = (dir.path().join("local"), dir.path().join("swarm"));
    for (engine, out) in [("local", &local), ("swarm", &swarm)] {
        ok(&mrta_bounded(&[
            "eval",
            "--cells",
            "10x2",
            "--samples",
            "2",
            "--methods",
            "expert,feas-rnd",
            "--engine",
            engine,
            "--out",
            s(out),
            "-q",
        ]));
    }
    let (_, a) = read_csv(&local.join("results.csv"));
    let (_, b) = read_csv(&swarm.join("results.csv"));
    assert_eq!(a.len(), 4);
    let det = |r: &Vec<String>| r[..7].to_vec();
    assert_eq!(
        a.iter().map(det).collect::<Vec<_>>(),
        b.iter().map(det).collect::<Vec<_>>()
    );
    // A swarm that fails (its world-sim killed after the first event) is an error row.
    let failing = dir.path().join("failing");
    let out = mrta_bounded(&[
        "eval",
        "--cells",
        "10x2",
        "--samples",
        "2",
        "--methods",
        "expert",
        "--engine",
        "swarm",
        "--out",
        s(&failing),
        "-q",
        "--drill-fail",
        "10000001",
    ]);
    assert!(!out.status.success());
    let (_, rows) = read_csv(&failing.join("results.csv"));
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0][10], "");
    assert!(rows[1][10].contains("world-sim"), "{:?}", rows[1]);
}

#[test]
fn scenario_files_are_grouped_by_cell_and_named_by_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scen = dir.path().join("s");
    std::fs::create_dir(&scen).expect("dir");
    for (name, tasks, robots, seed) in [
        ("a", "10", "2", "1"),
        ("b", "10", "2", "2"),
        ("c", "8", "3", "3"),
    ] {
        let path: PathBuf = scen.join(format!("{name}.json"));
        ok(&mrta_bounded(&[
            "generate",
            "--tasks",
            tasks,
            "--robots",
            robots,
            "--seed",
            seed,
            "--out",
            s(&path),
        ]));
    }
    std::fs::write(scen.join("notes.txt"), "not a scenario").expect("write");
    let out = dir.path().join("e");
    ok(&mrta_bounded(&[
        "eval",
        "--scenarios",
        s(&scen),
        "--methods",
        "expert",
        "--engine",
        "local",
        "--out",
        s(&out),
        "-q",
    ]));
    let (_, rows) = read_csv(&out.join("results.csv"));
    let keys: Vec<(String, String)> = rows.iter().map(|r| (r[0].clone(), r[1].clone())).collect();
    assert_eq!(
        keys,
        [("8x3", "c"), ("10x2", "a"), ("10x2", "b")].map(|(c, s)| (c.to_string(), s.to_string()))
    );
}

#[test]
fn a_killed_run_leaves_whole_rows_and_resume_completes_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e");
    let args = [
        "eval",
        "--cells",
        "100x12",
        "--samples",
        "40",
        "--methods",
        "expert,feas-rnd",
        "--engine",
        "local",
        "--jobs",
        "1",
        "--out",
        s(&out),
    ];
    let mut child = Command::new(MRTA)
        .args(args)
        .arg("-q")
        .spawn()
        .expect("mrta starts");
    // Kill it (SIGKILL: no cleanup) once some rows are on disk.
    let csv = out.join("results.csv");
    let started = std::time::Instant::now();
    loop {
        let rows = std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count());
        if rows >= 4 || started.elapsed().as_secs() > 60 {
            break;
        }
        if child.try_wait().expect("wait").is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().expect("kill");
    child.wait().expect("reaped");
    let written = std::fs::read_to_string(&csv).expect("csv");
    assert!(written.ends_with('\n'), "a row was cut: {written:?}");
    let lines: Vec<&str> = written.lines().collect();
    assert_eq!(lines[0], COLUMNS.join(","));
    for l in &lines[1..] {
        assert_eq!(l.split(',').count(), COLUMNS.len(), "{l}");
    }
    let kept = lines.len() - 1;
    assert!(kept < 80, "the run ended before it was killed");
    let done = mrta_bounded(&[&args[..], &["--resume"]].concat());
    ok(&done);
    assert!(
        String::from_utf8_lossy(&done.stdout)
            .contains(&format!("80 episodes ({kept} kept, {} run)", 80 - kept)),
        "{}",
        text(&done)
    );
    let (_, rows) = read_csv(&csv);
    assert_eq!(rows.len(), 80);
}

/// `mrta eval --online SHARE --fleet MIX` (SPEC 7.1, 7.2): every drawn scenario gets the
/// variant, a row is the episode `mrta run` gives with the same options, the summary names
/// the variant, and a mix that does not fit a cell is refused before any episode.
#[test]
fn online_and_mixed_variants_are_drawn_like_mrta_run_draws_them() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e");
    let fleet = "1:speed=0.02,capacity=2;2";
    let variant = ["--online", "0.5", "--fleet", fleet];
    let args = [
        "eval",
        "--cells",
        "12x3",
        "--samples",
        "2",
        "-q",
        "--engine",
        "local",
        "--methods",
        "expert",
        "--out",
        s(&out),
    ];
    ok(&mrta_bounded(&[&args[..], &variant[..]].concat()));
    let sum = json(&out.join("summary.json"));
    let source = sum["source"].as_str().expect("source");
    assert_eq!(source, format!("cells 12x3, online 0.5, fleet {fleet}"));
    let (_, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(rows.len(), 2);
    for row in &rows {
        let r = dir.path().join(format!("r-{}.json", row[1]));
        let run = [
            "run",
            "--preset",
            "bigcam",
            "--tasks",
            "12",
            "--seed",
            row[1].as_str(),
            "--engine",
            "local",
            "--out",
            s(&r),
            "-q",
        ];
        ok(&mrta_bounded(&[&run[..], &variant[..]].concat()));
        let run = json(&r);
        assert_eq!(row[4], run["tasks_done"].to_string(), "{row:?}");
        assert_eq!(row[6], run["events"].to_string(), "{row:?}");
    }
    let bad = mrta_bounded(&[
        "eval",
        "--cells",
        "12x4",
        "--samples",
        "1",
        "-q",
        "--fleet",
        fleet,
        "--out",
        s(&dir.path().join("never")),
    ]);
    assert!(!bad.status.success());
    let t = text(&bad);
    assert!(t.contains("cell 12x4") && t.contains("has 3 robots"), "{t}");
    assert!(!dir.path().join("never").exists());
}

#[test]
fn exact_runs_in_small_cells_and_adds_the_optimality_gap() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("e");
    ok(&mrta_bounded(&[
        "eval",
        "--cells",
        "6x2,30x2",
        "--samples",
        "2",
        "-q",
        "--preset",
        "capamtd",
        "--engine",
        "local",
        "--methods",
        "expert,exact",
        "--exact-time-limit",
        "30",
        "--out",
        s(&out),
    ]));
    let (header, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(header, COLUMNS);
    let bound_col = COLUMNS
        .iter()
        .position(|c| *c == "bound")
        .expect("bound column");
    // 6x2: both methods on both scenarios; 30x2: above 25 tasks, the expert only.
    let labels: Vec<(&str, &str)> = rows
        .iter()
        .map(|r| (r[0].as_str(), r[2].as_str()))
        .collect();
    assert_eq!(
        labels,
        [
            ("6x2", "expert"),
            ("6x2", "exact"),
            ("6x2", "expert"),
            ("6x2", "exact"),
            ("30x2", "expert"),
            ("30x2", "expert")
        ]
    );
    for pair in rows[..4].chunks(2) {
        let (expert, exact) = (&pair[0], &pair[1]);
        assert_eq!(expert[bound_col], "");
        let done: u64 = exact[4].parse().expect("done");
        let bound: u64 = exact[bound_col].parse().expect("bound");
        assert!(bound >= done);
        assert!(
            done >= expert[4].parse::<u64>().expect("expert done"),
            "{pair:?}"
        );
        assert_eq!(exact[6], "0", "no decisions");
    }
    let sum = json(&out.join("summary.json"));
    let o = &sum["cells"][0]["optimality"];
    assert_eq!(o["exact"], "exact");
    assert_eq!(o["n"], 2);
    assert_eq!(o["gaps"]["expert"]["n"], 2);
    assert!(o["gaps"]["expert"]["points"].as_f64().expect("points") >= 0.0);
    assert!(sum["cells"][1].get("optimality").is_none());
    let md = std::fs::read_to_string(out.join("report.md")).expect("report");
    assert!(
        md.contains("Optimality gap") && md.contains("9.4 %"),
        "{md}"
    );
    // Only cells above 25 tasks: refused before anything is written.
    let none = dir.path().join("none");
    let refused = mrta_bounded(&[
        "eval",
        "--cells",
        "30x2",
        "--samples",
        "1",
        "--methods",
        "expert,exact",
        "--out",
        s(&none),
    ]);
    assert!(!refused.status.success());
    let err = text(&refused);
    assert!(
        err.contains("at most 25 tasks") && err.contains("30x2"),
        "{err}"
    );
    assert!(!none.exists(), "no output folder after a refusal");
}

#[test]
fn the_lookahead_is_a_method_that_never_completes_less_than_the_expert() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("l");
    let args = [
        "eval",
        "--cells",
        "20x3,30x4",
        "--samples",
        "4",
        "-q",
        "--engine",
        "local",
        "--methods",
        "expert,all=lookahead:0,lookahead",
        "--out",
        s(&out),
    ];
    ok(&mrta_bounded(&args));
    let (header, rows) = read_csv(&out.join("results.csv"));
    assert_eq!(header, COLUMNS);
    assert_eq!(rows.len(), 2 * 4 * 3);
    let mut gained = 0;
    for scenario in rows.chunks(3) {
        let done = |r: &Vec<String>| r[4].parse::<u64>().expect("tasks done");
        let labels: Vec<&str> = scenario.iter().map(|r| r[2].as_str()).collect();
        assert_eq!(labels, ["expert", "all", "lookahead"]);
        // The same scenario (cell, scenario, tasks), and never fewer tasks than the expert.
        assert!(scenario
            .iter()
            .all(|r| r[..2] == scenario[0][..2] && r[5] == scenario[0][5]));
        assert!(done(&scenario[1]) >= done(&scenario[0]), "{scenario:?}");
        assert!(done(&scenario[2]) >= done(&scenario[0]), "{scenario:?}");
        gained += done(&scenario[1]) - done(&scenario[0]);
    }
    assert!(gained > 0, "the lookahead gained no task on 8 scenarios");
    // Refused before anything is written: a malformed candidate count; a policy file whose
    // name starts with the word (a file, not the method, and missing).
    let bad = dir.path().join("bad");
    let refused = |methods: &str| {
        let args = [
            "eval",
            "--cells",
            "20x3",
            "--samples",
            "1",
            "-q",
            "--methods",
        ];
        let out = mrta_bounded(&[&args[..], &[methods, "--out", s(&bad)]].concat());
        assert!(!out.status.success(), "{methods}");
        assert!(!bad.exists(), "{methods}");
        text(&out)
    };
    let err = refused("expert,lookahead:x");
    assert!(
        err.contains("lookahead:x") && err.contains("lookahead:K"),
        "{err}"
    );
    let err = refused("lookahead.onnx");
    assert!(
        err.contains("lookahead.onnx") && !err.contains("lookahead:K"),
        "{err}"
    );
}
