//! The topological task graph against fixtures computed once by an independent implementation
//! (gudhi's Rips persistence and gudhi + POT's exact Wasserstein distance, Euclidean ground
//! metric): tests/fixtures/td/make_fixtures.py says how, the fixture file which versions.

use mrta_common::topology::{normalise, TaskFacts, TdParams, TopoGraph};
use serde_json::Value;

const FIXTURES: &str = include_str!("fixtures/td/td_fixtures.json");

fn num(v: &Value) -> f64 {
    v.as_f64().expect("a number")
}

#[test]
fn diagrams_and_graph_equal_gudhi_and_pot() {
    let root: Value = serde_json::from_str(FIXTURES).expect("fixture JSON");
    let cases = root["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 3);
    let (mut all_pairs, mut loops, mut all_tasks) = (0, 0, 0);
    for case in cases {
        let name = case["name"].as_str().expect("name");
        let tasks: Vec<TaskFacts> = case["tasks"]
            .as_array()
            .expect("tasks")
            .iter()
            .map(|t| TaskFacts {
                x: num(&t[0]),
                y: num(&t[1]),
                deadline: num(&t[2]),
                demand: t[3].as_u64().expect("demand") as u32,
            })
            .collect();
        let params = TdParams::new(
            num(&case["radius"]),
            case["hops"].as_u64().expect("hops") as u32,
        )
        .expect("valid parameters");
        let g = TopoGraph::compute(&normalise(&tasks), params);
        let n = tasks.len();
        let want_diagrams = case["diagrams"].as_array().expect("diagrams");
        assert_eq!(want_diagrams.len(), n);
        let mut pairs = 0;
        for (i, want) in want_diagrams.iter().enumerate() {
            let want: Vec<[f64; 2]> = want
                .as_array()
                .expect("a diagram")
                .iter()
                .map(|p| [num(&p[0]), num(&p[1])])
                .collect();
            let got = &g.diagrams[i];
            assert_eq!(
                got.len(),
                want.len(),
                "{name}, task {i}: {got:?} vs {want:?}"
            );
            for (a, b) in got.iter().zip(&want) {
                assert!(
                    (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9,
                    "{name}, task {i}: {got:?} vs {want:?}"
                );
            }
            pairs += want.len();
        }
        let mut dense = vec![0.0; n * n];
        for e in case["graph"].as_array().expect("graph") {
            let (i, j) = (
                e[0].as_u64().expect("i") as usize,
                e[1].as_u64().expect("j") as usize,
            );
            dense[i * n + j] = num(&e[2]);
            dense[j * n + i] = num(&e[2]);
        }
        let mut entries = 0;
        for i in 0..n {
            for j in 0..n {
                let (got, want) = (g.weight(i, j), dense[i * n + j]);
                assert!(
                    (got - want).abs() < 1e-9,
                    "{name}: task_graph[{i}][{j}] = {got}, gudhi + POT say {want}"
                );
                entries += usize::from(want > 0.0);
            }
        }
        assert_eq!(g.entries(), entries, "{name}: the neighbourhoods");
        all_pairs += pairs;
        loops += g.diagrams.iter().flatten().filter(|p| p[0] > 0.0).count();
        all_tasks += n;
    }
    // The fixtures are worth checking: neighbourhoods with several pairs, and loops (H1).
    assert!(
        all_pairs > 2 * all_tasks && loops > 10,
        "{all_pairs} pairs, {loops} loops"
    );
}
