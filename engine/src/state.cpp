#include "frazil/state.hpp"

#include <omp.h>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

namespace frazil {

namespace {

// glibc serves every allocation above its mmap threshold (128 KiB at first) with mmap,
// page aligned plus the same 16-byte header: the per-particle arrays of a large system
// then all start at the same offset in a page, and a loop streaming 20 of them maps them
// all onto the same L1 sets and 4 KiB-aliases its loads with its stores. Measured on the
// paper's 135,000-particle cloud: the half kick + drift ran 8x slower than with the
// arrays from the heap, where their sizes stagger them. Taking large blocks from the heap
// fixes it for the whole process (memory is still returned when the heap top is freed).
void stagger_large_arrays() {
#if defined(__GLIBC__)
  static const bool done = [] { return mallopt(M_MMAP_THRESHOLD, 1 << 30) == 1; }();
  (void)done;
#endif
}

}  // namespace

void ParticleState::resize(std::size_t n) {
  stagger_large_arrays();
  for (auto* a : double_arrays()) a->assign(n, 0.0);
  id.resize(n);
}

std::vector<std::vector<double>*> ParticleState::double_arrays() {
  return {&x, &y, &z, &vx, &vy, &vz, &wx, &wy, &wz, &fx, &fy, &fz, &tx, &ty, &tz,
          &radius, &inv_mass, &inv_inertia, &x_ref, &y_ref, &z_ref,
          &diss_normal, &diss_tangential, &diss_slip, &diss_stiffness, &diss_rolling};
}

const std::vector<const char*>& ParticleState::double_array_names() {
  static const std::vector<const char*> names = {
      "x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "fx", "fy", "fz", "tx", "ty", "tz",
      "radius", "inv_mass", "inv_inertia", "x_ref", "y_ref", "z_ref",
      "diss_normal", "diss_tangential", "diss_slip", "diss_stiffness", "diss_rolling"};
  return names;
}

void ParticleState::permute(const std::vector<std::uint32_t>& order) {
  std::vector<std::vector<double>> scratch;
  permute(order, scratch);
}

void ParticleState::permute(const std::vector<std::uint32_t>& order, std::vector<std::vector<double>>& scratch) {
  const std::size_t n = order.size();
  const std::uint32_t* o = order.data();
  const std::vector<std::vector<double>*> arrays = double_arrays();
  const std::size_t threads = static_cast<std::size_t>(omp_get_max_threads());
  if (scratch.size() < threads) scratch.resize(threads);
  // Whole arrays per thread, in one parallel region: an array of 8,000 particles is a few
  // microseconds of copying, less than the fork and join a parallel loop per array cost
  // (26 of them were most of a rebuild's synchronisation).
#pragma omp parallel
  {
    std::vector<double>& tmp = scratch[static_cast<std::size_t>(omp_get_thread_num())];
#pragma omp for schedule(static)
    for (std::size_t a = 0; a < arrays.size(); ++a) {
      tmp.resize(n);
      const double* src = arrays[a]->data();
      double* dst = tmp.data();
      for (std::size_t k = 0; k < n; ++k) dst[k] = src[o[k]];
      arrays[a]->swap(tmp);  // the old array becomes this thread's next scratch buffer
    }
  }
  std::vector<std::uint32_t> ids(n);
  for (std::size_t k = 0; k < n; ++k) ids[k] = id[o[k]];
  id.swap(ids);
}

}  // namespace frazil
