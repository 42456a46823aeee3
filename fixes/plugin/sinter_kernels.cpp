/* Compiled field kernels, see sinter_kernels.h. */

#include "sinter_kernels.h"
#include "fix_sinter_comm.h"

#include "comm.h"
#include "lammps.h"
#include "modify.h"

#include <algorithm>
#include <cmath>
#include <vector>

using namespace LAMMPS_NS;

namespace {

// 2 x y / (x + y), 0 where x + y <= 0: the operations of fixes/electric.py harmonic_mean
inline double harmonic(double x, double y)
{
  const double total = x + y;
  return total > 0.0 ? 2.0 * x * y / total : 0.0;
}

// the conductance laws of fixes/thermal.py pair_conductance, operation for operation
inline double conductance(int law, double k_ij, double a, double d)
{
  if (law == 0) return d > 0.0 ? k_ij * (M_PI * a * a) / d : 0.0;
  return 2.0 * k_ij * a;
}

FixSinterComm *comm_fix(void *handle, const char *id)
{
  return dynamic_cast<FixSinterComm *>(((LAMMPS *) handle)->modify->get_fix_by_id(id));
}

// How a kernel's exchanges run (decided by the caller per graph, the same on every rank:
// coupler/field_comm.py FieldComm.exchange_mode): 0 none (one rank, no contact reaches a ghost slot:
// no ghost value is read and every ghost row of a sum is zero), 1 the direct halo of these
// contacts (fix SINTER/COMM, built with them), 2 LAMMPS's forward/reverse comm of every ghost.
constexpr int EXCHANGE_NONE = 0, EXCHANGE_DIRECT = 1, EXCHANGE_LAMMPS = 2;

// owners' values of slots (nlocal filled) to their ghost slots (with the direct halo: the
// ghost slots that are contacts' partners; no other ghost slot is read)
void spread(FixSinterComm *fix, int mode, double *slots)
{
  if (mode != EXCHANGE_NONE) fix->exchange_forward(slots, mode == EXCHANGE_DIRECT);
}

// ghost slots' partial sums added into their owners (with the direct halo: the ghost slots
// that are contacts' partners, the only ones a contact sum writes)
void fold(FixSinterComm *fix, int mode, double *slots)
{
  fix->reverse_max = 0;
  if (mode != EXCHANGE_NONE) fix->exchange_reverse(slots, mode == EXCHANGE_DIRECT);
}

}    // namespace

extern "C" int sinter_pair_conductance(int law, long m, const int64_t *ci, const int64_t *cj,
                                       const double *k_slot, const double *a, const double *d, double *G)
{
  if (law != 0 && law != 1) return -1;
  for (long k = 0; k < m; k++) G[k] = conductance(law, harmonic(k_slot[ci[k]], k_slot[cj[k]]), a[k], d[k]);
  return 0;
}

extern "C" int sinter_adjacency_degree(void *handle, const char *id, int mode, long m, const int64_t *ci, const int64_t *cj,
                                       const double *w, long nlocal, long nslots, const double *x_own,
                                       double *adjacency, double *degree)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  if (mode < EXCHANGE_NONE || mode > EXCHANGE_LAMMPS) return -2;
  // kept between calls, as in heat_rate below
  static std::vector<double> slots, adjacency_slots, degree_slots;
  slots.resize(nslots);
  adjacency_slots.assign(nslots, 0.0);
  degree_slots.assign(nslots, 0.0);
  std::copy(x_own, x_own + nlocal, slots.begin());
  spread(fix, mode, slots.data());
  for (long k = 0; k < m; k++) {    // the adjacency product and sinter_contact_sum, in one pass
    adjacency_slots[ci[k]] += w[k] * slots[cj[k]];
    adjacency_slots[cj[k]] += w[k] * slots[ci[k]];
    degree_slots[ci[k]] += w[k];
    degree_slots[cj[k]] += w[k];
  }
  fold(fix, mode, adjacency_slots.data());
  fold(fix, mode, degree_slots.data());
  std::copy(adjacency_slots.begin(), adjacency_slots.begin() + nlocal, adjacency);
  std::copy(degree_slots.begin(), degree_slots.begin() + nlocal, degree);
  return 0;
}

// the rate of heat_rate below from its folded conductive product (own rows)
static void rate_from_product(const double *product, long nlocal, long nwall, const int64_t *wall_p,
                              const double *wall_g, const double *wall_t, const double *joule, const double *slots,
                              double *out, double *walls_out, double *base_out)
{
  std::fill(walls_out, walls_out + nlocal, 0.0);
  for (long q = 0; q < nwall; q++) walls_out[wall_p[q]] += wall_g[q] * (wall_t[q] - slots[wall_p[q]]);
  for (long s = 0; s < nlocal; s++) {
    const double base = -product[s] + walls_out[s];
    if (base_out) base_out[s] = base;
    out[s] = base + joule[s];
  }
}

// (Q + H)_i at the temperatures slots[0..nlocal) (ghost slots filled here) into out, the walls'
// part alone into walls_out: -(L theta) + wall power + joule, in that order (heat_rate_local);
// base_out (if not null) the same without the Joule heat, so that base + joule is out bitwise
static void heat_rate(FixSinterComm *fix, int mode, long m, const int64_t *ci, const int64_t *cj,
                      const double *G, long nlocal, long nslots, long nwall, const int64_t *wall_p,
                      const double *wall_g, const double *wall_t, const double *joule, double *slots,
                      double *out, double *walls_out, double *base_out = nullptr)
{
  // kept between calls (one LAMMPS instance per process calls this, one thread): fresh buffers
  // of this size are fresh pages, whose first-touch faults cost as much as the arithmetic
  static std::vector<double> product;
  product.assign(nslots, 0.0);
  spread(fix, mode, slots);
  for (long k = 0; k < m; k++) {
    const double flow = G[k] * (slots[ci[k]] - slots[cj[k]]);
    product[ci[k]] += flow;
    product[cj[k]] -= flow;
  }
  fold(fix, mode, product.data());
  rate_from_product(product.data(), nlocal, nwall, wall_p, wall_g, wall_t, joule, slots, out, walls_out, base_out);
}

extern "C" int sinter_trapezoid_prepare(void *handle, const char *id, int mode, long m, const int64_t *ci,
                                        const int64_t *cj, const double *G, long nlocal, long nslots,
                                        long nwall, const int64_t *wall_p, const double *wall_g,
                                        const double *wall_t, const unsigned char *held,
                                        const double *held_value, const double *capacity_rate,
                                        const double *theta_now, const double *rate_now, const double *joule,
                                        double phi, double *w, double *extra, double *diagonal, double *rhs,
                                        double *x0, double *slots, double *rate_base)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  if (mode < EXCHANGE_NONE || mode > EXCHANGE_LAMMPS) return -2;
  static std::vector<double> degree, wall_diagonal, rate_star, walls, product;
  degree.assign(nslots, 0.0);
  product.assign(nslots, 0.0);
  wall_diagonal.assign(nlocal, 0.0);
  rate_star.resize(nlocal);
  walls.resize(nlocal);
  // theta* = theta^n with the held particles at their value, spread to the ghost slots
  for (long s = 0; s < nlocal; s++) slots[s] = held[s] ? held_value[s] : theta_now[s];
  spread(fix, mode, slots);
  // one pass over the contacts: the operator's weights and degrees, and the conductive flows at
  // theta* (heat_rate's product); each sum is accumulated in contact order, as in two passes
  for (long k = 0; k < m; k++) {
    const int64_t a = ci[k], b = cj[k];
    w[k] = phi * G[k];
    degree[a] += w[k];
    degree[b] += w[k];
    const double flow = G[k] * (slots[a] - slots[b]);
    product[a] += flow;
    product[b] -= flow;
  }
  fold(fix, mode, degree.data());
  for (long q = 0; q < nwall; q++) wall_diagonal[wall_p[q]] += wall_g[q];
  for (long s = 0; s < nlocal; s++) {
    extra[s] = phi * wall_diagonal[s] + capacity_rate[s];
    diagonal[s] = degree[s] + extra[s];
  }
  // right-hand side (1 - phi) (Q + H)^n + phi (Q + H)(theta*) on free rows (heat_rate's
  // operations on the product above); the warm start is the explicit increment (Q + H)^n / (m C / dt)
  fold(fix, mode, product.data());
  rate_from_product(product.data(), nlocal, nwall, wall_p, wall_g, wall_t, joule, slots, rate_star.data(),
                    walls.data(), rate_base);
  for (long s = 0; s < nlocal; s++) {
    rhs[s] = held[s] ? 0.0 : (1.0 - phi) * rate_now[s] + phi * rate_star[s];
    x0[s] = capacity_rate[s] > 0.0 ? rate_now[s] / capacity_rate[s] : 0.0;
  }
  return 0;
}

extern "C" int sinter_trapezoid_finish(void *handle, const char *id, int mode, long m, const int64_t *ci,
                                       const int64_t *cj, const double *G, long nlocal, long nslots,
                                       long nwall, const int64_t *wall_p, const double *wall_g,
                                       const double *wall_t, const unsigned char *held, const double *joule,
                                       const double *x, double *slots, double *theta_next, double *rate_next,
                                       double *wall_power)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  if (mode < EXCHANGE_NONE || mode > EXCHANGE_LAMMPS) return -2;
  for (long s = 0; s < nlocal; s++) {
    theta_next[s] = held[s] ? slots[s] : slots[s] + x[s];
    slots[s] = theta_next[s];
  }
  if (rate_next)
    heat_rate(fix, mode, m, ci, cj, G, nlocal, nslots, nwall, wall_p, wall_g, wall_t, joule, slots,
              rate_next, wall_power);
  return 0;
}

extern "C" int sinter_heat_rate(void *handle, const char *id, int mode, long m, const int64_t *ci, const int64_t *cj,
                                const double *G, long nlocal, long nslots, long nwall, const int64_t *wall_p,
                                const double *wall_g, const double *wall_t, const double *joule,
                                const double *theta, double *rate, double *wall_power)
{
  FixSinterComm *fix = comm_fix(handle, id);
  if (!fix) return -1;
  if (mode < EXCHANGE_NONE || mode > EXCHANGE_LAMMPS) return -2;
  static std::vector<double> slots;    // kept between calls, as in heat_rate
  slots.resize(nslots);
  std::copy(theta, theta + nlocal, slots.begin());
  heat_rate(fix, mode, m, ci, cj, G, nlocal, nslots, nwall, wall_p, wall_g, wall_t, joule, slots.data(),
            rate, wall_power);
  return 0;
}
