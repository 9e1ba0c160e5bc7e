//! `mrta policy inspect`, `mrta policy write` and `mrta policy bench`, as functions the CLI
//! calls. Measuring compute time is the one use of the wall clock here.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

use anyhow::Context;
use mrta_common::decision::{Policy, View, Workspace};
use mrta_common::env::Env;
use mrta_common::knowledge::Knowledge;
use mrta_common::local::LocalEngine;
use mrta_common::measure::{median, timed, DecisionTimer};
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;
use mrta_common::world::RobotState;
use tract_onnx::pb;
use tract_onnx::prelude::*;

use crate::arch::{self, Arch, ArchSpec, Hyper};
use crate::contract::{expected_shape, Kind, Size};
use crate::features::Features;
use crate::model::LoadedModel;
use crate::onnx_policy::{OnnxPolicy, Sampling, StageTimes};
use crate::writer;

fn size_or(s: Size, default: usize) -> usize {
    match s {
        Size::Fixed(n) => n,
        Size::Dynamic => default,
    }
}

/// `mrta policy inspect FILE`: metadata, inputs, outputs, parameter count, and a test
/// inference on a bigcam scenario of the file's size (50 x 6 where dynamic).
pub fn inspect(path: &Path) -> anyhow::Result<String> {
    let model = Arc::new(LoadedModel::load(path)?);
    let c = &model.contract;
    let mut s = String::new();
    writeln!(s, "policy file  {}", model.source)?;
    writeln!(s, "sha256       {}", model.sha256)?;
    writeln!(s, "contract     1 (docs/policy-contract.md)")?;
    writeln!(s, "kind         {}", c.kind.name())?;
    writeln!(s, "tasks        {}", c.tasks)?;
    writeln!(s, "robots       {}", c.robots)?;
    writeln!(s, "task_graph   {}", c.task_graph.name())?;
    writeln!(s, "name         {}", c.name)?;
    writeln!(s, "description  {}", c.description)?;
    writeln!(s, "trained_on   {}", c.trained_on)?;
    for (k, v) in &c.metadata {
        if !k.starts_with("mrta.")
            || !matches!(
                k.as_str(),
                "mrta.contract"
                    | "mrta.kind"
                    | "mrta.tasks"
                    | "mrta.robots"
                    | "mrta.task_graph"
                    | "mrta.name"
                    | "mrta.description"
                    | "mrta.trained_on"
            )
        {
            writeln!(s, "{k:<12} {v}")?;
        }
    }
    writeln!(s, "parameters   {}", model.parameters)?;
    writeln!(s, "inputs")?;
    for i in &model.interface.inputs {
        writeln!(s, "  {:<15} {}", i.name(), expected_shape(i.shape(), c))?;
    }
    writeln!(s, "outputs")?;
    for o in &model.interface.outputs {
        writeln!(s, "  {:<15} {}", o.name(), expected_shape(o.shape(), c))?;
    }
    // A test inference: robot 0's first decision in a bigcam scenario.
    at_first_decision(c, |view, ws| inspect_decision(&mut s, &model, view, ws))?;
    Ok(s)
}

/// Calls `f` at robot 0's first decision (t = 0) of the bigcam scenario of seed 0 at the sizes
/// of `c` (50 x 6 where dynamic), with the workspace prepared and its rows built.
fn at_first_decision<T>(
    c: &crate::contract::Contract,
    f: impl FnOnce(&View<'_>, &mut Workspace) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let tasks = size_or(c.tasks, 50);
    let robots = size_or(c.robots, 6) as u32;
    let env = Env::new(&Preset::Bigcam.generate(tasks, robots, 0));
    let know = Knowledge::initial(&env);
    let own = RobotState::start(&env, 0);
    let view = View {
        env: &env,
        me: 0,
        t: 0.0,
        know: &know,
        own: &own,
    };
    let mut ws = Workspace::with_capacity(env.robots as usize, env.num_tasks());
    ws.prepare(&view);
    ws.build_rows(&view);
    f(&view, &mut ws)
}

/// The model's input tensors at `view`.
fn model_inputs(
    model: &LoadedModel,
    view: &View<'_>,
    ws: &Workspace,
) -> anyhow::Result<TVec<TValue>> {
    let mut feats = Features::default();
    feats.select(&model.contract, view, ws);
    let mut inputs: TVec<TValue> = tvec![];
    for &i in &model.interface.inputs {
        inputs.push(feats.tensor(i, view, ws)?.into_tvalue());
    }
    Ok(inputs)
}

/// inspect's test inference and decision, written to `s`.
fn inspect_decision(
    s: &mut String,
    model: &Arc<LoadedModel>,
    view: &View<'_>,
    ws: &mut Workspace,
) -> anyhow::Result<()> {
    let (tasks, robots) = (view.env.num_tasks(), view.env.robots);
    let inputs = model_inputs(model, view, ws)?;
    let mut state = model.spawn()?;
    let (outputs, first) = timed(|| state.run(inputs));
    let outputs = outputs.context("test inference failed")?;
    writeln!(
        s,
        "test inference on a bigcam scenario, {tasks} tasks x {robots} robots, seed 0, robot 0 at t = 0 ({:.2} ms):",
        first * 1e3
    )?;
    for (o, v) in model.interface.outputs.iter().zip(&outputs) {
        let vals = v.try_as_plain_ram()?.as_slice::<f32>()?.to_vec();
        let finite: Vec<f32> = vals.iter().copied().filter(|x| x.is_finite()).collect();
        let lo = finite.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = finite.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        writeln!(
            s,
            "  {:<15} shape {:?}, {} values, {} not finite, min {lo}, max {hi}",
            o.name(),
            v.shape(),
            vals.len(),
            vals.len() - finite.len()
        )?;
    }
    let mut policy = OnnxPolicy::new(
        model.clone(),
        "inspect".into(),
        0,
        0,
        Sampling::default(),
        Arc::new(AtomicU64::new(0)),
    );
    ws.prepare(view);
    let choice = policy.choose(view, ws);
    writeln!(
        s,
        "  decision: {}{}",
        match choice {
            Some(i) => format!("task {i}"),
            None => "no task".to_string(),
        },
        if policy.fallbacks() > 0 {
            " (fell back to the expert rule)"
        } else {
            ""
        }
    )?;
    Ok(())
}

/// What `mrta policy write` writes.
#[derive(Clone, Debug)]
pub enum WriteWhat {
    Arch(ArchSpec),
    Expert {
        constants: arch::expert::ExpertConstants,
        tasks: Size,
        robots: Size,
    },
}

/// `mrta policy write`: writes the file, checks that it loads, returns a summary line.
pub fn write(what: &WriteWhat, out: &Path) -> anyhow::Result<String> {
    let model = match what {
        WriteWhat::Arch(spec) => arch::build(spec).map_err(|e| anyhow::anyhow!("{e}"))?,
        WriteWhat::Expert {
            constants,
            tasks,
            robots,
        } => arch::expert::build(constants, *tasks, *robots),
    };
    let bytes = writer::encode(&model);
    let loaded = LoadedModel::from_bytes(&bytes, &out.display().to_string())
        .context("the written model does not load (a bug)")?;
    writer::write(&model, out)?;
    Ok(format!(
        "wrote {} ({} bytes, {} parameters, kind {}, tasks {}, robots {}): {}",
        out.display(),
        bytes.len(),
        loaded.parameters,
        loaded.contract.kind.name(),
        loaded.contract.tasks,
        loaded.contract.robots,
        loaded.contract.description
    ))
}

/// One benchmark line's result.
#[derive(Clone, Debug)]
pub struct BenchLine {
    pub label: String,
    pub tasks: usize,
    pub robots: u32,
    pub decisions: usize,
    /// Median wall time of a whole decision (features, inference, matching / argmax), s.
    pub median_s: f64,
    /// Decisions that fell back to the expert rule (warm-up included).
    pub fallbacks: u64,
}

/// Median decision time of `model` over the first `decisions` decisions of a bigcam episode.
pub fn bench_model(
    model: &Arc<LoadedModel>,
    tasks: usize,
    robots: u32,
    decisions: usize,
) -> anyhow::Result<BenchLine> {
    let env = Env::new(&Preset::Bigcam.generate(tasks, robots, 1));
    let (mut seconds, fallbacks) = time_decisions(model, &env, decisions, None);
    Ok(BenchLine {
        label: model.contract.name.clone(),
        tasks,
        robots,
        decisions: seconds.len(),
        median_s: median(&mut seconds),
        fallbacks,
    })
}

/// `model` on every robot of a local episode of `env`: the compute time of up to `decisions`
/// decisions after each robot's first (a warm-up that sizes buffers and tract's states), and
/// the fallbacks. With `stages`, each policy records its stage times there, from the first
/// measured decision on (what the warm-up left is replaced by `stages`' value at the start).
fn time_decisions(
    model: &Arc<LoadedModel>,
    env: &Env,
    decisions: usize,
    stages: Option<(&Arc<std::sync::Mutex<StageTimes>>, StageTimes)>,
) -> (Vec<f64>, u64) {
    let total = Arc::new(AtomicU64::new(0));
    let brains: Vec<RobotBrain> = (0..env.robots)
        .map(|k| {
            let mut p = OnnxPolicy::new(
                model.clone(),
                "bench".into(),
                1,
                k,
                Sampling::default(),
                total.clone(),
            );
            if let Some((st, _)) = &stages {
                p.time_stages(Arc::clone(st));
            }
            RobotBrain::new(env, k, Box::new(p))
        })
        .collect();
    let mut engine = LocalEngine::new(env, brains);
    let mut timer = DecisionTimer::default();
    timer.seconds.reserve(decisions);
    let mut warm = 0;
    while warm < env.robots as usize && engine.step(&mut timer) {
        warm += 1;
    }
    timer.seconds.clear();
    if let Some((st, start)) = stages {
        *st.lock().unwrap_or_else(|e| e.into_inner()) = start;
    }
    while timer.seconds.len() < decisions && engine.step(&mut timer) {}
    (
        timer.seconds,
        total.load(std::sync::atomic::Ordering::Relaxed),
    )
}

/// `mrta policy bench --policy FILE`: the file's decisions on a generated scenario, each split
/// into its stages (medians over the decisions after each robot's first).
pub fn bench_file(path: &Path, args: &crate::cli::BenchArgs) -> anyhow::Result<String> {
    let model = Arc::new(LoadedModel::load(path).with_context(|| path.display().to_string())?);
    if args.tasks == 0 || args.robots == 0 || args.decisions == 0 {
        anyhow::bail!("--tasks, --robots and --decisions must be >= 1");
    }
    let env = Env::new(&args.preset.generate(args.tasks, args.robots, args.seed));
    let stages = Arc::new(std::sync::Mutex::new(StageTimes::default()));
    let start = StageTimes {
        by_node: args.ops.then(Vec::new),
        repeat: args.repeat,
        ..StageTimes::default()
    };
    let (seconds, fallbacks) = time_decisions(&model, &env, args.decisions, Some((&stages, start)));
    let mut st = stages.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut s = String::new();
    writeln!(s, "policy file {} (sha256 {})", model.source, model.sha256)?;
    writeln!(
        s,
        "scenario    {} {}x{} seed {}; {} decisions after each robot's first, {} of them ran the model; {} fallbacks",
        args.preset,
        args.tasks,
        args.robots,
        args.seed,
        seconds.len(),
        st.inference.len(),
        fallbacks
    )?;
    let what = match model.contract.kind {
        Kind::Incentive | Kind::Residual => "matching",
        Kind::Direct => "argmax",
    };
    let mut sums: Vec<f64> = (0..st.inference.len())
        .map(|i| st.features[i] + st.inference[i] + st.select[i])
        .collect();
    for (label, values) in [
        ("features", &mut st.features),
        ("inference", &mut st.inference),
        (what, &mut st.select),
        ("policy", &mut sums),
    ] {
        writeln!(s, "{label:<9} median {:.3} ms", median(values) * 1e3)?;
    }
    writeln!(
        s,
        "(over the decisions that ran the model; features: the crop and the input tensors; \
         inference: tract's run; {what}: from the outputs to the choice; policy: the three)"
    )?;
    if !st.warm.is_empty() {
        writeln!(
            s,
            "inference, warm: median {:.3} ms over {} runs ({} more runs of each decision's \
             inputs right after its own, as the peer's loop)",
            median(&mut st.warm) * 1e3,
            st.warm.len(),
            args.repeat
        )?;
    }
    if let Some(nodes) = &st.by_node {
        write_op_profile(&mut s, nodes, st.inference.len())?;
    }
    Ok(s)
}

/// Where the inference's time goes: per operator, then the slowest nodes (ms per run).
fn write_op_profile(
    s: &mut String,
    nodes: &[crate::onnx_policy::NodeTime],
    runs: usize,
) -> anyhow::Result<()> {
    let runs = runs.max(1) as f64;
    let total: f64 = nodes.iter().map(|n| n.seconds).sum();
    let mut by_op: std::collections::BTreeMap<&str, (f64, usize)> = Default::default();
    for n in nodes.iter().filter(|n| n.runs > 0) {
        let e = by_op.entry(n.op.as_str()).or_default();
        e.0 += n.seconds;
        e.1 += 1;
    }
    let mut ops: Vec<_> = by_op.into_iter().collect();
    ops.sort_by(|a, b| b.1 .0.total_cmp(&a.1 .0));
    writeln!(
        s,
        "\nop by op: {:.3} ms per inference (mean) in {} nodes (timed one by one)",
        total / runs * 1e3,
        nodes.iter().filter(|n| n.runs > 0).count()
    )?;
    writeln!(
        s,
        "{:<28} {:>6} {:>10} {:>7}",
        "operator", "nodes", "ms / run", "share"
    )?;
    for (op, (secs, count)) in &ops {
        writeln!(
            s,
            "{op:<28} {count:>6} {:>10.4} {:>6.1}%",
            secs / runs * 1e3,
            100.0 * secs / total.max(f64::MIN_POSITIVE)
        )?;
    }
    let mut slow: Vec<_> = nodes.iter().filter(|n| n.runs > 0).collect();
    slow.sort_by(|a, b| b.seconds.total_cmp(&a.seconds));
    writeln!(s, "\nslowest nodes")?;
    for n in slow.iter().take(12) {
        writeln!(
            s,
            "{:>10.4} ms  {:<24} {}",
            n.seconds / runs * 1e3,
            n.op,
            n.node
        )?;
    }
    Ok(())
}

/// A policy file's ONNX model (without the contract's checks) and its bytes.
pub fn read_model(file: &Path) -> anyhow::Result<(pb::ModelProto, Vec<u8>)> {
    let bytes =
        mrta_common::files::read_bounded(file, mrta_common::files::POLICY_FILE_MAX, "policy file")?;
    let model = <pb::ModelProto as prost::Message>::decode(&bytes[..])
        .map_err(|e| anyhow::anyhow!("{}: not an ONNX model: {e}", file.display()))?;
    Ok((model, bytes))
}

/// A trained file's network: its architecture (at the file's sizes), its parameters in
/// creation order, and its metadata.
#[derive(Debug, Clone)]
pub struct Trained {
    pub spec: ArchSpec,
    pub weights: Vec<Vec<f32>>,
    pub metadata: Vec<(String, String)>,
}

/// The trained parameters of a file written by this project's writer (`w_N` and `b_N`
/// initializers, in creation order) with its architecture, or why it has none.
pub fn trained_weights(model: &pb::ModelProto) -> anyhow::Result<Trained> {
    let contract = crate::contract::read_contract(model)?;
    let meta = |k: &str| {
        contract
            .metadata
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.clone())
    };
    let arch = meta("mrta.arch")
        .and_then(|a| Arch::parse(&a))
        .with_context(|| format!("no learned architecture in mrta.arch ({})", Arch::names()))?;
    let hyper: Hyper = serde_json::from_str(&meta("mrta.hyper").context("no mrta.hyper")?)
        .context("mrta.hyper")?;
    let graph = model.graph.as_ref().context("no graph")?;
    let is_param = |name: &str| {
        name.split_once('_').is_some_and(|(stem, n)| {
            (stem == "w" || stem == "b") && !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())
        })
    };
    let weights: Vec<Vec<f32>> = graph
        .initializer
        .iter()
        .filter(|t| is_param(&t.name))
        .map(|t| {
            if !t.float_data.is_empty() {
                t.float_data.clone()
            } else {
                t.raw_data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect()
            }
        })
        .collect();
    let spec = ArchSpec {
        arch,
        hyper,
        tasks: contract.tasks,
        robots: contract.robots,
        task_graph: contract.task_graph,
        seed: 0,
    };
    Ok(Trained {
        spec,
        weights,
        metadata: contract.metadata,
    })
}

/// `mrta policy resize`: `file`'s trained network built again for `tasks` x `robots` (the
/// architectures do not depend on the sizes) and under `arch` (one with the same parameters),
/// each the file's own where `None`; its model card kept with the new sizes and architecture
/// and a line saying where it came from.
/// The card keys a rewritten file takes from its source: all but those the writer sets from the
/// network itself (and `also_skip`), each value through `edit(key, value)`.
fn carry_card(
    model: &mut pb::ModelProto,
    metadata: &[(String, String)],
    also_skip: &[&str],
    edit: impl Fn(&str, &str) -> String,
) {
    const OWN: [&str; 5] = [
        "mrta.tasks",
        "mrta.robots",
        "mrta.contract",
        "mrta.kind",
        "mrta.arch",
    ];
    for (key, value) in metadata {
        if !OWN.contains(&key.as_str()) && !also_skip.contains(&key.as_str()) {
            writer::set_meta(model, key, &edit(key, value));
        }
    }
}

/// Names a rewritten file after `out` (the source's name may name its sizes), checks that it
/// loads and writes it; returns its size in bytes.
fn finish_rewrite(mut model: pb::ModelProto, out: &Path, what: &str) -> anyhow::Result<usize> {
    if let Some(stem) = mrta_common::files::file_stem(out) {
        writer::set_meta(&mut model, "mrta.name", &stem);
    }
    let encoded = writer::encode(&model);
    LoadedModel::from_bytes(&encoded, &out.display().to_string())
        .with_context(|| format!("the {what} model does not load (a bug)"))?;
    writer::write(&model, out)?;
    Ok(encoded.len())
}

/// `mrta policy average FILES --out F`: the element-wise weighted mean of the trained
/// parameters of `files` (one network: architecture, hyperparameters, sizes, task graph and
/// every parameter's shape alike), computed in f64 and rounded once to f32. `weights` (one per
/// file, positive) are scaled to sum to 1; `None` weighs the files alike. The card is the first
/// file's, renamed after `out`, with `mrta.averaged_from`, its description prefixed with what
/// the file is, and without its held-out figures (`mrta.train.held_out` measured the first
/// file's weights, not these).
pub fn average(files: &[PathBuf], weights: Option<&[f64]>, out: &Path) -> anyhow::Result<String> {
    anyhow::ensure!(files.len() >= 2, "give two or more files to average");
    let weights: Vec<f64> = match weights {
        None => vec![1.0; files.len()],
        Some(w) => {
            anyhow::ensure!(
                w.len() == files.len(),
                "--weights has {} values for {} files",
                w.len(),
                files.len()
            );
            if let Some(bad) = w.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                anyhow::bail!("--weights: {bad} is not a positive number");
            }
            w.to_vec()
        }
    };
    let total: f64 = weights.iter().sum();
    let weights: Vec<f64> = weights.iter().map(|w| w / total).collect();
    let mut read = Vec::with_capacity(files.len());
    for file in files {
        let (model, bytes) = read_model(file)?;
        let trained = trained_weights(&model).with_context(|| format!("{}", file.display()))?;
        read.push((trained, mrta_common::files::sha256_hex(&bytes)));
    }
    let (first, _) = &read[0];
    let shapes = |t: &Trained| t.weights.iter().map(Vec::len).collect::<Vec<_>>();
    for ((t, _), file) in read.iter().zip(files).skip(1) {
        let (a, b) = (&first.spec, &t.spec);
        anyhow::ensure!(
            (a.arch, a.hyper, a.tasks, a.robots, a.task_graph)
                == (b.arch, b.hyper, b.tasks, b.robots, b.task_graph)
                && shapes(first) == shapes(t),
            "{} is another network than {} ({} {} x {} against {} {} x {}, or other \
             hyperparameters, task graph or parameter shapes): only files of one network average",
            file.display(),
            files[0].display(),
            b.arch.name(),
            b.tasks,
            b.robots,
            a.arch.name(),
            a.tasks,
            a.robots
        );
    }
    let mean: Vec<Vec<f32>> = (0..first.weights.len())
        .map(|p| {
            (0..first.weights[p].len())
                .map(|i| {
                    let v: f64 = read
                        .iter()
                        .zip(&weights)
                        .map(|((t, _), w)| w * f64::from(t.weights[p][i]))
                        .sum();
                    v as f32
                })
                .collect()
        })
        .collect();
    let spec = first.spec;
    let mut model = arch::build_trained(&spec, mean)
        .map_err(|e| anyhow::anyhow!("the averaged weights do not fit the network (a bug): {e}"))?;
    // The first file's card, but for its held-out figures: they measured other weights.
    carry_card(
        &mut model,
        &first.metadata,
        &["mrta.train.held_out"],
        |key, value| {
            if key == "mrta.description" {
                format!(
                    "the element-wise weighted mean of the parameters of {} files of one network \
                     (mrta.averaged_from); the first: {value}",
                    files.len()
                )
            } else {
                value.to_string()
            }
        },
    );
    let from: Vec<String> = read
        .iter()
        .zip(files)
        .zip(&weights)
        .map(|(((_, sha), file), w)| {
            format!(
                "{} (sha256 {sha}) x {w:.4}",
                mrta_common::files::file_name(file)
            )
        })
        .collect();
    writer::set_meta(
        &mut model,
        "mrta.averaged_from",
        &format!(
            "{}: the element-wise weighted mean of their parameters; mrta.train.* describe the \
             first file's run",
            from.join(", ")
        ),
    );
    let bytes = finish_rewrite(model, out, "averaged")?;
    Ok(format!(
        "wrote {} ({bytes} bytes): the mean of {} files of {} {} x {}",
        out.display(),
        files.len(),
        spec.arch.name(),
        spec.tasks,
        spec.robots
    ))
}

pub fn resize(
    file: &Path,
    tasks: Option<Size>,
    robots: Option<Size>,
    arch: Option<Arch>,
    out: &Path,
) -> anyhow::Result<String> {
    let (model, bytes) = read_model(file)?;
    let Trained {
        spec,
        weights,
        metadata,
    } = trained_weights(&model).with_context(|| format!("{}", file.display()))?;
    let (from_t, from_r, from_arch) = (spec.tasks, spec.robots, spec.arch);
    let arch = arch.unwrap_or(from_arch);
    anyhow::ensure!(
        arch.same_parameters(from_arch),
        "{}: a {} network cannot run as {} (other parameters); the architectures that share \
         their parameters are capam and capam-busy",
        file.display(),
        from_arch.name(),
        arch.name()
    );
    let (tasks, robots) = (tasks.unwrap_or(from_t), robots.unwrap_or(from_r));
    let spec = ArchSpec {
        arch,
        tasks,
        robots,
        ..spec
    };
    let mut resized = arch::build_trained(&spec, weights).map_err(|e| {
        anyhow::anyhow!(
            "{}: its weights do not fit its architecture: {e}",
            file.display()
        )
    })?;
    let sha = mrta_common::files::sha256_hex(&bytes);
    carry_card(&mut resized, &metadata, &[], |key, value| {
        if key == "mrta.description" && arch != from_arch {
            format!("{value}; run as {}: {}", arch.name(), arch.summary())
        } else {
            value.to_string()
        }
    });
    let name = mrta_common::files::file_name(file);
    if (tasks, robots, arch) == (from_t, from_r, from_arch) {
        // Written again as it was: only the graph's form can differ (this build's writer).
        writer::set_meta(
            &mut resized,
            "mrta.rewritten_from",
            &format!(
                "{name} (sha256 {sha}): the same weights, sizes and architecture, the graph as \
                 this build writes it; mrta.train.* describe the source's run"
            ),
        );
        let source = LoadedModel::from_bytes(&bytes, &file.display().to_string())?;
        let again = LoadedModel::from_bytes(&writer::encode(&resized), "the rewritten file")?;
        let gap = output_gap(&source, &again)?;
        anyhow::ensure!(
            gap <= 1e-4,
            "{}: written again, it computes other outputs (largest relative difference {gap:e} \
             at robot 0's first decision of bigcam seed 0); nothing written (a bug)",
            file.display()
        );
        let bytes = finish_rewrite(resized, out, "rewritten")?;
        return Ok(format!(
            "wrote {} ({bytes} bytes): {name} written again ({tasks} tasks x {robots} robots, \
             {}; outputs within {gap:.1e} of the source's)",
            out.display(),
            arch.name()
        ));
    }
    writer::set_meta(
        &mut resized,
        "mrta.resized_from",
        &format!(
            "{name} (sha256 {sha}, {} {from_t} x {from_r}): the same weights at {tasks} x \
             {robots}{}; mrta.train.* describe the source's run",
            from_arch.name(),
            if arch == from_arch {
                String::new()
            } else {
                format!(", as {}", arch.name())
            }
        ),
    );
    let bytes = finish_rewrite(resized, out, "resized")?;
    Ok(format!(
        "wrote {} ({bytes} bytes): {name} at {tasks} tasks x {robots} robots, {}",
        out.display(),
        arch.name()
    ))
}

/// The largest relative difference, |a - b| / (1 + |a|), between the outputs of two models of
/// one contract at robot 0's first decision of bigcam seed 0.
fn output_gap(a: &LoadedModel, b: &LoadedModel) -> anyhow::Result<f32> {
    at_first_decision(&a.contract, |view, ws| {
        let run = |m: &LoadedModel| -> anyhow::Result<Vec<Vec<f32>>> {
            let outputs = m.spawn()?.run(model_inputs(m, view, ws)?)?;
            outputs
                .iter()
                .map(|v| Ok(v.try_as_plain_ram()?.as_slice::<f32>()?.to_vec()))
                .collect()
        };
        let (x, y) = (run(a)?, run(b)?);
        anyhow::ensure!(x.len() == y.len(), "the two files have other outputs");
        let mut gap = 0f32;
        for (u, v) in x.iter().zip(&y) {
            anyhow::ensure!(
                u.len() == v.len(),
                "the two files' outputs have other sizes"
            );
            for (p, q) in u.iter().zip(v) {
                if p == q || (p.is_nan() && q.is_nan()) {
                    continue;
                }
                if !(p.is_finite() && q.is_finite()) {
                    return Ok(f32::INFINITY);
                }
                gap = gap.max((p - q).abs() / (1.0 + p.abs()));
            }
        }
        Ok(gap)
    })
}

fn in_memory(spec: &ArchSpec) -> anyhow::Result<Arc<LoadedModel>> {
    let proto = arch::build(spec).map_err(|e| anyhow::anyhow!("{e}"))?;
    let label = format!("{}-{}x{}", spec.arch.name(), spec.tasks, spec.robots);
    Ok(Arc::new(LoadedModel::from_bytes(
        &writer::encode(&proto),
        &label,
    )?))
}

/// `mrta policy bench`: decision times of BiG-CAM (fixed 6x50, dynamic at 120x500) and CapAM
/// (dynamic, 50 and 500 tasks), with the BiG-CAM paper's Table I beside them.
pub fn bench(decisions: usize) -> anyhow::Result<String> {
    let hyper = Hyper::PAPER;
    let spec = |arch, tasks, robots| ArchSpec {
        arch,
        hyper,
        tasks,
        robots,
        task_graph: crate::contract::TaskGraph::Feature,
        seed: 1,
    };
    let cases = [
        (
            "BiG-CAM fixed 50x6",
            spec(Arch::BigCam, Size::Fixed(50), Size::Fixed(6)),
            50,
            6,
            "0.007 s",
        ),
        (
            "BiG-CAM dynamic",
            spec(Arch::BigCam, Size::Dynamic, Size::Dynamic),
            500,
            120,
            "0.11 s",
        ),
        (
            "CapAM dynamic",
            spec(Arch::CapAm, Size::Dynamic, Size::Dynamic),
            50,
            6,
            "0.003-0.03 s",
        ),
        (
            "CapAM dynamic",
            spec(Arch::CapAm, Size::Dynamic, Size::Dynamic),
            500,
            120,
            "0.003-0.03 s",
        ),
    ];
    let mut s = String::new();
    writeln!(
        s,
        "{:<20} {:>9} {:>9} {:>15} {:>14}",
        "policy", "tasks", "decisions", "median/decision", "paper Table I"
    )?;
    for (label, spec, tasks, robots, paper) in cases {
        let model = in_memory(&spec)?;
        let line = bench_model(&model, tasks, robots, decisions)?;
        writeln!(
            s,
            "{:<20} {:>9} {:>9} {:>12.3} ms {:>14}",
            label,
            format!("{tasks}x{robots}"),
            line.decisions,
            line.median_s * 1e3,
            paper
        )?;
    }
    Ok(s)
}

/// The kind an architecture's file has.
pub fn arch_kind(a: Arch) -> Kind {
    match a {
        Arch::BigCam => Kind::Incentive,
        Arch::BigCamResidual | Arch::BigCamResidualCentred => Kind::Residual,
        Arch::CapAm | Arch::CapAmBusy | Arch::Mlp => Kind::Direct,
    }
}
