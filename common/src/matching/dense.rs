//! The searches of `Matcher` on a graph whose rows all have the same columns, in the same
//! increasing order: the start of every episode, where all robots are at the depot and each
//! row keeps the same heaviest edges. The graph is then a dense `rows x m` matrix on its `m`
//! columns, and the shortest augmenting path searches run over contiguous arrays indexed by
//! the column's place in that list: a relaxation is one pass over a row's weights that also
//! finds the next column (the smallest tentative distance, a free column first, then the
//! lowest place, by one key per place): a loop without indirection or frontier bookkeeping,
//! run in AVX2 instructions where the CPU has them (`Kernel`).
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

/// Added to a matched column's place in `Dense::tie`: every free place's key is below it.
const TAKEN: i64 = 1 << 32;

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
    /// The tie key of each place: the place, plus `TAKEN` once the column is matched (so the
    /// least key at a distance is its free column of lowest place, else its lowest place).
    tie: Vec<i64>,
    /// Row from which a reached column was last relaxed (64 bits wide, as the distances,
    /// so that the relaxation's selects vectorise).
    pred: Vec<u64>,
    /// The relaxation's instructions, chosen for this CPU.
    kernel: Kernel,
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
        self.kernel = Kernel::best();
        reserve_total(&mut self.pot, m);
        reserve_total(&mut self.mate, m);
        reserve_total(&mut self.open, m);
        reserve_total(&mut self.tie, m);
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
        self.tie.clear();
        self.tie.extend(self.mate.iter().enumerate().map(|(j, &r)| {
            if r == NONE {
                j as i64
            } else {
                TAKEN | j as i64
            }
        }));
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
            self.set_mate(j as usize, src as u32);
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
            let (d, key) = closest;
            let (j, free) = if d < f64::INFINITY {
                ((key & (TAKEN - 1)) as u32, key < TAKEN)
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
            self.set_mate(next as usize, s as u32);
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
    /// only columns the search can never take before its sink); returns the closest frontier
    /// column after it: its distance (`INFINITY` if the frontier is empty) and its `tie` key,
    /// the least among the columns at that distance (a free one first, then the lowest
    /// place), as `first_at` would choose; found in the same pass (the AVX2 kernel) or in a
    /// second one over the distances (the portable loop).
    fn relax<const CLAMP: bool>(
        &mut self,
        g: &Bigraph,
        rows: &[RowNode],
        s: usize,
        base: f64,
    ) -> (f64, i64) {
        let ps = if CLAMP { rows[s].pot } else { 0.0 };
        let ws = g.slices(s).1;
        let m = ws.len();
        let lanes = Lanes {
            ws: &ws[..m],
            pot: &self.pot[..m],
            tie: &self.tie[..m],
            open: &mut self.open[..m],
            pred: &mut self.pred[..m],
        };
        self.kernel.relax::<CLAMP>(lanes, s as u64, ps, base)
    }

    /// Matches place `j` to `row`, which marks it taken in `tie`.
    fn set_mate(&mut self, j: usize, row: u32) {
        self.mate[j] = row;
        self.tie[j] = TAKEN | j as i64;
    }
}

/// Which instructions run a relaxation: the widest this CPU has. All give the same results
/// (`the_relaxation_kernels_agree`).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(super) enum Kernel {
    /// Plain Rust over `LANES` lanes (any CPU).
    #[default]
    Portable,
    /// AVX2: four f64 lanes per instruction.
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Kernel {
    /// The widest kernel this CPU runs (the features are detected once per process).
    pub(super) fn best() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                return Kernel::Avx2;
            }
        }
        Kernel::Portable
    }

    /// The kernels this CPU runs, narrowest first (tests).
    #[cfg(test)]
    pub(super) fn available() -> Vec<Kernel> {
        #[allow(unused_mut)]
        let mut all = vec![Kernel::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                all.push(Kernel::Avx2);
            }
        }
        all
    }

    /// `Dense::relax` over `l`, from row `s` with potential `ps` at distance `base`.
    #[allow(unsafe_code)]
    fn relax<const CLAMP: bool>(self, l: Lanes<'_>, s: u64, ps: f64, base: f64) -> (f64, i64) {
        match self {
            // The feature is checked here (a cached flag), not only where the kernel was
            // chosen, so that no value of `Kernel` can run instructions the CPU lacks.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2
                if l.ws.len() >= AVX2_FROM && std::arch::is_x86_feature_detected!("avx2") =>
            {
                // SAFETY: the CPU has AVX2, the only requirement of `relax_avx2`.
                unsafe { relax_avx2::<CLAMP>(l, s, ps, base) }
            }
            _ => relax_lanes::<CLAMP>(l, s, ps, base),
        }
    }
}

/// The arrays one relaxation reads and writes, by place.
struct Lanes<'a> {
    ws: &'a [f64],
    pot: &'a [f64],
    tie: &'a [i64],
    open: &'a mut [f64],
    pred: &'a mut [u64],
}

/// `relax_lanes` in AVX2 intrinsics: four f64 lanes per instruction, the same arithmetic
/// (the same operations in the same order, each rounded as Rust rounds it: no fused
/// multiply-add), the same comparisons and the same selects, so the same distances, rows and
/// closest column as `relax_lanes` (checked by `the_relaxation_kernels_agree`;
/// only the sign of a zero distance may differ, which no comparison sees).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
fn relax_avx2<const CLAMP: bool>(l: Lanes<'_>, s: u64, ps: f64, base: f64) -> (f64, i64) {
    use std::arch::x86_64::*;
    let Lanes {
        ws,
        pot,
        tie,
        open,
        pred,
    } = l;
    let m = ws.len();
    assert!(pot.len() == m && tie.len() == m && open.len() == m && pred.len() == m);
    let n = m / LANES * LANES;
    let sign = _mm256_set1_pd(-0.0);
    let (psv, basev, zero) = (
        _mm256_set1_pd(ps),
        _mm256_set1_pd(base),
        _mm256_setzero_pd(),
    );
    let sv = _mm256_castsi256_pd(_mm256_set1_epi64x(s as i64));
    // One chunk of LANES columns from place c into running minimum (dist, key).
    let step =
        |c: usize, open: &mut [f64], pred: &mut [u64], dist: &mut __m256d, key: &mut __m256i| {
            debug_assert!(c + LANES <= m);
            // SAFETY: c + LANES <= m, the length of every slice (asserted above, and by the
            // callers' bounds); unaligned loads and stores of plain f64 / 64-bit integers.
            let (w, v, o, p, t) = unsafe {
                (
                    _mm256_loadu_pd(ws.as_ptr().add(c)),
                    _mm256_loadu_pd(pot.as_ptr().add(c)),
                    _mm256_loadu_pd(open.as_ptr().add(c)),
                    _mm256_loadu_pd(pred.as_ptr().add(c).cast::<f64>()),
                    _mm256_loadu_si256(tie.as_ptr().add(c).cast::<__m256i>()),
                )
            };
            // -w - ps - v, left to right.
            let rc = _mm256_sub_pd(_mm256_sub_pd(_mm256_xor_pd(w, sign), psv), v);
            let rc = if CLAMP { _mm256_max_pd(rc, zero) } else { rc };
            let d = _mm256_add_pd(basev, rc);
            // d < o: false when o is `FINAL` (NaN), as in `relax_lanes`; `min_pd(d, o)` is
            // exactly `if d < o { d } else { o }` (and, unlike a blend of the loaded value, is
            // not compiled into a masked store, which is slow on some CPUs).
            let closer = _mm256_cmp_pd::<_CMP_LT_OQ>(d, o);
            let nv = _mm256_min_pd(d, o);
            let np = _mm256_blendv_pd(p, sv, closer);
            // SAFETY: as the loads.
            unsafe {
                _mm256_storeu_pd(open.as_mut_ptr().add(c), nv);
                _mm256_storeu_pd(pred.as_mut_ptr().add(c).cast::<f64>(), np);
            }
            let lt = _mm256_cmp_pd::<_CMP_LT_OQ>(nv, *dist);
            let eq = _mm256_cmp_pd::<_CMP_EQ_OQ>(nv, *dist);
            let key_lt = _mm256_castsi256_pd(_mm256_cmpgt_epi64(*key, t));
            let better = _mm256_or_pd(lt, _mm256_and_pd(eq, key_lt));
            *dist = _mm256_blendv_pd(*dist, nv, better);
            *key = _mm256_castpd_si256(_mm256_blendv_pd(
                _mm256_castsi256_pd(*key),
                _mm256_castsi256_pd(t),
                better,
            ));
        };
    // Four running minima, one per chunk of a group of four, so that no chunk waits for the
    // previous one's comparison (the minimum is the same in any order: a total order).
    let inf = _mm256_set1_pd(f64::INFINITY);
    let top = _mm256_set1_epi64x(i64::MAX);
    let (mut d0, mut d1, mut d2, mut d3) = (inf, inf, inf, inf);
    let (mut k0, mut k1, mut k2, mut k3) = (top, top, top, top);
    let group = LANES * 4;
    let mut c = 0;
    while c + group <= n {
        step(c, open, pred, &mut d0, &mut k0);
        step(c + LANES, open, pred, &mut d1, &mut k1);
        step(c + 2 * LANES, open, pred, &mut d2, &mut k2);
        step(c + 3 * LANES, open, pred, &mut d3, &mut k3);
        c += group;
    }
    while c < n {
        step(c, open, pred, &mut d0, &mut k0);
        c += LANES;
    }
    let rest = Lanes {
        ws: &ws[n..],
        pot: &pot[n..],
        tie: &tie[n..],
        open: &mut open[n..],
        pred: &mut pred[n..],
    };
    if n < group {
        // A short row: only the first running minimum was used, so only its lanes meet.
        let (mut dists, mut keys) = ([0.0; LANES], [0i64; LANES]);
        // SAFETY: stores of one register into arrays of its size.
        unsafe {
            _mm256_storeu_pd(dists.as_mut_ptr(), d0);
            _mm256_storeu_si256(keys.as_mut_ptr().cast::<__m256i>(), k0);
        }
        return finish_lanes::<CLAMP, LANES>(rest, s, ps, base, dists, keys);
    }
    let dist = [d0, d1, d2, d3];
    let key = [k0, k1, k2, k3];
    let (mut dists, mut keys) = ([0.0; LANES * ACC], [0i64; LANES * ACC]);
    // SAFETY: stores of ACC registers into arrays of their size.
    unsafe {
        for a in 0..ACC {
            _mm256_storeu_pd(dists.as_mut_ptr().add(a * LANES), dist[a]);
            _mm256_storeu_si256(keys.as_mut_ptr().add(a * LANES).cast::<__m256i>(), key[a]);
        }
    }
    finish_lanes::<CLAMP, { LANES * ACC }>(rest, s, ps, base, dists, keys)
}

/// The body of `Dense::relax`: one pass over the row's weights in `LANES` lanes without
/// branches (selects only, so that it vectorises).
#[inline(always)]
fn relax_lanes<const CLAMP: bool>(l: Lanes<'_>, s: u64, ps: f64, base: f64) -> (f64, i64) {
    let Lanes {
        ws,
        pot,
        tie,
        open,
        pred,
    } = l;
    // The smallest distance first, then the first place at it (a free one first): two
    // passes, which in plain Rust cost less than carrying the key through the first.
    let mut dist = [f64::INFINITY; LANES];
    let (wc, wr) = ws.as_chunks::<LANES>();
    let n = wc.len();
    let (vc, vr) = pot.as_chunks::<LANES>();
    let (oc, or) = open.as_chunks_mut::<LANES>();
    let (pc, pr) = pred.as_chunks_mut::<LANES>();
    let (vc, oc, pc) = (&vc[..n], &mut oc[..n], &mut pc[..n]);
    for c in 0..n {
        let (w, v) = (&wc[c], &vc[c]);
        let (o, p) = (&mut oc[c], &mut pc[c]);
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
    for (((&w, &v), o), p) in wr.iter().zip(vr).zip(or).zip(pr) {
        let rc = -w - ps - v;
        let d = base + if CLAMP { rc.max(0.0) } else { rc };
        let closer = d < *o;
        let nv = if closer { d } else { *o };
        *o = nv;
        *p = if closer { s } else { *p };
        dist[0] = if nv < dist[0] { nv } else { dist[0] };
    }
    let d = dist
        .iter()
        .fold(f64::INFINITY, |a, &b| if b < a { b } else { a });
    let mut key = i64::MAX;
    for (&o, &t) in open.iter().zip(tie) {
        if o == d && t < key {
            key = t;
            if t < TAKEN {
                break;
            }
        }
    }
    (d, key)
}

/// The end of a relaxation: the columns after the last whole chunk, `rest`, one at a time
/// (into lane 0), then the least (distance, tie key) over the lanes.
#[inline(always)]
fn finish_lanes<const CLAMP: bool, const N: usize>(
    rest: Lanes<'_>,
    s: u64,
    ps: f64,
    base: f64,
    mut dist: [f64; N],
    mut key: [i64; N],
) -> (f64, i64) {
    let Lanes {
        ws,
        pot,
        tie,
        open,
        pred,
    } = rest;
    for ((((&w, &v), &t), o), p) in ws.iter().zip(pot).zip(tie).zip(open).zip(pred) {
        let rc = -w - ps - v;
        let d = base + if CLAMP { rc.max(0.0) } else { rc };
        let closer = d < *o;
        let nv = if closer { d } else { *o };
        *o = nv;
        *p = if closer { s } else { *p };
        if nv < dist[0] || (nv == dist[0] && t < key[0]) {
            dist[0] = nv;
            key[0] = t;
        }
    }
    let mut best = (dist[0], key[0]);
    for l in 1..N {
        if dist[l] < best.0 || (dist[l] == best.0 && key[l] < best.1) {
            best = (dist[l], key[l]);
        }
    }
    best
}

/// Lanes of the dense loops.
const LANES: usize = 4;

/// Running minima of the vector relaxations.
const ACC: usize = 4;

/// Rows shorter than this relax in the portable kernel even where AVX2 is there. A row
/// shorter than one group of `ACC` chunks uses one running minimum, so only its `LANES` lanes
/// are compared at the end: from 8 columns that costs fewer instructions than the portable
/// two passes (the 100x12 first decision, 12 columns: 80.7k -> 68.1k instructions under
/// callgrind, the same time on a quiet machine, 13 % less on a loaded one); at 4 to 7
/// columns (50x6) it measured the same as the portable loop.
const AVX2_FROM: usize = 8;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64 as Mix;

    /// Every kernel this CPU runs gives the portable one's distances, rows and closest column
    /// on random rows: ties of weights and distances, final (`FINAL`) and unreached columns,
    /// free and taken columns, lengths around the lane and group widths and `AVX2_FROM`, both
    /// variants.
    #[test]
    fn the_relaxation_kernels_agree() {
        let kernels = Kernel::available();
        let mut rng = Mix(16);
        const SET: [f64; 4] = [1.0, 2.0, 2.5, 3.0];
        for case in 0..4000 {
            let m = rng.below(72);
            let pick = |rng: &mut Mix, spread: f64| {
                if rng.unit() < 0.4 {
                    SET[rng.below(SET.len())]
                } else {
                    spread * rng.unit()
                }
            };
            let ws: Vec<f64> = (0..m).map(|_| pick(&mut rng, 4.0)).collect();
            let pot: Vec<f64> = (0..m).map(|_| -pick(&mut rng, 2.0)).collect();
            let tie: Vec<i64> = (0..m)
                .map(|j| {
                    if rng.unit() < 0.5 {
                        j as i64
                    } else {
                        TAKEN | j as i64
                    }
                })
                .collect();
            let open: Vec<f64> = (0..m)
                .map(|_| match rng.below(4) {
                    0 => f64::INFINITY,
                    1 => FINAL,
                    _ => pick(&mut rng, 3.0) - 2.0,
                })
                .collect();
            let pred: Vec<u64> = (0..m).map(|_| rng.below(7) as u64).collect();
            let (s, ps, base) = (9, -pick(&mut rng, 1.0), pick(&mut rng, 1.0) - 0.5);
            let run = |k: Kernel, clamp: bool| {
                let (mut o, mut p) = (open.clone(), pred.clone());
                let l = Lanes {
                    ws: &ws,
                    pot: &pot,
                    tie: &tie,
                    open: &mut o,
                    pred: &mut p,
                };
                let best = if clamp {
                    k.relax::<true>(l, s, ps, base)
                } else {
                    k.relax::<false>(l, s, ps, base)
                };
                (best, o, p)
            };
            for clamp in [false, true] {
                let (want, want_open, want_pred) = run(Kernel::Portable, clamp);
                for &k in &kernels[1..] {
                    let (got, got_open, got_pred) = run(k, clamp);
                    // A zero's sign may differ; no comparison sees it.
                    let same = |a: f64, b: f64| a == b || (a.is_nan() && b.is_nan());
                    assert!(
                        same(got.0, want.0) && got.1 == want.1,
                        "case {case}, {k:?}, clamp {clamp}: closest {got:?}, portable {want:?}"
                    );
                    assert!(
                        got_open.iter().zip(&want_open).all(|(&a, &b)| same(a, b)),
                        "case {case}, {k:?}, clamp {clamp}: distances differ"
                    );
                    assert_eq!(got_pred, want_pred, "case {case}, {k:?}, clamp {clamp}");
                }
            }
        }
    }
}
