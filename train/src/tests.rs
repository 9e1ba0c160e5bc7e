//! Parity of the trainer's forward pass with tract's run of the exported file.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use mrta_policy::arch::{Arch, ArchSpec, Hyper};
use mrta_policy::contract::{Input, Size};
use mrta_policy::tract_onnx::prelude::*;
use mrta_policy::writer::{encode, InitRng};
use mrta_policy::LoadedModel;

use crate::backend::Net;

/// Random inputs of batch 1 at t x r, the last rows padding (mask 0, zero graph rows).
fn random_inputs(t: usize, r: usize, seed: u64) -> Vec<(Input, Vec<usize>, Vec<f32>)> {
    let mut rng = InitRng::new(seed);
    let mut u = move || 0.5 * (rng.uniform(1.0) + 1.0);
    let (tr, rr) = (t - 2, r - 1); // real rows
    let mut out = Vec::new();
    for input in Input::ALL {
        let (dims, data): (Vec<usize>, Vec<f32>) = match input {
            Input::TaskFeatures => (
                vec![1, t, 4],
                (0..t * 4)
                    .map(|i| if i / 4 < tr { u() } else { 0.0 })
                    .collect(),
            ),
            Input::RobotFeatures => (
                vec![1, r, 5],
                (0..r * 5)
                    .map(|i| if i / 5 < rr { u() } else { 0.0 })
                    .collect(),
            ),
            Input::TaskGraph | Input::RobotGraph => {
                let (n, real) = if input == Input::TaskGraph {
                    (t, tr)
                } else {
                    (r, rr)
                };
                let mut g = vec![0.0; n * n];
                for i in 0..real {
                    for j in i + 1..real {
                        let v = u();
                        g[i * n + j] = v;
                        g[j * n + i] = v;
                    }
                }
                (vec![1, n, n], g)
            }
            Input::TaskMask => (
                vec![1, t],
                (0..t).map(|i| f32::from(u8::from(i < tr))).collect(),
            ),
            Input::RobotMask => (
                vec![1, r],
                (0..r).map(|i| f32::from(u8::from(i < rr))).collect(),
            ),
            Input::Depot => (vec![1, 2], vec![u(), u()]),
            Input::ActionMask => (
                vec![1, t + 1],
                (0..=t)
                    .map(|i| f32::from(u8::from(i == 0 || (i <= tr && i % 3 != 0))))
                    .collect(),
            ),
        };
        out.push((input, dims, data));
    }
    out
}

/// The inputs as the trainer's tensors, by name.
fn candle_inputs(inputs: &[(Input, Vec<usize>, Vec<f32>)]) -> HashMap<&'static str, Tensor> {
    inputs
        .iter()
        .map(|(i, d, v)| {
            (
                i.name(),
                Tensor::from_slice(v, d.clone(), &Device::Cpu).expect("tensor"),
            )
        })
        .collect()
}

/// A residual net whose zero-initialised query projection has deterministic entries in
/// [-0.3, 0.3].
fn trained_looking(net: &Net, spec: ArchSpec) -> Net {
    let mut w = net.weights().expect("w");
    let query = w
        .iter_mut()
        .find(|p| p.len() > 1 && p.iter().all(|&v| v == 0.0))
        .expect("the zero-initialised query projection");
    for (i, v) in query.iter_mut().enumerate() {
        *v = 0.3 * ((i as f32) * 0.618_034).sin();
    }
    Net::with_weights(spec, &w).expect("net")
}

/// The largest |candle - tract| over every output, for `arch` with random weights.
fn parity(arch: Arch, hyper: Hyper, t: usize, r: usize, seed: u64) -> f32 {
    parity_on(arch, hyper, t, r, seed, |_| {}).0
}

/// `parity` on random inputs that `edit` may change; also returns both backends' `scores`
/// (empty for other kinds), ours then tract's.
fn parity_on(
    arch: Arch,
    hyper: Hyper,
    t: usize,
    r: usize,
    seed: u64,
    edit: impl FnOnce(&mut Vec<(Input, Vec<usize>, Vec<f32>)>),
) -> (f32, Vec<f32>, Vec<f32>) {
    let spec = ArchSpec {
        arch,
        hyper,
        tasks: Size::Fixed(t),
        robots: Size::Fixed(r),
        task_graph: mrta_policy::contract::TaskGraph::Feature,
        seed,
    };
    let mut net = Net::new(spec).expect("net");
    if arch.is_residual() {
        // The untrained query projection is 0 (every log factor 0): compare at a
        // trained-looking one.
        net = trained_looking(&net, spec);
    }
    let bytes = encode(&net.export().expect("export"));
    let model = LoadedModel::from_bytes(&bytes, "parity").expect("the export meets the contract");
    let mut inputs = random_inputs(t, r, seed + 1);
    edit(&mut inputs);
    let map = candle_inputs(&inputs);
    let ours = net.forward(&map).expect("forward");
    let feed: TVec<TValue> = model
        .interface
        .inputs
        .iter()
        .map(|want| {
            let (_, d, v) = inputs.iter().find(|(i, _, _)| i == want).expect("input");
            mrta_policy::tract_onnx::prelude::Tensor::from_shape(d, v)
                .expect("tract tensor")
                .into_tvalue()
        })
        .collect();
    let theirs = model.spawn().expect("state").run(feed).expect("tract run");
    let mut worst = 0.0f32;
    let mut scores = (Vec::new(), Vec::new());
    for (k, out) in model.interface.outputs.iter().enumerate() {
        let a = ours[out.name()]
            .flatten_all()
            .expect("flat")
            .to_vec1::<f32>()
            .expect("vec");
        let b = theirs[k]
            .to_plain_array_view::<f32>()
            .expect("f32")
            .iter()
            .copied()
            .collect::<Vec<_>>();
        assert_eq!(a.len(), b.len(), "{} sizes", out.name());
        for (x, y) in a.iter().zip(&b) {
            if *x < -1e6 && *y < -1e6 {
                // A masked score: -1e9 here, -inf in tract's LogSoftmax; both never chosen.
                continue;
            }
            assert!(
                x.is_finite() && y.is_finite(),
                "{arch:?} {}: ours {x} tract {y}",
                out.name()
            );
            worst = worst.max((x - y).abs());
        }
        if out.name() == "scores" {
            scores = (a, b);
        }
    }
    (worst, scores.0, scores.1)
}

/// The busy CapAM's mask in both backends: with the deciding robot home (row 0 at the depot,
/// full range and payload) and a feasible task fed, the depot entry is masked (and the
/// plain CapAM's is not); 1e-5 off the depot (a centimetre in km), or with a task delivered, or
/// with no task feasible, it is not.
#[test]
fn the_busy_mask_clears_the_depot_at_home_in_both_backends() {
    let small = Hyper {
        hidden: 16,
        heads: 4,
        ..Hyper::PAPER
    };
    let (t, r) = (12, 4);
    // Row 0 of robot_features: x, y, range / max, payload / capacity, (s - t) / alpha.
    let state = |dx: f32, payload: f32, feasible: bool| {
        move |inputs: &mut Vec<(Input, Vec<usize>, Vec<f32>)>| {
            let depot = inputs
                .iter()
                .find(|(i, _, _)| *i == Input::Depot)
                .expect("depot")
                .2
                .clone();
            for (input, _, data) in inputs.iter_mut() {
                match input {
                    Input::RobotFeatures => {
                        data[..5].copy_from_slice(&[depot[0] + dx, depot[1], 1.0, payload, 0.0]);
                    }
                    Input::ActionMask if !feasible => data[1..].fill(0.0),
                    _ => {}
                }
            }
        }
    };
    let masked = |arch, dx, payload, feasible| {
        let (d, ours, tract) = parity_on(arch, small, t, r, 5, state(dx, payload, feasible));
        assert!(d < 1e-4, "{arch:?}: max |diff| {d}");
        assert_eq!(ours.len(), t + 1);
        let (a, b) = (ours[0] < -1e6, tract[0] < -1e6);
        assert_eq!(
            a, b,
            "{arch:?}: depot {} against tract's {}",
            ours[0], tract[0]
        );
        a
    };
    assert!(
        masked(Arch::CapAmBusy, 0.0, 1.0, true),
        "home, a task feasible"
    );
    assert!(!masked(Arch::CapAm, 0.0, 1.0, true), "the plain CapAM");
    assert!(
        !masked(Arch::CapAmBusy, 1e-5, 1.0, true),
        "1e-5 off the depot"
    );
    assert!(!masked(Arch::CapAmBusy, 0.0, 0.8, true), "a task delivered");
    assert!(
        !masked(Arch::CapAmBusy, 0.0, 1.0, false),
        "no task feasible"
    );
}

#[test]
fn trainer_forward_equals_tract_on_the_exported_file() {
    let small = Hyper {
        hidden: 16,
        heads: 4,
        ..Hyper::PAPER
    };
    for arch in Arch::ALL {
        for seed in [1, 2] {
            let d = parity(arch, small, 12, 4, seed);
            assert!(d < 1e-4, "{arch:?} seed {seed}: max |diff| {d}");
        }
    }
    let wide_mlp = Hyper {
        mlp_width: Some(40),
        ..small
    };
    let d = parity(Arch::Mlp, wide_mlp, 12, 4, 3);
    assert!(d < 1e-4, "MLP of width 40: max |diff| {d}");
    // The width reaches the network: each of the `layers` hidden layers grows from h to 40.
    let count = |hyper: Hyper| {
        let spec = ArchSpec {
            arch: Arch::Mlp,
            hyper,
            tasks: Size::Fixed(12),
            robots: Size::Fixed(4),
            task_graph: mrta_policy::contract::TaskGraph::Feature,
            seed: 3,
        };
        Net::new(spec).expect("net").parameter_count()
    };
    assert!(
        count(wide_mlp) > count(small),
        "--mlp-width 40 did not widen the MLP"
    );
    for arch in [Arch::BigCam, Arch::CapAm] {
        let d = parity(arch, Hyper::PAPER, 50, 6, 7);
        assert!(
            d < 1e-4,
            "{arch:?} paper hyperparameters at 50x6: max |diff| {d}"
        );
    }
}

#[test]
fn untrained_export_equals_the_writers_file() {
    let spec = ArchSpec {
        arch: Arch::BigCam,
        hyper: Hyper {
            hidden: 16,
            heads: 4,
            ..Hyper::PAPER
        },
        tasks: Size::Fixed(10),
        robots: Size::Fixed(3),
        task_graph: mrta_policy::contract::TaskGraph::Feature,
        seed: 5,
    };
    let net = Net::new(spec).expect("net");
    let ours = encode(&net.export().expect("export"));
    let writer = encode(&mrta_policy::arch::build(&spec).expect("build"));
    assert_eq!(
        ours, writer,
        "the trainer's initial weights differ from the writer's"
    );
}

pub(crate) mod training {
    use crate::data::Teacher;
    use crate::imitate::{Checkpoint, TrainConfig, Trainer};
    use mrta_policy::arch::Hyper;

    /// A small run of `arch` at 20 x 3 (the PPO tests start from it too).
    pub(crate) fn config(arch: &str) -> TrainConfig {
        TrainConfig {
            arch: arch.into(),
            hyper: Hyper {
                hidden: 16,
                heads: 4,
                layers: 1,
                ..Hyper::PAPER
            },
            preset: "bigcam".into(),
            tasks: 20,
            robots: 3,
            scenarios: 4,
            validation: 2,
            batch: 16,
            lr: 3e-3,
            seed: 9,
            td: None,
        }
    }

    /// Imitation of the busy CapAM leaves out the labels it cannot output (the expert's waits
    /// at home with a fed task feasible) and only those: in dense worlds the plain CapAM's
    /// samples hold some, the busy one's none, and the counts differ by exactly them.
    #[test]
    fn the_busy_capam_is_not_taught_waits_at_home() {
        use mrta_policy::arch::Arch;
        let dense = |arch: &str| TrainConfig {
            tasks: 10,
            robots: 8,
            scenarios: 3,
            ..config(arch)
        };
        let plain =
            Trainer::new(dense("capam"), Teacher::Expert, Vec::new(), 0.0, None).expect("trainer");
        let busy = Trainer::new(dense("capam-busy"), Teacher::Expert, Vec::new(), 0.0, None)
            .expect("trainer");
        let masked = |t: &Trainer| {
            (0..t.train_samples())
                .filter(|&i| t.sample(i).masked_for(Arch::CapAmBusy))
                .count()
        };
        let waits = masked(&plain);
        assert!(
            waits > 0,
            "the expert never waited at home: the worlds test nothing"
        );
        assert_eq!(masked(&busy), 0);
        assert_eq!(busy.train_samples() + waits, plain.train_samples());
        // The plain CapAM's own labels are never left out.
        assert!((0..plain.train_samples()).all(|i| !plain.sample(i).masked_for(Arch::CapAm)));
    }

    #[test]
    fn a_short_run_lowers_the_imitation_loss_and_exports_a_usable_policy() {
        for arch in ["bigcam", "capam"] {
            let mut t = Trainer::new(config(arch), Teacher::Expert, Vec::new(), 0.0, None)
                .expect("trainer");
            let (before, _) = t.training_loss().expect("loss");
            for _ in 0..60 {
                t.step().expect("step");
            }
            let (after, _) = t.training_loss().expect("loss");
            assert!(
                after < 0.8 * before,
                "{arch}: imitation loss on the training samples {before} -> {after} after 60 steps"
            );
            let dir = tempfile::tempdir().expect("dir");
            let path = dir.path().join(format!("{arch}.onnx"));
            mrta_policy::writer::write(&t.net.export().expect("export"), &path).expect("write");
            // The file a robot node loads: the contract checks pass and episodes run on it.
            let held_out =
                crate::data::scenarios(mrta_common::preset::Preset::Bigcam, 20, 3, 77, 2);
            let stats = crate::eval::evaluate(&path.to_string_lossy(), &held_out, 0)
                .expect("the exported file is accepted as a policy");
            assert_eq!(stats.scenarios, 2);
            assert!(stats.mean.is_finite());
        }
    }

    #[test]
    fn resume_continues_the_same_run() {
        let mut straight =
            Trainer::new(config("capam"), Teacher::Expert, Vec::new(), 0.0, None).expect("trainer");
        for _ in 0..12 {
            straight.step().expect("step");
        }
        let mut first =
            Trainer::new(config("capam"), Teacher::Expert, Vec::new(), 0.0, None).expect("trainer");
        for _ in 0..5 {
            first.step().expect("step");
        }
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("run.ckpt");
        first
            .checkpoint()
            .expect("checkpoint")
            .save(&path)
            .expect("save");
        drop(first);
        let mut resumed = Trainer::resume(Checkpoint::load(&path).expect("load")).expect("resume");
        assert_eq!(resumed.step, 5);
        for _ in 0..7 {
            resumed.step().expect("step");
        }
        assert_eq!(resumed.step, 12);
        let (a, b) = (
            straight.net.weights().expect("w"),
            resumed.net.weights().expect("w"),
        );
        assert_eq!(
            a, b,
            "a resumed run must end with the weights of the straight run"
        );
        assert_eq!(straight.adam.m, resumed.adam.m);
    }

    /// Every teacher prints as the name `--teacher` reads back and survives a checkpoint; the
    /// busy lookahead is a new variant after the old ones, so older checkpoints decode as before.
    #[test]
    fn teachers_round_trip_by_name_and_in_checkpoints() {
        for teacher in [
            Teacher::Expert,
            Teacher::Lookahead { candidates: 4 },
            Teacher::LookaheadBusy { candidates: 0 },
        ] {
            let name = teacher.to_string();
            assert_eq!(name.parse::<Teacher>(), Ok(teacher), "{name}");
            let bytes = postcard::to_stdvec(&teacher).expect("encode");
            let back: Teacher = postcard::from_bytes(&bytes).expect("decode");
            assert_eq!(back, teacher);
        }
        assert_eq!(
            "lookahead-busy:4".parse::<Teacher>(),
            Ok(Teacher::LookaheadBusy { candidates: 4 })
        );
        let old = postcard::to_stdvec(&Teacher::Lookahead { candidates: 4 }).expect("encode");
        assert_eq!(
            old,
            [1, 4],
            "the format-3/4 encoding of the lookahead teacher"
        );
        assert!("lookahead-busy:x".parse::<Teacher>().is_err());
    }

    #[test]
    fn a_run_taught_by_the_lookahead_across_cells_resumes_with_both_and_a_version_2_file_is_read() {
        let teacher = Teacher::Lookahead { candidates: 4 };
        let cells: Vec<crate::ppo::RolloutCell> = ["20x3", "capamtd:30x4"]
            .map(|c| c.parse().expect("a cell"))
            .to_vec();
        let mut t =
            Trainer::new(config("capam"), teacher, cells.clone(), 0.0, None).expect("trainer");
        // Half the scenarios are 30-task capamtd worlds: more decisions than at 20x3 alone.
        let plain = Trainer::new(config("capam"), teacher, Vec::new(), 0.0, None).expect("trainer");
        assert!(t.train_samples() > plain.train_samples());
        t.step().expect("step");
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("run.ckpt");
        let c = t.checkpoint().expect("checkpoint");
        c.save(&path).expect("save");
        let back = Checkpoint::load(&path).expect("load");
        assert_eq!((back.teacher, &back.cells), (teacher, &cells));
        let resumed = Trainer::resume(back).expect("resume");
        assert_eq!((resumed.teacher, &resumed.cells), (teacher, &cells));
        assert_eq!(resumed.train_samples(), t.train_samples());
        // A version 2 file (no teacher) is the same run, taught by the expert.
        let v2 = crate::imitate::CheckpointV2 {
            _format: "mrta-train-checkpoint-2".into(),
            config: c.config.clone(),
            step: c.step,
            weights: c.weights.clone(),
            adam: c.adam.clone(),
            curve: c.curve.clone(),
        };
        let old = dir.path().join("v2.ckpt");
        std::fs::write(&old, postcard::to_stdvec(&v2).expect("encode")).expect("write");
        let read = Checkpoint::load(&old).expect("a version 2 checkpoint is read");
        assert_eq!((read.teacher, read.cells.len()), (Teacher::Expert, 0));
        assert_eq!((read.step, &read.weights), (c.step, &c.weights));
        // A version 3 file (no share of deviations) keeps its teacher and cells, uniform batches.
        let v3 = crate::imitate::CheckpointV3 {
            _format: "mrta-train-checkpoint-3".into(),
            config: c.config.clone(),
            step: c.step,
            weights: c.weights.clone(),
            adam: c.adam.clone(),
            curve: c.curve.clone(),
            teacher,
            cells: cells.clone(),
        };
        let old = dir.path().join("v3.ckpt");
        std::fs::write(&old, postcard::to_stdvec(&v3).expect("encode")).expect("write");
        let read = Checkpoint::load(&old).expect("a version 3 checkpoint is read");
        assert_eq!((read.teacher, &read.cells), (teacher, &cells));
        assert_eq!((read.deviations, read.step), (0.0, c.step));
    }

    #[test]
    fn a_run_that_follows_another_policy_adds_its_states_labelled_by_the_lookahead() {
        let teacher = Teacher::Lookahead { candidates: 2 };
        let own = Trainer::new(config("capam"), teacher, Vec::new(), 0.0, None).expect("trainer");
        let follow = Some("feas-rnd".to_string());
        let t = Trainer::new(config("capam"), teacher, Vec::new(), 0.0, follow.clone())
            .expect("trainer");
        // The lookahead's own episodes first (the same samples), then Feas-Rnd's states.
        assert!(t.train_samples() > own.train_samples());
        for i in 0..own.train_samples() {
            assert_eq!(t.sample(i).inputs, own.sample(i).inputs, "sample {i}");
        }
        // Feas-Rnd strays from the expert far more than the lookahead does: its states are
        // labelled, by the lookahead, away from the expert's choice more often.
        let share = |t: &Trainer, from: usize| {
            let n = t.train_samples() - from;
            let d = (from..t.train_samples())
                .filter(|&i| t.sample(i).choice != t.sample(i).expert_choice)
                .count();
            (d, n)
        };
        let (d, n) = share(&t, own.train_samples());
        assert!(n > 0 && d > 0, "{d} of {n}");
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("run.ckpt");
        t.checkpoint()
            .expect("checkpoint")
            .save(&path)
            .expect("save");
        let back = Checkpoint::load(&path).expect("load");
        assert_eq!(back.follow, follow);
        let resumed = Trainer::resume(back).expect("resume");
        assert_eq!(resumed.train_samples(), t.train_samples());
        let e = Trainer::new(config("capam"), Teacher::Expert, Vec::new(), 0.0, follow)
            .expect_err("the expert labels its own episodes only")
            .to_string();
        assert!(e.contains("--follow feas-rnd"), "{e}");
        let e = Trainer::new(
            config("capam"),
            teacher,
            Vec::new(),
            0.0,
            Some("no-such.onnx".into()),
        )
        .expect_err("a missing file")
        .to_string();
        assert!(e.contains("no-such.onnx"), "{e}");
    }

    #[test]
    fn batches_draw_their_share_of_the_teachers_deviations_and_a_resumed_run_keeps_it() {
        let teacher = Teacher::Lookahead { candidates: 0 };
        let t = Trainer::new(config("capam"), teacher, Vec::new(), 0.5, None).expect("trainer");
        let differs = |t: &Trainer, i: usize| {
            let s = t.sample(i);
            s.choice != s.expert_choice
        };
        let batch = config("capam").batch;
        let share = t.differing_samples() as f64 / t.train_samples() as f64;
        assert!(
            share > 0.0 && share < 0.25,
            "deviations: {share} of the samples"
        );
        for step in 0..20 {
            let b = t.batch_of(step);
            assert_eq!(b.len(), batch);
            // The first half from the deviations, the rest from every sample.
            assert!(
                b[..batch / 2].iter().all(|&i| differs(&t, i)),
                "step {step}"
            );
        }
        let uniform =
            Trainer::new(config("capam"), teacher, Vec::new(), 0.0, None).expect("trainer");
        let drawn: usize = (0..20)
            .map(|step| {
                uniform
                    .batch_of(step)
                    .iter()
                    .filter(|&&i| differs(&uniform, i))
                    .count()
            })
            .sum();
        assert!(
            (drawn as f64) < 0.35 * (20 * batch) as f64,
            "uniform batches drew {drawn} deviations of {}",
            20 * batch
        );
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("run.ckpt");
        t.checkpoint()
            .expect("checkpoint")
            .save(&path)
            .expect("save");
        let resumed = Trainer::resume(Checkpoint::load(&path).expect("load")).expect("resume");
        assert_eq!(resumed.deviations, 0.5);
        assert_eq!(resumed.batch_of(7), t.batch_of(7));
        // The expert never deviates from itself; a share of 1 would leave no uniform draw.
        for (teacher, share) in [(Teacher::Expert, 0.25), (teacher, 1.0), (teacher, -0.1)] {
            let e = Trainer::new(config("capam"), teacher, Vec::new(), share, None)
                .expect_err("refused")
                .to_string();
            assert!(e.contains("deviations"), "{e}");
        }
    }

    #[test]
    fn the_lookahead_teacher_labels_its_own_feasible_choices_whatever_the_threads() {
        use mrta_common::preset::Preset;
        use mrta_policy::contract::TaskGraph;
        let scenarios = crate::data::scenarios(Preset::Bigcam, 20, 3, 5, 4);
        let teacher = Teacher::Lookahead { candidates: 0 };
        let one = crate::data::samples(
            teacher,
            &scenarios,
            20,
            3,
            TaskGraph::Feature,
            None,
            1,
            &|_, _| {},
        );
        let two = crate::data::samples(
            teacher,
            &scenarios,
            20,
            3,
            TaskGraph::Feature,
            None,
            2,
            &|_, _| {},
        );
        assert!(!one.is_empty());
        assert_eq!(one.len(), two.len());
        let mask_at = mrta_policy::contract::Input::ALL
            .iter()
            .position(|&i| i == mrta_policy::contract::Input::ActionMask)
            .expect("the action mask is an input");
        for (a, b) in one.iter().zip(&two) {
            assert_eq!((&a.inputs, a.choice), (&b.inputs, b.choice));
            // A task label is one the robot may take.
            if a.choice > 0 {
                assert_eq!(a.inputs[mask_at][a.choice as usize], 1.0, "{}", a.choice);
            }
        }
        // Its episodes are not the expert's: other states or other labels.
        let expert = crate::data::samples(
            Teacher::Expert,
            &scenarios,
            20,
            3,
            TaskGraph::Feature,
            None,
            1,
            &|_, _| {},
        );
        let same = expert.len() == one.len()
            && expert
                .iter()
                .zip(&one)
                .all(|(e, l)| e.inputs == l.inputs && e.choice == l.choice);
        assert!(!same, "the lookahead taught exactly what the expert does");
    }

    #[test]
    fn a_residual_taught_by_the_lookahead_learns_to_favour_the_teachers_choices() {
        for arch in ["bigcam-residual", "bigcam-residual-centred"] {
            let teacher = Teacher::Lookahead { candidates: 0 };
            let mut t =
                Trainer::new(config(arch), teacher, Vec::new(), 0.0, None).expect("trainer");
            assert!(
                t.differing_samples() > 0,
                "the teacher never left the expert"
            );
            let (before, agree_before) = t.training_loss().expect("loss");
            // Untrained, every log factor is 0: no choice of the teacher's is favoured yet.
            assert_eq!(agree_before, 0.0, "{arch}");
            for _ in 0..200 {
                t.step().expect("step");
            }
            let (after, agree_after) = t.training_loss().expect("loss");
            assert!(after < 0.95 * before, "{arch}: loss {before} -> {after}");
            assert!(agree_after > 0.5, "{arch}: agreement {agree_after}");
        }
    }

    #[test]
    fn a_damaged_checkpoint_is_refused_with_its_path() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("bad.ckpt");
        std::fs::write(&path, b"not a checkpoint").expect("write");
        let e = Checkpoint::load(&path)
            .expect_err("garbage must be refused")
            .to_string();
        assert!(
            e.contains("bad.ckpt") && e.contains("mrta-train-checkpoint-4"),
            "{e}"
        );
    }

    #[test]
    fn a_checkpoint_of_another_version_is_named_as_such() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("old.ckpt");
        // A version 1 file starts with its format string; what follows no longer parses.
        let mut bytes = postcard::to_stdvec("mrta-train-checkpoint-1").expect("encode");
        bytes.extend_from_slice(&[7; 40]);
        std::fs::write(&path, &bytes).expect("write");
        let e = Checkpoint::load(&path).expect_err("refused").to_string();
        assert!(
            e.contains("old.ckpt")
                && e.contains("\"mrta-train-checkpoint-1\"")
                && e.contains("this build reads \"mrta-train-checkpoint-4\""),
            "{e}"
        );
    }
}

/// The centred residual: each real robot row's log factor has mean 0 over the open tasks
/// (the padding tasks, mask 0, take no part), and is not 0 everywhere; the plain residual's
/// rows, from the same weights, do not all have mean 0.
#[test]
fn the_centred_residual_rows_have_mean_zero_over_the_open_tasks() {
    let (t, r) = (12, 4);
    let small = Hyper {
        hidden: 16,
        heads: 4,
        ..Hyper::PAPER
    };
    let inputs = random_inputs(t, r, 9);
    let map = candle_inputs(&inputs);
    let open = t - 2; // random_inputs' real tasks
    let row_means = |arch: Arch| {
        let spec = ArchSpec {
            arch,
            hyper: small,
            tasks: Size::Fixed(t),
            robots: Size::Fixed(r),
            task_graph: mrta_policy::contract::TaskGraph::Feature,
            seed: 3,
        };
        let mut net = trained_looking(&Net::new(spec).expect("net"), spec);
        let lf = net.forward(&map).expect("forward")["log_factor"]
            .flatten_all()
            .expect("flat")
            .to_vec1::<f32>()
            .expect("vec");
        assert!(
            lf.iter().any(|v| v.abs() > 1e-3),
            "{arch:?}: a log factor not 0"
        );
        (0..r)
            .map(|a| lf[a * t..a * t + open].iter().sum::<f32>() / open as f32)
            .collect::<Vec<f32>>()
    };
    let centred = row_means(Arch::BigCamResidualCentred);
    assert!(centred.iter().all(|m| m.abs() < 1e-6), "{centred:?}");
    let plain = row_means(Arch::BigCamResidual);
    assert!(plain.iter().any(|m| m.abs() > 1e-4), "{plain:?}");
}
