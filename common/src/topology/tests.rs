use super::*;

/// The augmented assignment W is usually computed as (pairs x pairs plus a diagonal copy of
/// each), by brute force over the matchings of the smaller side: the tests' reference.
fn wasserstein_brute_force(a: &[Pair], b: &[Pair]) -> f64 {
    fn go(a: &[Pair], b: &[Pair], used: &mut Vec<bool>) -> f64 {
        let Some((p, rest)) = a.split_first() else {
            return b
                .iter()
                .zip(used.iter())
                .filter(|(_, &u)| !u)
                .map(|(q, _)| diag(q))
                .sum();
        };
        let mut best = diag(p) + go(rest, b, used);
        for k in 0..b.len() {
            if !used[k] {
                used[k] = true;
                let q = b[k];
                let c = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                best = best.min(c + go(rest, b, used));
                used[k] = false;
            }
        }
        best
    }
    go(a, b, &mut vec![false; b.len()])
}
use crate::rng::SplitMix64;

fn rng(seed: u64) -> SplitMix64 {
    SplitMix64(seed)
}

fn cloud(rng: &mut SplitMix64, n: usize, spread: f64) -> Vec<[f64; 4]> {
    (0..n)
        .map(|_| {
            [
                rng.unit() * spread,
                rng.unit() * spread,
                rng.unit() * spread,
                rng.unit() * spread,
            ]
        })
        .collect()
}

fn matrix(points: &[[f64; 4]]) -> Vec<f64> {
    distances(points)
}

/// A random diagram: `n` pairs, some on the H0 axis (birth 0), ascending, without repeats.
fn diagram(rng: &mut SplitMix64, n: usize) -> Vec<Pair> {
    let mut d: Vec<Pair> = (0..n)
        .map(|_| {
            let b = if rng.unit() < 0.5 {
                0.0
            } else {
                rng.unit() * 0.5
            };
            [b, b + rng.unit() * 0.6 + 1e-3]
        })
        .collect();
    sort_set(&mut d);
    d
}

fn sort_set(d: &mut Vec<Pair>) {
    d.sort_unstable_by(|p, q| p[0].total_cmp(&q[0]).then(p[1].total_cmp(&q[1])));
    d.dedup();
}

/// The reference: the standard reduction of the whole boundary matrix (vertices, edges and
/// triangles of the Rips complex up to MAX_EDGE, in the order value, dimension, vertex list),
/// written without any of the engine's shortcuts.
fn reference_diagram(d: &[f64], n: usize) -> Vec<Pair> {
    #[derive(Clone)]
    struct Simplex {
        value: f64,
        verts: Vec<usize>,
    }
    let mut cells: Vec<Simplex> = (0..n)
        .map(|v| Simplex {
            value: 0.0,
            verts: vec![v],
        })
        .collect();
    for a in 0..n {
        for b in a + 1..n {
            if d[a * n + b] <= MAX_EDGE {
                cells.push(Simplex {
                    value: d[a * n + b],
                    verts: vec![a, b],
                });
            }
            for c in b + 1..n {
                let v = d[a * n + b].max(d[a * n + c]).max(d[b * n + c]);
                if v <= MAX_EDGE {
                    cells.push(Simplex {
                        value: v,
                        verts: vec![a, b, c],
                    });
                }
            }
        }
    }
    cells.sort_by(|x, y| {
        x.value
            .total_cmp(&y.value)
            .then(x.verts.len().cmp(&y.verts.len()))
            .then(x.verts.cmp(&y.verts))
    });
    let index: HashMap<Vec<usize>, usize> = cells
        .iter()
        .enumerate()
        .map(|(i, c)| (c.verts.clone(), i))
        .collect();
    let mut cols: Vec<Vec<usize>> = cells
        .iter()
        .map(|c| {
            let mut col: Vec<usize> = if c.verts.len() == 1 {
                Vec::new()
            } else {
                (0..c.verts.len())
                    .map(|skip| {
                        let face: Vec<usize> = c
                            .verts
                            .iter()
                            .enumerate()
                            .filter(|&(k, _)| k != skip)
                            .map(|(_, &v)| v)
                            .collect();
                        index[&face]
                    })
                    .collect()
            };
            col.sort_unstable();
            col
        })
        .collect();
    let mut low_of: HashMap<usize, usize> = HashMap::new();
    let mut pairs = Vec::new();
    for j in 0..cols.len() {
        while let Some(&low) = cols[j].last() {
            match low_of.get(&low) {
                Some(&k) => {
                    let other = cols[k].clone();
                    let mut sum: Vec<usize> = Vec::new();
                    let (mut x, mut y) = (0, 0);
                    let cur = &cols[j];
                    while x < cur.len() || y < other.len() {
                        if y == other.len() || (x < cur.len() && cur[x] < other[y]) {
                            sum.push(cur[x]);
                            x += 1;
                        } else if x == cur.len() || other[y] < cur[x] {
                            sum.push(other[y]);
                            y += 1;
                        } else {
                            x += 1;
                            y += 1;
                        }
                    }
                    cols[j] = sum;
                }
                None => {
                    low_of.insert(low, j);
                    let (birth, death) = (cells[low].value, cells[j].value);
                    if death > birth {
                        pairs.push([birth, death]);
                    }
                    break;
                }
            }
        }
    }
    sort_set(&mut pairs);
    pairs
}

fn assert_same(got: &[Pair], want: &[Pair], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: {got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g[0] - w[0]).abs() < 1e-12 && (g[1] - w[1]).abs() < 1e-12,
            "{what}: {got:?} vs {want:?}"
        );
    }
}

#[test]
fn a_square_has_one_loop_and_one_h0_pair_as_a_set() {
    let s = 0.5;
    let pts = [
        [0.0, 0.0, 0.0, 0.0],
        [s, 0.0, 0.0, 0.0],
        [s, s, 0.0, 0.0],
        [0.0, s, 0.0, 0.0],
    ];
    let got = Persistence::default().diagram(&matrix(&pts), 4);
    // Three H0 deaths at 0.5 are one pair of the set; the loop is born at the side and dies at
    // the diagonal, when the triangles come.
    assert_same(&got, &[[0.0, s], [s, s * 2f64.sqrt()]], "square");
}

#[test]
fn a_regular_hexagon_loop_dies_at_the_short_diagonal() {
    let s = 0.3;
    let pts: Vec<[f64; 4]> = (0..6)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 6.0;
            [s * a.cos(), s * a.sin(), 0.0, 0.0]
        })
        .collect();
    let got = Persistence::default().diagram(&matrix(&pts), 6);
    // The sides differ in their last bits: several H0 pairs near (0, s), one loop.
    let (h0, h1): (Vec<Pair>, Vec<Pair>) = got.iter().partition(|p| p[0] == 0.0);
    assert!(h0.iter().all(|p| (p[1] - s).abs() < 1e-12), "{got:?}");
    assert_eq!(h1.len(), 1, "{got:?}");
    assert!((h1[0][0] - s).abs() < 1e-12 && (h1[0][1] - s * 3f64.sqrt()).abs() < 1e-12);
}

#[test]
fn edges_longer_than_the_limit_are_not_in_the_complex() {
    // Two points 1.5 apart never merge: no finite pair at all.
    let pts = [[0.0; 4], [1.5, 0.0, 0.0, 0.0]];
    assert!(Persistence::default().diagram(&matrix(&pts), 2).is_empty());
    // A square of side 0.9 has a loop that would die at 1.27 > 1: it never dies, left out.
    let s = 0.9;
    let pts = [
        [0.0; 4],
        [s, 0.0, 0.0, 0.0],
        [s, s, 0.0, 0.0],
        [0.0, s, 0.0, 0.0],
    ];
    assert_same(
        &Persistence::default().diagram(&matrix(&pts), 4),
        &[[0.0, s]],
        "wide square",
    );
}

#[test]
fn diagrams_equal_the_plain_boundary_reduction_on_random_clouds() {
    let mut r = rng(11);
    let mut ph = Persistence::default();
    for case in 0..300 {
        let n = 2 + case % 11;
        let spread = [0.3, 0.6, 1.0][case % 3];
        let mut pts = cloud(&mut r, n, spread);
        if case % 4 == 0 {
            // Ties: points on a coarse grid repeat distances (and points).
            for p in &mut pts {
                for x in p.iter_mut() {
                    *x = (*x * 4.0).round() / 4.0;
                }
            }
        }
        let d = matrix(&pts);
        assert_same(
            &ph.diagram(&d, n),
            &reference_diagram(&d, n),
            &format!("case {case}, n {n}"),
        );
    }
}

#[test]
fn h0_deaths_are_the_minimum_spanning_tree_lengths() {
    let mut r = rng(12);
    let mut ph = Persistence::default();
    for case in 0..50 {
        let n = 3 + case % 40;
        let pts = cloud(&mut r, n, 0.5);
        let d = matrix(&pts);
        // Kruskal with a union-find, independently of Prim.
        let mut edges: Vec<(f64, usize, usize)> = (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .map(|(a, b)| (d[a * n + b], a, b))
            .collect();
        edges.sort_by(|x, y| x.0.total_cmp(&y.0));
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], x: usize) -> usize {
            let mut x = x;
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        let mut mst: Vec<Pair> = Vec::new();
        for (l, a, b) in edges {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra != rb {
                parent[ra] = rb;
                mst.push([0.0, l]);
            }
        }
        assert_eq!(mst.len(), n - 1);
        sort_set(&mut mst);
        let h0: Vec<Pair> = ph
            .diagram(&d, n)
            .into_iter()
            .filter(|p| p[0] == 0.0)
            .collect();
        assert_same(&h0, &mst, &format!("case {case}"));
    }
}

#[test]
fn wasserstein_is_the_optimal_matching_and_a_metric() {
    let mut r = rng(13);
    let mut w = Wasserstein::default();
    for case in 0..400 {
        let a = diagram(&mut r, case % 6);
        let b = diagram(&mut r, (case / 6) % 6);
        let c = diagram(&mut r, (case / 3) % 7);
        let ab = w.distance(&a, &b);
        assert!(
            (ab - wasserstein_brute_force(&a, &b)).abs() < 1e-12,
            "case {case}: {ab} vs brute force {}",
            wasserstein_brute_force(&a, &b)
        );
        assert_eq!(ab.to_bits(), w.distance(&a, &b).to_bits());
        assert!((ab - w.distance(&b, &a)).abs() < 1e-12, "symmetric");
        assert_eq!(w.distance(&a, &a), 0.0);
        let (ac, cb) = (w.distance(&a, &c), w.distance(&c, &b));
        assert!(ab <= ac + cb + 1e-12, "triangle: {ab} > {ac} + {cb}");
    }
}

#[test]
fn common_pairs_cancel_exactly() {
    let mut r = rng(14);
    let mut w = Wasserstein::default();
    for case in 0..300 {
        let common = diagram(&mut r, case % 9);
        let mut a = diagram(&mut r, case % 5);
        let mut b = diagram(&mut r, (case / 5) % 5);
        let plain = w.distance(&a, &b);
        a.extend_from_slice(&common);
        b.extend_from_slice(&common);
        sort_set(&mut a);
        sort_set(&mut b);
        let with = w.distance_uncancelled(&a, &b);
        assert!(
            (with - w.distance(&a, &b)).abs() < 1e-12,
            "case {case}: {with} uncancelled vs {} cancelled",
            w.distance(&a, &b)
        );
        // `a` and `b` may share pairs of their own beyond `common`; the plain distance cancels
        // those too, so it is the same number.
        assert!(
            (with - plain).abs() < 1e-12,
            "case {case}: {with} vs {plain}"
        );
    }
}

#[test]
fn the_empty_diagram_is_all_diagonal() {
    let mut w = Wasserstein::default();
    let d = [[0.0, 0.4], [0.1, 0.5]];
    let want = (0.4 + 0.4) / 2f64.sqrt();
    assert!((w.distance(&d, &[]) - want).abs() < 1e-15);
    assert!((w.distance(&[], &d) - want).abs() < 1e-15);
    assert_eq!(w.distance(&[], &[]), 0.0);
}

#[test]
fn the_graph_is_symmetric_sparse_and_one_over_one_plus_w() {
    let mut r = rng(15);
    let pts = cloud(&mut r, 60, 1.0);
    let params = TdParams::default();
    let g = TopoGraph::compute(&pts, params);
    let d = matrix(&pts);
    let sub = subclouds(&d, 60, params);
    let mut w = Wasserstein::default();
    let mut ph = Persistence::default();
    for (i, s) in sub.iter().enumerate() {
        assert_eq!(g.weight(i, i), 0.0);
        for j in 0..60 {
            assert_eq!(g.weight(i, j).to_bits(), g.weight(j, i).to_bits());
            let near = i != j && s.binary_search(&(j as u32)).is_ok();
            assert_eq!(g.weight(i, j) > 0.0, near, "({i}, {j})");
            if near {
                let want = 1.0 / (1.0 + w.distance(&g.diagrams[i], &g.diagrams[j]));
                assert!((g.weight(i, j) - want).abs() < 1e-15);
            }
        }
        // Each diagram is its own sub-cloud's.
        let dm: Vec<f64> = s
            .iter()
            .flat_map(|&a| s.iter().map(move |&b| (a, b)))
            .map(|(a, b)| d[a as usize * 60 + b as usize])
            .collect();
        assert_eq!(g.diagrams[i], ph.diagram(&dm, s.len()));
    }
    assert!(g.entries() > 0 && g.entries() < 60 * 59, "{}", g.entries());
}

#[test]
fn subclouds_follow_hops_of_the_radius_graph() {
    // A chain 0 - 1 - 2 - 3 with steps 0.2 < r: two hops reach two steps.
    let pts: Vec<[f64; 4]> = (0..4).map(|k| [0.2 * k as f64, 0.0, 0.0, 0.0]).collect();
    let d = matrix(&pts);
    let sub = subclouds(&d, 4, TdParams::default());
    assert_eq!(sub[0], vec![0, 1, 2]);
    assert_eq!(sub[1], vec![0, 1, 2, 3]);
    assert_eq!(sub[3], vec![1, 2, 3]);
    let one = subclouds(&d, 4, TdParams::new(0.3, 1).expect("valid"));
    assert_eq!(one[0], vec![0, 1]);
    // Exactly r apart is not a neighbour (strict).
    let far = subclouds(&d, 4, TdParams::new(0.2, 3).expect("valid"));
    assert!(far.iter().enumerate().all(|(i, s)| s == &vec![i as u32]));
}

#[test]
fn points_are_normalised_by_the_largest_values() {
    let t = |x, y, deadline, demand| TaskFacts {
        x,
        y,
        deadline,
        demand,
    };
    let p = normalise(&[t(0.5, 0.2, 100.0, 2), t(0.25, 0.8, 400.0, 8)]);
    assert_eq!(p, vec![[1.0, 0.25, 0.25, 0.25], [0.5, 1.0, 1.0, 1.0]]);
    assert!(TdParams::new(0.0, 2).is_err() && TdParams::new(0.3, 0).is_err());
}

#[test]
fn the_graph_reads_back_from_its_bytes_and_nothing_else_does() {
    let points = normalise(&TaskFacts::of_tasks(
        &crate::preset::Preset::Capamtd.generate(60, 2, 4).tasks,
    ));
    let g = TopoGraph::compute(&points, TdParams::default());
    assert!(g.entries() > 0, "a graph with edges");
    let bytes = g.to_bytes();
    assert_eq!(TopoGraph::from_bytes(&bytes), Some(g.clone()));
    // Every cut, and one byte more, is refused.
    for cut in 0..bytes.len() {
        assert!(
            TopoGraph::from_bytes(&bytes[..cut]).is_none(),
            "cut at {cut}"
        );
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(TopoGraph::from_bytes(&longer).is_none());
    // A column out of range, or the row's own task, is refused.
    let first_col = bytes.len() - 12 * g.entries();
    let mut bad = bytes.clone();
    bad[first_col..first_col + 4].copy_from_slice(&(g.len() as u32).to_le_bytes());
    assert!(TopoGraph::from_bytes(&bad).is_none());
    let (i, _) = (0..g.len())
        .map(|i| (i, g.row(i).count()))
        .find(|&(_, k)| k > 0)
        .expect("a row with entries");
    let at = first_col + 4 * g.row_start[i];
    let mut own = bytes.clone();
    own[at..at + 4].copy_from_slice(&(i as u32).to_le_bytes());
    assert!(TopoGraph::from_bytes(&own).is_none());
    let mut magic = bytes;
    magic[7] = b'2';
    assert!(TopoGraph::from_bytes(&magic).is_none());
}
