//! The policy file contract of docs/policy-contract.md, version 1: metadata keys, the input
//! vocabulary, the outputs per kind, and the checks a file must pass before any robot moves.
//! Every refusal names what is missing or mis-shaped and what was expected.

use std::collections::BTreeSet;
use std::fmt;

use mrta_common::topology::{self, TdParams};
use tract_onnx::pb;

/// The contract version this build reads and writes (`mrta.contract`).
pub const CONTRACT_VERSION: u32 = 1;

/// Largest fixed `mrta.tasks` / `mrta.robots` a file may declare (the most tasks a scenario
/// may hold, `mrta_common::scenario::MAX_TASKS`).
pub const MAX_SIZE: usize = 100_000;

/// Most elements (f32) one input or output may have at the file's fixed sizes: 2^28, 1 GiB.
/// A model whose tensors would be larger is refused before tract builds or test-runs it.
pub const MAX_TENSOR_ELEMENTS: u128 = 1 << 28;

/// `mrta.kind`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Scores every (robot, task) edge of the bigraph (BiG-CAM).
    Incentive,
    /// Scores the depot and each task for the deciding robot (CapAM, CAPAM-TD, MLP).
    Direct,
    /// A bounded log-correction of the expert incentive on every fed (robot, task) edge: the
    /// weight is the expert's times `exp(log_factor)`; edges the crop drops keep the expert's
    /// weight, and one matching runs over the whole bigraph (ours, not the papers').
    Residual,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Incentive => "incentive",
            Kind::Direct => "direct",
            Kind::Residual => "residual",
        }
    }
}

/// `mrta.tasks` / `mrta.robots`: the size a model was built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Size {
    Fixed(usize),
    Dynamic,
}

impl fmt::Display for Size {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Size::Fixed(n) => write!(f, "{n}"),
            Size::Dynamic => f.write_str("dynamic"),
        }
    }
}

/// `mrta.task_graph`, with `mrta.td.radius` and `mrta.td.hops` for `topological`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TaskGraph {
    Feature,
    /// CAPAM-TD's operator (docs/policy-contract.md, "The topological task graph").
    Topological(TdParams),
}

impl TaskGraph {
    pub fn name(self) -> &'static str {
        match self {
            TaskGraph::Feature => "feature",
            TaskGraph::Topological(_) => "topological",
        }
    }

    /// The metadata entries that say this task graph.
    pub fn metadata(self) -> Vec<(String, String)> {
        let mut m = vec![("mrta.task_graph".to_string(), self.name().to_string())];
        if let TaskGraph::Topological(p) = self {
            m.push(("mrta.td.radius".to_string(), p.radius.to_string()));
            m.push(("mrta.td.hops".to_string(), p.hops.to_string()));
        }
        m
    }
}

/// An input of the vocabulary.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Input {
    TaskFeatures,
    TaskGraph,
    TaskMask,
    RobotFeatures,
    RobotGraph,
    RobotMask,
    Depot,
    ActionMask,
}

/// One axis of a contract shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// A constant (the batch dimension 1, feature widths).
    N(usize),
    /// T, the number of task rows.
    T,
    /// R, the number of robot rows.
    R,
    /// T + 1 (the depot, then the tasks).
    T1,
}

impl fmt::Display for Axis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Axis::N(n) => write!(f, "{n}"),
            Axis::T => f.write_str("T"),
            Axis::R => f.write_str("R"),
            Axis::T1 => f.write_str("T + 1"),
        }
    }
}

/// `[1, T, 4]`.
pub struct ShapeText<'a>(pub &'a [Axis]);

impl fmt::Display for ShapeText<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[")?;
        for (i, a) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{a}")?;
        }
        f.write_str("]")
    }
}

/// Width of `task_features` rows.
pub const TASK_FEATURES: usize = 4;
/// Width of `robot_features` rows.
pub const ROBOT_FEATURES: usize = 5;

impl Input {
    pub const ALL: [Input; 8] = [
        Input::TaskFeatures,
        Input::TaskGraph,
        Input::TaskMask,
        Input::RobotFeatures,
        Input::RobotGraph,
        Input::RobotMask,
        Input::Depot,
        Input::ActionMask,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Input::TaskFeatures => "task_features",
            Input::TaskGraph => "task_graph",
            Input::TaskMask => "task_mask",
            Input::RobotFeatures => "robot_features",
            Input::RobotGraph => "robot_graph",
            Input::RobotMask => "robot_mask",
            Input::Depot => "depot",
            Input::ActionMask => "action_mask",
        }
    }

    pub fn parse(name: &str) -> Option<Input> {
        Input::ALL.into_iter().find(|i| i.name() == name)
    }

    pub fn shape(self) -> &'static [Axis] {
        use Axis::*;
        match self {
            Input::TaskFeatures => &[N(1), T, N(TASK_FEATURES)],
            Input::TaskGraph => &[N(1), T, T],
            Input::TaskMask => &[N(1), T],
            Input::RobotFeatures => &[N(1), R, N(ROBOT_FEATURES)],
            Input::RobotGraph => &[N(1), R, R],
            Input::RobotMask => &[N(1), R],
            Input::Depot => &[N(1), N(2)],
            Input::ActionMask => &[N(1), T1],
        }
    }
}

/// An output of the contract.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Output {
    WeightMean,
    WeightStd,
    Scores,
    LogFactor,
    LogFactorStd,
}

impl Output {
    pub fn name(self) -> &'static str {
        match self {
            Output::WeightMean => "weight_mean",
            Output::WeightStd => "weight_std",
            Output::Scores => "scores",
            Output::LogFactor => "log_factor",
            Output::LogFactorStd => "log_factor_std",
        }
    }

    pub fn shape(self) -> &'static [Axis] {
        use Axis::*;
        match self {
            Output::WeightMean | Output::WeightStd | Output::LogFactor | Output::LogFactorStd => {
                &[N(1), R, T]
            }
            Output::Scores => &[N(1), T1],
        }
    }

    /// The outputs a kind may declare, and whether each is required.
    pub fn of(kind: Kind) -> &'static [(Output, bool)] {
        match kind {
            Kind::Incentive => &[(Output::WeightMean, true), (Output::WeightStd, false)],
            Kind::Direct => &[(Output::Scores, true)],
            Kind::Residual => &[(Output::LogFactor, true), (Output::LogFactorStd, false)],
        }
    }
}

/// What a file's metadata says.
#[derive(Clone, Debug, PartialEq)]
pub struct Contract {
    pub kind: Kind,
    pub tasks: Size,
    pub robots: Size,
    pub task_graph: TaskGraph,
    pub name: String,
    pub description: String,
    pub trained_on: String,
    /// Every `metadata_props` entry, in file order.
    pub metadata: Vec<(String, String)>,
}

impl Contract {
    /// The size an axis has in this contract (`None`: dynamic).
    pub fn axis_size(&self, axis: Axis) -> Option<usize> {
        match axis {
            Axis::N(n) => Some(n),
            Axis::T => fixed(self.tasks),
            Axis::R => fixed(self.robots),
            Axis::T1 => fixed(self.tasks).map(|t| t + 1),
        }
    }

    fn axis_source(axis: Axis) -> &'static str {
        match axis {
            Axis::N(_) => "the contract",
            Axis::T | Axis::T1 => "mrta.tasks",
            Axis::R => "mrta.robots",
        }
    }
}

fn fixed(s: Size) -> Option<usize> {
    match s {
        Size::Fixed(n) => Some(n),
        Size::Dynamic => None,
    }
}

/// Why a file does not fit the contract.
#[derive(Debug, thiserror::Error)]
pub enum ContractError {
    #[error("metadata `{key}` is missing; expected {expected}")]
    MissingMeta { key: &'static str, expected: String },
    #[error("metadata `{key}` is {found:?}; expected {expected}")]
    BadMeta {
        key: &'static str,
        found: String,
        expected: String,
    },
    #[error(
        "metadata `mrta.contract` is {found:?}: this build reads policy contract \
         {CONTRACT_VERSION} only (docs/policy-contract.md); a file of another version is never \
         misread"
    )]
    WrongVersion { found: String },
    #[error(
        "metadata `{key}` is set but `mrta.task_graph` is not \"topological\": only the \
         topological task graph reads it (docs/policy-contract.md)"
    )]
    TdWithoutTopological { key: &'static str },
    #[error(
        "input `{name}` is not in the contract's vocabulary; expected one of: task_features, \
         task_graph, task_mask, robot_features, robot_graph, robot_mask, depot, action_mask"
    )]
    UnknownInput { name: String },
    #[error("input `{name}` is declared twice")]
    DuplicateInput { name: String },
    #[error("{what} `{name}` declares no tensor type and shape; expected float32 {expected}")]
    NoShape {
        what: &'static str,
        name: String,
        expected: String,
    },
    #[error("{what} `{name}` has element type {found}; expected float32")]
    ElementType {
        what: &'static str,
        name: String,
        found: String,
    },
    #[error("{what} `{name}` has rank {found} (shape {shape}); expected rank {rank}: {expected}")]
    Rank {
        what: &'static str,
        name: String,
        found: usize,
        shape: String,
        rank: usize,
        expected: String,
    },
    #[error("{what} `{name}` axis {axis} is {found}; expected {expected} ({context})")]
    Dim {
        what: &'static str,
        name: String,
        axis: usize,
        found: String,
        expected: String,
        /// The expected shape, and where a size comes from.
        context: String,
    },
    #[error(
        "output `{name}` has shape {found} when fed the contract's input shapes; expected \
         {expected}"
    )]
    OutputShape {
        name: String,
        found: String,
        expected: String,
    },
    #[error("output `{name}` {shape} is missing: a policy of kind `{kind}` must produce it")]
    MissingOutput {
        name: &'static str,
        shape: String,
        kind: &'static str,
    },
    #[error("output `{name}` is not an output of kind `{kind}`; expected {expected}")]
    UnknownOutput {
        name: String,
        kind: &'static str,
        expected: String,
    },
    #[error(
        "{what} `{name}` would have {elements} elements at the file's sizes (shape {shape}), \
         over the limit of {MAX_TENSOR_ELEMENTS}"
    )]
    TooLarge {
        what: &'static str,
        name: String,
        shape: String,
        elements: u128,
    },
    #[error("the file is not an ONNX model: {0}")]
    Decode(String),
    #[error("tract could not {stage}: {message}")]
    Tract {
        stage: &'static str,
        message: String,
    },
}

const INPUT: &str = "input";
const OUTPUT: &str = "output";

fn meta<'a>(props: &'a [pb::StringStringEntryProto], key: &str) -> Option<&'a str> {
    props
        .iter()
        .rev()
        .find(|e| e.key == key)
        .map(|e| e.value.trim())
}

fn parse_size(
    props: &[pb::StringStringEntryProto],
    key: &'static str,
) -> Result<Size, ContractError> {
    let expected = "a positive integer or `dynamic`".to_string();
    match meta(props, key) {
        None => Err(ContractError::MissingMeta { key, expected }),
        Some("dynamic") => Ok(Size::Dynamic),
        Some(v) => match v.parse::<usize>() {
            Ok(n) if n > MAX_SIZE => Err(ContractError::BadMeta {
                key,
                found: v.to_string(),
                expected: format!("a positive integer up to {MAX_SIZE}, or `dynamic`"),
            }),
            Ok(n) if n > 0 => Ok(Size::Fixed(n)),
            _ => Err(ContractError::BadMeta {
                key,
                found: v.to_string(),
                expected,
            }),
        },
    }
}

/// Reads and checks the metadata (docs/policy-contract.md, "Metadata").
pub fn read_contract(model: &pb::ModelProto) -> Result<Contract, ContractError> {
    let props = &model.metadata_props;
    match meta(props, "mrta.contract") {
        None => {
            return Err(ContractError::MissingMeta {
                key: "mrta.contract",
                expected: format!("`{CONTRACT_VERSION}`"),
            })
        }
        Some(v) if v == CONTRACT_VERSION.to_string() => {}
        Some(v) => {
            return Err(ContractError::WrongVersion {
                found: v.to_string(),
            })
        }
    }
    let kind = match meta(props, "mrta.kind") {
        None => {
            return Err(ContractError::MissingMeta {
                key: "mrta.kind",
                expected: "`incentive`, `direct` or `residual`".into(),
            })
        }
        Some("incentive") => Kind::Incentive,
        Some("direct") => Kind::Direct,
        Some("residual") => Kind::Residual,
        Some(v) => {
            return Err(ContractError::BadMeta {
                key: "mrta.kind",
                found: v.to_string(),
                expected: "`incentive`, `direct` or `residual`".into(),
            })
        }
    };
    let tasks = parse_size(props, "mrta.tasks")?;
    let robots = parse_size(props, "mrta.robots")?;
    let task_graph = match meta(props, "mrta.task_graph") {
        None | Some("feature") => {
            for key in ["mrta.td.radius", "mrta.td.hops"] {
                if meta(props, key).is_some() {
                    return Err(ContractError::TdWithoutTopological { key });
                }
            }
            TaskGraph::Feature
        }
        Some("topological") => TaskGraph::Topological(read_td(props)?),
        Some(v) => {
            return Err(ContractError::BadMeta {
                key: "mrta.task_graph",
                found: v.to_string(),
                expected: "`feature` (default) or `topological`".into(),
            })
        }
    };
    let text = |key| meta(props, key).unwrap_or_default().to_string();
    Ok(Contract {
        kind,
        tasks,
        robots,
        task_graph,
        name: text("mrta.name"),
        description: text("mrta.description"),
        trained_on: text("mrta.trained_on"),
        metadata: props
            .iter()
            .map(|e| (e.key.clone(), e.value.clone()))
            .collect(),
    })
}

/// `mrta.td.radius` (default 0.3) and `mrta.td.hops` (default 2) of a topological file.
fn read_td(props: &[pb::StringStringEntryProto]) -> Result<TdParams, ContractError> {
    let radius = match meta(props, "mrta.td.radius") {
        None => topology::DEFAULT_RADIUS,
        Some(v) => match v.trim().parse::<f64>() {
            Ok(r) if r.is_finite() && r > 0.0 => r,
            _ => {
                return Err(ContractError::BadMeta {
                    key: "mrta.td.radius",
                    found: v.to_string(),
                    expected: "a finite number > 0 (default 0.3)".into(),
                })
            }
        },
    };
    let hops = match meta(props, "mrta.td.hops") {
        None => topology::DEFAULT_HOPS,
        Some(v) => match v.trim().parse::<u32>() {
            Ok(k) if (1..=topology::MAX_HOPS).contains(&k) => k,
            _ => {
                return Err(ContractError::BadMeta {
                    key: "mrta.td.hops",
                    found: v.to_string(),
                    expected: format!("an integer 1 to {} (default 2)", topology::MAX_HOPS),
                })
            }
        },
    };
    TdParams::new(radius, hops).map_err(|e| ContractError::BadMeta {
        key: "mrta.td.radius",
        found: radius.to_string(),
        expected: e,
    })
}

fn elem_type_name(code: i32) -> String {
    match pb::tensor_proto::DataType::try_from(code) {
        Ok(dt) => dt.as_str_name().to_ascii_lowercase(),
        Err(_) => format!("code {code}"),
    }
}

/// A declared dimension, as text: `50`, `T`, `?`.
fn dim_text(d: &pb::tensor_shape_proto::Dimension) -> String {
    use pb::tensor_shape_proto::dimension::Value;
    match &d.value {
        Some(Value::DimValue(n)) => n.to_string(),
        Some(Value::DimParam(s)) => s.clone(),
        None => "?".to_string(),
    }
}

/// Checks one declared value (input or output) against its contract shape: f32, the rank, and
/// every dimension the contract fixes. A symbolic (or unknown) dimension passes where the
/// contract's size is fixed (the node feeds that size); a number where the contract says
/// `dynamic` is refused, since the node would feed other sizes.
fn check_value(
    what: &'static str,
    info: &pb::ValueInfoProto,
    shape: &[Axis],
    contract: &Contract,
    required: bool,
) -> Result<(), ContractError> {
    use pb::tensor_shape_proto::dimension::Value;
    let expected = ShapeText(shape).to_string();
    let tensor = match info.r#type.as_ref().and_then(|t| t.value.as_ref()) {
        Some(pb::type_proto::Value::TensorType(t)) => t,
        None if !required => return Ok(()),
        None => {
            return Err(ContractError::NoShape {
                what,
                name: info.name.clone(),
                expected,
            })
        }
    };
    if tensor.elem_type != pb::tensor_proto::DataType::Float as i32 {
        return Err(ContractError::ElementType {
            what,
            name: info.name.clone(),
            found: elem_type_name(tensor.elem_type),
        });
    }
    let Some(declared) = tensor.shape.as_ref() else {
        if required {
            return Err(ContractError::NoShape {
                what,
                name: info.name.clone(),
                expected,
            });
        }
        return Ok(());
    };
    let dims = &declared.dim;
    let found_shape = format!(
        "[{}]",
        dims.iter().map(dim_text).collect::<Vec<_>>().join(", ")
    );
    if dims.len() != shape.len() {
        return Err(ContractError::Rank {
            what,
            name: info.name.clone(),
            found: dims.len(),
            shape: found_shape,
            rank: shape.len(),
            expected,
        });
    }
    for (axis, (d, &want)) in dims.iter().zip(shape).enumerate() {
        let Some(Value::DimValue(n)) = &d.value else {
            continue;
        };
        let bad = |expected: String, note: String| ContractError::Dim {
            what,
            name: info.name.clone(),
            axis,
            found: n.to_string(),
            expected,
            context: format!("shape {}{note}", expected_shape(shape, contract)),
        };
        match contract.axis_size(want) {
            Some(size) if *n == size as i64 => {}
            Some(size) => {
                let note = match want {
                    Axis::N(_) => String::new(),
                    _ => format!(
                        "; {} = {}",
                        Contract::axis_source(want),
                        size_of(want, contract)
                    ),
                };
                let expected = match want {
                    Axis::N(_) => size.to_string(),
                    _ => format!("{want} = {size}"),
                };
                return Err(bad(expected, note));
            }
            None => {
                return Err(bad(
                    format!("{want}, a symbolic dimension"),
                    format!(
                        "; {} is `dynamic`, so the node feeds any size",
                        Contract::axis_source(want)
                    ),
                ))
            }
        }
    }
    Ok(())
}

fn size_of(axis: Axis, c: &Contract) -> Size {
    match axis {
        Axis::T | Axis::T1 => c.tasks,
        Axis::R => c.robots,
        Axis::N(n) => Size::Fixed(n),
    }
}

/// A contract shape with this contract's fixed sizes filled in, e.g. `[1, 50, 4]`.
pub fn expected_shape(shape: &[Axis], c: &Contract) -> String {
    let parts: Vec<String> = shape
        .iter()
        .map(|&a| match c.axis_size(a) {
            Some(n) => n.to_string(),
            None => a.to_string(),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

/// Refuses an input or output that would be too large at the contract's fixed sizes (a
/// dynamic axis counts as 1 here).
fn check_elements(
    what: &'static str,
    name: &str,
    shape: &[Axis],
    c: &Contract,
) -> Result<(), ContractError> {
    let elements = shape
        .iter()
        .map(|&a| c.axis_size(a).unwrap_or(1) as u128)
        .product::<u128>();
    if elements > MAX_TENSOR_ELEMENTS {
        return Err(ContractError::TooLarge {
            what,
            name: name.to_string(),
            shape: expected_shape(shape, c),
            elements,
        });
    }
    Ok(())
}

/// The graph's declared inputs (initializers excluded) and outputs, checked.
#[derive(Clone, Debug)]
pub struct Interface {
    /// In the graph's input order (the order tract feeds them).
    pub inputs: Vec<Input>,
    /// In the graph's output order.
    pub outputs: Vec<Output>,
}

/// Checks the declared inputs and outputs against the vocabulary and the kind.
pub fn check_interface(model: &pb::ModelProto, c: &Contract) -> Result<Interface, ContractError> {
    let graph = model
        .graph
        .as_ref()
        .ok_or_else(|| ContractError::Decode("the model has no graph".into()))?;
    let initialized: BTreeSet<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let mut inputs = Vec::new();
    for info in graph
        .input
        .iter()
        .filter(|i| !initialized.contains(i.name.as_str()))
    {
        let input = Input::parse(&info.name).ok_or_else(|| ContractError::UnknownInput {
            name: info.name.clone(),
        })?;
        if inputs.contains(&input) {
            return Err(ContractError::DuplicateInput {
                name: info.name.clone(),
            });
        }
        check_value(INPUT, info, input.shape(), c, true)?;
        check_elements(INPUT, input.name(), input.shape(), c)?;
        inputs.push(input);
    }
    let allowed = Output::of(c.kind);
    let allowed_text = allowed
        .iter()
        .map(|(o, req)| {
            format!(
                "`{}` {}{}",
                o.name(),
                expected_shape(o.shape(), c),
                if *req { "" } else { " (optional)" }
            )
        })
        .collect::<Vec<_>>()
        .join(", ");
    let mut outputs = Vec::new();
    for info in &graph.output {
        let Some(&(out, _)) = allowed.iter().find(|(o, _)| o.name() == info.name) else {
            return Err(ContractError::UnknownOutput {
                name: info.name.clone(),
                kind: c.kind.name(),
                expected: allowed_text,
            });
        };
        check_value(OUTPUT, info, out.shape(), c, false)?;
        check_elements(OUTPUT, out.name(), out.shape(), c)?;
        outputs.push(out);
    }
    for &(out, required) in allowed {
        if required && !outputs.contains(&out) {
            return Err(ContractError::MissingOutput {
                name: out.name(),
                shape: expected_shape(out.shape(), c),
                kind: c.kind.name(),
            });
        }
    }
    Ok(Interface { inputs, outputs })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_print_as_in_policy_md() {
        assert_eq!(
            ShapeText(Input::ActionMask.shape()).to_string(),
            "[1, T + 1]"
        );
        assert_eq!(
            ShapeText(Output::WeightMean.shape()).to_string(),
            "[1, R, T]"
        );
        for i in Input::ALL {
            assert_eq!(Input::parse(i.name()), Some(i));
        }
    }

    fn entry(key: &str, value: &str) -> pb::StringStringEntryProto {
        pb::StringStringEntryProto {
            key: key.to_string(),
            value: value.to_string(),
        }
    }

    fn props(tasks: &str, robots: &str) -> pb::ModelProto {
        pb::ModelProto {
            metadata_props: vec![
                entry("mrta.contract", "1"),
                entry("mrta.kind", "incentive"),
                entry("mrta.tasks", tasks),
                entry("mrta.robots", robots),
            ],
            ..Default::default()
        }
    }

    #[test]
    fn sizes_beyond_the_bound_are_refused() {
        let c = read_contract(&props("100000", "dynamic")).expect("at the bound");
        assert_eq!(c.tasks, Size::Fixed(MAX_SIZE));
        for (tasks, robots, key) in [
            ("100001", "6", "mrta.tasks"),
            ("50", "100001", "mrta.robots"),
            ("18446744073709551615", "6", "mrta.tasks"),
        ] {
            let e = read_contract(&props(tasks, robots)).expect_err("over the bound");
            let m = e.to_string();
            assert!(
                m.starts_with(&format!("metadata `{key}`")) && m.contains("up to 100000"),
                "{m}"
            );
        }
        // Within the bounds, but weight_mean [1, R, T] would hold 10^10 floats.
        let mut model = props("100000", "100000");
        model.graph = Some(pb::GraphProto {
            output: vec![pb::ValueInfoProto {
                name: "weight_mean".into(),
                ..Default::default()
            }],
            ..Default::default()
        });
        let c = read_contract(&model).expect("sizes within the bounds");
        let m = check_interface(&model, &c)
            .expect_err("too large")
            .to_string();
        assert!(
            m.starts_with("output `weight_mean` would have 10000000000 elements"),
            "{m}"
        );
    }

    /// Property tests (proptest, 256 cases each): random metadata and random declared inputs
    /// and outputs never make the contract checks panic, and what they accept is in bounds.
    mod props {
        use super::*;
        use pb::tensor_shape_proto::{dimension, Dimension};
        use proptest::prelude::*;

        fn meta_value() -> impl Strategy<Value = String> {
            prop_oneof![
                prop::sample::select(vec![
                    "1",
                    "2",
                    "0",
                    "-1",
                    "dynamic",
                    " dynamic ",
                    "incentive",
                    "direct",
                    "feature",
                    "topological",
                    "100000",
                    "100001",
                    "1e3",
                    "50",
                    " 6 ",
                    "",
                    "18446744073709551615",
                    "18446744073709551616",
                ])
                .prop_map(str::to_string),
                any::<u64>().prop_map(|n| n.to_string()),
                any::<i64>().prop_map(|n| n.to_string()),
                "\\PC{0,12}",
            ]
        }

        fn meta_key() -> impl Strategy<Value = String> {
            prop_oneof![
                prop::sample::select(vec![
                    "mrta.contract",
                    "mrta.kind",
                    "mrta.tasks",
                    "mrta.robots",
                    "mrta.task_graph",
                    "mrta.td.radius",
                    "mrta.td.hops",
                    "mrta.name",
                    "mrta.description",
                ])
                .prop_map(str::to_string),
                "[a-z.]{0,12}",
            ]
        }

        /// Metadata that usually passes, with a few entries added, replaced or dropped.
        fn metadata() -> impl Strategy<Value = Vec<pb::StringStringEntryProto>> {
            (
                prop::sample::select(vec!["incentive", "direct", "other"]),
                meta_value(),
                meta_value(),
                prop::collection::vec((meta_key(), meta_value()), 0..4),
                any::<prop::sample::Index>(),
                any::<bool>(),
            )
                .prop_map(|(kind, tasks, robots, extra, drop, dropping)| {
                    let mut v = vec![
                        entry("mrta.contract", "1"),
                        entry("mrta.kind", kind),
                        entry("mrta.tasks", &tasks),
                        entry("mrta.robots", &robots),
                    ];
                    v.extend(extra.iter().map(|(k, x)| entry(k, x)));
                    if dropping {
                        v.remove(drop.index(v.len()));
                    }
                    v
                })
        }

        fn dim() -> impl Strategy<Value = Dimension> {
            prop_oneof![
                prop::sample::select(vec![
                    0i64,
                    1,
                    2,
                    4,
                    5,
                    6,
                    50,
                    51,
                    100_000,
                    -1,
                    i64::MAX,
                    i64::MIN
                ])
                .prop_map(dimension::Value::DimValue)
                .prop_map(Some),
                any::<i64>().prop_map(|n| Some(dimension::Value::DimValue(n))),
                prop::sample::select(vec!["T", "R", "batch", ""])
                    .prop_map(|s| Some(dimension::Value::DimParam(s.to_string()))),
                Just(None),
            ]
            .prop_map(|value| Dimension {
                denotation: String::new(),
                value,
            })
        }

        fn value_info(names: Vec<&'static str>) -> impl Strategy<Value = pb::ValueInfoProto> {
            let name = prop_oneof![
                prop::sample::select(names).prop_map(str::to_string),
                "[a-z_]{0,8}"
            ];
            let typed = (
                prop_oneof![Just(pb::tensor_proto::DataType::Float as i32), any::<i32>()],
                prop::option::weighted(0.9, prop::collection::vec(dim(), 0..5)),
            )
                .prop_map(|(elem_type, dims)| pb::TypeProto {
                    denotation: String::new(),
                    value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                        elem_type,
                        shape: dims.map(|dim| pb::TensorShapeProto { dim }),
                    })),
                });
            (name, prop::option::weighted(0.9, typed)).prop_map(|(name, r#type)| {
                pb::ValueInfoProto {
                    name,
                    r#type,
                    doc_string: String::new(),
                }
            })
        }

        fn model() -> impl Strategy<Value = pb::ModelProto> {
            let inputs = Input::ALL.iter().map(|i| i.name()).collect::<Vec<_>>();
            let outputs = vec!["weight_mean", "weight_std", "scores"];
            (
                metadata(),
                prop::option::weighted(
                    0.95,
                    (
                        prop::collection::vec(value_info(inputs.clone()), 0..6),
                        prop::collection::vec(value_info(outputs), 0..3),
                        prop::collection::vec(prop::sample::select(inputs), 0..2),
                    ),
                ),
            )
                .prop_map(|(metadata_props, graph)| pb::ModelProto {
                    metadata_props,
                    graph: graph.map(|(input, output, init)| pb::GraphProto {
                        input,
                        output,
                        initializer: init
                            .into_iter()
                            .map(|name| pb::TensorProto {
                                name: name.to_string(),
                                ..Default::default()
                            })
                            .collect(),
                        ..Default::default()
                    }),
                    ..Default::default()
                })
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(256))]

            #[test]
            fn random_metadata_and_shapes_never_panic(m in model()) {
                let Ok(c) = read_contract(&m) else {
                    return Ok(());
                };
                for size in [c.tasks, c.robots] {
                    if let Size::Fixed(n) = size {
                        prop_assert!((1..=MAX_SIZE).contains(&n));
                    }
                }
                if let Ok(iface) = check_interface(&m, &c) {
                    for input in &iface.inputs {
                        let _ = expected_shape(input.shape(), &c);
                    }
                    prop_assert!(!iface.outputs.is_empty());
                }
            }
        }
    }
}
