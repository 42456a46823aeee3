/* fix ID group SINTER/INITIAL NAME VALUE [NAME VALUE ...] -- the value a custom per-atom double
   property (fix property/atom d_NAME) takes in an atom LAMMPS creates during a run (fix pour,
   fix deposit; also create_atoms).

   Why: LAMMPS's create_atom does not initialise the custom vectors of the new atom's slot, and
   on more than one rank that slot (index nlocal) held a ghost atom a moment before, so the new
   atom inherited that ghost's value (on one rank, with no ghosts, 0). For the stiffness factor
   d_stiffness of pair granular/soften this made a deposited atom's contacts differ between 1
   and 2 ranks (and a factor of 0 is no stiffness at all) until the coupler set it at the
   window's end (fixes/fix_soften.py new_atoms). LAMMPS calls set_arrays on every fix with
   create_attribute for each atom those commands create (Modify::create_attribute); this fix
   writes VALUE there. Created by the coupler (fixes/fix_soften.py), not by users. */
#ifndef SINTER_FIX_SINTER_INITIAL_H
#define SINTER_FIX_SINTER_INITIAL_H

#include "fix.h"

#include <string>
#include <vector>

namespace LAMMPS_NS {

class FixSinterInitial : public Fix {
 public:
  FixSinterInitial(class LAMMPS *, int, char **);
  int setmask() override;
  void set_arrays(int) override;

 private:
  std::vector<std::string> names;   // property names without the d_ prefix
  std::vector<double> values;
};

}    // namespace LAMMPS_NS

#endif
