/* Compiled field kernels of the Python fixes sinter/thermal (and the conductance laws they
   share): the per-contact arithmetic and the whole implicit heat step (eq 36) on a rank's own
   rows, fused into single passes so a coupling iteration costs no numpy temporaries over the
   contacts. The Python fixes stay the owners of the physics, the parameters and the order of
   work (fixes/fix_thermal.py, fixes/local_solves.py); the numpy forms these replace
   (fixes/thermal.py pair_conductance, fixes/local_solves.py trapezoidal_step_local with
   compiled=False) are the references the tests compare them with, per atom id and per contact
   (tests/test_kernels.py).

   Conventions are those of fix_sinter_comm.cpp: contacts (ci own, cj own or ghost slot), slots
   0..nlocal-1 own atoms then ghosts; ghost values come from LAMMPS's forward communication
   through fix SINTER/COMM, ghost rows are folded into their owners by its reverse
   communication. */
#ifndef SINTER_KERNELS_H
#define SINTER_KERNELS_H

#include <cstdint>

extern "C" {

/* G_k (W/K) of contact k = (ci[k], cj[k]) from per-slot conductivities k_slot (W/(m K)), the
   contact radius a (m) and the centre distance d (m): law 0 "zohdi" (eq 33-34) K_ij pi a^2 / d
   (0 where d <= 0), law 1 "radius" 2 K_ij a, K_ij = 2 k_i k_j / (k_i + k_j) (0 where both are
   0). Returns 0, or -1 for an unknown law. */
int sinter_pair_conductance(int law, long m, const int64_t *ci, const int64_t *cj, const double *k_slot,
                            const double *a, const double *d, double *G);

/* The kernels below that take `mode` exchange ghost values as it says (the caller decides it per
   graph, the same on every rank: coupler/field_comm.py FieldComm.exchange_mode): 0 no exchange (one
   rank, no contact reaching a ghost slot), 1 fix SINTER/COMM's direct halo of these contacts
   (only the ghost slots that are contacts' partners are filled and folded), 2 LAMMPS's
   forward/reverse comm of every ghost. They return -2 for another mode.

   The two per-contact sums of eq 42's system in one pass, on own rows (collective: one forward
   exchange, two reverse): with x_own per own atom spread to the ghost slots, adjacency[s] = sum
   over the contacts at s of w_k x_(the other end) (the off-diagonal part of the weighted
   Laplacian applied to x: the right-hand side's pinned neighbours, folded) and degree[s] = sum of w_k (the Laplacian's diagonal, as
   sinter_contact_sum then a fold), both per own atom, summed in the same order as those. Returns
   0, or -1 (no such fix). */
int sinter_adjacency_degree(void *handle, const char *id, int mode, long m, const int64_t *ci, const int64_t *cj,
                            const double *w, long nlocal, long nslots, const double *x_own, double *adjacency,
                            double *degree);

/* One implicit trapezoidal step (eq 36) on own rows, the increment form of
   fixes/local_solves.py trapezoidal_step_local, in two halves around the solve (the CG is the
   plugin's sinter_pcg, called by the Python side between them, so it has one owner).

   sinter_trapezoid_prepare. Inputs: contacts and their conductances G; nwall particle-wall
   contacts (own atom wall_p, conductance wall_g, wall temperature wall_t); per own atom: held (1 =
   held at held_value), capacity_rate m C / dt (W/K), theta_now (K), rate_now (W, (Q + H)^n),
   joule (W, H^{n+1}); the weight phi. Outputs: the operator's weights w = phi G (per contact),
   its added diagonal extra (phi W + m C / dt) and full diagonal, the right-hand side rhs (W, 0 on
   held rows), the warm start x0 (K), per slot theta* (K; ghost slots filled) and, per own atom,
   rate_base (W): the heat rate at theta* without the Joule heat, -(L theta*) + wall power, so
   that a step with another Joule heat H' on the same network and state has the right-hand side
   (1 - phi) rate_now + phi (rate_base + H') on free rows, bitwise as this call would give it
   (fixes/local_solves.py reuses the rest). Returns 0, or -1 (no such fix). */
int sinter_trapezoid_prepare(void *handle, const char *id, int mode, long m, const int64_t *ci, const int64_t *cj,
                             const double *G, long nlocal, long nslots, long nwall, const int64_t *wall_p,
                             const double *wall_g, const double *wall_t, const unsigned char *held,
                             const double *held_value, const double *capacity_rate, const double *theta_now,
                             const double *rate_now, const double *joule, double phi, double *w, double *extra,
                             double *diagonal, double *rhs, double *x0, double *slots, double *rate_base);

/* sinter_trapezoid_finish: theta^{n+1} = theta* + x on free rows (x the solve's increment, K),
   its heat rate (Q + H)^{n+1} (W) and wall power (W) per own atom unless rate_next is null
   (then only theta^{n+1}; sinter_heat_rate gives the rest when it is wanted, bitwise the same);
   slots is prepare's theta* (overwritten). Returns 0, or -1 (no such fix). */
int sinter_trapezoid_finish(void *handle, const char *id, int mode, long m, const int64_t *ci, const int64_t *cj,
                            const double *G, long nlocal, long nslots, long nwall, const int64_t *wall_p,
                            const double *wall_g, const double *wall_t, const unsigned char *held,
                            const double *joule, const double *x, double *slots, double *theta_next,
                            double *rate_next, double *wall_power);

/* (Q + H)_i = -(L theta)_i + wall power_i + joule_i (W) and the wall power alone (W) per own atom
   at the own temperatures theta (K; ghost values by a forward exchange), the operations and
   order of sinter_trapezoid_finish's rate (collective). Returns 0, or -1 (no such fix). */
int sinter_heat_rate(void *handle, const char *id, int mode, long m, const int64_t *ci, const int64_t *cj, const double *G,
                     long nlocal, long nslots, long nwall, const int64_t *wall_p, const double *wall_g,
                     const double *wall_t, const double *joule, const double *theta, double *rate,
                     double *wall_power);
}

#endif
