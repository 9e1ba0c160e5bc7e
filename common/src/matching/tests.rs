use super::*;

use crate::rng::SplitMix64 as Mix;

/// A random graph: each edge present with probability `density`; weights from a tiny set
/// (many ties) when `ties`, else uniform in [0, 10).
fn random_graph(
    g: &mut Bigraph,
    rng: &mut Mix,
    rows: usize,
    cols: usize,
    density: f64,
    ties: bool,
) {
    const SET: [f64; 4] = [0.0, 1.0, 2.0, 2.5];
    g.reset(cols);
    for _ in 0..rows {
        g.push_row();
        for c in 0..cols {
            if rng.unit() < density {
                let w = if ties {
                    SET[rng.below(SET.len())]
                } else {
                    10.0 * rng.unit()
                };
                g.push_edge(c, w);
            }
        }
    }
}

fn graph(cols: usize, rows: &[&[(usize, f64)]]) -> Bigraph {
    let mut g = Bigraph::new();
    g.reset(cols);
    for r in rows {
        g.push_row();
        for &(c, w) in *r {
            g.push_edge(c, w);
        }
    }
    g
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

/// Solves `g`, checks the result is a matching of `g` and returns its total.
fn solve_checked(m: &mut Matcher, g: &Bigraph) -> f64 {
    let got = m.solve(g).to_vec();
    let total = total_weight(g, &got)
        .unwrap_or_else(|| panic!("not a matching of the graph: {got:?} on {g:?}"));
    assert!(close(total, m.total(g)));
    total
}

/// A graph like the real ones: `families` base rows, each on `deg` random columns with
/// weights in [1, 4); every row copies one, scaled (often by exactly 1, as robots in the same
/// state) and perturbed by a tie-break factor `1 + 1e-9 h`.
fn family_graph(
    g: &mut Bigraph,
    rng: &mut Mix,
    rows: usize,
    cols: usize,
    families: usize,
    deg: usize,
) {
    const SCALES: [f64; 5] = [1.0, 1.0, 1.0, 0.97, 0.9];
    let bases: Vec<Vec<(usize, f64)>> = (0..families)
        .map(|_| {
            let mut cs: Vec<usize> = (0..cols).collect();
            for k in 0..deg.min(cols) {
                let j = k + rng.below(cols - k);
                cs.swap(k, j);
            }
            cs.truncate(deg.min(cols));
            cs.sort_unstable();
            cs.into_iter()
                .map(|c| (c, 1.0 + 3.0 * rng.unit()))
                .collect()
        })
        .collect();
    g.reset(cols);
    for r in 0..rows {
        g.push_row();
        let base = &bases[rng.below(families)];
        let scale = SCALES[rng.below(SCALES.len())];
        for &(c, w) in base {
            let h = ((r * 2_654_435_761 + c * 40_503) % 65_536) as f64 / 65_536.0;
            g.push_edge(c, w * scale * (1.0 + 1e-9 * h));
        }
    }
}

/// Graphs whose rows share their columns (one family, all robots at the depot; dense
/// matrices with and without ties; fewer and more columns than rows): the dense searches
/// give the sparse searches' matching, row for row, with the price guess forced on, off, or
/// as `solve` decides; and the optimum where brute force can tell.
#[test]
fn dense_searches_give_the_sparse_matching() {
    let mut rng = Mix(0xDE_45E);
    let mut g = Bigraph::new();
    for case in 0..900 {
        let rows = 2 + rng.below(if case % 10 == 0 { 120 } else { 12 });
        let cols = 1 + rng.below(rows + 8);
        match case % 3 {
            0 => family_graph(&mut g, &mut rng, rows, cols, 1, cols),
            1 => random_graph(&mut g, &mut rng, rows, cols, 1.0, true),
            _ => random_graph(&mut g, &mut rng, rows, cols, 1.0, false),
        }
        assert!(dense::shared_columns(&g), "case {case}: {g:?}");
        for guess in [Some(true), Some(false), None] {
            let (mut sparse, mut dense) = (Matcher::with_dense(false), Matcher::with_dense(true));
            sparse.guess_mode = guess;
            dense.guess_mode = guess;
            let want = sparse.solve(&g).to_vec();
            assert_eq!(
                dense.solve(&g),
                want.as_slice(),
                "case {case}, guess {guess:?}: {g:?}"
            );
            if rows <= 6 && cols <= 7 {
                let (best, _) = brute_force(&g);
                assert!(close(dense.total(&g), best), "case {case}: {g:?}");
            }
        }
    }
}

/// Which graphs the dense searches take: two rows or more, the same columns in every row,
/// strictly increasing.
#[test]
fn shared_columns_are_told_apart() {
    let shared = |rows: &[&[(usize, f64)]]| dense::shared_columns(&graph(5, rows));
    assert!(shared(&[&[(0, 1.0), (3, 2.0)], &[(0, 4.0), (3, 0.0)]]));
    assert!(!shared(&[&[(0, 1.0), (3, 2.0)]]), "one row");
    assert!(
        !shared(&[&[(0, 1.0), (3, 2.0)], &[(0, 4.0), (2, 1.0)]]),
        "other columns"
    );
    assert!(
        !shared(&[&[(0, 1.0), (3, 2.0)], &[(0, 4.0)]]),
        "fewer columns"
    );
    assert!(
        !shared(&[&[(3, 1.0), (0, 2.0)], &[(3, 4.0), (0, 1.0)]]),
        "not increasing"
    );
    assert!(!shared(&[&[], &[]]), "no edges");
}

/// The price guess, forced on small graphs of alike rows, gives the optimum.
#[test]
fn alike_rows_match_brute_force() {
    let mut rng = Mix(0xFA_A11E);
    let mut g = Bigraph::new();
    let mut m = Matcher::new();
    m.guess_mode = Some(true);
    for case in 0..3000 {
        let rows = 1 + rng.below(6);
        let cols = 1 + rng.below(7);
        let families = 1 + rng.below(3);
        let deg = 1 + rng.below(cols);
        family_graph(&mut g, &mut rng, rows, cols, families, deg);
        let (best, _) = brute_force(&g);
        let total = solve_checked(&mut m, &g);
        assert!(
            close(total, best),
            "case {case}: solver {total}, brute force {best}, graph {g:?}"
        );
    }
}

/// Bigger graphs of alike rows: the same optimum with and without the guess, and the same
/// matching on every solve.
#[test]
fn alike_rows_with_and_without_guess() {
    let mut rng = Mix(0x000A_11CE);
    let mut g = Bigraph::new();
    let (mut guessed, mut plain) = (Matcher::new(), Matcher::new());
    guessed.guess_mode = Some(true);
    plain.guess_mode = Some(false);
    for case in 0..60 {
        let rows = 5 + rng.below(60);
        let cols = rows + rng.below(100);
        let families = 1 + rng.below(6);
        let deg = 1 + rng.below(rows.min(cols));
        family_graph(&mut g, &mut rng, rows, cols, families, deg);
        let a = solve_checked(&mut guessed, &g);
        let b = solve_checked(&mut plain, &g);
        assert!(close(a, b), "case {case}: guessed {a}, plain {b}");
        let first = guessed.solve(&g).to_vec();
        assert_eq!(Matcher::new().solve(&g), first.as_slice(), "case {case}");
        assert_eq!(guessed.solve(&g), first.as_slice(), "case {case}");
    }
}

/// Any start with `v <= 0` gives the optimum: a priced column left free sends the solve back
/// to zero prices.
#[test]
fn any_starting_prices_give_the_optimum() {
    let mut rng = Mix(0x5EED);
    let mut g = Bigraph::new();
    let mut m = Matcher::new();
    let mut v = Vec::new();
    for case in 0..3000 {
        let rows = rng.below(6);
        let cols = rng.below(7);
        random_graph(&mut g, &mut rng, rows, cols, 0.6, case % 2 == 0);
        v.clear();
        v.extend((0..cols).map(|_| match rng.below(3) {
            0 => 0.0,
            1 => -10.0 * rng.unit(),
            _ => -[1.0, 2.0, 2.5][rng.below(3)],
        }));
        let got = m.solve_from(&g, &v).to_vec();
        let total = total_weight(&g, &got).expect("a matching of the graph");
        let (best, _) = brute_force(&g);
        assert!(
            close(total, best),
            "case {case}: solver {total}, brute force {best}, prices {v:?}, graph {g:?}"
        );
    }
}

/// The row reduction from any starting prices leaves a valid state of the searches (each
/// placed row's reduced costs >= 0, 0 on its own column, its dummy's >= 0, rows and columns
/// agreeing on who holds what, priced columns held), and the searches from it find the
/// optimum whenever they report one, which from zero prices is always.
#[test]
fn the_row_reduction_leaves_a_valid_start() {
    let mut rng = Mix(0x0A11_0C47);
    let mut g = Bigraph::new();
    let mut m = Matcher::new();
    let mut optimal = 0;
    for case in 0..3000 {
        let rows = 1 + rng.below(6);
        let cols = 1 + rng.below(7);
        if case % 2 == 0 {
            random_graph(&mut g, &mut rng, rows, cols, 0.6, case % 4 == 0);
        } else {
            let (families, deg) = (1 + rng.below(3), 1 + rng.below(cols));
            family_graph(&mut g, &mut rng, rows, cols, families, deg);
        }
        m.reserve(g.rows(), g.cols());
        m.cols.clear();
        let zero = case % 3 == 0;
        m.cols.extend((0..cols).map(|_| {
            ColNode::fresh(match rng.below(3) {
                _ if zero => 0.0,
                0 => 0.0,
                _ => -10.0 * rng.unit(),
            })
        }));
        let start: Vec<f64> = m.cols.iter().map(|n| n.pot).collect();
        m.reduce_rows(&g);
        for r in 0..g.rows() {
            let node = m.rows[r];
            if node.mate == NONE {
                assert_eq!(node.pot, 0.0, "case {case}: an unplaced row is fresh");
                continue;
            }
            assert!(-node.pot >= -1e-9, "case {case}: row {r}'s dummy");
            for (c, w) in g.edges(r) {
                let rc = -w - node.pot - m.cols[c].pot;
                assert!(rc >= -1e-9, "case {case}: row {r} column {c}: {rc}");
                if node.mate == c as u32 {
                    assert!(rc.abs() <= 1e-9, "case {case}: row {r}'s own column: {rc}");
                    assert_eq!(m.cols[c].mate, r as u32, "case {case}");
                }
            }
        }
        for (c, n) in m.cols.iter().enumerate() {
            assert!(n.pot <= start[c], "case {case}: potentials only go down");
            if n.pot < start[c] {
                assert!(!n.is_free(), "case {case}: a column it priced is held");
            }
        }
        let checked = m.assign_rest_checked(&g);
        assert!(
            checked || !zero,
            "case {case}: from zero prices no price is left free"
        );
        if checked {
            optimal += 1;
            let got = m.finish().to_vec();
            let total = total_weight(&g, &got).expect("a matching of the graph");
            let (best, _) = brute_force(&g);
            assert!(
                close(total, best),
                "case {case}: {total} against brute force {best}, graph {g:?}"
            );
        }
    }
    assert!(optimal >= 1000, "only {optimal} of 3000 reported optimal");
}

#[test]
fn matches_brute_force_on_small_random_graphs() {
    let mut rng = Mix(0x00C0_FFEE);
    let mut g = Bigraph::new();
    let mut m = Matcher::new();
    const DENSITIES: [f64; 5] = [0.0, 0.15, 0.35, 0.6, 1.0];
    for case in 0..5000 {
        let rows = rng.below(6);
        let cols = rng.below(7);
        let density = DENSITIES[rng.below(DENSITIES.len())];
        let ties = case % 2 == 0;
        random_graph(&mut g, &mut rng, rows, cols, density, ties);
        let (best, witness) = brute_force(&g);
        assert!(close(total_weight(&g, &witness).unwrap_or(f64::NAN), best));
        let total = solve_checked(&mut m, &g);
        assert!(
            close(total, best),
            "case {case}: solver {total}, brute force {best}, graph {g:?}"
        );
    }
}

#[test]
fn same_graph_same_matching() {
    let mut rng = Mix(11);
    let mut g = Bigraph::new();
    for _ in 0..200 {
        random_graph(&mut g, &mut rng, 8, 9, 0.5, true);
        let a = Matcher::new().solve(&g).to_vec();
        let mut reused = Matcher::new();
        let mut other = Bigraph::new();
        random_graph(&mut other, &mut rng, 5, 12, 0.7, false);
        reused.solve(&other);
        assert_eq!(reused.solve(&g), a.as_slice());
    }
}

/// Row 0's best column (weight 10) is wanted by row 1 too, whose only edge it is: the optimum
/// gives row 0 its second choice.
#[test]
fn greedy_best_is_given_up() {
    let g = graph(2, &[&[(0, 10.0), (1, 9.0)], &[(0, 8.0)]]);
    let mut m = Matcher::new();
    assert_eq!(m.solve(&g), &[Some(1), Some(0)]);
    assert_eq!(total_weight(&g, m.solve(&g)), Some(17.0));
    // Row 1 now processed first in the search order: same optimum.
    let g = graph(2, &[&[(0, 8.0)], &[(0, 10.0), (1, 9.0)]]);
    assert_eq!(m.solve(&g), &[Some(0), Some(1)]);
}

/// A long alternating chain: every row must shift one column to the right (30 x 0.05 lost
/// beats dropping one row, 2.0 lost).
#[test]
fn long_augmenting_chain() {
    let n = 30;
    let mut g = Bigraph::new();
    g.reset(n + 1);
    for r in 0..n {
        g.push_row();
        g.push_edge(r, 2.0);
        g.push_edge(r + 1, 1.95);
    }
    // The last row only wants column 0, worth a lot.
    g.push_row();
    g.push_edge(0, 100.0);
    let mut m = Matcher::new();
    let total = solve_checked(&mut m, &g);
    assert!(close(total, 100.0 + 1.95 * n as f64), "{total}");
    assert_eq!(m.solve(&g)[n], Some(0));
    assert_eq!(m.solve(&g)[0], Some(1));
}

#[test]
fn more_rows_than_columns() {
    let g = graph(
        2,
        &[
            &[(0, 1.0), (1, 1.0)],
            &[(0, 3.0)],
            &[(1, 2.0), (0, 2.5)],
            &[(1, 4.0)],
            &[],
        ],
    );
    let mut m = Matcher::new();
    let total = solve_checked(&mut m, &g);
    assert!(close(total, 7.0), "{total}");
    assert_eq!(m.solve(&g), &[None, Some(0), None, Some(1), None]);
}

#[test]
fn zero_weights_only() {
    let g = graph(
        3,
        &[&[(0, 0.0), (1, 0.0)], &[(1, 0.0)], &[(2, 0.0), (0, 0.0)]],
    );
    let mut m = Matcher::new();
    assert_eq!(solve_checked(&mut m, &g), 0.0);
    let mut rng = Mix(5);
    let mut g = Bigraph::new();
    for _ in 0..100 {
        random_graph(&mut g, &mut rng, 6, 6, 0.5, false);
        for w in g.weight.iter_mut() {
            *w = 0.0;
        }
        assert_eq!(solve_checked(&mut m, &g), 0.0);
    }
}

#[test]
fn empty_shapes() {
    let mut m = Matcher::new();
    let mut g = Bigraph::new();
    assert!(m.solve(&g).is_empty());
    g.reset(4);
    assert!(m.solve(&g).is_empty());
    g.reset(0);
    g.push_row();
    g.push_row();
    assert_eq!(m.solve(&g), &[None, None]);
    g.reset(3);
    g.push_row();
    g.push_row();
    g.push_edge(2, 1.0);
    g.push_row();
    assert_eq!(m.solve(&g), &[None, Some(2), None]);
    assert_eq!(brute_force(&g), (1.0, vec![None, Some(2), None]));
}

#[test]
fn bigraph_accessors() {
    let g = graph(4, &[&[(3, 1.5), (0, 2.0)], &[], &[(1, 0.0)]]);
    assert_eq!((g.rows(), g.cols(), g.num_edges()), (3, 4, 3));
    assert_eq!(g.edges(0).collect::<Vec<_>>(), vec![(3, 1.5), (0, 2.0)]);
    assert_eq!(g.edges(1).count(), 0);
    assert_eq!(g.weight(0, 0), Some(2.0));
    assert_eq!(g.weight(0, 1), None);
    assert_eq!(g.weight(2, 1), Some(0.0));
}

#[test]
fn total_weight_refuses_non_matchings() {
    let g = graph(3, &[&[(0, 1.0), (1, 2.0)], &[(0, 3.0)]]);
    assert_eq!(total_weight(&g, &[Some(1), Some(0)]), Some(5.0));
    assert_eq!(total_weight(&g, &[Some(0), Some(0)]), None, "column twice");
    assert_eq!(total_weight(&g, &[Some(2), None]), None, "missing edge");
    assert_eq!(
        total_weight(&g, &[Some(5), None]),
        None,
        "column out of range"
    );
    assert_eq!(total_weight(&g, &[None]), None, "wrong length");
    assert_eq!(total_weight(&g, &[None, None]), Some(0.0));
}

/// Where each buffer lives and how big it is: unchanged means nothing was reallocated.
fn buffers(m: &Matcher) -> Vec<(usize, usize)> {
    fn at<T>(v: &Vec<T>) -> (usize, usize) {
        (v.as_ptr() as usize, v.capacity())
    }
    vec![
        at(&m.rows),
        at(&m.cols),
        at(&m.search.frontier),
        at(&m.search.done),
        at(&m.search.scanned),
        at(&m.family_of),
        at(&m.scale),
        at(&m.profit),
        at(&m.rep),
        at(&m.size),
        at(&m.key),
        at(&m.members),
        at(&m.first),
        at(&m.table),
        at(&m.families),
        at(&m.held),
        at(&m.result),
    ]
}

/// Once warm on the largest shape, solving smaller or equal graphs reuses every buffer.
#[test]
fn warm_solver_does_not_reallocate() {
    let mut rng = Mix(3);
    let mut m = Matcher::new();
    let mut big = Bigraph::new();
    random_graph(&mut big, &mut rng, 40, 120, 1.0, false);
    m.solve(&big);
    let warm = buffers(&m);
    let mut g = Bigraph::new();
    for case in 0..50 {
        let density = [0.1, 0.3, 1.0][case % 3];
        random_graph(
            &mut g,
            &mut rng,
            1 + case % 40,
            120 - case,
            density,
            case % 2 == 0,
        );
        m.solve(&g);
        assert_eq!(buffers(&m), warm, "case {case}");
    }
}

/// `reserve` sizes every buffer: graphs up to the reserved shape, built in a reserved
/// `Bigraph`, allocate nothing, whichever way the solver goes.
#[test]
fn reserve_sizes_every_buffer() {
    let (rows, cols) = (40, 120);
    let mut m = Matcher::new();
    m.reserve(rows, cols);
    let mut g = Bigraph::new();
    g.reserve(rows, rows * cols);
    let graph_buffers = |g: &Bigraph| {
        [
            (g.row_start.as_ptr() as usize, g.row_start.capacity()),
            (g.col.as_ptr() as usize, g.col.capacity()),
            (g.weight.as_ptr() as usize, g.weight.capacity()),
        ]
    };
    let (reserved, reserved_graph) = (buffers(&m), graph_buffers(&g));
    let mut rng = Mix(17);
    for case in 0..60 {
        let r = 1 + rng.below(rows);
        let c = rng.below(cols + 1);
        m.guess_mode = [None, Some(true), Some(false)]
            .get(case % 3)
            .copied()
            .flatten();
        if case % 2 == 0 {
            random_graph(&mut g, &mut rng, r, c, [0.1, 0.5, 1.0][case % 3], true);
        } else {
            let deg = 1 + rng.below(r);
            family_graph(&mut g, &mut rng, r, c.max(1), 1 + case % 4, deg);
        }
        solve_checked(&mut m, &g);
        assert_eq!(buffers(&m), reserved, "case {case}");
        assert_eq!(graph_buffers(&g), reserved_graph, "case {case}");
    }
}

/// Buffers sized for one graph must be reset for the next, bigger or smaller.
#[test]
fn reuse_across_sizes() {
    let mut rng = Mix(99);
    let mut m = Matcher::new();
    let mut g = Bigraph::new();
    for &(rows, cols, density) in &[
        (3, 4, 0.6),
        (5, 6, 0.5),
        (2, 2, 1.0),
        (5, 3, 0.8),
        (1, 6, 0.3),
        (4, 0, 0.5),
        (5, 6, 1.0),
    ] {
        for ties in [true, false] {
            random_graph(&mut g, &mut rng, rows, cols, density, ties);
            let (best, _) = brute_force(&g);
            let total = solve_checked(&mut m, &g);
            assert!(close(total, best), "{rows}x{cols}: {total} vs {best}");
        }
    }
    // A big graph between two small ones: compare with a fresh solver on each.
    for &(rows, cols, density) in &[(4, 5, 0.5), (60, 200, 0.2), (4, 5, 0.5), (40, 30, 0.5)] {
        random_graph(&mut g, &mut rng, rows, cols, density, false);
        let fresh = Matcher::new().solve(&g).to_vec();
        assert_eq!(m.solve(&g), fresh.as_slice());
    }
}
