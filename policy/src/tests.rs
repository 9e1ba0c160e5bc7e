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
