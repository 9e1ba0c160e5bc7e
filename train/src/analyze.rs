//! `mrta analyze sinkhorn`: how far a learned incentive's weight matrices are from the
//! expert's, over a fixed set of states, for a series of checkpoints (the BiG-CAM paper's
//! Fig. 6 analysis).
//!
//! For each state and each real robot row with at least one edge, the policy's `weight_mean`
//! and the expert incentive on that row's edges are each normalised into a distribution over
//! the row's tasks; the distance between the two is the Sinkhorn divergence
//! `S(p, q) = OT(p, q) - (OT(p, p) + OT(q, q)) / 2`, with `OT` the entropy-regularised optimal
//! transport cost and the Euclidean distance between the tasks as ground cost (the divergence
//! removes the entropic bias, so identical weights give 0). A state's value is the mean over
//! its rows; the reported value is the mean (and std) over the states.

use std::path::{Path, PathBuf};

use clap::Args;
use mrta_common::files::write_atomic;
use mrta_policy::contract::{Input, Kind, TASK_FEATURES};

use crate::backend::Net;
use crate::data::{self, batch, Sample};
use crate::eval::VALIDATION_SEED;
use crate::imitate::Checkpoint;
use crate::plot::{svg, Series};

/// The entropy-regularised transport cost between distributions `p` and `q` (each summing to
/// one) with ground cost `cost` (row-major, `p.len() x q.len()`): Sinkhorn-Knopp iterations
/// on `K = exp(-C / eps)`, then `<P, C>` for the plan `P = diag(u) K diag(v)`.
pub fn sinkhorn(p: &[f64], q: &[f64], cost: &[f64], eps: f64, iters: usize) -> f64 {
    let (n, m) = (p.len(), q.len());
    let k: Vec<f64> = cost.iter().map(|c| (-c / eps).exp().max(1e-300)).collect();
    let (mut u, mut v) = (vec![1.0; n], vec![1.0; m]);
    for _ in 0..iters {
        for i in 0..n {
            let s: f64 = (0..m).map(|j| k[i * m + j] * v[j]).sum();
            u[i] = p[i] / s.max(1e-300);
        }
        for j in 0..m {
            let s: f64 = (0..n).map(|i| k[i * m + j] * u[i]).sum();
            v[j] = q[j] / s.max(1e-300);
        }
    }
    let mut total = 0.0;
    for i in 0..n {
        for j in 0..m {
            total += u[i] * k[i * m + j] * v[j] * cost[i * m + j];
        }
    }
    total
}

/// Regularisation of [`sinkhorn`], in km (the unit square's diagonal is 1.41).
pub const EPSILON: f64 = 0.02;
pub const ITERATIONS: usize = 200;

/// The mean Sinkhorn distance, over the rows of one state, between `mean` [R, T] and the
/// sample's expert edges; `None` if no row has an edge.
pub fn state_distance(s: &Sample, mean: &[f32], t: usize, r: usize) -> Option<f64> {
    let tf = &s.inputs[Input::ALL
        .iter()
        .position(|&i| i == Input::TaskFeatures)
        .unwrap_or(0)];
    let mut rows = Vec::new();
    for a in 0..r {
        let cols: Vec<usize> = (0..t).filter(|&b| s.edge_mask[a * t + b] > 0.0).collect();
        if cols.is_empty() {
            continue;
        }
        let norm = |w: Vec<f64>| {
            let z: f64 = w.iter().sum();
            (z > 0.0 && z.is_finite()).then(|| w.into_iter().map(|x| x / z).collect::<Vec<f64>>())
        };
        // A row whose weights are all zero has no distribution to compare: skipped.
        let (Some(p), Some(q)) = (
            norm(cols.iter().map(|&b| f64::from(mean[a * t + b])).collect()),
            norm(
                cols.iter()
                    .map(|&b| f64::from(s.edges[a * t + b]))
                    .collect(),
            ),
        ) else {
            continue;
        };
        let mut cost = Vec::with_capacity(cols.len() * cols.len());
        for &i in &cols {
            for &j in &cols {
                let dx = f64::from(tf[TASK_FEATURES * i] - tf[TASK_FEATURES * j]);
                let dy = f64::from(tf[TASK_FEATURES * i + 1] - tf[TASK_FEATURES * j + 1]);
                cost.push((dx * dx + dy * dy).sqrt());
            }
        }
        let ot = |a: &[f64], b: &[f64]| sinkhorn(a, b, &cost, EPSILON, ITERATIONS);
        rows.push(ot(&p, &q) - 0.5 * (ot(&p, &p) + ot(&q, &q)));
    }
    (!rows.is_empty()).then(|| rows.iter().sum::<f64>() / rows.len() as f64)
}

#[derive(Debug, Args)]
pub struct SinkhornArgs {
    /// Checkpoints of one incentive run (`mrta train --keep-checkpoints`), in any order.
    #[arg(required = true)]
    pub checkpoints: Vec<PathBuf>,
    /// Expert episodes whose states are compared (seeds from 500000, the validation seeds).
    #[arg(long, default_value_t = 10)]
    pub scenarios: usize,
    /// The CSV to write (the SVG goes beside it).
    #[arg(long)]
    pub out: PathBuf,
}

/// One checkpoint's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    pub step: u64,
    pub mean: f64,
    pub std: f64,
    pub states: usize,
}

/// The mean Sinkhorn distance of each checkpoint, ordered by step.
pub fn sinkhorn_series(paths: &[PathBuf], scenarios: usize) -> anyhow::Result<Vec<Point>> {
    let mut ckpts: Vec<(PathBuf, Checkpoint)> = paths
        .iter()
        .map(|p| Checkpoint::load(p).map(|c| (p.clone(), c)))
        .collect::<anyhow::Result<_>>()?;
    ckpts.sort_by_key(|(_, c)| c.step);
    let Some((_, first)) = ckpts.first() else {
        anyhow::bail!("no checkpoint given");
    };
    let base = first.config.clone();
    let (t, r) = (base.tasks, base.robots as usize);
    let states = data::expert_samples(
        &data::scenarios(base.preset()?, t, base.robots, VALIDATION_SEED, scenarios),
        t,
        r,
        base.task_graph()?,
    );
    let mut out = Vec::new();
    for (path, c) in ckpts {
        anyhow::ensure!(
            c.config.tasks == t && c.config.robots == base.robots && c.config.preset == base.preset,
            "{}: a checkpoint of another setting ({} {}x{}) than the first ({} {t}x{r})",
            path.display(),
            c.config.preset,
            c.config.tasks,
            c.config.robots,
            base.preset
        );
        let mut net = Net::with_weights(c.config.spec()?, &c.weights)?;
        anyhow::ensure!(
            net.kind == Kind::Incentive,
            "{}: a {} policy; the Sinkhorn analysis compares incentive weights",
            path.display(),
            c.config.arch
        );
        let mut values = Vec::new();
        for chunk in states.chunks(64) {
            let refs: Vec<&Sample> = chunk.iter().collect();
            let b = batch(&refs, t, r)?;
            let outs = net.forward(&b.inputs)?;
            let mean = outs
                .get("weight_mean")
                .ok_or_else(|| anyhow::anyhow!("no weight_mean"))?
                .flatten_all()?
                .to_vec1::<f32>()?;
            for (k, s) in chunk.iter().enumerate() {
                if let Some(d) = state_distance(s, &mean[k * r * t..(k + 1) * r * t], t, r) {
                    values.push(d);
                }
            }
        }
        let n = values.len().max(1) as f64;
        let mean = values.iter().sum::<f64>() / n;
        let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        out.push(Point {
            step: c.step,
            mean,
            std,
            states: values.len(),
        });
    }
    Ok(out)
}

/// `mrta analyze sinkhorn`.
pub fn run(args: &SinkhornArgs) -> anyhow::Result<Vec<Point>> {
    let points = sinkhorn_series(&args.checkpoints, args.scenarios)?;
    let mut csv = String::from("step,mean_sinkhorn,std_sinkhorn,states\n");
    for p in &points {
        csv.push_str(&format!("{},{},{},{}\n", p.step, p.mean, p.std, p.states));
        eprintln!(
            "step {:>6}: mean Sinkhorn distance {:.5} (std {:.5}, {} states)",
            p.step, p.mean, p.std, p.states
        );
    }
    write_atomic(&args.out, csv.as_bytes())?;
    let chart = svg(
        "Sinkhorn distance to the expert's weights",
        "training step",
        "mean Sinkhorn distance (km)",
        &[Series {
            name: "policy vs expert".into(),
            points: points.iter().map(|p| (p.step as f64, p.mean)).collect(),
        }],
    );
    write_atomic(&svg_path(&args.out), chart.as_bytes())?;
    Ok(points)
}

fn svg_path(csv: &Path) -> PathBuf {
    csv.with_extension("svg")
}

#[cfg(test)]
mod tests {
    use super::{sinkhorn, state_distance};
    use crate::data::Sample;
    use mrta_policy::contract::Input;

    #[test]
    fn a_policy_equal_to_the_expert_is_at_distance_zero() {
        // One robot row, three tasks on a line 0.1 km apart; the third edge does not exist.
        let mut inputs: Vec<Vec<f32>> = Input::ALL.iter().map(|_| Vec::new()).collect();
        let tf = Input::ALL
            .iter()
            .position(|&i| i == Input::TaskFeatures)
            .expect("input");
        inputs[tf] = vec![0.1, 0.5, 1.0, 0.5, 0.2, 0.5, 1.0, 0.5, 0.3, 0.5, 1.0, 0.5];
        let s = Sample {
            inputs,
            edges: vec![0.6, 0.2, 0.0],
            edge_mask: vec![1.0, 1.0, 0.0],
            choice: 1,
            expert_choice: 1,
        };
        // Scaled weights are the same distribution; the masked edge's value is ignored.
        let same = state_distance(&s, &[0.3, 0.1, 9.0], 3, 1).expect("a row");
        assert!(same.abs() < 1e-9, "{same}");
        let other = state_distance(&s, &[0.2, 0.6, 0.0], 3, 1).expect("a row");
        // (0.75, 0.25) against (0.25, 0.75): half the mass moves 0.1 km, about 0.05.
        assert!(other > 0.045 && other < 0.051, "{other}");
    }

    #[test]
    fn sinkhorn_moves_mass_at_the_ground_cost() {
        // Two tasks 1 km apart: all mass moving from one to the other costs ~1.
        let cost = [0.0, 1.0, 1.0, 0.0];
        let d = sinkhorn(&[1.0, 0.0], &[0.0, 1.0], &cost, 0.02, 200);
        assert!((d - 1.0).abs() < 1e-6, "{d}");
        // Identical distributions cost (almost) nothing; half the mass moved costs ~half.
        let same = sinkhorn(&[0.5, 0.5], &[0.5, 0.5], &cost, 0.02, 200);
        let half = sinkhorn(&[1.0, 0.0], &[0.5, 0.5], &cost, 0.02, 200);
        assert!(same < 1e-6, "{same}");
        assert!((half - 0.5).abs() < 1e-6, "{half}");
    }
}
