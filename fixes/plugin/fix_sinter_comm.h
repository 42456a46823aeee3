/* fix ID all SINTER/COMM -- LAMMPS's own ghost communication for the distributed field solves
   of the Python fixes sinter/electric and sinter/thermal (coupler/graph.py, fixes/linalg.py).

   The pattern is the one of LAMMPS's distributed conjugate gradients (fix qeq/reaxff): before a
   matrix-vector product the owners' values of a per-atom vector are copied to their ghost images
   (forward communication); after it the contributions summed into ghost slots are added to
   their owners (reverse communication). Here the vector is a numpy array of nlocal + nghost
   doubles handed over by pointer through the C entry points at the end of fix_sinter_comm.cpp
   (ctypes), so no per-atom property is needed and nothing is copied besides the halo.

   The fix also finds this rank's touching pairs from the pair style's neighbour list in one
   compiled pass (local indices, each pair once over all ranks, the partner as LAMMPS's atom-map
   image when the script keeps an atom map, so every remote atom has one ghost slot), and counts the values it packs, so the
   communication of a solve can be measured (tests/test_mpi_fields.py). Created by
   coupler/graph.py, not by users. */
#ifndef SINTER_FIX_SINTER_COMM_H
#define SINTER_FIX_SINTER_COMM_H

#include "fix.h"
#include "sinter_precond.h"

#include <cstdint>
#include <vector>

namespace LAMMPS_NS {

class FixSinterComm : public Fix {
 public:
  FixSinterComm(class LAMMPS *, int, char **);
  int setmask() override;

  int pack_forward_comm(int, int *, double *, int, int *) override;
  void unpack_forward_comm(int, int, double *) override;
  int pack_reverse_comm(int, int, double *) override;
  void unpack_reverse_comm(int, int *, double *) override;

  double *vector_data;          // the array being communicated (nlocal + nghost doubles)
  int reverse_max;              // reverse comm: 0 adds ghost values to owners, 1 takes the max
  long long forward_values;     // values packed by forward comms so far
  long long reverse_values;     // values packed by reverse comms so far
  long long exchanges;          // forward + reverse comm calls so far

  // the touching pairs, written straight into the caller's arrays of `capacity` entries: local
  // i (owned), partner j (local or ghost), d, contact radius a and area pi a^2 (eq 7-12, the
  // pair style's zohdi_contact_radius_sq); no copy is kept here (the Python graph owns them)
  long find_contacts(long capacity, int64_t *i, int64_t *j, double *d, double *a, double *area);
  // whether the last find_contacts() saw the slots of the call before (nlocal and every slot's
  // atom ID the same): with the same pairs (the caller's comparison with its copy of the last
  // pairs) the topology is unchanged and what depends on it alone can be reused
  std::vector<tagint> previous_tag;
  int previous_nlocal;
  bool slots_same;

  // The compiled CG's ghost exchanges, direct: per peer rank the own atoms whose values it
  // needs and the ghost slots filled from it, for the partners of the contacts of the last
  // find_contacts() only (built after it, collectively: sinter_contacts_halo, with the pairs the
  // caller holds). One message per peer and direction per
  // exchange, all posted at once, instead of LAMMPS's 6 swaps in turn that copy every ghost
  // (periodic images on the rank included); LAMMPS's forward/reverse comm when it does not
  // cover a solve's contacts (halo_covers()).
  void build_halo(const int64_t *contact_j, long m);
  bool halo_covers(long m, const int64_t *cj, long nlocal, long nslots);    // collective (> 1 rank)
  void exchange_forward(double *data, bool direct);   // owners' values to the ghost slots
  void exchange_reverse(double *data, bool direct);   // ghost slots summed into their owners
  void halo_exchange(const double *data, const std::vector<int> &out_start, const std::vector<int> &pack_index,
                     std::vector<double> &out_buffer, const std::vector<int> &in_start,
                     std::vector<double> &in_buffer, int tag, long long &packed);
  struct Halo {
    bool built = false;
    int nlocal = -1, nghost = -1;
    long long neighbour_builds = -1;       // neighbor->ncalls when built
    std::vector<int> peers;                // ranks exchanged with (this rank too: its own images)
    std::vector<int> send_start, recv_start;   // per peer, offsets into send_index / recv_slot
    std::vector<int> send_index;           // own atoms whose values a peer needs, by peer
    std::vector<int> recv_slot;            // ghost slots filled from a peer, by peer
    std::vector<unsigned char> covered;    // per slot: an own atom, or a ghost slot of the halo
    std::vector<double> send_buffer, recv_buffer;
  } halo;

  // the compiled CG's preconditioners (sinter_pcg), one per kind (Kind's numbering), kept so
  // that their buffers and sparsity pattern serve the next solve of that kind (the heat's
  // Jacobi solves do not evict the current's factor pattern)
  SinterPrecond::LocalPreconditioner preconditioners[SinterPrecond::MDIC + 1];
  // the compiled CG's work vectors (slots, product over own + ghost slots; r, z, p, Ap over own
  // atoms), kept between solves and grown with the graph: fresh pages on every call cost ~10%
  std::vector<double> cg_slots, cg_product, cg_r, cg_z, cg_p, cg_ap;
  std::vector<double> cg_factor_diagonal;    // DIC/MDIC: the diagonal their block is factored with
};

}    // namespace LAMMPS_NS

#endif
