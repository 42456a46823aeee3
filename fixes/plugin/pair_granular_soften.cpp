/* pair_style granular/soften [cutoff] [factor NAME]

   pair_coeff I J <normal> ... [damping velocity|mass_velocity|viscoelastic|tsuji|coeff_restitution]
              tangential linear_nohistory xt mu | linear_history kt xt mu | mindlin kt|NULL xt mu
                         | mindlin_rescale kt|NULL xt mu
              [rolling none | sds k gamma mu] [twisting none | marshall | sds k damp mu]
              [limit_damping] [cutoff X]
     normal: hooke k damp | hertz/material E damp nu | zohdi K damp p

   The loop is PairGranular::compute() of LAMMPS 22 Jul 2025 (history in the fix
   SINTER_CONTACT_HISTORY, see fix_sinter_history.h); the per-contact stiffness
   prefactors are softened by the per-atom factors of the double
   property NAME (default "stiffness", i.e. fix property/atom d_stiffness ghost yes).
   The factors are forward-communicated to ghost atoms at every compute(), so a value
   written from Python between two runs reaches every rank's ghosts. */

#include "pair_granular_soften.h"

#include "fix_sinter_history.h"

#include "atom.h"
#include "comm.h"
#include "error.h"
#include "fix.h"
#include "force.h"
#include "memory.h"
#include "modify.h"
#include "neigh_list.h"
#include "neighbor.h"
#include "update.h"

#include <cmath>
#include <algorithm>
#include <cstring>
#include <utility>

using namespace LAMMPS_NS;
using namespace SinterGranular;

PairGranularSoften::PairGranularSoften(LAMMPS *lmp) : Pair(lmp)
{
  single_enable = 1;
  no_virial_fdotr_compute = 1;
  centroidstressflag = CENTROID_NOTAVAIL;
  finitecutflag = 1;
  single_extra = 12;
  svector = new double[single_extra];
  comm_forward = 1;
  models = nullptr;
  cutoff_type = nullptr;
  maxrad = nullptr;
  cutoff_global = -1.0;
  factor_name = "stiffness";
  factor_index = -1;
  freeze_group_bit = 0;
  size_history = 0;
  fix_history = nullptr;
}

PairGranularSoften::~PairGranularSoften()
{
  delete[] svector;
  if (allocated) {
    memory->destroy(setflag);
    memory->destroy(cutsq);
    memory->destroy(cutoff_type);
    for (int i = 0; i <= atom->ntypes; i++) delete[] models[i];
    delete[] models;
    delete[] maxrad;
  }
}

void PairGranularSoften::allocate()
{
  allocated = 1;
  int n = atom->ntypes;
  memory->create(setflag, n + 1, n + 1, "pair:setflag");
  for (int i = 1; i <= n; i++)
    for (int j = i; j <= n; j++) setflag[i][j] = 0;
  memory->create(cutsq, n + 1, n + 1, "pair:cutsq");
  memory->create(cutoff_type, n + 1, n + 1, "pair:cutoff_type");
  models = new ContactModel *[n + 1];
  for (int i = 0; i <= n; i++) models[i] = new ContactModel[n + 1];
  maxrad = new double[n + 1];
}

/* Per-atom factor array (owned + ghost), or nullptr when the property does not exist. */
double *PairGranularSoften::factors()
{
  int flag, cols;
  factor_index = atom->find_custom(factor_name.c_str(), flag, cols);
  if (factor_index < 0) return nullptr;
  if (flag != 1 || cols != 0)
    error->all(FLERR, "pair granular/soften: property {} must be a per-atom double vector (d_{})",
               factor_name, factor_name);
  return atom->dvector[factor_index];
}

void PairGranularSoften::compute(int eflag, int vflag)
{
  ev_init(eflag, vflag);

  double *s = factors();
  if (s) comm->forward_comm(this);

  double **x = atom->x;
  double **v = atom->v;
  double **f = atom->f;
  int *type = atom->type;
  double **omega = atom->omega;
  double **torque = atom->torque;
  double *radius = atom->radius;
  double *rmass = atom->rmass;
  int *mask = atom->mask;
  const int nlocal = atom->nlocal;
  const int newton_pair = force->newton_pair;
  double *special_lj = force->special_lj;

  const int inum = list->inum;
  int *ilist = list->ilist;
  int *numneigh = list->numneigh;
  int **firstneigh = list->firstneigh;

  ContactOut out;
  ContactIn in;
  double dx[3];
  in.dx = dx;
  in.dt = update->dt;
  // LAMMPS's set-up (run's first force evaluation) reads the history without advancing it
  in.history_update = update->setupflag ? 0 : 1;
  const int use_history = (size_history > 0);
  if (use_history && !fix_history->ready())
    error->all(FLERR, "Pair granular/soften: contact history used before a neighbour list was built");
  if (use_history) fix_history->slots_used();

  for (int ii = 0; ii < inum; ii++) {
    const int i = ilist[ii];
    const int itype = type[i];
    int *jlist = firstneigh[i];
    const int jnum = numneigh[i];
    const double radi = radius[i];
    const double si = s ? s[i] : 1.0;
    int *touch = use_history ? fix_history->touch_of(i) : nullptr;
    double *allhistory = use_history ? fix_history->values_of(i) : nullptr;

    for (int jj = 0; jj < jnum; jj++) {
      int j = jlist[jj];
      const double factor_lj = special_lj[sbmask(j)];
      j &= NEIGHMASK;
      if (factor_lj == 0) continue;

      const int jtype = type[j];
      const ContactModel &m = models[itype][jtype];

      dx[0] = x[i][0] - x[j][0];
      dx[1] = x[i][1] - x[j][1];
      dx[2] = x[i][2] - x[j][2];
      const double rsq = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
      const double radj = radius[j];
      const double radsum = radi + radj;
      if (!(rsq < radsum * radsum)) {
        // not touching: the contact's history starts again from zero
        if (use_history) {
          touch[jj] = 0;
          double *history = &allhistory[(size_t) size_history * jj];
          for (int k = 0; k < size_history; k++) history[k] = 0.0;
        }
        continue;
      }
      if (use_history) touch[jj] = 1;
      const double Reff = radi * radj / radsum;

      double mi = rmass[i], mj = rmass[j];
      double meff = mi * mj / (mi + mj);
      if (mask[i] & freeze_group_bit) meff = mj;
      if (mask[j] & freeze_group_bit) meff = mi;

      const double sj = s ? s[j] : 1.0;
      in.r = sqrt(rsq);
      in.radi = radi;
      in.radj = radj;
      in.Reff = Reff;
      in.vi = v[i];
      in.vj = v[j];
      in.omegai = omega[i];
      in.omegaj = omega[j];
      in.meff = meff;
      in.kn = softened_kn(m, si, sj);
      in.phi = softening_ratio(m, si, sj);
      in.history = use_history ? &allhistory[(size_t) size_history * jj] : nullptr;
      contact_forces(m, PAIR, in, out);

      double *forces = out.forces, *torquesi = out.torquesi, *torquesj = out.torquesj;
      for (int k = 0; k < 3; k++) {
        forces[k] *= factor_lj;
        torquesi[k] *= factor_lj;
      }
      f[i][0] += forces[0];
      f[i][1] += forces[1];
      f[i][2] += forces[2];
      torque[i][0] += torquesi[0];
      torque[i][1] += torquesi[1];
      torque[i][2] += torquesi[2];

      if (newton_pair || j < nlocal) {
        f[j][0] -= forces[0];
        f[j][1] -= forces[1];
        f[j][2] -= forces[2];
        for (int k = 0; k < 3; k++) torquesj[k] *= factor_lj;
        torque[j][0] += torquesj[0];
        torque[j][1] += torquesj[1];
        torque[j][2] += torquesj[2];
      }

      if (evflag)
        ev_tally_xyz(i, j, nlocal, newton_pair, 0.0, 0.0, forces[0], forces[1], forces[2], dx[0],
                     dx[1], dx[2]);
    }
  }
}

void PairGranularSoften::settings(int narg, char **arg)
{
  cutoff_global = -1.0;
  int iarg = 0;
  while (iarg < narg) {
    if (strcmp(arg[iarg], "factor") == 0) {
      if (iarg + 1 >= narg)
        error->all(FLERR, "pair_style granular/soften: 'factor' needs a property name");
      factor_name = arg[iarg + 1];
      if (factor_name.rfind("d_", 0) == 0) factor_name = factor_name.substr(2);
      iarg += 2;
    } else {
      char *end = nullptr;
      double value = strtod(arg[iarg], &end);
      if (end == arg[iarg] || *end != '\0' || iarg != 0)
        error->all(FLERR, "pair_style granular/soften: unknown argument '{}' "
                   "(usage: pair_style granular/soften [cutoff] [factor NAME])", arg[iarg]);
      cutoff_global = value;
      iarg += 1;
    }
  }
}

void PairGranularSoften::coeff(int narg, char **arg)
{
  if (narg < 3) error->all(FLERR, "Incorrect args for pair coefficients (granular/soften)");
  if (!allocated) allocate();

  int ilo, ihi, jlo, jhi;
  utils::bounds(FLERR, arg[0], 1, atom->ntypes, ilo, ihi, error);
  utils::bounds(FLERR, arg[1], 1, atom->ntypes, jlo, jhi, error);

  ContactModel m;
  parse_model(m, narg, arg, 2, lmp, "pair_coeff granular/soften", "", true);
  m.init(PAIR);

  int count = 0;
  for (int i = ilo; i <= ihi; i++) {
    for (int j = (jlo > i ? jlo : i); j <= jhi; j++) {
      models[i][j] = m;
      models[j][i] = m;
      cutoff_type[i][j] = cutoff_type[j][i] = m.cutoff;
      setflag[i][j] = 1;
      count++;
    }
  }
  if (count == 0) error->all(FLERR, "Incorrect args for pair coefficients (granular/soften)");
}

void PairGranularSoften::init_style()
{
  if (!atom->radius_flag || !atom->rmass_flag || !atom->omega_flag)
    error->all(FLERR, "Pair granular/soften requires atom attributes radius, rmass, omega");
  if (comm->ghost_velocity == 0)
    error->all(FLERR, "Pair granular/soften requires ghost atoms store velocity (comm_modify vel yes)");

  neighbor->add_request(this, NeighConst::REQ_SIZE);

  auto fixlist = modify->get_fix_by_style("^freeze");
  if (fixlist.size() == 0) freeze_group_bit = 0;
  else if (fixlist.size() > 1) error->all(FLERR, "Only one fix freeze command at a time allowed");
  else freeze_group_bit = fixlist.front()->groupbit;

  for (const auto &ifix : modify->get_fix_list())
    if (ifix->rigid_flag)
      error->all(FLERR, "Pair granular/soften does not support rigid bodies (fix {})", ifix->id);

  // per-contact history: the largest layout of the type pairs set so far (mixed pairs
  // need the same sub-models as their pure types, so they add nothing)
  size_history = 0;
  bool rescale = false;
  for (int i = 1; i <= atom->ntypes; i++)
    for (int j = i; j <= atom->ntypes; j++)
      if (setflag[i][j]) {
        ContactModel probe = models[i][j];
        probe.init(PAIR);
        size_history = std::max(size_history, probe.size_history);
        if (probe.tangential == MINDLIN_RESCALE) rescale = true;
      }
  if (size_history > 0) {
    const std::string hid = "SINTER_CONTACT_HISTORY";
    Fix *existing = modify->get_fix_by_id(hid);
    fix_history = dynamic_cast<FixSinterHistory *>(existing);
    if (existing && (!fix_history || fix_history->nvalues != size_history)) {
      modify->delete_fix(hid);
      fix_history = nullptr;
    }
    if (!fix_history)
      fix_history = dynamic_cast<FixSinterHistory *>(
          modify->add_fix(hid + " all SINTER/HISTORY " + std::to_string(size_history)));
    // a displacement seen from the other atom changes sign; mindlin_rescale's contact
    // radius (value 3) does not
    std::vector<double> transfer(size_history, -1.0);
    if (rescale) transfer[3] = 1.0;
    fix_history->set_transfer(transfer);
  } else {
    fix_history = nullptr;
  }

  // largest radius per type sets the cutoff, as pair granular does: of the atoms present and
  // of those fix pour and fix deposit will insert (their largest radius per type). Without the
  // latter a run that starts on an empty box has a zero cutoff, hence no ghost atoms: on more
  // than one rank the inserted atoms would not see each other across a rank boundary.
  int ntypes = atom->ntypes;
  double *onerad = new double[ntypes + 1];
  for (int i = 0; i <= ntypes; i++) onerad[i] = 0.0;
  for (const char *inserter : {"^pour", "^deposit"})
    for (auto &ifix : modify->get_fix_by_style(inserter))
      for (int itype = 1; itype <= ntypes; itype++) {
        int dim = itype;
        auto *future = static_cast<double *>(ifix->extract("radius", dim));
        if (future && *future > onerad[itype]) onerad[itype] = *future;
      }
  for (int i = 0; i < atom->nlocal; i++)
    if (atom->radius[i] > onerad[atom->type[i]]) onerad[atom->type[i]] = atom->radius[i];
  MPI_Allreduce(&onerad[1], &maxrad[1], ntypes, MPI_DOUBLE, MPI_MAX, world);
  delete[] onerad;
}

double PairGranularSoften::init_one(int i, int j)
{
  if (setflag[i][j] == 0) {
    ContactModel mixed;
    std::string why;
    if (!mix_models(models[i][i], models[j][j], mixed, why))
      error->all(FLERR, "Granular/soften pair style functional forms are different ({} model), "
                 "cannot mix coefficients for types {} and {}: set them with pair_coeff {} {}",
                 why, i, j, i, j);
    mixed.init(PAIR);
    models[i][j] = mixed;
    ContactModel swapped = mixed;
    std::swap(swapped.E_i, swapped.E_j);
    std::swap(swapped.nu_i, swapped.nu_j);
    swapped.init(PAIR);
    models[j][i] = swapped;
    cutoff_type[i][j] = cutoff_type[j][i] = mixed.cutoff;
  }

  double cutoff;
  if (cutoff_type[i][j] > 0) cutoff = cutoff_type[i][j];
  else if (cutoff_global > 0) cutoff = cutoff_global;
  else if (maxrad[i] > 0.0 && maxrad[j] > 0.0) cutoff = maxrad[i] + maxrad[j];
  else {
    // no atoms of one type yet: do not let a zero cutoff shrink the neighbour bins
    double cutmax = 0.0;
    for (int k = 1; k <= atom->ntypes; k++) cutmax = std::max(cutmax, 2.0 * maxrad[k]);
    cutoff = cutmax;
  }
  return cutoff;
}

double PairGranularSoften::single(int i, int j, int itype, int jtype, double /*rsq*/,
                                  double /*factor_coul*/, double factor_lj, double &fforce)
{
  for (int m = 0; m < single_extra; m++) svector[m] = 0.0;
  fforce = 0.0;
  if (factor_lj == 0) return 0.0;

  double **x = atom->x;
  double *radius = atom->radius;
  double dx[3] = {x[i][0] - x[j][0], x[i][1] - x[j][1], x[i][2] - x[j][2]};
  const double rsq = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
  const double radi = radius[i], radj = radius[j], radsum = radi + radj;
  if (!(rsq < radsum * radsum)) return 0.0;

  double *rmass = atom->rmass;
  int *mask = atom->mask;
  double meff = rmass[i] * rmass[j] / (rmass[i] + rmass[j]);
  if (mask[i] & freeze_group_bit) meff = rmass[j];
  if (mask[j] & freeze_group_bit) meff = rmass[i];

  double *s = nullptr;
  int flag, cols;
  int index = atom->find_custom(factor_name.c_str(), flag, cols);
  if (index >= 0 && flag == 1 && cols == 0) s = atom->dvector[index];

  const ContactModel &m = models[itype][jtype];
  ContactOut out;
  ContactIn in;
  // the contact's history, copied: single() reports, it never advances or rescales
  double history[16] = {0.0};
  if (size_history > 0 && fix_history && fix_history->ready() && i < atom->nlocal) {
    int *jlist = list->firstneigh[i];
    const int jnum = list->numneigh[i];
    const double *allhistory = fix_history->values_of(i);
    for (int jj = 0; jj < jnum; jj++)
      if ((jlist[jj] & NEIGHMASK) == j) {
        for (int k = 0; k < size_history && k < 16; k++)
          history[k] = allhistory[(size_t) size_history * jj + k];
        break;
      }
  }
  const double si = s ? s[i] : 1.0, sj = s ? s[j] : 1.0;
  in.dx = dx;
  in.r = sqrt(rsq);
  in.radi = radi;
  in.radj = radj;
  in.Reff = radi * radj / radsum;
  in.vi = atom->v[i];
  in.vj = atom->v[j];
  in.omegai = atom->omega[i];
  in.omegaj = atom->omega[j];
  in.meff = meff;
  in.kn = softened_kn(m, si, sj);
  in.phi = softening_ratio(m, si, sj);
  in.history = history;
  in.history_update = 0;
  in.dt = update->dt;
  contact_forces(m, PAIR, in, out);

  // as pair granular: the elastic normal force divided by r; svector as its 12 extras
  fforce = out.Fnormal * out.rinv;
  svector[0] = out.fs[0];
  svector[1] = out.fs[1];
  svector[2] = out.fs[2];
  svector[3] = sqrt(out.fs[0] * out.fs[0] + out.fs[1] * out.fs[1] + out.fs[2] * out.fs[2]);
  svector[9] = dx[0];
  svector[10] = dx[1];
  svector[11] = dx[2];
  return 0.0;
}

int PairGranularSoften::pack_forward_comm(int n, int *list, double *buf, int /*pbc_flag*/,
                                          int * /*pbc*/)
{
  double *s = atom->dvector[factor_index];
  for (int i = 0; i < n; i++) buf[i] = s[list[i]];
  return n;
}

void PairGranularSoften::unpack_forward_comm(int n, int first, double *buf)
{
  double *s = atom->dvector[factor_index];
  for (int i = 0; i < n; i++) s[first + i] = buf[i];
}

void PairGranularSoften::init_list(int id, NeighList *ptr)
{
  Pair::init_list(id, ptr);
  if (fix_history) fix_history->set_list(ptr);
}

void *PairGranularSoften::extract(const char *name, int &dim)
{
  dim = 2;
  if (strcmp(name, "cutoff_type") == 0) return (void *) cutoff_type;
  return nullptr;
}

double PairGranularSoften::memory_usage()
{
  return 0.0;
}
