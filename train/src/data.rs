//! States and the expert's answers, recorded from expert episodes of the local engine: the
//! policy inputs exactly as `mrta_policy` builds them for a decision, the expert incentive on
//! every edge the model sees (SPEC 4.1), and the expert's choice (SPEC 4).

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use candle_core::{Device, Tensor};
use mrta_common::decision::{expert_edge, Expert, Policy, View, Workspace};
use mrta_common::env::Env;
use mrta_common::local;
use mrta_common::lookahead::{self, Options};
use mrta_common::preset::Preset;
use mrta_common::robot::RobotBrain;
use mrta_common::scenario::Scenario;
use mrta_common::world::{Action, Event};
use mrta_policy::arch::Arch;
use mrta_policy::contract::{Contract, Input, Kind, Size, TaskGraph};
use mrta_policy::features::{Features, DROPPED};
use mrta_policy::td::TdShared;
use mrta_policy::PolicySpec;
use serde::{Deserialize, Serialize};

/// One decision: the inputs (in [`Input::ALL`] order, batch 1, flattened) and the targets.
#[derive(Clone, Debug)]
pub struct Sample {
    pub inputs: Vec<Vec<f32>>,
    /// Expert incentive / max range per (model robot row, model task row), `r * T + c`; 0 where
    /// the edge does not exist.
    pub edges: Vec<f32>,
    /// 1 where the edge exists.
    pub edge_mask: Vec<f32>,
    /// The teacher's choice as a `scores` entry: 0 no task (the depot), 1 + model task row.
    pub choice: u32,
    /// The expert's own choice in the same state, the same way (= `choice` when the expert
    /// is the teacher).
    pub expert_choice: u32,
}

impl Sample {
    /// Whether the teacher's choice is not the expert's.
    pub fn deviates(&self) -> bool {
        self.choice != self.expert_choice
    }

    /// Whether `arch` cannot output the teacher's choice here: the busy CapAM's depot entry
    /// is masked at home while a fed task is feasible, where a teacher may still choose no
    /// task (the expert's own waits at home).
    pub fn masked_for(&self, arch: Arch) -> bool {
        arch == Arch::CapAmBusy
            && self.choice == 0
            && mrta_policy::arch::blocks::busy_at_home(
                self.input(Input::RobotFeatures),
                self.input(Input::Depot),
                self.input(Input::ActionMask),
            )
    }

    /// One input's values (`inputs` is in [`Input::ALL`] order).
    pub fn input(&self, i: Input) -> &[f32] {
        let k = Input::ALL.iter().position(|&a| a == i);
        &self.inputs[k.expect("Input::ALL holds every input")]
    }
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
        let choice = Expert.choose(view, ws);
        let contract = &self.contract;
        if let Some(sample) = sample_of(&mut self.features, contract, view, ws, choice, choice) {
            if let Ok(mut sink) = self.sink.lock() {
                sink.push(sample);
            }
        }
        choice
    }
}

/// The sample of the deciding robot's decision `choice` (a task id, `None` for no task; the
/// expert's own `expert_choice`) from `ws`, its workspace with the rows built: the inputs the
/// policy would get, the expert incentive on the edges it sees. `None` when the chosen task is
/// outside the crop (an expert's task outside it counts as the same choice).
pub fn sample_of(
    f: &mut Features,
    contract: &Contract,
    view: &View<'_>,
    ws: &Workspace,
    choice: Option<u32>,
    expert_choice: Option<u32>,
) -> Option<Sample> {
    f.select(contract, view, ws);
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
    let entry = |choice: Option<u32>| match choice {
        None => Some(0),
        Some(task) => {
            let c = ws.open.iter().position(|&i| i == task)?;
            let slot = f.col_slot[c];
            (slot != DROPPED).then_some(slot as u32 + 1)
        }
    };
    let choice = entry(choice)?;
    Some(Sample {
        choice,
        // The expert's task outside the crop: no difference the model could learn.
        expert_choice: entry(expert_choice).unwrap_or(choice),
        inputs,
        edges,
        edge_mask,
    })
}

/// Who labels the imitation samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Teacher {
    /// BiG-MRTA's own choices, on its own episodes.
    Expert,
    /// The one-step lookahead over the expert (`mrta_common::lookahead`, `candidates` tasks
    /// tried per decision, 0 all), on its own episodes: a teacher that never completes fewer
    /// tasks than the expert (4-6 points more at 50x6..100x12, measured).
    Lookahead { candidates: u32 },
    /// The same lookahead without waits at home where the expert takes a task
    /// (`lookahead-busy:K`, `Options::home_waits` false): it never teaches a robot at home with
    /// a feasible task to wait or retire unless the expert does.
    LookaheadBusy { candidates: u32 },
}

impl Teacher {
    /// The lookahead's options; `None` for the expert.
    pub fn lookahead(self) -> Option<Options> {
        let (candidates, home_waits) = match self {
            Teacher::Expert => return None,
            Teacher::Lookahead { candidates } => (candidates, true),
            Teacher::LookaheadBusy { candidates } => (candidates, false),
        };
        Some(Options {
            candidates: candidates as usize,
            home_waits,
        })
    }
}

impl std::fmt::Display for Teacher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.lookahead() {
            None => write!(f, "expert"),
            Some(opts) => write!(f, "{}", opts.name()),
        }
    }
}

impl std::str::FromStr for Teacher {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "unknown teacher {s:?}; expected `expert`, `lookahead` (8 candidate tasks per \
                 decision), `lookahead:K` (K, 0 for all), or `lookahead-busy[:K]` (no waits at \
                 home where the expert takes a task)"
            )
        };
        if s == "expert" {
            return Ok(Teacher::Expert);
        }
        match Options::parse(s) {
            Ok(Some(opts)) => {
                let candidates = u32::try_from(opts.candidates).map_err(|_| bad())?;
                Ok(match opts.home_waits {
                    true => Teacher::Lookahead { candidates },
                    false => Teacher::LookaheadBusy { candidates },
                })
            }
            _ => Err(bad()),
        }
    }
}

/// One scenario's samples: the lookahead's own episode's, the followed policy's.
type Labelled = (Vec<Sample>, Vec<Sample>);

/// Every decision `teacher` makes on each scenario, as samples labelled with its choice, in
/// scenario order (scenarios labelled on up to `threads` threads, each taking the next
/// scenario not taken; the result does not depend on how many). With `follow` (the lookahead
/// only), each scenario also gives the decisions of an episode of that policy, labelled by
/// the lookahead in the states that policy reached (DAgger), after all the lookahead's own.
/// `progress(done, total)` is called after each scenario the lookahead labels.
#[allow(clippy::too_many_arguments)]
pub fn samples(
    teacher: Teacher,
    scenarios: &[Scenario],
    tasks: usize,
    robots: usize,
    task_graph: TaskGraph,
    follow: Option<&PolicySpec>,
    threads: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Sample> {
    let Some(opts) = teacher.lookahead() else {
        return expert_samples(scenarios, tasks, robots, task_graph);
    };
    let one = |scenario: &Scenario| -> (Vec<Sample>, Vec<Sample>) {
        let contract = fixed_contract(Kind::Incentive, tasks, robots, task_graph);
        let mut features = Features::with_capacity(robots, tasks);
        features.share_td(Arc::new(TdShared::default()));
        let env = Env::new(scenario);
        let mut record =
            |out: &mut Vec<Sample>, brain: &RobotBrain, ev: &Event, step: &lookahead::Step| {
                let ws = brain.workspace();
                if ws.feasible.is_empty() || !ws.own_row || step.tried.len() < 2 {
                    return;
                }
                let view = brain.view(&env, ev.time);
                let task = |a: Action| match a {
                    Action::Task(i) => Some(i),
                    _ => None,
                };
                let (chosen, expert) = (task(step.chosen), task(step.expert));
                out.extend(sample_of(
                    &mut features,
                    &contract,
                    &view,
                    ws,
                    chosen,
                    expert,
                ));
            };
        let (mut own, mut followed) = (Vec::new(), Vec::new());
        lookahead::run(&env, &opts, &mut local::Quiet, &mut |engine, ev, step| {
            record(&mut own, &engine.brains[ev.robot as usize], ev, step)
        });
        if let Some(spec) = follow {
            let brains = (0..env.robots)
                .map(|k| RobotBrain::new(&env, k, spec.instantiate(0, k)))
                .collect();
            lookahead::label_following(&env, &opts, brains, &mut |_, ev, expert, step, _| {
                record(&mut followed, expert, ev, step)
            });
        }
        (own, followed)
    };
    let threads = threads.clamp(1, scenarios.len().max(1));
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let mut labelled: Vec<(usize, Labelled)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let n = next.fetch_add(1, Ordering::Relaxed);
                        let Some(scenario) = scenarios.get(n) else {
                            break mine;
                        };
                        mine.push((n, one(scenario)));
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1, scenarios.len());
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a labelling thread panicked"))
            .collect()
    });
    labelled.sort_unstable_by_key(|&(n, _)| n);
    // The lookahead's own episodes' samples, then the followed policy's, each in scenario order.
    let (own, followed): (Vec<_>, Vec<_>) = labelled.into_iter().map(|(_, s)| s).unzip();
    own.into_iter().chain(followed).flatten().collect()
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
    /// Residual, where the teacher's choice is not the expert's: 1 at the deciding robot's
    /// (row 0's) task slot the teacher chose, [B, T]; and at the expert's, `lower`.
    pub raise: Tensor,
    pub lower: Tensor,
    /// 1 where the teacher's choice is not the expert's, [B].
    pub differs: Tensor,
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
    let (mut raise, mut lower) = (vec![0f32; b * t], vec![0f32; b * t]);
    let mut differs = vec![0f32; b];
    for (k, s) in samples.iter().enumerate() {
        if !s.deviates() {
            continue;
        }
        differs[k] = 1.0;
        if s.choice > 0 {
            raise[k * t + s.choice as usize - 1] = 1.0;
        }
        if s.expert_choice > 0 {
            lower[k * t + s.expert_choice as usize - 1] = 1.0;
        }
    }
    Ok(Batch {
        raise: Tensor::from_vec(raise, (b, t), dev)?,
        lower: Tensor::from_vec(lower, (b, t), dev)?,
        differs: Tensor::from_vec(differs, b, dev)?,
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
