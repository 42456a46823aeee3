/* Preconditioners of the distributed field solves (the compiled CG sinter_pcg of
   fix_sinter_comm.cpp, driven from fixes/distributed.py pcg).

   The systems are (diag(extra) + L)_FF of the current (eq 42, Kirchhoff) and the heat (eq 36):
   L a weighted graph Laplacian of the contacts, F the free particles. On the free rows that is a
   symmetric, weakly diagonally dominant M-matrix, strictly dominant wherever a row touches a
   pinned particle, a ghost or carries extra. Each preconditioner is block Jacobi over MPI ranks:
   it sees only the rank's own diagonal block (couplings to ghost slots dropped, the full
   diagonal kept), so it needs no communication; on one rank it is the method itself.

   - JACOBI: z = r / diag(A).
   - IC0: incomplete Cholesky with the sparsity of the block, A ~ L D L^T (L unit lower), computed
     by the IKJ form of incomplete LU (for a symmetric matrix its U is D L^T) and applied as
     L^-T D^-1 L^-1, symmetric by construction; for an M-matrix every pivot is positive
     (Meijerink & van der Vorst 1977), so it is SPD and CG stays CG.
   - MIC0: the same, with the fill IC0 drops added to the diagonal times omega (modified
     incomplete Cholesky, relaxed): the row sums of L D L^T equal A's at omega = 1, which is what
     lowers the condition number of a Laplacian from O(h^-2) to O(h^-1). A pivot that would fall
     below a tenth of the row's original diagonal is reset to it (never met on the benches' beds;
     it keeps the factor SPD on any input).

   - DIC: the diagonal-only incomplete factor (D-ILU): M = W D'^-1 W^T, W = D' + L_A with L_A
     the block's own strictly lower part and d'_i = a_ii - sum_k a_ik^2 / d'_k (positive for an
     M-matrix, as IC0's pivots). Because W shares A's off-diagonals, CG with it runs in
     Eisenstat's form (eisenstat_cg): CG on D'^1/2 W^-1 A W^-T D'^1/2, whose product costs one
     backward and one forward solve with W plus the couplings to ghost atoms, about one product
     with A, so an iteration costs what a Jacobi iteration costs (Eisenstat 1981, SIAM J. Sci.
     Stat. Comput. 2:1). The iterates are those of CG preconditioned by M.
   - MDIC: DIC's diagonal modified as MIC0's (relaxation omega): d'_i = a_ii - sum_k (a_ik / d'_k)
     (a_ik + omega sum_{j > k, j != i} a_kj), so that W D'^-1 W^T has A's row sums at omega = 1;
     run in Eisenstat's form as DIC. A pivot below a tenth of the row's diagonal is reset to it.

   Row order (DIC, MDIC): breadth-first levels over the block's contacts from its boundary rows
   (rows whose diagonal exceeds their couplings inside the block: next to a held particle, a
   ghost atom, an electrode or capacity term), LAMMPS's order within a level. A diagonal-only
   factor carries the field along its order; started where the field is fixed it needs fewer
   iterations than in LAMMPS's own order (bench current's beds: 25 instead of 30 at 1e4, 20
   instead of 23 at 1e3). Any order gives an SPD M, so the rank-count agreement is unchanged.
   IC0 and MIC0 keep LAMMPS's order.

   Kept between solves, per preconditioner kind: the block's sparsity pattern (L, L^T, where each
   contact's weight goes) and the row order, while the contacts (both ends, in order) and the
   free rows are the same as at the last build; the values, pivots and scaled triangles are
   computed from the current matrix at every solve, so the factor is always this matrix's
   (nothing lagged: a kept pattern changes only the cost, never the iterates).

   Units: whatever the system's (S, W/K or m^2): the preconditioner is dimensionless in use. */
#ifndef SINTER_PRECOND_H
#define SINTER_PRECOND_H

#include <cstdint>
#include <functional>
#include <vector>

namespace SinterPrecond {

enum Kind { JACOBI = 0, IC0 = 1, MIC0 = 2, DIC = 3, MDIC = 4 };

/* DIC and MDIC on more than one rank: the share of a row's couplings to free ghost atoms (other
   ranks' rows, which the block drops) taken off the diagonal the block is factored with (the
   CG's operator keeps its full diagonal). 0 treats the rank boundary as a held boundary, 1 as
   an insulated one (the row sums of the block equal the matrix's there, MDIC's rule carried to
   the boundary); between them the factor sees part of the field's flow across it. Measured,
   cold solves of eq 42 to 1e-10 (iterations at shares 0 / 0.5 / 0.7 / 0.8 / 1): the 2e4 bed of
   coupler/bench/mpi_scaling.py on 2 ranks cut along y 55 / 43 / 41 / 41 / 56, cut along x
   44 / 37 / 36 / 38 / -, 4 ranks (y and z) 62 / 47 / 46 / - / -, one rank 29; the jittered 1e4
   packing of coupler/bench/current.py on 2 ranks 52 / - / 40 / - / -; the 1e3 test bed 27 / - /
   25 / - / - (docs/profile_fields.md sec. 7). Any share below 1 keeps every pivot positive
   (the block stays strictly diagonally dominant where it was), so M stays SPD. */
constexpr double INTERFACE_SHARE = 0.7;

/* The distributed pieces a CG needs, supplied by fix_sinter_comm.cpp's sinter_pcg: an
   nslots array's owner values to their ghost slots, ghost slots summed into owners, a sum over
   ranks of k doubles in place; and the full operator product y = A x on own rows. */
struct Exchange {
  std::function<void(double *)> forward, reverse;
  std::function<void(double *, int)> allsum;
  std::function<void(const double *, double *)> product;
  /* One rank, and no contact reaches a ghost slot: forward and reverse are no-ops and there
     are no couplings to ghost slots (the CG may skip what only feeds them). */
  bool local = false;
};

class LocalPreconditioner {
 public:
  /* Build from this rank's contacts (ci own, cj own or ghost slot, weights w), the free mask of
     the nlocal own rows and their full diagonal. pattern_key: a number that is the same only
     for the same contacts (coupler/field_comm.py FieldComm.topology), or -1 (unknown); the pattern
     and row order are reused when it, the contact count and the free mask equal the last
     build's, else rebuilt. Returns the number of pivots that had to be reset
     (see MIC0), or -1 for an unknown kind. */
  long build(int kind, double omega, long m, const int64_t *ci, const int64_t *cj, const double *w,
             long nlocal, const unsigned char *is_free, const double *diagonal, long pattern_key = -1);
  /* z = M^-1 r on the nlocal own rows (zero outside the free rows). */
  void apply(const double *r, double *z) const;
  /* CG preconditioned by this DIC factor, in Eisenstat's form, to ||b - A x|| <= rtol ||b||
     (checked on the true residual): the contacts of build(), the full diagonal, b, x (x0 in,
     solution out), nslots = own + ghost slots. Returns 0 converged, 1 maxiter reached (x the
     last iterate), 2 breakdown (not SPD); *iterations, and the nanoseconds of the triangular
     solves (*solve_ns) and of the rest of the products and vector updates (*rest_ns). */
  int eisenstat_cg(long m, const int64_t *ci, const int64_t *cj, const double *w, long nslots,
                   const double *diagonal, const double *b, double *x, double rtol, long maxiter,
                   const Exchange &exchange, long *iterations, long *solve_ns, long *rest_ns);
  /* After eisenstat_cg: ||b - A x||^2 over all ranks of the x it returned when it checked it
     (converged), else -1; and ||b||^2 over all ranks. */
  double final_residual_sq() const { return final_rr_; }
  double final_rhs_sq() const { return final_bb_; }
  /* How often the sparsity pattern was rebuilt (a solve on the contacts and free rows of the
     last one reuses it and refills only the values). */
  long pattern_builds() const { return pattern_builds_; }

 private:
  /* Whether the contacts and free rows are those the kept pattern was built from. */
  bool same_pattern(long key, long m, long nlocal, const unsigned char *is_free) const;
  /* The preconditioner's row order (order_: row -> LAMMPS's slot, rank_ its inverse):
     LAMMPS's, or (by_levels) breadth-first levels from the block's boundary rows. */
  void order_rows(long m, const int64_t *ci, const int64_t *cj, const double *w, long nlocal,
                  const unsigned char *is_free, const double *diagonal, bool by_levels);
  /* apply() on vectors already in the preconditioner's row order. */
  void apply_ordered(const double *r, double *z) const;
  /* The positions of the block's strictly lower triangle and its transpose (values apart), in
     the row order of order_rows. */
  void build_pattern(long m, const int64_t *ci, const int64_t *cj, long nlocal, const unsigned char *is_free);

  int kind_ = JACOBI;
  long n_ = 0;
  // the pattern's key (the contacts it was built from; free_ is part of it) and its maps
  bool pattern_valid_ = false;
  int pattern_kind_ = -1;                // the kind the pattern (and its row order) was built for
  std::vector<int> order_, rank_;        // row -> LAMMPS's own slot, and back
  bool identity_order_ = true;
  std::vector<unsigned char> pfree_;     // free rows, in the preconditioner's order
  std::vector<double> pdiag_;            // the full diagonal, in that order
  std::vector<int> work_contact_;
  mutable std::vector<double> apply_r_, apply_z_;
  long pattern_builds_ = 0;
  long pattern_key_ = -1, pattern_m_ = -1;    // the contacts' topology number, their count
  std::vector<int> contact_lower_;       // per contact: its entry of L, or -1 (outside the block)
  std::vector<long> upper_ptr_;          // L^T (CSR rows, columns ascending)
  std::vector<int> upper_col_;
  std::vector<int> lower_to_upper_;     // per entry of L: its position in L^T
  std::vector<double> lower_scaled_, upper_scaled_;   // DIC/MDIC: W's rows / columns times 1 / d'
  double final_rr_ = -1.0, final_bb_ = 0.0;
  std::vector<unsigned char> free_;
  std::vector<double> inverse_diagonal_;    // 1 / d of the factor (Jacobi: of A)
  std::vector<long> lower_ptr_;             // the strictly lower rows of L (CSR)
  std::vector<int> lower_col_;
  std::vector<double> lower_val_;
  std::vector<double> dic_pivot_;           // DIC: d' (W's diagonal)
  // set-up work arrays, kept so that repeated solves reuse their memory
  std::vector<long> work_ptr_, work_fill_, work_at_lower_, work_at_upper_;
  std::vector<double> work_sum_;
  std::vector<int> work_col_;
  std::vector<double> work_val_;
  // eisenstat_cg's work vectors, kept between solves (grown with the graph, never shrunk)
  std::vector<double> cg_e_, cg_shift_, cg_u_, cg_yhat_, cg_r_, cg_p_, cg_q_, cg_ap_, cg_bhat_, cg_t_, cg_ed_, cg_slots_,
      cg_coupling_;
  std::vector<long> cg_cross_;
};

}    // namespace SinterPrecond

#endif
