/* The cluster search of the distributed current solves, see sinter_cluster.h. */

#include "sinter_cluster.h"
#include "fix_sinter_comm.h"

#include "comm.h"
#include "lammps.h"
#include "modify.h"

#include <algorithm>
#include <mpi.h>
#include <vector>

using namespace LAMMPS_NS;

extern "C" long sinter_components(long m, const int64_t *i, const int64_t *j, const unsigned char *connected,
                                  long n, int64_t *label);    // fix_sinter_comm.cpp: the local union-find

namespace {

// work arrays kept between calls (sized to the graph, grown when it grows): a search runs per
// coupling iteration, and fresh pages for every call cost more than the search itself
struct ClusterWork {
  std::vector<int64_t> label;
  std::vector<double> slots, best;
};
ClusterWork work;

}    // namespace

extern "C" int sinter_cluster_max(void *handle, const char *id, long m, const int64_t *ci, const int64_t *cj,
                                  const unsigned char *connected, long nlocal, long nslots, long k, double *values,
                                  long *passes)
{
  auto *lmp = (LAMMPS *) handle;
  auto *fix = dynamic_cast<FixSinterComm *>(lmp->modify->get_fix_by_id(id));
  if (!fix) return -1;
  work.label.resize(nslots);
  work.slots.resize(nslots);
  const long count = sinter_components(m, ci, cj, connected, nslots, work.label.data());
  work.best.resize(count);
  const int64_t *label = work.label.data();
  double *slots = work.slots.data(), *best = work.best.data();
  *passes = 0;
  // one rank, no contact reaching a ghost slot: every cluster is local, one pass is the answer
  // (the general loop's exchanges would bring back only the own values, and its second pass
  // would see no change)
  bool local = lmp->comm->nprocs == 1;
  for (long q = 0; q < m && local; q++) local = !(connected[q] && (cj[q] >= nlocal || ci[q] >= nlocal));
  if (local) {
    for (long c = 0; c < k; c++) {
      std::fill(best, best + count, 0.0);    // the indicators are non-negative
      for (long s = 0; s < nlocal; s++) best[label[s]] = std::max(best[label[s]], values[s * k + c]);
      for (long s = 0; s < nlocal; s++) values[s * k + c] = best[label[s]];
    }
    *passes = 1;
    return 0;
  }
  while (true) {
    int changed = 0;
    for (long c = 0; c < k; c++) {
      for (long s = 0; s < nlocal; s++) slots[s] = values[s * k + c];
      fix->vector_data = slots;
      fix->exchanges++;
      lmp->comm->forward_comm(fix);
      std::fill(best, best + count, 0.0);    // the indicators are non-negative
      for (long s = 0; s < nslots; s++) best[label[s]] = std::max(best[label[s]], slots[s]);
      for (long s = 0; s < nslots; s++) slots[s] = best[label[s]];
      fix->reverse_max = 1;
      fix->exchanges++;
      lmp->comm->reverse_comm(fix);
      fix->reverse_max = 0;
      fix->vector_data = nullptr;
      for (long s = 0; s < nlocal; s++) {
        if (slots[s] != values[s * k + c]) changed = 1;
        values[s * k + c] = slots[s];
      }
    }
    int any = 0;
    MPI_Allreduce(&changed, &any, 1, MPI_INT, MPI_MAX, lmp->world);
    ++*passes;
    if (!any) break;
  }
  return 0;
}
