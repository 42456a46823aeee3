/* Ghost communication and contact finding for the distributed field solves, see
   fix_sinter_comm.h. */

#include "fix_sinter_comm.h"
#include "granular_soften.h"    // zohdi_contact_radius_sq: the contact area of eq 7-12, one definition

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "force.h"
#include "lammps.h"
#include "memory.h"
#include "modify.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "pair.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <mpi.h>

using namespace LAMMPS_NS;
using namespace FixConst;

FixSinterComm::FixSinterComm(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), vector_data(nullptr), reverse_max(0), forward_values(0), reverse_values(0),
    exchanges(0), previous_nlocal(-1), slots_same(false)
{
  if (narg != 3) error->all(FLERR, "fix SINTER/COMM: usage 'fix ID all SINTER/COMM'");
  comm_forward = 1;
  comm_reverse = 1;
}

int FixSinterComm::setmask()
{
  return 0;    // no stage of LAMMPS's time step: it acts only when the Python side asks
}

int FixSinterComm::pack_forward_comm(int n, int *list, double *buf, int /*pbc_flag*/, int * /*pbc*/)
{
  for (int k = 0; k < n; k++) buf[k] = vector_data[list[k]];
  forward_values += n;
  return n;
}

void FixSinterComm::unpack_forward_comm(int n, int first, double *buf)
{
  for (int k = 0; k < n; k++) vector_data[first + k] = buf[k];
}

int FixSinterComm::pack_reverse_comm(int n, int first, double *buf)
{
  for (int k = 0; k < n; k++) buf[k] = vector_data[first + k];
  reverse_values += n;
  return n;
}

void FixSinterComm::unpack_reverse_comm(int n, int *list, double *buf)
{
  if (reverse_max) {
    for (int k = 0; k < n; k++) vector_data[list[k]] = std::max(vector_data[list[k]], buf[k]);
  } else {
    for (int k = 0; k < n; k++) vector_data[list[k]] += buf[k];
  }
}

/* The touching pairs (d < R_i + R_j) of the pair style's neighbour list, each pair once over
   all ranks: with newton on LAMMPS lists a cross-rank pair on one rank only; with newton off it
   lists it on both, and the rank keeps it where tag_i < tag_j. With an atom map the partner is
   recorded as the map's image of its tag (the owned atom when this rank owns it), so the values
   of one remote atom sit in one ghost slot and a periodic image of an own atom is the atom.
   The first `capacity` pairs are written into i, j, d, a, area (the caller's arrays: no copy is
   kept here, so a graph costs its 40 B per contact once); the count is returned even when it
   exceeds `capacity` (the caller then calls again with larger arrays), or -1 when the pair
   style has no neighbour list of its own. */
long FixSinterComm::find_contacts(long capacity, int64_t *ci, int64_t *cj, double *cd, double *ca,
                                  double *carea)
{
  Pair *pair = force->pair;
  if (!pair || !pair->list) return -1;
  NeighList *list = pair->list;
  double **x = atom->x;
  double *radius = atom->radius;
  tagint *tag = atom->tag;
  const int nlocal = atom->nlocal;
  const int newton = force->newton_pair;
  // without an atom map (atom_modify map) the partner stays the image the list holds: a remote
  // atom may then fill two ghost slots, and an own atom's periodic image is a slot of its own;
  // both exchanges remain exact (every image is filled, every image's sum is folded back)
  const bool has_map = atom->map_style != Atom::MAP_NONE;
  if (!radius) return -1;
  long count = 0;
  for (int ii = 0; ii < list->inum; ii++) {
    const int i = list->ilist[ii];
    const int *neighbours = list->firstneigh[i];
    for (int jj = 0; jj < list->numneigh[i]; jj++) {
      const int j = neighbours[jj] & NEIGHMASK;
      if (!newton && j >= nlocal && tag[i] > tag[j]) continue;
      const double dx = x[i][0] - x[j][0], dy = x[i][1] - x[j][1], dz = x[i][2] - x[j][2];
      const double d2 = dx * dx + dy * dy + dz * dz;
      const double reach = radius[i] + radius[j];
      if (d2 >= reach * reach) continue;
      if (tag[j] == tag[i]) continue;    // an atom touching its own periodic image: no exchange
      if (count < capacity) {
        int partner = j;    // an own atom is its map's image already
        if (has_map && j >= nlocal) {
          partner = atom->map(tag[j]);
          if (partner < 0) partner = j;
        }
        const double d = std::sqrt(d2);
        // the operations of fixes/geometry.py pair_contact_area on d (so the same bits)
        const double a2 = SinterGranular::zohdi_contact_radius_sq(d, radius[i], radius[j]);
        ci[count] = i;
        cj[count] = partner;
        cd[count] = d;
        ca[count] = std::sqrt(a2);
        carea[count] = M_PI * a2;
      }
      count++;
    }
  }
  const int nall = atom->nlocal + atom->nghost;
  slots_same = nlocal == previous_nlocal && previous_tag.size() == (size_t) nall
               && std::equal(tag, tag + nall, previous_tag.begin());
  if (!slots_same) {
    previous_nlocal = nlocal;
    previous_tag.assign(tag, tag + nall);
  }
  return count;
}

/* The direct halo of the contacts just found (collective): which rank owns each ghost slot
   that is a contact's partner comes from one LAMMPS forward comm of the ranks' numbers; each
   rank then tells the owners, by MPI_Alltoall(v), the tags it needs, and the owners look them
   up in the atom map. Without an atom map a ghost slot's tag may have several images on the
   owner's side as well; the owner sends its own atom (map), which every image is a copy of. */
void FixSinterComm::build_halo(const int64_t *contact_j, long m)
{
  Halo &h = halo;
  h.built = false;
  const int nlocal = atom->nlocal, nghost = atom->nghost, nslots = nlocal + nghost;
  h.nlocal = nlocal;
  h.nghost = nghost;
  h.neighbour_builds = neighbor->ncalls;
  h.covered.assign(nslots, 0);
  std::fill(h.covered.begin(), h.covered.begin() + nlocal, 1);
  std::vector<double> owner(nslots, (double) comm->me);
  const long long counted = forward_values;    // (the owners' numbers are no field value)
  vector_data = owner.data();
  comm->forward_comm(this);    // every rank takes part: the ghost slots learn their owners
  vector_data = nullptr;
  forward_values = counted;
  const int nprocs = comm->nprocs;
  std::vector<int> need_count(nprocs, 0), give_count(nprocs, 0);
  std::vector<int> slots;      // the partner ghost slots, each once, in slot order
  for (long k = 0; k < m; k++) {
    const int j = (int) contact_j[k];
    if (j >= nlocal && !h.covered[j]) {
      h.covered[j] = 1;
      slots.push_back(j);
    }
  }
  std::sort(slots.begin(), slots.end());
  bool ok = true;
  for (int j : slots) {
    const int p = (int) owner[j];
    if (p < 0 || p >= nprocs) ok = false;
    else need_count[p]++;
  }
  MPI_Alltoall(need_count.data(), 1, MPI_INT, give_count.data(), 1, MPI_INT, world);
  std::vector<int> need_start(nprocs + 1, 0), give_start(nprocs + 1, 0);
  for (int p = 0; p < nprocs; p++) {
    need_start[p + 1] = need_start[p] + need_count[p];
    give_start[p + 1] = give_start[p] + give_count[p];
  }
  // the needed slots grouped by owner (stable: slot order within a peer)
  h.recv_slot.assign(need_start[nprocs], 0);
  std::vector<tagint> need_tag(need_start[nprocs]);
  std::vector<int> fill(need_start.begin(), need_start.end() - 1);
  for (int j : slots) {
    const int p = (int) owner[j];
    if (p < 0 || p >= nprocs) continue;
    h.recv_slot[fill[p]] = j;
    need_tag[fill[p]++] = atom->tag[j];
  }
  std::vector<tagint> give_tag(give_start[nprocs]);
  MPI_Alltoallv(need_tag.data(), need_count.data(), need_start.data(), MPI_LMP_TAGINT, give_tag.data(),
                give_count.data(), give_start.data(), MPI_LMP_TAGINT, world);
  h.send_index.assign(give_start[nprocs], 0);
  for (int k = 0; k < give_start[nprocs]; k++) {
    const int local = atom->map(give_tag[k]);
    if (local < 0 || local >= nlocal) ok = false;
    else h.send_index[k] = local;
  }
  h.peers.clear();
  h.send_start.clear();
  h.recv_start.clear();
  for (int p = 0; p < nprocs; p++) {
    if (!need_count[p] && !give_count[p]) continue;
    h.peers.push_back(p);
    h.send_start.push_back(give_start[p]);
    h.recv_start.push_back(need_start[p]);
  }
  h.send_start.push_back(give_start[nprocs]);    // ends: the totals
  h.recv_start.push_back(need_start[nprocs]);
  // per peer the segment [start[q], start[q + 1]) needs the starts of consecutive peers only:
  // peers hold every rank with a segment, and ranks without one have empty segments
  h.send_buffer.resize(h.send_index.size());
  h.recv_buffer.resize(h.recv_slot.size());
  // agreed over the ranks (one reduction per build): a caller may then choose the direct halo
  // for a graph of these contacts from this answer alone, the same choice on every rank
  int mine = ok ? 1 : 0, all = mine;
  if (nprocs > 1) MPI_Allreduce(&mine, &all, 1, MPI_INT, MPI_MIN, world);
  h.built = all == 1;
}

bool FixSinterComm::halo_covers(long m, const int64_t *cj, long nlocal, long nslots)
{
  const Halo &h = halo;
  int ok = h.built && h.nlocal == atom->nlocal && h.nghost == atom->nghost && nlocal == atom->nlocal &&
           nslots == (long) h.covered.size() && h.neighbour_builds == neighbor->ncalls;
  for (long k = 0; ok && k < m; k++)
    if (cj[k] < 0 || cj[k] >= nslots || !h.covered[cj[k]]) ok = 0;
  if (comm->nprocs == 1) return ok == 1;
  int all = 0;
  MPI_Allreduce(&ok, &all, 1, MPI_INT, MPI_MIN, world);
  return all == 1;
}

// message tags of the direct halo (LAMMPS's own swaps use 0; no two exchanges overlap anyway)
static constexpr int HALO_FORWARD_TAG = 7301, HALO_REVERSE_TAG = 7302;

/* One message per peer: the values of `data` at `pack_index` (a peer's rows from `out_start`)
   go out through `out_buffer`, the peers' values arrive in `in_buffer` (rows from `in_start`);
   every message is posted before any is waited for, and a rank's own periodic images
   (peer == me) are copied. The forward exchange sends owners to ghost slots, the reverse one
   the mirror image: the same routine with the two sides' tables swapped. */
void FixSinterComm::halo_exchange(const double *data, const std::vector<int> &out_start,
                                  const std::vector<int> &pack_index, std::vector<double> &out_buffer,
                                  const std::vector<int> &in_start, std::vector<double> &in_buffer,
                                  int tag, long long &packed)
{
  const std::vector<int> &peers = halo.peers;
  const int npeers = (int) peers.size();
  std::vector<MPI_Request> requests;
  requests.reserve(2 * npeers);
  for (int q = 0; q < npeers; q++) {
    const int n = in_start[q + 1] - in_start[q];
    if (n && peers[q] != comm->me) {
      requests.emplace_back();
      MPI_Irecv(in_buffer.data() + in_start[q], n, MPI_DOUBLE, peers[q], tag, world, &requests.back());
    }
  }
  for (int q = 0; q < npeers; q++) {
    const int first = out_start[q], n = out_start[q + 1] - first;
    for (int k = first; k < first + n; k++) out_buffer[k] = data[pack_index[k]];
    packed += n;
    if (n && peers[q] != comm->me) {
      requests.emplace_back();
      MPI_Isend(out_buffer.data() + first, n, MPI_DOUBLE, peers[q], tag, world, &requests.back());
    } else if (n) {
      std::copy(out_buffer.begin() + first, out_buffer.begin() + first + n, in_buffer.begin() + in_start[q]);
    }
  }
  MPI_Waitall((int) requests.size(), requests.data(), MPI_STATUSES_IGNORE);
}

/* Counted as LAMMPS's comm is (values packed). */
void FixSinterComm::exchange_forward(double *data, bool direct)
{
  exchanges++;
  if (!direct) {
    vector_data = data;
    comm->forward_comm(this);
    vector_data = nullptr;
    return;
  }
  Halo &h = halo;
  halo_exchange(data, h.send_start, h.send_index, h.send_buffer, h.recv_start, h.recv_buffer,
                HALO_FORWARD_TAG, forward_values);
  for (size_t k = 0; k < h.recv_slot.size(); k++) data[h.recv_slot[k]] = h.recv_buffer[k];
}

void FixSinterComm::exchange_reverse(double *data, bool direct)
{
  exchanges++;
  if (!direct) {
    vector_data = data;
    comm->reverse_comm(this);
    vector_data = nullptr;
    return;
  }
  Halo &h = halo;
  halo_exchange(data, h.recv_start, h.recv_slot, h.recv_buffer, h.send_start, h.send_buffer,
                HALO_REVERSE_TAG, reverse_values);
  // in peer order, each peer's values in slot order: the same order on any run of this layout
  for (size_t k = 0; k < h.send_index.size(); k++) data[h.send_index[k]] += h.send_buffer[k];
}

/* ---- C entry points for coupler/engine.py (ctypes; every rank calls them together) ------- */

static FixSinterComm *comm_fix(void *handle, const char *id)
{
  auto lmp = (LAMMPS *) handle;
  return dynamic_cast<FixSinterComm *>(lmp->modify->get_fix_by_id(id));
}

/* Owners' values of data (nlocal + nghost doubles) to their ghost images. Returns 0, or -1. */
extern "C" int sinter_comm_forward(void *handle, const char *id, double *data)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  fix->vector_data = data;
  fix->exchanges++;
  ((LAMMPS *) handle)->comm->forward_comm(fix);
  fix->vector_data = nullptr;
  return 0;
}

/* Ghost slots of data summed into (take_max = 0) or maxed into (1) their owners. 0, or -1. */
extern "C" int sinter_comm_reverse(void *handle, const char *id, double *data, int take_max)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  fix->vector_data = data;
  fix->reverse_max = take_max;
  fix->exchanges++;
  ((LAMMPS *) handle)->comm->reverse_comm(fix);
  fix->vector_data = nullptr;
  fix->reverse_max = 0;
  return 0;
}

/* counts[0..2] = values packed by forward comms, by reverse comms, exchanges. 0, or -1. */
extern "C" int sinter_comm_counts(void *handle, const char *id, long long *counts)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  counts[0] = fix->forward_values;
  counts[1] = fix->reverse_values;
  counts[2] = fix->exchanges;
  return 0;
}

/* The touching pairs into the caller's arrays (see find_contacts): returns their count (only
   the first `capacity` written), or -1 (no such fix, or a pair style without its own neighbour
   list: the caller falls back to compute pair/local). */
extern "C" long sinter_contacts_fill(void *handle, const char *id, long capacity, int64_t *i, int64_t *j,
                                     double *d, double *a, double *area)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  return fix->find_contacts(capacity, i, j, d, a, area);
}

/* The direct halo of the compiled CG's exchanges for the partners j[0..m) of the contacts the
   caller holds from its last sinter_contacts_fill (see build_halo; collective: every rank calls
   it once per fill that returned a count). Returns 1 (built on every rank: the kernels' and
   the CG's exchange mode 1 serves these contacts until the next build), 0 (not built on some
   rank), or -1 (no such fix). */
extern "C" int sinter_contacts_halo(void *handle, const char *id, const int64_t *j, long m)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  fix->build_halo(j, m);
  return fix->halo.built ? 1 : 0;
}

/* The matrix-free product of the distributed CG: y[s] = sum over contacts k touching slot s of
   w_k (x_s - x_other), for all n slots (y is overwritten); a contact's two ends may be own or
   ghost slots (the caller folds ghost rows into their owners). One pass over the m contacts. */
extern "C" void sinter_laplacian_apply(long m, const int64_t *i, const int64_t *j, const double *w,
                                       const double *x, long n, double *y)
{
  std::fill(y, y + n, 0.0);
  for (long k = 0; k < m; k++) {
    const double flow = w[k] * (x[i[k]] - x[j[k]]);
    y[i[k]] += flow;
    y[j[k]] -= flow;
  }
}

/* y[s] = sum of vi over the contacts whose end i is slot s plus vj over those whose end j is s
   (y of n slots overwritten): per-contact quantities summed per particle (degrees, heats). */
extern "C" void sinter_contact_sum(long m, const int64_t *i, const int64_t *j, const double *vi,
                                   const double *vj, long n, double *y)
{
  std::fill(y, y + n, 0.0);
  for (long k = 0; k < m; k++) {
    y[i[k]] += vi[k];
    y[j[k]] += vj[k];
  }
}

/* 1 if the last sinter_contacts_fill kept the slots of the call before it (nlocal, every slot's
   atom ID), else 0 (-1: no such fix): with the same pairs (the caller compares them with its
   copy) the topology did not change. */
extern "C" int sinter_contacts_slots_same(void *handle, const char *id)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  return fix->slots_same ? 1 : 0;
}

/* ---- the whole preconditioned CG of a distributed field solve, compiled ---------------------
   sinter_pcg: Jacobi, stats[0..2] only (the kernels' entry, sinter_kernels.h);
   sinter_pcg_preconditioned: any preconditioner, stats[0..9] (coupler/field_comm.py FieldComm.pcg).
   The same algorithm as fixes/distributed.py pcg (one product, i.e. one forward and one reverse
   exchange, and two reductions per iteration: p.Ap, then r.z and r.r together), so a solve costs
   no Python per iteration. The operator is (diag(extra) + L)_FF: x zero outside the free own
   atoms is spread to the ghost slots, the Laplacian of this rank's contacts applied over all
   slots, ghost rows folded into owners. The preconditioner (sinter_precond.h: 0 Jacobi, 1 IC0,
   2 MIC0 with relaxation omega, 3 DIC and 4 MDIC, run in Eisenstat's form) is built from this rank's block at every call (its
   sparsity pattern kept while pattern_key, a number naming the contacts, or -1, and the free rows stay the same): symmetric, so
   beta = r.z / r_old.z_old. free: per own atom 1 = unknown; diagonal: the full diagonal of each
   own row (all ranks' contacts + extra); b, x (x0 in, solution out) per own atom. stats: 0
   iterations, 1 reductions, 2 doubles reduced, 3 pivots reset, then nanoseconds of this rank in
   4 preconditioner set-up, 5 its applications, 6 products without their exchanges, 7 ghost
   exchanges, 8 reductions, 9 the whole call; 10 how often this kind's sparsity pattern has
   been built so far (a solve on the last one's contacts and free rows reuses it). Returns 0 (converged), 1 (maxiter reached: x is the last iterate),
   2 (p.Ap <= 0: not SPD), -1 (no such fix), -2 (unknown preconditioner or mode). mode: the
   ghost exchanges, sinter_kernels.h's modes as the caller decided them for the graph (the same
   on every rank), or -1 to decide here (a pass over the contacts and, on more ranks, one
   reduction: halo_covers). true_residual 0 (Jacobi only): *residual is the recurrence's at the
   last iteration, the value the convergence test read, and the answer's own true residual is
   not formed (one product and one reduction fewer); 1: the true residual of x. */
extern "C" int sinter_pcg_preconditioned(void *handle, const char *id, long m, const int64_t *ci,
                                         const int64_t *cj, const double *w, long nlocal, long nslots,
                                         const unsigned char *is_free, const double *extra,
                                         const double *diagonal, const double *b, double *x, double rtol,
                                         long maxiter, int preconditioner, double omega, long pattern_key,
                                         int mode, int true_residual, long *stats, double *residual)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  LAMMPS *lmp = (LAMMPS *) handle;
  using Clock = std::chrono::steady_clock;
  auto since = [](Clock::time_point t0) {
    return (long) std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - t0).count();
  };
  long setup_ns = 0, apply_ns = 0, product_ns = 0, exchange_ns = 0, reduce_ns = 0;
  auto t_setup = Clock::now();
  if (preconditioner < SinterPrecond::JACOBI || preconditioner > SinterPrecond::MDIC) return -2;
  SinterPrecond::LocalPreconditioner &precond = fix->preconditioners[preconditioner];
  // on one rank with no contact reaching a ghost slot, no ghost value is ever read and every
  // ghost row of a product is zero: the forward and reverse exchanges would change nothing
  // ghost exchanges (sinter_kernels.h's modes, the caller's per graph: 0 none, 1 the direct halo,
  // 2 LAMMPS's comm; -1: decided here, a pass over the contacts and, on more ranks, a reduction)
  if (mode < -1 || mode > 2) return -2;
  bool ghosts_read = mode != 0, direct = mode == 1;
  long reductions = 0;
  if (mode < 0) {
    ghosts_read = lmp->comm->nprocs > 1;
    for (long k = 0; k < m && !ghosts_read; k++) ghosts_read = cj[k] >= nlocal || ci[k] >= nlocal;
    // the direct halo when it holds every ghost partner of these contacts (one reduction)
    direct = fix->halo_covers(m, cj, nlocal, nslots);
    reductions = lmp->comm->nprocs > 1;    // halo_covers' agreement (one int)
  }
  // every element is written before it is read (ghost slots by the forward exchange)
  for (std::vector<double> *v : {&fix->cg_slots, &fix->cg_product}) v->resize(nslots);
  // DIC and MDIC factor their block with a share of its couplings to free ghost atoms taken off
  // the diagonal (SinterPrecond::INTERFACE_SHARE). A pair across a rank boundary is listed on one
  // of its two ranks: that rank learns whether the ghost end is free (a forward exchange of the
  // free flags), counts the coupling at both ends, and the ghost end's count goes to its owner
  // (a reverse exchange). Every rank makes both exchanges: the kind is the same on all.
  const double *factor_diagonal = diagonal;
  if ((preconditioner == SinterPrecond::DIC || preconditioner == SinterPrecond::MDIC) && ghosts_read) {
    std::vector<double> &flags = fix->cg_slots, &cross = fix->cg_product, &shifted = fix->cg_factor_diagonal;
    for (long s = 0; s < nlocal; s++) flags[s] = is_free[s] ? 1.0 : 0.0;
    fix->exchange_forward(flags.data(), direct);
    std::fill(cross.begin(), cross.end(), 0.0);
    for (long k = 0; k < m; k++)
      if (cj[k] >= nlocal && ci[k] < nlocal && is_free[ci[k]] && flags[cj[k]] > 0.5) {
        cross[ci[k]] += w[k];
        cross[cj[k]] += w[k];
      }
    fix->exchange_reverse(cross.data(), direct);
    shifted.resize(nlocal);
    for (long s = 0; s < nlocal; s++) shifted[s] = diagonal[s] - SinterPrecond::INTERFACE_SHARE * cross[s];
    factor_diagonal = shifted.data();
  }
  const long resets = precond.build(preconditioner, omega, m, ci, cj, w, nlocal, is_free, factor_diagonal,
                                    pattern_key);
  if (resets < 0) return -2;
  setup_ns = since(t_setup);
  for (std::vector<double> *v : {&fix->cg_r, &fix->cg_z, &fix->cg_p, &fix->cg_ap}) v->resize(nlocal);
  std::vector<double> &slots = fix->cg_slots, &product = fix->cg_product, &r = fix->cg_r, &z = fix->cg_z,
                      &p = fix->cg_p, &ap = fix->cg_ap;
  long reduced = reductions;
  auto allsum = [&](double *values, int k) {
    auto t0 = Clock::now();
    double out[4];
    MPI_Allreduce(values, out, k, MPI_DOUBLE, MPI_SUM, lmp->world);
    for (int q = 0; q < k; q++) values[q] = out[q];
    reductions++;
    reduced += k;
    reduce_ns += since(t0);
  };
  auto apply = [&](const double *v, double *out) {
    auto t0 = Clock::now();
    for (long s = 0; s < nlocal; s++) slots[s] = is_free[s] ? v[s] : 0.0;
    auto t1 = Clock::now();
    if (ghosts_read) fix->exchange_forward(slots.data(), direct);
    exchange_ns += since(t1);
    std::fill(product.begin(), product.end(), 0.0);
    for (long k = 0; k < m; k++) {
      const double flow = w[k] * (slots[ci[k]] - slots[cj[k]]);
      product[ci[k]] += flow;
      product[cj[k]] -= flow;
    }
    t1 = Clock::now();
    if (ghosts_read) fix->exchange_reverse(product.data(), direct);
    exchange_ns += since(t1);
    for (long s = 0; s < nlocal; s++) out[s] = is_free[s] ? product[s] + extra[s] * slots[s] : 0.0;
    product_ns += since(t0);
  };
  auto precondition = [&]() {
    auto t0 = Clock::now();
    precond.apply(r.data(), z.data());
    apply_ns += since(t0);
  };
  for (long s = 0; s < nlocal; s++) if (!is_free[s]) x[s] = 0.0;
  auto report = [&](long iterations, double rr, double bb) {
    *residual = bb > 0.0 ? std::sqrt(rr / bb) : 0.0;
    const long values[11] = {iterations, reductions, reduced, resets, setup_ns, apply_ns,
                             product_ns - exchange_ns, exchange_ns, reduce_ns, since(t_setup),
                             precond.pattern_builds()};
    std::copy(values, values + 11, stats);
  };
  if (preconditioner == SinterPrecond::DIC || preconditioner == SinterPrecond::MDIC) {    // Eisenstat's form
    auto exchange = [&](double *v, bool back) {
      if (!ghosts_read) return;
      auto t1 = Clock::now();
      if (back) fix->exchange_reverse(v, direct);
      else fix->exchange_forward(v, direct);
      exchange_ns += since(t1);
    };
    SinterPrecond::Exchange comm;
    comm.forward = [&](double *v) { exchange(v, false); };
    comm.reverse = [&](double *v) { exchange(v, true); };
    comm.allsum = allsum;
    comm.product = apply;
    comm.local = !ghosts_read;
    long iterations = 0;
    const int status = precond.eisenstat_cg(m, ci, cj, w, nslots, diagonal, b, x, rtol, maxiter, comm,
                                            &iterations, &apply_ns, &product_ns);
    if (precond.final_residual_sq() >= 0.0) {    // converged: its check was on the answer's true residual
      report(iterations, precond.final_residual_sq(), precond.final_rhs_sq());
      return status;
    }
    apply(x, ap.data());    // the true residual of the answer
    double rr = 0.0, bb = 0.0;
    for (long s = 0; s < nlocal; s++) {
      const double bs = is_free[s] ? b[s] : 0.0;
      rr += (bs - ap[s]) * (bs - ap[s]);
      bb += bs * bs;
    }
    double sums[2] = {rr, bb};
    allsum(sums, 2);
    report(iterations, sums[0], sums[1]);
    return status;
  }
  apply(x, ap.data());
  for (long s = 0; s < nlocal; s++) r[s] = (is_free[s] ? b[s] : 0.0) - ap[s];
  precondition();
  // sums accumulate in locals, copied into the reduction's buffer after the loop (a variable
  // whose address goes to the reduction would be stored and reloaded at every element)
  double rz0 = 0.0, bb0 = 0.0, rr0 = 0.0;
  for (long s = 0; s < nlocal; s++) {
    const double bs = is_free[s] ? b[s] : 0.0;
    rz0 += r[s] * z[s];
    bb0 += bs * bs;
    rr0 += r[s] * r[s];
  }
  double sums[3] = {rz0, bb0, rr0};
  allsum(sums, 3);
  double rz = sums[0], rr = sums[2];
  const double bb = sums[1];
  long iterations = 0;
  int status = 0;
  if (bb == 0.0) {
    for (long s = 0; s < nlocal; s++) x[s] = 0.0;
    rr = 0.0;
  } else {
    const double target = rtol * rtol * bb;
    p.assign(z.begin(), z.end());
    while (rr > target) {
      if (iterations >= maxiter) { status = 1; break; }
      apply(p.data(), ap.data());
      double pap_local = 0.0;
      for (long s = 0; s < nlocal; s++) pap_local += p[s] * ap[s];
      double pap[1] = {pap_local};
      allsum(pap, 1);
      if (!(pap[0] > 0.0)) { status = 2; break; }
      const double alpha = rz / pap[0];
      for (long s = 0; s < nlocal; s++) {
        x[s] += alpha * p[s];
        r[s] -= alpha * ap[s];
      }
      precondition();
      double rz_local = 0.0, rr_local = 0.0;
      for (long s = 0; s < nlocal; s++) {
        rz_local += r[s] * z[s];
        rr_local += r[s] * r[s];
      }
      double next[2] = {rz_local, rr_local};
      allsum(next, 2);
      const double beta = next[0] / rz;
      rz = next[0];
      rr = next[1];
      for (long s = 0; s < nlocal; s++) p[s] = z[s] + beta * p[s];
      iterations++;
    }
    // the true residual of the answer, not the recurrence's: after no iteration it is the
    // initial one (x is x0: the same product, the same sums); without true_residual the
    // recurrence's, which the convergence test above read (one product and reduction fewer)
    if (true_residual && iterations > 0) {
      apply(x, ap.data());
      double fr_local = 0.0;
      for (long s = 0; s < nlocal; s++) {
        const double rs = (is_free[s] ? b[s] : 0.0) - ap[s];
        fr_local += rs * rs;
      }
      double fr[1] = {fr_local};
      allsum(fr, 1);
      rr = fr[0];
    }
  }
  report(iterations, rr, bb);
  return status;
}

extern "C" int sinter_pcg(void *handle, const char *id, long m, const int64_t *ci, const int64_t *cj,
                          const double *w, long nlocal, long nslots, const unsigned char *is_free,
                          const double *extra, const double *diagonal, const double *b, double *x,
                          double rtol, long maxiter, long *stats, double *residual)
{
  long all[11];
  const int status = sinter_pcg_preconditioned(handle, id, m, ci, cj, w, nlocal, nslots, is_free, extra, diagonal,
                                               b, x, rtol, maxiter, SinterPrecond::JACOBI, 1.0, -1, -1, 1, all,
                                               residual);
  std::copy(all, all + 3, stats);
  return status;
}

/* Connected components of n slots joined by the contacts k with connected[k] != 0 (union-find
   with path halving, union by smaller root), labels 0..count-1 in order of first appearance.
   Returns the count. The local step of fixes/distributed.py cluster_max. */
extern "C" long sinter_components(long m, const int64_t *i, const int64_t *j, const unsigned char *connected,
                                  long n, int64_t *label)
{
  std::vector<int64_t> parent(n);
  for (long s = 0; s < n; s++) parent[s] = s;
  auto root = [&](int64_t s) {
    while (parent[s] != s) {
      parent[s] = parent[parent[s]];
      s = parent[s];
    }
    return s;
  };
  for (long k = 0; k < m; k++) {
    if (!connected[k]) continue;
    const int64_t a = root(i[k]), b = root(j[k]);
    if (a != b) parent[a < b ? b : a] = a < b ? a : b;
  }
  std::vector<int64_t> number(n, -1);
  long count = 0;
  for (long s = 0; s < n; s++) {
    const int64_t r = root(s);
    if (number[r] < 0) number[r] = count++;
    label[s] = number[r];
  }
  return count;
}
