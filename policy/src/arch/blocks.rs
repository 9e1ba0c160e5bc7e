//! Building blocks shared by the architectures: masks, masked means, the GCAPS graph encoder,
//! multi-head attention and the pointer-style compatibility layer; written once over [`Ops`].

use super::ops::Ops;
use super::Hyper;

type R<O> = Result<<O as Ops>::V, <O as Ops>::Error>;

/// An additive key mask from a 0/1 mask [B, N]: 0 where 1, -1e9 where 0, shaped [B, 1, N].
pub fn mask_bias3<O: Ops>(b: &mut O, mask: &O::V) -> R<O> {
    let m1 = b.add_scalar(mask, -1.0)?;
    let big = b.mul_scalar(&m1, 1e9)?;
    b.unsqueeze(&big, &[1])
}

/// The same, shaped [B, 1, 1, N] for per-head attention scores.
pub fn mask_bias4<O: Ops>(b: &mut O, mask: &O::V) -> R<O> {
    let m1 = b.add_scalar(mask, -1.0)?;
    let big = b.mul_scalar(&m1, 1e9)?;
    b.unsqueeze(&big, &[1, 2])
}

/// The busy CapAM's action mask [B, T + 1]: `mask` with its depot entry (index 0) cleared
/// while the deciding robot is home and some fed task is feasible (an entry of 1 past index
/// 0). Home as the network sees robot row 0 (the deciding robot whenever it has a feasible
/// task): its start point at `depot`, range / max_range and payload / capacity 1, that is
/// `|dx| + |dy| + (1 - range) + (1 - payload) = 0`; the indicator is `relu(1 - 1e6 * that)`,
/// 1 at home and 0 once the sum reaches 1e-6 (a millimetre off the depot in km, or any
/// delivery or leg). Entries past index 0 are kept as they are.
pub fn busy_mask<O: Ops>(b: &mut O, mask: &O::V, robots: &O::V, depot: &O::V) -> R<O> {
    let r0 = b.slice(robots, 1, 0, 1)?; // [B, 1, F]
    let xy = b.slice(&r0, 2, 0, 2)?;
    let d3 = b.unsqueeze(depot, &[1])?; // [B, 1, 2]
    let nd = b.neg(&d3)?;
    let off = b.add(&xy, &nd)?;
    let pos = b.relu(&off)?;
    let noff = b.neg(&off)?;
    let negp = b.relu(&noff)?;
    let full = b.slice(&r0, 2, 2, 4)?; // range / max_range, payload / capacity
    let nf = b.neg(&full)?;
    let short = b.add_scalar(&nf, 1.0)?;
    let short = b.relu(&short)?;
    let parts = b.concat(&[&pos, &negp, &short], 2)?;
    let dev = b.reduce_sum(&parts, &[1, 2], false)?; // [B]
    let dev = b.unsqueeze(&dev, &[1])?; // [B, 1]
    let scaled = b.mul_scalar(&dev, -1e6)?;
    let home = b.add_scalar(&scaled, 1.0)?;
    let home = b.relu(&home)?;
    // Some fed task feasible: min(sum of the task entries, 1), as 1 - relu(1 - sum).
    let tasks = b.slice(mask, 1, 1, i64::MAX)?;
    let n = b.reduce_sum(&tasks, &[1], true)?; // [B, 1]
    let nn = b.neg(&n)?;
    let lack = b.add_scalar(&nn, 1.0)?;
    let lack = b.relu(&lack)?;
    let nl = b.neg(&lack)?;
    let any = b.add_scalar(&nl, 1.0)?;
    // depot' = depot x (1 - home x any).
    let busy = b.mul(&home, &any)?;
    let nb = b.neg(&busy)?;
    let keep = b.add_scalar(&nb, 1.0)?;
    let d = b.slice(mask, 1, 0, 1)?;
    let d = b.mul(&d, &keep)?;
    b.concat(&[&d, &tasks], 1)
}

/// Whether [`busy_mask`] clears the depot entry of these inputs (batch 1): `robot0` the first
/// row of `robot_features`, `depot` the depot input, `action_mask` [T + 1]; the same
/// arithmetic in f32 (the graph's mask is `1 - home`, and any `home > 0` makes its additive
/// bias at least 1e-9 x 1e9 lower).
pub fn busy_at_home(robot0: &[f32], depot: &[f32], action_mask: &[f32]) -> bool {
    let relu = |x: f32| x.max(0.0);
    let dev = (robot0[0] - depot[0]).abs()
        + (robot0[1] - depot[1]).abs()
        + relu(1.0 - robot0[2])
        + relu(1.0 - robot0[3]);
    let home = relu(1.0 - 1e6 * dev);
    home > 0.0 && action_mask[1..].iter().sum::<f32>() > 0.0
}

/// The number of real rows of a mask [B, N], at least 1, shaped [B, 1, 1].
fn count<O: Ops>(b: &mut O, mask: &O::V) -> R<O> {
    let n = b.reduce_sum(mask, &[1], true)?;
    let n = b.max_scalar(&n, 1.0)?;
    b.unsqueeze(&n, &[2])
}

/// Mean of x [B, N, h] over the real rows: [B, 1, h].
pub fn masked_mean<O: Ops>(b: &mut O, x: &O::V, mask: &O::V) -> R<O> {
    let m3 = b.unsqueeze(mask, &[2])?;
    let xm = b.mul(x, &m3)?;
    let s = b.reduce_sum(&xm, &[1], true)?;
    let n = count(b, mask)?;
    b.div(&s, &n)
}

/// The GCAPS encoder (graph capsule convolutions, as in CapAM / BiG-CAM): an initial linear
/// embedding of the rows, then `layers` layers of
///
/// `H' = tanh( H W_s + b + sum_{k <= K, p <= P} (L∘k) (H∘p) W_kp )`
///
/// with L = D - A the Laplacian of the (row-count normalised) feature-similarity graph A,
/// `∘k` and `∘p` element-wise powers (the polynomial filters and the statistical moments).
/// A is scaled by 1 / n (n real rows) so that the filters stay bounded at any graph size.
/// Since A has a zero diagonal, `(L∘k) X = D^k ⊙ X + ((-A)∘k) X`: no identity matrix is needed
/// (the graph works for any n). Padding rows have zero rows and columns in A: they never reach
/// the real rows.
pub fn gcaps<O: Ops>(
    b: &mut O,
    x: &O::V,
    f_in: usize,
    adj: &O::V,
    mask: &O::V,
    hp: &Hyper,
) -> R<O> {
    let (h, k) = (hp.hidden, hp.k);
    let n = count(b, mask)?;
    let a = b.div(adj, &n)?;
    let d = b.reduce_sum(&a, &[2], true)?; // [B, N, 1]
    let neg_a = b.neg(&a)?;
    // The K filters stacked once per graph, on the last axis: (-A)∘k as [B, N, N K] (column
    // m K + k: row m of filter k), D^k as [B, N, K, 1].
    let (mut ap, mut dp) = (neg_a.clone(), d.clone());
    let (mut aks, mut dks) = (Vec::with_capacity(k), Vec::with_capacity(k));
    for i in 0..k {
        if i > 0 {
            ap = b.mul(&ap, &neg_a)?;
            dp = b.mul(&dp, &d)?;
        }
        aks.push(b.unsqueeze(&ap, &[3])?);
        dks.push(b.unsqueeze(&dp, &[2])?);
    }
    let a_stack = b.concat(&aks.iter().collect::<Vec<_>>(), 3)?; // [B, N, N, K]
    let a_cat = b.reshape(&a_stack, &[0, 0, -1])?; // [B, N, N K]
    let d_stack = b.concat(&dks.iter().collect::<Vec<_>>(), 2)?; // [B, N, K, 1]
    let mut hcur = b.linear(x, f_in, h, true)?;
    for _ in 0..hp.layers {
        let mut moments = vec![hcur.clone()];
        for _ in 1..hp.p {
            let last = moments[moments.len() - 1].clone();
            moments.push(b.mul(&last, &hcur)?);
        }
        let hcat = b.concat(&moments.iter().collect::<Vec<_>>(), -1)?; // [B, N, P h]
                                                                       // sum_{k,p} (L∘k)(H∘p) W_kp = sum_k (L∘k) Y_k with Y_k = [H∘p]_p W_k: one matmul for
                                                                       // every W_kp (fewer multiplications than filtering first), then the K filters' sum
                                                                       // as one matmul of [(-A)∘1 .. (-A)∘K] by the Y_k interleaved by row (a reshape of Y,
                                                                       // no transpose), plus the diagonal part sum_k D^k ⊙ Y_k.
        let y = b.linear(&hcat, hp.p * h, k * h, false)?; // [B, N, K h]
        let y_rows = b.reshape(&y, &[0, -1, h as i64])?; // [B, N K, h]: row m K + k = Y_k[m]
        let off = b.matmul(&a_cat, &y_rows)?; // [B, N, h]
        let y4 = b.reshape(&y, &[0, 0, k as i64, h as i64])?; // [B, N, K, h]
        let diag = b.mul(&d_stack, &y4)?;
        let diag = b.reduce_sum(&diag, &[2], false)?; // [B, N, h]
        let z = b.add(&off, &diag)?;
        let own = b.linear(&hcur, h, h, true)?;
        let sum = b.add(&z, &own)?;
        hcur = b.tanh(&sum)?;
    }
    Ok(hcur)
}

/// Multi-head attention of queries q [B, Nq, h] over keys / values kv [B, Nk, h], with an
/// optional additive key bias [B, 1, 1, Nk]; returns [B, Nq, h]. Softmax on the last axis.
pub fn mha<O: Ops>(b: &mut O, q: &O::V, kv: &O::V, bias: Option<&O::V>, hp: &Hyper) -> R<O> {
    let h = hp.hidden;
    let heads = hp.heads as i64;
    let dh = (h / hp.heads) as i64;
    let qp = b.linear(q, h, h, false)?;
    let kp = b.linear(kv, h, h, false)?;
    let vp = b.linear(kv, h, h, false)?;
    let mut split = |x: &O::V, perm: &[i64]| {
        let r = b.reshape(x, &[0, 0, heads, dh])?;
        b.transpose(&r, perm)
    };
    let qh = split(&qp, &[0, 2, 1, 3])?; // [B, H, Nq, d]
    let kh = split(&kp, &[0, 2, 3, 1])?; // [B, H, d, Nk]
    let vh = split(&vp, &[0, 2, 1, 3])?; // [B, H, Nk, d]
    let s = b.matmul(&qh, &kh)?;
    let s = b.mul_scalar(&s, 1.0 / (dh as f32).sqrt())?;
    let s = match bias {
        Some(bias) => b.add(&s, bias)?,
        None => s,
    };
    let p = b.softmax_last(&s)?;
    let o = b.matmul(&p, &vh)?; // [B, H, Nq, d]
    let o = b.transpose(&o, &[0, 2, 1, 3])?;
    let o = b.reshape(&o, &[0, 0, h as i64])?;
    b.linear(&o, h, h, false)
}

/// Compatibility logits `C tanh((q Wq)(k Wk)^T / sqrt(h))`: [B, Nq, Nk].
pub fn compat<O: Ops>(b: &mut O, q: &O::V, k: &O::V, hp: &Hyper) -> R<O> {
    let h = hp.hidden;
    let qp = b.linear(q, h, h, false)?;
    let kp = b.linear(k, h, h, false)?;
    let kt = b.transpose(&kp, &[0, 2, 1])?;
    let s = b.matmul(&qp, &kt)?;
    let s = b.mul_scalar(&s, 1.0 / (h as f32).sqrt())?;
    let t = b.tanh(&s)?;
    b.mul_scalar(&t, hp.clip)
}

/// A per-row MLP encoder: `layers` x (linear to the MLP width, ReLU), then a linear layer to
/// h: [B, N, h].
pub fn mlp<O: Ops>(b: &mut O, x: &O::V, f_in: usize, hp: &Hyper) -> R<O> {
    let h = hp.hidden;
    let inner = hp.mlp_width.unwrap_or(h);
    let mut cur = x.clone();
    let mut width = f_in;
    for _ in 0..hp.layers {
        let y = b.linear(&cur, width, inner, true)?;
        cur = b.relu(&y)?;
        width = inner;
    }
    b.linear(&cur, width, h, true)
}
