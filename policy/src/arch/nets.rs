//! The three learned architectures as graphs over the contract's inputs.

use super::blocks::{busy_mask, compat, gcaps, mask_bias3, mask_bias4, masked_mean, mha, mlp};
use super::ops::Ops;
use super::{Arch, ArchSpec};
use crate::contract::{Kind, ROBOT_FEATURES, TASK_FEATURES};
use crate::writer::{size_dim, Dim, GraphBuilder, Meta};
use tract_onnx::pb;

/// The residual BiG-CAM's bound on the log factor: the expert's weight is scaled by at most
/// e (and at least 1 / e); the centred one's factor is within twice the bound.
pub const RESIDUAL_BOUND: f32 = 1.0;

/// The residual BiG-CAM's `log_factor_std` range, (lowest, highest).
pub const RESIDUAL_STD: (f32, f32) = (0.02, 0.3);

/// The architecture of `spec` over the contract's inputs, written once for every backend:
/// declares the inputs, computes, declares the outputs; returns the policy kind.
pub fn forward<O: Ops>(b: &mut O, spec: &ArchSpec) -> Result<Kind, O::Error> {
    let hp = &spec.hyper;
    let h = hp.hidden;
    let one = Dim::Fixed(1);
    let t = size_dim(spec.tasks, "T", 0);
    let t1 = size_dim(spec.tasks, "T", 1);
    let r = size_dim(spec.robots, "R", 0);
    let tf = b.input(
        "task_features",
        &[one.clone(), t.clone(), Dim::Fixed(TASK_FEATURES as i64)],
    )?;
    let tm = b.input("task_mask", &[one.clone(), t.clone()])?;
    let rf = b.input(
        "robot_features",
        &[one.clone(), r.clone(), Dim::Fixed(ROBOT_FEATURES as i64)],
    )?;
    let rm = b.input("robot_mask", &[one.clone(), r.clone()])?;
    let kind = match spec.arch {
        Arch::BigCam | Arch::BigCamResidual | Arch::BigCamResidualCentred => {
            let tg = b.input("task_graph", &[one.clone(), t.clone(), t.clone()])?;
            let rg = b.input("robot_graph", &[one.clone(), r.clone(), r.clone()])?;
            let et = gcaps(b, &tf, TASK_FEATURES, &tg, &tm, hp)?;
            let er = gcaps(b, &rf, ROBOT_FEATURES, &rg, &rm, hp)?;
            // Robot queries see the task graph's summary.
            let gt = masked_mean(b, &et, &tm)?;
            let gt = b.linear(&gt, h, h, false)?;
            let q = b.add(&er, &gt)?;
            let bias = mask_bias4(b, &tm)?;
            let dims = [one.clone(), r.clone(), t.clone()];
            if spec.arch == Arch::BigCam {
                for name in ["weight_mean", "weight_std"] {
                    let g = mha(b, &q, &et, Some(&bias), hp)?;
                    let l = compat(b, &g, &et, hp)?;
                    let sp = b.softplus(&l)?;
                    let w = b.add_scalar(&sp, 1e-6)?;
                    b.output(&w, name, &dims)?;
                }
                Kind::Incentive
            } else {
                // log_factor = B tanh((g Wq)(et Wk)^T / sqrt(h)), the decoder's compatibility
                // with its query projection Wq starting at 0: the untrained file outputs exactly
                // 0 on every edge, so it decides as the expert, and the first updates reach
                // every entry of Wq (a zero scalar gain on the logits would give them one
                // direction to learn in, and none to the encoders).
                let g = mha(b, &q, &et, Some(&bias), hp)?;
                let wq = b.param(&[h, h], 0.0)?;
                let qp = b.matmul(&g, &wq)?;
                let kp = b.linear(&et, h, h, false)?;
                let kt = b.transpose(&kp, &[0, 2, 1])?;
                let s = b.matmul(&qp, &kt)?;
                let s = b.mul_scalar(&s, 1.0 / (h as f32).sqrt())?;
                let th = b.tanh(&s)?;
                let mut lf = b.mul_scalar(&th, RESIDUAL_BOUND)?;
                if spec.arch == Arch::BigCamResidualCentred {
                    // Minus the row's mean over the open tasks: [1, R, T] - [1, R, 1].
                    let tm3 = b.unsqueeze(&tm, &[1])?;
                    let m = b.mul(&lf, &tm3)?;
                    let s = b.reduce_sum(&m, &[2], true)?;
                    let n = b.reduce_sum(&tm, &[1], true)?;
                    let n = b.max_scalar(&n, 1.0)?;
                    let n = b.unsqueeze(&n, &[2])?;
                    let mean = b.div(&s, &n)?;
                    let neg = b.mul_scalar(&mean, -1.0)?;
                    lf = b.add(&lf, &neg)?;
                }
                b.output(&lf, "log_factor", &dims)?;
                // log_factor_std in (S_MIN, S_MAX): mid + half tanh(l / C).
                let g = mha(b, &q, &et, Some(&bias), hp)?;
                let l = compat(b, &g, &et, hp)?;
                let l = b.mul_scalar(&l, 1.0 / hp.clip)?;
                let th = b.tanh(&l)?;
                let half = (RESIDUAL_STD.1 - RESIDUAL_STD.0) / 2.0;
                let s = b.mul_scalar(&th, half)?;
                let s = b.add_scalar(&s, RESIDUAL_STD.0 + half)?;
                b.output(&s, "log_factor_std", &dims)?;
                Kind::Residual
            }
        }
        Arch::CapAm | Arch::CapAmBusy | Arch::Mlp => {
            let et = if spec.arch != Arch::Mlp {
                let tg = b.input("task_graph", &[one.clone(), t.clone(), t.clone()])?;
                gcaps(b, &tf, TASK_FEATURES, &tg, &tm, hp)?
            } else {
                mlp(b, &tf, TASK_FEATURES, hp)?
            };
            let depot = b.input("depot", &[one.clone(), Dim::Fixed(2)])?;
            let am = b.input("action_mask", &[one.clone(), t1.clone()])?;
            let d3 = b.unsqueeze(&depot, &[1])?;
            let de = b.linear(&d3, 2, h, true)?;
            let nodes = b.concat(&[&de, &et], 1)?; // [B, T + 1, h]
                                                   // Context: the task graph's summary, the deciding robot and the sum of robots.
            let g = masked_mean(b, &et, &tm)?;
            let r0 = b.slice(&rf, 1, 0, 1)?;
            let rm3 = b.unsqueeze(&rm, &[2])?;
            let rfm = b.mul(&rf, &rm3)?;
            let rs = b.reduce_sum(&rfm, &[1], true)?;
            let rc = b.concat(&[&r0, &rs], -1)?;
            let rc = b.linear(&rc, 2 * ROBOT_FEATURES, h, true)?;
            let ctx = b.add(&g, &rc)?;
            let bias4 = mask_bias4(b, &am)?;
            let glimpse = mha(b, &ctx, &nodes, Some(&bias4), hp)?;
            let logits = compat(b, &glimpse, &nodes, hp)?;
            // The busy CapAM masks the depot's score only: its glimpse still attends to the
            // depot, so every task's score is the plain CapAM's.
            let bias3 = if spec.arch == Arch::CapAmBusy {
                let busy = busy_mask(b, &am, &rf, &depot)?;
                mask_bias3(b, &busy)?
            } else {
                mask_bias3(b, &am)?
            };
            let logits = b.add(&logits, &bias3)?;
            let lp = b.log_softmax_last(&logits)?;
            let scores = b.reshape(&lp, &[0, -1])?;
            b.output(&scores, "scores", &[one, t1])?;
            Kind::Direct
        }
    };
    Ok(kind)
}

/// The model of `spec`, weights random from its seed.
pub fn build(spec: &ArchSpec) -> Result<pb::ModelProto, String> {
    build_on(GraphBuilder::new(spec.seed), spec)
}

/// The model of `spec` with the given (trained) parameters, in creation order.
pub fn build_with(spec: &ArchSpec, weights: Vec<Vec<f32>>) -> Result<pb::ModelProto, String> {
    build_on(GraphBuilder::with_weights(weights), spec)
}

fn build_on(mut b: GraphBuilder, spec: &ArchSpec) -> Result<pb::ModelProto, String> {
    let hp = &spec.hyper;
    let kind = forward(&mut b, spec)?;
    b.weights.finish()?;
    let name = format!("{}-untrained-seed{}", spec.arch.name(), spec.seed);
    let meta = Meta {
        kind,
        tasks: spec.tasks,
        robots: spec.robots,
        task_graph: spec.task_graph,
        name,
        description: format!(
            "untrained {} architecture, random weights from seed {}: to be trained, not a \
             policy to deploy",
            spec.arch.name(),
            spec.seed
        ),
        trained_on: "nothing (untrained)".into(),
        extra: vec![
            ("mrta.arch".into(), spec.arch.name().into()),
            ("mrta.hyper".into(), hp.to_json()),
        ],
    };
    Ok(b.finish(spec.arch.name(), &meta))
}
