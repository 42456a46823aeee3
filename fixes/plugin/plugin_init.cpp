/* Registers pair_style granular/soften, fix wall/gran/soften and the internal fixes
   SINTER/HISTORY, SINTER/BONDS and SINTER/GLOBALS with LAMMPS's
   `plugin load`. The wheel ships no lammpsplugin.h, so the registration struct is
   declared here with the layout of LAMMPS's src/PLUGIN/lammpsplugin.h. */

#include "fix_sinter_bonds.h"
#include "fix_sinter_comm.h"
#include "fix_sinter_globals.h"
#include "fix_sinter_history.h"
#include "fix_sinter_initial.h"
#include "fix_wall_gran_soften.h"
#include "pair_granular_soften.h"

using namespace LAMMPS_NS;

extern "C" {
typedef void *(lammpsplugin_factory1)(void *);
typedef void *(lammpsplugin_factory2)(void *, int, char **);

typedef struct {
  const char *version;
  const char *style;
  const char *name;
  const char *info;
  const char *author;
  union {
    lammpsplugin_factory1 *v1;
    lammpsplugin_factory2 *v2;
  } creator;
  void *handle;
} lammpsplugin_t;

typedef void (*lammpsplugin_regfunc)(lammpsplugin_t *, void *);
void lammpsplugin_init(void *, void *, void *);
}

#ifndef SINTER_LAMMPS_VERSION
#define SINTER_LAMMPS_VERSION "22 Jul 2025"
#endif

static Pair *pair_granular_soften_creator(LAMMPS *lmp)
{
  return new PairGranularSoften(lmp);
}

static Fix *fix_sinter_history_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSinterHistory(lmp, argc, argv);
}

static Fix *fix_sinter_bonds_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSinterBonds(lmp, argc, argv);
}

static Fix *fix_sinter_comm_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSinterComm(lmp, argc, argv);
}

static Fix *fix_sinter_globals_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSinterGlobals(lmp, argc, argv);
}

static Fix *fix_sinter_initial_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixSinterInitial(lmp, argc, argv);
}

static Fix *fix_wall_gran_soften_creator(LAMMPS *lmp, int argc, char **argv)
{
  return new FixWallGranSoften(lmp, argc, argv);
}

extern "C" void lammpsplugin_init(void *lmp, void *handle, void *regfunc)
{
  auto register_plugin = (lammpsplugin_regfunc) regfunc;
  lammpsplugin_t plugin;

  plugin.version = SINTER_LAMMPS_VERSION;
  plugin.style = "pair";
  plugin.name = "granular/soften";
  plugin.info = "granular pair style with per-atom stiffness softening (lammps-sinter)";
  plugin.author = "lammps-sinter";
  plugin.creator.v1 = (lammpsplugin_factory1 *) &pair_granular_soften_creator;
  plugin.handle = handle;
  (*register_plugin)(&plugin, lmp);

  plugin.style = "fix";
  plugin.name = "wall/gran/soften";
  plugin.info = "granular wall fix with per-atom stiffness softening (lammps-sinter)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_wall_gran_soften_creator;
  (*register_plugin)(&plugin, lmp);

  // created by pair_style granular/soften for its per-contact history, not by users
  plugin.name = "SINTER/HISTORY";
  plugin.info = "per-contact history of pair granular/soften (lammps-sinter)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_sinter_history_creator;
  (*register_plugin)(&plugin, lmp);

  // created by the Python fix sinter/bond for the bond forces, not by users
  plugin.name = "SINTER/BONDS";
  plugin.info = "bond forces of fix sinter/bond (lammps-sinter)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_sinter_bonds_creator;
  (*register_plugin)(&plugin, lmp);

  // created by coupler/graph.py for the distributed field solves' ghost exchange, not by users
  plugin.name = "SINTER/COMM";
  plugin.info = "ghost communication of the distributed field solves (lammps-sinter)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_sinter_comm_creator;
  (*register_plugin)(&plugin, lmp);

  // created by the coupler under each sinter fix's ID: its global outputs (f_ID, f_ID[n])
  plugin.name = "SINTER/GLOBALS";
  plugin.info = "global outputs of a sinter fix (lammps-sinter)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_sinter_globals_creator;
  (*register_plugin)(&plugin, lmp);

  // created by the Python fix sinter/soften: the stiffness factor of atoms created in a run
  plugin.name = "SINTER/INITIAL";
  plugin.info = "initial per-atom property values of atoms created during a run (lammps-sinter)";
  plugin.creator.v2 = (lammpsplugin_factory2 *) &fix_sinter_initial_creator;
  (*register_plugin)(&plugin, lmp);
}
