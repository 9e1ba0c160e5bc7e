//! The starting prices of `Matcher::solve`: families of alike rows, each solved as one source,
//! and column reduction (see the module documentation, "Starting prices").

use super::*;

impl Matcher {
    /// Groups alike rows (see `ALIKE`) into families, numbered in order of first row, and
    /// fills `members` / `first`, each family represented by its row of smallest scale (in
    /// the family problem of `guess_prices`, a family's rows compete for their last columns
    /// at about that scale). Returns whether some family holds more than one row.
    pub(super) fn find_families(&mut self, g: &Bigraph) -> bool {
        let rows = g.rows();
        self.family_of.clear();
        self.scale.clear();
        self.rep.clear();
        self.size.clear();
        self.key.clear();
        self.table.clear();
        self.table.resize(table_len(rows), NONE);
        let mask = self.table.len() - 1;
        for r in 0..rows {
            let (idx, ws) = g.slices(r);
            let key = family_key(idx, ws);
            let mut slot = (key as usize) & mask;
            let (family, scale) = loop {
                let f = self.table[slot];
                if f == NONE {
                    let f = self.rep.len() as u32;
                    self.table[slot] = f;
                    self.rep.push(r as u32);
                    self.size.push(0);
                    self.key.push(key);
                    break (f, 1.0);
                }
                if self.key[f as usize] == key {
                    let rep = g.slices(self.rep[f as usize] as usize);
                    if let Some(a) = proportion(rep, (idx, ws)) {
                        break (f, a);
                    }
                }
                slot = (slot + 1) & mask;
            };
            self.family_of.push(family);
            self.scale.push(scale);
            self.size[family as usize] += 1;
        }
        let families = self.rep.len();
        if families == rows {
            return false;
        }

        let (family_of, scale) = (&self.family_of, &self.scale);
        self.members.clear();
        self.members.extend(0..rows as u32);
        self.members.sort_unstable_by(|&a, &b| {
            let (a, b) = (a as usize, b as usize);
            family_of[a]
                .cmp(&family_of[b])
                .then(scale[b].total_cmp(&scale[a]))
                .then(a.cmp(&b))
        });
        self.first.clear();
        self.first.push(0);
        for f in 0..families {
            let (start, end) = (self.first[f], self.first[f] + self.size[f]);
            self.first.push(end);
            let members = &self.members[start as usize..end as usize];
            let rep = members[members.len() - 1] as usize;
            self.rep[f] = rep as u32;
            let base = self.scale[rep];
            // Scales become relative to the representative, and those equal within `ALIKE`
            // exactly equal, so that those rows expect equal profits: the guess must not tell
            // them apart beyond the tie-break.
            let mut head = f64::NAN;
            for &m in members {
                let a = self.scale[m as usize] / base;
                // NaN never compares: the first row sets the first value.
                let same = (head - a).abs() <= ALIKE * head;
                if !same {
                    head = a;
                }
                self.scale[m as usize] = head;
            }
        }
        true
    }

    /// Initial column potentials from a cheaper problem where alike rows are merged. Any
    /// `v <= 0` is a valid start; these make the searches of `assign_rows` short. Leaves
    /// `self.cols` ready for `assign_rows`.
    ///
    /// 1. Each family becomes one source with as many units as rows and its representative's
    ///    weights: a transportation problem, solved exactly.
    /// 2. Within a family, whose weights are one vector scaled per row, the optimum gives the
    ///    heavier columns to the larger scales; that and the family's dual give each row an
    ///    expected profit `y` (the closed form of a rank-one assignment).
    /// 3. Column reduction then prices each column the families hold,
    ///    `v_j = min(0, min_i (y_i - w_ij))`, consistently down to the tie-break level; the
    ///    others keep `v = 0`.
    pub(super) fn guess_prices(&mut self, g: &Bigraph) {
        let (rows, cols) = (g.rows(), g.cols());
        let families = self.rep.len();
        self.cols.resize(cols, ColNode::fresh(0.0));
        self.families.clear();
        self.families.resize(families, RowNode::FRESH);
        self.search.start_phase(families, cols);
        let adj = ByRep { g, rep: &self.rep };
        for (f, &units) in self.size.iter().enumerate() {
            for _ in 0..units {
                let placed =
                    self.search
                        .place::<_, true>(&adj, &mut self.families, &mut self.cols, f);
                // Nothing changed but this family's potential: its other rows would follow.
                if placed == Placed::Dummy {
                    break;
                }
            }
        }
        self.family_profits(g);

        // Column reduction; `pot = +inf` marks the columns to price.
        for n in self.cols.iter_mut() {
            *n = ColNode::fresh(if n.is_free() { 0.0 } else { f64::INFINITY });
        }
        for r in 0..rows {
            let y = self.profit[r];
            let (idx, ws) = g.slices(r);
            for (&c, &w) in idx.iter().zip(ws) {
                let n = &mut self.cols[c as usize];
                if n.pot != 0.0 {
                    n.pot = n.pot.min(y - w);
                }
            }
        }
        for n in self.cols.iter_mut() {
            n.pot = n.pot.min(0.0);
        }
    }

    /// The expected profit of every row from the solved family problem (step 2 of
    /// `guess_prices`).
    pub(super) fn family_profits(&mut self, g: &Bigraph) {
        self.profit.clear();
        self.profit.resize(g.rows(), 0.0);
        for f in 0..self.rep.len() {
            let y = -self.families[f].pot;
            let (idx, ws) = g.slices(self.rep[f] as usize);
            self.held.clear();
            self.held.extend(
                idx.iter()
                    .zip(ws)
                    .filter(|(&c, _)| self.cols[c as usize].mate == f as u32)
                    .map(|(&c, &w)| (w, c)),
            );
            self.held
                .sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            let members = &self.members[self.first[f] as usize..self.first[f + 1] as usize];
            // Rank-one duals from the lightest held column up: `z_k = a_k (b_k - b_{k+1}) +
            // z_{k+1}` with `b` the representative's weights, `a` the scales and the family's
            // dual `y` as the weight past the last one, and `y_k = a_k b_k - z_k`. Rows past
            // the held columns went to their dummies: `y = 0` then, and their profit 0.
            let mut z = 0.0;
            let mut next = y;
            for (k, &(b, _)) in self.held.iter().enumerate().rev() {
                let Some(&m) = members.get(k) else {
                    continue;
                };
                let a = self.scale[m as usize];
                z += a * (b - next).max(0.0);
                self.profit[m as usize] = a * b - z;
                next = b;
            }
        }
    }

    /// A start for the searches below the level the family guess sees (the tie-break, which
    /// tells alike rows apart by about 1e-9 of their weight): the augmenting row reduction of
    /// Jonker and Volgenant, an auction without epsilon, from the guessed potentials. Each
    /// unplaced row takes its closest column (its dummy, at 0, if no column is closer) and
    /// lowers that column's potential until the row's second closest is as close, whose
    /// distance becomes the row's potential; the column's previous holder bids again. At most
    /// `REDUCE_BIDS` bids per row on average (`rows * REDUCE_BIDS` in all).
    ///
    /// What it leaves is a state of the searches: every reduced cost of a placed row is
    /// `>= 0` (its second closest set its potential, and columns' potentials only go down),
    /// its own column's is 0, and a dummy's is `-u >= 0`; the rows it leaves unplaced are
    /// fresh. A column it priced holds a row from then on. `assign_rest` places the others.
    pub(super) fn reduce_rows(&mut self, g: &Bigraph) {
        let rows = g.rows();
        self.rows.clear();
        self.rows.resize(rows, RowNode::FRESH);
        self.queue.clear();
        self.queue.extend(0..rows as u32);
        let budget = rows * REDUCE_BIDS;
        let mut k = 0;
        while k < self.queue.len() && k < budget {
            let i = self.queue[k] as usize;
            k += 1;
            // The closest two (distance, column) of row i, its dummy a column at 0 that
            // wins ties.
            let (mut d1, mut j1) = (0.0, DUMMY);
            let (mut d2, mut j2) = (f64::INFINITY, NONE);
            let (idx, ws) = g.slices(i);
            for (&t, &w) in idx.iter().zip(ws) {
                let d = -w - self.cols[t as usize].pot;
                if d < d1 {
                    (d2, j2) = (d1, j1);
                    (d1, j1) = (d, t);
                } else if d < d2 {
                    (d2, j2) = (d, t);
                }
            }
            if j1 == DUMMY {
                self.rows[i] = RowNode {
                    pot: 0.0,
                    mate: DUMMY,
                };
                continue;
            }
            let mut take = j1;
            if d2 > d1 {
                self.cols[j1 as usize].pot -= d2 - d1;
            } else if !self.cols[j1 as usize].is_free() && j2 < DUMMY {
                // As close as a taken column: take the other, displacing no one if free.
                take = j2;
            }
            let prev = self.cols[take as usize].mate;
            self.cols[take as usize].mate = i as u32;
            self.rows[i] = RowNode {
                pot: d2,
                mate: take,
            };
            if prev != NONE {
                self.rows[prev as usize] = RowNode::FRESH;
                self.queue.push(prev);
            }
        }
    }
}
