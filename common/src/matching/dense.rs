//! The searches of `Matcher` on a graph whose rows all have the same columns, in the same
//! increasing order: the start of every episode, where all robots are at the depot and each
//! row keeps the same heaviest edges. The graph is then a dense `rows x m` matrix on its `m`
//! columns, and the shortest augmenting path searches run over contiguous arrays indexed by
//! the column's place in that list: a relaxation is one pass over a row's weights that also
//! finds the smallest tentative distance, and the choice of the next column one pass over the
//! tentative distances for the lowest place at it (a free one first): loops without
//! indirection or frontier bookkeeping.
//!
//! The searches are those of `Search::place` step for step: the same distances by the same
//! expressions, the same order of the rows, the same ties (smallest distance, then a free
//! column, then the lowest index, the dummy after every real column), the same potentials.
//! So they give the same matching as the sparse searches bit for bit (checked by the tests
//! on every decision of whole episodes and on random graphs with ties); only the work
//! differs. A column outside the list has no edge and is never touched.

use super::*;

/// Marks a column made final in the current search in `Dense::open`: no distance is smaller
/// than it (`d < NaN` is false, so a relaxation never reopens it) and the choice of the next
/// column skips it (`NaN < x` is false too).
const FINAL: f64 = f64::NAN;

/// The columns' state of the dense searches, by place in the shared column list.
#[derive(Debug, Default)]
pub(super) struct Dense {
    /// Potential `v` of each column.
    pot: Vec<f64>,
    /// Matched row of each column, or `NONE`.
    mate: Vec<u32>,
    /// Tentative distance of a column in the current search's frontier, `INFINITY` if not
    /// reached, `FINAL` once final.
    open: Vec<f64>,
    /// Row from which a reached column was last relaxed (64 bits wide, as the distances,
    /// so that the relaxation's selects vectorise).
    pred: Vec<u64>,
    /// Columns made final in the current search: (distance, place).
    done: Vec<(f64, u32)>,
    /// Rows scanned by the current search: (distance, row).
    scanned: Vec<(f64, u32)>,
}

/// Whether every row of `g` has the same columns as row 0, strictly increasing (so a place
/// in the list orders columns as their indices do), and there are at least two rows.
pub(super) fn shared_columns(g: &Bigraph) -> bool {
    if g.rows() < 2 {
        return false;
    }
    let first = g.slices(0).0;
    !first.is_empty()
        && first.windows(2).all(|p| p[0] < p[1])
        && (1..g.rows()).all(|r| g.slices(r).0 == first)
}

impl Dense {
    /// Sizes every buffer for `rows` rows and `m` shared columns.
    pub(super) fn reserve(&mut self, rows: usize, m: usize) {
        reserve_total(&mut self.pot, m);
        reserve_total(&mut self.mate, m);
        reserve_total(&mut self.open, m);
        reserve_total(&mut self.pred, m);
        reserve_total(&mut self.done, m);
        reserve_total(&mut self.scanned, rows);
    }

    /// Places every row of `rows` still `NONE`, in order, from the state in `rows` and `cols`
    /// (global indices; a placed row's mate is a column of the list or `DUMMY`), and writes
    /// the result back there. `g` has shared columns (`shared_columns`).
    pub(super) fn place_rest(&mut self, g: &Bigraph, rows: &mut [RowNode], cols: &mut [ColNode]) {
        let list = g.slices(0).0;
        let m = list.len();
        self.pot.clear();
        self.mate.clear();
        self.pot.extend(list.iter().map(|&t| cols[t as usize].pot));
        self.mate
            .extend(list.iter().map(|&t| cols[t as usize].mate));
        self.open.clear();
        self.open.resize(m, f64::INFINITY);
        self.pred.clear();
        self.pred.resize(m, u64::from(NONE));
        // Rows hold places from here on.
        for r in rows.iter_mut() {
            if r.mate < DUMMY {
                r.mate = place_of(list, r.mate);
            }
        }
        for row in 0..rows.len() {
            if rows[row].mate == NONE && !self.assign_directly(g, rows, row) {
                self.augment(g, rows, row);
            }
        }
        for r in rows.iter_mut() {
            if r.mate < DUMMY {
                r.mate = list[r.mate as usize];
            }
        }
        for (j, &t) in list.iter().enumerate() {
            let n = &mut cols[t as usize];
            n.pot = self.pot[j];
            n.mate = self.mate[j];
        }
    }

    /// `assign_directly` of the sparse searches: if the closest column of fresh row `src` is
    /// free, or its dummy, takes it and returns true.
    fn assign_directly(&mut self, g: &Bigraph, rows: &mut [RowNode], src: usize) -> bool {
        let ws = g.slices(src).1;
        // Distances `-w - 0 - v` (a fresh row's potential is 0), as the sparse search.
        let best = min_over(ws, &self.pot, |w, v| -w - 0.0 - v);
        let (d, free, j) = match best {
            Some(d) => {
                let dists = ws.iter().zip(&self.pot).map(|(&w, &v)| -w - 0.0 - v);
                let (j, free) = self.first_at(dists, d);
                (d, free, j)
            }
            None => (f64::INFINITY, false, NONE),
        };
        let dd = (-0.0f64).max(0.0);
        let delta = if dd < d || (dd == d && !free) {
            rows[src].mate = DUMMY;
            dd
        } else if free {
            rows[src].mate = j;
            self.mate[j as usize] = src as u32;
            d
        } else {
            return false;
        };
        rows[src].pot += delta;
        true
    }

    /// The lowest place whose distance (from `dists`, by place) is `d`, a free one first:
    /// (place, free); `NONE` if none is.
    fn first_at(&self, dists: impl Iterator<Item = f64>, d: f64) -> (u32, bool) {
        let mut taken = NONE;
        for (j, o) in dists.enumerate() {
            if o == d {
                if self.mate[j] == NONE {
                    return (j as u32, true);
                }
                if taken == NONE {
                    taken = j as u32;
                }
            }
        }
        (taken, false)
    }

    /// `Search::augment` without families: one Dijkstra from `src`, the potentials, the
    /// augmentation.
    fn augment(&mut self, g: &Bigraph, rows: &mut [RowNode], src: usize) {
        debug_assert!(self.done.is_empty() && self.scanned.is_empty());
        let mut dummy = (0.0, src as u32);
        self.scanned.push((0.0, src as u32));
        let mut closest = self.relax::<false>(g, rows, src, 0.0);
        let mut min_val;
        let sink: Option<u32> = loop {
            // The closest frontier column: smallest distance, then free, then lowest place.
            let d = closest;
            let (j, free) = if d < f64::INFINITY {
                self.first_at(self.open.iter().copied(), d)
            } else {
                (NONE, false)
            };
            if j == NONE || dummy.0 < d || (dummy.0 == d && !free) {
                min_val = dummy.0;
                break None;
            }
            self.open[j as usize] = FINAL;
            min_val = d;
            self.done.push((d, j));
            if free {
                break Some(j);
            }
            let s = self.mate[j as usize] as usize;
            self.scanned.push((d, s as u32));
            let dd = min_val + (-rows[s].pot).max(0.0);
            if dd < dummy.0 || (dd == dummy.0 && (s as u32) < dummy.1) {
                dummy = (dd, s as u32);
            }
            closest = self.relax::<true>(g, rows, s, min_val);
        };

        for &(d, s) in &self.scanned {
            rows[s as usize].pot += min_val - d;
        }
        for &(d, j) in &self.done {
            self.pot[j as usize] -= min_val - d;
        }

        let mut next = match sink {
            Some(j) => j,
            None => {
                let s = dummy.1 as usize;
                let was = rows[s].mate;
                rows[s].mate = DUMMY;
                if s == src {
                    NONE
                } else {
                    was
                }
            }
        };
        while next != NONE {
            let s = self.pred[next as usize] as usize;
            self.mate[next as usize] = s as u32;
            if s == src {
                rows[s].mate = next;
                break;
            }
            let prev = rows[s].mate;
            debug_assert!(prev < DUMMY);
            rows[s].mate = next;
            next = prev;
        }
        self.open.fill(f64::INFINITY);
        self.done.clear();
        self.scanned.clear();
    }

    /// Relaxes the columns from row `s` at distance `base` (`Search::relax` without families;
    /// the source, without `CLAMP`, from potential 0, and without the bound, which leaves out
    /// only columns the search can never take before its sink); returns the smallest
    /// tentative distance of the frontier after it (`INFINITY` if the frontier is empty),
    /// found in the same pass over four lanes.
    fn relax<const CLAMP: bool>(
        &mut self,
        g: &Bigraph,
        rows: &[RowNode],
        s: usize,
        base: f64,
    ) -> f64 {
        let ps = if CLAMP { rows[s].pot } else { 0.0 };
        let ws = g.slices(s).1;
        let s = s as u64;
        let m = ws.len();
        let (ws, pot) = (&ws[..m], &self.pot[..m]);
        let (open, pred) = (&mut self.open[..m], &mut self.pred[..m]);
        let mut dist = [f64::INFINITY; LANES];
        let mut wc = ws.chunks_exact(LANES);
        let mut vc = pot.chunks_exact(LANES);
        let mut oc = open.chunks_exact_mut(LANES);
        let mut pc = pred.chunks_exact_mut(LANES);
        for (((w, v), o), p) in (&mut wc).zip(&mut vc).zip(&mut oc).zip(&mut pc) {
            for l in 0..LANES {
                let rc = -w[l] - ps - v[l];
                let d = base + if CLAMP { rc.max(0.0) } else { rc };
                // A final column's `FINAL` never compares.
                let closer = d < o[l];
                let nv = if closer { d } else { o[l] };
                o[l] = nv;
                p[l] = if closer { s } else { p[l] };
                dist[l] = if nv < dist[l] { nv } else { dist[l] };
            }
        }
        for (((&w, &v), o), p) in wc
            .remainder()
            .iter()
            .zip(vc.remainder())
            .zip(oc.into_remainder())
            .zip(pc.into_remainder())
        {
            let rc = -w - ps - v;
            let d = base + if CLAMP { rc.max(0.0) } else { rc };
            let closer = d < *o;
            let nv = if closer { d } else { *o };
            *o = nv;
            *p = if closer { s } else { *p };
            dist[0] = if nv < dist[0] { nv } else { dist[0] };
        }
        dist.iter()
            .fold(f64::INFINITY, |a, &b| if b < a { b } else { a })
    }
}

/// Lanes of the dense loops.
const LANES: usize = 4;

/// The place of global column `t` in the increasing `list`.
fn place_of(list: &[u32], t: u32) -> u32 {
    match list.binary_search(&t) {
        Ok(j) => j as u32,
        Err(_) => unreachable!("a row of a shared-columns graph holds column {t} off its list"),
    }
}

/// The smallest `f(w_j, v_j)`, or `None` for no columns.
fn min_over(ws: &[f64], vs: &[f64], f: impl Fn(f64, f64) -> f64) -> Option<f64> {
    let mut lanes = [f64::INFINITY; 4];
    let (wc, vc) = (ws.chunks_exact(4), vs.chunks_exact(4));
    let (wr, vr) = (wc.remainder(), vc.remainder());
    for (w, v) in wc.zip(vc) {
        for l in 0..4 {
            let d = f(w[l], v[l]);
            lanes[l] = if d < lanes[l] { d } else { lanes[l] };
        }
    }
    for (&w, &v) in wr.iter().zip(vr) {
        let d = f(w, v);
        lanes[0] = if d < lanes[0] { d } else { lanes[0] };
    }
    (!ws.is_empty()).then(|| {
        lanes
            .iter()
            .fold(f64::INFINITY, |a, &b| if b < a { b } else { a })
    })
}
