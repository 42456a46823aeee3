/* What the stagger (coupler/coupling/loop.py) asks of LAMMPS's state between passes, without a
   LAMMPS command: the plugin fixes' contact state saved or restored at a window's checkpoint, and
   a fingerprint of the neighbour state for the cycle inference (``exact_repeat``).

   Contact state: ``fix_modify ID checkpoint save|restore`` of each fix named (the plugin's walls
   and contact history, their own modify_param), called directly: the same code, without the
   command's parsing and LAMMPS's input machinery (two commands per wall and window otherwise).

   Fingerprint:

   A LAMMPS pass started from a restored checkpoint is a deterministic function of the restored
   dynamic state (x, v, omega, f, torque, contact history: what coupler/engine.py restore()
   puts back), of what the mechanics reads from the sinter fixes (stiffness factors, bonds), and
   of what the restore leaves as it was: the neighbour state. That is the pair style's
   neighbour list (its order sets the order of the force sums), the positions of the last
   build (they decide when the next build happens), the order of the atoms and the ghost atoms'
   tags (a build numbers them), LAMMPS's build and sort schedule (the step of the last build,
   the next sort step, and the steps since the last build when a delay or an interval makes it
   matter). Two passes that start with equal such fingerprints and equal inputs evolve bitwise
   alike. The hash is FNV-1a over the raw 64-bit words: equal states give equal hashes; a
   collision (unequal states, equal hashes) has probability ~2^-64 per comparison. */

#include "atom.h"
#include "fix.h"
#include "force.h"
#include "lammps.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "modify.h"
#include "pair.h"

#include <cstdint>
#include <cstring>
#include <vector>

using namespace LAMMPS_NS;

namespace {

struct Fnv1a {
  // FNV-1a over 64-bit words (the trailing bytes one by one): ~1 ns per word, equal bytes give
  // equal hashes
  uint64_t h = 1469598103934665603ULL;
  void bytes(const void *data, size_t n)
  {
    const unsigned char *p = static_cast<const unsigned char *>(data);
    size_t k = 0;
    for (; k + 8 <= n; k += 8) {
      uint64_t w;
      std::memcpy(&w, p + k, 8);
      h = (h ^ w) * 1099511628211ULL;
    }
    for (; k < n; k++) h = (h ^ p[k]) * 1099511628211ULL;
  }
  template <class T> void value(T v) { bytes(&v, sizeof v); }
};

}    // namespace

/* The fingerprint of this rank's neighbour state into *out. Returns 0, or -1 when there is no
   pair style with a neighbour list of its own (then nothing can be said). */
extern "C" int sinter_neighbor_state(void *handle, uint64_t *out)
{
  auto lmp = static_cast<LAMMPS *>(handle);
  Pair *pair = lmp->force->pair;
  if (!pair || !pair->list) return -1;
  NeighList *list = pair->list;
  Atom *atom = lmp->atom;
  Neighbor *neighbor = lmp->neighbor;
  const int nlocal = atom->nlocal, nall = atom->nlocal + atom->nghost;

  Fnv1a f;
  f.value(nlocal);
  f.value(atom->nghost);
  f.bytes(atom->tag, sizeof(tagint) * (size_t) nall);
  double **xhold = neighbor->get_xhold();
  if (xhold && nlocal > 0) f.bytes(xhold[0], sizeof(double) * 3 * (size_t) nlocal);
  f.value(neighbor->lastcall);
  f.value(atom->nextsort);
  if (neighbor->delay > 0 || neighbor->every > 1) f.value(neighbor->ago);
  f.value(list->inum);
  f.bytes(list->ilist, sizeof(int) * (size_t) list->inum);
  for (int ii = 0; ii < list->inum; ii++) {
    const int i = list->ilist[ii];
    const int n = list->numneigh[i];
    f.value(n);
    f.bytes(list->firstneigh[i], sizeof(int) * (size_t) n);
  }
  *out = f.h;
  return 0;
}

/* fix_modify ID checkpoint save (what = 0) or restore (1) of each of the n fixes ids. Returns 0,
   -1 if a fix is missing or refuses (nothing is left half done: every fix is looked up first). */
extern "C" int sinter_contact_state(void *handle, int what, int n, const char **ids)
{
  auto lmp = static_cast<LAMMPS *>(handle);
  try {
    std::vector<Fix *> fixes;
    for (int k = 0; k < n; k++) {
      Fix *fix = lmp->modify->get_fix_by_id(ids[k]);
      if (!fix) return -1;
      fixes.push_back(fix);
    }
    char keyword[] = "checkpoint", save[] = "save", restore[] = "restore";
    char *args[2] = {keyword, what ? restore : save};
    for (Fix *fix : fixes)
      if (fix->modify_param(2, args) != 2) return -1;
  } catch (...) {
    return -1;
  }
  return 0;
}
