/* Block-Jacobi preconditioners of the distributed field solves, see sinter_precond.h. */

#include "sinter_precond.h"

#include <algorithm>
#include <chrono>
#include <cmath>

namespace SinterPrecond {

bool LocalPreconditioner::same_pattern(long key, long m, long nlocal, const unsigned char *is_free) const
{
  return pattern_valid_ && key >= 0 && key == pattern_key_ && m == pattern_m_ && nlocal == n_ &&
         std::equal(is_free, is_free + nlocal, free_.begin());
}

template <class T> static void release(std::vector<T> &v) { std::vector<T>().swap(v); }

void LocalPreconditioner::order_rows(long m, const int64_t *ci, const int64_t *cj, const double *w, long nlocal,
                                      const unsigned char *is_free, const double *diagonal, bool by_levels)
{
  order_.resize(nlocal);
  rank_.resize(nlocal);
  for (long s = 0; s < nlocal; s++) order_[s] = (int) s;
  if (by_levels) {
    // breadth-first levels over the block's contacts from its boundary rows: those whose
    // diagonal exceeds their couplings inside the block (a contact to a held row or a ghost
    // slot, an electrode or capacity term). Rows of one level keep LAMMPS's order; rows no
    // boundary reaches, and held rows, come last. A boundary-first order makes the factor
    // carry the field from where it is fixed inwards (fewer CG iterations than LAMMPS's own
    // order on the benches' beds); any order gives an SPD factor.
    auto inside = [&](int64_t a, int64_t b) { return b < nlocal && a != b && is_free[a] && is_free[b]; };
    std::vector<long> &ptr = work_ptr_, &fill = work_fill_;
    std::vector<int> &adj = work_col_;
    std::vector<double> &inner = work_sum_;
    ptr.assign(nlocal + 1, 0);
    inner.assign(nlocal, 0.0);
    for (long k = 0; k < m; k++)
      if (inside(ci[k], cj[k])) {
        ptr[ci[k] + 1]++;
        ptr[cj[k] + 1]++;
        inner[ci[k]] += w[k];
        inner[cj[k]] += w[k];
      }
    for (long s = 0; s < nlocal; s++) ptr[s + 1] += ptr[s];
    adj.resize(ptr[nlocal]);
    fill.assign(ptr.begin(), ptr.end() - 1);
    for (long k = 0; k < m; k++)
      if (inside(ci[k], cj[k])) {
        adj[fill[ci[k]]++] = (int) cj[k];
        adj[fill[cj[k]]++] = (int) ci[k];
      }
    std::vector<long> &level = work_at_upper_, &queue = work_at_lower_;
    level.assign(nlocal, -1);
    queue.resize(nlocal);
    long placed = 0;
    for (long s = 0; s < nlocal; s++)
      if (is_free[s] && diagonal[s] - inner[s] > 1e-12 * diagonal[s]) {
        level[s] = 0;
        queue[placed++] = s;
      }
    long deepest = 0;
    for (long head = 0; head < placed; head++) {
      const long s = queue[head];
      deepest = level[s];
      for (long q = ptr[s]; q < ptr[s + 1]; q++)
        if (level[adj[q]] < 0) {
          level[adj[q]] = level[s] + 1;
          queue[placed++] = adj[q];
        }
    }
    // rows by level (unreached and held rows last), LAMMPS's order within a level: a counting sort
    std::vector<long> &start = work_fill_;
    start.assign(deepest + 3, 0);
    for (long s = 0; s < nlocal; s++) start[(level[s] < 0 ? deepest + 1 : level[s]) + 1]++;
    for (long l = 0; l + 1 < (long) start.size(); l++) start[l + 1] += start[l];
    for (long s = 0; s < nlocal; s++) order_[start[level[s] < 0 ? deepest + 1 : level[s]]++] = (int) s;
    release(adj);
    release(ptr);
    release(inner);
    release(level);
    release(queue);
    release(start);
  }
  for (long s = 0; s < nlocal; s++) rank_[order_[s]] = (int) s;
  identity_order_ = true;
  for (long s = 0; s < nlocal && identity_order_; s++) identity_order_ = order_[s] == s;
}

void LocalPreconditioner::build_pattern(long m, const int64_t *ci_in, const int64_t *cj_in, long nlocal,
                                        const unsigned char *is_free_in)
{
  // the own free block's strictly lower triangle (L: row = the contact's larger end), columns
  // ascending, repeated columns merged (two contacts between one pair: periodic images): a
  // counting sort of the contacts by row, each short row then sorted by column (stable:
  // repeats stay in contact order); its transpose U by a counting sort of L (columns come out
  // ascending). What each contact's weight adds to is kept (contact_lower_), so a solve on the
  // same pattern only refills values.
  n_ = nlocal;
  pattern_m_ = m;
  free_.assign(is_free_in, is_free_in + nlocal);
  // rows in the preconditioner's order (rank_: LAMMPS's index -> row); ghost slots excluded
  pfree_.resize(nlocal);
  for (long s = 0; s < nlocal; s++) pfree_[rank_[s]] = is_free_in[s];
  const unsigned char *is_free = pfree_.data();
  // a contact's two rows in the block, or false outside it
  auto rows = [&](long k, int &lo, int &hi) {
    if (cj_in[k] >= nlocal || ci_in[k] == cj_in[k]) return false;
    const int a = rank_[ci_in[k]], b = rank_[cj_in[k]];
    if (!is_free[a] || !is_free[b]) return false;
    lo = std::min(a, b);
    hi = std::max(a, b);
    return true;
  };
  lower_ptr_.assign(nlocal + 1, 0);
  int lo, hi;
  for (long k = 0; k < m; k++)
    if (rows(k, lo, hi)) lower_ptr_[hi + 1]++;
  for (long s = 0; s < nlocal; s++) lower_ptr_[s + 1] += lower_ptr_[s];
  const long entries = lower_ptr_[nlocal];
  std::vector<int> &contact = work_contact_;
  std::vector<long> &fill = work_fill_;
  lower_col_.resize(entries);
  contact.resize(entries);
  fill.assign(lower_ptr_.begin(), lower_ptr_.end() - 1);
  for (long k = 0; k < m; k++)
    if (rows(k, lo, hi)) {
      const long p = fill[hi]++;
      lower_col_[p] = lo;
      contact[p] = (int) k;
    }
  contact_lower_.assign(m, -1);
  long kept = 0;
  for (long s = 0, start = 0; s < nlocal; s++) {
    const long end = lower_ptr_[s + 1];
    for (long q = start + 1; q < end; q++) {    // insertion sort of the row by column
      const int c = lower_col_[q], k = contact[q];
      long r = q;
      for (; r > start && lower_col_[r - 1] > c; r--) {
        lower_col_[r] = lower_col_[r - 1];
        contact[r] = contact[r - 1];
      }
      lower_col_[r] = c;
      contact[r] = k;
    }
    lower_ptr_[s] = kept;
    for (long q = start; q < end; q++) {
      if (kept > lower_ptr_[s] && lower_col_[kept - 1] == lower_col_[q]) {
        contact_lower_[contact[q]] = (int) (kept - 1);
      } else {
        lower_col_[kept] = lower_col_[q];
        contact_lower_[contact[q]] = (int) kept++;
      }
    }
    start = end;
  }
  lower_ptr_[nlocal] = kept;
  lower_col_.resize(kept);
  // U = L^T: rows traversed ascending, so each U row's columns come out ascending
  upper_ptr_.assign(nlocal + 1, 0);
  for (long p = 0; p < kept; p++) upper_ptr_[lower_col_[p] + 1]++;
  for (long s = 0; s < nlocal; s++) upper_ptr_[s + 1] += upper_ptr_[s];
  upper_col_.resize(kept);
  lower_to_upper_.resize(kept);
  fill.assign(upper_ptr_.begin(), upper_ptr_.end() - 1);
  for (long s = 0; s < nlocal; s++)
    for (long p = lower_ptr_[s]; p < lower_ptr_[s + 1]; p++) {
      const long t = fill[lower_col_[p]]++;
      upper_col_[t] = (int) s;
      lower_to_upper_[p] = (int) t;
    }
  // the build's work arrays go: the kept pattern is what a solve needs
  release(contact);
  release(fill);
  pattern_valid_ = true;
  pattern_builds_++;
}

long LocalPreconditioner::build(int kind, double omega, long m, const int64_t *ci, const int64_t *cj,
                                const double *w, long nlocal, const unsigned char *is_free,
                                const double *diagonal, long pattern_key)
{
  if (kind < JACOBI || kind > MDIC) return -1;
  kind_ = kind;
  inverse_diagonal_.assign(nlocal, 0.0);
  if (kind == JACOBI) {
    n_ = nlocal;
    free_.assign(is_free, is_free + nlocal);
    pattern_valid_ = false;
    for (long s = 0; s < nlocal; s++)
      if (is_free[s] && diagonal[s] > 0.0) inverse_diagonal_[s] = 1.0 / diagonal[s];
    return 0;
  }
  if (!same_pattern(pattern_key, m, nlocal, is_free) || pattern_kind_ != kind) {
    order_rows(m, ci, cj, w, nlocal, is_free, diagonal, kind == DIC || kind == MDIC);
    build_pattern(m, ci, cj, nlocal, is_free);
    pattern_kind_ = kind;
    pattern_key_ = pattern_key;
  }
  // from here on rows are in the preconditioner's order
  pdiag_.resize(nlocal);
  for (long s = 0; s < nlocal; s++) pdiag_[rank_[s]] = diagonal[s];
  is_free = pfree_.data();
  diagonal = pdiag_.data();
  // A's values on the kept pattern (duplicates summed in contact order, as the merge did); DIC
  // and MDIC keep them only scaled (lower_scaled_, scaled in place below), the others in lower_val_
  const long nnz = lower_ptr_[nlocal];
  const bool diagonal_only = kind == DIC || kind == MDIC;
  std::vector<double> &values = diagonal_only ? lower_scaled_ : lower_val_;
  values.assign(nnz, 0.0);
  for (long k = 0; k < m; k++)
    if (contact_lower_[k] >= 0) values[contact_lower_[k]] -= w[k];
  if (diagonal_only) {
    release(lower_val_);
    // D-ILU: only the diagonal changes, d_i = a_ii - sum_k a_ik^2 / d_k; L keeps A's values.
    // MDIC: d_i = a_ii - sum_k (a_ik / d_k) (a_ik + omega (sum_{j > k, j != i} a_kj)), the
    // row sums of W D^-1 W^T equal to A's at omega = 1 (upper_sum: each row's upper part)
    const double relax = kind == MDIC ? omega : 0.0;
    std::vector<double> &upper_sum = work_sum_;
    upper_sum.assign(nlocal, 0.0);
    for (long i = 0; i < nlocal; i++)    // row k's upper part: the entries of L in column k
      for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) upper_sum[lower_col_[p]] += values[p];
    std::vector<double> &pivot = dic_pivot_;
    pivot.assign(nlocal, 0.0);
    // W's rows and columns scaled by 1 / d' of their row, for the triangular solves of
    // eisenstat_cg (no division on the chain from one row's value to the next); filled in the
    // same pass, as each pivot is known (row i's own entries are read unscaled, then scaled)
    upper_scaled_.resize(nnz);
    long resets = 0;
    for (long i = 0; i < nlocal; i++) {
      if (!is_free[i]) continue;
      double d = diagonal[i];
      for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) {
        const double a = values[p];
        const int k = lower_col_[p];
        d -= a * inverse_diagonal_[k] * (a + relax * (upper_sum[k] - a));
        upper_scaled_[lower_to_upper_[p]] = a * inverse_diagonal_[k];
      }
      if (!(d > (kind == MDIC ? 0.1 * diagonal[i] : 0.0))) {
        d = diagonal[i];
        resets++;
      }
      pivot[i] = d;
      const double inv = 1.0 / d;
      inverse_diagonal_[i] = inv;
      for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) values[p] *= inv;
    }
    return resets;
  }
  std::vector<long> &uptr = upper_ptr_;
  std::vector<int> &ucol = upper_col_;
  std::vector<double> &uval = work_val_;
  uval.resize(nnz);
  for (long p = 0; p < nnz; p++) uval[lower_to_upper_[p]] = lower_val_[p];

  // IKJ incomplete LU on the pattern of A (MIC0: dropped fill times omega onto the diagonal);
  // L's values become the factor's l_ik, U's its u_kj, pivot the diagonal D
  const double relax = kind == MIC0 ? omega : 0.0;
  std::vector<double> &pivot = inverse_diagonal_;
  for (long s = 0; s < nlocal; s++) pivot[s] = is_free[s] ? diagonal[s] : 1.0;
  std::vector<long> &at_lower = work_at_lower_, &at_upper = work_at_upper_;
  at_lower.assign(nlocal, -1);
  at_upper.assign(nlocal, -1);
  long resets = 0;
  for (long i = 0; i < nlocal; i++) {
    if (!is_free[i]) continue;
    for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) at_lower[lower_col_[p]] = p;
    for (long q = uptr[i]; q < uptr[i + 1]; q++) at_upper[ucol[q]] = q;
    double dropped = 0.0;
    for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) {
      const int k = lower_col_[p];
      const double lik = lower_val_[p] / pivot[k];
      lower_val_[p] = lik;
      for (long q = uptr[k]; q < uptr[k + 1]; q++) {
        const int j = ucol[q];
        const double t = lik * uval[q];
        if (j == i) {
          pivot[i] -= t;
        } else {
          const long where = j < i ? at_lower[j] : at_upper[j];
          if (where < 0) dropped += t;
          else if (j < i) lower_val_[where] -= t;
          else uval[where] -= t;
        }
      }
    }
    pivot[i] -= relax * dropped;
    if (!(pivot[i] > 0.1 * diagonal[i]) && (kind == MIC0 || !(pivot[i] > 0.0))) {
      pivot[i] = diagonal[i];
      resets++;
    }
    for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) at_lower[lower_col_[p]] = -1;
    for (long q = uptr[i]; q < uptr[i + 1]; q++) at_upper[ucol[q]] = -1;
  }
  for (long s = 0; s < nlocal; s++) pivot[s] = is_free[s] ? 1.0 / pivot[s] : 0.0;
  return resets;
}

void LocalPreconditioner::apply(const double *r, double *z) const
{
  const long n = n_;
  if (kind_ == JACOBI) {
    for (long s = 0; s < n; s++) z[s] = r[s] * inverse_diagonal_[s];
    return;
  }
  if (identity_order_) {
    apply_ordered(r, z);
    return;
  }
  apply_r_.resize(n);
  apply_z_.resize(n);
  for (long i = 0; i < n; i++) apply_r_[i] = r[order_[i]];
  apply_ordered(apply_r_.data(), apply_z_.data());
  for (long i = 0; i < n; i++) z[order_[i]] = apply_z_[i];
}

void LocalPreconditioner::apply_ordered(const double *r, double *z) const
{
  const long n = n_;
  const unsigned char *is_free = pfree_.data();
  if (kind_ == DIC || kind_ == MDIC) {    // z = W^-T D' W^-1 r: forward, scale, backward (scaled triangles)
    for (long i = 0; i < n; i++) {
      double s = is_free[i] ? r[i] * inverse_diagonal_[i] : 0.0;
      for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) s -= lower_scaled_[p] * z[lower_col_[p]];
      z[i] = s;
    }
    for (long i = n - 1; i >= 0; i--) {
      double s = dic_pivot_[i] * z[i] * inverse_diagonal_[i];
      for (long p = upper_ptr_[i + 1] - 1; p >= upper_ptr_[i]; p--) s -= upper_scaled_[p] * z[upper_col_[p]];
      z[i] = s;
    }
    return;
  }
  // L y = r (forward), then z = D^-1 y, then L^T z = D^-1 y by columns (backward)
  for (long i = 0; i < n; i++) {
    double s = is_free[i] ? r[i] : 0.0;
    for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) s -= lower_val_[p] * z[lower_col_[p]];
    z[i] = s;
  }
  for (long i = 0; i < n; i++) z[i] *= inverse_diagonal_[i];
  for (long i = n - 1; i >= 0; i--) {
    const double zi = z[i];
    for (long p = lower_ptr_[i]; p < lower_ptr_[i + 1]; p++) z[lower_col_[p]] -= lower_val_[p] * zi;
  }
}

}    // namespace SinterPrecond

namespace SinterPrecond {

int LocalPreconditioner::eisenstat_cg(long m, const int64_t *ci, const int64_t *cj, const double *w,
                                      long nslots, const double *diagonal, const double *b, double *x,
                                      double rtol, long maxiter, const Exchange &exchange, long *iterations,
                                      long *solve_ns, long *rest_ns)
{
  using Clock = std::chrono::steady_clock;
  auto since = [](Clock::time_point t0) {
    return (long) std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - t0).count();
  };
  const long n = n_;
  // the CG's vectors are in the preconditioner's row order (row i is LAMMPS's slot order_[i]);
  // b, x, diagonal, and the exchanged `slots` and `coupling`, in LAMMPS's
  const unsigned char *is_free = pfree_.data();
  const int *order = order_.data();
  const std::vector<double> &d = dic_pivot_;
  // every element is written before it is read (ghost slots of `slots` by the forward
  // exchange), except `coupling`, which starts zero
  for (std::vector<double> *v : {&cg_e_, &cg_shift_, &cg_u_, &cg_yhat_, &cg_r_, &cg_p_, &cg_q_, &cg_ap_, &cg_bhat_,
                                 &cg_t_})
    v->resize(n);
  cg_slots_.resize(nslots);
  cg_coupling_.assign(nslots, 0.0);
  std::vector<double> &e = cg_e_, &shift = cg_shift_, &u = cg_u_, &yhat = cg_yhat_, &r = cg_r_, &p = cg_p_,
                      &q = cg_q_, &ap = cg_ap_, &bhat = cg_bhat_, &t = cg_t_, &slots = cg_slots_,
                      &coupling = cg_coupling_;
  for (long i = 0; i < n; i++) {
    e[i] = is_free[i] ? std::sqrt(d[i]) : 0.0;
    shift[i] = is_free[i] ? diagonal[order[i]] - 2.0 * d[i] : 0.0;
  }
  const bool local = exchange.local;    // no exchange, no contact to a ghost slot: C t = 0
  std::vector<long> &cross = cg_cross_;    // contacts to ghost slots: the couplings W does not hold
  cross.clear();
  for (long k = 0; k < m; k++)
    if (cj[k] >= n) cross.push_back(k);
  // out = W^-T (scale . v) (descending rows, each a gather over its upper row: W^T's rows,
  // scaled by 1 / d'; the entry of the row just computed, its smallest column, comes last);
  // scale = E, or none (nullptr)
  const long *uptr = upper_ptr_.data(), *lptr = lower_ptr_.data();
  const int *ucol = upper_col_.data(), *lcol = lower_col_.data();
  const double *uval = upper_scaled_.data(), *lval = lower_scaled_.data(), *inv_d = inverse_diagonal_.data();
  auto backward = [&](const double *v, const double *scale, double *out) {
    auto t0 = Clock::now();
    for (long i = n - 1; i >= 0; i--) {
      if (!is_free[i]) {
        out[i] = 0.0;
        continue;
      }
      double s = (scale ? scale[i] * v[i] : v[i]) * inv_d[i];
      for (long k = uptr[i + 1] - 1; k >= uptr[i]; k--) s -= uval[k] * out[ucol[k]];
      out[i] = s;
    }
    *solve_ns += since(t0);
  };
  // u = W^-1 v (ascending rows, L's rows scaled by 1 / d')
  auto forward = [&](const double *v, double *out) {
    auto t0 = Clock::now();
    for (long i = 0; i < n; i++) {
      if (!is_free[i]) {
        out[i] = 0.0;
        continue;
      }
      double s = v[i] * inv_d[i];
      for (long k = lptr[i]; k < lptr[i + 1]; k++) s -= lval[k] * out[lcol[k]];
      out[i] = s;
    }
    *solve_ns += since(t0);
  };
  // out = E W^-1 A W^-T E v and the local v.out: t = W^-T E v; A t = W t + W^T t + (D - 2 D') t
  // + C t, so W^-1 A t = t + W^-1 (E v + (D - 2 D') t + C t), C t the couplings to ghost slots.
  // t is copied into the own part of `slots` (LAMMPS's order; its ghost part filled by the
  // exchange); `coupling` is kept zero between calls (own rows read and cleared, then the
  // ghost slots)
  // the per-row constants of the product, scaled by 1 / d' once per solve (zero on held rows,
  // whose CSR rows are empty too: there every quantity below comes out 0 without a branch)
  // x in the preconditioner's order shares ap's storage: it is needed only where ap is not (the
  // start, and the solution formed at a convergence check, before the next product rewrites ap)
  std::vector<double> &xo = ap;
  cg_ed_.resize(n);
  double *ed = cg_ed_.data(), *sd = shift.data();    // shift is needed only scaled: in place
  for (long i = 0; i < n; i++) {
    ed[i] = e[i] * inv_d[i];
    sd[i] = shift[i] * inv_d[i];
  }
  // with `next_r`, v is first made next_r + beta v in the same pass (CG's new search direction,
  // p = r + beta p, folded into the backward solve that reads it)
  auto hat_product = [&](double *v, double *out, const double *next_r = nullptr, double beta = 0.0) {
    auto t0 = Clock::now();
    for (long i = n - 1; i >= 0; i--) {    // t = W^-T E v
      double vi = v[i];
      if (next_r) {
        vi = next_r[i] + beta * vi;
        v[i] = vi;
      }
      double s = ed[i] * vi;
      for (long k = uptr[i + 1] - 1; k >= uptr[i]; k--) s -= uval[k] * t[ucol[k]];
      t[i] = s;
    }
    *solve_ns += since(t0);
    t0 = Clock::now();
    if (!local) {
      for (long i = 0; i < n; i++) slots[order[i]] = t[i];    // other ranks' cross contacts read them too
      exchange.forward(slots.data());
      for (long k : cross) {
        coupling[ci[k]] -= w[k] * slots[cj[k]];
        coupling[cj[k]] -= w[k] * slots[ci[k]];
      }
      exchange.reverse(coupling.data());
      // every ghost slot cleared, not only the contacts' ends: LAMMPS's reverse communication
      // relays corner ghosts through other ghost slots, which keep what they relayed
      std::fill(coupling.begin() + n, coupling.end(), 0.0);
    }
    *rest_ns += since(t0);
    t0 = Clock::now();
    double dot = 0.0;
    for (long i = 0; i < n; i++) {    // the forward solve, its right-hand side formed row by row
      double s = ed[i] * v[i] + sd[i] * t[i];
      if (!local) {
        s += coupling[order[i]] * inv_d[i];
        coupling[order[i]] = 0.0;
      }
      for (long k = lptr[i]; k < lptr[i + 1]; k++) s -= lval[k] * q[lcol[k]];
      q[i] = s;
      out[i] = e[i] * (t[i] + q[i]);
      dot += v[i] * out[i];
    }
    *solve_ns += since(t0);
    return dot;
  };
  auto solution = [&]() {    // x = W^-T E yhat, in LAMMPS's order
    backward(yhat.data(), e.data(), xo.data());
    for (long i = 0; i < n; i++) x[order[i]] = xo[i];
  };
  auto true_residual = [&]() {    // ||b - A x||^2 over all ranks (LAMMPS's order)
    exchange.product(x, u.data());
    double rr = 0.0;
    for (long s = 0; s < n; s++) {
      const double rs = free_[s] ? b[s] - u[s] : 0.0;
      rr += rs * rs;
    }
    double sum[1] = {rr};
    exchange.allsum(sum, 1);
    return sum[0];
  };

  // yhat0 = E^-1 W^T x0 (W^T x0 = D' x0 + L^T x0); bhat = E W^-1 b
  for (long i = 0; i < n; i++) xo[i] = is_free[i] ? x[order[i]] : 0.0;
  for (long i = 0; i < n; i++) u[i] = d[i] * xo[i];
  for (long i = 0; i < n; i++)    // L^T x0 by rows of L (L's values are the scaled ones times d')
    if (is_free[i])
      for (long k = lower_ptr_[i]; k < lower_ptr_[i + 1]; k++) u[lower_col_[k]] += lower_scaled_[k] * (d[i] * xo[i]);
  for (long i = 0; i < n; i++) yhat[i] = is_free[i] ? u[i] / e[i] : 0.0;
  for (long i = 0; i < n; i++) r[i] = is_free[i] ? b[order[i]] : 0.0;
  forward(r.data(), u.data());
  for (long i = 0; i < n; i++) bhat[i] = e[i] * u[i];
  hat_product(yhat.data(), p.data());
  // every sum accumulates in a local (a variable whose address goes to the reduction lives in
  // memory: a store and a reload per element, a quarter of an iteration's time) and is copied
  // into the reduction's buffer after its loop
  double r2 = 0.0, b2 = 0.0, bh2 = 0.0;
  for (long i = 0; i < n; i++) {
    r[i] = bhat[i] - p[i];
    r2 += r[i] * r[i];
    b2 += (is_free[i] ? b[order[i]] * b[order[i]] : 0.0);
    bh2 += bhat[i] * bhat[i];
  }
  double sums[3] = {r2, b2, bh2};
  exchange.allsum(sums, 3);
  double rr = sums[0];
  const double bb = sums[1], bhat2 = sums[2];
  *iterations = 0;
  final_bb_ = bb;
  final_rr_ = -1.0;
  if (bb == 0.0) {
    for (long s = 0; s < n; s++) x[s] = 0.0;
    final_rr_ = 0.0;
    return 0;
  }
  // the recurrence's ||rhat|| stands for the true residual until it claims convergence; then
  // the true residual decides, and the target tightens by their ratio if it is not there yet
  double target = rtol * rtol * bhat2;
  const double goal = rtol * rtol * bb;
  std::copy(r.begin(), r.end(), p.begin());
  int status = 0;
  double beta = 0.0;
  while (true) {
    if (rr <= target) {
      solution();
      const double truth = true_residual();
      if (truth <= goal || rr == 0.0) {
        final_rr_ = truth;
        return 0;
      }
      target *= 0.5 * goal / truth;
    }
    if (*iterations >= maxiter) {
      status = 1;
      break;
    }
    // the search direction: r at the first iteration, else r + beta p, formed in the product
    double pq[1] = {*iterations == 0 ? hat_product(p.data(), ap.data())
                                     : hat_product(p.data(), ap.data(), r.data(), beta)};
    exchange.allsum(pq, 1);
    if (!(pq[0] > 0.0)) {
      status = 2;
      break;
    }
    const double alpha = rr / pq[0];
    double r2_next = 0.0;
    for (long i = 0; i < n; i++) {
      yhat[i] += alpha * p[i];
      r[i] -= alpha * ap[i];
      r2_next += r[i] * r[i];
    }
    double next[1] = {r2_next};
    exchange.allsum(next, 1);
    beta = next[0] / rr;
    rr = next[0];
    (*iterations)++;
  }
  solution();
  return status;
}

}    // namespace SinterPrecond
