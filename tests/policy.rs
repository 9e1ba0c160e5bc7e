//! ONNX policies (issue 4, docs/policy-contract.md): refusals with their messages, and the expert incentive
//! as a graph deciding exactly like `--policy expert` (crop and pad, fallbacks, sampling and
//! per-robot configs are in tests/policy_runs.rs).

use mrta_common::decision::{
    expert_edge, tie_break, BuiltinPolicy, Expert, Policy, View, Workspace,
};
use mrta_common::local::{LocalEngine, Quiet};
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;
use mrta_policy::contract::Size;
use mrta_policy::features::Features;
use mrta_policy::tract_onnx::pb;
use mrta_policy::tract_onnx::prelude::*;
use mrta_policy::writer::{self, Dim, GraphBuilder};
use mrta_policy::{LoadedModel, PolicySpec, Sampling};

mod support;
use support::policy::*;

#[test]
fn refusals_name_what_is_wrong_and_what_was_expected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let env = small_env(Preset::Bigcam, 10, 3, 1);
    let base = expert_model(&env, Size::Dynamic, Size::Dynamic);
    let fixed_base = expert_model(&env, Size::Fixed(50), Size::Fixed(6));

    let mut m = base.clone();
    writer::set_meta(&mut m, "mrta.contract", "2");
    let msg = refusal(dir.path(), "v2.onnx", &m);
    assert!(
        msg.contains("`mrta.contract` is \"2\"") && msg.contains("contract 1"),
        "{msg}"
    );

    let mut m = base.clone();
    m.metadata_props.retain(|e| e.key != "mrta.contract");
    let msg = refusal(dir.path(), "nocontract.onnx", &m);
    assert!(
        msg.contains("metadata `mrta.contract` is missing; expected `1`"),
        "{msg}"
    );

    let mut m = base.clone();
    writer::set_meta(&mut m, "mrta.kind", "bidding");
    let msg = refusal(dir.path(), "kind.onnx", &m);
    assert!(
        msg.contains("`mrta.kind` is \"bidding\"; expected `incentive`, `direct` or `residual`"),
        "{msg}"
    );

    let mut m = base.clone();
    writer::set_meta(&mut m, "mrta.tasks", "many");
    let msg = refusal(dir.path(), "tasks.onnx", &m);
    assert!(
        msg.contains("`mrta.tasks` is \"many\"; expected a positive integer or `dynamic`"),
        "{msg}"
    );

    let mut m = base.clone();
    writer::set_meta(&mut m, "mrta.task_graph", "topological");
    writer::set_meta(&mut m, "mrta.td.hops", "0");
    let msg = refusal(dir.path(), "topo-hops.onnx", &m);
    assert!(
        msg.contains("`mrta.td.hops` is \"0\"; expected an integer 1 to 64"),
        "{msg}"
    );

    let mut m = base.clone();
    writer::set_meta(&mut m, "mrta.task_graph", "topological");
    writer::set_meta(&mut m, "mrta.td.radius", "-0.3");
    let msg = refusal(dir.path(), "topo-radius.onnx", &m);
    assert!(msg.contains("`mrta.td.radius` is \"-0.3\""), "{msg}");

    let mut m = base.clone();
    writer::set_meta(&mut m, "mrta.td.radius", "0.3");
    let msg = refusal(dir.path(), "td-feature.onnx", &m);
    assert!(
        msg.contains("`mrta.td.radius` is set but `mrta.task_graph` is not \"topological\""),
        "{msg}"
    );

    let mut m = base.clone();
    graph_mut(&mut m).input[2].name = "depot_xy".into();
    let msg = refusal(dir.path(), "unknown.onnx", &m);
    assert!(
        msg.contains("input `depot_xy` is not in the contract's vocabulary"),
        "{msg}"
    );
    assert!(msg.contains("task_features"), "lists the vocabulary: {msg}");

    let mut m = base.clone();
    graph_mut(&mut m).output.clear();
    let msg = refusal(dir.path(), "nooutput.onnx", &m);
    assert!(
        msg.contains("output `weight_mean` [1, R, T] is missing: a policy of kind `incentive`"),
        "{msg}"
    );

    let mut m = base.clone();
    graph_mut(&mut m).output[0].name = "scores".into();
    let msg = refusal(dir.path(), "wrongoutput.onnx", &m);
    assert!(
        msg.contains("output `scores` is not an output of kind `incentive`"),
        "{msg}"
    );

    let mut m = base.clone();
    input_dims(&mut m, "task_features").pop();
    let msg = refusal(dir.path(), "rank.onnx", &m);
    assert!(
        msg.contains("input `task_features` has rank 2 (shape [1, T]); expected rank 3: [1, T, 4]"),
        "{msg}"
    );

    let mut m = base.clone();
    input_dims(&mut m, "task_features")[2] = fixed(3);
    let msg = refusal(dir.path(), "width.onnx", &m);
    assert!(
        msg.contains("input `task_features` axis 2 is 3; expected 4 (shape [1, T, 4])"),
        "{msg}"
    );

    let mut m = fixed_base.clone();
    input_dims(&mut m, "task_features")[1] = fixed(40);
    let msg = refusal(dir.path(), "fixedsize.onnx", &m);
    assert!(
        msg.contains("input `task_features` axis 1 is 40; expected T = 50 (shape [1, 50, 4]; mrta.tasks = 50)"),
        "{msg}"
    );

    let mut m = base.clone();
    input_dims(&mut m, "robot_features")[1] = fixed(6);
    let msg = refusal(dir.path(), "dynamicsize.onnx", &m);
    assert!(
        msg.contains("input `robot_features` axis 1 is 6; expected R, a symbolic dimension")
            && msg.contains("mrta.robots is `dynamic`"),
        "{msg}"
    );

    let mut m = base.clone();
    if let Some(pb::type_proto::Value::TensorType(t)) = graph_mut(&mut m).input[0]
        .r#type
        .as_mut()
        .and_then(|t| t.value.as_mut())
    {
        t.elem_type = pb::tensor_proto::DataType::Int64 as i32;
    }
    let msg = refusal(dir.path(), "int.onnx", &m);
    assert!(
        msg.contains("input `robot_features` has element type int64; expected float32"),
        "{msg}"
    );

    // A direct policy whose `scores` comes out [1, T] instead of [1, T + 1].
    let mut b = GraphBuilder::new(0);
    let tf = b.input(
        "task_features",
        &[Dim::Fixed(1), Dim::Sym("T".into()), Dim::Fixed(4)],
    );
    let s = b.reduce_sum(&tf, &[2]);
    let s = b.reshape(&s, &[1, -1]);
    b.output(&s, "scores", &[Dim::Fixed(1), Dim::Sym("T+1".into())]);
    let m = b.finish("short", &meta(mrta_policy::contract::Kind::Direct));
    let msg = refusal(dir.path(), "short.onnx", &m);
    assert!(
        msg.contains("output `scores` has shape [1, T]") && msg.contains("expected [1, T + 1]"),
        "{msg}"
    );

    // Not ONNX at all, and a missing file.
    std::fs::write(dir.path().join("junk.onnx"), b"not a model").expect("write");
    let junk = dir.path().join("junk.onnx");
    let msg = PolicySpec::parse(junk.to_str().expect("utf-8"), Sampling::default())
        .expect_err("junk refused")
        .to_string();
    assert!(
        msg.contains("junk.onnx") && msg.contains("not an ONNX model"),
        "{msg}"
    );
    let msg = PolicySpec::parse("nope/missing.onnx", Sampling::default())
        .expect_err("missing refused")
        .to_string();
    assert!(msg.contains("missing.onnx"), "{msg}");
    let msg = PolicySpec::parse("greedy", Sampling::default())
        .expect_err("unknown refused")
        .to_string();
    assert!(msg.contains("unknown policy \"greedy\""), "{msg}");
}

/// f32 weights of `model` at this decision, in `ws.rows` x `ws.open` order (NaN: not fed).
fn policy_weights(model: &LoadedModel, view: &View<'_>, ws: &Workspace) -> Vec<f64> {
    let mut feats = Features::default();
    feats.select(&model.contract, view, ws);
    let mut inputs: TVec<TValue> = tvec![];
    for &i in &model.interface.inputs {
        inputs.push(feats.tensor(i, view, ws).expect("tensor").into_tvalue());
    }
    let out = model.spawn().expect("state").run(inputs).expect("runs");
    let mean = out[0]
        .try_as_plain_ram()
        .expect("plain")
        .as_slice::<f32>()
        .expect("f32")
        .to_vec();
    let cols = ws.open.len();
    let mut w = vec![f64::NAN; ws.rows.len() * cols];
    for (r, &a) in feats.row_slot.iter().enumerate() {
        for (c, &b) in feats.col_slot.iter().enumerate() {
            if a != usize::MAX && b != usize::MAX {
                w[r * cols + c] = f64::from(mean[a * feats.t + b]);
            }
        }
    }
    w
}

/// One matching: the deciding robot's column (row 0), its tie-broken weight, its edges.
type Matching = (Option<usize>, f64, Vec<(usize, usize)>);

/// Enumerates every matching of a small bigraph (brute force).
struct Enumerate<'a> {
    rows: usize,
    cols: usize,
    /// Expert weight per (row, col), NaN where no edge.
    w: &'a [f64],
    /// Tie-break factor per (row, col).
    tb: &'a [f64],
    used: Vec<bool>,
    cur: Vec<(usize, usize)>,
    out: Vec<Matching>,
}

impl Enumerate<'_> {
    fn rec(&mut self, r: usize, total: f64) {
        if r == self.rows {
            let own = self.cur.iter().find(|e| e.0 == 0).map(|e| e.1);
            self.out.push((own, total, self.cur.clone()));
            return;
        }
        self.rec(r + 1, total);
        for c in 0..self.cols {
            let x = self.w[r * self.cols + c];
            if self.used[c] || x.is_nan() {
                continue;
            }
            self.used[c] = true;
            self.cur.push((r, c));
            self.rec(r + 1, total + x * self.tb[r * self.cols + c]);
            self.cur.pop();
            self.used[c] = false;
        }
    }
}

fn matchings(w: &[f64], rows: usize, cols: usize, tb: &[f64]) -> Vec<Matching> {
    let mut e = Enumerate {
        rows,
        cols,
        w,
        tb,
        used: vec![false; cols],
        cur: Vec::new(),
        out: Vec::new(),
    };
    e.rec(0, 0.0);
    e.out
}

/// The f32 certificate of one decision (see docs/policy.md): with every policy weight within a
/// relative `delta` of the (rescaled) expert weight, and rows that start alike getting
/// bit-identical policy weights, no matching that gives the deciding robot another choice can
/// overtake the expert's best one. Returns (delta, certified).
fn certify(model: &LoadedModel, view: &View<'_>, ws: &mut Workspace) -> (f64, bool) {
    ws.build_rows(view);
    let env = view.env;
    let (rows, cols) = (ws.rows.len(), ws.open.len());
    let policy = policy_weights(model, view, ws);
    let scale = (view.t / env.alpha).exp(); // policy = expert * scale
    let mut omega = vec![f64::NAN; rows * cols];
    let mut tb = vec![1.0; rows * cols];
    let mut delta: f64 = 0.0;
    for (r, row) in ws.rows.iter().enumerate() {
        for (c, &i) in ws.open.iter().enumerate() {
            tb[r * cols + c] = tie_break(row.robot, i);
            if let Some(om) = expert_edge(env, row, i) {
                omega[r * cols + c] = om;
                let p = policy[r * cols + c] / scale;
                if om > 0.0 {
                    delta = delta.max((p / om - 1.0).abs());
                }
            }
        }
    }
    // Rows that start alike: bit-identical policy weights.
    let class: Vec<usize> = (0..rows)
        .map(|r| {
            (0..=r)
                .find(|&s| {
                    let (a, b) = (&ws.rows[s], &ws.rows[r]);
                    (a.start, a.time, a.range) == (b.start, b.time, b.range)
                })
                .unwrap_or(r)
        })
        .collect();
    for r in 0..rows {
        for c in 0..cols {
            let (a, b) = (policy[r * cols + c], policy[class[r] * cols + c]);
            assert!(
                a.to_bits() == b.to_bits() || omega[r * cols + c].is_nan(),
                "twin rows differ"
            );
        }
    }
    if rows * cols == 0 || rows > 4 || cols > 14 {
        return (delta, false);
    }
    let all = matchings(&omega, rows, cols, &tb);
    let best = all
        .iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .expect("the empty matching exists");
    let mut ok = true;
    for alt in all.iter().filter(|m| m.0 != best.0) {
        let gap = best.1 - alt.1;
        // Error bound: delta times, per (row class, column), the net tie-broken weight the two
        // matchings put there (equal edges cancel exactly, twins share their rounding).
        let mut net = std::collections::BTreeMap::<(usize, usize), f64>::new();
        for &(r, c) in &best.2 {
            *net.entry((class[r], c)).or_default() += omega[r * cols + c] * tb[r * cols + c];
        }
        for &(r, c) in &alt.2 {
            *net.entry((class[r], c)).or_default() -= omega[r * cols + c] * tb[r * cols + c];
        }
        let bound: f64 = net.values().map(|v| v.abs()).sum::<f64>() * delta;
        ok &= gap > 2.0 * bound;
    }
    // The enumeration agrees with the core's matching (row 0 is the deciding robot).
    assert!(ws.own_row);
    let mut check = Workspace::new();
    check.prepare(view);
    let expert = Expert.choose(view, &mut check);
    assert_eq!(best.0.map(|c| ws.open[c]), expert);
    (delta, ok)
}

/// The expert incentive written as an ONNX graph decides exactly like `--policy expert`.
///
/// f32 cannot flip a decision here, and the test proves it per decision rather than hoping:
/// at every decision it measures delta, the largest relative gap between the file's f32
/// weights (times exp(-t / alpha), the factor the graph drops) and the f64 expert weights,
/// checks that rows starting alike get bit-identical f32 weights, and, on the small scenarios,
/// enumerates every matching to check that no matching giving the deciding robot another
/// choice comes within the error bound of the best one (`certify`).
#[test]
fn expert_incentive_file_decides_like_expert() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scenarios = [
        (Preset::Bigcam, 10, 3, 1, true),
        (Preset::Bigcam, 12, 3, 2, true),
        (Preset::Capamtd, 12, 4, 3, true),
        (Preset::Bigcam, 50, 6, 0, false),
        (Preset::Capamtd, 100, 12, 5, false),
    ];
    for (preset, tasks, robots, seed, small) in scenarios {
        let env = small_env(preset, tasks, robots, seed);
        let path = write(
            dir.path(),
            &format!("expert-{preset}-{tasks}-{seed}.onnx"),
            &expert_model(&env, Size::Dynamic, Size::Dynamic),
        );
        let spec = PolicySpec::parse(path.to_str().expect("utf-8"), Sampling::default())
            .expect("expert incentive loads");
        let (log, fallbacks) = run(&env, &spec, seed);
        let reference = run_builtin(&env, BuiltinPolicy::Expert, seed);
        assert_eq!(fallbacks, 0, "{preset} {tasks}x{robots}");
        assert_eq!(log, reference, "{preset} {tasks}x{robots} seed {seed}");
        assert!(log.iter().filter(|d| d.action == "task").count() >= tasks / 2);

        // Replay the expert run and certify each decision against f32 rounding.
        let model = spec.model(0).expect("an onnx policy").clone();
        let brains: Vec<RobotBrain> = (0..env.robots)
            .map(|k| RobotBrain::new(&env, k, Box::new(Expert)))
            .collect();
        let mut engine = LocalEngine::new(&env, brains);
        let (mut max_delta, mut certified, mut decisions) = (0.0f64, 0, 0);
        while let Some(ev) = engine.begin_event() {
            let brain = &engine.brains[ev.robot as usize];
            let view = brain.view(&env, ev.time);
            let mut ws = Workspace::new();
            ws.prepare(&view);
            if !ws.feasible.is_empty() {
                let (delta, ok) = certify(&model, &view, &mut ws);
                max_delta = max_delta.max(delta);
                decisions += 1;
                certified += usize::from(ok);
            }
            engine.finish_event(&ev, &mut Quiet);
        }
        eprintln!(
            "{preset} {tasks}x{robots} seed {seed}: {} decisions equal, f32 delta {max_delta:.2e}, \
             {certified}/{decisions} certified",
            log.len()
        );
        assert!(
            max_delta < 1e-5,
            "f32 weights within 1e-5 of the expert's: {max_delta}"
        );
        if small {
            assert_eq!(
                certified, decisions,
                "{preset} {tasks}x{robots} seed {seed}: every decision certified (delta {max_delta:e})"
            );
        }
    }
}

/// Issue 17: `mrta.tasks` / `mrta.robots` beyond 100000 are refused, and so is a file whose
/// tensors would be too large at its fixed sizes, before tract builds anything.
#[test]
fn sizes_beyond_the_bounds_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let env = small_env(Preset::Bigcam, 10, 3, 1);
    let base = expert_model(&env, Size::Dynamic, Size::Dynamic);
    for (key, value) in [
        ("mrta.tasks", "100001"),
        ("mrta.robots", "100001"),
        ("mrta.tasks", "18446744073709551615"),
    ] {
        let mut m = base.clone();
        writer::set_meta(&mut m, key, value);
        let msg = refusal(dir.path(), "huge.onnx", &m);
        assert!(
            msg.contains(&format!(
                "`{key}` is \"{value}\"; expected a positive integer up to 100000"
            )),
            "{msg}"
        );
    }
    let mut m = base.clone();
    writer::set_meta(&mut m, "mrta.tasks", "100000");
    writer::set_meta(&mut m, "mrta.robots", "100000");
    let msg = refusal(dir.path(), "big.onnx", &m);
    assert!(
        msg.contains("would have 10000000000 elements") && msg.contains("[1, 100000, 100000]"),
        "{msg}"
    );
}

/// Every shipped file (policies/*.onnx) loads, has a row in policies/README.md, and its model
/// card names files relative to the repository: no path of the machine that trained it
/// (issue 19), with the file's own name printed first (the one `inspect` is given).
#[test]
fn every_shipped_policy_loads_is_listed_and_its_card_holds_no_machine_path() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies");
    let readme = std::fs::read_to_string(dir.join("README.md")).expect("policies/README.md");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("policies/")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    files.sort();
    assert!(files.len() >= 10, "{files:?}");
    for path in files {
        let name = path.file_name().and_then(|n| n.to_str()).expect("utf-8");
        assert!(
            readme.contains(&format!("| `{name}` |")),
            "{name} has no row in policies/README.md"
        );
        let text = mrta_policy::tools::inspect(&path).expect("a shipped file loads");
        let card = text.lines().skip(1).collect::<Vec<_>>().join("\n");
        for machine in ["/work/", "/tmp/", "/home/", "/root/"] {
            assert!(
                !card.contains(machine),
                "{name}: {machine} in its card:\n{card}"
            );
        }
    }
}
