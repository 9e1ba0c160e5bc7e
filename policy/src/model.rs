//! A policy file loaded once per process: metadata and interface checked (contract.rs), the
//! graph typed with the contract's sizes (symbols `T` and `R` from the model's own scope for
//! dynamic sizes), its outputs checked, then optimised into a runnable plan that every robot
//! of the process shares.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mrta_common::files::{read_bounded, FileError, POLICY_FILE_MAX};
use prost::Message;
use sha2::{Digest, Sha256};
use tract_onnx::pb;
use tract_onnx::prelude::*;

use crate::contract::{
    check_interface, expected_shape, read_contract, Axis, Contract, ContractError, Input,
    Interface, Output, ShapeText,
};

/// A refusal to load a policy file, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    // The cause is part of the message and deliberately not a `source()`: callers print
    // chains with `{:#}`, which would repeat it.
    #[error("policy file {path}: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    /// Not a regular file, or over [`mrta_common::files::POLICY_FILE_MAX`]: refused unread.
    #[error(transparent)]
    File(mrta_common::files::FileError),
    #[error(
        "policy file {path} does not fit the policy contract (docs/policy-contract.md): {cause}"
    )]
    Contract {
        path: String,
        cause: Box<ContractError>,
    },
}

/// A checked, optimised policy.
#[derive(Debug)]
pub struct LoadedModel {
    pub contract: Contract,
    pub interface: Interface,
    /// Where it came from (a path, or a label for in-memory models).
    pub source: String,
    /// SHA-256 of the file's bytes, hex.
    pub sha256: String,
    /// Number of f32 weights in the file.
    pub parameters: usize,
    plan: Arc<TypedSimplePlan>,
    /// Position of each contract output in the plan's outputs.
    weight_mean: Option<usize>,
    weight_std: Option<usize>,
    scores: Option<usize>,
    /// The topological task graphs its instances computed (a `topological` file only).
    pub td: Arc<crate::td::TdShared>,
}

fn tract_err(stage: &'static str) -> impl FnOnce(TractError) -> ContractError {
    move |e| ContractError::Tract {
        stage,
        message: format!("{e:#}"),
    }
}

/// Number of f32 weights a model carries (initializers and Constant nodes).
pub fn parameter_count(model: &pb::ModelProto) -> usize {
    let Some(graph) = &model.graph else {
        return 0;
    };
    let size = |t: &pb::TensorProto| {
        if t.data_type == pb::tensor_proto::DataType::Float as i32 {
            t.dims.iter().map(|&d| d.max(0) as usize).product::<usize>()
        } else {
            0
        }
    };
    let consts: usize = graph
        .node
        .iter()
        .filter(|n| n.op_type == "Constant")
        .flat_map(|n| n.attribute.iter().filter_map(|a| a.t.as_ref()))
        .map(size)
        .sum();
    graph.initializer.iter().map(size).sum::<usize>() + consts
}

/// Called between the stages of loading a file (after the graph is read, after it is typed,
/// after it is optimised); see [`set_stage_hook`].
static STAGE_HOOK: std::sync::OnceLock<fn()> = std::sync::OnceLock::new();

/// Sets, once per process, a function [`LoadedModel::load`] calls between its stages: a
/// robot-node gives back there the code pages the finished stage ran (each stage runs code
/// of its own, which would otherwise add up in the load's peak memory). Later calls are
/// ignored.
pub fn set_stage_hook(hook: fn()) {
    let _ = STAGE_HOOK.set(hook);
}

fn stage_done() {
    if let Some(hook) = STAGE_HOOK.get() {
        hook();
    }
}

impl LoadedModel {
    /// Reads (a regular file of at most [`POLICY_FILE_MAX`] bytes), checks and optimises the
    /// file at `path`.
    pub fn load(path: &Path) -> Result<LoadedModel, LoadError> {
        let bytes = read_bounded(path, POLICY_FILE_MAX, "policy file").map_err(|e| match e {
            FileError::Read { path, source, .. } => LoadError::Io {
                path,
                cause: source,
            },
            other => LoadError::File(other),
        })?;
        let label = path.display().to_string();
        Self::from_vec(bytes, &label).map_err(|cause| LoadError::Contract {
            path: label,
            cause: Box::new(cause),
        })
    }

    /// Checks and optimises a model given as bytes.
    pub fn from_bytes(bytes: &[u8], label: &str) -> Result<LoadedModel, ContractError> {
        Self::from_vec(bytes.to_vec(), label)
    }

    /// The same, consuming the bytes: each stage's copy of the weights (file bytes, protobuf,
    /// tract's inference model) is dropped as soon as the next exists, which keeps a robot's
    /// peak memory down (a process loads its model once, at start).
    fn from_vec(bytes: Vec<u8>, label: &str) -> Result<LoadedModel, ContractError> {
        let proto =
            pb::ModelProto::decode(&bytes[..]).map_err(|e| ContractError::Decode(e.to_string()))?;
        let sha256 = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        drop(bytes);
        Self::from_proto(proto, label, sha256)
    }

    fn from_proto(
        proto: pb::ModelProto,
        label: &str,
        sha256: String,
    ) -> Result<LoadedModel, ContractError> {
        let contract = read_contract(&proto)?;
        let interface = check_interface(&proto, &contract)?;
        let parameters = parameter_count(&proto);
        let mut model = tract_onnx::onnx()
            .with_ignore_output_shapes(true)
            .model_for_proto_model(&proto)
            .map_err(tract_err("read the graph"))?;
        drop(proto);
        stage_done();
        let t = model.symbols.sym("T");
        let r = model.symbols.sym("R");
        let dim = |a: Axis| -> TDim {
            match contract.axis_size(a) {
                Some(n) => n.to_dim(),
                None => match a {
                    Axis::T => TDim::Sym(t.clone()),
                    Axis::R => TDim::Sym(r.clone()),
                    Axis::T1 => TDim::Sym(t.clone()) + 1,
                    Axis::N(n) => n.to_dim(),
                },
            }
        };
        for (ix, input) in interface.inputs.iter().enumerate() {
            let shape: TVec<TDim> = input.shape().iter().map(|&a| dim(a)).collect();
            model
                .set_input_fact(ix, InferenceFact::dt_shape(f32::datum_type(), shape))
                .map_err(tract_err("set the input facts"))?;
        }
        let typed = model
            .into_typed()
            .map_err(tract_err("type the graph with the contract's input shapes"))?;
        stage_done();
        for (ix, out) in interface.outputs.iter().enumerate() {
            let fact = typed
                .output_fact(ix)
                .map_err(tract_err("read the output facts"))?;
            let want: TVec<TDim> = out.shape().iter().map(|&a| dim(a)).collect();
            let got: Vec<TDim> = fact.shape.iter().map(|d| d.clone().simplify()).collect();
            let want: Vec<TDim> = want.into_iter().map(|d| d.simplify()).collect();
            if fact.datum_type != f32::datum_type() {
                return Err(ContractError::ElementType {
                    what: "output",
                    name: out.name().to_string(),
                    found: format!("{:?} (as computed)", fact.datum_type),
                });
            }
            if got != want {
                let found = format!(
                    "[{}]",
                    got.iter()
                        .map(|d| d.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
                return Err(ContractError::OutputShape {
                    name: out.name().to_string(),
                    found,
                    expected: {
                        let (sym, num) = (
                            ShapeText(out.shape()).to_string(),
                            expected_shape(out.shape(), &contract),
                        );
                        if sym == num {
                            sym
                        } else {
                            format!("{sym} = {num}")
                        }
                    },
                });
            }
        }
        let plan = optimise(typed)
            .map_err(tract_err("optimise the graph"))?
            .into_runnable()
            .map_err(tract_err("make the graph runnable"))?;
        stage_done();
        // A dry run on zero inputs (3 tasks x 2 robots where dynamic): a graph that cannot run
        // is refused now, before any robot moves.
        let size = |a: Axis| match contract.axis_size(a) {
            Some(n) => n,
            None => match a {
                Axis::T1 => 4,
                Axis::R => 2,
                _ => 3,
            },
        };
        let mut probe: TVec<TValue> = tvec![];
        for input in &interface.inputs {
            let shape: Vec<usize> = input.shape().iter().map(|&a| size(a)).collect();
            let t = Tensor::zero::<f32>(&shape).map_err(tract_err("make a test input"))?;
            probe.push(t.into_tvalue());
        }
        plan.run(probe)
            .map_err(tract_err("run the graph on zero test inputs"))?;
        let find = |o: Output| interface.outputs.iter().position(|&x| x == o);
        Ok(LoadedModel {
            weight_mean: find(Output::WeightMean),
            weight_std: find(Output::WeightStd),
            scores: find(Output::Scores),
            parameters,
            contract,
            interface,
            source: label.to_string(),
            sha256,
            plan,
            td: Arc::default(),
        })
    }

    /// A run state of the plan (one per robot; reused for every decision).
    pub fn spawn(&self) -> TractResult<TypedSimpleState> {
        self.plan.spawn()
    }

    pub fn declares(&self, input: Input) -> bool {
        self.interface.inputs.contains(&input)
    }

    pub fn weight_mean(&self) -> Option<usize> {
        self.weight_mean
    }
    pub fn weight_std(&self) -> Option<usize> {
        self.weight_std
    }
    pub fn scores(&self) -> Option<usize> {
        self.scores
    }
    /// Position of a contract output among the plan's outputs, if the file declares it.
    pub fn output(&self, o: Output) -> Option<usize> {
        self.interface.outputs.iter().position(|&x| x == o)
    }
}

/// tract's optimisation (`into_optimized`: declutter, then codegen) without its declutter pass
/// `ConcatThenEinsum`. That pass rewrites a product whose summed axis is a concatenation as one
/// product per part plus their sum; for the GCAPS layers' `[H, H∘2, H∘3] W` (three parts of
/// 128 on a 384 inner axis) the three thin products took 1.3-1.5x as long as the one product
/// they replace (docs/policy.md, "One file by stage"). The mathematics is the same; the sums
/// are in another order, so outputs may differ in the last bits of f32.
pub(crate) fn optimise(mut typed: TypedModel) -> TractResult<TypedModel> {
    let mut declutter = tract_onnx::tract_core::optim::Optimizer::declutter();
    let before = declutter.passes.len();
    declutter
        .passes
        .retain(|p| !format!("{p:?}").starts_with(SPLIT_PASS));
    debug_assert_eq!(
        declutter.passes.len() + 1,
        before,
        "tract names the pass {SPLIT_PASS}"
    );
    declutter.session().optimize(&mut typed)?;
    typed.optimize()?;
    Ok(typed)
}

/// The `Debug` name of the tract pass [`optimise`] leaves out (its type is private to tract).
const SPLIT_PASS: &str = "ConcatThenEinsum";

impl LoadedModel {
    /// The names of the nodes of the optimised plan (for tests of what the optimiser did).
    #[cfg(test)]
    pub(crate) fn plan_node_names(&self) -> Vec<String> {
        self.plan
            .model()
            .nodes()
            .iter()
            .map(|n| n.name.clone())
            .collect()
    }
}
