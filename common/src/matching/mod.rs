//! Exact maximum weight bipartite matching on sparse graphs.
//!
//! Rows are robots, columns are open tasks, an edge is a feasible (robot, task) pair with a
//! finite weight `>= 0`. The matching pairs each row and each column at most once, uses only
//! existing edges, and maximises the total weight; rows may stay unmatched.
//!
//! # Algorithm
//!
//! Successive shortest augmenting paths with potentials (Jonker-Volgenant as restated by Crouse,
//! the algorithm of scipy's `linear_sum_assignment`) on costs `c = -w`, where every row also owns
//! an implicit zero-cost "dummy" column meaning "this row stays unmatched". A complete assignment
//! of the rows then always exists, and its minimum cost is minus the maximum matching weight.
//! One Dijkstra per row runs over the sparse adjacency only, keeping the columns it touched in
//! lists, so one augmentation costs what it touched rather than the number of columns. Most rows
//! need no Dijkstra: if a row's closest column is free (or its dummy), it takes it directly.
//!
//! Two facts make the dummies free of storage: a dummy is adjacent to its own row only, so a row
//! sent to its dummy can never be re-entered by a later search (it is final), and the dummy of a
//! row matched to a real column is a free column whose potential is still 0. The dummy of a
//! scanned row `k` is thus a candidate sink at distance `dist(k) - u[k]`.
//!
//! # Starting prices
//!
//! The searches may start from any column potentials `v <= 0` (prices `-v`), provided every
//! column left free at the end has `v = 0`; `solve` checks that, and if a priced column was left
//! free it places the rows again from `v = 0`, which always satisfies it. So the result is exact
//! whatever the start; a good start only makes it fast.
//!
//! From `v = 0`, the real bigraphs are slow: robots in the same place and state (all of them at
//! the depot at `t = 0`) rank the tasks alike, so each row's search settles every column matched
//! so far before it reaches a free one (about rows^2 x degree work). `solve` therefore first
//! guesses the optimal prices (`Matcher::guess_prices`) from a smaller problem: rows with the
//! same columns and proportional weights (robots in the same place, ready at different times,
//! or told apart only by the tie-break factor) form families; each family is solved as one
//! source with as many units as rows, and the closed form of a rank-one assignment spreads its
//! dual over its rows. Column reduction turns those row profits into column prices consistent
//! down to the tie-break level. The guess runs only when the graph has families and enough
//! edges per row to pay for it.
//!
//! Below the tie-break level the guess knows nothing: alike rows differ by about 1e-9 of their
//! weight, and sorting them out is a dense assignment problem of its own. From the guessed
//! prices, `Matcher::reduce_rows` runs Jonker and Volgenant's augmenting row reduction (an
//! auction without epsilon, `REDUCE_BIDS` bids per row in all): it places most rows, each
//! at a column within its second best's distance, with potentials that are a valid state of the
//! searches; the searches then place the rest. If a guessed price is left on a free column
//! at the end, the solve runs again from the guess alone, then from zero.
//!
//! # Rows that share their columns
//!
//! At the start of an episode every robot is at the depot, and every row of the expert's graph
//! keeps the same heaviest edges: the graph is a dense matrix on one list of columns. There the
//! searches run over arrays indexed by the column's place in that list (`dense`), step for step
//! the searches above with the same ties, so the matching is the same bit for bit; one pass over
//! a row's weights relaxes the columns and finds the smallest tentative distance.
//!
//! # Ties and determinism
//!
//! Within a search, ties are broken deterministically: smallest distance, then a free column (a
//! real one by lowest index before a dummy), then the lowest column index. The starting prices
//! are a deterministic function of the graph too, so the same graph (rows, their edges and their
//! order) always gives the same matching. Among several optimal matchings (exact ties of the
//! total weight), which one is returned depends on the starting prices: it is not necessarily the
//! one that searches from `v = 0` would give.

/// Marks "no row" / "no column" in the solver's `u32` slots.
const NONE: u32 = u32::MAX;
/// Marks a row assigned to its dummy column, i.e. left unmatched.
const DUMMY: u32 = u32::MAX - 1;
/// Rows a `Bigraph` may hold: row indices and the solver's search stamps (2 per row) fit `u32`.
const MAX_ROWS: usize = (u32::MAX / 2 - 2) as usize;

/// Edges of a bipartite graph in compressed-row form; missing edges are absent.
#[derive(Clone, Debug, Default)]
pub struct Bigraph {
    cols: usize,
    /// Index in `col` / `weight` of each row's first edge; a row ends where the next begins.
    row_start: Vec<usize>,
    col: Vec<u32>,
    weight: Vec<f64>,
}

impl Bigraph {
    pub fn new() -> Self {
        Self::default()
    }

    /// Empties the graph, keeping its buffers, and sets the number of columns.
    pub fn reset(&mut self, cols: usize) {
        assert!(cols < DUMMY as usize, "Bigraph: too many columns ({cols})");
        self.cols = cols;
        self.row_start.clear();
        self.col.clear();
        self.weight.clear();
    }

    /// Sizes the buffers for graphs of up to `rows` rows and `edges` edges: filling such a graph
    /// after `reset` then allocates nothing.
    pub fn reserve(&mut self, rows: usize, edges: usize) {
        reserve_total(&mut self.row_start, rows);
        reserve_total(&mut self.col, edges);
        reserve_total(&mut self.weight, edges);
    }

    /// Starts a new row (its index is returned); following `push_edge` calls add to it.
    pub fn push_row(&mut self) -> usize {
        assert!(self.row_start.len() < MAX_ROWS, "Bigraph: too many rows");
        self.row_start.push(self.col.len());
        self.row_start.len() - 1
    }

    /// Adds edge (last row, `col`) with this weight. `col < cols` and the weight is finite
    /// (both asserted) and `>= 0`; at most one edge per (row, col) (not checked).
    pub fn push_edge(&mut self, col: usize, weight: f64) {
        assert!(
            !self.row_start.is_empty(),
            "Bigraph::push_edge before push_row"
        );
        assert!(
            col < self.cols,
            "Bigraph::push_edge: column {col} out of range ({} columns)",
            self.cols
        );
        assert!(
            weight.is_finite(),
            "Bigraph::push_edge: weight {weight} is not finite"
        );
        // `cols < DUMMY` is checked in `reset`, so the index fits.
        self.col.push(col as u32);
        self.weight.push(weight);
    }

    pub fn rows(&self) -> usize {
        self.row_start.len()
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Number of edges in the graph.
    pub fn num_edges(&self) -> usize {
        self.col.len()
    }

    fn span(&self, row: usize) -> std::ops::Range<usize> {
        let start = self.row_start[row];
        let end = self
            .row_start
            .get(row + 1)
            .copied()
            .unwrap_or(self.col.len());
        start..end
    }

    /// The edges of `row` as (column, weight), in insertion order.
    pub fn edges(&self, row: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let span = self.span(row);
        self.col[span.clone()]
            .iter()
            .zip(&self.weight[span])
            .map(|(&c, &w)| (c as usize, w))
    }

    /// Weight of edge (row, col) if it exists.
    pub fn weight(&self, row: usize, col: usize) -> Option<f64> {
        self.edges(row).find(|&(c, _)| c == col).map(|(_, w)| w)
    }
}

/// A row, or in the price guess a family of alike rows, as the solver sees it.
#[derive(Clone, Copy, Debug)]
struct RowNode {
    /// Potential `u`.
    pot: f64,
    /// Matched column, `DUMMY` (unmatched) or `NONE` (not yet processed). For a family (which
    /// holds several columns): scratch, the column through which the current search reached
    /// it.
    mate: u32,
}

impl RowNode {
    const FRESH: Self = Self {
        pot: 0.0,
        mate: NONE,
    };
}

/// A column as the solver sees it, packed so that a visit touches one place.
#[derive(Clone, Copy, Debug)]
struct ColNode {
    /// Potential `v`.
    pot: f64,
    /// Matched row (or family), or `NONE`.
    mate: u32,
    /// The search that last reached this column: `Search::stamp` while in the frontier of the
    /// current search, `stamp + 1` once final, anything else means not reached (so nothing
    /// needs clearing after a search).
    mark: u32,
    /// While in the frontier: index in `Search::frontier`.
    pos: u32,
    /// Once reached: the row (or family) from which it was last relaxed.
    pred: u32,
}

impl ColNode {
    /// A column at the start of a phase: free, never reached (stamps start at 2).
    const fn fresh(pot: f64) -> Self {
        Self {
            pot,
            mate: NONE,
            mark: 0,
            pos: 0,
            pred: NONE,
        }
    }

    fn is_free(&self) -> bool {
        self.mate == NONE
    }
}

/// The edges of the searching side: the rows of a `Bigraph`, or its families of alike rows.
trait Adjacency {
    /// (columns, weights) of row or family `s`.
    fn slices(&self, s: usize) -> (&[u32], &[f64]);
}

impl Adjacency for Bigraph {
    fn slices(&self, s: usize) -> (&[u32], &[f64]) {
        let span = self.span(s);
        (&self.col[span.clone()], &self.weight[span])
    }
}

/// Families of alike rows, each with the edges of its representative row.
struct ByRep<'a> {
    g: &'a Bigraph,
    rep: &'a [u32],
}

impl Adjacency for ByRep<'_> {
    fn slices(&self, s: usize) -> (&[u32], &[f64]) {
        self.g.slices(self.rep[s] as usize)
    }
}

/// Where a search put its source.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Placed {
    /// On a column (possibly after moving other rows along an augmenting path).
    Column,
    /// On its own dummy: left unmatched.
    Dummy,
}

/// The buffers of the shortest augmenting path searches.
#[derive(Debug, Default)]
struct Search {
    /// Marks of the current search; see `ColNode::mark`.
    stamp: u32,
    /// Columns reached but not final in the current search: (tentative distance, column).
    frontier: Vec<(f64, u32)>,
    /// Columns made final in the current search: (distance, column).
    done: Vec<(f64, u32)>,
    /// Rows (or families) scanned by the current search: (distance, row).
    scanned: Vec<(f64, u32)>,
}

impl Search {
    /// Starts a phase (after the columns were made fresh) and sizes the buffers: a search holds
    /// each column, and each row, at most once, so they never grow mid-search.
    fn start_phase(&mut self, rows: usize, cols: usize) {
        self.stamp = 0;
        reserve_total(&mut self.frontier, cols);
        reserve_total(&mut self.done, cols);
        reserve_total(&mut self.scanned, rows);
    }

    /// Places source `src` optimally: afterwards the sources processed so far hold an optimal
    /// assignment of themselves. With `MULTI`, a source is a family of several alike rows (a
    /// transportation problem): it may hold several columns, and each call places one more of
    /// its rows.
    fn place<A: Adjacency, const MULTI: bool>(
        &mut self,
        adj: &A,
        rows: &mut [RowNode],
        cols: &mut [ColNode],
        src: usize,
    ) -> Placed {
        match assign_directly::<A, MULTI>(adj, rows, cols, src) {
            Some(placed) => placed,
            None => self.augment::<A, MULTI>(adj, rows, cols, src),
        }
    }

    /// One Dijkstra from `src` over reduced costs, then the potential update and the
    /// augmentation.
    fn augment<A: Adjacency, const MULTI: bool>(
        &mut self,
        adj: &A,
        rows: &mut [RowNode],
        cols: &mut [ColNode],
        src: usize,
    ) -> Placed {
        debug_assert!(self.frontier.is_empty() && self.done.is_empty());
        // Marks start at 0 and stamps at 2: a fresh column is never taken for a reached one.
        // A phase starts at 0 and adds 2 per search, and `MAX_ROWS` keeps that within `u32`.
        self.stamp += 2;
        // Best dummy seen so far: (distance, row). A row is placed once, from potential 0 (a
        // family, once per row it holds).
        let mut dummy = (
            if MULTI {
                (-rows[src].pot).max(0.0)
            } else {
                0.0
            },
            src as u32,
        );
        self.scanned.push((0.0, src as u32));
        // The source's reduced costs may be negative (its potential is set by this search).
        let mut bound = dummy.0;
        self.relax::<A, MULTI, false>(adj, rows, cols, src, 0.0, &mut bound);

        // Distance of the last column made final.
        let mut min_val;
        // The sink: a free column, or `None` for the dummy of `dummy.1`.
        let sink: Option<u32> = loop {
            // The closest frontier column: smallest distance, then free, then lowest index.
            // (index in frontier, distance, free, column)
            let mut best = (usize::MAX, f64::INFINITY, false, NONE);
            for (k, &(d, t)) in self.frontier.iter().enumerate() {
                if d <= best.1 {
                    let free = cols[t as usize].is_free();
                    if d < best.1 || (free && !best.2) || (free == best.2 && t < best.3) {
                        best = (k, d, free, t);
                    }
                }
            }
            let (k, d, free, t) = best;
            // A dummy is free and comes after every real column.
            if k == usize::MAX || dummy.0 < d || (dummy.0 == d && !free) {
                min_val = dummy.0;
                break None;
            }
            self.take(cols, k);
            min_val = d;
            self.done.push((d, t));
            if free {
                break Some(t);
            }
            let s = cols[t as usize].mate as usize;
            if MULTI {
                rows[s].mate = t;
            }
            self.scanned.push((d, s as u32));
            // Dummy of `s`: reduced cost 0 - u - 0, >= 0 up to rounding.
            let dd = min_val + (-rows[s].pot).max(0.0);
            if dd < dummy.0 || (dd == dummy.0 && (s as u32) < dummy.1) {
                dummy = (dd, s as u32);
            }
            // Reduced costs of rows other than the source are >= 0 in exact arithmetic: clamp
            // the rounding.
            self.relax::<A, MULTI, true>(adj, rows, cols, s, min_val, &mut bound);
        };

        // Potentials: keep every reduced cost >= 0 and the matched ones at 0.
        for &(d, s) in &self.scanned {
            rows[s as usize].pot += min_val - d;
        }
        for &(d, t) in &self.done {
            cols[t as usize].pot -= min_val - d;
        }

        // Augment along the predecessor chain, from the sink back to the source.
        let mut placed = Placed::Column;
        let mut next = match sink {
            Some(t) => t,
            None => {
                let s = dummy.1 as usize;
                let was = rows[s].mate;
                if !MULTI {
                    rows[s].mate = DUMMY;
                }
                if s == src {
                    placed = Placed::Dummy;
                    NONE
                } else {
                    was
                }
            }
        };
        while next != NONE {
            let n = &mut cols[next as usize];
            let s = n.pred as usize;
            n.mate = s as u32;
            if s == src {
                if !MULTI {
                    rows[s].mate = next;
                }
                break;
            }
            // `s` gives up the column through which the search reached it.
            let prev = rows[s].mate;
            debug_assert!(prev < DUMMY);
            rows[s].mate = next;
            next = prev;
        }
        self.frontier.clear();
        self.done.clear();
        self.scanned.clear();
        placed
    }

    /// Removes entry `k` of the frontier and marks its column final.
    fn take(&mut self, cols: &mut [ColNode], k: usize) {
        take(&mut self.frontier, cols, k, self.stamp + 1);
    }

    /// Relaxes the edges of row (or family) `s`, reached at distance `base`. With `CLAMP`,
    /// reduced costs are >= 0 in exact arithmetic, and the rounding is clamped; without, `s`
    /// is the source, and columns farther than `bound` (its dummy, then the closest free column
    /// seen) are left out, free ones lowering it.
    fn relax<A: Adjacency, const MULTI: bool, const CLAMP: bool>(
        &mut self,
        adj: &A,
        rows: &[RowNode],
        cols: &mut [ColNode],
        s: usize,
        base: f64,
        bound: &mut f64,
    ) {
        let Self {
            stamp,
            frontier,
            done,
            ..
        } = self;
        let (in_frontier, is_done) = (*stamp, *stamp + 1);
        let ps = if MULTI || CLAMP { rows[s].pot } else { 0.0 };
        let (idx, ws) = adj.slices(s);
        for (&t, &w) in idx.iter().zip(ws) {
            let n = &mut cols[t as usize];
            if n.mark == is_done {
                continue;
            }
            if MULTI && n.mate == s as u32 {
                // A family's own columns are as close as the family itself.
                if n.mark == in_frontier {
                    let k = n.pos as usize;
                    take(frontier, cols, k, is_done);
                } else {
                    n.mark = is_done;
                }
                done.push((base, t));
                continue;
            }
            let rc = -w - ps - n.pot;
            let d = base + if CLAMP { rc.max(0.0) } else { rc };
            if n.mark != in_frontier {
                // From the source, a column farther than its dummy or than a free column can
                // never be taken before the sink: it stays out of the frontier (it can still
                // enter it later, from a closer row).
                if !CLAMP {
                    if d > *bound {
                        continue;
                    }
                    if n.mate == NONE {
                        *bound = d;
                    }
                }
                n.mark = in_frontier;
                n.pos = frontier.len() as u32;
                n.pred = s as u32;
                frontier.push((d, t));
            } else {
                let entry = &mut frontier[n.pos as usize];
                if d < entry.0 {
                    entry.0 = d;
                    n.pred = s as u32;
                }
            }
        }
    }
}

/// Removes entry `k` of `frontier` and marks its column final (`is_done`).
fn take(frontier: &mut Vec<(f64, u32)>, cols: &mut [ColNode], k: usize, is_done: u32) {
    let (_, t) = frontier.swap_remove(k);
    if let Some(&(_, moved)) = frontier.get(k) {
        cols[moved as usize].pos = k as u32;
    }
    cols[t as usize].mark = is_done;
}

/// The first step of the search from `src`, on its own: the closest column of the source (ties
/// as in `augment`; a family's own columns left out). If it is free, or the source's dummy, the
/// search would stop there; this takes it, without touching the search buffers (the sink's
/// potential does not change). Most sources end here. Returns `None` if the closest column is
/// taken, and leaves everything as it was for `augment`.
fn assign_directly<A: Adjacency, const MULTI: bool>(
    adj: &A,
    rows: &mut [RowNode],
    cols: &mut [ColNode],
    src: usize,
) -> Option<Placed> {
    debug_assert!(MULTI || (rows[src].mate == NONE && rows[src].pot == 0.0));
    // A row is placed once, from potential 0 (a family, once per row it holds).
    let ps = if MULTI { rows[src].pot } else { 0.0 };
    // (distance, free, column) of the closest real column.
    let mut best = (f64::INFINITY, false, NONE);
    let (idx, ws) = adj.slices(src);
    for (&t, &w) in idx.iter().zip(ws) {
        let n = &cols[t as usize];
        if MULTI && n.mate == src as u32 {
            continue;
        }
        let d = -w - ps - n.pot;
        if d <= best.0 {
            let free = n.is_free();
            if d < best.0 || (free && !best.1) || (free == best.1 && t < best.2) {
                best = (d, free, t);
            }
        }
    }
    let (d, free, t) = best;
    let dd = (-ps).max(0.0);
    let (placed, delta) = if dd < d || (dd == d && !free) {
        if !MULTI {
            rows[src].mate = DUMMY;
        }
        (Placed::Dummy, dd)
    } else if free {
        rows[src].mate = t;
        cols[t as usize].mate = src as u32;
        (Placed::Column, d)
    } else {
        return None;
    };
    rows[src].pot += delta;
    if MULTI {
        // The family's other columns stay tight.
        for &c in idx {
            let n = &mut cols[c as usize];
            if n.mate == src as u32 && c != t {
                n.pot -= delta;
            }
        }
    }
    Some(placed)
}

/// Rows that count as alike for the price guess: the same columns in the same order, and
/// weights proportional within this relative tolerance (robots in the same place and state,
/// ready at different times, or told apart by the tie-break factor only).
const ALIKE: f64 = 1e-6;
/// `reduce_rows` makes at most this many bids per row of the graph, in all.
const REDUCE_BIDS: usize = 2;
/// The price guess runs when `edges^2 >= GUESS_FROM * rows` (see `Matcher::solve`).
const GUESS_FROM: f64 = 20_000.0;

/// Reusable solver: buffers live here so that solving allocates nothing once warm.
#[derive(Debug, Default)]
pub struct Matcher {
    rows: Vec<RowNode>,
    cols: Vec<ColNode>,
    search: Search,
    /// Per row: its family (see `find_families`), its weights' scale relative to the
    /// family's representative, and the profit `y = -u` the price guess expects for it.
    family_of: Vec<u32>,
    scale: Vec<f64>,
    profit: Vec<f64>,
    /// Per family: representative row, number of rows, key of the column list.
    rep: Vec<u32>,
    size: Vec<u32>,
    key: Vec<u64>,
    /// The rows grouped by family, each family's by decreasing scale; family `f`'s are
    /// `members[first[f]..first[f + 1]]`.
    members: Vec<u32>,
    first: Vec<u32>,
    /// Open-addressing table from key to family.
    table: Vec<u32>,
    /// The families as the sources of the price guess.
    families: Vec<RowNode>,
    /// The columns as the price guess left them, for a second start from it.
    guessed: Vec<ColNode>,
    /// Scratch: (weight, column) of the columns a family holds.
    held: Vec<(f64, u32)>,
    /// Scratch: the rows still to bid in `reduce_rows`.
    queue: Vec<u32>,
    result: Vec<Option<usize>>,
    /// The searches on a graph whose rows share their columns (`dense::shared_columns`).
    dense: dense::Dense,
    /// Whether the graph being solved has shared columns, so the searches run dense.
    shared: bool,
    /// Tests: guess prices always (`Some(true)`), never, or as `solve` decides (`None`).
    #[cfg(test)]
    guess_mode: Option<bool>,
    /// Tests: `false` keeps the sparse searches on every graph.
    #[cfg(test)]
    dense_mode: Option<bool>,
}

impl Matcher {
    pub fn new() -> Self {
        Self::default()
    }

    /// Sizes every buffer for graphs of up to `rows` rows and `cols` columns (any number of
    /// edges): solving such a graph then allocates nothing.
    pub fn reserve(&mut self, rows: usize, cols: usize) {
        reserve_total(&mut self.rows, rows);
        reserve_total(&mut self.cols, cols);
        reserve_total(&mut self.guessed, cols);
        self.search.start_phase(rows, cols);
        for v in [
            &mut self.family_of,
            &mut self.rep,
            &mut self.size,
            &mut self.members,
        ] {
            reserve_total(v, rows);
        }
        reserve_total(&mut self.table, table_len(rows));
        reserve_total(&mut self.first, rows + 1);
        reserve_total(&mut self.scale, rows);
        reserve_total(&mut self.profit, rows);
        reserve_total(&mut self.key, rows);
        reserve_total(&mut self.families, rows);
        reserve_total(&mut self.held, cols);
        reserve_total(&mut self.queue, rows * (REDUCE_BIDS + 1));
        reserve_total(&mut self.result, rows);
        self.dense.reserve(rows, cols);
    }

    /// Solves max weight matching; returns, per row, the matched column or None.
    pub fn solve(&mut self, g: &Bigraph) -> &[Option<usize>] {
        // Rows with few edges make short searches anyway: the guess would cost more than it
        // saves (a search costs up to rows x degree, the guess about the number of edges).
        let worth = (g.num_edges() as f64).powi(2) >= GUESS_FROM * g.rows() as f64;
        #[cfg(test)]
        let worth = self.guess_mode.unwrap_or(worth);
        // Whichever way this solve goes, a solver warm on a shape allocates nothing for it.
        self.begin(g);
        self.cols.clear();
        if worth && self.find_families(g) {
            self.guess_prices(g);
            self.guessed.clear();
            self.guessed.extend_from_slice(&self.cols);
            self.reduce_rows(g);
            if self.assign_rest_checked(g) {
                return self.finish();
            }
            // A guessed price was left on a free column: the guess alone (kept, as it is a
            // function of the graph only), then zero.
            self.cols.clear();
            self.cols.extend_from_slice(&self.guessed);
            if self.assign_checked(g) {
                return self.finish();
            }
        }
        self.assign_from_zero(g)
    }

    /// Solves max weight matching from zero prices, without the price guess (for graphs whose
    /// rows are not alike robots, where the guess finds no families and only costs time).
    pub fn solve_from_zero(&mut self, g: &Bigraph) -> &[Option<usize>] {
        self.begin(g);
        self.assign_from_zero(g)
    }

    /// Places every row from the column potentials in `self.cols`; returns whether the result
    /// is optimal. It is unless a column with a potential `< 0` (a price) is left free: the
    /// potential of a free column must be 0.
    fn assign_checked(&mut self, g: &Bigraph) -> bool {
        self.assign_rows(g);
        !self.cols.iter().any(|n| n.is_free() && n.pot < 0.0)
    }

    /// Places the rows `reduce_rows` left unplaced, in order; returns whether the result is
    /// optimal (as `assign_checked`).
    fn assign_rest_checked(&mut self, g: &Bigraph) -> bool {
        if self.shared {
            self.dense.place_rest(g, &mut self.rows, &mut self.cols);
            return !self.cols.iter().any(|n| n.is_free() && n.pot < 0.0);
        }
        self.search.start_phase(g.rows(), g.cols());
        for row in 0..g.rows() {
            if self.rows[row].mate == NONE {
                self.search
                    .place::<_, false>(g, &mut self.rows, &mut self.cols, row);
            }
        }
        !self.cols.iter().any(|n| n.is_free() && n.pot < 0.0)
    }

    /// Places every row from zero column potentials, which is always right.
    fn assign_from_zero(&mut self, g: &Bigraph) -> &[Option<usize>] {
        self.cols.clear();
        self.cols.resize(g.cols(), ColNode::fresh(0.0));
        self.assign_rows(g);
        self.finish()
    }

    /// Tests: `solve` from the column potentials `v` (all `<= 0`) instead of guessed ones.
    #[cfg(test)]
    fn solve_from(&mut self, g: &Bigraph, v: &[f64]) -> &[Option<usize>] {
        assert!(v.len() == g.cols() && v.iter().all(|&v| v <= 0.0));
        self.begin(g);
        self.cols.clear();
        self.cols.extend(v.iter().map(|&v| ColNode::fresh(v)));
        if self.assign_checked(g) {
            return self.finish();
        }
        self.assign_from_zero(g)
    }

    /// The matching of the last `assign_rows`, per row.
    fn finish(&mut self) -> &[Option<usize>] {
        self.result.clear();
        self.result.extend(self.rows.iter().map(|n| {
            debug_assert!(n.mate != NONE);
            (n.mate < DUMMY).then_some(n.mate as usize)
        }));
        &self.result
    }

    /// Processes every row in order, from the column potentials in `self.cols`.
    fn assign_rows(&mut self, g: &Bigraph) {
        self.rows.clear();
        self.rows.resize(g.rows(), RowNode::FRESH);
        if self.shared {
            self.dense.place_rest(g, &mut self.rows, &mut self.cols);
            return;
        }
        self.search.start_phase(g.rows(), g.cols());
        for row in 0..g.rows() {
            self.search
                .place::<_, false>(g, &mut self.rows, &mut self.cols, row);
        }
    }

    /// Tests: a solver that takes the dense searches on shared-columns graphs (`true`, as
    /// `new`) or never (`false`).
    #[cfg(test)]
    pub(crate) fn with_dense(on: bool) -> Self {
        Self {
            dense_mode: Some(on),
            ..Self::default()
        }
    }

    /// Tests: whether `g` is a graph the dense searches take.
    #[cfg(test)]
    pub(crate) fn has_shared_columns(g: &Bigraph) -> bool {
        dense::shared_columns(g)
    }

    /// Readies a solve of `g`: the buffers sized for it, and whether its searches run dense.
    fn begin(&mut self, g: &Bigraph) {
        self.reserve(g.rows(), g.cols());
        self.shared = self.dense_wanted() && dense::shared_columns(g);
    }

    /// Whether shared-columns graphs take the dense searches (always, but in tests that
    /// compare them with the sparse ones).
    fn dense_wanted(&self) -> bool {
        #[cfg(test)]
        if let Some(on) = self.dense_mode {
            return on;
        }
        true
    }

    /// Total weight of the last matching returned by `solve` on `g`.
    pub fn total(&self, g: &Bigraph) -> f64 {
        self.result
            .iter()
            .enumerate()
            .filter_map(|(r, c)| c.and_then(|c| g.weight(r, c)))
            .sum()
    }
}

/// The key of a row for `find_families`: its number of edges, three of its columns, and the
/// ratio of its last weight to its first to about 1e-5 (alike rows straddling a rounding
/// boundary merely stay apart).
fn family_key(idx: &[u32], ws: &[f64]) -> u64 {
    let mut h = idx.len() as u64;
    if let (Some(&first), Some(&w0), Some(&w1)) = (idx.first(), ws.first(), ws.last()) {
        let ratio = if w0 > 0.0 { w1 / w0 } else { 0.0 };
        for x in [
            u64::from(first),
            u64::from(idx[idx.len() / 2]),
            u64::from(idx[idx.len() - 1]),
            ratio.to_bits() >> 36,
        ] {
            h = (h ^ x).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    h ^ (h >> 29)
}

/// If `row` has the columns of `rep`, in the same order, and weights `a` times those of `rep`
/// within `ALIKE` for some `a > 0`, returns `a`.
fn proportion(rep: (&[u32], &[f64]), row: (&[u32], &[f64])) -> Option<f64> {
    let ((rep_idx, rep_ws), (idx, ws)) = (rep, row);
    if rep_ws.len() != ws.len() {
        return None;
    }
    let a = match rep_ws.iter().position(|&w| w != 0.0) {
        Some(k) => ws[k] / rep_ws[k],
        None => 1.0,
    };
    // Weights first: they tell rows apart sooner than columns do.
    let alike = a > 0.0
        && a.is_finite()
        && rep_ws.iter().zip(ws).all(|(&b, &w)| {
            let b = a * b;
            (w - b).abs() <= ALIKE * w.abs().max(b.abs())
        })
        && rep_idx == idx;
    alike.then_some(a)
}

/// Size of the family table for `rows` rows: a power of two, at most half full.
fn table_len(rows: usize) -> usize {
    (2 * rows).next_power_of_two().max(1)
}

/// Makes the capacity of `v` at least `total` (`Vec::reserve` counts from the length).
fn reserve_total<T>(v: &mut Vec<T>, total: usize) {
    v.reserve(total.saturating_sub(v.len()));
}

/// Exhaustive search, for tests and checks: (best total, one optimal matching).
/// Exponential; small graphs only.
pub fn brute_force(g: &Bigraph) -> (f64, Vec<Option<usize>>) {
    fn go(
        g: &Bigraph,
        row: usize,
        used: &mut [bool],
        cur: &mut Vec<Option<usize>>,
        acc: f64,
        best: &mut (f64, Vec<Option<usize>>),
    ) {
        if row == g.rows() {
            if acc > best.0 {
                *best = (acc, cur.clone());
            }
            return;
        }
        cur.push(None);
        go(g, row + 1, used, cur, acc, best);
        cur.pop();
        for (c, w) in g.edges(row) {
            if !used[c] {
                used[c] = true;
                cur.push(Some(c));
                go(g, row + 1, used, cur, acc + w, best);
                cur.pop();
                used[c] = false;
            }
        }
    }
    let mut best = (0.0, vec![None; g.rows()]);
    let mut used = vec![false; g.cols()];
    let mut cur = Vec::with_capacity(g.rows());
    go(g, 0, &mut used, &mut cur, 0.0, &mut best);
    best
}

/// Total weight of a matching, or `None` if it is not a matching of `g`: wrong length, a missing
/// edge, or a column used twice. A checker for tests.
pub fn total_weight(g: &Bigraph, m: &[Option<usize>]) -> Option<f64> {
    if m.len() != g.rows() {
        return None;
    }
    let mut used = vec![false; g.cols()];
    let mut total = 0.0;
    for (r, c) in m.iter().enumerate() {
        if let Some(c) = *c {
            if c >= g.cols() || used[c] {
                return None;
            }
            used[c] = true;
            total += g.weight(r, c)?;
        }
    }
    Some(total)
}

mod dense;
mod guess;
#[cfg(test)]
mod tests;
