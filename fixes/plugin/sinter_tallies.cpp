/* The energy and virial tallies of a window's checkpoint, saved with it and put back at its
   restore (coupler/engine.py checkpoint/restore), so a pass after a restore can run without
   LAMMPS's set-up (``run N pre no``) when the thermo line prints pe or press.

   Why LAMMPS refuses otherwise: ``run N pre no`` calls Output::setup, whose thermo line computes
   the script's thermo keywords at the run's first step; compute pe (compute pressure) checks
   that Update::eflag_global (vflag_global) equals the current step, i.e. that the force
   evaluation of this step tallied energy (virial). The restore's reset_timestep puts the step
   back to the checkpoint's while those flags still name the last tallied step (the end of the
   window's previous pass): "Energy was not tallied on needed timestep". Before this, the engine
   ran the full set-up (neighbour build, force evaluation) before every such pass.

   What is restored is what compute pe and compute pressure read of the checkpoint's step: the
   pair style's accumulated energies and virial (Pair::eng_vdwl, eng_coul, virial[6]), as they
   were when that step's forces were evaluated, and the two flags set to the step. The restored
   dynamic state is that step's exactly (coupler/engine.py restore), so the thermo line of the
   pass's first step shows the checkpoint's own values. Only when that is all they read: no
   KSpace, no bonded styles (atom->molecular), no fix adding energy or virial to the thermo
   (fix_modify energy/virial yes), no computes of energy or pressure but compute pe and compute
   pressure (compute pair reads a hybrid's sub-style), and the tallies saved at a step whose forces tallied both;
   otherwise sinter_tallies_save answers 0 and the engine keeps the set-up. */

#include "atom.h"
#include "compute.h"
#include "fix.h"
#include "force.h"
#include "lammps.h"
#include "modify.h"
#include "pair.h"
#include "update.h"

#include <cstring>

using namespace LAMMPS_NS;

namespace {
bool tallies_complete(LAMMPS *lmp)
{
  if (!lmp->force->pair || lmp->force->kspace || lmp->atom->molecular) return false;
  for (Fix *fix : lmp->modify->get_fix_list())
    if ((fix->energy_global_flag && fix->thermo_energy) || (fix->virial_global_flag && fix->thermo_virial))
      return false;
  // the computes that check the tallies read no more than the pair style's totals: compute pe
  // and compute pressure only (compute pair reads a hybrid's sub-style and its extra terms)
  for (Compute *compute : lmp->modify->get_compute_list())
    if ((compute->peflag && strcmp(compute->style, "pe") != 0) ||
        (compute->pressflag && strcmp(compute->style, "pressure") != 0))
      return false;
  return true;
}
}    // namespace

/* Save this rank's tallies of the current step into out[8] (eng_vdwl, eng_coul, virial[6]). Returns 1 if saved; 0 if this
   step's forces did not tally both energy and virial or the thermo reads more than the pair
   style's tallies (the same answer on every rank: it depends on the styles and flags only). */
extern "C" int sinter_tallies_save(void *handle, double *out)
{
  auto *lmp = static_cast<LAMMPS *>(handle);
  Update *update = lmp->update;
  if (update->eflag_global != update->ntimestep || update->vflag_global != update->ntimestep) return 0;
  if (!tallies_complete(lmp)) return 0;
  Pair *pair = lmp->force->pair;
  out[0] = pair->eng_vdwl;
  out[1] = pair->eng_coul;
  for (int k = 0; k < 6; k++) out[2 + k] = pair->virial[k];
  return 1;
}

/* Put back tallies saved by sinter_tallies_save at the current step (after reset_timestep to
   the checkpoint's step) and mark the step as tallied. Returns 0, or -1 if the styles changed so
   that the tallies no longer say all the thermo reads (then nothing is changed). */
extern "C" int sinter_tallies_restore(void *handle, const double *saved)
{
  auto *lmp = static_cast<LAMMPS *>(handle);
  if (!tallies_complete(lmp)) return -1;
  Pair *pair = lmp->force->pair;
  pair->eng_vdwl = saved[0];
  pair->eng_coul = saved[1];
  for (int k = 0; k < 6; k++) pair->virial[k] = saved[2 + k];
  lmp->update->eflag_global = lmp->update->vflag_global = lmp->update->ntimestep;
  return 0;
}
