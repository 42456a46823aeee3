/* Bond forces of fix sinter/bond (eq 18-19), see fix_sinter_bonds.h.

   Psi_ij = K_b(theta) |eps_ij|^p_b A_ij n_ij pulls the two ends together, eps_ij =
   (d - (R_i + R_j)) / (R_i + R_j), K_b(theta) = K_b 2 s_i s_j / (s_i + s_j) with the
   stiffness factors FACTOR (NULL: constant), A_ij the neck area kept from formation; a bond
   whose strain exceeds `rupture` is marked broken and exerts no force until the Python fix
   forgets (re-run) or commits (accept) the ruptures. The operations and their order are those
   of the numpy implementation this replaces (fixes/fix_bond.py before issue 17): per bond the
   same force bit for bit; per atom the bond forces are summed first over the bonds whose lower-
   tag end is local, then over those whose higher-tag end is local, and added to f once. Each
   rank adds the forces on its own local atoms only (no reverse communication), so a bond's
   partner must be a local or ghost atom (the Python fix checks the ghost cutoff). */

#include "fix_sinter_bonds.h"

#include "atom.h"
#include "domain.h"
#include "error.h"
#include "lammps.h"
#include "modify.h"
#include "neighbor.h"

#include <cmath>
#include <cstring>

using namespace LAMMPS_NS;
using namespace FixConst;

FixSinterBonds::FixSinterBonds(LAMMPS *lmp, int narg, char **arg) :
    Fix(lmp, narg, arg), lost_partners(0), forget_pending(0), indexed_at_build(-1)
{
  if (narg != 7)
    error->all(FLERR, "fix SINTER/BONDS: usage 'fix ID all SINTER/BONDS K_b p_b rupture FACTOR|NULL'");
  stiffness = utils::numeric(FLERR, arg[3], false, lmp);
  exponent = utils::numeric(FLERR, arg[4], false, lmp);
  rupture = (strcmp(arg[5], "inf") == 0) ? INFINITY : utils::numeric(FLERR, arg[5], false, lmp);
  if (strcmp(arg[6], "NULL") != 0) factor_name = arg[6];
  if (atom->map_style == Atom::MAP_NONE)
    error->all(FLERR, "fix SINTER/BONDS needs an atom map (atom_modify map array or hash)");
}

int FixSinterBonds::setmask()
{
  return POST_FORCE;
}

void FixSinterBonds::setup(int vflag)
{
  indexed_at_build = -1;   // a run's set-up may have exchanged, sorted or added atoms
  post_force(vflag);
}

/* The local/ghost indices of both ends of this rank's bonds (either end local), in bond order. */
void FixSinterBonds::index_bonds()
{
  const int nlocal = atom->nlocal;
  sel.clear();
  ia.clear();
  ib.clear();
  lost.clear();
  for (size_t b = 0; b < tag_i.size(); b++) {
    const int a_index = atom->map((tagint) tag_i[b]);
    const int b_index = atom->map((tagint) tag_j[b]);
    const bool mine = (a_index >= 0 && a_index < nlocal) || (b_index >= 0 && b_index < nlocal);
    if (!mine) continue;
    if (a_index < 0 || b_index < 0) {
      lost.push_back((int) b);
      continue;
    }
    sel.push_back((int) b);
    ia.push_back(a_index);
    ib.push_back(b_index);
  }
  indexed_at_build = neighbor->ncalls;
}

void FixSinterBonds::post_force(int /*vflag*/)
{
  if (forget_pending) {
    std::fill(broken.begin(), broken.end(), 0);
    forget_pending = 0;
  }
  const size_t nbonds = tag_i.size();
  if (nbonds == 0) return;
  const int nlocal = atom->nlocal;
  double **x = atom->x;
  double **f = atom->f;

  if (indexed_at_build != neighbor->ncalls) index_bonds();
  for (const int b : lost)   // reported by the Python fix after the window
    if (!broken[b]) lost_partners++;

  double *s = nullptr;
  if (!factor_name.empty()) {
    int flag, cols;
    const int index = atom->find_custom(factor_name.c_str(), flag, cols);
    if (index < 0 || flag != 1 || cols != 0)
      error->all(FLERR, "fix SINTER/BONDS: per-atom double property {} not found", factor_name);
    s = atom->dvector[index];
  }

  const int *periodicity = domain->periodicity;
  const double prd[3] = {domain->xprd, domain->yprd, domain->zprd};
  const bool periodic = periodicity[0] || periodicity[1] || periodicity[2];
  const bool square = (exponent == 2.0);
  const size_t nsel = sel.size();
  // (the per-step arithmetic reads the vectors through local pointers: writing a double may
  // alias a vector's own pointer for the compiler, which then reloads them on every bond)
  pull.resize(3 * nsel);    // read only where `active` is set, and written there
  active.assign(nsel, 0);
  const int *selected = sel.data(), *end_a = ia.data(), *end_b = ib.data();
  const double *rsums = radius_sum.data(), *areas = area.data();
  unsigned char *is_broken = broken.data(), *is_active = active.data();
  double *pulls = pull.data();
  for (size_t k = 0; k < nsel; k++) {
    const int bond = selected[k];
    if (is_broken[bond]) continue;
    const int a = end_a[k], bb = end_b[k];
    double dx[3] = {x[a][0] - x[bb][0], x[a][1] - x[bb][1], x[a][2] - x[bb][2]};
    if (periodic)
      for (int dim = 0; dim < 3; dim++)   // minimum image (a ghost may be a periodic image)
        if (periodicity[dim]) dx[dim] -= prd[dim] * std::nearbyint(dx[dim] / prd[dim]);
    // |dx| summed as numpy's einsum("ij,ij->i") does for 3 columns (x^2 + z^2) + y^2 (measured
    // on the pinned numpy): the forces equal the former numpy implementation bit for bit
    const double d = std::sqrt((dx[0] * dx[0] + dx[2] * dx[2]) + dx[1] * dx[1]);
    const double rsum = rsums[bond];
    const double eps = (d - rsum) / rsum;
    if (eps > rupture) {
      is_broken[bond] = 1;
      continue;
    }
    const double strain = square ? eps * eps : std::pow(std::fabs(eps), exponent);
    double magnitude = stiffness * areas[bond] * strain;
    if (s) magnitude *= 2.0 * s[a] * s[bb] / (s[a] + s[bb]);
    const double scale = (d > 0.0) ? magnitude / d : 0.0;
    pulls[3 * k] = dx[0] * scale;
    pulls[3 * k + 1] = dx[1] * scale;
    pulls[3 * k + 2] = dx[2] * scale;
    is_active[k] = 1;
  }

  // sums per local atom: first the lower-tag ends (pulled towards b), then the higher-tag ends
  fbond.assign(3 * (size_t) nlocal, 0.0);
  double *sums = fbond.data();
  for (size_t k = 0; k < nsel; k++)
    if (is_active[k] && end_a[k] < nlocal) {
      double *to = sums + 3 * (size_t) end_a[k];
      const double *from = pulls + 3 * k;
      to[0] += -from[0];
      to[1] += -from[1];
      to[2] += -from[2];
    }
  for (size_t k = 0; k < nsel; k++)
    if (is_active[k] && end_b[k] < nlocal) {
      double *to = sums + 3 * (size_t) end_b[k];
      const double *from = pulls + 3 * k;
      to[0] += from[0];
      to[1] += from[1];
      to[2] += from[2];
    }
  for (int i = 0; i < nlocal; i++) {
    f[i][0] += sums[3 * i];
    f[i][1] += sums[3 * i + 1];
    f[i][2] += sums[3 * i + 2];
  }
}

/* ---- C entry points for fixes/fix_bond.py (ctypes; every rank calls them) ---------------- */

static FixSinterBonds *bond_fix(void *handle, const char *id)
{
  auto lmp = (LAMMPS *) handle;
  return dynamic_cast<FixSinterBonds *>(lmp->modify->get_fix_by_id(id));
}

/* Replace the bond list (n bonds); clears the rupture flags. Returns 0, -1 if no such fix. */
extern "C" int sinter_bonds_set(void *handle, const char *id, long n, const int64_t *tag_i,
                                const int64_t *tag_j, const double *area, const double *radius_sum)
{
  FixSinterBonds *fix = bond_fix(handle, id);
  if (!fix) return -1;
  fix->tag_i.assign(tag_i, tag_i + n);
  fix->tag_j.assign(tag_j, tag_j + n);
  fix->area.assign(area, area + n);
  fix->radius_sum.assign(radius_sum, radius_sum + n);
  fix->broken.assign(n, 0);
  fix->bonds_replaced();
  fix->forget_pending = 0;
  return 0;
}

/* Copy the rupture flags (n = the list's length) into out; returns n, or -1. */
extern "C" long sinter_bonds_broken(void *handle, const char *id, unsigned char *out)
{
  FixSinterBonds *fix = bond_fix(handle, id);
  if (!fix) return -1;
  std::memcpy(out, fix->broken.data(), fix->broken.size());
  return (long) fix->broken.size();
}

/* what: 0 = forget the ruptures at the next force evaluation, 1 = forget them now;
   returns the lost-partner count so far (and resets it), or -1. */
extern "C" long sinter_bonds_control(void *handle, const char *id, int what)
{
  FixSinterBonds *fix = bond_fix(handle, id);
  if (!fix) return -1;
  if (what == 0) fix->forget_pending = 1;
  if (what == 1) std::fill(fix->broken.begin(), fix->broken.end(), 0);
  const long lost = fix->lost_partners;
  fix->lost_partners = 0;
  return lost;
}
