//! ONNX policies run (issue 4, docs/policy-contract.md): crop and pad for fixed-size policies, the fallback
//! on unusable outputs, seeded sampling, per-robot configs, and `mrta policy write` / `inspect`.

use std::sync::Arc;

use mrta_common::decision::{BuiltinPolicy, Expert, Policy, View, Workspace};
use mrta_common::knowledge::Knowledge;
use mrta_common::local::{LocalEngine, Quiet};
use mrta_common::preset::Preset;
use mrta_common::result::Decision;
use mrta_common::robot::RobotBrain;
use mrta_common::world::RobotState;
use mrta_policy::arch::{self, Arch, ArchSpec};
use mrta_policy::contract::{Input, Size};
use mrta_policy::features::Features;
use mrta_policy::tract_onnx::pb;
use mrta_policy::writer::{self, Dim, GraphBuilder};
use mrta_policy::{LoadedModel, PolicySpec, Sampling};

mod support;
use support::policy::*;

/// A fixed 6 x 50 policy in a 12 x 100 world sees the 50 nearest open tasks and the 6 nearest
/// rows (itself first); in a 3 x 20 world it is padded with zero rows masked 0.
#[test]
fn fixed_size_policy_crops_and_pads() {
    let env = small_env(Preset::Bigcam, 100, 12, 7);
    let model = Arc::new(
        LoadedModel::from_bytes(
            &writer::encode(&expert_model(&env, Size::Fixed(50), Size::Fixed(6))),
            "fixed",
        )
        .expect("loads"),
    );
    // Crop, at a mid-episode decision: run the expert a while, then look at robot 5.
    let brains: Vec<RobotBrain> = (0..env.robots)
        .map(|k| RobotBrain::new(&env, k, Box::new(Expert)))
        .collect();
    let mut engine = LocalEngine::new(&env, brains);
    for _ in 0..40 {
        assert!(engine.step(&mut Quiet));
    }
    let brain = &engine.brains[5];
    let t = engine.world.now();
    let view = View {
        env: &env,
        me: 5,
        t,
        know: &brain.know,
        own: &brain.state,
    };
    let mut ws = Workspace::new();
    ws.prepare(&view);
    ws.build_rows(&view);
    assert!(
        ws.open.len() > 50 && ws.rows.len() > 6,
        "the world is larger than the policy"
    );
    let mut feats = Features::default();
    feats.select(&model.contract, &view, &ws);
    assert_eq!((feats.t, feats.r), (50, 6));
    let here = brain.state.location();
    let mut by_dist: Vec<u32> = ws.open.clone();
    by_dist.sort_by(|&a, &b| {
        here.dist(env.task(a).pos)
            .total_cmp(&here.dist(env.task(b).pos))
            .then(a.cmp(&b))
    });
    let fed: Vec<u32> = feats.task_cols.iter().map(|&c| ws.open[c]).collect();
    assert_eq!(
        fed,
        by_dist[..50],
        "the 50 nearest open tasks, nearest first"
    );
    assert_eq!(
        ws.rows[feats.robot_rows[0]].robot, 5,
        "row 0 is the deciding robot"
    );
    let mut peers: Vec<usize> = (1..ws.rows.len()).collect();
    peers.sort_by(|&a, &b| {
        here.dist(ws.rows[a].start)
            .total_cmp(&here.dist(ws.rows[b].start))
            .then(ws.rows[a].robot.cmp(&ws.rows[b].robot))
    });
    assert_eq!(feats.robot_rows[1..], peers[..5], "the 5 nearest peers");
    let mask = feats.tensor(Input::TaskMask, &view, &ws).expect("mask");
    assert!(mask
        .try_as_plain_ram()
        .expect("plain")
        .as_slice::<f32>()
        .expect("f32")
        .iter()
        .all(|&m| m == 1.0));
    let tf = feats
        .tensor(Input::TaskFeatures, &view, &ws)
        .expect("features");
    let tf = tf
        .try_as_plain_ram()
        .expect("plain")
        .as_slice::<f32>()
        .expect("f32")
        .to_vec();
    let first = env.task(fed[0]);
    assert_eq!(tf[0], first.pos.x as f32);
    assert_eq!(tf[2], ((first.deadline - t) / env.alpha) as f32);

    // The whole episode with the cropped policy: every decision sees at most 50 x 6, and the
    // task it takes is among the 50 it saw.
    let spec_dir = tempfile::tempdir().expect("tempdir");
    let path = write(
        spec_dir.path(),
        "fixed.onnx",
        &expert_model(&env, Size::Fixed(50), Size::Fixed(6)),
    );
    let spec =
        PolicySpec::parse(path.to_str().expect("utf-8"), Sampling::default()).expect("loads");
    let brains: Vec<RobotBrain> = (0..env.robots)
        .map(|k| RobotBrain::new(&env, k, spec.instantiate(0, k)))
        .collect();
    let mut engine = LocalEngine::new(&env, brains);
    let mut took = 0;
    while let Some(ev) = engine.begin_event() {
        engine.finish_event(&ev, &mut Quiet);
        let d = engine.decisions.last().expect("logged");
        let ws = engine.brains[ev.robot as usize].workspace();
        if let Some(i) = d.task {
            if ws.own_row && ws.graph.rows() > 0 {
                assert!(ws.open.len() <= 50 && ws.rows.len() <= 6);
                assert!(ws.open.contains(&i), "task {i} was among the tasks fed");
                took += 1;
            }
        }
    }
    assert!(
        took > 50,
        "the cropped policy does work: {took} tasks taken"
    );
    assert_eq!(spec.fallbacks(), 0);

    // Pad: the same policy in a 3 x 20 world.
    let small = small_env(Preset::Bigcam, 20, 3, 7);
    let know = Knowledge::initial(&small);
    let own = RobotState::start(&small, 1);
    let view = View {
        env: &small,
        me: 1,
        t: 0.0,
        know: &know,
        own: &own,
    };
    let mut ws = Workspace::new();
    ws.prepare(&view);
    ws.build_rows(&view);
    let mut feats = Features::default();
    feats.select(&model.contract, &view, &ws);
    assert_eq!(
        (
            feats.t,
            feats.r,
            feats.task_cols.len(),
            feats.robot_rows.len()
        ),
        (50, 6, 20, 3)
    );
    assert_eq!(ws.rows[feats.robot_rows[0]].robot, 1);
    let get = |i: Input| {
        let t = feats.tensor(i, &view, &ws).expect("tensor");
        assert_eq!(
            t.shape(),
            &*i.shape()
                .iter()
                .map(|a| match a {
                    mrta_policy::contract::Axis::N(n) => *n,
                    mrta_policy::contract::Axis::T => 50,
                    mrta_policy::contract::Axis::R => 6,
                    mrta_policy::contract::Axis::T1 => 51,
                })
                .collect::<Vec<_>>()
        );
        t.try_as_plain_ram()
            .expect("plain")
            .as_slice::<f32>()
            .expect("f32")
            .to_vec()
    };
    let tm = get(Input::TaskMask);
    assert!(tm[..20].iter().all(|&m| m == 1.0) && tm[20..].iter().all(|&m| m == 0.0));
    let rm = get(Input::RobotMask);
    assert_eq!(rm, [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    let tf = get(Input::TaskFeatures);
    assert!(
        tf[20 * 4..].iter().all(|&v| v == 0.0),
        "padding rows are zero"
    );
    let tg = get(Input::TaskGraph);
    for i in 0..50 {
        for j in 0..50 {
            let v = tg[i * 50 + j];
            if i == j || i >= 20 || j >= 20 {
                assert_eq!(v, 0.0, "zero diagonal and padding at ({i}, {j})");
            } else {
                assert!(v > 0.0 && v <= 1.0);
            }
        }
    }
    let am = get(Input::ActionMask);
    assert_eq!(am[0], 1.0, "the depot is always allowed");
    assert_eq!(
        am[1..].iter().filter(|&&m| m == 1.0).count(),
        ws.feasible.len().min(20)
    );
    assert!(am[21..].iter().all(|&m| m == 0.0));
    // And it runs there, with the padding.
    let spec_small =
        PolicySpec::parse(path.to_str().expect("utf-8"), Sampling::default()).expect("loads");
    let (log, fallbacks) = run(&small, &spec_small, 0);
    assert_eq!(fallbacks, 0);
    assert!(log.iter().any(|d| d.action == "task"));
}

/// A graph whose `out` is NaN everywhere, of the kind's shape.
fn nan_model(kind: mrta_policy::contract::Kind) -> pb::ModelProto {
    let mut b = GraphBuilder::new(0);
    let one = Dim::Fixed(1);
    let t = Dim::Sym("T".into());
    let r = Dim::Sym("R".into());
    let rf = b.input("robot_features", &[one.clone(), r.clone(), Dim::Fixed(5)]);
    let am = b.input("action_mask", &[one.clone(), Dim::Sym("T+1".into())]);
    let tf = b.input("task_features", &[one.clone(), t.clone(), Dim::Fixed(4)]);
    let x = match kind {
        mrta_policy::contract::Kind::Incentive | mrta_policy::contract::Kind::Residual => {
            let a = b.slice(&rf, 2, 0, 1); // [1, R, 1]
            let c = b.slice(&tf, 2, 0, 1); // [1, T, 1]
            let c = b.transpose(&c, &[0, 2, 1]); // [1, 1, T]
            b.mul(&a, &c)
        }
        mrta_policy::contract::Kind::Direct => am.clone(),
    };
    let nan = b.scalar(f32::NAN);
    let y = b.mul(&x, &nan);
    match kind {
        mrta_policy::contract::Kind::Incentive => b.output(&y, "weight_mean", &[one, r, t]),
        mrta_policy::contract::Kind::Residual => b.output(&y, "log_factor", &[one, r, t]),
        mrta_policy::contract::Kind::Direct => {
            b.output(&y, "scores", &[one, Dim::Sym("T+1".into())])
        }
    }
    b.finish("nan", &meta(kind))
}

/// A policy that outputs NaN does not crash a robot: each decision falls back to the expert
/// rule (so the log is the expert's) and is counted.
#[test]
fn nan_output_falls_back_to_expert_and_is_counted() {
    let dir = tempfile::tempdir().expect("tempdir");
    let env = small_env(Preset::Bigcam, 20, 4, 3);
    let reference = run_builtin(&env, BuiltinPolicy::Expert, 0);
    for kind in [
        mrta_policy::contract::Kind::Incentive,
        mrta_policy::contract::Kind::Direct,
        mrta_policy::contract::Kind::Residual,
    ] {
        let path = write(
            dir.path(),
            &format!("nan-{}.onnx", kind.name()),
            &nan_model(kind),
        );
        let spec =
            PolicySpec::parse(path.to_str().expect("utf-8"), Sampling::default()).expect("loads");
        let brains: Vec<RobotBrain> = (0..env.robots)
            .map(|k| RobotBrain::new(&env, k, spec.instantiate(0, k)))
            .collect();
        let (episode, brains) = LocalEngine::new(&env, brains).run(&mut Quiet);
        assert_eq!(
            episode.decisions, reference,
            "{kind:?}: every decision is the expert's"
        );
        // One fallback per decision that had a feasible task (the model only runs then).
        let ran = episode
            .decisions
            .iter()
            .filter(|d| d.action == "task")
            .count() as u64;
        assert!(
            spec.fallbacks() >= ran && ran > 0,
            "{kind:?}: {} fallbacks",
            spec.fallbacks()
        );
        let mut result = episode.result(mrta_common::result::Provenance {
            producer: "test".into(),
            engine: "local".into(),
            policies: brains.iter().map(|b| b.policy_name().to_string()).collect(),
            seed: 0,
            scenario_sha256: String::new(),
            comm_range: None,
        });
        result.fallbacks = spec.fallbacks();
        assert!(result
            .to_json()
            .contains(&format!("\"fallbacks\": {}", spec.fallbacks())));
    }
    // A policy whose per-robot count is visible through the trait.
    let path = write(
        dir.path(),
        "nan-one.onnx",
        &nan_model(mrta_policy::contract::Kind::Incentive),
    );
    let spec =
        PolicySpec::parse(path.to_str().expect("utf-8"), Sampling::default()).expect("loads");
    let mut p = spec.instantiate(0, 0);
    let know = Knowledge::initial(&env);
    let own = RobotState::start(&env, 0);
    let view = View {
        env: &env,
        me: 0,
        t: 0.0,
        know: &know,
        own: &own,
    };
    let mut ws = Workspace::new();
    ws.prepare(&view);
    let mut expert_ws = Workspace::new();
    expert_ws.prepare(&view);
    assert_eq!(
        p.choose(&view, &mut ws),
        Expert.choose(&view, &mut expert_ws)
    );
    assert_eq!(p.fallbacks(), 1);
}

/// With sampling, one seed gives one log; another seed gives another.
#[test]
fn sampling_is_seeded() {
    let env = small_env(Preset::Bigcam, 30, 5, 4);
    for arch in [Arch::BigCam, Arch::CapAm] {
        let dir = tempfile::tempdir().expect("tempdir");
        let spec = ArchSpec {
            arch,
            hyper: tiny(),
            tasks: Size::Dynamic,
            robots: Size::Dynamic,
            task_graph: mrta_policy::contract::TaskGraph::Feature,
            seed: 11,
        };
        let path = write(
            dir.path(),
            "arch.onnx",
            &arch::build(&spec).expect("builds"),
        );
        let sampling = Sampling {
            sample: true,
            epsilon: 0.7,
        };
        let spec = PolicySpec::parse(path.to_str().expect("utf-8"), sampling).expect("loads");
        let (a, _) = run(&env, &spec, 5);
        let (b, _) = run(&env, &spec, 5);
        assert_eq!(a, b, "{arch:?}: same seed, same log");
        let others: Vec<Vec<Decision>> = (6..9).map(|s| run(&env, &spec, s).0).collect();
        assert!(others.iter().any(|o| *o != a), "{arch:?}: the seed matters");
        let greedy =
            PolicySpec::parse(path.to_str().expect("utf-8"), Sampling::default()).expect("loads");
        let (g1, _) = run(&env, &greedy, 5);
        let (g2, _) = run(&env, &greedy, 6);
        assert_eq!(g1, g2, "{arch:?}: greedy use ignores the seed");
        assert_eq!(spec.fallbacks(), 0);
    }
}

/// A per-robot config: robot 1 runs a file, the others the default; mistakes are named.
#[test]
fn per_robot_config() {
    let dir = tempfile::tempdir().expect("tempdir");
    let env = small_env(Preset::Bigcam, 20, 3, 2);
    write(
        dir.path(),
        "expert.onnx",
        &expert_model(&env, Size::Dynamic, Size::Dynamic),
    );
    let config = dir.path().join("robots.json");
    std::fs::write(
        &config,
        r#"{ "format": "mrta-policy-config/1", "default": "expert",
             "robots": { "1": "expert.onnx", "2": "expert.onnx" } }"#,
    )
    .expect("write config");
    let spec = PolicySpec::parse(config.to_str().expect("utf-8"), Sampling::default())
        .expect("config loads");
    spec.check_robots(3).expect("3 robots fit");
    let msg = spec.check_robots(2).expect_err("robot 2 of 2").to_string();
    assert!(
        msg.contains("names robot 2, but the scenario has 2 robots"),
        "{msg}"
    );
    assert_eq!(spec.instantiate(0, 0).name(), "expert");
    assert_eq!(spec.policy_name(1), spec.instantiate(0, 1).name());
    assert!(spec
        .instantiate(0, 1)
        .name()
        .starts_with("onnx:expert-incentive sha256:"));
    assert_eq!(spec.files().len(), 1, "one file, loaded once");
    assert!(Arc::ptr_eq(
        spec.model(1).expect("onnx"),
        spec.model(2).expect("onnx")
    ));
    let (log, _) = run(&env, &spec, 0);
    assert_eq!(log, run_builtin(&env, BuiltinPolicy::Expert, 0));

    for (text, expect) in [
        (
            r#"{ "format": "x/1", "default": "expert" }"#,
            "field `format` is \"x/1\"",
        ),
        (
            r#"{ "format": "mrta-policy-config/1", "default": "expert", "robots": { "a": "expert" } }"#,
            "key \"a\" is not a robot index",
        ),
        (
            r#"{ "format": "mrta-policy-config/1", "default": "expert", "extra": 1 }"#,
            "unknown field `extra`",
        ),
        (
            r#"{ "format": "mrta-policy-config/1", "default": "expert", "epsilon": 2 }"#,
            "field `epsilon`",
        ),
        (
            r#"{ "format": "mrta-policy-config/1" }"#,
            "missing field `default`",
        ),
    ] {
        std::fs::write(&config, text).expect("write");
        let msg = PolicySpec::parse(config.to_str().expect("utf-8"), Sampling::default())
            .expect_err("bad config refused")
            .to_string();
        assert!(msg.contains("robots.json") && msg.contains(expect), "{msg}");
    }
    // Sampling an incentive file without weight_std is refused up front.
    let path = dir.path().join("expert.onnx");
    let msg = PolicySpec::parse(
        path.to_str().expect("utf-8"),
        Sampling {
            sample: true,
            epsilon: 1.0,
        },
    )
    .expect_err("no std")
    .to_string();
    assert!(msg.contains("declares no `weight_std`"), "{msg}");
}

/// `mrta policy write` then `mrta policy inspect`.
#[test]
fn write_then_inspect() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("capam.onnx");
    let what = mrta_policy::tools::WriteWhat::Arch(ArchSpec {
        arch: Arch::CapAm,
        hyper: tiny(),
        tasks: Size::Fixed(50),
        robots: Size::Fixed(6),
        task_graph: mrta_policy::contract::TaskGraph::Feature,
        seed: 9,
    });
    let line = mrta_policy::tools::write(&what, &out).expect("writes");
    assert!(line.contains("untrained"), "{line}");
    let text = mrta_policy::tools::inspect(&out).expect("inspects");
    for want in [
        "kind         direct",
        "tasks        50",
        "robots       6",
        "untrained capam architecture, random weights from seed 9",
        "mrta.hyper",
        "task_graph      [1, 50, 50]",
        "scores          [1, 51]",
        "parameters   ",
        "test inference",
        "decision: ",
    ] {
        assert!(text.contains(want), "missing {want:?} in:\n{text}");
    }
}

#[test]
fn policy_bench_splits_a_files_decisions_into_stages() {
    for (file, select) in [
        ("bigcam-ppo-50x6", "matching"),
        ("capam-ppo-50x6", "argmax"),
    ] {
        let path = std::path::PathBuf::from(format!(
            "{}/../policies/{file}.onnx",
            env!("CARGO_MANIFEST_DIR")
        ));
        let args = mrta_policy::cli::BenchArgs {
            decisions: 8,
            policy: Some(path.clone()),
            preset: Preset::Bigcam,
            tasks: 30,
            robots: 4,
            seed: 2,
            ops: file.starts_with("capam"),
            repeat: if file.starts_with("bigcam") { 3 } else { 0 },
        };
        let text = mrta_policy::tools::bench_file(&path, &args).expect("bench");
        let ran: usize = text
            .split(" of them ran the model")
            .next()
            .and_then(|head| head.rsplit(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("{file}: no count of decisions run:\n{text}"));
        assert!(ran > 0 && text.contains("bigcam 30x4 seed 2"), "{text}");
        for stage in ["features", "inference", select, "policy"] {
            let line = text
                .lines()
                .find(|l| l.starts_with(stage) && l.contains(" median "))
                .unwrap_or_else(|| panic!("{file}: no {stage} line:\n{text}"));
            let ms: f64 = line
                .split_whitespace()
                .nth(2)
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("{file}: {line:?}"));
            assert!(ms > 0.0 && ms.is_finite(), "{file}: {line}");
        }
        // --repeat: each decision's inference that many more times, their median.
        let warm = text
            .lines()
            .find(|l| l.starts_with("inference, warm: median "));
        if args.repeat > 0 {
            let line = warm.unwrap_or_else(|| panic!("{file}: no warm line:\n{text}"));
            let words: Vec<&str> = line.split_whitespace().collect();
            let ms: f64 = words[3].parse().unwrap_or_else(|_| panic!("{line:?}"));
            assert!(ms > 0.0 && ms.is_finite(), "{line}");
            assert_eq!(words[6], (ran * args.repeat).to_string(), "{line}");
        } else {
            assert!(warm.is_none(), "{text}");
        }
        if args.ops {
            // The profile names the plan's operators, the matrix products among them.
            assert!(
                text.contains("op by op: ") && text.contains("slowest nodes"),
                "{text}"
            );
            assert!(
                text.to_lowercase().contains("matmul") || text.contains("Einsum"),
                "{text}"
            );
        }
    }
    // A missing file is named.
    let missing = std::path::PathBuf::from("no-such-policy.onnx");
    let args = mrta_policy::cli::BenchArgs {
        decisions: 1,
        policy: Some(missing.clone()),
        preset: Preset::Bigcam,
        tasks: 5,
        robots: 1,
        seed: 0,
        ops: false,
        repeat: 0,
    };
    let err = mrta_policy::tools::bench_file(&missing, &args).expect_err("no file");
    assert!(
        format!("{err:#}").contains("no-such-policy.onnx"),
        "{err:#}"
    );
}

/// The decision log of an episode of `env` with the policy file at `path` on every robot.
fn log_of(env: &mrta_common::env::Env, path: &std::path::Path) -> Vec<Decision> {
    let spec =
        PolicySpec::parse(path.to_str().expect("utf-8"), Sampling::default()).expect("loads");
    let brains: Vec<RobotBrain> = (0..env.robots)
        .map(|k| RobotBrain::new(env, k, spec.instantiate(0, k)))
        .collect();
    mrta_common::local::run(env, brains, &mut Quiet).decisions
}

#[test]
fn a_resized_file_is_the_same_network_at_other_sizes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let shipped = std::path::PathBuf::from(format!(
        "{}/../policies/capam-ppo-50x6.onnx",
        env!("CARGO_MANIFEST_DIR")
    ));
    let same = dir.path().join("same.onnx");
    let dynamic = dir.path().join("dynamic.onnx");
    let resize = |t, r, out: &std::path::Path| {
        mrta_policy::tools::resize(&shipped, Some(t), Some(r), None, out).expect("resize")
    };
    resize(Size::Fixed(50), Size::Fixed(6), &same);
    resize(Size::Dynamic, Size::Dynamic, &dynamic);
    // At its own size the resized file decides as the shipped one, decision for decision.
    let env = small_env(Preset::Bigcam, 60, 6, 11);
    assert_eq!(log_of(&env, &same), log_of(&env, &shipped));
    // Dynamic: the same weights (bit for bit) and card, other sizes; on a world within 50 x 6
    // it sees what the fixed file sees (padding is masked), so it decides alike too.
    let read = |p: &std::path::Path| {
        let (m, _) = mrta_policy::tools::read_model(p).expect("onnx");
        mrta_policy::tools::trained_weights(&m).expect("trained")
    };
    let a = read(&shipped);
    let b = read(&dynamic);
    let (s0, w0) = (a.spec, a.weights);
    let (s1, w1, meta) = (b.spec, b.weights, b.metadata);
    assert_eq!(w0, w1, "the weights");
    assert_eq!((s0.arch, s0.hyper), (s1.arch, s1.hyper));
    assert_eq!((s1.tasks, s1.robots), (Size::Dynamic, Size::Dynamic));
    assert!(meta.iter().any(|(k, v)| k == "mrta.resized_from"
        && v.contains("capam-ppo-50x6.onnx")
        && v.contains("50 x 6")));
    assert!(
        meta.iter().any(|(k, _)| k == "mrta.train.command"),
        "the card is kept"
    );
    let small = small_env(Preset::Bigcam, 30, 4, 12);
    assert_eq!(log_of(&small, &dynamic), log_of(&small, &shipped));
    // At its own size and architecture it is the file written again (this build's graph form):
    // the same weights, the card naming the source by sha256.
    let again = read(&same);
    assert_eq!(again.weights, w0, "the weights");
    let sha = mrta_common::files::sha256_hex(&std::fs::read(&shipped).expect("read"));
    assert!(
        again
            .metadata
            .iter()
            .any(|(k, v)| k == "mrta.rewritten_from" && v.contains(&sha)),
        "{:?}",
        again.metadata
    );
    assert!(!again.metadata.iter().any(|(k, _)| k == "mrta.resized_from"));
    // A file without a learned architecture is refused, naming what is missing.
    let expert = std::path::PathBuf::from(format!(
        "{}/../policies/expert-incentive-bigcam.onnx",
        env!("CARGO_MANIFEST_DIR")
    ));
    let err = mrta_policy::tools::resize(&expert, None, Some(Size::Dynamic), None, &same)
        .expect_err("no learned architecture");
    assert!(format!("{err:#}").contains("mrta.arch"), "{err:#}");
}

/// The residual kind (docs/policy-contract.md): an untrained `bigcam-residual` file (and a
/// `bigcam-residual-centred` one) outputs a
/// log factor of exactly 0, so with a crop far smaller than the world (8 tasks x 3 robots in
/// worlds of up to 60 x 9, the rest of the bigraph on the expert's weights) it decides as the
/// expert, decision for decision, with unlimited and with limited communication; a file whose
/// factor is not 0 on the crop decides otherwise in some episode.
#[test]
fn an_untrained_residual_file_decides_as_the_expert() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = |arch: Arch| {
        let spec = ArchSpec {
            arch,
            hyper: tiny(),
            tasks: Size::Fixed(8),
            robots: Size::Fixed(3),
            task_graph: mrta_policy::contract::TaskGraph::Feature,
            seed: 4,
        };
        let path = write(
            dir.path(),
            &format!("{}.onnx", arch.name()),
            &arch::build(&spec).expect("build"),
        );
        let model = LoadedModel::load(&path).expect("a residual file loads");
        assert_eq!(model.contract.kind, mrta_policy::contract::Kind::Residual);
        path
    };
    let path = file(Arch::BigCamResidual);
    let centred = file(Arch::BigCamResidualCentred);
    let mut envs = vec![];
    for (preset, tasks, robots, seed) in [
        (Preset::Bigcam, 60, 9, 1),
        (Preset::Bigcam, 30, 4, 2),
        (Preset::Capamtd, 50, 7, 3),
        (Preset::Bigcam, 6, 2, 4),
    ] {
        let env = small_env(preset, tasks, robots, seed);
        let expert = run_builtin(&env, BuiltinPolicy::Expert, 0);
        for file in [&path, &centred] {
            let spec = PolicySpec::parse(file.to_str().expect("utf-8"), Sampling::default())
                .expect("spec");
            let (log, fallbacks) = run(&env, &spec, 0);
            assert_eq!(fallbacks, 0);
            assert_eq!(
                log,
                expert,
                "{} {preset:?} {tasks}x{robots}",
                file.display()
            );
        }
        envs.push(env);
    }
    // A constant log factor of -1 on every fed edge: the crop's edges weigh less than the
    // rest of the bigraph's, and some decision changes.
    let mut b = GraphBuilder::new(0);
    let one = Dim::Fixed(1);
    let (t, r) = (Dim::Fixed(8), Dim::Fixed(3));
    let rf = b.input("robot_features", &[one.clone(), r.clone(), Dim::Fixed(5)]);
    let tf = b.input("task_features", &[one.clone(), t.clone(), Dim::Fixed(4)]);
    let a = b.slice(&rf, 2, 0, 1); // [1, R, 1]
    let c = b.slice(&tf, 2, 0, 1); // [1, T, 1]
    let c = b.transpose(&c, &[0, 2, 1]); // [1, 1, T]
    let zero_a = b.mul_scalar(&a, 0.0);
    let zero_c = b.mul_scalar(&c, 0.0);
    let grid = b.add(&zero_a, &zero_c); // [1, R, T] of 0
    let lf = b.add_scalar(&grid, -1.0);
    b.output(&lf, "log_factor", &[one, r, t]);
    let meta = writer::Meta {
        tasks: Size::Fixed(8),
        robots: Size::Fixed(3),
        ..meta(mrta_policy::contract::Kind::Residual)
    };
    let shrink = write(dir.path(), "shrink.onnx", &b.finish("shrink", &meta));
    let shrink_spec =
        PolicySpec::parse(shrink.to_str().expect("utf-8"), Sampling::default()).expect("spec");
    assert!(
        envs.iter().any(|env| {
            run(env, &shrink_spec, 0).0 != run_builtin(env, BuiltinPolicy::Expert, 0)
        }),
        "a factor of 1/e on the crop changes some decision"
    );
    // --sample needs log_factor_std: the untrained file has it and draws, seeded.
    let sampled = PolicySpec::parse(
        path.to_str().expect("utf-8"),
        Sampling {
            sample: true,
            epsilon: 1.0,
        },
    )
    .expect("spec");
    let env = &envs[0];
    assert_eq!(run(env, &sampled, 3), run(env, &sampled, 3));
    let err = PolicySpec::parse(
        shrink.to_str().expect("utf-8"),
        Sampling {
            sample: true,
            epsilon: 1.0,
        },
    )
    .expect_err("no log_factor_std");
    assert!(format!("{err}").contains("log_factor_std"), "{err}");
}

/// `capam-busy` (ours): the shipped CapAM PPO weights written again under the busy
/// architecture never wait at home where they could serve. In worlds of at most 50 tasks
/// (every open task is fed to the 50-task crop) a wait, which SPEC 4 makes of "no task" at
/// home while some task is feasible, never happens, where the plain file waits; returns to the
/// depot (the same "no task" entry away from home) still happen; and outside home states it
/// decides as the plain file (its first decision that differs is a wait of the plain one).
#[test]
fn a_busy_capam_never_waits_at_home_where_it_could_serve() {
    let dir = tempfile::tempdir().expect("tempdir");
    let shipped = std::path::PathBuf::from(format!(
        "{}/../policies/capam-ppo-50x6.onnx",
        env!("CARGO_MANIFEST_DIR")
    ));
    let busy = dir.path().join("busy.onnx");
    let said = mrta_policy::tools::resize(&shipped, None, None, Some(Arch::CapAmBusy), &busy)
        .expect("resize");
    assert!(said.contains("capam-busy"), "{said}");
    let (m, _) = mrta_policy::tools::read_model(&busy).expect("onnx");
    let t = mrta_policy::tools::trained_weights(&m).expect("trained");
    assert_eq!(t.spec.arch, Arch::CapAmBusy);
    let card = |k: &str| {
        t.metadata
            .iter()
            .rev()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.clone())
    };
    assert_eq!(
        card("mrta.name").as_deref(),
        Some("busy"),
        "named after the new file"
    );
    let said = card("mrta.description").unwrap_or_default();
    assert!(said.contains("run as capam-busy"), "{said}");
    let from = card("mrta.resized_from").unwrap_or_default();
    assert!(
        from.contains("capam-ppo-50x6.onnx") && from.contains("as capam-busy"),
        "{from}"
    );
    assert_eq!(
        (t.spec.tasks, t.spec.robots),
        (Size::Fixed(50), Size::Fixed(6))
    );
    let count = |log: &[Decision], what: &str| log.iter().filter(|d| d.action == what).count();
    let (mut plain_waits, mut busy_depots) = (0, 0);
    for seed in 0..4 {
        let env = small_env(Preset::Bigcam, 40, 12, 30 + seed);
        let plain = log_of(&env, &shipped);
        let with = log_of(&env, &busy);
        assert_eq!(
            count(&with, "wait"),
            0,
            "seed {seed}: the busy file waited at home"
        );
        plain_waits += count(&plain, "wait");
        busy_depots += count(&with, "depot");
        if let Some(k) = (0..plain.len().min(with.len())).find(|&k| plain[k] != with[k]) {
            assert_eq!(plain[k].action, "wait", "seed {seed}: first difference {k}");
        }
    }
    assert!(
        plain_waits > 0,
        "the plain file never waited: the worlds test nothing"
    );
    assert!(
        busy_depots > 0,
        "the busy file never went back to the depot"
    );
    // Of dynamic size (the mask's task entries are sliced to the end of an axis of unknown
    // length), on a world within 50 x 6 it decides as the fixed file.
    let dynamic = dir.path().join("busy-dynamic.onnx");
    mrta_policy::tools::resize(
        &busy,
        Some(Size::Dynamic),
        Some(Size::Dynamic),
        None,
        &dynamic,
    )
    .expect("resize");
    let small = small_env(Preset::Bigcam, 30, 5, 40);
    assert_eq!(log_of(&small, &dynamic), log_of(&small, &busy));
    // Another architecture's weights are refused under it, naming both.
    let bigcam = std::path::PathBuf::from(format!(
        "{}/../policies/bigcam-ppo-50x6.onnx",
        env!("CARGO_MANIFEST_DIR")
    ));
    let err = mrta_policy::tools::resize(&bigcam, None, None, Some(Arch::CapAmBusy), &busy)
        .expect_err("other parameters");
    assert!(
        format!("{err:#}").contains("bigcam") && format!("{err:#}").contains("capam-busy"),
        "{err:#}"
    );
}

#[test]
fn an_averaged_file_holds_the_weighted_mean_of_the_parameters() {
    let dir = tempfile::tempdir().expect("tempdir");
    let shipped = |name: &str| {
        std::path::PathBuf::from(format!(
            "{}/../policies/{name}.onnx",
            env!("CARGO_MANIFEST_DIR")
        ))
    };
    let (ppo, imitation) = (shipped("capam-ppo-50x6"), shipped("capam-imitation-50x6"));
    let read = |p: &std::path::Path| {
        let (m, _) = mrta_policy::tools::read_model(p).expect("onnx");
        mrta_policy::tools::trained_weights(&m).expect("trained")
    };
    // A file averaged with itself is that file: the same weights bit for bit, the same decisions.
    let same = dir.path().join("same.onnx");
    mrta_policy::tools::average(&[ppo.clone(), ppo.clone()], None, &same).expect("average");
    assert_eq!(read(&same).weights, read(&ppo).weights);
    let env = small_env(Preset::Bigcam, 60, 6, 11);
    assert_eq!(log_of(&env, &same), log_of(&env, &ppo));
    // Weights 1 and 3: a quarter of the first and three quarters of the second, each
    // parameter rounded once from f64.
    let mean = dir.path().join("soup.onnx");
    let text =
        mrta_policy::tools::average(&[ppo.clone(), imitation.clone()], Some(&[1.0, 3.0]), &mean)
            .expect("average");
    assert!(
        text.contains("the mean of 2 files of capam 50 x 6"),
        "{text}"
    );
    let (a, b, m) = (read(&ppo), read(&imitation), read(&mean));
    assert_ne!(a.weights, b.weights, "two different files");
    for ((wa, wb), wm) in a.weights.iter().zip(&b.weights).zip(&m.weights) {
        for ((x, y), z) in wa.iter().zip(wb).zip(wm) {
            assert_eq!(*z, (0.25 * f64::from(*x) + 0.75 * f64::from(*y)) as f32);
        }
    }
    assert_eq!((m.spec.arch, m.spec.hyper), (a.spec.arch, a.spec.hyper));
    let card = |k: &str| {
        m.metadata
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    };
    let from = card("mrta.averaged_from");
    let sha =
        |p: &std::path::Path| mrta_common::files::sha256_hex(&std::fs::read(p).expect("read"));
    assert!(
        from.contains(&format!(
            "capam-ppo-50x6.onnx (sha256 {}) x 0.2500",
            sha(&ppo)
        )) && from.contains(&format!(
            "capam-imitation-50x6.onnx (sha256 {}) x 0.7500",
            sha(&imitation)
        )),
        "{from}"
    );
    assert_eq!(card("mrta.name"), "soup");
    assert!(
        !card("mrta.train.command").is_empty(),
        "the first file's card is kept"
    );
    assert!(
        card("mrta.description")
            .starts_with("the element-wise weighted mean of the parameters of 2 files"),
        "{}",
        card("mrta.description")
    );
    assert!(
        m.metadata.iter().all(|(k, _)| k != "mrta.train.held_out"),
        "the first file's held-out figures measured other weights"
    );
    assert!(a.metadata.iter().any(|(k, _)| k == "mrta.train.held_out"));
    // Refused, and nothing written: another network, weights that are not one positive
    // number per file.
    let out = dir.path().join("refused.onnx");
    let bigcam = shipped("bigcam-ppo-50x6");
    let err = mrta_policy::tools::average(&[ppo.clone(), bigcam], None, &out).expect_err("refused");
    assert!(format!("{err:#}").contains("another network"), "{err:#}");
    for bad in [&[1.0, -1.0][..], &[1.0][..], &[1.0, f64::NAN][..]] {
        let err = mrta_policy::tools::average(&[ppo.clone(), imitation.clone()], Some(bad), &out)
            .expect_err("refused");
        assert!(format!("{err:#}").contains("--weights"), "{err:#}");
    }
    assert!(!out.exists());
}
