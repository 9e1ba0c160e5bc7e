use super::*;
use mrta_common::decision::Expert;
use mrta_common::env::Env;
use mrta_common::local;
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;

fn init(arch: &str) -> Checkpoint {
    let config = TrainConfig {
        scenarios: 1,
        validation: 0,
        lr: 1e-3,
        seed: 3,
        ..crate::tests::training::config(arch)
    };
    let net = Net::new(config.spec().expect("spec")).expect("net");
    Checkpoint {
        format: crate::imitate::CHECKPOINT_FORMAT.into(),
        step: 0,
        weights: net.weights().expect("w"),
        adam: Adam::new(1e-3, &net.params),
        curve: Vec::new(),
        config,
        teacher: crate::data::Teacher::Expert,
        cells: Vec::new(),
        deviations: 0.0,
        follow: None,
    }
}

fn ppo() -> PpoConfig {
    PpoConfig {
        episodes: 2,
        epochs: 2,
        minibatch: 16,
        lr: 1e-3,
        // Every incentive decision explores, so the short test has policy-loss decisions.
        epsilon: 1.0,
        seed: 11,
        ..PpoConfig::default()
    }
}

fn run(arch: &str, iterations: usize) -> Ppo {
    let mut p = Ppo::from_imitation(init(arch), ppo(), "test".into()).expect("ppo");
    for _ in 0..iterations {
        p.iterate().expect("iterate");
    }
    p
}

#[test]
fn the_same_seed_gives_the_same_rollouts_and_weights() {
    for arch in ["bigcam", "capam"] {
        let (a, b) = (run(arch, 2), run(arch, 2));
        assert!(!a.last.is_empty() && !a.last[0].steps.is_empty());
        assert_eq!(
            format!("{:?}", a.last),
            format!("{:?}", b.last),
            "{arch} rollouts"
        );
        assert_eq!(a.net.weights().expect("w"), b.net.weights().expect("w"));
        assert_eq!(
            a.critic.weights().expect("w"),
            b.critic.weights().expect("w")
        );
        assert_eq!(a.curve.len(), 2);
    }
}

#[test]
fn resume_continues_the_same_run() {
    let straight = run("capam", 2);
    let first = run("capam", 1);
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("ppo.ckpt");
    first.checkpoint().expect("ckpt").save(&path).expect("save");
    let mut resumed = Ppo::resume(PpoCheckpoint::load(&path).expect("load")).expect("resume");
    resumed.iterate().expect("iterate");
    assert_eq!(resumed.iteration, 2);
    assert_eq!(
        straight.net.weights().expect("w"),
        resumed.net.weights().expect("w")
    );
    assert_eq!(straight.adam.m, resumed.adam.m);
    assert_eq!(
        straight.critic.weights().expect("w"),
        resumed.critic.weights().expect("w")
    );
}

#[test]
fn a_new_stage_continues_the_run_with_its_own_settings_and_fresh_scenarios() {
    let first = run("capam", 1);
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("ppo.ckpt");
    first.checkpoint().expect("ckpt").save(&path).expect("save");
    assert!(PpoCheckpoint::is_ppo(&path).expect("read"));
    let imitation = dir.path().join("init.ckpt");
    init("capam").save(&imitation).expect("save");
    assert!(!PpoCheckpoint::is_ppo(&imitation).expect("read"));
    let settings = PpoConfig {
        episodes: 3,
        lr: 5e-4,
        cells: vec!["capamtd:12x2".parse().expect("cell")],
        ..ppo()
    };
    let mut next = Ppo::continued(
        PpoCheckpoint::load(&path).expect("load"),
        settings.clone(),
        "ppo.ckpt".into(),
    )
    .expect("continued");
    // The run goes on: its weights, moments, count and curve; the optimiser takes the new rate.
    assert_eq!(next.iteration, 1);
    assert_eq!(
        next.net.weights().expect("w"),
        first.net.weights().expect("w")
    );
    assert_eq!(next.adam.m, first.adam.m);
    assert_eq!(next.adam.lr, 5e-4);
    assert_eq!(next.curve, first.curve);
    assert_eq!(next.stages.len(), 1);
    assert_eq!(
        (next.stages[0].until, &next.stages[0].init),
        (1, &"test".to_string())
    );
    assert_eq!(next.stages[0].ppo, ppo());
    assert_eq!(next.stage_start(), 2);
    // Its rollouts are the run's next ones (after the first stage's 2), in its own cells.
    assert_eq!(next.first_rollout(), 2);
    let expected = rollouts(&next.net, &next.config, &settings, 2).expect("rollouts");
    next.iterate().expect("iterate");
    assert_eq!(next.iteration, 2);
    let seeds: Vec<u64> = next.last.iter().map(|r| r.scenario_seed).collect();
    assert_eq!(
        seeds,
        [ROLLOUT_SEED + 2, ROLLOUT_SEED + 3, ROLLOUT_SEED + 4]
    );
    assert_eq!(format!("{:?}", next.last), format!("{:?}", expected));
    let robots = next.last[0].steps.iter().map(|s| s.robot + 1).max();
    assert_eq!(robots, Some(2), "the stage's cell has 2 robots");
    assert_eq!(next.first_rollout(), 5);
    // The stage is in the checkpoint, and a resumed run keeps it.
    next.checkpoint().expect("ckpt").save(&path).expect("save");
    let back = Ppo::resume(PpoCheckpoint::load(&path).expect("load")).expect("resume");
    assert_eq!(back.stages, next.stages);
    assert_eq!((back.ppo.episodes, back.first_rollout()), (3, 5));
}

#[test]
fn a_version_5_checkpoint_reads_as_a_run_of_one_stage() {
    let first = run("capam", 1);
    let c = first.checkpoint().expect("ckpt");
    // Version 5 is version 6 without `stages` (postcard writes a struct as its fields in
    // order, as a tuple).
    let v5 = postcard::to_stdvec(&(
        PPO_CHECKPOINT_FORMAT_V5,
        &c.config,
        &c.ppo,
        &c.init,
        c.iteration,
        &c.weights,
        &c.adam,
        &c.critic,
        &c.critic_adam,
        &c.curve,
    ))
    .expect("v5");
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("v5.ckpt");
    std::fs::write(&path, v5).expect("write");
    assert!(PpoCheckpoint::is_ppo(&path).expect("read"));
    let back = PpoCheckpoint::load(&path).expect("v5 loads");
    assert_eq!(back.format, PPO_CHECKPOINT_FORMAT);
    assert!(back.stages.is_empty());
    assert_eq!((back.iteration, &back.weights), (1, &c.weights));
    assert_eq!(back.adam.m, c.adam.m);
}

#[test]
fn delivery_credit_sums_to_the_completion_and_sits_on_task_choices() {
    // Every task trip is a policy decision (a recorded step), so the steps' credits add up to
    // the completion rate; a direct step that chose the depot (entry 0) earns nothing.
    for arch in ["capam", "bigcam"] {
        let p = Ppo::from_imitation(init(arch), ppo(), "test".into()).expect("ppo");
        let cells = vec![
            "bigcam:20x3".parse().expect("cell"),
            "capamtd:12x2".parse().expect("cell"),
        ];
        let settings = PpoConfig { cells, ..ppo() };
        let ros = rollouts(&p.net, &p.config, &settings, 0).expect("rollouts");
        let mut credited = 0;
        for ro in &ros {
            assert_eq!(ro.credit.len(), ro.steps.len());
            let sum: f64 = ro.credit.iter().sum();
            assert!(
                (sum - ro.completion).abs() < 1e-12,
                "{arch} seed {}: credits {sum} against completion {}",
                ro.scenario_seed,
                ro.completion
            );
            for (s, &c) in ro.steps.iter().zip(&ro.credit) {
                assert!((0.0..=1.0).contains(&c));
                if arch == "capam" && s.sample.choice == 0 {
                    assert_eq!(c, 0.0, "a depot choice earns no credit");
                }
            }
            credited += ro.credit.iter().filter(|&&c| c > 0.0).count();
        }
        assert!(
            credited > 0,
            "{arch}: some decision delivered to a finished task"
        );
    }
}

#[test]
fn rewards_of_splits_the_episode_reward_and_the_delivery_credit() {
    let ro = Rollout {
        scenario_seed: 0,
        steps: Vec::new(),
        completion: 0.6,
        expert_completion: 0.5,
        robots: 4,
        credit: Vec::new(),
    };
    let credit = [0.1, 0.0, 0.05];
    // Share 0: the episode reward alone, at the last decision (the runs before the option).
    assert_eq!(rewards_of(&credit, 0.0, &ro), [0.0, 0.0, 0.6 - 0.5]);
    // Share 1: each decision its own credit, the expert's completion over the robots taken
    // from the last.
    let r = rewards_of(&credit, 1.0, &ro);
    assert_eq!(r[..2], [0.1, 0.0]);
    assert!((r[2] - (0.05 - 0.5 / 4.0)).abs() < 1e-15);
    let r = rewards_of(&credit, 0.25, &ro);
    let want = [0.025, 0.0, 0.0125 + 0.75 * 0.1 - 0.25 * 0.125];
    assert!(
        r.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-15),
        "{r:?}"
    );
    assert!(rewards_of(&[], 0.5, &ro).is_empty());
    // The share changes the update: the same rollouts, other advantages, other weights.
    let update = |credit: f64| {
        let mut p = Ppo::from_imitation(init("capam"), PpoConfig { credit, ..ppo() }, "t".into())
            .expect("ppo");
        p.iterate().expect("iterate");
        p.net.weights().expect("w")
    };
    assert_ne!(update(0.0), update(1.0));
}

#[test]
fn hard_weights_favour_the_scenarios_the_expert_finds_hard_within_each_world() {
    let ro = |expert_completion: f64| Rollout {
        scenario_seed: 0,
        steps: Vec::new(),
        completion: 0.9,
        expert_completion,
        robots: 2,
        credit: Vec::new(),
    };
    let rollouts = [ro(0.5), ro(0.8), ro(0.7), ro(0.7), ro(0.0)];
    let two = |n: u64| (n % 2) as usize;
    assert_eq!(hard_weights(&rollouts, 0, two, 0.0), [1.0; 5]);
    // From rollout 0 of the run: world 0 holds rollouts 0, 2, 4 (expert 0.5, 0.7, 0 floored
    // at 0.01; mean 0.4), world 1 rollouts 1 and 3 (0.8, 0.7; mean 0.75).
    let w = hard_weights(&rollouts, 0, two, 2.0);
    let want = [
        (0.4_f64 / 0.5).powi(2),
        (0.75_f64 / 0.8).powi(2),
        (0.4_f64 / 0.7).powi(2),
        (0.75_f64 / 0.7).powi(2),
        (0.4_f64 / 0.01).powi(2),
    ];
    assert!(
        w.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
        "{w:?}"
    );
    // Three worlds: world 2 holds rollout 2 alone, which weighs 1.
    let w = hard_weights(&rollouts, 0, |n| (n % 3) as usize, 1.0);
    let want = [0.6 / 0.5, 0.4 / 0.8, 1.0, 0.6 / 0.7, 0.4 / 0.01];
    assert!(
        w.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
        "{w:?}"
    );
    // The weights scale the update: the same rollouts, other advantages, other weights (the
    // two scenarios of one world, whose expert completions differ).
    let update = |hard: f64| {
        let mut p = Ppo::from_imitation(init("capam"), PpoConfig { hard, ..ppo() }, "t".into())
            .expect("ppo");
        p.iterate().expect("iterate");
        let e: Vec<f64> = p.last.iter().map(|r| r.expert_completion).collect();
        (p.net.weights().expect("w"), e)
    };
    let (plain, e) = update(0.0);
    assert_ne!(
        e[0], e[1],
        "the test needs two scenarios of other difficulty"
    );
    assert_ne!(plain, update(4.0).0);
}

#[test]
fn gae_matches_the_hand_computation() {
    // Three decisions, reward 0.5 at the end, gamma 1, lambda 0.5.
    let (adv, ret) = gae(&[0.0, 0.0, 0.5], &[0.2, 0.3, 0.4], 1.0, 0.5);
    // delta = [0.3 - 0.2, 0.4 - 0.3, 0.5 - 0.4] = [0.1, 0.1, 0.1]
    // A2 = 0.1; A1 = 0.1 + 0.5 * 0.1 = 0.15; A0 = 0.1 + 0.5 * 0.15 = 0.175
    let want = [0.175, 0.15, 0.1];
    for (a, w) in adv.iter().zip(want) {
        assert!((a - w).abs() < 1e-12, "{adv:?}");
    }
    for (r, w) in ret.iter().zip([0.375, 0.45, 0.5]) {
        assert!((r - w).abs() < 1e-12, "{ret:?}");
    }
    // gamma 0.99, lambda 0.95, two steps: delta1 = 1 - 0.5, delta0 = 0.99 * 0.5 - 0.25.
    let (adv, _) = gae(&[0.0, 1.0], &[0.25, 0.5], 0.99, 0.95);
    let a1 = 0.5;
    let a0 = (0.99 * 0.5 - 0.25) + 0.99 * 0.95 * a1;
    assert!(
        (adv[1] - a1).abs() < 1e-12 && (adv[0] - a0).abs() < 1e-12,
        "{adv:?}"
    );
}

#[test]
fn an_update_changes_the_weights_and_the_export_runs_an_episode() {
    for arch in ["bigcam", "capam"] {
        let before = init(arch).weights;
        let p = run(arch, 1);
        assert!(p.curve[0].policy_decisions > 0, "{arch}: {:?}", p.curve[0]);
        assert_ne!(
            before,
            p.net.weights().expect("w"),
            "{arch}: weights unchanged"
        );
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join(format!("{arch}.onnx"));
        mrta_policy::writer::write(&p.net.export().expect("export"), &path).expect("write");
        let held_out = crate::data::scenarios(mrta_common::preset::Preset::Bigcam, 20, 3, 77, 1);
        let stats = crate::eval::evaluate(&path.to_string_lossy(), &held_out, 0)
            .expect("the exported file is accepted as a policy");
        assert_eq!(stats.scenarios, 1);
        assert!(stats.mean.is_finite());
    }
}

/// `mrta train --method ppo --init INIT --out OUT` at the test's small sizes: 1 iteration of
/// 1 episode, 1 held-out scenario.
fn ppo_args(init: &std::path::Path, out: &std::path::Path) -> crate::cli::TrainArgs {
    use crate::cli::{Method, TrainArgs};
    TrainArgs {
        method: Method::Ppo,
        kind: None,
        arch: None,
        preset: "bigcam".into(),
        graph: mrta_policy::cli::TaskGraphArgs::default(),
        tasks: 20,
        robots: 3,
        steps: 0,
        out: out.to_path_buf(),
        resume: None,
        teacher: None,
        deviations: None,
        follow: None,
        scenarios: 1,
        validation: 0,
        eval: 1,
        batch: 16,
        lr: None,
        mlp_width: None,
        seed: 5,
        hidden: 16,
        layers: 1,
        log_every: 1,
        checkpoint_every: 1,
        keep_checkpoints: false,
        init: Some(init.to_path_buf()),
        iterations: 1,
        episodes: 1,
        epsilon: 0.2,
        own_row: false,
        epochs: 1,
        entropy: 0.01,
        credit: 0.0,
        hard: 0.0,
        cells: Vec::new(),
    }
}

/// A written policy file's metadata value of `key` ("" when it has none).
fn card_meta(path: &std::path::Path, key: &str) -> String {
    let (m, _) = mrta_policy::tools::read_model(path).expect("onnx");
    m.metadata_props
        .iter()
        .find(|p| p.key == key)
        .map(|p| p.value.clone())
        .unwrap_or_default()
}

#[test]
fn ppo_from_a_policy_file_is_ppo_from_its_weights() {
    // A policy file of a checkpoint's weights: `--init FILE.onnx` reads back those weights and
    // the network's configuration, and the run is the checkpoint's run, iteration for
    // iteration (the same rollouts and updates), when the command line gives the same seed.
    let dir = tempfile::tempdir().expect("dir");
    let c = init("capam");
    let file = dir.path().join("capam-file.onnx");
    let net = Net::with_weights(c.config.spec().expect("spec"), &c.weights).expect("net");
    mrta_policy::writer::write(&net.export().expect("export"), &file).expect("write");
    let mut args = ppo_args(&file, &dir.path().join("from-file.onnx"));
    args.seed = c.config.seed;
    let (config, weights, said) = super::drive::policy_file_start(&args, &file).expect("start");
    assert_eq!(
        weights, c.weights,
        "the file's parameters in the network's order"
    );
    assert_eq!(
        (
            config.arch.as_str(),
            config.tasks,
            config.robots,
            config.hyper,
            config.td
        ),
        (
            c.config.arch.as_str(),
            c.config.tasks,
            c.config.robots,
            c.config.hyper,
            c.config.td
        )
    );
    assert!(said.starts_with("capam-file.onnx (sha256 "), "{said}");
    let mut from_file = Ppo::from_weights(config, weights, ppo(), "file".into()).expect("ppo");
    let mut from_ckpt = Ppo::from_imitation(c, ppo(), "ckpt".into()).expect("ppo");
    for _ in 0..2 {
        from_file.iterate().expect("iterate");
        from_ckpt.iterate().expect("iterate");
    }
    assert_eq!(
        from_file.net.weights().expect("w"),
        from_ckpt.net.weights().expect("w"),
        "the same run"
    );
    // Through the command line: the card names the file it started from.
    let report = crate::cli::run(&args, "mrta train --init capam-file.onnx").expect("run");
    assert_eq!(report.steps, 1);
    let init_said = card_meta(&args.out, "mrta.train.init");
    assert!(
        init_said.starts_with("capam-file.onnx (sha256 "),
        "{init_said}"
    );
    // Its description says what it started from (not an imitation run) and carries the start
    // file's own description, so a chain of runs from files keeps its lineage.
    let started = card_meta(&file, "mrta.description");
    assert!(!started.is_empty());
    assert!(
        init_said.ends_with(&format!(", whose card reads: {started}")),
        "{init_said}"
    );
    let description = card_meta(&args.out, "mrta.description");
    assert!(
        description.starts_with("capam direct policy: a trained policy file (capam-file.onnx ")
            && !description.contains("an imitation run"),
        "{description}"
    );
    assert_eq!(
        card_meta(&args.out, "mrta.name"),
        "from-file",
        "named after the written file"
    );
    let trained_on = card_meta(&args.out, "mrta.trained_on");
    assert!(
        !trained_on.contains("imitation seeds") && trained_on.contains("the start file's training"),
        "{trained_on}"
    );
    // A file without a trained network of this project's writer is refused by name.
    let handmade = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../policies/expert-incentive-bigcam.onnx");
    args.init = Some(handmade);
    let err = crate::cli::run(&args, "mrta train").expect_err("no trained network");
    assert!(
        format!("{err:#}").contains("not a trained policy file of this project"),
        "{err:#}"
    );
}

#[test]
fn mrta_train_method_ppo_writes_a_policy_with_its_model_card_and_resumes() {
    let dir = tempfile::tempdir().expect("dir");
    let init_path = dir.path().join("init.ckpt");
    init("capam").save(&init_path).expect("save");
    let out = dir.path().join("ppo.onnx");
    let mut args = ppo_args(&init_path, &out);
    let report = crate::cli::run(&args, "mrta train --method ppo").expect("ppo run");
    assert_eq!(report.steps, 1);
    assert_eq!(report.evaluation.len(), 3);
    let bytes = std::fs::read(&out).expect("policy file");
    let model = mrta_policy::LoadedModel::from_bytes(&bytes, "ppo").expect("contract");
    let meta = |k: &str| {
        model
            .contract
            .metadata
            .iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.clone())
    };
    assert_eq!(meta("mrta.train.method").as_deref(), Some("ppo"));
    assert_eq!(meta("mrta.train.iterations").as_deref(), Some("1"));
    assert!(meta("mrta.train.held_out").is_some());
    let csv = std::fs::read_to_string(dir.path().join("ppo.curve.csv")).expect("curve");
    assert_eq!(csv.lines().count(), 2, "{csv}");
    // --resume continues to --iterations 2 from the run's checkpoint.
    args.resume = Some(dir.path().join("ppo.ckpt"));
    args.iterations = 2;
    args.eval = 0;
    let report = crate::cli::run(&args, "mrta train --method ppo --resume").expect("resume");
    assert_eq!(report.steps, 2);
    // --init with that PPO checkpoint: a new stage (other worlds) up to --iterations in all,
    // and the card tells the stages apart.
    args.resume = None;
    args.init = Some(dir.path().join("ppo.ckpt"));
    args.cells = vec!["capamtd:12x2".parse().expect("cell")];
    args.credit = 0.5;
    args.hard = 2.0;
    let staged = dir.path().join("staged.onnx");
    args.out = staged.clone();
    let err = crate::cli::run(&args, "mrta train").expect_err("no iterations left");
    assert!(
        format!("{err:#}").contains("already run 2 iterations"),
        "{err:#}"
    );
    args.iterations = 3;
    let report = crate::cli::run(&args, "mrta train --init ppo.ckpt").expect("new stage");
    assert_eq!(report.steps, 3);
    let card = |k: &str| card_meta(&staged, k);
    assert_eq!(
        card("mrta.train.init"),
        "init.ckpt: capam taught by expert on bigcam 20x3"
    );
    assert_eq!(
        card("mrta.train.stages"),
        "1-2 from init.ckpt: capam taught by expert on bigcam 20x3; 3-3 from ppo.ckpt"
    );
    assert!(
        card("mrta.description").starts_with(
            "capam direct policy: an imitation run (init.ckpt: capam taught by expert"
        ),
        "{}",
        card("mrta.description")
    );
    let description = card("mrta.description");
    assert!(
        description.contains("3 iterations in 2 stages (iterations 1-2: 1 episodes each")
            && description.contains(
                "3-3: 1 episodes each, entropy 0.01, lr 0.00003, 0.5 of the reward credited \
                 per delivery (each trip's own part of the completion rate), each episode \
                 weighted (mean expert completion in its world / the expert's on it)^2, on \
                 worlds of capamtd:12x2 in turn"
            )
            && description.contains(
                "reward the completion rate less the expert's on the same scenario (the part \
                 not credited per delivery)"
            ),
        "{description}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.path().join("staged.curve.csv"))
            .expect("curve")
            .lines()
            .count(),
        4,
        "the curve goes on"
    );
    args.cells = Vec::new();
    args.credit = 0.0;
    args.hard = 0.0;
    args.init = Some(init_path.clone());
    args.out = out.clone();
    // --arch capam-busy runs the CapAM checkpoint's weights under the busy mask; a BiG-CAM
    // checkpoint's weights do not fit it.
    args.resume = None;
    args.iterations = 1;
    args.arch = Some("capam-busy".into());
    let busy = dir.path().join("busy.onnx");
    args.out = busy.clone();
    crate::cli::run(&args, "mrta train --method ppo --arch capam-busy").expect("busy ppo");
    let (m, _) = mrta_policy::tools::read_model(&busy).expect("onnx");
    let trained = mrta_policy::tools::trained_weights(&m).expect("trained");
    assert_eq!(trained.spec.arch, mrta_policy::arch::Arch::CapAmBusy);
    let busy_init = card_meta(&busy, "mrta.train.init");
    assert_eq!(
        busy_init,
        "init.ckpt: capam taught by expert on bigcam 20x3, its weights run as capam-busy"
    );
    let bigcam = dir.path().join("bigcam.ckpt");
    init("bigcam").save(&bigcam).expect("save");
    args.init = Some(bigcam);
    args.out = dir.path().join("refused.onnx");
    let err = crate::cli::run(&args, "mrta train").expect_err("other parameters");
    assert!(format!("{err:#}").contains("same parameters"), "{err:#}");
}

#[test]
fn the_loss_log_prob_at_the_rollout_weights_is_the_rollouts() {
    for (arch, own_row) in [
        ("bigcam", false),
        ("bigcam", true),
        ("capam", false),
        ("bigcam-residual", true),
    ] {
        let config = PpoConfig { own_row, ..ppo() };
        let mut p = Ppo::from_imitation(init(arch), config, "test".into()).expect("ppo");
        if arch == "bigcam-residual" {
            // A trained-looking start: the untrained log factors are all 0.
            let at = residual_query_at(&p.net.weights().expect("w"));
            set_query(&mut p.net, at, 0.7);
        }
        let ro = rollouts(&p.net, &p.config, &p.ppo, 0).expect("rollouts");
        let steps: Vec<&Step> = ro
            .iter()
            .flat_map(|r| r.steps.iter())
            .filter(|s| s.explored)
            .collect();
        assert!(!steps.is_empty());
        if own_row {
            // Only the deciding robot's row (slot 0) is drawn, in some steps at least.
            let t = 20;
            assert!(steps
                .iter()
                .all(|s| s.sample.edge_mask[t..].iter().all(|&m| m == 0.0)));
            assert!(steps.iter().any(|s| s.sample.edge_mask[..t].contains(&1.0)));
        }
        let samples: Vec<&Sample> = steps.iter().map(|s| &s.sample).collect();
        let b = batch(&samples, 20, 3).expect("batch");
        let out = p.net.forward(&b.inputs).expect("forward");
        let logp = match p.net.kind {
            Kind::Direct => output(&out, "scores")
                .expect("scores")
                .gather(&b.choice, 1)
                .expect("gather")
                .squeeze(1)
                .expect("squeeze"),
            Kind::Incentive => {
                lognormal_terms(
                    &output(&out, "weight_mean").expect("m"),
                    &output(&out, "weight_std").expect("s"),
                    &b.edges,
                    &b.edge_mask,
                )
                .expect("terms")
                .0
            }
            Kind::Residual => {
                gaussian_terms(
                    &output(&out, "log_factor").expect("m"),
                    &output(&out, "log_factor_std").expect("s"),
                    &b.edges,
                    &b.edge_mask,
                )
                .expect("terms")
                .0
            }
        };
        let logp = logp.to_vec1::<f32>().expect("v");
        for (s, l) in steps.iter().zip(&logp) {
            let tol = 1e-3 * (1.0 + s.old_logp.abs());
            assert!(
                (s.old_logp - l).abs() < tol,
                "{arch}: rollout log-prob {} vs batch {l}",
                s.old_logp
            );
        }
    }
}

#[test]
fn lognormal_terms_match_the_closed_form() {
    let dev = &Device::Cpu;
    let (m, s, w) = (0.5f64, 0.1f64, 0.6f64);
    let t = |v: f64| Tensor::from_vec(vec![v as f32], (1, 1, 1), dev).expect("t");
    let (lp, ent) = lognormal_terms(&t(m), &t(s), &t(w), &t(1.0)).expect("terms");
    let s2 = (1.0 + (s / m).powi(2)).ln();
    let mu = m.ln() - 0.5 * s2;
    let want =
        -w.ln() - 0.5 * (2.0 * std::f64::consts::PI * s2).ln() - (w.ln() - mu).powi(2) / (2.0 * s2);
    let got = f64::from(lp.to_vec1::<f32>().expect("v")[0]);
    assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    // The entropy of ln w (the scale-free part; see lognormal_terms).
    let want_ent = 0.5 + 0.5 * (2.0 * std::f64::consts::PI * s2).ln();
    let got_ent = f64::from(ent.to_vec1::<f32>().expect("v")[0]);
    assert!((got_ent - want_ent).abs() < 1e-4, "{got_ent} vs {want_ent}");
}

#[test]
fn the_rollout_draws_and_log_probs_are_the_deployed_policys() {
    use mrta_common::rng::{StableRng, Stream};
    use mrta_policy::onnx_policy::MaskedSoftmax;
    // Scores of the depot and five tasks (a log-softmax, as the networks give, and a raw one).
    let raw = [0.3f32, -1.2, 2.5, 0.0, -0.4, 1.1];
    let top = raw.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let lse = top + raw.iter().map(|s| (s - top).exp()).sum::<f32>().ln();
    let normalised: Vec<f32> = raw.iter().map(|s| s - lse).collect();
    let masks: [[bool; 6]; 5] = [
        [true; 6],
        [true, false, true, true, false, true],
        [true, false, false, false, true, false],
        // All but one masked: the depot only (what the policies meet), and task 4 only.
        [true, false, false, false, false, false],
        [false, false, false, false, true, false],
    ];
    for scores in [&raw[..], &normalised[..]] {
        for mask in masks {
            let allowed = |e: usize| mask[e];
            for seed in 0..25 {
                let mut ours = StableRng::new(seed, Stream::Robot(2));
                let mut deployed = ours.clone();
                let (e, logp) = rollout::draw_direct(scores, allowed, &mut ours).expect("draw");
                let policy = MaskedSoftmax::new(scores, allowed).expect("finite");
                assert_eq!(policy.draw(&mut deployed), e, "{mask:?} seed {seed}");
                assert!(mask[e], "{mask:?}: drew masked entry {e}");
                assert_eq!(
                    logp.to_bits(),
                    (policy.log_prob(e) as f32).to_bits(),
                    "{mask:?} seed {seed}: rollout log-prob {logp} vs the policy's"
                );
                if mask.iter().filter(|&&m| m).count() == 1 {
                    assert_eq!(logp, 0.0, "the only allowed entry has probability 1");
                }
            }
        }
    }
}

/// Where the residual network's zero-initialised query projection is among its parameters:
/// the only parameter that is all zeros untrained (so every log factor is 0).
fn residual_query_at(w: &[Vec<f32>]) -> usize {
    let zero: Vec<usize> = (0..w.len())
        .filter(|&i| w[i].len() > 1 && w[i].iter().all(|&v| v == 0.0))
        .collect();
    assert_eq!(zero.len(), 1, "one zero-initialised weight matrix");
    zero[0]
}

/// Gives the residual network's query projection (0 untrained) deterministic entries in
/// [-scale, scale]: a trained-looking residual.
fn set_query(net: &mut Net, at: usize, scale: f32) {
    let mut w = net.weights().expect("w");
    for (i, v) in w[at].iter_mut().enumerate() {
        *v = scale * ((i as f32) * 0.618_034).sin();
    }
    *net = Net::with_weights(net.spec, &w).expect("net");
}

/// The residual policy untrained is the expert: with no exploration every rollout completes
/// exactly what the expert completes on its scenario, also on worlds larger than the crop
/// (where the rest of the bigraph keeps the expert's weights); a non-zero correction changes
/// some episode; an update moves the query projection off 0, and the export runs as a policy
/// file.
#[test]
fn the_untrained_residual_is_the_expert_and_ppo_moves_it() {
    let greedy = PpoConfig {
        epsilon: 0.0,
        episodes: 4,
        cells: vec![
            "20x3".parse().expect("cell"),
            "capamtd:45x7".parse().expect("cell"),
        ],
        ..ppo()
    };
    let mut p = Ppo::from_imitation(init("bigcam-residual"), greedy, "test".into()).expect("ppo");
    let ro = rollouts(&p.net, &p.config, &p.ppo, 0).expect("rollouts");
    for (n, r) in ro.iter().enumerate() {
        let (preset, tasks, robots) = p.ppo.cell(&p.config, n as u64).expect("cell");
        let want = [(Preset::Bigcam, 20, 3), (Preset::Capamtd, 45, 7)][n % 2];
        assert_eq!((preset, tasks, robots), want);
        let env = Env::new(&preset.generate(tasks, robots, r.scenario_seed));
        let brains = (0..env.robots)
            .map(|k| RobotBrain::new(&env, k, Box::new(Expert)))
            .collect();
        let episode = local::run(&env, brains, &mut local::Quiet);
        let done = episode.world.done_at.iter().filter(|d| d.is_some()).count();
        assert_eq!(
            r.expert_completion,
            done as f64 / tasks as f64,
            "the world of cell {n}"
        );
        assert_eq!(
            r.completion, r.expert_completion,
            "rollout {n} is the expert's"
        );
        assert!(r.steps.iter().all(|s| !s.explored));
    }
    let at = residual_query_at(&p.net.weights().expect("w"));
    set_query(&mut p.net, at, 5.0);
    let changed = rollouts(&p.net, &p.config, &p.ppo, 0).expect("rollouts");
    assert!(
        changed
            .iter()
            .zip(&ro)
            .any(|(a, b)| a.completion != b.completion),
        "a correction of up to e changes some episode"
    );
    let p = run("bigcam-residual", 1);
    assert!(p.curve[0].policy_decisions > 0, "{:?}", p.curve[0]);
    let w = p.net.weights().expect("w");
    assert!(
        w[at].iter().any(|&v| v != 0.0),
        "the update moved the query projection off 0"
    );
    let dir = tempfile::tempdir().expect("dir");
    let path = dir.path().join("residual.onnx");
    mrta_policy::writer::write(&p.net.export().expect("export"), &path).expect("write");
    let held_out = crate::data::scenarios(Preset::Bigcam, 20, 3, 77, 1);
    let stats = crate::eval::evaluate(&path.to_string_lossy(), &held_out, 0).expect("a policy");
    assert_eq!(stats.scenarios, 1);
}

#[test]
fn gaussian_terms_match_the_closed_form() {
    let dev = &Device::Cpu;
    let (m, s, z) = (0.2f64, 0.15f64, -0.05f64);
    let t = |v: f64| Tensor::from_vec(vec![v as f32], (1, 1, 1), dev).expect("t");
    let (lp, ent) = gaussian_terms(&t(m), &t(s), &t(z), &t(1.0)).expect("terms");
    let want = -s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln() - (z - m).powi(2) / (2.0 * s * s);
    let got = f64::from(lp.to_vec1::<f32>().expect("v")[0]);
    assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    let want_ent = 0.5 + 0.5 * (2.0 * std::f64::consts::PI * s * s).ln();
    let got_ent = f64::from(ent.to_vec1::<f32>().expect("v")[0]);
    assert!((got_ent - want_ent).abs() < 1e-4, "{got_ent} vs {want_ent}");
    // Masked edges count for nothing.
    let (lp, _) = gaussian_terms(&t(m), &t(s), &t(z), &t(0.0)).expect("terms");
    assert_eq!(lp.to_vec1::<f32>().expect("v")[0], 0.0);
}

#[test]
fn rollout_cells_parse_and_refuse_by_name() {
    let c: RolloutCell = "capamtd:100x13".parse().expect("cell");
    assert_eq!(
        (c.preset.as_deref(), c.tasks, c.robots),
        (Some("capamtd"), 100, 13)
    );
    assert_eq!(c.to_string(), "capamtd:100x13");
    assert_eq!(
        "50x6".parse::<RolloutCell>().expect("cell").to_string(),
        "50x6"
    );
    for (bad, says) in [
        ("nowhere:50x6", "unknown preset"),
        ("50by6", "expected [PRESET:]TASKSxROBOTS"),
        ("0x6", "tasks must be 1"),
        ("50xmany", "not a number of robots"),
    ] {
        let err = bad.parse::<RolloutCell>().expect_err(bad);
        assert!(err.contains(says), "{bad}: {err}");
    }
}
