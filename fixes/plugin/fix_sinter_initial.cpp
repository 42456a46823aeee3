/* Initial values of custom per-atom properties for atoms created during a run (fix
   SINTER/INITIAL). See fix_sinter_initial.h. Written from the base classes of the LAMMPS
   wheel's headers. */

#include "fix_sinter_initial.h"

#include "atom.h"
#include "error.h"
#include "utils.h"

using namespace LAMMPS_NS;

FixSinterInitial::FixSinterInitial(LAMMPS *lmp, int narg, char **arg) : Fix(lmp, narg, arg)
{
  if (narg < 5 || (narg - 3) % 2 != 0)
    error->all(FLERR, "Illegal fix SINTER/INITIAL command: fix ID group SINTER/INITIAL NAME VALUE ...");
  for (int iarg = 3; iarg + 1 < narg; iarg += 2) {
    std::string name = arg[iarg];
    if (name.rfind("d_", 0) == 0) name = name.substr(2);
    names.push_back(name);
    values.push_back(utils::numeric(FLERR, arg[iarg + 1], false, lmp));
  }
  create_attribute = 1;
}

int FixSinterInitial::setmask()
{
  return 0;
}

void FixSinterInitial::set_arrays(int i)
{
  // looked up on every call: atoms are created rarely, and a property may be added later
  for (size_t k = 0; k < names.size(); k++) {
    int flag = 0, cols = 0;
    const int index = atom->find_custom(names[k].c_str(), flag, cols);
    if (index >= 0 && flag == 1 && cols == 0) atom->dvector[index][i] = values[k];
  }
}
