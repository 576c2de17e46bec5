#pragma once
// The lane pass of particle-particle contacts (Simulation::slab_forces_lanes): a group of
// consecutive listed contacts, gathered per lane, through contact_law (the kernels of
// contact_kernels.hpp) on the chosen instruction-set path, into a small buffer in cache
// that the caller scatters to the particles in list order.
#include <cstdint>

#include "frazil/contact/contact_law.hpp"
#include "frazil/simd.hpp"

namespace frazil::lanes {

constexpr int kChunk = 256;  // contacts per group

struct LaneInputs {
  const double *x, *y, *z, *vx, *vy, *vz, *wx, *wy, *wz, *rad, *inv_mass;
  const std::uint32_t *owner, *partner;
  double *hd, *ho, *hfx, *hfy, *hfz, *hsx, *hsy, *hsz;
  bool periodic;
  double lx, ly, hx, hy;
  const ContactParams* params;  // for the damping coefficient at a first touch
  ImpactCounts* impacts;        // this thread's tally of first touches (impact statistics)
};

// Each array padded by three cache lines: at a power of two apart all of them would sit
// at the same page offset, in the same L1 set, and the owner sums (reading ten streams)
// would evict their own lines and 4K-alias the lanes' stores.
constexpr int kStride = kChunk + 24;
struct alignas(64) LaneOut {
  // Per contact k of the group: the force on the partner, the torque arm n x F_t, the
  // rolling torque on the owner, and the dissipation by channel; all unset where idle[k]
  // (a lane of a group whose contacts are all apart and were apart: nothing to add).
  alignas(64) double Fx[kStride], Fy[kStride], Fz[kStride], ax[kStride], ay[kStride], az[kStride];
  alignas(64) double dn[kStride], dtg[kStride], dsl[kStride], dst[kStride];
  alignas(64) double rx[kStride], ry[kStride], rz[kStride], drl[kStride];
  alignas(64) bool idle[kStride];
};

// Wall contacts in lanes (Simulation::wall_lanes): the geometry and history of
// up to kWallChunk contacts that touch or touched, staged contact by contact; the law
// rewrites the history in place and leaves the results beside it. One lane per contact,
// as the pairs': a wall contact through contact_force cost 2.5 times a lane
// (docs/performance.md).
constexpr int kWallChunk = 128;
constexpr int kWallStride = kWallChunk + 8;  // arrays apart by more than a page multiple
struct alignas(64) WallLanes {
  alignas(64) double nx[kWallStride], ny[kWallStride], nz[kWallStride], d[kWallStride];
  alignas(64) double vx[kWallStride], vy[kWallStride], vz[kWallStride], vn[kWallStride];
  alignas(64) double wx[kWallStride], wy[kWallStride], wz[kWallStride], rs[kWallStride], ms[kWallStride];
  alignas(64) double hd[kWallStride], ho[kWallStride], hfx[kWallStride], hfy[kWallStride], hfz[kWallStride];
  alignas(64) double hsx[kWallStride], hsy[kWallStride], hsz[kWallStride];
  alignas(64) double Fx[kWallStride], Fy[kWallStride], Fz[kWallStride], tx[kWallStride], ty[kWallStride],
      tz[kWallStride];
  alignas(64) double rx[kWallStride], ry[kWallStride], rz[kWallStride];
  alignas(64) double dn[kWallStride], dtg[kWallStride], dsl[kWallStride], dst[kWallStride], drl[kWallStride];
  alignas(64) std::uint32_t particle[kWallStride], contact[kWallStride];  // whose, and its wall list index
};

// Staged wall contacts [0, count) through the law on the chosen path (whole lanes, the
// rest on plain doubles, the same bits); first touches are counted as wall impacts.
template <bool kT>
void run_walls(SimdPath path, WallLanes& w, int count, const LawParams& P, const ContactParams& params,
               ImpactCounts* impacts);

// Contacts [c0, c0 + count) into out[0, count), count <= kChunk: whole lanes of the
// path's width, the rest on plain doubles (the same bits). kT: Mindlin tangential; kR:
// rolling resistance.
template <bool kT, bool kR>
void run(SimdPath path, const LaneInputs& in, std::uint32_t c0, int count, LaneOut& out, const LawParams& P);

}  // namespace frazil::lanes
