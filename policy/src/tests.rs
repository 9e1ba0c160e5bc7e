//! Unit tests across modules: every architecture writes a file that loads and runs.

use std::sync::Arc;

use crate::arch::expert::{self, ExpertConstants};
use crate::arch::{self, Arch, ArchSpec, Hyper};
use crate::contract::Size;
use crate::model::LoadedModel;
use crate::tools;
use crate::writer;

fn load(proto: &tract_onnx::pb::ModelProto) -> Arc<LoadedModel> {
    Arc::new(LoadedModel::from_bytes(&writer::encode(proto), "test").expect("loads"))
}

#[test]
fn every_architecture_loads_and_decides() {
    let small = Hyper {
        hidden: 16,
        heads: 4,
        ..Hyper::PAPER
    };
    for arch in [Arch::BigCam, Arch::CapAm, Arch::Mlp] {
        for (tasks, robots) in [
            (Size::Dynamic, Size::Dynamic),
            (Size::Fixed(10), Size::Fixed(3)),
        ] {
            let spec = ArchSpec {
                arch,
                hyper: small,
                tasks,
                robots,
                task_graph: crate::contract::TaskGraph::Feature,
                seed: 3,
            };
            let model = load(&arch::build(&spec).expect("builds"));
            assert_eq!(model.contract.kind, tools::arch_kind(arch));
            let line = tools::bench_model(&model, 20, 4, 10).expect("runs");
            assert_eq!(line.fallbacks, 0, "{arch:?} {tasks} {robots}");
        }
    }
    let c = ExpertConstants {
        max_range: 4.0,
        speed: 0.01,
        alpha: 550.0,
    };
    let model = load(&expert::build(&c, Size::Dynamic, Size::Dynamic));
    let line = tools::bench_model(&model, 20, 4, 10).expect("runs");
    assert_eq!(line.fallbacks, 0);
    assert!(line.decisions > 0);
}

/// `cargo test -p mrta-policy --release -- --ignored --nocapture bench`: decision times.
#[test]
#[ignore]
fn bench_decisions() {
    println!("{}", tools::bench(30).expect("bench runs"));
}

#[test]
#[ignore]
/// Decision time of BiG-CAM at fixed 50 x 6 for a few hyperparameter choices.
fn bench_hyper_sweep() {
    for (hidden, k, p, layers) in [
        (128, 3, 3, 2),
        (128, 1, 1, 2),
        (128, 3, 3, 1),
        (64, 3, 3, 2),
        (32, 3, 3, 2),
    ] {
        let spec = ArchSpec {
            arch: Arch::BigCam,
            hyper: Hyper {
                hidden,
                k,
                p,
                layers,
                ..Hyper::PAPER
            },
            tasks: Size::Fixed(50),
            robots: Size::Fixed(6),
            task_graph: crate::contract::TaskGraph::Feature,
            seed: 1,
        };
        let model = load(&arch::build(&spec).expect("builds"));
        let line = tools::bench_model(&model, 50, 6, 60).expect("runs");
        println!(
            "h {hidden} k {k} p {p} layers {layers}: {:.3} ms ({} params)",
            line.median_s * 1e3,
            model.parameters
        );
    }
}

/// The files in `policies/` are what the writer produces (`MRTA_BLESS=1` rewrites them).
#[test]
fn shipped_policies_are_current() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../policies");
    let c = ExpertConstants {
        max_range: mrta_common::preset::MAX_RANGE,
        speed: mrta_common::preset::SPEED,
        alpha: 550.0,
    };
    let model = expert::build(&c, Size::Dynamic, Size::Dynamic);
    let path = dir.join("expert-incentive-bigcam.onnx");
    let bytes = writer::encode(&model);
    if std::env::var_os("MRTA_BLESS").is_some() {
        writer::write(&model, &path).expect("write");
    }
    let shipped = std::fs::read(&path).expect("policies/expert-incentive-bigcam.onnx exists");
    assert!(
        shipped == bytes,
        "{} is stale: rerun with MRTA_BLESS=1",
        path.display()
    );
    LoadedModel::load(&path).expect("the shipped file loads");
}

/// The loader leaves out tract's `ConcatThenEinsum` pass (`model::optimise`): the GCAPS layers'
/// product over `[H, H∘2, H∘3]` stays one product. The same file under tract's default
/// optimisation is split (so the test would catch a tract that renamed the pass, or a loader
/// that went back to `into_optimized`), and both plans compute the same outputs.
#[test]
fn the_loader_keeps_the_gcaps_product_whole() {
    use tract_onnx::prelude::*;
    let spec = ArchSpec {
        arch: Arch::CapAm,
        hyper: Hyper {
            hidden: 16,
            heads: 4,
            ..Hyper::PAPER
        },
        tasks: Size::Fixed(10),
        robots: Size::Fixed(3),
        task_graph: crate::contract::TaskGraph::Feature,
        seed: 5,
    };
    let proto = arch::build(&spec).expect("builds");
    let split = |names: &[String]| {
        names
            .iter()
            .filter(|n| n.contains(".concat-einsum-"))
            .count()
    };
    let ours = load(&proto).plan_node_names();
    assert_eq!(split(&ours), 0, "a product was split: {ours:?}");
    let typed = tract_onnx::onnx()
        .model_for_proto_model(&proto)
        .and_then(|m| m.into_typed())
        .expect("types");
    let default = typed.clone().into_optimized().expect("optimises");
    let names: Vec<String> = default.nodes().iter().map(|n| n.name.clone()).collect();
    assert!(
        split(&names) > 0,
        "tract's default no longer splits: {names:?}"
    );
    let plans = [crate::model::optimise(typed).expect("optimises"), default]
        .map(|m| m.into_runnable().expect("runnable"));
    let inputs: TVec<TValue> = (0..plans[0].model().inputs.len())
        .map(|i| {
            let fact = plans[0].model().input_fact(i).expect("fact");
            let shape: Vec<usize> = fact.shape.as_concrete().expect("fixed").to_vec();
            let len: usize = shape.iter().product();
            let v: Vec<f32> = (0..len).map(|j| ((j * 7 + i) % 17) as f32 / 17.0).collect();
            Tensor::from_shape(&shape, &v)
                .expect("tensor")
                .into_tvalue()
        })
        .collect();
    let outs = plans.map(|p| p.run(inputs.clone()).expect("runs"));
    for (a, b) in outs[0].iter().zip(outs[1].iter()) {
        let (a, b) = (
            a.try_as_plain_ram()
                .and_then(|v| v.as_slice::<f32>())
                .expect("f32"),
            b.try_as_plain_ram()
                .and_then(|v| v.as_slice::<f32>())
                .expect("f32"),
        );
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!(
                x == y
                    || (x - y).abs() <= 1e-5 * (1.0 + x.abs().max(y.abs()))
                    || (x.is_nan() && y.is_nan()),
                "{x} against {y}"
            );
        }
    }
}

#[test]
fn the_masked_softmax_sums_to_one_over_the_allowed_entries_only() {
    use crate::onnx_policy::MaskedSoftmax;
    use mrta_common::rng::{StableRng, Stream};
    let scores = [-1.5f32, -0.2, -3.0, -0.7, -2.1];
    let masks: [[bool; 5]; 3] = [
        [true; 5],
        [true, false, true, true, false],
        [true, false, false, false, false],
    ];
    for mask in masks {
        let allowed = |e: usize| mask[e];
        let softmax = MaskedSoftmax::new(&scores, allowed).expect("finite");
        let total: f64 = (0..scores.len()).map(|e| softmax.log_prob(e).exp()).sum();
        assert!((total - 1.0).abs() < 1e-12, "{mask:?}: {total}");
        for e in (0..scores.len()).filter(|&e| !mask[e]) {
            assert_eq!(softmax.log_prob(e), f64::NEG_INFINITY);
        }
        let mut rng = StableRng::new(4, Stream::Robot(1));
        for _ in 0..50 {
            assert!(
                mask[softmax.draw(&mut rng)],
                "{mask:?}: drew a masked entry"
            );
        }
    }
    // Only the depot allowed: it is drawn, with probability 1.
    let only = MaskedSoftmax::new(&scores, |e| e == 0).expect("finite");
    assert_eq!(only.log_prob(0), 0.0);
    // No allowed finite score: nothing to draw from (the policy stays greedy).
    assert!(MaskedSoftmax::new(&scores, |_| false).is_none());
    assert!(MaskedSoftmax::new(&[f32::NEG_INFINITY, -1.0], |e| e == 0).is_none());
}

/// The card of the lever benchmarks' one-product graphs.
fn lever_meta(tasks: usize) -> crate::writer::Meta {
    crate::writer::Meta {
        kind: crate::contract::Kind::Direct,
        tasks: Size::Fixed(tasks),
        robots: Size::Fixed(6),
        task_graph: crate::contract::TaskGraph::Feature,
        name: "lever".into(),
        description: "lever".into(),
        trained_on: "none".into(),
        extra: Vec::new(),
    }
}

/// tract's plan of a lever graph, optimised as the loader does.
fn lever_plan(
    proto: &tract_onnx::pb::ModelProto,
) -> std::sync::Arc<tract_onnx::prelude::TypedSimplePlan> {
    use tract_onnx::prelude::*;
    tract_onnx::onnx()
        .model_for_proto_model(proto)
        .and_then(|m| m.into_typed())
        .and_then(crate::model::optimise)
        .and_then(|m| m.into_runnable())
        .expect("tract plans it")
}

/// The median of `runs` runs of `plan` on `feed()`'s inputs (made outside the timing), in us.
fn lever_median_us(
    plan: &std::sync::Arc<tract_onnx::prelude::TypedSimplePlan>,
    feed: &dyn Fn() -> tract_onnx::prelude::TVec<tract_onnx::prelude::TValue>,
    runs: usize,
) -> f64 {
    let mut times: Vec<f64> = (0..runs)
        .map(|_| {
            let inputs = feed();
            let t = std::time::Instant::now();
            std::hint::black_box(plan.run(inputs).expect("runs"));
            t.elapsed().as_secs_f64()
        })
        .collect();
    mrta_common::measure::median(&mut times) * 1e6
}

/// Issue 16's lever "one product over the whole concatenation": the GCAPS layer's
/// `concat(9 x [1, 50, 128]) . W[1152, 128]` written three ways, timed in tract (medians of
/// 2000 runs; the files also go to `$MRTA_LEVER_DIR`, if set, for onnxruntime):
/// `cargo test -p mrta-policy --release -- --ignored --nocapture bench_concat_matmul_forms`.
#[test]
#[ignore]
fn bench_concat_matmul_forms() {
    use crate::writer::{Dim, GraphBuilder};
    use tract_onnx::prelude::*;
    let (n, h, parts) = (50usize, 128usize, 9usize);
    let meta = lever_meta(n);
    let dims = [Dim::Fixed(1), Dim::Fixed(n as i64), Dim::Fixed(h as i64)];
    let mut rng = crate::writer::InitRng::new(3);
    let w: Vec<f32> = (0..parts * h * h).map(|_| rng.uniform(0.1)).collect();
    let build = |form: &str| {
        let mut b = GraphBuilder::new(1);
        let xs: Vec<String> = (0..parts)
            .map(|k| b.input(&format!("x{k}"), &dims))
            .collect();
        let refs: Vec<&str> = xs.iter().map(String::as_str).collect();
        let y = match form {
            "concat" => {
                let cat = b.concat(&refs, 2);
                let wt = b.tensor("w", &[parts * h, h], w.clone());
                b.matmul(&cat, &wt)
            }
            "sum of products" => {
                let mut acc: Option<String> = None;
                for (k, x) in refs.iter().enumerate() {
                    let wk = b.tensor("w", &[h, h], w[k * h * h..(k + 1) * h * h].to_vec());
                    let p = b.matmul(x, &wk);
                    acc = Some(match acc {
                        None => p,
                        Some(a) => b.add(&a, &p),
                    });
                }
                acc.expect("parts")
            }
            _ => {
                // Stacked on a new axis, then one reshape: no Concat on the product's axis.
                let us: Vec<String> = refs.iter().map(|x| b.unsqueeze(x, &[2])).collect();
                let ur: Vec<&str> = us.iter().map(String::as_str).collect();
                let st = b.concat(&ur, 2);
                let flat = b.reshape(&st, &[1, n as i64, (parts * h) as i64]);
                let wt = b.tensor("w", &[parts * h, h], w.clone());
                b.matmul(&flat, &wt)
            }
        };
        b.output(&y, "y", &dims);
        b.finish("lever", &meta)
    };
    let inputs: Vec<Tensor> = (0..parts)
        .map(|k| {
            let v: Vec<f32> = (0..n * h)
                .map(|i| ((i * 7 + k * 13) % 17) as f32 / 17.0)
                .collect();
            Tensor::from_shape(&[1, n, h], &v).expect("tensor")
        })
        .collect();
    let mut first: Option<Vec<f32>> = None;
    for form in ["concat", "sum of products", "stacked"] {
        let proto = build(form);
        if let Some(dir) = std::env::var_os("MRTA_LEVER_DIR") {
            let name = form.replace(' ', "-");
            crate::writer::write(
                &proto,
                &std::path::Path::new(&dir).join(format!("{name}.onnx")),
            )
            .expect("write");
        }
        let plan = lever_plan(&proto);
        let feed = || -> TVec<TValue> { inputs.iter().map(|t| t.clone().into_tvalue()).collect() };
        let out = plan.run(feed()).expect("runs");
        let y: Vec<f32> = out[0]
            .try_as_plain_ram()
            .and_then(|v| v.as_slice::<f32>())
            .expect("f32")
            .to_vec();
        match &first {
            None => first = Some(y),
            Some(f) => {
                let d = f
                    .iter()
                    .zip(&y)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f32::max);
                assert!(d < 1e-3, "{form} computes another product: max |diff| {d}");
            }
        }
        println!(
            "{form:<16} tract median {:.1} us",
            lever_median_us(&plan, &feed, 2000)
        );
    }
}

/// Issue 16: the bare `[1, 50, 1152] x [1152, 128]` product (no Concat in front), with and
/// without the batch axis, and transposed (`[128, 1152] x [1152, 50]`), timed in tract as the
/// loader optimises it (medians of 3000 runs):
/// `cargo test -p mrta-policy --release -- --ignored --nocapture bench_matmul_orientation`.
#[test]
#[ignore]
fn bench_matmul_orientation() {
    use crate::writer::{Dim, GraphBuilder};
    use tract_onnx::prelude::*;
    let (n, h, k) = (50usize, 128usize, 1152usize);
    let meta = lever_meta(n);
    let mut rng = crate::writer::InitRng::new(3);
    let w: Vec<f32> = (0..k * h).map(|_| rng.uniform(0.1)).collect();
    for form in ["x.w 3d", "x.w 2d", "wt.xt 3d", "wt.xt 2d"] {
        let mut b = GraphBuilder::new(1);
        let three = form.ends_with("3d");
        let left = form.starts_with("x");
        let (rows, inner) = if left { (n, k) } else { (k, n) };
        let dims: Vec<Dim> = if three {
            vec![
                Dim::Fixed(1),
                Dim::Fixed(rows as i64),
                Dim::Fixed(inner as i64),
            ]
        } else {
            vec![Dim::Fixed(rows as i64), Dim::Fixed(inner as i64)]
        };
        let x = b.input("x", &dims);
        let y = if left {
            let wt = b.tensor("w", &[k, h], w.clone());
            b.matmul(&x, &wt)
        } else {
            let wt = b.tensor("w", &[h, k], w.clone());
            b.matmul(&wt, &x)
        };
        let odims: Vec<Dim> = match (three, left) {
            (true, true) => vec![Dim::Fixed(1), Dim::Fixed(n as i64), Dim::Fixed(h as i64)],
            (false, true) => vec![Dim::Fixed(n as i64), Dim::Fixed(h as i64)],
            (true, false) => vec![Dim::Fixed(1), Dim::Fixed(h as i64), Dim::Fixed(n as i64)],
            (false, false) => vec![Dim::Fixed(h as i64), Dim::Fixed(n as i64)],
        };
        b.output(&y, "y", &odims);
        let proto = b.finish("lever", &meta);
        let plan = lever_plan(&proto);
        let shape: Vec<usize> = if three {
            vec![1, rows, inner]
        } else {
            vec![rows, inner]
        };
        let v: Vec<f32> = (0..rows * inner)
            .map(|i| ((i * 7) % 17) as f32 / 17.0)
            .collect();
        let input = Tensor::from_shape(&shape, &v).expect("tensor");
        let feed = || -> TVec<TValue> { tvec![input.clone().into_tvalue()] };
        println!(
            "{form:<10} tract median {:.1} us",
            lever_median_us(&plan, &feed, 3000)
        );
    }
}

/// The stage hook (a robot-node's release of the code pages each stage ran) is called after
/// each of the three stages of a load: the graph read, typed, optimised and made runnable.
#[test]
fn a_load_calls_the_stage_hook_between_its_stages() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static CALLS: AtomicUsize = AtomicUsize::new(0);
    fn count() {
        CALLS.fetch_add(1, Ordering::SeqCst);
    }
    crate::model::set_stage_hook(count);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../policies/expert-incentive-bigcam.onnx");
    // Other tests of this binary may load files meanwhile and count too: at least three.
    let before = CALLS.load(Ordering::SeqCst);
    LoadedModel::load(&path).expect("the shipped expert incentive loads");
    let calls = CALLS.load(Ordering::SeqCst) - before;
    assert!(calls >= 3, "{calls} calls");
}
