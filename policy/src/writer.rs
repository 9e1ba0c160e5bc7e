//! Writing ONNX graphs from Rust with the prost types of `tract_onnx::pb`: a small builder of
//! nodes, initializers and typed inputs / outputs, and the operator helpers the architectures
//! use (opset 17). Weights are drawn from a seeded generator, so one seed gives one file.

use std::path::Path;

use mrta_common::files::{write_atomic, FileError};
use prost::Message;
use tract_onnx::pb;

use crate::arch::ops::Weights;
use crate::contract::{Kind, Size, TaskGraph, CONTRACT_VERSION};

/// The ONNX operator set the written files declare.
pub const OPSET: i64 = 17;
/// The ONNX IR version of opset 17.
const IR_VERSION: i64 = 8;
/// `TensorProto.DataType` codes.
const FLOAT: i32 = 1;
const INT64: i32 = 7;

/// One dimension of a declared input or output.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Dim {
    Fixed(i64),
    /// A named, run-time size (`dim_param`), e.g. `T`, `R`, `T+1`.
    Sym(String),
}

/// The dimension for a contract size: its number, or the symbol `name`.
pub fn size_dim(size: Size, name: &str, plus: i64) -> Dim {
    match size {
        Size::Fixed(n) => Dim::Fixed(n as i64 + plus),
        Size::Dynamic if plus == 0 => Dim::Sym(name.to_string()),
        Size::Dynamic => Dim::Sym(format!("{name}+{plus}")),
    }
}

/// A deterministic generator for initial weights (splitmix64; stable by construction).
#[derive(Clone, Debug)]
pub struct InitRng(u64);

impl InitRng {
    pub fn new(seed: u64) -> Self {
        InitRng(seed ^ 0x4d52_5441_5f49_4e49)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-bound, bound).
    pub fn uniform(&mut self, bound: f32) -> f32 {
        let u = (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
        (2.0 * u - 1.0) * bound
    }
}

/// Metadata of a written file (docs/policy-contract.md): the contract keys plus free text.
#[derive(Clone, Debug)]
pub struct Meta {
    pub kind: Kind,
    pub tasks: Size,
    pub robots: Size,
    pub task_graph: TaskGraph,
    pub name: String,
    pub description: String,
    pub trained_on: String,
    /// Further `key, value` pairs (e.g. `mrta.arch`, `mrta.hyper`).
    pub extra: Vec<(String, String)>,
}

/// Builds one ONNX graph.
#[derive(Debug)]
pub struct GraphBuilder {
    nodes: Vec<pb::NodeProto>,
    initializers: Vec<pb::TensorProto>,
    inputs: Vec<pb::ValueInfoProto>,
    outputs: Vec<pb::ValueInfoProto>,
    next: usize,
    pub rng: InitRng,
    /// Where the parameters come from (random from `rng`, or trained values).
    pub weights: Weights,
}

fn value_info(name: &str, dims: &[Dim]) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{dimension::Value, Dimension};
    let dim = dims
        .iter()
        .map(|d| Dimension {
            denotation: String::new(),
            value: Some(match d {
                Dim::Fixed(n) => Value::DimValue(*n),
                Dim::Sym(s) => Value::DimParam(s.clone()),
            }),
        })
        .collect();
    pb::ValueInfoProto {
        name: name.to_string(),
        r#type: Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: FLOAT,
                shape: Some(pb::TensorShapeProto { dim }),
            })),
        }),
        doc_string: String::new(),
    }
}

/// An integer attribute.
pub fn attr_int(name: &str, i: i64) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Int as i32,
        i,
        ..Default::default()
    }
}

/// A float attribute.
pub fn attr_float(name: &str, f: f32) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Float as i32,
        f,
        ..Default::default()
    }
}

/// An integer-list attribute.
pub fn attr_ints(name: &str, ints: &[i64]) -> pb::AttributeProto {
    pb::AttributeProto {
        name: name.to_string(),
        r#type: pb::attribute_proto::AttributeType::Ints as i32,
        ints: ints.to_vec(),
        ..Default::default()
    }
}

impl GraphBuilder {
    pub fn new(seed: u64) -> Self {
        GraphBuilder {
            nodes: Vec::new(),
            initializers: Vec::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            next: 0,
            rng: InitRng::new(seed),
            weights: Weights::Random,
        }
    }

    /// A builder whose parameters are `weights`, in creation order (a trained network).
    pub fn with_weights(weights: Vec<Vec<f32>>) -> Self {
        GraphBuilder {
            weights: Weights::Given(weights.into_iter()),
            ..GraphBuilder::new(0)
        }
    }

    fn fresh(&mut self, stem: &str) -> String {
        self.next += 1;
        format!("{stem}_{}", self.next)
    }

    /// Declares a graph input (f32).
    pub fn input(&mut self, name: &str, dims: &[Dim]) -> String {
        self.inputs.push(value_info(name, dims));
        name.to_string()
    }

    /// Declares `value` as the graph output `name` (f32).
    pub fn output(&mut self, value: &str, name: &str, dims: &[Dim]) {
        self.nodes.push(pb::NodeProto {
            input: vec![value.to_string()],
            output: vec![name.to_string()],
            name: format!("{name}_identity"),
            op_type: "Identity".to_string(),
            ..Default::default()
        });
        self.outputs.push(value_info(name, dims));
    }

    /// An f32 initializer.
    pub fn tensor(&mut self, stem: &str, shape: &[usize], data: Vec<f32>) -> String {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        let name = self.fresh(stem);
        self.initializers.push(pb::TensorProto {
            dims: shape.iter().map(|&d| d as i64).collect(),
            data_type: FLOAT,
            float_data: data,
            name: name.clone(),
            ..Default::default()
        });
        name
    }

    /// An f32 scalar initializer.
    pub fn scalar(&mut self, v: f32) -> String {
        self.tensor("c", &[], vec![v])
    }

    /// A 1-D int64 initializer (axes, shapes, slice bounds).
    pub fn ints(&mut self, data: &[i64]) -> String {
        let name = self.fresh("i");
        self.initializers.push(pb::TensorProto {
            dims: vec![data.len() as i64],
            data_type: INT64,
            int64_data: data.to_vec(),
            name: name.clone(),
            ..Default::default()
        });
        name
    }

    /// A node with one output; returns the output's name.
    pub fn op(&mut self, op: &str, inputs: &[&str], attrs: Vec<pb::AttributeProto>) -> String {
        let out = self.fresh(&op.to_ascii_lowercase());
        self.nodes.push(pb::NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            name: out.clone(),
            op_type: op.to_string(),
            attribute: attrs,
            ..Default::default()
        });
        out
    }

    pub fn add(&mut self, a: &str, b: &str) -> String {
        self.op("Add", &[a, b], vec![])
    }
    pub fn sub(&mut self, a: &str, b: &str) -> String {
        self.op("Sub", &[a, b], vec![])
    }
    pub fn mul(&mut self, a: &str, b: &str) -> String {
        self.op("Mul", &[a, b], vec![])
    }
    pub fn div(&mut self, a: &str, b: &str) -> String {
        self.op("Div", &[a, b], vec![])
    }
    pub fn matmul(&mut self, a: &str, b: &str) -> String {
        self.op("MatMul", &[a, b], vec![])
    }
    pub fn unary(&mut self, op: &str, a: &str) -> String {
        self.op(op, &[a], vec![])
    }
    pub fn mul_scalar(&mut self, a: &str, v: f32) -> String {
        let c = self.scalar(v);
        self.mul(a, &c)
    }
    pub fn add_scalar(&mut self, a: &str, v: f32) -> String {
        let c = self.scalar(v);
        self.add(a, &c)
    }
    /// Concatenation along `axis`.
    pub fn concat(&mut self, parts: &[&str], axis: i64) -> String {
        self.op("Concat", parts, vec![attr_int("axis", axis)])
    }
    /// Sum over `axes`, keeping them as size 1.
    pub fn reduce_sum(&mut self, a: &str, axes: &[i64]) -> String {
        let axes = self.ints(axes);
        self.op("ReduceSum", &[a, &axes], vec![attr_int("keepdims", 1)])
    }
    pub fn unsqueeze(&mut self, a: &str, axes: &[i64]) -> String {
        let axes = self.ints(axes);
        self.op("Unsqueeze", &[a, &axes], vec![])
    }
    pub fn reshape(&mut self, a: &str, shape: &[i64]) -> String {
        let shape = self.ints(shape);
        self.op("Reshape", &[a, &shape], vec![])
    }
    pub fn transpose(&mut self, a: &str, perm: &[i64]) -> String {
        self.op("Transpose", &[a], vec![attr_ints("perm", perm)])
    }
    /// `a[.., start..end, ..]` on `axis`.
    pub fn slice(&mut self, a: &str, axis: i64, start: i64, end: i64) -> String {
        let s = self.ints(&[start]);
        let e = self.ints(&[end]);
        let ax = self.ints(&[axis]);
        self.op("Slice", &[a, &s, &e, &ax], vec![])
    }
    /// Softmax over the last axis (other axes are much slower in tract; docs/policy.md).
    pub fn softmax_last(&mut self, a: &str) -> String {
        self.op("Softmax", &[a], vec![attr_int("axis", -1)])
    }
    pub fn log_softmax_last(&mut self, a: &str) -> String {
        self.op("LogSoftmax", &[a], vec![attr_int("axis", -1)])
    }

    /// The finished model, with the contract's metadata.
    pub fn finish(self, graph_name: &str, meta: &Meta) -> pb::ModelProto {
        let size = |s: Size| match s {
            Size::Fixed(n) => n.to_string(),
            Size::Dynamic => "dynamic".to_string(),
        };
        let mut props = vec![
            ("mrta.contract".to_string(), CONTRACT_VERSION.to_string()),
            ("mrta.kind".to_string(), meta.kind.name().to_string()),
            ("mrta.tasks".to_string(), size(meta.tasks)),
            ("mrta.robots".to_string(), size(meta.robots)),
        ];
        props.extend(meta.task_graph.metadata());
        props.extend([
            ("mrta.name".to_string(), meta.name.clone()),
            ("mrta.description".to_string(), meta.description.clone()),
            ("mrta.trained_on".to_string(), meta.trained_on.clone()),
        ]);
        props.extend(meta.extra.iter().cloned());
        pb::ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: "mrta-policy".to_string(),
            producer_version: env!("CARGO_PKG_VERSION").to_string(),
            graph: Some(pb::GraphProto {
                node: self.nodes,
                name: graph_name.to_string(),
                initializer: self.initializers,
                input: self.inputs,
                output: self.outputs,
                ..Default::default()
            }),
            metadata_props: props
                .into_iter()
                .map(|(key, value)| pb::StringStringEntryProto { key, value })
                .collect(),
            ..Default::default()
        }
    }
}

/// Sets (or adds) a metadata entry.
pub fn set_meta(model: &mut pb::ModelProto, key: &str, value: &str) {
    match model.metadata_props.iter_mut().find(|e| e.key == key) {
        Some(e) => e.value = value.to_string(),
        None => model.metadata_props.push(pb::StringStringEntryProto {
            key: key.to_string(),
            value: value.to_string(),
        }),
    }
}

/// The file's bytes.
pub fn encode(model: &pb::ModelProto) -> Vec<u8> {
    model.encode_to_vec()
}

/// Writes the model to `path` whole ([`mrta_common::files::write_atomic`]); the error names the
/// file.
pub fn write(model: &pb::ModelProto, path: &Path) -> Result<(), FileError> {
    write_atomic(path, encode(model))
}
