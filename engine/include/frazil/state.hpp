#pragma once
// Particle state, structure of arrays. Indices change when particles are sorted for
// locality; `id` is the stable identity (0..N-1 at insertion).
#include <cstdint>
#include <vector>

namespace frazil {

struct ParticleState {
  std::vector<double> x, y, z, vx, vy, vz, wx, wy, wz;  // m, m/s, rad/s
  std::vector<double> fx, fy, fz, tx, ty, tz;           // N, N m (of the last force pass)
  std::vector<double> radius, inv_mass, inv_inertia;
  std::vector<double> x_ref, y_ref, z_ref;              // positions at the last list build
  // Energy dissipated in contacts (J): partial sums of the energy ledger, each added to in
  // a fixed order. The scalar force pass books a contact to its owner; the lane pass books
  // a whole group of contacts to the group's first owner. Only the totals mean anything.
  std::vector<double> diss_normal, diss_tangential, diss_slip, diss_stiffness, diss_rolling;
  std::vector<std::uint32_t> id;

  std::size_t size() const { return x.size(); }
  void resize(std::size_t n);
  // Every per-particle double array, for permutation and checkpoints, in a fixed order.
  std::vector<std::vector<double>*> double_arrays();
  static const std::vector<const char*>& double_array_names();
  // new[k] = old[order[k]]
  void permute(const std::vector<std::uint32_t>& order);
  // The same with caller-kept scratch buffers, one per thread (no allocation once they
  // are large enough).
  void permute(const std::vector<std::uint32_t>& order, std::vector<std::vector<double>>& scratch);
};

}  // namespace frazil
