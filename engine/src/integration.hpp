#pragma once
// The per-particle loops of velocity Verlet (verlet_loops.inc) on the chosen
// instruction-set path: one source compiled for each target, no FMA, the same bits.
#include <cstdint>

#include "frazil/simd.hpp"

namespace frazil::verlet {

struct VerletArrays {
  double *x, *y, *z, *vx, *vy, *vz, *fx, *fy, *fz;
  const double *im, *xr, *yr, *zr;
  double *wx = nullptr, *wy = nullptr, *wz = nullptr, *tx = nullptr, *ty = nullptr, *tz = nullptr;
  const double* ii = nullptr;  // with wx: spins are kicked too
};

// Squared distance from the list position that the next opening half kick and drift
// give a particle, with the very operations open_range does (v + h f / m, then x + dt v),
// so that the rebuild decided from it is the one a drift-then-check would take.
[[gnu::always_inline]] inline double next_move2(double x, double y, double z, double vx, double vy, double vz,
                                                double fx, double fy, double fz, double m, double xr, double yr,
                                                double zr, double dt, double h) {
  const double dx = (x + dt * (vx + h * fx * m)) - xr;
  const double dy = (y + dt * (vy + h * fy * m)) - yr;
  const double dz = (z + dt * (vz + h * fz * m)) - zr;
  return dx * dx + dy * dy + dz * dz;
}

// Closing half kick of [a, b): returns the largest squared speed of the next drift, a2
// the largest squared acceleration.
double kick_range(SimdPath path, const VerletArrays& p, std::uint32_t a, std::uint32_t b, double h, double& a2);
// The largest squared move from the list positions the next opening kick and drift give.
double next_moves_range(SimdPath path, const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt, double h);
// Opening half kick and drift of [a, b); with kClear the forces are then set to the weight.
template <bool kClear>
void open_range(SimdPath path, const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt, double h,
                double g);

}  // namespace frazil::verlet
