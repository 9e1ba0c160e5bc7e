//! States and the expert's answers, recorded from expert episodes of the local engine: the
//! policy inputs exactly as `mrta_policy` builds them for a decision, the expert incentive on
//! every edge the model sees (SPEC 4.1), and the expert's choice (SPEC 4).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use candle_core::{Device, Tensor};
use mrta_common::decision::{expert_edge, Expert, Policy, View, Workspace};
use mrta_common::env::Env;
use mrta_common::local;
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;
use mrta_common::scenario::Scenario;
use mrta_policy::contract::{Contract, Input, Kind, Size, TaskGraph};
use mrta_policy::features::{Features, DROPPED};
use mrta_policy::td::TdShared;

/// One decision: the inputs (in [`Input::ALL`] order, batch 1, flattened) and the targets.
#[derive(Clone, Debug)]
pub struct Sample {
    pub inputs: Vec<Vec<f32>>,
    /// Expert incentive / max range per (model robot row, model task row), `r * T + c`; 0 where
    /// the edge does not exist.
    pub edges: Vec<f32>,
    /// 1 where the edge exists.
    pub edge_mask: Vec<f32>,
    /// The expert's choice as a `scores` entry: 0 the depot, 1 + model task row.
    pub choice: u32,
}

/// A policy that decides exactly as the expert and records each decision's sample.
pub struct Recorder {
    contract: Contract,
    features: Features,
    sink: Arc<Mutex<Vec<Sample>>>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").finish_non_exhaustive()
    }
}

/// A contract of fixed sizes `tasks` x `robots` (what the features need to crop and pad).
pub fn fixed_contract(kind: Kind, tasks: usize, robots: usize, task_graph: TaskGraph) -> Contract {
    Contract {
        kind,
        tasks: Size::Fixed(tasks),
        robots: Size::Fixed(robots),
        task_graph,
        name: String::new(),
        description: String::new(),
        trained_on: String::new(),
        metadata: Vec::new(),
    }
}

impl Recorder {
    /// `td`: where the topological graphs are shared (one per episode, for all its robots).
    pub fn new(
        tasks: usize,
        robots: usize,
        task_graph: TaskGraph,
        td: Arc<TdShared>,
        sink: Arc<Mutex<Vec<Sample>>>,
    ) -> Self {
        let mut features = Features::with_capacity(robots, tasks);
        features.share_td(td);
        Recorder {
            contract: fixed_contract(Kind::Incentive, tasks, robots, task_graph),
            features,
            sink,
        }
    }
}

impl Policy for Recorder {
    fn name(&self) -> &str {
        "expert"
    }

    fn choose(&mut self, view: &View<'_>, ws: &mut Workspace) -> Option<u32> {
        if !ws.own_decision(view) {
            return Expert.choose(view, ws);
        }
        let f = &mut self.features;
        f.select(&self.contract, view, ws);
        let inputs: Vec<Vec<f32>> = Input::ALL
            .iter()
            .map(|&input| {
                let mut v = vec![0.0; f.len(input)];
                f.fill(input, view, ws, &mut v);
                v
            })
            .collect();
        let (t, r) = (f.t, f.r);
        let mut edges = vec![0.0; r * t];
        let mut edge_mask = vec![0.0; r * t];
        for (a, &ri) in f.robot_rows.iter().enumerate() {
            for (b, &c) in f.task_cols.iter().enumerate() {
                if let Some(w) = expert_edge(view.env, &ws.rows[ri], ws.open[c]) {
                    edges[a * t + b] = (w / view.env.max_range) as f32;
                    edge_mask[a * t + b] = 1.0;
                }
            }
        }
        let col_of: Vec<(u32, usize)> = ws.open.iter().copied().zip(0..).collect();
        let col_slot = f.col_slot.clone();
        let choice = Expert.choose(view, ws);
        let entry = match choice {
            None => Some(0),
            Some(task) => col_of
                .iter()
                .find(|&&(i, _)| i == task)
                .map(|&(_, c)| col_slot[c])
                .filter(|&s| s != DROPPED)
                .map(|s| s as u32 + 1),
        };
        if let Some(choice) = entry {
            if let Ok(mut sink) = self.sink.lock() {
                sink.push(Sample {
                    inputs,
                    edges,
                    edge_mask,
                    choice,
                });
            }
        }
        choice
    }
}

/// The scenarios of a data set: `count` of `preset` at `tasks` x `robots`, seeds from `first`.
pub fn scenarios(
    preset: Preset,
    tasks: usize,
    robots: u32,
    first: u64,
    count: usize,
) -> Vec<Scenario> {
    (0..count as u64)
        .map(|i| preset.generate(tasks, robots, first + i))
        .collect()
}

/// Every decision of one expert episode on each scenario, in order.
pub fn expert_samples(
    scenarios: &[Scenario],
    tasks: usize,
    robots: usize,
    task_graph: TaskGraph,
) -> Vec<Sample> {
    let sink = Arc::new(Mutex::new(Vec::new()));
    let td = Arc::new(TdShared::default());
    for scenario in scenarios {
        let env = Env::new(scenario);
        let brains = (0..env.robots)
            .map(|k| {
                let p: Box<dyn Policy> = Box::new(Recorder::new(
                    tasks,
                    robots,
                    task_graph,
                    td.clone(),
                    sink.clone(),
                ));
                RobotBrain::new(&env, k, p)
            })
            .collect();
        local::run(&env, brains, &mut local::Quiet);
    }
    let out = match sink.lock() {
        Ok(mut v) => std::mem::take(&mut *v),
        Err(_) => Vec::new(),
    };
    out
}

/// A batch: the inputs by name ([B, ..]) and the targets.
#[derive(Debug)]
pub struct Batch {
    pub inputs: HashMap<&'static str, Tensor>,
    /// [B, R, T]
    pub edges: Tensor,
    pub edge_mask: Tensor,
    /// [B, 1] (u32)
    pub choice: Tensor,
}

/// Stacks samples of fixed sizes `t` x `r` into a batch.
pub fn batch(samples: &[&Sample], t: usize, r: usize) -> candle_core::Result<Batch> {
    use mrta_policy::contract::{ROBOT_FEATURES, TASK_FEATURES};
    let b = samples.len();
    let dev = &Device::Cpu;
    let mut inputs = HashMap::new();
    for (k, input) in Input::ALL.iter().enumerate() {
        let dims: Vec<usize> = match input {
            Input::TaskFeatures => vec![b, t, TASK_FEATURES],
            Input::TaskGraph => vec![b, t, t],
            Input::TaskMask => vec![b, t],
            Input::RobotFeatures => vec![b, r, ROBOT_FEATURES],
            Input::RobotGraph => vec![b, r, r],
            Input::RobotMask => vec![b, r],
            Input::Depot => vec![b, 2],
            Input::ActionMask => vec![b, t + 1],
        };
        let data: Vec<f32> = samples
            .iter()
            .flat_map(|s| s.inputs[k].iter().copied())
            .collect();
        inputs.insert(input.name(), Tensor::from_vec(data, dims, dev)?);
    }
    let cat = |f: fn(&Sample) -> &Vec<f32>| -> candle_core::Result<Tensor> {
        let data: Vec<f32> = samples.iter().flat_map(|s| f(s).iter().copied()).collect();
        Tensor::from_vec(data, (b, r, t), dev)
    };
    Ok(Batch {
        inputs,
        edges: cat(|s| &s.edges)?,
        edge_mask: cat(|s| &s.edge_mask)?,
        choice: Tensor::from_vec(
            samples.iter().map(|s| s.choice).collect::<Vec<u32>>(),
            (b, 1),
            dev,
        )?,
    })
}
