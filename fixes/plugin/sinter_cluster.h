/* The cluster search of the distributed current solves, compiled: for every own atom the
   maximum of a few non-negative per-atom indicators (e.g. "touches electrode k") over its whole
   contact cluster, across MPI ranks. The numpy form it replaces is fixes/distributed.py
   _cluster_max_numpy (the reference tests/test_cluster.py compares it with, per atom id, on 1,
   2 and 4 ranks); fixes/distributed.py cluster_max calls this one when the plugin is loaded.

   Conventions are those of fix_sinter_comm.cpp: contacts (ci own, cj own or ghost slot), slots
   0..nlocal-1 own atoms then ghosts; ghost values come from LAMMPS's forward communication
   through fix SINTER/COMM, ghost slots' values reach their owners by its reverse
   communication with the maximum. */
#ifndef SINTER_CLUSTER_H
#define SINTER_CLUSTER_H

#include <cstdint>

extern "C" {

/* values (nlocal x k, row-major, in place): each own atom's indicators replaced by their maxima
   over its cluster (contacts with connected[c] != 0 join their ends). Local clusters by
   union-find over all nslots slots (a ghost slot links the own atoms touching it); their maxima
   cross rank boundaries through the ghost slots, forward then back (max), one column at a
   time, and a max-reduction over ranks after each pass decides whether any rank still saw a
   change: the same exchanges and reductions in the same order on every rank. On one rank with
   no connected contact reaching a ghost slot one pass without exchanges is the answer. *passes
   = the passes made (= reductions; at least 1). Returns 0, or -1 (no fix SINTER/COMM `id`). */
int sinter_cluster_max(void *handle, const char *id, long m, const int64_t *ci, const int64_t *cj,
                       const unsigned char *connected, long nlocal, long nslots, long k, double *values,
                       long *passes);
}

#endif
