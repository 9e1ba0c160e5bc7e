//! Helpers shared by the ONNX policy tests (tests/policy.rs, tests/policy_runs.rs).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mrta_common::decision::{
    expert_edge, tie_break, BuiltinPolicy, Expert, Policy, View, Workspace,
};
use mrta_common::env::Env;
use mrta_common::knowledge::Knowledge;
use mrta_common::local::{self, LocalEngine, Quiet};
use mrta_common::preset::Preset;
use mrta_common::result::Decision;
use mrta_common::robot::RobotBrain;
use mrta_common::world::RobotState;
use mrta_policy::arch::expert::{self, ExpertConstants};
use mrta_policy::arch::{self, Arch, ArchSpec, Hyper};
use mrta_policy::contract::{Input, Size};
use mrta_policy::features::Features;
use mrta_policy::tract_onnx::pb;
use mrta_policy::tract_onnx::prelude::*;
use mrta_policy::writer::{self, Dim, GraphBuilder, Meta};
use mrta_policy::{LoadedModel, PolicySpec, Sampling};

pub fn write(dir: &Path, name: &str, model: &pb::ModelProto) -> PathBuf {
    let path = dir.join(name);
    writer::write(model, &path).expect("write model");
    path
}

pub fn expert_model(env: &Env, tasks: Size, robots: Size) -> pb::ModelProto {
    expert::build(&ExpertConstants::of(env), tasks, robots)
}

/// The decision log and the fallback count of a local run.
pub fn run(env: &Env, spec: &PolicySpec, seed: u64) -> (Vec<Decision>, u64) {
    let brains: Vec<RobotBrain> = (0..env.robots)
        .map(|k| RobotBrain::new(env, k, spec.instantiate(seed, k)))
        .collect();
    let episode = local::run(env, brains, &mut Quiet);
    (episode.decisions, spec.fallbacks())
}

pub fn run_builtin(env: &Env, policy: BuiltinPolicy, seed: u64) -> Vec<Decision> {
    let brains: Vec<RobotBrain> = (0..env.robots)
        .map(|k| RobotBrain::new(env, k, policy.instantiate(seed, k)))
        .collect();
    local::run(env, brains, &mut Quiet).decisions
}

/// The refusal message of loading `model` through `--policy`.
pub fn refusal(dir: &Path, name: &str, model: &pb::ModelProto) -> String {
    let path = write(dir, name, model);
    let value = path.to_str().expect("utf-8 path");
    match PolicySpec::parse(value, Sampling::default()) {
        Ok(_) => panic!("{name} was accepted"),
        Err(e) => {
            let msg = e.to_string();
            eprintln!("{msg}");
            assert!(msg.contains(name), "the message names the file: {msg}");
            msg
        }
    }
}

pub fn graph_mut(m: &mut pb::ModelProto) -> &mut pb::GraphProto {
    m.graph.as_mut().expect("graph")
}

pub fn input_dims<'a>(
    m: &'a mut pb::ModelProto,
    name: &str,
) -> &'a mut Vec<pb::tensor_shape_proto::Dimension> {
    let info = graph_mut(m)
        .input
        .iter_mut()
        .find(|i| i.name == name)
        .expect("input");
    match info.r#type.as_mut().and_then(|t| t.value.as_mut()) {
        Some(pb::type_proto::Value::TensorType(t)) => &mut t.shape.as_mut().expect("shape").dim,
        None => panic!("typed"),
    }
}

pub fn fixed(n: i64) -> pb::tensor_shape_proto::Dimension {
    pb::tensor_shape_proto::Dimension {
        denotation: String::new(),
        value: Some(pb::tensor_shape_proto::dimension::Value::DimValue(n)),
    }
}

pub fn small_env(preset: Preset, tasks: usize, robots: u32, seed: u64) -> Env {
    Env::new(&preset.generate(tasks, robots, seed))
}

pub fn meta(kind: mrta_policy::contract::Kind) -> Meta {
    Meta {
        kind,
        tasks: Size::Dynamic,
        robots: Size::Dynamic,
        task_graph: mrta_policy::contract::TaskGraph::Feature,
        name: "test".into(),
        description: "a test graph".into(),
        trained_on: "nothing".into(),
        extra: vec![],
    }
}

pub fn tiny() -> Hyper {
    Hyper {
        hidden: 16,
        heads: 4,
        ..Hyper::PAPER
    }
}
