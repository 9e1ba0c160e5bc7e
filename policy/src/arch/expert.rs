//! The expert incentive of SPEC 4.1 as an ONNX graph, from the contract's inputs only:
//!
//! `weight_mean[r, i] = l * exp(-(s_r - t) / alpha - d(q_r, x_i) / (v alpha))`,
//! `l = range_r - d(q_r, x_i) - d(x_i, depot)`,
//!
//! which is the expert weight `l * exp(-f / alpha)` (f = s_r + d / v) times `exp(t / alpha)`,
//! a factor common to every edge of a decision: the matching and the SPEC 4 rule are unchanged
//! by it (the tie-break is a factor too). Range is fed as range / max_range, so the scenario's
//! max_range, speed and alpha are constants of the file: a file is written for one scenario
//! (or a family with the same three numbers).

use tract_onnx::pb;

use crate::contract::{Kind, Size, TaskGraph, ROBOT_FEATURES, TASK_FEATURES};
use crate::writer::{size_dim, Dim, GraphBuilder, Meta};

/// The scenario constants the expert incentive needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExpertConstants {
    pub max_range: f64,
    pub speed: f64,
    /// The latest deadline (SPEC 4.1).
    pub alpha: f64,
}

impl ExpertConstants {
    pub fn of(env: &mrta_common::env::Env) -> Self {
        ExpertConstants {
            max_range: env.max_range,
            speed: env.speed,
            alpha: env.alpha,
        }
    }
}

/// Euclidean norm over the last axis, keeping it: [.., 2] -> [.., 1].
fn norm(b: &mut GraphBuilder, diff: &str) -> String {
    let sq = b.mul(diff, diff);
    let s = b.reduce_sum(&sq, &[-1]);
    b.unary("Sqrt", &s)
}

/// The expert incentive graph (kind `incentive`, sizes `tasks` x `robots`).
pub fn build(c: &ExpertConstants, tasks: Size, robots: Size) -> pb::ModelProto {
    let mut b = GraphBuilder::new(0);
    let one = Dim::Fixed(1);
    let t = size_dim(tasks, "T", 0);
    let r = size_dim(robots, "R", 0);
    let rf = b.input(
        "robot_features",
        &[one.clone(), r.clone(), Dim::Fixed(ROBOT_FEATURES as i64)],
    );
    let tf = b.input(
        "task_features",
        &[one.clone(), t.clone(), Dim::Fixed(TASK_FEATURES as i64)],
    );
    let depot = b.input("depot", &[one.clone(), Dim::Fixed(2)]);
    let q = b.slice(&rf, 2, 0, 2); // [1, R, 2]
    let q = b.unsqueeze(&q, &[2]); // [1, R, 1, 2]
    let x = b.slice(&tf, 2, 0, 2); // [1, T, 2]
    let x4 = b.unsqueeze(&x, &[1]); // [1, 1, T, 2]
    let diff = b.sub(&q, &x4); // [1, R, T, 2]
    let d = norm(&mut b, &diff); // [1, R, T, 1]
    let d = b.reshape(&d, &[0, 0, -1]); // [1, R, T]
    let dep = b.unsqueeze(&depot, &[1]); // [1, 1, 2]
    let to_depot = b.sub(&x, &dep); // [1, T, 2]
    let dd = norm(&mut b, &to_depot); // [1, T, 1]
    let dd = b.transpose(&dd, &[0, 2, 1]); // [1, 1, T]
    let range = b.slice(&rf, 2, 2, 3); // [1, R, 1]: range / max_range
    let range = b.mul_scalar(&range, c.max_range as f32);
    let l = b.sub(&range, &d);
    let l = b.sub(&l, &dd);
    let start = b.slice(&rf, 2, 4, 5); // [1, R, 1]: (s - t) / alpha
    let travel = b.mul_scalar(&d, (1.0 / (c.speed * c.alpha)) as f32);
    let f = b.add(&start, &travel);
    let neg = b.unary("Neg", &f);
    let e = b.unary("Exp", &neg);
    let w = b.mul(&l, &e);
    b.output(&w, "weight_mean", &[one, r, t]);
    let meta = Meta {
        kind: Kind::Incentive,
        tasks,
        robots,
        task_graph: TaskGraph::Feature,
        name: "expert-incentive".into(),
        description: format!(
            "the expert incentive of SPEC 4.1 (BiG-MRTA) written as a graph, for max_range {}, \
             speed {}, alpha {}: not learned",
            c.max_range, c.speed, c.alpha
        ),
        trained_on: "nothing (hand-written rule)".into(),
        extra: vec![("mrta.arch".into(), "expert-incentive".into())],
    };
    b.finish("expert_incentive", &meta)
}
